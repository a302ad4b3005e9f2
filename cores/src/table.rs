//! The table's run, without IO: waits for its peers and for subscribers of its plan and
//! truth, resumes a run in progress (the consumers' positions) or announces its plan,
//! answers commands (command mode: every accepted command is the next revision of the
//! whole plan), streams its truth at `truth_rate_hz` (paced against the plan's
//! wall-clock start in realtime), ends the run, and stays until its consumers are gone.

use crate::flow::{FlowGate, Stream};
use crate::rules::{horizon, trusted_positions};
use crate::{Action, Congestion, Core, Deadline, Event, Id, Now, Publication, Step, SubKind};
use crate::{Subscription, Wiring};
use prost::Message;
use sinsbench_motion::control::CommandedPlan;
use sinsbench_motion::plan::Plan;
use sinsbench_motion::wire::{plan_to_wire, truth_to_wire};
use sinsbench_proto::keys::{self, Keys};
use sinsbench_proto::v1;
use sinsbench_proto::wire::decode;
use sinsbench_scenario::{Control, Pacing, RunConfig};
use sinsbench_stream::{ExpectedPlan, decode_plan_bytes};
use std::collections::{BTreeSet, VecDeque};
use std::sync::Arc;
use std::time::Duration;

/// What the table runs.
#[derive(Clone, Debug)]
pub struct TableConfig {
    pub plan: Arc<Plan>,
    pub run: RunConfig,
    pub keys: Keys,
    /// This session's Zenoh id: its token names it, and every plan, truth and
    /// end-of-run message carries it as its attachment.
    pub zid: String,
    /// The truth in flight towards the slowest consumer, at most, once every
    /// consumer reports where it stands ([`crate::flow`]).
    pub flow_window_bytes: u64,
}

/// How the run ended.
#[derive(Clone, Debug, PartialEq)]
pub struct TableOutcome {
    pub truth_messages: u64,
    pub interrupted: bool,
}

/// A run that failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TableError {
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
    #[error("the consumers' plan does not decode: {0}")]
    ResumePlan(String),
    #[error("could not publish the {what}: {error}")]
    Put { what: &'static str, error: String },
}

/// The table's publishers, subscriptions, queryable and request ([`Wiring`] indices).
pub const PUB_PLAN: Id = 0;
pub const PUB_TRUTH: Id = 1;
pub const PUB_STATUS: Id = 2;
pub const PUB_EOR: Id = 3;
/// The truth once paced by the consumers' reports ([`crate::flow`]): a subscriber
/// that is not a consumer cannot hold it.
pub const PUB_TRUTH_DROP: Id = 4;
const PUB_NAMES: [&str; 5] = ["plan", "truth", "status", "end-of-run", "truth"];
pub const SUB_ALIVE: Id = 0;
pub const SUB_FLOW: Id = 1;
pub const Q_CONTROL: Id = 0;
pub const REQ_POSITIONS: Id = 0;

/// Where the run is.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Phase {
    /// Waiting for the tokens of `wait_for`, until the deadline.
    Peers(Duration),
    /// Waiting until the plan and the truth have subscribers, until the deadline.
    Gates(Duration),
    /// Asked the consumers where the streams stand.
    Positions,
    Streaming,
    /// The end announced; waiting until the consumers are gone, until the deadline.
    Closing(Duration),
}

/// The table's run.
pub struct TableCore {
    cfg: TableConfig,
    phase: Phase,
    out: VecDeque<Action>,
    failed: Option<TableError>,
    shutdown: bool,
    tokens: BTreeSet<String>,
    matched: [bool; 5],
    /// Since when the truth has had no subscriber (mid-run).
    unmatched_since: Option<Duration>,
    realtime: bool,
    /// The plan message announced (its setup and segments follow the run's plan).
    base: v1::TablePlan,
    run: CommandedPlan,
    /// Plan time 0 on the monotonic clock.
    start: Duration,
    /// The next truth message's index, and how many were sent.
    next_truth: u64,
    sent: u64,
    interrupted: bool,
    /// The scenario's plan: a restart resumes no other.
    expected: ExpectedPlan,
    /// The truth's window towards the consumers that report.
    flow: FlowGate,
}

fn status(state: v1::RunState, t_s: f64, message: &str) -> Vec<u8> {
    v1::RunStatus {
        process: keys::TABLE.into(),
        state: state as i32,
        t_ns: sins_core::units::s_to_ns(t_s),
        segment_index: 0,
        message: message.into(),
    }
    .encode_to_vec()
}

