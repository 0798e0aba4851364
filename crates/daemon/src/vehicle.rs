//! The real-vehicle side of `quadd`: `quadd --hardware DEVICE` (flying a vehicle over MAVLink).
//! The emulated vehicle it can fly, `quadd emulate --pty`, is [`crate::emulate`].
//!
//! # Hardware mode
//!
//! Always real time (absolute 200 Hz deadlines). Per tick, in the executor's stage order:
//!
//! 1. **telemetry in** — drain the link's queue (never blocks): ATTITUDE (φ θ ψ, p q r),
//!    LOCAL_POSITION_NED (position, velocity), IMU;
//! 2. **vision** (with `--camera`) — take the newest processed frame from the camera's
//!    mailbox without waiting ([`crate::camera`]: capture, gray conversion and ArUco detection
//!    run on the capture thread, because a full-frame detection would take up to half of the
//!    5 ms period) and write it to `/vision/marker` (capture time, id, visible, marker relative
//!    to the vehicle in NED [m], reprojection error); a fix steers the hover setpoint (below).
//!    The tick shares its attitude with the detector through a `try_lock` ring. Frames that
//!    arrive before the first complete telemetry are superseded unread. Without `--camera`
//!    `/vision/marker` is not written;
//! 3. **estimator** — the latest telemetry assembled into the pinned 12-state (the vehicle's
//!    own estimates, held between messages); the controller starts once both have arrived;
//! 4. **supervisor / controller** — the *flight* profile (`quadd_controller::profile::
//!    flight_config`: discrete-stable gains, rotor-limited guards, mode 2 when converged)
//!    regulating to `mission.hover_height_m` above the start point;
//! 5. **allocation** — priority allocation to the rotor limits; the realizable wrench is sent;
//! 6. **link out** — a torque setpoint (SET_ACTUATOR_CONTROL_TARGET via the link's
//!    normalization), queued without blocking.
//!
//! A loop that falls a whole period behind skips the missed releases (no burst of catch-up
//! commands) and reports how many. The vehicle is armed at start. SIGINT/SIGTERM starts a descent at `mission.descent_rate_m_s`
//! and disarms on the ground (or after 20 s). **Failsafe:** when the link is lost (no
//! telemetry for `failsafe.link_lost_after_s`) the daemon stops commanding — the vehicle's own
//! command timeout takes over — logs `failsafe_link_lost` and exits 1.
//!
//! # Following the marker (`--camera`)
//!
//! Each accepted fix gives the marker's position in the vehicle's local NED frame: the
//! vehicle position at the capture time plus the relative offset. [`MarkerFollow`] rejects a
//! fix further than `vision.fix_gate_m` from its filtered marker position (unless three in a
//! row agree with each other: the marker really is elsewhere), low-passes the accepted ones
//! (time constant 0.2 s) and moves the hover setpoint's x, y towards it at no more than
//! `vision.follow_speed_m_s`, so one bad fix cannot yank the vehicle. The altitude setpoint
//! stays `mission.hover_height_m` above the start.
//!
//! **Marker lost.** With no accepted fix for `failsafe.marker_lost_after_s` (counted from the
//! last fix or, before the first, from reaching the hover height) the setpoint stops
//! following and the vehicle holds position and altitude (`marker_lost`); a new fix resumes
//! following (`marker_acquired`). Lost for `failsafe.marker_lost_land_after_s`: land in place
//! at `mission.descent_rate_m_s` (`failsafe_marker_lost`), disarm on the ground and exit 1.
//! A camera that stops (end of the file, device gone) logs `camera_stopped` and the same
//! rules take over; the loop never waits for the camera.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::{Duration, Instant};

use nalgebra::{Vector2, Vector3};
use quadd_controller::profile::{FlightDesign, flight_config, flight_params};
use quadd_controller::{Controller, Setpoint};
use quadd_link::telemetry::Telemetry;
use quadd_link::{CommandOutcome, VehicleCommand};
use quadd_link::{Link, LinkConfig, LinkState, Normalization};

