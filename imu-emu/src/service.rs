//! The `imu-emu` service over Zenoh: receives the table's plan (the exact analytic
//! motion), samples it at its own (delayed) times, and publishes numbered batches, then
//! an end-of-run message with the last sequence number. The IO shell of this crate.

use prost::Message;
use sinsbench_bus::consumer::{decode_plan, decode_plan_bytes, later_revision};
use sinsbench_bus::{GateError, MatchGate};
use sinsbench_bus::{Keys, keys};
use sinsbench_imu::ImuParams;
use sinsbench_imu::generator::{Imu, PlanUpdateError};
use sinsbench_imu::wire::{BatchHeader, batch_to_wire};
use sinsbench_proto::v1;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::watch;
use zenoh::qos::CongestionControl;

/// What the service runs.
#[derive(Clone, Debug)]
pub struct ImuService {
    pub params: ImuParams,
    pub keys: Keys,
    pub batch_samples: u32,
    pub ready_timeout_s: f64,
    /// Processes the IMU stays up for at the end until they are gone
    /// ([`sinsbench_scenario::RunConfig::consumers`]).
    pub consumers: Vec<String>,
    /// Also publish every sample as `sensor_msgs/msg/Imu` for ROS 2 nodes on
    /// `rmw_zenoh` (docs/protocol.md#ros2).
    pub ros2: Option<sinsbench_proto::ros2::Ros2Topic>,
}

/// How the run ended.
#[derive(Clone, Debug, PartialEq)]
pub struct ImuOutcome {
    pub samples: u64,
    pub batches: u64,
    pub interrupted: bool,
    /// Messages on the plan key that could not be used.
    pub rejected_plans: u64,
}

/// A failed run.
#[derive(Debug, thiserror::Error)]
pub enum ImuServiceError {
    #[error("zenoh: {0}")]
    Zenoh(String),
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
}

fn z<E: std::fmt::Display>(e: E) -> ImuServiceError {
    ImuServiceError::Zenoh(e.to_string())
}

