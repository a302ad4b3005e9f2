//! `hil-bench`: the latency of the IMU stream in real time, hardware-in-the-loop style
//! (target and figures in docs/benchmarks.md#realtime-latency). A realtime run at
//! 2 kHz with batches of one sample through table-sim, imu-emu and nav-client, and a
//! foreign subscriber in this process on the same bus: for every sample, the time from
//! its wall-clock instant (the plan's start plus its nominal time) to its arrival in
//! nav-client (from its report) and here; the received rate against the nominal one.
use anyhow::{Context, Result, bail};
use clap::Parser;
use prost::Message;
use sinsbench_nav::latency::{LatencyHistogram, LatencyStats};
use sinsbench_proto::v1;
use std::path::PathBuf;
use std::sync::atomic::{AtomicI64, Ordering};
use std::sync::{Arc, Mutex};

#[derive(Parser)]
#[command(about = "Sample latency of a realtime run with one sample per batch")]
struct Cli {
    /// Seconds of motion.
    #[arg(long, default_value_t = 60.0)]
    duration_s: f64,
    /// IMU rate (Hz).
    #[arg(long, default_value_t = 2000)]
    rate_hz: u32,
    /// Samples per batch.
    #[arg(long, default_value_t = 1)]
    batch_samples: u32,
}

fn scenario(cli: &Cli) -> String {
    format!(
        r#"# hil-bench: a slow roll about North in real time, one IMU sample per batch.
[site]
latitude_deg = 55.75
longitude_deg = 37.62
[table]
[[table.axis]]
direction_enu = [0.0, 1.0, 0.0]
max_rate_deg_s = 100.0
max_accel_deg_s2 = 100.0
[[plan.segment]]
kind = "rotate"
axis = 1
angle_deg = {angle}
rate_deg_s = 10.0
[imu]
rate_hz = {rate}
form = "increments"
accel_delay_ns = [1000000, 1000000, 1000000]
[run]
pacing = "realtime"
batch_samples = {batch}
truth_rate_hz = 10.0
series_every_s = 1.0
start_delay_s = 1.0
"#,
        // At 10 deg/s (the ramps take the table's default acceleration).
        angle = 10.0 * (cli.duration_s - 1.0).max(1.0),
        rate = cli.rate_hz,
        batch = cli.batch_samples,
    )
}

fn print(who: &str, s: &Option<LatencyStats>) {
    match s {
        Some(s) => println!(
            "{who:<20} {:>8} samples  p50 {:>6.0} µs  p90 {:>6.0}  p99 {:>6.0}  p99.9 {:>6.0}  max {:>7.0}  mean {:>6.1}  >1 ms {}  >5 ms {}  early {}",
            s.samples,
            s.p50_us,
            s.p90_us,
            s.p99_us,
            s.p999_us,
            s.max_us,
            s.mean_us,
            s.over_1ms,
            s.over_5ms,
            s.early
        ),
        None => println!("{who:<20} no samples measured"),
    }
}

#[tokio::main]
async fn main() -> Result<()> {
    let cli = Cli::parse();
    let dir = sinsbench::bin_dir()?;
    sinsbench::ensure_binaries(&dir, &[])?;
    let tmp = std::env::temp_dir().join(format!("hil-bench-{}", std::process::id()));
    std::fs::create_dir_all(&tmp)?;
    let path: PathBuf = tmp.join("hil.toml");
    std::fs::write(&path, scenario(&cli))?;
    let run_id = format!("hil-bench-{}", std::process::id());
    let port = sinsbench_bus::ports::free_local_port()?;
    let bus = sinsbench_bus::BusArgs {
        auth_key: None,
        connect: vec![],
        listen: vec![format!("tcp/127.0.0.1:{port}")],
        zenoh_config: None,
        mode: "peer".into(),
        prefix: "sinsbench".into(),
        run_id: run_id.clone(),
    };
    let keys = bus.keys()?;
    let session = bus
        .open()
        .await
        .context("cannot open the bench's session")?;

    // The foreign subscriber: the plan's wall-clock start, then every batch's samples.
    let start_ns = Arc::new(AtomicI64::new(0));
    let s0 = start_ns.clone();
    let _plan = session
        .declare_subscriber(keys.plan())
        .callback(move |s| {
            if let Ok(m) = v1::TablePlan::decode(&*s.payload().to_bytes())
                && m.start_unix_ns > 0
            {
                s0.store(m.start_unix_ns, Ordering::Relaxed);
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("zenoh: {e}"))?;
    let here = Arc::new(Mutex::new(LatencyHistogram::default()));
    let (h, s1) = (here.clone(), start_ns.clone());
    let clock = sins_core::clock::SampleClock::new(cli.rate_hz);
    let _batches = session
        .declare_subscriber(keys.imu_batch())
        .callback(move |s| {
            let arrival = sinsbench_bus::unix_now_ns();
            let start = s1.load(Ordering::Relaxed);
            if start == 0 {
                return;
            }
            if let Ok(b) = v1::ImuBatch::decode(&*s.payload().to_bytes()) {
                let mut h = h.lock().unwrap_or_else(|e| e.into_inner());
                for k in b.first_index..b.first_index.saturating_add(u64::from(b.count)) {
                    h.record_ns(arrival.saturating_sub(start.saturating_add(clock.t_ns(k))));
                }
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("zenoh: {e}"))?;

    let req = sinsbench::RunRequest {
        scenario: path.clone(),
        report_dir: tmp.join("report"),
        prefix: "sinsbench".into(),
        run_id,
        connect: vec![format!("tcp/127.0.0.1:{port}")],
        timeout_s: cli.duration_s + 120.0,
    };
    let result = sinsbench::run_scenario(&dir, &req, None, |_| {}).await?;
    let r = &result.report;
    println!(
        "realtime, {} Hz, {} sample(s) per batch: {} samples ({:.1} s), lost {}, status {}",
        cli.rate_hz,
        cli.batch_samples,
        r.imu.samples,
        sins_core::clock::SampleClock::new(cli.rate_hz).t_s(r.imu.samples),
        r.imu.lost,
        r.status.reason
    );
    let rate = r.stream.received_rate_hz.unwrap_or(f64::NAN);
    println!(
        "received rate {rate:.3} Hz against {} Hz: {:+.4} %",
        cli.rate_hz,
        (rate / f64::from(cli.rate_hz) - 1.0) * 100.0
    );
    print("nav-client", &r.stream.latency);
    let foreign = here.lock().unwrap_or_else(|e| e.into_inner()).stats();
    print("foreign subscriber", &foreign);
    let _ = session.close().await;
    let _ = std::fs::remove_dir_all(&tmp);
    if !result.ok {
        bail!("the run failed: {}", r.status.reason);
    }
    Ok(())
}
