//! `feasibleflow ablate`: the paper's ablation as one command (`train::ablate`).

use std::path::PathBuf;

use super::{CliResult, GpuArgs};
use crate::fail;
use crate::model::config::{Config, Variant};
use crate::nn::Nn;
use crate::train::ablate::Study;

/// Run every variant with every seed and tabulate.
///
/// Writes into --out: one run directory per variant and seed (`m1-s0/` ...: the `train`
/// outputs and `eval.csv`, the test scores of its plans), `results.md` (the component table and
/// the baselines; mean ± sample standard deviation over the seeds) and `pdms.png`.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub gpu: GpuArgs,
    /// Training scene set (MCAP).
    #[arg(long, value_name = "FILE")]
    pub train: PathBuf,
    /// Test scene set (MCAP), never used for training or choices.
    #[arg(long, value_name = "FILE")]
    pub test: PathBuf,
    /// Seeds per variant (0 .. N-1).
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u64).range(1..=20))]
    pub seeds: u64,
    /// Variants, in table order.
    #[arg(long, value_delimiter = ',', default_values_t = [Variant::M0, Variant::Static, Variant::M1, Variant::M2, Variant::M3])]
    pub variants: Vec<Variant>,
    /// Output directory (created; an existing one is resumed).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Base preset of every run (tiny, demo, cpu, paper).
    #[arg(long, default_value = "cpu")]
    pub preset: String,
    /// TOML configuration over the preset (every run).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Override one setting of every run (dotted key = TOML value); repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
}

pub fn run(a: &Args) -> CliResult {
    let base = Config::from_options(Some(&a.preset), a.config.as_deref(), &a.sets, None, None)?;
    if a.out.is_file() {
        return Err(fail!("--out {} is a file, not a directory", a.out.display()));
    }
    let train = crate::scene::io::read_all(&a.train).map_err(|e| fail!("{}: {e}", a.train.display()))?;
    let test = crate::scene::io::read_all(&a.test).map_err(|e| fail!("{}: {e}", a.test.display()))?;
    if train.is_empty() || test.is_empty() {
        return Err(fail!("--train and --test need scenes"));
    }
    let study = Study {
        out: &a.out,
        variants: &a.variants,
        seeds: a.seeds,
        base,
        train: &train,
        test: &test,
        test_name: &a.test,
    };
    study.check()?;
    let nn = Nn::new(a.gpu.context()?);
    let table = study.run(&nn, &mut |line| eprintln!("{line}"))?;
    print!("{table}");
    Ok(())
}
