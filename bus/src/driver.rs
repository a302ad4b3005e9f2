//! The one IO driver of the services: runs any sans-IO core
//! ([`sinsbench_cores::Core`]) over a Zenoh session. It declares what the core's
//! [`Wiring`] lists, feeds it every message, liveliness change, match, query and reply
//! with the time, and carries out its steps: puts (every result goes back to the core:
//! a failed put is an [`Event::PutFailed`] with its cause), replies, gets, tokens, and
//! the waits (precise ones spin their last microseconds, for realtime pacing).
//!
//! Liveliness changes, matches, queries and replies come through one queue, first at
//! every step; each [`SubKind::Queue`] subscription has a bounded queue of its own,
//! read in the wiring's order and only while the core takes it ([`Core::accepts`]): a
//! full queue holds its publisher's transport back, so nothing is dropped; an
//! [`SubKind::Inbox`] subscription has its own back-pressured inbox ([`TruthInbox`]).
//! Signals arrive as [`Event::Shutdown`]; what the core does then is its own rule.

use crate::inbox::{MAX_TRUTH_WAIT, TruthInbox};
use sinsbench_cores::{
    Action, Congestion, Core, Deadline, Event, Id, Now, Reply, Step, SubKind, Wiring,
};
use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Instant;
use tokio::sync::{Notify, watch};
use zenoh::qos::CongestionControl;
use zenoh::query::Query;
use zenoh::sample::{Sample, SampleKind};

/// Liveliness changes, matches, queries and replies waiting for the core, at most
/// (then their callbacks wait).
pub const QUEUE: usize = 1024;

/// Messages a subscription's queue holds, at most (then its callback waits:
/// back-pressure).
pub const SUB_QUEUE: usize = 256;

/// Bytes of payload a subscription's queue holds, at most (one message always fits):
/// counted in messages alone, [`SUB_QUEUE`] messages of the largest size a peer may
/// send ([`crate::session::MAX_MESSAGE_BYTES`]) would be 16 GiB.
pub const SUB_QUEUE_BYTES: usize = 64 << 20;

/// The most messages read from one subscription's queue at each step: a flood in is
/// taken a few messages at a time, between the puts they cause (a core that has many
/// puts waiting takes no more, [`Core::accepts`], and the flood waits in its queue).
pub const FEED_CHUNK: usize = 8;

/// Messages an inbox subscription holds, at most.
pub const INBOX: usize = sinsbench_stream::MAX_TRUTH_INBOX;

/// Replies to one get, at most (the rest are not read).
pub const MAX_REPLIES: usize = 1024;

/// How often a waiting core's unmatched publishers are looked at again: a match their
/// listener did not report is then told to the core all the same.
pub const MATCH_RECHECK: std::time::Duration = std::time::Duration::from_millis(250);

/// Dropped incoming connections are said at most this often (a flood of them would
/// fill the log).
pub const DROPPED_LINKS_EVERY: std::time::Duration = std::time::Duration::from_secs(10);

/// A declaration the driver could not make.
#[derive(Debug, thiserror::Error)]
#[error("zenoh: {what}: {error}")]
pub struct DriverError {
    pub what: String,
    pub error: String,
}

fn err(what: impl Into<String>) -> impl FnOnce(zenoh::Error) -> DriverError {
    let what = what.into();
    move |e| DriverError {
        what,
        error: e.to_string(),
    }
}

/// With a run key ([`crate::auth`]), the attachment `id` signed for `payload` on
/// `key_expr`; without one, as it is.
fn signed(key_expr: &str, attachment: Option<Vec<u8>>, payload: &[u8]) -> Option<Vec<u8>> {
    attachment.map(|id| crate::auth::attachment(key_expr, &id, payload))
}

/// With a run key, the source id of a message only if its tag is valid (otherwise a
/// source that names the claimed id and the missing or wrong tag, which matches no
/// announced session); without one, the attachment as it came.
fn verified(key_expr: &str, attachment: Option<Vec<u8>>, payload: &[u8]) -> Option<Vec<u8>> {
    match (attachment, crate::auth::run_key()) {
        (Some(a), Some(k)) => Some(k.verify(key_expr, &a, payload).unwrap_or_else(|bad| bad)),
        (a, _) => a,
    }
}

