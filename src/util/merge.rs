//! Joining the outputs of a sharded job (`util::shard`) back into the single run's: the check
//! that the inputs are the N shards of one job in order, and the concatenation of tables. Scene
//! sets are joined by `scene::io::merge_sets`, render directories by `render::bulk::merge_renders`.

use std::io::{self, Read};
use std::path::Path;

use super::csv::read_table;
use super::shard::{Shard, parse_table_line};

/// What a sharded job writes: `merge` joins inputs of one kind into an output of that kind.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// Scene sets (MCAP) from `gen` or `import`.
    Sets,
    /// Tables (CSV) from `label` or `score`.
    Tables,
    /// Directories from `render`.
    Renders,
}

impl Kind {
    /// The kind of the output at `path`: a directory, an MCAP file, else a table.
    pub fn of(path: &Path) -> io::Result<Kind> {
        let at = |e: io::Error| io::Error::new(e.kind(), format!("{}: {e}", path.display()));
        if std::fs::metadata(path).map_err(at)?.is_dir() {
            return Ok(Kind::Renders);
        }
        let mut magic = [0u8; 8];
        let n = std::fs::File::open(path).and_then(|mut f| f.read(&mut magic)).map_err(at)?;
        Ok(if n == 8 && magic == *b"\x89MCAP0\r\n" { Kind::Sets } else { Kind::Tables })
    }

    /// "a scene set", "a table", "a render directory".
    pub fn name(self) -> &'static str {
        match self {
            Kind::Sets => "a scene set",
            Kind::Tables => "a table",
            Kind::Renders => "a render directory",
        }
    }
}

fn refuse(msg: String) -> io::Error {
    io::Error::other(msg)
}

/// Checks that input k is shard k/N of one job, given each input's (path, shard, job); a single
/// input of a whole run (no shard) passes.
pub fn check_shards(ids: &[(&Path, Option<Shard>, Option<&str>)]) -> io::Result<()> {
    let n = ids.len();
    if let [(_, None, _)] = ids {
        return Ok(());
    }
    let first_job = ids[0].2;
    for (k, (path, shard, job)) in ids.iter().enumerate() {
        let Some(shard) = shard else {
            return Err(refuse(format!(
                "{}: not the output of a --shard I/N run; merge joins the N shards of one job, in order",
                path.display()
            )));
        };
        if *shard != (Shard { index: k, count: n }) {
            return Err(refuse(format!(
                "{}: shard {shard}, given as input {k} of {n}; give all N shards of one job in order, 0/N first",
                path.display()
            )));
        }
        if *job != first_job {
            return Err(refuse(format!(
                "{}: a shard of job {}, not of {}'s job {}: other options or inputs; merge the shards of one job",
                path.display(),
                job.unwrap_or("(none)"),
                ids[0].0.display(),
                first_job.unwrap_or("(none)")
            )));
        }
    }
    Ok(())
}

/// A shard's identity, from the first line of its table.
type TableShard = Option<(Shard, String)>;

/// A table's shard identity (its first line, if it has one), its header line and the rows after
/// it (as written, each ending in a newline).
pub fn header_and_rows(path: &Path) -> io::Result<(TableShard, String, String)> {
    let text = read_table(path).map_err(|e| refuse(e.to_string()))?;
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
/// is one header and every input's rows in order, with the number of rows.
pub fn concat_tables(inputs: &[&Path]) -> io::Result<(String, usize)> {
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
                return Err(refuse(format!(
                    "{}:1: header '{header}' differs from {}'s '{h}'",
                    p.display(),
                    inputs[0].display()
                )));
            }
            Some(_) => {}
        }
        rows += body.lines().count();
        merged += &body;
    }
    Ok((merged, rows))
}

/// `atomic::write_whole`, its failure naming `path`.
pub fn write_whole(path: &Path, bytes: &[u8]) -> io::Result<()> {
    super::atomic::write_whole(path, bytes)
        .map_err(|e| refuse(format!("{}: {}", path.display(), super::error_chain(&e))))
}

/// Joins the tables `inputs` (the shards of one job, in order) into `out`, written whole or not
/// at all and never over an input; the number of rows.
pub fn merge_tables(inputs: &[&Path], out: &Path) -> io::Result<usize> {
    super::output::check_file(out, inputs)?;
    let (merged, rows) = concat_tables(inputs)?;
    write_whole(out, merged.as_bytes())?;
    Ok(rows)
}
