//! The back-pressured inbox between a Zenoh subscription callback and a service's loop:
//! a callback that finds it full waits (bounded) for the loop to empty it, so a fast
//! publisher's transport is held back instead of messages being lost; a loop that does
//! not empty it for [`MAX_TRUTH_WAIT`] is stalled or gone, and later messages are
//! dropped and counted without waiting, until it empties the inbox again.
//!
//! The waiting is IO (a thread blocked on a condition variable), so it lives here and
//! not in the stream pipeline, which receives what the inbox held.

use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

/// The longest a truth callback waits for room in the inbox.
pub const MAX_TRUTH_WAIT: Duration = Duration::from_secs(2);

/// Bytes of payload an inbox holds, at most (one message always fits): its count alone
/// would let messages of the largest size a peer may send fill gigabytes.
pub const MAX_INBOX_BYTES: usize = 64 << 20;

/// A message's payload and the source id it carried.
pub type Raw = (Vec<u8>, Option<Vec<u8>>);

/// A bounded, back-pressured inbox of raw messages (cloned handles share it).
#[derive(Clone)]
pub struct TruthInbox {
    shared: Arc<Shared>,
}

struct Shared {
    queue: Mutex<State>,
    emptied: Condvar,
    capacity: usize,
    max_wait: Duration,
}

#[derive(Default)]
struct State {
    messages: Vec<Raw>,
    /// Bytes of payload held.
    bytes: usize,
    /// Messages dropped since the last [`TruthInbox::take`].
    dropped: u64,
    /// A wait timed out and the inbox has not been emptied since: do not wait again.
    stalled: bool,
    /// Nobody will empty it: callbacks stop waiting.
    closed: bool,
}

impl TruthInbox {
    /// An inbox of at most `capacity` messages whose callbacks wait at most `max_wait`.
    pub fn new(capacity: usize, max_wait: Duration) -> Self {
        Self {
            shared: Arc::new(Shared {
                queue: Mutex::new(State::default()),
                emptied: Condvar::new(),
                capacity,
                max_wait,
            }),
        }
    }

    /// A message from a callback. With the inbox full it waits (at most `max_wait`)
    /// for the loop to empty it; a message that still finds no room is dropped and
    /// counted.
    pub fn push(&self, payload: Vec<u8>, source: Option<Vec<u8>>) {
        let sh = &*self.shared;
        let n = payload.len();
        let full = |q: &State| {
            q.messages.len() >= sh.capacity
                || (q.bytes > 0 && q.bytes.saturating_add(n) > MAX_INBOX_BYTES)
        };
        let mut q = sh.queue.lock().unwrap_or_else(|e| e.into_inner());
        if full(&q) && !q.stalled && !q.closed {
            let (guard, wait) = sh
                .emptied
                .wait_timeout_while(q, sh.max_wait, |q| full(q) && !q.closed)
                .unwrap_or_else(|e| e.into_inner());
            q = guard;
            if wait.timed_out() {
                q.stalled = true;
            }
        }
        if !full(&q) {
            q.bytes += n;
            q.messages.push((payload, source));
        } else {
            q.dropped += 1;
        }
    }

    /// What the callbacks put in since the last call and how many they dropped (and
    /// wakes a waiting one).
    pub fn take(&self) -> (Vec<Raw>, u64) {
        let mut q = self.shared.queue.lock().unwrap_or_else(|e| e.into_inner());
        q.stalled = false;
        q.bytes = 0;
        let out = (
            std::mem::take(&mut q.messages),
            std::mem::take(&mut q.dropped),
        );
        drop(q);
        self.shared.emptied.notify_all();
        out
    }

    /// Nobody will empty the inbox any more: callbacks stop waiting.
    pub fn close(&self) {
        let mut q = self.shared.queue.lock().unwrap_or_else(|e| e.into_inner());
        q.closed = true;
        drop(q);
        self.shared.emptied.notify_all();
    }
}
