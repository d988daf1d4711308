//! The synthetic scene generator: the embedded default data set.
//!
//! Sample `i` of a set seeded `s` depends on `(s, i)` alone. Its kind comes from
//! `Rng::stream(s, i)`; its details from sub-stream `k` of that stream, where `k` is the first
//! attempt whose simulated scene passes the physical-consistency check (`assemble::check`):
//! the expert never touches an agent or leaves the drivable region, agents never overlap, and
//! vehicles stay on the drivable region. Rejected attempts are counted, never emitted.
//!
//! Layout: `path` (lines and arcs), `road` and `junction` (maps), `traffic` (IDM vehicles and the
//! simulation loop), `expert` (the ego's driver), `scenario` (the mix), `assemble` (the sample).

pub mod assemble;
pub mod expert;
pub mod junction;
pub mod path;
pub mod road;
pub mod scenario;
pub mod traffic;

pub use scenario::Kind;

use crate::scene::sample::{AGENT_FRAMES, Sample};
use crate::util::Rng;

/// The generator's name in scene-set metadata.
pub const GENERATOR: &str = "feasibleflow-synth";
/// Bumped whenever the same seed starts giving different scenes (2: agents to +5 s, signals,
/// the red-light kind, intersection areas; 3: road routes follow lane successors, issue 24).
pub const VERSION: u32 = 3;
/// Attempts per sample before the kind is given up for a plain road scene.
pub const MAX_ATTEMPTS: u64 = 64;

/// One generated sample with how it came about.
#[derive(Clone, Debug)]
pub struct Generated {
    pub sample: Sample,
    /// The kind asked for; `fallback` says when a plain straight road replaced it.
    pub kind: Kind,
    pub fallback: bool,
    /// Attempts rejected by the consistency check before this one.
    pub rejected: u64,
}

/// What generating a set drew: scenes per kind, rejected attempts and fallbacks.
#[derive(Clone, Debug, Default)]
pub struct Tally {
    kinds: std::collections::HashMap<Kind, u64>,
    pub rejected: u64,
    pub fallbacks: u64,
}

impl Tally {
    pub fn add(&mut self, g: &Generated) {
        *self.kinds.entry(g.kind).or_default() += 1;
        self.rejected += g.rejected;
        self.fallbacks += g.fallback as u64;
    }

    /// The mix as `kind=count` for every kind, in `Kind::MIX` order.
    pub fn mix(&self) -> String {
        let counts = Kind::MIX.iter().map(|(k, _)| format!("{}={}", k.name(), self.kinds.get(k).copied().unwrap_or(0)));
        counts.collect::<Vec<_>>().join(" ")
    }
}

fn attempt(kind: Kind, rng: &mut Rng, token: &str) -> Result<Sample, String> {
    let mut scene = scenario::build(kind, rng);
    let mut expert = std::mem::replace(&mut scene.expert, expert::Expert::new(expert::Style::draw(rng), None));
    let log = scene.world.simulate(&mut scene.vehicles, AGENT_FRAMES, |w, vs, t| expert.decide(w, vs, t));
    let sample = assemble::assemble(token.to_owned(), &scene, &log);
    assemble::check(&sample).map(|_| sample)
}

/// Sample `index` of the set seeded `seed`, with its kind and rejection count.
pub fn generate_with_info(seed: u64, index: u64) -> Generated {
    let mut base = Rng::stream(seed, index);
    let kind = Kind::draw(&mut base);
    let sub = base.next_u64();
    let token = format!("synth-{seed}-{index:06}");
    for k in 0..MAX_ATTEMPTS {
        if let Ok(sample) = attempt(kind, &mut Rng::stream(sub, k), &token) {
            return Generated { sample, kind, fallback: false, rejected: k };
        }
    }
    for k in MAX_ATTEMPTS.. {
        if let Ok(sample) = attempt(Kind::Straight, &mut Rng::stream(sub, k), &token) {
            return Generated { sample, kind, fallback: true, rejected: k };
        }
    }
    unreachable!("the attempt loop only ends by returning")
}

/// Sample `index` of the set seeded `seed`.
pub fn generate(seed: u64, index: u64) -> Sample {
    generate_with_info(seed, index).sample
}

