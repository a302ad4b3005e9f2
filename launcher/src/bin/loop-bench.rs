//! `loop-bench`: the end-to-end throughput of the whole loop in fast mode (one hour of
//! 2 kHz IMU data, 7.2 million samples; target and figures in
//! docs/benchmarks.md#end-to-end), beside the same scenario in-process (`nav-client
//! --in-process`: no network) and the raw Zenoh publish/subscribe rate of one IMU
//! batch message between two sessions over localhost TCP, all measured in the same run,
//! with the ratios; and the start-up: the whole loop's wall time for a run of almost no
//! work (a 0.1 s hold at 1 kHz), which bounds how short a run can be and still be
//! dominated by its motion. `--json` writes every figure for `perf-report`.
use anyhow::{Context, Result, bail};
use clap::Parser;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use zenoh::qos::CongestionControl;

#[derive(Parser)]
#[command(about = "End-to-end loop throughput vs raw Zenoh pub/sub throughput")]
struct Cli {
    /// Scenario to run through the loop.
    #[arg(default_value = "scenarios/bench_1h_2khz.toml")]
    scenario: PathBuf,
    /// Seconds of raw Zenoh publishing.
    #[arg(long, default_value_t = 3.0)]
    raw_s: f64,
    /// Write the figures as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

/// The figures `--json` writes.
#[derive(serde::Serialize)]
struct Figures {
    samples: u64,
    lost: u64,
    end_to_end_s: f64,
    in_process_s: f64,
    end_to_end_over_in_process: f64,
    raw_zenoh_samples_per_s: f64,
    /// The whole loop's wall time for a 0.1 s hold at 1 kHz, the median of
    /// [`STARTUP_RUNS`] runs (s).
    startup_s: f64,
}

/// Runs behind the start-up figure (their median).
const STARTUP_RUNS: usize = 5;

/// A run of almost no work: 100 samples of a hold.
const STARTUP_SCENARIO: &str = r#"# loop-bench: the start-up of the whole loop.
[site]
latitude_deg = 55.75
longitude_deg = 37.62
[table]
[[table.axis]]
direction_enu = [0.0, 1.0, 0.0]
[[plan.segment]]
kind = "hold"
duration_s = 0.1
[imu]
rate_hz = 1000
form = "increments"
"#;

/// The wall time of the launcher running `scenario` (fast pacing), its report, and
/// whether it exited successfully.
fn loop_run(
    dir: &std::path::Path,
    scenario: &std::path::Path,
    report_dir: &std::path::Path,
) -> Result<(f64, serde_json::Value, bool)> {
    let t0 = Instant::now();
    let status = std::process::Command::new(dir.join("sinsbench"))
        // Built above: no nested `cargo build` inside the measured run.
        .env_remove("CARGO")
        .arg(scenario)
        .args(["--quiet", "--report-dir"])
        .arg(report_dir)
        .stdout(std::process::Stdio::null())
        .status()
        .context("cannot start sinsbench")?;
    let wall = t0.elapsed().as_secs_f64();
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(report_dir.join("report.json"))?)?;
    Ok((wall, report, status.success()))
}

