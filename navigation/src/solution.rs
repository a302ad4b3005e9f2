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

/// How a ROS 2 navigator's `nav_msgs/msg/Odometry` is read (docs/protocol.md#ros2):
/// the pose in a local east-north-up frame whose origin is the table's site, the twist
/// in the body (instrument) axes, each frame by its name; the stamp on the IMU's clock.
#[derive(Clone, Debug, PartialEq)]
pub struct OdometryFrames {
    /// `header.frame_id` expected: the local ENU frame at the site.
    pub world_frame: String,
    /// `child_frame_id` expected: the IMU's instrument axes.
    pub body_frame: String,
}

/// The largest position accepted in an `Odometry` pose (m from the site): a
/// navigator further off than an Earth radius has no meaningful error.
pub const MAX_ODOMETRY_OFFSET_M: f64 = 1e7;

/// A ROS 2 `nav_msgs/msg/Odometry` as the [`v1::NavSolution`] it states, for
/// [`check_solution`] and the scorer (docs/protocol.md#ros2):
/// - the stamp is the sample's nominal time on the IMU's ROS 2 clock: `origin_ns` (plan
///   time 0 on the Unix clock in realtime pacing, else 0) + `t_k`, within 1 ns;
/// - the pose's position is in the local ENU frame at `site`, converted to the geodetic
///   point exactly (docs/physics.md#local-enu); its orientation is `nav_from_body`;
/// - the twist's linear velocity is in the body axes (ROS's convention for
///   `Odometry`), rotated into ENU by the message's own orientation. The angular twist
///   and the covariances are not scored.
///
/// Refusals name the message's field and the limit.
pub fn solution_from_odometry(
    m: &sinsbench_proto::ros2::Odometry,
    algorithm: &str,
    site: &sinsbench_motion::table::Site,
    origin_ns: i64,
    rate_hz: u32,
    frames: &OdometryFrames,
) -> Result<v1::NavSolution, String> {
    if m.header.frame_id != frames.world_frame {
        return Err(format!(
            "header.frame_id = {:?}: the pose must be in {:?} (the local ENU frame at the site)",
            m.header.frame_id, frames.world_frame
        ));
    }
    if m.child_frame_id != frames.body_frame {
        return Err(format!(
            "child_frame_id = {:?}: the twist must be in {:?} (the IMU's axes)",
            m.child_frame_id, frames.body_frame
        ));
    }
    let st = m.header.stamp;
    if st.sec < 0 || st.nanosec >= 1_000_000_000 {
        return Err(format!(
            "header.stamp = {} s {} ns: seconds must be >= 0 and nanoseconds < 1e9",
            st.sec, st.nanosec
        ));
    }
    let stamp_ns = i64::from(st.sec) * 1_000_000_000 + i64::from(st.nanosec);
    let t_ns = stamp_ns
        .checked_sub(origin_ns)
        .filter(|t| *t > 0)
        .ok_or_else(|| {
            format!("header.stamp = {stamp_ns} ns: must be after plan time 0 ({origin_ns} ns)")
        })?;
    // The nearest sample (i128: exact for any stamp and rate).
    let r = i128::from(rate_hz);
    let k = (i128::from(t_ns) * r + 500_000_000) / 1_000_000_000;
    let k = u64::try_from(k).map_err(|_| format!("header.stamp = {stamp_ns} ns: out of range"))?;
    let t_k_ns = sins_core::clock::SampleClock::new(rate_hz).t_ns(k);
    if (t_ns - t_k_ns).abs() > 1 {
        return Err(format!(
            "header.stamp = {stamp_ns} ns: plan time {t_ns} ns is no sample time at {rate_hz} Hz \
             (the nearest, sample {k}, is at {t_k_ns} ns; 1 ns allowed)"
        ));
    }
    let p = &m.pose.position;
    let q = &m.pose.orientation;
    let v = &m.twist_linear;
    let finite = [
        ("pose.pose.position.x", p.x),
        ("pose.pose.position.y", p.y),
        ("pose.pose.position.z", p.z),
        ("pose.pose.orientation.x", q.x),
        ("pose.pose.orientation.y", q.y),
        ("pose.pose.orientation.z", q.z),
        ("pose.pose.orientation.w", q.w),
        ("twist.twist.linear.x", v.x),
        ("twist.twist.linear.y", v.y),
        ("twist.twist.linear.z", v.z),
    ];
    if let Some((name, x)) = finite.iter().find(|(_, x)| !x.is_finite()) {
        return Err(format!("{name} = {x}: must be finite"));
    }
    let enu_m = Vector3::new(p.x, p.y, p.z);
    if enu_m.norm() > MAX_ODOMETRY_OFFSET_M {
        return Err(format!(
            "pose.pose.position: {:.3e} m from the site: at most {MAX_ODOMETRY_OFFSET_M:e}",
            enu_m.norm()
        ));
    }
    let quat = Quaternion::new(q.w, q.x, q.y, q.z);
    if (quat.norm() - 1.0).abs() > QUATERNION_NORM_TOL {
        return Err(format!(
            "pose.pose.orientation: |q| = {}: must be 1 within {QUATERNION_NORM_TOL}",
            quat.norm()
        ));
    }
    let (lat, lon, h) = sins_core::earth::geodetic_from_local_enu(
        site.latitude_rad,
        site.longitude_rad,
        site.height_m,
        &enu_m,
    );
    let vel_enu = UnitQuaternion::from_quaternion(quat) * Vector3::new(v.x, v.y, v.z);
    Ok(v1::NavSolution {
        algorithm: algorithm.to_string(),
        sample_index: k,
        t_ns: t_k_ns,
        position: Some(v1::Site {
            latitude_rad: lat,
            longitude_rad: lon,
            height_m: h,
        }),
        vel_enu_mps: Some(v1::Vec3 {
            x: vel_enu.x,
            y: vel_enu.y,
            z: vel_enu.z,
        }),
        nav_from_body: Some(v1::Quaternion {
            w: q.w,
            x: q.x,
            y: q.y,
            z: q.z,
        }),
    })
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

    /// Takes one message that could not be read as a solution (its decoding failed):
    /// received and refused, `why` kept if it is the first refusal.
    pub fn refuse_message(&mut self, why: String) {
        self.stats.received += 1;
        self.refuse(why);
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

    fn odometry(stamp_ns: i64) -> sinsbench_proto::ros2::Odometry {
        use sinsbench_proto::ros2 as r;
        // Heading 90° (body x to north): q = (cos 45°, 0, 0, sin 45°).
        let h = std::f64::consts::FRAC_1_SQRT_2;
        r::Odometry {
            header: r::Header {
                stamp: r::Time::from_ns(stamp_ns),
                frame_id: "enu".into(),
            },
            child_frame_id: "imu".into(),
            pose: r::Pose {
                position: r::Vector3 {
                    x: 0.0,
                    y: 1000.0,
                    z: 0.0,
                },
                orientation: r::Quaternion {
                    x: 0.0,
                    y: 0.0,
                    z: h,
                    w: h,
                },
            },
            twist_linear: r::Vector3 {
                x: 2.0,
                y: 0.0,
                z: 0.0,
            },
            ..Default::default()
        }
    }

    fn frames() -> OdometryFrames {
        OdometryFrames {
            world_frame: "enu".into(),
            body_frame: "imu".into(),
        }
    }

    const SITE: sinsbench_motion::table::Site = sinsbench_motion::table::Site {
        latitude_rad: 0.9,
        longitude_rad: 0.5,
        height_m: 100.0,
    };

    #[test]
    fn an_odometry_message_states_the_solution_it_means() {
        // docs/protocol.md#ros2: stamp = origin + t_k; the pose in the site's ENU frame
        // (1000 m north: the latitude grows by the flat-Earth step 1000 / (M + h),
        // docs/physics.md#local-enu, but for the meridian radius' change over the step,
        // 3 e² sin lat cos lat Δlat / 2 ≈ 8e-7 relative: 1e-5 bounds it); the twist in the body axes (body
        // x points north at heading 90°, so 2 m/s along x is 2 m/s north, to rounding).
        let origin = 1_700_000_000_000_000_000;
        let m = solution_from_odometry(
            &odometry(origin + 5_000_000),
            "a",
            &SITE,
            origin,
            1000,
            &frames(),
        )
        .unwrap();
        assert_eq!((m.sample_index, m.t_ns), (5, 5_000_000));
        let p = m.position.unwrap();
        let dlat = (p.latitude_rad - SITE.latitude_rad)
            * (sins_core::earth::meridian_radius_m(SITE.latitude_rad) + SITE.height_m);
        assert!((dlat / 1000.0 - 1.0).abs() < 1e-5, "{dlat}");
        let v = m.vel_enu_mps.unwrap();
        assert!(v.x.abs() < 1e-15 && (v.y - 2.0).abs() < 1e-15 && v.z.abs() < 1e-15);
        let (k, st) = check_solution(&m, "a", 1000).unwrap();
        assert_eq!(k, 5);
        assert_eq!(st.nav_from_body.k, std::f64::consts::FRAC_1_SQRT_2);
    }

    #[test]
    fn bad_odometry_is_refused_with_the_field_and_the_limit() {
        type Spoil = Box<dyn Fn(&mut sinsbench_proto::ros2::Odometry)>;
        let cases: Vec<(Spoil, &str)> = vec![
            (
                Box::new(|m| m.header.frame_id = "map".into()),
                "header.frame_id",
            ),
            (
                Box::new(|m| m.child_frame_id = "base_link".into()),
                "child_frame_id",
            ),
            (Box::new(|m| m.header.stamp.nanosec += 2), "no sample time"),
            (Box::new(|m| m.header.stamp.sec = -1), "header.stamp"),
            (
                Box::new(|m| m.header.stamp.nanosec = 1_000_000_000),
                "< 1e9",
            ),
            (
                Box::new(|m| m.pose.position.x = f64::NAN),
                "pose.pose.position.x",
            ),
            (Box::new(|m| m.pose.position.y = 2e7), "at most"),
            (Box::new(|m| m.pose.orientation.w = 0.8), "|q|"),
            (
                Box::new(|m| m.twist_linear.z = f64::INFINITY),
                "twist.twist.linear.z",
            ),
        ];
        for (spoil, field) in cases {
            let mut m = odometry(5_000_000);
            spoil(&mut m);
            let e = solution_from_odometry(&m, "a", &SITE, 0, 1000, &frames()).unwrap_err();
            assert!(e.contains(field), "{field}: {e}");
        }
        // Before plan time 0 on a realtime clock.
        let e =
            solution_from_odometry(&odometry(5_000_000), "a", &SITE, 6_000_000, 1000, &frames())
                .unwrap_err();
        assert!(e.contains("after plan time 0"), "{e}");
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
