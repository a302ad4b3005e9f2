//! Bench logs in and out: the IMU's samples and the table's encoder angles as the
//! documented CSV files of docs/bench-logs.md, read line by line (no IO here: the
//! caller hands over the lines), every value bounded and every refusal naming the line
//! and the column.
//!
//! - [`ImuLogReader`]: one IMU sample per line, on the IMU's sample clock; the first
//!   sample is index 1, and plan time 0 is one interval before it (an increment covers
//!   the interval that ends at its time stamp).
//! - [`EncoderLog`]: the table's axis angles with their time stamps, and
//!   [`EncoderLog::track`], the spline residual from the plan that makes the truth
//!   (docs/physics.md#encoder-truth).
//! - [`imu_csv_header`], [`imu_csv_line`], [`encoder_csv`]: the same formats written,
//!   for exporting an emulated run.

use serde::{Deserialize, Serialize};
use sinsbench_imu::{ImuParams, ImuSample, Increments, OutputForm, Rates};
use sinsbench_motion::Plan;
use sinsbench_motion::track::Track;
use std::f64::consts::TAU;

/// The longest line read (bytes): longer lines are refused, not truncated.
pub const MAX_LINE_BYTES: usize = 4096;
/// Largest time stamp magnitude accepted (s): a year.
pub const MAX_TIME_S: f64 = 3.2e7;
/// How far a time stamp may stand from the IMU's sample clock, in sample intervals:
/// further off, the log is not on the clock the scenario's `rate_hz` names.
pub const MAX_CLOCK_JITTER: f64 = 0.25;
/// Largest magnitude of a logged increment (rad or m/s) or rate (rad/s or m/s²).
pub const MAX_IMU_VALUE: f64 = 1e6;

/// A bench log that cannot be read, with where.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum LogError {
    #[error("{file} line {line}: {message}")]
    Line {
        file: &'static str,
        line: u64,
        message: String,
    },
    #[error("{file}: {message}")]
    File { file: &'static str, message: String },
}

const INCREMENT_COLUMNS: [&str; 6] = [
    "dtheta_x_rad",
    "dtheta_y_rad",
    "dtheta_z_rad",
    "dv_x_mps",
    "dv_y_mps",
    "dv_z_mps",
];
const RATE_COLUMNS: [&str; 6] = [
    "gyro_x_rad_s",
    "gyro_y_rad_s",
    "gyro_z_rad_s",
    "accel_x_mps2",
    "accel_y_mps2",
    "accel_z_mps2",
];

/// Whether a line carries data (not blank, not a `#` comment).
pub fn is_data(line: &str) -> bool {
    let t = line.trim();
    !t.is_empty() && !t.starts_with('#')
}

/// The refusal of line `line` of `file`.
fn line_error(file: &'static str, line: u64) -> impl Fn(String) -> LogError {
    move |message| LogError::Line {
        file,
        line,
        message,
    }
}

/// A data line's fields, once its length is within [`MAX_LINE_BYTES`].
fn fields<'a>(file: &'static str, line_no: u64, line: &'a str) -> Result<Vec<&'a str>, LogError> {
    if line.len() > MAX_LINE_BYTES {
        return Err(line_error(file, line_no)(format!(
            "longer than {MAX_LINE_BYTES} bytes"
        )));
    }
    Ok(split(line))
}

fn split(line: &str) -> Vec<&str> {
    line.trim().split(',').map(str::trim).collect()
}

fn number(
    file: &'static str,
    line: u64,
    name: &str,
    field: Option<&&str>,
    bound: f64,
) -> Result<f64, LogError> {
    let err = |message: String| LogError::Line {
        file,
        line,
        message,
    };
    let text = field.ok_or_else(|| err(format!("no value for column {name}")))?;
    let v: f64 = text
        .parse()
        .map_err(|_| err(format!("column {name}: {text:?} is not a number")))?;
    if !v.is_finite() || v.abs() > bound {
        return Err(err(format!(
            "column {name}: {v} is not a finite number within ±{bound:e}"
        )));
    }
    Ok(v)
}

