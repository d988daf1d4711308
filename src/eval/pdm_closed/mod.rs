//! PDM-Closed, NAVSIM's progress reference and baseline planner (`pdm_closed_planner.py`,
//! `abstract_pdm_closed_planner.py`), built as NAVSIM's metric cache builds it: it sees only the
//! t = 0 detections, forecast at constant velocity (`forecast`); its 15 proposals follow the
//! route centreline and its ±1 m offsets, each driven by IDM (`idm`) towards 0.2 .. 1.0 of the
//! speed limit (15 m/s when the lane has none); each is tracked and scored by the scorer
//! against that forecast, and the best wins (first on ties). The winner is then scored like any
//! plan against the logged future, which is what normalises the plans' EP.
//!
//! v1.1 ranks with the PDMS; v2 ranks with v2's scorer (no history, no extended comfort), so
//! the EPDMS reference can be another proposal (`build_with`).

pub mod forecast;
pub mod idm;

use super::NUM_STATES;
use super::epdms::{EpdmsReference, HumanFilter, MetricsV2, evaluate_v2, evaluate_v2_against, finish_v2};
use super::path::Path;
use super::scene::EvalScene;
use super::score::{Metrics, PlanScore, evaluate, evaluate_against, finish, simulate_plan};
use super::tracker::{SimState, simulate_with};
use crate::scene::sample::{FRAMES_PER_STEP, PLAN_STEPS, Pose};

/// Lateral offsets of the proposal paths, m (left positive); the centreline first.
pub const LATERAL_OFFSETS: [f64; 3] = [0.0, -1.0, 1.0];
/// IDM target speeds as fractions of the speed limit.
pub const SPEED_FRACTIONS: [f64; 5] = [0.2, 0.4, 0.6, 0.8, 1.0];
pub const NUM_PROPOSALS: usize = LATERAL_OFFSETS.len() * SPEED_FRACTIONS.len();
/// Target speed basis when the lane has no speed limit (`fallback_target_velocity`), m/s.
pub const FALLBACK_TARGET: f64 = 15.0;

pub use super::score::Choice;

/// The v1.1 reference (its fields are the v1 choice's), and the v2 one where asked for.
#[derive(Clone, Debug)]
pub struct Reference {
    pub proposal: usize,
    pub plan: [Pose; PLAN_STEPS],
    pub states: [SimState; NUM_STATES],
    pub metrics: Metrics,
    pub epdms: Option<EpdmsReference>,
}

/// Which score (and so which references to build); also `score --metric`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Metric {
    /// NAVSIM v1.1's PDM score: NC · DAC · (5 TTC + 5 EP + 2 Comf) / 12.
    #[default]
    Pdms,
    /// NAVSIM v2's extended PDM score: NC · DAC · DDC · TLC · (5 EP + 5 TTC + 2 LK + 2 HC +
    /// 2 EC) / 16, EC only where the set holds the sample's frame 0.5 s earlier (same log);
    /// the PDMS is computed beside it.
    Epdms,
}

/// The 15 proposals against the forecast `obs`: 41 reference poses each, in NAVSIM's order
/// (path-major).
pub fn proposals(
    scene: &EvalScene,
    obs: &super::observation::Observation,
    ignored_red: &[bool],
) -> Vec<[Pose; NUM_STATES]> {
    let limit =
        if scene.speed_limit > 0.0 && scene.speed_limit.is_finite() { scene.speed_limit } else { FALLBACK_TARGET };
    let targets = SPEED_FRACTIONS.map(|f| f * limit);
    let mut out = Vec::with_capacity(NUM_PROPOSALS);
    for &offset in &LATERAL_OFFSETS {
        let path: Path = if offset == 0.0 { scene.route.clone() } else { scene.route.offset(offset) };
        out.extend(idm::rollouts(&path, scene.init.pose, scene.init.speed, obs, ignored_red, &targets));
    }
    out
}

fn plan_of(poses: &[Pose; NUM_STATES]) -> [Pose; PLAN_STEPS] {
    std::array::from_fn(|i| poses[FRAMES_PER_STEP * (i + 1)])
}

