//! Lane-following traffic: vehicles on paths with lateral-offset profiles, IDM car following,
//! traffic signals they stop for, and the joint simulation loop at 20 Hz that logs every vehicle
//! at the 10 Hz sample frames.
//!
//! Who follows whom depends on the world: on a road every vehicle shares the reference path's
//! coordinate and a leader is whoever overlaps one's lateral band ahead; at a junction a leader is
//! whoever is on one's own lane sequence ahead (the lane graph).

use super::path::Path;
use crate::scene::sample::{AgentClass, HISTORY_FRAMES, HZ, SignalState};

/// Simulation steps per logged frame (20 Hz integration for 10 Hz logs).
pub const SUBSTEPS: usize = 2;
pub const DT: f64 = 0.1 / SUBSTEPS as f64;
/// Longest ground distance integrated with one stretch evaluation (m).
const MICRO_STEP: f64 = 0.1;
/// Strongest braking an agent applies (m/s²): harder than comfort, as in an emergency.
pub const MAX_BRAKE: f64 = 7.0;
/// Band shrink for agents: they squeeze past obstacles that leave them this much room (m).
pub const AGENT_SQUEEZE: f64 = 0.1;
/// Deceleration a driver accepts to stop for a yellow light (m/s²); harder than this, it goes.
pub const YELLOW_STOP_DECEL: f64 = 3.0;
/// Window time (from the first logged frame) of the sample's t = 0, s.
pub const T0_TIME: f64 = HISTORY_FRAMES as f64 / HZ;

/// A fixed-time signal: green from `offset` (sample time, s) for `green` s, then yellow for
/// `yellow` s, then red until the next period starts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cycle {
    pub green: f64,
    pub yellow: f64,
    pub period: f64,
    pub offset: f64,
}

impl Cycle {
    /// The indication at sample time `t` (s, 0 at the sample's t = 0).
    pub fn state(&self, t: f64) -> SignalState {
        let u = (t - self.offset).rem_euclid(self.period);
        if u < self.green {
            SignalState::Green
        } else if u < self.green + self.yellow {
            SignalState::Yellow
        } else {
            SignalState::Red
        }
    }
}

/// Where a vehicle meets a signal: the stop line (arc length on its own path) and the cycle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StopLine {
    pub at: f64,
    pub cycle: Cycle,
}

/// Intelligent Driver Model parameters.
#[derive(Clone, Copy, Debug)]
pub struct Idm {
    pub a_max: f64,
    pub b: f64,
    pub s0: f64,
    pub headway: f64,
}

impl Idm {
    pub const AGENT: Idm = Idm { a_max: 1.5, b: 3.0, s0: 2.0, headway: 1.5 };

    /// Acceleration at speed `v` with desired speed `v0` behind `lead` = (bumper gap, its speed).
    pub fn accel(&self, v: f64, v0: f64, lead: Option<(f64, f64)>) -> f64 {
        let free = 1.0 - (v / v0.max(0.1)).powi(4);
        let inter = lead.map_or(0.0, |(gap, vl)| {
            let star = self.s0 + (v * self.headway + v * (v - vl) / (2.0 * (self.a_max * self.b).sqrt())).max(0.0);
            (star / gap.max(0.1)).powi(2)
        });
        self.a_max * (free - inter)
    }
}

/// A lateral move from the current offset to `to` between progress `p0` and `p1` (quintic
/// smoothstep, so lateral velocity and acceleration start and end at zero).
#[derive(Clone, Copy, Debug)]
pub struct Move {
    pub p0: f64,
    pub p1: f64,
    pub to: f64,
}

/// Lateral offset as a function of the vehicle's own arc length.
#[derive(Clone, Debug, Default)]
pub struct Lat {
    pub base: f64,
    pub moves: Vec<Move>,
}

fn smooth(u: f64) -> (f64, f64) {
    let u = u.clamp(0.0, 1.0);
    (u * u * u * (10.0 + u * (-15.0 + 6.0 * u)), 30.0 * u * u * (1.0 - u) * (1.0 - u))
}

impl Lat {
    pub fn fixed(d: f64) -> Self {
        Self { base: d, moves: Vec::new() }
    }

