//! The tracker's reference profiles: speed and curvature fitted to a pose sequence by
//! regularised least squares, NAVSIM's (nuPlan's) way (`batch_lqr_utils.py`).
//!
//! With N displacements d_i between N+1 poses at spacing dt and heading h_i:
//! speed: d_i ≈ dt·v_i·(cos h_i, sin h_i), v_i = v_0 + dt·Σ_{j<i} a_j, plus a penalty λ_j on
//! the accelerations (see `SpeedFit`);
//! curvature: Δh_i ≈ dt·v_i·κ_i, κ_i = κ_0 + dt·Σ_{j<i} κ'_j, penalty λ_κ·‖κ'‖² (+ tiny on κ_0).
//! Both normal equations are N×N, symmetric positive definite, solved by Cholesky.

use super::interpolate::wrap_angle;
use crate::scene::sample::Pose;

/// Weight of the speed fit's acceleration penalty (NAVSIM's `jerk_penalty`).
pub const JERK_PENALTY: f64 = 1e-4;

/// The speed fit's penalty on the N-1 accelerations a_0..a_{N-2}.
///
/// NAVSIM means a jerk penalty, Σ (a_{j+1} - a_j)², but its banded difference matrix
/// (`_make_banded_difference_matrix` in `batch_lqr_utils.py`) writes the -1 diagonal over the
/// +1 superdiagonal, so all but its last row are -a_j alone: the penalty it applies is
/// Σ_{j=0}^{N-4} a_j² + (a_{N-2} - a_{N-3})², acceleration size. The benchmark is defined by
/// that code, so `Navsim` (the default) reproduces it; `Jerk` is the penalty it intended.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, clap::ValueEnum)]
pub enum SpeedFit {
    /// NAVSIM's difference matrix (the benchmark): it penalises acceleration size.
    #[default]
    Navsim,
    /// The jerk penalty NAVSIM intended.
    Jerk,
}
/// Weight on curvature rates in the curvature fit.
pub const CURVATURE_RATE_PENALTY: f64 = 1e-2;
/// Weight on the initial curvature: keeps the system definite when the speed is zero.
pub const INITIAL_CURVATURE_PENALTY: f64 = 1e-10;

/// Solves `a x = b` for symmetric positive definite `a` (n×n, row-major), in place: `b`
/// becomes `x`. Returns false when `a` is not numerically definite.
pub fn solve_spd(a: &mut [f64], b: &mut [f64], n: usize) -> bool {
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= a[j * n + k] * a[j * n + k];
        }
        if !(d > 0.0) {
            return false;
        }
        let d = d.sqrt();
        a[j * n + j] = d;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = s / d;
        }
    }
    for i in 0..n {
        let s = b[i] - (0..i).map(|k| a[i * n + k] * b[k]).sum::<f64>();
        b[i] = s / a[i * n + i];
    }
    for i in (0..n).rev() {
        let s = b[i] - (i + 1..n).map(|k| a[k * n + i] * b[k]).sum::<f64>();
        b[i] = s / a[i * n + i];
    }
    true
}

/// `v0 + dt·cumsum(derivatives)`, starting with v0: as long as `derivatives` plus one.
fn integrate(v0: f64, derivatives: &[f64], dt: f64) -> Vec<f64> {
    let mut out = Vec::with_capacity(derivatives.len() + 1);
    out.push(v0);
    let mut v = v0;
    for d in derivatives {
        v += d * dt;
        out.push(v);
    }
    out
}

