//! Commands to the vehicle: setpoints of the selected [`CommandProfile`] and COMMAND_LONG
//! vehicle commands (arm, disarm, mode, take-off, land, message rates), with the normalization of (u, M) to the autopilot's
//! ranges as configuration.

use nalgebra::Vector3;
use quadd_dynamics::{Frame, Params};
use serde::{Deserialize, Serialize};

use crate::MavMessage;
use crate::dialect::{
    AttitudeTargetTypemask, COMMAND_LONG_DATA, LANDING_TARGET_DATA, LandingTargetType, MavBool,
    MavCmd, MavFrame, SET_ACTUATOR_CONTROL_TARGET_DATA, SET_ATTITUDE_TARGET_DATA,
};

/// Which setpoint message quadd sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CommandProfile {
    /// SET_ACTUATOR_CONTROL_TARGET, group 0: normalized roll, pitch, yaw moments and thrust.
    /// quadd is the attitude controller (the paper's setting).
    #[default]
    Torque,
    /// SET_ATTITUDE_TARGET: attitude quaternion and the thrust field ([`ThrustField`]), for
    /// autopilots that keep their own inner loop.
    Attitude,
    /// LANDING_TARGET: the marker position, for autopilots that land themselves.
    LandingTarget,
}

/// Maps physical thrust and moments to the autopilot's normalized command ranges, linearly:
/// `throttle = u / thrust_max_n` (clamped to [0, 1]) and `controls[i] = M_i / moment_max_nm[i]`
/// (clamped to [−1, 1]). The vehicle side (the emulator) inverts the same map.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Normalization {
    /// Total thrust u at throttle 1 [N].
    pub thrust_max_n: f64,
    /// Body moments [Mα, Mβ, Mγ] at control ±1 [N·m], body FRD.
    pub moment_max_nm: [f64; 3],
}

impl Normalization {
    /// The ranges a vehicle with `params` can produce (the pinned defaults of
    /// `link.thrust_max_n` and `link.moment_max_nm`). With S = Ω_max² − Ω_min² [rad²/s²]:
    ///
    /// * thrust_max_n = 4bΩ_max² [N] (all rotors at Ω_max),
    /// * plus frame (eq. 12): moment_max_nm = [l b S, l b S, 2 d S] [N·m] — roll or pitch with
    ///   the two rotors of one arm pair at opposite limits (Mα = lb(Ω₁² − Ω₃²)),
    /// * X frame: moment_max_nm = [√2 l b S, √2 l b S, 2 d S] [N·m] — all four rotors at the
    ///   limits, each with lever l/√2 (Mα = (l/√2) b (−Ω₁² − Ω₂² + Ω₃² + Ω₄²)),
    ///
    /// and yaw 2dS in both (Mγ = d(Ω₁² − Ω₂² + Ω₃² − Ω₄²), two rotors at each limit). H is that
    /// of `quadd_dynamics::mixer` for `params.frame`.
    pub fn from_params(params: &Params) -> Self {
        let span = params.rotor_speed_max_rad_s.powi(2) - params.rotor_speed_min_rad_s.powi(2);
        let lever = match params.frame {
            Frame::Plus => params.l,
            Frame::X => std::f64::consts::SQRT_2 * params.l,
        };
        let rp = lever * params.b * span;
        Self {
            thrust_max_n: params.max_thrust(),
            moment_max_nm: [rp, rp, 2.0 * params.d * span],
        }
    }

