//! The evaluator's run, without IO: scores the navigation solutions that any algorithm
//! publishes on `nav/{algorithm}/solution` (or states as a ROS 2 `Odometry`) against
//! the truth evaluated from the announced plan at each solution's own sample time,
//! through the same stream pipeline as the navigator's ([`Pipeline`]). Each algorithm
//! is an [`Algorithm`]: its scorer (once the IMU header is known), how its stream
//! arrived and how it ended. The run ends when the IMU has ended and every algorithm's
//! stream is complete, ended, gone or silent ([`EvalCore`]'s rule), or by the
//! consumer's stopping rules ([`StreamEnd`]).

use crate::rules::{End, StreamEnd};
use crate::{Action, Congestion, Core, Deadline, Event, Id, Now, Publication, Step, SubKind};
use crate::{Subscription, Wiring};
use prost::Message;
use sinsbench_imu::OutputForm;
use sinsbench_nav::report::{Ending, Identity, ImuStats, Report, SeriesPoint};
use sinsbench_nav::session::NavOptions;
use sinsbench_nav::solution::{OdometryFrames, Scored, solution_from_odometry};
use sinsbench_proto::keys::{self, Keys};
use sinsbench_proto::ros2::{self, Ros2Topic};
use sinsbench_proto::v1;
use sinsbench_proto::wire::decode;
use sinsbench_stream::{ExpectedPlan, MAX_BATCH_SAMPLES, Msg, Pipeline};
use std::collections::VecDeque;
use std::time::Duration;

/// How long an algorithm's stream must be quiet after its end-of-run, or after its
/// liveliness token went, before the evaluator stops waiting for its solutions.
pub const DRAIN: Duration = Duration::from_millis(300);

/// Solutions held before the first IMU batch, at most.
pub const MAX_HELD_SOLUTIONS: usize = 1_000_000;

/// At most this many ROS 2 topics are scored in one run.
pub const MAX_ROS2_TOPICS: usize = 16;

/// The linear model is stepped towards a far solution this many samples at a time,
/// a signal heard between.
const PREPARE_CHUNK: u64 = 20_000;

/// A ROS 2 navigator scored from its `nav_msgs/msg/Odometry` topic
/// (docs/protocol.md#ros2).
#[derive(Clone, Debug)]
pub struct Ros2Odometry {
    pub topic: Ros2Topic,
    /// The name its report carries (and its report folder).
    pub algorithm: String,
    pub frames: OdometryFrames,
}

impl Ros2Odometry {
    /// The algorithm name of a topic: `ros2` and the topic's tokens joined by `_`
    /// (`/ekf/odom` is `ros2_ekf_odom`).
    pub fn algorithm_of(topic: &Ros2Topic) -> String {
        format!("ros2{}", topic.topic().replace('/', "_"))
    }
}

/// What the evaluator runs.
#[derive(Clone, Debug)]
pub struct EvalConfig {
    /// Scoring options (`[nav]` of the scenario: the linear model, the drift window,
    /// the series decimation; the navigator's own settings do not apply).
    pub opts: NavOptions,
    pub keys: Keys,
    /// The algorithms to score (each one's key name; the ROS 2 ones included).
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
    /// The scenario's plan: no other is taken.
    pub expected: ExpectedPlan,
}

/// One algorithm's result.
#[derive(Clone, Debug)]
pub struct Evaluation {
    pub report: Report,
    pub series: Vec<SeriesPoint>,
}

/// The run's result: every algorithm's, and the first put that failed (a report or
/// the end-of-run, which someone on the wire then did not get).
#[derive(Clone, Debug)]
pub struct EvalOutcome {
    pub evaluations: Vec<Evaluation>,
    pub publish_error: Option<String>,
}

/// A run the evaluator could not score at all.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EvalError {
    #[error("no valid plan from table-sim within {0} s")]
    NoPlan(f64),
    #[error("shut down before a plan arrived")]
    Shutdown,
    #[error("no IMU batch within {0} s of the plan")]
    NoImu(f64),
    #[error(
        "{held} solutions wait for the first IMU batch (at most {MAX_HELD_SOLUTIONS}): \
         solutions keep coming and no IMU batch does, so nothing can be scored"
    )]
    TooManyHeld { held: usize },
    #[error(
        "the plan is open (command mode): the evaluator scores plan-mode runs only, \
         where every sample's truth is known when its solution arrives"
    )]
    OpenPlan,
}