use crate::camera::{Camera, CameraOptions, CameraSource, SampleRing};
use crate::clock::{Clock, RealtimeClock, monotonic_ns, realtime_setup};
use crate::config::Config;
use crate::executor::{LoopStats, RunOutcome, StopReason};
use crate::ipc::{self, Publishers};
use crate::recorder::{Recorder, RecorderConfig};
use crate::run::{DaemonError, Outcome};
use crate::stats::{Histogram, Percentiles};
use crate::topics::{
    CommandSample, Event, EventKind, ImuPayload, MarkerSample, StateSample, TickRecord,
    TimingSample,
};

/// The latest telemetry, assembled into the pinned state.
#[derive(Debug, Clone, Copy, Default)]
struct TelemetryEstimate {
    attitude: Option<(Vector3<f64>, Vector3<f64>)>,
    position: Option<(Vector3<f64>, Vector3<f64>)>,
    imu: Option<ImuPayload>,
}

impl TelemetryEstimate {
    fn update(&mut self, t: &Telemetry, tick_t: f64) {
        match t {
            Telemetry::Attitude(a) => self.attitude = Some((a.euler_rad, a.body_rate_rad_s)),
            Telemetry::LocalPosition(p) => {
                self.position = Some((p.position_ned_m, p.velocity_ned_m_s));
            }
            Telemetry::Imu(i) => {
                self.imu = Some(ImuPayload {
                    t: tick_t,
                    gyro: i.gyro_rad_s.into(),
                    accel: i.accel_m_s2.into(),
                    mag: i.mag_gauss.into(),
                });
            }
            _ => {}
        }
    }

    fn state(&self) -> Option<[f64; 12]> {
        let ((xi, w), (p, v)) = (self.attitude?, self.position?);
        Some([
            p.x, p.y, p.z, v.x, v.y, v.z, xi.x, xi.y, xi.z, w.x, w.y, w.z,
        ])
    }
}

/// Time constant of the low-pass on accepted marker fixes [s].
const FIX_FILTER_S: f64 = 0.2;
/// Consecutive gated-out fixes that agree with each other (within the gate) after which the
/// marker estimate jumps to them.
const REACQUIRE_FIXES: u32 = 3;

/// The hover setpoint over the marker (see the module docs): gate, low-pass, rate limit.
/// Positions are x, y in the vehicle's local NED frame [m]; times in seconds since the start.
#[derive(Debug, Clone)]
pub struct MarkerFollow {
    gate_m: f64,
    speed_m_s: f64,
    /// Filtered marker position.
    estimate: Option<Vector2<f64>>,
    /// Capture time of the last accepted fix.
    last_fix_t: Option<f64>,
    /// The first of the current run of gated-out fixes, and the run's length.
    outlier: Option<(Vector2<f64>, u32)>,
    /// The x, y setpoint.
    setpoint: Vector2<f64>,
    last_step_t: Option<f64>,
    /// Fixes accepted / rejected by the gate.
    pub accepted: u64,
    /// See `accepted`.
    pub rejected: u64,
}

impl MarkerFollow {
    /// Starts with the setpoint at `start` [m]; `gate_m` [m], `speed_m_s` [m/s].
    pub fn new(start: Vector2<f64>, gate_m: f64, speed_m_s: f64) -> Self {
        Self {
            gate_m,
            speed_m_s,
            estimate: None,
            last_fix_t: None,
            outlier: None,
            setpoint: start,
            last_step_t: None,
            accepted: 0,
            rejected: 0,
        }
    }

