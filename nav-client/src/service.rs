//! The `nav-client` service over Zenoh: receives the plan and the IMU batches through
//! the shared consumer pipeline ([`sinsbench_bus::consumer`]), navigates, scores the
//! solution against the truth (evaluated from the announced plan, exactly as the IMU
//! evaluates it), and ends with a report whose verdict is
//! [`sinsbench_nav::report::verdict`] of the pipeline's counts.

use prost::Message;
use sinsbench_bus::consumer::{Consumer, ConsumerError, z};
use sinsbench_bus::{Keys, keys};
use sinsbench_imu::wire::ImuBatch;
use sinsbench_motion::Plan;
use sinsbench_nav::latency::LatencyHistogram;
use sinsbench_nav::report::{
    Ending, Identity, Report, SERIES_CSV_HEADER, SeriesPoint, series_csv_row,
};
use sinsbench_nav::session::{NavOptions, NavSession};
use sinsbench_nav::strapdown::NavState;
use sinsbench_proto::v1;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::watch;
use zenoh::pubsub::Publisher;
use zenoh::qos::CongestionControl;

/// What the service runs.
#[derive(Clone, Debug)]
pub struct NavService {
    pub opts: NavOptions,
    pub keys: Keys,
    pub algorithm: String,
    pub scenario: String,
    pub ready_timeout_s: f64,
    pub silence_timeout_s: f64,
    /// How long to wait for a vanished IMU or table to come back and resume (s; 0:
    /// a vanished publisher ends the run).
    pub resume_window_s: f64,
    /// Publish the solution at every IMU sample on `nav/{algorithm}/solution` (and an
    /// end-of-run on `nav/{algorithm}/eor`), for the evaluator or any monitor.
    pub publish_solution: bool,
    /// Write the error series to this CSV file as it is produced (the memory of a run
    /// then stays flat in its length); `None` keeps it in [`NavOutcome::series`].
    pub series_csv: Option<std::path::PathBuf>,
}

/// The run's result.
#[derive(Clone, Debug)]
pub struct NavOutcome {
    pub report: Report,
    /// The series, when it was not streamed to a file.
    pub series: Vec<SeriesPoint>,
    /// Where the series was streamed, or why that failed (the first write error; the
    /// rest of the series was then dropped, and the run says so).
    pub series_written: Option<Result<std::path::PathBuf, String>>,
}

/// The series file being written.
struct SeriesFile {
    path: std::path::PathBuf,
    out: Option<std::io::BufWriter<std::fs::File>>,
    error: Option<String>,
}

impl SeriesFile {
    fn create(path: &std::path::Path) -> Self {
        let open = || -> std::io::Result<std::io::BufWriter<std::fs::File>> {
            if let Some(dir) = path.parent() {
                std::fs::create_dir_all(dir)?;
            }
            let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
            std::io::Write::write_all(&mut w, SERIES_CSV_HEADER.as_bytes())?;
            Ok(w)
        };
        let (out, error) = match open() {
            Ok(w) => (Some(w), None),
            Err(e) => (None, Some(format!("{}: {e}", path.display()))),
        };
        Self {
            path: path.to_path_buf(),
            out,
            error,
        }
    }

    fn write(&mut self, points: Vec<SeriesPoint>) {
        let Some(w) = &mut self.out else { return };
        for p in &points {
            if let Err(e) = std::io::Write::write_all(w, series_csv_row(p).as_bytes()) {
                self.error = Some(format!("{}: {e}", self.path.display()));
                self.out = None;
                return;
            }
        }
    }

    fn finish(mut self) -> Result<std::path::PathBuf, String> {
        if let Some(mut w) = self.out.take()
            && let Err(e) = std::io::Write::flush(&mut w)
        {
            self.error = Some(format!("{}: {e}", self.path.display()));
        }
        match self.error {
            Some(e) => Err(e),
            None => Ok(self.path),
        }
    }
}

/// A run that could not start (no plan, no IMU, a Zenoh error).
pub type NavServiceError = ConsumerError;

/// The navigation side of a run: the navigator once the IMU header is known, and the
/// solutions to publish.
struct Navigating {
    opts: NavOptions,
    nav: Option<NavSession>,
    /// With `publish_solution`: the algorithm's name and the solutions to publish.
    solutions: Option<(String, Vec<v1::NavSolution>)>,
    /// Realtime pacing: the plan's wall-clock start (Unix ns) and the samples'
    /// latencies from their instants to their arrival here.
    latency: Option<(i64, LatencyHistogram)>,
}

