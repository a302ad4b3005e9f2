//! The scorer: navigation solutions, one per IMU sample, against the truth of the plan
//! (their errors, the linear error model beside them, the segment steps and drift
//! fits, the series, the error record of the model fit), and the report they make.
//! Our own navigator ([`crate::session::NavSession`]) and the evaluator feed it alike.

use crate::errors::{
    LineFit, NavErrors, Radii, TruePoint, initial_state, nav_errors, nav_errors_at, true_point,
    true_point_of,
};
use crate::estimator::{self, ErrorRecord};
use crate::linear_model::{
    DelayForcing, Forcing, LAG_MAX_CONTENT_STEP, LagStencil, LinearErrorModel,
    MAX_STENCIL_LAG_SAMPLES, MIDPOINT_MAX_CONTENT_STEP, midpoint_forcing,
};
use crate::predictions;
use crate::report::{
    ClosedForm, ClosedFormSegment, EstimatedDelays, Identity, ImuStats, LinearModel, LinearSegment,
    Predicted, REPORT_SCHEMA, Report, SegmentOut, SeriesPoint, Status, StreamStats,
};
use crate::strapdown::NavState;
use nalgebra::Vector3;
use sins_core::units::rad_s_to_deg_h;
use sinsbench_imu::generator::PlanUpdateError;
use sinsbench_imu::{ImuParams, OutputForm};
use sinsbench_motion::plan::SegmentKind;
use sinsbench_motion::truth::Sensed;
use sinsbench_motion::{Plan, Truth};
use std::sync::Arc;

use crate::session::NavOptions;

/// Errors at a segment boundary, measured and linear.
#[derive(Clone, Copy, Debug)]
struct Mark {
    vel: Vector3<f64>,
    att: Vector3<f64>,
    lin: Option<Vector3<f64>>,
}

/// Scores navigation solutions, one per IMU sample, against the truth of the plan:
/// their errors, the linear error model beside them (stepped at every IMU sample, also
/// where a solution is missing), the segment steps and drift fits, the series. Our own
/// navigator feeds it (through [`NavSession`](crate::session::NavSession)) exactly as the evaluator feeds it the
/// solutions of a foreign algorithm, so both give the same report for the same
/// solutions.
#[derive(Clone)]
pub struct Scorer {
    plan: Arc<Plan>,
    imu: ImuParams,
    opts: NavOptions,
    lin: Option<LinearErrorModel>,
    /// Index of the last IMU sample the linear model has been stepped to.
    lin_index: u64,
    forcing: DelayForcing,
    /// The truth and the delay forcing at the latest sample times evaluated, slot
    /// `index % RING` (the score and the linear model share them).
    ring: Box<[Option<Slot>; RING]>,
    /// The sensed values of the ring's slots, alone (the stencils read only them).
    sensed: Box<[Sensed; RING]>,
    /// Latest plan time read so far (truth and delayed forcing).
    read_until_s: f64,
    /// Per delay group, the stencil of its delayed values (`None`: evaluated).
    stencils: Vec<Option<LagStencil>>,
    /// The nodes' span of every stencil together, first and last offset from the
    /// sample (`None` when a group has no stencil).
    stencil_span: Option<(i64, i64)>,
    /// Per delay group, the gyro and accelerometer axes it delays.
    channels: Vec<([bool; 3], [bool; 3])>,
    /// Forcing midpoints interpolated and evaluated directly (near phase changes).
    midpoints: (u64, u64),
    /// Delayed values interpolated and evaluated directly.
    lagged: (u64, u64),
    /// The latest piece looked up: its span between breaks, its content and whether
    /// it stands still.
    span: (f64, f64, f64, bool),
    /// The radii of curvature at the latest true position.
    radii: Option<Radii>,
    /// The truth on the latest still piece (see [`Scorer::truth_of`]).
    still: Option<(sinsbench_motion::plan::StillKey, Truth)>,
    accel_delay_s: [f64; 3],
    gyro_delay_s: [f64; 3],
    /// Index of the first sample a solution can be scored at (the start state).
    start_index: u64,
    /// Segment boundary times (start of each segment, then the plan's end).
    boundaries_s: Vec<f64>,
    marks: Vec<Option<Mark>>,
    fit: LineFit,
    lin_fit: LineFit,
    segment_fits: Vec<LineFit>,
    /// Per segment, line fits of the three velocity error components (holds only).
    hold_vel_fits: Vec<[LineFit; 3]>,
    /// Per segment, line fits of the attitude error components (precession only,
    /// steady part).
    att_fits: Vec<[LineFit; 3]>,
    /// Per segment, its steady part (s, plan time: [`Segment::steady_span_s`]), where
    /// the drift fits take their points.
    ///
    /// [`Segment::steady_span_s`]: sinsbench_motion::plan::Segment::steady_span_s
    steady_s: Vec<(f64, f64)>,
    /// Per segment, the integral of the Coriolis term `-2 omega_ie x dv_err` (ENU).
    coriolis_dv: Vec<Vector3<f64>>,
    /// Time and Coriolis term at the previous sample (trapezoidal rule).
    last_coriolis: Option<(f64, Vector3<f64>)>,
    last: NavErrors,
    last_lin: Option<NavErrors>,
    /// Index of the last sample scored.
    last_index: Option<u64>,
    pub(crate) series: Vec<SeriesPoint>,
    next_series_t: f64,
    /// The segment of the latest sample scored (or the next one), and the next
    /// boundary whose mark is not yet set.
    segment_cursor: usize,
    mark_cursor: usize,
    /// The error states kept for the model fit, and the model that maps errors to them.
    record: Option<(ErrorRecord, LinearErrorModel)>,
}

