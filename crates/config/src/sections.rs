//! The sections of the configuration file, each key with its unit and default.

use std::f64::consts::FRAC_PI_6;

use quadd_dynamics::Params;
use quadd_dynamics::sensors::ImuConfig;
use quadd_vision::camera::{CameraConfig, ExtrinsicsConfig, Intrinsics};
use quadd_vision::pad::PadConfig;
use serde::{Deserialize, Serialize};

use crate::{Invalid, exact_len, invalid};
pub use quadd_log::recorder::ImageFormat;

/// The whole configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// The vehicle (`quadd_dynamics::Params`): the simulated truth (unless `[truth]` says
    /// otherwise), the flight stack's design, the HIL emulator's plant and the torque profile's
    /// normalization. Default: the flight profile's md4-200 ([`quadd_flight::config::flight_vehicle`]).
    /// The paper profile (Examples 1–3) flies its rigid body with ideal actuators
    /// ([`Config::paper_vehicle`]).
    pub vehicle: Params,
    /// Simulation only: the simulated vehicle's `[vehicle]` keys where it differs from the one
    /// the controller is designed for, and `camera_latency_s` ([`Config::truth_vehicle`]).
    pub truth: toml::Table,
    /// The camera: intrinsics, distortion, mount, rate, latency.
    pub camera: CameraSection,
    /// The landing pad: dictionary and markers (`quadd_vision::pad::PadConfig`).
    pub pad: PadConfig,
    /// Controller gains and mode switching.
    pub controller: ControllerSection,
    /// The control loop.
    #[serde(rename = "loop")]
    pub loop_: LoopSection,
    /// Simulation.
    pub sim: SimSection,
    /// Vehicle link.
    pub link: LinkSection,
    /// Scenario definitions.
    pub mission: MissionSection,
    /// Failsafes.
    pub failsafe: FailsafeSection,
    /// Logging.
    pub log: LogSection,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            vehicle: quadd_flight::config::flight_vehicle(),
            truth: toml::Table::new(),
            camera: CameraSection::default(),
            pad: PadConfig::default(),
            controller: ControllerSection::default(),
            loop_: LoopSection::default(),
            sim: SimSection::default(),
            link: LinkSection::default(),
            mission: MissionSection::default(),
            failsafe: FailsafeSection::default(),
            log: LogSection::default(),
        }
    }
}

/// The key of `[truth]` that is not a `[vehicle]` key.
pub const TRUTH_CAMERA_LATENCY: &str = "camera_latency_s";

/// `[camera]`: the camera the simulation renders and projects with, the HIL emulator streams
/// and `--hardware` detects with. Frames: the camera looks along its optical axis z, image x
/// right, image y down (OpenCV); the mount is `R_bc = R(mount_rpy_rad) · R_down` with
/// `R_down = [[0,−1,0],[1,0,0],[0,0,1]]` (camera x = body right, camera y = body backward:
/// the image top towards the nose) and `v_body = R_bc v_cam + mount_position_m` (docs/vehicle.md).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraSection {
    /// Image width [px].
    pub width_px: i32,
    /// Image height [px].
    pub height_px: i32,
    /// Focal length along image x [px].
    pub fx_px: f64,
    /// Focal length along image y [px].
    pub fy_px: f64,
    /// Principal point x [px].
    pub cx_px: f64,
    /// Principal point y [px].
    pub cy_px: f64,
    /// OpenCV distortion [k1, k2, p1, p2, k3] (the rendered camera distorts with it).
    #[serde(deserialize_with = "exact_len::array")]
    pub distortion: [f64; 5],
    /// OpenCV calibration YAML (`quadd calibrate`; `--calibration` sets it); its intrinsics
    /// and size replace the six keys above and `distortion`. "" = none. Relative to the current
    /// directory.
    pub calibration_file: String,
    /// Optical centre in the body frame FRD [m].
    #[serde(deserialize_with = "exact_len::array")]
    pub mount_position_m: [f64; 3],
    /// Rotation of the camera from the nominal downward mount, roll/pitch/yaw about the body
    /// axes (eq. 6 ZYX) [rad].
    #[serde(deserialize_with = "exact_len::array")]
    pub mount_rpy_rad: [f64; 3],
    /// Frame rate [Hz]; `/vision/marker` is written once per frame.
    pub rate_hz: f64,
    /// Capture-to-delivery latency the estimator compensates [s].
    pub latency_s: f64,
    /// The intrinsics read from `calibration_file` when the configuration was loaded or
    /// checked ([`Config::check`]); not a key.
    #[serde(skip)]
    pub calibrated: Option<Intrinsics>,
}

