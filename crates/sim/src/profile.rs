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
//! | pad | 0.32 m ArUco 4X4_50 id 0 + 0.08 m id 1 at the landing point; still, heading 0 | `pad_*` keys move and turn it |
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

use quadd_dynamics::Params;
use quadd_dynamics::inner_loop::AttitudeLoop;
use quadd_dynamics::sensors::{BaroConfig, ImuConfig};
use quadd_flight::config::DEFAULT_GEAR_HEIGHT_M;
use quadd_flight::{Actuation, FlightConfig};
use quadd_vision::render::RenderConfig;

use crate::SimError;
use crate::projected::CameraModel;
use crate::world::PadMotion;

/// Everything that defines the simulated loop: the truth side, and the onboard software's
/// configuration ([`FlightConfig`], which flies unchanged on hardware).
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    /// Vehicle parameters of the truth plant (flight profile: motor lag, ground effect, drag).
    /// The flight stack is designed for `stack.vehicle`; the two are the same unless the
    /// configuration's `[truth]` section says otherwise (a model error to fly against).
    pub params: Params,
    /// The true camera latency [s] where it differs from the one the stack compensates
    /// (`stack.camera.latency_s`); `None` = the same.
    pub camera_latency_s: Option<f64>,
    /// Height of the centre of mass above the ground when resting on the gear [m].
    pub gear_height_m: f64,
    /// Physics step [s] (an integer number per control period).
    pub physics_step_s: f64,
    /// IMU noise.
    pub imu: ImuConfig,
    /// Barometer noise.
    pub baro: BaroConfig,
    /// Barometer rate [Hz].
    pub baro_rate_hz: f64,
    /// Synthetic image options.
    pub render: RenderConfig,
    /// Gusts on/off.
    pub gusts: bool,
    /// Mean time between gusts [s].
    pub gust_interval_s: f64,
    /// Largest horizontal gust peak [m/s].
    pub gust_peak_m_s: f64,
    /// Gust duration [s].
    pub gust_duration_s: f64,
    /// The onboard software (loop rate, camera calibration, pad layout, estimator, controller
    /// design, mission, health monitor). The simulated camera and pad layout are the
    /// calibrated ones; the pad's pose and motion are the world's ([`PadMotion`]) and never
    /// reach the stack.
    pub stack: FlightConfig,
    /// The pad's true heading at t = 0: its north axis, rotated about down from NED north [rad].
    pub pad_yaw_rad: f64,
    /// The pad's true velocity over the ground at t = 0, (north, east) [m/s]; constant unless
    /// `pad_yaw_rate_rad_s` turns it with the pad.
    pub pad_velocity_m_s: [f64; 2],
    /// The pad's true turn rate about down [rad/s]: the heading and the velocity turn together
    /// (a vehicle driving a circle).
    pub pad_yaw_rate_rad_s: f64,
    /// Time at which a moving pad's origin passes the NED origin (the vehicle starts within
    /// `start_offset_max_m` of it) [s].
    pub pad_pass_time_s: f64,
    /// The simulated camera: rendered frames (the default, the reference) or projected marker
    /// corners ([`crate::projected`]).
    pub camera: CameraModel,
    /// Partial occlusion: ids of pad markers covered for the whole run (the synthetic camera
    /// draws plain pad surface there; the flight stack still knows the full layout).
    pub hidden_marker_ids: Vec<i32>,
    /// The markers of `hidden_marker_ids` are covered only while the camera is below this
    /// height above the pad \[m\] (e.g. the hover height: hidden through the descent); 0 = the
    /// whole run.
    pub hidden_marker_below_m: f64,
    /// The simulated autopilot's own attitude loop, which flies the stack's attitude target
    /// (`stack.actuation` = [`Actuation::AttitudeTarget`], the `attitude` command profile) at
    /// every physics step on the true state, through the truth's mixer and rotor limits.
    /// `None` (the default): the world flies the stack's rotor speeds. Set exactly when the
    /// stack's actuation is the attitude target.
    pub autopilot_inner_loop: Option<AttitudeLoop>,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            params: quadd_flight::config::flight_vehicle(),
            camera_latency_s: None,
            gear_height_m: DEFAULT_GEAR_HEIGHT_M,
            physics_step_s: 1e-3,
            imu: ImuConfig {
                accel_initial_bias_std: 0.02,
                ..ImuConfig::default()
            },
            baro: BaroConfig::default(),
            baro_rate_hz: 50.0,
            render: RenderConfig::default(),
            gusts: false,
            gust_interval_s: 4.0,
            gust_peak_m_s: 1.0,
            gust_duration_s: 1.5,
            stack: FlightConfig::default(),
            pad_yaw_rad: 0.0,
            pad_velocity_m_s: [0.0; 2],
            pad_yaw_rate_rad_s: 0.0,
            pad_pass_time_s: 6.0,
            camera: CameraModel::Rendered,
            hidden_marker_ids: Vec::new(),
            hidden_marker_below_m: 0.0,
            autopilot_inner_loop: None,
        }
    }
}

impl SimConfig {
    /// Control period [s].
    pub fn tick_s(&self) -> f64 {
        self.stack.tick_s()
    }

