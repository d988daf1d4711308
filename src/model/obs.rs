//! The observation X: a vectorized, privileged stand-in for the paper's cameras (what a
//! perception stack outputs), read from a sample at t = 0 and before, never after:
//! - ego status: speed, acceleration, driving command, and the route ahead: the centreline of
//!   the route's lanes from the point nearest the ego, every 5 m over 115 m (the navigation
//!   input a planner gets, as NAVSIM's route);
//! - the nearest agents present at t = 0 with their 2 s history at 2 Hz (position, heading,
//!   presence), box size, velocity and class; masked;
//! - lane centreline pieces (at most 25 m each) resampled to a fixed number of points, with route,
//!   intersection and speed-limit features; masked;
//! - drivable-boundary points every `boundary_spacing` metres with the boundary's direction,
//!   nearest to a point 12 m ahead first; masked.
//! Coordinates are ego-frame metres / 32, speeds / 10. Widths are constants so a network's
//! input width is known from the config.
//!
//! The BEV semantic targets (`sem_points`) are the one part that reads geometry: the sample's
//! drivable region and agent boxes at t = 0, never later.

use crate::geometry::{Obb, Region};
use crate::scene::sample::{AgentClass, DrivingCommand, HISTORY_FRAMES, Point, Sample, T0};
use crate::util::Rng;

use super::config::ObsConfig;

pub const POS_SCALE: f64 = 32.0;
pub const SPEED_SCALE: f64 = 10.0;
/// History frames of an agent: t = -2.0, -1.5, -1.0, -0.5, 0 s.
pub const AGENT_HISTORY: usize = HISTORY_FRAMES / 5 + 1;
/// Route centreline points ahead of the ego and their spacing (m).
pub const ROUTE_POINTS: usize = 24;
pub const ROUTE_SPACING: f64 = 5.0;
/// Ego status (6) and the route: its points and a flag that there is one.
pub const EGO_FEATURES: usize = 6 + 2 * ROUTE_POINTS + 1;
pub const AGENT_FEATURES: usize = 4 + 2 + 5 * AGENT_HISTORY + 2;
pub const BOUNDARY_FEATURES: usize = 4;
/// Longest lane piece (m).
pub const LANE_PIECE: f64 = 25.0;
/// Boundary points are ranked by distance to this ego-frame point (ahead matters more).
pub const BOUNDARY_FOCUS: Point = [12.0, 0.0];

pub fn lane_features(points: usize) -> usize {
    2 * points + 3
}

/// BEV semantic classes.
pub const SEM_CLASSES: usize = 3;
pub const SEM_DRIVABLE: u8 = 0;
pub const SEM_VEHICLE: u8 = 1;
pub const SEM_OTHER: u8 = 2;
/// The BEV window the semantic points are drawn from: x in [-16, 48] m, y in [-32, 32] m.
pub const SEM_WINDOW: ([f64; 2], [f64; 2]) = ([-16.0, 48.0], [-32.0, 32.0]);

/// One sample's observation: fixed-size feature arrays and masks.
#[derive(Clone, Debug, PartialEq)]
pub struct Observation {
    pub ego: Vec<f32>,
    /// [agents, AGENT_FEATURES]
    pub agents: Vec<f32>,
    pub agent_mask: Vec<f32>,
    /// [lanes, lane_features]
    pub lanes: Vec<f32>,
    pub lane_mask: Vec<f32>,
    /// [boundary_points, BOUNDARY_FEATURES]
    pub boundary: Vec<f32>,
    pub boundary_mask: Vec<f32>,
}

fn class_onehot(c: AgentClass) -> [f32; 4] {
    let mut v = [0.0; 4];
    v[match c {
        AgentClass::Vehicle => 0,
        AgentClass::Pedestrian => 1,
        AgentClass::Cyclist => 2,
        AgentClass::StaticObject => 3,
    }] = 1.0;
    v
}

fn norm(p: Point) -> f64 {
    (p[0] * p[0] + p[1] * p[1]).sqrt()
}

fn sub(a: Point, b: Point) -> Point {
    [a[0] - b[0], a[1] - b[1]]
}