/// Runs the IMU until its plan (and tail) is sampled or `shutdown` turns true.
pub async fn run(
    cfg: ImuService,
    session: zenoh::Session,
    mut shutdown: watch::Receiver<bool>,
) -> Result<ImuOutcome, ImuServiceError> {
    let k = &cfg.keys;
    let plan_sub = session.declare_subscriber(k.plan()).await.map_err(z)?;
    let batch_pub = session
        .declare_publisher(k.imu_batch())
        .congestion_control(CongestionControl::Block)
        .await
        .map_err(z)?;
    let eor_pub = session
        .declare_publisher(k.end_of_run(keys::IMU))
        .congestion_control(CongestionControl::Block)
        .await
        .map_err(z)?;
    // Announce ourselves only once the navigation client hears our batches: the table
    // starts when every peer is up, and then nothing of the stream can be late or lost.
    let timeout = Duration::from_secs_f64(cfg.ready_timeout_s);
    let gate = MatchGate::new(&batch_pub)
        .await
        .map_err(|e| ImuServiceError::Zenoh(e.to_string()))?;
    match gate.wait(timeout, &shutdown).await {
        Ok(_) => {}
        Err(GateError::Shutdown) => {
            return Ok(ImuOutcome {
                samples: 0,
                batches: 0,
                interrupted: true,
                rejected_plans: 0,
            });
        }
        Err(GateError::NoSubscriber(_)) => {
            return Err(ImuServiceError::NoSubscriber(cfg.ready_timeout_s));
        }
        Err(GateError::Zenoh(e)) => return Err(ImuServiceError::Zenoh(e)),
    }
    // The token names this session, and every batch and the end-of-run carry its id
    // as their attachment: consumers accept the stream only from the announced IMU.
    let source = sinsbench_bus::consumer::source_attachment(&session);
    let _alive = session
        .liveliness()
        .declare_token(k.alive_source(keys::IMU, &session.zid().to_string()))
        .await
        .map_err(z)?;

    // A restart: the consumers already hold the plan and expect the stream from where
    // it stopped (their positions on `ack/*`); then this IMU takes the plan they hold
    // and resumes at the next batch and sample they expect. Otherwise the plan comes on
    // its key: the first valid one from the announced table.
    let mut rejected_plans = 0;
    let resume = resume_point(&session, k).await;
    let (table, (m, plan)) = if let Some(pos) = &resume {
        let plan = pos.plan.as_ref().expect("a resume point has a plan");
        let decoded = decode_plan_bytes(&plan.encode_to_vec()).map_err(|e| {
            ImuServiceError::Zenoh(format!("the consumers' plan does not decode: {e}"))
        })?;
        tracing::warn!(
            "imu-emu: resuming a run in progress at batch {}, sample {}",
            pos.next_seq,
            pos.next_index
        );
        (
            current_table(&session, k).await.unwrap_or_default(),
            decoded,
        )
    } else {
        let deadline = tokio::time::Instant::now() + timeout;
        loop {
            tokio::select! {
                s = plan_sub.recv_async() => {
                    let Ok(sample) = s else { return Err(ImuServiceError::NoPlan(cfg.ready_timeout_s)) };
                    let Some(table) = announced(&session, k, &sample).await else {
                        rejected_plans += 1;
                        tracing::warn!("imu-emu: ignored a plan from a session that is not the announced table-sim");
                        continue;
                    };
                    match decode_plan(&sample) {
                        Ok(x) => break (table, x),
                        Err(e) => {
                            rejected_plans += 1;
                            tracing::warn!("imu-emu: rejected a message on {}: {e}", k.plan());
                        }
                    }
                }
                _ = tokio::time::sleep_until(deadline) => return Err(ImuServiceError::NoPlan(cfg.ready_timeout_s)),
                _ = shutdown.changed() => return Ok(ImuOutcome { samples: 0, batches: 0, interrupted: true, rejected_plans }),
            }
        }
    };
    let realtime = m.pacing == v1::Pacing::Realtime as i32;
    // In real time each batch leaves at its instant, not batched with the next one by
    // Zenoh (express). The gate keeps watching the first publisher: same key, same
    // subscribers.
    let realtime_pub = match realtime {
        true => Some(
            session
                .declare_publisher(k.imu_batch())
                .congestion_control(CongestionControl::Block)
                .express(true)
                .await
                .map_err(z)?,
        ),
        false => None,
    };
    let batch_out = realtime_pub.as_ref().unwrap_or(&batch_pub);
    let mut ros2 = match &cfg.ros2 {
        Some(t) => Some(Ros2Out::declare(&session, t, realtime, m.start_unix_ns).await?),
        None => None,
    };
    // Paced against the plan's wall-clock start (in the past when resuming: the
    // samples already due go out at once).
    let start = if realtime {
        sinsbench_bus::start_instant_of(m.start_unix_ns)
    } else {
        Instant::now()
    };
    let mut rev = Revision {
        number: m.revision,
        open: m.open,
        tail_s: m.tail_s,
    };

    let mut imu = Imu::new(Arc::new(plan), cfg.params.clone());
    let (seq0, index0) = resume
        .as_ref()
        .map_or((0, 1), |p| (p.next_seq, p.next_index));
    // Exactly the samples an uninterrupted IMU would give from here (the noise and the
    // quantization residual carried through the samples skipped), in chunks so that a
    // signal is honoured while a long run is skipped.
    while imu.next_index() < index0 {
        if *shutdown.borrow() {
            return Ok(ImuOutcome {
                samples: 0,
                batches: 0,
                interrupted: true,
                rejected_plans,
            });
        }
        imu.skip_to(index0.min(imu.next_index().saturating_add(100_000)));
        tokio::task::yield_now().await;
    }
    let mut header = BatchHeader {
        seq: seq0,
        first_index: index0,
        rate_hz: cfg.params.rate_hz,
        form: cfg.params.form,
        delays: cfg.params.delays,
        plan_revision: rev.number,
    };
    let mut buf = Vec::with_capacity(cfg.batch_samples as usize);
    let mut interrupted = false;
    let mut samples = 0;
    loop {
        if *shutdown.borrow() {
            interrupted = true;
            break;
        }
        // Later revisions of the plan (command mode), or foreign messages.
        while let Ok(Some(sample)) = plan_sub.try_recv() {
            apply_revision(&sample, &table, &mut imu, &mut rev, &mut rejected_plans, k)?;
        }
        // The last sample that may be produced now: all of a closed plan (and its
        // tail); of an open one, what it covers (fast) or what the wall clock reached
        // (realtime, where the table starts each new segment `start_delay_s` ahead).
        let last = match (rev.open, realtime) {
            (false, _) => imu.last_index_at(imu.plan().duration_s() + rev.tail_s),
            (true, false) => imu.last_index_within(imu.plan().duration_s()),
            (true, true) => u64::MAX,
        };
        if imu.next_index() > last {
            if !rev.open {
                break;
            }
            // Wait for the next revision.
            tokio::select! {
                s = plan_sub.recv_async() => {
                    let Ok(sample) = s else { break };
                    apply_revision(&sample, &table, &mut imu, &mut rev, &mut rejected_plans, k)?;
                }
                _ = shutdown.changed() => { interrupted = true; break; }
            }
            continue;
        }
        buf.clear();
        while buf.len() < cfg.batch_samples as usize && imu.next_index() <= last {
            buf.push(imu.next_sample());
        }
        if realtime {
            let t_last = imu.nominal_time_s(buf.last().map_or(0, |s| s.index));
            let due = start + Duration::from_secs_f64(t_last);
            tokio::select! {
                _ = sinsbench_bus::sleep_until_precise(due) => {}
                _ = shutdown.changed() => { interrupted = true; break; }
            }
        }
        header.first_index = buf[0].index;
        header.plan_revision = rev.number;
        if !gate.matched() {
            match gate.wait(timeout, &shutdown).await {
                Ok(w) => tracing::warn!(
                    "imu-emu: batch {} held {:.3} s until a subscriber was known again",
                    header.seq,
                    w.as_secs_f64()
                ),
                Err(GateError::Shutdown) => {
                    interrupted = true;
                    break;
                }
                Err(GateError::NoSubscriber(s)) => {
                    return Err(ImuServiceError::SubscriberLost {
                        seq: header.seq,
                        timeout_s: s,
                    });
                }
                Err(GateError::Zenoh(e)) => return Err(ImuServiceError::Zenoh(e)),
            }
        }
        batch_out
            .put(batch_to_wire(&header, &buf).encode_to_vec())
            .attachment(source.clone())
            .await
            .map_err(z)?;
        if let Some(r) = &mut ros2 {
            r.publish(&buf, cfg.params.rate_hz).await?;
        }
        samples += buf.len() as u64;
        header.seq += 1;
    }
    let eor = v1::EndOfRun {
        process: keys::IMU.into(),
        t_end_ns: imu.nominal_time_ns(imu.next_index() - 1),
        last_seq: header.seq.saturating_sub(1),
        batches: header.seq,
        last_sample_index: imu.next_index() - 1,
        reason: if interrupted {
            "interrupted"
        } else {
            "plan complete"
        }
        .into(),
    };
    eor_pub
        .put(eor.encode_to_vec())
        .attachment(source.clone())
        .await
        .map_err(z)?;
    for c in &cfg.consumers {
        sinsbench_bus::wait_until_gone(&session, &k.alive_any(c), timeout, &shutdown).await;
    }
    Ok(ImuOutcome {
        samples,
        batches: header.seq,
        interrupted,
        rejected_plans,
    })
}

