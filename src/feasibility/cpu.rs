//! CPU reference of the clearance kernel, built on parry2d: the boundary polyline's BVH picks
//! candidate segments, parry's intersection test and exact point projections give each
//! footprint-segment and footprint-box distance (separated convex shapes are nearest at a
//! vertex of one of them), and `geometry::Region` answers the inside test. It shares no code
//! with the WGSL kernel, so agreement between the two means something.
//!
//! parry's GJK-based `query::distance` is not used for distances: on polylines it was seen
//! 2 mm off, twice the acceptance bound.

use parry2d::bounding_volume::Aabb;
use parry2d::math::{Pose as PPose, Vector};
use parry2d::query::{PointQuery, intersection_test};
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
    corners: [Vector; 4],
}

impl Solid {
    fn new(o: &Obb) -> Self {
        let corners = o.corners().map(|c| Vector::new(c[0] as f32, c[1] as f32));
        Self {
            pose: PPose::new(Vector::new(o.cx as f32, o.cy as f32), o.heading as f32),
            shape: Cuboid::new(Vector::new(o.half_length as f32, o.half_width as f32)),
            corners,
        }
    }

    fn distance_to_segment(&self, seg: &Segment) -> f32 {
        if intersection_test(&self.pose, &self.shape, &PPose::IDENTITY, seg)
            .expect("cuboid-segment is supported")
            .intersecting
        {
            return 0.0;
        }
        let mut d = f32::INFINITY;
        for p in [seg.a, seg.b] {
            d = d.min(self.shape.distance_to_point(&self.pose, p, true));
        }
        for c in self.corners {
            d = d.min(seg.distance_to_point(&PPose::IDENTITY, c, true));
        }
        d
    }

    fn distance_to_solid(&self, other: &Solid) -> f32 {
        if intersection_test(&self.pose, &self.shape, &other.pose, &other.shape)
            .expect("cuboid-cuboid is supported")
            .intersecting
        {
            return 0.0;
        }
        let a = self.corners.iter().map(|&c| other.shape.distance_to_point(&other.pose, c, true));
        let b = other.corners.iter().map(|&c| self.shape.distance_to_point(&self.pose, c, true));
        a.chain(b).fold(f32::INFINITY, f32::min)
    }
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
            d = d.min(me.distance_to_solid(&Solid::new(b)));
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
