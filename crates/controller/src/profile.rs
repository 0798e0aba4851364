//! The two controller profiles (docs/paper.md, errata).
//!
//! # Paper profile
//!
//! Table 1's gains (K = 180 I₃, B = 240 I₃, α = β = 4), mode 2 by continuous-time LQR with
//! Q = I₁₂, R = I₄ on the hover linearization (pinned), ideal actuators, no ground. The control
//! law is evaluated continuously inside the adaptive integrator ([`crate::scenario`]): linearized
//! about hover, each attitude axis is J ë + B ė + K e = 0 with roots
//! s ≈ −B/J ≈ −3·10⁴ s⁻¹ and s ≈ −K/B = −0.75 s⁻¹. The fast root makes any zero-order hold with
//! Ts ≳ 2J/B ≈ 65 µs unstable: at Ts = 1 ms the rate loop's discrete pole is 1 − Ts B/J ≈ −29
//! ([`sampled_closed_loop`] confirms |λ| ≫ 1; a test simulates the divergence).
//!
//! # Flight profile — derivation of the gains
//!
//! 200 Hz zero-order hold (Ts = 5 ms), rotor limits, first-order motor lag τ = 20 ms. Lemma 1 and
//! Lemma 2 keep their structure; only the gains change.
//!
//! * **Attitude (Lemma 1).** About hover L_ib = I + O(ξ), so each axis i is
//!   Jᵢ ëᵢ = −Kᵢ eᵢ − Bᵢ ėᵢ. With Kᵢ = Jᵢ ωᵢ², Bᵢ = 2 ζ Jᵢ ωᵢ the continuous poles are
//!   ωᵢ (−ζ ± j√(1 − ζ²)). Defaults ω = [18, 18, 6] rad/s, ζ = 0.8 — K, B diagonal, symmetric
//!   positive definite, so Lemma 1 still holds. Sampled: |s| Ts = 0.09 ≪ 1, the ZOH adds a phase
//!   lag of about ω Ts / 2 ≈ 2.6° at ω = 18 rad/s, far from the Nyquist limit π/Ts = 628 rad/s.
//!   With the motor lag the axis is τ J s³ + J s² + B s + K, Hurwitz iff B > τ K, i.e.
//!   ω < 2ζ/τ = 80 rad/s; 18 rad/s leaves a factor 4.
//! * **Altitude (Lemma 2).** α = β = 4 (Table 1) already gives z̈ + 4ż + 4z = 0, a double pole at
//!   −2 s⁻¹: |s| Ts = 0.01, unchanged.
//! * **Mode 2.** Discrete-time LQR (DARE) on the ZOH-sampled linearization (Φ = e^{A Ts},
//!   Γ = ∫₀^Ts e^{As} ds B) with Bryson weights Q = diag(1/x_maxᵢ²), R = diag(1/u_maxⱼ²)
//!   ([`FlightDesign::default`]), so the attitude loop it implies stays slow compared with the
//!   motor lag it does not model.
//! * **Verification.** [`flight_config`] builds the sampled closed loop of the *linearized plant
//!   with motor lag* under each law ([`sampled_closed_loop`]: the augmented continuous model
//!   [[A, B], [0, −I/τ]] discretized with a ZOH, optionally with a one-sample computation delay)
//!   and refuses the design unless every eigenvalue is inside the unit circle (mode 1 on its
//!   attitude/altitude states, where x, y are not fed back; mode 2 on all states).
//!
//! Rotor limits enter through the allocator's priorities and the altitude guards at
//! [4bΩ_min², 4bΩ_max²]; mode 2's horizontal error is clamped to ±2 m so a far setpoint does not
//! ask for a tilt outside the linear region.

use nalgebra::{Complex, DMatrix, SMatrix, Vector3};
use quadd_dynamics::Params;
use quadd_dynamics::linearize::hover_linearization;
use quadd_dynamics::state;

use crate::ControllerError;
use crate::altitude::{AltitudeGuards, AltitudeLaw};
use crate::attitude::AttitudeLaw;
use crate::controller::ControllerConfig;
use crate::linalg;
use crate::lqr::dyn_of;
use crate::mode2::{self, Gain, LinearFeedback};
use crate::supervisor::{Region, SupervisorConfig, SwitchPolicy};

