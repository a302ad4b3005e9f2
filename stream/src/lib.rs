//! What a consumer of a run accepts, without IO: the stream pipeline that every process
//! reading a run shares (nav-client, nav-eval, the recorder), fed one message at a time
//! as bytes with their key and source id (the service's Zenoh shell,
//! `sinsbench_bus::driver` running a core of `sinsbench_cores`, does the subscribing).
//!
//! It owns the plan and its revisions (command mode) and the batches held for them;
//! batch and sample accounting by sequence number and sample index; which session is
//! the announced publisher of each stream (liveliness) and which messages are foreign;
//! the truth monitor; and the end-of-run accounting. Every number from the wire is
//! bounded before it drives work or memory (docs/protocol.md, "What a consumer
//! accepts"). What the counts mean for the run is [`sinsbench_nav::report::verdict`].
//!
//! No clock is read here and nothing blocks: the time of every message is a parameter
//! (time since the consumer started, from its driver's clock), and the back-pressure
//! of a fast truth stream is the driver's (`sinsbench_bus::driver`).

pub mod expected;
pub mod truth_check;

pub use expected::{ExpectedPlan, plan_hash};

use crate::truth_check::TruthCheck;
use sinsbench_imu::wire::{BatchHeader, ImuBatch};
use sinsbench_motion::Plan;
use sinsbench_nav::errors::LineFit;
use sinsbench_nav::report::StreamStats;
use sinsbench_proto::keys::{self, Keys};
use sinsbench_proto::v1;
use sinsbench_proto::wire::{WireError, bad, decode};
use std::collections::VecDeque;
use std::sync::Arc;
use std::time::Duration;

/// Batches held back for a plan revision of an open plan, at most (later ones are
/// refused and counted).
pub const MAX_HELD_BATCHES: usize = 4096;

/// Samples held back for a plan revision, at most (about 40 MiB).
pub const MAX_HELD_SAMPLES: usize = 1 << 18;

/// A passive consumer's IMU batches that came before the plan, kept until it comes, at
/// most (messages, and their bytes). Messages of different publishers are not ordered:
/// a recorder can see the IMU's first batches before the table's plan.
pub const MAX_EARLY_BATCHES: usize = 1024;
pub const MAX_EARLY_BYTES: usize = 64 << 20;

/// The most samples one batch may carry (a scenario's `[run] batch_samples` limit).
pub const MAX_BATCH_SAMPLES: u32 = sinsbench_imu::wire::MAX_BATCH_SAMPLES;

/// The largest gap of lost samples a batch may follow (100 s at 2 kHz): the navigator
/// and the linear model are stepped through a gap sample by sample, so a larger one
/// would block the consumer; past it the stream cannot be recovered, and later batches
/// are refused (their samples counted lost).
pub const MAX_GAP_SAMPLES: u64 = 200_000;

/// Truth messages waiting, at most: before the plan comes, held for a plan revision,
/// or in a driver's inbox (whose callback then waits for room: the table's transport
/// is back-pressured instead of losing truth, as fast pacing sends a whole plan's
/// truth at once, far ahead of the IMU). Past it a message is dropped and counted.
pub const MAX_TRUTH_INBOX: usize = 1 << 16;

/// The longest tail after a plan's end a message may announce (s): one day, as a
/// scenario's `[run]` and `[nav] tail_s`.
pub use sinsbench_nav::config::MAX_TAIL_S;

/// The fastest truth rate a plan message may announce (Hz), as a scenario's
/// `[run] truth_rate_hz`.
pub const MAX_TRUTH_RATE_HZ: f64 = 10_000.0;

/// One message as the pipeline sees it.
#[derive(Clone, Copy, Debug)]
pub struct Msg<'a> {
    pub key: &'a str,
    pub payload: &'a [u8],
    /// The source id the message carries (a Zenoh session id; its attachment).
    pub source: Option<&'a [u8]>,
}

/// The two stream publishers of a run. A consumer accepts their messages only from
/// the session that announced itself for the role (its liveliness token
/// `alive/{process}/{zid}`, and the same id as each message's attachment).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    Table,
    Imu,
}

impl Role {
    /// The process name in keys.
    pub fn process(self) -> &'static str {
        match self {
            Role::Table => keys::TABLE,
            Role::Imu => keys::IMU,
        }
    }

    fn of(process: &str) -> Option<Role> {
        match process {
            keys::TABLE => Some(Role::Table),
            keys::IMU => Some(Role::Imu),
            _ => None,
        }
    }
}

/// The session announced for a role.
#[derive(Clone, Debug, PartialEq, Eq)]
struct Source {
    zid: String,
    gone: bool,
}

/// A truth message and the source id it carried.
type SourcedTruth = (Option<Vec<u8>>, v1::TruthState);

/// What the end-of-run accounting found.
#[derive(Clone, Debug, PartialEq)]
pub struct Closing {
    /// The last sample index the run needed: the plan and its tail, or the IMU's own
    /// last sample when it says more.
    pub last_index: u64,
    /// The IMU ended with a reason other than a complete plan.
    pub imu_cut_short: Option<String>,
}

/// The run's streams as one consumer receives them.
pub struct Pipeline {
    program: &'static str,
    keys: Keys,
    /// Check every stream message's source against the announced publisher (off for a
    /// passive consumer, which records whatever is on the keys).
    check_sources: bool,
    /// The scenario's plan: any other plan is refused ([`Pipeline::expect_plan`]).
    expected: Option<ExpectedPlan>,
    sources: [Option<Source>; 2],
    /// The counts of the run so far.
    pub stream: StreamStats,
    /// The plan as announced (the first revision until the first plan is taken).
    pub plan: Option<Arc<Plan>>,
    /// The first revision's message (pacing, wall-clock start, truth rate).
    pub first: Option<v1::TablePlan>,
    /// The latest revision's message.
    pub latest: Option<v1::TablePlan>,
    pub revision: u32,
    /// The plan is open (command mode): later revisions may extend it.
    pub open: bool,
    pub tail_s: f64,
    held_batches: VecDeque<ImuBatch>,
    held_samples: usize,
    /// Batch messages (payload, source) that came before the plan, and their bytes.
    early: Vec<(Vec<u8>, Option<Vec<u8>>)>,
    early_bytes: usize,
    /// The next sample index expected (the sample after the last batch accepted).
    next_index: u64,
    held_truth: Vec<v1::TruthState>,
    /// Truth that came before the plan (checked once it comes).
    early_truth: Vec<SourcedTruth>,
    truth_check: TruthCheck,
    /// The IMU header of the first batch accepted: every later batch must match it.
    pub header0: Option<BatchHeader>,
    expected_seq: u64,
    arrivals: LineFit,
    /// Samples in the batches accepted.
    pub samples_received: u64,
    /// Samples in the batches dropped as out of order.
    pub samples_out_of_order: u64,
    /// The newest sample index accepted.
    pub newest_index: u64,
    /// The IMU's end-of-run, once it came.
    pub imu_end: Option<v1::EndOfRun>,
    /// When the last message from the IMU arrived on the batch key (time since the
    /// consumer started).
    last_batch: Duration,
    /// Every session heard on the streams' keys.
    sessions: Vec<SessionSeen>,
    /// The role whose announced session sent the message being judged now, to count
    /// its refusal against that session (at most once per message).
    judging: Option<Role>,
    /// The consumer's own clock at its last step, and its longest gap.
    own_last: Option<Duration>,
    own_worst: Duration,
}

