//! Roads: lanes as parallel offsets of one reference path, cut into sections so the map has
//! successors, neighbours and a route; the drivable region is the one strip between the edges.

use super::path::Path;
use crate::scene::sample::{Lane, LaneLink, Point, Polygon};

/// Boundary sampling: curves every `ARC_STEP` metres (chord error under 1 cm for radii over
/// 30 m), lines every `LINE_STEP`, which keeps a scene's boundary at a few hundred segments.
pub const ARC_STEP: f64 = 1.5;
pub const LINE_STEP: f64 = 10.0;
/// Lane polylines are sampled finer than the boundary: they carry the driving geometry.
const LANE_STEP: f64 = 2.0;

#[derive(Clone, Copy, Debug)]
pub struct LaneSpec {
    /// Offset of the lane centre from the reference path (left positive).
    pub d: f64,
    /// +1 along the reference path, -1 against it.
    pub dir: f64,
    pub width: f64,
}

#[derive(Clone, Debug)]
pub struct Road {
    pub reference: Path,
    pub lanes: Vec<LaneSpec>,
    /// Offsets of the drivable edges (shoulders included).
    pub left_edge: f64,
    pub right_edge: f64,
    pub speed_limit: f64,
    /// Section boundaries in reference arc length, from 0 to the length.
    pub cuts: Vec<f64>,
}

impl Road {
    /// `forward` lanes along the reference path on its right, `backward` lanes against it on its
    /// left, with a parking shoulder of `shoulder` metres on each outer edge.
    pub fn new(reference: Path, forward: usize, backward: usize, width: f64, shoulder: f64, speed_limit: f64) -> Self {
        let mut lanes = Vec::new();
        for k in 0..forward {
            lanes.push(LaneSpec { d: -(k as f64 + 0.5) * width, dir: 1.0, width });
        }
        for k in 0..backward {
            lanes.push(LaneSpec { d: (k as f64 + 0.5) * width, dir: -1.0, width });
        }
        let length = reference.length();
        let sections = (length / 70.0).round().max(1.0) as usize;
        let cuts = (0..=sections).map(|i| length * i as f64 / sections as f64).collect();
        Self {
            reference,
            lanes,
            left_edge: backward as f64 * width + if backward > 0 { shoulder } else { 0.0 },
            right_edge: -(forward as f64 * width + shoulder),
            speed_limit,
            cuts,
        }
    }

    pub fn length(&self) -> f64 {
        self.reference.length()
    }

    pub fn lane_id(section: usize, lane: usize) -> u64 {
        1 + 16 * section as u64 + lane as u64
    }

    pub fn section_of(&self, s: f64) -> usize {
        self.cuts[1..].partition_point(|&c| c <= s).min(self.cuts.len() - 2)
    }

    /// The lane whose centre is nearest to offset `d` among lanes driven in direction `dir`.
    pub fn lane_at(&self, d: f64, dir: f64) -> Option<usize> {
        (0..self.lanes.len())
            .filter(|&k| self.lanes[k].dir == dir)
            .min_by(|&a, &b| (self.lanes[a].d - d).abs().total_cmp(&(self.lanes[b].d - d).abs()))
    }

    /// The adjacent lane on the `side` (+1 left, -1 right) of lane `k` as seen driving it.
    pub fn neighbour(&self, k: usize, side: f64) -> Option<usize> {
        let l = self.lanes[k];
        let want = l.d + side * l.dir * l.width;
        (0..self.lanes.len()).find(|&j| (self.lanes[j].d - want).abs() < 0.1 * l.width)
    }

    pub fn map_lanes(&self) -> Vec<Lane> {
        let n = self.cuts.len() - 1;
        let mut out = Vec::with_capacity(n * self.lanes.len());
        for j in 0..n {
            let (a, b) = (self.cuts[j], self.cuts[j + 1]);
            for (k, l) in self.lanes.iter().enumerate() {
                let (from, to) = if l.dir > 0.0 { (a, b) } else { (b, a) };
                let line = |d: f64| self.reference.sample(from, to, d, LANE_STEP, LANE_STEP);
                let link = |side: f64| {
                    self.neighbour(k, side)
                        .map(|m| LaneLink { id: Self::lane_id(j, m), same_direction: self.lanes[m].dir == l.dir })
                };
                let next = if l.dir > 0.0 { j + 1 } else { j.wrapping_sub(1) };
                let prev = if l.dir > 0.0 { j.wrapping_sub(1) } else { j + 1 };
                let id_in = |s: usize| if s < n { vec![Self::lane_id(s, k)] } else { vec![] };
                out.push(Lane {
                    id: Self::lane_id(j, k),
                    centerline: line(l.d),
                    left_boundary: line(l.d + l.dir * l.width / 2.0),
                    right_boundary: line(l.d - l.dir * l.width / 2.0),
                    speed_limit: self.speed_limit,
                    successors: id_in(next),
                    predecessors: id_in(prev),
                    left_neighbor: link(1.0),
                    right_neighbor: link(-1.0),
                    in_intersection: false,
                });
            }
        }
        out
    }

    /// The strip between the edges: one counter-clockwise ring.
    pub fn drivable(&self) -> Polygon {
        let l = self.length();
        let mut ring: Vec<Point> = self.reference.sample(0.0, l, self.right_edge, ARC_STEP, LINE_STEP);
        ring.extend(self.reference.sample(l, 0.0, self.left_edge, ARC_STEP, LINE_STEP));
        Polygon { exterior: ring, holes: Vec::new() }
    }

    /// Route lane ids when driving lane `lane_of(section)` through every section, in order.
    pub fn route(&self, lane_of: impl Fn(usize) -> usize) -> Vec<u64> {
        (0..self.cuts.len() - 1).map(|j| Self::lane_id(j, lane_of(j))).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::region::{Region, signed_area};
    use crate::scene::sample::Pose;

    #[test]
    fn two_way_curved_road_has_a_ccw_strip_and_linked_lanes() {
        let p = Path::chain(Pose::default(), &[(0.0, 60.0), (1.0 / 90.0, 80.0), (0.0, 60.0)]);
        let r = Road::new(p, 2, 1, 3.5, 2.0, 13.9);
        let poly = r.drivable();
        assert!(signed_area(&poly.exterior) > 0.0);
        let expect = 200.0 * (r.left_edge - r.right_edge);
        assert!((signed_area(&poly.exterior) - expect).abs() < 0.01 * expect);
        let region = Region::new(&[poly]);
        assert!(region.num_segments() < 300, "{}", region.num_segments());
        let lanes = r.map_lanes();
        assert_eq!(lanes.len(), 3 * r.cuts.windows(2).count());
        // The inner forward lane's left neighbour is the oncoming lane.
        let inner = &lanes[0];
        assert_eq!(inner.left_neighbor, Some(LaneLink { id: Road::lane_id(0, 2), same_direction: false }));
        assert_eq!(inner.right_neighbor, Some(LaneLink { id: Road::lane_id(0, 1), same_direction: true }));
        assert_eq!(lanes[2].successors, Vec::<u64>::new(), "the oncoming lane leaves the map at section 0");
        for l in &lanes {
            // Interior points: the first and last may lie on the road's end edges.
            let inner = &l.centerline[1..l.centerline.len() - 1];
            assert!(inner.iter().all(|&q| region.contains(q)), "lane {}", l.id);
        }
    }
}
