//! The crate's shape, read from its sources: the layers of the lib.rs crate map (no import
//! from a lower layer to a higher one, so no circle between top-level modules), thin commands
//! (`src/cli/` under 2,000 lines, no command importing another), and no function over 150
//! lines. Each failure names the file and line that breaks the rule.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

const CLI_LINES: usize = 2000;
const FUNCTION_LINES: usize = 150;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Every .rs file under `dir`, sorted.
fn rust_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "rs") {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

fn rel(p: &Path) -> String {
    p.strip_prefix(root()).unwrap().display().to_string()
}

/// A line without its `//` comment (strings holding `//` keep what precedes it, which is all
/// an import needs).
fn code(line: &str) -> &str {
    match line.find("//") {
        Some(i) => &line[..i],
        None => line,
    }
}

/// The top-level modules in the crate map's order: the numbered list of lib.rs's doc.
fn layers() -> Vec<String> {
    let lib = std::fs::read_to_string(root().join("src/lib.rs")).unwrap();
    let mut order = Vec::new();
    for line in lib.lines() {
        let Some(item) = line.strip_prefix("//! ") else { continue };
        let item = item.trim_start();
        let Some(dot) = item.find(". `") else { continue };
        if !item[..dot].chars().all(|c| c.is_ascii_digit()) || dot == 0 {
            continue;
        }
        let name = &item[dot + 3..];
        order.push(name[..name.find('`').unwrap()].to_owned());
    }
    let declared: BTreeSet<String> =
        lib.lines().filter_map(|l| l.strip_prefix("pub mod ")).map(|l| l.trim_end_matches(';').to_owned()).collect();
    let listed: BTreeSet<String> = order.iter().cloned().collect();
    assert_eq!(listed.len(), order.len(), "a module is listed twice in lib.rs's crate map: {order:?}");
    assert_eq!(listed, declared, "lib.rs's crate map must list every top-level module, and only those");
    order
}

/// The top-level module a file of src/ belongs to, and its module depth below the crate root.
fn module_of(file: &Path) -> (String, usize) {
    let parts: Vec<String> = file
        .strip_prefix(root().join("src"))
        .unwrap()
        .components()
        .map(|c| c.as_os_str().to_string_lossy().trim_end_matches(".rs").to_owned())
        .collect();
    let depth = parts.len() - usize::from(parts.last().is_some_and(|l| l == "mod"));
    (parts[0].clone(), depth)
}

/// (line number, module) of every reference to a top-level module in `text`, the source of a
/// file `depth` modules below the crate root: `crate::m`, a `super::` chain that climbs to the
/// crate root, and the CLI's macro `fail!`.
fn references(text: &str, depth: usize, modules: &BTreeSet<String>) -> Vec<(usize, String)> {
    let ident = |s: &str| -> String { s.chars().take_while(|c| c.is_ascii_alphanumeric() || *c == '_').collect() };
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = code(line);
        let mut rest = line;
        while let Some(i) = rest.find("crate::") {
            rest = &rest[i + 7..];
            let name = ident(rest);
            if modules.contains(&name) {
                out.push((n + 1, name));
            }
        }
        let mut rest = line;
        while let Some(i) = rest.find("super::") {
            rest = &rest[i..];
            let mut ups = 0;
            while let Some(r) = rest.strip_prefix("super::") {
                ups += 1;
                rest = r;
            }
            let name = ident(rest);
            if ups >= depth && modules.contains(&name) {
                out.push((n + 1, name));
            }
        }
        if line.contains("fail!(") {
            out.push((n + 1, "cli".to_owned()));
        }
    }
    out
}

