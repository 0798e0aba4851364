//! The configuration: one TOML file with the sections `vehicle`, `truth`, `camera`, `pad`,
//! `controller`, `loop`, `sim`, `link`, `mission`, `failsafe` and `log`
//! (docs/configuration.md, docs/vehicle.md). Every key has a
//! default and its unit in its name or in its documentation ([`KEYS`], which
//! `quadd --print-config` prints as comments). Unknown keys, wrong types and out-of-range values
//! are errors that name the file, the line and the key ("parse, don't validate": a [`Config`]
//! that exists is valid).
//! Command-line flags override the file (see [`crate::cli::Overrides`]).

use std::f64::consts::FRAC_PI_6;
use std::fmt::Write as _;
use std::path::Path;

use quadd_dynamics::Params;
use quadd_dynamics::sensors::ImuConfig;
use quadd_vision::camera::{CameraConfig, ExtrinsicsConfig, Intrinsics};
use quadd_vision::pad::PadConfig;
use serde::{Deserialize, Serialize};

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
    fn read_calibration(&mut self) -> Result<(), Invalid> {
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
fn landing_defaults() -> quadd_controller::mission::MissionConfig {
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

/// Encoding of the logged camera images (`log.image_format`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ImageFormat {
    /// JPEG (lossy), at `log.image_jpeg_quality`.
    Jpeg,
    /// PNG (lossless).
    Png,
}

impl ImageFormat {
    /// The `format` of `foxglove.CompressedImage`.
    pub fn name(self) -> &'static str {
        match self {
            ImageFormat::Jpeg => "jpeg",
            ImageFormat::Png => "png",
        }
    }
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

/// Every key with its documentation (unit included), in print order. `--print-config` prints
/// these as comments; a test checks that it covers exactly the serialized keys.
pub const KEYS: &[(&str, &str, &str)] = &[
    ("vehicle", "m", "mass [kg] (Table 1: 0.8)"),
    (
        "vehicle",
        "l",
        "arm length, rotor to centre of mass [m] (Table 1: 0.27)",
    ),
    (
        "vehicle",
        "jx",
        "roll inertia J_alpha [kg m^2] (Table 1: 0.0078)",
    ),
    (
        "vehicle",
        "jy",
        "pitch inertia J_beta [kg m^2] (Table 1: 0.0080)",
    ),
    (
        "vehicle",
        "jz",
        "yaw inertia J_gamma [kg m^2] (Table 1: 0.034)",
    ),
    (
        "vehicle",
        "b",
        "thrust factor, T = b Omega^2 [N s^2] (Table 1: 2.88e-7)",
    ),
    (
        "vehicle",
        "d",
        "rotor drag torque factor [N m s^2] (Table 1: 8.64e-9)",
    ),
    ("vehicle", "g", "gravity [m/s^2]"),
    (
        "vehicle",
        "rotor_speed_min_rad_s",
        "idle rotor speed [rad/s]",
    ),
    (
        "vehicle",
        "rotor_speed_max_rad_s",
        "maximum rotor speed [rad/s]",
    ),
    (
        "vehicle",
        "motor_time_constant_s",
        "first-order motor lag [s] (0: ideal rotors)",
    ),
    (
        "vehicle",
        "linear_drag_n_s_per_m",
        "linear drag per NED axis [N s/m] (paper: 0)",
    ),
    (
        "vehicle",
        "ground_effect",
        "Cheeseman-Bennett ground effect on/off",
    ),
    (
        "vehicle",
        "rotor_radius_m",
        "rotor radius for the ground effect [m]",
    ),
    (
        "vehicle",
        "frame",
        "rotor layout: \"plus\" (eq. 12 as printed: rotor 1 left, 2 back, 3 right, 4 front) or \"x\" (rotors at 45 deg, arm l: 1 front-right, 2 back-right, 3 back-left, 4 front-left)",
    ),
    (
        "truth",
        "<vehicle key>",
        "sim only: any vehicle key, for the simulated vehicle where it differs from the designed-for one [as the vehicle key]",
    ),
    (
        "truth",
        TRUTH_CAMERA_LATENCY,
        "sim only: the true camera latency [s] where it differs from camera.latency_s",
    ),
    ("camera", "width_px", "image width [px]"),
    ("camera", "height_px", "image height [px]"),
    ("camera", "fx_px", "focal length along image x [px]"),
    ("camera", "fy_px", "focal length along image y [px]"),
    ("camera", "cx_px", "principal point x [px]"),
    ("camera", "cy_px", "principal point y [px]"),
    (
        "camera",
        "distortion",
        "OpenCV distortion [k1, k2, p1, p2, k3]",
    ),
    (
        "camera",
        "calibration_file",
        "OpenCV calibration YAML (quadd calibrate; --calibration sets it), replaces the intrinsics; \"\" = none",
    ),
    (
        "camera",
        "mount_position_m",
        "optical centre in the body frame FRD [m]",
    ),
    (
        "camera",
        "mount_rpy_rad",
        "R_bc = R(rpy) R_down about the body axes [rad]; 0 = straight down, image top to the nose",
    ),
    (
        "camera",
        "rate_hz",
        "frame rate [Hz]; /vision/marker per frame",
    ),
    (
        "camera",
        "latency_s",
        "capture-to-delivery latency the estimator compensates [s] (at most 0.3)",
    ),
    (
        "pad",
        "dictionary",
        "OpenCV predefined ArUco/AprilTag dictionary, e.g. \"DICT_4X4_50\", \"DICT_APRILTAG_36h11\"",
    ),
    (
        "pad",
        "markers",
        "array of tables: id, size_m (the black square's side), north_m, east_m (its centre from the touchdown point, pad frame) [m]",
    ),
    (
        "controller",
        "attitude_k_nm_per_rad",
        "Lemma 1 gain K = diag(..) [N m/rad] (eq. 15)",
    ),
    (
        "controller",
        "attitude_b_nm_s_per_rad",
        "Lemma 1 gain B = diag(..) [N m s/rad] (eq. 15)",
    ),
    (
        "controller",
        "altitude_alpha_per_s2",
        "Lemma 2 gain alpha [1/s^2] (eq. 19)",
    ),
    (
        "controller",
        "altitude_beta_per_s",
        "Lemma 2 gain beta [1/s] (eq. 19)",
    ),
    (
        "controller",
        "lqr_q_diag",
        "mode-2 LQR state weights Q = diag(..), pinned state order",
    ),
    (
        "controller",
        "lqr_r_diag",
        "mode-2 LQR input weights R = diag(..) for [u1, Ma, Mb, Mg]",
    ),
    (
        "controller",
        "mode2_switch_time_s",
        "example3: switch to mode 2 at this time [s]",
    ),
    (
        "controller",
        "blend_s",
        "bumpless blend after a mode switch [s] (0: hard switch)",
    ),
    (
        "controller",
        "gust_feedforward_time_constant_s",
        "vision flight: gust feed-forward observer time constant [s]",
    ),
    (
        "controller",
        "gust_feedforward_deadband_m_s2",
        "vision flight: gust feed-forward dead band [m/s²]",
    ),
    (
        "controller",
        "gust_feedforward_limit_m_s2",
        "vision flight: largest disturbance the gust feed-forward cancels [m/s²] (0: off)",
    ),
    ("loop", "rate_hz", "tick rate [Hz]"),
    (
        "loop",
        "physics_step_s",
        "physics sub-step [s]; the period must be a whole number of them",
    ),
    (
        "loop",
        "realtime",
        "pace ticks on the wall clock (--realtime sets it)",
    ),
    (
        "loop",
        "realtime_priority",
        "SCHED_FIFO priority in real time [1..99]",
    ),
    (
        "loop",
        "cpu",
        "CPU for the loop thread in real time (-1: last online CPU, -2: no pinning)",
    ),
    ("loop", "lock_memory", "mlockall in real time"),
    (
        "loop",
        "instance",
        "iceoryx2 services are quadd/<instance>/<topic> (--instance sets it)",
    ),
    (
        "sim",
        "scenario",
        "scenario when --scenario is not given: landing, hover, example1..3",
    ),
    (
        "sim",
        "duration_s",
        "simulated duration [s], at most 86400 (one day); 0 = the scenario's own (10, 20, 30 or 60 s)",
    ),
    (
        "sim",
        "seed",
        "seed of every random stream (--seed sets it)",
    ),
    (
        "sim",
        "integrator",
        "paper profile's integrator: radau5 (implicit Radau IIA, order 5; lands on the ticks, sub-steps from its collocation polynomial) or dopri5 (explicit Dormand-Prince 5(4); lands on every physics step)",
    ),
    (
        "sim",
        "rtol",
        "paper profile's integrator: relative tolerance [-]",
    ),
    (
        "sim",
        "atol",
        "paper profile's integrator: absolute tolerance [state units]",
    ),
    (
        "sim",
        "h_max_s",
        "paper profile's integrator: largest step [s] (the landings on ticks or physics steps bound it too)",
    ),
    (
        "sim",
        "imu_gyro_noise_density",
        "gyro white noise [rad/s/sqrt(Hz)]",
    ),
    (
        "sim",
        "imu_gyro_bias_random_walk",
        "gyro bias random walk [rad/s^2/sqrt(Hz)]",
    ),
    (
        "sim",
        "imu_gyro_initial_bias_std",
        "gyro initial bias std [rad/s]",
    ),
    (
        "sim",
        "imu_accel_noise_density",
        "accelerometer white noise [m/s^2/sqrt(Hz)]",
    ),
    (
        "sim",
        "imu_accel_bias_random_walk",
        "accelerometer bias random walk [m/s^3/sqrt(Hz)]",
    ),
    (
        "sim",
        "imu_accel_initial_bias_std",
        "accelerometer initial bias std [m/s^2]",
    ),
    (
        "sim",
        "imu_mag_field_ned_gauss",
        "Earth magnetic field, NED [gauss]",
    ),
    (
        "sim",
        "imu_mag_noise_std_gauss",
        "magnetometer white noise per sample [gauss]",
    ),
    (
        "sim",
        "baro_noise_std_m",
        "hover/landing: barometer white noise [m]",
    ),
    (
        "sim",
        "baro_resolution_m",
        "hover/landing: barometer quantization [m] (0 = none)",
    ),
    (
        "sim",
        "gusts",
        "hover/landing: seeded 1-cos wind gusts on/off",
    ),
    (
        "sim",
        "gust_interval_s",
        "hover/landing: mean time between gusts [s]",
    ),
    (
        "sim",
        "gust_peak_m_s",
        "hover/landing: largest gust peak [m/s] (each draws 50-100 %)",
    ),
    ("sim", "gust_duration_s", "hover/landing: gust duration [s]"),
    (
        "sim",
        "accel_fault_body_m_s2",
        "hover/landing fault injection: accelerometer offset, body FRD [m/s^2] (0 = none)",
    ),
    (
        "sim",
        "accel_fault_after_hover_s",
        "hover/landing fault injection: delay after entering the hover hold [s]",
    ),
    (
        "sim",
        "occlusion_duration_s",
        "hover/landing fault injection: the marker is covered this long in the descent [s] (0 = never)",
    ),
    (
        "sim",
        "occlusion_after_descent_s",
        "hover/landing fault injection: delay after the descent starts before the occlusion [s]",
    ),
    (
        "sim",
        "start_offset_max_m",
        "landing: largest start offset from the marker [m] (uniform over the disc, seeded)",
    ),
    (
        "sim",
        "hover_settle_s",
        "hover: time after entering the hover before the statistics window opens [s]",
    ),
    (
        "sim",
        "pad_yaw_rad",
        "hover/landing: the pad's true heading at t = 0 [rad] (truth; the stack measures it)",
    ),
    (
        "sim",
        "pad_velocity_m_s",
        "hover/landing: the pad's true velocity [north, east] [m/s] (0 = still)",
    ),
    (
        "sim",
        "pad_yaw_rate_rad_s",
        "hover/landing: the pad's true turn rate [rad/s] (its velocity turns with it)",
    ),
    (
        "sim",
        "pad_pass_time_s",
        "hover/landing: time a moving pad passes the NED origin, where the vehicle starts [s]",
    ),
    (
        "sim",
        "camera",
        "hover/landing: simulated camera, \"rendered\" (ArUco on rendered frames, the reference) or \"projected\" (fitted corner model, docs/projected-camera.md)",
    ),
    (
        "sim",
        "hidden_marker_ids",
        "hover/landing partial occlusion: ids of pad markers covered (e.g. [0])",
    ),
    (
        "sim",
        "hidden_marker_below_m",
        "hover/landing partial occlusion: cover them only below this camera height [m] (0 = whole run)",
    ),
    (
        "link",
        "device",
        "serial device of --hardware (--hardware sets it)",
    ),
    ("link", "baud", "baud rate [bit/s] (--baud sets it)"),
    (
        "link",
        "thrust_max_n",
        "torque profile: thrust at throttle 1 [N]; unset = 4 b Omega_max^2",
    ),
    (
        "link",
        "moment_max_nm",
        "torque profile: moments at controls +-1 [N m]; unset = from [vehicle] (docs/vehicle.md)",
    ),
    (
        "link",
        "profile",
        "what quadd sends: \"torque\" (SET_ACTUATOR_CONTROL_TARGET), \"attitude\" (SET_ATTITUDE_TARGET, the autopilot's inner loop) or \"landing-target\" (LANDING_TARGET, the autopilot's own precision landing) (docs/hardware.md)",
    ),
    (
        "link",
        "autopilot",
        "the vehicle's autopilot: \"px4\", \"ardupilot\" or \"generic\" (modes, command meanings, LANDING_TARGET frame)",
    ),
    ("link", "system_id", "our MAVLink system id"),
    (
        "link",
        "component_id",
        "our MAVLink component id (191 = onboard computer)",
    ),
    (
        "link",
        "vehicle_system_id",
        "the vehicle's system id (frames of other systems are ignored)",
    ),
    (
        "link",
        "vehicle_component_id",
        "the autopilot's component id (the target of setpoints and commands)",
    ),
    (
        "link",
        "hover_thrust",
        "attitude profile: normalized hover thrust (PX4 MPC_THR_HOVER, ArduPilot MOT_THST_HOVER); unset = m g / (4 b Omega_max^2)",
    ),
    (
        "link",
        "inner_loop_time_constant_s",
        "attitude profile: the autopilot's roll/pitch attitude-loop time constant the outer loop is designed for [s]; unset = its default gains' (px4 0.194, ardupilot 0.262, generic 0.2)",
    ),
    (
        "link",
        "request_message_rates",
        "ask the vehicle for the telemetry rates the stack needs (MAV_CMD_SET_MESSAGE_INTERVAL) at start-up",
    ),
    ("link", "imu_rate_hz", "HIGHRES_IMU rate to ask for [Hz]"),
    (
        "link",
        "baro_rate_hz",
        "SCALED_PRESSURE rate to ask for [Hz]",
    ),
    (
        "mission",
        "hover_height_m",
        "hover height [m]: above the marker (hover, landing), above the start (--hardware)",
    ),
    (
        "mission",
        "climb_rate_m_s",
        "climb rate of the take-off [m/s]",
    ),
    (
        "mission",
        "acquire_timeout_s",
        "wait at hover height for the marker before searching [s]",
    ),
    (
        "mission",
        "search_height_m",
        "height of the search climb [m]",
    ),
    (
        "mission",
        "search_yaw_rate_rad_s",
        "yaw rate of the search turn [rad/s] (0: no turn)",
    ),
    (
        "mission",
        "search_timeout_s",
        "search this long without a marker = land in place [s]",
    ),
    (
        "mission",
        "centred_tolerance_m",
        "horizontal error within which the vehicle is over the marker [m]",
    ),
    (
        "mission",
        "hover_hold_s",
        "hold over the marker this long before the descent [s]",
    ),
    (
        "mission",
        "descent_rate_m_s",
        "descent rate above slow_height_m (and of a Ctrl-C landing) [m/s]",
    ),
    (
        "mission",
        "final_descent_rate_m_s",
        "descent rate below slow_height_m [m/s]",
    ),
    (
        "mission",
        "slow_height_m",
        "height above the pad below which the descent slows [m]",
    ),
    (
        "mission",
        "descent_max_error_m",
        "horizontal error beyond which the descent pauses to re-centre [m]",
    ),
    (
        "mission",
        "marker_lost_after_s",
        "no marker fix this long = lost: hold and re-acquire [s]",
    ),
    (
        "mission",
        "land_in_place_after_s",
        "lost this long = land in place (exit 1) [s]",
    ),
    (
        "mission",
        "example1_attitude_rad",
        "Example 1 initial attitude [phi, theta, psi] [rad]",
    ),
    (
        "mission",
        "example1_z_m",
        "Example 1 initial and desired z, NED [m]",
    ),
    (
        "mission",
        "example2_torque_nm",
        "Examples 2-3 disturbance torque, body FRD [N m]",
    ),
    (
        "mission",
        "example2_torque_start_s",
        "Examples 2-3 disturbance start [s]",
    ),
    (
        "mission",
        "example2_torque_end_s",
        "Examples 2-3 disturbance end, exclusive [s]",
    ),
    (
        "mission",
        "align_yaw",
        "turn to the pad's measured heading over the pad and touch down on it",
    ),
    (
        "mission",
        "align_yaw_rate_rad_s",
        "largest heading-setpoint rate turning to the pad's heading [rad/s]",
    ),
    (
        "mission",
        "align_yaw_tolerance_rad",
        "with align_yaw the descent starts only with the heading within this of the pad's [rad]",
    ),
    (
        "mission",
        "landed_height_m",
        "centre of mass above the ground resting on the landing gear [m]: the barometer's start \
         altitude, the touchdown height, the simulated gear",
    ),
    (
        "failsafe",
        "max_tilt_rad",
        "abort the run (exit 1) when |phi| or |theta| exceeds this [rad]",
    ),
    (
        "failsafe",
        "link_lost_after_s",
        "--hardware: no telemetry this long = link lost [s]",
    ),
    (
        "failsafe",
        "imu_timeout_s",
        "no IMU sample this long = estimator invalid, failsafe descent [s]",
    ),
    (
        "failsafe",
        "max_consecutive_deadline_misses",
        "report after this many misses in a row",
    ),
    (
        "failsafe",
        "abort_on_deadline_misses",
        "abort (exit 1) instead of only reporting",
    ),
    (
        "failsafe",
        "land_timeout_s",
        "--hardware: no disarm this long after the first Ctrl-C = forced disarm, exit 1 [s]",
    ),
    (
        "log",
        "path",
        "MCAP file (--log sets it); empty = quadd-<scenario>.mcap",
    ),
    (
        "log",
        "chunk_size_bytes",
        "uncompressed bytes per zstd chunk, flushed per chunk [B]",
    ),
    ("log", "zstd_level", "zstd level [1..19]"),
    (
        "log",
        "queue_capacity_ticks",
        "recorder queue [ticks]; real time drops when full",
    ),
    (
        "log",
        "image_every_n_frames",
        "hover/landing: log every n-th camera frame on /camera/image [frames]; 0 = none",
    ),
    (
        "log",
        "image_format",
        "encoding of the logged images: \"jpeg\" or \"png\"",
    ),
    (
        "log",
        "image_jpeg_quality",
        "JPEG quality of the logged images [1..100]",
    ),
];

/// The section order of the file.
pub const SECTIONS: [&str; 11] = [
    "vehicle",
    "truth",
    "camera",
    "pad",
    "controller",
    "loop",
    "sim",
    "link",
    "mission",
    "failsafe",
    "log",
];

/// A configuration that failed to load. Displays as `file:line:column: key: message`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{file}{}: `{}`: {}", location(*.line, *.column), clip(key), clip(message))]
pub struct ConfigError {
    /// The file (or `<defaults>` / `<command line>`).
    pub file: String,
    /// 1-based line of the offending key or value, when known.
    pub line: Option<usize>,
    /// 1-based column, when known.
    pub column: Option<usize>,
    /// Dotted key, e.g. `loop.rate_hz`.
    pub key: String,
    /// What is wrong.
    pub message: String,
}

/// The longest simulated run [s] (`sim.duration_s`, `--duration`): one day, 17.3 million ticks
/// at 200 Hz.
pub const MAX_DURATION_S: f64 = 86_400.0;

/// The largest configuration file [`Config::load`] reads [bytes]: 1 MiB, a hundred times the
/// documented default configuration.
pub const MAX_CONFIG_BYTES: u64 = 1 << 20;

/// The longest key or message text a [`ConfigError`] shows [chars]; longer ones (a 50 MB string
/// value echoed by the TOML parser) are cut, saying how long they were.
const MAX_SHOWN_CHARS: usize = 200;

/// `text` cut to [`MAX_SHOWN_CHARS`] characters, with its full length when cut.
fn clip(text: &str) -> std::borrow::Cow<'_, str> {
    match text.char_indices().nth(MAX_SHOWN_CHARS) {
        None => text.into(),
        Some((end, _)) => format!("{}… ({} bytes in all)", &text[..end], text.len()).into(),
    }
}

