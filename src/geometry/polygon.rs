//! Polygon queries the evaluator asks as shapely does in NAVSIM: does a box meet a ring
//! (`intersects`, closed sets), how far apart are two shapes (`distance`, 0 when they meet),
//! the area centroid of a ring, and whether a shape meets a polyline's buffer with square caps
//! (PDM-Closed's driving corridor).

use super::intersect::{ring_contains, segment_intersects_obb};
use super::obb::Obb;
use crate::geometry::planar::Point;

fn sub(a: Point, b: Point) -> Point {
    [a[0] - b[0], a[1] - b[1]]
}

fn dot(a: Point, b: Point) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

fn cross(a: Point, b: Point) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

/// Distance from `p` to the closed segment `a`–`b`.
pub fn point_segment_distance(p: Point, a: Point, b: Point) -> f64 {
    let (ab, ap) = (sub(b, a), sub(p, a));
    let len2 = dot(ab, ab);
    let t = if len2 > 0.0 { (dot(ap, ab) / len2).clamp(0.0, 1.0) } else { 0.0 };
    let q = [a[0] + t * ab[0] - p[0], a[1] + t * ab[1] - p[1]];
    q[0].hypot(q[1])
}

/// True when the closed segments `a`–`b` and `c`–`d` share a point.
pub fn segments_intersect(a: Point, b: Point, c: Point, d: Point) -> bool {
    let (d1, d2) = (cross(sub(b, a), sub(c, a)), cross(sub(b, a), sub(d, a)));
    let (d3, d4) = (cross(sub(d, c), sub(a, c)), cross(sub(d, c), sub(b, c)));
    if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0)) && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0)) {
        return true;
    }
    // Touching or collinear: some endpoint lies on the other segment.
    point_segment_distance(c, a, b) == 0.0
        || point_segment_distance(d, a, b) == 0.0
        || point_segment_distance(a, c, d) == 0.0
        || point_segment_distance(b, c, d) == 0.0
}

/// Distance between two closed segments.
pub fn segment_distance(a: Point, b: Point, c: Point, d: Point) -> f64 {
    if segments_intersect(a, b, c, d) {
        return 0.0;
    }
    point_segment_distance(a, c, d)
        .min(point_segment_distance(b, c, d))
        .min(point_segment_distance(c, a, b))
        .min(point_segment_distance(d, a, b))
}

fn edges(ring: &[Point]) -> impl Iterator<Item = (Point, Point)> + '_ {
    (0..ring.len()).map(move |i| (ring[i], ring[(i + 1) % ring.len()]))
}

/// True when the closed box and the closed region of the simple ring share a point.
pub fn ring_intersects_obb(ring: &[Point], b: &Obb) -> bool {
    if ring.len() < 3 {
        return false;
    }
    edges(ring).any(|(p, q)| segment_intersects_obb(p, q, b)) || ring_contains(ring, [b.cx, b.cy])
}

/// True when the box lies in the ring's interior (shapely's `within`, boundary excluded up to
/// the inside test's own tie-breaking).
pub fn obb_within_ring(b: &Obb, ring: &[Point]) -> bool {
    let c = b.corners();
    c.iter().all(|&p| ring_contains(ring, p)) && !edges(ring).any(|(p, q)| segment_intersects_obb(p, q, b))
}

/// Distance between a box and a ring's region (0 when they meet).
pub fn obb_ring_distance(b: &Obb, ring: &[Point]) -> f64 {
    if ring_intersects_obb(ring, b) {
        return 0.0;
    }
    let c = b.corners();
    let mut best = f64::INFINITY;
    for i in 0..4 {
        let (p, q) = (c[i], c[(i + 1) % 4]);
        for (a, e) in edges(ring) {
            best = best.min(segment_distance(p, q, a, e));
        }
    }
    best
}

/// Distance between two boxes (0 when they overlap).
pub fn obb_distance(a: &Obb, b: &Obb) -> f64 {
    obb_ring_distance(a, &b.corners())
}

/// The area centroid of a simple ring (the vertex mean when its area vanishes).
pub fn ring_centroid(ring: &[Point]) -> Point {
    let (mut a, mut cx, mut cy) = (0.0, 0.0, 0.0);
    let o = ring[0];
    for (p, q) in edges(ring) {
        let (p, q) = (sub(p, o), sub(q, o));
        let w = cross(p, q);
        a += w;
        cx += (p[0] + q[0]) * w;
        cy += (p[1] + q[1]) * w;
    }
    if a.abs() < 1e-12 {
        let n = ring.len() as f64;
        return [ring.iter().map(|p| p[0]).sum::<f64>() / n, ring.iter().map(|p| p[1]).sum::<f64>() / n];
    }
    [o[0] + cx / (3.0 * a), o[1] + cy / (3.0 * a)]
}

