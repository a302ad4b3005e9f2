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
            .args(["-p", self.0, "down", "--remove-orphans", "-t", "2"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status();
    }
}

/// The default scenario (one 2π roll about North, tau_a = 1 ms) shortened to ~8 s of
/// realtime pacing (2 s holds, the roll at 90 deg/s): long enough to act during the
/// run, short enough for CI.
fn short_realtime_roll() -> String {
    std::fs::read_to_string(root().join("scenarios/fig2_roll_north.toml"))
        .unwrap()
        .replace("duration_s = 20.0", "duration_s = 2.0")
        .replace("duration_s = 10.0", "duration_s = 2.0")
        .replace("rate_deg_s = 30.0", "rate_deg_s = 90.0")
        .replace("accel_deg_s2 = 30.0", "accel_deg_s2 = 90.0")
        + "\n[run]\npacing = \"realtime\"\n"
}

/// Normal gravity at the scenarios' site (55.75 N, 150 m), from the same formula the
/// bench uses (docs/physics.md#earth-model: Somigliana with height term).
fn g_site() -> f64 {
    sins_core::earth::normal_gravity_mps2(55.75f64.to_radians(), 150.0)
}

#[test]
#[ignore = "needs a Docker engine; .ci/run runs it with --ignored"]
fn default_scenario_through_compose_without_any_pull() {
    // `compose up --exit-code-from nav-client` on the default scenario (the paper's
    // Fig. 2): exit 0, and the report on the host shows the 2π-roll East step
    // 2 pi g tau_a (docs/physics.md#roll-step, paper eqs. 12-17) within 0.1% (the closed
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
    assert!(
        status.success(),
        "{} (stream: {})",
        r["status"],
        r["stream"]
    );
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
    let text = short_realtime_roll();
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

/// Runs `cmd`, failing the test with its output when it fails.
fn run_ok(cmd: &mut Command, what: &str) {
    let out = cmd.output().unwrap_or_else(|e| panic!("{what}: {e}"));
    assert!(
        out.status.success(),
        "{what}: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A test CA and a certificate for the host name `router`, made here (never committed).
fn make_certificates(dir: &Path) {
    let openssl = |args: &[&str]| {
        run_ok(
            Command::new("openssl").current_dir(dir).args(args),
            "openssl",
        );
    };
    openssl(&[
        "req",
        "-x509",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-days",
        "2",
        "-keyout",
        "ca.key",
        "-out",
        "ca.pem",
        "-subj",
        "/CN=sinsbench-test-ca",
    ]);
    openssl(&[
        "req",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-keyout",
        "router.key",
        "-out",
        "router.csr",
        "-subj",
        "/CN=router",
    ]);
    std::fs::write(dir.join("san.ext"), "subjectAltName=DNS:router\n").unwrap();
    openssl(&[
        "x509",
        "-req",
        "-in",
        "router.csr",
        "-CA",
        "ca.pem",
        "-CAkey",
        "ca.key",
        "-CAcreateserial",
        "-days",
        "2",
        "-out",
        "router.pem",
        "-extfile",
        "san.ext",
    ]);
}

/// Zenoh configs for the secure topology: a TLS router with a password dictionary and
/// an access-control list under which only imu-emu may put IMU samples and only
/// table-sim the plan and the truth; every process a client of it.
fn write_secure_configs(dir: &Path, users: &[(&str, &str)]) {
    let dict: String = users.iter().map(|(u, p)| format!("{u}:{p}\n")).collect();
    std::fs::write(dir.join("users.txt"), dict).unwrap();
    let others = |who: &str| -> String {
        let names: Vec<String> = users
            .iter()
            .filter(|(u, _)| *u != who)
            .map(|(u, _)| format!("{u:?}"))
            .collect();
        names.join(", ")
    };
    let router = format!(
        r#"{{
  mode: "router",
  listen: {{ endpoints: ["tls/0.0.0.0:7447"] }},
  scouting: {{ multicast: {{ enabled: false }}, gossip: {{ enabled: false }} }},
  transport: {{
    link: {{ tls: {{ listen_certificate: "/config/router.pem", listen_private_key: "/config/router.key" }} }},
    auth: {{ usrpwd: {{ user: "router", password: "router-pw", dictionary_file: "/config/users.txt" }} }},
  }},
  access_control: {{
    enabled: true,
    default_permission: "allow",
    rules: [
      {{ id: "imu-samples", permission: "deny", flows: ["ingress"], messages: ["put", "delete"],
         key_exprs: ["**/imu/batch", "**/eor/imu-emu"] }},
      {{ id: "table-truth", permission: "deny", flows: ["ingress"], messages: ["put", "delete"],
         key_exprs: ["**/table/truth", "**/table/plan", "**/eor/table-sim"] }},
    ],
    subjects: [
      {{ id: "all but imu-emu", usernames: [{not_imu}] }},
      {{ id: "all but table-sim", usernames: [{not_table}] }},
    ],
    policies: [
      {{ rules: ["imu-samples"], subjects: ["all but imu-emu"] }},
      {{ rules: ["table-truth"], subjects: ["all but table-sim"] }},
    ],
  }},
}}"#,
        not_imu = others("imu-emu"),
        not_table = others("table-sim"),
    );
    std::fs::write(dir.join("router.json5"), router).unwrap();
    for (user, pw) in users {
        let client = format!(
            r#"{{
  mode: "client",
  connect: {{ endpoints: ["tls/router:7447"] }},
  scouting: {{ multicast: {{ enabled: false }}, gossip: {{ enabled: false }} }},
  transport: {{
    link: {{ tls: {{ root_ca_certificate: "/config/ca.pem" }} }},
    auth: {{ usrpwd: {{ user: {user:?}, password: {pw:?} }} }},
  }},
}}"#
        );
        std::fs::write(dir.join(format!("{user}.json5")), client).unwrap();
    }
    // Readable by the containers' user (test material only).
    run_ok(Command::new("chmod").args(["-R", "a+rX"]).arg(dir), "chmod");
}

