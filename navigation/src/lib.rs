//! Navigation: a full nonlinear SINS on WGS-84, its errors
//! against the table's truth, the paper's linear error model integrated alongside, and
//! the closed-form predictions (docs/physics.md).
//!
//! - [`strapdown`]: mechanization (two-sample coning, second-order rotation and
//!   two-sample sculling compensation, trapezoidal position; vertical channel held by
//!   default).
//! - [`compensation`]: advancing each channel by a known delay.
//! - [`errors`]: errors against the truth, heading-drift fit.
//! - [`linear_model`]: the 7-state error model with the delay forcing from the truth.
//! - [`predictions`]: closed forms (roll steps, unequal delays, rocking `J1` drift,
//!   precession mean forcing) and the three-roll estimator.
//! - [`session`]: the scorer (errors of any solution against the truth, the linear
//!   model, segment steps), a run fed sample by sample, and the in-process run.
//! - [`report`]: the run report (a public contract), written and read back typed.
//!
//! Science only: no IO but writing the report files, no tokio, no zenoh. The services
//! `nav-client` (our navigator) and `nav-eval` (scores any algorithm's published
//! solutions) use it.

pub mod bench_log;
pub mod compensation;
pub mod config;
pub mod errors;
pub mod estimator;
pub mod latency;
pub mod linear_model;
pub mod predictions;
pub mod report;
pub mod report_dir;
pub mod scorer;
pub mod session;
pub mod solution;
pub mod strapdown;

pub use report::Report;
pub use session::{KnownDelays, NavOptions, NavSession, run_in_process};
pub use strapdown::{NavState, Strapdown, StrapdownOptions, VerticalChannel};