/// A gap of a consumer's own clock between two of its steps longer than this is its
/// own stall (its driver steps it at least every 50 ms while it waits, and its work
/// comes in chunks of at most a few milliseconds).
pub const OWN_STALL: Duration = Duration::from_secs(1);

/// Sessions named in a report's `stream.sessions`, at most (a flood of forged ids is
/// counted under [`OTHER_SESSIONS`]).
pub const MAX_SESSIONS: usize = 64;

/// The name the sessions past [`MAX_SESSIONS`] are counted under.
pub const OTHER_SESSIONS: &str = "(other sessions)";

pub use sinsbench_nav::report::SessionSeen;

impl Pipeline {
    /// The pipeline of a consumer of the run under `keys`; `check_sources`: accept
    /// stream messages only from the announced publishers ([`Pipeline::on_alive`]).
    /// Its clock starts now: every later time given to it is time since this call.
    pub fn new(keys: &Keys, program: &'static str, check_sources: bool) -> Self {
        Self {
            program,
            keys: keys.clone(),
            check_sources,
            expected: None,
            sources: [None, None],
            stream: StreamStats::default(),
            plan: None,
            first: None,
            latest: None,
            revision: 0,
            open: false,
            tail_s: 0.0,
            held_batches: VecDeque::new(),
            held_samples: 0,
            early: Vec::new(),
            early_bytes: 0,
            next_index: 1,
            held_truth: Vec::new(),
            early_truth: Vec::new(),
            truth_check: TruthCheck::default(),
            header0: None,
            expected_seq: 0,
            arrivals: LineFit::default(),
            samples_received: 0,
            samples_out_of_order: 0,
            newest_index: 0,
            imu_end: None,
            last_batch: Duration::ZERO,
            own_last: None,
            own_worst: Duration::ZERO,
            sessions: Vec::new(),
            judging: None,
        }
    }

    /// The consumer runs at `now` (called at each of its steps while its streams are
    /// open): a gap since the last call longer than [`OWN_STALL`] is its own stall,
    /// noted in the interruptions and, the longest, in `stream.own_stall`.
    pub fn on_own_clock(&mut self, now: Duration) {
        let gap = self
            .own_last
            .map_or(Duration::ZERO, |t| now.saturating_sub(t));
        self.own_last = Some(now);
        if gap <= OWN_STALL {
            return;
        }
        let note = format!(
            "{} itself did not run for {:.1} s (a gap of its own clock, at {:.1} s)",
            self.program,
            gap.as_secs_f64(),
            now.as_secs_f64()
        );
        tracing::warn!("{note}");
        if gap > self.own_worst {
            self.own_worst = gap;
            self.stream.own_stall = Some(note.clone());
        }
        self.stream.interruptions.push(note);
    }

    /// The pipeline of a consumer that loaded the scenario: [`Pipeline::new`] checking
    /// sources, and taking only the scenario's plan ([`Pipeline::expect_plan`]).
    pub fn expecting(keys: &Keys, program: &'static str, e: ExpectedPlan) -> Self {
        let mut p = Self::new(keys, program, true);
        p.expect_plan(e);
        p
    }

    /// From now on, only `e`'s plan is taken (the first one and every revision); any
    /// other is refused and counted, whatever session sent it.
    pub fn expect_plan(&mut self, e: ExpectedPlan) {
        self.expected = Some(e);
    }

    /// Whether a plan message may be the expected plan, from its size and segment
    /// count, before it is decoded ([`ExpectedPlan::precheck`]); refused and counted
    /// if not.
    fn plan_may_be_expected(&mut self, msg: &Msg) -> bool {
        match self.expected.as_ref().map(|e| e.precheck(msg.payload)) {
            Some(Err(why)) => {
                self.refuse(format!("{}: {why}", msg.key));
                false
            }
            _ => true,
        }
    }

    /// Whether `m` is the plan this consumer expects (any plan, when it expects none);
    /// refused and counted if not.
    fn expected_plan(&mut self, key: &str, m: &v1::TablePlan) -> bool {
        match self.expected.as_ref().map(|e| e.check(m)) {
            Some(Err(why)) => {
                self.refuse(format!("{key}: {why}"));
                false
            }
            _ => true,
        }
    }

    /// The run's keys.
    pub fn keys(&self) -> &Keys {
        &self.keys
    }

    /// Any message of the run, routed by its key (a passive consumer's input), at
    /// `now`: the plan and its revisions, the batches (accounted; the batch is not
    /// kept), the IMU's and the table's end-of-run, the truth. Other keys are not this
    /// pipeline's.
    pub fn on_message(&mut self, msg: &Msg, now: Duration) {
        let k = &self.keys;
        if msg.key == k.plan() {
            if self.plan.is_none() {
                if self.on_first_plan(msg) {
                    // The batches that came before it, in the order they came.
                    let key = self.keys.imu_batch();
                    for (payload, source) in std::mem::take(&mut self.early) {
                        self.on_batch(
                            &Msg {
                                key: &key,
                                payload: &payload,
                                source: source.as_deref(),
                            },
                            now,
                        );
                    }
                    self.early_bytes = 0;
                }
            } else {
                let before = self.plan().clone();
                self.on_plan(msg, |p| {
                    p.first_change_after(&before)
                        .map(|_| ())
                        .ok_or_else(|| "not an extension of the current plan".to_string())
                });
            }
        } else if msg.key == k.imu_batch() {
            if self.plan.is_some() {
                self.on_batch(msg, now);
            } else if self.early.len() < MAX_EARLY_BATCHES
                && self.early_bytes.saturating_add(msg.payload.len()) <= MAX_EARLY_BYTES
            {
                // Before any plan: kept until it comes (then checked against it).
                self.early_bytes += msg.payload.len();
                self.early
                    .push((msg.payload.to_vec(), msg.source.map(<[u8]>::to_vec)));
            } else {
                self.malformed(
                    msg.key,
                    &format!(
                        "an IMU batch before the plan, beyond the {MAX_EARLY_BATCHES} batches \
                         ({MAX_EARLY_BYTES} bytes) kept until it comes"
                    ),
                );
            }
        } else if msg.key == k.end_of_run(keys::IMU) {
            self.on_imu_end(msg);
        } else if msg.key == k.end_of_run(keys::TABLE) {
            self.on_table_end(msg);
        } else if msg.key == k.truth() {
            self.on_truth(msg);
        }
    }