/// Which profile (docs/paper.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Profile {
    /// Table 1 gains, continuous-time control, ideal actuators.
    Paper,
    /// 200 Hz zero-order hold, rotor limits, discrete-stable gains.
    Flight,
}

/// The paper profile's supervisor: `policy` with a convergence region (|ξ| ≤ 0.01 rad,
/// |ω| ≤ 0.05 rad/s, |z − z_d| ≤ 0.05 m, |ż| ≤ 0.05 m/s, dwell 0.5 s), fall-back outside
/// (0.5 rad, 3 rad/s, 2 m, 2 m/s), and the paper's hard switch (`blend_s` 0: from the switch on
/// the command is mode 2's, μ = −K(ζ − ζ_d)). Bumpless transfer is an option (`blend_s` > 0),
/// never the paper profile's default (`docs/paper.md`).
pub fn paper_supervisor(policy: SwitchPolicy) -> SupervisorConfig {
    SupervisorConfig {
        policy,
        enter: Region {
            attitude_rad: 0.01,
            rate_rad_s: 0.05,
            altitude_m: 0.05,
            climb_m_s: 0.05,
        },
        dwell_s: 0.5,
        exit: Some(Region {
            attitude_rad: 0.5,
            rate_rad_s: 3.0,
            altitude_m: 2.0,
            climb_m_s: 2.0,
        }),
        blend_s: 0.0,
    }
}

/// The paper profile: Table 1 gains, mode-2 LQR with Q = I₁₂, R = I₄, supervisor `policy`.
pub fn paper_config(
    params: &Params,
    policy: SwitchPolicy,
) -> Result<ControllerConfig, ControllerError> {
    let (k, _) = mode2::lqr_gain(params, &SMatrix::identity(), &SMatrix::identity())?;
    let guards = AltitudeGuards::paper(params);
    Ok(ControllerConfig {
        attitude: AttitudeLaw::paper(),
        altitude: AltitudeLaw::paper(params),
        mode2: LinearFeedback::new(k, params, &guards, f64::INFINITY)?,
        supervisor: paper_supervisor(policy),
    })
}

/// Design inputs of the flight profile (see the [module docs](self) for the derivation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlightDesign {
    /// Control period Ts \[s\] (200 Hz).
    pub sample_period_s: f64,
    /// Attitude natural frequencies ω [rad/s] per axis (roll, pitch, yaw).
    pub attitude_natural_frequency_rad_s: [f64; 3],
    /// Attitude damping ratio ζ [-].
    pub attitude_damping: f64,
    /// Lemma 2 gain α [1/s²].
    pub alpha: f64,
    /// Lemma 2 gain β [1/s].
    pub beta: f64,
    /// Bryson bounds on the state, pinned order (Q = diag(1/x_max²)) [m, m/s, rad, rad/s].
    pub state_bounds: [f64; 12],
    /// Bryson bounds on μ = [u₁ (m/s²), Mα, Mβ, Mγ (N·m)] (R = diag(1/u_max²)).
    pub input_bounds: [f64; 4],
    /// Motor time constant τ \[s\] assumed by the verification (the flight plant's).
    pub motor_time_constant_s: f64,
    /// Include a one-sample computation delay in the verification.
    pub computation_delay: bool,
    /// Mode 2 clamp on |x − x_d|, |y − y_d| \[m\].
    pub max_position_error_m: f64,
}

impl Default for FlightDesign {
    fn default() -> Self {
        Self {
            sample_period_s: 0.005,
            attitude_natural_frequency_rad_s: [18.0, 18.0, 6.0],
            attitude_damping: 0.8,
            alpha: 4.0,
            beta: 4.0,
            state_bounds: [
                1.0, 1.0, 0.5, // position
                1.0, 1.0, 1.0, // velocity
                0.15, 0.15, 0.3, // attitude
                1.5, 1.5, 1.5, // rates
            ],
            input_bounds: [2.0, 0.15, 0.15, 0.03],
            motor_time_constant_s: 0.02,
            computation_delay: true,
            max_position_error_m: 2.0,
        }
    }
}

