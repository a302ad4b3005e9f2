//! `nav-client`: the strapdown navigation client. Over Zenoh (the default) it navigates
//! the IMU stream of a run and writes the report (JSON) and time series (CSV); with
//! `--in-process` it runs the whole scenario in this process, without a network.
use anyhow::{Context, Result};
use clap::Parser;
use imu_emu::ImuConfig;
use nav_client::config::NavConfig;
use nav_client::report::{Report, Status, StreamStats};
use sinsbench_bus::BusArgs;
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
    #[arg(long, default_value = "reports")]
    report_dir: PathBuf,
    /// Run table, IMU and navigation in this process (no Zenoh).
    #[arg(long)]
    in_process: bool,
    /// Name of this algorithm in keys and reports.
    #[arg(long, default_value = "sinsbench", value_parser = algorithm_name)]
    algorithm: String,
    /// Publish the solution at every IMU sample on nav/{algorithm}/solution (for
    /// nav-eval or a monitor).
    #[arg(long)]
    publish_solution: bool,
    #[command(flatten)]
    bus: BusArgs,
}

fn algorithm_name(s: &str) -> Result<String, String> {
    sinsbench_bus::Keys::check_algorithm(s)
        .map(|_| s.to_string())
        .map_err(|e| e.to_string())
}

fn write_report(
    dir: &Path,
    report: &Report,
    series: &[nav_client::session::SeriesPoint],
) -> Result<()> {
    let (json, csv) = nav_client::report::write_report_files(dir, report, series)
        .context("cannot write the report")?;
    eprintln!("nav-client: wrote {} and {}", json.display(), csv.display());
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
    let loaded = (|| -> Result<_, table_sim::ScenarioError> {
        let sc = table_sim::Scenario::load(&cli.scenario)?;
        let nav_cfg = NavConfig::from_toml(&sc.section_text("nav"))
            .map_err(|e| sc.section_error("nav", e))?;
        let mut opts = nav_cfg
            .to_options()
            .map_err(|e| sc.section_error("nav", e))?;
        opts.series_every_s = Some(sc.run.series_every_s);
        Ok((sc, nav_cfg, opts))
    })();
    let (scenario, nav_cfg, opts) = match loaded {
        Ok(x) => x,
        Err(e) => {
            eprintln!("nav-client: {e}");
            return ExitCode::from(2);
        }
    };
    let (path, run) = (scenario.path.clone(), scenario.run.clone());
    let result: Result<(Report, Vec<_>)> = if cli.in_process {
        (|| {
            let plan = Arc::new(scenario.plan()?);
            let imu = ImuConfig::params_from_scenario(&scenario)?;
            let nav =
                nav_client::run_in_process(plan.clone(), imu, opts, run.tail_s.max(nav_cfg.tail_s));
            let est = nav_client::predictions::estimate_delays_from_segments(
                &plan,
                &nav.segments,
                nav_client::predictions::StepMethod::DriftCorrected,
            );
            let status = Status {
                ok: nav.imu.lost == 0,
                reason: "ok".into(),
            };
            let report = Report::new(
                &nav,
                est,
                &path,
                "in-process",
                &cli.algorithm,
                status,
                StreamStats::default(),
            );
            Ok((report, nav.series))
        })()
    } else {
        let rt = tokio::runtime::Runtime::new().expect("tokio runtime");
        rt.block_on(async {
            let session = cli.bus.open().await?;
            let cfg = nav_client::service::NavService {
                opts,
                keys: cli.bus.keys()?,
                algorithm: cli.algorithm.clone(),
                scenario: path.clone(),
                ready_timeout_s: run.ready_timeout_s,
                silence_timeout_s: run.silence_timeout_s,
                publish_solution: cli.publish_solution,
            };
            let out = nav_client::service::run(
                cfg,
                session.clone(),
                sinsbench_bus::shutdown_on_signals(),
            )
            .await?;
            session
                .close()
                .await
                .map_err(|e| anyhow::anyhow!("zenoh: {e}"))?;
            Ok((out.report, out.series))
        })
    };
    match result.and_then(|(report, series)| {
        summary(&report);
        write_report(&cli.report_dir, &report, &series)?;
        Ok(report.status.ok)
    }) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::FAILURE,
        Err(e) => {
            eprintln!("nav-client: {e:#}");
            ExitCode::FAILURE
        }
    }
}