    /// A fix: the marker at `marker` [m], captured at `t_capture` [s]. Returns whether it was
    /// accepted. Non-finite fixes are rejected.
    pub fn fix(&mut self, t_capture: f64, marker: Vector2<f64>) -> bool {
        if !(t_capture.is_finite() && marker.iter().all(|v| v.is_finite())) {
            self.rejected += 1;
            return false;
        }
        let accepted = match self.estimate {
            None => {
                self.estimate = Some(marker);
                true
            }
            Some(e) if (marker - e).norm() <= self.gate_m => {
                let dt = self
                    .last_fix_t
                    .map_or(0.0, |l| (t_capture - l).clamp(0.0, 1.0));
                let a = 1.0 - (-dt / FIX_FILTER_S).exp();
                self.estimate = Some(e + a * (marker - e));
                self.outlier = None;
                true
            }
            Some(_) => {
                let run = match self.outlier {
                    Some((first, n)) if (marker - first).norm() <= self.gate_m => n + 1,
                    _ => {
                        self.outlier = Some((marker, 1));
                        1
                    }
                };
                if let Some(o) = self.outlier.as_mut() {
                    o.1 = run;
                }
                if run >= REACQUIRE_FIXES {
                    self.estimate = Some(marker);
                    self.outlier = None;
                    true
                } else {
                    false
                }
            }
        };
        if accepted {
            self.accepted += 1;
            self.last_fix_t = Some(t_capture);
        } else {
            self.rejected += 1;
        }
        accepted
    }

    /// Capture time of the last accepted fix [s].
    pub fn last_fix_t(&self) -> Option<f64> {
        self.last_fix_t
    }

    /// The filtered marker position [m], once a fix was accepted.
    pub fn marker(&self) -> Option<Vector2<f64>> {
        self.estimate
    }

    /// Advances to `t` [s]: when `follow`, the setpoint moves towards the marker estimate by
    /// at most `speed_m_s · dt`; otherwise it holds. Returns the x, y setpoint [m].
    pub fn step(&mut self, t: f64, follow: bool) -> Vector2<f64> {
        let dt = self.last_step_t.map_or(0.0, |l| (t - l).max(0.0));
        self.last_step_t = Some(t);
        if let (true, Some(e)) = (follow, self.estimate) {
            let d = e - self.setpoint;
            let max = self.speed_m_s * dt;
            let n = d.norm();
            self.setpoint += if n > max { d * (max / n) } else { d };
        }
        self.setpoint
    }
}

/// Why the vehicle is descending.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Descent {
    /// SIGINT/SIGTERM.
    Stop,
    /// The marker-lost failsafe.
    MarkerLost,
}

/// Loads the calibration and opens `--camera arg` (before the loop thread turns real time).
fn open_camera(config: &Config, arg: &str) -> Result<Camera, DaemonError> {
    let source = CameraSource::parse(arg)?;
    let file = &config.vision.calibration_file;
    if file.is_empty() {
        return Err(DaemonError::Usage(format!(
            "--camera {arg} needs the camera's calibration: set `vision.calibration_file` in \
             the configuration or pass --calibration FILE.yaml (`quadd calibrate` writes one)"
        )));
    }
    let intrinsics = quadd_vision::camera::Intrinsics::load_yaml(file)
        .map_err(|e| DaemonError::Usage(format!("`vision.calibration_file`: {e}")))?;
    Ok(Camera::open(
        &source,
        &CameraOptions {
            intrinsics,
            calibration_file: file.clone(),
            marker_id: config.vision.marker_id,
            marker_size_m: config.vision.marker_size_m,
            fallback_rate_hz: config.vision.camera_rate_hz,
        },
    )?)
}

