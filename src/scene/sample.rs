//! The scene model: one sample is one ego at t = 0 with everything in its ego frame.
//!
//! Frame: origin at the ego rear axle at t = 0, x forward, y left, heading counter-clockwise
//! from x; metres, radians, seconds. Time: 10 Hz frames, frame `T0 + k` is t = 0.1·k s. The
//! ego is logged over -2.0 s ..= +4.0 s (`NUM_FRAMES`); agents and traffic signals over
//! -2.0 s ..= +5.0 s (`AGENT_FRAMES`): NAVSIM's TTC looks 1 s past the 4 s plan. Plan step
//! τ ∈ 0..=8 is t = 0.5·τ s, frame `T0 + 5τ`.
//! Field names here are the MCAP message's field names (`docs/FORMAT.md`).

use serde::{Deserialize, Serialize};

pub use crate::geometry::{Point, Polygon, Pose, ego};

/// Log rate.
pub const HZ: f64 = 10.0;
/// Frames before t = 0 (2 s of history).
pub const HISTORY_FRAMES: usize = 20;
/// Frames after t = 0 (4 s of future).
pub const FUTURE_FRAMES: usize = 40;
/// Frames per sample: -2.0 s ..= +4.0 s (the ego's log).
pub const NUM_FRAMES: usize = HISTORY_FRAMES + 1 + FUTURE_FRAMES;
/// Frames of agent and signal future after t = 0 (5 s).
pub const AGENT_FUTURE_FRAMES: usize = 50;
/// Frames per agent and signal track: -2.0 s ..= +5.0 s. Sets written before agents carried
/// 5 s hold `NUM_FRAMES`; their last second is absent.
pub const AGENT_FRAMES: usize = HISTORY_FRAMES + 1 + AGENT_FUTURE_FRAMES;
/// Index of t = 0.
pub const T0: usize = HISTORY_FRAMES;
/// Plan poses (steps 1..=8, 2 Hz).
pub const PLAN_STEPS: usize = 8;
/// Label steps 0..=8 (step 0 is t = 0).
pub const LABEL_STEPS: usize = PLAN_STEPS + 1;
/// Frames between plan steps.
pub const FRAMES_PER_STEP: usize = 5;

/// Frame index of plan/label step `step` (0..=8).
pub const fn frame_of_step(step: usize) -> usize {
    T0 + FRAMES_PER_STEP * step
}

/// The other end of a lane adjacency.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LaneLink {
    pub id: u64,
    /// True when the neighbour is driven in the same direction as this lane.
    pub same_direction: bool,
}

/// One lane. Points run in the driving direction; `left`/`right` are seen in that direction.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Lane {
    pub id: u64,
    pub centerline: Vec<Point>,
    pub left_boundary: Vec<Point>,
    pub right_boundary: Vec<Point>,
    /// m/s.
    pub speed_limit: f64,
    pub successors: Vec<u64>,
    pub predecessors: Vec<u64>,
    pub left_neighbor: Option<LaneLink>,
    pub right_neighbor: Option<LaneLink>,
    /// True for lanes inside an intersection (connectors).
    #[serde(default)]
    pub in_intersection: bool,
}

impl Lane {
    /// The lane's area as one ring: its left boundary, then its right boundary reversed.
    pub fn ring(&self) -> Vec<Point> {
        self.left_boundary.iter().chain(self.right_boundary.iter().rev()).copied().collect()
    }
}

/// A traffic signal's indication for one lane connector at one frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SignalState {
    #[default]
    Unknown,
    Green,
    Yellow,
    Red,
}

/// The signal governing one lane connector: its state at every frame (`AGENT_FRAMES`, frame
/// `T0` at t = 0), as NAVSIM keys traffic lights by lane connector.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Signal {
    /// The lane (connector) id it governs.
    pub lane: u64,
    pub states: Vec<SignalState>,
}

impl Signal {
    /// The state at `frame`; `Unknown` outside the track.
    pub fn at(&self, frame: usize) -> SignalState {
        self.states.get(frame).copied().unwrap_or_default()
    }
}

/// The map around the ego.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Map {
    pub lanes: Vec<Lane>,
    /// The drivable region as the union already taken: polygons that neither overlap nor share
    /// edges, so every polygon edge is a true boundary of the drivable region.
    pub drivable: Vec<Polygon>,
    /// Lane ids of the ego's route, in order.
    pub route: Vec<u64>,
    /// Intersection areas (junction boxes) where the source has them; NAVSIM's TTC, driving
    /// direction and lane keeping rules key on them.
    #[serde(default)]
    pub intersections: Vec<Polygon>,
}

impl Map {
    /// The lanes of the route's roadblocks, as NAVSIM counts a lane on-route: the route lanes,
    /// the lanes driven the same way beside them (neighbour links, transitively), and the
    /// connectors that join the same roadblocks as a route connector does.
    pub fn route_roadblock_lanes(&self) -> Vec<u64> {
        let all: std::collections::BTreeSet<u64> = self.route_roadblocks().into_iter().flatten().collect();
        all.into_iter().collect()
    }

