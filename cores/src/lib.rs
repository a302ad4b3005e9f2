//! The run logic of every service, without IO: each role (the table, the IMU, the
//! navigator, the evaluator, the recorder) is a plain struct fed events (a message with its key,
//! bytes and source id; a liveliness token; a query; a publisher's match; the time)
//! and asked for its next step (publish, reply, ask, wait until, stop with an outcome).
//! No clock is read, nothing blocks, no thread is started here: `sinsbench_bus::driver`
//! runs any core over Zenoh, and the tests run them with a fake clock.
//!
//! | module | core | its rules |
//! |---|---|---|
//! | [`table`] | [`table::TableCore`] | start-up gates, resume, plan announcement and revisions (command mode), truth pacing, the end |
//! | [`imu`] | [`imu::ImuCore`] | start-up gate, the first plan and its revisions (the stream pipeline's source and revision rule), resume, batches and their pacing, ROS 2 messages |
//! | [`nav`] | [`nav::NavCore`] | the stream pipeline, the navigator, the solutions, the report |
//! | [`eval`] | [`eval::EvalCore`] | the stream pipeline, each algorithm's scoring, their reports |
//! | [`record`] | [`record::RecordCore`] | every message of the run to its service in order, the streams counted, the drain after the awaited ends |
//! | [`flow`] | – | the credit pacing of the streams: a consumer's reports, a publisher's window |
//! | [`rules`] | – | what the table and the IMU may produce now ([`rules::horizon`]), when a consumer's stream is over ([`rules::StreamEnd`]), which stream positions a restart may trust |

pub mod eval;
pub mod flow;
pub mod imu;
pub mod nav;
pub mod record;
pub mod rules;
pub mod table;
#[cfg(test)]
pub(crate) mod testing;

pub use sinsbench_stream::ExpectedPlan;
use std::time::Duration;

/// The plan a process that loaded `scenario` takes, and no other
/// ([`sinsbench_stream::expected`]).
pub fn expected_plan(
    scenario: &sinsbench_scenario::Scenario,
) -> Result<ExpectedPlan, sinsbench_scenario::ScenarioError> {
    let command_mode = scenario.run.control == sinsbench_scenario::Control::Command;
    Ok(ExpectedPlan::of(&scenario.plan()?, command_mode))
}

/// The time an event happens or a step is asked for, on the driver's clocks read at
/// the same moment: monotonic time since the driver started (every deadline a core
/// gives is on it) and the Unix wall clock (for the wall-clock instants on the wire).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Now {
    pub mono: Duration,
    pub unix_ns: i64,
}

impl Now {
    /// The monotonic time of a Unix instant (saturating at the driver's start: an
    /// instant before it is "now or earlier").
    pub fn mono_of_unix(&self, unix_ns: i64) -> Duration {
        let ahead_ns = unix_ns.saturating_sub(self.unix_ns);
        if ahead_ns >= 0 {
            self.mono
                .saturating_add(Duration::from_nanos(ahead_ns as u64))
        } else {
            self.mono
                .saturating_sub(Duration::from_nanos(ahead_ns.unsigned_abs()))
        }
    }

    /// Later by `d`.
    pub fn after(&self, d: Duration) -> Now {
        Now {
            mono: self.mono + d,
            unix_ns: self
                .unix_ns
                .saturating_add(i64::try_from(d.as_nanos()).unwrap_or(i64::MAX)),
        }
    }
}

/// A subscription, publisher, queryable or request of a core, by its index in the
/// core's [`Wiring`] lists.
pub type Id = usize;

/// How a subscription's messages reach the core.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SubKind {
    /// In order, through a bounded queue of its own that the driver empties only
    /// while the core takes this subscription ([`Core::accepts`]); a full queue holds
    /// the publisher's transport back (nothing is dropped).
    Queue,
    /// A [`SubKind::Queue`] of other sessions' messages only: this session's own puts
    /// on the key are not delivered back to it (a blocking put of the core's must
    /// never wait for room in its own queue, which only its driver frees).
    Others,
    /// Through a bounded inbox the driver empties at every step: its callback waits
    /// (at most the inbox's wait) for room, then drops and counts
    /// ([`Event::Dropped`]). For a stream a fast publisher sends far ahead (the truth).
    Inbox,
    /// Liveliness tokens under the key, those already up first ([`Event::Alive`]).
    Liveliness,
}

