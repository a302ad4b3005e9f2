//! The IMU's run, without IO: waits until its batches have a subscriber, raises its
//! token, resumes a run in progress (the consumers' positions) or takes the first plan
//! of the announced table, samples the plan at its own (delayed) times in numbered
//! batches (paced against the plan's wall-clock start in realtime), takes later
//! revisions of an open plan, ends with the last sequence number, and stays until its
//! consumers are gone. Which plan messages count (the announced table's session, a
//! later revision of an open plan, the plan bounds) is the stream pipeline's rule
//! ([`Pipeline`]), the same as every consumer's.

use crate::flow::{FlowGate, Stream};
use crate::rules::{Horizon, horizon, trusted_positions};
use crate::{Action, Congestion, Core, Deadline, Event, Id, Now, Publication, Step, SubKind};
use crate::{Subscription, Wiring};
use prost::Message;
use sinsbench_imu::generator::{Imu, PlanUpdateError};
use sinsbench_imu::wire::{BatchHeader, batch_to_wire};
use sinsbench_imu::{ImuParams, ImuSample};
use sinsbench_proto::keys::{self, Keys};
use sinsbench_proto::ros2::{GID_LEN, Ros2Topic};
use sinsbench_proto::v1;
use sinsbench_stream::{ExpectedPlan, Msg, Pipeline, decode_plan_bytes};
use std::collections::{BTreeSet, VecDeque};
use std::time::Duration;

/// What the IMU runs.
#[derive(Clone, Debug)]
pub struct ImuConfig {
    pub params: ImuParams,
    pub keys: Keys,
    pub batch_samples: u32,
    pub ready_timeout_s: f64,
    /// Processes the IMU stays up for at the end until they are gone, and whose
    /// positions a restart trusts ([`sinsbench_scenario::RunConfig::consumers`]).
    pub consumers: Vec<String>,
    /// Also publish every sample as `sensor_msgs/msg/Imu` for ROS 2 nodes on
    /// `rmw_zenoh` (docs/protocol.md#ros2), with this publisher GID.
    pub ros2: Option<(Ros2Topic, [u8; GID_LEN])>,
    /// This session's Zenoh id (its token, and every batch's attachment).
    pub zid: String,
    /// The scenario's plan: no other is taken, nor resumed.
    pub expected: ExpectedPlan,
    /// The batches in flight towards the slowest consumer, at most, once every
    /// consumer reports where it stands ([`crate::flow`]).
    pub flow_window_bytes: u64,
}

/// How the run ended.
#[derive(Clone, Debug, PartialEq)]
pub struct ImuOutcome {
    pub samples: u64,
    pub batches: u64,
    pub interrupted: bool,
    /// Messages on the plan key that could not be used (foreign, malformed, refused).
    pub rejected_plans: u64,
}

/// A failed run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ImuError {
    #[error("no valid plan from table-sim within {0} s")]
    NoPlan(f64),
    #[error("no subscriber for the IMU batches within {0} s (is nav-client running?)")]
    NoSubscriber(f64),
    #[error(
        "every subscriber of the IMU batches left mid-run (at batch {seq}) and none came back within {timeout_s} s (did a consumer die?)"
    )]
    SubscriberLost { seq: u64, timeout_s: f64 },
    #[error("plan revision: {0}")]
    PlanUpdate(PlanUpdateError),
    #[error("the consumers' plan does not decode: {0}")]
    ResumePlan(String),
    #[error(
        "the consumers' position (sample {next_index}) lies past the plan's last sample {last}"
    )]
    ResumeBeyondPlan { next_index: u64, last: u64 },
    #[error("could not publish the {what}: {error}")]
    Put { what: &'static str, error: String },
}

pub const SUB_ALIVE: Id = 0;
pub const SUB_PLAN: Id = 1;
pub const SUB_FLOW: Id = 2;
/// The batches, in every pacing. Never with Zenoh's express flag: an express message
/// takes a transmission batch of its own, so a realtime IMU that falls behind and
/// publishes what it owes at once would fill a link's queue with a few of them and
/// the drop policy would lose the rest; batched, what is in flight is bounded by the
/// flow window in bytes (docs/protocol.md#flow-the-publishers-windows). A message that finds the link idle
/// leaves at once either way (measured: docs/benchmarks.md#realtime-latency).
pub const PUB_BATCH: Id = 0;
pub const PUB_EOR: Id = 1;
/// The batches once paced by the consumers' reports ([`crate::flow`]): a subscriber
/// that is not a consumer cannot hold them.
pub const PUB_BATCH_DROP: Id = 2;
pub const PUB_ROS2: Id = 3;
pub const PUB_ROS2_DROP: Id = 4;
const PUB_NAMES: [&str; 5] = [
    "IMU batches",
    "end-of-run",
    "IMU batches",
    "ROS 2 IMU messages",
    "ROS 2 IMU messages",
];
pub const REQ_POSITIONS: Id = 0;

