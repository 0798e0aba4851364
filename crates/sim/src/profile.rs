//! Configuration of the simulated loop and the documented **paper-like sensor profile**.
//!
//! The paper's vehicle (§5, §6.1) is an md4-200 with a Galaxy S3 mounted under the frame: a
//! 30 fps camera, MEMS IMU, magnetometer, and a barometer whose "low resolution" the paper blames
//! for its 8.47 cm z standard deviation. The profile here:
//!
//! | part | default | source |
//! | --- | --- | --- |
//! | control loop | 200 Hz, zero-order hold | §5 ("the whole process runs at 200 Hz") |
//! | physics | RK4, 1 ms steps | |
//! | rotors | Ω ∈ [800, 3690] rad/s, τ = 20 ms lag | `quadd_dynamics::Params`, flight profile |
//! | ground effect | Cheeseman–Bennett, R = 0.12 m | on (the paper blames it for z noise) |
//! | drag | 0.2 N·s/m per axis | small-quad figure; makes wind act |
//! | landing gear | centre of mass 0.15 m above the ground at rest | md4-200 class legs |
//! | IMU | ADIS16448-class noise, 200 Hz, accelerometer calibrated to 0.02 m/s² bias | `quadd_dynamics::sensors` |
//! | attitude filter | Mahony k_P = 0.5 /s, k_I = 0.05 /s² | see below |
//! | barometer | 0.05 m noise, 0.10 m quantization, 50 Hz | MS5611 at OSR 4096 |
//! | camera | 640×480, 62.7° HFOV, 30 fps, 50 ms latency, 2 DN noise | §5 (30 fps) |
//! | pad | 0.32 m ArUco 4X4_50 id 0 + 0.08 m id 1 at the landing point | |
//!
//! The Mahony gains are lower than a bench AHRS would use: on a multirotor the accelerometer
//! reads the thrust direction (≈ body −z) whatever the tilt while the vehicle accelerates, so a
//! strong accelerometer correction pulls the estimate towards "level" exactly when it is not.
//! With k_P = 0.5 /s the gyro carries the attitude through manoeuvres and the accelerometer only
//! removes slow drift.
//!
//! Gusts (off by default): seeded 1 − cos gusts of 1.5 s, about one every 4 s (uniformly 0.5–1.5
//! times that), horizontal peaks of 0.5–1 m/s in a random direction — an indoor draught or a
//! light outdoor breeze; through the 0.2 N·s/m drag a 1 m/s gust pushes with 0.2 N.

use quadd_controller::mission::MissionConfig;
use quadd_controller::profile::FlightDesign;
use quadd_dynamics::Params;
use quadd_dynamics::sensors::{BaroConfig, ImuConfig};
use quadd_vision::camera::CameraConfig;
use quadd_vision::detect::DetectorConfig;
use quadd_vision::estimator::EstimatorConfig;
use quadd_vision::mahony::MahonyConfig;
use quadd_vision::pad::PadConfig;
use quadd_vision::render::RenderConfig;

use crate::SimError;
use crate::health::HealthConfig;

