//! Foxglove visual messages for a sample: agent and ego boxes at t = 0, lane lines, the
//! drivable boundary, intersection areas, connectors whose signal is red at t = 0 and the
//! expert plan, in frame `ego` under `world`; and, for `render --model`, a planner's candidates
//! and feasibility fields as `foxglove.Grid`s. Typed structs (not `serde_json::Value`): a view
//! is written per sample, and building JSON trees was a fifth of an import's time.

use serde::Serialize;

use super::sample::{AgentClass, PLAN_STEPS, Point, Pose, Sample, SignalState, T0, ego};
use crate::geometry::ego_footprint;

pub const SCENE_UPDATE_SCHEMA: &str = include_str!("../../assets/schemas/foxglove.SceneUpdate.json");
pub const FRAME_TRANSFORM_SCHEMA: &str = include_str!("../../assets/schemas/foxglove.FrameTransform.json");

#[derive(Serialize)]
pub struct Time {
    sec: u64,
    nsec: u64,
}

impl Time {
    fn new(t_ns: u64) -> Self {
        Self { sec: t_ns / 1_000_000_000, nsec: t_ns % 1_000_000_000 }
    }
}

#[derive(Serialize)]
pub struct Vector3 {
    x: f64,
    y: f64,
    z: f64,
}

#[derive(Serialize)]
pub struct Quaternion {
    x: f64,
    y: f64,
    z: f64,
    w: f64,
}

fn yaw(h: f64) -> Quaternion {
    Quaternion { x: 0.0, y: 0.0, z: (h / 2.0).sin(), w: (h / 2.0).cos() }
}

#[derive(Serialize)]
pub struct FPose {
    position: Vector3,
    orientation: Quaternion,
}

#[derive(Serialize, Clone, Copy)]
pub struct Color {
    r: f64,
    g: f64,
    b: f64,
    a: f64,
}

const fn rgba(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}

#[derive(Serialize)]
pub struct Cube {
    pose: FPose,
    size: Vector3,
    color: Color,
}

#[derive(Serialize)]
pub struct Line {
    /// 0 LINE_STRIP, 1 LINE_LOOP
    r#type: u8,
    pose: FPose,
    thickness: f64,
    scale_invariant: bool,
    points: Vec<Vector3>,
    color: Color,
    colors: [Color; 0],
    indices: [u32; 0],
}

#[derive(Serialize)]
pub struct KeyValue {
    key: &'static str,
    value: String,
}

#[derive(Serialize)]
pub struct Entity {
    timestamp: Time,
    frame_id: &'static str,
    id: String,
    lifetime: Time,
    frame_locked: bool,
    metadata: Vec<KeyValue>,
    arrows: [u8; 0],
    cubes: Vec<Cube>,
    spheres: [u8; 0],
    cylinders: [u8; 0],
    lines: Vec<Line>,
    triangles: [u8; 0],
    texts: [u8; 0],
    models: [u8; 0],
}

#[derive(Serialize)]
pub struct Deletion {
    timestamp: Time,
    /// 1: delete all entities
    r#type: u8,
    id: &'static str,
}

#[derive(Serialize)]
pub struct SceneUpdate {
    deletions: Vec<Deletion>,
    entities: Vec<Entity>,
}

#[derive(Serialize)]
pub struct FrameTransform {
    timestamp: Time,
    parent_frame_id: &'static str,
    child_frame_id: &'static str,
    translation: Vector3,
    rotation: Quaternion,
}

fn cube(x: f64, y: f64, h: f64, l: f64, w: f64, height: f64, color: Color) -> Cube {
    Cube {
        pose: FPose { position: Vector3 { x, y, z: height / 2.0 }, orientation: yaw(h) },
        size: Vector3 { x: l, y: w, z: height },
        color,
    }
}

fn line(points: impl Iterator<Item = Point>, thickness: f64, color: Color, closed: bool) -> Line {
    Line {
        r#type: closed as u8,
        pose: FPose { position: Vector3 { x: 0.0, y: 0.0, z: 0.0 }, orientation: yaw(0.0) },
        thickness,
        scale_invariant: false,
        points: points.map(|p| Vector3 { x: p[0], y: p[1], z: 0.0 }).collect(),
        color,
        colors: [],
        indices: [],
    }
}

