//! Typed, timestamped telemetry samples in SI units, decoded from MAVLink messages.
//!
//! Scalings applied (MAVLink common.xml units → SI):
//!
//! | message | field | MAVLink unit | SI |
//! | --- | --- | --- | --- |
//! | ATTITUDE | roll, pitch, yaw / rates | rad, rad/s | rad, rad/s (ZYX Euler, NED→FRD) |
//! | HIGHRES_IMU | acc / gyro / mag | m/s², rad/s, gauss | m/s², rad/s, gauss |
//! | HIGHRES_IMU | abs_pressure, temperature | hPa, °C | Pa (×100), °C (each only when its `fields_updated` bit is set) |
//! | SCALED_IMU(2,3) | acc / gyro / mag / temp | mG, mrad/s, mgauss, c°C | ×g₀/1000 m/s², ×1e-3 rad/s, ×1e-3 gauss, ×0.01 °C |
//! | RAW_IMU | acc / gyro / mag | sensor counts | × [`RawImuScale`] (default: ArduPilot's mG, mrad/s, mgauss) |
//! | SCALED_PRESSURE | press_abs, press_diff, temperature | hPa, hPa, c°C | Pa (×100), Pa (×100), °C (×0.01) |
//! | ALTITUDE | all | m (up positive) | m (up positive) |
//! | LOCAL_POSITION_NED | x y z, vx vy vz | m, m/s (NED) | m, m/s (NED) |
//! | SYS_STATUS | voltage, current, remaining, load, drop rate | mV, cA, %, d%, c% | V, A, fraction, fraction, fraction |
//! | PARAM_VALUE | param_id, param_value | 16 chars, float | `String` (to the first NUL), `f32` as sent |
//!
//! Accelerations are specific force in the body frame FRD (≈ [0, 0, −g] at rest, level), as
//! the IMU measures them. g₀ = 9.80665 m/s² (the standard gravity MAVLink's "mG" refers to).
//! Vehicle timestamps are seconds since the vehicle booted (`time_boot_ms`, or `time_usec`
//! which may instead be Unix time — MAVLink lets the sender choose; the value is passed through).

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::MavMessage;
use crate::dialect::{HighresImuUpdatedFlags, MavModeFlag};

/// Standard gravity g₀ [m/s²], the unit behind MAVLink's "mG".
pub const STANDARD_GRAVITY: f64 = 9.806_65;

/// When a sample was measured and received.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Stamp {
    /// Host receive time [s since the link's epoch] (monotonic clock).
    pub host_rx_s: f64,
    /// The vehicle's timestamp for the sample [s] (since vehicle boot); `None` if the message
    /// carries none.
    pub vehicle_s: Option<f64>,
    /// The vehicle timestamp mapped into host time [s since the link's epoch] with the TIMESYNC
    /// clock offset, once one has been estimated.
    pub host_valid_s: Option<f64>,
}

/// The vehicle's HEARTBEAT.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Heartbeat {
    /// Receive time.
    pub stamp: Stamp,
    /// MAV_MODE_FLAG_SAFETY_ARMED is set.
    pub armed: bool,
    /// The raw `base_mode` bitmap (MAV_MODE_FLAG).
    pub base_mode: u8,
    /// Autopilot-specific mode (ArduCopter: 0 STABILIZE, 4 GUIDED, 20 GUIDED_NOGPS, ...).
    pub custom_mode: u32,
    /// MAV_STATE (3 standby, 4 active, ...).
    pub system_status: u8,
    /// MAV_TYPE (2 quadrotor, ...).
    pub mav_type: u8,
    /// MAV_AUTOPILOT (3 ArduPilot, 12 PX4, ...).
    pub autopilot: u8,
}

/// ATTITUDE: Euler angles and body rates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Attitude {
    /// Timestamps.
    pub stamp: Stamp,
    /// ξ = [φ, θ, ψ] [rad], ZYX sequence, NED → body FRD (paper eq. 6).
    pub euler_rad: Vector3<f64>,
    /// ω = [p, q, r] [rad/s], body FRD.
    pub body_rate_rad_s: Vector3<f64>,
}

