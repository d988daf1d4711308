//! `feasibleflow label`: exact clearance and feasibility class for a table of query poses.

use std::io::Write;
use std::path::PathBuf;

use super::{CliResult, GpuArgs, progress};
use crate::feasibility::labeler::{Backend, Labeler};
use crate::feasibility::{Query, class_of};
use crate::scene::SceneReader;
use crate::util::AtomicFile;
use crate::util::csv::read_pose_rows;

/// Label query poses against a scene set.
///
/// QUERIES is a CSV with the header `scene,step,x,y,heading`: scene is the 0-based index of a
/// sample in the set, step 0..8 is t = 0.5·step s, and the pose is the ego rear axle in that
/// sample's ego frame (m, rad). The output repeats those columns and adds `clearance` (m, exact
/// up to 4 m and saturated there) and `class` (0..4: how many of 0, 0.5, 1, 2 m it exceeds).
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scene set (MCAP) from `gen` or `import`.
    #[arg(long, value_name = "SET.mcap")]
    pub scenes: PathBuf,
    /// Query table (CSV, header `scene,step,x,y,heading`).
    #[arg(long, value_name = "Q.csv")]
    pub queries: PathBuf,
    /// Output table (CSV); written whole or not at all.
    #[arg(long, value_name = "LABELS.csv")]
    pub out: PathBuf,
    /// Use the single-threaded CPU reference (parry2d) instead of the GPU kernel.
    #[arg(long)]
    pub cpu: bool,
    #[command(flatten)]
    pub gpu: GpuArgs,
}

pub fn run(args: &Args) -> CliResult {
    let rows = read_pose_rows(&args.queries, 0..=8)?;
    // Queries grouped by scene, in scene order, so the set streams once.
    let mut order: Vec<usize> = (0..rows.len()).collect();
    order.sort_by_key(|&i| rows[i].scene);
    let ctx = if args.cpu { None } else { Some(args.gpu.context()?) };
    let mut labeler = match &ctx {
        Some(ctx) => Labeler::gpu(ctx),
        None => Labeler::new(Backend::Cpu),
    };
    let mut out = vec![0.0f32; rows.len()];
    let mut next = 0;
    let mut count = 0usize;
    let bar = progress(rows.len() as u64, "labelled");
    for (index, sample) in SceneReader::open(&args.scenes)?.enumerate() {
        let sample = sample?;
        count = index + 1;
        let start = next;
        while next < order.len() && rows[order[next]].scene as usize == index {
            next += 1;
        }
        let qs = order[start..next].iter().map(|&i| {
            let r = &rows[i];
            (i, Query { scene: 0, step: r.step, x: r.x as f32, y: r.y as f32, heading: r.heading as f32 })
        });
        labeler.push(&sample, qs, &mut out)?;
        bar.set_position(next as u64);
        if next == order.len() {
            break;
        }
    }
    if next < order.len() {
        let r = &rows[order[next]];
        return Err(crate::fail!(
            "{}:{}: scene {} is out of range: {} has {count} scenes",
            args.queries.display(),
            r.line,
            r.scene,
            args.scenes.display()
        ));
    }
    labeler.flush(&mut out)?;
    bar.finish_and_clear();
    let mut f = AtomicFile::create(&args.out)?;
    writeln!(f, "scene,step,x,y,heading,clearance,class")?;
    for (r, d) in rows.iter().zip(&out) {
        writeln!(f, "{},{},{},{},{},{:.6},{}", r.scene, r.step, r.x, r.y, r.heading, d, class_of(*d))?;
    }
    f.commit()?;
    eprintln!("labelled {} queries over {count} scenes -> {}", rows.len(), args.out.display());
    Ok(())
}
