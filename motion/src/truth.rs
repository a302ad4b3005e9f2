//! Truth of the table and of the IMU body at any time, from the analytic plan.

use crate::plan::{Piece, Plan};
use crate::profile::AxisKin;
use nalgebra::{Matrix3, Vector3};
use sins_core::rotation::about_axis;

/// Maximum number of gimbal axes.
pub const MAX_AXES: usize = 3;

/// Rotation kinematics of the body relative to ENU at one instant: everything the
/// sensor models need, computed once per evaluation time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Kinematics {
    pub t_s: f64,
    /// Gimbal states, outer first; entries past the table's axis count are zero.
    pub axis: [AxisKin; MAX_AXES],
    pub nav_from_body: Matrix3<f64>,
    /// Angular rate of the body relative to ENU (Earth-fixed), ENU components.
    pub omega_eb_enu_rad_s: Vector3<f64>,
    /// Its time derivative (ENU components of the angular acceleration).
    pub omega_eb_dot_enu_rad_s2: Vector3<f64>,
}

/// Full truth at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Truth {
    pub kin: Kinematics,
    /// Index of the segment running at `t` (0 before the start, the last after the end).
    pub segment: usize,
    /// Absolute angular rate (Earth rate included), body components (rad/s).
    pub omega_ib_body_rad_s: Vector3<f64>,
    /// Local time derivative of those components (rad/s^2).
    pub omega_ib_dot_body_rad_s2: Vector3<f64>,
    /// Specific force at the common measurement centre (lever arm), body (m/s^2).
    pub f_body_mps2: Vector3<f64>,
    /// What each accelerometer axis measures at its own centre (size effect), m/s^2;
    /// equal to `f_body_mps2` without per-axis offsets.
    pub f_axis_mps2: Vector3<f64>,
    /// Position of the measurement centre relative to the axes' intersection, ENU (m).
    pub centre_enu_m: Vector3<f64>,
    /// Velocity of the measurement centre relative to Earth, ENU (m/s).
    pub centre_vel_enu_mps: Vector3<f64>,
}

impl Truth {
    /// [`Truth::centre_position`] at the table's own site, with the site's radii of
    /// curvature evaluated once (the same values, bit for bit).
    #[inline]
    pub fn centre_position_on(&self, table: &crate::table::Table) -> crate::table::Site {
        let site = &table.site;
        let off = self.centre_enu_m;
        let (r_n, r_e_cos_lat) = table.site_radii_m();
        crate::table::Site {
            latitude_rad: site.latitude_rad + off.y / r_n,
            longitude_rad: site.longitude_rad + off.x / r_e_cos_lat,
            height_m: site.height_m + off.z,
        }
    }

    /// Geodetic position of the measurement centre: the site moved by
    /// `centre_enu_m` (latitude and longitude to first order in offset / radius, a
    /// relative error below 1e-7 for a lever arm of a metre).
    pub fn centre_position(&self, site: &crate::table::Site) -> crate::table::Site {
        let off = self.centre_enu_m;
        let r_n = sins_core::earth::meridian_radius_m(site.latitude_rad) + site.height_m;
        let r_e = sins_core::earth::prime_vertical_radius_m(site.latitude_rad) + site.height_m;
        crate::table::Site {
            latitude_rad: site.latitude_rad + off.y / r_n,
            longitude_rad: site.longitude_rad + off.x / (r_e * site.latitude_rad.cos()),
            height_m: site.height_m + off.z,
        }
    }
}

/// What the inertial sensors sense at one instant, body components: the absolute
/// angular rate, and the specific force each accelerometer axis measures at its own
/// centre. The same values (and bits) as the fields of [`Truth`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Sensed {
    pub omega_ib_body_rad_s: Vector3<f64>,
    pub f_axis_mps2: Vector3<f64>,
}

