//! The navigator's run, without IO: takes the first plan from the announced table,
//! reads the run's streams through the stream pipeline ([`Pipeline`]: sources,
//! revisions, accounting, the truth check), navigates every batch it releases, scores
//! the solution against the truth, answers where the streams stand (`ack/nav-client`,
//! for a restarted publisher), ends the stream by the consumer's stopping rules
//! ([`StreamEnd`]), waits (bounded) for the table's end-of-run so that the truth is
//! counted whole, and concludes the report with the pipeline's counts.

use crate::flow::FlowReport;
use crate::rules::{End, StreamEnd};
use crate::{Action, Congestion, Core, Deadline, Event, Id, Now, Publication, Step, SubKind};
use crate::{Subscription, Wiring};
use prost::Message;
use sinsbench_imu::wire::ImuBatch;
use sinsbench_motion::Plan;
use sinsbench_nav::latency::LatencyHistogram;
use sinsbench_nav::report::{Ending, Identity, Report, SeriesPoint};
use sinsbench_nav::session::{NavOptions, NavSession};
use sinsbench_nav::strapdown::NavState;
use sinsbench_proto::keys::{self, Keys};
use sinsbench_proto::v1;
use sinsbench_stream::{ExpectedPlan, Msg, Pipeline};
use std::collections::{BTreeSet, VecDeque};
use std::sync::Arc;
use std::time::Duration;

/// What the navigator runs.
#[derive(Clone, Debug)]
pub struct NavConfig {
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
    /// Hand the error series to the service as it is produced ([`Step::Output`]: a
    /// file, so that the memory of a run stays flat in its length); otherwise it stays
    /// in [`NavOutcome::series`].
    pub stream_series: bool,
    /// This session's Zenoh id (its token; the attachment of its stream positions).
    pub zid: String,
    /// The scenario's plan: no other is taken.
    pub expected: ExpectedPlan,
    /// The run's required consumers (`[run] wait_for` but the publishers), this one
    /// among them: the others' flow reports are read, to name the one that holds the
    /// stream when it falls silent.
    pub consumers: Vec<String>,
}

/// The run's result.
#[derive(Clone, Debug)]
pub struct NavOutcome {
    pub report: Report,
    /// The series, when it was not handed out as it came.
    pub series: Vec<SeriesPoint>,
    /// The first put that failed (the report, the end-of-run, a solution, a status):
    /// the report is still whole, but someone waiting for it on the wire did not get
    /// it.
    pub publish_error: Option<String>,
}

/// A run that could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NavError {
    #[error("no valid plan from table-sim within {0} s")]
    NoPlan(f64),
    #[error("shut down before a plan arrived")]
    Shutdown,
    #[error("no IMU batch within {0} s of the plan")]
    NoImu(f64),
}

pub const SUB_ALIVE: Id = 0;
pub const SUB_PLAN: Id = 1;
pub const SUB_BATCH: Id = 2;
pub const SUB_IMU_EOR: Id = 3;
pub const SUB_TABLE_EOR: Id = 4;
pub const SUB_TRUTH: Id = 5;
/// The other required consumers' flow reports ([`crate::flow::FlowWatch`]).
pub const SUB_FLOW: Id = 6;
/// The most tokens of required consumers remembered (a flood of forged ones beyond
/// it is not kept).
const MAX_CONSUMER_TOKENS: usize = 4096;
pub const PUB_STATUS: Id = 0;
pub const PUB_REPORT: Id = 1;
pub const PUB_ERRORS: Id = 2;
pub const PUB_EOR: Id = 3;
pub const PUB_SOLUTION: Id = 4;
pub const PUB_SOLUTION_EOR: Id = 5;
/// Where the streams stand, for the publishers' windows ([`crate::flow`]).
pub const PUB_FLOW: Id = 6;
const PUB_NAMES: [&str; 7] = [
    "status",
    "report",
    "error series",
    "end-of-run",
    "solution",
    "solution end-of-run",
    "flow report",
];
pub const Q_ACK: Id = 0;

/// The status goes out at most this often.
const STATUS_EVERY: Duration = Duration::from_millis(200);

/// After a signal, how long an IMU that is already gone has to show (a signal often
/// follows the loss that caused it: compose stops every container once one exits), so
/// that the report names the loss, not just the signal.
pub const SIGNAL_GRACE: Duration = Duration::from_millis(250);

#[derive(Clone, Copy, Debug, PartialEq)]
enum Phase {
    /// Waiting for the first plan, until the deadline (0: not started).
    Plan(Duration),
    Running,
    /// A signal came: until the deadline, for a loss to show.
    Grace(Duration),
    /// The stream is over: waiting (until the deadline) for the table's end-of-run.
    Closing(Duration),
    /// The report is out: waiting (until the deadline) for the solution's
    /// subscribers to have it all and leave.
    Draining(Duration),
}

/// A realtime run's sample latencies: from each sample's wall-clock instant (the plan's
/// start plus its nominal time) to the transport handing its batch to this process, and
/// to its batch reaching the navigator (after the driver's queue; for a batch held until
/// the plan reached it, when it was released).
struct Latencies {
    start_ns: i64,
    received: LatencyHistogram,
    navigated: LatencyHistogram,
}

