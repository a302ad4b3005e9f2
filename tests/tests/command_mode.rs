//! The table driven segment by segment on remote command (`[run] control = "command"`),
//! and several runs sharing one Zenoh network, all as separate processes on localhost.

use prost::Message;
use sinsbench_proto::v1;
use sinsbench_tests::{
    bin_dir, free_port, report, root, start_services, start_services_on, start_services_with,
    temp_dir, wait_bounded, write_scenario,
};
use std::f64::consts::TAU;
use std::process::Command;
use std::time::Duration;

/// Normal gravity at the scenarios' site (55.75 N, 150 m), from the same formula the
/// bench uses (docs/physics.md#earth-model: Somigliana with height term).
fn g_site() -> f64 {
    sins_core::earth::normal_gravity_mps2(55.75f64.to_radians(), 150.0)
}

/// Runs `table-ctl` against the table listening on `port`; returns (exit code, output).
fn ctl(port: u16, run_id: &str, args: &[&str]) -> (i32, String) {
    ctl_with(port, run_id, &[], args)
}

/// [`ctl`] with table-ctl's own `flags` before the command.
fn ctl_with(port: u16, run_id: &str, flags: &[&str], args: &[&str]) -> (i32, String) {
    let out = Command::new(bin_dir().join("table-ctl"))
        .args([
            "--connect",
            &format!("tcp/127.0.0.1:{port}"),
            "--run-id",
            run_id,
        ])
        .args(["--timeout-s", "20"])
        .args(flags)
        .args(args)
        .output()
        .expect("run table-ctl");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    eprintln!("table-ctl {args:?}: {text}");
    (out.status.code().unwrap_or(-1), text)
}

fn segments(r: &serde_json::Value) -> Vec<serde_json::Value> {
    r["segments"].as_array().unwrap().clone()
}

