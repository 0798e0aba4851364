//! Process-level tests of the link over real pseudo-terminals (`TTYPort::pair`): no mock of the
//! serial layer. Each test makes its own pty pair (and its own temp directory), so tests can
//! run in parallel without sharing a device.

// Reason: a test binary; a failed unwrap in a helper is a test failure with its message.
#![allow(clippy::unwrap_used)]

use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use nalgebra::Vector3;
use quadd_dynamics::kinematics::euler_rate_matrix;
use quadd_dynamics::sensors::Rng;
use quadd_dynamics::{Params, state};
use quadd_link::dialect::{
    ALTITUDE_DATA, ATTITUDE_DATA, COMMAND_ACK_DATA, HEARTBEAT_DATA, HIGHRES_IMU_DATA,
    HighresImuUpdatedFlags, LOCAL_POSITION_NED_DATA, MavCmd, MavModeFlag, MavParamType, MavResult,
    PARAM_VALUE_DATA, RAW_IMU_DATA, SCALED_IMU_DATA, SCALED_PRESSURE_DATA, SYS_STATUS_DATA,
};
use quadd_link::serial::{self, Xfer};
use quadd_link::signing::Signing;
use quadd_link::telemetry::{ImuSource, STANDARD_GRAVITY};
use quadd_link::{
    AckConfig, CommandOutcome, Decoder, Emulator, EmulatorConfig, Encoder, Frame, Link, LinkConfig,
    LinkError, LinkState, MavMessage, Setpoint, SigningKey, SigningSettings, Telemetry,
    VehicleCommand,
};
use serialport::{SerialPort, TTYPort};

/// The vehicle side of a pty pair driven by the test itself.
struct Peer {
    master: TTYPort,
    slave: TTYPort,
    decoder: Decoder,
    encoder: Encoder,
}

impl Peer {
    fn new(sysid: u8) -> Self {
        let (master, slave) = TTYPort::pair().expect("pty pair");
        serial::set_nonblocking(master.as_raw_fd()).unwrap();
        Self {
            master,
            slave,
            decoder: Decoder::default(),
            encoder: Encoder::new(sysid, 1, None),
        }
    }

    fn path(&self) -> PathBuf {
        PathBuf::from(self.slave.name().expect("pty name"))
    }

    /// Reads and decodes for `d`, returning frames with their arrival time.
    fn pump(&mut self, d: Duration) -> Vec<(Instant, Frame)> {
        let end = Instant::now() + d;
        let mut out = Vec::new();
        let fd = self.master.as_raw_fd();
        let mut buf = [0u8; 4096];
        while Instant::now() < end {
            let _ = serial::poll([(fd, false)], Duration::from_millis(5));
            while let Xfer::Bytes(n) = serial::read(fd, &mut buf) {
                self.decoder.push(&buf[..n]);
                let now = Instant::now();
                while let Some(f) = self.decoder.next_frame() {
                    out.push((now, f));
                }
            }
        }
        out
    }

    fn write_raw(&mut self, mut bytes: &[u8]) {
        let fd = self.master.as_raw_fd();
        while !bytes.is_empty() {
            match serial::write(fd, bytes) {
                Xfer::Bytes(n) => bytes = &bytes[n..],
                Xfer::WouldBlock => {
                    let _ = serial::poll([(fd, true)], Duration::from_millis(5));
                }
                Xfer::Gone(e) => panic!("pty write: {e}"),
            }
        }
    }

    fn send(&mut self, msg: &MavMessage) {
        let bytes = self.encoder.encode(msg).to_vec();
        self.write_raw(&bytes);
    }
}

fn config(device: &Path) -> LinkConfig {
    LinkConfig {
        device: device.to_path_buf(),
        ..LinkConfig::default()
    }
}

