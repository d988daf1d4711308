//! PDM-Closed's own observation (`PDMObservation.update`, `PDMObjectManager`): only the objects
//! detected at t = 0 within 100 m of the ego centre (the nearest 50 vehicles, 25 pedestrians, 10
//! cyclists and 50 static objects), dynamic ones moved at constant velocity along their heading
//! (reversed when they drive backwards), sampled every 0.2 s and held in between; the red
//! lights on the route at t = 0, held for the whole horizon. Objects the ego footprint already
//! meets at t = 0 are ignored ("collided"), and so are red lights whose area holds the whole
//! footprint.

use crate::eval::observation::{OBSERVATION_FRAMES, Observation, TRACK_STOPPED_SPEED, Track, TrackBox};
use crate::eval::scene::{Detection, EvalScene};
use crate::eval::{DT, interpolate::wrap_angle};
use crate::geometry::polygon::obb_within_ring;
use crate::geometry::{Obb, ego_footprint, obb_overlap};
use crate::scene::sample::AgentClass;

/// Objects farther than this from the ego centre are not observed, m (`map_radius`).
pub const MAP_RADIUS: f64 = 100.0;
/// The nearest objects kept per class (`MAX_DYNAMIC_OBJECTS`, `MAX_STATIC_OBJECTS`).
pub const MAX_VEHICLES: usize = 50;
pub const MAX_PEDESTRIANS: usize = 25;
pub const MAX_CYCLISTS: usize = 10;
pub const MAX_STATIC: usize = 50;
/// Forecast steps per sample (`observation_sample_res`): frame k shows the forecast at
/// 0.1 · 2⌊k/2⌋ s.
pub const SAMPLE_RES: usize = 2;

/// The forecast observation, and per red light whether PDM-Closed ignores it (the ego starts
/// inside it).
pub fn forecast(scene: &EvalScene) -> (Observation, Vec<bool>) {
    let ego = ego_footprint(scene.init.pose);
    let near = |d: &Detection| (d.pose.x - ego.cx).hypot(d.pose.y - ego.cy) <= MAP_RADIUS;
    let nearest = |class: AgentClass, cap: usize| {
        let mut v: Vec<&Detection> = scene.detections.iter().filter(|d| d.class == class && near(d)).collect();
        v.sort_by(|a, b| {
            let d = |x: &Detection| (x.pose.x - ego.cx).hypot(x.pose.y - ego.cy);
            d(a).total_cmp(&d(b))
        });
        v.truncate(cap);
        v
    };
    let objects: Vec<&Detection> = [
        (AgentClass::StaticObject, MAX_STATIC),
        (AgentClass::Vehicle, MAX_VEHICLES),
        (AgentClass::Pedestrian, MAX_PEDESTRIANS),
        (AgentClass::Cyclist, MAX_CYCLISTS),
    ]
    .into_iter()
    .flat_map(|(c, cap)| nearest(c, cap))
    .collect();
    let mut tracks = Vec::with_capacity(objects.len());
    let mut motion = Vec::with_capacity(objects.len());
    for d in &objects {
        let is_agent = d.class != AgentClass::StaticObject;
        let speed = d.vx.hypot(d.vy);
        let obb = Obb::centered(d.pose, d.length, d.width);
        tracks.push(Track {
            id: d.id,
            is_agent,
            stopped: !is_agent || speed <= TRACK_STOPPED_SPEED,
            heading: d.pose.heading,
            vx: d.vx,
            vy: d.vy,
            ignored: obb_overlap(&ego, &obb),
        });
        let dxy = if is_agent {
            let forward = wrap_angle(d.pose.heading - d.vy.atan2(d.vx)).abs() < std::f64::consts::FRAC_PI_2;
            let dir = if forward { d.pose.heading } else { d.pose.heading + std::f64::consts::PI };
            [speed * dir.cos(), speed * dir.sin()]
        } else {
            [0.0, 0.0]
        };
        motion.push((obb, dxy));
    }
    let frames = (0..OBSERVATION_FRAMES)
        .map(|k| {
            let t = (SAMPLE_RES * (k / SAMPLE_RES)) as f64 * DT;
            motion
                .iter()
                .enumerate()
                .map(|(i, (obb, dxy))| TrackBox {
                    track: i,
                    obb: Obb { cx: obb.cx + dxy[0] * t, cy: obb.cy + dxy[1] * t, ..*obb },
                })
                .collect()
        })
        .collect();
    let red_now: Vec<usize> = scene.truth.red.first().cloned().unwrap_or_default();
    let red_lights: Vec<_> = red_now.iter().map(|&i| scene.truth.red_lights[i].clone()).collect();
    let ignored_red = red_lights.iter().map(|r| obb_within_ring(&ego, &r.ring)).collect();
    let all: Vec<usize> = (0..red_lights.len()).collect();
    let obs = Observation { tracks, frames, red_lights, red: vec![all; OBSERVATION_FRAMES] };
    (obs, ignored_red)
}
