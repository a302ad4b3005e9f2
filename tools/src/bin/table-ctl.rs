//! `table-ctl`: remote commands to a `table-sim` running in command mode
//! (`[run] control = "command"`), the way a rate-table controller takes them.
//!
//! ```text
//! table-ctl --connect tcp/127.0.0.1:7447 segment 'kind = "roll", axis = 1, turns = 1'
//! table-ctl --connect tcp/127.0.0.1:7447 stop
//! ```
//! Exit code 0: accepted; 1: refused (the reason names the field and the limit);
//! 2: bad arguments or no table answered.
use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use sinsbench_bus::BusArgs;
use sinsbench_proto::v1;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

#[derive(Parser)]
#[command(version, about = "Send a command to a table-sim in command mode")]
struct Cli {
    #[command(subcommand)]
    command: Command,
    /// Apply the command only while the plan is at this revision (refused otherwise).
    /// Under a run key (`--auth-key`) it is required; without it table-ctl first asks
    /// the table for its revision.
    #[arg(long, value_name = "REVISION")]
    after_revision: Option<u32>,
    /// Give up when no table has answered after this many seconds.
    #[arg(long, default_value_t = 10.0, value_name = "SECONDS")]
    timeout_s: f64,
    #[command(flatten)]
    bus: BusArgs,
}

#[derive(Subcommand)]
enum Command {
    /// Run the scenario file's plan (once, before any other segment).
    Start,
    /// Append one segment, written like a [[plan.segment]] table: either TOML lines or
    /// the comma-separated inside of an inline table, e.g. 'kind = "roll", axis = 1, turns = 1'.
    Segment { toml: String },
    /// Append one segment from a file holding a [[plan.segment]]-shaped table.
    SegmentFile { path: PathBuf },
    /// Finish the queued segments, then end the run.
    Stop,
}

/// The segment's TOML as lines (accepts the inside of an inline table too).
fn segment_lines(text: &str) -> Result<String> {
    if toml::from_str::<toml::Table>(text).is_ok() {
        return Ok(text.to_string());
    }
    let wrapped: toml::Table = toml::from_str(&format!("segment = {{ {text} }}"))
        .with_context(|| format!("segment: not TOML: {text:?}"))?;
    Ok(toml::to_string(&wrapped["segment"])?)
}

async fn send(cli: &Cli) -> Result<v1::ControlReply> {
    anyhow::ensure!(
        cli.timeout_s.is_finite() && cli.timeout_s > 0.0,
        "--timeout-s must be > 0, got {}",
        cli.timeout_s
    );
    use v1::run_control::Command as C;
    let command = match &cli.command {
        Command::Start => C::Start(true),
        Command::Stop => C::Stop(true),
        Command::Segment { toml } => C::RunSegmentToml(segment_lines(toml)?),
        Command::SegmentFile { path } => C::RunSegmentToml(segment_lines(
            &std::fs::read_to_string(path)
                .with_context(|| format!("cannot read {}", path.display()))?,
        )?),
    };
    let session = cli.bus.open().await?;
    let reply = table_sim::service::send_command(
        &session,
        &cli.bus.keys()?,
        &v1::RunControl {
            command: Some(command),
            after_revision: cli.after_revision,
        },
        Duration::from_secs_f64(cli.timeout_s),
    )
    .await;
    session
        .close()
        .await
        .map_err(|e| anyhow::anyhow!("zenoh: {e}"))?;
    Ok(reply?)
}

fn main() -> ExitCode {
    sinsbench_bus::init_tracing();
    let cli = Cli::parse();
    let rt = tokio::runtime::Runtime::new().expect("tokio runtime");
    match rt.block_on(send(&cli)) {
        Ok(r) if r.accepted => {
            println!("accepted (plan revision {}): {}", r.revision, r.message);
            ExitCode::SUCCESS
        }
        Ok(r) => {
            eprintln!("table-ctl: refused: {}", r.message);
            ExitCode::FAILURE
        }
        Err(e) => {
            eprintln!("table-ctl: {e:#}");
            ExitCode::from(2)
        }
    }
}
