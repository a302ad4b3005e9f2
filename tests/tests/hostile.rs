//! Hostile input against the three services as separate processes: forged messages on
//! our keys during a realtime run (with and without the real IMU's source id), a killed
//! table, a consumer that dies mid-run, and configs at and past the documented limits.
//! Each trial must end within a bounded time, with a verdict that names the right cause
//! (docs/protocol.md, "What a consumer accepts" and "Verdicts and exit codes").

use prost::Message;
use sinsbench_proto::v1;
use sinsbench_tests::{
    bin_dir, free_port, peer_bus, report, send_signal, start_services, start_services_on, temp_dir,
    wait_bounded, write_scenario,
};
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

/// A 1-axis plan of 5.68 s (hold 1 s, a 90 deg move at 90 deg/s, hold 2 s) at 200 Hz in
/// batches of 20 (10 batches a second), wall-clock paced so that an attacker can act
/// mid-run.
const IMU_AND_RUN: &str = r#"
[imu]
rate_hz = 200
accel_delay_ns = [1000000, 0, 0]
[run]
pacing = "realtime"
batch_samples = 20
silence_timeout_s = 3.0
ready_timeout_s = 5.0
"#;

fn plan() -> String {
    format!("{}{IMU_AND_RUN}", sinsbench_tests::ROTATE_90_PLAN)
}

/// The plan with the table also waiting for the token `alive/forger`, which a forger
/// raises once its forgeries are out: they surely come before the table starts.
fn plan_waiting_for_forger() -> String {
    plan().replace(
        "[run]\n",
        "[run]\nwait_for = [\"imu-emu\", \"nav-client\", \"forger\"]\n",
    )
}

/// The services' flags for a run key in `dir` (a fixed 32-byte key) when `keyed`.
fn run_key_args(dir: &Path, keyed: bool) -> Vec<String> {
    if !keyed {
        return Vec::new();
    }
    let key = dir.join("run.key");
    std::fs::write(&key, b"a run key of thirty-two bytes!!!").unwrap();
    vec!["--auth-key".to_string(), key.display().to_string()]
}

/// The logs of `children` once each has exited (each given 20 s: the table and the IMU
/// stay until the run's consumers are gone).
fn exit_logs(children: &mut [(String, std::process::Child)]) -> String {
    let mut logs = String::new();
    for (_, c) in children {
        let _ = wait_bounded(c, Duration::from_secs(20));
        std::io::Read::read_to_string(c.stderr.as_mut().unwrap(), &mut logs).unwrap();
    }
    logs
}

/// An attacker's session on the run's network (connected to every service, no run
/// key), once `peers` are reachable from it. Peers do not relay (peer mode, no
/// gossip): a forgery reaches a service only over a connection of ours to it, which a
/// loaded machine may open late; their tokens, seen here, show those connections up.
async fn attacker(
    ports: &[u16; 3],
    run_id: &str,
    peers: &[&str],
) -> (zenoh::Session, sinsbench_bus::Keys) {
    let bus = peer_bus(ports, run_id);
    let keys = bus.keys().unwrap();
    let s = bus.open().await.unwrap();
    let (_stop, never) = tokio::sync::watch::channel(false);
    sinsbench_bus::wait_for_peers(&s, &keys, peers, Duration::from_secs(15), &never)
        .await
        .expect("the services reachable from the attacker's session");
    (s, keys)
}

/// A forged copy of a real batch: `edit` changes it; `as_imu` puts the real IMU's
/// source id on it (a forger that copied it), otherwise it carries its own session's.
struct Forgery {
    name: &'static str,
    as_imu: bool,
    edit: fn(&mut v1::ImuBatch),
}

/// Runs the realtime plan while an attacker session watches the real batches and, at
/// the fifth one, publishes each forgery (and a forged IMU end-of-run); with `hijack`,
/// it also publishes, as soon as the plan is out and before the IMU's first batch, a
/// first batch of its own (seq 0, other delays, with its own id and with none).
/// Returns nav-client's report and exit status.
fn run_attacked(
    run_id: &str,
    forgeries: &'static [Forgery],
    hijack: bool,
) -> (serde_json::Value, bool, f64) {
    run_attacked_with(run_id, forgeries, hijack, false)
}

/// [`run_attacked`]; with `keyed`, the services share a run key (`--auth-key`, the
/// attacker has none) and the attacker also forges an end-of-run under the IMU's
/// copied attachment.
fn run_attacked_with(
    run_id: &str,
    forgeries: &'static [Forgery],
    hijack: bool,
    keyed: bool,
) -> (serde_json::Value, bool, f64) {
    let dir = temp_dir(run_id);
    let sc = write_scenario(&dir, "attacked.toml", &plan());
    let args = run_key_args(&dir, keyed);
    let (mut procs, ports) = sinsbench_tests::start_services_with(&sc, &dir, run_id, &args);
    let t0 = Instant::now();
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let bus = peer_bus(&ports, run_id);
        let keys = bus.keys().unwrap();
        let s = bus.open().await.unwrap();
        // Peers do not relay (peer mode, no gossip): a forgery reaches nav-client only
        // over a connection of ours to it, which a loaded machine may open late. Its
        // token, seen here, shows that connection is up.
        // Subscribed before the wait: the table announces its plan as soon as its
        // consumers are up, which can be before the wait below returns.
        let plans = s.declare_subscriber(keys.plan()).await.unwrap();
        let (_stop, never) = tokio::sync::watch::channel(false);
        sinsbench_bus::wait_for_peers(&s, &keys, &["nav-client"], Duration::from_secs(15), &never)
            .await
            .expect("nav-client reachable from the attacker's session");
        let sub = s.declare_subscriber(keys.imu_batch()).await.unwrap();
        if hijack {
            // A plan missed all the same must not hold the forgeries past the run (it
            // lasts ~6 s).
            let _ = tokio::time::timeout(Duration::from_secs(2), plans.recv_async()).await;
            let first = v1::ImuBatch {
                seq: 0,
                first_index: 1,
                count: 1,
                sample_rate_hz: 200,
                form: v1::ImuForm::Increments as i32,
                accel_delay_ns: vec![0, 0, 0],
                gyro_delay_ns: vec![0, 0, 0],
                dtheta_body_rad: vec![0.0; 3],
                dv_body_mps: vec![0.0, 0.0, 0.049],
                ..Default::default()
            };
            s.put(keys.imu_batch(), first.encode_to_vec())
                .attachment(s.zid().to_string().into_bytes())
                .await
                .unwrap();
            s.put(keys.imu_batch(), first.encode_to_vec())
                .await
                .unwrap();
        }
        let mut seen = 0;
        let deadline = tokio::time::Instant::now() + Duration::from_secs(15);
        while let Ok(Ok(sample)) = tokio::time::timeout_at(deadline, sub.recv_async()).await {
            seen += 1;
            if seen < 5 {
                continue;
            }
            let real = v1::ImuBatch::decode(&*sample.payload().to_bytes()).unwrap();
            let imu_id = sample.attachment().unwrap().to_bytes().to_vec();
            let own_id = s.zid().to_string().into_bytes();
            for f in forgeries {
                let mut m = real.clone();
                (f.edit)(&mut m);
                let id = if f.as_imu { &imu_id } else { &own_id };
                eprintln!("forging: {}", f.name);
                s.put(keys.imu_batch(), m.encode_to_vec())
                    .attachment(id.clone())
                    .await
                    .unwrap();
            }
            // A forged end-of-run and plan from the attacker's own session.
            let eor = v1::EndOfRun {
                process: "imu-emu".into(),
                last_seq: 0,
                batches: 1,
                reason: "plan complete".into(),
                ..Default::default()
            };
            s.put(keys.end_of_run("imu-emu"), eor.encode_to_vec())
                .await
                .unwrap();
            if keyed {
                let early = v1::EndOfRun {
                    reason: "forged: gyro overheated".into(),
                    ..eor
                };
                s.put(keys.end_of_run("imu-emu"), early.encode_to_vec())
                    .attachment(imu_id.clone())
                    .await
                    .unwrap();
            }
            break;
        }
        s.close().await.unwrap();
    });
    let status = wait_bounded(&mut procs.children[0].1, Duration::from_secs(30));
    (report(&dir), status.success(), t0.elapsed().as_secs_f64())
}

