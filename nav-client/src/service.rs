//! The `nav-client` service over Zenoh: receives the plan and the IMU batches,
//! navigates, scores the solution against the truth (evaluated from the announced
//! plan, exactly as the IMU evaluates it), and ends with a report. Lost, repeated or
//! out-of-order batches are counted from their sequence numbers, malformed or foreign
//! messages are counted and dropped, and an IMU that disappears (liveliness) or falls
//! silent is reported as such.

use prost::Message;
use sinsbench_bus::{Keys, keys};
use sinsbench_imu::ImuParams;
use sinsbench_imu::wire::ImuBatch;
use sinsbench_motion::Plan;
use sinsbench_nav::report::{Report, Status, StreamStats};
use sinsbench_nav::session::{NavOptions, NavSession};
use sinsbench_nav::truth_check::TruthCheck;
use sinsbench_proto::v1;
use sinsbench_proto::wire::{WireError, decode};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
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
    /// Publish the solution at every IMU sample on `nav/{algorithm}/solution` (and an
    /// end-of-run on `nav/{algorithm}/eor`), for the evaluator or any monitor.
    pub publish_solution: bool,
}

/// The run's result.
#[derive(Clone, Debug)]
pub struct NavOutcome {
    pub report: Report,
    pub series: Vec<sinsbench_nav::session::SeriesPoint>,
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
fn params_of(h: &sinsbench_imu::wire::BatchHeader) -> ImuParams {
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
    let table_eor_sub = session
        .declare_subscriber(k.end_of_run(keys::TABLE))
        .await
        .map_err(z)?;
    // The truth stream must never slow the loop down (a blocked subscriber would
    // back-pressure the table's whole transport): a callback decodes each message
    // into an inbox that the loop checks every tick.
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
    let solution_pub = match cfg.publish_solution {
        true => Some(
            session
                .declare_publisher(k.nav_solution(&cfg.algorithm))
                .congestion_control(CongestionControl::Block)
                .await
                .map_err(z)?,
        ),
        false => None,
    };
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
                match decode_plan(&sample) {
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
    let (m0, plan) = plan;
    let mut plan = Arc::new(plan);
    let (mut revision, mut open, mut tail_s) = (m0.revision, m0.open, m0.tail_s.max(0.0));
    let truth_rate_hz = m0.truth_rate_hz;
    // Batches that measure a plan revision not yet received, and truth messages past
    // the plan known so far (command mode): held back until the revision arrives.
    let mut held_batches: std::collections::VecDeque<ImuBatch> = Default::default();
    let mut held_truth: Vec<v1::TruthState> = Vec::new();
    let mut truth_check = TruthCheck::default();

    let silence = Duration::from_secs_f64(cfg.silence_timeout_s);
    let mut run = Navigating {
        nav: None,
        header0: None,
        expected_seq: 0,
        arrivals: sinsbench_nav::errors::LineFit::default(),
        t_origin: Instant::now(),
        samples_received: 0,
        opts: cfg.opts.clone(),
        solutions: cfg
            .publish_solution
            .then(|| (cfg.algorithm.clone(), Vec::new())),
    };
    let mut imu_end: Option<v1::EndOfRun> = None;
    let mut last_batch = Instant::now();
    let mut last_status = Instant::now();
    let mut interrupted = false;
    let mut tick = tokio::time::interval(Duration::from_millis(50));
    let first_wait = Instant::now() + ready;
    let imu_done = |run: &Navigating, e: &Option<v1::EndOfRun>| {
        e.as_ref()
            .is_some_and(|e| run.expected_seq > e.last_seq || e.batches == 0)
    };
    loop {
        if let (Some(p), Some((_, out))) = (&solution_pub, &mut run.solutions) {
            for m in out.drain(..) {
                p.put(m.encode_to_vec()).await.map_err(z)?;
            }
        }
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
                if batch.header.plan_revision > revision || !held_batches.is_empty() {
                    if held_batches.len() >= MAX_HELD_BATCHES {
                        // Their plan revision never came: they cannot be navigated.
                        stream.malformed_messages += 1;
                        held_batches.pop_front();
                    }
                    held_batches.push_back(batch);
                } else {
                    run.accept(batch, &plan, &mut stream, last_batch);
                }
                if last_status.elapsed() > Duration::from_millis(200)
                    && let Some(ns) = &run.nav
                {
                    last_status = Instant::now();
                    let t = ns.state().t_s;
                    let msg = v1::RunStatus {
                        process: keys::NAV.into(),
                        state: v1::RunState::Running as i32,
                        t_ns: sins_core::units::s_to_ns(t),
                        segment_index: plan.segment_index_at(t) as u32,
                        message: if open {
                            format!("{:.1} s (command mode, {:.1} s queued)", t, plan.duration_s())
                        } else {
                            format!("{:.1}/{:.1} s", t, plan.duration_s() + tail_s)
                        },
                    };
                    let _ = status_pub.put(msg.encode_to_vec()).await;
                }
                if imu_done(&run, &imu_end) {
                    break;
                }
            }
            s = plan_sub.recv_async() => {
                let Ok(sample) = s else { continue };
                // A later revision (command mode) extends the plan; anything else on
                // the plan key is foreign.
                let next = decode_plan(&sample).map_err(|e| e.to_string()).and_then(|(m, p)| {
                    if !open || m.revision <= revision {
                        return Err(format!("revision {} after revision {revision} ({})", m.revision, if open { "open" } else { "closed" }));
                    }
                    let p = Arc::new(p);
                    match &mut run.nav {
                        Some(ns) => ns.extend_plan(p.clone()).map_err(|e| e.to_string())?,
                        None => {
                            p.first_change_after(&plan).ok_or("not an extension of the current plan")?;
                        }
                    }
                    Ok((m, p))
                });
                match next {
                    Ok((m, p)) => {
                        plan = p;
                        (revision, open, tail_s) = (m.revision, m.open, m.tail_s.max(0.0));
                        while held_batches.front().is_some_and(|b| b.header.plan_revision <= revision) {
                            let b = held_batches.pop_front().expect("checked");
                            run.accept(b, &plan, &mut stream, last_batch);
                        }
                        for t in std::mem::take(&mut held_truth) {
                            truth_check.check(&plan, open, t, &mut held_truth);
                        }
                        if imu_done(&run, &imu_end) {
                            break;
                        }
                    }
                    Err(e) => {
                        stream.malformed_messages += 1;
                        tracing::warn!("nav-client: rejected a message on {}: {e}", k.plan());
                    }
                }
            }
            s = imu_eor_sub.recv_async() => {
                let Ok(sample) = s else { continue };
                match decode::<v1::EndOfRun>("EndOfRun", &sample.payload().to_bytes()) {
                    Ok(e) => {
                        stream.imu_end_of_run = true;
                        imu_end = Some(e);
                        if imu_done(&run, &imu_end) && held_batches.is_empty() { break; }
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
                for t in take_truth() {
                    truth_check.check(&plan, open, t, &mut held_truth);
                }
                let quiet = last_batch.elapsed();
                if stream.imu_gone && quiet > Duration::from_millis(200) {
                    break;
                }
                if imu_end.is_some() && quiet > Duration::from_millis(500) {
                    break; // end announced, the rest never came: counted lost below
                }
                // An open plan with nothing queued: the IMU is legitimately idle in
                // fast pacing until the next command.
                let idle = open && run.nav.as_ref().zip(run.header0).is_some_and(|(ns, h)| {
                    let lead_s = h.accel_delay_ns.iter().chain(&h.gyro_delay_ns).map(|d| d.unsigned_abs()).max().unwrap_or(0) as f64 * 1e-9;
                    ns.state().t_s >= plan.duration_s() - lead_s - 1.0 / f64::from(h.rate_hz)
                });
                if run.nav.is_some() && quiet > silence && !idle {
                    stream.imu_silent = true;
                    break;
                }
                if run.nav.is_none() && Instant::now() > first_wait && !open {
                    return Err(NavServiceError::NoImu(cfg.ready_timeout_s));
                }
            }
            _ = shutdown.changed() => {
                interrupted = true;
                // A signal often follows the loss that caused it (compose stops every
                // container once one exits): give an IMU that is already gone 250 ms
                // to show, so that the report names the loss, not just the signal.
                let gone = tokio::time::timeout(Duration::from_millis(250), async {
                    while let Ok(s) = alive_sub.recv_async().await {
                        if s.kind() == SampleKind::Delete {
                            return true;
                        }
                    }
                    false
                })
                .await;
                if gone == Ok(true) && imu_end.is_none() {
                    stream.imu_gone = true;
                }
                break;
            }
        }
    }
    if let (Some(p), Some((_, out))) = (&solution_pub, &mut run.solutions) {
        for m in out.drain(..) {
            p.put(m.encode_to_vec()).await.map_err(z)?;
        }
    }
    stream.held_batches = held_batches.len() as u64;
    // The IMU may finish before the table has sent all its truth (in fast pacing the
    // table publishes it as fast as it can, and nav-client can be quicker). The
    // table's end-of-run follows its last truth message on the same session, so once
    // it is here every truth message sent is in the inbox. Bounded: a table that never
    // ends leaves its missing truth counted as lost, and says so.
    if truth_rate_hz > 0.0 && !interrupted && !stream.imu_gone {
        let bound = Duration::from_secs_f64(cfg.silence_timeout_s.max(1.0));
        stream.table_end_of_run = tokio::time::timeout(bound, async {
            loop {
                tokio::select! {
                    s = table_eor_sub.recv_async() => {
                        let Ok(sample) = s else { return false };
                        match decode::<v1::EndOfRun>("EndOfRun", &sample.payload().to_bytes()) {
                            Ok(_) => return true,
                            Err(_) => stream.malformed_messages += 1,
                        }
                    }
                    _ = shutdown.changed() => return false,
                }
            }
        })
        .await
        .unwrap_or(false);
    }
    // What is still in the inbox, then what never came: the table sends its truth at
    // plan times 0, 1/truth_rate_hz, ... through the end of the plan and its tail.
    for t in take_truth() {
        truth_check.check(&plan, open, t, &mut held_truth);
    }
    stream.malformed_messages += truth_bad.load(Ordering::Relaxed);
    if truth_rate_hz > 0.0 && !interrupted && !stream.imu_gone {
        let expected = ((plan.duration_s() + tail_s) * truth_rate_hz + 1e-9).floor() as u64 + 1;
        stream.truth_lost = expected.saturating_sub(truth_check.messages + held_truth.len() as u64);
    }
    stream.truth_messages = truth_check.messages;
    stream.truth_mismatches = truth_check.mismatches;
    stream.truth_max_angle_dev_rad = truth_check.max_angle_dev_rad;
    // Truth held back for a revision that never came: it matches no announced plan.
    stream.truth_mismatches += held_truth.len() as u64;
    let Navigating {
        nav,
        header0,
        expected_seq,
        ..
    } = run;
    let Some(mut ns) = nav else {
        return Err(NavServiceError::NoImu(cfg.ready_timeout_s));
    };
    let last_received = ns.last_index();
    // Every sample the plan (and its tail) has and that never came is lost, also when
    // the IMU says it ended early (an interrupted IMU's end-of-run is honest about what
    // it sent, not about what the run needed).
    let h = header0.expect("a session implies a batch");
    let planned_last = ((plan.duration_s() + tail_s) * f64::from(h.rate_hz) + 1e-9).floor() as u64;
    if let Some(e) = &imu_end {
        stream.lost_batches += (e.last_seq + 1).saturating_sub(expected_seq);
        ns.count_missing_through(e.last_sample_index.max(planned_last));
    } else {
        ns.count_missing_through(planned_last);
    }
    let imu_cut_short = imu_end
        .as_ref()
        .filter(|e| e.reason != "plan complete")
        .map(|e| e.reason.clone());
    let nav_report = ns.report();
    let reason = if stream.imu_gone && !stream.imu_end_of_run {
        format!(
            "imu-emu disappeared before the end of the run (stream lost){}",
            if interrupted {
                "; then interrupted by a signal"
            } else {
                ""
            }
        )
    } else if let Some(why) = &imu_cut_short {
        format!(
            "imu-emu ended the stream early ({why}): {} IMU samples lost",
            nav_report.imu.lost
        )
    } else if interrupted {
        "interrupted by a signal".to_string()
    } else if stream.imu_silent {
        format!(
            "the IMU stream fell silent for more than {} s",
            cfg.silence_timeout_s
        )
    } else if nav_report.imu.lost > 0 || stream.lost_batches > 0 {
        format!("{} IMU samples lost", nav_report.imu.lost)
    } else if nav_report.imu.out_of_order > 0 || stream.out_of_order_batches > 0 {
        "IMU batches out of order".to_string()
    } else if stream.held_batches > 0 {
        format!(
            "{} IMU batches measured a plan revision that never arrived",
            stream.held_batches
        )
    } else if stream.truth_lost > 0 {
        format!(
            "{} truth messages lost{}",
            stream.truth_lost,
            if stream.table_end_of_run {
                ""
            } else {
                " (no end-of-run from table-sim)"
            }
        )
    } else if stream.truth_mismatches > 0 {
        format!(
            "{} truth messages disagree with the announced plan (max angle deviation {:.3e} rad)",
            stream.truth_mismatches, stream.truth_max_angle_dev_rad
        )
    } else {
        "ok".to_string()
    };
    let status = Status {
        ok: reason == "ok",
        reason,
    };
    let estimated = sinsbench_nav::predictions::estimate_delays_from_segments(
        &plan,
        &nav_report.segments,
        sinsbench_nav::predictions::StepMethod::DriftCorrected,
    );
    let report = Report::new(
        &nav_report,
        estimated,
        &cfg.scenario,
        cfg.keys.run_id(),
        &cfg.algorithm,
        status,
        stream,
    );
    let wire = report.to_wire();
    let _ = report_pub.put(wire.encode_to_vec()).await;
    let eor = v1::EndOfRun {
        process: keys::NAV.into(),
        t_end_ns: sins_core::units::s_to_ns(report.final_errors.t_s),
        reason: report.status.reason.clone(),
        ..Default::default()
    };
    let _ = eor_pub.put(eor.encode_to_vec()).await;
    if cfg.publish_solution {
        let end = v1::EndOfRun {
            process: cfg.algorithm.clone(),
            t_end_ns: sins_core::units::s_to_ns(report.final_errors.t_s),
            last_sample_index: last_received,
            reason: report.status.reason.clone(),
            ..Default::default()
        };
        let _ = session
            .put(k.nav_end_of_run(&cfg.algorithm), end.encode_to_vec())
            .congestion_control(CongestionControl::Block)
            .await;
    }
    Ok(NavOutcome {
        report,
        series: nav_report.series,
    })
}

/// Batches held back for a plan revision, at most (then the oldest are dropped and
/// counted as malformed).
const MAX_HELD_BATCHES: usize = 4096;

fn decode_plan(sample: &zenoh::sample::Sample) -> Result<(v1::TablePlan, Plan), WireError> {
    decode::<v1::TablePlan>("TablePlan", &sample.payload().to_bytes())
        .and_then(|m| Plan::try_from(&m).map(|p| (m, p)))
}

/// The navigation side of a run: sequence bookkeeping and the session.
struct Navigating {
    nav: Option<NavSession>,
    header0: Option<sinsbench_imu::wire::BatchHeader>,
    expected_seq: u64,
    arrivals: sinsbench_nav::errors::LineFit,
    t_origin: Instant,
    samples_received: u64,
    opts: NavOptions,
    /// With `publish_solution`: the algorithm's name and the solutions to publish.
    solutions: Option<(String, Vec<v1::NavSolution>)>,
}

impl Navigating {
    /// Navigates one batch (its plan revision is known), counting repeated,
    /// out-of-order and lost batches by sequence number.
    fn accept(
        &mut self,
        batch: ImuBatch,
        plan: &Arc<Plan>,
        stream: &mut StreamStats,
        arrived: Instant,
    ) {
        let h = batch.header;
        let h0 = *self.header0.get_or_insert(h);
        if (h.rate_hz, h.form, h.accel_delay_ns, h.gyro_delay_ns)
            != (h0.rate_hz, h0.form, h0.accel_delay_ns, h0.gyro_delay_ns)
        {
            stream.malformed_messages += 1;
            tracing::warn!("nav-client: dropped a batch whose IMU header changed mid-run");
            return;
        }
        if h.seq < self.expected_seq {
            stream.out_of_order_batches += 1;
            return;
        }
        stream.lost_batches += h.seq - self.expected_seq;
        self.expected_seq = h.seq + 1;
        stream.batches += 1;
        // Least-squares slope of samples received against wall-clock arrival.
        self.samples_received += batch.samples.len() as u64;
        self.arrivals.push(
            arrived.duration_since(self.t_origin).as_secs_f64(),
            self.samples_received as f64,
        );
        stream.received_rate_hz = self.arrivals.slope();
        let opts = &self.opts;
        let ns = self
            .nav
            .get_or_insert_with(|| NavSession::new(plan.clone(), params_of(&h0), opts.clone()));
        for s in &batch.samples {
            let at = ns.push(s);
            if let (Some(k), Some((alg, out))) = (at, &mut self.solutions) {
                out.push(solution_to_wire(alg, k, h0.rate_hz, ns.state()));
            }
        }
    }
}

/// The wire form of our solution at IMU sample `k`.
fn solution_to_wire(
    algorithm: &str,
    k: u64,
    rate_hz: u32,
    st: &sinsbench_nav::strapdown::NavState,
) -> v1::NavSolution {
    let t_ns = (i128::from(k) * 1_000_000_000 + i128::from(rate_hz) / 2) / i128::from(rate_hz);
    let q = st.nav_from_body.quaternion();
    v1::NavSolution {
        algorithm: algorithm.into(),
        sample_index: k,
        t_ns: t_ns as i64,
        position: Some(v1::Site {
            latitude_rad: st.latitude_rad,
            longitude_rad: st.longitude_rad,
            height_m: st.height_m,
        }),
        vel_enu_mps: Some(v1::Vec3 {
            x: st.vel_enu_mps.x,
            y: st.vel_enu_mps.y,
            z: st.vel_enu_mps.z,
        }),
        nav_from_body: Some(v1::Quaternion {
            w: q.w,
            x: q.i,
            y: q.j,
            z: q.k,
        }),
    }
}
