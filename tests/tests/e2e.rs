//! The three services as separate processes over Zenoh on localhost.

use sinsbench_tests::{
    bin_dir, peer_bus, report, root, send_signal, start_services, temp_dir, wait_bounded,
    write_scenario,
};
use std::f64::consts::TAU;
use std::path::Path;
use std::process::{Command, Output};
use std::time::{Duration, Instant};

fn launcher(scenario: &Path, dir: &Path, run_id: &str) -> Output {
    let out = Command::new(bin_dir().join("sinsbench"))
        .arg(scenario)
        .args([
            "--quiet",
            "--timeout-s",
            "120",
            "--run-id",
            run_id,
            "--report-dir",
        ])
        .arg(dir)
        .output()
        .expect("run sinsbench");
    eprintln!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Normal gravity at the default scenario's site (55.75 N, 150 m), from the same
/// formula the bench uses (docs/physics.md#earth-model: Somigliana with height term).
fn g_site() -> f64 {
    sins_core::earth::normal_gravity_mps2(55.75f64.to_radians(), 150.0)
}

#[test]
fn default_scenario_end_to_end_in_fast_mode() {
    // docs/physics.md#roll-step (paper eqs. 12-17): East step 2 pi g tau_a for tau_a = 1 ms,
    // within 0.1% (the closed form neglects Schuler and Coriolis terms, ~5e-5 here), and
    // nothing lost over Zenoh.
    let dir = temp_dir("e2e-fast");
    let out = launcher(
        &root().join("scenarios/fig2_roll_north.toml"),
        &dir,
        "e2e-fast",
    );
    assert!(out.status.success(), "sinsbench failed");
    let r = report(&dir);
    assert_eq!(r["imu"]["lost"], 0);
    assert_eq!(r["imu"]["out_of_order"], 0);
    assert_eq!(r["imu"]["samples"], 44_000);
    let roll = r["segments"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["kind"] == "roll")
        .unwrap();
    let dv_e = roll["dv_enu_mps"][0].as_f64().unwrap();
    let step = TAU * g_site() * 1e-3;
    assert!((dv_e / step - 1.0).abs() < 1e-3, "{dv_e} vs {step}");
    // The series is written too.
    let csv = std::fs::read_to_string(dir.join("series.csv")).unwrap();
    assert!(csv.lines().count() > 1000);
}

const SHORT_PLAN: &str = r#"
[site]
latitude_deg = 55.75
longitude_deg = 37.62
height_m = 150.0
[table]
[[table.axis]]
direction_enu = [0.0, 1.0, 0.0]
max_rate_deg_s = 100.0
max_accel_deg_s2 = 100.0
[[plan.segment]]
kind = "hold"
duration_s = 0.5
[[plan.segment]]
kind = "rotate"
axis = 1
angle_deg = 90.0
rate_deg_s = 90.0
[[plan.segment]]
kind = "hold"
duration_s = 1.0
[imu]
rate_hz = 1000
accel_delay_ns = [1000000, 1000000, 1000000]
"#;

#[test]
fn realtime_run_keeps_the_nominal_sample_rate() {
    // A 3.5 s wall-clock paced run at 1 kHz: the navigation client sees samples at the
    // nominal rate within 1%, with no losses.
    let dir = temp_dir("e2e-realtime");
    let sc = write_scenario(
        &dir,
        "rt.toml",
        &format!("{SHORT_PLAN}\n[run]\npacing = \"realtime\"\nbatch_samples = 10\n"),
    );
    let t0 = Instant::now();
    let out = launcher(&sc, &dir, "e2e-rt");
    let wall = t0.elapsed().as_secs_f64();
    assert!(out.status.success());
    let r = report(&dir);
    assert_eq!(r["imu"]["lost"], 0);
    let rate = r["stream"]["received_rate_hz"].as_f64().unwrap();
    assert!((rate / 1000.0 - 1.0).abs() < 1e-2, "received at {rate} Hz");
    // And it really was paced: the plan lasts 3.5 s (hold, 90 deg move, hold).
    assert!(wall > 3.0, "finished in {wall} s");
}

#[test]
fn killing_imu_emu_mid_run_is_reported_as_a_lost_stream() {
    // Realtime 10 s run; imu-emu is killed (SIGKILL) after 1 s of samples. nav-client must see
    // the liveliness token vanish, report the lost stream and exit non-zero, within a
    // bounded time.
    let dir = temp_dir("e2e-kill");
    let sc = write_scenario(
        &dir,
        "kill.toml",
        &format!(
            "{}\n[run]\npacing = \"realtime\"\nsilence_timeout_s = 2.0\n",
            SHORT_PLAN.replace("duration_s = 1.0", "duration_s = 8.0")
        ),
    );
    let (mut procs, ports) = start_services(&sc, &dir, "e2e-kill");
    // Mid-stream: once nav-client has 10 batches (0.1 s of samples each).
    sinsbench_tests::wait_for_batches(&ports, "e2e-kill", 10);
    let imu = &mut procs.children[1].1;
    imu.kill().unwrap();
    imu.wait().unwrap();
    let t0 = Instant::now();
    let nav = &mut procs.children[0].1;
    let status = wait_bounded(nav, Duration::from_secs(15));
    assert!(!status.success(), "nav-client must fail");
    assert!(
        t0.elapsed() < Duration::from_secs(5),
        "loss detected in {:?}",
        t0.elapsed()
    );
    let r = report(&dir);
    assert_eq!(r["status"]["ok"], false);
    assert_eq!(r["stream"]["imu_gone"], true);
    assert!(
        r["imu"]["lost"].as_u64().unwrap() > 1000,
        "lost {}",
        r["imu"]["lost"]
    );
    assert!(r["status"]["reason"].as_str().unwrap().contains("imu-emu"));
}

#[test]
fn a_realtime_imu_that_falls_behind_catches_up_without_losing_samples() {
    // docs/protocol.md#flow-the-publishers-windows: a realtime IMU at 2 kHz with one sample per batch, stopped
    // (SIGSTOP) three times for 0.3 s mid-stream. On waking it publishes the 600 batches it
    // owes at once, far more than the 16 a link's queue holds one per Zenoh batch; the
    // flow window, not the queue, must bound what is in flight, so the consumer that
    // reports receives every sample, late but none lost, and the run passes.
    let dir = temp_dir("e2e-rt-stall");
    let plan = SHORT_PLAN
        .replace("rate_hz = 1000", "rate_hz = 2000")
        .replace("duration_s = 1.0", "duration_s = 3.0");
    let sc = write_scenario(
        &dir,
        "stall.toml",
        &format!("{plan}\n[run]\npacing = \"realtime\"\nbatch_samples = 1\n"),
    );
    let (mut procs, ports) = start_services(&sc, &dir, "e2e-rt-stall");
    // Foreign subscribers beside nav-client (live views, loggers): more links the IMU
    // transmits on.
    let rt = tokio::runtime::Runtime::new().unwrap();
    let _watchers: Vec<_> = (0..3)
        .map(|_| {
            rt.block_on(async {
                let bus = peer_bus(&ports, "e2e-rt-stall");
                let keys = bus.keys().unwrap();
                let s = bus.open().await.unwrap();
                let sub = s
                    .declare_subscriber(keys.imu_batch())
                    .callback(|_| {})
                    .await
                    .unwrap();
                (s, sub)
            })
        })
        .collect();
    // Mid-stream: once nav-client has 0.5 s of samples.
    sinsbench_tests::wait_for_batches(&ports, "e2e-rt-stall", 1000);
    for _ in 0..3 {
        send_signal(&procs.children[1].1, "-STOP");
        std::thread::sleep(Duration::from_millis(300));
        send_signal(&procs.children[1].1, "-CONT");
        std::thread::sleep(Duration::from_millis(500));
    }
    let status = wait_bounded(&mut procs.children[0].1, Duration::from_secs(30));
    let r = report(&dir);
    assert_eq!(r["imu"]["lost"], 0, "{}", r["status"]);
    assert!(status.success(), "{}", r["status"]);
}

const ACCEL: &str = "accel_delay_ns = [1000000, 1000000, 1000000]";

#[test]
fn malformed_scenarios_are_refused_with_file_field_and_reason() {
    let dir = temp_dir("e2e-badconfig");
    let cases: &[(&str, &str, &str, &str)] = &[
        (
            "table-sim",
            "rate_deg_s = 90.0",
            "rate_deg_s = -90.0",
            "rate_deg_s must be > 0",
        ),
        (
            "table-sim",
            "rate_deg_s = 90.0",
            "rate_deg_s = 90.0\naccel_deg_s2 = 500.0",
            "max_accel_deg_s2 = 100",
        ),
        (
            "imu-emu",
            "rate_hz = 1000",
            "rate_hz = 1000\ngyro_delay_ns = [0, 2000000000, 0]",
            "imu.gyro_delay_ns[2]",
        ),
        (
            "imu-emu",
            ACCEL,
            "accel_delay_ns = [0, 0, 0]\n[imu.gyro_errors]\nbias_deg_h = [nan, 0, 0]",
            "bias_deg_h[1]",
        ),
        (
            "nav-client",
            ACCEL,
            "accel_delay_ns = [0, 0, 0]\n[nav]\nvertical = \"sideways\"",
            "unknown variant `sideways`",
        ),
        ("table-sim", "[imu]", "[imus]", "unknown field `imus`"),
    ];
    for (i, (bin, from, to, want)) in cases.iter().enumerate() {
        let sc = write_scenario(&dir, &format!("bad{i}.toml"), &SHORT_PLAN.replace(from, to));
        let out = Command::new(bin_dir().join(bin))
            .arg(&sc)
            .args(["--run-id", "bad"])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{bin} on {to}: {err}");
        assert!(
            err.contains(&format!("bad{i}.toml")) && err.contains(want),
            "{bin} on {to}: {err}"
        );
    }
}

#[test]
fn foreign_and_malformed_messages_on_our_keys_are_counted_and_dropped() {
    // While a realtime run goes on, a foreign session puts garbage on the IMU batch and
    // plan keys, and a well-formed batch from a bogus IMU (different rate), none with
    // the announced publishers' source id. nav-client counts them as foreign, drops
    // them, and the run's result is unchanged (docs/physics.md#roll-step roll law
    // for the 90 deg move: g tau (pi/2) East, 0.1%).
    let dir = temp_dir("e2e-foreign");
    let sc = write_scenario(
        &dir,
        "f.toml",
        &format!("{SHORT_PLAN}\n[run]\npacing = \"realtime\"\n"),
    );
    let (mut procs, ports) = start_services(&sc, &dir, "e2e-foreign");
    let rt = tokio::runtime::Runtime::new().unwrap();
    let sent = rt.block_on(async {
        let bus = peer_bus(&ports, "e2e-foreign");
        let keys = bus.keys().unwrap();
        let s = bus.open().await.unwrap();
        tokio::time::sleep(Duration::from_millis(1200)).await;
        let bogus = sinsbench_proto::v1::ImuBatch {
            seq: 3,
            first_index: 5,
            count: 1,
            sample_rate_hz: 50,
            form: 1,
            accel_delay_ns: vec![0; 3],
            gyro_delay_ns: vec![0; 3],
            dtheta_body_rad: vec![1.0, 2.0, 3.0],
            dv_body_mps: vec![0.0; 3],
            ..Default::default()
        };
        let mut n = 0;
        for i in 0..20 {
            s.put(keys.imu_batch(), vec![0xff, 0x13, i as u8, 0x00])
                .await
                .unwrap();
            s.put(keys.plan(), b"not a plan".to_vec()).await.unwrap();
            s.put(keys.imu_batch(), prost::Message::encode_to_vec(&bogus))
                .await
                .unwrap();
            n += 2;
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        s.close().await.unwrap();
        n
    });
    let status = wait_bounded(&mut procs.children[0].1, Duration::from_secs(20));
    let r = report(&dir);
    assert!(
        status.success(),
        "{} (stream: {})",
        r["status"],
        r["stream"]
    );
    assert_eq!(r["imu"]["lost"], 0);
    let dropped = r["stream"]["foreign_messages"].as_u64().unwrap();
    assert!(dropped >= sent, "dropped {dropped} of {sent}");
    let mv = r["segments"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["kind"] == "rotate")
        .unwrap();
    let dv_e = mv["dv_enu_mps"][0].as_f64().unwrap();
    let want = g_site() * 1e-3 * std::f64::consts::FRAC_PI_2;
    assert!((dv_e / want - 1.0).abs() < 1e-3, "{dv_e} vs {want}");
}

#[test]
fn sigint_ends_every_service_cleanly_and_the_report_is_still_written() {
    // SIGINT (and SIGTERM) end the services cleanly: each exits within a bounded time,
    // and nav-client still writes its report, marked as interrupted (exit non-zero:
    // the run did not complete).
    let dir = temp_dir("e2e-sigint");
    let sc = write_scenario(
        &dir,
        "int.toml",
        &format!(
            "{}\n[run]\npacing = \"realtime\"\n",
            SHORT_PLAN.replace("duration_s = 1.0", "duration_s = 8.0")
        ),
    );
    let (mut procs, _) = start_services(&sc, &dir, "e2e-sigint");
    // Mid-run: start-up takes ~1 s (connections, 0.5 s start delay), the plan ~10 s.
    std::thread::sleep(Duration::from_millis(2500));
    for (_, c) in &procs.children {
        send_signal(c, "-INT");
    }
    for (name, c) in &mut procs.children {
        let status = wait_bounded(c, Duration::from_secs(10));
        assert!(
            status.code().is_some(),
            "{name} died from the signal instead of exiting"
        );
    }
    let r = report(&dir);
    assert_eq!(r["status"]["ok"], false);
    assert!(
        r["status"]["reason"]
            .as_str()
            .unwrap()
            .contains("interrupted"),
        "{}",
        r["status"]
    );
    // Navigated until the signal, and the cut-off rest of the plan is counted lost.
    assert!(r["imu"]["samples"].as_u64().unwrap() > 0);
    assert!(r["imu"]["lost"].as_u64().unwrap() > 0);
}
