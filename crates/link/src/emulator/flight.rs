//! The flight code of an emulated PX4 or ArduCopter autopilot: its modes, what each does with
//! the setpoints, commands and parameters it is sent, its position controller, land detector
//! and failsafes. Pure: time, the vehicle state and the messages come in as arguments; the
//! [`super::Emulator`] thread owns the I/O and the plant.
//!
//! Position control (both autopilots' own modes: hold, take-off, land, precision land) is the
//! cascade PX4's `mc_pos_control` and ArduPilot's `AC_PosControl` run, on the true position and
//! velocity plus white noise of the configured standard deviations (what an EKF with GPS
//! gives):
//!
//! ```text
//! v_sp,xy = sat(K_p,xy (p_sp − p̂), 1 m/s)         a_xy = sat(K_v,xy (v_sp − v̂), 3 m/s²)
//! v_sp,z  = sat(K_p,z (z_sp − ẑ), climb/descent limits)  or the mode's descent rate
//! a_z     = sat(K_v,z (v_sp,z − v̂_z), ±4 m/s²)
//! θ_d = atan2(−a_fwd, g − a_z),  φ_d = atan2(a_right cos θ_d, g − a_z)  (tilt ≤ 35°, yaw held)
//! u   = m (g − a_z) / (cos φ cos θ)                                 (actual attitude)
//! ```
//!
//! then the autopilot's attitude loop ([`AttitudeLoop::px4`] / [`AttitudeLoop::ardupilot`])
//! gives the moments; the caller mixes (u, M) to rotor speeds. Gains: PX4 `MPC_XY_P` 0.95,
//! `MPC_XY_VEL_P_ACC` 1.8, `MPC_Z_P` 1, `MPC_Z_VEL_P_ACC` 4; ArduCopter `PSC_POSXY_P` 1,
//! `PSC_VELXY_P` 2, `PSC_POSZ_P` 1, `PSC_VELZ_P` 5. The velocity loops have no integrator
//! (see `vertical_accel`): the emulated vehicle's m and g are known exactly.
//!
//! On the ground, a mode that does not ask to climb (climb demand below 0.05 m/s) keeps the
//! motors at idle, as both autopilots do while landed.
//!
//! Land detector: on the ground (the plant's contact) with commanded thrust below m g / 2 for
//! 1 s → landed. PX4 then disarms after `COM_DISARM_LAND` = 2 s, in any mode, once the vehicle
//! has flown since arming. ArduCopter disarms at once when landed in LAND, and after
//! `DISARM_DELAY` = 10 s landed in its other modes. The mode log records the disarm as
//! `"<MODE> (landed: disarmed)"`.

use std::collections::VecDeque;

use nalgebra::Vector3;
use quadd_dynamics::inner_loop::AttitudeLoop;
use quadd_dynamics::sensors::Rng;
use quadd_dynamics::{Params, State, state};

use crate::autopilot::{self, Autopilot, FlightMode, copter};
use crate::command::{ThrustField, VehicleCommand};
use crate::dialect::{LANDING_TARGET_DATA, MavBool, MavFrame, MavParamType, MavResult};

/// PX4 `MPC_LAND_SPEED`: AUTO.LAND / AUTO.PRECLAND descent rate [m/s].
pub const PX4_LAND_SPEED_M_S: f64 = 0.7;
/// PX4 `MPC_TKO_SPEED`: AUTO.TAKEOFF climb rate [m/s].
pub const PX4_TAKEOFF_SPEED_M_S: f64 = 1.5;
/// PX4 `MIS_TAKEOFF_ALT`: take-off altitude above home when none is given [m].
pub const PX4_TAKEOFF_ALT_M: f64 = 2.5;
/// PX4 `PLD_HACC_RAD`: AUTO.PRECLAND descends once this close to the target horizontally [m].
pub const PX4_PLD_HACC_RAD_M: f64 = 0.2;
/// PX4 `PLD_BTOUT`: AUTO.PRECLAND falls back to a normal landing after this long without a
/// target [s].
pub const PX4_PLD_BTOUT_S: f64 = 5.0;
/// PX4 `COM_DISARM_LAND`: disarm this long after landing [s].
pub const PX4_DISARM_LAND_S: f64 = 2.0;
/// PX4 offboard: the setpoint stream must have reached this rate over the last second before
/// OFFBOARD is accepted [Hz].
pub const PX4_OFFBOARD_MIN_RATE_HZ: f64 = 2.0;
/// ArduCopter `GUID_TIMEOUT`: attitude targets older than this give level and zero climb [s].
pub const COPTER_GUID_TIMEOUT_S: f64 = 3.0;
/// ArduCopter precision landing: a LANDING_TARGET younger than this steers LAND [s].
pub const COPTER_PLND_TARGET_TIMEOUT_S: f64 = 1.0;
/// ArduCopter `DISARM_DELAY`: disarm after this long landed outside LAND [s].
pub const COPTER_DISARM_DELAY_S: f64 = 10.0;
/// `GUID_OPTIONS` bit 3 (value 8), "SetAttitudeTarget_ThrustAsThrust".
pub const GUID_OPTIONS_THRUST_AS_THRUST: u32 = 8;
/// Land detector: on the ground with low thrust this long → landed [s].
pub const LAND_DETECT_S: f64 = 1.0;
/// Horizontal speed limit of the position modes [m/s].
pub const MAX_SPEED_XY_M_S: f64 = 1.0;
/// Horizontal acceleration limit of the position modes [m/s²].
pub const MAX_ACCEL_XY_M_S2: f64 = 3.0;
/// Most entries kept in the mode log (later changes are dropped).
pub const MODE_LOG_CAP: usize = 1000;

/// Climb demand below which a landed vehicle keeps its motors at idle [m/s].
const TAKEOFF_CLIMB_M_S: f64 = 0.05;
/// Vertical acceleration limit [m/s²].
const MAX_ACCEL_Z_M_S2: f64 = 4.0;
/// Largest tilt the position controller asks for [rad] (35°).
const MAX_TILT_RAD: f64 = 0.610_865_238;

/// The emulated autopilot's internal mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Mode {
    /// ArduCopter STABILIZE (no pilot: throttle 0, motors idle).
    Stabilize,
    /// PX4 OFFBOARD / ArduCopter GUIDED_NOGPS: attitude targets flown.
    Offboard,
    /// ArduCopter GUIDED flying attitude targets (its "angle" sub mode); reported as GUIDED.
    GuidedAngle,
    /// PX4 AUTO.TAKEOFF / ArduCopter GUIDED taking off.
    Takeoff,
    /// PX4 AUTO.LOITER / ArduCopter GUIDED holding position.
    Hold,
    /// PX4 AUTO.LAND / ArduCopter LAND.
    Land,
    /// PX4 AUTO.PRECLAND.
    PrecisionLand,
}

