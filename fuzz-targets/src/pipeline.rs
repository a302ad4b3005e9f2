//! The consumer pipeline and the navigator, as nav-client runs them, fed an arbitrary
//! sequence of messages: the real stream of a short run (in order, repeated, dropped)
//! mixed with forged batches (from the IMU's own id, another session's, none), raw
//! bytes on every key, liveliness changes and end-of-run messages. Asserted:
//! - every operation returns (libFuzzer's timeout catches a hang) and the batches held
//!   stay within their bound;
//! - "ok" only for a complete stream: every sample of the plan navigated exactly once,
//!   in order, each one from a message with the announced IMU's id;
//! - with no forgery under the IMU's own id, an "ok" run navigated the real samples,
//!   bit for bit.
use arbitrary::Arbitrary;
use prost::Message;
use sinsbench_imu::generator::Imu;
use sinsbench_imu::wire::{BatchHeader, batch_to_wire};
use sinsbench_imu::{ImuParams, ImuSample, OutputForm};
use sinsbench_motion::config::BenchConfig;
use sinsbench_motion::plan::Plan;
use sinsbench_motion::wire::plan_to_wire;
use sinsbench_nav::report::{Ending, Identity};
use sinsbench_nav::session::{NavOptions, NavSession};
use sinsbench_proto::keys::Keys;
use sinsbench_proto::v1;
use sinsbench_stream::{MAX_HELD_SAMPLES, Msg, Pipeline};
use std::sync::{Arc, OnceLock};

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
[[plan.segment]]
kind = "hold"
duration_s = 0.05
"#;

const RATE_HZ: u32 = 200;
const BATCH: usize = 4;

/// The run: its plan, the plan message, the real batches (encoded) and their samples.
struct Run {
    plan: Arc<Plan>,
    plan_msg: Vec<u8>,
    imu: ImuParams,
    batches: Vec<(v1::ImuBatch, Vec<ImuSample>)>,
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
        let mut plan_wire = plan_to_wire(&plan);
        plan_wire.truth_rate_hz = 0.0;
        let mut imu = ImuParams::ideal(RATE_HZ, OutputForm::Increments);
        imu.delays.accel_delay_ns = [1_000_000, 0, 0];
        let mut g = Imu::new(plan.clone(), imu.clone());
        let last_index = g.last_index_at(plan.duration_s());
        let mut batches = Vec::new();
        let mut seq = 0;
        while g.next_index() <= last_index {
            let mut s = Vec::new();
            while s.len() < BATCH && g.next_index() <= last_index {
                s.push(g.next_sample());
            }
            let header = BatchHeader {
                seq,
                first_index: s[0].index,
                rate_hz: RATE_HZ,
                form: imu.form,
                delays: imu.delays,
                plan_revision: 0,
            };
            batches.push((batch_to_wire(&header, &s), s));
            seq += 1;
        }
        Run {
            plan,
            plan_msg: plan_wire.encode_to_vec(),
            imu,
            batches,
            last_index,
        }
    })
}

#[derive(Arbitrary, Debug, Clone, Copy)]
enum Src {
    Imu,
    Table,
    Other,
    None,
}

impl Src {
    fn id(self) -> Option<&'static [u8]> {
        match self {
            Src::Imu => Some(b"11"),
            Src::Table => Some(b"22"),
            Src::Other => Some(b"33"),
            Src::None => None,
        }
    }
}

#[derive(Arbitrary, Debug)]
enum Op {
    /// The next real batch.
    Next,
    /// The next real batch is lost.
    Skip,
    /// A real batch again (by position).
    Repeat(u8),
    /// A real batch with fields changed, from `src`.
    Forge {
        src: Src,
        which: u8,
        seq_delta: i64,
        index_delta: i64,
        count: Option<u32>,
        revision: Option<u32>,
        value: Option<f64>,
        delay: Option<i64>,
    },
    /// Raw bytes on a key.
    Raw { key: u8, src: Src, bytes: Vec<u8> },
    /// A liveliness token of a role appears or goes away.
    Alive { imu: bool, src: Src, put: bool },
    /// An IMU end-of-run.
    ImuEnd {
        src: Src,
        last_seq: u64,
        last_index: u64,
        complete: bool,
    },
    /// Time passes (ms): the pipeline is fed the time of every message.
    Wait(u16),
}