/// Distance from a ring's region to a polyline (0 when they meet).
fn ring_polyline_distance(ring: &[Point], line: &[Point]) -> f64 {
    if line.iter().any(|&p| ring_contains(ring, p)) {
        return 0.0;
    }
    let mut best = f64::INFINITY;
    for w in line.windows(2) {
        for (a, e) in edges(ring) {
            best = best.min(segment_distance(w[0], w[1], a, e));
        }
    }
    if line.len() == 1 {
        for (a, e) in edges(ring) {
            best = best.min(point_segment_distance(line[0], a, e));
        }
    }
    best
}

/// The end cap of a square-capped buffer: the square of half-size `r` beyond `end`, along the
/// direction from `before` to `end`.
fn cap(before: Point, end: Point, r: f64) -> Option<Obb> {
    let d = sub(end, before);
    let len = d[0].hypot(d[1]);
    if len == 0.0 {
        return None;
    }
    let (ux, uy) = (d[0] / len, d[1] / len);
    Some(Obb {
        cx: end[0] + ux * r / 2.0,
        cy: end[1] + uy * r / 2.0,
        heading: uy.atan2(ux),
        half_length: r / 2.0,
        half_width: r,
    })
}

/// True when the ring's region meets the buffer of `line` by `r` with round joins and square
/// caps (shapely's `buffer(r, cap_style=square)`; shapely approximates the round joins by
/// polygons, which this does not).
pub fn ring_meets_square_buffer(ring: &[Point], line: &[Point], r: f64) -> bool {
    if ring.len() < 3 || line.is_empty() {
        return false;
    }
    if ring_polyline_distance(ring, line) <= r {
        return true;
    }
    if line.len() == 1 {
        let b = Obb { cx: line[0][0], cy: line[0][1], heading: 0.0, half_length: r, half_width: r };
        return ring_intersects_obb(ring, &b);
    }
    let n = line.len();
    let caps = [cap(line[1], line[0], r), cap(line[n - 2], line[n - 1], r)];
    caps.iter().flatten().any(|c| ring_intersects_obb(ring, c))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::planar::Pose;

    #[test]
    fn distances_and_intersections_of_boxes_rings_and_segments() {
        assert_eq!(segment_distance([0.0, 0.0], [2.0, 0.0], [1.0, -1.0], [1.0, 1.0]), 0.0);
        assert!((segment_distance([0.0, 0.0], [2.0, 0.0], [3.0, 1.0], [3.0, 2.0]) - 2f64.sqrt()).abs() < 1e-12);
        assert!(segments_intersect([0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [2.0, 5.0]), "touching ends");
        let a = Obb::centered(Pose::new(0.0, 0.0, 0.0), 4.0, 2.0);
        let b = Obb::centered(Pose::new(7.0, 0.0, 0.0), 4.0, 2.0);
        assert!((obb_distance(&a, &b) - 3.0).abs() < 1e-12);
        let c = Obb::centered(Pose::new(5.0, 3.0, std::f64::consts::FRAC_PI_2), 4.0, 2.0);
        // c spans x in [4, 6], y in [1, 5]: the nearest points are a's corner (2, 1) and c's edge x = 4.
        assert!((obb_distance(&a, &c) - 2.0).abs() < 1e-12);
        let ring = vec![[-10.0, -10.0], [10.0, -10.0], [10.0, 10.0], [-10.0, 10.0]];
        assert!(ring_intersects_obb(&ring, &a) && obb_within_ring(&a, &ring));
        let far = vec![[20.0, 0.0], [30.0, 0.0], [30.0, 5.0]];
        assert!(!ring_intersects_obb(&far, &a));
        assert!((obb_ring_distance(&a, &far) - 18.0).abs() < 1e-12);
    }

    #[test]
    fn centroid_of_an_l_and_the_square_capped_corridor() {
        // An L of a 2x1 and a 1x1 rectangle: area 3, centroid by parts.
        let l = vec![[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [1.0, 1.0], [1.0, 2.0], [0.0, 2.0]];
        let c = ring_centroid(&l);
        let expect = [(2.0 * 1.0 + 1.0 * 0.5) / 3.0, (2.0 * 0.5 + 1.0 * 1.5) / 3.0];
        assert!((c[0] - expect[0]).abs() < 1e-12 && (c[1] - expect[1]).abs() < 1e-12, "{c:?}");
        let line = [[0.0, 0.0], [10.0, 0.0]];
        let boxed = |x: f64, y: f64| Obb::centered(Pose::new(x, y, 0.0), 0.2, 0.2).corners().to_vec();
        assert!(ring_meets_square_buffer(&boxed(5.0, 1.05), &line, 1.0), "beside the line");
        assert!(!ring_meets_square_buffer(&boxed(5.0, 1.2), &line, 1.0));
        // Past the end: a square cap reaches its corner, a round one would not.
        assert!(ring_meets_square_buffer(&boxed(11.0, 1.05), &line, 1.0));
        assert!(!ring_meets_square_buffer(&boxed(11.2, 0.0), &line, 1.0));
    }
}