impl Default for CameraSection {
    fn default() -> Self {
        let c = CameraConfig::default();
        let i = c.intrinsics;
        Self {
            width_px: i.width,
            height_px: i.height,
            fx_px: i.fx,
            fy_px: i.fy,
            cx_px: i.cx,
            cy_px: i.cy,
            distortion: i.distortion,
            calibration_file: String::new(),
            mount_position_m: c.extrinsics.offset_body_m,
            mount_rpy_rad: c.extrinsics.mount_rpy_rad,
            rate_hz: c.frame_rate_hz,
            latency_s: c.latency_s,
            calibrated: None,
        }
    }
}

impl CameraSection {
    /// The camera from the keys alone (no calibration file read).
    pub fn from_keys(&self) -> CameraConfig {
        CameraConfig {
            intrinsics: Intrinsics {
                fx: self.fx_px,
                fy: self.fy_px,
                cx: self.cx_px,
                cy: self.cy_px,
                distortion: self.distortion,
                width: self.width_px,
                height: self.height_px,
            },
            extrinsics: ExtrinsicsConfig {
                mount_rpy_rad: self.mount_rpy_rad,
                offset_body_m: self.mount_position_m,
            },
            frame_rate_hz: self.rate_hz,
            latency_s: self.latency_s,
        }
    }

    /// The camera: [`Self::from_keys`] with the intrinsics of `calibration_file` when set
    /// (read when the configuration was loaded or checked).
    pub fn camera_config(&self) -> CameraConfig {
        let mut c = self.from_keys();
        if let Some(i) = self.calibrated {
            c.intrinsics = i;
        }
        c
    }

    /// Reads `calibration_file` (if set) into [`Self::calibrated`].
    pub(crate) fn read_calibration(&mut self) -> Result<(), Invalid> {
        self.calibrated = if self.calibration_file.is_empty() {
            None
        } else {
            Some(
                Intrinsics::load_yaml(&self.calibration_file)
                    .map_err(|e| invalid("camera.calibration_file", e.to_string()))?,
            )
        };
        Ok(())
    }

    /// Where the intrinsics come from, for messages.
    pub fn intrinsics_source(&self) -> String {
        if self.calibration_file.is_empty() {
            format!(
                "the configured intrinsics (`camera.width_px` x `camera.height_px` = {} x {})",
                self.width_px, self.height_px
            )
        } else {
            format!("`camera.calibration_file` {}", self.calibration_file)
        }
    }
}

