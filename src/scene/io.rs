//! Scene sets as MCAP files: one JSON message per sample on `SAMPLE_TOPIC`, with its JSON
//! Schema, plus Foxglove visual topics so a set opens in Foxglove with something to see.
//!
//! Reading streams: memory holds one chunk and one sample, never the file.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufReader, Write};
use std::path::{Path, PathBuf};

use super::foxglove;
use super::sample::Sample;
use crate::util::AtomicFile;

pub const SAMPLE_TOPIC: &str = "/feasibleflow/sample";
pub const SAMPLE_SCHEMA: &str = "feasibleflow.Sample";
pub const SCENE_TOPIC: &str = "/foxglove/scene";
pub const TF_TOPIC: &str = "/tf";
/// The metadata key a shard's set carries (`I/N`, as `--shard` gave it); `merge` checks and
/// removes it.
pub const SHARD_KEY: &str = "shard";
/// The metadata key of a shard's job identity (`util::shard::JobId`), which `merge` checks and
/// removes.
pub const JOB_KEY: &str = "job";
/// Samples are laid out one second apart on the log timeline.
pub const SAMPLE_SPACING_NS: u64 = 1_000_000_000;

pub const SAMPLE_SCHEMA_JSON: &str = include_str!("../../assets/schemas/feasibleflow.Sample.json");

#[derive(Debug, thiserror::Error)]
pub enum SceneIoError {
    #[error("{path}: {msg}")]
    Io { path: PathBuf, msg: String },
    #[error("{path}: not a readable MCAP scene set ({msg})")]
    Mcap { path: PathBuf, msg: String },
    #[error("{path}: sample {index}: {msg}")]
    Sample { path: PathBuf, index: usize, msg: String },
    #[error("{path}: not a feasibleflow scene set: an MCAP file without the {SAMPLE_TOPIC} topic (topics: {topics})")]
    NotASceneSet { path: PathBuf, topics: String },
    /// What `merge_sets` refuses: inputs that are not the shards of one job in order, or an
    /// output that would overwrite an input.
    #[error("{0}")]
    Merge(String),
}

/// Writes a scene set; the file appears only when `finish` succeeds.
pub struct SceneWriter {
    writer: Option<mcap::Writer<AtomicFile>>,
    path: PathBuf,
    sample_channel: u16,
    scene_channel: u16,
    tf_channel: u16,
    count: u64,
    /// Every token written, with its sample's index: tokens are unique within a set.
    tokens: std::collections::HashMap<String, usize>,
}

impl SceneWriter {
    /// `metadata` is stored as an MCAP metadata record named `feasibleflow` (generator, seed, ...).
    pub fn create(path: impl AsRef<Path>, metadata: &BTreeMap<String, String>) -> Result<Self, SceneIoError> {
        let path = path.as_ref().to_path_buf();
        let err = |e: &dyn std::error::Error| SceneIoError::Io { path: path.clone(), msg: crate::util::error_chain(e) };
        let mut w = create_mcap(&path)?;
        let none = BTreeMap::new();
        let s = w.add_schema(SAMPLE_SCHEMA, "jsonschema", SAMPLE_SCHEMA_JSON.as_bytes()).map_err(|e| err(&e))?;
        let sample_channel = w.add_channel(s, SAMPLE_TOPIC, "json", &none).map_err(|e| err(&e))?;
        let s = w
            .add_schema("foxglove.SceneUpdate", "jsonschema", foxglove::SCENE_UPDATE_SCHEMA.as_bytes())
            .map_err(|e| err(&e))?;
        let scene_channel = w.add_channel(s, SCENE_TOPIC, "json", &none).map_err(|e| err(&e))?;
        let s = w
            .add_schema("foxglove.FrameTransform", "jsonschema", foxglove::FRAME_TRANSFORM_SCHEMA.as_bytes())
            .map_err(|e| err(&e))?;
        let tf_channel = w.add_channel(s, TF_TOPIC, "json", &none).map_err(|e| err(&e))?;
        w.write_metadata(&mcap::records::Metadata { name: "feasibleflow".into(), metadata: metadata.clone() })
            .map_err(|e| err(&e))?;
        Ok(Self {
            writer: Some(w),
            path,
            sample_channel,
            scene_channel,
            tf_channel,
            count: 0,
            tokens: Default::default(),
        })
    }