/// A query's source as [`verified`] gives it, and whether its run-key tag is valid
/// (`None` without a run key in this process).
fn checked(
    key_expr: &str,
    attachment: Option<Vec<u8>>,
    payload: &[u8],
) -> (Option<Vec<u8>>, Option<bool>) {
    match (attachment, crate::auth::run_key()) {
        (Some(a), Some(k)) => match k.verify(key_expr, &a, payload) {
            Ok(id) => (Some(id), Some(true)),
            Err(bad) => (Some(bad), Some(false)),
        },
        (None, Some(_)) => (None, Some(false)),
        (a, None) => (a, None),
    }
}

/// The bytes in a subscription's queue, shared by its callback (which waits for room)
/// and the driver (which frees them as it reads).
pub struct ByteGate {
    /// The bytes held, and whether the driver is gone.
    used: Mutex<(usize, bool)>,
    freed: Condvar,
    limit: usize,
}

impl ByteGate {
    /// A gate of `limit` bytes, shared.
    pub fn new(limit: usize) -> Arc<Self> {
        Arc::new(Self {
            used: Mutex::new((0, false)),
            freed: Condvar::new(),
            limit,
        })
    }

    /// Room for `n` more bytes: waits while the queue holds something and `n` more
    /// would pass the limit; false when the driver is gone.
    pub fn acquire(&self, n: usize) -> bool {
        let g = self.used.lock().unwrap_or_else(|e| e.into_inner());
        let mut g = self
            .freed
            .wait_while(g, |(used, closed)| {
                !*closed && *used > 0 && used.saturating_add(n) > self.limit
            })
            .unwrap_or_else(|e| e.into_inner());
        if g.1 {
            return false;
        }
        g.0 = g.0.saturating_add(n);
        true
    }

    /// Frees `n` bytes (the driver has read a message) and wakes a waiting callback.
    pub fn release(&self, n: usize) {
        let mut g = self.used.lock().unwrap_or_else(|e| e.into_inner());
        g.0 = g.0.saturating_sub(n);
        drop(g);
        self.freed.notify_all();
    }

    /// The driver is gone: every waiting and later [`acquire`](Self::acquire) is false.
    pub fn close(&self) {
        self.used.lock().unwrap_or_else(|e| e.into_inner()).1 = true;
        self.freed.notify_all();
    }
}

/// A subscription's queue on the driver's side; dropped, it lets a waiting callback go.
struct SubQueue {
    id: Id,
    /// Each sample with the time its callback ran (Unix ns).
    rx: Receiver<(Sample, i64)>,
    gate: Arc<ByteGate>,
}

impl Drop for SubQueue {
    fn drop(&mut self) {
        self.gate.close();
    }
}

/// What a callback hands over.
enum Incoming {
    Alive(Sample),
    Matched(Id, bool),
    Query(Id, u64, Query),
    Replies(Id, Vec<Reply>),
    Tokens(Id, Vec<String>),
}

/// The sending side every callback holds: the queue and the driver's wake-up.
#[derive(Clone)]
struct Tx {
    queue: SyncSender<Incoming>,
    wake: Arc<Notify>,
}

impl Tx {
    fn send(&self, i: Incoming) {
        // A closed queue: the driver is gone and nothing is waiting for this.
        if self.queue.send(i).is_ok() {
            self.wake.notify_one();
        }
    }
}