/// `[controller]`: the paper profile's laws (Lemma 1, Lemma 2, mode-2 LQR) and the switch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerSection {
    /// Lemma 1 gain K = diag(..) [N·m/rad] (eq. 15; Table 1: 180).
    #[serde(deserialize_with = "exact_len::array")]
    pub attitude_k_nm_per_rad: [f64; 3],
    /// Lemma 1 gain B = diag(..) [N·m·s/rad] (eq. 15; Table 1: 240).
    #[serde(deserialize_with = "exact_len::array")]
    pub attitude_b_nm_s_per_rad: [f64; 3],
    /// Lemma 2 gain α [1/s²] (eq. 19; Table 1: 4).
    pub altitude_alpha_per_s2: f64,
    /// Lemma 2 gain β [1/s] (eq. 19; Table 1: 4).
    pub altitude_beta_per_s: f64,
    /// Mode-2 LQR state weights Q = diag(..), pinned state order [1/unit²] (pinned default I₁₂).
    #[serde(deserialize_with = "exact_len::array")]
    pub lqr_q_diag: [f64; 12],
    /// Mode-2 LQR input weights R = diag(..) for μ = [u₁, Mα, Mβ, Mγ] (pinned default I₄).
    #[serde(deserialize_with = "exact_len::array")]
    pub lqr_r_diag: [f64; 4],
    /// Time of the switch to mode 2 in `example3` [s] (pinned default 8).
    pub mode2_switch_time_s: f64,
    /// Bumpless-transfer blend after a mode switch [s] (0: the paper's hard switch).
    pub blend_s: f64,
    /// Vision flight: low-pass time constant of the mode-2 gust feed-forward's disturbance
    /// observer [s] (`quadd_controller::disturbance`; not part of the paper's law).
    pub gust_feedforward_time_constant_s: f64,
    /// Vision flight: dead band of the gust feed-forward [m/s²] (the observed disturbance is
    /// shrunk by it: bias, noise and the drag of slow motion stay with the feedback).
    pub gust_feedforward_deadband_m_s2: f64,
    /// Vision flight: largest horizontal disturbance acceleration the gust feed-forward
    /// cancels [m/s²] (0 turns it off).
    pub gust_feedforward_limit_m_s2: f64,
}

impl Default for ControllerSection {
    fn default() -> Self {
        let flight = quadd_flight::FlightConfig::default();
        Self {
            attitude_k_nm_per_rad: [180.0; 3],
            attitude_b_nm_s_per_rad: [240.0; 3],
            altitude_alpha_per_s2: 4.0,
            altitude_beta_per_s: 4.0,
            lqr_q_diag: [1.0; 12],
            lqr_r_diag: [1.0; 4],
            mode2_switch_time_s: 8.0,
            blend_s: 0.0,
            gust_feedforward_time_constant_s: flight.disturbance_time_constant_s,
            gust_feedforward_deadband_m_s2: flight.disturbance_deadband_m_s2,
            gust_feedforward_limit_m_s2: flight.disturbance_limit_m_s2,
        }
    }
}

/// `[loop]`: the executor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoopSection {
    /// Tick rate [Hz] (period 1/rate).
    pub rate_hz: u32,
    /// Physics / integration sub-step [s]; the tick period must be a whole number of them.
    pub physics_step_s: f64,
    /// Pace ticks on the wall clock (absolute deadlines) instead of running as fast as possible.
    pub realtime: bool,
    /// SCHED_FIFO priority in real time [1..99].
    pub realtime_priority: i32,
    /// CPU to pin the loop thread to in real time: −1 = the last online CPU, −2 = do not pin.
    pub cpu: i64,
    /// `mlockall` the process in real time (no page faults in the loop).
    pub lock_memory: bool,
    /// iceoryx2 instance name: services are `quadd/<instance>/<topic>`.
    pub instance: String,
}

impl Default for LoopSection {
    fn default() -> Self {
        Self {
            rate_hz: 200,
            physics_step_s: 1e-3,
            realtime: false,
            realtime_priority: 80,
            cpu: -1,
            lock_memory: true,
            instance: "default".into(),
        }
    }
}

impl LoopSection {
    /// The tick period [s].
    pub fn period_s(&self) -> f64 {
        1.0 / f64::from(self.rate_hz)
    }

    /// Physics sub-steps per tick (validated to be a whole number ≥ 1).
    pub fn substeps(&self) -> u32 {
        (self.period_s() / self.physics_step_s).round() as u32
    }
}

