//! Workspace layout rules: no import circles between the modules of any crate, and the
//! `quadgain-*` dependencies each crate may have.
//!
//! The module graph of a crate is read from its `src/` files (the binaries under `src/bin` are
//! crate roots of their own and are left out; `lib.rs` is the root, not a node): module `a`
//! refers to `b` when `a`'s file names `crate::b`, `super::b` at its top level, or `b` inside a
//! `crate::{..}` / `super::{..}` group. A name re-exported by `lib.rs` (`crate::State`) counts
//! as a reference to the module it comes from; the files of `src/a/` count as module `a`.
//! Comments, doc comments, string literals and `#[cfg(test)] mod .. { .. }` blocks are not
//! read: a test module may use whatever it tests with.

use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::path::{Path, PathBuf};

/// A module graph: each node's successors.
type Graph = BTreeMap<String, BTreeSet<String>>;

/// One token of Rust source (comments, literals and whitespace dropped), with its line.
#[derive(Debug, Clone, PartialEq)]
struct Tok {
    text: String,
    line: usize,
}

/// Splits `src` into identifiers, `::` and single punctuation characters, dropping
/// whitespace, comments (nested block comments too), string, byte, raw and char literals,
/// numbers and lifetimes.
fn tokenize(src: &str) -> Vec<Tok> {
    let c: Vec<char> = src.chars().collect();
    let n = c.len();
    let (mut i, mut line, mut out) = (0, 1, Vec::new());
    let at = |i: usize| c.get(i).copied().unwrap_or('\0');
    // Skips from an opening quote at `i` to after the closing one, counting newlines.
    let skip_quoted = |mut i: usize, line: &mut usize| {
        i += 1;
        while i < n && c[i] != '"' {
            if c[i] == '\\' {
                i += 1;
            }
            if at(i) == '\n' {
                *line += 1;
            }
            i += 1;
        }
        i + 1
    };
    while i < n {
        let ch = c[i];
        if ch == '\n' {
            line += 1;
            i += 1;
        } else if ch.is_whitespace() {
            i += 1;
        } else if ch == '/' && at(i + 1) == '/' {
            while i < n && c[i] != '\n' {
                i += 1;
            }
        } else if ch == '/' && at(i + 1) == '*' {
            let mut depth = 0;
            while i < n {
                if c[i] == '/' && at(i + 1) == '*' {
                    depth += 1;
                    i += 2;
                } else if c[i] == '*' && at(i + 1) == '/' {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    if c[i] == '\n' {
                        line += 1;
                    }
                    i += 1;
                }
            }
        } else if ch == '"' {
            i = skip_quoted(i, &mut line);
        } else if ch == '\'' {
            if at(i + 1) == '\\' {
                // An escaped char literal: '\n', '\'', '\u{..}'.
                i += 2;
                while i < n && c[i] != '\'' {
                    i += 1;
                }
                i += 1;
            } else if at(i + 2) == '\'' {
                i += 3;
            } else {
                // A lifetime or label.
                i += 1;
                while i < n && (c[i].is_alphanumeric() || c[i] == '_') {
                    i += 1;
                }
            }
        } else if ch.is_ascii_digit() {
            while i < n && (c[i].is_alphanumeric() || c[i] == '_') {
                i += 1;
            }
        } else if ch.is_alphabetic() || ch == '_' {
            let start = i;
            while i < n && (c[i].is_alphanumeric() || c[i] == '_') {
                i += 1;
            }
            let word: String = c[start..i].iter().collect();
            let prefix = matches!(word.as_str(), "r" | "b" | "br" | "c" | "cr");
            if prefix && at(i) == '"' && !word.contains('r') {
                i = skip_quoted(i, &mut line);
            } else if prefix && word.contains('r') && (at(i) == '"' || at(i) == '#') {
                let mut hashes = 0;
                while at(i + hashes) == '#' {
                    hashes += 1;
                }
                if at(i + hashes) == '"' {
                    // A raw string: up to a quote followed by as many hashes.
                    i += hashes + 1;
                    while i < n && !(c[i] == '"' && (1..=hashes).all(|h| at(i + h) == '#')) {
                        if c[i] == '\n' {
                            line += 1;
                        }
                        i += 1;
                    }
                    i += hashes + 1;
                } else {
                    // A raw identifier `r#name`.
                    i += 1;
                    let start = i;
                    while i < n && (c[i].is_alphanumeric() || c[i] == '_') {
                        i += 1;
                    }
                    let text = c[start..i].iter().collect();
                    out.push(Tok { text, line });
                }
            } else if word == "b" && at(i) == '\'' {
                // A byte literal b'x' / b'\n'.
                i += if at(i + 1) == '\\' { 3 } else { 2 };
                while i < n && c[i] != '\'' {
                    i += 1;
                }
                i += 1;
            } else {
                out.push(Tok { text: word, line });
            }
        } else if ch == ':' && at(i + 1) == ':' {
            out.push(Tok {
                text: "::".into(),
                line,
            });
            i += 2;
        } else {
            out.push(Tok {
                text: ch.to_string(),
                line,
            });
            i += 1;
        }
    }
    out
}

