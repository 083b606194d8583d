//! The source files as a graph: which file names an item defined in which other file. Paths are
//! read from `use` trees (grouped `use crate::{a, b::c}`, `self`, aliases) and from paths in code
//! (`crate::…`, `super::…`, `self::…`, a child module's name, a name a `use` bound); a name a file
//! re-exports (`pub use x::Y`) resolves to the file that defines it, so `mod.rs` hubs are transparent.
//! A file naming an item of an enclosing module's own file (`super::CellError` in `config/mod.rs`)
//! is not an edge: that is the module tree, where a module keeps the types its files share.

use std::collections::{BTreeMap, BTreeSet};

/// One file as the graph sees it.
pub struct File {
    pub path: String,
    /// Its module path from the crate root (`["http", "routes", "plc"]`; `[]` for lib.rs).
    pub module: Vec<String>,
    /// Items it defines at its top level (fn, struct, enum, trait, type, const, static, macro).
    defines: BTreeSet<String>,
    /// Child modules it declares (`mod x;`).
    children: BTreeSet<String>,
    /// Names its `use` statements bind → the absolute path they name.
    bindings: BTreeMap<String, Vec<String>>,
    /// `use x::*` targets (absolute).
    globs: Vec<Vec<String>>,
    /// Every absolute path the file names, with the line (1-based) it is on.
    refs: Vec<(usize, Vec<String>)>,
}

/// What a path resolves to.
#[derive(Debug, PartialEq)]
enum Target {
    /// A module (its file): naming a module is not a dependency on its items.
    Module(usize),
    /// An item defined in this file.
    Item(usize),
}

/// The code of a line: string and char literals blanked, the `//` comment cut.
pub fn code_of(line: &str) -> String {
    let mut out = String::with_capacity(line.len());
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match c {
            '"' => {
                out.push_str("\"\"");
                while let Some(d) = chars.next() {
                    match d {
                        '\\' => {
                            chars.next();
                        }
                        '"' => break,
                        _ => {}
                    }
                }
            }
            '\'' => {
                // A char literal ('x', '\n', '{'), or a lifetime ('a), which is kept.
                let rest: String = chars.clone().take(3).collect();
                let lit = rest.starts_with('\\') || rest.chars().nth(1) == Some('\'');
                if lit {
                    while let Some(d) = chars.next() {
                        if d == '\\' {
                            chars.next();
                        } else if d == '\'' {
                            break;
                        }
                    }
                    out.push_str("' '");
                } else {
                    out.push(c);
                }
            }
            '/' if chars.peek() == Some(&'/') => break,
            _ => out.push(c),
        }
    }
    out
}

fn ident_char(c: char) -> bool {
    c.is_ascii_alphanumeric() || c == '_'
}

/// The item a top-level line defines, if any (`pub(crate) async fn x`, `struct X<…>`, `macro_rules! m`).
fn defined_name(line: &str) -> Option<String> {
    if line.starts_with(char::is_whitespace) {
        return None;
    }
    let mut words = line.split_whitespace().peekable();
    while let Some(w) = words.peek() {
        if w.starts_with("pub") || ["async", "unsafe", "extern", "\"C\"", "default"].contains(w) {
            words.next();
        } else {
            break;
        }
    }
    let kind = words.next()?;
    let kinds = [
        "fn",
        "struct",
        "enum",
        "trait",
        "type",
        "const",
        "static",
        "union",
        "macro_rules!",
    ];
    if !kinds.contains(&kind) {
        return None;
    }
    let mut name = words.next()?;
    if kind == "const" && name == "fn" {
        name = words.next()?;
    }
    let name: String = name.chars().take_while(|c| ident_char(*c)).collect();
    (!name.is_empty() && name != "_").then_some(name)
}

/// The child module a line declares (`pub mod x;`), if any.
fn declared_child(line: &str) -> Option<String> {
    let t = line.trim();
    let t = t
        .strip_prefix("pub(crate) ")
        .or(t.strip_prefix("pub "))
        .unwrap_or(t);
    let name = t.strip_prefix("mod ")?.strip_suffix(';')?;
    Some(name.trim().to_string())
}

/// A `use` tree expanded into its paths, each with the name it binds (`None` for a glob).
fn expand_use(tree: &str) -> Vec<(Vec<String>, Option<String>)> {
    fn walk(prefix: &[String], s: &str, out: &mut Vec<(Vec<String>, Option<String>)>) {
        let s = s.trim();
        if let Some(open) = s.find('{') {
            let head: Vec<String> = split_path(&s[..open]);
            let inner = &s[open + 1..s.rfind('}').unwrap_or(s.len())];
            let mut base = prefix.to_vec();
            base.extend(head);
            for part in split_top(inner) {
                walk(&base, part, out);
            }
            return;
        }
        let (path, alias) = match s.split_once(" as ") {
            Some((p, a)) => (p, Some(a.trim().to_string())),
            None => (s, None),
        };
        let mut full = prefix.to_vec();
        full.extend(split_path(path));
        if full.last().is_some_and(|l| l == "*") {
            full.pop();
            out.push((full, None));
            return;
        }
        if full.last().is_some_and(|l| l == "self") {
            full.pop();
        }
        let name = alias.or_else(|| full.last().cloned());
        if !full.is_empty() {
            out.push((full, name));
        }
    }
    let mut out = Vec::new();
    walk(&[], tree, &mut out);
    out
}

