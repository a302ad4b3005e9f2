//! Bench logs through `nav-log` (docs/bench-logs.md): an emulated run exported as the
//! documented CSV logs (IMU samples; encoder angles sampled and quantised like a real
//! table's) and navigated back with the truth rebuilt from the encoders
//! (docs/physics.md#encoder-truth) gives the emulated delays back within the reported
//! uncertainty; bad logs are refused with their line, gaps are reported.

use sinsbench_tests::{bin_dir, root, temp_dir};
use std::path::{Path, PathBuf};
use std::process::Command;

fn nav_log(args: &[&str]) -> std::process::Output {
    Command::new(bin_dir().join("nav-log"))
        .args(args)
        .output()
        .expect("nav-log")
}

fn ok(out: &std::process::Output) -> String {
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "nav-log failed: {err}");
    err
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn export(scenario: &Path, dir: &Path, lsb_deg: &str) {
    ok(&nav_log(&[
        "export",
        s(scenario),
        "--out",
        s(dir),
        "--encoder-rate-hz",
        "500",
        "--encoder-lsb-deg",
        lsb_deg,
        "--clock-origin-s",
        "1000",
    ]));
}

fn report(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap()
}

/// The model fit's parameters: (name, value, sigma), and the total sigma if present.
fn delays(r: &serde_json::Value) -> Vec<(String, f64, f64, Option<f64>)> {
    let fit = &r["predicted"]["model_fit"]["parameters"];
    let total = &r["encoder_truth"]["total_sigma"];
    fit.as_array()
        .unwrap()
        .iter()
        .enumerate()
        .filter(|(_, p)| p["name"].as_str().unwrap().starts_with("tau_"))
        .map(|(i, p)| {
            (
                p["name"].as_str().unwrap().to_string(),
                p["value"].as_f64().unwrap(),
                p["sigma"].as_f64().unwrap(),
                total[i]["sigma"].as_f64(),
            )
        })
        .collect()
}

/// The emulated delays of the three-roll scenario (its `[imu]`), in the fit's order.
const TRUE_DELAYS_NS: [f64; 6] = [640000.0, -180000.0, 1250000.0, -90000.0, 270000.0, 40000.0];

fn three_roll() -> PathBuf {
    root().join("scenarios/model_fit_three_roll.toml")
}

#[test]
fn exact_encoders_give_the_delays_back_to_the_nanosecond() {
    // Without rounding, the encoder residual from the plan is the plan's own rounding
    // (1e-13 deg), so the rebuilt truth is the plan's and the fit is the emulated
    // model fit's: every delay within 1 ns, as docs/physics.md#model-fit finds without
    // noise. The logs are stamped from 1000 s on: plan time 0 is found from the first
    // sample, and the CSV's shortest round-trip decimals read back to the same bits.
    let dir = temp_dir("bench-log-exact");
    export(&three_roll(), &dir, "0");
    let rep = dir.join("report");
    let err = ok(&nav_log(&[
        "run",
        s(&three_roll()),
        "--imu",
        s(&dir.join("imu.csv")),
        "--encoders",
        s(&dir.join("encoders.csv")),
        "--report-dir",
        s(&rep),
    ]));
    assert!(err.contains("plan time 0 at 1000 s"), "{err}");
    let r = report(&rep);
    assert_eq!(r["status"]["ok"], true, "{}", r["status"]);
    assert_eq!(r["imu"]["lost"], 0);
    assert_eq!(r["predicted"]["model_fit"]["rank"], 12);
    let got = delays(&r);
    assert_eq!(got.len(), 6);
    for ((name, v, _, _), want) in got.iter().zip(TRUE_DELAYS_NS) {
        assert!((v - want).abs() < 1.0, "{name}: {v} ns, emulated {want} ns");
    }
    let et = &r["encoder_truth"];
    assert_eq!(et["samples"], 38447, "76.892 s at 500 Hz, both ends");
    for a in et["max_residual_from_plan_deg"].as_array().unwrap() {
        assert!(a.as_f64().unwrap() < 1e-9, "{a}");
    }
}

