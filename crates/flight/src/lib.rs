//! The onboard flight stack — one for simulation, replay and hardware.
//!
//! A tick takes a [`SensorFrame`] (IMU, barometer when due, the capture time of a camera frame
//! when one is delivered) and a [`stack::CameraInput`] (the image, or a frame's recorded
//! detector output in replay), and returns a [`stack::StackOutput`]: the estimate, the
//! mission's phase and setpoint, the two-mode controller's command and the rotor speeds.
//!
//! ```text
//! SensorFrame ─► estimator (Mahony + Kalman, ground alignment) ─► health monitor ─► mission
//!   + camera ─► ArUco + pose ─┘                                   (failsafe fallback)   │
//!                        rotor speeds ◄─ allocation ◄─ two-mode controller ◄─ setpoint ◄┘
//! ```
//!
//! Architecture invariant: nothing here reads truth, a clock or a device. Time comes in with
//! the sensor frame; the worlds of `quadd-sim` (simulation), the daemon's replay and its
//! hardware world (MAVLink telemetry + camera) all meet the stack at
//! [`stack::FlightStack::tick_with`] and nowhere else.
//!
//! * [`config`] — [`FlightConfig`], everything the onboard software is configured with.
//! * [`stack`] — [`FlightStack`].
//! * [`health`] — the estimator health monitor and the fallback the failsafe flies on.
//! * [`paper`] — [`paper::StateFeedback`], the onboard part of the paper's Examples 1–3: the
//!   two-mode controller on full-state feedback with ideal actuators (paper profile).

pub mod config;
pub mod health;
pub mod paper;
pub mod stack;

pub use config::{Actuation, FlightConfig};
pub use stack::{CameraInput, FlightStack, MarkerReport, SensorFrame, StackOutput, StackStats};

/// Errors of the flight stack.
#[derive(Debug, thiserror::Error)]
pub enum FlightError {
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
