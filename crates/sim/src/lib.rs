//! The simulated vision-landing loop of the paper's §6.3.
//!
//! Two halves, kept apart the way a real vehicle keeps them apart:
//!
//! * [`world`] — the **truth**: the plant of `quadd-dynamics` in the flight profile (rotor
//!   limits, motor lag, ground effect, ground contact, drag and wind), its IMU and barometer, and
//!   the synthetic downward camera of `quadd-vision` with frame rate and latency.
//! * [`stack`] — the **onboard software**: marker detection, the estimator (Mahony + Kalman),
//!   the mission state machine and the two-mode controller with allocation. It sees only sensor
//!   data — never truth.
//!
//! [`scenario`] runs them together for the `hover` and `landing` scenarios and measures what the
//! paper reports (position-error standard deviation in hover, touchdown error and speed). The
//! daemon drives the same two halves stage by stage on its executor; Python and Monte Carlo
//! call [`scenario::run`].
//!
//! [`health`] watches the estimator and provides the fallback the estimator failsafe flies on.
//!
//! [`profile`] holds the documented "paper-like" sensor profile and every default.

pub mod health;
pub mod profile;
pub mod scenario;
pub mod stack;
pub mod world;

pub use profile::SimConfig;
pub use scenario::{VisionMetrics, VisionOptions, VisionScenario, VisionTrace};

/// Errors of the simulated loop.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The plant failed (Euler singularity, non-finite state).
    #[error("plant: {0}")]
    Dynamics(#[from] quadd_dynamics::DynamicsError),
    /// The controller or mission failed.
    #[error("controller: {0}")]
    Controller(#[from] quadd_controller::ControllerError),
    /// Camera, detector or estimator set-up failed.
    #[error("vision: {0}")]
    Vision(#[from] quadd_vision::VisionError),
    /// A configuration value is out of range.
    #[error("invalid configuration: {0}")]
    Config(String),
}
