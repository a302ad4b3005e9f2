//! Credit-paced streams: a publisher that knows how far each required consumer has
//! taken its stream never has more than a window of it in flight, so it can publish
//! without blocking (Zenoh's drop policy) and a subscriber that is not required — one
//! that reads slowly or never — loses its own messages instead of holding the run
//! (docs/protocol.md#flow).
//!
//! - The consumer ([`FlowReport`]) says where its streams stand (a `StreamPosition`
//!   without the plan) on `flow/{process}`, signed as its own session: once before its
//!   token, then every [`REPORT_BYTES`] of stream taken, and at each tick while its
//!   position moved.
//! - The publisher ([`FlowGate`]) takes those reports only from the announced session
//!   of each required consumer (`alive/{process}/{zid}`), never past what it has
//!   published; once every required consumer reports, it publishes with the drop
//!   policy, holding each message until it fits in the window beside what the slowest
//!   of them has not taken yet. The window is half of the publisher's own transmission
//!   queue in bytes, so what is in flight fits in the queue: nothing is dropped towards
//!   a consumer that reports. This holds for messages Zenoh batches, so the paced
//!   streams never use its express flag (an express message takes a whole batch of the
//!   queue). A required consumer that does not report (a foreign navigator) keeps the
//!   blocking policy for the whole stream.

use prost::Message;
use sinsbench_proto::keys::Keys;
use sinsbench_proto::v1;
use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::time::Duration;

/// A consumer reports after taking this much of a stream (bytes of payload, each
/// message counted with [`MESSAGE_OVERHEAD`]): a quarter of the smallest window
/// ([`MIN_WINDOW_BYTES`]), so that a report always comes before the publisher has to
/// wait for it.
pub const REPORT_BYTES: u64 = 16 * 1024;

/// What one message costs on the wire beyond its payload, at most as counted here
/// (key, attachment with its tag, Zenoh's framing).
pub const MESSAGE_OVERHEAD: u64 = 256;

/// The smallest window a publisher uses (bytes): Zenoh's default transmission queue
/// (two batches of 64 KiB), halved.
pub const MIN_WINDOW_BYTES: u64 = 64 * 1024;

/// A flow report's payload is at most this long: a `StreamPosition` without a plan
/// (a longer one is refused undecoded).
pub const MAX_REPORT_BYTES: usize = 128;

/// Published messages a gate remembers while no consumer reports (the oldest are
/// forgotten, counted as a full window in flight).
pub const MAX_TRACKED: usize = 1 << 16;

/// How long a publisher is held by the window before it names the consumer it waits
/// for.
pub const HELD_WARN: Duration = Duration::from_secs(2);

/// Which stream a gate paces, and so which field of a report it reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stream {
    /// The IMU batches: the next sample index the consumer expects.
    Batches,
    /// The truth: the truth messages the consumer has received.
    Truth,
}

impl Stream {
    fn mark(self, p: &v1::StreamPosition) -> u64 {
        match self {
            Stream::Batches => p.next_index,
            Stream::Truth => p.truth_received,
        }
    }
}

/// The consumer's side: when to report where its streams stand.
#[derive(Debug, Default)]
pub struct FlowReport {
    unreported_bytes: u64,
    last: Option<(u64, u64, u64)>,
}

impl FlowReport {
    /// A message of `payload_len` bytes was taken from a paced stream.
    pub fn consumed(&mut self, payload_len: usize) {
        self.unreported_bytes = self
            .unreported_bytes
            .saturating_add(payload_len as u64 + MESSAGE_OVERHEAD);
    }

    /// The report to publish now, if one is due: the first one, one after
    /// [`REPORT_BYTES`] taken, or (`tick`) one whenever the position moved since the
    /// last.
    pub fn due(&mut self, position: &v1::StreamPosition, tick: bool) -> Option<Vec<u8>> {
        let mark = (
            position.next_seq,
            position.next_index,
            position.truth_received,
        );
        let moved = self.last != Some(mark);
        let due = self.last.is_none() || (moved && (tick || self.unreported_bytes >= REPORT_BYTES));
        if !due {
            return None;
        }
        self.last = Some(mark);
        self.unreported_bytes = 0;
        let report = v1::StreamPosition {
            plan: None,
            ..position.clone()
        };
        Some(report.encode_to_vec())
    }
}

