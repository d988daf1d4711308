//! What the study reports (`ablate`, the demo's planner part, `bench plan`): every failure one
//! line that names its run, file or setting. Training's own failures come through as they are
//! (`TrainError`, `RunDirError`).

use std::path::{Path, PathBuf};

use crate::eval::scene::SceneError;
use crate::gpu::GpuError;
use crate::model::config::ConfigError;
use crate::model::error::ModelError;
use crate::nn::NnError;
use crate::render::planned::PlannedError;
use crate::scene::io::SceneIoError;
use crate::train::TrainError;
use crate::train::run_dir::RunDirError;

#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    #[error(transparent)]
    Train(#[from] TrainError),
    #[error(transparent)]
    RunDir(#[from] RunDirError),
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error(transparent)]
    Nn(#[from] NnError),
    #[error(transparent)]
    Gpu(#[from] GpuError),
    #[error(transparent)]
    Scene(#[from] SceneError),
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    SceneIo(#[from] SceneIoError),
    #[error(transparent)]
    Render(#[from] PlannedError),
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    /// Rendering a set's exact fields failed (`render::bulk::render_set`'s one line).
    #[error("{0}")]
    RenderSet(String),
    /// A table of the ablation study that is not what the study writes.
    #[error("{}: not {what}", path.display())]
    NotATable { path: PathBuf, what: &'static str },
    #[error("--set {0}: variant {0} is not in --variants")]
    SetForOtherVariant(&'static str),
    #[error("--variants: {variant} is {from} post-trained, so {from} must come before it")]
    PostBeforeSource { variant: &'static str, from: &'static str },
    #[error("--source-seeds needs at least one seed")]
    NoSourceSeeds,
    #[error("--train and --test are needed (or --tabulate-only, to tabulate the runs under --out)")]
    NoSets,
    #[error(
        "--train {} and --test {} are the same set: the test set must be held out from training",
        train.display(),
        test.display()
    )]
    SameSet { train: PathBuf, test: PathBuf },
    /// A scene set that does not read (its error's own line after the path).
    #[error("{}: {error}", path.display())]
    Set { path: PathBuf, error: SceneIoError },
    #[error("--train and --test need scenes")]
    EmptySet,
    #[error("--out {} is a file, not a directory", .0.display())]
    OutIsFile(PathBuf),
    #[error(
        "ablate: --out {} is not an ablation folder: it holds {entry} and no {marker}; give a new or empty folder (ablate trains only into one it made)",
        out.display()
    )]
    NotAnAblation { out: PathBuf, entry: String, marker: &'static str },
    /// A run found under --out whose identity is not its job's (or that has none).
    #[error("ablate: run {run} {why}; use --force to retrain it, or another --out{}", more_runs(*more))]
    OtherRun { run: String, why: String, more: usize },
    #[error(
        "ablate: run {run} is post-trained from {source_run}, whose checkpoint is not under --out (its small outputs do not post-train); copy the checkpoint back, or use --force to retrain {source_run} too"
    )]
    NoSourceCheckpoint { run: String, source_run: String },
    #[error(
        "ablate: run {run}'s source {source_run} holds another configuration than the job's (its checkpoint's config); use --force to retrain both"
    )]
    SourceConfig { run: String, source_run: String },
    #[error("ablate: {}: another process is training or testing this run now; wait for it to end", .0.display())]
    Busy(PathBuf),
    #[error("ablate --tabulate-only: no tested run (a <variant>-s<seed>/ folder with eval.csv) of --variants under {}", .0.display())]
    NoRuns(PathBuf),
    #[error("ablate --tabulate-only: run {run} {why}")]
    BadRun { run: String, why: String },
    #[error("ablate --tabulate-only: runs {a} and {b} {why}, so they do not tabulate together")]
    Mixed { a: String, b: String, why: String },
}

fn more_runs(n: usize) -> String {
    match n {
        0 => String::new(),
        1 => " (1 more run is refused too)".into(),
        n => format!(" ({n} more runs are refused too)"),
    }
}

impl StudyError {
    /// An I/O failure on `path`.
    pub fn io(path: &Path) -> impl FnOnce(std::io::Error) -> Self + '_ {
        move |source| StudyError::Io { path: path.to_path_buf(), source }
    }
}

/// Writes `bytes` to `path` whole or not at all.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), StudyError> {
    crate::util::atomic::write_whole(path, bytes).map_err(StudyError::io(path))
}
