//! A scene set's own messages with extra topics beside them: `render --model --mcap` copies the
//! rendered samples' messages (sample, Foxglove scene, transform) and adds, per sample, messages
//! on topics of its own (the feasibility fields as `foxglove.Grid`, the candidates), so
//! Foxglove shows them over the scene. The copy is itself a scene set (its `/feasibleflow/sample`
//! topic intact). Written under a temporary name; the file appears only on `finish`.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use super::io::{SAMPLE_TOPIC, SceneIoError, create_mcap, finish_mcap};
use crate::util::AtomicFile;

/// A topic the overlay adds: (topic, schema name, JSON Schema).
#[derive(Clone, Copy, Debug)]
pub struct ExtraTopic {
    pub topic: &'static str,
    pub schema: &'static str,
    pub schema_json: &'static str,
}

pub struct OverlayWriter {
    input: mcap::io::MessageReader<BufReader<File>>,
    input_path: PathBuf,
    writer: Option<mcap::Writer<AtomicFile>>,
    path: PathBuf,
    /// Input channel id -> output channel id.
    copied: HashMap<u16, u16>,
    /// Extra topic -> (output channel id, next sequence number).
    extra: HashMap<&'static str, (u16, u32)>,
    /// Sample messages of the input passed so far.
    samples_seen: usize,
}

impl OverlayWriter {
    /// Opens `input` (a scene set) for copying and creates `out` (under a temporary name) with
    /// the input's metadata record and the channels of `extra`.
    pub fn create(
        out: &Path,
        input: &Path,
        metadata: &BTreeMap<String, String>,
        extra: &[ExtraTopic],
    ) -> Result<Self, SceneIoError> {
        let in_err = |e: &dyn std::error::Error| SceneIoError::Io {
            path: input.to_path_buf(),
            msg: crate::util::error_chain(e),
        };
        let err =
            |e: &dyn std::error::Error| SceneIoError::Io { path: out.to_path_buf(), msg: crate::util::error_chain(e) };
        let f = File::open(input).map_err(|e| in_err(&e))?;
        let reader = super::io::message_reader(f);
        let mut w = create_mcap(out)?;
        let none = BTreeMap::new();
        let mut channels = HashMap::new();
        for x in extra {
            let s = w.add_schema(x.schema, "jsonschema", x.schema_json.as_bytes()).map_err(|e| err(&e))?;
            let c = w.add_channel(s, x.topic, "json", &none).map_err(|e| err(&e))?;
            channels.insert(x.topic, (c, 0));
        }
        w.write_metadata(&mcap::records::Metadata { name: "feasibleflow".into(), metadata: metadata.clone() })
            .map_err(|e| err(&e))?;
        Ok(Self {
            input: reader,
            input_path: input.to_path_buf(),
            writer: Some(w),
            path: out.to_path_buf(),
            copied: HashMap::new(),
            extra: channels,
            samples_seen: 0,
        })
    }

    fn out_err(&self, e: &dyn std::error::Error) -> SceneIoError {
        SceneIoError::Io { path: self.path.clone(), msg: crate::util::error_chain(e) }
    }

    /// Copies the messages of sample `index` of the input (those logged since the previous
    /// sample message, and the sample message itself), skipping the samples before it; returns
    /// the sample's log time. Samples must come in increasing order.
    pub fn copy_sample(&mut self, index: usize) -> Result<u64, SceneIoError> {
        assert!(index >= self.samples_seen, "samples are copied in set order");
        let mut group: Vec<(u16, u32, u64, u64, Vec<u8>)> = Vec::new();
        loop {
            let msg = match self.input.next() {
                Some(Ok(m)) => m,
                Some(Err(e)) => {
                    return Err(SceneIoError::Mcap {
                        path: self.input_path.clone(),
                        msg: crate::util::error_chain(&e),
                    });
                }
                None => {
                    return Err(SceneIoError::Mcap {
                        path: self.input_path.clone(),
                        msg: format!("the set ends before sample {index}"),
                    });
                }
            };
            let wanted = self.samples_seen == index;
            if wanted {
                let id = match self.copied.get(&msg.channel.id) {
                    Some(&id) => id,
                    None => {
                        let w = self.writer.as_mut().expect("not finished");
                        let schema = match &msg.channel.schema {
                            Some(s) => w.add_schema(&s.name, &s.encoding, &s.data),
                            None => Ok(0),
                        };
                        let id = schema
                            .and_then(|s| {
                                w.add_channel(
                                    s,
                                    &msg.channel.topic,
                                    &msg.channel.message_encoding,
                                    &msg.channel.metadata,
                                )
                            })
                            .map_err(|e| self.out_err(&e))?;
                        self.copied.insert(msg.channel.id, id);
                        id
                    }
                };
                group.push((id, msg.sequence, msg.log_time, msg.publish_time, msg.data.into_owned()));
            }
            if msg.channel.topic == SAMPLE_TOPIC {
                self.samples_seen += 1;
                if wanted {
                    let t = msg.log_time;
                    for (channel_id, sequence, log_time, publish_time, data) in group {
                        let header = mcap::records::MessageHeader { channel_id, sequence, log_time, publish_time };
                        let w = self.writer.as_mut().expect("not finished");
                        if let Err(e) = w.write_to_known_channel(&header, &data) {
                            return Err(self.out_err(&e));
                        }
                    }
                    return Ok(t);
                }
            }
        }
    }

    /// Appends one message (JSON) on an extra topic at `t_ns`.
    pub fn write(&mut self, topic: &str, t_ns: u64, data: &[u8]) -> Result<(), SceneIoError> {
        let (channel_id, sequence) = self
            .extra
            .get_mut(topic)
            .map(|c| {
                c.1 += 1;
                (c.0, c.1 - 1)
            })
            .unwrap_or_else(|| panic!("{topic} is one of the overlay's topics"));
        let header = mcap::records::MessageHeader { channel_id, sequence, log_time: t_ns, publish_time: t_ns };
        let w = self.writer.as_mut().expect("not finished");
        if let Err(e) = w.write_to_known_channel(&header, data) {
            return Err(self.out_err(&e));
        }
        Ok(())
    }

    /// Writes the summary and renames the file into place.
    pub fn finish(mut self) -> Result<(), SceneIoError> {
        finish_mcap(self.writer.take().expect("finished once"), &self.path)
    }
}
