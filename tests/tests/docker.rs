//! The whole loop in real containers with docker compose, on the no-pull path (the
//! host-built binaries staged into a `FROM scratch` image by docker/stage-rootfs.sh).
//! They need a Docker engine and docker-compose (or `docker compose`), so they are
//! `#[ignore]`d in the plain test run and `.ci/run` runs them with `--ignored`. Every
//! wait is bounded.

use sinsbench_tests::{bin_dir, report, root, temp_dir, wait_bounded, write_scenario};
use std::f64::consts::TAU;
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// The compose command of this machine: `docker-compose` (v1) or `docker compose`.
fn compose() -> Command {
    static V1: OnceLock<bool> = OnceLock::new();
    let v1 = *V1.get_or_init(|| {
        Command::new("docker-compose")
            .arg("version")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success())
    });
    let mut c = if v1 {
        Command::new("docker-compose")
    } else {
        let mut c = Command::new("docker");
        c.arg("compose");
        c
    };
    c.current_dir(root())
        .env("SINSBENCH_DOCKERFILE", "docker/Dockerfile.local")
        .env("SINSBENCH_TAG", "ci");
    c
}

/// Stages the root filesystem from the freshly built binaries and builds the image,
/// once per test process, without any pull.
fn image() {
    static BUILT: OnceLock<()> = OnceLock::new();
    BUILT.get_or_init(|| {
        let ok = Command::new(root().join("docker/stage-rootfs.sh"))
            .arg(bin_dir())
            .status()
            .expect("stage-rootfs.sh")
            .success();
        assert!(ok, "staging the image's root filesystem failed");
        let ok = compose()
            .args(["-p", "sinsbench-build", "build", "nav-client"])
            .status()
            .expect("compose build")
            .success();
        assert!(ok, "docker compose build failed");
    });
}

/// A folder the container user (uid 10001) can write to.
fn shared_dir(name: &str) -> std::path::PathBuf {
    let d = temp_dir(name);
    let ok = Command::new("chmod")
        .args(["0777"])
        .arg(&d)
        .status()
        .unwrap()
        .success();
    assert!(ok);
    d
}

/// `compose -p project` with the scenario and report folders set.
fn project(name: &str, scenarios: &Path, scenario: &str, reports: &Path) -> Command {
    let mut c = compose();
    c.args(["-p", name])
        .env("SCENARIOS", scenarios)
        .env("SCENARIO", scenario)
        .env("REPORTS", reports);
    c
}

/// Removes the project's containers and network, whatever happened.
struct Down(&'static str);

impl Drop for Down {
    fn drop(&mut self) {
        let _ = compose()
            .args(["-p", self.0, "down", "-t", "2"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status();
    }
}

/// Normal gravity at the scenarios' site (55.75 N, 150 m), from the same formula the
/// bench uses (PHYSICS.md "Frames": Somigliana with height term).
fn g_site() -> f64 {
    sins_core::earth::normal_gravity_mps2(55.75f64.to_radians(), 150.0)
}

#[test]
#[ignore = "needs a Docker engine; .ci/run runs it with --ignored"]
fn default_scenario_through_compose_without_any_pull() {
    // `compose up --exit-code-from nav-client` on the default scenario (the paper's
    // Fig. 2): exit 0, and the report on the host shows the 2π-roll East step
    // 2 pi g tau_a (PHYSICS.md "2π roll", paper eqs. 12-17) within 0.1% (the closed
    // form neglects Schuler/Coriolis terms, ~5e-5 here), with nothing lost.
    image();
    let _down = Down("sinsbench-e2e");
    let reports = shared_dir("docker-default");
    let t0 = Instant::now();
    let mut up = project(
        "sinsbench-e2e",
        &root().join("scenarios"),
        "fig2_roll_north.toml",
        &reports,
    )
    .args(["up", "--exit-code-from", "nav-client"])
    .spawn()
    .expect("compose up");
    let status = wait_bounded(&mut up, Duration::from_secs(180));
    eprintln!("compose run: {:.1} s", t0.elapsed().as_secs_f64());
    let r = report(&reports);
    assert!(status.success(), "{}", r["status"]);
    assert_eq!(r["imu"]["lost"], 0);
    assert_eq!(r["imu"]["samples"], 44_000);
    assert_eq!(r["stream"]["truth_lost"], 0);
    let roll = r["segments"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["kind"] == "roll")
        .unwrap()
        .clone();
    let dv_e = roll["dv_enu_mps"][0].as_f64().unwrap();
    let step = TAU * g_site() * 1e-3;
    assert!((dv_e / step - 1.0).abs() < 1e-3, "{dv_e} vs {step}");
    // The containers ran as the non-root user: the report belongs to uid 10001.
    let owner = std::os::unix::fs::MetadataExt::uid(
        &std::fs::metadata(reports.join("report.json")).unwrap(),
    );
    assert_eq!(owner, 10001);
}

#[test]
#[ignore = "needs a Docker engine; .ci/run runs it with --ignored"]
fn stopping_the_imu_container_fails_the_run_and_nothing_hangs() {
    // A realtime run of ~10 s; after ~3 s the imu-emu container is stopped (SIGTERM, as
    // `docker stop` does). nav-client must report the cut stream (samples lost, not ok)
    // and `compose up --exit-code-from nav-client` must exit non-zero, within bounds.
    image();
    let _down = Down("sinsbench-stop");
    let scenarios = shared_dir("docker-stop-scenarios");
    let reports = shared_dir("docker-stop");
    let text = std::fs::read_to_string(root().join("scenarios/fig2_roll_north.toml"))
        .unwrap()
        .replace("duration_s = 20.0", "duration_s = 2.0")
        .replace("duration_s = 10.0", "duration_s = 2.0")
        .replace("rate_deg_s = 30.0", "rate_deg_s = 90.0")
        .replace("accel_deg_s2 = 30.0", "accel_deg_s2 = 90.0")
        + "\n[run]\npacing = \"realtime\"\n";
    write_scenario(&scenarios, "stop.toml", &text);
    let mut up = project("sinsbench-stop", &scenarios, "stop.toml", &reports)
        .args(["up", "--exit-code-from", "nav-client"])
        .spawn()
        .expect("compose up");
    // Until the run is under way: the nav client's liveliness is not visible from
    // here, so wait for its first progress in the logs' place, the IMU container.
    std::thread::sleep(Duration::from_secs(4));
    let ok = compose()
        .args(["-p", "sinsbench-stop", "stop", "-t", "5", "imu-emu"])
        .status()
        .unwrap()
        .success();
    assert!(ok, "compose stop imu-emu failed");
    let status = wait_bounded(&mut up, Duration::from_secs(60));
    assert!(!status.success(), "the compose run must fail");
    let r = report(&reports);
    assert_eq!(r["status"]["ok"], false, "{}", r["status"]);
    assert!(
        r["imu"]["lost"].as_u64().unwrap() > 1000,
        "lost {} ({})",
        r["imu"]["lost"],
        r["status"]
    );
    let reason = r["status"]["reason"].as_str().unwrap();
    assert!(reason.contains("imu-emu"), "{reason}");
}
