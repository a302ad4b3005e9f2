//! The evaluator (`nav-eval`): scores the navigation solutions that any algorithm
//! publishes on `nav/{algorithm}/solution` against the table's truth, and writes for
//! each algorithm the same report as nav-client's own (same JSON contract, with the
//! paper's predictions), plus a `solution` block describing how its stream arrived.
//!
//! The truth is evaluated from the announced plan at each solution's sample time, as
//! nav-client does, so the evaluator scores nav-client's own published solutions to
//! exactly the numbers of nav-client's report. Solutions are expected for every IMU
//! sample, in order; missing ones are counted as skipped and never interpolated over,
//! bad ones are counted, named and not scored.

use prost::Message;
use sinsbench_bus::{Keys, keys};
use sinsbench_imu::wire::{BatchHeader, ImuBatch};
use sinsbench_imu::{ImuParams, OutputForm};
use sinsbench_motion::Plan;
use sinsbench_nav::report::{Report, Status, StreamStats};
use sinsbench_nav::session::{ImuStats, NavOptions};
use sinsbench_nav::solution::Scored;
use sinsbench_nav::truth_check::TruthCheck;
use sinsbench_proto::v1;
use sinsbench_proto::wire::decode;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use tokio::sync::watch;
use zenoh::qos::CongestionControl;
use zenoh::sample::SampleKind;

/// How long an algorithm's stream must be quiet after its end-of-run, or after its
/// liveliness token went, before the evaluator stops waiting for its solutions.
const DRAIN: Duration = Duration::from_millis(300);

/// What the evaluator runs.
#[derive(Clone, Debug)]
pub struct EvalService {
    /// Scoring options (`[nav]` of the scenario: the linear model, the drift window, the
    /// series decimation; the navigator's own settings do not apply).
    pub opts: NavOptions,
    pub keys: Keys,
    /// The algorithms to score (each one's key name).
    pub algorithms: Vec<String>,
    pub scenario: String,
    pub ready_timeout_s: f64,
    pub silence_timeout_s: f64,
    /// Realtime: a solution arriving later than this after its sample's nominal time
    /// is counted late (and fails the algorithm's run).
    pub max_lag_s: Option<f64>,
}

/// One algorithm's result.
#[derive(Clone, Debug)]
pub struct Evaluation {
    pub report: Report,
    pub series: Vec<sinsbench_nav::session::SeriesPoint>,
}

/// A run the evaluator could not score at all.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error("no valid plan from table-sim within {0} s")]
    NoPlan(f64),
    #[error("no IMU batch within {0} s of the plan")]
    NoImu(f64),
    #[error(
        "the plan is open (command mode): the evaluator scores plan-mode runs only, \
         where every sample's truth is known when its solution arrives"
    )]
    OpenPlan,
}

fn z<E: std::fmt::Display>(e: E) -> EvalError {
    EvalError::Zenoh(e.to_string())
}

fn params_of(h: &BatchHeader) -> ImuParams {
    let mut p = ImuParams::ideal(h.rate_hz, h.form);
    p.accel_delay_ns = h.accel_delay_ns;
    p.gyro_delay_ns = h.gyro_delay_ns;
    p
}

