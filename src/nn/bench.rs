//! MLP benchmarks and the peak-FMA microbenchmark (shaders/nn/fma_peak.wgsl). `feasibleflow
//! bench mlp` and benches/nn_mlp.rs call these.
//!
//! Several engines (kernel variants, lavapipe thread counts) can be timed in one process,
//! interleaved: each round times every engine once, so a load burst on a shared machine hits
//! them alike and their ratios stay meaningful; figures are medians over rounds (and minima).

use std::time::Instant;

use super::kernels::Shader;
use super::ops::linear::{LinearConfig, LinearKernels};
use super::tape::Compiled;
use super::{
    Activation, Executor, Mlp, Nn, NnError, OptimConfig, ParamLayout, ParamStore, Program, Tape, Tensor, Trainer, Var,
    Weights,
};
use crate::gpu::{AdapterRequest, Binding, GpuContext, GpuError, Kernel};
use crate::util::Rng;

pub const NN_FMA_PEAK: &str = include_str!("../../shaders/nn/fma_peak.wgsl");

pub const SHADERS: &[Shader] = &[Shader::new("nn/fma_peak.wgsl", NN_FMA_PEAK, "FmaDims", size_of::<FmaDims>())];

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
/// Invocations and rounds of the peak measurement: 1024 workgroups of 64 keep every core busy,
/// 4096 rounds make the launch cost negligible.
pub const PEAK_INVOCATIONS: usize = 64 * 1024;
pub const PEAK_ITERS: u32 = 4096;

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

/// Seconds of one submit of `f`, waited for (the native executor's runs are done when `f`
/// returns: no device wait is timed).
fn once(nn: &Nn, f: impl FnOnce()) -> Result<f64, NnError> {
    let s = Instant::now();
    f();
    if nn.executor == Executor::Wgpu {
        nn.ctx.wait()?;
    }
    Ok(s.elapsed().as_secs_f64())
}

/// Median seconds of `reps` timed submits of `f` (each waited), after one warm-up.
fn time(nn: &Nn, reps: usize, mut f: impl FnMut()) -> Result<f64, NnError> {
    f();
    nn.ctx.wait()?;
    let mut t = (0..reps).map(|_| once(nn, &mut f)).collect::<Result<Vec<_>, _>>()?;
    Ok(median(&mut t))
}

fn median(t: &mut [f64]) -> f64 {
    t.sort_by(|a, b| a.total_cmp(b));
    t[t.len() / 2]
}

/// The peak-FMA program, ready to time.
pub struct FmaPeak {
    pub out: Tensor,
    prog: Program,
    flops: f64,
}

impl FmaPeak {
    pub fn new(nn: &Nn, invocations: usize, iters: u32) -> Self {
        let out = Tensor::zeros(&nn.ctx, "fma out", 1, invocations);
        let u = nn.uniform("fma dims", &FmaDims { iters, pad0: 0, pad1: 0, pad2: 0 });
        let mut prog = Program::new();
        let groups = (invocations / FMA_WG) as u32;
        // Built here, not with the engine: only the benchmark runs it.
        let k = Kernel::new(&nn.ctx, "nn.fma_peak", NN_FMA_PEAK, "main", &[Binding::ReadWrite, Binding::Uniform]);
        prog.push(&k, k.bind(&nn.ctx, &[&out.buf, &u]), (groups, 1, 1));
        let flops = 2.0 * (FMA_CHAINS * iters as usize * groups as usize * FMA_WG) as f64;
        Self { out, prog, flops }
    }

    /// GFLOP/s (2 flops per FMA) of one timed submit.
    pub fn sample(&self, nn: &Nn) -> Result<f64, NnError> {
        Ok(self.flops / once(nn, || self.prog.submit(&nn.ctx))? / 1e9)
    }
}

/// The native executor's reference rate: its matrix product (nn::native::matmul, the GEMM
/// crate's kernels on the executor's partition) on a large square problem.
pub struct GemmPeak {
    n: usize,
    a: Vec<f32>,
    b: Vec<f32>,
    c: Vec<f32>,
}

