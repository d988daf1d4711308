//! `bench score`: PDM-Closed builds per second, then plans scored per second against the
//! already-built references (the figure the training loop sees), for the PDMS or the EPDMS.

use std::path::PathBuf;

use crate::cli::CliResult;
use crate::eval::bench::{builtin_scenes, measure};
use crate::fail;
use crate::scene::io::SceneReader;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scenes to score on (the first `--max-scenes`); default: a built-in two-lane road with traffic.
    #[arg(long, value_name = "SET.mcap")]
    pub scenes: Option<PathBuf>,
    /// Scenes to use: the first N of --scenes, or N built-in ones.
    #[arg(long, value_name = "N", default_value_t = 64)]
    pub max_scenes: usize,
    /// Plans to score in total, spread over the scenes.
    #[arg(long, default_value_t = 20_000)]
    pub plans: usize,
    #[command(flatten)]
    pub threads: crate::cli::ThreadsArgs,
    /// Seed of the built-in scenes and of the random plans.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The score the plans get (the EPDMS builds v2's reference too).
    #[arg(long, value_enum, default_value_t = crate::eval::Metric::Pdms)]
    pub metric: crate::eval::Metric,
}

/// The built-in bench scenes: traffic ahead and beside at assorted gaps and speeds.
pub fn run(args: &Args) -> CliResult {
    let samples = match &args.scenes {
        Some(p) => SceneReader::open(p)?.take(args.max_scenes).collect::<Result<Vec<_>, _>>()?,
        None => builtin_scenes(args.max_scenes, args.seed),
    };
    if samples.is_empty() {
        return Err(fail!("bench score: no scenes"));
    }
    let line = measure(&samples, args.plans, args.threads.count(), args.seed, args.metric)?;
    crate::outln!("{line}");
    Ok(())
}