/// `[sim]`: the simulated world.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimSection {
    /// Scenario run by `--sim` without `--scenario`: landing (default), hover, example1,
    /// example2, example3.
    pub scenario: String,
    /// Simulated duration [s]; 0 = the scenario's own (example1: 10, example2/3: 20, hover: 30,
    /// landing: 60, ending 1 s after disarm).
    pub duration_s: f64,
    /// Seed of every random stream (sensor noise) [-].
    pub seed: u64,
    /// The paper profile's adaptive integrator: "radau5" (implicit Radau IIA of order 5, the
    /// default: the Table-1 loop is stiff) or "dopri5" (explicit Dormand–Prince 5(4)).
    pub integrator: quadd_dynamics::integrate::Method,
    /// Adaptive integrator relative tolerance [-].
    pub rtol: f64,
    /// Adaptive integrator absolute tolerance [state units].
    pub atol: f64,
    /// Adaptive integrator largest step [s].
    pub h_max_s: f64,
    /// IMU gyro white-noise density [rad/s/√Hz].
    pub imu_gyro_noise_density: f64,
    /// IMU gyro bias random walk [rad/s²/√Hz].
    pub imu_gyro_bias_random_walk: f64,
    /// IMU gyro initial bias standard deviation [rad/s].
    pub imu_gyro_initial_bias_std: f64,
    /// IMU accelerometer white-noise density [m/s²/√Hz].
    pub imu_accel_noise_density: f64,
    /// IMU accelerometer bias random walk [m/s³/√Hz].
    pub imu_accel_bias_random_walk: f64,
    /// IMU accelerometer initial bias standard deviation [m/s²].
    pub imu_accel_initial_bias_std: f64,
    /// Earth magnetic field, NED [gauss].
    #[serde(deserialize_with = "exact_len::array")]
    pub imu_mag_field_ned_gauss: [f64; 3],
    /// Magnetometer white noise per sample [gauss].
    pub imu_mag_noise_std_gauss: f64,
    /// hover/landing: barometer white noise [m].
    pub baro_noise_std_m: f64,
    /// hover/landing: barometer quantization step [m] (0 = none).
    pub baro_resolution_m: f64,
    /// hover/landing: horizontal wind gusts (1 − cos, seeded) on or off.
    pub gusts: bool,
    /// hover/landing: mean time between gusts [s].
    pub gust_interval_s: f64,
    /// hover/landing: largest gust peak [m/s] (each gust draws 50–100 % of it).
    pub gust_peak_m_s: f64,
    /// hover/landing: gust duration [s].
    pub gust_duration_s: f64,
    /// hover/landing fault injection: accelerometer offset, body FRD [m/s²], from
    /// `accel_fault_after_hover_s` into the hover hold (all zero: no fault). Exercises the
    /// estimator failsafe.
    #[serde(deserialize_with = "exact_len::array")]
    pub accel_fault_body_m_s2: [f64; 3],
    /// hover/landing fault injection: delay after entering the hover hold [s].
    pub accel_fault_after_hover_s: f64,
    /// hover/landing fault injection: the marker is covered for this long [s], starting
    /// `occlusion_after_descent_s` into the descent (0 = never).
    pub occlusion_duration_s: f64,
    /// hover/landing fault injection: delay after the descent starts before the marker is
    /// covered [s].
    pub occlusion_after_descent_s: f64,
    /// landing: largest start offset from the marker [m] (drawn uniformly over the disc, seeded).
    pub start_offset_max_m: f64,
    /// hover: time after entering the hover phase before the statistics window opens [s].
    pub hover_settle_s: f64,
    /// hover/landing: the pad's true heading at t = 0 (its north axis from NED north, about
    /// down) [rad]. Truth only: the flight stack measures it from the marker.
    pub pad_yaw_rad: f64,
    /// hover/landing: the pad's true velocity over the ground, [north, east] [m/s] (a moving
    /// platform; 0 = still).
    #[serde(deserialize_with = "exact_len::array")]
    pub pad_velocity_m_s: [f64; 2],
    /// hover/landing: the pad's true turn rate about down [rad/s]; its velocity turns with it.
    pub pad_yaw_rate_rad_s: f64,
    /// hover/landing: time at which a moving pad passes the NED origin (where the vehicle
    /// starts, within `start_offset_max_m`) [s].
    pub pad_pass_time_s: f64,
    /// hover/landing: the simulated camera, "rendered" (frames rendered and searched by ArUco;
    /// the default and the reference) or "projected" (the pad's marker corners projected
    /// through the calibrated camera with noise and dropout fitted to the rendered pipeline,
    /// fed to the same pose stage; docs/projected-camera.md).
    pub camera: quadd_sim::CameraModel,
    /// hover/landing partial occlusion: ids of pad markers covered for the whole run (the
    /// synthetic camera does not draw them; the stack keeps the full pad layout).
    pub hidden_marker_ids: Vec<i32>,
    /// hover/landing partial occlusion: cover `hidden_marker_ids` only while the camera is
    /// below this height [m] (e.g. 1.6: through the descent); 0 = the whole run.
    pub hidden_marker_below_m: f64,
}

