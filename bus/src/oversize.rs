//! Messages Zenoh drops because they are larger than a session accepts
//! ([`crate::session::MAX_MESSAGE_BYTES`]), counted so that a run can report them.
//!
//! Zenoh drops such a message in its transport, before any key is known, and says so
//! only in a trace-level log line ("Defragmentation buffer full: … Capacity: …"). The
//! [`layer`] installed by [`crate::init_tracing`] listens to that one module at trace
//! level, whatever `RUST_LOG` says, and counts the lines; the driver hands new counts to
//! its core ([`sinsbench_cores::Event::Oversized`]). None of our services sends a
//! message that large (the driver refuses to), so every one counted came from a peer
//! that is not ours, on a key that cannot be known.

use std::fmt::Write as _;
use std::sync::atomic::{AtomicU64, Ordering};
use tracing::{Level, Metadata, Subscriber};
use tracing_subscriber::Layer;
use tracing_subscriber::filter::{FilterFn, LevelFilter};

static DROPPED: AtomicU64 = AtomicU64::new(0);

/// The module of Zenoh's transport whose log line reports a message dropped for size.
const RX_TARGET: &str = "zenoh_transport::unicast::universal::rx";
/// How that log line begins (zenoh-transport's `DefragBuffer::push`).
const DROPPED_FOR_SIZE: &str = "Defragmentation buffer full";

/// Messages this process's Zenoh sessions dropped for size so far.
pub fn dropped() -> u64 {
    DROPPED.load(Ordering::Relaxed)
}

fn watched(m: &Metadata<'_>) -> bool {
    m.is_event() && *m.level() == Level::TRACE && m.target() == RX_TARGET
}

/// The counting layer, filtered to the watched module alone (its own filter: the other
/// layers' filters, e.g. `RUST_LOG`, neither hide those lines from it nor are widened
/// by it).
pub fn layer<S>() -> impl Layer<S>
where
    S: Subscriber + for<'a> tracing_subscriber::registry::LookupSpan<'a>,
{
    Counter.with_filter(FilterFn::new(watched).with_max_level_hint(LevelFilter::TRACE))
}

struct Counter;

impl<S: Subscriber> Layer<S> for Counter {
    fn on_event(&self, event: &tracing::Event<'_>, _: tracing_subscriber::layer::Context<'_, S>) {
        let mut v = Prefix::default();
        event.record(&mut v);
        if v.matched == Some(true) {
            DROPPED.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// Whether an event's message begins with [`DROPPED_FOR_SIZE`], decided from its first
/// bytes without keeping the rest.
#[derive(Default)]
struct Prefix {
    seen: usize,
    matched: Option<bool>,
}

impl std::fmt::Write for Prefix {
    fn write_str(&mut self, s: &str) -> std::fmt::Result {
        if self.matched.is_some() {
            // Decided: stop formatting.
            return Err(std::fmt::Error);
        }
        let want = &DROPPED_FOR_SIZE.as_bytes()[self.seen..];
        let n = want.len().min(s.len());
        if s.as_bytes()[..n] != want[..n] {
            self.matched = Some(false);
        } else {
            self.seen += n;
            if self.seen == DROPPED_FOR_SIZE.len() {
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

#[cfg(test)]
mod tests {
    use super::*;

    fn matches(parts: &[&str]) -> bool {
        let mut p = Prefix::default();
        for s in parts {
            if p.write_str(s).is_err() {
                break;
            }
        }
        p.matched == Some(true)
    }

    #[test]
    fn only_the_dropped_for_size_line_is_counted() {
        assert!(matches(&[
            "Defragmentation buffer full: 73400320 bytes. Capacity: 67108864."
        ]));
        assert!(matches(&["Defrag", "mentation buffer full", ": 1 bytes"]));
        assert!(!matches(&[
            "Defragmentation SN error: expected SN 3, received 4"
        ]));
        assert!(!matches(&["Defrag"]));
        assert!(!matches(&["Transport: x. Defragmentation error."]));
    }

    #[test]
    fn the_layer_counts_the_line_in_zenohs_module_only() {
        use tracing_subscriber::layer::SubscriberExt;
        let subscriber = tracing_subscriber::registry().with(layer());
        let before = dropped();
        tracing::subscriber::with_default(subscriber, || {
            tracing::trace!(target: "zenoh_transport::unicast::universal::rx", "{}",
                "Defragmentation buffer full: 73400320 bytes. Capacity: 67108864.");
            tracing::trace!(target: "zenoh_transport::unicast::universal::rx",
                "Transport: x. Defragmentation error.");
            tracing::trace!(target: "elsewhere", "Defragmentation buffer full: 1 bytes.");
            tracing::debug!(target: "zenoh_transport::unicast::universal::rx",
                "Defragmentation buffer full: 1 bytes.");
        });
        assert_eq!(dropped() - before, 1);
    }
}