    /// The route's roadblocks in driving order, each the set of its lanes (`route_roadblock_lanes`
    /// is their union): a route lane's roadblock is it and the lanes driven the same way beside
    /// it, a route connector's the connectors joining the same roadblocks; a roadblock that
    /// repeats is kept at its first place (NAVSIM drops repeated roadblock ids the same way).
    pub fn route_roadblocks(&self) -> Vec<std::collections::BTreeSet<u64>> {
        use std::collections::{BTreeMap, BTreeSet};
        let by_id: BTreeMap<u64, &Lane> = self.lanes.iter().map(|l| (l.id, l)).collect();
        let block = |start: u64| -> BTreeSet<u64> {
            let mut seen = BTreeSet::from([start]);
            let mut todo = vec![start];
            while let Some(id) = todo.pop() {
                let Some(l) = by_id.get(&id) else { continue };
                for n in [l.left_neighbor, l.right_neighbor].into_iter().flatten() {
                    if n.same_direction && seen.insert(n.id) {
                        todo.push(n.id);
                    }
                }
            }
            seen
        };
        let mut out: Vec<BTreeSet<u64>> = Vec::new();
        for &id in &self.route {
            let mut lanes = block(id);
            // Connectors: any lane joining a predecessor block of a route lane to its successor
            // block belongs to that route lane's roadblock.
            if let Some(l) = by_id.get(&id).filter(|l| !l.predecessors.is_empty() && !l.successors.is_empty()) {
                let pre: BTreeSet<u64> = l.predecessors.iter().flat_map(|&p| block(p)).collect();
                let suc: BTreeSet<u64> = l.successors.iter().flat_map(|&s| block(s)).collect();
                for c in &self.lanes {
                    let joins =
                        c.predecessors.iter().any(|p| pre.contains(p)) && c.successors.iter().any(|s| suc.contains(s));
                    if c.in_intersection && joins {
                        lanes.insert(c.id);
                    }
                }
            }
            if !out.iter().any(|b| b.contains(&id)) {
                out.push(lanes);
            }
        }
        out
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AgentClass {
    Vehicle,
    Pedestrian,
    Cyclist,
    StaticObject,
}

/// An agent's box at one frame. `pose` is the box centre; velocity is in the ego frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct AgentState {
    pub present: bool,
    pub pose: Pose,
    pub vx: f64,
    pub vy: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Agent {
    pub id: u64,
    pub class: AgentClass,
    pub length: f64,
    pub width: f64,
    /// `AGENT_FRAMES` states (`NUM_FRAMES` in sets written before 5 s futures), frame `T0`
    /// at t = 0.
    pub states: Vec<AgentState>,
}

impl Agent {
    /// The state at `frame` when present; frames past the track are absent.
    pub fn at(&self, frame: usize) -> Option<&AgentState> {
        self.states.get(frame).filter(|s| s.present)
    }
}

/// The logged ego at one frame (rear axle).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EgoState {
    pub pose: Pose,
    /// Signed speed along the heading, m/s.
    pub speed: f64,
    /// Longitudinal acceleration, m/s².
    pub acceleration: f64,
    /// Lateral (left) velocity in the vehicle frame, m/s.
    #[serde(default)]
    pub lateral_velocity: f64,
    /// Lateral (left) acceleration in the vehicle frame, m/s².
    #[serde(default)]
    pub lateral_acceleration: f64,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DrivingCommand {
    Left,
    #[default]
    Straight,
    Right,
    Unknown,
}

/// Where a sample was cut from: consecutive samples of one log are consecutive frames (NAVSIM
/// v2's two-frame extended comfort compares plans 0.5 s apart).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LogTime {
    /// The recording and its ego, e.g. `USA_US101-1_1_T-1/v123`.
    pub log: String,
    /// t = 0 in the recording's time, s.
    pub time: f64,
    /// The import checks the recording failed (`import commonroad --lenient`, see
    /// `scene::commonroad::consistency`); empty when it passed them.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub failed_checks: Vec<String>,
}

/// One training/evaluation sample.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// Unique within a set, e.g. `synth-000042` or `USA_US101-1_1_T-1/v123/t4.0`.
    pub token: String,
    pub map: Map,
    pub agents: Vec<Agent>,
    /// `NUM_FRAMES` ego states; `ego[T0].pose` is the origin.
    pub ego: Vec<EgoState>,
    pub command: DrivingCommand,
    /// Signal states of lane connectors (empty where the source has no signals).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub signals: Vec<Signal>,
    /// The log and time the sample comes from, where known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<LogTime>,
}

/// What a malformed sample breaks.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SampleError {
    #[error("sample '{0}': expected {NUM_FRAMES} ego states, found {1}")]
    EgoFrames(String, usize),
    #[error("sample '{0}': agent {1} has {2} states, expected {AGENT_FRAMES} (or {NUM_FRAMES})")]
    AgentFrames(String, u64, usize),
    #[error("sample '{0}': signal of lane {1} has {2} states, expected {AGENT_FRAMES}")]
    SignalFrames(String, u64, usize),
    #[error("sample '{0}': non-finite value in {1}")]
    NonFinite(String, String),
    #[error("sample '{0}': agent {1} has a non-positive size")]
    AgentSize(String, u64),
    #[error(
        "sample '{0}': {1} outside the bounds of a scene set (coordinates within {MAX_COORD} m of the ego, headings within {MAX_HEADING} rad, sizes and speeds within {MAX_SIZE} m and {MAX_SPEED} m/s)"
    )]
    OutOfBounds(String, String),
}

