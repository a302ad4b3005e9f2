//! The truth stream cross-check: every `TruthState` the table publishes compared with
//! the truth evaluated here from the announced plan.

use sinsbench_motion::Plan;
use sinsbench_proto::v1;

/// Cross-check of the table's truth stream against the truth evaluated here from the
/// announced plan: both must describe the same motion.
#[derive(Default)]
pub struct TruthCheck {
    pub messages: u64,
    pub mismatches: u64,
    pub max_angle_dev_rad: f64,
    /// Earliest and latest plan time received (ns), for naming where truth was lost.
    pub first_t_ns: Option<i64>,
    pub last_t_ns: Option<i64>,
    /// Largest step between consecutive messages' plan times (ns) and the time it
    /// followed: a hole in the stream, when truth is lost inside the run.
    pub largest_step_ns: i64,
    pub largest_step_after_ns: i64,
}

impl TruthCheck {
    /// Where the truth received lies among the plan times the table sent
    /// (`0 ..= end_s` at `rate_hz`): the span received and its largest hole, to name
    /// where messages were lost (start, inside or end of the run).
    pub fn describe_span(&self, end_s: f64, rate_hz: f64) -> String {
        let (Some(first), Some(last)) = (self.first_t_ns, self.last_t_ns) else {
            return format!("none received of plan times 0 to {end_s:.3} s");
        };
        let period_ns = if rate_hz > 0.0 { 1e9 / rate_hz } else { 0.0 };
        let mut d = format!(
            "received plan times {:.3} to {:.3} s of 0 to {end_s:.3} s",
            first as f64 * 1e-9,
            last as f64 * 1e-9
        );
        if self.largest_step_ns as f64 > 1.5 * period_ns {
            d += &format!(
                "; largest hole {:.3} s after {:.3} s",
                self.largest_step_ns as f64 * 1e-9,
                self.largest_step_after_ns as f64 * 1e-9
            );
        }
        d
    }

    /// Compares the gimbal angles and the attitude quaternion of `m` with the plan's.
    /// The message carries its time rounded to the nanosecond, so the tolerance is
    /// 1e-12 rad plus the motion over 0.5 ns at the message's own rates (x1.02).
    /// Truth past an open plan's end is held back in `held` for the next revision.
    pub fn check(
        &mut self,
        plan: &Plan,
        open: bool,
        m: v1::TruthState,
        held: &mut Vec<v1::TruthState>,
    ) {
        let t = m.t_ns as f64 * 1e-9;
        if open && t > plan.duration_s() {
            held.push(m);
            return;
        }
        self.messages += 1;
        if let Some(prev) = self.last_t_ns {
            let step = m.t_ns.saturating_sub(prev);
            if step > self.largest_step_ns {
                self.largest_step_ns = step;
                self.largest_step_after_ns = prev;
            }
        }
        self.first_t_ns = Some(self.first_t_ns.map_or(m.t_ns, |f| f.min(m.t_ns)));
        self.last_t_ns = Some(self.last_t_ns.map_or(m.t_ns, |l| l.max(m.t_ns)));
        let truth = plan.truth(t);
        let n = plan.table.axes.len();
        let mut dev: f64 = 0.0;
        let mut ok = m.axis_angle_rad.len() == n && m.axis_rate_rad_s.len() == n;
        if ok {
            for j in 0..n {
                let d = (m.axis_angle_rad[j] - truth.kin.axis[j].angle_rad).abs();
                let tol = 1e-12 * (1.0 + truth.kin.axis[j].angle_rad.abs())
                    + 0.51e-9 * m.axis_rate_rad_s[j].abs();
                ok &= d <= tol;
                dev = dev.max(d);
            }
            let q = nalgebra::UnitQuaternion::from_matrix(&truth.kin.nav_from_body);
            match &m.nav_from_body {
                Some(w) => {
                    let same = ((w.w - q.w).powi(2)
                        + (w.x - q.i).powi(2)
                        + (w.y - q.j).powi(2)
                        + (w.z - q.k).powi(2))
                    .sqrt();
                    let flipped = ((w.w + q.w).powi(2)
                        + (w.x + q.i).powi(2)
                        + (w.y + q.j).powi(2)
                        + (w.z + q.k).powi(2))
                    .sqrt();
                    // |dq| is half the rotation angle between the two attitudes.
                    let d = 2.0 * same.min(flipped);
                    let w_norm = truth.omega_ib_body_rad_s.norm();
                    ok &= d <= 1e-12 + 0.51e-9 * w_norm * 1.02;
                    dev = dev.max(d);
                }
                None => ok = false,
            }
        }
        self.max_angle_dev_rad = self.max_angle_dev_rad.max(dev);
        if !ok {
            self.mismatches += 1;
        }
    }
}

#[cfg(test)]
mod span_tests {
    use super::TruthCheck;

    #[test]
    fn the_span_names_a_hole_inside_the_run_and_a_missing_end() {
        // 100 Hz truth over 0..=2 s: received 0..=1.5 s with 0.70 and 0.71 missing.
        let c = TruthCheck {
            first_t_ns: Some(0),
            last_t_ns: Some(1_500_000_000),
            largest_step_ns: 30_000_000,
            largest_step_after_ns: 690_000_000,
            ..Default::default()
        };
        assert_eq!(
            c.describe_span(2.0, 100.0),
            "received plan times 0.000 to 1.500 s of 0 to 2.000 s; largest hole 0.030 s after 0.690 s"
        );
        // A regular stream has no hole to name; nothing received says so.
        let regular = TruthCheck {
            largest_step_ns: 10_000_000,
            ..c
        };
        assert!(!regular.describe_span(2.0, 100.0).contains("hole"));
        assert!(
            TruthCheck::default()
                .describe_span(2.0, 100.0)
                .starts_with("none received")
        );
    }
}