    /// Checks that every range is finite and positive.
    pub fn validate(&self) -> Result<(), &'static str> {
        let ok = |v: f64| v.is_finite() && v > 0.0;
        if !ok(self.thrust_max_n) {
            return Err("normalization.thrust_max_n must be finite and > 0");
        }
        if !self.moment_max_nm.iter().all(|&v| ok(v)) {
            return Err("normalization.moment_max_nm must be finite and > 0");
        }
        Ok(())
    }

    /// (u [N], M [N·m]) → (throttle in [0, 1], controls in [−1, 1]³, saturated?).
    /// Non-finite inputs give zero thrust and moments.
    pub fn normalize(&self, u_n: f64, moments_nm: &Vector3<f64>) -> Normalized {
        let mut saturated = false;
        let mut clamp = |v: f64, lo: f64, hi: f64| {
            if !v.is_finite() {
                saturated = true;
                return 0.0;
            }
            if v < lo || v > hi {
                saturated = true;
            }
            v.clamp(lo, hi)
        };
        let throttle = clamp(u_n / self.thrust_max_n, 0.0, 1.0);
        let moments = [
            clamp(moments_nm.x / self.moment_max_nm[0], -1.0, 1.0),
            clamp(moments_nm.y / self.moment_max_nm[1], -1.0, 1.0),
            clamp(moments_nm.z / self.moment_max_nm[2], -1.0, 1.0),
        ];
        Normalized {
            throttle,
            moments,
            saturated,
        }
    }

    /// Normalized (throttle, controls) → (u [N], M [N·m]), clamping to the ranges first and
    /// mapping non-finite values to 0.
    pub fn denormalize(&self, throttle: f64, controls: [f64; 3]) -> (f64, Vector3<f64>) {
        let c = |v: f64, lo: f64, hi: f64| if v.is_finite() { v.clamp(lo, hi) } else { 0.0 };
        (
            c(throttle, 0.0, 1.0) * self.thrust_max_n,
            Vector3::new(
                c(controls[0], -1.0, 1.0) * self.moment_max_nm[0],
                c(controls[1], -1.0, 1.0) * self.moment_max_nm[1],
                c(controls[2], -1.0, 1.0) * self.moment_max_nm[2],
            ),
        )
    }
}

/// A normalized wrench.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Normalized {
    /// Throttle in [0, 1].
    pub throttle: f64,
    /// Roll, pitch, yaw controls in [−1, 1].
    pub moments: [f64; 3],
    /// Some input was outside the range (and was clamped) or not finite.
    pub saturated: bool,
}

/// Frame of a LANDING_TARGET position.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LandingTargetFrame {
    /// MAV_FRAME_BODY_FRD: target relative to the vehicle in body FRD (ArduPilot).
    #[default]
    BodyFrd,
    /// MAV_FRAME_LOCAL_NED: target position in the local NED frame (PX4).
    LocalNed,
}

/// One setpoint for the vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Setpoint {
    /// Thrust and body moments ([`CommandProfile::Torque`]).
    Torque {
        /// Total thrust u [N] along −z_b.
        u_n: f64,
        /// Body moments M = [Mα, Mβ, Mγ] [N·m], body FRD.
        moments_nm: Vector3<f64>,
    },
    /// Attitude and thrust field ([`CommandProfile::Attitude`]).
    Attitude {
        /// Desired ξ = [φ, θ, ψ] [rad] (ZYX, NED → FRD). Non-finite: level (ξ = 0) is sent.
        euler_rad: Vector3<f64>,
        /// SET_ATTITUDE_TARGET's `thrust` field in [0, 1], as sent (clamped; non-finite sends
        /// 0). What it means is the autopilot's ([`ThrustField`]): collective thrust for PX4
        /// and for ArduPilot with `GUID_OPTIONS` bit 3, a climb rate for ArduPilot otherwise.
        thrust: f64,
    },
    /// Landing-target position ([`CommandProfile::LandingTarget`]).
    LandingTarget {
        /// Marker position [m] in `frame` (relative to the vehicle for BODY_FRD).
        position_m: Vector3<f64>,
        /// Coordinate frame of `position_m`.
        frame: LandingTargetFrame,
        /// Marker id (LANDING_TARGET.target_num).
        target_num: u8,
        /// Whether the position is valid (LANDING_TARGET.position_valid).
        valid: bool,
    },
}

impl Setpoint {
    /// The profile this setpoint belongs to.
    pub fn profile(&self) -> CommandProfile {
        match self {
            Self::Torque { .. } => CommandProfile::Torque,
            Self::Attitude { .. } => CommandProfile::Attitude,
            Self::LandingTarget { .. } => CommandProfile::LandingTarget,
        }
    }
}

