//! Data quality of imported samples: how often the recorded (expert) ego footprint is off the
//! drivable region or overlaps another agent's box. With NGSIM this measures how well the
//! OpenStreetMap lanelets line up with the video-tracked positions, and the tracking noise.

use crate::geometry::{Obb, Region, ego_footprint};
use crate::scene::sample::{PLAN_STEPS, Point, Sample, frame_of_step};

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Quality {
    /// Expert poses checked (plan steps 1..=8 of every sample).
    pub poses: usize,
    /// Poses with a footprint corner outside the drivable region.
    pub off_drivable: usize,
    /// Poses whose footprint overlaps an agent's box at that frame.
    pub overlaps_agent: usize,
    /// Samples with at least one such pose.
    pub flagged_samples: usize,
    pub samples: usize,
}

impl Quality {
    pub fn add(&mut self, o: &Quality) {
        self.poses += o.poses;
        self.off_drivable += o.off_drivable;
        self.overlaps_agent += o.overlaps_agent;
        self.flagged_samples += o.flagged_samples;
        self.samples += o.samples;
    }

    pub fn share(n: usize, of: usize) -> f64 {
        if of == 0 { 0.0 } else { n as f64 / of as f64 }
    }
}

/// A set whose expert poses have their centre off the drivable region in more than this share
/// of its samples is scored with a warning: DAC and EP of every planner are then bounded by the
/// map there, not by the planner (`score`).
pub const SCORE_WARNING_SHARE: f64 = 0.05;

/// Whether any expert pose (plan steps 1..=8) of `sample` has its footprint centre off the
/// drivable region: the map lacks where the recording drives.
pub fn expert_off_map(sample: &Sample) -> bool {
    let region = Region::new(&sample.map.drivable);
    (1..=PLAN_STEPS).any(|step| {
        let fp = ego_footprint(sample.ego[frame_of_step(step)].pose);
        !region.contains([fp.cx, fp.cy])
    })
}

/// Separating-axis test of two oriented boxes (touching counts as overlapping).
pub fn overlaps(a: &Obb, b: &Obb) -> bool {
    let (ca, cb) = (a.corners(), b.corners());
    let axes = [a.heading, a.heading + std::f64::consts::FRAC_PI_2, b.heading, b.heading + std::f64::consts::FRAC_PI_2];
    axes.iter().all(|h| {
        let (s, c) = h.sin_cos();
        let proj = |p: &Point| c * p[0] + s * p[1];
        let range =
            |cs: &[Point; 4]| cs.iter().map(proj).fold((f64::MAX, f64::MIN), |(lo, hi), v| (lo.min(v), hi.max(v)));
        let ((alo, ahi), (blo, bhi)) = (range(&ca), range(&cb));
        alo <= bhi && blo <= ahi
    })
}

pub fn check(sample: &Sample) -> Quality {
    let region = Region::new(&sample.map.drivable);
    let mut q = Quality { samples: 1, ..Quality::default() };
    for step in 1..=PLAN_STEPS {
        let frame = frame_of_step(step);
        let fp = ego_footprint(sample.ego[frame].pose);
        q.poses += 1;
        if !fp.corners().iter().all(|c| region.contains(*c)) {
            q.off_drivable += 1;
        }
        let hit = sample
            .agents
            .iter()
            .filter_map(|a| a.at(frame).map(|s| Obb::centered(s.pose, a.length, a.width)))
            .any(|b| overlaps(&fp, &b));
        if hit {
            q.overlaps_agent += 1;
        }
    }
    q.flagged_samples = usize::from(q.off_drivable + q.overlaps_agent > 0);
    q
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::sample::Pose;

    #[test]
    fn boxes_overlap_only_when_no_axis_separates_them() {
        let a = Obb::centered(Pose::new(0.0, 0.0, 0.0), 4.0, 2.0);
        let near = Obb::centered(Pose::new(3.9, 0.0, 0.0), 4.0, 2.0);
        let apart = Obb::centered(Pose::new(4.1, 0.0, 0.0), 4.0, 2.0);
        // Rotated 45°, its corner reaches 2.0 + 1.5·√2 ≈ 4.12 along x from a's centre.
        let diag = Obb::centered(Pose::new(4.1, 0.0, std::f64::consts::FRAC_PI_4), 3.0, 3.0);
        let diag_far = Obb::centered(Pose::new(4.2, 0.0, std::f64::consts::FRAC_PI_4), 3.0, 3.0);
        assert!(overlaps(&a, &near));
        assert!(!overlaps(&a, &apart));
        assert!(overlaps(&a, &diag));
        assert!(!overlaps(&a, &diag_far));
    }
}
