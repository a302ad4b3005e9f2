//! A run as Foxglove shows it: the run's messages turned into Foxglove's well-known
//! schemas (the gimbals and the IMU as frame transforms, a simple model of the table as
//! a scene) and into flat display messages (the IMU's f and ω, each navigator's errors
//! beside the linear model's prediction, its final report, the processes' status).
//! Pure conversion, no IO: the live view ([`crate::live`]) serves these over the
//! Foxglove WebSocket protocol, and a recording can carry the same channels.
//!
//! Frames: `enu` (the site's local level frame, the table's base: every gimbal angle
//! zero), `gimbal_1` (outer) … `gimbal_n`, and `imu` (the instrument axes). Each
//! transform gives the child's orientation in its parent (`parent_from_child`), so
//! their product from `enu` to `imu` is the truth's `nav_from_body`.

use foxglove::schemas::{
    ArrowPrimitive, Color, CubePrimitive, CylinderPrimitive, FrameTransform, FrameTransforms, Pose,
    Quaternion, SceneEntity, SceneUpdate, Timestamp, Vector3,
};
use nalgebra::{Matrix3, Rotation3, Unit, UnitQuaternion, Vector3 as V3};
use sinsbench_imu::wire::ImuBatch;
use sinsbench_motion::Plan;
use sinsbench_proto::v1;

/// The gimbals' and the IMU's frame transforms (`foxglove.FrameTransforms`).
pub const TOPIC_TF: &str = "/tf";
/// The table's model (`foxglove.SceneUpdate`), attached to the gimbal frames.
pub const TOPIC_SCENE: &str = "/table/model";
/// The IMU's specific force and angular rate ([`ImuView`]).
pub const TOPIC_IMU: &str = "/imu";
/// Each navigator's running errors and the linear model's prediction ([`ErrorsView`]).
pub const TOPIC_ERRORS: &str = "/nav/errors";
/// Each navigator's final errors and counts ([`ReportView`]).
pub const TOPIC_REPORT: &str = "/nav/report";
/// The processes' status and the view's own counts ([`StatusView`]).
pub const TOPIC_STATUS: &str = "/run/status";
/// Every topic the view advertises.
pub const TOPICS: [&str; 6] = [
    TOPIC_TF,
    TOPIC_SCENE,
    TOPIC_IMU,
    TOPIC_ERRORS,
    TOPIC_REPORT,
    TOPIC_STATUS,
];

/// The root frame: the site's ENU.
pub const FRAME_ENU: &str = "enu";
/// The instrument axes.
pub const FRAME_IMU: &str = "imu";

/// Gimbal `k`'s frame (1 = outer).
pub fn gimbal_frame(k: usize) -> String {
    format!("gimbal_{k}")
}

/// One IMU sample for display: mean rates over the sample interval for an increment
/// stream (increment × rate), the instantaneous values for a rate stream.
#[derive(foxglove::Encode, Clone, Debug, Default, PartialEq)]
pub struct ImuView {
    pub t_s: f64,
    pub sample_index: u64,
    pub f_body_x_mps2: f64,
    pub f_body_y_mps2: f64,
    pub f_body_z_mps2: f64,
    pub omega_body_x_rad_s: f64,
    pub omega_body_y_rad_s: f64,
    pub omega_body_z_rad_s: f64,
}

/// A navigator's errors at one instant, beside the linear model's velocity error
/// (`has_prediction` false and the predicted fields 0 when the model is off).
#[derive(foxglove::Encode, Clone, Debug, Default, PartialEq)]
pub struct ErrorsView {
    pub algorithm: String,
    pub t_s: f64,
    pub vel_err_e_mps: f64,
    pub vel_err_n_mps: f64,
    pub vel_err_u_mps: f64,
    pub has_prediction: bool,
    pub predicted_vel_err_e_mps: f64,
    pub predicted_vel_err_n_mps: f64,
    pub predicted_vel_err_u_mps: f64,
    pub att_err_e_rad: f64,
    pub att_err_n_rad: f64,
    pub att_err_u_rad: f64,
}

