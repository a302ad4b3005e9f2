//! The recorder service: the recorder's core ([`sinsbench_cores::record`]) under the
//! driver, each message it hands over written into an MCAP file in order of arrival,
//! byte for byte ([`sinsbench_recording`]), and beside them the live view's Foxglove
//! channels ([`crate::view`]: `/tf`, `/table/model`, `/imu`, `/nav/errors`, ...). Its
//! subscription is reliable and bounded, so a slow disk back-pressures the publishers
//! instead of losing messages; its liveliness token (`alive/recorder`) is raised once it
//! is subscribed, so a table that lists `recorder` in `[run] wait_for` starts after it.

use crate::{RecordError, Recorder};
use sinsbench_bus::Keys;
use sinsbench_cores::record::{RecordConfig, RecordCore};
use std::io::BufWriter;
use std::path::PathBuf;
use std::time::Duration;
use tokio::sync::watch;

pub use sinsbench_cores::record::RecordOutcome;

/// What the recorder runs.
#[derive(Clone, Debug)]
pub struct RecordService {
    pub keys: Keys,
    pub out: PathBuf,
    /// The recording ends once each of these has sent its end-of-run (`eor/{name}` or,
    /// for an algorithm, `nav/{name}/eor`), after a short drain.
    pub until: Vec<String>,
    /// Give up (and close the file, naming what never ended) after this long.
    pub timeout_s: f64,
}

/// What was recorded: the core's outcome, and the messages outside the schema.
#[derive(Clone, Debug)]
pub struct Recorded {
    pub run: RecordOutcome,
    /// Messages written (on the run's keys, in the schema).
    pub written: u64,
    /// Messages on the run's keys outside the schema (not recorded).
    pub unknown: u64,
}

/// Records until every process in `until` has ended, the timeout, or `shutdown`.
pub async fn run(
    cfg: RecordService,
    session: zenoh::Session,
    shutdown: watch::Receiver<bool>,
) -> Result<Recorded, RecordError> {
    let k = &cfg.keys;
    let file = std::fs::File::create(&cfg.out).map_err(|e| RecordError::File {
        path: cfg.out.display().to_string(),
        message: e.to_string(),
    })?;
    let mut rec = Recorder::new(BufWriter::new(file), k.prefix(), k.run_id())?;
    // The same channels as the live view's, at full rate: a recording opened in
    // Foxglove looks like the live run.
    let mut viewer = crate::view::Viewer::default();
    let core = RecordCore::new(RecordConfig {
        keys: k.clone(),
        until: cfg.until.clone(),
        timeout: Duration::from_secs_f64(cfg.timeout_s),
    });
    let run = sinsbench_bus::driver::run_with(&session, core, shutdown, |m| {
        rec.write(&m.key, &m.payload, m.unix_ns)
            .map_err(|e| e.to_string())?;
        if let Some(topic) = k.relative(&m.key) {
            let at = i64::try_from(m.unix_ns).unwrap_or(i64::MAX);
            for (shown, at) in viewer.on_message(topic, &m.payload, at) {
                crate::write_view(&mut rec, &shown, at).map_err(|e| e.to_string())?;
            }
        }
        Ok(())
    })
    .await
    .map_err(|e| RecordError::Zenoh(e.to_string()))?;
    let (written, unknown) = (rec.messages, rec.unknown);
    rec.finish()?;
    Ok(Recorded {
        run,
        written,
        unknown,
    })
}
