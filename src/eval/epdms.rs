//! NAVSIM v2's extended score (EPDMS; `pdm_scorer.py` and `pdm_scorer.yaml` on the main
//! branch, `pdm_score.py`, `run_pdm_score_one_stage.py`):
//!
//! EPDMS = NC · DAC · DDC · TLC · (5·EP + 5·TTC + 2·LK + 2·HC + 2·EC) / 16,
//!
//! with EC (two-frame extended comfort) and its weight dropped where the sample has no frame
//! 0.5 s before it in the same log. Against v1: driving direction (DDC) and traffic light (TLC)
//! compliance multiply; lane keeping (LK) and history comfort (HC, v2 comfort on the logged
//! past followed by the plan) replace comfort; TTC checks states 0..=31; EP is the plan's raw
//! progress over the best weighted one, clipped to [0, 1] (1 for all when that best is under
//! 5 m). The human penalty filter scores the logged expert alone: every sub-score it fails
//! (scores 0) counts as 1 for the plan, and the product and the weighted sum are rebuilt from
//! the filtered sub-scores. PDM-Closed ranks its proposals with this scorer too (no EC, no HC).

use std::collections::BTreeMap;

use super::metrics::areas::{centre_areas, ego_areas};
use super::metrics::comfort::comfort_violations_v2;
use super::metrics::comfort::two_frame_extended_comfort;
use super::metrics::driving_direction::driving_direction_compliance;
use super::metrics::lane_keeping::lane_keeping;
use super::metrics::traffic_light::traffic_light_compliance;
use super::metrics::{dac::drivable_area_compliance, nc::no_at_fault_collision, progress, ttc};
use super::observation::Observation;
use super::scene::EvalScene;
use super::score::{Choice, footprints, simulate_plan};
use super::tracker::SimState;
use super::{DT, NUM_STATES};
use crate::scene::sample::{LogTime, PLAN_STEPS, Pose};

pub const EP_WEIGHT: f64 = 5.0;
pub const TTC_WEIGHT: f64 = 5.0;
pub const LK_WEIGHT: f64 = 2.0;
pub const HC_WEIGHT: f64 = 2.0;
pub const EC_WEIGHT: f64 = 2.0;
/// Consecutive frames of a log are at most this far apart (`infer_start_adjacent_mapping`), s.
pub const ADJACENT_FRAME_GAP: f64 = 0.55;

/// A simulated trajectory's v2 metrics before progress normalisation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MetricsV2 {
    pub nc: f64,
    pub dac: f64,
    pub ddc: f64,
    pub tlc: f64,
    pub ttc: f64,
    pub lk: f64,
    pub hc: f64,
    /// Raw route progress, m.
    pub progress: f64,
}

impl MetricsV2 {
    pub fn multiplier(&self) -> f64 {
        self.nc * self.dac * self.ddc * self.tlc
    }
    pub fn weighted_progress(&self) -> f64 {
        self.progress * self.multiplier()
    }
}

/// One plan's EPDMS and sub-scores (after the human penalty filter).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpdmsScore {
    pub nc: f64,
    pub dac: f64,
    pub ddc: f64,
    pub tlc: f64,
    pub ep: f64,
    pub ttc: f64,
    pub lk: f64,
    pub hc: f64,
    /// Two-frame extended comfort, where the sample has a previous frame.
    pub ec: Option<f64>,
    pub epdms: f64,
    pub progress: f64,
}

impl EpdmsScore {
    fn combine(&mut self) {
        let mult = self.nc * self.dac * self.ddc * self.tlc;
        let (mut sum, mut weights) = (
            EP_WEIGHT * self.ep + TTC_WEIGHT * self.ttc + LK_WEIGHT * self.lk + HC_WEIGHT * self.hc,
            EP_WEIGHT + TTC_WEIGHT + LK_WEIGHT + HC_WEIGHT,
        );
        if let Some(ec) = self.ec {
            sum += EC_WEIGHT * ec;
            weights += EC_WEIGHT;
        }
        self.epdms = mult * sum / weights;
    }

    /// The score with the two-frame extended comfort `ec` added.
    pub fn with_extended_comfort(mut self, ec: f64) -> Self {
        self.ec = Some(ec);
        self.combine();
        self
    }
}

/// Which of the logged expert's v2 sub-scores are 0 (NC, DAC, DDC, TLC, EP, TTC, LK, HC).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct HumanFilter {
    pub zero: [bool; 8],
}

impl HumanFilter {
    /// Scores the logged expert alone, without history (as `pdm_score.py` does for the filter).
    pub fn of(scene: &EvalScene) -> Self {
        let states = simulate_plan(scene, &scene.expert_plan);
        let m = evaluate_v2_against(scene, &scene.truth, &states, None);
        let ep = progress::ego_progress_v2(m.progress, m.weighted_progress());
        let values = [m.nc, m.dac, m.ddc, m.tlc, ep, m.ttc, m.lk, m.hc];
        Self { zero: values.map(|v| v == 0.0) }
    }
}

