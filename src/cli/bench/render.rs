//! `bench render`: bulk field rendering throughput and peak memory.

use std::path::PathBuf;

use crate::cli::{CliResult, GpuArgs};
use crate::render::View;
use crate::render::bulk::{bench, is_output_name};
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
    let view = View::checked(args.resolution, args.extent).map_err(crate::cli::Fail)?;
    let reader = SceneReader::open(&args.scenes)?;
    let ctx = args.gpu.context()?;
    let dir = OutputDir::create(&args.out, &[&args.scenes], false, is_output_name)?;
    let line = bench(&ctx, reader.take(args.num_scenes), view, dir.path()).map_err(crate::cli::Fail)?;
    if args.keep {
        dir.commit()?;
    }
    crate::outln!("{line}");
    Ok(())
}