    /// The simulated camera's true capture-to-delivery latency [s].
    pub fn true_camera_latency_s(&self) -> f64 {
        self.camera_latency_s.unwrap_or(self.stack.camera.latency_s)
    }

    /// The pad's true motion.
    pub fn pad_motion(&self) -> PadMotion {
        PadMotion {
            yaw0_rad: self.pad_yaw_rad,
            velocity0_ne_m_s: self.pad_velocity_m_s,
            yaw_rate_rad_s: self.pad_yaw_rate_rad_s,
            pass_time_s: self.pad_pass_time_s,
        }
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
        if let Some(l) = self.camera_latency_s
            && !(l.is_finite() && l >= 0.0)
        {
            return Err(SimError::Config(format!(
                "camera_latency_s must be finite and >= 0 s, got {l}"
            )));
        }
        // The world keeps the frames in flight in a ring of FRAME_RING slots.
        let in_flight = self.true_camera_latency_s() * self.stack.camera.frame_rate_hz + 2.0;
        if in_flight > crate::world::FRAME_RING as f64 {
            return Err(SimError::Config(format!(
                "camera latency {} s at {} Hz keeps {in_flight:.0} frames in flight; the simulated \
                 camera holds {}: at most {:.3} s at this rate",
                self.true_camera_latency_s(),
                self.stack.camera.frame_rate_hz,
                crate::world::FRAME_RING,
                (crate::world::FRAME_RING as f64 - 2.0) / self.stack.camera.frame_rate_hz
            )));
        }
        if !(self.gust_peak_m_s.is_finite() && self.gust_peak_m_s >= 0.0) {
            return Err(SimError::Config("gust_peak_m_s must be >= 0".into()));
        }
        for (k, v) in [
            ("pad_yaw_rad", self.pad_yaw_rad),
            ("pad_velocity_m_s[0]", self.pad_velocity_m_s[0]),
            ("pad_velocity_m_s[1]", self.pad_velocity_m_s[1]),
            ("pad_yaw_rate_rad_s", self.pad_yaw_rate_rad_s),
            ("pad_pass_time_s", self.pad_pass_time_s),
        ] {
            if !v.is_finite() {
                return Err(SimError::Config(format!("{k} must be finite, got {v}")));
            }
        }
        if self.pad_velocity_m_s[0].hypot(self.pad_velocity_m_s[1]) > 5.0 {
            return Err(SimError::Config(
                "pad_velocity_m_s: at most 5 m/s (the vehicle cannot follow faster)".into(),
            ));
        }
        if self.pad_yaw_rate_rad_s.abs() > 1.0 {
            return Err(SimError::Config(
                "pad_yaw_rate_rad_s: at most 1 rad/s in magnitude".into(),
            ));
        }
        self.stack.validate()?;
        if let Some(id) = self
            .hidden_marker_ids
            .iter()
            .find(|&&id| self.stack.pad.marker(id).is_none())
        {
            return Err(SimError::Config(format!(
                "hidden_marker_ids: {id} is not a marker of the pad"
            )));
        }
        if !(self.hidden_marker_below_m.is_finite() && self.hidden_marker_below_m >= 0.0) {
            return Err(SimError::Config(
                "hidden_marker_below_m must be finite and >= 0".into(),
            ));
        }
        let ratio = self.tick_s() / self.physics_step_s;
        if (ratio - ratio.round()).abs() > 1e-9 || ratio < 1.0 {
            return Err(SimError::Config(format!(
                "physics_step_s = {} must divide the control period {} s",
                self.physics_step_s,
                self.tick_s()
            )));
        }
        if ratio > MAX_SUBSTEPS_PER_TICK {
            return Err(SimError::Config(format!(
                "physics_step_s = {} gives {ratio:.0} physics steps per control tick; at most \
                 {MAX_SUBSTEPS_PER_TICK} are allowed",
                self.physics_step_s
            )));
        }
        match (&self.stack.actuation, &self.autopilot_inner_loop) {
            (Actuation::Rotors, None) | (Actuation::AttitudeTarget { .. }, Some(_)) => {}
            (Actuation::Rotors, Some(_)) => {
                return Err(SimError::Config(
                    "autopilot_inner_loop is set but the stack commands rotor speeds \
                     (stack.actuation = Rotors): the autopilot would have nothing to fly"
                        .into(),
                ));
            }
            (Actuation::AttitudeTarget { .. }, None) => {
                return Err(SimError::Config(
                    "the stack commands an attitude target (stack.actuation = AttitudeTarget) \
                     but no autopilot_inner_loop flies it"
                        .into(),
                ));
            }
        }
        if let Some(l) = &self.autopilot_inner_loop {
            let ok = |v: &[f64; 3]| v.iter().all(|g| g.is_finite() && *g > 0.0);
            if !(ok(&l.attitude_gain_per_s) && ok(&l.rate_gain_per_s) && ok(&l.max_rate_rad_s)) {
                return Err(SimError::Config(
                    "autopilot_inner_loop: gains and rate limits must be finite and > 0".into(),
                ));
            }
        }
        self.render.validate()?;
        Ok(())
    }
}

/// Most physics steps per control tick (a 1 µs step at 100 Hz): beyond that one tick would
/// take seconds of wall time.
pub const MAX_SUBSTEPS_PER_TICK: f64 = 10_000.0;
