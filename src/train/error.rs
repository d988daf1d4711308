//! What training and post-training report: every failure one line that names its file,
//! setting or step. The run directory's checks, worded for the commands' options, are
//! `run_dir::RunDirError`; the study's failures are `study::StudyError`.

use std::path::{Path, PathBuf};

use crate::eval::scene::SceneError;
use crate::gpu::GpuError;
use crate::model::config::ConfigError;
use crate::model::error::ModelError;
use crate::nn::NnError;
use crate::scene::io::SceneIoError;

use super::run_dir::RunDirError;

#[derive(Debug, thiserror::Error)]
pub enum TrainError {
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
    RunDir(#[from] RunDirError),
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error(
        "variant {variant} is {from} post-trained: train --variant {from}, then `feasibleflow posttrain --model RUN`"
    )]
    PostTrainedByTrain { variant: &'static str, from: &'static str },
    #[error("posttrain writes variant m3 (or m3e)")]
    PostNotM3,
    #[error(
        "{}: trained before the generator EMA (planner checkpoint format 1): it still plans, but cannot be resumed; start a new run",
        .0.display()
    )]
    Format1Resume(PathBuf),
    #[error(
        "{}: a weights-only file (`feasibleflow export`): it has no live weights and no optimizer state, so a run cannot resume from it; plan with it, or resume from the run's own checkpoint",
        .0.display()
    )]
    WeightsResume(PathBuf),
    #[error("{}: its metadata's step '{step}' is not a whole number of updates", path.display())]
    BadStep { path: PathBuf, step: String },
    #[error("{}: variant {from} post-trains into {target}, not {asked}", path.display())]
    PostTargetMismatch { path: PathBuf, from: &'static str, target: &'static str, asked: &'static str },
    #[error(
        "{train} training scenes (after holding out {val} for validation); need at least the batch ({batch}) and the modes ({modes})"
    )]
    TooFewScenes { train: usize, val: usize, batch: usize, modes: usize },
    #[error("{train} training scenes (after {val} held out); need at least post.batch ({batch})")]
    TooFewPostScenes { train: usize, val: usize, batch: usize },
    #[error("{what} needs at least {need} scenes")]
    TooFewToTime { what: &'static str, need: usize },
    #[error("variant {0} has no cross term (a joint variant: m1, m1e, m2, m2e)")]
    NoCrossTerm(&'static str),
    #[error("an expert plan is not finite")]
    ExpertNotFinite,
    #[error("the action {0} is not finite")]
    SourceNotFinite(&'static str),
    #[error("the checkpoint is at step {0}, not at an epoch boundary of this run")]
    NotAtEpochBoundary(u64),
    /// The device failed mid-run; the last epoch's checkpoint, when there is one, is whole.
    #[error("training stopped: {source}{}", kept(checkpoint))]
    Stopped { source: NnError, checkpoint: Option<PathBuf> },
    #[error("{}: its columns are not this run's", .0.display())]
    MetricsColumns(PathBuf),
    #[error("{}: bad row", .0.display())]
    MetricsRow(PathBuf),
    #[error("{}: already post-trained (variant {variant}); post-train its {from} source", path.display())]
    AlreadyPostTrained { path: PathBuf, variant: &'static str, from: &'static str },
    #[error(
        "{}: variant {variant} has no outcome ranker, so no ARR reference; post-training starts from an m2 (or m2e) run",
        path.display()
    )]
    NoArrReference { path: PathBuf, variant: &'static str },
    #[error("posttrain: the network sizes come from the source checkpoint and cannot change")]
    PostSizesFixed,
    #[error("{}: its network sizes differ from the post-training run's", .0.display())]
    SourceSizes(PathBuf),
    #[error("{} was not post-trained from {}", run.display(), source_run.display())]
    NotFromSource { run: PathBuf, source_run: PathBuf },
}

fn kept(checkpoint: &Option<PathBuf>) -> String {
    checkpoint.as_ref().map_or(String::new(), |c| format!("; the last checkpoint ({}) is kept", c.display()))
}

impl TrainError {
    /// An I/O failure on `path`.
    pub fn io(path: &Path) -> impl FnOnce(std::io::Error) -> Self + '_ {
        move |source| TrainError::Io { path: path.to_path_buf(), source }
    }
}
