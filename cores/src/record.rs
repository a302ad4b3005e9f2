//! The recorder's core: every message on the run's keys handed to its service in
//! order of arrival, byte for byte, with the wall-clock time it came; its liveliness
//! token raised once it is subscribed (so a table that waits for `recorder` starts
//! after it); the end once each awaited process has sent its end-of-run and a short
//! drain has passed, at the timeout, or at a signal. The run's streams are counted by
//! the consumers' pipeline (lost or out-of-order batches and truth messages are in the
//! recording too, so they are reported, not hidden). The service writes the file; a
//! write that fails ends the recording with its cause ([`Event::OutputFailed`]).

use crate::{Action, Core, Deadline, Event, Now, Step, SubKind, Subscription, Wiring};
use sinsbench_nav::report::StreamStats;
use sinsbench_proto::keys::Keys;
use sinsbench_stream::{Msg, Pipeline};
use std::collections::{BTreeSet, VecDeque};
use std::time::Duration;

/// The process name of the recorder (its liveliness token `alive/recorder`).
pub const RECORDER: &str = "recorder";

/// How long the recorder keeps listening after the last awaited end-of-run.
pub const DRAIN: Duration = Duration::from_millis(300);

/// What the recorder runs.
#[derive(Clone, Debug)]
pub struct RecordConfig {
    pub keys: Keys,
    /// The recording ends once each of these has sent its end-of-run (`eor/{name}` or,
    /// for an algorithm, `nav/{name}/eor`), after [`DRAIN`].
    pub until: Vec<String>,
    /// It gives up (the file is closed, naming what never ended) after this long.
    pub timeout: Duration,
}

/// A message to write: its key, its bytes as they came, its arrival (Unix ns).
#[derive(Clone, Debug, PartialEq)]
pub struct Arrived {
    pub key: String,
    pub payload: Vec<u8>,
    pub unix_ns: u64,
}

/// How the recording ended.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordOutcome {
    /// Messages handed to the service.
    pub messages: u64,
    /// Processes in `until` whose end-of-run never came (timeout or signal).
    pub missing_end: Vec<String>,
    pub interrupted: bool,
    pub timed_out: bool,
    /// The run's streams as they arrived.
    pub stream: StreamStats,
    /// IMU samples the run needed that did not arrive.
    pub imu_samples_missing: u64,
    /// The write that failed, with its cause (the recording stopped there).
    pub write_failed: Option<String>,
}

impl RecordOutcome {
    /// Complete: every awaited end-of-run, no signal, no failed write, nothing lost.
    pub fn complete(&self) -> bool {
        let s = &self.stream;
        self.missing_end.is_empty()
            && !self.interrupted
            && self.write_failed.is_none()
            && s.lost_batches == 0
            && s.out_of_order_batches == 0
            && s.truth_lost == 0
            && self.imu_samples_missing == 0
    }
}

/// The recorder.
pub struct RecordCore {
    keys: Keys,
    pipeline: Pipeline,
    waiting: BTreeSet<String>,
    timeout: Duration,
    token_raised: bool,
    to_write: VecDeque<Arrived>,
    messages: u64,
    drain_from: Option<Duration>,
    interrupted: bool,
    write_failed: Option<String>,
}

impl RecordCore {
    pub fn new(cfg: RecordConfig) -> Self {
        // Passive: it records whatever is on the keys, so it checks no source ids.
        let pipeline = Pipeline::new(&cfg.keys, RECORDER, false);
        Self {
            pipeline,
            waiting: cfg.until.into_iter().collect(),
            keys: cfg.keys,
            timeout: cfg.timeout,
            token_raised: false,
            to_write: VecDeque::new(),
            messages: 0,
            drain_from: None,
            interrupted: false,
            write_failed: None,
        }
    }

    /// The process whose end-of-run `key` is, if it is one.
    fn ended<'k>(&self, key: &'k str) -> Option<&'k str> {
        match self.keys.relative(key)?.split('/').collect::<Vec<_>>()[..] {
            ["eor", name] | ["nav", name, "eor"] => Some(name),
            _ => None,
        }
    }

    fn on_message(&mut self, now: Now, key: &str, payload: &[u8]) {
        self.to_write.push_back(Arrived {
            key: key.to_string(),
            payload: payload.to_vec(),
            unix_ns: u64::try_from(now.unix_ns).unwrap_or(0),
        });
        self.messages += 1;
        let msg = Msg {
            key,
            payload,
            source: None,
        };
        self.pipeline.on_message(&msg, now.mono);
        if let Some(name) = self.ended(key)
            && self.waiting.remove(name)
            && self.waiting.is_empty()
        {
            self.drain_from = Some(now.mono);
        }
    }

    fn outcome(&mut self, timed_out: bool) -> RecordOutcome {
        // Every message is in already (the drain is over): nothing to wait for.
        let closing = self.pipeline.close(!self.interrupted);
        RecordOutcome {
            messages: self.messages,
            missing_end: std::mem::take(&mut self.waiting).into_iter().collect(),
            interrupted: self.interrupted,
            timed_out,
            stream: self.pipeline.stream.clone(),
            imu_samples_missing: closing
                .last_index
                .saturating_sub(self.pipeline.samples_received),
            write_failed: self.write_failed.take(),
        }
    }
}