/// Where one required consumer stands, as its announced session reported.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Standing {
    pub process: String,
    pub zid: String,
    pub mark: u64,
}

/// The publisher's side: which required consumers report, how much of the stream is
/// in flight, and whether the next message may leave.
#[derive(Debug)]
pub struct FlowGate {
    keys: Keys,
    stream: Stream,
    consumers: Vec<String>,
    window_bytes: u64,
    standings: BTreeMap<String, Standing>,
    /// Published messages the slowest consumer has not taken: (end mark, bytes).
    in_flight: VecDeque<(u64, u64)>,
    in_flight_bytes: u64,
    /// Messages forgotten while no consumer reported.
    forgotten: bool,
    published_mark: u64,
    held_since: Option<Duration>,
    warned: bool,
    /// Flow reports that were not taken (another session, past the stream, malformed).
    pub refused: u64,
    /// The first of them, and why.
    pub first_refused: Option<String>,
    /// How long the window held the publisher, in all.
    pub held: Duration,
}

impl FlowGate {
    /// A gate for `stream`, whose required consumers are `consumers`, with a window of
    /// `window_bytes` (at least [`MIN_WINDOW_BYTES`]); the stream starts at `mark`.
    pub fn new(
        keys: &Keys,
        stream: Stream,
        consumers: &[String],
        window_bytes: u64,
        mark: u64,
    ) -> Self {
        Self {
            keys: keys.clone(),
            stream,
            consumers: consumers.to_vec(),
            window_bytes: window_bytes.max(MIN_WINDOW_BYTES),
            standings: BTreeMap::new(),
            in_flight: VecDeque::new(),
            in_flight_bytes: 0,
            forgotten: false,
            published_mark: mark,
            held_since: None,
            warned: false,
            refused: 0,
            first_refused: None,
            held: Duration::ZERO,
        }
    }

    /// The stream (re)starts at `mark` (a resumed publisher: nothing of it is in flight).
    pub fn restart_at(&mut self, mark: u64) {
        self.published_mark = mark;
        self.in_flight.clear();
        self.in_flight_bytes = 0;
        self.forgotten = false;
    }

    fn refuse(&mut self, why: String) {
        self.refused += 1;
        if self.first_refused.is_none() {
            tracing::warn!("ignored a flow report: {why}");
            self.first_refused = Some(why);
        }
    }

    /// A message on `flow/*`: taken when it comes from the announced session of a
    /// required consumer (its token `alive/{process}/{zid}` is in `tokens`), decodes,
    /// and stands within what was published.
    pub fn on_report(
        &mut self,
        key: &str,
        payload: &[u8],
        source: Option<&[u8]>,
        tokens: &BTreeSet<String>,
    ) {
        let (process, zid, p) =
            match accept_report(&self.keys, &self.consumers, key, payload, source, tokens) {
                Ok(r) => r,
                Err(why) => return self.refuse(why),
            };
        let mark = self.stream.mark(&p);
        if mark > self.published_mark {
            return self.refuse(format!(
                "a report from {process} at {mark}, past the stream's {}",
                self.published_mark
            ));
        }
        stand(&mut self.standings, process, zid, mark);
        self.release();
    }

    /// A token came or went: a consumer's session that went no longer paces.
    pub fn on_alive(&mut self, key: &str, put: bool) {
        if put {
            return;
        }
        if let Some((process, Some(zid))) = self.keys.alive_of(key)
            && self.standings.get(process).is_some_and(|s| s.zid == zid)
        {
            self.standings.remove(process);
        }
    }

    /// Whether every required consumer reports (then the stream is paced here and may
    /// be published without blocking).
    pub fn paced(&self) -> bool {
        !self.consumers.is_empty()
            && self
                .consumers
                .iter()
                .all(|c| self.standings.contains_key(c))
    }

    /// The slowest reporting consumer.
    pub fn slowest(&self) -> Option<&Standing> {
        self.standings.values().min_by_key(|s| s.mark)
    }

    fn release(&mut self) {
        let Some(min) = self.slowest().map(|s| s.mark) else {
            return;
        };
        while let Some(&(end, bytes)) = self.in_flight.front() {
            if end > min {
                break;
            }
            self.in_flight.pop_front();
            self.in_flight_bytes -= bytes;
        }
        if self.in_flight.is_empty() {
            self.forgotten = false;
        }
    }

