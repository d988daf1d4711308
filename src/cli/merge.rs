//! `feasibleflow merge --out OUT INPUT...`: joins the outputs of a sharded job (`--shard I/N`),
//! given in shard order, into exactly what the single run writes. Each shard's output carries its
//! job's identity (`util::shard`); outputs of other jobs, repeated or out of order are refused.

use std::path::{Path, PathBuf};

use super::CliResult;
use crate::fail;
use crate::render::bulk::merge_renders;
use crate::scene::io::merge_sets;
use crate::util::count;
use crate::util::merge::{Kind, merge_tables};

/// Join the outputs of the N shards of a job, in order, into the single run's output.
///
/// The inputs are all of one kind, and so is OUT: scene sets from `gen` or `import` (samples
/// concatenated), tables from `label` or `score` (one header, rows concatenated), or directories
/// from `render` (images copied, index.csv concatenated). Each input must be shard I/N of the
/// same job (the command, its options and its inputs' bytes, which every shard's output
/// records), I its position here; merge is not a general concatenation. A single output of a
/// whole run is copied as it is.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The shards' outputs in shard order, 0/N first (`out-{0..9}.mcap` in bash; a glob would
    /// sort 10 before 2).
    #[arg(required = true, value_name = "INPUT")]
    pub inputs: Vec<PathBuf>,
    /// The merged output: a scene set, a table or a directory, as the inputs are; written whole
    /// or not at all, never over an input.
    #[arg(long, value_name = "OUT")]
    pub out: PathBuf,
    /// Replace an existing OUT directory even when it holds files that are not a render's.
    #[arg(long)]
    pub force: bool,
}

pub fn run(args: &Args) -> CliResult {
    let kind = Kind::of(&args.inputs[0])?;
    for p in &args.inputs[1..] {
        let k = Kind::of(p)?;
        if k != kind {
            return Err(fail!(
                "{}: {}, but {} is {}; merge outputs of one kind",
                p.display(),
                k.name(),
                args.inputs[0].display(),
                kind.name()
            ));
        }
    }
    let inputs: Vec<&Path> = args.inputs.iter().map(PathBuf::as_path).collect();
    let (n, out) = (inputs.len(), args.out.display());
    match kind {
        Kind::Sets => {
            let bar = super::progress(0, "merged");
            let samples = merge_sets(&inputs, &args.out, |done, total| {
                bar.set_length(total as u64);
                bar.set_position(done as u64);
            })?;
            bar.finish_and_clear();
            eprintln!("merged {} from {} -> {out}", count(samples, "sample", "samples"), count(n, "set", "sets"));
        }
        Kind::Tables => {
            let rows = merge_tables(&inputs, &args.out)?;
            eprintln!("merged {} from {} -> {out}", count(rows, "row", "rows"), count(n, "table", "tables"));
        }
        Kind::Renders => {
            let m = merge_renders(&inputs, &args.out, args.force)?;
            eprintln!(
                "merged {} of {} from {} -> {out}",
                count(m.images, "image", "images"),
                count(m.scenes, "scene", "scenes"),
                count(n, "directory", "directories")
            );
        }
    }
    Ok(())
}
