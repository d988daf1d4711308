//! The scenario mix: what each kind of scene puts on which road, and where the ego starts.
//! Every position and speed here is at the window's start (t = -2 s), in the world frame.

use super::expert::{Expert, RoadPlan, Style};
use std::f64::consts::FRAC_PI_2;

use super::junction::{Junction, Turn, rotate_pose as rotate};
use super::path::Path;
use super::road::Road;
use super::traffic::{Cycle, Lat, Role, StopLine, Topology, Vehicle, World};
use crate::scene::sample::{AgentClass, DrivingCommand, Pose, SignalState, ego};
use crate::util::Rng;

/// The kinds of scene, each a situation in which feasibility matters.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Kind {
    Straight,
    Curved,
    TwoWay,
    Parked,
    SlowLeader,
    CutIn,
    LaneChange,
    JunctionLeft,
    JunctionStraight,
    JunctionRight,
    /// The ego's signal is red at t = 0: it approaches and stops, or waits for green.
    RedLight,
}

impl Kind {
    /// Kinds with their weights in the mix.
    pub const MIX: [(Kind, u32); 11] = [
        (Kind::Straight, 8),
        (Kind::Curved, 10),
        (Kind::TwoWay, 10),
        (Kind::Parked, 14),
        (Kind::SlowLeader, 10),
        (Kind::CutIn, 10),
        (Kind::LaneChange, 10),
        (Kind::JunctionLeft, 10),
        (Kind::JunctionStraight, 8),
        (Kind::JunctionRight, 10),
        (Kind::RedLight, 8),
    ];

    pub fn draw(rng: &mut Rng) -> Self {
        let total: u32 = Self::MIX.iter().map(|m| m.1).sum();
        let mut r = rng.below(total as usize) as u32;
        for (k, w) in Self::MIX {
            if r < w {
                return k;
            }
            r -= w;
        }
        unreachable!("weights sum to total")
    }

    pub fn name(self) -> &'static str {
        match self {
            Kind::Straight => "straight",
            Kind::Curved => "curved",
            Kind::TwoWay => "two_way",
            Kind::Parked => "parked",
            Kind::SlowLeader => "slow_leader",
            Kind::CutIn => "cut_in",
            Kind::LaneChange => "lane_change",
            Kind::JunctionLeft => "junction_left",
            Kind::JunctionStraight => "junction_straight",
            Kind::JunctionRight => "junction_right",
            Kind::RedLight => "red_light",
        }
    }
}

/// The map a scene was built on.
pub enum Layout {
    Road(Road),
    /// A junction, the ego's route through it, and each arm's signal.
    Junction {
        junction: Junction,
        route: Vec<u64>,
        signals: [Cycle; 4],
    },
}

/// A scene ready to simulate: vehicle 0 is the ego.
pub struct Scene {
    pub layout: Layout,
    pub world: World,
    pub vehicles: Vec<Vehicle>,
    pub expert: Expert,
    pub command: DrivingCommand,
}

/// Most agents a scene holds.
pub const MAX_AGENTS: usize = 30;
/// Seconds simulated (the sample window: 2 s of history, 5 s of agent future).
const WINDOW: f64 = 7.0;
/// Signal timing (s): green and yellow of each phase; a phase change leaves the rest red.
const GREEN: f64 = 25.0;
const YELLOW: f64 = 3.0;
/// One phase with its clearance time: phases start this far apart.
const PHASE: f64 = 30.0;

pub fn build(kind: Kind, rng: &mut Rng) -> Scene {
    match kind {
        Kind::JunctionLeft => junction(Turn::Left, false, rng),
        Kind::JunctionStraight => junction(Turn::Straight, false, rng),
        Kind::JunctionRight => junction(Turn::Right, false, rng),
        Kind::RedLight => {
            // No lefts: when ours turns green, so does the oncoming arm.
            let turn = pick(rng, &[Turn::Straight, Turn::Straight, Turn::Right]);
            junction(turn, true, rng)
        }
        _ => road(kind, rng),
    }
}

