//! The evaluator (`nav-eval`) scores any algorithm's published solutions
//! against the truth, over real processes on localhost.
//!
//! - nav-client publishing its own solution, scored by nav-eval, gives nav-client's own
//!   report to the last digit (same scorer, the same solution bits on the wire).
//! - A foreign stream that skips samples, carries a NaN and repeats a sample is
//!   reported as such (counted, the first refusal named), never interpolated over.

use prost::Message;
use sinsbench_proto::v1;
use sinsbench_tests::{mesh_logs, service, start_mesh, temp_dir, wait_bounded, write_scenario};
use std::sync::Arc;
use std::time::Duration;

/// The Fig. 2 roll (docs/physics.md#roll-step,
/// paper eq. 17), shortened: 1 s hold, one turn at 30 deg/s, 2 s hold.
fn short_roll(wait_for: &[&str]) -> String {
    let list: Vec<String> = wait_for.iter().map(|n| format!("{n:?}")).collect();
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
wait_for = [{}]
"#,
        list.join(", ")
    )
}

fn json(path: &std::path::Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).expect("JSON")
}

#[test]
fn the_evaluator_scores_our_own_solutions_to_our_own_report_bit_for_bit() {
    let dir = temp_dir("eval-own");
    let sc = write_scenario(
        &dir,
        "roll.toml",
        // The example subscriber too: it must see the plan, which the table announces
        // as soon as those it waits for are up.
        &short_roll(&["imu-emu", "nav-client", "nav-eval", "example-subscriber"]),
    );
    let run = "eval-own";
    let mut nav = service("nav-client", &sc, run);
    nav.arg("--publish-solution")
        .arg("--report-dir")
        .arg(dir.join("own"));
    let mut eval = service("nav-eval", &sc, run);
    eval.args(["--algorithm", "sinsbench", "--report-dir"])
        .arg(dir.join("eval"));
    let mut sub = service("example-subscriber", &sc, run);
    sub.arg("--until-end");
    let mut p = start_mesh(
        vec![
            ("nav-client".into(), nav),
            ("nav-eval".into(), eval),
            ("example-subscriber".into(), sub),
            ("imu-emu".into(), service("imu-emu", &sc, run)),
            ("table-sim".into(), service("table-sim", &sc, run)),
        ],
        &[],
        &dir,
    );
    for name in ["nav-eval", "nav-client", "example-subscriber"] {
        let rc = wait_bounded(p.get(name), Duration::from_secs(90));
        assert!(rc.success(), "{name}: {rc}\n{}", mesh_logs(&dir));
    }
    let own = json(&dir.join("own/report.json"));
    let ev = json(&dir.join("eval/sinsbench/report.json"));
    // The same scorer on the same solution bits: equal to the last digit.
    for field in [
        "final",
        "segments",
        "predicted",
        "heading_drift_deg_h",
        "imu",
    ] {
        assert_eq!(own[field], ev[field], "{field} differs");
    }
    assert_eq!(
        std::fs::read(dir.join("own/series.csv")).unwrap(),
        std::fs::read(dir.join("eval/sinsbench/series.csv")).unwrap(),
        "series differ"
    );
    // nav-eval cross-checks the table's truth stream as nav-client does.
    for field in [
        "truth_messages",
        "truth_lost",
        "truth_mismatches",
        "batches",
    ] {
        assert_eq!(own["stream"][field], ev["stream"][field], "stream.{field}");
    }
    let s = &ev["solution"];
    assert_eq!(ev["status"]["ok"], true, "{}", ev["status"]);
    assert_eq!(s["skipped"], 0);
    assert_eq!(s["bad_values"], 0);
    assert_eq!(s["scored"], s["expected_last_index"]);
    assert_eq!(ev["vertical_channel"], "external");
    // The roll's East step: 2 pi g tau_a (paper eq. 17) within 0.1% (the e2e tolerance;
    // the measured step includes ~5e-5 of drift, ARCHITECTURE.md).
    let g = ev["predicted"]["closed_form"]["segments"][1]["dv_enu_mps"][0]
        .as_f64()
        .unwrap();
    let dv = ev["segments"][1]["dv_enu_mps"][0].as_f64().unwrap();
    assert!((dv / g - 1.0).abs() < 1e-3, "step {dv} vs closed form {g}");
    // The example subscriber printed the stream and its end.
    let log = std::fs::read_to_string(dir.join("example-subscriber.log")).unwrap();
    assert!(log.contains("plan rev 0: 3 segments"), "{log}");
    assert!(log.contains("imu end: last sample "), "{log}");
    assert!(log.contains("solution sinsbench"), "{log}");
}