    /// Offset and its derivative along the path at `s`.
    pub fn at(&self, s: f64) -> (f64, f64) {
        let (mut d, mut dd) = (self.base, 0.0);
        for m in &self.moves {
            if s >= m.p1 {
                d = m.to;
            } else if s > m.p0 {
                let (f, df) = smooth((s - m.p0) / (m.p1 - m.p0));
                dd = (m.to - d) * df / (m.p1 - m.p0);
                d += (m.to - d) * f;
                return (d, dd);
            } else {
                break;
            }
        }
        (d, dd)
    }

    /// Offsets swept from `s` to `s + ahead` (lowest, highest).
    pub fn sweep(&self, s: f64, ahead: f64) -> (f64, f64) {
        let (d, _) = self.at(s);
        let (mut lo, mut hi) = (d, d);
        for m in self.moves.iter().filter(|m| m.p1 > s && m.p0 < s + ahead) {
            lo = lo.min(m.to);
            hi = hi.max(m.to);
        }
        (lo, hi)
    }

    /// Appends a move to `to` over a stretch of length `len` starting at `p0`, or where the last
    /// move ends if that is later (moves never overlap, so the past never changes).
    pub fn push(&mut self, p0: f64, len: f64, to: f64) {
        let p0 = self.moves.last().map_or(p0, |m| p0.max(m.p1));
        self.moves.push(Move { p0, p1: p0 + len, to });
    }

    /// The offset once every move is done.
    pub fn target(&self) -> f64 {
        self.moves.last().map_or(self.base, |m| m.to)
    }

    /// True while a move is under way or still to come at `s`.
    pub fn busy(&self, s: f64) -> bool {
        self.moves.last().is_some_and(|m| m.p1 > s)
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    Expert,
    Idm,
    Static,
    /// Constant speed, nobody's leader (pedestrians on sidewalks).
    Walker,
}

#[derive(Clone, Debug)]
pub struct Vehicle {
    pub id: u64,
    pub class: AgentClass,
    pub role: Role,
    pub length: f64,
    pub width: f64,
    /// Extent ahead of and behind the tracked point along the heading (box centre: l/2, l/2).
    pub front: f64,
    pub rear: f64,
    pub path: usize,
    pub s: f64,
    pub v: f64,
    pub a: f64,
    pub lat: Lat,
    pub v0: f64,
    pub idm: Idm,
    /// Junction lane sequence: (lane id, start, end) in this vehicle's path coordinate.
    pub lanes: Vec<(u64, f64, f64)>,
    /// Arc length where a red light holds the front bumper (updated from `stop_line`).
    pub stop_at: Option<f64>,
    /// The signal this vehicle obeys before its junction, if any.
    pub stop_line: Option<StopLine>,
    /// Curve-limited speed per metre of path from `allow_origin`.
    pub allow: Vec<f64>,
    pub allow_origin: f64,
}

impl Vehicle {
    pub fn new(id: u64, class: AgentClass, role: Role, length: f64, width: f64, path: usize, s: f64, v: f64) -> Self {
        Self {
            id,
            class,
            role,
            length,
            width,
            front: length / 2.0,
            rear: length / 2.0,
            path,
            s,
            v,
            a: 0.0,
            lat: Lat::default(),
            v0: v,
            idm: Idm::AGENT,
            lanes: Vec::new(),
            stop_at: None,
            stop_line: None,
            allow: Vec::new(),
            allow_origin: s,
        }
    }

    pub fn moves(&self) -> bool {
        matches!(self.role, Role::Expert | Role::Idm)
    }

    /// The stop a signal asks for at sample time `t`: held at the line on red, and on yellow
    /// while stopping takes no more than `YELLOW_STOP_DECEL`; nothing once the front bumper is
    /// past the line.
    pub fn signal_stop(&self, t: f64) -> Option<f64> {
        let line = self.stop_line?;
        let gap = line.at - self.s - self.front;
        if gap < 0.0 {
            return None;
        }
        match line.cycle.state(t) {
            SignalState::Red => Some(line.at),
            SignalState::Yellow if self.v * self.v / (2.0 * YELLOW_STOP_DECEL) <= gap => Some(line.at),
            _ => None,
        }
    }