impl TableCore {
    pub fn new(cfg: TableConfig) -> Self {
        let realtime = cfg.run.pacing == Pacing::Realtime;
        let expected = ExpectedPlan::of(&cfg.plan, cfg.run.control == Control::Command);
        let run = CommandedPlan {
            plan: cfg.plan.clone(),
            revision: 0,
            open: false,
        };
        Self {
            phase: Phase::Peers(Duration::ZERO),
            out: VecDeque::new(),
            failed: None,
            shutdown: false,
            tokens: BTreeSet::new(),
            matched: [false; 5],
            unmatched_since: None,
            realtime,
            base: v1::TablePlan::default(),
            expected,
            flow: FlowGate::new(
                &cfg.keys,
                Stream::Truth,
                &cfg.run.consumers().map(str::to_string).collect::<Vec<_>>(),
                cfg.flow_window_bytes,
                0,
            ),
            run,
            start: Duration::ZERO,
            next_truth: 0,
            sent: 0,
            interrupted: false,
            cfg,
        }
    }

    fn timeout(&self) -> Duration {
        Duration::from_secs_f64(self.cfg.run.ready_timeout_s)
    }

    fn command_mode(&self) -> bool {
        self.cfg.run.control == Control::Command
    }

    fn source(&self) -> Option<Vec<u8>> {
        Some(self.cfg.zid.clone().into_bytes())
    }

    fn publish(&mut self, publisher: Id, payload: Vec<u8>, attach: bool) {
        let attachment = if attach { self.source() } else { None };
        self.out.push_back(Action::Publish {
            publisher,
            payload,
            attachment,
        });
    }

    /// The processes of `wait_for` whose token is not up.
    fn missing(&self) -> Vec<String> {
        let k = &self.cfg.keys;
        self.cfg
            .run
            .wait_for
            .iter()
            .filter(|n| {
                !self
                    .tokens
                    .iter()
                    .any(|t| k.alive_of(t).is_some_and(|(p, _)| p == n.as_str()))
            })
            .cloned()
            .collect()
    }

    /// The whole plan as its next revision's message.
    fn announce(&mut self) {
        let w = plan_to_wire(&self.run.plan);
        self.base.setup = w.setup;
        self.base.segments = w.segments;
        self.base.start_truth = w.start_truth;
        self.base.revision = self.run.revision;
        self.base.open = self.run.open;
        let m = self.base.encode_to_vec();
        self.publish(PUB_PLAN, m, true);
    }

    /// The consumers' positions came: resume the run they hold, or start a new one.
    fn on_positions(&mut self, now: Now, replies: &[crate::Reply]) {
        let consumers: Vec<String> = self.cfg.run.consumers().map(str::to_string).collect();
        let (positions, ignored) = trusted_positions(
            &self.cfg.keys,
            &consumers,
            &self.tokens,
            &self.expected,
            replies,
        );
        for why in ignored {
            tracing::warn!("table-sim: ignored {why}");
        }
        match positions.into_iter().min_by_key(|p| p.truth_received) {
            Some(pos) => self.resume(now, pos),
            None => self.start_new(now),
        }
    }

    fn resume(&mut self, now: Now, pos: v1::StreamPosition) {
        let bytes = pos.plan.map(|m| m.encode_to_vec()).unwrap_or_default();
        let (m, plan) = match decode_plan_bytes(&bytes) {
            Ok(x) => x,
            Err(e) => {
                self.failed = Some(TableError::ResumePlan(e.to_string()));
                return;
            }
        };
        tracing::warn!(
            "table-sim: resuming a run in progress at plan revision {}, truth message {}",
            m.revision,
            pos.truth_received
        );
        self.start = if self.realtime {
            now.mono_of_unix(m.start_unix_ns)
        } else {
            now.mono
        };
        self.run = CommandedPlan {
            plan: Arc::new(plan),
            revision: m.revision,
            open: m.open,
        };
        self.base = m;
        self.next_truth = pos.truth_received;
        self.flow.restart_at(self.next_truth);
        self.streaming();
    }

    fn start_new(&mut self, now: Now) {
        let lead = if self.realtime {
            Duration::from_secs_f64(self.cfg.run.start_delay_s)
        } else {
            Duration::ZERO
        };
        let lead_ns = i64::try_from(lead.as_nanos()).unwrap_or(i64::MAX);
        self.base = v1::TablePlan {
            tail_s: self.cfg.run.tail_s,
            truth_rate_hz: self.cfg.run.truth_rate_hz,
            pacing: if self.realtime {
                v1::Pacing::Realtime
            } else {
                v1::Pacing::Fast
            } as i32,
            start_unix_ns: if self.realtime {
                now.unix_ns.saturating_add(lead_ns)
            } else {
                0
            },
            ..Default::default()
        };
        if self.command_mode() {
            // Command mode starts with an empty plan on the loaded table.
            let empty = Plan::new(self.cfg.plan.table.clone(), Vec::new())
                .expect("an empty plan on a valid table is valid");
            self.run = CommandedPlan {
                plan: Arc::new(empty),
                revision: 0,
                open: true,
            };
        }
        self.start = now.mono + lead;
        self.announce();
        self.streaming();
    }

