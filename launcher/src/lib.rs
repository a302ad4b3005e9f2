//! Runs one scenario end to end on this machine: starts `table-sim`, `imu-emu` and
//! `nav-client` as separate processes talking Zenoh over localhost (a full mesh of peers
//! on free ports, no scouting), follows the navigator's progress on its status key, and
//! returns the report. Used by the `sinsbench` command and by the sweep runner.

use anyhow::{Context, Result, bail};
use prost::Message;
use sinsbench_bus::BusArgs;
use sinsbench_nav::Report;
use sinsbench_proto::v1;
use std::path::{Path, PathBuf};
use std::process::{ExitStatus, Stdio};
use std::time::{Duration, Instant};
use tokio::process::{Child, Command};

/// The three service binaries, in start order.
pub const SERVICES: [&str; 3] = ["nav-client", "imu-emu", "table-sim"];

/// One run to make.
#[derive(Clone, Debug)]
pub struct RunRequest {
    pub scenario: PathBuf,
    /// Where report.json and series.csv go.
    pub report_dir: PathBuf,
    /// Key prefix of the run's processes (`--prefix`).
    pub prefix: String,
    /// Run id on the Zenoh network (`--run-id`).
    pub run_id: String,
    /// Further endpoints every process connects to (a router shared by several hosts).
    pub connect: Vec<String>,
    /// Give up (and stop every process) after this many seconds of wall clock.
    pub timeout_s: f64,
}

