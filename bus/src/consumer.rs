//! The consumer pipeline that every process reading a run shares (nav-client, nav-eval):
//! the subscriptions to the plan, the IMU batches, the truth and the end-of-run keys;
//! plan revisions (command mode) and the batches held back for them; batch and sample
//! accounting by sequence number; the truth monitor; and the end-of-run accounting (the
//! wait for the table's end-of-run, truth lost, the samples the plan needed).
//!
//! A service keeps its own `select!` loop over [`Consumer`]'s receivers and the keys of
//! its own (solutions, liveliness) and calls one small method per event: the pipeline
//! holds no navigation and the service no accounting. What the counts mean for the run
//! is [`sinsbench_nav::report::verdict`], a pure function of them.

use sinsbench_imu::wire::{BatchHeader, ImuBatch};
use sinsbench_motion::Plan;
use sinsbench_nav::errors::LineFit;
use sinsbench_nav::report::StreamStats;
use sinsbench_nav::truth_check::TruthCheck;
use sinsbench_proto::keys::{self, Keys};
use sinsbench_proto::v1;
use sinsbench_proto::wire::{WireError, decode};
use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::watch;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::sample::Sample;

/// Batches held back for a plan revision, at most (then the oldest are dropped and
/// counted as malformed).
pub const MAX_HELD_BATCHES: usize = 4096;

/// Why a consumer could not start.
#[derive(Debug, thiserror::Error)]
pub enum ConsumerError {
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error("no valid plan from table-sim within {0} s")]
    NoPlan(f64),
    #[error("shut down before a plan arrived")]
    Shutdown,
    #[error("no IMU batch within {0} s of the plan")]
    NoImu(f64),
}

/// A Zenoh error, as a [`ConsumerError`].
pub fn z<E: std::fmt::Display>(e: E) -> ConsumerError {
    ConsumerError::Zenoh(e.to_string())
}

type Fifo = Subscriber<FifoChannelHandler<Sample>>;

/// The receivers a service's loop selects on; each message goes to the matching
/// `Consumer::on_*` method.
pub struct Receivers {
    pub plan: Fifo,
    pub batch: Fifo,
    pub imu_eor: Fifo,
}

/// The run's streams as one consumer receives them.
pub struct Consumer {
    program: &'static str,
    keys: Keys,
    /// The table's end-of-run key (`None` for a passive consumer, fed by its owner).
    table_eor_sub: Option<Fifo>,
    _truth_sub: Option<Subscriber<()>>,
    truth_inbox: Arc<Mutex<Vec<v1::TruthState>>>,
    truth_bad: Arc<AtomicU64>,
    /// The counts of the run so far.
    pub stream: StreamStats,
    /// The plan as announced (the first revision until [`Consumer::wait_plan`]).
    pub plan: Option<Arc<Plan>>,
    /// The first revision's message (pacing, wall-clock start, truth rate).
    pub first: Option<v1::TablePlan>,
    pub revision: u32,
    /// The plan is open (command mode): later revisions may extend it.
    pub open: bool,
    pub tail_s: f64,
    held_batches: VecDeque<ImuBatch>,
    held_truth: Vec<v1::TruthState>,
    truth_check: TruthCheck,
    /// The IMU header of the first batch accepted: every later batch must match it.
    pub header0: Option<BatchHeader>,
    expected_seq: u64,
    arrivals: LineFit,
    t_origin: Instant,
    /// Samples in the batches accepted.
    pub samples_received: u64,
    /// Samples in the batches dropped as out of order.
    pub samples_out_of_order: u64,
    /// The newest sample index accepted.
    pub newest_index: u64,
    /// The IMU's end-of-run, once it came.
    pub imu_end: Option<v1::EndOfRun>,
    /// When the last message arrived on the batch key.
    pub last_batch: Instant,
}

/// What the end-of-run accounting found.
#[derive(Clone, Debug, PartialEq)]
pub struct Closing {
    /// The last sample index the run needed: the plan and its tail, or the IMU's own
    /// last sample when it says more.
    pub last_index: u64,
    /// The IMU ended with a reason other than a complete plan.
    pub imu_cut_short: Option<String>,
}