    /// Whether a message of `payload_len` bytes may leave at `now`: always when the
    /// stream is not paced (it blocks instead); else when it fits in the window beside
    /// what is in flight (a message alone always goes).
    pub fn admits(&mut self, now: Duration, payload_len: usize) -> bool {
        let bytes = payload_len as u64 + MESSAGE_OVERHEAD;
        let in_flight = if self.forgotten {
            self.window_bytes
        } else {
            self.in_flight_bytes
        };
        let ok = !self.paced() || in_flight == 0 || in_flight + bytes <= self.window_bytes;
        match (ok, self.held_since) {
            (true, Some(since)) => {
                self.held += now.saturating_sub(since);
                self.held_since = None;
                self.warned = false;
            }
            (false, None) => self.held_since = Some(now),
            (false, Some(since)) if !self.warned && now.saturating_sub(since) >= HELD_WARN => {
                self.warned = true;
                if let Some(s) = self.slowest() {
                    tracing::warn!(
                        "held {:.1} s by {} (session {}), which has taken the stream to {} of {}",
                        now.saturating_sub(since).as_secs_f64(),
                        s.process,
                        s.zid,
                        s.mark,
                        self.published_mark
                    );
                }
            }
            _ => {}
        }
        ok
    }

    /// When a held publisher should look again (to name what holds it).
    pub fn recheck_at(&self) -> Option<Duration> {
        self.held_since
            .filter(|_| !self.warned)
            .map(|s| s + HELD_WARN)
    }

    /// A message of `payload_len` bytes left, taking the stream to `end_mark`.
    pub fn published(&mut self, end_mark: u64, payload_len: usize) {
        let bytes = payload_len as u64 + MESSAGE_OVERHEAD;
        self.published_mark = end_mark;
        self.in_flight.push_back((end_mark, bytes));
        self.in_flight_bytes += bytes;
        if self.in_flight.len() > MAX_TRACKED
            && let Some((_, b)) = self.in_flight.pop_front()
        {
            self.in_flight_bytes -= b;
            self.forgotten = true;
        }
    }
}

/// A flow report on `key` taken apart: the required consumer it is for (one of
/// `consumers`, from the key), its announced session (the report's source, whose token
/// `alive/{process}/{zid}` is in `tokens`) and its position (at most
/// [`MAX_REPORT_BYTES`], decoded only then). `Err` says why it is not taken.
fn accept_report(
    keys: &Keys,
    consumers: &[String],
    key: &str,
    payload: &[u8],
    source: Option<&[u8]>,
    tokens: &BTreeSet<String>,
) -> Result<(String, String, v1::StreamPosition), String> {
    let Some(process) = keys
        .relative(key)
        .and_then(|r| r.strip_prefix("flow/"))
        .map(str::to_string)
    else {
        return Err(format!("a report on {key}, not a flow key of the run"));
    };
    if !consumers.contains(&process) {
        return Err(format!("a report for {process}, not a required consumer"));
    }
    let zid = source.map(|s| String::from_utf8_lossy(s).into_owned());
    let Some(zid) = zid.filter(|z| tokens.contains(&keys.alive_source(&process, z))) else {
        let from = source.map_or_else(
            || "an unnamed session".to_string(),
            |s| sinsbench_stream::quoted(&String::from_utf8_lossy(s)),
        );
        return Err(format!(
            "a report for {process} from {from}, which holds no token of it"
        ));
    };
    if payload.len() > MAX_REPORT_BYTES {
        return Err(format!(
            "a report of {} bytes from {process} (at most {MAX_REPORT_BYTES})",
            payload.len()
        ));
    }
    let p = v1::StreamPosition::decode(payload)
        .map_err(|e| format!("a report from {process} that does not decode: {e}"))?;
    Ok((process, zid, p))
}

/// `process`'s standing moves to `mark` (never back, unless a new session took over:
/// a restarted consumer stands where it says).
fn stand(standings: &mut BTreeMap<String, Standing>, process: String, zid: String, mark: u64) {
    let s = standings.entry(process.clone()).or_insert(Standing {
        process,
        zid: zid.clone(),
        mark,
    });
    if s.zid != zid {
        s.zid = zid;
        s.mark = mark;
    }
    s.mark = s.mark.max(mark);
}