    fn streaming(&mut self) {
        let message = if self.command_mode() {
            "waiting for commands"
        } else {
            "plan announced"
        };
        self.publish(
            PUB_STATUS,
            status(v1::RunState::Running, 0.0, message),
            false,
        );
        self.phase = Phase::Streaming;
    }

    /// A command (command mode): applied and announced as the next revision, and
    /// answered either way.
    fn on_command(
        &mut self,
        now: Now,
        query: u64,
        payload: &[u8],
        source: Option<&[u8]>,
        tag_valid: Option<bool>,
    ) {
        if self.phase != Phase::Streaming {
            // Not running yet (waiting for its peers): no answer, so that the operator's
            // tool asks again rather than take a refusal for the table's word.
            self.out.push_back(Action::Decline { query });
            return;
        }
        let reply = if !self.command_mode() {
            v1::ControlReply {
                accepted: false,
                message: "the table runs its plan (plan mode): it takes no commands".into(),
                revision: self.run.revision,
                ..Default::default()
            }
        } else {
            // Plan time now (0 before the start).
            let now_s = self
                .realtime
                .then(|| now.mono.saturating_sub(self.start).as_secs_f64());
            let before = self.run.revision;
            let result = decode::<v1::RunControl>("RunControl", payload)
                .map_err(|e| e.to_string())
                .and_then(|cmd| {
                    command_admitted(&cmd, before, source, tag_valid)?;
                    self.run
                        .apply(&cmd, &self.cfg.plan, now_s, self.cfg.run.start_delay_s)
                });
            match result {
                Ok(a) => {
                    self.run.revision += 1;
                    self.announce();
                    let plan = &self.run.plan;
                    let (index, start_s) = match a.first_new {
                        Some(j) => (j as u32, plan.segments[j].start_s),
                        None => (plan.segments.len() as u32, plan.duration_s()),
                    };
                    tracing::info!("table-sim: command accepted: {}", a.message);
                    v1::ControlReply {
                        accepted: true,
                        message: a.message,
                        revision: self.run.revision,
                        segment_index: index,
                        start_s,
                        end_s: plan.duration_s(),
                    }
                }
                Err(message) => {
                    tracing::warn!("table-sim: command refused: {message}");
                    v1::ControlReply {
                        accepted: false,
                        message,
                        revision: before,
                        ..Default::default()
                    }
                }
            }
        };
        // Signed with our id under a run key, so that the controller can tell the
        // table's answer from a forger's.
        self.out.push_back(Action::Reply {
            query,
            payload: reply.encode_to_vec(),
            attachment: Some(self.cfg.zid.clone().into_bytes()),
        });
    }

    /// The end of the run: the end-of-run message and the final status, then the wait
    /// for the consumers to go.
    fn end(&mut self, now: Now) {
        let end_s = self.run.plan.duration_s() + self.base.tail_s;
        let reason = if self.interrupted {
            "interrupted"
        } else {
            "plan complete"
        };
        let eor = v1::EndOfRun {
            process: keys::TABLE.into(),
            t_end_ns: sins_core::units::s_to_ns(end_s),
            reason: reason.into(),
            ..Default::default()
        };
        self.publish(PUB_EOR, eor.encode_to_vec(), true);
        let state = if self.interrupted {
            v1::RunState::Failed
        } else {
            v1::RunState::Finished
        };
        self.publish(PUB_STATUS, status(state, end_s, reason), false);
        self.phase = Phase::Closing(now.mono + self.timeout());
    }

    fn outcome(&self) -> TableOutcome {
        TableOutcome {
            truth_messages: self.sent,
            interrupted: self.interrupted,
        }
    }