/// A subscription a core needs.
#[derive(Clone, Debug, PartialEq)]
pub struct Subscription {
    pub key: String,
    pub kind: SubKind,
}

/// How a publisher meets congestion.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Congestion {
    /// Waits: nothing is lost (the streams, the reports).
    Block,
    /// Drops: never holds the run up (display streams).
    Drop,
}

/// A publisher a core needs. With `watch_matching`, the core is told whenever a
/// subscriber starts or stops matching it ([`Event::Matched`], the first one right
/// after it is declared).
#[derive(Clone, Debug, PartialEq)]
pub struct Publication {
    pub key: String,
    pub congestion: Congestion,
    pub watch_matching: bool,
}

/// Everything a core subscribes to, publishes on and answers; declared by the driver
/// before the first step. Subscriptions, publishers and queryables are named by their
/// index here ([`Id`]).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Wiring {
    pub subscriptions: Vec<Subscription>,
    pub publishers: Vec<Publication>,
    pub queryables: Vec<String>,
    /// The driver sends [`Event::Tick`] this often (none when `None`).
    pub tick: Option<Duration>,
}

/// A reply to a core's request ([`Action::Get`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Reply {
    pub payload: Vec<u8>,
    /// The source id the reply carries (its attachment: the replying session's Zenoh
    /// id, as every stream message carries its publisher's), when it has one.
    pub replier: Option<String>,
}

/// Something that happened, fed to a core with the time.
#[derive(Debug)]
pub enum Event<'a> {
    /// A message on subscription `sub`.
    Message {
        sub: Id,
        key: &'a str,
        payload: &'a [u8],
        /// The source id it carries (its attachment), when it has one.
        source: Option<&'a [u8]>,
        /// When the transport handed it to this process (the subscription's callback),
        /// Unix ns: before it waited in the driver's queue for the core. `None` where
        /// nothing stamped it.
        received_unix_ns: Option<i64>,
    },
    /// Messages a [`SubKind::Inbox`] subscription dropped (its inbox stayed full).
    Dropped { sub: Id, n: u64 },
    /// Messages the transport dropped since the last such event because they were
    /// larger than the session accepts (on no key that can be known: the transport
    /// drops them before reading one).
    Oversized { n: u64 },
    /// A liveliness token appeared (`put`) or went away.
    Alive { key: &'a str, put: bool },
    /// Whether publisher `publisher` has a matching subscriber now.
    Matched { publisher: Id, matched: bool },
    /// A query on queryable `queryable`, to be answered by [`Action::Reply`] with
    /// `query`.
    Query {
        queryable: Id,
        query: u64,
        payload: &'a [u8],
        /// The querier's session id (its attachment), when it sent one.
        source: Option<&'a [u8]>,
        /// Whether the query's run-key tag is valid: `None` when this process holds
        /// no run key, `Some(false)` for a missing or wrong tag.
        tag_valid: Option<bool>,
    },
    /// The replies to request `request` ([`Action::Get`]), all of them.
    Replies { request: Id, replies: Vec<Reply> },
    /// A put failed (the session is closing, or the transport broke).
    PutFailed { publisher: Id, error: String },
    /// The service could not take what the core handed it ([`Step::Output`]), e.g. a
    /// write that failed; `error` says why.
    OutputFailed { error: String },
    /// The periodic tick ([`Wiring::tick`]).
    Tick,
    /// SIGINT or SIGTERM.
    Shutdown,
}