#[test]
fn skipped_repeated_and_bad_solutions_are_counted_and_named_not_interpolated() {
    let dir = temp_dir("eval-flaky");
    let sc = write_scenario(
        &dir,
        "roll.toml",
        &short_roll(&["imu-emu", "nav-eval", "flaky"]),
    );
    let run = "eval-flaky";
    let plan = Arc::new(
        sinsbench_scenario::Scenario::load(&sc)
            .unwrap()
            .plan()
            .expect("plan"),
    );
    let last = (plan.duration_s() * 1000.0 + 1e-9).floor() as u64;
    let mut eval = service("nav-eval", &sc, run);
    eval.args(["--algorithm", "flaky", "--report-dir"])
        .arg(dir.join("eval"));
    let ports = [sinsbench_tests::free_port()];
    let mut p = start_mesh(
        vec![
            ("nav-eval".into(), eval),
            ("imu-emu".into(), service("imu-emu", &sc, run)),
            ("table-sim".into(), service("table-sim", &sc, run)),
        ],
        &ports,
        &dir,
    );
    // The "flaky" algorithm: this test, on its own session, reporting the rest pose
    // at every sample but skipping every 100th, a NaN at sample 50, sample 10 twice.
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let bus = sinsbench_bus::BusArgs {
            auth_key: None,
            connect: vec![],
            listen: vec![format!("tcp/127.0.0.1:{}", ports[0])],
            zenoh_config: None,
            mode: "peer".into(),
            prefix: "sinsbench".into(),
            run_id: run.into(),
        };
        let session = bus.open().await.expect("session");
        let keys = bus.keys().unwrap();
        let publisher = session
            .declare_publisher(keys.nav_solution("flaky"))
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .await
            .unwrap();
        let gate = sinsbench_bus::MatchGate::new(&publisher).await.unwrap();
        let (_, never) = tokio::sync::watch::channel(false);
        gate.wait(Duration::from_secs(30), &never)
            .await
            .expect("nav-eval subscribes");
        // Up before the first solution, as a real algorithm (subscribed, then its
        // token): the table starts once it is seen, and nav-eval reads solutions only
        // once it has the plan (until then they wait in Zenoh, blocking this put).
        let _alive = session
            .liveliness()
            .declare_token(keys.alive("flaky"))
            .await
            .unwrap();
        let rest = sinsbench_nav::errors::true_point(&plan, 0.0);
        let q = nalgebra::UnitQuaternion::from_matrix(&rest.nav_from_body);
        let msg = |k: u64, vx: f64| v1::NavSolution {
            algorithm: "flaky".into(),
            sample_index: k,
            t_ns: (k * 1_000_000) as i64,
            position: Some(v1::Site {
                latitude_rad: rest.latitude_rad,
                longitude_rad: rest.longitude_rad,
                height_m: rest.height_m,
            }),
            vel_enu_mps: Some(v1::Vec3 {
                x: vx,
                y: 0.0,
                z: 0.0,
            }),
            nav_from_body: Some(v1::Quaternion {
                w: q.w,
                x: q.i,
                y: q.j,
                z: q.k,
            }),
        };
        for k in 1..=last {
            if k % 100 == 0 {
                continue;
            }
            let m = if k == 50 {
                msg(k, f64::NAN)
            } else {
                msg(k, 0.0)
            };
            publisher.put(m.encode_to_vec()).await.unwrap();
            if k == 10 {
                publisher.put(msg(k, 0.0).encode_to_vec()).await.unwrap();
            }
        }
        let rc = tokio::task::spawn_blocking(move || {
            let rc = wait_bounded(p.get("nav-eval"), Duration::from_secs(90));
            (rc, p)
        })
        .await
        .unwrap();
        assert_eq!(
            rc.0.code(),
            Some(1),
            "a flawed stream fails the run\n{}",
            mesh_logs(&dir)
        );
        let _ = session.close().await;
    });
    let r = json(&dir.join("eval/flaky/report.json"));
    let s = &r["solution"];
    let skipped = last / 100 + 1; // every 100th, and the refused NaN
    assert_eq!(s["expected_last_index"], last);
    assert_eq!(s["skipped"], skipped, "{s}");
    assert_eq!(s["scored"], last - skipped);
    assert_eq!(s["bad_values"], 1);
    assert_eq!(s["out_of_order"], 1);
    let first_bad = s["first_bad"].as_str().unwrap();
    assert!(
        first_bad.contains("vel_enu_mps.x") && first_bad.contains("finite"),
        "{first_bad}"
    );
    assert_eq!(r["status"]["ok"], false);
    let reason = r["status"]["reason"].as_str().unwrap();
    assert!(reason.contains("refused"), "{reason}");
    // The truth is the same for any algorithm: its closed forms are reported too.
    assert!(r["predicted"]["closed_form"]["segments"][1]["dv_enu_mps"][0].is_f64());
}
