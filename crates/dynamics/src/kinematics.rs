//! Attitude kinematics: R(ξ) of eq. (6), L_ib(ξ) of eq. (8) and the skew operator S(·).

use nalgebra::{Matrix3, Vector3};

use crate::DynamicsError;

/// How close to ±π/2 the pitch angle θ may come before L_ib (eq. 8) is refused [rad].
///
/// At this margin sec θ ≈ 1e4, so the Euler rates are still finite and well-conditioned enough
/// for an integrator; beyond it the representation is meaningless.
pub const SINGULARITY_MARGIN: f64 = 1e-4;

/// The rotation matrix R_i^b(ξ) from body (FRD) to inertial (NED) coordinates, eq. (6):
/// `v_i = R v_b`, with the ZYX (ψ, then θ, then φ) Euler sequence of Etkin.
#[inline]
pub fn rotation_matrix(phi: f64, theta: f64, psi: f64) -> Matrix3<f64> {
    let (sf, cf) = phi.sin_cos();
    let (st, ct) = theta.sin_cos();
    let (sp, cp) = psi.sin_cos();
    Matrix3::new(
        ct * cp,
        cp * st * sf - cf * sp,
        cp * st * cf + sf * sp,
        ct * sp,
        cf * cp + st * sf * sp,
        -sf * cp + st * cf * sp,
        -st,
        ct * sf,
        ct * cf,
    )
}

/// Returns an error when θ is within [`SINGULARITY_MARGIN`] of ±π/2 (or not finite).
#[inline]
pub fn check_pitch(theta: f64) -> Result<(), DynamicsError> {
    if theta.is_finite() && theta.abs() < std::f64::consts::FRAC_PI_2 - SINGULARITY_MARGIN {
        Ok(())
    } else {
        Err(DynamicsError::EulerSingularity { theta })
    }
}

/// The Euler-rate matrix L_ib(ξ) of eq. (8): ξ̇ = L_ib(ξ) ω_b (eq. 7). Independent of ψ.
///
/// Defined for θ ∈ (−π/2, π/2) only; within [`SINGULARITY_MARGIN`] of the singularity this returns
/// [`DynamicsError::EulerSingularity`] instead of an ill-defined matrix.
#[inline]
pub fn euler_rate_matrix(phi: f64, theta: f64) -> Result<Matrix3<f64>, DynamicsError> {
    check_pitch(theta)?;
    let (sf, cf) = phi.sin_cos();
    let (st, ct) = theta.sin_cos();
    Ok(euler_rate_matrix_from_trig(sf, cf, st, ct))
}

/// L_ib (eq. 8) from precomputed sines and cosines of φ and θ (caller guarantees cos θ ≠ 0).
#[inline]
pub(crate) fn euler_rate_matrix_from_trig(sf: f64, cf: f64, st: f64, ct: f64) -> Matrix3<f64> {
    let sec = 1.0 / ct;
    let tan = st * sec;
    Matrix3::new(
        1.0,
        sf * tan,
        cf * tan,
        0.0,
        cf,
        -sf,
        0.0,
        sf * sec,
        cf * sec,
    )
}

/// The skew-symmetric matrix S(c) with S(c) d = c × d (paper §2).
#[inline]
pub fn skew(c: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -c.z, c.y, c.z, 0.0, -c.x, -c.y, c.x, 0.0)
}

/// Euler angles [φ, θ, ψ] of a rotation matrix built as in eq. (6).
///
/// Returns [`DynamicsError::EulerSingularity`] at gimbal lock (|R₃₁| ≈ 1).
pub fn euler_from_rotation(r: &Matrix3<f64>) -> Result<Vector3<f64>, DynamicsError> {
    let theta = (-r[(2, 0)]).clamp(-1.0, 1.0).asin();
    check_pitch(theta)?;
    let phi = r[(2, 1)].atan2(r[(2, 2)]);
    let psi = r[(1, 0)].atan2(r[(0, 0)]);
    Ok(Vector3::new(phi, theta, psi))
}