/// The discrete closed-loop spectra that justify a flight design.
#[derive(Debug, Clone, PartialEq)]
pub struct FlightAnalysis {
    /// Eigenvalues of the sampled mode-1 loop on its attitude/altitude states.
    pub mode1_eigenvalues: Vec<Complex<f64>>,
    /// Eigenvalues of the sampled mode-2 loop on all states.
    pub mode2_eigenvalues: Vec<Complex<f64>>,
    /// max |λ| of mode 1 (< 1).
    pub mode1_spectral_radius: f64,
    /// max |λ| of mode 2 (< 1).
    pub mode2_spectral_radius: f64,
}

/// The flight plant's parameters: `base` with the design's motor time constant when `base`
/// has none.
pub fn flight_params(base: &Params, design: &FlightDesign) -> Params {
    let mut p = *base;
    if p.motor_time_constant_s == 0.0 {
        p.motor_time_constant_s = design.motor_time_constant_s;
    }
    p
}

/// The flight profile's supervisor: enter mode 2 when converged (|ξ| ≤ 0.05 rad,
/// |ω| ≤ 0.2 rad/s, |z − z_d| ≤ 0.2 m, |ż| ≤ 0.2 m/s for 0.5 s), fall back outside
/// (0.5 rad, 3 rad/s, 1.5 m, 1.5 m/s), blend 0.2 s.
pub fn flight_supervisor() -> SupervisorConfig {
    SupervisorConfig {
        policy: SwitchPolicy::WhenConverged,
        enter: Region {
            attitude_rad: 0.05,
            rate_rad_s: 0.2,
            altitude_m: 0.2,
            climb_m_s: 0.2,
        },
        dwell_s: 0.5,
        exit: Some(Region {
            attitude_rad: 0.5,
            rate_rad_s: 3.0,
            altitude_m: 1.5,
            climb_m_s: 1.5,
        }),
        blend_s: 0.2,
    }
}

/// Builds and verifies the flight profile for `params` (see the [module docs](self)).
/// Errors with [`ControllerError::Unstable`] if a sampled closed loop is not Schur stable.
pub fn flight_config(
    params: &Params,
    design: &FlightDesign,
) -> Result<(ControllerConfig, FlightAnalysis), ControllerError> {
    let ts = design.sample_period_s;
    let zeta = design.attitude_damping;
    if !(zeta.is_finite() && zeta > 0.0) {
        return Err(ControllerError::Invalid {
            what: "flight attitude_damping",
            why: "must be finite and > 0",
        });
    }
    let j = params.inertia();
    let w = Vector3::from(design.attitude_natural_frequency_rad_s);
    let k = j.component_mul(&w).component_mul(&w);
    let b = j.component_mul(&w) * (2.0 * zeta);
    let attitude = AttitudeLaw::diagonal(k.into(), b.into())?;
    let guards = AltitudeGuards::rotor_limited(params);
    let altitude = AltitudeLaw::new(design.alpha, design.beta, params, guards)?;
    let bounds_ok = design
        .state_bounds
        .iter()
        .chain(design.input_bounds.iter())
        .all(|v| v.is_finite() && *v > 0.0);
    if !bounds_ok {
        return Err(ControllerError::Invalid {
            what: "flight Bryson bounds",
            why: "must be finite and > 0",
        });
    }
    let q = SMatrix::<f64, 12, 12>::from_diagonal(&SMatrix::<f64, 12, 1>::from_iterator(
        design.state_bounds.iter().map(|v| 1.0 / (v * v)),
    ));
    let r = SMatrix::<f64, 4, 4>::from_diagonal(&SMatrix::<f64, 4, 1>::from_iterator(
        design.input_bounds.iter().map(|v| 1.0 / (v * v)),
    ));
    let (k2, _) = mode2::dlqr_gain(params, ts, &q, &r)?;
    let mode2 = LinearFeedback::new(k2, params, &guards, design.max_position_error_m)?;

    let tau = design.motor_time_constant_s;
    let k1 = mode1_linear_gain(&attitude, &altitude);
    let m1 = sampled_closed_loop(params, &k1, ts, tau, design.computation_delay)?;
    let m1 = remove_states(&m1, &[state::X, state::Y, state::VX, state::VY])?;
    let m2 = sampled_closed_loop(params, &k2, ts, tau, design.computation_delay)?;
    let mode1_eigenvalues = linalg::eigenvalues(&m1)?;
    let mode2_eigenvalues = linalg::eigenvalues(&m2)?;
    let radius = |ev: &[Complex<f64>]| ev.iter().map(|l| l.norm()).fold(0.0, f64::max);
    let analysis = FlightAnalysis {
        mode1_spectral_radius: radius(&mode1_eigenvalues),
        mode2_spectral_radius: radius(&mode2_eigenvalues),
        mode1_eigenvalues,
        mode2_eigenvalues,
    };
    for (what, value) in [
        ("flight mode 1 sampled loop", analysis.mode1_spectral_radius),
        ("flight mode 2 sampled loop", analysis.mode2_spectral_radius),
    ] {
        if value.is_nan() || value >= 1.0 {
            return Err(ControllerError::Unstable { what, value });
        }
    }
    Ok((
        ControllerConfig {
            attitude,
            altitude,
            mode2,
            supervisor: flight_supervisor(),
        },
        analysis,
    ))
}

