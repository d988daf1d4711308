//! The expert: a privileged rule-based driver. It knows every agent's state, keeps its lane,
//! follows with IDM, swings out past parked cars and slow cyclists when the lanes it needs are
//! clear (or changes lane on a multi-lane road), changes lane when its route says so, and turns
//! per route at junctions. Speed choice varies per scene; acceleration is jerk-limited.

use super::traffic::{DT, Idm, Role, Topology, Vehicle, World, road_coords};
use crate::scene::sample::AgentClass;
use crate::util::Rng;

/// The ego's lateral safety band beyond its body when deciding whom to follow (m).
pub const BAND_MARGIN: f64 = 0.25;
/// Extra room the expert keeps behind an obstacle it waits to pass, to have space to swing out.
const SWING_ROOM: f64 = 6.0;
/// IDM demand (m/s²) below which the expert may brake with more than its own comfortable jerk.
const EMERGENCY: f64 = -2.5;
/// Room kept to the road edge when swinging out: a short move's heading pushes the front
/// corner out past the body's final offset.
const EDGE_ROOM: f64 = 0.5;
/// Hardest braking the expert uses (m/s², NAVSIM's comfort bound is 4.05).
pub const MAX_DECEL: f64 = 4.0;
/// Jerk allowed in an emergency (m/s³, NAVSIM's comfort bound is 4.13).
pub const MAX_JERK: f64 = 4.0;
/// Time constant of the speed's decay into a stop (s).
const STOP_EASE: f64 = 1.0;
/// How far ahead the expert looks for obstacles to pass (m).
const LOOKAHEAD: f64 = 70.0;

/// One scene's driving style.
#[derive(Clone, Copy, Debug)]
pub struct Style {
    /// Desired speed as a fraction of the speed limit.
    pub factor: f64,
    pub idm: Idm,
    pub jerk: f64,
    pub a_lat: f64,
    /// Lateral room kept when passing (m).
    pub pass_margin: f64,
    /// Seconds a lane change takes.
    pub change_time: f64,
}

impl Style {
    pub fn draw(rng: &mut Rng) -> Self {
        Self {
            factor: (1.0 + 0.07 * rng.normal()).clamp(0.82, 1.12),
            idm: Idm {
                a_max: rng.range(1.0, 1.8),
                b: rng.range(2.0, 3.0),
                s0: rng.range(2.5, 4.0),
                headway: rng.range(1.3, 2.0),
            },
            jerk: rng.range(2.0, 3.5),
            a_lat: rng.range(1.5, 2.5),
            pass_margin: rng.range(0.5, 0.9),
            change_time: rng.range(3.5, 5.5),
        }
    }
}

/// Road facts the expert plans with.
#[derive(Clone, Debug)]
pub struct RoadPlan {
    pub left_edge: f64,
    pub right_edge: f64,
    /// Centre offsets of the same-direction lanes, ascending.
    pub lanes: Vec<f64>,
    /// The current lane's centre offset.
    pub lane: f64,
    /// A lane change the route asks for: (start time from the window's start, target offset).
    pub change: Option<(f64, f64)>,
}

pub struct Expert {
    pub style: Style,
    pub road: Option<RoadPlan>,
    /// Reference arc length of an obstacle's rear the expert waits behind.
    hold: Option<f64>,
}

impl Expert {
    pub fn new(style: Style, road: Option<RoadPlan>) -> Self {
        Self { style, road, hold: None }
    }

    /// Plans the ego's (vehicle 0) lateral moves and sets its acceleration for the next step.
    pub fn decide(&mut self, world: &World, vs: &mut [Vehicle], t: f64) {
        if let (Topology::Road { length }, Some(_)) = (&world.topology, &self.road) {
            self.plan_lateral(*length, vs, t);
        }
        let me = &vs[0];
        let mut lead = world.leader(0, vs, BAND_MARGIN);
        if let Some(h) = self.hold {
            let gap = h - me.s - me.front - SWING_ROOM;
            if lead.is_none_or(|(g, _)| gap < g) {
                lead = Some((gap, 0.0));
            }
        }
        let target = self.style.idm.accel(me.v, me.desired(), lead);
        // Comfort bounds the jerk, except when braking hard is what keeps the ego clear.
        let jerk = if target < EMERGENCY { self.style.jerk.max(MAX_JERK) } else { self.style.jerk };
        let step = jerk * DT;
        // Coming to a stop, braking eases off with the speed so the stop itself has no jerk.
        let floor = (-me.v / STOP_EASE).max(-MAX_DECEL);
        let a = (me.a + (target - me.a).clamp(-step, step)).clamp(floor, self.style.idm.a_max);
        vs[0].a = a;
    }

