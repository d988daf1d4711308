//! `feasibleflow merge --out OUT INPUT...`: joins the outputs of a sharded job (`--shard I/N`),
//! given in shard order, into exactly what the single run writes. Each shard's output carries its
//! job's identity (`util::shard`); outputs of other jobs, repeated or out of order are refused.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use super::{CliResult, Fail};
use crate::fail;
use crate::render::bulk::{INDEX_FILE, is_output_name};
use crate::scene::io::{JOB_KEY, SHARD_KEY};
use crate::scene::{SceneReader, SceneWriter};
use crate::util::csv::read_table;
use crate::util::output::{self, OutputDir};
use crate::util::shard::{Shard, parse_table_line};
use crate::util::{AtomicFile, count};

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

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    Sets,
    Tables,
    Renders,
}

impl Kind {
    fn name(self) -> &'static str {
        match self {
            Kind::Sets => "a scene set",
            Kind::Tables => "a table",
            Kind::Renders => "a render directory",
        }
    }
}

fn kind_of(path: &Path) -> Result<Kind, Fail> {
    use std::io::Read;
    let meta = std::fs::metadata(path).map_err(|e| fail!("{}: {e}", path.display()))?;
    if meta.is_dir() {
        return Ok(Kind::Renders);
    }
    let mut magic = [0u8; 8];
    let n =
        std::fs::File::open(path).and_then(|mut f| f.read(&mut magic)).map_err(|e| fail!("{}: {e}", path.display()))?;
    Ok(if n == 8 && magic == *b"\x89MCAP0\r\n" { Kind::Sets } else { Kind::Tables })
}

