//! Running the command line from the tests: arguments of mixed kinds, the crate's way of
//! failing (one `error:` line, exit 1), what a run left on disk, small inputs.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_feasibleflow"))
}

pub fn workdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ff-hard-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A command-line argument from a string or a path.
pub trait Arg {
    fn arg(&self) -> String;
}

impl Arg for str {
    fn arg(&self) -> String {
        self.to_owned()
    }
}

impl<T: Arg + ?Sized> Arg for &T {
    fn arg(&self) -> String {
        (**self).arg()
    }
}

impl Arg for String {
    fn arg(&self) -> String {
        self.clone()
    }
}

impl Arg for Path {
    fn arg(&self) -> String {
        self.to_str().unwrap().to_owned()
    }
}

impl Arg for PathBuf {
    fn arg(&self) -> String {
        self.as_path().arg()
    }
}

/// Arguments of mixed kinds as strings.
#[allow(unused_macros)]
macro_rules! args {
    ($($x:expr),* $(,)?) => { vec![$(Arg::arg(&$x)),*] };
}

pub fn run(args: &[String]) -> Output {
    bin().args(args).output().unwrap()
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The command failed as the crate's commands must: exit 1, one `error:` line, no panic.
#[track_caller]
pub fn assert_refused(o: &Output, expect: &str) {
    let err = stderr(o);
    let errors: Vec<&str> = err.lines().filter(|l| l.starts_with("error:")).collect();
    assert_eq!(o.status.code(), Some(1), "exit status: {err}");
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(errors.len(), 1, "one error line: {err}");
    assert!(errors[0].contains(expect), "expected '{expect}' in: {err}");
}

/// Names in `dir` (recursively), sorted: what a run left behind.
pub fn listing(dir: &Path) -> Vec<String> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            out.push(p.strip_prefix(dir).unwrap().display().to_string());
            if p.is_dir() && !p.is_symlink() {
                stack.push(p);
            }
        }
    }
    out.sort();
    out
}

pub fn gen_set(path: &Path, scenes: usize) {
    let o = run(&args!["gen", "--scenes", &scenes.to_string(), "--seed", "4", "--out", path]);
    assert!(o.status.success(), "{}", stderr(&o));
}

/// A fresh work directory holding `set.mcap`, a generated set of `scenes` scenes.
pub fn with_set(name: &str, scenes: usize) -> (PathBuf, PathBuf) {
    let d = workdir(name);
    let set = d.join("set.mcap");
    gen_set(&set, scenes);
    (d, set)
}

pub fn queries(path: &Path, rows: &[(u32, u8, f64, f64, f64)]) {
    let mut t = String::from("scene,step,x,y,heading\n");
    for (scene, step, x, y, h) in rows {
        t += &format!("{scene},{step},{x},{y},{h}\n");
    }
    std::fs::write(path, t).unwrap();
}

pub fn pngs(dir: &Path) -> Vec<String> {
    listing(dir).into_iter().filter(|n| n.ends_with(".png")).collect()
}
