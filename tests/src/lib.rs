//! Helpers shared by the integration tests in `tests/`.

use sinsbench_motion::{BenchConfig, Plan};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// A bench at 55.75 N, 37.62 E, 150 m with one axis horizontal North (no limits: an ideal
/// table), the IMU body aligned with ENU at zero angle, and the given plan segments
/// (TOML `[[plan.segment]]` entries).
pub fn north_axis_plan(segments: &str) -> Plan {
    plan_from(&format!(
        r#"
        [site]
        latitude_deg = 55.75
        longitude_deg = 37.62
        height_m = 150.0
        [table]
        [[table.axis]]
        direction_enu = [0.0, 1.0, 0.0]
        {segments}
        "#
    ))
}

/// Parses and validates a `[site]`/`[table]`/`[plan]` TOML text; panics with the error.
pub fn plan_from(toml: &str) -> Plan {
    BenchConfig::from_toml(toml)
        .and_then(|c| c.to_plan())
        .unwrap_or_else(|e| panic!("{e}"))
}

/// Like [`plan_from`] but returns the error text.
pub fn plan_error(toml: &str) -> String {
    match BenchConfig::from_toml(toml).and_then(|c| c.to_plan()) {
        Ok(_) => panic!("plan was accepted but should be rejected:\n{toml}"),
        Err(e) => e.to_string(),
    }
}

/// Every binary the integration tests run (the bench binaries `loop-bench`, `mem-bench`
/// and `hil-bench` are no test's: they build on first use).
pub const TESTED_BINARIES: [&str; 14] = [
    "table-sim",
    "imu-emu",
    "nav-client",
    "nav-eval",
    "table-ctl",
    "sinsbench",
    "sinsbench-record",
    "sinsbench-replay",
    "sinsbench-live",
    "nav-log",
    "sinsbench-experiments",
    "example-subscriber",
    "zenoh-router",
    "zenoh-put",
];

/// The directory of the workspace's binaries for the profile these tests were built
/// with (`target/<profile>`). `cargo test` does not rebuild other packages' binaries,
/// so the first call builds [`TESTED_BINARIES`] (a no-op when they are up to date):
/// the processes under test are always the current code.
pub fn bin_dir() -> std::path::PathBuf {
    static BUILT: std::sync::OnceLock<std::path::PathBuf> = std::sync::OnceLock::new();
    BUILT
        .get_or_init(|| {
            // Tests run from target/<profile>/deps/<test binary>.
            let exe = std::env::current_exe().expect("test executable");
            let dir = exe
                .parent()
                .and_then(|d| d.parent())
                .expect("target dir")
                .to_path_buf();
            let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
            sinsbench::build_binaries(&cargo, dir.ends_with("release"), &TESTED_BINARIES)
                .expect("building the service binaries");
            dir
        })
        .clone()
}

/// The workspace root.
pub fn root() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A fresh temporary directory under the target directory (cleaned at the start).
pub fn temp_dir(name: &str) -> std::path::PathBuf {
    let d = bin_dir().join("test-tmp").join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// A free TCP port on 127.0.0.1, outside the ephemeral range (see
/// [`sinsbench_bus::ports`]: a port freed by bind-and-close can be taken by any outgoing
/// connection before the service listens on it).
pub fn free_port() -> u16 {
    sinsbench_bus::ports::free_local_port().expect("free port")
}

/// The report (`report.json`) a navigation client wrote into `dir`.
pub fn report(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("report.json")).expect("report.json");
    serde_json::from_str(&text).expect("report JSON")
}

/// Writes a scenario file `name` into `dir`.
pub fn write_scenario(dir: &Path, name: &str, body: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, body).unwrap();
    p
}

/// Child processes, killed when dropped (a failing test leaves nothing running).
pub struct Procs {
    pub children: Vec<(String, Child)>,
}

impl Procs {
    /// The child named `name`.
    pub fn get(&mut self, name: &str) -> &mut Child {
        &mut self
            .children
            .iter_mut()
            .find(|(n, _)| n == name)
            .unwrap_or_else(|| panic!("no process {name}"))
            .1
    }
}