    /// Appends one sample (validated first) and its Foxglove view.
    pub fn write(&mut self, sample: &Sample) -> Result<(), SceneIoError> {
        let index = self.count as usize;
        sample.validate().map_err(|e| SceneIoError::Sample { path: self.path.clone(), index, msg: e.to_string() })?;
        if let Some(msg) = repeated_token(&mut self.tokens, &sample.token, index) {
            return Err(SceneIoError::Sample { path: self.path.clone(), index, msg });
        }
        let t = self.count * SAMPLE_SPACING_NS;
        let json = serde_json::to_vec(sample).expect("samples serialize");
        let scene = serde_json::to_vec(&foxglove::scene_update(sample, t)).expect("scene updates serialize");
        let tf = serde_json::to_vec(&foxglove::frame_transform(t)).expect("transforms serialize");
        let path = &self.path;
        let w = self.writer.as_mut().expect("not finished");
        for (channel, data) in [(self.tf_channel, &tf), (self.scene_channel, &scene), (self.sample_channel, &json)] {
            let header = mcap::records::MessageHeader {
                channel_id: channel,
                sequence: self.count as u32,
                log_time: t,
                publish_time: t,
            };
            w.write_to_known_channel(&header, data)
                .map_err(|e| SceneIoError::Io { path: path.clone(), msg: crate::util::error_chain(&e) })?;
        }
        self.count += 1;
        Ok(())
    }

    pub fn len(&self) -> usize {
        self.count as usize
    }

    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Writes the summary and renames the file into place.
    pub fn finish(mut self) -> Result<usize, SceneIoError> {
        finish_mcap(self.writer.take().expect("finished once"), &self.path)?;
        Ok(self.count as usize)
    }
}

/// Records `token` as sample `index`'s; the refusal when an earlier sample has it already.
fn repeated_token(seen: &mut std::collections::HashMap<String, usize>, token: &str, index: usize) -> Option<String> {
    match seen.insert(token.to_owned(), index) {
        Some(first) => {
            Some(format!("token '{token}' is sample {first}'s too; tokens are unique within a set (docs/FORMAT.md)"))
        }
        None => None,
    }
}

/// An MCAP file under a temporary name, as every set is written: zstd chunks, no profile.
pub(crate) fn create_mcap(path: &Path) -> Result<mcap::Writer<AtomicFile>, SceneIoError> {
    let err =
        |e: &dyn std::error::Error| SceneIoError::Io { path: path.to_path_buf(), msg: crate::util::error_chain(e) };
    let file = AtomicFile::create(path).map_err(|e| err(&e))?;
    mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        // Level 1: sets are JSON; higher levels cost several times the time for ~10% size.
        .compression_level(1)
        .profile("")
        .create(file)
        .map_err(|e| err(&e))
}

/// Writes the summary and renames the file into place.
pub(crate) fn finish_mcap(mut w: mcap::Writer<AtomicFile>, path: &Path) -> Result<(), SceneIoError> {
    let err =
        |e: &dyn std::error::Error| SceneIoError::Io { path: path.to_path_buf(), msg: crate::util::error_chain(e) };
    w.finish().map_err(|e| err(&e))?;
    let mut file = w.into_inner();
    file.flush().map_err(|e| err(&e))?;
    file.commit().map_err(|e| err(&e))
}