/// A required consumer that holds the IMU's stream back, as another consumer sees it
/// (docs/protocol.md#flow): the publisher keeps no more than a window ahead of the
/// slowest required consumer's report, so when the stream falls silent at a consumer
/// that has taken all of it, a required consumer whose report stands behind, or that
/// is up and never reported (then the IMU's puts to it block), is what holds it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Holder {
    pub process: String,
    pub zid: String,
    /// The next sample index its last report gave; `None`: it never reported.
    pub next_index: Option<u64>,
}

/// The flow reports of the other required consumers, as a consumer (nav-client) reads
/// them, to name which of them holds the stream when it falls silent.
#[derive(Debug)]
pub struct FlowWatch {
    keys: Keys,
    consumers: Vec<String>,
    standings: BTreeMap<String, Standing>,
    /// A report was not taken and said so (the first only: a flood stays one line).
    warned: bool,
}

impl FlowWatch {
    /// A watch of `consumers` (the run's required consumers but `own`).
    pub fn new(keys: &Keys, consumers: &[String], own: &str) -> Self {
        Self {
            keys: keys.clone(),
            consumers: consumers.iter().filter(|c| *c != own).cloned().collect(),
            standings: BTreeMap::new(),
            warned: false,
        }
    }

    /// A message on `flow/*`, taken as [`FlowGate::on_report`] takes one (from the
    /// announced session of a required consumer, decoded within its bound); the first
    /// one not taken is said in the log.
    pub fn on_report(
        &mut self,
        key: &str,
        payload: &[u8],
        source: Option<&[u8]>,
        tokens: &BTreeSet<String>,
    ) {
        match accept_report(&self.keys, &self.consumers, key, payload, source, tokens) {
            Ok((process, zid, p)) => stand(&mut self.standings, process, zid, p.next_index),
            Err(why) if !self.warned => {
                self.warned = true;
                tracing::warn!("ignored a flow report: {why}");
            }
            Err(_) => {}
        }
    }

    /// What holds a stream that this consumer has taken to `next_index`: the required
    /// consumer up now (its token in `tokens`) whose report stands furthest behind, or
    /// one up that never reported; `None` when every one is level with us (the
    /// silence is then not theirs).
    pub fn holder(&self, tokens: &BTreeSet<String>, next_index: u64) -> Option<Holder> {
        let up = |process: &str| {
            tokens.iter().find_map(|t| match self.keys.alive_of(t) {
                Some((p, Some(z))) if p == process => Some(z.to_string()),
                _ => None,
            })
        };
        let mut behind: Option<Holder> = None;
        for c in &self.consumers {
            let Some(zid) = up(c) else { continue };
            let standing = self.standings.get(c).filter(|s| s.zid == zid);
            let next = standing.map(|s| s.mark);
            if next.is_some_and(|n| n >= next_index) {
                continue;
            }
            let worse = match (&behind, next) {
                (None, _) => true,
                (Some(b), None) => b.next_index.is_some(),
                (Some(b), Some(n)) => b.next_index.is_some_and(|m| n < m),
            };
            if worse {
                behind = Some(Holder {
                    process: c.clone(),
                    zid,
                    next_index: next,
                });
            }
        }
        behind
    }
}