#[derive(Clone, Copy, Debug, PartialEq)]
enum Phase {
    /// Waiting until a subscriber hears the batches, until the deadline (0: not
    /// started).
    Gate(Duration),
    Positions,
    /// Waiting for the first plan, until the deadline.
    FirstPlan(Duration),
    /// Regenerating the samples before the resume point.
    Skipping,
    Streaming,
    Closing(Duration),
}

/// The ROS 2 side: the message sequence (rmw_zenoh counts from 1) and plan time 0 on
/// the Unix clock (realtime; else 0, and the stamps are plan time since the epoch).
struct Ros2 {
    gid: [u8; GID_LEN],
    origin_ns: i64,
    sequence: i64,
}

/// The IMU's run.
pub struct ImuCore {
    cfg: ImuConfig,
    phase: Phase,
    out: VecDeque<Action>,
    failed: Option<ImuError>,
    shutdown: bool,
    tokens: BTreeSet<String>,
    matched: bool,
    unmatched_since: Option<Duration>,
    /// The plan messages' judge (and, through the tokens, the announced table's).
    pipeline: Pipeline,
    imu: Option<Imu>,
    realtime: bool,
    start: Duration,
    header: BatchHeader,
    /// Where a resumed stream starts.
    resume: (u64, u64),
    batch: Vec<ImuSample>,
    samples: u64,
    interrupted: bool,
    ros2: Option<Ros2>,
    /// The batches' window towards the consumers that report.
    flow: FlowGate,
}

impl ImuCore {
    pub fn new(cfg: ImuConfig) -> Self {
        let p = &cfg.params;
        let header = BatchHeader {
            seq: 0,
            first_index: 1,
            rate_hz: p.rate_hz,
            form: p.form,
            delays: p.delays,
            plan_revision: 0,
        };
        Self {
            phase: Phase::Gate(Duration::ZERO),
            out: VecDeque::new(),
            failed: None,
            shutdown: false,
            tokens: BTreeSet::new(),
            matched: false,
            unmatched_since: None,
            pipeline: Pipeline::expecting(&cfg.keys, "imu-emu", cfg.expected.clone()),
            imu: None,
            realtime: false,
            start: Duration::ZERO,
            header,
            resume: (0, 1),
            batch: Vec::with_capacity(cfg.batch_samples as usize),
            samples: 0,
            interrupted: false,
            ros2: None,
            flow: FlowGate::new(
                &cfg.keys,
                Stream::Batches,
                &cfg.consumers,
                cfg.flow_window_bytes,
                1,
            ),
            cfg,
        }
    }

    fn timeout(&self) -> Duration {
        Duration::from_secs_f64(self.cfg.ready_timeout_s)
    }

    fn source(&self) -> Vec<u8> {
        self.cfg.zid.clone().into_bytes()
    }

    fn rejected_plans(&self) -> u64 {
        let s = &self.pipeline.stream;
        s.malformed_messages + s.foreign_messages + s.refused_messages
    }

    fn outcome(&self) -> ImuOutcome {
        ImuOutcome {
            samples: self.samples,
            batches: self.header.seq,
            interrupted: self.interrupted,
            rejected_plans: self.rejected_plans(),
        }
    }

    fn on_positions(&mut self, now: Now, replies: &[crate::Reply]) {
        let (positions, ignored) = trusted_positions(
            &self.cfg.keys,
            &self.cfg.consumers,
            &self.tokens,
            &self.cfg.expected,
            replies,
        );
        for why in ignored {
            tracing::warn!("imu-emu: ignored {why}");
        }
        let Some(pos) = positions.into_iter().min_by_key(|p| p.next_index) else {
            // A new run: its plan may already be here.
            match self.pipeline.first.clone() {
                Some(m) => self.begin(now, m),
                None => self.phase = Phase::FirstPlan(now.mono + self.timeout()),
            }
            return;
        };
        let bytes = pos.plan.map(|m| m.encode_to_vec()).unwrap_or_default();
        match decode_plan_bytes(&bytes) {
            Ok((m, plan)) => {
                // Bounded before it drives work: the skip regenerates every sample up
                // to the resume point.
                let last = if m.open {
                    sins_core::clock::SampleClock::new(self.cfg.params.rate_hz).last_index_at(
                        sinsbench_motion::plan::MAX_PLAN_DURATION_S + sinsbench_stream::MAX_TAIL_S,
                    )
                } else {
                    self.cfg
                        .params
                        .clock()
                        .last_index_at(plan.duration_s() + m.tail_s)
                };
                if pos.next_index > last.saturating_add(1) {
                    self.failed = Some(ImuError::ResumeBeyondPlan {
                        next_index: pos.next_index,
                        last,
                    });
                    return;
                }
                tracing::warn!(
                    "imu-emu: resuming a run in progress at batch {}, sample {}",
                    pos.next_seq,
                    pos.next_index
                );
                // The pipeline takes the plan as a first one: its revision rule then
                // judges what follows.
                self.pipeline.adopt_plan(m.clone(), plan);
                self.resume = (pos.next_seq, pos.next_index.max(1));
                self.begin(now, m);
            }
            Err(e) => self.failed = Some(ImuError::ResumePlan(e.to_string())),
        }
    }