fn pick<T: Copy>(rng: &mut Rng, xs: &[T]) -> T {
    xs[rng.below(xs.len())]
}

fn car(rng: &mut Rng) -> (AgentClass, f64, f64) {
    if rng.chance(0.12) {
        (AgentClass::Vehicle, rng.range(7.0, 12.0), rng.range(2.3, 2.6))
    } else {
        (AgentClass::Vehicle, rng.range(4.0, 5.2), rng.range(1.75, 2.0))
    }
}

fn ego_vehicle(path: usize, s: f64, v: f64, style: &Style, limit: f64) -> Vehicle {
    let mut e = Vehicle::new(0, AgentClass::Vehicle, Role::Expert, ego::LENGTH, ego::WIDTH, path, s, v);
    e.front = ego::REAR_AXLE_TO_FRONT;
    e.rear = ego::REAR_AXLE_TO_REAR;
    e.v0 = limit * style.factor;
    e.idm = style.idm;
    e
}

/// A reference path of about `length` metres: straight, or lines and arcs.
fn reference(curved: bool, length: f64, limit: f64, rng: &mut Rng) -> Path {
    if !curved {
        return Path::chain(Pose::default(), &[(0.0, length)]);
    }
    let mut segs = Vec::new();
    let mut total = 0.0;
    while total < length {
        let l = if segs.len() % 2 == 0 {
            let l = rng.range(0.0, 40.0);
            segs.push((0.0, l));
            l
        } else {
            // Radii a driver takes at a little under the limit.
            let r = rng.range((limit * limit / 3.0).max(60.0), 400.0);
            let l = rng.range(30.0, 120.0).min(r * 1.2);
            segs.push((if rng.chance(0.5) { 1.0 } else { -1.0 } / r, l));
            l
        };
        total += l;
    }
    let over = total - length;
    if let Some(last) = segs.last_mut() {
        last.1 -= over;
    }
    segs.retain(|s| s.1 > 1e-3);
    Path::chain(Pose::default(), &segs)
}