/// A navigator's final report (its wire summary, `ErrorReport`).
#[derive(foxglove::Encode, Clone, Debug, Default, PartialEq)]
pub struct ReportView {
    pub algorithm: String,
    pub t_s: f64,
    pub vel_err_e_mps: f64,
    pub vel_err_n_mps: f64,
    pub vel_err_u_mps: f64,
    pub pos_err_e_m: f64,
    pub pos_err_n_m: f64,
    pub pos_err_u_m: f64,
    pub att_err_e_rad: f64,
    pub att_err_n_rad: f64,
    pub att_err_u_rad: f64,
    /// The heading drift, where the run measured one (`has_heading_drift`).
    pub has_heading_drift: bool,
    pub heading_drift_deg_h: f64,
    pub samples: u64,
    pub lost: u64,
    pub out_of_order: u64,
}

/// A process's status, or the view's own (`process` = the view): what it received
/// and what it dropped for display (the run's own streams are never touched).
#[derive(foxglove::Encode, Clone, Debug, Default, PartialEq)]
pub struct StatusView {
    pub process: String,
    pub state: String,
    pub t_s: f64,
    pub segment_index: u32,
    pub message: String,
    /// The view's counts (0 in another process's status).
    pub view_batches: u64,
    pub view_batches_dropped: u64,
    pub view_truth: u64,
}

fn vec3(v: &V3<f64>) -> Vector3 {
    Vector3 {
        x: v.x,
        y: v.y,
        z: v.z,
    }
}

fn quat(q: &UnitQuaternion<f64>) -> Quaternion {
    Quaternion {
        x: q.i,
        y: q.j,
        z: q.k,
        w: q.w,
    }
}

/// A timestamp from Unix nanoseconds (negative: the epoch).
pub fn timestamp(unix_ns: i64) -> Timestamp {
    let ns = u64::try_from(unix_ns).unwrap_or(0);
    Timestamp::new(
        u32::try_from(ns / 1_000_000_000).unwrap_or(u32::MAX),
        (ns % 1_000_000_000) as u32,
    )
}

/// The table's geometry as the view draws it: the axes' directions in their parents'
/// frames and the IMU's mounting on the inner gimbal.
#[derive(Clone, Debug)]
pub struct Geometry {
    directions: Vec<Unit<V3<f64>>>,
    inner_from_body: UnitQuaternion<f64>,
}

impl Geometry {
    /// From a validated plan.
    pub fn of(plan: &Plan) -> Self {
        let t = &plan.table;
        Self {
            directions: t
                .axes
                .iter()
                .map(|a| Unit::new_normalize(a.direction_parent))
                .collect(),
            inner_from_body: UnitQuaternion::from_rotation_matrix(
                &Rotation3::from_matrix_unchecked(t.inner_from_body),
            ),
        }
    }

    /// The number of gimbals.
    pub fn axes(&self) -> usize {
        self.directions.len()
    }

    /// Each gimbal's `parent_from_child` at these angles (outer first), then the IMU's
    /// mounting: every link from `enu` to `imu`.
    pub fn links(&self, angles_rad: &[f64]) -> Vec<(String, String, UnitQuaternion<f64>)> {
        let mut out = Vec::with_capacity(self.directions.len() + 1);
        let mut parent = FRAME_ENU.to_string();
        for (k, d) in self.directions.iter().enumerate() {
            let angle = angles_rad.get(k).copied().unwrap_or(0.0);
            let child = gimbal_frame(k + 1);
            out.push((
                parent.clone(),
                child.clone(),
                UnitQuaternion::from_axis_angle(d, angle),
            ));
            parent = child;
        }
        out.push((parent, FRAME_IMU.to_string(), self.inner_from_body));
        out
    }

    /// The frame transforms at these angles, stamped `unix_ns`.
    pub fn transforms(&self, angles_rad: &[f64], unix_ns: i64) -> FrameTransforms {
        let ts = timestamp(unix_ns);
        FrameTransforms {
            transforms: self
                .links(angles_rad)
                .into_iter()
                .map(|(p, c, q)| FrameTransform {
                    timestamp: Some(ts),
                    parent_frame_id: p,
                    child_frame_id: c,
                    translation: Some(Vector3::default()),
                    rotation: Some(quat(&q)),
                })
                .collect(),
        }
    }

    /// `enu_from_imu` at these angles: the product of [`Geometry::links`].
    pub fn enu_from_imu(&self, angles_rad: &[f64]) -> Matrix3<f64> {
        self.links(angles_rad)
            .iter()
            .fold(UnitQuaternion::identity(), |acc, (_, _, q)| acc * q)
            .to_rotation_matrix()
            .into_inner()
    }

