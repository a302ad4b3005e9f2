//! Serde configuration of the site, the table and its test plan (the `[site]`, `[table]`
//! and `[[plan.segment]]` parts of a scenario file), validated into [`Table`] and [`Plan`].
//! Degrees appear only here, in field names ending in `_deg`, `_deg_s`, `_deg_s2`.

use crate::error::TableError;
use crate::plan::{Plan, SegmentKind, SegmentSpec};
use crate::profile::{Profile, slew_for_angle, slew_for_rate};
use crate::table::{AxisLimits, GimbalAxis, Site, Table};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use sins_core::rotation::{from_euler_zyx, orthonormality_error};
use sins_core::units::deg_to_rad;
use std::f64::consts::TAU;

/// `[site]`: geodetic position of the bench on WGS-84.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SiteConfig {
    pub latitude_deg: f64,
    pub longitude_deg: f64,
    #[serde(default)]
    pub height_m: f64,
}

/// One `[[table.axis]]`, outer first.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct AxisConfig {
    pub name: Option<String>,
    /// Direction in the parent gimbal's frame at zero angles (ENU for the outer axis);
    /// any non-zero vector, normalised.
    pub direction_enu: [f64; 3],
    pub max_rate_deg_s: Option<f64>,
    pub max_accel_deg_s2: Option<f64>,
    /// `[min, max]` for an axis of limited range; absent for continuous rotation.
    pub range_deg: Option<[f64; 2]>,
    #[serde(default)]
    pub initial_angle_deg: f64,
}

/// `[table.mount]`: the IMU's orientation on the inner gimbal. At most one of the two
/// forms; neither means body axes = inner-gimbal axes.
#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MountConfig {
    /// Rows of the matrix taking body components to inner-gimbal components; its
    /// columns are the body axes in the inner frame. Must be a proper rotation.
    pub inner_from_body: Option<[[f64; 3]; 3]>,
    /// Intrinsic z-y-x angles [yaw, pitch, roll] of the body in the inner frame.
    pub euler_zyx_deg: Option<[f64; 3]>,
}

/// `[table]`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TableConfig {
    pub axis: Vec<AxisConfig>,
    #[serde(default)]
    pub mount: MountConfig,
    /// Accelerometer measurement centre relative to the axes' intersection (body, m).
    #[serde(default)]
    pub lever_arm_body_m: [f64; 3],
    /// Optional per-accelerometer-axis offsets from that centre (size effect).
    pub accel_axis_offset_body_m: Option<[[f64; 3]; 3]>,
}

/// How the inner rate of a precession is set.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum PrecessionPreset {
    /// Inner rate (relative to the middle gimbal) = -outer/2: the resonance at which
    /// inter-axis gyro delays give a constant drift in ENU (see ARCHITECTURE.md).
    OneToTwo,
    /// Inner rate = -(outer/2) * (1 + detuning): the constant part becomes a beat.
    Detuned,
}

