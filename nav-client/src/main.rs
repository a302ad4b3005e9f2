//! `nav-client`: runs a scenario in-process (table → IMU → strapdown, no network) and
//! prints the errors beside the predictions, or the whole report as JSON.
//! (The Zenoh service: issue #4.)
use anyhow::{Context, Result};
use clap::Parser;
use imu_emu::ImuConfig;
use nav_client::config::NavConfig;
use std::path::PathBuf;
use std::sync::Arc;

#[derive(Parser)]
#[command(
    version,
    about = "Strapdown navigation client: run a scenario in-process"
)]
struct Cli {
    /// Scenario file (TOML with [site], [table], [[plan.segment]], [imu], [nav]).
    scenario: PathBuf,
    /// Write the full report as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    let path = cli.scenario.display().to_string();
    let text =
        std::fs::read_to_string(&cli.scenario).with_context(|| format!("cannot read {path}"))?;
    let (bench, others) =
        table_sim::BenchConfig::from_scenario_toml(&text).with_context(|| path.clone())?;
    let plan = Arc::new(bench.to_plan().with_context(|| path.clone())?);
    let section = |name: &str| -> Result<String> {
        Ok(others
            .get(name)
            .map(toml::to_string)
            .transpose()?
            .unwrap_or_default())
    };
    let imu_text = section("imu")?;
    anyhow::ensure!(
        !imu_text.is_empty(),
        "{path}: the scenario has no [imu] section"
    );
    let imu = ImuConfig::from_toml(&imu_text)
        .and_then(|c| c.to_params())
        .with_context(|| format!("{path}: [imu]"))?;
    let nav_cfg =
        NavConfig::from_toml(&section("nav")?).with_context(|| format!("{path}: [nav]"))?;
    let opts = nav_cfg
        .to_options()
        .with_context(|| format!("{path}: [nav]"))?;
    let report = nav_client::run_in_process(plan, imu, opts, nav_cfg.tail_s);
    let f = &report.final_errors;
    println!(
        "{} samples at {} Hz ({}), vertical channel {}",
        report.imu.samples, report.imu.rate_hz, report.imu.form, report.vertical_channel
    );
    println!(
        "final t = {:.3} s: vel err ENU {:+.6e} {:+.6e} {:+.6e} m/s, heading err {:+.3e} rad",
        f.t_s, f.vel_err_enu_mps[0], f.vel_err_enu_mps[1], f.vel_err_enu_mps[2], f.heading_err_rad
    );
    if let Some(d) = report.heading_drift_deg_h {
        println!(
            "heading drift {d:+.6e} deg/h (linear model {:+.6e})",
            report
                .predicted
                .linear_heading_drift_deg_h
                .unwrap_or(f64::NAN)
        );
    }
    println!(
        "{:>3} {:<14} {:>9} {:>9}  {:>13} {:>13} {:>13}",
        "#", "segment", "start_s", "end_s", "dV_E SINS", "dV_E linear", "dV_E closed"
    );
    for s in &report.segments {
        let opt = |v: Option<[f64; 3]>| v.map_or("-".to_string(), |v| format!("{:+.6e}", v[0]));
        println!(
            "{:>3} {:<14} {:>9.3} {:>9.3}  {:>+13.6e} {:>13} {:>13}",
            s.index,
            s.kind,
            s.start_s,
            s.end_s,
            s.dv_enu_mps[0],
            opt(s.linear_dv_enu_mps),
            opt(s.closed_form_dv_enu_mps)
        );
    }
    if let Some(p) = &cli.json {
        std::fs::write(p, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("cannot write {}", p.display()))?;
    }
    Ok(())
}
