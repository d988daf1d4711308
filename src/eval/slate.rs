//! Scoring slates of many scenes: each worker builds a scene's `SceneScorer` (evaluator state
//! and PDM-Closed reference, once) and scores that scene's plans (the oracle selector, the
//! outcome ranker's labels and post-training's exact feedback all score K or 2K + 1 plans per
//! scene). Each plan's EP is normalised against the reference and itself, as for one plan.

use super::batch::{SceneScorer, worker_count};
use super::pdm_closed::Metric;
use super::scene::SceneError;
use super::score::PlanScore;
use crate::scene::sample::{PLAN_STEPS, Pose, Sample};

/// Scores `plans(i)` (any number of plans) on sample i, for every sample, on `threads` workers
/// (0: all cores). Results keep the input order.
pub fn score_slates<F>(samples: &[&Sample], threads: usize, plans: F) -> Result<Vec<Vec<PlanScore>>, SceneError>
where
    F: Fn(usize) -> Vec<[Pose; PLAN_STEPS]> + Sync,
{
    score_slates_with(samples, threads, |i, _| plans(i))
}

/// As `score_slates`, with the scene's scorer at hand to build plans from (the constant-velocity
/// plan, PDM-Closed's reference).
pub fn score_slates_with<F>(samples: &[&Sample], threads: usize, plans: F) -> Result<Vec<Vec<PlanScore>>, SceneError>
where
    F: Fn(usize, &SceneScorer) -> Vec<[Pose; PLAN_STEPS]> + Sync,
{
    let threads = worker_count(threads).min(samples.len().max(1));
    let chunk = samples.len().div_ceil(threads).max(1);
    std::thread::scope(|scope| {
        let handles: Vec<_> = samples
            .chunks(chunk)
            .enumerate()
            .map(|(c, part)| {
                let plans = &plans;
                scope.spawn(move || {
                    part.iter()
                        .enumerate()
                        .map(|(j, sample)| {
                            let scorer = SceneScorer::new(sample, Metric::Pdms)?;
                            Ok(scorer.score(&plans(c * chunk + j, &scorer)))
                        })
                        .collect::<Result<Vec<_>, SceneError>>()
                })
            })
            .collect();
        let mut out = Vec::with_capacity(samples.len());
        for h in handles {
            out.extend(h.join().expect("scoring worker panicked")?);
        }
        Ok(out)
    })
}