/// One `[[plan.segment]]`, tagged by `kind`. Axes are numbered from 1 (outer).
/// Rates and accelerations default to the axis' limits where it has them.
/// Serialised, it is the same TOML table (absent options are left out).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum SegmentConfig {
    /// All axes rest for `duration_s`.
    Hold {
        label: Option<String>,
        duration_s: f64,
    },
    /// `turns` full turns (negative: reverse) about `axis`, from rest to rest.
    Roll {
        label: Option<String>,
        axis: usize,
        turns: i32,
        rate_deg_s: Option<f64>,
        accel_deg_s2: Option<f64>,
    },
    /// Rotation by `angle_deg` relative to the current angle, from rest to rest.
    Rotate {
        label: Option<String>,
        axis: usize,
        angle_deg: f64,
        rate_deg_s: Option<f64>,
        accel_deg_s2: Option<f64>,
    },
    /// Move to the absolute angle `angle_deg`, from rest to rest.
    MoveTo {
        label: Option<String>,
        axis: usize,
        angle_deg: f64,
        rate_deg_s: Option<f64>,
        accel_deg_s2: Option<f64>,
    },
    /// Spin up to `rate_deg_s` (signed), hold it for `duration_s`, stop.
    ConstantRate {
        label: Option<String>,
        axis: usize,
        rate_deg_s: f64,
        duration_s: f64,
        accel_deg_s2: Option<f64>,
    },
    /// `amplitude_deg * sin(2 pi frequency_hz t + phase_deg)` about `axis` for `duration_s` in all,
    /// with amplitude ramps of `ramp_s` at both ends (default: two periods; 0 = none,
    /// allowed only on an axis without an acceleration limit).
    Rocking {
        label: Option<String>,
        axis: usize,
        amplitude_deg: f64,
        frequency_hz: f64,
        duration_s: f64,
        ramp_s: Option<f64>,
        /// Phase of the sine at the segment's start (deg, default 0; needs ramps).
        phase_deg: Option<f64>,
    },
    /// 3-axis precession: outer axis at `outer_rate_deg_s`, middle gimbal held at
    /// `cone_angle_deg` (it must already be there), inner axis at `inner_rate_deg_s`
    /// relative to the middle gimbal or set by `preset`. `duration_s` is the time at
    /// full rate; both rates ramp together at `accel_deg_s2` (applied to the larger).
    Precession {
        label: Option<String>,
        outer_rate_deg_s: f64,
        inner_rate_deg_s: Option<f64>,
        preset: Option<PrecessionPreset>,
        /// Relative detuning for `preset = "detuned"` (default 0.05).
        detuning: Option<f64>,
        cone_angle_deg: f64,
        duration_s: f64,
        accel_deg_s2: Option<f64>,
    },
}

/// `[plan]`.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PlanConfig {
    /// May be empty only when the table runs in command mode (`[run] control =
    /// "command"`), where segments arrive over Zenoh.
    #[serde(default)]
    pub segment: Vec<SegmentConfig>,
}

/// The table-related part of a scenario: `[site]`, `[table]`, `[plan]`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BenchConfig {
    pub site: SiteConfig,
    pub table: TableConfig,
    #[serde(default)]
    pub plan: PlanConfig,
}

fn finite(field: &str, v: f64) -> Result<f64, TableError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(TableError::field(
            field,
            format!("must be a finite number, got {v}"),
        ))
    }
}

fn positive(field: &str, v: f64) -> Result<f64, TableError> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(TableError::field(field, format!("must be > 0, got {v}")))
    }
}

fn in_range(field: &str, v: f64, lo: f64, hi: f64) -> Result<f64, TableError> {
    if v.is_finite() && (lo..=hi).contains(&v) {
        Ok(v)
    } else {
        Err(TableError::field(
            field,
            format!("must be in [{lo}, {hi}], got {v}"),
        ))
    }
}

fn unit_vector(field: &str, v: [f64; 3]) -> Result<Vector3<f64>, TableError> {
    let v = Vector3::from(v);
    if v.iter().all(|x| x.is_finite()) && v.norm() > 1e-9 {
        Ok(v.normalize())
    } else {
        Err(TableError::field(
            field,
            "must be a finite, non-zero vector",
        ))
    }
}

impl SiteConfig {
    pub fn to_site(&self) -> Result<Site, TableError> {
        Ok(Site {
            latitude_rad: deg_to_rad(in_range(
                "site.latitude_deg",
                self.latitude_deg,
                -90.0,
                90.0,
            )?),
            longitude_rad: deg_to_rad(in_range(
                "site.longitude_deg",
                self.longitude_deg,
                -180.0,
                360.0,
            )?),
            height_m: in_range("site.height_m", self.height_m, -11_000.0, 50_000.0)?,
        })
    }
}