impl Default for SimSection {
    fn default() -> Self {
        // The "paper-like" sensor profile of the vision scenarios (quadd_sim::profile).
        let paper_like = quadd_sim::SimConfig::default();
        let imu = paper_like.imu;
        Self {
            scenario: "landing".into(),
            duration_s: 0.0,
            seed: 1,
            integrator: quadd_dynamics::integrate::Method::default(),
            rtol: 1e-9,
            atol: 1e-12,
            h_max_s: 0.1,
            imu_gyro_noise_density: imu.gyro_noise_density,
            imu_gyro_bias_random_walk: imu.gyro_bias_random_walk,
            imu_gyro_initial_bias_std: imu.gyro_initial_bias_std,
            imu_accel_noise_density: imu.accel_noise_density,
            imu_accel_bias_random_walk: imu.accel_bias_random_walk,
            imu_accel_initial_bias_std: imu.accel_initial_bias_std,
            imu_mag_field_ned_gauss: imu.mag_field_ned_gauss,
            imu_mag_noise_std_gauss: imu.mag_noise_std_gauss,
            baro_noise_std_m: paper_like.baro.noise_std_m,
            baro_resolution_m: paper_like.baro.resolution_m,
            gusts: paper_like.gusts,
            gust_interval_s: paper_like.gust_interval_s,
            gust_peak_m_s: paper_like.gust_peak_m_s,
            gust_duration_s: paper_like.gust_duration_s,
            accel_fault_body_m_s2: [0.0; 3],
            accel_fault_after_hover_s: 1.0,
            occlusion_duration_s: 0.0,
            occlusion_after_descent_s: 0.0,
            start_offset_max_m: 1.0,
            hover_settle_s: 3.0,
            pad_yaw_rad: paper_like.pad_yaw_rad,
            pad_velocity_m_s: paper_like.pad_velocity_m_s,
            pad_yaw_rate_rad_s: paper_like.pad_yaw_rate_rad_s,
            pad_pass_time_s: paper_like.pad_pass_time_s,
            camera: paper_like.camera,
            hidden_marker_ids: Vec::new(),
            hidden_marker_below_m: 0.0,
        }
    }
}

impl SimSection {
    /// The IMU model configuration.
    pub fn imu(&self) -> ImuConfig {
        ImuConfig {
            gyro_noise_density: self.imu_gyro_noise_density,
            gyro_bias_random_walk: self.imu_gyro_bias_random_walk,
            gyro_initial_bias_std: self.imu_gyro_initial_bias_std,
            accel_noise_density: self.imu_accel_noise_density,
            accel_bias_random_walk: self.imu_accel_bias_random_walk,
            accel_initial_bias_std: self.imu_accel_initial_bias_std,
            mag_field_ned_gauss: self.imu_mag_field_ned_gauss,
            mag_noise_std_gauss: self.imu_mag_noise_std_gauss,
        }
    }
}

