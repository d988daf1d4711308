//! `feasibleflow info`: the adapters wgpu sees, the one this program would use, and what would
//! run the networks (the executor, with the adapter or the CPU's SIMD level and threads).

use super::{CliResult, ExecutorArgs, GpuArgs};

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub gpu: GpuArgs,
    #[command(flatten)]
    pub exec: ExecutorArgs,
}

pub fn run(args: &Args) -> CliResult {
    let all = crate::gpu::list_adapters()?;
    crate::outln!("adapters ({}):", all.len());
    for a in &all {
        crate::outln!("  {a}");
    }
    let ctx = args.gpu.context()?;
    crate::outln!("chosen: {}", ctx.adapter);
    for line in ctx.limit_lines() {
        crate::outln!("  {line}");
    }
    let executor = args.exec.resolve(&ctx)?;
    crate::outln!("networks: {}", crate::nn::executor::describe(executor, &ctx));
    Ok(())
}
