//! Recording and replay of a run's Zenoh streams.
//!
//! - [`Recorder`]/[`read_recording`]: an MCAP file with one channel per key of the run
//!   (topic = the key relative to `{prefix}/{run_id}`, e.g. `imu/batch`), message
//!   encoding `protobuf`, and the schema of each message type embedded as the schema
//!   package's `FileDescriptorSet` (what Foxglove and the `mcap` tools decode with).
//!   Payloads are stored byte for byte as they came off the wire.
//! - [`record::run`]: subscribes to every key of a run and writes the file.
//! - [`replay::run`]: publishes a recording's table and IMU streams into a live loop
//!   in place of table-sim and imu-emu, at full speed or paced as recorded.
//! - [`live::run`]: serves a run live over the Foxglove WebSocket protocol, on the
//!   channels of [`view`] (the gimbals as frame transforms, a model of the table, the
//!   IMU, the errors beside the predictions, the reports, the status).

pub mod live;
pub mod record;
pub mod replay;
pub mod view;

use std::collections::BTreeMap;
use std::io::{Seek, Write};

/// The process name of the recorder (its liveliness token `alive/recorder`).
pub const RECORDER: &str = "recorder";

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

/// A recording or replay failure.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("{path}: {message}")]
    File { path: String, message: String },
    #[error("mcap: {0}")]
    Mcap(#[from] mcap::McapError),
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error("{0}")]
    Other(String),
}

/// An MCAP writer with one channel per topic, created on first use.
pub struct Recorder<W: Write + Seek> {
    writer: mcap::Writer<W>,
    schemas: BTreeMap<&'static str, u16>,
    channels: BTreeMap<String, (u16, u32)>,
    prefix_and_run: String,
    /// Messages on keys outside the schema (not recorded).
    pub unknown: u64,
    pub messages: u64,
}

impl<W: Write + Seek> Recorder<W> {
    /// A recording of run `run_id` under `prefix`; the run's identity goes into an MCAP
    /// metadata record named `sinsbench`.
    pub fn new(out: W, prefix: &str, run_id: &str) -> Result<Self, RecordError> {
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

    /// Writes the payload received on `key` at wall-clock `log_time_ns`. Returns
    /// whether it was recorded (a key outside the run or the schema is counted only).
    pub fn write(
        &mut self,
        key: &str,
        payload: &[u8],
        log_time_ns: u64,
    ) -> Result<bool, RecordError> {
        let Some(topic) = key.strip_prefix(&self.prefix_and_run) else {
            self.unknown += 1;
            return Ok(false);
        };
        let Some(ty) = message_type(topic) else {
            self.unknown += 1;
            return Ok(false);
        };
        let (channel_id, sequence) = match self.channels.get_mut(topic) {
            Some((id, seq)) => {
                *seq += 1;
                (*id, *seq)
            }
            None => {
                let schema_id = match self.schemas.get(ty) {
                    Some(id) => *id,
                    None => {
                        let id = self.writer.add_schema(
                            ty,
                            "protobuf",
                            sinsbench_proto::FILE_DESCRIPTOR_SET,
                        )?;
                        self.schemas.insert(ty, id);
                        id
                    }
                };
                let meta = BTreeMap::from([("zenoh_key".to_string(), key.to_string())]);
                let id = self
                    .writer
                    .add_channel(schema_id, topic, "protobuf", &meta)?;
                self.channels.insert(topic.to_string(), (id, 0));
                (id, 0)
            }
        };
        self.writer.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id,
                sequence,
                log_time: log_time_ns,
                publish_time: log_time_ns,
            },
            payload,
        )?;
        self.messages += 1;
        Ok(true)
    }

    /// Writes a message of the Foxglove view ([`view::Shown`]) on its own topic (`/tf`,
    /// `/imu`, ...), with Foxglove's schema or the view's own (protobuf): a recording
    /// shows in Foxglove as the live view does.
    pub fn write_view(&mut self, shown: &view::Shown, log_time_ns: u64) -> Result<(), RecordError> {
        use foxglove::Encode;
        use view::Shown;
        fn parts<T: Encode>(m: &T) -> Result<(foxglove::Schema, Vec<u8>), RecordError> {
            let schema = T::get_schema()
                .ok_or_else(|| RecordError::Other("a view message without a schema".into()))?;
            let mut buf = Vec::new();
            m.encode(&mut buf)
                .map_err(|e| RecordError::Other(format!("encoding {}: {e}", schema.name)))?;
            Ok((schema, buf))
        }
        let (schema, payload) = match shown {
            Shown::Tf(m) => parts(m)?,
            Shown::Scene(m) => parts(m)?,
            Shown::Imu(m) => parts(m)?,
            Shown::Errors(m) => parts(m)?,
            Shown::Report(m) => parts(m)?,
            Shown::Status(m) => parts(m)?,
        };
        let topic = shown.topic();
        let (channel_id, sequence) = match self.channels.get_mut(topic) {
            Some((id, seq)) => {
                *seq += 1;
                (*id, *seq)
            }
            None => {
                let schema_id =
                    self.writer
                        .add_schema(&schema.name, &schema.encoding, &schema.data)?;
                let id = self
                    .writer
                    .add_channel(schema_id, topic, "protobuf", &BTreeMap::new())?;
                self.channels.insert(topic.to_string(), (id, 0));
                (id, 0)
            }
        };
        self.writer.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id,
                sequence,
                log_time: log_time_ns,
                publish_time: log_time_ns,
            },
            &payload,
        )?;
        Ok(())
    }

    /// Writes the summary and closes the file.
    pub fn finish(mut self) -> Result<(), RecordError> {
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

/// Reads a recording made by [`Recorder`] (or any MCAP file whose topics are keys of a
/// run relative to its prefix and run id).
pub fn read_recording(bytes: &[u8]) -> Result<Recording, RecordError> {
    let mut rec = Recording::default();
    for m in mcap::MessageStream::new(bytes)? {
        let m = m?;
        // The Foxglove view's channels (`/tf`, ...) are for display, not the run.
        if view::TOPICS.contains(&m.channel.topic.as_str()) {
            continue;
        }
        if let Some(s) = &m.channel.schema
            && (s.encoding != "protobuf" || message_type(&m.channel.topic) != Some(s.name.as_str()))
        {
            return Err(RecordError::Other(format!(
                "channel {}: schema {} ({}) is not the sinsbench type of that topic",
                m.channel.topic, s.name, s.encoding
            )));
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
        assert_eq!(r.unknown, 2);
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
    }
}
