//! The `sinsbench-replay` program (the binary calls [`main`]).
use anyhow::{Context, Result};
use clap::Parser;
use sinsbench_bus::BusArgs;
use std::path::PathBuf;
use std::process::ExitCode;

/// `sinsbench-replay`'s flags.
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

/// `sinsbench-replay`'s whole program: compiled here once, so the binary is only its
/// call (each binary would otherwise compile the zenoh and tokio code it instantiates).
pub fn main() -> ExitCode {
    sinsbench_bus::init_tracing();
    let cli = Cli::parse();
    let loaded = (|| -> Result<_> {
        let bytes = std::fs::read(&cli.recording)
            .with_context(|| format!("cannot read {}", cli.recording.display()))?;
        let recording = crate::read_recording(&bytes)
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
        let cfg = crate::replay::ReplayService {
            keys,
            recording,
            realtime: cli.realtime,
            wait_for: cli.wait_for.clone(),
            ready_timeout_s: cli.ready_timeout_s,
        };
        let o = crate::replay::run(cfg, session, shutdown).await?;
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
