//! The Zenoh shell of the consumer pipeline ([`sinsbench_nav::stream::Pipeline`]) that
//! every process reading a run shares (nav-client, nav-eval): the subscriptions to the
//! plan, the IMU batches, the truth, the end-of-run keys and the liveliness tokens, each
//! sample handed to the pipeline with its key and source id.
//!
//! A service keeps its own `select!` loop over [`Consumer`]'s receivers and the keys of
//! its own (solutions) and calls one small method per event: the pipeline holds no
//! navigation and the service no accounting. What the counts mean for the run is
//! [`sinsbench_nav::report::verdict`], a pure function of them.

pub use crate::inbox::{MAX_TRUTH_WAIT, TruthInbox};
use sinsbench_imu::wire::ImuBatch;
use sinsbench_motion::Plan;
pub use sinsbench_nav::stream::{
    Closing, MAX_BATCH_SAMPLES, MAX_HELD_BATCHES, MAX_HELD_SAMPLES, MAX_TAIL_S, MAX_TRUTH_INBOX,
    MAX_TRUTH_RATE_HZ, Msg, Pipeline, Role, decode_plan_bytes, later_revision,
};
use sinsbench_proto::keys::{self, Keys};
use sinsbench_proto::wire::WireError;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::watch;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::query::{Query, Queryable};
use zenoh::sample::{Sample, SampleKind};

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
    /// Every liveliness token of the run (with history): [`Consumer::on_alive`].
    pub alive: Fifo,
}

/// The attachment a stream publisher puts on every message: its session's Zenoh id.
pub fn source_attachment(session: &zenoh::Session) -> Vec<u8> {
    session.zid().to_string().into_bytes()
}

/// A sample as the pipeline's message (its payload and attachment copied out).
fn with_msg<R>(sample: &Sample, f: impl FnOnce(&Msg) -> R) -> R {
    let payload = sample.payload().to_bytes();
    let source = sample.attachment().map(|a| a.to_bytes());
    f(&Msg {
        key: sample.key_expr().as_str(),
        payload: &payload,
        source: source.as_deref(),
    })
}

/// The run's streams as one consumer receives them: the pipeline (reached through
/// `Deref`) and its subscriptions.
pub struct Consumer {
    pipeline: Pipeline,
    /// The pipeline's clock: every time it is given is time since this instant.
    origin: std::time::Instant,
    truth: TruthInbox,
    truth_key: String,
    /// This session's id: the attachment of its answers on `ack/*`.
    zid: String,
    table_eor_sub: Fifo,
    _truth_sub: Subscriber<()>,
}

impl std::ops::Deref for Consumer {
    type Target = Pipeline;
    fn deref(&self) -> &Pipeline {
        &self.pipeline
    }
}

impl std::ops::DerefMut for Consumer {
    fn deref_mut(&mut self) -> &mut Pipeline {
        &mut self.pipeline
    }
}

