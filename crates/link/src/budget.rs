//! Link budget: the bytes per second a configuration puts on the uplink (host → vehicle)
//! against what the serial line carries. A UART in 8N1 moves 10 bits per byte, so `baud / 10`
//! bytes per second.

use mavlink::MessageData;
use serde::{Deserialize, Serialize};

use crate::codec::max_frame_len;
use crate::command::CommandProfile;
use crate::dialect::{
    COMMAND_LONG_DATA, HEARTBEAT_DATA, LANDING_TARGET_DATA, SET_ACTUATOR_CONTROL_TARGET_DATA,
    SET_ATTITUDE_TARGET_DATA, TIMESYNC_DATA,
};

/// Verdict of a budget check.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum BudgetVerdict {
    /// Utilization at or below the warning threshold.
    Ok,
    /// Above the warning threshold but the line can carry it.
    Warn,
    /// More than the line carries: refuse the configuration.
    Refuse,
}

/// One budget computation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LinkBudget {
    /// Worst-case bytes per second the configuration sends [B/s].
    pub required_bytes_per_s: f64,
    /// Bytes per second the line carries, baud / 10 [B/s].
    pub available_bytes_per_s: f64,
    /// required / available.
    pub utilization: f64,
    /// Worst-case frame length of one setpoint [bytes].
    pub setpoint_frame_len: usize,
    /// The verdict for the warning threshold used.
    pub verdict: BudgetVerdict,
}

/// Inputs of the uplink budget.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct UplinkLoad {
    /// Serial line rate [baud].
    pub baud: u32,
    /// Setpoint profile.
    pub profile: CommandProfile,
    /// Setpoint rate [Hz].
    pub command_rate_hz: f64,
    /// Heartbeat rate [Hz].
    pub heartbeat_rate_hz: f64,
    /// TIMESYNC request rate [Hz].
    pub timesync_rate_hz: f64,
    /// COMMAND_LONG rate to reserve for (arm, mode, retries) [Hz]. The occasional parameter
    /// request (PARAM_REQUEST_READ 32 bytes, PARAM_SET 35 bytes) is smaller than a
    /// COMMAND_LONG (45 bytes) and shares this reserve.
    pub command_long_rate_hz: f64,
    /// Whether frames are signed (13 more bytes each).
    pub signed: bool,
}

/// Worst-case frame length of one setpoint of `profile` [bytes].
pub fn setpoint_frame_len(profile: CommandProfile, signed: bool) -> usize {
    match profile {
        CommandProfile::Torque => max_frame_len::<SET_ACTUATOR_CONTROL_TARGET_DATA>(signed),
        CommandProfile::Attitude => max_frame_len::<SET_ATTITUDE_TARGET_DATA>(signed),
        CommandProfile::LandingTarget => max_frame_len::<LANDING_TARGET_DATA>(signed),
    }
}

/// Frame length of message `D`, for [`budget`] callers that add their own streams [bytes].
pub fn frame_len<D: MessageData>(signed: bool) -> usize {
    max_frame_len::<D>(signed)
}

/// Computes the uplink budget; `warn_utilization` (e.g. 0.8) is the fraction above which the
/// verdict is `Warn`.
pub fn uplink(load: &UplinkLoad, warn_utilization: f64) -> LinkBudget {
    let s = load.signed;
    let setpoint = setpoint_frame_len(load.profile, s);
    let required = load.command_rate_hz * setpoint as f64
        + load.heartbeat_rate_hz * max_frame_len::<HEARTBEAT_DATA>(s) as f64
        + load.timesync_rate_hz * max_frame_len::<TIMESYNC_DATA>(s) as f64
        + load.command_long_rate_hz * max_frame_len::<COMMAND_LONG_DATA>(s) as f64;
    budget(required, load.baud, setpoint, warn_utilization)
}

/// The verdict for `required_bytes_per_s` on a `baud` line.
pub fn budget(
    required_bytes_per_s: f64,
    baud: u32,
    setpoint_frame_len: usize,
    warn_utilization: f64,
) -> LinkBudget {
    let available = f64::from(baud) / 10.0;
    let utilization = if available > 0.0 {
        required_bytes_per_s / available
    } else {
        f64::INFINITY
    };
    let verdict = if utilization > 1.0 || !utilization.is_finite() {
        BudgetVerdict::Refuse
    } else if utilization > warn_utilization {
        BudgetVerdict::Warn
    } else {
        BudgetVerdict::Ok
    };
    LinkBudget {
        required_bytes_per_s,
        available_bytes_per_s: available,
        utilization,
        setpoint_frame_len,
        verdict,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn load(baud: u32, rate: f64, signed: bool) -> UplinkLoad {
        UplinkLoad {
            baud,
            profile: CommandProfile::Torque,
            command_rate_hz: rate,
            heartbeat_rate_hz: 1.0,
            timesync_rate_hz: 1.0,
            command_long_rate_hz: 1.0,
            signed,
        }
    }

    #[test]
    fn frame_lengths_are_header_payload_crc() {
        // SET_ACTUATOR_CONTROL_TARGET: 43-byte payload + 10 header + 2 CRC.
        assert_eq!(setpoint_frame_len(CommandProfile::Torque, false), 55);
        assert_eq!(setpoint_frame_len(CommandProfile::Torque, true), 68);
        assert_eq!(frame_len::<HEARTBEAT_DATA>(false), 21);
    }

    /// Parameter requests fit in the COMMAND_LONG reserve, frame for frame.
    #[test]
    fn parameter_frames_are_smaller_than_a_command_long() {
        use crate::dialect::{PARAM_REQUEST_READ_DATA, PARAM_SET_DATA};
        for signed in [false, true] {
            let cmd = frame_len::<COMMAND_LONG_DATA>(signed);
            assert_eq!(cmd, if signed { 58 } else { 45 });
            assert_eq!(frame_len::<PARAM_REQUEST_READ_DATA>(signed) + 13, cmd);
            assert_eq!(frame_len::<PARAM_SET_DATA>(signed) + 10, cmd);
        }
    }

    #[test]
    fn issue_example_45_byte_frame_at_200_hz_exceeds_57600() {
        let b = budget(200.0 * 45.0, 57_600, 45, 0.8);
        assert!((b.required_bytes_per_s * 10.0 - 90_000.0).abs() < 1e-9);
        assert_eq!(b.verdict, BudgetVerdict::Refuse);
    }

    #[test]
    fn torque_200_hz_refused_at_57600_accepted_at_115200() {
        assert_eq!(
            uplink(&load(57_600, 200.0, false), 0.8).verdict,
            BudgetVerdict::Refuse
        );
        let b = uplink(&load(115_200, 200.0, false), 0.8);
        assert_ne!(b.verdict, BudgetVerdict::Refuse, "{b:?}");
        // Signing adds 13 bytes per frame: too much for 115200 at 200 Hz.
        assert_eq!(
            uplink(&load(115_200, 200.0, true), 0.8).verdict,
            BudgetVerdict::Refuse
        );
        assert_eq!(
            uplink(&load(115_200, 100.0, false), 0.8).verdict,
            BudgetVerdict::Ok
        );
    }
}