fn road(kind: Kind, rng: &mut Rng) -> Scene {
    let w = rng.range(3.2, 3.8);
    let one_way = match kind {
        Kind::Straight | Kind::CutIn | Kind::LaneChange => true,
        Kind::TwoWay | Kind::Parked => false,
        _ => rng.chance(0.5),
    };
    let forward = match kind {
        Kind::Straight => 2 + rng.below(3),
        Kind::CutIn | Kind::LaneChange => 2 + rng.below(2),
        Kind::Parked => 1,
        _ if one_way => 2 + rng.below(2),
        _ => 1 + rng.below(2),
    };
    let backward = if one_way {
        0
    } else if kind == Kind::Parked {
        1
    } else {
        forward
    };
    let parked_in_lane = kind == Kind::Parked && rng.chance(0.5);
    let shoulder = match kind {
        Kind::Parked if !parked_in_lane => rng.range(1.2, 2.2),
        _ => rng.range(0.2, 0.6),
    };
    let limit: f64 = if one_way { pick(rng, &[13.9, 16.7, 22.2, 27.8]) } else { pick(rng, &[11.1, 13.9, 16.7]) };
    let limit = if kind == Kind::Parked { limit.min(13.9) } else { limit };
    let style = Style::draw(rng);
    let s_ego = rng.range(45.0, 55.0);
    let length = s_ego + WINDOW * limit * 1.15 + 60.0;
    let curved = match kind {
        Kind::Straight => false,
        Kind::Curved => true,
        _ => rng.chance(0.4),
    };
    let road = Road::new(reference(curved, length, limit, rng), forward, backward, w, shoulder, limit);
    let length = road.length();
    let forward_lanes: Vec<usize> = (0..forward).collect();
    let mut ego_lane = pick(rng, &forward_lanes);
    let mut change = None;
    let mut side_lane = None;
    if matches!(kind, Kind::CutIn | Kind::LaneChange) {
        let other = adjacent(ego_lane, forward, rng);
        side_lane = Some(other);
        if kind == Kind::LaneChange {
            change = Some((rng.range(0.5, 3.0), road.lanes[other].d));
        }
    }
    if kind == Kind::Parked {
        ego_lane = 0;
    }
    let ego_d = road.lanes[ego_lane].d;
    let v_ego = limit * style.factor * rng.range(0.6, 1.0);
    let mut ego = ego_vehicle(0, s_ego, v_ego, &style, limit);
    ego.lat = Lat::fixed(ego_d);
    let mut vs = vec![ego];
    // Stretches of lanes (reference s, lane) kept free of filler traffic: (lane, from, to).
    let mut keep_out: Vec<(usize, f64, f64)> = vec![(ego_lane, s_ego - 12.0 - v_ego * 1.5, s_ego + 10.0 + v_ego * 1.5)];
    let mut next_id = 1u64;
    let mut add = |vs: &mut Vec<Vehicle>, mut v: Vehicle| {
        v.id = next_id;
        next_id += 1;
        vs.push(v);
    };
    match kind {
        Kind::Parked => {
            let n = 1 + rng.below(4);
            let mut s = s_ego + rng.range(25.0, 75.0);
            let start = s;
            for _ in 0..n {
                let (class, l, wd) = if rng.chance(0.3) {
                    (AgentClass::StaticObject, rng.range(1.0, 4.0), rng.range(0.6, 1.6))
                } else {
                    (AgentClass::Vehicle, rng.range(4.0, 5.0), rng.range(1.75, 1.95))
                };
                let d = road.right_edge + rng.range(0.15, 0.4) + wd / 2.0;
                let mut p = Vehicle::new(0, class, Role::Static, l, wd, 0, s + l / 2.0, 0.0);
                p.lat = Lat::fixed(d);
                add(&mut vs, p);
                s += l + rng.range(1.0, 6.0);
            }
            keep_out.push((0, start - 25.0, s + 10.0));
        }
        Kind::SlowLeader => {
            let (class, l, wd, v, d) = if rng.chance(0.35) {
                let wd = rng.range(0.6, 0.8);
                (AgentClass::Cyclist, 1.8, wd, rng.range(3.0, 6.0), road.lanes[ego_lane].d - w / 2.0 + 0.5 + wd / 2.0)
            } else {
                let (c, l, wd) = car(rng);
                (c, l, wd, rng.range(2.0, 0.6 * limit), ego_d)
            };
            // Far enough that comfortable braking closes the speed difference.
            let closing = (v_ego - v).max(0.0);
            let gap = rng.range(10.0, 40.0) + closing * closing / 4.0 + v_ego;
            let s = s_ego + ego::REAR_AXLE_TO_FRONT + gap + l / 2.0;
            let mut p = Vehicle::new(0, class, Role::Idm, l, wd, 0, s, v);
            p.lat = Lat::fixed(d);
            p.v0 = v;
            add(&mut vs, p);
            keep_out.push((ego_lane, s_ego, s + 40.0));
        }
        Kind::CutIn => {
            let other = side_lane.expect("cut-ins have a side lane");
            let (class, l, wd) = car(rng);
            let v = v_ego * rng.range(0.8, 1.0);
            let s = s_ego + ego::REAR_AXLE_TO_FRONT + rng.range(8.0, 25.0) + v_ego * 0.8 + l / 2.0;
            let mut p = Vehicle::new(0, class, Role::Idm, l, wd, 0, s, v);
            p.lat = Lat::fixed(road.lanes[other].d);
            p.v0 = v * rng.range(0.95, 1.1);
            let start = s + v * rng.range(1.0, 3.0);
            p.lat.push(start, (v * rng.range(2.5, 4.0)).max(12.0), ego_d);
            add(&mut vs, p);
            keep_out.push((other, s - 25.0, s + 25.0));
            keep_out.push((ego_lane, s_ego, s + 60.0));
        }
        Kind::LaneChange => {
            let other = side_lane.expect("lane changes have a side lane");
            keep_out.push((other, s_ego - 25.0 - v_ego * 2.0, s_ego + 35.0 + v_ego * 2.0));
        }
        _ => {}
    }
    traffic(kind, &road, limit, s_ego, &keep_out, &mut vs, &mut next_id, rng);
    let plan = RoadPlan {
        left_edge: road.left_edge,
        right_edge: road.right_edge,
        lanes: forward_offsets(&road),
        lane: ego_d,
        change,
    };
    let world =
        World { paths: vec![road.reference.clone(), road.reference.reversed()], topology: Topology::Road { length } };
    for v in vs.iter_mut().filter(|v| v.moves()) {
        let (a_lat, b) = if v.role == Role::Expert { (style.a_lat, 1.5) } else { (2.5, 2.0) };
        let horizon = v.v0 * WINDOW * 1.3 + 80.0;
        v.plan_curve_speed(&world.paths[v.path], a_lat, b, horizon);
    }
    Scene {
        layout: Layout::Road(road),
        world,
        vehicles: vs,
        expert: Expert::new(style, Some(plan)),
        command: DrivingCommand::Straight,
    }
}

