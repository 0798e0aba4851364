//! Radau IIA of order 5 (three stages), after Hairer & Wanner's RADAU5 (*Solving Ordinary
//! Differential Equations II*, §IV.8): an implicit Runge–Kutta method, L-stable, for stiff
//! problems such as the paper's Table-1 closed loop, whose attitude rate pole B/J ≈ 3·10⁴ s⁻¹
//! holds an explicit method to steps of ≈ 0.1 ms while the trajectory itself would allow
//! milliseconds (docs/paper.md, errata).
//!
//! What it does, as RADAU5 does:
//! * the collocation system of the three stages is solved by **simplified Newton** iterations
//!   with the stage matrix A⁻¹ diagonalised (T⁻¹A⁻¹T = diag(γ, α ± iβ)), so each iteration
//!   solves one real and one complex N × N system instead of one 3N × 3N system;
//! * the Jacobian ∂f/∂x is formed by **forward differences** (N evaluations) and **reused**
//!   across steps — and across [`Radau5::advance_to`] calls — while Newton converges fast
//!   (contraction θ ≤ 0.1); the two LU factorisations are reused while the step size is
//!   unchanged (a caller landing on equally spaced sample times keeps one factorisation for
//!   as long as the Jacobian lasts);
//! * the embedded **error estimate** (E₁⁻¹ (f(x₀) + Σ eᵢ zᵢ / h), refined once after a rejection)
//!   and Gustafsson's predictive step-size controller;
//! * starting values for Newton from the previous step's collocation polynomial.
//!
//! The tolerances are used as given for the error estimate (the convention of scipy's `Radau`,
//! so `rtol = 1e-9` means the same local error per step in both), not RADAU5's transformed
//! 0.1·rtol^(2/3); Newton stops at RADAU5's own tolerance for that rtol.
//!
//! No heap allocation: the Jacobian, both factorisations and the stage vectors are fixed-size
//! nalgebra values inside the stepper.

use nalgebra::{Complex, SMatrix, SVector};

use super::{AdaptiveConfig, IntegratorStats};
use crate::DynamicsError;

const SQ6: f64 = 2.449_489_742_783_178;
/// Collocation nodes c₁ = (4 − √6)/10, c₂ = (4 + √6)/10, c₃ = 1.
const C1: f64 = (4.0 - SQ6) / 10.0;
const C2: f64 = (4.0 + SQ6) / 10.0;
const C1M1: f64 = C1 - 1.0;
const C2M1: f64 = C2 - 1.0;
const C1MC2: f64 = C1 - C2;
/// Error-estimate weights (HW II, IV.8, eq. (8.20)) divided by h in use.
const DD1: f64 = -(13.0 + 7.0 * SQ6) / 3.0;
const DD2: f64 = (-13.0 + 7.0 * SQ6) / 3.0;
const DD3: f64 = -1.0 / 3.0;
/// The eigenvalues of A⁻¹: the real one γ = 1/u₁ and the complex pair α ± iβ, where
/// u₁ = (6 + 81^(1/3) − 9^(1/3))/30, α̃ = (12 − 81^(1/3) + 9^(1/3))/60,
/// β̃ = (81^(1/3) + 9^(1/3))·√3/60, α = α̃/(α̃² + β̃²), β = β̃/(α̃² + β̃²).
const GAMMA: f64 = 3.637_834_252_744_496;
const ALPHA: f64 = 2.681_082_873_627_752;
const BETA: f64 = 3.050_430_199_247_411;
/// T and T⁻¹ of RADAU5 (T⁻¹ A⁻¹ T = [[γ, 0, 0], [0, α, −β], [0, β, α]]); T₃₂ = 1, T₃₃ = 0.
const T11: f64 = 9.123_239_487_089_294e-2;
const T12: f64 = -0.141_255_295_020_954_2;
const T13: f64 = -3.002_919_410_514_742e-2;
const T21: f64 = 0.241_717_932_707_107;
const T22: f64 = 0.204_129_352_293_8;
const T23: f64 = 0.382_942_112_757_261_9;
const T31: f64 = 0.966_048_182_615_093;
const TI11: f64 = 4.325_579_890_063_155;
const TI12: f64 = 0.339_199_251_815_809_9;
const TI13: f64 = 0.541_770_539_935_874_9;
const TI21: f64 = -4.178_718_591_551_905;
const TI22: f64 = -0.327_682_820_761_062_4;
const TI23: f64 = 0.476_623_554_500_550_5;
const TI31: f64 = -0.502_872_634_945_786_9;
const TI32: f64 = 2.571_926_949_855_605;
const TI33: f64 = -0.596_039_204_828_224_9;

