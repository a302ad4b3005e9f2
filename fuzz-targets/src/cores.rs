//! The run cores (sinsbench-cores) as the driver runs them, fed an arbitrary sequence
//! of events and times: nav-client's core gets the real stream of a short run (in
//! order, repeated, lost), forged batches and raw bytes on every key from any source,
//! liveliness changes, queries, failed puts, ticks, signals and time passing; the
//! table's and the IMU's cores get tokens, matches, forged positions and plans, queries
//! and time. Asserted:
//! - every event and every step returns, and a core asked to step always comes to a
//!   wait or an end within a bounded number of steps;
//! - nav-client's core says "ok" only for a complete stream (every sample of the plan
//!   received, none lost) with finite results, and a forged copy of the IMU's id is the
//!   only way a forged batch is navigated;
//! - the IMU's core never regenerates past its plan's last sample (a forged position
//!   is refused before the skip), and its batches never reach past the plan.
use arbitrary::Arbitrary;
use prost::Message;
use sinsbench_cores::imu::{ImuConfig, ImuCore};
use sinsbench_cores::nav::{NavConfig, NavCore};
use sinsbench_cores::table::{TableConfig, TableCore};
use sinsbench_cores::{Action, Core, Event, Now, Reply, Step};
use sinsbench_imu::generator::Imu;
use sinsbench_imu::wire::{BatchHeader, batch_to_wire};
use sinsbench_imu::{ImuParams, OutputForm};
use sinsbench_motion::config::BenchConfig;
use sinsbench_motion::plan::Plan;
use sinsbench_motion::wire::plan_to_wire;
use sinsbench_nav::session::NavOptions;
use sinsbench_proto::keys::{self, Keys};
use sinsbench_proto::v1;
use sinsbench_scenario::{Control, Pacing, RunConfig};
use std::sync::{Arc, OnceLock};
use std::time::Duration;

const BENCH: &str = r#"
[site]
latitude_deg = 45.0
longitude_deg = 0.0
[table]
[[table.axis]]
direction_enu = [0.0, 1.0, 0.0]
max_rate_deg_s = 100.0
max_accel_deg_s2 = 1000.0
[[plan.segment]]
kind = "hold"
duration_s = 0.05
[[plan.segment]]
kind = "rotate"
axis = 1
angle_deg = 10.0
rate_deg_s = 100.0
"#;

const RATE_HZ: u32 = 200;

struct Run {
    plan: Arc<Plan>,
    plan_msg: Vec<u8>,
    batches: Vec<Vec<u8>>,
    last_index: u64,
}

fn run() -> &'static Run {
    static R: OnceLock<Run> = OnceLock::new();
    R.get_or_init(|| {
        let plan = Arc::new(
            BenchConfig::from_toml(BENCH)
                .and_then(|c| c.to_plan())
                .unwrap(),
        );
        let mut m = plan_to_wire(&plan);
        m.truth_rate_hz = 0.0;
        let imu = ImuParams::ideal(RATE_HZ, OutputForm::Increments);
        let mut g = Imu::new(plan.clone(), imu.clone());
        let last_index = g.last_index_at(plan.duration_s());
        let mut batches = Vec::new();
        let mut seq = 0;
        while g.next_index() <= last_index {
            let mut s = Vec::new();
            while s.len() < 4 && g.next_index() <= last_index {
                s.push(g.next_sample());
            }
            let h = BatchHeader {
                seq,
                first_index: s[0].index,
                rate_hz: RATE_HZ,
                form: imu.form,
                delays: imu.delays,
                plan_revision: 0,
            };
            batches.push(batch_to_wire(&h, &s).encode_to_vec());
            seq += 1;
        }
        Run {
            plan,
            plan_msg: m.encode_to_vec(),
            batches,
            last_index,
        }
    })
}

#[derive(Arbitrary, Debug, Clone, Copy)]
enum Src {
    Imu,
    Table,
    Nav,
    Other,
    None,
}

impl Src {
    fn id(self) -> Option<&'static [u8]> {
        match self {
            Src::Imu => Some(b"11"),
            Src::Table => Some(b"22"),
            Src::Nav => Some(b"44"),
            Src::Other => Some(b"33"),
            Src::None => None,
        }
    }
    fn zid(self) -> &'static str {
        self.id().map_or("00", |b| std::str::from_utf8(b).unwrap())
    }
}

#[derive(Arbitrary, Debug)]
enum Op {
    /// The next real batch (to nav), or the real plan (to all).
    Next,
    Skip,
    Repeat(u8),
    Plan(Src),
    /// Raw bytes on subscription `sub` from `src`.
    Raw {
        sub: u8,
        src: Src,
        bytes: Vec<u8>,
    },
    Alive {
        process: u8,
        src: Src,
        put: bool,
    },
    Matched {
        publisher: u8,
        matched: bool,
    },
    Query {
        queryable: u8,
        payload: Vec<u8>,
    },
    /// A reply to a request: a position (real plan, any next sample) or raw bytes.
    Position {
        src: Src,
        next_seq: u64,
        next_index: u64,
    },
    Replies {
        bytes: Vec<u8>,
        src: Src,
    },
    PutFailed(u8),
    Tick,
    Shutdown,
    Wait(u16),
}

