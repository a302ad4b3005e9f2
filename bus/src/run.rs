//! The open–run–close–exit sequence every binary shares, and its exit codes.
//!
//! | code | meaning |
//! |---|---|
//! | 0 | the run completed and its verdict is ok (a command was accepted) |
//! | 1 | the run completed and its verdict is not ok (lost samples, a vanished peer, a refused command, ...); the report says why |
//! | 2 | it could not run: bad input (scenario, flags: the error names the field and the limit), no peer, or a Zenoh or file error |
//!
//! Errors are printed once, here, prefixed by the program's name.

use std::future::Future;
use std::process::ExitCode;

/// The run completed and its verdict is ok.
pub const EXIT_OK: u8 = 0;
/// The run completed and its verdict is not ok.
pub const EXIT_NOT_OK: u8 = 1;
/// The run could not be made.
pub const EXIT_ERROR: u8 = 2;

/// The exit code of `result`: [`EXIT_OK`] for `Ok(true)`, [`EXIT_NOT_OK`] for
/// `Ok(false)`, [`EXIT_ERROR`] for an error (printed once, prefixed by `program`).
pub fn exit_code(program: &str, result: anyhow::Result<bool>) -> ExitCode {
    if std::env::var_os(PEAK_RSS_ENV).is_some()
        && let Some(kib) = peak_rss_kib()
    {
        eprintln!("{program}: peak RSS {kib} KiB");
    }
    match result {
        Ok(true) => ExitCode::from(EXIT_OK),
        Ok(false) => ExitCode::from(EXIT_NOT_OK),
        Err(e) => {
            eprintln!("{program}: {e:#}");
            ExitCode::from(EXIT_ERROR)
        }
    }
}

/// Runs `body` with a Zenoh session opened from `bus` and a shutdown signal (SIGINT,
/// SIGTERM), closes the session, and maps the result with [`exit_code`]. Logging
/// goes to stderr, filtered by `RUST_LOG`.
pub fn serve<F, Fut>(program: &str, bus: &crate::BusArgs, body: F) -> ExitCode
where
    F: FnOnce(zenoh::Session, tokio::sync::watch::Receiver<bool>) -> Fut,
    Fut: Future<Output = anyhow::Result<bool>>,
{
    let rt = match tokio::runtime::Runtime::new() {
        Ok(rt) => rt,
        Err(e) => return exit_code(program, Err(anyhow::anyhow!("tokio runtime: {e}"))),
    };
    let result = rt.block_on(async {
        let session = bus.open().await?;
        let out = body(session.clone(), crate::shutdown_on_signals()).await;
        let closed = session
            .close()
            .await
            .map_err(|e| anyhow::anyhow!("zenoh: {e}"));
        let ok = out?;
        closed?;
        Ok(ok)
    });
    exit_code(program, result)
}

/// With this variable set, every service prints its peak resident set size at exit
/// (`{program}: peak RSS {n} KiB`, on stderr): the memory benchmark reads it.
pub const PEAK_RSS_ENV: &str = "SINSBENCH_PEAK_RSS";

/// This process's peak resident set size (KiB), from `/proc/self/status` (`VmHWM`);
/// `None` where that is not available.
pub fn peak_rss_kib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
}