/// What SET_ATTITUDE_TARGET's `thrust` field f ∈ [0, 1] means to the autopilot, and the maps
/// between it and the physical quantity (host side: `field_from_*`; vehicle side: the
/// inverses). Each map answers `None` for the other kind of field.
///
/// * **Collective** (PX4 offboard attitude control; ArduCopter with `GUID_OPTIONS` bit 3
///   "SetAttitudeTarget_ThrustAsThrust", value 8): normalized collective thrust, hovering at
///   `hover_thrust` (PX4 `MPC_THR_HOVER`, ArduPilot `MOT_THST_HOVER`; configuration
///   `link.hover_thrust`): f = u / hover_n · hover_thrust with hover_n = m g [N], the DESIGN
///   row "attitude maps thrust u as u / (m g) · hover_thrust".
/// * **ClimbRate** (ArduCopter GUIDED / GUIDED_NOGPS with `GUID_OPTIONS` bit 3 clear, its
///   default; `GCS_MAVLINK_Copter::handle_message_set_attitude_target`): f clamped to [0, 1];
///   f = 0.5 → climb rate 0; f > 0.5 → climb (f − 0.5) · 2 · `WPNAV_SPEED_UP`; f < 0.5 →
///   descend (0.5 − f) · 2 · `WPNAV_SPEED_DN` (defaults 250 and 150 cm/s), flown by the
///   autopilot's own vertical-velocity loop.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub enum ThrustField {
    /// Normalized collective thrust.
    Collective {
        /// The field value that hovers the vehicle, in (0, 1].
        hover_thrust: f64,
        /// The thrust that hovers the vehicle, m g [N].
        hover_n: f64,
    },
    /// Climb rate.
    ClimbRate {
        /// Climb rate at f = 1 (ArduCopter `WPNAV_SPEED_UP` / 100) [m/s].
        speed_up_m_s: f64,
        /// Descent rate at f = 0 (ArduCopter `WPNAV_SPEED_DN` / 100) [m/s], > 0.
        speed_down_m_s: f64,
    },
}

impl ThrustField {
    /// ArduCopter's defaults: `WPNAV_SPEED_UP` 250 cm/s, `WPNAV_SPEED_DN` 150 cm/s.
    pub const ARDUCOPTER_DEFAULT_CLIMB_RATE: Self = Self::ClimbRate {
        speed_up_m_s: 2.5,
        speed_down_m_s: 1.5,
    };

    /// Checks that the hover values or speeds are finite and positive (hover_thrust ≤ 1).
    pub fn validate(&self) -> Result<(), &'static str> {
        let ok = |v: f64| v.is_finite() && v > 0.0;
        match *self {
            Self::Collective {
                hover_thrust,
                hover_n,
            } => {
                if !(ok(hover_thrust) && hover_thrust <= 1.0 && ok(hover_n)) {
                    return Err("thrust field: need 0 < hover_thrust <= 1 and hover_n > 0");
                }
            }
            Self::ClimbRate {
                speed_up_m_s,
                speed_down_m_s,
            } => {
                if !(ok(speed_up_m_s) && ok(speed_down_m_s)) {
                    return Err("thrust field: climb and descent speeds must be > 0");
                }
            }
        }
        Ok(())
    }

    /// Host side, collective: the field for thrust `u_n` [N], u / hover_n · hover_thrust
    /// clamped to [0, 1] (non-finite: 0). `None` for a climb-rate field.
    pub fn field_from_thrust_n(&self, u_n: f64) -> Option<f64> {
        match *self {
            Self::Collective {
                hover_thrust,
                hover_n,
            } => Some(unit(u_n / hover_n * hover_thrust, 0.0)),
            Self::ClimbRate { .. } => None,
        }
    }

    /// Host side, climb rate: the field for climb rate `v_up_m_s` [m/s, up positive = −v_z]:
    /// 0.5 + v / (2 speed_up) when climbing, 0.5 − |v| / (2 speed_down) when descending,
    /// clamped to [0, 1] (non-finite: 0.5, no climb). `None` for a collective field.
    pub fn field_from_climb_rate(&self, v_up_m_s: f64) -> Option<f64> {
        match *self {
            Self::Collective { .. } => None,
            Self::ClimbRate {
                speed_up_m_s,
                speed_down_m_s,
            } => Some(if v_up_m_s >= 0.0 {
                unit(0.5 + v_up_m_s / (2.0 * speed_up_m_s), 0.5)
            } else {
                unit(0.5 + v_up_m_s / (2.0 * speed_down_m_s), 0.5)
            }),
        }
    }

    /// Vehicle side, collective: thrust [N] for field `f` (clamped to [0, 1]; non-finite: 0),
    /// f / hover_thrust · hover_n. `None` for a climb-rate field.
    pub fn thrust_n_from_field(&self, f: f64) -> Option<f64> {
        match *self {
            Self::Collective {
                hover_thrust,
                hover_n,
            } => Some(unit(f, 0.0) / hover_thrust * hover_n),
            Self::ClimbRate { .. } => None,
        }
    }

    /// Vehicle side, climb rate: the climb rate [m/s, up positive] ArduCopter flies for field
    /// `f` (clamped to [0, 1]; non-finite reads 0.5 as ArduPilot's `constrain_float` does).
    /// `None` for a collective field.
    pub fn climb_rate_from_field(&self, f: f64) -> Option<f64> {
        match *self {
            Self::Collective { .. } => None,
            Self::ClimbRate {
                speed_up_m_s,
                speed_down_m_s,
            } => {
                let f = unit(f, 0.5);
                #[allow(clippy::float_cmp)] // Reason: ArduCopter's own test, is_zero(f − 0.5).
                let v = if f == 0.5 {
                    0.0
                } else if f > 0.5 {
                    (f - 0.5) * 2.0 * speed_up_m_s
                } else {
                    -(0.5 - f) * 2.0 * speed_down_m_s
                };
                Some(v)
            }
        }
    }
}