#[test]
fn quantised_encoders_and_a_noisy_imu_give_the_delays_within_their_uncertainty() {
    // The three-roll plan with a navigation-grade IMU's white noise (ARW 0.002 deg/√h,
    // VRW 0.003 m/s/√h, seed 3) and biases, through encoders of 1e-4 deg counts at
    // 500 Hz. The reported uncertainty is the fit's 1σ (IMU noise) and the encoders'
    // share from 8 re-quantised truths, in quadrature (docs/physics.md#encoder-truth).
    // Each delay must lie within 3 of them of the emulated one (a 3σ bound: all six
    // inside with probability 0.984 for a correct σ); and the encoders' share must be
    // there (non-zero) for every delay.
    let dir = temp_dir("bench-log-noisy");
    let text = std::fs::read_to_string(three_roll()).unwrap().replace(
        "# seed = 1\n# [imu.accel_errors]\n# bias_mps2 = [1e-4, -1e-4, 5e-5]\n# vrw_mps_sqrt_h = [0.003, 0.003, 0.003]\n# [imu.gyro_errors]\n# bias_deg_h = [0.01, -0.01, 0.005]\n# arw_deg_sqrt_h = [0.002, 0.002, 0.002]",
        "seed = 3\n[imu.accel_errors]\nbias_mps2 = [1e-4, -1e-4, 5e-5]\nvrw_mps_sqrt_h = [0.003, 0.003, 0.003]\n[imu.gyro_errors]\nbias_deg_h = [0.01, -0.01, 0.005]\narw_deg_sqrt_h = [0.002, 0.002, 0.002]",
    );
    assert!(
        text.contains("seed = 3\n"),
        "the scenario's commented errors moved"
    );
    let sc = dir.join("noisy.toml");
    std::fs::write(&sc, text).unwrap();
    export(&sc, &dir, "1e-4");
    let rep = dir.join("report");
    ok(&nav_log(&[
        "run",
        s(&sc),
        "--imu",
        s(&dir.join("imu.csv")),
        "--encoders",
        s(&dir.join("encoders.csv")),
        "--encoder-lsb-deg",
        "1e-4",
        "--truth-runs",
        "8",
        "--report-dir",
        s(&rep),
    ]));
    let r = report(&rep);
    assert_eq!(r["status"]["ok"], true, "{}", r["status"]);
    assert_eq!(r["encoder_truth"]["truth_runs"], 8);
    for ((name, v, sigma, total), want) in delays(&r).iter().zip(TRUE_DELAYS_NS) {
        let total = total.expect("a total sigma");
        assert!(total > *sigma, "{name}: the encoders add nothing?");
        assert!(
            (v - want).abs() < 3.0 * total,
            "{name}: {v} ns, emulated {want} ns, 1σ {total} ns"
        );
    }
}

