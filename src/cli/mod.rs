//! The command-line front end: one module per subcommand, each with its own `Args` and `run`.

pub mod ablate;
pub mod bench;
pub mod demo;
pub mod export;
pub mod r#gen;
pub mod import;
pub mod info;
pub mod label;
pub mod merge;
pub mod plan;
pub mod posttrain;
pub mod render;
pub mod score;
pub mod train;
pub mod training;

use std::fmt;

pub use crate::util::progress::{plain_interval, progress, training_bar};

/// A command's failure: printed as one line, exit status 1.
#[derive(Debug)]
pub struct Fail(pub String);

impl fmt::Display for Fail {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl<E: std::error::Error> From<E> for Fail {
    fn from(e: E) -> Self {
        Fail(crate::util::error_chain(&e))
    }
}

/// Builds a `Fail` from a format string.
#[macro_export]
macro_rules! fail {
    ($($t:tt)*) => { $crate::cli::Fail(format!($($t)*)) };
}

pub type CliResult = Result<(), Fail>;

/// `--adapter` on every command that touches the GPU.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct GpuArgs {
    /// Use the first adapter whose name contains this text (overrides WGPU_ADAPTER_NAME).
    #[arg(long, value_name = "NAME")]
    pub adapter: Option<String>,
}

impl GpuArgs {
    pub fn context(&self) -> Result<crate::gpu::GpuContext, Fail> {
        let ctx = crate::gpu::GpuContext::new(&crate::gpu::AdapterRequest::from_cli(self.adapter.as_deref()))?;
        eprintln!("adapter: {}", ctx.adapter);
        Ok(ctx)
    }
}

/// `--executor` on every command that runs a network.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct ExecutorArgs {
    /// What runs the networks: auto (a hardware GPU when there is one, else the native CPU
    /// executor), wgpu (the WGSL kernels on the adapter, a software one included) or cpu (the
    /// native f32 executor). Labels, rendering and scoring use the adapter either way. Default:
    /// FEASIBLEFLOW_EXECUTOR, else auto.
    #[arg(long, value_enum, value_name = "auto|wgpu|cpu")]
    pub executor: Option<crate::nn::ExecutorChoice>,
}

impl ExecutorArgs {
    /// The executor chosen for networks on `ctx`.
    pub fn resolve(&self, ctx: &crate::gpu::GpuContext) -> Result<crate::nn::Executor, Fail> {
        Ok(crate::nn::ExecutorChoice::from_flag_or_env(self.executor).map_err(Fail)?.resolve(ctx))
    }

    /// The network engine on `ctx` with the chosen executor, saying on stderr which one runs.
    pub fn engine(&self, ctx: crate::gpu::GpuContext) -> Result<crate::nn::Nn, Fail> {
        let executor = self.resolve(&ctx)?;
        let nn = crate::nn::Nn::with_executor(ctx, executor);
        eprintln!("networks: {}", nn.describe());
        Ok(nn)
    }
}

/// `--shard I/N` on the bulk commands (parsed by `util::shard`, one line on error).
#[derive(clap::Args, Clone, Debug, Default)]
pub struct ShardArgs {
    /// Do only the I-th of N equal slices of the job (I counts from 0), for job arrays; `merge`
    /// joins the N outputs, in order, into exactly the single run's output.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<String>,
}

impl ShardArgs {
    pub fn get(&self) -> Result<crate::util::shard::Shard, Fail> {
        self.shard.as_deref().map_or(Ok(crate::util::shard::Shard::WHOLE), |s| s.parse().map_err(Fail))
    }
}

/// `--threads` wherever a command runs CPU workers.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct ThreadsArgs {
    /// Worker threads; 0 uses every available core. Outputs do not depend on it.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub threads: usize,
}

impl ThreadsArgs {
    /// The number of workers to start.
    pub fn count(&self) -> usize {
        crate::eval::batch::worker_count(self.threads)
    }
}
