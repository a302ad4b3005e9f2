//! A fake driver for the cores' unit tests: a clock that moves only when told, events
//! fed by hand, and the steps collected.

use crate::{Action, Core, Deadline, Event, Id, Now, Reply, Step};
use std::time::Duration;

/// A core under test and its fake clock.
pub struct Harness<C: Core> {
    pub core: C,
    pub now: Now,
    /// The deadline of the last wait.
    last_wait: Option<Deadline>,
    /// The outcome, once the core said it is done.
    outcome: Option<C::Outcome>,
    /// What it handed its service.
    pub outputs: Vec<C::Output>,
    /// Messages of subscriptions it does not take yet ([`Core::accepts`]), as the
    /// driver's queues keep them.
    waiting: Vec<Waiting>,
}

/// A message held as a subscription's queue holds it: sub, key, payload, source.
type Waiting = (Id, String, Vec<u8>, Option<Vec<u8>>);

/// What an action is, without its bytes (for comparing lists of actions).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Shape {
    Token,
    Pub(Id),
    Reply(u64),
    Decline(u64),
    Get(Id),
    GetTokens(Id),
}

pub fn shape(a: &Action) -> Shape {
    match a {
        Action::DeclareToken(_) => Shape::Token,
        Action::Publish { publisher, .. } => Shape::Pub(*publisher),
        Action::Reply { query, .. } => Shape::Reply(*query),
        Action::Decline { query } => Shape::Decline(*query),
        Action::Get { request, .. } => Shape::Get(*request),
        Action::GetTokens { request, .. } => Shape::GetTokens(*request),
    }
}

pub fn shapes(acts: &[Action]) -> Vec<Shape> {
    acts.iter().map(shape).collect()
}

/// A publish on `publisher`, as a [`Shape`].
pub fn published(publisher: Id) -> Shape {
    Shape::Pub(publisher)
}

/// How many of `acts` publish on `publisher`.
pub fn count(acts: &[Action], publisher: Id) -> usize {
    acts.iter()
        .filter(|a| shape(a) == Shape::Pub(publisher))
        .count()
}

/// The payloads published on `publisher`.
pub fn payloads(acts: &[Action], publisher: Id) -> Vec<Vec<u8>> {
    acts.iter()
        .filter_map(|a| match a {
            Action::Publish {
                publisher: p,
                payload,
                ..
            } if *p == publisher => Some(payload.clone()),
            _ => None,
        })
        .collect()
}

impl<C: Core> Harness<C>
where
    C::Outcome: std::fmt::Debug,
{
    pub fn new(core: C) -> Self {
        Self {
            core,
            now: Now {
                mono: Duration::ZERO,
                unix_ns: 1_700_000_000_000_000_000,
            },
            last_wait: None,
            outcome: None,
            outputs: Vec::new(),
            waiting: Vec::new(),
        }
    }

    /// The waiting messages the core takes now, in order.
    fn release(&mut self) {
        loop {
            let Some(i) = self
                .waiting
                .iter()
                .position(|(sub, ..)| self.core.accepts(*sub))
            else {
                return;
            };
            let (sub, key, payload, source) = self.waiting.remove(i);
            self.core.handle(
                self.now,
                Event::Message {
                    sub,
                    key: &key,
                    payload: &payload,
                    source: source.as_deref(),
                    received_unix_ns: None,
                },
            );
        }
    }

    /// Steps until the core waits or is done; the actions it took, in order.
    pub fn run_until_wait(&mut self) -> Vec<Action> {
        self.release();
        let mut acts = Vec::new();
        if self.outcome.is_some() {
            return acts;
        }
        for _ in 0..10_000_000 {
            // As the driver does: what waits is offered before every step.
            self.release();
            match self.core.step(self.now) {
                Step::Act(a) => acts.push(a),
                Step::Output(x) => self.outputs.push(x),
                Step::Yield | Step::Busy => {}
                Step::Wait { until } => {
                    self.last_wait = until;
                    return acts;
                }
                Step::Done(o) => {
                    self.outcome = Some(o);
                    return acts;
                }
            }
        }
        panic!("the core never waited");
    }

    /// Steps until it publishes on `publisher` (or waits); the actions it took.
    pub fn run_until_publish(&mut self, publisher: Id) -> Vec<Action> {
        let mut acts = Vec::new();
        for _ in 0..10_000_000 {
            match self.core.step(self.now) {
                Step::Act(a) => {
                    let last = shape(&a) == Shape::Pub(publisher);
                    acts.push(a);
                    if last {
                        return acts;
                    }
                }
                Step::Output(x) => self.outputs.push(x),
                Step::Yield | Step::Busy => {}
                Step::Wait { until } => {
                    self.last_wait = until;
                    return acts;
                }
                Step::Done(o) => {
                    self.outcome = Some(o);
                    return acts;
                }
            }
        }
        panic!("the core never waited");
    }

    /// Steps until it waits; its outcome if it is done.
    pub fn done(&mut self) -> Option<C::Outcome> {
        self.run_until_wait();
        self.outcome.take()
    }

    /// The deadline of its last wait.
    pub fn wait_until(&self) -> Option<Deadline> {
        self.last_wait
    }

    pub fn event(&mut self, e: Event<'_>) {
        self.core.handle(self.now, e);
        self.release();
    }

    /// The clock moves on by `d`.
    pub fn advance(&mut self, d: Duration) {
        self.now = self.now.after(d);
    }

    pub fn alive(&mut self, key: &str, put: bool) {
        self.event(Event::Alive { key, put });
    }

    pub fn matched(&mut self, publisher: Id, matched: bool) {
        self.event(Event::Matched { publisher, matched });
    }

    pub fn replies(&mut self, request: Id, replies: Vec<Reply>) {
        self.event(Event::Replies { request, replies });
    }

    pub fn query(&mut self, queryable: Id, query: u64, payload: &[u8]) {
        self.signed_query(queryable, query, payload, None, None);
    }

    /// A query from `source` whose run-key tag is `tag_valid` (`None`: no run key).
    pub fn signed_query(
        &mut self,
        queryable: Id,
        query: u64,
        payload: &[u8],
        source: Option<&[u8]>,
        tag_valid: Option<bool>,
    ) {
        self.event(Event::Query {
            queryable,
            query,
            payload,
            source,
            tag_valid,
        });
    }

    pub fn message(&mut self, sub: Id, key: &str, payload: &[u8], source: Option<&[u8]>) {
        self.message_received_at(sub, key, payload, source, None);
    }

    /// A message whose subscription's callback ran at `received_unix_ns` (Unix ns),
    /// before the driver fed it at the clock's time.
    pub fn message_received_at(
        &mut self,
        sub: Id,
        key: &str,
        payload: &[u8],
        source: Option<&[u8]>,
        received_unix_ns: Option<i64>,
    ) {
        if !self.core.accepts(sub) {
            let source = source.map(<[u8]>::to_vec);
            self.waiting
                .push((sub, key.to_string(), payload.to_vec(), source));
            return;
        }
        self.event(Event::Message {
            sub,
            key,
            payload,
            source,
            received_unix_ns,
        });
    }
}