/// Reads the IMU log: a header naming the columns, then one sample per line.
#[derive(Debug)]
pub struct ImuLogReader {
    form: OutputForm,
    h_s: f64,
    clock: sins_core::clock::SampleClock,
    t_col: usize,
    cols: [usize; 6],
    n_cols: usize,
    /// Columns present but not used.
    pub ignored_columns: Vec<String>,
    /// The first sample's time stamp, on the IMU's clock (s).
    first_t_s: Option<f64>,
    /// Largest distance of a time stamp from the sample clock (s).
    pub max_jitter_s: f64,
}

impl ImuLogReader {
    /// The reader for a log whose header line is `header`, for the IMU `imu`
    /// (its `rate_hz` and `form`: the columns must be those of the form).
    pub fn new(header: &str, imu: &ImuParams) -> Result<Self, LogError> {
        let names = split(header);
        let file = "IMU log";
        let err = |message: String| LogError::Line {
            file,
            line: 0,
            message,
        };
        if header.len() > MAX_LINE_BYTES {
            return Err(err(format!("header longer than {MAX_LINE_BYTES} bytes")));
        }
        let (form, want) = match imu.form {
            OutputForm::Increments | OutputForm::Both => {
                (OutputForm::Increments, INCREMENT_COLUMNS)
            }
            OutputForm::Rates => (OutputForm::Rates, RATE_COLUMNS),
        };
        let find = |c: &str| names.iter().position(|n| *n == c);
        let t_col = find("t_s").ok_or_else(|| {
            err(format!(
                "the header has no t_s column (found: {})",
                names.join(",")
            ))
        })?;
        let mut cols = [0; 6];
        for (k, c) in want.iter().enumerate() {
            cols[k] = find(c).ok_or_else(|| {
                err(format!(
                    "the scenario's IMU gives {} but the header has no {c} column \
                     (expected t_s,{})",
                    if form == OutputForm::Rates {
                        "rates"
                    } else {
                        "increments"
                    },
                    want.join(",")
                ))
            })?;
        }
        let mut seen = std::collections::HashSet::new();
        if let Some(d) = names.iter().find(|n| !seen.insert(**n)) {
            return Err(err(format!("column {d} appears twice")));
        }
        let ignored_columns = names
            .iter()
            .filter(|n| **n != "t_s" && !want.contains(n))
            .map(|n| n.to_string())
            .collect();
        Ok(Self {
            form,
            h_s: imu.interval_s(),
            clock: imu.clock(),
            t_col,
            cols,
            n_cols: names.len(),
            ignored_columns,
            first_t_s: None,
            max_jitter_s: 0.0,
        })
    }

    /// The time stamp (IMU clock) that is plan time 0: one interval before the first
    /// sample. Known once the first sample is read.
    pub fn origin_s(&self) -> Option<f64> {
        self.first_t_s.map(|t| t - self.h_s)
    }

    /// The sample on data line `line_no` (1-based line number in the file, for the
    /// messages): its index from its time stamp on the sample clock.
    pub fn sample(&mut self, line_no: u64, line: &str) -> Result<ImuSample, LogError> {
        let file = "IMU log";
        let err = line_error(file, line_no);
        let f = fields(file, line_no, line)?;
        if f.len() != self.n_cols {
            return Err(err(format!(
                "{} columns, the header names {}",
                f.len(),
                self.n_cols
            )));
        }
        let t = number(file, line_no, "t_s", f.get(self.t_col), MAX_TIME_S)?;
        let first = *self.first_t_s.get_or_insert(t);
        let k = (t - first) / self.h_s;
        let kr = k.round();
        if kr < 0.0 {
            return Err(err(format!(
                "time stamp {t} s lies before the first sample's {first} s"
            )));
        }
        let jitter = (k - kr).abs();
        if jitter > MAX_CLOCK_JITTER {
            return Err(err(format!(
                "time stamp {t} s lies {jitter:.3} sample intervals off the IMU's \
                 sample clock (at most {MAX_CLOCK_JITTER}): is the scenario's rate_hz \
                 the log's?"
            )));
        }
        self.max_jitter_s = self.max_jitter_s.max(jitter * self.h_s);
        // kr < MAX_TIME_S * rate: an exact integer in f64.
        let index = kr as u64 + 1;
        let mut v = [0.0; 6];
        for (i, c) in self.cols.iter().enumerate() {
            let name = match self.form {
                OutputForm::Rates => RATE_COLUMNS[i],
                _ => INCREMENT_COLUMNS[i],
            };
            v[i] = number(file, line_no, name, f.get(*c), MAX_IMU_VALUE)?;
        }
        let a = nalgebra::Vector3::new(v[0], v[1], v[2]);
        let b = nalgebra::Vector3::new(v[3], v[4], v[5]);
        let t_ns = self.clock.t_ns(index);
        Ok(match self.form {
            OutputForm::Rates => ImuSample {
                index,
                t_ns,
                increments: None,
                rates: Some(Rates {
                    omega_body_rad_s: a,
                    f_body_mps2: b,
                }),
            },
            _ => ImuSample {
                index,
                t_ns,
                increments: Some(Increments {
                    dtheta_body_rad: a,
                    dv_body_mps: b,
                }),
                rates: None,
            },
        })
    }
}

