//! `feasibleflow gen`: writes a synthetic scene set (the embedded default data).

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use super::CliResult;
use crate::fail;
use crate::scene::SceneWriter;
use crate::scene::io::stamp_shard;
use crate::scene::synth::{self, Tally};
use crate::util::{count, output};

/// Generate a synthetic scene set as an MCAP file.
///
/// Each scene is one ego at t = 0 with 2 s of history and 4 s of future at 10 Hz, in its ego
/// frame: a road map (lanes, drivable region, route), 5 to 30 agents and the expert's log. The
/// mix: straight and curved multi-lane roads, two-way roads with oncoming traffic, parked cars
/// narrowing the lane, slow leaders, cut-ins, lane changes and junction turns. Agents follow
/// lanes with IDM; the expert is a privileged rule-based driver. Every scene is checked to be
/// collision-free and on the road, and re-drawn (deterministically) when it is not.
///
/// Scene i depends only on (--seed, i): the same seed gives the same file, whatever --threads,
/// and `--shard I/N` writes scenes I·n/N .. (I+1)·n/N of that file.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Number of scenes in the set (at least 1).
    #[arg(long, default_value_t = 1000)]
    pub scenes: u64,
    /// Seed of the set.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output MCAP file; written whole or not at all.
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    #[command(flatten)]
    pub threads: super::ThreadsArgs,
    #[command(flatten)]
    pub shard: super::ShardArgs,
}

pub fn run(args: &Args) -> CliResult {
    if args.scenes == 0 {
        return Err(fail!("--scenes must be at least 1"));
    }
    let shard = args.shard.get()?;
    let threads = args.threads.count();
    let range = shard.range(args.scenes as usize);
    let (first, n) = (range.start as u64, range.end as u64);
    let mut meta = BTreeMap::from([
        ("generator".to_owned(), synth::GENERATOR.to_owned()),
        ("version".to_owned(), synth::VERSION.to_string()),
        ("seed".to_owned(), args.seed.to_string()),
        ("scenes".to_owned(), args.scenes.to_string()),
    ]);
    stamp_shard(&mut meta, "gen", shard, &[])?;
    output::check_file(&args.out, &[])?;
    let mut writer = SceneWriter::create(&args.out, &meta)?;
    let start = Instant::now();
    let bar = super::progress(n - first, "scenes");
    let mut tally = Tally::default();
    synth::generate_in_order(args.seed, first..n, threads, |g| -> CliResult {
        writer.write(&g.sample)?;
        tally.add(&g);
        bar.inc(1);
        Ok(())
    })?;
    bar.finish_and_clear();
    let written = writer.finish()?;
    eprintln!(
        "wrote {} to {} in {:.1} s ({} rejected attempts, {} fallbacks); mix: {}",
        count(written, "scene", "scenes"),
        args.out.display(),
        start.elapsed().as_secs_f64(),
        tally.rejected,
        tally.fallbacks,
        tally.mix()
    );
    Ok(())
}