/// The window of a publisher whose Zenoh transmission queue holds `queue_batches`
/// batches of `batch_bytes`: half of it (a message takes at most two batches' worth
/// of room only when it is just over half a batch, so half the queue always holds
/// what is in flight), at least [`MIN_WINDOW_BYTES`].
pub fn window_bytes(queue_batches: u64, batch_bytes: u64) -> u64 {
    (queue_batches.saturating_mul(batch_bytes) / 2).max(MIN_WINDOW_BYTES)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn keys() -> Keys {
        Keys::new("t", "r").unwrap()
    }

    fn report(next_index: u64) -> Vec<u8> {
        v1::StreamPosition {
            process: "nav-client".into(),
            next_seq: 0,
            next_index,
            truth_received: 0,
            plan: None,
        }
        .encode_to_vec()
    }

    fn tokens(zids: &[&str]) -> BTreeSet<String> {
        zids.iter()
            .map(|z| keys().alive_source("nav-client", z))
            .collect()
    }

    fn gate() -> FlowGate {
        FlowGate::new(
            &keys(),
            Stream::Batches,
            &["nav-client".to_string()],
            MIN_WINDOW_BYTES,
            1,
        )
    }

    #[test]
    fn a_consumer_reports_first_then_after_enough_of_the_stream_or_at_a_tick() {
        let mut r = FlowReport::default();
        let mut p = v1::StreamPosition::default();
        assert!(r.due(&p, false).is_some(), "the first report");
        assert!(r.due(&p, true).is_none(), "nothing moved");
        p.next_index = 101;
        r.consumed(1000);
        assert!(r.due(&p, false).is_none(), "too little taken");
        assert!(r.due(&p, true).is_some(), "the tick reports a move");
        for _ in 0..13 {
            r.consumed(1024);
        }
        p.next_index = 901;
        let bytes = r.due(&p, false).expect("a report after REPORT_BYTES");
        assert!(bytes.len() <= MAX_REPORT_BYTES);
    }

    #[test]
    fn the_window_holds_the_publisher_until_the_slowest_consumer_reports() {
        let mut g = gate();
        let t = Duration::ZERO;
        // Unpaced: everything goes (on the blocking publisher).
        assert!(!g.paced() && g.admits(t, 1 << 20));
        g.on_report(
            "t/r/flow/nav-client",
            &report(1),
            Some(b"aa"),
            &tokens(&["aa"]),
        );
        assert!(g.paced());
        // 8 KiB messages (+256 B overhead each): seven fit in 64 KiB, the eighth waits.
        let mut mark = 1;
        for _ in 0..7 {
            assert!(g.admits(t, 8192));
            mark += 100;
            g.published(mark, 8192);
        }
        assert!(!g.admits(t, 8192));
        assert_eq!(g.recheck_at(), Some(HELD_WARN));
        // The consumer took the first two: two more fit.
        g.on_report(
            "t/r/flow/nav-client",
            &report(201),
            Some(b"aa"),
            &tokens(&["aa"]),
        );
        assert!(g.admits(Duration::from_secs(1), 8192));
        assert_eq!(g.held, Duration::from_secs(1));
        // Its token went: unpaced again (the blocking publisher takes over).
        g.on_alive(&keys().alive_source("nav-client", "aa"), false);
        assert!(!g.paced());
    }

    #[test]
    fn reports_from_other_sessions_or_past_the_stream_are_refused() {
        let mut g = gate();
        let k = "t/r/flow/nav-client";
        g.on_report(k, &report(1), Some(b"bb"), &tokens(&["aa"]));
        g.on_report(k, &report(1), None, &tokens(&["aa"]));
        g.on_report("t/r/flow/other", &report(1), Some(b"aa"), &tokens(&["aa"]));
        g.on_report(k, &report(2), Some(b"aa"), &tokens(&["aa"]));
        g.on_report(k, &[0xff; 200], Some(b"aa"), &tokens(&["aa"]));
        g.on_report(k, &[0xff, 0xff], Some(b"aa"), &tokens(&["aa"]));
        assert_eq!(g.refused, 6);
        assert!(!g.paced());
        assert!(g.first_refused.unwrap().contains("holds no token"));
    }

    #[test]
    fn a_stream_published_while_unpaced_counts_in_flight_once_paced() {
        let mut g = gate();
        let mut mark = 1;
        for _ in 0..MAX_TRACKED + 5 {
            mark += 1;
            g.published(mark, 10);
        }
        g.on_report(
            "t/r/flow/nav-client",
            &report(1),
            Some(b"aa"),
            &tokens(&["aa"]),
        );
        // Forgotten messages count as a full window: the consumer must catch up first.
        assert!(!g.admits(Duration::ZERO, 10));
        g.on_report(
            "t/r/flow/nav-client",
            &report(mark),
            Some(b"aa"),
            &tokens(&["aa"]),
        );
        assert!(g.admits(Duration::ZERO, 10));
    }

    #[test]
    fn the_window_is_half_the_queue_and_never_below_the_minimum() {
        assert_eq!(window_bytes(16, 65_535), 524_280);
        assert_eq!(window_bytes(2, 65_535), MIN_WINDOW_BYTES);
        assert_eq!(window_bytes(0, 0), MIN_WINDOW_BYTES);
    }
}