#[test]
fn commanded_segments_run_exactly_and_bad_commands_are_refused() {
    // Fast pacing: a hold, a 2π roll and a hold arrive one by one over Zenoh; a roll
    // past the table's rate limit is refused with the limit's name, and so are a
    // `start` after other segments and an unknown kind. The commanded roll gives the East step of the
    // 2π-roll law, 2 pi g tau_a (docs/physics.md#roll-step, paper eqs. 12-17), within
    // 0.1% as in plan mode (the closed form neglects Schuler/Coriolis, ~5e-5 here),
    // with nothing lost and the table's truth stream agreeing with the revised plan.
    let dir = temp_dir("cmd-fast");
    let sc = root().join("scenarios/command_mode_roll.toml");
    let (mut procs, ports) = start_services(&sc, &dir, "cmd-fast");
    let table = ports[2];
    let roll = r#"kind = "roll", axis = 1, turns = 1, rate_deg_s = 30, accel_deg_s2 = 30"#;
    let (c, out) = ctl(
        table,
        "cmd-fast",
        &["segment", r#"kind = "hold", duration_s = 3"#],
    );
    assert_eq!(c, 0, "{out}");
    let (c, out) = ctl(table, "cmd-fast", &["segment", roll]);
    assert_eq!(c, 0, "{out}");
    assert!(out.contains("segment 2 (roll) queued: 3.000000 s"), "{out}");
    let (c, out) = ctl(
        table,
        "cmd-fast",
        &[
            "segment",
            r#"kind = "roll", axis = 1, turns = 1, rate_deg_s = 300, accel_deg_s2 = 100"#,
        ],
    );
    assert_eq!(c, 1, "{out}");
    assert!(out.contains("max_rate_deg_s = 100"), "{out}");
    let (c, out) = ctl(table, "cmd-fast", &["start"]);
    assert_eq!(c, 1, "{out}");
    let (c, out) = ctl(table, "cmd-fast", &["segment", r#"kind = "spin""#]);
    assert_eq!(c, 1, "{out}");
    assert!(out.contains("unknown variant `spin`"), "{out}");
    let (c, out) = ctl(
        table,
        "cmd-fast",
        &["segment", r#"kind = "hold", duration_s = 5"#],
    );
    assert_eq!(c, 0, "{out}");
    let (c, out) = ctl(table, "cmd-fast", &["stop"]);
    assert_eq!(c, 0, "{out}");
    let status = wait_bounded(procs.get("nav-client"), Duration::from_secs(60));
    let r = report(&dir);
    assert!(
        status.success(),
        "{} (stream: {})",
        r["status"],
        r["stream"]
    );
    // 3 + 14 + 5 s of plan and the scenario's 2 s tail, at 1 kHz.
    assert_eq!(r["imu"]["samples"], 24_000);
    assert_eq!(r["imu"]["lost"], 0);
    assert_eq!(r["stream"]["malformed_messages"], 0);
    assert_eq!(r["stream"]["truth_mismatches"], 0);
    assert!(r["stream"]["truth_messages"].as_u64().unwrap() >= 2_000);
    let segs = segments(&r);
    let kinds: Vec<&str> = segs.iter().map(|s| s["kind"].as_str().unwrap()).collect();
    assert_eq!(kinds, ["hold", "roll", "hold"]);
    let dv_e = segs[1]["dv_enu_mps"][0].as_f64().unwrap();
    let step = TAU * g_site() * 1e-3;
    assert!((dv_e / step - 1.0).abs() < 1e-3, "{dv_e} vs {step}");
}

#[test]
fn realtime_commands_start_after_the_lead_and_the_table_rests_in_between() {
    // Realtime pacing: the table rests until the command, which it schedules at least
    // start_delay_s ahead (a "wait for command" hold is inserted); the roll's step is
    // the 2π-roll law within 0.1% as above, and the stream is complete (the IMU keeps
    // sampling the rest pose while it waits).
    let dir = temp_dir("cmd-rt");
    let text = std::fs::read_to_string(root().join("scenarios/command_mode_roll.toml"))
        .unwrap()
        .replace(
            "control = \"command\"",
            "control = \"command\"\npacing = \"realtime\"",
        );
    let sc = write_scenario(&dir, "rt.toml", &text);
    let (mut procs, ports) = start_services(&sc, &dir, "cmd-rt");
    std::thread::sleep(Duration::from_millis(1500));
    let (c, out) = ctl(
        ports[2],
        "cmd-rt",
        &[
            "segment",
            r#"kind = "roll", axis = 1, turns = 1, rate_deg_s = 90, accel_deg_s2 = 90"#,
        ],
    );
    assert_eq!(c, 0, "{out}");
    let (c, out) = ctl(ports[2], "cmd-rt", &["stop"]);
    assert_eq!(c, 0, "{out}");
    let status = wait_bounded(procs.get("nav-client"), Duration::from_secs(40));
    let r = report(&dir);
    assert!(
        status.success(),
        "{} (stream: {})",
        r["status"],
        r["stream"]
    );
    assert_eq!(r["imu"]["lost"], 0);
    assert_eq!(r["stream"]["truth_mismatches"], 0);
    let segs = segments(&r);
    let kinds: Vec<&str> = segs.iter().map(|s| s["kind"].as_str().unwrap()).collect();
    assert_eq!(kinds, ["hold", "roll"], "a wait hold, then the roll");
    // The command came at plan time >= 0, so the roll starts >= start_delay_s (0.5 s).
    assert_eq!(segs[0]["label"], "wait for command");
    assert!(segs[0]["end_s"].as_f64().unwrap() >= 0.5);
    let dv_e = segs[1]["dv_enu_mps"][0].as_f64().unwrap();
    let step = TAU * g_site() * 1e-3;
    assert!((dv_e / step - 1.0).abs() < 1e-3, "{dv_e} vs {step}");
}

#[test]
fn two_runs_share_one_zenoh_network_without_crosstalk() {
    // Six processes in one Zenoh mesh (every process connects to every other), two
    // runs told apart only by their run id, at the same time in fast pacing: one with
    // tau_a = 1 ms, one with 2 ms. Each report must show its own step, 2 pi g tau_a
    // (docs/physics.md#roll-step) within 0.1%, and no foreign, lost or out-of-order
    // batches: a leak of one run's batches into the other would show as out-of-order
    // or malformed batches and as a wrong step.
    let dir = temp_dir("crosstalk");
    let base = std::fs::read_to_string(root().join("scenarios/fig2_roll_north.toml")).unwrap();
    let two = base.replace(
        "accel_delay_ns = [1000000, 1000000, 1000000]",
        "accel_delay_ns = [2000000, 2000000, 2000000]",
    );
    assert_ne!(base, two);
    let sa = write_scenario(&dir, "a.toml", &base);
    let sb = write_scenario(&dir, "b.toml", &two);
    let (da, db) = (dir.join("a"), dir.join("b"));
    let pa = [free_port(), free_port(), free_port()];
    let pb = [free_port(), free_port(), free_port()];
    let mut a = start_services_on(&sa, &da, "run-a", pa, &pb);
    let mut b = start_services_on(&sb, &db, "run-b", pb, &pa);
    let st_a = wait_bounded(a.get("nav-client"), Duration::from_secs(120));
    let st_b = wait_bounded(b.get("nav-client"), Duration::from_secs(120));
    for (dir, tau, st) in [(&da, 1e-3, st_a), (&db, 2e-3, st_b)] {
        let r = report(dir);
        assert!(st.success(), "{}", r["status"]);
        assert_eq!(r["imu"]["lost"], 0);
        assert_eq!(r["imu"]["samples"], 44_000);
        for k in [
            "malformed_messages",
            "out_of_order_batches",
            "lost_batches",
            "truth_mismatches",
        ] {
            assert_eq!(r["stream"][k], 0, "{k} in {}", dir.display());
        }
        let roll = segments(&r)
            .into_iter()
            .find(|s| s["kind"] == "roll")
            .unwrap();
        let dv_e = roll["dv_enu_mps"][0].as_f64().unwrap();
        let step = TAU * g_site() * tau;
        assert!(
            (dv_e / step - 1.0).abs() < 1e-3,
            "{dv_e} vs {step} ({})",
            dir.display()
        );
    }
}

#[test]
fn under_a_run_key_only_the_keyed_controller_changes_the_plan() {
    // docs/protocol.md, "Run keys": with a run key the table takes a command only with
    // a valid tag and the revision it follows, and the controller takes only the
    // table's tagged reply. A controller without the key is refused, a keyed command
    // naming a past revision (what a replayed one does) is refused, a forger answering
    // every command "accepted" beside the table is ignored, and the run holds exactly
    // the keyed controller's one segment.
    let dir = temp_dir("cmd-keyed");
    let key = dir.join("run.key");
    std::fs::write(&key, b"a run key of thirty-two bytes!!!").unwrap();
    let key_flag = ["--auth-key", key.to_str().unwrap()];
    let sc = root().join("scenarios/command_mode_roll.toml");
    let args: Vec<String> = key_flag.iter().map(|s| s.to_string()).collect();
    let (mut procs, ports) = start_services_with(&sc, &dir, "cmd-keyed", &args);
    let table = ports[2];
    // A forger's queryable on the control key, answering every command "accepted",
    // listening where the controller also connects.
    let forger_port = free_port();
    let rt = tokio::runtime::Runtime::new().unwrap();
    let forger = rt.block_on(async {
        let bus = sinsbench_bus::BusArgs {
            auth_key: None,
            connect: Vec::new(),
            listen: vec![format!("tcp/127.0.0.1:{forger_port}")],
            zenoh_config: None,
            mode: "peer".into(),
            prefix: "sinsbench".into(),
            run_id: "cmd-keyed".into(),
        };
        let keys = bus.keys().unwrap();
        let s = bus.open().await.unwrap();
        let q = s
            .declare_queryable(keys.control())
            .callback(|q| {
                let forged = v1::ControlReply {
                    accepted: true,
                    message: "forged: accepted".into(),
                    revision: 99,
                    ..Default::default()
                };
                let key = q.key_expr().clone();
                let _ = zenoh::Wait::wait(
                    q.reply(key, forged.encode_to_vec())
                        .attachment(b"ab:00".to_vec()),
                );
            })
            .await
            .unwrap();
        (s, q)
    });
    let forger_flags = ["--connect", &format!("tcp/127.0.0.1:{forger_port}")];
    let hold = r#"kind = "hold", duration_s = 2"#;
    let (c, out) = ctl(table, "cmd-keyed", &["segment", hold]);
    assert_eq!(c, 1, "{out}");
    assert!(out.contains("not signed with the run key"), "{out}");
    let keyed: Vec<&str> = key_flag.iter().chain(&forger_flags).copied().collect();
    let (c, out) = ctl_with(table, "cmd-keyed", &keyed, &["segment", hold]);
    assert_eq!(c, 0, "{out}");
    assert!(
        out.contains("plan revision 1"),
        "the table's reply, not the forger's: {out}"
    );
    let past: Vec<&str> = keyed
        .iter()
        .copied()
        .chain(["--after-revision", "0"])
        .collect();
    let (c, out) = ctl_with(table, "cmd-keyed", &past, &["segment", hold]);
    assert_eq!(c, 1, "{out}");
    assert!(out.contains("after_revision = 0"), "{out}");
    let (c, out) = ctl_with(table, "cmd-keyed", &keyed, &["stop"]);
    assert_eq!(c, 0, "{out}");
    let status = wait_bounded(procs.get("nav-client"), Duration::from_secs(60));
    drop(forger);
    let r = report(&dir);
    assert!(
        status.success(),
        "{} (stream: {})",
        r["status"],
        r["stream"]
    );
    let kinds: Vec<String> = segments(&r)
        .iter()
        .map(|s| s["kind"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(kinds, ["hold"]);
    // 2 s of plan and the scenario's 2 s tail, at 1 kHz.
    assert_eq!(r["imu"]["samples"], 4_000);
}
