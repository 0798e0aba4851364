//! The truth side of the simulation, and the one stepper every front end drives.
//!
//! * [`world`] — the **truth**: the plant of `quadd-dynamics` in the flight profile (rotor
//!   limits, motor lag, ground effect, ground contact, drag and wind), its IMU and barometer, and
//!   the synthetic downward camera of `quadd-vision` with frame rate and latency.
//! * [`session`] — the **one stepper**: a [`session::World`] and the onboard flight stack of
//!   `quadd-flight` (which sees only sensor data — never truth), advanced tick by tick with
//!   an [`session::Observer`] for side effects. The daemon (`quadd --sim`, replay, hardware),
//!   Python and Monte Carlo all drive it.
//! * [`faults`] — the fault schedule (marker occlusion, accelerometer failure), triggered by
//!   mission phase.
//! * [`metrics`] — what a run measured and the one rule for "landed" and "mission met".
//! * [`scenario`] — the five scenario names ([`scenario::ScenarioName`]), and the `hover` and
//!   `landing` scenarios: their options and [`scenario::run`].
//! * [`paper`] — the paper profile (Examples 1–3): the continuous-law world
//!   [`paper::PaperWorld`] flown by the paper's state-feedback controller on the same stepper.
//! * [`profile`] — the documented "paper-like" sensor profile and every default.
//! * [`projected`] — the projected camera: marker corners through the calibrated camera model
//!   with noise and dropout fitted to the rendered pipeline (`sim.camera = "projected"`).

pub mod faults;
pub mod metrics;
pub mod paper;
pub mod profile;
pub mod projected;
pub mod scenario;
pub mod session;
pub mod verdict;
pub mod world;

pub use profile::SimConfig;

/// The longest run of any scenario [s]: one day, 17.3 million ticks at 200 Hz. The one cap of
/// `--duration`, `sim.duration_s`, the paper examples and Python's `duration`; a run that
/// records its trace has a lower one ([`scenario::MAX_TRACED_DURATION_S`]).
pub const MAX_DURATION_S: f64 = 86_400.0;
pub use projected::CameraModel;
pub use scenario::{ScenarioName, VisionOptions, VisionScenario, VisionTrace};

/// Errors of the simulated loop.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The plant failed (Euler singularity, non-finite state).
    #[error("plant: {0}")]
    Dynamics(#[from] quadd_dynamics::DynamicsError),
    /// The flight stack failed.
    #[error(transparent)]
    Flight(#[from] quadd_flight::FlightError),
    /// Camera renderer set-up failed.
    #[error("vision: {0}")]
    Vision(#[from] quadd_vision::VisionError),
    /// A configuration value is out of range.
    #[error("invalid configuration: {0}")]
    Config(String),
    /// The caller asked the run to stop (Python's Ctrl-C).
    #[error("interrupted")]
    Interrupted,
    /// A world's input is unusable (a corrupt or foreign log, a malformed message).
    #[error("input: {0}")]
    Input(String),
    /// The paper profile's continuous control law failed inside the integrator.
    #[error("control law failed at t = {t} s: {source}")]
    Law {
        /// Simulated time [s].
        t: f64,
        /// The cause.
        source: quadd_controller::ControllerError,
    },
}