/// Scenes `range` of the set seeded `seed`, generated on `threads` workers and handed to
/// `each` in index order (a queue of at most 64 ahead); stops at `each`'s first error.
pub fn generate_in_order<E: Send>(
    seed: u64,
    range: std::ops::Range<u64>,
    threads: usize,
    mut each: impl FnMut(Generated) -> Result<(), E>,
) -> Result<(), E> {
    use std::sync::atomic::{AtomicU64, Ordering};
    let next = AtomicU64::new(range.start);
    // No more workers than scenes, nor than cores (as plan and score cap theirs): a million
    // threads took a minute to start for five scenes.
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let threads = threads.clamp(1, cores.max(1)).min((range.end - range.start).max(1) as usize);
    std::thread::scope(|scope| {
        let (tx, rx) = std::sync::mpsc::sync_channel::<(u64, Generated)>(64);
        for _ in 0..threads {
            let (tx, next, end) = (tx.clone(), &next, range.end);
            scope.spawn(move || {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= end || tx.send((i, generate_with_info(seed, i))).is_err() {
                        break;
                    }
                }
            });
        }
        drop(tx);
        // Scenes arrive out of order; hand them on in index order.
        let mut pending = std::collections::BTreeMap::new();
        let mut want = range.start;
        for (i, g) in rx {
            pending.insert(i, g);
            while let Some(g) = pending.remove(&want) {
                each(g)?;
                want += 1;
            }
        }
        Ok(())
    })
}

