//! One pass of the model fit over a record (docs/physics.md#model-fit): the prediction
//! of the covariance a plan will give (`estimator::predict`, one Gauss–Newton pass),
//! per IMU interval of the record (figures: docs/benchmarks.md#model-fit).
//!
//! Two workloads of 20 s at 1000 Hz, six different delays, delays and biases fitted:
//! a roll about a horizontal axis with the accelerometers at the axes' intersection
//! (the sensed values' time derivative analytic), and the same with a lever arm (the
//! derivative by central differences, two plan evaluations more per delay).
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use nalgebra::Vector3;
use sinsbench_imu::{ImuConfig, ImuParams};
use sinsbench_motion::{BenchConfig, Plan};
use sinsbench_nav::estimator::{self, EstimatorOptions, WhiteNoise};
use std::hint::black_box;

const IMU: &str = r#"
rate_hz = 1000
form = "increments"
accel_delay_ns = [640000, -180000, 1250000]
gyro_delay_ns = [-90000, 270000, 40000]
"#;

const ROLL: &str = r#"
[site]
latitude_deg = 55.75
longitude_deg = 37.62
height_m = 150.0
[table]
LEVER
[[table.axis]]
direction_enu = [0.0, 1.0, 0.0]
max_rate_deg_s = 60.0
max_accel_deg_s2 = 60.0
[[plan.segment]]
kind = "hold"
duration_s = 2.0
[[plan.segment]]
kind = "roll"
axis = 1
turns = 2
rate_deg_s = 60.0
accel_deg_s2 = 60.0
[[plan.segment]]
kind = "hold"
duration_s = 4.0
"#;

fn bench(c: &mut Criterion) {
    let params: ImuParams = ImuConfig::from_toml(IMU).unwrap().to_params().unwrap();
    let opts = EstimatorOptions {
        // Set D's white noise (docs/experiments.md).
        noise: Some(WhiteNoise {
            gyro_rad_sqrt_s: Vector3::repeat(0.002_f64.to_radians() / 60.0),
            accel_mps_sqrt_s: Vector3::repeat(0.003 / 60.0),
        }),
        ..EstimatorOptions::default()
    };
    let mut group = c.benchmark_group("model_fit");
    group.sample_size(10);
    for (name, lever) in [
        ("predict_roll_analytic_derivative", ""),
        (
            "predict_roll_lever_arm_central_difference",
            "lever_arm_body_m = [0.02, 0.01, -0.03]",
        ),
    ] {
        let toml = ROLL.replace("LEVER", lever);
        let plan: Plan = BenchConfig::from_toml(&toml).unwrap().to_plan().unwrap();
        let last = params.clock().last_index_at(plan.duration_s());
        group.throughput(Throughput::Elements(last));
        group.bench_function(name, |b| {
            b.iter(|| {
                let e = estimator::predict(&plan, &params, 1, last, &opts).unwrap();
                black_box(e.rank)
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
