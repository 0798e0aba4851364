//! Controllers of Zohar, Ailon & Guterman (`docs/paper.md`) as a pure library.
//!
//! * [`attitude`] — Lemma 1's torque law (eq. 15) and its Lyapunov function (eq. 16).
//! * [`attitude_target`] — the `attitude` command profile's outer loop: position and altitude
//!   to an attitude target (attitude + thrust + climb rate) for an autopilot's own attitude
//!   loop, designed for that loop's lag (`link.inner_loop_time_constant_s`).
//! * [`altitude`] — Lemma 2's thrust law (eq. 19) with guards.
//! * [`mode2`] — mode-2 linear feedback (eq. 24–26), LQR/DLQR gains, pole placement per chain.
//! * [`allocation`] — (u, M) → rotor speeds through H⁻¹ (eq. 12) with priority saturation.
//! * [`supervisor`] — the two-mode supervisor of §4 with bumpless transfer.
//! * [`controller`] — supervisor + laws + allocation as one pure step.
//! * [`profile`] — the paper and flight profiles, with the derivation and check of the flight gains.
//! * [`trim`] — integral trim of the horizontal setpoint for mode 2.
//! * [`mission`] — the §6.3 vision-landing mission state machine.
//! * [`lqr`], [`linalg`] — CARE/DARE solvers, matrix exponential, zero-order hold.
//!
//! Architecture invariant (ARCHITECTURE.md): nothing here does I/O, reads a clock, panics on finite
//! input or allocates per control step; time is always an argument. Design-time functions
//! (Riccati solvers, pole placement, discretization) allocate and are meant to run once.

pub mod allocation;
pub mod altitude;
pub mod attitude;
pub mod attitude_target;
pub mod controller;
pub mod disturbance;
mod error;
pub mod linalg;
pub mod lqr;
pub mod mission;
pub mod mode2;
pub mod profile;
pub mod supervisor;
pub mod trim;

pub use altitude::{AltitudeGuards, AltitudeLaw, ThrustCommand};
pub use attitude::AttitudeLaw;
pub use attitude_target::{AttitudeTarget, AttitudeTargetDesign, AttitudeTargetLaw};
pub use controller::{Command, Controller, ControllerConfig, Setpoint, Wrench};
pub use error::ControllerError;
pub use profile::Profile;
pub use supervisor::{Mode, Supervisor, SupervisorConfig, SwitchPolicy};