pub const SUB_ALIVE: Id = 0;
pub const SUB_PLAN: Id = 1;
pub const SUB_BATCH: Id = 2;
pub const SUB_IMU_EOR: Id = 3;
pub const SUB_TABLE_EOR: Id = 4;
pub const SUB_TRUTH: Id = 5;
pub const SUB_SOLUTIONS: Id = 6;
pub const SUB_ALGORITHM_EOR: Id = 7;
/// The first ROS 2 topic's subscription (the others follow in order).
pub const SUB_ROS2: Id = 8;
pub const PUB_EOR: Id = 0;
/// The first algorithm's report publisher (the others follow in order).
pub const PUB_REPORT: Id = 1;

/// One algorithm's side of the run.
pub struct Algorithm {
    pub name: String,
    /// Its scorer, once the IMU header is known.
    scored: Option<Scored>,
    eor_seen: bool,
    had_token: bool,
    gone: bool,
    last_solution: Option<Duration>,
}

impl Algorithm {
    fn new(name: &str) -> Self {
        Self {
            name: name.to_string(),
            scored: None,
            eor_seen: false,
            had_token: false,
            gone: false,
            last_solution: None,
        }
    }

    /// Its stream is over at `now`: complete through the IMU's last sample, or ended
    /// (end-of-run or token gone) and quiet for [`DRAIN`], or quiet for the silence
    /// timeout, since its last solution or the IMU's end (what was already on its way
    /// arrives first).
    fn done(&self, now: Duration, imu_ended_at: Duration, last: u64, silence: Duration) -> bool {
        let quiet =
            now.saturating_sub(self.last_solution.unwrap_or(imu_ended_at).max(imu_ended_at));
        self.scored
            .as_ref()
            .is_some_and(|s| s.complete_through(last))
            || ((self.eor_seen || self.gone) && quiet > DRAIN)
            || quiet > silence
    }
}

/// A solution that arrived before the IMU header, with the newest IMU sample then and
/// its lag: scored once the scorer exists.
type Held = (usize, v1::NavSolution, u64, Option<f64>);

#[derive(Clone, Copy, Debug, PartialEq)]
enum Phase {
    Plan(Duration),
    Running,
    Closing(Duration),
}

/// The evaluator's run.
pub struct EvalCore {
    cfg: EvalConfig,
    phase: Phase,
    out: VecDeque<Action>,
    failed: Option<EvalError>,
    interrupted: bool,
    pipeline: Pipeline,
    rules: Option<StreamEnd>,
    end: Option<End>,
    /// Wall-clock instant of plan time 0 (realtime pacing), for the lag of solutions.
    start_unix_ns: Option<i64>,
    algorithms: Vec<Algorithm>,
    held: Vec<Held>,
    /// Odometry that came before the IMU header (the sample rate turns its stamp into
    /// a sample index): by source, with the newest IMU sample then.
    held_odometry: Vec<(usize, ros2::Odometry, u64)>,
    imu_ended_at: Option<Duration>,
    /// A solution whose algorithm's linear model is being stepped towards it.
    preparing: Option<(usize, v1::NavSolution, u64, Option<f64>)>,
    publish_error: Option<String>,
    evaluations: Vec<Evaluation>,
}

impl EvalCore {
    pub fn new(cfg: EvalConfig) -> Self {
        Self {
            phase: Phase::Plan(Duration::ZERO),
            out: VecDeque::new(),
            failed: None,
            interrupted: false,
            pipeline: Pipeline::expecting(&cfg.keys, "nav-eval", cfg.expected.clone()),
            rules: None,
            end: None,
            start_unix_ns: None,
            algorithms: cfg.algorithms.iter().map(|a| Algorithm::new(a)).collect(),
            held: Vec::new(),
            held_odometry: Vec::new(),
            imu_ended_at: None,
            preparing: None,
            publish_error: None,
            evaluations: Vec::new(),
            cfg,
        }
    }

    /// The pipeline (its counts and the plan).
    pub fn pipeline(&self) -> &Pipeline {
        &self.pipeline
    }

    fn index_of(&self, name: &str) -> Option<usize> {
        self.algorithms.iter().position(|a| a.name == name)
    }

    fn on_first_plan(&mut self, now: Now, msg: &Msg) {
        if !self.pipeline.on_first_plan(msg) {
            return;
        }
        if self.pipeline.open {
            self.failed = Some(EvalError::OpenPlan);
            return;
        }
        let m = self.pipeline.first.clone().expect("just taken");
        self.start_unix_ns = (m.pacing == v1::Pacing::Realtime as i32 && m.start_unix_ns > 0)
            .then_some(m.start_unix_ns);
        let s = Duration::from_secs_f64;
        self.rules = Some(StreamEnd::new(
            now.mono,
            s(self.cfg.ready_timeout_s),
            s(self.cfg.silence_timeout_s),
            Duration::ZERO,
        ));
        self.phase = Phase::Running;
    }

