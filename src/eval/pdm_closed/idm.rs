//! PDM-Closed's proposals along one path (`PDMGenerator`, `BatchIDMPolicy`): each of the five
//! IDM policies drives the ego's progress along the path by explicit Euler steps of 0.1 s,
//! towards its target speed, behind the nearest object ahead inside the driving corridor.
//!
//! NAVSIM's generator, reproduced as it is written:
//! - IDM with acceleration exponent 10, gap clamped below at the 1 m minimum gap, acceleration
//!   clipped to [-3, 1.5] m/s², and no floor on the speed;
//! - the leader is searched only at even steps and held in between; step 1 copies step 0's
//!   leader, which is never searched: a leader at progress 0, so the first step brakes;
//! - a leader's progress is the ego's progress plus the distance from its footprint (at the
//!   previous step) to the object; its speed is the object's t = 0 speed projected on the ego's
//!   heading (0 for static objects and red lights);
//! - with nothing ahead, the end of the path is the leader, half an ego length behind it;
//! - one leader record is reused across the five policies of a path at a step, so a field one
//!   policy does not set keeps the previous policy's value (the rear length of the path end,
//!   the speed of a vehicle);
//! - poses stay on the path: progress is clipped to [1e-5, length].

use crate::eval::DT;
use crate::eval::NUM_STATES;
use crate::eval::interpolate::wrap_angle;
use crate::eval::observation::Observation;
use crate::eval::path::Path;
use crate::geometry::polygon::{obb_distance, obb_ring_distance, ring_centroid, ring_meets_square_buffer};
use crate::geometry::{Obb, ego_footprint};
use crate::scene::sample::{Point, Pose, ego};

pub const MIN_GAP: f64 = 1.0;
pub const HEADWAY: f64 = 1.5;
pub const ACCEL_MAX: f64 = 1.5;
pub const DECEL_MAX: f64 = 3.0;
pub const EXPONENT: i32 = 10;
/// Steps between leader searches (`leading_agent_update_rate`).
pub const LEADER_UPDATE: usize = 2;
/// The corridor reaches as far as the fastest policy drives in the trajectory horizon (5 s).
pub const CORRIDOR_HORIZON_S: f64 = 5.0;

/// The leader record (`LeadingAgentIndex`): progress, speed, rear length.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Leader {
    pub progress: f64,
    pub speed: f64,
    pub rear: f64,
}

/// IDM acceleration at progress `x` and speed `v` towards `target` behind `leader`.
pub fn idm_accel(x: f64, v: f64, target: f64, leader: &Leader) -> f64 {
    let s_star = MIN_GAP + v * HEADWAY + v * (v - leader.speed) / (2.0 * (ACCEL_MAX * DECEL_MAX).sqrt());
    let s_alpha = (leader.progress - x - leader.rear).max(MIN_GAP);
    let a = ACCEL_MAX * (1.0 - (v / target).powi(EXPONENT) - (s_star / s_alpha).powi(2));
    a.clamp(-DECEL_MAX, ACCEL_MAX)
}

/// The driving corridor: the path ahead buffered by half the ego width, square caps.
struct Corridor {
    line: Vec<Point>,
    half_width: f64,
    lo: Point,
    hi: Point,
}

impl Corridor {
    fn new(path: &Path, from: f64, to: f64) -> Self {
        let line = path.substring(from, to);
        let half_width = ego::WIDTH / 2.0;
        // The caps reach `half_width` past the ends: pad the bounds by the cap diagonal.
        let pad = half_width * std::f64::consts::SQRT_2;
        let lo = line.iter().fold([f64::INFINITY; 2], |a, p| [a[0].min(p[0] - pad), a[1].min(p[1] - pad)]);
        let hi = line.iter().fold([f64::NEG_INFINITY; 2], |a, p| [a[0].max(p[0] + pad), a[1].max(p[1] + pad)]);
        Self { line, half_width, lo, hi }
    }

    fn meets(&self, ring: &[Point]) -> bool {
        let lo = ring.iter().fold([f64::INFINITY; 2], |a, p| [a[0].min(p[0]), a[1].min(p[1])]);
        let hi = ring.iter().fold([f64::NEG_INFINITY; 2], |a, p| [a[0].max(p[0]), a[1].max(p[1])]);
        if hi[0] < self.lo[0] || lo[0] > self.hi[0] || hi[1] < self.lo[1] || lo[1] > self.hi[1] {
            return false;
        }
        ring_meets_square_buffer(ring, &self.line, self.half_width)
    }
}

/// An object a leader search may find: a box or a red light's area.
enum Shape<'a> {
    Box(&'a Obb, usize),
    Area(&'a [Point]),
}

impl Shape<'_> {
    fn distance(&self, from: &Obb) -> f64 {
        match self {
            Shape::Box(b, _) => obb_distance(from, b),
            Shape::Area(r) => obb_ring_distance(from, r),
        }
    }
}

