//! The plan a process expects from its own scenario (docs/protocol.md, "The plan is
//! the scenario's"): every process that loaded the scenario knows the table's setup
//! (site, gimbals, mount, lever arm) and, in plan mode, every segment; a plan on the
//! wire that differs, from whatever session, is refused, and a restart resumes only the
//! scenario's plan. In command mode the segments are the commands', so only the setup
//! is the scenario's.

use prost::Message;
use sha2::{Digest, Sha256};
use sinsbench_motion::Plan;
use sinsbench_motion::wire::plan_to_wire;
use sinsbench_proto::v1;

/// The field number of `TablePlan.segments`.
const PLAN_SEGMENTS_FIELD: u32 = 2;

/// What a plan message must hold to be the scenario's.
#[derive(Clone, Debug, PartialEq)]
pub struct ExpectedPlan {
    setup: Option<v1::TableSetup>,
    /// `None` in command mode (the commands make the segments).
    segments: Option<Vec<v1::MotionSegment>>,
    hash: String,
    /// The size of the plan message the table sends (plan mode), with room for its
    /// scalars: a longer one is not the scenario's.
    max_bytes: usize,
}

/// Room for a plan message's scalars (pacing, start, tail, revision, open, truth rate:
/// at most 11 bytes each with their keys) and a start truth a little longer than the
/// one computed here.
const SCALAR_ROOM_BYTES: usize = 256;

/// The canonical hash of a plan message's setup and segments (SHA-256 of their
/// protobuf encoding, as a plan built from them encodes them), in hex: the same for
/// every process that built the same plan, whatever its pacing, start time or revision.
pub fn plan_hash(m: &v1::TablePlan) -> String {
    let canonical = v1::TablePlan {
        setup: m.setup.clone(),
        segments: m.segments.clone(),
        ..Default::default()
    };
    let digest = Sha256::digest(canonical.encode_to_vec());
    digest.iter().map(|b| format!("{b:02x}")).collect()
}

impl ExpectedPlan {
    /// The scenario's `plan`; `command_mode`: its segments are the commands', not
    /// the plan's.
    pub fn of(plan: &Plan, command_mode: bool) -> Self {
        let w = plan_to_wire(plan);
        let hash = plan_hash(&w);
        let max_bytes = w.encoded_len() + SCALAR_ROOM_BYTES;
        Self {
            setup: w.setup,
            segments: (!command_mode).then_some(w.segments),
            hash,
            max_bytes,
        }
    }

    /// Whether the plan message `bytes` can be the scenario's, judged from its size
    /// and its number of segments read off the wire format, before it is decoded (a
    /// forged plan of 100 000 segments is refused without building any of them).
    pub fn precheck(&self, bytes: &[u8]) -> Result<(), String> {
        let segments = sinsbench_proto::wire::count_field(bytes, PLAN_SEGMENTS_FIELD)
            .ok_or("a plan message that is not well-formed protobuf")?;
        match &self.segments {
            Some(s) if segments != s.len() => Err(format!(
                "a plan of {segments} segments, not the scenario's {} (not decoded)",
                s.len()
            )),
            Some(_) if bytes.len() > self.max_bytes => Err(format!(
                "a plan message of {} bytes, the scenario's is at most {} (not decoded)",
                bytes.len(),
                self.max_bytes
            )),
            None if segments > sinsbench_motion::plan::MAX_SEGMENTS => Err(format!(
                "a plan of {segments} segments, at most {} (not decoded)",
                sinsbench_motion::plan::MAX_SEGMENTS
            )),
            _ => Ok(()),
        }
    }

    /// The hash of the scenario's plan ([`plan_hash`]; in command mode, of its setup
    /// and the segments the scenario itself holds).
    pub fn hash(&self) -> &str {
        &self.hash
    }

