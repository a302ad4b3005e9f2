//! `perf-report`: the speed figures of docs/benchmarks.md measured side by side in one
//! run, each as a ratio to one strapdown step timed in the same run (this machine's
//! speed varies from day to day; ratios measured together do not), beside its target.
//! Exit code 0 when every target is met, 1 when one is missed, 2 on bad flags.
//!
//! ```text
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
    /// Time only the figures whose name contains this text (the step beside each is
    /// always timed); for profiling one workload.
    #[arg(long)]
    only: Option<String>,
}

/// The targets, as ratios to a strapdown step per item.
const SCORING_MAX: f64 = 2.0;
const IMU_MAX: f64 = 2.0;
const FIT_MAX: f64 = 10.0;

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
    }
    println!(
        "end to end against in-process and the realtime latency: `loop-bench` and `hil-bench` (not yet in this report)"
    );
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
