//! Test plans: sequences of motion segments on a table, checked against its limits.

use crate::error::TableError;
use crate::profile::{AxisKin, Profile};
use crate::table::Table;
use crate::track::Track;
use crate::truth::MAX_AXES;
use sins_core::units::rad_to_deg;
use std::sync::Arc;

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
    /// Every kind.
    pub const ALL: [SegmentKind; 7] = [
        SegmentKind::Hold,
        SegmentKind::Roll,
        SegmentKind::Rotate,
        SegmentKind::MoveTo,
        SegmentKind::ConstantRate,
        SegmentKind::Rocking,
        SegmentKind::Precession,
    ];

    /// The kind with this name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }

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

    /// The plan times `[t0, t1]` where every axis moves steadily (the intersection of
    /// the profiles' steady spans): drift fits exclude the ramps. Empty (`t0 == t1`)
    /// for a segment that is all ramps.
    pub fn steady_span_s(&self) -> (f64, f64) {
        let (mut a, mut b) = (0.0_f64, self.duration_s);
        for p in &self.profiles {
            let (x, y) = p.steady_span_s();
            a = a.max(x);
            b = b.min(y);
        }
        (self.start_s + a, self.start_s + b.max(a))
    }
}

/// A validated test plan on a table.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    pub table: Table,
    pub segments: Vec<Segment>,
    /// Sorted times (0, phase changes, end) between which the motion is analytic.
    breaks_s: Vec<f64>,
    /// What holds on each piece between consecutive breaks.
    pieces: Vec<Piece>,
    initial_angle_rad: Vec<f64>,
    final_angle_rad: Vec<f64>,
    /// The piece before and after the plan (the table rests, unless a track moves it).
    rest: Piece,
    /// The table's motion as its encoders logged it, as a residual from the segments
    /// (`with_track`); `None` for a plan as commanded.
    track: Option<Arc<Track>>,
    /// Constant offsets of the axes' angles from the plan's (`aligned`); `None`: none.
    zero_offset_rad: Option<[f64; MAX_AXES]>,
}

/// Names a still piece of a plan: its segment (`None`: the rest), and for the rest
/// whether it is the one before the plan.
pub type StillKey = (Option<usize>, bool);

/// One interval of plan time on which the motion is analytic.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Piece {
    /// The segment running, or `None` outside the plan (the table rests).
    pub segment: Option<usize>,
    /// Bound of the frequency content of the sensor signals (rad/s).
    pub content_rad_s: f64,
    /// Every axis stands still on this piece (a hold, or the rest before and after the
    /// plan): the truth is the same at every time in it.
    pub still: bool,
}

impl Piece {
    /// The table at rest, before or after the plan.
    pub const REST: Piece = Piece {
        segment: None,
        content_rad_s: 0.0,
        still: true,
    };

    /// A key naming this piece among the still ones of a plan, for the truth at `t_s`
    /// in it: the segment, or the rest before (`t < 0`) or after the plan. `None` when
    /// the piece moves.
    #[inline]
    pub fn still_key(&self, t_s: f64) -> Option<StillKey> {
        self.still
            .then_some((self.segment, self.segment.is_none() && t_s < 0.0))
    }
}

/// Relative slack on limit checks, so that a plan exactly at a limit passes despite the
/// rounding of the degree conversions.
const LIMIT_SLACK: f64 = 1e-9;

/// The longest plan accepted (s): seven days. It bounds the work and the memory a plan
/// drives in every process, whether it comes from a scenario file or from the wire.
pub const MAX_PLAN_DURATION_S: f64 = 7.0 * 86_400.0;

/// The fastest rocking accepted (rad/s; 10 kHz).
pub const MAX_ROCKING_OMEGA_RAD_S: f64 = 10_000.0 * std::f64::consts::TAU;

/// The most segments a plan may have.
pub const MAX_SEGMENTS: usize = 100_000;

/// The fastest axis rate a plan may reach (rad/s; 100 turns per second), whatever the
/// table's own limits: beyond it the angles of a long plan lose their precision.
pub const MAX_AXIS_RATE_RAD_S: f64 = 100.0 * std::f64::consts::TAU;

