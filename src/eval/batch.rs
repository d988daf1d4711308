//! Scoring many scenes on all cores: each worker builds a scene's evaluator state and its
//! PDM-Closed reference once, then scores the plans asked of it. Results keep input order.

use super::pdm_closed::{Reference, build};
use super::scene::{EvalScene, SceneError};
use super::score::{PlanScore, score_plan};
use crate::scene::model::{PLAN_STEPS, Pose, Sample};

/// Which plan to score on a scene.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlanSource {
    /// The logged ego at steps 1..=8.
    Log,
    /// Straight on at the logged speed and heading.
    ConstantVelocity,
    /// PDM-Closed's chosen proposal at steps 1..=8.
    PdmClosed,
}

/// The constant-velocity plan from the logged start.
pub fn constant_velocity_plan(scene: &EvalScene) -> [Pose; PLAN_STEPS] {
    let p = scene.init.pose;
    let (s, c) = p.heading.sin_cos();
    std::array::from_fn(|i| {
        let d = scene.init.speed * 0.5 * (i + 1) as f64;
        Pose::new(p.x + c * d, p.y + s * d, p.heading)
    })
}

/// The plan `source` gives on `sample`.
pub fn plan_of(source: PlanSource, sample: &Sample, scene: &EvalScene, reference: &Reference) -> [Pose; PLAN_STEPS] {
    match source {
        PlanSource::Log => sample.expert_plan(),
        PlanSource::ConstantVelocity => constant_velocity_plan(scene),
        PlanSource::PdmClosed => reference.plan,
    }
}

/// Scores one plan per sample, on `threads` workers (0: all cores).
pub fn score_samples<F>(samples: &[Sample], threads: usize, plan: F) -> Result<Vec<PlanScore>, SceneError>
where
    F: Fn(&Sample, &EvalScene, &Reference) -> [Pose; PLAN_STEPS] + Sync,
{
    let threads = worker_count(threads).min(samples.len().max(1));
    let chunk = samples.len().div_ceil(threads).max(1);
    std::thread::scope(|scope| {
        let handles: Vec<_> = samples
            .chunks(chunk)
            .map(|part| {
                let plan = &plan;
                scope.spawn(move || {
                    part.iter()
                        .map(|sample| {
                            let scene = EvalScene::new(sample)?;
                            let reference = build(&scene);
                            Ok(score_plan(&scene, &reference, &plan(sample, &scene, &reference)))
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

/// Workers to use: `requested`, or every core when 0.
pub fn worker_count(requested: usize) -> usize {
    if requested > 0 { requested } else { std::thread::available_parallelism().map_or(1, |n| n.get()) }
}
