//! `[imu]` configuration, validated into [`ImuParams`]. Edge units (deg/h, ppm, µrad,
//! deg/√h) appear only here and are named in each field.

use crate::errors::{ChannelErrors, ErrorModel};
use nalgebra::{Matrix3, Vector3};
use serde::Deserialize;
use sins_core::delays::TriadDelays;
use sins_core::units::{deg_h_to_rad_s, deg_to_rad};

/// Sample rates accepted (Hz).
pub const RATE_RANGE_HZ: (u32, u32) = (1, 200_000);
/// Largest |delay| accepted (ns): one second.
pub const MAX_ABS_DELAY_NS: i64 = 1_000_000_000;

/// A rejected IMU configuration; names the field and the limit.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ImuError {
    #[error("{field}: {message}")]
    Field { field: String, message: String },
    #[error("{0}")]
    Parse(String),
}

fn field_err(field: &str, message: impl Into<String>) -> ImuError {
    ImuError::Field {
        field: field.into(),
        message: message.into(),
    }
}

/// Which outputs the IMU produces.
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum OutputForm {
    /// Increments `dtheta`, `dv` over `[t_{k-1}, t_k]`, stamped `t_k`.
    #[default]
    Increments,
    /// Instantaneous `omega`, `f` at `t_k`.
    Rates,
    /// Both, from the same truth; noise is drawn independently for each form.
    Both,
}

/// Accelerometer error parameters (edge units in the names). All default to zero.
#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct AccelErrorsConfig {
    pub bias_mps2: [f64; 3],
    pub scale_factor_ppm: [f64; 3],
    /// Off-diagonal misalignment (row = measuring axis, column = sensed body axis);
    /// the diagonal must be zero.
    pub misalignment_urad: [[f64; 3]; 3],
    /// Velocity random walk (m/s/√h).
    pub vrw_mps_sqrt_h: [f64; 3],
    /// Bias random walk (m/s² per √h).
    pub bias_rw_mps2_sqrt_h: [f64; 3],
    /// Quantum of a dv increment (m/s); 0 = none.
    pub quantum_mps: [f64; 3],
}

/// Gyro error parameters (edge units in the names). All default to zero.
#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct GyroErrorsConfig {
    pub bias_deg_h: [f64; 3],
    pub scale_factor_ppm: [f64; 3],
    pub misalignment_urad: [[f64; 3]; 3],
    /// Angle random walk (deg/√h).
    pub arw_deg_sqrt_h: [f64; 3],
    /// Bias random walk (deg/h per √h).
    pub bias_rw_deg_h_sqrt_h: [f64; 3],
    /// Quantum of a dtheta increment (rad); 0 = none.
    pub quantum_rad: [f64; 3],
}

/// `[imu]`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ImuConfig {
    pub rate_hz: u32,
    #[serde(default)]
    pub form: OutputForm,
    /// Per-axis accelerometer delays (ns); negative = lead.
    #[serde(default)]
    pub accel_delay_ns: [i64; 3],
    /// Per-axis gyro delays (ns); negative = lead.
    #[serde(default)]
    pub gyro_delay_ns: [i64; 3],
    #[serde(default)]
    pub accel_errors: AccelErrorsConfig,
    #[serde(default)]
    pub gyro_errors: GyroErrorsConfig,
    /// Seed of the noise generators.
    #[serde(default)]
    pub seed: u64,
}

/// Validated IMU parameters (SI units).
#[derive(Clone, Debug, PartialEq)]
pub struct ImuParams {
    pub rate_hz: u32,
    pub form: OutputForm,
    pub delays: TriadDelays,
    pub errors: ErrorModel,
}

impl ImuParams {
    /// Ideal IMU: no delays, no errors.
    pub fn ideal(rate_hz: u32, form: OutputForm) -> Self {
        Self {
            rate_hz,
            form,
            delays: TriadDelays::default(),
            errors: ErrorModel::default(),
        }
    }

    /// Sample interval h (s).
    pub fn interval_s(&self) -> f64 {
        self.clock().interval_s()
    }

