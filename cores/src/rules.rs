//! The rules that decide a run, each in one place: how far the table's truth and the
//! IMU's samples may go now, when a consumer's stream is over, and which stream
//! positions a restarted publisher may trust.

use prost::Message;
use sinsbench_proto::keys::Keys;
use sinsbench_proto::v1;
use sinsbench_stream::{ExpectedPlan, Pipeline, decode_plan_bytes};
use std::collections::BTreeSet;
use std::time::Duration;

/// How far a stream of the plan (the truth, the IMU's samples) may go now.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Horizon {
    /// A closed plan: to its end and tail (plan time, s).
    End(f64),
    /// An open plan in fast pacing: what is queued (the plan's duration, s).
    Queued(f64),
    /// An open plan in realtime pacing: what the wall clock reached (the table rests
    /// between commands, and starts each new segment a lead ahead of its command).
    WallClock,
}

/// The horizon of a plan of `duration_s` and `tail_s`: all of a closed plan and its
/// tail; of an open one, what it covers (fast) or what the wall clock reached
/// (realtime).
pub fn horizon(open: bool, realtime: bool, duration_s: f64, tail_s: f64) -> Horizon {
    match (open, realtime) {
        (false, _) => Horizon::End(duration_s + tail_s),
        (true, false) => Horizon::Queued(duration_s),
        (true, true) => Horizon::WallClock,
    }
}

impl Horizon {
    /// The latest plan time it allows (s).
    pub fn limit_s(self) -> f64 {
        match self {
            Horizon::End(t) | Horizon::Queued(t) => t,
            Horizon::WallClock => f64::INFINITY,
        }
    }

    /// Whether plan time `t_s` may be produced now (a picosecond of slack absorbs the
    /// rounding of a tick's time).
    pub fn allows(self, t_s: f64) -> bool {
        t_s <= self.limit_s() + 1e-12
    }
}

/// Why a consumer's stream is over.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum End {
    /// The IMU's end-of-run came and every batch it announced was taken.
    Complete,
    /// The IMU's end-of-run came and the rest of the stream did not follow (counted
    /// lost).
    Drained,
    /// The IMU's token went away and it did not come back within the resume window.
    Gone,
    /// No batch for the silence timeout while the stream was expected to flow.
    Silent,
    /// No IMU batch at all within the ready timeout of the plan.
    NoImu,
}

/// How long the batch stream must be quiet after the IMU's token went before the loss
/// is taken (what was already on its way arrives first).
pub const GONE_QUIET: Duration = Duration::from_millis(200);

/// How long the batch stream must be quiet after the IMU's end-of-run before the
/// missing rest is taken as lost.
pub const DRAIN_QUIET: Duration = Duration::from_millis(500);

/// When a consumer's IMU stream is over: the stopping rules of nav-client and nav-eval.
#[derive(Clone, Debug)]
pub struct StreamEnd {
    silence: Duration,
    resume_window: Duration,
    /// No batch by then: [`End::NoImu`].
    first_batch_by: Duration,
    /// Since when the IMU has been gone (a restart may bring it back in the window).
    gone_since: Option<Duration>,
}

impl StreamEnd {
    /// The rules of a stream whose plan came at `plan_at`.
    pub fn new(
        plan_at: Duration,
        ready_timeout: Duration,
        silence: Duration,
        resume_window: Duration,
    ) -> Self {
        Self {
            silence,
            resume_window,
            first_batch_by: plan_at + ready_timeout,
            gone_since: None,
        }
    }

