//! `bench plan`: scenes/s of one-step K-candidate planning with selection, and the training
//! step time of every variant, on the embedded default (generated scenes, no files) or a set.

use std::path::PathBuf;

use crate::cli::{CliResult, GpuArgs};
use crate::fail;
use crate::model::config::Variant;
use crate::nn::{Executor, Nn};
use crate::study;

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
    /// Executors to time, one after the other on the same scenes: wgpu (the adapter's kernels)
    /// and cpu (the native executor).
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = [Executor::Wgpu, Executor::Native])]
    pub executors: Vec<Executor>,
}

pub fn run(a: &Args) -> CliResult {
    if a.batch == 0 || a.reps == 0 || a.scenes_generated == 0 {
        return Err(fail!("--batch, --reps and --scenes-generated must be positive"));
    }
    let samples = match &a.scenes {
        Some(p) => crate::scene::io::read_all(p).map_err(|e| fail!("{}: {e}", p.display()))?,
        None => crate::scene::synth::generate_set(1, a.scenes_generated),
    };
    for &e in &a.executors {
        let nn = Nn::with_executor(a.gpu.context()?, e);
        for &variant in &a.variants {
            crate::outln!("{}", study::bench::plan_line(&nn, &samples, &a.preset, &a.sets, variant, a.batch, a.reps)?);
        }
    }
    Ok(())
}
