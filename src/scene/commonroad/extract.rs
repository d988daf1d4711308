//! Samples from a scenario: every recorded vehicle with `history` seconds behind and 4 s ahead
//! of a start time on the `stride` grid becomes an ego, and the scene is moved into its frame.
//!
//! The recorded vehicle is the project's ego (rear axle `ego::CENTER_OFFSET` = 1.461 m behind
//! the recorded box centre, so the footprint is centred where the recording's box was). Its
//! recorded future is the expert plan. Ego frames before its first recorded state (when
//! `history` < 2 s) continue that state backwards at constant speed and heading. Other
//! obstacles are agents over -2 s ..= +5 s, absent where not recorded. Traffic lights (2020a)
//! give the signal state of the connectors they govern at every frame.

use std::collections::BTreeMap;

use super::document::{Color, Document};
use super::drivable;
use super::lanes::{LaneMap, length};
use super::track::{Track, TrackState, wrap_angle};
use crate::scene::sample::{
    AGENT_FRAMES, Agent, AgentClass, AgentState, DrivingCommand, EgoState, FUTURE_FRAMES, HISTORY_FRAMES, HZ, LogTime,
    Map, NUM_FRAMES, Point, Polygon, Pose, Sample, Signal, SignalState, T0, ego,
};

/// Crop half-size: room for 4 s at the fastest recorded ego speed plus this margin, m.
pub const CROP_MARGIN: f64 = 80.0;
pub const CROP_MIN: f64 = 120.0;
pub const CROP_MAX: f64 = 200.0;
/// The route continues past the last driven lanelet along the straightest successors for
/// this far, so progress can be measured beyond the expert's end point, m.
pub const ROUTE_EXTENSION: f64 = 50.0;
/// A heading change along the route beyond this is a turn command, rad (about 29°): a turn at
/// an intersection changes heading by ~90°, road curvature over one lanelet far less.
pub const TURN_THRESHOLD: f64 = 0.5;

/// Ego-frame values are written rounded to 1/ROUND_SCALE (10 µm, 1e-5 rad): finer than the files'
/// own 4-5 decimals and than f32 at 100 m, and it halves the JSON the set stores and compresses.
pub const ROUND_SCALE: f64 = 1e5;

fn round(x: f64) -> f64 {
    (x * ROUND_SCALE).round() / ROUND_SCALE
}

fn round_pose(p: Pose) -> Pose {
    Pose::new(round(p.x), round(p.y), round(p.heading))
}

#[derive(Clone, Copy, Debug)]
pub struct Options {
    /// Seconds of recorded ego history required before t = 0 (at most 2).
    pub history: f64,
    /// Seconds between start times.
    pub stride: f64,
    /// The time step, s, in place of the file's `timeStepSize`.
    pub time_step: Option<f64>,
    /// Import a file that fails a consistency check anyway, its samples marked.
    pub lenient: bool,
}

impl Default for Options {
    fn default() -> Self {
        Self { history: 1.0, stride: 1.0, time_step: None, lenient: false }
    }
}

/// What one file gave.
#[derive(Clone, Debug, Default)]
pub struct Summary {
    pub samples: usize,
    /// Vehicles that became an ego at least once.
    pub egos: usize,
    /// Obstacles that did not, by reason.
    pub skipped: BTreeMap<&'static str, usize>,
    /// Samples whose ego is on no lanelet at t = 0 (empty route, command unknown).
    pub no_route: usize,
}

/// World → ego frame for the ego state `s` (its box centre) at t = 0.
struct Frame {
    origin: Point,
    cos: f64,
    sin: f64,
    heading: f64,
}