/// What a non-regular file is, for the refusal message.
fn file_kind(meta: &std::fs::Metadata) -> &'static str {
    use std::os::unix::fs::FileTypeExt as _;
    let t = meta.file_type();
    if t.is_dir() {
        "a directory"
    } else if t.is_fifo() {
        "a FIFO"
    } else if t.is_char_device() {
        "a character device"
    } else if t.is_block_device() {
        "a block device"
    } else if t.is_socket() {
        "a socket"
    } else {
        "not a file"
    }
}

fn location(line: Option<usize>, column: Option<usize>) -> String {
    match (line, column) {
        (Some(l), Some(c)) => format!(":{l}:{c}"),
        (Some(l), None) => format!(":{l}"),
        _ => String::new(),
    }
}

/// A range check that failed: dotted key and why.
#[derive(Debug, Clone, PartialEq)]
struct Invalid {
    key: String,
    message: String,
}

fn invalid(key: &str, message: impl Into<String>) -> Invalid {
    Invalid {
        key: key.into(),
        message: message.into(),
    }
}

impl Config {
    /// Parses and validates TOML `text`; `file` names it in errors.
    pub fn from_toml_str(text: &str, file: &str) -> Result<Self, ConfigError> {
        let parsed = text.parse::<toml::Table>().ok();
        if let Some(table) = &parsed {
            moved_keys(table).map_err(|inv| {
                let (section, key) = inv.key.split_once('.').unwrap_or(("", inv.key.as_str()));
                // An empty `[vision]` points at its header.
                let (line, column) = locate(text, section, key)
                    .or_else(|| {
                        locate_section(text, if section.is_empty() { key } else { section })
                    })
                    .unzip();
                ConfigError {
                    file: file.into(),
                    line,
                    column,
                    key: inv.key.clone(),
                    message: inv.message,
                }
            })?;
        }
        let mut config: Config = toml::from_str(text).map_err(|e| toml_error(text, file, &e))?;
        // `Params` fills a `[vehicle]` section's missing keys from Table 1's paper vehicle; the
        // keys the file leaves out are the default vehicle's (the flight profile's), as they
        // are when the section is absent.
        if let Some(toml::Value::Table(given)) = parsed.as_ref().and_then(|t| t.get("vehicle")) {
            config.vehicle = vehicle_over_defaults(given).map_err(|message| ConfigError {
                file: file.into(),
                line: locate_section(text, "vehicle").map(|l| l.0),
                column: None,
                key: "vehicle".into(),
                message,
            })?;
        }
        config
            .validate()
            .and_then(|()| config.camera.read_calibration())
            .map_err(|inv| {
                let (section, key) = inv.key.split_once('.').unwrap_or(("", inv.key.as_str()));
                let key = key.split('[').next().unwrap_or(key);
                // A key the file does not write (a check of several keys) points at its section.
                let (line, column) = locate(text, section, key)
                    .or_else(|| locate_section(text, section))
                    .unzip();
                ConfigError {
                    file: file.into(),
                    line,
                    column,
                    key: inv.key.clone(),
                    message: inv.message,
                }
            })?;
        Ok(config)
    }

