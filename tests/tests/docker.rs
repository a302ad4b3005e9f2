//! The whole loop in real containers with docker compose, on the no-pull path (the
//! host-built binaries staged into a `FROM scratch` image by docker/stage-rootfs.sh).
//! They need a Docker engine and docker-compose (or `docker compose`), so they are
//! `#[ignore]`d in the plain test run and `.ci/run` runs them with `--ignored`. Every
//! wait is bounded.

use sinsbench_tests::{bin_dir, report, root, temp_dir, wait_bounded, write_scenario};
use std::f64::consts::TAU;
use std::path::{Path, PathBuf};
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
    // One folder per scenario and run: <scenario stem>/<run id>.
    let run_dir = reports.join("fig2_roll_north").join("default");
    let r = report(&run_dir);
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
        &std::fs::metadata(run_dir.join("report.json")).unwrap(),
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
    let r = report(&reports.join("stop").join("default"));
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

/// The secure topology's material from its documented recipe alone
/// (`docker/bench secure-config DIR intruder`, docs/deployment.md): a CA, the router's
/// certificate, a random password per process, the router's ACL, and credentials
/// without rights for the intruder. Returns the uid:gid the containers must run as to
/// read it (the files are private to their owner).
fn secure_material(dir: &Path) -> String {
    let _ = std::fs::remove_dir_all(dir);
    let _ = std::fs::remove_dir_all(format!("{}-ca-key", dir.display()));
    run_ok(
        Command::new(root().join("docker/bench"))
            .arg("secure-config")
            .arg(dir)
            .arg("intruder"),
        "docker/bench secure-config",
    );
    let meta = std::fs::metadata(dir.join("router.key")).unwrap();
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    // The private key is private to the containers' user, as openssl made it.
    assert_eq!(
        meta.permissions().mode() & 0o077,
        0,
        "router.key readable by others"
    );
    // The default link is QUIC (TLS 1.3 through quinn): Zenoh 1.10's TLS-over-TCP link
    // is unsound under load (docs/deployment.md, "Known defect of the TLS link").
    let router = std::fs::read_to_string(dir.join("router.json5")).unwrap();
    assert!(
        router.contains("\"quic/0.0.0.0:7447\""),
        "the secure router does not listen on QUIC:\n{router}"
    );
    // `--link tls` writes the same material for TLS over TCP, and a link it does not
    // know is refused, naming the two it takes.
    let tls = temp_dir("docker-secure-tls").join("config");
    let _ = std::fs::remove_dir_all(&tls);
    let _ = std::fs::remove_dir_all(format!("{}-ca-key", tls.display()));
    run_ok(
        Command::new(root().join("docker/bench"))
            .args(["secure-config", "--link", "tls"])
            .arg(&tls),
        "docker/bench secure-config --link tls",
    );
    let tls_router = std::fs::read_to_string(tls.join("router.json5")).unwrap();
    assert!(tls_router.contains("\"tls/0.0.0.0:7447\""), "{tls_router}");
    let nav = std::fs::read_to_string(tls.join("nav-client.json5")).unwrap();
    assert!(nav.contains("\"tls/router:7447\""), "{nav}");
    let out = Command::new(root().join("docker/bench"))
        .args(["secure-config", "--link", "udp"])
        .arg(temp_dir("docker-secure-udp"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("it must be quic"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    format!("{}:{}", meta.uid(), meta.gid())
}

#[test]
#[ignore = "needs a Docker engine; .ci/run runs it with --ignored"]
fn tls_and_acl_keep_a_forged_imu_publisher_out() {
    // The secure topology (compose.yaml + compose.secure.yaml): a router on QUIC (TLS
    // 1.3), user/password per process, ACL. An intruder in its own container, with valid credentials and
    // network access but no rights, puts forged IMU batches on the run's IMU key for
    // the whole run. The router must drop them: nav-client sees no foreign message, and
    // its report is the undisturbed one — the same numbers, to the last digit, as the
    // scenario navigated in-process on the host (the networked loop reproduces the
    // in-process run exactly, ARCHITECTURE.md "Data flow over Zenoh"). Without the ACL
    // the same forged batch is counted as malformed (e2e.rs, foreign messages).
    image();
    let name = "sinsbench-secure";
    let _down = Down(name);
    let config = temp_dir("docker-secure-material").join("config");
    let user = secure_material(&config);
    let scenarios = shared_dir("docker-secure-scenarios");
    let reports = shared_dir("docker-secure");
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
    let forged_dir = shared_dir("docker-secure-forged");
    std::fs::write(
        forged_dir.join("forged.bin"),
        prost::Message::encode_to_vec(&forged),
    )
    .unwrap();
    let secure = || {
        let mut c = project(name, &scenarios, "secure.toml", &reports);
        c.args(["-f", "compose.yaml", "-f", "compose.secure.yaml"])
            .env("SECURE_CONFIG", &config)
            .env("SINSBENCH_USER", &user)
            // Each process's link events (opened, closed, why): a failure here must
            // show which link went and why.
            .env(
                "RUST_LOG",
                "warn,zenoh_transport::unicast::manager=debug,zenoh_transport::unicast::universal=debug",
            );
        c
    };
    run_ok(secure().args(["up", "-d", "router"]), "compose up router");
    let mut intruder = Command::new("docker")
        .args(["run", "--rm", "--network", &format!("{name}_default")])
        .args(["--user", &user, "--read-only", "-v"])
        .arg(format!("{}:/config:ro", config.display()))
        .arg("-v")
        .arg(format!("{}:/forged:ro", forged_dir.display()))
        .args([
            "sinsbench:ci",
            "zenoh-put",
            "--zenoh-config=/config/intruder.json5",
        ])
        .args([
            "--key=sinsbench/default/imu/batch",
            "--file=/forged/forged.bin",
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
    let run_dir = reports.join("secure").join("default");
    assert!(
        run_dir.join("report.json").exists(),
        "nav-client wrote no report (compose: {status}); its output is above"
    );
    let r = report(&run_dir);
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

/// The `sh` blocks of README.md's "In containers" section, verbatim, in order.
fn readme_container_blocks() -> Vec<String> {
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let start = readme
        .find("## In containers")
        .expect("README.md has an \"In containers\" section");
    let section = &readme[start..];
    let section = &section[..section[3..].find("\n## ").map_or(section.len(), |i| i + 3)];
    let mut blocks = Vec::new();
    let mut rest = section;
    while let Some(i) = rest.find("```sh\n") {
        let body = &rest[i + 6..];
        let end = body.find("```").expect("a closed code block");
        blocks.push(body[..end].to_string());
        rest = &body[end + 3..];
    }
    blocks
}

/// A fresh copy of the checkout (its tracked and unignored files, as a clone of this
/// work would hold): no `reports`, no `target`, no `secure`.
fn fresh_copy(name: &str) -> std::path::PathBuf {
    let dir = temp_dir(name).join("checkout");
    let out = Command::new("git")
        .current_dir(root())
        .args([
            "ls-files",
            "-z",
            "--cached",
            "--others",
            "--exclude-standard",
        ])
        .output()
        .expect("git ls-files");
    assert!(out.status.success(), "git ls-files failed");
    for f in out.stdout.split(|b| *b == 0).filter(|f| !f.is_empty()) {
        let rel = Path::new(std::str::from_utf8(f).unwrap());
        let src = root().join(rel);
        if !src.is_file() {
            continue; // deleted in the work tree
        }
        let dst = dir.join(rel);
        std::fs::create_dir_all(dst.parent().unwrap()).unwrap();
        std::fs::copy(&src, &dst).unwrap();
    }
    dir
}

/// The compose commands this machine has: `docker-compose` (v1) and/or `docker compose` (v2).
fn compose_flavours() -> Vec<&'static str> {
    let works = |cmd: &str| {
        let mut parts = cmd.split(' ');
        Command::new(parts.next().unwrap())
            .args(parts)
            .arg("version")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success())
    };
    ["docker-compose", "docker compose"]
        .into_iter()
        .filter(|c| works(c))
        .collect()
}

/// The report folders `reports/<stem>/<run id>/` of a finished README block, by stem.
fn reports_by_scenario(checkout: &Path) -> std::collections::BTreeMap<String, Vec<PathBuf>> {
    let mut out = std::collections::BTreeMap::new();
    let Ok(stems) = std::fs::read_dir(checkout.join("reports")) else {
        return out;
    };
    for stem in stems.flatten() {
        let runs: Vec<PathBuf> = std::fs::read_dir(stem.path())
            .unwrap()
            .flatten()
            .map(|r| r.path())
            .filter(|r| r.join("report.json").is_file())
            .collect();
        out.insert(stem.file_name().to_string_lossy().into_owned(), runs);
    }
    out
}

/// Removes the bench's and the Python example's images of `tag` (absent ones too).
fn remove_images(tag: &str) {
    let _ = Command::new("docker")
        .args(["rmi", "-f", &format!("sinsbench:{tag}")])
        .arg(format!("sinsbench-python:{tag}"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status();
}

#[test]
#[ignore = "needs a Docker engine; .ci/run runs it with --ignored"]
fn the_readme_container_commands_work_verbatim_on_a_fresh_checkout() {
    // README.md "In containers", each block run verbatim by bash in a fresh copy of the
    // checkout that has no ./reports (and no image of its tag: the commands build it,
    // without any pull), once per compose command installed here (v1 and/or v2). Every
    // scenario a block names must leave a readable report in its own folder with the
    // verdict ok; the secure block runs from its recipe alone; the foreign block leaves
    // nav-eval's report of both navigators beside nav-client's. The binaries come from
    // this test build (SINSBENCH_BIN_DIR) rather than a second compilation; the Python
    // image from SINSBENCH_PYTHON where CI sets it.
    let blocks = readme_container_blocks();
    assert!(
        blocks.len() >= 3,
        "the plain, the secure and the foreign recipe"
    );
    let flavours = compose_flavours();
    assert!(!flavours.is_empty(), "no compose command on this machine");
    for flavour in flavours {
        let tag = format!("ci-readme-{}", flavour.replace(' ', "-"));
        remove_images(&tag);
        let checkout = fresh_copy(&format!("docker-readme-{}", flavour.replace(' ', "-")));
        assert!(!checkout.join("reports").exists());
        // What a native run before it leaves (the README's first command, as the host
        // user, root in CI): each scenario's folder under ./reports, owned by that user
        // and not writable by the containers' uid 10001. docker/bench must run anyway.
        for block in &blocks {
            for w in block.split_whitespace() {
                if let Some(stem) = w
                    .strip_prefix("scenarios/")
                    .and_then(|f| f.strip_suffix(".toml"))
                {
                    let dir = checkout.join("reports").join(stem);
                    std::fs::create_dir_all(&dir).unwrap();
                    use std::os::unix::fs::PermissionsExt;
                    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o755)).unwrap();
                }
            }
        }
        for (i, block) in blocks.iter().enumerate() {
            let before = reports_by_scenario(&checkout);
            let mut sh = Command::new("bash");
            sh.current_dir(&checkout)
                .args(["-euo", "pipefail", "-c", block])
                .env("SINSBENCH_BIN_DIR", bin_dir())
                .env("SINSBENCH_TAG", &tag)
                .env("SINSBENCH_COMPOSE", flavour)
                .env_remove("REPORTS")
                .env_remove("RUN_ID");
            let mut child = sh.spawn().expect("bash");
            let status = wait_bounded(&mut child, Duration::from_secs(600));
            assert!(
                status.success(),
                "{flavour}: README block {i} failed:\n{block}"
            );
            let after = reports_by_scenario(&checkout);
            let named: Vec<&str> = block
                .split_whitespace()
                .filter(|w| w.starts_with("scenarios/") && w.ends_with(".toml"))
                .collect();
            for scenario in named {
                let stem = Path::new(scenario).file_stem().unwrap().to_string_lossy();
                let old = before.get(stem.as_ref()).map_or(0, Vec::len);
                let runs = after.get(stem.as_ref()).cloned().unwrap_or_default();
                assert_eq!(
                    runs.len(),
                    old + 1,
                    "{flavour}: block {i}: {scenario} must add one report folder: {runs:?}"
                );
                let newest = runs
                    .iter()
                    .max_by_key(|r| std::fs::metadata(r).unwrap().modified().unwrap())
                    .unwrap();
                // Readable by the user who ran the commands (this test), verdict ok.
                let r = report(newest);
                assert_eq!(
                    r["status"]["ok"], true,
                    "{flavour}: {scenario}: {}",
                    r["status"]
                );
                assert_eq!(r["imu"]["lost"], 0);
                if block.contains("docker/bench foreign") {
                    // Both navigators scored by nav-eval, every solution of each.
                    for alg in ["py-sins", "sinsbench"] {
                        let e = report(&newest.join("nav-eval").join(alg));
                        assert_eq!(e["status"]["ok"], true, "{flavour}: {alg}: {}", e["status"]);
                        assert_eq!(e["solution"]["skipped"], 0, "{alg}: {}", e["solution"]);
                        assert_eq!(e["solution"]["scored"], r["imu"]["samples"], "{alg}");
                    }
                }
            }
        }
        remove_images(&tag);
    }
}
