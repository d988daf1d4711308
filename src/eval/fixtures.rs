//! Hand-built scenes for the evaluator's tests and `bench score`: a straight two-lane road
//! along +x (ego lane centred on y = 0, a same-direction lane to its left), the ego driving
//! it at constant speed, and tracks at constant velocity; variants with the left lane
//! oncoming, and with a signalled connector across a junction box.

use crate::scene::sample::*;

/// Lane width, m.
pub const LANE_WIDTH: f64 = 3.5;
/// Road extent along x, m.
pub const ROAD: (f64, f64) = (-60.0, 200.0);

/// A straight lane along +x through the points at `xs`, centred on `y`, unlinked.
fn strip(id: u64, xs: &[f64], y: f64, speed_limit: f64) -> Lane {
    let line = |dy: f64| xs.iter().map(|&x| [x, y + dy]).collect::<Vec<Point>>();
    Lane {
        id,
        centerline: line(0.0),
        left_boundary: line(LANE_WIDTH / 2.0),
        right_boundary: line(-LANE_WIDTH / 2.0),
        speed_limit,
        successors: vec![],
        predecessors: vec![],
        left_neighbor: None,
        right_neighbor: None,
        in_intersection: false,
    }
}

fn lane(id: u64, y: f64, speed_limit: f64) -> Lane {
    Lane {
        left_neighbor: (id == 1).then_some(LaneLink { id: 2, same_direction: true }),
        right_neighbor: (id == 2).then_some(LaneLink { id: 1, same_direction: true }),
        ..strip(id, &[ROAD.0, 0.0, ROAD.1], y, speed_limit)
    }
}

/// Time of frame `f`, s.
pub fn time_of(frame: usize) -> f64 {
    (frame as f64 - T0 as f64) / HZ
}

/// The road with the ego at the origin driving `speed` m/s, logged at constant speed.
pub fn straight_road(speed: f64, speed_limit: f64) -> Sample {
    let (lo, hi) = (-LANE_WIDTH / 2.0, 1.5 * LANE_WIDTH);
    let drivable = Polygon { exterior: vec![[ROAD.0, lo], [ROAD.1, lo], [ROAD.1, hi], [ROAD.0, hi]], holes: vec![] };
    let ego = (0..NUM_FRAMES)
        .map(|f| EgoState { pose: Pose::new(speed * time_of(f), 0.0, 0.0), speed, ..Default::default() })
        .collect();
    Sample {
        token: "fixture-straight".into(),
        map: Map {
            lanes: vec![lane(1, 0.0, speed_limit), lane(2, LANE_WIDTH, speed_limit)],
            drivable: vec![drivable],
            route: vec![1],
            intersections: vec![],
        },
        agents: vec![],
        ego,
        command: DrivingCommand::Straight,
        ..Default::default()
    }
}

/// `straight_road` with the left lane driven the other way (oncoming, off the route).
pub fn two_way_road(speed: f64, speed_limit: f64) -> Sample {
    let mut s = straight_road(speed, speed_limit);
    let l = &mut s.map.lanes[1];
    l.centerline.reverse();
    std::mem::swap(&mut l.left_boundary, &mut l.right_boundary);
    l.left_boundary.reverse();
    l.right_boundary.reverse();
    l.left_neighbor = Some(LaneLink { id: 1, same_direction: false });
    l.right_neighbor = None;
    s.map.lanes[0].left_neighbor = Some(LaneLink { id: 2, same_direction: false });
    s
}

/// Where the junction of `signalled_road` starts and ends along x, m.
pub const JUNCTION: (f64, f64) = (40.0, 60.0);
/// Where the logged ego of a red `signalled_road` stops its front bumper before the junction, m.
pub const STOP_GAP: f64 = 3.0;

/// Braking at constant deceleration from `speed` to a stop after `distance` m: the position at
/// time `t` ≥ 0.
pub fn stopping(speed: f64, distance: f64, t: f64) -> f64 {
    let t = t.min(2.0 * distance / speed);
    speed * t - speed * speed / (4.0 * distance) * t * t
}

