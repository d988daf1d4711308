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
