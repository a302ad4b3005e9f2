//! The IMU's run, without IO (written next).
