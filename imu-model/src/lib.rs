//! The IMU model: the IMU on the table, sampled exactly from the analytic truth.
//!
//! - [`config`]: the `[imu]` part of a scenario (rate, output form, per-axis delays,
//!   instrument errors), validated into [`ImuParams`].
//! - [`generator`]: [`Imu`] produces samples `k = 1, 2, ...` at `t_k = k / rate_hz`:
//!   instantaneous rates at `t_k - tau_i` and/or increments over
//!   `[t_{k-1} - tau_i, t_k - tau_i]`, computed by Gauss–Legendre quadrature of the truth
//!   on each analytic piece of the motion (docs/physics.md#delay-model).
//! - [`errors`]: biases, scale factor and misalignment, white noise, bias random walk,
//!   quantization with carried residual; off by default, seeded.
//!
//! - [`wire`]: batches to and from the wire schema (`TryFrom` validates).
//!
//! Science only: no IO, no tokio, no zenoh. The `imu-emu` service uses it.

pub mod config;
pub mod errors;
pub mod generator;
pub mod wire;

pub use config::{ImuConfig, ImuError, ImuParams, OutputForm};
pub use generator::{Imu, ImuSample, Increments, Rates};