/// What the driver declared for a core, and what it holds while the core runs.
/// (Fields drop in this order: a matching listener before its publisher.)
struct Driver {
    _listeners: Vec<zenoh::matching::MatchingListener<()>>,
    /// The watched publishers and whether the core was last told they match.
    watched: Vec<(Id, bool)>,
    /// When the unmatched ones were last looked at again.
    rechecked: Instant,
    publishers: Vec<zenoh::pubsub::Publisher<'static>>,
    queues: Vec<SubQueue>,
    inboxes: Vec<(Id, String, TruthInbox)>,
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    _queryables: Vec<zenoh::query::Queryable<()>>,
    tokens: Vec<zenoh::liveliness::LivelinessToken>,
    session: zenoh::Session,
    tx: Tx,
    rx: Receiver<Incoming>,
    queries: HashMap<u64, Query>,
    origin: Instant,
    /// Messages dropped for size already handed to the core ([`crate::transport_log`]).
    oversized: u64,
    /// Incoming connections Zenoh dropped in their handshake, as last said (timed
    /// out, refused at the accept limit), and when.
    dropped_links: (u64, u64),
    dropped_links_said: Option<std::time::Instant>,
}

impl Driver {
    fn now(&self) -> Now {
        Now {
            mono: self.origin.elapsed(),
            unix_ns: crate::unix_now_ns(),
        }
    }

    async fn declare(session: &zenoh::Session, w: &Wiring) -> Result<Self, DriverError> {
        let (queue, rx) = sync_channel(QUEUE);
        let mut d = Driver {
            _listeners: Vec::new(),
            watched: Vec::new(),
            rechecked: Instant::now(),
            publishers: Vec::new(),
            queues: Vec::new(),
            inboxes: Vec::new(),
            _subscribers: Vec::new(),
            _queryables: Vec::new(),
            tokens: Vec::new(),
            session: session.clone(),
            tx: Tx {
                queue,
                wake: Arc::new(Notify::new()),
            },
            rx,
            queries: HashMap::new(),
            origin: Instant::now(),
            oversized: 0,
            dropped_links: (0, 0),
            dropped_links_said: None,
        };
        for (id, s) in w.subscriptions.iter().enumerate() {
            d.subscribe(id, &s.key, s.kind).await?;
        }
        for (id, p) in w.publishers.iter().enumerate() {
            d.publisher(id, p).await?;
        }
        let next_query = Arc::new(AtomicU64::new(0));
        for (id, key) in w.queryables.iter().enumerate() {
            let (tx, next) = (d.tx.clone(), next_query.clone());
            let q = session
                .declare_queryable(key.clone())
                .callback(move |query| {
                    let n = next.fetch_add(1, Ordering::Relaxed);
                    tx.send(Incoming::Query(id, n, query));
                })
                .await
                .map_err(err(format!("answering on {key}")))?;
            d._queryables.push(q);
        }
        Ok(d)
    }

    async fn subscribe(&mut self, id: Id, key: &str, kind: SubKind) -> Result<(), DriverError> {
        let s = &self.session;
        let what = || format!("subscribing to {key}");
        let sub = match kind {
            SubKind::Queue | SubKind::Others => {
                let (queue, rx) = sync_channel(SUB_QUEUE);
                let (wake, gate) = (self.tx.wake.clone(), ByteGate::new(SUB_QUEUE_BYTES));
                self.queues.push(SubQueue {
                    id,
                    rx,
                    gate: gate.clone(),
                });
                let origin = match kind {
                    SubKind::Others => zenoh::sample::Locality::Remote,
                    _ => zenoh::sample::Locality::Any,
                };
                s.declare_subscriber(key.to_string())
                    .allowed_origin(origin)
                    .callback(move |sample| {
                        let n = sample.payload().len();
                        if !gate.acquire(n) {
                            return; // the driver is gone
                        }
                        if queue.send((sample, crate::unix_now_ns())).is_ok() {
                            wake.notify_one();
                        } else {
                            gate.release(n);
                        }
                    })
                    .await
                    .map_err(err(what()))?
            }
            SubKind::Inbox => {
                let inbox = TruthInbox::new(INBOX, MAX_TRUTH_WAIT);
                let (sink, wake) = (inbox.clone(), self.tx.wake.clone());
                self.inboxes.push((id, key.to_string(), inbox));
                s.declare_subscriber(key.to_string())
                    .callback(move |sample| {
                        let source = sample.attachment().map(|a| a.to_bytes().to_vec());
                        let payload = sample.payload().to_bytes().to_vec();
                        let source = verified(sample.key_expr().as_str(), source, &payload);
                        sink.push(payload, source);
                        wake.notify_one();
                    })
                    .await
                    .map_err(err(what()))?
            }
            SubKind::Liveliness => {
                let tx = self.tx.clone();
                s.liveliness()
                    .declare_subscriber(key.to_string())
                    .history(true)
                    .callback(move |sample| tx.send(Incoming::Alive(sample)))
                    .await
                    .map_err(err(what()))?
            }
        };
        self._subscribers.push(sub);
        Ok(())
    }