/// The five proposals' poses (41 each) along `path`, for `targets` (m/s) in policy order.
pub fn rollouts(
    path: &Path,
    start: Pose,
    v0: f64,
    obs: &Observation,
    ignored_red: &[bool],
    targets: &[f64],
) -> Vec<[Pose; NUM_STATES]> {
    let n = targets.len();
    let s0 = path.project([start.x, start.y]).s;
    let first = path.pose_at_clamped(s0);
    let mut poses = vec![[first; NUM_STATES]; n];
    let mut x = vec![s0; n];
    let mut v = vec![v0; n];
    let mut leaders = vec![Leader::default(); n];
    let v_max = targets.iter().fold(0.0f64, |m, t| m.max(t.abs()));
    let corridor = Corridor::new(path, s0, s0 + v_max * CORRIDOR_HORIZON_S);
    let length = path.length();
    for t in 1..NUM_STATES {
        if t % LEADER_UPDATE == 0 {
            // Objects in the corridor at this frame, with their progress along the path.
            let mut found: Vec<(Shape, f64)> = Vec::new();
            for b in obs.boxes(t) {
                let track = &obs.tracks[b.track];
                if track.ignored || !corridor.meets(&b.obb.corners()) {
                    continue;
                }
                found.push((Shape::Box(&b.obb, b.track), path.project([b.obb.cx, b.obb.cy]).s));
            }
            for &i in obs.red.get(t).into_iter().flatten() {
                let r = &obs.red_lights[i];
                if ignored_red.get(i).copied().unwrap_or(false) || !corridor.meets(&r.ring) {
                    continue;
                }
                found.push((Shape::Area(&r.ring), path.project(ring_centroid(&r.ring)).s));
            }
            let mut record = Leader::default();
            for j in 0..n {
                let current = x[j];
                let prev = poses[j][t - 1];
                let footprint = ego_footprint(prev);
                let mut nearest: Option<(f64, &Shape)> = None;
                for (shape, progress) in &found {
                    if *progress > current {
                        let d = shape.distance(&footprint);
                        if nearest.is_none_or(|(best, _)| d < best) {
                            nearest = Some((d, shape));
                        }
                    }
                }
                match nearest {
                    Some((d, shape)) => {
                        record.progress = current + d;
                        if let Shape::Box(_, track) = shape {
                            record.speed = projected_speed(prev.heading, &obs.tracks[*track]);
                        }
                    }
                    None => {
                        record.progress = length;
                        record.rear = ego::LENGTH / 2.0;
                    }
                }
                leaders[j] = record;
            }
        }
        for j in 0..n {
            let a = idm_accel(x[j], v[j], targets[j], &leaders[j]);
            x[j] += DT * v[j];
            v[j] += DT * a;
            poses[j][t] = path.pose_at_clamped(x[j]);
        }
    }
    poses
}

/// A leader's speed along the ego's heading: its t = 0 speed times the cosine of the heading
/// difference (`_get_leading_agent_velocity`); 0 for static objects.
fn projected_speed(ego_heading: f64, track: &crate::eval::observation::Track) -> f64 {
    if !track.is_agent {
        return 0.0;
    }
    track.vx.hypot(track.vy) * wrap_angle(track.heading - ego_heading).cos()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// NAVSIM's IDM step by hand: s* = 1 + 1.5 v + v (v - v_l) / (2 √4.5), gap clamped at 1 m,
    /// a = 1.5 (1 - (v / v_t)^10 - (s* / gap)²) clipped to [-3, 1.5].
    fn navsim_accel(x: f64, v: f64, target: f64, lead: (f64, f64, f64)) -> f64 {
        let s_star = 1.0 + 1.5 * v + v * (v - lead.1) / (2.0 * 4.5f64.sqrt());
        let gap = (lead.0 - x - lead.2).max(1.0);
        (1.5 * (1.0 - (v / target).powi(10) - (s_star / gap).powi(2))).clamp(-3.0, 1.5)
    }

    #[test]
    fn an_empty_road_rollout_follows_navsims_generator_step_by_step() {
        let path = Path::new([[0.0, 0.0], [25.0, 0.0]]).unwrap();
        let (v0, target) = (8.0, 10.0);
        let poses = rollouts(&path, Pose::default(), v0, &Observation::default(), &[], &[target])[0];
        // Step 1 reads step 0's leader record, which is never searched: progress 0, speed 0.
        let mut x = 0.0;
        let mut v = v0;
        let mut lead = (0.0, 0.0, 0.0);
        for (t, pose) in poses.iter().enumerate().skip(1) {
            if t % 2 == 0 {
                // Nothing ahead: the path's end, half an ego length behind it.
                lead = (25.0, 0.0, ego::LENGTH / 2.0);
            }
            let a = navsim_accel(x, v, target, lead);
            x += DT * v;
            v += DT * a;
            assert!((pose.x - x.clamp(1e-5, 25.0)).abs() < 1e-9, "step {t}: {} vs {x}", pose.x);
        }
        // The first step brakes at the limit: s* ≥ 1 m over a 1 m clamped gap.
        assert!((poses[2].x - poses[1].x - DT * (v0 - DT * DECEL_MAX)).abs() < 1e-9);
        // The end of the path holds it: it stops short of the end and never leaves the path.
        assert!(poses.iter().all(|p| p.x <= 25.0) && poses[NUM_STATES - 1].x < 25.0 - ego::LENGTH / 2.0);
        // Free driving would have covered more than the whole path.
        assert!(v0 * 4.0 > 25.0);
    }
}