/// Index just past the bracket group opening at `open` (`{`, `[` or `(`).
fn skip_group(t: &[Tok], open: usize) -> usize {
    let mut depth = 0usize;
    for (k, tok) in t.iter().enumerate().skip(open) {
        match tok.text.as_str() {
            "{" | "[" | "(" => depth += 1,
            "}" | "]" | ")" => {
                depth -= 1;
                if depth == 0 {
                    return k + 1;
                }
            }
            _ => {}
        }
    }
    t.len()
}

/// `t` without its `#[cfg(test)] mod name { .. }` blocks (other attributes and a visibility may
/// stand between the `cfg` and the `mod`).
fn strip_test_modules(t: &[Tok]) -> Vec<Tok> {
    let is = |k: usize, s: &str| t.get(k).is_some_and(|x| x.text == s);
    let cfg_test = |k: usize| {
        ["#", "[", "cfg", "(", "test", ")", "]"]
            .iter()
            .enumerate()
            .all(|(d, s)| is(k + d, s))
    };
    let mut out = Vec::with_capacity(t.len());
    let mut i = 0;
    while i < t.len() {
        if cfg_test(i) {
            let mut k = i + 7;
            while is(k, "#") && is(k + 1, "[") {
                k = skip_group(t, k + 1);
            }
            if is(k, "pub") {
                k += 1;
                if is(k, "(") {
                    k = skip_group(t, k);
                }
            }
            if is(k, "mod") && is(k + 2, "{") {
                i = skip_group(t, k + 2);
                continue;
            }
        }
        out.push(t[i].clone());
        i += 1;
    }
    out
}

/// The names a file refers to at crate level, with the line of each first reference: the head
/// of every `crate::` path, of every `super::` path that climbs to the crate root (`depth` is
/// how deep the file's module sits below the root: 0 for `src/a.rs`), and each head inside
/// a `crate::{..}` group.
fn crate_refs(src: &str, depth: usize) -> BTreeMap<String, usize> {
    let t = strip_test_modules(&tokenize(src));
    let is = |k: usize, s: &str| t.get(k).is_some_and(|x| x.text == s);
    let mut refs = BTreeMap::new();
    let mut add = |name: &str, line: usize| {
        if name != "self" && name != "*" {
            refs.entry(name.to_string()).or_insert(line);
        }
    };
    // Braces open on the way here; `true` for the body of an inline `mod name { .. }`.
    let mut braces: Vec<bool> = Vec::new();
    let mut i = 0;
    while i < t.len() {
        let head = match t[i].text.as_str() {
            "{" => {
                braces.push(i >= 2 && is(i - 2, "mod"));
                None
            }
            "}" => {
                braces.pop();
                None
            }
            "crate" if is(i + 1, "::") && !(i > 0 && is(i - 1, "::")) => Some(i + 2),
            "super" if !(i > 0 && is(i - 1, "::")) => {
                let mut k = i;
                let mut ups = 0;
                while is(k, "super") && is(k + 1, "::") {
                    ups += 1;
                    k += 2;
                }
                let inline = braces.iter().filter(|m| **m).count();
                (ups == depth + inline + 1).then_some(k)
            }
            _ => None,
        };
        if let Some(h) = head {
            if is(h, "{") {
                // A group: the first name of each element at its top level.
                let end = skip_group(&t, h);
                let mut level = 0;
                let mut expect = true;
                for tok in &t[h..end] {
                    match tok.text.as_str() {
                        "{" => {
                            level += 1;
                            expect = level == 1;
                        }
                        "}" => level -= 1,
                        "," if level == 1 => expect = true,
                        name if expect && level == 1 => {
                            add(name, tok.line);
                            expect = false;
                        }
                        _ => {}
                    }
                }
            } else if let Some(tok) = t.get(h) {
                add(&tok.text, tok.line);
            }
            i = h;
            continue;
        }
        i += 1;
    }
    refs
}