impl Plan {
    /// The sensed values at `t_s`, only the triads asked for (the others zero): what
    /// [`Plan::truth`] gives in `omega_ib_body_rad_s` and `f_axis_mps2`, bit for bit,
    /// for less work (no derivatives, no lever-arm motion, no segment search).
    #[inline]
    pub fn sensed(&self, t_s: f64, gyro: bool, accel: bool) -> Sensed {
        self.sensed_of(&self.kinematics(t_s), gyro, accel)
    }

    /// [`Plan::sensed`] for the rotation kinematics `kin` already evaluated.
    #[inline]
    pub fn sensed_of(&self, kin: &Kinematics, gyro: bool, accel: bool) -> Sensed {
        let mut out = Sensed::default();
        if gyro {
            let (omega_eb_body, u_body) = self.body_rates(kin);
            out.omega_ib_body_rad_s = omega_eb_body + u_body;
        }
        if accel {
            let f_body = self.specific_force_body(kin, &self.table.lever_arm_body_m);
            out.f_axis_mps2 = self.f_axis(kin, f_body);
        }
        out
    }

    /// The time derivative of [`Plan::sensed_of`] at `kin`, analytically, where the
    /// accelerometers sit at the axes' intersection (no lever arm, one centre):
    /// `d omega_ib / dt = C^T d omega_eb / dt - omega_eb x u` and `df / dt = -omega_eb x f`
    /// (body axes; `f` is then gravity turning in the body). `None` with lever arms,
    /// whose specific force needs the motion's third derivative.
    #[inline]
    pub fn sensed_rate_of(
        &self,
        kin: &Kinematics,
        s: &Sensed,
        gyro: bool,
        accel: bool,
    ) -> Option<Sensed> {
        if accel
            && !(self.table.single_accel_centre()
                && self.table.lever_arm_body_m == Vector3::zeros())
        {
            return None;
        }
        let (omega_eb_body, u_body) = self.body_rates(kin);
        let mut out = Sensed::default();
        if gyro {
            out.omega_ib_body_rad_s = kin.nav_from_body.transpose() * kin.omega_eb_dot_enu_rad_s2
                - omega_eb_body.cross(&u_body);
        }
        if accel {
            out.f_axis_mps2 = -omega_eb_body.cross(&s.f_axis_mps2);
        }
        Some(out)
    }

    /// Body components of the rate relative to Earth and of the Earth rate.
    #[inline]
    fn body_rates(&self, kin: &Kinematics) -> (Vector3<f64>, Vector3<f64>) {
        let c_t = kin.nav_from_body.transpose();
        (
            c_t * kin.omega_eb_enu_rad_s,
            c_t * self.table.earth_rate_enu_rad_s,
        )
    }

    /// What each accelerometer axis measures, given the specific force at the common
    /// centre `f_body`.
    #[inline]
    fn f_axis(&self, kin: &Kinematics, f_body: Vector3<f64>) -> Vector3<f64> {
        if self.table.single_accel_centre() {
            f_body
        } else {
            Vector3::from_fn(|i, _| {
                self.specific_force_body(kin, &self.table.accel_centre_body_m(i))[i]
            })
        }
    }

    /// The direction of every gimbal axis in ENU for the gimbal states of `kin`, outer
    /// first (zero past the table's axes): the axis about which an error in that
    /// axis's angle turns the IMU.
    pub fn axis_directions_enu(&self, kin: &Kinematics) -> [Vector3<f64>; MAX_AXES] {
        let mut nav_from_gimbal = Matrix3::identity();
        let mut out = [Vector3::zeros(); MAX_AXES];
        for ((a, k), d) in self.table.axes.iter().zip(&kin.axis).zip(&mut out) {
            *d = nav_from_gimbal * a.direction_parent;
            nav_from_gimbal *= about_axis(&a.direction_parent, k.angle_rad);
        }
        out
    }

    /// Rotation kinematics at plan time `t_s` (any `t`, also before the start and after
    /// the end, where the table rests).
    pub fn kinematics(&self, t_s: f64) -> Kinematics {
        self.kinematics_on(self.piece_at(t_s), t_s)
    }

