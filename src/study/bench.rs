//! `bench plan`'s figures for one variant: its training step (or, post-trained, one update)
//! and one-step K-candidate planning throughput with its selection, as one JSON line.

use super::error::StudyError;
use crate::model::config::{Config, Variant};
use crate::model::obs::Observation;
use crate::model::select::{SelectOptions, Selection, Selector};
use crate::nn::Nn;
use crate::scene::Sample;
use crate::train::post::time_updates;
use crate::train::supervised::{fresh_model, time_steps};

/// Times `variant` of `preset` (with the `sets` overrides) on `samples`: the median of `reps`
/// training steps (m3: post-training updates) and of `reps` planning batches of `batch` scenes.
pub fn plan_line(
    nn: &Nn,
    samples: &[Sample],
    preset: &str,
    sets: &[String],
    variant: Variant,
    batch: usize,
    reps: usize,
) -> Result<String, StudyError> {
    let adapter = nn.ctx.adapter.name.replace('"', "'");
    let executor = match nn.executor {
        crate::nn::Executor::Wgpu => format!("\"executor\":\"wgpu\",\"adapter\":\"{adapter}\""),
        crate::nn::Executor::Native => {
            format!("\"executor\":\"cpu\",\"cpu\":\"{}\"", crate::nn::executor::cpu_summary().replace('"', "'"))
        }
    };
    let mut cfg = Config::resolve(Some(preset), None, sets)?;
    // m3 has m2's networks; its training is the post-training update.
    cfg.variant = variant.post_source().unwrap_or(variant);
    let (step, dispatches) = if variant.post_trained() {
        (time_updates(nn, samples, &cfg, reps)?, None)
    } else {
        let (s, (fwd, bwd)) = time_steps(nn, samples, &cfg, reps)?;
        (s, Some(fwd + bwd))
    };
    // Planning throughput with the same (untrained) networks: the cost does not depend on the
    // weights.
    let model = fresh_model(nn, samples, &cfg)?;
    let rows = batch.min(samples.len());
    let selection = Selection::new(nn, &model, SelectOptions::of(cfg.variant, 0, rows))?;
    let obs: Vec<Observation> = samples.iter().take(rows).map(|s| Observation::new(s, &cfg.obs)).collect();
    crate::nn::tape::native::take_profile();
    let (before, t) = (crate::nn::tape::exec::run_seconds(), std::time::Instant::now());
    let plan = selection.time(nn, &model, &obs, reps)?;
    for (op, s) in crate::nn::tape::native::take_profile().iter().take(12) {
        eprintln!("plan profile {} {op}: {:.2} ms per batch", variant.name(), s * 1e3 / (reps + 1) as f64);
    }
    // The share of the timed planning spent in the networks' runs (on the GPU: submits only).
    let net_share = (crate::nn::tape::exec::run_seconds() - before) / t.elapsed().as_secs_f64();
    let train = match dispatches {
        Some(d) => {
            format!("\"train_batch\":{},\"train_step_ms\":{:.2},\"train_dispatches\":{d}", cfg.train.batch, step * 1e3)
        }
        None => format!("\"post_batch\":{},\"post_update_ms\":{:.2}", cfg.post.batch, step * 1e3),
    };
    Ok(format!(
        "{{\"bench\":\"plan\",{executor},\"preset\":\"{preset}\",\"variant\":\"{}\",{train},\
         \"plan_batch\":{rows},\"modes\":{},\"selection\":\"{}\",\"plan_scenes_per_s\":{:.1},\"plan_network_share\":{net_share:.3}}}",
        variant.name(),
        cfg.model.modes,
        if selection.opts.selector == Selector::Arr { "arr" } else { "imitation" },
        rows as f64 / plan
    ))
}
