//! The per-axis delays of an IMU's two triads (docs/physics.md#delay-model): one type
//! for the configured delays, the delays a batch carries, and the delays to compensate.

/// Delays per instrument axis, integer nanoseconds; positive = the sensor reports the
/// past, negative = a lead.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TriadDelays {
    pub accel_delay_ns: [i64; 3],
    pub gyro_delay_ns: [i64; 3],
}

/// A delay outside the accepted range: which triad, which axis (1-based), its value.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DelayOutOfRange {
    pub triad: &'static str,
    pub axis: usize,
    pub value_ns: i64,
}

impl TriadDelays {
    /// The accelerometer delays in seconds.
    pub fn accel_s(&self) -> [f64; 3] {
        self.accel_delay_ns.map(|d| d as f64 * 1e-9)
    }

    /// The gyro delays in seconds.
    pub fn gyro_s(&self) -> [f64; 3] {
        self.gyro_delay_ns.map(|d| d as f64 * 1e-9)
    }

    fn all(&self) -> impl Iterator<Item = i64> + '_ {
        self.accel_delay_ns
            .iter()
            .chain(&self.gyro_delay_ns)
            .copied()
    }

    /// The largest |delay| of the six channels (ns; no overflow for any value).
    pub fn max_abs_ns(&self) -> u64 {
        self.all().map(i64::unsigned_abs).max().unwrap_or(0)
    }

    /// The largest lead (minus the most negative delay, s; 0 without a lead): how far
    /// past a sample's time its channels read the motion.
    pub fn max_lead_s(&self) -> f64 {
        self.all().map(|d| (-(d as f64)) * 1e-9).fold(0.0, f64::max)
    }

    /// The first channel whose |delay| exceeds `max_abs_ns` (checked without
    /// overflow: `i64::MIN` is out of range, not wrapped into it).
    pub fn out_of_range(&self, max_abs_ns: u64) -> Option<DelayOutOfRange> {
        [
            ("accel", &self.accel_delay_ns),
            ("gyro", &self.gyro_delay_ns),
        ]
        .into_iter()
        .find_map(|(triad, d)| {
            d.iter()
                .position(|x| x.unsigned_abs() > max_abs_ns)
                .map(|i| DelayOutOfRange {
                    triad,
                    axis: i + 1,
                    value_ns: d[i],
                })
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seconds_leads_and_range() {
        let d = TriadDelays {
            accel_delay_ns: [1_000_000, 0, -250_000],
            gyro_delay_ns: [0, -2_000, 3_000],
        };
        assert_eq!(d.accel_s(), [1e-3, 0.0, -2.5e-4]);
        assert_eq!(d.max_abs_ns(), 1_000_000);
        assert_eq!(d.max_lead_s(), 2.5e-4);
        assert_eq!(d.out_of_range(1_000_000), None);
        let bad = TriadDelays {
            gyro_delay_ns: [0, i64::MIN, 0],
            ..d
        };
        // i64::MIN has no i64 absolute value: it must be refused, not wrapped.
        assert_eq!(
            bad.out_of_range(1_000_000_000),
            Some(DelayOutOfRange {
                triad: "gyro",
                axis: 2,
                value_ns: i64::MIN
            })
        );
        assert_eq!(TriadDelays::default().max_lead_s(), 0.0);
    }
}
