//! The shell scripts (`deploy/**/*.sh`, `.ci/run`) name only packages, binaries and benches the
//! workspace has: a crate split or a renamed binary fails here, not in a user's hands
//! (`deploy/kernels.sh` built `quadgain-train-inproc` from the learner for a week after the
//! binary moved to `quadgain-study`).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// What one workspace package builds.
#[derive(Debug, Default)]
struct Targets {
    bins: BTreeSet<String>,
    benches: BTreeSet<String>,
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("deploy/ sits in the workspace root")
        .to_path_buf()
}

fn read_toml(path: &Path) -> toml::Table {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.parse()
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The file stems of `dir/*.rs` and the names of its subdirectories (a `src/bin/NAME/main.rs`).
fn stems(dir: &Path) -> BTreeSet<String> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return BTreeSet::new();
    };
    entries
        .flatten()
        .filter_map(|e| {
            let p = e.path();
            if p.is_dir() && p.join("main.rs").is_file() {
                return p.file_name().map(|n| n.to_string_lossy().into_owned());
            }
            (p.extension()? == "rs")
                .then(|| p.file_stem().map(|s| s.to_string_lossy().into_owned()))?
        })
        .collect()
}

/// The names of the `[[kind]]` tables of a manifest.
fn declared(manifest: &toml::Table, kind: &str) -> BTreeSet<String> {
    manifest
        .get(kind)
        .and_then(|v| v.as_array())
        .into_iter()
        .flatten()
        .filter_map(|t| t.get("name")?.as_str().map(str::to_owned))
        .collect()
}

/// Every workspace member by package name, with its binaries and benches.
fn packages() -> BTreeMap<String, Targets> {
    let root = root();
    let workspace = read_toml(&root.join("Cargo.toml"));
    let members = workspace["workspace"]["members"]
        .as_array()
        .expect("the root manifest lists its members");
    let mut out = BTreeMap::new();
    for m in members {
        let dir = root.join(m.as_str().expect("a member is a path"));
        let manifest = read_toml(&dir.join("Cargo.toml"));
        let name = manifest["package"]["name"]
            .as_str()
            .expect("a member has a package name")
            .to_owned();
        let mut t = Targets {
            bins: stems(&dir.join("src/bin")),
            benches: stems(&dir.join("benches")),
        };
        t.bins.extend(declared(&manifest, "bin"));
        t.benches.extend(declared(&manifest, "bench"));
        if dir.join("src/main.rs").is_file() {
            t.bins.insert(name.clone());
        }
        out.insert(name, t);
    }
    out
}

/// The scripts to check: every `*.sh` under `deploy/`, and `.ci/run`.
fn scripts() -> Vec<PathBuf> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(&p, out);
            } else if p.extension().is_some_and(|x| x == "sh") {
                out.push(p);
            }
        }
    }
    let root = root();
    let mut out = vec![root.join(".ci/run")];
    walk(&root.join("deploy"), &mut out);
    out.sort();
    out
}

/// The script's commands: lines with their `\`-continuations joined, comments dropped.
fn commands(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut current = String::new();
    for line in text.lines() {
        let line = line.trim();
        if line.starts_with('#') {
            continue;
        }
        match line.strip_suffix('\\') {
            Some(head) => {
                current.push_str(head);
                current.push(' ');
            }
            None => {
                current.push_str(line);
                out.push(std::mem::take(&mut current));
            }
        }
    }
    out
}

/// The word after each `flag` in `words`, quotes stripped.
fn values_of<'a>(words: &'a [&'a str], flags: &[&str]) -> Vec<&'a str> {
    words
        .windows(2)
        .filter(|w| flags.contains(&w[0]))
        .map(|w| w[1].trim_matches(|c| c == '"' || c == '\''))
        .collect()
}

/// The words of `cmd` from its first `cargo ` on, or `None` if it runs no cargo.
fn cargo_words(cmd: &str) -> Option<Vec<&str>> {
    let at = cmd.find("cargo ")?;
    Some(cmd[at..].split_whitespace().collect())
}

/// Problems of one command: packages, binaries and benches it names that do not exist.
fn problems(cmd: &str, pkgs: &BTreeMap<String, Targets>) -> Vec<String> {
    let mut out = Vec::new();
    // `target/release/NAME` or `target/<dir>/release/NAME`: NAME is a binary of some package.
    for (i, _) in cmd.match_indices("/release/") {
        if !cmd[..i].contains("target") {
            continue;
        }
        let name: String = cmd[i + "/release/".len()..]
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '-' || *c == '_')
            .collect();
        if !name.is_empty() && !pkgs.values().any(|t| t.bins.contains(&name)) {
            out.push(format!(
                "target/…/release/{name}: no package builds a binary {name}"
            ));
        }
    }
    let Some(words) = cargo_words(cmd) else {
        return out;
    };
    let named = values_of(&words, &["-p", "--package"]);
    for p in &named {
        if !pkgs.contains_key(*p) {
            out.push(format!("-p {p}: no such workspace package"));
        }
    }
    let candidates: Vec<&Targets> = if named.is_empty() {
        pkgs.values().collect()
    } else {
        named.iter().filter_map(|p| pkgs.get(*p)).collect()
    };
    for (flag, of) in [
        (
            "--bin",
            (|t: &Targets| &t.bins) as fn(&Targets) -> &BTreeSet<String>,
        ),
        ("--bench", |t: &Targets| &t.benches),
    ] {
        for v in values_of(&words, &[flag]) {
            if !candidates.iter().any(|t| of(t).contains(v)) {
                out.push(format!("{flag} {v}: not a target of {named:?}"));
            }
        }
    }
    out
}

