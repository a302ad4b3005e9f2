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
use sinsbench_bus::consumer::{Consumer, ConsumerError};
use sinsbench_bus::{Keys, keys};
use sinsbench_imu::OutputForm;
use sinsbench_nav::report::{Ending, Identity, ImuStats, Report, SeriesPoint};
use sinsbench_nav::session::NavOptions;
use sinsbench_nav::solution::{OdometryFrames, Scored, solution_from_odometry};
use sinsbench_proto::v1;
use sinsbench_proto::wire::decode;
use std::collections::BTreeMap;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use tokio::sync::watch;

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
    /// ROS 2 navigators' `nav_msgs/msg/Odometry` topics to score, each under its own
    /// algorithm name (which is also in `algorithms`).
    pub ros2_odometry: Vec<Ros2Odometry>,
}

/// A ROS 2 navigator scored from its `nav_msgs/msg/Odometry` topic
/// (docs/protocol.md#ros2).
#[derive(Clone, Debug)]
pub struct Ros2Odometry {
    pub topic: sinsbench_proto::ros2::Ros2Topic,
    /// The name its report carries (and its report folder).
    pub algorithm: String,
    pub frames: OdometryFrames,
}

impl Ros2Odometry {
    /// The algorithm name of a topic: `ros2` and the topic's tokens joined by `_`
    /// (`/ekf/odom` is `ros2_ekf_odom`).
    pub fn algorithm_of(topic: &sinsbench_proto::ros2::Ros2Topic) -> String {
        format!("ros2{}", topic.topic().replace('/', "_"))
    }
}

/// At most this many ROS 2 topics are scored in one run.
pub const MAX_ROS2_TOPICS: usize = 16;

/// One algorithm's result.
#[derive(Clone, Debug)]
pub struct Evaluation {
    pub report: Report,
    pub series: Vec<SeriesPoint>,
}

/// A run the evaluator could not score at all.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error(transparent)]
    Consumer(#[from] ConsumerError),
    #[error(
        "the plan is open (command mode): the evaluator scores plan-mode runs only, \
         where every sample's truth is known when its solution arrives"
    )]
    OpenPlan,
}

fn z<E: std::fmt::Display>(e: E) -> EvalError {
    EvalError::Consumer(sinsbench_bus::consumer::z(e))
}

/// Solutions held before the first IMU batch, at most.
const MAX_HELD_SOLUTIONS: usize = 1_000_000;

/// A solution that arrived before the IMU header (it is scored once the scorer exists).
type Held = (String, v1::NavSolution, u64, Option<f64>);

/// The algorithms' side of a run: per algorithm its scorer (once the IMU header is
/// known), how its stream ended, and the solutions held until then.
struct Scoring {
    algorithms: Vec<String>,
    opts: NavOptions,
    max_lag_s: Option<f64>,
    /// Wall-clock instant of plan time 0 (realtime pacing), for the lag of solutions.
    start_unix_ns: Option<i64>,
    scored: BTreeMap<String, Option<Scored>>,
    held: Vec<Held>,
    eor_seen: BTreeMap<String, bool>,
    had_token: BTreeMap<String, bool>,
    gone: BTreeMap<String, bool>,
    last_solution: BTreeMap<String, Instant>,
    imu_ended_at: Option<Instant>,
    ros2: Vec<Ros2Odometry>,
    /// Odometry that came before the IMU header (the sample rate turns its stamp into
    /// a sample index): by source, with the newest IMU sample then.
    held_odometry: Vec<(usize, sinsbench_proto::ros2::Odometry, u64)>,
}

impl Scoring {
    fn wall_lag(&self, index: u64, rate_hz: u32) -> Option<f64> {
        let start = self.start_unix_ns?;
        let now = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .ok()?
            .as_nanos() as i64;
        let t_k_ns = sins_core::clock::SampleClock::new(rate_hz).t_ns(index);
        // Checked: the start instant comes from the wire.
        Some(now.checked_sub(start)?.checked_sub(t_k_ns)? as f64 * 1e-9)
    }

