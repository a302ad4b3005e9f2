//! A foreign navigator in the loop. The Python example
//! (`examples/python/py_sins.py`: eclipse-zenoh from PyPI, bindings generated from our
//! .proto files by protoc from grpcio-tools) navigates the IMU stream and publishes its
//! solution; nav-eval scores it side by side with nav-client's published solution; the
//! recorder writes the run to MCAP, which the Python `mcap` tools decode with the
//! schemas embedded in the file.
//!
//! The Python environment: `$SINSBENCH_PYTHON` (a Python with
//! `examples/python/requirements.txt` installed: `.ci/run` makes one), or else a virtual
//! environment this test makes under `target/python-venv` from PyPI.

use sinsbench_tests::{
    mesh_logs, python, root, service, start_mesh, temp_dir, wait_bounded, write_scenario,
};
use std::process::Command;
use std::time::Duration;

fn run(cmd: &mut Command) -> String {
    let out = cmd.output().unwrap_or_else(|e| panic!("{cmd:?}: {e}"));
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "{cmd:?}: {}\n{text}", out.status);
    text
}

#[test]
fn the_python_example_navigates_the_roll_and_is_scored_by_the_evaluator() {
    let py = python();
    let examples = root().join("examples/python");
    run(Command::new(&py).arg(examples.join("generate.py")));

    let dir = temp_dir("python-client");
    // The Fig. 2 roll shortened (docs/physics.md#roll-step "Accelerometer delay, 2π roll about a
    // horizontal axis", paper eq. 17): 1 s hold, one turn at 30 deg/s, 2 s hold.
    let sc = write_scenario(
        &dir,
        "roll.toml",
        r#"
[site]
latitude_deg = 55.75
longitude_deg = 37.62
height_m = 150.0

[[table.axis]]
name = "roll"
direction_enu = [0.0, 1.0, 0.0]
max_rate_deg_s = 100.0
max_accel_deg_s2 = 100.0

[[plan.segment]]
kind = "hold"
duration_s = 1.0

[[plan.segment]]
kind = "roll"
axis = 1
turns = 1
rate_deg_s = 30.0
accel_deg_s2 = 30.0

[[plan.segment]]
kind = "hold"
duration_s = 2.0

[imu]
rate_hz = 1000
form = "increments"
accel_delay_ns = [1000000, 1000000, 1000000]

[run]
wait_for = ["imu-emu", "nav-eval", "nav-client", "py-sins", "recorder"]
"#,
    );
    let run_id = "python-client";
    let mut eval = service("nav-eval", &sc, run_id);
    eval.args([
        "--algorithm",
        "py-sins",
        "--algorithm",
        "sinsbench",
        "--report-dir",
    ])
    .arg(dir.join("eval"));
    let mut nav = service("nav-client", &sc, run_id);
    nav.arg("--publish-solution")
        .arg("--report-dir")
        .arg(dir.join("own"));
    let mut client = Command::new(&py);
    client
        .arg(examples.join("py_sins.py"))
        .args(["--run-id", run_id, "--algorithm", "py-sins"]);
    let mut rec = service("sinsbench-record", &sc, run_id);
    rec.arg("--out").arg(dir.join("run.mcap")).args([
        "--until",
        "table-sim",
        "--until",
        "imu-emu",
        "--until",
        "nav-eval",
    ]);
    let mut p = start_mesh(
        vec![
            ("nav-eval".into(), eval),
            ("nav-client".into(), nav),
            ("py-sins".into(), client),
            ("sinsbench-record".into(), rec),
            ("imu-emu".into(), service("imu-emu", &sc, run_id)),
            ("table-sim".into(), service("table-sim", &sc, run_id)),
        ],
        &[],
        &dir,
    );
    for name in ["nav-eval", "nav-client", "py-sins", "sinsbench-record"] {
        let rc = wait_bounded(p.get(name), Duration::from_secs(120));
        assert!(rc.success(), "{name}: {rc}\n{}", mesh_logs(&dir));
    }
    let text = std::fs::read_to_string(dir.join("eval/py-sins/report.json")).unwrap();
    let r: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(r["status"]["ok"], true, "{}", r["status"]);
    let s = &r["solution"];
    assert_eq!(s["skipped"], 0, "{s}");
    assert_eq!(s["bad_values"], 0, "{s}");
    assert_eq!(s["scored"], s["expected_last_index"]);
    assert_eq!(r["imu"]["lost"], 0);
    // The roll's East step against 2 pi g tau_a (paper eq. 17), the closed form in the
    // report. 1e-3 as for our navigator: the Python algorithm's simplifications (first-
    // order rotation compensation, no sculling, nav-frame rotation neglected within a
    // step) are of order (w h)^2 g T: below 1e-5 of the step at 30 deg/s and 1 kHz
    // (ARCHITECTURE.md: 2.6e-6 m/s per turn without the second-order term).
    let closed = r["predicted"]["closed_form"]["segments"][1]["dv_enu_mps"][0]
        .as_f64()
        .unwrap();
    let dv = r["segments"][1]["dv_enu_mps"][0].as_f64().unwrap();
    println!("py-sins East step {dv:.9} m/s, closed form {closed:.9} m/s");
    assert!(
        (dv / closed - 1.0).abs() < 1e-3,
        "step {dv} vs closed form {closed}"
    );
    // Ours, scored in the same run: the same truth and closed form, and nav-client's own
    // numbers. The two algorithms' steps agree to 1e-4 of the step (both within ~5e-5
    // of the closed form here: the drift the closed form neglects, ARCHITECTURE.md).
    let text = std::fs::read_to_string(dir.join("eval/sinsbench/report.json")).unwrap();
    let ours: serde_json::Value = serde_json::from_str(&text).unwrap();
    let text = std::fs::read_to_string(dir.join("own/report.json")).unwrap();
    let own: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(ours["status"]["ok"], true, "{}", ours["status"]);
    assert_eq!(ours["segments"], own["segments"]);
    assert_eq!(
        ours["predicted"], r["predicted"],
        "one truth for both algorithms"
    );
    let dv_ours = ours["segments"][1]["dv_enu_mps"][0].as_f64().unwrap();
    println!("sinsbench East step {dv_ours:.9} m/s");
    assert!(
        ((dv - dv_ours) / closed).abs() < 1e-4,
        "py-sins {dv} vs sinsbench {dv_ours}"
    );
    // The recording, read by the standard Python MCAP tools with the embedded schemas.
    let out = run(Command::new(&py)
        .arg(examples.join("read_mcap.py"))
        .arg(dir.join("run.mcap")));
    let last = s["expected_last_index"].as_u64().unwrap();
    assert!(
        out.contains("imu/batch: ") && out.contains("x sinsbench.v1.ImuBatch"),
        "{out}"
    );
    assert!(
        out.contains(&format!(
            "nav/py-sins/solution: {last} x sinsbench.v1.NavSolution"
        )),
        "{out}"
    );
    assert!(
        out.contains("table/plan: 1 x sinsbench.v1.TablePlan"),
        "{out}"
    );
    assert!(out.contains(&format!("last IMU sample: {last}")), "{out}");
    // Beside the run's keys, the live view's Foxglove channels (docs/protocol.md#live-view):
    // a recording opened in Foxglove shows the table turning as the live view does.
    for (topic, schema) in [
        ("/tf", "foxglove.FrameTransforms"),
        ("/table/model", "foxglove.SceneUpdate"),
        ("/imu", "imuview.ImuView"),
        ("/nav/errors", "errorsview.ErrorsView"),
        ("/nav/report", "reportview.ReportView"),
    ] {
        assert!(
            out.lines().any(
                |l| l.starts_with(&format!("{topic}: ")) && l.ends_with(&format!("x {schema}"))
            ),
            "{topic} ({schema}) not in the recording:\n{out}"
        );
    }
}