    /// Reads, parses and validates the file at `path`.
    ///
    /// Only a regular file of at most [`MAX_CONFIG_BYTES`] is read: a FIFO, a device
    /// (`/dev/zero`), a directory or a larger file is refused before anything is read into
    /// memory, with a message naming the file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        use std::io::Read as _;
        let file = path.display().to_string();
        let fail = |message: String| ConfigError {
            file: file.clone(),
            line: None,
            column: None,
            key: String::new(),
            message,
        };
        let handle = std::fs::File::open(path).map_err(|e| fail(format!("cannot read: {e}")))?;
        // The type and size of the file that was opened (fstat), not of whatever the path
        // names a moment later.
        let meta = handle
            .metadata()
            .map_err(|e| fail(format!("cannot read: {e}")))?;
        if !meta.is_file() {
            return Err(fail(format!(
                "not a regular file ({}): a configuration is a TOML file",
                file_kind(&meta)
            )));
        }
        if meta.len() > MAX_CONFIG_BYTES {
            return Err(fail(format!(
                "{} bytes: a configuration file is at most {MAX_CONFIG_BYTES} bytes (1 MiB)",
                meta.len()
            )));
        }
        // The file may grow between fstat and read: never read more than the bound + 1.
        let mut bytes = Vec::new();
        handle
            .take(MAX_CONFIG_BYTES + 1)
            .read_to_end(&mut bytes)
            .map_err(|e| fail(format!("cannot read: {e}")))?;
        if bytes.len() as u64 > MAX_CONFIG_BYTES {
            return Err(fail(format!(
                "more than {MAX_CONFIG_BYTES} bytes (1 MiB): a configuration file is at most that"
            )));
        }
        let text = String::from_utf8(bytes).map_err(|e| {
            fail(format!(
                "not UTF-8 text (invalid byte at offset {})",
                e.utf8_error().valid_up_to()
            ))
        })?;
        Self::from_toml_str(&text, &file)
    }

    /// Validates a configuration built in code or changed by command-line overrides.
    /// Reads the calibration file again (`--calibration` may have set it).
    pub fn check(&mut self, origin: &str) -> Result<(), ConfigError> {
        self.validate()
            .and_then(|()| self.camera.read_calibration())
            .map_err(|inv| ConfigError {
                file: origin.into(),
                line: None,
                column: None,
                key: inv.key,
                message: inv.message,
            })
    }

    fn validate(&self) -> Result<(), Invalid> {
        self.vehicle.validate().map_err(|e| match e {
            quadd_dynamics::ParamsError::Invalid { field, value, why } => {
                invalid(&format!("vehicle.{field}"), format!("{value}: {why}"))
            }
            quadd_dynamics::ParamsError::Toml(m) => invalid("vehicle", m),
        })?;
        let c = &self.controller;
        positive_all("controller.attitude_k_nm_per_rad", &c.attitude_k_nm_per_rad)?;
        positive_all(
            "controller.attitude_b_nm_s_per_rad",
            &c.attitude_b_nm_s_per_rad,
        )?;
        positive_all(
            "controller.altitude_alpha_per_s2",
            &[c.altitude_alpha_per_s2],
        )?;
        positive_all("controller.altitude_beta_per_s", &[c.altitude_beta_per_s])?;
        positive_all("controller.lqr_q_diag", &c.lqr_q_diag)?;
        positive_all("controller.lqr_r_diag", &c.lqr_r_diag)?;
        lqr_weights_solve(&self.vehicle, &c.lqr_q_diag, &c.lqr_r_diag)?;
        non_negative("controller.mode2_switch_time_s", c.mode2_switch_time_s)?;
        non_negative("controller.blend_s", c.blend_s)?;
        positive_all(
            "controller.gust_feedforward_time_constant_s",
            &[c.gust_feedforward_time_constant_s],
        )?;
        non_negative(
            "controller.gust_feedforward_deadband_m_s2",
            c.gust_feedforward_deadband_m_s2,
        )?;
        non_negative(
            "controller.gust_feedforward_limit_m_s2",
            c.gust_feedforward_limit_m_s2,
        )?;

        let l = &self.loop_;
        if !(10..=2000).contains(&l.rate_hz) {
            return Err(invalid(
                "loop.rate_hz",
                format!("{}: must be in 10..=2000", l.rate_hz),
            ));
        }
        positive_all("loop.physics_step_s", &[l.physics_step_s])?;
        let ratio = l.period_s() / l.physics_step_s;
        if ratio > quadd_sim::profile::MAX_SUBSTEPS_PER_TICK {
            return Err(invalid(
                "loop.physics_step_s",
                format!(
                    "{}: {ratio:.0} physics steps per tick; at most {} are allowed",
                    l.physics_step_s,
                    quadd_sim::profile::MAX_SUBSTEPS_PER_TICK
                ),
            ));
        }
        if ratio < 0.999_999 || (ratio - ratio.round()).abs() > 1e-6 * ratio {
            return Err(invalid(
                "loop.physics_step_s",
                format!(
                    "{}: the tick period {} s must be a whole number (>= 1) of physics steps",
                    l.physics_step_s,
                    l.period_s()
                ),
            ));
        }
        if !(1..=99).contains(&l.realtime_priority) {
            return Err(invalid(
                "loop.realtime_priority",
                format!("{}: must be in 1..=99", l.realtime_priority),
            ));
        }
        if l.cpu < -2 {
            return Err(invalid("loop.cpu", format!("{}: must be >= -2", l.cpu)));
        }
        let name_ok = !l.instance.is_empty()
            && l.instance.len() <= 64
            && l.instance
                .chars()
                .all(|ch| ch.is_ascii_alphanumeric() || ch == '_' || ch == '-');
        if !name_ok {
            return Err(invalid(
                "loop.instance",
                format!(
                    "{:?}: must be 1..=64 characters of [A-Za-z0-9_-]",
                    l.instance
                ),
            ));
        }

        let s = &self.sim;
        if quadd_sim::ScenarioName::parse(&s.scenario).is_none() {
            return Err(invalid(
                "sim.scenario",
                format!(
                    "{:?}: expected one of {}",
                    s.scenario,
                    quadd_sim::ScenarioName::ALL_NAMES
                ),
            ));
        }
        non_negative("sim.duration_s", s.duration_s)?;
        if s.duration_s > MAX_DURATION_S {
            return Err(invalid(
                "sim.duration_s",
                format!("{}: at most {MAX_DURATION_S} s (one day)", s.duration_s),
            ));
        }
        positive_all("sim.rtol", &[s.rtol])?;
        positive_all("sim.atol", &[s.atol])?;
        positive_all("sim.h_max_s", &[s.h_max_s])?;
        for (key, v) in [
            ("sim.imu_gyro_noise_density", s.imu_gyro_noise_density),
            ("sim.imu_gyro_bias_random_walk", s.imu_gyro_bias_random_walk),
            ("sim.imu_gyro_initial_bias_std", s.imu_gyro_initial_bias_std),
            ("sim.imu_accel_noise_density", s.imu_accel_noise_density),
            (
                "sim.imu_accel_bias_random_walk",
                s.imu_accel_bias_random_walk,
            ),
            (
                "sim.imu_accel_initial_bias_std",
                s.imu_accel_initial_bias_std,
            ),
            ("sim.imu_mag_noise_std_gauss", s.imu_mag_noise_std_gauss),
        ] {
            non_negative(key, v)?;
        }
        finite_all("sim.imu_mag_field_ned_gauss", &s.imu_mag_field_ned_gauss)?;
        non_negative("sim.baro_noise_std_m", s.baro_noise_std_m)?;
        non_negative("sim.baro_resolution_m", s.baro_resolution_m)?;
        positive_all("sim.gust_interval_s", &[s.gust_interval_s])?;
        non_negative("sim.gust_peak_m_s", s.gust_peak_m_s)?;
        positive_all("sim.gust_duration_s", &[s.gust_duration_s])?;
        finite_all("sim.accel_fault_body_m_s2", &s.accel_fault_body_m_s2)?;
        non_negative("sim.accel_fault_after_hover_s", s.accel_fault_after_hover_s)?;
        non_negative("sim.occlusion_duration_s", s.occlusion_duration_s)?;
        non_negative("sim.occlusion_after_descent_s", s.occlusion_after_descent_s)?;
        non_negative("sim.start_offset_max_m", s.start_offset_max_m)?;
        non_negative("sim.hover_settle_s", s.hover_settle_s)?;
        finite_all("sim.pad_yaw_rad", &[s.pad_yaw_rad])?;
        finite_all("sim.pad_yaw_rate_rad_s", &[s.pad_yaw_rate_rad_s])?;
        finite_all("sim.pad_pass_time_s", &[s.pad_pass_time_s])?;
        finite_all("sim.pad_velocity_m_s", &s.pad_velocity_m_s)?;
        if s.pad_velocity_m_s[0].hypot(s.pad_velocity_m_s[1]) > 5.0 {
            return Err(invalid(
                "sim.pad_velocity_m_s",
                format!("{:?}: at most 5 m/s", s.pad_velocity_m_s),
            ));
        }
        if s.pad_yaw_rate_rad_s.abs() > 1.0 {
            return Err(invalid(
                "sim.pad_yaw_rate_rad_s",
                format!("{}: must be in [-1, 1] rad/s", s.pad_yaw_rate_rad_s),
            ));
        }
        non_negative("sim.hidden_marker_below_m", s.hidden_marker_below_m)?;
        let pad = &self.pad;
        if let Some(id) = s
            .hidden_marker_ids
            .iter()
            .find(|&&id| pad.marker(id).is_none())
        {
            let ids: Vec<i32> = pad.markers.iter().map(|m| m.id).collect();
            return Err(invalid(
                "sim.hidden_marker_ids",
                format!("{id}: not a marker of the pad (ids {ids:?})"),
            ));
        }
        if !(s.rtol > 0.0 && s.rtol <= 1e-2) {
            return Err(invalid(
                "sim.rtol",
                format!("{}: must be in (0, 1e-2]", s.rtol),
            ));
        }
        if !(s.atol > 0.0 && s.atol <= 1e-2) {
            return Err(invalid(
                "sim.atol",
                format!("{}: must be in (0, 1e-2]", s.atol),
            ));
        }
        let h_min = quadd_dynamics::integrate::AdaptiveConfig::default().h_min;
        if !(s.h_max_s >= 1e3 * h_min && s.h_max_s <= 1.0) {
            return Err(invalid(
                "sim.h_max_s",
                format!(
                    "{}: must be in [{}, 1] s (the integrator's smallest step is {h_min} s)",
                    s.h_max_s,
                    1e3 * h_min,
                ),
            ));
        }

        let cam = &self.camera;
        if !(cam.rate_hz.is_finite() && cam.rate_hz > 0.0 && cam.rate_hz <= f64::from(l.rate_hz)) {
            return Err(invalid(
                "camera.rate_hz",
                format!("{}: must be in (0, loop.rate_hz]", cam.rate_hz),
            ));
        }
        for (key, v) in [
            ("camera.width_px", cam.width_px),
            ("camera.height_px", cam.height_px),
        ] {
            if !(16..=8192).contains(&v) {
                return Err(invalid(key, format!("{v}: must be in 16..=8192 px")));
            }
        }
        positive_all("camera.fx_px", &[cam.fx_px])?;
        positive_all("camera.fy_px", &[cam.fy_px])?;
        finite_all("camera.cx_px", &[cam.cx_px])?;
        finite_all("camera.cy_px", &[cam.cy_px])?;
        finite_all("camera.distortion", &cam.distortion)?;
        finite_all("camera.mount_position_m", &cam.mount_position_m)?;
        if cam.mount_position_m.iter().any(|v| v.abs() > 2.0) {
            return Err(invalid(
                "camera.mount_position_m",
                format!(
                    "{:?}: at most 2 m from the centre of mass",
                    cam.mount_position_m
                ),
            ));
        }
        finite_all("camera.mount_rpy_rad", &cam.mount_rpy_rad)?;
        if cam.mount_rpy_rad[1].abs() >= 1.5 {
            return Err(invalid(
                "camera.mount_rpy_rad",
                "pitch must stay clear of the Euler singularity (|pitch| < 1.5 rad)",
            ));
        }
        non_negative("camera.latency_s", cam.latency_s)?;
        if cam.latency_s > quadd_flight::config::MAX_CAMERA_LATENCY_S {
            return Err(invalid(
                "camera.latency_s",
                format!(
                    "{} s: at most {} s (the longest delay the estimator's histories compensate)",
                    cam.latency_s,
                    quadd_flight::config::MAX_CAMERA_LATENCY_S
                ),
            ));
        }
        if let Err(e) = self.camera.from_keys().intrinsics.validate() {
            return Err(invalid("camera.fx_px", e.to_string()));
        }
        self.pad.validate().map_err(|e| {
            let key = if e.to_string().contains("dictionary") {
                "pad.dictionary"
            } else {
                "pad.markers"
            };
            invalid(key, e.to_string())
        })?;
        if let Some(t) = self.link.thrust_max_n {
            positive_all("link.thrust_max_n", &[t])?;
        }
        if let Some(m) = &self.link.moment_max_nm {
            positive_all("link.moment_max_nm", m)?;
        }
        self.checked_truth_vehicle()?;
        if let Some(lat) = self.checked_truth_camera_latency_s()? {
            non_negative("truth.camera_latency_s", lat)?;
        }
        if self.link.baud == 0 {
            return Err(invalid("link.baud", "0: must be > 0"));
        }
        if let Some(h) = self.link.hover_thrust
            && !(h.is_finite() && h > 0.0 && h < 1.0)
        {
            return Err(invalid(
                "link.hover_thrust",
                format!("{h}: must be in (0, 1) (a fraction of full thrust)"),
            ));
        }
        if let Some(tau) = self.link.inner_loop_time_constant_s
            && !(tau.is_finite() && tau > 0.045 && tau <= 2.0)
        {
            return Err(invalid(
                "link.inner_loop_time_constant_s",
                format!(
                    "{tau}: must be in (0.045, 2] s (slower than the 25 rad/s rate loop it sits \
                     on, and not so slow that no outer loop can ride on it)"
                ),
            ));
        }
        for (key, hz) in [
            ("link.imu_rate_hz", self.link.imu_rate_hz),
            ("link.baro_rate_hz", self.link.baro_rate_hz),
        ] {
            if !(hz.is_finite() && (1.0..=1000.0).contains(&hz)) {
                return Err(invalid(key, format!("{hz}: must be in [1, 1000] Hz")));
            }
        }
        {
            use quadd_link::{Autopilot, CommandProfile};
            match (self.link.profile, self.link.autopilot) {
                (CommandProfile::Torque, a @ (Autopilot::Px4 | Autopilot::ArduPilot)) => {
                    return Err(invalid(
                        "link.profile",
                        format!(
                            "\"torque\" with link.autopilot = \"{}\": {} does not accept \
                             SET_ACTUATOR_CONTROL_TARGET torque setpoints (PX4 dropped direct \
                             actuator control from offboard mode in v1.14, ArduPilot never had \
                             it); use profile = \"attitude\" or \"landing-target\"",
                            a.as_str(),
                            if a == Autopilot::Px4 {
                                "PX4"
                            } else {
                                "ArduPilot"
                            }
                        ),
                    ));
                }
                (CommandProfile::LandingTarget, Autopilot::Generic) => {
                    return Err(invalid(
                        "link.profile",
                        "\"landing-target\" needs the autopilot's own precision landing: set \
                         link.autopilot = \"px4\" or \"ardupilot\"",
                    ));
                }
                _ => {}
            }
        }
        if self.link.request_message_rates {
            let need = crate::autopilot::downlink_bytes_per_s(self);
            let have = f64::from(self.link.baud) / 10.0;
            if need > 0.8 * have {
                return Err(invalid(
                    "link.imu_rate_hz",
                    format!(
                        "{} Hz IMU and {} Hz barometer telemetry need {need:.0} B/s, more than \
                         80 % of the {have:.0} B/s link.baud = {} carries: lower the rates or \
                         raise the baud rate",
                        self.link.imu_rate_hz, self.link.baro_rate_hz, self.link.baud
                    ),
                ));
            }
        }
        if self.link.system_id == 0 || self.link.vehicle_system_id == 0 {
            return Err(invalid(
                if self.link.system_id == 0 {
                    "link.system_id"
                } else {
                    "link.vehicle_system_id"
                },
                "0: MAVLink system ids are 1..255 (0 is broadcast)",
            ));
        }

        let m = &self.mission;
        if !(m.hover_height_m.is_finite() && m.hover_height_m > 0.0 && m.hover_height_m <= 20.0) {
            return Err(invalid(
                "mission.hover_height_m",
                format!("{}: must be in (0, 20]", m.hover_height_m),
            ));
        }
        if let Err(quadd_controller::ControllerError::Invalid { what, why }) =
            self.landing_mission(landing_defaults()).validate()
        {
            return Err(invalid(what, why));
        }
        finite_all("mission.example1_attitude_rad", &m.example1_attitude_rad)?;
        if m.example1_attitude_rad[1].abs() >= 1.5 {
            return Err(invalid(
                "mission.example1_attitude_rad",
                "theta must stay clear of the Euler singularity (|theta| < 1.5 rad)",
            ));
        }
        finite_all("mission.example1_z_m", &[m.example1_z_m])?;
        finite_all("mission.example2_torque_nm", &m.example2_torque_nm)?;
        non_negative("mission.example2_torque_start_s", m.example2_torque_start_s)?;
        if !(m.example2_torque_end_s.is_finite()
            && m.example2_torque_end_s >= m.example2_torque_start_s)
        {
            return Err(invalid(
                "mission.example2_torque_end_s",
                format!(
                    "{}: must be finite and >= example2_torque_start_s",
                    m.example2_torque_end_s
                ),
            ));
        }

        let f = &self.failsafe;
        if !(f.max_tilt_rad > 0.0 && f.max_tilt_rad < 1.5) {
            return Err(invalid(
                "failsafe.max_tilt_rad",
                format!("{}: must be in (0, 1.5)", f.max_tilt_rad),
            ));
        }
        positive_all("failsafe.imu_timeout_s", &[f.imu_timeout_s])?;
        if !(f.link_lost_after_s.is_finite() && f.link_lost_after_s > 0.0) {
            return Err(invalid(
                "failsafe.link_lost_after_s",
                format!("{}: must be finite and > 0", f.link_lost_after_s),
            ));
        }
        if !(f.land_timeout_s > 0.0 && f.land_timeout_s <= 3600.0) {
            return Err(invalid(
                "failsafe.land_timeout_s",
                format!("{}: must be in (0, 3600] s", f.land_timeout_s),
            ));
        }
        if f.max_consecutive_deadline_misses == 0 {
            return Err(invalid(
                "failsafe.max_consecutive_deadline_misses",
                "0: must be >= 1",
            ));
        }

        let g = &self.log;
        if g.chunk_size_bytes < 1024 {
            return Err(invalid(
                "log.chunk_size_bytes",
                format!("{}: must be >= 1024", g.chunk_size_bytes),
            ));
        }
        if !(1..=19).contains(&g.zstd_level) {
            return Err(invalid(
                "log.zstd_level",
                format!("{}: must be in 1..=19", g.zstd_level),
            ));
        }
        if g.queue_capacity_ticks < 16 {
            return Err(invalid(
                "log.queue_capacity_ticks",
                format!("{}: must be >= 16", g.queue_capacity_ticks),
            ));
        }
        if !(1..=100).contains(&g.image_jpeg_quality) {
            return Err(invalid(
                "log.image_jpeg_quality",
                format!("{}: must be in 1..=100", g.image_jpeg_quality),
            ));
        }
        // The paper profile flies its rigid body on ideal actuators: the flight design's
        // limits are not its own.
        let paper = quadd_sim::ScenarioName::parse(&self.sim.scenario)
            .is_some_and(|s| s.vision().is_none());
        if paper {
            Ok(())
        } else {
            self.check_flight_design()
        }
    }

    /// The flight design's check of `[vehicle]` at this loop rate, for every scenario but the
    /// paper's examples (`sim.scenario`)
    /// ([`quadd_flight::FlightConfig::check_vehicle`]): a vehicle it cannot fly is refused here,
    /// naming the keys, never found out in the air.
    fn check_flight_design(&self) -> Result<(), Invalid> {
        use quadd_flight::config::VehicleError;
        // The stack that flies: the same FlightConfig every front end builds.
        let flight = crate::vision_run::sim_config(self).stack;
        flight.check_vehicle().map(|_| ()).map_err(|e| {
            let key = match &e {
                VehicleError::ThrustToWeight { .. } => "vehicle.b",
                VehicleError::Hover { .. } => "vehicle.rotor_speed_min_rad_s",
                VehicleError::Authority { axis: "yaw", .. } => "vehicle.d",
                VehicleError::Authority { .. } => "vehicle.l",
                VehicleError::Design(why)
                    if why.contains(quadd_controller::attitude_target::INNER_LOOP_KEY) =>
                {
                    quadd_controller::attitude_target::INNER_LOOP_KEY
                }
                VehicleError::Design(why) => {
                    // The same vehicle at the default loop rate: if that design is stable,
                    // the rate is what the design cannot fly, not the vehicle.
                    let default_rate_hz = LoopSection::default().rate_hz;
                    let mut at_default = flight.clone();
                    at_default.loop_rate_hz = f64::from(default_rate_hz);
                    if self.loop_.rate_hz != default_rate_hz && at_default.check_vehicle().is_ok() {
                        return invalid(
                            "loop.rate_hz",
                            format!(
                                "{} Hz: the flight design is not stable at this rate (it is at \
                                 {} Hz): raise loop.rate_hz ({why})",
                                flight.loop_rate_hz, at_default.loop_rate_hz
                            ),
                        );
                    }
                    "vehicle.m"
                }
            };
            invalid(key, e.to_string())
        })
    }

    /// A warning when no pad marker is whole in the camera's view at touchdown
    /// ([`quadd_flight::FlightConfig::markers_in_view_at_touchdown`]): the last part of the
    /// descent would be flown blind. `None` when one is.
    pub fn touchdown_view_warning(&self) -> Option<String> {
        let stack = crate::vision_run::sim_config(self).stack;
        if !stack.markers_in_view_at_touchdown().is_empty() {
            return None;
        }
        let [n, e, _] = self.camera.mount_position_m;
        Some(format!(
            "warning: no marker of the pad is whole in the camera's view at touchdown (the camera \
             at `camera.mount_position_m` = {:?} looks past the `[[pad.markers]]`): the end of the \
             descent is flown without a fix. Put a marker small enough to fit the view at the \
             camera's spot, pad (north, east) = ({n:.3}, {e:.3}) m (docs/vehicle.md)",
            self.camera.mount_position_m
        ))
    }

    /// The torque profile's command normalization: `link.thrust_max_n` / `link.moment_max_nm`
    /// where set, else derived from `[vehicle]` (docs/vehicle.md,
    /// `quadd_link::command::Normalization::from_params`).
    pub fn torque_normalization(&self) -> quadd_link::command::Normalization {
        let derived = quadd_link::command::Normalization::from_params(&self.vehicle);
        quadd_link::command::Normalization {
            thrust_max_n: self.link.thrust_max_n.unwrap_or(derived.thrust_max_n),
            moment_max_nm: self.link.moment_max_nm.unwrap_or(derived.moment_max_nm),
        }
    }

    /// Refuses a configuration a simulated vision run cannot fly as it says: the
    /// landing-target profile's landing is the autopilot's own precision landing, which only
    /// the emulator (`quadd emulate --autopilot px4|ardupilot`) and a vehicle have.
    pub fn check_simulated_profile(&self) -> Result<(), String> {
        if self.link.profile == quadd_link::CommandProfile::LandingTarget {
            return Err(
                "`link.profile` = \"landing-target\" is flown by the autopilot's own precision \
                 landing, which the simulation does not have: rehearse it with `quadd emulate \
                 --pty --camera-port 0 --autopilot px4|ardupilot` and `quadd --hardware` \
                 (docs/hardware.md), or simulate the torque or attitude profile"
                    .into(),
            );
        }
        Ok(())
    }

    /// The attitude profile's normalized hover thrust: `link.hover_thrust`, else m g / (4 b
    /// Ω_max²) of `[vehicle]` (the torque profile's throttle at hover).
    pub fn hover_thrust(&self) -> f64 {
        self.link
            .hover_thrust
            .unwrap_or_else(|| self.vehicle.hover_thrust() / self.vehicle.max_thrust())
    }

    /// The attitude profile's inner-loop time constant [s]: `link.inner_loop_time_constant_s`,
    /// else that of the autopilot's default attitude gains.
    pub fn inner_loop_time_constant_s(&self) -> f64 {
        self.link
            .inner_loop_time_constant_s
            .unwrap_or_else(|| match self.link.autopilot {
                quadd_link::Autopilot::Px4 => {
                    quadd_dynamics::inner_loop::AttitudeLoop::px4().time_constant_s()
                }
                quadd_link::Autopilot::ArduPilot => {
                    quadd_dynamics::inner_loop::AttitudeLoop::ardupilot().time_constant_s()
                }
                quadd_link::Autopilot::Generic => 0.2,
            })
    }

    /// The vehicle the paper profile (Examples 1–3) flies: `[vehicle]`'s rigid body (m, l, J,
    /// b, d, g, rotor limits, frame) with ideal actuators — no motor lag, drag or ground
    /// effect, as the paper's model (§2) and the paper profile (docs/paper.md) define it.
    pub fn paper_vehicle(&self) -> Params {
        Params {
            motor_time_constant_s: 0.0,
            linear_drag_n_s_per_m: [0.0; 3],
            ground_effect: false,
            ..self.vehicle
        }
    }

    /// The simulated vehicle: `[vehicle]` with the `[truth]` section's vehicle keys on top
    /// (`[truth]` absent: the vehicle itself). Errors name the `truth.` key.
    ///
    /// A loaded [`Config`] has been checked; one changed in code since falls back to
    /// `[vehicle]` where `[truth]` no longer fits it ([`Config::check`] reports why).
    pub fn truth_vehicle(&self) -> Params {
        self.checked_truth_vehicle().unwrap_or(self.vehicle)
    }

    fn checked_truth_vehicle(&self) -> Result<Params, Invalid> {
        let overrides: Vec<(&String, &toml::Value)> = self
            .truth
            .iter()
            .filter(|(k, _)| k.as_str() != TRUTH_CAMERA_LATENCY)
            .collect();
        if overrides.is_empty() {
            return Ok(self.vehicle);
        }
        let mut table = toml::Table::try_from(self.vehicle)
            .map_err(|e| invalid("truth", format!("cannot serialize [vehicle]: {e}")))?;
        for (k, v) in &overrides {
            if !table.contains_key(k.as_str()) {
                return Err(invalid(
                    &format!("truth.{k}"),
                    format!(
                        "unknown key: [truth] takes the [vehicle] keys ({}) and {TRUTH_CAMERA_LATENCY}",
                        table
                            .keys()
                            .map(String::as_str)
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                ));
            }
            table.insert((*k).clone(), (*v).clone());
        }
        let params: Params =
            toml::Value::Table(table)
                .try_into()
                .map_err(|e: toml::de::Error| {
                    let key = overrides
                        .first()
                        .map_or("truth".to_string(), |(k, _)| format!("truth.{k}"));
                    invalid(&key, e.message().trim().to_string())
                })?;
        params.validate().map_err(|e| match e {
            quadd_dynamics::ParamsError::Invalid { field, value, why } => {
                invalid(&format!("truth.{field}"), format!("{value}: {why}"))
            }
            quadd_dynamics::ParamsError::Toml(m) => invalid("truth", m),
        })?;
        Ok(params)
    }

    /// `truth.camera_latency_s`, if set [s] (a checked configuration's: a non-number is
    /// refused at load).
    pub fn truth_camera_latency_s(&self) -> Option<f64> {
        self.checked_truth_camera_latency_s().ok().flatten()
    }

    fn checked_truth_camera_latency_s(&self) -> Result<Option<f64>, Invalid> {
        match self.truth.get(TRUTH_CAMERA_LATENCY) {
            None => Ok(None),
            Some(v) => v
                .as_float()
                .or_else(|| v.as_integer().map(|i| i as f64))
                .map(Some)
                .ok_or_else(|| {
                    invalid(
                        "truth.camera_latency_s",
                        format!("{v}: must be a number [s]"),
                    )
                }),
        }
    }

    /// The landing mission of `hover`, `landing` and `--hardware` under this configuration:
    /// `base` (the flight stack's mission, e.g. with its gear height) with the `[mission]` keys.
    pub fn landing_mission(
        &self,
        base: quadd_controller::mission::MissionConfig,
    ) -> quadd_controller::mission::MissionConfig {
        let m = &self.mission;
        quadd_controller::mission::MissionConfig {
            hover_height_m: m.hover_height_m,
            climb_rate_m_s: m.climb_rate_m_s,
            acquire_timeout_s: m.acquire_timeout_s,
            search_height_m: m.search_height_m,
            search_yaw_rate_rad_s: m.search_yaw_rate_rad_s,
            search_timeout_s: m.search_timeout_s,
            centred_tolerance_m: m.centred_tolerance_m,
            hover_hold_s: m.hover_hold_s,
            descent_rate_m_s: m.descent_rate_m_s,
            final_descent_rate_m_s: m.final_descent_rate_m_s,
            slow_height_m: m.slow_height_m,
            descent_max_error_m: m.descent_max_error_m,
            marker_lost_after_s: m.marker_lost_after_s,
            land_in_place_after_s: m.land_in_place_after_s,
            align_yaw: m.align_yaw,
            align_yaw_rate_rad_s: m.align_yaw_rate_rad_s,
            align_yaw_tolerance_rad: m.align_yaw_tolerance_rad,
            landed_height_m: m.landed_height_m,
            ..base
        }
    }

    /// The configuration as a log records it: the calibration file's intrinsics written into
    /// the `[camera]` keys (and `calibration_file` emptied), so that a replay of the log needs
    /// no file outside it and flies the intrinsics the run flew.
    #[must_use]
    pub fn resolved(&self) -> Config {
        let mut c = self.clone();
        if let Some(i) = self.camera.calibrated {
            let cam = &mut c.camera;
            (cam.fx_px, cam.fy_px, cam.cx_px, cam.cy_px) = (i.fx, i.fy, i.cx, i.cy);
            (cam.width_px, cam.height_px, cam.distortion) = (i.width, i.height, i.distortion);
            cam.calibration_file.clear();
            cam.calibrated = None;
        }
        c
    }

    /// The full configuration as TOML, every key preceded by its documentation.
    pub fn to_documented_toml(&self) -> String {
        let table = toml::Table::try_from(self).unwrap_or_default();
        let mut out = String::from(
            "# quadd configuration (all keys with their defaults; units in the name or comment).\n",
        );
        for section in SECTIONS {
            let _ = write!(out, "\n[{section}]\n");
            let values = table.get(section).and_then(toml::Value::as_table);
            for (s, key, doc) in KEYS {
                if *s != section {
                    continue;
                }
                match values.and_then(|t| t.get(*key)) {
                    Some(v) => {
                        let _ = write!(out, "# {doc}\n{key} = {v}\n");
                    }
                    None => {
                        let _ = write!(out, "# {doc}\n# {key} = (unset)\n");
                    }
                }
            }
            if section == "truth" {
                for (key, v) in self
                    .truth
                    .iter()
                    .filter(|(k, _)| *k != TRUTH_CAMERA_LATENCY)
                {
                    let _ = writeln!(out, "{key} = {v}");
                }
            }
        }
        out
    }
}