#[test]
fn no_import_goes_up_the_crate_map_or_round_a_circle() {
    let order = layers();
    let modules: BTreeSet<String> = order.iter().cloned().collect();
    let rank: BTreeMap<&str, usize> = order.iter().enumerate().map(|(i, m)| (m.as_str(), i)).collect();
    let mut edges: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let mut upward = Vec::new();
    for file in rust_files(&root().join("src")) {
        let (from, _) = module_of(&file);
        if !modules.contains(&from) {
            continue; // lib.rs, main.rs
        }
        let (_, depth) = module_of(&file);
        for (line, to) in references(&std::fs::read_to_string(&file).unwrap(), depth, &modules) {
            if to == from {
                continue;
            }
            if rank[to.as_str()] > rank[from.as_str()] {
                upward.push(format!(
                    "{}:{line}: {from} (layer {}) imports {to} (layer {})",
                    rel(&file),
                    rank[from.as_str()],
                    rank[to.as_str()]
                ));
            }
            edges.entry(from.clone()).or_default().insert(to);
        }
    }
    // A circle, named module by module (the layer check implies there is none; this says so
    // plainly should the map itself be bent to allow one).
    let mut circles = Vec::new();
    for start in &order {
        let mut stack = vec![(start.clone(), vec![start.clone()])];
        while let Some((at, path)) = stack.pop() {
            for next in edges.get(&at).into_iter().flatten() {
                if next == start {
                    circles.push(format!("{} -> {start}", path.join(" -> ")));
                } else if !path.contains(next) && rank[next.as_str()] > rank[start.as_str()] {
                    let mut p = path.clone();
                    p.push(next.clone());
                    stack.push((next.clone(), p));
                }
            }
        }
    }
    assert!(circles.is_empty(), "import circles between top-level modules:\n{}", circles.join("\n"));
    assert!(upward.is_empty(), "imports from a lower layer to a higher one:\n{}", upward.join("\n"));
}

#[test]
fn the_study_sits_above_training_and_the_model_and_below_the_commands() {
    let order = layers();
    let at = |m: &str| order.iter().position(|x| x == m).unwrap_or_else(|| panic!("{m} not in the crate map"));
    assert!(at("model") < at("study") && at("train") < at("study") && at("study") < at("cli"), "{order:?}");
}

#[test]
fn commands_are_thin() {
    let files = rust_files(&root().join("src/cli"));
    assert!(files.len() >= 10, "{files:?}");
    let mut sizes: Vec<(usize, String)> =
        files.iter().map(|f| (std::fs::read_to_string(f).unwrap().lines().count(), rel(f))).collect();
    let lines: usize = sizes.iter().map(|s| s.0).sum();
    sizes.sort_unstable_by(|a, b| b.cmp(a));
    let largest: Vec<String> = sizes.iter().take(5).map(|(n, f)| format!("{f} {n}")).collect();
    assert!(
        lines < CLI_LINES,
        "src/cli/ holds {lines} lines (largest: {}); commands parse arguments and call the library (under {CLI_LINES})",
        largest.join(", ")
    );
}

#[test]
fn no_command_imports_another() {
    let cli = root().join("src/cli");
    let files = rust_files(&cli);
    // A command is a module of cli/ with a `run`; the rest (mod.rs, shared helpers) is not.
    let command_of = |f: &Path| -> String {
        let r = f.strip_prefix(&cli).unwrap();
        r.components().next().unwrap().as_os_str().to_string_lossy().trim_end_matches(".rs").to_owned()
    };
    let commands: BTreeSet<String> = files
        .iter()
        .filter(|f| std::fs::read_to_string(f).unwrap().contains("pub fn run("))
        .map(|f| command_of(f))
        .filter(|c| c != "mod")
        .collect();
    assert!(commands.len() >= 10 && commands.contains("train") && commands.contains("bench"), "{commands:?}");
    let mut bad = Vec::new();
    for f in &files {
        let own = command_of(f);
        let nested = f.parent() != Some(cli.as_path());
        for (n, line) in std::fs::read_to_string(f).unwrap().lines().enumerate() {
            let line = code(line);
            for c in commands.iter().filter(|c| **c != own) {
                let direct = !nested && line.contains(&format!("super::{c}::"));
                if direct || line.contains(&format!("crate::cli::{c}::")) || line.contains(&format!("cli::{c}::{{")) {
                    bad.push(format!("{}:{}: {own} imports the command {c}", rel(f), n + 1));
                }
            }
        }
    }
    assert!(
        bad.is_empty(),
        "commands importing commands (share code through the library or cli/mod.rs):\n{}",
        bad.join("\n")
    );
}