/// The bounds of every number of a sample, checked wherever one is read or written: a
/// coordinate lies within this of the ego, m (the importer's bound on a file's coordinates; the
/// tables' poses lie within 1000 m) ...
pub const MAX_COORD: f64 = 1e5;
/// ... a heading within this, rad (the tables' bound) ...
pub const MAX_HEADING: f64 = 1e6;
/// ... a box's length and width within this, m ...
pub const MAX_SIZE: f64 = 1e3;
/// ... and a speed, a velocity component, an acceleration within this (m/s, m/s²).
pub const MAX_SPEED: f64 = 1e4;

impl Sample {
    /// Checks the shape and finiteness invariants every consumer relies on.
    pub fn validate(&self) -> Result<(), SampleError> {
        let t = || self.token.clone();
        if self.ego.len() != NUM_FRAMES {
            return Err(SampleError::EgoFrames(t(), self.ego.len()));
        }
        let coord = |v: f64| v.abs() <= MAX_COORD;
        let pose_ok = |p: &Pose| p.is_finite() && coord(p.x) && coord(p.y) && p.heading.abs() <= MAX_HEADING;
        let rate = |v: f64| v.abs() <= MAX_SPEED;
        for e in &self.ego {
            let lateral = e.lateral_velocity.is_finite() && e.lateral_acceleration.is_finite();
            if !(e.pose.is_finite() && e.speed.is_finite() && e.acceleration.is_finite() && lateral) {
                return Err(SampleError::NonFinite(t(), "ego".into()));
            }
            let rates = [e.speed, e.acceleration, e.lateral_velocity, e.lateral_acceleration];
            if !(pose_ok(&e.pose) && rates.into_iter().all(rate)) {
                return Err(SampleError::OutOfBounds(t(), "an ego state".into()));
            }
        }
        for a in &self.agents {
            if a.states.len() != AGENT_FRAMES && a.states.len() != NUM_FRAMES {
                return Err(SampleError::AgentFrames(t(), a.id, a.states.len()));
            }
            if !(a.length > 0.0 && a.width > 0.0) {
                return Err(SampleError::AgentSize(t(), a.id));
            }
            if a.states.iter().any(|s| s.present && !(s.pose.is_finite() && s.vx.is_finite() && s.vy.is_finite())) {
                return Err(SampleError::NonFinite(t(), format!("agent {}", a.id)));
            }
            let state_ok = |s: &AgentState| !s.present || (pose_ok(&s.pose) && rate(s.vx) && rate(s.vy));
            if !(a.length <= MAX_SIZE && a.width <= MAX_SIZE && a.states.iter().all(state_ok)) {
                return Err(SampleError::OutOfBounds(t(), format!("agent {}", a.id)));
            }
        }
        let finite_pts = |p: &[Point]| p.iter().all(|q| q[0].is_finite() && q[1].is_finite());
        let near = |p: &[Point]| p.iter().all(|q| coord(q[0]) && coord(q[1]));
        for l in &self.map.lanes {
            if !(finite_pts(&l.centerline) && finite_pts(&l.left_boundary) && finite_pts(&l.right_boundary)) {
                return Err(SampleError::NonFinite(t(), format!("lane {}", l.id)));
            }
            if !(near(&l.centerline) && near(&l.left_boundary) && near(&l.right_boundary) && rate(l.speed_limit)) {
                return Err(SampleError::OutOfBounds(t(), format!("lane {}", l.id)));
            }
        }
        for (what, polygons) in [("drivable region", &self.map.drivable), ("intersection", &self.map.intersections)] {
            for p in polygons {
                if !(finite_pts(&p.exterior) && p.holes.iter().all(|h| finite_pts(h))) {
                    return Err(SampleError::NonFinite(t(), what.into()));
                }
                if !(near(&p.exterior) && p.holes.iter().all(|h| near(h))) {
                    return Err(SampleError::OutOfBounds(t(), format!("a vertex of the {what}")));
                }
            }
        }
        for sg in &self.signals {
            if sg.states.len() != AGENT_FRAMES {
                return Err(SampleError::SignalFrames(t(), sg.lane, sg.states.len()));
            }
        }
        if self.source.as_ref().is_some_and(|s| !s.time.is_finite()) {
            return Err(SampleError::NonFinite(t(), "source time".into()));
        }
        Ok(())
    }

    /// The expert plan: logged ego poses at steps 1..=8.
    pub fn expert_plan(&self) -> [Pose; PLAN_STEPS] {
        std::array::from_fn(|i| self.ego[frame_of_step(i + 1)].pose)
    }

    /// The signal of lane `lane`, if it has one.
    pub fn signal(&self, lane: u64) -> Option<&Signal> {
        self.signals.iter().find(|s| s.lane == lane)
    }
}