/// The IMU log's header for `form`.
pub fn imu_csv_header(form: OutputForm) -> String {
    let cols = match form {
        OutputForm::Rates => RATE_COLUMNS,
        _ => INCREMENT_COLUMNS,
    };
    format!("t_s,{}", cols.join(","))
}

/// One IMU log line for sample `s` stamped `t_s` (shortest round-trip decimals: the
/// values read back are the same bits); `None` when the sample lacks `form`'s values.
pub fn imu_csv_line(t_s: f64, s: &ImuSample, form: OutputForm) -> Option<String> {
    let (a, b) = match (form, s.increments, s.rates) {
        (OutputForm::Rates, _, Some(r)) => (r.omega_body_rad_s, r.f_body_mps2),
        (OutputForm::Increments | OutputForm::Both, Some(x), _) => {
            (x.dtheta_body_rad, x.dv_body_mps)
        }
        _ => return None,
    };
    Some(format!(
        "{t_s},{},{},{},{},{},{}",
        a[0], a[1], a[2], b[0], b[1], b[2]
    ))
}

/// Writes the IMU log of the next samples of `imu` through sample `last`, in `form`:
/// a comment line (`about`), the column line, then one line per sample stamped with
/// its nominal time plus `origin_s` ([`SampleClock`]) — the format [`ImuLogReader`]
/// reads, so that what `imu-emu --csv` writes `nav-log` takes as a bench log. Returns
/// the samples written; a sample without `form`'s values is an error naming it.
///
/// [`SampleClock`]: sins_core::clock::SampleClock
pub fn write_imu_log(
    w: &mut impl std::io::Write,
    imu: &mut sinsbench_imu::Imu,
    last: u64,
    form: OutputForm,
    origin_s: f64,
    about: &str,
) -> std::io::Result<u64> {
    let clock = imu.params().clock();
    writeln!(w, "# {about}")?;
    writeln!(w, "{}", imu_csv_header(form))?;
    let mut n = 0;
    while imu.next_index() <= last {
        let s = imu.next_sample();
        let line = imu_csv_line(clock.t_s(s.index) + origin_s, &s, form).ok_or_else(|| {
            std::io::Error::other(format!("sample {} has no {form:?} values", s.index))
        })?;
        writeln!(w, "{line}")?;
        n += 1;
    }
    Ok(n)
}

/// The table's log: time stamps and the angle of every axis.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EncoderLog {
    /// Time stamps on the table's clock (s), increasing.
    pub t_s: Vec<f64>,
    /// Per axis, the logged angle (rad).
    pub angle_rad: Vec<Vec<f64>>,
}

