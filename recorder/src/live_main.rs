//! The `sinsbench-live` program (its binary calls [`main`]).
use crate::live::{LiveService, MAX_DISPLAY_HZ};
use clap::Parser;
use sinsbench_bus::BusArgs;
use std::process::ExitCode;

/// `sinsbench-live`'s flags.
#[derive(Parser)]
#[command(
    version,
    about = "Serve a run live to Foxglove over its WebSocket protocol"
)]
struct Cli {
    /// Address the WebSocket server binds (0.0.0.0 to be reached from other hosts).
    #[arg(long, default_value = "127.0.0.1")]
    host: String,
    /// Port of the WebSocket server (0: any free port, printed at start).
    #[arg(long, default_value_t = 8765)]
    port: u16,
    /// Display rate (Hz) of the gimbals, the IMU and the errors, in plan time and in
    /// wall time: a fast run is shown as snapshots at this rate.
    #[arg(long, default_value_t = 30.0)]
    display_hz: f64,
    /// Raise the liveliness token `alive/live-view` (which a scenario's `[run]
    /// wait_for = ["live-view"]` waits for) only once a viewer has subscribed to every
    /// channel.
    #[arg(long)]
    wait_viewer: bool,
    /// End once each of these has sent its end-of-run (repeatable); without any, serve
    /// until Ctrl-C.
    #[arg(long = "until")]
    until: Vec<String>,
    /// Keep serving this long after the last awaited end-of-run (s).
    #[arg(long, default_value_t = 2.0)]
    linger_s: f64,
    /// Give up after this long (s).
    #[arg(long, default_value_t = 86_400.0)]
    timeout_s: f64,
    #[command(flatten)]
    bus: BusArgs,
}

/// `sinsbench-live`'s whole program: compiled here once, so the binary is only its call (a
/// binary would otherwise compile all the zenoh and tokio code its run instantiates).
pub fn main() -> ExitCode {
    sinsbench_bus::init_tracing();
    let cli = Cli::parse();
    let bad = |flag: &str, v: f64, limit: &str| {
        eprintln!("sinsbench-live: {flag} {v}: {limit}");
        ExitCode::from(2)
    };
    if !(cli.display_hz.is_finite() && cli.display_hz > 0.0 && cli.display_hz <= MAX_DISPLAY_HZ) {
        return bad(
            "--display-hz",
            cli.display_hz,
            &format!("must be in (0, {MAX_DISPLAY_HZ}]"),
        );
    }
    if !(cli.linger_s.is_finite() && (0.0..=3600.0).contains(&cli.linger_s)) {
        return bad("--linger-s", cli.linger_s, "must be in [0, 3600]");
    }
    if !(cli.timeout_s.is_finite() && cli.timeout_s > 0.0 && cli.timeout_s <= 1e7) {
        return bad("--timeout-s", cli.timeout_s, "must be in (0, 1e7]");
    }
    sinsbench_bus::serve("sinsbench-live", &cli.bus, |session, shutdown| async {
        let cfg = LiveService {
            keys: cli.bus.keys()?,
            host: cli.host.clone(),
            port: cli.port,
            display_hz: cli.display_hz,
            wait_viewer: cli.wait_viewer,
            until: cli.until.clone(),
            linger_s: cli.linger_s,
            timeout_s: cli.timeout_s,
        };
        let host = cli.host.clone();
        let o = crate::live::run(cfg, session, shutdown, |port| {
            eprintln!("sinsbench-live: serving on ws://{host}:{port}");
        })
        .await?;
        eprintln!(
            "sinsbench-live: {} IMU batches ({} not seen), {} truth messages, {} refused{}; reports of {:?}{}",
            o.batches,
            o.batches_not_seen,
            o.truth,
            o.refused,
            o.first_refused
                .as_ref()
                .map_or(String::new(), |r| format!(" (first: {r})")),
            o.reports,
            if o.missing_end.is_empty() {
                String::new()
            } else {
                format!("; no end-of-run from {:?}", o.missing_end)
            }
        );
        Ok(o.missing_end.is_empty() && !o.interrupted)
    })
}