    /// The plan is known: the IMU on it, its pacing, the skip to the resume point.
    fn begin(&mut self, now: Now, m: v1::TablePlan) {
        self.realtime = m.pacing == v1::Pacing::Realtime as i32;
        self.start = if self.realtime {
            now.mono_of_unix(m.start_unix_ns)
        } else {
            now.mono
        };
        if let Some((topic, gid)) = &self.cfg.ros2 {
            self.out
                .push_back(Action::DeclareToken(topic.node_token(&self.cfg.zid)));
            self.out.push_back(Action::DeclareToken(
                topic.imu_publisher_token(&self.cfg.zid),
            ));
            self.ros2 = Some(Ros2 {
                gid: *gid,
                origin_ns: if self.realtime { m.start_unix_ns } else { 0 },
                sequence: 0,
            });
        }
        let plan = self.pipeline.plan().clone();
        self.imu = Some(Imu::new(plan, self.cfg.params.clone()));
        (self.header.seq, self.header.first_index) = self.resume;
        self.header.plan_revision = self.pipeline.revision;
        self.flow.restart_at(self.header.first_index);
        self.phase = Phase::Skipping;
    }

    /// A message on the plan key. Before the IMU knows where the run stands (its
    /// positions query is out), a first plan is already taken and kept; later ones are
    /// revisions, refused when they change motion already sampled.
    fn on_plan_message(&mut self, now: Now, msg: &Msg) {
        if self.pipeline.plan.is_none() {
            if self.pipeline.on_first_plan(msg) && matches!(self.phase, Phase::FirstPlan(_)) {
                let m = self.pipeline.first.clone().expect("just taken");
                self.begin(now, m);
            }
            return;
        }
        let Some(imu) = self.imu.as_mut() else {
            // Nothing sampled yet: any extension is good.
            self.pipeline.on_message(msg, now.mono);
            return;
        };
        let mut late = None;
        self.pipeline.on_plan(msg, |plan| {
            imu.extend_plan(plan.clone()).map_err(|e| {
                let why = e.to_string();
                if matches!(e, PlanUpdateError::Late { .. }) {
                    late = Some(e);
                }
                why
            })
        });
        if let Some(e) = late {
            self.failed = Some(ImuError::PlanUpdate(e));
        }
    }

    /// The last sample index that may be produced now.
    fn last_index(&self, imu: &Imu) -> u64 {
        let p = &self.pipeline;
        match horizon(p.open, self.realtime, imu.plan().duration_s(), p.tail_s) {
            Horizon::End(t) => imu.last_index_at(t),
            Horizon::Queued(t) => imu.last_index_within(t),
            Horizon::WallClock => u64::MAX,
        }
    }

    fn end(&mut self, now: Now) {
        let imu = self.imu.as_ref();
        let next = imu.map_or(1, Imu::next_index);
        let eor = v1::EndOfRun {
            process: keys::IMU.into(),
            t_end_ns: imu.map_or(0, |i| i.nominal_time_ns(next - 1)),
            last_seq: self.header.seq.saturating_sub(1),
            batches: self.header.seq,
            last_sample_index: next - 1,
            reason: if self.interrupted {
                "interrupted"
            } else {
                "plan complete"
            }
            .into(),
        };
        if self.flow.held > Duration::ZERO || self.flow.refused > 0 {
            tracing::warn!(
                "imu-emu: the consumers' window held the batches {:.3} s in all; {} flow reports ignored",
                self.flow.held.as_secs_f64(),
                self.flow.refused
            );
        }
        self.out.push_back(Action::Publish {
            publisher: PUB_EOR,
            payload: eor.encode_to_vec(),
            attachment: Some(self.source()),
        });
        self.phase = Phase::Closing(now.mono + self.timeout());
    }

