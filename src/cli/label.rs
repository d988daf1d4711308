//! `feasibleflow label`: exact clearance and feasibility class for a table of query poses.

use std::io::Write;
use std::path::PathBuf;

use super::{CliResult, GpuArgs, progress};
use crate::feasibility::class_of;
use crate::feasibility::labeler::{Backend, Labeler};
use crate::scene::SceneReader;
use crate::util::csv::read_pose_rows;
use crate::util::shard::{JobId, stamped_table};
use crate::util::{AtomicFile, count, output};

/// Label query poses against a scene set.
///
/// QUERIES is a CSV with the header `scene,step,x,y,heading`: scene is the 0-based index of a
/// sample in the set, step 0..8 is t = 0.5·step s, and the pose is the ego rear axle in that
/// sample's ego frame (m, rad; |x|, |y| ≤ 1000 m, |heading| ≤ 1e6 rad, reduced to (−π, π] for
/// the labelling). The output repeats those columns exactly as written and adds `clearance` (m,
/// exact up to 4 m and saturated there) and `class` (0..4: how many of 0, 0.5, 1, 2 m it
/// exceeds), one row per query in query order.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scene set (MCAP) from `gen` or `import`.
    #[arg(long, value_name = "SET.mcap")]
    pub scenes: PathBuf,
    /// Query table (CSV, header `scene,step,x,y,heading`).
    #[arg(long, value_name = "Q.csv")]
    pub queries: PathBuf,
    /// Output table (CSV); written whole or not at all, never over an input.
    #[arg(long, value_name = "LABELS.csv")]
    pub out: PathBuf,
    /// Use the single-threaded CPU reference (parry2d) instead of the GPU kernel.
    #[arg(long)]
    pub cpu: bool,
    /// With --shard I/N, label the I-th of N equal slices of the query rows.
    #[command(flatten)]
    pub shard: super::ShardArgs,
    #[command(flatten)]
    pub gpu: GpuArgs,
}

pub fn run(args: &Args) -> CliResult {
    let shard = args.shard.get()?;
    output::check_file(&args.out, &[&args.scenes, &args.queries])?;
    let mut reader = SceneReader::open(&args.scenes)?;
    let mut rows = read_pose_rows(&args.queries, 0..=8, reader.len())?;
    let range = shard.range(rows.len());
    rows.truncate(range.end);
    rows.drain(..range.start);
    let job = match shard.is_whole() {
        true => None,
        false => Some(JobId::new("label").option("cpu", args.cpu).input(&args.scenes)?.input(&args.queries)?.hex()),
    };
    let ctx = if args.cpu { None } else { Some(args.gpu.context()?) };
    let mut f = AtomicFile::create(&args.out)?;
    let mut labeler = match &ctx {
        Some(ctx) => Labeler::gpu(ctx),
        None => Labeler::new(Backend::Cpu),
    };
    let bar = progress(rows.len() as u64, "labelled");
    let (out, scenes) = labeler.label_rows(&mut reader, &rows, |n| bar.set_position(n as u64))?;
    reader.check_rest()?;
    bar.finish_and_clear();
    let mut body = Vec::new();
    writeln!(body, "scene,step,x,y,heading,clearance,class")?;
    for (r, d) in rows.iter().zip(&out) {
        writeln!(body, "{},{:.6},{}", r.given, d, class_of(*d))?;
    }
    f.write_all(&stamped_table(shard, job.as_deref(), body))
        .map_err(|e| crate::fail!("{}: {}", args.out.display(), crate::util::error_chain(&e)))?;
    f.commit()?;
    let part =
        if shard.is_whole() { String::new() } else { format!(" (shard {shard}: rows {}..{})", range.start, range.end) };
    eprintln!(
        "labelled {} over {}{part} -> {}",
        count(rows.len(), "query", "queries"),
        count(scenes, "scene", "scenes"),
        args.out.display()
    );
    Ok(())
}
