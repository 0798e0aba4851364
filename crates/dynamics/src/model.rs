//! The rigid-body model of eq. (9)–(13) in the pinned state order.
//!
//! ```text
//! χ̇₁ = χ₂
//! χ̇₂ = R(ξ) F_b / m + g e₃ + F_ext / m,   F_b = [0, 0, −u]ᵀ       (eq. 10, 11, 13)
//! ξ̇  = L_ib(ξ) ω_b                                                 (eq. 7, 8)
//! ω̇_b = J⁻¹ S(J ω_b) ω_b + J⁻¹ M_b                                 (eq. 9, 10)
//! ```
//!
//! `F_ext` is an extra inertial-frame force (drag, ground contact, disturbances) supplied by the
//! environment; the paper's model has none.

use nalgebra::Vector3;

use crate::kinematics::{check_pitch, euler_rate_matrix_from_trig};
use crate::state::{self, State};
use crate::trig::sin_cos;
use crate::{DynamicsError, Params};

/// The state derivative ζ̇ of eq. (13) for total thrust `u` [N] (along −z_b) and body moments
/// `moments` = M_b [N·m].
///
/// Errors: a non-finite input, or θ at the Euler singularity (never NaN).
#[inline]
pub fn deriv(
    params: &Params,
    x: &State,
    u: f64,
    moments: &Vector3<f64>,
) -> Result<State, DynamicsError> {
    deriv_with_force(params, x, u, moments, &Vector3::zeros())
}

/// As [`deriv`], with an additional external force `force_ned` [N] in the inertial frame.
#[inline]
pub fn deriv_with_force(
    params: &Params,
    x: &State,
    u: f64,
    moments: &Vector3<f64>,
    force_ned: &Vector3<f64>,
) -> Result<State, DynamicsError> {
    check_finite(x, u, moments, force_ned)?;
    check_pitch(x[state::THETA])?;
    Ok(deriv_unchecked(params, x, u, moments, force_ned))
}

/// Rejects NaN or infinite inputs.
#[inline]
pub(crate) fn check_finite(
    x: &State,
    u: f64,
    moments: &Vector3<f64>,
    force_ned: &Vector3<f64>,
) -> Result<(), DynamicsError> {
    // A sum of finite numbers is finite unless it overflows; that is cheaper than 19 tests.
    let sum = x.sum() + u + moments.sum() + force_ned.sum();
    if sum.is_finite() {
        Ok(())
    } else if !x.iter().all(|v| v.is_finite()) {
        Err(DynamicsError::NonFinite { what: "state" })
    } else if !u.is_finite() {
        Err(DynamicsError::NonFinite { what: "thrust u" })
    } else if !moments.iter().all(|v| v.is_finite()) {
        Err(DynamicsError::NonFinite { what: "moments M" })
    } else if !force_ned.iter().all(|v| v.is_finite()) {
        Err(DynamicsError::NonFinite {
            what: "external force",
        })
    } else {
        Err(DynamicsError::NonFinite {
            what: "state/input magnitude overflows",
        })
    }
}

/// eq. (13) without input checks; the caller guarantees finite inputs and |θ| < π/2.
#[inline]
pub(crate) fn deriv_unchecked(
    params: &Params,
    x: &State,
    u: f64,
    moments: &Vector3<f64>,
    force_ned: &Vector3<f64>,
) -> State {
    // The crate's own sin/cos (not libm): the batched plant evaluates the same operations per
    // SIMD lane, and trajectories do not depend on the platform's libm.
    let (sf, cf) = sin_cos(x[state::PHI]);
    let (st, ct) = sin_cos(x[state::THETA]);
    let (sp, cp) = sin_cos(x[state::PSI]);
    let inv_m = 1.0 / params.m;
    // Third column of R (eq. 6) times −u/m, i.e. the first bracket of eq. (13).
    let thrust_acc = -u * inv_m;
    let ax = (cp * st * cf + sf * sp) * thrust_acc + force_ned.x * inv_m;
    let ay = (-sf * cp + st * cf * sp) * thrust_acc + force_ned.y * inv_m;
    let az = ct * cf * thrust_acc + params.g + force_ned.z * inv_m;

    let w = state::body_rates(x);
    let xi_dot = euler_rate_matrix_from_trig(sf, cf, st, ct) * w;

    // J⁻¹ (S(Jω) ω + M) with diagonal J; S(Jω)ω = (Jω) × ω.
    let jw = Vector3::new(params.jx * w.x, params.jy * w.y, params.jz * w.z);
    let gyro = jw.cross(&w);
    let w_dot = Vector3::new(
        (gyro.x + moments.x) / params.jx,
        (gyro.y + moments.y) / params.jy,
        (gyro.z + moments.z) / params.jz,
    );

    State::from_column_slice(&[
        x[state::VX],
        x[state::VY],
        x[state::VZ],
        ax,
        ay,
        az,
        xi_dot.x,
        xi_dot.y,
        xi_dot.z,
        w_dot.x,
        w_dot.y,
        w_dot.z,
    ])
}

