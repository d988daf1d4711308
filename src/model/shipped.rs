//! The planner this repository ships: the EMA planning weights of one run of the cpu preset on
//! the synthetic protocol's training set, exported weights-only (`feasibleflow export`), with
//! its configuration, the commit and the exact commands that made it in the file's metadata.
//! `assets/planner/README.md` says which run it is and how to rebuild it. `demo` plans with
//! it; `plan`, `eval` and `render --model` read the file like a run directory.

/// The file's name (in `assets/planner/`, and in a demo's output directory).
pub const FILE: &str = "planner.safetensors";

/// The file's bytes, embedded so that `demo` needs no files.
pub const BYTES: &[u8] = include_bytes!("../../assets/planner/planner.safetensors");