    /// A message on the truth key: checked against the plan when it comes from the
    /// announced table (before the plan, kept until it comes; past an open plan's end,
    /// until the revision that covers it). At most [`MAX_TRUTH_INBOX`] wait either way:
    /// past that a message is dropped and counted.
    pub fn on_truth(&mut self, msg: &Msg) {
        let t = match decode::<v1::TruthState>("TruthState", msg.payload) {
            Ok(t) => t,
            Err(e) => {
                // Counted without a log line each: a flood must not flood the log.
                self.stream.malformed_messages += 1;
                self.stream
                    .first_refusal
                    .get_or_insert_with(|| format!("{}: {e}", msg.key));
                return;
            }
        };
        let Some(plan) = self.plan.clone() else {
            if self.early_truth.len() < MAX_TRUTH_INBOX {
                self.early_truth.push((msg.source.map(<[u8]>::to_vec), t));
            } else {
                self.stream.truth_dropped += 1;
            }
            return;
        };
        self.check_truth(&plan, msg.source, t);
    }

    /// Truth messages a driver could not keep (its inbox full for too long): counted.
    pub fn on_truth_dropped(&mut self, n: u64) {
        self.stream.truth_dropped = self.stream.truth_dropped.saturating_add(n);
    }

    /// Messages the transport dropped for size (from no session that can be known):
    /// counted, and the stream judged by what arrived.
    pub fn on_oversized(&mut self, n: u64) {
        self.stream.dropped_for_size = self.stream.dropped_for_size.saturating_add(n);
    }

    fn check_truth(&mut self, plan: &Plan, from: Option<&[u8]>, t: v1::TruthState) {
        if self.check_sources {
            let announced = self.is_source(Role::Table, from);
            let i = self.count_session(Role::Table, from, announced);
            if !announced {
                self.sessions[i].refused += 1;
                self.stream.foreign_messages += 1;
                return;
            }
        }
        if self.held_truth.len() >= MAX_TRUTH_INBOX {
            self.stream.truth_dropped += 1;
            return;
        }
        self.truth_check
            .check(plan, self.open, t, &mut self.held_truth);
    }

    /// A message on the plan key while no plan is known: takes it when it is a valid
    /// plan from the announced table; returns whether it did.
    pub fn on_first_plan(&mut self, msg: &Msg) -> bool {
        if !self.announced_source(Role::Table, msg) || !self.plan_may_be_expected(msg) {
            return false;
        }
        match decode_plan_bytes(msg.payload) {
            Ok((m, p)) if self.expected_plan(msg.key, &m) => {
                self.adopt_plan(m, p);
                true
            }
            Ok(_) => false,
            Err(e) => {
                self.malformed(msg.key, &e);
                false
            }
        }
    }

    /// Takes `m` (decoded and validated as `p`, [`decode_plan_bytes`]) as the first
    /// plan: from the plan key ([`Pipeline::on_first_plan`]), or from where a
    /// restarted publisher's consumers stand. Later messages on the plan key are
    /// judged against it.
    pub fn adopt_plan(&mut self, m: v1::TablePlan, p: Plan) {
        (self.revision, self.open, self.tail_s) = (m.revision, m.open, m.tail_s);
        self.stream.plan_hash = Some(plan_hash(&m));
        self.plan = Some(Arc::new(p));
        self.latest = Some(m.clone());
        self.first = Some(m);
        let plan = self.plan().clone();
        for (from, t) in std::mem::take(&mut self.early_truth) {
            self.check_truth(&plan, from.as_deref(), t);
        }
    }

    /// The plan (once the first one is taken).
    pub fn plan(&self) -> &Arc<Plan> {
        self.plan.as_ref().expect("the first plan comes first")
    }

    /// The IMU stayed silent past the consumer's timeout while its stream was
    /// expected (the consumer's stopping rule decides that; the count is here).
    pub fn on_silence(&mut self) {
        self.stream.imu_silent = true;
    }

    /// A message on one of the run's keys that the consumer could not use (one of its
    /// own, e.g. an algorithm's end-of-run that does not decode): counted, the first
    /// reason kept.
    pub fn count_malformed(&mut self, key: &str, e: &dyn std::fmt::Display) {
        self.judging = None;
        self.malformed(key, e);
    }

    fn malformed(&mut self, key: &str, e: &dyn std::fmt::Display) {
        self.blame();
        self.stream.malformed_messages += 1;
        tracing::warn!("{}: dropped a message on {key}: {e}", self.program);
        self.stream
            .first_refusal
            .get_or_insert_with(|| format!("{key}: {e}"));
    }

    /// A message of the run that does not fit it: counted and dropped, the first
    /// reason kept for the report.
    fn refuse(&mut self, why: String) {
        self.blame();
        self.stream.refused_messages += 1;
        tracing::warn!("{}: refused a message: {why}", self.program);
        self.stream.first_refusal.get_or_insert(why);
    }

    /// A message on the batch key: the batches it releases in order (none, or this one;
    /// one measuring a revision of an open plan not yet here is held back). Malformed
    /// and foreign messages, batches whose IMU header changed, that do not follow the
    /// last one or reach past the plan, repeated and out-of-order ones are counted and
    /// dropped, never caught up to. `now`: when it arrived.
    pub fn on_batch(&mut self, msg: &Msg, now: Duration) -> Option<ImuBatch> {
        if !self.announced_source(Role::Imu, msg) {
            return None;
        }
        self.last_batch = now;
        let batch = match decode::<v1::ImuBatch>("ImuBatch", msg.payload)
            .and_then(|m| ImuBatch::try_from(&m))
        {
            Ok(b) => b,
            Err(e) => {
                self.malformed(msg.key, &e);
                return None;
            }
        };
        let rev = batch.header.plan_revision;
        if rev > self.revision && !self.open {
            self.refuse(format!(
                "batch {} measures plan revision {rev}, but the plan (revision {}) is closed",
                batch.header.seq, self.revision
            ));
            return None;
        }
        if rev > self.revision || !self.held_batches.is_empty() {
            let n = batch.samples.len();
            if self.held_batches.len() >= MAX_HELD_BATCHES
                || self.held_samples + n > MAX_HELD_SAMPLES
            {
                // Their plan revision never came: they cannot be navigated.
                self.refuse(format!(
                    "batch {} waits for plan revision {rev}, but {} batches ({} samples) \
                     already wait (at most {MAX_HELD_BATCHES} and {MAX_HELD_SAMPLES})",
                    batch.header.seq,
                    self.held_batches.len(),
                    self.held_samples
                ));
                return None;
            }
            self.held_samples += n;
            self.held_batches.push_back(batch);
            return None;
        }
        self.account(batch)
    }

