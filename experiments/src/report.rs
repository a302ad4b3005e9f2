//! What an experiment gives, and reading numbers out of a run's report.

use serde_json::Value;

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

/// `report[path...]` as a number.
pub fn num(v: &Value) -> Option<f64> {
    v.as_f64()
}

/// Segment `index` (1-based, as in the report) of `report["segments"]`.
pub fn segment(report: &Value, index: usize) -> &Value {
    &report["segments"][index - 1]
}

/// The closed-form prediction of segment `index` (1-based).
pub fn closed_form(report: &Value, index: usize) -> &Value {
    &report["predicted"]["closed_form"]["segments"][index - 1]
}

/// The linear model's velocity change over segment `index` (1-based).
pub fn linear_dv(report: &Value, index: usize) -> Option<[f64; 3]> {
    let segs = report["predicted"]["linear_model"]["segments"].as_array()?;
    let s = segs
        .iter()
        .find(|s| s["index"].as_u64() == Some(index as u64))?;
    vec3(&s["dv_enu_mps"])
}

pub fn vec3(v: &Value) -> Option<[f64; 3]> {
    Some([v[0].as_f64()?, v[1].as_f64()?, v[2].as_f64()?])
}

/// 1-based indices of the segments of `kind`.
pub fn indices_of(report: &Value, kind: &str) -> Vec<usize> {
    report["segments"]
        .as_array()
        .into_iter()
        .flatten()
        .filter(|s| s["kind"].as_str() == Some(kind))
        .filter_map(|s| s["index"].as_u64().map(|i| i as usize))
        .collect()
}

/// The measured step of segment `index` less the drift that the errors carried into
/// it cause during it (`drift_corrected_dv_enu_mps`: Coriolis of the velocity error,
/// tilt of the attitude error at its start), the step the closed forms describe.
pub fn step(report: &Value, index: usize) -> [f64; 3] {
    vec3(&segment(report, index)["drift_corrected_dv_enu_mps"]).unwrap_or([f64::NAN; 3])
}

/// The end-minus-start velocity change of segment `index` (what the linear model's
/// segment values also are).
pub fn plain_step(report: &Value, index: usize) -> [f64; 3] {
    vec3(&segment(report, index)["dv_enu_mps"]).unwrap_or([f64::NAN; 3])
}
