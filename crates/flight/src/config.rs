//! [`FlightConfig`]: everything the onboard software is configured with.
//!
//! The defaults are the tuned values the simulation's 100-run landing statistics were measured
//! with (`quadd-sim`'s "paper-like" profile documents the sensors they assume). The loop rate
//! is part of it: the flight-profile controller is designed for the loop's own sample period
//! (the discrete LQR and the verification of the sampled closed loop use `1 / loop_rate_hz`).

use quadd_controller::mission::MissionConfig;
use quadd_controller::profile::FlightDesign;
use quadd_vision::camera::CameraConfig;
use quadd_vision::detect::DetectorConfig;
use quadd_vision::estimator::EstimatorConfig;
use quadd_vision::mahony::MahonyConfig;
use quadd_vision::pad::PadConfig;

use crate::FlightError;
use crate::health::HealthConfig;

/// The onboard software's configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct FlightConfig {
    /// Control loop rate [Hz]; also the controller design's sample rate.
    pub loop_rate_hz: f64,
    /// The camera as calibrated (intrinsics, distortion, mount, frame rate, latency).
    pub camera: CameraConfig,
    /// The landing pad's known marker layout.
    pub pad: PadConfig,
    /// Marker detector.
    pub detector: DetectorConfig,
    /// Estimator.
    pub estimator: EstimatorConfig,
    /// Flight-profile controller design (its `sample_period_s` is replaced by the loop's).
    pub design: FlightDesign,
    /// Mission.
    pub mission: MissionConfig,
    /// Estimator health monitor (the estimator failsafe).
    pub health: HealthConfig,
    /// Mode-2 horizontal integral trim gain [1/s] (`quadd_controller::trim`).
    pub trim_ki_per_s: f64,
    /// Largest trim [m].
    pub trim_limit_m: f64,
    /// Low-pass time constant of the mode-2 disturbance observer [s]
    /// (`quadd_controller::disturbance`).
    pub disturbance_time_constant_s: f64,
    /// Dead band of the gust feed-forward [m/s²]: the observed disturbance is shrunk by it.
    pub disturbance_deadband_m_s2: f64,
    /// Largest disturbance acceleration the observer cancels [m/s²]; 0 turns the gust
    /// feed-forward off.
    pub disturbance_limit_m_s2: f64,
}

/// Height of the centre of mass above the ground when resting on the landing gear [m], as the
/// mission's default `landed_height_m` assumes (md4-200 class legs).
pub const DEFAULT_GEAR_HEIGHT_M: f64 = 0.15;

impl Default for FlightConfig {
    fn default() -> Self {
        Self {
            loop_rate_hz: 200.0,
            camera: CameraConfig::default(),
            pad: PadConfig::default(),
            detector: DetectorConfig::default(),
            estimator: EstimatorConfig {
                mahony: MahonyConfig {
                    kp: 0.1,
                    ki: 0.01,
                    ..MahonyConfig::default()
                },
                ..EstimatorConfig::default()
            },
            design: FlightDesign {
                // Tighter horizontal position and velocity weights than the generic flight
                // design (Bryson bounds 0.3 m, 0.5 m/s instead of 1 m, 1 m/s): precision
                // landing wants the vehicle held over the marker against gusts.
                state_bounds: [
                    0.3, 0.3, 0.5, // position
                    0.5, 0.5, 1.0, // velocity
                    0.15, 0.15, 0.3, // attitude
                    1.5, 1.5, 1.5, // rates
                ],
                ..FlightDesign::default()
            },
            mission: MissionConfig {
                landed_height_m: DEFAULT_GEAR_HEIGHT_M,
                // Two seconds on the ground for the ground alignment (stack::FlightStack):
                // the mean of 400 gyro samples leaves ≈ 1e-4 rad/s of bias.
                arm_time_s: 2.0,
                // A brisk climb: before the marker is seen nothing measures the horizontal
                // drift, which grows with the square of the time in the air.
                climb_rate_m_s: 0.8,
                search_height_m: 6.0,
                ..MissionConfig::default()
            },
            health: HealthConfig::default(),
            trim_ki_per_s: 0.3,
            trim_limit_m: 0.3,
            disturbance_time_constant_s: 0.1,
            disturbance_deadband_m_s2: 0.15,
            disturbance_limit_m_s2: 3.0,
        }
    }
}

impl FlightConfig {
    /// Control period [s].
    pub fn tick_s(&self) -> f64 {
        1.0 / self.loop_rate_hz
    }

    /// The controller design with the loop's sample period.
    pub fn design(&self) -> FlightDesign {
        FlightDesign {
            sample_period_s: self.tick_s(),
            ..self.design
        }
    }

    /// Checks every part.
    pub fn validate(&self) -> Result<(), FlightError> {
        if !(self.loop_rate_hz.is_finite() && (10.0..=2000.0).contains(&self.loop_rate_hz)) {
            return Err(FlightError::Config(format!(
                "loop_rate_hz must be in [10, 2000] Hz, got {}",
                self.loop_rate_hz
            )));
        }
        for (k, v) in [
            ("trim_ki_per_s", self.trim_ki_per_s),
            ("trim_limit_m", self.trim_limit_m),
            ("disturbance_limit_m_s2", self.disturbance_limit_m_s2),
            ("disturbance_deadband_m_s2", self.disturbance_deadband_m_s2),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(FlightError::Config(format!(
                    "{k} must be finite and >= 0, got {v}"
                )));
            }
        }
        if !(self.disturbance_time_constant_s.is_finite() && self.disturbance_time_constant_s > 0.0)
        {
            return Err(FlightError::Config(format!(
                "disturbance_time_constant_s must be finite and > 0 s, got {}",
                self.disturbance_time_constant_s
            )));
        }
        self.camera.validate()?;
        self.pad.validate()?;
        self.detector.validate()?;
        self.estimator.validate()?;
        self.mission.validate()?;
        self.health.validate()?;
        Ok(())
    }
}
