//! `zenoh-put`: puts the bytes of a file on a key, `--count` times — a diagnostic tool
//! to probe a deployment (for example, that an access-control list stops a publisher
//! without rights). Exits non-zero when the session cannot be opened.
use clap::Parser;
use sinsbench_bus::BusArgs;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

#[derive(Parser)]
#[command(version, about = "Put a file's bytes on a Zenoh key, repeatedly")]
struct Cli {
    /// Key expression to put on.
    #[arg(long)]
    key: String,
    /// File whose bytes are the payload.
    #[arg(long)]
    file: PathBuf,
    /// How many puts.
    #[arg(long, default_value_t = 1)]
    count: u32,
    /// Pause between puts (ms).
    #[arg(long, default_value_t = 10)]
    interval_ms: u64,
    #[command(flatten)]
    bus: BusArgs,
}

fn main() -> ExitCode {
    sinsbench_bus::init_tracing();
    let cli = Cli::parse();
    let payload = match std::fs::read(&cli.file) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("zenoh-put: cannot read {}: {e}", cli.file.display());
            return ExitCode::from(2);
        }
    };
    let rt = tokio::runtime::Runtime::new().expect("tokio runtime");
    rt.block_on(async {
        let session = match cli.bus.open().await {
            Ok(s) => s,
            Err(e) => {
                eprintln!("zenoh-put: {e}");
                return ExitCode::FAILURE;
            }
        };
        for _ in 0..cli.count {
            if let Err(e) = session.put(&cli.key, payload.clone()).await {
                eprintln!("zenoh-put: put on {}: {e}", cli.key);
                return ExitCode::FAILURE;
            }
            tokio::time::sleep(Duration::from_millis(cli.interval_ms)).await;
        }
        eprintln!(
            "zenoh-put: {} puts of {} B on {}",
            cli.count,
            payload.len(),
            cli.key
        );
        let _ = session.close().await;
        ExitCode::SUCCESS
    })
}
