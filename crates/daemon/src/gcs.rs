//! `--gcs udp:HOST:PORT`: MAVLink 2 to a ground station (QGroundControl, MAVProxy, pymavlink)
//! over UDP, from the tick, without ever blocking it.
//!
//! [`GcsStream::open`] binds a non-blocking UDP socket (an ephemeral port on all interfaces) and
//! connects it to the station. [`GcsStream::on_tick`] is called once per tick with the time
//! and the estimate; it sends, each on its own schedule:
//!
//! | message | rate (default) | content |
//! | --- | --- | --- |
//! | HEARTBEAT | 1 Hz | [`Identity::OnboardController`]: `MAV_TYPE_ONBOARD_CONTROLLER`, `MAV_AUTOPILOT_INVALID`, component 191 (`MAV_COMP_ID_ONBOARD_COMPUTER`); or [`Identity::Vehicle`] (a quadrotor with `MAV_AUTOPILOT_GENERIC`, component 1) for `--sim`, where no autopilot sends its own heartbeat; `base_mode` has the armed flag, `system_status` ACTIVE/STANDBY/CRITICAL |
//! | ATTITUDE | 20 Hz | φ θ ψ [rad], body rates p q r [rad/s] (FRD) |
//! | LOCAL_POSITION_NED | 20 Hz | x y z [m], vx vy vz [m/s] (NED) |
//! | SYS_STATUS | 1 Hz | IMU, magnetometer, barometer, vision present/enabled and their health; `load` = compute / period [‰]; battery unknown; `drop_rate_comm` = this stream's drops [c%] |
//! | LANDING_TARGET | 10 Hz while a marker is seen | the marker in `MAV_FRAME_LOCAL_NED` (x y z = vehicle position + marker offset), `distance`, `angle_x`/`angle_y` = atan2 of the body-frame offset's right/forward component over its down component, `position_valid` |
//!
//! The schedules are staggered (heartbeat at 15 ms past the second, status at 40 ms, position
//! half a period after attitude, target at 10 ms), so at 200 Hz a tick sends at most one
//! message. `time_boot_ms`/`time_usec` are the tick time `t` since start. A send the socket refuses
//! (`WouldBlock`: the kernel buffer is full) drops that message and counts it
//! ([`GcsStats::dropped`]); other send errors (e.g. ICMP port unreachable reported on a
//! connected socket while no station listens) are counted in [`GcsStats::errors`] and the
//! stream carries on. `on_tick` allocates nothing: messages are built on the stack, encoded
//! into the [`Encoder`]'s buffer and sent with one `send` each.
//!
//! # Where it runs
//!
//! `--sim --realtime` and `--hardware` give the stream to the daemon's observer
//! (`vision_run::DaemonObserver::with_gcs`), which calls [`GcsStream::on_tick`] after the
//! stack's step. `--sim` uses [`Identity::Vehicle`], so QGroundControl shows a vehicle.
//! `--hardware` uses [`Identity::OnboardController`] with the vehicle's system id, and
//! forwards the vehicle's own frames too: a [`GcsForwarder`] (a clone of the socket, made
//! with [`GcsStream::forwarder`]) runs on the link's I/O thread (`quadd_link::Taps::forward`)
//! and sends each valid frame read from the vehicle unchanged, one datagram per frame, with
//! the same drop-and-count rule; its counters show in [`GcsStream::stats`]
//! (`forwarded`, `forward_dropped`, `forward_errors`).

use std::io::ErrorKind;
use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use quadd_dynamics::kinematics::rotation_matrix;
use quadd_link::dialect::{
    ATTITUDE_DATA, HEARTBEAT_DATA, LANDING_TARGET_DATA, LOCAL_POSITION_NED_DATA, LandingTargetType,
    MavAutopilot, MavBool, MavFrame, MavModeFlag, MavState, MavSysStatusSensor, MavType,
    SYS_STATUS_DATA,
};
use quadd_link::{Encoder, MavMessage};

/// A `--gcs` failure (exit 2: a bad address).
#[derive(Debug, thiserror::Error)]
pub enum GcsError {
    /// The value is not `udp:HOST:PORT`.
    #[error("--gcs {0}: expected udp:HOST:PORT (e.g. udp:127.0.0.1:14550)")]
    Spec(String),
    /// The host does not resolve or the socket cannot be set up.
    #[error("--gcs {spec}: {source}")]
    Socket {
        /// The value given.
        spec: String,
        /// The cause.
        source: std::io::Error,
    },
}