impl Core for RecordCore {
    type Outcome = RecordOutcome;
    type Output = Arrived;

    fn wiring(&self) -> Wiring {
        Wiring {
            // Reliable, in order: a slow disk holds the publishers back, nothing is lost.
            subscriptions: vec![Subscription {
                key: self.keys.all(),
                kind: SubKind::Queue,
            }],
            ..Wiring::default()
        }
    }

    fn accepts(&self, _sub: crate::Id) -> bool {
        self.to_write.len() < crate::MAX_PENDING_ACTIONS && self.write_failed.is_none()
    }

    fn handle(&mut self, now: Now, event: Event<'_>) {
        match event {
            Event::Message { key, payload, .. } => self.on_message(now, key, payload),
            Event::OutputFailed { error } => {
                self.write_failed.get_or_insert(error);
            }
            Event::Shutdown => self.interrupted = true,
            _ => {}
        }
    }

    fn step(&mut self, now: Now) -> Step<RecordOutcome, Arrived> {
        if !self.token_raised {
            self.token_raised = true;
            return Step::Act(Action::DeclareToken(self.keys.alive(RECORDER)));
        }
        if self.write_failed.is_some() {
            return Step::Done(self.outcome(false));
        }
        // What came before the end is written first.
        if let Some(m) = self.to_write.pop_front() {
            return Step::Output(m);
        }
        let drained = self.drain_from.map(|t| t + DRAIN);
        if self.interrupted || drained.is_some_and(|t| now.mono >= t) {
            return Step::Done(self.outcome(false));
        }
        if now.mono >= self.timeout {
            return Step::Done(self.outcome(true));
        }
        let until = drained.map_or(self.timeout, |t| t.min(self.timeout));
        Step::Wait {
            until: Some(Deadline::coarse(until)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::Harness;
    use prost::Message;
    use sinsbench_proto::v1;

    fn core(until: &[&str]) -> Harness<RecordCore> {
        Harness::new(RecordCore::new(RecordConfig {
            keys: Keys::new("t", "r").unwrap(),
            until: until.iter().map(|s| s.to_string()).collect(),
            timeout: Duration::from_secs(60),
        }))
    }

    fn eor() -> Vec<u8> {
        v1::EndOfRun::default().encode_to_vec()
    }

    #[test]
    fn it_raises_its_token_first_then_writes_every_message_in_order_byte_for_byte() {
        let mut h = core(&["table-sim"]);
        let acts = h.run_until_wait();
        assert_eq!(
            acts,
            vec![Action::DeclareToken("t/r/alive/recorder".into())]
        );
        h.message(0, "t/r/imu/batch", &[1, 2, 3], Some(b"x"));
        h.message(0, "t/r/whatever", &[9], None);
        h.run_until_wait();
        let got: Vec<_> = h
            .outputs
            .iter()
            .map(|a| (a.key.as_str(), a.payload.clone()))
            .collect();
        assert_eq!(
            got,
            vec![("t/r/imu/batch", vec![1, 2, 3]), ("t/r/whatever", vec![9])]
        );
        assert_eq!(h.outputs[0].unix_ns, h.now.unix_ns as u64);
        assert!(h.done().is_none(), "no end-of-run yet");
    }

    #[test]
    fn it_ends_a_drain_after_the_last_awaited_end_of_run_and_keeps_what_came_meanwhile() {
        let mut h = core(&["table-sim", "py"]);
        h.run_until_wait();
        h.message(0, "t/r/eor/table-sim", &eor(), None);
        assert!(h.done().is_none(), "py has not ended");
        h.message(0, "t/r/nav/py/eor", &eor(), None);
        assert!(h.done().is_none());
        assert_eq!(h.wait_until().unwrap().at, DRAIN);
        h.advance(DRAIN / 2);
        h.message(0, "t/r/nav/py/report", &[7], None);
        assert!(h.done().is_none());
        h.advance(DRAIN / 2);
        let o = h.done().expect("drained");
        assert_eq!(h.outputs.len(), 3);
        assert!(o.missing_end.is_empty() && !o.interrupted && !o.timed_out);
        assert_eq!(o.messages, 3);
    }

    #[test]
    fn a_signal_or_the_timeout_names_what_never_ended_and_is_not_complete() {
        let mut h = core(&["table-sim", "imu-emu"]);
        h.run_until_wait();
        h.message(0, "t/r/eor/imu-emu", &eor(), None);
        h.event(Event::Shutdown);
        let o = h.done().unwrap();
        assert!(o.interrupted && !o.complete());
        assert_eq!(o.missing_end, vec!["table-sim".to_string()]);
        assert_eq!(h.outputs.len(), 1, "what came before the signal is written");

        let mut h = core(&["table-sim"]);
        h.run_until_wait();
        assert_eq!(h.wait_until().unwrap().at, Duration::from_secs(60));
        h.advance(Duration::from_secs(60));
        let o = h.done().unwrap();
        assert!(o.timed_out && !o.complete());
        assert_eq!(o.missing_end, vec!["table-sim".to_string()]);
    }

    #[test]
    fn a_failed_write_ends_the_recording_with_its_cause_and_takes_no_more() {
        let mut h = core(&["table-sim"]);
        h.run_until_wait();
        h.message(0, "t/r/imu/batch", &[1], None);
        h.event(Event::OutputFailed {
            error: "disk full".into(),
        });
        assert!(!h.core.accepts(0));
        let o = h.done().unwrap();
        assert_eq!(o.write_failed.as_deref(), Some("disk full"));
        assert!(!o.complete());
    }

    #[test]
    fn a_slow_writer_holds_the_stream_back_instead_of_growing() {
        let mut h = core(&["table-sim"]);
        h.run_until_wait();
        for i in 0..crate::MAX_PENDING_ACTIONS {
            h.core.handle(
                h.now,
                Event::Message {
                    sub: 0,
                    key: "t/r/imu/batch",
                    payload: &[i as u8],
                    source: None,
                    received_unix_ns: None,
                },
            );
        }
        assert!(
            !h.core.accepts(0),
            "full: the driver's queue holds the rest"
        );
        h.run_until_wait();
        assert!(h.core.accepts(0));
        assert_eq!(h.outputs.len(), crate::MAX_PENDING_ACTIONS);
    }

    #[test]
    fn a_lost_batch_is_counted_and_makes_the_recording_incomplete() {
        use crate::table::tests::hold_plan;
        use sinsbench_imu::generator::Imu;
        use sinsbench_imu::wire::{BatchHeader, batch_to_wire};
        use sinsbench_imu::{ImuParams, OutputForm};
        use std::sync::Arc;
        let run = |skip: Option<u64>| {
            let mut h = core(&["imu-emu"]);
            h.run_until_wait();
            let p = Arc::new(hold_plan(0.3));
            let plan = sinsbench_motion::wire::plan_to_wire(&p).encode_to_vec();
            h.message(0, "t/r/table/plan", &plan, None);
            let params = ImuParams::ideal(100, OutputForm::Increments);
            let mut imu = Imu::new(p, params.clone());
            for seq in 0..3 {
                let s: Vec<_> = (0..10).map(|_| imu.next_sample()).collect();
                let hd = BatchHeader {
                    seq,
                    first_index: s[0].index,
                    rate_hz: 100,
                    form: params.form,
                    delays: params.delays,
                    plan_revision: 0,
                };
                if Some(seq) != skip {
                    h.message(
                        0,
                        "t/r/imu/batch",
                        &batch_to_wire(&hd, &s).encode_to_vec(),
                        None,
                    );
                }
            }
            let end = v1::EndOfRun {
                process: "imu-emu".into(),
                last_seq: 2,
                batches: 3,
                last_sample_index: 30,
                reason: "plan complete".into(),
                ..Default::default()
            };
            h.message(0, "t/r/eor/imu-emu", &end.encode_to_vec(), None);
            h.advance(DRAIN);
            h.done().unwrap()
        };
        let whole = run(None);
        assert_eq!(whole.stream.batches, 3, "{:?}", whole.stream);
        assert!(whole.complete(), "{whole:?}");
        let gap = run(Some(1));
        assert_eq!(gap.stream.lost_batches, 1, "{:?}", gap.stream);
        assert_eq!(gap.imu_samples_missing, 10);
        assert!(!gap.complete());
    }
}
