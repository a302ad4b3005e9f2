//! Wire conversions of IMU batches (`sinsbench.v1.ImuBatch`): encoding is infallible;
//! decoding (`TryFrom`) checks the header, the value counts and that every value is
//! finite.

use crate::{ImuSample, Increments, OutputForm, Rates};
use nalgebra::Vector3;
use sinsbench_proto::v1;
use sinsbench_proto::wire::{WireError, bad};

/// The most samples one batch may carry.
pub const MAX_BATCH_SAMPLES: u32 = 100_000;

/// The largest angular rate a batch may report (rad/s), in either form (an increment
/// at most this times the sample interval): far above any rate table, finite enough
/// that no error integrated from it overflows.
pub const MAX_ABS_RATE_RAD_S: f64 = 1e4;

/// The largest specific force a batch may report (m/s^2), in either form.
pub const MAX_ABS_SPECIFIC_FORCE_MPS2: f64 = 1e7;

/// What every batch says about the IMU.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BatchHeader {
    pub seq: u64,
    pub first_index: u64,
    pub rate_hz: u32,
    pub form: OutputForm,
    pub delays: sins_core::delays::TriadDelays,
    /// Revision of the table plan the samples measure.
    pub plan_revision: u32,
}

impl BatchHeader {
    /// The IMU parameters the header describes: rate, form and per-axis delays
    /// (instrument errors are not on the wire; a consumer needs none).
    pub fn imu_params(&self) -> crate::ImuParams {
        let mut p = crate::ImuParams::ideal(self.rate_hz, self.form);
        p.delays = self.delays;
        p
    }
}

/// A decoded batch.
#[derive(Clone, Debug, PartialEq)]
pub struct ImuBatch {
    pub header: BatchHeader,
    pub samples: Vec<ImuSample>,
}

/// Encodes consecutive samples as one batch.
pub fn batch_to_wire(header: &BatchHeader, samples: &[ImuSample]) -> v1::ImuBatch {
    let n = samples.len();
    let mut b = v1::ImuBatch {
        seq: header.seq,
        first_index: samples.first().map_or(header.first_index, |s| s.index),
        count: n as u32,
        sample_rate_hz: header.rate_hz,
        t_first_ns: samples.first().map_or(0, |s| s.t_ns),
        form: match header.form {
            OutputForm::Increments => v1::ImuForm::Increments,
            OutputForm::Rates => v1::ImuForm::Rates,
            OutputForm::Both => v1::ImuForm::Increments,
        } as i32,
        accel_delay_ns: header.delays.accel_delay_ns.to_vec(),
        gyro_delay_ns: header.delays.gyro_delay_ns.to_vec(),
        plan_revision: header.plan_revision,
        ..Default::default()
    };
    for s in samples {
        if let Some(x) = &s.increments {
            b.dtheta_body_rad
                .extend_from_slice(x.dtheta_body_rad.as_slice());
            b.dv_body_mps.extend_from_slice(x.dv_body_mps.as_slice());
        }
        if let Some(x) = &s.rates {
            b.omega_body_rad_s
                .extend_from_slice(x.omega_body_rad_s.as_slice());
            b.f_body_mps2.extend_from_slice(x.f_body_mps2.as_slice());
        }
    }
    b
}

impl TryFrom<&v1::ImuBatch> for ImuBatch {
    type Error = WireError;

