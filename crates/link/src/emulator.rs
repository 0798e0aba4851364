//! The vehicle side of the protocol, for tests and for `quadd emulate --pty`: the
//! `quadd-dynamics` [`Plant`] stepped at 1 kHz in real time behind a serial device, streaming
//! noisy telemetry and obeying the commands it receives.
//!
//! * Telemetry (rates configurable): HEARTBEAT, SYS_STATUS, ATTITUDE, HIGHRES_IMU,
//!   SCALED_PRESSURE, ALTITUDE, LOCAL_POSITION_NED, with the IMU and barometer models of
//!   `quadd_dynamics::sensors` and white noise on attitude and position. With
//!   [`EmulatorConfig::local_position`] off the vehicle has no position fix and never sends
//!   LOCAL_POSITION_NED (a vehicle flying on its IMU, barometer and camera only).
//! * Ground: with `environment.ground_z_m` set, a vehicle whose initial state is at or below the
//!   ground rests on its landing gear there (centre of mass at `ground_z_m`); contact, lift-off
//!   and every touchdown (time, position, velocity, speed) are the plant's
//!   ([`quadd_dynamics::plant::Contact`]) and are reported in [`EmulatorStatus`].
//!   [`EmulatorConfig::landing_vehicle`] builds the vehicle of the vision-landing simulation:
//!   its parameters (motor lag, rotor limits, ground effect, drag), IMU and barometer, resting on
//!   gear of a given height at a given offset from the pad (the origin, on the plane z = 0).
//! * Setpoints: SET_ACTUATOR_CONTROL_TARGET (group 0) is mapped back to (u, M) through the same
//!   [`Normalization`] the link uses, then to rotor speeds through the mixer H of eq. (12)
//!   (clipped to [Ω_min, Ω_max]). SET_ATTITUDE_TARGET is tracked by a PD inner loop on the
//!   true state (M = −K(ξ − ξ_d) − Bω), standing in for an autopilot's own attitude loop.
//!   LANDING_TARGET is counted.
//! * COMMAND_LONG: arm, disarm (denied in the air unless forced), set mode — answered with
//!   COMMAND_ACK (or silently ignored when `ack_commands` is false, to test retries).
//!   TIMESYNC requests are answered with the vehicle clock (plant time), at most
//!   [`TIMESYNC_MAX_REPLY_HZ`] (10) replies per second of vehicle time: requests that come
//!   sooner after the last reply are counted and dropped, so a flood of requests cannot fill
//!   the link with replies (PX4 answers every one; a host needs ~1 Hz for its offset).
//! * Failsafe: when armed and no setpoint arrives for `command_timeout_s` (0.5 s), the motors
//!   go to idle (Ω_min) until setpoints resume. Disarmed motors idle too.
//!
//! The above is the generic vehicle ([`EmulatorConfig::autopilot`] = [`Autopilot::Generic`],
//! the default). With [`Autopilot::Px4`] or [`Autopilot::ArduPilot`] the vehicle runs that
//! autopilot's own flight code instead ([`flight`]): its modes, its reading of
//! SET_ATTITUDE_TARGET, its take-off, landing and precision landing, its failsafes, land
//! detector and (ArduCopter) parameters; SET_ACTUATOR_CONTROL_TARGET is ignored and counted
//! ([`EmulatorStatus::unsupported_setpoints`]), and `command_timeout_s` does not apply.
//! PX4's HEARTBEAT says MAV_AUTOPILOT_PX4 with PX4's `custom_mode` encoding; ArduPilot and
//! the generic vehicle say MAV_AUTOPILOT_ARDUPILOTMEGA. Every autopilot answers
//! MAV_CMD_SET_MESSAGE_INTERVAL for its streams.
//!
//! Frames and references: the world frame of [`EmulatorStatus::state`] is NED with the pad at
//! the origin (for [`EmulatorConfig::landing_vehicle`]); LOCAL_POSITION_NED and PX4's
//! LANDING_TARGET in MAV_FRAME_LOCAL_NED use the local frame, NED axes with the origin at the
//! start point; the barometer, ALTITUDE's `altitude_amsl` and PX4's NAV_TAKEOFF altitude read
//! h = −z of the world frame (the emulator's sea level is the world plane z = 0).

use std::io;
use std::os::fd::{AsRawFd, RawFd};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use nalgebra::Vector3;
use quadd_dynamics::environment::Environment;
use quadd_dynamics::mixer::speeds_from_squares;
use quadd_dynamics::plant::{Actuation, Plant, PlantState, Touchdown};
use quadd_dynamics::sensors::{BaroConfig, Barometer, Imu, ImuConfig, Rng};
use quadd_dynamics::{Params, State, state};
use serde::{Deserialize, Serialize};
use serialport::{SerialPort, TTYPort};

use crate::MavMessage;
use crate::autopilot::{self, Autopilot};
use crate::codec::{DecodeStats, Decoder, Encoder};
use crate::command::{Normalization, VehicleCommand, euler_from_quaternion};
use crate::dialect::{
    ALTITUDE_DATA, ATTITUDE_DATA, COMMAND_ACK_DATA, HEARTBEAT_DATA, HIGHRES_IMU_DATA,
    HighresImuUpdatedFlags, LOCAL_POSITION_NED_DATA, MavAutopilot, MavModeFlag, MavResult,
    MavState, MavSysStatusSensor, MavSysStatusSensorExtended, MavType, PARAM_VALUE_DATA,
    SCALED_PRESSURE_DATA, SYS_STATUS_DATA, TIMESYNC_DATA,
};
use crate::serial::{self, Xfer};
use crate::signing::{Signing, SigningError, SigningSettings};
use crate::telemetry::param_name;

pub mod flight;

use flight::{FlightCode, FlightSettings, ParamOut};

/// Plant step [s] (1 kHz).
pub const PLANT_DT_S: f64 = 1e-3;

/// Most TIMESYNC replies per second of vehicle time [Hz]: a request less than
/// 1 / `TIMESYNC_MAX_REPLY_HZ` s after the last reply is dropped (and counted in
/// [`EmulatorStatus::timesync_requests_dropped`]). quadd's host asks at 1 Hz.
pub const TIMESYNC_MAX_REPLY_HZ: f64 = 10.0;

