//! Which autopilot the vehicle runs, and its flight modes as MAVLink carries them: the
//! HEARTBEAT `custom_mode` encoding, the MAV_CMD_DO_SET_MODE that selects a mode, and the
//! mode names a ground station shows. Pure tables, no I/O.
//!
//! | [`FlightMode`] | PX4 (main / sub) | ArduCopter |
//! | --- | --- | --- |
//! | `Offboard` | OFFBOARD (6) | GUIDED_NOGPS (20) |
//! | `Takeoff` | AUTO.TAKEOFF (4 / 2) | GUIDED (4), then MAV_CMD_NAV_TAKEOFF |
//! | `Hold` | AUTO.LOITER (4 / 3) | GUIDED (4) |
//! | `Land` | AUTO.LAND (4 / 6) | LAND (9) |
//! | `PrecisionLand` | AUTO.PRECLAND (4 / 9) | LAND (9) with `PLND_ENABLED` and a LANDING_TARGET stream |
//!
//! PX4 reports its mode in HEARTBEAT as `custom_mode = (main << 16) | (sub << 24)`
//! (`px4_custom_mode` union: bytes 2 and 3 of the little-endian u32); ArduCopter reports its
//! mode number itself.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::command::VehicleCommand;

/// MAV_AUTOPILOT_ARDUPILOTMEGA.
pub const MAV_AUTOPILOT_ARDUPILOTMEGA: u8 = 3;
/// MAV_AUTOPILOT_PX4.
pub const MAV_AUTOPILOT_PX4: u8 = 12;

/// The autopilot firmware on the vehicle (configuration `link.autopilot`, `quadd emulate
/// --autopilot`): what its modes are called and how it takes setpoints.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Autopilot {
    /// PX4 (≥ 1.14): offboard attitude control, AUTO.* modes, precision landing on
    /// LANDING_TARGET in MAV_FRAME_LOCAL_NED.
    Px4,
    /// ArduPilot (ArduCopter): GUIDED / GUIDED_NOGPS, LAND with precision landing on
    /// LANDING_TARGET in MAV_FRAME_BODY_FRD.
    ArduPilot,
    /// Any vehicle that flies the setpoints it is sent and has no modes of its own (the
    /// emulator's original behaviour; its HEARTBEAT claims ArduPilot's autopilot id).
    #[default]
    Generic,
}

impl Autopilot {
    /// All three, in the order of their names in errors and docs.
    pub const ALL: [Self; 3] = [Self::Px4, Self::ArduPilot, Self::Generic];

    /// The configuration string: `"px4"`, `"ardupilot"` or `"generic"`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Px4 => "px4",
            Self::ArduPilot => "ardupilot",
            Self::Generic => "generic",
        }
    }

    /// The autopilot of a HEARTBEAT's MAV_AUTOPILOT: 12 → PX4, 3 → ArduPilot; others `None`.
    pub fn from_mav_autopilot(mav_autopilot: u8) -> Option<Self> {
        match mav_autopilot {
            MAV_AUTOPILOT_PX4 => Some(Self::Px4),
            MAV_AUTOPILOT_ARDUPILOTMEGA => Some(Self::ArduPilot),
            _ => None,
        }
    }
}

impl fmt::Display for Autopilot {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A string that names no [`Autopilot`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown autopilot {0:?}: expected \"px4\", \"ardupilot\" or \"generic\"")]
pub struct UnknownAutopilot(pub String);

impl FromStr for Autopilot {
    type Err = UnknownAutopilot;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|a| a.as_str() == s)
            .ok_or_else(|| UnknownAutopilot(s.to_owned()))
    }
}

/// What the vehicle should be doing, named across autopilots (see the [module table](self)).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FlightMode {
    /// The companion computer flies the vehicle with setpoints: PX4 OFFBOARD (main mode 6),
    /// ArduCopter GUIDED_NOGPS (20, attitude targets without a position estimate).
    Offboard,
    /// Take off and climb to an altitude: PX4 AUTO.TAKEOFF (main 4, sub 2); ArduCopter
    /// GUIDED (4), which takes off when sent MAV_CMD_NAV_TAKEOFF.
    Takeoff,
    /// Hold position: PX4 AUTO.LOITER (4 / 3); ArduCopter GUIDED (4), which holds position
    /// when given no target.
    Hold,
    /// Land where the vehicle is: PX4 AUTO.LAND (4 / 6); ArduCopter LAND (9).
    Land,
    /// Land on a target the companion reports with LANDING_TARGET: PX4 AUTO.PRECLAND (4 / 9);
    /// ArduCopter LAND (9), which lands precisely when `PLND_ENABLED` is set and a companion
    /// LANDING_TARGET stream exists.
    PrecisionLand,
}

