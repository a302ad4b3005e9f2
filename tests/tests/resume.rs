//! Exact resume over real processes: imu-emu (or table-sim) is killed with SIGKILL mid
//! run and started again; the new process asks the consumers where the streams stand
//! (`ack/nav-client`), goes on from there, and nav-client's report equals an
//! uninterrupted run's to the last digit (the in-process run of the same scenario,
//! which the networked run matches bit for bit: docs/physics.md#imu-exactness), with
//! the interruption recorded (docs/protocol.md, "Restarts").

use sinsbench_scenario::Scenario;
use sinsbench_tests::{
    report, service, start_services, temp_dir, wait_bounded, wait_for_batches, write_scenario,
};
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::time::Duration;

/// 5.7 s of realtime motion at 200 Hz in batches of 20, with instrument errors on (the
/// noise, the bias random walk and the quantization residual carry state from sample
/// to sample, so a resumed IMU must reproduce the samples it skipped exactly).
const IMU_AND_RUN: &str = r#"
[imu]
rate_hz = 200
accel_delay_ns = [1000000, 0, 0]
gyro_delay_ns = [0, 0, 250000]
[imu.accel_errors]
bias_mps2 = [1e-4, 0.0, 0.0]
vrw_mps_sqrt_h = [0.01, 0.01, 0.01]
bias_rw_mps2_sqrt_h = [1e-4, 1e-4, 1e-4]
quantum_mps = [1e-5, 1e-5, 1e-5]
[imu.gyro_errors]
arw_deg_sqrt_h = [0.005, 0.005, 0.005]
quantum_rad = [1e-7, 1e-7, 1e-7]
[run]
pacing = "realtime"
batch_samples = 20
silence_timeout_s = 3.0
ready_timeout_s = 10.0
resume_window_s = 10.0
"#;

fn plan() -> String {
    format!("{}{IMU_AND_RUN}", sinsbench_tests::ROTATE_90_PLAN)
}

/// The uninterrupted run's report, in-process.
fn uninterrupted(path: &std::path::Path) -> serde_json::Value {
    let sc = Scenario::load(path).unwrap();
    let plan = Arc::new(sc.plan().unwrap());
    let (r, _) = sinsbench_nav::run_in_process(
        plan,
        sc.imu_params().unwrap(),
        sc.nav_options().unwrap(),
        sc.tail_s(),
        &Default::default(),
    );
    serde_json::to_value(&r).unwrap()
}

/// Kills process `victim` (1: imu-emu, 2: table-sim) once nav-client has 10 batches
/// (1 s of plan time), starts it again 0.5 s later on a fresh port connected to the
/// other two, and returns nav-client's report, its exit status, the uninterrupted
/// report and the batches nav-client had before the kill.
fn kill_and_restart(
    run_id: &str,
    victim: usize,
) -> (serde_json::Value, bool, serde_json::Value, u64) {
    let dir = temp_dir(run_id);
    let sc = write_scenario(&dir, "resume.toml", &plan());
    let (mut procs, ports) = start_services(&sc, &dir, run_id);
    let had = wait_for_batches(&ports, run_id, 10);
    let (name, child) = &mut procs.children[victim];
    let name = name.clone();
    child.kill().unwrap();
    child.wait().unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let mut cmd: Command = service(&name, &sc, run_id);
    cmd.args(["--listen", "tcp/127.0.0.1:0"]);
    for (i, p) in ports.iter().enumerate() {
        if i != victim {
            cmd.arg("--connect").arg(format!("tcp/127.0.0.1:{p}"));
        }
    }
    let log = std::fs::File::create(dir.join(format!("{name}-restarted.log"))).unwrap();
    cmd.stdin(Stdio::null()).stdout(Stdio::null()).stderr(log);
    procs
        .children
        .push((format!("{name} (restarted)"), cmd.spawn().unwrap()));
    let status = wait_bounded(&mut procs.children[0].1, Duration::from_secs(40));
    (report(&dir), status.success(), uninterrupted(&sc), had)
}

/// Every measured and predicted number, and the IMU counts, equal to the last digit.
fn assert_same_results(got: &serde_json::Value, want: &serde_json::Value) {
    for field in [
        "imu",
        "final",
        "heading_drift_deg_h",
        "segments",
        "predicted",
    ] {
        assert_eq!(
            got[field], want[field],
            "{field} differs from the uninterrupted run"
        );
    }
}

#[test]
fn a_killed_and_restarted_imu_resumes_and_the_report_is_unchanged() {
    let (r, ok, want, had) = kill_and_restart("resume-imu", 1);
    assert!(ok, "{} / {}", r["status"], r["stream"]);
    assert_eq!(r["stream"]["imu_restarts"], 1, "{}", r["stream"]);
    // It resumed mid-stream: at the batch after the last one nav-client had.
    let note = r["stream"]["interruptions"][1].as_str().unwrap();
    let at: u64 = note
        .split("from batch ")
        .nth(1)
        .and_then(|x| x.split(',').next())
        .unwrap()
        .parse()
        .unwrap();
    assert!(at >= had, "{note}");
    assert_eq!(r["stream"]["lost_batches"], 0);
    assert_eq!(r["stream"]["out_of_order_batches"], 0);
    assert_eq!(r["imu"]["lost"], 0);
    assert!(
        r["stream"]["interruptions"]
            .as_array()
            .unwrap()
            .iter()
            .any(|n| n.as_str().unwrap().contains("imu-emu came back")),
        "{}",
        r["stream"]
    );
    assert_same_results(&r, &want);
}

#[test]
fn a_killed_and_restarted_table_resumes_its_truth_and_the_report_is_unchanged() {
    let (r, ok, want, _) = kill_and_restart("resume-table", 2);
    assert!(ok, "{} / {}", r["status"], r["stream"]);
    assert_eq!(r["stream"]["table_restarts"], 1, "{}", r["stream"]);
    assert_eq!(r["stream"]["truth_lost"], 0, "{}", r["stream"]);
    assert_eq!(r["stream"]["truth_mismatches"], 0);
    assert_eq!(r["stream"]["table_end_of_run"], true);
    assert_same_results(&r, &want);
}
