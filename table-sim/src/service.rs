//! The `table-sim` service over Zenoh: announces the test plan (exact analytic
//! parameters of every segment), waits for its peers, then streams its true state and
//! ends the run. The science stays in the rest of this crate; this is the IO shell.

use prost::Message;
use sinsbench_bus::consumer::decode_plan_bytes;
use sinsbench_bus::{GateError, Keys, MatchGate, keys};
use sinsbench_motion::control::CommandedPlan;
use sinsbench_motion::plan::Plan;
use sinsbench_motion::wire::{plan_to_wire, truth_to_wire};
use sinsbench_proto::v1;
use sinsbench_proto::wire::decode;
use sinsbench_scenario::{Control, Pacing, RunConfig};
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
    #[error(
        "every subscriber of the {what} left mid-run (at plan time {t_s:.3} s) and none came back within {timeout_s} s (did a consumer die?)"
    )]
    SubscriberLost {
        what: &'static str,
        t_s: f64,
        timeout_s: f64,
    },
    #[error(
        "no table answered on {key} within {timeout_s} s (is table-sim running with [run] control = \"command\", on this --prefix/--run-id and a reachable endpoint?)"
    )]
    NoController { key: String, timeout_s: f64 },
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

/// Runs the table until the plan (and its tail) is over or `shutdown` turns true. In
/// command mode ([`Control::Command`]) the plan starts empty and grows by commands
/// until a `stop`; the loaded `cfg.plan` is what `start` appends.
pub async fn run(
    cfg: TableService,
    session: zenoh::Session,
    mut shutdown: watch::Receiver<bool>,
) -> Result<TableOutcome, TableServiceError> {
    let k = &cfg.keys;
    let command_mode = cfg.run.control == Control::Command;
    // The token names this session: consumers accept the plan, the truth and the
    // end-of-run only with this session's id as attachment.
    let source = sinsbench_bus::consumer::source_attachment(&session);
    let _alive = session
        .liveliness()
        .declare_token(k.alive_source(keys::TABLE, &session.zid().to_string()))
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
            &format!("waiting for {}", cfg.run.wait_for.join(", ")),
        ))
        .await
        .map_err(z)?;
    let timeout = Duration::from_secs_f64(cfg.run.ready_timeout_s);
    let wait_for: Vec<&str> = cfg.run.wait_for.iter().map(String::as_str).collect();
    match sinsbench_bus::wait_for_peers(&session, k, &wait_for, timeout, &shutdown).await {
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
    // A token can be seen before this session knows the subscribers behind it (through
    // a router, declarations travel separately, and a client drops a put that matches
    // no subscriber it knows of): start only once the plan and the truth are heard.
    let gate = |e: GateError| TableServiceError::Zenoh(e.to_string());
    let plan_gate = MatchGate::new(&plan_pub).await.map_err(gate)?;
    let truth_gate = MatchGate::new(&truth_pub).await.map_err(gate)?;
    for (g, what) in [(&plan_gate, "plan"), (&truth_gate, "truth")] {
        match g.wait(timeout, &shutdown).await {
            Ok(_) => {}
            Err(GateError::Shutdown) => {
                return Ok(TableOutcome {
                    truth_messages: 0,
                    interrupted: true,
                });
            }
            Err(GateError::NoSubscriber(_)) => {
                return Err(TableServiceError::PeersMissing {
                    timeout_s: cfg.run.ready_timeout_s,
                    missing: vec![format!("a subscriber of the {what}")],
                });
            }
            Err(GateError::Zenoh(e)) => return Err(TableServiceError::Zenoh(e)),
        }
    }
    let realtime = cfg.run.pacing == Pacing::Realtime;
    // A restart: the consumers already hold the plan (their positions on `ack/*`); then
    // this table goes on with that plan and its wall-clock start, from the next truth
    // message every consumer expects, and announces nothing again.
    let resumed = sinsbench_bus::stream_positions(&session, k)
        .await
        .into_iter()
        .min_by_key(|p| p.truth_received);
    let (mut base, mut run, start_instant, first_truth) = match resumed {
        Some(pos) => {
            let m = pos.plan.expect("a position with a plan");
            let (m, plan) = decode_plan_bytes(&m.encode_to_vec()).map_err(|e| {
                TableServiceError::Zenoh(format!("the consumers' plan does not decode: {e}"))
            })?;
            tracing::warn!(
                "table-sim: resuming a run in progress at plan revision {}, truth message {}",
                m.revision,
                pos.truth_received
            );
            let start = if realtime {
                sinsbench_bus::start_instant_of(m.start_unix_ns)
            } else {
                Instant::now()
            };
            let run = CommandedPlan {
                plan: Arc::new(plan),
                revision: m.revision,
                open: m.open,
            };
            (m, run, start, Some(pos.truth_received))
        }
        None => {
            // Plan time 0 at a wall-clock instant (realtime), announced with the plan.
            let lead = if realtime {
                Duration::from_secs_f64(cfg.run.start_delay_s)
            } else {
                Duration::ZERO
            };
            let start_wall = SystemTime::now() + lead;
            let base = v1::TablePlan {
                tail_s: cfg.run.tail_s,
                truth_rate_hz: cfg.run.truth_rate_hz,
                pacing: if realtime {
                    v1::Pacing::Realtime
                } else {
                    v1::Pacing::Fast
                } as i32,
                start_unix_ns: if realtime {
                    start_wall
                        .duration_since(UNIX_EPOCH)
                        .map(|d| d.as_nanos() as i64)
                        .unwrap_or(0)
                } else {
                    0
                },
                ..Default::default()
            };
            let run = CommandedPlan {
                plan: if command_mode {
                    Arc::new(
                        Plan::new(cfg.plan.table.clone(), Vec::new())
                            .expect("an empty plan on a valid table is valid"),
                    )
                } else {
                    cfg.plan.clone()
                },
                revision: 0,
                open: command_mode,
            };
            (base, run, Instant::now() + lead, None)
        }
    };
    // The run's own tail and truth rate (a resumed run keeps those it announced).
    let (tail_s, truth_rate_hz) = (base.tail_s, base.truth_rate_hz);
    let announce = |run: &CommandedPlan, base: &mut v1::TablePlan| {
        let w = plan_to_wire(&run.plan);
        base.setup = w.setup;
        base.segments = w.segments;
        base.start_truth = w.start_truth;
        base.revision = run.revision;
        base.open = run.open;
        base.encode_to_vec()
    };
    if first_truth.is_none() {
        plan_pub
            .put(announce(&run, &mut base))
            .attachment(source.clone())
            .await
            .map_err(z)?;
    }
    let control = if command_mode {
        Some(session.declare_queryable(k.control()).await.map_err(z)?)
    } else {
        None
    };
    status_pub
        .put(status(
            keys::TABLE,
            v1::RunState::Running,
            0.0,
            if command_mode {
                "waiting for commands"
            } else {
                "plan announced"
            },
        ))
        .await
        .map_err(z)?;

    let dt = 1.0 / truth_rate_hz;
    let mut i = first_truth.unwrap_or(0);
    let mut sent = 0;
    let mut interrupted = false;
    loop {
        if *shutdown.borrow() {
            interrupted = true;
            break;
        }
        // How far the truth may go now: the queued plan (fast), wall clock (realtime,
        // the table rests between commands), or the end of the run once closed.
        let end_s = run.plan.duration_s() + tail_s;
        let horizon_s = match (run.open, realtime) {
            (false, _) => end_s,
            (true, true) => f64::INFINITY,
            (true, false) => run.plan.duration_s(),
        };
        let t = i as f64 * dt;
        let due = t <= horizon_s + 1e-12;
        if !due && !run.open {
            break;
        }
        let wake = start_instant + Duration::from_secs_f64(t.min(1e9));
        if due && !truth_gate.matched() {
            match truth_gate.wait(timeout, &shutdown).await {
                Ok(w) => tracing::warn!(
                    "table-sim: truth at {t:.3} s held {:.3} s until a subscriber was known again",
                    w.as_secs_f64()
                ),
                Err(GateError::Shutdown) => {
                    interrupted = true;
                    break;
                }
                Err(GateError::NoSubscriber(_)) => {
                    return Err(TableServiceError::SubscriberLost {
                        what: "truth",
                        t_s: t,
                        timeout_s: cfg.run.ready_timeout_s,
                    });
                }
                Err(GateError::Zenoh(e)) => return Err(TableServiceError::Zenoh(e)),
            }
        }
        tokio::select! {
            biased;
            _ = shutdown.changed() => { interrupted = true; break; }
            q = async { control.as_ref().expect("guarded").recv_async().await }, if control.is_some() => {
                let Ok(query) = q else { continue };
                // Plan time now (0 before the start: `elapsed` saturates).
                let now_s = realtime.then(|| start_instant.elapsed().as_secs_f64());
                let decoded = query
                    .payload()
                    .ok_or_else(|| "RunControl: empty query payload".to_string())
                    .and_then(|p| decode::<v1::RunControl>("RunControl", &p.to_bytes()).map_err(|e| e.to_string()));
                let before = run.revision;
                let result = decoded.and_then(|cmd| run.apply(&cmd, &cfg.plan, now_s, cfg.run.start_delay_s));
                let reply = match result {
                    Ok(a) => {
                        run.revision += 1;
                        plan_pub
        .put(announce(&run, &mut base))
        .attachment(source.clone())
        .await
        .map_err(z)?;
                        let (index, start_s, end_s) = match a.first_new {
                            Some(j) => (j as u32, run.plan.segments[j].start_s, run.plan.duration_s()),
                            None => (run.plan.segments.len() as u32, run.plan.duration_s(), run.plan.duration_s()),
                        };
                        tracing::info!("table-sim: command accepted: {}", a.message);
                        v1::ControlReply { accepted: true, message: a.message, revision: run.revision, segment_index: index, start_s, end_s }
                    }
                    Err(message) => {
                        tracing::warn!("table-sim: command refused: {message}");
                        v1::ControlReply { accepted: false, message, revision: before, ..Default::default() }
                    }
                };
                if let Err(e) = query.reply(query.key_expr().clone(), reply.encode_to_vec()).await {
                    tracing::warn!("table-sim: could not answer a command: {e}");
                }
            }
            _ = tokio::time::sleep_until(wake.into()), if due && realtime => {
                publish_truth(&truth_pub, &run.plan, t, &source).await?;
                sent += 1;
                i += 1;
            }
            _ = std::future::ready(()), if due && !realtime => {
                publish_truth(&truth_pub, &run.plan, t, &source).await?;
                sent += 1;
                i += 1;
            }
        }
    }
    let end_s = run.plan.duration_s() + tail_s;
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
    eor_pub
        .put(eor.encode_to_vec())
        .attachment(source.clone())
        .await
        .map_err(z)?;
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
    for c in cfg.run.consumers() {
        sinsbench_bus::wait_until_gone(&session, &k.alive_any(c), timeout, &shutdown).await;
    }
    Ok(TableOutcome {
        truth_messages: sent,
        interrupted,
    })
}

