//! One strapdown step from increments with coning and sculling on (target and
//! figures: docs/benchmarks.md#strapdown-step).
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use nalgebra::{UnitQuaternion, Vector3};
use sinsbench_nav::{NavState, Strapdown, StrapdownOptions, VerticalChannel};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let h = 1e-3;
    let initial = NavState {
        t_s: 0.0,
        latitude_rad: 55.75f64.to_radians(),
        longitude_rad: 37.62f64.to_radians(),
        height_m: 150.0,
        vel_enu_mps: Vector3::zeros(),
        nav_from_body: UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3),
    };
    let opts = StrapdownOptions {
        vertical: VerticalChannel::Held,
        reference_height_m: 150.0,
        coning: true,
        sculling: true,
    };
    // A coning-and-sculling input: rates and specific force rotating in the body.
    const N: usize = 1000;
    let inputs: Vec<(Vector3<f64>, Vector3<f64>)> = (0..N)
        .map(|k| {
            let a = k as f64 * 0.01;
            (
                Vector3::new(0.5 * a.cos(), 0.5 * a.sin(), 0.1) * h,
                Vector3::new(0.3 * a.sin(), -0.2 * a.cos(), 9.81) * h,
            )
        })
        .collect();
    let mut group = c.benchmark_group("nav_step");
    group.throughput(Throughput::Elements(N as u64));
    group.bench_function("increments_coning_sculling", |b| {
        let mut nav = Strapdown::new(initial, opts);
        let mut t = 0.0;
        b.iter(|| {
            for (dth, dv) in &inputs {
                t += h;
                black_box(nav.step_increments(t, *dth, *dv, h));
            }
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