/// Newton iterations per step before the step is retried with h/2.
const NIT: usize = 7;
/// The Jacobian is kept while Newton's contraction stays at or below this: RADAU5's advice
/// for costly Jacobians (here N derivative evaluations and a new factorisation, against three
/// evaluations per Newton iteration).
const THET: f64 = 0.1;
/// A factorisation is reused for a step within this ratio of the step it was made for.
const REUSE_LO: f64 = 0.99;
const REUSE_HI: f64 = 1.2;
/// A step shorter than the distance to the target is shortened further to split that distance
/// into equal steps when it takes at most this many.
const MAX_EQUAL_PIECES: f64 = 16.0;
/// Step-size controller: safety factor and the bounds of h_new / h (÷5 … ×8).
const SAFE: f64 = 0.9;
const FAC_SHRINK: f64 = 5.0;
const FAC_GROW: f64 = 0.125;

/// Adaptive Radau IIA order-5 stepper (see the [module docs](self)).
#[derive(Debug, Clone)]
#[expect(
    clippy::struct_excessive_bools,
    reason = "RADAU5's own flags (Jacobian due, Jacobian fresh, polynomial kept, first step, \
              last step rejected), each read by one rule"
)]
pub struct Radau5<const N: usize> {
    config: AdaptiveConfig,
    t: f64,
    x: SVector<f64, N>,
    /// The step the controller proposes next [s].
    h: f64,
    jac: SMatrix<f64, N, N>,
    /// The Jacobian must be formed before the next step.
    need_jac: bool,
    /// The Jacobian was formed at the current point (a retry cannot improve it).
    jac_fresh: bool,
    /// LU of γ/h·I − J and (α + iβ)/h·I − J for the step `lu_h` (0: none).
    lu_real: SMatrix<f64, N, N>,
    /// The complex factors split into real and imaginary parts (the solves run on these).
    lu_complex_re: SMatrix<f64, N, N>,
    lu_complex_im: SMatrix<f64, N, N>,
    perm_real: [usize; N],
    perm_complex: [usize; N],
    lu_h: f64,
    /// Collocation polynomial of the last accepted step, relative to its end point:
    /// x(t_end + s·h_old) = x + s (c₀ + (s − c₂ + 1)(c₁ + (s − c₁ + 1) c₂)), s ∈ [−1, 0].
    cont: [SVector<f64, N>; 3],
    h_old: f64,
    have_cont: bool,
    /// Newton's rate estimate carried between steps (RADAU5's FACCON).
    faccon: f64,
    first: bool,
    rejected_last: bool,
    h_acc: f64,
    err_acc: f64,
    stats: IntegratorStats,
}

/// How a Newton solve ended.
enum Newton<const N: usize> {
    /// Converged after `iterations`: the stage increments z₁..z₃.
    Converged {
        z: [SVector<f64, N>; 3],
        iterations: usize,
        theta: f64,
    },
    /// Too slow or diverging: retry with the step scaled by `factor`.
    Failed { factor: f64 },
}

impl<const N: usize> Radau5<N> {
    /// A stepper at (t0, x0).
    pub fn new(config: AdaptiveConfig, t0: f64, x0: SVector<f64, N>) -> Self {
        Self {
            config,
            t: t0,
            x: x0,
            h: config.h_init,
            jac: SMatrix::zeros(),
            need_jac: true,
            jac_fresh: false,
            lu_real: SMatrix::zeros(),
            lu_complex_re: SMatrix::zeros(),
            lu_complex_im: SMatrix::zeros(),
            perm_real: [0; N],
            perm_complex: [0; N],
            lu_h: 0.0,
            cont: [SVector::zeros(); 3],
            h_old: 0.0,
            have_cont: false,
            faccon: 1.0,
            first: true,
            rejected_last: false,
            h_acc: 0.0,
            err_acc: 1e-2,
            stats: IntegratorStats::default(),
        }
    }

    /// Current time [s].
    pub fn t(&self) -> f64 {
        self.t
    }

    /// Current state.
    pub fn state(&self) -> &SVector<f64, N> {
        &self.x
    }

    /// Replaces the state (e.g. after a discrete event); time, step estimate and Jacobian are
    /// kept, the starting values from the last step's polynomial are dropped.
    pub fn set_state(&mut self, x: SVector<f64, N>) {
        self.x = x;
        self.have_cont = false;
    }

    /// Counters since construction.
    pub fn stats(&self) -> IntegratorStats {
        self.stats
    }

    /// The step size the controller proposes next [s].
    pub fn step_size(&self) -> f64 {
        self.h
    }

