//! The live view's conversions (`sinsbench_record::view`): pure functions of the run's
//! messages into Foxglove's schemas and the flat display messages, checked without a
//! network.

use nalgebra::{Rotation3, Vector3 as V3};
use sinsbench_imu::wire::ImuBatch;
use sinsbench_motion::Plan;
use sinsbench_motion::table::{AxisLimits, GimbalAxis, Site, Table};
use sinsbench_proto::v1;
use sinsbench_record::message_type;
use sinsbench_record::view::{
    self, ErrorsView, Geometry, MAX_STATUS_MESSAGE, StatusView, imu_views,
};

/// A three-axis table at these initial angles, with a tilted mount.
fn three_axis_plan(angles: [f64; 3]) -> Plan {
    let dirs = [V3::z(), V3::new(1.0, 0.0, 0.0), V3::new(0.0, 0.6, 0.8)];
    let axes = dirs
        .iter()
        .zip(angles)
        .enumerate()
        .map(|(k, (d, a))| GimbalAxis {
            name: format!("axis{k}"),
            direction_parent: *d,
            limits: AxisLimits::default(),
            initial_angle_rad: a,
        })
        .collect();
    let site = Site {
        latitude_rad: 0.8,
        longitude_rad: 0.2,
        height_m: 100.0,
    };
    let mount = Rotation3::from_euler_angles(0.01, -0.02, 0.03).into_inner();
    let table = Table::new(site, axes, mount, V3::zeros(), None);
    Plan::new(table, Vec::new()).unwrap()
}

#[test]
fn the_transforms_compose_to_the_truths_attitude() {
    // docs/physics.md#frames: nav_from_body is the product of the gimbals'
    // rotations about their axes (in their parents' frames), outer first, and the
    // mount. The view's links must multiply to the matrix the truth evaluates at
    // these angles; 1e-12 is a few roundings of unit-sized products (quaternions
    // against matrices).
    for angles in [[0.0, 0.0, 0.0], [0.3, -1.2, 2.9], [-3.0, 0.7, 6.0]] {
        let plan = three_axis_plan(angles);
        let g = Geometry::of(&plan);
        assert_eq!(g.axes(), 3);
        let truth = plan.kinematics(0.0).nav_from_body;
        let diff = (g.enu_from_imu(&angles) - truth).abs().max();
        assert!(diff < 1e-12, "{angles:?}: {diff:e}");
    }
    let g = Geometry::of(&three_axis_plan([0.0; 3]));
    let tf = g.transforms(&[0.1, 0.2, 0.3], 5_000_000_123);
    let names: Vec<_> = tf
        .transforms
        .iter()
        .map(|t| (t.parent_frame_id.as_str(), t.child_frame_id.as_str()))
        .collect();
    assert_eq!(
        names,
        [
            ("enu", "gimbal_1"),
            ("gimbal_1", "gimbal_2"),
            ("gimbal_2", "gimbal_3"),
            ("gimbal_3", "imu")
        ]
    );
    let ts = tf.transforms[0].timestamp.unwrap();
    assert_eq!((ts.sec(), ts.nsec()), (5, 123));
    assert_eq!(g.scene(0).entities.len(), 5);
}

#[test]
fn foreign_values_are_refused_with_the_field() {
    let mut m = v1::ErrorSample {
        algorithm: "x".into(),
        vel_err_enu_mps: Some(v1::Vec3 {
            x: f64::NAN,
            y: 0.0,
            z: 0.0,
        }),
        ..Default::default()
    };
    let e = ErrorsView::try_from(&m).unwrap_err();
    assert!(e.contains("vel_err_enu_mps"), "{e}");
    m.vel_err_enu_mps = None;
    m.algorithm = "a/b".into();
    assert!(ErrorsView::try_from(&m).unwrap_err().contains("algorithm"));
    let s = StatusView::from(&v1::RunStatus {
        state: 99,
        message: "y".repeat(10_000),
        ..Default::default()
    });
    assert!(s.state.contains("99") && s.message.ends_with("[cut]"));
    assert!(s.message.len() < MAX_STATUS_MESSAGE + 10);
}

#[test]
fn an_increment_stream_is_shown_as_mean_rates_decimated() {
    use sinsbench_imu::wire::BatchHeader;
    use sinsbench_imu::{ImuSample, Increments, OutputForm};
    let samples: Vec<ImuSample> = (1..=100)
        .map(|k| ImuSample {
            index: k,
            t_ns: k as i64 * 1_000_000,
            increments: Some(Increments {
                dtheta_body_rad: V3::new(1e-3, 0.0, 0.0),
                dv_body_mps: V3::new(0.0, 0.0, 9.8e-3),
            }),
            rates: None,
        })
        .collect();
    let batch = ImuBatch {
        header: BatchHeader {
            seq: 0,
            first_index: 1,
            rate_hz: 1000,
            form: OutputForm::Increments,
            delays: Default::default(),
            plan_revision: 0,
        },
        samples,
    };
    let (v, next) = imu_views(&batch, 0.0, 0.02);
    // 0.001, 0.021, 0.041, 0.061, 0.081: one every 20 ms of plan time. The mean rates
    // are increments over the 1 ms interval (1e-3 rad → 1 rad/s, 9.8e-3 m/s → 9.8
    // m/s²): 1e-12 leaves room for the rounding of that division and of the sums.
    assert_eq!(v.len(), 5);
    assert!((next - 0.101).abs() < 1e-12);
    assert!((v[0].omega_body_x_rad_s - 1.0).abs() < 1e-12);
    assert!((v[0].f_body_z_mps2 - 9.8).abs() < 1e-12);
}

#[test]
fn every_view_topic_is_a_display_topic_of_the_layout() {
    // The layout skips topics starting with '/' when the run is read back.
    for t in view::TOPICS {
        assert!(t.starts_with('/') && message_type(t).is_none(), "{t}");
    }
}
