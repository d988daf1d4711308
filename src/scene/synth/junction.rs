//! A four-way junction: four arms with `lanes` lanes each way, curb corners rounded with radius
//! `corner`, connectors for left, straight and right turns, and one fixed-time signal per arm.
//! Built for the south arm (traffic heading north, +y) and rotated by quarter turns for the
//! others, arm `a` at `a` · 90° counter-clockwise (0 south, 1 east, 2 north, 3 west).

use std::f64::consts::{FRAC_PI_2, PI};

use super::path::Path;
use super::road::{ARC_STEP, LINE_STEP};
use crate::scene::sample::{DrivingCommand, Lane, LaneLink, Point, Polygon, Pose};

/// Share of a left turn's natural radius driven straight before and after its arc.
const LEFT_LEAD: f64 = 0.35;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Turn {
    Left,
    Straight,
    Right,
}

impl Turn {
    pub const ALL: [Turn; 3] = [Turn::Left, Turn::Straight, Turn::Right];

    pub fn command(self) -> DrivingCommand {
        match self {
            Turn::Left => DrivingCommand::Left,
            Turn::Straight => DrivingCommand::Straight,
            Turn::Right => DrivingCommand::Right,
        }
    }

    /// The arm a turn from arm `a` leaves by.
    pub fn exit(self, a: usize) -> usize {
        (a + match self {
            Turn::Right => 1,
            Turn::Straight => 2,
            Turn::Left => 3,
        }) % 4
    }
}

#[derive(Clone, Copy, Debug)]
pub struct Junction {
    pub lanes: usize,
    pub width: f64,
    pub corner: f64,
    /// Distance from the centre to the far end of each arm.
    pub arm: f64,
    pub speed_limit: f64,
}

fn rotate(p: Point, a: usize) -> Point {
    let (s, c) = (a as f64 * FRAC_PI_2).sin_cos();
    [c * p[0] - s * p[1], s * p[0] + c * p[1]]
}

/// `p` turned by `a` quarter turns about the junction's centre.
pub fn rotate_pose(p: Pose, a: usize) -> Pose {
    let q = rotate([p.x, p.y], a);
    Pose::new(q[0], q[1], p.heading + a as f64 * FRAC_PI_2)
}

impl Junction {
    /// Half the road width.
    pub fn half(&self) -> f64 {
        self.lanes as f64 * self.width
    }

    /// Distance from the centre to where arms end and the junction area begins.
    pub fn entry(&self) -> f64 {
        self.half() + self.corner
    }

    fn lane_x(&self, k: usize) -> f64 {
        (k as f64 + 0.5) * self.width
    }

    pub fn in_id(a: usize, k: usize) -> u64 {
        100 + 10 * a as u64 + k as u64
    }
    pub fn out_id(a: usize, k: usize) -> u64 {
        200 + 10 * a as u64 + k as u64
    }
    pub fn connector_id(a: usize, k: usize, t: Turn) -> u64 {
        1000 + 100 * a as u64 + 10 * k as u64 + t as u64
    }

    /// Incoming lane `k` of arm `a` (k = 0 next to the centre line), ending at the entry.
    pub fn in_lane(&self, a: usize, k: usize) -> Path {
        let start = Pose::new(self.lane_x(k), -self.arm, FRAC_PI_2);
        Path::chain(rotate_pose(start, a), &[(0.0, self.arm - self.entry())])
    }

    pub fn out_lane(&self, a: usize, k: usize) -> Path {
        let start = Pose::new(-self.lane_x(k), -self.entry(), -FRAC_PI_2);
        Path::chain(rotate_pose(start, a), &[(0.0, self.arm - self.entry())])
    }

    /// Turns allowed from lane `k`: left from the innermost, right from the outermost.
    pub fn allows(&self, k: usize, t: Turn) -> bool {
        match t {
            Turn::Left => k == 0,
            Turn::Straight => true,
            Turn::Right => k + 1 == self.lanes,
        }
    }