/// Position-loop gains.
#[derive(Debug, Clone, Copy)]
struct Gains {
    pos_xy: f64,
    vel_xy: f64,
    pos_z: f64,
    vel_z: f64,
}

/// One parameter an emulated ArduCopter serves.
#[derive(Debug, Clone)]
struct Param {
    name: &'static str,
    value: f32,
    kind: MavParamType,
}

/// A PARAM_VALUE to send: (name, value, type, index, count).
pub(super) struct ParamOut {
    pub name: &'static str,
    pub value: f32,
    pub kind: MavParamType,
    pub index: u16,
    pub count: u16,
}

/// The last attitude target: Euler angles [rad], thrust field, arrival time [s].
#[derive(Debug, Clone, Copy)]
struct AttitudeTarget {
    euler: Vector3<f64>,
    field: f64,
    t: f64,
}

/// Settings the flight code takes from the emulator configuration.
#[derive(Debug, Clone, Copy)]
pub(super) struct FlightSettings {
    pub autopilot: Autopilot,
    pub params: Params,
    /// The field value that hovers the vehicle (physics of the thrust field).
    pub hover_thrust: f64,
    pub offboard_loss_timeout_s: f64,
    pub guid_options: u32,
    pub position_noise_std_m: f64,
    pub velocity_noise_std_m_s: f64,
    pub seed: u64,
    /// Origin of the local frame (LOCAL_POSITION_NED), world NED [m].
    pub local_origin: Vector3<f64>,
}

/// The flight code of an emulated PX4 or ArduCopter (see the [module docs](self)).
pub(super) struct FlightCode {
    s: FlightSettings,
    attitude_loop: AttitudeLoop,
    gains: Gains,
    mode: Mode,
    target: Option<AttitudeTarget>,
    /// Arrival times of attitude targets within the last second [s].
    arrivals: VecDeque<f64>,
    /// Position setpoint, world NED [m] (horizontal for every position mode; z for hold and
    /// take-off).
    pos_sp: Vector3<f64>,
    yaw_sp: f64,
    /// Home (ArduCopter: where it armed), world NED [m].
    home: Vector3<f64>,
    /// The last usable landing target, world NED [m], and when it came [s].
    landing_target: Option<(Vector3<f64>, f64)>,
    /// When the current precision landing started [s].
    precland_since: f64,
    precland_fallback: bool,
    airborne_since_arm: bool,
    low_on_ground_since: Option<f64>,
    landed_since: Option<f64>,
    last_u: f64,
    rng: Rng,
    params: Vec<Param>,
    /// LANDING_TARGETs used by a precision landing.
    pub landing_targets_used: u64,
    /// The last failsafe taken.
    pub failsafe: Option<String>,
    /// (time [s], mode name) at each change.
    pub mode_log: Vec<(f64, String)>,
}

impl FlightCode {
    /// The flight code of `s.autopilot` (PX4 or ArduPilot; `None` for Generic), starting
    /// disarmed in PX4 AUTO.LOITER or ArduCopter STABILIZE.
    pub fn new(s: FlightSettings) -> Option<Self> {
        let (attitude_loop, gains, mode) = match s.autopilot {
            Autopilot::Px4 => (
                AttitudeLoop::px4(),
                Gains {
                    pos_xy: 0.95,
                    vel_xy: 1.8,
                    pos_z: 1.0,
                    vel_z: 4.0,
                },
                Mode::Hold,
            ),
            Autopilot::ArduPilot => (
                AttitudeLoop::ardupilot(),
                Gains {
                    pos_xy: 1.0,
                    vel_xy: 2.0,
                    pos_z: 1.0,
                    vel_z: 5.0,
                },
                Mode::Stabilize,
            ),
            Autopilot::Generic => return None,
        };
        let params = match s.autopilot {
            Autopilot::ArduPilot => {
                let p = |name, value, kind| Param { name, value, kind };
                vec![
                    p(
                        "GUID_OPTIONS",
                        s.guid_options as f32,
                        MavParamType::MAV_PARAM_TYPE_INT32,
                    ),
                    p("WPNAV_SPEED_UP", 250.0, MavParamType::MAV_PARAM_TYPE_REAL32),
                    p("WPNAV_SPEED_DN", 150.0, MavParamType::MAV_PARAM_TYPE_REAL32),
                    p(
                        "MOT_THST_HOVER",
                        s.hover_thrust as f32,
                        MavParamType::MAV_PARAM_TYPE_REAL32,
                    ),
                    p("PLND_ENABLED", 1.0, MavParamType::MAV_PARAM_TYPE_INT8),
                    p("PLND_TYPE", 1.0, MavParamType::MAV_PARAM_TYPE_INT8),
                    p("LAND_SPEED", 50.0, MavParamType::MAV_PARAM_TYPE_INT16),
                ]
            }
            _ => Vec::new(),
        };
        let mut f = Self {
            attitude_loop,
            gains,
            mode,
            target: None,
            arrivals: VecDeque::with_capacity(512),
            pos_sp: s.local_origin,
            yaw_sp: 0.0,
            home: s.local_origin,
            landing_target: None,
            precland_since: 0.0,
            precland_fallback: false,
            airborne_since_arm: false,
            low_on_ground_since: None,
            landed_since: None,
            last_u: 0.0,
            rng: Rng::stream(s.seed, 0xA7_0F11),
            params,
            landing_targets_used: 0,
            failsafe: None,
            mode_log: Vec::new(),
            s,
        };
        let name = f.mode_name();
        f.mode_log.push((0.0, name));
        Some(f)
    }

    /// HEARTBEAT `custom_mode` of the current mode (PX4's encoding, ArduCopter's number).
    pub fn custom_mode(&self) -> u32 {
        let a = self.s.autopilot;
        let fm = match self.mode {
            Mode::Stabilize => return copter::STABILIZE,
            Mode::Offboard => FlightMode::Offboard,
            Mode::GuidedAngle | Mode::Hold => FlightMode::Hold,
            Mode::Takeoff => FlightMode::Takeoff,
            Mode::Land => FlightMode::Land,
            Mode::PrecisionLand => FlightMode::PrecisionLand,
        };
        autopilot::custom_mode(a, fm).unwrap_or(0)
    }