    /// The last accepted step's collocation polynomial (order 3, the stage order) at `t`,
    /// which must lie within that step; `None` before the first step or outside it.
    #[expect(
        clippy::float_cmp,
        reason = "the step's own end time, exactly, gives the step's own result"
    )]
    pub fn interpolate(&self, t: f64) -> Option<SVector<f64, N>> {
        if t == self.t {
            return Some(self.x);
        }
        if !self.have_cont {
            return None;
        }
        let s = (t - self.t) / self.h_old;
        if !(-1.0 - 1e-12..=1e-12).contains(&s) {
            return None;
        }
        let [c0, c1, c2] = &self.cont;
        Some(self.x + (c0 + (c1 + c2 * (s - C1M1)) * (s - C2M1)) * s)
    }

    /// Integrates from the current time exactly to `t_target` (≥ current time), with the
    /// derivative `f`. f(t, x) is evaluated afresh at the start of each call, so `f` may differ
    /// from call to call (a discrete mode may change between samples); a Jacobian formed
    /// under an earlier `f` is kept until Newton's convergence says it no longer fits.
    pub fn advance_to<F>(&mut self, f: F, t_target: f64) -> Result<(), DynamicsError>
    where
        F: FnMut(f64, &SVector<f64, N>) -> Result<SVector<f64, N>, DynamicsError>,
    {
        self.advance_to_observed(f, t_target, |_| {})
    }

    /// [`Self::advance_to`], calling `each_step` after every accepted step — where
    /// [`Self::interpolate`] covers that step, so a caller can sample the trajectory at times
    /// between the steps without making the integrator land on them.
    pub fn advance_to_observed<F, G>(
        &mut self,
        mut f: F,
        t_target: f64,
        mut each_step: G,
    ) -> Result<(), DynamicsError>
    where
        F: FnMut(f64, &SVector<f64, N>) -> Result<SVector<f64, N>, DynamicsError>,
        G: FnMut(&Self),
    {
        if !t_target.is_finite() || t_target < self.t {
            return Err(DynamicsError::InvalidStep {
                what: "target time is before the current time or not finite",
            });
        }
        let cfg = self.config;
        let span = t_target - self.t;
        if span <= 0.0 {
            return Ok(());
        }
        let mut y0 = f(self.t, &self.x)?;
        self.stats.evaluations += 1;
        let mut steps = 0usize;
        // A step ending within this fraction of the target lands on it exactly.
        let snap = 1e-12 * span.max(self.t.abs()).max(1.0);
        // RADAU5's Newton tolerance for this rtol: FNEWT of its transformed 0.1·rtol^(2/3) (in
        // units of the error scale, so Newton stops far below the local error it allows).
        let rtol_newton = 0.1 * cfg.rtol.powf(2.0 / 3.0);
        let fnewt = (10.0 * f64::EPSILON / rtol_newton).max(rtol_newton.sqrt().min(0.03));
        loop {
            let remaining = t_target - self.t;
            if remaining <= snap {
                self.t = t_target;
                return Ok(());
            }
            steps += 1;
            if steps > cfg.max_steps {
                return Err(DynamicsError::TooManySteps { steps, t: self.t });
            }
            if self.need_jac {
                self.jacobian(&mut f, &y0)?;
            }
            let mut h = self.h.clamp(cfg.h_min, cfg.h_max);
            // Keep the factorised step when the controller would grow it only a little.
            if self.lu_h > 0.0 && (1.0..=REUSE_HI).contains(&(h / self.lu_h)) {
                h = self.lu_h.min(cfg.h_max);
            }
            let last = h >= remaining - snap;
            if last {
                h = remaining;
            } else {
                // Equal steps to the target: the same step (and factorisation) serves them
                // all, and every later interval of the same length.
                let pieces = (remaining / h).ceil();
                if pieces <= MAX_EQUAL_PIECES {
                    h = remaining / pieces;
                }
            }
            if !(self.lu_h > 0.0 && (REUSE_LO..=REUSE_HI).contains(&(h / self.lu_h))) {
                self.factorize(h)?;
            }
            let inv_scal = self.x.map(|v| 1.0 / (cfg.atol + cfg.rtol * v.abs()));
            let (z, iterations, theta) = match self.newton(&mut f, h, &inv_scal, fnewt)? {
                Newton::Converged {
                    z,
                    iterations,
                    theta,
                } => (z, iterations, theta),
                Newton::Failed { factor } => {
                    self.reject(h * factor)?;
                    continue;
                }
            };
            let err = self.error(&mut f, h, &z, &y0)?;
            // RADAU5's step-size proposal, damped by the Newton effort.
            let cfac = SAFE * (1.0 + 2.0 * NIT as f64);
            let fac = SAFE.min(cfac / (iterations + 2 * NIT) as f64);
            let mut quot = (err.sqrt().sqrt() / fac).clamp(FAC_GROW, FAC_SHRINK);
            let mut h_new = h / quot;
            if err < 1.0 {
                // Gustafsson's predictive controller.
                if self.stats.accepted > 0 && self.h_acc > 0.0 {
                    let gus = (self.h_acc / h) * (err * err / self.err_acc).sqrt().sqrt() / SAFE;
                    quot = quot.max(gus.clamp(FAC_GROW, FAC_SHRINK));
                    h_new = h / quot;
                }
                self.h_acc = h;
                self.err_acc = err.max(1e-2);
                self.accept(h, &z);
                self.t = if last { t_target } else { self.t + h };
                h_new = h_new.min(cfg.h_max);
                if self.rejected_last {
                    h_new = h_new.min(h);
                }
                self.rejected_last = false;
                self.first = false;
                self.h = h_new;
                self.need_jac = theta > THET;
                self.jac_fresh = false;
                each_step(self);
                if last {
                    return Ok(());
                }
                y0 = f(self.t, &self.x)?;
                self.stats.evaluations += 1;
            } else {
                let h_next = if self.first { 0.1 * h } else { h_new };
                self.reject(h_next)?;
            }
        }
    }

    /// Records a rejected step and sets the next trial step `h_next`.
    fn reject(&mut self, h_next: f64) -> Result<(), DynamicsError> {
        self.stats.rejected += 1;
        self.rejected_last = true;
        self.h = h_next;
        self.need_jac = !self.jac_fresh;
        if h_next.is_nan() || h_next < self.config.h_min {
            return Err(DynamicsError::StepSizeUnderflow {
                t: self.t,
                h_min: self.config.h_min,
            });
        }
        Ok(())
    }

    /// Forward-difference Jacobian at the current point; `y0` = f(t, x).
    fn jacobian<F>(&mut self, f: &mut F, y0: &SVector<f64, N>) -> Result<(), DynamicsError>
    where
        F: FnMut(f64, &SVector<f64, N>) -> Result<SVector<f64, N>, DynamicsError>,
    {
        let mut xp = self.x;
        for j in 0..N {
            let keep = xp[j];
            let delta = (f64::EPSILON * keep.abs().max(1e-5)).sqrt();
            xp[j] = keep + delta;
            let fj = f(self.t, &xp)?;
            xp[j] = keep;
            self.jac.set_column(j, &((fj - y0) / delta));
        }
        self.stats.evaluations += N;
        self.stats.jacobians += 1;
        self.need_jac = false;
        self.jac_fresh = true;
        self.lu_h = 0.0;
        Ok(())
    }

    /// Factorises γ/h·I − J and (α + iβ)/h·I − J for the step `h`.
    fn factorize(&mut self, h: f64) -> Result<(), DynamicsError> {
        let mut a = -self.jac;
        let mut c = self.jac.map(|v| Complex::new(-v, 0.0));
        let shift = Complex::new(ALPHA / h, BETA / h);
        for i in 0..N {
            a[(i, i)] += GAMMA / h;
            c[(i, i)] += shift;
        }
        let ok =
            lu_in_place(&mut a, &mut self.perm_real) && lu_in_place(&mut c, &mut self.perm_complex);
        if !ok {
            return Err(DynamicsError::InvalidStep {
                what: "Radau iteration matrix is singular",
            });
        }
        self.lu_real = a;
        self.lu_complex_re = c.map(|v| v.re);
        self.lu_complex_im = c.map(|v| v.im);
        self.lu_h = h;
        self.stats.factorizations += 1;
        Ok(())
    }

    /// Simplified Newton iterations for the stage increments of a step of size `h`; the
    /// increments are measured in units of 1 / `inv_scal`.
    fn newton<F>(
        &mut self,
        f: &mut F,
        h: f64,
        inv_scal: &SVector<f64, N>,
        fnewt: f64,
    ) -> Result<Newton<N>, DynamicsError>
    where
        F: FnMut(f64, &SVector<f64, N>) -> Result<SVector<f64, N>, DynamicsError>,
    {
        // Starting values: the last step's collocation polynomial extrapolated, else zero.
        let mut z = [SVector::<f64, N>::zeros(); 3];
        if self.have_cont && !self.first {
            let q = h / self.h_old;
            let [a1, a2, a3] = &self.cont;
            for (zi, ci) in z.iter_mut().zip([C1, C2, 1.0]) {
                let s = ci * q;
                *zi = (a1 + (a2 + a3 * (s - C1M1)) * (s - C2M1)) * s;
            }
        }
        // w = T⁻¹ z, the transformed increments.
        let mut w = [
            z[0] * TI11 + z[1] * TI12 + z[2] * TI13,
            z[0] * TI21 + z[1] * TI22 + z[2] * TI23,
            z[0] * TI31 + z[1] * TI32 + z[2] * TI33,
        ];
        let (fac1, alphn, betan) = (GAMMA / h, ALPHA / h, BETA / h);
        let mut faccon = self.faccon.max(f64::EPSILON).powf(0.8);
        let mut theta = THET;
        let (mut dynold, mut thqold) = (0.0, 0.0);
        for newt in 1..=NIT {
            let t = self.t;
            let f1 = f(t + C1 * h, &(self.x + z[0]))?;
            let f2 = f(t + C2 * h, &(self.x + z[1]))?;
            let f3 = f(t + h, &(self.x + z[2]))?;
            self.stats.evaluations += 3;
            let mut r1 = f1 * TI11 + f2 * TI12 + f3 * TI13 - w[0] * fac1;
            let mut r2 = f1 * TI21 + f2 * TI22 + f3 * TI23 - w[1] * alphn + w[2] * betan;
            let mut r3 = f1 * TI31 + f2 * TI32 + f3 * TI33 - w[2] * alphn - w[1] * betan;
            lu_solve(&self.lu_real, &self.perm_real, &mut r1);
            lu_solve_split(
                (&self.lu_complex_re, &self.lu_complex_im),
                &self.perm_complex,
                (&mut r2, &mut r3),
            );
            let mut acc = 0.0;
            for i in 0..N {
                let (a, b, c) = (
                    r1[i] * inv_scal[i],
                    r2[i] * inv_scal[i],
                    r3[i] * inv_scal[i],
                );
                acc += a * a + b * b + c * c;
            }
            let dyno = (acc / (3 * N) as f64).sqrt();
            if !dyno.is_finite() {
                return Ok(Newton::Failed { factor: 0.5 });
            }
            if newt > 1 && newt < NIT {
                let thq = dyno / dynold;
                theta = if newt == 2 {
                    thq
                } else {
                    (thq * thqold).sqrt()
                };
                thqold = thq;
                if theta < 0.99 {
                    faccon = theta / (1.0 - theta);
                    let dyth = faccon * dyno * theta.powi((NIT - 1 - newt) as i32) / fnewt;
                    if dyth >= 1.0 {
                        let qnewt = dyth.clamp(1e-4, 20.0);
                        let factor = 0.8 * qnewt.powf(-1.0 / (4.0 + (NIT - 1 - newt) as f64));
                        return Ok(Newton::Failed { factor });
                    }
                } else {
                    return Ok(Newton::Failed { factor: 0.5 });
                }
            }
            dynold = dyno.max(f64::EPSILON);
            w[0] += r1;
            w[1] += r2;
            w[2] += r3;
            z = [
                w[0] * T11 + w[1] * T12 + w[2] * T13,
                w[0] * T21 + w[1] * T22 + w[2] * T23,
                w[0] * T31 + w[1],
            ];
            if faccon * dyno <= fnewt {
                self.faccon = faccon;
                return Ok(Newton::Converged {
                    z,
                    iterations: newt,
                    theta,
                });
            }
        }
        Ok(Newton::Failed { factor: 0.5 })
    }

    /// The scaled RMS of the embedded error estimate of a step of size `h` with increments `z`;
    /// `y0` = f(t, x) at the step's start.
    fn error<F>(
        &mut self,
        f: &mut F,
        h: f64,
        z: &[SVector<f64, N>; 3],
        y0: &SVector<f64, N>,
    ) -> Result<f64, DynamicsError>
    where
        F: FnMut(f64, &SVector<f64, N>) -> Result<SVector<f64, N>, DynamicsError>,
    {
        let cfg = self.config;
        let x_new = self.x + z[2];
        let scal = self
            .x
            .zip_map(&x_new, |a, b| cfg.atol + cfg.rtol * a.abs().max(b.abs()));
        let f2 = (z[0] * DD1 + z[1] * DD2 + z[2] * DD3) * h.recip();
        let mut e = f2 + y0;
        lu_solve(&self.lu_real, &self.perm_real, &mut e);
        let mut err = rms(&e, &scal);
        if err >= 1.0 && (self.first || self.rejected_last) {
            // The refined estimate of HW II (8.22): one more solve with f at x + e.
            let f1 = f(self.t, &(self.x + e))?;
            self.stats.evaluations += 1;
            e = f1 + f2;
            lu_solve(&self.lu_real, &self.perm_real, &mut e);
            err = rms(&e, &scal);
        }
        Ok(if err.is_finite() {
            err.max(1e-10)
        } else {
            f64::INFINITY
        })
    }

    /// Takes the step: x ← x + z₃, and keeps the collocation polynomial for starting values
    /// and [`Self::interpolate`].
    fn accept(&mut self, h: f64, z: &[SVector<f64, N>; 3]) {
        self.stats.accepted += 1;
        self.x += z[2];
        let c0 = (z[1] - z[2]) * C2M1.recip();
        let ak = (z[0] - z[1]) * C1MC2.recip();
        let acont3 = (ak - z[0] * C1.recip()) * C2.recip();
        let c1 = (ak - c0) * C1M1.recip();
        let c2 = c1 - acont3;
        self.cont = [c0, c1, c2];
        self.h_old = h;
        self.have_cont = true;
    }
}