    /// Whether the stream is over at `now` and why. `idle`: the IMU is legitimately
    /// quiet (an open plan with nothing queued); `with_imu`: the consumer ends with
    /// the IMU's stream (nav-client; nav-eval waits for its algorithms instead).
    /// Silence counts only while the stream is expected to flow: the IMU has spoken,
    /// is not idle, is not gone and has not ended.
    pub fn check(
        &mut self,
        now: Duration,
        p: &Pipeline,
        idle: bool,
        with_imu: bool,
    ) -> Option<End> {
        if with_imu && p.imu_done() {
            return Some(End::Complete);
        }
        self.gone_since = match (p.stream.imu_gone, self.gone_since) {
            (true, None) => Some(now),
            (true, at) => at,
            (false, _) => None,
        };
        let quiet = p.quiet(now);
        if let Some(at) = self.gone_since
            && quiet > GONE_QUIET
            && now.saturating_sub(at) >= self.resume_window
        {
            return Some(End::Gone);
        }
        if with_imu && p.imu_end.is_some() && quiet > DRAIN_QUIET {
            return Some(End::Drained);
        }
        if p.header0.is_some()
            && p.imu_end.is_none()
            && quiet > self.silence
            && !idle
            && self.gone_since.is_none()
        {
            return Some(End::Silent);
        }
        if p.header0.is_none() && !p.open && now > self.first_batch_by {
            return Some(End::NoImu);
        }
        None
    }
}

/// Whether the end-of-run accounting counts the truth the table sent that never came:
/// the table streams truth, and the run was neither interrupted nor left by the IMU
/// (then the table's stream was cut short with it).
pub fn truth_counted(p: &Pipeline, interrupted: bool) -> bool {
    let truth_rate_hz = p.first.as_ref().map_or(0.0, |m| m.truth_rate_hz);
    truth_rate_hz > 0.0 && !interrupted && !p.stream.imu_gone
}

/// How long a consumer whose stream is over still waits for the table's end-of-run:
/// it follows the table's last truth message on the same session, so once it has come
/// every truth message sent has; the wait is bounded by the silence timeout (at least
/// 1 s), and there is none when the truth is not counted or the end is already here.
pub fn table_end_wait(p: &Pipeline, interrupted: bool, silence_timeout_s: f64) -> Duration {
    if truth_counted(p, interrupted) && !p.stream.table_end_of_run {
        Duration::from_secs_f64(silence_timeout_s.max(1.0))
    } else {
        Duration::ZERO
    }
}

/// Whether a token of one of `consumers` is up (a publisher stays until they are gone,
/// so that their reports are never cut short).
pub fn consumers_present<'a>(
    keys: &Keys,
    mut consumers: impl Iterator<Item = &'a str>,
    tokens: &BTreeSet<String>,
) -> bool {
    consumers.any(|c| {
        tokens
            .iter()
            .any(|t| keys.alive_of(t).is_some_and(|(p, _)| p == c))
    })
}

/// The most stream positions a restarted publisher reads (a forger's flood of
/// replies is cut here).
pub const MAX_POSITIONS: usize = 64;