/// The navigator's run.
pub struct NavCore {
    cfg: NavConfig,
    phase: Phase,
    out: VecDeque<Action>,
    failed: Option<NavError>,
    interrupted: bool,
    pipeline: Pipeline,
    rules: Option<StreamEnd>,
    end: Option<End>,
    nav: Option<NavSession>,
    /// Realtime pacing: the samples' latencies from their instants.
    latency: Option<Latencies>,
    /// Series points handed out or published so far (when they stay in the session).
    published: usize,
    live: bool,
    solution_matched: bool,
    last_status: Option<Duration>,
    publish_error: Option<String>,
    /// When to tell the publishers where the streams stand.
    flow: FlowReport,
    /// Where the other required consumers stand, by their flow reports.
    watch: crate::flow::FlowWatch,
    /// The tokens of required consumers that are up.
    consumer_tokens: BTreeSet<String>,
    report: Option<Report>,
    /// The series handed out as it came, waiting for the next output step.
    pending_series: Vec<SeriesPoint>,
}

impl NavCore {
    pub fn new(cfg: NavConfig) -> Self {
        Self {
            phase: Phase::Plan(Duration::ZERO),
            out: VecDeque::new(),
            failed: None,
            interrupted: false,
            pipeline: Pipeline::expecting(&cfg.keys, "nav-client", cfg.expected.clone()),
            rules: None,
            end: None,
            nav: None,
            latency: None,
            published: 0,
            live: false,
            solution_matched: false,
            last_status: None,
            publish_error: None,
            flow: FlowReport::default(),
            watch: crate::flow::FlowWatch::new(&cfg.keys, &cfg.consumers, keys::NAV),
            consumer_tokens: BTreeSet::new(),
            report: None,
            pending_series: Vec::new(),
            cfg,
        }
    }

    /// The pipeline (its counts and the plan), for tests and monitors.
    pub fn pipeline(&self) -> &Pipeline {
        &self.pipeline
    }

    fn put(&mut self, publisher: Id, payload: Vec<u8>) {
        self.out.push_back(Action::Publish {
            publisher,
            payload,
            attachment: None,
        });
    }

    fn on_first_plan(&mut self, now: Now, msg: &Msg) {
        if !self.pipeline.on_first_plan(msg) {
            return;
        }
        let m = self.pipeline.first.clone().expect("just taken");
        if m.pacing == v1::Pacing::Realtime as i32 && m.start_unix_ns > 0 {
            self.latency = Some(Latencies {
                start_ns: m.start_unix_ns,
                navigated: LatencyHistogram::default(),
                received: LatencyHistogram::default(),
            });
        }
        let s = Duration::from_secs_f64;
        self.rules = Some(StreamEnd::new(
            now.mono,
            s(self.cfg.ready_timeout_s),
            s(self.cfg.silence_timeout_s),
            s(self.cfg.resume_window_s),
        ));
        self.phase = Phase::Running;
    }

    /// A message on one of the streams while a plan is known.
    fn on_stream(&mut self, now: Now, sub: Id, msg: &Msg, received_unix_ns: Option<i64>) {
        match sub {
            SUB_PLAN => {
                let before = self.pipeline.plan().clone();
                let nav = &mut self.nav;
                let released = self.pipeline.on_plan(msg, |p| extend(nav, p, &before));
                // Held until the plan reached them: usable from now on.
                for b in &released {
                    self.navigate(b, now.unix_ns, now.unix_ns);
                }
            }
            SUB_BATCH => {
                if let Some(b) = self.pipeline.on_batch(msg, now.mono) {
                    self.navigate(&b, received_unix_ns.unwrap_or(now.unix_ns), now.unix_ns);
                    self.status(now);
                }
                self.flow.consumed(msg.payload.len());
                self.report_flow(false);
            }
            SUB_IMU_EOR => self.pipeline.on_imu_end(msg),
            SUB_TABLE_EOR => {
                self.pipeline.on_table_end(msg);
            }
            _ => {
                self.pipeline.on_truth(msg);
                self.flow.consumed(msg.payload.len());
                self.report_flow(false);
            }
        }
    }

    /// Where the streams stand, to the publishers, when a report is due
    /// ([`crate::flow::FlowReport`]).
    fn report_flow(&mut self, tick: bool) {
        let position = self.pipeline.flow_position(keys::NAV);
        if let Some(payload) = self.flow.due(&position, tick) {
            self.out.push_back(Action::Publish {
                publisher: PUB_FLOW,
                payload,
                attachment: Some(self.cfg.zid.clone().into_bytes()),
            });
        }
    }

    /// Navigates one batch the pipeline released in order, which the transport handed
    /// over at `received_ns` and which reached the navigator at `arrival_ns` (or was
    /// released, when it had been held; Unix ns, both).
    fn navigate(&mut self, batch: &ImuBatch, received_ns: i64, arrival_ns: i64) {
        if let Some(l) = &mut self.latency {
            for s in &batch.samples {
                let instant_ns = l.start_ns.saturating_add(s.t_ns);
                l.navigated.record_ns(arrival_ns.saturating_sub(instant_ns));
                l.received.record_ns(received_ns.saturating_sub(instant_ns));
            }
        }
        let h0 = self
            .pipeline
            .header0
            .expect("a released batch set the header");
        let (opts, plan) = (&self.cfg.opts, self.pipeline.plan());
        let ns = self
            .nav
            .get_or_insert_with(|| NavSession::new(plan.clone(), h0.imu_params(), opts.clone()));
        for s in &batch.samples {
            if let Some(k) = ns.push(s)
                && self.cfg.publish_solution
            {
                let m = solution_to_wire(&self.cfg.algorithm, k, h0.rate_hz, ns.state());
                self.out.push_back(Action::Publish {
                    publisher: PUB_SOLUTION,
                    payload: m.encode_to_vec(),
                    attachment: None,
                });
            }
        }
        self.series_out();
    }

