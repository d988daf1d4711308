//! `feasibleflow bench ...`: the speed figures of docs/BENCHMARKS.md, one JSON line each.

pub mod clearance;
pub mod mlp;
pub mod plan;
pub mod render;
pub mod score;

use super::CliResult;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(subcommand)]
    pub which: Which,
}

#[derive(clap::Subcommand, Debug)]
pub enum Which {
    /// Clearance labels: GPU kernel vs the single-thread CPU reference on the same queries.
    Clearance(clearance::Args),
    /// Bulk field rendering: images/s and peak memory.
    Render(render::Args),
    /// Evaluator throughput: PDM-Closed builds/s and plans/s once built.
    Score(score::Args),
    /// MLP forward, forward + tangent and training step (widths 128/256/512, batch 64/256,
    /// depth 4) plus the adapter's peak FMA rate.
    Mlp(mlp::Args),
    /// Planner: one-step planning scenes/s (K candidates, selection) and the training step
    /// time per variant.
    Plan(plan::Args),
}

pub fn run(args: &Args) -> CliResult {
    match &args.which {
        Which::Clearance(a) => clearance::run(a),
        Which::Render(a) => render::run(a),
        Which::Score(a) => score::run(a),
        Which::Mlp(a) => mlp::run(a),
        Which::Plan(a) => plan::run(a),
    }
}