/// Streams the samples of a set in file order. `open` reads the file's summary first (the
/// footer and summary section at its end, a few kB): a file that is truncated, not MCAP, or an
/// MCAP without the sample topic is refused there, before any work, and the sample count and
/// the producer's metadata are known from the start. (An MCAP file written without a summary,
/// by another tool, is counted by a first pass over its messages.)
pub struct SceneReader {
    inner: mcap::io::MessageReader<BufReader<File>>,
    path: PathBuf,
    index: usize,
    failed: bool,
    len: usize,
    /// Whether `len` comes from the file's summary (then the messages must number as many).
    counted: bool,
    /// The tokens of the samples decoded so far: a repeated one is refused.
    tokens: std::collections::HashMap<String, usize>,
    metadata: BTreeMap<String, String>,
    /// Other topics seen (for files without a summary, whose topics are learnt on the way).
    other_topics: std::collections::BTreeSet<String>,
}

/// The longest record a reader accepts, bytes: no record of a set comes near it, and a corrupt
/// length beyond it is an error instead of an allocation that aborts the process.
pub const RECORD_LIMIT: usize = 1 << 28;

/// A message reader of `f` with `RECORD_LIMIT` that checks every CRC the file carries: a chunk's
/// before any of its messages is yielded, the data section's and the summary's at their ends.
pub(crate) fn message_reader(f: File) -> mcap::io::MessageReader<BufReader<File>> {
    let options = mcap::sans_io::LinearReaderOptions::default()
        .with_record_length_limit(RECORD_LIMIT)
        .with_prevalidate_chunk_crcs(true)
        .with_validate_data_section_crc(true)
        .with_validate_summary_section_crc(true);
    mcap::io::MessageReader::new_with_options(BufReader::with_capacity(1 << 20, f), options)
}

/// The footer record (opcode, length, summary start, summary offset start, summary CRC) and the
/// closing magic: the last bytes of every MCAP file.
const FOOTER_TAIL: u64 = 1 + 8 + 8 + 8 + 4 + 8;

/// Checks the summary section's CRC (from its start up to the footer's CRC field) where the
/// file records one, before anything of the summary (such as the sample count) is believed.
fn check_summary_crc(f: &mut File, size: u64) -> std::io::Result<Result<(), String>> {
    use std::io::{Read, Seek, SeekFrom};
    if size < 8 + FOOTER_TAIL {
        return Ok(Ok(()));
    }
    let footer = size - FOOTER_TAIL;
    let mut rec = [0u8; 29];
    f.seek(SeekFrom::Start(footer))?;
    f.read_exact(&mut rec)?;
    let word = |at: usize| u64::from_le_bytes(rec[at..at + 8].try_into().expect("8 bytes"));
    let (start, saved) = (word(9), u32::from_le_bytes(rec[25..29].try_into().expect("4 bytes")));
    if start == 0 || saved == 0 || start > footer {
        // No summary, or one written without a CRC (the summary reader judges the rest).
        return Ok(Ok(()));
    }
    let mut hasher = crc32fast::Hasher::new();
    f.seek(SeekFrom::Start(start))?;
    let mut left = footer - start;
    let mut buf = vec![0u8; 1 << 16];
    while left > 0 {
        let n = left.min(buf.len() as u64) as usize;
        f.read_exact(&mut buf[..n])?;
        hasher.update(&buf[..n]);
        left -= n as u64;
    }
    // The footer's own fields up to its CRC belong to the summary's CRC.
    hasher.update(&rec[..25]);
    let calculated = hasher.finalize();
    Ok(if calculated == saved {
        Ok(())
    } else {
        Err(format!("corrupt: the summary's CRC is {saved:08x}, its bytes give {calculated:08x}"))
    })
}