/// Everything that defines the simulated loop (truth and onboard).
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    /// Vehicle parameters of the truth plant (flight profile: motor lag, ground effect, drag).
    pub params: Params,
    /// Height of the centre of mass above the ground when resting on the gear [m].
    pub gear_height_m: f64,
    /// Control loop rate [Hz].
    pub loop_rate_hz: f64,
    /// Physics step [s] (an integer number per control period).
    pub physics_step_s: f64,
    /// IMU noise.
    pub imu: ImuConfig,
    /// Barometer noise.
    pub baro: BaroConfig,
    /// Barometer rate [Hz].
    pub baro_rate_hz: f64,
    /// Camera (intrinsics, mount, frame rate, latency).
    pub camera: CameraConfig,
    /// The landing pad.
    pub pad: PadConfig,
    /// Synthetic image options.
    pub render: RenderConfig,
    /// Marker detector.
    pub detector: DetectorConfig,
    /// Estimator.
    pub estimator: EstimatorConfig,
    /// Flight-profile controller design.
    pub flight: FlightDesign,
    /// Mission.
    pub mission: MissionConfig,
    /// Estimator health monitor (the estimator failsafe).
    pub health: HealthConfig,
    /// Mode-2 horizontal integral trim gain [1/s] (`quadd_controller::trim`).
    pub trim_ki_per_s: f64,
    /// Largest trim [m].
    pub trim_limit_m: f64,
    /// Gusts on/off.
    pub gusts: bool,
    /// Mean time between gusts [s].
    pub gust_interval_s: f64,
    /// Largest horizontal gust peak [m/s].
    pub gust_peak_m_s: f64,
    /// Gust duration [s].
    pub gust_duration_s: f64,
}

impl Default for SimConfig {
    fn default() -> Self {
        let gear = 0.15;
        Self {
            params: Params {
                motor_time_constant_s: 0.02,
                ground_effect: true,
                linear_drag_n_s_per_m: [0.2; 3],
                ..Params::default()
            },
            gear_height_m: gear,
            loop_rate_hz: 200.0,
            physics_step_s: 1e-3,
            imu: ImuConfig {
                accel_initial_bias_std: 0.02,
                ..ImuConfig::default()
            },
            baro: BaroConfig::default(),
            baro_rate_hz: 50.0,
            camera: CameraConfig::default(),
            pad: PadConfig::default(),
            render: RenderConfig::default(),
            detector: DetectorConfig::default(),
            estimator: EstimatorConfig {
                mahony: MahonyConfig {
                    kp: 0.1,
                    ki: 0.01,
                    ..MahonyConfig::default()
                },
                ..EstimatorConfig::default()
            },
            flight: FlightDesign {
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
                landed_height_m: gear,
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
            gusts: false,
            gust_interval_s: 4.0,
            gust_peak_m_s: 1.0,
            gust_duration_s: 1.5,
        }
    }
}

impl SimConfig {
    /// Control period [s].
    pub fn tick_s(&self) -> f64 {
        1.0 / self.loop_rate_hz
    }

    /// Physics steps per control tick.
    pub fn substeps(&self) -> u32 {
        (self.tick_s() / self.physics_step_s).round() as u32
    }

    /// Checks the parts this crate owns and the parts it combines.
    pub fn validate(&self) -> Result<(), SimError> {
        self.params
            .validate()
            .map_err(|e| SimError::Config(e.to_string()))?;
        let pos = [
            ("gear_height_m", self.gear_height_m),
            ("loop_rate_hz", self.loop_rate_hz),
            ("physics_step_s", self.physics_step_s),
            ("baro_rate_hz", self.baro_rate_hz),
            ("gust_interval_s", self.gust_interval_s),
            ("gust_duration_s", self.gust_duration_s),
        ];
        for (k, v) in pos {
            if !(v.is_finite() && v > 0.0) {
                return Err(SimError::Config(format!(
                    "{k} must be finite and > 0, got {v}"
                )));
            }
        }
        if !(self.gust_peak_m_s.is_finite() && self.gust_peak_m_s >= 0.0) {
            return Err(SimError::Config("gust_peak_m_s must be >= 0".into()));
        }
        let ratio = self.tick_s() / self.physics_step_s;
        if (ratio - ratio.round()).abs() > 1e-9 || ratio < 1.0 {
            return Err(SimError::Config(format!(
                "physics_step_s = {} must divide the control period {} s",
                self.physics_step_s,
                self.tick_s()
            )));
        }
        self.camera.validate()?;
        self.pad.validate()?;
        self.render.validate()?;
        self.detector.validate()?;
        self.estimator.validate()?;
        self.mission.validate()?;
        self.health.validate()?;
        Ok(())
    }
}
