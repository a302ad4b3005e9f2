//! What Zenoh's transport drops before any key is known, counted so that a run can
//! report it and say it when it happens:
//!
//! - messages larger than a session accepts ([`crate::session::MAX_MESSAGE_BYTES`]):
//!   a trace-level line "Defragmentation buffer full: … Capacity: …" in the receiving
//!   module ([`dropped_for_size`]);
//! - incoming connections that did not complete Zenoh's handshake within the accept
//!   timeout (idle or half-open: a debug-level line "Failed to accept link before
//!   deadline", [`handshakes_timed_out`]), and those closed at once because the accept
//!   limit of connections in their handshake was reached (a trace-level line "Closing
//!   link for preventing potential DoS", [`links_refused`]).
//!
//! The [`layer`] installed by [`crate::init_tracing`] listens to those two modules at
//! those levels, whatever `RUST_LOG` says, and counts the lines; the driver logs new
//! counts and hands the dropped messages to its core
//! ([`sinsbench_cores::Event::Oversized`]). None of our services sends a message that
//! large (the driver refuses to), so every one counted came from a peer that is not
//! ours, on a key that cannot be known.

use std::fmt::Write as _;
use std::sync::atomic::{AtomicU64, Ordering};
use tracing::{Level, Metadata, Subscriber};
use tracing_subscriber::Layer;
use tracing_subscriber::filter::{FilterFn, LevelFilter};

/// A log line of Zenoh's transport that is counted: its module, level, how its
/// message begins (zenoh-transport 1.x), and the count.
struct Watched {
    target: &'static str,
    level: Level,
    prefix: &'static str,
    count: AtomicU64,
}

static WATCHED: [Watched; 3] = [
    // `DefragBuffer::push`.
    Watched {
        target: "zenoh_transport::unicast::universal::rx",
        level: Level::TRACE,
        prefix: "Defragmentation buffer full",
        count: AtomicU64::new(0),
    },
    // `TransportManager::handle_new_link_unicast`, the accept timeout.
    Watched {
        target: "zenoh_transport::unicast::manager",
        level: Level::DEBUG,
        prefix: "Failed to accept link before deadline",
        count: AtomicU64::new(0),
    },
    // The same, the limit of links in their handshake (`accept_pending`).
    Watched {
        target: "zenoh_transport::unicast::manager",
        level: Level::TRACE,
        prefix: "Closing link for preventing potential DoS",
        count: AtomicU64::new(0),
    },
];

/// Messages this process's Zenoh sessions dropped for size so far.
pub fn dropped_for_size() -> u64 {
    WATCHED[0].count.load(Ordering::Relaxed)
}

/// Incoming connections dropped so far because they did not complete Zenoh's
/// handshake within the accept timeout.
pub fn handshakes_timed_out() -> u64 {
    WATCHED[1].count.load(Ordering::Relaxed)
}

/// Incoming connections closed at once so far because as many as the accept limit
/// were in their handshake already.
pub fn links_refused() -> u64 {
    WATCHED[2].count.load(Ordering::Relaxed)
}

fn watched(m: &Metadata<'_>) -> bool {
    m.is_event()
        && WATCHED
            .iter()
            .any(|w| *m.level() == w.level && m.target() == w.target)
}

/// The counting layer, filtered to the watched modules and levels alone (its own
/// filter: the other layers' filters, e.g. `RUST_LOG`, neither hide those lines from
/// it nor are widened by it).
pub fn layer<S>() -> impl Layer<S>
where
    S: Subscriber + for<'a> tracing_subscriber::registry::LookupSpan<'a>,
{
    Counter.with_filter(FilterFn::new(watched).with_max_level_hint(LevelFilter::TRACE))
}

struct Counter;

impl<S: Subscriber> Layer<S> for Counter {
    fn on_event(&self, event: &tracing::Event<'_>, _: tracing_subscriber::layer::Context<'_, S>) {
        let m = event.metadata();
        for w in &WATCHED {
            if *m.level() != w.level || m.target() != w.target {
                continue;
            }
            let mut v = Prefix::new(w.prefix);
            event.record(&mut v);
            if v.matched == Some(true) {
                w.count.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

/// Whether an event's message begins with `want`, decided from its first bytes
/// without keeping the rest.
struct Prefix {
    want: &'static str,
    seen: usize,
    matched: Option<bool>,
}

impl Prefix {
    fn new(want: &'static str) -> Self {
        Self {
            want,
            seen: 0,
            matched: None,
        }
    }
}

impl std::fmt::Write for Prefix {
    fn write_str(&mut self, s: &str) -> std::fmt::Result {
        if self.matched.is_some() {
            // Decided: stop formatting.
            return Err(std::fmt::Error);
        }
        let want = &self.want.as_bytes()[self.seen..];
        let n = want.len().min(s.len());
        if s.as_bytes()[..n] != want[..n] {
            self.matched = Some(false);
        } else {
            self.seen += n;
            if self.seen == self.want.len() {
                self.matched = Some(true);
            }
        }
        Ok(())
    }
}

impl tracing::field::Visit for Prefix {
    fn record_debug(&mut self, field: &tracing::field::Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" && self.matched.is_none() {
            let _ = write!(self, "{value:?}");
            if self.matched.is_none() {
                self.matched = Some(false);
            }
        }
    }
}
