//! The live view: joins a run on the Zenoh network and serves it over the Foxglove
//! WebSocket protocol with Foxglove's own server (the `foxglove` crate), on the
//! channels of [`crate::view`].
//!
//! It never slows the run: the bulky streams (truth, IMU batches, error series) come
//! through ring buffers that drop their oldest message when the view falls behind
//! (counted, per stream, in its status), and what it shows is decimated to
//! `display_hz`, both in plan time and in wall time, so a fast run shows snapshots at
//! that rate while the lossless streams reach their consumers untouched. The plan, the
//! status, the reports and the end-of-run messages come through reliable queues.
//! Realtime runs are stamped with their own clock (plan start + plan time), fast runs
//! with the time the view received each message.

use crate::RecordError;
use crate::view::{self, ErrorsView, ImuView, ReportView, StatusView};
use foxglove::{Channel, Context};
use sinsbench_bus::Keys;
use std::collections::{BTreeMap, BTreeSet};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};
use tokio::sync::watch;
use zenoh::handlers::RingChannel;

/// The live view's process name (its liveliness token `alive/live-view`): list it in
/// a scenario's `[run] wait_for` so that the table waits for the view.
pub const LIVE: &str = "live-view";

/// Messages each bulky stream may hold while the view is busy (older ones dropped).
const RING: usize = 1024;

/// The fastest display rate (Hz) a user may ask for.
pub const MAX_DISPLAY_HZ: f64 = 1000.0;

/// What the live view runs.
#[derive(Clone, Debug)]
pub struct LiveService {
    pub keys: Keys,
    /// Address and port of the WebSocket server (port 0: any free port).
    pub host: String,
    pub port: u16,
    /// Display rate (Hz) of the gimbals, the IMU and the errors.
    pub display_hz: f64,
    /// Raise the liveliness token only once a viewer has subscribed to every channel
    /// (at most `timeout_s`), so that a table waiting for the view starts when someone
    /// is watching.
    pub wait_viewer: bool,
    /// The view ends `linger_s` after each of these has sent its end-of-run; empty:
    /// it serves until a signal.
    pub until: Vec<String>,
    pub linger_s: f64,
    /// Give up after this long (s).
    pub timeout_s: f64,
}

/// What the view showed.
#[derive(Clone, Debug, Default)]
pub struct LiveOutcome {
    pub port: u16,
    /// Messages shown, per topic.
    pub shown: BTreeMap<&'static str, u64>,
    /// IMU batches received, and batches the view never saw (a gap in their sequence
    /// numbers: dropped by its ring buffer, or lost by the run).
    pub batches: u64,
    pub batches_not_seen: u64,
    pub truth: u64,
    /// Messages refused (malformed or with values out of bounds), with the first reason.
    pub refused: u64,
    pub first_refused: Option<String>,
    /// Processes of `until` whose end-of-run never came.
    pub missing_end: Vec<String>,
    pub interrupted: bool,
    /// Navigators whose report was shown.
    pub reports: Vec<String>,
}

/// The view's channels.
struct Channels {
    tf: Channel<foxglove::schemas::FrameTransforms>,
    scene: Channel<foxglove::schemas::SceneUpdate>,
    imu: Channel<ImuView>,
    errors: Channel<ErrorsView>,
    report: Channel<ReportView>,
    status: Channel<StatusView>,
}

impl Channels {
    fn new(ctx: &Arc<Context>) -> Self {
        Self {
            tf: ctx.channel_builder(view::TOPIC_TF).build(),
            scene: ctx.channel_builder(view::TOPIC_SCENE).build(),
            imu: ctx.channel_builder(view::TOPIC_IMU).build(),
            errors: ctx.channel_builder(view::TOPIC_ERRORS).build(),
            report: ctx.channel_builder(view::TOPIC_REPORT).build(),
            status: ctx.channel_builder(view::TOPIC_STATUS).build(),
        }
    }
}

/// Counts the channels viewers subscribed to (for `wait_viewer`).
#[derive(Default)]
struct Viewers {
    subscribed: std::sync::Mutex<BTreeSet<(u32, u64)>>,
    clients_on_all: AtomicUsize,
}

