//! The `table-sim` service over Zenoh: announces the test plan (exact analytic
//! parameters of every segment), waits for its peers, then streams its true state and
//! ends the run. The science stays in the rest of this crate; this is the IO shell.

use prost::Message;
use sinsbench_bus::{GateError, Keys, MatchGate, keys};
use sinsbench_motion::config::SegmentConfig;
use sinsbench_motion::plan::Plan;
use sinsbench_motion::wire::{plan_to_wire, segment_from_wire, truth_to_wire};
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

/// The plan being run and its revision.
struct Running {
    plan: Arc<Plan>,
    revision: u32,
    /// More segments may be commanded.
    open: bool,
}

/// What a command did.
#[derive(Debug)]
struct Accepted {
    message: String,
    first_new: Option<usize>,
}

/// Applies one command to the run (command mode). `now_s` is the current plan time in
/// realtime pacing (segments never start before `now_s + start_delay_s`), `None` in
/// fast pacing (segments follow each other directly).
fn apply_command(
    cmd: &v1::RunControl,
    run: &mut Running,
    loaded: &Plan,
    now_s: Option<f64>,
    lead_s: f64,
) -> Result<Accepted, String> {
    use v1::run_control::Command;
    let Some(command) = &cmd.command else {
        return Err(
            "RunControl.command: missing (start, run_segment, run_segment_toml or stop)".into(),
        );
    };
    if !run.open {
        return Err("the run is stopping: no further commands are accepted".into());
    }
    let specs = match command {
        Command::Stop(_) => {
            run.open = false;
            return Ok(Accepted {
                message: format!(
                    "stopping after the queued segments (plan ends at {:.6} s)",
                    run.plan.duration_s()
                ),
                first_new: None,
            });
        }
        Command::Start(_) => {
            if !run.plan.segments.is_empty() {
                return Err("RunControl.start: the scenario's plan starts from the table's initial pose, so it is accepted only once and before any other segment".into());
            }
            if loaded.segments.is_empty() {
                return Err(
                    "RunControl.start: the scenario has no [[plan.segment]] to start".into(),
                );
            }
            loaded.specs()
        }
        Command::RunSegment(m) => {
            vec![segment_from_wire(m).map_err(|e| format!("RunControl.run_segment: {e}"))?]
        }
        Command::RunSegmentToml(text) => {
            let c = SegmentConfig::from_toml(text)
                .map_err(|e| format!("RunControl.run_segment_toml: {e}"))?;
            let index = run.plan.segments.len() + 1;
            vec![
                c.to_spec(&run.plan.table, run.plan.final_angles_rad(), index)
                    .map_err(|e| format!("RunControl.run_segment_toml: {e}"))?,
            ]
        }
    };
    let mut more = Vec::with_capacity(specs.len() + 1);
    if let Some(now) = now_s {
        let gap = now + lead_s - run.plan.duration_s();
        if gap > 0.0 {
            more.push(run.plan.hold_spec("wait for command", gap));
        }
    }
    let first_new = run.plan.segments.len() + more.len();
    more.extend(specs);
    let plan = run.plan.extended(more).map_err(|e| e.to_string())?;
    let s = &plan.segments[first_new];
    let message = format!(
        "segment {} ({}) queued: {:.6} s .. {:.6} s",
        first_new + 1,
        s.kind.name(),
        s.start_s,
        plan.duration_s()
    );
    run.plan = Arc::new(plan);
    Ok(Accepted {
        message,
        first_new: Some(first_new),
    })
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
    // Plan time 0 at a wall-clock instant (realtime), announced with the plan.
    let lead = if realtime {
        Duration::from_secs_f64(cfg.run.start_delay_s)
    } else {
        Duration::ZERO
    };
    let start_wall = SystemTime::now() + lead;
    let start_instant = Instant::now() + lead;
    let mut base = v1::TablePlan {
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
    let mut run = Running {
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
    let announce = |run: &Running, base: &mut v1::TablePlan| {
        let w = plan_to_wire(&run.plan);
        base.setup = w.setup;
        base.segments = w.segments;
        base.start_truth = w.start_truth;
        base.revision = run.revision;
        base.open = run.open;
        base.encode_to_vec()
    };
    plan_pub
        .put(announce(&run, &mut base))
        .attachment(source.clone())
        .await
        .map_err(z)?;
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

    let dt = 1.0 / cfg.run.truth_rate_hz;
    let mut i = 0u64;
    let mut sent = 0;
    let mut interrupted = false;
    loop {
        if *shutdown.borrow() {
            interrupted = true;
            break;
        }
        // How far the truth may go now: the queued plan (fast), wall clock (realtime,
        // the table rests between commands), or the end of the run once closed.
        let end_s = run.plan.duration_s() + cfg.run.tail_s;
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
                let result = decoded.and_then(|cmd| apply_command(&cmd, &mut run, &cfg.plan, now_s, cfg.run.start_delay_s));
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
    let end_s = run.plan.duration_s() + cfg.run.tail_s;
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

#[cfg(test)]
mod tests {
    use super::*;
    use sinsbench_motion::BenchConfig;
    use v1::run_control::Command;

    fn loaded() -> Plan {
        BenchConfig::from_toml(
            r#"
            [site]
            latitude_deg = 55.75
            longitude_deg = 37.62
            height_m = 150.0
            [table]
            [[table.axis]]
            direction_enu = [0.0, 1.0, 0.0]
            max_rate_deg_s = 100.0
            max_accel_deg_s2 = 100.0
            [[plan.segment]]
            kind = "hold"
            duration_s = 2.0
            "#,
        )
        .and_then(|c| c.to_plan())
        .unwrap()
    }

    fn empty(plan: &Plan) -> Running {
        Running {
            plan: Arc::new(Plan::new(plan.table.clone(), vec![]).unwrap()),
            revision: 0,
            open: true,
        }
    }

    fn cmd(c: Command) -> v1::RunControl {
        v1::RunControl { command: Some(c) }
    }

    const ROLL: &str = "kind = \"roll\"\naxis = 1\nturns = 1\nrate_deg_s = 30.0";

    #[test]
    fn segments_append_in_fast_pacing_and_bad_ones_leave_the_plan_alone() {
        let l = loaded();
        let mut run = empty(&l);
        let a = apply_command(
            &cmd(Command::RunSegmentToml(ROLL.into())),
            &mut run,
            &l,
            None,
            0.5,
        )
        .unwrap();
        assert_eq!(a.first_new, Some(0));
        assert_eq!(run.plan.segments.len(), 1);
        let before = run.plan.clone();
        let too_fast = ROLL.replace("30.0", "300.0\naccel_deg_s2 = 100.0");
        let e = apply_command(
            &cmd(Command::RunSegmentToml(too_fast)),
            &mut run,
            &l,
            None,
            0.5,
        )
        .unwrap_err();
        assert!(e.contains("max_rate_deg_s = 100"), "{e}");
        assert_eq!(run.plan, before);
        // `start` comes too late now.
        let e = apply_command(&cmd(Command::Start(true)), &mut run, &l, None, 0.5).unwrap_err();
        assert!(e.contains("only once"), "{e}");
        // An exact wire segment, as a foreign controller would send it.
        let wire = sinsbench_motion::wire::segment_to_wire(&before, 0);
        apply_command(&cmd(Command::RunSegment(wire)), &mut run, &l, None, 0.5).unwrap();
        assert_eq!(run.plan.segments.len(), 2);
        assert_eq!(run.plan.segments[1].start_s, before.duration_s());
        assert!(run.plan.first_change_after(&before).is_some());
        apply_command(&cmd(Command::Stop(true)), &mut run, &l, None, 0.5).unwrap();
        assert!(!run.open);
        let e = apply_command(
            &cmd(Command::RunSegmentToml(ROLL.into())),
            &mut run,
            &l,
            None,
            0.5,
        )
        .unwrap_err();
        assert!(e.contains("stopping"), "{e}");
        let e = apply_command(
            &v1::RunControl { command: None },
            &mut empty(&l),
            &l,
            None,
            0.5,
        )
        .unwrap_err();
        assert!(e.contains("RunControl.command: missing"), "{e}");
    }

    #[test]
    fn realtime_segments_start_a_lead_after_the_command() {
        // At plan time 7.25 s with a 0.5 s lead, on an idle table: a hold of 7.75 s is
        // inserted before the commanded segment, which an IMU that has sampled up to
        // ~7.25 s can still take exactly.
        let l = loaded();
        let mut run = empty(&l);
        let a = apply_command(&cmd(Command::Start(true)), &mut run, &l, Some(7.25), 0.5).unwrap();
        assert_eq!(a.first_new, Some(1));
        assert_eq!(run.plan.segments[0].label, "wait for command");
        assert!((run.plan.segments[0].duration_s - 7.75).abs() < 1e-12);
        assert!((run.plan.segments[1].start_s - 7.75).abs() < 1e-12);
        let e =
            apply_command(&cmd(Command::Start(true)), &mut run, &l, Some(8.0), 0.5).unwrap_err();
        assert!(e.contains("only once"), "{e}");
        // While a queued segment still runs, the next one follows it directly.
        let end = run.plan.duration_s();
        apply_command(
            &cmd(Command::RunSegmentToml(ROLL.into())),
            &mut run,
            &l,
            Some(8.0),
            0.5,
        )
        .unwrap();
        assert_eq!(run.plan.segments.len(), 3);
        assert_eq!(run.plan.segments[2].start_s, end);
    }
}