    /// A simple model of the table: a pedestal under it, each gimbal a disc about its
    /// own axis (outer largest), the IMU a box with its x (red), y (green) and z
    /// (blue) axes as arrows.
    pub fn scene(&self, unix_ns: i64) -> SceneUpdate {
        let ts = timestamp(unix_ns);
        let color = |r, g, b, a| Some(Color { r, g, b, a });
        let z = V3::z_axis();
        // The orientation that turns a primitive's z (a cylinder's axis) or x (an
        // arrow's direction) onto `d`.
        let onto = |from: &Unit<V3<f64>>, d: &Unit<V3<f64>>| {
            UnitQuaternion::rotation_between_axis(from, d).unwrap_or_else(|| {
                UnitQuaternion::from_axis_angle(&V3::y_axis(), std::f64::consts::PI)
            })
        };
        let pose = |q: UnitQuaternion<f64>| {
            Some(Pose {
                position: Some(Vector3::default()),
                orientation: Some(quat(&q)),
            })
        };
        let mut entities = vec![SceneEntity {
            timestamp: Some(ts),
            frame_id: FRAME_ENU.into(),
            id: "pedestal".into(),
            frame_locked: true,
            cubes: vec![CubePrimitive {
                pose: Some(Pose {
                    position: Some(Vector3 {
                        x: 0.0,
                        y: 0.0,
                        z: -0.75,
                    }),
                    orientation: Some(quat(&UnitQuaternion::identity())),
                }),
                size: Some(Vector3 {
                    x: 0.3,
                    y: 0.3,
                    z: 0.5,
                }),
                color: color(0.35, 0.35, 0.38, 1.0),
            }],
            ..Default::default()
        }];
        let n = self.directions.len().max(1) as f64;
        let palette = [(0.2, 0.45, 0.8), (0.85, 0.55, 0.15), (0.3, 0.7, 0.35)];
        for (k, d) in self.directions.iter().enumerate() {
            let diameter = 1.0 - 0.6 * k as f64 / n;
            let (r, g, b) = palette[k % palette.len()];
            entities.push(SceneEntity {
                timestamp: Some(ts),
                frame_id: gimbal_frame(k + 1),
                id: gimbal_frame(k + 1),
                frame_locked: true,
                cylinders: vec![CylinderPrimitive {
                    pose: pose(onto(&z, d)),
                    size: Some(Vector3 {
                        x: diameter,
                        y: diameter,
                        z: 0.03,
                    }),
                    bottom_scale: 1.0,
                    top_scale: 1.0,
                    color: color(r, g, b, 0.45),
                }],
                ..Default::default()
            });
        }
        let arrow = |axis: Unit<V3<f64>>, (r, g, b)| ArrowPrimitive {
            pose: pose(onto(&V3::x_axis(), &axis)),
            shaft_length: 0.25,
            shaft_diameter: 0.015,
            head_length: 0.06,
            head_diameter: 0.04,
            color: color(r, g, b, 1.0),
        };
        entities.push(SceneEntity {
            timestamp: Some(ts),
            frame_id: FRAME_IMU.into(),
            id: "imu".into(),
            frame_locked: true,
            cubes: vec![CubePrimitive {
                pose: pose(UnitQuaternion::identity()),
                size: Some(vec3(&V3::new(0.12, 0.12, 0.08))),
                color: color(0.8, 0.8, 0.82, 1.0),
            }],
            arrows: vec![
                arrow(V3::x_axis(), (0.9, 0.1, 0.1)),
                arrow(V3::y_axis(), (0.1, 0.8, 0.1)),
                arrow(V3::z_axis(), (0.1, 0.2, 0.9)),
            ],
            ..Default::default()
        });
        SceneUpdate {
            deletions: Vec::new(),
            entities,
        }
    }
}

