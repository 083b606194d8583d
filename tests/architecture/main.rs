//! The layer rules, read from `src/` as text: which module may name which, which external crates
//! live where, no cycles between modules, thin shells, and no `unwrap`/`expect` without a reason.
//! Each rule is a function from the source tree to its violations, so the tests below also show that
//! a broken rule is caught (on a copy of the tree with one violation written in).

mod files;
mod functions;

use files::{code_of, File, Graph};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The floors, bottom up, and what each module may use (`crate::X`).
const ALLOWED: &[(&str, &[&str])] = &[
    ("error", &[]),
    ("deadline", &["error"]),
    ("geometry", &["error"]),
    ("vision", &["error", "geometry"]),
    ("parts", &["error", "geometry"]),
    ("kinematics", &["error", "geometry"]),
    ("fuzzy", &["error"]),
    (
        "calibrate",
        &["error", "deadline", "geometry", "vision", "kinematics"],
    ),
    (
        "config",
        &[
            "error",
            "geometry",
            "vision",
            "parts",
            "kinematics",
            "fuzzy",
            "calibrate",
        ],
    ),
    (
        "perception",
        &["error", "deadline", "geometry", "vision", "parts", "config"],
    ),
    (
        "pick",
        &[
            "error",
            "deadline",
            "geometry",
            "vision",
            "parts",
            "kinematics",
            "fuzzy",
            "config",
            "perception",
        ],
    ),
    ("cameras", &["error", "vision", "config"]),
    ("journal", &["error"]),
    (
        "sim",
        &["error", "geometry", "vision", "parts", "config", "perception"],
    ),
    (
        "api",
        &[
            "error",
            "deadline",
            "geometry",
            "vision",
            "parts",
            "kinematics",
            "fuzzy",
            "calibrate",
            "config",
            "perception",
            "pick",
            "sim",
            "cameras",
            "journal",
        ],
    ),
    (
        "service",
        &[
            "error",
            "deadline",
            "geometry",
            "vision",
            "parts",
            "kinematics",
            "fuzzy",
            "calibrate",
            "config",
            "perception",
            "pick",
            "cameras",
            "api",
            "journal",
        ],
    ),
    (
        "http",
        &[
            "error",
            "deadline",
            "geometry",
            "vision",
            "parts",
            "kinematics",
            "fuzzy",
            "calibrate",
            "config",
            "perception",
            "pick",
            "cameras",
            "api",
            "journal",
            "service",
        ],
    ),
    ("modbus", &["error", "config", "api", "service"]),
    // Behind the `testing` feature: thin wrappers of internals for the tests.
    ("testing", &["vision", "kinematics", "cameras", "api", "http"]),
    (
        "cli",
        &[
            "error",
            "deadline",
            "geometry",
            "vision",
            "parts",
            "kinematics",
            "fuzzy",
            "calibrate",
            "config",
            "perception",
            "pick",
            "sim",
            "cameras",
            "api",
            "service",
            "http",
            "modbus",
            "journal",
        ],
    ),
];

/// External crates and the only modules that may name them.
const CRATE_HOMES: &[(&str, &[&str])] = &[
    ("opencv::", &["vision", "calibrate"]),
    ("apriltag::", &["vision", "calibrate"]),
    ("apriltag_sys", &["vision", "calibrate"]),
    ("axum::", &["http", "testing"]),
    ("tower::", &["http"]),
    ("hyper::", &["http"]),
    ("hyper_util::", &["http"]),
    ("http_body::", &["http"]),
    ("clap::", &["cli"]),
    ("tokio::", &["http", "cli", "service", "modbus"]),
    ("tokio_modbus::", &["modbus"]),
    ("base64::", &["http"]),
    ("form_urlencoded::", &["http"]),
    ("aravis::", &["cameras"]),
    ("rusqlite::", &["journal"]),
    ("postgres::", &["journal"]),
];

/// The shells and protocol leaves: each of their files at most `MAX_SHELL_FILE_LINES` lines.
const SHELLS: &[&str] = &["http", "modbus", "cli"];
/// Lines of the shells' files at most, and of `main.rs`.
const MAX_SHELL_FILE_LINES: usize = 300;
/// Lines of a function at most (from its `fn` line to its closing brace) …
const MAX_FN_LINES: usize = 80;
/// … except these, each with why a split would read worse.
const LONG_FUNCTIONS: &[(&str, &str, &str)] = &[];
const MAX_MAIN_LINES: usize = 60;