fn split_path(s: &str) -> Vec<String> {
    s.split("::")
        .map(|p| p.trim().to_string())
        .filter(|p| !p.is_empty())
        .collect()
}

/// `a, b::{c, d}, e` split at the commas outside braces.
fn split_top(s: &str) -> Vec<&str> {
    let (mut out, mut depth, mut start) = (Vec::new(), 0, 0);
    for (i, c) in s.char_indices() {
        match c {
            '{' => depth += 1,
            '}' => depth -= 1,
            ',' if depth == 0 => {
                out.push(&s[start..i]);
                start = i + 1;
            }
            _ => {}
        }
    }
    out.push(&s[start..]);
    out.into_iter().filter(|p| !p.trim().is_empty()).collect()
}

/// The `::` chains in a line of code (`a::b::C`), each with its first segment.
fn chains(code: &str) -> Vec<Vec<String>> {
    let b: Vec<char> = code.chars().collect();
    let (mut out, mut i) = (Vec::new(), 0);
    while i < b.len() {
        if !ident_char(b[i]) || (i > 0 && (ident_char(b[i - 1]) || b[i - 1] == ':')) {
            i += 1;
            continue;
        }
        let mut segs = Vec::new();
        let mut j = i;
        loop {
            let start = j;
            while j < b.len() && ident_char(b[j]) {
                j += 1;
            }
            segs.push(b[start..j].iter().collect::<String>());
            if j + 2 < b.len() && b[j] == ':' && b[j + 1] == ':' && ident_char(b[j + 2]) {
                j += 2;
            } else {
                break;
            }
        }
        if segs.len() > 1 {
            out.push(segs);
        }
        i = j.max(i + 1);
    }
    out
}

impl File {
    /// Reads one file's code (test items already blanked) at module path `module`.
    pub fn read(path: &str, module: Vec<String>, code: &[String]) -> File {
        let mut f = File {
            path: path.to_string(),
            module,
            defines: BTreeSet::new(),
            children: BTreeSet::new(),
            bindings: BTreeMap::new(),
            globs: Vec::new(),
            refs: Vec::new(),
        };
        let lines: Vec<String> = code.iter().map(|l| code_of(l)).collect();
        for l in &lines {
            if let Some(n) = defined_name(l) {
                f.defines.insert(n);
            }
            if let Some(c) = declared_child(l) {
                f.children.insert(c);
            }
        }
        let (mut uses, mut use_lines) = (Vec::new(), BTreeSet::new());
        let mut i = 0;
        while i < lines.len() {
            let t = lines[i].trim_start();
            let t = match t.strip_prefix("pub(") {
                Some(r) => r.split_once(") ").map_or(t, |x| x.1),
                None => t.strip_prefix("pub ").unwrap_or(t),
            };
            let Some(tree) = t.strip_prefix("use ") else {
                i += 1;
                continue;
            };
            let (start, mut text) = (i, tree.to_string());
            while !text.contains(';') && i + 1 < lines.len() {
                i += 1;
                text.push(' ');
                text.push_str(lines[i].trim());
            }
            let tree = text.split(';').next().unwrap_or("");
            for (p, name) in expand_use(tree) {
                uses.push((start + 1, p, name));
            }
            // The statement's lines are read: they are not read again as code.
            use_lines.extend(start + 1..=i + 1);
            i += 1;
        }
        for (line, p, name) in uses {
            let Some(abs) = f.absolute(&p) else { continue };
            match name {
                Some(n) => {
                    f.bindings.insert(n, abs.clone());
                }
                None => f.globs.push(abs.clone()),
            }
            f.refs.push((line, abs));
        }
        for (n, l) in lines.iter().enumerate() {
            if use_lines.contains(&(n + 1)) {
                continue;
            }
            for c in chains(l) {
                if let Some(abs) = f.absolute(&c) {
                    f.refs.push((n + 1, abs));
                }
            }
        }
        f
    }

    /// A path as written in this file, from the crate root; None for another crate's path.
    fn absolute(&self, p: &[String]) -> Option<Vec<String>> {
        let (first, rest) = p.split_first()?;
        let mut base = match first.as_str() {
            "crate" => Vec::new(),
            "self" => self.module.clone(),
            "super" => {
                let mut m = self.module.clone();
                m.pop()?;
                let mut rest = rest;
                while rest.first().is_some_and(|s| s == "super") {
                    m.pop()?;
                    rest = &rest[1..];
                }
                m.extend(rest.iter().cloned());
                return Some(m);
            }
            c if self.children.contains(c) => {
                let mut m = self.module.clone();
                m.push(c.to_string());
                m
            }
            b => self.bindings.get(b)?.clone(),
        };
        base.extend(rest.iter().cloned());
        Some(base)
    }
}

