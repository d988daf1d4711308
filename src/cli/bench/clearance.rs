//! `bench clearance`: GPU and single-thread CPU reference on one batch of scenes and queries,
//! measured in the same run, with their agreement.

use std::path::PathBuf;

use crate::cli::{CliResult, GpuArgs};
use crate::feasibility::bench::{CLASS_MARGIN, measure};
use crate::scene::{Sample, SceneReader};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scene set to measure on.
    #[arg(long, value_name = "SET.mcap")]
    pub scenes: PathBuf,
    /// Use at most this many scenes of the set.
    #[arg(long, default_value_t = 200)]
    pub num_scenes: usize,
    /// Queries in all, spread evenly over scenes and steps.
    #[arg(long, default_value_t = 1_000_000)]
    pub queries: usize,
    /// Also time the CPU reference on at most this many of the queries (it is slow).
    #[arg(long, default_value_t = 1_000_000)]
    pub cpu_queries: usize,
    /// Seed of the random queries.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[command(flatten)]
    pub gpu: GpuArgs,
}

pub fn run(args: &Args) -> CliResult {
    let samples: Vec<Sample> = SceneReader::open(&args.scenes)?.take(args.num_scenes).collect::<Result<_, _>>()?;
    if samples.is_empty() {
        return Err(crate::fail!("{}: the set has no scenes", args.scenes.display()));
    }
    let ctx = args.gpu.context()?;
    let line = measure(&ctx, &samples, args.queries, args.cpu_queries, args.seed)?;
    crate::outln!("{line}");
    let (mismatches, max_diff) = (&line["class_mismatches"], &line["max_abs_diff_m"]);
    if mismatches.as_u64() != Some(0) || max_diff.as_f64().is_none_or(|d| d > CLASS_MARGIN as f64) {
        return Err(crate::fail!("GPU and CPU disagree: {mismatches} class mismatches, max |diff| {max_diff} m"));
    }
    Ok(())
}
