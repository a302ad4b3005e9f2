//! Wire conversions of the table's plan, segments and truth (`sinsbench.v1`): encoding
//! is infallible; decoding (`TryFrom`) validates every value and re-checks the plan
//! against the table's limits.

use crate::Truth;
use crate::plan::{Plan, SegmentKind, SegmentSpec};
use crate::profile::Profile;
use crate::table::{AxisLimits, GimbalAxis, Site, Table};
use nalgebra::{Matrix3, Vector3};
use sinsbench_proto::v1;
use sinsbench_proto::wire::{WireError, bad, finite, to_vec3, vec3};

/// The largest rocking phase a message may carry (rad): one turn either way.
pub const MAX_ROCKING_PHASE_RAD: f64 = std::f64::consts::TAU;

fn profile_to_wire(p: &Profile) -> v1::AxisProfile {
    use v1::axis_profile::Profile as P;
    let profile = match *p {
        Profile::Hold { duration_s } => P::Hold(v1::Hold { duration_s }),
        Profile::Slew {
            peak_rate_rad_s,
            ramp_s,
            cruise_s,
        } => P::Slew(v1::Slew {
            peak_rate_rad_s,
            ramp_s,
            cruise_s,
        }),
        Profile::Rocking {
            amplitude_rad,
            omega_rad_s,
            ramp_s,
            duration_s,
            phase_rad,
        } => P::Rocking(v1::Rocking {
            amplitude_rad,
            angular_frequency_rad_s: omega_rad_s,
            ramp_s,
            duration_s,
            phase_rad,
        }),
    };
    v1::AxisProfile {
        profile: Some(profile),
    }
}

fn profile_from_wire(p: &v1::AxisProfile, field: &str) -> Result<Profile, WireError> {
    use v1::axis_profile::Profile as P;
    const M: &str = "MotionSegment";
    let nonneg = |name: &str, v: f64| -> Result<f64, WireError> {
        if v.is_finite() && v >= 0.0 {
            Ok(v)
        } else {
            Err(bad(
                M,
                format!("{field}.{name}"),
                format!("must be finite and >= 0, got {v}"),
            ))
        }
    };
    let positive = |name: &str, v: f64| -> Result<f64, WireError> {
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err(bad(
                M,
                format!("{field}.{name}"),
                format!("must be finite and > 0, got {v}"),
            ))
        }
    };
    match &p.profile {
        None => Err(bad(M, field, "no profile")),
        Some(P::Hold(h)) => Ok(Profile::Hold {
            duration_s: nonneg("duration_s", h.duration_s)?,
        }),
        Some(P::Slew(s)) => Ok(Profile::Slew {
            peak_rate_rad_s: finite(M, &format!("{field}.peak_rate_rad_s"), s.peak_rate_rad_s)?,
            ramp_s: positive("ramp_s", s.ramp_s)?,
            cruise_s: nonneg("cruise_s", s.cruise_s)?,
        }),
        Some(P::Rocking(r)) => {
            let ramp = nonneg("ramp_s", r.ramp_s)?;
            let d = positive("duration_s", r.duration_s)?;
            if 2.0 * ramp > d {
                return Err(bad(
                    M,
                    format!("{field}.ramp_s"),
                    "two ramps exceed the duration",
                ));
            }
            let phase = finite(M, &format!("{field}.phase_rad"), r.phase_rad)?;
            if phase.abs() > MAX_ROCKING_PHASE_RAD {
                return Err(bad(
                    M,
                    format!("{field}.phase_rad"),
                    format!("|phase| must be at most {MAX_ROCKING_PHASE_RAD} rad (2 pi)"),
                ));
            }
            if ramp == 0.0 && phase != 0.0 {
                return Err(bad(
                    M,
                    format!("{field}.phase_rad"),
                    "a rocking without ramps must start at phase 0 (the angle may not jump)",
                ));
            }
            Ok(Profile::Rocking {
                amplitude_rad: finite(M, &format!("{field}.amplitude_rad"), r.amplitude_rad)?,
                omega_rad_s: positive("angular_frequency_rad_s", r.angular_frequency_rad_s)?,
                ramp_s: ramp,
                duration_s: d,
                phase_rad: phase,
            })
        }
    }
}