    /// The next truth message, or why not yet.
    fn stream_step(&mut self, now: Now) -> Step<Result<TableOutcome, TableError>> {
        if self.shutdown {
            self.interrupted = true;
            self.end(now);
            return Step::Yield;
        }
        let h = horizon(
            self.run.open,
            self.realtime,
            self.run.plan.duration_s(),
            self.base.tail_s,
        );
        let t = sins_core::clock::tick_time_s(self.next_truth, self.base.truth_rate_hz);
        if !h.allows(t) {
            if !self.run.open {
                self.end(now);
                return Step::Yield;
            }
            return Step::Wait { until: None }; // the next command
        }
        if !self.matched[PUB_TRUTH] {
            let since = *self.unmatched_since.get_or_insert(now.mono);
            let limit = since + self.timeout();
            if now.mono >= limit {
                return Step::Done(Err(TableError::SubscriberLost {
                    what: "truth",
                    t_s: t,
                    timeout_s: self.cfg.run.ready_timeout_s,
                }));
            }
            return Step::Wait {
                until: Some(Deadline::coarse(limit)),
            };
        }
        if let Some(since) = self.unmatched_since.take() {
            tracing::warn!(
                "table-sim: truth at {t:.3} s held {:.3} s until a subscriber was known again",
                now.mono.saturating_sub(since).as_secs_f64()
            );
        }
        if self.realtime {
            let wake = self.start + Duration::from_secs_f64(t.clamp(0.0, 1e9));
            if now.mono < wake {
                return Step::Wait {
                    until: Some(Deadline::coarse(wake)),
                };
            }
        }
        let truth = self.run.plan.truth(t);
        let m = truth_to_wire(&self.run.plan, &truth).encode_to_vec();
        if !self.flow.admits(now.mono, m.len()) {
            // The slowest consumer has a window's worth still to take: its next report.
            return Step::Wait {
                until: self.flow.recheck_at().map(Deadline::coarse),
            };
        }
        let paced = self.flow.paced();
        self.next_truth += 1;
        self.sent += 1;
        self.flow.published(self.next_truth, m.len());
        Step::Act(Action::Publish {
            publisher: if paced { PUB_TRUTH_DROP } else { PUB_TRUTH },
            payload: m,
            attachment: self.source(),
        })
    }
}

impl Core for TableCore {
    type Outcome = Result<TableOutcome, TableError>;
    type Output = std::convert::Infallible;

    fn wiring(&self) -> Wiring {
        let k = &self.cfg.keys;
        let block = |key: String, watch_matching: bool| Publication {
            key,
            congestion: Congestion::Block,
            watch_matching,
        };
        Wiring {
            subscriptions: vec![
                Subscription {
                    key: k.alive_all(),
                    kind: SubKind::Liveliness,
                },
                Subscription {
                    key: k.flow_all(),
                    kind: SubKind::Queue,
                },
            ],
            publishers: vec![
                block(k.plan(), true),
                block(k.truth(), true),
                block(k.status(keys::TABLE), false),
                block(k.end_of_run(keys::TABLE), false),
                Publication {
                    congestion: Congestion::Drop,
                    ..block(k.truth(), false)
                },
            ],
            queryables: if self.command_mode() {
                vec![k.control()]
            } else {
                Vec::new()
            },
            tick: None,
        }
    }

    fn handle(&mut self, now: Now, event: Event<'_>) {
        match event {
            Event::Alive { key, put } => {
                if put {
                    self.tokens.insert(key.to_string());
                } else {
                    self.tokens.remove(key);
                }
                self.flow.on_alive(key, put);
            }
            Event::Message {
                sub: SUB_FLOW,
                key,
                payload,
                source,
                ..
            } => self.flow.on_report(key, payload, source, &self.tokens),
            Event::Matched { publisher, matched } => {
                if let Some(m) = self.matched.get_mut(publisher) {
                    *m = matched;
                }
            }
            Event::Replies {
                request: REQ_POSITIONS,
                replies,
            } if self.phase == Phase::Positions => self.on_positions(now, &replies),
            Event::Query {
                queryable: Q_CONTROL,
                query,
                payload,
                source,
                tag_valid,
            } => self.on_command(now, query, payload, source, tag_valid),
            Event::PutFailed { publisher, error } => {
                self.failed.get_or_insert(TableError::Put {
                    what: PUB_NAMES.get(publisher).copied().unwrap_or("message"),
                    error,
                });
            }
            Event::Shutdown => self.shutdown = true,
            _ => {}
        }
    }