/// What the heartbeat says we are.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Identity {
    /// A companion computer next to an autopilot (`--hardware`).
    OnboardController,
    /// The vehicle itself (`--sim`: there is no autopilot to send a heartbeat).
    Vehicle,
}

/// Settings of the stream.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GcsConfig {
    /// Heartbeat identity.
    pub identity: Identity,
    /// MAVLink system id (the vehicle's).
    pub system_id: u8,
    /// HEARTBEAT and SYS_STATUS rate [Hz].
    pub heartbeat_hz: f64,
    /// ATTITUDE and LOCAL_POSITION_NED rate [Hz].
    pub state_hz: f64,
    /// LANDING_TARGET rate while a marker is seen [Hz].
    pub landing_target_hz: f64,
}

impl Default for GcsConfig {
    fn default() -> Self {
        Self {
            identity: Identity::OnboardController,
            system_id: 1,
            heartbeat_hz: 1.0,
            state_hz: 20.0,
            landing_target_hz: 10.0,
        }
    }
}

/// What the stack reports besides the estimate, once per tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GcsStatus {
    /// Motors armed.
    pub armed: bool,
    /// Control mode (1 or 2), sent as HEARTBEAT `custom_mode`.
    pub mode: u32,
    /// A failsafe is active (`system_status` CRITICAL).
    pub failsafe: bool,
    /// The estimator health monitor's verdict.
    pub estimator_healthy: bool,
    /// The tick's compute time over its period [-].
    pub compute_fraction: f64,
    /// The marker relative to the vehicle, NED [m], when it is seen this tick.
    pub marker_ned_m: Option<[f64; 3]>,
}

/// What the stream sent.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct GcsStats {
    /// Messages sent.
    pub sent: u64,
    /// Messages dropped because the socket buffer was full.
    pub dropped: u64,
    /// Messages lost to other send errors (no station listening, network down).
    pub errors: u64,
    /// Vehicle frames forwarded by the [`GcsForwarder`] (hardware mode).
    pub forwarded: u64,
    /// Vehicle frames the forwarder dropped because the socket buffer was full.
    pub forward_dropped: u64,
    /// Vehicle frames the forwarder lost to other send errors.
    pub forward_errors: u64,
}

impl GcsStats {
    /// A warning for stderr when messages to the ground station were lost (the summary's
    /// `gcs` counts them too); `None` when every message went out.
    pub fn warning(&self) -> Option<String> {
        let lost = self.dropped + self.errors + self.forward_dropped + self.forward_errors;
        (lost > 0).then(|| {
            format!(
                "quadd: warning: --gcs: {lost} message(s) to the ground station were not sent \
                 ({} of {} stream messages failed, {} dropped on a full buffer; {} forwarded \
                 vehicle frames lost): is a station listening?",
                self.errors,
                self.sent,
                self.dropped,
                self.forward_dropped + self.forward_errors
            )
        })
    }
}

/// Counters of a [`GcsForwarder`], shared with its [`GcsStream`].
#[derive(Debug, Default)]
struct ForwardCounters {
    sent: AtomicU64,
    dropped: AtomicU64,
    errors: AtomicU64,
}

/// Sends the vehicle's own frames to the station, from another thread than the tick (the
/// link's I/O thread). Never blocks: a full socket drops the frame and counts it. Clones
/// share the socket and the counters.
#[derive(Debug, Clone)]
pub struct GcsForwarder {
    socket: Arc<UdpSocket>,
    counters: Arc<ForwardCounters>,
}

/// What a [`GcsForwarder`] (and its clones) did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ForwardStats {
    /// Frames sent.
    pub sent: u64,
    /// Frames dropped because the socket buffer was full.
    pub dropped: u64,
    /// Frames lost to other send errors.
    pub errors: u64,
}

impl GcsForwarder {
    /// The counters so far.
    pub fn stats(&self) -> ForwardStats {
        let c = &self.counters;
        ForwardStats {
            sent: c.sent.load(Ordering::Relaxed),
            dropped: c.dropped.load(Ordering::Relaxed),
            errors: c.errors.load(Ordering::Relaxed),
        }
    }

    /// Forwards one raw frame as received from the vehicle, unchanged, as one datagram.
    pub fn forward(&self, frame: &[u8]) {
        let c = &self.counters;
        match self.socket.send(frame) {
            Ok(_) => c.sent.fetch_add(1, Ordering::Relaxed),
            Err(e) if e.kind() == ErrorKind::WouldBlock => {
                c.dropped.fetch_add(1, Ordering::Relaxed)
            }
            Err(_) => c.errors.fetch_add(1, Ordering::Relaxed),
        };
    }
}