    /// The current mode's name (`"AUTO.LOITER"`, `"GUIDED_NOGPS"`, ...).
    pub fn mode_name(&self) -> String {
        autopilot::mode_name(self.s.autopilot, self.custom_mode())
    }

    fn param(&self, name: &str) -> Option<f64> {
        self.params
            .iter()
            .find(|p| p.name == name)
            .map(|p| f64::from(p.value))
    }

    fn px4(&self) -> bool {
        self.s.autopilot == Autopilot::Px4
    }

    fn hover_n(&self) -> f64 {
        self.s.params.m * self.s.params.g
    }

    fn log(&mut self, t: f64, what: String) {
        if self.mode_log.len() < MODE_LOG_CAP {
            self.mode_log.push((t, what));
        }
    }

    /// Enters `mode` at time `t` with the vehicle at `x` (position modes hold where it is).
    fn set_mode(&mut self, t: f64, mode: Mode, x: &State) {
        let before = self.mode_name();
        self.mode = mode;
        self.pos_sp = state::position(x);
        self.yaw_sp = x[state::PSI];
        self.landing_target = None;
        if mode == Mode::PrecisionLand {
            self.precland_since = t;
            self.precland_fallback = false;
        }
        let after = self.mode_name();
        if after != before {
            self.log(t, after);
        }
    }

    /// An attitude target arrived (SET_ATTITUDE_TARGET, already converted to Euler angles and
    /// the thrust field). Returns false if the autopilot ignores it in its current mode.
    pub fn on_attitude_target(&mut self, t: f64, euler: Vector3<f64>, field: f64) -> bool {
        let euler = if euler.iter().all(|v| v.is_finite()) {
            euler
        } else {
            Vector3::zeros()
        };
        self.target = Some(AttitudeTarget { euler, field, t });
        while self.arrivals.front().is_some_and(|&a| a <= t - 1.0) {
            self.arrivals.pop_front();
        }
        if self.arrivals.len() < self.arrivals.capacity() {
            self.arrivals.push_back(t);
        }
        match (self.s.autopilot, self.mode) {
            // PX4 keeps the stream for OFFBOARD (it is what makes OFFBOARD available).
            (Autopilot::Px4, _) | (_, Mode::Offboard | Mode::GuidedAngle) => true,
            // ArduCopter GUIDED switches to its angle sub mode.
            (Autopilot::ArduPilot, Mode::Hold | Mode::Takeoff) => {
                self.mode = Mode::GuidedAngle;
                true
            }
            _ => false,
        }
    }

    /// Setpoints in the last second (PX4's offboard availability check).
    fn stream_ok(&self, t: f64) -> bool {
        let n = self.arrivals.iter().filter(|&&a| a > t - 1.0).count();
        n as f64 >= PX4_OFFBOARD_MIN_RATE_HZ
    }

    /// A LANDING_TARGET arrived at `t` with the vehicle at `x`. Returns true if a precision
    /// landing uses it: PX4 in AUTO.PRECLAND with MAV_FRAME_LOCAL_NED (x, y, z in the
    /// LOCAL_POSITION_NED frame), ArduCopter in LAND with `PLND_ENABLED` and
    /// MAV_FRAME_BODY_FRD (x, y, z of the target from the vehicle, body FRD); both need
    /// `position_valid`.
    pub fn on_landing_target(&mut self, t: f64, m: &LANDING_TARGET_DATA, x: &State) -> bool {
        if m.position_valid != MavBool::MAV_BOOL_TRUE {
            return false;
        }
        let p = Vector3::new(f64::from(m.x), f64::from(m.y), f64::from(m.z));
        if !p.iter().all(|v| v.is_finite()) {
            return false;
        }
        let world = match (self.s.autopilot, m.frame) {
            (Autopilot::Px4, MavFrame::MAV_FRAME_LOCAL_NED) if self.mode == Mode::PrecisionLand => {
                self.s.local_origin + p
            }
            (Autopilot::ArduPilot, MavFrame::MAV_FRAME_BODY_FRD)
                if self.mode == Mode::Land && self.param("PLND_ENABLED").unwrap_or(0.0) >= 0.5 =>
            {
                let r = quadd_dynamics::kinematics::rotation_matrix(
                    x[state::PHI],
                    x[state::THETA],
                    x[state::PSI],
                );
                state::position(x) + r * p
            }
            _ => return false,
        };
        self.landing_target = Some((world, t));
        self.landing_targets_used += 1;
        true
    }

    /// PARAM_REQUEST_READ: by name, or by index when `index` ≥ 0. Unknown: `None` (not
    /// answered, as ArduPilot does).
    pub fn param_read(&self, name: &str, index: i16) -> Option<ParamOut> {
        let i = if index >= 0 {
            usize::try_from(index)
                .ok()
                .filter(|&i| i < self.params.len())?
        } else {
            self.params.iter().position(|p| p.name == name)?
        };
        let p = &self.params[i];
        Some(ParamOut {
            name: p.name,
            value: p.value,
            kind: p.kind,
            index: u16::try_from(i).unwrap_or(u16::MAX),
            count: u16::try_from(self.params.len()).unwrap_or(u16::MAX),
        })
    }

    /// PARAM_SET: stores the value (integers rounded) and answers with the stored value;
    /// unknown names are not answered.
    pub fn param_set(&mut self, name: &str, value: f32) -> Option<ParamOut> {
        if !value.is_finite() {
            return None;
        }
        let i = self.params.iter().position(|p| p.name == name)?;
        let p = &mut self.params[i];
        p.value = if p.kind == MavParamType::MAV_PARAM_TYPE_REAL32 {
            value
        } else {
            value.round()
        };
        self.param_read(name, -1)
    }