/// Sample times kept: the span of the longest interpolated delay
/// ([`MAX_STENCIL_LAG_SAMPLES`]) with its stencil, and the midpoint stencil ahead.
const RING: usize = 256;
const _: () = assert!(RING as f64 > 2.0 * (MAX_STENCIL_LAG_SAMPLES + 5.0) + 6.0);

/// The truth and (once needed) the delay forcing at one sample (its sensed values are
/// in [`Scorer::sensed`], at the same ring position).
#[derive(Clone, Copy, Debug)]
struct Slot {
    index: u64,
    truth: Truth,
    forcing: Option<Forcing>,
}

impl Scorer {
    /// Scoring on `plan` for an IMU with `imu` parameters (its rate, form and delays:
    /// the linear model and the closed forms need them). The start state is the truth
    /// at the start of the first sample's interval (increments, sample index 0) or at
    /// the first sample (rates, index 1).
    pub fn new(plan: Arc<Plan>, imu: ImuParams, opts: NavOptions) -> Self {
        let start_index = Self::start_index_of(&imu);
        let t_start = start_index as f64 * imu.interval_s();
        let truth0 = true_point(&plan, t_start);
        let accel_delay_s = imu.delays.accel_s();
        let gyro_delay_s = imu.delays.gyro_s();
        let lin = opts.linear_model.then(|| LinearErrorModel::new(&plan));
        let forcing = DelayForcing::new(&accel_delay_s, &gyro_delay_s);
        let stencils: Vec<Option<LagStencil>> = (0..forcing.group_count())
            .map(|g| LagStencil::new(forcing.group_delay_s(g), imu.interval_s()))
            .collect();
        let stencil_span = stencils
            .iter()
            .try_fold((i64::MAX, i64::MIN), |(lo, hi), st| {
                st.map(|st| (lo.min(st.first_offset), hi.max(st.first_offset + 7)))
            });
        let channels = (0..forcing.group_count())
            .map(|g| forcing.group_channels(g))
            .collect();
        let mut boundaries_s: Vec<f64> = plan.segments.iter().map(|s| s.start_s).collect();
        boundaries_s.push(plan.duration_s());
        let zero = nav_errors(&initial_state(&truth0), &truth0);
        let plan_segments = plan.segments.len();
        let steady_s = plan.segments.iter().map(|s| s.steady_span_s()).collect();
        let record = opts.estimate.map(|e| {
            let every = (e.epoch_s / imu.interval_s()).round().max(1.0) as u64;
            (
                ErrorRecord::new(start_index, every),
                LinearErrorModel::new(&plan),
            )
        });
        Self {
            marks: vec![None; boundaries_s.len()],
            boundaries_s,
            last_lin: lin.as_ref().map(|_| zero),
            last: zero,
            next_series_t: t_start,
            plan,
            imu,
            lin,
            lin_index: start_index,
            stencils,
            stencil_span,
            channels,
            forcing,
            ring: Box::new([None; RING]),
            sensed: Box::new([Sensed::default(); RING]),
            lagged: (0, 0),
            span: (0.0, 0.0, 0.0, false),
            still: None,
            radii: None,
            read_until_s: f64::NEG_INFINITY,
            midpoints: (0, 0),
            segment_cursor: 0,
            mark_cursor: 0,
            accel_delay_s,
            gyro_delay_s,
            start_index,
            fit: LineFit::default(),
            lin_fit: LineFit::default(),
            segment_fits: vec![LineFit::default(); plan_segments],
            hold_vel_fits: vec![Default::default(); plan_segments],
            att_fits: vec![Default::default(); plan_segments],
            steady_s,
            coriolis_dv: vec![Vector3::zeros(); plan_segments],
            last_coriolis: None,
            last_index: None,
            series: Vec::new(),
            record,
            opts,
        }
    }

