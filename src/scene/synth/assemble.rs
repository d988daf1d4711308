//! From a simulated scene to a `Sample`: presence flags, the map, the route, the signals, and
//! everything moved into the ego frame at t = 0. The log holds `AGENT_FRAMES` frames; the ego
//! keeps the first `NUM_FRAMES`. Also the physical-consistency check every emitted sample passes.

use super::scenario::{Layout, Scene};
use super::traffic::Logged;
use crate::geometry::polygon::ring_intersects_obb;
use crate::geometry::{Obb, Region, ego_footprint, obb_overlap};
use crate::scene::sample::*;

/// Positions are stored to the micrometre: exact JSON round trips, shorter files.
fn q(x: f64) -> f64 {
    (x * 1e6).round() / 1e6
}

fn wrap(h: f64) -> f64 {
    let h = h.rem_euclid(std::f64::consts::TAU);
    if h > std::f64::consts::PI { h - std::f64::consts::TAU } else { h }
}

/// The rigid motion taking world coordinates into the ego frame at t = 0.
struct ToEgo {
    x: f64,
    y: f64,
    c: f64,
    s: f64,
    h: f64,
}

impl ToEgo {
    fn point(&self, p: Point) -> Point {
        let (dx, dy) = (p[0] - self.x, p[1] - self.y);
        [q(self.c * dx + self.s * dy), q(-self.s * dx + self.c * dy)]
    }
    fn pose(&self, x: f64, y: f64, heading: f64) -> Pose {
        let p = self.point([x, y]);
        Pose::new(p[0], p[1], q(wrap(heading - self.h)))
    }
    fn line(&self, l: &[Point]) -> Vec<Point> {
        l.iter().map(|&p| self.point(p)).collect()
    }
    fn polygon(&self, p: &Polygon) -> Polygon {
        Polygon { exterior: self.line(&p.exterior), holes: p.holes.iter().map(|h| self.line(h)).collect() }
    }
}

pub fn assemble(token: String, scene: &Scene, log: &[Vec<Logged>]) -> Sample {
    let o = log[0][T0];
    let tf = ToEgo { x: o.x, y: o.y, c: o.heading.cos(), s: o.heading.sin(), h: o.heading };
    let (mut lanes, drivable, route, intersections) = match &scene.layout {
        Layout::Road(road) => {
            // The lane the ego drives at t = 0, through every section: a lane change stays on
            // the route's roadblocks (the target lane is the route lane's neighbour) while the
            // route itself follows lane successors, as NAVSIM's lane-graph search builds routes
            // (a route that hopped to the neighbour lane had no successor link to search).
            let ego = &scene.vehicles[0];
            let lane = road.lane_at(ego.lat.at(o.s).0, 1.0).unwrap_or(0);
            let route = road.route(|_| lane);
            (road.map_lanes(), vec![road.drivable()], route, vec![])
        }
        Layout::Junction { junction, route, .. } => {
            (junction.map_lanes(), vec![junction.drivable()], route.clone(), vec![junction.intersection()])
        }
    };
    for l in &mut lanes {
        l.speed_limit = q(l.speed_limit);
        l.centerline = tf.line(&l.centerline);
        l.left_boundary = tf.line(&l.left_boundary);
        l.right_boundary = tf.line(&l.right_boundary);
    }
    let map = Map {
        lanes,
        drivable: drivable.iter().map(|p| tf.polygon(p)).collect(),
        route,
        intersections: intersections.iter().map(|p| tf.polygon(p)).collect(),
    };
    let signals = match &scene.layout {
        Layout::Road(_) => vec![],
        Layout::Junction { junction, signals, .. } => (0..4)
            .flat_map(|a| junction.connectors_of(a).into_iter().map(move |lane| (a, lane)))
            .map(|(a, lane)| Signal {
                lane,
                states: (0..AGENT_FRAMES).map(|f| signals[a].state((f as f64 - T0 as f64) / HZ)).collect(),
            })
            .collect(),
    };
    let present = |i: usize, lg: &Logged| {
        let v = &scene.vehicles[i];
        let (lo, hi) = match &scene.layout {
            Layout::Road(road) => (1.0, road.length() - 1.0),
            Layout::Junction { .. } => (1.0, scene.world.paths[v.path].length() - 1.0),
        };
        let reach = v.front.max(v.rear);
        let s = if v.path == 1 { scene.world.paths[1].length() - lg.s } else { lg.s };
        s - reach >= lo && s + reach <= hi
    };
    let agents = scene.vehicles[1..]
        .iter()
        .zip(&log[1..])
        .enumerate()
        .map(|(i, (v, l))| Agent {
            id: v.id,
            class: v.class,
            length: q(v.length),
            width: q(v.width),
            states: l
                .iter()
                .map(|lg| {
                    let (vx, vy) = (lg.v * lg.heading.cos(), lg.v * lg.heading.sin());
                    AgentState {
                        present: present(i + 1, lg),
                        pose: tf.pose(lg.x, lg.y, lg.heading),
                        vx: q(tf.c * vx + tf.s * vy),
                        vy: q(-tf.s * vx + tf.c * vy),
                    }
                })
                .collect(),
        })
        .filter(|a| a.states.iter().any(|s| s.present))
        .collect();
    let speeds: Vec<f64> = log[0].iter().map(|l| q(l.v)).collect();
    let n = speeds.len();
    let ego = (0..NUM_FRAMES.min(n))
        .map(|k| {
            let (a, b) = (k.saturating_sub(1), (k + 1).min(n - 1));
            let lg = &log[0][k];
            let dt = (b - a) as f64 / HZ;
            // Kinematic driving: velocity along the heading, lateral acceleration = v · yaw rate.
            let yaw_rate = wrap(log[0][b].heading - log[0][a].heading) / dt;
            EgoState {
                pose: tf.pose(lg.x, lg.y, lg.heading),
                speed: speeds[k],
                acceleration: q((speeds[b] - speeds[a]) / dt),
                lateral_velocity: 0.0,
                lateral_acceleration: q(lg.v * yaw_rate),
            }
        })
        .collect();
    Sample { token, map, agents, ego, command: scene.command, signals, source: None }
}

