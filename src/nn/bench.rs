//! MLP benchmarks and the peak-FMA microbenchmark (shaders/nn/fma_peak.wgsl), one JSON line per
//! configuration. `feasibleflow bench mlp` and benches/nn_mlp.rs call these.

use std::time::Instant;

use super::{Activation, Mlp, Nn, NnError, ParamLayout, ParamStore, Program, Tensor, TrainConfig, TrainStep};
use crate::util::Rng;

#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
pub struct FmaDims {
    pub iters: u32,
    pub pad0: u32,
    pub pad1: u32,
    pub pad2: u32,
}

/// WG and CHAINS of fma_peak.wgsl.
pub const FMA_WG: usize = 64;
pub const FMA_CHAINS: usize = 8;

/// The value invocation `gid` of fma_peak.wgsl stores after `iters` rounds.
pub fn fma_peak_cpu(gid: usize, iters: u32) -> f32 {
    let seed = (gid % 7) as f32 * 1e-3;
    (0..FMA_CHAINS)
        .map(|c| {
            let mut a = seed + c as f32 * 1e-4;
            for _ in 0..iters {
                a = a.mul_add(0.999, 1e-3);
            }
            a
        })
        .sum()
}

/// Median seconds of `reps` timed submits of `f` (each waited), after one warm-up.
fn time(nn: &Nn, reps: usize, mut f: impl FnMut()) -> Result<f64, NnError> {
    f();
    nn.ctx.wait()?;
    let mut t = Vec::with_capacity(reps);
    for _ in 0..reps {
        let s = Instant::now();
        f();
        nn.ctx.wait()?;
        t.push(s.elapsed().as_secs_f64());
    }
    t.sort_by(|a, b| a.total_cmp(b));
    Ok(t[t.len() / 2])
}

/// Peak FMA rate in GFLOP/s (2 flops per FMA) and the output buffer for checking.
pub fn fma_peak(nn: &Nn, invocations: usize, iters: u32, reps: usize) -> Result<(f64, Tensor), NnError> {
    let out = Tensor::zeros(&nn.ctx, "fma out", 1, invocations);
    let u = nn.uniform("fma dims", &FmaDims { iters, pad0: 0, pad1: 0, pad2: 0 });
    let mut prog = Program::new();
    prog.push(&nn.fma_peak, nn.fma_peak.bind(&nn.ctx, &[&out.buf, &u]), ((invocations / FMA_WG) as u32, 1, 1));
    let s = time(nn, reps, || prog.submit(&nn.ctx))?;
    let flops = 2.0 * (FMA_CHAINS * iters as usize * (invocations / FMA_WG) * FMA_WG) as f64;
    Ok((flops / s / 1e9, out))
}

/// One MLP configuration's figures.
pub struct MlpFigures {
    pub forward_ms: f64,
    pub tangent_ms: f64,
    pub step_ms: f64,
    pub forward_gflops: f64,
    pub tangent_gflops: f64,
    pub step_gflops: f64,
}

/// Times forward, forward + tangent, and a full MeanFlow-style training step of a
/// depth-`depth` MLP of width `width` (input and output `width` too) on `batch` rows.
pub fn mlp(nn: &Nn, width: usize, batch: usize, depth: usize, reps: usize) -> Result<MlpFigures, NnError> {
    let mut rng = Rng::new(1);
    let mut layout = ParamLayout::new();
    let widths = vec![width; depth + 1];
    let net = Mlp::new(&mut layout, "bench", &widths, Activation::Silu, false, &mut rng);
    let store = ParamStore::upload(&nn.ctx, &layout)?;
    let cfg = TrainConfig { target: super::TargetKind::MeanFlow, ..Default::default() };
    let mut step = TrainStep::new(nn, &net, &store, batch, cfg)?;
    let x: Vec<f32> = (0..batch * width).map(|_| rng.normal_f32()).collect();
    step.tape.x.write(&nn.ctx, &x)?;
    step.tape.tx.write(&nn.ctx, &x)?;
    let mut fwd = Program::new();
    net.record_forward(nn, &mut fwd, &step.tape, &store.params, false)?;
    let mut tan = Program::new();
    net.record_forward(nn, &mut tan, &step.tape, &store.params, true)?;
    let forward = time(nn, reps, || fwd.submit(&nn.ctx))?;
    let tangent = time(nn, reps, || tan.submit(&nn.ctx))?;
    let train = time(nn, reps, || step.submit(nn, &store, 1e-4))?;
    step.read_losses(nn)?;
    let macs = (net.macs_per_row() * batch) as f64;
    // Forward 1 product, tangent 2, step: 2 forward + 2 backward (dW and dx).
    let g = |products: f64, s: f64| 2.0 * macs * products / s / 1e9;
    Ok(MlpFigures {
        forward_ms: forward * 1e3,
        tangent_ms: tangent * 1e3,
        step_ms: train * 1e3,
        forward_gflops: g(1.0, forward),
        tangent_gflops: g(2.0, tangent),
        step_gflops: g(4.0, train),
    })
}