    async fn publisher(
        &mut self,
        id: Id,
        p: &sinsbench_cores::Publication,
    ) -> Result<(), DriverError> {
        let publisher = self
            .session
            .declare_publisher(p.key.clone())
            .congestion_control(match p.congestion {
                Congestion::Block => CongestionControl::Block,
                Congestion::Drop => CongestionControl::Drop,
            })
            .await
            .map_err(err(format!("publishing on {}", p.key)))?;
        if p.watch_matching {
            let tx = self.tx.clone();
            let listener = publisher
                .matching_listener()
                .callback(move |s| tx.send(Incoming::Matched(id, s.matching())))
                .await
                .map_err(err(format!("watching the subscribers of {}", p.key)))?;
            self._listeners.push(listener);
            // The listener reports changes; the state at its start comes from the
            // status, handed over as the first of them.
            let status = publisher
                .matching_status()
                .await
                .map_err(err(format!("the subscribers of {}", p.key)))?;
            self.tx.send(Incoming::Matched(id, status.matching()));
            self.watched.push((id, false));
        }
        self.publishers.push(publisher);
        Ok(())
    }

    /// Everything that arrived, into the core: tokens, matches, queries and replies,
    /// then each subscription's queue the core takes (in the wiring's order, at most
    /// [`FEED_CHUNK`] from each), then each inbox. True when a queue the core still
    /// takes may hold more (its chunk was used up): the driver must not sleep on them,
    /// their wake-ups were spent.
    fn feed<C: Core>(&mut self, core: &mut C) -> bool {
        let mut more = false;
        while let Ok(i) = self.rx.try_recv() {
            self.incoming(core, i);
        }
        for q in &self.queues {
            let sub = &q.id;
            for i in 0..FEED_CHUNK {
                if !core.accepts(*sub) {
                    break;
                }
                let Ok((s, received_ns)) = q.rx.try_recv() else {
                    break;
                };
                // The chunk's last: more may wait behind it.
                more |= i + 1 == FEED_CHUNK;
                q.gate.release(s.payload().len());
                let payload = s.payload().to_bytes();
                let source = s.attachment().map(|a| a.to_bytes().to_vec());
                let source = verified(s.key_expr().as_str(), source, &payload);
                let event = Event::Message {
                    sub: *sub,
                    key: s.key_expr().as_str(),
                    payload: &payload,
                    source: source.as_deref(),
                    received_unix_ns: Some(received_ns),
                };
                core.handle(self.now(), event);
            }
        }
        self.say_dropped_links();
        let oversized = crate::transport_log::dropped_for_size();
        if oversized > self.oversized {
            let n = oversized - self.oversized;
            self.oversized = oversized;
            tracing::warn!(
                "Zenoh dropped {n} message(s) larger than the session accepts (transport/link/rx/max_message_size: {} MiB unless --zenoh-config sets it), {oversized} in all; none of ours is that large",
                crate::session::MAX_MESSAGE_BYTES >> 20
            );
            core.handle(self.now(), Event::Oversized { n });
        }
        for (sub, key, inbox) in &self.inboxes {
            let (messages, dropped) = inbox.take();
            for (payload, source) in messages {
                let event = Event::Message {
                    sub: *sub,
                    key,
                    payload: &payload,
                    source: source.as_deref(),
                    received_unix_ns: None,
                };
                core.handle(self.now(), event);
            }
            if dropped > 0 {
                core.handle(
                    self.now(),
                    Event::Dropped {
                        sub: *sub,
                        n: dropped,
                    },
                );
            }
        }
        more
    }

