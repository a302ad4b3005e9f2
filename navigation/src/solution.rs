//! Scoring of a foreign algorithm's solution stream: each `NavSolution` checked (the
//! field and the limit named on refusal), converted, and scored by the same [`Scorer`]
//! as our own navigator; the stream's statistics (skipped, refused, out of order, lag).

use crate::report::SolutionStats;
use crate::report::{Identity, ImuStats, Report};
use crate::session::{NavOptions, Scorer};
use crate::strapdown::NavState;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use sinsbench_imu::ImuParams;
use sinsbench_motion::Plan;
use sinsbench_proto::v1;
use std::sync::Arc;

/// Largest accepted deviation of a solution quaternion's norm from 1.
pub const QUATERNION_NORM_TOL: f64 = 1e-6;

/// A solution checked and converted: its sample index and the state.
pub fn check_solution(
    m: &v1::NavSolution,
    algorithm: &str,
    rate_hz: u32,
) -> Result<(u64, NavState), String> {
    if m.algorithm != algorithm {
        return Err(format!(
            "algorithm = {:?}: must be the key's {algorithm:?}",
            m.algorithm
        ));
    }
    let k = m.sample_index;
    if k == 0 {
        return Err("sample_index = 0: solutions start at sample 1".into());
    }
    // t_k = k / rate, rounded to the nanosecond (i128: no overflow for any u64 index).
    let clock = sins_core::clock::SampleClock::new(rate_hz);
    let t_ns_exact = i128::from(clock.t_ns(k));
    if (i128::from(m.t_ns) - t_ns_exact).abs() > 1 {
        return Err(format!(
            "t_ns = {}: sample {k} at {rate_hz} Hz is at {t_ns_exact} ns (1 ns allowed)",
            m.t_ns
        ));
    }
    let p = m.position.as_ref().ok_or("position: missing")?;
    let v = m.vel_enu_mps.as_ref().ok_or("vel_enu_mps: missing")?;
    let q = m.nav_from_body.as_ref().ok_or("nav_from_body: missing")?;
    let finite = [
        ("position.latitude_rad", p.latitude_rad),
        ("position.longitude_rad", p.longitude_rad),
        ("position.height_m", p.height_m),
        ("vel_enu_mps.x", v.x),
        ("vel_enu_mps.y", v.y),
        ("vel_enu_mps.z", v.z),
        ("nav_from_body.w", q.w),
        ("nav_from_body.x", q.x),
        ("nav_from_body.y", q.y),
        ("nav_from_body.z", q.z),
    ];
    if let Some((name, x)) = finite.iter().find(|(_, x)| !x.is_finite()) {
        return Err(format!("{name} = {x}: must be finite"));
    }
    if p.latitude_rad.abs() > std::f64::consts::FRAC_PI_2 {
        return Err(format!(
            "position.latitude_rad = {}: must be within +-pi/2",
            p.latitude_rad
        ));
    }
    let norm = (q.w * q.w + q.x * q.x + q.y * q.y + q.z * q.z).sqrt();
    if (norm - 1.0).abs() > QUATERNION_NORM_TOL {
        return Err(format!(
            "nav_from_body: |q| = {norm}: must be 1 within {QUATERNION_NORM_TOL}"
        ));
    }
    Ok((
        k,
        NavState {
            t_s: clock.t_s(k),
            latitude_rad: p.latitude_rad,
            longitude_rad: p.longitude_rad,
            height_m: p.height_m,
            vel_enu_mps: Vector3::new(v.x, v.y, v.z),
            // Taken as sent (bit for bit): a norm within the tolerance is the
            // algorithm's own rounding.
            nav_from_body: UnitQuaternion::new_unchecked(Quaternion::new(q.w, q.x, q.y, q.z)),
        },
    ))
}

/// One algorithm's solution stream being scored.
pub struct Scored {
    pub algorithm: String,
    scorer: Scorer,
    pub rate_hz: u32,
    pub stats: SolutionStats,
    lag_samples_sum: f64,
    lag_wall_sum: f64,
    lag_wall_n: u64,
    max_lag_s: Option<f64>,
}

