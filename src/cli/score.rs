//! `feasibleflow score`: the PDM score (NAVSIM v1.1) or the extended PDM score (NAVSIM v2) of a
//! planner's plans on a scene set. Prints the summary table (×100, mean over scenes); `--out`
//! gets one row per scene.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::PathBuf;

use super::CliResult;
use crate::eval::batch::PlanSource;
use crate::eval::csv::{CsvPlan, read_trajectories, write_epdms_scores, write_scores};
use crate::eval::pdm_closed::Metric;
use crate::eval::profile::SpeedFit;
use crate::eval::scene::EvalOptions;
use crate::eval::set::{Plans, SetScores, score_set};
use crate::eval::table::{epdms_table, pdms_table};
use crate::fail;
use crate::scene::io::SceneReader;
use crate::util::shard::{JobId, stamped_table};
use crate::util::{AtomicFile, count as count_of, output};

/// Score plans with the PDM score (NAVSIM v1.1) or NAVSIM v2's extended score: each plan is
/// tracked by an LQR controller on a kinematic bicycle from the logged start, checked for
/// at-fault collisions (NC), leaving the drivable region (DAC), time to collision (TTC), comfort
/// and ego progress (EP, against PDM-Closed's). Prints the mean table; `--out` gets one row per
/// scene.
#[derive(clap::Args, Debug)]
#[command(group(clap::ArgGroup::new("plans").required(true).args(["trajectories", "planner"])))]
pub struct Args {
    /// Scene set (MCAP).
    #[arg(long, value_name = "SET.mcap")]
    pub scenes: PathBuf,
    /// Plans to score: CSV with header `scene,step,x,y,heading` (scene = 0-based index in the
    /// set, as for `label`), steps 1..8 for every scene, rear-axle poses in the ego frame.
    #[arg(long, value_name = "T.csv")]
    pub trajectories: Option<PathBuf>,
    /// A built-in planner instead of a CSV.
    #[arg(long, value_enum)]
    pub planner: Option<PlanSource>,
    /// Per-scene scores (CSV), written whole or not at all, never over an input.
    #[arg(long, value_name = "SCORES.csv")]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub threads: super::ThreadsArgs,
    /// With --shard I/N, score the I-th of N equal slices of the scenes (rows keep set indices).
    #[command(flatten)]
    pub shard: super::ShardArgs,
    /// The score to compute.
    #[arg(long, value_enum, default_value_t = Metric::Pdms)]
    pub metric: Metric,
    /// The tracker's speed fit: NAVSIM's (the benchmark: its difference matrix penalises
    /// acceleration size) or the jerk penalty it intended.
    #[arg(long, value_enum, default_value_t = SpeedFit::Navsim)]
    pub speed_fit: SpeedFit,
}

pub fn run(args: &Args) -> CliResult {
    let shard = args.shard.get()?;
    if let Some(out) = &args.out {
        let inputs: Vec<&std::path::Path> =
            [Some(args.scenes.as_path()), args.trajectories.as_deref()].into_iter().flatten().collect();
        output::check_file(out, &inputs)?;
    }
    if args.metric == Metric::Epdms && shard.count > 1 {
        return Err(fail!(
            "--metric epdms cannot be sharded: extended comfort compares consecutive samples of a log, which a shard boundary splits"
        ));
    }
    let mut reader = SceneReader::open(&args.scenes)?;
    let count = reader.len();
    let plans: Option<(String, BTreeMap<u32, CsvPlan>)> = match &args.trajectories {
        Some(p) => Some((p.display().to_string(), read_trajectories(p, count)?)),
        None => None,
    };
    let metric = args.metric;
    let options = EvalOptions { speed_fit: args.speed_fit };
    let range = shard.range(count);
    // An empty set has nothing to score; an empty shard (more shards than scenes) is a valid
    // slice and writes its empty table, so a job array can merge it.
    if count == 0 {
        return Err(fail!("{}: no scenes to score", args.scenes.display()));
    }
    let job = match (&args.out, shard.is_whole()) {
        (Some(_), false) => {
            let mut id = JobId::new("score")
                .option("planner", format!("{:?}", args.planner))
                .option("metric", format!("{:?}", args.metric))
                .option("speed_fit", format!("{:?}", args.speed_fit))
                .input(&args.scenes)?;
            if let Some(t) = &args.trajectories {
                id = id.input(t)?;
            }
            Some(id.hex())
        }
        _ => None,
    };
    let mut file = args.out.as_ref().map(AtomicFile::create).transpose()?;
    reader.skip_samples(range.start)?;
    let pb = super::progress(range.len() as u64, "score");
    let set = args.scenes.display().to_string();
    let plans = match (&plans, args.planner) {
        (Some((name, plans)), _) => Plans::Table { name, set: &set, plans },
        (None, Some(src)) => Plans::Built(src),
        (None, None) => unreachable!("clap requires --trajectories or --planner"),
    };
    let set_scores =
        score_set((&mut reader).take(range.len()), range.start, plans, metric, options, args.threads.count(), |n| {
            pb.inc(n as u64)
        })?;
    reader.check_rest()?;
    pb.finish_and_clear();
    let what = match (&args.trajectories, args.planner) {
        (Some(p), _) => p.display().to_string(),
        (None, Some(p)) => clap::ValueEnum::to_possible_value(&p).expect("no skipped variants").get_name().to_owned(),
        (None, None) => unreachable!(),
    };
    if let Some(warning) = set_scores.off_map_warning() {
        eprintln!("{warning}");
    }
    let SetScores { tokens, scores, extended, .. } = set_scores;
    // --out first: a closed or full stdout must not cost the table.
    if let (Some(out), Some(mut f)) = (&args.out, file.take()) {
        let names = tokens.iter().enumerate().map(|(i, t)| (range.start + i, t.as_str()));
        let mut body = Vec::new();
        match metric {
            Metric::Pdms => write_scores(&mut body, names.zip(&scores).map(|((i, t), s)| (i, t, s)))?,
            Metric::Epdms => write_epdms_scores(&mut body, names.zip(&extended).map(|((i, t), s)| (i, t, s)))?,
        };
        f.write_all(&stamped_table(shard, job.as_deref(), body))
            .map_err(|e| fail!("{}: {}", out.display(), crate::util::error_chain(&e)))?;
        f.commit().map_err(|e| fail!("{}: {e}", out.display()))?;
        eprintln!("wrote {} to {}", count_of(scores.len(), "row", "rows"), out.display());
    }
    match metric {
        _ if scores.is_empty() => eprintln!("shard {shard} of {} has none", count_of(count, "scene", "scenes")),
        Metric::Pdms => crate::out!(
            "PDM score of {what} on {} (NAVSIM v1.1, x100)\n{}",
            count_of(scores.len(), "scene", "scenes"),
            pdms_table(&scores)
        ),
        Metric::Epdms => crate::out!("{}", epdms_table(&what, &extended)),
    }
    Ok(())
}
