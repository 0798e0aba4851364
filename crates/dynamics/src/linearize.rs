//! Linearization about hover, eq. (23)–(26), and the controllability test of eq. (27).
//!
//! With u = m g − m u₁ and input μ = [u₁, Mα, Mβ, Mγ]ᵀ, eq. (23) linearized about ζ = 0, μ = 0 is
//!
//! ```text
//! χ̇₁ = χ₂
//! χ̇₂ = [0 −g 0; g 0 0; 0 0 0] ξ + e₃ u₁
//! ξ̇  = ω_b
//! ω̇_b = J⁻¹ M_b          (the paper's eq. 26 prints ω̇_b = M_b: the J⁻¹ is missing there)
//! ```

use nalgebra::{SMatrix, Vector3, Vector4};

use crate::model::deriv;
use crate::state::{self, State};
use crate::{DynamicsError, Params};

/// State matrix A (12×12) of the linearization.
pub type StateMatrix = SMatrix<f64, 12, 12>;
/// Input matrix B (12×4) of the linearization, input μ = [u₁, Mα, Mβ, Mγ].
pub type InputMatrix = SMatrix<f64, 12, 4>;

/// Total thrust u [N] for mode-2 input u₁ [m/s²]: u = m g − m u₁ (§4).
#[inline]
pub fn thrust_from_u1(params: &Params, u1: f64) -> f64 {
    params.m * (params.g - u1)
}

/// Mode-2 input u₁ [m/s²] for total thrust u [N]: u₁ = g − u/m.
#[inline]
pub fn u1_from_thrust(params: &Params, u: f64) -> f64 {
    params.g - u / params.m
}

/// The analytic A, B of eq. (24)–(26) about hover (ζ = 0, μ = 0), with ω̇ = J⁻¹M.
pub fn hover_linearization(params: &Params) -> (StateMatrix, InputMatrix) {
    let mut a = StateMatrix::zeros();
    let mut b = InputMatrix::zeros();
    for i in 0..3 {
        a[(state::X + i, state::VX + i)] = 1.0;
        a[(state::PHI + i, state::P + i)] = 1.0;
    }
    a[(state::VX, state::THETA)] = -params.g;
    a[(state::VY, state::PHI)] = params.g;
    b[(state::VZ, 0)] = 1.0;
    b[(state::P, 1)] = 1.0 / params.jx;
    b[(state::Q, 2)] = 1.0 / params.jy;
    b[(state::R, 3)] = 1.0 / params.jz;
    (a, b)
}

/// f(ζ, μ) of eq. (23): the model of eq. (13) driven by the mode-2 input μ.
pub fn mode2_deriv(params: &Params, x: &State, mu: &Vector4<f64>) -> Result<State, DynamicsError> {
    deriv(
        params,
        x,
        thrust_from_u1(params, mu[0]),
        &Vector3::new(mu[1], mu[2], mu[3]),
    )
}

/// A, B of eq. (25) by central differences of [`mode2_deriv`] at (ζ₀, μ₀) with step `h`.
pub fn numerical_linearization(
    params: &Params,
    x0: &State,
    mu0: &Vector4<f64>,
    h: f64,
) -> Result<(StateMatrix, InputMatrix), DynamicsError> {
    if !(h.is_finite() && h > 0.0) {
        return Err(DynamicsError::InvalidStep {
            what: "finite-difference step must be > 0",
        });
    }
    let mut a = StateMatrix::zeros();
    let mut b = InputMatrix::zeros();
    for j in 0..12 {
        let mut e = State::zeros();
        e[j] = h;
        let col = (mode2_deriv(params, &(x0 + e), mu0)? - mode2_deriv(params, &(x0 - e), mu0)?)
            / (2.0 * h);
        a.set_column(j, &col);
    }
    for j in 0..4 {
        let mut e = Vector4::zeros();
        e[j] = h;
        let col = (mode2_deriv(params, x0, &(mu0 + e))? - mode2_deriv(params, x0, &(mu0 - e))?)
            / (2.0 * h);
        b.set_column(j, &col);
    }
    Ok((a, b))
}

/// The controllability matrix [B, AB, A²B, …, A¹¹B] (12×48) of eq. (27).
pub fn controllability_matrix(a: &StateMatrix, b: &InputMatrix) -> SMatrix<f64, 12, 48> {
    let mut c = SMatrix::<f64, 12, 48>::zeros();
    let mut blk = *b;
    for k in 0..12 {
        c.fixed_view_mut::<12, 4>(0, 4 * k).copy_from(&blk);
        blk = a * blk;
    }
    c
}

/// Numerical rank of the controllability matrix: singular values above `rel_tol · σ_max`.
/// Eq. (27) says the hover linearization has rank 12 (controllable).
pub fn controllability_rank(a: &StateMatrix, b: &InputMatrix, rel_tol: f64) -> usize {
    let c = controllability_matrix(a, b);
    let sv = c.singular_values();
    let smax = sv.max();
    sv.iter().filter(|&&s| s > rel_tol * smax).count()
}

/// The linear model's derivative A ζ + B μ (eq. 24).
pub fn linear_deriv(a: &StateMatrix, b: &InputMatrix, x: &State, mu: &Vector4<f64>) -> State {
    a * x + b * mu
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn analytic_matches_numerical_jacobian() {
        let p = Params::default();
        let (a, b) = hover_linearization(&p);
        let (an, bn) =
            numerical_linearization(&p, &State::zeros(), &Vector4::zeros(), 1e-5).unwrap();
        assert!(
            (a - an).abs().max() < 1e-6,
            "A error {}",
            (a - an).abs().max()
        );
        assert!(
            (b - bn).abs().max() < 1e-6,
            "B error {}",
            (b - bn).abs().max()
        );
        // The J⁻¹ the paper's eq. (26) omits is really there.
        assert!((b[(state::P, 1)] - 1.0 / p.jx).abs() < 1e-9);
    }

    #[test]
    fn hover_linearization_is_controllable() {
        let p = Params::default();
        let (a, b) = hover_linearization(&p);
        assert_eq!(controllability_rank(&a, &b, 1e-12), 12);
        // Dropping the yaw moment input makes ψ, r uncontrollable: rank falls to 10.
        let mut b3 = b;
        b3.set_column(3, &State::zeros());
        assert_eq!(controllability_rank(&a, &b3, 1e-12), 10);
    }

    #[test]
    fn controllability_blocks_of_eq_27() {
        // B, AB, A²B, A³B carry the blocks [0 0 0 I]ᵀ, [0 0 I 0]ᵀ (scaled by J⁻¹), g-scaled and
        // g²-scaled position blocks: check the x ← M_β path gets −g/J_β at A³B.
        let p = Params::default();
        let (a, b) = hover_linearization(&p);
        let a3b = a * a * a * b;
        assert!((a3b[(state::X, 2)] + p.g / p.jy).abs() < 1e-9);
        assert!((a3b[(state::Y, 1)] - p.g / p.jx).abs() < 1e-9);
    }

    #[test]
    fn thrust_u1_round_trip() {
        let p = Params::default();
        assert!((thrust_from_u1(&p, 0.0) - p.m * p.g).abs() < 1e-15);
        assert!((u1_from_thrust(&p, thrust_from_u1(&p, 1.3)) - 1.3).abs() < 1e-12);
    }
}
