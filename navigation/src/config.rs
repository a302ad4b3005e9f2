//! `[nav]` section of a scenario, validated into [`NavOptions`].

use crate::estimator::{EPOCH_RANGE_S, EstimatorOptions, MAX_ITERATIONS, WhiteNoise};
use crate::session::{KnownDelays, NavOptions};
use crate::strapdown::VerticalChannel;
use nalgebra::Vector3;
use serde::Deserialize;
use sins_core::units::deg_to_rad;
use sinsbench_imu::config::SQRT_S_PER_SQRT_H;

/// The longest tail past a plan's end (s), for `[nav] tail_s` and `[run] tail_s` alike
/// and for what a plan message may announce: one day (each second of tail is work
/// and, with a series, memory).
pub const MAX_TAIL_S: f64 = 86_400.0;

/// A rejected `[nav]` section.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum NavConfigError {
    #[error("{field}: {message}")]
    Field { field: String, message: String },
    #[error("{0}")]
    Parse(String),
}

/// Vertical channel handling.
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum VerticalConfig {
    /// Held at the known height (bench default).
    #[default]
    Held,
    /// Damped towards the known height with `vertical_time_constant_s`.
    Damped,
    /// Free inertial (unstable; for study only).
    Free,
}

/// `[nav]`.
#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct NavConfig {
    #[serde(default)]
    pub vertical: VerticalConfig,
    /// Time constant of the damped vertical channel (s).
    pub vertical_time_constant_s: Option<f64>,
    /// Known accelerometer delays to compensate (ns, per instrument axis).
    pub compensate_accel_delay_ns: Option<[i64; 3]>,
    /// Known gyro delays to compensate (ns, per instrument axis).
    pub compensate_gyro_delay_ns: Option<[i64; 3]>,
    /// Integrate the linear error model alongside (default true).
    pub linear_model: Option<bool>,
    /// Window `[t0, t1]` (s) of the heading-drift fit (default: the whole run).
    pub drift_window_s: Option<[f64; 2]>,
    /// Seconds to navigate past the end of the plan (default 0, at most
    /// [`MAX_TAIL_S`]).
    #[serde(default)]
    pub tail_s: f64,
    /// Fit the delays and instrument errors to the run's errors (docs/physics.md#model-fit).
    pub estimate: Option<EstimateConfig>,
}

/// `[nav.estimate]`: what the model fit estimates.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct EstimateConfig {
    /// The six delays (default true).
    pub delays: Option<bool>,
    /// The six constant biases (default true).
    pub biases: Option<bool>,
    /// The six scale factors (default false).
    pub scale_factors: Option<bool>,
    /// The instruments' misalignments (default false; docs/physics.md#misalignment).
    pub misalignments: Option<bool>,
    /// The IMU's mount on the table and the gimbal zeros (default false;
    /// docs/physics.md#alignment).
    pub alignment: Option<bool>,
    /// Epoch of the fit (s, default 0.1).
    pub epoch_s: Option<f64>,
    /// Gauss–Newton iterations at most (default 8).
    pub max_iterations: Option<u32>,
    /// The IMU's angle random walk (deg/√h per axis) for the weights; default: the
    /// scenario's `[imu.gyro_errors]`, else none.
    pub arw_deg_sqrt_h: Option<[f64; 3]>,
    /// The IMU's velocity random walk (m/s/√h per axis); default as above.
    pub vrw_mps_sqrt_h: Option<[f64; 3]>,
}

impl EstimateConfig {
    /// Validates into estimator options.
    pub fn to_options(&self) -> Result<EstimatorOptions, NavConfigError> {
        let d = EstimatorOptions::default();
        let density = |name: &str, v: Option<[f64; 3]>, to_si: f64| match v {
            None => Ok(None),
            Some(v) if v.iter().all(|x| x.is_finite() && (0.0..=1e3).contains(x)) => {
                Ok(Some(Vector3::from(v) * to_si))
            }
            Some(v) => Err(field(
                &format!("nav.estimate.{name}"),
                format!("each must be in [0, 1000], got {v:?}"),
            )),
        };
        let per_sqrt_s = 1.0 / SQRT_S_PER_SQRT_H;
        let arw = density(
            "arw_deg_sqrt_h",
            self.arw_deg_sqrt_h,
            deg_to_rad(per_sqrt_s),
        )?;
        let vrw = density("vrw_mps_sqrt_h", self.vrw_mps_sqrt_h, per_sqrt_s)?;
        let o = EstimatorOptions {
            delays: self.delays.unwrap_or(d.delays),
            biases: self.biases.unwrap_or(d.biases),
            scale_factors: self.scale_factors.unwrap_or(d.scale_factors),
            misalignments: self.misalignments.unwrap_or(d.misalignments),
            alignment: self.alignment.unwrap_or(d.alignment),
            epoch_s: self.epoch_s.unwrap_or(d.epoch_s),
            max_iterations: self.max_iterations.unwrap_or(d.max_iterations),
            noise: (arw.is_some() || vrw.is_some()).then(|| WhiteNoise {
                gyro_rad_sqrt_s: arw.unwrap_or_default(),
                accel_mps_sqrt_s: vrw.unwrap_or_default(),
            }),
        };
        let (lo, hi) = EPOCH_RANGE_S;
        if !(o.epoch_s.is_finite() && (lo..=hi).contains(&o.epoch_s)) {
            return Err(field(
                "nav.estimate.epoch_s",
                format!("must be in [{lo}, {hi}] s, got {}", o.epoch_s),
            ));
        }
        if !(1..=MAX_ITERATIONS).contains(&o.max_iterations) {
            return Err(field(
                "nav.estimate.max_iterations",
                format!("must be in [1, {MAX_ITERATIONS}], got {}", o.max_iterations),
            ));
        }
        if !(o.delays || o.biases || o.scale_factors || o.misalignments || o.alignment) {
            return Err(field(
                "nav.estimate",
                "asks for nothing: set delays, biases, scale_factors, misalignments or \
                 alignment"
                    .into(),
            ));
        }
        Ok(o)
    }
}

