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
    println!("adapters ({}):", all.len());
    for a in &all {
        println!("  {a}");
    }
    let ctx = args.gpu.context()?;
    let l = &ctx.limits;
    println!("chosen: {}", ctx.adapter);
    println!("  max_storage_buffer_binding_size: {}", l.max_storage_buffer_binding_size);
    println!("  max_buffer_size: {}", l.max_buffer_size);
    println!("  max_compute_workgroup_size_x: {}", l.max_compute_workgroup_size_x);
    println!("  max_compute_invocations_per_workgroup: {}", l.max_compute_invocations_per_workgroup);
    println!("  max_compute_workgroups_per_dimension: {}", l.max_compute_workgroups_per_dimension);
    println!("  max_compute_workgroup_storage_size: {}", l.max_compute_workgroup_storage_size);
    println!("  max_storage_buffers_per_shader_stage: {}", l.max_storage_buffers_per_shader_stage);
    let executor = args.exec.resolve(&ctx)?;
    println!("networks: {}", crate::nn::executor::describe(executor, &ctx));
    Ok(())
}
