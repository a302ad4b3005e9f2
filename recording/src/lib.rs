//! The MCAP layout of a run's recording, shared by everything that writes or reads one
//! (the recorder, the replay, the bench-log tool):
//!
//! - one channel per key of the run, its topic the key relative to `{prefix}/{run_id}`
//!   (e.g. `imu/batch`), message encoding `protobuf`, the schema of each message type
//!   embedded as the schema package's `FileDescriptorSet` (what Foxglove and the `mcap`
//!   tools decode with); payloads byte for byte as they came off the wire;
//! - the run's identity in a metadata record named `sinsbench` (`prefix`, `run_id`,
//!   `schema_package`);
//! - display channels beside them whose topics start with `/` (the live view's `/tf`,
//!   `/imu`, ...), each with its own schema, skipped when the run is read back.

use std::collections::BTreeMap;
use std::io::{Seek, Write};

/// The protobuf message type carried on a topic (a key relative to the run), or
/// `None` for a key that is not part of the schema.
pub fn message_type(topic: &str) -> Option<&'static str> {
    let parts: Vec<&str> = topic.split('/').collect();
    Some(match parts.as_slice() {
        ["table", "plan"] => "sinsbench.v1.TablePlan",
        ["table", "truth"] => "sinsbench.v1.TruthState",
        ["imu", "batch"] => "sinsbench.v1.ImuBatch",
        ["nav", _, "solution"] => "sinsbench.v1.NavSolution",
        ["nav", _, "report"] => "sinsbench.v1.ErrorReport",
        ["nav", _, "errors"] => "sinsbench.v1.ErrorSample",
        ["nav", _, "eor"] | ["eor", _] => "sinsbench.v1.EndOfRun",
        ["status", _] => "sinsbench.v1.RunStatus",
        _ => return None,
    })
}

/// The topic of the IMU batches.
pub const IMU_BATCH: &str = "imu/batch";

/// A recording that cannot be written or read.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error("mcap: {0}")]
    Mcap(#[from] mcap::McapError),
    #[error(
        "channel {topic}: schema {schema} ({encoding}) is not the sinsbench type of that topic"
    )]
    ForeignSchema {
        topic: String,
        schema: String,
        encoding: String,
    },
    #[error("display topic {0}: must start with '/'")]
    DisplayTopic(String),
}

/// A display message's schema (a channel beside the run's, e.g. Foxglove's).
pub struct DisplaySchema<'a> {
    pub name: &'a str,
    pub encoding: &'a str,
    pub data: &'a [u8],
}

/// An MCAP writer with one channel per topic, created on first use.
pub struct Recorder<W: Write + Seek> {
    writer: mcap::Writer<W>,
    schemas: BTreeMap<String, u16>,
    channels: BTreeMap<String, (u16, u32)>,
    prefix_and_run: String,
    /// Messages on keys outside the run or the schema (not recorded).
    pub unknown: u64,
    /// Messages of the run recorded.
    pub messages: u64,
}

impl<W: Write + Seek> Recorder<W> {
    /// A recording of run `run_id` under `prefix`.
    pub fn new(out: W, prefix: &str, run_id: &str) -> Result<Self, RecordingError> {
        let opts = mcap::WriteOptions::new()
            .compression(None)
            .profile("sinsbench");
        let mut writer = mcap::Writer::with_options(out, opts)?;
        writer.write_metadata(&mcap::records::Metadata {
            name: "sinsbench".into(),
            metadata: BTreeMap::from([
                ("prefix".to_string(), prefix.to_string()),
                ("run_id".to_string(), run_id.to_string()),
                ("schema_package".to_string(), "sinsbench.v1".to_string()),
            ]),
        })?;
        Ok(Self {
            writer,
            schemas: BTreeMap::new(),
            channels: BTreeMap::new(),
            prefix_and_run: format!("{prefix}/{run_id}/"),
            unknown: 0,
            messages: 0,
        })
    }

