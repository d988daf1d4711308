//! Lanelets as lanes: centrelines from the two bounds, topology, speed limits, the welded
//! drivable region, intersection areas, which traffic light governs each connector, and point
//! location (which lanelet a vehicle is on).

use std::collections::HashMap;

use super::document::{Document, Intersection};
use super::drivable;
use super::track::wrap_angle;
use crate::scene::sample::{Lane, Point, Polygon};

/// Centreline point spacing, m (about NAVSIM's map resolution).
pub const CENTERLINE_SPACING: f64 = 1.0;
/// Speed limit of a lane when the file gives none at all: 30 mph, the US urban default, m/s.
pub const DEFAULT_SPEED_LIMIT: f64 = 13.4112;

pub fn length(p: &[Point]) -> f64 {
    p.windows(2).map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1])).sum()
}

/// `n ≥ 2` points evenly spaced by arc length along `p` (ends kept).
pub fn resample(p: &[Point], n: usize) -> Vec<Point> {
    let total = length(p);
    if p.len() < 2 || total <= 0.0 {
        return vec![p[0]; n];
    }
    let mut out = Vec::with_capacity(n);
    let (mut i, mut walked) = (0, 0.0);
    for k in 0..n {
        let s = total * k as f64 / (n - 1) as f64;
        loop {
            let seg = (p[i + 1][0] - p[i][0]).hypot(p[i + 1][1] - p[i][1]);
            if walked + seg >= s || i + 2 == p.len() {
                let w = if seg > 0.0 { ((s - walked) / seg).clamp(0.0, 1.0) } else { 0.0 };
                out.push([p[i][0] + w * (p[i + 1][0] - p[i][0]), p[i][1] + w * (p[i + 1][1] - p[i][1])]);
                break;
            }
            walked += seg;
            i += 1;
        }
    }
    out
}

/// The mean of the two bounds, each resampled to the same number of points.
pub fn centerline(left: &[Point], right: &[Point]) -> Vec<Point> {
    let n = ((length(left).max(length(right)) / CENTERLINE_SPACING).ceil() as usize + 1).max(2);
    let (l, r) = (resample(left, n), resample(right, n));
    l.iter().zip(&r).map(|(a, b)| [0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1])]).collect()
}

fn inside(ring: &[Point], p: Point) -> bool {
    let mut c = false;
    for i in 0..ring.len() {
        let (a, b) = (ring[i], ring[(i + 1) % ring.len()]);
        if (a[1] > p[1]) != (b[1] > p[1]) && p[0] < a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]) {
            c = !c;
        }
    }
    c
}

/// The lanes of a document in its world frame, with what sample extraction asks of them.
pub struct LaneMap {
    pub lanes: Vec<Lane>,
    /// Closed outline of each lane (right bound, then the left bound reversed).
    pub outlines: Vec<Vec<Point>>,
    /// Axis-aligned bounds of each outline.
    pub bounds: Vec<(Point, Point)>,
    pub index: HashMap<u64, usize>,
    pub drivable: Vec<Polygon>,
    /// Each 2020a intersection's area: the welded union of its connector lanelets.
    pub intersections: Vec<Polygon>,
    /// (connector lane id, index into `Document::traffic_lights`) for every connector a light
    /// governs.
    pub signals: Vec<(u64, usize)>,
}

/// The light governing each connector of `inter`: one referenced by the connector's incoming
/// lanelet (else by any lanelet of that incoming) whose directions cover the connector's turn.
fn governing_lights(doc: &Document, inter: &Intersection) -> Vec<(u64, usize)> {
    let light = |id: u64| doc.traffic_lights.iter().position(|t| t.id == id);
    let lanelet = |id: u64| doc.lanelets.iter().find(|l| l.id == id);
    let mut out = Vec::new();
    for inc in &inter.incomings {
        for (turn, connectors) in [(0, &inc.left), (1, &inc.straight), (2, &inc.right)] {
            for &c in connectors {
                let covers = |i: &usize| {
                    let d = doc.traffic_lights[*i].directions;
                    [d.left, d.straight, d.right][turn]
                };
                let lights_of = |ids: &mut dyn Iterator<Item = u64>| -> Option<usize> {
                    ids.filter_map(lanelet)
                        .flat_map(|l| l.traffic_lights.iter().copied())
                        .filter_map(light)
                        .find(|i| covers(i))
                };
                let preds = lanelet(c).map(|l| l.predecessors.clone()).unwrap_or_default();
                let own = lights_of(&mut preds.into_iter().filter(|p| inc.lanelets.contains(p)));
                if let Some(i) = own.or_else(|| lights_of(&mut inc.lanelets.iter().copied())) {
                    out.push((c, i));
                }
            }
        }
    }
    out
}

