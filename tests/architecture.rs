//! The layer rules, read from `src/` as text: which module may name which, which external crates
//! live where, no cycles between modules, thin shells, and no `unwrap`/`expect` without a reason.
//! Each rule is a function from the source tree to its violations, so the tests below also show that
//! a broken rule is caught (on a copy of the tree with one violation written in).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The floors, bottom up, and what each module may use (`crate::X`).
const ALLOWED: &[(&str, &[&str])] = &[
    ("error", &[]),
    ("budget", &["error"]),
    ("geometry", &["error"]),
    ("vision", &["error", "geometry"]),
    ("parts", &["error", "geometry"]),
    ("kinematics", &["error", "geometry"]),
    ("fuzzy", &["error"]),
    (
        "calibrate",
        &["error", "budget", "geometry", "vision", "kinematics"],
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
        &["error", "budget", "geometry", "vision", "parts", "config"],
    ),
    (
        "pick",
        &[
            "error",
            "budget",
            "geometry",
            "vision",
            "parts",
            "kinematics",
            "fuzzy",
            "config",
            "perception",
        ],
    ),
    ("sources", &["error", "vision", "config"]),
    ("journal", &["error"]),
    (
        "sim",
        &["error", "geometry", "vision", "parts", "config", "perception"],
    ),
    (
        "api",
        &[
            "error",
            "budget",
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
            "sources",
            "journal",
        ],
    ),
    (
        "http",
        &[
            "error",
            "budget",
            "geometry",
            "vision",
            "parts",
            "kinematics",
            "fuzzy",
            "calibrate",
            "config",
            "perception",
            "pick",
            "sources",
            "api",
            "journal",
        ],
    ),
    (
        "cli",
        &[
            "error",
            "budget",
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
            "sources",
            "api",
            "http",
            "journal",
        ],
    ),
];

/// External crates and the only modules that may name them.
const CRATE_HOMES: &[(&str, &[&str])] = &[
    ("opencv::", &["vision", "calibrate"]),
    ("apriltag::", &["vision", "calibrate"]),
    ("apriltag_sys", &["vision", "calibrate"]),
    ("axum::", &["http"]),
    ("tower::", &["http"]),
    ("hyper::", &["http"]),
    ("hyper_util::", &["http"]),
    ("http_body::", &["http"]),
    ("clap::", &["cli"]),
    ("tokio::", &["http", "cli"]),
    ("tokio_modbus::", &["http"]),
    ("aravis::", &["sources"]),
    ("rusqlite::", &["journal"]),
    ("postgres::", &["journal"]),
];

/// Lines of the shells' files at most, and of `main.rs`.
const MAX_SHELL_FILE_LINES: usize = 600;
const MAX_MAIN_LINES: usize = 60;

struct Source {
    /// Top-level module (`vision` for `src/vision/tags.rs`, `lib`/`main` for those files).
    module: String,
    path: String,
    /// The non-test code: the file with its `#[cfg(test)]` items blanked (line numbers hold).
    code: Vec<String>,
    lines: usize,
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
            let module = rel.split('/').next().unwrap().trim_end_matches(".rs").to_string();
            let text = std::fs::read_to_string(&p).unwrap();
            let all: Vec<String> = text.lines().map(str::to_string).collect();
            Source {
                module,
                path: format!("src/{rel}"),
                lines: all.len(),
                code: without_test_modules(&all),
            }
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

/// A line without its `//` comment (doc links are not dependencies).
fn code_of(line: &str) -> &str {
    match line.find("//") {
        Some(i) => &line[..i],
        None => line,
    }
}

/// `crate::X` names in a line.
fn crate_refs(line: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut rest = code_of(line);
    while let Some(i) = rest.find("crate::") {
        let after = &rest[i + 7..];
        let name: String = after
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect();
        if !name.is_empty() {
            out.push(name);
        }
        rest = after;
    }
    out
}

/// Module → modules it names.
fn graph(srcs: &[Source]) -> BTreeMap<String, BTreeSet<String>> {
    let mut g: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for s in srcs {
        let e = g.entry(s.module.clone()).or_default();
        for l in &s.code {
            for r in crate_refs(l) {
                if r != s.module {
                    e.insert(r);
                }
            }
        }
    }
    g
}

fn layer_violations(srcs: &[Source]) -> Vec<String> {
    let allowed: BTreeMap<&str, &[&str]> = ALLOWED.iter().copied().collect();
    let mut out = Vec::new();
    for s in srcs {
        if s.module == "lib" || s.module == "main" {
            continue;
        }
        let Some(ok) = allowed.get(s.module.as_str()) else {
            out.push(format!(
                "{}: module `{}` has no floor in ALLOWED",
                s.path, s.module
            ));
            continue;
        };
        for (n, l) in s.code.iter().enumerate() {
            for r in crate_refs(l) {
                if r != s.module && !ok.contains(&r.as_str()) {
                    out.push(format!(
                        "{}:{}: `{}` may not use `crate::{r}`",
                        s.path,
                        n + 1,
                        s.module
                    ));
                }
            }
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
        if ["http", "cli"].contains(&s.module.as_str()) && s.lines > MAX_SHELL_FILE_LINES {
            out.push(format!(
                "{}: {} lines (at most {MAX_SHELL_FILE_LINES})",
                s.path, s.lines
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
    assert_eq!(size_violations(&broken).len(), 1);
    // Comments and doc links are not dependencies.
    assert!(crate_refs("/// see [`crate::pick::plan_pick`]").is_empty());
    assert_eq!(
        crate_refs("use crate::vision::{self, GreyImage}; // crate::pick"),
        vec!["vision"]
    );
}
