//! Exact overlap tests for the evaluator: segment versus box (separating axes) and point in a
//! simple ring; box versus box is `sat::obb_overlap`. Touching counts as overlapping (closed sets), as shapely's
//! `intersects` does in the evaluator this mirrors.

use super::Obb;
use crate::geometry::planar::Point;

/// The box's two unit axes (length, width).
fn axes(b: &Obb) -> [Point; 2] {
    let (s, c) = b.heading.sin_cos();
    [[c, s], [-s, c]]
}

/// Interval of the box projected on `axis`.
fn project_box(b: &Obb, axis: Point) -> (f64, f64) {
    let [u, v] = axes(b);
    let centre = b.cx * axis[0] + b.cy * axis[1];
    let r = b.half_length * (u[0] * axis[0] + u[1] * axis[1]).abs()
        + b.half_width * (v[0] * axis[0] + v[1] * axis[1]).abs();
    (centre - r, centre + r)
}

fn disjoint(a: (f64, f64), b: (f64, f64)) -> bool {
    a.1 < b.0 || b.1 < a.0
}

/// True when the closed segment `p`–`q` meets the closed box.
pub fn segment_intersects_obb(p: Point, q: Point, b: &Obb) -> bool {
    let seg = |axis: Point| {
        let (s, t) = (p[0] * axis[0] + p[1] * axis[1], q[0] * axis[0] + q[1] * axis[1]);
        (s.min(t), s.max(t))
    };
    let (dx, dy) = (q[0] - p[0], q[1] - p[1]);
    let len = dx.hypot(dy);
    let mut candidates = axes(b).to_vec();
    if len > 0.0 {
        candidates.push([-dy / len, dx / len]);
    }
    candidates.into_iter().all(|axis| !disjoint(seg(axis), project_box(b, axis)))
}

/// Even-odd inside test of one closed ring (without its repeated closing point).
pub fn ring_contains(ring: &[Point], p: Point) -> bool {
    let n = ring.len();
    let mut inside = false;
    for i in 0..n {
        let (a, b) = (ring[i], ring[(i + 1) % n]);
        if (a[1] > p[1]) != (b[1] > p[1]) {
            let x = a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
            if p[0] < x {
                inside = !inside;
            }
        }
    }
    inside
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::planar::Pose;

    #[test]
    fn segment_hits_box_through_it_and_misses_beside_it() {
        let b = Obb::centered(Pose::new(0.0, 0.0, 0.3), 2.0, 1.0);
        assert!(segment_intersects_obb([-5.0, 0.0], [5.0, 0.0], &b));
        assert!(!segment_intersects_obb([-5.0, 3.0], [5.0, 3.0], &b));
        assert!(!segment_intersects_obb([2.0, 2.0], [3.0, -1.0], &b));
        assert!(segment_intersects_obb([0.1, 0.1], [0.2, 0.1], &b));
    }

    #[test]
    fn ring_contains_concave_ring() {
        let l = [[0.0, 0.0], [4.0, 0.0], [4.0, 1.0], [1.0, 1.0], [1.0, 4.0], [0.0, 4.0]];
        assert!(ring_contains(&l, [0.5, 3.0]));
        assert!(ring_contains(&l, [3.0, 0.5]));
        assert!(!ring_contains(&l, [3.0, 3.0]));
    }
}
