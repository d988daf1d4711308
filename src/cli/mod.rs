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

/// A progress bar on stderr. Without a terminal (Slurm, CI, a pipe) the bar is hidden and a
/// plain line `progress: WHAT POS/LEN (P%), R/s, T s` goes out every `plain_interval()`
/// instead, from a thread that ends with the bar (work shorter than the interval prints none).
pub fn progress(len: u64, what: &str) -> indicatif::ProgressBar {
    let pb = bar(len, what);
    if pb.is_hidden() {
        plain_lines(&pb);
    }
    pb
}

/// The bar alone, for a caller that prints its own lines without a terminal (training).
pub fn bar(len: u64, what: &str) -> indicatif::ProgressBar {
    let pb = indicatif::ProgressBar::new(len);
    pb.set_style(
        indicatif::ProgressStyle::with_template("{msg:>10} [{bar:40}] {pos}/{len} {per_sec} eta {eta}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    pb.set_message(what.to_owned());
    pb
}

/// Seconds between plain progress lines: `FEASIBLEFLOW_PROGRESS_SECONDS`, else 5.
pub fn plain_interval() -> std::time::Duration {
    let secs = std::env::var("FEASIBLEFLOW_PROGRESS_SECONDS").ok().and_then(|s| s.parse::<f64>().ok());
    std::time::Duration::from_secs_f64(secs.filter(|s| s.is_finite() && *s > 0.0).unwrap_or(5.0))
}

fn plain_lines(pb: &indicatif::ProgressBar) {
    let weak = pb.downgrade();
    let every = plain_interval();
    let started = std::time::Instant::now();
    // Detached; a thread that cannot start only makes the run quieter.
    let _ = std::thread::Builder::new().name("progress".into()).spawn(move || {
        let mut next = every;
        loop {
            std::thread::sleep(every.min(std::time::Duration::from_millis(200)));
            let Some(pb) = weak.upgrade() else { return };
            if pb.is_finished() {
                return;
            }
            let t = started.elapsed();
            if t < next {
                continue;
            }
            next = t + every;
            let (pos, len) = (pb.position(), pb.length().unwrap_or(0));
            let pct = if len > 0 { format!(" ({:.0}%)", 100.0 * pos as f64 / len as f64) } else { String::new() };
            let what = match pb.message() {
                m if m.is_empty() => pb.prefix(),
                m => m,
            };
            eprintln!(
                "progress: {what} {pos}/{len}{pct}, {:.1}/s, {:.0} s",
                pos as f64 / t.as_secs_f64(),
                t.as_secs_f64()
            );
        }
    });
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

/// `--metric` of `score` and `bench score`: which score.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum ScoreMetric {
    /// NAVSIM v1.1's PDM score: NC · DAC · (5 TTC + 5 EP + 2 Comf) / 12.
    Pdms,
    /// NAVSIM v2's extended PDM score: NC · DAC · DDC · TLC · (5 EP + 5 TTC + 2 LK + 2 HC +
    /// 2 EC) / 16, EC only where the set holds the sample's frame 0.5 s earlier (same log).
    Epdms,
}

impl From<ScoreMetric> for crate::eval::Metric {
    fn from(m: ScoreMetric) -> Self {
        match m {
            ScoreMetric::Pdms => crate::eval::Metric::Pdms,
            ScoreMetric::Epdms => crate::eval::Metric::Epdms,
        }
    }
}