/// Telemetry stream rates [Hz] (0 disables a stream), each rounded to a whole number of 1 ms
/// plant ticks (30 Hz runs every 33 ticks, 30.3 Hz). Defaults fit a 115200-baud line with
/// margin (≈ 85 % worst case, less after MAVLink 2 zero truncation).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TelemetryRates {
    /// HEARTBEAT [Hz]. Default 1.
    pub heartbeat_hz: f64,
    /// SYS_STATUS [Hz]. Default 1.
    pub sys_status_hz: f64,
    /// ATTITUDE [Hz]. Default 100.
    pub attitude_hz: f64,
    /// HIGHRES_IMU [Hz]. Default 50.
    pub highres_imu_hz: f64,
    /// SCALED_PRESSURE [Hz]. Default 10.
    pub scaled_pressure_hz: f64,
    /// ALTITUDE [Hz]. Default 10.
    pub altitude_hz: f64,
    /// LOCAL_POSITION_NED [Hz]. Default 30.
    pub local_position_hz: f64,
}

impl Default for TelemetryRates {
    fn default() -> Self {
        Self {
            heartbeat_hz: 1.0,
            sys_status_hz: 1.0,
            attitude_hz: 100.0,
            highres_imu_hz: 50.0,
            scaled_pressure_hz: 10.0,
            altitude_hz: 10.0,
            local_position_hz: 30.0,
        }
    }
}

/// Configuration of the [`Emulator`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
// Reason: each flag is an independent yes/no fact about the emulated vehicle (armed at start,
// answers commands, has a position fix, has a barometer), set from configuration by name.
#[allow(clippy::struct_excessive_bools)]
pub struct EmulatorConfig {
    /// Vehicle parameters (Table 1 defaults).
    pub params: Params,
    /// Ground, wind, disturbances. Default: ground at z = 0.
    pub environment: Environment,
    /// Initial state in the pinned order. Default: on the ground at the origin.
    pub initial_state: [f64; 12],
    /// Our (vehicle) system id. Default 1.
    pub system_id: u8,
    /// Our component id. Default 1 (autopilot).
    pub component_id: u8,
    /// Normalization shared with the link. Default: from `params`' defaults.
    pub normalization: Normalization,
    /// Telemetry rates.
    pub rates: TelemetryRates,
    /// IMU noise.
    pub imu: ImuConfig,
    /// Barometer noise.
    pub baro: BaroConfig,
    /// White noise on reported Euler angles [rad]. Default 1e-3.
    pub attitude_noise_std_rad: f64,
    /// White noise on reported position [m]. Default 0.01.
    pub position_noise_std_m: f64,
    /// White noise on reported velocity [m/s]. Default 0.01.
    pub velocity_noise_std_m_s: f64,
    /// Noise seed.
    pub seed: u64,
    /// Start armed. Default false.
    pub start_armed: bool,
    /// Motors to idle after this long without a setpoint while armed [s]. Default 0.5.
    pub command_timeout_s: f64,
    /// Answer COMMAND_LONG with COMMAND_ACK. Default true (false: to test retries).
    pub ack_commands: bool,
    /// Attitude-profile inner loop gains [K (N·m/rad), B (N·m·s/rad)]. Default [0.5, 0.1].
    pub attitude_gains: [f64; 2],
    /// Line rate for a device opened by path [baud]. Default 115200.
    pub baud: u32,
    /// MAVLink 2 signing (off by default).
    pub signing: Option<SigningSettings>,
    /// Send LOCAL_POSITION_NED (at `rates.local_position_hz`). Default true; false: the
    /// vehicle has no position fix and the stream is never sent, whatever its rate.
    ///
    /// LOCAL_POSITION_NED (and ALTITUDE's `altitude_local`) are in the vehicle's local frame,
    /// as an autopilot's are: NED axes with the origin where the vehicle was at start (its
    /// power-on / home point), not the world origin of [`EmulatorStatus::state`].
    pub local_position: bool,
    /// The vehicle has a barometer. Default true; false: no SCALED_PRESSURE is sent,
    /// HIGHRES_IMU's `fields_updated` lacks the ABS_PRESSURE, DIFF_PRESSURE and PRESSURE_ALT
    /// bits (and its pressure fields are 0), and SYS_STATUS does not list the sensor.
    /// ALTITUDE (the autopilot's altitude estimate) is still sent.
    pub barometer: bool,
    /// The autopilot emulated. Default [`Autopilot::Generic`]: the vehicle flies whatever
    /// setpoints it gets, with the command timeout, and has no modes of its own. PX4 and
    /// ArduPilot run their own flight code ([`flight`], the crate README).
    pub autopilot: Autopilot,
    /// The SET_ATTITUDE_TARGET thrust field value that hovers the vehicle, when the field is
    /// collective thrust (PX4 OFFBOARD, ArduCopter with `GUID_OPTIONS` bit 3; PX4
    /// `MPC_THR_HOVER`, ArduPilot `MOT_THST_HOVER`): the vehicle's thrust is
    /// f / hover_thrust · m g. Default `None`: m g / `normalization.thrust_max_n` (0.5 for
    /// Table 1).
    pub hover_thrust: Option<f64>,
    /// PX4 `COM_OF_LOSS_T`: OFFBOARD without a setpoint this long fails safe into AUTO.LAND
    /// [s]. Default 1.0.
    pub offboard_loss_timeout_s: f64,
    /// ArduCopter `GUID_OPTIONS` at start (bit 3, value 8: the attitude target's thrust field
    /// is thrust, not a climb rate). Default 0. Settable over PARAM_SET.
    pub guid_options: u32,
}

impl Default for EmulatorConfig {
    fn default() -> Self {
        let params = Params::default();
        Self {
            params,
            environment: Environment {
                ground_z_m: Some(0.0),
                ..Environment::default()
            },
            initial_state: [0.0; 12],
            system_id: 1,
            component_id: 1,
            normalization: Normalization::from_params(&params),
            rates: TelemetryRates::default(),
            imu: ImuConfig::default(),
            baro: BaroConfig::default(),
            attitude_noise_std_rad: 1e-3,
            position_noise_std_m: 0.01,
            velocity_noise_std_m_s: 0.01,
            seed: 1,
            start_armed: false,
            command_timeout_s: 0.5,
            ack_commands: true,
            attitude_gains: [0.5, 0.1],
            baud: 115_200,
            signing: None,
            local_position: true,
            barometer: true,
            autopilot: Autopilot::Generic,
            hover_thrust: None,
            offboard_loss_timeout_s: 1.0,
            guid_options: 0,
        }
    }
}