/// The first index of the largest score.
fn argmax(scores: impl Iterator<Item = f64>) -> usize {
    let mut best = (0, f64::NEG_INFINITY);
    for (i, s) in scores.enumerate() {
        if s > best.1 {
            best = (i, s);
        }
    }
    best.0
}

/// Builds the proposals, ranks them against the forecast, and keeps the v1.1 winner.
pub fn build(scene: &EvalScene) -> Reference {
    build_with(scene, Metric::Pdms)
}

/// `build`, with the v2 reference and the human penalty filter too for `Metric::Epdms`.
pub fn build_with(scene: &EvalScene, metric: Metric) -> Reference {
    let (obs, ignored_red) = forecast::forecast(scene);
    let poses = proposals(scene, &obs, &ignored_red);
    let states: Vec<[SimState; NUM_STATES]> =
        poses.iter().map(|p| simulate_with(p, scene.init, scene.options.speed_fit)).collect();
    let v1: Vec<Metrics> = states.iter().map(|s| evaluate_against(scene, &obs, s)).collect();
    let best = v1.iter().map(Metrics::weighted_progress).fold(0.0, f64::max);
    let chosen = argmax(v1.iter().map(|m| finish(m, best).pdms));
    let epdms = (metric == Metric::Epdms).then(|| {
        let v2: Vec<MetricsV2> = states.iter().map(|s| evaluate_v2_against(scene, &obs, s, None)).collect();
        let best = v2.iter().map(MetricsV2::weighted_progress).fold(0.0, f64::max);
        let none = HumanFilter::default();
        let i = argmax(v2.iter().map(|m| finish_v2(m, best, &none).epdms));
        EpdmsReference {
            closed: Choice {
                proposal: i,
                plan: plan_of(&poses[i]),
                states: states[i],
                metrics: evaluate_v2(scene, &states[i]),
            },
            human: HumanFilter::of(scene),
        }
    });
    Reference {
        proposal: chosen,
        plan: plan_of(&poses[chosen]),
        states: states[chosen],
        metrics: evaluate(scene, &states[chosen]),
        epdms,
    }
}

#[cfg(test)]
mod tests {
    use super::idm::{ACCEL_MAX, DECEL_MAX, Leader, MIN_GAP, idm_accel};

    #[test]
    fn idm_cruises_at_target_and_brakes_for_a_close_leader() {
        let far = Leader { progress: 1e6, speed: 10.0, rear: 0.0 };
        assert!(idm_accel(0.0, 10.0, 10.0, &far).abs() < 1e-6);
        assert!((idm_accel(0.0, 0.0, 10.0, &far) - ACCEL_MAX).abs() < 1e-9);
        let close = Leader { progress: 3.0, speed: 0.0, rear: 0.0 };
        assert_eq!(idm_accel(0.0, 10.0, 10.0, &close), -DECEL_MAX);
        // The gap is clamped at the minimum gap: a leader behind the ego acts as one 1 m ahead.
        let behind = Leader { progress: -5.0, speed: 0.0, rear: 0.0 };
        let at_min = Leader { progress: MIN_GAP, speed: 0.0, rear: 0.0 };
        assert_eq!(idm_accel(0.0, 0.0, 10.0, &behind), idm_accel(0.0, 0.0, 10.0, &at_min));
    }
}

/// The PDM score of `plan` on `scene`, EP normalised against PDM-Closed's `reference`.
pub fn score_plan(scene: &EvalScene, reference: &Reference, plan: &[Pose; PLAN_STEPS]) -> PlanScore {
    score_states(scene, reference, &simulate_plan(scene, plan))
}

/// `score_plan` for a plan already simulated.
pub fn score_states(scene: &EvalScene, reference: &Reference, states: &[SimState; NUM_STATES]) -> PlanScore {
    let m = evaluate(scene, states);
    finish(&m, m.weighted_progress().max(reference.metrics.weighted_progress()))
}