/// Which MAVLink message an [`ImuSample`] came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ImuSource {
    /// HIGHRES_IMU (SI floats) with its instance id.
    Highres(u8),
    /// SCALED_IMU (instance 0), SCALED_IMU2 (1) or SCALED_IMU3 (2).
    Scaled(u8),
    /// RAW_IMU with its instance id, scaled by [`RawImuScale`].
    Raw(u8),
}

/// One IMU sample in the body frame FRD.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    /// Timestamps.
    pub stamp: Stamp,
    /// Source message.
    pub source: ImuSource,
    /// Angular rate [rad/s], body FRD.
    pub gyro_rad_s: Vector3<f64>,
    /// Specific force [m/s²], body FRD.
    pub accel_m_s2: Vector3<f64>,
    /// Magnetic field [gauss], body FRD.
    pub mag_gauss: Vector3<f64>,
    /// Sensor temperature [°C], when reported.
    pub temperature_c: Option<f64>,
    /// Absolute pressure [Pa] (HIGHRES_IMU only).
    pub pressure_pa: Option<f64>,
    /// Pressure altitude [m] (HIGHRES_IMU only).
    pub pressure_altitude_m: Option<f64>,
}

/// SCALED_PRESSURE (instance 0), SCALED_PRESSURE2 (1) or SCALED_PRESSURE3 (2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PressureSample {
    /// Timestamps.
    pub stamp: Stamp,
    /// Sensor instance.
    pub instance: u8,
    /// Absolute pressure [Pa].
    pub pressure_pa: f64,
    /// Differential pressure [Pa].
    pub diff_pressure_pa: f64,
    /// Temperature [°C].
    pub temperature_c: f64,
}

/// ALTITUDE: the vehicle's altitude estimates [m], up positive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AltitudeSample {
    /// Timestamps.
    pub stamp: Stamp,
    /// Monotonic (barometric since boot) altitude [m].
    pub monotonic_m: f64,
    /// Altitude above mean sea level [m].
    pub amsl_m: f64,
    /// Local altitude h = −z [m].
    pub local_m: f64,
    /// Altitude above home [m].
    pub relative_m: f64,
    /// Altitude above terrain [m], `None` when the vehicle reports it unknown (< −1000).
    pub terrain_m: Option<f64>,
    /// Clearance below the vehicle [m], `None` when not measured (negative).
    pub bottom_clearance_m: Option<f64>,
}

/// LOCAL_POSITION_NED: position and velocity in the local NED frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalPosition {
    /// Timestamps.
    pub stamp: Stamp,
    /// [x, y, z] [m], NED.
    pub position_ned_m: Vector3<f64>,
    /// [vx, vy, vz] [m/s], NED.
    pub velocity_ned_m_s: Vector3<f64>,
}

/// SYS_STATUS: battery and load.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SysStatus {
    /// Receive time (SYS_STATUS carries no vehicle timestamp).
    pub stamp: Stamp,
    /// Battery voltage [V], `None` if not sent (UINT16_MAX).
    pub battery_voltage_v: Option<f64>,
    /// Battery current [A], `None` if not sent (−1).
    pub battery_current_a: Option<f64>,
    /// Remaining battery [fraction 0..1], `None` if not sent (−1).
    pub battery_remaining: Option<f64>,
    /// Main-loop load [fraction, 1 = 100 %].
    pub load: f64,
    /// Communication drop rate on the vehicle [fraction].
    pub drop_rate_comm: f64,
    /// Communication errors counted by the vehicle.
    pub errors_comm: u16,
}

