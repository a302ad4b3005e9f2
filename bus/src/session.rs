//! Zenoh session configuration shared by the binaries: defaults to a peer on localhost
//! with scouting off (deterministic, nothing else to install); `--listen`/`--connect`
//! endpoints or a full Zenoh config file (TLS, user/password, router) for other setups.

use clap::Args;
use std::path::PathBuf;

/// The largest message a session opened from [`BusArgs`] accepts (bytes): 64 MiB, above
/// the largest valid plan (100 000 segments) and batch (100 000 samples). A
/// `--zenoh-config` file that sets `transport/link/rx/max_message_size` keeps its value.
pub const MAX_MESSAGE_BYTES: usize = 64 << 20;

/// Zenoh and key-space options of every bench process.
#[derive(Args, Clone, Debug)]
pub struct BusArgs {
    /// Zenoh endpoint to connect to (repeatable), e.g. tcp/127.0.0.1:7447.
    #[arg(long = "connect", value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Zenoh endpoint to listen on (repeatable), e.g. tcp/127.0.0.1:0.
    #[arg(long = "listen", value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Full Zenoh configuration file (JSON5); --connect/--listen are added to it.
    #[arg(long = "zenoh-config", value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
    /// Zenoh mode when no config file is given: peer, client or router.
    #[arg(long, default_value = "peer")]
    pub mode: String,
    /// Run key file (16 to 1024 bytes, shared by every process of the run): every
    /// stream message carries an HMAC-SHA256 tag under it, and a message without a
    /// valid tag is foreign whatever session id it copies (docs/protocol.md, "Run keys").
    #[arg(long = "auth-key", value_name = "FILE")]
    pub auth_key: Option<PathBuf>,
    /// Key prefix shared by the processes of a bench.
    #[arg(long, default_value = "sinsbench")]
    pub prefix: String,
    /// Run id: separates runs on one Zenoh network.
    #[arg(long = "run-id", default_value = "default")]
    pub run_id: String,
}

/// A rejected session setup.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    #[error("--zenoh-config {path}: {message}")]
    ConfigFile { path: String, message: String },
    #[error("{field}: {message}")]
    Field { field: String, message: String },
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error(transparent)]
    Key(#[from] crate::keys::KeyError),
}

fn set(config: &mut zenoh::Config, key: &str, json: &str) -> Result<(), BusError> {
    config.insert_json5(key, json).map_err(|e| BusError::Field {
        field: key.to_string(),
        message: e.to_string(),
    })
}

/// A clap value parser for `--algorithm`: a name valid as one key chunk.
pub fn algorithm_name(s: &str) -> Result<String, String> {
    crate::Keys::check_algorithm(s)
        .map(|_| s.to_string())
        .map_err(|e| e.to_string())
}

/// How long a blocking publisher waits for a slow peer's queue before Zenoh closes the
/// link (µs): 60 s, against Zenoh's default of 5 s.
pub const BLOCK_BEFORE_CLOSE_US: u64 = 60_000_000;

/// Batches a link's queue of data messages holds (Zenoh's most; its default is 2): the
/// room a credit-paced stream's window is half of ([`sinsbench_cores::flow`]).
pub const DATA_QUEUE_BATCHES: u64 = 16;

/// How long an incoming connection may take to complete Zenoh's handshake (ms) before
/// it is dropped: a peer on the bench's network does it in milliseconds (TLS included);
/// Zenoh's default, 10 s, lets idle connections hold the accept slots that long.
pub const ACCEPT_TIMEOUT_MS: u64 = 2_000;

/// How many incoming connections may be in their handshake at once (Zenoh drops the
/// rest at once): room for hundreds of idle ones beside the real peers (Zenoh's default
/// is 100, so that many idle connections shut a session off for 10 s at a time).
pub const ACCEPT_PENDING: usize = 4_096;

/// How long opening a session waits for the peers it connects to (ms): Zenoh's
/// default, 500 ms, is most of a short run's wall time when a peer's listener is not up
/// yet (its open then waits the whole delay out). Our services need no such wait: each
/// run waits for its peers in its own protocol (the table for its consumers' readiness,
/// the consumers for the plan).
pub const STARTUP_WAIT_MS: u64 = 0;

/// Sets `key` to `ours` where the configuration still holds Zenoh's default
/// (`zenoh_default`, as JSON); a config file that sets its own value keeps it.
fn replace_default(
    config: &mut zenoh::Config,
    key: &str,
    zenoh_default: &str,
    ours: impl std::fmt::Display,
) -> Result<(), BusError> {
    if config.get_json(key).is_ok_and(|v| v == zenoh_default) {
        set(config, key, &ours.to_string())?;
    }
    Ok(())
}

/// The configuration entries that name files Zenoh reads when the session opens.
const CONFIG_FILE_KEYS: [&str; 6] = [
    "transport/link/tls/listen_certificate",
    "transport/link/tls/listen_private_key",
    "transport/link/tls/root_ca_certificate",
    "transport/link/tls/connect_certificate",
    "transport/link/tls/connect_private_key",
    "transport/auth/usrpwd/dictionary_file",
];