    /// The last sample index a solution may have now: the IMU's newest sample and at
    /// most one batch more, within the plan.
    fn solution_bound(&self, newest: u64) -> u64 {
        let p = &self.pipeline;
        let rate = p
            .header0
            .map_or(sinsbench_imu::config::RATE_RANGE_HZ.1, |h| h.rate_hz);
        newest
            .saturating_add(u64::from(MAX_BATCH_SAMPLES))
            .min(p.max_index(rate))
    }

    /// How late a solution for sample `index` arrives at `now` (realtime), in s.
    fn wall_lag(&self, now: Now, index: u64) -> Option<f64> {
        let start = self.start_unix_ns?;
        let rate = self.pipeline.header0?.rate_hz;
        let t_k_ns = sins_core::clock::SampleClock::new(rate).t_ns(index);
        // Checked: the start instant comes from the wire.
        Some(now.unix_ns.checked_sub(start)?.checked_sub(t_k_ns)? as f64 * 1e-9)
    }

    fn on_stream(&mut self, now: Now, sub: Id, msg: &Msg) {
        match sub {
            // The plan is closed: any later message on its key is foreign.
            SUB_PLAN => {
                self.pipeline.on_plan(msg, |_| Ok(()));
            }
            SUB_BATCH => {
                if self.pipeline.on_batch(msg, now.mono).is_some() {
                    self.on_imu_batch();
                }
            }
            SUB_IMU_EOR => {
                self.pipeline.on_imu_end(msg);
                if self.pipeline.imu_end.is_some() {
                    self.imu_ended_at.get_or_insert(now.mono);
                }
            }
            SUB_TABLE_EOR => {
                self.pipeline.on_table_end(msg);
            }
            SUB_TRUTH => self.pipeline.on_truth(msg),
            SUB_SOLUTIONS => {
                let Some(i) = self
                    .cfg
                    .keys
                    .algorithm_of(msg.key)
                    .and_then(|a| self.index_of(a))
                else {
                    return; // another algorithm's stream: not ours to score
                };
                let decoded = decode::<v1::NavSolution>("NavSolution", msg.payload)
                    .map_err(|e| e.to_string());
                self.on_solution(now, i, decoded);
            }
            SUB_ALGORITHM_EOR => {
                let Some(i) = self
                    .cfg
                    .keys
                    .algorithm_of(msg.key)
                    .and_then(|a| self.index_of(a))
                else {
                    return;
                };
                match decode::<v1::EndOfRun>("EndOfRun", msg.payload) {
                    Ok(_) => self.algorithms[i].eor_seen = true,
                    Err(e) => self.pipeline.count_malformed(msg.key, &e),
                }
            }
            s => self.on_odometry(now, s - SUB_ROS2, msg),
        }
    }

    /// A batch was accepted: the scorers exist from now on; held solutions are scored.
    fn on_imu_batch(&mut self) {
        let h0 = self
            .pipeline
            .header0
            .expect("a released batch set the header");
        let plan = self.pipeline.plan().clone();
        for a in &mut self.algorithms {
            if a.scored.is_none() {
                a.scored = Some(Scored::new(
                    &a.name,
                    plan.clone(),
                    h0.imu_params(),
                    self.cfg.opts.clone(),
                    self.cfg.max_lag_s,
                ));
            }
        }
        for (i, m, newest, lag) in std::mem::take(&mut self.held) {
            let bound = self.solution_bound(newest);
            if let Some(s) = &mut self.algorithms[i].scored {
                s.accept(&m, newest, bound, lag);
            }
        }
        for (src, m, newest) in std::mem::take(&mut self.held_odometry) {
            let decoded = self.convert(src, &m);
            let bound = self.solution_bound(newest);
            let Some(i) = self.index_of(&self.cfg.ros2_odometry[src].algorithm) else {
                continue;
            };
            if let Some(s) = &mut self.algorithms[i].scored {
                match decoded {
                    Ok(m) => s.accept(&m, newest, bound, None),
                    Err(e) => s.refuse_message(e),
                }
            }
        }
    }