/// The display samples of a batch: those at or after `next_t_s` of plan time, one
/// every `every_s` (0: every sample); returns them and the next display time.
pub fn imu_views(batch: &ImuBatch, next_t_s: f64, every_s: f64) -> (Vec<ImuView>, f64) {
    let rate = f64::from(batch.header.rate_hz);
    let mut next = next_t_s;
    let mut out = Vec::new();
    for s in &batch.samples {
        let t_s = s.t_ns as f64 * 1e-9;
        if t_s < next {
            continue;
        }
        next = if every_s > 0.0 {
            next.max(t_s) + every_s
        } else {
            t_s
        };
        let (f, w) = match (&s.rates, &s.increments) {
            (Some(r), _) => (r.f_body_mps2, r.omega_body_rad_s),
            (None, Some(i)) => (i.dv_body_mps * rate, i.dtheta_body_rad * rate),
            (None, None) => continue,
        };
        out.push(ImuView {
            t_s,
            sample_index: s.index,
            f_body_x_mps2: f.x,
            f_body_y_mps2: f.y,
            f_body_z_mps2: f.z,
            omega_body_x_rad_s: w.x,
            omega_body_y_rad_s: w.y,
            omega_body_z_rad_s: w.z,
        });
    }
    (out, next)
}

fn xyz(v: &Option<v1::Vec3>) -> [f64; 3] {
    v.as_ref().map_or([0.0; 3], |v| [v.x, v.y, v.z])
}

fn finite(what: &str, xs: &[f64]) -> Result<(), String> {
    match xs.iter().find(|x| !x.is_finite()) {
        Some(x) => Err(format!("{what}: {x} is not finite")),
        None => Ok(()),
    }
}

impl TryFrom<&v1::ErrorSample> for ErrorsView {
    type Error = String;
    fn try_from(m: &v1::ErrorSample) -> Result<Self, String> {
        sinsbench_proto::keys::Keys::check_algorithm(&m.algorithm).map_err(|e| e.to_string())?;
        let (v, a) = (xyz(&m.vel_err_enu_mps), xyz(&m.att_err_enu_rad));
        let p = m
            .predicted_vel_err_enu_mps
            .as_ref()
            .map(|p| [p.x, p.y, p.z]);
        finite("vel_err_enu_mps", &v)?;
        finite("att_err_enu_rad", &a)?;
        finite("predicted_vel_err_enu_mps", &p.unwrap_or_default())?;
        let pp = p.unwrap_or_default();
        Ok(Self {
            algorithm: m.algorithm.clone(),
            t_s: m.t_ns as f64 * 1e-9,
            vel_err_e_mps: v[0],
            vel_err_n_mps: v[1],
            vel_err_u_mps: v[2],
            has_prediction: p.is_some(),
            predicted_vel_err_e_mps: pp[0],
            predicted_vel_err_n_mps: pp[1],
            predicted_vel_err_u_mps: pp[2],
            att_err_e_rad: a[0],
            att_err_n_rad: a[1],
            att_err_u_rad: a[2],
        })
    }
}

impl TryFrom<&v1::ErrorReport> for ReportView {
    type Error = String;
    fn try_from(m: &v1::ErrorReport) -> Result<Self, String> {
        sinsbench_proto::keys::Keys::check_algorithm(&m.algorithm).map_err(|e| e.to_string())?;
        let (v, p, a) = (
            xyz(&m.vel_err_enu_mps),
            xyz(&m.pos_err_enu_m),
            xyz(&m.att_err_enu_rad),
        );
        finite("vel_err_enu_mps", &v)?;
        finite("pos_err_enu_m", &p)?;
        finite("att_err_enu_rad", &a)?;
        // NaN: not measured (the wire's "absent"); an infinity is refused.
        let drift = (!m.heading_drift_deg_h.is_nan()).then_some(m.heading_drift_deg_h);
        finite("heading_drift_deg_h", &[drift.unwrap_or(0.0)])?;
        Ok(Self {
            algorithm: m.algorithm.clone(),
            t_s: m.t_ns as f64 * 1e-9,
            vel_err_e_mps: v[0],
            vel_err_n_mps: v[1],
            vel_err_u_mps: v[2],
            pos_err_e_m: p[0],
            pos_err_n_m: p[1],
            pos_err_u_m: p[2],
            att_err_e_rad: a[0],
            att_err_n_rad: a[1],
            att_err_u_rad: a[2],
            has_heading_drift: drift.is_some(),
            heading_drift_deg_h: drift.unwrap_or(0.0),
            samples: m.samples,
            lost: m.lost,
            out_of_order: m.out_of_order,
        })
    }
}