/// PARAM_VALUE: one of the vehicle's parameters, the answer to a PARAM_REQUEST_READ or
/// PARAM_SET ([`crate::Link::request_param`], [`crate::Link::set_param`]).
#[derive(Debug, Clone, PartialEq)]
pub struct ParamValue {
    /// Receive time (PARAM_VALUE carries no vehicle timestamp).
    pub stamp: Stamp,
    /// The parameter id: the 16-byte `param_id` up to its first NUL (lossy UTF-8).
    pub name: String,
    /// The value as sent. ArduPilot sends integer parameters as their float value; PX4 puts an
    /// integer's bytes in the float (decode with `value.to_bits()` when `param_type` is an
    /// integer type).
    pub value: f32,
    /// MAV_PARAM_TYPE (6 INT32, 9 REAL32, ...).
    pub param_type: u8,
    /// Index of the parameter on the vehicle.
    pub index: u16,
    /// Number of parameters on the vehicle.
    pub count: u16,
}

/// A decoded telemetry sample.
#[derive(Debug, Clone, PartialEq)]
pub enum Telemetry {
    /// HEARTBEAT.
    Heartbeat(Heartbeat),
    /// ATTITUDE.
    Attitude(Attitude),
    /// HIGHRES_IMU, SCALED_IMU(2,3) or RAW_IMU.
    Imu(ImuSample),
    /// SCALED_PRESSURE(2,3).
    Pressure(PressureSample),
    /// ALTITUDE.
    Altitude(AltitudeSample),
    /// LOCAL_POSITION_NED.
    LocalPosition(LocalPosition),
    /// SYS_STATUS.
    SysStatus(SysStatus),
    /// PARAM_VALUE.
    Param(ParamValue),
}

impl Telemetry {
    /// The sample's timestamps.
    pub fn stamp(&self) -> &Stamp {
        match self {
            Self::Heartbeat(s) => &s.stamp,
            Self::Attitude(s) => &s.stamp,
            Self::Imu(s) => &s.stamp,
            Self::Pressure(s) => &s.stamp,
            Self::Altitude(s) => &s.stamp,
            Self::LocalPosition(s) => &s.stamp,
            Self::SysStatus(s) => &s.stamp,
            Self::Param(s) => &s.stamp,
        }
    }

    fn stamp_mut(&mut self) -> &mut Stamp {
        match self {
            Self::Heartbeat(s) => &mut s.stamp,
            Self::Attitude(s) => &mut s.stamp,
            Self::Imu(s) => &mut s.stamp,
            Self::Pressure(s) => &mut s.stamp,
            Self::Altitude(s) => &mut s.stamp,
            Self::LocalPosition(s) => &mut s.stamp,
            Self::SysStatus(s) => &mut s.stamp,
            Self::Param(s) => &mut s.stamp,
        }
    }

    /// Fills [`Stamp::host_valid_s`] from a vehicle-minus-host clock offset [s].
    pub fn apply_clock_offset(&mut self, offset_s: f64) {
        let st = self.stamp_mut();
        st.host_valid_s = st.vehicle_s.map(|v| v - offset_s);
    }
}

/// Scale factors for RAW_IMU, whose units are sensor-specific.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawImuScale {
    /// Accelerometer [m/s² per count]. Default g₀/1000 (ArduPilot sends mG).
    pub accel_m_s2_per_count: f64,
    /// Gyro [rad/s per count]. Default 1e-3 (ArduPilot sends mrad/s).
    pub gyro_rad_s_per_count: f64,
    /// Magnetometer [gauss per count]. Default 1e-3 (ArduPilot sends mgauss).
    pub mag_gauss_per_count: f64,
}

impl Default for RawImuScale {
    fn default() -> Self {
        Self {
            accel_m_s2_per_count: STANDARD_GRAVITY * 1e-3,
            gyro_rad_s_per_count: 1e-3,
            mag_gauss_per_count: 1e-3,
        }
    }
}

fn v3f(x: f32, y: f32, z: f32) -> Vector3<f64> {
    Vector3::new(f64::from(x), f64::from(y), f64::from(z))
}