impl GemmPeak {
    /// 1024 x 1024 x 1024: large enough for every core and the kernels' full blocking.
    pub fn new() -> Self {
        let n = 1024;
        let mut rng = Rng::new(3);
        let mut r = |k: usize| (0..k).map(|_| rng.normal_f32()).collect::<Vec<f32>>();
        Self { n, a: r(n * n), b: r(n * n), c: vec![0.0; n * n] }
    }

    /// GFLOP/s of one product.
    pub fn sample(&mut self) -> f64 {
        use super::native::{Operand, matmul};
        let n = self.n;
        let t = Instant::now();
        matmul(&mut self.c, Operand::plain(&self.a), Operand::plain(&self.b), n, n, n, false);
        2.0 * (n * n * n) as f64 / t.elapsed().as_secs_f64() / 1e9
    }
}

impl Default for GemmPeak {
    fn default() -> Self {
        Self::new()
    }
}

/// What an engine's figures are a fraction of: the adapter's FMA peak, or the native GEMM's
/// large-matrix rate.
enum Peak {
    Fma(FmaPeak),
    Gemm(GemmPeak),
}

impl Peak {
    fn of(nn: &Nn) -> Self {
        match nn.executor {
            Executor::Wgpu => Peak::Fma(FmaPeak::new(nn, PEAK_INVOCATIONS, PEAK_ITERS)),
            Executor::Native => Peak::Gemm(GemmPeak::new()),
        }
    }

    fn sample(&mut self, nn: &Nn) -> Result<f64, NnError> {
        match self {
            Peak::Fma(p) => p.sample(nn),
            Peak::Gemm(g) => Ok(g.sample()),
        }
    }
}

/// Peak FMA rate in GFLOP/s (median of `reps` submits after a warm-up) and the output buffer.
pub fn fma_peak(nn: &Nn, invocations: usize, iters: u32, reps: usize) -> Result<(f64, Tensor), NnError> {
    let p = FmaPeak::new(nn, invocations, iters);
    let s = time(nn, reps, || p.prog.submit(&nn.ctx))?;
    Ok((p.flops / s / 1e9, p.out))
}

/// The tape of the benchmarked MeanFlow step: x (with tangent) through the MLP, and (with
/// `loss`) MeanFlow's fused target-and-loss against v - h du/dt. Returns (tape, x, v, h).
pub fn meanflow_tape(net: &Mlp, batch: usize, tangent: bool, loss: bool) -> (Tape, Var, Var, Var) {
    let mut t = Tape::new();
    let x = t.input("x", batch, net.inp(), tangent);
    let v = t.input("v", batch, net.out(), false);
    let h = t.input("h", batch, 1, false);
    let u = net.forward(&mut t, x, Weights::Live);
    if loss {
        t.meanflow_loss("meanflow", u, v, h, false, false, 1.0);
    }
    (t, x, v, h)
}

/// The benchmark network, ready to time: a depth-`depth` SiLU MLP of width `width` (input and
/// output too) on `batch` rows, its forward, forward + tangent, and MeanFlow training step
/// (forward with tangent, the fused stop-gradient target and loss, backward, global norm,
/// AdamW), each compiled from the tape.
pub struct MlpBench {
    pub width: usize,
    pub batch: usize,
    pub depth: usize,
    step: Trainer,
    fwd: Compiled,
    tan: Compiled,
    /// Multiply-adds of one forward of the batch.
    macs: f64,
}

impl MlpBench {
    pub fn new(nn: &Nn, width: usize, batch: usize, depth: usize) -> Result<Self, NnError> {
        let mut rng = Rng::new(1);
        let mut layout = ParamLayout::new();
        let widths = vec![width; depth + 1];
        let net = Mlp::new(&mut layout, "bench", &widths, Activation::Silu, false, &mut rng);
        let store = ParamStore::new(nn, &layout)?;
        let x: Vec<f32> = (0..batch * width).map(|_| rng.normal_f32()).collect();
        let compile = |tangent: bool| -> Result<Compiled, NnError> {
            let (t, xv, ..) = meanflow_tape(&net, batch, tangent, false);
            let g = Compiled::forward(nn, &t.finish()?, &store)?;
            g.write(nn, xv, &x)?;
            if tangent {
                g.write_tangent(nn, xv, &x)?;
            }
            Ok(g)
        };
        let (fwd, tan) = (compile(false)?, compile(true)?);
        let (t, xv, vv, hv) = meanflow_tape(&net, batch, true, true);
        let step = Trainer::new(nn, &t.finish()?, &store, OptimConfig::default(), 64)?;
        step.tape.write(nn, xv, &x)?;
        step.tape.write_tangent(nn, xv, &x)?;
        step.tape.write(nn, vv, &x)?;
        step.tape.write(nn, hv, &vec![0.5; batch])?;
        let macs = (net.macs_per_row() * batch) as f64;
        Ok(Self { width, batch, depth, step, fwd, tan, macs })
    }

