//! What a training run reports: its events, the validation of each epoch and the summary at
//! the end; and how the validation scenes are held out and scored.

use super::error::TrainError;
use crate::eval::PlanScore;
use crate::eval::slate::score_slates;
use crate::model::runtime::Model;
use crate::model::select::Selection;
use crate::nn::Nn;
use crate::scene::Sample;

/// What the caller hears about while training runs.
pub enum Event<'a> {
    /// Before the first step: the plan of the run.
    Start { train: usize, val: usize, steps_per_epoch: u64, total_steps: u64, first_step: u64 },
    /// Work between steps (labelling, candidates, validation).
    Phase(&'a str),
    /// Every `log_every` steps: mean losses since the last report.
    Step { step: u64, total: u64, losses: &'a [(String, f32)], steps_per_s: f64 },
    /// After an epoch's validation.
    Epoch { epoch: u64, validation: &'a Validation },
}

/// Mean exact scores of the selected plans on the validation scenes.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Validation {
    pub scenes: usize,
    pub nc: f64,
    pub dac: f64,
    pub ttc: f64,
    pub comfort: f64,
    pub ep: f64,
    pub pdms: f64,
}

impl Validation {
    pub fn of(scores: &[PlanScore]) -> Self {
        let [nc, dac, ttc, comfort, ep, pdms] = PlanScore::means(scores);
        Self { scenes: scores.len(), nc, dac, ttc, comfort, ep, pdms }
    }
}

pub struct Summary {
    /// The step the run started from (the checkpoint's, when it resumed), and where it ended.
    pub first: u64,
    pub steps: u64,
    pub seconds: f64,
    pub last: Validation,
}

/// Training scenes held out for validation: the last `n` of the set (at most a fifth of it).
pub fn split(samples: &[Sample], val_scenes: usize) -> (&[Sample], &[Sample]) {
    let n = val_scenes.min(samples.len() / 5);
    samples.split_at(samples.len() - n)
}

/// Plans the validation scenes `samples` with `selection` (one step, the variant's selector)
/// and scores the picks.
pub fn validate(nn: &Nn, model: &Model, selection: &Selection, samples: &[Sample]) -> Result<Validation, TrainError> {
    if samples.is_empty() {
        return Ok(Validation::default());
    }
    let refs: Vec<&Sample> = samples.iter().collect();
    let p = selection.run(nn, model, &refs, &mut |_| {})?;
    let scores: Vec<PlanScore> = score_slates(&refs, 0, |i| vec![p.plan(i)])?.into_iter().map(|s| s[0]).collect();
    Ok(Validation::of(&scores))
}

/// One line when `train.val_scenes` asks for more held-out scenes than `split` gives (at most a
/// fifth of the set).
pub fn held_out_note(samples: &[Sample], cfg: &crate::model::config::Config) -> Option<String> {
    let held = split(samples, cfg.train.val_scenes).1.len();
    (held < cfg.train.val_scenes).then(|| {
        format!(
            "note: train.val_scenes = {}, but at most a fifth of the set's {} scenes are held out: {held} are",
            cfg.train.val_scenes,
            samples.len()
        )
    })
}