/// The samples of the plan at 200 Hz (increments: indices 1..=200 * duration).
fn samples() -> u64 {
    let d = sinsbench_scenario::Scenario::parse("p.toml", &plan())
        .and_then(|s| s.plan())
        .unwrap()
        .duration_s();
    (d * 200.0 + 1e-9).floor() as u64
}

fn assert_complete(r: &serde_json::Value) {
    assert_eq!(r["status"]["ok"], true, "{}", r["status"]);
    assert_eq!(r["imu"]["samples"], samples(), "{}", r["stream"]);
    assert_eq!(r["imu"]["lost"], 0);
    assert_eq!(r["stream"]["lost_batches"], 0);
    assert_eq!(r["stream"]["out_of_order_batches"], 0);
}

#[test]
fn forged_batches_with_the_imus_own_id_are_refused_and_the_run_completes() {
    // A forger that copied the IMU's source id: an index jump (+1e12 and to 2^64 - 2),
    // seq = u64::MAX, a plan revision of a closed plan, 1e300 values, delays of
    // i64::MIN. Each is refused by the index, revision or value rules, none is caught
    // up to sample by sample, and the real batch with the same seq is navigated.
    static F: [Forgery; 6] = [
        Forgery {
            name: "index jump +1e12",
            as_imu: true,
            edit: |m| {
                m.seq += 1;
                m.first_index += 1_000_000_000_000;
                m.count = 1;
                m.dtheta_body_rad.truncate(3);
                m.dv_body_mps.truncate(3);
            },
        },
        Forgery {
            name: "index 2^64 - 2",
            as_imu: true,
            edit: |m| {
                m.seq += 1;
                m.first_index = u64::MAX - 1;
                m.count = 1;
                m.dtheta_body_rad.truncate(3);
                m.dv_body_mps.truncate(3);
            },
        },
        Forgery {
            name: "seq u64::MAX",
            as_imu: true,
            edit: |m| m.seq = u64::MAX,
        },
        Forgery {
            name: "plan revision 1 of a closed plan",
            as_imu: true,
            edit: |m| {
                m.seq += 1;
                m.first_index += u64::from(m.count);
                m.plan_revision = 1;
            },
        },
        Forgery {
            name: "1e300 values",
            as_imu: true,
            edit: |m| {
                m.seq += 1;
                m.first_index += u64::from(m.count);
                m.dv_body_mps.iter_mut().for_each(|x| *x = 1e300);
            },
        },
        Forgery {
            name: "delays i64::MIN",
            as_imu: true,
            edit: |m| {
                m.seq += 1;
                m.first_index += u64::from(m.count);
                m.accel_delay_ns[0] = i64::MIN;
            },
        },
    ];
    let (r, ok, wall_s) = run_attacked("hostile-as-imu", &F, false);
    assert!(ok, "{}", r["status"]);
    assert_complete(&r);
    // The 4 decodable batches that break a rule are refused; the two with bad values
    // are malformed; the forged end-of-run (attacker's own id) is foreign.
    assert!(
        r["stream"]["refused_messages"].as_u64().unwrap() >= 4,
        "{}",
        r["stream"]
    );
    assert!(
        r["stream"]["malformed_messages"].as_u64().unwrap() >= 2,
        "{}",
        r["stream"]
    );
    assert!(
        r["stream"]["foreign_messages"].as_u64().unwrap() >= 1,
        "{}",
        r["stream"]
    );
    assert!(
        r["stream"]["first_refusal"]
            .as_str()
            .unwrap()
            .contains("expected a start"),
        "{}",
        r["stream"]
    );
    // The plan lasts 5.7 s; start-up and the end handshake take ~2 s more.
    assert!(wall_s < 15.0, "took {wall_s} s");
}

/// With a run key shared by the services (`--auth-key`, docs/protocol.md "Run keys"),
/// the forgeries that a copied session id could otherwise slip in (a seq gap, a
/// zero-valued next batch, other delays mid-run, an index jump, seq u64::MAX, a
/// hijacking first batch, an early end-of-run) carry no valid tag: every one is
/// foreign, nothing is refused or lost, and the run is ok.
#[test]
fn with_a_run_key_every_copied_id_forgery_is_foreign_and_the_run_is_ok() {
    static F: [Forgery; 5] = [
        Forgery {
            name: "seq gap of 5",
            as_imu: true,
            edit: |m| {
                m.seq += 5;
                m.first_index += 5 * u64::from(m.count);
            },
        },
        Forgery {
            name: "the next batch, all values zero",
            as_imu: true,
            edit: |m| {
                m.seq += 1;
                m.first_index += u64::from(m.count);
                m.dv_body_mps.iter_mut().for_each(|x| *x = 0.0);
                m.dtheta_body_rad.iter_mut().for_each(|x| *x = 0.0);
            },
        },
        Forgery {
            name: "other delays mid-run",
            as_imu: true,
            edit: |m| {
                m.seq += 1;
                m.first_index += u64::from(m.count);
                m.accel_delay_ns[0] = 0;
            },
        },
        Forgery {
            name: "index jump +1e12",
            as_imu: true,
            edit: |m| {
                m.seq += 1;
                m.first_index += 1_000_000_000_000;
            },
        },
        Forgery {
            name: "seq u64::MAX",
            as_imu: true,
            edit: |m| m.seq = u64::MAX,
        },
    ];
    let (r, ok, wall_s) = run_attacked_with("hostile-keyed", &F, true, true);
    let st = &r["stream"];
    assert!(ok, "{} {st}", r["status"]);
    assert_complete(&r);
    assert_eq!(st["refused_messages"], 0, "{st}");
    assert_eq!(st["malformed_messages"], 0, "{st}");
    // 5 batches, 2 hijacking first batches, 2 end-of-runs.
    assert!(st["foreign_messages"].as_u64().unwrap() >= 9, "{st}");
    let first = st["first_foreign"].as_str().unwrap();
    assert!(first.contains("run-key tag"), "{first}");
    assert!(wall_s < 15.0, "took {wall_s} s");
}