    /// The next batch, or why not yet.
    fn stream_step(&mut self, now: Now) -> Step<Result<ImuOutcome, ImuError>> {
        if self.shutdown {
            self.interrupted = true;
            self.end(now);
            return Step::Yield;
        }
        let imu = self.imu.as_ref().expect("streaming has an IMU");
        if self.batch.is_empty() {
            let last = self.last_index(imu);
            if imu.next_index() > last {
                if !self.pipeline.open {
                    self.end(now);
                    return Step::Yield;
                }
                return Step::Wait { until: None }; // the next revision
            }
            let imu = self.imu.as_mut().expect("checked");
            while self.batch.len() < self.cfg.batch_samples as usize && imu.next_index() <= last {
                self.batch.push(imu.next_sample());
            }
        }
        let imu = self.imu.as_ref().expect("checked");
        if self.realtime {
            let t_last = imu.nominal_time_s(self.batch.last().map_or(0, |s| s.index));
            let due = self.start + Duration::from_secs_f64(t_last.clamp(0.0, 1e9));
            if now.mono < due {
                return Step::Wait {
                    until: Some(Deadline::precise(due)),
                };
            }
        }
        if !self.matched {
            let since = *self.unmatched_since.get_or_insert(now.mono);
            let limit = since + self.timeout();
            if now.mono >= limit {
                return Step::Done(Err(ImuError::SubscriberLost {
                    seq: self.header.seq,
                    timeout_s: self.cfg.ready_timeout_s,
                }));
            }
            return Step::Wait {
                until: Some(Deadline::coarse(limit)),
            };
        }
        if let Some(since) = self.unmatched_since.take() {
            tracing::warn!(
                "imu-emu: batch {} held {:.3} s until a subscriber was known again",
                self.header.seq,
                now.mono.saturating_sub(since).as_secs_f64()
            );
        }
        self.header.first_index = self.batch[0].index;
        self.header.plan_revision = self.pipeline.revision;
        let payload = batch_to_wire(&self.header, &self.batch).encode_to_vec();
        if !self.flow.admits(now.mono, payload.len()) {
            // The slowest consumer has a window's worth still to take: its next report.
            return Step::Wait {
                until: self.flow.recheck_at().map(Deadline::coarse),
            };
        }
        let paced = self.flow.paced();
        let end = self.batch.last().map_or(0, |s| s.index).saturating_add(1);
        self.flow.published(end, payload.len());
        self.ros2_messages(now, paced);
        self.samples += self.batch.len() as u64;
        self.header.seq += 1;
        self.batch.clear();
        Step::Act(Action::Publish {
            publisher: if paced { PUB_BATCH_DROP } else { PUB_BATCH },
            payload,
            attachment: Some(self.source()),
        })
    }

    /// The batch's samples as ROS 2 messages, after it (one publication time for them
    /// all: they leave together).
    fn ros2_messages(&mut self, now: Now, paced: bool) {
        let Some(r) = &mut self.ros2 else { return };
        for s in &self.batch {
            let stamp_ns = r.origin_ns.saturating_add(s.t_ns);
            let msg = ros2_imu(s, self.cfg.params.rate_hz, stamp_ns);
            r.sequence += 1;
            let attachment = sinsbench_proto::ros2::attachment(r.sequence, now.unix_ns, &r.gid);
            self.out.push_back(Action::Publish {
                publisher: if paced { PUB_ROS2_DROP } else { PUB_ROS2 },
                payload: msg.to_cdr(),
                attachment: Some(attachment),
            });
        }
    }
}

impl Core for ImuCore {
    type Outcome = Result<ImuOutcome, ImuError>;
    type Output = std::convert::Infallible;