/// The default vehicle ([`quadd_flight::config::flight_vehicle`]) with the keys `given`.
fn vehicle_over_defaults(given: &toml::Table) -> Result<Params, String> {
    let mut table = toml::Table::try_from(quadd_flight::config::flight_vehicle())
        .map_err(|e| format!("cannot serialize the default vehicle: {e}"))?;
    for (k, v) in given {
        table.insert(k.clone(), v.clone());
    }
    toml::Value::Table(table)
        .try_into()
        .map_err(|e: toml::de::Error| e.message().trim().to_string())
}

/// Keys that moved to another section: a file that still has one is refused, naming the new
/// key (the `[vision]` section became `[camera]` and `[pad]`).
fn moved_keys(table: &toml::Table) -> Result<(), Invalid> {
    let Some(vision) = table.get("vision") else {
        return Ok(());
    };
    let pad = "the pad is `[pad]`: `dictionary` and `[[pad.markers]]` with `id`, `size_m`, \
               `north_m`, `east_m` (docs/vehicle.md)";
    let Some(keys) = vision.as_table() else {
        return Err(invalid(
            "vision",
            "the section moved: the camera is `[camera]`, the pad `[pad]`",
        ));
    };
    let Some(key) = keys.keys().next() else {
        return Err(invalid(
            "vision",
            "the section moved: the camera is `[camera]`, the pad `[pad]`",
        ));
    };
    let message = match key.as_str() {
        "marker_id" | "marker_size_m" => format!("moved: {pad}"),
        "calibration_file" => "moved: now `camera.calibration_file`".into(),
        "camera_rate_hz" => "moved: now `camera.rate_hz`".into(),
        _ => "the section moved: the camera is `[camera]`, the pad `[pad]`".into(),
    };
    Err(invalid(&format!("vision.{key}"), message))
}