/// `v` clamped to [0, 1], `nan_value` if not finite.
fn unit(v: f64, nan_value: f64) -> f64 {
    if v.is_finite() {
        v.clamp(0.0, 1.0)
    } else {
        nan_value
    }
}

/// Quaternion [w, x, y, z] of the ZYX Euler angles (NED → body FRD, Hamilton).
pub fn quaternion_from_euler(euler: &Vector3<f64>) -> [f64; 4] {
    let (sr, cr) = (0.5 * euler.x).sin_cos();
    let (sp, cp) = (0.5 * euler.y).sin_cos();
    let (sy, cy) = (0.5 * euler.z).sin_cos();
    [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]
}

/// ZYX Euler angles [rad] of a quaternion [w, x, y, z]; pitch clamped to [−π/2, π/2].
pub fn euler_from_quaternion(q: [f64; 4]) -> Vector3<f64> {
    let [w, x, y, z] = q;
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    Vector3::new(roll, pitch, yaw)
}

/// Encodes a setpoint addressed to (`target_system`, `target_component`); `time_s` [s] is the
/// host time the setpoint is valid for (sent as µs / ms since the link's epoch).
/// `normalization` scales torque setpoints; an attitude setpoint's thrust field is sent as
/// given (see [`ThrustField`]).
pub fn encode_setpoint(
    setpoint: &Setpoint,
    normalization: &Normalization,
    target_system: u8,
    target_component: u8,
    time_s: f64,
) -> MavMessage {
    let time_usec = (time_s.max(0.0) * 1e6) as u64;
    match *setpoint {
        Setpoint::Torque { u_n, moments_nm } => {
            let n = normalization.normalize(u_n, &moments_nm);
            let mut controls = [0f32; 8];
            controls[0] = n.moments[0] as f32;
            controls[1] = n.moments[1] as f32;
            controls[2] = n.moments[2] as f32;
            controls[3] = n.throttle as f32;
            MavMessage::SET_ACTUATOR_CONTROL_TARGET(SET_ACTUATOR_CONTROL_TARGET_DATA {
                time_usec,
                controls,
                group_mlx: 0,
                target_system,
                target_component,
            })
        }
        Setpoint::Attitude { euler_rad, thrust } => {
            let thrust = if thrust.is_finite() {
                thrust.clamp(0.0, 1.0)
            } else {
                0.0
            };
            let q = if euler_rad.iter().all(|v| v.is_finite()) {
                quaternion_from_euler(&euler_rad)
            } else {
                [1.0, 0.0, 0.0, 0.0]
            };
            MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
                time_boot_ms: (time_s.max(0.0) * 1e3) as u32,
                q: q.map(|v| v as f32),
                body_roll_rate: 0.0,
                body_pitch_rate: 0.0,
                body_yaw_rate: 0.0,
                thrust: thrust as f32,
                target_system,
                target_component,
                type_mask: AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
                    | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                    | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE,
                thrust_body: [0.0; 3],
            })
        }
        Setpoint::LandingTarget {
            position_m,
            frame,
            target_num,
            valid,
        } => {
            let p = if position_m.iter().all(|v| v.is_finite()) {
                position_m
            } else {
                Vector3::zeros()
            };
            let valid = valid && p == position_m;
            // Angular offsets as seen by a downward camera aligned with the body axes:
            // angle_x about the image x axis (body right), angle_y (body forward).
            let (angle_x, angle_y) = if p.z.abs() > 1e-9 {
                (p.y.atan2(p.z), p.x.atan2(p.z))
            } else {
                (0.0, 0.0)
            };
            MavMessage::LANDING_TARGET(LANDING_TARGET_DATA {
                time_usec,
                angle_x: angle_x as f32,
                angle_y: angle_y as f32,
                distance: p.norm() as f32,
                size_x: 0.0,
                size_y: 0.0,
                target_num,
                frame: match frame {
                    LandingTargetFrame::BodyFrd => MavFrame::MAV_FRAME_BODY_FRD,
                    LandingTargetFrame::LocalNed => MavFrame::MAV_FRAME_LOCAL_NED,
                },
                x: p.x as f32,
                y: p.y as f32,
                z: p.z as f32,
                q: [1.0, 0.0, 0.0, 0.0],
                mavtype: LandingTargetType::LANDING_TARGET_TYPE_VISION_FIDUCIAL,
                position_valid: if valid {
                    MavBool::MAV_BOOL_TRUE
                } else {
                    MavBool::MAV_BOOL_FALSE
                },
            })
        }
    }
}