/// Scores the listed algorithms until the IMU stream has ended and each algorithm's
/// stream is complete, ended, gone or silent; or `shutdown` turns true.
pub async fn run(
    cfg: EvalService,
    session: zenoh::Session,
    mut shutdown: watch::Receiver<bool>,
) -> Result<Vec<Evaluation>, EvalError> {
    let k = &cfg.keys;
    let plan_sub = session.declare_subscriber(k.plan()).await.map_err(z)?;
    let batch_sub = session.declare_subscriber(k.imu_batch()).await.map_err(z)?;
    let imu_eor_sub = session
        .declare_subscriber(k.end_of_run(keys::IMU))
        .await
        .map_err(z)?;
    let sol_sub = session
        .declare_subscriber(k.nav_solution_all())
        .await
        .map_err(z)?;
    let alg_eor_sub = session
        .declare_subscriber(k.nav_end_of_run_all())
        .await
        .map_err(z)?;
    let table_eor_sub = session
        .declare_subscriber(k.end_of_run(keys::TABLE))
        .await
        .map_err(z)?;
    // The truth stream, cross-checked against the plan as nav-client does (and the
    // table needs a subscriber of it to start): decoded by a callback into an inbox so
    // that it never slows the loop down.
    let truth_inbox: Arc<Mutex<Vec<v1::TruthState>>> = Arc::default();
    let truth_bad = Arc::new(AtomicU64::new(0));
    let (inbox, bad) = (truth_inbox.clone(), truth_bad.clone());
    let _truth_sub = session
        .declare_subscriber(k.truth())
        .callback(move |sample| {
            match decode::<v1::TruthState>("TruthState", &sample.payload().to_bytes()) {
                Ok(t) => inbox.lock().unwrap_or_else(|e| e.into_inner()).push(t),
                Err(_) => {
                    bad.fetch_add(1, Ordering::Relaxed);
                }
            }
        })
        .await
        .map_err(z)?;
    let take_truth =
        move || std::mem::take(&mut *truth_inbox.lock().unwrap_or_else(|e| e.into_inner()));
    let mut truth_check = TruthCheck::default();
    let mut held_truth = Vec::new();
    let alive_sub = session
        .liveliness()
        .declare_subscriber(k.alive_all())
        .history(true)
        .await
        .map_err(z)?;
    let mut report_pubs = Vec::new();
    for a in &cfg.algorithms {
        report_pubs.push(
            session
                .declare_publisher(k.nav_report(a))
                .congestion_control(CongestionControl::Block)
                .await
                .map_err(z)?,
        );
    }
    let eor_pub = session
        .declare_publisher(k.end_of_run(keys::EVAL))
        .congestion_control(CongestionControl::Block)
        .await
        .map_err(z)?;
    let _alive = session
        .liveliness()
        .declare_token(k.alive(keys::EVAL))
        .await
        .map_err(z)?;

    let mut stream = StreamStats::default();
    let ready = Duration::from_secs_f64(cfg.ready_timeout_s);
    let deadline = tokio::time::Instant::now() + ready;
    let (m0, plan) = loop {
        tokio::select! {
            s = plan_sub.recv_async() => {
                let Ok(sample) = s else { return Err(EvalError::NoPlan(cfg.ready_timeout_s)) };
                match decode::<v1::TablePlan>("TablePlan", &sample.payload().to_bytes())
                    .and_then(|m| Plan::try_from(&m).map(|p| (m, p)))
                {
                    Ok(x) => break x,
                    Err(e) => {
                        stream.malformed_messages += 1;
                        tracing::warn!("nav-eval: rejected a message on {}: {e}", k.plan());
                    }
                }
            }
            _ = tokio::time::sleep_until(deadline) => return Err(EvalError::NoPlan(cfg.ready_timeout_s)),
            _ = shutdown.changed() => return Err(EvalError::NoPlan(0.0)),
        }
    };
    if m0.open {
        return Err(EvalError::OpenPlan);
    }
    let plan = Arc::new(plan);
    let tail_s = m0.tail_s.max(0.0);
    let start_unix_ns = (m0.pacing == v1::Pacing::Realtime as i32 && m0.start_unix_ns > 0)
        .then_some(m0.start_unix_ns);

    // Per algorithm: the scorer once the IMU header is known; solutions held until then.
    let mut scored: BTreeMap<String, Option<Scored>> =
        cfg.algorithms.iter().map(|a| (a.clone(), None)).collect();
    let mut held: Vec<(String, v1::NavSolution, u64, Option<f64>)> = Vec::new();
    let mut eor_seen: BTreeMap<String, bool> = Default::default();
    let mut had_token: BTreeMap<String, bool> = Default::default();
    let mut gone: BTreeMap<String, bool> = Default::default();
    let mut last_solution: BTreeMap<String, Instant> = Default::default();

    let mut header0: Option<BatchHeader> = None;
    let mut expected_seq = 0u64;
    let mut imu_samples = 0u64;
    let mut imu_out_of_order = 0u64;
    let mut imu_newest = 0u64;
    let mut imu_end: Option<v1::EndOfRun> = None;
    let mut imu_gone = false;
    let mut imu_ended_at: Option<Instant> = None;
    let mut last_batch = Instant::now();
    let mut interrupted = false;
    let silence = Duration::from_secs_f64(cfg.silence_timeout_s);
    let first_wait = Instant::now() + ready;
    let mut tick = tokio::time::interval(Duration::from_millis(50));

    let wall_lag = |index: u64, rate_hz: u32| -> Option<f64> {
        let start = start_unix_ns?;
        let now = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .ok()?
            .as_nanos() as i64;
        let t_k_ns = (i128::from(index) * 1_000_000_000 / i128::from(rate_hz)) as i64;
        Some((now - start - t_k_ns) as f64 * 1e-9)
    };

    loop {
        // Done: the IMU has ended and every algorithm is complete, ended, gone, or
        // silent for the silence timeout since the IMU ended.
        if let (Some(e), Some(ended)) = (&imu_end, imu_ended_at) {
            let last = e.last_sample_index;
            let all_done = scored.iter().all(|(a, s)| {
                // Quiet since its last solution (or since the IMU ended): an
                // end-of-run or a vanished token ends the stream only once what was
                // already on its way has arrived.
                let quiet = last_solution
                    .get(a)
                    .copied()
                    .unwrap_or(ended)
                    .max(ended)
                    .elapsed();
                let ended_by_it = eor_seen.get(a).copied().unwrap_or(false)
                    || gone.get(a).copied().unwrap_or(false);
                s.as_ref().is_some_and(|s| s.complete_through(last))
                    || (ended_by_it && quiet > DRAIN)
                    || quiet > silence
            });
            if all_done {
                break;
            }
        }
        tokio::select! {
            s = batch_sub.recv_async() => {
                let Ok(sample) = s else { break };
                last_batch = Instant::now();
                let b = match decode::<v1::ImuBatch>("ImuBatch", &sample.payload().to_bytes())
                    .and_then(|m| ImuBatch::try_from(&m))
                {
                    Ok(b) => b,
                    Err(e) => {
                        stream.malformed_messages += 1;
                        tracing::warn!("nav-eval: dropped a message on {}: {e}", k.imu_batch());
                        continue;
                    }
                };
                let h = b.header;
                let h0 = *header0.get_or_insert(h);
                if (h.rate_hz, h.form, h.accel_delay_ns, h.gyro_delay_ns)
                    != (h0.rate_hz, h0.form, h0.accel_delay_ns, h0.gyro_delay_ns)
                {
                    stream.malformed_messages += 1;
                    continue;
                }
                if h.seq < expected_seq {
                    stream.out_of_order_batches += 1;
                    imu_out_of_order += b.samples.len() as u64;
                    continue;
                }
                stream.lost_batches += h.seq - expected_seq;
                expected_seq = h.seq + 1;
                stream.batches += 1;
                imu_samples += b.samples.len() as u64;
                if let Some(last) = b.samples.last() {
                    imu_newest = imu_newest.max(last.index);
                }
                for (a, s) in scored.iter_mut() {
                    if s.is_none() {
                        *s = Some(Scored::new(a, plan.clone(), params_of(&h0), cfg.opts.clone(), cfg.max_lag_s));
                    }
                }
                for (a, m, newest, lag) in std::mem::take(&mut held) {
                    if let Some(Some(s)) = scored.get_mut(&a) {
                        s.accept(&m, newest, lag);
                    }
                }
            }
            s = sol_sub.recv_async() => {
                let Ok(sample) = s else { continue };
                let key = sample.key_expr().as_str();
                let Some(alg) = k.algorithm_of(key) else { continue };
                // Another algorithm's stream: not ours to score.
                let Some(slot) = scored.get_mut(alg) else { continue };
                last_solution.insert(alg.to_string(), Instant::now());
                let m = match decode::<v1::NavSolution>("NavSolution", &sample.payload().to_bytes()) {
                    Ok(m) => m,
                    Err(e) => {
                        // Count it against the algorithm: it is on its key.
                        match slot {
                            Some(s) => { s.stats.received += 1; s.stats.bad_values += 1; s.stats.first_bad.get_or_insert(e.to_string()); }
                            None => stream.malformed_messages += 1,
                        }
                        continue;
                    }
                };
                match slot {
                    Some(s) => {
                        let lag = wall_lag(m.sample_index, s.rate_hz);
                        s.accept(&m, imu_newest, lag);
                    }
                    None => {
                        let lag = header0.and_then(|h| wall_lag(m.sample_index, h.rate_hz));
                        held.push((alg.to_string(), m, imu_newest, lag));
                        if held.len() > 1_000_000 {
                            return Err(EvalError::NoImu(cfg.ready_timeout_s));
                        }
                    }
                }
            }
            s = alg_eor_sub.recv_async() => {
                let Ok(sample) = s else { continue };
                if let Some(alg) = k.algorithm_of(sample.key_expr().as_str())
                    && cfg.algorithms.iter().any(|a| a == alg)
                {
                    match decode::<v1::EndOfRun>("EndOfRun", &sample.payload().to_bytes()) {
                        Ok(_) => { eor_seen.insert(alg.to_string(), true); }
                        Err(_) => stream.malformed_messages += 1,
                    }
                }
            }
            s = imu_eor_sub.recv_async() => {
                let Ok(sample) = s else { continue };
                match decode::<v1::EndOfRun>("EndOfRun", &sample.payload().to_bytes()) {
                    Ok(e) => {
                        stream.imu_end_of_run = true;
                        imu_end = Some(e);
                        imu_ended_at = Some(Instant::now());
                    }
                    Err(_) => stream.malformed_messages += 1,
                }
            }
            s = alive_sub.recv_async() => {
                let Ok(sample) = s else { continue };
                let key = sample.key_expr().as_str();
                let Some(name) = key.rsplit('/').next() else { continue };
                let put = sample.kind() == SampleKind::Put;
                if name == keys::IMU {
                    if !put && imu_end.is_none() {
                        imu_gone = true;
                    }
                } else if cfg.algorithms.iter().any(|a| a == name) {
                    if put {
                        had_token.insert(name.to_string(), true);
                    } else if had_token.get(name).copied().unwrap_or(false) {
                        gone.insert(name.to_string(), true);
                    }
                }
            }
            _ = tick.tick() => {
                for t in take_truth() {
                    truth_check.check(&plan, false, t, &mut held_truth);
                }
                let quiet = last_batch.elapsed();
                if imu_gone && quiet > Duration::from_millis(200) {
                    break;
                }
                if header0.is_some() && imu_end.is_none() && quiet > silence {
                    stream.imu_silent = true;
                    break;
                }
                if header0.is_none() && Instant::now() > first_wait {
                    return Err(EvalError::NoImu(cfg.ready_timeout_s));
                }
            }
            _ = shutdown.changed() => {
                interrupted = true;
                break;
            }
        }
    }
    stream.imu_gone = imu_gone && imu_end.is_none();
    // The truth: all of it is in once the table's end-of-run is here (it follows the
    // last truth message on the same session); bounded like nav-client's wait.
    if m0.truth_rate_hz > 0.0 && !interrupted && !stream.imu_gone {
        let bound = Duration::from_secs_f64(cfg.silence_timeout_s.max(1.0));
        stream.table_end_of_run = tokio::time::timeout(bound, async {
            loop {
                tokio::select! {
                    s = table_eor_sub.recv_async() => {
                        let Ok(sample) = s else { return false };
                        if decode::<v1::EndOfRun>("EndOfRun", &sample.payload().to_bytes()).is_ok() {
                            return true;
                        }
                    }
                    _ = shutdown.changed() => return false,
                }
            }
        })
        .await
        .unwrap_or(false);
    }
    for t in take_truth() {
        truth_check.check(&plan, false, t, &mut held_truth);
    }
    stream.malformed_messages += truth_bad.load(Ordering::Relaxed);
    if m0.truth_rate_hz > 0.0 && !interrupted && !stream.imu_gone {
        let expected = ((plan.duration_s() + tail_s) * m0.truth_rate_hz + 1e-9).floor() as u64 + 1;
        stream.truth_lost = expected.saturating_sub(truth_check.messages);
    }
    stream.truth_messages = truth_check.messages;
    stream.truth_mismatches = truth_check.mismatches;
    stream.truth_max_angle_dev_rad = truth_check.max_angle_dev_rad;
    let Some(h0) = header0 else {
        return Err(EvalError::NoImu(cfg.ready_timeout_s));
    };
    // The samples the plan and its tail have (the IMU's own count when it says more).
    let planned_last = ((plan.duration_s() + tail_s) * f64::from(h0.rate_hz) + 1e-9).floor() as u64;
    let last = imu_end
        .as_ref()
        .map_or(planned_last, |e| e.last_sample_index.max(planned_last));
    if let Some(e) = &imu_end {
        stream.lost_batches += (e.last_seq + 1).saturating_sub(expected_seq);
    }
    let imu_stats = ImuStats {
        rate_hz: h0.rate_hz,
        form: match h0.form {
            OutputForm::Rates => "rates",
            _ => "increments",
        },
        samples: imu_samples,
        lost: last.saturating_sub(imu_samples),
        out_of_order: imu_out_of_order,
    };
    let imu_reason = if stream.imu_gone {
        Some("imu-emu disappeared before the end of the run (stream lost)".to_string())
    } else if stream.imu_silent {
        Some(format!(
            "the IMU stream fell silent for more than {} s",
            cfg.silence_timeout_s
        ))
    } else if imu_stats.lost > 0 || stream.lost_batches > 0 {
        Some(format!("{} IMU samples lost", imu_stats.lost))
    } else if stream.truth_lost > 0 {
        Some(format!(
            "{} truth messages lost{}",
            stream.truth_lost,
            if stream.table_end_of_run {
                ""
            } else {
                " (no end-of-run from table-sim)"
            }
        ))
    } else if stream.truth_mismatches > 0 {
        Some(format!(
            "{} truth messages disagree with the announced plan (max angle deviation {:.3e} rad)",
            stream.truth_mismatches, stream.truth_max_angle_dev_rad
        ))
    } else {
        None
    };
    let mut out = Vec::new();
    for ((alg, s), publisher) in scored.into_iter().zip(&report_pubs) {
        let mut s = s.unwrap_or_else(|| {
            Scored::new(
                &alg,
                plan.clone(),
                params_of(&h0),
                cfg.opts.clone(),
                cfg.max_lag_s,
            )
        });
        s.stats.end_of_run = eor_seen.get(&alg).copied().unwrap_or(false);
        s.stats.gone = gone.get(&alg).copied().unwrap_or(false);
        s.finish(last);
        let reason = imu_reason
            .clone()
            .or_else(|| s.problem(cfg.max_lag_s))
            .or_else(|| interrupted.then(|| "interrupted by a signal".to_string()))
            .unwrap_or_else(|| "ok".to_string());
        let nav_report = s.nav_report(imu_stats.clone());
        let estimated = sinsbench_nav::predictions::estimate_delays_from_segments(
            &plan,
            &nav_report.segments,
            sinsbench_nav::predictions::StepMethod::DriftCorrected,
        );
        let mut report = Report::new(
            &nav_report,
            estimated,
            &cfg.scenario,
            k.run_id(),
            &alg,
            Status {
                ok: reason == "ok",
                reason,
            },
            stream.clone(),
        );
        report.solution = Some(s.stats.clone());
        let _ = publisher.put(report.to_wire().encode_to_vec()).await;
        out.push(Evaluation {
            report,
            series: nav_report.series,
        });
    }
    let ok = out.iter().all(|e| e.report.status.ok);
    let eor = v1::EndOfRun {
        process: keys::EVAL.into(),
        t_end_ns: sins_core::units::s_to_ns(last as f64 / f64::from(h0.rate_hz)),
        reason: if ok { "ok".into() } else { "failed".into() },
        ..Default::default()
    };
    let _ = eor_pub.put(eor.encode_to_vec()).await;
    Ok(out)
}