    /// The clock of the sample stream.
    pub fn clock(&self) -> sins_core::clock::SampleClock {
        sins_core::clock::SampleClock::new(self.rate_hz)
    }
}

/// sqrt(3600 s/h): a density per √h in one per √s.
pub const SQRT_S_PER_SQRT_H: f64 = 60.0;

fn check3(field: &str, v: [f64; 3], max: f64) -> Result<Vector3<f64>, ImuError> {
    for (i, x) in v.iter().enumerate() {
        if !(x.is_finite() && x.abs() <= max) {
            return Err(field_err(
                &format!("{field}[{}]", i + 1),
                format!("must be finite with |value| <= {max}, got {x}"),
            ));
        }
    }
    Ok(Vector3::from(v))
}

fn nonneg3(field: &str, v: [f64; 3], max: f64) -> Result<Vector3<f64>, ImuError> {
    let out = check3(field, v, max)?;
    if let Some(i) = v.iter().position(|x| *x < 0.0) {
        return Err(field_err(
            &format!("{field}[{}]", i + 1),
            format!("must be >= 0, got {}", v[i]),
        ));
    }
    Ok(out)
}

/// `I + diag(scale) + misalignment` from ppm and µrad.
fn sensor_matrix(
    prefix: &str,
    scale_ppm: [f64; 3],
    mis_urad: [[f64; 3]; 3],
) -> Result<Matrix3<f64>, ImuError> {
    let s = check3(&format!("{prefix}.scale_factor_ppm"), scale_ppm, 1e5)?;
    let mut m = Matrix3::identity();
    for r in 0..3 {
        check3(
            &format!("{prefix}.misalignment_urad[{}]", r + 1),
            mis_urad[r],
            1e5,
        )?;
        if mis_urad[r][r] != 0.0 {
            return Err(field_err(
                &format!("{prefix}.misalignment_urad[{}][{}]", r + 1, r + 1),
                "the diagonal must be zero (use scale_factor_ppm)",
            ));
        }
        for c in 0..3 {
            m[(r, c)] += mis_urad[r][c] * 1e-6;
        }
        m[(r, r)] += s[r] * 1e-6;
    }
    Ok(m)
}

impl ImuConfig {
    /// Parses `[imu]`-shaped TOML (the table itself, not a whole scenario).
    pub fn from_toml(text: &str) -> Result<Self, ImuError> {
        toml::from_str(text).map_err(|e| ImuError::Parse(e.to_string()))
    }

