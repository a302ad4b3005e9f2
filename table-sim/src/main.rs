//! `table-sim`: the rate-table emulator. Runs a scenario's test plan over Zenoh (the
//! default), or with `--check` only validates it and prints its segments and truth.
use anyhow::Result;
use clap::Parser;
use sins_core::units::rad_to_deg;
use sinsbench_bus::BusArgs;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

#[derive(Parser)]
#[command(
    version,
    about = "Rate-table emulator: runs a scenario's test plan over Zenoh"
)]
struct Cli {
    /// Scenario file (TOML with [site], [table], [[plan.segment]], optional [run]). With
    /// [run] control = "command" the table waits for commands (see `table-ctl`).
    scenario: PathBuf,
    /// Only check the plan against the table's limits and print its segments.
    #[arg(long)]
    check: bool,
    /// With --check: print the truth every this many seconds (CSV on stdout).
    #[arg(long, value_name = "SECONDS")]
    truth_every_s: Option<f64>,
    #[command(flatten)]
    bus: BusArgs,
}

fn print_truth(plan: &sinsbench_motion::Plan, dt: f64) -> Result<()> {
    anyhow::ensure!(
        dt.is_finite() && dt > 0.0,
        "--truth-every-s must be > 0, got {dt}"
    );
    println!(
        "t_s,segment,angle1_deg,angle2_deg,angle3_deg,omega_ib_x_rad_s,omega_ib_y_rad_s,omega_ib_z_rad_s,f_x_mps2,f_y_mps2,f_z_mps2"
    );
    let n = (plan.duration_s() / dt).floor() as u64;
    for i in 0..=n {
        let t = i as f64 * dt; // --truth-every-s (a period, not a sample clock)
        let tr = plan.truth(t);
        let a = tr.kin.axis.map(|k| rad_to_deg(k.angle_rad));
        let (w, f) = (tr.omega_ib_body_rad_s, tr.f_body_mps2);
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
    Ok(())
}

async fn serve(
    cli: &Cli,
    plan: sinsbench_motion::Plan,
    run: sinsbench_scenario::RunConfig,
    session: zenoh::Session,
    shutdown: tokio::sync::watch::Receiver<bool>,
) -> Result<bool> {
    let cfg = table_sim::service::TableConfig {
        plan: Arc::new(plan),
        run,
        keys: cli.bus.keys()?,
        zid: session.zid().to_string(),
        flow_window_bytes: cli.bus.flow_window_bytes()?,
    };
    let outcome = table_sim::service::run(cfg, &session, shutdown).await?;
    eprintln!(
        "table-sim: {} truth messages{}",
        outcome.truth_messages,
        if outcome.interrupted {
            " (interrupted)"
        } else {
            ""
        }
    );
    Ok(!outcome.interrupted)
}

fn main() -> ExitCode {
    sinsbench_bus::init_tracing();
    let cli = Cli::parse();
    let loaded =
        sinsbench_scenario::Scenario::load(&cli.scenario).and_then(|sc| Ok((sc.plan()?, sc)));
    let (plan, scenario) = match loaded {
        Ok(x) => x,
        Err(e) => return sinsbench_bus::exit_code("table-sim", Err(e.into())),
    };
    let path = &scenario.path;
    if cli.check {
        // The whole scenario, not only the table's part: the IMU and the navigator
        // read the same file.
        let imu = match scenario.check() {
            Ok((_, imu, _)) => imu,
            Err(e) => return sinsbench_bus::exit_code("table-sim", Err(e.into())),
        };
        if let Some(p) = &imu {
            eprintln!(
                "{path}: [imu] {} Hz, {:?}, delays accel {:?} ns, gyro {:?} ns",
                p.rate_hz, p.form, p.delays.accel_delay_ns, p.delays.gyro_delay_ns
            );
        }
        eprintln!(
            "{path}: {} segments, {:.3} s, g = {:.7} m/s^2",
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
        let printed = cli
            .truth_every_s
            .map_or(Ok(()), |dt| print_truth(&plan, dt));
        return sinsbench_bus::exit_code("table-sim", printed.map(|()| true));
    }
    sinsbench_bus::serve("table-sim", &cli.bus, |session, shutdown| {
        serve(&cli, plan, scenario.run.clone(), session, shutdown)
    })
}