/// MCAP's leading magic bytes.
const MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// The summary of an MCAP file read through seeks at its end; `None` when it has none.
fn read_summary(f: &mut File, size: u64) -> mcap::McapResult<Option<mcap::Summary>> {
    use mcap::sans_io::{SummaryReadEvent, SummaryReader, SummaryReaderOptions};
    use std::io::{Read, Seek};
    let mut reader = SummaryReader::new_with_options(
        SummaryReaderOptions::default().with_file_size(size).with_record_length_limit(RECORD_LIMIT),
    );
    while let Some(event) = reader.next_event() {
        match event? {
            SummaryReadEvent::ReadRequest(n) => {
                let read = f.read(reader.insert(n))?;
                reader.notify_read(read);
            }
            SummaryReadEvent::SeekRequest(to) => {
                let pos = f.seek(to)?;
                reader.notify_seeked(pos);
            }
        }
    }
    Ok(reader.finish())
}

/// The `feasibleflow` metadata record the summary indexes, if any.
fn read_metadata(f: &mut File, summary: &mcap::Summary) -> mcap::McapResult<BTreeMap<String, String>> {
    use std::io::{Read, Seek, SeekFrom};
    let Some(index) = summary.metadata_indexes.iter().find(|m| m.name == "feasibleflow") else {
        return Ok(BTreeMap::new());
    };
    // Opcode (1 byte) and record length (8 bytes) precede the record body.
    let body_len = index.length.checked_sub(9).ok_or(mcap::McapError::BadIndex)?;
    f.seek(SeekFrom::Start(index.offset + 9))?;
    let mut body = Vec::new();
    f.take(body_len).read_to_end(&mut body)?;
    match mcap::parse_record(mcap::records::op::METADATA, &body)? {
        mcap::records::Record::Metadata(m) => Ok(m.metadata),
        _ => Err(mcap::McapError::BadIndex),
    }
}

