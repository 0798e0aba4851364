//! The vehicle's autopilot as `--hardware` and `quadd check` see it: which setpoint the
//! configured command profile sends and what its fields mean on that autopilot, the flight mode
//! quadd asks for, and the vehicle's own modes decoded for the log, the status and the summary
//! (docs/hardware.md).
//!
//! | `link.profile` | `link.autopilot` | quadd sends | flight mode quadd requests |
//! | --- | --- | --- | --- |
//! | `torque` | `generic` | SET_ACTUATOR_CONTROL_TARGET (u, M normalized, `link.thrust_max_n`, `link.moment_max_nm`) | none |
//! | `attitude` | `generic` | SET_ATTITUDE_TARGET, thrust = u / (m g) · `link.hover_thrust` | none |
//! | `attitude` | `px4` | SET_ATTITUDE_TARGET, thrust = u / (m g) · `link.hover_thrust`, streamed ≥ 1 s before the mode request and on at the loop rate | OFFBOARD |
//! | `attitude` | `ardupilot` | SET_ATTITUDE_TARGET; thrust = a **climb rate** (0.5 hold, (f − 0.5)·2·WPNAV_SPEED_UP up, (0.5 − f)·2·WPNAV_SPEED_DN down) unless GUID_OPTIONS bit 3 is set (then u / (m g) · hover thrust) — read from the vehicle before arming | GUIDED_NOGPS |
//!
//! The thrust meaning is chosen once before arming from what the vehicle says: quadd never sends
//! a thrust into a climb-rate field or the other way round.

use std::collections::BTreeMap;

use quadd_controller::attitude_target::AttitudeTarget;
use quadd_flight::stack::StackOutput;
use quadd_link::autopilot::{Autopilot, FlightMode};
use quadd_link::command::ThrustField;
use quadd_link::{CommandProfile, Setpoint};

/// ArduCopter's GUID_OPTIONS bit 3 (value 8), "SetAttitudeTarget interprets Thrust As Thrust".
pub const GUID_OPTIONS_THRUST_AS_THRUST: u32 = 8;

/// The ArduPilot parameters the attitude profile reads before arming, with their defaults
/// (used only to describe them; quadd refuses to fly when the vehicle does not answer).
pub const ARDUPILOT_PARAMS: [&str; 3] = ["GUID_OPTIONS", "WPNAV_SPEED_UP", "WPNAV_SPEED_DN"];

/// How quadd commands the vehicle in flight, settled before arming.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Commanding {
    /// The configured profile.
    pub profile: CommandProfile,
    /// The configured autopilot.
    pub autopilot: Autopilot,
    /// The attitude profile's thrust-field meaning (unused by the other profiles).
    pub thrust: ThrustField,
}

impl Commanding {
    /// The flight mode quadd asks for before arming (`None`: the autopilot has no modes to
    /// change, or it arms in the mode it is in): OFFBOARD / GUIDED_NOGPS for the attitude
    /// profile; ArduPilot's GUIDED for the landing-target profile (it takes off from GUIDED;
    /// PX4 takes off from AUTO.LOITER, where it boots).
    pub fn flight_mode(&self) -> Option<FlightMode> {
        match (self.profile, self.autopilot) {
            (CommandProfile::Attitude, Autopilot::Px4 | Autopilot::ArduPilot) => {
                Some(FlightMode::Offboard)
            }
            (CommandProfile::LandingTarget, Autopilot::ArduPilot) => Some(FlightMode::Takeoff),
            _ => None,
        }
    }

    /// The mode quadd flies in and watches: leaving it in flight means the autopilot (its
    /// failsafe, the pilot) took the vehicle (the attitude profile; the landing-target profile
    /// changes modes by design).
    pub fn watched_mode(&self) -> Option<FlightMode> {
        match self.profile {
            CommandProfile::Attitude => self.flight_mode(),
            _ => None,
        }
    }

    /// Whether a land request hands the vehicle to the autopilot's own LAND (an autopilot with
    /// modes, in a profile where it flies the inner loop or everything).
    pub fn hands_over(&self) -> bool {
        self.profile != CommandProfile::Torque && self.autopilot != Autopilot::Generic
    }

