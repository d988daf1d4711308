//! The route centreline as NAVSIM's PDM-Closed builds it (`AbstractPDMPlanner`): the starting
//! lane is the on-route lane under the ego's rear axle whose nearest centreline point heads most
//! like the ego (else the on-route lane holding the ego's centre, else the one nearest its
//! footprint); a Dijkstra search over lane successors, among the lanes of the route's roadblocks
//! (cost: a lane's length), runs from it to the last of the 30 roadblocks from the starting
//! lane's one, or, when none can be reached, to the deepest lane it reached (the shortest of
//! those); the centreline is each lane's own points and headings in turn (nuPlan's discrete
//! baseline path, each point heading to the next, the last as the one before), concatenated.
//! So a route that hops to a neighbouring lane without a connector is followed along the
//! starting lane's successors, as NAVSIM follows it.

use std::collections::{BTreeMap, BTreeSet};

use super::path::{Path, lane_poses};
use crate::geometry::polygon::obb_ring_distance;
use crate::geometry::{ego_footprint, ring_contains};
use crate::scene::sample::{Lane, Map, Pose};

/// NAVSIM's `search_depth`: roadblocks the search looks ahead from the starting lane's one.
const SEARCH_DEPTH: usize = 30;

/// The route centreline and the starting lane's speed limit (PDM-Closed's target), or `None`
/// when the route has no lane with a centreline.
pub fn route_centerline(map: &Map, ego: Pose) -> Option<(Path, f64)> {
    let blocks = map.route_roadblocks();
    let by_id: BTreeMap<u64, &Lane> = map.lanes.iter().map(|l| (l.id, l)).collect();
    // The on-route lanes, in the map's order (NAVSIM's route lane dictionary).
    let on_route: BTreeSet<u64> = blocks.iter().flatten().copied().collect();
    let candidates: Vec<&Lane> = map.lanes.iter().filter(|l| on_route.contains(&l.id)).collect();
    let start = starting_lane(&candidates, ego)?;
    let block_of = |id: u64| blocks.iter().position(|b| b.contains(&id));
    // np.argmax over a mask with no match is 0.
    let from = block_of(start.id).unwrap_or(0);
    let target = &blocks[(from + SEARCH_DEPTH).min(blocks.len()) - 1];
    let lanes = search(start, target, &on_route, &by_id);
    let poses = lanes.iter().flat_map(|l| lane_poses(&l.centerline));
    Some((Path::from_discrete(poses.collect())?, start.speed_limit))
}

/// NAVSIM's `_get_starting_lane`.
fn starting_lane<'a>(candidates: &[&'a Lane], ego: Pose) -> Option<&'a Lane> {
    let axle = [ego.x, ego.y];
    let mut best: Option<(&Lane, f64)> = None;
    for &l in candidates {
        let ring = l.ring();
        if ring.len() < 3 || !ring_contains(&ring, axle) {
            continue;
        }
        let poses = lane_poses(&l.centerline);
        let nearest = poses.iter().min_by(|a, b| dist2(a.0, axle).total_cmp(&dist2(b.0, axle)));
        let Some(&(_, heading)) = nearest else { continue };
        let d = heading - ego.heading;
        let error = d.sin().atan2(d.cos()).abs();
        if best.is_none_or(|(_, e)| error < e) {
            best = Some((l, error));
        }
    }
    if let Some((l, _)) = best {
        return Some(l);
    }
    let footprint = ego_footprint(ego);
    let mut nearest: Option<(&Lane, f64)> = None;
    for &l in candidates {
        let ring = l.ring();
        if ring.len() < 3 {
            continue;
        }
        if ring_contains(&ring, [footprint.cx, footprint.cy]) {
            return Some(l);
        }
        let d = obb_ring_distance(&footprint, &ring);
        if nearest.is_none_or(|(_, e)| d < e) {
            nearest = Some((l, d));
        }
    }
    nearest.map(|(l, _)| l).or_else(|| candidates.first().copied())
}

fn dist2(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)
}

fn lane_length(l: &Lane) -> f64 {
    l.centerline.windows(2).map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1])).sum()
}

/// NAVSIM's `Dijkstra.search`: the lanes from `start` to the first lane of `target` popped, or
/// the cheapest of the deepest lanes expanded when no lane of `target` can be reached.
fn search<'a>(
    start: &'a Lane,
    target: &BTreeSet<u64>,
    on_route: &BTreeSet<u64>,
    by_id: &BTreeMap<u64, &'a Lane>,
) -> Vec<&'a Lane> {
    struct Open<'a> {
        lane: &'a Lane,
        dist: f64,
        depth: usize,
    }
    let mut parent: BTreeMap<u64, Option<&Lane>> = BTreeMap::from([(start.id, None)]);
    let mut open = vec![Open { lane: start, dist: 1.0, depth: 1 }];
    let mut expanded: Vec<(&Lane, f64, usize)> = Vec::new();
    let mut end = None;
    while !open.is_empty() {
        // The first of the cheapest (Python's min over (value, index) pairs).
        let k = (0..open.len()).min_by(|&a, &b| open[a].dist.total_cmp(&open[b].dist).then(a.cmp(&b))).unwrap();
        let cur = open.remove(k);
        if target.contains(&cur.lane.id) {
            end = Some(cur.lane);
            break;
        }
        expanded.push((cur.lane, cur.dist, cur.depth));
        for next in cur.lane.successors.iter().filter(|id| on_route.contains(id)).filter_map(|id| by_id.get(id)) {
            let alt = cur.dist + lane_length(next);
            let seen = expanded.iter().any(|e| e.0.id == next.id);
            match open.iter_mut().find(|o| o.lane.id == next.id) {
                None if !seen => {
                    parent.insert(next.id, Some(cur.lane));
                    open.push(Open { lane: next, dist: alt, depth: cur.depth + 1 });
                }
                Some(o) if alt < o.dist => {
                    parent.insert(next.id, Some(cur.lane));
                    o.dist = alt;
                    o.depth = cur.depth + 1;
                }
                _ => {}
            }
        }
    }
    let end = end.unwrap_or_else(|| {
        let deepest = expanded.iter().map(|e| e.2).max().unwrap_or(1);
        expanded.iter().filter(|e| e.2 == deepest).min_by(|a, b| a.1.total_cmp(&b.1)).map_or(start, |e| e.0)
    });
    let mut path = vec![end];
    let mut at = end;
    while let Some(Some(p)) = parent.get(&at.id) {
        path.push(p);
        at = p;
    }
    path.reverse();
    path
}

