//! `feasibleflow score`: the PDM score (NAVSIM v1) of a planner's plans on a scene set.
//! Prints the summary table (×100, mean over scenes); `--out` gets one row per scene.

use std::collections::BTreeMap;
use std::path::PathBuf;

use super::CliResult;
use crate::eval::batch::{PlanSource, plan_of, score_samples};
use crate::eval::csv::{CsvPlan, check_scenes_known, read_trajectories, write_scores};
use crate::eval::score::PlanScore;
use crate::fail;
use crate::scene::io::SceneReader;
use crate::util::AtomicFile;

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Planner {
    /// The logged ego future.
    Log,
    /// Straight on at the logged speed.
    ConstantVelocity,
    /// The PDM-Closed reference planner.
    PdmClosed,
}

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scene set (MCAP).
    #[arg(long, value_name = "SET.mcap")]
    pub scenes: PathBuf,
    /// Plans to score: CSV with header `scene,step,x,y,heading` (scene = 0-based index in the
    /// set, as for `label`), steps 1..8 for every scene, rear-axle poses in the ego frame.
    #[arg(long, value_name = "T.csv", required_unless_present = "planner", conflicts_with = "planner")]
    pub trajectories: Option<PathBuf>,
    /// A built-in planner instead of a CSV.
    #[arg(long, value_enum)]
    pub planner: Option<Planner>,
    /// Per-scene scores (CSV), written whole or not at all.
    #[arg(long, value_name = "SCORES.csv")]
    pub out: Option<PathBuf>,
    /// Worker threads (0: all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
}

/// Scenes decoded and scored per batch: bounds memory on large sets.
const BATCH: usize = 256;

pub fn run(args: &Args) -> CliResult {
    let plans: Option<(String, BTreeMap<u32, CsvPlan>)> = match &args.trajectories {
        Some(p) => Some((p.display().to_string(), read_trajectories(p)?)),
        None => None,
    };
    let source = match args.planner {
        Some(Planner::Log) => Some(PlanSource::Log),
        Some(Planner::ConstantVelocity) => Some(PlanSource::ConstantVelocity),
        Some(Planner::PdmClosed) => Some(PlanSource::PdmClosed),
        None => None,
    };
    let mut reader = SceneReader::open(&args.scenes)?.peekable();
    let pb = super::progress(0, "score");
    let mut tokens: Vec<String> = Vec::new();
    let mut scores: Vec<PlanScore> = Vec::new();
    while reader.peek().is_some() {
        let first = tokens.len();
        let batch: Vec<_> = reader.by_ref().take(BATCH).collect::<Result<_, _>>()?;
        if let Some((name, plans)) = &plans {
            if let Some(k) = (first..first + batch.len()).find(|k| !plans.contains_key(&(*k as u32))) {
                return Err(fail!(
                    "{name}: no plan for scene {k} ('{}') of {}",
                    batch[k - first].token,
                    args.scenes.display()
                ));
            }
        }
        // Plans are looked up by set index; `score_samples` hands back the sample it scores.
        let index_of: std::collections::HashMap<&str, u32> =
            batch.iter().enumerate().map(|(i, s)| (s.token.as_str(), (first + i) as u32)).collect();
        let scored = score_samples(&batch, args.threads, |sample, scene, reference| match (&plans, source) {
            (Some((_, plans)), _) => plans[&index_of[sample.token.as_str()]].plan,
            (None, Some(src)) => plan_of(src, sample, scene, reference),
            (None, None) => unreachable!("clap requires --trajectories or --planner"),
        })?;
        pb.inc(batch.len() as u64);
        tokens.extend(batch.into_iter().map(|s| s.token));
        scores.extend(scored);
    }
    pb.finish_and_clear();
    if let Some((name, plans)) = &plans {
        check_scenes_known(name, plans, tokens.len())?;
    }
    if scores.is_empty() {
        return Err(fail!("{}: no scenes to score", args.scenes.display()));
    }
    let what = match (&args.trajectories, args.planner) {
        (Some(p), _) => p.display().to_string(),
        (None, Some(p)) => format!("{p:?}"),
        (None, None) => unreachable!(),
    };
    print_summary(&what, &scores);
    if let Some(out) = &args.out {
        let mut f = AtomicFile::create(out)?;
        write_scores(&mut f, tokens.iter().enumerate().zip(&scores).map(|((i, t), s)| (i, t.as_str(), s)))?;
        f.commit().map_err(|e| fail!("{}: {e}", out.display()))?;
        eprintln!("wrote {} rows to {}", scores.len(), out.display());
    }
    Ok(())
}

fn print_summary(what: &str, scores: &[PlanScore]) {
    let n = scores.len() as f64;
    let mean = |f: fn(&PlanScore) -> f64| 100.0 * scores.iter().map(f).sum::<f64>() / n;
    println!("PDM score of {what} on {} scenes (NAVSIM v1, x100)", scores.len());
    println!("| {:>5} | {:>5} | {:>5} | {:>5} | {:>5} | {:>5} |", "NC", "DAC", "TTC", "Comf.", "EP", "PDMS");
    println!("|-------|-------|-------|-------|-------|-------|");
    println!(
        "| {:>5.1} | {:>5.1} | {:>5.1} | {:>5.1} | {:>5.1} | {:>5.1} |",
        mean(|s| s.nc),
        mean(|s| s.dac),
        mean(|s| s.ttc),
        mean(|s| s.comfort),
        mean(|s| s.ep),
        mean(|s| s.pdms)
    );
}
