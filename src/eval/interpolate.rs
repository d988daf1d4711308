//! Plan → 10 Hz reference: the logged start pose at t = 0 followed by the plan's 8 poses at
//! 0.5 s spacing, interpolated linearly in x, y and (unwrapped) heading, as NAVSIM's
//! `InterpolatedTrajectory` does with the initial ego state prepended.

use super::{DT, NUM_STATES};
use crate::scene::sample::{FRAMES_PER_STEP, PLAN_STEPS, Pose};

/// Wraps an angle to [-π, π).
pub fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    (a + PI).rem_euclid(TAU) - PI
}

/// The 41 reference poses of `plan` (ego frame) starting from `start`.
pub fn reference_poses(start: Pose, plan: &[Pose; PLAN_STEPS]) -> [Pose; NUM_STATES] {
    let mut knots = [start; PLAN_STEPS + 1];
    for (i, p) in plan.iter().enumerate() {
        let prev = knots[i].heading;
        knots[i + 1] = Pose { heading: prev + wrap_angle(p.heading - prev), ..*p };
    }
    std::array::from_fn(|k| {
        let (seg, rem) = (k / FRAMES_PER_STEP, k % FRAMES_PER_STEP);
        if seg >= PLAN_STEPS {
            return knots[PLAN_STEPS];
        }
        let w = rem as f64 * DT / (DT * FRAMES_PER_STEP as f64);
        let (a, b) = (knots[seg], knots[seg + 1]);
        let lerp = |u: f64, v: f64| u + w * (v - u);
        Pose::new(lerp(a.x, b.x), lerp(a.y, b.y), lerp(a.heading, b.heading))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn knots_are_hit_and_midpoints_interpolated_across_the_heading_seam() {
        let plan: [Pose; PLAN_STEPS] = std::array::from_fn(|i| {
            let t = 0.5 * (i + 1) as f64;
            Pose::new(3.0 * t, 0.0, wrap_angle(3.0 + 0.2 * t))
        });
        let r = reference_poses(Pose::new(0.0, 0.0, 3.0), &plan);
        assert_eq!(r[0], Pose::new(0.0, 0.0, 3.0));
        for s in 1..=PLAN_STEPS {
            let k = s * FRAMES_PER_STEP;
            assert!((r[k].x - plan[s - 1].x).abs() < 1e-12);
            assert!(wrap_angle(r[k].heading - plan[s - 1].heading).abs() < 1e-12);
        }
        // t = 0.3 s: 60 % of the way to the 0.5 s pose; heading continuous through ±π.
        assert!((r[3].x - 0.9).abs() < 1e-12);
        assert!((r[3].heading - (3.0 + 0.06)).abs() < 1e-12);
        assert!((r[38].heading - (3.0 + 0.2 * 3.8)).abs() < 1e-9);
    }
}
