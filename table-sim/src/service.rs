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
        "no table answered on {key} within {timeout_s} s (is table-sim running with [run] control = \"command\", on this --prefix/--run-id and a reachable endpoint?); {unsigned} replies without the run key's valid tag were ignored"
    )]
    NoController {
        key: String,
        timeout_s: f64,
        unsigned: u64,
    },
}

fn z<E: std::fmt::Display>(e: E) -> CommandError {
    CommandError::Zenoh(e.to_string())
}

/// Sends `cmd` to the table of the run `keys` (in command mode) and returns its reply,
/// retrying until a table answers or `timeout` passes. Under a run key the query is
/// signed, only a reply with the table's valid tag is taken, and a command that names
/// no revision first learns the plan's (a query without a command is refused with the
/// current revision) and follows it (`after_revision`).
pub async fn send_command(
    session: &zenoh::Session,
    keys: &Keys,
    cmd: &v1::RunControl,
    timeout: Duration,
) -> Result<v1::ControlReply, CommandError> {
    let deadline = Instant::now() + timeout;
    let mut cmd = cmd.clone();
    if sinsbench_bus::auth::run_key().is_some()
        && cmd.after_revision.is_none()
        && cmd.command.is_some()
    {
        let probe = ask(session, keys, &v1::RunControl::default(), deadline, timeout).await?;
        cmd.after_revision = Some(probe.revision);
    }
    ask(session, keys, &cmd, deadline, timeout).await
}

/// One command, asked again every 100 ms until a table's reply comes or `deadline`.
async fn ask(
    session: &zenoh::Session,
    keys: &Keys,
    cmd: &v1::RunControl,
    deadline: Instant,
    timeout: Duration,
) -> Result<v1::ControlReply, CommandError> {
    let key = keys.control();
    let payload = cmd.encode_to_vec();
    let zid = session.zid().to_string();
    let attachment = sinsbench_bus::auth::attachment(&key, zid.as_bytes(), &payload);
    let mut unsigned = 0u64;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let replies = session
            .get(&key)
            .payload(payload.clone())
            .attachment(attachment.clone())
            .consolidation(zenoh::query::ConsolidationMode::None)
            .target(zenoh::query::QueryTarget::All)
            .timeout(left.max(Duration::from_millis(100)))
            .await
            .map_err(z)?;
        while let Ok(reply) = replies.recv_async().await {
            let sample = match reply.result() {
                Ok(sample) => sample,
                // An error reply carries no tag: under a run key it is nobody's word.
                Err(e) if sinsbench_bus::auth::run_key().is_some() => {
                    unsigned += 1;
                    tracing::warn!(
                        "table-ctl: an error reply without a run-key tag ignored: {}",
                        String::from_utf8_lossy(&e.payload().to_bytes())
                    );
                    continue;
                }
                Err(e) => {
                    return Err(CommandError::Zenoh(format!(
                        "the table answered with an error: {}",
                        String::from_utf8_lossy(&e.payload().to_bytes())
                    )));
                }
            };
            let body = sample.payload().to_bytes();
            if let Some(k) = sinsbench_bus::auth::run_key() {
                let a = sample
                    .attachment()
                    .map(|a| a.to_bytes().to_vec())
                    .unwrap_or_default();
                if let Err(from) = k.verify(sample.key_expr().as_str(), &a, &body) {
                    unsigned += 1;
                    tracing::warn!(
                        "table-ctl: a reply from {} ignored",
                        String::from_utf8_lossy(&from)
                    );
                    continue;
                }
            }
            // The first (valid) reply decides: there is one table per run.
            return decode::<v1::ControlReply>("ControlReply", &body)
                .map_err(|e| CommandError::Zenoh(e.to_string()));
        }
        if Instant::now() >= deadline {
            return Err(CommandError::NoController {
                key,
                timeout_s: timeout.as_secs_f64(),
                unsigned,
            });
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}