/// The files as a graph: file index → the files whose items it names (with a line for each).
pub struct Graph<'a> {
    pub files: &'a [File],
    by_module: BTreeMap<Vec<String>, usize>,
}

impl<'a> Graph<'a> {
    pub fn new(files: &'a [File]) -> Graph<'a> {
        let by_module = files
            .iter()
            .enumerate()
            .map(|(i, f)| (f.module.clone(), i))
            .collect();
        Graph { files, by_module }
    }

    /// What an absolute path names: the longest module prefix's file, then the item in it (through
    /// re-exports and globs, at most 8 deep).
    fn resolve(&self, path: &[String], depth: usize) -> Option<Target> {
        let k = (0..=path.len())
            .rev()
            .find(|k| self.by_module.contains_key(&path[..*k]))?;
        let file = self.by_module[&path[..k]];
        let Some(name) = path.get(k) else {
            return Some(Target::Module(file));
        };
        let f = &self.files[file];
        if f.defines.contains(name) || depth > 8 {
            return Some(Target::Item(file));
        }
        if let Some(to) = f.bindings.get(name) {
            let mut next = to.clone();
            next.extend(path[k + 1..].iter().cloned());
            return self.resolve(&next, depth + 1).or(Some(Target::Item(file)));
        }
        for g in &f.globs {
            let mut next = g.clone();
            next.extend(path[k..].iter().cloned());
            if let Some(Target::Item(t)) = self.resolve(&next, depth + 1) {
                return Some(Target::Item(t));
            }
        }
        // A macro-made item, an enum variant's path…: the file itself.
        Some(Target::Item(file))
    }

    /// File → the other files whose items it names, each with the first line naming it.
    pub fn edges(&self) -> BTreeMap<usize, BTreeMap<usize, usize>> {
        let mut out: BTreeMap<usize, BTreeMap<usize, usize>> = BTreeMap::new();
        for (i, f) in self.files.iter().enumerate() {
            let e = out.entry(i).or_default();
            for (line, p) in &f.refs {
                if let Some(Target::Item(t)) = self.resolve(p, 0) {
                    // A file naming its parent module's own items (the types a module's files
                    // share, in its mod.rs) is the module tree, not a dependency between files.
                    let ancestor = f.module.starts_with(&self.files[t].module);
                    if t != i && !ancestor {
                        e.entry(t).or_insert(*line);
                    }
                }
            }
        }
        out
    }

    /// File → the top-level modules its paths name (items or modules).
    pub fn modules_named(&self, i: usize) -> Vec<(usize, String)> {
        self.files[i]
            .refs
            .iter()
            .filter_map(|(line, p)| Some((*line, p.first()?.clone())))
            .collect()
    }

    /// The circles of files: each strongly connected set of two or more files (Tarjan), sorted.
    pub fn circles(&self) -> Vec<Vec<String>> {
        let edges = self.edges();
        let n = self.files.len();
        let mut t = Tarjan {
            index: vec![None; n],
            low: vec![0; n],
            on: vec![false; n],
            stack: Vec::new(),
            next: 0,
            out: Vec::new(),
        };
        for v in 0..n {
            if t.index[v].is_none() {
                t.visit(v, &edges);
            }
        }
        let mut out: Vec<Vec<String>> = t
            .out
            .into_iter()
            .map(|c| {
                let mut names: Vec<String> = c.iter().map(|&i| self.files[i].path.clone()).collect();
                names.sort();
                names
            })
            .collect();
        out.sort();
        out
    }
}

struct Tarjan {
    index: Vec<Option<usize>>,
    low: Vec<usize>,
    on: Vec<bool>,
    stack: Vec<usize>,
    next: usize,
    out: Vec<Vec<usize>>,
}

impl Tarjan {
    fn visit(&mut self, v: usize, edges: &BTreeMap<usize, BTreeMap<usize, usize>>) {
        self.index[v] = Some(self.next);
        self.low[v] = self.next;
        self.next += 1;
        self.stack.push(v);
        self.on[v] = true;
        for &w in edges.get(&v).into_iter().flat_map(|e| e.keys()) {
            match self.index[w] {
                None => {
                    self.visit(w, edges);
                    self.low[v] = self.low[v].min(self.low[w]);
                }
                Some(iw) if self.on[w] => self.low[v] = self.low[v].min(iw),
                _ => {}
            }
        }
        if Some(self.low[v]) == self.index[v] {
            let mut c = Vec::new();
            while let Some(w) = self.stack.pop() {
                self.on[w] = false;
                c.push(w);
                if w == v {
                    break;
                }
            }
            if c.len() > 1 {
                self.out.push(c);
            }
        }
    }
}
