//! The `table-sim` service over Zenoh: the table's run
//! ([`sinsbench_cores::table::TableCore`], every rule of it) under the one driver, and
//! the client side of command mode ([`send_command`], for `table-ctl`).

use prost::Message;
use sinsbench_bus::Keys;
pub use sinsbench_cores::table::{TableConfig, TableCore, TableError, TableOutcome};
use sinsbench_proto::v1;
use sinsbench_proto::wire::decode;
use std::time::{Duration, Instant};

/// Runs the table until its plan (and tail) is over or a signal comes.
pub async fn run(
    cfg: TableConfig,
    session: &zenoh::Session,
    shutdown: tokio::sync::watch::Receiver<bool>,
) -> anyhow::Result<TableOutcome> {
    Ok(sinsbench_bus::driver::run(session, TableCore::new(cfg), shutdown).await??)
}

/// Why a command got no answer.
#[derive(Debug, thiserror::Error)]
pub enum CommandError {
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error(
        "no table answered on {key} within {timeout_s} s (is table-sim running with [run] control = \"command\", on this --prefix/--run-id and a reachable endpoint?)"
    )]
    NoController { key: String, timeout_s: f64 },
}

fn z<E: std::fmt::Display>(e: E) -> CommandError {
    CommandError::Zenoh(e.to_string())
}

/// Sends `cmd` to the table of the run `keys` (in command mode) and returns its reply,
/// retrying until a table answers or `timeout` passes.
pub async fn send_command(
    session: &zenoh::Session,
    keys: &Keys,
    cmd: &v1::RunControl,
    timeout: Duration,
) -> Result<v1::ControlReply, CommandError> {
    let deadline = Instant::now() + timeout;
    let payload = cmd.encode_to_vec();
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let replies = session
            .get(keys.control())
            .payload(payload.clone())
            .timeout(left.max(Duration::from_millis(100)))
            .await
            .map_err(z)?;
        // The first reply decides (there is one table per run).
        if let Ok(reply) = replies.recv_async().await {
            match reply.result() {
                Ok(sample) => {
                    return decode::<v1::ControlReply>(
                        "ControlReply",
                        &sample.payload().to_bytes(),
                    )
                    .map_err(|e| CommandError::Zenoh(e.to_string()));
                }
                Err(e) => {
                    return Err(CommandError::Zenoh(format!(
                        "the table answered with an error: {}",
                        String::from_utf8_lossy(&e.payload().to_bytes())
                    )));
                }
            }
        }
        if Instant::now() >= deadline {
            return Err(CommandError::NoController {
                key: keys.control(),
                timeout_s: timeout.as_secs_f64(),
            });
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}