/// Why a sample is not physically consistent, or `Ok`.
pub fn check(sample: &Sample) -> Result<(), String> {
    sample.validate().map_err(|e| e.to_string())?;
    let region = Region::new(&sample.map.drivable);
    let boxes = |f: usize| -> Vec<(u64, AgentClass, Obb)> {
        sample
            .agents
            .iter()
            .filter_map(|a| a.at(f).map(|s| (a.id, a.class, Obb::centered(s.pose, a.length, a.width))))
            .collect()
    };
    // Red connectors of the route's roadblocks the expert must not enter (NAVSIM's rule).
    let on_route = sample.map.route_roadblock_lanes();
    let red_rings: Vec<(u64, Vec<Point>)> = sample
        .signals
        .iter()
        .filter(|s| on_route.contains(&s.lane))
        .filter_map(|s| sample.map.lanes.iter().find(|l| l.id == s.lane).map(|l| (s.lane, l.ring())))
        .collect();
    for f in 0..AGENT_FRAMES {
        let fp = (f < NUM_FRAMES).then(|| ego_footprint(sample.ego[f].pose));
        if let Some(fp) = &fp {
            if let Some(c) = fp.corners().iter().find(|&&c| !region.contains(c)) {
                return Err(format!("frame {f}: ego corner ({:.2}, {:.2}) leaves the drivable region", c[0], c[1]));
            }
            for (lane, ring) in &red_rings {
                let red = sample.signal(*lane).is_some_and(|s| s.at(f) == SignalState::Red);
                if red && ring_intersects_obb(ring, fp) {
                    return Err(format!("frame {f}: ego enters connector {lane} on red"));
                }
            }
        }
        let bs = boxes(f);
        for (i, (id, class, b)) in bs.iter().enumerate() {
            if fp.as_ref().is_some_and(|fp| obb_overlap(fp, b)) {
                return Err(format!("frame {f}: ego overlaps agent {id}"));
            }
            if *class != AgentClass::Pedestrian && b.corners().iter().any(|&c| !region.contains(c)) {
                return Err(format!("frame {f}: agent {id} leaves the drivable region"));
            }
            if let Some((jd, _, _)) = bs[i + 1..].iter().find(|(_, _, o)| obb_overlap(b, o)) {
                return Err(format!("frame {f}: agents {id} and {jd} overlap"));
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::synth::generate;

    #[test]
    fn the_check_catches_collisions_and_leaving_the_road() {
        let good = generate(4, 1);
        check(&good).unwrap();
        // An agent parked on the ego's rear axle at one frame.
        let mut bad = good.clone();
        let f = frame_of_step(3);
        let a = &mut bad.agents[0];
        a.states[f] = AgentState { present: true, pose: bad.ego[f].pose, vx: 0.0, vy: 0.0 };
        assert!(check(&bad).unwrap_err().contains("overlaps"), "{:?}", check(&bad));
        // The ego 100 m to the side of the road at the last frame.
        let mut bad = good.clone();
        bad.ego[NUM_FRAMES - 1].pose.y += 100.0;
        assert!(check(&bad).unwrap_err().contains("leaves the drivable region"));
        // Two agents on top of each other, away from the ego.
        let mut bad = good.clone();
        if bad.agents.len() >= 2 {
            let s = AgentState { present: true, ..bad.agents[0].states[T0] };
            bad.agents[1].states[T0] = s;
            assert!(check(&bad).is_err());
        }
    }
}
