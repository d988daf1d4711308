//! `feasibleflow import commonroad PATH... --out set.mcap`: recorded traffic as a scene set.

use std::path::{Path, PathBuf};
use std::time::Instant;

use super::CliResult;
use crate::fail;
use crate::scene::SceneWriter;
use crate::scene::commonroad::{self, Options, quality};
use crate::scene::io::stamp_shard;
use crate::util::{count, output};

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(subcommand)]
    pub source: Source,
}

#[derive(clap::Subcommand, Debug)]
pub enum Source {
    /// CommonRoad XML scenarios (2018a, 2018b, 2020a): files, or folders of `.xml` files.
    Commonroad(CommonRoadArgs),
}

#[derive(clap::Args, Debug)]
pub struct CommonRoadArgs {
    /// Scenario files or folders (searched recursively for `.xml`).
    #[arg(required = true)]
    pub paths: Vec<PathBuf>,
    /// Output scene set (MCAP); written whole or not at all, never over an input.
    #[arg(long, value_name = "SET.mcap")]
    pub out: PathBuf,
    /// Seconds of recorded ego history required before t = 0 (0..=2).
    #[arg(long, default_value_t = 1.0)]
    pub history: f64,
    /// Seconds between the start times of one vehicle's samples.
    #[arg(long, default_value_t = 1.0)]
    pub stride: f64,
    /// The time step of the files' times, s, in place of their `timeStepSize` (for a file whose
    /// positions and velocities agree only at another step; the speed check says which).
    #[arg(long, value_name = "S")]
    pub time_step: Option<f64>,
    /// Import files that fail a consistency check (speed, heading, drivable; docs/COMMONROAD.md)
    /// anyway, their samples marked with the failed checks (`source.failed_checks`).
    #[arg(long)]
    pub lenient: bool,
    /// With --shard I/N, import the I-th of N equal slices of the files (in the order listed,
    /// folders sorted).
    #[command(flatten)]
    pub shard: super::ShardArgs,
}

fn pct(n: usize, of: usize) -> String {
    format!("{:.1}%", 100.0 * quality::Quality::share(n, of))
}

pub fn run(args: &Args) -> CliResult {
    let Source::Commonroad(a) = &args.source;
    if !(0.0..=2.0).contains(&a.history) {
        return Err(fail!("--history must be between 0 and 2 s, got {}", a.history));
    }
    if !(a.stride >= 0.1 && a.stride.is_finite()) {
        return Err(fail!("--stride must be at least 0.1 s, got {}", a.stride));
    }
    if let Some(t) = a.time_step
        && !(commonroad::parse::MIN_TIME_STEP..=commonroad::parse::MAX_TIME_STEP).contains(&t)
    {
        return Err(fail!(
            "--time-step must be between {} and {} s, got {t}",
            commonroad::parse::MIN_TIME_STEP,
            commonroad::parse::MAX_TIME_STEP
        ));
    }
    let shard = a.shard.get()?;
    let (all, repeats) = commonroad::scenario_files(&a.paths)?;
    if let Some(note) = commonroad::repeats_note(repeats) {
        eprintln!("{note}");
    }
    if all.is_empty() {
        return Err(fail!("no .xml files under {:?}", a.paths));
    }
    let inputs: Vec<&Path> = all.iter().map(PathBuf::as_path).collect();
    output::check_file(&a.out, &inputs)?;
    let opts = Options { history: a.history, stride: a.stride, time_step: a.time_step, lenient: a.lenient };
    let mut meta = commonroad::set_metadata(&opts, all.len());
    stamp_shard(&mut meta, "import commonroad", shard, &all)?;
    let files = &all[shard.range(all.len())];
    let started = Instant::now();
    let mut writer = SceneWriter::create(&a.out, &meta)?;
    let pb = super::progress(files.len() as u64, "import");
    let mut total = quality::Quality::default();
    let mut unscorable = crate::eval::centerline::Unscorable::default();
    for path in files {
        let mut q = quality::Quality::default();
        let r = commonroad::import_file(path, &opts, |s| {
            q.add(&quality::check(&s));
            unscorable.see(&s);
            writer.write(&s)
        })?;
        let name = path.file_stem().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        pb.suspend(|| eprintln!("{}", r.report(&name, &q)));
        total.add(&q);
        pb.inc(1);
    }
    pb.finish_and_clear();
    if writer.is_empty() && shard.is_whole() {
        return Err(fail!(
            "no samples: no vehicle of the {} is recorded for --history {} s + 4 s without a gap (a set without samples is refused by every other command)",
            count(files.len(), "file", "files"),
            a.history
        ));
    }
    let n = writer.finish()?;
    if let Some(w) = unscorable.warning() {
        eprintln!("{w}");
    }
    eprintln!(
        "wrote {} from {} to {} in {:.1} s; expert poses: {} off drivable, {} overlapping an agent; samples with either: {}",
        count(n, "sample", "samples"),
        count(files.len(), "file", "files"),
        a.out.display(),
        started.elapsed().as_secs_f64(),
        pct(total.off_drivable, total.poses),
        pct(total.overlaps_agent, total.poses),
        pct(total.flagged_samples, total.samples),
    );
    Ok(())
}
