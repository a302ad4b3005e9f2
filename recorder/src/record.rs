//! The recorder service: every message on the run's keys into an MCAP file, in order of
//! arrival, byte for byte, and beside them the live view's Foxglove channels
//! ([`crate::view`]: `/tf`, `/table/model`, `/imu`, `/nav/errors`, ...). Its subscriber is reliable with the default FIFO, so a slow
//! disk back-pressures the publishers instead of losing messages; it raises its
//! liveliness token (`alive/recorder`) once subscribed, so a table that lists
//! `recorder` in `[run] wait_for` does not start before it.

use crate::{RECORDER, RecordError, Recorder};
use sinsbench_bus::Keys;
use sinsbench_stream::{Msg, Pipeline};
use std::collections::BTreeSet;
use std::path::PathBuf;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use tokio::sync::watch;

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

/// What was recorded.
#[derive(Clone, Debug)]
pub struct RecordOutcome {
    pub messages: u64,
    /// Messages on the run's keys outside the schema (not recorded).
    pub unknown: u64,
    /// Processes in `until` whose end-of-run never came (timeout or signal).
    pub missing_end: Vec<String>,
    pub interrupted: bool,
    /// The run's streams as recorded, counted by the shared consumer pipeline
    /// (`sinsbench_stream`): lost or out-of-order batches and truth messages
    /// are in the recording too, so they are reported, not hidden.
    pub stream: sinsbench_nav::report::StreamStats,
    /// IMU samples the run needed that are not in the recording.
    pub imu_samples_missing: u64,
}

impl RecordOutcome {
    /// The recording is complete: every awaited end-of-run, no signal, nothing lost.
    pub fn complete(&self) -> bool {
        let s = &self.stream;
        self.missing_end.is_empty()
            && !self.interrupted
            && s.lost_batches == 0
            && s.out_of_order_batches == 0
            && s.truth_lost == 0
            && self.imu_samples_missing == 0
    }
}

/// How long the recorder keeps listening after the last awaited end-of-run.
const DRAIN: Duration = Duration::from_millis(300);

fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

/// Records until every process in `until` has ended, the timeout, or `shutdown`.
pub async fn run(
    cfg: RecordService,
    session: zenoh::Session,
    mut shutdown: watch::Receiver<bool>,
) -> Result<RecordOutcome, RecordError> {
    let z = |e: zenoh::Error| RecordError::Zenoh(e.to_string());
    let k = &cfg.keys;
    let file = std::fs::File::create(&cfg.out).map_err(|e| RecordError::File {
        path: cfg.out.display().to_string(),
        message: e.to_string(),
    })?;
    let mut rec = Recorder::new(std::io::BufWriter::new(file), k.prefix(), k.run_id())?;
    let sub = session.declare_subscriber(k.all()).await.map_err(z)?;
    // Passive: it records whatever is on the keys, so it checks no source ids.
    let mut accounting = Pipeline::new(k, RECORDER, false);
    let origin = Instant::now();
    // The same channels as the live view's, at full rate: a recording opened in
    // Foxglove looks like the live run.
    let mut viewer = crate::view::Viewer::default();
    let _alive = session
        .liveliness()
        .declare_token(k.alive(RECORDER))
        .await
        .map_err(z)?;
    let mut waiting: BTreeSet<String> = cfg.until.iter().cloned().collect();
    let deadline = tokio::time::Instant::now() + Duration::from_secs_f64(cfg.timeout_s);
    let mut drain_from: Option<Instant> = None;
    let mut interrupted = false;
    loop {
        if let Some(t) = drain_from
            && t.elapsed() > DRAIN
        {
            break;
        }
        tokio::select! {
            s = sub.recv_async() => {
                let Ok(s) = s else { break };
                let key = s.key_expr().as_str();
                let payload = s.payload().to_bytes();
                let now = now_ns();
                rec.write(key, &payload, now)?;
                if let Some(topic) = k.relative(key) {
                    for (m, at) in viewer.on_message(topic, &payload, now as i64) {
                        rec.write_view(&m, at)?;
                    }
                }
                accounting.on_message(&Msg { key, payload: &payload, source: None }, origin.elapsed());
                if let Some(topic) = k.relative(key) {
                    let ended = match topic.split('/').collect::<Vec<_>>().as_slice() {
                        ["eor", name] | ["nav", name, "eor"] => Some(name.to_string()),
                        _ => None,
                    };
                    if let Some(name) = ended && waiting.remove(&name) && waiting.is_empty() {
                        drain_from = Some(Instant::now());
                    }
                }
            }
            _ = tokio::time::sleep(Duration::from_millis(50)), if drain_from.is_some() => {}
            _ = tokio::time::sleep_until(deadline) => break,
            _ = shutdown.changed() => {
                interrupted = true;
                break;
            }
        }
    }
    let (messages, unknown) = (rec.messages, rec.unknown);
    rec.finish()?;
    // Every message is in already (the drain is over): nothing to wait for.
    let closing = accounting.close(!interrupted);
    let imu_samples_missing = closing
        .last_index
        .saturating_sub(accounting.samples_received);
    Ok(RecordOutcome {
        messages,
        unknown,
        missing_end: waiting.into_iter().collect(),
        interrupted,
        stream: accounting.stream.clone(),
        imu_samples_missing,
    })
}
