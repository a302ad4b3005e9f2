//! The `sinsbench-record` program (its binary calls [`main`]).
use anyhow::Result;
use clap::Parser;
use sinsbench_bus::BusArgs;
use std::path::PathBuf;
use std::process::ExitCode;

/// `sinsbench-record`'s flags.
#[derive(Parser)]
#[command(version, about = "Record a run's Zenoh streams to MCAP")]
struct Cli {
    /// Scenario file (only `[run]` is read: its timeouts).
    scenario: PathBuf,
    /// The MCAP file to write.
    #[arg(long, short)]
    out: PathBuf,
    /// Stop once each of these has sent its end-of-run (repeatable).
    #[arg(long = "until", default_values_t = ["table-sim".to_string(), "imu-emu".to_string(), "nav-client".to_string()])]
    until: Vec<String>,
    /// Give up after this many seconds (the file is closed and valid).
    #[arg(long, default_value_t = 3600.0)]
    timeout_s: f64,
    #[command(flatten)]
    bus: BusArgs,
}

/// `sinsbench-record`'s whole program: compiled here once, so the binary is only its call (a
/// binary would otherwise compile all the zenoh and tokio code its run instantiates).
pub fn main() -> ExitCode {
    sinsbench_bus::init_tracing();
    let cli = Cli::parse();
    if !(cli.timeout_s.is_finite() && cli.timeout_s > 0.0) {
        eprintln!(
            "sinsbench-record: --timeout-s {}: must be > 0",
            cli.timeout_s
        );
        return ExitCode::from(2);
    }
    if let Err(e) = table_scenario_exists(&cli.scenario) {
        eprintln!("sinsbench-record: {e}");
        return ExitCode::from(2);
    }
    sinsbench_bus::serve("sinsbench-record", &cli.bus, |session, shutdown| async {
        let cfg = crate::record::RecordService {
            keys: cli.bus.keys()?,
            out: cli.out.clone(),
            until: cli.until.clone(),
            timeout_s: cli.timeout_s,
        };
        let r = crate::record::run(cfg, session, shutdown).await?;
        let o = &r.run;
        eprintln!(
            "sinsbench-record: {} messages to {}{}{}",
            r.written,
            cli.out.display(),
            if r.unknown > 0 {
                format!(", {} on unknown keys not recorded", r.unknown)
            } else {
                String::new()
            },
            if o.missing_end.is_empty() {
                String::new()
            } else {
                format!("; no end-of-run from {:?}", o.missing_end)
            }
        );
        if let Some(e) = &o.write_failed {
            eprintln!(
                "sinsbench-record: writing {} failed: {e}",
                cli.out.display()
            );
        }
        let st = &o.stream;
        eprintln!(
            "sinsbench-record: {} batches ({} lost, {} out of order), {} IMU samples missing, {} truth messages ({} lost)",
            st.batches,
            st.lost_batches,
            st.out_of_order_batches,
            o.imu_samples_missing,
            st.truth_messages,
            st.truth_lost
        );
        Ok(o.complete())
    })
}

fn table_scenario_exists(p: &std::path::Path) -> Result<(), String> {
    std::fs::metadata(p)
        .map(|_| ())
        .map_err(|e| format!("{}: {e}", p.display()))
}