fn rms<const N: usize>(e: &SVector<f64, N>, scal: &SVector<f64, N>) -> f64 {
    let mut acc = 0.0;
    for i in 0..N {
        let v = e[i] / scal[i];
        acc += v * v;
    }
    (acc / N as f64).sqrt()
}

/// A scalar of the LU routines (f64 or Complex<f64>).
trait Field:
    nalgebra::Scalar + Copy + std::ops::Sub<Output = Self> + std::ops::Mul<Output = Self>
{
    fn modulus(self) -> f64;
    fn recip(self) -> Self;
    fn is_zero(self) -> bool;
}

impl Field for f64 {
    fn modulus(self) -> f64 {
        self.abs()
    }
    fn recip(self) -> Self {
        1.0 / self
    }
    fn is_zero(self) -> bool {
        self == 0.0
    }
}

impl Field for Complex<f64> {
    fn modulus(self) -> f64 {
        self.re.abs() + self.im.abs()
    }
    fn recip(self) -> Self {
        self.inv()
    }
    fn is_zero(self) -> bool {
        self.re == 0.0 && self.im == 0.0
    }
}

/// LU with partial pivoting in place (row interchanges in `perm`; L unit lower, U upper with
/// its diagonal stored inverted).
/// False if the matrix is singular.
fn lu_in_place<T: Field, const N: usize>(a: &mut SMatrix<T, N, N>, perm: &mut [usize; N]) -> bool {
    for k in 0..N {
        let mut p = k;
        let mut best = a[(k, k)].modulus();
        for i in k + 1..N {
            let m = a[(i, k)].modulus();
            if m > best {
                best = m;
                p = i;
            }
        }
        perm[k] = p;
        if best.is_nan() || best <= 0.0 || a[(p, k)].is_zero() {
            return false;
        }
        if p != k {
            a.swap_rows(p, k);
        }
        let inv = a[(k, k)].recip();
        // The diagonal keeps 1/u_kk, so that a solve only multiplies.
        a[(k, k)] = inv;
        for i in k + 1..N {
            a[(i, k)] = a[(i, k)] * inv;
        }
        // Column by column (the storage order): a_ij −= l_ik u_kj.
        for j in k + 1..N {
            let ukj = a[(k, j)];
            for i in k + 1..N {
                a[(i, j)] = a[(i, j)] - a[(i, k)] * ukj;
            }
        }
    }
    true
}

