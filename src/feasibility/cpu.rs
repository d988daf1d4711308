//! CPU reference of the clearance kernel, built on parry2d: the boundary polyline's BVH picks
//! candidate segments; parry's closed-form segment-segment distance and point containment give
//! exact footprint-segment and box-box distances (two solid convex polygons are apart by the
//! least distance between their edges unless one holds a point of the other); and
//! `geometry::Region` answers the inside test. It shares no code with the WGSL kernel, so
//! agreement between the two means something.
//!
//! parry's GJK-based `query::distance` and `intersection_test` are not used: on polylines the
//! distance was seen 2 mm off and the test reported contact 0.6 mm apart.

use parry2d::bounding_volume::Aabb;
use parry2d::math::{Pose as PPose, Vector};
use parry2d::query::PointQuery;
use parry2d::query::details::distance_segment_segment;
use parry2d::shape::{Cuboid, Polyline, Segment, Shape};

use super::{CLEARANCE_CAP, Query, SceneGeometry};
use crate::geometry::{Obb, ego_footprint};
use crate::scene::Pose;

/// A scene prepared for reference queries.
pub struct CpuScene {
    pub geometry: SceneGeometry,
    boundary: Option<Polyline>,
}

struct Solid {
    pose: PPose,
    shape: Cuboid,
    center: Vector,
    radius: f32,
    edges: [Segment; 4],
}

impl Solid {
    fn new(o: &Obb) -> Self {
        let c = o.corners().map(|c| Vector::new(c[0] as f32, c[1] as f32));
        Self {
            pose: PPose::new(Vector::new(o.cx as f32, o.cy as f32), o.heading as f32),
            shape: Cuboid::new(Vector::new(o.half_length as f32, o.half_width as f32)),
            center: Vector::new(o.cx as f32, o.cy as f32),
            radius: o.radius() as f32,
            edges: std::array::from_fn(|i| Segment::new(c[i], c[(i + 1) % 4])),
        }
    }

    /// Exact distance from this solid box to a segment: 0 when the box holds an end point,
    /// else the least edge-segment distance (parry's closed form, 0 when they cross).
    fn distance_to_segment(&self, seg: &Segment) -> f32 {
        if self.shape.contains_point(&self.pose, seg.a) || self.edges.iter().any(|e| crosses(e, seg)) {
            return 0.0;
        }
        self.edges.iter().map(|e| distance_segment_segment(&PPose::IDENTITY, e, seg)).fold(f32::INFINITY, f32::min)
    }

    /// Exact distance between two solid boxes, `d_max` when the bounding circles are farther.
    fn distance_to_solid(&self, other: &Solid, d_max: f32) -> f32 {
        if (self.center - other.center).length() - self.radius - other.radius >= d_max {
            return d_max;
        }
        if self.shape.contains_point(&self.pose, other.edges[0].a)
            || other.shape.contains_point(&other.pose, self.edges[0].a)
        {
            return 0.0;
        }
        other.edges.iter().map(|e| self.distance_to_segment(e)).fold(f32::INFINITY, f32::min)
    }
}

/// Whether two segments properly cross, by f64 orientation signs: parry's f32 closed form
/// leaves a few micrometres between crossing segments a hundred metres long.
fn crosses(p: &Segment, q: &Segment) -> bool {
    let o = |a: Vector, b: Vector, c: Vector| {
        let (a, b, c) = ([a.x as f64, a.y as f64], [b.x as f64, b.y as f64], [c.x as f64, c.y as f64]);
        ((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])).signum()
    };
    o(p.a, p.b, q.a) * o(p.a, p.b, q.b) < 0.0 && o(q.a, q.b, p.a) * o(q.a, q.b, p.b) < 0.0
}

impl CpuScene {
    pub fn new(geometry: SceneGeometry) -> Self {
        let mut vertices = Vec::new();
        let mut indices = Vec::new();
        for ring in &geometry.region.rings {
            let base = vertices.len() as u32;
            vertices.extend(ring.iter().map(|p| Vector::new(p[0] as f32, p[1] as f32)));
            let n = ring.len() as u32;
            indices.extend((0..n).map(|i| [base + i, base + (i + 1) % n]));
        }
        let boundary = (!indices.is_empty()).then(|| Polyline::new(vertices, Some(indices)));
        Self { geometry, boundary }
    }

    /// Clearance of the footprint with its rear axle at `pose` at label `step`, capped at `cap`.
    pub fn clearance(&self, step: usize, pose: Pose, cap: f32) -> f32 {
        let fp = ego_footprint(pose);
        let Some(boundary) = &self.boundary else { return 0.0 };
        if !self.geometry.region.contains([fp.cx, fp.cy]) {
            return 0.0;
        }
        let me = Solid::new(&fp);
        let mut d = cap;
        // Only segments whose boxes come within `cap` of the footprint's box can matter.
        let reach = me.shape.compute_aabb(&me.pose);
        let grown = Aabb::new(reach.mins - Vector::splat(cap), reach.maxs + Vector::splat(cap));
        for i in boundary.bvh().intersect_aabb(&grown) {
            d = d.min(me.distance_to_segment(&boundary.segment(i)));
        }
        for b in &self.geometry.boxes[step] {
            if d == 0.0 {
                break;
            }
            d = d.min(me.distance_to_solid(&Solid::new(b), d));
        }
        d.max(0.0)
    }
}

/// Reference clearances for `queries` over `scenes` (indexed by `Query::scene`), capped at the
/// label cap.
pub fn clearances(scenes: &[CpuScene], queries: &[Query]) -> Vec<f32> {
    queries
        .iter()
        .map(|q| {
            let pose = Pose::new(q.x as f64, q.y as f64, q.heading as f64);
            scenes[q.scene as usize].clearance(q.step as usize, pose, CLEARANCE_CAP)
        })
        .collect()
}