/// The first `n` samples of the set seeded `seed`.
pub fn generate_set(seed: u64, n: usize) -> Vec<Sample> {
    (0..n as u64).map(|i| generate(seed, i)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    /// Rejections are a safety net, not the generator: most first attempts must pass.
    const MAX_REJECTION_RATE: f64 = 0.1;

    #[test]
    fn the_mix_is_varied_consistent_and_mostly_right_first_time() {
        let n = 120;
        let mut kinds: BTreeMap<&str, (u64, u64)> = BTreeMap::new();
        let mut reasons: BTreeMap<String, u64> = BTreeMap::new();
        for i in 0..n {
            let mut base = Rng::stream(3, i);
            let kind = Kind::draw(&mut base);
            let sub = base.next_u64();
            let e = kinds.entry(kind.name()).or_default();
            e.0 += 1;
            if let Err(r) = attempt(kind, &mut Rng::stream(sub, 0), "t") {
                e.1 += 1;
                let key: String = r.split(':').nth(1).unwrap_or(&r).chars().filter(|c| !c.is_ascii_digit()).collect();
                *reasons.entry(format!("{}:{key}", kind.name())).or_default() += 1;
            }
        }
        eprintln!("kinds (count, first-attempt rejections): {kinds:?}");
        eprintln!("reasons: {reasons:?}");
        let rejected: u64 = kinds.values().map(|v| v.1).sum();
        assert!((rejected as f64) < MAX_REJECTION_RATE * n as f64, "{rejected} of {n} rejected");
        assert_eq!(kinds.len(), Kind::MIX.len(), "every kind appears in {n} scenes");
    }
}
#[cfg(test)]
mod signal_tests {
    use super::*;
    use crate::scene::sample::{AGENT_FRAMES, NUM_FRAMES, SignalState, T0};

    #[test]
    fn red_light_scenes_start_red_for_the_ego_and_junctions_carry_signals_and_areas() {
        let (mut red, mut junctions) = (0, 0);
        for i in 0..300 {
            let g = generate_with_info(5, i);
            let s = &g.sample;
            assert!(s.agents.iter().all(|a| a.states.len() == AGENT_FRAMES) && s.ego.len() == NUM_FRAMES);
            let turn_kinds = [Kind::JunctionLeft, Kind::JunctionStraight, Kind::JunctionRight, Kind::RedLight];
            if g.fallback || !turn_kinds.contains(&g.kind) {
                assert!(s.signals.is_empty() && s.map.intersections.is_empty(), "{}", s.token);
                continue;
            }
            junctions += 1;
            assert_eq!(s.map.intersections.len(), 1, "{}", s.token);
            let connector = s.map.route.iter().copied().find(|id| s.signal(*id).is_some()).expect("route connector");
            let light = s.signal(connector).unwrap();
            if g.kind == Kind::RedLight {
                red += 1;
                assert_eq!(light.at(T0), SignalState::Red, "{}", s.token);
            } else {
                assert!(light.states.iter().all(|&x| x == SignalState::Green), "{}: {:?}", s.token, light.states);
            }
        }
        assert!(red > 5 && junctions > 50, "{red} red-light scenes of {junctions} junctions");
    }
}

#[cfg(test)]
mod log_tests {
    use super::*;
    use crate::scene::sample::{AgentClass, T0};

    /// Logged speed against pose displacement over one 0.1 s frame: the chord of a curved
    /// path and the explicit step along a lateral move differ from the arc by millimetres.
    const SPEED_TOL: f64 = 0.05;
    /// Agents' IDM acceleration may jump between the two 20 Hz steps of a frame (a leader
    /// appears); the frame-average speed then differs from distance / time by up to dt·Δa/4.
    const AGENT_SPEED_TOL: f64 = SPEED_TOL + traffic::DT * (traffic::MAX_BRAKE + traffic::Idm::AGENT.a_max) / 4.0;
    /// Logged accelerations are micrometre-rounded speed differences: 1e-6 m/s over 0.2 s.
    const COMFORT_TOL: f64 = 1e-3;
    /// Heading against the direction of motion, when moving faster than 1 m/s (rad).
    const HEADING_TOL: f64 = 0.02;

    fn wrap(a: f64) -> f64 {
        (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
    }

    /// True when no two non-adjacent edges of the closed ring meet.
    fn simple(r: &[crate::scene::sample::Point]) -> bool {
        let n = r.len();
        let cross =
            |o: [f64; 2], a: [f64; 2], b: [f64; 2]| (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
        (0..n).all(|i| {
            let (a, b) = (r[i], r[(i + 1) % n]);
            (i + 2..n).filter(|&j| (j + 1) % n != i).all(|j| {
                let (c, d) = (r[j], r[(j + 1) % n]);
                let straddle = |p: f64, q: f64| (p > 0.0 && q < 0.0) || (p < 0.0 && q > 0.0);
                !(straddle(cross(a, b, c), cross(a, b, d)) && straddle(cross(c, d, a), cross(c, d, b)))
            })
        })
    }

    /// Lane successors only, as NAVSIM's lane-graph search builds a route (a lane change drives
    /// into the route lane's neighbour, in the same roadblock).
    fn routes_follow_successors(s: &Sample) -> bool {
        let ids: std::collections::BTreeMap<u64, &crate::scene::sample::Lane> =
            s.map.lanes.iter().map(|l| (l.id, l)).collect();
        s.map.route.windows(2).all(|r| ids[&r[0]].successors.contains(&r[1]))
    }

    #[test]
    fn every_route_follows_lane_successors() {
        // 300 scenes hold some 30 lane changes, most of them across a section's end.
        for i in 0..300 {
            let s = generate(5, i);
            assert!(routes_follow_successors(&s), "{}: route {:?}", s.token, s.map.route);
        }
    }

    #[test]
    fn logs_are_consistent_with_their_poses_and_maps_with_their_routes() {
        assert!(!simple(&[[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]]), "a bow tie crosses itself");
        assert!(simple(&[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]));
        for i in 0..37 {
            let s = generate(2, i);
            assert_eq!(s.ego[T0].pose, crate::scene::sample::Pose::default(), "{}", s.token);
            for w in s.ego.windows(2) {
                let (a, b) = (w[0], w[1]);
                let dist = (b.pose.x - a.pose.x).hypot(b.pose.y - a.pose.y);
                let v = 0.5 * (a.speed + b.speed);
                assert!((dist * 10.0 - v).abs() < SPEED_TOL, "{}: moved {dist} at {v} m/s", s.token);
                if v > 1.0 {
                    let dir = (b.pose.y - a.pose.y).atan2(b.pose.x - a.pose.x);
                    let mid = a.pose.heading + 0.5 * wrap(b.pose.heading - a.pose.heading);
                    assert!(wrap(dir - mid).abs() < HEADING_TOL, "{}: heading {mid} moving {dir}", s.token);
                }
            }
            // Comfort: the expert's own bounds hold on the logged (differenced) signals too.
            assert!(s.ego.iter().all(|e| e.acceleration >= -expert::MAX_DECEL - COMFORT_TOL), "{}", s.token);
            for w in s.ego.windows(2) {
                let jerk = (w[1].acceleration - w[0].acceleration) * 10.0;
                assert!(jerk.abs() <= expert::MAX_JERK + COMFORT_TOL, "{}: jerk {jerk}", s.token);
            }
            for a in s.agents.iter().filter(|a| a.class != AgentClass::StaticObject) {
                for w in a.states.windows(2).filter(|w| w[0].present && w[1].present) {
                    let dist = (w[1].pose.x - w[0].pose.x).hypot(w[1].pose.y - w[0].pose.y);
                    let v = 0.5 * (w[0].vx.hypot(w[0].vy) + w[1].vx.hypot(w[1].vy));
                    assert!((dist * 10.0 - v).abs() < AGENT_SPEED_TOL, "{} agent {}: {dist} at {v}", s.token, a.id);
                }
            }
            for p in &s.map.drivable {
                assert!(simple(&p.exterior), "{}: the drivable ring crosses itself", s.token);
            }
            let ids: std::collections::BTreeMap<u64, &crate::scene::sample::Lane> =
                s.map.lanes.iter().map(|l| (l.id, l)).collect();
            assert!(!s.map.route.is_empty());
            assert!(routes_follow_successors(&s), "{}: a route lane is not its predecessor's successor", s.token);
            let turning = s.command != crate::scene::sample::DrivingCommand::Straight;
            if turning {
                assert!(s.map.route.iter().any(|r| ids[r].in_intersection), "{}: a turn crosses a junction", s.token);
            }
            assert!((1..=30).contains(&s.agents.len()), "{}: {} agents", s.token, s.agents.len());
        }
    }
}