impl Scored {
    /// Scoring of `algorithm` on `plan` for the IMU described by `imu`.
    pub fn new(
        algorithm: &str,
        plan: Arc<Plan>,
        imu: ImuParams,
        opts: NavOptions,
        max_lag_s: Option<f64>,
    ) -> Self {
        Self {
            algorithm: algorithm.into(),
            rate_hz: imu.rate_hz,
            scorer: Scorer::new(plan, imu, opts),
            stats: SolutionStats::default(),
            lag_samples_sum: 0.0,
            lag_wall_sum: 0.0,
            lag_wall_n: 0,
            max_lag_s,
        }
    }

    /// The sample index `m` will be scored at, if [`Scored::accept`] will score it
    /// (valid, newer than the last scored, within `max_index`).
    pub fn will_score(&self, m: &v1::NavSolution, max_index: u64) -> Option<u64> {
        let (k, _) = check_solution(m, &self.algorithm, self.rate_hz).ok()?;
        (k <= max_index && self.scorer.last_index().is_none_or(|l| k > l)).then_some(k)
    }

    /// Steps the linear model towards sample `k` by at most `max_steps` samples
    /// ([`Scorer::step_linear_towards`]); returns whether it is there.
    pub fn prepare(&mut self, k: u64, max_steps: u64) -> bool {
        self.scorer.step_linear_towards(k, max_steps)
    }

    /// Takes one solution message. `imu_newest` is the newest IMU sample seen so far,
    /// `wall_lag_s` the solution's wall-clock lag (realtime pacing only).
    ///
    /// A solution for a sample past `max_index` (the newest IMU sample and at most one
    /// batch more, within the plan: no navigator can be further ahead) is refused and
    /// counted, so that no message drives the scorer beyond the stream.
    pub fn accept(
        &mut self,
        m: &v1::NavSolution,
        imu_newest: u64,
        max_index: u64,
        wall_lag_s: Option<f64>,
    ) {
        self.stats.received += 1;
        let (k, state) = match check_solution(m, &self.algorithm, self.rate_hz) {
            Ok(x) => x,
            Err(why) => {
                self.refuse(why);
                return;
            }
        };
        if k > max_index {
            self.refuse(format!(
                "sample_index = {k}: ahead of the IMU stream (at most {max_index} now)"
            ));
            return;
        }
        if self.scorer.last_index().is_some_and(|l| k <= l) {
            self.stats.out_of_order += 1;
            return;
        }
        // For a rate stream the start state stands at sample 1 and is already in the
        // scorer; a solution there is scored all the same (its errors are the
        // algorithm's own alignment).
        self.scorer.score(k, &state);
        self.stats.scored += 1;
        self.stats.first_index.get_or_insert(k);
        self.stats.last_index = Some(k);
        let lag = imu_newest.saturating_sub(k);
        self.stats.lag_samples_max = self.stats.lag_samples_max.max(lag);
        self.lag_samples_sum += lag as f64;
        self.stats.lag_samples_mean = self.lag_samples_sum / self.stats.scored as f64;
        if let Some(w) = wall_lag_s {
            self.lag_wall_n += 1;
            self.lag_wall_sum += w;
            self.stats.lag_wall_s_max = Some(self.stats.lag_wall_s_max.map_or(w, |m| m.max(w)));
            self.stats.lag_wall_s_mean = Some(self.lag_wall_sum / self.lag_wall_n as f64);
            if self.max_lag_s.is_some_and(|max| w > max) {
                self.stats.late += 1;
            }
        }
    }

    fn refuse(&mut self, why: String) {
        self.stats.bad_values += 1;
        // The first refusal is kept (the report names it); the service logs it.
        self.stats.first_bad.get_or_insert(why);
    }

    /// Whether every solution up to `last` has been scored.
    pub fn complete_through(&self, last: u64) -> bool {
        self.scorer.last_index().is_some_and(|l| l >= last)
    }

    /// Closes the stream at the IMU's last sample `last`: counts what was skipped.
    pub fn finish(&mut self, last: u64) {
        self.stats.expected_last_index = last;
        let scored_in_range = match self.scorer.last_index() {
            Some(l) if l > last => {
                // Solutions past the IMU's last sample cannot measure anything.
                self.refuse(format!(
                    "sample_index = {l}: past the IMU's last sample {last}"
                ));
                self.stats.scored.saturating_sub(1)
            }
            _ => self.stats.scored,
        };
        self.stats.skipped = last.saturating_sub(scored_in_range);
    }