impl FlightMode {
    /// All five.
    pub const ALL: [Self; 5] = [
        Self::Offboard,
        Self::Takeoff,
        Self::Hold,
        Self::Land,
        Self::PrecisionLand,
    ];
}

/// PX4 main modes (`PX4_CUSTOM_MAIN_MODE_*`).
pub mod px4 {
    /// MANUAL.
    pub const MAIN_MANUAL: u8 = 1;
    /// ALTCTL.
    pub const MAIN_ALTCTL: u8 = 2;
    /// POSCTL.
    pub const MAIN_POSCTL: u8 = 3;
    /// AUTO (with a sub mode).
    pub const MAIN_AUTO: u8 = 4;
    /// ACRO.
    pub const MAIN_ACRO: u8 = 5;
    /// OFFBOARD.
    pub const MAIN_OFFBOARD: u8 = 6;
    /// STABILIZED.
    pub const MAIN_STABILIZED: u8 = 7;
    /// AUTO.READY.
    pub const SUB_AUTO_READY: u8 = 1;
    /// AUTO.TAKEOFF.
    pub const SUB_AUTO_TAKEOFF: u8 = 2;
    /// AUTO.LOITER.
    pub const SUB_AUTO_LOITER: u8 = 3;
    /// AUTO.MISSION.
    pub const SUB_AUTO_MISSION: u8 = 4;
    /// AUTO.RTL.
    pub const SUB_AUTO_RTL: u8 = 5;
    /// AUTO.LAND.
    pub const SUB_AUTO_LAND: u8 = 6;
    /// AUTO.RTGS.
    pub const SUB_AUTO_RTGS: u8 = 7;
    /// AUTO.FOLLOW_TARGET.
    pub const SUB_AUTO_FOLLOW_TARGET: u8 = 8;
    /// AUTO.PRECLAND.
    pub const SUB_AUTO_PRECLAND: u8 = 9;

    /// HEARTBEAT `custom_mode` of PX4 main mode `main`, sub mode `sub`:
    /// `(main << 16) | (sub << 24)`.
    pub fn custom_mode(main: u8, sub: u8) -> u32 {
        (u32::from(main) << 16) | (u32::from(sub) << 24)
    }

    /// (main, sub) of a PX4 HEARTBEAT `custom_mode`.
    pub fn split(custom_mode: u32) -> (u8, u8) {
        (
            ((custom_mode >> 16) & 0xFF) as u8,
            ((custom_mode >> 24) & 0xFF) as u8,
        )
    }
}

/// ArduCopter mode numbers (`Mode::Number`).
pub mod copter {
    /// STABILIZE.
    pub const STABILIZE: u32 = 0;
    /// GUIDED.
    pub const GUIDED: u32 = 4;
    /// LAND.
    pub const LAND: u32 = 9;
    /// GUIDED_NOGPS.
    pub const GUIDED_NOGPS: u32 = 20;
}

/// PX4 (main, sub) of a flight mode.
fn px4_mode(mode: FlightMode) -> (u8, u8) {
    use px4::{
        MAIN_AUTO, MAIN_OFFBOARD, SUB_AUTO_LAND, SUB_AUTO_LOITER, SUB_AUTO_PRECLAND,
        SUB_AUTO_TAKEOFF,
    };
    match mode {
        FlightMode::Offboard => (MAIN_OFFBOARD, 0),
        FlightMode::Takeoff => (MAIN_AUTO, SUB_AUTO_TAKEOFF),
        FlightMode::Hold => (MAIN_AUTO, SUB_AUTO_LOITER),
        FlightMode::Land => (MAIN_AUTO, SUB_AUTO_LAND),
        FlightMode::PrecisionLand => (MAIN_AUTO, SUB_AUTO_PRECLAND),
    }
}