/// A lane next to lane `k` of `forward` (the inner one at an edge, else either, by a coin).
fn adjacent(k: usize, forward: usize, rng: &mut Rng) -> usize {
    if k == 0 {
        1
    } else if k + 1 == forward || rng.chance(0.5) {
        k - 1
    } else {
        k + 1
    }
}

/// The lateral offsets of the road's forward lanes, right to left.
fn forward_offsets(road: &Road) -> Vec<f64> {
    let mut l: Vec<f64> = road.lanes.iter().filter(|l| l.dir > 0.0).map(|l| l.d).collect();
    l.sort_by(f64::total_cmp);
    l
}

/// The road scene's other traffic: filler vehicles lane by lane outside the `keep_out`
/// stretches (nearest the ego first when capping the count), then pedestrians on the
/// sidewalks; ids from `next_id` on.
#[allow(clippy::too_many_arguments)]
fn traffic(
    kind: Kind,
    road: &Road,
    limit: f64,
    s_ego: f64,
    keep_out: &[(usize, f64, f64)],
    vs: &mut Vec<Vehicle>,
    next_id: &mut u64,
    rng: &mut Rng,
) {
    let length = road.length();
    let mut add = |vs: &mut Vec<Vehicle>, mut v: Vehicle| {
        v.id = *next_id;
        *next_id += 1;
        vs.push(v);
    };
    let place = |lane: usize, s_ref: f64| -> (usize, f64, f64) {
        let l = road.lanes[lane];
        if l.dir > 0.0 { (0, s_ref, l.d) } else { (1, length - s_ref, -l.d) }
    };
    // Filler traffic lane by lane, nearest the ego first when capping the count.
    let density = rng.range(0.3, 1.0);
    let mut filler: Vec<(f64, Vehicle)> = Vec::new();
    for (k, lane) in road.lanes.iter().enumerate() {
        let v_lane = limit * rng.range(0.7, 1.0);
        let mut s = rng.range(-10.0, 10.0);
        while s < length + 10.0 {
            let (class, l, wd) = car(rng);
            let s_ref = s + l / 2.0;
            let free = keep_out.iter().all(|&(kl, a, b)| kl != k || s_ref + l < a || s_ref - l > b);
            let near_parked = kind == Kind::Parked && k == 0;
            if free && !near_parked && rng.chance(density) {
                let (path, so, d) = place(k, s_ref);
                let mut a = Vehicle::new(0, class, Role::Idm, l, wd, path, so, v_lane * rng.range(0.97, 1.0));
                a.lat = Lat::fixed(d);
                a.v0 = v_lane * rng.range(0.95, 1.1);
                filler.push(((s_ref - s_ego).abs(), a));
            }
            s += l + 2.0 + v_lane * 1.5 * rng.range(1.0, 2.0) + rng.range(0.0, 25.0) * (1.2 - density);
            let _ = lane;
        }
    }
    filler.sort_by(|a, b| a.0.total_cmp(&b.0));
    let cap = MAX_AGENTS.min(rng.range(8.0, MAX_AGENTS as f64 + 1.0) as usize);
    let room = cap.saturating_sub(vs.len() - 1);
    for (_, a) in filler.into_iter().take(room) {
        add(vs, a);
    }
    // Pedestrians on the sidewalks, one direction and speed per sidewalk strip.
    let slots = [road.left_edge + 1.0, road.left_edge + 2.2, road.right_edge - 1.0, road.right_edge - 2.2];
    // Filler near the road's ends may never be on the map: aim above the minimum of 5 agents.
    let want = 7usize.saturating_sub(vs.len() - 1).max(if rng.chance(0.4) { 1 + rng.below(3) } else { 0 });
    for i in 0..want.min(MAX_AGENTS + 1 - vs.len()) {
        let d = slots[i % slots.len()];
        let along = (i / slots.len()) as f64;
        let back = i % 2 == 1;
        let v = rng.range(0.8, 1.6);
        let s = s_ego + rng.range(-10.0, 50.0) + along * 8.0;
        let (path, so, dd) = if back { (1, length - s, -d) } else { (0, s, d) };
        let mut p = Vehicle::new(0, AgentClass::Pedestrian, Role::Walker, 0.6, 0.6, path, so, v);
        p.lat = Lat::fixed(dd);
        add(vs, p);
    }
}

