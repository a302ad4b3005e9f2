//! Test plans: sequences of motion segments on a table, checked against its limits.

use crate::error::TableError;
use crate::profile::{AxisKin, Profile};
use crate::table::Table;
use crate::truth::MAX_AXES;
use sins_core::units::rad_to_deg;

/// What a segment does, as named in configs and reports.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SegmentKind {
    Hold,
    Roll,
    Rotate,
    MoveTo,
    ConstantRate,
    Rocking,
    Precession,
}

impl SegmentKind {
    /// The name used in configs and reports.
    pub fn name(self) -> &'static str {
        match self {
            SegmentKind::Hold => "hold",
            SegmentKind::Roll => "roll",
            SegmentKind::Rotate => "rotate",
            SegmentKind::MoveTo => "move_to",
            SegmentKind::ConstantRate => "constant_rate",
            SegmentKind::Rocking => "rocking",
            SegmentKind::Precession => "precession",
        }
    }
}

/// A segment before it is placed in time: what each axis does.
#[derive(Clone, Debug, PartialEq)]
pub struct SegmentSpec {
    pub kind: SegmentKind,
    pub label: String,
    /// One profile per table axis, outer first, all of the same duration.
    pub profiles: Vec<Profile>,
}

/// A segment placed in the plan.
#[derive(Clone, Debug, PartialEq)]
pub struct Segment {
    pub kind: SegmentKind,
    pub label: String,
    pub start_s: f64,
    pub duration_s: f64,
    pub profiles: Vec<Profile>,
    /// Gimbal angles at the segment's start, outer first.
    pub start_angle_rad: Vec<f64>,
}

impl Segment {
    /// End time (s).
    pub fn end_s(&self) -> f64 {
        self.start_s + self.duration_s
    }
}

/// A validated test plan on a table.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    pub table: Table,
    pub segments: Vec<Segment>,
    /// Sorted times (0, phase changes, end) between which the motion is analytic.
    breaks_s: Vec<f64>,
    /// Frequency content (rad/s) on each piece between consecutive breaks.
    content_rad_s: Vec<f64>,
    final_angle_rad: Vec<f64>,
}

/// Relative slack on limit checks, so that a plan exactly at a limit passes despite the
/// rounding of the degree conversions.
const LIMIT_SLACK: f64 = 1e-9;

impl Plan {
    /// Places `specs` one after the other from plan time 0 and checks every segment
    /// against the table's limits and the continuity of the axis rates.
    pub fn new(table: Table, specs: Vec<SegmentSpec>) -> Result<Self, TableError> {
        let n_axes = table.axes.len();
        let mut angles: Vec<f64> = table.axes.iter().map(|a| a.initial_angle_rad).collect();
        let mut prev_end_rate = vec![0.0; n_axes];
        let mut segments = Vec::with_capacity(specs.len());
        let mut t = 0.0;
        for (i, spec) in specs.into_iter().enumerate() {
            let err = |message: String| TableError::Segment {
                index: i + 1,
                kind: spec.kind.name(),
                message,
            };
            if spec.profiles.len() != n_axes {
                return Err(err(format!(
                    "drives {} axes but the table has {n_axes}",
                    spec.profiles.len()
                )));
            }
            let duration = spec.profiles[0].duration_s();
            if !(duration.is_finite() && duration > 0.0) {
                return Err(err(format!("duration must be positive, got {duration} s")));
            }
            if spec
                .profiles
                .iter()
                .any(|p| (p.duration_s() - duration).abs() > 1e-12 * duration)
            {
                return Err(err("axis profiles differ in duration".into()));
            }
            for (j, (p, axis)) in spec.profiles.iter().zip(&table.axes).enumerate() {
                let name = format!("axis {} ({})", j + 1, axis.name);
                let ex = p.extremes();
                let lim = &axis.limits;
                if let Some(max) = lim.max_rate_rad_s
                    && ex.max_rate_rad_s > max * (1.0 + LIMIT_SLACK)
                {
                    return Err(err(format!(
                        "peak rate {:.6} deg/s on {name} exceeds the table's \
                         max_rate_deg_s = {:.6}",
                        rad_to_deg(ex.max_rate_rad_s),
                        rad_to_deg(max)
                    )));
                }
                if let Some(max) = lim.max_accel_rad_s2
                    && ex.max_accel_rad_s2 > max * (1.0 + LIMIT_SLACK)
                {
                    return Err(err(format!(
                        "peak acceleration {:.6} deg/s^2 on {name} exceeds the table's \
                         max_accel_deg_s2 = {:.6}",
                        rad_to_deg(ex.max_accel_rad_s2),
                        rad_to_deg(max)
                    )));
                }
                if let Some((lo, hi)) = lim.angle_range_rad {
                    let (a, b) = (angles[j] + ex.min_angle_rad, angles[j] + ex.max_angle_rad);
                    let slack = LIMIT_SLACK * (hi - lo).abs().max(1.0);
                    if a < lo - slack || b > hi + slack {
                        return Err(err(format!(
                            "{name} would move over [{:.6}, {:.6}] deg, outside its \
                             range_deg = [{:.6}, {:.6}]",
                            rad_to_deg(a),
                            rad_to_deg(b),
                            rad_to_deg(lo),
                            rad_to_deg(hi)
                        )));
                    }
                }
                let start = p.eval(0.0);
                let jump = (start.rate_rad_s - prev_end_rate[j]).abs();
                if jump > 1e-12 && lim.max_accel_rad_s2.is_some() {
                    return Err(err(format!(
                        "the rate of {name} would jump by {:.6} deg/s at the segment start, \
                         which a table with max_accel_deg_s2 cannot do (give the motion a \
                         ramp)",
                        rad_to_deg(jump)
                    )));
                }
            }
            let start_angle_rad = angles.clone();
            for (j, p) in spec.profiles.iter().enumerate() {
                angles[j] += p.end_angle_rad();
                prev_end_rate[j] = p.eval(duration).rate_rad_s;
            }
            segments.push(Segment {
                kind: spec.kind,
                label: spec.label,
                start_s: t,
                duration_s: duration,
                profiles: spec.profiles,
                start_angle_rad,
            });
            t += duration;
        }
        for (j, axis) in table.axes.iter().enumerate() {
            if prev_end_rate[j].abs() > 1e-12 && axis.limits.max_accel_rad_s2.is_some() {
                return Err(TableError::Plan(format!(
                    "the plan ends with axis {} ({}) at {:.6} deg/s; a table with \
                     max_accel_deg_s2 must end at rest",
                    j + 1,
                    axis.name,
                    rad_to_deg(prev_end_rate[j])
                )));
            }
        }
        let (breaks_s, content_rad_s) = Self::pieces(&segments);
        Ok(Self {
            table,
            segments,
            breaks_s,
            content_rad_s,
            final_angle_rad: angles,
        })
    }