fn field(field: &str, message: String) -> NavConfigError {
    NavConfigError::Field {
        field: field.into(),
        message,
    }
}

impl NavConfig {
    pub fn from_toml(text: &str) -> Result<Self, NavConfigError> {
        toml::from_str(text).map_err(|e| NavConfigError::Parse(e.to_string()))
    }

    /// Validates into run options.
    pub fn to_options(&self) -> Result<NavOptions, NavConfigError> {
        let vertical = match (self.vertical, self.vertical_time_constant_s) {
            (VerticalConfig::Damped, Some(t)) if t.is_finite() && t > 0.0 => {
                VerticalChannel::damped_with_time_constant(t)
            }
            (VerticalConfig::Damped, t) => {
                return Err(field(
                    "nav.vertical_time_constant_s",
                    format!("a damped vertical channel needs a time constant > 0 s, got {t:?}"),
                ));
            }
            (_, Some(_)) => {
                return Err(field(
                    "nav.vertical_time_constant_s",
                    "only applies to vertical = \"damped\"".into(),
                ));
            }
            (VerticalConfig::Held, None) => VerticalChannel::Held,
            (VerticalConfig::Free, None) => VerticalChannel::Free,
        };
        let compensate = match (
            self.compensate_accel_delay_ns,
            self.compensate_gyro_delay_ns,
        ) {
            (None, None) => None,
            (a, g) => Some(KnownDelays {
                accel_delay_ns: a.unwrap_or_default(),
                gyro_delay_ns: g.unwrap_or_default(),
            }),
        };
        if let Some(e) = compensate.and_then(|k| k.out_of_range(1_000_000_000)) {
            return Err(field(
                &format!("nav.compensate_{}_delay_ns[{}]", e.triad, e.axis),
                format!("|delay| must be <= 1000000000 ns, got {}", e.value_ns),
            ));
        }
        let drift_window_s = match self.drift_window_s {
            None => None,
            Some([a, b]) if a.is_finite() && b.is_finite() && a < b => Some((a, b)),
            Some(w) => {
                return Err(field(
                    "nav.drift_window_s",
                    format!("must be [t0, t1] with t0 < t1, got {w:?}"),
                ));
            }
        };
        if !(0.0..=MAX_TAIL_S).contains(&self.tail_s) {
            return Err(field(
                "nav.tail_s",
                format!("must be in [0, {MAX_TAIL_S}] s, got {}", self.tail_s),
            ));
        }
        Ok(NavOptions {
            vertical,
            compensate,
            linear_model: self.linear_model.unwrap_or(true),
            drift_window_s,
            estimate: self.estimate.as_ref().map(|e| e.to_options()).transpose()?,
            ..NavOptions::default()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_and_errors() {
        let o = NavConfig::from_toml("").unwrap().to_options().unwrap();
        assert_eq!(o, NavOptions::default());
        let e = NavConfig::from_toml("vertical = \"damped\"")
            .unwrap()
            .to_options()
            .unwrap_err();
        assert!(
            e.to_string().contains("nav.vertical_time_constant_s"),
            "{e}"
        );
        let e = NavConfig::from_toml("drift_window_s = [5.0, 1.0]")
            .unwrap()
            .to_options()
            .unwrap_err();
        assert!(e.to_string().contains("nav.drift_window_s"), "{e}");
        let e = NavConfig::from_toml("compensate_gyro_delay_ns = [0, 5000000000, 0]")
            .unwrap()
            .to_options()
            .unwrap_err();
        assert!(e.to_string().contains("compensate_gyro_delay_ns[2]"), "{e}");
        let o = NavConfig::from_toml("[estimate]\nepoch_s = 0.5")
            .unwrap()
            .to_options()
            .unwrap();
        let e = o.estimate.unwrap();
        assert!(e.delays && e.biases && !e.scale_factors && e.epoch_s == 0.5);
        for (text, name) in [
            ("[estimate]\nepoch_s = 0.0", "nav.estimate.epoch_s"),
            (
                "[estimate]\nmax_iterations = 0",
                "nav.estimate.max_iterations",
            ),
            ("[estimate]\ndelays = false\nbiases = false", "nav.estimate"),
        ] {
            let e = NavConfig::from_toml(text)
                .unwrap()
                .to_options()
                .unwrap_err();
            assert!(e.to_string().contains(name), "{text}: {e}");
        }
        let e = NavConfig::from_toml("[estimate]\nepochs = 1").unwrap_err();
        assert!(e.to_string().contains("unknown field `epochs`"), "{e}");
        let e = NavConfig::from_toml("verticle = \"held\"").unwrap_err();
        assert!(e.to_string().contains("unknown field `verticle`"), "{e}");
    }
}