impl EmulatorConfig {
    /// The hover thrust field in use: [`EmulatorConfig::hover_thrust`] or its default
    /// m g / `normalization.thrust_max_n`.
    pub fn hover_thrust_field(&self) -> f64 {
        self.hover_thrust
            .unwrap_or(self.params.m * self.params.g / self.normalization.thrust_max_n)
    }

    /// A vehicle with parameters `params` (rotor limits, motor lag, ground effect, drag), IMU
    /// `imu` and barometer `baro` (noise seeded by `seed`) resting on landing gear
    /// `gear_height_m` [m] tall (centre of mass that far above the ground) at horizontal
    /// offset `start_ne_m` (north, east) [m] from the pad, which is the origin on the ground
    /// plane z = 0 (NED). The rest is [`EmulatorConfig::default`], with the link normalization
    /// of `params`.
    pub fn landing_vehicle(
        params: Params,
        imu: ImuConfig,
        baro: BaroConfig,
        gear_height_m: f64,
        start_ne_m: [f64; 2],
        seed: u64,
    ) -> Self {
        let mut initial_state = [0.0; 12];
        initial_state[state::X] = start_ne_m[0];
        initial_state[state::Y] = start_ne_m[1];
        initial_state[state::Z] = -gear_height_m;
        Self {
            params,
            environment: Environment {
                ground_z_m: Some(-gear_height_m),
                ..Environment::default()
            },
            initial_state,
            normalization: Normalization::from_params(&params),
            imu,
            baro,
            seed,
            ..Self::default()
        }
    }
}

/// A touchdown of the emulated vehicle (truth, from the plant's ground contact).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TouchdownRecord {
    /// Plant time of contact [s].
    pub t_s: f64,
    /// Centre-of-mass position at contact, NED [m] (the pad is the origin).
    pub position_ned_m: [f64; 3],
    /// Velocity at contact, NED [m/s].
    pub velocity_ned_m_s: [f64; 3],
    /// Speed |v| at contact [m/s].
    pub speed_m_s: f64,
}

impl From<Touchdown> for TouchdownRecord {
    fn from(td: Touchdown) -> Self {
        Self {
            t_s: td.t,
            position_ned_m: td.position_ned,
            velocity_ned_m_s: td.velocity_ned,
            speed_m_s: td.speed,
        }
    }
}

/// Errors starting the emulator.
#[derive(Debug, thiserror::Error)]
pub enum EmulatorError {
    /// Bad parameters.
    #[error("invalid emulator configuration: {0}")]
    Config(String),
    /// The pty pair or device could not be created / opened.
    #[error("serial device: {0}")]
    Serial(#[from] serialport::Error),
    /// The signing key could not be loaded.
    #[error(transparent)]
    Signing(#[from] SigningError),
    /// The emulator thread could not be started.
    #[error("cannot start the emulator thread: {0}")]
    Spawn(#[source] io::Error),
}

/// What the emulator is doing, for tests and the CLI.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EmulatorStatus {
    /// Plant (vehicle) time [s].
    pub t_s: f64,
    /// True state, pinned order.
    pub state: [f64; 12],
    /// Actual rotor speeds [rad/s].
    pub rotor_speed_rad_s: [f64; 4],
    /// Armed.
    pub armed: bool,
    /// Current custom mode.
    pub custom_mode: u32,
    /// The motors are idling because setpoints stopped (armed only).
    pub command_timed_out: bool,
    /// Times the command timeout fired.
    pub command_timeouts: u64,
    /// Torque/attitude setpoints received.
    pub setpoints_received: u64,
    /// The last torque setpoint mapped back to (u [N], M [N·m]).
    pub last_wrench: Option<(f64, [f64; 3])>,
    /// LANDING_TARGET messages received.
    pub landing_targets_received: u64,
    /// COMMAND_LONG messages received (including retransmissions).
    pub command_longs_received: u64,
    /// Heartbeats received from the host.
    pub host_heartbeats: u64,
    /// Decoder counters of the host → vehicle stream.
    pub decode: DecodeStats,
    /// Telemetry frames written.
    pub tx_frames: u64,
    /// Telemetry frames dropped (device full or absent).
    pub tx_dropped: u64,
    /// Plant steps skipped because the thread fell behind real time.
    pub overrun_steps: u64,
    /// The plant returned an error (e.g. Euler singularity) and was held.
    pub plant_error: Option<String>,
    /// Resting on the ground (truth).
    pub on_ground: bool,
    /// Touchdowns so far (bounces count; the resting start is none).
    pub touchdowns: u32,
    /// The most recent touchdown (truth).
    pub last_touchdown: Option<TouchdownRecord>,
    /// TIMESYNC requests received (`tc1 = 0`).
    #[serde(default)]
    pub timesync_requests_received: u64,
    /// TIMESYNC requests not answered because they came within 1 / [`TIMESYNC_MAX_REPLY_HZ`]
    /// of the last reply.
    #[serde(default)]
    pub timesync_requests_dropped: u64,
    /// The autopilot emulated.
    #[serde(default)]
    pub autopilot: Autopilot,
    /// The current mode's name ([`autopilot::mode_name`] of `custom_mode`).
    #[serde(default)]
    pub mode_name: String,
    /// Setpoints the autopilot ignored (PX4 and ArduPilot: SET_ACTUATOR_CONTROL_TARGET;
    /// ArduPilot: SET_ATTITUDE_TARGET outside GUIDED / GUIDED_NOGPS).
    #[serde(default)]
    pub unsupported_setpoints: u64,
    /// LANDING_TARGETs a precision landing used.
    #[serde(default)]
    pub landing_targets_used: u64,
    /// The last failsafe the autopilot took, e.g. `"offboard setpoints lost for 1.0 s:
    /// AUTO.LAND"`.
    #[serde(default)]
    pub failsafe: Option<String>,
    /// (vehicle time [s], mode name) at start and at each change, and the land detector's
    /// disarm as `"<MODE> (landed: disarmed)"` (at most [`flight::MODE_LOG_CAP`] entries).
    #[serde(default)]
    pub mode_log: Vec<(f64, String)>,
}

enum Port {
    /// A pty master we created (the slave kept open so the master never reads EIO).
    Pty { master: TTYPort, _slave: TTYPort },
    /// A port handed to us.
    Owned(TTYPort),
    /// A device opened by path, reopened with backoff when it vanishes.
    Path {
        path: PathBuf,
        baud: u32,
        port: Option<TTYPort>,
        next_open: Instant,
    },
}

impl Port {
    fn fd(&mut self) -> Option<RawFd> {
        match self {
            Self::Pty { master, .. } => Some(master.as_raw_fd()),
            Self::Owned(p) => Some(p.as_raw_fd()),
            Self::Path {
                path,
                baud,
                port,
                next_open,
            } => {
                if port.is_none() && Instant::now() >= *next_open {
                    match serial::open(path, *baud, true) {
                        Ok(p) => *port = Some(p),
                        Err(_) => *next_open = Instant::now() + Duration::from_millis(200),
                    }
                }
                port.as_ref().map(AsRawFd::as_raw_fd)
            }
        }
    }

    fn lost(&mut self) {
        if let Self::Path {
            port, next_open, ..
        } = self
        {
            *port = None;
            *next_open = Instant::now() + Duration::from_millis(100);
        }
    }
}

/// A running vehicle emulator. Dropping it stops the thread and closes its device.
pub struct Emulator {
    status: Arc<Mutex<EmulatorStatus>>,
    stop: Arc<AtomicBool>,
    device_path: Option<PathBuf>,
    thread: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for Emulator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Emulator")
            .field("device_path", &self.device_path)
            .finish_non_exhaustive()
    }
}

impl Emulator {
    /// Creates a pty pair, runs the vehicle on its master side, and returns the emulator; the
    /// path the daemon should open is [`Emulator::device_path`].
    pub fn spawn_pty(config: EmulatorConfig) -> Result<Self, EmulatorError> {
        let (master, slave) = TTYPort::pair()?;
        serial::set_nonblocking(master.as_raw_fd()).map_err(|e| EmulatorError::Serial(e.into()))?;
        let path = slave.name().map(PathBuf::from);
        Self::start(
            config,
            Port::Pty {
                master,
                _slave: slave,
            },
            path,
        )
    }

