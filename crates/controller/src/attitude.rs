//! The attitude law of Lemma 1 (eq. 15) and its Lyapunov function (eq. 16).
//!
//! ```text
//! M_b = −( L_ibᵀ(ξ) K (ξ − ξ_d) + B ω_b )          (eq. 15, setpoint generalized to ξ_d)
//! V_a = ½ [ (ξ − ξ_d)ᵀ K (ξ − ξ_d) + ω_bᵀ J ω_b ]   (eq. 16)
//! V̇_a = −ω_bᵀ B ω_b ≤ 0                            (eq. 17, for a constant ξ_d)
//! ```
//!
//! The yaw error ψ − ψ_d is wrapped to (−π, π] so that a setpoint across the ±π seam turns the
//! short way; for |ψ − ψ_d| < π this is exactly eq. (15).

use nalgebra::{Matrix3, Vector3};
use quadd_dynamics::kinematics::{euler_rate_matrix, wrap_angle};
use quadd_dynamics::state::{self, State};

use crate::ControllerError;

/// Lemma 1's torque law with symmetric positive-definite gains K [N·m/rad] and B [N·m·s/rad].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeLaw {
    k: Matrix3<f64>,
    b: Matrix3<f64>,
}

impl AttitudeLaw {
    /// Table 1's gains: K = 180 I₃, B = 240 I₃.
    pub fn paper() -> Self {
        Self {
            k: Matrix3::identity() * 180.0,
            b: Matrix3::identity() * 240.0,
        }
    }

    /// A law with gains `k` (K of eq. 15, N·m/rad) and `b` (B, N·m·s/rad).
    ///
    /// Errors unless both are finite, symmetric (to 1e-12 relative) and positive definite, the
    /// hypotheses of Lemma 1.
    pub fn new(k: Matrix3<f64>, b: Matrix3<f64>) -> Result<Self, ControllerError> {
        check_spd(&k, "attitude gain K")?;
        check_spd(&b, "attitude gain B")?;
        Ok(Self { k, b })
    }

    /// Diagonal gains K = diag(k), B = diag(b) (each entry finite and > 0).
    pub fn diagonal(k: [f64; 3], b: [f64; 3]) -> Result<Self, ControllerError> {
        Self::new(
            Matrix3::from_diagonal(&Vector3::from(k)),
            Matrix3::from_diagonal(&Vector3::from(b)),
        )
    }

    /// K of eq. (15) [N·m/rad].
    pub fn k(&self) -> &Matrix3<f64> {
        &self.k
    }

    /// B of eq. (15) [N·m·s/rad].
    pub fn b(&self) -> &Matrix3<f64> {
        &self.b
    }

    /// The attitude error ξ − ξ_d \[rad\] with the yaw component wrapped to (−π, π].
    #[inline]
    pub fn error(x: &State, xi_d: &Vector3<f64>) -> Vector3<f64> {
        let mut e = state::euler(x) - xi_d;
        e.z = wrap_angle(e.z);
        e
    }

    /// Body moments M_b [N·m] (FRD) of eq. (15) for the state `x` (pinned order) and the attitude
    /// setpoint `xi_d` = [φ_d, θ_d, ψ_d] \[rad\].
    ///
    /// Errors: a non-finite input, or θ at the Euler singularity where L_ib (eq. 8) is undefined.
    #[inline]
    pub fn update(&self, x: &State, xi_d: &Vector3<f64>) -> Result<Vector3<f64>, ControllerError> {
        let l = euler_rate_matrix(x[state::PHI], x[state::THETA])?;
        let m = -(l.transpose() * (self.k * Self::error(x, xi_d)) + self.b * state::body_rates(x));
        if m.iter().all(|v| v.is_finite()) {
            Ok(m)
        } else {
            Err(ControllerError::NonFinite {
                what: "attitude state or setpoint",
            })
        }
    }

    /// The Lyapunov function V_a of eq. (16) \[J\] for inertia `j` = [Jα, Jβ, Jγ] [kg·m²].
    pub fn lyapunov(&self, x: &State, xi_d: &Vector3<f64>, j: &Vector3<f64>) -> f64 {
        let e = Self::error(x, xi_d);
        let w = state::body_rates(x);
        0.5 * (e.dot(&(self.k * e)) + w.dot(&j.component_mul(&w)))
    }
}

