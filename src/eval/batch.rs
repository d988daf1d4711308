//! Scoring many plans per scene and many scenes.
//!
//! `SceneScorer` is the planner's entry point: it builds a scene's evaluator state and its
//! PDM-Closed reference once, then scores any number of plans against them
//! (`score`: PDMS per plan; `score_epdms`: EPDMS per plan, its v2 reference built on first
//! use). It is `Sync`: score one scene's plans from several threads, or many scenes in
//! parallel. `score_samples` scores one plan per sample on all cores, keeping input order.

use std::sync::OnceLock;

use super::NUM_STATES;
use super::epdms::{EpdmsReference, EpdmsScore, score_states_epdms};
use super::pdm_closed::score_states;
use super::pdm_closed::{Metric, Reference, build_with};
use super::scene::{EvalOptions, EvalScene, SceneError};
use super::score::{PlanScore, simulate_plan};
use super::tracker::SimState;
use crate::scene::sample::{PLAN_STEPS, Pose, Sample};

/// One scene, ready to score plans on.
pub struct SceneScorer {
    pub scene: EvalScene,
    pub reference: Reference,
    epdms: OnceLock<EpdmsReference>,
}

impl SceneScorer {
    /// The scene and its v1.1 PDM-Closed reference (add the v2 one now with `Metric::Epdms`).
    pub fn new(sample: &Sample, metric: Metric) -> Result<Self, SceneError> {
        Self::with_options(sample, metric, EvalOptions::default())
    }

    pub fn with_options(sample: &Sample, metric: Metric, options: EvalOptions) -> Result<Self, SceneError> {
        let scene = EvalScene::with_options(sample, options)?;
        let mut reference = build_with(&scene, metric);
        let epdms = OnceLock::new();
        if let Some(r) = reference.epdms.take() {
            let _ = epdms.set(r);
        }
        Ok(Self { scene, reference, epdms })
    }

    /// The v2 reference (PDM-Closed ranked by v2, and the human penalty filter).
    pub fn epdms_reference(&self) -> &EpdmsReference {
        self.epdms.get_or_init(|| {
            build_with(&self.scene, Metric::Epdms).epdms.expect("build_with(Epdms) builds the v2 reference")
        })
    }

    /// The 41 simulated states of `plan`.
    pub fn simulate(&self, plan: &[Pose; PLAN_STEPS]) -> [SimState; NUM_STATES] {
        simulate_plan(&self.scene, plan)
    }

    /// The PDMS of each plan, EP normalised against this scene's PDM-Closed reference.
    pub fn score(&self, plans: &[[Pose; PLAN_STEPS]]) -> Vec<PlanScore> {
        plans.iter().map(|p| score_states(&self.scene, &self.reference, &self.simulate(p))).collect()
    }

    /// The EPDMS of each plan (two-frame extended comfort absent: see `epdms`).
    pub fn score_epdms(&self, plans: &[[Pose; PLAN_STEPS]]) -> Vec<EpdmsScore> {
        let r = self.epdms_reference();
        plans.iter().map(|p| score_states_epdms(&self.scene, r, &self.simulate(p))).collect()
    }
}

/// Which plan to score on a scene (also `score --planner`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum PlanSource {
    /// The logged ego at steps 1..=8.
    Log,
    /// Straight on at the logged speed and heading.
    ConstantVelocity,
    /// PDM-Closed's chosen proposal at steps 1..=8 (v2's choice when scoring the EPDMS).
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

/// The plan `source` gives on `sample` for `metric`.
pub fn plan_of(source: PlanSource, sample: &Sample, scorer: &SceneScorer, metric: Metric) -> [Pose; PLAN_STEPS] {
    match (source, metric) {
        (PlanSource::Log, _) => sample.expert_plan(),
        (PlanSource::ConstantVelocity, _) => constant_velocity_plan(&scorer.scene),
        (PlanSource::PdmClosed, Metric::Pdms) => scorer.reference.plan,
        (PlanSource::PdmClosed, Metric::Epdms) => scorer.epdms_reference().closed.plan,
    }
}

/// One sample's scores: PDMS always, EPDMS when asked for, and the simulated states.
#[derive(Clone, Debug)]
pub struct Scored {
    pub pdms: PlanScore,
    pub epdms: Option<EpdmsScore>,
    pub states: [SimState; NUM_STATES],
}

/// Scores one plan per sample, on `threads` workers (0: all cores).
pub fn score_samples<F>(
    samples: &[Sample],
    threads: usize,
    metric: Metric,
    options: EvalOptions,
    plan: F,
) -> Result<Vec<Scored>, SceneError>
where
    F: Fn(&Sample, &SceneScorer) -> [Pose; PLAN_STEPS] + Sync,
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
                            let scorer = SceneScorer::with_options(sample, metric, options)?;
                            let states = scorer.simulate(&plan(sample, &scorer));
                            let pdms = score_states(&scorer.scene, &scorer.reference, &states);
                            let epdms = (metric == Metric::Epdms)
                                .then(|| score_states_epdms(&scorer.scene, scorer.epdms_reference(), &states));
                            Ok(Scored { pdms, epdms, states })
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