/// What `lib.rs` re-exports from its modules: each exported name and the module it comes from
/// (`pub use dynamics::{State, DT_S}` gives `State → dynamics`, `DT_S → dynamics`).
fn root_reexports(lib_src: &str, modules: &BTreeSet<String>) -> BTreeMap<String, String> {
    let t = strip_test_modules(&tokenize(lib_src));
    let mut out = BTreeMap::new();
    let mut i = 0;
    while i < t.len() {
        if t[i].text == "use" {
            let end = (i..t.len()).find(|&k| t[k].text == ";").unwrap_or(t.len());
            let mut k = i + 1;
            if t.get(k)
                .is_some_and(|x| x.text == "crate" || x.text == "self")
            {
                k += 2;
            }
            if let Some(m) = t.get(k).filter(|x| modules.contains(&x.text)) {
                // Every name in the statement that is not followed by `::` is an exported leaf
                // (or its `as` alias, which comes last).
                for w in k + 1..end {
                    let x = &t[w].text;
                    let next = t.get(w + 1).map(|x| x.text.as_str());
                    let word = x
                        .chars()
                        .next()
                        .is_some_and(|c| c.is_alphabetic() || c == '_');
                    if word && x != "as" && x != "self" && next != Some("::") && next != Some("as")
                    {
                        out.insert(x.clone(), m.text.clone());
                    }
                }
            }
            i = end;
        }
        i += 1;
    }
    out
}

/// One edge of a module graph and where it comes from (`noise.rs:4`).
type Origins = BTreeMap<(String, String), String>;

/// The module graph of the crate whose sources are in `src` (self-references dropped), and
/// where each edge was first seen. The node of a file is its top-level module: `src/a.rs`,
/// `src/a/mod.rs` and `src/a/b.rs` are all `a`.
fn module_graph(src: &Path) -> (Graph, Origins) {
    let mut files = Vec::new();
    let mut stack = vec![src.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())) {
            let p = e.expect("a readable directory entry").path();
            if p.is_dir() && p != src.join("bin") {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "rs") {
                files.push(p);
            }
        }
    }
    files.sort();
    let rel = |p: &Path| -> Vec<String> {
        let r = p.strip_prefix(src).expect("under src");
        r.iter()
            .map(|s| s.to_string_lossy().trim_end_matches(".rs").to_string())
            .collect()
    };
    let is_root = |r: &[String]| r.len() == 1 && (r[0] == "lib" || r[0] == "main");
    let modules: BTreeSet<String> = files
        .iter()
        .map(|p| rel(p))
        .filter(|r| !is_root(r))
        .map(|r| r[0].clone())
        .collect();
    let read =
        |p: &Path| std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    let lib = src.join("lib.rs");
    let reexports = if lib.exists() {
        root_reexports(&read(&lib), &modules)
    } else {
        BTreeMap::new()
    };
    let mut g: Graph = modules
        .iter()
        .map(|m| (m.clone(), BTreeSet::new()))
        .collect();
    let mut origins = Origins::new();
    for p in &files {
        let r = rel(p);
        if is_root(&r) {
            continue;
        }
        // How deep the file's module sits below the root: `a.rs`, `a/mod.rs` → 0, `a/b.rs` → 1.
        let depth = r.len() - 1 - usize::from(r.last().is_some_and(|s| s == "mod"));
        for (name, line) in crate_refs(&read(p), depth) {
            let to = if modules.contains(&name) {
                Some(name.clone())
            } else {
                reexports.get(&name).cloned()
            };
            if let Some(to) = to.filter(|to| *to != r[0]) {
                g.get_mut(&r[0])
                    .expect("a node per module")
                    .insert(to.clone());
                origins
                    .entry((r[0].clone(), to))
                    .or_insert_with(|| format!("{}:{line} crate::{name}", r.join("/") + ".rs"));
            }
        }
    }
    (g, origins)
}

/// A circle of a graph: a strongly connected part with an edge in it.
#[derive(Debug, PartialEq)]
struct Circle {
    /// The shortest cycle from the part's first node (by name) back to it, `[a, b, .., a]`.
    path: Vec<String>,
    /// Every node of the part (each reaches every other).
    members: BTreeSet<String>,
}