impl TableConfig {
    pub fn to_table(&self, site: Site) -> Result<Table, TableError> {
        if self.axis.is_empty() || self.axis.len() > 3 {
            return Err(TableError::field(
                "table.axis",
                format!("a table has 1 to 3 axes, got {}", self.axis.len()),
            ));
        }
        let default_names = match self.axis.len() {
            1 => vec!["axis"],
            2 => vec!["outer", "inner"],
            _ => vec!["outer", "middle", "inner"],
        };
        let mut axes = Vec::new();
        for (i, a) in self.axis.iter().enumerate() {
            let f = |name: &str| format!("table.axis[{}].{name}", i + 1);
            let opt_pos = |name: &str, v: Option<f64>| -> Result<Option<f64>, TableError> {
                v.map(|x| positive(&f(name), x).map(deg_to_rad)).transpose()
            };
            let range = match a.range_deg {
                None => None,
                Some([lo, hi]) => {
                    let lo = finite(&f("range_deg"), lo)?;
                    let hi = finite(&f("range_deg"), hi)?;
                    if lo >= hi {
                        return Err(TableError::field(
                            f("range_deg"),
                            format!("min {lo} must be below max {hi}"),
                        ));
                    }
                    Some((deg_to_rad(lo), deg_to_rad(hi)))
                }
            };
            let initial = deg_to_rad(finite(&f("initial_angle_deg"), a.initial_angle_deg)?);
            if let Some((lo, hi)) = range
                && !(lo..=hi).contains(&initial)
            {
                return Err(TableError::field(
                    f("initial_angle_deg"),
                    format!(
                        "{} is outside range_deg {:?}",
                        a.initial_angle_deg,
                        a.range_deg.unwrap_or_default()
                    ),
                ));
            }
            axes.push(GimbalAxis {
                name: a
                    .name
                    .clone()
                    .unwrap_or_else(|| default_names[i].to_string()),
                direction_parent: unit_vector(&f("direction_enu"), a.direction_enu)?,
                limits: AxisLimits {
                    max_rate_rad_s: opt_pos("max_rate_deg_s", a.max_rate_deg_s)?,
                    max_accel_rad_s2: opt_pos("max_accel_deg_s2", a.max_accel_deg_s2)?,
                    angle_range_rad: range,
                },
                initial_angle_rad: initial,
            });
        }
        let inner_from_body = match (&self.mount.inner_from_body, &self.mount.euler_zyx_deg) {
            (Some(_), Some(_)) => {
                return Err(TableError::field(
                    "table.mount",
                    "give either inner_from_body or euler_zyx_deg, not both",
                ));
            }
            (Some(rows), None) => {
                let m = Matrix3::from_fn(|r, c| rows[r][c]);
                let err = orthonormality_error(&m);
                if err.is_nan() || err >= 1e-9 || m.determinant() < 0.0 {
                    return Err(TableError::field(
                        "table.mount.inner_from_body",
                        format!(
                            "must be a proper rotation (orthonormal to 1e-9, determinant +1); \
                             |M^T M - I| = {err:e}, det = {}",
                            m.determinant()
                        ),
                    ));
                }
                m
            }
            (None, Some([y, p, r])) => {
                for (n, v) in [("yaw", y), ("pitch", p), ("roll", r)] {
                    finite(&format!("table.mount.euler_zyx_deg ({n})"), *v)?;
                }
                from_euler_zyx(deg_to_rad(*y), deg_to_rad(*p), deg_to_rad(*r))
            }
            (None, None) => Matrix3::identity(),
        };
        let vec3 = |field: &str, v: [f64; 3]| -> Result<Vector3<f64>, TableError> {
            for x in v {
                in_range(field, x, -10.0, 10.0)?;
            }
            Ok(Vector3::from(v))
        };
        let lever = vec3("table.lever_arm_body_m", self.lever_arm_body_m)?;
        let offsets = match &self.accel_axis_offset_body_m {
            None => None,
            Some(o) => Some([
                vec3("table.accel_axis_offset_body_m[1]", o[0])?,
                vec3("table.accel_axis_offset_body_m[2]", o[1])?,
                vec3("table.accel_axis_offset_body_m[3]", o[2])?,
            ]),
        };
        Ok(Table::new(site, axes, inner_from_body, lever, offsets))
    }
}

impl SegmentConfig {
    /// The segment's kind.
    pub fn kind(&self) -> SegmentKind {
        match self {
            SegmentConfig::Hold { .. } => SegmentKind::Hold,
            SegmentConfig::Roll { .. } => SegmentKind::Roll,
            SegmentConfig::Rotate { .. } => SegmentKind::Rotate,
            SegmentConfig::MoveTo { .. } => SegmentKind::MoveTo,
            SegmentConfig::ConstantRate { .. } => SegmentKind::ConstantRate,
            SegmentConfig::Rocking { .. } => SegmentKind::Rocking,
            SegmentConfig::Precession { .. } => SegmentKind::Precession,
        }
    }