fn positive_all(key: &str, values: &[f64]) -> Result<(), Invalid> {
    match values.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
        Some(v) => Err(invalid(key, format!("{v}: must be finite and > 0"))),
        None => Ok(()),
    }
}

/// The mode-2 LQR weights are checked by designing the gain they give (the continuous Riccati
/// equation of `paper_controller`, on the configured vehicle's hover linearization), so weights
/// that are positive but break the solver (1e-300, 1e300: an ill-conditioned Hamiltonian, a
/// residual over the tolerance) are a configuration error naming the key, not a solver error
/// at start. The culprit is found by solving again with one side at its default (I).
fn lqr_weights_solve(vehicle: &Params, q: &[f64; 12], r: &[f64; 4]) -> Result<(), Invalid> {
    use nalgebra::{SMatrix, SVector};
    use quadd_controller::mode2::lqr_gain;
    let solve = |q: &[f64; 12], r: &[f64; 4]| {
        lqr_gain(
            vehicle,
            &SMatrix::from_diagonal(&SVector::<f64, 12>::from(*q)),
            &SMatrix::from_diagonal(&SVector::<f64, 4>::from(*r)),
        )
        .map(|_| ())
    };
    let Err(e) = solve(q, r) else {
        return Ok(());
    };
    let (key, values) = if solve(&[1.0; 12], r).is_err() {
        ("controller.lqr_r_diag", format!("{r:?}"))
    } else if solve(q, &[1.0; 4]).is_err() {
        ("controller.lqr_q_diag", format!("{q:?}"))
    } else {
        (
            "controller.lqr_r_diag",
            format!("{r:?} with lqr_q_diag = {q:?}"),
        )
    };
    Err(invalid(
        key,
        format!(
            "{values}: the mode-2 LQR cannot be designed with these weights ({e}); keep the \
             weights within a few orders of magnitude of 1"
        ),
    ))
}