/// (line, name, length in lines) of every function in `text` (rustfmt layout: a body closes
/// with a brace at the indentation of its `fn`).
fn functions(text: &str) -> Vec<(usize, String, usize)> {
    let lines: Vec<&str> = text.lines().collect();
    let mut out = Vec::new();
    for (i, line) in lines.iter().enumerate() {
        let t = line.trim_start();
        let t = t.strip_prefix("pub ").or_else(|| t.strip_prefix("pub(crate) ")).unwrap_or(t);
        let t = t.strip_prefix("const ").unwrap_or(t);
        let t = t.strip_prefix("unsafe ").unwrap_or(t);
        let Some(sig) = t.strip_prefix("fn ") else { continue };
        let name: String = sig.chars().take_while(|c| c.is_ascii_alphanumeric() || *c == '_').collect();
        let indent = line.len() - line.trim_start().len();
        // The signature ends at the first line ending in `{` (a body) or `;` (a declaration).
        let Some(open) = (i..lines.len()).find(|&k| {
            let c = code(lines[k]).trim_end();
            c.ends_with('{') || c.ends_with(';') || c.ends_with('}')
        }) else {
            continue;
        };
        if !code(lines[open]).trim_end().ends_with('{') {
            continue; // a declaration, or a body on one line
        }
        let close = format!("{}}}", " ".repeat(indent));
        if let Some(end) = (open + 1..lines.len()).find(|&k| lines[k].trim_end() == close) {
            out.push((i + 1, name, end - i + 1));
        }
    }
    out
}

#[test]
fn no_function_is_over_150_lines() {
    let mut long = Vec::new();
    for file in rust_files(&root().join("src")) {
        let path = rel(&file);
        for (line, name, len) in functions(&std::fs::read_to_string(&file).unwrap()) {
            if len <= FUNCTION_LINES {
                continue;
            }
            long.push(format!("{path}:{line}: fn {name} is {len} lines"));
        }
    }
    assert!(long.is_empty(), "functions over {FUNCTION_LINES} lines:\n{}", long.join("\n"));
}

#[test]
fn the_function_reader_measures_what_rustfmt_writes() {
    let text = "fn a() {\n    let x = 1;\n}\n\nimpl B {\n    pub fn b(\n        x: u8,\n    ) -> u8 {\n        x\n    }\n    fn c(&self) -> u8 { 3 }\n    fn d(&self);\n}\n";
    let f = functions(text);
    assert_eq!(f, vec![(1, "a".into(), 3), (6, "b".into(), 5)]);
}

#[test]
fn the_import_reader_sees_crate_paths_and_climbing_supers() {
    let modules: BTreeSet<String> = ["model", "scene", "train", "cli"].iter().map(|s| s.to_string()).collect();
    let text = "use crate::scene::Sample;\n// use crate::train::x;\nlet p = crate::model::plan::PlanOptions::default();\nuse super::super::train::Event;\nuse super::select::Selection;\nreturn Err(fail!(\"x\"));\n";
    let refs = references(text, 2, &modules);
    assert_eq!(
        refs,
        vec![(1, "scene".into()), (3, "model".into()), (4, "train".into()), (6, "cli".into())],
        "a comment is no import; one `super::` from depth 2 stays inside its module"
    );
}

// ---- circles between the files of one top-level module ----

/// A file's module path below the crate root: src/nn/ops/linear.rs is [nn, ops, linear], a
/// mod.rs is its folder's module, lib.rs and main.rs the root.
fn module_path(file: &Path) -> Vec<String> {
    let mut parts: Vec<String> = file
        .strip_prefix(root().join("src"))
        .unwrap()
        .components()
        .map(|c| c.as_os_str().to_string_lossy().trim_end_matches(".rs").to_owned())
        .collect();
    if parts.last().is_some_and(|l| l == "mod" || l == "lib" || l == "main") {
        parts.pop();
    }
    parts
}

/// The paths a `use` tree names (`a::{b, c::{d, self}}` -> a::b, a::c::d, a::c), each with the
/// name it is bound to (`as` renames).
fn use_paths(tree: &str) -> Vec<(Vec<String>, String)> {
    fn walk(s: &str, prefix: &[String], out: &mut Vec<(Vec<String>, String)>) {
        let s = s.trim();
        if let Some(i) = s.find('{') {
            let head: Vec<String> =
                s[..i].trim().trim_end_matches("::").split("::").filter(|x| !x.is_empty()).map(str::to_owned).collect();
            let mut p = prefix.to_vec();
            p.extend(head);
            let inner = &s[i + 1..s.rfind('}').unwrap_or(s.len())];
            let (mut depth, mut start) = (0, 0);
            for (k, ch) in inner.char_indices() {
                match ch {
                    '{' => depth += 1,
                    '}' => depth -= 1,
                    ',' if depth == 0 => {
                        walk(&inner[start..k], &p, out);
                        start = k + 1;
                    }
                    _ => {}
                }
            }
            walk(&inner[start..], &p, out);
            return;
        }
        if s.is_empty() || s.ends_with('*') {
            return;
        }
        let (path, alias) = match s.split_once(" as ") {
            Some((p, a)) => (p.trim(), Some(a.trim().to_owned())),
            None => (s, None),
        };
        let mut p = prefix.to_vec();
        for seg in path.split("::").map(str::trim).filter(|x| !x.is_empty()) {
            if seg != "self" {
                p.push(seg.to_owned());
            }
        }
        let name = alias.unwrap_or_else(|| p.last().cloned().unwrap_or_default());
        out.push((p, name));
    }
    let mut out = Vec::new();
    walk(tree, &[], &mut out);
    out
}

