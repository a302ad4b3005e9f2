//! Scenario files for the experiments, written as the same commented TOML a user
//! writes (README "Scenario files"), so that every run goes through the services'
//! own parsing and validation.

use std::fmt::Write;

/// The bench site of every experiment (the paper's: Moscow).
pub const LATITUDE_DEG: f64 = 55.75;
pub const HEIGHT_M: f64 = 150.0;

/// Normal gravity at the site (m/s²), as the table computes it.
pub fn site_gravity_mps2() -> f64 {
    sins_core::earth::normal_gravity_mps2(LATITUDE_DEG.to_radians(), HEIGHT_M)
}

/// One gimbal axis.
#[derive(Clone, Debug)]
pub struct Axis {
    pub name: &'static str,
    pub direction_enu: [f64; 3],
    pub max_rate_deg_s: f64,
    pub max_accel_deg_s2: Option<f64>,
    pub range_deg: Option<[f64; 2]>,
}

impl Axis {
    pub fn new(name: &'static str, direction_enu: [f64; 3], rate: f64, accel: f64) -> Self {
        Self {
            name,
            direction_enu,
            max_rate_deg_s: rate,
            max_accel_deg_s2: Some(accel),
            range_deg: None,
        }
    }
}

/// A scenario under construction.
#[derive(Clone, Debug)]
pub struct Scenario {
    pub title: String,
    pub axes: Vec<Axis>,
    pub mount_euler_zyx_deg: Option<[f64; 3]>,
    /// `[[plan.segment]]` bodies (without the header).
    pub segments: Vec<String>,
    pub rate_hz: u32,
    pub accel_delay_ns: [i64; 3],
    pub gyro_delay_ns: [i64; 3],
    /// Extra `[imu]` sub-tables (instrument errors), verbatim.
    pub imu_errors: String,
    pub compensate_accel_delay_ns: Option<[i64; 3]>,
    pub compensate_gyro_delay_ns: Option<[i64; 3]>,
    /// `[nav] drift_window_s`: where the run's heading drift is fitted.
    pub drift_window_s: Option<[f64; 2]>,
    pub series_every_s: f64,
    /// Further `[nav]` tables, e.g. `[nav.estimate]`, written after its keys.
    pub nav_tables: String,
}

impl Scenario {
    pub fn new(title: impl Into<String>, axes: Vec<Axis>) -> Self {
        Self {
            title: title.into(),
            axes,
            mount_euler_zyx_deg: None,
            segments: Vec::new(),
            rate_hz: 1000,
            accel_delay_ns: [0; 3],
            gyro_delay_ns: [0; 3],
            imu_errors: String::new(),
            compensate_accel_delay_ns: None,
            compensate_gyro_delay_ns: None,
            drift_window_s: None,
            series_every_s: 0.1,
            nav_tables: String::new(),
        }
    }

    /// The single-axis table of the paper's Fig. 2: the axis horizontal along North.
    pub fn north_roll_table(title: impl Into<String>) -> Self {
        Self::new(
            title,
            vec![Axis::new("roll", [0.0, 1.0, 0.0], 100.0, 100.0)],
        )
    }

    pub fn segment(mut self, body: impl Into<String>) -> Self {
        self.segments.push(body.into());
        self
    }

    pub fn hold(self, duration_s: f64) -> Self {
        self.segment(format!("kind = \"hold\"\nduration_s = {duration_s:?}"))
    }

    /// `turns` 2π rolls about `axis` at 30 deg/s with 30 deg/s² ramps.
    pub fn roll(self, axis: usize, turns: i32, label: &str) -> Self {
        self.segment(format!(
            "label = \"{label}\"\nkind = \"roll\"\naxis = {axis}\nturns = {turns}\nrate_deg_s = 30.0\naccel_deg_s2 = 30.0"
        ))
    }

    pub fn move_to(self, axis: usize, angle_deg: f64) -> Self {
        self.segment(format!(
            "kind = \"move_to\"\naxis = {axis}\nangle_deg = {angle_deg:?}\nrate_deg_s = 30.0\naccel_deg_s2 = 30.0"
        ))
    }

    /// The TOML text.
    pub fn toml(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "# {}\n# Written by sinsbench-experiments.\n", self.title);
        let _ = writeln!(
            s,
            "[site]\nlatitude_deg = {LATITUDE_DEG:?}\nlongitude_deg = 37.62\nheight_m = {HEIGHT_M:?}\n\n[table]"
        );
        for a in &self.axes {
            let _ = writeln!(
                s,
                "[[table.axis]]\nname = \"{}\"\ndirection_enu = {:?}\nmax_rate_deg_s = {:?}",
                a.name, a.direction_enu, a.max_rate_deg_s
            );
            if let Some(acc) = a.max_accel_deg_s2 {
                let _ = writeln!(s, "max_accel_deg_s2 = {acc:?}");
            }
            if let Some(r) = a.range_deg {
                let _ = writeln!(s, "range_deg = {r:?}");
            }
        }
        if let Some(m) = self.mount_euler_zyx_deg {
            let _ = writeln!(s, "[table.mount]\neuler_zyx_deg = {m:?}");
        }
        for seg in &self.segments {
            let _ = writeln!(s, "\n[[plan.segment]]\n{seg}");
        }
        let _ = writeln!(
            s,
            "\n[imu]\nrate_hz = {}\nform = \"increments\"\naccel_delay_ns = {:?}\ngyro_delay_ns = {:?}",
            self.rate_hz, self.accel_delay_ns, self.gyro_delay_ns
        );
        s.push_str(&self.imu_errors);
        s.push_str("\n[nav]\n");
        if let Some(k) = self.compensate_accel_delay_ns {
            let _ = writeln!(s, "compensate_accel_delay_ns = {k:?}");
        }
        if let Some(k) = self.compensate_gyro_delay_ns {
            let _ = writeln!(s, "compensate_gyro_delay_ns = {k:?}");
        }
        if let Some(w) = self.drift_window_s {
            let _ = writeln!(s, "drift_window_s = {w:?}");
        }
        s.push_str(&self.nav_tables);
        let _ = writeln!(s, "\n[run]\nseries_every_s = {:?}", self.series_every_s);
        s
    }
}
