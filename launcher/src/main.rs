//! `sinsbench`: runs a scenario end to end on this machine. Starts `table-sim`,
//! `imu-emu` and `nav-client` as separate processes talking Zenoh over localhost (a
//! full mesh of peers on free ports, no scouting), shows the run's progress, prints the
//! measured errors beside the predictions, writes the report files, and exits non-zero
//! on any failure. Without an argument it runs the paper's Fig. 2 experiment.

use anyhow::Result;
use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use sinsbench_nav::Report;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

const DEFAULT_SCENARIO: &str = "scenarios/fig2_roll_north.toml";
/// The reports root of native runs, as docker/bench's `$REPORTS` default.
const REPORTS: &str = "reports";

#[derive(Parser)]
#[command(
    version,
    about = "Run a scenario end to end: table-sim, imu-emu and nav-client over Zenoh"
)]
struct Cli {
    /// Scenario file (default: the paper's Fig. 2, a 2π roll about North, tau_a = 1 ms).
    scenario: Option<PathBuf>,
    /// Where report.json and series.csv go (default: `reports/<scenario file
    /// stem>/<run id>/`, or `<run id>-2`, `-3`, ... when that holds a report already: the
    /// layout of every run, native or in containers).
    #[arg(long)]
    report_dir: Option<PathBuf>,
    /// Run id on the Zenoh network and name of the report folder (default: the UTC start
    /// time, `20261224T213514Z`, as docker/bench names its runs).
    #[arg(long)]
    run_id: Option<String>,
    /// Give up (and stop every process) after this many seconds.
    #[arg(long, default_value_t = 3600.0)]
    timeout_s: f64,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

fn rel(a: f64, b: f64) -> String {
    if b == 0.0 {
        "-".into()
    } else {
        format!("{:+.2e}", a / b - 1.0)
    }
}

/// The summary table: measured vs predicted, from the report.
fn print_summary(r: &Report) {
    let imu = &r.imu;
    println!(
        "\nIMU: {} samples at {} Hz ({}), lost {}, out of order {}   vertical channel: {}",
        imu.samples, imu.rate_hz, imu.form, imu.lost, imu.out_of_order, r.vertical_channel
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
    for s in &r.segments {
        let m = s.dv_enu_mps[0];
        let cf = r.closed_form(s.index);
        let c = cf.and_then(|c| c.dv_enu_mps).map(|v| v[0]);
        let l = r.linear_dv(s.index).map(|v| v[0]);
        let show = |x: Option<f64>| x.map_or("-".to_string(), |x| format!("{x:+.6e}"));
        println!(
            "{:>3} {:<14} {:>9.3} {:>9.3} | {:>+13.6e} {:>13} {:>9} | {:>13} {:>9}",
            s.index,
            s.kind,
            s.start_s,
            s.end_s,
            m,
            show(c),
            c.map_or("-".into(), |c| rel(m, c)),
            show(l),
            l.map_or("-".into(), |l| rel(m, l))
        );
        if let Some(d) = cf.and_then(|c| c.heading_drift_deg_h) {
            let got = s.heading_drift_deg_h.unwrap_or(f64::NAN);
            println!(
                "    heading drift {got:+.6e} deg/h, J1 law {d:+.6e} deg/h ({})",
                rel(got, d)
            );
        }
    }
    if let Some(d) = r.heading_drift_deg_h {
        let l = r
            .predicted
            .linear_model
            .as_ref()
            .and_then(|l| l.heading_drift_deg_h);
        println!(
            "\nheading drift over the run: {d:+.6e} deg/h (linear model {})",
            l.map_or("-".into(), |l| format!("{l:+.6e}"))
        );
    }
    if let Some(e) = &r.predicted.estimated_delays {
        println!(
            "estimated accelerometer-minus-gyro delays (ns): {:?} ({})",
            e.accel_minus_gyro_delay_ns, e.method
        );
    }
    println!("status: {}", r.status.reason);
}

async fn run(cli: Cli) -> Result<bool> {
    let scenario = cli
        .scenario
        .clone()
        .unwrap_or_else(|| PathBuf::from(DEFAULT_SCENARIO));
    let sc = sinsbench_scenario::Scenario::load(&scenario)?;
    let plan = sc.plan()?;
    let total_s = plan.duration_s() + sc.run.tail_s;
    let run_id = match &cli.run_id {
        Some(id) => id.clone(),
        None => sinsbench_nav::report_dir::utc_run_id(std::time::SystemTime::now()),
    };
    let report_dir = match &cli.report_dir {
        Some(d) => d.clone(),
        None => sinsbench_nav::report_dir::per_run(Path::new(REPORTS), &scenario, &run_id)?,
    };
    let dir = sinsbench::bin_dir()?;
    sinsbench::ensure_binaries(&dir, &[])?;
    let req = sinsbench::RunRequest {
        scenario: scenario.clone(),
        report_dir: report_dir.clone(),
        prefix: "sinsbench".into(),
        run_id,
        connect: Vec::new(),
        timeout_s: cli.timeout_s,
    };
    let bar = if cli.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new((total_s * 1000.0) as u64)
    };
    bar.set_style(
        ProgressStyle::with_template("{spinner} [{elapsed_precise}] {bar:40} {msg}")
            .expect("template"),
    );
    let result = sinsbench::run_scenario(&dir, &req, None, |st| {
        if st.process == "nav-client" {
            bar.set_position((st.t_ns as f64 * 1e-6) as u64);
        }
        bar.set_message(format!("{}: {}", st.process, st.message));
    })
    .await;
    bar.finish_and_clear();
    let result = result?;
    let report = &result.report;
    let report_path = report_dir.join("report.json");
    print_summary(report);
    println!(
        "report: {}  series: {}",
        report_path.display(),
        report_dir.join("series.csv").display()
    );
    for (name, rc) in &result.exit {
        if !rc.success() {
            eprintln!("sinsbench: {name} exited with {rc}");
        }
    }
    let ok = result.ok;
    Ok(ok)
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let rt = tokio::runtime::Runtime::new().expect("tokio runtime");
    sinsbench::exit_code("sinsbench", rt.block_on(run(cli)))
}
