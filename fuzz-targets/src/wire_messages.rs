//! Any bytes as the other messages a consumer decodes: truth, end-of-run, a foreign
//! solution (checked into a navigation state), a report, a ROS 2 `Odometry` (read by
//! the bounded CDR reader, then converted and checked as the solution it states).
//! Never a panic; a solution that passes the checks is finite.
use prost::Message;
use sinsbench_proto::v1;

/// The target: one input as libFuzzer gives it.
pub fn check(data: &[u8]) {
    let _ = v1::TruthState::decode(data);
    let _ = v1::EndOfRun::decode(data);
    let _ = v1::ErrorReport::decode(data);
    let _ = v1::RunControl::decode(data);
    if let Ok(m) = v1::NavSolution::decode(data) {
        for rate in [1, 100, 2000, 200_000] {
            if let Ok((_, st)) = sinsbench_nav::solution::check_solution(&m, &m.algorithm, rate) {
                assert!(st.vel_enu_mps.iter().all(|x| x.is_finite()));
                assert!(st.latitude_rad.is_finite() && st.height_m.is_finite());
            }
        }
    }
    if let Ok(o) = sinsbench_proto::ros2::Odometry::from_cdr(data) {
        let site = sinsbench_motion::table::Site {
            latitude_rad: 0.9,
            longitude_rad: 0.5,
            height_m: 150.0,
        };
        let frames = sinsbench_nav::solution::OdometryFrames {
            world_frame: o.header.frame_id.clone(),
            body_frame: o.child_frame_id.clone(),
        };
        for (origin, rate) in [(0, 1000), (1_700_000_000_000_000_000, 2000), (i64::MAX, 1)] {
            if let Ok(m) = sinsbench_nav::solution::solution_from_odometry(
                &o, "a", &site, origin, rate, &frames,
            ) && let Ok((_, st)) = sinsbench_nav::solution::check_solution(&m, "a", rate)
            {
                assert!(st.vel_enu_mps.iter().all(|x| x.is_finite()));
                assert!(st.latitude_rad.is_finite() && st.height_m.is_finite());
            }
        }
    }
}