    /// A COMMAND_LONG (other than SET_MESSAGE_INTERVAL, which the emulator handles for every
    /// autopilot). `armed` is the vehicle's arming state, changed here.
    pub fn command(
        &mut self,
        t: f64,
        cmd: VehicleCommand,
        x: &State,
        on_ground: bool,
        armed: &mut bool,
    ) -> MavResult {
        use MavResult::{
            MAV_RESULT_ACCEPTED, MAV_RESULT_DENIED, MAV_RESULT_FAILED,
            MAV_RESULT_TEMPORARILY_REJECTED, MAV_RESULT_UNSUPPORTED,
        };
        match cmd {
            VehicleCommand::Arm => {
                if *armed {
                    MAV_RESULT_ACCEPTED
                } else if !on_ground || (!self.px4() && self.mode == Mode::Land) {
                    // ArduCopter's LAND is not an armable mode.
                    MAV_RESULT_FAILED
                } else {
                    *armed = true;
                    self.airborne_since_arm = false;
                    self.low_on_ground_since = None;
                    self.landed_since = None;
                    self.home = state::position(x);
                    self.pos_sp = state::position(x);
                    self.yaw_sp = x[state::PSI];
                    MAV_RESULT_ACCEPTED
                }
            }
            VehicleCommand::Disarm if *armed && !on_ground => MAV_RESULT_DENIED,
            VehicleCommand::Disarm | VehicleCommand::ForceDisarm => {
                *armed = false;
                MAV_RESULT_ACCEPTED
            }
            VehicleCommand::SetMode {
                custom_mode,
                custom_sub_mode,
            } => {
                let mode = if self.px4() {
                    match (custom_mode, custom_sub_mode) {
                        (6, _) => Mode::Offboard,
                        (4, 2) => Mode::Takeoff,
                        (4, 3) => Mode::Hold,
                        (4, 6) => Mode::Land,
                        (4, 9) => Mode::PrecisionLand,
                        _ => return MAV_RESULT_UNSUPPORTED,
                    }
                } else {
                    match custom_mode {
                        copter::STABILIZE => Mode::Stabilize,
                        copter::GUIDED => Mode::Hold,
                        copter::LAND => Mode::Land,
                        copter::GUIDED_NOGPS => Mode::Offboard,
                        _ => return MAV_RESULT_UNSUPPORTED,
                    }
                };
                if self.px4() && mode == Mode::Offboard && !self.stream_ok(t) {
                    return MAV_RESULT_TEMPORARILY_REJECTED;
                }
                let same = mode == self.mode
                    || (mode == Mode::Hold && self.mode == Mode::GuidedAngle && !self.px4());
                if !same {
                    self.set_mode(t, mode, x);
                    if mode == Mode::Takeoff {
                        // PX4 AUTO.TAKEOFF selected as a mode: MIS_TAKEOFF_ALT above home.
                        self.pos_sp.z = self.home.z - PX4_TAKEOFF_ALT_M;
                    }
                }
                MAV_RESULT_ACCEPTED
            }
            VehicleCommand::Takeoff { altitude_m } => {
                let altitude_m = f64::from(altitude_m);
                if self.px4() {
                    // param7 is AMSL: the emulator's AMSL is the barometer's altitude, −z of
                    // the world frame.
                    let z_sp = if altitude_m.is_finite() {
                        -altitude_m
                    } else {
                        self.home.z - PX4_TAKEOFF_ALT_M
                    };
                    self.set_mode(t, Mode::Takeoff, x);
                    self.pos_sp.z = z_sp;
                    MAV_RESULT_ACCEPTED
                } else {
                    // ArduCopter: armed, landed, in GUIDED; param7 above home.
                    let guided = matches!(self.mode, Mode::Hold | Mode::GuidedAngle);
                    if !(*armed && on_ground && guided && altitude_m.is_finite()) {
                        return MAV_RESULT_FAILED;
                    }
                    self.mode = Mode::Takeoff;
                    self.pos_sp = state::position(x);
                    self.yaw_sp = x[state::PSI];
                    self.pos_sp.z = self.home.z - altitude_m;
                    MAV_RESULT_ACCEPTED
                }
            }
            VehicleCommand::Land => {
                if self.mode != Mode::Land {
                    self.set_mode(t, Mode::Land, x);
                }
                MAV_RESULT_ACCEPTED
            }
            VehicleCommand::SetMessageInterval { .. } => MAV_RESULT_UNSUPPORTED,
        }
    }

    /// One control step at time `t` [s] with the vehicle at `x` (true state),
    /// `on_ground` the plant's contact. Returns the commanded (u [N], M [N·m]), or `None` for
    /// motors at idle. May disarm (land detector).
    pub fn step(
        &mut self,
        t: f64,
        x: &State,
        on_ground: bool,
        armed: &mut bool,
    ) -> Option<(f64, Vector3<f64>)> {
        self.failsafes(t, x, *armed);
        let out = if *armed {
            self.fly(t, x, on_ground)
        } else {
            None
        };
        self.last_u = out.map_or(0.0, |(u, _)| u);
        if *armed {
            self.land_detector(t, on_ground, armed);
        }
        if *armed { out } else { None }
    }

    fn failsafes(&mut self, t: f64, x: &State, armed: bool) {
        if self.px4() && self.mode == Mode::Offboard {
            let age = self.target.map_or(f64::INFINITY, |s| t - s.t);
            if age > self.s.offboard_loss_timeout_s {
                if armed {
                    self.set_mode(t, Mode::Land, x);
                    self.failsafe = Some(format!(
                        "offboard setpoints lost for {:.1} s: {}",
                        self.s.offboard_loss_timeout_s,
                        self.mode_name()
                    ));
                } else {
                    self.set_mode(t, Mode::Hold, x);
                }
            }
        }
        if self.mode == Mode::PrecisionLand && !self.precland_fallback {
            let since = self
                .landing_target
                .map_or(self.precland_since, |(_, tt)| tt.max(self.precland_since));
            if t - since > PX4_PLD_BTOUT_S {
                self.precland_fallback = true;
                self.pos_sp = state::position(x);
                let what = format!(
                    "{} (no target for {PX4_PLD_BTOUT_S:.0} s: landing)",
                    self.mode_name()
                );
                self.log(t, what);
            }
        }
    }

    fn land_detector(&mut self, t: f64, on_ground: bool, armed: &mut bool) {
        if !on_ground {
            self.airborne_since_arm = true;
            self.low_on_ground_since = None;
            self.landed_since = None;
            return;
        }
        if self.last_u < 0.5 * self.hover_n() {
            let since = *self.low_on_ground_since.get_or_insert(t);
            if t - since >= LAND_DETECT_S && self.landed_since.is_none() {
                self.landed_since = Some(t);
            }
        } else {
            self.low_on_ground_since = None;
            self.landed_since = None;
        }
        let Some(landed) = self.landed_since else {
            return;
        };
        if !self.airborne_since_arm {
            return;
        }
        let delay = if self.px4() {
            PX4_DISARM_LAND_S
        } else if self.mode == Mode::Land {
            0.0
        } else {
            COPTER_DISARM_DELAY_S
        };
        if t - landed >= delay {
            *armed = false;
            let what = format!("{} (landed: disarmed)", self.mode_name());
            self.log(t, what);
        }
    }

    /// The estimate the position controller flies on: truth plus white noise.
    fn estimate(&mut self, x: &State) -> (Vector3<f64>, Vector3<f64>) {
        let p = state::position(x) + self.rng.gaussian3(self.s.position_noise_std_m);
        let v = state::velocity(x) + self.rng.gaussian3(self.s.velocity_noise_std_m_s);
        (p, v)
    }