/// The v2 metrics of 41 states against `obs`; `history` (the logged past) pads history comfort,
/// which is 1 without it.
pub fn evaluate_v2_against(
    scene: &EvalScene,
    obs: &Observation,
    states: &[SimState; NUM_STATES],
    history: Option<&[SimState]>,
) -> MetricsV2 {
    let footprints = footprints(states);
    let areas = ego_areas(scene, states, &footprints);
    let centre = centre_areas(scene, &footprints);
    let in_intersection = centre.map(|c| c.0);
    let hc = match history {
        Some(h) => {
            let padded: Vec<SimState> = h.iter().chain(states.iter()).copied().collect();
            if comfort_violations_v2(&padded).is_empty() { 1.0 } else { 0.0 }
        }
        None => 1.0,
    };
    MetricsV2 {
        nc: no_at_fault_collision(obs, states, &footprints, &areas).0,
        dac: drivable_area_compliance(&areas),
        ddc: driving_direction_compliance(&footprints, &centre),
        tlc: traffic_light_compliance(obs, &footprints),
        ttc: ttc::time_to_collision(obs, states, &footprints, &areas, ttc::V2_LAST_STATE).0,
        lk: lane_keeping(&scene.route, &footprints, &in_intersection),
        hc,
        progress: progress::raw_progress(&scene.route, &footprints),
    }
}

/// The v2 metrics of a plan's states against the ground truth, with history comfort.
pub fn evaluate_v2(scene: &EvalScene, states: &[SimState; NUM_STATES]) -> MetricsV2 {
    evaluate_v2_against(scene, &scene.truth, states, Some(&scene.history))
}

/// The EPDMS without EC (`_aggregate_pdm_scores`), with `best` the largest weighted progress
/// of the compared set, after the human penalty filter.
pub fn finish_v2(m: &MetricsV2, best: f64, human: &HumanFilter) -> EpdmsScore {
    let ep = progress::ego_progress_v2(m.progress, best);
    let mut v = [m.nc, m.dac, m.ddc, m.tlc, ep, m.ttc, m.lk, m.hc];
    for (x, zero) in v.iter_mut().zip(human.zero) {
        if zero {
            *x = 1.0;
        }
    }
    let [nc, dac, ddc, tlc, ep, ttc, lk, hc] = v;
    let mut s = EpdmsScore { nc, dac, ddc, tlc, ep, ttc, lk, hc, ec: None, epdms: 0.0, progress: m.progress };
    s.combine();
    s
}

/// What a plan's EPDMS is normalised and filtered with: v2's PDM-Closed and the expert's zeros.
#[derive(Clone, Debug)]
pub struct EpdmsReference {
    pub closed: Choice<MetricsV2>,
    pub human: HumanFilter,
}

/// The EPDMS of `plan` on `scene` (EC absent: it needs the previous frame's plan).
pub fn score_plan_epdms(scene: &EvalScene, reference: &EpdmsReference, plan: &[Pose; PLAN_STEPS]) -> EpdmsScore {
    score_states_epdms(scene, reference, &simulate_plan(scene, plan))
}

/// `score_plan_epdms` for a plan already simulated.
pub fn score_states_epdms(
    scene: &EvalScene,
    reference: &EpdmsReference,
    states: &[SimState; NUM_STATES],
) -> EpdmsScore {
    let m = evaluate_v2(scene, states);
    finish_v2(&m, m.weighted_progress().max(reference.closed.metrics.weighted_progress()), &reference.human)
}

/// What extended comfort needs of a scored sample: where it comes from and its plan's states.
pub struct Frame {
    pub source: LogTime,
    pub states: Vec<SimState>,
}

/// Two-frame extended comfort for every sample whose log holds a frame within
/// `ADJACENT_FRAME_GAP` before it (`infer_start_adjacent_mapping`: consecutive samples of a log
/// by time). Returns (index, EC).
pub fn extended_comfort(frames: &[(usize, Frame)]) -> Vec<(usize, f64)> {
    let mut by_log: BTreeMap<&str, Vec<&(usize, Frame)>> = BTreeMap::new();
    for f in frames {
        by_log.entry(f.1.source.log.as_str()).or_default().push(f);
    }
    let mut out = Vec::new();
    for group in by_log.values_mut() {
        group.sort_by(|a, b| a.1.source.time.total_cmp(&b.1.source.time));
        for w in group.windows(2) {
            let (prev, cur) = (&w[0].1, &w[1].1);
            let gap = cur.source.time - prev.source.time;
            let steps = (gap / DT).round() as usize;
            if gap.abs() <= ADJACENT_FRAME_GAP && steps > 0 {
                out.push((w[1].0, two_frame_extended_comfort(&cur.states, &prev.states, steps)));
            }
        }
    }
    out
}
