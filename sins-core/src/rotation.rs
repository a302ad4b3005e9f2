//! Rotation helpers on nalgebra matrices.

use nalgebra::{Matrix3, Vector3};

/// Skew-symmetric matrix `[v x]`, so that `skew(a) * b == a.cross(&b)`.
#[inline]
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Right-handed rotation by `angle_rad` about the unit vector `axis` (Rodrigues), as the
/// matrix taking components in the rotated frame to the fixed frame.
#[inline]
pub fn about_axis(axis: &Vector3<f64>, angle_rad: f64) -> Matrix3<f64> {
    let (s, c) = angle_rad.sin_cos();
    about_axis_sin_cos(axis, s, c)
}

/// [`about_axis`] from a precomputed sine and cosine of the angle.
#[inline]
pub fn about_axis_sin_cos(axis: &Vector3<f64>, s: f64, c: f64) -> Matrix3<f64> {
    let (x, y, z) = (axis.x, axis.y, axis.z);
    let v = 1.0 - c;
    Matrix3::new(
        c + x * x * v,
        x * y * v - z * s,
        x * z * v + y * s,
        y * x * v + z * s,
        c + y * y * v,
        y * z * v - x * s,
        z * x * v - y * s,
        z * y * v + x * s,
        c + z * z * v,
    )
}

/// Largest deviation of `m^T m` from the identity (0 for an exact rotation).
pub fn orthonormality_error(m: &Matrix3<f64>) -> f64 {
    (m.transpose() * m - Matrix3::identity()).abs().max()
}

/// Rotation from intrinsic z-y-x Euler angles (yaw about z, then pitch about the new y,
/// then roll about the newest x), as `parent_from_child`.
pub fn from_euler_zyx(yaw_rad: f64, pitch_rad: f64, roll_rad: f64) -> Matrix3<f64> {
    about_axis(&Vector3::z(), yaw_rad)
        * about_axis(&Vector3::y(), pitch_rad)
        * about_axis(&Vector3::x(), roll_rad)
}

/// Rotation vector `phi` of the rotation taking `b` to `a` (both `nav_from_body`), so
/// that `a = exp([phi x]) b`, i.e. `a ≈ (I + [phi x]) b` for small errors. Accurate to
/// rounding at every angle up to pi: from the skew part (`sin(angle) * axis`) and the
/// trace (`cos(angle)`) with `atan2`, and from the symmetric part near pi.
pub fn rotation_vector_between(a: &Matrix3<f64>, b: &Matrix3<f64>) -> Vector3<f64> {
    rotation_vector(&(a * b.transpose()))
}

/// Rotation vector (axis × angle, angle in [0, pi]) of a rotation matrix.
pub fn rotation_vector(r: &Matrix3<f64>) -> Vector3<f64> {
    let v = 0.5
        * Vector3::new(
            r[(2, 1)] - r[(1, 2)],
            r[(0, 2)] - r[(2, 0)],
            r[(1, 0)] - r[(0, 1)],
        );
    let cos = 0.5 * (r.trace() - 1.0);
    let sin = v.norm();
    let angle = sin.atan2(cos);
    if cos > -0.5 {
        // angle < 120 deg: v = sin(angle) axis; angle/sin -> 1 + angle^2/6 as sin -> 0.
        let k = if sin < 1e-8 {
            1.0 + sin * sin / 6.0
        } else {
            angle / sin
        };
        return v * k;
    }
    // Near pi the skew part vanishes: take the axis from the symmetric part,
    // (R + R^T)/2 - cos I = (1 - cos) axis axis^T, its largest column, and its sign
    // from v.
    let s = 0.5 * (r + r.transpose()) - Matrix3::identity() * cos;
    let (mut best, mut col) = (0, s[(0, 0)]);
    for i in 1..3 {
        if s[(i, i)] > col {
            best = i;
            col = s[(i, i)];
        }
    }
    let mut axis = s.column(best).into_owned().normalize();
    if axis.dot(&v) < 0.0 {
        axis = -axis;
    }
    axis * angle
}