    /// The sample index of the start state: 0 for increments (the state before the
    /// first interval), 1 for rates (the first sample).
    pub fn start_index_of(imu: &ImuParams) -> u64 {
        match imu.form {
            OutputForm::Rates => 1,
            _ => 0,
        }
    }

    /// The navigator's start state: the truth at the start sample.
    pub fn start_state(&self) -> NavState {
        initial_state(&true_point(
            &self.plan,
            self.start_index as f64 * self.imu.interval_s(),
        ))
    }

    /// The sample index of the start state.
    pub fn start_index(&self) -> u64 {
        self.start_index
    }

    /// Index of the last sample scored.
    pub fn last_index(&self) -> Option<u64> {
        self.last_index
    }

    /// The latest errors against the truth.
    pub fn errors(&self) -> &NavErrors {
        &self.last
    }

    /// The plan.
    pub fn plan(&self) -> &Arc<Plan> {
        &self.plan
    }

    /// Scores `state`, the solution at IMU sample `index` (time `index / rate_hz`; the
    /// state's own `t_s` is not used). Indices must increase; the caller drops anything
    /// else (and counts it).
    pub fn score(&mut self, index: u64, state: &NavState) {
        debug_assert!(self.last_index.is_none_or(|l| index > l));
        let t = self.imu.clock().t_s(index);
        self.step_linear(index);
        let plan = self.plan.clone();
        let truth = true_point_of(&plan, t, self.truth_at(index));
        let radii = match self.radii {
            Some(r) => r.for_point(&truth),
            None => Radii::of(&truth),
        };
        self.radii = Some(radii);
        self.last = nav_errors_at(state, &truth, &radii);
        self.last.t_s = t;
        if let Some((rec, model)) = &mut self.record {
            rec.offer(index, || model.state_of(&self.last));
        }
        self.last_index = Some(index);
        if let Some(lin) = &self.lin {
            let att = lin.att_err_enu_rad();
            self.last_lin = Some(NavErrors {
                t_s: t,
                vel_err_enu_mps: lin.vel_err_enu_mps(),
                pos_err_enu_m: lin.pos_err_enu_m(),
                att_err_enu_rad: att,
                heading_err_rad: crate::errors::heading_error_rad(&att),
            });
        }
        self.record(t, &truth);
    }

    /// The ring position of sample `j`, with its truth evaluated unless it is there.
    #[inline(always)]
    fn truth_slot(&mut self, j: u64) -> usize {
        let k = (j % RING as u64) as usize;
        if self.ring[k].as_ref().is_none_or(|s| s.index != j) {
            self.fill_slot(j, k);
        }
        k
    }

    #[inline(never)]
    fn fill_slot(&mut self, j: u64, k: usize) {
        // The sample's time as everything else takes it (`SampleClock::t_s`).
        let t = self.imu.clock().t_s(j);
        let truth = self.truth_of(t);
        self.read_until_s = self.read_until_s.max(t);
        self.sensed[k] = Sensed {
            omega_ib_body_rad_s: truth.omega_ib_body_rad_s,
            f_axis_mps2: truth.f_axis_mps2,
        };
        self.ring[k] = Some(Slot {
            index: j,
            truth,
            forcing: None,
        });
    }

    /// The delay forcing at sample `j` (ring slot `k`) when every delay group has its
    /// stencil and the nodes of all of them, with the sample, lie on one piece of the
    /// motion slow enough for the rule: the decision [`Scorer::forcing_at`] takes per
    /// group then falls the same way for each, and each delayed component is the same
    /// sum ([`LagStencil::lag_of`]), so the forcing is bit for bit that of the per-group
    /// path. `None` otherwise.
    #[inline]
    fn forcing_by_stencils(&mut self, j: u64, k: usize) -> Option<Forcing> {
        let (lo_off, hi_off) = self.stencil_span?;
        let first = j.checked_add_signed(lo_off)?;
        let last = j.checked_add_signed(hi_off)?;
        let h = self.imu.interval_s();
        let clock = self.imu.clock();
        let t = clock.t_s(j);
        let (lo, hi) = (clock.t_s(first).min(t), clock.t_s(last).max(t));
        let (w, still) = self.smooth_piece(lo, hi)?;
        if w * h > LAG_MAX_CONTENT_STEP {
            return None;
        }
        let groups = self.forcing.group_count();
        self.lagged.0 += groups as u64;
        let mut lags = [Sensed::default(); 6];
        if !still {
            for i in first..=last {
                self.truth_slot(i);
            }
            let now = self.sensed[k];
            for (g, lag) in lags.iter_mut().enumerate().take(groups) {
                let st = self.stencils[g].expect("every group has its stencil");
                let (gyro, accel) = self.channels[g];
                let node0 = j.wrapping_add_signed(st.first_offset);
                let sensed = &self.sensed;
                *lag = st.lag_of(&now, gyro, accel, |i| {
                    sensed[((node0 + i as u64) % RING as u64) as usize]
                });
            }
        }
        let b = self.forcing.combine(|g| lags[g]);
        let c = self.ring[k]
            .as_ref()
            .expect("filled")
            .truth
            .kin
            .nav_from_body;
        Some((c * b.df_b, c * b.nu_b))
    }