    /// An `Odometry` as the solution it states, once the IMU header is known.
    fn convert(&self, src: usize, m: &ros2::Odometry) -> Result<v1::NavSolution, String> {
        let p = &self.pipeline;
        let rate = p.header0.expect("after the first batch").rate_hz;
        let r = &self.cfg.ros2_odometry[src];
        solution_from_odometry(
            m,
            &r.algorithm,
            &p.plan().table.site,
            self.start_unix_ns.unwrap_or(0),
            rate,
            &r.frames,
        )
    }

    /// A message on ROS 2 source `src`'s topic: its key's type hash, its attachment
    /// and its CDR checked, then the solution it states (held for the IMU header).
    fn on_odometry(&mut self, now: Now, src: usize, msg: &Msg) {
        let Some(r) = self.cfg.ros2_odometry.get(src) else {
            return;
        };
        let Some(i) = self.index_of(&r.algorithm) else {
            return;
        };
        let checked = ros2::check_odometry_key(msg.key)
            .and_then(|()| ros2::parse_attachment(msg.source.unwrap_or_default()).map(|_| ()))
            .and_then(|()| ros2::Odometry::from_cdr(msg.payload));
        let decoded = match checked {
            Err(e) => Err(e.to_string()),
            Ok(m) if self.pipeline.header0.is_none() => {
                self.held_odometry
                    .push((src, m, self.pipeline.newest_index));
                self.check_held();
                return;
            }
            Ok(m) => self.convert(src, &m),
        };
        self.on_solution(now, i, decoded);
    }

    fn check_held(&mut self) {
        let held = self.held.len() + self.held_odometry.len();
        if held > MAX_HELD_SOLUTIONS {
            self.failed = Some(EvalError::TooManyHeld { held });
        }
    }

    /// A solution of algorithm `i`, or why it is refused. One that will be scored far
    /// past the last one waits while that algorithm's linear model is stepped there
    /// ([`EvalCore::step`]).
    fn on_solution(&mut self, now: Now, i: usize, decoded: Result<v1::NavSolution, String>) {
        self.algorithms[i].last_solution = Some(now.mono);
        let lag = match &decoded {
            Ok(m) => self.wall_lag(now, m.sample_index),
            Err(_) => None,
        };
        let newest = self.pipeline.newest_index;
        let bound = self.solution_bound(newest);
        match (decoded, &mut self.algorithms[i].scored) {
            // Counted against the algorithm: it is on its key.
            (Err(e), Some(s)) => s.refuse_message(e),
            (Err(e), None) => self
                .pipeline
                .count_malformed(&self.cfg.keys.nav_solution(&self.algorithms[i].name), &e),
            (Ok(m), Some(s)) => match s.will_score(&m, bound) {
                // Far past the last one scored: the linear model is stepped through the
                // samples between in chunks, so that a signal is still heard.
                Some(index) if !s.prepare(index, PREPARE_CHUNK) => {
                    self.preparing = Some((i, m, newest, lag));
                }
                _ => s.accept(&m, newest, bound, lag),
            },
            (Ok(m), None) => {
                self.held.push((i, m, newest, lag));
                self.check_held();
            }
        }
    }

    fn on_alive(&mut self, key: &str, put: bool) {
        self.pipeline.on_alive(key, put);
        let Some((name, _)) = self.cfg.keys.alive_of(key) else {
            return;
        };
        if let Some(i) = self.index_of(name) {
            let a = &mut self.algorithms[i];
            if put {
                a.had_token = true;
            } else if a.had_token {
                a.gone = true;
            }
        }
    }

    /// The IMU has ended and every algorithm's stream is over.
    fn all_done(&self, now: Duration) -> bool {
        let (Some(e), Some(ended)) = (&self.pipeline.imu_end, self.imu_ended_at) else {
            return false;
        };
        let silence = Duration::from_secs_f64(self.cfg.silence_timeout_s);
        self.algorithms
            .iter()
            .all(|a| a.done(now, ended, e.last_sample_index, silence))
    }

    fn close(&mut self, now: Now) {
        let wait = crate::rules::table_end_wait(
            &self.pipeline,
            self.interrupted,
            self.cfg.silence_timeout_s,
        );
        self.phase = Phase::Closing(now.mono + wait);
    }

