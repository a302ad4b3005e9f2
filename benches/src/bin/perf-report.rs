//! `perf-report`: the speed figures of docs/benchmarks.md measured side by side in one
//! run, each as a ratio to one strapdown step timed in the same run (this machine's
//! speed varies from day to day; ratios measured together do not), beside its target.
//! Exit code 0 when every target is met, 1 when one is missed (or could not be
//! measured), 2 on bad flags.
//!
//! After the in-process figures and a pacing probe of the machine's timer, it runs the
//! loop's own benches found beside it (they are built with the services:
//! `cargo build --release --workspace --bins`): `loop-bench` (end to end against
//! in-process, the start-up) and `hil-bench` (the realtime latency, beside its raw
//! Zenoh floor), and judges them against the probe measured in the same run.
//!
//! ```text
//! cargo build --release --workspace --bins
//! cargo run --release -p sinsbench-benches --bin perf-report
//! ```
use anyhow::{Result, bail};
use clap::Parser;
use sinsbench_benches::timing::{median_ns_per_item, pacing_lateness_us, quantile};
use sinsbench_benches::workloads::{FitWork, ImuWork, ScoringWork, StrapdownWork, Work};
use std::process::ExitCode;
use std::time::Duration;

#[derive(Parser)]
#[command(
    version,
    about = "Speed figures as ratios to a strapdown step measured in the same run"
)]
struct Cli {
    /// Seconds of repeated runs behind each figure (0.2 to 60).
    #[arg(long, default_value_t = 2.0)]
    seconds_per_figure: f64,
    /// Seconds of the pacing probe of this machine's timer at 2 kHz (0 to 600; 0 skips it).
    #[arg(long, default_value_t = 10.0)]
    probe_s: f64,
    /// Seconds of the realtime run (`hil-bench`, 2 kHz, one sample per batch; 0 to
    /// 600, 0 skips it).
    #[arg(long, default_value_t = 60.0)]
    realtime_s: f64,
    /// Skip the end-to-end run (`loop-bench`).
    #[arg(long)]
    skip_loop: bool,
    /// Time only the figures whose name contains this text (the step beside each is
    /// always timed); for profiling one workload.
    #[arg(long)]
    only: Option<String>,
}

/// The targets, as ratios to a strapdown step per item.
const SCORING_MAX: f64 = 2.0;
const IMU_MAX: f64 = 2.0;
const FIT_MAX: f64 = 10.0;
/// End to end against in-process (samples per second), the 1 h scenario: at least.
const END_TO_END_MIN: f64 = 0.8;
/// The whole loop's start-up (s): below.
const STARTUP_MAX_S: f64 = 0.2;
/// Realtime lateness beyond the pacing probe's, at p99 and at the max (µs).
const REALTIME_P99_OVER_PROBE_US: f64 = 1_000.0;
const REALTIME_MAX_OVER_PROBE_US: f64 = 5_000.0;

/// One of the loop's benches beside this executable, run with `args` and `--json`; its
/// figures, or why there are none.
fn run_bench(name: &str, args: &[String]) -> Result<serde_json::Value, String> {
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let dir = exe.parent().ok_or("no directory of this executable")?;
    let bin = dir.join(name);
    if !bin.exists() {
        return Err(format!(
            "{} not found (build it first: cargo build --release --workspace --bins)",
            bin.display()
        ));
    }
    let json = std::env::temp_dir().join(format!("perf-report-{name}-{}.json", std::process::id()));
    let out = std::process::Command::new(&bin)
        .args(args)
        .arg("--json")
        .arg(&json)
        // From the workspace root (where the shipped scenarios are), wherever the
        // target directory is.
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
        .stderr(std::process::Stdio::null())
        .output()
        .map_err(|e| format!("cannot start {name}: {e}"))?;
    print!("{}", String::from_utf8_lossy(&out.stdout));
    let text = std::fs::read_to_string(&json);
    let _ = std::fs::remove_file(&json);
    if !out.status.success() {
        return Err(format!("{name} failed ({})", out.status));
    }
    let text = text.map_err(|e| format!("{name} wrote no figures: {e}"))?;
    serde_json::from_str(&text).map_err(|e| format!("{name}'s figures: {e}"))
}

/// A figure beside its bound: prints the row, returns whether it is met.
fn judged(what: &str, value: String, bound: String, met: bool) -> bool {
    println!(
        "{what:<70} {value:>12} {bound:>18}  {}",
        if met { "met" } else { "NOT MET" }
    );
    met
}

