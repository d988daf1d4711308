//! Comfort, NAVSIM's way: every signal is Savitzky–Golay filtered with the window equal to the
//! whole 41-state series, which (scipy's edge mode fits the first and last window) is one
//! global least-squares polynomial evaluated at every state. Bounds are strict, at all states:
//! longitudinal acceleration (quadratic fit) in (-4.05, 2.40) m/s²; |jerk| < 8.37 and
//! |longitudinal jerk| < 4.13 m/s³ (derivative of that fit); |yaw rate| < 0.95 rad/s (quadratic
//! fit of the unwrapped heading, first derivative); |yaw acceleration| < 1.93 rad/s² (cubic
//! fit, second derivative). The two jerks differentiate NAVSIM's default-window (8, quadratic)
//! filtered acceleration instead, so that short filter is reproduced too, scipy's alignment
//! included (see `short_filter`). NAVSIM's bicycle reports zero lateral acceleration, so its lateral
//! bound (4.89 m/s²) can never bind and the acceleration magnitude is |longitudinal|; this
//! follows it rather than inventing a lateral signal NAVSIM does not score.

use std::sync::OnceLock;

use crate::eval::interpolate::wrap_angle;
use crate::eval::profile::solve_spd;
use crate::eval::tracker::SimState;
use crate::eval::{DT, NUM_STATES};

pub const MIN_LON_ACCEL: f64 = -4.05;
pub const MAX_LON_ACCEL: f64 = 2.40;
pub const MAX_ABS_LAT_ACCEL: f64 = 4.89;
pub const MAX_ABS_JERK: f64 = 8.37;
pub const MAX_ABS_LON_JERK: f64 = 4.13;
pub const MAX_ABS_YAW_RATE: f64 = 0.95;
pub const MAX_ABS_YAW_ACCEL: f64 = 1.93;

const MID: f64 = (NUM_STATES - 1) as f64 / 2.0;

/// Least-squares fit of a polynomial of degree `D - 1` to 41 equally spaced samples, in the
/// scaled abscissa u = (i - 20) / 20 for conditioning.
struct PolyFit<const D: usize> {
    /// Rows: coefficient j as a linear functional of the samples.
    pinv: [[f64; NUM_STATES]; D],
}

impl<const D: usize> PolyFit<D> {
    fn new() -> Self {
        let u = |i: usize| (i as f64 - MID) / MID;
        let mut pinv = [[0.0; NUM_STATES]; D];
        for i in 0..NUM_STATES {
            // Column i of (VᵀV)⁻¹Vᵀ is (VᵀV)⁻¹ v_i.
            let mut gram = vec![0.0; D * D];
            for r in 0..D {
                for c in 0..D {
                    gram[r * D + c] = (0..NUM_STATES).map(|m| u(m).powi((r + c) as i32)).sum();
                }
            }
            let mut col: Vec<f64> = (0..D).map(|r| u(i).powi(r as i32)).collect();
            let ok = solve_spd(&mut gram, &mut col, D);
            assert!(ok, "Vandermonde Gram matrix of distinct points is definite");
            for r in 0..D {
                pinv[r][i] = col[r];
            }
        }
        Self { pinv }
    }

    /// The `deriv`-th time derivative of the fitted polynomial at every sample.
    fn eval(&self, y: &[f64; NUM_STATES], deriv: usize) -> [f64; NUM_STATES] {
        let coef: [f64; D] = std::array::from_fn(|j| self.pinv[j].iter().zip(y).map(|(p, v)| p * v).sum());
        let scale = (MID * DT).powi(-(deriv as i32));
        std::array::from_fn(|i| {
            let u = (i as f64 - MID) / MID;
            let mut v = 0.0;
            for (j, c) in coef.iter().enumerate().skip(deriv) {
                let falling: f64 = (0..deriv).map(|m| (j - m) as f64).product();
                v += c * falling * u.powi((j - deriv) as i32);
            }
            v * scale
        })
    }
}

fn quadratic() -> &'static PolyFit<3> {
    static FIT: OnceLock<PolyFit<3>> = OnceLock::new();
    FIT.get_or_init(PolyFit::new)
}

fn cubic() -> &'static PolyFit<4> {
    static FIT: OnceLock<PolyFit<4>> = OnceLock::new();
    FIT.get_or_init(PolyFit::new)
}

/// Window of the acceleration filter NAVSIM's jerk metrics start from.
const SHORT_WINDOW: usize = 8;

/// Weights of the least-squares quadratic through `len` samples at positions 0..len,
/// evaluated at position `at`.
fn local_quadratic_weights(len: usize, at: f64) -> Vec<f64> {
    let c = (len as f64 - 1.0) / 2.0;
    let mut gram = vec![0.0; 9];
    for r in 0..3 {
        for q in 0..3 {
            gram[r * 3 + q] = (0..len).map(|m| (m as f64 - c).powi((r + q) as i32)).sum();
        }
    }
    let mut v: Vec<f64> = (0..3).map(|r| (at - c).powi(r as i32)).collect();
    let ok = solve_spd(&mut gram, &mut v, 3);
    assert!(ok, "quadratic Gram matrix of 8 distinct points is definite");
    (0..len).map(|m| (0..3).map(|r| v[r] * (m as f64 - c).powi(r as i32)).sum()).collect()
}