/// Each arm's signal over the sample window (sample time, t = 0 at the sample's t = 0; the
/// window is [-2, 5] s). Plain junction scenes keep the ego's arm green throughout (with the
/// oncoming arm green too, or red for a protected left); a red-light scene holds the ego's arm
/// red while the cross street has green, or turns it green during the first 3 s.
fn signal_plan(oncoming_green: bool, red_light: bool, rng: &mut Rng) -> [Cycle; 4] {
    let cycle = |period: f64, offset: f64| Cycle { green: GREEN, yellow: YELLOW, period, offset };
    if red_light {
        if rng.chance(0.5) {
            // Cross street green over the whole window; ours turned red before it began.
            let oc = rng.range(-20.0, -2.5);
            let main = cycle(2.0 * PHASE, oc - PHASE);
            let cross = cycle(2.0 * PHASE, oc);
            return [main, cross, main, cross];
        }
        // All red at the start (the cross phase has ended), ours turns green at o.
        let o = rng.range(1.0, 3.0);
        let main = cycle(2.0 * PHASE, o);
        let cross = cycle(2.0 * PHASE, o - PHASE - 4.0);
        return [main, cross, main, cross];
    }
    let o = rng.range(-20.0, -2.5);
    if oncoming_green {
        let (main, cross) = (cycle(2.0 * PHASE, o), cycle(2.0 * PHASE, o + PHASE));
        [main, cross, main, cross]
    } else {
        // Three phases: ours (protected), the oncoming arm, the cross street.
        let cross = cycle(3.0 * PHASE, o + 2.0 * PHASE);
        [cycle(3.0 * PHASE, o), cross, cycle(3.0 * PHASE, o + PHASE), cross]
    }
}

/// True when the cycle shows green at some time of the sample window.
fn green_in_window(c: &Cycle) -> bool {
    (0..=70).any(|i| c.state(-2.0 + 0.1 * i as f64) == SignalState::Green)
}

