//! Scoring of one solution per IMU sample: its errors against the truth, the linear
//! error model stepped beside it with the delay forcing, the segment and drift
//! bookkeeping (target and figures: docs/benchmarks.md#scoring).
//!
//! Three workloads: the 1 h bench scenario's roll (one accelerometer delay group, the
//! end-to-end benchmark's load), a 1-axis roll with a lever arm and six different
//! delays, and a 3-axis 1:2 precession with six different delays.
use criterion::{BatchSize, Criterion, Throughput, criterion_group, criterion_main};
use sinsbench_imu::{ImuConfig, ImuParams};
use sinsbench_motion::{BenchConfig, Plan};
use sinsbench_nav::errors::{initial_state, true_point};
use sinsbench_nav::session::Scorer;
use sinsbench_nav::{NavOptions, NavState};
use std::hint::black_box;
use std::sync::Arc;

const SIX_DELAYS: &str = r#"
rate_hz = 2000
form = "increments"
accel_delay_ns = [1000000, 500000, -250000]
gyro_delay_ns = [1000, -2000, 3000]
"#;

const BENCH_IMU: &str = r#"
rate_hz = 2000
form = "increments"
accel_delay_ns = [1000000, 1000000, 1000000]
"#;

const SITE: &str = r#"
[site]
latitude_deg = 55.75
longitude_deg = 37.62
height_m = 150.0
"#;

const BENCH_ROLL: &str = r#"
[table]
[[table.axis]]
direction_enu = [0.0, 1.0, 0.0]
max_rate_deg_s = 100.0
max_accel_deg_s2 = 100.0
[[plan.segment]]
kind = "hold"
duration_s = 2.0
[[plan.segment]]
kind = "roll"
axis = 1
turns = 1
rate_deg_s = 30.0
accel_deg_s2 = 30.0
[[plan.segment]]
kind = "hold"
duration_s = 2.0
"#;

const LEVER_ROLL: &str = r#"
[table]
lever_arm_body_m = [0.02, 0.01, -0.03]
[[table.axis]]
direction_enu = [0.0, 1.0, 0.0]
max_rate_deg_s = 90.0
max_accel_deg_s2 = 90.0
[[plan.segment]]
kind = "roll"
axis = 1
turns = 10
"#;

const PRECESSION: &str = r#"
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
duration_s = 60.0
"#;

fn bench(c: &mut Criterion) {
    const N: u64 = 10_000;
    let mut group = c.benchmark_group("scoring");
    group.throughput(Throughput::Elements(N));
    for (name, table, imu, skip) in [
        ("bench_roll_2khz", BENCH_ROLL, BENCH_IMU, 3_000),
        ("roll_lever_six_delays_2khz", LEVER_ROLL, SIX_DELAYS, 5_000),
        ("precession_six_delays_2khz", PRECESSION, SIX_DELAYS, 5_000),
    ] {
        let toml = format!("{SITE}{table}");
        let plan: Arc<Plan> = Arc::new(BenchConfig::from_toml(&toml).unwrap().to_plan().unwrap());
        let params: ImuParams = ImuConfig::from_toml(imu).unwrap().to_params().unwrap();
        let opts = NavOptions {
            series_every_s: Some(1.0),
            ..NavOptions::default()
        };
        let clock = params.clock();
        // Solutions: the truth itself (the cost of scoring does not depend on the values).
        let solution = |k: u64| -> NavState { initial_state(&true_point(&plan, clock.t_s(k))) };
        let mut start = Scorer::new(plan.clone(), params, opts);
        // Start inside the motion (past the ramps).
        for k in 1..=skip {
            start.score(k, &solution(k));
        }
        let states: Vec<NavState> = (skip + 1..=skip + N).map(solution).collect();
        group.bench_function(name, |b| {
            b.iter_batched(
                || start.clone(),
                |mut scorer| {
                    for (k, s) in (skip + 1..).zip(&states) {
                        scorer.score(k, s);
                    }
                    black_box(scorer.errors().vel_err_enu_mps);
                    scorer
                },
                BatchSize::LargeInput,
            )
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