    /// Validates into SI parameters.
    pub fn to_params(&self) -> Result<ImuParams, ImuError> {
        let (lo, hi) = RATE_RANGE_HZ;
        if !(lo..=hi).contains(&self.rate_hz) {
            return Err(field_err(
                "imu.rate_hz",
                format!("must be in [{lo}, {hi}] Hz, got {}", self.rate_hz),
            ));
        }
        let delays = TriadDelays {
            accel_delay_ns: self.accel_delay_ns,
            gyro_delay_ns: self.gyro_delay_ns,
        };
        if let Some(e) = delays.out_of_range(MAX_ABS_DELAY_NS.unsigned_abs()) {
            return Err(field_err(
                &format!("imu.{}_delay_ns[{}]", e.triad, e.axis),
                format!(
                    "|delay| must be <= {MAX_ABS_DELAY_NS} ns, got {}",
                    e.value_ns
                ),
            ));
        }
        let a = &self.accel_errors;
        let g = &self.gyro_errors;
        let accel = ChannelErrors {
            bias: check3("imu.accel_errors.bias_mps2", a.bias_mps2, 100.0)?,
            matrix: sensor_matrix("imu.accel_errors", a.scale_factor_ppm, a.misalignment_urad)?,
            white_density: nonneg3("imu.accel_errors.vrw_mps_sqrt_h", a.vrw_mps_sqrt_h, 100.0)?
                / SQRT_S_PER_SQRT_H,
            bias_rw_density: nonneg3(
                "imu.accel_errors.bias_rw_mps2_sqrt_h",
                a.bias_rw_mps2_sqrt_h,
                100.0,
            )? / SQRT_S_PER_SQRT_H,
            quantum: nonneg3("imu.accel_errors.quantum_mps", a.quantum_mps, 1.0)?,
        };
        let gyro = ChannelErrors {
            bias: check3("imu.gyro_errors.bias_deg_h", g.bias_deg_h, 1e6)?.map(deg_h_to_rad_s),
            matrix: sensor_matrix("imu.gyro_errors", g.scale_factor_ppm, g.misalignment_urad)?,
            white_density: nonneg3("imu.gyro_errors.arw_deg_sqrt_h", g.arw_deg_sqrt_h, 1e3)?
                .map(deg_to_rad)
                / SQRT_S_PER_SQRT_H,
            bias_rw_density: nonneg3(
                "imu.gyro_errors.bias_rw_deg_h_sqrt_h",
                g.bias_rw_deg_h_sqrt_h,
                1e6,
            )?
            .map(deg_h_to_rad_s)
                / SQRT_S_PER_SQRT_H,
            quantum: nonneg3("imu.gyro_errors.quantum_rad", g.quantum_rad, 1.0)?,
        };
        Ok(ImuParams {
            rate_hz: self.rate_hz,
            form: self.form,
            delays,
            errors: ErrorModel {
                accel,
                gyro,
                seed: self.seed,
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(toml: &str) -> String {
        match ImuConfig::from_toml(toml).and_then(|c| c.to_params()) {
            Ok(_) => panic!("accepted: {toml}"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn defaults_are_an_ideal_imu() {
        let p = ImuConfig::from_toml("rate_hz = 1000")
            .unwrap()
            .to_params()
            .unwrap();
        assert_eq!(p, ImuParams::ideal(1000, OutputForm::Increments));
    }

    #[test]
    fn bad_values_name_the_field_and_the_limit() {
        let e = err("rate_hz = 0");
        assert!(
            e.contains("imu.rate_hz") && e.contains("[1, 200000]"),
            "{e}"
        );
        let e = err("rate_hz = 1000\naccel_delay_ns = [0, 2000000000, 0]");
        assert!(
            e.contains("imu.accel_delay_ns[2]") && e.contains("1000000000"),
            "{e}"
        );
        let e =
            err("rate_hz = 1000\n[gyro_errors]\nmisalignment_urad = [[1.0,0,0],[0,0,0],[0,0,0]]");
        assert!(
            e.contains("misalignment_urad[1][1]") && e.contains("diagonal"),
            "{e}"
        );
        let e = err("rate_hz = 1000\n[gyro_errors]\narw_deg_sqrt_h = [0.1, -0.1, 0.1]");
        assert!(e.contains("arw_deg_sqrt_h[2]") && e.contains(">= 0"), "{e}");
        let e = err("rate_hz = 1000\n[accel_errors]\nbias_mps2 = [0.0, nan, 0.0]");
        assert!(e.contains("bias_mps2[2]") && e.contains("finite"), "{e}");
        let e = err("rate_hz = 1000\nform = \"deltas\"");
        assert!(e.contains("unknown variant `deltas`"), "{e}");
        let e = err("rate_hz = 1000\ngyro_delay = [0, 0, 0]");
        assert!(e.contains("unknown field `gyro_delay`"), "{e}");
    }

    #[test]
    fn edge_units_convert_to_si() {
        // 1 deg/h = pi/180/3600 rad/s; ARW 1 deg/sqrt(h) = pi/180/60 rad/sqrt(s).
        let p = ImuConfig::from_toml(
            "rate_hz = 100\n[gyro_errors]\nbias_deg_h = [1, 0, 0]\narw_deg_sqrt_h = [1, 0, 0]\n\
             scale_factor_ppm = [10, 0, 0]",
        )
        .unwrap()
        .to_params()
        .unwrap();
        let g = &p.errors.gyro;
        assert!((g.bias.x - std::f64::consts::PI / 180.0 / 3600.0).abs() < 1e-20);
        assert!((g.white_density.x - std::f64::consts::PI / 180.0 / 60.0).abs() < 1e-18);
        assert!((g.matrix[(0, 0)] - 1.00001).abs() < 1e-15);
    }
}