/// The circles of `g`, in order of their paths.
fn cycles(g: &Graph) -> Vec<Circle> {
    // Tarjan's strongly connected components (the graphs are small: recursion is fine).
    struct Tarjan<'g> {
        g: &'g Graph,
        index: BTreeMap<&'g str, usize>,
        low: BTreeMap<&'g str, usize>,
        stack: Vec<&'g str>,
        on_stack: BTreeSet<&'g str>,
        parts: Vec<Vec<&'g str>>,
    }
    impl<'g> Tarjan<'g> {
        fn visit(&mut self, v: &'g str) {
            let i = self.index.len();
            self.index.insert(v, i);
            self.low.insert(v, i);
            self.stack.push(v);
            self.on_stack.insert(v);
            for w in self.g.get(v).into_iter().flatten() {
                let w = w.as_str();
                if !self.index.contains_key(w) {
                    self.visit(w);
                    let lw = self.low[w];
                    let lv = self.low.get_mut(v).expect("visited");
                    *lv = (*lv).min(lw);
                } else if self.on_stack.contains(w) {
                    let iw = self.index[w];
                    let lv = self.low.get_mut(v).expect("visited");
                    *lv = (*lv).min(iw);
                }
            }
            if self.low[v] == self.index[v] {
                let mut part = Vec::new();
                while let Some(w) = self.stack.pop() {
                    self.on_stack.remove(w);
                    part.push(w);
                    if w == v {
                        break;
                    }
                }
                self.parts.push(part);
            }
        }
    }
    let mut t = Tarjan {
        g,
        index: BTreeMap::new(),
        low: BTreeMap::new(),
        stack: Vec::new(),
        on_stack: BTreeSet::new(),
        parts: Vec::new(),
    };
    let nodes: BTreeSet<&str> = g
        .iter()
        .flat_map(|(k, v)| std::iter::once(k.as_str()).chain(v.iter().map(String::as_str)))
        .collect();
    for v in &nodes {
        if !t.index.contains_key(v) {
            t.visit(v);
        }
    }
    let succ = |v: &str| g.get(v).into_iter().flatten();
    let mut out = Vec::new();
    for part in &t.parts {
        let members: BTreeSet<&str> = part.iter().copied().collect();
        let start = *members.first().expect("a part is never empty");
        if members.len() == 1 && !succ(start).any(|w| w == start) {
            continue;
        }
        // Breadth-first inside the part, from `start` back to it.
        let mut prev: BTreeMap<&str, &str> = BTreeMap::new();
        let mut queue = VecDeque::from([start]);
        let mut last = None;
        'search: while let Some(v) = queue.pop_front() {
            for w in succ(v).map(String::as_str) {
                if w == start {
                    last = Some(v);
                    break 'search;
                }
                if members.contains(w) && !prev.contains_key(w) {
                    prev.insert(w, v);
                    queue.push_back(w);
                }
            }
        }
        let mut v = last.expect("a strongly connected part with an edge has a cycle");
        let mut path = vec![start.to_string(), v.to_string()];
        while v != start {
            v = prev[v];
            path.push(v.to_string());
        }
        path.reverse();
        let members = members.into_iter().map(String::from).collect();
        out.push(Circle { path, members });
    }
    out.sort_by(|a, b| a.path.cmp(&b.path));
    out
}

/// The crates of the workspace: package name and directory, from the root `Cargo.toml`'s
/// `[workspace] members`.
fn workspace_crates() -> Vec<(String, PathBuf)> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("the tests crate sits in the repository root");
    let ws = manifest(&root.join("Cargo.toml"));
    let members = ws["workspace"]["members"]
        .as_array()
        .expect("[workspace] members is a list");
    let crates: Vec<_> = members
        .iter()
        .map(|m| {
            let dir = root.join(m.as_str().expect("a member is a path"));
            let name = manifest(&dir.join("Cargo.toml"))["package"]["name"]
                .as_str()
                .expect("package.name")
                .to_string();
            (name, dir)
        })
        .collect();
    assert!(
        crates.len() >= 9,
        "the workspace lists its crates: {crates:?}"
    );
    crates
}

