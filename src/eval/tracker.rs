//! Closed-loop tracking of a 10 Hz reference: NAVSIM's LQR tracker driving a kinematic
//! bicycle (rear-axle reference) with first-order actuator lags, forward Euler at 0.1 s.
//!
//! Per step k: longitudinal one-step LQR on speed towards the fitted reference speed 10 steps
//! ahead; lateral one-step LQR on (lateral error, heading error, steering angle) linearised
//! along the reference curvature over the 10-step horizon; below 0.2 m/s (reference and ego)
//! a proportional stopping controller instead. The bicycle then applies the commands through
//! the lags and integrates (`batch_lqr.py`, `batch_kinematic_bicycle.py`).
//!
//! State 0 is the logged ego, lateral velocity and acceleration included (NAVSIM's
//! `ego_state_to_state_array`): they enter the speed its TTC and collision typing read at t = 0
//! and the acceleration its comfort metrics filter; the bicycle has neither after that.

use super::interpolate::wrap_angle;
use super::profile::{SpeedFit, fit_speed_and_curvature};
use super::{DT, NUM_STATES};
use crate::scene::sample::{EgoState, Pose, ego};

pub const Q_LONGITUDINAL: f64 = 10.0;
pub const R_LONGITUDINAL: f64 = 1.0;
/// Weights on (lateral error, heading error, steering angle).
pub const Q_LATERAL: [f64; 3] = [1.0, 10.0, 0.0];
pub const R_LATERAL: f64 = 1.0;
/// Steps the one-step LQR looks ahead.
pub const TRACKING_HORIZON: usize = 10;
pub const STOPPING_VELOCITY: f64 = 0.2;
pub const STOPPING_GAIN: f64 = 0.5;
pub const MAX_STEERING: f64 = std::f64::consts::FRAC_PI_3;
pub const ACCEL_TIME_CONSTANT: f64 = 0.2;
pub const STEERING_TIME_CONSTANT: f64 = 0.05;

/// One simulated ego state (rear axle, ego frame at t = 0).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SimState {
    pub pose: Pose,
    /// Longitudinal speed, m/s.
    pub speed: f64,
    /// Longitudinal acceleration, m/s².
    pub accel: f64,
    pub steering: f64,
    pub steering_rate: f64,
    pub yaw_rate: f64,
    /// Yaw acceleration: the change of `yaw_rate` over the last step, rad/s².
    pub yaw_accel: f64,
    /// Lateral velocity and acceleration (logged at t = 0; the bicycle's are zero).
    pub lateral_velocity: f64,
    pub lateral_accel: f64,
}

impl SimState {
    /// The logged ego at t = 0, with the wheels straight and no yaw rate (NAVSIM's logged ego
    /// status has neither).
    pub fn from_log(e: &EgoState) -> Self {
        Self {
            pose: e.pose,
            speed: e.speed,
            accel: e.acceleration,
            lateral_velocity: e.lateral_velocity,
            lateral_accel: e.lateral_acceleration,
            ..Default::default()
        }
    }

    /// |velocity|: what NAVSIM's TTC and collision typing call the ego's speed.
    pub fn speed_magnitude(&self) -> f64 {
        self.speed.hypot(self.lateral_velocity)
    }
}

/// The bicycle step: lags on the commands, then forward Euler on the state.
pub fn propagate(s: &SimState, accel_cmd: f64, steering_rate_cmd: f64) -> SimState {
    let accel = s.accel + DT / (DT + ACCEL_TIME_CONSTANT) * (accel_cmd - s.accel);
    let ideal_steering = s.steering + DT * steering_rate_cmd;
    let lagged_steering = s.steering + DT / (DT + STEERING_TIME_CONSTANT) * (ideal_steering - s.steering);
    let steering_rate = (lagged_steering - s.steering) / DT;
    let (sin, cos) = s.pose.heading.sin_cos();
    let v = s.speed;
    let heading = wrap_angle(s.pose.heading + DT * v * s.steering.tan() / ego::WHEELBASE);
    let speed = v + DT * accel;
    let steering = (s.steering + DT * steering_rate).clamp(-MAX_STEERING, MAX_STEERING);
    let yaw_rate = speed * steering.tan() / ego::WHEELBASE;
    SimState {
        pose: Pose::new(s.pose.x + DT * v * cos, s.pose.y + DT * v * sin, heading),
        speed,
        accel,
        steering,
        steering_rate,
        yaw_rate,
        yaw_accel: (yaw_rate - s.yaw_rate) / DT,
        lateral_velocity: 0.0,
        lateral_accel: 0.0,
    }
}

/// Lateral one-step LQR: the constant steering rate over the horizon that best returns the
/// lateral state to zero, given speeds and reference curvatures along the horizon.
fn lateral_command(state: [f64; 3], speeds: &[f64; TRACKING_HORIZON], curvature: &[f64; TRACKING_HORIZON]) -> f64 {
    // Propagate x ← A_k x + B u + g_k for u held constant: track A·x0 + g and B separately.
    let mut x = state;
    let mut b = [0.0f64; 3];
    for k in 0..TRACKING_HORIZON {
        let (v, kappa) = (speeds[k], curvature[k]);
        let step = |z: [f64; 3]| [z[0] + v * DT * z[1], z[1] + v * DT / ego::WHEELBASE * z[2], z[2]];
        x = step(x);
        x[1] -= v * kappa * DT;
        b = step(b);
        b[2] += DT;
    }
    x[1] = wrap_angle(x[1]);
    x[2] = wrap_angle(x[2]);
    let btqb: f64 = (0..3).map(|i| b[i] * Q_LATERAL[i] * b[i]).sum();
    let btqx: f64 = (0..3).map(|i| b[i] * Q_LATERAL[i] * x[i]).sum();
    -btqx / (btqb + R_LATERAL)
}

