//! `feasibleflow ablate`: the paper's ablation as one command (`train::ablate`).

use std::path::PathBuf;

use super::{CliResult, ExecutorArgs, GpuArgs};
use crate::fail;
use crate::model::config::Variant;
use crate::train::ablate::{Study, variant_configs};

/// Run every variant with every seed and tabulate.
///
/// Writes into --out: one run directory per variant and seed (`m1-s0/` ...: the `train`
/// outputs, and the test tables: `eval.csv` per scene, `selectors.csv`, `field.csv`,
/// `ranker.csv` per source seed, `timing.csv`), `results.md` (the component table with the
/// baselines, the paired differences with 95 % intervals, the selector, field, outcome-ranker,
/// post-training and timing tables; mean ± sample standard deviation over the training seeds,
/// each the mean over the source seeds) and `pdms.png`.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub gpu: GpuArgs,
    #[command(flatten)]
    pub exec: ExecutorArgs,
    /// Training scene set (MCAP).
    #[arg(long, value_name = "FILE")]
    pub train: PathBuf,
    /// Test scene set (MCAP), never used for training or choices.
    #[arg(long, value_name = "FILE")]
    pub test: PathBuf,
    /// Seeds per variant (0 .. N-1).
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u64).range(1..=20))]
    pub seeds: u64,
    /// Variants, in table order (a post-trained one after its source).
    #[arg(long, value_delimiter = ',', default_values_t = [Variant::M0, Variant::Static, Variant::M1, Variant::M1e, Variant::M2, Variant::M3])]
    pub variants: Vec<Variant>,
    /// Source seeds every run is tested with; the test figures are their mean.
    #[arg(long, value_delimiter = ',', default_values_t = [0u64, 1, 2])]
    pub source_seeds: Vec<u64>,
    /// Output directory (created; an existing one is resumed).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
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
    if a.source_seeds.is_empty() {
        return Err(fail!("--source-seeds needs at least one seed"));
    }
    let configs = variant_configs(&a.preset, a.config.as_deref(), &a.sets, &a.variants)?;
    if a.out.is_file() {
        return Err(fail!("--out {} is a file, not a directory", a.out.display()));
    }
    if crate::util::output::same_file(&a.train, &a.test) {
        return Err(fail!(
            "--train {} and --test {} are the same set: the test set must be held out from training",
            a.train.display(),
            a.test.display()
        ));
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
        configs,
        source_seeds: &a.source_seeds,
        train: &train,
        test: &test,
        test_name: &a.test,
    };
    study.check()?;
    let nn = a.exec.engine(a.gpu.context()?)?;
    let table = study.run(&nn, &mut |line| eprintln!("{line}"))?;
    crate::out!("{table}");
    Ok(())
}
