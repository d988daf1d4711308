//! `feasibleflow train`: supervised training of the planner on a scene set.

use std::path::PathBuf;

use super::training::{events, finish, open_run};
use super::{CliResult, ExecutorArgs, GpuArgs, training_bar};
use crate::fail;
use crate::model::config::{PRESETS, Variant};
use crate::train::{self, RunDir};

/// Train the FeasibleFlow planner (supervised: field codec, joint MeanFlow, imitation ranker).
///
/// Writes into --out: config.toml (the resolved configuration), checkpoint.safetensors (weights,
/// EMA, optimizer state, action mixture; rewritten atomically after every epoch), metrics.csv
/// (losses every --set train.log_every steps, a validation PDMS on held-out training scenes
/// every epoch) and losses.png. The last `train.val_scenes` scenes of the set (at most a fifth)
/// are held out for the validation. `--resume` continues a run from its last checkpoint exactly
/// as the uninterrupted run would have gone on (on the same adapter).
///
/// Configuration: a preset (`--preset`, default cpu: minutes on a 2-core machine; `paper`:
/// the paper's sizes, for a GPU), then --config FILE (TOML, same keys as config.toml), then
/// every --set key=value (e.g. --set train.epochs=5 --set model.field=64). docs/MODEL.md lists
/// the keys.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub gpu: GpuArgs,
    #[command(flatten)]
    pub exec: ExecutorArgs,
    /// Training scene set (MCAP, from `gen` or `import`).
    #[arg(long, value_name = "FILE")]
    pub scenes: PathBuf,
    /// Run directory (created; must be new or empty unless --resume).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Base preset: tiny, demo, cpu (default) or paper.
    #[arg(long)]
    pub preset: Option<String>,
    /// TOML configuration over the preset.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Override one setting (dotted key = TOML value); repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Ablation variant: m0 (no field), static (field as a static condition), m1 (joint, the
    /// default), m2 (m1 with the outcome ranker and ARR); m1e, m2e: the same with the
    /// endpoint-aware field condition. m3/m3e come from `posttrain`.
    #[arg(long)]
    pub variant: Option<Variant>,
    /// Seed of the initialisation, the mixture and every draw.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Continue the run in --out from its last checkpoint (its config.toml is used).
    #[arg(long)]
    pub resume: bool,
    /// Stop after this epoch (for time-limited jobs: a later --resume goes on exactly as the
    /// uninterrupted run would).
    #[arg(long, value_name = "EPOCH")]
    pub stop_after: Option<u64>,
}

pub fn run(a: &Args) -> CliResult {
    if let Some(p) = &a.preset {
        if !PRESETS.contains(&p.as_str()) {
            return Err(fail!("unknown preset '{p}' ({})", PRESETS.join(", ")));
        }
    }
    let run = RunDir::new(&a.out);
    let cfg = run.train_config(a.resume, a.preset.as_deref(), a.config.as_deref(), &a.sets, a.variant, a.seed)?;
    let (samples, nn, _claim) = open_run(&a.scenes, &a.gpu, &a.exec, &run, a.resume, &cfg)?;
    let bar = training_bar("train");
    let prefix = cfg.variant.name();
    let what = |train: usize, val: usize, steps: u64| {
        format!(
            "training {prefix} on {train} scenes ({val} held out), {} epochs x {steps} steps of {}",
            cfg.train.epochs, cfg.train.batch
        )
    };
    let mut on = events(&bar, prefix, what, "steps", "");
    let summary = train::run(&nn, &samples, &cfg, &a.out, a.resume, a.stop_after, &mut on);
    bar.finish_and_clear();
    finish(&run, summary, "trained", "steps")
}
