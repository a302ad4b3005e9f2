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

use crate::report::{Report, SolutionStats, Status, StreamStats};
use crate::service::TruthCheck;
use crate::session::{ImuStats, NavOptions, Scorer};
use crate::strapdown::NavState;
use imu_emu::wire::{BatchHeader, ImuBatch};
use imu_emu::{ImuParams, OutputForm};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use prost::Message;
use sinsbench_bus::wire::decode;
use sinsbench_bus::{Keys, keys};
use sinsbench_proto::v1;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use table_sim::Plan;
use tokio::sync::watch;
use zenoh::qos::CongestionControl;
use zenoh::sample::SampleKind;

/// How long an algorithm's stream must be quiet after its end-of-run, or after its
/// liveliness token went, before the evaluator stops waiting for its solutions.
const DRAIN: Duration = Duration::from_millis(300);

/// Largest accepted deviation of a solution quaternion's norm from 1.
pub const QUATERNION_NORM_TOL: f64 = 1e-6;

/// A solution checked and converted: its sample index and the state.
fn check_solution(
    m: &v1::NavSolution,
    algorithm: &str,
    rate_hz: u32,
) -> Result<(u64, NavState), String> {
    if m.algorithm != algorithm {
        return Err(format!(
            "algorithm = {:?}: must be the key's {algorithm:?}",
            m.algorithm
        ));
    }
    let k = m.sample_index;
    if k == 0 {
        return Err("sample_index = 0: solutions start at sample 1".into());
    }
    // t_k = k / rate, rounded to the nanosecond (i128: no overflow for any u64 index).
    let t_ns_exact =
        (i128::from(k) * 1_000_000_000 + i128::from(rate_hz) / 2) / i128::from(rate_hz);
    if (i128::from(m.t_ns) - t_ns_exact).abs() > 1 {
        return Err(format!(
            "t_ns = {}: sample {k} at {rate_hz} Hz is at {t_ns_exact} ns (1 ns allowed)",
            m.t_ns
        ));
    }
    let p = m.position.as_ref().ok_or("position: missing")?;
    let v = m.vel_enu_mps.as_ref().ok_or("vel_enu_mps: missing")?;
    let q = m.nav_from_body.as_ref().ok_or("nav_from_body: missing")?;
    let finite = [
        ("position.latitude_rad", p.latitude_rad),
        ("position.longitude_rad", p.longitude_rad),
        ("position.height_m", p.height_m),
        ("vel_enu_mps.x", v.x),
        ("vel_enu_mps.y", v.y),
        ("vel_enu_mps.z", v.z),
        ("nav_from_body.w", q.w),
        ("nav_from_body.x", q.x),
        ("nav_from_body.y", q.y),
        ("nav_from_body.z", q.z),
    ];
    if let Some((name, x)) = finite.iter().find(|(_, x)| !x.is_finite()) {
        return Err(format!("{name} = {x}: must be finite"));
    }
    if p.latitude_rad.abs() > std::f64::consts::FRAC_PI_2 {
        return Err(format!(
            "position.latitude_rad = {}: must be within +-pi/2",
            p.latitude_rad
        ));
    }
    let norm = (q.w * q.w + q.x * q.x + q.y * q.y + q.z * q.z).sqrt();
    if (norm - 1.0).abs() > QUATERNION_NORM_TOL {
        return Err(format!(
            "nav_from_body: |q| = {norm}: must be 1 within {QUATERNION_NORM_TOL}"
        ));
    }
    Ok((
        k,
        NavState {
            t_s: k as f64 / f64::from(rate_hz),
            latitude_rad: p.latitude_rad,
            longitude_rad: p.longitude_rad,
            height_m: p.height_m,
            vel_enu_mps: Vector3::new(v.x, v.y, v.z),
            // Taken as sent (bit for bit): a norm within the tolerance is the
            // algorithm's own rounding.
            nav_from_body: UnitQuaternion::new_unchecked(Quaternion::new(q.w, q.x, q.y, q.z)),
        },
    ))
}