    /// Counts a batch that measures a known plan revision; `None` when it is refused.
    /// The rules (docs/protocol.md, "What a consumer accepts"): the IMU header is the
    /// first batch's; a batch with the next sequence number starts at the next sample;
    /// after `k` lost batches it starts later, by at least `k` and at most `k` batches
    /// of the largest size and [`MAX_GAP_SAMPLES`]; no sample lies past the last one
    /// the plan can have.
    fn account(&mut self, batch: ImuBatch) -> Option<ImuBatch> {
        let h = batch.header;
        let n = batch.samples.len() as u64;
        if let Some(h0) = self.header0
            && (h.rate_hz, h.form, h.delays) != (h0.rate_hz, h0.form, h0.delays)
        {
            self.refuse(format!("batch {}: the IMU header changed mid-run", h.seq));
            return None;
        }
        if h.seq < self.expected_seq {
            self.blame();
            self.stream.out_of_order_batches += 1;
            self.samples_out_of_order += n;
            return None;
        }
        let Some(next_seq) = h.seq.checked_add(1) else {
            self.refuse(format!("batch seq {}: at its maximum", h.seq));
            return None;
        };
        let skipped = h.seq - self.expected_seq;
        let (lo, hi) = match skipped {
            0 => (self.next_index, self.next_index),
            k => (
                self.next_index.saturating_add(k),
                self.next_index.saturating_add(
                    k.saturating_mul(u64::from(MAX_BATCH_SAMPLES))
                        .min(MAX_GAP_SAMPLES),
                ),
            ),
        };
        let last = h.first_index.checked_add(n.saturating_sub(1));
        let max = self.max_index(h.rate_hz);
        if n == 0 || !(lo..=hi).contains(&h.first_index) || last.is_none_or(|l| l > max) {
            self.refuse(format!(
                "batch {} holds samples {}..={}: expected a start in {lo}..={hi} \
                 ({skipped} batches skipped) and no sample past {max}",
                h.seq,
                h.first_index,
                last.map_or("overflow".to_string(), |l| l.to_string()),
            ));
            return None;
        }
        let last = last.expect("checked");
        self.header0.get_or_insert(h);
        self.stream.lost_batches += skipped;
        self.expected_seq = next_seq;
        self.next_index = last + 1;
        self.stream.batches += 1;
        self.samples_received += n;
        self.newest_index = self.newest_index.max(last);
        // Least-squares slope of samples received against wall-clock arrival.
        self.arrivals
            .push(self.last_batch.as_secs_f64(), self.samples_received as f64);
        self.stream.received_rate_hz = self.arrivals.slope();
        Some(batch)
    }

    /// The last sample index a batch may carry: the closed plan's end and tail, or for
    /// an open plan the longest plan and tail there can be.
    pub fn max_index(&self, rate_hz: u32) -> u64 {
        let clock = sins_core::clock::SampleClock::new(rate_hz);
        match (&self.plan, self.open) {
            (Some(p), false) => clock.last_index_at(p.duration_s() + self.tail_s),
            _ => clock.last_index_at(sinsbench_motion::plan::MAX_PLAN_DURATION_S + MAX_TAIL_S),
        }
    }

    /// Where the streams stand for this consumer, as a restarted publisher reads it
    /// (`ack/{process}`): the next batch and sample, the truth received, the latest
    /// plan revision.
    pub fn position(&self, process: &str) -> v1::StreamPosition {
        v1::StreamPosition {
            plan: self.latest.clone(),
            ..self.flow_position(process)
        }
    }

    /// Where the streams stand, without the plan (a flow report).
    pub fn flow_position(&self, process: &str) -> v1::StreamPosition {
        v1::StreamPosition {
            process: process.into(),
            next_seq: self.expected_seq,
            next_index: self.next_index,
            truth_received: self.truth_check.messages + self.held_truth.len() as u64,
            plan: None,
        }
    }

    /// The batches and samples held back for a plan revision.
    pub fn held(&self) -> (usize, usize) {
        (self.held_batches.len(), self.held_samples)
    }

    /// Where the stream stands: the next batch and sample expected (what a restarted
    /// IMU resumes from).
    pub fn next_expected(&self) -> (u64, u64) {
        (self.expected_seq, self.next_index)
    }

    /// A message on the plan key after the first: a later revision of an open plan
    /// extends it (`extend` lets the navigator refuse a change of motion it has already
    /// read) and releases the batches held for it, in order; anything else is counted
    /// as malformed (or foreign).
    pub fn on_plan(
        &mut self,
        msg: &Msg,
        extend: impl FnOnce(&Arc<Plan>) -> Result<(), String>,
    ) -> Vec<ImuBatch> {
        if !self.announced_source(Role::Table, msg) || !self.plan_may_be_expected(msg) {
            return Vec::new();
        }
        let (revision, open) = (self.revision, self.open);
        let expected = self.expected.clone();
        let next = decode_plan_bytes(msg.payload)
            .map_err(|e| e.to_string())
            .and_then(|(m, p)| {
                later_revision(revision, open, &m)?;
                if let Some(e) = &expected {
                    e.check(&m)?;
                }
                let p = Arc::new(p);
                extend(&p)?;
                Ok((m, p))
            });
        match next {
            Ok((m, p)) => {
                self.plan = Some(p);
                (self.revision, self.open, self.tail_s) = (m.revision, m.open, m.tail_s);
                self.stream.plan_hash = Some(plan_hash(&m));
                self.latest = Some(m);
                let mut released = Vec::new();
                while self
                    .held_batches
                    .front()
                    .is_some_and(|b| b.header.plan_revision <= self.revision)
                {
                    let b = self.held_batches.pop_front().expect("checked");
                    self.held_samples -= b.samples.len();
                    // A held batch is the announced IMU's, not the plan's.
                    self.judging = Some(Role::Imu);
                    released.extend(self.account(b));
                }
                let plan = self.plan().clone();
                for t in std::mem::take(&mut self.held_truth) {
                    self.truth_check
                        .check(&plan, self.open, t, &mut self.held_truth);
                }
                released
            }
            Err(e) => {
                self.malformed(msg.key, &e);
                Vec::new()
            }
        }
    }

    /// A message on the IMU's end-of-run key.
    pub fn on_imu_end(&mut self, msg: &Msg) {
        if !self.announced_source(Role::Imu, msg) {
            return;
        }
        match decode::<v1::EndOfRun>("EndOfRun", msg.payload) {
            Ok(e) => {
                self.stream.imu_end_of_run = true;
                self.imu_end = Some(e);
            }
            Err(e) => self.malformed(msg.key, &e),
        }
    }

    /// A message on the table's end-of-run key; returns whether it is the table's.
    pub fn on_table_end(&mut self, msg: &Msg) -> bool {
        if !self.announced_source(Role::Table, msg) {
            return false;
        }
        match decode::<v1::EndOfRun>("EndOfRun", msg.payload) {
            Ok(_) => {
                self.stream.table_end_of_run = true;
                true
            }
            Err(e) => {
                self.malformed(msg.key, &e);
                false
            }
        }
    }

    /// The IMU's end-of-run is here and every batch it announced has been taken.
    pub fn imu_done(&self) -> bool {
        self.held_batches.is_empty()
            && self
                .imu_end
                .as_ref()
                .is_some_and(|e| self.expected_seq > e.last_seq || e.batches == 0)
    }

    /// The IMU went away (before its end-of-run it is a loss).
    pub fn on_imu_gone(&mut self) {
        if self.imu_end.is_none() {
            self.stream.imu_gone = true;
        }
    }