    /// Every algorithm's report, concluded with the pipeline's counts, and the
    /// messages that carry them.
    fn conclude(&mut self) -> Result<(), EvalError> {
        let counted = crate::rules::truth_counted(&self.pipeline, self.interrupted);
        let closing = self.pipeline.close(counted);
        let Some(h0) = self.pipeline.header0 else {
            return Err(EvalError::NoImu(self.cfg.ready_timeout_s));
        };
        let p = &self.pipeline;
        let last = closing.last_index;
        let imu_stats = ImuStats {
            rate_hz: h0.rate_hz,
            form: match h0.form {
                OutputForm::Rates => "rates",
                _ => "increments",
            }
            .to_string(),
            samples: p.samples_received,
            lost: last.saturating_sub(p.samples_received),
            out_of_order: p.samples_out_of_order,
        };
        for (j, a) in self.algorithms.iter_mut().enumerate() {
            // An algorithm that never got a scorer (no batch came): score nothing.
            let mut s = a.scored.take().unwrap_or_else(|| {
                Scored::new(
                    &a.name,
                    p.plan().clone(),
                    h0.imu_params(),
                    self.cfg.opts.clone(),
                    self.cfg.max_lag_s,
                )
            });
            s.stats.end_of_run = a.eor_seen;
            s.stats.gone = a.gone;
            s.finish(last);
            if let Some(why) = &s.stats.first_bad {
                tracing::warn!("nav-eval: {}: refused a solution: {why}", a.name);
            }
            let id = Identity {
                scenario: self.cfg.scenario.clone(),
                run_id: self.cfg.keys.run_id().to_string(),
                algorithm: a.name.clone(),
            };
            let mut report = s.report(imu_stats.clone(), &id);
            report.conclude(
                p.stream.clone(),
                &Ending {
                    imu_cut_short: closing.imu_cut_short.clone(),
                    interrupted: self.interrupted,
                    silence_timeout_s: self.cfg.silence_timeout_s,
                    solution_problem: s.problem(self.cfg.max_lag_s),
                },
            );
            self.out.push_back(Action::Publish {
                publisher: PUB_REPORT + j,
                payload: report.to_wire().encode_to_vec(),
                attachment: None,
            });
            self.evaluations.push(Evaluation {
                series: s.series().to_vec(),
                report,
            });
        }
        let ok = self.evaluations.iter().all(|e| e.report.status.ok);
        let eor = v1::EndOfRun {
            process: keys::EVAL.into(),
            t_end_ns: sins_core::clock::SampleClock::new(h0.rate_hz).t_ns(last),
            reason: if ok { "ok" } else { "failed" }.into(),
            ..Default::default()
        };
        self.out.push_back(Action::Publish {
            publisher: PUB_EOR,
            payload: eor.encode_to_vec(),
            attachment: None,
        });
        Ok(())
    }
}

impl EvalCore {
    /// Its own clock, while the streams are open (the scoring at the end is no stall).
    fn own_clock(&mut self, now: Now) {
        if self.end.is_none() && matches!(self.phase, Phase::Plan(_) | Phase::Running) {
            self.pipeline.on_own_clock(now.mono);
        }
    }
}

impl Core for EvalCore {
    type Outcome = Result<EvalOutcome, EvalError>;
    type Output = std::convert::Infallible;

    fn wiring(&self) -> Wiring {
        let k = &self.cfg.keys;
        let sub = |key: String, kind: SubKind| Subscription { key, kind };
        let block = |key: String| Publication {
            key,
            congestion: Congestion::Block,
            watch_matching: false,
        };
        let mut subscriptions = vec![
            sub(k.alive_all(), SubKind::Liveliness),
            sub(k.plan(), SubKind::Queue),
            sub(k.imu_batch(), SubKind::Queue),
            sub(k.end_of_run(keys::IMU), SubKind::Queue),
            sub(k.end_of_run(keys::TABLE), SubKind::Queue),
            sub(k.truth(), SubKind::Inbox),
            sub(k.nav_solution_all(), SubKind::Queue),
            sub(k.nav_end_of_run_all(), SubKind::Queue),
        ];
        for r in &self.cfg.ros2_odometry {
            subscriptions.push(sub(r.topic.odometry_subscription(), SubKind::Queue));
        }
        let mut publishers = vec![block(k.end_of_run(keys::EVAL))];
        publishers.extend(self.algorithms.iter().map(|a| block(k.nav_report(&a.name))));
        Wiring {
            subscriptions,
            publishers,
            queryables: Vec::new(),
            tick: Some(Duration::from_millis(50)),
        }
    }

