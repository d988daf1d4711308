//! `feasibleflow`: one binary, one subcommand per job. Bad input exits 1 with one line.

use clap::{Parser, Subcommand};
use feasibleflow::cli;

/// FeasibleFlow on wgpu: exact feasibility labels, field rendering, PDM scoring and training,
/// on any GPU or a software adapter.
#[derive(Parser, Debug)]
#[command(name = "feasibleflow", version, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// List the GPU adapters and show the chosen one with its limits.
    Info(cli::info::Args),
    /// Benchmarks (one JSON line per configuration).
    Bench(cli::bench::Args),
}

fn main() {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Info(a) => cli::info::run(a),
        Command::Bench(a) => cli::bench::run(a),
    };
    if let Err(e) = result {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