    /// Precomputes the curve speed limit (lateral acceleration `a_lat`, braking `b` into curves).
    pub fn plan_curve_speed(&mut self, path: &Path, a_lat: f64, b: f64, horizon: f64) {
        let n = horizon.ceil().max(1.0) as usize + 1;
        let mut allow: Vec<f64> = (0..n)
            .map(|i| {
                let s = self.allow_origin + i as f64;
                let f = path.frame(s);
                let (d, _) = self.lat.at(s);
                let k = (f.curvature / (1.0 - f.curvature * d)).abs();
                if k > 1e-6 { (a_lat / k).sqrt() } else { f64::INFINITY }
            })
            .collect();
        for i in (0..n - 1).rev() {
            allow[i] = allow[i].min((allow[i + 1] * allow[i + 1] + 2.0 * b).sqrt());
        }
        self.allow = allow;
    }

    /// Desired speed here: the driver's choice capped by the curves ahead.
    pub fn desired(&self) -> f64 {
        let i = (self.s - self.allow_origin).max(0.0) as usize;
        self.v0.min(self.allow.get(i).copied().unwrap_or(f64::INFINITY))
    }
}

/// A logged state (world frame): tracked point, heading, speed along the heading.
#[derive(Clone, Copy, Debug, Default)]
pub struct Logged {
    pub x: f64,
    pub y: f64,
    pub heading: f64,
    pub v: f64,
    /// Arc length along the vehicle's own path.
    pub s: f64,
}

/// How vehicles see each other.
pub enum Topology {
    /// Paths 0 and 1 are a road's reference path and its reverse, both of length `length`.
    Road {
        length: f64,
    },
    Junction,
}

/// The world the vehicles drive in.
pub struct World {
    pub paths: Vec<Path>,
    pub topology: Topology,
}

/// A vehicle's place on a road: reference arc length, offset, direction (+1 along the path).
pub fn road_coords(v: &Vehicle, length: f64, s: f64) -> (f64, f64, f64) {
    let (d, _) = v.lat.at(s);
    if v.path == 0 { (s, d, 1.0) } else { (length - s, -d, -1.0) }
}

impl World {
    pub fn logged(&self, v: &Vehicle) -> Logged {
        let f = self.paths[v.path].frame(v.s);
        let (d, dd) = v.lat.at(v.s);
        let p = f.offset(d);
        Logged { x: p[0], y: p[1], heading: f.heading + dd.atan2(1.0 - f.curvature * d), v: v.v, s: v.s }
    }

    /// Ground speed per unit of path arc length at the vehicle's offset.
    fn stretch(&self, v: &Vehicle) -> f64 {
        let f = self.paths[v.path].frame(v.s);
        let (d, dd) = v.lat.at(v.s);
        (1.0 - f.curvature * d).hypot(dd)
    }