    fn fly(&mut self, t: f64, x: &State, on_ground: bool) -> Option<(f64, Vector3<f64>)> {
        match self.mode {
            Mode::Stabilize => None,
            Mode::Offboard | Mode::GuidedAngle => self.fly_attitude(t, x, on_ground),
            Mode::Hold => self.fly_position(x, on_ground, Vertical::Hold),
            Mode::Takeoff => {
                let speed = if self.px4() {
                    PX4_TAKEOFF_SPEED_M_S
                } else {
                    self.param("WPNAV_SPEED_UP").unwrap_or(250.0) / 100.0
                };
                if (x[state::Z] - self.pos_sp.z).abs() < 0.1 {
                    // Reached: PX4 loiters there, ArduCopter's GUIDED holds it.
                    let z = self.pos_sp.z;
                    if self.px4() {
                        self.set_mode(t, Mode::Hold, x);
                    } else {
                        self.mode = Mode::Hold;
                    }
                    self.pos_sp.z = z;
                    return self.fly_position(x, on_ground, Vertical::Hold);
                }
                self.fly_position(x, on_ground, Vertical::Climb(speed))
            }
            Mode::Land => {
                let speed = if self.px4() {
                    PX4_LAND_SPEED_M_S
                } else {
                    self.param("LAND_SPEED").unwrap_or(50.0) / 100.0
                };
                if !self.px4() {
                    // ArduCopter precision landing: steer to a fresh target while descending.
                    match self.landing_target {
                        Some((p, tt)) if t - tt <= COPTER_PLND_TARGET_TIMEOUT_S => {
                            self.pos_sp.x = p.x;
                            self.pos_sp.y = p.y;
                        }
                        Some(_) => {
                            // Lost: hold where it is.
                            self.landing_target = None;
                            self.pos_sp = state::position(x);
                        }
                        None => {}
                    }
                }
                self.fly_position(x, on_ground, Vertical::Descend(speed))
            }
            Mode::PrecisionLand => {
                if self.precland_fallback {
                    return self.fly_position(x, on_ground, Vertical::Descend(PX4_LAND_SPEED_M_S));
                }
                let Some((p, _)) = self.landing_target else {
                    return self.fly_position(x, on_ground, Vertical::Hold);
                };
                self.pos_sp.x = p.x;
                self.pos_sp.y = p.y;
                let e = Vector3::new(p.x - x[state::X], p.y - x[state::Y], 0.0).norm();
                if e <= PX4_PLD_HACC_RAD_M {
                    // Descend above the target; the altitude to hold if it drifts off again.
                    self.pos_sp.z = x[state::Z];
                    self.fly_position(x, on_ground, Vertical::Descend(PX4_LAND_SPEED_M_S))
                } else {
                    self.fly_position(x, on_ground, Vertical::Hold)
                }
            }
        }
    }

    /// PX4 OFFBOARD / ArduCopter GUIDED_NOGPS (and GUIDED's angle sub mode).
    fn fly_attitude(&mut self, t: f64, x: &State, on_ground: bool) -> Option<(f64, Vector3<f64>)> {
        let hover = ThrustField::Collective {
            hover_thrust: self.s.hover_thrust,
            hover_n: self.hover_n(),
        };
        if self.px4() {
            // OFFBOARD: the failsafe handles a stale stream; fly the last target.
            let tg = self.target?;
            let u = hover.thrust_n_from_field(tg.field).unwrap_or(0.0);
            let m = self.attitude_loop.moments(&self.s.params, x, &tg.euler);
            return Some((u, m));
        }
        let fresh = self.target.filter(|tg| t - tg.t <= COPTER_GUID_TIMEOUT_S);
        let guid_options = self.param("GUID_OPTIONS").unwrap_or(0.0) as u32;
        match fresh {
            Some(tg) if guid_options & GUID_OPTIONS_THRUST_AS_THRUST != 0 => {
                let u = hover.thrust_n_from_field(tg.field).unwrap_or(0.0);
                let m = self.attitude_loop.moments(&self.s.params, x, &tg.euler);
                Some((u, m))
            }
            _ => {
                // Climb-rate field, or GUID_TIMEOUT: level, zero climb rate, yaw held.
                let (euler, climb) = match fresh {
                    Some(tg) => {
                        let rate = ThrustField::ClimbRate {
                            speed_up_m_s: self.param("WPNAV_SPEED_UP").unwrap_or(250.0) / 100.0,
                            speed_down_m_s: self.param("WPNAV_SPEED_DN").unwrap_or(150.0) / 100.0,
                        };
                        (
                            tg.euler,
                            rate.climb_rate_from_field(tg.field).unwrap_or(0.0),
                        )
                    }
                    None => (Vector3::new(0.0, 0.0, x[state::PSI]), 0.0),
                };
                if on_ground && climb < TAKEOFF_CLIMB_M_S {
                    return None;
                }
                let (_, v) = self.estimate(x);
                let a_z = self.vertical_accel(-climb, v.z);
                let u = self.collective(x, a_z);
                let m = self.attitude_loop.moments(&self.s.params, x, &euler);
                Some((u, m))
            }
        }
    }

    /// The vertical-velocity loop: a_z [m/s², NED] for velocity setpoint `vz_sp` [m/s, NED],
    /// proportional only: the collective's m g feedforward is exact for the emulated vehicle,
    /// and an integrator's zero makes a climb-rate step creep for seconds (5 % of the step
    /// after 2 s with PX4's `MPC_Z_VEL_I_ACC` = 2), which a held thrust field must not. With
    /// drag c [N·s/m] a steady climb falls short by c v / (m K_v,z).
    fn vertical_accel(&self, vz_sp: f64, vz: f64) -> f64 {
        (self.gains.vel_z * (vz_sp - vz)).clamp(-MAX_ACCEL_Z_M_S2, MAX_ACCEL_Z_M_S2)
    }

    /// u = m (g − a_z) / (cos φ cos θ) at the actual attitude (cosines ≥ 0.5).
    fn collective(&self, x: &State, a_z: f64) -> f64 {
        let p = &self.s.params;
        let c = (x[state::PHI].cos() * x[state::THETA].cos()).max(0.5);
        (p.m * (p.g - a_z)).max(0.0) / c
    }