/// ArduCopter mode number of a flight mode.
fn copter_mode(mode: FlightMode) -> u32 {
    match mode {
        FlightMode::Offboard => copter::GUIDED_NOGPS,
        FlightMode::Takeoff | FlightMode::Hold => copter::GUIDED,
        FlightMode::Land | FlightMode::PrecisionLand => copter::LAND,
    }
}

/// The HEARTBEAT `custom_mode` a vehicle running `autopilot` reports in `mode`; `None` for
/// [`Autopilot::Generic`].
pub fn custom_mode(autopilot: Autopilot, mode: FlightMode) -> Option<u32> {
    match autopilot {
        Autopilot::Px4 => {
            let (main, sub) = px4_mode(mode);
            Some(px4::custom_mode(main, sub))
        }
        Autopilot::ArduPilot => Some(copter_mode(mode)),
        Autopilot::Generic => None,
    }
}

/// The MAV_CMD_DO_SET_MODE ([`VehicleCommand::SetMode`]: param1 =
/// MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 = PX4 main mode or ArduCopter mode number,
/// param3 = PX4 sub mode) that puts `autopilot` in `mode`. `None` for
/// [`Autopilot::Generic`], which has no modes to change.
///
/// ArduCopter's [`FlightMode::Takeoff`] is GUIDED: the climb itself is the
/// [`VehicleCommand::Takeoff`] sent after arming.
pub fn set_mode_command(autopilot: Autopilot, mode: FlightMode) -> Option<VehicleCommand> {
    match autopilot {
        Autopilot::Px4 => {
            let (main, sub) = px4_mode(mode);
            Some(VehicleCommand::SetMode {
                custom_mode: u32::from(main),
                custom_sub_mode: u32::from(sub),
            })
        }
        Autopilot::ArduPilot => Some(VehicleCommand::SetMode {
            custom_mode: copter_mode(mode),
            custom_sub_mode: 0,
        }),
        Autopilot::Generic => None,
    }
}

fn px4_name(main: u8, sub: u8) -> Option<&'static str> {
    Some(match (main, sub) {
        (1, _) => "MANUAL",
        (2, _) => "ALTCTL",
        (3, _) => "POSCTL",
        (4, 1) => "AUTO.READY",
        (4, 2) => "AUTO.TAKEOFF",
        (4, 3) => "AUTO.LOITER",
        (4, 4) => "AUTO.MISSION",
        (4, 5) => "AUTO.RTL",
        (4, 6) => "AUTO.LAND",
        (4, 7) => "AUTO.RTGS",
        (4, 8) => "AUTO.FOLLOW_TARGET",
        (4, 9) => "AUTO.PRECLAND",
        (5, _) => "ACRO",
        (6, _) => "OFFBOARD",
        (7, _) => "STABILIZED",
        _ => return None,
    })
}

fn copter_name(number: u32) -> Option<&'static str> {
    Some(match number {
        0 => "STABILIZE",
        1 => "ACRO",
        2 => "ALT_HOLD",
        3 => "AUTO",
        4 => "GUIDED",
        5 => "LOITER",
        6 => "RTL",
        7 => "CIRCLE",
        9 => "LAND",
        11 => "DRIFT",
        13 => "SPORT",
        15 => "AUTOTUNE",
        16 => "POSHOLD",
        17 => "BRAKE",
        20 => "GUIDED_NOGPS",
        21 => "SMART_RTL",
        _ => return None,
    })
}

/// The name a ground station shows for HEARTBEAT `custom_mode` of `autopilot`: PX4
/// `"OFFBOARD"`, `"AUTO.PRECLAND"`, ... (unknown: `"main M sub S"`); ArduCopter `"GUIDED"`,
/// `"LAND"`, ... (unknown: `"mode N"`). [`Autopilot::Generic`] reads the number as
/// ArduCopter's (its HEARTBEAT claims ArduPilot).
pub fn mode_name(autopilot: Autopilot, custom_mode: u32) -> String {
    match autopilot {
        Autopilot::Px4 => {
            let (main, sub) = px4::split(custom_mode);
            px4_name(main, sub).map_or_else(|| format!("main {main} sub {sub}"), str::to_owned)
        }
        Autopilot::ArduPilot | Autopilot::Generic => {
            copter_name(custom_mode).map_or_else(|| format!("mode {custom_mode}"), str::to_owned)
        }
    }
}