/// The longest status text shown (a longer one is cut, and says so).
pub const MAX_STATUS_MESSAGE: usize = 4096;

impl From<&v1::RunStatus> for StatusView {
    fn from(m: &v1::RunStatus) -> Self {
        let state = v1::RunState::try_from(m.state).map_or_else(
            |_| format!("unknown ({})", m.state),
            |s| s.as_str_name().to_string(),
        );
        let mut message: String = m.message.chars().take(MAX_STATUS_MESSAGE).collect();
        if message.len() < m.message.len() {
            message.push_str(" [cut]");
        }
        let mut process: String = m.process.chars().take(64).collect();
        if process.is_empty() {
            process = "?".into();
        }
        Self {
            process,
            state,
            t_s: m.t_ns as f64 * 1e-9,
            segment_index: m.segment_index,
            message,
            ..Default::default()
        }
    }
}

/// A message to show, on its topic.
#[derive(Clone, Debug, PartialEq)]
pub enum Shown {
    Tf(FrameTransforms),
    Scene(SceneUpdate),
    Imu(ImuView),
    Errors(ErrorsView),
    Report(ReportView),
    Status(StatusView),
}

impl Shown {
    /// The topic it is shown on.
    pub fn topic(&self) -> &'static str {
        match self {
            Shown::Tf(_) => TOPIC_TF,
            Shown::Scene(_) => TOPIC_SCENE,
            Shown::Imu(_) => TOPIC_IMU,
            Shown::Errors(_) => TOPIC_ERRORS,
            Shown::Report(_) => TOPIC_REPORT,
            Shown::Status(_) => TOPIC_STATUS,
        }
    }
}

/// What a [`Viewer`] received and refused.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ViewCounts {
    /// IMU batches received, and batches never received (gaps in their sequence
    /// numbers: dropped before the viewer, or lost by the run).
    pub batches: u64,
    pub batches_not_seen: u64,
    pub truth: u64,
    /// Messages refused (malformed or with values out of bounds), with the first one.
    pub refused: u64,
    pub first_refused: Option<String>,
}

/// The most navigators a viewer tells apart (more are refused, so a flood of names
/// cannot grow its memory).
pub const MAX_ALGORITHMS: usize = 64;

/// Turns the run's messages (topics relative to the run, payloads as on the wire) into
/// what is shown, each stamped (Unix ns): plan start + plan time in a realtime run,
/// else the time the message was received.
#[derive(Clone, Debug, Default)]
pub struct Viewer {
    geometry: Option<Geometry>,
    realtime_origin_ns: Option<i64>,
    next_seq: Option<u64>,
    algorithms: Vec<String>,
    pub counts: ViewCounts,
}

impl Viewer {
    /// The geometry of the plan received, if any.
    pub fn geometry(&self) -> Option<&Geometry> {
        self.geometry.as_ref()
    }

    /// The stamp of plan time `t_ns` received at `now_ns`.
    pub fn stamp(&self, t_ns: i64, now_ns: i64) -> u64 {
        let ns = self
            .realtime_origin_ns
            .map_or(now_ns, |o| o.saturating_add(t_ns));
        u64::try_from(ns).unwrap_or(0)
    }

    fn refuse(&mut self, topic: &str, why: impl std::fmt::Display) -> Vec<(Shown, u64)> {
        self.counts.refused += 1;
        if self.counts.first_refused.is_none() {
            self.counts.first_refused = Some(format!("{topic}: {why}"));
        }
        Vec::new()
    }

