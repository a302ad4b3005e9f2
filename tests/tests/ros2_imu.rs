//! ROS 2 on the same bus: imu-emu's `--ros2-topic` stream checked as a ROS 2 node on
//! `rmw_zenoh` would see it, by tests/python/ros2_imu_check.py with independent tools:
//! the `rosbags` type store (PyPI) computes the type hash and decodes the CDR, and the
//! key, attachment and liveliness tokens are checked against rmw_zenoh's documented
//! formats; every message is compared with our own protobuf batch sample of the same
//! index (docs/protocol.md#ros2).
//!
//! The Python environment: `$SINSBENCH_PYTHON`, or a virtual environment under
//! `target/python-venv` (examples/python/requirements.txt, from PyPI).

use sinsbench_tests::{
    mesh_logs, python, report, root, service, start_mesh, temp_dir, wait_bounded, write_scenario,
};
use std::process::Command;
use std::time::Duration;

#[test]
fn a_ros2_node_reads_our_imu_as_sensor_msgs_imu_with_the_batches_values() {
    let py = python();
    let ok = Command::new(&py)
        .arg(root().join("examples/python/generate.py"))
        .status()
        .unwrap();
    assert!(ok.success(), "generate.py");
    let dir = temp_dir("ros2-imu");
    // A short roll (docs/physics.md#roll-step): rates change sign and size, so a swapped
    // axis or a wrong scale cannot pass. Increments: the ROS message carries their
    // mean rates (increment × rate, the same product in Python and Rust: exact).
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
duration_s = 0.5

[[plan.segment]]
kind = "roll"
axis = 1
turns = 1
rate_deg_s = 60.0
accel_deg_s2 = 100.0

[imu]
rate_hz = 500
form = "increments"
accel_delay_ns = [100000, 200000, 300000]
gyro_delay_ns = [50000, 0, -50000]

[run]
wait_for = ["imu-emu", "nav-client", "ros2-check"]
"#,
    );
    let run_id = "ros2-imu";
    let mut imu = service("imu-emu", &sc, run_id);
    imu.args(["--ros2-topic", "/sinsbench/imu", "--ros2-domain-id", "7"]);
    let mut nav = service("nav-client", &sc, run_id);
    nav.arg("--report-dir").arg(dir.join("nav"));
    let mut check = Command::new(&py);
    check
        .arg(root().join("tests/python/ros2_imu_check.py"))
        .args([
            "--run-id",
            run_id,
            "--topic",
            "/sinsbench/imu",
            "--domain",
            "7",
        ]);
    let mut p = start_mesh(
        vec![
            ("ros2-check".into(), check),
            ("nav-client".into(), nav),
            ("imu-emu".into(), imu),
            ("table-sim".into(), service("table-sim", &sc, run_id)),
        ],
        &[],
        &dir,
    );
    for name in ["ros2-check", "nav-client", "imu-emu", "table-sim"] {
        let rc = wait_bounded(p.get(name), Duration::from_secs(120));
        assert!(rc.success(), "{name}: {rc}\n{}", mesh_logs(&dir));
    }
    let log = std::fs::read_to_string(dir.join("ros2-check.log")).unwrap();
    let line = log
        .lines()
        .rev()
        .find(|l| l.starts_with('{'))
        .unwrap_or_else(|| panic!("no result from the checker:\n{log}"));
    let c: serde_json::Value = serde_json::from_str(line).unwrap();
    let r = report(&dir.join("nav"));
    assert_eq!(r["status"]["ok"], true, "{}", r["status"]);
    // One key, rmw_zenoh's, with the type hash rosbags computes.
    assert_eq!(c["keys"], serde_json::json!([c["expected_key"]]), "{c}");
    // Every sample of the run once, in order, with the batches' values to the bit.
    let n = r["imu"]["samples"].as_u64().unwrap();
    assert_eq!(c["ros_messages"], n, "{c}");
    assert_eq!(c["batch_samples"], n, "{c}");
    assert_eq!(c["mismatches"], 0, "{}", c["first_mismatch"]);
    // Attachment: sequence 1, 2, ..., one publisher GID, source times during the run.
    assert_eq!(c["sequence_ok"], true);
    assert_eq!(c["gids"].as_array().unwrap().len(), 1, "{c}");
    assert_eq!(c["source_times_ok"], true);
    // The node's and the publisher's liveliness tokens, of imu-emu's session.
    let zid = c["batch_source"]
        .as_str()
        .expect("batches carry their source");
    assert_eq!(
        c["node_tokens"],
        serde_json::json!([zid]),
        "{}",
        c["all_tokens"]
    );
    assert_eq!(
        c["publisher_tokens"],
        serde_json::json!([zid]),
        "{}",
        c["all_tokens"]
    );
}