/// Whether HEARTBEAT `custom_mode` of `autopilot` is `mode`. ArduCopter's GUIDED is both
/// [`FlightMode::Takeoff`] and [`FlightMode::Hold`], its LAND both [`FlightMode::Land`] and
/// [`FlightMode::PrecisionLand`]. Always false for [`Autopilot::Generic`].
pub fn in_mode(autopilot: Autopilot, custom_mode: u32, mode: FlightMode) -> bool {
    match autopilot {
        Autopilot::Px4 => {
            let (main, sub) = px4::split(custom_mode);
            let (want_main, want_sub) = px4_mode(mode);
            main == want_main && (want_main != px4::MAIN_AUTO || sub == want_sub)
        }
        Autopilot::ArduPilot => custom_mode == copter_mode(mode),
        Autopilot::Generic => false,
    }
}

#[cfg(test)]
mod tests {
    use serde::de::IntoDeserializer;
    use serde::de::value::{Error, StrDeserializer};

    use super::*;

    #[test]
    fn names_parse_print_and_deserialize_lowercase() {
        for a in Autopilot::ALL {
            assert_eq!(a.as_str().parse::<Autopilot>(), Ok(a));
            assert_eq!(a.to_string(), a.as_str());
        }
        let err = "PX4".parse::<Autopilot>().unwrap_err().to_string();
        for name in ["px4", "ardupilot", "generic"] {
            assert!(err.contains(name), "{err}");
        }
        assert_eq!(Autopilot::default(), Autopilot::Generic);
        // The TOML / JSON strings (serde's own string deserializer: what `toml` hands it).
        let de = |s: &'static str| {
            let d: StrDeserializer<'_, Error> = s.into_deserializer();
            Autopilot::deserialize(d)
        };
        assert_eq!(de("px4").unwrap(), Autopilot::Px4);
        assert_eq!(de("ardupilot").unwrap(), Autopilot::ArduPilot);
        assert_eq!(de("generic").unwrap(), Autopilot::Generic);
        assert!(de("ArduPilot").is_err());
    }

    #[test]
    fn mav_autopilot_ids() {
        assert_eq!(Autopilot::from_mav_autopilot(12), Some(Autopilot::Px4));
        assert_eq!(Autopilot::from_mav_autopilot(3), Some(Autopilot::ArduPilot));
        assert_eq!(Autopilot::from_mav_autopilot(0), None);
        assert_eq!(Autopilot::from_mav_autopilot(8), None);
    }

    /// PX4's encoding against numbers worked out by hand: OFFBOARD = 6 << 16 = 393 216,
    /// AUTO.LOITER = 4 << 16 | 3 << 24 = 50 593 792, AUTO.PRECLAND = 4 << 16 | 9 << 24 =
    /// 151 257 088.
    #[test]
    fn px4_custom_mode_encoding() {
        assert_eq!(px4::custom_mode(6, 0), 393_216);
        assert_eq!(px4::custom_mode(4, 3), 50_593_792);
        assert_eq!(px4::custom_mode(4, 9), 151_257_088);
        assert_eq!(px4::split(151_257_088), (4, 9));
        assert_eq!(mode_name(Autopilot::Px4, 393_216), "OFFBOARD");
        assert_eq!(mode_name(Autopilot::Px4, 50_593_792), "AUTO.LOITER");
        assert_eq!(mode_name(Autopilot::Px4, 151_257_088), "AUTO.PRECLAND");
        assert_eq!(
            mode_name(Autopilot::Px4, px4::custom_mode(4, 6)),
            "AUTO.LAND"
        );
        assert_eq!(
            mode_name(Autopilot::Px4, px4::custom_mode(4, 2)),
            "AUTO.TAKEOFF"
        );
        assert_eq!(
            mode_name(Autopilot::Px4, px4::custom_mode(7, 0)),
            "STABILIZED"
        );
        assert_eq!(mode_name(Autopilot::Px4, px4::custom_mode(3, 0)), "POSCTL");
        assert_eq!(
            mode_name(Autopilot::Px4, px4::custom_mode(4, 42)),
            "main 4 sub 42"
        );
        assert_eq!(
            mode_name(Autopilot::Px4, px4::custom_mode(9, 0)),
            "main 9 sub 0"
        );
        assert_eq!(mode_name(Autopilot::Px4, 0), "main 0 sub 0");
    }

    #[test]
    fn copter_mode_names() {
        let table = [
            (0, "STABILIZE"),
            (1, "ACRO"),
            (2, "ALT_HOLD"),
            (3, "AUTO"),
            (4, "GUIDED"),
            (5, "LOITER"),
            (6, "RTL"),
            (7, "CIRCLE"),
            (9, "LAND"),
            (11, "DRIFT"),
            (13, "SPORT"),
            (15, "AUTOTUNE"),
            (16, "POSHOLD"),
            (17, "BRAKE"),
            (20, "GUIDED_NOGPS"),
            (21, "SMART_RTL"),
        ];
        for (n, name) in table {
            assert_eq!(mode_name(Autopilot::ArduPilot, n), name);
            assert_eq!(mode_name(Autopilot::Generic, n), name);
        }
        assert_eq!(mode_name(Autopilot::ArduPilot, 8), "mode 8");
        assert_eq!(mode_name(Autopilot::ArduPilot, 393_216), "mode 393216");
    }

    #[test]
    fn set_mode_commands_are_do_set_mode_with_main_and_sub() {
        let px4 = |m| set_mode_command(Autopilot::Px4, m);
        assert_eq!(
            px4(FlightMode::Offboard),
            Some(VehicleCommand::SetMode {
                custom_mode: 6,
                custom_sub_mode: 0
            })
        );
        assert_eq!(
            px4(FlightMode::PrecisionLand),
            Some(VehicleCommand::SetMode {
                custom_mode: 4,
                custom_sub_mode: 9
            })
        );
        let ap = |m| set_mode_command(Autopilot::ArduPilot, m);
        for (m, n) in [
            (FlightMode::Offboard, 20),
            (FlightMode::Takeoff, 4),
            (FlightMode::Hold, 4),
            (FlightMode::Land, 9),
            (FlightMode::PrecisionLand, 9),
        ] {
            assert_eq!(
                ap(m),
                Some(VehicleCommand::SetMode {
                    custom_mode: n,
                    custom_sub_mode: 0
                })
            );
        }
        for m in FlightMode::ALL {
            assert_eq!(set_mode_command(Autopilot::Generic, m), None);
        }
        // The command goes out as DO_SET_MODE, param1 = CUSTOM_MODE_ENABLED (1).
        let c = px4(FlightMode::Land).unwrap().to_command_long(1, 1, 0);
        assert_eq!(c.command, crate::dialect::MavCmd::MAV_CMD_DO_SET_MODE);
        assert_eq!((c.param1, c.param2, c.param3), (1.0, 4.0, 6.0));
    }

    #[test]
    fn in_mode_matches_the_reported_mode() {
        for m in FlightMode::ALL {
            for a in [Autopilot::Px4, Autopilot::ArduPilot] {
                let cm = custom_mode(a, m).unwrap();
                assert!(in_mode(a, cm, m), "{a} {m:?}");
            }
            assert!(!in_mode(Autopilot::Generic, 0, m));
        }
        let px = |m| custom_mode(Autopilot::Px4, m).unwrap();
        assert!(!in_mode(
            Autopilot::Px4,
            px(FlightMode::Land),
            FlightMode::PrecisionLand
        ));
        assert!(!in_mode(
            Autopilot::Px4,
            px(FlightMode::Hold),
            FlightMode::Takeoff
        ));
        // OFFBOARD ignores the sub byte; AUTO needs it.
        assert!(in_mode(
            Autopilot::Px4,
            px4::custom_mode(6, 3),
            FlightMode::Offboard
        ));
        assert!(!in_mode(
            Autopilot::Px4,
            px4::custom_mode(4, 0),
            FlightMode::Hold
        ));
        // ArduCopter: GUIDED is take-off and hold, LAND is both landings.
        assert!(in_mode(Autopilot::ArduPilot, 4, FlightMode::Hold));
        assert!(in_mode(Autopilot::ArduPilot, 4, FlightMode::Takeoff));
        assert!(in_mode(Autopilot::ArduPilot, 9, FlightMode::PrecisionLand));
        assert!(!in_mode(Autopilot::ArduPilot, 0, FlightMode::Hold));
    }
}