/// The announcement of segment `index` of `plan`.
pub fn segment_to_wire(plan: &Plan, index: usize) -> v1::MotionSegment {
    let s = &plan.segments[index];
    v1::MotionSegment {
        index: index as u32,
        kind: s.kind.name().to_string(),
        label: s.label.clone(),
        start_s: s.start_s,
        duration_s: s.duration_s,
        start_ns: sins_core::units::s_to_ns(s.start_s),
        duration_ns: sins_core::units::s_to_ns(s.duration_s),
        profiles: s.profiles.iter().map(profile_to_wire).collect(),
    }
}

/// A segment announcement back to a spec (to append to a plan).
pub fn segment_from_wire(m: &v1::MotionSegment) -> Result<SegmentSpec, WireError> {
    let kind = SegmentKind::from_name(&m.kind).ok_or_else(|| {
        bad(
            "MotionSegment",
            "kind",
            format!("unknown kind {:?}", m.kind),
        )
    })?;
    let profiles = m
        .profiles
        .iter()
        .enumerate()
        .map(|(j, p)| profile_from_wire(p, &format!("profiles[{j}]")))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(SegmentSpec {
        kind,
        label: m.label.clone(),
        profiles,
    })
}

fn table_to_wire(t: &Table) -> v1::TableSetup {
    let lim = |x: Option<f64>| x.unwrap_or(0.0);
    v1::TableSetup {
        site: Some(v1::Site {
            latitude_rad: t.site.latitude_rad,
            longitude_rad: t.site.longitude_rad,
            height_m: t.site.height_m,
        }),
        axes: t
            .axes
            .iter()
            .map(|a| v1::GimbalAxis {
                name: a.name.clone(),
                direction_parent: Some(to_vec3(a.direction_parent.into())),
                min_angle_rad: a.limits.angle_range_rad.map_or(0.0, |r| r.0),
                max_angle_rad: a.limits.angle_range_rad.map_or(0.0, |r| r.1),
                max_rate_rad_s: lim(a.limits.max_rate_rad_s),
                max_accel_rad_s2: lim(a.limits.max_accel_rad_s2),
                initial_angle_rad: a.initial_angle_rad,
            })
            .collect(),
        inner_from_body_rows: (0..9).map(|i| t.inner_from_body[(i / 3, i % 3)]).collect(),
        lever_arm_body_m: Some(to_vec3(t.lever_arm_body_m.into())),
        accel_axis_offset_body_m: t
            .accel_axis_offset_body_m
            .map(|o| o.iter().map(|v| to_vec3((*v).into())).collect())
            .unwrap_or_default(),
        gravity_mps2: t.gravity_mps2,
    }
}

/// The largest initial gimbal angle a plan message may give (rad): far beyond any
/// accumulated rotation of the longest plan, small enough for exact trigonometry.
const MAX_INITIAL_ANGLE_RAD: f64 = 1e9;

