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
}

impl TruthCheck {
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
