//! Rotation helpers on nalgebra matrices.

use nalgebra::{Matrix3, Vector3};

/// Skew-symmetric matrix `[v x]`, so that `skew(a) * b == a.cross(&b)`.
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Right-handed rotation by `angle_rad` about the unit vector `axis` (Rodrigues), as the
/// matrix taking components in the rotated frame to the fixed frame.
pub fn about_axis(axis: &Vector3<f64>, angle_rad: f64) -> Matrix3<f64> {
    let (s, c) = angle_rad.sin_cos();
    about_axis_sin_cos(axis, s, c)
}

/// [`about_axis`] from a precomputed sine and cosine of the angle.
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

/// Small rotation vector `phi` with `a ≈ (I + [phi x]) b`, i.e. the rotation taking `b`
/// to `a` (both `nav_from_body`), exact for any angle below pi: the rotation vector of
/// `a * b^T`.
pub fn rotation_vector_between(a: &Matrix3<f64>, b: &Matrix3<f64>) -> Vector3<f64> {
    let r = nalgebra::Rotation3::from_matrix_unchecked(a * b.transpose());
    r.scaled_axis()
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
            v in prop::array::uniform3(-1.0f64..1.0), angle in -3.0f64..3.0
        ) {
            if let Some(axis) = unit(v) {
                let r = about_axis(&axis, angle);
                let phi = rotation_vector_between(&r, &Matrix3::identity());
                prop_assert!((phi - axis * angle).norm() < 1e-12);
            }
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
