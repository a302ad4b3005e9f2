//! `loop-bench`: the end-to-end throughput of the whole loop in fast mode (one hour of
//! 2 kHz IMU data, 7.2 million samples; target and figures in
//! docs/benchmarks.md#end-to-end), beside the same scenario in-process (`nav-client
//! --in-process`: no network) and the raw Zenoh publish/subscribe rate of one IMU
//! batch message between two sessions over localhost TCP, all measured in the same run,
//! with the ratios.
use anyhow::{Context, Result, bail};
use clap::Parser;
use prost::Message;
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
}

/// A batch message like the IMU's: `n` increment samples.
fn batch_message(n: u32) -> Vec<u8> {
    let v = |k: usize| {
        (0..3 * n as usize)
            .map(|i| (i + k) as f64 * 1.234_567e-6)
            .collect::<Vec<_>>()
    };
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
    let t0 = Instant::now();
    let status = std::process::Command::new(dir.join("sinsbench"))
        // Built above: no nested `cargo build` inside the measured run.
        .env_remove("CARGO")
        .arg(&cli.scenario)
        .args(["--quiet", "--report-dir"])
        .arg(&report_dir)
        .stdout(std::process::Stdio::null())
        .status()
        .context("cannot start sinsbench")?;
    let wall = t0.elapsed().as_secs_f64();
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(report_dir.join("report.json"))?)?;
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

    let batch = batch_message(run.batch_samples);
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
    let _ = std::fs::remove_dir_all(&report_dir);
    if !status.success() || lost != 0 || !in_status.success() || in_samples != samples {
        bail!("the loop run failed");
    }
    Ok(())
}