    /// Seconds of one submit each of the forward, the forward + tangent and the step.
    pub fn sample(&mut self, nn: &Nn) -> Result<[f64; 3], NnError> {
        let f = once(nn, || self.fwd.submit(nn, 0))?;
        let t = once(nn, || self.tan.submit(nn, 0))?;
        let s = once(nn, || self.step.submit(nn, 1e-4))?;
        Ok([f, t, s])
    }

    /// GFLOP/s of forward, forward + tangent and step taking `secs` each: forward 1 product,
    /// tangent 2 (the weight is read once for both), step 4 (forward, tangent, dW, dx).
    pub fn gflops(&self, secs: [f64; 3]) -> [f64; 3] {
        let g = |products: f64, s: f64| 2.0 * self.macs * products / s / 1e9;
        [g(1.0, secs[0]), g(2.0, secs[1]), g(4.0, secs[2])]
    }

    /// Checks the losses the timed steps left (a non-finite one is an error).
    pub fn check(&self, nn: &Nn) -> Result<(), NnError> {
        self.step.read_losses(nn).map(|_| ())
    }

    /// Every dispatch of the training step, each submitted alone `reps` times in one command
    /// buffer (median of 5 such submits, per launch): where a step's time goes.
    pub fn profile(&mut self, nn: &Nn, reps: usize) -> Result<Vec<DispatchTime>, NnError> {
        // One real step first so every buffer holds the values a step sees.
        self.step.submit(nn, 1e-4);
        let mut out = Vec::new();
        let Some(programs) = self.step.programs() else { return Ok(out) };
        for prog in programs {
            let list: Vec<_> = prog.dispatches().collect();
            for (i, (kernel, groups)) in list.into_iter().enumerate() {
                let s = time(nn, 5, || prog.submit_one(&nn.ctx, i, reps))?;
                out.push(DispatchTime { kernel, groups, ms: s * 1e3 / reps as f64 });
            }
        }
        Ok(out)
    }
}

/// One dispatch of the training step timed alone.
pub struct DispatchTime {
    pub kernel: &'static str,
    pub groups: (u32, u32, u32),
    pub ms: f64,
}

/// One MLP configuration's figures (medians of the timed submits).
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
    let mut b = MlpBench::new(nn, width, batch, depth)?;
    b.sample(nn)?;
    let mut t: [Vec<f64>; 3] = Default::default();
    for _ in 0..reps {
        for (v, s) in t.iter_mut().zip(b.sample(nn)?) {
            v.push(s);
        }
    }
    b.check(nn)?;
    let secs = [median(&mut t[0]), median(&mut t[1]), median(&mut t[2])];
    let g = b.gflops(secs);
    Ok(MlpFigures {
        forward_ms: secs[0] * 1e3,
        tangent_ms: secs[1] * 1e3,
        step_ms: secs[2] * 1e3,
        forward_gflops: g[0],
        tangent_gflops: g[1],
        step_gflops: g[2],
    })
}

/// One engine of a comparison: a kernel variant on a device with a lavapipe thread count, or
/// the native executor.
pub struct Engine {
    pub nn: Nn,
    pub kernels: LinearKernels,
    /// LP_NUM_THREADS the device was opened with (None: the driver's default, one per core).
    pub threads: Option<usize>,
}