    /// A liveliness token of the run appeared (`put`) or went away. A stream
    /// publisher's token (`alive/{process}/{zid}`) makes its session the role's source
    /// when the role has none, or when the previous one is gone (a restarted process,
    /// counted); a second session announcing a role already held is refused and
    /// ignored. The source's token going away is the process's loss (before its
    /// end-of-run); returns the role whose source changed (came, went or came back).
    pub fn on_alive(&mut self, key: &str, put: bool) -> Option<Role> {
        self.judging = None;
        let (process, Some(zid)) = self.keys.alive_of(key)? else {
            return None;
        };
        let role = Role::of(process)?;
        let i = role as usize;
        match (put, self.sources[i].as_mut()) {
            (true, None) => {
                self.sources[i] = Some(Source {
                    zid: zid.to_string(),
                    gone: false,
                });
                self.note_session(role, zid);
            }
            (true, Some(src)) if src.gone && src.zid == zid => {
                // The same session again: its link to us broke and came back (a stall
                // of either side past Zenoh's lease), not a restart.
                let note = format!(
                    "{process} (session {zid}) was unreachable, then reachable again; the \
                     stream went on from batch {}, sample {}",
                    self.expected_seq, self.next_index
                );
                tracing::warn!("{}: {note}", self.program);
                src.gone = false;
                match role {
                    Role::Imu => self.stream.imu_gone = false,
                    Role::Table => self.stream.table_gone = false,
                }
                self.stream.interruptions.push(note);
            }
            (true, Some(src)) if src.gone => {
                let note = format!(
                    "{process} came back as session {zid} (was {}); the stream went on from \
                     batch {}, sample {}",
                    src.zid, self.expected_seq, self.next_index
                );
                tracing::warn!("{}: {note}", self.program);
                *src = Source {
                    zid: zid.to_string(),
                    gone: false,
                };
                self.note_session(role, zid);
                match role {
                    Role::Imu => {
                        self.stream.imu_restarts += 1;
                        self.stream.imu_gone = false;
                    }
                    Role::Table => {
                        self.stream.table_restarts += 1;
                        self.stream.table_gone = false;
                    }
                }
                self.stream.interruptions.push(note);
            }
            (true, Some(src)) => {
                if src.zid != zid {
                    let why = format!(
                        "session {zid} announced itself as {process}, which session {} is",
                        src.zid
                    );
                    self.refuse(why);
                }
                return None;
            }
            (false, Some(src)) if src.zid == zid && !src.gone => {
                src.gone = true;
                let note = format!("{process} (session {zid}) went away");
                match role {
                    Role::Imu => {
                        if self.imu_end.is_some() {
                            return Some(role);
                        }
                        self.on_imu_gone();
                    }
                    Role::Table => {
                        if self.stream.table_end_of_run {
                            return Some(role);
                        }
                        self.stream.table_gone = true;
                    }
                }
                self.stream.interruptions.push(note);
            }
            _ => return None,
        }
        Some(role)
    }

    /// The role's session, for the report (the latest, after a restart).
    fn note_session(&mut self, role: Role, zid: &str) {
        let s = Some(zid.to_string());
        match role {
            Role::Imu => self.stream.imu_session = s,
            Role::Table => self.stream.table_session = s,
        }
    }

    /// Whether the role's announced session is up.
    pub fn source_up(&self, role: Role) -> bool {
        self.sources[role as usize]
            .as_ref()
            .is_some_and(|s| !s.gone)
    }

    fn is_source(&self, role: Role, source: Option<&[u8]>) -> bool {
        match (&self.sources[role as usize], source) {
            (Some(src), Some(a)) => a == src.zid.as_bytes(),
            _ => false,
        }
    }

    /// Whether `msg` comes from the role's announced session; a message that does not
    /// is counted as foreign (and the first one named in the report).
    fn announced_source(&mut self, role: Role, msg: &Msg) -> bool {
        if !self.check_sources {
            return true;
        }
        let announced = self.is_source(role, msg.source);
        let i = self.count_session(role, msg.source, announced);
        if announced {
            self.judging = Some(role);
            return true;
        }
        self.judging = None;
        self.sessions[i].refused += 1;
        self.stream.foreign_messages += 1;
        if self.stream.first_foreign.is_none() {
            let from = msg
                .source
                .map(|a| String::from_utf8_lossy(a).into_owned())
                .unwrap_or_else(|| "no source id".into());
            let why = match &self.sources[role as usize] {
                Some(src) => format!(
                    "a message on {} from {from}, not from {} (session {})",
                    msg.key,
                    role.process(),
                    src.zid
                ),
                None => format!(
                    "a message on {} from {from} before {} announced itself",
                    msg.key,
                    role.process()
                ),
            };
            tracing::warn!("{}: ignored {why}", self.program);
            self.stream.first_foreign = Some(why);
        }
        false
    }

    /// One more message on `role`'s keys from `source`, per session (at most
    /// [`MAX_SESSIONS`] named, the rest counted together); the index of its entry.
    fn count_session(&mut self, role: Role, source: Option<&[u8]>, announced: bool) -> usize {
        let id = source.unwrap_or(b"");
        if let Some(i) = self.session_entry(role, id) {
            let s = &mut self.sessions[i];
            s.messages += 1;
            s.announced |= announced;
            return i;
        }
        let session = if self.sessions.len() < MAX_SESSIONS {
            String::from_utf8_lossy(id).into_owned()
        } else {
            OTHER_SESSIONS.to_string()
        };
        match self.session_entry(role, session.as_bytes()) {
            Some(i) => {
                self.sessions[i].messages += 1;
                i
            }
            None => {
                self.sessions.push(SessionSeen {
                    session,
                    role: role.process().to_string(),
                    announced,
                    messages: 1,
                    refused: 0,
                });
                self.sessions.len() - 1
            }
        }
    }

    fn session_entry(&self, role: Role, id: &[u8]) -> Option<usize> {
        self.sessions
            .iter()
            .position(|s| s.role == role.process() && s.session.as_bytes() == id)
    }

    /// The message being judged is not taken: counted against the announced session
    /// that sent it (once; nothing when no role's message is being judged).
    fn blame(&mut self) {
        let Some(role) = self.judging.take() else {
            return;
        };
        let Some(zid) = self.sources[role as usize].as_ref().map(|s| s.zid.clone()) else {
            return;
        };
        let entry = self
            .session_entry(role, zid.as_bytes())
            .or_else(|| self.session_entry(role, OTHER_SESSIONS.as_bytes()));
        if let Some(i) = entry {
            self.sessions[i].refused += 1;
        }
    }

    /// How long the IMU's batch stream has been quiet at `now` (since the consumer
    /// started, when it never spoke).
    pub fn quiet(&self, now: Duration) -> Duration {
        now.saturating_sub(self.last_batch)
    }

