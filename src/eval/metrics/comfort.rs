//! Comfort, NAVSIM's way (`pdm_comfort_metrics.py`). Every signal is Savitzky–Golay filtered
//! (`savgol`, scipy's "interp" edges) and rounded to 8 decimals; bounds are strict and must
//! hold at every state.
//!
//! v1.1 (PDMS, 41 states): longitudinal and lateral acceleration through the global quadratic
//! (window = the series); jerk and longitudinal jerk as the derivative of the global quadratic
//! of the window-8 filtered acceleration (|a| = hypot(a_x, a_y) for jerk); yaw rate and yaw
//! acceleration through a window of **5** (quadratic, first derivative; cubic, second), because
//! `_extract_ego_yaw_rate` never passes its window length on and `_approximate_derivatives`
//! defaults to 5. Only state 0 (the logged ego) has a lateral acceleration: the bicycle has
//! none.
//!
//! v2 (EPDMS history comfort): the accelerations are taken at the vehicle centre
//! (`state_array_to_center_state_array`: a_x + r·(ω² + ω̇) with r the rear axle to centre,
//! a_y unchanged) and filtered with window 8; the jerks differentiate them with window 15; the
//! yaw filters keep window 5. Two-frame extended comfort compares |a|, |a| jerk, yaw rate and
//! yaw acceleration (window 5, quadratic) of two plans by RMS difference.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

use super::savgol::{SavGol, phase_unwrap, round8};
use crate::eval::tracker::SimState;
use crate::eval::{DT, NUM_STATES};
use crate::scene::sample::ego;

pub const MIN_LON_ACCEL: f64 = -4.05;
pub const MAX_LON_ACCEL: f64 = 2.40;
pub const MAX_ABS_LAT_ACCEL: f64 = 4.89;
pub const MAX_ABS_JERK: f64 = 8.37;
pub const MAX_ABS_LON_JERK: f64 = 4.13;
pub const MAX_ABS_YAW_RATE: f64 = 0.95;
pub const MAX_ABS_YAW_ACCEL: f64 = 1.93;

/// Window of the acceleration filter the jerks start from, and v2's acceleration window.
pub const ACCEL_WINDOW: usize = 8;
/// Window of the yaw filters: `_approximate_derivatives`' default.
pub const YAW_WINDOW: usize = 5;
/// v2's jerk window: `_extract_ego_jerk`'s default, which v2's callers no longer override.
pub const V2_JERK_WINDOW: usize = 15;

/// Extended comfort: largest RMS differences between two plans' features.
pub const EC_ACCEL: f64 = 0.7;
pub const EC_JERK: f64 = 0.5;
pub const EC_YAW_RATE: f64 = 0.1;
pub const EC_YAW_ACCEL: f64 = 0.1;

/// A filter of one shape: (series length, window, polynomial degree, derivative).
type Shape = (usize, usize, usize, usize);

fn filter(shape: Shape) -> Arc<SavGol> {
    static CACHE: OnceLock<Mutex<HashMap<Shape, Arc<SavGol>>>> = OnceLock::new();
    let cache = CACHE.get_or_init(Default::default);
    let mut c = cache.lock().unwrap_or_else(|e| e.into_inner());
    c.entry(shape).or_insert_with(|| Arc::new(SavGol::new(shape.0, shape.1, shape.2, shape.3, DT))).clone()
}

/// The v1 filters on 41 states, built once (the scoring hot path takes no lock).
struct V1 {
    global: SavGol,
    global_d1: SavGol,
    accel: SavGol,
    yaw_rate: SavGol,
    yaw_accel: SavGol,
}

fn v1() -> &'static V1 {
    static F: OnceLock<V1> = OnceLock::new();
    F.get_or_init(|| V1 {
        global: SavGol::new(NUM_STATES, NUM_STATES, 2, 0, DT),
        global_d1: SavGol::new(NUM_STATES, NUM_STATES, 2, 1, DT),
        accel: SavGol::new(NUM_STATES, ACCEL_WINDOW, 2, 0, DT),
        yaw_rate: SavGol::new(NUM_STATES, YAW_WINDOW, 2, 1, DT),
        yaw_accel: SavGol::new(NUM_STATES, YAW_WINDOW, 3, 2, DT),
    })
}

fn rounded(f: &SavGol, y: &[f64]) -> Vec<f64> {
    f.apply(y).into_iter().map(round8).collect()
}

fn within(values: &[f64], lo: f64, hi: f64) -> bool {
    values.iter().all(|&v| v > lo && v < hi)
}

fn headings(states: &[SimState]) -> Vec<f64> {
    phase_unwrap(&states.iter().map(|s| s.pose.heading).collect::<Vec<_>>())
}

fn magnitude(states: &[SimState]) -> Vec<f64> {
    states.iter().map(|s| s.accel.hypot(s.lateral_accel)).collect()
}