    /// The channel of `topic` and its next sequence number, the channel (and its
    /// schema) added on first use.
    fn channel(
        &mut self,
        topic: &str,
        schema: &DisplaySchema<'_>,
        meta: BTreeMap<String, String>,
    ) -> Result<(u16, u32), RecordingError> {
        if let Some((id, seq)) = self.channels.get_mut(topic) {
            *seq = seq.wrapping_add(1);
            return Ok((*id, *seq));
        }
        let schema_id = match self.schemas.get(schema.name) {
            Some(id) => *id,
            None => {
                let id = self
                    .writer
                    .add_schema(schema.name, schema.encoding, schema.data)?;
                self.schemas.insert(schema.name.to_string(), id);
                id
            }
        };
        let id = self
            .writer
            .add_channel(schema_id, topic, "protobuf", &meta)?;
        self.channels.insert(topic.to_string(), (id, 0));
        Ok((id, 0))
    }

    fn put(
        &mut self,
        (channel_id, sequence): (u16, u32),
        payload: &[u8],
        log_time_ns: u64,
    ) -> Result<(), RecordingError> {
        self.writer.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id,
                sequence,
                log_time: log_time_ns,
                publish_time: log_time_ns,
            },
            payload,
        )?;
        Ok(())
    }

    /// Writes the payload received on `key` at wall-clock `log_time_ns`. Returns
    /// whether it was recorded (a key outside the run or the schema is counted only).
    pub fn write(
        &mut self,
        key: &str,
        payload: &[u8],
        log_time_ns: u64,
    ) -> Result<bool, RecordingError> {
        let Some(topic) = key.strip_prefix(&self.prefix_and_run) else {
            self.unknown += 1;
            return Ok(false);
        };
        let Some(ty) = message_type(topic) else {
            self.unknown += 1;
            return Ok(false);
        };
        let schema = DisplaySchema {
            name: ty,
            encoding: "protobuf",
            data: sinsbench_proto::FILE_DESCRIPTOR_SET,
        };
        let meta = BTreeMap::from([("zenoh_key".to_string(), key.to_string())]);
        let ch = self.channel(topic, &schema, meta)?;
        self.put(ch, payload, log_time_ns)?;
        self.messages += 1;
        Ok(true)
    }

    /// Writes a display message on its own topic (which starts with `/`), with its
    /// own schema: a recording shows in Foxglove as the live view does.
    pub fn write_display(
        &mut self,
        topic: &str,
        schema: &DisplaySchema<'_>,
        payload: &[u8],
        log_time_ns: u64,
    ) -> Result<(), RecordingError> {
        if !topic.starts_with('/') {
            return Err(RecordingError::DisplayTopic(topic.to_string()));
        }
        let ch = self.channel(topic, schema, BTreeMap::new())?;
        self.put(ch, payload, log_time_ns)
    }

    /// Writes the summary and closes the file.
    pub fn finish(mut self) -> Result<(), RecordingError> {
        self.writer.finish()?;
        Ok(())
    }
}

/// One recorded message.
#[derive(Clone, Debug, PartialEq)]
pub struct Recorded {
    /// The key relative to the run, e.g. `imu/batch`.
    pub topic: String,
    pub log_time_ns: u64,
    pub payload: Vec<u8>,
}

/// A recording read back: the run's identity and its messages in log-time order
/// (the order of arrival at the recorder).
#[derive(Clone, Debug, Default)]
pub struct Recording {
    pub prefix: Option<String>,
    pub run_id: Option<String>,
    pub messages: Vec<Recorded>,
}

impl Recording {
    /// The payloads on `topic`, in log-time order.
    pub fn payloads<'a>(&'a self, topic: &'a str) -> impl Iterator<Item = &'a [u8]> + 'a {
        self.messages
            .iter()
            .filter(move |m| m.topic == topic)
            .map(|m| m.payload.as_slice())
    }
}