fn table_from_wire(s: &v1::TableSetup) -> Result<Table, WireError> {
    const M: &str = "TablePlan.setup";
    let site = s.site.as_ref().ok_or_else(|| bad(M, "site", "missing"))?;
    let lat = finite(M, "site.latitude_rad", site.latitude_rad)?;
    if lat.abs() > std::f64::consts::FRAC_PI_2 {
        return Err(bad(
            M,
            "site.latitude_rad",
            format!("outside [-pi/2, pi/2]: {lat}"),
        ));
    }
    // The same bounds as a scenario's [site] and [table] (motion::config).
    let within = |field: &str, v: f64, lo: f64, hi: f64| -> Result<f64, WireError> {
        if (lo..=hi).contains(&v) {
            Ok(v)
        } else {
            Err(bad(M, field, format!("must be in [{lo}, {hi}], got {v}")))
        }
    };
    let site = Site {
        latitude_rad: lat,
        longitude_rad: within(
            "site.longitude_rad",
            site.longitude_rad,
            -std::f64::consts::PI,
            std::f64::consts::TAU,
        )?,
        height_m: within("site.height_m", site.height_m, -11_000.0, 50_000.0)?,
    };
    if s.axes.is_empty() || s.axes.len() > 3 {
        return Err(bad(M, "axes", format!("1 to 3 axes, got {}", s.axes.len())));
    }
    let mut axes = Vec::new();
    for (i, a) in s.axes.iter().enumerate() {
        let f = |n: &str| format!("axes[{i}].{n}");
        let d = Vector3::from(vec3(
            M,
            &f("direction_parent"),
            a.direction_parent.as_ref(),
        )?);
        if (d.norm() - 1.0).abs() > 1e-9 {
            return Err(bad(M, f("direction_parent"), "not a unit vector"));
        }
        let limit = |n: &str, v: f64| -> Result<Option<f64>, WireError> {
            match finite(M, &f(n), v)? {
                0.0 => Ok(None),
                x if x > 0.0 => Ok(Some(x)),
                x => Err(bad(M, f(n), format!("negative: {x}"))),
            }
        };
        let (lo, hi) = (
            finite(M, &f("min_angle_rad"), a.min_angle_rad)?,
            finite(M, &f("max_angle_rad"), a.max_angle_rad)?,
        );
        axes.push(GimbalAxis {
            name: a.name.clone(),
            direction_parent: d,
            limits: AxisLimits {
                max_rate_rad_s: limit("max_rate_rad_s", a.max_rate_rad_s)?,
                max_accel_rad_s2: limit("max_accel_rad_s2", a.max_accel_rad_s2)?,
                angle_range_rad: (lo != 0.0 || hi != 0.0).then_some((lo, hi)),
            },
            initial_angle_rad: within(
                &f("initial_angle_rad"),
                a.initial_angle_rad,
                -MAX_INITIAL_ANGLE_RAD,
                MAX_INITIAL_ANGLE_RAD,
            )?,
        });
    }
    if s.inner_from_body_rows.len() != 9 {
        return Err(bad(
            M,
            "inner_from_body_rows",
            format!("9 values, got {}", s.inner_from_body_rows.len()),
        ));
    }
    let m = Matrix3::from_fn(|r, c| s.inner_from_body_rows[r * 3 + c]);
    if m.iter().any(|x| !x.is_finite())
        || sins_core::rotation::orthonormality_error(&m) > 1e-9
        || m.determinant() < 0.0
    {
        return Err(bad(M, "inner_from_body_rows", "not a proper rotation"));
    }
    let lever = Vector3::from(vec3(M, "lever_arm_body_m", s.lever_arm_body_m.as_ref())?);
    if lever.iter().any(|x| x.abs() > 10.0) {
        return Err(bad(
            M,
            "lever_arm_body_m",
            "each component must be in [-10, 10] m",
        ));
    }
    let offsets = match s.accel_axis_offset_body_m.len() {
        0 => None,
        3 => Some(
            [0, 1, 2]
                .map(|i| s.accel_axis_offset_body_m[i])
                .map(|v| Vector3::new(v.x, v.y, v.z)),
        ),
        n => {
            return Err(bad(
                M,
                "accel_axis_offset_body_m",
                format!("0 or 3 entries, got {n}"),
            ));
        }
    };
    if offsets.is_some_and(|o| {
        o.iter()
            .any(|v| v.iter().any(|x| !(-10.0..=10.0).contains(x)))
    }) {
        return Err(bad(
            M,
            "accel_axis_offset_body_m",
            "each component must be in [-10, 10] m",
        ));
    }
    Ok(Table::new(site, axes, m, lever, offsets))
}

