//! Replay of a recording into a live loop, in place of table-sim and imu-emu: their
//! streams (plan, truth, IMU batches, end-of-run messages) are published byte for byte
//! in the recorded order, so a navigator fed by the replay sees exactly the messages of
//! the live run. It stands in for both processes (their liveliness tokens), waits like
//! the table for its consumers before the first message, holds each message while no
//! subscriber is known (as the services do), and paces either as fast as the
//! subscribers allow or as recorded (the log-time gaps).

use crate::{RecordError, Recording};
use sinsbench_bus::{GateError, Keys, MatchGate, keys};
use std::time::Duration;
use tokio::sync::watch;
use zenoh::qos::CongestionControl;

/// The topics a replay publishes (the table's and the IMU's streams).
pub const REPLAYED: [&str; 5] = [
    "table/plan",
    "table/truth",
    "imu/batch",
    "eor/table-sim",
    "eor/imu-emu",
];

/// What the replay runs.
#[derive(Clone, Debug)]
pub struct ReplayService {
    pub keys: Keys,
    pub recording: Recording,
    /// Pace as recorded (log-time gaps) instead of as fast as possible.
    pub realtime: bool,
    /// The processes to wait for (liveliness) before the first message, and to wait
    /// for to go at the end.
    pub wait_for: Vec<String>,
    pub ready_timeout_s: f64,
}

/// What was replayed.
#[derive(Clone, Debug, PartialEq)]
pub struct ReplayOutcome {
    pub published: u64,
    /// Recorded messages of other processes (navigators, status), not replayed.
    pub skipped: u64,
    pub interrupted: bool,
    pub wall_s: f64,
}

/// Replays the recording; ends after its last message (and its consumers' exit).
pub async fn run(
    cfg: ReplayService,
    session: zenoh::Session,
    shutdown: watch::Receiver<bool>,
) -> Result<ReplayOutcome, RecordError> {
    let z = |e: zenoh::Error| RecordError::Zenoh(e.to_string());
    let k = &cfg.keys;
    if !cfg
        .recording
        .messages
        .iter()
        .any(|m| m.topic == "table/plan")
    {
        return Err(RecordError::Other(
            "the recording has no table/plan message: nothing to replay".into(),
        ));
    }
    let mut pubs = Vec::new();
    for topic in REPLAYED {
        let p = session
            .declare_publisher(k.absolute(topic))
            .congestion_control(CongestionControl::Block)
            .await
            .map_err(z)?;
        let gate = MatchGate::new(&p)
            .await
            .map_err(|e| RecordError::Zenoh(e.to_string()))?;
        pubs.push((topic, p, gate));
    }
    // Stand-ins for the two processes whose streams these are: this session is the
    // announced source of both, and every message it replays carries its id.
    let zid = session.zid().to_string();
    let source = sinsbench_bus::source_attachment(&session);
    let _tokens = (
        session
            .liveliness()
            .declare_token(k.alive_source(keys::TABLE, &zid))
            .await
            .map_err(z)?,
        session
            .liveliness()
            .declare_token(k.alive_source(keys::IMU, &zid))
            .await
            .map_err(z)?,
    );
    let timeout = Duration::from_secs_f64(cfg.ready_timeout_s);
    let names: Vec<&str> = cfg.wait_for.iter().map(String::as_str).collect();
    match sinsbench_bus::wait_for_peers(&session, k, &names, timeout, &shutdown).await {
        Ok(true) => {}
        Ok(false) => {
            return Ok(ReplayOutcome {
                published: 0,
                skipped: 0,
                interrupted: true,
                wall_s: 0.0,
            });
        }
        Err(missing) => {
            return Err(RecordError::Other(format!(
                "{missing:?} did not come up within {} s",
                cfg.ready_timeout_s
            )));
        }
    }
    let started = std::time::Instant::now();
    let t0_log = cfg.recording.messages.first().map_or(0, |m| m.log_time_ns);
    let (mut published, mut skipped) = (0u64, 0u64);
    let mut interrupted = false;
    for m in &cfg.recording.messages {
        let Some((_, p, gate)) = pubs.iter().find(|(t, _, _)| *t == m.topic) else {
            skipped += 1;
            continue;
        };
        if cfg.realtime {
            let due = started + Duration::from_nanos(m.log_time_ns.saturating_sub(t0_log));
            tokio::time::sleep_until(due.into()).await;
        }
        if !gate.matched() {
            tracing::info!("replay: holding {} until a subscriber is known", m.topic);
            match gate.wait(timeout, &shutdown).await {
                Ok(_) => {}
                Err(GateError::Shutdown) => {
                    interrupted = true;
                    break;
                }
                Err(e) => return Err(RecordError::Other(format!("{}: {e}", m.topic))),
            }
        }
        // Signed when the replay holds the run's key (`--auth-key`), as the driver
        // signs the services' messages.
        let attachment =
            sinsbench_bus::auth::attachment(p.key_expr().as_str(), &source, &m.payload);
        p.put(m.payload.clone())
            .attachment(attachment)
            .await
            .map_err(z)?;
        published += 1;
        if *shutdown.borrow() {
            interrupted = true;
            break;
        }
    }
    let wall_s = started.elapsed().as_secs_f64();
    for c in cfg
        .wait_for
        .iter()
        .filter(|n| *n != keys::TABLE && *n != keys::IMU)
    {
        sinsbench_bus::wait_until_gone(&session, &k.alive_any(c), timeout, &shutdown).await;
    }
    Ok(ReplayOutcome {
        published,
        skipped,
        interrupted,
        wall_s,
    })
}
