//! `feasibleflow score`: the PDM score (NAVSIM v1.1) or the extended PDM score (NAVSIM v2) of a
//! planner's plans on a scene set. Prints the summary table (×100, mean over scenes); `--out`
//! gets one row per scene.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::PathBuf;

use super::{CliResult, ScoreMetric};
use crate::eval::batch::{PlanSource, plan_of, score_samples};
use crate::eval::csv::{CsvPlan, read_trajectories, write_epdms_scores, write_scores};
use crate::eval::epdms::{EpdmsScore, Frame, extended_comfort};
use crate::eval::pdm_closed::Metric;
use crate::eval::profile::SpeedFit;
use crate::eval::scene::EvalOptions;
use crate::eval::score::PlanScore;
use crate::eval::table::{epdms_table, pdms_table};
use crate::eval::tracker::SimState;
use crate::fail;
use crate::scene::commonroad::quality::{SCORE_WARNING_SHARE, expert_off_map};
use crate::scene::io::SceneReader;
use crate::util::shard::{JobId, table_line};
use crate::util::{AtomicFile, count as count_of, output};

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Planner {
    /// The logged ego future.
    Log,
    /// Straight on at the logged speed.
    ConstantVelocity,
    /// The PDM-Closed reference planner.
    PdmClosed,
}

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
    pub planner: Option<Planner>,
    /// Per-scene scores (CSV), written whole or not at all, never over an input.
    #[arg(long, value_name = "SCORES.csv")]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub threads: super::ThreadsArgs,
    /// With --shard I/N, score the I-th of N equal slices of the scenes (rows keep set indices).
    #[command(flatten)]
    pub shard: super::ShardArgs,
    /// The score to compute.
    #[arg(long, value_enum, default_value_t = ScoreMetric::Pdms)]
    pub metric: ScoreMetric,
    /// The tracker's speed fit: NAVSIM's (the benchmark: its difference matrix penalises
    /// acceleration size) or the jerk penalty it intended.
    #[arg(long, value_enum, default_value_t = SpeedFitArg::Navsim)]
    pub speed_fit: SpeedFitArg,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum SpeedFitArg {
    Navsim,
    Jerk,
}

/// Scenes decoded and scored per batch: bounds memory on large sets.
const BATCH: usize = 256;

pub fn run(args: &Args) -> CliResult {
    let shard = args.shard.get()?;
    if let Some(out) = &args.out {
        let inputs: Vec<&std::path::Path> =
            [Some(args.scenes.as_path()), args.trajectories.as_deref()].into_iter().flatten().collect();
        output::check_file(out, &inputs)?;
    }
    if args.metric == ScoreMetric::Epdms && shard.count > 1 {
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
    let source = match args.planner {
        Some(Planner::Log) => Some(PlanSource::Log),
        Some(Planner::ConstantVelocity) => Some(PlanSource::ConstantVelocity),
        Some(Planner::PdmClosed) => Some(PlanSource::PdmClosed),
        None => None,
    };
    let metric: Metric = args.metric.into();
    let speed_fit = match args.speed_fit {
        SpeedFitArg::Navsim => SpeedFit::Navsim,
        SpeedFitArg::Jerk => SpeedFit::Jerk,
    };
    let options = EvalOptions { speed_fit };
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
    let mut reader = reader.take(range.len()).peekable();
    let pb = super::progress(range.len() as u64, "score");
    let mut tokens: Vec<String> = Vec::new();
    let mut scores: Vec<PlanScore> = Vec::new();
    let mut extended: Vec<EpdmsScore> = Vec::new();
    let mut frames: Vec<(usize, Frame)> = Vec::new();
    let mut off_map = 0;
    while reader.peek().is_some() {
        let first = range.start + tokens.len();
        let batch: Vec<_> = reader.by_ref().take(BATCH).collect::<Result<_, _>>()?;
        off_map += batch.iter().filter(|s| expert_off_map(s)).count();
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
        let scored =
            score_samples(&batch, args.threads.count(), metric, options, |sample, scorer| match (&plans, source) {
                (Some((_, plans)), _) => plans[&index_of[sample.token.as_str()]].plan,
                (None, Some(src)) => plan_of(src, sample, scorer, metric),
                (None, None) => unreachable!("clap requires --trajectories or --planner"),
            })?;
        pb.inc(batch.len() as u64);
        for (i, (sample, s)) in batch.into_iter().zip(scored).enumerate() {
            if let (Some(_), Some(source)) = (s.epdms, &sample.source) {
                // Extended comfort reads accelerations and headings only.
                let keep = |x: &SimState| SimState {
                    accel: x.accel,
                    lateral_accel: x.lateral_accel,
                    pose: x.pose,
                    ..Default::default()
                };
                frames.push((
                    first - range.start + i,
                    Frame { source: source.clone(), states: s.states.iter().map(keep).collect() },
                ));
            }
            extended.extend(s.epdms);
            scores.push(s.pdms);
            tokens.push(sample.token);
        }
    }
    for (i, ec) in extended_comfort(&frames) {
        extended[i] = extended[i].with_extended_comfort(ec);
    }
    debug_assert!(extended.is_empty() || extended.len() == scores.len(), "one EPDMS per scene when asked for");
    pb.finish_and_clear();
    let what = match (&args.trajectories, args.planner) {
        (Some(p), _) => p.display().to_string(),
        (None, Some(p)) => clap::ValueEnum::to_possible_value(&p).expect("no skipped variants").get_name().to_owned(),
        (None, None) => unreachable!(),
    };
    if off_map as f64 > SCORE_WARNING_SHARE * scores.len() as f64 {
        eprintln!(
            "warning: {} of {} ({:.1}%) have an expert pose whose centre is off the drivable region: the map lacks where the log drives, so DAC and EP of every planner measure the map there, not the planner",
            count_of(off_map, "scene", "scenes"),
            scores.len(),
            100.0 * off_map as f64 / scores.len() as f64
        );
    }
    match metric {
        _ if scores.is_empty() => eprintln!("shard {shard} of {} has none", count_of(count, "scene", "scenes")),
        Metric::Pdms => print!(
            "PDM score of {what} on {} (NAVSIM v1.1, x100)\n{}",
            count_of(scores.len(), "scene", "scenes"),
            pdms_table(&scores)
        ),
        Metric::Epdms => print!("{}", epdms_table(&what, &extended)),
    }
    if let (Some(out), Some(mut f)) = (&args.out, file.take()) {
        let names = tokens.iter().enumerate().map(|(i, t)| (range.start + i, t.as_str()));
        if let Some(job) = &job {
            writeln!(f, "{}", table_line(shard, job)).map_err(|e| fail!("{}: {e}", out.display()))?;
        }
        let written = match metric {
            Metric::Pdms => write_scores(&mut f, names.zip(&scores).map(|((i, t), s)| (i, t, s))),
            Metric::Epdms => write_epdms_scores(&mut f, names.zip(&extended).map(|((i, t), s)| (i, t, s))),
        };
        written.map_err(|e| fail!("{}: {}", out.display(), crate::util::error_chain(&e)))?;
        f.commit().map_err(|e| fail!("{}: {e}", out.display()))?;
        eprintln!("wrote {} to {}", count_of(scores.len(), "row", "rows"), out.display());
    }
    Ok(())
}