    /// The nearest vehicle ahead of `i` that it must follow: (bumper gap, speed along i's way).
    pub fn leader(&self, i: usize, vs: &[Vehicle], band_margin: f64) -> Option<(f64, f64)> {
        let me = &vs[i];
        let mut best: Option<(f64, f64)> = me.stop_at.map(|p| (p - me.s - me.front, 0.0));
        let mut take = |gap: f64, vl: f64| {
            if best.is_none_or(|(g, _)| gap < g) {
                best = Some((gap, vl));
            }
        };
        match self.topology {
            Topology::Road { length } => {
                let (s, d_now, dir) = road_coords(me, length, me.s);
                let k = self.paths[0].frame(s).curvature;
                let scale = 1.0 - k * d_now;
                let half = me.width / 2.0 + band_margin;
                for (j, o) in vs.iter().enumerate() {
                    if j == i || o.role == Role::Walker {
                        continue;
                    }
                    let (so, d_o, odir) = road_coords(o, length, o.s);
                    let ds = (so - s) * dir;
                    if ds <= 0.0 || ds > 150.0 {
                        continue;
                    }
                    // Where this one will be laterally from reaching the other's rear to its middle.
                    let facing = if odir == dir { o.rear } else { o.front };
                    let reach = (ds - me.front - facing).max(0.0);
                    let (_, d_reach, _) = road_coords(me, length, me.s + reach);
                    let (_, d_then, _) = road_coords(me, length, me.s + ds);
                    // Its lateral plan over the next 1.5 s is visible (a turn signal).
                    let (_, o_then, _) = road_coords(o, length, o.s + 5.0 + 1.5 * o.v);
                    let (lo, hi) = (d_reach.min(d_then) - half, d_reach.max(d_then) + half);
                    let (olo, ohi) = (d_o.min(o_then) - o.width / 2.0, d_o.max(o_then) + o.width / 2.0);
                    if olo >= hi || ohi <= lo {
                        continue;
                    }
                    take(ds * scale - me.front - facing, o.v * odir * dir);
                }
            }
            Topology::Junction => {
                let cur = me.lanes.iter().position(|l| me.s < l.2).unwrap_or(me.lanes.len().saturating_sub(1));
                for (j, o) in vs.iter().enumerate() {
                    if j == i || o.role == Role::Walker {
                        continue;
                    }
                    let Some(oc) = o.lanes.iter().position(|l| o.s < l.2) else { continue };
                    // Its current lane, or the lane it just left (siblings out of one approach).
                    for back in 0..=oc.min(1) {
                        let (lid, ostart, _) = o.lanes[oc - back];
                        let Some(k) = me.lanes.iter().position(|l| l.0 == lid) else { continue };
                        if k + 1 < cur || (back == 1 && o.s - o.lanes[oc].1 > 20.0) {
                            continue;
                        }
                        let pos = me.lanes[k].1 + (o.s - ostart);
                        let ds = pos - me.s;
                        if ds > 0.0 {
                            take(ds - me.front - o.rear, o.v);
                        }
                        break;
                    }
                }
            }
        }
        best
    }

