//! `table-sim`: loads a scenario's table and test plan, checks it against the table's
//! limits, and prints the segments and sampled truth. (The Zenoh service: issue #4.)
use anyhow::{Context, Result};
use clap::Parser;
use sins_core::units::rad_to_deg;
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    version,
    about = "Rate-table emulator: check a test plan and print its truth"
)]
struct Cli {
    /// Scenario file (TOML with [site], [table], [[plan.segment]]).
    scenario: PathBuf,
    /// Also print the truth every this many seconds (CSV on stdout).
    #[arg(long, value_name = "SECONDS")]
    truth_every_s: Option<f64>,
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    let text = std::fs::read_to_string(&cli.scenario)
        .with_context(|| format!("cannot read {}", cli.scenario.display()))?;
    let (bench, _) = table_sim::BenchConfig::from_scenario_toml(&text)
        .with_context(|| format!("{}", cli.scenario.display()))?;
    let plan = bench
        .to_plan()
        .with_context(|| format!("{}", cli.scenario.display()))?;
    eprintln!(
        "{}: {} segments, {:.3} s, g = {:.7} m/s^2",
        cli.scenario.display(),
        plan.segments.len(),
        plan.duration_s(),
        plan.table.gravity_mps2
    );
    for (i, s) in plan.segments.iter().enumerate() {
        eprintln!(
            "{:>3} {:<14} {:<28} {:>10.3} s .. {:>10.3} s",
            i + 1,
            s.kind.name(),
            s.label,
            s.start_s,
            s.end_s()
        );
    }
    if let Some(dt) = cli.truth_every_s {
        anyhow::ensure!(
            dt.is_finite() && dt > 0.0,
            "--truth-every-s must be > 0, got {dt}"
        );
        println!(
            "t_s,segment,angle1_deg,angle2_deg,angle3_deg,omega_ib_x_rad_s,omega_ib_y_rad_s,omega_ib_z_rad_s,f_x_mps2,f_y_mps2,f_z_mps2"
        );
        let n = (plan.duration_s() / dt).floor() as u64;
        for i in 0..=n {
            let t = i as f64 * dt;
            let tr = plan.truth(t);
            let a = tr.kin.axis.map(|k| rad_to_deg(k.angle_rad));
            let w = tr.omega_ib_body_rad_s;
            let f = tr.f_body_mps2;
            println!(
                "{t},{},{},{},{},{:e},{:e},{:e},{},{},{}",
                tr.segment + 1,
                a[0],
                a[1],
                a[2],
                w.x,
                w.y,
                w.z,
                f.x,
                f.y,
                f.z
            );
        }
    }
    Ok(())
}
