//! What the evaluator builds once per sample: the drivable region, lane polygons, the route
//! centreline, every track's box at each of the 41 scored frames, and the tracks the logged
//! ego already overlaps at t = 0 (ignored by NC and TTC, as NAVSIM's observation does).

use super::NUM_STATES;
use super::path::Path;
use super::tracker::SimState;
use crate::geometry::{Obb, Region, ego_footprint, obb_overlap, ring_contains};
use crate::scene::model::{AgentClass, Lane, Point, Sample, T0};

/// A lane's area: its left boundary then its right boundary reversed.
#[derive(Clone, Debug)]
pub struct LanePolygon {
    pub id: u64,
    pub ring: Vec<Point>,
    pub lo: Point,
    pub hi: Point,
    pub in_intersection: bool,
    pub speed_limit: f64,
}

impl LanePolygon {
    fn new(l: &Lane) -> Option<Self> {
        let ring: Vec<Point> = l.left_boundary.iter().chain(l.right_boundary.iter().rev()).copied().collect();
        if ring.len() < 3 {
            return None;
        }
        let lo = ring.iter().fold([f64::INFINITY; 2], |a, p| [a[0].min(p[0]), a[1].min(p[1])]);
        let hi = ring.iter().fold([f64::NEG_INFINITY; 2], |a, p| [a[0].max(p[0]), a[1].max(p[1])]);
        Some(Self { id: l.id, ring, lo, hi, in_intersection: l.in_intersection, speed_limit: l.speed_limit })
    }

    pub fn contains(&self, p: Point) -> bool {
        p[0] >= self.lo[0]
            && p[0] <= self.hi[0]
            && p[1] >= self.lo[1]
            && p[1] <= self.hi[1]
            && ring_contains(&self.ring, p)
    }
}

/// A track's box at one scored frame.
#[derive(Clone, Copy, Debug)]
pub struct TrackBox {
    /// Index into `EvalScene::tracks`.
    pub track: usize,
    pub obb: Obb,
    pub vx: f64,
    pub vy: f64,
}

#[derive(Clone, Copy, Debug)]
pub struct Track {
    pub id: u64,
    /// Vehicles, pedestrians and cyclists; static objects are not agents (NC 0.5, always
    /// "stopped").
    pub is_agent: bool,
    /// Overlapping the logged ego at t = 0: never a collision or TTC infraction.
    pub ignored: bool,
}

#[derive(Clone, Debug)]
pub struct EvalScene {
    pub token: String,
    pub region: Region,
    pub lanes: Vec<LanePolygon>,
    pub route: Path,
    /// Speed limit of the route lane at the ego, m/s (PDM-Closed's target).
    pub speed_limit: f64,
    pub tracks: Vec<Track>,
    /// Boxes present at state k (frame T0 + k), k = 0..41.
    pub boxes: Vec<Vec<TrackBox>>,
    pub init: SimState,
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
        sample.validate().map_err(|e| SceneError::Invalid(sample.token.clone(), e.to_string()))?;
        let map = &sample.map;
        let route_lanes: Vec<&Lane> =
            map.route.iter().filter_map(|id| map.lanes.iter().find(|l| l.id == *id)).collect();
        let route = Path::new(route_lanes.iter().flat_map(|l| l.centerline.iter().copied()))
            .ok_or_else(|| SceneError::NoRoute(sample.token.clone(), map.route.clone()))?;
        let init = SimState::from_log(&sample.ego[T0]);
        let origin = [init.pose.x, init.pose.y];
        let speed_limit = route_lanes
            .iter()
            .filter_map(|l| LanePolygon::new(l))
            .find(|l| l.contains(origin))
            .map(|l| l.speed_limit)
            .or_else(|| route_lanes.first().map(|l| l.speed_limit))
            .unwrap_or(0.0);
        let ego0 = ego_footprint(init.pose);
        let tracks = sample
            .agents
            .iter()
            .map(|a| {
                let ignored = a.at(T0).is_some_and(|s| obb_overlap(&ego0, &Obb::centered(s.pose, a.length, a.width)));
                Track { id: a.id, is_agent: a.class != AgentClass::StaticObject, ignored }
            })
            .collect();
        let boxes = (0..NUM_STATES)
            .map(|k| {
                sample
                    .agents
                    .iter()
                    .enumerate()
                    .filter_map(|(i, a)| {
                        let s = a.at(T0 + k)?;
                        Some(TrackBox { track: i, obb: Obb::centered(s.pose, a.length, a.width), vx: s.vx, vy: s.vy })
                    })
                    .collect()
            })
            .collect();
        Ok(Self {
            token: sample.token.clone(),
            region: Region::new(&map.drivable),
            lanes: map.lanes.iter().filter_map(LanePolygon::new).collect(),
            route,
            speed_limit,
            tracks,
            boxes,
            init,
        })
    }
}