    fn incoming<C: Core>(&mut self, core: &mut C, i: Incoming) {
        let now = self.now();
        match i {
            Incoming::Alive(s) => {
                let put = s.kind() == SampleKind::Put;
                core.handle(
                    now,
                    Event::Alive {
                        key: s.key_expr().as_str(),
                        put,
                    },
                )
            }
            Incoming::Matched(publisher, matched) => {
                if let Some(w) = self.watched.iter_mut().find(|(id, _)| *id == publisher) {
                    w.1 = matched;
                }
                core.handle(now, Event::Matched { publisher, matched })
            }
            Incoming::Query(queryable, query, q) => {
                let payload = q
                    .payload()
                    .map(|p| p.to_bytes().to_vec())
                    .unwrap_or_default();
                let attachment = q.attachment().map(|a| a.to_bytes().to_vec());
                let (source, tag_valid) = checked(q.key_expr().as_str(), attachment, &payload);
                self.queries.insert(query, q);
                let payload = &payload;
                core.handle(
                    now,
                    Event::Query {
                        queryable,
                        query,
                        payload,
                        source: source.as_deref(),
                        tag_valid,
                    },
                );
            }
            Incoming::Replies(request, replies) => {
                core.handle(now, Event::Replies { request, replies })
            }
            Incoming::Tokens(request, keys) => {
                for key in &keys {
                    core.handle(now, Event::Alive { key, put: true });
                }
                let replies = Vec::new();
                core.handle(now, Event::Replies { request, replies });
            }
        }
    }

    /// Carries out one action.
    async fn act<C: Core>(&mut self, core: &mut C, a: Action) -> Result<(), DriverError> {
        match a {
            Action::DeclareToken(key) => {
                let token = self
                    .session
                    .liveliness()
                    .declare_token(key.clone())
                    .await
                    .map_err(err(format!("the token {key}")))?;
                self.tokens.push(token);
            }
            Action::Publish {
                publisher,
                payload,
                attachment,
            } => {
                if let Err(error) = self.publish(publisher, payload, attachment).await {
                    core.handle(self.now(), Event::PutFailed { publisher, error });
                }
            }
            Action::Reply {
                query,
                payload,
                attachment,
            } => self.reply(query, payload, attachment).await,
            // Dropped: the querier's get ends without our reply.
            Action::Decline { query } => drop(self.queries.remove(&query)),
            Action::Get {
                request,
                key,
                timeout,
            } => self.get(request, key, timeout),
            Action::GetTokens { request, key } => self.get_tokens(request, key),
        }
        Ok(())
    }

    async fn publish(
        &self,
        publisher: Id,
        payload: Vec<u8>,
        attachment: Option<Vec<u8>>,
    ) -> Result<(), String> {
        let p = self
            .publishers
            .get(publisher)
            .ok_or_else(|| format!("no publisher {publisher} in the core's wiring"))?;
        let attachment = signed(p.key_expr().as_str(), attachment, &payload);
        let put = p.put(payload);
        match attachment {
            Some(a) => put.attachment(a).await,
            None => put.await,
        }
        .map_err(|e| e.to_string())
    }

    async fn reply(&mut self, query: u64, payload: Vec<u8>, attachment: Option<Vec<u8>>) {
        let Some(q) = self.queries.remove(&query) else {
            tracing::warn!("a reply to query {query}, which is not waiting");
            return;
        };
        let attachment = signed(q.key_expr().as_str(), attachment, &payload);
        let reply = q.reply(q.key_expr().clone(), payload);
        let result = match attachment {
            Some(a) => reply.attachment(a).await,
            None => reply.await,
        };
        if let Err(e) = result {
            // The querier's loss (it may have timed out): said once, here.
            tracing::warn!("could not answer a query on {}: {e}", q.key_expr());
        }
    }

