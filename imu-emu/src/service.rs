//! The `imu-emu` service over Zenoh: the IMU's run
//! ([`sinsbench_cores::imu::ImuCore`], every rule of it) under the one driver.

pub use sinsbench_cores::imu::{ImuConfig, ImuCore, ImuError, ImuOutcome};

/// Runs the IMU until its plan (and tail) is sampled or a signal comes.
pub async fn run(
    cfg: ImuConfig,
    session: &zenoh::Session,
    shutdown: tokio::sync::watch::Receiver<bool>,
) -> anyhow::Result<ImuOutcome> {
    Ok(sinsbench_bus::driver::run(session, ImuCore::new(cfg), shutdown).await??)
}

/// The ROS 2 publisher GID of a session: its Zenoh id's 16 bytes (one publisher per
/// session).
pub fn ros2_gid(session: &zenoh::Session) -> [u8; sinsbench_proto::ros2::GID_LEN] {
    let mut gid = [0u8; sinsbench_proto::ros2::GID_LEN];
    let id = session.zid().to_le_bytes();
    let n = id.len().min(gid.len());
    gid[..n].copy_from_slice(&id[..n]);
    gid
}
