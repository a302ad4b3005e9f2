//! What an experiment gives, and reading numbers out of a run's report.

use sinsbench_nav::report::{ClosedFormSegment, Report};

/// A table row: one quantity by each method.
#[derive(Clone, Debug)]
pub struct Row {
    pub quantity: String,
    pub unit: &'static str,
    pub closed_form: Option<f64>,
    pub linear: Option<f64>,
    pub sins: f64,
}

impl Row {
    pub fn new(
        quantity: impl Into<String>,
        unit: &'static str,
        closed_form: Option<f64>,
        linear: Option<f64>,
        sins: f64,
    ) -> Self {
        Self {
            quantity: quantity.into(),
            unit,
            closed_form,
            linear,
            sins,
        }
    }
}

/// A headline number checked against its reference.
#[derive(Clone, Debug)]
pub struct Check {
    pub what: String,
    pub measured: f64,
    pub reference: f64,
    /// Allowed |measured - reference|.
    pub tolerance: f64,
    /// Where the reference comes from and why the tolerance is what it is.
    pub why: String,
}

impl Check {
    pub fn pass(&self) -> bool {
        (self.measured - self.reference).abs() <= self.tolerance
    }

    /// A check with a tolerance relative to the reference.
    pub fn relative(
        what: impl Into<String>,
        measured: f64,
        reference: f64,
        rel: f64,
        why: impl Into<String>,
    ) -> Self {
        Self::absolute(what, measured, reference, rel * reference.abs(), why)
    }

    pub fn absolute(
        what: impl Into<String>,
        measured: f64,
        reference: f64,
        tol: f64,
        why: impl Into<String>,
    ) -> Self {
        Self {
            what: what.into(),
            measured,
            reference,
            tolerance: tol,
            why: why.into(),
        }
    }
}

/// Compensated vs uncompensated.
#[derive(Clone, Debug)]
pub struct Compensation {
    pub quantity: String,
    pub unit: &'static str,
    pub fed_back: String,
    pub uncompensated: f64,
    pub compensated: f64,
}

/// The result of one experiment.
#[derive(Clone, Debug, Default)]
pub struct Outcome {
    pub id: &'static str,
    pub title: String,
    /// Markdown: what was run and what it shows.
    pub text: String,
    pub rows: Vec<Row>,
    /// Extra markdown tables (e.g. true vs estimated delays).
    pub tables: Vec<String>,
    pub compensation: Vec<Compensation>,
    /// Figure stems (files `<stem>.svg`, `<stem>.png` in the figure folder).
    pub figures: Vec<(String, String)>,
    pub checks: Vec<Check>,
    pub runs: usize,
    pub wall_s: f64,
}

impl Outcome {
    pub fn failed_checks(&self) -> Vec<&Check> {
        self.checks.iter().filter(|c| !c.pass()).collect()
    }
}

/// The closed-form prediction of segment `index` (1-based), if the report has one.
pub fn closed_form(report: &Report, index: usize) -> Option<&ClosedFormSegment> {
    report.closed_form(index)
}

/// The closed-form East velocity step of segment `index` (1-based).
pub fn closed_form_dv_e(report: &Report, index: usize) -> Option<f64> {
    closed_form(report, index)?.dv_enu_mps.map(|v| v[0])
}

/// The linear model's velocity change over segment `index` (1-based).
pub fn linear_dv(report: &Report, index: usize) -> Option<[f64; 3]> {
    report.linear_dv(index)
}

/// 1-based indices of the segments of `kind`.
pub fn indices_of(report: &Report, kind: &str) -> Vec<usize> {
    report.indices_of(kind)
}

/// Start and end (s) of segment `index` (1-based); zeros when the report lacks it.
pub fn segment_span(report: &Report, index: usize) -> (f64, f64) {
    report
        .segment(index)
        .map_or((0.0, 0.0), |s| (s.start_s, s.end_s))
}

/// The measured step of segment `index` less the drift that the errors carried into
/// it cause during it (`drift_corrected_dv_enu_mps`: Coriolis of the velocity error,
/// tilt of the attitude error at its start), the step the closed forms describe.
pub fn step(report: &Report, index: usize) -> [f64; 3] {
    report
        .segment(index)
        .map_or([f64::NAN; 3], |s| s.drift_corrected_dv_enu_mps)
}

/// The end-minus-start velocity change of segment `index` (what the linear model's
/// segment values also are).
pub fn plain_step(report: &Report, index: usize) -> [f64; 3] {
    report
        .segment(index)
        .map_or([f64::NAN; 3], |s| s.dv_enu_mps)
}