impl Engine {
    /// Opens a device with `threads` lavapipe threads (LP_NUM_THREADS, read when the driver
    /// creates a device; ignored by other drivers) and the `kernels` variant.
    pub fn open(req: &AdapterRequest, kernels: LinearKernels, threads: Option<usize>) -> Result<Self, GpuError> {
        Self::with_config(req, LinearConfig::new(kernels), threads)
    }

    /// As [`Engine::open`] with explicit blockings (tuning compares them).
    pub fn with_config(req: &AdapterRequest, linear: LinearConfig, threads: Option<usize>) -> Result<Self, GpuError> {
        let old = std::env::var_os("LP_NUM_THREADS");
        if let Some(n) = threads {
            // SAFETY: the bench sets the variable from its only thread of its own, before the
            // driver it configures reads it; no other thread of this process reads the
            // environment meanwhile.
            unsafe { std::env::set_var("LP_NUM_THREADS", n.to_string()) };
        }
        let ctx = GpuContext::new(req);
        if threads.is_some() {
            // SAFETY: as above.
            unsafe {
                match &old {
                    Some(v) => std::env::set_var("LP_NUM_THREADS", v),
                    None => std::env::remove_var("LP_NUM_THREADS"),
                }
            }
        }
        Ok(Self { kernels: linear.kernels, nn: Nn::with_linear(ctx?, linear), threads })
    }

    /// The native executor (its own rayon threads; `threads` is None).
    pub fn native(req: &AdapterRequest) -> Result<Self, GpuError> {
        let ctx = GpuContext::new(req)?;
        let kernels = LinearConfig::for_context(&ctx).kernels;
        Ok(Self { kernels, nn: Nn::with_executor(ctx, Executor::Native), threads: None })
    }

    /// The engine's name in tables: the executor and, for wgpu, its kernel variant.
    pub fn name(&self) -> String {
        match self.nn.executor {
            Executor::Wgpu => format!("wgpu {}", self.kernels.name()),
            Executor::Native => "cpu".to_owned(),
        }
    }
}

/// One engine's figures for one network: medians and minima over the rounds, with the peak
/// FMA rate measured in the same rounds on the same engine.
pub struct Row {
    pub engine: usize,
    pub width: usize,
    pub batch: usize,
    pub depth: usize,
    /// Forward, forward + tangent, step: median and minimum ms over the rounds.
    pub median_ms: [f64; 3],
    pub min_ms: [f64; 3],
    /// GFLOP/s at the median times.
    pub gflops: [f64; 3],
    /// The engine's peak FMA rate (median over the rounds), GFLOP/s.
    pub peak: f64,
}

/// Times every network `(width, batch)` of depth `depth` on every engine, interleaved:
/// `rounds` rounds, each timing every engine's peak and every network once.
pub fn compare(engines: &[Engine], nets: &[(usize, usize)], depth: usize, rounds: usize) -> Result<Vec<Row>, NnError> {
    let mut benches = Vec::new();
    let mut peaks = Vec::new();
    for e in engines {
        let list = nets.iter().map(|&(w, b)| MlpBench::new(&e.nn, w, b, depth)).collect::<Result<Vec<_>, _>>()?;
        benches.push(list);
        peaks.push(Peak::of(&e.nn));
    }
    // Warm-up: the first submits compile and fault in memory.
    for (k, (e, list)) in engines.iter().zip(&mut benches).enumerate() {
        peaks[k].sample(&e.nn)?;
        for b in list.iter_mut() {
            b.sample(&e.nn)?;
        }
    }
    let mut peak_samples = vec![Vec::new(); engines.len()];
    let mut samples = vec![vec![[Vec::new(), Vec::new(), Vec::new()]; nets.len()]; engines.len()];
    for _ in 0..rounds {
        for (k, e) in engines.iter().enumerate() {
            peak_samples[k].push(peaks[k].sample(&e.nn)?);
            for (j, b) in benches[k].iter_mut().enumerate() {
                for (v, s) in samples[k][j].iter_mut().zip(b.sample(&e.nn)?) {
                    v.push(s);
                }
            }
        }
    }
    let mut rows = Vec::new();
    for (k, e) in engines.iter().enumerate() {
        let peak = median(&mut peak_samples[k]);
        for (j, b) in benches[k].iter().enumerate() {
            b.check(&e.nn)?;
            let s = &mut samples[k][j];
            let med = [median(&mut s[0]), median(&mut s[1]), median(&mut s[2])];
            let min = [s[0][0], s[1][0], s[2][0]];
            rows.push(Row {
                engine: k,
                width: b.width,
                batch: b.batch,
                depth,
                median_ms: med.map(|x| x * 1e3),
                min_ms: min.map(|x| x * 1e3),
                gflops: b.gflops(med),
                peak,
            });
        }
    }
    Ok(rows)
}