    /// Runs the vehicle on an already open port (e.g. a pty master from `TTYPort::pair`).
    pub fn spawn_on_port(config: EmulatorConfig, port: TTYPort) -> Result<Self, EmulatorError> {
        serial::set_nonblocking(port.as_raw_fd()).map_err(|e| EmulatorError::Serial(e.into()))?;
        Self::start(config, Port::Owned(port), None)
    }

    /// Runs the vehicle on a serial device opened by path at `config.baud`, reopening it when
    /// it vanishes.
    pub fn spawn_device(config: EmulatorConfig, path: &Path) -> Result<Self, EmulatorError> {
        let baud = config.baud;
        Self::start(
            config,
            Port::Path {
                path: path.to_path_buf(),
                baud,
                port: None,
                next_open: Instant::now(),
            },
            Some(path.to_path_buf()),
        )
    }

    fn start(
        config: EmulatorConfig,
        port: Port,
        device_path: Option<PathBuf>,
    ) -> Result<Self, EmulatorError> {
        config
            .params
            .validate()
            .map_err(|e| EmulatorError::Config(e.to_string()))?;
        config
            .normalization
            .validate()
            .map_err(|e| EmulatorError::Config(e.to_string()))?;
        if !config.initial_state.iter().all(|v| v.is_finite()) {
            return Err(EmulatorError::Config("initial_state must be finite".into()));
        }
        let hover_thrust = config.hover_thrust_field();
        if !(hover_thrust.is_finite() && hover_thrust > 0.0 && hover_thrust <= 1.0) {
            return Err(EmulatorError::Config(
                "hover_thrust must be in (0, 1]".into(),
            ));
        }
        if !(config.offboard_loss_timeout_s.is_finite() && config.offboard_loss_timeout_s > 0.0) {
            return Err(EmulatorError::Config(
                "offboard_loss_timeout_s must be finite and > 0".into(),
            ));
        }
        let signing = match &config.signing {
            Some(s) => Some(Arc::new(Signing::from_settings(s)?)),
            None => None,
        };
        let x0 = State::from_row_slice(&config.initial_state);
        let plant = Plant::new(config.params, config.environment.clone());
        let mut ps = PlantState::new(&config.params, x0);
        if let Some(zg) = config.environment.ground_z_m
            && x0[state::Z] >= zg
        {
            ps = PlantState::on_ground(&config.params, zg, x0[state::X], x0[state::Y]);
        }
        let status = Arc::new(Mutex::new(EmulatorStatus {
            t_s: 0.0,
            state: config.initial_state,
            rotor_speed_rad_s: ps.rotor_speed_rad_s,
            armed: config.start_armed,
            custom_mode: 0,
            command_timed_out: false,
            command_timeouts: 0,
            setpoints_received: 0,
            last_wrench: None,
            landing_targets_received: 0,
            command_longs_received: 0,
            host_heartbeats: 0,
            decode: DecodeStats::default(),
            tx_frames: 0,
            tx_dropped: 0,
            overrun_steps: 0,
            plant_error: None,
            on_ground: ps.contact.on_ground,
            touchdowns: ps.contact.touchdowns,
            last_touchdown: ps.contact.last_touchdown.map(TouchdownRecord::from),
            timesync_requests_received: 0,
            timesync_requests_dropped: 0,
            autopilot: config.autopilot,
            mode_name: String::new(),
            unsupported_setpoints: 0,
            landing_targets_used: 0,
            failsafe: None,
            mode_log: Vec::new(),
        }));
        let local_origin = state::position(&ps.x);
        let flight = FlightCode::new(FlightSettings {
            autopilot: config.autopilot,
            params: config.params,
            hover_thrust,
            offboard_loss_timeout_s: config.offboard_loss_timeout_s,
            guid_options: config.guid_options,
            position_noise_std_m: config.position_noise_std_m,
            velocity_noise_std_m_s: config.velocity_noise_std_m_s,
            seed: config.seed,
            local_origin,
        });
        let custom_mode = flight.as_ref().map_or(0, FlightCode::custom_mode);
        {
            let mut st = status.lock().unwrap_or_else(PoisonError::into_inner);
            st.custom_mode = custom_mode;
            st.mode_name = match &flight {
                Some(f) => f.mode_name(),
                None => autopilot::mode_name(Autopilot::Generic, 0),
            };
            st.mode_log = match &flight {
                Some(f) => f.mode_log.clone(),
                None => vec![(0.0, st.mode_name.clone())],
            };
        }
        let stop = Arc::new(AtomicBool::new(false));
        let seed = config.seed;
        let mut vehicle = Vehicle {
            encoder: Encoder::new(config.system_id, config.component_id, signing.clone()),
            decoder: Decoder::new(signing),
            imu: Imu::new(config.imu, seed),
            baro: Barometer::new(config.baro, seed),
            rng: Rng::stream(seed, 0xE417),
            plant,
            ps,
            armed: config.start_armed,
            custom_mode,
            flight,
            rates: config.rates,
            command: Command::None,
            last_setpoint_t: f64::NEG_INFINITY,
            last_timesync_reply_t: f64::NEG_INFINITY,
            specific_force_ned: Vector3::new(0.0, 0.0, -config.params.g),
            last_gyro: Vector3::zeros(),
            energy_used_j: 0.0,
            local_origin,
            port,
            status: Arc::clone(&status),
            stop: Arc::clone(&stop),
            snapshot: status
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .clone(),
            config,
        };
        let thread = std::thread::Builder::new()
            .name("quadd-emulator".into())
            .spawn(move || vehicle.run())
            .map_err(EmulatorError::Spawn)?;
        Ok(Self {
            status,
            stop,
            device_path,
            thread: Some(thread),
        })
    }