fn wait_until(timeout: Duration, mut f: impl FnMut() -> bool) -> bool {
    let end = Instant::now() + timeout;
    while Instant::now() < end {
        if f() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    f()
}

fn drain(link: &Link) -> Vec<Telemetry> {
    std::iter::from_fn(|| link.try_recv()).collect()
}

fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("quadd-link-it-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn heartbeats_at_1_hz_and_200_hz_setpoints_arrive_in_order() {
    let mut peer = Peer::new(1);
    let link = Link::open(config(&peer.path()), Instant::now()).unwrap();
    assert!(wait_until(Duration::from_secs(2), || link
        .health()
        .device_open));

    let sender = std::thread::scope(|s| {
        let h = s.spawn(|| peer.pump(Duration::from_millis(3300)));
        // 400 setpoints at 200 Hz with distinct values.
        let start = Instant::now();
        for i in 0..400u32 {
            let target = start + Duration::from_micros(5000 * u64::from(i));
            std::thread::sleep(target.saturating_duration_since(Instant::now()));
            let m = Vector3::new(1e-3 * f64::from(i), 0.0, 0.0);
            link.send_setpoint(
                Setpoint::Torque {
                    u_n: 7.848,
                    moments_nm: m,
                },
                link.now_s(),
            )
            .unwrap();
        }
        h.join().unwrap()
    });

    let beats: Vec<Instant> = sender
        .iter()
        .filter(|(_, f)| matches!(f.message, MavMessage::HEARTBEAT(_)))
        .inspect(|(_, f)| assert_eq!((f.system_id, f.component_id), (1, 191)))
        .map(|(t, _)| *t)
        .collect();
    assert!(beats.len() >= 4, "{} heartbeats in 3.3 s", beats.len());
    for w in beats.windows(2) {
        let dt = (w[1] - w[0]).as_secs_f64();
        assert!((0.9..=1.1).contains(&dt), "heartbeat interval {dt} s");
    }

    let norm = link.config().normalization;
    let setpoints: Vec<(u64, f32, f32)> = sender
        .iter()
        .filter_map(|(_, f)| match &f.message {
            MavMessage::SET_ACTUATOR_CONTROL_TARGET(m) => {
                Some((m.time_usec, m.controls[0], m.controls[3]))
            }
            _ => None,
        })
        .collect();
    // Every setpoint is accounted for: written, or dropped by the I/O thread as stale (older
    // than `max_setpoint_age_s` when its turn came — this VM stalls threads for tens of ms at
    // times, and a late command must not reach the vehicle). None is lost silently, none
    // queued or device-dropped, and the written ones keep the sending order.
    let h = link.health();
    assert_eq!(
        (h.tx_queue_dropped, h.tx_device_dropped),
        (0, 0),
        "health {h:?}"
    );
    assert_eq!(
        setpoints.len() as u64 + h.tx_stale_dropped,
        400,
        "health {h:?}"
    );
    assert!(setpoints.len() >= 300, "{} of 400 written", setpoints.len());
    let mut last_index: Option<i64> = None;
    for (k, (t, roll, thr)) in setpoints.iter().enumerate() {
        // The value encodes the send index i: roll = 1e-3 i / moment_max.
        let i = (f64::from(*roll) * norm.moment_max_nm[0] / 1e-3).round() as i64;
        let want = 1e-3 * i as f64 / norm.moment_max_nm[0];
        assert!(
            (f64::from(*roll) - want).abs() < 1e-6,
            "setpoint {k}: {roll}"
        );
        assert!(
            last_index.is_none_or(|l| i > l),
            "setpoint {k} (index {i}) out of order"
        );
        last_index = Some(i);
        assert!((f64::from(*thr) - 7.848 / norm.thrust_max_n).abs() < 1e-6);
        // Non-decreasing, not strictly: when the sender falls behind its 5 ms schedule on a
        // loaded machine it catches up with back-to-back sends that can share a microsecond.
        if k > 0 {
            assert!(*t >= setpoints[k - 1].0, "timestamps decreasing at {k}");
        }
    }
}

#[test]
fn telemetry_is_decoded_with_si_scaling() {
    let mut peer = Peer::new(1);
    let link = Link::open(config(&peer.path()), Instant::now()).unwrap();
    assert!(wait_until(Duration::from_secs(2), || link
        .health()
        .device_open));
    let msgs = [
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 20,
            base_mode: MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED
                | MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            ..Default::default()
        }),
        MavMessage::ATTITUDE(ATTITUDE_DATA {
            time_boot_ms: 1500,
            roll: 0.1,
            pitch: -0.2,
            yaw: 3.0,
            rollspeed: 0.01,
            pitchspeed: 0.02,
            yawspeed: -0.03,
        }),
        MavMessage::SCALED_IMU(SCALED_IMU_DATA {
            time_boot_ms: 1501,
            xacc: 1000,
            zacc: -1000,
            xgyro: 500,
            ymag: 350,
            temperature: 2512,
            ..Default::default()
        }),
        MavMessage::RAW_IMU(RAW_IMU_DATA {
            time_usec: 1_502_000,
            yacc: -500,
            zgyro: 250,
            ..Default::default()
        }),
        MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
            time_usec: 1_503_000,
            zacc: -9.81,
            ygyro: 0.25,
            xmag: 0.3,
            abs_pressure: 1013.25,
            temperature: 30.0,
            fields_updated: HighresImuUpdatedFlags::all(),
            ..Default::default()
        }),
        MavMessage::SCALED_PRESSURE(SCALED_PRESSURE_DATA {
            time_boot_ms: 1504,
            press_abs: 1000.5,
            press_diff: 0.25,
            temperature: 2150,
            ..Default::default()
        }),
        MavMessage::ALTITUDE(ALTITUDE_DATA {
            time_usec: 1_505_000,
            altitude_local: 2.5,
            altitude_terrain: -2000.0,
            bottom_clearance: 1.25,
            ..Default::default()
        }),
        MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: 1506,
            x: 1.0,
            y: -2.0,
            z: -3.0,
            vx: 0.5,
            vy: 0.0,
            vz: -0.25,
        }),
        MavMessage::SYS_STATUS(SYS_STATUS_DATA {
            voltage_battery: 12_600,
            current_battery: 1234,
            battery_remaining: 87,
            load: 250,
            drop_rate_comm: 150,
            ..Default::default()
        }),
        // A 16-character id has no NUL: all of it is the name.
        MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value: 8.0,
            param_count: 1200,
            param_index: 417,
            param_id: "WPNAV_SPEED_UP_X".into(),
            param_type: MavParamType::MAV_PARAM_TYPE_INT32,
        }),
    ];
    for m in &msgs {
        peer.send(m);
    }
    let mut got = Vec::new();
    assert!(wait_until(Duration::from_secs(2), || {
        got.extend(drain(&link));
        got.len() >= msgs.len()
    }));
    let close = |a: f64, b: f64| (a - b).abs() < 1e-5;
    let v3 = |v: Vector3<f64>, w: [f64; 3]| (v - Vector3::from(w)).norm() < 1e-5;
    let mut seen = 0;
    for s in &got {
        seen += 1;
        match s {
            Telemetry::Heartbeat(h) => assert!(h.armed && h.custom_mode == 20),
            Telemetry::Attitude(a) => {
                assert!(v3(a.euler_rad, [0.1, -0.2, 3.0]));
                assert!(v3(a.body_rate_rad_s, [0.01, 0.02, -0.03]));
                assert_eq!(a.stamp.vehicle_s, Some(1.5));
            }
            Telemetry::Imu(i) => match i.source {
                ImuSource::Scaled(0) => {
                    assert!(v3(i.accel_m_s2, [STANDARD_GRAVITY, 0.0, -STANDARD_GRAVITY]));
                    assert!(v3(i.gyro_rad_s, [0.5, 0.0, 0.0]));
                    assert!(v3(i.mag_gauss, [0.0, 0.35, 0.0]));
                    assert!(close(i.temperature_c.unwrap(), 25.12));
                }
                ImuSource::Raw(0) => {
                    assert!(v3(i.accel_m_s2, [0.0, -0.5 * STANDARD_GRAVITY, 0.0]));
                    assert!(v3(i.gyro_rad_s, [0.0, 0.0, 0.25]));
                    assert!(close(i.stamp.vehicle_s.unwrap(), 1.502));
                }
                ImuSource::Highres(0) => {
                    assert!(v3(i.accel_m_s2, [0.0, 0.0, -9.81]));
                    assert!(close(i.pressure_pa.unwrap(), 101_325.0));
                    assert!(close(i.stamp.vehicle_s.unwrap(), 1.503));
                }
                other => panic!("{other:?}"),
            },
            Telemetry::Pressure(p) => {
                assert!((p.pressure_pa - 100_050.0).abs() < 1e-2);
                assert!(close(p.diff_pressure_pa, 25.0));
                assert!(close(p.temperature_c, 21.5));
            }
            Telemetry::Altitude(a) => {
                assert!(close(a.local_m, 2.5));
                assert_eq!(a.terrain_m, None);
                assert_eq!(a.bottom_clearance_m, Some(1.25));
            }
            Telemetry::LocalPosition(p) => {
                assert!(v3(p.position_ned_m, [1.0, -2.0, -3.0]));
                assert!(v3(p.velocity_ned_m_s, [0.5, 0.0, -0.25]));
            }
            Telemetry::SysStatus(s) => {
                assert!(close(s.battery_voltage_v.unwrap(), 12.6));
                assert!(close(s.battery_current_a.unwrap(), 12.34));
                assert!(close(s.battery_remaining.unwrap(), 0.87));
                assert!(close(s.load, 0.25));
                assert!(close(s.drop_rate_comm, 0.015));
            }
            Telemetry::Param(p) => {
                assert_eq!(p.name, "WPNAV_SPEED_UP_X");
                assert_eq!(p.value.to_bits(), 8f32.to_bits());
                assert_eq!((p.param_type, p.index, p.count), (6, 417, 1200));
                assert_eq!(p.stamp.vehicle_s, None);
            }
        }
    }
    assert_eq!(seen, msgs.len());
    assert!(got.iter().all(|s| s.stamp().host_rx_s > 0.0));
    assert_eq!(link.health().vehicle_armed, Some(true));
}

#[test]
fn fault_injection_keeps_every_intact_frame_and_counts_errors() {
    let mut peer = Peer::new(1);
    let link = Link::open(config(&peer.path()), Instant::now()).unwrap();
    assert!(wait_until(Duration::from_secs(2), || link
        .health()
        .device_open));
    let mut rng = Rng::new(7);
    let mut enc = Encoder::new(1, 1, None);
    let (mut intact, mut corrupted) = (Vec::new(), 0u64);
    let mut stream = Vec::new();
    for i in 1..=600u32 {
        for _ in 0..(rng.next_u64() % 16) {
            let r = rng.next_u64();
            stream.push(if r.is_multiple_of(4) { 0xFD } else { r as u8 });
        }
        let frame = enc
            .encode(&MavMessage::ATTITUDE(ATTITUDE_DATA {
                time_boot_ms: i,
                ..Default::default()
            }))
            .to_vec();
        let roll = rng.uniform();
        if roll < 0.1 {
            let mut f = frame.clone();
            let bit = 8 + (rng.next_u64() as usize % ((f.len() - 1) * 8));
            f[bit / 8] ^= 1 << (bit % 8);
            stream.extend_from_slice(&f);
            corrupted += 1;
        } else if roll < 0.15 {
            let cut = 1 + rng.next_u64() as usize % (frame.len() - 1);
            stream.extend_from_slice(&frame[..cut]);
            corrupted += 1;
        } else {
            stream.extend_from_slice(&frame);
            intact.push(i);
        }
    }
    // The stream goes on: a false marker in the garbage may hold up to one maximum frame
    // (280 bytes) until its CRC can be checked, so the last frames need more bytes behind them.
    stream.extend_from_slice(&[0u8; 300]);
    stream.extend_from_slice(enc.encode(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())));
    for chunk in stream.chunks(97) {
        peer.write_raw(chunk);
    }
    let mut got = Vec::new();
    wait_until(Duration::from_secs(3), || {
        got.extend(drain(&link).into_iter().filter_map(|s| match s {
            Telemetry::Attitude(a) => a.stamp.vehicle_s,
            _ => None,
        }));
        got.len() >= intact.len()
    });
    let got: Vec<u32> = got.iter().map(|t| (t * 1e3).round() as u32).collect();
    assert_eq!(got, intact);
    let h = link.health();
    assert!(
        h.decode.errors() >= corrupted,
        "{:?} for {corrupted} corrupted frames",
        h.decode
    );
    assert!(h.decode.crc_errors > 0 && h.decode.garbage_bytes > 0);
    // Sequence gaps: the corrupted frames' numbers are missing.
    assert_eq!(h.sequence_lost, corrupted);
}

