//! The drivable region as closed boundary rings: every ring edge is a true boundary, and a
//! point is drivable when it is inside an odd number of rings (exteriors and holes alike).

use super::intersect::ring_contains;
use crate::geometry::planar::{Point, Polygon};

/// Rings shorter than this (after dropping repeated points) or of smaller area are dropped.
pub const MIN_RING_AREA: f64 = 1e-6;

#[derive(Clone, Debug, Default)]
pub struct Region {
    /// Closed rings, each without the repeated closing point.
    pub rings: Vec<Vec<Point>>,
}

fn clean_ring(ring: &[Point]) -> Option<Vec<Point>> {
    let mut r: Vec<Point> = Vec::with_capacity(ring.len());
    for &p in ring {
        if r.last().is_none_or(|q: &Point| q[0] != p[0] || q[1] != p[1]) {
            r.push(p);
        }
    }
    while r.len() > 1 && r.first() == r.last() {
        r.pop();
    }
    (r.len() >= 3 && signed_area(&r).abs() >= MIN_RING_AREA).then_some(r)
}

/// Shoelace area, positive for counter-clockwise rings.
pub fn signed_area(ring: &[Point]) -> f64 {
    let n = ring.len();
    (0..n)
        .map(|i| {
            let (a, b) = (ring[i], ring[(i + 1) % n]);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum::<f64>()
        / 2.0
}

impl Region {
    /// Builds the rings of `polygons`, dropping empty and degenerate ones.
    pub fn new(polygons: &[Polygon]) -> Self {
        let rings = polygons
            .iter()
            .flat_map(|p| std::iter::once(&p.exterior).chain(p.holes.iter()))
            .filter_map(|r| clean_ring(r))
            .collect();
        Self { rings }
    }

    /// Every boundary edge as (a, b).
    pub fn segments(&self) -> impl Iterator<Item = (Point, Point)> + '_ {
        self.rings.iter().flat_map(|r| (0..r.len()).map(move |i| (r[i], r[(i + 1) % r.len()])))
    }

    pub fn num_segments(&self) -> usize {
        self.rings.iter().map(Vec::len).sum()
    }

    /// Even-odd inside test over all rings (a point on an edge may go either way): inside an
    /// odd number of rings.
    pub fn contains(&self, p: Point) -> bool {
        self.rings.iter().filter(|r| ring_contains(r, p)).count() % 2 == 1
    }

    /// `contains` for many points at once: crossings are found once per distinct y and
    /// counted by binary search, with `contains`' own arithmetic, so the answers are the same.
    pub fn contains_many(&self, points: &[Point]) -> Vec<bool> {
        let mut order: Vec<usize> = (0..points.len()).collect();
        order.sort_by(|&a, &b| points[a][1].total_cmp(&points[b][1]));
        let mut out = vec![false; points.len()];
        let mut xs: Vec<f64> = Vec::new();
        let mut current_y = f64::NAN;
        for &i in &order {
            let p = points[i];
            if p[1] != current_y {
                current_y = p[1];
                xs.clear();
                for (a, b) in self.segments() {
                    if (a[1] > p[1]) != (b[1] > p[1]) {
                        xs.push(a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]));
                    }
                }
                xs.sort_by(f64::total_cmp);
            }
            // Crossings strictly right of p: those with p.x < x.
            let right = xs.len() - xs.partition_point(|&x| x <= p[0]);
            out[i] = right % 2 == 1;
        }
        out
    }

    /// Axis-aligned bounds (min, max), or `None` for an empty region.
    pub fn bounds(&self) -> Option<(Point, Point)> {
        let mut it = self.rings.iter().flatten();
        let first = *it.next()?;
        Some(it.fold((first, first), |(lo, hi), p| {
            ([lo[0].min(p[0]), lo[1].min(p[1])], [hi[0].max(p[0]), hi[1].max(p[1])])
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(c: f64, h: f64) -> Vec<Point> {
        vec![[c - h, c - h], [c + h, c - h], [c + h, c + h], [c - h, c + h]]
    }

    #[test]
    fn holes_are_outside_and_degenerate_rings_are_dropped() {
        let mut hole = square(0.0, 1.0);
        hole.reverse();
        let poly = Polygon { exterior: square(0.0, 5.0), holes: vec![hole] };
        let flat = Polygon { exterior: vec![[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]], holes: vec![] };
        let empty = Polygon::default();
        let r = Region::new(&[poly, flat, empty]);
        assert_eq!(r.rings.len(), 2);
        assert!(r.contains([3.0, 0.0]));
        assert!(!r.contains([0.0, 0.0]));
        assert!(!r.contains([6.0, 0.0]));
        assert_eq!(r.num_segments(), 8);
        let pts: Vec<Point> = (0..400).map(|i| [(i % 20) as f64 * 0.6 - 6.0, (i / 20) as f64 * 0.6 - 6.0]).collect();
        let many = r.contains_many(&pts);
        assert!(pts.iter().zip(&many).all(|(p, &m)| r.contains(*p) == m));
        assert!(many.iter().any(|&m| m) && many.iter().any(|&m| !m));
    }
}