#[test]
fn forged_batches_from_another_session_are_foreign_and_change_nothing() {
    // Forgeries carrying the attacker's own session id: a first batch with other
    // delays sent before the IMU's (which used to fix the header and get all 300 real
    // batches rejected), a seq jump of 1000 (which used to count 55 800 samples lost),
    // a batch with other delays mid-run, the next batch with all-zero values. All are
    // foreign.
    static F: [Forgery; 3] = [
        Forgery {
            name: "seq + 1000",
            as_imu: false,
            edit: |m| {
                m.seq += 1000;
                m.first_index += 1000 * u64::from(m.count);
            },
        },
        Forgery {
            name: "other delays",
            as_imu: false,
            edit: |m| {
                m.seq += 1;
                m.first_index += u64::from(m.count);
                m.accel_delay_ns = vec![0, 0, 0];
            },
        },
        Forgery {
            name: "zeros",
            as_imu: false,
            edit: |m| {
                m.seq += 1;
                m.first_index += u64::from(m.count);
                m.dv_body_mps.iter_mut().for_each(|x| *x = 0.0);
            },
        },
    ];
    let (r, ok, _) = run_attacked("hostile-foreign", &F, true);
    assert!(ok, "{}", r["status"]);
    assert_complete(&r);
    // The report lists who sent what: the IMU's announced session, and the forger's
    // session and the messages without an id as foreign senders on the IMU's keys.
    let sessions = r["stream"]["sessions"].as_array().expect("stream.sessions");
    let on_imu = |announced: bool| {
        sessions
            .iter()
            .filter(|x| x["role"] == "imu-emu" && x["announced"] == announced)
            .count()
    };
    assert_eq!(on_imu(true), 1, "{sessions:?}");
    assert!(
        on_imu(false) >= 2,
        "the forger and the id-less sender: {sessions:?}"
    );
    // Three batches and the end-of-run.
    assert!(
        r["stream"]["foreign_messages"].as_u64().unwrap() >= 4,
        "{}",
        r["stream"]
    );
    assert_eq!(r["stream"]["refused_messages"], 0, "{}", r["stream"]);
    // The step law is intact: docs/physics.md#unequal-delays, the 90 deg move about
    // North turns instrument axes 1 (tau = 1 ms) and 3 (tau = 0), so at gamma = pi/2
    // (sin 2 gamma = 0) |dV_East| = g (tau_1 + tau_3)/2 (pi/2). Within 0.5 %: the
    // closed form leaves out Coriolis and Schuler terms (~1e-4 over the 1.7 s move).
    let g = sins_core::earth::normal_gravity_mps2(55.75f64.to_radians(), 150.0);
    let mv = &r["segments"][1];
    let dv = mv["dv_enu_mps"][0].as_f64().unwrap().abs();
    let want = g * 0.5e-3 * std::f64::consts::FRAC_PI_2;
    assert!((dv / want - 1.0).abs() < 5e-3, "{dv} vs {want}");
}

/// A forger that copied the table's session id from its liveliness token announces a
/// plan at another site (latitude 10°) before the table does: nav-client and imu-emu
/// take only the scenario's plan (docs/protocol.md, "The plan is the scenario's"), so
/// the run ends ok on the scenario's own plan, its hash in the report, the forgery
/// counted as refused with what differs. A second forgery, a plan of 100 000 segments
/// (6 MB) under the same id, is refused from its segment count read off the wire,
/// before it is decoded. The table waits for the forger's token (`wait_for`), which
/// it raises only after its forgeries are out: they come first.
/// The forgeries of the test below, under `run_id`; with `keyed`, the services share a
/// run key. nav-client's exit, its log, its report and the scenario's plan message.
fn forge_first_plans(
    run_id: &str,
    keyed: bool,
) -> (bool, String, serde_json::Value, v1::TablePlan) {
    let dir = temp_dir(run_id);
    let body = plan_waiting_for_forger();
    let sc = write_scenario(&dir, "forged_plan.toml", &body);
    let scenario = sinsbench_scenario::Scenario::load(&sc).unwrap();
    let own = sinsbench_motion::wire::plan_to_wire(&scenario.plan().unwrap());
    let mut forged = own.clone();
    forged
        .setup
        .as_mut()
        .unwrap()
        .site
        .as_mut()
        .unwrap()
        .latitude_rad = 10f64.to_radians();
    let args = run_key_args(&dir, keyed);
    let (mut procs, ports) = sinsbench_tests::start_services_with(&sc, &dir, run_id, &args);
    let rt = tokio::runtime::Runtime::new().unwrap();
    let _forger = rt.block_on(async {
        let (s, keys) = attacker(&ports, run_id, &["nav-client", "imu-emu", "table-sim"]).await;
        let tokens = s
            .liveliness()
            .get(keys.alive_any("table-sim"))
            .await
            .unwrap();
        let mut table_zid = None;
        while let Ok(r) = tokens.recv_async().await {
            if let Ok(sample) = r.result() {
                let key = sample.key_expr().as_str().to_string();
                table_zid = keys.alive_of(&key).and_then(|(_, z)| z.map(str::to_string));
            }
        }
        let table_zid = table_zid.expect("the table's token names its session");
        let mut huge = own.clone();
        huge.segments = vec![own.segments[0].clone(); 100_000];
        for m in [&forged, &forged, &huge] {
            s.put(keys.plan(), m.encode_to_vec())
                .attachment(table_zid.clone().into_bytes())
                .await
                .unwrap();
        }
        let token = s
            .liveliness()
            .declare_token(keys.alive("forger"))
            .await
            .unwrap();
        (s, token)
    });
    let status = wait_bounded(&mut procs.children[0].1, Duration::from_secs(40));
    let mut log = String::new();
    std::io::Read::read_to_string(procs.children[0].1.stderr.as_mut().unwrap(), &mut log).unwrap();
    (status.success(), log, report(&dir), own)
}

#[test]
fn a_forged_first_plan_under_the_tables_copied_id_is_refused_and_the_run_is_the_scenarios() {
    let (ok, log, r, own) = forge_first_plans("hostile-forged-plan", false);
    assert!(ok, "{}", r["status"]);
    assert_complete(&r);
    let st = &r["stream"];
    assert!(
        log.contains("a plan of 100000 segments, not the scenario's 3 (not decoded)"),
        "{log}"
    );
    assert_eq!(st["refused_messages"], 3, "{st}");
    assert_eq!(
        st["plan_hash"].as_str(),
        Some(sinsbench_stream::plan_hash(&own).as_str()),
        "the run is the scenario's plan: {st}"
    );
    assert!(st["refused_messages"].as_u64() >= Some(1), "{st}");
    let why = st["first_refusal"].as_str().unwrap_or_default();
    assert!(
        why.contains("site") && why.contains("not the scenario's"),
        "{why}"
    );
}

/// The same forged plans (another site; 100 000 segments) under the table's copied id,
/// with a run key shared by the services: they carry no valid tag, so they are
/// foreign, not even refused, and the run is the scenario's.
#[test]
fn with_a_run_key_a_forged_first_plan_is_foreign() {
    let (ok, _, r, own) = forge_first_plans("hostile-forged-plan-keyed", true);
    let st = &r["stream"];
    assert!(ok, "{} {st}", r["status"]);
    assert_complete(&r);
    assert_eq!(st["refused_messages"], 0, "{st}");
    assert!(st["foreign_messages"].as_u64() >= Some(3), "{st}");
    assert!(
        st["first_foreign"]
            .as_str()
            .unwrap_or_default()
            .contains("run-key tag"),
        "{st}"
    );
    assert_eq!(
        st["plan_hash"].as_str(),
        Some(sinsbench_stream::plan_hash(&own).as_str())
    );
}

