//! `imu-emu`: generates the IMU samples of a scenario (its [imu] section on the table's
//! plan) and writes them as CSV. (The Zenoh service: issue #4.)
use anyhow::{Context, Result};
use clap::Parser;
use imu_emu::{ImuConfig, generator::Imu};
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::sync::Arc;

#[derive(Parser)]
#[command(
    version,
    about = "IMU emulator: exact delayed samples of a scenario as CSV"
)]
struct Cli {
    /// Scenario file (TOML with [site], [table], [[plan.segment]] and [imu]).
    scenario: PathBuf,
    /// Output CSV file ("-" for stdout).
    #[arg(long, default_value = "-")]
    csv: String,
    /// Seconds of samples past the end of the plan.
    #[arg(long, default_value_t = 0.0)]
    tail_s: f64,
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    let path = cli.scenario.display().to_string();
    let text =
        std::fs::read_to_string(&cli.scenario).with_context(|| format!("cannot read {path}"))?;
    let (bench, others) =
        table_sim::BenchConfig::from_scenario_toml(&text).with_context(|| path.clone())?;
    let plan = Arc::new(bench.to_plan().with_context(|| path.clone())?);
    let imu_toml = others
        .get("imu")
        .with_context(|| format!("{path}: the scenario has no [imu] section"))?;
    let params = ImuConfig::from_toml(&toml::to_string(imu_toml)?)
        .and_then(|c| c.to_params())
        .with_context(|| format!("{path}: [imu]"))?;
    anyhow::ensure!(
        cli.tail_s.is_finite() && cli.tail_s >= 0.0,
        "--tail-s must be >= 0, got {}",
        cli.tail_s
    );
    let mut imu = Imu::new(plan.clone(), params);
    let last = imu.last_index_at(plan.duration_s() + cli.tail_s);
    let out: Box<dyn Write> = if cli.csv == "-" {
        Box::new(std::io::stdout().lock())
    } else {
        Box::new(
            std::fs::File::create(&cli.csv)
                .with_context(|| format!("cannot create {}", cli.csv))?,
        )
    };
    let mut out = BufWriter::new(out);
    writeln!(
        out,
        "k,t_ns,dtheta_x_rad,dtheta_y_rad,dtheta_z_rad,dv_x_mps,dv_y_mps,dv_z_mps,omega_x_rad_s,omega_y_rad_s,omega_z_rad_s,f_x_mps2,f_y_mps2,f_z_mps2"
    )?;
    for _ in 0..last {
        let s = imu.next_sample();
        write!(out, "{},{}", s.index, s.t_ns)?;
        match s.increments {
            Some(x) => {
                for v in x.dtheta_body_rad.iter().chain(x.dv_body_mps.iter()) {
                    write!(out, ",{v:e}")?;
                }
            }
            None => write!(out, ",,,,,,")?,
        }
        match s.rates {
            Some(x) => {
                for v in x.omega_body_rad_s.iter().chain(x.f_body_mps2.iter()) {
                    write!(out, ",{v:e}")?;
                }
            }
            None => write!(out, ",,,,,,")?,
        }
        writeln!(out)?;
    }
    out.flush()?;
    eprintln!("imu-emu: {last} samples written");
    Ok(())
}