    /// Before the plan only the plan is read: the streams' messages wait in their
    /// queues (their publishers held back) until it has come, and nothing is lost.
    /// And while many puts wait ([`crate::MAX_PENDING_ACTIONS`]), nothing more is read: a
    /// flood in waits in its queue (its publisher held back) instead of piling up
    /// here, and never leaves as a burst.
    fn accepts(&self, sub: Id) -> bool {
        if self.out.len() >= crate::MAX_PENDING_ACTIONS {
            return false;
        }
        !matches!(self.phase, Phase::Plan(_)) || sub == SUB_PLAN
    }

    fn handle(&mut self, now: Now, event: Event<'_>) {
        self.own_clock(now);
        match event {
            Event::Alive { key, put } => self.on_alive(key, put),
            Event::Message {
                sub,
                key,
                payload,
                source,
                ..
            } => {
                let msg = Msg {
                    key,
                    payload,
                    source,
                };
                match self.phase {
                    Phase::Plan(_) if sub == SUB_PLAN => self.on_first_plan(now, &msg),
                    Phase::Plan(_) if sub == SUB_TRUTH => self.pipeline.on_truth(&msg),
                    // Not taken before the plan ([`Core::accepts`]): here only a
                    // driver's mistake; counted, not lost silently.
                    Phase::Plan(_) => self
                        .pipeline
                        .count_malformed(key, &"a message before the plan"),
                    _ => self.on_stream(now, sub, &msg),
                }
            }
            Event::Dropped { n, .. } => self.pipeline.on_truth_dropped(n),
            Event::Oversized { n } => self.pipeline.on_oversized(n),
            Event::PutFailed { publisher, error } => {
                let what = if publisher == PUB_EOR {
                    "end-of-run".to_string()
                } else {
                    let name = self
                        .algorithms
                        .get(publisher - PUB_REPORT)
                        .map_or("?", |a| a.name.as_str());
                    format!("report of {name}")
                };
                tracing::warn!("nav-eval: could not publish the {what}: {error}");
                self.publish_error
                    .get_or_insert_with(|| format!("could not publish the {what}: {error}"));
            }
            Event::Tick => {
                // Quiet only counts while we take the streams (see NavCore).
                if self.phase == Phase::Running
                    && self.end.is_none()
                    && self.out.len() < crate::MAX_PENDING_ACTIONS
                    && let Some(rules) = &mut self.rules
                {
                    self.end = rules.check(now.mono, &self.pipeline, false, false);
                    if self.end == Some(End::Silent) {
                        self.pipeline.on_silence();
                    }
                }
            }
            Event::Shutdown => match self.phase {
                Phase::Plan(_) => self.failed = Some(EvalError::Shutdown),
                Phase::Running => {
                    self.interrupted = true;
                    self.preparing = None;
                    self.close(now);
                }
                Phase::Closing(_) => self.phase = Phase::Closing(now.mono),
            },
            _ => {}
        }
    }

