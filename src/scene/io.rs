//! Scene sets as MCAP files: one JSON message per sample on `SAMPLE_TOPIC`, with its JSON
//! Schema, plus Foxglove visual topics so a set opens in Foxglove with something to see.
//!
//! Reading streams: memory holds one chunk and one sample, never the file.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufReader, Write};
use std::path::{Path, PathBuf};

use super::foxglove;
use super::model::Sample;
use crate::util::AtomicFile;

pub const SAMPLE_TOPIC: &str = "/feasibleflow/sample";
pub const SAMPLE_SCHEMA: &str = "feasibleflow.Sample";
pub const SCENE_TOPIC: &str = "/foxglove/scene";
pub const TF_TOPIC: &str = "/tf";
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
}

/// Writes a scene set; the file appears only when `finish` succeeds.
pub struct SceneWriter {
    writer: Option<mcap::Writer<AtomicFile>>,
    path: PathBuf,
    sample_channel: u16,
    scene_channel: u16,
    tf_channel: u16,
    count: u64,
}

impl SceneWriter {
    /// `metadata` is stored as an MCAP metadata record named `feasibleflow` (generator, seed, ...).
    pub fn create(path: impl AsRef<Path>, metadata: &BTreeMap<String, String>) -> Result<Self, SceneIoError> {
        let path = path.as_ref().to_path_buf();
        let err = |e: &dyn std::fmt::Display| SceneIoError::Io { path: path.clone(), msg: e.to_string() };
        let file = AtomicFile::create(&path).map_err(|e| err(&e))?;
        let mut w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            // Level 1: sets are JSON; higher levels cost several times the time for ~10% size.
            .compression_level(1)
            .profile("")
            .create(file)
            .map_err(|e| err(&e))?;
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
        Ok(Self { writer: Some(w), path, sample_channel, scene_channel, tf_channel, count: 0 })
    }

    /// Appends one sample (validated first) and its Foxglove view.
    pub fn write(&mut self, sample: &Sample) -> Result<(), SceneIoError> {
        let index = self.count as usize;
        sample.validate().map_err(|e| SceneIoError::Sample { path: self.path.clone(), index, msg: e.to_string() })?;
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
                .map_err(|e| SceneIoError::Io { path: path.clone(), msg: e.to_string() })?;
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
        let mut w = self.writer.take().expect("finished once");
        let err = |e: &dyn std::fmt::Display| SceneIoError::Io { path: self.path.clone(), msg: e.to_string() };
        w.finish().map_err(|e| err(&e))?;
        let mut file = w.into_inner();
        file.flush().map_err(|e| err(&e))?;
        file.commit().map_err(|e| err(&e))?;
        Ok(self.count as usize)
    }
}

/// Streams the samples of a set in file order.
pub struct SceneReader {
    inner: mcap::io::MessageReader<BufReader<File>>,
    path: PathBuf,
    index: usize,
    failed: bool,
}

impl SceneReader {
    pub fn open(path: impl AsRef<Path>) -> Result<Self, SceneIoError> {
        let path = path.as_ref().to_path_buf();
        let f = File::open(&path).map_err(|e| SceneIoError::Io { path: path.clone(), msg: e.to_string() })?;
        Ok(Self {
            inner: mcap::io::MessageReader::new(BufReader::with_capacity(1 << 20, f)),
            path,
            index: 0,
            failed: false,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Iterator for SceneReader {
    type Item = Result<Sample, SceneIoError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed {
            return None;
        }
        for msg in self.inner.by_ref() {
            let msg = match msg {
                Ok(m) => m,
                Err(e) => {
                    self.failed = true;
                    return Some(Err(SceneIoError::Mcap { path: self.path.clone(), msg: e.to_string() }));
                }
            };
            if msg.channel.topic != SAMPLE_TOPIC {
                continue;
            }
            let index = self.index;
            self.index += 1;
            let parsed = serde_json::from_slice::<Sample>(&msg.data)
                .map_err(|e| e.to_string())
                .and_then(|s| s.validate().map(|_| s).map_err(|e| e.to_string()));
            return Some(parsed.map_err(|msg| {
                self.failed = true;
                SceneIoError::Sample { path: self.path.clone(), index, msg }
            }));
        }
        None
    }
}

/// Reads a whole set (for commands that need random access to a modest set).
pub fn read_all(path: impl AsRef<Path>) -> Result<Vec<Sample>, SceneIoError> {
    SceneReader::open(path)?.collect()
}