    fn step(&mut self, now: Now) -> Step<Self::Outcome, Self::Output> {
        if let Some(e) = self.failed.clone() {
            return Step::Done(Err(e));
        }
        if let Some(a) = self.out.pop_front() {
            return Step::Act(a);
        }
        match self.phase {
            Phase::Peers(_) if self.shutdown => Step::Done(Ok(TableOutcome {
                truth_messages: 0,
                interrupted: true,
            })),
            Phase::Peers(deadline) => {
                if deadline == Duration::ZERO {
                    // The first step: our token, then the wait.
                    self.phase = Phase::Peers(now.mono + self.timeout());
                    let waiting = format!("waiting for {}", self.cfg.run.wait_for.join(", "));
                    self.publish(
                        PUB_STATUS,
                        status(v1::RunState::Waiting, 0.0, &waiting),
                        false,
                    );
                    let token = self.cfg.keys.alive_source(keys::TABLE, &self.cfg.zid);
                    return Step::Act(Action::DeclareToken(token));
                }
                let missing = self.missing();
                if missing.is_empty() {
                    self.phase = Phase::Gates(now.mono + self.timeout());
                    return Step::Yield;
                }
                if now.mono >= deadline {
                    return Step::Done(Err(TableError::PeersMissing {
                        timeout_s: self.cfg.run.ready_timeout_s,
                        missing,
                    }));
                }
                Step::Wait {
                    until: Some(Deadline::coarse(deadline)),
                }
            }
            Phase::Gates(_) if self.shutdown => Step::Done(Ok(TableOutcome {
                truth_messages: 0,
                interrupted: true,
            })),
            Phase::Gates(deadline) => {
                // A token can be seen before this session knows the subscribers behind
                // it (a client drops a put that matches no subscriber it knows of):
                // start only once the plan and the truth are heard.
                if self.matched[PUB_PLAN] && self.matched[PUB_TRUTH] {
                    self.phase = Phase::Positions;
                    return Step::Act(Action::Get {
                        request: REQ_POSITIONS,
                        key: self.cfg.keys.ack_all(),
                        timeout: Duration::from_secs(1),
                    });
                }
                if now.mono >= deadline {
                    let what = if self.matched[PUB_PLAN] {
                        "truth"
                    } else {
                        "plan"
                    };
                    return Step::Done(Err(TableError::PeersMissing {
                        timeout_s: self.cfg.run.ready_timeout_s,
                        missing: vec![format!("a subscriber of the {what}")],
                    }));
                }
                Step::Wait {
                    until: Some(Deadline::coarse(deadline)),
                }
            }
            Phase::Positions => Step::Wait { until: None },
            Phase::Streaming => self.stream_step(now),
            Phase::Closing(deadline) => {
                let k = &self.cfg.keys;
                let present =
                    crate::rules::consumers_present(k, self.cfg.run.consumers(), &self.tokens);
                if !present || self.shutdown || now.mono >= deadline {
                    return Step::Done(Ok(self.outcome()));
                }
                Step::Wait {
                    until: Some(Deadline::coarse(deadline)),
                }
            }
        }
    }
}