impl Navigating {
    /// Navigates one batch that the pipeline released in order, which arrived (or was
    /// released, when it had been held) at `arrival_ns` (Unix ns).
    fn on_batch(&mut self, batch: &ImuBatch, c: &Consumer, arrival_ns: i64) {
        if let Some((start_ns, h)) = &mut self.latency {
            for s in &batch.samples {
                let instant = start_ns.saturating_add(s.t_ns);
                h.record_ns(arrival_ns.saturating_sub(instant));
            }
        }
        let h0 = c.header0.expect("a released batch set the header");
        let (opts, plan) = (&self.opts, c.plan());
        let ns = self
            .nav
            .get_or_insert_with(|| NavSession::new(plan.clone(), h0.imu_params(), opts.clone()));
        for s in &batch.samples {
            let at = ns.push(s);
            if let (Some(k), Some((alg, out))) = (at, &mut self.solutions) {
                out.push(solution_to_wire(alg, k, h0.rate_hz, ns.state()));
            }
        }
    }

    /// A later plan revision: the navigator refuses one that changes motion it has
    /// already read.
    fn extend(&mut self, plan: &Arc<Plan>, before: &Plan) -> Result<(), String> {
        match &mut self.nav {
            Some(ns) => ns.extend_plan(plan.clone()).map_err(|e| e.to_string()),
            None => plan
                .first_change_after(before)
                .map(|_| ())
                .ok_or_else(|| "not an extension of the current plan".to_string()),
        }
    }

    /// Publishes the solutions computed since the last call.
    async fn flush(&mut self, publisher: &Option<Publisher<'_>>) -> Result<(), NavServiceError> {
        if let (Some(p), Some((_, out))) = (publisher, &mut self.solutions) {
            for m in out.drain(..) {
                p.put(m.encode_to_vec()).await.map_err(z)?;
            }
        }
        Ok(())
    }

    /// In an open plan with nothing queued, the IMU is legitimately idle (fast pacing,
    /// waiting for the next command).
    fn idle(&self, c: &Consumer) -> bool {
        c.open
            && self.nav.as_ref().zip(c.header0).is_some_and(|(ns, h)| {
                let lead_s = h.delays.max_abs_ns() as f64 * 1e-9;
                ns.state().t_s >= c.plan().duration_s() - lead_s - 1.0 / f64::from(h.rate_hz)
            })
    }
}