#[test]
#[ignore = "needs a Docker engine; .ci/run runs it with --ignored"]
fn tls_and_acl_keep_a_forged_imu_publisher_out() {
    // The secure topology (compose.yaml + compose.secure.yaml): TLS router, user/password
    // per process, ACL. An intruder in its own container, with valid credentials and
    // network access but no rights, puts forged IMU batches on the run's IMU key for
    // the whole run. The router must drop them: nav-client sees no foreign message, and
    // its report is the undisturbed one — the same numbers, to the last digit, as the
    // scenario navigated in-process on the host (the networked loop reproduces the
    // in-process run exactly, ARCHITECTURE.md "Data flow over Zenoh"). Without the ACL
    // the same forged batch is counted as malformed (e2e.rs, foreign messages).
    image();
    let name = "sinsbench-secure";
    let _down = Down(name);
    let config = shared_dir("docker-secure-config");
    let scenarios = shared_dir("docker-secure-scenarios");
    let reports = shared_dir("docker-secure");
    make_certificates(&config);
    write_secure_configs(
        &config,
        &[
            ("table-sim", "t-pw-1"),
            ("imu-emu", "i-pw-2"),
            ("nav-client", "n-pw-3"),
            ("intruder", "x-pw-4"),
        ],
    );
    // So that the intruder is at work during the whole run.
    let text = short_realtime_roll();
    let sc = write_scenario(&scenarios, "secure.toml", &text);
    let forged = sinsbench_proto::v1::ImuBatch {
        seq: 5,
        first_index: 501,
        count: 1,
        sample_rate_hz: 1000,
        form: 1,
        accel_delay_ns: vec![0; 3],
        gyro_delay_ns: vec![0; 3],
        dtheta_body_rad: vec![0.1, 0.2, 0.3],
        dv_body_mps: vec![1.0; 3],
        ..Default::default()
    };
    std::fs::write(
        config.join("forged.bin"),
        prost::Message::encode_to_vec(&forged),
    )
    .unwrap();
    let secure = || {
        let mut c = project(name, &scenarios, "secure.toml", &reports);
        c.args(["-f", "compose.yaml", "-f", "compose.secure.yaml"])
            .env("SECURE_CONFIG", &config);
        c
    };
    run_ok(secure().args(["up", "-d", "router"]), "compose up router");
    let mut intruder = Command::new("docker")
        .args(["run", "--rm", "--network", &format!("{name}_default")])
        .args(["--user", "10001:10001", "--read-only", "-v"])
        .arg(format!("{}:/config:ro", config.display()))
        .args([
            "sinsbench:ci",
            "zenoh-put",
            "--zenoh-config=/config/intruder.json5",
        ])
        .args([
            "--key=sinsbench/default/imu/batch",
            "--file=/config/forged.bin",
        ])
        .args(["--count=1000", "--interval-ms=15"])
        .spawn()
        .expect("docker run intruder");
    let mut up = secure()
        .args(["up", "--exit-code-from", "nav-client"])
        .spawn()
        .expect("compose up");
    let status = wait_bounded(&mut up, Duration::from_secs(120));
    let intruded = wait_bounded(&mut intruder, Duration::from_secs(60));
    let r = report(&reports);
    assert!(
        status.success(),
        "{} (stream: {})",
        r["status"],
        r["stream"]
    );
    assert!(
        intruded.success(),
        "the intruder could not even connect: the test proves nothing"
    );
    assert_eq!(
        r["stream"]["malformed_messages"], 0,
        "forged batches got through"
    );
    assert_eq!(r["stream"]["out_of_order_batches"], 0);
    assert_eq!(r["imu"]["lost"], 0);
    // The undisturbed result, from the same scenario in-process on the host.
    let local = temp_dir("docker-secure-local");
    run_ok(
        Command::new(bin_dir().join("nav-client"))
            .arg(&sc)
            .args(["--in-process", "--report-dir"])
            .arg(&local),
        "nav-client --in-process",
    );
    let l = report(&local);
    assert_eq!(r["final"], l["final"]);
    for (a, b) in r["segments"]
        .as_array()
        .unwrap()
        .iter()
        .zip(l["segments"].as_array().unwrap())
    {
        assert_eq!(a["dv_enu_mps"], b["dv_enu_mps"]);
    }
    let dv_e = r["segments"][1]["dv_enu_mps"][0].as_f64().unwrap();
    let step = TAU * g_site() * 1e-3;
    // docs/physics.md#roll-step: 2 pi g tau_a within 0.1%, as in the other runs.
    assert!((dv_e / step - 1.0).abs() < 1e-3, "{dv_e} vs {step}");
}
