//! Scoring a whole scene set (`score`): the samples streamed in batches that bound memory, one
//! plan per sample from a table or a built-in planner, PDMS always and EPDMS when asked for
//! (its extended comfort over consecutive samples of a log, once the set is read).

use std::collections::{BTreeMap, HashMap};

use super::batch::{PlanSource, plan_of, score_samples};
use super::csv::CsvPlan;
use super::epdms::{EpdmsScore, Frame, extended_comfort};
use super::pdm_closed::Metric;
use super::scene::{EvalOptions, SceneError};
use super::score::PlanScore;
use super::tracker::SimState;
use crate::scene::Sample;
use crate::scene::commonroad::quality::{SCORE_WARNING_SHARE, expert_off_map};
use crate::scene::io::SceneIoError;

/// Scenes decoded and scored per batch: bounds memory on large sets.
pub const BATCH: usize = 256;

/// Where each sample's plan comes from.
#[derive(Clone, Copy)]
pub enum Plans<'a> {
    /// A trajectory table keyed by set index (`name`: its file, `set`: the scene set's, for
    /// errors).
    Table { name: &'a str, set: &'a str, plans: &'a BTreeMap<u32, CsvPlan> },
    /// A built-in planner.
    Built(PlanSource),
}

/// A set's scores, in sample order.
#[derive(Debug, Default)]
pub struct SetScores {
    pub tokens: Vec<String>,
    pub scores: Vec<PlanScore>,
    /// One per sample with `Metric::Epdms`, else empty.
    pub extended: Vec<EpdmsScore>,
    /// Samples with an expert pose whose centre is off the drivable region.
    pub off_map: usize,
}

impl SetScores {
    /// The warning a set deserves when more than `SCORE_WARNING_SHARE` of its scenes have an
    /// expert pose off the drivable region: then the map, not the planner, bounds DAC and EP.
    pub fn off_map_warning(&self) -> Option<String> {
        let n = self.scores.len();
        (self.off_map as f64 > SCORE_WARNING_SHARE * n as f64).then(|| {
            format!(
                "warning: {} of {n} ({:.1}%) have an expert pose whose centre is off the drivable region: the map lacks where the log drives, so DAC and EP of every planner measure the map there, not the planner",
                crate::util::count(self.off_map, "scene", "scenes"),
                100.0 * self.off_map as f64 / n as f64
            )
        })
    }
}

#[derive(Debug, thiserror::Error)]
pub enum SetError {
    #[error(transparent)]
    Read(#[from] SceneIoError),
    #[error(transparent)]
    Scene(#[from] SceneError),
    #[error("{table}: no plan for scene {index} ('{token}') of {set}")]
    NoPlan { table: String, index: usize, token: String, set: String },
}

/// Scores `samples` (set indices from `first`) with `plans` on `threads` workers; `on_batch(n)`
/// after each batch of n samples.
pub fn score_set(
    samples: impl Iterator<Item = Result<Sample, SceneIoError>>,
    first: usize,
    plans: Plans,
    metric: Metric,
    options: EvalOptions,
    threads: usize,
    mut on_batch: impl FnMut(usize),
) -> Result<SetScores, SetError> {
    let mut out = SetScores::default();
    let mut frames: Vec<(usize, Frame)> = Vec::new();
    let mut samples = samples.peekable();
    while samples.peek().is_some() {
        let start = first + out.tokens.len();
        let batch: Vec<_> = samples.by_ref().take(BATCH).collect::<Result<_, _>>()?;
        out.off_map += batch.iter().filter(|s| expert_off_map(s)).count();
        if let Plans::Table { name, set, plans } = plans
            && let Some(k) = (start..start + batch.len()).find(|k| !plans.contains_key(&(*k as u32)))
        {
            let token = batch[k - start].token.clone();
            return Err(SetError::NoPlan { table: name.to_owned(), index: k, token, set: set.to_owned() });
        }
        // Plans are looked up by set index; `score_samples` hands back the sample it scores.
        let index_of: HashMap<&str, u32> =
            batch.iter().enumerate().map(|(i, s)| (s.token.as_str(), (start + i) as u32)).collect();
        let scored = score_samples(&batch, threads, metric, options, |sample, scorer| match plans {
            Plans::Table { plans, .. } => plans[&index_of[sample.token.as_str()]].plan,
            Plans::Built(src) => plan_of(src, sample, scorer, metric),
        })?;
        on_batch(batch.len());
        for (i, (sample, s)) in batch.into_iter().zip(scored).enumerate() {
            if let (Some(_), Some(source)) = (s.epdms, &sample.source) {
                // Extended comfort reads accelerations and headings only.
                let keep = |x: &SimState| SimState {
                    accel: x.accel,
                    lateral_accel: x.lateral_accel,
                    pose: x.pose,
                    ..Default::default()
                };
                frames.push((
                    start - first + i,
                    Frame { source: source.clone(), states: s.states.iter().map(keep).collect() },
                ));
            }
            out.extended.extend(s.epdms);
            out.scores.push(s.pdms);
            out.tokens.push(sample.token);
        }
    }
    for (i, ec) in extended_comfort(&frames) {
        out.extended[i] = out.extended[i].with_extended_comfort(ec);
    }
    debug_assert!(
        out.extended.is_empty() || out.extended.len() == out.scores.len(),
        "one EPDMS per scene when asked for"
    );
    Ok(out)
}