    /// The end-of-run accounting, once the loop is over (and, for a subscribed
    /// consumer, after the bounded wait for the table's end-of-run): the truth the
    /// table sent at plan times 0, 1/rate, ... through the plan's end and tail that
    /// never came (`count_truth`: the run was not cut short), batches the IMU announced
    /// that never came, and the last sample the run needed.
    pub fn close(&mut self, count_truth: bool) -> Closing {
        self.judging = None;
        self.stream.sessions = self.sessions.clone();
        self.stream.held_batches = self.held_batches.len() as u64;
        // Truth that came with no plan after it matches no plan.
        self.stream.truth_mismatches += self.early_truth.len() as u64;
        self.early_truth.clear();
        // Batches whose plan never came are not silently forgotten.
        let key = self.keys.imu_batch();
        for _ in std::mem::take(&mut self.early) {
            self.malformed(&key, &"an IMU batch, and no plan came");
        }
        self.early_bytes = 0;
        let Some(plan) = self.plan.clone() else {
            // No plan ever came (a passive consumer of a run that never started).
            return Closing {
                last_index: 0,
                imu_cut_short: None,
            };
        };
        let truth_rate_hz = self.first.as_ref().map_or(0.0, |m| m.truth_rate_hz);
        if count_truth && truth_rate_hz > 0.0 {
            let expected =
                ((plan.duration_s() + self.tail_s) * truth_rate_hz + 1e-9).floor() as u64 + 1;
            self.stream.truth_lost =
                expected.saturating_sub(self.truth_check.messages + self.held_truth.len() as u64);
            if self.stream.truth_lost > 0 {
                self.stream.truth_received_span = Some(
                    self.truth_check
                        .describe_span(plan.duration_s() + self.tail_s, truth_rate_hz),
                );
            }
        }
        self.stream.truth_messages = self.truth_check.messages;
        self.stream.truth_mismatches = self.truth_check.mismatches;
        self.stream.truth_max_angle_dev_rad = self.truth_check.max_angle_dev_rad;
        // Truth held back for a revision that never came matches no announced plan.
        self.stream.truth_mismatches += self.held_truth.len() as u64;
        let planned_last = self.header0.map_or(0, |h| {
            sins_core::clock::SampleClock::new(h.rate_hz)
                .last_index_at(plan.duration_s() + self.tail_s)
        });
        // Every sample the plan (and its tail) has and that never came is lost, also
        // when the IMU says it ended early (an interrupted IMU's end-of-run is honest
        // about what it sent, not about what the run needed).
        let mut last_index = planned_last;
        if let Some(e) = &self.imu_end {
            self.stream.lost_batches += e
                .last_seq
                .saturating_add(1)
                .saturating_sub(self.expected_seq);
            // Never past what the plan allows (a bounded count, whatever it says).
            let max = self
                .header0
                .map_or(planned_last, |h| self.max_index(h.rate_hz));
            last_index = last_index.max(e.last_sample_index.min(max));
        }
        let imu_session = self.stream.imu_session.as_deref().unwrap_or("unknown");
        Closing {
            last_index,
            imu_cut_short: self
                .imu_end
                .as_ref()
                .filter(|e| e.reason != "plan complete")
                .map(|e| {
                    format!(
                        "session {imu_session}'s end-of-run says {}",
                        quoted(&e.reason)
                    )
                }),
        }
    }
}

/// Text a peer sent, as data in our words: at most 120 characters, quoted and escaped
/// (a reason is never taken as ours).
pub fn quoted(text: &str) -> String {
    const MAX_CHARS: usize = 120;
    let cut: String = text.chars().take(MAX_CHARS).collect();
    let more = if text.chars().nth(MAX_CHARS).is_some() {
        "…"
    } else {
        ""
    };
    format!("{cut:?}{more}")
}

/// Whether `m` may follow revision `revision` of a plan (`open` or closed): only a later
/// revision of an open plan may; anything else on the plan key is foreign.
pub fn later_revision(revision: u32, open: bool, m: &v1::TablePlan) -> Result<(), String> {
    if open && m.revision > revision {
        Ok(())
    } else {
        Err(format!(
            "revision {} after revision {revision} ({})",
            m.revision,
            if open { "open" } else { "closed" }
        ))
    }
}

/// A message on the plan key decoded and validated into a [`Plan`] (the table's limits
/// and the plan bounds re-checked, the tail and the truth rate within theirs), with the
/// message itself (revision, pacing, truth rate, tail).
pub fn decode_plan_bytes(bytes: &[u8]) -> Result<(v1::TablePlan, Plan), WireError> {
    let m = decode::<v1::TablePlan>("TablePlan", bytes)?;
    if !(0.0..=MAX_TAIL_S).contains(&m.tail_s) {
        return Err(bad(
            "TablePlan",
            "tail_s",
            format!("must be in [0, {MAX_TAIL_S}] s, got {}", m.tail_s),
        ));
    }
    if !(0.0..=MAX_TRUTH_RATE_HZ).contains(&m.truth_rate_hz) {
        return Err(bad(
            "TablePlan",
            "truth_rate_hz",
            format!(
                "must be in [0, {MAX_TRUTH_RATE_HZ}] Hz, got {}",
                m.truth_rate_hz
            ),
        ));
    }
    let p = Plan::try_from(&m)?;
    Ok((m, p))
}

#[cfg(test)]
mod tests {
    use super::*;
    use prost::Message;
    use sinsbench_imu::generator::Imu;
    use sinsbench_imu::wire::batch_to_wire;
    use sinsbench_imu::{ImuParams, OutputForm};
    use sinsbench_motion::config::BenchConfig;
    use sinsbench_motion::wire::plan_to_wire;

    const IMU: &[u8] = b"aa";
    const TABLE: &[u8] = b"bb";

    #[test]
    fn truth_before_the_plan_is_checked_once_it_comes_and_a_flood_is_bounded() {
        // Messages of two publishers are not ordered: truth can come before the plan.
        let f = fixture();
        let mut p = Pipeline::new(&f.keys, "test", true);
        p.on_alive(&f.keys.alive_source(keys::TABLE, "bb"), true);
        let plan = BenchConfig::from_toml(TWO_S_HOLD)
            .and_then(|c| c.to_plan())
            .unwrap();
        let truth = |k: u32| {
            let t = plan.truth(f64::from(k) * 0.5);
            sinsbench_motion::wire::truth_to_wire(&plan, &t).encode_to_vec()
        };
        let key = f.keys.truth();
        for k in 0..5 {
            p.on_truth(&Msg {
                key: &key,
                payload: &truth(k),
                source: Some(TABLE),
            });
        }
        // Foreign and malformed truth changes nothing but its counts.
        p.on_truth(&Msg {
            key: &key,
            payload: &truth(1),
            source: Some(b"cc"),
        });
        p.on_truth(&Msg {
            key: &key,
            payload: b"\xff\xff",
            source: Some(TABLE),
        });
        assert_eq!(p.stream.malformed_messages, 1);
        assert!(p.on_first_plan(&Msg {
            key: &f.keys.plan(),
            payload: &f.plan_msg,
            source: Some(TABLE),
        }));
        assert_eq!(p.stream.foreign_messages, 1);
        let c = p.close(true);
        assert_eq!(c.last_index, 0, "no IMU header: no sample needed");
        // Truth at 0, 0.5, ..., 2 s at 2 Hz: all five came, all agree with the plan.
        assert_eq!(p.stream.truth_messages, 5);
        assert_eq!(p.stream.truth_lost, 0);
        assert_eq!(p.stream.truth_mismatches, 0);

        // Before any plan at most MAX_TRUTH_INBOX wait; the rest is counted dropped.
        let mut p = Pipeline::new(&f.keys, "test", true);
        let m = truth(0);
        for _ in 0..MAX_TRUTH_INBOX + 10 {
            p.on_truth(&Msg {
                key: &key,
                payload: &m,
                source: Some(TABLE),
            });
        }
        p.on_truth_dropped(5);
        assert_eq!(p.stream.truth_dropped, 15);
    }