/// A source with its comments blanked, as (line number, statement or line) pieces: each `use`
/// statement whole (with whether it is a `pub use`), and every other line.
fn pieces(text: &str) -> Vec<(usize, bool, Option<bool>, String)> {
    let mut out = Vec::new();
    let mut pending: Option<(usize, bool, String)> = None;
    for (n, raw) in text.lines().enumerate() {
        let line = code(raw);
        if let Some((start, public, mut s)) = pending.take() {
            s.push(' ');
            s.push_str(line);
            if line.contains(';') {
                out.push((start, true, Some(public), s));
            } else {
                pending = Some((start, public, s));
            }
            continue;
        }
        let t = line.trim_start();
        let (public, rest) = if let Some(r) = t.strip_prefix("pub use ") {
            (true, Some(r))
        } else if let Some(r) = t.strip_prefix("pub(crate) use ") {
            (true, Some(r))
        } else {
            (false, t.strip_prefix("use "))
        };
        match rest {
            Some(r) if r.contains(';') => out.push((n + 1, true, Some(public), r.to_owned())),
            Some(r) => pending = Some((n + 1, public, r.to_owned())),
            None => out.push((n + 1, false, None, line.to_owned())),
        }
    }
    out
}

struct CrateFiles {
    /// Module path -> file.
    files: BTreeMap<Vec<String>, PathBuf>,
    /// Module path -> (name -> the absolute path it re-exports).
    reexports: BTreeMap<Vec<String>, BTreeMap<String, Vec<String>>>,
}

impl CrateFiles {
    fn read() -> Self {
        let mut files = BTreeMap::new();
        for f in rust_files(&root().join("src")) {
            if f.file_name().is_some_and(|n| n == "main.rs") {
                continue;
            }
            files.insert(module_path(&f), f);
        }
        let mut me = Self { files, reexports: BTreeMap::new() };
        let mut reexports = BTreeMap::new();
        for (m, f) in &me.files {
            let text = std::fs::read_to_string(f).unwrap();
            let mut names = BTreeMap::new();
            for (_, is_use, public, s) in pieces(&text) {
                if is_use && public == Some(true) {
                    for (p, name) in use_paths(s.trim_end_matches(';')) {
                        if let Some(abs) = me.absolute(m, &p) {
                            names.insert(name, abs);
                        }
                    }
                }
            }
            reexports.insert(m.clone(), names);
        }
        me.reexports = reexports;
        me
    }

    /// `p` as seen from module `m`, from the crate root (None: another crate's path).
    fn absolute(&self, m: &[String], p: &[String]) -> Option<Vec<String>> {
        let first = p.first()?;
        let (mut base, rest) = match first.as_str() {
            "crate" => (Vec::new(), &p[1..]),
            "self" => (m.to_vec(), &p[1..]),
            "super" => {
                let ups = p.iter().take_while(|s| *s == "super").count();
                (m[..m.len().saturating_sub(ups)].to_vec(), &p[ups..])
            }
            _ => {
                let mut child = m.to_vec();
                child.push(first.clone());
                if !self.files.contains_key(&child) {
                    return None;
                }
                (m.to_vec(), p)
            }
        };
        base.extend(rest.iter().cloned());
        Some(base)
    }

    /// The file that defines what the absolute path `p` names (through re-exports).
    fn resolve(&self, p: &[String], hops: usize) -> Option<&PathBuf> {
        let mut m: Vec<String> = Vec::new();
        for (i, seg) in p.iter().enumerate() {
            let mut child = m.clone();
            child.push(seg.clone());
            if self.files.contains_key(&child) {
                m = child;
                continue;
            }
            if let Some(target) = self.reexports.get(&m).and_then(|r| r.get(seg)).filter(|_| hops < 8) {
                let mut t = target.clone();
                t.extend(p[i + 1..].iter().cloned());
                return self.resolve(&t, hops + 1);
            }
            break;
        }
        self.files.get(&m)
    }

