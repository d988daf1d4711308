//! `feasibleflow ablate`: the paper's ablation as one command, or as a job array (`study`).

use std::path::PathBuf;

use super::{CliResult, ExecutorArgs, Fail, GpuArgs};
use crate::model::config::Variant;
use crate::study::{Sets, Study, Tabulation, variant_configs};

/// Run every variant with every seed and tabulate (--shard: some of the jobs, for a job array
/// whose last task, without --shard, collects; --tabulate-only: only the tables).
///
/// Writes into --out: one run directory per variant and seed (`m1-s0/` ...: the `train`
/// outputs, and the test tables: `eval.csv` per scene, `selectors.csv`, `field.csv`,
/// `ranker.csv` per source seed, `timing.csv`), `results.md` (the component table with the
/// baselines, the paired differences with 95 % intervals, the selector, field, outcome-ranker,
/// post-training and timing tables; mean ± sample standard deviation over the training seeds,
/// each the mean over the source seeds), `baselines.csv` and `pdms.png`. Each run records its
/// job's identity (`identity.toml`: the digests of the training and test sets, the variant,
/// seed, source seeds and configuration): a run found under --out is reused only when it is its
/// job's, and refused otherwise (or retrained with --force).
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub gpu: GpuArgs,
    #[command(flatten)]
    pub exec: ExecutorArgs,
    /// Training scene set (MCAP).
    #[arg(long, value_name = "FILE", required_unless_present = "tabulate_only")]
    pub train: Option<PathBuf>,
    /// Test scene set (MCAP), never used for training or choices.
    #[arg(long, value_name = "FILE", required_unless_present = "tabulate_only")]
    pub test: Option<PathBuf>,
    /// Training seeds per variant, 0 .. N-1 [default: 3; with --tabulate-only, every seed found].
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=20))]
    pub seeds: Option<u64>,
    /// Variants, in table order (a post-trained one after its source).
    #[arg(long, value_delimiter = ',', default_values_t = [Variant::M0, Variant::Static, Variant::M1, Variant::M1e, Variant::M2, Variant::M3])]
    pub variants: Vec<Variant>,
    /// Source seeds every run is tested with; the test figures are their mean.
    #[arg(long, value_delimiter = ',', default_values_t = [0u64, 1, 2])]
    pub source_seeds: Vec<u64>,
    /// Output directory: created, or an ablation folder (`ablation.toml`) to go on with.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Train and test only the jobs j with j % N = I (I counts from 0) of the study's jobs,
    /// numbered variant by variant in --variants order, then seed (m3 in its m2's job); no
    /// results.md: a last ablate without --shard collects. For job arrays.
    #[arg(long, value_name = "I/N", conflicts_with = "tabulate_only")]
    pub shard: Option<String>,
    /// Retrain the runs under --out whose identity is not their job's (or that have none).
    #[arg(long, conflicts_with = "tabulate_only")]
    pub force: bool,
    /// Print the tables of the tested runs under --out from their small outputs alone (no
    /// sets, no checkpoints); writes nothing.
    #[arg(long, conflicts_with_all = ["train", "test"])]
    pub tabulate_only: bool,
    /// Base preset of every run (tiny, demo, cpu, paper).
    #[arg(long, default_value = "cpu")]
    pub preset: String,
    /// TOML configuration over the preset (every run).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Override one setting (dotted key = TOML value) of every run, or with a variant prefix
    /// (`m1e:train.lambda.field=0.5`) of that variant's runs only; repeatable. A post-trained
    /// variant trains from its source's configuration with its own `post.*` settings.
    #[arg(long = "set", value_name = "[VARIANT:]KEY=VALUE")]
    pub sets: Vec<String>,
}

pub fn run(a: &Args) -> CliResult {
    if a.tabulate_only {
        crate::out!("{}", Tabulation::found(&a.out, &a.variants, a.seeds)?.tables()?.0);
        return Ok(());
    }
    let configs = variant_configs(&a.preset, a.config.as_deref(), &a.sets, &a.variants)?;
    let seeds = a.seeds.unwrap_or(3);
    let study = Study { out: &a.out, variants: &a.variants, seeds, configs, source_seeds: &a.source_seeds };
    let shard = a.shard.as_deref().map(str::parse).transpose().map_err(Fail)?;
    let sets = Sets::read(a.train.as_deref(), a.test.as_deref())?;
    let plan = study.prepare(&sets, shard, a.force)?;
    let nn = a.exec.engine(a.gpu.context()?)?;
    if let Some(table) = study.run(&nn, &sets, &plan, &mut |line| eprintln!("{line}"))? {
        crate::out!("{table}");
    }
    Ok(())
}
