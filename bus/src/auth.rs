//! Authenticated streams with a run key (docs/protocol.md, "Run keys"): every message
//! a service sends with its session id (the stream messages, the stream positions)
//! carries, after the id, an HMAC-SHA256 tag over the key expression, the id and the
//! payload; a receiver that holds the run key takes the id only with a valid tag, so
//! a message without one is foreign whatever id it copies. The driver signs and
//! verifies; the cores see only the id, or a source that names the missing tag.

use hmac::{Hmac, Mac};
use sha2::Sha256;
use std::path::Path;
use std::sync::OnceLock;

/// The shortest and the longest run key (bytes of its file).
pub const KEY_BYTES: (usize, usize) = (16, 1024);

/// The tag's length (bytes; twice that in hex in the attachment).
const TAG_BYTES: usize = 32;

/// A run key: the secret every process of a run holds.
#[derive(Clone, PartialEq, Eq)]
pub struct RunKey {
    key: Vec<u8>,
}

impl std::fmt::Debug for RunKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "RunKey({} bytes)", self.key.len())
    }
}

/// A run key file that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum KeyError {
    #[error("--auth-key {path}: {message}")]
    File { path: String, message: String },
}

impl RunKey {
    /// The key from raw bytes, bounded by [`KEY_BYTES`].
    pub fn new(key: Vec<u8>) -> Result<Self, String> {
        let (lo, hi) = KEY_BYTES;
        if !(lo..=hi).contains(&key.len()) {
            return Err(format!(
                "{} bytes: a run key must have {lo} to {hi} bytes",
                key.len()
            ));
        }
        Ok(Self { key })
    }

    /// The key in file `path` (its bytes, a trailing newline removed).
    pub fn load(path: &Path) -> Result<Self, KeyError> {
        let err = |message: String| KeyError::File {
            path: path.display().to_string(),
            message,
        };
        let meta = std::fs::metadata(path).map_err(|e| err(e.to_string()))?;
        if meta.len() > KEY_BYTES.1 as u64 + 2 {
            return Err(err(format!(
                "{} bytes: a run key must have at most {} bytes",
                meta.len(),
                KEY_BYTES.1
            )));
        }
        let mut key = std::fs::read(path).map_err(|e| err(e.to_string()))?;
        while key.last().is_some_and(|b| *b == b'\n' || *b == b'\r') {
            key.pop();
        }
        Self::new(key).map_err(err)
    }

    fn mac(&self, key_expr: &str, id: &[u8], payload: &[u8]) -> Hmac<Sha256> {
        let mut m = Hmac::<Sha256>::new_from_slice(&self.key).expect("HMAC takes any key");
        // Length-prefixed: no two (key, id, payload) triples give the same input.
        for part in [key_expr.as_bytes(), id, payload] {
            m.update(&(part.len() as u64).to_le_bytes());
            m.update(part);
        }
        m
    }

    /// The attachment of a message on `key_expr` from session `id`: `id:tag`.
    pub fn sign(&self, key_expr: &str, id: &[u8], payload: &[u8]) -> Vec<u8> {
        let tag = self.mac(key_expr, id, payload).finalize().into_bytes();
        let mut out = Vec::with_capacity(id.len() + 1 + 2 * TAG_BYTES);
        out.extend_from_slice(id);
        out.push(b':');
        const HEX: &[u8; 16] = b"0123456789abcdef";
        for b in tag {
            out.push(HEX[usize::from(b >> 4)]);
            out.push(HEX[usize::from(b & 15)]);
        }
        out
    }

    /// The session id of `attachment` if its tag is valid for `payload` on
    /// `key_expr`; otherwise the source as the consumer should see it (the claimed id
    /// and that its tag is missing or wrong: never the id alone).
    pub fn verify(
        &self,
        key_expr: &str,
        attachment: &[u8],
        payload: &[u8],
    ) -> Result<Vec<u8>, Vec<u8>> {
        let bad = |id: &[u8], why: &str| {
            let mut s = String::from_utf8_lossy(id).into_owned();
            s.push_str(&format!(" ({why})"));
            Err(s.into_bytes())
        };
        let Some(colon) = attachment.iter().rposition(|b| *b == b':') else {
            return bad(attachment, "no run-key tag");
        };
        let (id, hex) = (&attachment[..colon], &attachment[colon + 1..]);
        let Some(tag) = unhex(hex) else {
            return bad(id, "a malformed run-key tag");
        };
        match self.mac(key_expr, id, payload).verify_slice(&tag) {
            Ok(()) => Ok(id.to_vec()),
            Err(_) => bad(id, "a wrong run-key tag"),
        }
    }
}

fn unhex(hex: &[u8]) -> Option<Vec<u8>> {
    if hex.len() != 2 * TAG_BYTES {
        return None;
    }
    hex.chunks(2)
        .map(|c| u8::from_str_radix(std::str::from_utf8(c).ok()?, 16).ok())
        .collect()
}

static RUN_KEY: OnceLock<RunKey> = OnceLock::new();

/// Sets this process's run key (once, from `--auth-key`, before the session opens).
pub fn set_run_key(key: RunKey) -> Result<(), String> {
    RUN_KEY
        .set(key)
        .map_err(|_| "a run key is already set for this process".to_string())
}

/// The attachment of a message on `key_expr` from session `id`: signed with this
/// process's run key when it has one ([`RunKey::sign`]), the id alone otherwise.
pub fn attachment(key_expr: &str, id: &[u8], payload: &[u8]) -> Vec<u8> {
    match run_key() {
        Some(k) => k.sign(key_expr, id, payload),
        None => id.to_vec(),
    }
}

/// This process's run key, if it has one.
pub fn run_key() -> Option<&'static RunKey> {
    RUN_KEY.get()
}