struct Source {
    /// Top-level module (`vision` for `src/vision/tags.rs`, `lib`/`main` for those files).
    module: String,
    /// The module path from the crate root (`["vision", "tags"]`; `[]` for lib.rs and main.rs).
    modpath: Vec<String>,
    path: String,
    /// The non-test code: the file with its `#[cfg(test)]` items blanked (line numbers hold).
    code: Vec<String>,
    lines: usize,
}

impl Source {
    /// The file at `rel` (from `src/`) with its code and its length in lines.
    fn of(rel: &str, code: Vec<String>, lines: usize) -> Source {
        Source {
            module: rel.split('/').next().unwrap().trim_end_matches(".rs").to_string(),
            modpath: rel
                .trim_end_matches(".rs")
                .split('/')
                .filter(|p| !["mod", "lib", "main"].contains(p))
                .map(str::to_string)
                .collect(),
            path: format!("src/{rel}"),
            lines,
            code,
        }
    }
}

fn load(root: &Path) -> Vec<Source> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        entries.sort();
        for p in entries {
            if p.is_dir() {
                walk(&p, out);
            } else if p.extension().is_some_and(|e| e == "rs") {
                out.push(p);
            }
        }
    }
    let src = root.join("src");
    let mut files = Vec::new();
    walk(&src, &mut files);
    files
        .into_iter()
        .map(|p| {
            let rel = p.strip_prefix(&src).unwrap().to_string_lossy().replace('\\', "/");
            let text = std::fs::read_to_string(&p).unwrap();
            let all: Vec<String> = text.lines().map(str::to_string).collect();
            Source::of(&rel, without_test_modules(&all), all.len())
        })
        .collect()
}

/// The lines with every `#[cfg(test)]` item blanked: from the attribute to the brace that closes the
/// item it is on (code after a test module still counts).
fn without_test_modules(lines: &[String]) -> Vec<String> {
    let mut out = lines.to_vec();
    let mut i = 0;
    while i < out.len() {
        if out[i].trim() != "#[cfg(test)]" {
            i += 1;
            continue;
        }
        let (mut depth, mut opened, mut j) = (0i32, false, i);
        while j < out.len() {
            for ch in code_of(&lines[j]).chars() {
                match ch {
                    '{' => {
                        depth += 1;
                        opened = true;
                    }
                    '}' => depth -= 1,
                    _ => {}
                }
            }
            // An item without a body (`#[cfg(test)] use …;`) ends at its semicolon.
            let ends = (opened && depth == 0) || (!opened && code_of(&lines[j]).trim_end().ends_with(';'));
            out[j].clear();
            j += 1;
            if ends {
                break;
            }
        }
        i = j;
    }
    out
}

/// The library's files as the file graph reads them (main.rs is the binary's crate, not a module).
fn files_of(srcs: &[Source]) -> Vec<File> {
    srcs.iter()
        .filter(|s| s.module != "main")
        .map(|s| File::read(&s.path, s.modpath.clone(), &s.code))
        .collect()
}

/// The top-level modules named on each line of each file: (source index, line, module).
fn module_refs(srcs: &[Source]) -> Vec<(usize, usize, String)> {
    let files = files_of(srcs);
    let g = Graph::new(&files);
    let index: BTreeMap<&str, usize> = srcs
        .iter()
        .enumerate()
        .map(|(i, s)| (s.path.as_str(), i))
        .collect();
    let mut out = Vec::new();
    for (fi, f) in files.iter().enumerate() {
        for (line, m) in g.modules_named(fi) {
            out.push((index[f.path.as_str()], line, m));
        }
    }
    out
}

/// Module → modules it names.
fn graph(srcs: &[Source]) -> BTreeMap<String, BTreeSet<String>> {
    let mut g: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for s in srcs {
        g.entry(s.module.clone()).or_default();
    }
    for (i, _, m) in module_refs(srcs) {
        if m != srcs[i].module {
            g.entry(srcs[i].module.clone()).or_default().insert(m);
        }
    }
    g
}