/// The v1.1 comfort checks that failed, by name; empty when comfortable.
pub fn comfort_violations(states: &[SimState; NUM_STATES]) -> Vec<&'static str> {
    let f = v1();
    let ax: Vec<f64> = states.iter().map(|s| s.accel).collect();
    let ay: Vec<f64> = states.iter().map(|s| s.lateral_accel).collect();
    let h = headings(states);
    let jerk = |a: &[f64]| rounded(&f.global_d1, &rounded(&f.accel, a));
    let checks = [
        ("lon_accel", within(&rounded(&f.global, &ax), MIN_LON_ACCEL, MAX_LON_ACCEL)),
        ("lat_accel", within(&rounded(&f.global, &ay), -MAX_ABS_LAT_ACCEL, MAX_ABS_LAT_ACCEL)),
        ("jerk", within(&jerk(&magnitude(states)), -MAX_ABS_JERK, MAX_ABS_JERK)),
        ("lon_jerk", within(&jerk(&ax), -MAX_ABS_LON_JERK, MAX_ABS_LON_JERK)),
        ("yaw_accel", within(&rounded(&f.yaw_accel, &h), -MAX_ABS_YAW_ACCEL, MAX_ABS_YAW_ACCEL)),
        ("yaw_rate", within(&rounded(&f.yaw_rate, &h), -MAX_ABS_YAW_RATE, MAX_ABS_YAW_RATE)),
    ];
    checks.iter().filter(|c| !c.1).map(|c| c.0).collect()
}

/// v1.1 comfort: 1 when every bound holds at every state, else 0.
pub fn comfort(states: &[SimState; NUM_STATES]) -> f64 {
    if comfort_violations(states).is_empty() { 1.0 } else { 0.0 }
}

/// The v2 comfort checks that failed on any number of states (history comfort pads the plan
/// with the logged past); empty when comfortable.
pub fn comfort_violations_v2(states: &[SimState]) -> Vec<&'static str> {
    let n = states.len();
    let (accel, jerk) = (filter((n, ACCEL_WINDOW, 2, 0)), filter((n, V2_JERK_WINDOW, 2, 1)));
    let r = ego::CENTER_OFFSET;
    let centre_ax: Vec<f64> = states.iter().map(|s| s.accel + r * s.yaw_rate * s.yaw_rate + r * s.yaw_accel).collect();
    let ay: Vec<f64> = states.iter().map(|s| s.lateral_accel).collect();
    let h = headings(states);
    let jerk_of = |a: &[f64]| rounded(&jerk, &rounded(&accel, a));
    let checks = [
        ("lon_accel", within(&rounded(&accel, &centre_ax), MIN_LON_ACCEL, MAX_LON_ACCEL)),
        ("lat_accel", within(&rounded(&accel, &ay), -MAX_ABS_LAT_ACCEL, MAX_ABS_LAT_ACCEL)),
        ("jerk", within(&jerk_of(&magnitude(states)), -MAX_ABS_JERK, MAX_ABS_JERK)),
        ("lon_jerk", within(&jerk_of(&centre_ax), -MAX_ABS_LON_JERK, MAX_ABS_LON_JERK)),
        ("yaw_accel", within(&rounded(&filter((n, YAW_WINDOW, 3, 2)), &h), -MAX_ABS_YAW_ACCEL, MAX_ABS_YAW_ACCEL)),
        ("yaw_rate", within(&rounded(&filter((n, YAW_WINDOW, 2, 1)), &h), -MAX_ABS_YAW_RATE, MAX_ABS_YAW_RATE)),
    ];
    checks.iter().filter(|c| !c.1).map(|c| c.0).collect()
}

/// The features extended comfort compares: |a|, its jerk, yaw rate, yaw acceleration.
fn ec_features(states: &[SimState]) -> [Vec<f64>; 4] {
    let n = states.len();
    let accel = filter((n, ACCEL_WINDOW, 2, 0));
    let a = rounded(&accel, &magnitude(states));
    let jerk = rounded(&filter((n, V2_JERK_WINDOW, 2, 1)), &a);
    let h = headings(states);
    [a, jerk, rounded(&filter((n, YAW_WINDOW, 2, 1)), &h), rounded(&filter((n, YAW_WINDOW, 2, 2)), &h)]
}

/// NAVSIM v2's two-frame extended comfort of the plan `current` against the plan of the frame
/// `frames` steps (0.1 s each) before it, `previous`: the overlapping states (`current`'s first
/// n - frames, `previous`' last n - frames) must agree in RMS within the four thresholds
/// (`ego_is_two_frame_extended_comfort`, `scene_aggregator.py`). 1 or 0.
pub fn two_frame_extended_comfort(current: &[SimState], previous: &[SimState], frames: usize) -> f64 {
    let n = current.len().min(previous.len());
    if frames == 0 || frames >= n {
        return 1.0;
    }
    let (a, b) = (ec_features(&current[..n - frames]), ec_features(&previous[frames..n]));
    let rms =
        |x: &[f64], y: &[f64]| (x.iter().zip(y).map(|(p, q)| (p - q) * (p - q)).sum::<f64>() / x.len() as f64).sqrt();
    let limits = [EC_ACCEL, EC_JERK, EC_YAW_RATE, EC_YAW_ACCEL];
    if (0..4).all(|i| rms(&a[i], &b[i]) <= limits[i]) { 1.0 } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steady_driving_is_comfortable_and_a_hard_brake_is_not() {
        let steady = [SimState { speed: 10.0, ..Default::default() }; NUM_STATES];
        assert!(comfort_violations(&steady).is_empty());
        assert!(comfort_violations_v2(&steady).is_empty());
        let mut brake = steady;
        for (k, s) in brake.iter_mut().enumerate() {
            s.accel = if (5..20).contains(&k) { -7.0 } else { 0.0 };
        }
        assert!(comfort_violations(&brake).contains(&"lon_accel"));
        assert!(comfort_violations_v2(&brake).contains(&"lon_accel"));
    }
}