impl SceneReader {
    pub fn open(path: impl AsRef<Path>) -> Result<Self, SceneIoError> {
        use std::io::{Read, Seek};
        let path = path.as_ref().to_path_buf();
        let io = |msg: String| SceneIoError::Io { path: path.clone(), msg };
        let mcap =
            |e: &dyn std::error::Error| SceneIoError::Mcap { path: path.clone(), msg: crate::util::error_chain(e) };
        // Its summary is read from its end first: a pipe cannot be read that way (and a FIFO
        // is looked at before it is opened, which would wait for a writer).
        let seekable = |m: &std::fs::Metadata| match m {
            m if m.is_dir() => Err(io("is a directory, not a scene set".into())),
            m if !m.is_file() => {
                Err(io("not a regular file: a scene set must be a seekable file, not a pipe, FIFO or device".into()))
            }
            _ => Ok(()),
        };
        seekable(&std::fs::metadata(&path).map_err(|e| io(e.to_string()))?)?;
        let mut f = File::open(&path).map_err(|e| io(e.to_string()))?;
        let size = f.metadata().map_err(|e| io(e.to_string()))?;
        seekable(&size)?;
        let mut magic = [0u8; 8];
        if f.read_exact(&mut magic).is_err() || magic != MAGIC {
            return Err(SceneIoError::Mcap { path: path.clone(), msg: "not an MCAP file".into() });
        }
        match check_summary_crc(&mut f, size.len()) {
            Ok(Ok(())) => {}
            Ok(Err(msg)) => return Err(SceneIoError::Mcap { path: path.clone(), msg }),
            Err(e) => return Err(mcap(&e)),
        }
        let summary = read_summary(&mut f, size.len()).map_err(|e| match e {
            mcap::McapError::BadMagic | mcap::McapError::BadFooter | mcap::McapError::UnexpectedEof => {
                SceneIoError::Mcap { path: path.clone(), msg: "truncated: the MCAP footer is missing".into() }
            }
            e => mcap(&e),
        })?;
        let (mut len, mut metadata) = (None, BTreeMap::new());
        if let Some(summary) = &summary {
            let ids: Vec<u16> = summary.channels.values().filter(|c| c.topic == SAMPLE_TOPIC).map(|c| c.id).collect();
            if ids.is_empty() {
                let mut topics: Vec<&str> = summary.channels.values().map(|c| c.topic.as_str()).collect();
                topics.sort();
                return Err(SceneIoError::NotASceneSet { path, topics: topics.join(", ") });
            }
            len = summary
                .stats
                .as_ref()
                .map(|s| ids.iter().map(|id| s.channel_message_counts.get(id).copied().unwrap_or(0) as usize).sum());
            metadata = read_metadata(&mut f, summary).map_err(|e| mcap(&e))?;
        }
        f.rewind().map_err(|e| io(e.to_string()))?;
        let counted = len.is_some();
        let reader = |f: File, len: usize, metadata: BTreeMap<String, String>| Self {
            inner: message_reader(f),
            path: path.clone(),
            index: 0,
            failed: false,
            len,
            counted,
            tokens: Default::default(),
            metadata,
            other_topics: Default::default(),
        };
        let len = match len {
            Some(n) => n,
            None => {
                let again = f.try_clone().map_err(|e| io(e.to_string()))?;
                let mut first = reader(again, 0, BTreeMap::new());
                let n = first.skip_samples(usize::MAX)?;
                f.rewind().map_err(|e| io(e.to_string()))?;
                n
            }
        };
        Ok(reader(f, len, metadata))
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Samples in the set (all of them, however many were read already).
    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The producer's metadata record (`generator`, `seed`, ...); empty when there is none.
    pub fn metadata(&self) -> &BTreeMap<String, String> {
        &self.metadata
    }

    /// The next sample message's raw JSON, not decoded.
    fn next_message(&mut self) -> Option<Result<Vec<u8>, SceneIoError>> {
        if self.failed {
            return None;
        }
        for msg in self.inner.by_ref() {
            let msg = match msg {
                Ok(m) => m,
                Err(e) => {
                    self.failed = true;
                    let msg = crate::util::error_chain(&e);
                    return Some(Err(SceneIoError::Mcap { path: self.path.clone(), msg }));
                }
            };
            if msg.channel.topic != SAMPLE_TOPIC {
                if self.index == 0 && !self.other_topics.contains(&msg.channel.topic) {
                    self.other_topics.insert(msg.channel.topic.clone());
                }
                continue;
            }
            self.index += 1;
            return Some(Ok(msg.data.into_owned()));
        }
        if self.index == 0 && !self.other_topics.is_empty() {
            self.failed = true;
            let topics = self.other_topics.iter().cloned().collect::<Vec<_>>().join(", ");
            return Some(Err(SceneIoError::NotASceneSet { path: self.path.clone(), topics }));
        }
        if self.counted && self.index != self.len {
            // Every command counts samples by the summary: a file that holds another number
            // is refused by whichever reader gets to its end, not read in part.
            self.failed = true;
            let msg = format!("corrupt: its summary counts {} samples, its messages {}", self.len, self.index);
            return Some(Err(SceneIoError::Mcap { path: self.path.clone(), msg }));
        }
        None
    }

    /// Passes over up to `n` samples without decoding them; returns how many there were.
    pub fn skip_samples(&mut self, n: usize) -> Result<usize, SceneIoError> {
        for k in 0..n {
            match self.next_message() {
                Some(Ok(_)) => {}
                Some(Err(e)) => return Err(e),
                None => return Ok(k),
            }
        }
        Ok(n)
    }
}

impl SceneReader {
    /// Reads past the samples not yet read (without decoding them), so that a command that
    /// needed only some of them still refuses a file whose messages its summary miscounts, as
    /// a command that reads every sample does.
    pub fn check_rest(&mut self) -> Result<(), SceneIoError> {
        self.skip_samples(usize::MAX).map(|_| ())
    }
}

impl Iterator for SceneReader {
    type Item = Result<Sample, SceneIoError>;

