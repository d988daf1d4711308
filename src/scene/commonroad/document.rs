//! The CommonRoad document model: what the importer keeps of a scenario file, version-neutral.
//!
//! World frame of the file, metres, radians; every time is in seconds from the scenario start
//! (the parser converts time steps). Obstacle poses are the centre of their bounding rectangle.

use crate::scene::sample::{AgentClass, LaneLink, Point};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Version {
    V2018a,
    V2018b,
    V2020a,
}

impl Version {
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "2018a" => Some(Self::V2018a),
            "2018b" => Some(Self::V2018b),
            "2020a" => Some(Self::V2020a),
            _ => None,
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct Lanelet {
    pub id: u64,
    /// Both bounds run in the driving direction.
    pub left: Vec<Point>,
    pub right: Vec<Point>,
    pub predecessors: Vec<u64>,
    pub successors: Vec<u64>,
    pub adjacent_left: Option<LaneLink>,
    pub adjacent_right: Option<LaneLink>,
    /// m/s, from `<speedLimit>` (2018) or a speed-limit traffic sign (2020a).
    pub speed_limit: Option<f64>,
    /// Named as a successor of an intersection incoming (2020a).
    pub in_intersection: bool,
    /// `trafficLightRef`s of the lanelet (2020a): the lights at its end.
    pub traffic_lights: Vec<u64>,
}

/// A traffic light's colour in the file (2020a `<color>`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Color {
    Red,
    RedYellow,
    Yellow,
    Green,
    Inactive,
}

/// Which turns of an incoming a light governs (2020a `<direction>`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Directions {
    pub left: bool,
    pub straight: bool,
    pub right: bool,
}

/// A fixed-time traffic light (2020a): its cycle in time steps from `offset`.
#[derive(Clone, Debug, PartialEq)]
pub struct TrafficLight {
    pub id: u64,
    /// (colour, duration in time steps), in cycle order.
    pub cycle: Vec<(Color, u64)>,
    pub offset: u64,
    pub directions: Directions,
    pub active: bool,
}

impl TrafficLight {
    /// The colour at time step `step` (commonroad-io's rule: the cycle repeats from `offset`,
    /// and runs backwards periodically before it).
    pub fn color_at(&self, step: i64) -> Color {
        let period: u64 = self.cycle.iter().map(|c| c.1).sum();
        if !self.active || period == 0 {
            return Color::Inactive;
        }
        let mut u = (step - self.offset as i64).rem_euclid(period as i64) as u64;
        for &(c, d) in &self.cycle {
            if u < d {
                return c;
            }
            u -= d;
        }
        unreachable!("u < period")
    }
}

/// One approach of an intersection (2020a `<incoming>`).
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Incoming {
    pub lanelets: Vec<u64>,
    pub right: Vec<u64>,
    pub straight: Vec<u64>,
    pub left: Vec<u64>,
}

#[derive(Clone, Debug, PartialEq, Default)]
pub struct Intersection {
    pub id: u64,
    pub incomings: Vec<Incoming>,
}

impl Intersection {
    /// Every connector lanelet of the intersection.
    pub fn connectors(&self) -> impl Iterator<Item = u64> + '_ {
        self.incomings.iter().flat_map(|i| i.right.iter().chain(&i.straight).chain(&i.left)).copied()
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    Dynamic,
    Static,
}

/// One recorded state, already moved to the centre of the obstacle's bounding rectangle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct State {
    /// Seconds from the scenario start.
    pub time: f64,
    pub x: f64,
    pub y: f64,
    pub heading: f64,
    /// Signed speed along the heading, m/s.
    pub velocity: Option<f64>,
    /// Longitudinal acceleration, m/s².
    pub acceleration: Option<f64>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Obstacle {
    pub id: u64,
    pub role: Role,
    /// The CommonRoad type as written (`car`, `parkedVehicle`, ...).
    pub kind: String,
    pub class: AgentClass,
    /// Bounding rectangle, m.
    pub length: f64,
    pub width: f64,
    /// Sorted by time; a static obstacle has one.
    pub states: Vec<State>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Document {
    pub benchmark_id: String,
    pub version: Version,
    /// `timeStepSize`, s (or the importer's `--time-step` in its place).
    pub time_step: f64,
    /// The file's times are time steps (converted to seconds with `time_step`), not seconds.
    pub times_in_steps: bool,
    pub lanelets: Vec<Lanelet>,
    pub obstacles: Vec<Obstacle>,
    pub traffic_lights: Vec<TrafficLight>,
    pub intersections: Vec<Intersection>,
    /// Things the importer approximated (non-rectangle shapes, unknown types, ...).
    pub warnings: Vec<String>,
}

/// Maps a CommonRoad obstacle type to the scene model's classes.
///
/// Static obstacles are static objects whatever their type. Motorcycles are vehicles: they
/// travel in lanes at traffic speed, which is what the at-fault and TTC rules of the evaluator
/// key on; bicycles are cyclists. An unknown moving type is treated as a vehicle (the cautious
/// reading on a road). Returns `None` for a type the format does not define.
pub fn class_of(role: Role, kind: &str) -> Option<AgentClass> {
    let known_static = ["parkedVehicle", "constructionZone", "roadBoundary", "building", "pillar", "median_strip"];
    let class = match kind {
        "car" | "truck" | "bus" | "motorcycle" | "priorityVehicle" | "taxi" | "train" | "vehicle" | "unknown" => {
            AgentClass::Vehicle
        }
        "pedestrian" => AgentClass::Pedestrian,
        "bicycle" => AgentClass::Cyclist,
        k if known_static.contains(&k) => AgentClass::StaticObject,
        _ => return None,
    };
    Some(if role == Role::Static { AgentClass::StaticObject } else { class })
}