/// `quadd --hardware DEVICE [--camera DEVICE|FILE]`.
pub fn hardware(
    config: &Config,
    camera_arg: Option<&str>,
    summary_path: Option<&Path>,
) -> Result<Outcome, DaemonError> {
    let instance = config.loop_.instance.as_str();
    ipc::quiet_logs();
    let (_, alive) = ipc::cleanup_and_check(instance)?;
    if alive {
        return Err(DaemonError::Usage(format!(
            "a quadd with instance `{instance}` is already running; pick another with --instance"
        )));
    }
    let design = FlightDesign {
        sample_period_s: config.loop_.period_s(),
        ..FlightDesign::default()
    };
    let params = flight_params(&config.vehicle, &design);
    let (controller_config, _) = flight_config(&params, &design)
        .map_err(|e| DaemonError::Usage(format!("flight profile: {e}")))?;
    let mut controller = Controller::new(&controller_config, &params)
        .map_err(|e| DaemonError::Usage(format!("flight profile: {e}")))?;
    // The camera first: a bad camera is refused before the vehicle is touched, and its thread
    // is spawned before this thread asks for SCHED_FIFO and a CPU (threads inherit both).
    let mut camera = camera_arg.map(|a| open_camera(config, a)).transpose()?;

    let epoch = Instant::now();
    let mut link_config = LinkConfig {
        device: config.link.device.clone().into(),
        baud: config.link.baud,
        command_rate_hz: f64::from(config.loop_.rate_hz),
        normalization: Normalization::from_params(&config.vehicle),
        ..LinkConfig::default()
    };
    link_config.health.lost_after_s = config.failsafe.link_lost_after_s;
    let link = Link::open(link_config, epoch)
        .map_err(|e| DaemonError::Usage(format!("link to {}: {e}", config.link.device)))?;

    let publishers = Publishers::new(ipc::create_node(instance)?, instance)?;
    crate::signals::install().map_err(|source| DaemonError::Io {
        what: "installing the SIGINT/SIGTERM handler".into(),
        source,
    })?;
    let path = crate::run::log_path(config, "hardware");
    let mut metadata = BTreeMap::new();
    metadata.insert("version".into(), env!("CARGO_PKG_VERSION").into());
    metadata.insert("scenario".into(), "hardware".into());
    metadata.insert("device".into(), config.link.device.clone());
    metadata.insert("profile".into(), "flight".into());
    if let Some(c) = &camera {
        let i = c.info();
        metadata.insert(
            "camera".into(),
            format!(
                "{} {} ({}, {}x{} px, {:.1} Hz)",
                i.source.kind(),
                i.source.path().display(),
                i.backend,
                i.width,
                i.height,
                i.rate_hz
            ),
        );
    }
    metadata.insert("config".into(), config.to_documented_toml());
    let recorder = Recorder::start(&RecorderConfig {
        path: path.clone(),
        chunk_size_bytes: config.log.chunk_size_bytes,
        zstd_level: config.log.zstd_level,
        queue_capacity: config.log.queue_capacity_ticks as usize,
        drop_when_full: true,
        metadata,
    })?;
    let l = &config.loop_;
    let report = realtime_setup(l.realtime_priority, l.lock_memory, l.cpu);
    if !report.refused.is_empty() {
        eprintln!(
            "quadd: warning: real-time setup refused: {}; running with normal scheduling",
            report.refused.join(", ")
        );
    }
    // Wait (up to 5 s) for the vehicle before arming.
    let wait_until = Instant::now() + Duration::from_secs(5);
    while link.state() != LinkState::Up {
        if Instant::now() > wait_until || crate::signals::stop_requested().is_some() {
            let _ = recorder.finish();
            return Err(DaemonError::Usage(format!(
                "no telemetry from the vehicle on {} within 5 s",
                config.link.device
            )));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let _ = link.send_command(VehicleCommand::Arm);

    let period_s = config.loop_.period_s();
    let period_ns = (period_s * 1e9).round() as u64;
    let mut clock = RealtimeClock::new(period_ns);
    if let Some(c) = camera.as_mut() {
        c.start(clock.release_ns(0));
    }
    let mut stats = LoopStats::default();
    let mut events: Vec<Event> = Vec::with_capacity(64);
    let mut est = TelemetryEstimate::default();
    let mut publishers = publishers;
    let hover_z = -config.mission.hover_height_m;
    let mut z_origin: Option<f64> = None;
    let mut descending_since: Option<(f64, Descent)> = None;
    let mut follow = MarkerFollow::new(
        Vector2::zeros(),
        config.vision.fix_gate_m,
        config.vision.follow_speed_m_s,
    );
    let mut positions = SampleRing::default();
    let mut hover_reached: Option<f64> = None;
    let mut marker_lost = false;
    let mut marker_seen = false;
    let mut camera_stop_seen = false;
    let mut camera_latency = Histogram::new();
    let mut camera_frames: u64 = 0;
    let fs = &config.failsafe;
    let mut final_state = [0.0; 12];
    let mut final_t = 0.0;
    let mut prev_start = None;
    let wall0 = monotonic_ns();
    let raise = |events: &mut Vec<Event>, recorder: &Recorder, e: Event| {
        recorder.event(&e);
        if events.len() < events.capacity() {
            events.push(e);
        }
    };
    let mut k: u64 = 0;
    let mut skipped: u64 = 0;
    // Status line (crate::status): erased after the loop, before the summary.
    let mut status = crate::status::StatusLine::new(true);
    let stop = loop {
        let mut start = clock.wait_for_tick(k);
        // A vehicle must not get a burst of catch-up commands: when the loop fell a whole
        // period behind (the machine stalled), skip the missed releases and count them.
        let behind = start.saturating_sub(clock.release_ns(k)) / period_ns;
        if behind > 0 {
            k += behind;
            skipped += behind;
            start = clock.wait_for_tick(k);
        }
        let t = k as f64 * period_s;
        // 1. Telemetry in.
        while let Some(m) = link.try_recv() {
            est.update(&m, t);
        }
        while let Some(o) = link.try_recv_outcome() {
            if let CommandOutcome::Accepted {
                command: VehicleCommand::Arm,
                ..
            } = o
            {
                raise(
                    &mut events,
                    &recorder,
                    Event {
                        t,
                        kind: EventKind::Armed,
                        value: 1.0,
                    },
                );
            } else if matches!(o, CommandOutcome::Rejected { .. }) {
                raise(
                    &mut events,
                    &recorder,
                    Event {
                        t,
                        kind: EventKind::Armed,
                        value: 0.0,
                    },
                );
            }
        }
        if link.state() == LinkState::Lost {
            raise(
                &mut events,
                &recorder,
                Event {
                    t,
                    kind: EventKind::LinkLost,
                    value: 0.0,
                },
            );
            break StopReason::Failsafe(EventKind::LinkLost);
        }
        if descending_since.is_none()
            && let Some(sig) = crate::signals::stop_requested()
        {
            descending_since = Some((t, Descent::Stop));
            raise(
                &mut events,
                &recorder,
                Event {
                    t,
                    kind: EventKind::Stop,
                    value: f64::from(sig),
                },
            );
        }
        // 3. Estimator (the vehicle's own estimates; vision waits for them).
        let Some(x) = est.state() else {
            k += 1;
            continue;
        };
        let z0 = *z_origin.get_or_insert(x[2]);
        positions.push(t, [x[0], x[1], x[2]]);
        // 2. Vision: the newest processed frame, if any (never waits).
        let mut marker = None;
        if let Some(cam) = camera.as_ref() {
            cam.share_attitude(t, [x[6], x[7], x[8]]);
            if let Some(f) = cam.try_frame() {
                camera_frames += 1;
                camera_latency.add((t - f.t_capture_s) * 1e6);
                let r_now = quadd_dynamics::kinematics::rotation_matrix(x[6], x[7], x[8]);
                let fix = f.marker.map(|m| {
                    (
                        m,
                        m.position_ned_m
                            .unwrap_or_else(|| r_now * m.position_body_m),
                    )
                });
                marker = Some(match fix {
                    Some((m, rel)) => MarkerSample {
                        t: f.t_capture_s,
                        position_ned_m: rel.into(),
                        reproj_err_px: m.reprojection_error_px,
                        id: m.id,
                        visible: 1,
                    },
                    None => MarkerSample {
                        t: f.t_capture_s,
                        position_ned_m: [0.0; 3],
                        reproj_err_px: 0.0,
                        id: -1,
                        visible: 0,
                    },
                });
                if let Some((_, rel)) = fix {
                    let p = positions
                        .nearest(f.t_capture_s, 0.1)
                        .unwrap_or([x[0], x[1], x[2]]);
                    let at = Vector2::new(p[0] + rel.x, p[1] + rel.y);
                    if follow.fix(f.t_capture_s, at) && (marker_lost || !marker_seen) {
                        marker_seen = true;
                        marker_lost = false;
                        raise(
                            &mut events,
                            &recorder,
                            Event {
                                t,
                                kind: EventKind::MarkerAcquired,
                                value: f64::from(marker.map_or(-1, |m| m.id)),
                            },
                        );
                    }
                }
            }
            if !camera_stop_seen && let Some(st) = cam.stopped() {
                camera_stop_seen = true;
                eprintln!(
                    "quadd: camera stopped at t = {:.2} s: {} (the loop carries on)",
                    st.t_s, st.reason
                );
                raise(
                    &mut events,
                    &recorder,
                    Event {
                        t,
                        kind: EventKind::CameraStopped,
                        value: st.frames as f64,
                    },
                );
            }
            // Marker lost: hold, then land in place.
            if hover_reached.is_none() && (x[2] - (z0 + hover_z)).abs() < 0.2 {
                hover_reached = Some(t);
            }
            if let Some(t_ref) = follow.last_fix_t().or(hover_reached) {
                let gap = t - t_ref;
                if !marker_lost && gap > fs.marker_lost_after_s {
                    marker_lost = true;
                    raise(
                        &mut events,
                        &recorder,
                        Event {
                            t,
                            kind: EventKind::MarkerLost,
                            value: -hover_z,
                        },
                    );
                }
                if descending_since.is_none() && gap > fs.marker_lost_land_after_s {
                    descending_since = Some((t, Descent::MarkerLost));
                    raise(
                        &mut events,
                        &recorder,
                        Event {
                            t,
                            kind: EventKind::MarkerLostLanding,
                            value: gap,
                        },
                    );
                }
            }
        }
        // 4. Mission setpoint: hover above the start point (over the marker with a camera),
        // or descend when stopping or when the marker stayed lost.
        let z_d = match descending_since {
            None => z0 + hover_z,
            Some((t0, _)) => {
                (z0 + hover_z + config.mission.descent_rate_m_s * (t - t0)).min(z0 + 0.3)
            }
        };
        let xy = follow.step(t, camera.is_some() && !marker_lost);
        let setpoint = Setpoint::at(xy.x, xy.y, z_d);
        let xs = quadd_dynamics::State::from(x);
        let Ok(command) = controller.step(t, &xs, &setpoint) else {
            raise(
                &mut events,
                &recorder,
                Event {
                    t,
                    kind: EventKind::EstimatorInvalid,
                    value: f64::NAN,
                },
            );
            break StopReason::Failsafe(EventKind::EstimatorInvalid);
        };
        // 5.-6. Allocation done by the controller; send the realizable wrench.
        let a = &command.allocation;
        let _ = link.send_setpoint(
            quadd_link::Setpoint::Torque {
                u_n: a.u,
                moments_nm: a.moments,
            },
            t,
        );
        let end = monotonic_ns();
        let (period, compute_us, miss) = stats.book(
            true,
            (clock.release_ns(k), prev_start, start, end),
            period_s * 1e6,
        );
        prev_start = Some(start);
        let estimate = StateSample { t, state: x };
        let record = TickRecord {
            truth: None,
            estimate,
            command: CommandSample {
                t,
                u: a.u,
                moments: [a.moments.x, a.moments.y, a.moments.z],
                omega: a.omega_rad_s,
                mode: u32::from(command.mode.number()),
                saturated: u32::from(a.saturation.any()),
            },
            marker,
            imu: est.imu.unwrap_or(ImuPayload {
                t,
                gyro: [0.0; 3],
                accel: [0.0; 3],
                mag: [0.0; 3],
            }),
            timing: TimingSample {
                t,
                period_us: period,
                compute_us,
                tick: k,
                deadline_miss: u32::from(miss),
                reserved: 0,
            },
        };
        publishers.publish(&record);
        recorder.tick(&record);
        // Status line (crate::status): at most every 100 ms, nothing when disabled.
        status.maybe_show(end, || crate::status::StatusSnapshot {
            t_s: t,
            phase: match descending_since {
                None => "hover",
                Some((_, Descent::Stop)) => "stop descent",
                Some((_, Descent::MarkerLost)) => "marker-lost landing",
            },
            mode: record.command.mode,
            altitude_m: z0 - x[2],
            marker_seen: camera.as_ref().map(|_| marker_seen && !marker_lost),
            link: Some(crate::status::link_name(link.state())),
            deadline_misses: stats.deadline_misses,
        });
        if let Some(tr) = command.transition {
            raise(
                &mut events,
                &recorder,
                Event {
                    t,
                    kind: EventKind::ModeSwitch,
                    value: f64::from(tr.to.number()),
                },
            );
        }
        final_state = x;
        final_t = t;
        if let Some((t0, why)) = descending_since {
            let on_ground = x[2] >= z0 - 0.05 && x[5].abs() < 0.2;
            if on_ground || t - t0 > 20.0 {
                let _ = link.send_command(VehicleCommand::ForceDisarm);
                raise(
                    &mut events,
                    &recorder,
                    Event {
                        t,
                        kind: EventKind::Landed,
                        value: f64::from(u8::from(on_ground)),
                    },
                );
                break match why {
                    Descent::Stop => {
                        StopReason::Signal(crate::signals::stop_requested().unwrap_or(0))
                    }
                    Descent::MarkerLost => StopReason::Failsafe(EventKind::MarkerLostLanding),
                };
            }
        }
        k += 1;
    };
    drop(status); // Status line: erased before the warnings and the summary.
    let outcome = RunOutcome {
        stop,
        stats,
        final_t,
        final_state,
        transitions: Vec::new(),
        events,
        wall_s: (monotonic_ns() - wall0) as f64 * 1e-9,
        ipc_send_errors: publishers.send_errors,
    };
    if skipped > 0 {
        eprintln!("quadd: warning: {skipped} tick releases skipped because the loop stalled");
    }
    // Give the disarm a moment to leave, then close the link.
    std::thread::sleep(Duration::from_millis(100));
    drop(link);
    let extra = camera.map(|c| {
        let dropped = c.dropped();
        let info = c.info().clone();
        let stop = c.stopped().cloned();
        let cs = c.finish();
        camera_summary(
            &info,
            &cs,
            stop.as_ref(),
            dropped,
            camera_frames,
            &camera_latency,
            &follow,
        )
    });
    let rec = recorder.finish()?;
    crate::run::report_run(
        "hardware",
        0.0,
        true,
        0,
        &path,
        &outcome,
        rec,
        summary_path,
        extra,
    )?;
    Ok(match outcome.stop {
        StopReason::Completed | StopReason::Signal(_) => Outcome::Success,
        StopReason::Failsafe(_) => Outcome::MissionFailed,
    })
}

/// The `camera` key of the summary and its human lines.
fn camera_summary(
    info: &crate::camera::CameraInfo,
    cs: &crate::camera::CaptureStats,
    stop: Option<&crate::camera::CameraStop>,
    dropped: u64,
    used: u64,
    latency: &Histogram,
    follow: &MarkerFollow,
) -> (serde_json::Map<String, serde_json::Value>, String) {
    use serde_json::json;
    let process = Percentiles::from(&cs.process_us);
    let detect = Percentiles::from(&cs.detect_us);
    let lat = Percentiles::from(latency);
    let mut m = serde_json::Map::new();
    m.insert(
        "camera".into(),
        json!({
            "source": info.source.path().display().to_string(),
            "kind": info.source.kind(),
            "backend": info.backend,
            "width": info.width,
            "height": info.height,
            "rate_hz": info.rate_hz,
            "file_frames": info.frame_count,
            "frames": cs.frames,
            "frames_used": used,
            "frames_dropped": dropped,
            "frames_with_marker": cs.with_marker,
            "detect_errors": cs.detect_errors,
            "fixes_accepted": follow.accepted,
            "fixes_rejected": follow.rejected,
            "process_us": process,
            "detect_us": detect,
            "capture_to_tick_us": lat,
            "stopped": stop.is_some(),
            "stop_reason": stop.map(|s| s.reason.clone()),
        }),
    );
    let human = format!(
        "  camera          {} {} ({}, {}x{} px): {} frames, {} with the marker, {} used by the \
         loop, {} dropped{}\n                  capture+detect p50 {:.0} us, p99 {:.0} us \
         (detect p50 {:.0} us); capture to tick p50 {:.0} us; fixes {} accepted, {} \
         rejected\n",
        info.source.kind(),
        info.source.path().display(),
        info.backend,
        info.width,
        info.height,
        cs.frames,
        cs.with_marker,
        used,
        dropped,
        stop.map_or(String::new(), |s| format!("; stopped: {}", s.reason)),
        process.p50,
        process.p99,
        detect.p50,
        lat.p50,
        follow.accepted,
        follow.rejected,
    );
    (m, human)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn follow_moves_the_setpoint_to_the_marker_no_faster_than_the_speed_limit() {
        // GIVEN a setpoint at the start and a marker 1 m north
        let mut f = MarkerFollow::new(Vector2::zeros(), 0.5, 0.3);
        assert_eq!(f.step(0.0, true), Vector2::zeros(), "no fix: holds");
        assert!(f.fix(0.0, Vector2::new(1.0, 0.0)));
        // WHEN 1 s passes in 5 ms ticks
        let mut xy = Vector2::zeros();
        for k in 1..=200 {
            xy = f.step(f64::from(k) * 0.005, true);
        }
        // THEN it moved 0.3 m towards the marker, then reaches it and stays
        assert!((xy - Vector2::new(0.3, 0.0)).norm() < 1e-9, "{xy}");
        for k in 201..=1000 {
            xy = f.step(f64::from(k) * 0.005, true);
        }
        assert!((xy - Vector2::new(1.0, 0.0)).norm() < 1e-9, "{xy}");
        // ... and holds when not following.
        assert!(f.fix(5.0, Vector2::new(1.2, 0.0)));
        assert_eq!(f.step(6.0, false), xy);
    }

    #[test]
    fn a_single_bad_fix_is_rejected_but_three_agreeing_ones_move_the_marker() {
        let mut f = MarkerFollow::new(Vector2::zeros(), 0.5, 0.3);
        for k in 0..30 {
            assert!(f.fix(f64::from(k) / 30.0, Vector2::new(0.2, -0.1)));
        }
        // One wild fix 2 m away is gated out, the estimate does not move ...
        assert!(!f.fix(1.0, Vector2::new(2.2, -0.1)));
        assert!((f.marker().unwrap() - Vector2::new(0.2, -0.1)).norm() < 1e-12);
        assert!(f.fix(1.04, Vector2::new(0.21, -0.1)));
        // ... nor do two agreeing outliers, but the third jumps to them (the marker moved).
        assert!(!f.fix(1.07, Vector2::new(1.5, 1.0)));
        assert!(!f.fix(1.10, Vector2::new(1.52, 1.0)));
        assert!(f.fix(1.13, Vector2::new(1.51, 1.01)));
        assert_eq!(f.marker(), Some(Vector2::new(1.51, 1.01)));
        assert_eq!((f.accepted, f.rejected), (32, 3));
        assert!(!f.fix(f64::NAN, Vector2::zeros()));
        assert!(!f.fix(1.2, Vector2::new(f64::INFINITY, 0.0)));
        assert_eq!(f.last_fix_t(), Some(1.13));
    }

    #[test]
    fn accepted_fixes_are_low_passed_with_the_filter_time_constant() {
        let mut f = MarkerFollow::new(Vector2::zeros(), 0.5, 0.3);
        assert!(f.fix(0.0, Vector2::zeros()));
        // A 10 cm step, seen for 0.2 s (one time constant) in one fix: 1 − e⁻¹ of it.
        assert!(f.fix(0.2, Vector2::new(0.1, 0.0)));
        let x = f.marker().unwrap().x;
        assert!((x - 0.1 * (1.0 - (-1.0f64).exp())).abs() < 1e-12, "{x}");
    }
}
