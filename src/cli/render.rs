//! `feasibleflow render`: PNG images of the exact feasibility field of every scene of a set
//! (and, with `--model`, a planner's predicted field beside it: `render::planned`).

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::time::Instant;

use super::{CliResult, ExecutorArgs, GpuArgs, progress};
use crate::fail;
use crate::feasibility::gpu::ClearanceKernel;
use crate::model::Model;
use crate::model::plan::PlanOptions;
use crate::render::View;
use crate::render::bulk::{RenderOptions, is_output_name, parse_steps, render_set};
use crate::render::planned::{PlannedOptions, PlannedRenderer, extra_topics, render_planned};
use crate::scene::SceneReader;
use crate::scene::overlay::OverlayWriter;
use crate::train::RunDir;
use crate::util::output::{OutputDir, check_file};
use crate::util::shard::JobId;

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
    #[command(flatten)]
    pub exec: ExecutorArgs,
}

impl Args {
    /// The images these options ask for, of `steps`, into `out_dir`, from set index `first_index`.
    fn render_options(&self, steps: Vec<u8>, out_dir: &Path, first_index: usize) -> RenderOptions {
        RenderOptions {
            steps,
            view: View::new(self.resolution, self.extent),
            lane_heading: self.heading == HeadingMode::Lane,
            strip: self.strip,
            out_dir: out_dir.to_path_buf(),
            first_index,
        }
    }
}

/// A shard's render directory records its job (`util::shard`) in the first line of its index,
/// for `merge`; the whole run's index is left as it is.
pub fn stamp_shard(a: &Args, dir: &Path) -> CliResult {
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
        id = id.input(&RunDir::checkpoint_of(m))?;
    }
    crate::render::bulk::stamp_index(dir, shard, &id.hex())?;
    Ok(())
}

pub fn run(args: &Args) -> CliResult {
    View::checked(args.resolution, args.extent).map_err(super::Fail)?;
    if args.limit == Some(0) {
        return Err(crate::fail!("--limit must be at least 1"));
    }
    let steps = parse_steps(&args.steps).map_err(super::Fail)?;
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
        return run_model(args, model, steps, range, reader);
    }
    if args.mcap.is_some() || args.seed != 0 || args.source_mean {
        return Err(crate::fail!("--mcap, --seed and --source-mean need --model"));
    }
    let ctx = args.gpu.context()?;
    let dir = OutputDir::create(&args.out, &[&args.scenes], args.force, is_output_name)?;
    let kernel = ClearanceKernel::new(&ctx);
    let opts = args.render_options(steps, dir.path(), range.start);
    reader.skip_samples(range.start)?;
    let bar = progress(range.len() as u64, "scenes");
    let t = Instant::now();
    let stats = render_set(&ctx, &kernel, (&mut reader).take(range.len()), &opts, |n| bar.inc(n as u64))
        .map_err(super::Fail)?;
    bar.finish_and_clear();
    reader.check_rest()?;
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

/// `render --model`: the checks, then the run (the command's other options as `render`'s).
fn run_model(a: &Args, model: &Path, steps: Vec<u8>, range: Range<usize>, mut reader: SceneReader) -> CliResult {
    if steps.contains(&0) {
        return Err(fail!("--steps: step 0 has no predicted field (the planner's field covers plan steps 1..8)"));
    }
    if a.mcap.is_some() && a.shard.shard.is_some() {
        return Err(fail!("--mcap cannot be sharded: `merge` joins scene sets, not their field topics"));
    }
    // The file checked before the device is touched.
    let (ckpt, _) = RunDir::planner(model)?;
    if let Some(m) = &a.mcap {
        let abs = |p: &Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
        if abs(m).starts_with(abs(&a.out)) {
            return Err(fail!(
                "--mcap {}: inside --out {}, which is replaced as a whole; write it elsewhere",
                m.display(),
                a.out.display()
            ));
        }
        check_file(m, &[&a.scenes, &ckpt])?;
    }
    let ctx = a.gpu.context()?;
    let dir = OutputDir::create(&a.out, &[&a.scenes, &ckpt], a.force, is_output_name)?;
    let nn = a.exec.engine(ctx)?;
    let (model, _) = Model::load(&nn, &ckpt, None)?;
    let has_field = model.cfg().variant.has_field();
    if !has_field {
        eprintln!(
            "variant {} has no field: its candidates are drawn on the exact field only",
            model.cfg().variant.name()
        );
    }
    let opts = PlannedOptions {
        render: a.render_options(steps, dir.path(), range.start),
        plan: PlanOptions { steps: 1, source_mean: a.source_mean, seed: a.seed },
    };
    let mut overlay = match &a.mcap {
        Some(m) => Some(OverlayWriter::create(m, &a.scenes, reader.metadata(), &extra_topics(has_field))?),
        None => None,
    };
    let mut renderer = PlannedRenderer::new(&nn, &model, &opts)?;
    reader.skip_samples(range.start)?;
    let bar = progress(range.len() as u64, "scenes");
    let t = Instant::now();
    let stats =
        render_planned(&mut renderer, (&mut reader).take(range.len()), overlay.as_mut(), |n| bar.inc(n as u64))?;
    bar.finish_and_clear();
    reader.check_rest()?;
    if let Some(o) = overlay {
        o.finish()?;
    }
    stamp_shard(a, dir.path())?;
    dir.commit()?;
    let secs = t.elapsed().as_secs_f64();
    eprintln!(
        "rendered {} images of {} scenes with {} ({}) in {secs:.1} s ({:.2} images/s) -> {}{}",
        stats.images,
        stats.scenes,
        ckpt.display(),
        model.cfg().variant.name(),
        stats.images as f64 / secs,
        a.out.display(),
        a.mcap.as_ref().map_or(String::new(), |m| format!(", {}", m.display()))
    );
    Ok(())
}