    /// The truth of the plan at `t`. On a still piece (a hold, the rest) it is the same
    /// at every time but for its time stamp, bit for bit: evaluated once per piece.
    fn truth_of(&mut self, t: f64) -> Truth {
        let Some(key) = self.plan.piece_at(t).still_key(t) else {
            return self.plan.truth(t);
        };
        if let Some((k, tr)) = &self.still
            && *k == key
        {
            let mut tr = *tr;
            tr.kin.t_s = t;
            return tr;
        }
        let tr = self.plan.truth(t);
        self.still = Some((key, tr));
        tr
    }

    /// The truth at sample `j`.
    fn truth_at(&mut self, j: u64) -> &Truth {
        let k = self.truth_slot(j);
        &self.ring[k].as_ref().expect("filled").truth
    }

    /// The frequency content of the motion over `[lo, hi]` when no phase change lies
    /// in it (the closed interval), `None` otherwise. The span of the latest piece
    /// looked up is kept: consecutive windows mostly fall in it.
    fn smooth_content(&mut self, lo: f64, hi: f64) -> Option<f64> {
        self.smooth_piece(lo, hi).map(|(w, _)| w)
    }

    /// [`Scorer::smooth_content`], and whether the piece stands still.
    fn smooth_piece(&mut self, lo: f64, hi: f64) -> Option<(f64, bool)> {
        let (a, b, content, still) = self.span;
        if lo > a && hi < b {
            return Some((content, still));
        }
        let (a, b, piece) = self.plan.piece_span_at(lo);
        self.span = (a, b, piece.content_rad_s, piece.still);
        (lo > a && hi < b).then_some((piece.content_rad_s, piece.still))
    }

    /// The delay forcing at sample `j`. Each delay group's delayed values are
    /// interpolated from the eight samples around the delayed time ([`LagStencil`])
    /// where the motion is analytic over them and slow enough for the rule to be exact
    /// to rounding, else evaluated from the motion (near phase changes, bit for bit
    /// [`crate::linear_model::delay_forcing`]).
    fn forcing_at(&mut self, j: u64) -> Forcing {
        let k = self.truth_slot(j);
        let slot = self.ring[k].as_ref().expect("filled");
        if let Some(f) = slot.forcing {
            return f;
        }
        if self.lin.is_none() || self.forcing.is_zero() {
            return (Vector3::zeros(), Vector3::zeros());
        }
        if let Some(f) = self.forcing_by_stencils(j, k) {
            self.ring[k].as_mut().expect("filled").forcing = Some(f);
            return f;
        }
        let slot = self.ring[k].as_ref().expect("filled");
        let (now_c, now_sensed) = (slot.truth.kin.nav_from_body, self.sensed[k]);
        let h = self.imu.interval_s();
        let clock = self.imu.clock();
        let t = clock.t_s(j);
        let mut lags = [Sensed::default(); 6];
        for (g, lag) in lags.iter_mut().enumerate().take(self.forcing.group_count()) {
            let mut still = false;
            let smooth = self.stencils[g].filter(|st| {
                let Some(first) = (j as i64).checked_add(st.first_offset).filter(|&f| f >= 0)
                else {
                    return false;
                };
                let (lo, hi) = (clock.t_s(first as u64), clock.t_s(first as u64 + 7));
                match self.smooth_piece(lo.min(t), hi.max(t)) {
                    Some((w, s)) => {
                        still = s;
                        w * h <= LAG_MAX_CONTENT_STEP
                    }
                    None => self
                        .smooth_content(lo, hi)
                        .is_some_and(|w| w * h <= LAG_MAX_CONTENT_STEP),
                }
            });
            *lag = match smooth {
                // Every node and the sample itself on one still piece: the values are
                // all the same, and the rule's sum of weighted zero differences is
                // exactly +0.
                Some(_) if still => {
                    self.lagged.0 += 1;
                    Sensed::default()
                }
                Some(st) => {
                    let first = (j as i64 + st.first_offset) as u64;
                    let nodes: [Sensed; 8] = std::array::from_fn(|i| {
                        let p = self.truth_slot(first + i as u64);
                        self.sensed[p]
                    });
                    self.lagged.0 += 1;
                    st.lag(&now_sensed, std::array::from_fn(|i| &nodes[i]))
                }
                None => {
                    self.lagged.1 += 1;
                    self.read_until_s = self.read_until_s.max(t - self.forcing.group_delay_s(g));
                    self.forcing.lag(&self.plan, t, g, &now_sensed)
                }
            };
        }
        let b = self.forcing.combine(|g| lags[g]);
        let f = (now_c * b.df_b, now_c * b.nu_b);
        let k = self.truth_slot(j);
        self.ring[k].as_mut().expect("filled").forcing = Some(f);
        f
    }

