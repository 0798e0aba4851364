//! ODE integrators: fixed-step classical Runge–Kutta 4, an adaptive Dormand–Prince 5(4)
//! stepper with error control, and the stiff Radau IIA order-5 stepper [`Radau5`] (implicit,
//! after Hairer & Wanner's RADAU5), with [`Adaptive`] choosing between the two adaptive ones by
//! [`Method`].
//!
//! Both take the derivative as a closure `f(t, x) -> Result<ẋ, DynamicsError>`, so a control law
//! can be evaluated *inside* the derivative (continuous-time control), which is how the paper's
//! stiff Table-1 loop is reproduced (docs/paper.md, errata). [`Dopri5::advance_to`] integrates
//! exactly to a requested time and keeps its step-size estimate across calls, so a caller can
//! sample the trajectory at fixed times and update discrete logic (a mode supervisor) between
//! samples.

use nalgebra::SVector;
use serde::{Deserialize, Serialize};

use crate::DynamicsError;

mod radau;

pub use radau::Radau5;

/// One classical RK4 step of size `dt` from (t, x).
#[inline]
pub fn rk4_step<const N: usize, F>(
    mut f: F,
    t: f64,
    x: &SVector<f64, N>,
    dt: f64,
) -> Result<SVector<f64, N>, DynamicsError>
where
    F: FnMut(f64, &SVector<f64, N>) -> Result<SVector<f64, N>, DynamicsError>,
{
    let h2 = 0.5 * dt;
    let k1 = f(t, x)?;
    let k2 = f(t + h2, &(x + k1 * h2))?;
    let k3 = f(t + h2, &(x + k2 * h2))?;
    let k4 = f(t + dt, &(x + k3 * dt))?;
    Ok(x + (k1 + (k2 + k3) * 2.0 + k4) * (dt / 6.0))
}

/// Settings of the adaptive integrator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdaptiveConfig {
    /// Relative tolerance per component.
    pub rtol: f64,
    /// Absolute tolerance per component.
    pub atol: f64,
    /// First trial step [s].
    pub h_init: f64,
    /// Smallest step allowed before giving up [s].
    pub h_min: f64,
    /// Largest step allowed [s].
    pub h_max: f64,
    /// Step budget per [`Dopri5::advance_to`] call (accepted + rejected).
    pub max_steps: usize,
}

impl Default for AdaptiveConfig {
    fn default() -> Self {
        Self {
            rtol: 1e-8,
            atol: 1e-10,
            h_init: 1e-4,
            h_min: 1e-12,
            h_max: 0.1,
            max_steps: 1_000_000,
        }
    }
}

/// Counters of the adaptive integrator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct IntegratorStats {
    /// Accepted steps.
    pub accepted: usize,
    /// Rejected steps.
    pub rejected: usize,
    /// Derivative evaluations (Jacobian columns included).
    pub evaluations: usize,
    /// Jacobians formed (by forward differences; [`Radau5`] only).
    pub jacobians: usize,
    /// Factorisations of the Newton iteration matrices ([`Radau5`] only).
    pub factorizations: usize,
}

// Dormand & Prince (1980) RK5(4)7M coefficients.
const C2: f64 = 1.0 / 5.0;
const C3: f64 = 3.0 / 10.0;
const C4: f64 = 4.0 / 5.0;
const C5: f64 = 8.0 / 9.0;
const A21: f64 = 1.0 / 5.0;
const A31: f64 = 3.0 / 40.0;
const A32: f64 = 9.0 / 40.0;
const A41: f64 = 44.0 / 45.0;
const A42: f64 = -56.0 / 15.0;
const A43: f64 = 32.0 / 9.0;
const A51: f64 = 19372.0 / 6561.0;
const A52: f64 = -25360.0 / 2187.0;
const A53: f64 = 64448.0 / 6561.0;
const A54: f64 = -212.0 / 729.0;
const A61: f64 = 9017.0 / 3168.0;
const A62: f64 = -355.0 / 33.0;
const A63: f64 = 46732.0 / 5247.0;
const A64: f64 = 49.0 / 176.0;
const A65: f64 = -5103.0 / 18656.0;
// 5th-order weights (also row 7 of A: FSAL).
const B1: f64 = 35.0 / 384.0;
const B3: f64 = 500.0 / 1113.0;
const B4: f64 = 125.0 / 192.0;
const B5: f64 = -2187.0 / 6784.0;
const B6: f64 = 11.0 / 84.0;
// Error weights: 5th-order minus 4th-order weights.
const E1: f64 = 71.0 / 57600.0;
const E3: f64 = -71.0 / 16695.0;
const E4: f64 = 71.0 / 1920.0;
const E5: f64 = -17253.0 / 339_200.0;
const E6: f64 = 22.0 / 525.0;
const E7: f64 = -1.0 / 40.0;