    /// The LANDING_TARGET frame the autopilot reads: PX4 MAV_FRAME_LOCAL_NED (the target in its
    /// local frame), ArduPilot MAV_FRAME_BODY_FRD (relative to the vehicle).
    pub fn landing_target_frame(&self) -> quadd_link::LandingTargetFrame {
        match self.autopilot {
            Autopilot::Px4 => quadd_link::LandingTargetFrame::LocalNed,
            _ => quadd_link::LandingTargetFrame::BodyFrd,
        }
    }

    /// Whether the setpoint stream must run before the mode request (PX4 refuses OFFBOARD
    /// without one) and through the arming.
    pub fn streams_before_arming(&self) -> bool {
        self.profile == CommandProfile::Attitude
    }

    /// The setpoint that keeps the motors at idle, level, in this profile.
    pub fn idle(&self) -> Setpoint {
        match self.profile {
            CommandProfile::Attitude => Setpoint::Attitude {
                euler_rad: nalgebra::Vector3::zeros(),
                // 0 is zero thrust in the collective meaning and the fastest descent in the
                // climb-rate one: on the ground, either keeps the vehicle there.
                thrust: 0.0,
            },
            _ => Setpoint::Torque {
                u_n: 0.0,
                moments_nm: nalgebra::Vector3::zeros(),
            },
        }
    }

    /// The profile's TOML name.
    pub fn profile_name(&self) -> &'static str {
        match self.profile {
            CommandProfile::Torque => "torque",
            CommandProfile::Attitude => "attitude",
            CommandProfile::LandingTarget => "landing-target",
        }
    }

    /// What flies the vehicle once quadd stops commanding it (link lost), for the summary.
    pub fn link_loss_failsafe(&self) -> &'static str {
        match (self.profile, self.autopilot) {
            (CommandProfile::Attitude, Autopilot::Px4) => {
                "PX4: offboard setpoints lost for COM_OF_LOSS_T, then its COM_OBL_RC_ACT failsafe"
            }
            (CommandProfile::Attitude, Autopilot::ArduPilot) => {
                "ArduPilot: GUIDED_NOGPS without setpoints for GUID_TIMEOUT levels the vehicle at \
                 zero climb rate; its GCS/companion failsafes (FS_GCS_ENABLE) act on top"
            }
            (_, Autopilot::Px4 | Autopilot::ArduPilot) => "the autopilot's own failsafe",
            _ => "the vehicle's command timeout (motors to idle when the setpoints stop)",
        }
    }

    /// The setpoint of one tick from the stack's output: the realizable wrench (torque), or the
    /// attitude target with the thrust field in the meaning the autopilot has; idle while the
    /// mission is not airborne.
    pub fn setpoint(&self, out: &StackOutput, target: Option<&AttitudeTarget>) -> Setpoint {
        let m = &out.mission;
        if !(m.armed && m.phase.airborne()) {
            return self.idle();
        }
        match (self.profile, target) {
            (CommandProfile::Attitude, Some(a)) => Setpoint::Attitude {
                euler_rad: a.euler_rad,
                // Exactly one of the two answers: the field's own meaning.
                thrust: self
                    .thrust
                    .field_from_thrust_n(a.thrust_n)
                    .or_else(|| self.thrust.field_from_climb_rate(a.climb_rate_m_s))
                    .unwrap_or(0.0),
            },
            (CommandProfile::Attitude, None) => self.idle(),
            _ => {
                let a = &out.command.allocation;
                Setpoint::Torque {
                    u_n: a.u,
                    moments_nm: a.moments,
                }
            }
        }
    }
}

/// The name of the mode `mode` is on `autopilot` (`OFFBOARD`, `GUIDED_NOGPS`, …).
pub fn mode_label(autopilot: Autopilot, mode: FlightMode) -> String {
    quadd_link::autopilot::custom_mode(autopilot, mode).map_or_else(
        || format!("{mode:?}"),
        |cm| quadd_link::autopilot::mode_name(autopilot, cm),
    )
}