/// `[link]`: the MAVLink link of `--hardware`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinkSection {
    /// Serial device (`--hardware DEVICE` overrides), e.g. /dev/rfcomm0.
    pub device: String,
    /// Baud rate [bit/s] (`--baud` overrides).
    pub baud: u32,
    /// Torque profile: the thrust that is throttle 1 [N]; unset = 4bΩ_max² of `[vehicle]`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub thrust_max_n: Option<f64>,
    /// Torque profile: the moments that are controls ±1, body FRD [N·m]; unset = from
    /// `[vehicle]` with S = Ω_max² − Ω_min²: plus [l b S, l b S, 2 d S], x [√2 l b S, √2 l b S, 2 d S].
    #[serde(skip_serializing_if = "Option::is_none")]
    #[serde(default, deserialize_with = "exact_len::option_array")]
    pub moment_max_nm: Option<[f64; 3]>,
    /// What quadd sends the vehicle: `"torque"` (SET_ACTUATOR_CONTROL_TARGET: quadd is the
    /// attitude controller), `"attitude"` (SET_ATTITUDE_TARGET: the autopilot's inner loop tracks
    /// quadd's attitude and thrust) or `"landing-target"` (LANDING_TARGET: the autopilot lands
    /// itself on quadd's marker fixes).
    pub profile: quadd_link::CommandProfile,
    /// The vehicle's autopilot: `"px4"`, `"ardupilot"` or `"generic"` (no flight modes: it
    /// takes the setpoints as they come). It sets the mode changes, the command meanings and the
    /// LANDING_TARGET frame (docs/hardware.md).
    pub autopilot: quadd_link::Autopilot,
    /// Our MAVLink system id.
    pub system_id: u8,
    /// Our MAVLink component id (191 = MAV_COMP_ID_ONBOARD_COMPUTER).
    pub component_id: u8,
    /// The vehicle's system id: frames from other systems are counted and ignored.
    pub vehicle_system_id: u8,
    /// The autopilot's component id: the target of every setpoint and command.
    pub vehicle_component_id: u8,
    /// Attitude profile: the normalized thrust that hovers the vehicle (PX4 MPC_THR_HOVER,
    /// ArduPilot MOT_THST_HOVER); thrust u is sent as u / (m g) · hover_thrust. Unset = m g / (4 b
    /// Ω_max²) of `[vehicle]`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hover_thrust: Option<f64>,
    /// Attitude profile: the time constant of the autopilot's roll/pitch attitude loop [s], the
    /// lag the outer loop is designed for. Unset = that of the autopilot's default gains
    /// (`quadd_dynamics::inner_loop`: PX4 1/MC_ROLL_P + 1/25 s = 0.194 s, ArduPilot
    /// 1/ATC_ANG_RLL_P + 1/25 s = 0.262 s, generic 0.2 s).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub inner_loop_time_constant_s: Option<f64>,
    /// At start-up, ask the vehicle for the telemetry the stack needs with
    /// MAV_CMD_SET_MESSAGE_INTERVAL (`imu_rate_hz`, `baro_rate_hz`; LOCAL_POSITION_NED for the
    /// landing-target profile), checked against the line's budget.
    pub request_message_rates: bool,
    /// IMU telemetry rate to ask for (HIGHRES_IMU) [Hz].
    pub imu_rate_hz: f64,
    /// Barometer telemetry rate to ask for (SCALED_PRESSURE) [Hz].
    pub baro_rate_hz: f64,
}

impl Default for LinkSection {
    fn default() -> Self {
        let ids = quadd_link::LinkConfig::default();
        Self {
            device: String::new(),
            baud: 115_200,
            thrust_max_n: None,
            moment_max_nm: None,
            profile: quadd_link::CommandProfile::Torque,
            autopilot: quadd_link::Autopilot::Generic,
            system_id: ids.system_id,
            component_id: ids.component_id,
            vehicle_system_id: ids.vehicle_system_id,
            vehicle_component_id: ids.vehicle_component_id,
            hover_thrust: None,
            inner_loop_time_constant_s: None,
            request_message_rates: true,
            imu_rate_hz: 50.0,
            baro_rate_hz: 10.0,
        }
    }
}

/// The landing mission's defaults: the flight stack's (`quadd_flight::FlightConfig`'s mission,
/// the mission crate's defaults with the flight profile's gear height, climb and search
/// height). The `[mission]` keys of the landing default to them, so the file and the stack
/// cannot disagree.
pub(crate) fn landing_defaults() -> quadd_controller::mission::MissionConfig {
    quadd_flight::FlightConfig::default().mission
}