/// Adaptive Dormand–Prince 5(4) stepper (local extrapolation, FSAL, PI step-size control).
#[derive(Debug, Clone)]
pub struct Dopri5<const N: usize> {
    config: AdaptiveConfig,
    t: f64,
    x: SVector<f64, N>,
    h: f64,
    err_prev: f64,
    stats: IntegratorStats,
}

impl<const N: usize> Dopri5<N> {
    /// A stepper at (t0, x0).
    pub fn new(config: AdaptiveConfig, t0: f64, x0: SVector<f64, N>) -> Self {
        Self {
            config,
            t: t0,
            x: x0,
            h: config.h_init,
            err_prev: 1e-4,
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

    /// Replaces the state (e.g. after a discrete event); time and step estimate are kept.
    pub fn set_state(&mut self, x: SVector<f64, N>) {
        self.x = x;
    }

    /// Counters since construction.
    pub fn stats(&self) -> IntegratorStats {
        self.stats
    }

    /// The step size the controller proposes next [s].
    pub fn step_size(&self) -> f64 {
        self.h
    }

    /// Integrates from the current time exactly to `t_target` (≥ current time), with the
    /// derivative `f`. The first stage is evaluated afresh at each call, so `f` may differ from
    /// call to call (a discrete mode may change between samples).
    pub fn advance_to<F>(&mut self, mut f: F, t_target: f64) -> Result<(), DynamicsError>
    where
        F: FnMut(f64, &SVector<f64, N>) -> Result<SVector<f64, N>, DynamicsError>,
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
        let mut k1 = f(self.t, &self.x)?;
        self.stats.evaluations += 1;
        let mut steps = 0usize;
        // A step ending within this fraction of the target lands on it exactly.
        let snap = 1e-12 * span.max(self.t.abs()).max(1.0);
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
            let mut h = self.h.clamp(cfg.h_min, cfg.h_max);
            let last = h >= remaining - snap;
            if last {
                h = remaining;
            }
            let (t, x) = (self.t, self.x);
            let k2 = f(t + C2 * h, &(x + k1 * (A21 * h)))?;
            let k3 = f(t + C3 * h, &(x + (k1 * A31 + k2 * A32) * h))?;
            let k4 = f(t + C4 * h, &(x + (k1 * A41 + k2 * A42 + k3 * A43) * h))?;
            let k5 = f(
                t + C5 * h,
                &(x + (k1 * A51 + k2 * A52 + k3 * A53 + k4 * A54) * h),
            )?;
            let k6 = f(
                t + h,
                &(x + (k1 * A61 + k2 * A62 + k3 * A63 + k4 * A64 + k5 * A65) * h),
            )?;
            let x_new = x + (k1 * B1 + k3 * B3 + k4 * B4 + k5 * B5 + k6 * B6) * h;
            let k7 = f(t + h, &x_new)?;
            self.stats.evaluations += 6;
            let err_vec = (k1 * E1 + k3 * E3 + k4 * E4 + k5 * E5 + k6 * E6 + k7 * E7) * h;
            let mut acc = 0.0;
            for i in 0..N {
                let sc = cfg.atol + cfg.rtol * x[i].abs().max(x_new[i].abs());
                let e = err_vec[i] / sc;
                acc += e * e;
            }
            let err = (acc / N as f64).sqrt();
            if !err.is_finite() {
                // Treat as a hard rejection.
                self.stats.rejected += 1;
                self.h = h * 0.1;
                if self.h < cfg.h_min {
                    return Err(DynamicsError::StepSizeUnderflow {
                        t: self.t,
                        h_min: cfg.h_min,
                    });
                }
                continue;
            }
            if err <= 1.0 {
                // PI controller (Hairer, Nørsett & Wanner II, IV.2): α = 0.7/5, β = 0.4/5.
                let fac = if err == 0.0 {
                    5.0
                } else {
                    (0.9 * err.powf(-0.14) * self.err_prev.powf(0.08)).clamp(0.2, 5.0)
                };
                self.err_prev = err.max(1e-4);
                self.stats.accepted += 1;
                self.t = if last { t_target } else { t + h };
                self.x = x_new;
                k1 = k7;
                // Keep the unclipped proposal when the last step was shortened to hit the target.
                let base = if last { self.h.max(h) } else { h };
                self.h = (base * fac).min(cfg.h_max);
                if last {
                    return Ok(());
                }
            } else {
                self.stats.rejected += 1;
                let fac = (0.9 * err.powf(-0.2)).clamp(0.1, 1.0);
                self.h = h * fac;
                if self.h < cfg.h_min {
                    return Err(DynamicsError::StepSizeUnderflow {
                        t: self.t,
                        h_min: cfg.h_min,
                    });
                }
            }
        }
    }
}