fn finite_all(key: &str, values: &[f64]) -> Result<(), Invalid> {
    match values.iter().find(|v| !v.is_finite()) {
        Some(v) => Err(invalid(key, format!("{v}: must be finite"))),
        None => Ok(()),
    }
}

fn non_negative(key: &str, v: f64) -> Result<(), Invalid> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(invalid(key, format!("{v}: must be finite and >= 0")))
    }
}

/// 1-based (line, column) of byte `offset` in `text`.
fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let col = before.rfind('\n').map_or(offset, |i| offset - i - 1) + 1;
    (line, col)
}

/// A TOML decode error as a [`ConfigError`]: the span gives the line; the key is read from that
/// line (`key = value`) with the section header above it.
fn toml_error(text: &str, file: &str, e: &toml::de::Error) -> ConfigError {
    let message = e.message().trim().to_string();
    let Some(span) = e.span() else {
        return ConfigError {
            file: file.into(),
            line: None,
            column: None,
            key: String::new(),
            message,
        };
    };
    let (line, column) = line_col(text, span.start);
    let mut section = String::new();
    let mut key = String::new();
    for (i, raw) in text.lines().enumerate() {
        if i + 1 > line {
            break;
        }
        let l = raw.trim();
        if l.starts_with('[') {
            section = l.trim_matches(|c| c == '[' || c == ']').trim().to_string();
            if i + 1 == line {
                key.clone_from(&section);
            }
        } else if i + 1 == line {
            key = l.split('=').next().unwrap_or("").trim().to_string();
            if !section.is_empty() && !key.is_empty() {
                key = format!("{section}.{key}");
            }
        }
    }
    ConfigError {
        file: file.into(),
        line: Some(line),
        column: Some(column),
        key,
        message,
    }
}

/// 1-based (line, column) of the `[section]` header in `text`, if there is one.
fn locate_section(text: &str, section: &str) -> Option<(usize, usize)> {
    text.lines().enumerate().find_map(|(i, raw)| {
        let l = raw.trim();
        (l.starts_with('[') && l.trim_matches(|c| c == '[' || c == ']').trim() == section)
            .then(|| (i + 1, raw.len() - raw.trim_start().len() + 1))
    })
}

/// 1-based (line, column) of `key` in `[section]` of `text`, if written there.
fn locate(text: &str, section: &str, key: &str) -> Option<(usize, usize)> {
    let mut current = String::new();
    for (i, raw) in text.lines().enumerate() {
        let l = raw.trim_start();
        if l.starts_with('[') {
            current = l
                .trim_end()
                .trim_matches(|c| c == '[' || c == ']')
                .trim()
                .to_string();
            continue;
        }
        let name = l.split('=').next().unwrap_or("").trim();
        if current == section && name == key && l.contains('=') {
            return Some((i + 1, raw.len() - l.len() + 1));
        }
    }
    // A dotted key at the top level (`loop.rate_hz = ..`).
    let dotted = format!("{section}.{key}");
    text.lines().enumerate().find_map(|(i, raw)| {
        let l = raw.trim_start();
        (l.split('=').next().unwrap_or("").trim() == dotted)
            .then(|| (i + 1, raw.len() - l.len() + 1))
    })
}