    /// The device the daemon should open (the pty slave for [`Emulator::spawn_pty`]).
    pub fn device_path(&self) -> Option<&Path> {
        self.device_path.as_deref()
    }

    /// A snapshot of the emulator's state and counters.
    pub fn status(&self) -> EmulatorStatus {
        self.status
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }

    /// Stops the emulator and closes its device.
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            // A panicked emulator thread has nothing left to clean up.
            let _ = t.join();
        }
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        self.shutdown();
    }
}

#[derive(Debug, Clone, Copy)]
enum Command {
    None,
    Wrench { u: f64, m: Vector3<f64> },
    Attitude { euler: Vector3<f64>, u: f64 },
}

struct Vehicle {
    config: EmulatorConfig,
    encoder: Encoder,
    decoder: Decoder,
    imu: Imu,
    baro: Barometer,
    rng: Rng,
    plant: Plant,
    ps: PlantState,
    armed: bool,
    custom_mode: u32,
    /// PX4's or ArduCopter's flight code; `None` for the generic vehicle.
    flight: Option<FlightCode>,
    /// Telemetry rates now (SET_MESSAGE_INTERVAL changes them).
    rates: TelemetryRates,
    command: Command,
    last_setpoint_t: f64,
    /// Vehicle time of the last TIMESYNC reply [s] (−∞ before the first).
    last_timesync_reply_t: f64,
    specific_force_ned: Vector3<f64>,
    last_gyro: Vector3<f64>,
    energy_used_j: f64,
    /// Origin of the local frame (LOCAL_POSITION_NED): the start position, world NED [m].
    local_origin: Vector3<f64>,
    port: Port,
    status: Arc<Mutex<EmulatorStatus>>,
    stop: Arc<AtomicBool>,
    snapshot: EmulatorStatus,
}

/// Longest catch-up burst of plant steps per loop iteration.
const MAX_CATCH_UP: u64 = 50;

fn due(tick: u64, rate_hz: f64) -> bool {
    if rate_hz <= 0.0 || tick == 0 {
        return false;
    }
    let period = ((1.0 / (rate_hz * PLANT_DT_S)).round() as u64).max(1);
    // Tick 1 (the first step) emits every stream, then every `period` ticks.
    (tick - 1).is_multiple_of(period)
}

impl Vehicle {
    fn run(&mut self) {
        let start = Instant::now();
        let mut ticks: u64 = 0;
        while !self.stop.load(Ordering::Relaxed) {
            let fd = self.port.fd();
            if let Some(fd) = fd {
                self.read_commands(fd);
            }
            let target = (start.elapsed().as_secs_f64() / PLANT_DT_S) as u64;
            let mut steps = target.saturating_sub(ticks);
            if steps > MAX_CATCH_UP {
                self.snapshot.overrun_steps += steps - MAX_CATCH_UP;
                ticks += steps - MAX_CATCH_UP;
                steps = MAX_CATCH_UP;
            }
            for _ in 0..steps {
                self.step_plant();
                ticks += 1;
                self.telemetry(ticks);
            }
            self.publish();
            // Sleep until the next tick, waking early for incoming bytes.
            let next = start + Duration::from_secs_f64((ticks + 1) as f64 * PLANT_DT_S);
            let wait = next.saturating_duration_since(Instant::now());
            match self.port.fd() {
                Some(fd) => {
                    let r = serial::poll([(fd, false)], wait.max(Duration::from_millis(1)));
                    // A master without a slave reports hang-up forever: don't spin on it.
                    if matches!(r, Ok([ready]) if ready.hangup && !ready.readable) || r.is_err() {
                        std::thread::sleep(wait);
                    }
                }
                None => std::thread::sleep(wait),
            }
        }
    }

    fn read_commands(&mut self, fd: RawFd) {
        let mut buf = [0u8; 2048];
        loop {
            match serial::read(fd, &mut buf) {
                Xfer::Bytes(n) => {
                    self.decoder.push(&buf[..n]);
                    while let Some(frame) = self.decoder.next_frame() {
                        self.handle(frame.system_id, frame.component_id, &frame.message);
                    }
                }
                Xfer::WouldBlock => return,
                Xfer::Gone(_) => {
                    // pty master with no slave open (EIO), or a vanished device.
                    self.port.lost();
                    return;
                }
            }
        }
    }