    /// Whether `m` is the scenario's plan; if not, what differs.
    pub fn check(&self, m: &v1::TablePlan) -> Result<(), String> {
        let differs = |what: &str| {
            Err(format!(
                "a plan whose {what} is not the scenario's (plan hash {}, the scenario's {})",
                plan_hash(m),
                self.hash
            ))
        };
        if m.setup != self.setup {
            let (a, b) = (m.setup.as_ref(), self.setup.as_ref());
            let what = match (a, b) {
                (Some(a), Some(b)) if a.site != b.site => "site",
                (Some(a), Some(b)) if a.axes != b.axes => "table (its gimbal axes)",
                (Some(a), Some(b)) if a.inner_from_body_rows != b.inner_from_body_rows => {
                    "IMU mount"
                }
                _ => "table setup",
            };
            return differs(what);
        }
        match &self.segments {
            Some(s) if m.open => differs(&format!(
                "mode (open, for commands; the scenario's plan of {} segments is closed)",
                s.len()
            )),
            Some(s) if *s != m.segments => differs("segments"),
            // Command mode: open while commands come, closed once stopped.
            _ => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(lat_deg: f64, hold_s: f64) -> Plan {
        let toml = format!(
            r#"
            [site]
            latitude_deg = {lat_deg}
            longitude_deg = 30.0
            [table]
            [[table.axis]]
            direction_enu = [0.0, 1.0, 0.0]
            [[plan.segment]]
            kind = "hold"
            duration_s = {hold_s}
            "#
        );
        sinsbench_motion::config::BenchConfig::from_toml(&toml)
            .and_then(|c| c.to_plan())
            .unwrap()
    }

    #[test]
    fn the_scenarios_plan_passes_whatever_its_pacing_start_or_tail() {
        let p = plan(55.0, 2.0);
        let e = ExpectedPlan::of(&p, false);
        let mut m = plan_to_wire(&p);
        m.pacing = v1::Pacing::Realtime as i32;
        m.start_unix_ns = 123;
        m.tail_s = 4.0;
        m.truth_rate_hz = 50.0;
        assert_eq!(e.check(&m), Ok(()));
        assert_eq!(plan_hash(&m), e.hash());
        assert_eq!(e.hash().len(), 64);
        assert_eq!(e.precheck(&m.encode_to_vec()), Ok(()));
    }

    #[test]
    fn a_plan_of_other_length_or_size_is_refused_before_it_is_decoded() {
        let p = plan(55.0, 2.0);
        let e = ExpectedPlan::of(&p, false);
        let mut big = plan_to_wire(&p);
        let seg = big.segments[0].clone();
        big.segments = vec![seg; 100_000];
        let why = e.precheck(&big.encode_to_vec()).unwrap_err();
        assert!(
            why.contains("100000 segments") && why.contains("not decoded"),
            "{why}"
        );
        // The right count, but padded far past the scenario's size.
        let mut padded = plan_to_wire(&p);
        padded.start_truth.as_mut().unwrap().axis_angle_rad = vec![0.0; 10_000];
        let why = e.precheck(&padded.encode_to_vec()).unwrap_err();
        assert!(why.contains("bytes"), "{why}");
        assert!(e.precheck(&[0xff; 3]).is_err());
        // Command mode: any number of segments up to the plan bound.
        let c = ExpectedPlan::of(&p, true);
        assert_eq!(c.precheck(&big.encode_to_vec()), Ok(()));
        big.segments.push(big.segments[0].clone());
        assert!(c.precheck(&big.encode_to_vec()).is_err());
    }

    #[test]
    fn another_site_or_motion_or_mode_is_refused_naming_what_differs() {
        let e = ExpectedPlan::of(&plan(55.0, 2.0), false);
        let site = e.check(&plan_to_wire(&plan(10.0, 2.0))).unwrap_err();
        assert!(site.contains("site") && site.contains(e.hash()), "{site}");
        let seg = e.check(&plan_to_wire(&plan(55.0, 3.0))).unwrap_err();
        assert!(seg.contains("segments"), "{seg}");
        let mut open = plan_to_wire(&plan(55.0, 2.0));
        open.open = true;
        assert!(e.check(&open).unwrap_err().contains("mode"));
    }

    #[test]
    fn in_command_mode_only_the_setup_is_the_scenarios() {
        let e = ExpectedPlan::of(&plan(55.0, 2.0), true);
        let mut m = plan_to_wire(&plan(55.0, 7.0));
        m.open = true;
        assert_eq!(e.check(&m), Ok(()));
        m.open = false;
        assert_eq!(e.check(&m), Ok(()), "closed by a stop command");
        let mut far = plan_to_wire(&plan(10.0, 7.0));
        far.open = true;
        assert!(e.check(&far).unwrap_err().contains("site"));
    }
}