/// A parsed `Cargo.toml`.
fn manifest(path: &Path) -> toml::Table {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.parse()
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The `quadgain-*` crates among the normal dependencies of a manifest.
fn quadgain_deps(m: &toml::Table) -> BTreeSet<String> {
    normal_deps(m)
        .into_iter()
        .filter(|name| name.starts_with("quadgain-"))
        .collect()
}

/// The normal dependencies of a manifest (`[dependencies]` and
/// `[target.'..'.dependencies]`; a renamed dependency counts by its `package`).
fn normal_deps(m: &toml::Table) -> BTreeSet<String> {
    let mut tables: Vec<&toml::Table> = m
        .get("dependencies")
        .and_then(|d| d.as_table())
        .into_iter()
        .collect();
    if let Some(targets) = m.get("target").and_then(|t| t.as_table()) {
        tables.extend(
            targets
                .values()
                .filter_map(|t| t.get("dependencies").and_then(|d| d.as_table())),
        );
    }
    tables
        .into_iter()
        .flatten()
        .map(|(key, v)| {
            v.get("package")
                .and_then(|p| p.as_str())
                .unwrap_or(key)
                .to_string()
        })
        .collect()
}

#[test]
fn only_the_bridge_links_zenoh() {
    // zenoh costs minutes of build and a network stack: the actor and the learner stay free
    // of it, one process per host (quadgain-bridge) carries a run between hosts.
    let linking: Vec<String> = workspace_crates()
        .into_iter()
        .filter(|(_, dir)| {
            normal_deps(&manifest(&dir.join("Cargo.toml")))
                .iter()
                .any(|d| d.starts_with("zenoh"))
        })
        .map(|(name, _)| name)
        .collect();
    assert_eq!(linking, ["quadgain-bridge"], "crates linking zenoh");
}

#[test]
fn no_module_imports_a_module_that_imports_it_back() {
    let (mut found, mut modules) = (Vec::new(), 0);
    for (name, dir) in workspace_crates() {
        let (g, origins) = module_graph(&dir.join("src"));
        modules += g.len();
        for circle in cycles(&g) {
            let why: Vec<&str> = circle
                .path
                .windows(2)
                .map(|e| origins[&(e[0].clone(), e[1].clone())].as_str())
                .collect();
            let mut line = format!("{name}: {} ({})", circle.path.join(" -> "), why.join(", "));
            if circle.members.len() + 1 > circle.path.len() {
                let all: Vec<&str> = circle.members.iter().map(String::as_str).collect();
                line += &format!("; in one circle with it: {}", all.join(", "));
            }
            found.push(line);
        }
    }
    assert!(modules > 50, "only {modules} modules read");
    assert!(
        found.is_empty(),
        "modules that refer to each other in a circle (move the shared item to the module it \
         belongs in, or to one of its own):\n  {}",
        found.join("\n  ")
    );
}

#[test]
fn crates_depend_only_downwards() {
    let all: BTreeMap<String, BTreeSet<String>> = workspace_crates()
        .into_iter()
        .map(|(name, dir)| (name, quadgain_deps(&manifest(&dir.join("Cargo.toml")))))
        .collect();
    let only = |krate: &str, allowed: &[&str]| {
        let bad: Vec<_> = all[krate]
            .iter()
            .filter(|d| !allowed.contains(&d.as_str()))
            .collect();
        assert!(
            bad.is_empty(),
            "{krate} may depend on {allowed:?} only, not on {bad:?}"
        );
    };
    let never = |krate: &str, banned: &[&str]| {
        let bad: Vec<_> = all[krate]
            .iter()
            .filter(|d| banned.contains(&d.as_str()))
            .collect();
        assert!(bad.is_empty(), "{krate} must not depend on {bad:?}");
    };
    only("quadgain-protocol", &[]);
    // The binaries' shared edge (the logging set-up) is no role: the learner links no MDP,
    // actor or evaluation code, and quadgain-cli links none of ours.
    only("quadgain-cli", &[]);
    only("quadgain-learner", &["quadgain-cli", "quadgain-protocol"]);
    only("quadgain-mdp", &["quadgain-protocol"]);
    // The bridge carries the protocol's messages between hosts; like the learner it shares
    // the binaries' edge (logging, exit codes) and links no role's code.
    only("quadgain-bridge", &["quadgain-cli", "quadgain-protocol"]);
    never(
        "quadgain-evaluation",
        &["quadgain-learner", "quadgain-actor", "quadgain-study"],
    );
    never(
        "quadgain-actor",
        &["quadgain-learner", "quadgain-evaluation"],
    );
    // It only turns dependency features on for the workspace's builds; only the Python package,
    // which maturin builds alone, links it (build-features/Cargo.toml says why).
    only("quadgain-build-features", &[]);
    let linking: Vec<&String> = all
        .iter()
        .filter(|(_, deps)| deps.contains("quadgain-build-features"))
        .map(|(name, _)| name)
        .collect();
    assert_eq!(
        linking,
        ["quadgain-python"],
        "crates linking quadgain-build-features"
    );
}

/// A graph from `a->b` edges.
fn graph(edges: &[(&str, &str)]) -> Graph {
    let mut g = Graph::new();
    for (a, b) in edges {
        g.entry(a.to_string()).or_default().insert(b.to_string());
        g.entry(b.to_string()).or_default();
    }
    g
}

#[test]
fn cycle_finder_names_each_circle_and_passes_a_tree() {
    let tree = graph(&[
        ("env", "params"),
        ("env", "noise"),
        ("noise", "state"),
        ("params", "state"),
    ]);
    assert_eq!(cycles(&tree), []);
    let circles = graph(&[
        ("params", "noise"),
        ("noise", "dynamics"),
        ("dynamics", "params"),
        ("params", "plant"),
        ("plant", "noise"),
        ("env", "params"),
        ("policy", "eval"),
        ("eval", "policy"),
        ("lonely", "lonely"),
    ]);
    let found = cycles(&circles);
    let paths: Vec<&[String]> = found.iter().map(|c| c.path.as_slice()).collect();
    assert_eq!(
        paths,
        [
            vec!["dynamics", "params", "noise", "dynamics"],
            vec!["eval", "policy", "eval"],
            vec!["lonely", "lonely"],
        ]
    );
    let plant_too: Vec<&str> = found[0].members.iter().map(String::as_str).collect();
    assert_eq!(plant_too, ["dynamics", "noise", "params", "plant"]);
}

#[test]
fn references_are_read_from_paths_groups_and_top_level_super() {
    let src = r##"
        //! Uses `crate::doc_only` in a doc comment.
        use crate::{alpha, beta::{B, C}, self};
        use super::gamma::G;
        /* crate::in_block /* nested */ crate::still_block */
        fn f() -> &'static str {
            let _ = crate::delta::run();
            let _c = '"'; let _b = b'"';
            let _r = r#"crate::in_raw "quoted""#;
            "crate::in_string"
        }
        pub mod inner {
            use super::local;
            use super::super::epsilon;
        }
        #[cfg(test)]
        mod tests {
            use crate::test_only;
        }
    "##;
    let refs: Vec<String> = crate_refs(src, 0).into_keys().collect();
    assert_eq!(refs, ["alpha", "beta", "delta", "epsilon", "gamma"]);
    // One level down (`src/a/b.rs`), a single `super` stays inside the parent module.
    let refs: Vec<String> = crate_refs("use super::sibling; use super::super::top;", 1)
        .into_keys()
        .collect();
    assert_eq!(refs, ["top"]);
    let mods: BTreeSet<String> = ["dynamics", "env"].map(String::from).into();
    let re = root_reexports(
        "pub mod dynamics;\npub use dynamics::{DT_S, State as S};\npub use env::QuadEnv;\n\
         pub use quadgain_protocol::ACT_DIM;",
        &mods,
    );
    let re: Vec<(&str, &str)> = re.iter().map(|(k, v)| (k.as_str(), v.as_str())).collect();
    assert_eq!(
        re,
        [("DT_S", "dynamics"), ("QuadEnv", "env"), ("S", "dynamics")]
    );
}

#[test]
fn normal_dependencies_are_read_and_dev_dependencies_are_not() {
    let m: toml::Table = r#"
        [package]
        name = "quadgain-x"
        [dependencies]
        quadgain-protocol.workspace = true
        serde = "1"
        learner = { package = "quadgain-learner", path = "../learner" }
        [dev-dependencies]
        quadgain-study.workspace = true
        [target.'cfg(unix)'.dependencies]
        quadgain-actor = { path = "../actor" }
    "#
    .parse()
    .unwrap();
    let deps: Vec<String> = quadgain_deps(&m).into_iter().collect();
    assert_eq!(
        deps,
        ["quadgain-actor", "quadgain-learner", "quadgain-protocol"]
    );
}