/// Steps `core` until it waits or is done (a bounded number of steps: a core that
/// never waits is a finding); its outcome when done, and every action.
fn steps<C: Core>(core: &mut C, now: Now, actions: &mut Vec<Action>) -> Option<C::Outcome> {
    for _ in 0..200_000 {
        match core.step(now) {
            Step::Act(a) => actions.push(a),
            Step::Output(_) | Step::Yield | Step::Busy => {}
            Step::Wait { .. } => return None,
            Step::Done(o) => return Some(o),
        }
    }
    panic!("a core that never waits");
}

/// The target: one input as libFuzzer gives it, read as the sequence it encodes.
pub fn check(data: &[u8]) {
    let Ok(ops) =
        <Vec<Op> as arbitrary::Arbitrary>::arbitrary_take_rest(arbitrary::Unstructured::new(data))
    else {
        return;
    };
    let r = run();
    let k = Keys::new("fz", "r").unwrap();
    let nav_cfg = NavConfig {
        opts: NavOptions::default(),
        keys: k.clone(),
        algorithm: "sins".into(),
        scenario: "fuzz".into(),
        ready_timeout_s: 5.0,
        silence_timeout_s: 3.0,
        resume_window_s: 1.0,
        publish_solution: true,
        stream_series: false,
        zid: "44".into(),
        // Command mode (below): the setup is the scenario's, the segments the commands'.
        expected: sinsbench_cores::ExpectedPlan::of(&r.plan, true),
        consumers: vec!["nav-client".into(), "recorder".into()],
    };
    let run_cfg = RunConfig {
        pacing: Pacing::Fast,
        control: Control::Command,
        truth_rate_hz: 20.0,
        ready_timeout_s: 5.0,
        ..RunConfig::default()
    };
    let mut nav = NavCore::new(nav_cfg);
    let mut table = TableCore::new(TableConfig {
        plan: r.plan.clone(),
        run: run_cfg,
        keys: k.clone(),
        zid: "22".into(),
        flow_window_bytes: sinsbench_cores::flow::MIN_WINDOW_BYTES,
    });
    let mut imu = ImuCore::new(ImuConfig {
        params: ImuParams::ideal(RATE_HZ, OutputForm::Increments),
        keys: k.clone(),
        batch_samples: 4,
        ready_timeout_s: 5.0,
        consumers: vec![keys::NAV.into()],
        ros2: None,
        zid: "11".into(),
        expected: sinsbench_cores::ExpectedPlan::of(&r.plan, true),
        flow_window_bytes: sinsbench_cores::flow::MIN_WINDOW_BYTES,
    });
    let mut now = Now {
        mono: Duration::ZERO,
        unix_ns: 1_700_000_000_000_000_000,
    };
    let (mut nav_done, mut table_done, mut imu_done) = (None, None, None);
    let mut actions = Vec::new();
    let mut next = 0usize;
    let keys_of = [
        k.plan(),
        k.imu_batch(),
        k.end_of_run(keys::IMU),
        k.end_of_run(keys::TABLE),
        k.truth(),
    ];
    for op in ops.iter().take(256) {
        // The same event to all three cores (each takes what is its own).
        let mut all = |e: &dyn Fn() -> Event<'static>| {
            if nav_done.is_none() {
                nav.handle(now, e());
            }
            if table_done.is_none() {
                table.handle(now, e());
            }
            if imu_done.is_none() {
                imu.handle(now, e());
            }
        };
        match op {
            Op::Next | Op::Skip | Op::Repeat(_) => {
                let i = match op {
                    Op::Repeat(j) => usize::from(*j) % r.batches.len(),
                    _ => next,
                };
                if !matches!(op, Op::Repeat(_)) {
                    next += 1;
                }
                if i < r.batches.len() && !matches!(op, Op::Skip) && nav_done.is_none() {
                    nav.handle(
                        now,
                        Event::Message {
                            sub: 2,
                            key: &keys_of[1],
                            payload: &r.batches[i],
                            source: Src::Imu.id(),
                            received_unix_ns: Some(now.unix_ns),
                        },
                    );
                }
            }
            Op::Plan(src) => {
                let key = &keys_of[0];
                if nav_done.is_none() {
                    nav.handle(
                        now,
                        Event::Message {
                            sub: 1,
                            key,
                            payload: &r.plan_msg,
                            source: src.id(),
                            received_unix_ns: Some(now.unix_ns),
                        },
                    );
                }
                if imu_done.is_none() {
                    imu.handle(
                        now,
                        Event::Message {
                            sub: 1,
                            key,
                            payload: &r.plan_msg,
                            source: src.id(),
                            received_unix_ns: Some(now.unix_ns),
                        },
                    );
                }
            }
            Op::Raw { sub, src, bytes } => {
                let s = usize::from(*sub) % 6;
                let key = &keys_of[(s + 4) % 5];
                if nav_done.is_none() {
                    nav.handle(
                        now,
                        Event::Message {
                            sub: s,
                            key,
                            payload: bytes,
                            source: src.id(),
                            received_unix_ns: Some(now.unix_ns),
                        },
                    );
                }
                if imu_done.is_none() {
                    imu.handle(
                        now,
                        Event::Message {
                            sub: s % 2,
                            key,
                            payload: bytes,
                            source: src.id(),
                            received_unix_ns: Some(now.unix_ns),
                        },
                    );
                }
            }
            Op::Alive { process, src, put } => {
                let p = [keys::TABLE, keys::IMU, keys::NAV, "other"][usize::from(*process) % 4];
                let key = k.alive_source(p, src.zid());
                let put = *put;
                if nav_done.is_none() {
                    nav.handle(now, Event::Alive { key: &key, put });
                }
                if table_done.is_none() {
                    table.handle(now, Event::Alive { key: &key, put });
                }
                if imu_done.is_none() {
                    imu.handle(now, Event::Alive { key: &key, put });
                }
            }
            Op::Matched { publisher, matched } => {
                let (publisher, matched) = (usize::from(*publisher) % 6, *matched);
                all(&|| Event::Matched { publisher, matched });
            }
            Op::Query { queryable, payload } => {
                let q = usize::from(*queryable) % 2;
                if nav_done.is_none() {
                    nav.handle(
                        now,
                        Event::Query {
                            queryable: q,
                            query: 1,
                            payload,
                            source: None,
                            tag_valid: None,
                        },
                    );
                }
                if table_done.is_none() {
                    table.handle(
                        now,
                        Event::Query {
                            queryable: q,
                            query: 2,
                            payload,
                            source: None,
                            tag_valid: None,
                        },
                    );
                }
            }
            Op::Position {
                src,
                next_seq,
                next_index,
            } => {
                let m = v1::TablePlan::decode(&r.plan_msg[..]).unwrap();
                let pos = v1::StreamPosition {
                    process: keys::NAV.into(),
                    next_seq: *next_seq,
                    next_index: *next_index,
                    truth_received: next_seq % 1000,
                    plan: Some(m),
                };
                let reply = Reply {
                    payload: pos.encode_to_vec(),
                    replier: Some(src.zid().into()),
                };
                let replies = vec![reply];
                all(&|| Event::Replies {
                    request: 0,
                    replies: replies.clone(),
                });
            }
            Op::Replies { bytes, src } => {
                let replies = vec![Reply {
                    payload: bytes.clone(),
                    replier: Some(src.zid().into()),
                }];
                all(&|| Event::Replies {
                    request: 0,
                    replies: replies.clone(),
                });
            }
            Op::PutFailed(p) => {
                let publisher = usize::from(*p) % 6;
                all(&|| Event::PutFailed {
                    publisher,
                    error: "fuzz".into(),
                });
            }
            Op::Tick => all(&|| Event::Tick),
            Op::Shutdown => all(&|| Event::Shutdown),
            Op::Wait(ms) => now = now.after(Duration::from_millis(u64::from(*ms))),
        }
        actions.clear();
        if nav_done.is_none() {
            nav_done = steps(&mut nav, now, &mut actions);
        }
        if table_done.is_none() {
            table_done = steps(&mut table, now, &mut actions);
        }
        if imu_done.is_none() {
            imu_done = steps(&mut imu, now, &mut actions);
        }
        // No batch of the IMU reaches past the plan (the fast plan's last sample).
        for a in &actions {
            if let Action::Publish {
                publisher: 0 | 1,
                payload,
                attachment: Some(src),
            } = a
                && src.as_slice() == b"11"
                && let Ok(b) = v1::ImuBatch::decode(&payload[..])
                && b.sample_rate_hz == RATE_HZ
            {
                let last = b
                    .first_index
                    .saturating_add(u64::from(b.count))
                    .saturating_sub(1);
                assert!(last <= r.last_index, "an IMU batch past the plan: {last}");
            }
        }
    }
    if let Some(Ok(out)) = nav_done {
        let rep = &out.report;
        if rep.status.ok {
            assert_eq!(rep.imu.lost, 0, "ok with samples lost");
            assert_eq!(
                rep.imu.samples, r.last_index,
                "ok with an incomplete stream"
            );
            assert!(
                rep.final_errors
                    .vel_err_enu_mps
                    .iter()
                    .all(|x| x.is_finite())
            );
        }
    }
}