impl Frame {
    fn new(s: &TrackState) -> Self {
        let (sin, cos) = s.heading.sin_cos();
        let origin = [s.x - cos * ego::CENTER_OFFSET, s.y - sin * ego::CENTER_OFFSET];
        Self { origin, cos, sin, heading: s.heading }
    }
    fn point(&self, p: Point) -> Point {
        let (dx, dy) = (p[0] - self.origin[0], p[1] - self.origin[1]);
        [self.cos * dx + self.sin * dy, -self.sin * dx + self.cos * dy]
    }
    fn vector(&self, v: Point) -> Point {
        [self.cos * v[0] + self.sin * v[1], -self.sin * v[0] + self.cos * v[1]]
    }
    fn heading(&self, h: f64) -> f64 {
        wrap_angle(h - self.heading)
    }
}

fn rear_axle(s: &TrackState) -> Point {
    let (sin, cos) = s.heading.sin_cos();
    [s.x - cos * ego::CENTER_OFFSET, s.y - sin * ego::CENTER_OFFSET]
}

/// The lanelets the ego's centre passes through from t = 0 to +4 s, then the extension.
fn route(map: &LaneMap, track: &Track, k0: i64) -> (Vec<u64>, usize) {
    let mut ids: Vec<u64> = Vec::new();
    for k in k0..=k0 + FUTURE_FRAMES as i64 {
        let s = track.get(k).expect("covered");
        if let Some(id) = map.locate([s.x, s.y], s.heading, ids.last().copied())
            && ids.last() != Some(&id)
            && !ids.contains(&id)
        {
            ids.push(id);
        }
    }
    let driven = ids.len();
    let mut extra = 0.0;
    while let Some(&last) = ids.last() {
        if extra >= ROUTE_EXTENSION {
            break;
        }
        let h = map.end_heading(last);
        let next = map
            .lane(last)
            .successors
            .iter()
            .filter(|id| !ids.contains(id))
            .min_by(|a, b| {
                let turn = |id: u64| {
                    let c = &map.lane(id).centerline;
                    wrap_angle((c[1][1] - c[0][1]).atan2(c[1][0] - c[0][0]) - h).abs()
                };
                turn(**a).total_cmp(&turn(**b))
            })
            .copied();
        let Some(next) = next else { break };
        extra += length(&map.lane(next).centerline);
        ids.push(next);
    }
    (ids, driven)
}

/// Left/right when the heading at the end of the last driven lanelet differs from the ego's
/// heading at t = 0 by more than `TURN_THRESHOLD`; unknown off the map.
fn command(map: &LaneMap, driven: &[u64], heading0: f64) -> DrivingCommand {
    let Some(&last) = driven.last() else { return DrivingCommand::Unknown };
    let turn = wrap_angle(map.end_heading(last) - heading0);
    if turn > TURN_THRESHOLD {
        DrivingCommand::Left
    } else if turn < -TURN_THRESHOLD {
        DrivingCommand::Right
    } else {
        DrivingCommand::Straight
    }
}

/// Lateral velocity (rear axle, from positions) and lateral acceleration (speed × yaw rate)
/// at frame `k`, by central differences where the neighbours are recorded.
fn lateral(track: &Track, k: i64) -> (f64, f64) {
    let Some(s) = track.get(k) else { return (0.0, 0.0) };
    let (a, b) = match (track.get(k - 1), track.get(k + 1)) {
        (Some(_), Some(_)) => (k - 1, k + 1),
        (None, Some(_)) => (k, k + 1),
        (Some(_), None) => (k - 1, k),
        (None, None) => return (0.0, 0.0),
    };
    let (sa, sb) = (track.get(a).expect("checked"), track.get(b).expect("checked"));
    let dt = (b - a) as f64 / HZ;
    let (pa, pb) = (rear_axle(sa), rear_axle(sb));
    let (vx, vy) = ((pb[0] - pa[0]) / dt, (pb[1] - pa[1]) / dt);
    let (sin, cos) = s.heading.sin_cos();
    let yaw_rate = wrap_angle(sb.heading - sa.heading) / dt;
    (round(-sin * vx + cos * vy), round(s.speed * yaw_rate))
}

