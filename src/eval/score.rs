//! Scoring, NAVSIM v1.1: simulate a plan, take its metrics against the ground truth, normalise
//! its progress against the PDM-Closed reference, combine:
//! PDMS = NC · DAC · (5·TTC + 5·EP + 2·Comf) / 12 (`pdm_scorer.py`, `pdm_score.py`).

use super::interpolate::reference_poses;
use super::metrics::{areas::ego_areas, comfort::comfort, dac::drivable_area_compliance};
use super::metrics::{nc::no_at_fault_collision, progress, ttc};
use super::observation::Observation;
use super::scene::EvalScene;
use super::tracker::{SimState, simulate_with};
use super::{DT, HORIZON_S, NUM_STATES};
use crate::geometry::{Obb, ego_footprint};
use crate::scene::sample::{PLAN_STEPS, Pose};

pub const TTC_WEIGHT: f64 = 5.0;
pub const EP_WEIGHT: f64 = 5.0;
pub const COMFORT_WEIGHT: f64 = 2.0;

/// A simulated trajectory's metrics before progress normalisation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Metrics {
    pub nc: f64,
    pub dac: f64,
    pub ttc: f64,
    pub comfort: f64,
    /// Route progress of the footprint centre, m, clipped at 0.
    pub progress: f64,
    /// First state index of an at-fault collision / a TTC infraction.
    pub collision_step: Option<usize>,
    pub ttc_step: Option<usize>,
}

impl Metrics {
    /// The multiplicative part, NC × DAC.
    pub fn multiplier(&self) -> f64 {
        self.nc * self.dac
    }
    /// Progress as EP's normaliser counts it.
    pub fn weighted_progress(&self) -> f64 {
        self.progress * self.multiplier()
    }
}

/// One plan's sub-scores, in [0, 1] except `progress` (m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlanScore {
    pub nc: f64,
    pub dac: f64,
    pub ttc: f64,
    pub comfort: f64,
    pub ep: f64,
    pub pdms: f64,
    /// Time to first at-fault collision / TTC infraction over the horizon (1 when none).
    pub cis: f64,
    pub tis: f64,
    pub progress: f64,
}

impl PlanScore {
    /// Mean sub-scores of `scores` in percent, in the paper's column order: NC, DAC, TTC,
    /// Comf., EP, PDMS.
    pub fn means(scores: &[PlanScore]) -> [f64; 6] {
        let n = scores.len().max(1) as f64;
        let m = |f: fn(&PlanScore) -> f64| 100.0 * scores.iter().map(f).sum::<f64>() / n;
        [m(|s| s.nc), m(|s| s.dac), m(|s| s.ttc), m(|s| s.comfort), m(|s| s.ep), m(|s| s.pdms)]
    }
}

/// The ego footprint at every state.
pub fn footprints(states: &[SimState; NUM_STATES]) -> [Obb; NUM_STATES] {
    std::array::from_fn(|k| ego_footprint(states[k].pose))
}

/// The v1.1 metrics of 41 simulated states against `obs` (the ground truth when scoring a plan,
/// PDM-Closed's forecast when it ranks its proposals).
pub fn evaluate_against(scene: &EvalScene, obs: &Observation, states: &[SimState; NUM_STATES]) -> Metrics {
    let footprints = footprints(states);
    let areas = ego_areas(scene, states, &footprints);
    let (nc, collision_step) = no_at_fault_collision(obs, states, &footprints, &areas);
    let (ttc, ttc_step) = ttc::time_to_collision(obs, states, &footprints, &areas, ttc::V1_LAST_STATE);
    Metrics {
        nc,
        dac: drivable_area_compliance(&areas),
        ttc,
        comfort: comfort(states),
        progress: progress::raw_progress(&scene.route, &footprints),
        collision_step,
        ttc_step,
    }
}

/// The v1.1 metrics of 41 simulated states against the ground truth.
pub fn evaluate(scene: &EvalScene, states: &[SimState; NUM_STATES]) -> Metrics {
    evaluate_against(scene, &scene.truth, states)
}

/// Combines metrics into the score, with `best` the largest weighted progress of the set the
/// plan is compared against (itself included).
pub fn finish(m: &Metrics, best: f64) -> PlanScore {
    let ep = progress::ego_progress(m.progress, m.multiplier(), best);
    let weighted =
        (TTC_WEIGHT * m.ttc + EP_WEIGHT * ep + COMFORT_WEIGHT * m.comfort) / (TTC_WEIGHT + EP_WEIGHT + COMFORT_WEIGHT);
    let fraction = |step: Option<usize>| step.map_or(1.0, |k| k as f64 * DT / HORIZON_S);
    PlanScore {
        nc: m.nc,
        dac: m.dac,
        ttc: m.ttc,
        comfort: m.comfort,
        ep,
        pdms: m.multiplier() * weighted,
        cis: fraction(m.collision_step),
        tis: fraction(m.ttc_step),
        progress: m.progress,
    }
}

/// One chosen proposal: its index, plan (steps 1..=8), simulated states and its metrics against
/// the logged future (PDM-Closed's v1 and v2 choices).
#[derive(Clone, Debug)]
pub struct Choice<M> {
    pub proposal: usize,
    pub plan: [Pose; PLAN_STEPS],
    pub states: [SimState; NUM_STATES],
    pub metrics: M,
}

/// Simulates `plan` (ego-frame poses at steps 1..=8) from the logged start.
pub fn simulate_plan(scene: &EvalScene, plan: &[Pose; PLAN_STEPS]) -> [SimState; NUM_STATES] {
    simulate_with(&reference_poses(scene.init.pose, plan), scene.init, scene.options.speed_fit)
}
