//! `sinsbench`: runs a scenario end to end on this machine. Starts `table-sim`,
//! `imu-emu` and `nav-client` as separate processes talking Zenoh over localhost (a
//! full mesh of peers on free ports, no scouting), shows the run's progress, prints the
//! measured errors beside the predictions, writes the report files, and exits non-zero
//! on any failure. Without an argument it runs the paper's Fig. 2 experiment.

use anyhow::{Context, Result, bail};
use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use prost::Message;
use serde_json::Value;
use sinsbench_bus::BusArgs;
use sinsbench_proto::v1;
use std::path::{Path, PathBuf};
use std::process::{ExitCode, Stdio};
use std::time::{Duration, Instant};
use tokio::process::{Child, Command};

const DEFAULT_SCENARIO: &str = "scenarios/fig2_roll_north.toml";

#[derive(Parser)]
#[command(
    version,
    about = "Run a scenario end to end: table-sim, imu-emu and nav-client over Zenoh"
)]
struct Cli {
    /// Scenario file (default: the paper's Fig. 2, a 2π roll about North, tau_a = 1 ms).
    scenario: Option<PathBuf>,
    /// Where report.json and series.csv go (default: `reports/<scenario name>`).
    #[arg(long)]
    report_dir: Option<PathBuf>,
    /// Run id on the Zenoh network (default: derived from the process id).
    #[arg(long)]
    run_id: Option<String>,
    /// Give up (and stop every process) after this many seconds.
    #[arg(long, default_value_t = 3600.0)]
    timeout_s: f64,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

/// The directory holding the service binaries: next to this executable.
fn bin_dir() -> Result<PathBuf> {
    let exe = std::env::current_exe().context("cannot locate this executable")?;
    Ok(exe
        .parent()
        .context("executable without a directory")?
        .to_path_buf())
}

/// Makes sure the three service binaries exist next to this one, building them with
/// cargo when this was started through `cargo run` (which sets $CARGO).
fn ensure_binaries(dir: &Path) -> Result<()> {
    let names = ["table-sim", "imu-emu", "nav-client"];
    let missing: Vec<_> = names.iter().filter(|n| !dir.join(n).exists()).collect();
    if missing.is_empty() {
        return Ok(());
    }
    let cargo = std::env::var_os("CARGO")
        .with_context(|| format!("{missing:?} not found in {} (build the workspace first: cargo build --release --workspace)", dir.display()))?;
    let release = dir.ends_with("release");
    eprintln!("sinsbench: building {missing:?} ...");
    let mut cmd = std::process::Command::new(cargo);
    cmd.args([
        "build",
        "-p",
        "table-sim",
        "-p",
        "imu-emu",
        "-p",
        "nav-client",
    ]);
    if release {
        cmd.arg("--release");
    }
    let status = cmd.status().context("cannot run cargo")?;
    if !status.success() {
        bail!("building the services failed");
    }
    Ok(())
}

fn free_port() -> Result<u16> {
    let l = std::net::TcpListener::bind("127.0.0.1:0").context("no free local port")?;
    Ok(l.local_addr()?.port())
}

fn spawn(
    dir: &Path,
    name: &str,
    scenario: &Path,
    extra: &[String],
    ports: &[u16],
    me: usize,
    run_id: &str,
) -> Result<Child> {
    let mut cmd = Command::new(dir.join(name));
    cmd.arg(scenario).args(extra).args(["--run-id", run_id]);
    cmd.arg("--listen")
        .arg(format!("tcp/127.0.0.1:{}", ports[me]));
    for (i, p) in ports.iter().enumerate() {
        if i != me {
            cmd.arg("--connect").arg(format!("tcp/127.0.0.1:{p}"));
        }
    }
    cmd.stdin(Stdio::null()).kill_on_drop(true);
    cmd.spawn()
        .with_context(|| format!("cannot start {}", dir.join(name).display()))
}

fn f(v: &Value) -> Option<f64> {
    v.as_f64()
}

fn rel(a: f64, b: f64) -> String {
    if b == 0.0 {
        "-".into()
    } else {
        format!("{:+.2e}", a / b - 1.0)
    }
}

/// The summary table: measured vs predicted, from the report.
fn print_summary(r: &Value) {
    let imu = &r["imu"];
    println!(
        "\nIMU: {} samples at {} Hz ({}), lost {}, out of order {}   vertical channel: {}",
        imu["samples"],
        imu["rate_hz"],
        imu["form"].as_str().unwrap_or("?"),
        imu["lost"],
        imu["out_of_order"],
        r["vertical_channel"].as_str().unwrap_or("?")
    );
    println!(
        "\n{:>3} {:<14} {:>9} {:>9} | {:>13} {:>13} {:>9} | {:>13} {:>9}",
        "#",
        "segment",
        "start_s",
        "end_s",
        "dV_E SINS",
        "closed form",
        "rel",
        "linear model",
        "rel"
    );
    let cf = r["predicted"]["closed_form"]["segments"]
        .as_array()
        .cloned()
        .unwrap_or_default();
    let lin = r["predicted"]["linear_model"]["segments"]
        .as_array()
        .cloned()
        .unwrap_or_default();
    for (i, s) in r["segments"].as_array().into_iter().flatten().enumerate() {
        let m = f(&s["dv_enu_mps"][0]).unwrap_or(f64::NAN);
        let c = cf.get(i).and_then(|c| f(&c["dv_enu_mps"][0]));
        let l = lin.get(i).and_then(|l| f(&l["dv_enu_mps"][0]));
        let show = |x: Option<f64>| x.map_or("-".to_string(), |x| format!("{x:+.6e}"));
        println!(
            "{:>3} {:<14} {:>9.3} {:>9.3} | {:>+13.6e} {:>13} {:>9} | {:>13} {:>9}",
            s["index"].as_u64().unwrap_or(0),
            s["kind"].as_str().unwrap_or("?"),
            f(&s["start_s"]).unwrap_or(0.0),
            f(&s["end_s"]).unwrap_or(0.0),
            m,
            show(c),
            c.map_or("-".into(), |c| rel(m, c)),
            show(l),
            l.map_or("-".into(), |l| rel(m, l))
        );
        if let Some(d) = cf.get(i).and_then(|c| f(&c["heading_drift_deg_h"])) {
            let got = f(&s["heading_drift_deg_h"]).unwrap_or(f64::NAN);
            println!(
                "    heading drift {got:+.6e} deg/h, J1 law {d:+.6e} deg/h ({})",
                rel(got, d)
            );
        }
    }
    if let Some(d) = f(&r["heading_drift_deg_h"]) {
        let l = f(&r["predicted"]["linear_model"]["heading_drift_deg_h"]);
        println!(
            "\nheading drift over the run: {d:+.6e} deg/h (linear model {})",
            l.map_or("-".into(), |l| format!("{l:+.6e}"))
        );
    }
    if let Some(e) = r["predicted"]["estimated_delays"].as_object() {
        println!(
            "estimated accelerometer-minus-gyro delays (ns): {}",
            e["accel_minus_gyro_delay_ns"]
        );
    }
    println!("status: {}", r["status"]["reason"].as_str().unwrap_or("?"));
}

async fn run(cli: Cli) -> Result<bool> {
    let scenario = cli
        .scenario
        .clone()
        .unwrap_or_else(|| PathBuf::from(DEFAULT_SCENARIO));
    let text = std::fs::read_to_string(&scenario)
        .with_context(|| format!("cannot read {}", scenario.display()))?;
    let (bench, others) = table_sim::BenchConfig::from_scenario_toml(&text)
        .with_context(|| scenario.display().to_string())?;
    let plan = bench
        .to_plan()
        .with_context(|| scenario.display().to_string())?;
    let run_cfg =
        sinsbench_bus::run_config(&others).with_context(|| scenario.display().to_string())?;
    let total_s = plan.duration_s() + run_cfg.tail_s;
    let stem = scenario
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("run")
        .to_string();
    let report_dir = cli
        .report_dir
        .clone()
        .unwrap_or_else(|| PathBuf::from("reports").join(&stem));
    let run_id = cli
        .run_id
        .clone()
        .unwrap_or_else(|| format!("{stem}-{}", std::process::id()));
    let dir = bin_dir()?;
    ensure_binaries(&dir)?;

    let ports = [free_port()?, free_port()?, free_port()?];
    let nav_extra = vec!["--report-dir".to_string(), report_dir.display().to_string()];
    let mut nav = spawn(
        &dir,
        "nav-client",
        &scenario,
        &nav_extra,
        &ports,
        0,
        &run_id,
    )?;
    let mut imu = spawn(&dir, "imu-emu", &scenario, &[], &ports, 1, &run_id)?;
    let mut table = spawn(&dir, "table-sim", &scenario, &[], &ports, 2, &run_id)?;

    // Watch the navigator's progress on its status key.
    let bus = BusArgs {
        connect: ports.iter().map(|p| format!("tcp/127.0.0.1:{p}")).collect(),
        listen: vec!["tcp/127.0.0.1:0".into()],
        zenoh_config: None,
        mode: "peer".into(),
        prefix: "sinsbench".into(),
        run_id: run_id.clone(),
    };
    let session = bus.open().await?;
    let status = session
        .declare_subscriber(bus.keys()?.status_all())
        .await
        .map_err(|e| anyhow::anyhow!("zenoh: {e}"))?;
    let bar = if cli.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new((total_s * 1000.0) as u64)
    };
    bar.set_style(
        ProgressStyle::with_template("{spinner} [{elapsed_precise}] {bar:40} {msg}")
            .expect("template"),
    );
    let deadline = Instant::now() + Duration::from_secs_f64(cli.timeout_s);
    let (mut nav_rc, mut imu_rc, mut table_rc) = (None, None, None);
    while nav_rc.is_none() || imu_rc.is_none() || table_rc.is_none() {
        tokio::select! {
            s = status.recv_async() => {
                if let Ok(s) = s && let Ok(st) = v1::RunStatus::decode(&*s.payload().to_bytes()) {
                    if st.process == "nav-client" {
                        bar.set_position((st.t_ns as f64 * 1e-6) as u64);
                    }
                    bar.set_message(format!("{}: {}", st.process, st.message));
                }
            }
            r = nav.wait(), if nav_rc.is_none() => nav_rc = Some(r?),
            r = imu.wait(), if imu_rc.is_none() => imu_rc = Some(r?),
            r = table.wait(), if table_rc.is_none() => table_rc = Some(r?),
            _ = tokio::time::sleep_until(deadline.into()) => {
                bar.abandon_with_message("timed out");
                for c in [&mut nav, &mut imu, &mut table] {
                    let _ = c.kill().await;
                }
                bail!("the run took longer than --timeout-s {}", cli.timeout_s);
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
    bar.finish_and_clear();
    let _ = session.close().await;
    let report_path = report_dir.join("report.json");
    let report: Value = serde_json::from_str(
        &std::fs::read_to_string(&report_path)
            .with_context(|| format!("no report at {}", report_path.display()))?,
    )?;
    print_summary(&report);
    println!(
        "report: {}  series: {}",
        report_path.display(),
        report_dir.join("series.csv").display()
    );
    let codes = [
        ("table-sim", table_rc),
        ("imu-emu", imu_rc),
        ("nav-client", nav_rc),
    ];
    let mut ok = report["status"]["ok"].as_bool() == Some(true);
    for (name, rc) in codes {
        let rc = rc.expect("waited");
        if !rc.success() {
            eprintln!("sinsbench: {name} exited with {rc}");
            ok = false;
        }
    }
    Ok(ok)
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let rt = tokio::runtime::Runtime::new().expect("tokio runtime");
    match rt.block_on(run(cli)) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::FAILURE,
        Err(e) => {
            eprintln!("sinsbench: {e:#}");
            ExitCode::from(2)
        }
    }
}
