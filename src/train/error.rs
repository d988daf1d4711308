//! What training, post-training and the ablation study report: every failure one line that
//! names its file, setting or step.

use std::path::{Path, PathBuf};

use crate::eval::scene::SceneError;
use crate::gpu::GpuError;
use crate::model::config::ConfigError;
use crate::model::error::ModelError;
use crate::nn::NnError;
use crate::render::planned::PlannedError;
use crate::scene::io::SceneIoError;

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
    Render(#[from] PlannedError),
    /// A configuration file of a run (or given to one) that does not resolve.
    #[error("{}: {source}", path.display())]
    RunConfig { path: PathBuf, source: ConfigError },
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
    #[error("--out {} is a file, not a run directory", .0.display())]
    OutIsFile(PathBuf),
    #[error("{} is not empty (use --resume to continue the run there, or another --out)", .0.display())]
    NotEmpty(PathBuf),
    #[error(
        "--resume: {} is not the scene set {} was trained on ({recorded}); resume with that set, or train a new run",
        given.display(),
        run.display()
    )]
    OtherScenes { run: PathBuf, given: PathBuf, recorded: String },
    #[error(
        "--scenes {} is not the set {} was trained on ({recorded}); post-training holds out the source's validation scenes, so give it that set",
        given.display(),
        source_run.display()
    )]
    NotSourceScenes { source_run: PathBuf, given: PathBuf, recorded: String },
    #[error("{} holds no scenes", .0.display())]
    NoScenes(PathBuf),
    /// Rendering a set's exact fields failed (`render::bulk::render_set`'s one line).
    #[error("{0}")]
    RenderSet(String),
    #[error("{}: no planner checkpoint there (train one with `feasibleflow train`)", .0.display())]
    NoPlanner(PathBuf),
    #[error(
        "--resume: {} has no checkpoint yet (its run stopped before its first epoch ended); start it again without --resume, which replaces what it left",
        .0.display()
    )]
    NoCheckpointYet(PathBuf),
    #[error("{}: one of a run directory's own files; write the output elsewhere", .0.display())]
    RunsOwnFile(PathBuf),
    #[error("{}: another process is writing this run now (train or posttrain); wait for it, or use another --out", .0.display())]
    Busy(PathBuf),
    #[error("--out {}: its folder {} does not exist (create it first)", out.display(), parent.display())]
    NoParent { out: PathBuf, parent: PathBuf },
    #[error("--resume: {}: {source}", path.display())]
    NoRunConfig { path: PathBuf, source: std::io::Error },
    #[error("--resume uses the run's own {}; {why}", path.display())]
    ResumeChanges { path: PathBuf, why: &'static str },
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
    /// A table of the ablation study that is not what the study writes.
    #[error("{}: not {what}", path.display())]
    NotATable { path: PathBuf, what: &'static str },
    #[error("--set {0}: variant {0} is not in --variants")]
    SetForOtherVariant(&'static str),
    #[error("--variants: {variant} is {from} post-trained, so {from} must come before it")]
    PostBeforeSource { variant: &'static str, from: &'static str },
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
