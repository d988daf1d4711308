//! What the ego is scored against, frame by frame (NAVSIM's `PDMObservation`): every track's box
//! at frames t = 0 ..= 5 s, what each track is (its "unique object", the state it had when it
//! first appeared), and the red lights on the route.
//!
//! The ground truth is the logged future (`update_detections_tracks` in the metric cache): all
//! tracks, none ignored, each typed by its first appearance at or after t = 0. PDM-Closed builds
//! its own forecast observation (`pdm_closed::forecast`) of the same shape.

use crate::geometry::Obb;
use crate::scene::sample::{AGENT_FUTURE_FRAMES, AgentClass, Point, Sample, SignalState, T0};

/// Frames of an observation: t = 0 ..= 5 s (NC reads 0..=40, TTC up to 49).
pub const OBSERVATION_FRAMES: usize = AGENT_FUTURE_FRAMES + 1;
/// A track at or below this speed is stopped (`is_track_stopped`), m/s.
pub const TRACK_STOPPED_SPEED: f64 = 5e-2;

/// One tracked object, as its unique object describes it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Track {
    pub id: u64,
    /// Vehicles, pedestrians and cyclists (NAVSIM's `AGENT_TYPES`); static objects are not
    /// agents (NC 0.5, always stopped).
    pub is_agent: bool,
    /// Stopped when first seen: the collision typing's "track stopped".
    pub stopped: bool,
    /// Heading and velocity when first seen (PDM-Closed projects a leader's speed with them).
    pub heading: f64,
    pub vx: f64,
    pub vy: f64,
    /// Never a collision or TTC infraction (PDM-Closed's t = 0 overlaps; none in the truth).
    pub ignored: bool,
}

/// A track's box at one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackBox {
    /// Index into `Observation::tracks`.
    pub track: usize,
    pub obb: Obb,
}

/// A red light: the area of the lane connector it holds.
#[derive(Clone, Debug, PartialEq)]
pub struct RedLight {
    pub lane: u64,
    pub ring: Vec<Point>,
    pub lo: Point,
    pub hi: Point,
}

impl RedLight {
    pub fn new(lane: u64, ring: Vec<Point>) -> Self {
        let lo = ring.iter().fold([f64::INFINITY; 2], |a, p| [a[0].min(p[0]), a[1].min(p[1])]);
        let hi = ring.iter().fold([f64::NEG_INFINITY; 2], |a, p| [a[0].max(p[0]), a[1].max(p[1])]);
        Self { lane, ring, lo, hi }
    }

    /// True when the light's area meets the box (closed sets).
    pub fn meets(&self, b: &Obb) -> bool {
        let r = b.radius();
        b.cx + r >= self.lo[0]
            && b.cx - r <= self.hi[0]
            && b.cy + r >= self.lo[1]
            && b.cy - r <= self.hi[1]
            && crate::geometry::polygon::ring_intersects_obb(&self.ring, b)
    }
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct Observation {
    pub tracks: Vec<Track>,
    /// Boxes present at frame k (t = 0.1·k s), k < `OBSERVATION_FRAMES`.
    pub frames: Vec<Vec<TrackBox>>,
    pub red_lights: Vec<RedLight>,
    /// Per frame, the indices of the red lights that are red.
    pub red: Vec<Vec<usize>>,
}

impl Observation {
    /// The boxes at frame `k` (none past the observation).
    pub fn boxes(&self, k: usize) -> &[TrackBox] {
        self.frames.get(k).map_or(&[], Vec::as_slice)
    }

    /// The red lights at frame `k`.
    pub fn red_at(&self, k: usize) -> impl Iterator<Item = &RedLight> + '_ {
        self.red.get(k).into_iter().flatten().map(|&i| &self.red_lights[i])
    }

    /// The logged future of `sample`, with the signals of `on_route` connectors as red lights.
    pub fn ground_truth(sample: &Sample, on_route: &[u64]) -> Self {
        let mut tracks = Vec::new();
        let mut frames = vec![Vec::new(); OBSERVATION_FRAMES];
        for a in &sample.agents {
            let Some(first) = (0..OBSERVATION_FRAMES).find_map(|k| a.at(T0 + k)) else { continue };
            let is_agent = a.class != AgentClass::StaticObject;
            let i = tracks.len();
            tracks.push(Track {
                id: a.id,
                is_agent,
                stopped: !is_agent || first.vx.hypot(first.vy) <= TRACK_STOPPED_SPEED,
                heading: first.pose.heading,
                vx: first.vx,
                vy: first.vy,
                ignored: false,
            });
            for (k, frame) in frames.iter_mut().enumerate() {
                if let Some(s) = a.at(T0 + k) {
                    frame.push(TrackBox { track: i, obb: Obb::centered(s.pose, a.length, a.width) });
                }
            }
        }
        let mut red_lights = Vec::new();
        let mut red = vec![Vec::new(); OBSERVATION_FRAMES];
        for sg in sample.signals.iter().filter(|s| on_route.contains(&s.lane)) {
            let Some(lane) = sample.map.lanes.iter().find(|l| l.id == sg.lane) else { continue };
            let ring = lane.ring();
            if ring.len() < 3 {
                continue;
            }
            let i = red_lights.len();
            red_lights.push(RedLight::new(sg.lane, ring));
            for (k, r) in red.iter_mut().enumerate() {
                if sg.at(T0 + k) == SignalState::Red {
                    r.push(i);
                }
            }
        }
        Self { tracks, frames, red_lights, red }
    }
}