fn seconds(name: &str, v: f64, lo: f64, hi: f64) -> Result<Duration> {
    if !(v.is_finite() && (lo..=hi).contains(&v)) {
        bail!("--{name} = {v}: must be within {lo} to {hi} s");
    }
    Ok(Duration::from_secs_f64(v))
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(&cli) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(1),
        Err(e) => {
            eprintln!("perf-report: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn run(cli: &Cli) -> Result<bool> {
    let budget = seconds("seconds-per-figure", cli.seconds_per_figure, 0.2, 60.0)?;
    let probe = seconds("probe-s", cli.probe_s, 0.0, 600.0)?;
    println!(
        "perf-report: {} cores; each figure the median of runs over {:.1} s, the step re-timed beside each",
        std::thread::available_parallelism().map_or(1, |n| n.get()),
        budget.as_secs_f64()
    );
    println!(
        "{:<70} {:>12} {:>9} {:>8}  verdict",
        "what", "per item", "× step", "target"
    );
    let mut step = StrapdownWork::new();
    let mut all_met = true;
    let only = cli.only.clone();
    let mut row = |what: String, work: &mut dyn Work, target: Option<f64>| {
        if only.as_ref().is_some_and(|o| !what.contains(o.as_str())) {
            return;
        }
        // The step timed right before each figure: a drift of the machine's speed
        // during the report moves both.
        let step_ns = median_ns_per_item(&mut step, budget);
        let ns = median_ns_per_item(work, budget);
        let ratio = ns / step_ns;
        let verdict = match target {
            Some(max) if ratio <= max => "met",
            Some(_) => {
                all_met = false;
                "NOT MET"
            }
            None => "-",
        };
        let target = target.map_or("-".to_string(), |t| format!("≤ {t}×"));
        println!(
            "{:<70} {:>9.0} ns {:>8.2}× {:>8}  {verdict}  (step {step_ns:.0} ns)",
            what, ns, ratio, target
        );
    };
    row(
        "strapdown step (increments, coning, sculling)".into(),
        &mut StrapdownWork::new(),
        None,
    );
    for mut w in ScoringWork::all() {
        row(
            format!("scoring per sample: {}", w.name()),
            &mut w,
            Some(SCORING_MAX),
        );
    }
    for mut w in ImuWork::all() {
        row(
            format!("IMU generation per sample: {}", w.name()),
            &mut w,
            Some(IMU_MAX),
        );
    }
    for mut w in FitWork::all() {
        row(
            format!("model fit per IMU interval: {}", w.name()),
            &mut w,
            Some(FIT_MAX),
        );
    }
    let realtime = seconds("realtime-s", cli.realtime_s, 0.0, 600.0)?;
    let mut probe_figures = None;
    if !probe.is_zero() {
        let mut late = pacing_lateness_us(2000, probe);
        let (p50, p99, max) = (
            quantile(&mut late, 0.5),
            quantile(&mut late, 0.99),
            quantile(&mut late, 1.0),
        );
        println!(
            "pacing probe, std::thread::sleep to each deadline at 2 kHz for {:.0} s: lateness p50 {p50:.0} µs, p99 {p99:.0} µs, max {max:.0} µs ({} ticks)",
            probe.as_secs_f64(),
            late.len()
        );
        probe_figures = Some((p99, max));
    }
    if only.is_none() && !cli.skip_loop {
        match run_bench("loop-bench", &[]) {
            Ok(f) => {
                let ratio = f["end_to_end_over_in_process"].as_f64().unwrap_or(f64::NAN);
                all_met &= judged(
                    "end to end / in-process, the 1 h bench scenario (samples per s)",
                    format!("{ratio:.2}×"),
                    format!("≥ {END_TO_END_MIN}×"),
                    ratio >= END_TO_END_MIN,
                );
                let startup = f["startup_s"].as_f64().unwrap_or(f64::NAN);
                all_met &= judged(
                    "start-up: a 0.1 s hold at 1 kHz through the whole loop",
                    format!("{startup:.3} s"),
                    format!("< {STARTUP_MAX_S} s"),
                    startup < STARTUP_MAX_S,
                );
            }
            Err(e) => {
                println!("end to end and start-up: not measured: {e}");
                all_met = false;
            }
        }
    }
    if only.is_none() && !realtime.is_zero() {
        let Some((probe_p99, probe_max)) = probe_figures else {
            bail!("--realtime-s needs the pacing probe (--probe-s above 0) to judge it against");
        };
        match run_bench(
            "hil-bench",
            &["--duration-s".into(), format!("{}", realtime.as_secs_f64())],
        ) {
            Ok(f) => {
                for (key, who) in [
                    ("nav_client", "nav-client"),
                    ("foreign_subscriber", "a foreign subscriber"),
                ] {
                    let st = &f[key];
                    let (p99, max) = (
                        st["p99_us"].as_f64().unwrap_or(f64::NAN),
                        st["max_us"].as_f64().unwrap_or(f64::NAN),
                    );
                    let p99_bound = probe_p99 + REALTIME_P99_OVER_PROBE_US;
                    let max_bound = probe_max + REALTIME_MAX_OVER_PROBE_US;
                    all_met &= judged(
                        &format!("realtime 2 kHz, one sample per batch: p99 lateness in {who}"),
                        format!("{p99:.0} µs"),
                        format!("≤ {p99_bound:.0} µs"),
                        p99 <= p99_bound,
                    );
                    all_met &= judged(
                        &format!("realtime 2 kHz, one sample per batch: max lateness in {who}"),
                        format!("{max:.0} µs"),
                        format!("≤ {max_bound:.0} µs"),
                        max <= max_bound,
                    );
                }
            }
            Err(e) => {
                println!("realtime latency: not measured: {e}");
                all_met = false;
            }
        }
    }
    println!(
        "{}",
        if all_met {
            "every target met"
        } else {
            "a target is not met"
        }
    );
    Ok(all_met)
}
