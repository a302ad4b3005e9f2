//! Recording a run to MCAP and replaying it into the loop in place of the
//! live table and IMU. The replayed messages are the live ones byte for byte, so
//! nav-client's report from the replay equals its live report to the last digit.

use sinsbench_tests::{
    bin_dir, mesh_logs, service, start_mesh, temp_dir, wait_bounded, write_scenario,
};
use std::process::Command;
use std::time::{Duration, Instant};

/// The Fig. 2 roll shortened (docs/physics.md#roll-step "Accelerometer delay, 2π roll about a
/// horizontal axis"): 0.5 s hold, one turn at 90 deg/s, 1 s hold, paced in real time
/// (about 6 s) so that the realtime replay has gaps to reproduce.
fn scenario(wait_for: &str) -> String {
    format!(
        r#"
[site]
latitude_deg = 55.75
longitude_deg = 37.62
height_m = 150.0

[[table.axis]]
name = "roll"
direction_enu = [0.0, 1.0, 0.0]
max_rate_deg_s = 100.0
max_accel_deg_s2 = 200.0

[[plan.segment]]
kind = "hold"
duration_s = 0.5

[[plan.segment]]
kind = "roll"
axis = 1
turns = 1
rate_deg_s = 90.0
accel_deg_s2 = 180.0

[[plan.segment]]
kind = "hold"
duration_s = 1.0

[imu]
rate_hz = 1000
form = "increments"
accel_delay_ns = [1000000, 1000000, 1000000]
gyro_delay_ns = [0, 20000, 0]

[run]
pacing = "realtime"
wait_for = [{wait_for}]
"#
    )
}

fn json(path: &std::path::Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).expect("JSON")
}

/// The physics of a report (everything but the wall-clock rate of arrival).
fn physics(r: &serde_json::Value) -> serde_json::Value {
    let mut stream = r["stream"].clone();
    // Wall clock: the arrival rate, and the samples' latency from their instants (a
    // replay at full speed delivers them long after the recorded run's instants).
    stream.as_object_mut().unwrap().remove("received_rate_hz");
    stream.as_object_mut().unwrap().remove("latency");
    stream.as_object_mut().unwrap().remove("latency_at_receipt");
    // Identities, not results: a replay's streams come from the replay's session.
    stream.as_object_mut().unwrap().remove("imu_session");
    stream.as_object_mut().unwrap().remove("table_session");
    stream.as_object_mut().unwrap().remove("sessions");
    serde_json::json!({
        "status": r["status"], "imu": r["imu"], "final": r["final"],
        "heading_drift_deg_h": r["heading_drift_deg_h"], "segments": r["segments"],
        "predicted": r["predicted"], "stream": stream,
    })
}

fn replay(dir: &std::path::Path, sc: &std::path::Path, run: &str, realtime: bool) -> f64 {
    let tag = if realtime { "replay-rt" } else { "replay" };
    let out = dir.join(tag);
    std::fs::create_dir_all(&out).unwrap();
    let mut nav = service("nav-client", sc, run);
    nav.arg("--report-dir").arg(&out);
    let mut rep = Command::new(bin_dir().join("sinsbench-replay"));
    rep.arg(dir.join("run.mcap")).args(["--run-id", run]);
    if realtime {
        rep.arg("--realtime");
    }
    let t0 = Instant::now();
    let mut p = start_mesh(
        vec![("nav-client".into(), nav), ("sinsbench-replay".into(), rep)],
        &[],
        &out,
    );
    for name in ["nav-client", "sinsbench-replay"] {
        let rc = wait_bounded(p.get(name), Duration::from_secs(60));
        assert!(rc.success(), "{name}: {rc}\n{}", mesh_logs(&out));
    }
    t0.elapsed().as_secs_f64()
}

#[test]
fn a_recorded_run_replays_into_the_same_report_to_the_last_digit() {
    let dir = temp_dir("record-replay");
    let sc = write_scenario(
        &dir,
        "roll.toml",
        &scenario(r#""imu-emu", "nav-client", "recorder""#),
    );
    let run = "rec-live";
    let mut nav = service("nav-client", &sc, run);
    nav.arg("--report-dir").arg(dir.join("live"));
    let mut rec = service("sinsbench-record", &sc, run);
    rec.arg("--out").arg(dir.join("run.mcap"));
    let mut p = start_mesh(
        vec![
            ("nav-client".into(), nav),
            ("sinsbench-record".into(), rec),
            ("imu-emu".into(), service("imu-emu", &sc, run)),
            ("table-sim".into(), service("table-sim", &sc, run)),
        ],
        &[],
        &dir,
    );
    for name in ["nav-client", "sinsbench-record", "table-sim", "imu-emu"] {
        let rc = wait_bounded(p.get(name), Duration::from_secs(60));
        assert!(rc.success(), "{name}: {rc}\n{}", mesh_logs(&dir));
    }
    let live = json(&dir.join("live/report.json"));
    assert_eq!(live["status"]["ok"], true, "{}", live["status"]);

    // The file: every stream, with the schema package embedded.
    let bytes = std::fs::read(dir.join("run.mcap")).unwrap();
    let rec = sinsbench_record::read_recording(&bytes).unwrap();
    assert_eq!(rec.run_id.as_deref(), Some(run));
    let count = |t: &str| rec.messages.iter().filter(|m| m.topic == t).count() as u64;
    assert_eq!(count("table/plan"), 1);
    assert_eq!(
        count("imu/batch"),
        live["stream"]["batches"].as_u64().unwrap()
    );
    assert_eq!(
        count("table/truth"),
        live["stream"]["truth_messages"].as_u64().unwrap()
    );
    assert_eq!(count("eor/imu-emu"), 1);
    assert_eq!(count("eor/table-sim"), 1);
    assert_eq!(count("nav/sinsbench/report"), 1);

    // Replay at full speed into a fresh nav-client: the same report, to the last digit
    // (only the wall-clock arrival rate differs).
    replay(&dir, &sc, "rec-replay", false);
    let again = json(&dir.join("replay/report.json"));
    assert_eq!(physics(&live), physics(&again));
    assert_eq!(
        std::fs::read(dir.join("live/series.csv")).unwrap(),
        std::fs::read(dir.join("replay/series.csv")).unwrap()
    );

    // Replay as recorded: the same report again, and the run takes at least the
    // recorded span (sleeps never end early; 90% leaves room for the recorder's own
    // first message arriving before the live loop's pace settled).
    let span_s =
        (rec.messages.last().unwrap().log_time_ns - rec.messages[0].log_time_ns) as f64 * 1e-9;
    let wall_s = replay(&dir, &sc, "rec-replay-rt", true);
    assert!(
        wall_s >= 0.9 * span_s,
        "realtime replay {wall_s} s for a {span_s} s recording"
    );
    let rt = json(&dir.join("replay-rt/report.json"));
    assert_eq!(physics(&live), physics(&rt));
}