/// A vehicle command sent as COMMAND_LONG and acknowledged with COMMAND_ACK.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum VehicleCommand {
    /// MAV_CMD_COMPONENT_ARM_DISARM, param1 = 1.
    Arm,
    /// MAV_CMD_COMPONENT_ARM_DISARM, param1 = 0.
    Disarm,
    /// MAV_CMD_COMPONENT_ARM_DISARM, param1 = 0, param2 = 21196 (disarm even in flight).
    ForceDisarm,
    /// MAV_CMD_DO_SET_MODE with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED: param2 = `custom_mode`
    /// (ArduCopter mode number; PX4 main mode), param3 = `custom_sub_mode` (PX4 sub mode).
    SetMode {
        /// Autopilot-specific main mode.
        custom_mode: u32,
        /// Autopilot-specific sub mode (0 if unused).
        custom_sub_mode: u32,
    },
    /// MAV_CMD_NAV_TAKEOFF: climb to `altitude_m` (param7) where the vehicle is (param4 yaw,
    /// param5/6 latitude/longitude NaN: current heading and position).
    ///
    /// The altitude is passed as given; its reference is the autopilot's: PX4 takes an
    /// altitude above mean sea level (AMSL) [m], ArduCopter an altitude above home [m]. NaN
    /// asks for the autopilot's default take-off altitude (PX4 `MIS_TAKEOFF_ALT`).
    Takeoff {
        /// Target altitude [m] (PX4: AMSL; ArduPilot: above home).
        altitude_m: f32,
    },
    /// MAV_CMD_NAV_LAND: land where the vehicle is (param1–3 = 0, param4–7 NaN: current yaw,
    /// position and ground altitude).
    Land,
    /// MAV_CMD_SET_MESSAGE_INTERVAL (511): send message `message_id` (param1) every
    /// `interval_us` (param2) [µs]; −1 disables the stream, 0 restores its default rate.
    SetMessageInterval {
        /// MAVLink message id (e.g. 30 ATTITUDE, 105 HIGHRES_IMU).
        message_id: u32,
        /// Interval [µs]; −1 = off, 0 = the autopilot's default rate.
        interval_us: f32,
    },
}

impl VehicleCommand {
    /// The MAV_CMD this command is sent as (ACKs are matched on it).
    pub fn mav_cmd(&self) -> MavCmd {
        match self {
            Self::Arm | Self::Disarm | Self::ForceDisarm => MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            Self::SetMode { .. } => MavCmd::MAV_CMD_DO_SET_MODE,
            Self::Takeoff { .. } => MavCmd::MAV_CMD_NAV_TAKEOFF,
            Self::Land => MavCmd::MAV_CMD_NAV_LAND,
            Self::SetMessageInterval { .. } => MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        }
    }