/// A Markdown table of `rows` (one line per engine and network): milliseconds and fractions of
/// the engine's peak FMA rate, and where the engines differ only in threads, each step's
/// speed-up over the same variant with the fewest threads.
pub fn table(engines: &[Engine], rows: &[Row]) -> String {
    let mut s = String::from(
        "| kernels | threads | width | batch | forward ms | of peak | fwd+tangent ms | of peak | step ms | of peak | step vs fewest threads |\n\
         |---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    let fewest = engines.iter().filter_map(|e| e.threads).min();
    for r in rows {
        let e = &engines[r.engine];
        let speedup = rows
            .iter()
            .find(|b| {
                let be = &engines[b.engine];
                be.name() == e.name() && be.threads == fewest && (b.width, b.batch) == (r.width, r.batch)
            })
            .filter(|_| e.threads != fewest)
            .map_or("".to_owned(), |b| format!("{:.2}x", b.median_ms[2] / r.median_ms[2]));
        let threads = e.threads.map_or("default".to_owned(), |t| t.to_string());
        let [f, t, st] = r.median_ms;
        let [gf, gt, gs] = r.gflops;
        s += &format!(
            "| {} | {threads} | {} | {} | {f:.2} | {:.2} | {t:.2} | {:.2} | {st:.2} | {:.2} | {speedup} |\n",
            e.name(),
            r.width,
            r.batch,
            gf / r.peak,
            gt / r.peak,
            gs / r.peak
        );
    }
    s
}

/// The JSON fields that name an engine in `bench mlp`'s lines.
pub fn engine_tag(e: &Engine, adapter: &str) -> String {
    let t = e.threads.map_or("null".to_owned(), |t| t.to_string());
    match e.nn.executor {
        Executor::Wgpu => format!(
            "\"executor\":\"wgpu\",\"adapter\":\"{adapter}\",\"kernels\":\"{}\",\"threads\":{t}",
            e.kernels.name()
        ),
        Executor::Native => format!(
            "\"executor\":\"cpu\",\"cpu\":\"{}\",\"threads\":{}",
            super::executor::cpu_summary().replace('"', "'"),
            rayon::current_num_threads()
        ),
    }
}

/// `bench mlp`'s JSON lines for `rows` of `compare`: each engine's FMA peak, every network's
/// figures, and (with several `threads` counts) each engine's speed-up over the fewest threads.
pub fn json_lines(engines: &[Engine], rows: &[Row], adapter: &str, threads: &[Option<usize>]) -> Vec<String> {
    let mut lines = Vec::new();
    let mut shown = vec![false; engines.len()];
    for r in rows {
        let e = &engines[r.engine];
        if !shown[r.engine] {
            shown[r.engine] = true;
            let kind = if e.nn.executor == Executor::Native { "gemm_peak" } else { "fma_peak" };
            lines.push(format!("{{\"bench\":\"{kind}\",{},\"gflops\":{:.2}}}", engine_tag(e, adapter), r.peak));
        }
        let [f, t, s] = r.median_ms;
        let [gf, gt, gs] = r.gflops;
        lines.push(format!(
            "{{\"bench\":\"mlp\",{},\"width\":{},\"batch\":{},\"depth\":{},\
             \"forward_ms\":{f:.3},\"forward_gflops\":{gf:.2},\"forward_peak_frac\":{:.3},\
             \"tangent_ms\":{t:.3},\"tangent_gflops\":{gt:.2},\"tangent_peak_frac\":{:.3},\
             \"step_ms\":{s:.3},\"step_gflops\":{gs:.2},\"step_peak_frac\":{:.3},\
             \"forward_min_ms\":{:.3},\"tangent_min_ms\":{:.3},\"step_min_ms\":{:.3}}}",
            engine_tag(e, adapter),
            r.width,
            r.batch,
            r.depth,
            gf / r.peak,
            gt / r.peak,
            gs / r.peak,
            r.min_ms[0],
            r.min_ms[1],
            r.min_ms[2],
        ));
    }
    // Both cores against one: each engine's step against the same variant's with the fewest threads.
    if let Some(&Some(fewest)) = threads.iter().min() {
        for r in rows {
            let e = &engines[r.engine];
            let base = rows.iter().find(|b| {
                let be = &engines[b.engine];
                be.kernels == e.kernels && be.threads == Some(fewest) && (b.width, b.batch) == (r.width, r.batch)
            });
            if let (Some(b), Some(t)) = (base, e.threads.filter(|&t| t != fewest)) {
                lines.push(format!(
                    "{{\"bench\":\"mlp_threads\",\"kernels\":\"{}\",\"width\":{},\"batch\":{},\"threads\":{t},\
                     \"versus_threads\":{fewest},\"step_speedup\":{:.3},\"tangent_speedup\":{:.3},\"forward_speedup\":{:.3}}}",
                    e.kernels.name(),
                    r.width,
                    r.batch,
                    b.median_ms[2] / r.median_ms[2],
                    b.median_ms[1] / r.median_ms[1],
                    b.median_ms[0] / r.median_ms[0],
                ));
            }
        }
    }
    lines
}

/// `bench mlp --profile`'s JSON lines: every dispatch of each engine's training step on each
/// network of `nets` (width, batch), timed alone, with its share of the step.
pub fn profile_lines(
    engines: &[Engine],
    nets: &[(usize, usize)],
    depth: usize,
    reps: usize,
    adapter: &str,
) -> Result<Vec<String>, NnError> {
    let mut lines = Vec::new();
    for e in engines.iter().filter(|e| e.nn.executor == Executor::Native) {
        for &(w, b) in nets {
            let mut bench = MlpBench::new(&e.nn, w, b, depth)?;
            // Per op name, the median over `reps` profiled steps of its summed seconds.
            let mut by: Vec<(String, Vec<f64>)> = Vec::new();
            for _ in 0..reps.max(1) {
                let mut sums: Vec<(String, f64)> = Vec::new();
                for (name, s) in bench.step.native_profile(1e-4)?.unwrap_or_default() {
                    match sums.iter_mut().find(|x| x.0 == name) {
                        Some(x) => x.1 += s,
                        None => sums.push((name, s)),
                    }
                }
                for (name, s) in sums {
                    match by.iter_mut().find(|x| x.0 == name) {
                        Some(x) => x.1.push(s),
                        None => by.push((name, vec![s])),
                    }
                }
            }
            for (name, mut v) in by {
                lines.push(format!(
                    "{{\"bench\":\"mlp_native_op\",{},\"width\":{w},\"batch\":{b},\"op\":\"{name}\",\"ms\":{:.4}}}",
                    engine_tag(e, adapter),
                    median(&mut v) * 1e3
                ));
            }
        }
    }
    for e in engines.iter().filter(|e| e.nn.executor == Executor::Wgpu) {
        for &(w, b) in nets {
            let list = MlpBench::new(&e.nn, w, b, depth)?.profile(&e.nn, reps)?;
            let total: f64 = list.iter().map(|d| d.ms).sum();
            for (i, d) in list.iter().enumerate() {
                lines.push(format!(
                    "{{\"bench\":\"mlp_dispatch\",{},\"width\":{w},\"batch\":{b},\"index\":{i},\"kernel\":\"{}\",\
                     \"groups\":[{},{},{}],\"ms\":{:.4},\"share\":{:.3}}}",
                    engine_tag(e, adapter),
                    d.kernel,
                    d.groups.0,
                    d.groups.1,
                    d.groups.2,
                    d.ms,
                    d.ms / total
                ));
            }
        }
    }
    Ok(lines)
}
