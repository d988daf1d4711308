//! `feasibleflow render`: PNG images of the exact feasibility field of every scene of a set
//! (and, with `--model`, a planner's predicted field beside it: `render_model`).

use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use super::{CliResult, GpuArgs, progress};
use crate::feasibility::gpu::ClearanceKernel;
use crate::render::View;
use crate::render::bulk::{INDEX_FILE, RenderOptions, is_output_name, render_set};
use crate::scene::SceneReader;
use crate::util::AtomicFile;
use crate::util::output::OutputDir;
use crate::util::shard::{JobId, table_line};

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum HeadingMode {
    /// Every pixel's pose heads along the ego's x axis.
    Ego,
    /// Every pixel's pose heads along the nearest lane centreline.
    Lane,
}

/// Render the exact feasibility field (class 0..4 of the ego footprint at every pixel's pose)
/// of every scene, with the drivable boundary, lanes, agent boxes at that step and the expert
/// plan drawn over it. One PNG per scene and step (or one strip per scene), plus index.csv.
/// With --model, a trained planner's predicted field beside the exact one (one image per scene
/// and step, or strips with the predicted fields under the exact ones), its candidates on both.
///
/// The images are written into a fresh directory that replaces DIR when the run succeeds, so DIR
/// never mixes two runs. An existing DIR is replaced only when it holds nothing but a previous
/// render's files (or with --force).
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scene set (MCAP) from `gen` or `import`.
    #[arg(long, value_name = "SET.mcap")]
    pub scenes: PathBuf,
    /// Output directory (created if missing, replaced as a whole on success).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Replace DIR even when it holds files that are not a previous render's.
    #[arg(long)]
    pub force: bool,
    /// Label steps to draw (t = 0.5·step s): a range like 1-8 or a list like 0,4,8, each step once.
    #[arg(long, default_value = "1-8")]
    pub steps: String,
    /// Width of the square window in metres (a quarter behind the ego, centred laterally).
    #[arg(long, default_value_t = 64.0)]
    pub extent: f64,
    /// Image width and height in pixels, 16..=2048.
    #[arg(long, default_value_t = 256)]
    pub resolution: u32,
    /// Heading of the pose at each pixel.
    #[arg(long, value_enum, default_value_t = HeadingMode::Ego)]
    pub heading: HeadingMode,
    /// One image per scene with the steps side by side.
    #[arg(long)]
    pub strip: bool,
    /// Skip the first N scenes of the set.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub skip: usize,
    /// Render at most N scenes (after --skip).
    #[arg(long, value_name = "N")]
    pub limit: Option<usize>,
    /// With --shard I/N, render the I-th of N equal slices of the scenes --skip/--limit select.
    #[command(flatten)]
    pub shard: super::ShardArgs,
    /// A planner run directory from `train` (or its checkpoint file): draw the planner's
    /// predicted field (the expected class of the decoder over the pixel poses, from the
    /// one-step field endpoint, on the exact field's colour scale) beside the exact one, with its
    /// K candidates (thin black) and the selected plan (thick white) on both. Plan steps 1..8
    /// only. A model without a field (m0) gets its candidates on the exact field only.
    #[arg(long, value_name = "RUN")]
    pub model: Option<PathBuf>,
    /// With --model: also write both fields as foxglove.Grid messages and the candidates as a
    /// foxglove.SceneUpdate beside the rendered scenes' own topics, in this MCAP file.
    #[arg(long, value_name = "OUT.mcap")]
    pub mcap: Option<PathBuf>,
    /// With --model: seed of the planner's sources (scene i's from the stream (seed, i), as
    /// `plan --seed`).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// With --model: start every mode from its mixture mean instead of one seeded draw.
    #[arg(long)]
    pub source_mean: bool,
    #[command(flatten)]
    pub gpu: GpuArgs,
}

/// Parses `1-8`, `0,4,8` or `3`; a step given twice is an error.
pub fn steps_from(s: &str) -> Result<Vec<u8>, String> {
    let bad = || format!("--steps '{s}': expected a range like 1-8 or a list like 0,4,8 of steps in 0..8");
    let mut out = Vec::new();
    for part in s.split(',') {
        let part = part.trim();
        let (a, b) = match part.split_once('-') {
            Some((a, b)) => (a.trim().parse::<u8>().map_err(|_| bad())?, b.trim().parse::<u8>().map_err(|_| bad())?),
            None => {
                let v = part.parse::<u8>().map_err(|_| bad())?;
                (v, v)
            }
        };
        if a > b || b > 8 {
            return Err(bad());
        }
        for step in a..=b {
            if out.contains(&step) {
                return Err(format!("--steps '{s}': step {step} is listed twice"));
            }
            out.push(step);
        }
    }
    Ok(out)
}