impl LaneMap {
    pub fn new(doc: &Document) -> Self {
        let fallback = doc
            .lanelets
            .iter()
            .filter_map(|l| l.speed_limit)
            .fold(None, |m: Option<f64>, v| Some(m.map_or(v, |m| m.max(v))));
        let lanes: Vec<Lane> = doc
            .lanelets
            .iter()
            .map(|l| Lane {
                id: l.id,
                centerline: centerline(&l.left, &l.right),
                left_boundary: l.left.clone(),
                right_boundary: l.right.clone(),
                speed_limit: l.speed_limit.or(fallback).unwrap_or(DEFAULT_SPEED_LIMIT),
                successors: l.successors.clone(),
                predecessors: l.predecessors.clone(),
                left_neighbor: l.adjacent_left,
                right_neighbor: l.adjacent_right,
                in_intersection: l.in_intersection,
            })
            .collect();
        let outlines: Vec<Vec<Point>> =
            doc.lanelets.iter().map(|l| l.right.iter().chain(l.left.iter().rev()).copied().collect()).collect();
        let bounds = outlines
            .iter()
            .map(|o: &Vec<Point>| {
                o.iter().fold(([f64::MAX; 2], [f64::MIN; 2]), |(lo, hi), p| {
                    ([lo[0].min(p[0]), lo[1].min(p[1])], [hi[0].max(p[0]), hi[1].max(p[1])])
                })
            })
            .collect();
        let index: HashMap<u64, usize> = lanes.iter().enumerate().map(|(i, l)| (l.id, i)).collect();
        let drivable = drivable::union(&outlines);
        let intersections = doc
            .intersections
            .iter()
            .flat_map(|x| {
                let rings: Vec<Vec<Point>> =
                    x.connectors().filter_map(|c| index.get(&c)).map(|&i| outlines[i].clone()).collect();
                drivable::union(&rings)
            })
            .collect();
        let signals = doc.intersections.iter().flat_map(|x| governing_lights(doc, x)).collect();
        Self { lanes, outlines, bounds, index, drivable, intersections, signals }
    }

    pub fn lane(&self, id: u64) -> &Lane {
        &self.lanes[self.index[&id]]
    }

    /// Heading of lane `i` at the centreline segment nearest to `p`.
    pub fn heading_near(&self, i: usize, p: Point) -> f64 {
        let c = &self.lanes[i].centerline;
        let d2 = |a: Point| (a[0] - p[0]).powi(2) + (a[1] - p[1]).powi(2);
        let j = (0..c.len() - 1).min_by(|&a, &b| d2(c[a]).total_cmp(&d2(c[b]))).unwrap_or(0);
        (c[j + 1][1] - c[j][1]).atan2(c[j + 1][0] - c[j][0])
    }

    /// Heading at the end of a lane's centreline.
    pub fn end_heading(&self, id: u64) -> f64 {
        let c = &self.lane(id).centerline;
        let (a, b) = (c[c.len() - 2], c[c.len() - 1]);
        (b[1] - a[1]).atan2(b[0] - a[0])
    }

    /// The lanelet a vehicle at `p` heading `heading` is on: the previous one while it still
    /// holds the point, else a successor or neighbour of it, else the best-aligned lanelet
    /// driven in the vehicle's direction; `None` off the lanelets.
    pub fn locate(&self, p: Point, heading: f64, prev: Option<u64>) -> Option<u64> {
        let hits: Vec<usize> = (0..self.lanes.len())
            .filter(|&i| {
                let (lo, hi) = self.bounds[i];
                p[0] >= lo[0] && p[0] <= hi[0] && p[1] >= lo[1] && p[1] <= hi[1] && inside(&self.outlines[i], p)
            })
            .filter(|&i| wrap_angle(self.heading_near(i, p) - heading).cos() > 0.0)
            .collect();
        if let Some(prev) = prev {
            if hits.iter().any(|&i| self.lanes[i].id == prev) {
                return Some(prev);
            }
            let last = self.lane(prev);
            let linked = |i: &usize| {
                let id = self.lanes[*i].id;
                last.successors.contains(&id)
                    || last.left_neighbor.is_some_and(|n| n.id == id)
                    || last.right_neighbor.is_some_and(|n| n.id == id)
            };
            if let Some(&i) = hits.iter().find(|i| linked(i)) {
                return Some(self.lanes[i].id);
            }
        }
        hits.into_iter()
            .max_by(|&a, &b| {
                let align = |i| wrap_angle(self.heading_near(i, p) - heading).cos();
                align(a).total_cmp(&align(b))
            })
            .map(|i| self.lanes[i].id)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resample_keeps_ends_and_spacing() {
        let p = [[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]];
        let r = resample(&p, 8);
        assert_eq!(r.len(), 8);
        assert_eq!(r[0], [0.0, 0.0]);
        assert!((r[7][0] - 3.0).abs() < 1e-12 && (r[7][1] - 4.0).abs() < 1e-12);
        for w in r.windows(2) {
            assert!(((w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]) - 1.0).abs() < 1e-9);
        }
    }

    #[test]
    fn centerline_is_the_mean_of_bounds_with_different_point_counts() {
        let left = [[0.0, 2.0], [5.0, 2.0], [10.0, 2.0]];
        let right = [[0.0, -2.0], [10.0, -2.0]];
        let c = centerline(&left, &right);
        assert_eq!(c.len(), 11);
        assert!(c.iter().all(|p| p[1].abs() < 1e-12));
        assert!((c[4][0] - 4.0).abs() < 1e-12);
    }
}
