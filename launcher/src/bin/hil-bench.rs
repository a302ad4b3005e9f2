//! `hil-bench`: the latency of the IMU stream in real time, hardware-in-the-loop style
//! (target and figures in docs/benchmarks.md#realtime-latency). A realtime run at
//! 2 kHz with batches of one sample through table-sim, imu-emu and nav-client, and a
//! foreign subscriber in this process on the same bus: for every sample, the time from
//! its wall-clock instant (the plan's start plus its nominal time) to its arrival in
//! nav-client's navigator and at nav-client's subscription callback before that (both
//! from its report), and here; the received rate against the nominal one.
//!
//! Before the run, the floor this machine gives such a stream: raw Zenoh, one message of
//! a one-sample batch's size put at each instant with the same pacing and flags as
//! imu-emu (`sleep_until_precise`, not express), from a child process to a subscriber here
//! over localhost TCP, nothing else. `--json` writes every figure for `perf-report`.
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
    /// Seconds of the raw Zenoh floor before the run (0 to 600; 0 skips it).
    #[arg(long, default_value_t = 10.0)]
    raw_s: f64,
    /// Write the figures as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// (The floor's publisher, run as a child of this bench: endpoint, start, samples.)
    #[arg(long, hide = true, num_args = 3, value_names = ["ENDPOINT", "START_UNIX_NS", "SAMPLES"])]
    raw_publish: Option<Vec<String>>,
}

/// The figures `--json` writes.
#[derive(serde::Serialize)]
struct Figures {
    rate_hz: u32,
    batch_samples: u32,
    raw_zenoh: Option<LatencyStats>,
    nav_client: Option<LatencyStats>,
    /// nav-client's at its subscription's callback, before its own queue.
    nav_client_at_receipt: Option<LatencyStats>,
    foreign_subscriber: Option<LatencyStats>,
    samples: u64,
    lost: u64,
    received_rate_hz: Option<f64>,
}

/// The key of the raw floor's messages (on the bench's own session, not a run's key).
const RAW_KEY: &str = "hil-bench/raw";

/// The floor's publisher (a child process): one message per sample instant from
/// `start_unix_ns`, paced and flagged as imu-emu paces and flags a realtime batch, the
/// sample's index in its first 8 bytes.
async fn raw_publish(args: &[String], rate_hz: u32) -> Result<()> {
    let [endpoint, start, samples] = args else {
        bail!("--raw-publish takes ENDPOINT START_UNIX_NS SAMPLES");
    };
    let start_ns: i64 = start.parse().context("--raw-publish START_UNIX_NS")?;
    let samples: u64 = samples.parse().context("--raw-publish SAMPLES")?;
    if samples > 600 * u64::from(rate_hz) {
        bail!("--raw-publish SAMPLES = {samples}: at most 600 s of samples");
    }
    let bus = sinsbench_bus::BusArgs {
        auth_key: None,
        connect: vec![endpoint.clone()],
        listen: vec![],
        zenoh_config: None,
        mode: "peer".into(),
        prefix: "sinsbench".into(),
        run_id: "hil-bench-raw".into(),
    };
    let session = bus.open().await.context("the floor's publisher session")?;
    let publisher = session
        .declare_publisher(RAW_KEY)
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .await
        .map_err(|e| anyhow::anyhow!("zenoh: {e}"))?;
    let mut payload = one_sample_batch_size();
    let clock = sins_core::clock::SampleClock::new(rate_hz);
    let origin = std::time::Instant::now();
    let origin_unix = sinsbench_bus::unix_now_ns();
    for k in 1..=samples {
        let due_ns = start_ns
            .saturating_add(clock.t_ns(k))
            .saturating_sub(origin_unix);
        let due = origin + std::time::Duration::from_nanos(u64::try_from(due_ns).unwrap_or(0));
        sinsbench_bus::sleep_until_precise(due).await;
        payload[..8].copy_from_slice(&k.to_le_bytes());
        publisher
            .put(payload.clone())
            .await
            .map_err(|e| anyhow::anyhow!("zenoh: {e}"))?;
    }
    let _ = session.close().await;
    Ok(())
}