/// What a run gave.
#[derive(Clone, Debug)]
pub struct RunResult {
    pub report: Report,
    /// The report says ok and every process exited 0.
    pub ok: bool,
    /// Process name and exit status, in [`SERVICES`] order.
    pub exit: Vec<(&'static str, ExitStatus)>,
    pub wall_s: f64,
}

/// The directory holding the service binaries: next to this executable.
pub fn bin_dir() -> Result<PathBuf> {
    let exe = std::env::current_exe().context("cannot locate this executable")?;
    Ok(exe
        .parent()
        .context("executable without a directory")?
        .to_path_buf())
}

/// The environment variables cargo sets for the process it runs (`cargo run`,
/// `cargo test`): a nested cargo must not see them. Build scripts declare
/// `rerun-if-env-changed` on some (ring's on `CARGO_MANIFEST_DIR` and `CARGO_PKG_*`),
/// so a nested build that inherits the launcher's or a test's values reruns them and
/// recompiles ring, rustls and zenoh: the double build this prevents.
fn is_cargo_set_var(name: &str) -> bool {
    const EXACT: [&str; 9] = [
        "CARGO_MANIFEST_DIR",
        "CARGO_MANIFEST_PATH",
        "CARGO_MANIFEST_LINKS",
        "CARGO_CRATE_NAME",
        "CARGO_BIN_NAME",
        "CARGO_PRIMARY_PACKAGE",
        "CARGO_TARGET_TMPDIR",
        "CARGO_RUSTC_CURRENT_DIR",
        "OUT_DIR",
    ];
    EXACT.contains(&name) || name.starts_with("CARGO_PKG_") || name.starts_with("CARGO_BIN_EXE_")
}

/// `cargo build [--release] --workspace --bin NAME...` (every binary when `bins` is
/// empty) in the workspace of this source tree, with `cargo` as the command and none of
/// the variables cargo set for the caller: the same build as every other command of the
/// workspace (with the workspace-hack crate every selection of packages has the same
/// dependency features), so it compiles no dependency again and is a no-op when nothing
/// changed.
pub fn build_binaries(cargo: &std::ffi::OsStr, release: bool, bins: &[&str]) -> Result<()> {
    let mut cmd = std::process::Command::new(cargo);
    cmd.current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
        .args(["build", "--workspace"]);
    if bins.is_empty() {
        cmd.arg("--bins");
    }
    for b in bins {
        cmd.args(["--bin", b]);
    }
    if release {
        cmd.arg("--release");
    }
    for (k, _) in std::env::vars_os() {
        if k.to_str().is_some_and(is_cargo_set_var) {
            cmd.env_remove(k);
        }
    }
    let status = cmd.status().context("cannot run cargo")?;
    if !status.success() {
        bail!(
            "building {} failed",
            if bins.is_empty() {
                "the workspace's binaries".to_string()
            } else {
                bins.join(", ")
            }
        );
    }
    Ok(())
}

/// Makes sure the binaries a run needs, the three [`SERVICES`] and `extra`, are
/// current in `dir`. Started through `cargo run` (which sets `$CARGO`), it builds those
/// and nothing else ([`build_binaries`]: the first run of a fresh clone builds what it
/// runs, every other binary builds on first use from the same artifacts); started
/// directly, they must be there.
pub fn ensure_binaries(dir: &Path, extra: &[&str]) -> Result<()> {
    let needed: Vec<&str> = SERVICES
        .iter()
        .copied()
        .chain(extra.iter().copied())
        .collect();
    if let Some(cargo) = std::env::var_os("CARGO") {
        build_binaries(&cargo, dir.ends_with("release"), &needed)?;
    }
    let missing: Vec<_> = needed.iter().filter(|n| !dir.join(n).exists()).collect();
    if !missing.is_empty() {
        bail!(
            "{missing:?} not found in {} (build them first: cargo build --release{})",
            dir.display(),
            needed
                .iter()
                .map(|n| format!(" --bin {n}"))
                .collect::<String>()
        );
    }
    Ok(())
}

fn free_port() -> Result<u16> {
    Ok(sinsbench_bus::ports::free_local_port()?)
}

fn spawn(
    dir: &Path,
    name: &str,
    req: &RunRequest,
    extra: &[String],
    ports: &[u16],
    me: usize,
    log: Option<&Path>,
) -> Result<Child> {
    let mut cmd = Command::new(dir.join(name));
    cmd.arg(&req.scenario)
        .args(extra)
        .args(["--run-id", &req.run_id, "--prefix", &req.prefix]);
    cmd.arg("--listen")
        .arg(format!("tcp/127.0.0.1:{}", ports[me]));
    for (i, p) in ports.iter().enumerate() {
        if i != me {
            cmd.arg("--connect").arg(format!("tcp/127.0.0.1:{p}"));
        }
    }
    for e in &req.connect {
        cmd.arg("--connect").arg(e);
    }
    cmd.stdin(Stdio::null()).kill_on_drop(true);
    if let Some(path) = log {
        let open = || {
            std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(path)
                .with_context(|| format!("cannot open {}", path.display()))
        };
        cmd.stdout(open()?).stderr(open()?);
    }
    cmd.spawn()
        .with_context(|| format!("cannot start {}", dir.join(name).display()))
}

/// Runs `req` with the services in `dir`. `on_status` sees every status message of the
/// run (the navigator's `t_ns` gives the progress). With `log`, the services' stdout
/// and stderr go to that file instead of the terminal.
pub async fn run_scenario(
    dir: &Path,
    req: &RunRequest,
    log: Option<&Path>,
    mut on_status: impl FnMut(&v1::RunStatus),
) -> Result<RunResult> {
    let started = Instant::now();
    let ports = [free_port()?, free_port()?, free_port()?];
    let nav_extra = vec![
        "--report-dir".to_string(),
        req.report_dir.display().to_string(),
    ];
    let mut nav = spawn(dir, SERVICES[0], req, &nav_extra, &ports, 0, log)?;
    let mut imu = spawn(dir, SERVICES[1], req, &[], &ports, 1, log)?;
    let mut table = spawn(dir, SERVICES[2], req, &[], &ports, 2, log)?;

    // Watch the run's status key.
    let bus = BusArgs {
        auth_key: None,
        connect: ports.iter().map(|p| format!("tcp/127.0.0.1:{p}")).collect(),
        listen: vec!["tcp/127.0.0.1:0".into()],
        zenoh_config: None,
        mode: "peer".into(),
        prefix: req.prefix.clone(),
        run_id: req.run_id.clone(),
    };
    let session = bus.open().await?;
    let status = session
        .declare_subscriber(bus.keys()?.status_all())
        .await
        .map_err(|e| anyhow::anyhow!("zenoh: {e}"))?;
    let deadline = Instant::now() + Duration::from_secs_f64(req.timeout_s);
    let (mut nav_rc, mut imu_rc, mut table_rc) = (None, None, None);
    while nav_rc.is_none() || imu_rc.is_none() || table_rc.is_none() {
        tokio::select! {
            s = status.recv_async() => {
                if let Ok(s) = s && let Ok(st) = v1::RunStatus::decode(&*s.payload().to_bytes()) {
                    on_status(&st);
                }
            }
            r = nav.wait(), if nav_rc.is_none() => nav_rc = Some(r?),
            r = imu.wait(), if imu_rc.is_none() => imu_rc = Some(r?),
            r = table.wait(), if table_rc.is_none() => table_rc = Some(r?),
            _ = tokio::time::sleep_until(deadline.into()) => {
                for c in [&mut nav, &mut imu, &mut table] {
                    let _ = c.kill().await;
                }
                bail!("{}: the run took longer than {} s", req.scenario.display(), req.timeout_s);
            }
        }
        // Once the navigator has finished, the others have nothing left to do.
        if nav_rc.is_some() {
            for (c, rc) in [(&mut imu, &mut imu_rc), (&mut table, &mut table_rc)] {
                if rc.is_none() {
                    match tokio::time::timeout(Duration::from_secs(5), c.wait()).await {
                        Ok(r) => *rc = Some(r?),
                        Err(_) => {
                            let _ = c.kill().await;
                            *rc = Some(c.wait().await?);
                        }
                    }
                }
            }
        }
    }
    let _ = session.close().await;
    let exit = vec![
        (SERVICES[0], nav_rc.expect("waited")),
        (SERVICES[1], imu_rc.expect("waited")),
        (SERVICES[2], table_rc.expect("waited")),
    ];
    let report_path = req.report_dir.join("report.json");
    let report = Report::read(&report_path).map_err(|e| {
        let statuses: Vec<String> = exit.iter().map(|(n, s)| format!("{n}: {s}")).collect();
        let tail = log.map(log_tail).unwrap_or_default();
        anyhow::anyhow!(
            "no report ({e}); exit statuses: {}{tail}",
            statuses.join(", ")
        )
    })?;
    let ok = report.status.ok && exit.iter().all(|(_, s)| s.success());
    Ok(RunResult {
        report,
        ok,
        exit,
        wall_s: started.elapsed().as_secs_f64(),
    })
}

/// The last lines of the services' log, to go with an error.
fn log_tail(path: &Path) -> String {
    const LINES: usize = 12;
    match std::fs::read_to_string(path) {
        Ok(text) => {
            let lines: Vec<&str> = text.lines().collect();
            let tail = &lines[lines.len().saturating_sub(LINES)..];
            format!("; last lines of {}:\n{}", path.display(), tail.join("\n"))
        }
        Err(e) => format!("; no log at {} ({e})", path.display()),
    }
}

pub use sinsbench_bus::exit_code;

/// An encoded batch message like the IMU's, of `n` increment samples (for the
/// benches' raw Zenoh figures: its size is what they send).
pub fn batch_message(n: u32) -> Vec<u8> {
    let v = |k: usize| {
        (0..3 * n as usize)
            .map(|i| (i + k) as f64 * 1.234_567e-6)
            .collect::<Vec<_>>()
    };
    use prost::Message as _;
    sinsbench_proto::v1::ImuBatch {
        seq: 1,
        first_index: 1,
        count: n,
        sample_rate_hz: 2000,
        t_first_ns: 500_000,
        form: 1,
        accel_delay_ns: vec![1_000_000; 3],
        gyro_delay_ns: vec![0; 3],
        dtheta_body_rad: v(0),
        dv_body_mps: v(1),
        ..Default::default()
    }
    .encode_to_vec()
}