async fn publish_truth(
    publisher: &zenoh::pubsub::Publisher<'_>,
    plan: &Plan,
    t_s: f64,
    source: &[u8],
) -> Result<(), TableServiceError> {
    let truth = plan.truth(t_s);
    publisher
        .put(truth_to_wire(plan, &truth).encode_to_vec())
        .attachment(source.to_vec())
        .await
        .map_err(z)
}

/// Sends `cmd` to the table of the run `keys` (in command mode) and returns its reply,
/// retrying until a table answers or `timeout` passes.
pub async fn send_command(
    session: &zenoh::Session,
    keys: &Keys,
    cmd: &v1::RunControl,
    timeout: Duration,
) -> Result<v1::ControlReply, TableServiceError> {
    let deadline = Instant::now() + timeout;
    let payload = cmd.encode_to_vec();
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let replies = session
            .get(keys.control())
            .payload(payload.clone())
            .timeout(left.max(Duration::from_millis(100)))
            .await
            .map_err(z)?;
        // The first reply decides (there is one table per run).
        if let Ok(reply) = replies.recv_async().await {
            match reply.result() {
                Ok(sample) => {
                    return decode::<v1::ControlReply>(
                        "ControlReply",
                        &sample.payload().to_bytes(),
                    )
                    .map_err(|e| TableServiceError::Zenoh(e.to_string()));
                }
                Err(e) => {
                    return Err(TableServiceError::Zenoh(format!(
                        "the table answered with an error: {}",
                        String::from_utf8_lossy(&e.payload().to_bytes())
                    )));
                }
            }
        }
        if Instant::now() >= deadline {
            return Err(TableServiceError::NoController {
                key: keys.control(),
                timeout_s: timeout.as_secs_f64(),
            });
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}