/// What the encoder track fit found, for the report.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EncoderTruth {
    /// Encoder samples used.
    pub samples: u64,
    /// The encoders' sample rate (samples over the logged span, Hz).
    pub rate_hz: f64,
    /// Knot spacing of the spline (s).
    pub knot_s: f64,
    /// Plan time of the first and the last encoder sample (s).
    pub span_s: (f64, f64),
    /// Per axis, the rms of the encoder angles about the spline (deg): the
    /// quantisation and whatever the spline does not follow.
    pub fit_rms_deg: Vec<f64>,
    /// Per axis, the largest residual of the encoders from the plan (deg): how far
    /// the table strayed from its plan.
    pub max_residual_from_plan_deg: Vec<f64>,
    /// Table clock minus IMU clock (s), as given.
    pub clock_offset_s: f64,
    /// The encoders' count (deg), as given; 0 when unknown (then the uncertainty
    /// the encoders add is not estimated).
    #[serde(default)]
    pub lsb_deg: f64,
    /// Fits against re-quantised truths behind `encoder_sigma` (0: none).
    #[serde(default)]
    pub truth_runs: u32,
    /// Per fitted parameter, the spread its estimate takes from the encoders'
    /// quantisation alone: the standard deviation over `truth_runs` fits against
    /// truths re-quantised with a random sub-count shift per axis
    /// (docs/physics.md#encoder-truth).
    #[serde(default)]
    pub encoder_sigma: Vec<crate::report::FittedParameter>,
    /// Per fitted parameter, the model fit's 1σ (IMU noise) and the encoders' added
    /// in quadrature: the uncertainty of the estimate from this log.
    #[serde(default)]
    pub total_sigma: Vec<crate::report::FittedParameter>,
}

impl EncoderLog {
    /// Reads the table's log from its lines (`(line number, text)`, comments and
    /// blank lines included); the header is `t_s,axis1_deg[,axis2_deg[,axis3_deg]]`,
    /// one angle column per axis of the table. At most
    /// [`sinsbench_motion::track::MAX_TRACK_SAMPLES`] samples.
    pub fn parse<'a>(
        lines: impl IntoIterator<Item = (u64, &'a str)>,
        axes: usize,
    ) -> Result<Self, LogError> {
        let file = "encoder log";
        let mut header: Option<(Vec<usize>, usize, usize)> = None;
        let mut log = EncoderLog {
            t_s: Vec::new(),
            angle_rad: vec![Vec::new(); axes],
        };
        for (no, line) in lines {
            if !is_data(line) {
                continue;
            }
            let err = line_error(file, no);
            let f = fields(file, no, line)?;
            let Some((cols, t_col, n)) = &header else {
                let t_col = f
                    .iter()
                    .position(|c| *c == "t_s")
                    .ok_or_else(|| err("the header has no t_s column".into()))?;
                let mut cols = Vec::with_capacity(axes);
                for j in 1..=axes {
                    let name = format!("axis{j}_deg");
                    cols.push(f.iter().position(|c| *c == name).ok_or_else(|| {
                        err(format!(
                            "the table has {axes} axes but the header has no {name} column"
                        ))
                    })?);
                }
                if let Some(extra) = f.iter().find(|c| {
                    c.starts_with("axis")
                        && c.ends_with("_deg")
                        && !{ (1..=axes).any(|j| **c == format!("axis{j}_deg")) }
                }) {
                    return Err(err(format!("column {extra}: the table has {axes} axes")));
                }
                header = Some((cols, t_col, f.len()));
                continue;
            };
            if f.len() != *n {
                return Err(err(format!("{} columns, the header names {n}", f.len())));
            }
            if log.t_s.len() >= sinsbench_motion::track::MAX_TRACK_SAMPLES {
                return Err(err(format!(
                    "more than {} samples",
                    sinsbench_motion::track::MAX_TRACK_SAMPLES
                )));
            }
            let t = number(file, no, "t_s", f.get(*t_col), MAX_TIME_S)?;
            if let Some(&prev) = log.t_s.last()
                && t <= prev
            {
                return Err(err(format!(
                    "time stamp {t} s does not follow {prev} s: out of order or repeated"
                )));
            }
            log.t_s.push(t);
            for (j, c) in cols.iter().enumerate() {
                let name = format!("axis{}_deg", j + 1);
                let a = number(file, no, &name, f.get(*c), 1e9)?;
                log.angle_rad[j].push(a.to_radians());
            }
        }
        if header.is_none() {
            return Err(LogError::File {
                file,
                message: "no header line (t_s,axis1_deg,...)".into(),
            });
        }
        if log.t_s.len() < 4 {
            return Err(LogError::File {
                file,
                message: format!("{} samples: at least 4", log.t_s.len()),
            });
        }
        Ok(log)
    }