impl Drop for Procs {
    fn drop(&mut self) {
        for (_, c) in &mut self.children {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Starts nav-client, imu-emu and table-sim on a mesh of fresh ports (each listens on
/// its own and connects to the other two); returns them and the ports, in that order.
pub fn start_services(scenario: &Path, report_dir: &Path, run_id: &str) -> (Procs, [u16; 3]) {
    let ports = [free_port(), free_port(), free_port()];
    (
        start_services_on(scenario, report_dir, run_id, ports, &[]),
        ports,
    )
}

/// Like [`start_services`] on the given `ports`, each process also connecting to the
/// `extra` ports (other processes of one shared Zenoh network).
pub fn start_services_on(
    scenario: &Path,
    report_dir: &Path,
    run_id: &str,
    ports: [u16; 3],
    extra: &[u16],
) -> Procs {
    let children = (0..3)
        .map(|i| spawn_service(i, scenario, report_dir, run_id, ports, extra))
        .collect();
    Procs { children }
}

/// The names of the three services, in the order of their ports.
pub const SERVICES: [&str; 3] = ["nav-client", "imu-emu", "table-sim"];

/// Starts service `i` of [`SERVICES`] listening on `ports[i]` and connecting to the
/// other ports and to `extra`, with the extra flags `args`.
pub fn spawn_service_with(
    i: usize,
    scenario: &Path,
    report_dir: &Path,
    run_id: &str,
    ports: [u16; 3],
    extra: &[u16],
    args: &[String],
) -> (String, Child) {
    let name = SERVICES[i];
    let mut cmd = Command::new(bin_dir().join(name));
    cmd.arg(scenario)
        .args(args)
        .args(["--run-id", run_id, "--listen"])
        .arg(format!("tcp/127.0.0.1:{}", ports[i]));
    for (j, p) in ports.iter().chain(extra).enumerate() {
        if j != i {
            cmd.arg("--connect").arg(format!("tcp/127.0.0.1:{p}"));
        }
    }
    if name == "nav-client" {
        cmd.arg("--report-dir").arg(report_dir);
    }
    cmd.stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    (name.to_string(), cmd.spawn().expect("spawn"))
}

/// [`spawn_service_with`] without extra flags.
pub fn spawn_service(
    i: usize,
    scenario: &Path,
    report_dir: &Path,
    run_id: &str,
    ports: [u16; 3],
    extra: &[u16],
) -> (String, Child) {
    spawn_service_with(i, scenario, report_dir, run_id, ports, extra, &[])
}

/// [`start_services`], each service given the extra flags `args`.
pub fn start_services_with(
    scenario: &Path,
    report_dir: &Path,
    run_id: &str,
    args: &[String],
) -> (Procs, [u16; 3]) {
    let ports = [free_port(), free_port(), free_port()];
    let children = (0..3)
        .map(|i| spawn_service_with(i, scenario, report_dir, run_id, ports, &[], args))
        .collect();
    (Procs { children }, ports)
}

/// Waits for `c` to exit, failing the test after `limit`.
pub fn wait_bounded(c: &mut Child, limit: Duration) -> std::process::ExitStatus {
    let t0 = Instant::now();
    loop {
        if let Some(s) = c.try_wait().unwrap() {
            return s;
        }
        assert!(
            t0.elapsed() < limit,
            "process did not exit within {limit:?}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Starts `procs` (name, command without bus flags) on a full localhost mesh of fresh
/// ports: each listens on its own port and connects to every other one (and to
/// `extra`). Each one's stderr and stdout go to `<log_dir>/<name>.log`.
pub fn start_mesh(procs: Vec<(String, Command)>, extra: &[u16], log_dir: &Path) -> Procs {
    let ports: Vec<u16> = procs.iter().map(|_| free_port()).collect();
    let mut children = vec![];
    for (i, (name, mut cmd)) in procs.into_iter().enumerate() {
        cmd.arg("--listen")
            .arg(format!("tcp/127.0.0.1:{}", ports[i]));
        for (j, p) in ports.iter().chain(extra).enumerate() {
            if j != i {
                cmd.arg("--connect").arg(format!("tcp/127.0.0.1:{p}"));
            }
        }
        let log = std::fs::File::create(log_dir.join(format!("{name}.log"))).expect("log file");
        cmd.stdin(Stdio::null())
            .stdout(log.try_clone().expect("log file"))
            .stderr(log);
        children.push((name, cmd.spawn().expect("spawn")));
    }
    Procs { children }
}

/// The logs [`start_mesh`] wrote into `dir`, for a failure message.
pub fn mesh_logs(dir: &Path) -> String {
    let mut out = String::new();
    if let Ok(entries) = std::fs::read_dir(dir) {
        let mut paths: Vec<_> = entries.flatten().map(|e| e.path()).collect();
        paths.sort();
        for p in paths
            .into_iter()
            .filter(|p| p.extension().is_some_and(|x| x == "log"))
        {
            let text = std::fs::read_to_string(&p).unwrap_or_default();
            let lines: Vec<&str> = text.lines().collect();
            let tail = &lines[lines.len().saturating_sub(15)..];
            out.push_str(&format!("== {}\n{}\n", p.display(), tail.join("\n")));
        }
    }
    out
}

/// A command for one of the workspace's binaries with the scenario and run id set.
pub fn service(name: &str, scenario: &Path, run_id: &str) -> Command {
    let mut cmd = Command::new(bin_dir().join(name));
    cmd.arg(scenario).args(["--run-id", run_id]);
    cmd
}

/// Sends `signal` (as `kill` spells it: `-STOP`, `-CONT`, `-INT`, `-KILL`) to `child`.
pub fn send_signal(child: &Child, signal: &str) {
    let ok = Command::new("kill")
        .args([signal, &child.id().to_string()])
        .status()
        .expect("run kill")
        .success();
    assert!(ok, "kill {signal} {}", child.id());
}

/// A peer session's arguments for the run `run_id` whose services listen on `ports`
/// (as a test's own subscriber or publisher beside them joins it), without a run key.
pub fn peer_bus(ports: &[u16; 3], run_id: &str) -> sinsbench_bus::BusArgs {
    sinsbench_bus::BusArgs {
        auth_key: None,
        connect: ports.iter().map(|p| format!("tcp/127.0.0.1:{p}")).collect(),
        listen: vec!["tcp/127.0.0.1:0".into()],
        zenoh_config: None,
        mode: "peer".into(),
        prefix: "sinsbench".into(),
        run_id: run_id.into(),
    }
}

/// Waits (at most 20 s) until nav-client says, on `ack/nav-client`, that it has taken
/// `batches` batches of the run on `ports`; returns how many it has.
pub fn wait_for_batches(ports: &[u16; 3], run_id: &str, batches: u64) -> u64 {
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let bus = peer_bus(ports, run_id);
        let k = bus.keys().unwrap();
        let s = bus.open().await.unwrap();
        let t0 = std::time::Instant::now();
        loop {
            assert!(
                t0.elapsed() < Duration::from_secs(20),
                "the run did not start"
            );
            let replies = s.get(k.ack("nav-client")).await.unwrap();
            while let Ok(r) = replies.recv_async().await {
                if let Ok(sample) = r.result() {
                    let p: sinsbench_proto::v1::StreamPosition =
                        prost::Message::decode(&*sample.payload().to_bytes()).unwrap();
                    if p.next_seq >= batches {
                        s.close().await.unwrap();
                        return p.next_seq;
                    }
                }
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    })
}

/// A 1-axis bench plan of 5.68 s at Moscow (hold 1 s, a 90 deg move about North at
/// 90 deg/s with 100 deg/s^2 ramps, hold 2 s): the site, table and plan sections of the
/// realtime scenarios of the hostile-input and resume tests, which add their `[imu]`
/// and `[run]`.
pub const ROTATE_90_PLAN: &str = r#"
[site]
latitude_deg = 55.75
longitude_deg = 37.62
height_m = 150.0
[table]
[[table.axis]]
direction_enu = [0.0, 1.0, 0.0]
max_rate_deg_s = 100.0
max_accel_deg_s2 = 100.0
[[plan.segment]]
kind = "hold"
duration_s = 1.0
[[plan.segment]]
kind = "rotate"
axis = 1
angle_deg = 90.0
rate_deg_s = 90.0
[[plan.segment]]
kind = "hold"
duration_s = 2.0
"#;

/// A Python with examples/python/requirements.txt installed: `$SINSBENCH_PYTHON` (`.ci/run`
/// makes one), or else a virtual environment this makes under `target/python-venv` from
/// PyPI (remade when the requirements change).
pub fn python() -> std::path::PathBuf {
    if let Some(p) = std::env::var_os("SINSBENCH_PYTHON") {
        return p.into();
    }
    let venv = bin_dir().join("..").join("python-venv");
    let py = venv.join("bin").join("python");
    let req = root().join("examples/python/requirements.txt");
    let stamp = venv.join("requirements.installed");
    let wanted = std::fs::read_to_string(&req).expect("requirements.txt");
    if std::fs::read_to_string(&stamp).ok().as_deref() != Some(wanted.as_str()) {
        let ok = |c: &mut Command| assert!(c.status().expect("python3").success(), "{c:?}");
        ok(Command::new("python3").args(["-m", "venv"]).arg(&venv));
        ok(Command::new(&py)
            .args(["-m", "pip", "install", "-q", "-r"])
            .arg(&req));
        std::fs::write(&stamp, &wanted).unwrap();
    }
    py
}