fn ego_states(track: &Track, f: &Frame, k0: i64) -> Vec<EgoState> {
    let start = k0 - HISTORY_FRAMES as i64;
    let first = (start..=k0).find(|&k| track.get(k).is_some()).expect("t = 0 is recorded");
    let s0 = *track.get(first).expect("found");
    (0..NUM_FRAMES as i64)
        .map(|i| {
            let k = start + i;
            match track.get(k) {
                Some(s) => {
                    let p = f.point(rear_axle(s));
                    let (lateral_velocity, lateral_acceleration) = lateral(track, k);
                    EgoState {
                        pose: Pose::new(p[0], p[1], f.heading(s.heading)),
                        speed: s.speed,
                        acceleration: s.acceleration,
                        lateral_velocity,
                        lateral_acceleration,
                    }
                }
                None => {
                    // Before the recording: the first state carried backwards.
                    let back = s0.speed * (first - k) as f64 / HZ;
                    let (sin, cos) = s0.heading.sin_cos();
                    let r = rear_axle(&s0);
                    let p = f.point([r[0] - cos * back, r[1] - sin * back]);
                    let pose = round_pose(Pose::new(p[0], p[1], f.heading(s0.heading)));
                    EgoState { pose, speed: round(s0.speed), ..Default::default() }
                }
            }
        })
        .collect()
}

/// Where one document's samples come from: its tracks and every (start frame, ego) in sample
/// order, before any sample is built.
pub struct Cut {
    tracks: Vec<Track>,
    starts: Vec<(i64, usize)>,
    pub summary: Summary,
}

impl Cut {
    pub fn new(doc: &Document, opts: &Options) -> Self {
        let tracks: Vec<Track> = doc.obstacles.iter().map(|o| Track::new(o, doc.time_step)).collect();
        let hist = ((opts.history.clamp(0.0, HISTORY_FRAMES as f64 / HZ)) * HZ).round() as i64;
        let stride = ((opts.stride * HZ).round() as i64).max(1);
        let fut = FUTURE_FRAMES as i64;
        let mut summary = Summary::default();
        let mut starts: Vec<(i64, usize)> = Vec::new();
        for (i, (ob, t)) in doc.obstacles.iter().zip(&tracks).enumerate() {
            let reason = if ob.class != AgentClass::Vehicle {
                "not a vehicle"
            } else if t.last() - t.first < hist + fut {
                "recorded for less than history + 4 s"
            } else {
                let ks = t.windows(hist, fut, stride);
                if ks.is_empty() {
                    "no gap-free window on the stride grid"
                } else {
                    starts.extend(ks.into_iter().map(|k| (k, i)));
                    summary.egos += 1;
                    continue;
                }
            };
            *summary.skipped.entry(reason).or_default() += 1;
        }
        starts.sort();
        Self { tracks, starts, summary }
    }

    /// Builds the samples, handing each to `emit` in (start time, vehicle) order.
    pub fn emit<E>(
        mut self,
        doc: &Document,
        map: &LaneMap,
        mut emit: impl FnMut(Sample) -> Result<(), E>,
    ) -> Result<Summary, E> {
        for &(k0, i) in &self.starts {
            let sample = build(doc, map, &self.tracks, i, k0);
            if sample.map.route.is_empty() {
                self.summary.no_route += 1;
            }
            self.summary.samples += 1;
            emit(sample)?;
        }
        Ok(self.summary)
    }
}

/// Cuts the samples of one document, handing each to `emit` in (start time, vehicle) order.
pub fn extract<E>(
    doc: &Document,
    map: &LaneMap,
    opts: &Options,
    emit: impl FnMut(Sample) -> Result<(), E>,
) -> Result<Summary, E> {
    Cut::new(doc, opts).emit(doc, map, emit)
}

