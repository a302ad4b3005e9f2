//! Any bytes on the plan key: decoding never panics, and a plan that decodes is within
//! the plan bounds and gives a finite truth everywhere (sampled at its segment
//! boundaries, in between, and before and after it).
use sinsbench_motion::plan::{MAX_PLAN_DURATION_S, MAX_SEGMENTS};
use sinsbench_stream::decode_plan_bytes;

/// The target: one input as libFuzzer gives it.
pub fn check(data: &[u8]) {
    let Ok((m, plan)) = decode_plan_bytes(data) else {
        return;
    };
    assert!(plan.segments.len() <= MAX_SEGMENTS);
    let d = plan.duration_s();
    assert!(d.is_finite() && (0.0..=MAX_PLAN_DURATION_S).contains(&d));
    assert!(m.tail_s.is_finite() && m.truth_rate_hz.is_finite());
    let mut times = vec![-1.0, 0.0, d, d + 1.0];
    for s in plan.segments.iter().take(64) {
        times.extend([s.start_s, s.start_s + 0.37 * s.duration_s, s.end_s()]);
    }
    for t in times {
        let truth = plan.truth(t);
        assert!(truth.f_body_mps2.iter().all(|x| x.is_finite()), "f at {t}");
        assert!(
            truth.omega_ib_body_rad_s.iter().all(|x| x.is_finite()),
            "omega at {t}"
        );
        assert!(
            truth.kin.nav_from_body.iter().all(|x| x.is_finite()),
            "attitude at {t}"
        );
    }
}