    /// The position controller of the [module docs](self).
    fn fly_position(
        &mut self,
        x: &State,
        on_ground: bool,
        vertical: Vertical,
    ) -> Option<(f64, Vector3<f64>)> {
        let (p, v) = self.estimate(x);
        let g = self.gains;
        let vz_sp = match vertical {
            Vertical::Hold => (g.pos_z * (self.pos_sp.z - p.z)).clamp(-1.0, 1.0),
            Vertical::Climb(speed) => (g.pos_z * (self.pos_sp.z - p.z)).clamp(-speed, speed),
            Vertical::Descend(speed) => speed,
        };
        if on_ground && vz_sp > -TAKEOFF_CLIMB_M_S {
            // Landed and not asked to climb: motors at idle.
            return None;
        }
        // Horizontal: position → velocity → acceleration, each limited.
        let e = Vector3::new(self.pos_sp.x - p.x, self.pos_sp.y - p.y, 0.0);
        let v_sp = limit(g.pos_xy * e, MAX_SPEED_XY_M_S);
        let a_xy = limit(
            g.vel_xy * (v_sp - Vector3::new(v.x, v.y, 0.0)),
            MAX_ACCEL_XY_M_S2,
        );
        let a_z = self.vertical_accel(vz_sp, v.z);
        let gz = self.s.params.g - a_z;
        let (sy, cy) = self.yaw_sp.sin_cos();
        let a_fwd = cy * a_xy.x + sy * a_xy.y;
        let a_right = -sy * a_xy.x + cy * a_xy.y;
        let theta = (-a_fwd).atan2(gz).clamp(-MAX_TILT_RAD, MAX_TILT_RAD);
        let phi = (a_right * theta.cos())
            .atan2(gz)
            .clamp(-MAX_TILT_RAD, MAX_TILT_RAD);
        let euler = Vector3::new(phi, theta, self.yaw_sp);
        let u = self.collective(x, a_z);
        let m = self.attitude_loop.moments(&self.s.params, x, &euler);
        Some((u, m))
    }
}

/// What the vertical axis of the position controller does.
#[derive(Debug, Clone, Copy)]
enum Vertical {
    /// Hold `pos_sp.z` (speed ≤ 1 m/s).
    Hold,
    /// Climb to `pos_sp.z` at up to this speed [m/s].
    Climb(f64),
    /// Descend at this rate [m/s].
    Descend(f64),
}