    /// The connector from incoming lane `k` of arm `a` (same lane index on the way out).
    pub fn connector(&self, a: usize, k: usize, t: Turn) -> Path {
        let (x, e) = (self.lane_x(k), self.entry());
        let seg = match t {
            Turn::Straight => (0.0, 2.0 * e),
            Turn::Right => (-1.0 / (e - x), (e - x) * FRAC_PI_2),
            Turn::Left => {
                // Straight in, a tighter arc, straight out: the front overhang sweeps outside the
                // arc, and pulling the arc's centre into the junction keeps it off the far curb.
                let d = LEFT_LEAD * (e + x);
                let r = e + x - d;
                return Path::chain(
                    rotate_pose(Pose::new(x, -e, FRAC_PI_2), a),
                    &[(0.0, d), (1.0 / r, r * FRAC_PI_2), (0.0, d)],
                );
            }
        };
        Path::chain(rotate_pose(Pose::new(x, -e, FRAC_PI_2), a), &[seg])
    }

    /// A whole route as one path, with its lanes as (id, start, end) in the path's arc length.
    pub fn route(&self, a: usize, k: usize, t: Turn) -> (Path, Vec<(u64, f64, f64)>) {
        let (i, c, o) = (self.in_lane(a, k), self.connector(a, k, t), self.out_lane(t.exit(a), k));
        let segs: Vec<(f64, f64)> =
            [&i, &c, &o].iter().flat_map(|p| p.pieces().iter().map(|q| (q.curvature, q.length))).collect();
        let (l0, l1) = (i.length(), i.length() + c.length());
        let lanes = vec![
            (Self::in_id(a, k), 0.0, l0),
            (Self::connector_id(a, k, t), l0, l1),
            (Self::out_id(t.exit(a), k), l1, f64::INFINITY),
        ];
        (Path::chain(i.pieces()[0].start, &segs), lanes)
    }

    pub fn map_lanes(&self) -> Vec<Lane> {
        let w = self.width;
        let lane = |id: u64, p: &Path, succ: Vec<u64>, pred: Vec<u64>, left, right, inside| {
            let side = |d: f64| p.sample(0.0, p.length(), d, ARC_STEP.min(2.0), 2.0);
            Lane {
                id,
                centerline: side(0.0),
                left_boundary: side(w / 2.0),
                right_boundary: side(-w / 2.0),
                speed_limit: self.speed_limit,
                successors: succ,
                predecessors: pred,
                left_neighbor: left,
                right_neighbor: right,
                in_intersection: inside,
            }
        };
        let n = self.lanes;
        let same = |id| Some(LaneLink { id, same_direction: true });
        let opposite = |id| Some(LaneLink { id, same_direction: false });
        let mut out = Vec::new();
        for a in 0..4 {
            for k in 0..n {
                let turns: Vec<Turn> = Turn::ALL.into_iter().filter(|&t| self.allows(k, t)).collect();
                let succ = turns.iter().map(|&t| Self::connector_id(a, k, t)).collect();
                let left = if k == 0 { opposite(Self::out_id(a, 0)) } else { same(Self::in_id(a, k - 1)) };
                let right = (k + 1 < n).then(|| Self::in_id(a, k + 1)).and_then(same);
                out.push(lane(Self::in_id(a, k), &self.in_lane(a, k), succ, vec![], left, right, false));
                // Out lanes are fed by every connector that leaves by this arm.
                let pred = (0..4)
                    .flat_map(|b| Turn::ALL.into_iter().map(move |t| (b, t)))
                    .filter(|&(b, t)| t.exit(b) == a && self.allows(k, t))
                    .map(|(b, t)| Self::connector_id(b, k, t))
                    .collect();
                let left = if k == 0 { opposite(Self::in_id(a, 0)) } else { same(Self::out_id(a, k - 1)) };
                let right = (k + 1 < n).then(|| Self::out_id(a, k + 1)).and_then(same);
                out.push(lane(Self::out_id(a, k), &self.out_lane(a, k), vec![], pred, left, right, false));
                for t in turns {
                    let id = Self::connector_id(a, k, t);
                    let c = self.connector(a, k, t);
                    out.push(lane(id, &c, vec![Self::out_id(t.exit(a), k)], vec![Self::in_id(a, k)], None, None, true));
                }
            }
        }
        out
    }