fn build(doc: &Document, map: &LaneMap, tracks: &[Track], i: usize, k0: i64) -> Sample {
    let track = &tracks[i];
    let s0 = track.get(k0).expect("covered");
    let f = Frame::new(s0);
    let ego = ego_states(track, &f, k0);
    let vmax = ego[T0..].iter().map(|e| e.speed.abs()).fold(0.0, f64::max);
    let half = (4.0 * vmax + CROP_MARGIN).clamp(CROP_MIN, CROP_MAX);
    let reach = half * std::f64::consts::SQRT_2;
    let near = |p: Point| (p[0] - f.origin[0]).abs() <= reach && (p[1] - f.origin[1]).abs() <= reach;

    let lanes: Vec<crate::scene::sample::Lane> = map
        .lanes
        .iter()
        .zip(&map.bounds)
        .filter(|(_, (lo, hi))| near([lo[0].max(f.origin[0]).min(hi[0]), lo[1].max(f.origin[1]).min(hi[1])]))
        .map(|(l, _)| {
            let mv = |p: &Vec<[f64; 2]>| p.iter().map(|q| f.point(*q).map(round)).collect();
            crate::scene::sample::Lane {
                centerline: mv(&l.centerline),
                left_boundary: mv(&l.left_boundary),
                right_boundary: mv(&l.right_boundary),
                ..l.clone()
            }
        })
        .collect();
    let (route, driven) = route(map, track, k0);
    let command = command(map, &route[..driven], s0.heading);
    let drivable = drivable::crop(&map.drivable, |p| f.point(p), half);

    let start = k0 - HISTORY_FRAMES as i64;
    let polygon = |p: &Polygon| {
        let mv = |r: &Vec<Point>| r.iter().map(|q| f.point(*q).map(round)).collect();
        Polygon { exterior: mv(&p.exterior), holes: p.holes.iter().map(mv).collect() }
    };
    let intersections = map.intersections.iter().filter(|p| p.exterior.iter().any(|&q| near(q))).map(polygon).collect();
    let kept: Vec<u64> = lanes.iter().map(|l| l.id).collect();
    let signals = map
        .signals
        .iter()
        .filter(|(lane, _)| kept.contains(lane))
        .map(|&(lane, i)| {
            let light = &doc.traffic_lights[i];
            let states = (0..AGENT_FRAMES as i64)
                .map(|n| {
                    let step = ((start + n) as f64 / HZ / doc.time_step).round() as i64;
                    match light.color_at(step) {
                        Color::Red | Color::RedYellow => SignalState::Red,
                        Color::Yellow => SignalState::Yellow,
                        Color::Green => SignalState::Green,
                        Color::Inactive => SignalState::Unknown,
                    }
                })
                .collect();
            Signal { lane, states }
        })
        .collect();
    let agents = doc
        .obstacles
        .iter()
        .zip(tracks)
        .enumerate()
        .filter(|(j, _)| *j != i)
        .filter_map(|(_, (ob, t))| {
            let states: Vec<AgentState> = (0..AGENT_FRAMES as i64)
                .map(|n| match t.get(start + n) {
                    Some(s) => {
                        let p = f.point([s.x, s.y]);
                        let (sin, cos) = s.heading.sin_cos();
                        let v = f.vector([cos * s.speed, sin * s.speed]);
                        AgentState {
                            present: true,
                            pose: Pose::new(p[0], p[1], f.heading(s.heading)),
                            vx: v[0],
                            vy: v[1],
                        }
                    }
                    None => AgentState::default(),
                })
                .collect();
            let seen = states.iter().any(|s| s.present && s.pose.x.abs() <= half && s.pose.y.abs() <= half);
            seen.then(|| Agent { id: ob.id, class: ob.class, length: ob.length, width: ob.width, states })
        })
        .collect();
    let log = format!("{}/v{}", doc.benchmark_id, doc.obstacles[i].id);
    Sample {
        token: format!("{log}/t{:.1}", k0 as f64 / HZ),
        map: Map { lanes, drivable, route, intersections },
        agents,
        ego,
        command,
        signals,
        source: Some(LogTime { log, time: k0 as f64 / HZ, failed_checks: vec![] }),
    }
}
