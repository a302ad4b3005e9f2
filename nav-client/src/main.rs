//! `nav-client`: the strapdown navigation client. Over Zenoh (the default) it navigates
//! the IMU stream of a run and writes the report (JSON) and time series (CSV); with
//! `--in-process` it runs the whole scenario in this process, without a network.
use anyhow::{Context, Result};
use clap::Parser;
use sinsbench_bus::BusArgs;
use sinsbench_nav::report::Report;
use sinsbench_nav::report::{Identity, SeriesPoint};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;

#[derive(Parser)]
#[command(
    version,
    about = "Strapdown navigation client: navigate a run and report its errors"
)]
struct Cli {
    /// Scenario file (TOML; [nav] and [run] are used, the rest comes from table-sim).
    scenario: PathBuf,
    /// Directory for report.json and series.csv.
    #[arg(long, default_value = "reports", conflicts_with = "report_root")]
    report_dir: PathBuf,
    /// One folder per scenario and run under ROOT instead: ROOT/<scenario file
    /// stem>/<run id>/, or <run id>-2, -3, ... when that already holds a report (a
    /// report is never overwritten). Checked writable before the run starts.
    #[arg(long, value_name = "ROOT")]
    report_root: Option<PathBuf>,
    /// Run table, IMU and navigation in this process (no Zenoh).
    #[arg(long)]
    in_process: bool,
    /// Name of this algorithm in keys and reports.
    #[arg(long, default_value = "sinsbench", value_parser = sinsbench_bus::session::algorithm_name)]
    algorithm: String,
    /// Publish the solution at every IMU sample on nav/{algorithm}/solution (for
    /// nav-eval or a monitor).
    #[arg(long)]
    publish_solution: bool,
    #[command(flatten)]
    bus: BusArgs,
}

/// The report folder of this run, created and proven writable before the run starts.
fn report_dir(cli: &Cli, scenario: &Path, run_id: &str) -> Result<PathBuf> {
    use sinsbench_nav::report_dir::{ensure_writable, per_run};
    let dir = match &cli.report_root {
        Some(root) => per_run(root, scenario, run_id)?,
        None => cli.report_dir.clone(),
    };
    ensure_writable(&dir)?;
    Ok(dir)
}

/// The run's verdict, one line on stderr after the report is written (the last line
/// an attached terminal shows of nav-client).
fn verdict(r: &Report, json: &Path) {
    eprintln!(
        "nav-client: verdict {}: {} (report {})",
        if r.status.ok { "ok" } else { "NOT ok" },
        r.status.reason,
        json.display()
    );
}

fn write_report(dir: &Path, report: &Report, series: &[SeriesPoint]) -> Result<()> {
    let (json, csv) = sinsbench_nav::report::write_report_files(dir, report, series)
        .context("cannot write the report")?;
    eprintln!("nav-client: wrote {} and {}", json.display(), csv.display());
    verdict(report, &json);
    Ok(())
}

fn summary(r: &Report) {
    let f = &r.final_errors;
    eprintln!(
        "nav-client: {} samples at {} Hz ({}), lost {}, out of order {}; {}",
        r.imu.samples, r.imu.rate_hz, r.imu.form, r.imu.lost, r.imu.out_of_order, r.status.reason
    );
    eprintln!(
        "nav-client: final t = {:.3} s, vel err ENU [{:+.6e}, {:+.6e}, {:+.6e}] m/s",
        f.t_s, f.vel_err_enu_mps[0], f.vel_err_enu_mps[1], f.vel_err_enu_mps[2]
    );
}

fn main() -> ExitCode {
    sinsbench_bus::init_tracing();
    let cli = Cli::parse();
    let loaded = sinsbench_scenario::Scenario::load(&cli.scenario)
        .and_then(|sc| Ok((sc.nav_options()?, sc)));
    let (opts, scenario) = match loaded {
        Ok(x) => x,
        Err(e) => return sinsbench_bus::exit_code("nav-client", Err(e.into())),
    };
    let run_id = if cli.in_process {
        "in-process"
    } else {
        cli.bus.run_id.as_str()
    };
    let report_dir = match report_dir(&cli, Path::new(&scenario.path), run_id) {
        Ok(d) => d,
        Err(e) => return sinsbench_bus::exit_code("nav-client", Err(e)),
    };
    let result = if cli.in_process {
        in_process(&cli, &scenario, opts, &report_dir)
    } else {
        return sinsbench_bus::serve("nav-client", &cli.bus, |session, shutdown| {
            serve(&cli, &scenario, opts, &report_dir, session, shutdown)
        });
    };
    sinsbench_bus::exit_code("nav-client", result)
}

/// `--in-process`: the table, the IMU and the navigator in this process.
fn in_process(
    cli: &Cli,
    scenario: &sinsbench_scenario::Scenario,
    opts: sinsbench_nav::NavOptions,
    report_dir: &Path,
) -> Result<bool> {
    let plan = Arc::new(scenario.plan()?);
    let imu = scenario.imu_params()?;
    let id = Identity {
        scenario: scenario.path.clone(),
        run_id: "in-process".into(),
        algorithm: cli.algorithm.clone(),
    };
    let (report, series) = sinsbench_nav::run_in_process(plan, imu, opts, scenario.tail_s(), &id);
    summary(&report);
    write_report(report_dir, &report, &series)?;
    Ok(report.status.ok)
}

/// The navigator over Zenoh: the core under the driver, the series written as it
/// comes, the report written whole (and said when it could not also be published).
async fn serve(
    cli: &Cli,
    scenario: &sinsbench_scenario::Scenario,
    opts: sinsbench_nav::NavOptions,
    report_dir: &Path,
    session: zenoh::Session,
    shutdown: tokio::sync::watch::Receiver<bool>,
) -> Result<bool> {
    let cfg = nav_client::service::NavConfig {
        opts,
        keys: cli.bus.keys()?,
        algorithm: cli.algorithm.clone(),
        scenario: scenario.path.clone(),
        ready_timeout_s: scenario.run.ready_timeout_s,
        silence_timeout_s: scenario.run.silence_timeout_s,
        resume_window_s: scenario.run.resume_window_s,
        publish_solution: cli.publish_solution,
        stream_series: true,
        zid: session.zid().to_string(),
        expected: sinsbench_cores::expected_plan(scenario)?,
        consumers: scenario.run.consumers().map(str::to_string).collect(),
    };
    let series_csv = report_dir.join("series.csv");
    let (out, series_written) =
        nav_client::service::run(cfg, Some(&series_csv), &session, shutdown).await?;
    summary(&out.report);
    let json = sinsbench_nav::report::write_report_json(report_dir, &out.report)
        .context("cannot write the report")?;
    match series_written {
        Some(Ok(csv)) => eprintln!("nav-client: wrote {} and {}", json.display(), csv.display()),
        Some(Err(e)) => anyhow::bail!("cannot write the series: {e}"),
        None => eprintln!("nav-client: wrote {}", json.display()),
    }
    // Written whole, but not on the wire: the report's readers there did not get it.
    if let Some(e) = &out.publish_error {
        anyhow::bail!("{} is written, but {e}", json.display());
    }
    verdict(&out.report, &json);
    Ok(out.report.status.ok)
}
