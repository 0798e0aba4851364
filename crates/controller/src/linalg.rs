//! Dense linear algebra for controller design (design time only; it allocates): the matrix
//! exponential, zero-order-hold discretization, Lyapunov and Stein equations, eigenvalues.

use nalgebra::{Complex, DMatrix, linalg::Schur};

use crate::ControllerError;

/// e^A by scaling and squaring with a diagonal (6, 6) Padé approximant (Moler & Van Loan, method 3):
/// A is scaled by 2⁻ˢ until ‖A/2ˢ‖∞ ≤ ½, where the Padé truncation error is below 1e-16 relative.
pub fn expm(a: &DMatrix<f64>) -> Result<DMatrix<f64>, ControllerError> {
    let n = square_dim(a, "expm")?;
    finite(a, "expm input")?;
    let norm = inf_norm(a);
    let s = if norm > 0.5 {
        (norm / 0.5).log2().ceil() as i32
    } else {
        0
    };
    let a = a * 2f64.powi(-s);
    // Padé (q = 6) coefficients c_k = (2q − k)! q! / ((2q)! k! (q − k)!), built recursively.
    let q = 6;
    let mut c = 1.0;
    let mut x = DMatrix::<f64>::identity(n, n);
    let mut num = DMatrix::<f64>::identity(n, n);
    let mut den = DMatrix::<f64>::identity(n, n);
    let mut positive = true;
    for k in 1..=q {
        c *= f64::from(q - k + 1) / f64::from(k * (2 * q - k + 1));
        x = &a * &x;
        num += &x * c;
        if positive {
            den -= &x * c;
        } else {
            den += &x * c;
        }
        positive = !positive;
    }
    let mut e = den
        .lu()
        .solve(&num)
        .ok_or(ControllerError::Singular { what: "expm Padé" })?;
    for _ in 0..s {
        e = &e * &e;
    }
    finite(&e, "expm result")?;
    Ok(e)
}

/// Zero-order-hold discretization of ẋ = A x + B u with period `ts` \[s\]:
/// Φ = e^{A Ts}, Γ = ∫₀^Ts e^{A s} ds B, from the exponential of the augmented matrix
/// [[A, B], [0, 0]] Ts = [[Φ, Γ], [0, I]].
pub fn zoh(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    ts: f64,
) -> Result<(DMatrix<f64>, DMatrix<f64>), ControllerError> {
    let n = square_dim(a, "zoh A")?;
    if b.nrows() != n {
        return Err(dim(
            "zoh",
            format!("A is {n}x{n} but B has {} rows", b.nrows()),
        ));
    }
    if !(ts.is_finite() && ts > 0.0) {
        return Err(ControllerError::Invalid {
            what: "sample period",
            why: "must be finite and > 0",
        });
    }
    let m = b.ncols();
    let mut aug = DMatrix::<f64>::zeros(n + m, n + m);
    aug.view_mut((0, 0), (n, n)).copy_from(&(a * ts));
    aug.view_mut((0, n), (n, m)).copy_from(&(b * ts));
    let e = expm(&aug)?;
    Ok((
        e.view((0, 0), (n, n)).into_owned(),
        e.view((0, n), (n, m)).into_owned(),
    ))
}

/// Solves the continuous Lyapunov equation Aᵀ X + X A + C = 0 (Kronecker form, n² unknowns;
/// fine for the n ≤ 20 systems of this crate). X is symmetrized when C is symmetric.
pub fn lyapunov(a: &DMatrix<f64>, c: &DMatrix<f64>) -> Result<DMatrix<f64>, ControllerError> {
    let n = square_dim(a, "lyapunov A")?;
    same_dim(c, n, "lyapunov C")?;
    let at = a.transpose();
    let eye = DMatrix::<f64>::identity(n, n);
    // vec(Aᵀ X) = (I ⊗ Aᵀ) vec X,  vec(X A) = (Aᵀ ⊗ I) vec X (column-major vec).
    let op = eye.kronecker(&at) + at.kronecker(&eye);
    solve_vec(op, c, n, "lyapunov")
}

