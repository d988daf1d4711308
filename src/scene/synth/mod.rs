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

use crate::scene::model::Sample;
use crate::util::Rng;

/// The generator's name in scene-set metadata.
pub const GENERATOR: &str = "feasibleflow-synth";
/// Bumped whenever the same seed starts giving different scenes.
pub const VERSION: u32 = 1;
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

fn attempt(kind: Kind, rng: &mut Rng, token: &str) -> Result<Sample, String> {
    let mut scene = scenario::build(kind, rng);
    let mut expert = std::mem::replace(&mut scene.expert, expert::Expert::new(expert::Style::draw(rng), None));
    let log = scene.world.simulate(&mut scene.vehicles, |w, vs, t| expert.decide(w, vs, t));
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

/// The first `n` samples of the set seeded `seed`.
pub fn generate_set(seed: u64, n: usize) -> Vec<Sample> {
    (0..n as u64).map(|i| generate(seed, i)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    /// Rejections are a safety net, not the generator: most first attempts must pass.
    const MAX_REJECTION_RATE: f64 = 0.5;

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
mod debug_tests {
    use super::*;
    #[test]
    fn debug_stats() {
        let mut by: std::collections::BTreeMap<&str, Vec<(f64, f64, f64, usize, f64)>> = Default::default();
        for i in 0..300 {
            let g = generate_with_info(17, i);
            let s = &g.sample;
            let last = s.ego[60].pose;
            let dist: f64 =
                s.ego.windows(2).map(|w| (w[1].pose.x - w[0].pose.x).hypot(w[1].pose.y - w[0].pose.y)).sum();
            let maxacc = s.ego.iter().map(|e| e.acceleration.abs()).fold(0.0, f64::max);
            by.entry(g.kind.name()).or_default().push((dist, last.y, last.heading, s.agents.len(), maxacc));
        }
        for (k, v) in &by {
            let n = v.len() as f64;
            let m = |f: &dyn Fn(&(f64, f64, f64, usize, f64)) -> f64| v.iter().map(f).sum::<f64>() / n;
            eprintln!(
                "{k:18} n {:3} dist {:5.1} |y4| {:4.2} |h4| {:4.2} agents {:4.1} min agents {} max|a| {:4.2} stopped {}",
                v.len(),
                m(&|x| x.0),
                m(&|x| x.1.abs()),
                m(&|x| x.2.abs()),
                m(&|x| x.3 as f64),
                v.iter().map(|x| x.3).min().unwrap(),
                m(&|x| x.4),
                v.iter().filter(|x| x.0 < 1.0).count()
            );
        }
    }
}