/// Solves (LU) x = b in place with the factors and interchanges of [`lu_in_place`].
fn lu_solve<T: Field, const N: usize>(
    lu: &SMatrix<T, N, N>,
    perm: &[usize; N],
    b: &mut SVector<T, N>,
) {
    for (k, &p) in perm.iter().enumerate() {
        if p != k {
            b.swap_rows(p, k);
        }
    }
    // Column-oriented substitutions (the storage order).
    for j in 0..N {
        let bj = b[j];
        for i in j + 1..N {
            b[i] = b[i] - lu[(i, j)] * bj;
        }
    }
    for j in (0..N).rev() {
        let bj = b[j] * lu[(j, j)];
        b[j] = bj;
        for i in 0..j {
            b[i] = b[i] - lu[(i, j)] * bj;
        }
    }
}

/// [`lu_solve`] for complex factors and right-hand side stored as real and imaginary parts:
/// (re + i·im) x = b with b = b_re + i·b_im, in place.
fn lu_solve_split<const N: usize>(
    (lu_re, lu_im): (&SMatrix<f64, N, N>, &SMatrix<f64, N, N>),
    perm: &[usize; N],
    (b_re, b_im): (&mut SVector<f64, N>, &mut SVector<f64, N>),
) {
    for (k, &p) in perm.iter().enumerate() {
        if p != k {
            b_re.swap_rows(p, k);
            b_im.swap_rows(p, k);
        }
    }
    for j in 0..N {
        let (br, bi) = (b_re[j], b_im[j]);
        for i in j + 1..N {
            let (lr, li) = (lu_re[(i, j)], lu_im[(i, j)]);
            b_re[i] -= lr * br - li * bi;
            b_im[i] -= lr * bi + li * br;
        }
    }
    for j in (0..N).rev() {
        let (dr, di) = (lu_re[(j, j)], lu_im[(j, j)]);
        let (br, bi) = (b_re[j] * dr - b_im[j] * di, b_re[j] * di + b_im[j] * dr);
        b_re[j] = br;
        b_im[j] = bi;
        for i in 0..j {
            let (ur, ui) = (lu_re[(i, j)], lu_im[(i, j)]);
            b_re[i] -= ur * br - ui * bi;
            b_im[i] -= ur * bi + ui * br;
        }
    }
}

