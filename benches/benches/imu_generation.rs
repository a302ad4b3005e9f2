//! IMU generation throughput: increments, all six channels delayed differently, every
//! instrument error on (target and figures: docs/benchmarks.md#imu-generation).
use criterion::{BatchSize, Criterion, Throughput, criterion_group, criterion_main};
use sinsbench_imu::{ImuConfig, generator::Imu};
use sinsbench_motion::BenchConfig;
use std::hint::black_box;
use std::sync::Arc;

const IMU: &str = r#"
rate_hz = 1000
form = "increments"
accel_delay_ns = [1000000, 500000, -250000]
gyro_delay_ns = [1000, -2000, 3000]
seed = 7
[gyro_errors]
bias_deg_h = [0.01, -0.02, 0.005]
scale_factor_ppm = [10.0, -20.0, 5.0]
misalignment_urad = [[0.0, 5.0, -3.0], [2.0, 0.0, 4.0], [-1.0, 6.0, 0.0]]
arw_deg_sqrt_h = [0.002, 0.002, 0.002]
bias_rw_deg_h_sqrt_h = [0.001, 0.001, 0.001]
quantum_rad = [1e-7, 1e-7, 1e-7]
[accel_errors]
bias_mps2 = [1e-3, -1e-3, 5e-4]
scale_factor_ppm = [50.0, 20.0, -30.0]
misalignment_urad = [[0.0, 10.0, 0.0], [0.0, 0.0, -10.0], [10.0, 0.0, 0.0]]
vrw_mps_sqrt_h = [0.01, 0.01, 0.01]
bias_rw_mps2_sqrt_h = [1e-4, 1e-4, 1e-4]
quantum_mps = [1e-5, 1e-5, 1e-5]
"#;

fn one_axis() -> &'static str {
    r#"
    [site]
    latitude_deg = 55.75
    longitude_deg = 37.62
    [table]
    lever_arm_body_m = [0.02, 0.01, -0.03]
    [[table.axis]]
    direction_enu = [0.0, 1.0, 0.0]
    max_rate_deg_s = 90.0
    max_accel_deg_s2 = 90.0
    [[plan.segment]]
    kind = "roll"
    axis = 1
    turns = 100
    "#
}

fn three_axis() -> &'static str {
    r#"
    [site]
    latitude_deg = 55.75
    longitude_deg = 37.62
    [table]
    [[table.axis]]
    direction_enu = [0.0, 0.0, 1.0]
    max_accel_deg_s2 = 100.0
    [[table.axis]]
    direction_enu = [1.0, 0.0, 0.0]
    initial_angle_deg = 30.0
    [[table.axis]]
    direction_enu = [0.0, 0.0, 1.0]
    max_accel_deg_s2 = 100.0
    [[plan.segment]]
    kind = "precession"
    outer_rate_deg_s = 60.0
    preset = "one_to_two"
    cone_angle_deg = 30.0
    duration_s = 600.0
    "#
}

fn bench(c: &mut Criterion) {
    const N: u64 = 10_000;
    let params = ImuConfig::from_toml(IMU).unwrap().to_params().unwrap();
    let mut group = c.benchmark_group("imu_generation");
    group.throughput(Throughput::Elements(N));
    for (name, table) in [
        ("roll_1axis_1khz", one_axis()),
        ("precession_3axis_1khz", three_axis()),
    ] {
        let plan = Arc::new(BenchConfig::from_toml(table).unwrap().to_plan().unwrap());
        let mut start = Imu::new(plan, params.clone());
        // Start inside the motion (past the ramps).
        for _ in 0..5_000 {
            start.next_sample();
        }
        group.bench_function(name, |b| {
            b.iter_batched(
                || start.clone(),
                |mut imu| {
                    for _ in 0..N {
                        black_box(imu.next_sample());
                    }
                    imu
                },
                BatchSize::LargeInput,
            )
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