fn v3i(x: i16, y: i16, z: i16, scale: f64) -> Vector3<f64> {
    Vector3::new(f64::from(x), f64::from(y), f64::from(z)) * scale
}

fn stamp(host_rx_s: f64, vehicle_s: Option<f64>) -> Stamp {
    Stamp {
        host_rx_s,
        vehicle_s,
        host_valid_s: None,
    }
}

fn ms(t: u32) -> f64 {
    f64::from(t) * 1e-3
}

fn us(t: u64) -> f64 {
    t as f64 * 1e-6
}

fn centi_c(t: i16) -> f64 {
    f64::from(t) * 0.01
}

fn scaled_imu(
    host_rx_s: f64,
    instance: u8,
    t: u32,
    acc: [i16; 3],
    gyro: [i16; 3],
    mag: [i16; 3],
    temp: i16,
) -> Telemetry {
    Telemetry::Imu(ImuSample {
        stamp: stamp(host_rx_s, Some(ms(t))),
        source: ImuSource::Scaled(instance),
        gyro_rad_s: v3i(gyro[0], gyro[1], gyro[2], 1e-3),
        accel_m_s2: v3i(acc[0], acc[1], acc[2], STANDARD_GRAVITY * 1e-3),
        mag_gauss: v3i(mag[0], mag[1], mag[2], 1e-3),
        temperature_c: (temp != 0).then(|| centi_c(temp)),
        pressure_pa: None,
        pressure_altitude_m: None,
    })
}

fn pressure(host_rx_s: f64, instance: u8, t: u32, abs: f32, diff: f32, temp: i16) -> Telemetry {
    Telemetry::Pressure(PressureSample {
        stamp: stamp(host_rx_s, Some(ms(t))),
        instance,
        pressure_pa: f64::from(abs) * 100.0,
        diff_pressure_pa: f64::from(diff) * 100.0,
        temperature_c: centi_c(temp),
    })
}

/// HIGHRES_IMU's accelerometer and gyro bits (x, y, z of each): a sample without all six is
/// not an IMU sample.
pub const HIGHRES_IMU_ACCEL_GYRO: HighresImuUpdatedFlags =
    HighresImuUpdatedFlags::from_bits_truncate(0x3F);