/// The linearization of mode 1 (Lemma 1 + Lemma 2) about hover as μ = −K₁ ζ: with L_ib = I and
/// cos θ cos φ = 1, M = −K ξ − B ω and u = m (g + α z + β ż) ⇒ u₁ = g − u/m = −α z − β ż.
pub fn mode1_linear_gain(attitude: &AttitudeLaw, altitude: &AltitudeLaw) -> Gain {
    let mut k = Gain::zeros();
    k[(0, state::Z)] = altitude.alpha();
    k[(0, state::VZ)] = altitude.beta();
    for r in 0..3 {
        for c in 0..3 {
            k[(1 + r, state::PHI + c)] = attitude.k()[(r, c)];
            k[(1 + r, state::P + c)] = attitude.b()[(r, c)];
        }
    }
    k
}

/// The sampled closed loop of the hover linearization under μ = −K ζ, zero-order hold at `ts`
/// \[s\], with a first-order actuator lag `motor_tau_s` \[s\] on every μ component (0: none) and an
/// optional one-sample computation delay (μₖ computed from ζₖ₋₁).
///
/// State order: ζ (12), then the lagged μ (4, if τ > 0), then the held command (4, if delayed).
/// Returns the discrete transition matrix; stable iff its spectral radius is below 1.
pub fn sampled_closed_loop(
    params: &Params,
    k: &Gain,
    ts: f64,
    motor_tau_s: f64,
    delay: bool,
) -> Result<DMatrix<f64>, ControllerError> {
    if motor_tau_s.is_nan() || motor_tau_s < 0.0 {
        return Err(ControllerError::Invalid {
            what: "motor time constant",
            why: "must be >= 0",
        });
    }
    let (a, b) = hover_linearization(params);
    let (a, b) = (dyn_of(&a), dyn_of(&b));
    let (ac, bc) = if motor_tau_s > 0.0 {
        let mut ac = DMatrix::<f64>::zeros(16, 16);
        ac.view_mut((0, 0), (12, 12)).copy_from(&a);
        ac.view_mut((0, 12), (12, 4)).copy_from(&b);
        ac.view_mut((12, 12), (4, 4))
            .copy_from(&(DMatrix::<f64>::identity(4, 4) * (-1.0 / motor_tau_s)));
        let mut bc = DMatrix::<f64>::zeros(16, 4);
        bc.view_mut((12, 0), (4, 4))
            .copy_from(&(DMatrix::<f64>::identity(4, 4) * (1.0 / motor_tau_s)));
        (ac, bc)
    } else {
        (a, b)
    };
    let n = ac.nrows();
    let (phi, gamma) = linalg::zoh(&ac, &bc, ts)?;
    let mut kk = DMatrix::<f64>::zeros(4, n);
    kk.view_mut((0, 0), (4, 12)).copy_from(&dyn_of(k));
    if delay {
        let mut m = DMatrix::<f64>::zeros(n + 4, n + 4);
        m.view_mut((0, 0), (n, n)).copy_from(&phi);
        m.view_mut((0, n), (n, 4)).copy_from(&gamma);
        m.view_mut((n, 0), (4, n)).copy_from(&(-kk));
        Ok(m)
    } else {
        Ok(&phi - &gamma * kk)
    }
}

