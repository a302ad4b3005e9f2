//! The latency of samples in real time: from a sample's wall-clock instant (the plan's
//! start plus the sample's nominal time) to its arrival, as a fixed-memory histogram
//! with 1 µs bins up to [`MAX_TRACKED_US`] (larger ones counted apart).

use serde::{Deserialize, Serialize};

/// The largest latency binned at 1 µs (µs); larger ones go to one overflow count.
pub const MAX_TRACKED_US: usize = 100_000;

/// What a run's latencies were (µs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LatencyStats {
    /// Samples measured.
    pub samples: u64,
    pub mean_us: f64,
    pub p50_us: f64,
    pub p90_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
    /// Samples later than 1 ms and than 5 ms.
    pub over_1ms: u64,
    pub over_5ms: u64,
    /// Samples that arrived before their instant (a clock step, or a clock skew
    /// between hosts), counted here and not in the percentiles.
    pub early: u64,
}

/// The histogram being filled.
#[derive(Clone, Debug)]
pub struct LatencyHistogram {
    bins: Vec<u64>,
    overflow: u64,
    early: u64,
    count: u64,
    sum_us: f64,
    max_us: f64,
    over_1ms: u64,
    over_5ms: u64,
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self {
            bins: vec![0; MAX_TRACKED_US + 1],
            overflow: 0,
            early: 0,
            count: 0,
            sum_us: 0.0,
            max_us: 0.0,
            over_1ms: 0,
            over_5ms: 0,
        }
    }
}

impl LatencyHistogram {
    /// One sample that arrived `latency_ns` after its instant.
    pub fn record_ns(&mut self, latency_ns: i64) {
        if latency_ns < 0 {
            self.early += 1;
            return;
        }
        let us = latency_ns as f64 * 1e-3;
        self.count += 1;
        self.sum_us += us;
        self.max_us = self.max_us.max(us);
        self.over_1ms += u64::from(us > 1_000.0);
        self.over_5ms += u64::from(us > 5_000.0);
        match self.bins.get_mut(us as usize) {
            Some(b) => *b += 1,
            None => self.overflow += 1,
        }
    }

    /// The `q`-quantile (upper edge of its 1 µs bin; the maximum when it lies in the
    /// overflow).
    fn quantile_us(&self, q: f64) -> f64 {
        let rank = ((q * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (us, n) in self.bins.iter().enumerate() {
            seen += n;
            if seen >= rank {
                return (us + 1) as f64;
            }
        }
        self.max_us
    }

    /// The statistics, or `None` before any sample.
    pub fn stats(&self) -> Option<LatencyStats> {
        (self.count > 0).then(|| LatencyStats {
            samples: self.count,
            mean_us: self.sum_us / self.count as f64,
            p50_us: self.quantile_us(0.5),
            p90_us: self.quantile_us(0.9),
            p99_us: self.quantile_us(0.99),
            p999_us: self.quantile_us(0.999),
            max_us: self.max_us,
            over_1ms: self.over_1ms,
            over_5ms: self.over_5ms,
            early: self.early,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_of_a_known_distribution() {
        // 1000 samples at 1.5, 2.5, ..., 1000.5 µs, and one of 200 ms: 1001 in all.
        // The q-quantile is the sample of rank ceil(q 1001), reported as the upper
        // edge of its 1 µs bin: rank 501 is 501.5 µs, in bin 501, reported as 502.
        let mut h = LatencyHistogram::default();
        for us in 1..=1000i64 {
            h.record_ns(us * 1000 + 500);
        }
        h.record_ns(-5);
        h.record_ns(200_000_000);
        let s = h.stats().unwrap();
        assert_eq!(s.samples, 1001);
        assert_eq!(s.early, 1);
        assert_eq!(s.p50_us, 502.0);
        assert_eq!(s.p99_us, 992.0);
        assert_eq!(s.over_1ms, 2);
        assert_eq!(s.over_5ms, 1);
        assert_eq!(s.max_us, 200_000.0);
        assert!(LatencyHistogram::default().stats().is_none());
    }
}