/// Reads a recording made by [`Recorder`] (or any MCAP file whose topics are keys of a
/// run relative to its prefix and run id). A channel whose schema is not the sinsbench
/// type of its topic is refused; display channels are skipped.
pub fn read_recording(bytes: &[u8]) -> Result<Recording, RecordingError> {
    let mut rec = Recording::default();
    for m in mcap::MessageStream::new(bytes)? {
        let m = m?;
        if m.channel.topic.starts_with('/') {
            continue;
        }
        if let Some(s) = &m.channel.schema
            && (s.encoding != "protobuf" || message_type(&m.channel.topic) != Some(s.name.as_str()))
        {
            return Err(RecordingError::ForeignSchema {
                topic: m.channel.topic.clone(),
                schema: s.name.clone(),
                encoding: s.encoding.clone(),
            });
        }
        rec.messages.push(Recorded {
            topic: m.channel.topic.clone(),
            log_time_ns: m.log_time,
            payload: m.data.into_owned(),
        });
    }
    // Stable: equal log times keep the file's order.
    rec.messages.sort_by_key(|m| m.log_time_ns);
    if let Some(summary) = mcap::Summary::read(bytes)? {
        for idx in &summary.metadata_indexes {
            if idx.name == "sinsbench" {
                let meta = mcap::read::metadata(bytes, idx)?;
                rec.prefix = meta.metadata.get("prefix").cloned();
                rec.run_id = meta.metadata.get("run_id").cloned();
            }
        }
    }
    Ok(rec)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_key_of_the_schema_has_its_message_type() {
        assert_eq!(message_type("imu/batch"), Some("sinsbench.v1.ImuBatch"));
        assert_eq!(
            message_type("nav/py/solution"),
            Some("sinsbench.v1.NavSolution")
        );
        assert_eq!(message_type("eor/imu-emu"), Some("sinsbench.v1.EndOfRun"));
        assert_eq!(message_type("alive/imu-emu"), None);
        assert_eq!(message_type("imu/batch/x"), None);
    }

    #[test]
    fn a_recording_round_trips_byte_for_byte_with_its_identity() {
        let mut buf = std::io::Cursor::new(Vec::new());
        let mut r = Recorder::new(&mut buf, "lab", "r1").unwrap();
        assert!(r.write("lab/r1/imu/batch", &[1, 2, 3], 10).unwrap());
        assert!(r.write("lab/r1/table/plan", &[9], 5).unwrap());
        assert!(r.write("lab/r1/imu/batch", &[], 20).unwrap());
        assert!(!r.write("lab/r2/imu/batch", &[4], 30).unwrap());
        assert!(!r.write("lab/r1/alive/x", &[4], 30).unwrap());
        let shown = DisplaySchema {
            name: "foxglove.Log",
            encoding: "protobuf",
            data: &[],
        };
        r.write_display("/log", &shown, &[8], 7).unwrap();
        assert!(r.write_display("log", &shown, &[8], 7).is_err());
        assert_eq!((r.messages, r.unknown), (3, 2));
        r.finish().unwrap();
        let rec = read_recording(buf.get_ref()).unwrap();
        assert_eq!(rec.prefix.as_deref(), Some("lab"));
        assert_eq!(rec.run_id.as_deref(), Some("r1"));
        let got: Vec<_> = rec
            .messages
            .iter()
            .map(|m| (m.topic.as_str(), m.log_time_ns, m.payload.clone()))
            .collect();
        assert_eq!(
            got,
            vec![
                ("table/plan", 5, vec![9]),
                ("imu/batch", 10, vec![1, 2, 3]),
                ("imu/batch", 20, vec![]),
            ]
        );
        assert_eq!(rec.payloads(IMU_BATCH).count(), 2);
    }

    #[test]
    fn a_channel_with_another_schema_is_refused_by_name() {
        let mut buf = std::io::Cursor::new(Vec::new());
        {
            let mut w = mcap::Writer::new(&mut buf).unwrap();
            let s = w.add_schema("other.Thing", "protobuf", &[]).unwrap();
            let c = w
                .add_channel(s, "imu/batch", "protobuf", &BTreeMap::new())
                .unwrap();
            w.write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: c,
                    sequence: 0,
                    log_time: 1,
                    publish_time: 1,
                },
                &[1],
            )
            .unwrap();
            w.finish().unwrap();
        }
        let e = read_recording(buf.get_ref()).unwrap_err().to_string();
        assert!(e.contains("imu/batch") && e.contains("other.Thing"), "{e}");
    }
}
