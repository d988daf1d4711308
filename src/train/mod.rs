//! Training the planner. One loop (`epochs`) owns the run directory (`RunDir`), resumption,
//! the epochs, logging (metrics.csv, losses.png), validation and the atomic checkpoint at every
//! epoch end; what a step does is a `Step`: supervised training (`supervised`: the objective
//! lambda_A L_A + lambda_F L_F + lambda_C L_codec + lambda_S L_sem + lambda_R L_anchor with
//! AdamW, field queries and candidates redrawn per epoch) or Pareto-ReinFlow post-training
//! (`post`). A run resumes exactly from its last checkpoint (everything random is a stream of
//! (seed, epoch or step)).

pub mod data;
pub mod epochs;
pub mod error;
pub mod metrics;
pub mod pareto;
pub mod post;
pub mod probe;
pub mod report;
pub mod run_dir;
pub mod supervised;

use std::path::Path;
use std::time::Instant;

pub use epochs::Step;
pub use error::TrainError;
pub use report::{Event, Summary, Validation, split, validate};
pub use run_dir::{RunClaim, RunDir, RunDirError};
pub use supervised::{CrossTerm, cross_term, time_steps};

use data::salt;
use epochs::Schedule;
use supervised::{Supervised, fresh_model};

use crate::model::config::Config;
use crate::model::runtime::{Model, Progress};
use crate::nn::Nn;
use crate::scene::Sample;

/// Trains on `samples` into `out` (created by the caller), or resumes the run there; with
/// `stop_after = Some(e)` it stops after epoch e (a later `resume` goes on as if it had not).
pub fn run(
    nn: &Nn,
    samples: &[Sample],
    cfg: &Config,
    out: &Path,
    resume: bool,
    stop_after: Option<u64>,
    events: &mut dyn FnMut(Event),
) -> Result<Summary, TrainError> {
    let started = Instant::now();
    if let Some(source) = cfg.variant.post_source() {
        return Err(TrainError::PostTrainedByTrain { variant: cfg.variant.name(), from: source.name() });
    }
    let (train_set, val_set) = split(samples, cfg.train.val_scenes);
    let b = cfg.train.batch;
    if train_set.len() < b.max(cfg.model.modes) {
        return Err(TrainError::TooFewScenes {
            train: train_set.len(),
            val: val_set.len(),
            batch: b,
            modes: cfg.model.modes,
        });
    }
    let run = RunDir::new(out);
    let (model, progress) = if resume {
        check_resumable(&run.checkpoint())?;
        Model::load(nn, &run.checkpoint(), Some(cfg))?
    } else {
        (fresh_model(nn, train_set, cfg)?, Progress::default())
    };
    let history = cfg.train.log_every.max(1) * 2;
    let mut step = Supervised::new(nn, cfg, model, train_set, progress.step, history)?;
    if cfg.train.probe_batches > 0 {
        let prober = probe::Prober::new(nn, &step, cfg.train.probe_batches)?;
        step.set_probe(Box::new(prober));
    }
    let schedule = Schedule {
        train: train_set,
        val: val_set,
        batch: b,
        epochs: cfg.train.epochs as u64,
        log_every: cfg.train.log_every as u64,
        order_seed: cfg.seed ^ salt::ORDER,
        seed: cfg.seed,
        progress,
        resume,
        stop_after,
        started,
    };
    // The optimizer's steps and the EMA live in the store the trainer updates.
    epochs::run(nn, &mut step, schedule, &run, events)
}

/// Refuses to resume a checkpoint from before the generator EMA (format 1: it still plans), a
/// weights-only file (`export`: no live weights, no AdamW moments, which a resumed run would
/// have to make up) and a checkpoint whose step is not a whole number.
pub fn check_resumable(checkpoint: &Path) -> Result<(), TrainError> {
    if Model::format_of(checkpoint)? == 1 {
        return Err(TrainError::Format1Resume(checkpoint.to_path_buf()));
    }
    if Model::is_weights_file(checkpoint)? {
        return Err(TrainError::WeightsResume(checkpoint.to_path_buf()));
    }
    let meta = crate::nn::checkpoint::read_meta(checkpoint)?;
    match meta.get("step") {
        Some(step) if step.parse::<u64>().is_err() => {
            Err(TrainError::BadStep { path: checkpoint.to_path_buf(), step: step.clone() })
        }
        _ => Ok(()),
    }
}