    fn next(&mut self) -> Option<Self::Item> {
        let data = match self.next_message()? {
            Ok(d) => d,
            Err(e) => return Some(Err(e)),
        };
        let index = self.index - 1;
        let tokens = &mut self.tokens;
        let parsed = serde_json::from_slice::<Sample>(&data)
            .map_err(|e| e.to_string())
            .and_then(|s| s.validate().map(|_| s).map_err(|e| e.to_string()))
            .and_then(|s| repeated_token(tokens, &s.token, index).map_or(Ok(s), Err));
        Some(parsed.map_err(|msg| {
            self.failed = true;
            SceneIoError::Sample { path: self.path.clone(), index, msg }
        }))
    }
}

/// Adds shard `shard`'s identity to a set's metadata `meta` (`SHARD_KEY`, and `JOB_KEY`: the
/// job of `command` with `meta` as its options and `inputs`' bytes), for `merge`; a whole run's
/// metadata is left as it is.
pub fn stamp_shard(
    meta: &mut BTreeMap<String, String>,
    command: &str,
    shard: crate::util::shard::Shard,
    inputs: &[PathBuf],
) -> std::io::Result<()> {
    if shard.is_whole() {
        return Ok(());
    }
    let mut job = meta.iter().fold(crate::util::shard::JobId::new(command), |id, (k, v)| id.option(k, v));
    for f in inputs {
        job = job.input(f)?;
    }
    meta.insert(SHARD_KEY.to_owned(), shard.to_string());
    meta.insert(JOB_KEY.to_owned(), job.hex());
    Ok(())
}

/// Reads a whole set (for commands that need random access to a modest set).
pub fn read_all(path: impl AsRef<Path>) -> Result<Vec<Sample>, SceneIoError> {
    SceneReader::open(path)?.collect()
}

/// The merged set's metadata: the shards' common metadata without the shard identity, after
/// checking that input k is shard k/N of one job.
fn merged_metadata(readers: &[SceneReader]) -> Result<BTreeMap<String, String>, SceneIoError> {
    use crate::util::merge::check_shards;
    use crate::util::shard::Shard;
    let refuse = |e: std::io::Error| SceneIoError::Merge(crate::util::error_chain(&e));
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
            Some(spec) => Some(spec.parse::<Shard>().map_err(|e| SceneIoError::Io {
                path: r.path().to_path_buf(),
                msg: format!("metadata 'shard': {e}"),
            })?),
        };
        ids.push((r.path(), shard, None));
    }
    check_shards(&ids).map_err(refuse)?;
    let job = strip(first);
    for r in &readers[1..] {
        let m = strip(r);
        if let Some(key) = job.keys().chain(m.keys()).find(|key| job.get(*key) != m.get(*key)) {
            return Err(SceneIoError::Merge(format!(
                "{}: not a shard of the same job as {} (their '{key}' differs)",
                r.path().display(),
                first.path().display()
            )));
        }
    }
    let jobs: Vec<_> = readers.iter().map(|r| (r.path(), r.metadata().get(JOB_KEY).map(String::as_str))).collect();
    let ids: Vec<_> = ids.iter().zip(&jobs).map(|((p, s, _), (_, j))| (*p, *s, *j)).collect();
    check_shards(&ids).map_err(refuse)?;
    Ok(job)
}

/// Joins the scene sets `inputs` (the shards of one job, in order: `util::shard`) into `out`,
/// exactly the single run's set, written whole or not at all and never over an input; the
/// number of samples. `on_sample(written, total)` follows the copying.
pub fn merge_sets(
    inputs: &[&Path],
    out: &Path,
    mut on_sample: impl FnMut(usize, usize),
) -> Result<usize, SceneIoError> {
    crate::util::output::check_file(out, inputs).map_err(|e| SceneIoError::Merge(crate::util::error_chain(&e)))?;
    let readers: Vec<SceneReader> = inputs.iter().map(SceneReader::open).collect::<Result<_, _>>()?;
    let meta = merged_metadata(&readers)?;
    let total: usize = readers.iter().map(SceneReader::len).sum();
    let mut writer = SceneWriter::create(out, &meta)?;
    let mut written = 0;
    for reader in readers {
        for sample in reader {
            writer.write(&sample?)?;
            written += 1;
            on_sample(written, total);
        }
    }
    writer.finish()
}