/// The positions a restarted table or IMU may resume from: the replies on `ack/*` of a
/// session that holds the token of one of the run's `consumers`
/// (`alive/{process}/{zid}`, in `tokens`), that decode, and whose plan decodes and
/// passes the plan bounds. Everything else is named in the second list (and ignored).
pub fn trusted_positions(
    keys: &Keys,
    consumers: &[String],
    tokens: &BTreeSet<String>,
    expected: &ExpectedPlan,
    replies: &[crate::Reply],
) -> (Vec<v1::StreamPosition>, Vec<String>) {
    let zids: BTreeSet<&str> = tokens
        .iter()
        .filter_map(|t| keys.alive_of(t))
        .filter(|(p, _)| consumers.iter().any(|c| c == p))
        .filter_map(|(_, z)| z)
        .collect();
    let mut ok = Vec::new();
    let mut ignored = Vec::new();
    for r in replies.iter().take(MAX_POSITIONS) {
        let from = r.replier.as_deref().unwrap_or("an unnamed session");
        if !r.replier.as_deref().is_some_and(|z| zids.contains(z)) {
            ignored.push(format!(
                "a stream position from {from}, which holds no consumer's token ({consumers:?})"
            ));
            continue;
        }
        match v1::StreamPosition::decode(&*r.payload) {
            Ok(p) => match &p.plan {
                None => {} // a consumer that holds no plan: no run in progress for it
                Some(m) => match decode_plan_bytes(&m.encode_to_vec())
                    .map_err(|e| e.to_string())
                    .and_then(|(m, _)| expected.check(&m))
                {
                    Ok(()) => ok.push(p),
                    Err(e) => ignored.push(format!("the plan of {from}'s position: {e}")),
                },
            },
            Err(e) => ignored.push(format!("the stream position from {from}: {e}")),
        }
    }
    if replies.len() > MAX_POSITIONS {
        ignored.push(format!(
            "{} replies past the first {MAX_POSITIONS}",
            replies.len() - MAX_POSITIONS
        ));
    }
    (ok, ignored)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_horizon_of_each_kind_of_plan() {
        assert_eq!(horizon(false, false, 10.0, 2.0), Horizon::End(12.0));
        assert_eq!(horizon(false, true, 10.0, 2.0), Horizon::End(12.0));
        assert_eq!(horizon(true, false, 10.0, 2.0), Horizon::Queued(10.0));
        assert_eq!(horizon(true, true, 10.0, 2.0), Horizon::WallClock);
        assert!(Horizon::End(1.0).allows(1.0));
        // A tick's time is k / rate rounded: 1e-12 s of slack, not more.
        assert!(Horizon::End(1.0).allows(1.0 + 1e-13));
        assert!(!Horizon::End(1.0).allows(1.0 + 1e-9));
        assert!(Horizon::WallClock.allows(1e300));
    }

    fn position(next_index: u64) -> Vec<u8> {
        let plan = sinsbench_motion::wire::plan_to_wire(&crate::table::tests::hold_plan(1.0));
        v1::StreamPosition {
            process: "nav-client".into(),
            next_seq: 1,
            next_index,
            truth_received: 3,
            plan: Some(plan),
        }
        .encode_to_vec()
    }

    #[test]
    fn only_a_consumer_sessions_position_is_trusted() {
        let keys = Keys::new("p", "r").unwrap();
        let tokens: BTreeSet<String> = [
            keys.alive_source("nav-client", "aa"),
            keys.alive_source("imu-emu", "bb"),
            keys.alive("nav-eval"),
        ]
        .into_iter()
        .collect();
        let consumers = vec!["nav-client".to_string(), "nav-eval".to_string()];
        let reply = |replier: Option<&str>, payload: Vec<u8>| crate::Reply {
            payload,
            replier: replier.map(str::to_string),
        };
        let mut forged_plan = v1::StreamPosition::decode(&*position(5)).unwrap();
        forged_plan.plan.as_mut().unwrap().tail_s = -1.0;
        // A valid plan, but not the scenario's: another site.
        let mut elsewhere = v1::StreamPosition::decode(&*position(6)).unwrap();
        let setup = elsewhere.plan.as_mut().unwrap().setup.as_mut().unwrap();
        setup.site.as_mut().unwrap().latitude_rad = 0.17;
        let expected = ExpectedPlan::of(&crate::table::tests::hold_plan(1.0), false);
        let replies = vec![
            reply(Some("aa"), position(11)),
            // The IMU's own session is no consumer; an unknown one neither; nor one
            // that does not say who it is.
            reply(Some("bb"), position(12)),
            reply(Some("cc"), position(13)),
            reply(None, position(14)),
            // A consumer's reply that does not decode, or whose plan breaks a bound.
            reply(Some("aa"), vec![0xff, 0xff]),
            reply(Some("aa"), forged_plan.encode_to_vec()),
            reply(Some("aa"), elsewhere.encode_to_vec()),
        ];
        let (ok, ignored) = trusted_positions(&keys, &consumers, &tokens, &expected, &replies);
        assert_eq!(ok.len(), 1);
        assert_eq!(ok[0].next_index, 11);
        assert_eq!(ignored.len(), 6, "{ignored:?}");
        assert!(ignored[0].contains("bb"), "{ignored:?}");
        assert!(ignored[4].contains("tail_s"), "{ignored:?}");
        assert!(ignored[5].contains("site"), "{ignored:?}");
        // A flood is cut at MAX_POSITIONS, and says so.
        let flood: Vec<_> = (0..MAX_POSITIONS + 5)
            .map(|_| reply(Some("aa"), position(11)))
            .collect();
        let (ok, ignored) = trusted_positions(&keys, &consumers, &tokens, &expected, &flood);
        assert_eq!(ok.len(), MAX_POSITIONS);
        assert!(ignored.last().unwrap().contains("5 replies"), "{ignored:?}");
    }
}