    /// The forcing at the midpoint of samples `j - 1` and `j`: interpolated from the
    /// six samples around it where the motion is analytic and slow enough for the
    /// rule to be exact to rounding ([`MIDPOINT_MAX_CONTENT_STEP`]), else evaluated.
    fn midpoint(&mut self, j: u64) -> Forcing {
        let h = self.imu.interval_s();
        let clock = self.imu.clock();
        let tm = clock.t_s(j) - 0.5 * h;
        if self.forcing.is_zero() {
            return (Vector3::zeros(), Vector3::zeros());
        }
        if j >= 3 {
            let (lo, _) = self.forcing.reads_s(clock.t_s(j - 3));
            let (_, hi) = self.forcing.reads_s(clock.t_s(j + 2));
            if self
                .smooth_content(lo, hi)
                .is_some_and(|w| 2.0 * w * h <= MIDPOINT_MAX_CONTENT_STEP)
            {
                let u: [Forcing; 6] = std::array::from_fn(|i| self.forcing_at(j - 3 + i as u64));
                self.midpoints.0 += 1;
                return midpoint_forcing([&u[0], &u[1], &u[2], &u[3], &u[4], &u[5]]);
            }
        }
        self.midpoints.1 += 1;
        self.read_until_s = self.read_until_s.max(self.forcing.reads_s(tm).1);
        self.forcing.at(&self.plan, tm, &self.plan.truth(tm))
    }

    /// Steps the linear model through every IMU sample up to `index`: classical
    /// Runge–Kutta at the IMU interval, with the forcing at both sample times and at
    /// the midpoint.
    fn step_linear(&mut self, index: u64) {
        if self.lin.is_none() {
            return;
        }
        let h = self.imu.interval_s();
        while self.lin_index < index {
            let j = self.lin_index + 1;
            let f0 = self.forcing_at(j - 1);
            let fm = self.midpoint(j);
            let f1 = self.forcing_at(j);
            if let Some(lin) = &mut self.lin {
                lin.step(h, &f0, &fm, &f1);
            }
            self.lin_index = j;
        }
    }

    /// How many forcing midpoints were interpolated and how many evaluated directly.
    pub fn midpoint_counts(&self) -> (u64, u64) {
        self.midpoints
    }

    /// How many delayed values (per delay group and sample) were interpolated and how
    /// many evaluated from the motion.
    pub fn lag_counts(&self) -> (u64, u64) {
        self.lagged
    }

    /// Steps the linear model towards sample `index` (the next solution to be scored),
    /// at most `max_steps` samples; returns whether it is there. A caller that must stay
    /// responsive (signals) catches up a long gap in such chunks before [`Scorer::score`]:
    /// the result is the same as one call of `score`.
    pub fn step_linear_towards(&mut self, index: u64, max_steps: u64) -> bool {
        self.step_linear(index.min(self.lin_index.saturating_add(max_steps)));
        self.lin.is_none() || self.lin_index >= index
    }