impl Consumer {
    /// Declares the subscriptions of a consumer of the run under `keys`. The truth is
    /// decoded by a callback into an inbox that [`Consumer::on_tick`] empties, so that a
    /// busy consumer never back-pressures the table's transport.
    pub async fn subscribe(
        session: &zenoh::Session,
        keys: &Keys,
        program: &'static str,
    ) -> Result<(Self, Receivers), ConsumerError> {
        let plan_sub = session.declare_subscriber(keys.plan()).await.map_err(z)?;
        let batch_sub = session
            .declare_subscriber(keys.imu_batch())
            .await
            .map_err(z)?;
        let imu_eor_sub = session
            .declare_subscriber(keys.end_of_run(keys::IMU))
            .await
            .map_err(z)?;
        let table_eor_sub = session
            .declare_subscriber(keys.end_of_run(keys::TABLE))
            .await
            .map_err(z)?;
        let truth_inbox: Arc<Mutex<Vec<v1::TruthState>>> = Arc::default();
        let truth_bad = Arc::new(AtomicU64::new(0));
        let (inbox, bad) = (truth_inbox.clone(), truth_bad.clone());
        let truth_sub = session
            .declare_subscriber(keys.truth())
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
        let receivers = Receivers {
            plan: plan_sub,
            batch: batch_sub,
            imu_eor: imu_eor_sub,
        };
        let mut c = Self::passive(keys, program);
        c.table_eor_sub = Some(table_eor_sub);
        c._truth_sub = Some(truth_sub);
        c.truth_inbox = truth_inbox;
        c.truth_bad = truth_bad;
        Ok((c, receivers))
    }

    /// A consumer without subscriptions of its own: its owner, which receives every key
    /// of the run anyway (the recorder), hands it each message through
    /// [`Consumer::on_message`].
    pub fn passive(keys: &Keys, program: &'static str) -> Self {
        Self {
            program,
            keys: keys.clone(),
            table_eor_sub: None,
            _truth_sub: None,
            truth_inbox: Arc::default(),
            truth_bad: Arc::default(),
            stream: StreamStats::default(),
            plan: None,
            first: None,
            revision: 0,
            open: false,
            tail_s: 0.0,
            held_batches: VecDeque::new(),
            held_truth: Vec::new(),
            truth_check: TruthCheck::default(),
            header0: None,
            expected_seq: 0,
            arrivals: LineFit::default(),
            t_origin: Instant::now(),
            samples_received: 0,
            samples_out_of_order: 0,
            newest_index: 0,
            imu_end: None,
            last_batch: Instant::now(),
        }
    }

    /// Any message of the run, routed by its key (a passive consumer's input): the
    /// plan and its revisions, the batches (accounted; the batch is not kept), the
    /// IMU's and the table's end-of-run, the truth. Other keys are not this pipeline's.
    pub fn on_message(&mut self, sample: &Sample) {
        let key = sample.key_expr().as_str();
        let k = &self.keys;
        if key == k.plan() {
            if self.plan.is_none() {
                match decode_plan(sample) {
                    Ok((m, p)) => self.set_first_plan(m, p),
                    Err(e) => self.malformed(key, &e),
                }
            } else {
                let before = self.plan().clone();
                self.on_plan(sample, |p| {
                    p.first_change_after(&before)
                        .map(|_| ())
                        .ok_or_else(|| "not an extension of the current plan".to_string())
                });
            }
        } else if key == k.imu_batch() {
            if self.plan.is_some() {
                self.on_batch(sample);
            } else {
                // Before any plan: it measures a plan this consumer never saw.
                self.malformed(key, &"an IMU batch before the plan");
            }
        } else if key == k.end_of_run(keys::IMU) {
            self.on_imu_end(sample);
        } else if key == k.end_of_run(keys::TABLE) {
            match decode::<v1::EndOfRun>("EndOfRun", &sample.payload().to_bytes()) {
                Ok(_) => self.stream.table_end_of_run = true,
                Err(e) => self.malformed(key, &e),
            }
        } else if key == k.truth() {
            match decode::<v1::TruthState>("TruthState", &sample.payload().to_bytes()) {
                Ok(t) => self
                    .truth_inbox
                    .lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .push(t),
                Err(_) => {
                    self.truth_bad.fetch_add(1, Ordering::Relaxed);
                }
            }
        }
    }

    fn set_first_plan(&mut self, m: v1::TablePlan, p: Plan) {
        (self.revision, self.open, self.tail_s) = (m.revision, m.open, m.tail_s.max(0.0));
        self.plan = Some(Arc::new(p));
        self.first = Some(m);
    }

    /// The plan (after [`Consumer::wait_plan`]).
    pub fn plan(&self) -> &Arc<Plan> {
        self.plan.as_ref().expect("wait_plan comes first")
    }

