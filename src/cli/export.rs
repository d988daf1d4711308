//! `feasibleflow export`: a run's planning weights (its EMA copy) as one weights-only
//! safetensors file with the config, mixture and normalisation, for shipping a model
//! (assets/planner/) and for `plan`/`eval`/`render --model FILE`.

use std::path::PathBuf;

use super::{CliResult, ExecutorArgs, Fail, GpuArgs};
use crate::fail;
use crate::model::Model;

/// Write a trained run's planning weights (EMA) as a weights-only file.
///
/// The file holds what planning reads and nothing else (no live weights, no optimizer state):
/// `plan --model FILE`, `eval --model FILE`, `render --model FILE` and `demo --model FILE` take it
/// in place of a run directory; it cannot be resumed or post-trained further.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub gpu: GpuArgs,
    #[command(flatten)]
    pub exec: ExecutorArgs,
    /// The training (or post-training) run: its directory or checkpoint file.
    #[arg(long, value_name = "RUN")]
    pub model: PathBuf,
    /// The weights file to write (.safetensors).
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// Provenance recorded in the file's metadata, e.g. `--note commit=abc123 --note
    /// command="feasibleflow train ..."`; repeatable.
    #[arg(long = "note", value_name = "KEY=VALUE")]
    pub notes: Vec<String>,
}

pub fn run(a: &Args) -> CliResult {
    let (ckpt, _) = crate::train::RunDir::planner(&a.model)?;
    crate::util::output::check_file(&a.out, &[&ckpt]).map_err(|e| fail!("{e}"))?;
    crate::train::RunDir::refuse_own_file(&a.out)?;
    let notes = a
        .notes
        .iter()
        .map(|n| {
            n.split_once('=')
                .map(|(k, v)| (k.trim().to_owned(), v.to_owned()))
                .filter(|(k, _)| !k.is_empty())
                .ok_or_else(|| fail!("--note {n}: expected KEY=VALUE"))
        })
        .collect::<Result<Vec<_>, Fail>>()?;
    let nn = a.exec.engine(a.gpu.context()?)?;
    let (model, progress) = Model::load(&nn, &ckpt, None)?;
    model.export(&nn, progress, &notes, &a.out)?;
    let bytes = std::fs::metadata(&a.out).map(|m| m.len()).unwrap_or(0);
    eprintln!(
        "exported {} ({}, epoch {}) planning weights to {} ({:.1} MB)",
        ckpt.display(),
        model.cfg().variant.name(),
        progress.epoch,
        a.out.display(),
        bytes as f64 / 1e6
    );
    Ok(())
}
