//! Foxglove visual messages for a sample: agent and ego boxes at t = 0, lane lines, the
//! drivable boundary and the expert plan, in frame `ego` under `world`.

use serde_json::{Value, json};

use super::model::{AgentClass, Sample, T0, ego};
use crate::geometry::ego_footprint;

pub const SCENE_UPDATE_SCHEMA: &str = include_str!("../../assets/schemas/foxglove.SceneUpdate.json");
pub const FRAME_TRANSFORM_SCHEMA: &str = include_str!("../../assets/schemas/foxglove.FrameTransform.json");

fn time(t_ns: u64) -> Value {
    json!({ "sec": t_ns / 1_000_000_000, "nsec": t_ns % 1_000_000_000 })
}

fn yaw(h: f64) -> Value {
    json!({ "x": 0.0, "y": 0.0, "z": (h / 2.0).sin(), "w": (h / 2.0).cos() })
}

fn rgba(r: f64, g: f64, b: f64, a: f64) -> Value {
    json!({ "r": r, "g": g, "b": b, "a": a })
}

fn cube(x: f64, y: f64, h: f64, l: f64, w: f64, height: f64, color: Value) -> Value {
    json!({
        "pose": { "position": { "x": x, "y": y, "z": height / 2.0 }, "orientation": yaw(h) },
        "size": { "x": l, "y": w, "z": height },
        "color": color,
    })
}

fn line(points: impl Iterator<Item = [f64; 2]>, thickness: f64, color: Value, closed: bool) -> Value {
    let pts: Vec<Value> = points.map(|p| json!({ "x": p[0], "y": p[1], "z": 0.0 })).collect();
    json!({
        "type": if closed { 1 } else { 0 },
        "pose": { "position": { "x": 0.0, "y": 0.0, "z": 0.0 }, "orientation": yaw(0.0) },
        "thickness": thickness,
        "scale_invariant": false,
        "points": pts,
        "color": color,
        "colors": [],
        "indices": [],
    })
}

/// One `foxglove.SceneUpdate` for `sample` at log time `t_ns`.
pub fn scene_update(sample: &Sample, t_ns: u64) -> Value {
    let mut cubes = Vec::new();
    for a in &sample.agents {
        if let Some(s) = a.at(T0) {
            let color = match a.class {
                AgentClass::Vehicle => rgba(0.2, 0.5, 1.0, 0.8),
                AgentClass::Pedestrian => rgba(1.0, 0.6, 0.1, 0.9),
                AgentClass::Cyclist => rgba(0.9, 0.2, 0.9, 0.9),
                AgentClass::StaticObject => rgba(0.6, 0.6, 0.6, 0.9),
            };
            cubes.push(cube(s.pose.x, s.pose.y, s.pose.heading, a.length, a.width, 1.6, color));
        }
    }
    let f = ego_footprint(sample.ego[T0].pose);
    cubes.push(cube(f.cx, f.cy, f.heading, ego::LENGTH, ego::WIDTH, 1.7, rgba(0.1, 0.9, 0.3, 0.9)));
    let mut lines = Vec::new();
    for l in &sample.map.lanes {
        lines.push(line(l.centerline.iter().copied(), 0.1, rgba(0.9, 0.9, 0.3, 0.6), false));
    }
    for p in &sample.map.drivable {
        for ring in std::iter::once(&p.exterior).chain(&p.holes) {
            lines.push(line(ring.iter().copied(), 0.2, rgba(1.0, 1.0, 1.0, 0.9), true));
        }
    }
    let plan = sample.expert_plan();
    lines.push(line(
        std::iter::once([0.0, 0.0]).chain(plan.iter().map(|p| [p.x, p.y])),
        0.3,
        rgba(0.1, 1.0, 0.4, 1.0),
        false,
    ));
    json!({
        "deletions": [{ "timestamp": time(t_ns), "type": 1, "id": "" }],
        "entities": [{
            "timestamp": time(t_ns),
            "frame_id": "ego",
            "id": sample.token,
            "lifetime": { "sec": 0, "nsec": 0 },
            "frame_locked": true,
            "metadata": [{ "key": "command", "value": format!("{:?}", sample.command).to_lowercase() }],
            "arrows": [], "cubes": cubes, "spheres": [], "cylinders": [], "lines": lines,
            "triangles": [], "texts": [], "models": [],
        }],
    })
}

/// The identity `world` → `ego` transform at `t_ns` (every sample lives in its own ego frame).
pub fn frame_transform(t_ns: u64) -> Value {
    json!({
        "timestamp": time(t_ns),
        "parent_frame_id": "world",
        "child_frame_id": "ego",
        "translation": { "x": 0.0, "y": 0.0, "z": 0.0 },
        "rotation": yaw(0.0),
    })
}
