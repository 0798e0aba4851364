//! The quadrotor plant of Zohar, Ailon & Guterman, "A simple controller for the nonlinear model of
//! quadrotor helicopters and its application to vision-based landing" (`docs/paper.md`).
//!
//! Everything here is pure: no I/O, no clock, no allocation per step. Time always comes in as an
//! argument, and state that feeds the next step is passed in explicitly (rapier-style `step`).
//!
//! Conventions (docs/README.md): SI units, inertial frame NED (z down), body frame FRD, Euler angles
//! ξ = [φ, θ, ψ] in the ZYX (Etkin) sequence of eq. (6). The pinned state order is
//! `[x, y, z, vx, vy, vz, phi, theta, psi, p, q, r]` (see [`state`]).
//!
//! * [`params`] — Table 1 parameters, rotor limits, motor lag, drag, ground effect (TOML, validated).
//! * [`kinematics`] — rotation matrix R(ξ) (eq. 6), Euler-rate matrix L_ib(ξ) (eq. 8), S(·).
//! * [`model`] — the state-space model of eq. (10)/(13).
//! * [`mixer`] — the matrix H of eq. (12), its inverse, saturation.
//! * [`environment`] — drag, ground effect, ground contact, disturbance schedules.
//! * [`plant`] — the simulated vehicle: model + rotors + environment, one explicit `step`.
//! * [`sensors`] — seeded IMU, magnetometer and barometer models.
//! * [`integrate`] — fixed-step RK4 and adaptive Dormand–Prince 5(4).
//! * [`batch`] — n vehicles of eq. (13) stepped together (structure-of-arrays RK4, SIMD lanes).
//! * [`linearize`] — the hover linearization of eq. (24)–(26) (with J⁻¹) and eq. (27)'s rank test.

#![cfg_attr(
    test,
    allow(clippy::float_cmp, reason = "tests assert exact values on purpose")
)]

pub mod batch;
pub mod environment;
pub mod inner_loop;
pub mod integrate;
pub mod kinematics;
pub mod linearize;
pub mod mixer;
pub mod model;
pub mod params;
pub mod plant;
pub mod sensors;
pub mod state;
pub mod trig;

pub use params::{Frame, Params, ParamsError, UnknownFrame};
pub use state::State;

/// Errors of the plant model.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum DynamicsError {
    /// θ is at or beyond the Euler singularity |θ| ≥ π/2 − [`kinematics::SINGULARITY_MARGIN`],
    /// where L_ib of eq. (8) is undefined.
    #[error(
        "Euler singularity: theta = {theta} rad, |theta| is not below pi/2 minus the margin (eq. 8 \
         is undefined there)"
    )]
    EulerSingularity {
        /// The pitch angle θ [rad] that was rejected.
        theta: f64,
    },
    /// An input (state, thrust, moment, force or time step) was NaN or infinite.
    #[error("non-finite input: {what}")]
    NonFinite {
        /// Which input was not finite.
        what: &'static str,
    },
    /// A step size or time interval was not positive.
    #[error("invalid step: {what}")]
    InvalidStep {
        /// What was wrong with the step.
        what: &'static str,
    },
    /// The adaptive integrator could not meet its tolerance without going below its minimum step.
    #[error("step size underflow at t = {t} s: the required step is below h_min = {h_min} s")]
    StepSizeUnderflow {
        /// Time at which the integrator gave up [s].
        t: f64,
        /// The configured minimum step [s].
        h_min: f64,
    },
    /// The adaptive integrator exceeded its step budget.
    #[error("too many steps ({steps}) before t = {t} s")]
    TooManySteps {
        /// Steps taken.
        steps: usize,
        /// Time reached [s].
        t: f64,
    },
}