/// Bytes of a one-sample increments batch (for the floor's messages).
fn one_sample_batch_size() -> Vec<u8> {
    vec![0; sinsbench::batch_message(1).len().max(8)]
}

/// The raw floor: a child process publishes `seconds` of samples to a subscriber on
/// `session` (listening on `endpoint`); their latencies.
async fn raw_floor(
    session: &zenoh::Session,
    endpoint: &str,
    rate_hz: u32,
    seconds: f64,
) -> Result<Option<LatencyStats>> {
    let samples = (seconds * f64::from(rate_hz)).round() as u64;
    // The child's session needs about a second to open and connect.
    let start_ns = sinsbench_bus::unix_now_ns().saturating_add(1_500_000_000);
    let hist = Arc::new(Mutex::new(LatencyHistogram::default()));
    let h = hist.clone();
    let clock = sins_core::clock::SampleClock::new(rate_hz);
    let _sub = session
        .declare_subscriber(RAW_KEY)
        .callback(move |s| {
            let arrival = sinsbench_bus::unix_now_ns();
            let bytes = s.payload().to_bytes();
            if let Some(k) = bytes.get(..8).and_then(|b| <[u8; 8]>::try_from(b).ok()) {
                let k = u64::from_le_bytes(k);
                let mut h = h.lock().unwrap_or_else(|e| e.into_inner());
                h.record_ns(arrival.saturating_sub(start_ns.saturating_add(clock.t_ns(k))));
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("zenoh: {e}"))?;
    let status = tokio::process::Command::new(std::env::current_exe()?)
        .args(["--rate-hz", &rate_hz.to_string(), "--raw-publish", endpoint])
        .arg(start_ns.to_string())
        .arg(samples.to_string())
        .status()
        .await
        .context("the floor's publisher")?;
    if !status.success() {
        bail!("the floor's publisher failed: {status}");
    }
    // The last messages' way here.
    tokio::time::sleep(std::time::Duration::from_millis(200)).await;
    let stats = hist.lock().unwrap_or_else(|e| e.into_inner()).stats();
    if let Some(st) = &stats
        && st.samples + st.early != samples
    {
        bail!(
            "the floor lost samples: {} of {samples} arrived",
            st.samples + st.early
        );
    }
    Ok(stats)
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
    if let Some(args) = &cli.raw_publish {
        return raw_publish(args, cli.rate_hz).await;
    }
    if !(cli.raw_s.is_finite() && (0.0..=600.0).contains(&cli.raw_s)) {
        bail!("--raw-s = {}: must be within 0 to 600 s", cli.raw_s);
    }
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
    let raw = if cli.raw_s > 0.0 {
        let raw = raw_floor(
            &session,
            &format!("tcp/127.0.0.1:{port}"),
            cli.rate_hz,
            cli.raw_s,
        )
        .await?;
        print(&format!("raw Zenoh ({:.0} s)", cli.raw_s), &raw);
        raw
    } else {
        None
    };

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
    print("  at its receipt", &r.stream.latency_at_receipt);
    let foreign = here.lock().unwrap_or_else(|e| e.into_inner()).stats();
    print("foreign subscriber", &foreign);
    if let Some(path) = &cli.json {
        let figures = Figures {
            rate_hz: cli.rate_hz,
            batch_samples: cli.batch_samples,
            raw_zenoh: raw,
            nav_client: r.stream.latency.clone(),
            nav_client_at_receipt: r.stream.latency_at_receipt.clone(),
            foreign_subscriber: foreign.clone(),
            samples: r.imu.samples,
            lost: r.imu.lost,
            received_rate_hz: r.stream.received_rate_hz,
        };
        std::fs::write(path, serde_json::to_string_pretty(&figures)?)
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    let _ = session.close().await;
    let _ = std::fs::remove_dir_all(&tmp);
    if !result.ok {
        bail!("the run failed: {}", r.status.reason);
    }
    Ok(())
}