    fn step(&mut self, now: Now) -> Step<Self::Outcome, Self::Output> {
        self.own_clock(now);
        if let Some(e) = self.failed.clone() {
            return Step::Done(Err(e));
        }
        if let Some(a) = self.out.pop_front() {
            return Step::Act(a);
        }
        // Stepping an algorithm's linear model towards a far solution, in chunks: only
        // a signal comes in between (the other messages wait their turn).
        if let Some((i, m, newest, lag)) = self.preparing.take() {
            let bound = self.solution_bound(newest);
            let s = self.algorithms[i]
                .scored
                .as_mut()
                .expect("preparing has a scorer");
            match s.will_score(&m, bound) {
                Some(index) if !s.prepare(index, PREPARE_CHUNK) => {
                    self.preparing = Some((i, m, newest, lag));
                    return Step::Busy;
                }
                _ => s.accept(&m, newest, bound, lag),
            }
        }
        match self.phase {
            Phase::Plan(deadline) => {
                if deadline == Duration::ZERO {
                    self.phase =
                        Phase::Plan(now.mono + Duration::from_secs_f64(self.cfg.ready_timeout_s));
                    return Step::Act(Action::DeclareToken(self.cfg.keys.alive(keys::EVAL)));
                }
                if now.mono >= deadline {
                    return Step::Done(Err(EvalError::NoPlan(self.cfg.ready_timeout_s)));
                }
                Step::Wait {
                    until: Some(Deadline::coarse(deadline)),
                }
            }
            Phase::Running => match self.end {
                Some(End::NoImu) => Step::Done(Err(EvalError::NoImu(self.cfg.ready_timeout_s))),
                Some(_) => {
                    self.close(now);
                    Step::Yield
                }
                None if self.all_done(now.mono) => {
                    self.close(now);
                    Step::Yield
                }
                None => Step::Wait { until: None },
            },
            Phase::Closing(deadline) => {
                if self.pipeline.stream.table_end_of_run || now.mono >= deadline {
                    if self.evaluations.is_empty() {
                        if let Err(e) = self.conclude() {
                            return Step::Done(Err(e));
                        }
                        return Step::Yield;
                    }
                    return Step::Done(Ok(EvalOutcome {
                        evaluations: std::mem::take(&mut self.evaluations),
                        publish_error: self.publish_error.take(),
                    }));
                }
                Step::Wait {
                    until: Some(Deadline::coarse(deadline)),
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nav::solution_to_wire;
    use crate::table::tests::hold_plan;
    use crate::testing::{Harness, count};
    use sinsbench_imu::ImuParams;
    use sinsbench_imu::generator::Imu;
    use sinsbench_imu::wire::{BatchHeader, batch_to_wire};
    use sinsbench_motion::wire::plan_to_wire;
    use sinsbench_nav::session::NavSession;
    use std::sync::Arc;

    const TABLE: &[u8] = b"7a";
    const IMU: &[u8] = b"1b";

    fn config() -> EvalConfig {
        EvalConfig {
            opts: NavOptions::default(),
            keys: Keys::new("t", "r").unwrap(),
            algorithms: vec!["mine".into()],
            scenario: "test.toml".into(),
            ready_timeout_s: 5.0,
            silence_timeout_s: 3.0,
            max_lag_s: None,
            ros2_odometry: Vec::new(),
            expected: ExpectedPlan::of(&hold_plan(1.0), false),
        }
    }

    /// A 1 s hold at 100 Hz in 10 batches, and a navigator's solution for every sample.
    struct Run {
        h: Harness<EvalCore>,
        k: Keys,
        plan: v1::TablePlan,
        batches: Vec<Vec<u8>>,
        solutions: Vec<Vec<u8>>,
    }

    impl Run {
        fn new(cfg: EvalConfig) -> Self {
            let k = cfg.keys.clone();
            let mut h = Harness::new(EvalCore::new(cfg));
            assert_eq!(
                h.run_until_wait(),
                vec![Action::DeclareToken(k.alive(keys::EVAL))]
            );
            h.alive(&k.alive_source(keys::TABLE, "7a"), true);
            h.alive(&k.alive_source(keys::IMU, "1b"), true);
            h.alive(&k.alive("mine"), true);
            let p = Arc::new(hold_plan(1.0));
            let params = ImuParams::ideal(100, OutputForm::Increments);
            let mut imu = Imu::new(p.clone(), params.clone());
            let mut nav = NavSession::new(p.clone(), params.clone(), NavOptions::default());
            let mut solutions = Vec::new();
            let batches = (0..10)
                .map(|seq| {
                    let s: Vec<_> = (0..10).map(|_| imu.next_sample()).collect();
                    for x in &s {
                        if let Some(k) = nav.push(x) {
                            solutions.push(
                                solution_to_wire("mine", k, 100, nav.state()).encode_to_vec(),
                            );
                        }
                    }
                    let hd = BatchHeader {
                        seq,
                        first_index: s[0].index,
                        rate_hz: 100,
                        form: params.form,
                        delays: params.delays,
                        plan_revision: 0,
                    };
                    batch_to_wire(&hd, &s).encode_to_vec()
                })
                .collect();
            Self {
                h,
                k,
                plan: plan_to_wire(&p),
                batches,
                solutions,
            }
        }

        fn send(&mut self, sub: Id, key: &str, payload: &[u8], source: &[u8]) {
            self.h.message(sub, key, payload, Some(source));
        }

        fn plan(&mut self) {
            let (key, m) = (self.k.plan(), self.plan.encode_to_vec());
            self.send(SUB_PLAN, &key, &m, TABLE);
        }

        fn batches(&mut self, range: std::ops::Range<usize>) {
            let key = self.k.imu_batch();
            for i in range {
                let b = self.batches[i].clone();
                self.send(SUB_BATCH, &key, &b, IMU);
            }
        }

        fn solutions(&mut self, range: std::ops::Range<usize>) {
            let key = self.k.nav_solution("mine");
            for i in range {
                let m = self.solutions[i].clone();
                self.send(SUB_SOLUTIONS, &key, &m, b"");
            }
        }

        fn imu_end(&mut self) {
            let e = v1::EndOfRun {
                process: keys::IMU.into(),
                last_seq: 9,
                batches: 10,
                last_sample_index: 100,
                reason: "plan complete".into(),
                ..Default::default()
            };
            let key = self.k.end_of_run(keys::IMU);
            self.send(SUB_IMU_EOR, &key, &e.encode_to_vec(), IMU);
        }

        fn tick_for(&mut self, d: Duration) {
            for _ in 0..d.as_millis() / 50 {
                self.h.advance(Duration::from_millis(50));
                self.h.event(Event::Tick);
                self.h.run_until_wait();
            }
        }

        fn outcome(&mut self) -> EvalOutcome {
            match self.h.done() {
                Some(Ok(o)) => o,
                other => panic!("{other:?}"),
            }
        }
    }

    #[test]
    fn a_complete_solution_stream_is_scored_and_reported() {
        let mut r = Run::new(config());
        r.plan();
        r.batches(0..10);
        r.solutions(0..100);
        r.imu_end();
        let acts = r.h.run_until_wait();
        assert_eq!(count(&acts, PUB_REPORT), 1);
        assert_eq!(count(&acts, PUB_EOR), 1);
        let out = r.outcome();
        let rep = &out.evaluations[0].report;
        assert_eq!(rep.algorithm, "mine");
        let s = rep.solution.as_ref().unwrap();
        assert_eq!((s.scored, s.skipped, s.bad_values), (100, 0, 0));
    }

    #[test]
    fn solutions_before_the_first_batch_are_held_then_scored() {
        let mut r = Run::new(config());
        r.plan();
        r.solutions(0..10);
        r.batches(0..10);
        r.solutions(10..100);
        r.imu_end();
        let out = r.outcome();
        let s = out.evaluations[0].report.solution.clone().unwrap();
        assert_eq!(s.scored, 100);
    }

    #[test]
    fn an_algorithm_whose_token_went_is_waited_for_only_while_its_tail_drains() {
        let mut r = Run::new(config());
        r.plan();
        r.batches(0..10);
        r.solutions(0..50);
        r.imu_end();
        let k = r.k.clone();
        r.h.alive(&k.alive("mine"), false);
        r.tick_for(Duration::from_millis(250));
        let early = r.h.done();
        assert!(
            early.is_none(),
            "what was on its way may still come: {early:?}"
        );
        r.tick_for(Duration::from_millis(100));
        let out = r.outcome();
        let rep = &out.evaluations[0].report;
        assert!(!rep.status.ok);
        let s = rep.solution.as_ref().unwrap();
        assert!(s.gone && s.scored == 50, "{s:?}");
    }

    #[test]
    fn a_far_solution_steps_the_model_in_chunks_with_only_signals_between() {
        let mut r = Run::new(config());
        r.plan();
        r.batches(0..10);
        // The last solution only: the linear model is stepped through 99 samples (one
        // chunk here), then it is scored; the rest are skipped.
        r.solutions(99..100);
        r.imu_end();
        let out = r.outcome();
        let s = out.evaluations[0].report.solution.clone().unwrap();
        assert_eq!((s.scored, s.skipped), (1, 99));
    }

    #[test]
    fn an_open_plan_or_a_signal_before_the_plan_cannot_be_scored() {
        let mut r = Run::new(EvalConfig {
            expected: ExpectedPlan::of(&hold_plan(1.0), true),
            ..config()
        });
        r.plan.open = true;
        r.plan();
        assert_eq!(r.h.done().map(|o| o.err()), Some(Some(EvalError::OpenPlan)));
        let mut r = Run::new(config());
        r.h.event(Event::Shutdown);
        assert_eq!(r.h.done().map(|o| o.err()), Some(Some(EvalError::Shutdown)));
    }

    #[test]
    fn a_bad_end_of_run_of_an_algorithm_is_counted_malformed() {
        let mut r = Run::new(config());
        r.plan();
        r.batches(0..10);
        let key = r.k.nav_end_of_run("mine");
        r.send(SUB_ALGORITHM_EOR, &key, &[0xff, 0xff], b"");
        r.solutions(0..100);
        r.imu_end();
        let out = r.outcome();
        assert_eq!(out.evaluations[0].report.stream.malformed_messages, 1);
    }

    #[test]
    fn a_silent_imu_ends_the_evaluation() {
        let mut r = Run::new(config());
        r.plan();
        r.batches(0..3);
        r.tick_for(Duration::from_millis(3100));
        let out = r.outcome();
        assert!(out.evaluations[0].report.stream.imu_silent);
    }
}