    /// A batch was accepted: the scorers exist from now on; held solutions are scored.
    fn on_batch(&mut self, c: &Consumer) {
        let h0 = c.header0.expect("a released batch set the header");
        for (a, s) in self.scored.iter_mut() {
            if s.is_none() {
                *s = Some(Scored::new(
                    a,
                    c.plan().clone(),
                    h0.imu_params(),
                    self.opts.clone(),
                    self.max_lag_s,
                ));
            }
        }
        for (a, m, newest, lag) in std::mem::take(&mut self.held) {
            if let Some(Some(s)) = self.scored.get_mut(&a) {
                s.accept(&m, newest, solution_bound(c, newest), lag);
            }
        }
        for (i, m, newest) in std::mem::take(&mut self.held_odometry) {
            let src = &self.ros2[i];
            let decoded = self.convert(c, src, &m);
            if let Some(Some(s)) = self.scored.get_mut(&src.algorithm) {
                match decoded {
                    Ok(m) => s.accept(&m, newest, solution_bound(c, newest), None),
                    Err(e) => s.refuse_message(e),
                }
            }
        }
    }

    /// An `Odometry` as the solution it states, once the IMU header is known.
    fn convert(
        &self,
        c: &Consumer,
        src: &Ros2Odometry,
        m: &sinsbench_proto::ros2::Odometry,
    ) -> Result<v1::NavSolution, String> {
        let rate = c.header0.expect("after the first batch").rate_hz;
        solution_from_odometry(
            m,
            &src.algorithm,
            &c.plan().table.site,
            self.start_unix_ns.unwrap_or(0),
            rate,
            &src.frames,
        )
    }

    /// A message on ROS 2 source `i`'s topic: its key's type hash, its attachment and
    /// its CDR checked, then the solution it states (None: held for the IMU header).
    fn odometry_solution(
        &mut self,
        c: &Consumer,
        i: usize,
        sample: &zenoh::sample::Sample,
    ) -> Option<Result<v1::NavSolution, String>> {
        use sinsbench_proto::ros2;
        let checked = ros2::check_odometry_key(sample.key_expr().as_str())
            .and_then(|()| {
                let a = sample
                    .attachment()
                    .map(|a| a.to_bytes())
                    .unwrap_or_default();
                ros2::parse_attachment(&a).map(|_| ())
            })
            .and_then(|()| ros2::Odometry::from_cdr(&sample.payload().to_bytes()));
        match checked {
            Err(e) => Some(Err(e.to_string())),
            Ok(m) if c.header0.is_none() => {
                self.held_odometry.push((i, m, c.newest_index));
                None
            }
            Ok(m) => Some(self.convert(c, &self.ros2[i], &m)),
        }
    }

    /// Before [`Scoring::on_solution`]: when the solution will be scored far past the
    /// last one, steps that algorithm's linear model there in chunks of 20 000 samples,
    /// yielding between them; returns false when a signal came meanwhile.
    async fn prepare(
        &mut self,
        c: &Consumer,
        alg: &str,
        m: &v1::NavSolution,
        shutdown: &mut watch::Receiver<bool>,
    ) -> bool {
        let Some(Some(s)) = self.scored.get_mut(alg) else {
            return true;
        };
        let Some(index) = s.will_score(m, solution_bound(c, c.newest_index)) else {
            return true;
        };
        while !s.prepare(index, 20_000) {
            tokio::task::yield_now().await;
            if *shutdown.borrow() {
                return false;
            }
        }
        true
    }

    /// A solution of `alg` (decoded from `nav/{algorithm}/solution`, or stated by a
    /// ROS 2 `Odometry`), or why it is refused. Returns whether the solutions held for
    /// want of an IMU header stay within [`MAX_HELD_SOLUTIONS`].
    fn on_solution(
        &mut self,
        c: &mut Consumer,
        alg: &str,
        decoded: Result<v1::NavSolution, String>,
    ) -> bool {
        // Another algorithm's stream: not ours to score.
        if !self.scored.contains_key(alg) {
            return true;
        }
        self.last_solution.insert(alg.to_string(), Instant::now());
        let rate = c.header0.map(|h| h.rate_hz);
        let lag = match &decoded {
            Ok(m) => rate.and_then(|r| self.wall_lag(m.sample_index, r)),
            Err(_) => None,
        };
        let slot = self.scored.get_mut(alg).expect("checked");
        match (decoded, slot) {
            // Count it against the algorithm: it is on its key.
            (Err(e), Some(s)) => s.refuse_message(e),
            (Err(_), None) => c.stream.malformed_messages += 1,
            (Ok(m), Some(s)) => {
                s.accept(&m, c.newest_index, solution_bound(c, c.newest_index), lag)
            }
            (Ok(m), None) => self.held.push((alg.to_string(), m, c.newest_index, lag)),
        }
        self.held.len() + self.held_odometry.len() <= MAX_HELD_SOLUTIONS
    }