/// Parses `udp:HOST:PORT` (HOST may be a name, an IPv4 address or `[IPv6]`).
pub fn parse_spec(spec: &str) -> Result<SocketAddr, GcsError> {
    let rest = spec
        .strip_prefix("udp:")
        .ok_or_else(|| GcsError::Spec(spec.into()))?;
    if !rest.contains(':') {
        return Err(GcsError::Spec(spec.into()));
    }
    let mut addrs = rest.to_socket_addrs().map_err(|source| GcsError::Socket {
        spec: spec.into(),
        source,
    })?;
    let addr = addrs.next().ok_or_else(|| GcsError::Spec(spec.into()))?;
    // Port 0 is no station's port: every send would fail.
    if addr.port() == 0 {
        return Err(GcsError::Spec(format!(
            "{spec} (port 0 is not a destination)"
        )));
    }
    Ok(addr)
}

/// The next due time of a schedule of `hz` after `t` [s].
#[derive(Debug, Clone, Copy)]
struct Every {
    period: f64,
    next: f64,
}

impl Every {
    /// `hz` [Hz], first due at `offset` [s].
    fn new(hz: f64, offset: f64) -> Self {
        Self {
            period: if hz > 0.0 { 1.0 / hz } else { f64::INFINITY },
            next: offset,
        }
    }

    /// Whether a message is due at `t`; advances the schedule (no burst after a gap).
    fn due(&mut self, t: f64) -> bool {
        if t + 1e-9 < self.next {
            return false;
        }
        self.next += self.period;
        if self.next <= t {
            self.next = t + self.period;
        }
        true
    }
}

/// The ground-station stream.
#[derive(Debug)]
pub struct GcsStream {
    socket: UdpSocket,
    peer: SocketAddr,
    config: GcsConfig,
    encoder: Encoder,
    heartbeat: Every,
    status: Every,
    attitude: Every,
    position: Every,
    target: Every,
    stats: GcsStats,
    /// The counters of the forwarder, once one was made.
    forwarded: Option<Arc<ForwardCounters>>,
}

impl GcsStream {
    /// Opens the stream to `spec` (`udp:HOST:PORT`).
    pub fn open(spec: &str, config: GcsConfig) -> Result<Self, GcsError> {
        let peer = parse_spec(spec)?;
        let sock_err = |source| GcsError::Socket {
            spec: spec.into(),
            source,
        };
        let bind: SocketAddr = if peer.is_ipv4() {
            SocketAddr::from(([0, 0, 0, 0], 0))
        } else {
            SocketAddr::from(([0u16; 8], 0))
        };
        let socket = UdpSocket::bind(bind).map_err(sock_err)?;
        socket.connect(peer).map_err(sock_err)?;
        socket.set_nonblocking(true).map_err(sock_err)?;
        let component = match config.identity {
            Identity::OnboardController => 191,
            Identity::Vehicle => 1,
        };
        Ok(Self {
            socket,
            peer,
            encoder: Encoder::new(config.system_id, component, None),
            // Staggered (offsets on different 5 ms ticks at the default rates) so a tick sends
            // one message, not five: the cost per tick is one `send`.
            heartbeat: Every::new(config.heartbeat_hz, 0.015),
            status: Every::new(config.heartbeat_hz, 0.040),
            attitude: Every::new(config.state_hz, 0.0),
            position: Every::new(config.state_hz, 0.5 / config.state_hz.max(1e-9)),
            target: Every::new(config.landing_target_hz, 0.010),
            config,
            stats: GcsStats::default(),
            forwarded: None,
        })
    }

    /// A forwarder of the vehicle's frames to the same station, over a clone of this
    /// stream's socket (hardware mode; see the [module docs](self)).
    pub fn forwarder(&mut self) -> Result<GcsForwarder, GcsError> {
        let socket = self.socket.try_clone().map_err(|source| GcsError::Socket {
            spec: format!("udp:{}", self.peer),
            source,
        })?;
        let counters = Arc::clone(self.forwarded.get_or_insert_with(Arc::default));
        Ok(GcsForwarder {
            socket: Arc::new(socket),
            counters,
        })
    }

    /// The station's address.
    pub fn peer(&self) -> SocketAddr {
        self.peer
    }