#[test]
fn bad_logs_are_refused_with_their_line_and_gaps_are_reported() {
    let dir = temp_dir("bench-log-bad");
    let sc = root().join("examples/bench-log/scenario.toml");
    let imu = std::fs::read_to_string(root().join("examples/bench-log/imu.csv")).unwrap();
    let lines: Vec<&str> = imu.lines().collect();
    // A sample missing (the 10th data line): the run completes and its verdict names the
    // lost sample (exit 1).
    let gap: Vec<&str> = lines
        .iter()
        .enumerate()
        .filter(|(i, _)| *i != 11)
        .map(|(_, l)| *l)
        .collect();
    std::fs::write(dir.join("gap.csv"), gap.join("\n")).unwrap();
    let out = nav_log(&[
        "run",
        s(&sc),
        "--imu",
        s(&dir.join("gap.csv")),
        "--report-dir",
        s(&dir.join("gap")),
    ]);
    assert_eq!(out.status.code(), Some(1));
    let r = report(&dir.join("gap"));
    assert_eq!(r["imu"]["lost"], 1);
    assert!(
        r["status"]["reason"]
            .as_str()
            .unwrap()
            .contains("1 IMU samples lost")
    );
    // A value that is not a number: refused (exit 2), naming the line and column.
    let mut bad: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
    bad[20] = bad[20].replacen(",", ",x", 2);
    std::fs::write(dir.join("bad.csv"), bad.join("\n")).unwrap();
    let out = nav_log(&["run", s(&sc), "--imu", s(&dir.join("bad.csv"))]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("IMU log line 21: column"), "{err}");
    // Encoders out of order: refused with the line.
    let enc = std::fs::read_to_string(root().join("examples/bench-log/encoders.csv")).unwrap();
    let mut e: Vec<&str> = enc.lines().collect();
    e.swap(30, 31);
    std::fs::write(dir.join("enc.csv"), e.join("\n")).unwrap();
    let out = nav_log(&[
        "run",
        s(&sc),
        "--imu",
        s(&root().join("examples/bench-log/imu.csv")),
        "--encoders",
        s(&dir.join("enc.csv")),
    ]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("encoder log line 32") && err.contains("out of order"),
        "{err}"
    );
    // A flag out of its range names the flag and the range.
    let out = nav_log(&["run", s(&sc), "--imu", "x.csv", "--knot-ms", "0"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("--knot-ms = 0: must lie in [0.1, 10000]")
    );
}

#[test]
fn the_example_log_is_the_export_of_its_scenario() {
    // The committed example is what `nav-log export` gives for its scenario (the
    // command in its comment), so the files and the code cannot drift apart.
    let dir = temp_dir("bench-log-example");
    ok(&nav_log(&[
        "export",
        s(&root().join("examples/bench-log/scenario.toml")),
        "--out",
        s(&dir),
        "--encoder-rate-hz",
        "200",
        "--encoder-lsb-deg",
        "1e-4",
        "--clock-origin-s",
        "1000",
    ]));
    for f in ["imu.csv", "encoders.csv"] {
        let made = std::fs::read_to_string(dir.join(f)).unwrap();
        let kept = std::fs::read_to_string(root().join("examples/bench-log").join(f)).unwrap();
        // The IMU log's comment names the scenario's path as given.
        let strip = |t: &str| {
            t.lines()
                .filter(|l| !l.starts_with('#'))
                .collect::<Vec<_>>()
                .join("\n")
        };
        assert_eq!(strip(&made), strip(&kept), "{f} differs from its export");
    }
}

#[test]
fn the_same_run_through_mcap_gives_the_same_fit_as_through_csv() {
    // `nav-log export --mcap` writes the IMU samples as a recording's imu/batch
    // messages (time stamps in plan time) beside the CSV logs (stamped from 1000 s
    // on). Read back from the MCAP with the encoder clock 1000 s ahead
    // (`--table-clock-offset-s 1000`), the run is the CSV run: the CSV's decimals
    // read back to the same bits, so the two fits are equal to the last digit, and
    // every delay is within 1 ns (docs/physics.md#model-fit, no noise).
    let dir = temp_dir("bench-log-mcap");
    ok(&nav_log(&[
        "export",
        s(&three_roll()),
        "--out",
        s(&dir),
        "--encoder-lsb-deg",
        "0",
        "--clock-origin-s",
        "1000",
        "--mcap",
    ]));
    let scenario = three_roll();
    let run = |input: &[&str], rep: &str| {
        let mut args = vec!["run", s(&scenario)];
        args.extend_from_slice(input);
        let enc = dir.join("encoders.csv");
        let out = dir.join(rep);
        args.extend_from_slice(&["--encoders", s(&enc), "--report-dir", s(&out)]);
        ok(&nav_log(&args));
        report(&out)
    };
    let csv = run(&["--imu", s(&dir.join("imu.csv"))], "csv");
    let mcap = run(
        &[
            "--imu-mcap",
            s(&dir.join("imu.mcap")),
            "--table-clock-offset-s",
            "1000",
        ],
        "mcap",
    );
    assert_eq!(mcap["status"]["ok"], true, "{}", mcap["status"]);
    assert_eq!(mcap["imu"]["samples"], csv["imu"]["samples"]);
    assert_eq!(
        mcap["predicted"]["model_fit"]["parameters"],
        csv["predicted"]["model_fit"]["parameters"]
    );
    for ((name, v, _, _), want) in delays(&mcap).iter().zip(TRUE_DELAYS_NS) {
        assert!((v - want).abs() < 1.0, "{name}: {v} ns, emulated {want} ns");
    }
}

/// The fitted parameter `name`'s value.
fn param(r: &serde_json::Value, name: &str) -> f64 {
    r["predicted"]["model_fit"]["parameters"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == name)
        .unwrap_or_else(|| panic!("no {name} in the fit"))["value"]
        .as_f64()
        .unwrap_or_else(|| panic!("{name} not observed"))
}

#[test]
fn a_mount_known_only_to_arcseconds_is_fitted_with_the_delays() {
    // The log of an IMU mounted as the scenario says, navigated against a scenario
    // whose mount is off by (2e-3, -1e-3, 5e-4) deg (zyx Euler: 7, -3.6, 1.8 arcsec).
    // docs/physics.md#alignment: the truth is then turned against the IMU by the
    // small rotation -(x, y, z) about the instrument axes (-8.7, +17.5, -34.9 µrad).
    // Without the alignment in the fit that rotation biases the accelerometer delays
    // by microseconds; with it, the delays come back within 1 ns (the target of
    // docs/physics.md#model-fit without noise) and the mount to 0.01 µrad (its
    // second-order terms are (35 µrad)^2 = 1e-3 µrad).
    let dir = temp_dir("bench-log-mount");
    export(&three_roll(), &dir, "0");
    let text = std::fs::read_to_string(three_roll()).unwrap();
    let off = text.replacen(
        "[table]\n",
        "[table]\n[table.mount]\neuler_zyx_deg = [2e-3, -1e-3, 5e-4]\n",
        1,
    );
    assert_ne!(off, text);
    let run = |name: &str, scenario: String| {
        let path = dir.join(format!("{name}.toml"));
        std::fs::write(&path, scenario).unwrap();
        let rep = dir.join(name);
        let out = nav_log(&[
            "run",
            s(&path),
            "--imu",
            s(&dir.join("imu.csv")),
            "--report-dir",
            s(&rep),
        ]);
        (out, report(&rep))
    };
    // The fit without the alignment does not describe the record: its residual is
    // far above the floors (docs/physics.md#model-fit, the consistency gate), so the
    // run is not ok (exit 1) and says why, though its delays are still reported.
    let (out, blind) = run("blind", off.clone());
    assert_eq!(out.status.code(), Some(1));
    let reason = blind["status"]["reason"].as_str().unwrap();
    assert!(
        reason.starts_with("the model fit is not consistent: chi²/dof"),
        "{reason}"
    );
    assert_eq!(blind["predicted"]["model_fit"]["consistent"], false);
    let worst = delays(&blind)
        .iter()
        .zip(TRUE_DELAYS_NS)
        .map(|((_, v, _, _), want)| (v - want).abs())
        .fold(0.0, f64::max);
    assert!(
        worst > 500.0,
        "the misalignment should show: worst {worst} ns"
    );
    let aligned = off.replacen(
        "scale_factors = false",
        "scale_factors = false\nalignment = true",
        1,
    );
    assert_ne!(aligned, off);
    let (out, r) = run("aligned", aligned);
    ok(&out);
    assert_eq!(r["predicted"]["model_fit"]["converged"], true);
    assert_eq!(r["predicted"]["model_fit"]["consistent"], true);
    for ((name, v, _, _), want) in delays(&r).iter().zip(TRUE_DELAYS_NS) {
        assert!((v - want).abs() < 1.0, "{name}: {v} ns, emulated {want} ns");
    }
    let deg = std::f64::consts::PI / 180.0 * 1e6;
    for (name, want) in [
        ("mount_1", -5e-4 * deg),
        ("mount_2", 1e-3 * deg),
        ("mount_3", -2e-3 * deg),
    ] {
        let v = param(&r, name);
        assert!((v - want).abs() < 0.01, "{name}: {v} µrad, want {want}");
    }
}

/// One IMU log format: what `imu-emu --csv` writes is a bench log `nav-log` reads, and
/// navigating it gives the networked run's numbers (the same samples, stamped with
/// the sample clock, the same navigator): the Fig. 2 roll's East step equal to the
/// last bit to `nav-client --in-process` (docs/physics.md#roll-step is what that step
/// is; here only the two paths are compared, so the tolerance is zero).
#[test]
fn the_imu_emulators_csv_is_a_bench_log_nav_log_navigates() {
    let dir = temp_dir("imu-emu-csv");
    let sc = root().join("scenarios/fig2_roll_north.toml");
    let csv = dir.join("imu.csv");
    let out = Command::new(bin_dir().join("imu-emu"))
        .args([s(&sc), "--csv", s(&csv)])
        .output()
        .expect("imu-emu");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    ok(&nav_log(&[
        "run",
        s(&sc),
        "--imu",
        s(&csv),
        "--report-dir",
        s(&dir.join("log")),
    ]));
    let inproc = Command::new(bin_dir().join("nav-client"))
        .args([
            s(&sc),
            "--in-process",
            "--report-dir",
            s(&dir.join("in-process")),
        ])
        .output()
        .expect("nav-client");
    assert!(
        inproc.status.success(),
        "{}",
        String::from_utf8_lossy(&inproc.stderr)
    );
    let (a, b) = (report(&dir.join("log")), report(&dir.join("in-process")));
    assert_eq!(a["status"]["ok"], true, "{}", a["status"]);
    assert_eq!(a["imu"]["samples"], b["imu"]["samples"]);
    assert_eq!(
        a["segments"][1]["dv_enu_mps"],
        b["segments"][1]["dv_enu_mps"]
    );
}