    fn pieces(segments: &[Segment]) -> (Vec<f64>, Vec<f64>) {
        let mut breaks = vec![0.0];
        let mut content = Vec::new();
        for s in segments {
            let mut local: Vec<f64> = s.profiles.iter().flat_map(|p| p.breakpoints_s()).collect();
            local.push(s.duration_s);
            local.sort_by(f64::total_cmp);
            local.dedup();
            // Signals are products of the axes' trigonometric functions and, with a lever
            // arm, quadratic in the rates: twice the sum of the axes' content bounds them.
            let w = 2.0 * s.profiles.iter().map(|p| p.content_rad_s()).sum::<f64>();
            for b in local {
                breaks.push(s.start_s + b);
                content.push(w);
            }
        }
        (breaks, content)
    }

    /// Plan duration (s).
    pub fn duration_s(&self) -> f64 {
        self.segments.last().map_or(0.0, Segment::end_s)
    }

    /// Gimbal angles at the end of the plan.
    pub fn final_angles_rad(&self) -> &[f64] {
        &self.final_angle_rad
    }

    /// Index of the segment running at `t_s` (0 before the start, the last after the end).
    pub fn segment_index_at(&self, t_s: f64) -> usize {
        self.segments
            .partition_point(|s| s.start_s <= t_s)
            .saturating_sub(1)
    }

    /// Gimbal states at `t_s`; the table rests at its initial pose before 0 and at its
    /// final pose after the end.
    pub fn axis_states(&self, t_s: f64) -> [AxisKin; MAX_AXES] {
        let mut out = [AxisKin::default(); MAX_AXES];
        if t_s < 0.0 || self.segments.is_empty() {
            for (o, a) in out.iter_mut().zip(&self.table.axes) {
                o.angle_rad = a.initial_angle_rad;
            }
            return out;
        }
        if t_s >= self.duration_s() {
            for (o, a) in out.iter_mut().zip(&self.final_angle_rad) {
                o.angle_rad = *a;
            }
            return out;
        }
        let seg = &self.segments[self.segment_index_at(t_s)];
        let s = t_s - seg.start_s;
        for ((o, p), a0) in out.iter_mut().zip(&seg.profiles).zip(&seg.start_angle_rad) {
            *o = p.eval(s);
            o.angle_rad += a0;
        }
        out
    }

    /// Calls `f(lo, hi, content_rad_s)` for each piece of `[a, b]` on which the motion is
    /// analytic (split at every phase change), in order. Outside the plan the table
    /// rests and the content is 0.
    pub fn for_each_smooth_piece(&self, a: f64, b: f64, mut f: impl FnMut(f64, f64, f64)) {
        let content = |lo: f64| -> f64 {
            let i = self.breaks_s.partition_point(|&x| x <= lo);
            if i == 0 || i > self.content_rad_s.len() {
                0.0
            } else {
                self.content_rad_s[i - 1]
            }
        };
        let mut lo = a;
        let first = self.breaks_s.partition_point(|&x| x <= a);
        for &brk in &self.breaks_s[first..] {
            if brk >= b {
                break;
            }
            f(lo, brk, content(lo));
            lo = brk;
        }
        f(lo, b, content(lo));
    }
}
