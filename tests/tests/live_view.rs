//! The live view (`sinsbench-live`) joined by an independent client of the Foxglove
//! WebSocket protocol: tests/python/foxglove_client.py, written from the protocol's
//! specification with the `websockets` package from PyPI, decodes every channel with
//! the schema the server advertised. The values it received must be the run's own
//! (nav-client's report.json), and the layout file we ship must name only channels the
//! view advertises.
//!
//! The Python environment: `$SINSBENCH_PYTHON`, or a virtual environment under
//! `target/python-venv` (examples/python/requirements.txt, from PyPI).

use sinsbench_tests::{
    bin_dir, mesh_logs, python, report, root, service, start_mesh, temp_dir, wait_bounded,
    write_scenario,
};
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

/// The port the live view printed (`serving on ws://HOST:PORT`) in its log.
fn served_port(log: &Path, limit: Duration) -> u16 {
    let t0 = Instant::now();
    loop {
        let text = std::fs::read_to_string(log).unwrap_or_default();
        if let Some(rest) = text.split("serving on ws://").nth(1) {
            let addr = rest.lines().next().unwrap();
            return addr.rsplit(':').next().unwrap().parse().unwrap();
        }
        assert!(
            t0.elapsed() < limit,
            "no port in {}:\n{text}",
            log.display()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn f(v: &serde_json::Value) -> f64 {
    // MessageToDict writes 64-bit integers as strings, doubles as numbers.
    v.as_f64()
        .or_else(|| v.as_str().and_then(|s| s.parse().ok()))
        .unwrap_or_else(|| panic!("not a number: {v}"))
}

#[test]
fn an_independent_foxglove_client_sees_the_runs_own_values() {
    let py = python();
    let dir = temp_dir("live-view");
    // A 2π roll about the North axis (docs/physics.md#roll-step), shortened: the view
    // must show the gimbal turning and the report's numbers.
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
wait_for = ["imu-emu", "nav-client", "live-view"]
"#,
    );
    let run_id = "live-view";
    let mut live = Command::new(bin_dir().join("sinsbench-live"));
    live.args(["--run-id", run_id, "--port", "0", "--wait-viewer"])
        .args([
            "--until",
            "table-sim",
            "--until",
            "imu-emu",
            "--until",
            "nav-client",
        ])
        .args(["--linger-s", "1", "--timeout-s", "120"]);
    let mut nav = service("nav-client", &sc, run_id);
    nav.arg("--report-dir").arg(dir.join("nav"));
    let names = ["sinsbench-live", "nav-client", "imu-emu", "table-sim"];
    let mut p = start_mesh(
        vec![
            (names[0].into(), live),
            (names[1].into(), nav),
            (names[2].into(), service("imu-emu", &sc, run_id)),
            (names[3].into(), service("table-sim", &sc, run_id)),
        ],
        &[],
        &dir,
    );
    let logs = || mesh_logs(&dir);
    let port = served_port(&dir.join("sinsbench-live.log"), Duration::from_secs(30));
    let client = Command::new(&py)
        .arg(root().join("tests/python/foxglove_client.py"))
        .args(["--url", &format!("ws://127.0.0.1:{port}")])
        .args(["--until", "sinsbench", "--timeout-s", "90"])
        .output()
        .expect("python");
    for name in names {
        let rc = wait_bounded(p.get(name), Duration::from_secs(120));
        assert!(rc.success(), "{name}: {rc}\n{}", logs());
    }
    assert!(
        client.status.success(),
        "client: {}\n{}\n{}",
        client.status,
        String::from_utf8_lossy(&client.stderr),
        logs()
    );
    let seen: serde_json::Value = serde_json::from_slice(&client.stdout).unwrap();
    let r = report(&dir.join("nav"));
    assert_eq!(r["status"]["ok"], true, "{}", r["status"]);

    // Every channel advertised with its schema; Foxglove's own for the 3D panel.
    let ch = &seen["channels"];
    assert_eq!(ch["/tf"], "foxglove.FrameTransforms", "{ch}");
    assert_eq!(ch["/table/model"], "foxglove.SceneUpdate", "{ch}");
    for t in ["/imu", "/nav/errors", "/nav/report", "/run/status"] {
        assert!(ch[t].is_string(), "{t} not advertised: {ch}");
    }
    // The gimbal chain of a one-axis table, up to the IMU.
    let tf: Vec<(String, String)> = serde_json::from_value(seen["tf_children"].clone()).unwrap();
    assert_eq!(
        tf,
        [
            ("enu".to_string(), "gimbal_1".to_string()),
            ("gimbal_1".to_string(), "imu".to_string())
        ]
    );
    // Each display stream showed something, decimated (30 Hz of a 16 s plan: at most
    // about 480 transforms, far fewer than the table's 1600 truth messages).
    let counts = &seen["counts"];
    println!("shown: {counts}; view: {}", seen["view_status"]);
    for t in ["/tf", "/imu", "/nav/errors", "/table/model"] {
        assert!(f(&counts[t]) >= 1.0, "{t}: {counts}");
    }
    assert!(f(&counts["/tf"]) <= 500.0, "{counts}");

    // The report as the client decoded it: the run's own numbers, to the bit (the
    // doubles travel unchanged through protobuf twice).
    let got = &seen["reports"]["sinsbench"];
    assert_eq!(f(&got["samples"]), f(&r["imu"]["samples"]), "{got}");
    assert_eq!(f(&got["lost"]), 0.0);
    let fe = &r["final"];
    for (i, c) in ["e", "n", "u"].iter().enumerate() {
        assert_eq!(
            f(&got[format!("vel_err_{c}_mps")]),
            f(&fe["vel_err_enu_mps"][i]),
            "vel {c}"
        );
        assert_eq!(
            f(&got[format!("pos_err_{c}_m")]),
            f(&fe["pos_err_enu_m"][i]),
            "pos {c}"
        );
    }
    // The error series shown beside its prediction (the linear model is on). The last
    // value is always shown: the series' last point, at most one series interval
    // (`[run] series_every_s` = 10 ms) plus one sample before the report's final time.
    // Its East velocity error carries the 1 ms accelerometer delay's roll step,
    // docs/physics.md#roll-step (paper eq. 17: 2π g τ_a ≈ 0.062 m/s), measured and
    // predicted by the linear model (docs/physics.md#linear-model) within 1e-3 of the
    // step, the model's accuracy the navigation tests hold it to on such a roll; and
    // it is the report's final error within the same 1e-3 (10 ms of a hold after the
    // roll changes it far less).
    let e = &seen["last"]["/nav/errors"];
    assert_eq!(e["has_prediction"], true, "{e}");
    let t_end = f(&fe["t_s"]);
    assert!(
        (t_end - f(&e["t_s"])).abs() <= 0.0111,
        "the last point shown is at {} s, the run ends at {t_end} s",
        e["t_s"]
    );
    let step = r["segments"][1]["dv_enu_mps"][0].as_f64().unwrap();
    let closed = f(&r["predicted"]["closed_form"]["segments"][1]["dv_enu_mps"][0]);
    assert!(
        (step / closed - 1.0).abs() < 1e-3,
        "step {step} vs 2π g τ {closed}"
    );
    let (m, p) = (f(&e["vel_err_e_mps"]), f(&e["predicted_vel_err_e_mps"]));
    assert!(
        (m - p).abs() < 1e-3 * step.abs(),
        "measured {m} vs predicted {p}"
    );
    let last = f(&fe["vel_err_enu_mps"][0]);
    assert!(
        (m - last).abs() < 1e-3 * step.abs(),
        "shown {m} vs final {last}"
    );
    // The view's own account: every IMU batch seen, nothing refused.
    let vs = &seen["view_status"];
    assert_eq!(vs["state"], "RUN_STATE_FINISHED", "{vs}");
    assert!(f(&vs["view_batches"]) >= 1.0, "{vs}");

    // The layout we ship opens only channels the view advertises.
    check_layout(ch);
}

/// docs/foxglove-layout.json parses, and every topic it names is one the view
/// advertised (a `"/…"` string at the start of a message path or a topic field).
fn check_layout(advertised: &serde_json::Value) {
    let text = std::fs::read_to_string(root().join("docs/foxglove-layout.json")).unwrap();
    let layout: serde_json::Value = serde_json::from_str(&text).expect("the layout is JSON");
    let mut topics = Vec::new();
    fn walk(v: &serde_json::Value, key: &str, out: &mut Vec<String>) {
        match v {
            serde_json::Value::Object(m) => m.iter().for_each(|(k, v)| walk(v, k, out)),
            serde_json::Value::Array(a) => a.iter().for_each(|v| walk(v, key, out)),
            serde_json::Value::String(s) => {
                let named = matches!(key, "value" | "topic" | "topicPath" | "path")
                    || key.starts_with("topics");
                if named && s.starts_with('/') {
                    let topic: String = s
                        .split(['.', '{', '['])
                        .next()
                        .unwrap_or_default()
                        .to_string();
                    out.push(topic);
                }
            }
            _ => {}
        }
    }
    walk(&layout, "", &mut topics);
    // The 3D panel's topics are keys of its "topics" object.
    if let Some(panels) = layout["configById"].as_object() {
        for p in panels.values() {
            if let Some(t) = p["topics"].as_object() {
                topics.extend(t.keys().cloned());
            }
        }
    }
    assert!(!topics.is_empty(), "the layout names no topic");
    for t in &topics {
        assert!(
            advertised[t.as_str()].is_string(),
            "the layout names {t}, which the view does not advertise"
        );
    }
    // The 3D panel reads every frame transform topic by itself: /tf need not be named.
    for t in [
        "/table/model",
        "/imu",
        "/nav/errors",
        "/nav/report",
        "/run/status",
    ] {
        assert!(
            topics.iter().any(|x| x == t),
            "the layout does not show {t}"
        );
    }
    // The frames the 3D panel follows and lists are ones the view publishes.
    let panel = &layout["configById"]["3D!table"];
    let mut frames: Vec<String> = panel["transforms"]
        .as_object()
        .expect("the 3D panel lists the frames")
        .keys()
        .filter_map(|k| k.strip_prefix("frame:").map(str::to_string))
        .collect();
    frames.push(panel["followTf"].as_str().expect("followTf").to_string());
    for f in &frames {
        use sinsbench_record::view::{FRAME_ENU, FRAME_IMU, gimbal_frame};
        let known = f == FRAME_ENU || f == FRAME_IMU || (1..=3).any(|k| *f == gimbal_frame(k));
        assert!(
            known,
            "the layout names frame {f}, which the view never publishes"
        );
    }
}