/// `[mission]`: the vision mission (§6.3) and the paper's examples (§6.2, pinned defaults).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MissionSection {
    /// Hover height above the marker [m] (paper §6.3: 1.5 m), in `hover`, `landing` and
    /// `--hardware`.
    pub hover_height_m: f64,
    /// Climb rate of the take-off [m/s].
    pub climb_rate_m_s: f64,
    /// Time at hover height waiting for the marker before the search [s].
    pub acquire_timeout_s: f64,
    /// Height of the search climb [m].
    pub search_height_m: f64,
    /// Yaw rate of the search turn [rad/s] (0: no turn).
    pub search_yaw_rate_rad_s: f64,
    /// Searching this long without a marker lands in place [s].
    pub search_timeout_s: f64,
    /// Horizontal error within which the vehicle counts as over the marker [m].
    pub centred_tolerance_m: f64,
    /// Hold time over the marker before the descent [s].
    pub hover_hold_s: f64,
    /// Descent rate above `slow_height_m` [m/s] (also the land-in-place descent of a Ctrl-C on
    /// `--hardware`).
    pub descent_rate_m_s: f64,
    /// Descent rate below `slow_height_m` [m/s].
    pub final_descent_rate_m_s: f64,
    /// Height above the pad below which the descent slows [m].
    pub slow_height_m: f64,
    /// Horizontal error beyond which the descent pauses to re-centre [m].
    pub descent_max_error_m: f64,
    /// No marker fix for this long counts as lost: hold, re-acquire [s].
    pub marker_lost_after_s: f64,
    /// Lost for this long lands in place (exit 1) [s].
    pub land_in_place_after_s: f64,
    /// Example 1 initial attitude ξ(0) = [φ, θ, ψ] [rad] (pinned: [π/6, −π/6, 0]).
    #[serde(deserialize_with = "exact_len::array")]
    pub example1_attitude_rad: [f64; 3],
    /// Example 1 initial and desired z(0) = z_d, NED [m] (pinned: −10).
    pub example1_z_m: f64,
    /// Examples 2–3 disturbance torque, body FRD [N·m] (pinned: [2, 2, 0]).
    #[serde(deserialize_with = "exact_len::array")]
    pub example2_torque_nm: [f64; 3],
    /// Examples 2–3 disturbance start [s] (pinned: 5).
    pub example2_torque_start_s: f64,
    /// Examples 2–3 disturbance end (exclusive) [s] (pinned: 7).
    pub example2_torque_end_s: f64,
    /// hover/landing and `--hardware`: turn to the pad's measured heading over the pad and
    /// touch down on it.
    pub align_yaw: bool,
    /// Largest heading-setpoint rate while turning to the pad's heading [rad/s].
    pub align_yaw_rate_rad_s: f64,
    /// The descent starts only with the heading within this of the pad's (with `align_yaw`)
    /// [rad].
    pub align_yaw_tolerance_rad: f64,
    /// Height of the centre of mass above the ground when the vehicle rests on its landing gear
    /// [m]: the altitude the barometer starts from, the touchdown height the mission detects,
    /// and (simulation, emulator) the gear the vehicle stands on.
    pub landed_height_m: f64,
}

