//! Linear-quadratic regulators for mode 2 (paper §4, eq. 24–26): the continuous-time algebraic
//! Riccati equation (CARE) and the discrete-time one (DARE). Design-time code: it allocates.
//!
//! # CARE
//!
//! ```text
//! Aᵀ P + P A − P B R⁻¹ Bᵀ P + Q = 0,      K = R⁻¹ Bᵀ P,      u = −K x
//! ```
//!
//! Solved by the matrix sign function of the Hamiltonian H = [[A, −B R⁻¹ Bᵀ], [−Q, −Aᵀ]]
//! (Newton iteration Z ← ½ (Z/c + c Z⁻¹) with determinant scaling c = |det Z|^{1/2n}; Roberts
//! 1971, Byers 1987). With W = sign(H), the stable invariant subspace gives P from the
//! overdetermined system [W₁₂; W₂₂ + I] P = −[W₁₁ + I; W₂₁] (least squares by SVD). The result is
//! then polished with Newton–Kleinman steps (Kleinman 1968: solve (A − BK)ᵀ P + P (A − BK) + Q +
//! Kᵀ R K = 0, K = R⁻¹ Bᵀ P), which converge quadratically from the stabilizing sign-function
//! solution. The solver checks ‖residual‖_F ≤ `tolerance` · max(1, ‖P‖_F) and that A − BK is
//! Hurwitz, and returns an error otherwise — it never hands back an unverified gain.
//!
//! # DARE
//!
//! ```text
//! Aᵀ P A − P − Aᵀ P B (R + Bᵀ P B)⁻¹ Bᵀ P A + Q = 0,      K = (R + Bᵀ P B)⁻¹ Bᵀ P A
//! ```
//!
//! Solved by the structure-preserving doubling algorithm (SDA; Chu, Fan, Lin 2005), quadratically
//! convergent, polished with Hewer steps (discrete Newton–Kleinman with a Stein equation), and
//! checked the same way (residual, and spectral radius of A − BK below 1).

use nalgebra::{Complex, DMatrix, SMatrix};

use crate::ControllerError;
use crate::linalg::{self, dim, finite, same_dim, square_dim};

/// Default accepted relative Riccati residual ‖res‖_F / max(1, ‖P‖_F).
pub const DEFAULT_TOLERANCE: f64 = 1e-9;

/// A verified Riccati solution and its gain.
#[derive(Debug, Clone, PartialEq)]
pub struct LqrSolution {
    /// Feedback gain K (m × n): u = −K x.
    pub k: DMatrix<f64>,
    /// The stabilizing symmetric solution P (n × n).
    pub p: DMatrix<f64>,
    /// ‖residual‖_F / max(1, ‖P‖_F) of the Riccati equation at P.
    pub residual: f64,
    /// Eigenvalues of A − B K (continuous: all Re < 0; discrete: all |λ| < 1).
    pub closed_loop_eigenvalues: Vec<Complex<f64>>,
}