    /// A message on `nav/{algorithm}/eor`.
    fn on_algorithm_end(&mut self, c: &mut Consumer, k: &Keys, sample: &zenoh::sample::Sample) {
        if let Some(alg) = k.algorithm_of(sample.key_expr().as_str())
            && self.algorithms.iter().any(|a| a == alg)
        {
            match decode::<v1::EndOfRun>("EndOfRun", &sample.payload().to_bytes()) {
                Ok(_) => {
                    self.eor_seen.insert(alg.to_string(), true);
                }
                Err(_) => c.stream.malformed_messages += 1,
            }
        }
    }

    /// A liveliness change: a stream publisher's (the pipeline's) or an algorithm's
    /// token.
    fn on_alive(&mut self, c: &mut Consumer, k: &Keys, sample: &zenoh::sample::Sample) {
        c.on_alive(sample);
        let Some((name, _)) = k.alive_of(sample.key_expr().as_str()) else {
            return;
        };
        let put = sample.kind() == zenoh::sample::SampleKind::Put;
        if self.algorithms.iter().any(|a| a == name) {
            if put {
                self.had_token.insert(name.to_string(), true);
            } else if self.had_token.get(name).copied().unwrap_or(false) {
                self.gone.insert(name.to_string(), true);
            }
        }
    }

    /// The IMU has ended and every algorithm is complete, ended, gone, or silent for
    /// the silence timeout since the IMU ended.
    fn all_done(&self, c: &Consumer, silence: Duration) -> bool {
        let (Some(e), Some(ended)) = (&c.imu_end, self.imu_ended_at) else {
            return false;
        };
        let last = e.last_sample_index;
        self.scored.iter().all(|(a, s)| {
            // Quiet since its last solution (or since the IMU ended): an end-of-run or a
            // vanished token ends the stream only once what was already on its way has
            // arrived.
            let quiet = self
                .last_solution
                .get(a)
                .copied()
                .unwrap_or(ended)
                .max(ended)
                .elapsed();
            let ended_by_it = self.eor_seen.get(a).copied().unwrap_or(false)
                || self.gone.get(a).copied().unwrap_or(false);
            s.as_ref().is_some_and(|s| s.complete_through(last))
                || (ended_by_it && quiet > DRAIN)
                || quiet > silence
        })
    }
}

/// The last sample index a solution may have now: the IMU's newest sample and at most
/// one batch more, within the plan.
fn solution_bound(c: &Consumer, newest: u64) -> u64 {
    let rate = c
        .header0
        .map_or(sinsbench_imu::config::RATE_RANGE_HZ.1, |h| h.rate_hz);
    newest
        .saturating_add(u64::from(sinsbench_bus::consumer::MAX_BATCH_SAMPLES))
        .min(c.max_index(rate))
}