    /// Waits (at most `ready_timeout_s`) for the first valid plan; anything else on the
    /// plan key is counted as malformed.
    pub async fn wait_plan(
        &mut self,
        rx: &Receivers,
        ready_timeout_s: f64,
        shutdown: &mut watch::Receiver<bool>,
    ) -> Result<(), ConsumerError> {
        let deadline = tokio::time::Instant::now() + Duration::from_secs_f64(ready_timeout_s);
        loop {
            tokio::select! {
                s = rx.plan.recv_async() => {
                    let Ok(sample) = s else { return Err(ConsumerError::NoPlan(ready_timeout_s)) };
                    match decode_plan(&sample) {
                        Ok((m, p)) => {
                            self.set_first_plan(m, p);
                            return Ok(());
                        }
                        Err(e) => self.malformed(&self.keys.plan(), &e),
                    }
                }
                _ = tokio::time::sleep_until(deadline) => return Err(ConsumerError::NoPlan(ready_timeout_s)),
                _ = shutdown.changed() => return Err(ConsumerError::Shutdown),
            }
        }
    }

    fn malformed(&mut self, key: &str, e: &dyn std::fmt::Display) {
        self.stream.malformed_messages += 1;
        tracing::warn!("{}: dropped a message on {key}: {e}", self.program);
    }

    /// A message on the batch key: the batches it releases in order (none, or this one;
    /// one measuring a revision not yet here is held back). Malformed messages, batches
    /// whose IMU header changed, repeated and out-of-order ones are counted and dropped.
    pub fn on_batch(&mut self, sample: &Sample) -> Option<ImuBatch> {
        self.last_batch = Instant::now();
        let batch = match decode::<v1::ImuBatch>("ImuBatch", &sample.payload().to_bytes())
            .and_then(|m| ImuBatch::try_from(&m))
        {
            Ok(b) => b,
            Err(e) => {
                self.malformed(&self.keys.imu_batch(), &e);
                return None;
            }
        };
        if batch.header.plan_revision > self.revision || !self.held_batches.is_empty() {
            if self.held_batches.len() >= MAX_HELD_BATCHES {
                // Their plan revision never came: they cannot be navigated.
                self.stream.malformed_messages += 1;
                self.held_batches.pop_front();
            }
            self.held_batches.push_back(batch);
            return None;
        }
        self.account(batch)
    }

    /// Counts a batch whose plan revision is known; `None` when it is dropped.
    fn account(&mut self, batch: ImuBatch) -> Option<ImuBatch> {
        let h = batch.header;
        let h0 = *self.header0.get_or_insert(h);
        if (h.rate_hz, h.form, h.delays) != (h0.rate_hz, h0.form, h0.delays) {
            self.malformed(&self.keys.imu_batch(), &"the IMU header changed mid-run");
            return None;
        }
        if h.seq < self.expected_seq {
            self.stream.out_of_order_batches += 1;
            self.samples_out_of_order += batch.samples.len() as u64;
            return None;
        }
        self.stream.lost_batches += h.seq - self.expected_seq;
        self.expected_seq = h.seq + 1;
        self.stream.batches += 1;
        self.samples_received += batch.samples.len() as u64;
        if let Some(last) = batch.samples.last() {
            self.newest_index = self.newest_index.max(last.index);
        }
        // Least-squares slope of samples received against wall-clock arrival.
        self.arrivals.push(
            self.last_batch.duration_since(self.t_origin).as_secs_f64(),
            self.samples_received as f64,
        );
        self.stream.received_rate_hz = self.arrivals.slope();
        Some(batch)
    }