/// One algorithm's solution stream being scored.
pub struct Scored {
    pub algorithm: String,
    scorer: Scorer,
    rate_hz: u32,
    pub stats: SolutionStats,
    lag_samples_sum: f64,
    lag_wall_sum: f64,
    lag_wall_n: u64,
    max_lag_s: Option<f64>,
}

impl Scored {
    /// Scoring of `algorithm` on `plan` for the IMU described by `imu`.
    pub fn new(
        algorithm: &str,
        plan: Arc<Plan>,
        imu: ImuParams,
        opts: NavOptions,
        max_lag_s: Option<f64>,
    ) -> Self {
        Self {
            algorithm: algorithm.into(),
            rate_hz: imu.rate_hz,
            scorer: Scorer::new(plan, imu, opts),
            stats: SolutionStats::default(),
            lag_samples_sum: 0.0,
            lag_wall_sum: 0.0,
            lag_wall_n: 0,
            max_lag_s,
        }
    }

    /// Takes one solution message. `imu_newest` is the newest IMU sample seen so far,
    /// `wall_lag_s` the solution's wall-clock lag (realtime pacing only).
    pub fn accept(&mut self, m: &v1::NavSolution, imu_newest: u64, wall_lag_s: Option<f64>) {
        self.stats.received += 1;
        let (k, state) = match check_solution(m, &self.algorithm, self.rate_hz) {
            Ok(x) => x,
            Err(why) => {
                self.refuse(why);
                return;
            }
        };
        if self.scorer.last_index().is_some_and(|l| k <= l) {
            self.stats.out_of_order += 1;
            return;
        }
        // For a rate stream the start state stands at sample 1 and is already in the
        // scorer; a solution there is scored all the same (its errors are the
        // algorithm's own alignment).
        self.scorer.score(k, &state);
        self.stats.scored += 1;
        self.stats.first_index.get_or_insert(k);
        self.stats.last_index = Some(k);
        let lag = imu_newest.saturating_sub(k);
        self.stats.lag_samples_max = self.stats.lag_samples_max.max(lag);
        self.lag_samples_sum += lag as f64;
        self.stats.lag_samples_mean = self.lag_samples_sum / self.stats.scored as f64;
        if let Some(w) = wall_lag_s {
            self.lag_wall_n += 1;
            self.lag_wall_sum += w;
            self.stats.lag_wall_s_max = Some(self.stats.lag_wall_s_max.map_or(w, |m| m.max(w)));
            self.stats.lag_wall_s_mean = Some(self.lag_wall_sum / self.lag_wall_n as f64);
            if self.max_lag_s.is_some_and(|max| w > max) {
                self.stats.late += 1;
            }
        }
    }

    fn refuse(&mut self, why: String) {
        self.stats.bad_values += 1;
        if self.stats.first_bad.is_none() {
            tracing::warn!("nav-eval: {}: refused a solution: {why}", self.algorithm);
            self.stats.first_bad = Some(why);
        }
    }

    /// Whether every solution up to `last` has been scored.
    pub fn complete_through(&self, last: u64) -> bool {
        self.scorer.last_index().is_some_and(|l| l >= last)
    }

    /// Closes the stream at the IMU's last sample `last`: counts what was skipped.
    pub fn finish(&mut self, last: u64) {
        self.stats.expected_last_index = last;
        let scored_in_range = match self.scorer.last_index() {
            Some(l) if l > last => {
                // Solutions past the IMU's last sample cannot measure anything.
                self.refuse(format!(
                    "sample_index = {l}: past the IMU's last sample {last}"
                ));
                self.stats.scored.saturating_sub(1)
            }
            _ => self.stats.scored,
        };
        self.stats.skipped = last.saturating_sub(scored_in_range);
    }