    /// What the message on `topic` shows (nothing for a topic it does not show, or a
    /// refused message, counted).
    pub fn on_message(&mut self, topic: &str, payload: &[u8], now_ns: i64) -> Vec<(Shown, u64)> {
        use prost::Message;
        let parts: Vec<&str> = topic.split('/').collect();
        match parts.as_slice() {
            ["table", "plan"] => match v1::TablePlan::decode(payload)
                .map_err(|e| e.to_string())
                .and_then(|m| {
                    Plan::try_from(&m)
                        .map(|p| (m, p))
                        .map_err(|e| e.to_string())
                }) {
                Ok((m, p)) => {
                    self.realtime_origin_ns = (m.pacing == v1::Pacing::Realtime as i32
                        && m.start_unix_ns > 0)
                        .then_some(m.start_unix_ns);
                    let g = Geometry::of(&p);
                    let start = p.axis_states(0.0).map(|k| k.angle_rad);
                    let at = self.stamp(0, now_ns);
                    let out = vec![
                        (Shown::Tf(g.transforms(&start[..g.axes()], at as i64)), at),
                        (Shown::Scene(g.scene(at as i64)), at),
                    ];
                    self.geometry = Some(g);
                    out
                }
                Err(e) => self.refuse(topic, e),
            },
            ["table", "truth"] => {
                let m = match v1::TruthState::decode(payload) {
                    Ok(m) => m,
                    Err(e) => return self.refuse(topic, e),
                };
                self.counts.truth += 1;
                let Some(g) = &self.geometry else {
                    return Vec::new();
                };
                let n = g.axes();
                if m.axis_angle_rad.len() != n || m.axis_angle_rad.iter().any(|a| !a.is_finite()) {
                    let why = format!(
                        "axis_angle_rad: {} values, must be {n} (the table's axes), all finite",
                        m.axis_angle_rad.len()
                    );
                    return self.refuse(topic, why);
                }
                let at = self.stamp(m.t_ns, now_ns);
                vec![(Shown::Tf(g.transforms(&m.axis_angle_rad, at as i64)), at)]
            }
            ["imu", "batch"] => {
                let b = match v1::ImuBatch::decode(payload)
                    .map_err(|e| e.to_string())
                    .and_then(|m| ImuBatch::try_from(&m).map_err(|e| e.to_string()))
                {
                    Ok(b) => b,
                    Err(e) => return self.refuse(topic, e),
                };
                self.counts.batches += 1;
                let seq = b.header.seq;
                if let Some(next) = self.next_seq
                    && seq > next
                {
                    self.counts.batches_not_seen =
                        self.counts.batches_not_seen.saturating_add(seq - next);
                }
                let after = seq.saturating_add(1);
                self.next_seq = Some(self.next_seq.map_or(after, |n| n.max(after)));
                // The batch's last sample: its latest value.
                let Some(last) = b.samples.last() else {
                    return Vec::new();
                };
                let at = self.stamp(last.t_ns, now_ns);
                let (views, _) = imu_views(&b, last.t_ns as f64 * 1e-9, f64::INFINITY);
                views.into_iter().map(|v| (Shown::Imu(v), at)).collect()
            }
            ["nav", _, kind @ ("errors" | "report")] => {
                // A navigator's message: its time, its algorithm, and what it shows.
                let decoded = if *kind == "errors" {
                    v1::ErrorSample::decode(payload)
                        .map_err(|e| e.to_string())
                        .and_then(|m| ErrorsView::try_from(&m).map(|v| (m.t_ns, v)))
                        .map(|(t, v)| (t, v.algorithm.clone(), Shown::Errors(v)))
                } else {
                    v1::ErrorReport::decode(payload)
                        .map_err(|e| e.to_string())
                        .and_then(|m| ReportView::try_from(&m).map(|v| (m.t_ns, v)))
                        .map(|(t, v)| (t, v.algorithm.clone(), Shown::Report(v)))
                };
                match decoded {
                    Ok((_, alg, _)) if !self.known_algorithm(&alg) => {
                        self.refuse(topic, format!("more than {MAX_ALGORITHMS} algorithms"))
                    }
                    Ok((t_ns, _, shown)) => vec![(shown, self.stamp(t_ns, now_ns))],
                    Err(e) => self.refuse(topic, e),
                }
            }
            ["status", _] => match v1::RunStatus::decode(payload) {
                Ok(m) => {
                    let at = self.stamp(m.t_ns, now_ns);
                    vec![(Shown::Status(StatusView::from(&m)), at)]
                }
                Err(e) => self.refuse(topic, e),
            },
            _ => Vec::new(),
        }
    }

    /// Whether `name` is one of the navigators told apart (adding it if there is room).
    fn known_algorithm(&mut self, name: &str) -> bool {
        if self.algorithms.iter().any(|a| a == name) {
            return true;
        }
        if self.algorithms.len() >= MAX_ALGORITHMS {
            return false;
        }
        self.algorithms.push(name.to_string());
        true
    }

    /// The navigators whose errors or report were shown.
    pub fn algorithms(&self) -> &[String] {
        &self.algorithms
    }
}
