//! A discrete path of poses parametrised by arc length, as NAVSIM's `PDMPath`: the route
//! centreline and PDM-Closed's offset paths. Each vertex carries its outgoing segment's heading
//! (the last repeats the one before, nuPlan's `compute_linestring_heading`); poses interpolate
//! position and (unwrapped) heading linearly in arc length. Projection is onto the nearest
//! point (shapely's `project`).

use crate::scene::sample::{Point, Pose};

/// Points closer than this are merged: they carry no direction.
pub const MIN_SEGMENT: f64 = 1e-6;

/// NAVSIM's `PDMPath.interpolate` clips arc lengths to [this, length].
const MIN_INTERPOLATED: f64 = 1e-5;

#[derive(Clone, Debug, Default)]
pub struct Path {
    pub points: Vec<Point>,
    /// Arc length at each point.
    pub s: Vec<f64>,
    /// Heading at each point, unwrapped (`np.unwrap`) so that interpolation turns the short way.
    pub headings: Vec<f64>,
}

/// Where a point falls relative to a path.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Projection {
    /// Arc length of the nearest path point.
    pub s: f64,
    /// Signed distance, positive to the left of the driving direction.
    pub lateral: f64,
}

/// A polyline's discrete path: repeated points dropped, each point its outgoing segment's
/// heading, the last the one before. Empty below 2 distinct points. (A lane's, nuPlan's
/// `baseline_path.discrete_path`.)
pub fn lane_poses(points: &[Point]) -> Vec<(Point, f64)> {
    discrete_poses(points.iter().copied())
}

fn discrete_poses(points: impl IntoIterator<Item = Point>) -> Vec<(Point, f64)> {
    let mut pts: Vec<Point> = Vec::new();
    for p in points {
        if pts.last().is_none_or(|q: &Point| (p[0] - q[0]).hypot(p[1] - q[1]) > MIN_SEGMENT) {
            pts.push(p);
        }
    }
    if pts.len() < 2 {
        return Vec::new();
    }
    let mut out: Vec<(Point, f64)> =
        pts.windows(2).map(|w| (w[0], (w[1][1] - w[0][1]).atan2(w[1][0] - w[0][0]))).collect();
    out.push((pts[pts.len() - 1], out[out.len() - 1].1));
    out
}

/// `np.unwrap`: each step between consecutive headings brought into [-π, π] by whole turns.
fn unwrap(raw: &[f64]) -> Vec<f64> {
    use std::f64::consts::{PI, TAU};
    let mut shift = 0.0;
    let mut out = Vec::with_capacity(raw.len());
    for (i, &h) in raw.iter().enumerate() {
        if i > 0 {
            let d = h - raw[i - 1];
            let mut dm = (d + PI).rem_euclid(TAU) - PI;
            if dm == -PI && d > 0.0 {
                dm = PI;
            }
            if d.abs() >= PI {
                shift += dm - d;
            }
        }
        out.push(h + shift);
    }
    out
}

impl Path {
    /// A path along one polyline (the route's lanes' points in turn, a join's repeated point
    /// once), dropping repeated points. `None` with fewer than 2 distinct.
    pub fn new(points: impl IntoIterator<Item = Point>) -> Option<Self> {
        Self::from_poses(discrete_poses(points))
    }

    /// A path through `poses` as given, each with its own heading (NAVSIM's `PDMPath` of a
    /// discrete path: the lanes' poses concatenated, a join's point twice). `None` below 2.
    pub fn from_discrete(poses: Vec<(Point, f64)>) -> Option<Self> {
        Self::from_poses(poses)
    }