/// A ROS 2 navigator's `nav_msgs/msg/Odometry` (docs/protocol.md#ros2), published from
/// Python the way rmw_zenoh does (examples/python/ros2_odometry.py: `rosbags`
/// serialises the CDR and computes the type hash, the pose in the site's ENU frame and
/// the twist in the body axes by its own WGS-84 formulas), is scored by nav-eval as the
/// solution it states: the same navigator's own `NavSolution` stream, scored in the same
/// run, gives the same errors. A realtime run, so the stamps are on the Unix clock.
#[test]
fn a_ros2_navigators_odometry_is_scored_by_nav_eval_as_the_solution_it_states() {
    let py = python();
    let examples = root().join("examples/python");
    let ok = Command::new(&py)
        .arg(examples.join("generate.py"))
        .status()
        .unwrap();
    assert!(ok.success(), "generate.py");
    let dir = temp_dir("ros2-odometry");
    // The roll of the IMU test (docs/physics.md#roll-step): the East velocity error
    // steps by 2 pi g tau_a, so the two scorings compare a velocity error of 6e-2 m/s
    // and an attitude that turns a full turn, not a rest.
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
duration_s = 0.5

[[plan.segment]]
kind = "roll"
axis = 1
turns = 1
rate_deg_s = 60.0
accel_deg_s2 = 100.0

[[plan.segment]]
kind = "hold"
duration_s = 0.5

[imu]
rate_hz = 500
form = "increments"
accel_delay_ns = [1000000, 1000000, 1000000]

[run]
pacing = "realtime"
wait_for = ["imu-emu", "nav-eval", "py-sins"]
"#,
    );
    let run_id = "ros2-odometry";
    let mut eval = service("nav-eval", &sc, run_id);
    eval.args([
        "--algorithm",
        "py-sins",
        "--ros2-odometry",
        "/py_sins/odom",
        "--ros2-domain-id",
        "5",
        "--report-dir",
    ])
    .arg(dir.join("eval"));
    let mut client = Command::new(&py);
    client.arg(examples.join("py_sins.py")).args([
        "--run-id",
        run_id,
        "--algorithm",
        "py-sins",
        "--ros2-odometry",
        "/py_sins/odom",
        "--ros2-domain-id",
        "5",
    ]);
    let mut p = start_mesh(
        vec![
            ("nav-eval".into(), eval),
            ("py-sins".into(), client),
            ("imu-emu".into(), service("imu-emu", &sc, run_id)),
            ("table-sim".into(), service("table-sim", &sc, run_id)),
        ],
        &[],
        &dir,
    );
    for name in ["nav-eval", "py-sins", "imu-emu", "table-sim"] {
        let rc = wait_bounded(p.get(name), Duration::from_secs(120));
        assert!(rc.success(), "{name}: {rc}\n{}", mesh_logs(&dir));
    }
    let read = |alg: &str| -> serde_json::Value {
        let t = std::fs::read_to_string(dir.join("eval").join(alg).join("report.json"))
            .unwrap_or_else(|e| panic!("{alg}: {e}\n{}", mesh_logs(&dir)));
        serde_json::from_str(&t).unwrap()
    };
    let own = read("py-sins");
    let ros = read("ros2_py_sins_odom");
    for r in [&own, &ros] {
        assert_eq!(r["status"]["ok"], true, "{}", r["status"]);
        let s = &r["solution"];
        assert_eq!(s["bad_values"], 0, "{s}");
        assert_eq!(s["skipped"], 0, "{s}");
        assert_eq!(s["scored"], s["expected_last_index"], "{s}");
    }
    assert_eq!(ros["solution"]["scored"], own["solution"]["scored"]);
    // The same solution through two encodings. Velocity: rotated into the body axes in
    // Python and back in Rust, two rotations' rounding, 1e-15 relative of |v| ≤ 1 m/s:
    // 1e-12 m/s bounds it. Position: through Earth-fixed coordinates twice
    // (docs/physics.md#local-enu), each rounding 7e-10 m of 6.4e6 m: 1e-8 m. Attitude:
    // the quaternion is carried as is.
    let f = |r: &serde_json::Value, k: &str, i: usize| r["final"][k][i].as_f64().unwrap();
    for i in 0..3 {
        let (a, b) = (f(&own, "vel_err_enu_mps", i), f(&ros, "vel_err_enu_mps", i));
        assert!((a - b).abs() < 1e-12, "velocity {i}: {a} vs {b}");
        let (a, b) = (f(&own, "pos_err_enu_m", i), f(&ros, "pos_err_enu_m", i));
        assert!((a - b).abs() < 1e-8, "position {i}: {a} vs {b}");
        let (a, b) = (f(&own, "att_err_enu_rad", i), f(&ros, "att_err_enu_rad", i));
        assert_eq!(a, b, "attitude {i}");
    }
    // The roll's East step is there (paper eq. 17, 2 pi g tau_a ≈ 6.2e-2 m/s, the
    // closed form in the report): the comparison above is of errors that moved, not
    // of zeros. 1e-3 as for the Python navigator in tests/tests/python_client.rs (its
    // simplifications are of order (w h)^2 g T).
    let closed = ros["predicted"]["closed_form"]["segments"][1]["dv_enu_mps"][0]
        .as_f64()
        .unwrap();
    let dv = ros["segments"][1]["dv_enu_mps"][0].as_f64().unwrap();
    assert!(
        (dv / closed - 1.0).abs() < 1e-3,
        "East step {dv} vs {closed}"
    );
}