    fn try_from(b: &v1::ImuBatch) -> Result<Self, WireError> {
        const M: &str = "ImuBatch";
        let (lo, hi) = crate::config::RATE_RANGE_HZ;
        if !(lo..=hi).contains(&b.sample_rate_hz) {
            return Err(bad(
                M,
                "sample_rate_hz",
                format!("must be in [{lo}, {hi}], got {}", b.sample_rate_hz),
            ));
        }
        let form = match v1::ImuForm::try_from(b.form) {
            Ok(v1::ImuForm::Increments) => OutputForm::Increments,
            Ok(v1::ImuForm::Rates) => OutputForm::Rates,
            _ => return Err(bad(M, "form", format!("unknown form {}", b.form))),
        };
        let three = |field: &str, v: &[i64]| -> Result<[i64; 3], WireError> {
            <[i64; 3]>::try_from(v).map_err(|_| bad(M, field, format!("3 values, got {}", v.len())))
        };
        let header = BatchHeader {
            seq: b.seq,
            first_index: b.first_index,
            rate_hz: b.sample_rate_hz,
            form,
            delays: sins_core::delays::TriadDelays {
                accel_delay_ns: three("accel_delay_ns", &b.accel_delay_ns)?,
                gyro_delay_ns: three("gyro_delay_ns", &b.gyro_delay_ns)?,
            },
            plan_revision: b.plan_revision,
        };
        if let Some(e) = header
            .delays
            .out_of_range(crate::config::MAX_ABS_DELAY_NS.unsigned_abs())
        {
            return Err(bad(
                M,
                format!("{}_delay_ns[{}]", e.triad, e.axis - 1),
                format!(
                    "|{}| ns exceeds {} ns",
                    e.value_ns,
                    crate::config::MAX_ABS_DELAY_NS
                ),
            ));
        }
        if b.count == 0 || b.count > MAX_BATCH_SAMPLES {
            return Err(bad(
                M,
                "count",
                format!("must be in [1, {MAX_BATCH_SAMPLES}], got {}", b.count),
            ));
        }
        let n = b.count as usize;
        if b.first_index == 0 || b.first_index.checked_add(b.count as u64).is_none() {
            return Err(bad(
                M,
                "first_index",
                format!(
                    "must be in [1, 2^64 - 1 - count], got {} with count {}",
                    b.first_index, b.count
                ),
            ));
        }
        let (a, c) = match form {
            OutputForm::Rates => (&b.omega_body_rad_s, &b.f_body_mps2),
            _ => (&b.dtheta_body_rad, &b.dv_body_mps),
        };
        if a.len() != 3 * n || c.len() != 3 * n {
            return Err(bad(
                M,
                "values",
                format!(
                    "{} samples need {} values per triad, got {} and {}",
                    n,
                    3 * n,
                    a.len(),
                    c.len()
                ),
            ));
        }
        // Increments are bounded by the rate bounds over one sample interval.
        let per = match form {
            OutputForm::Rates => 1.0,
            _ => 1.0 / f64::from(b.sample_rate_hz),
        };
        let (max_g, max_f) = (MAX_ABS_RATE_RAD_S * per, MAX_ABS_SPECIFIC_FORCE_MPS2 * per);
        let field = |rates: &'static str, incs: &'static str| match form {
            OutputForm::Rates => rates,
            _ => incs,
        };
        if let Some(i) = a.iter().position(|x| !(..=max_g).contains(&x.abs())) {
            return Err(bad(
                M,
                field("omega_body_rad_s", "dtheta_body_rad"),
                format!("value {i} = {} is not finite or exceeds {max_g:e}", a[i]),
            ));
        }
        if let Some(i) = c.iter().position(|x| !(..=max_f).contains(&x.abs())) {
            return Err(bad(
                M,
                field("f_body_mps2", "dv_body_mps"),
                format!("value {i} = {} is not finite or exceeds {max_f:e}", c[i]),
            ));
        }
        let clock = sins_core::clock::SampleClock::new(b.sample_rate_hz);
        let samples = (0..n)
            .map(|i| {
                let k = b.first_index + i as u64;
                let g = Vector3::new(a[3 * i], a[3 * i + 1], a[3 * i + 2]);
                let f = Vector3::new(c[3 * i], c[3 * i + 1], c[3 * i + 2]);
                let (increments, rates) = match form {
                    OutputForm::Rates => (
                        None,
                        Some(Rates {
                            omega_body_rad_s: g,
                            f_body_mps2: f,
                        }),
                    ),
                    _ => (
                        Some(Increments {
                            dtheta_body_rad: g,
                            dv_body_mps: f,
                        }),
                        None,
                    ),
                };
                ImuSample {
                    index: k,
                    t_ns: clock.t_ns(k),
                    increments,
                    rates,
                }
            })
            .collect();
        Ok(ImuBatch { header, samples })
    }
}
