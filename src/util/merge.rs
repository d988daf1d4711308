//! Joining the outputs of a sharded job (`util::shard`) back into the single run's: the check
//! that the inputs are the N shards of one job in order, and the concatenation of tables. Scene
//! sets are joined by `scene::io::merge_sets`, render directories by `render::bulk::merge_renders`.

use std::io::{self, Read};
use std::path::Path;

use super::csv::read_table;
use super::shard::{Shard, Stamp, body_digest, parse_table_line};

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

/// A table as `merge` reads it: the stamp of its first line (a shard's), the bytes after that
/// line (what the stamp's digest covers), its header line and its rows (as written, each
/// ending in a newline).
pub struct ShardTable {
    pub stamp: Option<Stamp>,
    pub body: String,
    pub header: String,
    pub rows: String,
}

impl ShardTable {
    pub fn read(path: &Path) -> io::Result<Self> {
        let text = read_table(path).map_err(|e| refuse(e.to_string()))?;
        let mut text = text.strip_prefix('\u{feff}').unwrap_or(&text);
        let mut stamp = None;
        if let Some((first, rest)) = text.split_once('\n')
            && let Some(parsed) = parse_table_line(first)
        {
            stamp = Some(parsed.map_err(|e| refuse(format!("{}:1: {e}", path.display())))?);
            text = rest;
        }
        let body = text.to_owned();
        let (header, rows) = text.split_once('\n').unwrap_or((text, ""));
        let mut rows = rows.to_owned();
        if !rows.is_empty() && !rows.ends_with('\n') {
            rows.push('\n');
        }
        Ok(Self { stamp, body, header: header.trim_end_matches('\r').to_owned(), rows })
    }

    /// Checks that the body holds what the stamp says it held when written: as many rows, and
    /// the same digest over the body and `images` (a render's, by name in order; none for a
    /// table).
    pub fn check_body<'a>(
        &self,
        path: &Path,
        images: impl IntoIterator<Item = (&'a str, &'a [u8])>,
        image_count: Option<usize>,
    ) -> io::Result<()> {
        let Some(stamp) = &self.stamp else { return Ok(()) };
        let rows = self.rows.lines().count();
        if rows != stamp.rows {
            return Err(refuse(format!(
                "{}: holds {rows} rows, but its shard wrote {}: changed since (run that shard again)",
                path.display(),
                stamp.rows
            )));
        }
        if stamp.images != image_count {
            return Err(refuse(format!(
                "{}: beside {} images, but its shard wrote {}: changed since (run that shard again)",
                path.display(),
                image_count.map_or("no".to_owned(), |k| k.to_string()),
                stamp.images.map_or("none".to_owned(), |k| k.to_string())
            )));
        }
        if body_digest(self.body.as_bytes(), images) != stamp.digest {
            return Err(refuse(format!(
                "{}: its content is not what its shard wrote (digest {}): changed since (run that shard again)",
                path.display(),
                stamp.digest
            )));
        }
        Ok(())
    }
}

/// The inputs must be the shards of one job in order and their headers agree; the merged text
/// is one header and every input's rows in order, with the number of rows. `tables`: the inputs
/// are tables whose bodies are checked against their stamps here (a render's index is checked
/// with its images by `merge_renders`).
pub fn concat_tables(inputs: &[&Path], tables: bool) -> io::Result<(String, usize)> {
    let read: Vec<ShardTable> = inputs.iter().map(|p| ShardTable::read(p)).collect::<Result<_, _>>()?;
    let ids: Vec<_> = inputs
        .iter()
        .zip(&read)
        .map(|(p, t)| (*p, t.stamp.as_ref().map(|s| s.shard), t.stamp.as_ref().map(|s| s.job.as_str())))
        .collect();
    check_shards(&ids)?;
    let mut merged = String::new();
    let mut rows = 0;
    let mut first_header: Option<&str> = None;
    for (p, t) in inputs.iter().zip(&read) {
        if tables {
            t.check_body(p, [], None)?;
        }
        match first_header {
            None => {
                merged = format!("{}\n", t.header);
                first_header = Some(&t.header);
            }
            Some(h) if *h != t.header => {
                return Err(refuse(format!(
                    "{}:1: header '{}' differs from {}'s '{h}'",
                    p.display(),
                    t.header,
                    inputs[0].display()
                )));
            }
            Some(_) => {}
        }
        rows += t.rows.lines().count();
        merged += &t.rows;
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
    let (merged, rows) = concat_tables(inputs, true)?;
    write_whole(out, merged.as_bytes())?;
    Ok(rows)
}