/// Errors unless `m` is finite, symmetric and positive definite (Cholesky succeeds).
pub(crate) fn check_spd(m: &Matrix3<f64>, what: &'static str) -> Result<(), ControllerError> {
    if !m.iter().all(|v| v.is_finite()) {
        return Err(ControllerError::Invalid {
            what,
            why: "must be finite",
        });
    }
    let asym = (m - m.transpose()).abs().max();
    if asym > 1e-12 * m.abs().max().max(f64::MIN_POSITIVE) {
        return Err(ControllerError::Invalid {
            what,
            why: "must be symmetric (Lemma 1)",
        });
    }
    if m.cholesky().is_none() {
        return Err(ControllerError::Invalid {
            what,
            why: "must be positive definite (Lemma 1)",
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use quadd_dynamics::Params;

    #[test]
    fn zero_error_and_rate_give_zero_moment() {
        let law = AttitudeLaw::paper();
        let mut x = State::zeros();
        x[state::PSI] = 0.4;
        let m = law.update(&x, &Vector3::new(0.0, 0.0, 0.4)).unwrap();
        assert_eq!(m, Vector3::zeros());
    }

    #[test]
    fn small_errors_give_pd_moments() {
        // Near level L_ib ≈ I, so M ≈ −K e − B ω.
        let law = AttitudeLaw::paper();
        let mut x = State::zeros();
        x[state::PHI] = 1e-3;
        x[state::Q] = 2e-3;
        let m = law.update(&x, &Vector3::zeros()).unwrap();
        assert!((m.x + 180.0 * 1e-3).abs() < 1e-9, "{m}");
        assert!((m.y + 240.0 * 2e-3).abs() < 1e-9, "{m}");
    }

    #[test]
    fn yaw_error_takes_the_short_way_across_pi() {
        let law = AttitudeLaw::paper();
        let mut x = State::zeros();
        x[state::PSI] = 3.1;
        // ψ_d = −3.1: the short way is +0.083 rad forwards, so M_γ must be negative (reduce error
        // e = wrap(6.2) = −0.083 → M_γ = +K·0.083 > 0). Check the sign against the wrapped error.
        let m = law.update(&x, &Vector3::new(0.0, 0.0, -3.1)).unwrap();
        let e = wrap_angle(3.1 + 3.1);
        assert!(e < 0.0);
        assert!((m.z + 180.0 * e).abs() < 1e-9, "{m}");
    }

    #[test]
    fn singular_pitch_and_nan_are_errors_not_nan() {
        let law = AttitudeLaw::paper();
        let mut x = State::zeros();
        x[state::THETA] = std::f64::consts::FRAC_PI_2;
        assert!(law.update(&x, &Vector3::zeros()).is_err());
        let mut x = State::zeros();
        x[state::P] = f64::NAN;
        assert!(law.update(&x, &Vector3::zeros()).is_err());
        let x = State::zeros();
        assert!(
            law.update(&x, &Vector3::new(0.0, f64::INFINITY, 0.0))
                .is_err()
        );
    }

    #[test]
    fn gains_must_be_spd() {
        assert!(AttitudeLaw::diagonal([1.0, 1.0, 0.0], [1.0; 3]).is_err());
        assert!(AttitudeLaw::diagonal([1.0; 3], [1.0, -1.0, 1.0]).is_err());
        let mut k = Matrix3::identity();
        k[(0, 1)] = 0.5;
        assert!(AttitudeLaw::new(k, Matrix3::identity()).is_err());
        assert!(AttitudeLaw::diagonal([1.0; 3], [f64::NAN, 1.0, 1.0]).is_err());
        assert!(AttitudeLaw::diagonal([2.0, 3.0, 4.0], [1.0; 3]).is_ok());
    }

    #[test]
    fn lyapunov_derivative_is_minus_omega_b_omega() {
        // eq. (17): along the closed loop of eq. (14)+(15), V̇_a = −ωᵀBω, checked with the model.
        let p = Params::default();
        let law = AttitudeLaw::paper();
        let mut x = State::zeros();
        x[state::PHI] = 0.3;
        x[state::THETA] = -0.4;
        x[state::PSI] = 0.2;
        x[state::P] = 0.5;
        x[state::Q] = -0.2;
        x[state::R] = 0.1;
        let m = law.update(&x, &Vector3::zeros()).unwrap();
        let dx = quadd_dynamics::model::deriv(&p, &x, p.m * p.g, &m).unwrap();
        let h = 1e-7;
        let vp = law.lyapunov(&(x + dx * h), &Vector3::zeros(), &p.inertia());
        let vm = law.lyapunov(&(x - dx * h), &Vector3::zeros(), &p.inertia());
        let vdot = (vp - vm) / (2.0 * h);
        let w = state::body_rates(&x);
        let expected = -w.dot(&(law.b() * w));
        assert!(
            (vdot - expected).abs() < 1e-5 * expected.abs(),
            "{vdot} vs {expected}"
        );
    }
}