    /// (line, file) of every file of the same top-level module that `file` (module `m`) uses,
    /// in the file's own code (its `#[cfg(test)]` module, at the end by convention, may use
    /// anything).
    fn uses(&self, m: &[String], file: &Path) -> Vec<(usize, PathBuf)> {
        let full = std::fs::read_to_string(file).unwrap();
        let text: String = full.lines().take_while(|l| l.trim() != "#[cfg(test)]").map(|l| format!("{l}\n")).collect();
        let mut paths: Vec<(usize, Vec<String>)> = Vec::new();
        for (n, is_use, public, s) in pieces(&text) {
            if is_use {
                if public != Some(true) {
                    paths.extend(use_paths(s.trim_end_matches(';')).into_iter().map(|(p, _)| (n, p)));
                }
                continue;
            }
            for lead in ["crate::", "super::", "self::"] {
                let mut rest = s.as_str();
                while let Some(i) = rest.find(lead) {
                    let before = rest[..i].chars().last();
                    rest = &rest[i..];
                    let len =
                        rest.find(|c: char| !(c.is_ascii_alphanumeric() || c == '_' || c == ':')).unwrap_or(rest.len());
                    if !before.is_some_and(|c| c.is_ascii_alphanumeric() || c == '_' || c == ':') {
                        let p: Vec<String> =
                            rest[..len].split("::").filter(|x| !x.is_empty()).map(str::to_owned).collect();
                        paths.push((n, p));
                    }
                    rest = &rest[len.max(1)..];
                }
            }
        }
        let mut out = Vec::new();
        for (n, p) in paths {
            let Some(abs) = self.absolute(m, &p) else { continue };
            if abs.first() != m.first() {
                continue;
            }
            if let Some(f) = self.resolve(&abs, 0).filter(|f| f.as_path() != file) {
                out.push((n, f.clone()));
            }
        }
        out
    }
}

/// Every circle of file imports inside one top-level module, as "a.rs:12 -> b.rs:40 -> a.rs".
fn file_circles() -> Vec<String> {
    let krate = CrateFiles::read();
    let mut edges: BTreeMap<PathBuf, BTreeMap<PathBuf, usize>> = BTreeMap::new();
    for (m, f) in &krate.files {
        if m.is_empty() {
            continue;
        }
        for (line, to) in krate.uses(m, f) {
            edges.entry(f.clone()).or_default().entry(to).or_insert(line);
        }
    }
    // The shortest way back to each file, by breadth-first search from it.
    let mut circles = BTreeSet::new();
    for start in edges.keys() {
        let mut prev: BTreeMap<PathBuf, PathBuf> = BTreeMap::new();
        let mut queue = std::collections::VecDeque::from([start.clone()]);
        while let Some(at) = queue.pop_front() {
            for next in edges.get(&at).into_iter().flat_map(|e| e.keys()) {
                if next == start {
                    let mut path = vec![at.clone()];
                    while let Some(p) = prev.get(path.last().unwrap()) {
                        path.push(p.clone());
                    }
                    path.reverse();
                    // One name per circle: rotated to start at its least file.
                    let k = (0..path.len()).min_by_key(|&i| path[i].clone()).unwrap();
                    path.rotate_left(k);
                    let mut s = String::new();
                    for (i, f) in path.iter().enumerate() {
                        let to = &path[(i + 1) % path.len()];
                        s += &format!("{}:{} -> ", rel(f), edges[f][to]);
                    }
                    s += &rel(&path[0]);
                    circles.insert(s);
                } else if next != start && !prev.contains_key(next) {
                    prev.insert(next.clone(), at.clone());
                    queue.push_back(next.clone());
                }
            }
        }
    }
    circles.into_iter().collect()
}

#[test]
fn no_circle_between_the_files_of_a_module() {
    let circles = file_circles();
    assert!(
        circles.is_empty(),
        "import circles between files of one module (file:line of each import):\n{}",
        circles.join("\n")
    );
}

#[test]
fn the_use_reader_expands_trees_and_renames() {
    let got = use_paths("super::{ops::{self, linear::{LinearConfig as L, Kernels}}, Nn}");
    let names: Vec<(String, String)> = got.into_iter().map(|(p, n)| (p.join("::"), n)).collect();
    assert_eq!(
        names,
        vec![
            ("super::ops".into(), "ops".into()),
            ("super::ops::linear::LinearConfig".into(), "L".into()),
            ("super::ops::linear::Kernels".into(), "Kernels".into()),
            ("super::Nn".into(), "Nn".into()),
        ]
    );
}