    fn record(&mut self, t: f64, truth: &TruePoint) {
        let in_window = self
            .opts
            .drift_window_s
            .is_none_or(|(a, b)| (a..=b).contains(&t));
        if in_window {
            self.fit.push(t, self.last.heading_err_rad);
            if let Some(l) = &self.last_lin {
                self.lin_fit.push(t, l.heading_err_rad);
            }
        }
        // The first segment holding t (segments are in order and t increases).
        let segs = &self.plan.segments;
        while segs.get(self.segment_cursor).is_some_and(|s| t > s.end_s()) {
            self.segment_cursor += 1;
        }
        let current = segs
            .get(self.segment_cursor)
            .filter(|s| t >= s.start_s)
            .map(|_| self.segment_cursor);
        if let Some(i) = current {
            // Trapezoidal integral of the Coriolis term over the segment; only the
            // horizontal part (the vertical channel is held or damped).
            let mut c = -2.0
                * self
                    .plan
                    .table
                    .earth_rate_enu_rad_s
                    .cross(&self.last.vel_err_enu_mps);
            c.z = 0.0;
            if let Some((t0, c0)) = self.last_coriolis
                && t > t0
            {
                self.coriolis_dv[i] += 0.5 * (c0 + c) * (t - t0);
            }
            self.last_coriolis = Some((t, c));
            let kind = self.plan.segments[i].kind;
            let (a, b) = self.steady_s[i];
            if (a..=b).contains(&t) && a < b {
                self.segment_fits[i].push(t, self.last.heading_err_rad);
                if kind == SegmentKind::Precession {
                    for (f, v) in self.att_fits[i]
                        .iter_mut()
                        .zip(self.last.att_err_enu_rad.iter())
                    {
                        f.push(t, *v);
                    }
                }
            }
            if kind == SegmentKind::Hold {
                for (f, v) in self.hold_vel_fits[i]
                    .iter_mut()
                    .zip(self.last.vel_err_enu_mps.iter())
                {
                    f.push(t, *v);
                }
            }
        }
        // Marks are set in order: the boundaries ascend and t increases.
        while self
            .boundaries_s
            .get(self.mark_cursor)
            .is_some_and(|b| t >= *b)
        {
            let m = &mut self.marks[self.mark_cursor];
            if m.is_none() {
                *m = Some(Mark {
                    vel: self.last.vel_err_enu_mps,
                    att: self.last.att_err_enu_rad,
                    lin: self.last_lin.map(|l| l.vel_err_enu_mps),
                });
            }
            self.mark_cursor += 1;
        }
        if let Some(dt) = self.opts.series_every_s
            && t >= self.next_series_t
        {
            self.next_series_t += dt;
            let axes = self.plan.axis_states(truth.t_s);
            self.series.push(SeriesPoint {
                t_s: t,
                axis_angle_rad: axes.map(|k| k.angle_rad),
                vel_err_enu_mps: self.last.vel_err_enu_mps.into(),
                att_err_enu_rad: self.last.att_err_enu_rad.into(),
                linear_vel_err_enu_mps: self.last_lin.map(|l| l.vel_err_enu_mps.into()),
            });
        }
    }

    /// Goes on with `plan`, a later revision of the current one (segments appended,
    /// command mode), which must not change the motion at or before the samples
    /// already scored (their truth and delayed forcing have been evaluated).
    pub fn extend_plan(&mut self, plan: Arc<Plan>) -> Result<(), PlanUpdateError> {
        let change_s = plan
            .first_change_after(&self.plan)
            .ok_or(PlanUpdateError::NotAnExtension)?;
        // The truth was read at the sample times and, for the linear model's forcing,
        // at t - tau: later than t only for a leading (negative) delay.
        let lead_s = self.imu.delays.max_lead_s();
        let done = self.last_index.unwrap_or(0).max(self.lin_index);
        let horizon_s = (done as f64 * self.imu.interval_s() + lead_s).max(self.read_until_s);
        if done > 0 && change_s < horizon_s {
            return Err(PlanUpdateError::Late {
                change_s,
                horizon_s,
            });
        }
        self.boundaries_s = plan.segments.iter().map(|s| s.start_s).collect();
        self.boundaries_s.push(plan.duration_s());
        self.marks.resize(self.boundaries_s.len(), None);
        self.segment_fits
            .resize(plan.segments.len(), LineFit::default());
        self.hold_vel_fits
            .resize(plan.segments.len(), Default::default());
        self.att_fits
            .resize(plan.segments.len(), Default::default());
        self.steady_s = plan.segments.iter().map(|s| s.steady_span_s()).collect();
        self.coriolis_dv
            .resize(plan.segments.len(), Vector3::zeros());
        self.plan = plan;
        // The rest after the old plan is not the new plan's (its segments follow).
        self.still = None;
        self.span = (0.0, 0.0, 0.0, false);
        Ok(())
    }

    /// Segment `i`'s velocity step between line fits over the holds around it (see
    /// [`SegmentReport::bridged_dv_enu_mps`]).
    fn bridged_step(&self, i: usize) -> Option<[f64; 3]> {
        const MIN_HOLD_S: f64 = 0.5;
        let segs = &self.plan.segments;
        let seg = segs.get(i)?;
        let is_hold = |j: usize| {
            segs.get(j)
                .is_some_and(|s| s.kind == SegmentKind::Hold && s.duration_s >= MIN_HOLD_S)
        };
        if seg.kind == SegmentKind::Hold || i == 0 || !is_hold(i - 1) || !is_hold(i + 1) {
            return None;
        }
        let t_mid = seg.start_s + 0.5 * seg.duration_s;
        let (before, after) = (&self.hold_vel_fits[i - 1], &self.hold_vel_fits[i + 1]);
        let mut dv = [0.0; 3];
        for k in 0..3 {
            dv[k] = after[k].value_at(t_mid)? - before[k].value_at(t_mid)?;
        }
        Some(dv)
    }

