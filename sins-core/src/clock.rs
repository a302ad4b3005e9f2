//! Sample index ↔ time: the one clock of the bench (docs/physics.md#time-stamps).
//!
//! Sample `k` of a stream at `rate_hz` has the nominal time `t_k = k / rate_hz`
//! exactly; on the wire it is rounded to the nearest nanosecond (integer arithmetic,
//! no overflow for any `u64` index).

/// The clock of a sample stream.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SampleClock {
    pub rate_hz: u32,
}

impl SampleClock {
    /// A clock at `rate_hz` (> 0; validated where the rate is configured).
    pub fn new(rate_hz: u32) -> Self {
        debug_assert!(rate_hz > 0);
        Self { rate_hz }
    }

    /// The sample interval `h = 1 / rate_hz` (s).
    pub fn interval_s(&self) -> f64 {
        1.0 / f64::from(self.rate_hz)
    }

    /// The nominal time of sample `k` (s), `k / rate_hz` correctly rounded.
    pub fn t_s(&self, k: u64) -> f64 {
        tick_time_s(k, f64::from(self.rate_hz))
    }

    /// The nominal time of sample `k` rounded to the nearest nanosecond.
    pub fn t_ns(&self, k: u64) -> i64 {
        let r = u128::from(self.rate_hz);
        let ns = (u128::from(k) * 1_000_000_000 + r / 2) / r;
        i64::try_from(ns).unwrap_or(i64::MAX)
    }

    /// The index of the last sample whose nominal time is at or before `t_s` (a
    /// nanosecond of slack absorbs the rounding of `t_s` itself; 0 for `t_s <= 0`).
    pub fn last_index_at(&self, t_s: f64) -> u64 {
        (t_s * f64::from(self.rate_hz) + 1e-9).floor().max(0.0) as u64
    }
}

/// The time of tick `k` of a stream at a rate that need not be whole (the table's
/// truth stream at `truth_rate_hz`): `k / rate_hz`, one correctly rounded division, as
/// [`SampleClock::t_s`] (never `k * (1 / rate_hz)`, which is an ulp off for some `k`).
pub fn tick_time_s(k: u64, rate_hz: f64) -> f64 {
    k as f64 / rate_hz
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn reference_values() {
        let c = SampleClock::new(3000);
        // 1/3000 s = 333333.33 ns: rounds down; 2/3000 s = 666666.67 ns: rounds up.
        assert_eq!(c.t_ns(1), 333_333);
        assert_eq!(c.t_ns(2), 666_667);
        assert_eq!(c.t_ns(3000), 1_000_000_000);
        assert_eq!(c.last_index_at(1.0), 3000);
        assert_eq!(c.last_index_at(-1.0), 0);
        assert_eq!(SampleClock::new(2000).t_ns(u64::MAX), i64::MAX);
    }

    proptest! {
        /// Time and index round-trip: the last sample at or before t_k is k, and the
        /// nanosecond stamp is within half a nanosecond of k / rate. The slack of
        /// `last_index_at` is 1e-9 of a sample, so the round trip holds while the
        /// rounding of `k / rate` (k * 1.1e-16 samples) stays below it: k < 1e7, ten
        /// times the index of a 1 h run at 2 kHz.
        #[test]
        fn index_and_time_round_trip(k in 0u64..10_000_000, rate in 1u32..100_000) {
            let c = SampleClock::new(rate);
            prop_assert_eq!(c.last_index_at(c.t_s(k)), k);
            let exact_ns = k as f64 * 1e9 / f64::from(rate);
            prop_assert!((c.t_ns(k) as f64 - exact_ns).abs() <= 0.5 + exact_ns * 1e-15);
        }
    }
}
