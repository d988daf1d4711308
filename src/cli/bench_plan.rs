//! `bench plan`: scenes/s of one-step K-candidate planning with selection, and the training
//! step time of every variant, on the embedded default (generated scenes, no files) or a set.

use std::path::PathBuf;
use std::time::Instant;

use super::{CliResult, GpuArgs};
use crate::fail;
use crate::model::Model;
use crate::model::config::Variant;
use crate::model::obs::Observation;
use crate::model::plan::{OutcomePredictor, PlanOptions, Planning};
use crate::nn::Nn;
use crate::train;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub gpu: GpuArgs,
    /// Scene set; default: `--scenes-generated` synthetic scenes of seed 1.
    #[arg(long, value_name = "FILE")]
    pub scenes: Option<PathBuf>,
    /// Synthetic scenes to generate when no --scenes is given.
    #[arg(long, default_value_t = 256)]
    pub scenes_generated: usize,
    /// Preset of the networks timed (tiny, demo, cpu, paper).
    #[arg(long, default_value = "cpu")]
    pub preset: String,
    /// Scenes per planning batch.
    #[arg(long, default_value_t = 64)]
    pub batch: usize,
    /// Timed repetitions (medians are reported).
    #[arg(long, default_value_t = 10)]
    pub reps: usize,
    /// Variants whose training step is timed (m3: one post-training update, with its
    /// exploration, references and exact scoring; m2 and m3 plan with ARR).
    #[arg(long, value_delimiter = ',', default_values_t = [Variant::M0, Variant::Static, Variant::M1, Variant::M2, Variant::M3])]
    pub variants: Vec<Variant>,
}

pub fn run(a: &Args) -> CliResult {
    if a.batch == 0 || a.reps == 0 || a.scenes_generated == 0 {
        return Err(fail!("--batch, --reps and --scenes-generated must be positive"));
    }
    let samples = match &a.scenes {
        Some(p) => crate::scene::io::read_all(p).map_err(|e| fail!("{}: {e}", p.display()))?,
        None => crate::scene::synth::generate_set(1, a.scenes_generated),
    };
    let nn = Nn::new(a.gpu.context()?);
    let adapter = nn.ctx.adapter.name.replace('"', "'");
    for &variant in &a.variants {
        let mut cfg = crate::model::Config::preset(&a.preset)?;
        // m3 has m2's networks; its training is the post-training update.
        cfg.variant = if variant == Variant::M3 { Variant::M2 } else { variant };
        let (step, dispatches) = if variant == Variant::M3 {
            (train::post::time_updates(&nn, &samples, &cfg, a.reps)?, None)
        } else {
            let (s, (fwd, bwd)) = train::time_steps(&nn, &samples, &cfg, a.reps)?;
            (s, Some(fwd + bwd))
        };
        // Planning throughput with the same (untrained) networks: the cost does not depend on
        // the weights.
        let (norm, gmm) = train::data::fit_source(&samples, &cfg)?;
        let model = Model::new(&nn, &cfg, gmm, norm)?;
        let rows = a.batch.min(samples.len());
        let planning = Planning::new(&nn, &model, rows)?;
        let arr = OutcomePredictor::new(&nn, &model, rows)?;
        let obs: Vec<Observation> = samples.iter().map(|s| Observation::new(s, &cfg.obs)).collect();
        let scenes: Vec<(&Observation, u64)> = obs.iter().take(rows).zip(0u64..).collect();
        let mut times = Vec::new();
        // One warm-up round (pipelines, buffers), then the timed ones.
        for rep in 0..=a.reps {
            let t = Instant::now();
            let c = planning.run(&nn, &model, &scenes, PlanOptions::default())?;
            let picked: usize = match &arr {
                Some(p) => p.select(&nn, &model, &c)?.iter().map(|a| a.choice).sum(),
                None => c.iter().map(|c| c.imitation_choice()).sum(),
            };
            std::hint::black_box(picked);
            if rep > 0 {
                times.push(t.elapsed().as_secs_f64());
            }
        }
        times.sort_by(f64::total_cmp);
        let plan = times[times.len() / 2];
        let train = match dispatches {
            Some(d) => format!(
                "\"train_batch\":{},\"train_step_ms\":{:.2},\"train_dispatches\":{d}",
                cfg.train.batch,
                step * 1e3
            ),
            None => format!("\"post_batch\":{},\"post_update_ms\":{:.2}", cfg.post.batch, step * 1e3),
        };
        println!(
            "{{\"bench\":\"plan\",\"adapter\":\"{adapter}\",\"preset\":\"{}\",\"variant\":\"{}\",{train},\
             \"plan_batch\":{rows},\"modes\":{},\"selection\":\"{}\",\"plan_scenes_per_s\":{:.1}}}",
            a.preset,
            variant.name(),
            cfg.model.modes,
            if arr.is_some() { "arr" } else { "imitation" },
            rows as f64 / plan
        );
    }
    Ok(())
}