    /// A get in the background: its replies (at most [`MAX_REPLIES`], with the source
    /// id each carries) come back as one [`Event::Replies`].
    /// Says, when it happens (at most every [`DROPPED_LINKS_EVERY`]), that Zenoh
    /// dropped incoming connections in their handshake: idle or half-open ones (a
    /// flood, a scanner) cost the start at most the accept timeout each and never hold
    /// it (docs/protocol.md, "What a consumer accepts").
    fn say_dropped_links(&mut self) {
        let now = (
            crate::transport_log::handshakes_timed_out(),
            crate::transport_log::links_refused(),
        );
        if now == self.dropped_links
            || self
                .dropped_links_said
                .is_some_and(|t| t.elapsed() < DROPPED_LINKS_EVERY)
        {
            return;
        }
        let (timed_out, refused) = (now.0 - self.dropped_links.0, now.1 - self.dropped_links.1);
        self.dropped_links = now;
        self.dropped_links_said = Some(std::time::Instant::now());
        tracing::warn!(
            "Zenoh dropped {timed_out} incoming connection(s) that did not complete their handshake within {} ms (idle or half-open) and closed {refused} at once ({} were in their handshake already; both limits unless --zenoh-config sets them), {} and {} in all: they do not hold the start, and a peer that speaks still gets in",
            crate::session::ACCEPT_TIMEOUT_MS,
            crate::session::ACCEPT_PENDING,
            now.0,
            now.1
        );
    }

    fn get(&self, request: Id, key: String, timeout: std::time::Duration) {
        let (session, tx) = (self.session.clone(), self.tx.clone());
        tokio::spawn(async move {
            let mut out = Vec::new();
            // Every reply of every queryable: Zenoh's default consolidation keeps one
            // reply per key expression, so two consumers answering on the same key
            // (or a forger beside a consumer) would leave only one.
            let get = session
                .get(key)
                .consolidation(zenoh::query::ConsolidationMode::None)
                .target(zenoh::query::QueryTarget::All)
                .timeout(timeout);
            if let Ok(replies) = get.await {
                while let Ok(r) = replies.recv_async().await {
                    if let Ok(s) = r.result()
                        && out.len() < MAX_REPLIES
                    {
                        let payload = s.payload().to_bytes().to_vec();
                        let replier = s.attachment().map(|a| a.to_bytes().to_vec());
                        let replier = verified(s.key_expr().as_str(), replier, &payload)
                            .map(|a| String::from_utf8_lossy(&a).into_owned());
                        out.push(Reply { payload, replier });
                    }
                }
            }
            tx.send(Incoming::Replies(request, out));
        });
    }

    /// The tokens on `key`, in the background: as [`Event::Alive`], then an empty
    /// [`Event::Replies`].
    fn get_tokens(&self, request: Id, key: String) {
        let (session, tx) = (self.session.clone(), self.tx.clone());
        tokio::spawn(async move {
            let mut keys = Vec::new();
            if let Ok(replies) = session.liveliness().get(key).await {
                while let Ok(r) = replies.recv_async().await {
                    if let Ok(s) = r.result()
                        && keys.len() < MAX_REPLIES
                    {
                        keys.push(s.key_expr().as_str().to_string());
                    }
                }
            }
            tx.send(Incoming::Tokens(request, keys));
        });
    }

    /// Asks Zenoh again whether each watched publisher that does not match now does,
    /// and tells the core when it does: a match its listener did not report (seen at
    /// start-up, rarely: the table then waits its whole ready timeout for a consumer
    /// that is there) is caught within [`MATCH_RECHECK`].
    async fn recheck_matching<C: Core>(&mut self, core: &mut C) {
        if self.rechecked.elapsed() < MATCH_RECHECK {
            return;
        }
        self.rechecked = Instant::now();
        // What the listeners did report first.
        while let Ok(i) = self.rx.try_recv() {
            self.incoming(core, i);
        }
        for k in 0..self.watched.len() {
            let (id, matched) = self.watched[k];
            if matched {
                continue;
            }
            let Some(p) = self.publishers.get(id) else {
                continue;
            };
            if p.matching_status().await.is_ok_and(|s| s.matching()) {
                tracing::warn!(
                    "{} has a subscriber its matching listener did not report (seen on a re-check)",
                    p.key_expr()
                );
                self.watched[k].1 = true;
                core.handle(
                    self.now(),
                    Event::Matched {
                        publisher: id,
                        matched: true,
                    },
                );
            }
        }
    }