/// Every file the configuration names must be readable now: Zenoh would otherwise fail
/// later with a less direct message, and a router that exits leaves its clients with
/// only "Name or service not known" for its host name.
fn check_config_files(config: &zenoh::Config) -> Result<(), BusError> {
    for key in CONFIG_FILE_KEYS {
        let Ok(json) = config.get_json(key) else {
            continue;
        };
        let Ok(Some(path)) = serde_json::from_str::<Option<String>>(&json) else {
            continue;
        };
        if let Err(e) = std::fs::File::open(&path) {
            return Err(BusError::Field {
                field: key.to_string(),
                message: format!(
                    "{path}: cannot be read by this process's user: {e} (in containers the \
                     user is SINSBENCH_USER, default uid 10001; docker/bench secure-config \
                     writes files that user can read)"
                ),
            });
        }
    }
    Ok(())
}

impl BusArgs {
    /// The Zenoh configuration these options describe.
    pub fn zenoh_config(&self) -> Result<zenoh::Config, BusError> {
        let mut config = match &self.zenoh_config {
            Some(path) => zenoh::Config::from_file(path).map_err(|e| BusError::ConfigFile {
                path: path.display().to_string(),
                message: e.to_string(),
            })?,
            None => {
                let mut c = zenoh::Config::default();
                if !matches!(self.mode.as_str(), "peer" | "client" | "router") {
                    return Err(BusError::Field {
                        field: "--mode".into(),
                        message: format!("must be peer, client or router, got {:?}", self.mode),
                    });
                }
                set(&mut c, "mode", &format!("{:?}", self.mode))?;
                // Deterministic localhost defaults: no multicast or gossip discovery;
                // peers find each other through explicit endpoints.
                set(&mut c, "scouting/multicast/enabled", "false")?;
                set(&mut c, "scouting/gossip/enabled", "false")?;
                if self.listen.is_empty() {
                    set(&mut c, "listen/endpoints", "[\"tcp/127.0.0.1:0\"]")?;
                }
                c
            }
        };
        // The largest message a peer may send us: room for the largest valid plan or
        // batch, not for a memory attack (Zenoh's default is 1 GiB).
        replace_default(
            &mut config,
            "transport/link/rx/max_message_size",
            "1073741824",
            MAX_MESSAGE_BYTES,
        )?;
        // Lossless fast pacing runs at the pace of the slowest subscriber, through
        // blocking publishers. Zenoh closes a link whose queue stays blocked for 5 s
        // (its default), which loses the rest of the stream to a consumer that is
        // merely slow (a Python navigator on a loaded machine). Our sessions wait up to
        // BLOCK_BEFORE_CLOSE_US instead: a peer that is frozen, not slow, is still
        // dropped by its lease (10 s).
        replace_default(
            &mut config,
            "transport/link/tx/queue/congestion_control/block/wait_before_close",
            "5000000",
            BLOCK_BEFORE_CLOSE_US,
        )?;
        // Room for a paced stream's window (half the queue) towards each consumer.
        replace_default(
            &mut config,
            "transport/link/tx/queue/size/data",
            "2",
            DATA_QUEUE_BATCHES,
        )?;
        // Idle or half-open connections (a port scan, a stalled client, an attack) are
        // dropped quickly and cannot fill the accept slots the real peers need.
        replace_default(
            &mut config,
            "transport/unicast/accept_timeout",
            "10000",
            ACCEPT_TIMEOUT_MS,
        )?;
        replace_default(
            &mut config,
            "transport/unicast/accept_pending",
            "100",
            ACCEPT_PENDING,
        )?;
        // (Unset, it reads as null: Zenoh applies its 500 ms then.)
        replace_default(&mut config, "scouting/delay", "null", STARTUP_WAIT_MS)?;
        check_config_files(&config)?;
        let list = |v: &[String]| serde_json::to_string(v).expect("strings serialise");
        if !self.listen.is_empty() {
            set(&mut config, "listen/endpoints", &list(&self.listen))?;
        }
        if !self.connect.is_empty() {
            set(&mut config, "connect/endpoints", &list(&self.connect))?;
        }
        Ok(config)
    }

    /// The window of a credit-paced stream published through this configuration:
    /// half of its links' queue of data messages ([`sinsbench_cores::flow::window_bytes`]).
    pub fn flow_window_bytes(&self) -> Result<u64, BusError> {
        let c = self.zenoh_config()?;
        let read = |key: &str| {
            c.get_json(key)
                .ok()
                .and_then(|v| v.trim_matches('"').parse::<u64>().ok())
                .ok_or_else(|| BusError::Field {
                    field: key.into(),
                    message: "not a number in the Zenoh configuration".into(),
                })
        };
        Ok(sinsbench_cores::flow::window_bytes(
            read("transport/link/tx/queue/size/data")?,
            read("transport/link/tx/batch_size")?,
        ))
    }

    /// The run's key space.
    pub fn keys(&self) -> Result<crate::keys::Keys, BusError> {
        Ok(crate::keys::Keys::new(&self.prefix, &self.run_id)?)
    }

    /// Opens the Zenoh session.
    pub async fn open(&self) -> Result<zenoh::Session, BusError> {
        if let Some(path) = &self.auth_key {
            let key = crate::auth::RunKey::load(path).map_err(|e| BusError::Field {
                field: "--auth-key".into(),
                message: e.to_string(),
            })?;
            match crate::auth::run_key() {
                Some(k) if *k == key => {}
                Some(_) => {
                    return Err(BusError::Field {
                        field: "--auth-key".into(),
                        message: "this process holds another run key already".into(),
                    });
                }
                None => crate::auth::set_run_key(key).map_err(|message| BusError::Field {
                    field: "--auth-key".into(),
                    message,
                })?,
            }
        }
        zenoh::open(self.zenoh_config()?)
            .await
            .map_err(|e| BusError::Zenoh(e.to_string()))
    }
}