    /// The truth's track: the residual of the encoder angles from `plan`, at plan
    /// times `t - origin_s - clock_offset_s` (`origin_s`: the IMU time stamp of plan
    /// time 0; `clock_offset_s`: table clock minus IMU clock), unwrapped (encoders
    /// that wrap at 360° are followed through every turn), fitted with knots every
    /// `knot_s`.
    pub fn track(
        &self,
        plan: &Plan,
        origin_s: f64,
        clock_offset_s: f64,
        knot_s: f64,
    ) -> Result<(Track, EncoderTruth), LogError> {
        let file = "encoder log";
        let t: Vec<f64> = self
            .t_s
            .iter()
            .map(|&t| t - clock_offset_s - origin_s)
            .collect();
        let mut residual = Vec::with_capacity(self.angle_rad.len());
        let mut max_res = Vec::new();
        for (j, angles) in self.angle_rad.iter().enumerate() {
            let mut r = Vec::with_capacity(angles.len());
            let mut prev: Option<f64> = None;
            for (&ti, &a) in t.iter().zip(angles) {
                let mut d = a - plan.axis_states(ti)[j].angle_rad;
                d = match prev {
                    // Within half a turn of the previous residual.
                    Some(p) => d + TAU * ((p - d) / TAU).round(),
                    None => d - TAU * (d / TAU).round(),
                };
                prev = Some(d);
                r.push(d);
            }
            max_res.push(r.iter().fold(0.0f64, |m, x| m.max(x.abs())).to_degrees());
            residual.push(r);
        }
        let track = Track::fit(&t, &residual, knot_s).map_err(|e| LogError::File {
            file,
            message: e.to_string(),
        })?;
        let n = t.len();
        let info = EncoderTruth {
            samples: n as u64,
            rate_hz: (n - 1) as f64 / (t[n - 1] - t[0]),
            knot_s: track.knot_s(),
            span_s: (t[0], t[n - 1]),
            fit_rms_deg: track.fit_rms_rad.iter().map(|r| r.to_degrees()).collect(),
            max_residual_from_plan_deg: max_res,
            clock_offset_s,
            ..Default::default()
        };
        Ok((track, info))
    }
}

impl EncoderLog {
    /// The log a table moving as `truth` (a plan with its track: the best estimate of
    /// the motion) would give through encoders of count `lsb_rad` whose zero sits
    /// `shift_rad[j]` (a fraction of a count) away: the angles re-quantised, on the
    /// same time stamps. Fits against such logs show how much the quantisation alone
    /// moves an estimate.
    pub fn requantised(
        &self,
        truth: &Plan,
        origin_s: f64,
        clock_offset_s: f64,
        lsb_rad: f64,
        shift_rad: &[f64],
    ) -> EncoderLog {
        let mut angle_rad = vec![Vec::with_capacity(self.t_s.len()); self.angle_rad.len()];
        for &t in &self.t_s {
            let s = truth.axis_states(t - clock_offset_s - origin_s);
            for (j, out) in angle_rad.iter_mut().enumerate() {
                let a = s[j].angle_rad + shift_rad[j];
                out.push((a / lsb_rad).round() * lsb_rad - shift_rad[j]);
            }
        }
        EncoderLog {
            t_s: self.t_s.clone(),
            angle_rad,
        }
    }
}

