//! Zenoh plumbing of the bench, shared by the three services: every key in one place
//! ([`keys`]), and the session configuration ([`session`]).

pub use sinsbench_proto::keys;
pub mod auth;
pub mod driver;
pub mod inbox;
pub mod ports;
pub mod run;
pub mod session;
pub mod transport_log;

pub use keys::Keys;
pub use run::{exit_code, serve};
pub use session::{BusArgs, BusError};

/// Logs to stderr, filtered by `RUST_LOG` (the services' one logging set-up; default
/// `warn`). Zenoh's warning that gossip is disabled is left out unless `RUST_LOG` names
/// a zenoh target: our sessions disable gossip on purpose (explicit endpoints,
/// [`session`]), so at the default level it is noise in every container's output.
/// Beside it, [`transport_log::layer`] counts what Zenoh drops before a key is known
/// (messages too large, connections that never complete their handshake).
pub fn init_tracing() {
    use tracing_subscriber::Layer as _;
    use tracing_subscriber::layer::SubscriberExt as _;
    use tracing_subscriber::util::SubscriberInitExt as _;
    let filter = log_filter(std::env::var("RUST_LOG").ok().as_deref());
    tracing_subscriber::registry()
        .with(
            tracing_subscriber::fmt::layer()
                .with_writer(std::io::stderr)
                .with_filter(filter),
        )
        .with(transport_log::layer())
        .init();
}

/// The filter [`init_tracing`] installs for a `RUST_LOG` value.
pub fn log_filter(rust_log: Option<&str>) -> tracing_subscriber::EnvFilter {
    let user = rust_log.map(str::trim).filter(|s| !s.is_empty());
    let mut directives = user.unwrap_or("warn").to_string();
    if !directives.contains("zenoh") {
        // Two warnings that say nothing about a bench: gossip is off on purpose, and a
        // session opens without waiting for its peers (`session::STARTUP_WAIT_MS`).
        directives.push_str(
            ",zenoh::net::routing::hat::peer=error,zenoh::net::runtime::orchestrator=error",
        );
    }
    tracing_subscriber::EnvFilter::builder()
        .parse(&directives)
        // A malformed RUST_LOG must not silence the services: keep what parses.
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::builder().parse_lossy(&directives))
}

/// A watch channel that turns true on SIGINT or SIGTERM (and stays true).
pub fn shutdown_on_signals() -> tokio::sync::watch::Receiver<bool> {
    let (tx, rx) = tokio::sync::watch::channel(false);
    tokio::spawn(async move {
        let ctrl_c = tokio::signal::ctrl_c();
        #[cfg(unix)]
        {
            let mut term =
                tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
                    .expect("SIGTERM handler");
            tokio::select! {
                _ = ctrl_c => {}
                _ = term.recv() => {}
            }
        }
        #[cfg(not(unix))]
        let _ = ctrl_c.await;
        let _ = tx.send(true);
    });
    rx
}