    /// Rotation kinematics at `t_s` within a known analytic `piece` (saves the search).
    #[inline]
    pub fn kinematics_on(&self, piece: Piece, t_s: f64) -> Kinematics {
        let axis = self.axis_states_on(piece, t_s);
        let table = &self.table;
        let mut nav_from_gimbal = Matrix3::identity();
        let mut omega = Vector3::zeros();
        let mut omega_dot = Vector3::zeros();
        for (j, (a, k)) in table.axes.iter().zip(axis.iter()).enumerate() {
            // Direction of this axis in ENU: the parent's rotation applied to its
            // direction in the parent frame (the axis' own rotation leaves it fixed).
            let d = nav_from_gimbal * a.direction_parent;
            // d/dt (d * rate) = d * accel + (omega_parent x d) * rate.
            omega_dot += d * k.accel_rad_s2 + omega.cross(&d) * k.rate_rad_s;
            omega += d * k.rate_rad_s;
            let r = about_axis(&a.direction_parent, k.angle_rad);
            nav_from_gimbal = if j == 0 { r } else { nav_from_gimbal * r };
        }
        let nav_from_body = if table.mount_is_identity {
            nav_from_gimbal
        } else {
            nav_from_gimbal * table.inner_from_body
        };
        Kinematics {
            t_s,
            axis,
            nav_from_body,
            omega_eb_enu_rad_s: omega,
            omega_eb_dot_enu_rad_s2: omega_dot,
        }
    }

    /// Absolute angular rate in body components: `D_px (omega_eb + u)` (rad/s).
    #[inline]
    pub fn omega_ib_body(&self, kin: &Kinematics) -> Vector3<f64> {
        kin.nav_from_body.transpose() * (kin.omega_eb_enu_rad_s + self.table.earth_rate_enu_rad_s)
    }

    /// Specific force at a point `r_body_m` fixed in the body, body components: the
    /// point's acceleration relative to Earth, plus Coriolis, minus normal gravity there
    /// (which includes the centrifugal term): `f = a_rel + 2 u x v_rel - g_vec`.
    #[inline]
    pub fn specific_force_body(&self, kin: &Kinematics, r_body_m: &Vector3<f64>) -> Vector3<f64> {
        let c = &kin.nav_from_body;
        if *r_body_m == Vector3::zeros() {
            return c.transpose() * self.table.minus_gravity_enu_mps2(&Vector3::zeros());
        }
        let r = c * r_body_m;
        let w = &kin.omega_eb_enu_rad_s;
        let v = w.cross(&r);
        let a = kin.omega_eb_dot_enu_rad_s2.cross(&r) + w.cross(&v);
        let u = &self.table.earth_rate_enu_rad_s;
        c.transpose() * (a + 2.0 * u.cross(&v) + self.table.minus_gravity_enu_mps2(&r))
    }

    /// Full truth at plan time `t_s`.
    pub fn truth(&self, t_s: f64) -> Truth {
        let kin = self.kinematics(t_s);
        let table = &self.table;
        let c_t = kin.nav_from_body.transpose();
        let (omega_eb_body, u_body) = self.body_rates(&kin);
        // d/dt (D_px omega_eb) = D_px d/dt(omega_eb) since omega x omega = 0; and
        // d/dt (D_px u) = -omega_eb_body x u_body (u is constant in ENU).
        let omega_ib_dot = c_t * kin.omega_eb_dot_enu_rad_s2 - omega_eb_body.cross(&u_body);
        let lever = table.lever_arm_body_m;
        let f_body = self.specific_force_body(&kin, &lever);
        let f_axis = self.f_axis(&kin, f_body);
        let centre = kin.nav_from_body * lever;
        Truth {
            segment: self.segment_index_at(t_s),
            omega_ib_body_rad_s: omega_eb_body + u_body,
            omega_ib_dot_body_rad_s2: omega_ib_dot,
            f_body_mps2: f_body,
            f_axis_mps2: f_axis,
            centre_enu_m: centre,
            centre_vel_enu_mps: kin.omega_eb_enu_rad_s.cross(&centre),
            kin,
        }
    }
}