    /// The error time series so far (since the last [`Scorer::take_series`]).
    pub fn series(&self) -> &[SeriesPoint] {
        &self.series
    }

    /// Takes the series points produced since the last call: a caller that streams the
    /// series to a file keeps the memory of a run flat in its length.
    pub fn take_series(&mut self) -> Vec<SeriesPoint> {
        std::mem::take(&mut self.series)
    }

    /// The report so far (normally called once the stream has ended), with the given
    /// IMU stream statistics: every measured and predicted number, the three-roll
    /// estimate from the drift-corrected steps. Its stream counts are empty and its
    /// status is not yet a verdict: [`Report::conclude`] sets both.
    pub fn report(&self, imu: ImuStats, id: &Identity) -> Report {
        let end_mark = Mark {
            vel: self.last.vel_err_enu_mps,
            att: self.last.att_err_enu_rad,
            lin: self.last_lin.map(|l| l.vel_err_enu_mps),
        };
        let mark = |i: usize| self.marks.get(i).copied().flatten().unwrap_or(end_mark);
        let f_n = Vector3::new(0.0, 0.0, self.plan.table.gravity_mps2);
        let mut segments = Vec::new();
        let mut closed = Vec::new();
        let mut linear = Vec::new();
        for (i, s) in self.plan.segments.iter().enumerate() {
            let (a, b) = (mark(i), mark(i + 1));
            let mut tilt = -a.att.cross(&f_n) * s.duration_s;
            tilt.z = 0.0;
            segments.push(SegmentOut {
                index: i + 1,
                kind: s.kind.name().to_string(),
                label: s.label.clone(),
                start_s: s.start_s,
                end_s: s.end_s(),
                dv_enu_mps: (b.vel - a.vel).into(),
                bridged_dv_enu_mps: self.bridged_step(i),
                drift_corrected_dv_enu_mps: (b.vel - a.vel - self.coriolis_dv[i] - tilt).into(),
                heading_drift_deg_h: self.segment_fits[i].slope().map(rad_s_to_deg_h),
                attitude_drift_enu_deg_h: (s.kind == SegmentKind::Precession)
                    .then(|| {
                        let f = &self.att_fits[i];
                        Some([f[0].slope()?, f[1].slope()?, f[2].slope()?].map(rad_s_to_deg_h))
                    })
                    .flatten(),
            });
            if let Some((x, y)) = a.lin.zip(b.lin) {
                linear.push(LinearSegment {
                    index: i + 1,
                    dv_enu_mps: (y - x).into(),
                });
            }
            let rocking = predictions::rocking_heading_drift(&self.plan, i, &self.gyro_delay_s);
            closed.push(ClosedFormSegment {
                index: i + 1,
                kind: s.kind.name().to_string(),
                dv_enu_mps: predictions::segment_velocity_change(
                    &self.plan,
                    i,
                    &self.accel_delay_s,
                    &self.gyro_delay_s,
                )
                .map(Into::into),
                heading_drift_deg_h: rocking.map(|r| rad_s_to_deg_h(r.0)),
                heading_drift_small_amplitude_deg_h: rocking.map(|r| rad_s_to_deg_h(r.1)),
                mean_gyro_forcing_enu_deg_h: self.mean_gyro_forcing_deg_h(i),
            });
        }
        let estimated = predictions::estimate_delays_from_segments(
            &self.plan,
            &segments,
            predictions::StepMethod::DriftCorrected,
        );
        Report {
            schema: REPORT_SCHEMA.to_string(),
            scenario: id.scenario.clone(),
            run_id: id.run_id.clone(),
            algorithm: id.algorithm.clone(),
            status: Status {
                ok: false,
                reason: "not concluded".into(),
            },
            imu,
            vertical_channel: self.opts.vertical.name().to_string(),
            delays_compensated: self.opts.compensate.is_some(),
            final_errors: (&self.last).into(),
            heading_drift_deg_h: self.fit.slope().map(rad_s_to_deg_h),
            segments,
            predicted: Predicted {
                closed_form: ClosedForm { segments: closed },
                linear_model: self.last_lin.as_ref().map(|l| LinearModel {
                    final_errors: Some(l.into()),
                    heading_drift_deg_h: self.lin_fit.slope().map(rad_s_to_deg_h),
                    segments: linear,
                }),
                estimated_delays: estimated.map(|e| EstimatedDelays {
                    method: e.method().to_string(),
                    accel_minus_gyro_delay_ns: e.accel_minus_gyro_delay_s.map(|x| x * 1e9),
                }),
                model_fit: self.model_fit(),
            },
            stream: StreamStats::default(),
            solution: None,
            encoder_truth: None,
        }
    }