impl Plan {
    /// Places `specs` one after the other from plan time 0 and checks every segment
    /// against the table's limits and the continuity of the axis rates.
    pub fn new(table: Table, specs: Vec<SegmentSpec>) -> Result<Self, TableError> {
        let n_axes = table.axes.len();
        if specs.len() > MAX_SEGMENTS {
            return Err(TableError::Plan(format!(
                "{} segments: at most {MAX_SEGMENTS}",
                specs.len()
            )));
        }
        let initial_angle_rad: Vec<f64> = table.axes.iter().map(|a| a.initial_angle_rad).collect();
        let mut angles = initial_angle_rad.clone();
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
            if !(..=MAX_PLAN_DURATION_S).contains(&(t + duration)) {
                return Err(err(format!(
                    "lasts {duration} s and would end the plan at {} s: a plan lasts at \
                     most {MAX_PLAN_DURATION_S} s (7 days)",
                    t + duration
                )));
            }
            for (j, (p, axis)) in spec.profiles.iter().zip(&table.axes).enumerate() {
                let name = format!("axis {} ({})", j + 1, axis.name);
                let ex = p.extremes();
                let lim = &axis.limits;
                if let Profile::Rocking { omega_rad_s, .. } = p
                    && !(..=MAX_ROCKING_OMEGA_RAD_S).contains(&omega_rad_s.abs())
                {
                    return Err(err(format!(
                        "rocking on {name} at {} Hz: at most 10000 Hz",
                        omega_rad_s / std::f64::consts::TAU
                    )));
                }
                if !(..=MAX_AXIS_RATE_RAD_S).contains(&ex.max_rate_rad_s) {
                    return Err(err(format!(
                        "peak rate {:.6} deg/s on {name}: at most {:.1} deg/s (100 turns/s)",
                        rad_to_deg(ex.max_rate_rad_s),
                        rad_to_deg(MAX_AXIS_RATE_RAD_S)
                    )));
                }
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
        let lever_arms =
            table.lever_arm_body_m != nalgebra::Vector3::zeros() || !table.single_accel_centre();
        let (breaks_s, pieces) = Self::pieces(&segments, lever_arms);
        Ok(Self {
            table,
            segments,
            breaks_s,
            pieces,
            initial_angle_rad,
            final_angle_rad: angles,
            rest: Piece::REST,
            track: None,
            zero_offset_rad: None,
        })
    }

    /// The plan as the table ran it: `track` (the encoders' residual from this plan,
    /// [`Track`]) added to every axis state (docs/physics.md#encoder-truth). Nothing
    /// stands still any more, and every piece's frequency content grows by the track's.
    /// The track lives only in-process: the wire carries the plan without it.
    pub fn with_track(mut self, track: Arc<Track>) -> Result<Plan, TableError> {
        if track.axes() != self.table.axes.len() {
            return Err(TableError::Plan(format!(
                "the encoder log has {} axes but the table has {}",
                track.axes(),
                self.table.axes.len()
            )));
        }
        let extra = track.content_rad_s();
        for p in &mut self.pieces {
            p.still = false;
            p.content_rad_s += extra;
        }
        self.rest = Piece {
            segment: None,
            content_rad_s: extra,
            still: false,
        };
        self.track = Some(track);
        Ok(self)
    }

    /// The plan as an IMU mounted off it runs it (docs/physics.md#alignment): the IMU's
    /// body turned against the plan's by `body_from_imu` (its lever arms turned with
    /// it), and every gimbal axis `j` at the plan's angle plus `zero_offset_rad[j]`
    /// (missing entries: 0). Its truth is that IMU's own, exactly.
    pub fn aligned(&self, body_from_imu: &nalgebra::Matrix3<f64>, zero_offset_rad: &[f64]) -> Plan {
        let t = &self.table;
        let imu_from_body = body_from_imu.transpose();
        let table = Table::new(
            t.site,
            t.axes.clone(),
            t.inner_from_body * body_from_imu,
            imu_from_body * t.lever_arm_body_m,
            t.accel_axis_offset_body_m
                .map(|o| o.map(|v| imu_from_body * v)),
        );
        let mut zeros = [0.0; MAX_AXES];
        for (z, v) in zeros.iter_mut().zip(zero_offset_rad) {
            *z = *v;
        }
        Plan {
            table,
            zero_offset_rad: zeros.iter().any(|z| *z != 0.0).then_some(zeros),
            ..self.clone()
        }
    }

    /// The encoder track the plan carries, if any.
    pub fn track(&self) -> Option<&Arc<Track>> {
        self.track.as_ref()
    }

    fn pieces(segments: &[Segment], lever_arms: bool) -> (Vec<f64>, Vec<Piece>) {
        let mut breaks = vec![0.0];
        let mut pieces = Vec::new();
        // Signals are products of the axes' trigonometric functions (content: the sum of
        // the axes' content) and, with a lever arm, quadratic in the rates (twice that).
        let factor = if lever_arms { 2.0 } else { 1.0 };
        for (index, s) in segments.iter().enumerate() {
            let mut local: Vec<f64> = s.profiles.iter().flat_map(|p| p.breakpoints_s()).collect();
            local.push(s.duration_s);
            local.sort_by(f64::total_cmp);
            local.dedup();
            let mut lo = 0.0;
            for b in local {
                let mid = 0.5 * (lo + b);
                let w: f64 = s.profiles.iter().map(|p| p.content_rad_s(mid)).sum();
                breaks.push(s.start_s + b);
                pieces.push(Piece {
                    segment: Some(index),
                    content_rad_s: factor * w,
                    still: s
                        .profiles
                        .iter()
                        .all(|p| matches!(p, crate::profile::Profile::Hold { .. })),
                });
                lo = b;
            }
        }
        (breaks, pieces)
    }

    /// The segments as specs, in order (what [`Plan::new`] was given).
    pub fn specs(&self) -> Vec<SegmentSpec> {
        self.segments
            .iter()
            .map(|s| SegmentSpec {
                kind: s.kind,
                label: s.label.clone(),
                profiles: s.profiles.clone(),
            })
            .collect()
    }

    /// This plan with `more` appended, validated as a whole like a new plan (limits,
    /// rate continuity at the joint, angle ranges from the current final pose).
    pub fn extended(&self, more: Vec<SegmentSpec>) -> Result<Plan, TableError> {
        let mut specs = self.specs();
        specs.extend(more);
        Plan::new(self.table.clone(), specs)
    }

    /// A hold of all axes for `duration_s` (the table waits).
    pub fn hold_spec(&self, label: &str, duration_s: f64) -> SegmentSpec {
        SegmentSpec {
            kind: SegmentKind::Hold,
            label: label.to_string(),
            profiles: vec![Profile::Hold { duration_s }; self.table.axes.len()],
        }
    }

    /// When `self` is `earlier` with segments appended (same table, same first
    /// segments), the first plan time at which their motions may differ: the start of
    /// the first appended segment that is not a hold (after `earlier` ends the table
    /// rests, so an appended hold changes nothing), or +inf when every appended segment
    /// is a hold. `None` when `self` does not extend `earlier`.
    pub fn first_change_after(&self, earlier: &Plan) -> Option<f64> {
        let n = earlier.segments.len();
        if self.table != earlier.table
            || self.segments.len() < n
            || self.segments[..n] != earlier.segments[..]
        {
            return None;
        }
        Some(
            self.segments[n..]
                .iter()
                .find(|s| s.kind != SegmentKind::Hold)
                .map_or(f64::INFINITY, |s| s.start_s),
        )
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

    /// The analytic piece containing `t_s`.
    #[inline]
    pub fn piece_at(&self, t_s: f64) -> Piece {
        let i = self.breaks_s.partition_point(|&x| x <= t_s);
        if i == 0 || i > self.pieces.len() {
            self.rest
        } else {
            self.pieces[i - 1]
        }
    }

    /// The piece holding all of `[a, b]`, or `None` when a phase change lies inside.
    #[inline]
    pub fn single_piece(&self, a: f64, b: f64) -> Option<Piece> {
        let i = self.breaks_s.partition_point(|&x| x <= a);
        if self.breaks_s.get(i).is_some_and(|&next| next < b) {
            return None;
        }
        Some(if i == 0 || i > self.pieces.len() {
            self.rest
        } else {
            self.pieces[i - 1]
        })
    }

    /// True when a phase change (or the plan's start or end) lies in `[a, b]`: the
    /// motion is analytic on the open interval otherwise, and one piece covers it.
    #[inline]
    pub fn has_break_within(&self, a: f64, b: f64) -> bool {
        let i = self.breaks_s.partition_point(|&x| x < a);
        self.breaks_s.get(i).is_some_and(|&next| next <= b)
    }

    /// The span `[lo, hi)` between the breaks around `t_s` (infinite outside the
    /// plan), and its piece: no phase change lies strictly inside.
    pub fn piece_span_at(&self, t_s: f64) -> (f64, f64, Piece) {
        let i = self.breaks_s.partition_point(|&x| x <= t_s);
        let lo = if i == 0 {
            f64::NEG_INFINITY
        } else {
            self.breaks_s[i - 1]
        };
        let hi = self.breaks_s.get(i).copied().unwrap_or(f64::INFINITY);
        (lo, hi, self.piece_at(t_s))
    }

    /// Gimbal states at `t_s`; the table rests at its initial pose before 0 and at its
    /// final pose after the end.
    pub fn axis_states(&self, t_s: f64) -> [AxisKin; MAX_AXES] {
        self.axis_states_on(self.piece_at(t_s), t_s)
    }

    /// Gimbal states at `t_s`, which must lie in `piece` (its closure).
    #[inline]
    pub fn axis_states_on(&self, piece: Piece, t_s: f64) -> [AxisKin; MAX_AXES] {
        let mut out = [AxisKin::default(); MAX_AXES];
        let Some(index) = piece.segment else {
            let angles = if t_s < 0.0 {
                &self.initial_angle_rad
            } else {
                &self.final_angle_rad
            };
            for (o, a) in out.iter_mut().zip(angles) {
                o.angle_rad = *a;
            }
            self.add_track(&mut out, t_s);
            return out;
        };
        let seg = &self.segments[index];
        let s = t_s - seg.start_s;
        for ((o, p), a0) in out.iter_mut().zip(&seg.profiles).zip(&seg.start_angle_rad) {
            *o = p.eval(s);
            o.angle_rad += a0;
        }
        self.add_track(&mut out, t_s);
        out
    }

    /// Adds the zero offsets and the encoder track's residual (if any) to the axis
    /// states at `t_s`.
    #[inline]
    fn add_track(&self, out: &mut [AxisKin; MAX_AXES], t_s: f64) {
        if let Some(z) = &self.zero_offset_rad {
            for (o, z) in out.iter_mut().zip(z) {
                o.angle_rad += z;
            }
        }
        if let Some(tr) = &self.track {
            for (j, o) in out.iter_mut().enumerate().take(tr.axes()) {
                let r = tr.eval(j, t_s);
                o.angle_rad += r.angle_rad;
                o.rate_rad_s += r.rate_rad_s;
                o.accel_rad_s2 += r.accel_rad_s2;
            }
        }
    }

    /// Calls `f(lo, hi, piece)` for each piece of `[a, b]` on which the motion is
    /// analytic (split at every phase change), in order.
    pub fn for_each_smooth_piece(&self, a: f64, b: f64, mut f: impl FnMut(f64, f64, Piece)) {
        let mut lo = a;
        let first = self.breaks_s.partition_point(|&x| x <= a);
        let mut piece = self.piece_at(a);
        for (i, &brk) in self.breaks_s.iter().enumerate().skip(first) {
            if brk >= b {
                break;
            }
            f(lo, brk, piece);
            lo = brk;
            piece = self.pieces.get(i).copied().unwrap_or(self.rest);
        }
        f(lo, b, piece);
    }
}
