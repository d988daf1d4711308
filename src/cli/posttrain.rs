//! `feasibleflow posttrain`: Pareto-ReinFlow post-training of an m2 run into m3.

use std::path::PathBuf;

use super::training::{events, finish, open_run};
use super::{CliResult, ExecutorArgs, GpuArgs, training_bar};
use crate::fail;
use crate::train::{RunDir, post};

/// Post-train an m2 planner with Pareto-ReinFlow (variant m3).
///
/// The source checkpoint (--model, variant m2) is the fixed behaviour policy and the frozen
/// ranker; the online copy's action MeanFlow and exploration scale learn from exact,
/// safety-first feedback on 2K exploratory plans per scene relative to the frozen ARR's pick.
/// Writes into --out what `train` writes (config.toml with variant m3, checkpoint.safetensors
/// after every epoch, metrics.csv with the objective, mean advantage, share of non-zero
/// advantages, clip fraction, reference and explored PDMS and sigma, and losses.png).
/// Use the same --scenes as the source's training: the validation scenes are held out alike.
/// Settings: `--set post.epochs=N`, `post.batch`, `post.lr`, `post.scale_lr`, `post.sigma0`,
/// `post.sources`, `post.log_every` (the rest comes from the source and cannot change).
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub gpu: GpuArgs,
    #[command(flatten)]
    pub exec: ExecutorArgs,
    /// The m2 run directory (or its checkpoint file) to post-train.
    #[arg(long, value_name = "RUN")]
    pub model: PathBuf,
    /// Training scene set (MCAP): the source run's.
    #[arg(long, value_name = "FILE")]
    pub scenes: PathBuf,
    /// Run directory for m3 (created; must be new or empty unless --resume).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Override one post-training setting (post.KEY=VALUE); repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Continue the run in --out from its last checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// Stop after this epoch (a later --resume goes on exactly as the uninterrupted run would).
    #[arg(long, value_name = "EPOCH")]
    pub stop_after: Option<u64>,
}

pub fn run(a: &Args) -> CliResult {
    let source = RunDir::checkpoint_of(&a.model);
    if !source.exists() {
        return Err(fail!(
            "{}: no planner checkpoint there (train one with `feasibleflow train --variant m2`)",
            source.display()
        ));
    }
    let src_cfg = post::read_source(&source, &a.scenes)?;
    if let Some(bad) = a.sets.iter().find(|s| !s.trim_start().starts_with("post.")) {
        return Err(fail!("--set {bad}: posttrain takes post.* settings only (the rest is the source's)"));
    }
    let cfg = post::resolve(&src_cfg, &a.sets)?;
    let run = RunDir::new(&a.out);
    run.check_not_file()?;
    if a.resume {
        run.resume_config(Some(&cfg), "this source and these options would change it")?;
    }
    if a.out.canonicalize().ok().is_some_and(|o| source.canonicalize().ok().is_some_and(|s| s.starts_with(&o))) {
        return Err(fail!("--out {} holds the source checkpoint; post-train into another directory", a.out.display()));
    }
    let (samples, nn, _claim) = open_run(&a.scenes, &a.gpu, &a.exec, &run, a.resume, &cfg)?;
    let bar = training_bar("posttrain");
    let what = |train: usize, val: usize, steps: u64| {
        format!(
            "post-training {} on {train} scenes ({val} held out), {} epochs x {steps} updates of {} scenes x {} exploratory plans",
            source.display(),
            cfg.post.epochs,
            cfg.post.batch,
            cfg.post.sources * cfg.model.modes
        )
    };
    let mut on = events(&bar, "m3", what, "updates", ", ARR selection");
    let summary = post::run(&nn, &samples, &source, &cfg, &a.out, a.resume, a.stop_after, &mut on);
    bar.finish_and_clear();
    finish(&run, summary, "post-trained", "updates")
}