    /// The model fit over the record so far, when the options ask for it.
    fn model_fit(&self) -> Option<crate::report::ModelFit> {
        let (rec, _) = self.record.as_ref()?;
        let opts = self.opts.estimate.as_ref()?;
        let fit = estimator::fit(&self.plan, &self.imu, rec, opts);
        Some(estimator::model_fit_report(&fit, opts))
    }

    /// Precession segment `i`: the time average of the gyro-delay forcing over the
    /// cruise at full rate (the ramps excluded), with 64 points per period of the
    /// fastest motion content (docs/physics.md#precession), deg/h.
    fn mean_gyro_forcing_deg_h(&self, i: usize) -> Option<[f64; 3]> {
        let s = &self.plan.segments[i];
        if s.kind != SegmentKind::Precession || self.gyro_delay_s.iter().all(|&d| d == 0.0) {
            return None;
        }
        let ramp = match s.profiles[0] {
            sinsbench_motion::profile::Profile::Slew { ramp_s, .. } => ramp_s,
            _ => 0.0,
        };
        let (t0, t1) = (s.start_s + ramp, s.end_s() - ramp);
        let w = self.plan.piece_at(0.5 * (t0 + t1)).content_rad_s;
        let n = ((t1 - t0) * w / std::f64::consts::TAU * 64.0).clamp(1e3, 2e6) as usize;
        Some(
            predictions::mean_gyro_forcing(&self.plan, t0, t1, n, &self.gyro_delay_s)
                .map(rad_s_to_deg_h)
                .into(),
        )
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::errors::{initial_state, true_point};
    use sinsbench_imu::ImuConfig;
    use sinsbench_motion::BenchConfig;

    /// A 3-axis 1:2 precession between holds, six different delays at 2 kHz: the
    /// stencils' shared span is smooth inside the precession and not around its ramps
    /// (the model fit's tests read their precession from here too).
    pub(crate) fn precession_with_six_delays() -> (Arc<Plan>, ImuParams) {
        let plan = BenchConfig::from_toml(
            r#"
            [site]
            latitude_deg = 55.75
            longitude_deg = 37.62
            [table]
            [[table.axis]]
            direction_enu = [0.0, 0.0, 1.0]
            max_accel_deg_s2 = 100.0
            [[table.axis]]
            direction_enu = [1.0, 0.0, 0.0]
            initial_angle_deg = 30.0
            [[table.axis]]
            direction_enu = [0.0, 0.0, 1.0]
            max_accel_deg_s2 = 100.0
            [[plan.segment]]
            kind = "hold"
            duration_s = 0.5
            [[plan.segment]]
            kind = "precession"
            outer_rate_deg_s = 60.0
            preset = "one_to_two"
            cone_angle_deg = 30.0
            duration_s = 3.0
            "#,
        )
        .and_then(|c| c.to_plan())
        .unwrap();
        let imu = ImuConfig::from_toml(
            r#"
            rate_hz = 2000
            form = "increments"
            accel_delay_ns = [1000000, 500000, -250000]
            gyro_delay_ns = [1000, -2000, 3000]
            "#,
        )
        .and_then(|c| c.to_params())
        .unwrap();
        (Arc::new(plan), imu)
    }

    /// The forcing of all stencils at once ([`Scorer::forcing_by_stencils`]) is the
    /// per-group path's, bit for bit: the linear model stepped by each gives the same
    /// bits at every sample, through the holds, the ramps and the precession.
    #[test]
    fn stencils_together_give_the_per_group_forcing_bit_for_bit() {
        let (plan, imu) = precession_with_six_delays();
        let clock = imu.clock();
        let mut together = Scorer::new(plan.clone(), imu.clone(), NavOptions::default());
        let mut per_group = together.clone();
        per_group.stencil_span = None;
        assert!(together.stencil_span.is_some());
        for k in 1..=7_000 {
            let state = initial_state(&true_point(&plan, clock.t_s(k)));
            together.score(k, &state);
            per_group.score(k, &state);
            let (a, b) = (together.last_lin.unwrap(), per_group.last_lin.unwrap());
            for (x, y) in a
                .vel_err_enu_mps
                .iter()
                .chain(a.att_err_enu_rad.iter())
                .zip(b.vel_err_enu_mps.iter().chain(b.att_err_enu_rad.iter()))
            {
                assert_eq!(x.to_bits(), y.to_bits(), "sample {k}");
            }
        }
        // Both paths met both cases: interpolated (inside the motion) and evaluated
        // (around the phase changes).
        let (interpolated, evaluated) = together.lag_counts();
        assert!(
            interpolated > 30_000 && evaluated > 100,
            "{interpolated} / {evaluated}"
        );
        assert_eq!(together.lag_counts(), per_group.lag_counts());
    }
}