/// Splits a polyline into pieces of at most `max_len` metres (sharing end points).
fn pieces(line: &[Point], max_len: f64) -> Vec<Vec<Point>> {
    let mut out = Vec::new();
    let mut cur: Vec<Point> = Vec::new();
    let mut len = 0.0;
    for &p in line {
        if let Some(&q) = cur.last() {
            let d = norm(sub(p, q));
            if len + d > max_len && cur.len() >= 2 {
                out.push(std::mem::take(&mut cur));
                cur.push(q);
                len = 0.0;
            }
            len += d;
        }
        cur.push(p);
    }
    if cur.len() >= 2 {
        out.push(cur);
    }
    out
}

/// `n` points evenly spaced by arc length along a polyline (n >= 1).
pub fn resample(line: &[Point], n: usize) -> Vec<Point> {
    let seg: Vec<f64> = line.windows(2).map(|w| norm(sub(w[1], w[0]))).collect();
    let total: f64 = seg.iter().sum();
    (0..n)
        .map(|i| {
            let mut s = if n == 1 { 0.0 } else { total * i as f64 / (n - 1) as f64 };
            for (k, &l) in seg.iter().enumerate() {
                if s <= l || k + 1 == seg.len() {
                    let f = if l > 0.0 { (s / l).min(1.0) } else { 0.0 };
                    let (a, b) = (line[k], line[k + 1]);
                    return [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])];
                }
                s -= l;
            }
            line[0]
        })
        .collect()
}

impl Observation {
    /// The observation of `s` (frames up to t = 0 only).
    pub fn new(s: &Sample, cfg: &ObsConfig) -> Self {
        let e = &s.ego[T0];
        let cmd = match s.command {
            DrivingCommand::Left => 0,
            DrivingCommand::Straight => 1,
            DrivingCommand::Right => 2,
            DrivingCommand::Unknown => 3,
        };
        let mut ego = vec![(e.speed / SPEED_SCALE) as f32, (e.acceleration / 3.0) as f32, 0.0, 0.0, 0.0, 0.0];
        ego[2 + cmd] = 1.0;
        match route_ahead(s) {
            Some(pts) => {
                ego.extend(pts.iter().flat_map(|p| [(p[0] / POS_SCALE) as f32, (p[1] / POS_SCALE) as f32]));
                ego.push(1.0);
            }
            None => ego.extend(std::iter::repeat_n(0.0, 2 * ROUTE_POINTS + 1)),
        }

        // Agents present at t = 0, nearest first.
        let mut present: Vec<(f64, usize)> = s
            .agents
            .iter()
            .enumerate()
            .filter_map(|(i, a)| a.at(T0).map(|st| (norm([st.pose.x, st.pose.y]), i)))
            .filter(|(d, _)| *d <= cfg.radius)
            .collect();
        present.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let mut agents = vec![0f32; cfg.agents * AGENT_FEATURES];
        let mut agent_mask = vec![0f32; cfg.agents];
        for (slot, &(_, i)) in present.iter().take(cfg.agents).enumerate() {
            let a = &s.agents[i];
            let f = &mut agents[slot * AGENT_FEATURES..(slot + 1) * AGENT_FEATURES];
            f[..4].copy_from_slice(&class_onehot(a.class));
            f[4] = (a.length / 5.0) as f32;
            f[5] = (a.width / 2.5) as f32;
            for h in 0..AGENT_HISTORY {
                let frame = T0 + 5 * h - (AGENT_HISTORY - 1) * 5;
                if let Some(st) = a.at(frame) {
                    let o = 6 + 5 * h;
                    f[o] = 1.0;
                    f[o + 1] = (st.pose.x / POS_SCALE) as f32;
                    f[o + 2] = (st.pose.y / POS_SCALE) as f32;
                    f[o + 3] = st.pose.heading.sin() as f32;
                    f[o + 4] = st.pose.heading.cos() as f32;
                }
            }
            let now = a.at(T0).expect("present at t = 0");
            f[AGENT_FEATURES - 2] = (now.vx / SPEED_SCALE) as f32;
            f[AGENT_FEATURES - 1] = (now.vy / SPEED_SCALE) as f32;
            agent_mask[slot] = 1.0;
        }

        // Lane pieces inside the radius, nearest first.
        let lf = lane_features(cfg.lane_points);
        let mut cands: Vec<(f64, Vec<Point>, [f32; 3])> = Vec::new();
        for l in &s.map.lanes {
            let inside: Vec<Point> = l.centerline.iter().copied().filter(|p| norm(*p) <= cfg.radius).collect();
            let flags = [
                s.map.route.contains(&l.id) as u8 as f32,
                l.in_intersection as u8 as f32,
                (l.speed_limit / 20.0) as f32,
            ];
            for piece in pieces(&inside, LANE_PIECE) {
                let d = piece.iter().map(|p| norm(*p)).fold(f64::INFINITY, f64::min);
                cands.push((d, piece, flags));
            }
        }
        cands.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut lanes = vec![0f32; cfg.lanes * lf];
        let mut lane_mask = vec![0f32; cfg.lanes];
        for (slot, (_, piece, flags)) in cands.iter().take(cfg.lanes).enumerate() {
            let f = &mut lanes[slot * lf..(slot + 1) * lf];
            for (k, p) in resample(piece, cfg.lane_points).iter().enumerate() {
                f[2 * k] = (p[0] / POS_SCALE) as f32;
                f[2 * k + 1] = (p[1] / POS_SCALE) as f32;
            }
            f[lf - 3..].copy_from_slice(flags);
            lane_mask[slot] = 1.0;
        }

        // Boundary samples, nearest to the focus ahead first.
        let region = Region::new(&s.map.drivable);
        let mut pts: Vec<(f64, [f32; 4])> = Vec::new();
        for (a, b) in region.segments() {
            let d = sub(b, a);
            let len = norm(d);
            if len <= 0.0 {
                continue;
            }
            let steps = (len / cfg.boundary_spacing).ceil() as usize;
            for k in 0..steps {
                let f = k as f64 / steps as f64;
                let p = [a[0] + f * d[0], a[1] + f * d[1]];
                if norm(p) > cfg.radius {
                    continue;
                }
                let feat =
                    [(p[0] / POS_SCALE) as f32, (p[1] / POS_SCALE) as f32, (d[1] / len) as f32, (d[0] / len) as f32];
                pts.push((norm(sub(p, BOUNDARY_FOCUS)), feat));
            }
        }
        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut boundary = vec![0f32; cfg.boundary_points * BOUNDARY_FEATURES];
        let mut boundary_mask = vec![0f32; cfg.boundary_points];
        for (slot, (_, f)) in pts.iter().take(cfg.boundary_points).enumerate() {
            boundary[slot * BOUNDARY_FEATURES..(slot + 1) * BOUNDARY_FEATURES].copy_from_slice(f);
            boundary_mask[slot] = 1.0;
        }
        Self { ego, agents, agent_mask, lanes, lane_mask, boundary, boundary_mask }
    }
}