/// Which adaptive integrator integrates a continuous-time loop (config `sim.integrator`:
/// `"radau5"` or `"dopri5"`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// [`Radau5`]: implicit Radau IIA of order 5, for stiff loops (the default: the paper's
    /// Table-1 loop is stiff).
    #[default]
    Radau5,
    /// [`Dopri5`]: explicit Dormand–Prince 5(4), stability-limited on stiff loops.
    Dopri5,
}

impl Method {
    /// Every method, in the order of [`Method::as_str`]'s names.
    pub const ALL: [Method; 2] = [Method::Radau5, Method::Dopri5];

    /// The method's name in configuration files: `"radau5"` or `"dopri5"`.
    pub fn as_str(self) -> &'static str {
        match self {
            Method::Radau5 => "radau5",
            Method::Dopri5 => "dopri5",
        }
    }

    /// The method called `name` ([`Method::as_str`]), if any.
    pub fn from_name(name: &str) -> Option<Method> {
        Method::ALL.into_iter().find(|m| m.as_str() == name)
    }
}

/// An adaptive stepper of either [`Method`], with the interface both share: land exactly on a
/// requested time, keep the step-size estimate (and, for Radau, the Jacobian) across calls.
#[derive(Debug, Clone)]
pub enum Adaptive<const N: usize> {
    /// The implicit stiff stepper.
    Radau5(Radau5<N>),
    /// The explicit stepper.
    Dopri5(Dopri5<N>),
}

impl<const N: usize> Adaptive<N> {
    /// A stepper of `method` at (t0, x0).
    pub fn new(method: Method, config: AdaptiveConfig, t0: f64, x0: SVector<f64, N>) -> Self {
        match method {
            Method::Radau5 => Adaptive::Radau5(Radau5::new(config, t0, x0)),
            Method::Dopri5 => Adaptive::Dopri5(Dopri5::new(config, t0, x0)),
        }
    }

    /// The method.
    pub fn method(&self) -> Method {
        match self {
            Adaptive::Radau5(_) => Method::Radau5,
            Adaptive::Dopri5(_) => Method::Dopri5,
        }
    }

    /// Current time [s].
    pub fn t(&self) -> f64 {
        match self {
            Adaptive::Radau5(s) => s.t(),
            Adaptive::Dopri5(s) => s.t(),
        }
    }

    /// Current state.
    pub fn state(&self) -> &SVector<f64, N> {
        match self {
            Adaptive::Radau5(s) => s.state(),
            Adaptive::Dopri5(s) => s.state(),
        }
    }

    /// Counters since construction.
    pub fn stats(&self) -> IntegratorStats {
        match self {
            Adaptive::Radau5(s) => s.stats(),
            Adaptive::Dopri5(s) => s.stats(),
        }
    }

    /// Integrates exactly to `t_target` ([`Radau5::advance_to`], [`Dopri5::advance_to`]).
    pub fn advance_to<F>(&mut self, f: F, t_target: f64) -> Result<(), DynamicsError>
    where
        F: FnMut(f64, &SVector<f64, N>) -> Result<SVector<f64, N>, DynamicsError>,
    {
        match self {
            Adaptive::Radau5(s) => s.advance_to(f, t_target),
            Adaptive::Dopri5(s) => s.advance_to(f, t_target),
        }
    }

