//! Controllers of Zohar, Ailon & Guterman (`shared/paper.md`) as a pure library.
//!
//! * [`attitude`] — Lemma 1's torque law (eq. 15) and its Lyapunov function (eq. 16).
//! * [`altitude`] — Lemma 2's thrust law (eq. 19) with guards.
//! * [`lqr`], [`linalg`] — CARE/DARE solvers, matrix exponential, zero-order hold.
//!
//! Architecture invariant (DESIGN.md): nothing here does I/O, reads a clock, panics on finite
//! input or allocates per control step; time is always an argument. Design-time functions
//! (Riccati solvers, pole placement, discretization) allocate and are meant to run once.

pub mod altitude;
pub mod attitude;
mod error;
pub mod linalg;
pub mod lqr;

pub use altitude::{AltitudeGuards, AltitudeLaw, ThrustCommand};
pub use attitude::AttitudeLaw;
pub use error::ControllerError;