/// One `foxglove.SceneUpdate` for `sample` at log time `t_ns`.
pub fn scene_update(sample: &Sample, t_ns: u64) -> SceneUpdate {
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
    for p in &sample.map.intersections {
        lines.push(line(p.exterior.iter().copied(), 0.15, rgba(1.0, 0.6, 0.1, 0.7), true));
    }
    for l in sample.map.lanes.iter().filter(|l| sample.signal(l.id).is_some_and(|s| s.at(T0) == SignalState::Red)) {
        lines.push(line(l.ring().into_iter(), 0.15, rgba(1.0, 0.1, 0.1, 0.9), true));
    }
    let plan = sample.expert_plan();
    lines.push(line(
        std::iter::once([0.0, 0.0]).chain(plan.iter().map(|p| [p.x, p.y])),
        0.3,
        rgba(0.1, 1.0, 0.4, 1.0),
        false,
    ));
    SceneUpdate {
        deletions: vec![Deletion { timestamp: Time::new(t_ns), r#type: 1, id: "" }],
        entities: vec![Entity {
            timestamp: Time::new(t_ns),
            frame_id: "ego",
            id: sample.token.clone(),
            lifetime: Time::new(0),
            frame_locked: true,
            metadata: vec![KeyValue { key: "command", value: format!("{:?}", sample.command).to_lowercase() }],
            arrows: [],
            cubes,
            spheres: [],
            cylinders: [],
            lines,
            triangles: [],
            texts: [],
            models: [],
        }],
    }
}

/// The identity `world` → `ego` transform at `t_ns` (every sample lives in its own ego frame).
pub fn frame_transform(t_ns: u64) -> FrameTransform {
    FrameTransform {
        timestamp: Time::new(t_ns),
        parent_frame_id: "world",
        child_frame_id: "ego",
        translation: Vector3 { x: 0.0, y: 0.0, z: 0.0 },
        rotation: yaw(0.0),
    }
}

pub const GRID_SCHEMA: &str = include_str!("../../assets/schemas/foxglove.Grid.json");

/// `foxglove.NumericType` FLOAT32.
const FLOAT32: u8 = 7;

#[derive(Serialize)]
pub struct PackedElementField {
    name: &'static str,
    offset: u32,
    r#type: u8,
}

/// A `foxglove.Grid`: cells of named float32 fields over the x-y plane of `frame_id`, row-major
/// from the corner `pose` (rows along +y, columns along +x), `data` base64 in JSON.
#[derive(Serialize)]
pub struct Grid {
    timestamp: Time,
    frame_id: &'static str,
    pose: FPose,
    column_count: u32,
    cell_size: Vector2,
    row_stride: u32,
    cell_stride: u32,
    fields: Vec<PackedElementField>,
    data: String,
}

#[derive(Serialize)]
pub struct Vector2 {
    x: f64,
    y: f64,
}

/// A grid at log time `t_ns` in frame `ego`: `columns` cells per row from the corner
/// (`x0`, `y0`) (lower left, at height `z`), square cells of `cell` m, and per cell the values
/// of `names` (float32, in that order) from `values` ([cell][field], rows from the lowest y).
pub fn grid(
    t_ns: u64,
    x0: f64,
    y0: f64,
    z: f64,
    cell: f64,
    columns: u32,
    names: &[&'static str],
    values: &[f32],
) -> Grid {
    let per = names.len();
    assert!(per > 0 && columns > 0 && values.len() % (per * columns as usize) == 0, "whole rows of every field");
    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    let cell_stride = 4 * per as u32;
    Grid {
        timestamp: Time::new(t_ns),
        frame_id: "ego",
        pose: FPose { position: Vector3 { x: x0, y: y0, z }, orientation: yaw(0.0) },
        column_count: columns,
        cell_size: Vector2 { x: cell, y: cell },
        row_stride: cell_stride * columns,
        cell_stride,
        fields: names
            .iter()
            .enumerate()
            .map(|(i, &name)| PackedElementField { name, offset: 4 * i as u32, r#type: FLOAT32 })
            .collect(),
        data: base64(&bytes),
    }
}

/// Standard base64 (RFC 4648, with padding): how JSON carries the bytes of `foxglove` messages.
pub fn base64(bytes: &[u8]) -> String {
    const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [chunk[0], *chunk.get(1).unwrap_or(&0), *chunk.get(2).unwrap_or(&0)];
        let n = (b[0] as u32) << 16 | (b[1] as u32) << 8 | b[2] as u32;
        for i in 0..4 {
            out.push(if i <= chunk.len() { ALPHABET[(n >> (18 - 6 * i) & 63) as usize] as char } else { '=' });
        }
    }
    out
}

/// The K candidate plans of a planner as lines from the ego (thin grey) and the selected one
/// (thick white), one `foxglove.SceneUpdate` at `t_ns` replacing the previous sample's.
pub fn candidates_update(
    token: &str,
    t_ns: u64,
    plans: &[[Pose; PLAN_STEPS]],
    chosen: usize,
    scores: &[f32],
) -> SceneUpdate {
    fn path(p: &[Pose; PLAN_STEPS]) -> impl Iterator<Item = Point> + '_ {
        std::iter::once([0.0, 0.0]).chain(p.iter().map(|q| [q.x, q.y]))
    }
    let mut lines: Vec<Line> = plans
        .iter()
        .enumerate()
        .filter(|(m, _)| *m != chosen)
        .map(|(_, p)| line(path(p), 0.12, rgba(0.15, 0.15, 0.15, 0.9), false))
        .collect();
    if let Some(p) = plans.get(chosen) {
        lines.push(line(path(p), 0.35, rgba(1.0, 1.0, 1.0, 1.0), false));
    }
    let metadata = scores
        .iter()
        .enumerate()
        .map(|(m, s)| KeyValue {
            key: "score",
            value: format!("mode {m}: {s:.4}{}", if m == chosen { " (selected)" } else { "" }),
        })
        .collect();
    SceneUpdate {
        deletions: vec![Deletion { timestamp: Time::new(t_ns), r#type: 1, id: "" }],
        entities: vec![Entity {
            timestamp: Time::new(t_ns),
            frame_id: "ego",
            id: format!("{token}/candidates"),
            lifetime: Time::new(0),
            frame_locked: true,
            metadata,
            arrows: [],
            cubes: Vec::new(),
            spheres: [],
            cylinders: [],
            lines,
            triangles: [],
            texts: [],
            models: [],
        }],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_matches_rfc_4648_vectors() {
        for (plain, coded) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(base64(plain.as_bytes()), coded);
        }
        assert_eq!(base64(&[0xff, 0xfe, 0x00]), "//4A");
    }

    #[test]
    fn grid_strides_and_fields_describe_the_data() {
        let g =
            grid(1_500_000_000, -16.0, -32.0, -0.05, 0.25, 2, &["a", "b"], &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]);
        assert_eq!((g.cell_stride, g.row_stride), (8, 16));
        assert_eq!(g.data.len(), 32usize.div_ceil(3) * 4);
        assert_eq!((g.timestamp.sec, g.timestamp.nsec), (1, 500_000_000));
        assert_eq!(g.fields[1].offset, 4);
    }
}