async fn raw_zenoh(batch: Vec<u8>, seconds: f64) -> Result<(u64, f64)> {
    let port = sinsbench_bus::ports::free_local_port()?;
    let cfg = |listen: bool| -> Result<zenoh::Config> {
        let mut c = zenoh::Config::default();
        c.insert_json5("scouting/multicast/enabled", "false")
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        c.insert_json5("scouting/gossip/enabled", "false")
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let ep = format!("[\"tcp/127.0.0.1:{port}\"]");
        let key = if listen {
            "listen/endpoints"
        } else {
            "connect/endpoints"
        };
        c.insert_json5(key, &ep)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        if !listen {
            c.insert_json5("listen/endpoints", "[]")
                .map_err(|e| anyhow::anyhow!("{e}"))?;
        }
        Ok(c)
    };
    let sub_session = zenoh::open(cfg(true)?)
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let pub_session = zenoh::open(cfg(false)?)
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let count = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
    let c = count.clone();
    let _sub = sub_session
        .declare_subscriber("bench/raw")
        .callback(move |_| {
            c.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        })
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let publisher = pub_session
        .declare_publisher("bench/raw")
        .congestion_control(CongestionControl::Block)
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    while !publisher
        .matching_status()
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))?
        .matching()
    {
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let t0 = Instant::now();
    let mut sent = 0u64;
    while t0.elapsed().as_secs_f64() < seconds {
        publisher
            .put(batch.clone())
            .await
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        sent += 1;
    }
    // Let the last ones arrive.
    let deadline = Instant::now() + Duration::from_secs(5);
    while count.load(std::sync::atomic::Ordering::Relaxed) < sent && Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    let elapsed = t0.elapsed().as_secs_f64();
    let received = count.load(std::sync::atomic::Ordering::Relaxed);
    drop(publisher);
    let _ = pub_session.close().await;
    let _ = sub_session.close().await;
    Ok((received, received as f64 / elapsed))
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    let dir = std::env::current_exe()?
        .parent()
        .context("exe dir")?
        .to_path_buf();
    sinsbench::ensure_binaries(&dir, &["sinsbench"])?;
    let run = sinsbench_scenario::Scenario::load(&cli.scenario)?.run;
    let report_dir = std::env::temp_dir().join(format!("loop-bench-{}", std::process::id()));
    let (wall, report, ok) = loop_run(&dir, &cli.scenario, &report_dir)?;
    let samples = report["imu"]["samples"].as_u64().unwrap_or(0);
    let lost = report["imu"]["lost"].as_u64().unwrap_or(u64::MAX);
    println!(
        "end to end: {samples} samples in {wall:.2} s = {:.0} samples/s (lost {lost}, status {})",
        samples as f64 / wall,
        report["status"]["reason"]
    );
    let e2e_rate = samples as f64 / wall;

    // The same scenario in one process: the IMU and the navigator without the network.
    let in_dir = report_dir.join("in-process");
    let t1 = Instant::now();
    let in_status = std::process::Command::new(dir.join("nav-client"))
        .arg(&cli.scenario)
        .args(["--in-process", "--report-dir"])
        .arg(&in_dir)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status()
        .context("cannot start nav-client")?;
    let in_wall = t1.elapsed().as_secs_f64();
    let in_report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(in_dir.join("report.json"))?)?;
    let in_samples = in_report["imu"]["samples"].as_u64().unwrap_or(0);
    let in_rate = in_samples as f64 / in_wall;
    println!(
        "in-process: {in_samples} samples in {in_wall:.2} s = {in_rate:.0} samples/s (status {})",
        in_report["status"]["reason"]
    );

    let batch = sinsbench::batch_message(run.batch_samples);
    let rt = tokio::runtime::Runtime::new()?;
    let (n, rate) = rt.block_on(raw_zenoh(batch.clone(), cli.raw_s))?;
    let raw_rate = rate * f64::from(run.batch_samples);
    println!(
        "raw zenoh:  {n} batch messages of {} B ({} samples) = {rate:.0} messages/s = {raw_rate:.0} samples/s",
        batch.len(),
        run.batch_samples,
    );
    println!(
        "ratios:     end to end / in-process = {:.2}, end to end / raw zenoh = {:.3}",
        e2e_rate / in_rate,
        e2e_rate / raw_rate
    );
    let short = report_dir.join("startup.toml");
    std::fs::write(&short, STARTUP_SCENARIO)?;
    let mut startup = Vec::new();
    for k in 0..STARTUP_RUNS {
        let (w, r, ok) = loop_run(&dir, &short, &report_dir.join(format!("startup-{k}")))?;
        if !ok || r["imu"]["samples"].as_u64() != Some(100) {
            bail!("the start-up run failed: {}", r["status"]["reason"]);
        }
        startup.push(w);
    }
    startup.sort_by(f64::total_cmp);
    let startup_s = startup[STARTUP_RUNS / 2];
    println!(
        "start-up:   a 0.1 s hold at 1 kHz end to end in {startup_s:.3} s (median of {STARTUP_RUNS}; {:.3} to {:.3} s)",
        startup[0],
        startup[STARTUP_RUNS - 1]
    );
    if let Some(path) = &cli.json {
        let figures = Figures {
            samples,
            lost,
            end_to_end_s: wall,
            in_process_s: in_wall,
            end_to_end_over_in_process: e2e_rate / in_rate,
            raw_zenoh_samples_per_s: raw_rate,
            startup_s,
        };
        std::fs::write(path, serde_json::to_string_pretty(&figures)?)
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    let _ = std::fs::remove_dir_all(&report_dir);
    if !ok || lost != 0 || !in_status.success() || in_samples != samples {
        bail!("the loop run failed");
    }
    Ok(())
}
