//! `feasibleflow render`: PNG images of the exact feasibility field of every scene of a set.

use std::path::PathBuf;
use std::time::Instant;

use super::{CliResult, GpuArgs, progress};
use crate::feasibility::gpu::ClearanceKernel;
use crate::render::View;
use crate::render::bulk::{RenderOptions, render_set};
use crate::scene::SceneReader;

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
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scene set (MCAP) from `gen` or `import`.
    #[arg(long, value_name = "SET.mcap")]
    pub scenes: PathBuf,
    /// Output directory (created if missing).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Label steps to draw (t = 0.5·step s): a range like 1-8 or a list like 0,4,8.
    #[arg(long, default_value = "1-8")]
    pub steps: String,
    /// Width of the square window in metres (a quarter behind the ego, centred laterally).
    #[arg(long, default_value_t = 64.0)]
    pub extent: f64,
    /// Image width and height in pixels.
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
    /// Render at most N scenes.
    #[arg(long, value_name = "N")]
    pub limit: Option<usize>,
    #[command(flatten)]
    pub gpu: GpuArgs,
}

/// Parses `1-8`, `0,4,8` or `3`.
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
        out.extend(a..=b);
    }
    Ok(out)
}

pub fn run(args: &Args) -> CliResult {
    if !(args.extent.is_finite() && args.extent > 0.0) {
        return Err(crate::fail!("--extent must be a positive number of metres, got {}", args.extent));
    }
    if !(16..=2048).contains(&args.resolution) {
        return Err(crate::fail!("--resolution must be in 16..=2048, got {}", args.resolution));
    }
    let steps = steps_from(&args.steps).map_err(super::Fail)?;
    std::fs::create_dir_all(&args.out).map_err(|e| crate::fail!("cannot create {}: {e}", args.out.display()))?;
    let ctx = args.gpu.context()?;
    let kernel = ClearanceKernel::new(&ctx);
    let opts = RenderOptions {
        steps,
        view: View::new(args.resolution, args.extent),
        lane_heading: args.heading == HeadingMode::Lane,
        strip: args.strip,
        out_dir: args.out.clone(),
        first_index: args.skip,
    };
    let reader = SceneReader::open(&args.scenes)?;
    let limit = args.limit.unwrap_or(usize::MAX);
    let bar = progress(args.limit.unwrap_or(0) as u64, "scenes");
    let t = Instant::now();
    let stats = render_set(&ctx, &kernel, reader.skip(args.skip).take(limit), &opts, |n| bar.inc(n as u64))
        .map_err(super::Fail)?;
    bar.finish_and_clear();
    let secs = t.elapsed().as_secs_f64();
    eprintln!(
        "rendered {} images of {} scenes in {secs:.1} s ({:.1} images/s) -> {}",
        stats.images,
        stats.scenes,
        stats.images as f64 / secs,
        args.out.display()
    );
    Ok(())
}