/// The target: one input as libFuzzer gives it, read as the sequence it encodes.
pub fn check(data: &[u8]) {
    let Ok(ops) =
        <Vec<Op> as arbitrary::Arbitrary>::arbitrary_take_rest(arbitrary::Unstructured::new(data))
    else {
        return;
    };
    let r = run();
    let keys = Keys::new("fz", "r").unwrap();
    let mut p = Pipeline::new(&keys, "fuzz", true);
    p.on_alive(&keys.alive_source("table-sim", "22"), true);
    p.on_alive(&keys.alive_source("imu-emu", "11"), true);
    let plan_key = keys.plan();
    assert!(p.on_first_plan(&Msg {
        key: &plan_key,
        payload: &r.plan_msg,
        source: Some(b"22"),
    }));
    let mut nav = NavSession::new(r.plan.clone(), r.imu.clone(), NavOptions::default());
    // Samples navigated: (index, the real sample's bits?) in order.
    let mut navigated: Vec<(u64, bool)> = Vec::new();
    let mut forged_as_imu = false;
    let mut next = 0usize;
    let batch_key = keys.imu_batch();
    let mut now = std::time::Duration::ZERO;
    let feed = |p: &mut Pipeline,
                now: std::time::Duration,
                nav: &mut NavSession,
                navigated: &mut Vec<(u64, bool)>,
                bytes: &[u8],
                src: Option<&[u8]>| {
        if let Some(b) = p.on_batch(
            &Msg {
                key: &batch_key,
                payload: bytes,
                source: src,
            },
            now,
        ) {
            for s in &b.samples {
                let real = r.batches.iter().flat_map(|(_, ss)| ss).any(|x| x == s);
                if nav.push(s).is_some() {
                    navigated.push((s.index, real));
                }
            }
        }
    };
    for op in ops.iter().take(256) {
        match op {
            Op::Next | Op::Skip | Op::Repeat(_) => {
                let i = match op {
                    Op::Repeat(k) => usize::from(*k) % r.batches.len(),
                    _ => next,
                };
                if i >= r.batches.len() {
                    continue;
                }
                if !matches!(op, Op::Repeat(_)) {
                    next += 1;
                }
                if matches!(op, Op::Skip) {
                    continue;
                }
                let (m, _) = &r.batches[i];
                feed(
                    &mut p,
                    now,
                    &mut nav,
                    &mut navigated,
                    &m.encode_to_vec(),
                    Some(b"11"),
                );
            }
            Op::Forge {
                src,
                which,
                seq_delta,
                index_delta,
                count,
                revision,
                value,
                delay,
            } => {
                let (m, _) = &r.batches[usize::from(*which) % r.batches.len()];
                let mut m = m.clone();
                m.seq = m.seq.wrapping_add_signed(*seq_delta);
                m.first_index = m.first_index.wrapping_add_signed(*index_delta);
                if let Some(c) = count {
                    m.count = *c;
                }
                if let Some(v) = revision {
                    m.plan_revision = *v;
                }
                if let Some(v) = value {
                    m.dv_body_mps.iter_mut().for_each(|x| *x += v);
                }
                if let Some(d) = delay {
                    m.accel_delay_ns[1] = *d;
                }
                if matches!(src, Src::Imu) {
                    forged_as_imu = true;
                }
                feed(
                    &mut p,
                    now,
                    &mut nav,
                    &mut navigated,
                    &m.encode_to_vec(),
                    src.id(),
                );
            }
            Op::Raw { key, src, bytes } => {
                let k = match key % 5 {
                    0 => keys.plan(),
                    1 => keys.imu_batch(),
                    2 => keys.end_of_run("imu-emu"),
                    3 => keys.end_of_run("table-sim"),
                    _ => keys.truth(),
                };
                if matches!(src, Src::Imu) && key % 5 == 1 {
                    forged_as_imu = true;
                }
                if k == batch_key {
                    feed(&mut p, now, &mut nav, &mut navigated, bytes, src.id());
                } else if k == plan_key {
                    let before = p.plan().clone();
                    let released = p.on_plan(
                        &Msg {
                            key: &k,
                            payload: bytes,
                            source: src.id(),
                        },
                        |q| {
                            q.first_change_after(&before)
                                .map(|_| ())
                                .ok_or_else(|| "not an extension".to_string())
                        },
                    );
                    // A closed plan: nothing may be released by a later message.
                    assert!(released.is_empty());
                } else {
                    p.on_message(
                        &Msg {
                            key: &k,
                            payload: bytes,
                            source: src.id(),
                        },
                        now,
                    );
                }
            }
            Op::Alive { imu, src, put } => {
                // Another session may become the IMU (after the real one went away):
                // what it sends is then the IMU's stream, forged or not.
                forged_as_imu |= *imu;
                let id = src
                    .id()
                    .map_or("00".to_string(), |b| String::from_utf8_lossy(b).into());
                let key = keys.alive_source(if *imu { "imu-emu" } else { "table-sim" }, &id);
                p.on_alive(&key, *put);
            }
            Op::ImuEnd {
                src,
                last_seq,
                last_index,
                complete,
            } => {
                let e = v1::EndOfRun {
                    process: "imu-emu".into(),
                    last_seq: *last_seq,
                    batches: last_seq.saturating_add(1),
                    last_sample_index: *last_index,
                    reason: if *complete {
                        "plan complete"
                    } else {
                        "interrupted"
                    }
                    .into(),
                    ..Default::default()
                };
                p.on_imu_end(&Msg {
                    key: &keys.end_of_run("imu-emu"),
                    payload: &e.encode_to_vec(),
                    source: src.id(),
                });
            }
            Op::Wait(ms) => {
                now += std::time::Duration::from_millis(u64::from(*ms));
                // Quiet is measured on the time given, never beyond it.
                assert!(p.quiet(now) <= now);
            }
        }
        let (held_batches, held_samples) = p.held();
        assert!(
            held_samples <= MAX_HELD_SAMPLES,
            "{held_batches} batches held"
        );
    }
    let closing = p.close(true);
    nav.count_missing_through(closing.last_index);
    let mut report = nav.report(&Identity::default());
    report.conclude(
        p.stream.clone(),
        &Ending {
            imu_cut_short: closing.imu_cut_short,
            interrupted: false,
            silence_timeout_s: 1.0,
            solution_problem: None,
        },
    );
    if report.status.ok {
        let want: Vec<u64> = (1..=r.last_index).collect();
        let got: Vec<u64> = navigated.iter().map(|(k, _)| *k).collect();
        assert_eq!(
            got, want,
            "ok with an incomplete or disordered stream: {:?}",
            report.stream
        );
        assert!(report.is_finite());
        if !forged_as_imu {
            assert!(
                navigated.iter().all(|(_, real)| *real),
                "ok with samples no IMU published"
            );
        }
    }
}