/// Whether `cmd` compiles with cargo for one package alone (`-p`): that resolves the package's own
/// features and compiles ~80 dependencies a second time beside the binaries' build; a script
/// selects `--workspace` and names the target instead (docs/ci.md). A command that means to (it
/// measures such a build) says so with a `# one-package-ok: why` comment on its line.
fn builds_one_package(cmd: &str) -> bool {
    let Some(words) = cargo_words(cmd) else {
        return false;
    };
    if cmd.contains("# one-package-ok:") {
        return false;
    }
    let compiles = words
        .iter()
        .find(|w| !w.starts_with('-') && **w != "cargo")
        .is_some_and(|sub| ["build", "bench", "run", "test", "rustc"].contains(sub));
    compiles && !values_of(&words, &["-p", "--package"]).is_empty()
}

/// Every command of every script, with the script's path.
fn all_commands() -> Vec<(PathBuf, String)> {
    let files = scripts();
    assert!(files.len() > 5, "the scripts are found: {files:?}");
    files
        .into_iter()
        .flat_map(|f| {
            let text =
                std::fs::read_to_string(&f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
            commands(&text).into_iter().map(move |c| (f.clone(), c))
        })
        .collect()
}

#[test]
fn no_script_builds_one_package_alone() {
    let all: Vec<String> = all_commands()
        .into_iter()
        .filter(|(_, cmd)| builds_one_package(cmd))
        .map(|(f, cmd)| format!("{}:\n    {cmd}", f.display()))
        .collect();
    assert!(
        all.is_empty(),
        "scripts that build with `-p` (use `--workspace --bin NAME` or `--bench NAME`):\n{}",
        all.join("\n")
    );
}

#[test]
fn one_package_builds_are_told_from_others() {
    assert!(builds_one_package(
        "cargo bench --quiet -p quadgain-learner --bench floors"
    ));
    assert!(builds_one_package(
        "x=$(cargo build --release --package quadgain-study)"
    ));
    assert!(!builds_one_package(
        "cargo bench --quiet --workspace --bench floors -- --batch 64"
    ));
    assert!(!builds_one_package(
        "mkdir -p \"$dir\" && cargo build --bins"
    ));
    assert!(!builds_one_package("cargo tree -p quadgain-python"));
    assert!(!builds_one_package(
        "step x cargo build -p quadgain-python # one-package-ok: as maturin does"
    ));
}

#[test]
fn every_script_names_packages_binaries_and_benches_the_workspace_has() {
    let pkgs = packages();
    assert!(
        pkgs.get("quadgain-study")
            .is_some_and(|t| t.bins.contains("quadgain-train-inproc")),
        "the discovery finds a known binary: {pkgs:?}"
    );
    assert!(
        pkgs.get("quadgain-learner")
            .is_some_and(|t| t.benches.contains("floors")),
        "the discovery finds a known bench: {pkgs:?}"
    );
    let all: Vec<String> = all_commands()
        .into_iter()
        .flat_map(|(f, cmd)| {
            problems(&cmd, &pkgs)
                .into_iter()
                .map(move |p| format!("{}: {p}\n    {cmd}", f.display()))
        })
        .collect();
    assert!(
        all.is_empty(),
        "scripts name what the workspace lacks:\n{}",
        all.join("\n")
    );
}

#[test]
fn the_check_catches_a_moved_binary_a_missing_bench_and_an_unknown_package() {
    let pkgs = packages();
    let moved = "cargo build --release -p quadgain-learner \\\n  --bin quadgain-train-inproc";
    let cmds = commands(moved);
    assert_eq!(cmds.len(), 1, "the continuation is joined: {cmds:?}");
    assert_eq!(problems(&cmds[0], &pkgs).len(), 1, "{cmds:?}");
    assert_eq!(
        problems("cargo bench -p quadgain-learner --bench nonesuch", &pkgs).len(),
        1
    );
    assert_eq!(problems("cargo test -p quadgain-nothing", &pkgs).len(), 1);
    assert_eq!(
        problems("\"$root/target/release/quadgain-gone\" --x", &pkgs).len(),
        1
    );
    // What the scripts do today passes.
    assert!(
        problems(
            "cargo bench -p quadgain-learner --bench floors -- --batch 512",
            &pkgs
        )
        .is_empty()
    );
    assert!(
        problems(
            "mkdir -p \"$dir\" && target/release/quadgain-eval --json x",
            &pkgs
        )
        .is_empty()
    );
}
