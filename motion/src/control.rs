//! Command mode without IO: the plan a table runs, grown by `RunControl` commands
//! (`start`, `run_segment`, `run_segment_toml`, `stop`). Every command is checked
//! against the table's limits and the plan bounds ([`Plan::new`]) before it changes
//! anything; a refused command leaves the plan as it was.

use crate::config::SegmentConfig;
use crate::plan::Plan;
use crate::wire::segment_from_wire;
use sinsbench_proto::v1;
use std::sync::Arc;

/// The plan being run and its revision.
#[derive(Clone, Debug)]
pub struct CommandedPlan {
    pub plan: Arc<Plan>,
    pub revision: u32,
    /// More segments may be commanded.
    pub open: bool,
}

/// What an accepted command did.
#[derive(Clone, Debug, PartialEq)]
pub struct Accepted {
    pub message: String,
    /// The first segment it appended (none for `stop`).
    pub first_new: Option<usize>,
}

impl CommandedPlan {
    /// Applies one command. `loaded` is the scenario's plan (what `start` appends);
    /// `now_s` is the current plan time in realtime pacing (segments never start
    /// before `now_s + lead_s`), `None` in fast pacing (segments follow each other
    /// directly). On success the revision is *not* advanced: the caller does that when
    /// it announces the new plan.
    pub fn apply(
        &mut self,
        cmd: &v1::RunControl,
        loaded: &Plan,
        now_s: Option<f64>,
        lead_s: f64,
    ) -> Result<Accepted, String> {
        use v1::run_control::Command;
        let Some(command) = &cmd.command else {
            return Err(
                "RunControl.command: missing (start, run_segment, run_segment_toml or stop)".into(),
            );
        };
        if !self.open {
            return Err("the run is stopping: no further commands are accepted".into());
        }
        let specs = match command {
            Command::Stop(_) => {
                self.open = false;
                return Ok(Accepted {
                    message: format!(
                        "stopping after the queued segments (plan ends at {:.6} s)",
                        self.plan.duration_s()
                    ),
                    first_new: None,
                });
            }
            Command::Start(_) => {
                if !self.plan.segments.is_empty() {
                    return Err("RunControl.start: the scenario's plan starts from the table's initial pose, so it is accepted only once and before any other segment".into());
                }
                if loaded.segments.is_empty() {
                    return Err(
                        "RunControl.start: the scenario has no [[plan.segment]] to start".into(),
                    );
                }
                loaded.specs()
            }
            Command::RunSegment(m) => {
                vec![segment_from_wire(m).map_err(|e| format!("RunControl.run_segment: {e}"))?]
            }
            Command::RunSegmentToml(text) => {
                let c = SegmentConfig::from_toml(text)
                    .map_err(|e| format!("RunControl.run_segment_toml: {e}"))?;
                let index = self.plan.segments.len() + 1;
                vec![
                    c.to_spec(&self.plan.table, self.plan.final_angles_rad(), index)
                        .map_err(|e| format!("RunControl.run_segment_toml: {e}"))?,
                ]
            }
        };
        let mut more = Vec::with_capacity(specs.len() + 1);
        if let Some(now) = now_s {
            let gap = now + lead_s - self.plan.duration_s();
            if gap > 0.0 {
                more.push(self.plan.hold_spec("wait for command", gap));
            }
        }
        let first_new = self.plan.segments.len() + more.len();
        more.extend(specs);
        let plan = self.plan.extended(more).map_err(|e| e.to_string())?;
        let s = &plan.segments[first_new];
        let message = format!(
            "segment {} ({}) queued: {:.6} s .. {:.6} s",
            first_new + 1,
            s.kind.name(),
            s.start_s,
            plan.duration_s()
        );
        self.plan = Arc::new(plan);
        Ok(Accepted {
            message,
            first_new: Some(first_new),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::BenchConfig;
    use v1::run_control::Command;

    fn loaded() -> Plan {
        BenchConfig::from_toml(
            r#"
            [site]
            latitude_deg = 55.75
            longitude_deg = 37.62
            height_m = 150.0
            [table]
            [[table.axis]]
            direction_enu = [0.0, 1.0, 0.0]
            max_rate_deg_s = 100.0
            max_accel_deg_s2 = 100.0
            [[plan.segment]]
            kind = "hold"
            duration_s = 2.0
            "#,
        )
        .and_then(|c| c.to_plan())
        .unwrap()
    }

    fn empty(plan: &Plan) -> CommandedPlan {
        CommandedPlan {
            plan: Arc::new(Plan::new(plan.table.clone(), vec![]).unwrap()),
            revision: 0,
            open: true,
        }
    }

    fn cmd(c: Command) -> v1::RunControl {
        v1::RunControl {
            command: Some(c),
            after_revision: None,
        }
    }

    const ROLL: &str = "kind = \"roll\"\naxis = 1\nturns = 1\nrate_deg_s = 30.0";

    #[test]
    fn segments_append_in_fast_pacing_and_bad_ones_leave_the_plan_alone() {
        let l = loaded();
        let mut run = empty(&l);
        let a = run
            .apply(&cmd(Command::RunSegmentToml(ROLL.into())), &l, None, 0.5)
            .unwrap();
        assert_eq!(a.first_new, Some(0));
        assert_eq!(run.plan.segments.len(), 1);
        let before = run.plan.clone();
        let too_fast = ROLL.replace("30.0", "300.0\naccel_deg_s2 = 100.0");
        let e = run
            .apply(&cmd(Command::RunSegmentToml(too_fast)), &l, None, 0.5)
            .unwrap_err();
        assert!(e.contains("max_rate_deg_s = 100"), "{e}");
        assert_eq!(run.plan, before);
        // `start` comes too late now.
        let e = run
            .apply(&cmd(Command::Start(true)), &l, None, 0.5)
            .unwrap_err();
        assert!(e.contains("only once"), "{e}");
        // An exact wire segment, as a foreign controller would send it.
        let wire = crate::wire::segment_to_wire(&before, 0);
        run.apply(&cmd(Command::RunSegment(wire)), &l, None, 0.5)
            .unwrap();
        assert_eq!(run.plan.segments.len(), 2);
        assert_eq!(run.plan.segments[1].start_s, before.duration_s());
        assert!(run.plan.first_change_after(&before).is_some());
        run.apply(&cmd(Command::Stop(true)), &l, None, 0.5).unwrap();
        assert!(!run.open);
        let e = run
            .apply(&cmd(Command::RunSegmentToml(ROLL.into())), &l, None, 0.5)
            .unwrap_err();
        assert!(e.contains("stopping"), "{e}");
        let e = empty(&l)
            .apply(&v1::RunControl::default(), &l, None, 0.5)
            .unwrap_err();
        assert!(e.contains("RunControl.command: missing"), "{e}");
    }

    #[test]
    fn realtime_segments_start_a_lead_after_the_command() {
        // At plan time 7.25 s with a 0.5 s lead, on an idle table: a hold of 7.75 s is
        // inserted before the commanded segment, which an IMU that has sampled up to
        // ~7.25 s can still take exactly.
        let l = loaded();
        let mut run = empty(&l);
        let a = run
            .apply(&cmd(Command::Start(true)), &l, Some(7.25), 0.5)
            .unwrap();
        assert_eq!(a.first_new, Some(1));
        assert_eq!(run.plan.segments[0].label, "wait for command");
        assert!((run.plan.segments[0].duration_s - 7.75).abs() < 1e-12);
        assert!((run.plan.segments[1].start_s - 7.75).abs() < 1e-12);
        let e = run
            .apply(&cmd(Command::Start(true)), &l, Some(8.0), 0.5)
            .unwrap_err();
        assert!(e.contains("only once"), "{e}");
        // While a queued segment still runs, the next one follows it directly.
        let end = run.plan.duration_s();
        run.apply(
            &cmd(Command::RunSegmentToml(ROLL.into())),
            &l,
            Some(8.0),
            0.5,
        )
        .unwrap();
        assert_eq!(run.plan.segments.len(), 3);
        assert_eq!(run.plan.segments[2].start_s, end);
    }
}