impl foxglove::websocket::ServerListener for Viewers {
    fn on_subscribe(
        &self,
        client: foxglove::websocket::Client,
        channel: foxglove::websocket::ChannelView,
    ) {
        let mut s = self.subscribed.lock().unwrap_or_else(|e| e.into_inner());
        let id = client.id().into();
        s.insert((id, u64::from(channel.id())));
        let mine = s.iter().filter(|(c, _)| *c == id).count();
        if mine == view::TOPICS.len() {
            self.clients_on_all.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// The latest value of a display stream, shown at most every `1/hz` of wall time:
/// the first at once, later ones when their turn comes (a newer one replaces a waiting
/// one), and the last one always, once the stream is flushed.
struct Latest<T> {
    every: Duration,
    last: Option<Instant>,
    pending: Option<(T, u64)>,
}

impl<T> Latest<T> {
    fn new(hz: f64) -> Self {
        Self {
            every: Duration::from_secs_f64(1.0 / hz),
            last: None,
            pending: None,
        }
    }
    /// `item` stamped `at`: to show now, or kept as the waiting one.
    fn offer(&mut self, item: T, at: u64) -> Option<(T, u64)> {
        self.pending = Some((item, at));
        self.flush(false)
    }
    /// The waiting value, if its turn has come (or `force`).
    fn flush(&mut self, force: bool) -> Option<(T, u64)> {
        let due = force || self.last.is_none_or(|w| w.elapsed() >= self.every);
        if due && self.pending.is_some() {
            self.last = Some(Instant::now());
            self.pending.take()
        } else {
            None
        }
    }
}

/// The view's state between messages: what to show, and how often.
struct Viewing {
    ch: Channels,
    viewer: view::Viewer,
    tf: Latest<view::Shown>,
    imu: Latest<view::Shown>,
    errors: BTreeMap<String, Latest<view::Shown>>,
    display_hz: f64,
    shown: BTreeMap<&'static str, u64>,
}

impl Viewing {
    fn log(&mut self, (m, at): (view::Shown, u64)) {
        use view::Shown;
        match &m {
            Shown::Tf(x) => self.ch.tf.log_with_time(x, at),
            Shown::Scene(x) => self.ch.scene.log_with_time(x, at),
            Shown::Imu(x) => self.ch.imu.log_with_time(x, at),
            Shown::Errors(x) => self.ch.errors.log_with_time(x, at),
            Shown::Report(x) => self.ch.report.log_with_time(x, at),
            Shown::Status(x) => self.ch.status.log_with_time(x, at),
        }
        *self.shown.entry(m.topic()).or_default() += 1;
    }

    /// A message of the run: shown now (the plan, the reports, the status), or as the
    /// latest value of its stream (the gimbals, the IMU, each navigator's errors).
    fn on_message(&mut self, key: &str, payload: &[u8], k: &Keys) {
        let Some(topic) = k.relative(key) else { return };
        let refused = self.viewer.counts.refused;
        let out = self
            .viewer
            .on_message(topic, payload, sinsbench_bus::unix_now_ns());
        if self.viewer.counts.refused > refused && refused == 0 {
            tracing::warn!(
                "live-view: ignored {}",
                self.viewer.counts.first_refused.as_deref().unwrap_or("?")
            );
        }
        let hz = self.display_hz;
        for (m, at) in out {
            let throttled = match &m {
                view::Shown::Tf(_) => self.tf.offer(m, at),
                view::Shown::Imu(_) => self.imu.offer(m, at),
                view::Shown::Errors(e) => {
                    let alg = e.algorithm.clone();
                    self.errors
                        .entry(alg)
                        .or_insert_with(|| Latest::new(hz))
                        .offer(m, at)
                }
                _ => Some((m, at)),
            };
            if let Some(x) = throttled {
                self.log(x);
            }
        }
    }

    /// Shows the waiting values whose turn has come (`force`: all of them).
    fn flush(&mut self, force: bool) {
        let mut due: Vec<(view::Shown, u64)> = Vec::new();
        due.extend(self.tf.flush(force));
        due.extend(self.imu.flush(force));
        due.extend(self.errors.values_mut().filter_map(|l| l.flush(force)));
        for x in due {
            self.log(x);
        }
    }

    /// The view's own status line.
    fn own_status(&mut self, state: &str, message: String) {
        let c = &self.viewer.counts;
        let s = view::StatusView {
            process: LIVE.into(),
            state: state.into(),
            message,
            view_batches: c.batches,
            view_batches_dropped: c.batches_not_seen,
            view_truth: c.truth,
            ..Default::default()
        };
        let at = u64::try_from(sinsbench_bus::unix_now_ns()).unwrap_or(0);
        self.log((view::Shown::Status(s), at));
    }

    fn outcome(&self, port: u16) -> LiveOutcome {
        let c = &self.viewer.counts;
        LiveOutcome {
            port,
            shown: self.shown.clone(),
            batches: c.batches,
            batches_not_seen: c.batches_not_seen,
            truth: c.truth,
            refused: c.refused,
            first_refused: c.first_refused.clone(),
            reports: self.viewer.algorithms().to_vec(),
            ..Default::default()
        }
    }
}

/// Serves the run until every process of `until` has ended (and `linger_s`), the
/// timeout, or `shutdown`. `on_listening` is called with the bound port once the
/// server accepts connections.
pub async fn run(
    cfg: LiveService,
    session: zenoh::Session,
    mut shutdown: watch::Receiver<bool>,
    on_listening: impl FnOnce(u16),
) -> Result<LiveOutcome, RecordError> {
    if !(cfg.display_hz.is_finite() && cfg.display_hz > 0.0 && cfg.display_hz <= MAX_DISPLAY_HZ) {
        return Err(RecordError::Other(format!(
            "display_hz = {}: must be in (0, {MAX_DISPLAY_HZ}]",
            cfg.display_hz
        )));
    }
    let z = |e: zenoh::Error| RecordError::Zenoh(e.to_string());
    let k = &cfg.keys;
    let ctx = Context::new();
    let ch = Channels::new(&ctx);
    let viewers = Arc::new(Viewers::default());
    let server = ctx
        .websocket_server()
        .name(format!(
            "sinsbench live view of {}/{}",
            k.prefix(),
            k.run_id()
        ))
        .bind(cfg.host.clone(), cfg.port)
        .listener(viewers.clone())
        .start()
        .await
        .map_err(|e| {
            RecordError::Other(format!(
                "websocket server on {}:{}: {e}",
                cfg.host, cfg.port
            ))
        })?;
    let port = server.port();
    on_listening(port);

    // Bulky streams: rings that drop their oldest message rather than wait.
    let truth = session
        .declare_subscriber(k.truth())
        .with(RingChannel::new(RING))
        .await
        .map_err(z)?;
    let batch = session
        .declare_subscriber(k.imu_batch())
        .with(RingChannel::new(RING))
        .await
        .map_err(z)?;
    let errors = session
        .declare_subscriber(k.nav_errors_all())
        .with(RingChannel::new(RING))
        .await
        .map_err(z)?;
    // The rest: few messages, each needed.
    let plan = session.declare_subscriber(k.plan()).await.map_err(z)?;
    let reports = session
        .declare_subscriber(k.nav_report_all())
        .await
        .map_err(z)?;
    let status = session
        .declare_subscriber(k.status_all())
        .await
        .map_err(z)?;
    let eor = session
        .declare_subscriber(k.end_of_run("*"))
        .await
        .map_err(z)?;
    let nav_eor = session
        .declare_subscriber(k.nav_end_of_run_all())
        .await
        .map_err(z)?;

    let deadline = tokio::time::Instant::now() + Duration::from_secs_f64(cfg.timeout_s);
    let mut v = Viewing {
        ch,
        viewer: view::Viewer::default(),
        tf: Latest::new(cfg.display_hz),
        imu: Latest::new(cfg.display_hz),
        errors: BTreeMap::new(),
        display_hz: cfg.display_hz,
        shown: BTreeMap::new(),
    };
    let mut interrupted = false;
    if cfg.wait_viewer {
        loop {
            if viewers.clients_on_all.load(Ordering::Relaxed) > 0 {
                break;
            }
            tokio::select! {
                _ = tokio::time::sleep(Duration::from_millis(20)) => {}
                _ = tokio::time::sleep_until(deadline) => {
                    server.stop().wait().await;
                    return Err(RecordError::Other(format!(
                        "no viewer subscribed to every channel within {} s", cfg.timeout_s
                    )));
                }
                _ = shutdown.changed() => {
                    server.stop().wait().await;
                    let mut o = v.outcome(port);
                    o.interrupted = true;
                    return Ok(o);
                }
            }
        }
    }
    let _alive = session
        .liveliness()
        .declare_token(k.alive(LIVE))
        .await
        .map_err(z)?;
    v.own_status("RUN_STATE_WAITING", "waiting for the run".into());
    let mut waiting: BTreeSet<String> = cfg.until.iter().cloned().collect();
    let serve_forever = waiting.is_empty();
    let mut end_at: Option<tokio::time::Instant> = None;
    let mut scene_tick = tokio::time::interval(Duration::from_secs(1));
    let mut display_tick = tokio::time::interval(Duration::from_secs_f64(1.0 / cfg.display_hz));
    loop {
        let ended = |topic: Option<&str>| -> Option<String> {
            let parts: Vec<&str> = topic?.split('/').collect();
            match parts.as_slice() {
                ["eor", name] | ["nav", name, "eor"] => Some(name.to_string()),
                _ => None,
            }
        };
        let far = tokio::time::Instant::now() + Duration::from_secs(3600);
        tokio::select! {
            biased;
            _ = shutdown.changed() => {
                interrupted = true;
                break;
            }
            _ = tokio::time::sleep_until(deadline) => break,
            _ = tokio::time::sleep_until(end_at.unwrap_or(far)), if end_at.is_some() => break,
            s = plan.recv_async() => {
                let Ok(s) = s else { break };
                v.on_message(s.key_expr().as_str(), &s.payload().to_bytes(), k);
            }
            s = status.recv_async() => {
                let Ok(s) = s else { break };
                v.on_message(s.key_expr().as_str(), &s.payload().to_bytes(), k);
            }
            s = reports.recv_async() => {
                let Ok(s) = s else { break };
                v.on_message(s.key_expr().as_str(), &s.payload().to_bytes(), k);
            }
            s = eor.recv_async() => {
                let Ok(s) = s else { break };
                if let Some(name) = ended(k.relative(s.key_expr().as_str())) {
                    waiting.remove(&name);
                }
            }
            s = nav_eor.recv_async() => {
                let Ok(s) = s else { break };
                if let Some(name) = ended(k.relative(s.key_expr().as_str())) {
                    waiting.remove(&name);
                }
            }
            s = truth.recv_async() => {
                let Ok(s) = s else { break };
                v.on_message(s.key_expr().as_str(), &s.payload().to_bytes(), k);
            }
            s = batch.recv_async() => {
                let Ok(s) = s else { break };
                v.on_message(s.key_expr().as_str(), &s.payload().to_bytes(), k);
            }
            s = errors.recv_async() => {
                let Ok(s) = s else { break };
                v.on_message(s.key_expr().as_str(), &s.payload().to_bytes(), k);
            }
            _ = display_tick.tick() => v.flush(false),
            _ = scene_tick.tick() => {
                // For viewers who joined late.
                let now = sinsbench_bus::unix_now_ns();
                if let Some(scene) = v.viewer.geometry().map(|g| g.scene(now)) {
                    v.ch.scene.log_with_time(&scene, u64::try_from(now).unwrap_or(0));
                }
            }
        }
        if !serve_forever && waiting.is_empty() && end_at.is_none() {
            v.flush(true);
            // FINISHED once the linger is over: what is still queued is shown first.
            v.own_status("RUN_STATE_RUNNING", "every awaited process ended".into());
            end_at = Some(tokio::time::Instant::now() + Duration::from_secs_f64(cfg.linger_s));
        }
    }
    v.flush(true);
    let missing_end: Vec<String> = waiting.into_iter().collect();
    let c = &v.viewer.counts;
    let summary = format!(
        "{} batches ({} not seen), {} truth messages, {} refused",
        c.batches, c.batches_not_seen, c.truth, c.refused
    );
    v.own_status(
        if missing_end.is_empty() && !interrupted {
            "RUN_STATE_FINISHED"
        } else {
            "RUN_STATE_FAILED"
        },
        summary,
    );
    // Let the server send what is queued before it closes.
    tokio::time::sleep(Duration::from_millis(200)).await;
    server.stop().wait().await;
    let mut o = v.outcome(port);
    o.missing_end = missing_end;
    o.interrupted = interrupted;
    Ok(o)
}