/// scipy's `savgol_filter(window=8, polyorder=2, mode="interp")` as a 41×41 operator. The
/// first and last 4 outputs come from the quadratic through the first / last 8 samples; an
/// even window has no centre sample, and scipy's convolution places output i at the middle
/// of samples i-3 ..= i+4, i.e. the fit evaluated at i + 0.5.
fn short_filter() -> &'static [[f64; NUM_STATES]; NUM_STATES] {
    static M: OnceLock<[[f64; NUM_STATES]; NUM_STATES]> = OnceLock::new();
    M.get_or_init(|| {
        let (w, half) = (SHORT_WINDOW, SHORT_WINDOW / 2);
        let mut m = [[0.0; NUM_STATES]; NUM_STATES];
        for (i, row) in m.iter_mut().enumerate() {
            let (start, at) = if i < half {
                (0, i as f64)
            } else if i >= NUM_STATES - half {
                (NUM_STATES - w, (i - (NUM_STATES - w)) as f64)
            } else {
                (i + 1 - half, half as f64 - 0.5)
            };
            for (j, wt) in local_quadratic_weights(w, at).into_iter().enumerate() {
                row[start + j] = wt;
            }
        }
        m
    })
}

fn apply(m: &[[f64; NUM_STATES]; NUM_STATES], y: &[f64; NUM_STATES]) -> [f64; NUM_STATES] {
    std::array::from_fn(|i| m[i].iter().zip(y).map(|(a, b)| a * b).sum())
}

/// NAVSIM rounds every filtered series to 8 decimals before comparing.
fn round8(v: f64) -> f64 {
    (v * 1e8).round() / 1e8
}

fn within(values: &[f64], lo: f64, hi: f64) -> bool {
    values.iter().all(|&v| {
        let v = round8(v);
        v > lo && v < hi
    })
}

/// The comfort checks that failed, by name; empty when comfortable.
pub fn comfort_violations(states: &[SimState; NUM_STATES]) -> Vec<&'static str> {
    let accel: [f64; NUM_STATES] = std::array::from_fn(|k| states[k].accel);
    let magnitude: [f64; NUM_STATES] = std::array::from_fn(|k| states[k].accel.abs());
    let mut heading = [0.0; NUM_STATES];
    heading[0] = states[0].pose.heading;
    for k in 1..NUM_STATES {
        heading[k] = heading[k - 1] + wrap_angle(states[k].pose.heading - states[k - 1].pose.heading);
    }
    let q = quadratic();
    let lon_accel = q.eval(&accel, 0);
    let mag_short = apply(short_filter(), &magnitude).map(round8);
    let lon_short = apply(short_filter(), &accel).map(round8);
    let checks = [
        ("lon_accel", within(&lon_accel, MIN_LON_ACCEL, MAX_LON_ACCEL)),
        ("jerk", within(&q.eval(&mag_short, 1), -MAX_ABS_JERK, MAX_ABS_JERK)),
        ("lon_jerk", within(&q.eval(&lon_short, 1), -MAX_ABS_LON_JERK, MAX_ABS_LON_JERK)),
        ("yaw_accel", within(&cubic().eval(&heading, 2), -MAX_ABS_YAW_ACCEL, MAX_ABS_YAW_ACCEL)),
        ("yaw_rate", within(&q.eval(&heading, 1), -MAX_ABS_YAW_RATE, MAX_ABS_YAW_RATE)),
    ];
    checks.iter().filter(|c| !c.1).map(|c| c.0).collect()
}

/// 1 when every bound holds at every state, else 0.
pub fn comfort(states: &[SimState; NUM_STATES]) -> f64 {
    if comfort_violations(states).is_empty() { 1.0 } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Fits of exact polynomials are exact up to rounding in the 41-term sums.
    const FIT_TOL: f64 = 1e-9;

    #[test]
    fn fits_reproduce_polynomials_and_their_derivatives() {
        let t = |i: usize| i as f64 * DT;
        let y: [f64; NUM_STATES] = std::array::from_fn(|i| 1.0 - 2.0 * t(i) + 0.5 * t(i) * t(i) - 0.3 * t(i).powi(3));
        let d2 = cubic().eval(&y, 2);
        let d1 = cubic().eval(&y, 1);
        for i in 0..NUM_STATES {
            assert!((d2[i] - (1.0 - 1.8 * t(i))).abs() < FIT_TOL);
            assert!((d1[i] - (-2.0 + t(i) - 0.9 * t(i) * t(i))).abs() < FIT_TOL);
        }
        // A quadratic fit of a cubic is its least-squares projection, not the cubic itself.
        let q = quadratic().eval(&y, 0);
        assert!(q.iter().zip(&y).any(|(a, b)| (a - b).abs() > 1e-4));
    }

    #[test]
    fn short_filter_keeps_quadratics_and_shifts_half_a_sample_inside() {
        let y: [f64; NUM_STATES] = std::array::from_fn(|i| 0.3 * (i as f64).powi(2) - i as f64);
        let f = apply(short_filter(), &y);
        let at = |x: f64| 0.3 * x * x - x;
        for i in 0..NUM_STATES {
            let expect = if (4..NUM_STATES - 4).contains(&i) { at(i as f64 + 0.5) } else { at(i as f64) };
            assert!((f[i] - expect).abs() < FIT_TOL * 1e3, "i {i}: {} vs {expect}", f[i]);
        }
        assert!(short_filter().iter().all(|r| (r.iter().sum::<f64>() - 1.0).abs() < 1e-12));
    }

    #[test]
    fn steady_driving_is_comfortable_and_a_hard_brake_is_not() {
        let steady = [SimState { speed: 10.0, ..Default::default() }; NUM_STATES];
        assert!(comfort_violations(&steady).is_empty());
        let mut brake = steady;
        for (k, s) in brake.iter_mut().enumerate() {
            s.accel = if (5..20).contains(&k) { -7.0 } else { 0.0 };
        }
        assert!(comfort_violations(&brake).contains(&"lon_accel"));
    }
}