/// Solves the discrete Lyapunov (Stein) equation Aᵀ X A − X + C = 0.
pub fn stein(a: &DMatrix<f64>, c: &DMatrix<f64>) -> Result<DMatrix<f64>, ControllerError> {
    let n = square_dim(a, "stein A")?;
    same_dim(c, n, "stein C")?;
    let at = a.transpose();
    // vec(Aᵀ X A) = (Aᵀ ⊗ Aᵀ) vec X.
    let op = at.kronecker(&at) - DMatrix::<f64>::identity(n * n, n * n);
    solve_vec(op, c, n, "stein")
}

fn solve_vec(
    op: DMatrix<f64>,
    c: &DMatrix<f64>,
    n: usize,
    what: &'static str,
) -> Result<DMatrix<f64>, ControllerError> {
    let rhs = DMatrix::from_column_slice(n * n, 1, (-c).as_slice());
    let v = op
        .lu()
        .solve(&rhs)
        .ok_or(ControllerError::Singular { what })?;
    let x = DMatrix::from_column_slice(n, n, v.as_slice());
    let x = if is_symmetric(c) {
        (&x + x.transpose()) * 0.5
    } else {
        x
    };
    finite(&x, what)?;
    Ok(x)
}

/// Eigenvalues of a real square matrix (real Schur form).
pub fn eigenvalues(a: &DMatrix<f64>) -> Result<Vec<Complex<f64>>, ControllerError> {
    square_dim(a, "eigenvalues")?;
    finite(a, "eigenvalue input")?;
    // nalgebra's QR iteration deflates on |subdiagonal| ≤ eps·(|diagonal neighbours|); with
    // eps = machine epsilon it can stall on badly scaled matrices, so relax it step by step
    // (the eigenvalue error stays of the order of eps·‖A‖).
    for eps in [f64::EPSILON, 1e-14, 1e-13, 1e-12] {
        if let Some(schur) = Schur::try_new(a.clone(), eps, 20_000) {
            return Ok(schur.complex_eigenvalues().iter().copied().collect());
        }
    }
    Err(ControllerError::NoConvergence {
        what: "real Schur decomposition",
        iterations: 80_000,
    })
}

/// max Re λ(A): negative iff A is Hurwitz.
pub fn spectral_abscissa(a: &DMatrix<f64>) -> Result<f64, ControllerError> {
    Ok(eigenvalues(a)?
        .iter()
        .map(|l| l.re)
        .fold(f64::NEG_INFINITY, f64::max))
}

/// max |λ(A)|: below 1 iff A is Schur stable.
pub fn spectral_radius(a: &DMatrix<f64>) -> Result<f64, ControllerError> {
    Ok(eigenvalues(a)?.iter().map(|l| l.norm()).fold(0.0, f64::max))
}

pub(crate) fn inf_norm(a: &DMatrix<f64>) -> f64 {
    a.row_iter()
        .map(|r| r.iter().map(|v| v.abs()).sum::<f64>())
        .fold(0.0, f64::max)
}

pub(crate) fn is_symmetric(a: &DMatrix<f64>) -> bool {
    a.is_square() && (a - a.transpose()).abs().max() <= 1e-12 * a.abs().max()
}

pub(crate) fn square_dim(a: &DMatrix<f64>, what: &'static str) -> Result<usize, ControllerError> {
    if a.is_square() && a.nrows() > 0 {
        Ok(a.nrows())
    } else {
        Err(dim(
            what,
            format!(
                "expected a non-empty square matrix, got {}x{}",
                a.nrows(),
                a.ncols()
            ),
        ))
    }
}

pub(crate) fn same_dim(
    a: &DMatrix<f64>,
    n: usize,
    what: &'static str,
) -> Result<(), ControllerError> {
    if a.nrows() == n && a.ncols() == n {
        Ok(())
    } else {
        Err(dim(
            what,
            format!("expected {n}x{n}, got {}x{}", a.nrows(), a.ncols()),
        ))
    }
}