fn layer_violations(srcs: &[Source]) -> Vec<String> {
    let allowed: BTreeMap<&str, &[&str]> = ALLOWED.iter().copied().collect();
    let mut out = Vec::new();
    for s in srcs {
        if s.module != "lib" && s.module != "main" && !allowed.contains_key(s.module.as_str()) {
            out.push(format!(
                "{}: module `{}` has no floor in ALLOWED",
                s.path, s.module
            ));
        }
    }
    let mut seen = BTreeSet::new();
    for (i, line, r) in module_refs(srcs) {
        let s = &srcs[i];
        let Some(ok) = allowed.get(s.module.as_str()) else {
            continue;
        };
        if r != s.module && !ok.contains(&r.as_str()) && seen.insert((i, line, r.clone())) {
            out.push(format!(
                "{}:{line}: `{}` may not use `crate::{r}`",
                s.path, s.module
            ));
        }
    }
    out
}

fn crate_violations(srcs: &[Source]) -> Vec<String> {
    let mut out = Vec::new();
    for s in srcs {
        for (n, l) in s.code.iter().enumerate() {
            let c = code_of(l);
            for (krate, homes) in CRATE_HOMES {
                let named = c.contains(krate) || c.contains(&format!("use {}", krate.trim_end_matches("::")));
                if named && !homes.contains(&s.module.as_str()) {
                    out.push(format!("{}:{}: `{krate}` outside {homes:?}", s.path, n + 1));
                }
            }
        }
    }
    out
}

