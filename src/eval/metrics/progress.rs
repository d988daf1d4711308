//! Ego progress: how far the footprint centre advanced along the route centreline from the
//! first to the last state (clipped at 0), normalised by the best such progress, weighted by
//! NC × DAC, among the plan and the PDM-Closed reference.

use crate::eval::NUM_STATES;
use crate::eval::path::Path;
use crate::geometry::Obb;

/// Below this best progress (m) every plan with NC × DAC > 0 gets EP 1.
pub const PROGRESS_DISTANCE_THRESHOLD: f64 = 5.0;

pub fn raw_progress(route: &Path, footprints: &[Obb; NUM_STATES]) -> f64 {
    let (a, b) = (footprints[0], footprints[NUM_STATES - 1]);
    (route.project([b.cx, b.cy]).s - route.project([a.cx, a.cy]).s).max(0.0)
}

/// EP of a plan from its raw progress, its NC × DAC, and the best weighted progress of the
/// compared set (which includes this plan).
pub fn ego_progress(progress: f64, multiplier: f64, best: f64) -> f64 {
    if best > PROGRESS_DISTANCE_THRESHOLD {
        progress * multiplier / best
    } else if multiplier == 0.0 {
        0.0
    } else {
        1.0
    }
}
