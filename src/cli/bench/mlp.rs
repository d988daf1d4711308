//! `bench mlp`: MLP forward, forward + tangent and training step, with the adapter's peak FMA
//! rate so each figure is also a fraction of the peak. Several kernel variants and lavapipe
//! thread counts can be compared in one run, interleaved round by round.

use crate::cli::{CliResult, GpuArgs};
use crate::nn::Executor;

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
    /// Timed rounds (each times every engine once; medians and minima are reported).
    #[arg(long, default_value_t = 10)]
    pub reps: usize,
    /// Linear kernel variants to compare (vec4, blocked, subgroup, tiled); default: the one
    /// this adapter gets (FEASIBLEFLOW_NN_KERNELS overrides it).
    #[arg(long, value_delimiter = ',')]
    pub kernels: Vec<String>,
    /// lavapipe thread counts to compare (LP_NUM_THREADS per device, e.g. 1,2: both cores
    /// against one); default: the driver's (one per core).
    #[arg(long, value_delimiter = ',')]
    pub threads: Vec<usize>,
    /// Also time every dispatch of each training step alone (one JSON line per dispatch; wgpu
    /// engines only).
    #[arg(long)]
    pub profile: bool,
    /// Executors to compare: wgpu (the kernel variants and thread counts above) and cpu (the
    /// native executor; its figures are fractions of its own GEMM's 1024^3 rate).
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = [Executor::Wgpu, Executor::Native])]
    pub executors: Vec<Executor>,
}

pub fn run(a: &Args) -> CliResult {
    use crate::gpu::AdapterRequest;
    use crate::nn::bench::{self, Engine};
    use crate::nn::ops::linear::{LinearConfig, LinearKernels};
    if a.depth == 0 || a.reps == 0 || a.widths.contains(&0) || a.batches.contains(&0) || a.threads.contains(&0) {
        return Err(crate::fail!("--depth, --reps, --widths, --batches and --threads must be positive"));
    }
    let probe = a.gpu.context()?;
    let adapter = probe.adapter.name.replace('"', "'");
    let mut kernels = Vec::new();
    for k in &a.kernels {
        let v = LinearKernels::parse(k.trim())
            .ok_or_else(|| crate::fail!("--kernels: unknown variant '{k}' (vec4, blocked, subgroup, tiled)"))?;
        if !v.runs_on(&probe) {
            return Err(crate::fail!("--kernels: {k} needs 8-lane subgroups, which {adapter} does not have"));
        }
        kernels.push(v);
    }
    if kernels.is_empty() {
        kernels.push(LinearConfig::for_context(&probe).kernels);
    }
    let threads: Vec<Option<usize>> =
        if a.threads.is_empty() { vec![None] } else { a.threads.iter().map(|&t| Some(t)).collect() };
    drop(probe);
    let req = AdapterRequest::from_cli(a.gpu.adapter.as_deref());
    let mut engines = Vec::new();
    if a.executors.contains(&Executor::Wgpu) {
        for &k in &kernels {
            for &t in &threads {
                engines.push(Engine::open(&req, k, t)?);
            }
        }
    }
    if a.executors.contains(&Executor::Native) {
        engines.push(Engine::native(&req)?);
    }
    let nets: Vec<(usize, usize)> = a.widths.iter().flat_map(|&w| a.batches.iter().map(move |&b| (w, b))).collect();
    let rows = bench::compare(&engines, &nets, a.depth, a.reps)?;
    for line in bench::json_lines(&engines, &rows, &adapter, &threads) {
        crate::outln!("{line}");
    }
    if a.profile {
        for line in bench::profile_lines(&engines, &nets, a.depth, a.reps, &adapter)? {
            crate::outln!("{line}");
        }
    }
    Ok(())
}