/// nav-client stopped (SIGSTOP) for 15 s mid-run, past Zenoh's 10 s lease: whatever
/// its streams then show, its verdict says first that it did not run itself (a gap of
/// its own clock), not that a publisher failed (docs/protocol.md, "Verdicts").
#[test]
fn a_navigator_that_was_stopped_itself_says_so_first() {
    let dir = temp_dir("hostile-sigstop");
    // The last hold long enough (16 s of plan in all) that the IMU still publishes
    // when its 10 s lease of the stopped navigator runs out: the navigator's stream is
    // then surely broken. With a plan that ends within the lease the whole stream can
    // wait in the navigator's socket and arrive complete after SIGCONT, and "ok" with
    // the stall noted is the right verdict (a stall of its own alone does not fail a
    // complete stream: the NavCore unit tests).
    let long = plan().replacen("duration_s = 2.0", "duration_s = 14.0", 1);
    assert_ne!(long, plan());
    let sc = write_scenario(&dir, "s.toml", &long);
    let (mut procs, ports) = start_services(&sc, &dir, "hostile-sigstop");
    // Stopped mid-stream: once the IMU's batches flow (a loaded machine can take
    // longer than the plan's first second to start the run).
    let rt = tokio::runtime::Runtime::new().unwrap();
    let _watcher = rt.block_on(async {
        let (s, keys) = attacker(&ports, "hostile-sigstop", &["imu-emu"]).await;
        let batches = s.declare_subscriber(keys.imu_batch()).await.unwrap();
        for _ in 0..5 {
            tokio::time::timeout(Duration::from_secs(20), batches.recv_async())
                .await
                .expect("the IMU's batches flow")
                .unwrap();
        }
        (s, batches)
    });
    send_signal(&procs.children[0].1, "-STOP");
    std::thread::sleep(Duration::from_secs(15));
    send_signal(&procs.children[0].1, "-CONT");
    let status = wait_bounded(&mut procs.children[0].1, Duration::from_secs(40));
    let r = report(&dir);
    assert!(!status.success(), "{}", r["status"]);
    let reason = r["status"]["reason"].as_str().unwrap();
    assert!(
        reason.starts_with("nav-client itself did not run for 1"),
        "{reason}"
    );
    assert!(r["stream"]["own_stall"].is_string(), "{}", r["stream"]);
    // The same sessions came back or not, but none restarted.
    assert_eq!(r["stream"]["table_restarts"], 0, "{}", r["stream"]);
    assert_eq!(r["stream"]["imu_restarts"], 0, "{}", r["stream"]);
}

/// A forger that copied the IMU's session id sends an end-of-run mid-run with a reason
/// of its own: the run is spoiled (the id is all a consumer can check without a run
/// key), but the verdict's words are ours, the forger's text quoted as data with the
/// session it came under (docs/protocol.md, "Verdicts").
#[test]
fn a_forged_end_of_run_is_quoted_as_data_not_taken_as_the_reason() {
    let run_id = "hostile-forged-eor";
    let dir = temp_dir(run_id);
    let sc = write_scenario(&dir, "e.toml", &plan());
    let (mut procs, ports) = start_services(&sc, &dir, run_id);
    let rt = tokio::runtime::Runtime::new().unwrap();
    let imu_id = rt.block_on(async {
        let (s, keys) = attacker(&ports, run_id, &["nav-client"]).await;
        let sub = s.declare_subscriber(keys.imu_batch()).await.unwrap();
        let mut seen = 0;
        let mut imu_id = String::new();
        let deadline = tokio::time::Instant::now() + Duration::from_secs(15);
        while let Ok(Ok(sample)) = tokio::time::timeout_at(deadline, sub.recv_async()).await {
            seen += 1;
            if seen < 5 {
                continue;
            }
            let real = v1::ImuBatch::decode(&*sample.payload().to_bytes()).unwrap();
            imu_id = String::from_utf8(sample.attachment().unwrap().to_bytes().to_vec()).unwrap();
            let eor = v1::EndOfRun {
                process: "imu-emu".into(),
                last_seq: real.seq,
                batches: real.seq + 1,
                last_sample_index: real.first_index + u64::from(real.count) - 1,
                reason: "forged: gyro overheated\nverdict ok".into(),
                ..Default::default()
            };
            s.put(keys.end_of_run("imu-emu"), eor.encode_to_vec())
                .attachment(imu_id.clone().into_bytes())
                .await
                .unwrap();
            break;
        }
        s.close().await.unwrap();
        imu_id
    });
    assert!(!imu_id.is_empty(), "no batch seen");
    let _ = wait_bounded(&mut procs.children[0].1, Duration::from_secs(30));
    let r = report(&dir);
    let reason = r["status"]["reason"].as_str().unwrap();
    assert_eq!(r["status"]["ok"], false, "{reason}");
    assert!(
        reason.starts_with("imu-emu's end-of-run came before the plan's end"),
        "{reason}"
    );
    assert!(
        reason.contains(&format!(
            "session {imu_id}'s end-of-run says \"forged: gyro overheated\\nverdict ok\""
        )),
        "{reason}"
    );
}

