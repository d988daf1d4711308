//! `bench score`'s measurement: PDM-Closed builds per second, then plans scored per second
//! against the already-built references (the figure the training loop sees), for the PDMS or
//! the EPDMS, on a built-in set of straight roads with traffic or the caller's scenes.

use std::time::Instant;

use super::epdms::score_plan_epdms;
use super::fixtures::{LANE_WIDTH, add_car_ahead, add_track, plan_from, straight_road};
use super::pdm_closed::{Metric, Reference, build_with};
use super::scene::{EvalScene, SceneError};
use super::score_plan;
use crate::scene::sample::{AgentClass, PLAN_STEPS, Pose, Sample};
use crate::util::Rng;

/// `n` straight roads with 12 cars and a static object each, seeded by (seed, scene).
pub fn builtin_scenes(n: usize, seed: u64) -> Vec<Sample> {
    (0..n)
        .map(|i| {
            let mut rng = Rng::stream(seed, i as u64);
            let v = rng.range(5.0, 15.0);
            let mut s = straight_road(v, 15.0);
            s.token = format!("bench-{i:03}");
            for _ in 0..12 {
                let lane = if rng.chance(0.5) { 0.0 } else { LANE_WIDTH };
                add_car_ahead(&mut s, rng.range(-40.0, 80.0), lane, rng.range(0.0, 15.0));
            }
            add_track(&mut s, AgentClass::StaticObject, Pose::new(rng.range(40.0, 120.0), -1.0, 0.0), 0.0, 0.6, 0.6);
            s
        })
        .collect()
}

/// A plausible plan around constant velocity: random acceleration, curvature and drift.
fn random_plan(rng: &mut Rng, speed: f64) -> [Pose; PLAN_STEPS] {
    let (a, k, y) = (rng.range(-3.0, 2.0), rng.range(-0.02, 0.02), rng.range(-0.3, 0.3));
    plan_from(|t| {
        let d = (speed * t + 0.5 * a * t * t).max(0.0);
        Pose::new(d, y * t + 0.5 * k * d * d, k * d)
    })
}

/// One JSON object: scene preparation, PDM-Closed builds and plans scored per second on
/// `threads` workers, `plans` random plans round-robin over `samples`.
pub fn measure(
    samples: &[Sample],
    plans: usize,
    threads: usize,
    seed: u64,
    metric: Metric,
) -> Result<serde_json::Value, SceneError> {
    let t0 = Instant::now();
    let scenes: Vec<EvalScene> = samples.iter().map(EvalScene::new).collect::<Result<_, _>>()?;
    let scene_s = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let refs: Vec<Reference> = parallel(&scenes, threads, |_, s| build_with(s, metric));
    let build_s = t1.elapsed().as_secs_f64();
    // Plans drawn before timing; scored round-robin over the scenes.
    let mut rng = Rng::new(seed);
    let plans: Vec<(usize, [Pose; PLAN_STEPS])> = (0..plans)
        .map(|i| {
            let j = i % scenes.len();
            (j, random_plan(&mut rng, scenes[j].init.speed))
        })
        .collect();
    let t2 = Instant::now();
    let scores = parallel(&plans, threads, |_, (j, plan)| match &refs[*j].epdms {
        None => score_plan(&scenes[*j], &refs[*j], plan).pdms,
        Some(r) => score_plan_epdms(&scenes[*j], r, plan).epdms,
    });
    let score_s = t2.elapsed().as_secs_f64();
    let mean_score = scores.iter().sum::<f64>() / scores.len().max(1) as f64;
    Ok(serde_json::json!({
        "bench": "score",
        "scenes": scenes.len(),
        "plans": plans.len(),
        "threads": threads,
        "plans_per_s": plans.len() as f64 / score_s,
        "pdm_closed_builds_per_s": scenes.len() as f64 / build_s,
        "scene_prep_per_s": scenes.len() as f64 / scene_s,
        "metric": format!("{metric:?}").to_lowercase(),
        "mean_score": mean_score,
    }))
}

fn parallel<T: Sync, R: Send>(items: &[T], threads: usize, f: impl Fn(usize, &T) -> R + Sync) -> Vec<R> {
    let chunk = items.len().div_ceil(threads.max(1)).max(1);
    std::thread::scope(|scope| {
        let f = &f;
        let handles: Vec<_> = items
            .chunks(chunk)
            .enumerate()
            .map(|(c, part)| {
                scope.spawn(move || part.iter().enumerate().map(|(i, x)| f(c * chunk + i, x)).collect::<Vec<_>>())
            })
            .collect();
        handles.into_iter().flat_map(|h| h.join().expect("bench worker panicked")).collect()
    })
}