    /// Runs all vehicles for `frames` logged frames; `decide` lets the expert plan at each
    /// step. Returns the logged states, `[vehicle][frame]`.
    pub fn simulate(
        &self,
        vs: &mut [Vehicle],
        frames: usize,
        mut decide: impl FnMut(&World, &mut [Vehicle], f64),
    ) -> Vec<Vec<Logged>> {
        let mut log = vec![Vec::with_capacity(frames); vs.len()];
        let mut accel = vec![0.0; vs.len()];
        for frame in 0..frames {
            for (l, v) in log.iter_mut().zip(vs.iter()) {
                l.push(self.logged(v));
            }
            if frame + 1 == frames {
                break;
            }
            for sub in 0..SUBSTEPS {
                let t = (frame * SUBSTEPS + sub) as f64 * DT;
                for v in vs.iter_mut().filter(|v| v.stop_line.is_some()) {
                    v.stop_at = v.signal_stop(t - T0_TIME);
                }
                decide(self, vs, t);
                for (i, a) in accel.iter_mut().enumerate() {
                    let v = &vs[i];
                    *a = match v.role {
                        Role::Static | Role::Walker => 0.0,
                        Role::Idm => {
                            let lead = self.leader(i, vs, -AGENT_SQUEEZE);
                            v.idm.accel(v.v, v.desired(), lead).clamp(-MAX_BRAKE, v.idm.a_max)
                        }
                        Role::Expert => v.a,
                    };
                }
                for (v, &a) in vs.iter_mut().zip(&accel) {
                    let a = if v.v + a * DT < 0.0 { -v.v / DT } else { a };
                    let v1 = v.v + a * DT;
                    // Ground distance to arc length in short pieces: the stretch jumps where a
                    // line meets an arc, and a long explicit step across it would misplace the car.
                    let ground = 0.5 * (v.v + v1) * DT;
                    let n = (ground / MICRO_STEP).ceil().max(1.0);
                    for _ in 0..n as usize {
                        v.s += ground / n / self.stretch(v);
                    }
                    v.v = v1;
                    if v.role != Role::Expert {
                        v.a = a;
                    }
                }
            }
        }
        log
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::sample::Pose;

    #[test]
    fn idm_stops_behind_a_standing_car_at_the_minimum_gap() {
        let world = World { paths: vec![Path::chain(Pose::default(), &[(0.0, 400.0)])], topology: Topology::Junction };
        let mut a = Vehicle::new(1, AgentClass::Vehicle, Role::Idm, 4.5, 1.9, 0, 10.0, 12.0);
        a.lanes = vec![(7, -100.0, 500.0)];
        a.v0 = 12.0;
        let mut b = Vehicle::new(2, AgentClass::Vehicle, Role::Static, 4.5, 1.9, 0, 90.0, 0.0);
        b.lanes = a.lanes.clone();
        let mut vs = vec![a, b];
        // Repeat the window until the follower has settled.
        for _ in 0..4 {
            let log = world.simulate(&mut vs, 61, |_, _, _| {});
            assert!(log[0].windows(2).all(|w| w[1].x >= w[0].x - 1e-12), "never reverses");
        }
        let gap = vs[1].s - vs[0].s - 4.5;
        assert!(vs[0].v < 0.05, "stopped: {}", vs[0].v);
        assert!(gap > 1.5 && gap < 2.6, "gap {gap}");
    }

    #[test]
    fn signals_hold_vehicles_at_the_line_on_red_and_on_yellow_only_when_they_can_stop() {
        let cycle = Cycle { green: 10.0, yellow: 3.0, period: 30.0, offset: 0.0 };
        assert_eq!(
            (cycle.state(5.0), cycle.state(11.0), cycle.state(20.0)),
            (SignalState::Green, SignalState::Yellow, SignalState::Red)
        );
        assert_eq!(cycle.state(-5.0), SignalState::Red, "the cycle runs backwards too");
        let mut v = Vehicle::new(1, AgentClass::Vehicle, Role::Idm, 4.0, 1.8, 0, 0.0, 10.0);
        v.stop_line = Some(StopLine { at: 40.0, cycle });
        // Front bumper 38 m before the line: stops on red, and on yellow (10² / 6 ≈ 16.7 m).
        assert_eq!((v.signal_stop(5.0), v.signal_stop(11.0), v.signal_stop(20.0)), (None, Some(40.0), Some(40.0)));
        // 10 m before it, too close for 3 m/s² on yellow: it goes; red still holds it.
        v.s = 28.0;
        assert_eq!((v.signal_stop(11.0), v.signal_stop(20.0)), (None, Some(40.0)));
        // Past the line: nothing holds it.
        v.s = 40.0;
        assert_eq!(v.signal_stop(20.0), None);
        // In the loop: a car at 12 m/s 60 m before a line that stays red stops behind it.
        let world = World { paths: vec![Path::chain(Pose::default(), &[(0.0, 400.0)])], topology: Topology::Junction };
        let red = Cycle { green: 1.0, yellow: 1.0, period: 100.0, offset: -50.0 };
        let mut a = Vehicle::new(1, AgentClass::Vehicle, Role::Idm, 4.5, 1.9, 0, 10.0, 12.0);
        a.lanes = vec![(7, -100.0, 500.0)];
        a.v0 = 12.0;
        a.stop_line = Some(StopLine { at: 72.25, cycle: red });
        let mut vs = vec![a];
        let log = world.simulate(&mut vs, 300, |_, _, _| {});
        assert!(log[0].iter().all(|l| l.x + 2.25 <= 72.25), "never past the line");
        assert!(vs[0].v < 0.1, "stopped: {}", vs[0].v);
    }

    #[test]
    fn lateral_moves_are_smooth_and_end_at_the_target() {
        let mut lat = Lat::fixed(0.0);
        lat.push(10.0, 30.0, 3.5);
        assert_eq!(lat.at(5.0), (0.0, 0.0));
        assert!((lat.at(25.0).0 - 1.75).abs() < 1e-12);
        assert!((lat.at(50.0).0 - 3.5).abs() < 1e-12);
        lat.push(25.0, 20.0, 0.0);
        assert_eq!(lat.moves[1].p0, 40.0, "a second move waits for the first");
        assert!((lat.at(40.0).0 - 3.5).abs() < 1e-12);
        assert!(lat.at(60.0).0.abs() < 1e-12);
        // Finite-difference check of the derivative.
        let h = 1e-5;
        for s in [12.0, 20.0, 30.0, 44.0, 55.0] {
            let fd = (lat.at(s + h).0 - lat.at(s - h).0) / (2.0 * h);
            assert!((fd - lat.at(s).1).abs() < 1e-6, "s {s}: {fd} vs {}", lat.at(s).1);
        }
    }
}