#[cfg(test)]
#[allow(
    clippy::unwrap_used,
    clippy::unnecessary_wraps,
    reason = "tests: a panic is the failure report; the integrators take fallible derivatives"
)]
mod tests {
    use super::super::Dopri5;
    use super::*;
    use nalgebra::{Vector1, Vector2, Vector3};

    /// Harmonic oscillator ẍ = −x: x(t) = cos t, ẋ = −sin t from (1, 0).
    fn oscillator(_t: f64, x: &Vector2<f64>) -> Result<Vector2<f64>, DynamicsError> {
        Ok(Vector2::new(x[1], -x[0]))
    }

    /// ẏ = y cos t, y(0) = 1: y(t) = exp(sin t) (time-varying).
    #[allow(
        clippy::trivially_copy_pass_by_ref,
        reason = "the integrators' derivative signature takes the state by reference"
    )]
    fn periodic_growth(t: f64, y: &Vector1<f64>) -> Result<Vector1<f64>, DynamicsError> {
        Ok(Vector1::new(y[0] * t.cos()))
    }

    /// Robertson's chemical kinetics (Hairer & Wanner II, §IV.1), stiff over 1e11 s.
    fn robertson(_t: f64, y: &Vector3<f64>) -> Result<Vector3<f64>, DynamicsError> {
        let (a, b, c) = (0.04 * y[0], 1e4 * y[1] * y[2], 3e7 * y[1] * y[1]);
        Ok(Vector3::new(-a + b, a - b - c, c))
    }

    /// `n` fixed Radau IIA steps of size `h` from (0, x0), Newton solved to round-off with a
    /// fresh Jacobian every step: the method itself, without error control.
    fn fixed_steps<const N: usize, F>(mut f: F, x0: SVector<f64, N>, h: f64, n: usize) -> Radau5<N>
    where
        F: FnMut(f64, &SVector<f64, N>) -> Result<SVector<f64, N>, DynamicsError>,
    {
        let mut r = Radau5::new(AdaptiveConfig::default(), 0.0, x0);
        let ones = SVector::<f64, N>::repeat(1.0);
        for _ in 0..n {
            let y0 = f(r.t, &r.x).unwrap();
            r.jacobian(&mut f, &y0).unwrap();
            r.factorize(h).unwrap();
            let Newton::Converged { z, .. } = r.newton(&mut f, h, &ones, 1e-13).unwrap() else {
                panic!("Newton failed at t = {}", r.t);
            };
            r.accept(h, &z);
            r.t += h;
            r.first = false;
        }
        r
    }

    #[test]
    fn radau_iia_converges_with_order_5_at_fixed_steps() {
        // Radau IIA with 3 stages has classical order 2s − 1 = 5: halving h divides the global
        // error by 2⁵ = 32, on an autonomous and on a time-varying problem.
        let osc = |h: f64| {
            let n = (1.0 / h).round() as usize;
            let r = fixed_steps(oscillator, Vector2::new(1.0, 0.0), h, n);
            (r.state() - Vector2::new(1f64.cos(), -1f64.sin())).norm()
        };
        let growth = |h: f64| {
            let n = (10.0 / h).round() as usize;
            let r = fixed_steps(periodic_growth, Vector1::new(1.0), h, n);
            (r.state()[0] - 10f64.sin().exp()).abs()
        };
        for (name, err, h) in [
            ("oscillator", &osc as &dyn Fn(f64) -> f64, 0.1),
            ("y' = y cos t", &growth, 0.2),
        ] {
            let (e1, e2, e3) = (err(h), err(h / 2.0), err(h / 4.0));
            for r in [e1 / e2, e2 / e3] {
                assert!(
                    (26.0..38.0).contains(&r),
                    "{name}: ratio {r} ({e1:e}, {e2:e}, {e3:e})"
                );
            }
        }
    }

    #[test]
    fn the_collocation_polynomial_is_accurate_to_the_stage_order_inside_a_step() {
        // Radau5::interpolate is the collocation polynomial, of stage order 3: its error inside
        // one step is O(h⁴), so halving h divides it by ≈ 16.
        let mid_error = |h: f64| {
            let r = fixed_steps(oscillator, Vector2::new(1.0, 0.0), h, 1);
            let t = 0.37 * h;
            let x = r.interpolate(t).unwrap();
            (x - Vector2::new(t.cos(), -t.sin())).norm()
        };
        let (e1, e2) = (mid_error(0.2), mid_error(0.1));
        assert!((12.0..40.0).contains(&(e1 / e2)), "{e1:e} / {e2:e}");
        // At the end point it is the step's result itself.
        let r = fixed_steps(oscillator, Vector2::new(1.0, 0.0), 0.1, 1);
        assert_eq!(r.interpolate(0.1), Some(*r.state()));
        assert_eq!(r.interpolate(0.25), None);
    }

    #[test]
    fn robertson_matches_the_ivp_test_set_reference_at_1e11_s() {
        // Reference: the Test Set for IVP Solvers (Mazzia & Magherini, Bari), problem ROBER,
        // y(1e11) = [0.2083340149701255e-7, 0.8333360770334713e-13, 0.9999999791665050].
        let cfg = AdaptiveConfig {
            rtol: 1e-10,
            atol: 1e-20,
            h_init: 1e-6,
            h_min: 1e-14,
            h_max: 1e11,
            max_steps: 100_000,
        };
        let mut s = Radau5::new(cfg, 0.0, Vector3::new(1.0, 0.0, 0.0));
        s.advance_to(robertson, 1e11).unwrap();
        let reference = [
            0.208_334_014_970_125_5e-7,
            0.833_336_077_033_471_3e-13,
            0.999_999_979_166_505,
        ];
        for (i, r) in reference.iter().enumerate() {
            let rel = (s.state()[i] - r).abs() / r;
            assert!(
                rel < 1e-6,
                "y{}: {:e} vs {r:e} (rel {rel:e})",
                i + 1,
                s.state()[i]
            );
        }
        // Stiffness handled: the fast rate (≈ 1e4 s⁻¹ at the start) would hold an explicit
        // method to steps of ≈ 1e-4 s, 1e15 of them; Radau's grow with the solution's time scale.
        assert!(s.stats().accepted < 20_000, "{:?}", s.stats());
    }

    #[test]
    fn radau_takes_accuracy_sized_steps_where_dopri5_is_stability_limited() {
        // ẋ = −3e4 (x − cos t): the fast pole of the paper's attitude loop. After the transient
        // x = (λ² cos t + λ sin t)/(λ² + 1).
        let lam = 3.0e4;
        let f = |t: f64, x: &Vector1<f64>| Ok(Vector1::new(-lam * (x[0] - t.cos())));
        let cfg = AdaptiveConfig {
            rtol: 1e-9,
            atol: 1e-12,
            ..AdaptiveConfig::default()
        };
        let mut r = Radau5::new(cfg, 0.0, Vector1::new(1.0));
        r.advance_to(f, 2.0).unwrap();
        let mut d = Dopri5::new(cfg, 0.0, Vector1::new(1.0));
        d.advance_to(f, 2.0).unwrap();
        let exact = (lam * lam * 2.0f64.cos() + lam * 2.0f64.sin()) / (lam * lam + 1.0);
        assert!(
            (r.state()[0] - exact).abs() < 1e-9,
            "{}",
            r.state()[0] - exact
        );
        assert!((r.state()[0] - d.state()[0]).abs() < 1e-9);
        assert!(
            100 * r.stats().accepted < d.stats().accepted,
            "radau {:?} dopri5 {:?}",
            r.stats(),
            d.stats()
        );
    }

    #[test]
    fn equal_landings_reuse_one_jacobian_and_one_factorisation() {
        // A linear problem: Newton converges at once, so the Jacobian is never formed again,
        // and steps of one size (the landing interval) keep one factorisation.
        let cfg = AdaptiveConfig {
            rtol: 1e-9,
            atol: 1e-12,
            h_init: 1e-3,
            h_max: 1e-3,
            ..AdaptiveConfig::default()
        };
        let mut s = Radau5::new(cfg, 0.0, Vector2::new(1.0, 0.0));
        for k in 1..=1000 {
            s.advance_to(oscillator, f64::from(k) * 1e-3).unwrap();
        }
        let st = s.stats();
        assert_eq!(st.accepted, 1000, "{st:?}");
        assert_eq!((st.jacobians, st.factorizations), (1, 1), "{st:?}");
        assert!((s.state() - Vector2::new(1f64.cos(), -1f64.sin())).norm() < 1e-9);
    }

    #[test]
    fn radau_rejects_backwards_targets_and_propagates_derivative_errors() {
        let mut s = Radau5::new(AdaptiveConfig::default(), 1.0, Vector2::new(1.0, 0.0));
        assert!(s.advance_to(oscillator, 0.5).is_err());
        assert!(s.advance_to(oscillator, f64::NAN).is_err());
        let fail = |_t: f64, _x: &Vector2<f64>| -> Result<Vector2<f64>, DynamicsError> {
            Err(DynamicsError::NonFinite { what: "state" })
        };
        let mut s = Radau5::new(AdaptiveConfig::default(), 0.0, Vector2::zeros());
        assert!(s.advance_to(fail, 1.0).is_err());
    }

    #[test]
    fn the_lu_solves_agree_with_nalgebras() {
        let a = SMatrix::<f64, 4, 4>::from_fn(|i, j| {
            ((i * 7 + j * 3) % 5) as f64 - 1.5 + if i == j { 0.1 } else { 0.0 }
        });
        let b = SVector::<f64, 4>::new(1.0, -2.0, 0.5, 3.0);
        let mut lu = a;
        let mut perm = [0; 4];
        assert!(lu_in_place(&mut lu, &mut perm));
        let mut x = b;
        lu_solve(&lu, &perm, &mut x);
        assert!((a * x - b).norm() < 1e-12, "{}", (a * x - b).norm());
        let c = a.map(|v| Complex::new(v, 0.3 * v - 0.2));
        let bc = b.map(|v| Complex::new(v, -v));
        let mut luc = c;
        assert!(lu_in_place(&mut luc, &mut perm));
        let mut xc = bc;
        lu_solve(&luc, &perm, &mut xc);
        let expected = c.lu().solve(&bc).unwrap();
        assert!((xc - expected).norm() < 1e-12);
        let (mut re, mut im) = (bc.map(|v| v.re), bc.map(|v| v.im));
        lu_solve_split(
            (&luc.map(|v| v.re), &luc.map(|v| v.im)),
            &perm,
            (&mut re, &mut im),
        );
        let split = re.zip_map(&im, Complex::new);
        assert!((split - expected).norm() < 1e-12);
        assert!(!lu_in_place(&mut SMatrix::<f64, 4, 4>::zeros(), &mut perm));
    }
}