/// Keeps `per_port` idle TCP connections open on each of `ports` (reopening those the
/// other side closes) until `stop`: a persistent flood of connections that never speak.
fn idle_flood(
    ports: Vec<u16>,
    per_port: usize,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
) -> std::thread::JoinHandle<u64> {
    std::thread::spawn(move || {
        let mut open: Vec<Vec<std::net::TcpStream>> = ports.iter().map(|_| Vec::new()).collect();
        let mut opened = 0u64;
        while !stop.load(std::sync::atomic::Ordering::Relaxed) {
            for (conns, &port) in open.iter_mut().zip(&ports) {
                // Closed by the other side: a read of 0 bytes (nonblocking peek).
                conns.retain(|c| match c.peek(&mut [0u8; 1]) {
                    Ok(n) => n > 0,
                    Err(e) => e.kind() == std::io::ErrorKind::WouldBlock,
                });
                while conns.len() < per_port {
                    match std::net::TcpStream::connect(("127.0.0.1", port)) {
                        Ok(c) => {
                            c.set_nonblocking(true).unwrap();
                            conns.push(c);
                            opened += 1;
                        }
                        Err(_) => break,
                    }
                }
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        opened
    })
}

/// A persistent flood of 400 idle TCP connections on the ports of nav-client and
/// table-sim (reopened as they are dropped) before imu-emu starts and connects to
/// them: Zenoh drops a connection that has not finished its handshake after
/// `ACCEPT_TIMEOUT_MS` (2 s) and holds up to `ACCEPT_PENDING` at once
/// (sinsbench_bus::session), so imu-emu still connects and the run ends ok in its
/// usual time. With Zenoh's defaults (10 s, 100) the flood holds every accept slot and
/// imu-emu never gets in. nav-client's log says that it dropped them, and why.
#[test]
fn idle_connections_do_not_keep_a_peer_out() {
    use sinsbench_tests::spawn_service;
    let (dir, run_id) = (temp_dir("hostile-idle"), "hostile-idle");
    let sc = write_scenario(&dir, "i.toml", &plan());
    let ports = [
        sinsbench_tests::free_port(),
        sinsbench_tests::free_port(),
        sinsbench_tests::free_port(),
    ];
    let t0 = Instant::now();
    let mut procs = sinsbench_tests::Procs {
        children: vec![
            spawn_service(0, &sc, &dir, run_id, ports, &[]),
            spawn_service(2, &sc, &dir, run_id, ports, &[]),
        ],
    };
    // Both listening before the flood.
    for p in [ports[0], ports[2]] {
        while std::net::TcpStream::connect(("127.0.0.1", p)).is_err() {
            assert!(
                t0.elapsed() < Duration::from_secs(10),
                "port {p} never listened"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let flood = idle_flood(vec![ports[0], ports[2]], 400, stop.clone());
    std::thread::sleep(Duration::from_millis(1500));
    let t_imu = Instant::now();
    procs
        .children
        .push(spawn_service(1, &sc, &dir, run_id, ports, &[]));
    let status = wait_bounded(&mut procs.children[0].1, Duration::from_secs(45));
    let wall_s = t_imu.elapsed().as_secs_f64();
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let opened = flood.join().unwrap();
    let r = report(&dir);
    assert!(
        status.success(),
        "{} ({opened} idle connections)",
        r["status"]
    );
    assert_complete(&r);
    // The plan lasts 5.68 s in realtime; start-up, the start delay and the end take a
    // few seconds on a loaded 2-core machine: 20 s from imu-emu's start is well inside
    // the 30 s ready timeout that the flood ran the old defaults into.
    assert!(wall_s < 20.0, "{wall_s:.1} s ({opened} idle connections)");
    // And it is said when it happens, with the limit that dropped them.
    let mut logs = String::new();
    std::io::Read::read_to_string(procs.children[0].1.stderr.as_mut().unwrap(), &mut logs).unwrap();
    assert!(
        logs.contains(&format!(
            "that did not complete their handshake within {} ms (idle or half-open)",
            sinsbench_bus::session::ACCEPT_TIMEOUT_MS
        )),
        "{logs}"
    );
}

/// A foreign session, up before the table and the IMU start, answers their `ack/*`
/// query as a consumer would: a run in progress at another site, the IMU's next
/// sample at 2^62. Neither trusts it (it holds no consumer's token, and its plan is
/// not the scenario's; docs/protocol.md "Restarts"): the table announces the
/// scenario's plan, the IMU starts at sample 1, the run is ok.
#[test]
fn forged_stream_positions_from_a_foreign_session_are_ignored() {
    let run_id = "hostile-forged-ack";
    let dir = temp_dir(run_id);
    // The table waits for the forger's token: its query comes once the forger's link
    // is up, so the forged positions are surely among its replies.
    let body = plan_waiting_for_forger();
    let sc = write_scenario(&dir, "a.toml", &body);
    let scenario = sinsbench_scenario::Scenario::load(&sc).unwrap();
    let own = sinsbench_motion::wire::plan_to_wire(&scenario.plan().unwrap());
    let mut elsewhere = own.clone();
    elsewhere
        .setup
        .as_mut()
        .unwrap()
        .site
        .as_mut()
        .unwrap()
        .latitude_rad = 10f64.to_radians();
    let forger_port = sinsbench_tests::free_port();
    let rt = tokio::runtime::Runtime::new().unwrap();
    let (session, queryable, token) = rt.block_on(async {
        let mut b = peer_bus(&[forger_port; 3], run_id);
        b.connect.clear();
        b.listen = vec![format!("tcp/127.0.0.1:{forger_port}")];
        let keys = b.keys().unwrap();
        let s = b.open().await.unwrap();
        let zid = s.zid().to_string();
        let q = s
            .declare_queryable(keys.ack("nav-client"))
            .callback(move |query| {
                for (plan, next_index) in [(&elsewhere, 1u64 << 62), (&own, 1u64 << 62)] {
                    let pos = v1::StreamPosition {
                        process: "nav-client".into(),
                        next_seq: 7,
                        next_index,
                        truth_received: 9,
                        plan: Some(plan.clone()),
                    };
                    let _ = zenoh::Wait::wait(
                        query
                            .reply(query.key_expr().clone(), pos.encode_to_vec())
                            .attachment(zid.clone().into_bytes()),
                    );
                }
            })
            .await
            .unwrap();
        let token = s
            .liveliness()
            .declare_token(keys.alive("forger"))
            .await
            .unwrap();
        (s, q, token)
    });
    let ports = [
        sinsbench_tests::free_port(),
        sinsbench_tests::free_port(),
        sinsbench_tests::free_port(),
    ];
    let mut procs = sinsbench_tests::start_services_on(&sc, &dir, run_id, ports, &[forger_port]);
    let status = wait_bounded(&mut procs.children[0].1, Duration::from_secs(40));
    // The table and the IMU stay up until the run's consumers, the forger among them,
    // are gone.
    drop((queryable, token));
    rt.block_on(async { session.close().await }).unwrap();
    let logs = exit_logs(&mut procs.children[1..]);
    let r = report(&dir);
    assert!(status.success(), "{}\n{logs}", r["status"]);
    assert_complete(&r);
    assert_eq!(
        r["stream"]["plan_hash"].as_str(),
        Some(
            sinsbench_stream::plan_hash(&sinsbench_motion::wire::plan_to_wire(
                &scenario.plan().unwrap()
            ))
            .as_str()
        )
    );
    assert!(!logs.contains("resuming"), "{logs}");
    assert!(logs.contains("which holds no consumer's token"), "{logs}");
}

/// Under a run key, a forger that copies nav-client's session id (from its token) and
/// answers the table's and the IMU's `ack/*` query with the scenario's own plan and a
/// position inside it, the most believable forgery there is, is ignored: its reply has
/// no valid tag (docs/protocol.md, "Run keys"). Without a key the rules would have to
/// take it; with one, nothing is resumed and the run is ok from its first sample.
#[test]
fn with_a_run_key_forged_positions_under_a_copied_consumer_id_are_ignored() {
    let run_id = "hostile-keyed-ack";
    let dir = temp_dir(run_id);
    let sc = write_scenario(&dir, "a.toml", &plan_waiting_for_forger());
    let scenario = sinsbench_scenario::Scenario::load(&sc).unwrap();
    let own = sinsbench_motion::wire::plan_to_wire(&scenario.plan().unwrap());
    let forger_port = sinsbench_tests::free_port();
    let ports = [
        sinsbench_tests::free_port(),
        sinsbench_tests::free_port(),
        sinsbench_tests::free_port(),
    ];
    let keyed = run_key_args(&dir, true);
    let rt = tokio::runtime::Runtime::new().unwrap();
    let mut b = peer_bus(&[forger_port; 3], run_id);
    b.connect.clear();
    b.listen = vec![format!("tcp/127.0.0.1:{forger_port}")];
    let keys = b.keys().unwrap();
    // Listening before the services start, so that they connect to it.
    let s = rt.block_on(b.open()).unwrap();
    let mut children: Vec<_> = (0..3)
        .map(|i| {
            sinsbench_tests::spawn_service_with(i, &sc, &dir, run_id, ports, &[forger_port], &keyed)
        })
        .collect();
    let (session, queryable, token) = rt.block_on(async move {
        // nav-client's id, copied from its token.
        let nav_zid = loop {
            let replies = s
                .liveliness()
                .get(keys.alive_source("nav-client", "*"))
                .await
                .unwrap();
            let found = replies.recv_async().await.ok().and_then(|r| {
                let key = r.result().ok()?.key_expr().as_str().to_string();
                Some(key.rsplit('/').next()?.to_string())
            });
            if let Some(z) = found {
                break z;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        };
        let q = s
            .declare_queryable(keys.ack("nav-client"))
            .callback(move |query| {
                let pos = v1::StreamPosition {
                    process: "nav-client".into(),
                    next_seq: 3,
                    next_index: 301,
                    truth_received: 4,
                    plan: Some(own.clone()),
                };
                let _ = zenoh::Wait::wait(
                    query
                        .reply(query.key_expr().clone(), pos.encode_to_vec())
                        .attachment(nav_zid.clone().into_bytes()),
                );
            })
            .await
            .unwrap();
        // The table waits for our token, then asks `ack/*`. Our token goes out only once
        // the table's is seen here (over its own connection to us: peers do not relay),
        // so on that connection it follows our queryable: a token sent at connection
        // time may come before the queryable, and the table would ask too early.
        while s
            .liveliness()
            .get(keys.alive_source("table-sim", "*"))
            .await
            .unwrap()
            .recv_async()
            .await
            .is_err()
        {
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        let token = s
            .liveliness()
            .declare_token(keys.alive("forger"))
            .await
            .unwrap();
        (s, q, token)
    });
    let status = wait_bounded(&mut children[0].1, Duration::from_secs(40));
    drop((queryable, token));
    rt.block_on(async { session.close().await }).unwrap();
    let logs = exit_logs(&mut children[1..]);
    let r = report(&dir);
    assert!(status.success(), "{}\n{logs}", r["status"]);
    assert_complete(&r);
    assert!(!logs.contains("resuming"), "{logs}");
    assert!(
        logs.contains("no run-key tag"),
        "the forged reply named: {logs}"
    );
}

/// A message larger than our sessions accept (64 MiB, docs/protocol.md's bounds table)
/// is dropped by Zenoh's transport before its key is read: nothing of it reaches a
/// core, so only a count can show it. A foreign session sends one of 70 MiB on the
/// batches' key mid-run: the run is ok and complete, and nav-client's report counts
/// exactly that one message in `stream.dropped_for_size`.
#[test]
fn a_message_zenoh_drops_for_size_is_counted_in_the_report() {
    let run_id = "hostile-oversized";
    let dir = temp_dir(run_id);
    let sc = write_scenario(&dir, "a.toml", &plan());
    let (mut procs, ports) = sinsbench_tests::start_services(&sc, &dir, run_id);
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let (s, keys) = attacker(&ports, run_id, &["nav-client"]).await;
        let sub = s.declare_subscriber(keys.imu_batch()).await.unwrap();
        let mut seen = 0;
        let deadline = tokio::time::Instant::now() + Duration::from_secs(15);
        while let Ok(Ok(_)) = tokio::time::timeout_at(deadline, sub.recv_async()).await {
            seen += 1;
            if seen == 5 {
                // Blocking: under the drop policy (a put's default) the sender's own
                // queue would drop a message this large before it left.
                let big = vec![0x5a_u8; 70 << 20];
                s.put(keys.imu_batch(), big)
                    .congestion_control(zenoh::qos::CongestionControl::Block)
                    .await
                    .unwrap();
                break;
            }
        }
        assert_eq!(seen, 5, "the run's batches seen by the attacker");
        // The put returns once the message is queued: the session stays open until
        // the run is over, so that all of it is sent.
        let _ = wait_bounded(&mut procs.children[0].1, Duration::from_secs(30));
        s.close().await.unwrap();
    });
    let r = report(&dir);
    assert_complete(&r);
    assert_eq!(r["stream"]["dropped_for_size"], 1, "{}", r["stream"]);
    assert_eq!(r["stream"]["malformed_messages"], 0, "{}", r["stream"]);
}

#[test]
fn a_killed_table_is_named_in_the_verdict() {
    // table-sim is killed (SIGKILL) 2 s into the run; the IMU has the plan and goes
    // on, nav-client navigates it all, and its verdict names the table, not a count.
    let dir = temp_dir("hostile-table");
    let sc = write_scenario(&dir, "t.toml", &plan());
    let (mut procs, _) = start_services(&sc, &dir, "hostile-table");
    std::thread::sleep(Duration::from_millis(2000));
    send_signal(&procs.children[2].1, "-KILL");
    let status = wait_bounded(&mut procs.children[0].1, Duration::from_secs(30));
    let r = report(&dir);
    assert!(!status.success());
    assert_eq!(r["stream"]["table_gone"], true, "{}", r["stream"]);
    let reason = r["status"]["reason"].as_str().unwrap();
    assert!(reason.contains("table-sim disappeared"), "{reason}");
}

#[test]
fn a_consumer_dying_mid_run_is_named_by_the_publishers() {
    // nav-client is killed 2 s into the run: the IMU and the table have no subscriber
    // left; both end within their ready timeout (5 s) and say that a subscriber left
    // mid-run, not that peers were not ready.
    let dir = temp_dir("hostile-consumer");
    let sc = write_scenario(&dir, "c.toml", &plan());
    let (mut procs, _) = start_services(&sc, &dir, "hostile-consumer");
    std::thread::sleep(Duration::from_millis(2000));
    send_signal(&procs.children[0].1, "-KILL");
    for i in [1, 2] {
        let c = &mut procs.children[i].1;
        let status = wait_bounded(c, Duration::from_secs(20));
        assert!(!status.success());
        let mut err = String::new();
        std::io::Read::read_to_string(c.stderr.as_mut().unwrap(), &mut err).unwrap();
        assert!(
            err.contains("left mid-run"),
            "{}: {err}",
            procs.children[i].0
        );
        assert!(!err.contains("not ready"), "{err}");
    }
}

fn check(dir: &Path, name: &str, body: &str) -> (Option<i32>, String, f64) {
    let sc = write_scenario(dir, name, body);
    let t0 = Instant::now();
    let out = Command::new(bin_dir().join("table-sim"))
        .arg(&sc)
        .arg("--check")
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
        t0.elapsed().as_secs_f64(),
    )
}

#[test]
fn configs_past_the_limits_are_refused_at_once_naming_the_field() {
    let dir = temp_dir("hostile-config");
    let cases: &[(&str, &str, &str)] = &[
        ("duration_s = 2.0", "duration_s = 1e12", "at most 604800 s"),
        (
            "angle_deg = 90.0\nrate_deg_s = 90.0",
            "angle_deg = 720000000000.0\nrate_deg_s = 90.0",
            "at most 604800 s",
        ),
        (
            "rate_deg_s = 90.0",
            "rate_deg_s = 90.0\naccel_deg_s2 = 1e-300",
            "at most 604800 s",
        ),
        (
            "accel_delay_ns = [1000000, 0, 0]",
            "accel_delay_ns = [-9223372036854775808, 0, 0]",
            "imu.accel_delay_ns[1]",
        ),
        (
            "[run]",
            "[nav]\ncompensate_accel_delay_ns = [-9223372036854775808, 0, 0]\n[run]",
            "compensate_accel_delay_ns",
        ),
        // A tail is work and, with a series, memory: bounded as `[run] tail_s`.
        ("[run]", "[nav]\ntail_s = 1e9\n[run]", "nav.tail_s"),
        ("[run]", "[nav]\ntail_s = inf\n[run]", "nav.tail_s"),
        ("rate_hz = 200", "rate_hz = 0", "imu.rate_hz"),
        ("rate_hz = 200", "rate_hz = 1000.5", "rate_hz"),
        ("rate_hz = 200", "rate_hz = nan", "rate_hz"),
        ("rate_hz = 200", "rate_hz = -1000", "rate_hz"),
    ];
    for (i, (from, to, want)) in cases.iter().enumerate() {
        let (code, err, wall_s) = check(&dir, &format!("c{i}.toml"), &plan().replace(from, to));
        assert_eq!(code, Some(2), "{to}: {err}");
        assert!(err.contains(want), "{to}: {err}");
        assert!(wall_s < 5.0, "{to}: took {wall_s} s");
    }
    // The plan itself passes.
    let (code, err, _) = check(&dir, "ok.toml", &plan());
    assert_eq!(code, Some(0), "{err}");
}

/// 1200 s at 1 kHz in fast pacing, in batches of 100: 1.2 M samples, tens of MB of
/// batches, far more than the socket buffers and Zenoh's queues towards a peer can
/// hold.
fn long_fast_plan() -> String {
    let site_and_table = sinsbench_tests::ROTATE_90_PLAN
        .split("[[plan.segment]]")
        .next()
        .unwrap();
    format!(
        r#"{site_and_table}
[[plan.segment]]
kind = "hold"
duration_s = 1200.0
[imu]
rate_hz = 1000
[run]
batch_samples = 100
silence_timeout_s = 5.0
ready_timeout_s = 10.0
"#
    )
}

/// A peer subscribed to the batches that never reads (its callback never returns
/// while the run lasts), up before the services start and known to each of them from
/// its first connection. It is no required consumer: imu-emu paces the batches on
/// nav-client's flow reports and publishes them without blocking
/// (docs/protocol.md#flow), so the peer loses its own messages and the fast run
/// completes, whole, in its usual time. Before, imu-emu blocked on the peer's full
/// queue until Zenoh closed its link (60 s) and nav-client ended on the silence
/// timeout with the rest of the stream lost.
#[test]
fn a_subscriber_that_never_reads_cannot_hold_a_fast_run() {
    use std::sync::atomic::{AtomicU64, Ordering};
    let (dir, run_id) = (temp_dir("hostile-nonreader"), "hostile-nonreader");
    let sc = write_scenario(&dir, "nonreader.toml", &long_fast_plan());
    let peer_port = sinsbench_tests::free_port();
    let rt = tokio::runtime::Runtime::new().unwrap();
    let got = std::sync::Arc::new(AtomicU64::new(0));
    let (release, held) = std::sync::mpsc::channel::<()>();
    let (peer, _sub) = rt.block_on(async {
        let bus = sinsbench_bus::BusArgs {
            connect: Vec::new(),
            listen: vec![format!("tcp/127.0.0.1:{peer_port}")],
            ..peer_bus(&[0, 0, 0], run_id)
        };
        let keys = bus.keys().unwrap();
        let s = bus.open().await.unwrap();
        let (g, held) = (got.clone(), std::sync::Mutex::new(held));
        let sub = s
            .declare_subscriber(keys.imu_batch())
            .callback(move |_| {
                g.fetch_add(1, Ordering::Relaxed);
                // Blocks this session's reading until the test lets it go.
                let _ = held.lock().unwrap().recv();
            })
            .await
            .unwrap();
        (s, sub)
    });
    let ports = [free_port(), free_port(), free_port()];
    let t0 = Instant::now();
    let mut procs = start_services_on(&sc, &dir, run_id, ports, &[peer_port]);
    // The run takes a few seconds on a loaded 2-core machine; held by the peer, it
    // took over 60 s (Zenoh's close of the blocked link) and failed.
    let status = wait_bounded(&mut procs.children[0].1, Duration::from_secs(120));
    let wall_s = t0.elapsed().as_secs_f64();
    drop(release);
    rt.block_on(async { peer.close().await.unwrap() });
    let r = report(&dir);
    assert!(
        got.load(Ordering::Relaxed) >= 1,
        "the peer was sent batches"
    );
    assert!(status.success(), "{} after {wall_s:.1} s", r["status"]);
    assert_eq!(r["status"]["ok"], true, "{}", r["status"]);
    assert_eq!(r["imu"]["samples"], 1_200_000, "{}", r["stream"]);
    assert_eq!(r["imu"]["lost"], 0);
    assert_eq!(r["stream"]["lost_batches"], 0);
    // Its usual time: well under the 60 s a blocked link was held before Zenoh closed
    // it (what the peer cost before), with room for a slow machine.
    assert!(wall_s < 45.0, "{wall_s:.1} s");
}

/// A required consumer (`[run] wait_for`) that reports once where it stands and then
/// never takes more: imu-emu keeps at most a window ahead of it (docs/protocol.md#flow),
/// so the fast run is held, and nav-client, whose stream falls silent, names that
/// consumer and its session in the verdict (its flow reports, read by nav-client too),
/// within the silence timeout (5 s) of the hold: the slow peer is in the report, not
/// only in imu-emu's log.
#[test]
fn a_required_consumer_that_stops_taking_the_stream_is_named_in_the_verdict() {
    let (dir, run_id) = (temp_dir("hostile-slow-required"), "hostile-slow-required");
    let text = long_fast_plan().replace(
        "[run]\n",
        "[run]\nwait_for = [\"imu-emu\", \"nav-client\", \"slowpoke\"]\n",
    );
    let sc = write_scenario(&dir, "slow.toml", &text);
    let peer_port = sinsbench_tests::free_port();
    let rt = tokio::runtime::Runtime::new().unwrap();
    let (peer, zid, _token, reporting) = rt.block_on(async {
        let bus = sinsbench_bus::BusArgs {
            connect: Vec::new(),
            listen: vec![format!("tcp/127.0.0.1:{peer_port}")],
            ..peer_bus(&[0, 0, 0], run_id)
        };
        let keys = bus.keys().unwrap();
        let s = bus.open().await.unwrap();
        let zid = s.zid().to_string();
        let token = s
            .liveliness()
            .declare_token(keys.alive_source("slowpoke", &zid))
            .await
            .unwrap();
        // Where it stands (the first sample, nothing taken), again and again: the
        // publishers take a report only once they know its token.
        let (s2, z2) = (s.clone(), zid.clone());
        let reporting = tokio::spawn(async move {
            let stand = v1::StreamPosition {
                process: "slowpoke".into(),
                next_index: 1,
                ..Default::default()
            }
            .encode_to_vec();
            loop {
                let _ = s2
                    .put(keys.flow("slowpoke"), stand.clone())
                    .attachment(z2.clone().into_bytes())
                    .await;
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        });
        (s, zid, token, reporting)
    });
    let ports = [free_port(), free_port(), free_port()];
    let t0 = Instant::now();
    let mut procs = start_services_on(&sc, &dir, run_id, ports, &[peer_port]);
    let status = wait_bounded(&mut procs.children[0].1, Duration::from_secs(60));
    let wall_s = t0.elapsed().as_secs_f64();
    reporting.abort();
    rt.block_on(async { peer.close().await.unwrap() });
    let r = report(&dir);
    let why = r["status"]["reason"]
        .as_str()
        .unwrap_or_default()
        .to_string();
    assert!(!status.success(), "{why}");
    assert!(why.contains("fell silent"), "{why}");
    assert!(
        why.contains(&format!(
            "the required consumer slowpoke (session \"{zid}\") had taken it only to sample 1 of"
        )),
        "{why}"
    );
    assert_eq!(r["stream"]["silent_behind"]["process"], "slowpoke");
    assert_eq!(r["stream"]["silent_behind"]["next_index"], 1);
    // Start-up, the window's worth of the stream, then the 5 s silence timeout: far
    // from the 60 s a held publisher waited before Zenoh closed a blocked link.
    assert!(wall_s < 30.0, "{wall_s:.1} s");
}

/// The peak resident set size of process `pid` so far (KiB), while it runs.
fn peak_rss_kib(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
}

/// Before the plan, nav-client takes no batch: they wait in its queue, their
/// publisher held back. A peer that floods the batch key then with the largest
/// messages a session accepts (60 MiB each, under its own id) for 2 s fills that queue
/// by its bytes (`sinsbench_bus::driver::SUB_QUEUE_BYTES`, 64 MiB), not by its count
/// (256 messages, 15 GiB of them): nav-client's peak memory stays under the bound
/// docs/protocol.md states (512 MiB), and once the plan comes the flood is foreign and
/// the run ends ok.
#[test]
fn a_flood_of_the_largest_messages_before_the_plan_keeps_memory_bounded() {
    use zenoh::qos::CongestionControl;
    let run_id = "hostile-big-flood";
    let dir = temp_dir(run_id);
    let sc = write_scenario(&dir, "flood.toml", &plan_waiting_for_forger());
    let (mut procs, ports) = start_services(&sc, &dir, run_id);
    let nav_pid = procs.get("nav-client").id();
    // Read all along (the flood and the run are over within the 5 s ready timeout).
    let watching = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(true));
    let watch = {
        let watching = watching.clone();
        std::thread::spawn(move || {
            let mut peak = 0;
            while watching.load(std::sync::atomic::Ordering::Relaxed) {
                peak = peak.max(peak_rss_kib(nav_pid).unwrap_or(0));
                std::thread::sleep(Duration::from_millis(10));
            }
            peak
        })
    };
    let rt = tokio::runtime::Runtime::new().unwrap();
    let (s, sent) = rt.block_on(async {
        let (s, keys) = attacker(&ports, run_id, &["nav-client"]).await;
        let big = vec![0x5au8; 60 << 20];
        let own = s.zid().to_string().into_bytes();
        let (mut sent, t0) = (0u64, Instant::now());
        while t0.elapsed() < Duration::from_secs(2) {
            // Without blocking: what the held-back transport cannot take is the
            // attacker's own loss.
            s.put(keys.imu_batch(), big.clone())
                .attachment(own.clone())
                .congestion_control(CongestionControl::Drop)
                .await
                .unwrap();
            sent += 1;
        }
        let token = s
            .liveliness()
            .declare_token(keys.alive("forger"))
            .await
            .unwrap();
        std::mem::forget(token); // up until the session closes
        (s, sent)
    });
    let status = wait_bounded(procs.get("nav-client"), Duration::from_secs(60));
    watching.store(false, std::sync::atomic::Ordering::Relaxed);
    let peak = watch.join().unwrap();
    rt.block_on(async { s.close().await.unwrap() });
    eprintln!("nav-client's peak RSS {peak} KiB after {sent} puts of 60 MiB");
    let r = report(&dir);
    assert!(status.success(), "{}", r["status"]);
    assert_complete(&r);
    assert!(
        peak < 512 * 1024,
        "nav-client's peak RSS {peak} KiB after {sent} puts of 60 MiB"
    );
}

/// The largest scenario the limits accept, as far as memory goes: 100 000 segments
/// (`sinsbench_motion::plan::MAX_SEGMENTS`, 6.9 days of holds, under the 7-day
/// `MAX_PLAN_DURATION_S`), the IMU at 200 kHz (`RATE_RANGE_HZ`) with every instrument
/// error on, batches of 100 000 samples (`MAX_BATCH_SAMPLES`), the truth at 10 kHz,
/// both tails at a day (`MAX_TAIL_S`), the model fit on with the shortest epoch
/// (1 ms: its record is capped at `MAX_EPOCHS`, 64 MiB, whatever the run's length),
/// fast pacing. Each process's peak resident set, sampled every 20 ms for 20 s of the
/// run (millions of samples through every stage), stays under the bound
/// docs/protocol.md states for any accepted scenario while it runs: 512 MiB. What
/// grows with a run's
/// length is capped (the fit's record, the latency histogram) or streamed to disk
/// (the series), so the first 20 s hold the plan, the queues and the windows at their
/// largest; the fit's record is not at its cap (1 000 000 epochs, 1000 s of plan at
/// 1 ms) after 20 s, so its share at the cap is not what this measures.
#[test]
fn the_largest_accepted_scenario_stays_within_the_stated_memory_bound() {
    use std::fmt::Write as _;
    // The bound docs/protocol.md#what-a-consumer-accepts states.
    const BOUND_KIB: u64 = 512 << 10;
    let run_id = "hostile-largest";
    let dir = temp_dir(run_id);
    let site_and_table = sinsbench_tests::ROTATE_90_PLAN
        .split("[[plan.segment]]")
        .next()
        .unwrap();
    let mut text = site_and_table.to_string();
    for _ in 0..sinsbench_motion::plan::MAX_SEGMENTS {
        text.push_str("[[plan.segment]]\nkind = \"hold\"\nduration_s = 6.0\n");
    }
    write!(
        text,
        r#"
[imu]
rate_hz = 200000
form = "increments"
gyro_delay_ns = [1000, -2000, 3000]
accel_delay_ns = [500, 0, -500]
seed = 7
[imu.accel_errors]
bias_mps2 = [1e-4, -1e-4, 5e-5]
vrw_mps_sqrt_h = [0.003, 0.003, 0.003]
[imu.gyro_errors]
bias_deg_h = [0.01, -0.01, 0.005]
arw_deg_sqrt_h = [0.002, 0.002, 0.002]
[nav]
tail_s = 86400.0
[nav.estimate]
epoch_s = 0.001
[run]
pacing = "fast"
batch_samples = 100000
truth_rate_hz = 10000.0
tail_s = 86400.0
ready_timeout_s = 60.0
silence_timeout_s = 60.0
"#
    )
    .unwrap();
    let sc = write_scenario(&dir, "largest.toml", &text);
    let (mut procs, _ports) = start_services(&sc, &dir, run_id);
    let pids: Vec<(String, u32)> = procs
        .children
        .iter()
        .map(|(name, c)| (name.to_string(), c.id()))
        .collect();
    // Their logs read all along: a full pipe would stop a process at its next line.
    let drains: Vec<_> = procs
        .children
        .iter_mut()
        .map(|(name, c)| {
            let (name, mut err) = (name.clone(), c.stderr.take().unwrap());
            std::thread::spawn(move || {
                let mut text = String::new();
                let _ = std::io::Read::read_to_string(&mut err, &mut text);
                format!("=== {name}\n{text}")
            })
        })
        .collect();
    let mut peaks = vec![0u64; pids.len()];
    let sample = |peaks: &mut Vec<u64>| {
        for (peak, (_, pid)) in peaks.iter_mut().zip(&pids) {
            *peak = (*peak).max(peak_rss_kib(*pid).unwrap_or(0));
        }
    };
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(20) {
        sample(&mut peaks);
        std::thread::sleep(Duration::from_millis(20));
    }
    // Still running: the bound is of a run in progress, not of one that failed early.
    let running: Vec<bool> = procs
        .children
        .iter_mut()
        .map(|(_, c)| c.try_wait().unwrap().is_none())
        .collect();
    // Ended at once: the work at a signalled end (the report, and the fit of the
    // record, whose time grows with the IMU samples taken) is not what this bounds.
    for (_, c) in &mut procs.children {
        let _ = c.kill();
        let _ = c.wait();
    }
    let logs: String = drains.into_iter().map(|d| d.join().unwrap()).collect();
    for ((name, _), peak) in pids.iter().zip(&peaks) {
        eprintln!("{name}: peak RSS {} MiB", peak / 1024);
    }
    assert!(running.iter().all(|r| *r), "a process ended early: {logs}");
    for ((name, _), peak) in pids.iter().zip(&peaks) {
        assert!(
            *peak > 0 && *peak < BOUND_KIB,
            "{name}: peak RSS {peak} KiB, the bound is {BOUND_KIB} KiB"
        );
    }
}