    fn wiring(&self) -> Wiring {
        let k = &self.cfg.keys;
        let publication = |key: String, congestion, watch_matching: bool| Publication {
            key,
            congestion,
            watch_matching,
        };
        let (block, drop) = (Congestion::Block, Congestion::Drop);
        let mut publishers = vec![
            publication(k.imu_batch(), block, true),
            publication(k.end_of_run(keys::IMU), block, false),
            publication(k.imu_batch(), drop, false),
        ];
        if let Some((t, _)) = &self.cfg.ros2 {
            publishers.push(publication(t.imu_key(), block, false));
            publishers.push(publication(t.imu_key(), drop, false));
        }
        Wiring {
            subscriptions: vec![
                Subscription {
                    key: k.alive_all(),
                    kind: SubKind::Liveliness,
                },
                Subscription {
                    key: k.plan(),
                    kind: SubKind::Queue,
                },
                Subscription {
                    key: k.flow_all(),
                    kind: SubKind::Queue,
                },
            ],
            publishers,
            queryables: Vec::new(),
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
                self.pipeline.on_alive(key, put);
                self.flow.on_alive(key, put);
            }
            Event::Message {
                sub: SUB_FLOW,
                key,
                payload,
                source,
                ..
            } => self.flow.on_report(key, payload, source, &self.tokens),
            Event::Matched {
                publisher: PUB_BATCH,
                matched,
            } => self.matched = matched,
            Event::Message {
                sub: SUB_PLAN,
                key,
                payload,
                source,
                ..
            } => self.on_plan_message(
                now,
                &Msg {
                    key,
                    payload,
                    source,
                },
            ),
            Event::Replies {
                request: REQ_POSITIONS,
                replies,
            } if self.phase == Phase::Positions => self.on_positions(now, &replies),
            Event::PutFailed { publisher, error } => {
                self.failed.get_or_insert(ImuError::Put {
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
            Phase::Gate(_) | Phase::Positions | Phase::FirstPlan(_) | Phase::Skipping
                if self.shutdown =>
            {
                Step::Done(Ok(self.outcome_interrupted()))
            }
            Phase::Gate(deadline) => {
                if deadline == Duration::ZERO {
                    self.phase = Phase::Gate(now.mono + self.timeout());
                    return Step::Yield;
                }
                // Announced only once the navigator hears the batches: the table
                // starts when every peer is up, and nothing can be late or lost.
                if self.matched {
                    self.phase = Phase::Positions;
                    let token = self.cfg.keys.alive_source(keys::IMU, &self.cfg.zid);
                    self.out.push_back(Action::Get {
                        request: REQ_POSITIONS,
                        key: self.cfg.keys.ack_all(),
                        timeout: Duration::from_secs(1),
                    });
                    return Step::Act(Action::DeclareToken(token));
                }
                if now.mono >= deadline {
                    return Step::Done(Err(ImuError::NoSubscriber(self.cfg.ready_timeout_s)));
                }
                Step::Wait {
                    until: Some(Deadline::coarse(deadline)),
                }
            }
            Phase::Positions => Step::Wait { until: None },
            Phase::FirstPlan(deadline) => {
                if now.mono >= deadline {
                    return Step::Done(Err(ImuError::NoPlan(self.cfg.ready_timeout_s)));
                }
                Step::Wait {
                    until: Some(Deadline::coarse(deadline)),
                }
            }
            Phase::Skipping => {
                // Exactly the samples an uninterrupted IMU would give from here (the
                // noise and the quantization residual carried through), in chunks so
                // that a signal is heard while a long run is skipped (the plan's later
                // revisions wait their turn).
                let target = self.resume.1;
                let imu = self.imu.as_mut().expect("skipping has an IMU");
                if imu.next_index() < target {
                    imu.skip_to(target.min(imu.next_index().saturating_add(100_000)));
                    return Step::Busy;
                }
                self.phase = Phase::Streaming;
                Step::Yield
            }
            Phase::Streaming => self.stream_step(now),
            Phase::Closing(deadline) => {
                let k = &self.cfg.keys;
                let consumers = self.cfg.consumers.iter().map(String::as_str);
                let present = crate::rules::consumers_present(k, consumers, &self.tokens);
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

impl ImuCore {
    /// A run stopped by a signal before any sample.
    fn outcome_interrupted(&self) -> ImuOutcome {
        ImuOutcome {
            samples: 0,
            batches: 0,
            interrupted: true,
            rejected_plans: self.rejected_plans(),
        }
    }
}

/// A sample as `sensor_msgs/msg/Imu`: the stamp is its nominal time `t_k` (on the plan
/// clock), f and ω in body axes (`frame_id` `imu`); an increment sample as its mean
/// rates (increment × rate); no orientation (`orientation_covariance[0] = -1`, ROS's "not
/// given"); the other covariances 0 ("unknown").
pub fn ros2_imu(s: &ImuSample, rate_hz: u32, stamp_ns: i64) -> sinsbench_proto::ros2::Imu {
    use sinsbench_proto::ros2::{Header, Imu, Time, Vector3};
    let rate = f64::from(rate_hz);
    let (w, f) = match (&s.rates, &s.increments) {
        (Some(r), _) => (r.omega_body_rad_s, r.f_body_mps2),
        (None, Some(i)) => (i.dtheta_body_rad * rate, i.dv_body_mps * rate),
        (None, None) => Default::default(),
    };
    let v = |x: nalgebra::Vector3<f64>| Vector3 {
        x: x.x,
        y: x.y,
        z: x.z,
    };
    let mut orientation_covariance = [0.0; 9];
    orientation_covariance[0] = -1.0;
    Imu {
        header: Header {
            stamp: Time::from_ns(stamp_ns),
            frame_id: "imu".into(),
        },
        orientation_covariance,
        angular_velocity: v(w),
        linear_acceleration: v(f),
        ..Default::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::table::tests::hold_plan;
    use crate::testing::{Harness, Shape, count, payloads, published, shapes};
    use sinsbench_imu::OutputForm;
    use sinsbench_motion::wire::plan_to_wire;

    const TABLE: &str = "7a";

    fn config() -> ImuConfig {
        ImuConfig {
            params: ImuParams::ideal(100, OutputForm::Increments),
            keys: Keys::new("t", "r").unwrap(),
            batch_samples: 10,
            ready_timeout_s: 5.0,
            consumers: vec![keys::NAV.into()],
            ros2: None,
            zid: "1b".into(),
            expected: ExpectedPlan::of(&hold_plan(1.0), false),
            flow_window_bytes: crate::flow::MIN_WINDOW_BYTES,
        }
    }

    /// A 1 s hold's plan message (100 samples at 100 Hz), fast unless `start_unix_ns`.
    fn plan_msg(open: bool, start_unix_ns: i64) -> v1::TablePlan {
        let mut m = plan_to_wire(&hold_plan(1.0));
        m.open = open;
        if start_unix_ns > 0 {
            m.pacing = v1::Pacing::Realtime as i32;
            m.start_unix_ns = start_unix_ns;
        }
        m
    }

    /// An IMU whose batches are heard and whose table is announced, past its
    /// positions query (with these replies).
    fn asked(replies: Vec<crate::Reply>) -> Harness<ImuCore> {
        asked_with(config(), replies)
    }

    /// Command mode: the plan is open, the scenario's setup only is checked.
    fn commanded() -> ImuConfig {
        ImuConfig {
            expected: ExpectedPlan::of(&hold_plan(1.0), true),
            ..config()
        }
    }

    fn asked_with(cfg: ImuConfig, replies: Vec<crate::Reply>) -> Harness<ImuCore> {
        let k = cfg.keys.clone();
        let mut h = Harness::new(ImuCore::new(cfg));
        assert!(h.run_until_wait().is_empty());
        h.matched(PUB_BATCH, true);
        let acts = h.run_until_wait();
        assert_eq!(
            acts[0],
            Action::DeclareToken(k.alive_source(keys::IMU, "1b"))
        );
        assert_eq!(shapes(&acts[1..]), vec![Shape::Get(REQ_POSITIONS)]);
        h.alive(&k.alive_source(keys::TABLE, TABLE), true);
        h.alive(&k.alive_source(keys::NAV, "ee"), true);
        h.replies(REQ_POSITIONS, replies);
        h
    }

    fn send_plan(h: &mut Harness<ImuCore>, m: &v1::TablePlan, source: &str) {
        let key = h.core.cfg.keys.plan();
        h.message(SUB_PLAN, &key, &m.encode_to_vec(), Some(source.as_bytes()));
    }

    fn batches(acts: &[Action], publisher: Id) -> Vec<v1::ImuBatch> {
        payloads(acts, publisher)
            .iter()
            .map(|p| v1::ImuBatch::decode(&p[..]).unwrap())
            .collect()
    }

    #[test]
    fn the_announced_tables_plan_is_sampled_whole_in_numbered_batches() {
        let mut h = asked(Vec::new());
        assert!(h.run_until_wait().is_empty(), "no plan yet");
        // A plan from a session that is not the announced table is not taken.
        send_plan(&mut h, &plan_msg(false, 0), "99");
        assert!(h.run_until_wait().is_empty());
        send_plan(&mut h, &plan_msg(false, 0), TABLE);
        let acts = h.run_until_wait();
        let b = batches(&acts, PUB_BATCH);
        assert_eq!(b.len(), 10);
        for (seq, m) in b.iter().enumerate() {
            assert_eq!(m.seq, seq as u64);
            assert_eq!(m.first_index, 1 + 10 * seq as u64);
        }
        assert_eq!(shapes(&acts).last(), Some(&published(PUB_EOR)));
        let eor = v1::EndOfRun::decode(&payloads(&acts, PUB_EOR)[0][..]).unwrap();
        assert_eq!((eor.last_seq, eor.last_sample_index), (9, 100));
        // It stays until nav-client is gone.
        assert!(h.done().is_none());
        let k = h.core.cfg.keys.clone();
        h.alive(&k.alive_source(keys::NAV, "ee"), false);
        assert_eq!(
            h.done(),
            Some(Ok(ImuOutcome {
                samples: 100,
                batches: 10,
                interrupted: false,
                rejected_plans: 1
            }))
        );
    }

    #[test]
    fn once_the_consumer_reports_the_batches_leave_without_blocking_within_its_window() {
        // docs/protocol.md#flow: 20 s at 100 Hz in batches of 10 (200 batches of a few
        // hundred bytes), far more than the 64 KiB window.
        let plan = hold_plan(20.0);
        let cfg = ImuConfig {
            expected: ExpectedPlan::of(&plan, false),
            ..config()
        };
        let mut h = asked_with(cfg, Vec::new());
        let k = h.core.cfg.keys.clone();
        let report = |next_index: u64| {
            v1::StreamPosition {
                process: keys::NAV.into(),
                next_index,
                ..Default::default()
            }
            .encode_to_vec()
        };
        // A report under a session that holds no token of nav-client changes nothing.
        h.message(SUB_FLOW, &k.flow(keys::NAV), &report(1), Some(b"99"));
        assert!(!h.core.flow.paced());
        h.message(SUB_FLOW, &k.flow(keys::NAV), &report(1), Some(b"ee"));
        assert!(h.core.flow.paced());
        send_plan(&mut h, &plan_to_wire(&plan), TABLE);
        let acts = h.run_until_wait();
        assert_eq!(
            count(&acts, PUB_BATCH),
            0,
            "nothing on the blocking publisher"
        );
        let sent = batches(&acts, PUB_BATCH_DROP);
        let bytes: u64 = payloads(&acts, PUB_BATCH_DROP)
            .iter()
            .map(|p| p.len() as u64 + crate::flow::MESSAGE_OVERHEAD)
            .sum();
        assert!(
            (10..200).contains(&sent.len()) && bytes <= crate::flow::MIN_WINDOW_BYTES,
            "held by the window: {} batches, {bytes} bytes",
            sent.len()
        );
        // Held: it looks again only to name the consumer it waits for.
        assert_eq!(
            h.wait_until(),
            Some(Deadline::coarse(crate::flow::HELD_WARN))
        );
        // As the consumer takes them, the rest follows, to the end.
        let mut next = sent.last().unwrap().first_index + 10;
        let mut all = sent.len();
        for _ in 0..100 {
            h.message(SUB_FLOW, &k.flow(keys::NAV), &report(next), Some(b"ee"));
            let acts = h.run_until_wait();
            let more = batches(&acts, PUB_BATCH_DROP);
            all += more.len();
            if let Some(b) = more.last() {
                next = b.first_index + 10;
            }
            if count(&acts, PUB_EOR) == 1 {
                break;
            }
        }
        assert_eq!(all, 200);
        // A consumer whose token went no longer paces: the blocking publisher again.
        h.alive(&k.alive_source(keys::NAV, "ee"), false);
        assert!(!h.core.flow.paced());
    }

    #[test]
    fn no_subscriber_or_no_plan_within_the_ready_timeout_is_an_error() {
        let mut h = Harness::new(ImuCore::new(config()));
        h.run_until_wait();
        h.advance(Duration::from_secs(6));
        assert_eq!(h.done(), Some(Err(ImuError::NoSubscriber(5.0))));
        let mut h = asked(Vec::new());
        h.run_until_wait();
        h.advance(Duration::from_secs(6));
        assert_eq!(h.done(), Some(Err(ImuError::NoPlan(5.0))));
    }

    #[test]
    fn a_plan_announced_before_the_positions_came_is_kept() {
        let cfg = config();
        let k = cfg.keys.clone();
        let mut h = Harness::new(ImuCore::new(cfg));
        h.run_until_wait();
        h.matched(PUB_BATCH, true);
        h.run_until_wait();
        h.alive(&k.alive_source(keys::TABLE, TABLE), true);
        send_plan(&mut h, &plan_msg(false, 0), TABLE);
        h.replies(REQ_POSITIONS, Vec::new());
        assert_eq!(count(&h.run_until_wait(), PUB_BATCH), 10);
    }

    fn position(next_seq: u64, next_index: u64) -> crate::Reply {
        crate::Reply {
            payload: v1::StreamPosition {
                process: keys::NAV.into(),
                next_seq,
                next_index,
                truth_received: 0,
                plan: Some(plan_msg(false, 0)),
            }
            .encode_to_vec(),
            replier: Some("ee".into()),
        }
    }

    #[test]
    fn a_restarted_imu_goes_on_where_the_consumers_stand() {
        let mut h = asked(vec![position(4, 41)]);
        let b = batches(&h.run_until_wait(), PUB_BATCH);
        assert_eq!(b.len(), 6);
        assert_eq!((b[0].seq, b[0].first_index), (4, 41));
        assert_eq!(
            b.last().map(|m| m.first_index + u64::from(m.count) - 1),
            Some(100)
        );
    }

    #[test]
    fn a_position_past_the_plan_is_refused_before_any_work() {
        // A forged next_index of 2^62 would make the IMU regenerate samples for ever.
        let mut h = asked(vec![position(4, 1 << 62)]);
        assert_eq!(
            h.done(),
            Some(Err(ImuError::ResumeBeyondPlan {
                next_index: 1 << 62,
                last: 100
            }))
        );
    }

    #[test]
    fn realtime_batches_leave_at_their_last_samples_instant() {
        let mut h = asked(Vec::new());
        h.run_until_wait();
        // Plan time 0 one second from now.
        let start = h.now.unix_ns + 1_000_000_000;
        send_plan(&mut h, &plan_msg(false, start), TABLE);
        assert!(h.run_until_wait().is_empty());
        // Samples 1..=10 end at t = 0.1 s: due 1.1 s from now, to the microsecond.
        assert_eq!(
            h.wait_until(),
            Some(Deadline::precise(Duration::from_millis(1100)))
        );
        h.advance(Duration::from_millis(1100));
        let acts = h.run_until_wait();
        assert_eq!(shapes(&acts), vec![published(PUB_BATCH)]);
    }

    /// A 1 s hold then a roll about the table's axis.
    fn hold_then_roll() -> sinsbench_motion::Plan {
        let toml = r#"
            [site]
            latitude_deg = 45.0
            longitude_deg = 0.0
            [table]
            [[table.axis]]
            direction_enu = [0.0, 1.0, 0.0]
            [[plan.segment]]
            kind = "hold"
            duration_s = 1.0
            [[plan.segment]]
            kind = "roll"
            axis = 1
            turns = 1
            rate_deg_s = 90
            accel_deg_s2 = 90
        "#;
        sinsbench_motion::config::BenchConfig::from_toml(toml)
            .and_then(|c| c.to_plan())
            .unwrap()
    }

    #[test]
    fn an_open_plan_is_sampled_as_far_as_it_goes_then_as_far_as_its_revision() {
        let mut h = asked_with(commanded(), Vec::new());
        h.run_until_wait();
        send_plan(&mut h, &plan_msg(true, 0), TABLE);
        let acts = h.run_until_wait();
        assert_eq!(count(&acts, PUB_BATCH), 10, "the queued second");
        assert_eq!(
            count(&acts, PUB_EOR),
            0,
            "an open plan waits for its next revision"
        );
        // A message that is no extension is refused and counted; the run goes on.
        let mut r = plan_to_wire(&hold_plan(0.5));
        (r.revision, r.open) = (1, true);
        send_plan(&mut h, &r, TABLE);
        assert!(h.run_until_wait().is_empty());
        // The next revision appends a roll and closes the plan: the rest of it, 10
        // samples a batch at 100 Hz, follows.
        let plan = hold_then_roll();
        let mut r = plan_to_wire(&plan);
        (r.revision, r.open) = (1, false);
        send_plan(&mut h, &r, TABLE);
        let acts = h.run_until_wait();
        let rest = (plan.duration_s() - 1.0) * 100.0 / 10.0;
        assert_eq!(count(&acts, PUB_BATCH) as f64, rest.ceil());
        assert!(
            batches(&acts, PUB_BATCH)
                .iter()
                .all(|b| b.plan_revision == 1)
        );
        assert_eq!(count(&acts, PUB_EOR), 1);
        assert_eq!(h.core.outcome().rejected_plans, 1);
    }

    #[test]
    fn a_revision_that_changes_motion_already_sampled_fails_the_run() {
        // Realtime, open: the IMU samples the rest pose past the plan's end as the
        // wall clock goes; a segment commanded to start inside that is too late.
        let mut h = asked_with(commanded(), Vec::new());
        h.run_until_wait();
        let start = h.now.unix_ns;
        send_plan(&mut h, &plan_msg(true, start), TABLE);
        h.advance(Duration::from_secs(2));
        assert_eq!(count(&h.run_until_wait(), PUB_BATCH), 20);
        let mut r = plan_to_wire(&hold_then_roll());
        (r.revision, r.open, r.pacing, r.start_unix_ns) =
            (1, true, v1::Pacing::Realtime as i32, h.now.unix_ns);
        send_plan(&mut h, &r, TABLE);
        assert!(matches!(
            h.done(),
            Some(Err(ImuError::PlanUpdate(PlanUpdateError::Late { .. })))
        ));
    }

    #[test]
    fn a_subscriber_that_leaves_mid_run_holds_the_stream_then_fails_it() {
        let mut h = asked(Vec::new());
        h.run_until_wait();
        h.matched(PUB_BATCH, false);
        send_plan(&mut h, &plan_msg(false, 0), TABLE);
        assert!(h.run_until_wait().is_empty());
        h.advance(Duration::from_secs(6));
        assert_eq!(
            h.done(),
            Some(Err(ImuError::SubscriberLost {
                seq: 0,
                timeout_s: 5.0
            }))
        );
    }

    #[test]
    fn ros2_messages_follow_each_batch_one_per_sample() {
        let mut cfg = config();
        let topic = Ros2Topic::new(0, "/imu", "node").unwrap();
        cfg.ros2 = Some((topic, [7; GID_LEN]));
        let k = cfg.keys.clone();
        let mut h = Harness::new(ImuCore::new(cfg));
        h.run_until_wait();
        h.matched(PUB_BATCH, true);
        h.run_until_wait();
        h.alive(&k.alive_source(keys::TABLE, TABLE), true);
        h.replies(REQ_POSITIONS, Vec::new());
        send_plan(&mut h, &plan_msg(false, 0), TABLE);
        let acts = h.run_until_wait();
        assert_eq!(shapes(&acts[..2]), vec![Shape::Token, Shape::Token]);
        assert_eq!(count(&acts, PUB_ROS2), 100);
        assert_eq!(
            shapes(&acts[2..4]),
            vec![published(PUB_BATCH), published(PUB_ROS2)]
        );
    }
}