/// Where the consumers of a run in progress stand: the one furthest behind, when any
/// holds a plan (a run has started), else `None`.
async fn resume_point(session: &zenoh::Session, k: &Keys) -> Option<v1::StreamPosition> {
    sinsbench_bus::stream_positions(session, k)
        .await
        .into_iter()
        .min_by_key(|p| p.next_index)
}

/// The source id of the table-sim session whose token is up.
async fn current_table(session: &zenoh::Session, k: &Keys) -> Option<Vec<u8>> {
    let replies = session
        .liveliness()
        .get(k.alive_any(keys::TABLE))
        .await
        .ok()?;
    let mut zid = None;
    while let Ok(r) = replies.recv_async().await {
        if let Ok(sample) = r.result()
            && let Some((_, Some(z))) = k.alive_of(sample.key_expr().as_str())
        {
            zid = Some(z.as_bytes().to_vec());
        }
    }
    zid
}

/// The source id a plan message carries when its session is the announced table-sim
/// (its liveliness token `alive/table-sim/{zid}` is up), `None` otherwise.
async fn announced(
    session: &zenoh::Session,
    k: &Keys,
    sample: &zenoh::sample::Sample,
) -> Option<Vec<u8>> {
    let zid = sample.attachment()?.to_bytes().to_vec();
    let zid_str = std::str::from_utf8(&zid).ok()?;
    // A Zenoh id is hex digits: anything else cannot name a token (nor a key chunk).
    if zid_str.is_empty() || !zid_str.bytes().all(|b| b.is_ascii_hexdigit()) {
        return None;
    }
    let replies = session
        .liveliness()
        .get(k.alive_source(keys::TABLE, zid_str))
        .await
        .ok()?;
    let mut up = false;
    while let Ok(r) = replies.recv_async().await {
        up |= r.result().is_ok();
    }
    up.then_some(zid)
}

/// What the IMU knows of the plan's current revision.
struct Revision {
    number: u32,
    open: bool,
    tail_s: f64,
}

