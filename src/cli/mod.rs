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

pub use crate::nn::executor::ExecutorArgs;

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