/// The wire form of a plan (setup and every segment).
pub fn plan_to_wire(plan: &Plan) -> v1::TablePlan {
    v1::TablePlan {
        setup: Some(table_to_wire(&plan.table)),
        segments: (0..plan.segments.len())
            .map(|i| segment_to_wire(plan, i))
            .collect(),
        pacing: v1::Pacing::Fast as i32,
        start_unix_ns: 0,
        tail_s: 0.0,
        revision: 0,
        open: false,
        truth_rate_hz: 0.0,
        start_truth: Some(truth_to_wire(plan, &plan.truth(0.0))),
    }
}

impl TryFrom<&v1::TablePlan> for Plan {
    type Error = WireError;

    /// Rebuilds the plan and checks it again against the table's limits; the segments'
    /// announced start times must match their durations.
    fn try_from(m: &v1::TablePlan) -> Result<Self, WireError> {
        let setup = m
            .setup
            .as_ref()
            .ok_or_else(|| bad("TablePlan", "setup", "missing"))?;
        let table = table_from_wire(setup)?;
        let specs = m
            .segments
            .iter()
            .map(segment_from_wire)
            .collect::<Result<Vec<_>, _>>()?;
        let plan = Plan::new(table, specs).map_err(|e| WireError::Plan(e.to_string()))?;
        for (s, w) in plan.segments.iter().zip(&m.segments) {
            if (s.start_s - w.start_s).abs() > 1e-9 * (1.0 + s.start_s) {
                return Err(bad(
                    "TablePlan",
                    format!("segments[{}].start_s", w.index),
                    format!(
                        "{} does not follow the previous segments (expected {})",
                        w.start_s, s.start_s
                    ),
                ));
            }
        }
        Ok(plan)
    }
}