/// Takes a later revision of the plan; a message that is not one is counted and
/// dropped, and a revision that would change motion already sampled ends the run.
fn apply_revision(
    sample: &zenoh::sample::Sample,
    table: &[u8],
    imu: &mut Imu,
    rev: &mut Revision,
    rejected: &mut u64,
    k: &Keys,
) -> Result<(), ImuServiceError> {
    if sample.attachment().map(|a| a.to_bytes()).as_deref() != Some(table) {
        *rejected += 1;
        tracing::warn!("imu-emu: ignored a plan message from a session other than the table's");
        return Ok(());
    }
    let (m, plan) = match decode_plan(sample) {
        Ok(x) => x,
        Err(e) => {
            *rejected += 1;
            tracing::warn!("imu-emu: rejected a message on {}: {e}", k.plan());
            return Ok(());
        }
    };
    if let Err(why) = later_revision(rev.number, rev.open, &m) {
        *rejected += 1;
        tracing::warn!("imu-emu: ignored a plan message: {why}");
        return Ok(());
    }
    match imu.extend_plan(Arc::new(plan)) {
        Ok(()) => {
            *rev = Revision {
                number: m.revision,
                open: m.open,
                tail_s: m.tail_s,
            };
            Ok(())
        }
        Err(e @ PlanUpdateError::Late { .. }) => Err(ImuServiceError::PlanUpdate(e)),
        Err(e) => {
            *rejected += 1;
            tracing::warn!("imu-emu: rejected plan revision {}: {e}", m.revision);
            Ok(())
        }
    }
}

/// The IMU stream for ROS 2 (`rmw_zenoh`): one `sensor_msgs/msg/Imu` per sample on the
/// topic's key, with the node's and the publisher's liveliness tokens up while it runs.
struct Ros2Out {
    publisher: zenoh::pubsub::Publisher<'static>,
    _tokens: [zenoh::liveliness::LivelinessToken; 2],
    gid: [u8; sinsbench_proto::ros2::GID_LEN],
    /// Plan time 0 on the Unix clock (realtime pacing), else 0: the stamps are then
    /// plan time since the epoch.
    origin_ns: i64,
    /// The last message's sequence number (rmw_zenoh counts from 1).
    sequence: i64,
}

impl Ros2Out {
    async fn declare(
        session: &zenoh::Session,
        t: &sinsbench_proto::ros2::Ros2Topic,
        realtime: bool,
        start_unix_ns: i64,
    ) -> Result<Self, ImuServiceError> {
        let zid = session.zid().to_string();
        let node = session
            .liveliness()
            .declare_token(t.node_token(&zid))
            .await
            .map_err(z)?;
        let publisher_token = session
            .liveliness()
            .declare_token(t.imu_publisher_token(&zid))
            .await
            .map_err(z)?;
        let publisher = session
            .declare_publisher(t.imu_key())
            .congestion_control(CongestionControl::Block)
            .await
            .map_err(z)?;
        // The GID: the session id's 16 bytes (one publisher per session).
        let mut gid = [0u8; sinsbench_proto::ros2::GID_LEN];
        let id = session.zid().to_le_bytes();
        gid[..id.len().min(16)].copy_from_slice(&id[..id.len().min(16)]);
        Ok(Self {
            publisher,
            _tokens: [node, publisher_token],
            gid,
            origin_ns: if realtime { start_unix_ns } else { 0 },
            sequence: 0,
        })
    }

    async fn publish(
        &mut self,
        samples: &[sinsbench_imu::ImuSample],
        rate_hz: u32,
    ) -> Result<(), ImuServiceError> {
        // The samples of one batch leave together: one publication time for them all.
        let sent_ns = sinsbench_bus::unix_now_ns();
        for s in samples {
            let msg = ros2_imu(s, rate_hz, self.origin_ns.saturating_add(s.t_ns));
            self.sequence += 1;
            let attachment = sinsbench_proto::ros2::attachment(self.sequence, sent_ns, &self.gid);
            self.publisher
                .put(msg.to_cdr())
                .attachment(attachment)
                .await
                .map_err(z)?;
        }
        Ok(())
    }
}

/// A sample as `sensor_msgs/msg/Imu`: the stamp is its nominal time `t_k` (on the plan
/// clock), f and ω in body axes (`frame_id` `imu`); an increment sample as its mean
/// rates (increment × rate); no orientation (`orientation_covariance[0] = -1`, ROS's "not given");
/// the other covariances 0 ("unknown").
pub fn ros2_imu(
    s: &sinsbench_imu::ImuSample,
    rate_hz: u32,
    stamp_ns: i64,
) -> sinsbench_proto::ros2::Imu {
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