/// Wraps an angle to (−π, π] [rad].
#[inline]
pub fn wrap_angle(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut w = a.rem_euclid(two_pi);
    if w > std::f64::consts::PI {
        w -= two_pi;
    }
    w
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn rotation_is_orthonormal_with_det_one(
            phi in -3.2f64..3.2, theta in -1.5f64..1.5, psi in -3.2f64..3.2
        ) {
            let r = rotation_matrix(phi, theta, psi);
            let err = (r.transpose() * r - Matrix3::identity()).abs().max();
            prop_assert!(err < 1e-14, "RᵀR − I = {err}");
            prop_assert!((r.determinant() - 1.0).abs() < 1e-14);
        }

        /// ξ̇ = L(ξ)ω must be the Euler-angle rate that makes Ṙ = R S(ω): check by differentiating
        /// R(ξ(t)) numerically along ξ(t) = ξ + t L ω.
        #[test]
        fn euler_rates_agree_with_rotation_derivative(
            phi in -3.0f64..3.0, theta in -1.4f64..1.4, psi in -3.0f64..3.0,
            p in -2.0f64..2.0, q in -2.0f64..2.0, r in -2.0f64..2.0
        ) {
            let w = Vector3::new(p, q, r);
            let l = euler_rate_matrix(phi, theta).unwrap();
            let xi_dot = l * w;
            let h = 1e-6;
            let rp = rotation_matrix(phi + h * xi_dot.x, theta + h * xi_dot.y, psi + h * xi_dot.z);
            let rm = rotation_matrix(phi - h * xi_dot.x, theta - h * xi_dot.y, psi - h * xi_dot.z);
            let r_dot = (rp - rm) / (2.0 * h);
            let expected = rotation_matrix(phi, theta, psi) * skew(&w);
            let err = (r_dot - expected).abs().max();
            prop_assert!(err < 1e-7, "Ṙ − R S(ω) = {err}");
        }

        #[test]
        fn euler_round_trip(phi in -3.1f64..3.1, theta in -1.5f64..1.5, psi in -3.1f64..3.1) {
            let e = euler_from_rotation(&rotation_matrix(phi, theta, psi)).unwrap();
            prop_assert!((e - Vector3::new(phi, theta, psi)).abs().max() < 1e-9);
        }
    }

    #[test]
    fn l_determinant_is_sec_theta() {
        let (phi, theta) = (0.3, -0.7);
        let l = euler_rate_matrix(phi, theta).unwrap();
        assert!((l.determinant() - 1.0 / theta.cos()).abs() < 1e-12);
    }

    #[test]
    fn singular_pitch_is_an_error_not_nan() {
        let theta = std::f64::consts::FRAC_PI_2;
        assert_eq!(
            euler_rate_matrix(0.0, theta),
            Err(DynamicsError::EulerSingularity { theta })
        );
        assert!(euler_rate_matrix(0.0, -theta + 0.5 * SINGULARITY_MARGIN).is_err());
        assert!(euler_rate_matrix(0.0, f64::NAN).is_err());
        assert!(euler_rate_matrix(0.0, theta - 2.0 * SINGULARITY_MARGIN).is_ok());
    }

    #[test]
    fn skew_is_cross_product() {
        let c = Vector3::new(1.0, -2.0, 0.5);
        let d = Vector3::new(0.3, 0.7, -1.1);
        assert!((skew(&c) * d - c.cross(&d)).norm() < 1e-15);
    }

    #[test]
    fn wrap_angle_range() {
        assert!((wrap_angle(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
        assert!((wrap_angle(-0.1) + 0.1).abs() < 1e-15);
        assert!((wrap_angle(7.0) - (7.0 - std::f64::consts::TAU)).abs() < 1e-12);
    }
}