impl Default for MissionSection {
    fn default() -> Self {
        let landing = landing_defaults();
        Self {
            hover_height_m: landing.hover_height_m,
            climb_rate_m_s: landing.climb_rate_m_s,
            acquire_timeout_s: landing.acquire_timeout_s,
            search_height_m: landing.search_height_m,
            search_yaw_rate_rad_s: landing.search_yaw_rate_rad_s,
            search_timeout_s: landing.search_timeout_s,
            centred_tolerance_m: landing.centred_tolerance_m,
            hover_hold_s: landing.hover_hold_s,
            descent_rate_m_s: landing.descent_rate_m_s,
            final_descent_rate_m_s: landing.final_descent_rate_m_s,
            slow_height_m: landing.slow_height_m,
            descent_max_error_m: landing.descent_max_error_m,
            marker_lost_after_s: landing.marker_lost_after_s,
            land_in_place_after_s: landing.land_in_place_after_s,
            example1_attitude_rad: [FRAC_PI_6, -FRAC_PI_6, 0.0],
            example1_z_m: -10.0,
            example2_torque_nm: [2.0, 2.0, 0.0],
            example2_torque_start_s: 5.0,
            example2_torque_end_s: 7.0,
            align_yaw: landing.align_yaw,
            align_yaw_rate_rad_s: landing.align_yaw_rate_rad_s,
            align_yaw_tolerance_rad: landing.align_yaw_tolerance_rad,
            landed_height_m: landing.landed_height_m,
        }
    }
}

/// `[failsafe]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FailsafeSection {
    /// Abort the run (exit 1) when |φ| or |θ| exceeds this [rad].
    pub max_tilt_rad: f64,
    /// `--hardware`: the link counts as lost after this long without telemetry [s]; the daemon
    /// then stops commanding, reports and exits 1.
    pub link_lost_after_s: f64,
    /// Vision scenarios and `--hardware`: the estimator is declared invalid (`imu_stale`, the
    /// failsafe descent) after this long without an accepted IMU sample [s]
    /// (`quadd_flight::health::HealthConfig::imu_timeout_s`).
    pub imu_timeout_s: f64,
    /// Report (event `failsafe_deadline_misses`) after this many consecutive deadline misses.
    pub max_consecutive_deadline_misses: u32,
    /// Abort the run (exit 1) when that happens, instead of only reporting.
    pub abort_on_deadline_misses: bool,
    /// `--hardware`: after the first Ctrl-C (SIGINT/SIGTERM/SIGHUP) the vehicle lands in place;
    /// if it has not disarmed this long after that request, quadd forces the disarm (event
    /// `failsafe_land_timeout`) and exits 1 [s], in (0, 3600].
    pub land_timeout_s: f64,
}

impl Default for FailsafeSection {
    fn default() -> Self {
        Self {
            max_tilt_rad: 1.2,
            link_lost_after_s: 0.5,
            imu_timeout_s: 0.1,
            max_consecutive_deadline_misses: 20,
            abort_on_deadline_misses: false,
            land_timeout_s: 30.0,
        }
    }
}

/// `[log]`: the MCAP recorder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LogSection {
    /// MCAP file (`--log` overrides); empty = `quadd-<scenario>.mcap` in the current directory.
    pub path: String,
    /// Uncompressed bytes per zstd chunk [B]; each finished chunk is flushed to the file, so a
    /// killed process loses at most one chunk.
    pub chunk_size_bytes: u64,
    /// zstd compression level [1..19].
    pub zstd_level: u32,
    /// Recorder queue capacity [ticks]. Real time: a full queue drops the tick's messages (the
    /// summary counts them); lockstep sim: the loop waits, so the log is complete.
    pub queue_capacity_ticks: u32,
    /// Vision scenarios: log every n-th processed camera frame on `/camera/image`
    /// (`foxglove.CompressedImage`) [frames]; 0 logs none. The default 6 gives 5 Hz from the
    /// 30 Hz camera. Optional work: dropped (counted) when the recorder falls behind in real
    /// time, and stopped for the rest of the run by the deadline-miss failsafe.
    pub image_every_n_frames: u32,
    /// Encoding of the logged images: `"jpeg"` or `"png"` (lossless, ≈ 5x larger on the noisy
    /// synthetic frames).
    pub image_format: ImageFormat,
    /// JPEG quality of the logged images [1..100].
    pub image_jpeg_quality: u32,
}

impl Default for LogSection {
    fn default() -> Self {
        Self {
            path: String::new(),
            chunk_size_bytes: 64 * 1024,
            zstd_level: 3,
            queue_capacity_ticks: 2048,
            image_every_n_frames: 6,
            image_format: ImageFormat::Jpeg,
            image_jpeg_quality: 90,
        }
    }
}
