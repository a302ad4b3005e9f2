//! Recording, replay and the live view of a run's Zenoh streams.
//!
//! - [`record::run`]: the recorder's core ([`sinsbench_cores::record`]) under the
//!   driver, its messages written in the layout of [`sinsbench_recording`] (one channel
//!   per key of the run, protobuf schemas embedded, payloads byte for byte), with the
//!   live view's channels ([`view`]) beside them.
//! - [`replay::run`]: publishes a recording's table and IMU streams into a live loop
//!   in place of table-sim and imu-emu, at full speed or paced as recorded.
//! - [`live::run`]: serves a run live over the Foxglove WebSocket protocol, on the
//!   channels of [`view`] (the gimbals as frame transforms, a model of the table, the
//!   IMU, the errors beside the predictions, the reports, the status).

pub mod live;
pub mod live_main;
pub mod record;
pub mod record_main;
pub mod replay;
pub mod replay_main;
pub mod view;

pub use sinsbench_cores::record::RECORDER;
pub use sinsbench_recording::{
    Recorded, Recorder, Recording, RecordingError, message_type, read_recording,
};
use std::io::{Seek, Write};

/// A recording or replay failure.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("{path}: {message}")]
    File { path: String, message: String },
    #[error(transparent)]
    Recording(#[from] RecordingError),
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error("{0}")]
    Other(String),
}

/// Writes a message of the Foxglove view ([`view::Shown`]) on its own topic (`/tf`,
/// `/imu`, ...) with Foxglove's schema or the view's own (protobuf): a recording shows
/// in Foxglove as the live view does.
pub fn write_view<W: Write + Seek>(
    rec: &mut Recorder<W>,
    shown: &view::Shown,
    log_time_ns: u64,
) -> Result<(), RecordError> {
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
    let schema = sinsbench_recording::DisplaySchema {
        name: &schema.name,
        encoding: &schema.encoding,
        data: &schema.data,
    };
    rec.write_display(shown.topic(), &schema, &payload, log_time_ns)?;
    Ok(())
}
