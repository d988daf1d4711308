//! Obstacle states on the scene model's 10 Hz grid: frame k of a scenario is t = k / HZ s.
//!
//! Files at another `timeStepSize` are resampled by linear interpolation (headings along the
//! shorter arc); a frame falls in a recording gap, and is absent, when its neighbouring states
//! are more than `MAX_GAP_STEPS` time steps apart. Missing speeds and accelerations come from
//! finite differences of the recorded states.

use super::document::{Obstacle, Role, State};
use crate::scene::sample::HZ;

/// Neighbouring states further apart than this many time steps leave a gap.
pub const MAX_GAP_STEPS: f64 = 1.5;
/// Times this close to a frame count as on it (timestamps are written with a few decimals).
const TIME_EPS: f64 = 1e-6;

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TrackState {
    pub x: f64,
    pub y: f64,
    pub heading: f64,
    pub speed: f64,
    pub acceleration: f64,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Track {
    /// Frame of the first state slot.
    pub first: i64,
    /// Frame of the last state slot.
    last: i64,
    /// Runs of consecutive frames that have a state, `(first frame, states)`, in order and
    /// separated by gaps: memory grows with the recorded states, never with a gap's length.
    runs: Vec<(i64, Vec<TrackState>)>,
    /// A static obstacle: its one state holds at every frame.
    pub stationary: bool,
}

pub fn wrap_angle(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    a - t * ((a + std::f64::consts::PI) / t).floor()
}

/// Fills in missing speeds and accelerations by finite differences.
fn kinematics(states: &[State]) -> Vec<TrackState> {
    let n = states.len();
    let diff = |i: usize, f: &dyn Fn(usize) -> f64| -> f64 {
        if n < 2 {
            return 0.0;
        }
        let (a, b) = if i == 0 {
            (0, 1)
        } else if i == n - 1 {
            (n - 2, n - 1)
        } else {
            (i - 1, i + 1)
        };
        let dt = states[b].time - states[a].time;
        if dt > 0.0 { (f(b) - f(a)) / dt } else { 0.0 }
    };
    let speed: Vec<f64> = (0..n)
        .map(|i| {
            states[i].velocity.unwrap_or_else(|| {
                let (s, c) = states[i].heading.sin_cos();
                c * diff(i, &|j| states[j].x) + s * diff(i, &|j| states[j].y)
            })
        })
        .collect();
    (0..n)
        .map(|i| {
            let s = &states[i];
            let acceleration = s.acceleration.unwrap_or_else(|| diff(i, &|j| speed[j]));
            TrackState { x: s.x, y: s.y, heading: s.heading, speed: speed[i], acceleration }
        })
        .collect()
}

fn lerp(a: &TrackState, b: &TrackState, w: f64) -> TrackState {
    let l = |p: f64, q: f64| p + w * (q - p);
    TrackState {
        x: l(a.x, b.x),
        y: l(a.y, b.y),
        heading: wrap_angle(a.heading + w * wrap_angle(b.heading - a.heading)),
        speed: l(a.speed, b.speed),
        acceleration: l(a.acceleration, b.acceleration),
    }
}

impl Track {
    /// Resamples an obstacle's states (sorted by time, seconds) to the 10 Hz grid.
    pub fn new(ob: &Obstacle, time_step: f64) -> Self {
        let ks = kinematics(&ob.states);
        if ob.role == Role::Static {
            let s = TrackState { speed: 0.0, acceleration: 0.0, ..ks[0] };
            return Self { first: 0, last: 0, runs: vec![(0, vec![s])], stationary: true };
        }
        let times: Vec<f64> = ob.states.iter().map(|s| s.time).collect();
        let first = (times[0] * HZ - TIME_EPS).ceil() as i64;
        let last = (times[times.len() - 1] * HZ + TIME_EPS).floor() as i64;
        let max_gap = MAX_GAP_STEPS * time_step;
        let mut runs: Vec<(i64, Vec<TrackState>)> = Vec::new();
        let mut i = 0;
        let mut k = first;
        while k <= last {
            let t = k as f64 / HZ;
            while i + 1 < times.len() && times[i + 1] <= t + TIME_EPS {
                i += 1;
            }
            let s = if (t - times[i]).abs() <= TIME_EPS {
                Some(ks[i])
            } else if i + 1 < times.len() && times[i + 1] - times[i] <= max_gap + TIME_EPS {
                Some(lerp(&ks[i], &ks[i + 1], (t - times[i]) / (times[i + 1] - times[i])))
            } else {
                None
            };
            match (s, runs.last_mut()) {
                (Some(s), Some((start, run))) if *start + run.len() as i64 == k => run.push(s),
                (Some(s), _) => runs.push((k, vec![s])),
                // In a gap: go on a frame before the next state's, where a state may come again.
                (None, _) if i + 1 < times.len() => {
                    k = (k + 1).max(((times[i + 1] - TIME_EPS) * HZ).floor() as i64 - 1);
                    continue;
                }
                (None, _) => {}
            }
            k += 1;
        }
        Self { first, last, runs, stationary: false }
    }

    pub fn get(&self, frame: i64) -> Option<&TrackState> {
        if self.stationary {
            return self.runs[0].1.first();
        }
        let r = self.runs.partition_point(|(start, _)| *start <= frame).checked_sub(1)?;
        let (start, run) = &self.runs[r];
        run.get((frame - start) as usize)
    }

    /// Last frame with a state slot.
    pub fn last(&self) -> i64 {
        self.last
    }

    /// True when every frame of `from..=to` has a state.
    pub fn covers(&self, from: i64, to: i64) -> bool {
        if self.stationary {
            return true;
        }
        let Some(r) = self.runs.partition_point(|(start, _)| *start <= from).checked_sub(1) else { return false };
        let (start, run) = &self.runs[r];
        to < start + run.len() as i64
    }

    /// The frames k, multiples of `stride`, whose window `k - before ..= k + after` has a state
    /// at every frame, in order.
    pub fn windows(&self, before: i64, after: i64, stride: i64) -> Vec<i64> {
        let mut out = Vec::new();
        for (start, run) in &self.runs {
            let (from, to) = (start + before, start + run.len() as i64 - 1 - after);
            let mut k = from.div_euclid(stride) * stride;
            if k < from {
                k += stride;
            }
            while k <= to {
                out.push(k);
                k += stride;
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::sample::AgentClass;

    fn ob(states: Vec<State>) -> Obstacle {
        let kind = "car".to_owned();
        Obstacle { id: 1, role: Role::Dynamic, kind, class: AgentClass::Vehicle, length: 4.0, width: 2.0, states }
    }

    fn at(time: f64, x: f64, heading: f64) -> State {
        State { time, x, y: 0.0, heading, velocity: None, acceleration: None }
    }

    #[test]
    fn gaps_stay_absent_and_speeds_come_from_positions() {
        // 10 Hz states at 0.0 and 0.1 s, then nothing until 0.5 s: frames 2..=4 are a gap.
        let t = Track::new(&ob(vec![at(0.0, 0.0, 0.0), at(0.1, 1.0, 0.0), at(0.5, 5.0, 0.0)]), 0.1);
        assert_eq!((t.first, t.last()), (0, 5));
        let present: Vec<bool> = (0..=5).map(|k| t.get(k).is_some()).collect();
        assert_eq!(present, [true, true, false, false, false, true]);
        assert!((t.get(0).unwrap().speed - 10.0).abs() < 1e-9);
        assert!(!t.covers(0, 5) && t.covers(0, 1));
        assert_eq!(t.windows(1, 0, 1), [1]);
        assert_eq!(t.windows(0, 0, 1), [0, 1, 5]);
        assert_eq!(t.windows(0, 1, 2), [0]);
    }

    #[test]
    fn a_long_gap_costs_no_memory_and_windows_skip_it() {
        // Two recordings of one vehicle 1e5 s apart: the frames between are absent, and kept
        // nowhere (the resampled states are the 12 recorded frames).
        let mut states: Vec<State> = (0..6).map(|k| at(k as f64 * 0.1, k as f64, 0.0)).collect();
        states.extend((0..6).map(|k| at(1e5 + k as f64 * 0.1, k as f64, 0.0)));
        let t = Track::new(&ob(states), 0.1);
        assert_eq!(t.runs.iter().map(|(_, r)| r.len()).sum::<usize>(), 12);
        assert_eq!((t.first, t.last()), (0, 1_000_005));
        assert!(t.get(3).is_some() && t.get(500_000).is_none() && t.get(1_000_002).is_some());
        assert!(t.covers(1_000_000, 1_000_005) && !t.covers(5, 1_000_000));
        assert_eq!(t.windows(2, 2, 1), [2, 3, 1_000_002, 1_000_003]);
    }

    #[test]
    fn five_hz_states_interpolate_with_headings_across_pi() {
        // 0.2 s steps; the heading goes from 3.0 to -3.0 rad, the short way through pi.
        let t = Track::new(&ob(vec![at(0.0, 0.0, 3.0), at(0.2, 2.0, -3.0)]), 0.2);
        let mid = t.get(1).unwrap();
        assert!((mid.x - 1.0).abs() < 1e-12);
        assert!((wrap_angle(mid.heading - std::f64::consts::PI)).abs() < 1e-12, "{}", mid.heading);
    }
}