    /// Waits for an event, the core's deadline or the next tick, whichever is first.
    async fn wait(
        &self,
        until: Option<Deadline>,
        shutdown: &mut watch::Receiver<bool>,
        listen_signal: bool,
    ) {
        let origin = self.origin;
        let sleep = async {
            match until {
                Some(Deadline { at, precise: true }) => {
                    crate::sleep_until_precise(origin + at).await
                }
                Some(Deadline { at, .. }) => tokio::time::sleep_until((origin + at).into()).await,
                None => std::future::pending().await,
            }
        };
        tokio::select! {
            biased;
            _ = shutdown.changed(), if listen_signal => {}
            _ = self.tx.wake.notified() => {}
            _ = sleep => {}
        }
    }
}

/// Runs `core` (one that hands nothing to its service) over `session` until it is
/// done; its outcome ([`run_with`]).
pub async fn run<C: Core<Output = std::convert::Infallible>>(
    session: &zenoh::Session,
    core: C,
    shutdown: watch::Receiver<bool>,
) -> Result<C::Outcome, DriverError> {
    run_with(session, core, shutdown, |never| match never {}).await
}

/// Runs `core` over `session` until it is done, handing what it outputs to `output`
/// (an error there goes back to the core as [`Event::OutputFailed`]); its outcome. A declaration Zenoh refuses is the only error here: everything that
/// happens during the run is the core's to judge.
pub async fn run_with<C: Core>(
    session: &zenoh::Session,
    mut core: C,
    mut shutdown: watch::Receiver<bool>,
    mut output: impl FnMut(C::Output) -> Result<(), String>,
) -> Result<C::Outcome, DriverError> {
    let wiring = core.wiring();
    let mut d = Driver::declare(session, &wiring).await?;
    let (mut shutdown_sent, mut busy) = (false, false);
    let mut next_tick = wiring.tick.map(|t| d.origin + t);
    loop {
        let more = !busy && d.feed(&mut core);
        if !shutdown_sent && *shutdown.borrow() {
            shutdown_sent = true;
            core.handle(d.now(), Event::Shutdown);
        }
        if let (Some(at), Some(period)) = (next_tick, wiring.tick)
            && !busy
            && Instant::now() >= at
        {
            core.handle(d.now(), Event::Tick);
            next_tick = Some(Instant::now() + period);
        }
        let step = core.step(d.now());
        busy = matches!(step, Step::Busy);
        match step {
            Step::Act(a) => d.act(&mut core, a).await?,
            Step::Output(x) => {
                if let Err(error) = output(x) {
                    core.handle(d.now(), Event::OutputFailed { error });
                }
            }
            Step::Yield | Step::Busy => tokio::task::yield_now().await,
            Step::Done(o) => return Ok(o),
            // Messages are still queued: the core sees them before it sleeps.
            Step::Wait { .. } if more => tokio::task::yield_now().await,
            Step::Wait { until } => {
                let tick = next_tick.map(|at| Deadline::coarse(at.duration_since(d.origin)));
                let mut until = sinsbench_cores::earliest(until, tick);
                let unmatched = d.watched.iter().any(|(_, m)| !m);
                if unmatched {
                    let at = (d.rechecked + MATCH_RECHECK).duration_since(d.origin);
                    until = sinsbench_cores::earliest(until, Some(Deadline::coarse(at)));
                }
                d.wait(until, &mut shutdown, !shutdown_sent).await;
                if unmatched {
                    d.recheck_matching(&mut core).await;
                }
            }
        }
    }
}