/// What a core asks the driver to do.
#[derive(Clone, Debug, PartialEq)]
pub enum Action {
    /// Raises a liveliness token (held until the driver ends).
    DeclareToken(String),
    /// Puts `payload` on publisher `publisher`, with `attachment` when given.
    Publish {
        publisher: Id,
        payload: Vec<u8>,
        attachment: Option<Vec<u8>>,
    },
    /// Answers query `query` on its own key, with `attachment` when given.
    Reply {
        query: u64,
        payload: Vec<u8>,
        attachment: Option<Vec<u8>>,
    },
    /// Lets query `query` go unanswered now (the querier's get ends with no reply
    /// from us, and it may ask again).
    Decline { query: u64 },
    /// Asks every queryable on `key` (a Zenoh get), waiting at most `timeout`; the
    /// replies come back as one [`Event::Replies`] for `request`.
    Get {
        request: Id,
        key: String,
        timeout: Duration,
    },
    /// Asks for every liveliness token on `key`; they come back as [`Event::Alive`],
    /// then an empty [`Event::Replies`] for `request` says that is all.
    GetTokens { request: Id, key: String },
}

/// What a core does next (`O`: its outcome; `X`: what it hands its service on the
/// way, e.g. rows of a file being written).
#[derive(Debug, PartialEq)]
pub enum Step<O, X = std::convert::Infallible> {
    /// Do this, then ask again.
    Act(Action),
    /// Hand this to the service, then ask again.
    Output(X),
    /// More work is ready, but let pending events in first.
    Yield,
    /// More work is ready that must come before any other event but a signal (the
    /// other messages wait their turn, their transport held back): a long computation
    /// in chunks.
    Busy,
    /// Nothing to do before the next event or, at the latest, `until`.
    Wait { until: Option<Deadline> },
    /// The run is over.
    Done(O),
}

/// When a waiting core wants to be asked again.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Deadline {
    /// On [`Now::mono`].
    pub at: Duration,
    /// To within microseconds (realtime pacing: the driver spins the last part).
    pub precise: bool,
}

impl Deadline {
    pub fn coarse(at: Duration) -> Self {
        Self { at, precise: false }
    }
    pub fn precise(at: Duration) -> Self {
        Self { at, precise: true }
    }
}

/// A core: the driver declares its [`Wiring`], feeds it every event with the time,
/// and carries out its steps until it is done.
pub trait Core {
    /// How the run ended (a result: a core that cannot run says why).
    type Outcome;
    /// What it hands its service on the way ([`Step::Output`]).
    type Output;
    /// What it subscribes to, publishes and answers.
    fn wiring(&self) -> Wiring;
    /// Whether it takes messages of subscription `sub` now (a [`SubKind::Queue`]
    /// one): while it does not, they wait in their queue, and their publisher is held
    /// back. Liveliness, matches, queries and replies always come.
    fn accepts(&self, _sub: Id) -> bool {
        true
    }
    /// Something happened at `now`.
    fn handle(&mut self, now: Now, event: Event<'_>);
    /// What to do next at `now`.
    fn step(&mut self, now: Now) -> Step<Self::Outcome, Self::Output>;
}

/// A core that has this many actions waiting takes no more messages
/// ([`Core::accepts`]): its memory stays bounded whatever floods in, and what it puts
/// leaves in small groups.
pub const MAX_PENDING_ACTIONS: usize = 256;

/// The earlier of two optional deadlines.
pub fn earliest(a: Option<Deadline>, b: Option<Deadline>) -> Option<Deadline> {
    match (a, b) {
        (Some(x), Some(y)) => Some(if y.at < x.at { y } else { x }),
        (x, None) => x,
        (None, y) => y,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unix_instants_map_onto_the_monotonic_clock() {
        let now = Now {
            mono: Duration::from_secs(10),
            unix_ns: 1_000_000_000_000,
        };
        assert_eq!(
            now.mono_of_unix(1_000_500_000_000),
            Duration::from_millis(10_500)
        );
        assert_eq!(now.mono_of_unix(999_000_000_000), Duration::from_secs(9));
        // Before the driver's start, whatever the wire says: saturated, no panic.
        assert_eq!(now.mono_of_unix(i64::MIN), Duration::ZERO);
        assert_eq!(
            now.after(Duration::from_secs(1)).mono_of_unix(i64::MAX),
            Duration::from_secs(11) + Duration::from_nanos((i64::MAX - 1_001_000_000_000) as u64)
        );
    }
}