/// Decodes a telemetry message received at host time `host_rx_s` [s]; `None` for messages
/// that are not telemetry (commands, acks, TIMESYNC, ...).
///
/// HIGHRES_IMU is read through its `fields_updated` bits (HIGHRES_IMU_UPDATED_FLAGS): a
/// message without all six accelerometer and gyro bits gives `None` (it is not an IMU
/// sample — e.g. a barometer-only update); `pressure_pa` is `None` unless ABS_PRESSURE (512)
/// is set, `pressure_altitude_m` unless PRESSURE_ALT (2048), `temperature_c` unless
/// TEMPERATURE (4096).
pub fn decode(message: &MavMessage, host_rx_s: f64, raw_scale: &RawImuScale) -> Option<Telemetry> {
    Some(match message {
        MavMessage::HEARTBEAT(m) => Telemetry::Heartbeat(Heartbeat {
            stamp: stamp(host_rx_s, None),
            armed: m
                .base_mode
                .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED),
            base_mode: m.base_mode.bits(),
            custom_mode: m.custom_mode,
            system_status: m.system_status as u8,
            mav_type: m.mavtype as u8,
            autopilot: m.autopilot as u8,
        }),
        MavMessage::ATTITUDE(m) => Telemetry::Attitude(Attitude {
            stamp: stamp(host_rx_s, Some(ms(m.time_boot_ms))),
            euler_rad: v3f(m.roll, m.pitch, m.yaw),
            body_rate_rad_s: v3f(m.rollspeed, m.pitchspeed, m.yawspeed),
        }),
        MavMessage::HIGHRES_IMU(m) => {
            let has = |f: HighresImuUpdatedFlags| m.fields_updated.contains(f);
            if !has(HIGHRES_IMU_ACCEL_GYRO) {
                return None;
            }
            Telemetry::Imu(ImuSample {
                stamp: stamp(host_rx_s, Some(us(m.time_usec))),
                source: ImuSource::Highres(m.id),
                gyro_rad_s: v3f(m.xgyro, m.ygyro, m.zgyro),
                accel_m_s2: v3f(m.xacc, m.yacc, m.zacc),
                mag_gauss: v3f(m.xmag, m.ymag, m.zmag),
                temperature_c: has(HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_TEMPERATURE)
                    .then(|| f64::from(m.temperature)),
                pressure_pa: has(HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_ABS_PRESSURE)
                    .then(|| f64::from(m.abs_pressure) * 100.0),
                pressure_altitude_m: has(HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_PRESSURE_ALT)
                    .then(|| f64::from(m.pressure_alt)),
            })
        }
        MavMessage::SCALED_IMU(m) => scaled_imu(
            host_rx_s,
            0,
            m.time_boot_ms,
            [m.xacc, m.yacc, m.zacc],
            [m.xgyro, m.ygyro, m.zgyro],
            [m.xmag, m.ymag, m.zmag],
            m.temperature,
        ),
        MavMessage::SCALED_IMU2(m) => scaled_imu(
            host_rx_s,
            1,
            m.time_boot_ms,
            [m.xacc, m.yacc, m.zacc],
            [m.xgyro, m.ygyro, m.zgyro],
            [m.xmag, m.ymag, m.zmag],
            m.temperature,
        ),
        MavMessage::SCALED_IMU3(m) => scaled_imu(
            host_rx_s,
            2,
            m.time_boot_ms,
            [m.xacc, m.yacc, m.zacc],
            [m.xgyro, m.ygyro, m.zgyro],
            [m.xmag, m.ymag, m.zmag],
            m.temperature,
        ),
        MavMessage::RAW_IMU(m) => Telemetry::Imu(ImuSample {
            stamp: stamp(host_rx_s, Some(us(m.time_usec))),
            source: ImuSource::Raw(m.id),
            gyro_rad_s: v3i(m.xgyro, m.ygyro, m.zgyro, raw_scale.gyro_rad_s_per_count),
            accel_m_s2: v3i(m.xacc, m.yacc, m.zacc, raw_scale.accel_m_s2_per_count),
            mag_gauss: v3i(m.xmag, m.ymag, m.zmag, raw_scale.mag_gauss_per_count),
            temperature_c: (m.temperature != 0).then(|| centi_c(m.temperature)),
            pressure_pa: None,
            pressure_altitude_m: None,
        }),
        MavMessage::SCALED_PRESSURE(m) => pressure(
            host_rx_s,
            0,
            m.time_boot_ms,
            m.press_abs,
            m.press_diff,
            m.temperature,
        ),
        MavMessage::SCALED_PRESSURE2(m) => pressure(
            host_rx_s,
            1,
            m.time_boot_ms,
            m.press_abs,
            m.press_diff,
            m.temperature,
        ),
        MavMessage::SCALED_PRESSURE3(m) => pressure(
            host_rx_s,
            2,
            m.time_boot_ms,
            m.press_abs,
            m.press_diff,
            m.temperature,
        ),
        MavMessage::ALTITUDE(m) => Telemetry::Altitude(AltitudeSample {
            stamp: stamp(host_rx_s, Some(us(m.time_usec))),
            monotonic_m: f64::from(m.altitude_monotonic),
            amsl_m: f64::from(m.altitude_amsl),
            local_m: f64::from(m.altitude_local),
            relative_m: f64::from(m.altitude_relative),
            terrain_m: (m.altitude_terrain >= -1000.0).then(|| f64::from(m.altitude_terrain)),
            bottom_clearance_m: (m.bottom_clearance >= 0.0).then(|| f64::from(m.bottom_clearance)),
        }),
        MavMessage::LOCAL_POSITION_NED(m) => Telemetry::LocalPosition(LocalPosition {
            stamp: stamp(host_rx_s, Some(ms(m.time_boot_ms))),
            position_ned_m: v3f(m.x, m.y, m.z),
            velocity_ned_m_s: v3f(m.vx, m.vy, m.vz),
        }),
        MavMessage::SYS_STATUS(m) => Telemetry::SysStatus(SysStatus {
            stamp: stamp(host_rx_s, None),
            battery_voltage_v: (m.voltage_battery != u16::MAX)
                .then(|| f64::from(m.voltage_battery) * 1e-3),
            battery_current_a: (m.current_battery != -1)
                .then(|| f64::from(m.current_battery) * 1e-2),
            battery_remaining: (m.battery_remaining >= 0)
                .then(|| f64::from(m.battery_remaining) * 1e-2),
            load: f64::from(m.load) * 1e-3,
            drop_rate_comm: f64::from(m.drop_rate_comm) * 1e-4,
            errors_comm: m.errors_comm,
        }),
        MavMessage::PARAM_VALUE(m) => Telemetry::Param(ParamValue {
            stamp: stamp(host_rx_s, None),
            name: param_name(&m.param_id),
            value: m.param_value,
            param_type: m.param_type as u8,
            index: m.param_index,
            count: m.param_count,
        }),
        _ => return None,
    })
}