pub fn run(args: &Args) -> CliResult {
    let kind = kind_of(&args.inputs[0])?;
    for p in &args.inputs[1..] {
        let k = kind_of(p)?;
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
    match kind {
        Kind::Sets => merge_sets(&inputs, &args.out),
        Kind::Tables => merge_tables(&inputs, &args.out),
        Kind::Renders => merge_renders(&inputs, &args.out, args.force),
    }
}

/// Checks that input k is shard k/N of one job, given each input's (path, shard, job); a single
/// input of a whole run (no shard) passes.
fn check_shards(ids: &[(&Path, Option<Shard>, Option<&str>)]) -> CliResult {
    let n = ids.len();
    if let [(_, None, _)] = ids {
        return Ok(());
    }
    let first_job = ids[0].2;
    for (k, (path, shard, job)) in ids.iter().enumerate() {
        let Some(shard) = shard else {
            return Err(fail!(
                "{}: not the output of a --shard I/N run; merge joins the N shards of one job, in order",
                path.display()
            ));
        };
        if *shard != (Shard { index: k, count: n }) {
            return Err(fail!(
                "{}: shard {shard}, given as input {k} of {n}; give all N shards of one job in order, 0/N first",
                path.display()
            ));
        }
        if *job != first_job {
            return Err(fail!(
                "{}: a shard of job {}, not of {}'s job {}: other options or inputs; merge the shards of one job",
                path.display(),
                job.unwrap_or("(none)"),
                ids[0].0.display(),
                first_job.unwrap_or("(none)")
            ));
        }
    }
    Ok(())
}

/// The merged set's metadata: the shards' common metadata without the shard identity, after
/// checking that input k is shard k/N of one job.
fn merged_metadata(readers: &[SceneReader]) -> Result<BTreeMap<String, String>, Fail> {
    let first = &readers[0];
    let strip = |r: &SceneReader| {
        let mut m = r.metadata().clone();
        m.remove(SHARD_KEY);
        m.remove(JOB_KEY);
        m
    };
    let mut ids = Vec::new();
    for r in readers {
        let shard = match r.metadata().get(SHARD_KEY) {
            None => None,
            Some(spec) => {
                Some(spec.parse::<Shard>().map_err(|e| fail!("{}: metadata 'shard': {e}", r.path().display()))?)
            }
        };
        ids.push((r.path(), shard, None));
    }
    check_shards(&ids)?;
    let job = strip(first);
    for r in &readers[1..] {
        let m = strip(r);
        if let Some(key) = job.keys().chain(m.keys()).find(|key| job.get(*key) != m.get(*key)) {
            return Err(fail!(
                "{}: not a shard of the same job as {} (their '{key}' differs)",
                r.path().display(),
                first.path().display()
            ));
        }
    }
    let jobs: Vec<_> = readers.iter().map(|r| (r.path(), r.metadata().get(JOB_KEY).map(String::as_str))).collect();
    let ids: Vec<_> = ids.iter().zip(&jobs).map(|((p, s, _), (_, j))| (*p, *s, *j)).collect();
    check_shards(&ids)?;
    Ok(job)
}

fn merge_sets(inputs: &[&Path], out: &Path) -> CliResult {
    output::check_file(out, inputs)?;
    let readers: Vec<SceneReader> = inputs.iter().map(SceneReader::open).collect::<Result<_, _>>()?;
    let meta = merged_metadata(&readers)?;
    let total: usize = readers.iter().map(SceneReader::len).sum();
    let mut writer = SceneWriter::create(out, &meta)?;
    let bar = super::progress(total as u64, "merged");
    for reader in readers {
        for sample in reader {
            writer.write(&sample?)?;
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    let n = writer.finish()?;
    eprintln!(
        "merged {} from {} -> {}",
        count(n, "sample", "samples"),
        count(inputs.len(), "set", "sets"),
        out.display()
    );
    Ok(())
}

/// A shard's identity, from the first line of its table.
type TableShard = Option<(Shard, String)>;

/// A table's shard identity (its first line, if it has one), its header line and the rows after
/// it (as written, each ending in a newline).
fn header_and_rows(path: &Path) -> Result<(TableShard, String, String), Fail> {
    let text = read_table(path)?;
    let mut text = text.strip_prefix('\u{feff}').unwrap_or(&text);
    let mut id = None;
    if let Some((first, rest)) = text.split_once('\n')
        && let Some(parsed) = parse_table_line(first)
    {
        id = Some(parsed);
        text = rest;
    }
    let (header, rows) = text.split_once('\n').unwrap_or((text, ""));
    let mut rows = rows.to_owned();
    if !rows.is_empty() && !rows.ends_with('\n') {
        rows.push('\n');
    }
    Ok((id, header.trim_end_matches('\r').to_owned(), rows))
}

/// The inputs must be the shards of one job in order and their headers agree; the merged text
/// is one header and every input's rows in order.
fn concat_tables(inputs: &[&Path]) -> Result<(String, usize), Fail> {
    let tables: Vec<_> = inputs.iter().map(|p| header_and_rows(p)).collect::<Result<_, _>>()?;
    let ids: Vec<_> = inputs
        .iter()
        .zip(&tables)
        .map(|(p, (id, _, _))| (*p, id.as_ref().map(|i| i.0), id.as_ref().map(|i| i.1.as_str())))
        .collect();
    check_shards(&ids)?;
    let mut merged = String::new();
    let mut rows = 0;
    let mut first_header = None;
    for (p, (_, header, body)) in inputs.iter().zip(tables) {
        match &first_header {
            None => {
                merged = format!("{header}\n");
                first_header = Some(header);
            }
            Some(h) if *h != header => {
                return Err(fail!("{}:1: header '{header}' differs from {}'s '{h}'", p.display(), inputs[0].display()));
            }
            Some(_) => {}
        }
        rows += body.lines().count();
        merged += &body;
    }
    Ok((merged, rows))
}

fn write_whole(out: &Path, text: &str) -> CliResult {
    let mut f = AtomicFile::create(out)?;
    f.write_all(text.as_bytes()).map_err(|e| fail!("{}: {}", out.display(), crate::util::error_chain(&e)))?;
    f.commit()?;
    Ok(())
}

fn merge_tables(inputs: &[&Path], out: &Path) -> CliResult {
    output::check_file(out, inputs)?;
    let (merged, rows) = concat_tables(inputs)?;
    write_whole(out, &merged)?;
    eprintln!(
        "merged {} from {} -> {}",
        count(rows, "row", "rows"),
        count(inputs.len(), "table", "tables"),
        out.display()
    );
    Ok(())
}

fn merge_renders(inputs: &[&Path], out: &Path, force: bool) -> CliResult {
    let mut images: Vec<(PathBuf, std::ffi::OsString)> = Vec::new();
    let mut last: Option<(u64, &Path)> = None;
    let mut indexes = Vec::new();
    for dir in inputs {
        let entries = std::fs::read_dir(dir).map_err(|e| fail!("{}: {e}", dir.display()))?;
        for e in entries {
            let e = e.map_err(|e| fail!("{}: {e}", dir.display()))?;
            let name = e.file_name();
            let text = name.to_string_lossy();
            if !is_output_name(&text) || !e.path().is_file() {
                return Err(fail!(
                    "{}: '{text}' is not a render output file; merge the directories `render` wrote",
                    dir.display()
                ));
            }
            if text != INDEX_FILE {
                images.push((e.path(), name));
            }
        }
        let index = dir.join(INDEX_FILE);
        if !index.is_file() {
            return Err(fail!("{}: no {INDEX_FILE}: not a render output", dir.display()));
        }
        // Set indices must grow from one input to the next, as the shards' slices do.
        let (_, _, body) = header_and_rows(&index)?;
        for (k, row) in body.lines().enumerate() {
            let i: u64 = row
                .split(',')
                .next()
                .and_then(|v| v.parse().ok())
                .ok_or_else(|| fail!("{}:{}: expected 'index,token', found '{row}'", index.display(), k + 2))?;
            if let Some((prev, prev_dir)) = last.filter(|(p, _)| *p >= i) {
                return Err(fail!(
                    "{}: scene {i} comes after scene {prev} of {}; give the shards in order, 0/N first",
                    dir.display(),
                    prev_dir.display()
                ));
            }
            last = Some((i, dir));
        }
        indexes.push(index);
    }
    let index_refs: Vec<&Path> = indexes.iter().map(PathBuf::as_path).collect();
    let (merged, rows) = concat_tables(&index_refs)?;
    let staged = OutputDir::create(out, inputs, force, is_output_name)?;
    for (path, name) in &images {
        let to = staged.path().join(name);
        if to.exists() {
            return Err(fail!("{}: {} is in two inputs", path.display(), name.to_string_lossy()));
        }
        std::fs::copy(path, &to).map_err(|e| fail!("cannot copy {} to {}: {e}", path.display(), to.display()))?;
    }
    write_whole(&staged.path().join(INDEX_FILE), &merged)?;
    staged.commit()?;
    eprintln!(
        "merged {} of {} from {} -> {}",
        count(images.len(), "image", "images"),
        count(rows, "scene", "scenes"),
        count(inputs.len(), "directory", "directories"),
        out.display()
    );
    Ok(())
}