#[test]
fn device_loss_goes_lost_within_half_a_second_and_recovers() {
    let dir = temp_dir("loss");
    let link_path = dir.join("vehicle");
    let emu = Emulator::spawn_pty(EmulatorConfig::default()).unwrap();
    std::os::unix::fs::symlink(emu.device_path().unwrap(), &link_path).unwrap();
    let link = Link::open(config(&link_path), Instant::now()).unwrap();
    assert!(
        wait_until(Duration::from_secs(3), || link.state() == LinkState::Up),
        "{:?}",
        link.health()
    );

    // The peer vanishes (pty master closed).
    let t0 = Instant::now();
    drop(emu);
    assert!(wait_until(Duration::from_secs(2), || link.state() == LinkState::Lost));
    let down_after = t0.elapsed().as_secs_f64();
    assert!(down_after <= 0.5, "link down after {down_after} s");
    assert!(!link.health().device_open);

    // A new peer appears under the same name.
    let emu2 = Emulator::spawn_pty(EmulatorConfig::default()).unwrap();
    let tmp = dir.join("vehicle.new");
    std::os::unix::fs::symlink(emu2.device_path().unwrap(), &tmp).unwrap();
    std::fs::rename(&tmp, &link_path).unwrap();
    assert!(
        wait_until(Duration::from_secs(3), || link.state() == LinkState::Up),
        "{:?}",
        link.health()
    );
    let h = link.health();
    assert!(h.device_losses >= 1 && h.opens >= 2, "{h:?}");
    // Telemetry flows again from the new peer.
    let _ = drain(&link);
    assert!(wait_until(Duration::from_secs(1), || drain(&link)
        .iter()
        .any(|s| matches!(s, Telemetry::Attitude(_)))));
    drop(emu2);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn frames_from_another_system_id_are_ignored() {
    let mut stranger = Peer::new(2);
    let link = Link::open(config(&stranger.path()), Instant::now()).unwrap();
    assert!(wait_until(Duration::from_secs(2), || link
        .health()
        .device_open));
    let id = link.send_command(VehicleCommand::Arm).unwrap();
    for _ in 0..20 {
        stranger.send(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
        stranger.send(&MavMessage::ATTITUDE(ATTITUDE_DATA::default()));
        stranger.send(&MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            result: MavResult::MAV_RESULT_ACCEPTED,
            target_system: 1,
            target_component: 191,
            ..Default::default()
        }));
    }
    std::thread::sleep(Duration::from_millis(200));
    assert!(drain(&link).is_empty());
    assert_eq!(link.state(), LinkState::Connecting);
    assert!(
        link.try_recv_outcome().is_none(),
        "ack from system 2 accepted"
    );
    let h = link.health();
    assert_eq!(h.foreign_frames, 60);
    assert_eq!(h.decode.frames, 60);

    // The same from the configured system id is accepted.
    stranger.encoder = Encoder::new(1, 1, None);
    stranger.send(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
    stranger.send(&MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        result: MavResult::MAV_RESULT_ACCEPTED,
        target_system: 1,
        target_component: 191,
        ..Default::default()
    }));
    assert!(wait_until(Duration::from_secs(1), || link.state() == LinkState::Up));
    let mut outcome = None;
    assert!(wait_until(Duration::from_secs(1), || {
        outcome = link.try_recv_outcome();
        outcome.is_some()
    }));
    assert!(matches!(outcome, Some(CommandOutcome::Accepted { id: i, .. }) if i == id));
}

#[test]
fn command_long_is_retried_then_times_out_without_ack() {
    let emu = Emulator::spawn_pty(EmulatorConfig {
        ack_commands: false,
        ..EmulatorConfig::default()
    })
    .unwrap();
    let link = Link::open(
        LinkConfig {
            ack: AckConfig {
                timeout_s: 0.1,
                retries: 2,
            },
            ..config(emu.device_path().unwrap())
        },
        Instant::now(),
    )
    .unwrap();
    assert!(wait_until(Duration::from_secs(3), || link.state() == LinkState::Up));
    let t0 = Instant::now();
    let id = link.send_command(VehicleCommand::Arm).unwrap();
    let mut outcome = None;
    assert!(wait_until(Duration::from_secs(2), || {
        outcome = link.try_recv_outcome();
        outcome.is_some()
    }));
    let dt = t0.elapsed().as_secs_f64();
    assert_eq!(
        outcome,
        Some(CommandOutcome::TimedOut {
            id,
            command: VehicleCommand::Arm,
            attempts: 3
        })
    );
    assert!((0.28..0.6).contains(&dt), "timed out after {dt} s");
    assert!(wait_until(Duration::from_millis(200), || emu
        .status()
        .command_longs_received
        == 3));
    assert!(!emu.status().armed);
}

#[test]
fn arm_and_mode_are_acknowledged_and_reflected_in_heartbeat() {
    let emu = Emulator::spawn_pty(EmulatorConfig::default()).unwrap();
    let link = Link::open(config(emu.device_path().unwrap()), Instant::now()).unwrap();
    assert!(wait_until(Duration::from_secs(3), || link.state() == LinkState::Up));
    link.send_command(VehicleCommand::SetMode {
        custom_mode: 20,
        custom_sub_mode: 0,
    })
    .unwrap();
    link.send_command(VehicleCommand::Arm).unwrap();
    let mut outcomes = Vec::new();
    assert!(wait_until(Duration::from_secs(2), || {
        outcomes.extend(std::iter::from_fn(|| link.try_recv_outcome()));
        outcomes.len() == 2
    }));
    assert!(
        outcomes
            .iter()
            .all(|o| matches!(o, CommandOutcome::Accepted { attempts: 1, .. })),
        "{outcomes:?}"
    );
    assert!(emu.status().armed);
    assert!(wait_until(Duration::from_millis(2500), || {
        let h = link.health();
        h.vehicle_armed == Some(true) && h.vehicle_custom_mode == Some(20)
    }));
    // TIMESYNC gives a round trip and a clock offset.
    assert!(wait_until(Duration::from_millis(2500), || link
        .health()
        .rtt_s
        .is_some()));
    let h = link.health();
    assert!(
        h.rtt_s.unwrap() < 0.1 && h.clock_offset_s.is_some(),
        "{h:?}"
    );
}

fn write_key(dir: &Path, name: &str, key: [u8; 32], mode: u32) -> PathBuf {
    use std::os::unix::fs::PermissionsExt;
    let p = dir.join(name);
    std::fs::write(&p, key).unwrap();
    std::fs::set_permissions(&p, std::fs::Permissions::from_mode(mode)).unwrap();
    p
}