/// Continuous-time LQR: minimizes ∫ xᵀQx + uᵀRu dt for ẋ = Ax + Bu. Q symmetric positive
/// semidefinite, R symmetric positive definite, (A, B) stabilizable and (Q, A) detectable.
pub fn care(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<LqrSolution, ControllerError> {
    care_with_tolerance(a, b, q, r, DEFAULT_TOLERANCE)
}

/// [`care`] with an explicit residual tolerance.
pub fn care_with_tolerance(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    tolerance: f64,
) -> Result<LqrSolution, ControllerError> {
    let (n, _m) = check_problem(a, b, q, r)?;
    let r_inv = r
        .clone()
        .cholesky()
        .ok_or(ControllerError::Invalid {
            what: "LQR weight R",
            why: "must be symmetric positive definite",
        })?
        .inverse();
    let g = b * &r_inv * b.transpose();
    // Hamiltonian.
    let mut h = DMatrix::<f64>::zeros(2 * n, 2 * n);
    h.view_mut((0, 0), (n, n)).copy_from(a);
    h.view_mut((0, n), (n, n)).copy_from(&(-&g));
    h.view_mut((n, 0), (n, n)).copy_from(&(-q));
    h.view_mut((n, n), (n, n)).copy_from(&(-a.transpose()));
    let w = matrix_sign(h)?;
    let eye = DMatrix::<f64>::identity(n, n);
    let mut lhs = DMatrix::<f64>::zeros(2 * n, n);
    lhs.view_mut((0, 0), (n, n))
        .copy_from(&w.view((0, n), (n, n)));
    lhs.view_mut((n, 0), (n, n))
        .copy_from(&(w.view((n, n), (n, n)) + &eye));
    let mut rhs = DMatrix::<f64>::zeros(2 * n, n);
    rhs.view_mut((0, 0), (n, n))
        .copy_from(&(-(w.view((0, 0), (n, n)) + &eye)));
    rhs.view_mut((n, 0), (n, n))
        .copy_from(&(-w.view((n, 0), (n, n))));
    let p = lhs
        .svd(true, true)
        .solve(&rhs, 1e-14)
        .map_err(|_| ControllerError::Singular {
            what: "CARE invariant subspace",
        })?;
    let mut p = sym(&p);
    finite(&p, "CARE solution")?;

    // Newton–Kleinman polish.
    let rinv_bt = &r_inv * b.transpose();
    for _ in 0..8 {
        let k = &rinv_bt * &p;
        let ac = a - b * &k;
        if linalg::spectral_abscissa(&ac)? >= 0.0 {
            break;
        }
        let c = q + k.transpose() * r * &k;
        let next = linalg::lyapunov(&ac, &c)?;
        let change = (&next - &p).norm() / next.norm().max(1.0);
        p = next;
        if change < 1e-15 {
            break;
        }
    }
    let res = care_residual(a, b, q, &r_inv, &p);
    let residual = res / p.norm().max(1.0);
    if residual.is_nan() || residual > tolerance {
        return Err(ControllerError::Residual {
            what: "CARE",
            residual,
            tolerance,
        });
    }
    let k = &rinv_bt * &p;
    let ev = linalg::eigenvalues(&(a - b * &k))?;
    let abscissa = ev.iter().map(|l| l.re).fold(f64::NEG_INFINITY, f64::max);
    if abscissa >= 0.0 {
        return Err(ControllerError::Unstable {
            what: "CARE",
            value: abscissa,
        });
    }
    Ok(LqrSolution {
        k,
        p,
        residual,
        closed_loop_eigenvalues: ev,
    })
}

/// ‖Aᵀ P + P A − P B R⁻¹ Bᵀ P + Q‖_F.
pub fn care_residual(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r_inv: &DMatrix<f64>,
    p: &DMatrix<f64>,
) -> f64 {
    let pb = p * b;
    (a.transpose() * p + p * a - &pb * r_inv * pb.transpose() + q).norm()
}

/// Discrete-time LQR: minimizes Σ xₖᵀQxₖ + uₖᵀRuₖ for xₖ₊₁ = A xₖ + B uₖ.
pub fn dare(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<LqrSolution, ControllerError> {
    dare_with_tolerance(a, b, q, r, DEFAULT_TOLERANCE)
}

/// [`dare`] with an explicit residual tolerance.
pub fn dare_with_tolerance(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    tolerance: f64,
) -> Result<LqrSolution, ControllerError> {
    let (n, _m) = check_problem(a, b, q, r)?;
    let r_inv = r
        .clone()
        .cholesky()
        .ok_or(ControllerError::Invalid {
            what: "LQR weight R",
            why: "must be symmetric positive definite",
        })?
        .inverse();
    let eye = DMatrix::<f64>::identity(n, n);
    // SDA.
    let mut ak = a.clone();
    let mut gk = b * &r_inv * b.transpose();
    let mut hk = q.clone();
    let max_iter = 100;
    let mut converged = false;
    for _ in 0..max_iter {
        let w = &eye + &gk * &hk;
        let lu = w.lu();
        let w_inv_a = lu.solve(&ak).ok_or(ControllerError::Singular {
            what: "DARE doubling",
        })?;
        let w_inv_g = lu.solve(&gk).ok_or(ControllerError::Singular {
            what: "DARE doubling",
        })?;
        let h_next = &hk + ak.transpose() * &hk * &w_inv_a;
        let g_next = &gk + &ak * w_inv_g * ak.transpose();
        let a_next = &ak * w_inv_a;
        let change = (&h_next - &hk).norm() / h_next.norm().max(1.0);
        hk = sym(&h_next);
        gk = sym(&g_next);
        ak = a_next;
        finite(&hk, "DARE iterate")?;
        if change < 1e-14 {
            converged = true;
            break;
        }
    }
    if !converged {
        return Err(ControllerError::NoConvergence {
            what: "DARE doubling",
            iterations: max_iter,
        });
    }
    let mut p = hk;
    // Hewer polish.
    for _ in 0..4 {
        let k = dare_gain(a, b, r, &p)?;
        let ac = a - b * &k;
        if linalg::spectral_radius(&ac)? >= 1.0 {
            break;
        }
        let c = q + k.transpose() * r * &k;
        let next = linalg::stein(&ac, &c)?;
        let change = (&next - &p).norm() / next.norm().max(1.0);
        p = next;
        if change < 1e-15 {
            break;
        }
    }
    let residual = dare_residual(a, b, q, r, &p)? / p.norm().max(1.0);
    if residual.is_nan() || residual > tolerance {
        return Err(ControllerError::Residual {
            what: "DARE",
            residual,
            tolerance,
        });
    }
    let k = dare_gain(a, b, r, &p)?;
    let ev = linalg::eigenvalues(&(a - b * &k))?;
    let radius = ev.iter().map(|l| l.norm()).fold(0.0, f64::max);
    if radius >= 1.0 {
        return Err(ControllerError::Unstable {
            what: "DARE",
            value: radius,
        });
    }
    Ok(LqrSolution {
        k,
        p,
        residual,
        closed_loop_eigenvalues: ev,
    })
}

/// K = (R + Bᵀ P B)⁻¹ Bᵀ P A.
fn dare_gain(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    r: &DMatrix<f64>,
    p: &DMatrix<f64>,
) -> Result<DMatrix<f64>, ControllerError> {
    let btp = b.transpose() * p;
    (r + &btp * b)
        .lu()
        .solve(&(btp * a))
        .ok_or(ControllerError::Singular { what: "DARE gain" })
}

/// ‖Aᵀ P A − P − Aᵀ P B (R + Bᵀ P B)⁻¹ Bᵀ P A + Q‖_F.
pub fn dare_residual(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    p: &DMatrix<f64>,
) -> Result<f64, ControllerError> {
    let k = dare_gain(a, b, r, p)?;
    let atpb = a.transpose() * p * b;
    Ok((a.transpose() * p * a - p - atpb * k + q).norm())
}

/// sign(H) by the scaled Newton iteration.
fn matrix_sign(mut z: DMatrix<f64>) -> Result<DMatrix<f64>, ControllerError> {
    let n2 = z.nrows();
    let max_iter = 100;
    for _ in 0..max_iter {
        let lu = z.clone().lu();
        // |det Z|^{1/n} via the log of the LU diagonal (no overflow).
        let u = lu.u();
        let log_det: f64 = u.diagonal().iter().map(|d| d.abs().ln()).sum();
        if !log_det.is_finite() {
            return Err(ControllerError::Singular {
                what: "Hamiltonian sign iteration (eigenvalue on the imaginary axis?)",
            });
        }
        let c = (log_det / n2 as f64).exp();
        let z_inv = lu.try_inverse().ok_or(ControllerError::Singular {
            what: "Hamiltonian sign iteration",
        })?;
        let next = (&z / c + z_inv * c) * 0.5;
        finite(&next, "Hamiltonian sign iterate")?;
        let change = (&next - &z).norm() / next.norm();
        z = next;
        if change < 1e-13 {
            // One more unscaled step tightens the last digits.
            let z_inv = z.clone().try_inverse().ok_or(ControllerError::Singular {
                what: "Hamiltonian sign iteration",
            })?;
            return Ok((&z + z_inv) * 0.5);
        }
    }
    Err(ControllerError::NoConvergence {
        what: "Hamiltonian sign iteration",
        iterations: max_iter,
    })
}

fn check_problem(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<(usize, usize), ControllerError> {
    let n = square_dim(a, "LQR A")?;
    if b.nrows() != n || b.ncols() == 0 {
        return Err(dim(
            "LQR B",
            format!("expected {n}xm with m > 0, got {}x{}", b.nrows(), b.ncols()),
        ));
    }
    let m = b.ncols();
    same_dim(q, n, "LQR Q")?;
    same_dim(r, m, "LQR R")?;
    for (mat, what) in [(a, "LQR A"), (b, "LQR B"), (q, "LQR Q"), (r, "LQR R")] {
        finite(mat, what)?;
    }
    if !linalg::is_symmetric(q) {
        return Err(ControllerError::Invalid {
            what: "LQR weight Q",
            why: "must be symmetric",
        });
    }
    if linalg::eigenvalues(q)?
        .iter()
        .any(|l| l.re < -1e-12 * q.norm())
    {
        return Err(ControllerError::Invalid {
            what: "LQR weight Q",
            why: "must be positive semidefinite",
        });
    }
    if !linalg::is_symmetric(r) {
        return Err(ControllerError::Invalid {
            what: "LQR weight R",
            why: "must be symmetric",
        });
    }
    Ok((n, m))
}

fn sym(p: &DMatrix<f64>) -> DMatrix<f64> {
    (p + p.transpose()) * 0.5
}

/// Statically sized continuous-time LQR gain K (M × N), see [`care`].
pub fn lqr<const N: usize, const M: usize>(
    a: &SMatrix<f64, N, N>,
    b: &SMatrix<f64, N, M>,
    q: &SMatrix<f64, N, N>,
    r: &SMatrix<f64, M, M>,
) -> Result<SMatrix<f64, M, N>, ControllerError> {
    let s = care(&dyn_of(a), &dyn_of(b), &dyn_of(q), &dyn_of(r))?;
    Ok(SMatrix::<f64, M, N>::from_column_slice(s.k.as_slice()))
}

/// Statically sized discrete-time LQR gain K (M × N), see [`dare`].
pub fn dlqr<const N: usize, const M: usize>(
    a: &SMatrix<f64, N, N>,
    b: &SMatrix<f64, N, M>,
    q: &SMatrix<f64, N, N>,
    r: &SMatrix<f64, M, M>,
) -> Result<SMatrix<f64, M, N>, ControllerError> {
    let s = dare(&dyn_of(a), &dyn_of(b), &dyn_of(q), &dyn_of(r))?;
    Ok(SMatrix::<f64, M, N>::from_column_slice(s.k.as_slice()))
}

/// A dynamically sized copy of a static matrix.
pub fn dyn_of<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> DMatrix<f64> {
    DMatrix::from_column_slice(R, C, m.as_slice())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn d(r: usize, c: usize, v: &[f64]) -> DMatrix<f64> {
        DMatrix::from_row_slice(r, c, v)
    }

    #[test]
    fn scalar_care_matches_the_closed_form() {
        // ẋ = a x + b u: P = (a + √(a² + b² q / r)) r / b², K = b P / r.
        for &(a, b, q, r) in &[
            (1.0, 2.0, 3.0, 0.5),
            (-2.0, 1.0, 1.0, 1.0),
            (0.0, 5.0, 2.0, 7.0),
        ] {
            let s = care(
                &d(1, 1, &[a]),
                &d(1, 1, &[b]),
                &d(1, 1, &[q]),
                &d(1, 1, &[r]),
            )
            .unwrap();
            let p = (a + (a * a + b * b * q / r).sqrt()) * r / (b * b);
            assert!((s.p[0] - p).abs() < 1e-12 * p, "{} vs {p}", s.p[0]);
            assert!((s.k[0] - b * p / r).abs() < 1e-12 * (b * p / r));
        }
    }

    #[test]
    fn double_integrator_care_matches_the_closed_form() {
        // ẍ = u, Q = diag(q1, q2), R = r: K = [√(q1/r), √(q2/r + 2√(q1/r))].
        let (q1, q2, r) = (4.0, 1.0, 0.25);
        let s = care(
            &d(2, 2, &[0.0, 1.0, 0.0, 0.0]),
            &d(2, 1, &[0.0, 1.0]),
            &d(2, 2, &[q1, 0.0, 0.0, q2]),
            &d(1, 1, &[r]),
        )
        .unwrap();
        let k1 = (q1 / r).sqrt();
        let k2 = (q2 / r + 2.0 * k1).sqrt();
        assert!((s.k[(0, 0)] - k1).abs() < 1e-10, "{}", s.k);
        assert!((s.k[(0, 1)] - k2).abs() < 1e-10, "{}", s.k);
        assert!(s.residual < 1e-12);
        assert!(s.closed_loop_eigenvalues.iter().all(|l| l.re < 0.0));
    }

    #[test]
    fn scalar_dare_matches_the_closed_form() {
        // x⁺ = a x + b u: P solves b² P² + (r − a² r − q b²) P − q r = 0 (positive root).
        for &(a, b, q, r) in &[
            (1.2, 0.5, 1.0, 1.0),
            (0.9, 1.0, 2.0, 0.1),
            (1.0, 0.005, 1.0, 1.0),
        ] {
            let s = dare(
                &d(1, 1, &[a]),
                &d(1, 1, &[b]),
                &d(1, 1, &[q]),
                &d(1, 1, &[r]),
            )
            .unwrap();
            let (qa, qb, qc) = (b * b, r - a * a * r - q * b * b, -q * r);
            let p = (-qb + (qb * qb - 4.0 * qa * qc).sqrt()) / (2.0 * qa);
            assert!((s.p[0] - p).abs() < 1e-9 * p, "{} vs {p}", s.p[0]);
            let k = a * b * p / (r + b * b * p);
            assert!((s.k[0] - k).abs() < 1e-9 * k.abs());
            assert!(s.closed_loop_eigenvalues[0].norm() < 1.0);
        }
    }

    #[test]
    fn dare_of_sampled_double_integrator_is_stable_with_small_residual() {
        let ts = 0.005;
        let a = d(2, 2, &[1.0, ts, 0.0, 1.0]);
        let b = d(2, 1, &[ts * ts / 2.0, ts]);
        let q = DMatrix::identity(2, 2);
        let r = d(1, 1, &[1.0]);
        let s = dare(&a, &b, &q, &r).unwrap();
        assert!(s.residual <= 1e-9);
        assert!(s.closed_loop_eigenvalues.iter().all(|l| l.norm() < 1.0));
        // As Ts → 0 the DARE gain approaches the CARE gain [1, √3].
        assert!((s.k[(0, 0)] - 1.0).abs() < 0.02, "{}", s.k);
        assert!((s.k[(0, 1)] - 3f64.sqrt()).abs() < 0.02, "{}", s.k);
    }

    #[test]
    fn unstabilizable_and_bad_weights_are_errors() {
        // An unstable mode that B cannot reach.
        let a = d(2, 2, &[1.0, 0.0, 0.0, -1.0]);
        let b = d(2, 1, &[0.0, 1.0]);
        let q = DMatrix::identity(2, 2);
        let r = d(1, 1, &[1.0]);
        assert!(care(&a, &b, &q, &r).is_err());
        let ad = d(2, 2, &[1.1, 0.0, 0.0, 0.5]);
        assert!(dare(&ad, &b, &q, &r).is_err());
        let a = d(2, 2, &[0.0, 1.0, 0.0, 0.0]);
        assert!(care(&a, &b, &q, &d(1, 1, &[0.0])).is_err());
        assert!(care(&a, &b, &d(2, 2, &[1.0, 0.0, 0.0, -1.0]), &r).is_err());
        assert!(care(&a, &d(3, 1, &[0.0, 1.0, 0.0]), &q, &r).is_err());
        assert!(care(&a, &b, &q, &d(1, 1, &[f64::NAN])).is_err());
    }
}