/// The route's centreline (its lanes' centrelines joined in route order) resampled every
/// `ROUTE_SPACING` m from the point nearest the ego; past its end it goes on straight along
/// the last piece. None when the sample has no route.
pub fn route_ahead(s: &Sample) -> Option<Vec<Point>> {
    let mut line: Vec<Point> = Vec::new();
    for id in &s.map.route {
        if let Some(l) = s.map.lanes.iter().find(|l| l.id == *id) {
            for &p in &l.centerline {
                if line.last().is_none_or(|q| norm(sub(p, *q)) > 1e-6) {
                    line.push(p);
                }
            }
        }
    }
    if line.len() < 2 {
        return None;
    }
    // Arc length of the point nearest the origin.
    let (mut best, mut s0, mut acc) = (f64::INFINITY, 0.0, 0.0);
    for w in line.windows(2) {
        let d = sub(w[1], w[0]);
        let len = norm(d);
        let f = if len > 0.0 { (-(w[0][0] * d[0] + w[0][1] * d[1]) / (len * len)).clamp(0.0, 1.0) } else { 0.0 };
        let p = [w[0][0] + f * d[0], w[0][1] + f * d[1]];
        if norm(p) < best {
            (best, s0) = (norm(p), acc + f * len);
        }
        acc += len;
    }
    let seg: Vec<f64> = line.windows(2).map(|w| norm(sub(w[1], w[0]))).collect();
    let at = |mut t: f64| -> Point {
        for (k, &l) in seg.iter().enumerate() {
            if t <= l || k + 1 == seg.len() {
                let f = if l > 0.0 { t / l } else { 0.0 };
                let (a, b) = (line[k], line[k + 1]);
                return [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])];
            }
            t -= l;
        }
        line[0]
    };
    Some((0..ROUTE_POINTS).map(|k| at(s0 + k as f64 * ROUTE_SPACING)).collect())
}

