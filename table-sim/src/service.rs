//! The `table-sim` service over Zenoh: announces the test plan (exact analytic
//! parameters of every segment), waits for its peers, then streams its true state and
//! ends the run. The science stays in the rest of this crate; this is the IO shell.

use crate::plan::Plan;
use crate::wire::{plan_to_wire, truth_to_wire};
use prost::Message;
use sinsbench_bus::{Keys, Pacing, RunConfig, keys};
use sinsbench_proto::v1;
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use tokio::sync::watch;
use zenoh::qos::CongestionControl;

/// What the service runs.
#[derive(Clone, Debug)]
pub struct TableService {
    pub plan: Arc<Plan>,
    pub run: RunConfig,
    pub keys: Keys,
}

/// How the run ended.
#[derive(Clone, Debug, PartialEq)]
pub struct TableOutcome {
    pub truth_messages: u64,
    pub interrupted: bool,
}

/// A failed run.
#[derive(Debug, thiserror::Error)]
pub enum TableServiceError {
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error(
        "peers not ready after {timeout_s} s: missing {missing:?} (start them with the same --prefix/--run-id and a reachable endpoint)"
    )]
    PeersMissing {
        timeout_s: f64,
        missing: Vec<String>,
    },
}

fn z<E: std::fmt::Display>(e: E) -> TableServiceError {
    TableServiceError::Zenoh(e.to_string())
}

fn status(process: &str, state: v1::RunState, t_s: f64, message: &str) -> Vec<u8> {
    v1::RunStatus {
        process: process.into(),
        state: state as i32,
        t_ns: sins_core::units::s_to_ns(t_s),
        segment_index: 0,
        message: message.into(),
    }
    .encode_to_vec()
}

/// Waits until every process in `names` has its liveliness token up.
pub async fn wait_for_peers(
    session: &zenoh::Session,
    keys: &Keys,
    names: &[&str],
    timeout: Duration,
    shutdown: &watch::Receiver<bool>,
) -> Result<bool, Vec<String>> {
    let deadline = Instant::now() + timeout;
    loop {
        let mut present = Vec::new();
        if let Ok(replies) = session.liveliness().get(keys.alive_all()).await {
            while let Ok(reply) = replies.recv_async().await {
                if let Ok(sample) = reply.result() {
                    present.push(sample.key_expr().as_str().to_string());
                }
            }
        }
        let missing: Vec<String> = names
            .iter()
            .filter(|n| !present.iter().any(|p| *p == keys.alive(n)))
            .map(|n| n.to_string())
            .collect();
        if missing.is_empty() {
            return Ok(true);
        }
        if *shutdown.borrow() {
            return Ok(false);
        }
        if Instant::now() > deadline {
            return Err(missing);
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Runs the table until the plan (and its tail) is over or `shutdown` turns true.
pub async fn run(
    cfg: TableService,
    session: zenoh::Session,
    mut shutdown: watch::Receiver<bool>,
) -> Result<TableOutcome, TableServiceError> {
    let k = &cfg.keys;
    let _alive = session
        .liveliness()
        .declare_token(k.alive(keys::TABLE))
        .await
        .map_err(z)?;
    let block = |key: String| {
        let session = session.clone();
        async move {
            session
                .declare_publisher(key)
                .congestion_control(CongestionControl::Block)
                .await
                .map_err(z)
        }
    };
    let plan_pub = block(k.plan()).await?;
    let truth_pub = block(k.truth()).await?;
    let status_pub = block(k.status(keys::TABLE)).await?;
    let eor_pub = block(k.end_of_run(keys::TABLE)).await?;
    status_pub
        .put(status(
            keys::TABLE,
            v1::RunState::Waiting,
            0.0,
            "waiting for imu-emu and nav-client",
        ))
        .await
        .map_err(z)?;
    let timeout = Duration::from_secs_f64(cfg.run.ready_timeout_s);
    match wait_for_peers(&session, k, &[keys::IMU, keys::NAV], timeout, &shutdown).await {
        Ok(true) => {}
        Ok(false) => {
            return Ok(TableOutcome {
                truth_messages: 0,
                interrupted: true,
            });
        }
        Err(missing) => {
            return Err(TableServiceError::PeersMissing {
                timeout_s: cfg.run.ready_timeout_s,
                missing,
            });
        }
    }
    // Plan time 0 at a wall-clock instant (realtime), announced with the plan.
    let lead = match cfg.run.pacing {
        Pacing::Realtime => Duration::from_secs_f64(cfg.run.start_delay_s),
        Pacing::Fast => Duration::ZERO,
    };
    let start_wall = SystemTime::now() + lead;
    let start_instant = Instant::now() + lead;
    let mut wire = plan_to_wire(&cfg.plan);
    wire.tail_s = cfg.run.tail_s;
    wire.pacing = match cfg.run.pacing {
        Pacing::Realtime => v1::Pacing::Realtime,
        Pacing::Fast => v1::Pacing::Fast,
    } as i32;
    wire.start_unix_ns = match cfg.run.pacing {
        Pacing::Realtime => start_wall
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_nanos() as i64)
            .unwrap_or(0),
        Pacing::Fast => 0,
    };
    plan_pub.put(wire.encode_to_vec()).await.map_err(z)?;
    status_pub
        .put(status(
            keys::TABLE,
            v1::RunState::Running,
            0.0,
            "plan announced",
        ))
        .await
        .map_err(z)?;

    let end_s = cfg.plan.duration_s() + cfg.run.tail_s;
    let dt = 1.0 / cfg.run.truth_rate_hz;
    let n = (end_s / dt).floor() as u64;
    let mut sent = 0;
    let mut interrupted = false;
    for i in 0..=n {
        if *shutdown.borrow() {
            interrupted = true;
            break;
        }
        let t = i as f64 * dt;
        if cfg.run.pacing == Pacing::Realtime {
            let due = start_instant + Duration::from_secs_f64(t);
            tokio::select! {
                _ = tokio::time::sleep_until(due.into()) => {}
                _ = shutdown.changed() => { interrupted = true; break; }
            }
        }
        let truth = cfg.plan.truth(t);
        truth_pub
            .put(truth_to_wire(&cfg.plan, &truth).encode_to_vec())
            .await
            .map_err(z)?;
        sent += 1;
    }
    let eor = v1::EndOfRun {
        process: keys::TABLE.into(),
        t_end_ns: sins_core::units::s_to_ns(end_s),
        reason: if interrupted {
            "interrupted"
        } else {
            "plan complete"
        }
        .into(),
        ..Default::default()
    };
    eor_pub.put(eor.encode_to_vec()).await.map_err(z)?;
    status_pub
        .put(status(
            keys::TABLE,
            if interrupted {
                v1::RunState::Failed
            } else {
                v1::RunState::Finished
            },
            end_s,
            if interrupted {
                "interrupted"
            } else {
                "plan complete"
            },
        ))
        .await
        .map_err(z)?;
    Ok(TableOutcome {
        truth_messages: sent,
        interrupted,
    })
}