/// A cycle in the module graph, if any (depth-first search).
fn cycle(g: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    fn visit(
        n: &str,
        g: &BTreeMap<String, BTreeSet<String>>,
        state: &mut BTreeMap<String, u8>,
        stack: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        match state.get(n) {
            Some(2) => return None,
            Some(1) => {
                let i = stack.iter().position(|s| s == n).unwrap();
                let mut c = stack[i..].to_vec();
                c.push(n.to_string());
                return Some(c);
            }
            _ => {}
        }
        state.insert(n.to_string(), 1);
        stack.push(n.to_string());
        for m in g.get(n).into_iter().flatten() {
            if let Some(c) = visit(m, g, state, stack) {
                return Some(c);
            }
        }
        stack.pop();
        state.insert(n.to_string(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for n in g.keys() {
        if let Some(c) = visit(n, g, &mut state, &mut Vec::new()) {
            return Some(c);
        }
    }
    None
}

fn size_violations(srcs: &[Source]) -> Vec<String> {
    let mut out = Vec::new();
    for s in srcs {
        if s.module == "main" && s.lines > MAX_MAIN_LINES {
            out.push(format!(
                "{}: {} lines (at most {MAX_MAIN_LINES})",
                s.path, s.lines
            ));
        }
        if SHELLS.contains(&s.module.as_str()) && s.lines > MAX_SHELL_FILE_LINES {
            out.push(format!(
                "{}: {} lines (at most {MAX_SHELL_FILE_LINES})",
                s.path, s.lines
            ));
        }
    }
    out
}

/// The circles of files: sets of files each of which names an item of another of the set.
fn file_circles(srcs: &[Source]) -> Vec<Vec<String>> {
    let files = files_of(srcs);
    Graph::new(&files).circles()
}

/// Functions longer than `MAX_FN_LINES` that the allow-list does not name; and allow-list entries
/// that no longer name a long function (a stale exception is a violation too).
fn long_function_violations(srcs: &[Source]) -> Vec<String> {
    let mut out = Vec::new();
    let mut used = std::collections::BTreeSet::new();
    for s in srcs {
        for f in functions::functions(&s.code) {
            if f.lines <= MAX_FN_LINES {
                continue;
            }
            let allowed = LONG_FUNCTIONS
                .iter()
                .position(|(p, n, _)| *p == s.path && *n == f.name);
            match allowed {
                Some(k) => {
                    used.insert(k);
                }
                None => out.push(format!(
                    "{}:{} fn {}: {} lines (at most {MAX_FN_LINES})",
                    s.path, f.line, f.name, f.lines
                )),
            }
        }
    }
    for (k, (p, n, _)) in LONG_FUNCTIONS.iter().enumerate() {
        if !used.contains(&k) {
            out.push(format!(
                "{p} fn {n}: on the allow-list but not over {MAX_FN_LINES} lines (or gone)"
            ));
        }
    }
    out
}

/// `unwrap()`/`expect(` in non-test code need a `cannot fire:` comment in the statement or within the
/// three lines above it, saying why user input cannot reach a panic there.
fn unwrap_violations(srcs: &[Source]) -> Vec<String> {
    let mut out = Vec::new();
    for s in srcs {
        for (n, l) in s.code.iter().enumerate() {
            let c = code_of(l);
            if !(c.contains(".unwrap()") || c.contains(".expect(")) {
                continue;
            }
            // The statement's first line: method chains continue on lines starting with `.`.
            let mut start = n;
            while start > 0 && s.code[start].trim_start().starts_with('.') {
                start -= 1;
            }
            let explained = (start.saturating_sub(3)..=n).any(|k| s.code[k].contains("cannot fire"));
            if !explained {
                out.push(format!("{}:{}: {}", s.path, n + 1, l.trim()));
            }
        }
    }
    out
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn every_module_uses_only_the_floors_below_it() {
    let v = layer_violations(&load(&root()));
    assert!(v.is_empty(), "layer rule broken:\n{}", v.join("\n"));
}

#[test]
fn foreign_crates_stay_in_their_modules() {
    let v = crate_violations(&load(&root()));
    assert!(v.is_empty(), "crate rule broken:\n{}", v.join("\n"));
}

#[test]
fn no_cycle_between_modules() {
    let g = graph(&load(&root()));
    assert_eq!(cycle(&g), None);
    // Every module of the tree has a floor.
    let floors: BTreeSet<&str> = ALLOWED.iter().map(|(m, _)| *m).collect();
    for m in g.keys().filter(|m| *m != "lib" && *m != "main") {
        assert!(floors.contains(m.as_str()), "module {m} has no floor");
    }
}

#[test]
fn no_circle_of_files() {
    let c = file_circles(&load(&root()));
    let shown: Vec<String> = c.iter().map(|c| c.join(" ↔ ")).collect();
    assert!(c.is_empty(), "files that use each other:\n{}", shown.join("\n"));
}

#[test]
fn functions_are_short() {
    let v = long_function_violations(&load(&root()));
    assert!(v.is_empty(), "{}", v.join("\n"));
}

#[test]
fn shells_are_thin() {
    let v = size_violations(&load(&root()));
    assert!(v.is_empty(), "{}", v.join("\n"));
}

#[test]
fn every_unwrap_says_why_it_cannot_fire() {
    let v = unwrap_violations(&load(&root()));
    assert!(v.is_empty(), "unexplained unwrap/expect:\n{}", v.join("\n"));
}

/// A copy of the source list with one line added to the file at `path`.
fn with_line(srcs: Vec<Source>, path: &str, line: &str) -> Vec<Source> {
    srcs.into_iter()
        .map(|mut s| {
            if s.path == path {
                s.code.push(line.to_string());
            }
            s
        })
        .collect()
}

#[test]
fn each_rule_catches_a_violation() {
    let load = || load(&root());
    // geometry naming the pick floor: a layer violation, and (pick uses geometry) a cycle.
    let broken = with_line(load(), "src/geometry/frames.rs", "use crate::pick::PickPlan;");
    assert_eq!(layer_violations(&broken).len(), 1);
    assert!(cycle(&graph(&broken)).is_some());
    // axum in the kinematics floor.
    let broken = with_line(load(), "src/kinematics/mod.rs", "use axum::Router;");
    assert_eq!(crate_violations(&broken).len(), 1);
    // An unexplained expect on a request path.
    let broken = with_line(load(), "src/pick/mod.rs", "let x = y.expect(\"hope\");");
    assert_eq!(unwrap_violations(&broken).len(), 1);
    // Code after a test module counts (the loader once stopped at the first `#[cfg(test)]`).
    let text = [
        "fn a() {}",
        "#[cfg(test)]",
        "mod tests {",
        "    fn t() { let x = { 1 }; }",
        "}",
        "use axum::Router;",
    ];
    let kept = without_test_modules(&text.map(str::to_string));
    assert_eq!(
        kept,
        ["fn a() {}", "", "", "", "", "use axum::Router;"].map(str::to_string)
    );
    // A fat main.
    let mut broken = load();
    broken.iter_mut().find(|s| s.module == "main").unwrap().lines = 61;
    assert_eq!(size_violations(&broken).len(), size_violations(&load()).len() + 1);
    // Comments and doc links are not dependencies; grouped imports and `super::` paths are.
    let broken = with_line(
        load(),
        "src/geometry/frames.rs",
        "/// see [`crate::pick::plan_pick`]",
    );
    assert!(layer_violations(&broken).is_empty());
    let broken = with_line(
        load(),
        "src/geometry/frames.rs",
        "use crate::{error, pick::{self, PickPlan}};",
    );
    assert_eq!(layer_violations(&broken).len(), 1);
    let broken = with_line(
        load(),
        "src/geometry/rays.rs",
        "fn f() -> super::super::vision::GreyImage { todo!() }",
    );
    assert_eq!(layer_violations(&broken).len(), 1);
    // A circle of two files through a grouped import, a `super::` path and a mod.rs re-export.
    let tree = synthetic(&[
        ("src/a/mod.rs", "mod x;\nmod y;\npub use x::X;\n"),
        ("src/a/x.rs", "pub struct X;\nfn f(_: super::y::Y) {}\n"),
        ("src/a/y.rs", "use crate::{a::X as Z, error};\npub struct Y(Z);\n"),
        ("src/lib.rs", "pub mod a;\n"),
    ]);
    assert_eq!(
        file_circles(&tree),
        vec![vec!["src/a/x.rs".to_string(), "src/a/y.rs".to_string()]]
    );
    // One way only is no circle.
    let tree = synthetic(&[
        ("src/a/mod.rs", "mod x;\nmod y;\npub use x::X;\n"),
        ("src/a/x.rs", "pub struct X;\n"),
        ("src/a/y.rs", "use super::X;\npub struct Y(X);\n"),
    ]);
    assert!(file_circles(&tree).is_empty());
    // A long function, and a stale allow-list entry.
    let body: String = (0..MAX_FN_LINES)
        .map(|i| format!("    let _x{i} = {i};\n"))
        .collect();
    let tree = synthetic(&[("src/a/mod.rs", &format!("pub fn long() {{\n{body}}}\n"))]);
    assert_eq!(long_function_violations(&tree).len(), 1 + LONG_FUNCTIONS.len());
    // A fat shell file.
    let mut broken = load();
    broken
        .iter_mut()
        .find(|s| s.path == "src/http/mod.rs")
        .unwrap()
        .lines = MAX_SHELL_FILE_LINES + 1;
    assert_eq!(size_violations(&broken).len(), size_violations(&load()).len() + 1);
}

/// A source tree written here (path, text).
fn synthetic(files: &[(&str, &str)]) -> Vec<Source> {
    files
        .iter()
        .map(|(path, text)| {
            let lines: Vec<String> = text.lines().map(str::to_string).collect();
            let n = lines.len();
            Source::of(path.trim_start_matches("src/"), lines, n)
        })
        .collect()
}

/// The README's section between `start` and the next `**` paragraph or heading.
fn readme_section(start: &str) -> String {
    let text = std::fs::read_to_string(root().join("README.md")).unwrap();
    let from = text
        .find(start)
        .unwrap_or_else(|| panic!("README has no `{start}`"));
    let rest = &text[from + start.len()..];
    let end = rest
        .find("\n**")
        .into_iter()
        .chain(rest.find("\n## "))
        .min()
        .unwrap_or(rest.len());
    rest[..end].to_string()
}

/// The top-level entries of `src/` the README must map: its folders and files (lib.rs and main.rs aside).
fn top_entries() -> BTreeSet<String> {
    std::fs::read_dir(root().join("src"))
        .unwrap()
        .map(|e| e.unwrap())
        .map(|e| {
            let name = e.file_name().to_string_lossy().to_string();
            if e.path().is_dir() {
                format!("{name}/")
            } else {
                name
            }
        })
        .filter(|n| n != "lib.rs" && n != "main.rs")
        .collect()
}

#[test]
fn the_readme_code_map_is_the_tree() {
    let map = readme_section("**Code map.**");
    let mut mapped = BTreeSet::new();
    let mut missing = Vec::new();
    for row in map.lines().filter(|l| l.starts_with("| `src/")) {
        let path = row.trim_start_matches("| `").split('`').next().unwrap();
        mapped.insert(path.trim_start_matches("src/").to_string());
        let dir = root().join(path);
        if !dir.exists() {
            missing.push(path.to_string());
            continue;
        }
        // Each file or folder a folder's row names in backticks exists in it.
        let what = row.splitn(3, '|').nth(2).unwrap_or("");
        for name in what.split('`').skip(1).step_by(2) {
            let local = (name.ends_with(".rs") && !name.contains('/'))
                || (name.ends_with('/') && name.matches('/').count() == 1);
            if path.ends_with('/') && local && !name.contains(' ') && !dir.join(name).exists() {
                missing.push(format!("{path}{name}"));
            }
        }
    }
    let unmapped: Vec<String> = top_entries().difference(&mapped).cloned().collect();
    assert!(
        missing.is_empty(),
        "the code map names what the tree does not have: {missing:?}"
    );
    assert!(unmapped.is_empty(), "the code map leaves out: {unmapped:?}");
}

#[test]
fn the_readme_floors_drawing_is_the_layer_rule() {
    let drawing = readme_section("**Bird's-eye view.**");
    let block = drawing.split("```").nth(1).expect("a drawing in a code block");
    let floors: BTreeSet<&str> = ALLOWED.iter().map(|(m, _)| *m).collect();
    // The modules and the floor the drawing puts them on, top floor first: a floor is a line with
    // its label at the left margin and the indented lines under it.
    let mut order: Vec<(usize, String)> = Vec::new();
    let mut floor = 0;
    for line in block.lines().filter(|l| !l.trim().is_empty()) {
        if line.chars().nth(1).is_some_and(|c| c.is_ascii_alphabetic()) {
            floor += 1;
        }
        for word in line.split(|c: char| !(c.is_ascii_alphanumeric() || c == '_' || c == '/')) {
            let m = word.trim_end_matches('/');
            if word.ends_with('/') && floors.contains(m) && !order.iter().any(|o| o.1 == m) {
                order.push((floor, m.to_string()));
            }
        }
    }
    let named: BTreeSet<&str> = order.iter().map(|o| o.1.as_str()).collect();
    // Every folder of src/ is drawn (the one-file modules, error.rs, deadline.rs, testing.rs, are named
    // in the code map).
    let is_folder = |m: &str| root().join("src").join(m).is_dir();
    let left_out: Vec<&&str> = floors
        .iter()
        .filter(|m| !named.contains(**m) && is_folder(m))
        .collect();
    assert!(left_out.is_empty(), "the drawing leaves out {left_out:?}");
    // No module drawn below another uses it.
    let allowed: BTreeMap<&str, &[&str]> = ALLOWED.iter().copied().collect();
    for (i, (f_upper, upper)) in order.iter().enumerate() {
        for (f_lower, lower) in &order[i + 1..] {
            if f_lower == f_upper {
                continue;
            }
            assert!(
                !allowed[lower.as_str()].contains(&upper.as_str()),
                "the drawing puts {lower} below {upper}, but {lower} may use {upper}"
            );
        }
    }
}

#[test]
fn every_source_file_the_readme_names_exists() {
    let text = std::fs::read_to_string(root().join("README.md")).unwrap();
    let mut missing = BTreeSet::new();
    for part in text.split('`').skip(1).step_by(2) {
        let named = part.starts_with("src/") || part.starts_with("tests/");
        if !named || part.contains(' ') || part.contains('*') {
            continue;
        }
        // `tests/x.rs::a_test` names a test in the file (`…` stands for the rest of its name).
        let (file, item) = part.split_once("::").map_or((part, None), |(f, i)| (f, Some(i)));
        let found = match (std::fs::read_to_string(root().join(file)), item) {
            (Ok(code), Some(item)) => {
                let (head, tail) = item.split_once('…').unwrap_or((item, ""));
                code.lines().any(|l| {
                    let name = l
                        .trim_start()
                        .strip_prefix("async fn ")
                        .or(l.trim_start().strip_prefix("fn "));
                    name.and_then(|n| n.split('(').next())
                        .is_some_and(|n| n.starts_with(head) && n.ends_with(tail))
                })
            }
            (Ok(_), None) => true,
            (Err(_), _) => root().join(file).is_dir(),
        };
        if !found {
            missing.insert(part.to_string());
        }
    }
    assert!(
        missing.is_empty(),
        "the README names files or tests the tree does not have: {missing:?}"
    );
}