/// The table's log of `plan` as a real table's encoders would give it: every axis's
/// angle at `rate_hz` from plan time 0 through `end_s`, rounded to `lsb_deg` counts,
/// stamped on the IMU's clock (plan time + `origin_s`). The encoders' zero sits
/// `zero_counts` of a count (per axis) off the plan's: a real table's counts do not
/// fall on the plan's angles. The CSV text, header first.
pub fn encoder_csv(
    plan: &Plan,
    rate_hz: f64,
    lsb_deg: f64,
    zero_counts: &[f64],
    end_s: f64,
    origin_s: f64,
) -> String {
    let axes = plan.table.axes.len();
    let mut out = String::from("# sinsbench encoder log: plan time + origin, angles in deg\n");
    out += "t_s";
    for j in 1..=axes {
        out += &format!(",axis{j}_deg");
    }
    out.push('\n');
    let n = (end_s * rate_hz).floor() as u64;
    for i in 0..=n {
        let t = i as f64 / rate_hz;
        let s = plan.axis_states(t);
        out += &format!("{}", t + origin_s);
        for (j, k) in s.iter().take(axes).enumerate() {
            let deg = k.angle_rad.to_degrees();
            let q = if lsb_deg > 0.0 {
                let z = zero_counts.get(j).copied().unwrap_or(0.0);
                ((deg / lsb_deg + z).round() - z) * lsb_deg
            } else {
                deg
            };
            out += &format!(",{q}");
        }
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn imu() -> ImuParams {
        ImuParams::ideal(1000, OutputForm::Increments)
    }

    #[test]
    fn an_imu_line_round_trips_to_the_same_bits() {
        let s = ImuSample {
            index: 7,
            t_ns: 7_000_000,
            increments: Some(Increments {
                dtheta_body_rad: nalgebra::Vector3::new(1.0 / 3.0, -2e-9, 0.1),
                dv_body_mps: nalgebra::Vector3::new(9.81e-3, 0.0, -1.0 / 7.0),
            }),
            rates: None,
        };
        let mut r = ImuLogReader::new(&imu_csv_header(OutputForm::Increments), &imu()).unwrap();
        let first = r.sample(2, &imu_csv_line(0.001, &s, OutputForm::Increments).unwrap());
        assert_eq!(first.unwrap().index, 1);
        let back = r
            .sample(3, &imu_csv_line(0.007, &s, OutputForm::Increments).unwrap())
            .unwrap();
        assert_eq!(back.index, 7);
        assert_eq!(back.increments, s.increments);
        assert_eq!(r.origin_s(), Some(0.0));
    }

    #[test]
    fn bad_imu_lines_are_refused_with_line_and_column() {
        let mut r = ImuLogReader::new(
            "t_s,dtheta_x_rad,dtheta_y_rad,dtheta_z_rad,dv_x_mps,dv_y_mps,dv_z_mps,temp_c",
            &imu(),
        )
        .unwrap();
        assert_eq!(r.ignored_columns, vec!["temp_c"]);
        let e = r
            .sample(5, "0.001,0,0,nan,0,0,0,20")
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "IMU log line 5: column dtheta_z_rad: NaN is not a finite number within ±1e6"
        );
        r.sample(6, "0.001,0,0,0,0,0,0,20").unwrap();
        let e = r
            .sample(7, "0.0015,0,0,0,0,0,0,20")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("line 7") && e.contains("0.500 sample intervals off"),
            "{e}"
        );
        let e = r.sample(8, "0.002,0,0,0").unwrap_err().to_string();
        assert!(e.contains("4 columns, the header names 8"), "{e}");
        let e = ImuLogReader::new("t_s,gyro_x_rad_s", &imu())
            .unwrap_err()
            .to_string();
        assert!(e.contains("no dtheta_x_rad column"), "{e}");
    }

    #[test]
    fn encoder_logs_are_checked() {
        let text = "# comment\nt_s,axis1_deg\n0,0\n0.1,1\n0.1,2\n";
        let lines = text.lines().enumerate().map(|(i, l)| (i as u64 + 1, l));
        let e = EncoderLog::parse(lines, 1).unwrap_err().to_string();
        assert!(e.contains("line 5") && e.contains("out of order"), "{e}");
        let lines = "t_s,axis1_deg\n0,0\n"
            .lines()
            .enumerate()
            .map(|(i, l)| (i as u64 + 1, l));
        assert!(
            EncoderLog::parse(lines, 2)
                .unwrap_err()
                .to_string()
                .contains("no axis2_deg")
        );
    }
}