    /// The series points produced since the last call: to the live error key while
    /// someone listens, and to the service when it writes them as they come.
    fn series_out(&mut self) {
        let Some(ns) = &mut self.nav else { return };
        let points = if self.cfg.stream_series {
            ns.take_series()
        } else {
            let new = ns.series()[self.published..].to_vec();
            self.published = ns.series().len();
            new
        };
        if self.live {
            for pt in &points {
                let m = error_sample(&self.cfg.algorithm, pt).encode_to_vec();
                self.out.push_back(Action::Publish {
                    publisher: PUB_ERRORS,
                    payload: m,
                    attachment: None,
                });
            }
        }
        if self.cfg.stream_series {
            self.pending_series.extend(points);
        }
    }

    fn status(&mut self, now: Now) {
        if self
            .last_status
            .is_some_and(|t| now.mono.saturating_sub(t) < STATUS_EVERY)
        {
            return;
        }
        let Some(ns) = &self.nav else { return };
        self.last_status = Some(now.mono);
        let m = status(&self.pipeline, ns.state().t_s).encode_to_vec();
        self.put(PUB_STATUS, m);
    }

    /// In an open plan with nothing queued, the IMU is legitimately idle (fast pacing,
    /// waiting for the next command).
    fn idle(&self) -> bool {
        let p = &self.pipeline;
        p.open
            && self.nav.as_ref().zip(p.header0).is_some_and(|(ns, h)| {
                let lead_s = h.delays.max_abs_ns() as f64 * 1e-9;
                ns.state().t_s >= p.plan().duration_s() - lead_s - 1.0 / f64::from(h.rate_hz)
            })
    }

    /// Whether the stream is over now, and why.
    /// Its own clock, while the streams are open (the work at the end, the report and
    /// the fit, is no stall).
    fn own_clock(&mut self, now: Now) {
        if self.end.is_none() && matches!(self.phase, Phase::Plan(_) | Phase::Running) {
            self.pipeline.on_own_clock(now.mono);
        }
    }

    fn check_end(&mut self, now: Now) {
        // Quiet only counts while we take the stream: held back behind our own puts
        // (a slow subscriber of ours), the delay is ours, not the IMU's silence.
        if self.end.is_some()
            || self.phase != Phase::Running
            || self.out.len() >= crate::MAX_PENDING_ACTIONS
        {
            return;
        }
        let idle = self.idle();
        let Some(rules) = &mut self.rules else { return };
        self.end = rules.check(now.mono, &self.pipeline, idle, true);
        if self.end == Some(End::Silent) {
            self.pipeline.on_silence();
            let our_next_index = self.pipeline.position(keys::NAV).next_index;
            self.pipeline.stream.silent_behind = self
                .watch
                .holder(&self.consumer_tokens, our_next_index)
                .map(|h| sinsbench_nav::report::ConsumerBehind {
                    process: h.process,
                    session: sinsbench_stream::quoted(&h.zid),
                    next_index: h.next_index,
                    our_next_index,
                });
        }
    }

    /// The stream is over: the wait for the table's end-of-run, when the truth is to
    /// be counted and it has not come.
    fn close(&mut self, now: Now) {
        let wait = crate::rules::table_end_wait(
            &self.pipeline,
            self.interrupted,
            self.cfg.silence_timeout_s,
        );
        self.phase = Phase::Closing(now.mono + wait);
    }

    /// The report, concluded with the pipeline's counts, and its messages.
    fn conclude(&mut self, now: Now) -> Result<(), NavError> {
        let counted = crate::rules::truth_counted(&self.pipeline, self.interrupted);
        let closing = self.pipeline.close(counted);
        self.series_out();
        let Some(ns) = &mut self.nav else {
            return Err(NavError::NoImu(self.cfg.ready_timeout_s));
        };
        let last_received = ns.last_index();
        ns.count_missing_through(closing.last_index);
        let id = Identity {
            scenario: self.cfg.scenario.clone(),
            run_id: self.cfg.keys.run_id().to_string(),
            algorithm: self.cfg.algorithm.clone(),
        };
        let mut report = ns.report(&id);
        report.conclude(
            self.pipeline.stream.clone(),
            &Ending {
                imu_cut_short: closing.imu_cut_short,
                interrupted: self.interrupted,
                silence_timeout_s: self.cfg.silence_timeout_s,
                solution_problem: None,
            },
        );
        if let Some(l) = &self.latency {
            report.stream.latency = l.navigated.stats();
            report.stream.latency_at_receipt = l.received.stats();
        }
        self.put(PUB_REPORT, report.to_wire().encode_to_vec());
        let t_end_ns = sins_core::units::s_to_ns(report.final_errors.t_s);
        let eor = v1::EndOfRun {
            process: keys::NAV.into(),
            t_end_ns,
            reason: report.status.reason.clone(),
            ..Default::default()
        };
        self.put(PUB_EOR, eor.encode_to_vec());
        if self.cfg.publish_solution {
            let end = v1::EndOfRun {
                process: self.cfg.algorithm.clone(),
                t_end_ns,
                last_sample_index: last_received,
                reason: report.status.reason.clone(),
                ..Default::default()
            };
            self.put(PUB_SOLUTION_EOR, end.encode_to_vec());
        }
        self.report = Some(report);
        // Stay until the solutions' consumers (nav-eval, a monitor) have them all and
        // leave, at most the silence timeout.
        let wait = if self.cfg.publish_solution {
            Duration::from_secs_f64(self.cfg.silence_timeout_s)
        } else {
            Duration::ZERO
        };
        self.phase = Phase::Draining(now.mono + wait);
        Ok(())
    }