fn junction(turn: Turn, red_light: bool, rng: &mut Rng) -> Scene {
    let lanes = if rng.chance(0.6) { 1 } else { 2 };
    let width = rng.range(3.2, 3.7);
    let corner = rng.range(6.0, 12.0);
    let limit = pick(rng, &[11.1, 13.9]);
    let mut j = Junction { lanes, width, corner, arm: 0.0, speed_limit: limit };
    j.arm = j.entry() + rng.range(85.0, 100.0);
    let style = Style::draw(rng);
    let allowed = |t: Turn| -> Vec<usize> { (0..lanes).filter(|&k| j.allows(k, t)).collect() };
    let ego_k = pick(rng, &allowed(turn));
    let oncoming_green = turn != Turn::Left && rng.chance(0.6);
    let signals = signal_plan(oncoming_green, red_light, rng);
    let approach = j.arm - j.entry();
    let stop_line = approach - 0.5;
    let (dist, v_ego) = if !red_light {
        let dist = rng.range(12.0, 55.0);
        (dist, rng.range(4.0, 11.0).min(3.0 + (4.0 * dist).sqrt()))
    } else if signals[0].state(-2.0) == SignalState::Red && green_in_window(&signals[0]) {
        // Waiting at (or rolling up to) the line for the green; the front bumper stays behind it.
        let dist = rng.range(6.0, 30.0);
        (dist, rng.range(0.0, 4.0).min((1.5 * (dist - 9.0)).max(0.0).sqrt()))
    } else {
        // Approaching a red it can stop for comfortably.
        let dist = rng.range(15.0, 55.0);
        (dist, rng.range(3.0, 10.0).min((2.5 * (dist - 6.0)).sqrt()))
    };
    let mut paths = Vec::new();
    let mut vs = Vec::new();
    let route_of = |a: usize, k: usize, t: Turn, paths: &mut Vec<Path>| {
        let (p, l) = j.route(a, k, t);
        paths.push(p);
        (paths.len() - 1, l)
    };
    let (p, l) = route_of(0, ego_k, turn, &mut paths);
    let mut ego = ego_vehicle(p, approach - dist, v_ego, &style, limit);
    ego.lanes = l.clone();
    ego.stop_line = Some(StopLine { at: stop_line, cycle: signals[0] });
    let route: Vec<u64> = l.iter().map(|x| x.0).collect();
    vs.push(ego);
    let cap = MAX_AGENTS.min(rng.range(8.0, MAX_AGENTS as f64 + 1.0) as usize);
    let mut next_id = 1u64;
    // Turns that cannot meet oncoming traffic (no lefts across an oncoming stream that gets green).
    let turn_for = |k: usize, green_opposite: bool, rng: &mut Rng| -> Turn {
        let ok: Vec<Turn> =
            Turn::ALL.into_iter().filter(|&t| j.allows(k, t) && !(green_opposite && t == Turn::Left)).collect();
        pick(rng, &ok)
    };
    for a in 0..4 {
        let green = signals[a].state(-2.0) == SignalState::Green;
        let green_opposite = green_in_window(&signals[(a + 2) % 4]);
        for k in 0..lanes {
            // Queue or flow on the incoming lane.
            let mut s = approach - if green { rng.range(0.0, 30.0) } else { rng.range(0.5, 1.5) };
            let ego_lane = a == 0 && k == ego_k;
            let v_flow = limit * rng.range(0.5, 0.85);
            let mut stopped = !green && rng.chance(0.6);
            let mut tail = approach - 0.5;
            while s > 5.0 && vs.len() <= cap {
                let (class, l, wd) = car(rng);
                let front = s;
                let centre = front - l / 2.0;
                let t = if ego_lane && rng.chance(0.5) { turn } else { turn_for(k, green_opposite, rng) };
                let ego_s = approach - dist;
                let clash = ego_lane
                    && centre + l / 2.0 > ego_s - 12.0 - v_ego * 1.5
                    && centre - l / 2.0 < ego_s + 10.0 + v_ego * 1.5;
                let (p, lanes_of) = route_of(a, k, t, &mut paths);
                let v = if stopped {
                    0.0
                } else if green {
                    v_flow
                } else {
                    // Slow enough to stop at 1.5 m/s² behind whatever is ahead.
                    v_flow.min((2.0 * 1.5 * (tail - front - 3.0).max(0.0)).sqrt())
                };
                if !clash && rng.chance(0.8) {
                    let mut veh = Vehicle::new(next_id, class, Role::Idm, l, wd, p, centre, v);
                    next_id += 1;
                    veh.lanes = lanes_of;
                    veh.v0 = limit * rng.range(0.8, 1.05);
                    veh.stop_line = Some(StopLine { at: stop_line, cycle: signals[a] });
                    tail = centre - l / 2.0;
                    vs.push(veh);
                }
                s -= l + if stopped { rng.range(2.5, 4.0) } else { 2.0 + v * 1.5 * rng.range(1.0, 2.0) + v * v / 3.0 };
                if stopped && rng.chance(0.3) {
                    stopped = false;
                }
            }
            // Traffic already leaving on the outgoing lane.
            let n_out = rng.below(3);
            for i in 0..n_out {
                if vs.len() > cap {
                    break;
                }
                let src: Vec<(usize, Turn)> = (0..4)
                    .flat_map(|b| Turn::ALL.into_iter().map(move |t| (b, t)))
                    .filter(|&(b, t)| t.exit(b) == a && j.allows(k, t))
                    .collect();
                let (b, t) = pick(rng, &src);
                let (class, l, wd) = car(rng);
                let (p, lanes_of) = route_of(b, k, t, &mut paths);
                let start = lanes_of[2].1 + 10.0 + 30.0 * i as f64 + rng.range(0.0, 20.0);
                let v = limit * rng.range(0.6, 0.9);
                let mut veh = Vehicle::new(next_id, class, Role::Idm, l, wd, p, start, v);
                next_id += 1;
                veh.lanes = lanes_of;
                veh.v0 = v;
                vs.push(veh);
            }
        }
    }
    // Pedestrians on the sidewalks along the arms, one per strip, walking out or in.
    let walkers = if rng.chance(0.5) { 1 + rng.below(3) } else { 0 };
    let mut strips: Vec<(usize, f64)> = (0..4).flat_map(|a| [(a, 1.0), (a, -1.0)]).collect();
    for _ in 0..walkers.min(MAX_AGENTS + 1 - vs.len()) {
        let (a, side) = strips.swap_remove(rng.below(strips.len()));
        let x = side * (j.half() + rng.range(1.0, 2.5));
        let len = j.arm - j.entry() - 2.0;
        let out = Path::chain(rotate(Pose::new(x, -j.entry() - 1.0, -FRAC_PI_2), a), &[(0.0, len)]);
        let path = if rng.chance(0.5) { out } else { out.reversed() };
        paths.push(path);
        let p = Vehicle::new(
            next_id,
            AgentClass::Pedestrian,
            Role::Walker,
            0.6,
            0.6,
            paths.len() - 1,
            rng.range(1.0, len - 1.0),
            rng.range(0.8, 1.6),
        );
        next_id += 1;
        vs.push(p);
    }
    let world = World { paths, topology: Topology::Junction };
    for v in vs.iter_mut().filter(|v| v.moves()) {
        let (a_lat, b) = if v.role == Role::Expert { (style.a_lat, 1.5) } else { (2.5, 2.0) };
        let horizon = v.v0 * WINDOW * 1.3 + 80.0;
        v.plan_curve_speed(&world.paths[v.path], a_lat, b, horizon);
    }
    Scene {
        layout: Layout::Junction { junction: j, route, signals },
        world,
        vehicles: vs,
        expert: Expert::new(style, None),
        command: turn.command(),
    }
}
