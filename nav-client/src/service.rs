//! The `nav-client` service over Zenoh: receives the plan and the IMU batches,
//! navigates, scores the solution against the truth (evaluated from the announced
//! plan, exactly as the IMU evaluates it), and ends with a report. Lost, repeated or
//! out-of-order batches are counted from their sequence numbers, malformed or foreign
//! messages are counted and dropped, and an IMU that disappears (liveliness) or falls
//! silent is reported as such.

use crate::report::{Report, Status, StreamStats};
use crate::session::{NavOptions, NavSession};
use imu_emu::ImuParams;
use imu_emu::wire::ImuBatch;
use prost::Message;
use sinsbench_bus::wire::decode;
use sinsbench_bus::{Keys, keys};
use sinsbench_proto::v1;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};
use table_sim::Plan;
use tokio::sync::watch;
use zenoh::qos::CongestionControl;
use zenoh::sample::SampleKind;

/// What the service runs.
#[derive(Clone, Debug)]
pub struct NavService {
    pub opts: NavOptions,
    pub keys: Keys,
    pub algorithm: String,
    pub scenario: String,
    pub ready_timeout_s: f64,
    pub silence_timeout_s: f64,
}

/// The run's result.
#[derive(Clone, Debug)]
pub struct NavOutcome {
    pub report: Report,
    pub series: Vec<crate::session::SeriesPoint>,
}

/// A run that could not start.
#[derive(Debug, thiserror::Error)]
pub enum NavServiceError {
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error("no valid plan from table-sim within {0} s")]
    NoPlan(f64),
    #[error("no IMU batch within {0} s of the plan")]
    NoImu(f64),
}

fn z<E: std::fmt::Display>(e: E) -> NavServiceError {
    NavServiceError::Zenoh(e.to_string())
}

/// The IMU parameters a batch header describes (instrument errors are not known to the
/// navigator and not needed).
fn params_of(h: &imu_emu::wire::BatchHeader) -> ImuParams {
    let mut p = ImuParams::ideal(h.rate_hz, h.form);
    p.accel_delay_ns = h.accel_delay_ns;
    p.gyro_delay_ns = h.gyro_delay_ns;
    p
}