#[test]
fn signing_accepts_the_right_key_and_rejects_bad_signatures() {
    let dir = temp_dir("sign");
    let key = write_key(&dir, "key", [0x5a; 32], 0o600);
    let settings = SigningSettings {
        key_file: key.clone(),
        link_id: 1,
        allow_unsigned: false,
    };

    // A world-readable key is refused.
    let open_key = write_key(&dir, "open", [0x5a; 32], 0o644);
    let err = Link::open(
        LinkConfig {
            signing: Some(SigningSettings {
                key_file: open_key,
                ..settings.clone()
            }),
            command_rate_hz: 100.0,
            ..config(Path::new("/nonexistent"))
        },
        Instant::now(),
    )
    .unwrap_err();
    assert!(matches!(err, LinkError::Signing(_)), "{err}");

    let mut peer = Peer::new(1);
    let link = Link::open(
        LinkConfig {
            signing: Some(settings.clone()),
            // Signed 200 Hz torque does not fit 115200 baud; 100 Hz does.
            command_rate_hz: 100.0,
            ..config(&peer.path())
        },
        Instant::now(),
    )
    .unwrap();
    assert!(wait_until(Duration::from_secs(2), || link
        .health()
        .device_open));
    let att = MavMessage::ATTITUDE(ATTITUDE_DATA::default());
    // Wrong key.
    peer.encoder = Encoder::new(
        1,
        1,
        Some(std::sync::Arc::new(Signing::new(
            &SigningKey::from_bytes([0x11; 32]),
            1,
            false,
        ))),
    );
    peer.send(&att);
    // Unsigned.
    peer.encoder = Encoder::new(1, 1, None);
    peer.send(&att);
    std::thread::sleep(Duration::from_millis(200));
    assert!(drain(&link).is_empty());
    let h = link.health();
    assert_eq!(
        (h.decode.signature_errors, h.decode.unsigned_rejected),
        (1, 1),
        "{h:?}"
    );
    // Right key.
    peer.encoder = Encoder::new(
        1,
        1,
        Some(std::sync::Arc::new(Signing::new(
            &SigningKey::from_bytes([0x5a; 32]),
            1,
            false,
        ))),
    );
    peer.send(&att);
    assert!(wait_until(Duration::from_secs(1), || !drain(&link).is_empty()));
    // Our own frames are signed: the peer's verifying decoder accepts them.
    peer.decoder = Decoder::new(Some(std::sync::Arc::new(Signing::new(
        &SigningKey::from_bytes([0x5a; 32]),
        9,
        false,
    ))));
    let frames = peer.pump(Duration::from_millis(1200));
    assert!(!frames.is_empty() && frames.iter().all(|(_, f)| f.signed));
    let ds = peer.decoder.stats();
    assert_eq!(
        (ds.signature_errors, ds.unsigned_rejected),
        (0, 0),
        "{ds:?}"
    );

    // End to end with the emulator using the same key.
    let emu = Emulator::spawn_pty(EmulatorConfig {
        signing: Some(settings.clone()),
        ..EmulatorConfig::default()
    })
    .unwrap();
    let link2 = Link::open(
        LinkConfig {
            signing: Some(settings),
            command_rate_hz: 100.0,
            ..config(emu.device_path().unwrap())
        },
        Instant::now(),
    )
    .unwrap();
    assert!(wait_until(Duration::from_secs(3), || link2.state() == LinkState::Up));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn link_budget_refuses_200_hz_torque_at_57600_and_accepts_at_115200() {
    let slow = LinkConfig {
        baud: 57_600,
        ..config(Path::new("/nonexistent"))
    };
    match Link::open(slow, Instant::now()) {
        Err(LinkError::BudgetExceeded(b)) => {
            assert!(b.utilization > 1.0);
            assert!(b.required_bytes_per_s > 5760.0);
        }
        other => panic!("expected a budget refusal, got {other:?}"),
    }
    let fast = Link::open(config(Path::new("/nonexistent")), Instant::now()).unwrap();
    assert!(fast.budget().utilization < 1.0);
    // The device does not exist: the link keeps trying and reports it.
    std::thread::sleep(Duration::from_millis(100));
    let h = fast.health();
    assert_eq!(h.state, LinkState::Connecting);
    assert!(h.last_device_error.is_some());
}

#[test]
fn emulator_telemetry_is_physical_at_rest() {
    let emu = Emulator::spawn_pty(EmulatorConfig::default()).unwrap();
    let link = Link::open(config(emu.device_path().unwrap()), Instant::now()).unwrap();
    assert!(wait_until(Duration::from_secs(3), || link.state() == LinkState::Up));
    // Long enough for the 1 Hz streams.
    std::thread::sleep(Duration::from_millis(1200));
    let got = drain(&link);
    let mut kinds = std::collections::BTreeSet::new();
    for s in &got {
        match s {
            Telemetry::Imu(i) => {
                kinds.insert("imu");
                // At rest, level: specific force ≈ [0, 0, −g] (bias + noise ≲ 0.3 m/s²).
                assert!(
                    (i.accel_m_s2 - Vector3::new(0.0, 0.0, -9.81)).norm() < 0.4,
                    "{i:?}"
                );
                assert!(i.gyro_rad_s.norm() < 0.05);
            }
            Telemetry::Attitude(a) => {
                kinds.insert("attitude");
                assert!(a.euler_rad.norm() < 0.01);
            }
            Telemetry::Pressure(p) => {
                kinds.insert("pressure");
                assert!((p.pressure_pa - 101_325.0).abs() < 5.0, "{p:?}");
            }
            Telemetry::Altitude(a) => {
                kinds.insert("altitude");
                assert!(a.local_m.abs() < 0.01 && a.monotonic_m.abs() < 0.5);
            }
            Telemetry::LocalPosition(p) => {
                kinds.insert("position");
                assert!(p.position_ned_m.norm() < 0.1);
            }
            Telemetry::SysStatus(s) => {
                kinds.insert("sys_status");
                assert!((10.0..12.7).contains(&s.battery_voltage_v.unwrap()));
            }
            Telemetry::Heartbeat(h) => {
                kinds.insert("heartbeat");
                assert!(!h.armed);
            }
            Telemetry::Param(p) => panic!("a parameter nobody asked for: {p:?}"),
        }
    }
    assert_eq!(kinds.len(), 7, "{kinds:?}");
}

#[test]
fn emulator_command_timeout_idles_the_motors() {
    let emu = Emulator::spawn_pty(EmulatorConfig {
        start_armed: true,
        initial_state: {
            let mut x = [0.0; 12];
            x[state::Z] = -20.0;
            x
        },
        ..EmulatorConfig::default()
    })
    .unwrap();
    let link = Link::open(config(emu.device_path().unwrap()), Instant::now()).unwrap();
    assert!(wait_until(Duration::from_secs(3), || link.state() == LinkState::Up));
    let p = Params::default();
    let hover = Setpoint::Torque {
        u_n: p.hover_thrust(),
        moments_nm: Vector3::zeros(),
    };
    for _ in 0..40 {
        link.send_setpoint(hover, link.now_s()).unwrap();
        std::thread::sleep(Duration::from_millis(10));
    }
    let s = emu.status();
    assert!(!s.command_timed_out && s.setpoints_received >= 30, "{s:?}");
    let timeouts_before = s.command_timeouts;
    let w = s.rotor_speed_rad_s[0];
    assert!((w - p.hover_rotor_speed()).abs() < 1.0, "{w}");
    // Stop sending: 0.5 s later the motors idle.
    std::thread::sleep(Duration::from_millis(650));
    let s = emu.status();
    assert!(
        s.command_timed_out && s.command_timeouts == timeouts_before + 1,
        "{s:?}"
    );
    assert!(
        s.rotor_speed_rad_s
            .iter()
            .all(|&w| (w - p.rotor_speed_min_rad_s).abs() < 1e-6)
    );
    // Setpoints resume: so do the motors.
    link.send_setpoint(hover, link.now_s()).unwrap();
    assert!(wait_until(Duration::from_millis(200), || !emu
        .status()
        .command_timed_out));
}

/// GIVEN the emulated vehicle at a 20° roll and −10° pitch tilt, 10 m up,
/// WHEN a PD attitude law M = −(Lᵀ K ξ + B ω) (paper eq. 15 form) runs at 100 Hz on the
/// link's ATTITUDE telemetry and sends torque setpoints through the pty,
/// THEN the vehicle is level within 2° after 3 s and its rates are small.
#[test]
fn emulator_closed_loop_stabilizes_from_20_degree_tilt() {
    let mut x0 = [0.0; 12];
    x0[state::Z] = -10.0;
    x0[state::PHI] = 20f64.to_radians();
    x0[state::THETA] = -10f64.to_radians();
    let emu = Emulator::spawn_pty(EmulatorConfig {
        initial_state: x0,
        ..EmulatorConfig::default()
    })
    .unwrap();
    let link = Link::open(config(emu.device_path().unwrap()), Instant::now()).unwrap();
    assert!(wait_until(Duration::from_secs(3), || link.state() == LinkState::Up));
    link.send_command(VehicleCommand::Arm).unwrap();
    let p = Params::default();
    let (k, b) = (Vector3::new(0.5, 0.5, 0.5), Vector3::new(0.1, 0.1, 0.1));
    let start = Instant::now();
    let mut latest = None;
    let mut tick = 0u32;
    while start.elapsed() < Duration::from_secs(3) {
        for s in drain(&link) {
            if let Telemetry::Attitude(a) = s {
                latest = Some(a);
            }
        }
        if let Some(a) = latest {
            let xi = a.euler_rad;
            let w = a.body_rate_rad_s;
            let l = euler_rate_matrix(xi.x, xi.y).unwrap();
            let m = -(l.transpose() * k.component_mul(&xi) + b.component_mul(&w));
            let u = p.hover_thrust() / (xi.x.cos() * xi.y.cos()).max(0.5);
            link.send_setpoint(
                Setpoint::Torque {
                    u_n: u,
                    moments_nm: m,
                },
                link.now_s(),
            )
            .unwrap();
        }
        tick += 1;
        let next = start + Duration::from_millis(10 * u64::from(tick));
        std::thread::sleep(next.saturating_duration_since(Instant::now()));
    }
    let s = emu.status();
    assert!(s.armed && !s.command_timed_out, "{s:?}");
    assert!(s.plant_error.is_none(), "{s:?}");
    let (phi, theta) = (s.state[state::PHI], s.state[state::THETA]);
    assert!(
        phi.abs() < 2f64.to_radians() && theta.abs() < 2f64.to_radians(),
        "not level after 3 s: phi {phi} theta {theta}"
    );
    let rates = Vector3::new(s.state[state::P], s.state[state::Q], s.state[state::R]);
    assert!(rates.norm() < 0.1, "rates {rates}");
    assert!(
        s.state[state::Z] < -5.0,
        "fell to z = {}",
        s.state[state::Z]
    );
    assert!(s.setpoints_received > 200);
}

#[test]
fn emulator_on_a_device_path_streams_and_answers() {
    let mut peer = Peer::new(1);
    let emu = Emulator::spawn_device(EmulatorConfig::default(), &peer.path()).unwrap();
    let frames = peer.pump(Duration::from_millis(400));
    let attitudes = frames
        .iter()
        .filter(|(_, f)| matches!(f.message, MavMessage::ATTITUDE(_)))
        .count();
    // 100 Hz for ~0.4 s (minus start-up).
    assert!(
        (20..=45).contains(&attitudes),
        "{attitudes} ATTITUDE frames"
    );
    assert!(
        frames
            .iter()
            .any(|(_, f)| matches!(f.message, MavMessage::HEARTBEAT(_)))
    );
    assert!(
        frames
            .iter()
            .all(|(_, f)| f.system_id == 1 && f.component_id == 1)
    );
    // It answers a COMMAND_LONG sent from the host side.
    peer.encoder = Encoder::new(1, 191, None);
    peer.send(&MavMessage::COMMAND_LONG(
        VehicleCommand::Arm.to_command_long(1, 1, 0),
    ));
    let frames = peer.pump(Duration::from_millis(200));
    assert!(frames.iter().any(|(_, f)| matches!(
        &f.message,
        MavMessage::COMMAND_ACK(a) if a.result == MavResult::MAV_RESULT_ACCEPTED
            && a.target_system == 1 && a.target_component == 191
    )));
    assert!(emu.status().armed);
}

#[test]
fn a_landing_vehicle_without_a_position_fix_falls_onto_its_gear_and_records_the_touchdown() {
    // GIVEN a landing vehicle on 0.15 m gear, 0.3 m N / 0.2 m W of the pad, started 1 m above
    // the ground, disarmed (rotors idle, no motor lag), that sends no LOCAL_POSITION_NED
    let p = Params::default();
    let mut cfg = EmulatorConfig::landing_vehicle(
        p,
        quadd_dynamics::sensors::ImuConfig::default(),
        quadd_dynamics::sensors::BaroConfig::default(),
        0.15,
        [0.3, -0.2],
        5,
    );
    cfg.local_position = false;
    assert!((cfg.initial_state[state::Z] + 0.15).abs() < 1e-12);
    cfg.initial_state[state::Z] = -1.15;
    let emu = Emulator::spawn_pty(cfg).unwrap();
    let link = Link::open(config(emu.device_path().unwrap()), Instant::now()).unwrap();
    assert!(wait_until(Duration::from_secs(3), || link.state() == LinkState::Up));
    // WHEN it falls
    assert!(wait_until(Duration::from_secs(5), || emu
        .status()
        .touchdowns
        > 0));
    std::thread::sleep(Duration::from_millis(1200));
    // THEN it touched down where it started at the speed of a fall of 1 m under gravity less
    // the idle thrust, v = √(2 (g − T_idle/m) h), and rests on the ground ...
    let s = emu.status();
    let td = s.last_touchdown.unwrap();
    let a = p.g - p.min_thrust() / p.m;
    let v = (2.0 * a * 1.0).sqrt();
    assert!(
        (td.speed_m_s - v).abs() < 0.01 * v,
        "{} vs {v}",
        td.speed_m_s
    );
    assert!((td.velocity_ned_m_s[2] - v).abs() < 0.01 * v);
    assert!((td.position_ned_m[0] - 0.3).abs() < 1e-9 && (td.position_ned_m[1] + 0.2).abs() < 1e-9);
    assert!((td.position_ned_m[2] + 0.15).abs() < 1e-9);
    assert!(s.on_ground);
    assert!((s.state[state::Z] + 0.15).abs() < 1e-9, "{:?}", s.state);
    // ... and the link saw every stream but the position.
    let kinds: std::collections::BTreeSet<&str> = drain(&link)
        .iter()
        .map(|t| match t {
            Telemetry::Imu(_) => "imu",
            Telemetry::Attitude(_) => "attitude",
            Telemetry::Pressure(_) => "pressure",
            Telemetry::Altitude(_) => "altitude",
            Telemetry::LocalPosition(_) => "position",
            Telemetry::SysStatus(_) => "sys_status",
            Telemetry::Heartbeat(_) => "heartbeat",
            Telemetry::Param(_) => "param",
        })
        .collect();
    assert!(!kinds.contains("position"), "{kinds:?}");
    for k in ["imu", "attitude", "pressure", "heartbeat"] {
        assert!(kinds.contains(k), "{k} missing: {kinds:?}");
    }
}

#[test]
fn local_position_is_relative_to_the_start_point_as_an_autopilots_is() {
    // GIVEN a landing vehicle resting on its gear 0.3 m N, 0.2 m W of the pad
    let p = Params::default();
    let emu = Emulator::spawn_pty(EmulatorConfig::landing_vehicle(
        p,
        quadd_dynamics::sensors::ImuConfig::default(),
        quadd_dynamics::sensors::BaroConfig::default(),
        0.15,
        [0.3, -0.2],
        6,
    ))
    .unwrap();
    let link = Link::open(config(emu.device_path().unwrap()), Instant::now()).unwrap();
    assert!(wait_until(Duration::from_secs(3), || link.state() == LinkState::Up));
    std::thread::sleep(Duration::from_millis(500));
    // THEN the truth is in the world (pad) frame, and LOCAL_POSITION_NED / ALTITUDE's local
    // altitude read the start point as their origin (0.01 m noise)
    let s = emu.status();
    assert!((s.state[state::X] - 0.3).abs() < 1e-12 && (s.state[state::Z] + 0.15).abs() < 1e-12);
    assert!(s.on_ground && s.touchdowns == 0 && s.last_touchdown.is_none());
    let got = drain(&link);
    let positions: Vec<_> = got
        .iter()
        .filter_map(|t| match t {
            Telemetry::LocalPosition(p) => Some(p.position_ned_m),
            _ => None,
        })
        .collect();
    assert!(positions.len() > 5);
    assert!(positions.iter().all(|p| p.norm() < 0.06), "{positions:?}");
    assert!(
        got.iter()
            .any(|t| matches!(t, Telemetry::Altitude(a) if a.local_m.abs() < 1e-6))
    );
}

#[test]
fn a_timesync_flood_gets_at_most_ten_replies_per_second_of_vehicle_time() {
    use quadd_link::dialect::TIMESYNC_DATA;
    use quadd_link::emulator::TIMESYNC_MAX_REPLY_HZ;
    // Before the limit the emulator answered every request: 400 requests, 400 replies.
    let mut peer = Peer::new(1);
    let emu = Emulator::spawn_device(EmulatorConfig::default(), &peer.path()).unwrap();
    peer.encoder = Encoder::new(255, 190, None);
    let mut frames = peer.pump(Duration::from_millis(50));
    let t0 = emu.status().t_s;
    let n = 400u64;
    for i in 0..n {
        peer.send(&MavMessage::TIMESYNC(TIMESYNC_DATA {
            tc1: 0,
            ts1: 1_000 + i as i64,
            ..Default::default()
        }));
        frames.extend(peer.pump(Duration::from_millis(2)));
    }
    frames.extend(peer.pump(Duration::from_millis(200)));
    let status = emu.status();
    let span_s = status.t_s - t0;
    let replies: Vec<(i64, i64)> = frames
        .iter()
        .filter_map(|(_, f)| match &f.message {
            MavMessage::TIMESYNC(ts) if ts.tc1 != 0 => Some((ts.tc1, ts.ts1)),
            _ => None,
        })
        .collect();
    assert_eq!(status.timesync_requests_received, n, "{status:?}");
    // At most one reply per 0.1 s of vehicle time over the span the flood lasted, and at
    // least one per 0.1 s that had a request in it: the limit, not silence.
    let bound = (span_s * TIMESYNC_MAX_REPLY_HZ).floor() as usize + 1;
    assert!(
        replies.len() <= bound,
        "{} replies in {span_s:.3} s",
        replies.len()
    );
    assert!(
        replies.len() as f64 >= (span_s * TIMESYNC_MAX_REPLY_HZ * 0.5).max(2.0),
        "{} replies in {span_s:.3} s",
        replies.len()
    );
    assert_eq!(
        status.timesync_requests_dropped,
        n - replies.len() as u64,
        "every request is answered or counted as dropped"
    );
    // Each reply answers one of the requests (ts1 echoed) and they are >= 0.1 s apart in
    // vehicle time (tc1 [ns]).
    for w in replies.windows(2) {
        assert!(w[1].0 - w[0].0 >= 100_000_000 - 1_000_000, "{w:?}");
        assert!(w[1].1 > w[0].1, "{w:?}");
    }
    assert!(
        replies
            .iter()
            .all(|r| (1_000..1_000 + n as i64).contains(&r.1))
    );
}

/// GIVEN a link to a peer
/// WHEN the host asks for a parameter and sets one
/// THEN the peer sees PARAM_REQUEST_READ by name (index −1) and PARAM_SET (REAL32) addressed
/// to the vehicle, and a bad name is refused without sending anything.
#[test]
fn parameter_requests_go_out_as_param_request_read_and_param_set() {
    let mut peer = Peer::new(1);
    let link = Link::open(
        LinkConfig {
            vehicle_component_id: 7,
            ..config(&peer.path())
        },
        Instant::now(),
    )
    .unwrap();
    assert!(wait_until(Duration::from_secs(2), || link
        .health()
        .device_open));
    link.request_param("GUID_OPTIONS").unwrap();
    link.set_param("WPNAV_SPEED_UP", 300.0).unwrap();
    assert_eq!(
        link.request_param("A_NAME_LONGER_THAN_16"),
        Err(quadd_link::SendError::ParamName)
    );
    assert_eq!(
        link.set_param("", 1.0),
        Err(quadd_link::SendError::ParamName)
    );
    let frames = peer.pump(Duration::from_millis(300));
    let reads: Vec<_> = frames
        .iter()
        .filter_map(|(_, f)| match &f.message {
            MavMessage::PARAM_REQUEST_READ(r) => Some(r.clone()),
            _ => None,
        })
        .collect();
    let sets: Vec<_> = frames
        .iter()
        .filter_map(|(_, f)| match &f.message {
            MavMessage::PARAM_SET(r) => Some(r.clone()),
            _ => None,
        })
        .collect();
    assert_eq!(reads.len(), 1, "{frames:?}");
    assert_eq!(sets.len(), 1, "{frames:?}");
    let r = &reads[0];
    assert_eq!(r.param_id.to_str().unwrap(), "GUID_OPTIONS");
    assert_eq!(
        (r.param_index, r.target_system, r.target_component),
        (-1, 1, 7)
    );
    let w = &sets[0];
    assert_eq!(w.param_id.to_str().unwrap(), "WPNAV_SPEED_UP");
    assert_eq!(w.param_value.to_bits(), 300f32.to_bits());
    assert_eq!(w.param_type, MavParamType::MAV_PARAM_TYPE_REAL32);
    assert_eq!((w.target_system, w.target_component), (1, 7));
}

/// GIVEN an emulated vehicle without a barometer
/// THEN its HIGHRES_IMU samples reach the host without pressure (the fields_updated bits say
/// so), no SCALED_PRESSURE comes, and the IMU stream itself is intact; the same vehicle with
/// its barometer reports ≈ 101 325 Pa at sea level.
#[test]
fn a_vehicle_without_a_barometer_reports_no_pressure() {
    for barometer in [false, true] {
        let emu = Emulator::spawn_pty(EmulatorConfig {
            barometer,
            ..EmulatorConfig::default()
        })
        .unwrap();
        let link = Link::open(config(emu.device_path().unwrap()), Instant::now()).unwrap();
        assert!(wait_until(Duration::from_secs(3), || link.state() == LinkState::Up));
        std::thread::sleep(Duration::from_millis(600));
        let got = drain(&link);
        let imus: Vec<_> = got
            .iter()
            .filter_map(|t| match t {
                Telemetry::Imu(i) => Some(i),
                _ => None,
            })
            .collect();
        let pressures = got
            .iter()
            .filter(|t| matches!(t, Telemetry::Pressure(_)))
            .count();
        // 50 Hz for ≈ 0.6 s.
        assert!(imus.len() >= 20, "{} IMU samples", imus.len());
        if barometer {
            assert!(pressures >= 3, "{pressures} SCALED_PRESSURE");
            assert!(imus.iter().all(|i| {
                i.pressure_pa.is_some_and(|p| (p - 101_325.0).abs() < 10.0)
                    && i.pressure_altitude_m.is_some()
            }));
        } else {
            assert_eq!(pressures, 0);
            assert!(
                imus.iter()
                    .all(|i| i.pressure_pa.is_none() && i.pressure_altitude_m.is_none())
            );
        }
        assert!(
            imus.iter()
                .all(|i| (i.accel_m_s2 - Vector3::new(0.0, 0.0, -9.81)).norm() < 0.4)
        );
    }
}

// ---------------------------------------------------------------------------------------------
// Emulated autopilots (EmulatorConfig::autopilot), flown through real pty pairs. Each flight
// takes its flight time in real time; the tests use separate ptys and run in parallel.
// ---------------------------------------------------------------------------------------------

use quadd_link::{Autopilot, CommandProfile, FlightMode, LandingTargetFrame};

/// A link with `profile` at `rate_hz` to a fresh emulated `autopilot`.
fn autopilot_pair(
    autopilot: Autopilot,
    profile: CommandProfile,
    rate_hz: f64,
    tweak: impl FnOnce(&mut EmulatorConfig),
) -> (Emulator, Link) {
    let mut cfg = EmulatorConfig {
        autopilot,
        ..EmulatorConfig::default()
    };
    tweak(&mut cfg);
    let emu = Emulator::spawn_pty(cfg).unwrap();
    let link = Link::open(
        LinkConfig {
            profile,
            command_rate_hz: rate_hz,
            ..config(emu.device_path().unwrap())
        },
        Instant::now(),
    )
    .unwrap();
    assert!(wait_until(Duration::from_secs(3), || link.state() == LinkState::Up));
    (emu, link)
}

/// Sends `command` and waits for its outcome (other outcomes are dropped).
fn command(link: &Link, command: VehicleCommand) -> CommandOutcome {
    let id = link.send_command(command).unwrap();
    let mut got = None;
    assert!(
        wait_until(Duration::from_secs(3), || {
            while let Some(o) = link.try_recv_outcome() {
                if o.id() == id {
                    got = Some(o);
                }
            }
            got.is_some()
        }),
        "no outcome for {command:?}"
    );
    got.unwrap()
}

fn accepted(o: &CommandOutcome) -> bool {
    matches!(o, CommandOutcome::Accepted { .. })
}

/// Calls `f(elapsed_s)` at `rate_hz` for `seconds`, sending the setpoint it returns (and
/// draining telemetry into `sink`).
fn stream_for(
    link: &Link,
    seconds: f64,
    rate_hz: f64,
    sink: &mut Vec<Telemetry>,
    mut f: impl FnMut(f64) -> Option<Setpoint>,
) {
    let start = Instant::now();
    let mut k = 0u32;
    while start.elapsed().as_secs_f64() < seconds {
        if let Some(sp) = f(start.elapsed().as_secs_f64()) {
            let _ = link.send_setpoint(sp, link.now_s());
        }
        sink.extend(drain(link));
        k += 1;
        let next = start + Duration::from_secs_f64(f64::from(k) / rate_hz);
        std::thread::sleep(next.saturating_duration_since(Instant::now()));
    }
}

fn level(thrust: f64) -> Setpoint {
    Setpoint::Attitude {
        euler_rad: Vector3::zeros(),
        thrust,
    }
}

/// GIVEN an emulated PX4 (disarmed, AUTO.LOITER) and an attitude-profile link
/// WHEN the host asks for OFFBOARD with no setpoint stream, then after 1.2 s of one at 20 Hz,
/// arms, climbs on a 0.55 thrust field (hover 0.5) and stops sending
/// THEN OFFBOARD is refused (TEMPORARILY_REJECTED) then accepted, the HEARTBEAT carries PX4's
/// id and mode encoding, and 1 s after the last setpoint the vehicle fails safe into
/// AUTO.LAND, comes down and disarms itself.
#[test]
fn px4_offboard_needs_a_stream_and_its_loss_lands_and_disarms() {
    let (emu, link) = autopilot_pair(Autopilot::Px4, CommandProfile::Attitude, 50.0, |_| {});
    // The heartbeat round trip: PX4's autopilot id and AUTO.LOITER = 4 << 16 | 3 << 24.
    let mut seen = Vec::new();
    assert!(wait_until(Duration::from_millis(2500), || {
        seen.extend(drain(&link));
        link.health().vehicle_custom_mode.is_some()
    }));
    seen.extend(drain(&link));
    let hb = seen
        .iter()
        .find_map(|t| match t {
            Telemetry::Heartbeat(h) => Some(*h),
            _ => None,
        })
        .unwrap();
    assert_eq!(
        Autopilot::from_mav_autopilot(hb.autopilot),
        Some(Autopilot::Px4)
    );
    let cm = link.health().vehicle_custom_mode.unwrap();
    assert_eq!(cm, 50_593_792);
    assert_eq!(quadd_link::mode_name(Autopilot::Px4, cm), "AUTO.LOITER");
    assert!(quadd_link::in_mode(Autopilot::Px4, cm, FlightMode::Hold));

    let offboard = quadd_link::set_mode_command(Autopilot::Px4, FlightMode::Offboard).unwrap();
    let o = command(&link, offboard);
    assert!(
        matches!(o, CommandOutcome::Rejected { result: 1, .. }),
        "{o:?}"
    );
    assert_eq!(emu.status().mode_name, "AUTO.LOITER");
    let mut sink = Vec::new();
    stream_for(&link, 1.2, 20.0, &mut sink, |_| Some(level(0.0)));
    let o = command(&link, offboard);
    assert!(accepted(&o), "{o:?}");
    assert!(wait_until(Duration::from_millis(2500), || {
        link.health()
            .vehicle_custom_mode
            .is_some_and(|m| quadd_link::mode_name(Autopilot::Px4, m) == "OFFBOARD")
    }));
    assert!(accepted(&command(&link, VehicleCommand::Arm)));
    stream_for(&link, 0.8, 20.0, &mut sink, |_| Some(level(0.55)));
    let s = emu.status();
    assert!(!s.on_ground && s.state[state::VZ] < -0.3, "{s:?}");
    assert_eq!(s.mode_name, "OFFBOARD");
    assert_eq!(s.failsafe, None);
    // The stream stops.
    assert!(wait_until(Duration::from_millis(1500), || emu
        .status()
        .mode_name
        == "AUTO.LAND"));
    let s = emu.status();
    assert_eq!(
        s.failsafe.as_deref(),
        Some("offboard setpoints lost for 1.0 s: AUTO.LAND")
    );
    let (t_land, _) = s.mode_log.iter().find(|(_, m)| m == "AUTO.LAND").unwrap();
    let (t_off, _) = s.mode_log.iter().find(|(_, m)| m == "OFFBOARD").unwrap();
    assert!(t_land > t_off);
    // Down at MPC_LAND_SPEED and disarmed 1 s + COM_DISARM_LAND 2 s after touchdown.
    assert!(
        wait_until(Duration::from_secs(12), || !emu.status().armed),
        "{:?}",
        emu.status()
    );
    let s = emu.status();
    assert!(s.on_ground, "{s:?}");
    let td = s.last_touchdown.unwrap();
    assert!(td.speed_m_s < 0.9, "{td:?}");
    let (t_disarm, what) = s.mode_log.last().unwrap();
    assert_eq!(what, "AUTO.LAND (landed: disarmed)");
    assert!(
        (3.0..3.2).contains(&(t_disarm - td.t_s)),
        "{:?}",
        s.mode_log
    );
}

/// GIVEN an emulated PX4, armed on the ground
/// WHEN the host streams torque setpoints (SET_ACTUATOR_CONTROL_TARGET) asking for 1.5 m g
/// THEN every one is counted as unsupported and the vehicle does not move.
#[test]
fn px4_ignores_actuator_control_setpoints() {
    let (emu, link) = autopilot_pair(Autopilot::Px4, CommandProfile::Torque, 50.0, |_| {});
    assert!(accepted(&command(&link, VehicleCommand::Arm)));
    let p = Params::default();
    let mut sink = Vec::new();
    stream_for(&link, 1.0, 50.0, &mut sink, |_| {
        Some(Setpoint::Torque {
            u_n: 1.5 * p.hover_thrust(),
            moments_nm: Vector3::zeros(),
        })
    });
    std::thread::sleep(Duration::from_millis(50));
    let s = emu.status();
    assert!(s.setpoints_received >= 40, "{s:?}");
    assert_eq!(s.unsupported_setpoints, s.setpoints_received);
    assert_eq!(s.last_wrench, None);
    assert!(s.armed && s.on_ground && s.touchdowns == 0, "{s:?}");
    assert!(s.state[state::Z].abs() < 1e-9);
    assert!(
        s.rotor_speed_rad_s
            .iter()
            .all(|&w| (w - p.rotor_speed_min_rad_s).abs() < 1e-6)
    );
}

/// GIVEN an emulated ArduCopter in GUIDED_NOGPS, armed, and an attitude-profile link
/// WHEN the host reads GUID_OPTIONS, sends level attitude with thrust field 0.75, then 0.5,
/// then sets GUID_OPTIONS = 8 and sends 0.55
/// THEN GUID_OPTIONS reads 0 (INT32) through PARAM_VALUE; 0.75 climbs at (0.25)(2)(2.5 m/s)
/// = 1.25 m/s ± 10 %; 0.5 holds the altitude within 3 cm over 2 s; with bit 3 the field is
/// thrust: 0.55 of a 0.5 hover accelerates upward at 0.1 g ± 15 %.
#[test]
fn arducopter_guided_nogps_thrust_field_is_a_climb_rate_unless_guid_options_says_thrust() {
    let (emu, link) = autopilot_pair(Autopilot::ArduPilot, CommandProfile::Attitude, 50.0, |_| {});
    let mut sink = Vec::new();
    // Parameter read round trip.
    link.request_param("GUID_OPTIONS").unwrap();
    link.request_param("NO_SUCH_PARAM").unwrap();
    let mut param = None;
    assert!(wait_until(Duration::from_secs(2), || {
        for t in drain(&link) {
            if let Telemetry::Param(p) = t {
                param = Some(p);
            } else {
                sink.push(t);
            }
        }
        param.is_some()
    }));
    let p = param.unwrap();
    assert_eq!(p.name, "GUID_OPTIONS");
    assert_eq!((p.value.to_bits(), p.param_type), (0f32.to_bits(), 6));
    let hb = sink.iter().find_map(|t| match t {
        Telemetry::Heartbeat(h) => Some(*h),
        _ => None,
    });
    if let Some(hb) = hb {
        assert_eq!(hb.autopilot, 3);
        assert_eq!(
            quadd_link::mode_name(Autopilot::ArduPilot, hb.custom_mode),
            "STABILIZE"
        );
    }

    let nogps = quadd_link::set_mode_command(Autopilot::ArduPilot, FlightMode::Offboard).unwrap();
    assert!(accepted(&command(&link, nogps)));
    assert!(accepted(&command(&link, VehicleCommand::Arm)));
    assert_eq!(emu.status().mode_name, "GUIDED_NOGPS");
    // Climb on 0.75; measure over the last 0.8 s.
    stream_for(&link, 1.0, 50.0, &mut sink, |_| Some(level(0.75)));
    let a = emu.status();
    stream_for(&link, 0.8, 50.0, &mut sink, |_| Some(level(0.75)));
    let b = emu.status();
    let rate = -(b.state[state::Z] - a.state[state::Z]) / (b.t_s - a.t_s);
    assert!((rate - 1.25).abs() < 0.125, "climb {rate} m/s");
    // Hold on 0.5.
    stream_for(&link, 0.8, 50.0, &mut sink, |_| Some(level(0.5)));
    let a = emu.status();
    stream_for(&link, 2.0, 50.0, &mut sink, |_| Some(level(0.5)));
    let b = emu.status();
    let drift = b.state[state::Z] - a.state[state::Z];
    assert!(
        drift.abs() < 0.03,
        "drift {drift} m over {} s",
        b.t_s - a.t_s
    );
    // GUID_OPTIONS = 8: the field is thrust.
    link.set_param("GUID_OPTIONS", 8.0).unwrap();
    let mut echoed = false;
    stream_for(&link, 0.3, 50.0, &mut sink, |_| Some(level(0.5)));
    for t in sink.drain(..) {
        if let Telemetry::Param(p) = t {
            echoed |= p.name == "GUID_OPTIONS" && p.value.to_bits() == 8f32.to_bits();
        }
    }
    assert!(echoed, "no PARAM_VALUE echo of the PARAM_SET");
    stream_for(&link, 0.2, 50.0, &mut sink, |_| Some(level(0.55)));
    let a = emu.status();
    stream_for(&link, 0.6, 50.0, &mut sink, |_| Some(level(0.55)));
    let b = emu.status();
    let acc = -(b.state[state::VZ] - a.state[state::VZ]) / (b.t_s - a.t_s);
    let want = 0.1 * Params::default().g;
    assert!(
        (acc - want).abs() < 0.15 * want,
        "a_up {acc} m/s² (want {want})"
    );
    assert_eq!(b.unsupported_setpoints, 0);
}

/// MAV_CMD_NAV_TAKEOFF to 1.5 m (PX4: AMSL, the emulator's barometer altitude; ArduCopter:
/// above home) climbs there and holds; PX4 ends in AUTO.LOITER, ArduCopter stays GUIDED.
fn takeoff_climbs_and_holds(autopilot: Autopilot) {
    let (emu, link) = autopilot_pair(autopilot, CommandProfile::Torque, 50.0, |_| {});
    if autopilot == Autopilot::ArduPilot {
        let guided = quadd_link::set_mode_command(autopilot, FlightMode::Takeoff).unwrap();
        assert!(accepted(&command(&link, guided)));
        // ArduCopter takes off only armed.
        let o = command(&link, VehicleCommand::Takeoff { altitude_m: 1.5 });
        assert!(
            matches!(o, CommandOutcome::Rejected { result: 4, .. }),
            "{o:?}"
        );
    }
    assert!(accepted(&command(&link, VehicleCommand::Arm)));
    assert!(accepted(&command(
        &link,
        VehicleCommand::Takeoff { altitude_m: 1.5 }
    )));
    assert!(
        wait_until(Duration::from_secs(5), || emu.status().state[state::Z]
            < -1.45),
        "{autopilot}: {:?}",
        emu.status()
    );
    std::thread::sleep(Duration::from_millis(1500));
    let _ = drain(&link);
    let mut zs = Vec::new();
    let mut amsl = Vec::new();
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(1) {
        zs.push(emu.status().state[state::Z]);
        for t in drain(&link) {
            if let Telemetry::Altitude(a) = t {
                amsl.push(a.amsl_m);
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let s = emu.status();
    assert!(
        zs.iter().all(|z| (z + 1.5).abs() < 0.05),
        "{autopilot}: {zs:?}"
    );
    let want = if autopilot == Autopilot::Px4 {
        "AUTO.LOITER"
    } else {
        "GUIDED"
    };
    assert_eq!(s.mode_name, want, "{autopilot}: {:?}", s.mode_log);
    if autopilot == Autopilot::Px4 {
        assert!(
            s.mode_log.iter().any(|(_, m)| m == "AUTO.TAKEOFF"),
            "{:?}",
            s.mode_log
        );
    }
    // The reported AMSL altitude (the take-off reference) reads the altitude reached.
    let mean = amsl.iter().sum::<f64>() / amsl.len() as f64;
    assert!(amsl.len() >= 5 && (mean - 1.5).abs() < 0.1, "{amsl:?}");
    assert!(s.state[state::X].abs() < 0.05 && s.state[state::Y].abs() < 0.05);
}

#[test]
fn px4_nav_takeoff_climbs_to_the_amsl_altitude_and_loiters() {
    takeoff_climbs_and_holds(Autopilot::Px4);
}

#[test]
fn arducopter_nav_takeoff_climbs_above_home_and_holds() {
    takeoff_climbs_and_holds(Autopilot::ArduPilot);
}

/// GIVEN an emulated autopilot hovering at 2 m after NAV_TAKEOFF and a pad 0.8 m from the start
/// WHEN it is put in its precision-landing mode and the host streams LANDING_TARGET at 20 Hz
/// from the truth (PX4: the pad in the local NED frame; ArduCopter: the pad from the vehicle in
/// body FRD — what the companion's camera would measure)
/// THEN it touches down within 5 cm of the pad and disarms, having used the targets.
fn precision_landing(autopilot: Autopilot) {
    let (emu, link) = autopilot_pair(autopilot, CommandProfile::LandingTarget, 20.0, |_| {});
    let pad = Vector3::new(0.8 * 0.6, -0.8 * 0.8, 0.0);
    if autopilot == Autopilot::ArduPilot {
        let guided = quadd_link::set_mode_command(autopilot, FlightMode::Takeoff).unwrap();
        assert!(accepted(&command(&link, guided)));
    }
    assert!(accepted(&command(&link, VehicleCommand::Arm)));
    // Default config: start (the local origin) at the world origin, ground at z = 0.
    assert!(accepted(&command(
        &link,
        VehicleCommand::Takeoff { altitude_m: 2.0 }
    )));
    assert!(wait_until(Duration::from_secs(6), || emu.status().state
        [state::Z]
        < -1.9));
    let mode = quadd_link::set_mode_command(autopilot, FlightMode::PrecisionLand).unwrap();
    assert!(accepted(&command(&link, mode)));
    let mut sink = Vec::new();
    let emu_ref = &emu;
    stream_for(&link, 16.0, 20.0, &mut sink, |_| {
        let s = emu_ref.status();
        if !s.armed {
            return None;
        }
        let x = quadd_dynamics::State::from_row_slice(&s.state);
        let p = state::position(&x);
        Some(if autopilot == Autopilot::Px4 {
            Setpoint::LandingTarget {
                position_m: pad,
                frame: LandingTargetFrame::LocalNed,
                target_num: 0,
                valid: true,
            }
        } else {
            let r = quadd_dynamics::kinematics::rotation_matrix(
                x[state::PHI],
                x[state::THETA],
                x[state::PSI],
            );
            Setpoint::LandingTarget {
                position_m: r.transpose() * (pad - p),
                frame: LandingTargetFrame::BodyFrd,
                target_num: 0,
                valid: true,
            }
        })
    });
    let s = emu.status();
    assert!(!s.armed && s.on_ground, "{autopilot}: {:?}", s.mode_log);
    let td = s.last_touchdown.unwrap();
    let miss =
        ((td.position_ned_m[0] - pad.x).powi(2) + (td.position_ned_m[1] - pad.y).powi(2)).sqrt();
    assert!(miss < 0.05, "{autopilot}: {miss} m from the pad: {td:?}");
    assert!(s.landing_targets_used > 40, "{s:?}");
    assert!(s.landing_targets_used <= s.landing_targets_received);
}

#[test]
fn px4_precision_lands_on_a_local_ned_landing_target() {
    precision_landing(Autopilot::Px4);
}

#[test]
fn arducopter_precision_lands_on_a_body_frd_landing_target() {
    precision_landing(Autopilot::ArduPilot);
}

/// SET_MESSAGE_INTERVAL changes the measured rate: ATTITUDE (100 Hz by default) at 20 Hz, then
/// off, then back to its default with 0; an unknown stream is UNSUPPORTED.
#[test]
fn set_message_interval_changes_the_measured_rate() {
    for autopilot in [Autopilot::Generic, Autopilot::Px4] {
        let (_emu, link) = autopilot_pair(autopilot, CommandProfile::Torque, 50.0, |_| {});
        let count = |link: &Link| {
            let _ = drain(link);
            std::thread::sleep(Duration::from_secs(1));
            drain(link)
                .iter()
                .filter(|t| matches!(t, Telemetry::Attitude(_)))
                .count()
        };
        let att = |interval_us| VehicleCommand::SetMessageInterval {
            message_id: 30,
            interval_us,
        };
        assert!(accepted(&command(&link, att(50_000.0))));
        let n = count(&link);
        assert!((17..=23).contains(&n), "{autopilot}: {n} ATTITUDE at 20 Hz");
        assert!(accepted(&command(&link, att(-1.0))));
        let n = count(&link);
        assert!(n <= 1, "{autopilot}: {n} ATTITUDE after disabling");
        assert!(accepted(&command(&link, att(0.0))));
        let n = count(&link);
        assert!(
            (85..=110).contains(&n),
            "{autopilot}: {n} ATTITUDE at the default"
        );
        let o = command(
            &link,
            VehicleCommand::SetMessageInterval {
                message_id: 74,
                interval_us: 1e5,
            },
        );
        assert!(
            matches!(o, CommandOutcome::Rejected { result: 3, .. }),
            "{o:?}"
        );
    }
}