impl Consumer {
    /// Declares the subscriptions of a consumer of the run under `keys`. The truth goes
    /// from a callback into a bounded inbox that [`Consumer::on_tick`] empties into the
    /// pipeline; a callback that finds it full waits (bounded) for room, so the table's
    /// transport is back-pressured rather than truth lost when a consumer checks it
    /// more slowly than a fast table sends it.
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
        let alive_sub = session
            .liveliness()
            .declare_subscriber(keys.alive_all())
            .history(true)
            .await
            .map_err(z)?;
        let pipeline = Pipeline::new(keys, program, true);
        let origin = std::time::Instant::now();
        let truth = TruthInbox::new(MAX_TRUTH_INBOX, MAX_TRUTH_WAIT);
        let sink = truth.clone();
        let truth_sub = session
            .declare_subscriber(keys.truth())
            .callback(move |sample| {
                let source = sample.attachment().map(|a| a.to_bytes().to_vec());
                sink.push(sample.payload().to_bytes().to_vec(), source);
            })
            .await
            .map_err(z)?;
        let receivers = Receivers {
            plan: plan_sub,
            batch: batch_sub,
            imu_eor: imu_eor_sub,
            alive: alive_sub,
        };
        Ok((
            Self {
                pipeline,
                origin,
                truth,
                truth_key: keys.truth(),
                zid: session.zid().to_string(),
                table_eor_sub,
                _truth_sub: truth_sub,
            },
            receivers,
        ))
    }

    /// Waits (at most `ready_timeout_s`) for the first valid plan from the announced
    /// table; anything else on the plan key is counted as malformed or foreign. With
    /// `ack` (the consumer's position queryable, named by `process`), position queries
    /// are answered meanwhile (no plan yet): a starting table or IMU asks before it
    /// announces anything, and must not wait for its query's timeout.
    pub async fn wait_plan(
        &mut self,
        rx: &Receivers,
        ack: Option<(&Queryable<FifoChannelHandler<Query>>, &str)>,
        ready_timeout_s: f64,
        shutdown: &mut watch::Receiver<bool>,
    ) -> Result<(), ConsumerError> {
        let deadline = tokio::time::Instant::now() + Duration::from_secs_f64(ready_timeout_s);
        let next_query = || async {
            match ack {
                Some((q, _)) => q.recv_async().await.ok(),
                None => std::future::pending().await,
            }
        };
        loop {
            tokio::select! {
                biased;
                s = rx.alive.recv_async() => {
                    if let Ok(sample) = s {
                        self.on_alive(&sample);
                    }
                }
                q = next_query() => {
                    if let (Some(query), Some((_, process))) = (q, ack) {
                        let pos = prost::Message::encode_to_vec(&self.position(process));
                        if let Err(e) = query.reply(query.key_expr().clone(), pos).attachment(self.zid.clone().into_bytes()).await {
                            tracing::warn!("{process}: could not answer a position query: {e}");
                        }
                    }
                }
                s = rx.plan.recv_async() => {
                    let Ok(sample) = s else { return Err(ConsumerError::NoPlan(ready_timeout_s)) };
                    if with_msg(&sample, |m| self.pipeline.on_first_plan(m)) {
                        return Ok(());
                    }
                }
                _ = tokio::time::sleep_until(deadline) => return Err(ConsumerError::NoPlan(ready_timeout_s)),
                _ = shutdown.changed() => return Err(ConsumerError::Shutdown),
            }
        }
    }

    /// The pipeline's time now: since the consumer subscribed.
    pub fn now(&self) -> Duration {
        self.origin.elapsed()
    }

    /// How long the IMU's batches have been quiet ([`Pipeline::quiet`]).
    pub fn quiet(&self) -> Duration {
        self.pipeline.quiet(self.now())
    }

    /// A sample on the batch key ([`Pipeline::on_batch`]), arrived now.
    pub fn on_batch(&mut self, sample: &Sample) -> Option<ImuBatch> {
        let now = self.now();
        with_msg(sample, |m| self.pipeline.on_batch(m, now))
    }

    /// Periodic work: the truth received since the last call into the pipeline
    /// ([`Pipeline::on_truth`]), which wakes a callback waiting for room.
    pub fn on_tick(&mut self) {
        drain_truth(&self.truth, &self.truth_key, &mut self.pipeline);
    }

    /// A sample on the plan key after the first ([`Pipeline::on_plan`]).
    pub fn on_plan(
        &mut self,
        sample: &Sample,
        extend: impl FnOnce(&Arc<Plan>) -> Result<(), String>,
    ) -> Vec<ImuBatch> {
        with_msg(sample, |m| self.pipeline.on_plan(m, extend))
    }

    /// A sample on the IMU's end-of-run key.
    pub fn on_imu_end(&mut self, sample: &Sample) {
        with_msg(sample, |m| self.pipeline.on_imu_end(m))
    }

    /// A liveliness sample ([`Pipeline::on_alive`]).
    pub fn on_alive(&mut self, sample: &Sample) -> Option<Role> {
        self.pipeline
            .on_alive(sample.key_expr().as_str(), sample.kind() == SampleKind::Put)
    }

    /// The end-of-run accounting, once the loop is over. The IMU may finish before the
    /// table has sent all its truth (in fast pacing the table publishes it as fast as it
    /// can); the table's end-of-run follows its last truth message on the same session,
    /// so once it is here every truth message sent is in the inbox. The wait is bounded
    /// (`bound_s`): a table that never ends leaves its missing truth counted as lost,
    /// and says so. Then [`Pipeline::close`].
    pub async fn close(
        &mut self,
        interrupted: bool,
        bound_s: f64,
        shutdown: &mut watch::Receiver<bool>,
    ) -> Closing {
        let truth_rate_hz = self.first.as_ref().map_or(0.0, |m| m.truth_rate_hz);
        let counted = truth_rate_hz > 0.0 && !interrupted && !self.stream.imu_gone;
        if counted && !self.stream.table_end_of_run {
            let (sub, p) = (&self.table_eor_sub, &mut self.pipeline);
            let (inbox, key) = (&self.truth, self.truth_key.as_str());
            let _ = tokio::time::timeout(Duration::from_secs_f64(bound_s.max(1.0)), async {
                loop {
                    tokio::select! {
                        s = sub.recv_async() => {
                            let Ok(sample) = s else { return };
                            if with_msg(&sample, |m| p.on_table_end(m)) {
                                return;
                            }
                        }
                        _ = shutdown.changed() => return,
                        // The truth still arriving is checked meanwhile: a full inbox
                        // would hold up the end-of-run behind it.
                        _ = tokio::time::sleep(Duration::from_millis(20)) => {
                            drain_truth(inbox, key, p)
                        }
                    }
                }
            })
            .await;
        }
        self.on_tick();
        self.truth.close();
        self.pipeline.close(counted)
    }
}

/// The truth an inbox received since the last call, into the pipeline.
fn drain_truth(inbox: &TruthInbox, key: &str, pipeline: &mut Pipeline) {
    let (messages, dropped) = inbox.take();
    for (payload, source) in messages {
        pipeline.on_truth(&Msg {
            key,
            payload: &payload,
            source: source.as_deref(),
        });
    }
    pipeline.on_truth_dropped(dropped);
}

/// A sample on the plan key decoded and validated ([`decode_plan_bytes`]).
pub fn decode_plan(sample: &Sample) -> Result<(sinsbench_proto::v1::TablePlan, Plan), WireError> {
    decode_plan_bytes(&sample.payload().to_bytes())
}
