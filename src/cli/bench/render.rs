//! `bench render`: bulk field rendering throughput and peak memory.

use std::path::PathBuf;
use std::time::Instant;

use crate::cli::{CliResult, GpuArgs};
use crate::feasibility::gpu::ClearanceKernel;
use crate::render::View;
use crate::render::bulk::{RenderOptions, is_output_name, render_set};
use crate::scene::SceneReader;
use crate::util::output::OutputDir;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scene set to render.
    #[arg(long, value_name = "SET.mcap")]
    pub scenes: PathBuf,
    /// Render at most this many scenes.
    #[arg(long, default_value_t = 1000)]
    pub num_scenes: usize,
    /// Image width and height in pixels, 16..=2048.
    #[arg(long, default_value_t = 256)]
    pub resolution: u32,
    /// Width of the square window in metres.
    #[arg(long, default_value_t = 64.0)]
    pub extent: f64,
    /// Where the images go (staged, and removed afterwards unless --keep).
    #[arg(long, default_value = "target/bench-render")]
    pub out: PathBuf,
    /// Keep the images in --out (replacing a previous render there) instead of removing them.
    #[arg(long)]
    pub keep: bool,
    #[command(flatten)]
    pub gpu: GpuArgs,
}

pub fn run(args: &Args) -> CliResult {
    if !(16..=2048).contains(&args.resolution) || !(args.extent.is_finite() && args.extent > 0.0) {
        return Err(crate::fail!("--resolution must be in 16..=2048 and --extent positive"));
    }
    let reader = SceneReader::open(&args.scenes)?;
    let ctx = args.gpu.context()?;
    let dir = OutputDir::create(&args.out, &[&args.scenes], false, is_output_name)?;
    let kernel = ClearanceKernel::new(&ctx);
    let opts = RenderOptions {
        steps: (1..=8).collect(),
        view: View::new(args.resolution, args.extent),
        lane_heading: false,
        strip: false,
        out_dir: dir.path().to_path_buf(),
        first_index: 0,
    };
    let t = Instant::now();
    let stats = render_set(&ctx, &kernel, reader.take(args.num_scenes), &opts, |_| {}).map_err(crate::cli::Fail)?;
    let secs = t.elapsed().as_secs_f64();
    if args.keep {
        dir.commit()?;
    }
    let line = serde_json::json!({
        "bench": "render",
        "adapter": ctx.adapter.name,
        "scenes": stats.scenes,
        "images": stats.images,
        "resolution": args.resolution,
        "seconds": secs,
        "images_per_s": stats.images as f64 / secs,
        "peak_rss_mib": crate::util::process::peak_rss_mib(),
    });
    println!("{line}");
    Ok(())
}