/// Angular momentum in the inertial frame, R(ξ) J ω_b [kg·m²/s] (conserved when M = 0).
pub fn angular_momentum_ned(params: &Params, x: &State) -> Vector3<f64> {
    let r = crate::kinematics::rotation_matrix(x[state::PHI], x[state::THETA], x[state::PSI]);
    let w = state::body_rates(x);
    r * Vector3::new(params.jx * w.x, params.jy * w.y, params.jz * w.z)
}

/// Rotational kinetic energy ½ ω_bᵀ J ω_b [J] (the ω part of V_a, eq. 16).
pub fn rotational_energy(params: &Params, x: &State) -> f64 {
    let w = state::body_rates(x);
    0.5 * (params.jx * w.x * w.x + params.jy * w.y * w.y + params.jz * w.z * w.z)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hover_is_an_equilibrium() {
        let p = Params::default();
        let mut x = State::zeros();
        x[state::Z] = -3.0;
        let d = deriv(&p, &x, p.m * p.g, &Vector3::zeros()).unwrap();
        assert!(d.norm() < 1e-15, "{d}");
    }

    #[test]
    fn nan_and_singular_inputs_are_errors() {
        let p = Params::default();
        let mut x = State::zeros();
        x[state::VY] = f64::NAN;
        assert_eq!(
            deriv(&p, &x, 1.0, &Vector3::zeros()),
            Err(DynamicsError::NonFinite { what: "state" })
        );
        let x = State::zeros();
        assert_eq!(
            deriv(&p, &x, f64::INFINITY, &Vector3::zeros()),
            Err(DynamicsError::NonFinite { what: "thrust u" })
        );
        assert_eq!(
            deriv(&p, &x, 1.0, &Vector3::new(0.0, f64::NAN, 0.0)),
            Err(DynamicsError::NonFinite { what: "moments M" })
        );
        let mut x = State::zeros();
        x[state::THETA] = std::f64::consts::FRAC_PI_2;
        assert!(matches!(
            deriv(&p, &x, 1.0, &Vector3::zeros()),
            Err(DynamicsError::EulerSingularity { .. })
        ));
    }

    #[test]
    fn tilted_thrust_accelerates_along_minus_body_z() {
        // Pitch up (θ > 0) with ψ = 0 tips the thrust vector backwards: ẍ = −(u/m) sin θ.
        let p = Params::default();
        let mut x = State::zeros();
        x[state::THETA] = 0.2;
        let u = 5.0;
        let d = deriv(&p, &x, u, &Vector3::zeros()).unwrap();
        assert!((d[state::VX] + u / p.m * 0.2f64.sin()).abs() < 1e-14);
        assert!((d[state::VZ] - (p.g - u / p.m * 0.2f64.cos())).abs() < 1e-14);
    }

    #[test]
    fn moment_gives_j_inverse_acceleration() {
        let p = Params::default();
        let x = State::zeros();
        let d = deriv(&p, &x, 0.0, &Vector3::new(1.0, 2.0, 3.0)).unwrap();
        assert!((d[state::P] - 1.0 / p.jx).abs() < 1e-12);
        assert!((d[state::Q] - 2.0 / p.jy).abs() < 1e-12);
        assert!((d[state::R] - 3.0 / p.jz).abs() < 1e-12);
    }
}
