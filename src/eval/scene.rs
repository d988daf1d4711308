//! What the evaluator builds once per sample: the drivable region, lane polygons (which of them
//! are on the route's roadblocks), the intersection areas, the route centreline, the ground
//! truth observation (`observation`), the logged start and the logged past (history comfort).

use super::observation::Observation;
use super::path::Path;
use super::profile::SpeedFit;
use super::tracker::SimState;
use crate::geometry::{Region, ring_contains};
use crate::scene::sample::{AgentClass, Lane, PLAN_STEPS, Point, Pose, Sample, T0};

/// History comfort pads a plan with the logged ego at t = -1.5 ..= -0.2 s: NAVSIM samples its
/// 1.5 s past trajectory every 0.1 s from its start and drops the last two samples
/// (`arange(start, end)` excludes t = 0, then `[:-1]` drops -0.1 s; `pdm_scorer.py`).
pub const HISTORY_COMFORT_FROM: usize = 15;
pub const HISTORY_COMFORT_TO: usize = 2;

/// A lane's area: its left boundary then its right boundary reversed.
#[derive(Clone, Debug)]
pub struct LanePolygon {
    pub id: u64,
    pub ring: Vec<Point>,
    pub lo: Point,
    pub hi: Point,
    /// In one of the route's roadblocks (`Map::route_roadblock_lanes`).
    pub on_route: bool,
    pub speed_limit: f64,
}

impl LanePolygon {
    fn new(l: &Lane, on_route: bool) -> Option<Self> {
        let ring = l.ring();
        if ring.len() < 3 {
            return None;
        }
        let lo = ring.iter().fold([f64::INFINITY; 2], |a, p| [a[0].min(p[0]), a[1].min(p[1])]);
        let hi = ring.iter().fold([f64::NEG_INFINITY; 2], |a, p| [a[0].max(p[0]), a[1].max(p[1])]);
        Some(Self { id: l.id, ring, lo, hi, on_route, speed_limit: l.speed_limit })
    }

    pub fn contains(&self, p: Point) -> bool {
        p[0] >= self.lo[0]
            && p[0] <= self.hi[0]
            && p[1] >= self.lo[1]
            && p[1] <= self.hi[1]
            && ring_contains(&self.ring, p)
    }
}

/// An object at t = 0, as PDM-Closed's forecast sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Detection {
    pub id: u64,
    pub class: AgentClass,
    pub pose: Pose,
    pub length: f64,
    pub width: f64,
    pub vx: f64,
    pub vy: f64,
}

/// How a scene is evaluated beyond NAVSIM's definition.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EvalOptions {
    /// The tracker's speed-fit penalty (`SpeedFit::Navsim` reproduces the benchmark).
    pub speed_fit: SpeedFit,
}

#[derive(Clone, Debug)]
pub struct EvalScene {
    pub token: String,
    pub region: Region,
    pub lanes: Vec<LanePolygon>,
    /// Intersection areas: NAVSIM's `SemanticMapLayer.INTERSECTION`.
    pub intersections: Region,
    /// The route centreline as NAVSIM builds it (`centerline`).
    pub route: Path,
    /// Speed limit of the starting lane (`centerline`), m/s (PDM-Closed's target).
    pub speed_limit: f64,
    /// The logged future everything is scored against.
    pub truth: Observation,
    /// Objects at t = 0 (PDM-Closed forecasts them).
    pub detections: Vec<Detection>,
    pub init: SimState,
    /// The logged ego at t = -1.5 ..= -0.2 s (history comfort).
    pub history: Vec<SimState>,
    /// The logged ego's plan (v2's human penalty filter scores it).
    pub expert_plan: [Pose; PLAN_STEPS],
    pub options: EvalOptions,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SceneError {
    #[error("sample '{0}': {1}")]
    Invalid(String, String),
    #[error("sample '{0}': the route has no centreline (route lanes {1:?})")]
    NoRoute(String, Vec<u64>),
}

impl EvalScene {
    pub fn new(sample: &Sample) -> Result<Self, SceneError> {
        Self::with_options(sample, EvalOptions::default())
    }

    pub fn with_options(sample: &Sample, options: EvalOptions) -> Result<Self, SceneError> {
        sample.validate().map_err(|e| SceneError::Invalid(sample.token.clone(), e.to_string()))?;
        let map = &sample.map;
        let init = SimState::from_log(&sample.ego[T0]);
        let (route, speed_limit) = super::centerline::route_centerline(map, init.pose)
            .ok_or_else(|| SceneError::NoRoute(sample.token.clone(), map.route.clone()))?;
        let on_route = map.route_roadblock_lanes();
        let detections = sample
            .agents
            .iter()
            .filter_map(|a| {
                let s = a.at(T0)?;
                Some(Detection {
                    id: a.id,
                    class: a.class,
                    pose: s.pose,
                    length: a.length,
                    width: a.width,
                    vx: s.vx,
                    vy: s.vy,
                })
            })
            .collect();
        let history =
            (T0 - HISTORY_COMFORT_FROM..=T0 - HISTORY_COMFORT_TO).map(|f| SimState::from_log(&sample.ego[f])).collect();
        Ok(Self {
            token: sample.token.clone(),
            region: Region::new(&map.drivable),
            lanes: map.lanes.iter().filter_map(|l| LanePolygon::new(l, on_route.contains(&l.id))).collect(),
            intersections: Region::new(&map.intersections),
            route,
            speed_limit,
            truth: Observation::ground_truth(sample, &on_route),
            detections,
            init,
            history,
            expert_plan: sample.expert_plan(),
            options,
        })
    }

    /// True when `p` lies in an intersection area.
    pub fn in_intersection(&self, p: Point) -> bool {
        !self.intersections.rings.is_empty() && self.intersections.contains(p)
    }
}
