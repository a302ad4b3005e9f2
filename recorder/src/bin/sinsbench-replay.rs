//! `sinsbench-replay`: publishes a recording's table and IMU streams into the loop in
//! place of table-sim and imu-emu, byte for byte, at full speed (default) or as
//! recorded (`--realtime`). Start the navigator (or nav-eval) with the same scenario and
//! run id; the replay waits for it.
use anyhow::{Context, Result};
use clap::Parser;
use sinsbench_bus::BusArgs;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(version, about = "Replay a recorded run into the loop")]
struct Cli {
    /// The MCAP recording (made by sinsbench-record).
    recording: PathBuf,
    /// Pace the messages as recorded instead of as fast as the subscribers allow.
    #[arg(long)]
    realtime: bool,
    /// Wait for these processes (liveliness) before the first message (repeatable).
    #[arg(long = "wait-for", default_values_t = ["nav-client".to_string()])]
    wait_for: Vec<String>,
    /// How long to wait for them (s).
    #[arg(long, default_value_t = 30.0)]
    ready_timeout_s: f64,
    #[command(flatten)]
    bus: BusArgs,
}

fn main() -> ExitCode {
    sinsbench_bus::init_tracing();
    let cli = Cli::parse();
    let loaded = (|| -> Result<_> {
        let bytes = std::fs::read(&cli.recording)
            .with_context(|| format!("cannot read {}", cli.recording.display()))?;
        let recording = sinsbench_record::read_recording(&bytes)
            .with_context(|| format!("{}", cli.recording.display()))?;
        Ok((recording, cli.bus.keys()?))
    })();
    let (recording, keys) = match loaded {
        Ok(x) => x,
        Err(e) => return sinsbench_bus::exit_code("sinsbench-replay", Err(e)),
    };
    sinsbench_bus::serve("sinsbench-replay", &cli.bus, |session, shutdown| async {
        if let (Some(p), Some(r)) = (&recording.prefix, &recording.run_id)
            && (p != keys.prefix() || r != keys.run_id())
        {
            eprintln!(
                "sinsbench-replay: recorded as {p}/{r}, replayed as {}/{}",
                keys.prefix(),
                keys.run_id()
            );
        }
        let cfg = sinsbench_record::replay::ReplayService {
            keys,
            recording,
            realtime: cli.realtime,
            wait_for: cli.wait_for.clone(),
            ready_timeout_s: cli.ready_timeout_s,
        };
        let o = sinsbench_record::replay::run(cfg, session, shutdown).await?;
        eprintln!(
            "sinsbench-replay: {} messages in {:.3} s ({} of other processes not replayed){}",
            o.published,
            o.wall_s,
            o.skipped,
            if o.interrupted { "; interrupted" } else { "" }
        );
        Ok(!o.interrupted)
    })
}