    /// Integrates exactly to `t_target`, calling `each_step` with the time reached and the
    /// stepper's interpolant after every accepted step of [`Radau5`] (its collocation
    /// polynomial over that step, [`Radau5::interpolate`]), or once at `t_target` for
    /// [`Dopri5`] (which has no dense output here: only the end point).
    pub fn advance_to_observed<F, G>(
        &mut self,
        f: F,
        t_target: f64,
        mut each_step: G,
    ) -> Result<(), DynamicsError>
    where
        F: FnMut(f64, &SVector<f64, N>) -> Result<SVector<f64, N>, DynamicsError>,
        G: FnMut(f64, &dyn Fn(f64) -> Option<SVector<f64, N>>),
    {
        match self {
            Adaptive::Radau5(s) => s.advance_to_observed(f, t_target, |r| {
                each_step(r.t(), &|t| r.interpolate(t));
            }),
            #[expect(
                clippy::float_cmp,
                reason = "only the end point itself is known without dense output"
            )]
            Adaptive::Dopri5(s) => {
                s.advance_to(f, t_target)?;
                let (t_end, x) = (s.t(), *s.state());
                each_step(t_end, &|t| (t == t_end).then_some(x));
                Ok(())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;

    /// Harmonic oscillator ẍ = −x: x(t) = cos t, ẋ = −sin t from (1, 0).
    #[allow(
        clippy::unnecessary_wraps,
        reason = "the integrators take fallible derivatives"
    )]
    fn oscillator(_t: f64, x: &Vector2<f64>) -> Result<Vector2<f64>, DynamicsError> {
        Ok(Vector2::new(x[1], -x[0]))
    }

    fn rk4_error(dt: f64) -> f64 {
        let n = (1.0 / dt).round() as usize;
        let mut x = Vector2::new(1.0, 0.0);
        let mut t = 0.0;
        for _ in 0..n {
            x = rk4_step(oscillator, t, &x, dt).unwrap();
            t += dt;
        }
        (x - Vector2::new(t.cos(), -t.sin())).norm()
    }

    #[test]
    fn rk4_is_fourth_order() {
        let e1 = rk4_error(0.1);
        let e2 = rk4_error(0.05);
        let e3 = rk4_error(0.025);
        let r1 = e1 / e2;
        let r2 = e2 / e3;
        assert!((r1 - 16.0).abs() < 1.0, "ratio {r1}");
        assert!((r2 - 16.0).abs() < 1.0, "ratio {r2}");
    }

    #[test]
    fn both_methods_meet_their_tolerance_on_the_oscillator_landing_on_every_sample() {
        for method in Method::ALL {
            for rtol in [1e-6, 1e-9] {
                let cfg = AdaptiveConfig {
                    rtol,
                    atol: rtol * 1e-2,
                    ..AdaptiveConfig::default()
                };
                let mut s = Adaptive::new(method, cfg, 0.0, Vector2::new(1.0, 0.0));
                let mut worst = 0.0f64;
                for k in 1..=100 {
                    let t = f64::from(k) * 0.1;
                    s.advance_to(oscillator, t).unwrap();
                    assert_eq!(s.t(), t);
                    worst = worst.max((s.state() - Vector2::new(t.cos(), -t.sin())).norm());
                }
                // Global error over 10 s (≈ 1.6 periods) within a small multiple of the
                // tolerance.
                assert!(worst < 50.0 * rtol, "{method:?} rtol {rtol}: error {worst}");
                assert!(worst > 0.0);
            }
        }
    }

    #[test]
    fn dopri5_handles_a_stiff_linear_decay() {
        // ẋ = −3e4 (x − cos t): the fast pole of the paper's attitude loop. Solution tends to
        // cos t with lag ≈ sin t / 3e4.
        let lam = 3.0e4;
        let f = |t: f64, x: &nalgebra::Vector1<f64>| {
            Ok(nalgebra::Vector1::new(-lam * (x[0] - t.cos())))
        };
        let mut s = Dopri5::new(AdaptiveConfig::default(), 0.0, nalgebra::Vector1::new(1.0));
        s.advance_to(f, 2.0).unwrap();
        let exact_asym = (lam * lam * 2.0f64.cos() + lam * 2.0f64.sin()) / (lam * lam + 1.0);
        assert!((s.state()[0] - exact_asym).abs() < 1e-7);
        // Stability-limited: step sizes near 3.3 / λ ≈ 1.1e-4 s, so O(2e4) steps, not millions.
        assert!(s.stats().accepted < 40_000, "{:?}", s.stats());
    }

    #[test]
    fn dopri5_rejects_backwards_targets() {
        let mut s = Dopri5::new(AdaptiveConfig::default(), 1.0, Vector2::new(1.0, 0.0));
        assert!(s.advance_to(oscillator, 0.5).is_err());
        assert!(s.advance_to(oscillator, f64::NAN).is_err());
    }

    #[test]
    fn derivative_errors_propagate() {
        let f = |_t: f64, _x: &Vector2<f64>| -> Result<Vector2<f64>, DynamicsError> {
            Err(DynamicsError::NonFinite { what: "state" })
        };
        assert!(rk4_step(f, 0.0, &Vector2::zeros(), 0.1).is_err());
        let mut s = Dopri5::new(AdaptiveConfig::default(), 0.0, Vector2::zeros());
        assert!(s.advance_to(f, 1.0).is_err());
    }
}