/// Runs the navigation client until the IMU stream ends, fails or `shutdown` turns true.
pub async fn run(
    cfg: NavService,
    session: zenoh::Session,
    mut shutdown: watch::Receiver<bool>,
) -> Result<NavOutcome, NavServiceError> {
    let k = &cfg.keys;
    let plan_sub = session.declare_subscriber(k.plan()).await.map_err(z)?;
    let batch_sub = session.declare_subscriber(k.imu_batch()).await.map_err(z)?;
    let imu_eor_sub = session
        .declare_subscriber(k.end_of_run(keys::IMU))
        .await
        .map_err(z)?;
    let truth_count = Arc::new(AtomicU64::new(0));
    let tc = truth_count.clone();
    let _truth_sub = session
        .declare_subscriber(k.truth())
        .callback(move |_| {
            tc.fetch_add(1, Ordering::Relaxed);
        })
        .await
        .map_err(z)?;
    let alive_sub = session
        .liveliness()
        .declare_subscriber(k.alive(keys::IMU))
        .history(true)
        .await
        .map_err(z)?;
    let status_pub = session
        .declare_publisher(k.status(keys::NAV))
        .await
        .map_err(z)?;
    let report_pub = session
        .declare_publisher(k.nav_report(&cfg.algorithm))
        .congestion_control(CongestionControl::Block)
        .await
        .map_err(z)?;
    let eor_pub = session
        .declare_publisher(k.end_of_run(keys::NAV))
        .congestion_control(CongestionControl::Block)
        .await
        .map_err(z)?;
    let _alive = session
        .liveliness()
        .declare_token(k.alive(keys::NAV))
        .await
        .map_err(z)?;

    let mut stream = StreamStats::default();
    let ready = Duration::from_secs_f64(cfg.ready_timeout_s);
    let deadline = tokio::time::Instant::now() + ready;
    let plan = loop {
        tokio::select! {
            s = plan_sub.recv_async() => {
                let Ok(sample) = s else { return Err(NavServiceError::NoPlan(cfg.ready_timeout_s)) };
                match decode::<v1::TablePlan>("TablePlan", &sample.payload().to_bytes())
                    .and_then(|m| Plan::try_from(&m).map(|p| (p, m.tail_s)))
                {
                    Ok(p) => break p,
                    Err(e) => {
                        stream.malformed_messages += 1;
                        tracing::warn!("nav-client: rejected a message on {}: {e}", k.plan());
                    }
                }
            }
            _ = tokio::time::sleep_until(deadline) => return Err(NavServiceError::NoPlan(cfg.ready_timeout_s)),
            _ = shutdown.changed() => return Err(NavServiceError::NoPlan(0.0)),
        }
    };
    let (plan, tail_s) = plan;
    let plan = Arc::new(plan);

    let silence = Duration::from_secs_f64(cfg.silence_timeout_s);
    let mut nav: Option<NavSession> = None;
    let mut header0: Option<imu_emu::wire::BatchHeader> = None;
    let mut expected_seq = 0u64;
    let mut imu_end: Option<v1::EndOfRun> = None;
    let mut last_batch = Instant::now();
    let mut arrivals = crate::errors::LineFit::default();
    let t_origin = Instant::now();
    let mut samples_received = 0u64;
    let mut last_status = Instant::now();
    let mut interrupted = false;
    let mut tick = tokio::time::interval(Duration::from_millis(50));
    let first_wait = Instant::now() + ready;
    loop {
        tokio::select! {
            s = batch_sub.recv_async() => {
                let Ok(sample) = s else { break };
                last_batch = Instant::now();
                let decoded = decode::<v1::ImuBatch>("ImuBatch", &sample.payload().to_bytes())
                    .and_then(|m| ImuBatch::try_from(&m));
                let batch = match decoded {
                    Ok(b) => b,
                    Err(e) => {
                        stream.malformed_messages += 1;
                        tracing::warn!("nav-client: dropped a message on {}: {e}", k.imu_batch());
                        continue;
                    }
                };
                let h = batch.header;
                let h0 = *header0.get_or_insert(h);
                if (h.rate_hz, h.form, h.accel_delay_ns, h.gyro_delay_ns)
                    != (h0.rate_hz, h0.form, h0.accel_delay_ns, h0.gyro_delay_ns)
                {
                    stream.malformed_messages += 1;
                    tracing::warn!("nav-client: dropped a batch whose IMU header changed mid-run");
                    continue;
                }
                if h.seq < expected_seq {
                    stream.out_of_order_batches += 1;
                    continue;
                }
                stream.lost_batches += h.seq - expected_seq;
                expected_seq = h.seq + 1;
                stream.batches += 1;
                // Least-squares slope of samples received against wall-clock arrival.
                samples_received += batch.samples.len() as u64;
                arrivals.push(last_batch.duration_since(t_origin).as_secs_f64(), samples_received as f64);
                stream.received_rate_hz = arrivals.slope();
                let ns = nav.get_or_insert_with(|| NavSession::new(plan.clone(), params_of(&h0), cfg.opts.clone()));
                for s in &batch.samples {
                    ns.push(s);
                }
                if last_status.elapsed() > Duration::from_millis(200) {
                    last_status = Instant::now();
                    let t = ns.state().t_s;
                    let msg = v1::RunStatus {
                        process: keys::NAV.into(),
                        state: v1::RunState::Running as i32,
                        t_ns: sins_core::units::s_to_ns(t),
                        segment_index: plan.segment_index_at(t) as u32,
                        message: format!("{:.1}/{:.1} s", t, plan.duration_s() + tail_s),
                    };
                    let _ = status_pub.put(msg.encode_to_vec()).await;
                }
                if imu_end.as_ref().is_some_and(|e| expected_seq > e.last_seq || e.batches == 0) {
                    break;
                }
            }
            s = plan_sub.recv_async() => {
                // The run's plan is in; anything else on the plan key is foreign.
                if s.is_ok() {
                    stream.malformed_messages += 1;
                }
            }
            s = imu_eor_sub.recv_async() => {
                let Ok(sample) = s else { continue };
                match decode::<v1::EndOfRun>("EndOfRun", &sample.payload().to_bytes()) {
                    Ok(e) => {
                        stream.imu_end_of_run = true;
                        let done = e.batches == 0 || expected_seq > e.last_seq;
                        imu_end = Some(e);
                        if done { break; }
                    }
                    Err(_) => stream.malformed_messages += 1,
                }
            }
            s = alive_sub.recv_async() => {
                if let Ok(sample) = s && sample.kind() == SampleKind::Delete && imu_end.is_none() {
                    // Drain what is already queued, briefly, then stop.
                    stream.imu_gone = true;
                }
            }
            _ = tick.tick() => {
                let quiet = last_batch.elapsed();
                if stream.imu_gone && quiet > Duration::from_millis(200) {
                    break;
                }
                if imu_end.is_some() && quiet > Duration::from_millis(500) {
                    break; // end announced, the rest never came: counted lost below
                }
                if nav.is_some() && quiet > silence {
                    stream.imu_silent = true;
                    break;
                }
                if nav.is_none() && Instant::now() > first_wait {
                    return Err(NavServiceError::NoImu(cfg.ready_timeout_s));
                }
            }
            _ = shutdown.changed() => { interrupted = true; break; }
        }
    }
    stream.truth_messages = truth_count.load(Ordering::Relaxed);
    let Some(mut ns) = nav else {
        return Err(NavServiceError::NoImu(cfg.ready_timeout_s));
    };
    if let Some(e) = &imu_end {
        stream.lost_batches += (e.last_seq + 1).saturating_sub(expected_seq);
        ns.count_missing_through(e.last_sample_index);
    } else {
        // The stream ended early: every sample the plan still had is lost.
        let h = header0.expect("a session implies a batch");
        let last = (plan.duration_s() + tail_s) * f64::from(h.rate_hz);
        ns.count_missing_through((last + 1e-9).floor() as u64);
    }
    let nav_report = ns.report();
    let reason = if interrupted {
        "interrupted by a signal".to_string()
    } else if stream.imu_gone && !stream.imu_end_of_run {
        "imu-emu disappeared before the end of the run (stream lost)".to_string()
    } else if stream.imu_silent {
        format!(
            "the IMU stream fell silent for more than {} s",
            cfg.silence_timeout_s
        )
    } else if nav_report.imu.lost > 0 || stream.lost_batches > 0 {
        format!("{} IMU samples lost", nav_report.imu.lost)
    } else if nav_report.imu.out_of_order > 0 || stream.out_of_order_batches > 0 {
        "IMU batches out of order".to_string()
    } else {
        "ok".to_string()
    };
    let status = Status {
        ok: reason == "ok",
        reason,
    };
    let dvs: Vec<[f64; 3]> = nav_report.segments.iter().map(|s| s.dv_enu_mps).collect();
    let estimated = crate::predictions::estimate_delays_from_rolls(&plan, &dvs);
    let report = Report::new(
        &nav_report,
        estimated,
        &cfg.scenario,
        cfg.keys.run_id(),
        &cfg.algorithm,
        status,
        stream,
    );
    let f = &report.final_errors;
    let wire = v1::ErrorReport {
        algorithm: cfg.algorithm.clone(),
        t_ns: sins_core::units::s_to_ns(f.t_s),
        vel_err_enu_mps: Some(v1::Vec3 {
            x: f.vel_err_enu_mps[0],
            y: f.vel_err_enu_mps[1],
            z: f.vel_err_enu_mps[2],
        }),
        pos_err_enu_m: Some(v1::Vec3 {
            x: f.pos_err_enu_m[0],
            y: f.pos_err_enu_m[1],
            z: f.pos_err_enu_m[2],
        }),
        att_err_enu_rad: Some(v1::Vec3 {
            x: f.att_err_enu_rad[0],
            y: f.att_err_enu_rad[1],
            z: f.att_err_enu_rad[2],
        }),
        heading_err_rad: f.heading_err_rad,
        heading_drift_deg_h: report.heading_drift_deg_h.unwrap_or(f64::NAN),
        samples: report.imu.samples,
        lost: report.imu.lost,
        out_of_order: report.imu.out_of_order,
        segments: report
            .segments
            .iter()
            .map(|s| v1::SegmentError {
                index: s.index as u32,
                kind: s.kind.into(),
                start_s: s.start_s,
                end_s: s.end_s,
                dv_enu_mps: Some(v1::Vec3 {
                    x: s.dv_enu_mps[0],
                    y: s.dv_enu_mps[1],
                    z: s.dv_enu_mps[2],
                }),
            })
            .collect(),
    };
    let _ = report_pub.put(wire.encode_to_vec()).await;
    let eor = v1::EndOfRun {
        process: keys::NAV.into(),
        t_end_ns: sins_core::units::s_to_ns(f.t_s),
        reason: report.status.reason.clone(),
        ..Default::default()
    };
    let _ = eor_pub.put(eor.encode_to_vec()).await;
    Ok(NavOutcome {
        report,
        series: nav_report.series,
    })
}