    /// Why the stream is not good, or `None`.
    pub fn problem(&self, max_lag_s: Option<f64>) -> Option<String> {
        let s = &self.stats;
        if s.scored == 0 {
            return Some(format!(
                "no solution from {} ({} received, {} refused{})",
                self.algorithm,
                s.received,
                s.bad_values,
                s.first_bad
                    .as_ref()
                    .map(|b| format!(": {b}"))
                    .unwrap_or_default()
            ));
        }
        if s.bad_values > 0 {
            return Some(format!(
                "{} solutions from {} refused (first: {})",
                s.bad_values,
                self.algorithm,
                s.first_bad.as_deref().unwrap_or("?")
            ));
        }
        if s.skipped > 0 {
            return Some(format!(
                "{} skipped {} of {} samples{}",
                self.algorithm,
                s.skipped,
                s.expected_last_index,
                if s.gone {
                    " (it disappeared)"
                } else if s.end_of_run {
                    " (its end-of-run came early)"
                } else {
                    ""
                }
            ));
        }
        if s.out_of_order > 0 {
            return Some(format!(
                "{} solutions from {} out of order or repeated",
                s.out_of_order, self.algorithm
            ));
        }
        if s.late > 0 {
            return Some(format!(
                "{} solutions from {} later than {} s",
                s.late,
                self.algorithm,
                max_lag_s.unwrap_or(f64::NAN)
            ));
        }
        None
    }

    /// The scorer's report, with the IMU stream as the evaluator saw it and this
    /// stream's `solution` block (not yet concluded: see [`Report::conclude`]).
    pub fn report(&self, imu: ImuStats, id: &Identity) -> Report {
        let mut r = self.scorer.report(imu, id);
        // Our navigator's settings do not describe a foreign algorithm.
        r.vertical_channel = "external".into();
        r.delays_compensated = false;
        r.solution = Some(self.stats.clone());
        r
    }

    /// The error time series.
    pub fn series(&self) -> &[crate::report::SeriesPoint] {
        self.scorer.series()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn good(k: u64) -> v1::NavSolution {
        v1::NavSolution {
            algorithm: "a".into(),
            sample_index: k,
            t_ns: (k * 1_000_000) as i64,
            position: Some(v1::Site {
                latitude_rad: 0.9,
                longitude_rad: 0.5,
                height_m: 100.0,
            }),
            vel_enu_mps: Some(v1::Vec3::default()),
            nav_from_body: Some(v1::Quaternion {
                w: 1.0,
                ..Default::default()
            }),
        }
    }

    #[test]
    fn a_good_solution_is_taken_bit_for_bit() {
        let (k, s) = check_solution(&good(5), "a", 1000).unwrap();
        assert_eq!(k, 5);
        assert_eq!(s.t_s, 0.005);
        assert_eq!(s.latitude_rad, 0.9);
        assert_eq!(s.nav_from_body.w, 1.0);
    }

    #[test]
    fn bad_values_are_refused_with_the_field_and_the_limit() {
        type Spoil = Box<dyn Fn(&mut v1::NavSolution)>;
        let cases: Vec<(Spoil, &str)> = vec![
            (Box::new(|m| m.algorithm = "b".into()), "algorithm"),
            (Box::new(|m| m.sample_index = 0), "sample_index"),
            (Box::new(|m| m.t_ns += 2), "t_ns"),
            (
                Box::new(|m| m.vel_enu_mps.as_mut().unwrap().y = f64::NAN),
                "vel_enu_mps.y",
            ),
            (
                Box::new(|m| m.position.as_mut().unwrap().latitude_rad = 2.0),
                "latitude_rad",
            ),
            (
                Box::new(|m| m.nav_from_body.as_mut().unwrap().w = 1.00001),
                "|q|",
            ),
            (Box::new(|m| m.position = None), "position: missing"),
        ];
        for (spoil, field) in cases {
            let mut m = good(5);
            spoil(&mut m);
            let e = check_solution(&m, "a", 1000).unwrap_err();
            assert!(e.contains(field), "{e} should name {field}");
        }
        // 1 ns of rounding is allowed (t_k is rounded to the nanosecond on the wire).
        let mut m = good(1);
        m.t_ns = 1_000_001;
        assert!(check_solution(&m, "a", 1000).is_ok());
        // A rate that does not divide 1e9: t_1 at 3 kHz is 333333.33 ns.
        let mut m = good(1);
        m.t_ns = 333_333;
        assert!(check_solution(&m, "a", 3000).is_ok());
    }
}