/// `v` scaled down to norm ≤ `max`.
fn limit(v: Vector3<f64>, max: f64) -> Vector3<f64> {
    let n = v.norm();
    if n > max && n.is_finite() {
        v * (max / n)
    } else {
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autopilot::px4;

    fn settings(autopilot: Autopilot) -> FlightSettings {
        FlightSettings {
            autopilot,
            params: Params::default(),
            hover_thrust: 0.5,
            offboard_loss_timeout_s: 1.0,
            guid_options: 0,
            position_noise_std_m: 0.0,
            velocity_noise_std_m_s: 0.0,
            seed: 1,
            local_origin: Vector3::zeros(),
        }
    }

    #[test]
    fn generic_has_no_flight_code_and_the_others_start_in_their_modes() {
        assert!(FlightCode::new(settings(Autopilot::Generic)).is_none());
        let px4 = FlightCode::new(settings(Autopilot::Px4)).unwrap();
        assert_eq!(px4.mode_name(), "AUTO.LOITER");
        assert_eq!(px4.custom_mode(), px4::custom_mode(4, 3));
        let ap = FlightCode::new(settings(Autopilot::ArduPilot)).unwrap();
        assert_eq!((ap.mode_name(), ap.custom_mode()), ("STABILIZE".into(), 0));
        assert_eq!(ap.mode_log, vec![(0.0, "STABILIZE".to_string())]);
    }

    #[test]
    fn arducopter_parameters_are_served_and_set() {
        let mut ap = FlightCode::new(FlightSettings {
            guid_options: 8,
            ..settings(Autopilot::ArduPilot)
        })
        .unwrap();
        let p = ap.param_read("GUID_OPTIONS", -1).unwrap();
        assert_eq!(p.value.to_bits(), 8f32.to_bits());
        assert_eq!(
            (p.kind, p.index, p.count),
            (MavParamType::MAV_PARAM_TYPE_INT32, 0, 7)
        );
        for (name, v) in [
            ("WPNAV_SPEED_UP", 250.0),
            ("WPNAV_SPEED_DN", 150.0),
            ("MOT_THST_HOVER", 0.5),
            ("PLND_ENABLED", 1.0),
            ("PLND_TYPE", 1.0),
            ("LAND_SPEED", 50.0),
        ] {
            assert_eq!(
                ap.param_read(name, -1).unwrap().value.to_bits(),
                f32::to_bits(v),
                "{name}"
            );
        }
        assert!(ap.param_read("NO_SUCH_PARAM", -1).is_none());
        assert_eq!(ap.param_read("", 2).unwrap().name, "WPNAV_SPEED_DN");
        assert!(ap.param_read("", 7).is_none());
        // Integers are rounded, floats kept.
        assert_eq!(
            ap.param_set("GUID_OPTIONS", 0.4).unwrap().value.to_bits(),
            0f32.to_bits()
        );
        assert_eq!(
            ap.param_set("WPNAV_SPEED_UP", 312.5)
                .unwrap()
                .value
                .to_bits(),
            312.5f32.to_bits()
        );
        assert!(ap.param_set("NO_SUCH_PARAM", 1.0).is_none());
        assert!(
            FlightCode::new(settings(Autopilot::Px4))
                .unwrap()
                .param_read("GUID_OPTIONS", -1)
                .is_none()
        );
    }

    /// PX4: OFFBOARD needs ≥ 2 setpoints in the last second.
    #[test]
    fn px4_offboard_needs_a_setpoint_stream() {
        let mut f = FlightCode::new(settings(Autopilot::Px4)).unwrap();
        let x = State::zeros();
        let mut armed = false;
        let offboard = VehicleCommand::SetMode {
            custom_mode: 6,
            custom_sub_mode: 0,
        };
        assert_eq!(
            f.command(0.0, offboard, &x, true, &mut armed),
            MavResult::MAV_RESULT_TEMPORARILY_REJECTED
        );
        assert!(f.on_attitude_target(0.2, Vector3::zeros(), 0.0));
        assert_eq!(
            f.command(0.3, offboard, &x, true, &mut armed),
            MavResult::MAV_RESULT_TEMPORARILY_REJECTED
        );
        assert!(f.on_attitude_target(0.7, Vector3::zeros(), 0.0));
        assert_eq!(
            f.command(0.8, offboard, &x, true, &mut armed),
            MavResult::MAV_RESULT_ACCEPTED
        );
        assert_eq!(f.mode_name(), "OFFBOARD");
        // Two arrivals more than a second apart are not a stream.
        let mut g = FlightCode::new(settings(Autopilot::Px4)).unwrap();
        g.on_attitude_target(0.0, Vector3::zeros(), 0.0);
        g.on_attitude_target(1.5, Vector3::zeros(), 0.0);
        assert_eq!(
            g.command(1.6, offboard, &x, true, &mut armed),
            MavResult::MAV_RESULT_TEMPORARILY_REJECTED
        );
    }

    /// The position controller hovers a point mass with the Table 1 vehicle's m and g: at
    /// the setpoint with zero velocity it asks for level attitude and u = m g exactly.
    #[test]
    fn the_position_controller_asks_for_m_g_level_at_its_setpoint() {
        let mut f = FlightCode::new(settings(Autopilot::Px4)).unwrap();
        let mut x = State::zeros();
        x[state::Z] = -2.0;
        f.set_mode(0.0, Mode::Hold, &x);
        let (u, m) = f.fly_position(&x, false, Vertical::Hold).unwrap();
        let p = Params::default();
        assert!((u - p.m * p.g).abs() < 1e-12, "{u}");
        assert!(m.norm() < 1e-12, "{m}");
        // 1 m north of the setpoint: it pitches nose up (θ > 0 brakes / accelerates south).
        x[state::X] = 1.0;
        let (_, m) = f.fly_position(&x, false, Vertical::Hold).unwrap();
        assert!(m.y > 0.0, "{m}");
        // On the ground and not asked to climb: idle.
        assert!(
            f.fly_position(&State::zeros(), true, Vertical::Descend(0.7))
                .is_none()
        );
    }

    /// A closed-loop bench: the flight code flying the plant (Table 1, ground at z = 0) in
    /// simulated time, the way the emulator thread does, with `hook` called every step.
    struct Bench {
        f: FlightCode,
        plant: quadd_dynamics::plant::Plant,
        ps: quadd_dynamics::plant::PlantState,
        armed: bool,
    }

    impl Bench {
        fn new(s: FlightSettings) -> Self {
            let p = s.params;
            let plant = quadd_dynamics::plant::Plant::new(
                p,
                quadd_dynamics::environment::Environment {
                    ground_z_m: Some(0.0),
                    ..Default::default()
                },
            );
            let ps = quadd_dynamics::plant::PlantState::on_ground(&p, 0.0, 0.0, 0.0);
            Self {
                f: FlightCode::new(s).unwrap(),
                plant,
                ps,
                armed: false,
            }
        }

        fn cmd(&mut self, c: VehicleCommand) -> MavResult {
            let on_ground = self.ps.contact.on_ground;
            self.f
                .command(self.ps.t, c, &self.ps.x, on_ground, &mut self.armed)
        }

        fn run(&mut self, seconds: f64, mut hook: impl FnMut(&mut FlightCode, f64, &State)) {
            let end = self.ps.t + seconds;
            while self.ps.t < end {
                hook(&mut self.f, self.ps.t, &self.ps.x);
                let out = self.f.step(
                    self.ps.t,
                    &self.ps.x,
                    self.ps.contact.on_ground,
                    &mut self.armed,
                );
                let act = match out {
                    Some((u, m)) => {
                        let (sq, _) = self.plant.mixer().omega_sq_clipped(u, &m);
                        quadd_dynamics::plant::Actuation::RotorSpeeds(
                            quadd_dynamics::mixer::speeds_from_squares(&sq),
                        )
                    }
                    None => quadd_dynamics::plant::Actuation::RotorSpeeds(
                        [self.plant.params().rotor_speed_min_rad_s; 4],
                    ),
                };
                self.plant.step(&mut self.ps, &act, 1e-3).unwrap();
            }
        }
    }

    fn noisy(a: Autopilot) -> FlightSettings {
        FlightSettings {
            position_noise_std_m: 0.01,
            velocity_noise_std_m_s: 0.01,
            ..settings(a)
        }
    }

    /// PX4: NAV_TAKEOFF to 2 m AMSL climbs at ≤ MPC_TKO_SPEED, loiters there; NAV_LAND comes
    /// down at MPC_LAND_SPEED and the land detector disarms 1 s + COM_DISARM_LAND 2 s after
    /// touchdown.
    #[test]
    fn px4_takes_off_loiters_lands_and_disarms() {
        let mut b = Bench::new(noisy(Autopilot::Px4));
        assert_eq!(b.cmd(VehicleCommand::Arm), MavResult::MAV_RESULT_ACCEPTED);
        assert_eq!(
            b.cmd(VehicleCommand::Takeoff { altitude_m: 2.0 }),
            MavResult::MAV_RESULT_ACCEPTED
        );
        let mut max_climb: f64 = 0.0;
        b.run(5.0, |_, _, x| max_climb = max_climb.max(-x[state::VZ]));
        assert!(max_climb <= 1.6 && max_climb > 1.3, "{max_climb}");
        assert_eq!(b.f.mode_name(), "AUTO.LOITER");
        assert!(
            (b.ps.x[state::Z] + 2.0).abs() < 0.05,
            "{}",
            b.ps.x[state::Z]
        );
        assert!(b.ps.x[state::X].abs() < 0.05 && b.ps.x[state::Y].abs() < 0.05);
        b.run(2.0, |_, _, _| {});
        assert!(
            (b.ps.x[state::Z] + 2.0).abs() < 0.05,
            "{}",
            b.ps.x[state::Z]
        );
        assert_eq!(b.cmd(VehicleCommand::Land), MavResult::MAV_RESULT_ACCEPTED);
        let mut descent = Vec::new();
        b.run(7.0, |_, _, x| {
            if x[state::Z] < -0.3 && x[state::Z] > -1.5 {
                descent.push(x[state::VZ]);
            }
        });
        let mean = descent.iter().sum::<f64>() / descent.len() as f64;
        assert!((mean - 0.7).abs() < 0.05, "descent {mean} m/s");
        let td = b.ps.contact.last_touchdown.unwrap();
        assert!(b.ps.contact.on_ground && !b.armed, "{:?}", b.f.mode_log);
        let (t_disarm, what) = b.f.mode_log.last().unwrap().clone();
        assert_eq!(what, "AUTO.LAND (landed: disarmed)");
        let after = t_disarm - td.t;
        assert!(
            (3.0..3.1).contains(&after),
            "disarmed {after} s after touchdown"
        );
    }

    /// ArduCopter GUIDED_NOGPS: the thrust field is a climb rate (0.5 holds, 0.75 climbs at
    /// 1.25 m/s); with GUID_OPTIONS = 8 it is thrust (0.55 of a 0.5 hover: a_up = 0.1 g).
    #[test]
    fn arducopter_guided_nogps_reads_the_field_as_guid_options_say() {
        let mut b = Bench::new(noisy(Autopilot::ArduPilot));
        assert_eq!(b.cmd(VehicleCommand::Arm), MavResult::MAV_RESULT_ACCEPTED);
        let nogps = VehicleCommand::SetMode {
            custom_mode: 20,
            custom_sub_mode: 0,
        };
        assert_eq!(b.cmd(nogps), MavResult::MAV_RESULT_ACCEPTED);
        let level = Vector3::zeros();
        b.run(2.0, |f, t, _| {
            f.on_attitude_target(t, level, 0.75);
        });
        assert!(
            (b.ps.x[state::VZ] + 1.25).abs() < 0.05,
            "{}",
            b.ps.x[state::VZ]
        );
        b.run(2.0, |f, t, _| {
            f.on_attitude_target(t, level, 0.5);
        });
        let z0 = b.ps.x[state::Z];
        b.run(2.0, |f, t, _| {
            f.on_attitude_target(t, level, 0.5);
        });
        assert!(
            (b.ps.x[state::Z] - z0).abs() < 0.03,
            "drift {}",
            b.ps.x[state::Z] - z0
        );
        b.f.param_set("GUID_OPTIONS", 8.0).unwrap();
        let v0 = b.ps.x[state::VZ];
        b.run(1.0, |f, t, _| {
            f.on_attitude_target(t, level, 0.55);
        });
        let a_up = -(b.ps.x[state::VZ] - v0) / 1.0;
        assert!((a_up - 0.981).abs() < 0.03, "a_up {a_up}");
    }

    fn landing_target(frame: MavFrame, p: Vector3<f64>) -> LANDING_TARGET_DATA {
        LANDING_TARGET_DATA {
            frame,
            x: p.x as f32,
            y: p.y as f32,
            z: p.z as f32,
            position_valid: MavBool::MAV_BOOL_TRUE,
            ..Default::default()
        }
    }

    /// Both autopilots land within a few cm of a target 0.8 m from the start, given a 20 Hz
    /// LANDING_TARGET stream from the truth (PX4: local NED; ArduCopter: body FRD).
    #[test]
    fn precision_landing_lands_on_the_target() {
        let pad = Vector3::new(0.8 * 0.6, 0.8 * 0.8, 0.0);
        for a in [Autopilot::Px4, Autopilot::ArduPilot] {
            let mut b = Bench::new(noisy(a));
            assert_eq!(b.cmd(VehicleCommand::Arm), MavResult::MAV_RESULT_ACCEPTED);
            if a == Autopilot::ArduPilot {
                let guided = VehicleCommand::SetMode {
                    custom_mode: 4,
                    custom_sub_mode: 0,
                };
                assert_eq!(b.cmd(guided), MavResult::MAV_RESULT_ACCEPTED);
            }
            assert_eq!(
                b.cmd(VehicleCommand::Takeoff { altitude_m: 2.0 }),
                MavResult::MAV_RESULT_ACCEPTED,
                "{a}"
            );
            b.run(4.0, |_, _, _| {});
            assert!(
                (b.ps.x[state::Z] + 2.0).abs() < 0.1,
                "{a}: {}",
                b.ps.x[state::Z]
            );
            let mode = autopilot::set_mode_command(a, FlightMode::PrecisionLand).unwrap();
            assert_eq!(b.cmd(mode), MavResult::MAV_RESULT_ACCEPTED);
            let mut next = 0.0;
            b.run(15.0, |f, t, x| {
                if t >= next {
                    next = t + 0.05;
                    let m = if a == Autopilot::Px4 {
                        landing_target(MavFrame::MAV_FRAME_LOCAL_NED, pad)
                    } else {
                        let r = quadd_dynamics::kinematics::rotation_matrix(
                            x[state::PHI],
                            x[state::THETA],
                            x[state::PSI],
                        );
                        let rel = r.transpose() * (pad - state::position(x));
                        landing_target(MavFrame::MAV_FRAME_BODY_FRD, rel)
                    };
                    assert!(f.on_landing_target(t, &m, x));
                }
            });
            let td = b.ps.contact.last_touchdown.unwrap();
            let miss = Vector3::new(td.position_ned[0] - pad.x, td.position_ned[1] - pad.y, 0.0);
            assert!(miss.norm() < 0.05, "{a}: missed by {miss}");
            assert!(!b.armed, "{a}: {:?}", b.f.mode_log);
            assert!(b.f.landing_targets_used > 100);
        }
    }

    /// PX4: OFFBOARD flies the attitude target (field as collective thrust), and when the
    /// stream stops for COM_OF_LOSS_T it fails safe into AUTO.LAND.
    #[test]
    fn px4_offboard_loss_lands() {
        let mut b = Bench::new(noisy(Autopilot::Px4));
        b.cmd(VehicleCommand::Arm);
        let offboard = VehicleCommand::SetMode {
            custom_mode: 6,
            custom_sub_mode: 0,
        };
        b.run(0.5, |f, t, _| {
            f.on_attitude_target(t, Vector3::zeros(), 0.6);
        });
        assert_eq!(b.cmd(offboard), MavResult::MAV_RESULT_ACCEPTED);
        // 0.6 of a 0.5 hover: a_up = 0.2 g for 1 s.
        let v0 = b.ps.x[state::VZ];
        b.run(1.0, |f, t, _| {
            f.on_attitude_target(t, Vector3::zeros(), 0.6);
        });
        let a_up = -(b.ps.x[state::VZ] - v0);
        assert!((a_up - 0.2 * 9.81).abs() < 0.05, "a_up {a_up}");
        b.run(1.2, |_, _, _| {});
        assert_eq!(b.f.mode_name(), "AUTO.LAND");
        assert_eq!(
            b.f.failsafe.as_deref(),
            Some("offboard setpoints lost for 1.0 s: AUTO.LAND")
        );
        let h = -b.ps.x[state::Z];
        // Still climbing at ≈ 3.9 m/s: ≈ 2 m more before the descent at 0.7 m/s.
        b.run((h + 2.5) / 0.7 + 4.0, |_, _, _| {});
        assert!(
            b.ps.contact.on_ground && !b.armed,
            "{h} m: {:?} {:?}",
            b.f.mode_log,
            b.ps.x.as_slice()
        );
    }
}