    #[test]
    fn quiet_is_measured_on_the_time_given_from_the_imus_own_batches() {
        let mut f = fixture();
        let s = Duration::from_secs;
        assert_eq!(f.p.quiet(s(3)), s(3), "never spoke: quiet since the start");
        let b0 = f.batches[0].clone();
        let key = f.keys.imu_batch();
        assert!(
            f.p.on_batch(
                &Msg {
                    key: &key,
                    payload: &b0.encode_to_vec(),
                    source: Some(IMU),
                },
                s(10),
            )
            .is_some()
        );
        assert_eq!(f.p.quiet(s(12)), s(2));
        // A foreign message on the key does not make the IMU sound alive.
        f.p.on_batch(
            &Msg {
                key: &key,
                payload: &f.batches[1].encode_to_vec(),
                source: Some(b"cc"),
            },
            s(20),
        );
        assert_eq!(f.p.quiet(s(21)), s(11));
        // Time going backwards (a driver's bug) saturates at zero.
        assert_eq!(f.p.quiet(s(1)), Duration::ZERO);
    }

    struct Fixture {
        p: Pipeline,
        keys: Keys,
        batches: Vec<v1::ImuBatch>,
        plan_msg: Vec<u8>,
    }

    /// A pipeline that took a 2 s plan from the announced table, and the real batches
    /// of its IMU (100 Hz, 10 samples each).
    const TWO_S_HOLD: &str = r#"
        [site]
        latitude_deg = 45.0
        longitude_deg = 0.0
        [table]
        [[table.axis]]
        direction_enu = [0.0, 1.0, 0.0]
        [[plan.segment]]
        kind = "hold"
        duration_s = 2.0
    "#;

    fn fixture() -> Fixture {
        let plan = Arc::new(
            BenchConfig::from_toml(TWO_S_HOLD)
                .and_then(|c| c.to_plan())
                .unwrap(),
        );
        let keys = Keys::new("t", "r").unwrap();
        let mut p = Pipeline::new(&keys, "test", true);
        p.on_alive(&keys.alive_source(keys::TABLE, "bb"), true);
        p.on_alive(&keys.alive_source(keys::IMU, "aa"), true);
        let mut wire = plan_to_wire(&plan);
        wire.truth_rate_hz = 2.0;
        let msg = wire.encode_to_vec();
        assert!(p.on_first_plan(&Msg {
            key: &keys.plan(),
            payload: &msg,
            source: Some(TABLE),
        }));
        let params = ImuParams::ideal(100, OutputForm::Increments);
        let mut imu = Imu::new(plan, params.clone());
        let batches = (0..20)
            .map(|seq| {
                let s: Vec<_> = (0..10).map(|_| imu.next_sample()).collect();
                let h = BatchHeader {
                    seq,
                    first_index: s[0].index,
                    rate_hz: 100,
                    form: params.form,
                    delays: params.delays,
                    plan_revision: 0,
                };
                batch_to_wire(&h, &s)
            })
            .collect();
        Fixture {
            p,
            keys,
            batches,
            plan_msg: msg,
        }
    }

    impl Fixture {
        fn send(&mut self, m: &v1::ImuBatch, source: Option<&[u8]>) -> bool {
            let key = self.keys.imu_batch();
            self.p
                .on_batch(
                    &Msg {
                        key: &key,
                        payload: &m.encode_to_vec(),
                        source,
                    },
                    Duration::ZERO,
                )
                .is_some()
        }
    }

    #[test]
    fn a_passive_consumer_keeps_the_batches_that_come_before_the_plan() {
        // A recorder sees the IMU's first batches before the table's plan (messages of
        // two publishers are not ordered): they are checked once the plan comes, and
        // nothing is lost.
        let f = fixture();
        let mut p = Pipeline::new(&f.keys, "recorder", false);
        let batch = |p: &mut Pipeline, b: &v1::ImuBatch| {
            p.on_message(
                &Msg {
                    key: &f.keys.imu_batch(),
                    payload: &b.encode_to_vec(),
                    source: None,
                },
                Duration::ZERO,
            )
        };
        for b in &f.batches[..5] {
            batch(&mut p, b);
        }
        assert_eq!(p.samples_received, 0);
        p.on_message(
            &Msg {
                key: &f.keys.plan(),
                payload: &f.plan_msg,
                source: None,
            },
            Duration::ZERO,
        );
        for b in &f.batches[5..] {
            batch(&mut p, b);
        }
        assert_eq!(p.samples_received, 200);
        assert_eq!(p.stream.lost_batches, 0);
        assert_eq!(p.stream.malformed_messages, 0);
    }

    #[test]
    fn batches_whose_plan_never_comes_are_counted_not_forgotten() {
        let f = fixture();
        let mut p = Pipeline::new(&f.keys, "recorder", false);
        for b in &f.batches[..3] {
            p.on_message(
                &Msg {
                    key: &f.keys.imu_batch(),
                    payload: &b.encode_to_vec(),
                    source: None,
                },
                Duration::ZERO,
            );
        }
        p.close(false);
        assert_eq!(p.stream.malformed_messages, 3);
        assert!(
            p.stream
                .first_refusal
                .as_deref()
                .is_some_and(|r| r.contains("no plan came")),
            "{:?}",
            p.stream.first_refusal
        );
    }

    #[test]
    fn the_real_stream_is_taken_whole_and_in_order() {
        let mut f = fixture();
        for b in f.batches.clone() {
            assert!(f.send(&b, Some(IMU)));
        }
        assert_eq!(f.p.next_expected(), (20, 201));
        assert_eq!(f.p.samples_received, 200);
        assert_eq!(f.p.stream.lost_batches, 0);
        // A repeat is out of order, not navigated again.
        assert!(!f.send(&f.batches[3].clone(), Some(IMU)));
        assert_eq!(f.p.stream.out_of_order_batches, 1);
    }

    #[test]
    fn batches_that_do_not_follow_are_refused_and_change_nothing() {
        let mut f = fixture();
        assert!(f.send(&f.batches[0].clone(), Some(IMU)));
        let next = f.batches[1].clone();
        for (what, edit) in [
            (
                "index jump",
                Box::new(|m: &mut v1::ImuBatch| m.first_index += 1_000_000_000_000)
                    as Box<dyn Fn(&mut v1::ImuBatch)>,
            ),
            (
                "index near 2^64",
                Box::new(|m: &mut v1::ImuBatch| m.first_index = u64::MAX - 5),
            ),
            (
                "seq u64::MAX",
                Box::new(|m: &mut v1::ImuBatch| m.seq = u64::MAX),
            ),
            (
                "seq + 1000, same index",
                Box::new(|m: &mut v1::ImuBatch| m.seq += 1000),
            ),
            (
                "past the plan",
                Box::new(|m: &mut v1::ImuBatch| {
                    m.seq += 1;
                    m.first_index = 195;
                }),
            ),
            (
                "future revision of a closed plan",
                Box::new(|m: &mut v1::ImuBatch| m.plan_revision = 1),
            ),
        ] {
            let mut m = next.clone();
            edit(&mut m);
            assert!(!f.send(&m, Some(IMU)), "{what} accepted");
            assert_eq!(f.p.next_expected(), (1, 11), "{what} moved the stream");
        }
        // The index overflow is already malformed at decoding; the others are refused.
        assert_eq!(f.p.stream.malformed_messages, 1);
        assert_eq!(f.p.stream.refused_messages, 5);
        assert_eq!(f.p.stream.lost_batches, 0);
        // The real next batch still follows.
        assert!(f.send(&next, Some(IMU)));
        // A real gap (two batches lost) is accepted and counted.
        assert!(f.send(&f.batches[4].clone(), Some(IMU)));
        assert_eq!(f.p.stream.lost_batches, 2);
    }

