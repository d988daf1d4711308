//! Pareto-ReinFlow's diagonal-Gaussian proxy policy on the action (paper eq.
//! exploration_action): the normalized action's 8 x 2 xy increments are perturbed by
//! sigma (.) eps, the headings are left at the mean. The log-probability over those 16
//! coordinates is nn::ops::policy (the tape's `gaussian_log_prob`); this file is the action
//! layout around it: which columns are xy, on the tape and on the host, and the exploration draw.

use super::action::{ACTION_DIM, PER_STEP};
use crate::nn::{Tape, Var};
use crate::scene::sample::PLAN_STEPS;
use crate::util::Rng;

/// The perturbed coordinates: dx, dy of each of the 8 steps.
pub const XY_COORDS: usize = PLAN_STEPS * 2;

/// The xy increments [N, 16] of actions [N, 24] on the tape (step by step: dx0, dy0, dx1, ...);
/// gradients flow back to the xy columns only.
pub fn xy_columns(t: &mut Tape, action: Var) -> Var {
    let n = t.rows(action);
    let steps = t.reshape(action, n * PLAN_STEPS, PER_STEP);
    let xy = t.columns(steps, 0, 2);
    t.reshape(xy, n, XY_COORDS)
}

/// The xy increments of one normalized action, in `xy_columns`' order.
pub fn xy_of(action: &[f64; ACTION_DIM]) -> [f64; XY_COORDS] {
    std::array::from_fn(|i| action[(i / 2) * PER_STEP + i % 2])
}

/// A training action: the behaviour mean `mu` with sigma (.) eps added to its xy increments,
/// eps ~ N(0, I) drawn in coordinate order from `rng`; the headings stay at the mean.
pub fn explore(mu: &[f64; ACTION_DIM], sigma: &[f64; XY_COORDS], rng: &mut Rng) -> [f64; ACTION_DIM] {
    let mut a = *mu;
    for (i, s) in sigma.iter().enumerate() {
        a[(i / 2) * PER_STEP + i % 2] += s * rng.normal();
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::tape::cpu::{CpuTape, Feed};

    #[test]
    fn xy_columns_on_the_tape_match_the_host_and_pass_gradients_to_xy_only() {
        let rows = 3;
        let actions: Vec<[f64; ACTION_DIM]> =
            (0..rows).map(|r| std::array::from_fn(|j| (100 * r + j) as f64)).collect();
        let mut t = Tape::new();
        let a = t.input_with_grad("action", rows, ACTION_DIM, false);
        let xy = xy_columns(&mut t, a);
        let target = t.input("target", rows, XY_COORDS, false);
        t.regression_loss("probe", xy, target, false, 1.0);
        let t = t.finish().unwrap();
        assert_eq!(t.shape(xy), (rows, XY_COORDS));
        let mut feed = Feed::new();
        feed.set(a, actions.iter().flatten().copied().collect());
        // A target below every value: each xy column gets a non-zero gradient.
        feed.set(target, vec![-1.0; rows * XY_COORDS]);
        let cpu = CpuTape::new(&t);
        let fwd = cpu.forward(&[], &[], &feed, None).unwrap();
        let host: Vec<f64> = actions.iter().flat_map(xy_of).collect();
        assert_eq!(fwd.value(xy), &host[..]);
        // dx0, dy0 of row 0 are columns 0 and 1; heading 0 is column 2.
        assert_eq!(&host[..4], &[0.0, 1.0, 3.0, 4.0]);
        let g = cpu.backward(&[], &[], &fwd, &|_| false);
        for (i, d) in g.nodes[a.index()].iter().enumerate() {
            assert_eq!(*d == 0.0, i % PER_STEP == 2, "column {i}");
        }
    }

    #[test]
    fn exploration_perturbs_xy_by_sigma_times_the_draws() {
        let mu: [f64; ACTION_DIM] = std::array::from_fn(|j| j as f64 * 0.1);
        let sigma: [f64; XY_COORDS] = std::array::from_fn(|i| 0.05 + 0.01 * i as f64);
        let a = explore(&mu, &sigma, &mut Rng::new(5));
        let mut rng = Rng::new(5);
        let (xa, xm) = (xy_of(&a), xy_of(&mu));
        for i in 0..XY_COORDS {
            assert!((xa[i] - xm[i] - sigma[i] * rng.normal()).abs() < 1e-15);
        }
        for k in 0..PLAN_STEPS {
            assert_eq!(a[k * PER_STEP + 2], mu[k * PER_STEP + 2], "heading {k} unchanged");
        }
    }
}