    fn plan_lateral(&mut self, length: f64, vs: &mut [Vehicle], t: f64) {
        let plan = self.road.as_mut().expect("road plan");
        let me = &vs[0];
        if me.lat.busy(me.s) {
            return;
        }
        let w = me.width;
        let move_len = |v: f64, secs: f64| (v * secs).clamp(8.0, 45.0);
        if let Some((t0, to)) = plan.change
            && t >= t0
        {
            let len = move_len(me.v.max(4.0), self.style.change_time);
            if clear(length, vs, to - w / 2.0, to + w / 2.0, len / me.v.max(3.0) + 2.0) {
                vs[0].lat.push(vs[0].s, len, to);
                plan.lane = to;
                plan.change = None;
            }
            return;
        }
        // The nearest slow thing ahead that overlaps the lane, and any close behind it.
        let (lo, hi) = (plan.lane - w / 2.0 - BAND_MARGIN, plan.lane + w / 2.0 + BAND_MARGIN);
        let left_lane = plan.lanes.iter().copied().find(|&d| d > plan.lane + 0.5);
        let slow_for_lane = 0.7 * me.desired();
        let mut block: Option<(f64, f64, f64, f64)> = None; // (rear s, front s, highest offset, speed)
        let mut order: Vec<(f64, f64, f64, f64)> = vs[1..]
            .iter()
            .filter(|o| o.role != Role::Walker)
            .filter_map(|o| {
                let (so, d, dir) = road_coords(o, length, o.s);
                let slow = o.role == Role::Static
                    || o.v < 1.0
                    || o.class == AgentClass::Cyclist
                    || (left_lane.is_some() && o.v < slow_for_lane);
                let overlap = d - o.width / 2.0 < hi && d + o.width / 2.0 > lo;
                (dir > 0.0 && slow && overlap && so > me.s && so < me.s + LOOKAHEAD).then_some((
                    so - o.rear,
                    so + o.front,
                    d + o.width / 2.0,
                    o.v,
                ))
            })
            .collect();
        order.sort_by(|a, b| a.0.total_cmp(&b.0));
        for &(r, f, top, v) in &order {
            match block {
                None => block = Some((r, f, top, v)),
                Some((r0, f0, t0, v0)) if r < f0 + 12.0 => block = Some((r0, f, t0.max(top), v0.max(v))),
                _ => break,
            }
        }
        let Some((rear, front, top, v_obs)) = block else {
            self.hold = None;
            return;
        };
        let need = top + self.style.pass_margin + w / 2.0;
        // A same-direction lane to the left takes the whole lane; otherwise swing out and back.
        let (to, back) = match left_lane {
            Some(d) if d >= need => (d, false),
            _ => (need.max(plan.lane), true),
        };
        if to + w / 2.0 + EDGE_ROOM > plan.left_edge {
            self.hold = Some(rear);
            return;
        }
        let room = rear - me.s - me.front - 1.0;
        let len = move_len(me.v, 2.5).min(room);
        let speed = me.v.max(3.0);
        // Passing something that moves takes until the ego's rear clears where it will be.
        let rel = speed - v_obs;
        if back && v_obs > 0.5 && rel < 1.5 {
            self.hold = None;
            return;
        }
        let t_pass = (front + me.rear + 3.0 - me.s) / rel;
        let window = t_pass + 2.0;
        if len < 6.0 || !clear(length, vs, plan.lane + w / 2.0, to + w / 2.0 + BAND_MARGIN, window) {
            self.hold = Some(rear);
            return;
        }
        self.hold = None;
        let (s, ego_rear) = (vs[0].s, vs[0].rear);
        vs[0].lat.push(s, len, to);
        if back {
            let back_len = move_len(speed, 2.5);
            vs[0].lat.push(front + ego_rear + 3.0 + v_obs * t_pass, back_len, plan.lane);
        } else {
            plan.lane = to;
        }
    }
}

/// True when no moving vehicle will be in the offset band `[lo, hi]` near the ego over the next
/// `window` seconds (constant-speed prediction, with a headway margin each way).
fn clear(length: f64, vs: &[Vehicle], lo: f64, hi: f64, window: f64) -> bool {
    let me = &vs[0];
    let (s, _, _) = road_coords(me, length, me.s);
    vs[1..].iter().filter(|o| o.moves()).all(|o| {
        let (so, d, dir) = road_coords(o, length, o.s);
        if d + o.width / 2.0 <= lo || d - o.width / 2.0 >= hi {
            return true;
        }
        let mut tau = 0.0;
        while tau <= window {
            let e = s + me.v * tau;
            let p = so + dir * o.v * tau;
            let margin = if dir > 0.0 { 3.0 + 0.8 * me.v.max(o.v) } else { 5.0 + 0.5 * (me.v + o.v) };
            if p + o.front + margin > e - me.rear && p - o.rear - margin < e + me.front {
                return false;
            }
            tau += 0.25;
        }
        true
    })
}