    /// What was sent so far (the forwarder's frames included, in their own counters).
    pub fn stats(&self) -> GcsStats {
        let mut s = self.stats;
        if let Some(c) = &self.forwarded {
            s.forwarded = c.sent.load(Ordering::Relaxed);
            s.forward_dropped = c.dropped.load(Ordering::Relaxed);
            s.forward_errors = c.errors.load(Ordering::Relaxed);
        }
        s
    }

    fn send(&mut self, m: &MavMessage) {
        let bytes = self.encoder.encode(m);
        match self.socket.send(bytes) {
            Ok(_) => self.stats.sent += 1,
            Err(e) if e.kind() == ErrorKind::WouldBlock => self.stats.dropped += 1,
            Err(_) => self.stats.errors += 1,
        }
    }

    /// One tick at `t` [s since start] with the estimate `x` (pinned state order): sends what
    /// is due. Never blocks, never allocates.
    pub fn on_tick(&mut self, t: f64, x: &[f64; 12], status: &GcsStatus) {
        let ms = (t.max(0.0) * 1e3) as u32;
        if self.heartbeat.due(t) {
            self.send(&self.heartbeat_message(status));
        }
        if self.status.due(t) {
            self.send(&sys_status(status, self.stats));
        }
        if self.attitude.due(t) {
            self.send(&MavMessage::ATTITUDE(ATTITUDE_DATA {
                time_boot_ms: ms,
                roll: x[6] as f32,
                pitch: x[7] as f32,
                yaw: x[8] as f32,
                rollspeed: x[9] as f32,
                pitchspeed: x[10] as f32,
                yawspeed: x[11] as f32,
            }));
        }
        if self.position.due(t) {
            self.send(&MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms: ms,
                x: x[0] as f32,
                y: x[1] as f32,
                z: x[2] as f32,
                vx: x[3] as f32,
                vy: x[4] as f32,
                vz: x[5] as f32,
            }));
        }
        if let Some(r) = status.marker_ned_m
            && self.target.due(t)
        {
            self.send(&landing_target(t, x, r));
        }
    }

    fn heartbeat_message(&self, s: &GcsStatus) -> MavMessage {
        let (mavtype, autopilot) = match self.config.identity {
            Identity::OnboardController => (
                MavType::MAV_TYPE_ONBOARD_CONTROLLER,
                MavAutopilot::MAV_AUTOPILOT_INVALID,
            ),
            Identity::Vehicle => (
                MavType::MAV_TYPE_QUADROTOR,
                MavAutopilot::MAV_AUTOPILOT_GENERIC,
            ),
        };
        let mut base_mode = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
        if s.armed {
            base_mode |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
        }
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: s.mode,
            mavtype,
            autopilot,
            base_mode,
            system_status: if s.failsafe {
                MavState::MAV_STATE_CRITICAL
            } else if s.armed {
                MavState::MAV_STATE_ACTIVE
            } else {
                MavState::MAV_STATE_STANDBY
            },
            mavlink_version: 3,
        })
    }
}

fn sys_status(s: &GcsStatus, stats: GcsStats) -> MavMessage {
    let sensors = MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_GYRO
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_ACCEL
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_MAG
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_VISION_POSITION;
    let health = if s.estimator_healthy {
        sensors
    } else {
        MavSysStatusSensor::empty()
    };
    let attempts = stats.sent + stats.dropped + stats.errors;
    let drop_rate = ((stats.dropped + stats.errors) * 10_000)
        .checked_div(attempts)
        .map_or(0, |r| r as u16);
    MavMessage::SYS_STATUS(SYS_STATUS_DATA {
        onboard_control_sensors_present: sensors,
        onboard_control_sensors_enabled: sensors,
        onboard_control_sensors_health: health,
        load: (s.compute_fraction.clamp(0.0, 1.0) * 1000.0) as u16,
        voltage_battery: u16::MAX,
        current_battery: -1,
        battery_remaining: -1,
        drop_rate_comm: drop_rate,
        ..Default::default()
    })
}

