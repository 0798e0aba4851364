//! The real-vehicle side of `quadd`: `quadd emulate --pty` (the link crate's vehicle emulator
//! behind a pseudo-terminal) and `quadd --hardware DEVICE` (flying a vehicle over MAVLink).
//!
//! # Hardware mode
//!
//! Always real time (absolute 200 Hz deadlines). Per tick, in the executor's stage order:
//!
//! 1. **telemetry in** — drain the link's queue (never blocks): ATTITUDE (φ θ ψ, p q r),
//!    LOCAL_POSITION_NED (position, velocity), IMU;
//! 2. **vision** — none in this build (`--camera` is refused), `/vision/marker` is not written;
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

use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::Path;
use std::time::{Duration, Instant};

use nalgebra::Vector3;
use quadd_controller::profile::{FlightDesign, flight_config, flight_params};
use quadd_controller::{Controller, Setpoint};
use quadd_link::telemetry::Telemetry;
use quadd_link::{CommandOutcome, VehicleCommand};
use quadd_link::{Emulator, EmulatorConfig, Link, LinkConfig, LinkState, Normalization};

use crate::clock::{Clock, RealtimeClock, monotonic_ns, realtime_setup};
use crate::config::Config;
use crate::executor::{LoopStats, RunOutcome, StopReason};
use crate::ipc::{self, Publishers};
use crate::recorder::{Recorder, RecorderConfig};
use crate::run::{DaemonError, Outcome};
use crate::topics::{
    CommandSample, Event, EventKind, ImuPayload, StateSample, TickRecord, TimingSample,
};

/// `quadd emulate --pty`: runs the vehicle emulator on a new pty, prints the device path, and
/// serves until SIGINT/SIGTERM.
pub fn emulate(pty: bool) -> Result<Outcome, DaemonError> {
    if !pty {
        return Err(DaemonError::Usage(
            "`quadd emulate` serves on a pseudo-terminal only: use `quadd emulate --pty`".into(),
        ));
    }
    let config = Config::default();
    crate::signals::install().map_err(|source| DaemonError::Io {
        what: "installing the SIGINT/SIGTERM handler".into(),
        source,
    })?;
    let emulator = Emulator::spawn_pty(EmulatorConfig {
        params: config.vehicle,
        normalization: Normalization::from_params(&config.vehicle),
        seed: config.sim.seed,
        ..EmulatorConfig::default()
    })
    .map_err(|e| DaemonError::Usage(format!("cannot start the emulator: {e}")))?;
    let path = emulator
        .device_path()
        .map(|p| p.display().to_string())
        .unwrap_or_default();
    {
        let mut out = std::io::stdout().lock();
        let _ = writeln!(out, "{path}");
        let _ = writeln!(
            out,
            "quadd emulate: vehicle emulator (1 kHz plant, MAVLink 2) on {path}; fly it with \
             `quadd --hardware {path}`; Ctrl-C stops"
        );
        let _ = out.flush();
    }
    let mut last_print = Instant::now();
    while crate::signals::stop_requested().is_none() {
        std::thread::sleep(Duration::from_millis(50));
        if last_print.elapsed() >= Duration::from_secs(5) {
            last_print = Instant::now();
            let s = emulator.status();
            println!(
                "  t {:.1} s  armed {}  altitude {:.2} m  setpoints {}  host heartbeats {}{}",
                s.t_s,
                s.armed,
                -s.state[2],
                s.setpoints_received,
                s.host_heartbeats,
                if s.command_timed_out {
                    "  (command timeout: motors idle)"
                } else {
                    ""
                }
            );
        }
    }
    emulator.stop();
    Ok(Outcome::Success)
}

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

/// `quadd --hardware DEVICE`.
pub fn hardware(config: &Config, summary_path: Option<&Path>) -> Result<Outcome, DaemonError> {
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
    let mut stats = LoopStats::default();
    let mut events: Vec<Event> = Vec::with_capacity(64);
    let mut est = TelemetryEstimate::default();
    let mut publishers = publishers;
    let hover_z = -config.mission.hover_height_m;
    let mut z_origin: Option<f64> = None;
    let mut descending_since: Option<f64> = None;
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
            descending_since = Some(t);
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
        // 3. Estimator.
        let Some(x) = est.state() else {
            k += 1;
            continue;
        };
        let z0 = *z_origin.get_or_insert(x[2]);
        // 4. Mission setpoint: hover above the start point, or descend when stopping.
        let z_d = match descending_since {
            None => z0 + hover_z,
            Some(t0) => (z0 + hover_z + config.mission.descent_rate_m_s * (t - t0)).min(z0 + 0.3),
        };
        let setpoint = Setpoint::at(0.0, 0.0, z_d);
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
            marker: None,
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
        if let Some(t0) = descending_since {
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
                break StopReason::Signal(crate::signals::stop_requested().unwrap_or(0));
            }
        }
        k += 1;
    };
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
        None,
    )?;
    Ok(match outcome.stop {
        StopReason::Completed | StopReason::Signal(_) => Outcome::Success,
        StopReason::Failsafe(_) => Outcome::MissionFailed,
    })
}