/// Scores the listed algorithms until the IMU stream has ended and each algorithm's
/// stream is complete, ended, gone or silent; or `shutdown` turns true.
pub async fn run(
    cfg: EvalService,
    session: zenoh::Session,
    mut shutdown: watch::Receiver<bool>,
) -> Result<Vec<Evaluation>, EvalError> {
    let k = &cfg.keys;
    let (mut c, rx) = Consumer::subscribe(&session, k, "nav-eval").await?;
    let sol_sub = session
        .declare_subscriber(k.nav_solution_all())
        .await
        .map_err(z)?;
    let alg_eor_sub = session
        .declare_subscriber(k.nav_end_of_run_all())
        .await
        .map_err(z)?;
    // Each ROS 2 topic's subscriber forwards into one bounded channel (full: Zenoh's
    // thread waits, back-pressure as on our own keys); `_ros2_tx` keeps it open.
    let (ros2_tx, mut ros2_rx) = tokio::sync::mpsc::channel::<(usize, zenoh::sample::Sample)>(1024);
    for (i, src) in cfg.ros2_odometry.iter().enumerate() {
        let sub = session
            .declare_subscriber(src.topic.odometry_subscription())
            .await
            .map_err(z)?;
        let tx = ros2_tx.clone();
        tokio::spawn(async move {
            while let Ok(s) = sub.recv_async().await {
                if tx.send((i, s)).await.is_err() {
                    break;
                }
            }
        });
    }
    let _ros2_tx = ros2_tx;
    let mut report_pubs = Vec::new();
    for a in &cfg.algorithms {
        report_pubs.push(
            session
                .declare_publisher(k.nav_report(a))
                .congestion_control(zenoh::qos::CongestionControl::Block)
                .await
                .map_err(z)?,
        );
    }
    let eor_pub = session
        .declare_publisher(k.end_of_run(keys::EVAL))
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .await
        .map_err(z)?;
    let _alive = session
        .liveliness()
        .declare_token(k.alive(keys::EVAL))
        .await
        .map_err(z)?;
    c.wait_plan(&rx, None, cfg.ready_timeout_s, &mut shutdown)
        .await?;
    if c.open {
        return Err(EvalError::OpenPlan);
    }
    let m0 = c.first.clone().expect("wait_plan sets it");
    let mut sc = Scoring {
        algorithms: cfg.algorithms.clone(),
        opts: cfg.opts.clone(),
        max_lag_s: cfg.max_lag_s,
        start_unix_ns: (m0.pacing == v1::Pacing::Realtime as i32 && m0.start_unix_ns > 0)
            .then_some(m0.start_unix_ns),
        scored: cfg.algorithms.iter().map(|a| (a.clone(), None)).collect(),
        held: Vec::new(),
        eor_seen: Default::default(),
        had_token: Default::default(),
        gone: Default::default(),
        last_solution: Default::default(),
        imu_ended_at: None,
        ros2: cfg.ros2_odometry.clone(),
        held_odometry: Vec::new(),
    };
    let mut interrupted = false;
    let silence = Duration::from_secs_f64(cfg.silence_timeout_s);
    let first_wait = Instant::now() + Duration::from_secs_f64(cfg.ready_timeout_s);
    let mut tick = tokio::time::interval(Duration::from_millis(50));
    while !sc.all_done(&c, silence) {
        tokio::select! {
            // Liveliness first (a publisher's token is known before its messages), the
            // periodic work and the plan before the streams, so a flood delays neither.
            biased;
            s = rx.alive.recv_async() => {
                let Ok(sample) = s else { continue };
                sc.on_alive(&mut c, k, &sample);
            }
            _ = shutdown.changed() => {
                interrupted = true;
                break;
            }
            _ = tick.tick() => {
                c.on_tick();
                let quiet = c.quiet();
                if c.stream.imu_gone && quiet > Duration::from_millis(200) {
                    break;
                }
                // Not while batches wait in our own inbox (our delay, not the IMU's).
                if c.header0.is_some() && c.imu_end.is_none() && quiet > silence && rx.batch.is_empty() {
                    c.stream.imu_silent = true;
                    break;
                }
                if c.header0.is_none() && Instant::now() > first_wait {
                    return Err(EvalError::Consumer(ConsumerError::NoImu(cfg.ready_timeout_s)));
                }
            }
            s = rx.plan.recv_async() => {
                // The plan is closed: any later message on its key is foreign.
                let Ok(sample) = s else { continue };
                c.on_plan(&sample, |_| Ok(()));
            }
            s = sol_sub.recv_async() => {
                let Ok(sample) = s else { continue };
                let Some(alg) = k.algorithm_of(sample.key_expr().as_str()) else { continue };
                let decoded = decode::<v1::NavSolution>("NavSolution", &sample.payload().to_bytes())
                    .map_err(|e| e.to_string());
                // A solution far past the last one scored: the linear model is stepped
                // through the samples between in chunks, so signals are still heard.
                if let Ok(m) = &decoded && !sc.prepare(&c, alg, m, &mut shutdown).await {
                    interrupted = true;
                    break;
                }
                if !sc.on_solution(&mut c, alg, decoded) {
                    // Solutions keep coming and no IMU batch: nothing can be scored.
                    return Err(ConsumerError::NoImu(cfg.ready_timeout_s).into());
                }
            }
            s = ros2_rx.recv() => {
                let Some((i, sample)) = s else { continue };
                let Some(decoded) = sc.odometry_solution(&c, i, &sample) else {
                    if sc.held.len() + sc.held_odometry.len() > MAX_HELD_SOLUTIONS {
                        return Err(ConsumerError::NoImu(cfg.ready_timeout_s).into());
                    }
                    continue;
                };
                let alg = cfg.ros2_odometry[i].algorithm.clone();
                if let Ok(m) = &decoded && !sc.prepare(&c, &alg, m, &mut shutdown).await {
                    interrupted = true;
                    break;
                }
                if !sc.on_solution(&mut c, &alg, decoded) {
                    return Err(ConsumerError::NoImu(cfg.ready_timeout_s).into());
                }
            }
            s = alg_eor_sub.recv_async() => {
                let Ok(sample) = s else { continue };
                sc.on_algorithm_end(&mut c, k, &sample);
            }
            s = rx.imu_eor.recv_async() => {
                let Ok(sample) = s else { continue };
                c.on_imu_end(&sample);
                if c.imu_end.is_some() {
                    sc.imu_ended_at.get_or_insert_with(Instant::now);
                }
            }
            s = rx.batch.recv_async() => {
                let Ok(sample) = s else { break };
                if c.on_batch(&sample).is_some() {
                    sc.on_batch(&c);
                }
            }
        }
    }
    let closing = c
        .close(interrupted, cfg.silence_timeout_s, &mut shutdown)
        .await;
    let Some(h0) = c.header0 else {
        return Err(EvalError::Consumer(ConsumerError::NoImu(
            cfg.ready_timeout_s,
        )));
    };
    let last = closing.last_index;
    let imu_stats = ImuStats {
        rate_hz: h0.rate_hz,
        form: match h0.form {
            OutputForm::Rates => "rates",
            _ => "increments",
        }
        .to_string(),
        samples: c.samples_received,
        lost: last.saturating_sub(c.samples_received),
        out_of_order: c.samples_out_of_order,
    };
    let mut out = Vec::new();
    for ((alg, s), publisher) in std::mem::take(&mut sc.scored).into_iter().zip(&report_pubs) {
        // An algorithm that never got a scorer (no batch came): score nothing.
        let mut s = s.unwrap_or_else(|| {
            Scored::new(
                &alg,
                c.plan().clone(),
                h0.imu_params(),
                cfg.opts.clone(),
                cfg.max_lag_s,
            )
        });
        s.stats.end_of_run = sc.eor_seen.get(&alg).copied().unwrap_or(false);
        s.stats.gone = sc.gone.get(&alg).copied().unwrap_or(false);
        s.finish(last);
        if let Some(why) = &s.stats.first_bad {
            tracing::warn!("nav-eval: {alg}: refused a solution: {why}");
        }
        let id = Identity {
            scenario: cfg.scenario.clone(),
            run_id: k.run_id().to_string(),
            algorithm: alg.clone(),
        };
        let mut report = s.report(imu_stats.clone(), &id);
        report.conclude(
            c.stream.clone(),
            &Ending {
                imu_cut_short: closing.imu_cut_short.clone(),
                interrupted,
                silence_timeout_s: cfg.silence_timeout_s,
                solution_problem: s.problem(cfg.max_lag_s),
            },
        );
        let _ = publisher.put(report.to_wire().encode_to_vec()).await;
        out.push(Evaluation {
            series: s.series().to_vec(),
            report,
        });
    }
    let ok = out.iter().all(|e| e.report.status.ok);
    let eor = v1::EndOfRun {
        process: keys::EVAL.into(),
        t_end_ns: sins_core::clock::SampleClock::new(h0.rate_hz).t_ns(last),
        reason: if ok { "ok".into() } else { "failed".into() },
        ..Default::default()
    };
    let _ = eor_pub.put(eor.encode_to_vec()).await;
    Ok(out)
}