/// The attitude profile's thrust meaning on `autopilot`: collective thrust with `hover_thrust`
/// at the hover thrust `hover_n` [N], except ArduPilot without GUID_OPTIONS bit 3, whose field
/// is a climb rate scaled by WPNAV_SPEED_UP / WPNAV_SPEED_DN (cm/s in `params`).
pub fn thrust_field(
    autopilot: Autopilot,
    hover_thrust: f64,
    hover_n: f64,
    params: &BTreeMap<String, f32>,
) -> Result<ThrustField, String> {
    let collective = ThrustField::Collective {
        hover_thrust,
        hover_n,
    };
    if autopilot != Autopilot::ArduPilot {
        return Ok(collective);
    }
    let get = |name: &str| {
        params
            .get(name)
            .copied()
            .ok_or_else(|| format!("the vehicle did not answer for the parameter {name}"))
    };
    let options = get("GUID_OPTIONS")?;
    if !(options.is_finite() && options >= 0.0) {
        return Err(format!("GUID_OPTIONS = {options}: not a bit mask"));
    }
    if (options as u32) & GUID_OPTIONS_THRUST_AS_THRUST != 0 {
        return Ok(collective);
    }
    let (up, down) = (get("WPNAV_SPEED_UP")?, get("WPNAV_SPEED_DN")?);
    if !(up > 0.0 && down.abs() > 0.0) {
        return Err(format!(
            "WPNAV_SPEED_UP = {up}, WPNAV_SPEED_DN = {down} cm/s: the climb-rate meaning of the \
             thrust field needs both > 0"
        ));
    }
    Ok(ThrustField::ClimbRate {
        speed_up_m_s: f64::from(up) * 0.01,
        speed_down_m_s: f64::from(down.abs()) * 0.01,
    })
}

/// A human description of a thrust meaning, for the start-up line and the summary.
pub fn describe(t: &ThrustField) -> String {
    match *t {
        ThrustField::Collective { hover_thrust, .. } => {
            format!("collective thrust (hover at {hover_thrust:.3})")
        }
        ThrustField::ClimbRate {
            speed_up_m_s,
            speed_down_m_s,
        } => format!(
            "climb rate (0.5 holds; 1 climbs {speed_up_m_s:.2} m/s, 0 descends {speed_down_m_s:.2} \
             m/s)"
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params(v: &[(&str, f32)]) -> BTreeMap<String, f32> {
        v.iter().map(|(k, x)| ((*k).to_string(), *x)).collect()
    }

    #[test]
    fn ardupilot_without_bit_3_gets_a_climb_rate_and_with_it_a_thrust() {
        let p = params(&[
            ("GUID_OPTIONS", 0.0),
            ("WPNAV_SPEED_UP", 250.0),
            ("WPNAV_SPEED_DN", 150.0),
        ]);
        let t = thrust_field(Autopilot::ArduPilot, 0.4, 7.848, &p).unwrap();
        assert_eq!(
            t,
            ThrustField::ClimbRate {
                speed_up_m_s: 2.5,
                speed_down_m_s: 1.5
            }
        );
        // 1.25 m/s up is three quarters of the field; 0 holds.
        let f = |v: f64| t.field_from_climb_rate(v).unwrap();
        assert!((f(1.25) - 0.75).abs() < 1e-12);
        assert!((f(0.0) - 0.5).abs() < 1e-12);
        assert!((f(-0.75) - 0.25).abs() < 1e-12);
        // Never a thrust into a climb-rate field.
        assert_eq!(t.field_from_thrust_n(7.848), None);
        let p = params(&[("GUID_OPTIONS", 8.0 + 1.0)]);
        let t = thrust_field(Autopilot::ArduPilot, 0.4, 7.848, &p).unwrap();
        assert!((t.field_from_thrust_n(7.848).unwrap() - 0.4).abs() < 1e-12);
        // No answer: refuse, naming the parameter.
        let e = thrust_field(Autopilot::ArduPilot, 0.4, 7.848, &params(&[])).unwrap_err();
        assert!(e.contains("GUID_OPTIONS"), "{e}");
        // PX4 and generic: always a thrust, no parameters needed.
        let t = thrust_field(Autopilot::Px4, 0.5, 7.848, &params(&[])).unwrap();
        assert!((t.field_from_thrust_n(7.848 * 1.2).unwrap() - 0.6).abs() < 1e-12);
    }
}