/// Waits (at most `timeout`) until no liveliness token matching `key` is up (give
/// [`Keys::alive_any`] for a process): the table and the
/// IMU stay until the navigation client has finished its report, so that a supervisor
/// that stops everything once one process exits (docker compose
/// `--exit-code-from`) never cuts the report short. Returns whether it is gone.
pub async fn wait_until_gone(
    session: &zenoh::Session,
    key: &str,
    timeout: std::time::Duration,
    shutdown: &tokio::sync::watch::Receiver<bool>,
) -> bool {
    let deadline = std::time::Instant::now() + timeout;
    loop {
        let mut present = false;
        if let Ok(replies) = session.liveliness().get(key).await {
            while let Ok(reply) = replies.recv_async().await {
                present |= reply.result().is_ok();
            }
        }
        if !present {
            return true;
        }
        if *shutdown.borrow() || std::time::Instant::now() > deadline {
            return false;
        }
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
}

/// The attachment a stream publisher puts on every message: its session's Zenoh id.
pub fn source_attachment(session: &zenoh::Session) -> Vec<u8> {
    session.zid().to_string().into_bytes()
}

/// Waits until every process in `names` has its liveliness token up.
pub async fn wait_for_peers(
    session: &zenoh::Session,
    keys: &crate::Keys,
    names: &[&str],
    timeout: std::time::Duration,
    shutdown: &tokio::sync::watch::Receiver<bool>,
) -> Result<bool, Vec<String>> {
    let deadline = std::time::Instant::now() + timeout;
    loop {
        let mut present = Vec::new();
        if let Ok(replies) = session.liveliness().get(keys.alive_all()).await {
            while let Ok(reply) = replies.recv_async().await {
                if let Ok(sample) = reply.result() {
                    present.push(sample.key_expr().as_str().to_string());
                }
            }
        }
        let missing: Vec<String> = names
            .iter()
            .filter(|n| {
                !present
                    .iter()
                    .any(|p| keys.alive_of(p).is_some_and(|(proc, _)| proc == **n))
            })
            .map(|n| n.to_string())
            .collect();
        if missing.is_empty() {
            return Ok(true);
        }
        if *shutdown.borrow() {
            return Ok(false);
        }
        if std::time::Instant::now() > deadline {
            return Err(missing);
        }
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
}

/// Whether a publisher has a matching subscriber, kept current by a matching listener.
/// A client session sends a put to its router only while it knows a subscriber behind
/// it (zenoh's write-side filtering), so a put made while the session knows none is
/// dropped without a trace; a stream that must be lossless holds its next message
/// until a subscriber is known again. The check is one atomic load.
pub struct MatchGate {
    matched: std::sync::Arc<std::sync::atomic::AtomicBool>,
    _listener: zenoh::matching::MatchingListener<()>,
}

/// Why a gated stream could not go on.
#[derive(Debug, thiserror::Error)]
pub enum GateError {
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error("no subscriber for {0} s")]
    NoSubscriber(f64),
    #[error("shut down while waiting for a subscriber")]
    Shutdown,
}

impl MatchGate {
    pub async fn new(publisher: &zenoh::pubsub::Publisher<'_>) -> Result<Self, GateError> {
        let zerr = |e: zenoh::Error| GateError::Zenoh(e.to_string());
        let matched = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let m = matched.clone();
        let listener = publisher
            .matching_listener()
            .callback(move |s| m.store(s.matching(), std::sync::atomic::Ordering::Release))
            .await
            .map_err(zerr)?;
        // The listener reports changes; the state at its start comes from the status.
        if publisher.matching_status().await.map_err(zerr)?.matching() {
            matched.store(true, std::sync::atomic::Ordering::Release);
        }
        Ok(Self {
            matched,
            _listener: listener,
        })
    }

    pub fn matched(&self) -> bool {
        self.matched.load(std::sync::atomic::Ordering::Acquire)
    }

    /// Returns at once when matched; otherwise waits (polling every millisecond) until
    /// matched, `timeout` or shutdown, and returns how long it waited.
    pub async fn wait(
        &self,
        timeout: std::time::Duration,
        shutdown: &tokio::sync::watch::Receiver<bool>,
    ) -> Result<std::time::Duration, GateError> {
        let t0 = std::time::Instant::now();
        while !self.matched() {
            if *shutdown.borrow() {
                return Err(GateError::Shutdown);
            }
            if t0.elapsed() > timeout {
                return Err(GateError::NoSubscriber(timeout.as_secs_f64()));
            }
            tokio::time::sleep(std::time::Duration::from_millis(1)).await;
        }
        Ok(t0.elapsed())
    }

    /// Waits (polling every 10 ms) until no subscriber matches any more, `timeout` or
    /// shutdown; returns whether the subscribers went. A stream's last publisher holds
    /// its session open this way until its consumers have taken everything: a session
    /// closed at once can drop what is still queued for them, and its vanished
    /// liveliness token ends their wait before the tail arrives.
    pub async fn wait_unmatched(
        &self,
        timeout: std::time::Duration,
        shutdown: &tokio::sync::watch::Receiver<bool>,
    ) -> bool {
        let t0 = std::time::Instant::now();
        while self.matched() {
            if *shutdown.borrow() || t0.elapsed() > timeout {
                return false;
            }
            tokio::time::sleep(std::time::Duration::from_millis(10)).await;
        }
        true
    }
}

/// How far before a deadline [`sleep_until_precise`] stops sleeping and spins: above
/// the kernel's timer slack (50 µs by default) plus a scheduler wake-up.
pub const SPIN_BEFORE_DEADLINE: std::time::Duration = std::time::Duration::from_micros(150);

/// Waits until `due` to within a few microseconds: the runtime's timer (1 ms
/// resolution) for most of the wait, then a thread sleep to [`SPIN_BEFORE_DEADLINE`]
/// short of it, then a spin. For realtime pacing, where a sample must leave at its
/// instant (hardware in the loop); it holds a core for the last microseconds of each
/// wait.
pub async fn sleep_until_precise(due: std::time::Instant) {
    let coarse = std::time::Duration::from_millis(2);
    if let Some(far) = due.checked_sub(coarse)
        && std::time::Instant::now() < far
    {
        tokio::time::sleep_until(far.into()).await;
    }
    let left = due.saturating_duration_since(std::time::Instant::now());
    if left > SPIN_BEFORE_DEADLINE {
        std::thread::sleep(left - SPIN_BEFORE_DEADLINE);
    }
    while std::time::Instant::now() < due {
        std::hint::spin_loop();
    }
}

/// The wall clock now, Unix ns (0 before 1970, saturating far ahead).
pub fn unix_now_ns() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX))
}