/// A shard's render directory records its job (`util::shard`) in the first line of its index,
/// for `merge`; the whole run's index is left as it is.
pub fn stamp_shard(a: &Args, dir: &std::path::Path) -> CliResult {
    let shard = a.shard.get()?;
    if shard.is_whole() {
        return Ok(());
    }
    let mut id = JobId::new("render")
        .option("steps", &a.steps)
        .option("extent", a.extent)
        .option("resolution", a.resolution)
        .option("heading", format!("{:?}", a.heading))
        .option("strip", a.strip)
        .option("skip", a.skip)
        .option("limit", format!("{:?}", a.limit))
        .option("seed", a.seed)
        .option("source_mean", a.source_mean)
        .input(&a.scenes)?;
    if let Some(m) = &a.model {
        id = id.input(&super::plan::checkpoint_of(m))?;
    }
    let index = dir.join(INDEX_FILE);
    let body = std::fs::read(&index).map_err(|e| crate::fail!("{}: {e}", index.display()))?;
    let mut f = AtomicFile::create(&index)?;
    writeln!(f, "{}", table_line(shard, &id.hex()))
        .and_then(|()| f.write_all(&body))
        .map_err(|e| crate::fail!("{}: {}", index.display(), crate::util::error_chain(&e)))?;
    f.commit()?;
    Ok(())
}

pub fn run(args: &Args) -> CliResult {
    if !(args.extent.is_finite() && args.extent > 0.0) {
        return Err(crate::fail!("--extent must be a positive number of metres, got {}", args.extent));
    }
    if !(16..=2048).contains(&args.resolution) {
        return Err(crate::fail!("--resolution must be in 16..=2048, got {}", args.resolution));
    }
    if args.limit == Some(0) {
        return Err(crate::fail!("--limit must be at least 1"));
    }
    let steps = steps_from(&args.steps).map_err(super::Fail)?;
    let shard = args.shard.get()?;
    let mut reader = SceneReader::open(&args.scenes)?;
    let n = reader.len();
    if n == 0 {
        return Err(crate::fail!("{}: the set has no scenes", args.scenes.display()));
    }
    if args.skip >= n {
        return Err(crate::fail!("--skip {}: {} has only {n} scenes", args.skip, args.scenes.display()));
    }
    let end = args.limit.map_or(n, |l| n.min(args.skip.saturating_add(l)));
    let part = shard.range(end - args.skip);
    let range = args.skip + part.start..args.skip + part.end;
    if let Some(model) = &args.model {
        return super::render_model::run(args, model, steps, range, reader);
    }
    if args.mcap.is_some() || args.seed != 0 || args.source_mean {
        return Err(crate::fail!("--mcap, --seed and --source-mean need --model"));
    }
    let ctx = args.gpu.context()?;
    let dir = OutputDir::create(&args.out, &[&args.scenes], args.force, is_output_name)?;
    let kernel = ClearanceKernel::new(&ctx);
    let opts = RenderOptions {
        steps,
        view: View::new(args.resolution, args.extent),
        lane_heading: args.heading == HeadingMode::Lane,
        strip: args.strip,
        out_dir: dir.path().to_path_buf(),
        first_index: range.start,
    };
    reader.skip_samples(range.start)?;
    let bar = progress(range.len() as u64, "scenes");
    let t = Instant::now();
    let stats =
        render_set(&ctx, &kernel, reader.take(range.len()), &opts, |n| bar.inc(n as u64)).map_err(super::Fail)?;
    bar.finish_and_clear();
    stamp_shard(args, dir.path())?;
    dir.commit()?;
    let secs = t.elapsed().as_secs_f64();
    eprintln!(
        "rendered {} of {} in {secs:.1} s ({:.1} images/s) -> {}",
        crate::util::count(stats.images, "image", "images"),
        crate::util::count(stats.scenes, "scene", "scenes"),
        stats.images as f64 / secs,
        args.out.display()
    );
    Ok(())
}
