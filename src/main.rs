//! `feasibleflow`: one binary, one subcommand per job. Bad input exits 1 with one line; a usage
//! error (the command line itself) exits 2 with the error and the usage line.

use clap::{Parser, Subcommand};
use feasibleflow::cli;

/// FeasibleFlow on wgpu: exact feasibility labels, field rendering and PDM scoring of driving
/// scenes, on any GPU or a software adapter.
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
    /// The main job on the embedded default: generate scenes, label, render, train a small
    /// planner, plan and score with it (no data needed).
    Demo(cli::demo::Args),
    Gen(cli::r#gen::Args),
    /// Import recorded traffic (CommonRoad XML) as a scene set.
    Import(cli::import::Args),
    /// Exact clearance and feasibility class (0..4) for query poses of a scene set.
    Label(cli::label::Args),
    /// PNG images of the exact feasibility field of every scene and step (with --model, a
    /// planner's predicted field and candidates beside it).
    Render(cli::render::Args),
    /// PDM score (NAVSIM v1.1) of a planner's plans on a scene set.
    Score(cli::score::Args),
    /// Train the FeasibleFlow planner on a scene set (supervised).
    Train(cli::train::Args),
    /// Post-train an m2 planner with Pareto-ReinFlow (variant m3).
    Posttrain(cli::posttrain::Args),
    /// Write a run's planning weights (EMA) as a weights-only file (to ship a model).
    Export(cli::export::Args),
    /// Plan a scene set with a trained planner (selected plans, optionally all K candidates).
    Plan(cli::plan::Args),
    /// Plan a scene set and score the plans (PDM score, the paper's table).
    Eval(cli::plan::EvalArgs),
    /// The ablation as one command: every variant and seed trained and tested, the tables.
    Ablate(cli::ablate::Args),
    /// Join the outputs of a sharded job (--shard I/N) into the single run's output.
    Merge(cli::merge::Args),
    /// Speed benchmarks, one JSON line each (docs/BENCHMARKS.md).
    Bench(cli::bench::Args),
}

/// Help and version go out as clap writes them; a usage error (an unknown option, a missing or
/// malformed argument) is two lines, the error and the usage, and exits 2 as Unix tools do.
fn usage_error(e: clap::Error) -> ! {
    use clap::error::ErrorKind;
    if matches!(
        e.kind(),
        ErrorKind::DisplayHelp | ErrorKind::DisplayVersion | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand
    ) {
        e.exit();
    }
    let text = e.render().to_string();
    let (what, rest) = text.split_once("\nUsage:").unwrap_or((&text, ""));
    let mut line = String::new();
    for l in what.lines().map(str::trim).filter(|l| !l.is_empty() && !l.starts_with("For more information")) {
        let sep = if line.is_empty() {
            ""
        } else if l.starts_with("tip:") {
            "; "
        } else {
            " "
        };
        line += sep;
        line += l;
    }
    eprintln!("{line}");
    if let Some(usage) = rest.lines().next().map(str::trim).filter(|u| !u.is_empty()) {
        eprintln!("Usage: {usage} (--help lists the options)");
    }
    std::process::exit(2);
}

fn main() {
    // Both before any thread exists: one sets the environment, the other spawns the signal thread.
    feasibleflow::gpu::headless_runtime_dir();
    if let Err(e) = feasibleflow::util::output::remove_temporaries_on_signal() {
        eprintln!("warning: cannot watch for signals ({e}); an interrupted run may leave NAME.tmp files");
    }
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => usage_error(e),
    };
    if let Err(e) = feasibleflow::util::progress::progress_seconds() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
    let result = match &cli.command {
        Command::Info(a) => cli::info::run(a),
        Command::Demo(a) => cli::demo::run(a),
        Command::Gen(a) => cli::r#gen::run(a),
        Command::Import(a) => cli::import::run(a),
        Command::Label(a) => cli::label::run(a),
        Command::Render(a) => cli::render::run(a),
        Command::Score(a) => cli::score::run(a),
        Command::Train(a) => cli::train::run(a),
        Command::Posttrain(a) => cli::posttrain::run(a),
        Command::Export(a) => cli::export::run(a),
        Command::Plan(a) => cli::plan::run(a),
        Command::Eval(a) => cli::plan::eval(a),
        Command::Ablate(a) => cli::ablate::run(a),
        Command::Merge(a) => cli::merge::run(a),
        Command::Bench(a) => cli::bench::run(a),
    };
    if let Err(e) = result {
        eprintln!("error: {}", feasibleflow::util::one_line(&e.0));
        std::process::exit(1);
    }
}
