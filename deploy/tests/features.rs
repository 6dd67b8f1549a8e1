//! Every build `deploy/test.sh` makes resolves each shared dependency with the features of the
//! release binaries' build (`cargo build --release --workspace --bins`, what `deploy/run-local.sh`
//! builds), so each dependency is compiled once: the tests (`cargo test --workspace`, where the
//! dev-dependencies add features) and the Python package (maturin builds `-p quadgain-python`
//! alone, where the other members' features are missing). When one of them resolves a feature set
//! the binaries' build lacks, cargo compiles that crate and everything above it again (a clean
//! checkout's CI went over 20 minutes that way); the fix is a line in `build-features/Cargo.toml`.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::process::Command;
use std::sync::OnceLock;

/// `name version` → the feature sets cargo tree shows it with.
type Features = BTreeMap<String, BTreeSet<String>>;

/// One build's resolved features.
struct Graph {
    /// The target's packages only (no build scripts' or proc-macros' dependencies): one feature
    /// set per package.
    target: Features,
    /// Target and host together; a package whose host build has other features than its target
    /// build shows both sets.
    all: Features,
}

impl Graph {
    /// The build of the packages `select` names (`--workspace`, `-p NAME`), with the
    /// dev-dependencies' features if `dev`.
    fn of(select: &[&str], dev: bool) -> Graph {
        let dev = if dev { ",dev" } else { "" };
        Graph {
            target: tree(select, &format!("normal{dev},no-proc-macro")),
            all: tree(select, &format!("normal,build{dev}")),
        }
    }
}

/// `cargo tree` of `select` over `edges`, parsed.
fn tree(select: &[&str], edges: &str) -> Features {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("deploy/ sits in the workspace root");
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".to_owned());
    let out = Command::new(cargo)
        .current_dir(root)
        .args(["tree", "--offline", "--prefix", "none"])
        .args(select)
        .args(["-e", edges, "-f", "{p}|{f}"])
        .output()
        .expect("cargo runs (it is running this test)");
    assert!(
        out.status.success(),
        "cargo tree {select:?} -e {edges}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    parse(&String::from_utf8_lossy(&out.stdout))
}

/// Parses `cargo tree -f '{p}|{f}' --prefix none` lines; workspace members (a path in `{p}`) are
/// skipped, as are the "(*)" marks of repeated subtrees.
fn parse(text: &str) -> Features {
    let mut map = Features::new();
    for line in text.lines() {
        let Some((pkg, feats)) = line.split_once('|') else {
            continue;
        };
        if pkg.contains('(') {
            continue;
        }
        let feats = feats.trim_end_matches("(*)").trim();
        map.entry(pkg.trim().to_owned())
            .or_default()
            .insert(feats.to_owned());
    }
    map
}

/// The builds `other` makes that `bins` did not, one line each: a target build with features the
/// binaries' target build lacks, or a host build (a set `other` uses beside its target's) with
/// features the binaries built neither for the host nor the target. Packages the binaries do not
/// build at all (dev-dependencies, say) are new builds, not second ones.
fn drift(bins: &Graph, other: &Graph, other_name: &str) -> Vec<String> {
    let mut out = Vec::new();
    for (pkg, sets) in &other.target {
        let Some(ours) = bins.target.get(pkg) else {
            continue;
        };
        for f in sets.difference(ours) {
            out.push(format!(
                "{pkg}: built with [{f}] by {other_name}, with {ours:?} by the binaries"
            ));
        }
    }
    for (pkg, sets) in &other.all {
        let Some(ours) = bins.all.get(pkg) else {
            continue;
        };
        let target = other.target.get(pkg);
        for f in sets
            .iter()
            .filter(|f| target.is_none_or(|t| !t.contains(*f)) && !ours.contains(*f))
        {
            out.push(format!(
                "{pkg}: built for the host with [{f}] by {other_name}, with {ours:?} by the \
                 binaries"
            ));
        }
    }
    out
}

/// The binaries' build (`cargo build --workspace --bins`), resolved once for every test here.
fn bins() -> &'static Graph {
    static BINS: OnceLock<Graph> = OnceLock::new();
    BINS.get_or_init(|| Graph::of(&["--workspace"], false))
}

fn assert_no_drift(bins: &Graph, other: &Graph, other_name: &str) {
    assert!(
        bins.target.len() > 100 && bins.all.len() > bins.target.len(),
        "the binaries' graph has {} target and {} packages in all: cargo tree's output was not \
         parsed",
        bins.target.len(),
        bins.all.len()
    );
    let drift = drift(bins, other, other_name);
    assert!(
        drift.is_empty(),
        "{other_name}: features the binaries' build lacks, so deploy/test.sh compiles \
         these (and all above them) a second time; add them to build-features/Cargo.toml:\n{}",
        drift.join("\n")
    );
}

#[test]
fn the_tests_build_the_binaries_dependencies_alike() {
    let bins = bins();
    let tests = Graph::of(&["--workspace"], true);
    assert!(
        tests.target.len() > bins.target.len(),
        "the tests' graph ({}) adds the dev-dependencies to the binaries' ({})",
        tests.target.len(),
        bins.target.len()
    );
    assert_no_drift(bins, &tests, "the tests");
}

#[test]
fn the_python_package_alone_builds_the_binaries_dependencies_alike() {
    let python = Graph::of(&["-p", "quadgain-python"], false);
    assert!(
        python.target.keys().any(|k| k.starts_with("pyo3 ")),
        "the Python package's graph holds pyo3"
    );
    assert_no_drift(bins(), &python, "maturin's `-p quadgain-python`");
}

#[test]
fn drift_names_second_builds_only() {
    let graph = |target: &str, all: &str| Graph {
        target: parse(target),
        all: parse(all),
    };
    let bins = graph(
        "zerocopy v0.8.1|simd\nserde v1.0.0|std (*)\nquadgain-cli v0.1.0 (/w/cli)|\n",
        "zerocopy v0.8.1|simd\nserde v1.0.0|std\nlibc v0.2.1|std\nitertools v0.10.5|\n",
    );
    assert_eq!(bins.target.len(), 2, "the member line is skipped");
    let tests = graph(
        // zerocopy gains a feature (a second build); proptest is new; itertools is new for the
        // target (criterion's) beside its host build.
        "zerocopy v0.8.1|derive,simd\nserde v1.0.0|std\nproptest v1.0.0|std\nitertools v0.10.5|use_std\n",
        "zerocopy v0.8.1|derive,simd\nserde v1.0.0|std\nlibc v0.2.1|std\nlibc v0.2.1|\n\
         itertools v0.10.5|\nitertools v0.10.5|use_std\n",
    );
    assert_eq!(
        drift(&bins, &tests, "the tests"),
        vec![
            r#"zerocopy v0.8.1: built with [derive,simd] by the tests, with {"simd"} by the binaries"#,
            r#"libc v0.2.1: built for the host with [] by the tests, with {"std"} by the binaries"#,
        ]
    );
}