/// LANDING_TARGET of the marker at `r` (NED, relative to the vehicle) seen from state `x`.
fn landing_target(t: f64, x: &[f64; 12], r: [f64; 3]) -> MavMessage {
    // Body FRD offset: Rᵀ r (R rotates body vectors into NED, eq. 6).
    let rot = rotation_matrix(x[6], x[7], x[8]);
    let rb = rot.transpose() * nalgebra::Vector3::new(r[0], r[1], r[2]);
    let distance = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
    MavMessage::LANDING_TARGET(LANDING_TARGET_DATA {
        time_usec: (t.max(0.0) * 1e6) as u64,
        target_num: 0,
        frame: MavFrame::MAV_FRAME_LOCAL_NED,
        angle_x: rb[1].atan2(rb[2]) as f32,
        angle_y: rb[0].atan2(rb[2]) as f32,
        distance: distance as f32,
        size_x: 0.0,
        size_y: 0.0,
        x: (x[0] + r[0]) as f32,
        y: (x[1] + r[1]) as f32,
        z: (x[2] + r[2]) as f32,
        q: [1.0, 0.0, 0.0, 0.0],
        mavtype: LandingTargetType::LANDING_TARGET_TYPE_VISION_FIDUCIAL,
        position_valid: MavBool::MAV_BOOL_TRUE,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use quadd_link::Decoder;
    use std::time::Duration;

    #[test]
    fn specs_parse_and_bad_ones_are_refused() {
        assert_eq!(
            parse_spec("udp:127.0.0.1:14550").unwrap(),
            "127.0.0.1:14550".parse().unwrap()
        );
        assert!(parse_spec("udp:[::1]:14550").unwrap().is_ipv6());
        for bad in [
            "tcp:127.0.0.1:1",
            "udp:127.0.0.1",
            "127.0.0.1:14550",
            "udp:",
        ] {
            assert!(parse_spec(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn rates_follow_the_schedule_and_messages_decode() {
        // GIVEN a station socket on 127.0.0.1 and a stream to it, 10 s of 200 Hz ticks with
        // the marker seen for the second half
        let station = UdpSocket::bind("127.0.0.1:0").unwrap();
        station
            .set_read_timeout(Some(Duration::from_millis(200)))
            .unwrap();
        let spec = format!("udp:{}", station.local_addr().unwrap());
        let mut g = GcsStream::open(&spec, GcsConfig::default()).unwrap();
        let mut dec = Decoder::default();
        let mut counts = std::collections::BTreeMap::<&str, u64>::new();
        let mut last_target = None;
        let x = [
            0.5, -0.2, -1.5, 0.0, 0.0, 0.1, 0.02, -0.01, 0.3, 0.0, 0.0, 0.0,
        ];
        let mut buf = [0u8; 2048];
        for k in 0..2000 {
            let t = f64::from(k) * 0.005;
            let status = GcsStatus {
                armed: true,
                mode: 2,
                estimator_healthy: true,
                compute_fraction: 0.01,
                marker_ned_m: (t >= 5.0).then_some([0.1, 0.2, 1.5]),
                ..GcsStatus::default()
            };
            g.on_tick(t, &x, &status);
            station.set_nonblocking(true).unwrap();
            while let Ok(n) = station.recv(&mut buf) {
                dec.push(&buf[..n]);
                while let Some(f) = dec.next_frame() {
                    let name = match &f.message {
                        MavMessage::HEARTBEAT(h) => {
                            assert_eq!(h.mavtype, MavType::MAV_TYPE_ONBOARD_CONTROLLER);
                            assert_eq!((f.system_id, f.component_id), (1, 191));
                            "HEARTBEAT"
                        }
                        MavMessage::ATTITUDE(a) => {
                            assert_eq!(a.yaw, 0.3);
                            "ATTITUDE"
                        }
                        MavMessage::LOCAL_POSITION_NED(p) => {
                            assert_eq!(p.z, -1.5);
                            "LOCAL_POSITION_NED"
                        }
                        MavMessage::SYS_STATUS(_) => "SYS_STATUS",
                        MavMessage::LANDING_TARGET(l) => {
                            last_target = Some(l.clone());
                            "LANDING_TARGET"
                        }
                        _ => "other",
                    };
                    *counts.entry(name).or_default() += 1;
                }
            }
        }
        // THEN 1 Hz heartbeat and status, 20 Hz state, 10 Hz target over its 5 s, nothing lost
        assert_eq!(counts["HEARTBEAT"], 10);
        assert_eq!(counts["SYS_STATUS"], 10);
        assert_eq!(counts["ATTITUDE"], 200);
        assert_eq!(counts["LOCAL_POSITION_NED"], 200);
        assert_eq!(counts["LANDING_TARGET"], 50);
        assert_eq!(g.stats().sent, 470);
        assert_eq!(g.stats().dropped + g.stats().errors, 0);
        // and the target sits at vehicle + offset in NED, at the offset's distance.
        let l = last_target.unwrap();
        assert_eq!((l.x, l.y, l.z), (0.6, 0.0, 0.0));
        assert!((f64::from(l.distance) - (0.01f64 + 0.04 + 2.25).sqrt()).abs() < 1e-6);
    }
}