/// `n` BEV semantic points of `s` at t = 0: (x / 32, y / 32) and the class (drivable, vehicle,
/// other). A quarter are drawn inside agent boxes (when there are any), the rest uniformly over
/// the window.
pub fn sem_points(s: &Sample, region: &Region, n: usize, rng: &mut Rng) -> (Vec<f32>, Vec<f32>) {
    let boxes: Vec<(Obb, bool)> = s
        .agents
        .iter()
        .filter_map(|a| a.at(T0).map(|st| (Obb::centered(st.pose, a.length, a.width), a.class == AgentClass::Vehicle)))
        .collect();
    let (wx, wy) = SEM_WINDOW;
    let mut feats = Vec::with_capacity(2 * n);
    let mut labels = Vec::with_capacity(n);
    for i in 0..n {
        let p = if i % 4 == 3 && !boxes.is_empty() {
            let (b, _) = &boxes[rng.below(boxes.len())];
            let c = b.corners();
            let (u, v) = (rng.f64(), rng.f64());
            // A point of the box: c0 + u (c1 - c0) + v (c3 - c0).
            [
                c[0][0] + u * (c[1][0] - c[0][0]) + v * (c[3][0] - c[0][0]),
                c[0][1] + u * (c[1][1] - c[0][1]) + v * (c[3][1] - c[0][1]),
            ]
        } else {
            [rng.range(wx[0], wx[1]), rng.range(wy[0], wy[1])]
        };
        let class = if boxes.iter().any(|(b, vehicle)| *vehicle && b.contains(p)) {
            SEM_VEHICLE
        } else if region.contains(p) && !boxes.iter().any(|(b, _)| b.contains(p)) {
            SEM_DRIVABLE
        } else {
            SEM_OTHER
        };
        feats.extend([(p[0] / POS_SCALE) as f32, (p[1] / POS_SCALE) as f32]);
        labels.push(class as f32);
    }
    (feats, labels)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_route_ahead_starts_at_the_nearest_point_and_runs_on_past_its_end() {
        use crate::scene::sample::{Lane, Map};
        let lane = |id, pts: Vec<Point>| Lane {
            id,
            centerline: pts,
            left_boundary: vec![],
            right_boundary: vec![],
            speed_limit: 10.0,
            successors: vec![],
            predecessors: vec![],
            left_neighbor: None,
            right_neighbor: None,
            in_intersection: false,
        };
        let mut s = crate::scene::synth::generate(1, 0);
        s.map = Map {
            lanes: vec![lane(1, vec![[-10.0, 1.0], [10.0, 1.0]]), lane(2, vec![[10.0, 1.0], [20.0, 1.0]])],
            route: vec![1, 2],
            ..Default::default()
        };
        let r = route_ahead(&s).unwrap();
        assert_eq!(r.len(), ROUTE_POINTS);
        assert!((r[0][0]).abs() < 1e-9 && (r[0][1] - 1.0).abs() < 1e-9, "{:?}", r[0]);
        assert!((r[3][0] - 3.0 * ROUTE_SPACING).abs() < 1e-9);
        let last = ROUTE_POINTS - 1;
        let far = last as f64 * ROUTE_SPACING;
        assert!(
            (r[last][0] - far).abs() < 1e-9 && (r[last][1] - 1.0).abs() < 1e-9,
            "extrapolated straight: {:?}",
            r[last]
        );
        s.map.route.clear();
        assert!(route_ahead(&s).is_none());
        assert_eq!(Observation::new(&s, &ObsConfig::default()).ego.len(), EGO_FEATURES);
    }

    #[test]
    fn resampling_and_pieces() {
        let line = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]];
        let r = resample(&line, 5);
        assert_eq!(r.len(), 5);
        assert!((r[2][0] - 10.0).abs() < 1e-12 && r[2][1].abs() < 1e-12);
        assert!((r[4][1] - 10.0).abs() < 1e-12);
        let long: Vec<Point> = (0..=60).map(|i| [i as f64, 0.0]).collect();
        let p = pieces(&long, LANE_PIECE);
        assert_eq!(p.len(), 3);
        assert_eq!(p[0].last(), p[1].first());
        assert!(p.iter().all(|q| q.windows(2).map(|w| norm(sub(w[1], w[0]))).sum::<f64>() <= LANE_PIECE + 1e-9));
    }
}