    /// The junction box: the drivable area inside |x|, |y| ≤ `entry`, i.e. the square with its
    /// four curb corners rounded off (counter-clockwise), where every connector runs.
    pub fn intersection(&self) -> Polygon {
        let (e, r) = (self.entry(), self.corner);
        let n = (r * FRAC_PI_2 / ARC_STEP).ceil().max(2.0) as usize;
        // South-east corner: the curb arc from the south arm's east edge to the east arm's
        // south edge, about the corner centre (e, -e).
        let mut piece = Vec::with_capacity(n + 1);
        piece.extend((0..=n).map(|i| {
            let ang = PI - FRAC_PI_2 * i as f64 / n as f64;
            [e + r * ang.cos(), -e + r * ang.sin()]
        }));
        let exterior = (0..4).flat_map(|a| piece.iter().map(move |&p| rotate(p, a))).collect();
        Polygon { exterior, holes: Vec::new() }
    }

    /// Connector ids of arm `a`'s incoming lanes with their turns.
    pub fn connectors_of(&self, a: usize) -> Vec<u64> {
        (0..self.lanes)
            .flat_map(|k| Turn::ALL.into_iter().filter(move |&t| self.allows(k, t)).map(move |t| (k, t)))
            .map(|(k, t)| Self::connector_id(a, k, t))
            .collect()
    }

    /// The whole junction as one counter-clockwise ring (arms and the rounded cross together).
    pub fn drivable(&self) -> Polygon {
        let (h, e, r, arm) = (self.half(), self.entry(), self.corner, self.arm);
        let steps = |from: Point, to: Point| -> Vec<Point> {
            let n = ((to[0] - from[0]).hypot(to[1] - from[1]) / LINE_STEP).ceil().max(1.0) as usize;
            (0..n)
                .map(|i| {
                    let u = i as f64 / n as f64;
                    [from[0] + u * (to[0] - from[0]), from[1] + u * (to[1] - from[1])]
                })
                .collect()
        };
        // South arm's end cap and east side, the south-east curb, the east arm's south side.
        let mut piece = vec![[-h, -arm]];
        piece.extend(steps([h, -arm], [h, -e]));
        let n = (r * FRAC_PI_2 / ARC_STEP).ceil().max(2.0) as usize;
        piece.extend((0..n).map(|i| {
            let ang = PI - FRAC_PI_2 * i as f64 / n as f64;
            [e + r * ang.cos(), -e + r * ang.sin()]
        }));
        piece.extend(steps([e, -h], [arm, -h]));
        let exterior = (0..4).flat_map(|a| piece.iter().map(move |&p| rotate(p, a))).collect();
        Polygon { exterior, holes: Vec::new() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{Region, ego_footprint, region::signed_area};

    #[test]
    fn routes_join_up_and_a_turning_ego_stays_on_the_junction() {
        let j = Junction { lanes: 1, width: 3.5, corner: 8.0, arm: 80.0, speed_limit: 13.9 };
        let poly = j.drivable();
        assert!(signed_area(&poly.exterior) > 0.0);
        let region = Region::new(&[poly]);
        for t in Turn::ALL {
            let (p, lanes) = j.route(0, 0, t);
            let end = j.out_lane(t.exit(0), 0).end_pose();
            let got = p.end_pose();
            assert!((got.x - end.x).abs() < 1e-9 && (got.y - end.y).abs() < 1e-9, "{t:?}");
            assert_eq!(lanes.len(), 3);
            // The ego's rear axle on the route keeps every footprint corner on the junction.
            let mut s = 2.0;
            while s < p.length() - 5.0 {
                let f = p.frame(s);
                let fp = ego_footprint(Pose::new(f.x, f.y, f.heading));
                assert!(fp.corners().iter().all(|&c| region.contains(c)), "{t:?} at s = {s}");
                s += 0.5;
            }
        }
        let lanes = j.map_lanes();
        let ids: std::collections::BTreeSet<u64> = lanes.iter().map(|l| l.id).collect();
        assert_eq!(ids.len(), lanes.len(), "lane ids are unique");
        for l in &lanes {
            assert!(l.successors.iter().chain(&l.predecessors).all(|s| ids.contains(s)));
        }
    }
}