/// Speed and curvature profiles (N values each) of `poses` (N+1 poses, spacing `dt`).
pub fn fit_speed_and_curvature(poses: &[Pose], dt: f64, fit: SpeedFit) -> (Vec<f64>, Vec<f64>) {
    let n = poses.len() - 1;
    assert!(n >= 2, "profile fit needs at least 3 poses");
    // Speed fit: the unit heading directions make AᵀA depend only on index counts, and Aᵀy on
    // the displacement projected on each heading.
    let proj: Vec<f64> = (0..n)
        .map(|i| {
            let (s, c) = poses[i].heading.sin_cos();
            c * (poses[i + 1].x - poses[i].x) + s * (poses[i + 1].y - poses[i].y)
        })
        .collect();
    let col = |j: usize, i: usize| match j {
        0 => dt,
        _ if j <= i => dt * dt,
        _ => 0.0,
    };
    let mut m = vec![0.0; n * n];
    let mut rhs = vec![0.0; n];
    for j in 0..n {
        for k in j..n {
            // Rows i ≥ max(j, k) contribute; column 0 is dt, the others dt².
            let rows = (n - j.max(k)) as f64;
            let s = rows * if j == 0 { dt } else { dt * dt } * if k == 0 { dt } else { dt * dt };
            m[j * n + k] = s;
            m[k * n + j] = s;
        }
        rhs[j] = (0..n).map(|i| col(j, i) * proj[i]).sum();
    }
    // λ·RᵀR over the accelerations (column j + 1 holds a_j).
    let na = n - 1;
    let mut difference = |j: usize| {
        let (p, q) = (j + 1, j + 2);
        m[p * n + p] += JERK_PENALTY;
        m[q * n + q] += JERK_PENALTY;
        m[p * n + q] -= JERK_PENALTY;
        m[q * n + p] -= JERK_PENALTY;
    };
    match fit {
        SpeedFit::Jerk => (0..na.saturating_sub(1)).for_each(difference),
        SpeedFit::Navsim if na >= 2 => {
            // Rows 0..na-3 of NAVSIM's matrix are -a_j; the last is a_{na-1} - a_{na-2}.
            difference(na - 2);
            for j in 0..na - 2 {
                m[(j + 1) * n + (j + 1)] += JERK_PENALTY;
            }
        }
        SpeedFit::Navsim => {}
    }
    let ok = solve_spd(&mut m, &mut rhs, n);
    assert!(ok, "speed fit normal equations are definite by construction");
    let speed = integrate(rhs[0], &rhs[1..], dt);

    // Curvature fit, with suffix sums of v² for AᵀA.
    let dh: Vec<f64> = (0..n).map(|i| wrap_angle(poses[i + 1].heading - poses[i].heading)).collect();
    let mut suffix = vec![0.0; n + 1];
    for i in (0..n).rev() {
        suffix[i] = suffix[i + 1] + speed[i] * speed[i];
    }
    let mut m = vec![0.0; n * n];
    let mut rhs = vec![0.0; n];
    let (dt2, dt3, dt4) = (dt * dt, dt * dt * dt, dt * dt * dt * dt);
    for j in 0..n {
        for k in j..n {
            let s = match (j, k) {
                (0, 0) => dt2 * suffix[0],
                (0, _) => dt3 * suffix[k],
                _ => dt4 * suffix[k],
            };
            m[j * n + k] = s;
            m[k * n + j] = s;
        }
        let w = if j == 0 { dt } else { dt2 };
        rhs[j] = (j..n).map(|i| w * speed[i] * dh[i]).sum();
        m[j * n + j] += if j == 0 { INITIAL_CURVATURE_PENALTY } else { CURVATURE_RATE_PENALTY };
    }
    let ok = solve_spd(&mut m, &mut rhs, n);
    assert!(ok, "curvature fit normal equations are definite by construction");
    let curvature = integrate(rhs[0], &rhs[1..], dt);
    (speed, curvature)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fits are regularised, so exact profiles come back only to this accuracy.
    const FIT_TOL: f64 = 1e-3;

    #[test]
    fn solve_spd_matches_a_known_solution() {
        let mut a = vec![4.0, 2.0, 0.6, 2.0, 5.0, 1.0, 0.6, 1.0, 3.0];
        let x = [1.0, -2.0, 0.5];
        let mut b: Vec<f64> = (0..3).map(|i| (0..3).map(|k| a[i * 3 + k] * x[k]).sum()).collect();
        assert!(solve_spd(&mut a, &mut b, 3));
        for i in 0..3 {
            assert!((b[i] - x[i]).abs() < 1e-12);
        }
        let mut indefinite = vec![1.0, 2.0, 2.0, 1.0];
        assert!(!solve_spd(&mut indefinite, &mut [0.0, 0.0], 2));
    }

    #[test]
    fn constant_turn_gives_its_speed_and_curvature() {
        // A circle of radius 20 m driven at 8 m/s, 41 poses at 0.1 s.
        let (r, v, dt) = (20.0, 8.0, 0.1);
        let poses: Vec<Pose> = (0..41)
            .map(|k| {
                let th = v * dt * k as f64 / r;
                Pose::new(r * th.sin(), r * (1.0 - th.cos()), th)
            })
            .collect();
        let (speed, curv) = fit_speed_and_curvature(&poses, dt, SpeedFit::Jerk);
        assert_eq!(speed.len(), 40);
        // The chord is shorter than the arc and leans inward by half a step of heading.
        let chord_speed = 2.0 * r * (v * dt / (2.0 * r)).sin() / dt * (v * dt / (2.0 * r)).cos();
        for (s, k) in speed.iter().zip(&curv) {
            assert!((s - chord_speed).abs() < FIT_TOL, "speed {s} vs {chord_speed}");
            assert!((k * s * dt - v * dt / r).abs() < FIT_TOL * dt, "curvature {k}");
        }
    }

    #[test]
    fn braking_profile_is_recovered() {
        let dt = 0.1;
        let mut poses = vec![Pose::default()];
        let (mut x, mut v) = (0.0, 10.0);
        for _ in 0..40 {
            x += v * dt;
            v -= 2.0 * dt;
            poses.push(Pose::new(x, 0.0, 0.0));
        }
        let (speed, curv) = fit_speed_and_curvature(&poses, dt, SpeedFit::Jerk);
        for (i, s) in speed.iter().enumerate() {
            assert!((s - (10.0 - 2.0 * dt * i as f64)).abs() < FIT_TOL, "step {i}: {s}");
        }
        assert!(curv.iter().all(|k| k.abs() < 1e-9));
    }
}
