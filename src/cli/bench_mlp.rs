//! `bench mlp`: MLP forward, forward + tangent and training step, with the adapter's peak FMA
//! rate so each figure is also a fraction of the peak.

use super::{CliResult, GpuArgs};

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub gpu: GpuArgs,
    /// Widths to run.
    #[arg(long, value_delimiter = ',', default_values_t = [128, 256, 512])]
    pub widths: Vec<usize>,
    /// Batch sizes to run.
    #[arg(long, value_delimiter = ',', default_values_t = [64, 256])]
    pub batches: Vec<usize>,
    /// Linear layers in the MLP.
    #[arg(long, default_value_t = 4)]
    pub depth: usize,
    /// Timed repetitions per figure (the median is reported).
    #[arg(long, default_value_t = 10)]
    pub reps: usize,
}

pub fn run(a: &Args) -> CliResult {
    use crate::nn::{Nn, bench};
    if a.depth == 0 || a.reps == 0 || a.widths.contains(&0) || a.batches.contains(&0) {
        return Err(crate::fail!("--depth, --reps, --widths and --batches must be positive"));
    }
    let nn = Nn::new(a.gpu.context()?);
    let adapter = nn.ctx.adapter.name.replace('"', "'");
    // 1024 workgroups of 64 keep every core busy; 4096 rounds make the launch cost negligible.
    let (peak, _) = bench::fma_peak(&nn, 64 * 1024, 4096, a.reps)?;
    println!("{{\"bench\":\"fma_peak\",\"adapter\":\"{adapter}\",\"gflops\":{peak:.2}}}");
    for &w in &a.widths {
        for &b in &a.batches {
            let f = bench::mlp(&nn, w, b, a.depth, a.reps)?;
            println!(
                "{{\"bench\":\"mlp\",\"adapter\":\"{adapter}\",\"width\":{w},\"batch\":{b},\"depth\":{},\
                 \"forward_ms\":{:.3},\"forward_gflops\":{:.2},\"forward_peak_frac\":{:.3},\
                 \"tangent_ms\":{:.3},\"tangent_gflops\":{:.2},\"tangent_peak_frac\":{:.3},\
                 \"step_ms\":{:.3},\"step_gflops\":{:.2},\"step_peak_frac\":{:.3}}}",
                a.depth,
                f.forward_ms,
                f.forward_gflops,
                f.forward_gflops / peak,
                f.tangent_ms,
                f.tangent_gflops,
                f.tangent_gflops / peak,
                f.step_ms,
                f.step_gflops,
                f.step_gflops / peak,
            );
        }
    }
    Ok(())
}
