//! Which executor runs the networks: `wgpu` (the WGSL kernels on the context's adapter) or
//! `native` (f32 on the CPU: nn::tape::native). `auto` takes wgpu on a hardware GPU adapter and the
//! native executor otherwise, since a software adapter reaches a fraction of the CPU's own rate;
//! the software adapter stays selectable (`wgpu`), and the tests run every kernel on it.
//! Labels, rendering and scoring run on wgpu whatever this says.

use crate::gpu::GpuContext;

/// Where a store's tapes run (chosen once per process, see [`ExecutorChoice::resolve`]); as a
/// command-line value (`bench --executors`), `wgpu` or `cpu`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, clap::ValueEnum)]
pub enum Executor {
    /// The WGSL kernels on the wgpu adapter.
    Wgpu,
    /// f32 on the CPU (matrixmultiply's SIMD kernels, rayon threads).
    #[value(name = "cpu")]
    Native,
}

impl std::fmt::Display for Executor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl Executor {
    pub fn name(self) -> &'static str {
        match self {
            Executor::Wgpu => "wgpu",
            Executor::Native => "cpu",
        }
    }
}

/// The `--executor` value (and `FEASIBLEFLOW_EXECUTOR`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum ExecutorChoice {
    /// A hardware GPU adapter when there is one, else the native CPU executor.
    #[default]
    Auto,
    /// The WGSL kernels on the chosen adapter (a software adapter included).
    Wgpu,
    /// The native f32 CPU executor.
    Cpu,
}

/// `--executor` on every command that runs a network.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct ExecutorArgs {
    /// What runs the networks: auto (a hardware GPU when there is one, else the native CPU
    /// executor), wgpu (the WGSL kernels on the adapter, a software one included) or cpu (the
    /// native f32 executor). Labels, rendering and scoring use the adapter either way. Default:
    /// FEASIBLEFLOW_EXECUTOR, else auto.
    #[arg(long, value_enum, value_name = "auto|wgpu|cpu")]
    pub executor: Option<ExecutorChoice>,
}

/// A bad `FEASIBLEFLOW_EXECUTOR` (one line).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct ExecutorError(pub String);

impl ExecutorArgs {
    /// The executor chosen for networks on `ctx`.
    pub fn resolve(&self, ctx: &GpuContext) -> Result<Executor, ExecutorError> {
        Ok(ExecutorChoice::from_flag_or_env(self.executor).map_err(ExecutorError)?.resolve(ctx))
    }
}

/// The environment variable that sets the executor when `--executor` is not given.
pub const EXECUTOR_ENV: &str = "FEASIBLEFLOW_EXECUTOR";

impl ExecutorChoice {
    /// The flag's value, or else `FEASIBLEFLOW_EXECUTOR`'s (auto when neither is set); a bad
    /// value of the variable is a one-line error.
    pub fn from_flag_or_env(flag: Option<ExecutorChoice>) -> Result<Self, String> {
        if let Some(f) = flag {
            return Ok(f);
        }
        match std::env::var(EXECUTOR_ENV) {
            Err(std::env::VarError::NotPresent) => Ok(ExecutorChoice::Auto),
            Ok(v) => match v.trim().to_ascii_lowercase().as_str() {
                "auto" | "" => Ok(ExecutorChoice::Auto),
                "wgpu" => Ok(ExecutorChoice::Wgpu),
                "cpu" | "native" => Ok(ExecutorChoice::Cpu),
                _ => Err(format!("{EXECUTOR_ENV}={v}: expected auto, wgpu or cpu")),
            },
            Err(_) => Err(format!("{EXECUTOR_ENV} is not valid UTF-8: expected auto, wgpu or cpu")),
        }
    }

    /// The executor for networks on `ctx`.
    pub fn resolve(self, ctx: &GpuContext) -> Executor {
        match self {
            ExecutorChoice::Wgpu => Executor::Wgpu,
            ExecutorChoice::Cpu => Executor::Native,
            ExecutorChoice::Auto => {
                if is_hardware(ctx.adapter.device_type) {
                    Executor::Wgpu
                } else {
                    Executor::Native
                }
            }
        }
    }
}

fn is_hardware(t: wgpu::DeviceType) -> bool {
    matches!(t, wgpu::DeviceType::DiscreteGpu | wgpu::DeviceType::IntegratedGpu | wgpu::DeviceType::VirtualGpu)
}

/// One line naming what runs the networks: the adapter for wgpu, the CPU, its SIMD level and
/// the thread count for the native executor.
pub fn describe(executor: Executor, ctx: &GpuContext) -> String {
    match executor {
        Executor::Wgpu => {
            format!("wgpu on {} ({:?}, {:?})", ctx.adapter.name, ctx.adapter.backend, ctx.adapter.device_type)
        }
        Executor::Native => format!("native cpu: {}", cpu_summary()),
    }
}

/// The CPU's model name, the widest SIMD the GEMM kernels use, and the worker threads.
pub fn cpu_summary() -> String {
    let model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines().find(|l| l.starts_with("model name")).map(|l| l.split(':').nth(1).unwrap_or("").trim().to_owned())
        })
        .unwrap_or_else(|| std::env::consts::ARCH.to_owned());
    format!("{model}, {}, {} threads", simd_level(), rayon::current_num_threads())
}

/// The widest vector instructions available to the f32 kernels here.
pub fn simd_level() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx512f") {
            return "AVX-512";
        }
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            return "AVX2+FMA";
        }
        if std::is_x86_feature_detected!("avx") {
            return "AVX";
        }
        "SSE2"
    }
    #[cfg(target_arch = "aarch64")]
    {
        "NEON"
    }
    #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
    {
        "scalar"
    }
}
