//! Instrument error model, applied to the exact (delayed) values of one triad.
//!
//! For increments over an interval h: `out = quantize(M v + b h + sqrt(h) q_w n)`, with
//! the bias random walk `b <- b + sqrt(h) q_b n'` before each sample and the
//! quantization residual carried into the next sample (so the running sum of the output
//! stays within one quantum of the running sum of the input). For rates:
//! `out = M v + b + q_w / sqrt(h) n`. `n`, `n'` are independent standard normals.

use nalgebra::{Matrix3, Vector3};
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_xoshiro::Xoshiro256PlusPlus;

/// Errors of one sensor triad, SI units (rad or m/s based).
#[derive(Clone, Debug, PartialEq)]
pub struct ChannelErrors {
    /// Constant bias (rad/s or m/s²).
    pub bias: Vector3<f64>,
    /// `I + scale factor + misalignment`.
    pub matrix: Matrix3<f64>,
    /// White-noise density (rad/√s or m/s/√s).
    pub white_density: Vector3<f64>,
    /// Bias random-walk density (rad/s/√s or m/s²/√s).
    pub bias_rw_density: Vector3<f64>,
    /// Increment quantum (rad or m/s); 0 = none.
    pub quantum: Vector3<f64>,
}

impl Default for ChannelErrors {
    fn default() -> Self {
        Self {
            bias: Vector3::zeros(),
            matrix: Matrix3::identity(),
            white_density: Vector3::zeros(),
            bias_rw_density: Vector3::zeros(),
            quantum: Vector3::zeros(),
        }
    }
}

impl ChannelErrors {
    /// True when the triad is ideal.
    pub fn is_ideal(&self) -> bool {
        *self == Self::default()
    }
}

/// Errors of both triads and the noise seed.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ErrorModel {
    pub accel: ChannelErrors,
    pub gyro: ChannelErrors,
    pub seed: u64,
}

/// Running state of one triad's errors for one output form.
#[derive(Clone, Debug)]
pub struct ChannelState {
    params: ChannelErrors,
    ideal: bool,
    bias_walk: Vector3<f64>,
    residual: Vector3<f64>,
    rng: Xoshiro256PlusPlus,
}

impl ChannelState {
    /// A fresh state; `stream` separates the noise streams of the triads and forms.
    pub fn new(params: ChannelErrors, seed: u64, stream: u64) -> Self {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        for _ in 0..stream {
            rng.jump();
        }
        Self {
            ideal: params.is_ideal(),
            params,
            bias_walk: Vector3::zeros(),
            residual: Vector3::zeros(),
            rng,
        }
    }

    fn normal3(&mut self) -> Vector3<f64> {
        Vector3::from_fn(|_, _| StandardNormal.sample(&mut self.rng))
    }

    fn step_bias(&mut self, h: f64) -> Vector3<f64> {
        if self.params.bias_rw_density != Vector3::zeros() {
            let n = self.normal3();
            self.bias_walk += (self.params.bias_rw_density * h.sqrt()).component_mul(&n);
        }
        self.params.bias + self.bias_walk
    }

    /// Measured increment over an interval `h` from the exact increment `v`.
    pub fn increment(&mut self, v: Vector3<f64>, h: f64) -> Vector3<f64> {
        if self.ideal {
            return v;
        }
        let b = self.step_bias(h);
        let mut out = self.params.matrix * v + b * h;
        if self.params.white_density != Vector3::zeros() {
            let n = self.normal3();
            out += (self.params.white_density * h.sqrt()).component_mul(&n);
        }
        for i in 0..3 {
            let q = self.params.quantum[i];
            if q > 0.0 {
                let total = out[i] + self.residual[i];
                let quantized = (total / q).round() * q;
                self.residual[i] = total - quantized;
                out[i] = quantized;
            }
        }
        out
    }

    /// Measured rate at a sample from the exact rate `v`; `h` is the sample interval
    /// (the white noise of a sample has standard deviation `density / sqrt(h)`).
    pub fn rate(&mut self, v: Vector3<f64>, h: f64) -> Vector3<f64> {
        if self.ideal {
            return v;
        }
        let b = self.step_bias(h);
        let mut out = self.params.matrix * v + b;
        if self.params.white_density != Vector3::zeros() {
            let n = self.normal3();
            out += (self.params.white_density / h.sqrt()).component_mul(&n);
        }
        out
    }

    /// Quantization residual carried to the next sample.
    pub fn residual(&self) -> Vector3<f64> {
        self.residual
    }
}
