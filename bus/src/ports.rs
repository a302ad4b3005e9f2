//! Free TCP ports on 127.0.0.1 for processes that are started with a fixed `--listen`
//! endpoint (the localhost mesh of the launcher and the tests).
//!
//! Binding port 0, reading the port and closing the socket is racy when many runs start
//! at once: until the service binds that port itself, any *outgoing* connection on the
//! machine may take it as its ephemeral source port (a sweep of twelve runs makes
//! hundreds of such connections), and the service then fails to listen. Ports handed out
//! here come from outside the kernel's ephemeral range (`ip_local_port_range`), which
//! only explicit binds use, and a process never hands out the same port twice; processes
//! start at different points of the window (from their pid), so two launchers on one
//! machine do not walk the same ports either.

use std::net::TcpListener;
use std::sync::atomic::{AtomicU32, Ordering};

/// The window `[lo, hi)` used when the ephemeral range cannot be read (Linux's default
/// ephemeral range starts at 32768).
const FALLBACK: (u32, u32) = (20_000, 32_768);

/// The lowest port we hand out (below it lie well-known and registered services).
const FLOOR: u32 = 10_000;

/// The kernel's ephemeral range, `(first, last)` inclusive, where it can be read.
pub fn ephemeral_range() -> Option<(u32, u32)> {
    let text = std::fs::read_to_string("/proc/sys/net/ipv4/ip_local_port_range").ok()?;
    let mut it = text.split_whitespace().map(|s| s.parse::<u32>().ok());
    Some((it.next()??, it.next()??))
}

/// The window of ports outside the ephemeral range, `[lo, hi)`.
fn window() -> (u32, u32) {
    match ephemeral_range() {
        Some((first, _)) if first >= FLOOR + 1000 => (FLOOR, first),
        Some((_, last)) if last + 1000 < 65_536 => (last + 1, 65_536),
        _ => FALLBACK,
    }
}

static NEXT: AtomicU32 = AtomicU32::new(u32::MAX);

/// The error when no port of the window could be bound.
#[derive(Debug, thiserror::Error)]
#[error("no free local TCP port in {lo}..{hi} (outside the ephemeral range) after {tried} tries")]
pub struct NoFreePort {
    pub lo: u32,
    pub hi: u32,
    pub tried: u32,
}

/// A TCP port on 127.0.0.1 that is free now, is outside the ephemeral range and has not
/// been handed out before by this process.
pub fn free_local_port() -> Result<u16, NoFreePort> {
    let (lo, hi) = window();
    let span = hi - lo;
    // Start at a pid-dependent point of the window (once per process).
    let start = (std::process::id().wrapping_mul(7919)) % span;
    let _ = NEXT.compare_exchange(u32::MAX, start, Ordering::Relaxed, Ordering::Relaxed);
    let tries = span.min(4096);
    for _ in 0..tries {
        let k = NEXT.fetch_add(1, Ordering::Relaxed) % span;
        let port = (lo + k) as u16;
        if TcpListener::bind(("127.0.0.1", port)).is_ok() {
            return Ok(port);
        }
    }
    Err(NoFreePort {
        lo,
        hi,
        tried: tries,
    })
}