    fn outcome(&mut self) -> NavOutcome {
        let series = match (&mut self.nav, self.cfg.stream_series) {
            (Some(ns), false) => ns.series().to_vec(),
            _ => Vec::new(),
        };
        NavOutcome {
            report: self.report.take().expect("concluded"),
            series,
            publish_error: self.publish_error.take(),
        }
    }
}

/// A later plan revision: the navigator refuses one that changes motion it has
/// already read.
fn extend(nav: &mut Option<NavSession>, plan: &Arc<Plan>, before: &Plan) -> Result<(), String> {
    match nav {
        Some(ns) => ns.extend_plan(plan.clone()).map_err(|e| e.to_string()),
        None => plan
            .first_change_after(before)
            .map(|_| ())
            .ok_or_else(|| "not an extension of the current plan".to_string()),
    }
}

impl Core for NavCore {
    type Outcome = Result<NavOutcome, NavError>;
    /// Rows of the error series, as they are produced ([`NavConfig::stream_series`]).
    type Output = Vec<SeriesPoint>;

    fn wiring(&self) -> Wiring {
        let k = &self.cfg.keys;
        let sub = |key: String, kind: SubKind| Subscription { key, kind };
        let publication = |key: String, congestion, watch_matching| Publication {
            key,
            congestion,
            watch_matching,
        };
        let alg = &self.cfg.algorithm;
        Wiring {
            subscriptions: vec![
                sub(k.alive_all(), SubKind::Liveliness),
                sub(k.plan(), SubKind::Queue),
                sub(k.imu_batch(), SubKind::Queue),
                sub(k.end_of_run(keys::IMU), SubKind::Queue),
                sub(k.end_of_run(keys::TABLE), SubKind::Queue),
                // The table's transport is back-pressured rather than truth lost when
                // it sends faster than the navigator checks.
                sub(k.truth(), SubKind::Inbox),
                // Not our own reports: a blocking put of ours must not wait on our
                // own queue.
                sub(k.flow_all(), SubKind::Others),
            ],
            publishers: vec![
                publication(k.status(keys::NAV), Congestion::Drop, false),
                publication(k.nav_report(alg), Congestion::Block, false),
                // For monitors (the live view): never blocks the run, and is encoded
                // and put only while someone subscribes.
                publication(k.nav_errors(alg), Congestion::Drop, true),
                publication(k.end_of_run(keys::NAV), Congestion::Block, false),
                publication(k.nav_solution(alg), Congestion::Block, true),
                publication(k.nav_end_of_run(alg), Congestion::Block, false),
                publication(k.flow(keys::NAV), Congestion::Block, false),
            ],
            queryables: vec![k.ack(keys::NAV)],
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
        !matches!(self.phase, Phase::Plan(_)) || sub == SUB_PLAN || sub == SUB_FLOW
    }

    fn handle(&mut self, now: Now, event: Event<'_>) {
        self.own_clock(now);
        match event {
            Event::Alive { key, put } => {
                self.pipeline.on_alive(key, put);
                let consumer =
                    self.cfg.keys.alive_of(key).is_some_and(|(p, z)| {
                        z.is_some() && self.cfg.consumers.iter().any(|c| c == p)
                    });
                if !put {
                    self.consumer_tokens.remove(key);
                } else if consumer && self.consumer_tokens.len() < MAX_CONSUMER_TOKENS {
                    self.consumer_tokens.insert(key.to_string());
                }
            }
            Event::Message {
                sub: SUB_FLOW,
                key,
                payload,
                source,
                ..
            } => self
                .watch
                .on_report(key, payload, source, &self.consumer_tokens),
            Event::Message {
                sub,
                key,
                payload,
                source,
                received_unix_ns,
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
                    _ => self.on_stream(now, sub, &msg, received_unix_ns),
                }
            }
            Event::Dropped { n, .. } => self.pipeline.on_truth_dropped(n),
            Event::Oversized { n } => self.pipeline.on_oversized(n),
            Event::Matched { publisher, matched } => match publisher {
                PUB_ERRORS => self.live = matched,
                PUB_SOLUTION => self.solution_matched = matched,
                _ => {}
            },
            Event::Query {
                queryable: Q_ACK,
                query,
                ..
            } => {
                // Where the streams stand for us, for a restarted publisher to resume
                // from (answered before the plan too: a starting table or IMU asks
                // first, and must not wait for its query's timeout).
                let pos = self.pipeline.position(keys::NAV).encode_to_vec();
                self.out.push_back(Action::Reply {
                    query,
                    payload: pos,
                    attachment: Some(self.cfg.zid.clone().into_bytes()),
                });
            }
            Event::PutFailed { publisher, error } => {
                let what = PUB_NAMES.get(publisher).copied().unwrap_or("message");
                tracing::warn!("nav-client: could not publish the {what}: {error}");
                self.publish_error
                    .get_or_insert_with(|| format!("could not publish the {what}: {error}"));
            }
            Event::Tick => {
                self.check_end(now);
                self.report_flow(true);
            }
            Event::Shutdown => match self.phase {
                Phase::Plan(_) => self.failed = Some(NavError::Shutdown),
                Phase::Running => {
                    self.interrupted = true;
                    self.phase = Phase::Grace(now.mono + SIGNAL_GRACE);
                }
                // A signal ends the waits at the end (the run itself was over).
                Phase::Closing(_) => self.phase = Phase::Closing(now.mono),
                Phase::Draining(_) => self.phase = Phase::Draining(now.mono),
                Phase::Grace(_) => {}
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
        if !self.pending_series.is_empty() {
            return Step::Output(std::mem::take(&mut self.pending_series));
        }
        match self.phase {
            Phase::Plan(deadline) => {
                if deadline == Duration::ZERO {
                    self.phase = Phase::Plan(now.mono + secs(self.cfg.ready_timeout_s));
                    // Subscribed first, then where we stand (the publishers pace their
                    // streams on it), then the token: the table starts once it is up.
                    self.report_flow(false);
                    let token = self.cfg.keys.alive_source(keys::NAV, &self.cfg.zid);
                    self.out.push_back(Action::DeclareToken(token));
                    return Step::Yield;
                }
                if now.mono >= deadline {
                    return Step::Done(Err(NavError::NoPlan(self.cfg.ready_timeout_s)));
                }
                Step::Wait {
                    until: Some(Deadline::coarse(deadline)),
                }
            }
            Phase::Running => {
                if self.pipeline.imu_done() {
                    self.end = Some(End::Complete);
                }
                match self.end {
                    Some(End::NoImu) => Step::Done(Err(NavError::NoImu(self.cfg.ready_timeout_s))),
                    Some(_) => {
                        self.close(now);
                        Step::Yield
                    }
                    None => Step::Wait { until: None },
                }
            }
            Phase::Grace(deadline) => {
                if self.pipeline.stream.imu_gone || now.mono >= deadline {
                    self.close(now);
                    return Step::Yield;
                }
                Step::Wait {
                    until: Some(Deadline::coarse(deadline)),
                }
            }
            Phase::Closing(deadline) => {
                // The IMU may finish before the table has sent all its truth (fast
                // pacing publishes it as fast as it can); the table's end-of-run
                // follows its last truth message on the same session, so once it is
                // here every truth message sent has come.
                if self.pipeline.stream.table_end_of_run || now.mono >= deadline {
                    if let Err(e) = self.conclude(now) {
                        return Step::Done(Err(e));
                    }
                    return Step::Yield;
                }
                Step::Wait {
                    until: Some(Deadline::coarse(deadline)),
                }
            }
            Phase::Draining(deadline) => {
                if !self.solution_matched || now.mono >= deadline {
                    if self.solution_matched {
                        tracing::warn!(
                            "the solution stream's subscribers were still there {} s after its end",
                            self.cfg.silence_timeout_s
                        );
                    }
                    return Step::Done(Ok(self.outcome()));
                }
                Step::Wait {
                    until: Some(Deadline::coarse(deadline)),
                }
            }
        }
    }
}

fn secs(s: f64) -> Duration {
    Duration::from_secs_f64(s)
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
fn status(p: &Pipeline, t: f64) -> v1::RunStatus {
    let plan = p.plan();
    v1::RunStatus {
        process: keys::NAV.into(),
        state: v1::RunState::Running as i32,
        t_ns: sins_core::units::s_to_ns(t),
        segment_index: plan.segment_index_at(t) as u32,
        message: if p.open {
            format!(
                "{:.1} s (command mode, {:.1} s queued)",
                t,
                plan.duration_s()
            )
        } else {
            format!("{:.1}/{:.1} s", t, plan.duration_s() + p.tail_s)
        },
    }
}

/// The wire form of our solution at IMU sample `k`.
pub fn solution_to_wire(algorithm: &str, k: u64, rate_hz: u32, st: &NavState) -> v1::NavSolution {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::table::tests::hold_plan;
    use crate::testing::{Harness, Shape, count, payloads, published, shapes};
    use sinsbench_imu::generator::Imu;
    use sinsbench_imu::wire::{BatchHeader, batch_to_wire};
    use sinsbench_imu::{ImuParams, OutputForm};
    use sinsbench_motion::wire::{plan_to_wire, truth_to_wire};

    const TABLE: &[u8] = b"7a";
    const IMU: &[u8] = b"1b";

    fn config() -> NavConfig {
        NavConfig {
            opts: NavOptions {
                series_every_s: Some(0.1),
                ..NavOptions::default()
            },
            keys: Keys::new("t", "r").unwrap(),
            algorithm: "sins".into(),
            scenario: "test.toml".into(),
            ready_timeout_s: 5.0,
            silence_timeout_s: 3.0,
            resume_window_s: 0.0,
            publish_solution: false,
            stream_series: false,
            zid: "ee".into(),
            expected: ExpectedPlan::of(&hold_plan(1.0), false),
            consumers: vec!["nav-client".into(), "recorder".into()],
        }
    }

    /// A 1 s hold at 100 Hz in 10 batches, with its truth at 10 Hz.
    struct Run {
        h: Harness<NavCore>,
        k: Keys,
        plan: v1::TablePlan,
        batches: Vec<Vec<u8>>,
        truth: Vec<Vec<u8>>,
    }

    impl Run {
        fn new(cfg: NavConfig) -> Self {
            let k = cfg.keys.clone();
            let mut h = Harness::new(NavCore::new(cfg));
            let first = h.run_until_wait();
            // Where it stands (the start), then its token (docs/protocol.md#flow).
            assert_eq!(shapes(&first), vec![published(PUB_FLOW), Shape::Token]);
            assert_eq!(
                first[1],
                Action::DeclareToken(k.alive_source(keys::NAV, "ee"))
            );
            let start = v1::StreamPosition::decode(&payloads(&first, PUB_FLOW)[0][..]).unwrap();
            assert_eq!((start.next_seq, start.next_index, start.plan), (0, 1, None));
            h.alive(&k.alive_source(keys::TABLE, "7a"), true);
            h.alive(&k.alive_source(keys::IMU, "1b"), true);
            let p = Arc::new(hold_plan(1.0));
            let mut plan = plan_to_wire(&p);
            plan.truth_rate_hz = 10.0;
            let params = ImuParams::ideal(100, OutputForm::Increments);
            let mut imu = Imu::new(p.clone(), params.clone());
            let batches = (0..10)
                .map(|seq| {
                    let s: Vec<_> = (0..10).map(|_| imu.next_sample()).collect();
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
            let truth = (0..=10)
                .map(|i| truth_to_wire(&p, &p.truth(f64::from(i) * 0.1)).encode_to_vec())
                .collect();
            Self {
                h,
                k,
                plan,
                batches,
                truth,
            }
        }

        fn send(&mut self, sub: Id, payload: &[u8], source: &[u8]) {
            let key = match sub {
                SUB_PLAN => self.k.plan(),
                SUB_BATCH => self.k.imu_batch(),
                SUB_IMU_EOR => self.k.end_of_run(keys::IMU),
                SUB_TABLE_EOR => self.k.end_of_run(keys::TABLE),
                _ => self.k.truth(),
            };
            self.h.message(sub, &key, payload, Some(source));
        }

        fn plan(&mut self) {
            let m = self.plan.encode_to_vec();
            self.send(SUB_PLAN, &m, TABLE);
        }

        fn batches(&mut self, range: std::ops::Range<usize>) {
            for i in range {
                let b = self.batches[i].clone();
                self.send(SUB_BATCH, &b, IMU);
            }
        }

        fn truth(&mut self) {
            for t in self.truth.clone() {
                self.send(SUB_TRUTH, &t, TABLE);
            }
        }

        fn imu_end(&mut self, last_seq: u64, reason: &str) {
            let e = v1::EndOfRun {
                process: keys::IMU.into(),
                last_seq,
                batches: last_seq + 1,
                last_sample_index: 100,
                reason: reason.into(),
                ..Default::default()
            };
            self.send(SUB_IMU_EOR, &e.encode_to_vec(), IMU);
        }

        fn table_end(&mut self) {
            let e = v1::EndOfRun {
                process: keys::TABLE.into(),
                reason: "plan complete".into(),
                ..Default::default()
            };
            self.send(SUB_TABLE_EOR, &e.encode_to_vec(), TABLE);
        }

        /// Ticks every 50 ms for `d`.
        fn tick_for(&mut self, d: Duration) {
            let n = d.as_millis() / 50;
            for _ in 0..n {
                self.h.advance(Duration::from_millis(50));
                self.h.event(Event::Tick);
                self.h.run_until_wait();
            }
        }

        fn report(&mut self) -> NavOutcome {
            match self.h.done() {
                Some(Ok(o)) => o,
                other => panic!("{other:?}"),
            }
        }
    }

    #[test]
    fn a_whole_stream_is_navigated_and_reported_ok() {
        let mut r = Run::new(config());
        r.plan();
        r.truth();
        r.batches(0..10);
        r.imu_end(9, "plan complete");
        // The IMU is done; the table's end-of-run says all its truth came.
        assert!(r.h.done().is_none());
        r.table_end();
        let acts = r.h.run_until_wait();
        assert!(
            count(&acts, PUB_REPORT) == 1 && count(&acts, PUB_EOR) == 1,
            "{:?}",
            shapes(&acts)
        );
        let out = r.report();
        assert!(out.report.status.ok, "{}", out.report.status.reason);
        assert_eq!(out.report.imu.samples, 100);
        assert_eq!(out.report.stream.truth_messages, 11);
        assert_eq!(out.report.stream.truth_mismatches, 0);
        assert!(out.publish_error.is_none());
        assert!(!out.series.is_empty());
    }

    #[test]
    fn a_realtime_run_reports_latency_at_receipt_and_at_the_navigator_apart() {
        let mut r = Run::new(config());
        let start_ns = r.h.now.unix_ns;
        r.plan.pacing = v1::Pacing::Realtime as i32;
        r.plan.start_unix_ns = start_ns;
        r.plan();
        r.truth();
        // Each batch of ten 10 ms samples handed over 1 ms after its last sample's
        // instant, and fed to the core 2 ms after that (it waited in the driver's queue).
        for i in 0..10 {
            let last_ns = start_ns + (10 * i + 10) * 10_000_000;
            let fed_ns = last_ns + 3_000_000;
            r.h.advance(Duration::from_nanos((fed_ns - r.h.now.unix_ns) as u64));
            let (key, b) = (r.k.imu_batch(), r.batches[i as usize].clone());
            r.h.message_received_at(SUB_BATCH, &key, &b, Some(IMU), Some(fed_ns - 2_000_000));
        }
        r.imu_end(9, "plan complete");
        r.table_end();
        r.h.run_until_wait();
        let out = r.report();
        assert!(out.report.status.ok, "{}", out.report.status.reason);
        let st = &out.report.stream;
        let (nav, got) = (
            st.latency.clone().unwrap(),
            st.latency_at_receipt.clone().unwrap(),
        );
        assert_eq!((nav.samples, got.samples), (100, 100));
        // A batch's samples are 3 to 93 ms late at the navigator, 1 to 91 ms at receipt
        // (the histogram's buckets are 1 µs wide).
        assert!((nav.max_us - 93_000.0).abs() <= 1.0, "{nav:?}");
        assert!((got.max_us - 91_000.0).abs() <= 1.0, "{got:?}");
        assert!(
            (nav.mean_us - got.mean_us - 2_000.0).abs() <= 1.0,
            "{nav:?} {got:?}"
        );
    }

    #[test]
    fn a_plan_that_is_not_the_scenarios_is_refused_even_under_the_tables_own_id() {
        let mut r = Run::new(config());
        // A forger that copied the table's session id announces another site first.
        let mut forged = r.plan.clone();
        forged
            .setup
            .as_mut()
            .unwrap()
            .site
            .as_mut()
            .unwrap()
            .latitude_rad = 0.17;
        let m = forged.encode_to_vec();
        r.send(SUB_PLAN, &m, TABLE);
        r.plan();
        r.truth();
        r.batches(0..10);
        r.imu_end(9, "plan complete");
        r.table_end();
        let out = r.report();
        let st = &out.report.stream;
        assert!(out.report.status.ok, "{}", out.report.status.reason);
        assert_eq!(st.refused_messages, 1);
        let why = st.first_refusal.as_deref().unwrap();
        assert!(
            why.contains("site") && why.contains("not the scenario's"),
            "{why}"
        );
        assert_eq!(st.plan_hash.as_deref(), Some(config().expected.hash()));
        assert_eq!(out.report.imu.samples, 100);
    }

    #[test]
    fn a_stream_lost_while_the_navigator_itself_was_stopped_says_so_first() {
        let mut r = Run::new(config());
        r.plan();
        r.truth();
        r.batches(0..5);
        r.h.run_until_wait();
        // Stopped for 15 s (SIGSTOP): no step at all; then the IMU's token is gone.
        r.h.advance(Duration::from_secs(15));
        let imu = r.k.alive_source(keys::IMU, "1b");
        r.h.alive(&imu, false);
        r.tick_for(Duration::from_secs(1));
        let out = r.report();
        let why = &out.report.status.reason;
        assert!(!out.report.status.ok);
        assert!(
            why.starts_with("nav-client itself did not run for 15.0 s") && why.contains("imu-emu"),
            "{why}"
        );
        // A stall of its own alone does not fail a complete stream.
        let mut r = Run::new(config());
        r.plan();
        r.truth();
        r.batches(0..5);
        r.h.run_until_wait();
        r.h.advance(Duration::from_secs(3));
        r.batches(5..10);
        r.imu_end(9, "plan complete");
        r.table_end();
        let out = r.report();
        assert!(out.report.status.ok, "{}", out.report.status.reason);
        assert!(out.report.stream.own_stall.is_some());
    }

    #[test]
    fn batches_that_come_before_the_plan_are_navigated_once_it_comes() {
        let mut r = Run::new(config());
        r.batches(0..3);
        r.plan();
        r.batches(3..10);
        r.imu_end(9, "plan complete");
        r.truth();
        r.table_end();
        let out = r.report();
        assert!(out.report.status.ok, "{}", out.report.status.reason);
        assert_eq!(out.report.imu.samples, 100);
    }

    #[test]
    fn a_silent_imu_ends_the_run_after_the_silence_timeout_only() {
        let mut r = Run::new(config());
        r.plan();
        r.truth();
        r.batches(0..4);
        r.tick_for(Duration::from_millis(2900));
        assert!(r.h.done().is_none(), "quiet for less than 3 s");
        r.tick_for(Duration::from_millis(200));
        // The truth was not all counted: no table end-of-run, the bounded wait.
        r.tick_for(Duration::from_secs(4));
        let out = r.report();
        assert!(!out.report.status.ok);
        assert!(out.report.stream.imu_silent);
        assert!(
            out.report.status.reason.contains("silent"),
            "{}",
            out.report.status.reason
        );
        // No other required consumer was up: none is named.
        assert_eq!(out.report.stream.silent_behind, None);
    }

    /// docs/protocol.md#flow: the IMU keeps at most a window ahead of its slowest
    /// required consumer's report. When the stream falls silent here, a required
    /// consumer up whose own report stands behind (only from its announced session,
    /// never a forged one) is named; one that never reported is named as such.
    #[test]
    fn a_silent_stream_names_the_required_consumer_that_stood_behind() {
        let recorder = |next_index: u64| {
            v1::StreamPosition {
                process: "recorder".into(),
                next_index,
                ..Default::default()
            }
            .encode_to_vec()
        };
        for (reports, expected) in [
            (vec![(b"ab".as_slice(), 21)], Some(Some(21))),
            (vec![], Some(None)),
            // A report under another session than the token's is not the recorder's.
            (vec![(b"ff".as_slice(), 1)], Some(None)),
            // Level with us: not what held the stream.
            (vec![(b"ab".as_slice(), 41)], None),
        ] {
            let mut r = Run::new(config());
            let token = r.k.alive_source("recorder", "ab");
            r.h.alive(&token, true);
            for (source, n) in reports {
                let key = r.k.flow("recorder");
                r.h.message(SUB_FLOW, &key, &recorder(n), Some(source));
            }
            r.plan();
            r.truth();
            r.batches(0..4);
            r.tick_for(Duration::from_secs(8));
            let out = r.report();
            let why = &out.report.status.reason;
            let behind = out.report.stream.silent_behind.clone();
            assert_eq!(behind.as_ref().map(|b| b.next_index), expected, "{why}");
            if let Some(b) = behind {
                assert_eq!(
                    (b.process.as_str(), b.session.as_str(), b.our_next_index),
                    ("recorder", "\"ab\"", 41)
                );
                assert!(
                    why.contains("the required consumer recorder (session \"ab\")"),
                    "{why}"
                );
            }
        }
    }

    #[test]
    fn a_vanished_imu_ends_the_run_or_resumes_within_the_window() {
        // No window: the loss is taken once the stream has been quiet 200 ms.
        let mut r = Run::new(config());
        r.plan();
        r.batches(0..4);
        let k = r.k.clone();
        r.h.alive(&k.alive_source(keys::IMU, "1b"), false);
        r.tick_for(Duration::from_millis(150));
        assert!(r.h.done().is_none());
        r.tick_for(Duration::from_millis(100));
        let out = r.report();
        assert!(out.report.stream.imu_gone);
        assert!(!out.report.status.ok);

        // A 2 s window: the IMU comes back as another session and goes on.
        let mut cfg = config();
        cfg.resume_window_s = 2.0;
        let mut r = Run::new(cfg);
        r.plan();
        r.truth();
        r.batches(0..4);
        r.h.alive(&k.alive_source(keys::IMU, "1b"), false);
        r.tick_for(Duration::from_secs(1));
        assert!(r.h.done().is_none());
        // Where it stands, for the new session (answered with our id attached).
        r.h.query(Q_ACK, 3, &[]);
        let acts = r.h.run_until_wait();
        let Action::Reply {
            payload,
            attachment,
            ..
        } = &acts[0]
        else {
            panic!("{acts:?}")
        };
        assert_eq!(attachment.as_deref(), Some(&b"ee"[..]));
        let pos = v1::StreamPosition::decode(&payload[..]).unwrap();
        assert_eq!((pos.next_seq, pos.next_index), (4, 41));
        r.h.alive(&k.alive_source(keys::IMU, "2c"), true);
        for i in 4..10 {
            let b = r.batches[i].clone();
            r.send(SUB_BATCH, &b, b"2c");
        }
        let e = v1::EndOfRun {
            process: keys::IMU.into(),
            last_seq: 9,
            batches: 10,
            last_sample_index: 100,
            reason: "plan complete".into(),
            ..Default::default()
        };
        r.send(SUB_IMU_EOR, &e.encode_to_vec(), b"2c");
        r.table_end();
        let out = r.report();
        assert_eq!(out.report.imu.samples, 100);
        assert_eq!(out.report.stream.imu_restarts, 1);
    }

    #[test]
    fn an_end_of_run_whose_rest_never_comes_counts_it_lost() {
        let mut r = Run::new(config());
        r.plan();
        r.truth();
        r.batches(0..6);
        r.imu_end(9, "plan complete");
        r.table_end();
        r.tick_for(Duration::from_millis(450));
        assert!(r.h.done().is_none(), "the rest may still be on its way");
        r.tick_for(Duration::from_millis(100));
        let out = r.report();
        assert_eq!(out.report.imu.lost, 40);
        assert!(!out.report.status.ok);
    }

    #[test]
    fn no_plan_no_imu_or_a_signal_before_the_plan_are_errors() {
        let mut r = Run::new(config());
        r.h.advance(Duration::from_secs(6));
        assert_eq!(
            r.h.done().map(|o| o.err()),
            Some(Some(NavError::NoPlan(5.0)))
        );
        let mut r = Run::new(config());
        r.plan();
        r.tick_for(Duration::from_millis(5100));
        assert_eq!(
            r.h.done().map(|o| o.err()),
            Some(Some(NavError::NoImu(5.0)))
        );
        let mut r = Run::new(config());
        r.h.event(Event::Shutdown);
        assert_eq!(r.h.done().map(|o| o.err()), Some(Some(NavError::Shutdown)));
    }

    #[test]
    fn a_signal_mid_run_gives_a_vanishing_imu_time_to_show() {
        let mut r = Run::new(config());
        r.plan();
        r.batches(0..4);
        r.h.event(Event::Shutdown);
        r.h.advance(Duration::from_millis(100));
        let k = r.k.clone();
        r.h.alive(&k.alive_source(keys::IMU, "1b"), false);
        let out = r.report();
        assert!(out.report.stream.imu_gone, "the report names the loss");
        assert!(!out.report.status.ok);
    }

    #[test]
    fn a_report_that_could_not_be_published_is_said() {
        let mut r = Run::new(config());
        r.plan();
        r.truth();
        r.batches(0..10);
        r.imu_end(9, "plan complete");
        r.table_end();
        // The driver tells the core right after the put that failed.
        let acts = r.h.run_until_publish(PUB_REPORT);
        assert_eq!(shapes(&acts).last(), Some(&published(PUB_REPORT)));
        r.h.event(Event::PutFailed {
            publisher: PUB_REPORT,
            error: "session closed".into(),
        });
        let out = r.report();
        assert_eq!(
            out.publish_error.as_deref(),
            Some("could not publish the report: session closed")
        );
    }

    #[test]
    fn solutions_and_live_errors_go_out_only_when_asked_and_heard() {
        let mut cfg = config();
        cfg.publish_solution = true;
        cfg.stream_series = true;
        let mut r = Run::new(cfg);
        r.plan();
        r.h.matched(PUB_ERRORS, true);
        r.batches(0..10);
        let acts = r.h.run_until_wait();
        // One solution per sample.
        assert_eq!(count(&acts, PUB_SOLUTION), 100);
        assert!(count(&acts, PUB_ERRORS) > 0);
        let rows: usize = r.h.outputs.iter().map(Vec::len).sum();
        assert_eq!(
            rows,
            count(&acts, PUB_ERRORS),
            "every row written is published live"
        );
        let sol = v1::NavSolution::decode(&payloads(&acts, PUB_SOLUTION)[0][..]).unwrap();
        assert_eq!(sol.sample_index, 1);
        assert_eq!(
            shapes(&acts).iter().filter(|s| **s == Shape::Token).count(),
            0
        );
    }

    #[test]
    fn an_idle_open_plan_is_not_silence() {
        let mut r = Run::new(NavConfig {
            expected: ExpectedPlan::of(&hold_plan(1.0), true),
            consumers: vec!["nav-client".into()],
            ..config()
        });
        r.plan.open = true;
        r.plan();
        r.batches(0..10);
        r.tick_for(Duration::from_secs(10));
        assert!(
            r.h.done().is_none(),
            "waiting for the next command is not silence"
        );
    }
}