    #[test]
    fn only_the_announced_imu_feeds_the_stream() {
        let mut f = fixture();
        let b0 = f.batches[0].clone();
        assert!(!f.send(&b0, None));
        assert!(!f.send(&b0, Some(b"cc")));
        assert!(!f.send(&b0, Some(TABLE)));
        assert_eq!(f.p.stream.foreign_messages, 3);
        assert!(
            f.p.stream
                .first_foreign
                .as_deref()
                .unwrap()
                .contains("no source id")
        );
        // A second session announcing the role is refused; the first stays the IMU.
        f.p.on_alive(&f.keys.alive_source(keys::IMU, "cc"), true);
        assert_eq!(f.p.stream.refused_messages, 1);
        assert!(!f.send(&b0, Some(b"cc")));
        assert!(f.send(&b0, Some(IMU)));
    }

    #[test]
    fn a_vanished_imu_that_comes_back_goes_on_where_the_stream_stands() {
        let mut f = fixture();
        let all = f.batches.clone();
        for b in &all[..5] {
            assert!(f.send(b, Some(IMU)));
        }
        f.p.on_alive(&f.keys.alive_source(keys::IMU, "aa"), false);
        assert!(f.p.stream.imu_gone);
        // What the old session sent before it went is still its stream (in flight).
        assert!(f.send(&f.batches[5].clone(), Some(IMU)));
        f.p.on_alive(&f.keys.alive_source(keys::IMU, "dd"), true);
        assert!(!f.p.stream.imu_gone);
        assert_eq!(f.p.stream.imu_restarts, 1);
        let pos = f.p.position("nav-client");
        assert_eq!((pos.next_seq, pos.next_index), (6, 61));
        assert!(pos.plan.is_some());
        // Now only the new session is the IMU.
        assert!(!f.send(&f.batches[6].clone(), Some(IMU)));
        for b in &all[6..] {
            assert!(f.send(b, Some(b"dd")));
        }
        assert_eq!(f.p.samples_received, 200);
        assert_eq!(f.p.stream.interruptions.len(), 2);
    }

    #[test]
    fn the_same_session_reachable_again_is_no_restart() {
        let mut f = fixture();
        let all = f.batches.clone();
        for b in &all[..5] {
            assert!(f.send(b, Some(IMU)));
        }
        // A stall past Zenoh's lease: the token goes and comes back, same session.
        f.p.on_alive(&f.keys.alive_source(keys::IMU, "aa"), false);
        f.p.on_alive(&f.keys.alive_source(keys::IMU, "aa"), true);
        assert!(!f.p.stream.imu_gone);
        assert_eq!(f.p.stream.imu_restarts, 0);
        let note = f.p.stream.interruptions.last().unwrap();
        assert!(note.contains("reachable again"), "{note}");
        for b in &all[5..] {
            assert!(f.send(b, Some(IMU)));
        }
        assert_eq!(f.p.samples_received, 200);
    }

    #[test]
    fn every_session_heard_is_listed_with_its_role_and_count_and_a_flood_is_bounded() {
        let mut f = fixture();
        let all = f.batches.clone();
        assert!(f.send(&all[0], Some(IMU)));
        assert!(!f.send(&all[1], Some(b"cc")));
        assert!(!f.send(&all[1], Some(b"cc")));
        assert!(!f.send(&all[1], None));
        for i in 0..200u32 {
            assert!(!f.send(&all[1], Some(format!("z{i}").as_bytes())));
        }
        f.p.close(false);
        let s = &f.p.stream.sessions;
        assert_eq!(s.len(), MAX_SESSIONS + 1, "{s:?}");
        let imu = String::from_utf8_lossy(IMU).into_owned();
        assert!(
            s.iter()
                .any(|x| x.session == imu && x.announced && x.messages == 1)
        );
        assert!(
            s.iter()
                .any(|x| x.session == "cc" && !x.announced && x.messages == 2)
        );
        assert!(s.iter().any(|x| x.session.is_empty() && x.messages == 1));
        let other = s.iter().find(|x| x.session == OTHER_SESSIONS).unwrap();
        let named = s.iter().filter(|x| x.session.starts_with('z')).count() as u64;
        assert_eq!(other.messages + named, 200);
        // Every message of a session not announced is refused; the IMU's one was taken.
        assert!(
            s.iter()
                .all(|x| x.refused == if x.announced { 0 } else { x.messages })
        );
    }

    #[test]
    fn each_sessions_refusals_are_counted_against_it() {
        // The announced IMU's repeated and malformed batches count against it, a
        // forger's against the forger, and the table's plan and truth against neither.
        let mut f = fixture();
        let all = f.batches.clone();
        assert!(f.send(&all[0], Some(IMU)));
        assert!(f.send(&all[1], Some(IMU)));
        assert!(!f.send(&all[1], Some(IMU)), "a repeat is out of order");
        let key = f.keys.imu_batch();
        let junk = Msg {
            key: &key,
            payload: &[0xff, 0xff],
            source: Some(IMU),
        };
        assert!(f.p.on_batch(&junk, Duration::ZERO).is_none());
        assert!(!f.send(&all[2], Some(b"cc")));
        assert!(f.send(&all[2], Some(IMU)));
        let truth = f.keys.truth();
        let t = v1::TruthState::default().encode_to_vec();
        for source in [Some(b"dd".as_slice()), Some(TABLE)] {
            f.p.on_truth(&Msg {
                key: &truth,
                payload: &t,
                source,
            });
        }
        f.p.close(false);
        let s = &f.p.stream.sessions;
        let find = |id: &[u8]| {
            s.iter()
                .find(|x| x.session.as_bytes() == id)
                .unwrap_or_else(|| panic!("{s:?}"))
        };
        let imu = find(IMU);
        assert_eq!((imu.messages, imu.refused), (5, 2), "{imu:?}");
        assert_eq!((find(b"cc").messages, find(b"cc").refused), (1, 1));
        let forger = find(b"dd");
        assert_eq!(
            (forger.role.as_str(), forger.messages, forger.refused),
            ("table-sim", 1, 1)
        );
        let table = find(TABLE);
        assert_eq!(table.refused, 0, "{table:?}");
    }
}