/// Fixed-length arrays that refuse any other length: serde's `[T; N]` reads the first `N`
/// elements and ignores the rest, so `pad_velocity_m_s = [0, 0, 5]` would silently drop the 5.
mod exact_len {
    use serde::{Deserialize, Deserializer};

    fn exact<'de, D: Deserializer<'de>, const N: usize>(v: Vec<f64>) -> Result<[f64; N], D::Error> {
        let got = v.len();
        <[f64; N]>::try_from(v).map_err(|_| {
            serde::de::Error::custom(format!("expected an array of {N} values, got {got}"))
        })
    }

    /// `[f64; N]` of exactly `N` values.
    pub fn array<'de, D: Deserializer<'de>, const N: usize>(d: D) -> Result<[f64; N], D::Error> {
        exact::<D, N>(Vec::<f64>::deserialize(d)?)
    }

    /// `Option<[f64; N]>` of exactly `N` values when present.
    pub fn option_array<'de, D: Deserializer<'de>, const N: usize>(
        d: D,
    ) -> Result<Option<[f64; N]>, D::Error> {
        Option::<Vec<f64>>::deserialize(d)?
            .map(exact::<D, N>)
            .transpose()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fresh directory under the system temp dir for one test.
    fn scratch(tag: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("quadd-config-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn load_refuses_non_regular_files_before_reading_them() {
        let dir = scratch("nonregular");
        for (path, kind) in [
            (std::path::PathBuf::from("/dev/zero"), "character device"),
            (std::path::PathBuf::from("/dev/null"), "character device"),
            (dir.clone(), "directory"),
        ] {
            let e = Config::load(&path).unwrap_err();
            assert_eq!(e.file, path.display().to_string());
            assert!(e.message.contains("not a regular file"), "{path:?}: {e}");
            assert!(e.message.contains(kind), "{path:?}: {e}");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn load_bounds_the_file_size_and_accepts_the_bound() {
        let dir = scratch("size");
        // A comment-only file of exactly MAX_CONFIG_BYTES bytes loads (the defaults) ...
        let at = dir.join("at.toml");
        let mut text = "#".repeat(MAX_CONFIG_BYTES as usize - 1);
        text.push('\n');
        std::fs::write(&at, &text).unwrap();
        assert_eq!(Config::load(&at).unwrap(), Config::default());
        // ... one byte more is refused, naming the file and the bound.
        let over = dir.join("over.toml");
        text.push('\n');
        std::fs::write(&over, &text).unwrap();
        let e = Config::load(&over).unwrap_err();
        assert_eq!(e.file, over.display().to_string());
        assert!(e.message.contains(&MAX_CONFIG_BYTES.to_string()), "{e}");
        assert!(e.message.contains("1 MiB"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_huge_string_value_is_not_echoed_in_full() {
        // 5 MB as a wrong-typed value (TOML's message echoes strings) and as an unknown key.
        let big = "A".repeat(5_000_000);
        for text in [
            format!("[loop]\nrate_hz = \"{big}\"\n"),
            format!("[loop]\n{big} = 1\n"),
        ] {
            let e = Config::from_toml_str(&text, "big.toml").unwrap_err();
            let shown = e.to_string();
            assert!(shown.starts_with("big.toml:2:"), "{}", &shown[..200]);
            assert!(shown.len() < 1_000, "{} bytes shown", shown.len());
        }
        assert_eq!(clip("short"), "short");
        let cut = clip(&big);
        assert!(cut.ends_with("… (5000000 bytes in all)"), "{cut}");
    }

    #[test]
    fn defaults_are_valid_and_print_config_round_trips() {
        let mut c = Config::default();
        c.check("<defaults>").unwrap();
        let text = c.to_documented_toml();
        let back = Config::from_toml_str(&text, "<printed>").unwrap();
        assert_eq!(back, c);
        assert_eq!(back.to_documented_toml(), text);
    }

    #[test]
    fn every_serialized_key_is_documented_and_every_documented_key_exists() {
        let table = toml::Table::try_from(Config::default()).unwrap();
        let mut serialized = Vec::new();
        for (section, v) in &table {
            assert!(SECTIONS.contains(&section.as_str()), "{section}");
            for key in v.as_table().unwrap().keys() {
                serialized.push((section.clone(), key.clone()));
            }
        }
        for (s, k) in &serialized {
            assert!(
                KEYS.iter().any(|(ds, dk, _)| ds == s && dk == k),
                "{s}.{k} has no documentation"
            );
        }
        // The keys without a fixed default (unset unless a file sets them).
        let optional = [
            ("truth", "<vehicle key>"),
            ("truth", TRUTH_CAMERA_LATENCY),
            ("link", "thrust_max_n"),
            ("link", "moment_max_nm"),
            ("link", "hover_thrust"),
            ("link", "inner_loop_time_constant_s"),
        ];
        for (s, k, _) in KEYS {
            assert!(
                serialized.iter().any(|(ss, sk)| ss == s && sk == k)
                    || optional.contains(&(*s, *k)),
                "{s}.{k} is documented but no key"
            );
        }
        assert_eq!(serialized.len() + optional.len(), KEYS.len());
    }

    #[test]
    fn unknown_key_names_line_and_key() {
        let text = "[loop]\nrate_hz = 200\nrate_hzz = 100\n";
        let e = Config::from_toml_str(text, "a.toml").unwrap_err();
        assert_eq!(e.line, Some(3), "{e}");
        assert_eq!(e.key, "loop.rate_hzz", "{e}");
        assert!(
            e.to_string().starts_with("a.toml:3:1: `loop.rate_hzz`"),
            "{e}"
        );
    }

    #[test]
    fn wrong_type_names_line_and_key() {
        let text = "# c\n[vehicle]\nm = \"heavy\"\n";
        let e = Config::from_toml_str(text, "b.toml").unwrap_err();
        assert_eq!((e.line, e.key.as_str()), (Some(3), "vehicle.m"), "{e}");
    }

    #[test]
    fn the_sim_camera_key_selects_the_simulated_camera_and_a_bad_name_is_located() {
        let c = Config::from_toml_str("[sim]\ncamera = \"projected\"\n", "p.toml").unwrap();
        assert_eq!(c.sim.camera, quadd_sim::CameraModel::Projected);
        assert_eq!(
            crate::vision_run::sim_config(&c).camera,
            quadd_sim::CameraModel::Projected
        );
        assert_eq!(
            Config::default().sim.camera,
            quadd_sim::CameraModel::Rendered
        );
        let e =
            Config::from_toml_str("[sim]\nseed = 2\ncamera = \"pinhole\"\n", "q.toml").unwrap_err();
        assert_eq!((e.line, e.key.as_str()), (Some(3), "sim.camera"), "{e}");
        assert!(e.to_string().contains("projected"), "{e}");
    }

    #[test]
    fn out_of_range_names_line_and_key() {
        let text = "[sim]\nseed = 3\n\n[vehicle]\n  m = -1.0\n";
        let e = Config::from_toml_str(text, "c.toml").unwrap_err();
        assert_eq!((e.line, e.key.as_str()), (Some(5), "vehicle.m"), "{e}");
        let text = "[loop]\nrate_hz = 200\nphysics_step_s = 0.003\n";
        let e = Config::from_toml_str(text, "d.toml").unwrap_err();
        assert_eq!(
            (e.line, e.key.as_str()),
            (Some(3), "loop.physics_step_s"),
            "{e}"
        );
    }

    #[test]
    fn image_logging_keys_are_checked_with_their_line() {
        let c = Config::from_toml_str(
            "[log]\nimage_every_n_frames = 0\nimage_format = \"png\"\n",
            "i.toml",
        )
        .unwrap();
        assert_eq!(c.log.image_every_n_frames, 0);
        assert_eq!(c.log.image_format, ImageFormat::Png);
        let e = Config::from_toml_str("[log]\n\nimage_format = \"gif\"\n", "j.toml").unwrap_err();
        assert_eq!(
            (e.line, e.key.as_str()),
            (Some(3), "log.image_format"),
            "{e}"
        );
        let e = Config::from_toml_str("[log]\nimage_jpeg_quality = 0\n", "k.toml").unwrap_err();
        assert_eq!(
            (e.line, e.key.as_str()),
            (Some(2), "log.image_jpeg_quality"),
            "{e}"
        );
    }

    #[test]
    fn missing_keys_take_defaults() {
        let c = Config::from_toml_str("[sim]\nseed = 7\n", "e.toml").unwrap();
        assert_eq!(c.sim.seed, 7);
        assert_eq!(c.loop_.rate_hz, 200);
        assert_eq!(c.loop_.substeps(), 5);
    }

    #[test]
    fn camera_keys_are_range_checked_with_file_line_and_key() {
        let text = "[camera]\nfx_px = 0.0\n";
        let e = Config::from_toml_str(text, "v.toml").unwrap_err();
        assert_eq!((e.line, e.key.as_str()), (Some(2), "camera.fx_px"), "{e}");
        let e = Config::from_toml_str(
            "[camera]\ncalibration_file = \"/nonexistent/cam.yaml\"\n",
            "c.toml",
        )
        .unwrap_err();
        assert_eq!(
            (e.line, e.key.as_str()),
            (Some(2), "camera.calibration_file"),
            "{e}"
        );
        assert!(e.message.contains("/nonexistent/cam.yaml"), "{e}");
    }

    #[test]
    fn the_vision_section_is_refused_naming_the_new_keys() {
        for (text, key, new) in [
            (
                "[vision]\nmarker_id = 7\n",
                "vision.marker_id",
                "[[pad.markers]]",
            ),
            (
                "[vision]\nmarker_size_m = 0.5\n",
                "vision.marker_size_m",
                "[[pad.markers]]",
            ),
            (
                "# x\n[vision]\ncalibration_file = \"c.yaml\"\n",
                "vision.calibration_file",
                "camera.calibration_file",
            ),
            (
                "[vision]\ncamera_rate_hz = 15.0\n",
                "vision.camera_rate_hz",
                "camera.rate_hz",
            ),
        ] {
            let e = Config::from_toml_str(text, "old.toml").unwrap_err();
            assert_eq!(e.key, key, "{e}");
            assert_eq!(e.line, Some(text.lines().count()), "{e}");
            assert!(e.message.contains(new), "{e}");
        }
    }

    #[test]
    fn the_camera_pad_and_vehicle_reach_the_simulation_and_the_stack() {
        let text = "[truth]\nm = 1.5\ncamera_latency_s = 0.08\n\n\
                    [camera]\nfx_px = 600.0\nfy_px = 600.0\ndistortion = [-0.1, 0.0, 0.0, 0.0, 0.0]\n\
                    mount_position_m = [0.1, 0.0, 0.05]\nmount_rpy_rad = [0.0, 0.0, 1.5707963267948966]\n\
                    rate_hz = 20.0\n\n[pad]\ndictionary = \"DICT_5X5_100\"\n\
                    [[pad.markers]]\nid = 3\nsize_m = 0.3\nnorth_m = 0.2\neast_m = -0.1\n";
        let c = Config::from_toml_str(&format!("{X_VEHICLE}\n{text}"), "v.toml").unwrap();
        let sim = crate::vision_run::sim_config(&c);
        assert_eq!(sim.stack.vehicle.m, 1.4);
        assert_eq!(sim.stack.vehicle.frame, quadd_dynamics::params::Frame::X);
        assert_eq!(sim.params.m, 1.5, "[truth] is the simulated vehicle");
        assert_eq!(
            sim.params.frame,
            quadd_dynamics::params::Frame::X,
            "the rest is [vehicle]'s"
        );
        assert_eq!(sim.true_camera_latency_s(), 0.08);
        assert_eq!(sim.stack.camera.latency_s, 0.05);
        assert_eq!(sim.stack.camera.intrinsics.fx, 600.0);
        assert_eq!(sim.stack.camera.intrinsics.distortion[0], -0.1);
        assert_eq!(sim.stack.camera.frame_rate_hz, 20.0);
        assert_eq!(sim.stack.camera.extrinsics.offset_body_m, [0.1, 0.0, 0.05]);
        assert_eq!(sim.stack.pad.dictionary, "DICT_5X5_100");
        assert_eq!(
            sim.stack.pad.markers,
            vec![quadd_vision::pad::PadMarker {
                id: 3,
                size_m: 0.3,
                center_north_m: 0.2,
                center_east_m: -0.1
            }]
        );
        // The paper profile flies the rigid body with ideal actuators.
        let paper = c.paper_vehicle();
        assert_eq!(
            (paper.m, paper.motor_time_constant_s, paper.ground_effect),
            (1.4, 0.0, false)
        );
        // And it round-trips through --print-config.
        let back = Config::from_toml_str(&c.to_documented_toml(), "printed").unwrap();
        assert_eq!(back, c);
        // A calibration file's intrinsics are what a log records, so a replay needs no file.
        let dir = scratch("resolved");
        let yaml = dir.join("cam.yaml");
        let cal = Intrinsics {
            fx: 611.0,
            cx: 330.25,
            distortion: [-0.05, 0.01, 0.0, 0.0, 0.0],
            ..Intrinsics::default()
        };
        cal.save_yaml(&yaml, None).unwrap();
        let text = format!("[camera]\ncalibration_file = \"{}\"\n", yaml.display());
        let c = Config::from_toml_str(&text, "cal.toml").unwrap();
        assert_eq!(c.camera.camera_config().intrinsics, cal);
        let logged = Config::from_toml_str(&c.resolved().to_documented_toml(), "log").unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(logged.camera.calibration_file, "");
        assert_eq!(logged.camera.camera_config().intrinsics, cal);
    }

    #[test]
    fn a_vehicle_section_leaves_the_keys_it_omits_at_the_default_vehicles() {
        // GIVEN a [vehicle] that sets only the mass
        let c = Config::from_toml_str("[vehicle]\nm = 0.9\n", "v.toml").unwrap();
        // THEN the rest is the default vehicle's (motor lag, drag, ground effect), not Table 1's
        // ideal actuators, and the truth is the same vehicle.
        let expected = Params {
            m: 0.9,
            ..quadd_flight::config::flight_vehicle()
        };
        assert_eq!(c.vehicle, expected);
        assert_eq!(c.truth_vehicle(), expected);
        assert_eq!(crate::vision_run::sim_config(&c).params, expected);
    }

    #[test]
    fn a_truth_key_that_is_no_vehicle_key_is_located() {
        let e = Config::from_toml_str("[truth]\nmass = 1.0\n", "t.toml").unwrap_err();
        assert_eq!((e.line, e.key.as_str()), (Some(2), "truth.mass"), "{e}");
        let e = Config::from_toml_str("[truth]\nb = -1.0\n", "t.toml").unwrap_err();
        assert_eq!((e.line, e.key.as_str()), (Some(2), "truth.b"), "{e}");
    }

    #[test]
    fn a_vehicle_the_design_cannot_fly_is_refused_naming_the_keys() {
        // GIVEN thrust-to-weight 4 b Omega_max^2 / (m g) = 1.05
        let m = 4.0 * 2.88e-7 * 3690.0_f64.powi(2) / (1.05 * 9.81);
        let e = Config::from_toml_str(&format!("[vehicle]\nm = {m}\n"), "w.toml").unwrap_err();
        assert_eq!(e.key, "vehicle.b", "{e}");
        assert!(
            e.message.contains("1.050") && e.message.contains("vehicle.rotor_speed_max_rad_s"),
            "{e}"
        );
        // GIVEN a yaw drag factor too small to turn the vehicle
        let e = Config::from_toml_str("[vehicle]\nd = 1e-10\n", "d.toml").unwrap_err();
        assert_eq!((e.line, e.key.as_str()), (Some(2), "vehicle.d"), "{e}");
        assert!(e.message.contains("yaw authority"), "{e}");
        // The issue's heavier X-frame vehicle flies.
        Config::from_toml_str(X_VEHICLE, "x.toml").unwrap();
    }

    /// The heavier X-frame vehicle of docs/vehicle.md.
    const X_VEHICLE: &str = "[vehicle]\nm = 1.4\nl = 0.22\njx = 0.015\njy = 0.016\njz = 0.028\n\
                             b = 5.5e-7\nd = 1.1e-8\nrotor_speed_min_rad_s = 900.0\n\
                             rotor_speed_max_rad_s = 3300.0\nmotor_time_constant_s = 0.03\nframe = \"x\"\n";

    #[test]
    fn the_torque_normalization_defaults_from_the_vehicle_and_the_link_keys_override_it() {
        let c = Config::from_toml_str(X_VEHICLE, "x.toml").unwrap();
        let n = c.torque_normalization();
        let s = 3300.0_f64.powi(2) - 900.0_f64.powi(2);
        assert!((n.thrust_max_n - 4.0 * 5.5e-7 * 3300.0_f64.powi(2)).abs() < 1e-12);
        assert!((n.moment_max_nm[0] - 2.0_f64.sqrt() * 0.22 * 5.5e-7 * s).abs() < 1e-12);
        assert!((n.moment_max_nm[2] - 2.0 * 1.1e-8 * s).abs() < 1e-12);
        let c = Config::from_toml_str(
            "[link]\nthrust_max_n = 20.0\nmoment_max_nm = [1.0, 1.0, 0.2]\n",
            "l.toml",
        )
        .unwrap();
        let n = c.torque_normalization();
        assert_eq!((n.thrust_max_n, n.moment_max_nm), (20.0, [1.0, 1.0, 0.2]));
    }

    #[test]
    fn the_landing_missions_keys_default_to_the_mission_and_reach_it() {
        // GIVEN no [mission] keys THEN the landing mission is the mission crate's default
        let c = Config::default();
        let base = quadd_flight::FlightConfig::default().mission;
        assert_eq!(c.landing_mission(base), base);
        // GIVEN some keys THEN they are the mission's, and the rest stays default
        let c = Config::from_toml_str(
            "[mission]\nsearch_height_m = 4.0\ndescent_rate_m_s = 0.25\n",
            "m.toml",
        )
        .unwrap();
        let m = c.landing_mission(quadd_flight::FlightConfig::default().mission);
        assert_eq!((m.search_height_m, m.descent_rate_m_s), (4.0, 0.25));
        assert_eq!(
            m.climb_rate_m_s, 1.5,
            "the flight stack's climb, not the mission's 0.5"
        );
        // GIVEN a bad value THEN the error names the file, line and key
        let e = Config::from_toml_str("[mission]\n\nhover_hold_s = -1.0\n", "m.toml").unwrap_err();
        assert_eq!(
            (e.line, e.key.as_str()),
            (Some(3), "mission.hover_hold_s"),
            "{e}"
        );
    }

    #[test]
    fn lqr_weights_that_break_the_riccati_solver_name_the_key_and_line() {
        // Positive and finite, so they pass the sign checks, but the mode-2 design fails on
        // each (measured on main: `controller configuration: CARE: relative residual inf …`,
        // `Hamiltonian sign iteration did not converge …` at start, no key).
        for (text, key) in [
            (
                "[controller]\nlqr_r_diag = [1e-300, 1, 1, 1]\n",
                "controller.lqr_r_diag",
            ),
            (
                "[controller]\nlqr_r_diag = [1e300, 1, 1, 1]\n",
                "controller.lqr_r_diag",
            ),
            (
                "[controller]\nlqr_r_diag = [1e30, 1e30, 1e30, 1e30]\n",
                "controller.lqr_r_diag",
            ),
            (
                "[controller]\nlqr_q_diag = [1e300, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1]\n",
                "controller.lqr_q_diag",
            ),
            (
                "[controller]\nlqr_q_diag = [1e-300, 1e-300, 1e-300, 1, 1, 1, 1, 1, 1, 1, 1, 1]\n",
                "controller.lqr_q_diag",
            ),
        ] {
            let e = Config::from_toml_str(text, "w.toml").unwrap_err();
            assert_eq!(e.key, key, "{text}: {e}");
            assert_eq!(e.line, Some(2), "{text}: {e}");
            assert!(e.to_string().starts_with("w.toml:2:"), "{e}");
            assert!(e.message.contains("cannot be designed"), "{e}");
        }
        // Weights far from 1 that the solver handles are accepted, and the gain they give is
        // the one the scenario flies.
        let ok = Config::from_toml_str(
            "[controller]\nlqr_q_diag = [1e6, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1]\nlqr_r_diag = [1e-3, 10, 10, 10]\n",
            "ok.toml",
        )
        .unwrap();
        assert!(
            crate::scenario::paper_controller(
                &ok,
                quadd_controller::supervisor::SwitchPolicy::Never
            )
            .is_ok()
        );
    }
}