    fn for_us(&self, target_system: u8) -> bool {
        target_system == 0 || target_system == self.config.system_id
    }

    fn handle(&mut self, sysid: u8, compid: u8, msg: &MavMessage) {
        let t = self.ps.t;
        match msg {
            MavMessage::HEARTBEAT(_) => self.snapshot.host_heartbeats += 1,
            MavMessage::SET_ACTUATOR_CONTROL_TARGET(m)
                if self.for_us(m.target_system) && m.group_mlx == 0 =>
            {
                self.snapshot.setpoints_received += 1;
                if self.flight.is_some() {
                    // PX4 ≥ 1.14 and ArduPilot take no direct actuator control.
                    self.snapshot.unsupported_setpoints += 1;
                    return;
                }
                let c = m.controls;
                let (u, moments) = self.config.normalization.denormalize(
                    f64::from(c[3]),
                    [f64::from(c[0]), f64::from(c[1]), f64::from(c[2])],
                );
                self.command = Command::Wrench { u, m: moments };
                self.last_setpoint_t = t;
                self.snapshot.last_wrench = Some((u, [moments.x, moments.y, moments.z]));
            }
            MavMessage::SET_ATTITUDE_TARGET(m) if self.for_us(m.target_system) => {
                self.snapshot.setpoints_received += 1;
                let q = m.q.map(f64::from);
                let euler = euler_from_quaternion(q);
                if let Some(f) = self.flight.as_mut() {
                    if !f.on_attitude_target(t, euler, f64::from(m.thrust)) {
                        self.snapshot.unsupported_setpoints += 1;
                    }
                    return;
                }
                let (u, _) = self
                    .config
                    .normalization
                    .denormalize(f64::from(m.thrust), [0.0; 3]);
                self.command = Command::Attitude { euler, u };
                self.last_setpoint_t = t;
            }
            MavMessage::LANDING_TARGET(m) => {
                self.snapshot.landing_targets_received += 1;
                if let Some(f) = self.flight.as_mut() {
                    f.on_landing_target(t, m, &self.ps.x);
                }
            }
            MavMessage::PARAM_REQUEST_READ(m) if self.for_us(m.target_system) => {
                let name = param_name(&m.param_id);
                if let Some(out) = self
                    .flight
                    .as_ref()
                    .and_then(|f| f.param_read(&name, m.param_index))
                {
                    self.send_param(&out);
                }
            }
            MavMessage::PARAM_SET(m) if self.for_us(m.target_system) => {
                let name = param_name(&m.param_id);
                if let Some(out) = self
                    .flight
                    .as_mut()
                    .and_then(|f| f.param_set(&name, m.param_value))
                {
                    self.send_param(&out);
                }
            }
            MavMessage::COMMAND_LONG(c) if self.for_us(c.target_system) => {
                self.snapshot.command_longs_received += 1;
                if !self.config.ack_commands {
                    return;
                }
                let command = VehicleCommand::from_command_long(c);
                let result = match (command, self.flight.as_mut()) {
                    (
                        Some(VehicleCommand::SetMessageInterval {
                            message_id,
                            interval_us,
                        }),
                        _,
                    ) => self.set_message_interval(message_id, interval_us),
                    (Some(cmd), Some(f)) => {
                        let before = self.armed;
                        let r = f.command(
                            t,
                            cmd,
                            &self.ps.x,
                            self.ps.contact.on_ground,
                            &mut self.armed,
                        );
                        if self.armed && !before {
                            self.last_setpoint_t = f64::NEG_INFINITY;
                        }
                        r
                    }
                    (Some(VehicleCommand::Arm), None) => {
                        self.armed = true;
                        MavResult::MAV_RESULT_ACCEPTED
                    }
                    (Some(VehicleCommand::Disarm), None)
                        if !self.ps.contact.on_ground && self.armed =>
                    {
                        MavResult::MAV_RESULT_DENIED
                    }
                    (Some(VehicleCommand::Disarm | VehicleCommand::ForceDisarm), None) => {
                        self.armed = false;
                        MavResult::MAV_RESULT_ACCEPTED
                    }
                    (Some(VehicleCommand::SetMode { custom_mode, .. }), None) => {
                        self.custom_mode = custom_mode;
                        MavResult::MAV_RESULT_ACCEPTED
                    }
                    (Some(VehicleCommand::Takeoff { .. } | VehicleCommand::Land), None)
                    | (None, _) => MavResult::MAV_RESULT_UNSUPPORTED,
                };
                self.send(&MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                    command: c.command,
                    result,
                    progress: 0,
                    result_param2: 0,
                    target_system: sysid,
                    target_component: compid,
                }));
            }
            MavMessage::TIMESYNC(ts) if ts.tc1 == 0 => {
                self.snapshot.timesync_requests_received += 1;
                if t - self.last_timesync_reply_t < 1.0 / TIMESYNC_MAX_REPLY_HZ {
                    self.snapshot.timesync_requests_dropped += 1;
                    return;
                }
                self.last_timesync_reply_t = t;
                self.send(&MavMessage::TIMESYNC(TIMESYNC_DATA {
                    tc1: ((t * 1e9) as i64).max(1),
                    ts1: ts.ts1,
                    target_system: sysid,
                    target_component: compid,
                }));
            }
            _ => {}
        }
    }

    fn send_param(&mut self, p: &ParamOut) {
        self.send(&MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value: p.value,
            param_count: p.count,
            param_index: p.index,
            param_id: p.name.into(),
            param_type: p.kind,
        }));
    }

    /// MAV_CMD_SET_MESSAGE_INTERVAL: the rate of one of the streams sent (HEARTBEAT 0,
    /// SYS_STATUS 1, SCALED_PRESSURE 29, ATTITUDE 30, LOCAL_POSITION_NED 32, HIGHRES_IMU 105,
    /// ALTITUDE 141). −1 disables it, 0 restores the configured rate, > 0 is the interval
    /// [µs] (at most one message per 1 ms plant tick). Other messages: UNSUPPORTED; other
    /// negative intervals: DENIED.
    fn set_message_interval(&mut self, message_id: u32, interval_us: f32) -> MavResult {
        let default = self.config.rates;
        let (rate, default_hz) = match message_id {
            0 => (&mut self.rates.heartbeat_hz, default.heartbeat_hz),
            1 => (&mut self.rates.sys_status_hz, default.sys_status_hz),
            29 => (
                &mut self.rates.scaled_pressure_hz,
                default.scaled_pressure_hz,
            ),
            30 => (&mut self.rates.attitude_hz, default.attitude_hz),
            32 => (&mut self.rates.local_position_hz, default.local_position_hz),
            105 => (&mut self.rates.highres_imu_hz, default.highres_imu_hz),
            141 => (&mut self.rates.altitude_hz, default.altitude_hz),
            _ => return MavResult::MAV_RESULT_UNSUPPORTED,
        };
        let interval = f64::from(interval_us);
        #[allow(clippy::float_cmp)] // Reason: −1 and 0 are exact protocol values.
        let hz = if interval == -1.0 {
            0.0
        } else if interval == 0.0 {
            default_hz
        } else if interval > 0.0 && interval.is_finite() {
            (1e6 / interval).min(1.0 / PLANT_DT_S)
        } else {
            return MavResult::MAV_RESULT_DENIED;
        };
        *rate = hz;
        MavResult::MAV_RESULT_ACCEPTED
    }

    fn actuation(&mut self) -> Actuation {
        let t = self.ps.t;
        let idle = Actuation::RotorSpeeds([self.config.params.rotor_speed_min_rad_s; 4]);
        if let Some(f) = self.flight.as_mut() {
            let out = f.step(t, &self.ps.x, self.ps.contact.on_ground, &mut self.armed);
            let Some((u, m)) = out else { return idle };
            let (sq, _) = self.plant.mixer().omega_sq_clipped(u, &m);
            return Actuation::RotorSpeeds(speeds_from_squares(&sq));
        }
        let timed_out = t - self.last_setpoint_t > self.config.command_timeout_s;
        if self.armed && timed_out && !self.snapshot.command_timed_out {
            self.snapshot.command_timeouts += 1;
        }
        self.snapshot.command_timed_out = self.armed && timed_out;
        if !self.armed || timed_out {
            return idle;
        }
        let (u, m) = match self.command {
            Command::None => return idle,
            Command::Wrench { u, m } => (u, m),
            Command::Attitude { euler, u } => {
                let x = &self.ps.x;
                let [k, b] = self.config.attitude_gains;
                let mut err = state::euler(x) - euler;
                err.z = quadd_dynamics::kinematics::wrap_angle(err.z);
                (u, -k * err - b * state::body_rates(x))
            }
        };
        let (sq, _) = self.plant.mixer().omega_sq_clipped(u, &m);
        Actuation::RotorSpeeds(speeds_from_squares(&sq))
    }

    fn step_plant(&mut self) {
        let act = self.actuation();
        let before = self.ps;
        match self.plant.step(&mut self.ps, &act, PLANT_DT_S) {
            Ok(info) => {
                self.specific_force_ned = info.specific_force_ned;
                // Electrical power ≈ 12 W/N of thrust plus 5 W avionics.
                self.energy_used_j += (12.0 * info.thrust + 5.0) * PLANT_DT_S;
            }
            Err(e) => {
                // Hold the vehicle where it was and keep serving the link.
                self.ps = before;
                self.ps.t += PLANT_DT_S;
                self.snapshot.plant_error = Some(e.to_string());
            }
        }
    }

    fn send(&mut self, msg: &MavMessage) {
        let Some(fd) = self.port.fd() else {
            self.snapshot.tx_dropped += 1;
            return;
        };
        let bytes = self.encoder.encode(msg);
        match serial::write(fd, bytes) {
            Xfer::Bytes(n) if n == bytes.len() => self.snapshot.tx_frames += 1,
            // A partial write leaves a truncated frame, which the receiver's decoder skips.
            Xfer::Bytes(_) | Xfer::WouldBlock => self.snapshot.tx_dropped += 1,
            Xfer::Gone(_) => {
                self.snapshot.tx_dropped += 1;
                self.port.lost();
            }
        }
    }

    fn telemetry(&mut self, tick: u64) {
        let r = self.rates;
        let t = self.ps.t;
        let x = self.ps.x;
        let time_boot_ms = (t * 1e3).round() as u32;
        let time_usec = (t * 1e6).round() as u64;
        let imu_due = due(tick, r.highres_imu_hz);
        if imu_due || due(tick, r.attitude_hz) {
            let imu_dt = 1.0 / r.highres_imu_hz.max(r.attitude_hz).max(1.0);
            let s = self.imu.sample(t, &x, &self.specific_force_ned, imu_dt);
            self.last_gyro = s.gyro;
            if imu_due {
                let (abs_pressure, pressure_alt, fields_updated) = if self.config.barometer {
                    let baro = self.baro.sample(t, &x);
                    (
                        (isa_pressure_pa(baro.altitude_m) / 100.0) as f32,
                        baro.altitude_m as f32,
                        HighresImuUpdatedFlags::from_bits_truncate(0x1FFF),
                    )
                } else {
                    (
                        0.0,
                        0.0,
                        HighresImuUpdatedFlags::from_bits_truncate(0x1FFF & !0x0E00),
                    )
                };
                self.send(&MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
                    time_usec,
                    xacc: s.accel.x as f32,
                    yacc: s.accel.y as f32,
                    zacc: s.accel.z as f32,
                    xgyro: s.gyro.x as f32,
                    ygyro: s.gyro.y as f32,
                    zgyro: s.gyro.z as f32,
                    xmag: s.mag.x as f32,
                    ymag: s.mag.y as f32,
                    zmag: s.mag.z as f32,
                    abs_pressure,
                    diff_pressure: 0.0,
                    pressure_alt,
                    temperature: 25.0,
                    fields_updated,
                    id: 0,
                }));
            }
        }
        if due(tick, r.attitude_hz) {
            let n = self.config.attitude_noise_std_rad;
            let e = state::euler(&x) + self.rng.gaussian3(n);
            let w = self.last_gyro;
            self.send(&MavMessage::ATTITUDE(ATTITUDE_DATA {
                time_boot_ms,
                roll: e.x as f32,
                pitch: e.y as f32,
                yaw: quadd_dynamics::kinematics::wrap_angle(e.z) as f32,
                rollspeed: w.x as f32,
                pitchspeed: w.y as f32,
                yawspeed: w.z as f32,
            }));
        }
        if self.config.local_position && due(tick, r.local_position_hz) {
            let p = state::position(&x) - self.local_origin
                + self.rng.gaussian3(self.config.position_noise_std_m);
            let v = state::velocity(&x) + self.rng.gaussian3(self.config.velocity_noise_std_m_s);
            self.send(&MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms,
                x: p.x as f32,
                y: p.y as f32,
                z: p.z as f32,
                vx: v.x as f32,
                vy: v.y as f32,
                vz: v.z as f32,
            }));
        }
        if self.config.barometer && due(tick, r.scaled_pressure_hz) {
            let baro = self.baro.sample(t, &x);
            self.send(&MavMessage::SCALED_PRESSURE(SCALED_PRESSURE_DATA {
                time_boot_ms,
                press_abs: (isa_pressure_pa(baro.altitude_m) / 100.0) as f32,
                press_diff: 0.0,
                temperature: 2500,
                temperature_press_diff: 0,
            }));
        }
        if due(tick, r.altitude_hz) {
            let baro = self.baro.sample(t, &x);
            let h = self.local_origin.z - x[state::Z];
            let above_ground = self
                .config
                .environment
                .ground_z_m
                .map(|zg| zg - x[state::Z]);
            self.send(&MavMessage::ALTITUDE(ALTITUDE_DATA {
                time_usec,
                altitude_monotonic: baro.altitude_m as f32,
                altitude_amsl: baro.altitude_m as f32,
                altitude_local: h as f32,
                altitude_relative: baro.altitude_m as f32,
                altitude_terrain: above_ground.map_or(-1001.0, |v| v as f32),
                bottom_clearance: -1.0,
            }));
        }
        if due(tick, r.sys_status_hz) {
            // A 3S 2.2 Ah pack: 12.6 V full, 4 % sag per 10 A.
            let capacity_j = 2.2 * 3600.0 * 11.1;
            let remaining = (1.0 - self.energy_used_j / capacity_j).clamp(0.0, 1.0);
            let current_a = 12.0
                * self
                    .plant
                    .mixer()
                    .wrench_from_speeds(&self.ps.rotor_speed_rad_s)
                    .0
                / 11.1
                + 0.45;
            let voltage = (10.5 + 2.1 * remaining) * (1.0 - 0.004 * current_a);
            let mut sensors = MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_GYRO
                | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_ACCEL
                | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_MAG;
            if self.config.barometer {
                sensors |= MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE;
            }
            self.send(&MavMessage::SYS_STATUS(SYS_STATUS_DATA {
                onboard_control_sensors_present: sensors,
                onboard_control_sensors_enabled: sensors,
                onboard_control_sensors_health: sensors,
                load: 100,
                voltage_battery: (voltage * 1e3) as u16,
                current_battery: (current_a * 100.0) as i16,
                drop_rate_comm: 0,
                errors_comm: self.decoder.stats().crc_errors.min(u64::from(u16::MAX)) as u16,
                errors_count1: 0,
                errors_count2: 0,
                errors_count3: 0,
                errors_count4: 0,
                battery_remaining: (remaining * 100.0).round() as i8,
                onboard_control_sensors_present_extended: MavSysStatusSensorExtended::empty(),
                onboard_control_sensors_enabled_extended: MavSysStatusSensorExtended::empty(),
                onboard_control_sensors_health_extended: MavSysStatusSensorExtended::empty(),
            }));
        }
        if due(tick, r.heartbeat_hz) {
            let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
            if self.armed {
                base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
            }
            let autopilot = match self.config.autopilot {
                Autopilot::Px4 => MavAutopilot::MAV_AUTOPILOT_PX4,
                Autopilot::ArduPilot | Autopilot::Generic => {
                    MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA
                }
            };
            self.send(&MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                custom_mode: self.custom_mode,
                mavtype: MavType::MAV_TYPE_QUADROTOR,
                autopilot,
                base_mode: base,
                system_status: if self.armed {
                    MavState::MAV_STATE_ACTIVE
                } else {
                    MavState::MAV_STATE_STANDBY
                },
                mavlink_version: 3,
            }));
        }
    }

    fn publish(&mut self) {
        if let Some(f) = &self.flight {
            self.custom_mode = f.custom_mode();
            let s = &mut self.snapshot;
            s.landing_targets_used = f.landing_targets_used;
            if s.failsafe != f.failsafe {
                s.failsafe.clone_from(&f.failsafe);
            }
            if s.mode_log.len() != f.mode_log.len() {
                s.mode_log.clone_from(&f.mode_log);
            }
            if s.custom_mode != self.custom_mode {
                s.mode_name = f.mode_name();
            }
        } else if self.snapshot.custom_mode != self.custom_mode {
            let name = autopilot::mode_name(Autopilot::Generic, self.custom_mode);
            let s = &mut self.snapshot;
            if s.mode_log.len() < flight::MODE_LOG_CAP {
                s.mode_log.push((self.ps.t, name.clone()));
            }
            s.mode_name = name;
        }
        let s = &mut self.snapshot;
        s.t_s = self.ps.t;
        s.state.copy_from_slice(self.ps.x.as_slice());
        s.rotor_speed_rad_s = self.ps.rotor_speed_rad_s;
        s.armed = self.armed;
        s.custom_mode = self.custom_mode;
        s.decode = self.decoder.stats();
        s.on_ground = self.ps.contact.on_ground;
        s.touchdowns = self.ps.contact.touchdowns;
        s.last_touchdown = self.ps.contact.last_touchdown.map(TouchdownRecord::from);
        self.status
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone_from(&self.snapshot);
    }
}

/// ISA pressure at altitude `h_m` above sea level [Pa] (troposphere).
pub fn isa_pressure_pa(h_m: f64) -> f64 {
    101_325.0 * (1.0 - 2.255_77e-5 * h_m).max(0.0).powf(5.255_88)
}
