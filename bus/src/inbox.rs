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

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    fn msg(k: u8) -> Vec<u8> {
        vec![k]
    }

    #[test]
    fn a_full_inbox_holds_the_sender_until_it_is_emptied_and_loses_nothing() {
        let inbox = TruthInbox::new(100, Duration::from_secs(60));
        for k in 0..100 {
            inbox.push(msg(k), None);
        }
        // One more, from another thread (a Zenoh callback): it waits for room (the
        // bound is a minute, so only the take below can release it), and whether it
        // came before the take or after, nothing is lost.
        let other = inbox.clone();
        let sender = std::thread::spawn(move || other.push(msg(255), None));
        let (first, dropped) = inbox.take();
        sender.join().unwrap();
        assert_eq!((first.len(), dropped), (100, 0));
        let (second, dropped) = inbox.take();
        assert_eq!((second, dropped), (vec![(msg(255), None)], 0));
    }

    #[test]
    fn an_inbox_holds_at_most_its_bytes_but_always_one_message() {
        let inbox = TruthInbox::new(100, Duration::from_millis(20));
        inbox.push(vec![0; MAX_INBOX_BYTES + 1], None);
        inbox.push(vec![1], None);
        let (kept, dropped) = inbox.take();
        assert_eq!((kept.len(), dropped), (1, 1));
        inbox.push(vec![0; MAX_INBOX_BYTES / 2], None);
        inbox.push(vec![0; MAX_INBOX_BYTES / 2], None);
        inbox.push(vec![2], None);
        assert_eq!(inbox.take().1, 1);
    }

    #[test]
    fn a_stalled_or_closed_inbox_drops_and_counts_without_waiting_again() {
        let wait = Duration::from_millis(50);
        let inbox = TruthInbox::new(10, wait);
        for k in 0..10 {
            inbox.push(msg(k), None);
        }
        // Nobody empties it: the first extra message waits `wait` (the lower bound is
        // checked; the later ones do not wait, or 100 of them would take 5 s), and
        // all are counted.
        let t0 = Instant::now();
        for k in 0..100 {
            inbox.push(msg(k), None);
        }
        assert!(t0.elapsed() >= wait);
        let (kept, dropped) = inbox.take();
        assert_eq!((kept.len(), dropped), (10, 100));
        // Emptied: it waits again when full; closed: never.
        for k in 0..10 {
            inbox.push(msg(k), None);
        }
        inbox.close();
        inbox.push(msg(0), None);
        assert_eq!(inbox.take().1, 1);
    }
}
