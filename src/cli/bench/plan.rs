//! `bench plan`: scenes/s of one-step K-candidate planning with selection, and the training
//! step time of every variant, on the embedded default (generated scenes, no files) or a set.

use std::path::PathBuf;

use crate::cli::{CliResult, GpuArgs};
use crate::fail;
use crate::model::config::Variant;
use crate::model::obs::Observation;
use crate::model::select::{SelectOptions, Selection, Selector};
use crate::nn::Nn;
use crate::train::{self, supervised::fresh_model};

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
    /// Override one setting of the preset (dotted key = TOML value, as `train --set`); repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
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
        let mut cfg = crate::model::Config::resolve(Some(&a.preset), None, &a.sets)?;
        // m3 has m2's networks; its training is the post-training update.
        cfg.variant = variant.post_source().unwrap_or(variant);
        let (step, dispatches) = if variant.post_trained() {
            (train::post::time_updates(&nn, &samples, &cfg, a.reps)?, None)
        } else {
            let (s, (fwd, bwd)) = train::time_steps(&nn, &samples, &cfg, a.reps)?;
            (s, Some(fwd + bwd))
        };
        // Planning throughput with the same (untrained) networks: the cost does not depend on
        // the weights.
        let model = fresh_model(&nn, &samples, &cfg)?;
        let rows = a.batch.min(samples.len());
        let selection = Selection::new(&nn, &model, SelectOptions::of(cfg.variant, 0, rows))?;
        let obs: Vec<Observation> = samples.iter().take(rows).map(|s| Observation::new(s, &cfg.obs)).collect();
        let plan = selection.time(&nn, &model, &obs, a.reps)?;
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
            if selection.opts.selector == Selector::Arr { "arr" } else { "imitation" },
            rows as f64 / plan
        );
    }
    Ok(())
}
