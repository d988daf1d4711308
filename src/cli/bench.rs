//! `feasibleflow bench ...`: the speed figures of docs/BENCHMARKS.md, one JSON line each.

use super::CliResult;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(subcommand)]
    pub which: Which,
}

#[derive(clap::Subcommand, Debug)]
pub enum Which {
    /// Clearance labels: GPU kernel vs the single-thread CPU reference on the same queries.
    Clearance(super::bench_clearance::Args),
    /// Bulk field rendering: images/s and peak memory.
    Render(super::bench_render::Args),
    /// Evaluator throughput: PDM-Closed builds/s and plans/s once built.
    Score(super::bench_score::Args),
    /// MLP forward, forward + tangent and training step (widths 128/256/512, batch 64/256,
    /// depth 4) plus the adapter's peak FMA rate.
    Mlp(super::bench_mlp::Args),
}

pub fn run(args: &Args) -> CliResult {
    match &args.which {
        Which::Clearance(a) => super::bench_clearance::run(a),
        Which::Render(a) => super::bench_render::run(a),
        Which::Score(a) => super::bench_score::run(a),
        Which::Mlp(a) => super::bench_mlp::run(a),
    }
}

/// Peak resident memory of this process in MiB (Linux), for memory-bound claims.
pub fn peak_rss_mib() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let kb: f64 = s.lines().find(|l| l.starts_with("VmHWM:"))?.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// CPU time consumed by all threads of this process so far, in seconds (Linux; software
/// adapters run their shaders on this process's threads). A load-independent companion to
/// wall-clock figures on a busy machine.
pub fn process_cpu_seconds() -> Option<f64> {
    let mut total = 0u64;
    for task in std::fs::read_dir("/proc/self/task").ok()? {
        let stat = std::fs::read_to_string(task.ok()?.path().join("schedstat")).ok()?;
        total += stat.split_whitespace().next()?.parse::<u64>().ok()?;
    }
    Some(total as f64 * 1e-9)
}