/// The wire form of the truth at one time.
pub fn truth_to_wire(plan: &Plan, t: &Truth) -> v1::TruthState {
    let n = plan.table.axes.len();
    let q = nalgebra::UnitQuaternion::from_matrix(&t.kin.nav_from_body);
    let site = t.centre_position(&plan.table.site);
    v1::TruthState {
        t_ns: sins_core::units::s_to_ns(t.kin.t_s),
        segment_index: t.segment as u32,
        axis_angle_rad: t.kin.axis[..n].iter().map(|k| k.angle_rad).collect(),
        axis_rate_rad_s: t.kin.axis[..n].iter().map(|k| k.rate_rad_s).collect(),
        axis_accel_rad_s2: t.kin.axis[..n].iter().map(|k| k.accel_rad_s2).collect(),
        nav_from_body: Some(v1::Quaternion {
            w: q.w,
            x: q.i,
            y: q.j,
            z: q.k,
        }),
        omega_ib_body_rad_s: Some(to_vec3(t.omega_ib_body_rad_s.into())),
        omega_ib_dot_body_rad_s2: Some(to_vec3(t.omega_ib_dot_body_rad_s2.into())),
        f_body_mps2: Some(to_vec3(t.f_body_mps2.into())),
        position: Some(v1::Site {
            latitude_rad: site.latitude_rad,
            longitude_rad: site.longitude_rad,
            height_m: site.height_m,
        }),
        vel_enu_mps: Some(to_vec3(t.centre_vel_enu_mps.into())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::BenchConfig;

    fn plan() -> Plan {
        let toml = r#"
            [site]
            latitude_deg = 45.0
            longitude_deg = 10.0
            [table]
            [[table.axis]]
            direction_enu = [0.0, 1.0, 0.0]
            max_rate_deg_s = 100.0
            max_accel_deg_s2 = 100.0
            [[plan.segment]]
            kind = "roll"
            axis = 1
            turns = 1
        "#;
        BenchConfig::from_toml(toml)
            .and_then(|c| c.to_plan())
            .unwrap()
    }

    #[test]
    fn a_plan_round_trips_through_the_wire() {
        let p = plan();
        let back = Plan::try_from(&plan_to_wire(&p)).unwrap();
        assert_eq!(back, p);
    }

    #[test]
    fn a_setup_outside_the_scenario_bounds_is_refused_naming_the_field() {
        // Found by the wire_plan fuzz target: a site 1e183 m up decoded, and its
        // gravity made the truth non-finite. The wire takes the scenario's bounds.
        type Edit = fn(&mut v1::TableSetup);
        let cases: [(Edit, &str); 4] = [
            (
                |s| s.site.as_mut().unwrap().height_m = 1.7e183,
                "site.height_m",
            ),
            (
                |s| s.site.as_mut().unwrap().longitude_rad = 1e10,
                "site.longitude_rad",
            ),
            (
                |s| s.lever_arm_body_m = Some(to_vec3([1e300, 0.0, 0.0])),
                "lever_arm_body_m",
            ),
            (|s| s.axes[0].initial_angle_rad = 1e300, "initial_angle_rad"),
        ];
        for (edit, field) in cases {
            let mut m = plan_to_wire(&plan());
            edit(m.setup.as_mut().unwrap());
            let e = Plan::try_from(&m).unwrap_err().to_string();
            assert!(e.contains(field), "{field}: {e}");
        }
    }

    fn rocking_plan(phase_deg: f64, ramp_s: f64) -> Result<Plan, crate::TableError> {
        BenchConfig::from_toml(&format!(
            r#"
            [site]
            latitude_deg = 45.0
            longitude_deg = 10.0
            [table]
            [[table.axis]]
            direction_enu = [0.0, 1.0, 0.0]
            max_rate_deg_s = 300.0
            [[plan.segment]]
            kind = "rocking"
            axis = 1
            amplitude_deg = 5.0
            frequency_hz = 1.0
            duration_s = 6.0
            ramp_s = {ramp_s:?}
            phase_deg = {phase_deg:?}
        "#
        ))
        .and_then(|c| c.to_plan())
    }

    #[test]
    fn a_rocking_phase_round_trips_and_out_of_bounds_phases_are_refused() {
        let p = rocking_plan(60.0, 1.0).unwrap();
        assert_eq!(Plan::try_from(&plan_to_wire(&p)).unwrap(), p);
        // The phase shifts the sine: at the steady part, angle = a sin(w t + phase).
        let t = 2.25;
        let want = 5f64.to_radians() * (std::f64::consts::TAU * t + 60f64.to_radians()).sin();
        // 1e-12 rad: the sine's argument (~14 rad) is rounded to ~2e-15, times the
        // 0.087 rad amplitude, with the envelope's own rounding: far below it.
        assert!((p.axis_states(t)[0].angle_rad - want).abs() < 1e-12);
        let e = rocking_plan(30.0, 0.0).unwrap_err().to_string();
        assert!(e.contains("phase_deg needs ramp_s > 0"), "{e}");
        let e = rocking_plan(400.0, 1.0).unwrap_err().to_string();
        assert!(e.contains("phase_deg must be in [-360, 360]"), "{e}");
        for (phase, ramp, why) in [
            (f64::NAN, 1.0, "phase_rad"),
            (7.0, 1.0, "at most"),
            (0.5, 0.0, "phase 0"),
        ] {
            let mut m = plan_to_wire(&p);
            let seg = &mut m.segments[0];
            let Some(v1::axis_profile::Profile::Rocking(r)) = seg.profiles[0].profile.as_mut()
            else {
                panic!("a rocking profile");
            };
            r.phase_rad = phase;
            r.ramp_s = ramp;
            let e = Plan::try_from(&m).unwrap_err().to_string();
            assert!(e.contains(why), "{phase} {ramp}: {e}");
        }
    }
}
