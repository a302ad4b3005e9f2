//! `perf-report`'s statistics (`sinsbench_benches::timing`).
use sinsbench_benches::timing::{median, quantile};

#[test]
fn median_and_quantiles_by_rank() {
    assert_eq!(median(&mut [3.0, 1.0, 2.0]), 2.0);
    assert_eq!(median(&mut [4.0, 1.0, 2.0, 3.0]), 2.5);
    assert!(median(&mut []).is_nan());
    let mut v: Vec<f64> = (1..=100).map(f64::from).collect();
    assert_eq!(quantile(&mut v, 0.99), 99.0);
    assert_eq!(quantile(&mut v, 1.0), 100.0);
    assert_eq!(quantile(&mut v, 0.0), 1.0);
}
