//! Hand-built scenes for the evaluator's tests and `bench score`: a straight two-lane road
//! along +x (ego lane centred on y = 0, a same-direction lane to its left), the ego driving
//! it at constant speed, and tracks at constant velocity.

use crate::scene::model::*;

/// Lane width, m.
pub const LANE_WIDTH: f64 = 3.5;
/// Road extent along x, m.
pub const ROAD: (f64, f64) = (-60.0, 200.0);

fn lane(id: u64, y: f64, speed_limit: f64) -> Lane {
    let xs = [ROAD.0, 0.0, ROAD.1];
    let line = |dy: f64| xs.iter().map(|&x| [x, y + dy]).collect::<Vec<Point>>();
    Lane {
        id,
        centerline: line(0.0),
        left_boundary: line(LANE_WIDTH / 2.0),
        right_boundary: line(-LANE_WIDTH / 2.0),
        speed_limit,
        successors: vec![],
        predecessors: vec![],
        left_neighbor: (id == 1).then_some(LaneLink { id: 2, same_direction: true }),
        right_neighbor: (id == 2).then_some(LaneLink { id: 1, same_direction: true }),
        in_intersection: false,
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
        .map(|f| EgoState { pose: Pose::new(speed * time_of(f), 0.0, 0.0), speed, acceleration: 0.0 })
        .collect();
    Sample {
        token: "fixture-straight".into(),
        map: Map {
            lanes: vec![lane(1, 0.0, speed_limit), lane(2, LANE_WIDTH, speed_limit)],
            drivable: vec![drivable],
            route: vec![1],
        },
        agents: vec![],
        ego,
        command: DrivingCommand::Straight,
    }
}

/// Adds a track at `pose` (box centre, t = 0) moving at `vx` along +x.
pub fn add_track(sample: &mut Sample, class: AgentClass, pose: Pose, vx: f64, length: f64, width: f64) {
    let id = sample.agents.len() as u64 + 100;
    let states = (0..NUM_FRAMES)
        .map(|f| AgentState { present: true, pose: Pose { x: pose.x + vx * time_of(f), ..pose }, vx, vy: 0.0 })
        .collect();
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
