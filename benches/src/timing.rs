//! Per-item time of a [`crate::workloads::Work`], as `perf-report` measures it:
//! the median over repeated runs (a run preempted by the machine's other work lands in
//! the tail, not in the figure).
use crate::workloads::Work;
use std::time::{Duration, Instant};

/// Runs `work` until `budget` has passed (at least 5 runs after one warm-up run, at
/// most 10 000) and returns the median time per item in nanoseconds.
pub fn median_ns_per_item(work: &mut dyn Work, budget: Duration) -> f64 {
    let items = work.items().max(1) as f64;
    work.run_timed();
    let t0 = Instant::now();
    let mut per_item = Vec::new();
    while per_item.len() < 10_000 && (per_item.len() < 5 || t0.elapsed() < budget) {
        per_item.push(work.run_timed().as_secs_f64() * 1e9 / items);
    }
    median(&mut per_item)
}

/// The median of `v` (sorted in place); NaN when empty.
pub fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// The machine's own timer paced at `rate_hz` for `duration`: each tick sleeps until
/// its deadline (`std::thread::sleep`, nothing else) and records how late it woke.
/// Returns the lateness of every tick in microseconds.
pub fn pacing_lateness_us(rate_hz: u32, duration: Duration) -> Vec<f64> {
    let period = Duration::from_secs(1) / rate_hz.max(1);
    let ticks = (duration.as_secs_f64() * f64::from(rate_hz)).ceil() as u64;
    let start = Instant::now();
    let mut late = Vec::with_capacity(usize::try_from(ticks).unwrap_or(0));
    let mut deadline = start;
    for _ in 0..ticks {
        deadline += period;
        let now = Instant::now();
        if deadline > now {
            std::thread::sleep(deadline - now);
        }
        late.push(deadline.elapsed().as_secs_f64() * 1e6);
    }
    late
}

/// The `q` quantile (0..=1) of `v` (sorted in place), by the nearest rank; NaN when
/// empty.
pub fn quantile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let rank = (q.clamp(0.0, 1.0) * v.len() as f64).ceil() as usize;
    v[rank.clamp(1, v.len()) - 1]
}