pub(crate) fn finite(a: &DMatrix<f64>, what: &'static str) -> Result<(), ControllerError> {
    if a.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(ControllerError::NonFinite { what })
    }
}

pub(crate) fn dim(what: &'static str, why: String) -> ControllerError {
    ControllerError::Dimension { what, why }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn expm_of_nilpotent_and_rotation_generators() {
        let t = 3.7;
        let a = DMatrix::from_row_slice(2, 2, &[0.0, t, 0.0, 0.0]);
        let e = expm(&a).unwrap();
        let expected = DMatrix::from_row_slice(2, 2, &[1.0, t, 0.0, 1.0]);
        assert!((e - expected).abs().max() < 1e-14);
        let w = 25.0; // large norm: exercises scaling and squaring
        let a = DMatrix::from_row_slice(2, 2, &[0.0, -w, w, 0.0]);
        let e = expm(&a).unwrap();
        let expected = DMatrix::from_row_slice(2, 2, &[w.cos(), -w.sin(), w.sin(), w.cos()]);
        let err = (e - expected).abs().max();
        assert!(err < 1e-12, "{err}");
        let a = DMatrix::from_row_slice(1, 1, &[-40.0]);
        assert!((expm(&a).unwrap()[0] / (-40f64).exp() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn zoh_of_double_integrator_is_analytic() {
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let ts = 0.005;
        let (phi, gamma) = zoh(&a, &b, ts).unwrap();
        assert!(
            (phi - DMatrix::from_row_slice(2, 2, &[1.0, ts, 0.0, 1.0]))
                .abs()
                .max()
                < 1e-15
        );
        assert!(
            (gamma - DMatrix::from_row_slice(2, 1, &[ts * ts / 2.0, ts]))
                .abs()
                .max()
                < 1e-16
        );
        assert!(zoh(&a, &b, 0.0).is_err());
        assert!(zoh(&a, &DMatrix::zeros(3, 1), ts).is_err());
    }

    #[test]
    fn lyapunov_and_stein_satisfy_their_equations() {
        let a = DMatrix::from_row_slice(3, 3, &[-1.0, 2.0, 0.0, 0.0, -3.0, 1.0, 0.5, 0.0, -2.0]);
        let c = DMatrix::<f64>::identity(3, 3);
        let x = lyapunov(&a, &c).unwrap();
        let res = a.transpose() * &x + &x * &a + &c;
        assert!(res.abs().max() < 1e-13);
        // Paper eq. (21): Q A + Aᵀ Q = −I for Lemma 2's A = [[0, 1], [−α, −β]] is positive definite.
        let a2 = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -4.0, -4.0]);
        let q = lyapunov(&a2, &DMatrix::identity(2, 2)).unwrap();
        assert!(q.clone().cholesky().is_some(), "{q}");
        let ad = &a * 0.2 + DMatrix::identity(3, 3) * 0.5;
        let x = stein(&ad, &c).unwrap();
        let res = ad.transpose() * &x * &ad - &x + &c;
        assert!(res.abs().max() < 1e-12);
    }

    #[test]
    fn eigenvalues_of_a_rotation_block() {
        let a = DMatrix::from_row_slice(3, 3, &[0.0, -2.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0, -5.0]);
        let mut ev = eigenvalues(&a).unwrap();
        ev.sort_by(|x, y| x.re.total_cmp(&y.re).then(x.im.total_cmp(&y.im)));
        assert!((ev[0] - Complex::new(-5.0, 0.0)).norm() < 1e-12);
        assert!((ev[1] - Complex::new(0.0, -2.0)).norm() < 1e-12);
        assert!((ev[2] - Complex::new(0.0, 2.0)).norm() < 1e-12);
        assert!((spectral_radius(&a).unwrap() - 5.0).abs() < 1e-12);
        assert!(spectral_abscissa(&a).unwrap().abs() < 1e-12);
    }
}