/// Tracks `reference` (41 poses at 10 Hz, pose 0 at t = 0) from `init`: 41 states, with
/// NAVSIM's speed fit.
pub fn simulate(reference: &[Pose; NUM_STATES], init: SimState) -> [SimState; NUM_STATES] {
    simulate_with(reference, init, SpeedFit::Navsim)
}

/// `simulate` with the speed fit's penalty chosen.
pub fn simulate_with(reference: &[Pose; NUM_STATES], init: SimState, fit: SpeedFit) -> [SimState; NUM_STATES] {
    let (speed_ref, curv_ref) = fit_speed_and_curvature(reference, DT, fit);
    let last = speed_ref.len() - 1;
    let mut out = [init; NUM_STATES];
    for k in 0..NUM_STATES - 1 {
        let s = out[k];
        let r = reference[k];
        let (sin, cos) = r.heading.sin_cos();
        let (ex, ey) = (s.pose.x - r.x, s.pose.y - r.y);
        let lateral = [-ex * sin + ey * cos, wrap_angle(s.pose.heading - r.heading), s.steering];
        let ref_idx = (k + TRACKING_HORIZON).min(last);
        let v_ref = speed_ref[ref_idx];
        let (accel, steering_rate) = if v_ref <= STOPPING_VELOCITY && s.speed <= STOPPING_VELOCITY {
            (-STOPPING_GAIN * (s.speed - v_ref), 0.0)
        } else {
            let bl = TRACKING_HORIZON as f64 * DT;
            let accel = -bl * Q_LONGITUDINAL * (s.speed - v_ref) / (bl * Q_LONGITUDINAL * bl + R_LONGITUDINAL);
            let speeds: [f64; TRACKING_HORIZON] = std::array::from_fn(|i| s.speed + accel * DT * i as f64);
            let curvature: [f64; TRACKING_HORIZON] = std::array::from_fn(|i| curv_ref[(k + i).min(ref_idx)]);
            (accel, lateral_command(lateral, &speeds, &curvature))
        };
        out[k + 1] = propagate(&s, accel, steering_rate);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::interpolate::reference_poses;
    use crate::scene::sample::PLAN_STEPS;

    #[test]
    fn lags_reach_a_step_command_at_their_time_constants() {
        let mut s = SimState { speed: 10.0, ..Default::default() };
        for _ in 0..2 {
            s = propagate(&s, 1.0, 0.0);
        }
        // Two steps of the discrete lag: 1 - (0.2/0.3)² of the command.
        assert!((s.accel - (1.0 - (2.0f64 / 3.0).powi(2))).abs() < 1e-12);
        assert!(s.pose.heading == 0.0 && s.pose.y == 0.0);
    }

    #[test]
    fn tracks_a_straight_constant_speed_plan_closely() {
        let plan: [Pose; PLAN_STEPS] = std::array::from_fn(|i| Pose::new(5.0 * (i + 1) as f64, 0.0, 0.0));
        let r = reference_poses(Pose::default(), &plan);
        let init = SimState { speed: 10.0, ..Default::default() };
        let out = simulate(&r, init);
        for (s, p) in out.iter().zip(&r) {
            assert!((s.pose.x - p.x).abs() < 1e-6 && s.pose.y.abs() < 1e-12, "{s:?} vs {p:?}");
        }
    }

    #[test]
    fn follows_a_lane_change_and_settles_onto_the_offset() {
        // Smooth 3.5 m lateral shift over the 4 s at 8 m/s.
        let plan: [Pose; PLAN_STEPS] = std::array::from_fn(|i| {
            let t = 0.5 * (i + 1) as f64;
            let u = (t / 4.0).min(1.0);
            let y = 3.5 * (3.0 * u * u - 2.0 * u * u * u);
            let dy = 3.5 * (6.0 * u - 6.0 * u * u) / 4.0;
            Pose::new(8.0 * t, y, (dy / 8.0).atan())
        });
        let r = reference_poses(Pose::default(), &plan);
        let out = simulate(&r, SimState { speed: 8.0, ..Default::default() });
        let end = out[NUM_STATES - 1].pose;
        assert!((end.y - 3.5).abs() < 0.6, "end {end:?}");
        assert!((end.x - 32.0).abs() < 1.0, "end {end:?}");
        assert!(out.iter().all(|s| s.steering.abs() <= MAX_STEERING));
    }

    #[test]
    fn stops_and_stays_stopped_on_a_standing_plan() {
        let plan = [Pose::default(); PLAN_STEPS];
        let r = reference_poses(Pose::default(), &plan);
        let out = simulate(&r, SimState { speed: 0.1, ..Default::default() });
        let end = out[NUM_STATES - 1];
        assert!(end.speed.abs() < 0.1 && end.pose.x < 0.5, "{end:?}");
    }
}
