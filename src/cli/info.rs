//! `feasibleflow info`: the adapters wgpu sees and the one this program would use.

use super::{CliResult, GpuArgs};

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub gpu: GpuArgs,
}

pub fn run(args: &Args) -> CliResult {
    let all = crate::gpu::list_adapters()?;
    crate::outln!("adapters ({}):", all.len());
    for a in &all {
        crate::outln!("  {a}");
    }
    let ctx = args.gpu.context()?;
    let l = &ctx.limits;
    crate::outln!("chosen: {}", ctx.adapter);
    crate::outln!("  max_storage_buffer_binding_size: {}", l.max_storage_buffer_binding_size);
    crate::outln!("  max_buffer_size: {}", l.max_buffer_size);
    crate::outln!("  max_compute_workgroup_size_x: {}", l.max_compute_workgroup_size_x);
    crate::outln!("  max_compute_invocations_per_workgroup: {}", l.max_compute_invocations_per_workgroup);
    crate::outln!("  max_compute_workgroups_per_dimension: {}", l.max_compute_workgroups_per_dimension);
    crate::outln!("  max_compute_workgroup_storage_size: {}", l.max_compute_workgroup_storage_size);
    crate::outln!("  max_storage_buffers_per_shader_stage: {}", l.max_storage_buffers_per_shader_stage);
    Ok(())
}