/// The ego lane cut at a junction box x ∈ `JUNCTION`: lane 1 up to it, connector 3 (in the
/// junction, with a signal in `state` at every frame) across it, lane 4 after it; route
/// 1, 3, 4. The left lane stays as in `straight_road`. On red the logged ego stops with its
/// front bumper `STOP_GAP` before the junction.
pub fn signalled_road(speed: f64, speed_limit: f64, state: SignalState) -> Sample {
    let mut s = straight_road(speed, speed_limit);
    let piece = |id: u64, from: f64, to: f64| strip(id, &[from, to], 0.0, speed_limit);
    let mut approach = piece(1, ROAD.0, JUNCTION.0);
    approach.successors = vec![3];
    approach.left_neighbor = Some(LaneLink { id: 2, same_direction: true });
    let mut connector = piece(3, JUNCTION.0, JUNCTION.1);
    (connector.predecessors, connector.successors, connector.in_intersection) = (vec![1], vec![4], true);
    let mut exit = piece(4, JUNCTION.1, ROAD.1);
    exit.predecessors = vec![3];
    s.map.lanes = vec![approach, s.map.lanes[1].clone(), connector, exit];
    s.map.route = vec![1, 3, 4];
    let (a, b) = JUNCTION;
    let h = 1.5 * LANE_WIDTH;
    s.map.intersections = vec![Polygon { exterior: vec![[a, -h], [b, -h], [b, h], [a, h]], holes: vec![] }];
    s.signals = vec![Signal { lane: 3, states: vec![state; AGENT_FRAMES] }];
    if state == SignalState::Red {
        let d = JUNCTION.0 - STOP_GAP - ego::REAR_AXLE_TO_FRONT;
        for f in T0..NUM_FRAMES {
            let t = time_of(f);
            let (x, x1) = (stopping(speed, d, t), stopping(speed, d, t + 1.0 / HZ));
            s.ego[f] = EgoState { pose: Pose::new(x, 0.0, 0.0), speed: (x1 - x) * HZ, ..Default::default() };
        }
    }
    s
}

/// Adds a track at `pose` (box centre, t = 0) moving at `vx` along +x.
pub fn add_track(sample: &mut Sample, class: AgentClass, pose: Pose, vx: f64, length: f64, width: f64) {
    let id = sample.agents.len() as u64 + 100;
    let states = (0..AGENT_FRAMES)
        .map(|f| AgentState { present: true, pose: Pose { x: pose.x + vx * time_of(f), ..pose }, vx, vy: 0.0 })
        .collect();
    sample.agents.push(Agent { id, class, length, width, states });
}

/// Adds a track whose state at time t (s) is `at(t)` (present at every frame).
pub fn add_trajectory(sample: &mut Sample, class: AgentClass, length: f64, width: f64, at: impl Fn(f64) -> AgentState) {
    let id = sample.agents.len() as u64 + 100;
    let states = (0..AGENT_FRAMES).map(|f| at(time_of(f))).collect();
    sample.agents.push(Agent { id, class, length, width, states });
}

/// A car (4.5 × 1.9 m) whose rear bumper is `gap` m ahead of the ego's front bumper at t = 0.
pub fn add_car_ahead(sample: &mut Sample, gap: f64, y: f64, vx: f64) {
    let x = ego::REAR_AXLE_TO_FRONT + gap + 2.25;
    add_track(sample, AgentClass::Vehicle, Pose::new(x, y, 0.0), vx, 4.5, 1.9);
}

/// A plan from a function of time (s) to an ego-frame pose.
pub fn plan_from(f: impl Fn(f64) -> Pose) -> [Pose; PLAN_STEPS] {
    std::array::from_fn(|i| f(0.5 * (i + 1) as f64))
}

/// Driving straight on at `speed`.
pub fn constant_speed_plan(speed: f64) -> [Pose; PLAN_STEPS] {
    plan_from(|t| Pose::new(speed * t, 0.0, 0.0))
}