/// The rotation vector of `exp([a x]) exp([b x])` (a turn by `b`, then by `a`, in the
/// frame both are given in), composed through unit quaternions: the same rotation as
/// [`rotation_vector`] of the product of the two matrices, to rounding, for less work
/// (no matrices). Total angle up to pi.
pub fn compose_rotation_vectors(a: &Vector3<f64>, b: &Vector3<f64>) -> Vector3<f64> {
    // exp of a rotation vector as a unit quaternion (scalar, vector part); below 1e-8
    // rad the series' next terms are under 1e-33 relative.
    let half_turn = |v: &Vector3<f64>| {
        let n = v.norm();
        if n < 1e-8 {
            (1.0 - n * n / 8.0, v * (0.5 - n * n / 48.0))
        } else {
            let (s, c) = (0.5 * n).sin_cos();
            (c, v * (s / n))
        }
    };
    let (aw, av) = half_turn(a);
    let (bw, bv) = half_turn(b);
    let mut w = aw * bw - av.dot(&bv);
    let mut v = bv * aw + av * bw + av.cross(&bv);
    if w < 0.0 {
        // The same rotation with the angle within pi.
        (w, v) = (-w, -v);
    }
    let s = v.norm();
    // angle = 2 atan2(s, w); below 1e-8 atan2(s, w) / s = (1 - s^2 / 3w^2 + ...) / w.
    let k = if s < 1e-8 {
        2.0 / w
    } else {
        2.0 * s.atan2(w) / s
    };
    v * k
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn unit(v: [f64; 3]) -> Option<Vector3<f64>> {
        let v = Vector3::from(v);
        (v.norm() > 1e-3).then(|| v.normalize())
    }

    proptest! {
        #[test]
        fn about_axis_is_orthonormal_and_proper(
            v in prop::array::uniform3(-1.0f64..1.0), angle in -20.0f64..20.0
        ) {
            if let Some(axis) = unit(v) {
                let r = about_axis(&axis, angle);
                // Rodrigues' formula with exact sin/cos is orthonormal to rounding:
                // a few ulps of 1 per entry.
                prop_assert!(orthonormality_error(&r) < 1e-14);
                prop_assert!((r.determinant() - 1.0).abs() < 1e-14);
                // The axis is fixed by the rotation.
                prop_assert!((r * axis - axis).norm() < 1e-14);
            }
        }

        #[test]
        fn rotation_vector_round_trip(
            v in prop::array::uniform3(-1.0f64..1.0),
            angle in prop_oneof![-3.1f64..3.1, -1e-6f64..1e-6]
        ) {
            if let Some(axis) = unit(v) {
                let r = about_axis(&axis, angle);
                let phi = rotation_vector_between(&r, &Matrix3::identity());
                // Rounding of the matrix entries (~1e-16) maps to ~1e-15 in the angle,
                // at every angle including tiny ones (atan2 of the skew part, not acos).
                prop_assert!((phi - axis * angle).norm() < 1e-14 * (1.0 + angle.abs()),
                    "{phi} vs {}", axis * angle);
            }
        }
    }

    proptest! {
        /// [`compose_rotation_vectors`] is the rotation vector of the matrix product
        /// (docs/physics.md#model-fit composes the attitude error so): within rounding, a few
        /// ulps of the angle, at small angles (attitude errors) and up to near pi.
        #[test]
        fn composing_through_quaternions_is_the_matrix_product(
            a in prop::array::uniform3(prop_oneof![-1.0f64..1.0, -1e-5f64..1e-5, -1e-10f64..1e-10]),
            b in prop::array::uniform3(prop_oneof![-1.0f64..1.0, -1e-3f64..1e-3, -1e-10f64..1e-10]),
        ) {
            let (a, b) = (Vector3::from(a), Vector3::from(b));
            let quat = compose_rotation_vectors(&a, &b);
            let mat = rotation_vector(&(about_axis_vec(&a) * about_axis_vec(&b)));
            let angle = mat.norm();
            prop_assume!(angle < 3.0);
            // Each path rounds to ~1e-16 per operation on unit-size quantities: 1e-15
            // absolute covers both at every size, and relative 1e-14 the larger angles.
            prop_assert!((quat - mat).norm() <= 1e-15 + 1e-14 * angle,
                "{quat} vs {mat}");
        }
    }

    fn about_axis_vec(v: &Vector3<f64>) -> Matrix3<f64> {
        let n = v.norm();
        if n == 0.0 {
            Matrix3::identity()
        } else {
            about_axis(&(v / n), n)
        }
    }

    #[test]
    fn skew_is_cross_product() {
        let a = Vector3::new(1.0, -2.0, 0.5);
        let b = Vector3::new(0.3, 0.7, -1.1);
        assert!((skew(&a) * b - a.cross(&b)).norm() < 1e-15);
    }

    #[test]
    fn right_handed_about_z() {
        // A quarter turn about Up takes East to North.
        let r = about_axis(&Vector3::z(), std::f64::consts::FRAC_PI_2);
        assert!((r * Vector3::x() - Vector3::y()).norm() < 1e-15);
    }
}