/// Whether a command may change the plan now (docs/protocol.md, "Run keys"): under a
/// run key only with a valid tag and the revision it follows (`after_revision`), so a
/// forged or replayed command changes nothing; without one, `after_revision` is still
/// held when given. `Err` names what is missing, for the reply.
fn command_admitted(
    cmd: &v1::RunControl,
    revision: u32,
    source: Option<&[u8]>,
    tag_valid: Option<bool>,
) -> Result<(), String> {
    if tag_valid == Some(false) {
        let from = source.map_or_else(
            || "a query without a session id".to_string(),
            |s| {
                format!(
                    "session {}",
                    sinsbench_stream::quoted(&String::from_utf8_lossy(s))
                )
            },
        );
        return Err(format!(
            "not signed with the run key: the table holds one, and takes commands only with its tag (from {from})"
        ));
    }
    match cmd.after_revision {
        Some(r) if r != revision => Err(format!(
            "RunControl.after_revision = {r}: the plan is at revision {revision} (another command came first, or this one was sent before)"
        )),
        None if tag_valid.is_some() && cmd.command.is_some() => Err(format!(
            "RunControl.after_revision: missing; under a run key every command names the plan revision it follows (now {revision})"
        )),
        _ => Ok(()),
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::testing::{Harness, Shape, count, published, shapes};

    pub(crate) fn hold_plan(duration_s: f64) -> Plan {
        let toml = format!(
            r#"
            [site]
            latitude_deg = 45.0
            longitude_deg = 0.0
            [table]
            [[table.axis]]
            direction_enu = [0.0, 1.0, 0.0]
            [[plan.segment]]
            kind = "hold"
            duration_s = {duration_s}
            "#
        );
        sinsbench_motion::config::BenchConfig::from_toml(&toml)
            .and_then(|c| c.to_plan())
            .unwrap()
    }

    fn config(pacing: Pacing, control: Control) -> TableConfig {
        TableConfig {
            plan: Arc::new(hold_plan(1.0)),
            run: RunConfig {
                pacing,
                control,
                truth_rate_hz: 10.0,
                ready_timeout_s: 5.0,
                start_delay_s: 0.5,
                ..RunConfig::default()
            },
            keys: Keys::new("t", "r").unwrap(),
            zid: "ab".into(),
            flow_window_bytes: crate::flow::MIN_WINDOW_BYTES,
        }
    }

    /// A table whose peers are up and matched, past its positions query (none).
    fn started(pacing: Pacing, control: Control) -> Harness<TableCore> {
        let cfg = config(pacing, control);
        let k = cfg.keys.clone();
        let mut h = Harness::new(TableCore::new(cfg));
        let first = h.run_until_wait();
        assert_eq!(
            first[0],
            Action::DeclareToken(k.alive_source(keys::TABLE, "ab"))
        );
        assert_eq!(shapes(&first[1..]), vec![published(PUB_STATUS)]);
        h.alive(&k.alive_source(keys::IMU, "cd"), true);
        h.alive(&k.alive_source(keys::NAV, "ef"), true);
        assert!(h.run_until_wait().is_empty(), "no subscriber matched yet");
        h.matched(PUB_PLAN, true);
        h.matched(PUB_TRUTH, true);
        let asked = h.run_until_wait();
        assert_eq!(shapes(&asked), vec![Shape::Get(REQ_POSITIONS)]);
        h.replies(REQ_POSITIONS, Vec::new());
        h
    }

    #[test]
    fn a_fast_plan_is_announced_then_streamed_whole_then_ended() {
        let mut h = started(Pacing::Fast, Control::Plan);
        let acts = h.run_until_wait();
        // Plan, status, truth at 0, 0.1, ..., 1.0 s (11), end-of-run, final status.
        assert_eq!(acts.len(), 2 + 11 + 2, "{acts:?}");
        let s = shapes(&acts);
        assert_eq!(s[0], published(PUB_PLAN));
        assert_eq!(count(&acts, PUB_TRUTH), 11);
        assert_eq!(s[13], published(PUB_EOR));
        // Every stream message carries the session id.
        for a in &acts {
            if let Action::Publish {
                publisher,
                attachment,
                ..
            } = a
                && *publisher != PUB_STATUS
            {
                assert_eq!(attachment.as_deref(), Some(&b"ab"[..]));
            }
        }
        // It stays while nav-client's token is up, then ends.
        assert!(h.done().is_none());
        let k = h.core.cfg.keys.clone();
        h.alive(&k.alive_source(keys::NAV, "ef"), false);
        assert_eq!(
            h.done(),
            Some(Ok(TableOutcome {
                truth_messages: 11,
                interrupted: false
            }))
        );
    }

    #[test]
    fn missing_peers_are_named_after_the_ready_timeout() {
        let cfg = config(Pacing::Fast, Control::Plan);
        let k = cfg.keys.clone();
        let mut h = Harness::new(TableCore::new(cfg));
        h.run_until_wait();
        h.alive(&k.alive_source(keys::IMU, "cd"), true);
        h.advance(Duration::from_secs(4));
        assert!(h.done().is_none());
        h.advance(Duration::from_secs(2));
        assert_eq!(
            h.done(),
            Some(Err(TableError::PeersMissing {
                timeout_s: 5.0,
                missing: vec![keys::NAV.into()]
            }))
        );
    }

    #[test]
    fn a_truth_subscriber_that_leaves_holds_the_stream_then_fails_it() {
        let mut h = started(Pacing::Fast, Control::Plan);
        h.matched(PUB_TRUTH, false);
        let acts = h.run_until_wait();
        assert_eq!(
            shapes(&acts),
            vec![published(PUB_PLAN), published(PUB_STATUS)]
        );
        // Back within the timeout: the stream goes on, nothing lost.
        h.advance(Duration::from_secs(3));
        h.matched(PUB_TRUTH, true);
        assert_eq!(count(&h.run_until_wait(), PUB_TRUTH), 11);
        let mut h = started(Pacing::Fast, Control::Plan);
        h.matched(PUB_TRUTH, false);
        h.run_until_wait();
        h.advance(Duration::from_secs(6));
        assert!(matches!(
            h.done(),
            Some(Err(TableError::SubscriberLost { what: "truth", .. }))
        ));
    }

    #[test]
    fn realtime_truth_leaves_at_its_instant() {
        let mut h = started(Pacing::Realtime, Control::Plan);
        // Plan and status now; the first truth at the start (0.5 s ahead).
        assert_eq!(h.run_until_wait().len(), 2);
        assert_eq!(
            h.wait_until(),
            Some(Deadline::coarse(Duration::from_millis(500)))
        );
        h.advance(Duration::from_millis(500));
        assert_eq!(shapes(&h.run_until_wait()), vec![published(PUB_TRUTH)]);
        h.advance(Duration::from_millis(250));
        // 0.1 s and 0.2 s are due at 0.75 s; 0.3 s not yet.
        assert_eq!(h.run_until_wait().len(), 2);
        assert_eq!(
            h.wait_until(),
            Some(Deadline::coarse(Duration::from_millis(800)))
        );
    }

    #[test]
    fn a_signal_ends_the_run_interrupted() {
        let mut h = started(Pacing::Realtime, Control::Plan);
        h.run_until_wait();
        h.event(Event::Shutdown);
        let acts = h.run_until_wait();
        assert_eq!(
            shapes(&acts),
            vec![published(PUB_EOR), published(PUB_STATUS)]
        );
        assert_eq!(
            h.done(),
            Some(Ok(TableOutcome {
                truth_messages: 0,
                interrupted: true
            }))
        );
        // Before the peers are up: nothing announced, no end-of-run.
        let mut h = Harness::new(TableCore::new(config(Pacing::Fast, Control::Plan)));
        h.run_until_wait();
        h.event(Event::Shutdown);
        assert!(h.run_until_wait().is_empty());
        assert!(matches!(h.done(), Some(Ok(o)) if o.interrupted));
    }

    #[test]
    fn commands_grow_the_plan_revision_by_revision() {
        let mut h = started(Pacing::Fast, Control::Command);
        // An empty open plan (its truth at 0 is known), then nothing until a command.
        let acts = h.run_until_wait();
        assert_eq!(
            shapes(&acts),
            vec![
                published(PUB_PLAN),
                published(PUB_STATUS),
                published(PUB_TRUTH)
            ]
        );
        let start = v1::RunControl {
            command: Some(v1::run_control::Command::Start(true)),
            after_revision: None,
        };
        h.query(Q_CONTROL, 7, &start.encode_to_vec());
        let acts = h.run_until_wait();
        let reply = acts.iter().find_map(|a| match a {
            Action::Reply {
                query: 7, payload, ..
            } => Some(v1::ControlReply::decode(&payload[..]).unwrap()),
            _ => None,
        });
        let reply = reply.expect("answered");
        assert!(reply.accepted, "{reply:?}");
        assert_eq!(reply.revision, 1);
        // Revision 1 announced, then the rest of its truth (0.1..=1 s at 10 Hz).
        assert_eq!(shapes(&acts)[0], published(PUB_PLAN));
        assert_eq!(count(&acts, PUB_TRUTH), 10);
        // A command that does not decode is refused and changes nothing.
        h.query(Q_CONTROL, 8, &[0xff]);
        let acts = h.run_until_wait();
        match &acts[..] {
            [
                Action::Reply {
                    query: 8, payload, ..
                },
            ] => {
                let r = v1::ControlReply::decode(&payload[..]).unwrap();
                assert!(!r.accepted && r.revision == 1, "{r:?}");
            }
            other => panic!("{other:?}"),
        }
    }

    /// The reply to query `query` among `acts`, decoded.
    fn reply_to(acts: &[Action], query: u64) -> v1::ControlReply {
        acts.iter()
            .find_map(|a| match a {
                Action::Reply {
                    query: q, payload, ..
                } if *q == query => Some(v1::ControlReply::decode(&payload[..]).unwrap()),
                _ => None,
            })
            .unwrap_or_else(|| panic!("query {query} unanswered: {acts:?}"))
    }

    /// A command appending a 1 s hold after plan revision `after`.
    fn hold(after: Option<u32>) -> Vec<u8> {
        v1::RunControl {
            command: Some(v1::run_control::Command::RunSegmentToml(
                "kind = \"hold\"\nduration_s = 1".into(),
            )),
            after_revision: after,
        }
        .encode_to_vec()
    }

    #[test]
    fn under_a_run_key_only_a_tagged_command_that_follows_the_revision_changes_the_plan() {
        // docs/protocol.md, "Run keys": a forged command (no valid tag), a tagged one
        // that names no revision, and a tagged one replayed after the plan moved on are
        // refused and leave the plan as it was; the replies carry the table's id (the
        // driver signs it).
        let mut h = started(Pacing::Fast, Control::Command);
        h.run_until_wait();
        let forger = b"ab (a wrong run-key tag)".as_slice();
        h.signed_query(Q_CONTROL, 1, &hold(Some(0)), Some(forger), Some(false));
        let r = reply_to(&h.run_until_wait(), 1);
        assert!(!r.accepted && r.revision == 0, "{r:?}");
        assert!(r.message.contains("not signed with the run key"), "{r:?}");
        h.signed_query(Q_CONTROL, 2, &hold(None), Some(b"c0"), Some(true));
        let r = reply_to(&h.run_until_wait(), 2);
        assert!(!r.accepted, "{r:?}");
        assert!(r.message.contains("after_revision: missing"), "{r:?}");
        // A query without a command tells the revision.
        let probe = v1::RunControl::default().encode_to_vec();
        h.signed_query(Q_CONTROL, 3, &probe, Some(b"c0"), Some(true));
        assert_eq!(reply_to(&h.run_until_wait(), 3).revision, 0);
        h.signed_query(Q_CONTROL, 4, &hold(Some(0)), Some(b"c0"), Some(true));
        let acts = h.run_until_wait();
        let r = reply_to(&acts, 4);
        assert!(r.accepted && r.revision == 1, "{r:?}");
        assert!(acts.iter().any(|a| matches!(
            a,
            Action::Reply { query: 4, attachment: Some(id), .. } if id == b"ab"
        )));
        // The same tagged command again (a replay): the plan is at revision 1 now.
        h.signed_query(Q_CONTROL, 5, &hold(Some(0)), Some(b"c0"), Some(true));
        let acts = h.run_until_wait();
        let r = reply_to(&acts, 5);
        assert!(!r.accepted && r.revision == 1, "{r:?}");
        assert!(r.message.contains("after_revision = 0"), "{r:?}");
        assert_eq!(
            count(&acts, PUB_PLAN),
            0,
            "a refused command announces nothing"
        );
    }

    #[test]
    fn without_a_run_key_a_command_that_names_a_past_revision_is_refused() {
        // Two controllers appending after the same revision: the second is refused.
        let mut h = started(Pacing::Fast, Control::Command);
        h.run_until_wait();
        h.query(Q_CONTROL, 1, &hold(Some(0)));
        assert!(reply_to(&h.run_until_wait(), 1).accepted);
        h.query(Q_CONTROL, 2, &hold(Some(0)));
        let r = reply_to(&h.run_until_wait(), 2);
        assert!(!r.accepted && r.revision == 1, "{r:?}");
        h.query(Q_CONTROL, 3, &hold(None));
        let r = reply_to(&h.run_until_wait(), 3);
        assert!(r.accepted && r.revision == 2, "{r:?}");
    }

    #[test]
    fn a_restarted_table_resumes_from_the_consumers_position_and_announces_nothing() {
        let cfg = config(Pacing::Fast, Control::Plan);
        let k = cfg.keys.clone();
        let mut h = Harness::new(TableCore::new(cfg));
        h.run_until_wait();
        h.alive(&k.alive_source(keys::IMU, "cd"), true);
        h.alive(&k.alive_source(keys::NAV, "ef"), true);
        h.matched(PUB_PLAN, true);
        h.matched(PUB_TRUTH, true);
        h.run_until_wait();
        let mut plan = plan_to_wire(&hold_plan(1.0));
        plan.truth_rate_hz = 10.0;
        let pos = |truth_received| v1::StreamPosition {
            process: keys::NAV.into(),
            next_seq: 0,
            next_index: 1,
            truth_received,
            plan: Some(plan.clone()),
        };
        h.replies(
            REQ_POSITIONS,
            vec![
                crate::Reply {
                    payload: pos(4).encode_to_vec(),
                    replier: Some("ef".into()),
                },
                // A forged position from a session that is no consumer: ignored.
                crate::Reply {
                    payload: pos(0).encode_to_vec(),
                    replier: Some("99".into()),
                },
            ],
        );
        let acts = h.run_until_wait();
        // No plan again: status, truth 4..=10, end-of-run, status.
        assert_eq!(shapes(&acts)[0], published(PUB_STATUS));
        assert_eq!(count(&acts, PUB_TRUTH), 7);
        assert_eq!(count(&acts, PUB_PLAN), 0);
    }

    #[test]
    fn a_command_before_the_start_goes_unanswered_so_that_it_is_asked_again() {
        // The operator's tool asks again when nobody answers; a refusal would be final.
        let cfg = config(Pacing::Fast, Control::Command);
        let mut h = Harness::new(TableCore::new(cfg));
        h.run_until_wait();
        h.query(Q_CONTROL, 5, &[]);
        assert_eq!(shapes(&h.run_until_wait()), vec![Shape::Decline(5)]);
    }

    #[test]
    fn a_failed_put_ends_the_run_with_its_cause() {
        let mut h = started(Pacing::Fast, Control::Plan);
        h.event(Event::PutFailed {
            publisher: PUB_TRUTH,
            error: "session closed".into(),
        });
        assert_eq!(
            h.done(),
            Some(Err(TableError::Put {
                what: "truth",
                error: "session closed".into()
            }))
        );
    }
}
