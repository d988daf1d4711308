//! The action representation: a plan of 8 poses as per-step increments (dx, dy) from the
//! previous pose (the first from the rear axle at t = 0) and the heading, 24 numbers, z-scored per
//! coordinate with statistics of the training set (`ActionNorm`). The increments are what the
//! GMM clusters, what MeanFlow transports, and what Pareto-ReinFlow's Gaussian perturbs (the 16
//! xy coordinates).

use crate::scene::sample::{PLAN_STEPS, Pose};

/// Numbers per step: dx, dy, heading.
pub const PER_STEP: usize = 3;
/// The action's width.
pub const ACTION_DIM: usize = PLAN_STEPS * PER_STEP;
/// Smallest standard deviation a coordinate is divided by (m or rad): a set where a
/// coordinate never varies must not blow up.
pub const STD_FLOOR: f64 = 0.05;

/// Raw (unnormalized) action of a plan.
pub fn raw_action(plan: &[Pose; PLAN_STEPS]) -> [f64; ACTION_DIM] {
    let mut a = [0.0; ACTION_DIM];
    let mut prev = (0.0, 0.0);
    for (k, p) in plan.iter().enumerate() {
        a[PER_STEP * k] = p.x - prev.0;
        a[PER_STEP * k + 1] = p.y - prev.1;
        a[PER_STEP * k + 2] = p.heading;
        prev = (p.x, p.y);
    }
    a
}

/// The plan of a raw action (increments summed).
pub fn poses_of_raw(a: &[f64]) -> [Pose; PLAN_STEPS] {
    let (mut x, mut y) = (0.0, 0.0);
    std::array::from_fn(|k| {
        x += a[PER_STEP * k];
        y += a[PER_STEP * k + 1];
        Pose::new(x, y, a[PER_STEP * k + 2])
    })
}

/// Per-coordinate mean and standard deviation of the training set's raw actions.
#[derive(Clone, Debug, PartialEq)]
pub struct ActionNorm {
    pub mean: [f64; ACTION_DIM],
    pub std: [f64; ACTION_DIM],
}

impl ActionNorm {
    /// Fitted on raw actions (at least one).
    pub fn fit(raw: &[[f64; ACTION_DIM]]) -> Self {
        let n = raw.len().max(1) as f64;
        let mut mean = [0.0; ACTION_DIM];
        for a in raw {
            for (m, v) in mean.iter_mut().zip(a) {
                *m += v / n;
            }
        }
        let mut std = [0.0; ACTION_DIM];
        for a in raw {
            for ((s, v), m) in std.iter_mut().zip(a).zip(&mean) {
                *s += (v - m).powi(2) / n;
            }
        }
        for s in &mut std {
            *s = s.sqrt().max(STD_FLOOR);
        }
        Self { mean, std }
    }

    pub fn normalize(&self, raw: &[f64; ACTION_DIM]) -> [f64; ACTION_DIM] {
        std::array::from_fn(|i| (raw[i] - self.mean[i]) / self.std[i])
    }

    pub fn denormalize(&self, a: &[f64]) -> [f64; ACTION_DIM] {
        std::array::from_fn(|i| a[i] * self.std[i] + self.mean[i])
    }

    /// The plan of a normalized action.
    pub fn poses(&self, a: &[f64]) -> [Pose; PLAN_STEPS] {
        poses_of_raw(&self.denormalize(a))
    }

    /// The normalized action of a plan.
    pub fn action(&self, plan: &[Pose; PLAN_STEPS]) -> [f64; ACTION_DIM] {
        self.normalize(&raw_action(plan))
    }

    /// As a [2, 24] tensor (means, then deviations) for a checkpoint.
    pub fn to_flat(&self) -> Vec<f32> {
        self.mean.iter().chain(&self.std).map(|&v| v as f32).collect()
    }

    pub fn from_flat(v: &[f32]) -> Option<Self> {
        if v.len() != 2 * ACTION_DIM || v.iter().any(|x| !x.is_finite()) || v[ACTION_DIM..].iter().any(|&s| s <= 0.0) {
            return None;
        }
        Some(Self {
            mean: std::array::from_fn(|i| v[i] as f64),
            std: std::array::from_fn(|i| v[ACTION_DIM + i] as f64),
        })
    }
}

/// Average displacement error between two plans (xy of the 8 poses).
pub fn ade(a: &[Pose; PLAN_STEPS], b: &[Pose; PLAN_STEPS]) -> f64 {
    a.iter().zip(b).map(|(p, q)| ((p.x - q.x).powi(2) + (p.y - q.y).powi(2)).sqrt()).sum::<f64>() / PLAN_STEPS as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn actions_round_trip_through_increments_and_normalization() {
        let plan: [Pose; PLAN_STEPS] =
            std::array::from_fn(|k| Pose::new(2.0 * k as f64 + 1.0, 0.1 * (k * k) as f64, 0.05 * k as f64));
        let raw = raw_action(&plan);
        assert_eq!((raw[0], raw[1], raw[2]), (1.0, 0.0, 0.0));
        assert!((raw[3] - 2.0).abs() < 1e-12 && (raw[4] - 0.1).abs() < 1e-12);
        let norm = ActionNorm::fit(&[raw, raw_action(&[Pose::new(0.0, 0.0, 0.0); PLAN_STEPS])]);
        let back = norm.poses(&norm.action(&plan));
        assert!(ade(&back, &plan) < 1e-12);
        assert!(norm.std.iter().all(|&s| s >= STD_FLOOR));
        assert_eq!(
            ActionNorm::from_flat(&norm.to_flat()).unwrap().poses(&norm.action(&plan))[7].x as f32,
            plan[7].x as f32
        );
        assert!(ActionNorm::from_flat(&[0.0; 3]).is_none());
    }
}