/// The samples of a set the scorer refuses (no route centreline to score progress along),
/// counted as a set is written: `import` says so at the end, since score, eval and train
/// refuse the whole set for one.
#[derive(Clone, Debug, Default)]
pub struct Unscorable {
    pub count: usize,
    pub first: Option<String>,
}

impl Unscorable {
    pub fn see(&mut self, s: &crate::scene::Sample) {
        if route_centerline(&s.map, s.ego[crate::scene::sample::T0].pose).is_none() {
            self.count += 1;
            self.first.get_or_insert_with(|| s.token.clone());
        }
    }

    /// The warning, when any sample was unscorable.
    pub fn warning(&self) -> Option<String> {
        self.first.as_ref().map(|first| {
            format!(
                "warning: {} ({first} first) have no route centreline: score, eval and train refuse a set that holds them",
                crate::util::count(self.count, "sample", "samples")
            )
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::sample::{LaneLink, Point};

    /// Two sections of a two-lane road along +x: lanes 1 (y = 0) and 2 (y = 3.5) up to x = 70,
    /// 11 and 12 after it; 1 → 11 and 2 → 12, neighbours side by side. Lane 2's limit differs.
    fn two_sections(route: Vec<u64>) -> Map {
        let lane = |id: u64, y: f64, xs: &[f64], next: Option<u64>, beside: u64| Lane {
            id,
            centerline: xs.iter().map(|&x| [x, y]).collect(),
            left_boundary: xs.iter().map(|&x| [x, y + 1.75]).collect(),
            right_boundary: xs.iter().map(|&x| [x, y - 1.75]).collect(),
            speed_limit: if y > 0.0 { 10.0 } else { 15.0 },
            successors: next.into_iter().collect(),
            predecessors: vec![],
            left_neighbor: (y == 0.0).then_some(LaneLink { id: beside, same_direction: true }),
            right_neighbor: (y > 0.0).then_some(LaneLink { id: beside, same_direction: true }),
            in_intersection: false,
        };
        let (a, b) = (&[-60.0, 0.0, 70.0][..], &[70.0, 200.0][..]);
        let lanes = vec![
            lane(1, 0.0, a, Some(11), 2),
            lane(2, 3.5, a, Some(12), 1),
            lane(11, 0.0, b, None, 12),
            lane(12, 3.5, b, None, 11),
        ];
        Map { lanes, drivable: vec![], route, intersections: vec![] }
    }

    fn ys(p: &Path) -> Vec<f64> {
        p.points.iter().map(|q: &Point| q[1]).collect()
    }

    #[test]
    fn a_route_that_hops_lanes_is_followed_along_the_starting_lanes_successors() {
        // Joined in route order, the route 1, 12 jumped 3.5 m sideways at x = 70.
        let (path, limit) = route_centerline(&two_sections(vec![1, 12]), Pose::default()).unwrap();
        assert_eq!(ys(&path), [0.0; 5], "lane 1 then its successor 11");
        let xs: Vec<f64> = path.points.iter().map(|q| q[0]).collect();
        assert_eq!(xs, [-60.0, 0.0, 70.0, 70.0, 200.0], "each lane's own points, the join twice");
        assert!(path.headings.iter().all(|&h| h == 0.0));
        assert_eq!(limit, 15.0);
        // The ego in the left lane starts there, whatever lane the route names.
        let (path, limit) = route_centerline(&two_sections(vec![1, 11]), Pose::new(5.0, 3.4, 0.05)).unwrap();
        assert_eq!(ys(&path), [3.5; 5]);
        assert_eq!(limit, 10.0);
        // Off every lane: the one nearest the footprint.
        let (path, _) = route_centerline(&two_sections(vec![1, 11]), Pose::new(5.0, -4.0, 0.0)).unwrap();
        assert_eq!(ys(&path), [0.0; 5]);
    }

    #[test]
    fn the_evaluators_route_is_that_centreline() {
        let mut s = crate::eval::fixtures::straight_road(10.0, 15.0);
        s.map.lanes = two_sections(vec![]).lanes;
        s.map.route = vec![1, 12];
        let scene = crate::eval::EvalScene::new(&s).unwrap();
        assert_eq!(ys(&scene.route), [0.0; 5]);
    }

    #[test]
    fn without_a_way_to_the_last_roadblock_the_deepest_lane_reached_ends_it() {
        let mut map = two_sections(vec![1, 11]);
        map.lanes[0].successors.clear();
        let (path, _) = route_centerline(&map, Pose::default()).unwrap();
        assert_eq!(path.points.len(), 3, "lane 1 alone");
    }
}