/// Deletes the rows and columns `remove` from a transition matrix, after checking that the kept
/// states do not depend on the removed ones (so the kept block's spectrum is part of the whole).
pub fn remove_states(m: &DMatrix<f64>, remove: &[usize]) -> Result<DMatrix<f64>, ControllerError> {
    let keep: Vec<usize> = (0..m.nrows()).filter(|i| !remove.contains(i)).collect();
    let scale = m.abs().max();
    for &i in &keep {
        for &j in remove {
            if m[(i, j)].abs() > 1e-12 * scale {
                return Err(ControllerError::Invalid {
                    what: "removed states",
                    why: "kept states depend on removed ones",
                });
            }
        }
    }
    Ok(DMatrix::from_fn(keep.len(), keep.len(), |r, c| {
        m[(keep[r], keep[c])]
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flight_profile_sampled_loops_are_inside_the_unit_circle() {
        let p = Params::default();
        let design = FlightDesign::default();
        let (_, an) = flight_config(&p, &design).unwrap();
        assert!(
            an.mode1_spectral_radius < 1.0,
            "{}",
            an.mode1_spectral_radius
        );
        assert!(
            an.mode2_spectral_radius < 1.0,
            "{}",
            an.mode2_spectral_radius
        );
        // 8 body states + 4 motor + 4 delay = 16 for mode 1; 12 + 4 + 4 = 20 for mode 2.
        assert_eq!(an.mode1_eigenvalues.len(), 16);
        assert_eq!(an.mode2_eigenvalues.len(), 20);
        // Without the delay, and without motor lag, it stays stable too.
        for (tau, delay) in [(0.0, false), (0.02, false), (0.0, true)] {
            let d = FlightDesign {
                motor_time_constant_s: tau,
                computation_delay: delay,
                ..design
            };
            let (_, an) = flight_config(&p, &d).unwrap();
            assert!(an.mode1_spectral_radius < 1.0 && an.mode2_spectral_radius < 1.0);
        }
    }

    #[test]
    fn paper_gains_under_a_1_khz_hold_are_unstable() {
        let p = Params::default();
        let cfg = paper_config(&p, SwitchPolicy::Never).unwrap();
        let k1 = mode1_linear_gain(&cfg.attitude, &cfg.altitude);
        let m = sampled_closed_loop(&p, &k1, 1e-3, 0.0, false).unwrap();
        let m = remove_states(&m, &[state::X, state::Y, state::VX, state::VY]).unwrap();
        let rho = linalg::spectral_radius(&m).unwrap();
        // Rate loop pole ≈ 1 − Ts B / J (exactly e^{…} terms aside): |λ| ≈ 29 for Jβ.
        assert!(rho > 20.0, "{rho}");
        // The same structure with the flight design is refused if pushed past Nyquist.
        let bad = FlightDesign {
            attitude_natural_frequency_rad_s: [400.0, 400.0, 400.0],
            ..FlightDesign::default()
        };
        let res = flight_config(&p, &bad);
        assert!(
            matches!(res, Err(ControllerError::Unstable { .. })),
            "{res:?}"
        );
    }

    #[test]
    fn mode1_linear_gain_matches_the_laws_near_hover() {
        // The linear gain must predict the nonlinear laws for tiny deviations.
        let p = Params::default();
        let cfg = paper_config(&p, SwitchPolicy::Never).unwrap();
        let k1 = mode1_linear_gain(&cfg.attitude, &cfg.altitude);
        let mut x = quadd_dynamics::State::zeros();
        x[state::Z] = 1e-6;
        x[state::VZ] = -2e-6;
        x[state::PHI] = 1e-6;
        x[state::Q] = 3e-6;
        x[state::PSI] = -1e-6;
        let mu = -(k1 * x);
        let m = cfg.attitude.update(&x, &Vector3::zeros()).unwrap();
        let u = cfg.altitude.update(&x, 0.0).unwrap();
        let u1 = p.g - u / p.m;
        assert!((u1 - mu[0]).abs() < 1e-9);
        assert!((m - Vector3::new(mu[1], mu[2], mu[3])).norm() < 1e-9);
    }
}