/// Runs the navigation client until the IMU stream ends, fails or `shutdown` turns true.
pub async fn run(
    cfg: NavService,
    session: zenoh::Session,
    mut shutdown: watch::Receiver<bool>,
) -> Result<NavOutcome, NavServiceError> {
    let k = &cfg.keys;
    let (mut c, rx) = Consumer::subscribe(&session, k, "nav-client").await?;
    let status_pub = session
        .declare_publisher(k.status(keys::NAV))
        .await
        .map_err(z)?;
    let report_pub = session
        .declare_publisher(k.nav_report(&cfg.algorithm))
        .congestion_control(CongestionControl::Block)
        .await
        .map_err(z)?;
    // The running error series for monitors (the live view): never blocks the run.
    let errors_pub = session
        .declare_publisher(k.nav_errors(&cfg.algorithm))
        .congestion_control(CongestionControl::Drop)
        .await
        .map_err(z)?;
    // Encoded and put only while someone subscribes (a fast run without a monitor pays
    // nothing).
    let errors_gate = sinsbench_bus::MatchGate::new(&errors_pub)
        .await
        .map_err(z)?;
    let mut errors_published = 0usize;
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
    // Where the streams stand for us, for a restarted publisher to resume from.
    let ack = session
        .declare_queryable(k.ack(keys::NAV))
        .await
        .map_err(z)?;
    let _alive = session
        .liveliness()
        .declare_token(k.alive(keys::NAV))
        .await
        .map_err(z)?;
    c.wait_plan(
        &rx,
        Some((&ack, keys::NAV)),
        cfg.ready_timeout_s,
        &mut shutdown,
    )
    .await?;

    let mut series_file = cfg.series_csv.as_deref().map(SeriesFile::create);
    let realtime = c
        .first
        .as_ref()
        .filter(|m| m.pacing == v1::Pacing::Realtime as i32 && m.start_unix_ns > 0);
    let mut run = Navigating {
        latency: realtime.map(|m| (m.start_unix_ns, LatencyHistogram::default())),
        opts: cfg.opts.clone(),
        nav: None,
        solutions: cfg
            .publish_solution
            .then(|| (cfg.algorithm.clone(), Vec::new())),
    };
    let silence = Duration::from_secs_f64(cfg.silence_timeout_s);
    let mut last_status = Instant::now();
    let mut interrupted = false;
    let mut tick = tokio::time::interval(Duration::from_millis(50));
    let first_wait = Instant::now() + Duration::from_secs_f64(cfg.ready_timeout_s);
    let resume_window = Duration::from_secs_f64(cfg.resume_window_s);
    // Since when the IMU has been gone (a restart may bring it back within the window).
    let mut imu_gone_at: Option<Instant> = None;
    loop {
        run.flush(&solution_pub).await?;
        series_out(
            &mut run,
            &mut series_file,
            (&errors_pub, &errors_gate),
            &cfg.algorithm,
            &mut errors_published,
        )
        .await;
        tokio::select! {
            // In this order: liveliness first (a publisher's token is known before its
            // messages), the periodic work and the plan before the batches, so that a
            // flood of batches delays neither.
            biased;
            s = rx.alive.recv_async() => {
                if let Ok(sample) = s {
                    c.on_alive(&sample);
                }
            }
            q = ack.recv_async() => {
                if let Ok(query) = q {
                    let pos = c.position(keys::NAV).encode_to_vec();
                    if let Err(e) = query.reply(query.key_expr().clone(), pos).await {
                        tracing::warn!("nav-client: could not answer a position query: {e}");
                    }
                }
            }
            _ = shutdown.changed() => {
                interrupted = true;
                // A signal often follows the loss that caused it (compose stops every
                // container once one exits): give an IMU that is already gone 250 ms
                // to show, so that the report names the loss, not just the signal.
                let _ = tokio::time::timeout(Duration::from_millis(250), async {
                    while let Ok(s) = rx.alive.recv_async().await {
                        c.on_alive(&s);
                        if c.stream.imu_gone {
                            return;
                        }
                    }
                })
                .await;
                break;
            }
            _ = tick.tick() => {
                c.on_tick();
                // Gone (also while the plan was awaited) and not back yet.
                imu_gone_at = match (c.stream.imu_gone, imu_gone_at) {
                    (true, None) => Some(Instant::now()),
                    (true, at) => at,
                    (false, _) => None,
                };
                let quiet = c.quiet();
                if let Some(at) = imu_gone_at
                    && quiet > Duration::from_millis(200)
                    && at.elapsed() >= resume_window
                {
                    break;
                }
                if c.imu_end.is_some() && quiet > Duration::from_millis(500) {
                    break; // end announced, the rest never came: counted lost below
                }
                // Quiet only counts when nothing waits in our own inbox: a loop held
                // up (a loaded machine) is our delay, not the IMU's silence.
                if run.nav.is_some()
                    && quiet > silence
                    && rx.batch.is_empty()
                    && !run.idle(&c)
                    && imu_gone_at.is_none()
                {
                    c.stream.imu_silent = true;
                    break;
                }
                if run.nav.is_none() && Instant::now() > first_wait && !c.open {
                    return Err(NavServiceError::NoImu(cfg.ready_timeout_s));
                }
            }
            s = rx.plan.recv_async() => {
                let Ok(sample) = s else { continue };
                let before = c.plan().clone();
                let released = c.on_plan(&sample, |p| run.extend(p, &before));
                let now = sinsbench_bus::unix_now_ns();
                for b in &released {
                    run.on_batch(b, &c, now);
                }
                if c.imu_done() {
                    break;
                }
            }
            s = rx.imu_eor.recv_async() => {
                let Ok(sample) = s else { continue };
                c.on_imu_end(&sample);
                if c.imu_done() {
                    break;
                }
            }
            s = rx.batch.recv_async() => {
                let Ok(sample) = s else { break };
                let arrival = sinsbench_bus::unix_now_ns();
                if let Some(b) = c.on_batch(&sample) {
                    run.on_batch(&b, &c, arrival);
                }
                // The truth received meanwhile, checked now rather than at the next
                // tick: in fast pacing the table sends all of it at once, and what
                // waits in the inbox is memory (the peak then grows with the run).
                c.on_tick();
                if last_status.elapsed() > Duration::from_millis(200)
                    && let Some(ns) = &run.nav
                {
                    last_status = Instant::now();
                    let _ = status_pub.put(status(&c, ns.state().t_s).encode_to_vec()).await;
                }
                if c.imu_done() {
                    break;
                }
            }
        }
    }
    run.flush(&solution_pub).await?;
    series_out(
        &mut run,
        &mut series_file,
        (&errors_pub, &errors_gate),
        &cfg.algorithm,
        &mut errors_published,
    )
    .await;
    let closing = c
        .close(interrupted, cfg.silence_timeout_s, &mut shutdown)
        .await;
    let Some(mut ns) = run.nav else {
        return Err(NavServiceError::NoImu(cfg.ready_timeout_s));
    };
    let last_received = ns.last_index();
    ns.count_missing_through(closing.last_index);
    let id = Identity {
        scenario: cfg.scenario.clone(),
        run_id: k.run_id().to_string(),
        algorithm: cfg.algorithm.clone(),
    };
    let mut report = ns.report(&id);
    report.conclude(
        c.stream.clone(),
        &Ending {
            imu_cut_short: closing.imu_cut_short,
            interrupted,
            silence_timeout_s: cfg.silence_timeout_s,
            solution_problem: None,
        },
    );
    report.stream.latency = run.latency.as_ref().and_then(|(_, h)| h.stats());
    let _ = report_pub.put(report.to_wire().encode_to_vec()).await;
    let t_end_ns = sins_core::units::s_to_ns(report.final_errors.t_s);
    let eor = v1::EndOfRun {
        process: keys::NAV.into(),
        t_end_ns,
        reason: report.status.reason.clone(),
        ..Default::default()
    };
    let _ = eor_pub.put(eor.encode_to_vec()).await;
    if cfg.publish_solution {
        let end = v1::EndOfRun {
            process: cfg.algorithm.clone(),
            t_end_ns,
            last_sample_index: last_received,
            reason: report.status.reason.clone(),
            ..Default::default()
        };
        let _ = session
            .put(k.nav_end_of_run(&cfg.algorithm), end.encode_to_vec())
            .congestion_control(CongestionControl::Block)
            .await;
        // Stay until the solutions' consumers (nav-eval, a monitor) have them all and
        // leave, at most the silence timeout.
        if let Some(p) = &solution_pub
            && let Ok(gate) = sinsbench_bus::MatchGate::new(p).await
        {
            let wait = std::time::Duration::from_secs_f64(cfg.silence_timeout_s);
            if !gate.wait_unmatched(wait, &shutdown).await {
                tracing::warn!(
                    "the solution stream's subscribers were still there {} s after its end",
                    cfg.silence_timeout_s
                );
            }
        }
    }
    let series_written = series_file.map(|mut f| {
        f.write(ns.take_series());
        f.finish()
    });
    Ok(NavOutcome {
        series: ns.series().to_vec(),
        report,
        series_written,
    })
}

