//! `zenoh-router`: a Zenoh session in router mode (the Zenoh runtime itself, no relay of
//! our own), for multi-host benches and for access control, which Zenoh enforces at
//! routers. Give it a full Zenoh config (`--zenoh-config`: TLS, user/password,
//! `access_control`) and/or endpoints; it runs until SIGINT/SIGTERM.
//!
//! ```text
//! zenoh-router                      # listens on tcp/0.0.0.0:7447
//! zenoh-router --zenoh-config router.json5
//! ```
use clap::Parser;
use sinsbench_bus::BusArgs;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    version,
    about = "A Zenoh router for the bench (a session in router mode)"
)]
struct Cli {
    #[command(flatten)]
    bus: BusArgs,
}

fn main() -> ExitCode {
    sinsbench_bus::init_tracing();
    let mut cli = Cli::parse();
    if cli.bus.zenoh_config.is_none() {
        if cli.bus.mode == "peer" {
            cli.bus.mode = "router".into();
        }
        if cli.bus.listen.is_empty() {
            cli.bus.listen.push("tcp/0.0.0.0:7447".into());
        }
    }
    let rt = tokio::runtime::Runtime::new().expect("tokio runtime");
    rt.block_on(async {
        let config = match cli.bus.zenoh_config() {
            Ok(c) => c,
            Err(e) => {
                eprintln!("zenoh-router: {e}");
                return ExitCode::from(2);
            }
        };
        if let Some(mode) = config.get_json("mode").ok().filter(|m| m != "\"router\"") {
            eprintln!("zenoh-router: mode must be \"router\", the config says {mode}");
            return ExitCode::from(2);
        }
        let session = match zenoh::open(config).await {
            Ok(s) => s,
            Err(e) => {
                eprintln!("zenoh-router: zenoh: {e}");
                return ExitCode::FAILURE;
            }
        };
        eprintln!("zenoh-router: running as {}", session.zid());
        let mut stop = sinsbench_bus::shutdown_on_signals();
        let _ = stop.changed().await;
        let _ = session.close().await;
        eprintln!("zenoh-router: stopped");
        ExitCode::SUCCESS
    })
}