    fn from_poses(poses: Vec<(Point, f64)>) -> Option<Self> {
        if poses.len() < 2 {
            return None;
        }
        let points: Vec<Point> = poses.iter().map(|p| p.0).collect();
        let mut s = vec![0.0];
        for w in points.windows(2) {
            s.push(s.last().unwrap() + (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]));
        }
        let headings = unwrap(&poses.iter().map(|p| p.1).collect::<Vec<_>>());
        Some(Self { points, s, headings })
    }

    pub fn length(&self) -> f64 {
        *self.s.last().unwrap()
    }

    /// Nearest point on the path (ties to the earliest).
    pub fn project(&self, p: Point) -> Projection {
        let mut best = (f64::INFINITY, 0.0, 0.0);
        for seg in 0..self.points.len() - 1 {
            let len = self.s[seg + 1] - self.s[seg];
            // Offset vertices can meet on a bend tighter than the offset: no segment there.
            if len <= 0.0 {
                continue;
            }
            let (a, b) = (self.points[seg], self.points[seg + 1]);
            let d = [(b[0] - a[0]) / len, (b[1] - a[1]) / len];
            let (rx, ry) = (p[0] - a[0], p[1] - a[1]);
            let t = (rx * d[0] + ry * d[1]).clamp(0.0, len);
            let (qx, qy) = (rx - t * d[0], ry - t * d[1]);
            let dist2 = qx * qx + qy * qy;
            if dist2 < best.0 {
                let side = d[0] * ry - d[1] * rx;
                best = (dist2, self.s[seg] + t, dist2.sqrt().copysign(side));
            }
        }
        Projection { s: best.1, lateral: best.2 }
    }

    /// The segment holding arc length `s` in [0, length] and the fraction along it: scipy's
    /// `interp1d` picks the first segment whose end reaches `s`.
    fn locate(&self, s: f64) -> (usize, f64) {
        let seg = self.s.partition_point(|&v| v < s).clamp(1, self.s.len() - 1) - 1;
        let len = self.s[seg + 1] - self.s[seg];
        (seg, if len > 0.0 { (s - self.s[seg]) / len } else { 0.0 })
    }

    fn point_at(&self, s: f64) -> Point {
        let (seg, f) = self.locate(s);
        let (a, b) = (self.points[seg], self.points[seg + 1]);
        [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])]
    }

    /// The pose at arc length `s` (NAVSIM's `PDMPath.interpolate`): `s` clipped to
    /// [1e-5, length], position and heading linear between the vertices, the heading normalised.
    pub fn pose_at_clamped(&self, s: f64) -> Pose {
        let s = s.clamp(MIN_INTERPOLATED, self.length());
        let (seg, f) = self.locate(s);
        let [x, y] = self.point_at(s);
        let (h0, h1) = (self.headings[seg], self.headings[seg + 1]);
        let h = h0 + f * (h1 - h0);
        Pose::new(x, y, h.sin().atan2(h.cos()))
    }

    /// The points whose arc length lies in [from, to] (both clipped to the path), or the
    /// interpolated ends and the points between when fewer than two do (`PDMPath.substring`).
    pub fn substring(&self, from: f64, to: f64) -> Vec<Point> {
        let (a, b) = (from.clamp(0.0, self.length()), to.clamp(0.0, self.length()));
        let mut inside: Vec<Point> =
            self.points.iter().zip(&self.s).filter(|(_, s)| a <= **s && **s <= b).map(|(p, _)| *p).collect();
        // Offset vertices that met add nothing to the line (GEOS drops them before buffering).
        inside.dedup();
        if inside.len() > 1 {
            return inside;
        }
        let mut out: Vec<Point> = Vec::with_capacity(inside.len() + 2);
        for p in std::iter::once(self.point_at(a)).chain(inside).chain(std::iter::once(self.point_at(b))) {
            if out.last() != Some(&p) {
                out.push(p);
            }
        }
        out
    }

    /// The path shifted by `offset` to the left (negative: right): each vertex moves along the
    /// normal of its own heading and keeps that heading (NAVSIM's `parallel_discrete_path`).
    pub fn offset(&self, offset: f64) -> Path {
        let normal = std::f64::consts::FRAC_PI_2;
        let poses = self
            .points
            .iter()
            .zip(&self.headings)
            .map(|(p, &h)| ([p[0] + (h + normal).cos() * offset, p[1] + (h + normal).sin() * offset], h))
            .collect();
        Self::from_poses(poses).expect("as many points as the path")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn project_and_pose_agree_on_an_l_shaped_path() {
        let p = Path::new([[0.0, 0.0], [10.0, 0.0], [10.0, 0.0], [10.0, 10.0]]).unwrap();
        assert_eq!(p.points.len(), 3);
        assert!((p.length() - 20.0).abs() < 1e-12);
        let pr = p.project([4.0, 1.5]);
        assert!((pr.s - 4.0).abs() < 1e-12 && (pr.lateral - 1.5).abs() < 1e-12);
        let pr = p.project([11.0, 5.0]);
        assert!((pr.s - 15.0).abs() < 1e-12 && (pr.lateral + 1.0).abs() < 1e-12);
        let q = p.pose_at_clamped(15.0);
        assert!((q.x - 10.0).abs() < 1e-12 && (q.y - 5.0).abs() < 1e-12);
        assert!((q.heading - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        // Beyond either end: the end.
        assert!((p.pose_at_clamped(25.0).y - 10.0).abs() < 1e-12);
        assert!(p.pose_at_clamped(-3.0).x.abs() < 1e-4);
        // Beyond the end, projection stops at the end too.
        assert!((p.project([10.0, 30.0]).s - 20.0).abs() < 1e-12);
    }

    #[test]
    fn offset_vertices_sit_at_the_offset_along_their_outgoing_normal() {
        // Before issue 17 this asserted the bisector rule's constant distance near the bend;
        // NAVSIM moves (10, 0) along the normal of its outgoing segment instead, so the offset
        // path's first segment tilts toward the centreline.
        let p = Path::new([[0.0, 0.0], [10.0, 0.0], [20.0, 5.0]]).unwrap();
        let left = p.offset(1.0);
        let (sin, cos) = 5f64.atan2(10.0).sin_cos();
        let want = [[0.0, 1.0], [10.0 - sin, cos], [20.0 - sin, 5.0 + cos]];
        for (q, w) in left.points.iter().zip(want) {
            assert!((q[0] - w[0]).abs() < 1e-12 && (q[1] - w[1]).abs() < 1e-12, "{q:?} against {w:?}");
        }
        let pr = p.project(left.points[2]);
        assert!((pr.s - p.length()).abs() < 1e-12 && (pr.lateral - 1.0).abs() < 1e-12);
        let straight = Path::new([[0.0, 0.0], [3.0, 0.0], [10.0, 0.0]]).unwrap().offset(-2.0);
        for s in [0.5, 3.0, 7.0] {
            assert!((straight.pose_at_clamped(s).y + 2.0).abs() < 1e-12, "s {s}");
        }
    }
}