    /// Why the stream is not good, or `None`.
    pub fn problem(&self, max_lag_s: Option<f64>) -> Option<String> {
        let s = &self.stats;
        if s.scored == 0 {
            return Some(format!(
                "no solution from {} ({} received, {} refused{})",
                self.algorithm,
                s.received,
                s.bad_values,
                s.first_bad
                    .as_ref()
                    .map(|b| format!(": {b}"))
                    .unwrap_or_default()
            ));
        }
        if s.bad_values > 0 {
            return Some(format!(
                "{} solutions from {} refused (first: {})",
                s.bad_values,
                self.algorithm,
                s.first_bad.as_deref().unwrap_or("?")
            ));
        }
        if s.skipped > 0 {
            return Some(format!(
                "{} skipped {} of {} samples{}",
                self.algorithm,
                s.skipped,
                s.expected_last_index,
                if s.gone {
                    " (it disappeared)"
                } else if s.end_of_run {
                    " (its end-of-run came early)"
                } else {
                    ""
                }
            ));
        }
        if s.out_of_order > 0 {
            return Some(format!(
                "{} solutions from {} out of order or repeated",
                s.out_of_order, self.algorithm
            ));
        }
        if s.late > 0 {
            return Some(format!(
                "{} solutions from {} later than {} s",
                s.late,
                self.algorithm,
                max_lag_s.unwrap_or(f64::NAN)
            ));
        }
        None
    }

    /// The scorer's report, with the IMU stream as the evaluator saw it.
    pub fn nav_report(&self, imu: ImuStats) -> crate::session::NavReport {
        let mut r = self.scorer.report(imu);
        // Our navigator's settings do not describe a foreign algorithm.
        r.vertical_channel = "external";
        r.delays_compensated = false;
        r
    }
}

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
    pub series: Vec<crate::session::SeriesPoint>,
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
        let estimated = crate::predictions::estimate_delays_from_segments(
            &plan,
            &nav_report.segments,
            crate::predictions::StepMethod::DriftCorrected,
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

#[cfg(test)]
mod tests {
    use super::*;

    fn good(k: u64) -> v1::NavSolution {
        v1::NavSolution {
            algorithm: "a".into(),
            sample_index: k,
            t_ns: (k * 1_000_000) as i64,
            position: Some(v1::Site {
                latitude_rad: 0.9,
                longitude_rad: 0.5,
                height_m: 100.0,
            }),
            vel_enu_mps: Some(v1::Vec3::default()),
            nav_from_body: Some(v1::Quaternion {
                w: 1.0,
                ..Default::default()
            }),
        }
    }

    #[test]
    fn a_good_solution_is_taken_bit_for_bit() {
        let (k, s) = check_solution(&good(5), "a", 1000).unwrap();
        assert_eq!(k, 5);
        assert_eq!(s.t_s, 0.005);
        assert_eq!(s.latitude_rad, 0.9);
        assert_eq!(s.nav_from_body.w, 1.0);
    }

    #[test]
    fn bad_values_are_refused_with_the_field_and_the_limit() {
        type Spoil = Box<dyn Fn(&mut v1::NavSolution)>;
        let cases: Vec<(Spoil, &str)> = vec![
            (Box::new(|m| m.algorithm = "b".into()), "algorithm"),
            (Box::new(|m| m.sample_index = 0), "sample_index"),
            (Box::new(|m| m.t_ns += 2), "t_ns"),
            (
                Box::new(|m| m.vel_enu_mps.as_mut().unwrap().y = f64::NAN),
                "vel_enu_mps.y",
            ),
            (
                Box::new(|m| m.position.as_mut().unwrap().latitude_rad = 2.0),
                "latitude_rad",
            ),
            (
                Box::new(|m| m.nav_from_body.as_mut().unwrap().w = 1.00001),
                "|q|",
            ),
            (Box::new(|m| m.position = None), "position: missing"),
        ];
        for (spoil, field) in cases {
            let mut m = good(5);
            spoil(&mut m);
            let e = check_solution(&m, "a", 1000).unwrap_err();
            assert!(e.contains(field), "{e} should name {field}");
        }
        // 1 ns of rounding is allowed (t_k is rounded to the nanosecond on the wire).
        let mut m = good(1);
        m.t_ns = 1_000_001;
        assert!(check_solution(&m, "a", 1000).is_ok());
        // A rate that does not divide 1e9: t_1 at 3 kHz is 333333.33 ns.
        let mut m = good(1);
        m.t_ns = 333_333;
        assert!(check_solution(&m, "a", 3000).is_ok());
    }
}