/// The series points produced since the last call: to the live error key, and to the
/// series file when there is one (else they stay in the session).
async fn series_out(
    run: &mut Navigating,
    file: &mut Option<SeriesFile>,
    (errors_pub, gate): (&Publisher<'_>, &sinsbench_bus::MatchGate),
    algorithm: &str,
    published: &mut usize,
) {
    let Some(ns) = &mut run.nav else { return };
    let live = gate.matched();
    if let Some(f) = file {
        let points = ns.take_series();
        if live {
            publish_errors(errors_pub, algorithm, &points).await;
        }
        f.write(points);
    } else {
        if live {
            publish_errors(errors_pub, algorithm, &ns.series()[*published..]).await;
        }
        *published = ns.series().len();
    }
}

/// Puts each series point on `nav/{algorithm}/errors` (congestion: dropped, never
/// waited for; series.csv keeps every point).
async fn publish_errors(p: &Publisher<'_>, algorithm: &str, points: &[SeriesPoint]) {
    for pt in points {
        let _ = p.put(error_sample(algorithm, pt).encode_to_vec()).await;
    }
}

/// A series point as its wire message.
pub fn error_sample(algorithm: &str, pt: &SeriesPoint) -> v1::ErrorSample {
    let v = |x: [f64; 3]| v1::Vec3 {
        x: x[0],
        y: x[1],
        z: x[2],
    };
    v1::ErrorSample {
        algorithm: algorithm.to_string(),
        t_ns: sins_core::units::s_to_ns(pt.t_s),
        axis_angle_rad: pt.axis_angle_rad.to_vec(),
        vel_err_enu_mps: Some(v(pt.vel_err_enu_mps)),
        att_err_enu_rad: Some(v(pt.att_err_enu_rad)),
        predicted_vel_err_enu_mps: pt.linear_vel_err_enu_mps.map(v),
    }
}

/// The progress message on `status/nav-client`.
fn status(c: &Consumer, t: f64) -> v1::RunStatus {
    let plan = c.plan();
    v1::RunStatus {
        process: keys::NAV.into(),
        state: v1::RunState::Running as i32,
        t_ns: sins_core::units::s_to_ns(t),
        segment_index: plan.segment_index_at(t) as u32,
        message: if c.open {
            format!(
                "{:.1} s (command mode, {:.1} s queued)",
                t,
                plan.duration_s()
            )
        } else {
            format!("{:.1}/{:.1} s", t, plan.duration_s() + c.tail_s)
        },
    }
}

/// The wire form of our solution at IMU sample `k`.
fn solution_to_wire(algorithm: &str, k: u64, rate_hz: u32, st: &NavState) -> v1::NavSolution {
    let q = st.nav_from_body.quaternion();
    v1::NavSolution {
        algorithm: algorithm.into(),
        sample_index: k,
        t_ns: sins_core::clock::SampleClock::new(rate_hz).t_ns(k),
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