    fn label(&self) -> Option<&String> {
        match self {
            SegmentConfig::Hold { label, .. }
            | SegmentConfig::Roll { label, .. }
            | SegmentConfig::Rotate { label, .. }
            | SegmentConfig::MoveTo { label, .. }
            | SegmentConfig::ConstantRate { label, .. }
            | SegmentConfig::Rocking { label, .. }
            | SegmentConfig::Precession { label, .. } => label.as_ref(),
        }
    }

    /// Turns the segment into one profile per axis. `angles` are the gimbal angles at
    /// the segment's start; `index` (from 1) names the segment in errors.
    pub fn to_spec(
        &self,
        table: &Table,
        angles: &[f64],
        index: usize,
    ) -> Result<SegmentSpec, TableError> {
        let kind = self.kind();
        let err = |message: String| TableError::Segment {
            index,
            kind: kind.name(),
            message,
        };
        let n = table.axes.len();
        let axis_index = |axis: usize| -> Result<usize, TableError> {
            if (1..=n).contains(&axis) {
                Ok(axis - 1)
            } else {
                Err(err(format!(
                    "axis = {axis}, but the table has axes 1..={n}"
                )))
            }
        };
        let rate = |j: usize, v: Option<f64>| -> Result<f64, TableError> {
            match (v, table.axes[j].limits.max_rate_rad_s) {
                (Some(x), _) if x.is_finite() && x > 0.0 => Ok(deg_to_rad(x)),
                (Some(x), _) => Err(err(format!("rate_deg_s must be > 0, got {x}"))),
                (None, Some(max)) => Ok(max),
                (None, None) => Err(err(format!(
                    "rate_deg_s is required: axis {} has no max_rate_deg_s",
                    j + 1
                ))),
            }
        };
        let accel = |j: usize, v: Option<f64>| -> Result<f64, TableError> {
            match (v, table.axes[j].limits.max_accel_rad_s2) {
                (Some(x), _) if x.is_finite() && x > 0.0 => Ok(deg_to_rad(x)),
                (Some(x), _) => Err(err(format!("accel_deg_s2 must be > 0, got {x}"))),
                (None, Some(max)) => Ok(max),
                (None, None) => Err(err(format!(
                    "accel_deg_s2 is required: axis {} has no max_accel_deg_s2",
                    j + 1
                ))),
            }
        };
        let single = |j: usize, p: Profile| -> Vec<Profile> {
            let d = p.duration_s();
            (0..n)
                .map(|k| {
                    if k == j {
                        p
                    } else {
                        Profile::Hold { duration_s: d }
                    }
                })
                .collect()
        };
        let slew = |axis: usize, angle: f64, r: Option<f64>, a: Option<f64>| {
            let j = axis_index(axis)?;
            if !angle.is_finite() || angle == 0.0 {
                return Err(err(format!(
                    "the rotation angle must be finite and non-zero, got {} deg",
                    sins_core::units::rad_to_deg(angle)
                )));
            }
            Ok(single(j, slew_for_angle(angle, rate(j, r)?, accel(j, a)?)))
        };
        let profiles = match *self {
            SegmentConfig::Hold { duration_s, .. } => {
                let d = positive("duration_s", duration_s).map_err(|e| err(e.to_string()))?;
                vec![Profile::Hold { duration_s: d }; n]
            }
            SegmentConfig::Roll {
                axis,
                turns,
                rate_deg_s,
                accel_deg_s2,
                ..
            } => {
                if turns == 0 {
                    return Err(err("turns must be non-zero".into()));
                }
                slew(axis, TAU * f64::from(turns), rate_deg_s, accel_deg_s2)?
            }
            SegmentConfig::Rotate {
                axis,
                angle_deg,
                rate_deg_s,
                accel_deg_s2,
                ..
            } => slew(axis, deg_to_rad(angle_deg), rate_deg_s, accel_deg_s2)?,
            SegmentConfig::MoveTo {
                axis,
                angle_deg,
                rate_deg_s,
                accel_deg_s2,
                ..
            } => {
                let j = axis_index(axis)?;
                let target = deg_to_rad(angle_deg);
                if !target.is_finite() {
                    return Err(err(format!("angle_deg must be finite, got {angle_deg}")));
                }
                let delta = target - angles[j];
                if delta.abs() < 1e-15 {
                    // Already there: a move of zero length is a zero-length hold, which
                    // the plan rejects; say so plainly instead.
                    return Err(err(format!(
                        "axis {axis} is already at {angle_deg} deg; remove this segment"
                    )));
                }
                slew(axis, delta, rate_deg_s, accel_deg_s2)?
            }
            SegmentConfig::ConstantRate {
                axis,
                rate_deg_s,
                duration_s,
                accel_deg_s2,
                ..
            } => {
                let j = axis_index(axis)?;
                if !rate_deg_s.is_finite() || rate_deg_s == 0.0 {
                    return Err(err(format!(
                        "rate_deg_s must be finite and non-zero, got {rate_deg_s}"
                    )));
                }
                if !(duration_s.is_finite() && duration_s >= 0.0) {
                    return Err(err(format!("duration_s must be >= 0, got {duration_s}")));
                }
                single(
                    j,
                    slew_for_rate(deg_to_rad(rate_deg_s), duration_s, accel(j, accel_deg_s2)?),
                )
            }
            SegmentConfig::Rocking {
                axis,
                amplitude_deg,
                frequency_hz,
                duration_s,
                ramp_s,
                phase_deg,
                ..
            } => {
                let j = axis_index(axis)?;
                if !(amplitude_deg.is_finite() && amplitude_deg > 0.0 && amplitude_deg <= 180.0) {
                    return Err(err(format!(
                        "amplitude_deg must be in (0, 180], got {amplitude_deg}"
                    )));
                }
                if !(frequency_hz.is_finite() && frequency_hz > 0.0 && frequency_hz <= 10_000.0) {
                    return Err(err(format!(
                        "frequency_hz must be in (0, 10000], got {frequency_hz}"
                    )));
                }
                let period = 1.0 / frequency_hz;
                let ramp = ramp_s.unwrap_or(2.0 * period);
                if !(ramp == 0.0 || (ramp.is_finite() && ramp >= period)) {
                    return Err(err(format!(
                        "ramp_s must be 0 or at least one period ({period} s), got {ramp}"
                    )));
                }
                if !(duration_s.is_finite() && duration_s >= 2.0 * ramp && duration_s > 0.0) {
                    return Err(err(format!(
                        "duration_s must be positive and hold both ramps (2 * ramp_s = {} s), \
                         got {duration_s}",
                        2.0 * ramp
                    )));
                }
                let phase = phase_deg.unwrap_or(0.0);
                if !(phase.is_finite() && phase.abs() <= 360.0) {
                    return Err(err(format!(
                        "phase_deg must be in [-360, 360], got {phase}"
                    )));
                }
                if ramp == 0.0 && phase != 0.0 {
                    return Err(err(
                        "phase_deg needs ramp_s > 0: without ramps the angle would jump at the \
                         start"
                            .into(),
                    ));
                }
                single(
                    j,
                    Profile::Rocking {
                        amplitude_rad: deg_to_rad(amplitude_deg),
                        omega_rad_s: TAU * frequency_hz,
                        ramp_s: ramp,
                        duration_s,
                        phase_rad: deg_to_rad(phase),
                    },
                )
            }
            SegmentConfig::Precession {
                outer_rate_deg_s,
                inner_rate_deg_s,
                preset,
                detuning,
                cone_angle_deg,
                duration_s,
                accel_deg_s2,
                ..
            } => {
                if n != 3 {
                    return Err(err(format!(
                        "precession needs a 3-axis table, this has {n}"
                    )));
                }
                if !outer_rate_deg_s.is_finite() || outer_rate_deg_s == 0.0 {
                    return Err(err(format!(
                        "outer_rate_deg_s must be finite and non-zero, got {outer_rate_deg_s}"
                    )));
                }
                let outer = deg_to_rad(outer_rate_deg_s);
                let inner = match (inner_rate_deg_s, preset, detuning) {
                    (Some(r), None, None) if r.is_finite() => deg_to_rad(r),
                    (None, Some(PrecessionPreset::OneToTwo), None) => -0.5 * outer,
                    (None, Some(PrecessionPreset::Detuned), d) => {
                        let d = d.unwrap_or(0.05);
                        if !(d.is_finite() && d != 0.0 && d.abs() < 1.0) {
                            return Err(err(format!(
                                "detuning must be non-zero with |detuning| < 1, got {d}"
                            )));
                        }
                        -0.5 * outer * (1.0 + d)
                    }
                    _ => {
                        return Err(err("give exactly one of inner_rate_deg_s or preset \
                             (detuning only with preset = \"detuned\")"
                            .into()));
                    }
                };
                let cone = deg_to_rad(cone_angle_deg);
                if !cone.is_finite() || (angles[1] - cone).abs() > 1e-9 {
                    return Err(err(format!(
                        "the middle axis is at {:.6} deg, not at cone_angle_deg = \
                         {cone_angle_deg}: move it there first (kind = \"move_to\")",
                        sins_core::units::rad_to_deg(angles[1])
                    )));
                }
                if !(duration_s.is_finite() && duration_s > 0.0) {
                    return Err(err(format!("duration_s must be > 0, got {duration_s}")));
                }
                // Both rates follow the same ramp shape so that their ratio is constant;
                // the ramp is long enough for the larger rate at the given acceleration.
                let big = if outer.abs() >= inner.abs() { 0 } else { 2 };
                let a = accel(big, accel_deg_s2)?;
                let ramp = 2.0 * outer.abs().max(inner.abs()) / a;
                let p = |r: f64| Profile::Slew {
                    peak_rate_rad_s: r,
                    ramp_s: ramp,
                    cruise_s: duration_s,
                };
                vec![
                    p(outer),
                    Profile::Hold {
                        duration_s: p(outer).duration_s(),
                    },
                    p(inner),
                ]
            }
        };
        Ok(SegmentSpec {
            kind,
            label: self
                .label()
                .cloned()
                .unwrap_or_else(|| format!("{} {index}", kind.name())),
            profiles,
        })
    }
}

