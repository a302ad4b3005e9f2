//! The evaluator (`nav-eval`) over Zenoh: the evaluator's run
//! ([`sinsbench_cores::eval::EvalCore`], every rule of it: each algorithm's scoring,
//! how its stream arrived and ended, the reports) under the one driver.

pub use sinsbench_cores::eval::{
    EvalConfig, EvalCore, EvalError, EvalOutcome, Evaluation, MAX_ROS2_TOPICS, Ros2Odometry,
};

/// Scores the listed algorithms until the IMU stream has ended and each algorithm's
/// stream is complete, ended, gone or silent; or a signal comes.
pub async fn run(
    cfg: EvalConfig,
    session: &zenoh::Session,
    shutdown: tokio::sync::watch::Receiver<bool>,
) -> anyhow::Result<EvalOutcome> {
    Ok(sinsbench_bus::driver::run(session, EvalCore::new(cfg), shutdown).await??)
}
