//! Any bytes as the other messages a consumer decodes: truth, end-of-run, a foreign
//! solution (checked into a navigation state), a report. Never a panic; a solution
//! that passes the checks is finite.
#![no_main]

use libfuzzer_sys::fuzz_target;
use prost::Message;
use sinsbench_proto::v1;

fuzz_target!(|data: &[u8]| {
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
});