/// A 16-byte MAVLink `param_id` up to its first NUL, as text (invalid UTF-8 replaced).
pub fn param_name(id: &[u8; 16]) -> String {
    let end = id.iter().position(|&b| b == 0).unwrap_or(id.len());
    String::from_utf8_lossy(&id[..end]).into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dialect::HIGHRES_IMU_DATA;

    fn highres(bits: u16) -> MavMessage {
        MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
            time_usec: 2_000_000,
            zacc: -9.81,
            xgyro: 0.5,
            abs_pressure: 1000.0,
            pressure_alt: 110.0,
            temperature: 31.0,
            fields_updated: HighresImuUpdatedFlags::from_bits_truncate(bits),
            ..Default::default()
        })
    }

    fn imu(bits: u16) -> Option<ImuSample> {
        match decode(&highres(bits), 1.0, &RawImuScale::default()) {
            Some(Telemetry::Imu(i)) => Some(i),
            None => None,
            Some(other) => panic!("{other:?}"),
        }
    }

    #[test]
    fn highres_imu_fields_follow_fields_updated() {
        let all = imu(0x1FFF).unwrap();
        assert_eq!(all.pressure_pa, Some(100_000.0));
        assert_eq!(all.pressure_altitude_m, Some(110.0));
        assert_eq!(all.temperature_c, Some(31.0));
        // Accelerometer and gyro only (a vehicle without a barometer).
        let bare = imu(0x3F).unwrap();
        assert_eq!(
            (
                bare.pressure_pa,
                bare.pressure_altitude_m,
                bare.temperature_c
            ),
            (None, None, None)
        );
        assert!((bare.accel_m_s2.z + 9.81).abs() < 1e-6 && (bare.gyro_rad_s.x - 0.5).abs() < 1e-9);
        // Pressure without the altitude bit, and the reverse.
        let p = imu(0x3F | 0x200).unwrap();
        assert_eq!(
            (p.pressure_pa, p.pressure_altitude_m),
            (Some(100_000.0), None)
        );
        let a = imu(0x3F | 0x800).unwrap();
        assert_eq!((a.pressure_pa, a.pressure_altitude_m), (None, Some(110.0)));
        // Missing any accelerometer or gyro axis: not an IMU sample.
        for missing in [1, 2, 4, 8, 16, 32] {
            assert!(imu(0x1FFF & !missing).is_none(), "bit {missing}");
        }
        assert!(imu(0).is_none());
        assert!(imu(0x200 | 0x800).is_none());
    }
}