impl BenchConfig {
    /// Parses the table part of a scenario from TOML.
    pub fn from_toml(text: &str) -> Result<Self, TableError> {
        toml::from_str(text).map_err(|e| TableError::Parse(e.to_string()))
    }

    /// Validates everything into a [`Plan`], which must have a segment.
    pub fn to_plan(&self) -> Result<Plan, TableError> {
        if self.plan.segment.is_empty() {
            return Err(TableError::Plan(
                "a plan needs at least one [[plan.segment]] (or [run] control = \"command\", \
                 where segments arrive over Zenoh)"
                    .into(),
            ));
        }
        build_plan(&self.site, &self.table, &self.plan)
    }

    /// Like [`BenchConfig::to_plan`], but an empty plan is allowed (command mode).
    pub fn to_plan_allow_empty(&self) -> Result<Plan, TableError> {
        build_plan(&self.site, &self.table, &self.plan)
    }
}

impl SegmentConfig {
    /// Parses one segment written like a `[[plan.segment]]` table, e.g.
    /// `kind = "roll"\naxis = 1\nturns = 1`.
    pub fn from_toml(text: &str) -> Result<Self, TableError> {
        toml::from_str(text).map_err(|e| TableError::Parse(format!("segment: {e}")))
    }
}

/// Validates site, table and plan configs into a [`Plan`] (which may be empty).
pub fn build_plan(
    site: &SiteConfig,
    table: &TableConfig,
    plan: &PlanConfig,
) -> Result<Plan, TableError> {
    let table = table.to_table(site.to_site()?)?;
    let mut angles: Vec<f64> = table.axes.iter().map(|a| a.initial_angle_rad).collect();
    let mut specs = Vec::with_capacity(plan.segment.len());
    for (i, s) in plan.segment.iter().enumerate() {
        let spec = s.to_spec(&table, &angles, i + 1)?;
        for (a, p) in angles.iter_mut().zip(&spec.profiles) {
            *a += p.end_angle_rad();
        }
        specs.push(spec);
    }
    Plan::new(table, specs)
}