    /// A message on the plan key after the first: a later revision of an open plan
    /// extends it (`extend` lets the navigator refuse a change of motion it has already
    /// read) and releases the batches held for it, in order; anything else is foreign
    /// and counted as malformed.
    pub fn on_plan(
        &mut self,
        sample: &Sample,
        extend: impl FnOnce(&Arc<Plan>) -> Result<(), String>,
    ) -> Vec<ImuBatch> {
        let (revision, open) = (self.revision, self.open);
        let next = decode_plan(sample)
            .map_err(|e| e.to_string())
            .and_then(|(m, p)| {
                later_revision(revision, open, &m)?;
                let p = Arc::new(p);
                extend(&p)?;
                Ok((m, p))
            });
        match next {
            Ok((m, p)) => {
                self.plan = Some(p);
                (self.revision, self.open, self.tail_s) = (m.revision, m.open, m.tail_s.max(0.0));
                let mut released = Vec::new();
                while self
                    .held_batches
                    .front()
                    .is_some_and(|b| b.header.plan_revision <= self.revision)
                {
                    let b = self.held_batches.pop_front().expect("checked");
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
                self.malformed(&self.keys.plan(), &e);
                Vec::new()
            }
        }
    }

    /// A message on the IMU's end-of-run key.
    pub fn on_imu_end(&mut self, sample: &Sample) {
        match decode::<v1::EndOfRun>("EndOfRun", &sample.payload().to_bytes()) {
            Ok(e) => {
                self.stream.imu_end_of_run = true;
                self.imu_end = Some(e);
            }
            Err(e) => self.malformed(&self.keys.end_of_run(keys::IMU), &e),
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

    /// The IMU's liveliness token went away (before its end-of-run it is a loss).
    pub fn on_imu_gone(&mut self) {
        if self.imu_end.is_none() {
            self.stream.imu_gone = true;
        }
    }

    /// Periodic work: the truth received so far is checked against the plan.
    pub fn on_tick(&mut self) {
        let Some(plan) = self.plan.clone() else {
            return;
        };
        let inbox =
            std::mem::take(&mut *self.truth_inbox.lock().unwrap_or_else(|e| e.into_inner()));
        for t in inbox {
            self.truth_check
                .check(&plan, self.open, t, &mut self.held_truth);
        }
    }

    /// How long the batch key has been quiet.
    pub fn quiet(&self) -> Duration {
        self.last_batch.elapsed()
    }

    /// The end-of-run accounting, once the loop is over. The IMU may finish before the
    /// table has sent all its truth (in fast pacing the table publishes it as fast as it
    /// can); the table's end-of-run follows its last truth message on the same session,
    /// so once it is here every truth message sent is in the inbox. The wait is bounded
    /// (`bound_s`): a table that never ends leaves its missing truth counted as lost,
    /// and says so. Then: the truth the table sent at plan times 0, 1/rate, ... through
    /// the plan's end and tail that never came, batches the IMU announced that never
    /// came, and the last sample the run needed.
    pub async fn close(
        &mut self,
        interrupted: bool,
        bound_s: f64,
        shutdown: &mut watch::Receiver<bool>,
    ) -> Closing {
        self.stream.held_batches = self.held_batches.len() as u64;
        let truth_rate_hz = self.first.as_ref().map_or(0.0, |m| m.truth_rate_hz);
        let counted = truth_rate_hz > 0.0 && !interrupted && !self.stream.imu_gone;
        if counted && let Some(table_eor) = &self.table_eor_sub {
            let mut bad = 0;
            self.stream.table_end_of_run =
                tokio::time::timeout(Duration::from_secs_f64(bound_s.max(1.0)), async {
                    loop {
                        tokio::select! {
                            s = table_eor.recv_async() => {
                                let Ok(sample) = s else { return false };
                                match decode::<v1::EndOfRun>("EndOfRun", &sample.payload().to_bytes()) {
                                    Ok(_) => return true,
                                    Err(_) => bad += 1,
                                }
                            }
                            _ = shutdown.changed() => return false,
                        }
                    }
                })
                .await
                .unwrap_or(false);
            self.stream.malformed_messages += bad;
        }
        self.on_tick();
        self.stream.malformed_messages += self.truth_bad.load(Ordering::Relaxed);
        let Some(plan) = self.plan.clone() else {
            // No plan ever came (a passive consumer of a run that never started).
            return Closing {
                last_index: 0,
                imu_cut_short: None,
            };
        };
        if counted {
            let expected =
                ((plan.duration_s() + self.tail_s) * truth_rate_hz + 1e-9).floor() as u64 + 1;
            self.stream.truth_lost =
                expected.saturating_sub(self.truth_check.messages + self.held_truth.len() as u64);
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
            self.stream.lost_batches += (e.last_seq + 1).saturating_sub(self.expected_seq);
            last_index = last_index.max(e.last_sample_index);
        }
        Closing {
            last_index,
            imu_cut_short: self
                .imu_end
                .as_ref()
                .filter(|e| e.reason != "plan complete")
                .map(|e| e.reason.clone()),
        }
    }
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
/// re-checked), with the message itself (revision, pacing, truth rate, tail).
pub fn decode_plan(sample: &Sample) -> Result<(v1::TablePlan, Plan), WireError> {
    decode::<v1::TablePlan>("TablePlan", &sample.payload().to_bytes())
        .and_then(|m| Plan::try_from(&m).map(|p| (m, p)))
}
