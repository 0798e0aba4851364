//! The telemetry a vehicle is asked for under the configuration, and what it costs on the line
//! (checked against the link's budget at load, requested by `quadd --hardware` at start-up).

use quadd_link::CommandProfile;
use quadd_link::autopilot::Autopilot;

use crate::Config;

/// The telemetry streams `--hardware` asks for with MAV_CMD_SET_MESSAGE_INTERVAL: (message
/// name, id, rate [Hz]) — the IMU at `link.imu_rate_hz`, the barometer at `link.baro_rate_hz`.
pub fn requested_rates(config: &Config) -> Vec<(&'static str, u32, f64)> {
    let mut v = vec![
        ("HIGHRES_IMU", 105, config.link.imu_rate_hz),
        ("SCALED_PRESSURE", 29, config.link.baro_rate_hz),
    ];
    if landing_target_needs_local_position(config) {
        v.push(("LOCAL_POSITION_NED", 32, LOCAL_POSITION_RATE_HZ));
    }
    v
}

/// The rate of LOCAL_POSITION_NED the landing-target profile on PX4 asks for [Hz] (its
/// LANDING_TARGET is placed in the vehicle's local frame).
pub const LOCAL_POSITION_RATE_HZ: f64 = 30.0;

fn landing_target_needs_local_position(config: &Config) -> bool {
    config.link.profile == CommandProfile::LandingTarget && config.link.autopilot == Autopilot::Px4
}

/// Bytes per second the requested telemetry needs on the line (MAVLink 2 frames at their
/// longest: HIGHRES_IMU 62-byte payload + 12, SCALED_PRESSURE 16 + 12, plus HEARTBEAT 9 + 12 at
/// 1 Hz and ATTITUDE 28 + 12 at 50 Hz that autopilots stream anyway; LOCAL_POSITION_NED 28 + 12
/// for the landing-target profile on PX4).
pub fn downlink_bytes_per_s(config: &Config) -> f64 {
    let local = if landing_target_needs_local_position(config) {
        40.0 * LOCAL_POSITION_RATE_HZ
    } else {
        0.0
    };
    74.0 * config.link.imu_rate_hz + 28.0 * config.link.baro_rate_hz + 21.0 + 40.0 * 50.0 + local
}