    /// The COMMAND_LONG for `target`, transmission number `confirmation` (0 = first).
    pub fn to_command_long(
        &self,
        target_system: u8,
        target_component: u8,
        confirmation: u8,
    ) -> COMMAND_LONG_DATA {
        let nan = f32::NAN;
        let [param1, param2, param3, param4, param5, param6, param7] = match *self {
            Self::Arm => [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            Self::Disarm => [0.0; 7],
            Self::ForceDisarm => [0.0, 21196.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            Self::SetMode {
                custom_mode,
                custom_sub_mode,
            } => [
                1.0,
                custom_mode as f32,
                custom_sub_mode as f32,
                0.0,
                0.0,
                0.0,
                0.0,
            ],
            Self::Takeoff { altitude_m } => [0.0, 0.0, 0.0, nan, nan, nan, altitude_m],
            Self::Land => [0.0, 0.0, 0.0, nan, nan, nan, nan],
            Self::SetMessageInterval {
                message_id,
                interval_us,
            } => [message_id as f32, interval_us, 0.0, 0.0, 0.0, 0.0, 0.0],
        };
        COMMAND_LONG_DATA {
            param1,
            param2,
            param3,
            param4,
            param5,
            param6,
            param7,
            command: self.mav_cmd(),
            target_system,
            target_component,
            confirmation,
        }
    }

    /// Parses a received COMMAND_LONG back into a command (the vehicle side).
    pub fn from_command_long(c: &COMMAND_LONG_DATA) -> Option<Self> {
        match c.command {
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => Some(if c.param1 > 0.5 {
                Self::Arm
            } else if (c.param2 - 21196.0).abs() < 0.5 {
                Self::ForceDisarm
            } else {
                Self::Disarm
            }),
            MavCmd::MAV_CMD_DO_SET_MODE if c.param2 >= 0.0 && c.param3 >= 0.0 => {
                Some(Self::SetMode {
                    custom_mode: c.param2 as u32,
                    custom_sub_mode: c.param3 as u32,
                })
            }
            MavCmd::MAV_CMD_NAV_TAKEOFF => Some(Self::Takeoff {
                altitude_m: c.param7,
            }),
            MavCmd::MAV_CMD_NAV_LAND => Some(Self::Land),
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL
                if c.param1.is_finite() && c.param1 >= 0.0 && !c.param2.is_nan() =>
            {
                Some(Self::SetMessageInterval {
                    message_id: c.param1 as u32,
                    interval_us: c.param2,
                })
            }
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalization_round_trips_and_clamps() {
        let n = Normalization::from_params(&Params::default());
        n.validate().unwrap();
        let m = Vector3::new(0.1, -0.2, 0.05);
        let k = n.normalize(7.848, &m);
        assert!(!k.saturated);
        let (u, back) = n.denormalize(k.throttle, k.moments);
        assert!((u - 7.848).abs() < 1e-12);
        assert!((back - m).norm() < 1e-12);
        let k = n.normalize(1e3, &Vector3::new(1e3, f64::NAN, -1e3));
        assert!(k.saturated);
        assert_eq!((k.throttle, k.moments), (1.0, [1.0, 0.0, -1.0]));
    }

    /// The pinned defaults against numbers worked out by hand for Table 1 (b = 2.88e-7,
    /// d = 8.64e-9, l = 0.27, Ω = 800…3690 rad/s): S = 3690² − 800² = 12 976 100 rad²/s².
    #[test]
    fn normalization_defaults_follow_the_frame() {
        let s: f64 = 12_976_100.0;
        let thrust: f64 = 4.0 * 2.88e-7 * 3690.0 * 3690.0; // 15.685 747 2 N
        let plus_rp = 0.27 * 2.88e-7 * s; // 1.009 021 536 N·m
        let x_rp = 2.0f64.sqrt() * plus_rp; // 1.426 971 941 N·m
        let yaw = 2.0 * 8.64e-9 * s; // 0.224 227 008 N·m
        assert!((thrust - 15.685_747_2).abs() < 1e-9);
        assert!((plus_rp - 1.009_021_536).abs() < 1e-9);
        assert!((x_rp - 1.426_971_941).abs() < 1e-9);
        assert!((yaw - 0.224_227_008).abs() < 1e-12);
        let close = |a: f64, b: f64| (a / b - 1.0).abs() < 1e-12;
        for (frame, rp) in [(Frame::Plus, plus_rp), (Frame::X, x_rp)] {
            let n = Normalization::from_params(&Params {
                frame,
                ..Params::default()
            });
            assert!(close(n.thrust_max_n, thrust), "{frame:?}: {n:?}");
            assert!(close(n.moment_max_nm[0], rp), "{frame:?}: {n:?}");
            assert!(close(n.moment_max_nm[1], rp), "{frame:?}: {n:?}");
            assert!(close(n.moment_max_nm[2], yaw), "{frame:?}: {n:?}");
        }
    }

    /// The moment ranges are what the mixer really produces with rotors at the limits.
    #[test]
    fn normalization_moments_are_reached_by_rotors_at_the_limits() {
        let (lo, hi) = (800.0, 3690.0);
        // Roll and pitch at their largest: the rotors that raise the moment at Ω_max, those
        // that lower it at Ω_min (plus: rotors 2, 4 do not roll, 1, 3 do not pitch).
        for (frame, roll, pitch) in [
            (Frame::Plus, [hi, lo, lo, lo], [lo, lo, lo, hi]),
            (Frame::X, [lo, lo, hi, hi], [hi, lo, lo, hi]),
        ] {
            let p = Params {
                frame,
                ..Params::default()
            };
            let n = Normalization::from_params(&p);
            let mixer = quadd_dynamics::mixer::Mixer::new(&p);
            let (_, m) = mixer.wrench_from_speeds(&roll);
            assert!(
                (m.x / n.moment_max_nm[0] - 1.0).abs() < 1e-12,
                "{frame:?} {m}"
            );
            let (_, m) = mixer.wrench_from_speeds(&pitch);
            assert!(
                (m.y / n.moment_max_nm[1] - 1.0).abs() < 1e-12,
                "{frame:?} {m}"
            );
            let (_, m) = mixer.wrench_from_speeds(&[hi, lo, hi, lo]);
            assert!(
                (m.z / n.moment_max_nm[2] - 1.0).abs() < 1e-12,
                "{frame:?} {m}"
            );
        }
    }

    /// ArduCopter's climb-rate reading with its defaults (250 / 150 cm/s), worked by hand:
    /// 0.75 → (0.25)(2)(2.5) = 1.25 m/s up; 0.25 → (0.25)(2)(1.5) = 0.75 m/s down.
    #[test]
    fn climb_rate_field_is_arducopters() {
        let f = ThrustField::ARDUCOPTER_DEFAULT_CLIMB_RATE;
        f.validate().unwrap();
        let v = |x: f64| f.climb_rate_from_field(x).unwrap();
        assert_eq!(v(0.5).to_bits(), 0f64.to_bits());
        assert!((v(0.75) - 1.25).abs() < 1e-12);
        assert!((v(1.0) - 2.5).abs() < 1e-12);
        assert!((v(0.25) + 0.75).abs() < 1e-12);
        assert!((v(0.0) + 1.5).abs() < 1e-12);
        assert!((v(7.0) - 2.5).abs() < 1e-12 && (v(-1.0) + 1.5).abs() < 1e-12);
        assert_eq!(v(f64::NAN).to_bits(), 0f64.to_bits());
        // Host side inverts it, clamping what the vehicle cannot fly.
        for rate in [-1.5, -0.75, -0.1, 0.0, 0.3, 1.25, 2.5] {
            let x = f.field_from_climb_rate(rate).unwrap();
            assert!((v(x) - rate).abs() < 1e-12, "{rate} -> {x}");
        }
        assert!((f.field_from_climb_rate(1.25).unwrap() - 0.75).abs() < 1e-12);
        assert_eq!(f.field_from_climb_rate(9.0), Some(1.0));
        assert_eq!(f.field_from_climb_rate(-9.0), Some(0.0));
        assert_eq!(f.field_from_climb_rate(f64::NAN), Some(0.5));
        assert_eq!(f.field_from_thrust_n(7.848), None);
        assert_eq!(f.thrust_n_from_field(0.5), None);
    }

    /// DESIGN `link.hover_thrust`: f = u / (m g) · hover_thrust. Table 1: m g = 7.848 N; with
    /// hover thrust 0.4, 1.1 m g = 8.6328 N → 0.44.
    #[test]
    fn collective_field_hovers_at_hover_thrust() {
        let f = ThrustField::Collective {
            hover_thrust: 0.4,
            hover_n: 7.848,
        };
        f.validate().unwrap();
        assert!((f.field_from_thrust_n(7.848).unwrap() - 0.4).abs() < 1e-12);
        assert!((f.field_from_thrust_n(8.6328).unwrap() - 0.44).abs() < 1e-12);
        assert!((f.thrust_n_from_field(0.44).unwrap() - 8.6328).abs() < 1e-12);
        assert_eq!(f.field_from_thrust_n(100.0), Some(1.0));
        assert_eq!(f.field_from_thrust_n(-1.0), Some(0.0));
        assert_eq!(f.field_from_thrust_n(f64::INFINITY), Some(0.0));
        assert!((f.thrust_n_from_field(1.0).unwrap() - 19.62).abs() < 1e-12);
        assert_eq!(f.field_from_climb_rate(0.0), None);
        assert_eq!(f.climb_rate_from_field(0.5), None);
        assert!(
            ThrustField::Collective {
                hover_thrust: 0.0,
                hover_n: 7.848
            }
            .validate()
            .is_err()
        );
        assert!(
            ThrustField::ClimbRate {
                speed_up_m_s: 2.5,
                speed_down_m_s: f64::NAN
            }
            .validate()
            .is_err()
        );
    }

    /// SET_ATTITUDE_TARGET carries the field as sent, clamped; non-finite input sends level and
    /// zero thrust.
    #[test]
    fn attitude_setpoint_sends_the_field_as_given() {
        let n = Normalization::from_params(&Params::default());
        let enc = |euler_rad: Vector3<f64>, thrust: f64| match encode_setpoint(
            &Setpoint::Attitude { euler_rad, thrust },
            &n,
            1,
            1,
            1.0,
        ) {
            MavMessage::SET_ATTITUDE_TARGET(m) => m,
            other => panic!("{other:?}"),
        };
        let e = Vector3::new(0.1, -0.05, 0.3);
        let m = enc(e, 0.625);
        assert_eq!(m.thrust.to_bits(), 0.625f32.to_bits());
        let back = euler_from_quaternion(m.q.map(f64::from));
        assert!((back - e).norm() < 1e-6);
        assert_eq!(enc(e, 1.5).thrust.to_bits(), 1f32.to_bits());
        assert_eq!(enc(e, -0.5).thrust.to_bits(), 0f32.to_bits());
        let m = enc(Vector3::new(f64::NAN, 0.0, 0.0), f64::NAN);
        assert_eq!(m.thrust.to_bits(), 0f32.to_bits());
        assert_eq!(
            m.q.map(f32::to_bits),
            [1f32, 0.0, 0.0, 0.0].map(f32::to_bits)
        );
    }

    #[test]
    fn quaternion_matches_rotation_matrix_convention() {
        let e = Vector3::new(0.3, -0.2, 1.1);
        let q = quaternion_from_euler(&e);
        assert!((euler_from_quaternion(q) - e).norm() < 1e-12);
        // q rotates body vectors into NED like R(ξ) of eq. (6).
        let r = quadd_dynamics::kinematics::rotation_matrix(e.x, e.y, e.z);
        let uq = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            q[0], q[1], q[2], q[3],
        ));
        assert!((uq.to_rotation_matrix().matrix() - r).norm() < 1e-12);
    }

    #[test]
    fn command_long_round_trips() {
        for c in [
            VehicleCommand::Arm,
            VehicleCommand::Disarm,
            VehicleCommand::ForceDisarm,
            VehicleCommand::SetMode {
                custom_mode: 20,
                custom_sub_mode: 0,
            },
            VehicleCommand::SetMode {
                custom_mode: 4,
                custom_sub_mode: 9,
            },
            VehicleCommand::Takeoff { altitude_m: 2.5 },
            VehicleCommand::Takeoff { altitude_m: 488.25 },
            VehicleCommand::Land,
            VehicleCommand::SetMessageInterval {
                message_id: 105,
                interval_us: 20_000.0,
            },
            VehicleCommand::SetMessageInterval {
                message_id: 30,
                interval_us: -1.0,
            },
            VehicleCommand::SetMessageInterval {
                message_id: 0,
                interval_us: 0.0,
            },
        ] {
            let m = c.to_command_long(1, 1, 0);
            assert_eq!(m.command, c.mav_cmd());
            assert_eq!(VehicleCommand::from_command_long(&m), Some(c));
        }
    }

    /// The wire parameters of the new commands, as the MAVLink common.xml defines them.
    #[test]
    fn takeoff_land_and_message_interval_parameters() {
        let c = VehicleCommand::Takeoff { altitude_m: 12.5 }.to_command_long(1, 1, 0);
        assert_eq!(c.command as u32, 22);
        assert_eq!(c.param7.to_bits(), 12.5f32.to_bits());
        assert!(c.param4.is_nan() && c.param5.is_nan() && c.param6.is_nan());
        let c = VehicleCommand::Land.to_command_long(1, 1, 0);
        assert_eq!(c.command as u32, 21);
        assert_eq!((c.param1, c.param2, c.param3), (0.0, 0.0, 0.0));
        assert!(c.param4.is_nan() && c.param7.is_nan());
        let c = VehicleCommand::SetMessageInterval {
            message_id: 32,
            interval_us: 50_000.0,
        }
        .to_command_long(1, 1, 0);
        assert_eq!(c.command as u32, 511);
        assert_eq!((c.param1, c.param2), (32.0, 50_000.0));
        // A NaN take-off altitude (the autopilot's default) survives; a bad interval request
        // is not a command.
        let nan = VehicleCommand::Takeoff {
            altitude_m: f32::NAN,
        }
        .to_command_long(1, 1, 0);
        assert!(matches!(
            VehicleCommand::from_command_long(&nan),
            Some(VehicleCommand::Takeoff { altitude_m }) if altitude_m.is_nan()
        ));
        let bad = COMMAND_LONG_DATA { param1: -3.0, ..c };
        assert_eq!(VehicleCommand::from_command_long(&bad), None);
    }
}
