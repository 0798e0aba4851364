//! The vision scenarios `hover` and `landing` (paper §6.3) on the daemon's executor: the
//! `quadd-sim` crate's truth world (flight-profile plant with rotor limits, motor lag, ground
//! effect and contact, IMU, barometer, synthetic camera with latency) and its onboard flight
//! stack (ArUco detection, Mahony + Kalman estimator, mission state machine, two-mode flight
//! controller, allocation), driven stage by stage at 200 Hz:
//!
//! 1. **sensors in** — `VisionWorld::sense` (IMU every tick, barometer and camera when due);
//! 2. **vision** — detection on the delivered frame (inside `FlightStack::tick`);
//! 3. **estimator** — IMU, barometer and latency-compensated marker updates;
//! 4. **supervisor / controller** — mission setpoint, two-mode controller on the *estimate*;
//! 5. **allocation** — rotor speeds within the rotor limits;
//! 6. **actuators out** — the rotor speeds held over the tick's physics steps (zero-order hold).
//!
//! The control loop never sees truth; `/truth/state` is logged beside `/estimate/state`.
//! `/vision/marker` is written per processed camera frame with the detection result, and the
//! frame itself goes to iceoryx2's `camera/image` ([`crate::topics::CameraFrame`]) and, every
//! `log.image_every_n_frames`-th frame, to the log's `/camera/image` (encoded by the recorder
//! thread). The stack's inputs are logged too — `/imu`, `/baro` and `/vision/detection` (the
//! detector's raw corners) — so [`crate::replay`] re-runs the stack from the log.
//!
//! Failsafe: after `failsafe.max_consecutive_deadline_misses` missed deadlines in a row the
//! run reports `failsafe_deadline_misses`, stops image logging (`image_logging_stopped`: the
//! optional work is dropped) and, with `failsafe.abort_on_deadline_misses`, aborts.
//! The loop settings are `quadd_sim::SimConfig`'s documented "paper-like" defaults, with the
//! daemon's `loop.rate_hz`, `loop.physics_step_s`, `vision.camera_rate_hz`,
//! `mission.hover_height_m`, `sim.seed`, `sim.duration_s` and `failsafe.max_tilt_rad`
//! ([`sim_config`]).

use std::fmt::Write as _;

use opencv::prelude::MatTraitConstManual;
use quadd_controller::mission::Phase;
use quadd_dynamics::plant::Actuation;
use quadd_dynamics::state;
use quadd_sim::SimConfig;
use quadd_sim::scenario::{HoverStats, VisionScenario, landed, start_offset};
use quadd_sim::stack::FlightStack;
use quadd_sim::world::VisionWorld;
use serde_json::json;

use crate::clock::{Clock, monotonic_ns};
use crate::config::Config;
use crate::executor::{LoopStats, MAX_TRANSITIONS_KEPT, RunOutcome, StopReason};
use crate::ipc::Publishers;
use crate::recorder::{ImageLogConfig, Recorder};
use crate::topics::{
    BaroPayload, CommandSample, DetectionSample, Event, EventKind, ImuPayload, MAX_LOGGED_MARKERS,
    MarkerSample, RawMarkerSample, StateSample, TickRecord, TimingSample,
};
use quadd_sim::stack::StackOutput;
use quadd_vision::detect::RawMarker;

/// A vision-scenario failure.
#[derive(Debug, thiserror::Error)]
#[error("vision scenario: {0}")]
pub struct VisionRunError(#[from] pub quadd_sim::SimError);

/// What a vision run measured (the pinned summary keys of `hover` and `landing`).
#[derive(Debug, Clone, PartialEq)]
pub struct VisionResult {
    /// Start offset (north, east) from the marker [m].
    pub start_ne_m: [f64; 2],
    /// Touchdown position relative to the marker (x, y) [m] and speed [m/s].
    pub touchdown: Option<(f64, f64, f64)>,
    /// The mission reached touchdown and the vehicle rests on the ground after touching down
    /// at under 1 m/s.
    pub landed: bool,
    /// Hover: std of the true position error about the setpoint (x, y, z) [m].
    pub hover_std_m: Option<[f64; 3]>,
    /// The mission's last phase.
    pub final_phase: &'static str,
    /// Camera frames processed / with an accepted marker.
    pub frames: (u64, u64),
    /// The mission landed in place (marker not found or lost too long).
    pub landed_in_place: bool,
    /// The estimator failsafe: when the estimate was declared invalid [s], and why.
    pub estimator_fault: Option<(f64, &'static str)>,
}

impl VisionResult {
    /// The scenario-specific summary keys.
    pub fn json(&self, scenario: VisionScenario) -> serde_json::Map<String, serde_json::Value> {
        let mut m = serde_json::Map::new();
        m.insert("start_offset_m".into(), json!(self.start_ne_m));
        m.insert("final_phase".into(), json!(self.final_phase));
        m.insert("camera_frames".into(), json!(self.frames.0));
        m.insert("landed_in_place".into(), json!(self.landed_in_place));
        m.insert(
            "estimator_fault".into(),
            self.estimator_fault.map_or(
                serde_json::Value::Null,
                |(t, why)| json!({"t": t, "reason": why}),
            ),
        );
        m.insert("marker_detections".into(), json!(self.frames.1));
        match scenario {
            VisionScenario::Landing => {
                m.insert(
                    "touchdown".into(),
                    self.touchdown.map_or(
                        serde_json::Value::Null,
                        |(x, y, speed)| json!({"x": x, "y": y, "speed": speed}),
                    ),
                );
                m.insert("landed".into(), json!(self.landed));
            }
            VisionScenario::Hover => {
                m.insert(
                    "hover_std_m".into(),
                    self.hover_std_m.map_or(
                        serde_json::Value::Null,
                        |s| json!({"x": s[0], "y": s[1], "z": s[2]}),
                    ),
                );
            }
        }
        m
    }

    /// The scenario-specific lines of the human summary.
    pub fn human(&self, scenario: VisionScenario) -> String {
        let mut out = String::new();
        if let Some((t, why)) = self.estimator_fault {
            let _ = writeln!(
                out,
                "  failsafe        estimator invalid ({why}) at t = {t:.2} s: level descent on the \
                 barometer/accelerometer vertical channel, no longer over the marker"
            );
        }
        if self.landed_in_place {
            out.push_str("  failsafe        marker not found or lost too long: landed in place\n");
        }
        out + &match scenario {
            VisionScenario::Landing => match self.touchdown {
                Some((x, y, v)) => format!(
                    "  landing         {} (start offset [{:+.2}, {:+.2}] m): touchdown {:.1} cm \
                     from the marker ([{:+.3}, {:+.3}] m) at {:.2} m/s, final phase {}\n",
                    if self.landed { "LANDED" } else { "NOT LANDED" },
                    self.start_ne_m[0],
                    self.start_ne_m[1],
                    100.0 * x.hypot(y),
                    x,
                    y,
                    v,
                    self.final_phase
                ),
                None => format!(
                    "  landing         NOT LANDED: no touchdown, final phase {}\n",
                    self.final_phase
                ),
            },
            VisionScenario::Hover => match self.hover_std_m {
                Some(s) => format!(
                    "  hover           position-error std x {:.2} cm, y {:.2} cm, z {:.2} cm \
                     (paper hardware: 1.81 / 1.48 / 8.47 cm)\n",
                    100.0 * s[0],
                    100.0 * s[1],
                    100.0 * s[2]
                ),
                None => format!(
                    "  hover           never held (final phase {})\n",
                    self.final_phase
                ),
            },
        }
    }
}

/// The loop of `scenario`: `quadd_sim::SimConfig`'s defaults (the "paper-like" profile) with
/// the daemon's `loop.rate_hz`, `loop.physics_step_s`, the `sim.imu_*`, `sim.baro_*` and
/// `sim.gust*` keys, `vision.camera_rate_hz` and `mission.hover_height_m`.
pub fn sim_config(scenario: VisionScenario, config: &Config) -> SimConfig {
    let s = &config.sim;
    let mut cfg = SimConfig {
        loop_rate_hz: f64::from(config.loop_.rate_hz),
        physics_step_s: config.loop_.physics_step_s,
        imu: s.imu(),
        gusts: s.gusts,
        gust_interval_s: s.gust_interval_s,
        gust_peak_m_s: s.gust_peak_m_s,
        gust_duration_s: s.gust_duration_s,
        ..SimConfig::default()
    };
    cfg.baro.noise_std_m = s.baro_noise_std_m;
    cfg.baro.resolution_m = s.baro_resolution_m;
    cfg.camera.frame_rate_hz = config.vision.camera_rate_hz;
    cfg.mission.hover_height_m = config.mission.hover_height_m;
    if scenario == VisionScenario::Hover {
        cfg.mission.land = false;
    }
    cfg
}

/// The image logging of `scenario` under `config` (`None`: `log.image_every_n_frames` is 0).
pub fn image_log_config(scenario: VisionScenario, config: &Config) -> Option<ImageLogConfig> {
    let intr = sim_config(scenario, config).camera.intrinsics;
    (config.log.image_every_n_frames > 0).then(|| ImageLogConfig {
        width: u32::try_from(intr.width).unwrap_or(0),
        height: u32::try_from(intr.height).unwrap_or(0),
        format: config.log.image_format,
        jpeg_quality: config.log.image_jpeg_quality,
    })
}

/// The `/control/command` of a tick at `t` [s] (shared with [`crate::replay`]).
pub fn command_sample(t: f64, out: &StackOutput) -> CommandSample {
    let c = &out.command;
    CommandSample {
        t,
        u: c.wrench.u,
        moments: [c.wrench.moments.x, c.wrench.moments.y, c.wrench.moments.z],
        omega: out.rotor_speeds_rad_s,
        mode: u32::from(c.mode.number()),
        saturated: u32::from(c.allocation.saturation.any()),
    }
}

/// The `/vision/detection` record of a frame captured at `t_capture` and processed by the tick
/// at `t` [s]: the stack's [`quadd_sim::stack::FlightStack::last_detection`] (`None`: the
/// detector failed).
pub fn detection_sample(t: f64, t_capture: f64, raw: Option<&[RawMarker]>) -> DetectionSample {
    let mut d = DetectionSample {
        t,
        t_capture,
        ok: raw.is_some(),
        n: 0,
        markers: [RawMarkerSample::default(); MAX_LOGGED_MARKERS],
        overflow: 0,
    };
    for m in raw.unwrap_or_default() {
        if d.n == MAX_LOGGED_MARKERS {
            d.overflow += 1;
            continue;
        }
        let c = &m.corners_px;
        d.markers[d.n] = RawMarkerSample {
            id: m.id,
            corners_px: [
                [c[0].x, c[0].y],
                [c[1].x, c[1].y],
                [c[2].x, c[2].y],
                [c[3].x, c[3].y],
            ],
        };
        d.n += 1;
    }
    d
}

/// Seconds after entering the hover phase before the hover statistics start (as `quadd-sim`).
const HOVER_SETTLE_S: f64 = 3.0;

/// Runs `scenario` for `duration_s` (0: the scenario's own) on `clock`.
pub fn run<C: Clock>(
    scenario: VisionScenario,
    config: &Config,
    duration_s: f64,
    clock: &mut C,
    mut publishers: Option<&mut Publishers>,
    recorder: Option<&Recorder>,
) -> Result<(RunOutcome, VisionResult), VisionRunError> {
    let cfg = sim_config(scenario, config);
    cfg.validate()?;
    let seed = config.sim.seed;
    let duration = if duration_s > 0.0 {
        duration_s
    } else {
        scenario.default_duration_s()
    };
    let start_ne_m = match scenario {
        VisionScenario::Hover => [0.0, 0.0],
        VisionScenario::Landing => start_offset(seed, 1.0),
    };
    let mut world = VisionWorld::new(&cfg, start_ne_m, duration, seed)?;
    let mut stack = FlightStack::new(&cfg)?;
    stack.arm(0.0);
    let period_s = cfg.tick_s();
    let period_us = period_s * 1e6;
    let last_tick = (duration / period_s).round() as u64;

    let mut stats = LoopStats::default();
    let mut events: Vec<Event> = Vec::with_capacity(MAX_TRANSITIONS_KEPT);
    let mut transitions = Vec::with_capacity(MAX_TRANSITIONS_KEPT);
    let raise = |events: &mut Vec<Event>, e: Event| {
        if let Some(r) = recorder {
            r.event(&e);
        }
        if events.len() < events.capacity() {
            events.push(e);
        }
    };
    let mut prev_start = None;
    let mut misses_reported = false;
    let image_every = u64::from(config.log.image_every_n_frames);
    let mut frames_seen = 0u64;
    let mut hover_since: Option<f64> = None;
    let mut fault_on = config.sim.accel_fault_body_m_s2.iter().any(|v| *v != 0.0);
    let mut fault_reported = false;
    let mut hover = HoverStats::default();
    let mut disarmed_at: Option<f64> = None;
    let mut final_state = [0.0; 12];
    let mut final_t = 0.0;
    let wall0 = monotonic_ns();
    let mut stop = StopReason::Completed;
    // Status line (crate::status): erased when it drops, before the caller's summary.
    let mut status = crate::status::StatusLine::new(clock.is_realtime());
    for k in 0..last_tick {
        let start = clock.wait_for_tick(k);
        if let Some(sig) = crate::signals::stop_requested() {
            raise(
                &mut events,
                Event {
                    t: final_t,
                    kind: EventKind::Stop,
                    value: f64::from(sig),
                },
            );
            stop = StopReason::Signal(sig);
            break;
        }
        // Fault injection (sim.accel_fault_*): the accelerometer goes wrong in the hover hold.
        if fault_on
            && hover_since.is_some_and(|h| world.t() >= h + config.sim.accel_fault_after_hover_s)
        {
            world.set_accel_fault(config.sim.accel_fault_body_m_s2.into());
            fault_on = false;
        }
        // 1. Sensors in.
        let sensors = world.sense()?;
        let t = sensors.t;
        let truth = world.truth().x;
        // 2.-5. Vision, estimator, mission + controller, allocation.
        let image = sensors.frame_capture_t.map(|_| world.frame_image());
        let out = stack.tick(&sensors, image)?;
        // The stack's other inputs, for replay (queued before the tick's record: replay
        // finds them when it reaches the tick's `/imu`), and the decimated camera image.
        if let Some(r) = recorder {
            if let Some(b) = &sensors.baro {
                r.baro(&BaroPayload {
                    t: b.t,
                    altitude_m: b.altitude_m,
                });
            }
            if let Some(m) = &out.marker {
                r.detection(&detection_sample(t, m.t_capture, stack.last_detection()));
            }
            if let (Some(tc), Some(img)) = (sensors.frame_capture_t, image) {
                if image_every > 0
                    && frames_seen.is_multiple_of(image_every)
                    && r.logs_images()
                    && let Ok(bytes) = img.data_bytes()
                {
                    r.image(tc, bytes);
                }
                frames_seen += 1;
            }
        }
        // The frame itself, zero-copy to subscribers of camera/image.
        if let (Some(tc), Some(img), Some(cam)) = (
            sensors.frame_capture_t,
            image,
            publishers.as_deref_mut().and_then(|p| p.camera.as_mut()),
        ) {
            match img.data_bytes() {
                Ok(bytes) => {
                    cam.publish(tc, bytes);
                }
                Err(_) => cam.errors += 1,
            }
        }
        // 6. Actuators out: rotor speeds held over the tick's physics steps.
        world.actuate(&Actuation::RotorSpeeds(out.rotor_speeds_rad_s))?;
        let end = monotonic_ns();
        let (period, compute_us, miss) = stats.book(
            clock.is_realtime(),
            (clock.release_ns(k), prev_start, start, end),
            period_us,
        );
        prev_start = Some(start);
        if !miss {
            misses_reported = false;
        }

        let est = &out.estimate;
        let c = &out.command;
        let record = TickRecord {
            truth: Some(StateSample {
                t,
                state: truth.into(),
            }),
            estimate: StateSample {
                t,
                state: est.state.into(),
            },
            command: command_sample(t, &out),
            marker: out.marker.map(|m| MarkerSample {
                t: m.t_capture,
                position_ned_m: m.relative_ned_m.into(),
                reproj_err_px: m.reprojection_error_px,
                id: m.id,
                visible: u32::from(m.visible),
            }),
            imu: ImuPayload {
                t,
                gyro: sensors.imu.gyro.into(),
                accel: sensors.imu.accel.into(),
                mag: sensors.imu.mag.into(),
            },
            timing: TimingSample {
                t,
                period_us: period,
                compute_us,
                tick: k,
                deadline_miss: u32::from(miss),
                reserved: 0,
            },
        };
        if let Some(p) = publishers.as_deref_mut() {
            p.publish(&record);
        }
        if let Some(r) = recorder {
            r.tick(&record);
        }
        // Status line (crate::status): at most every 100 ms, nothing when disabled.
        status.maybe_show(end, || crate::status::StatusSnapshot {
            t_s: t,
            phase: out.mission.phase.name(),
            mode: record.command.mode,
            altitude_m: -est.state[state::Z],
            marker_seen: Some(est.marker_visible),
            link: None,
            deadline_misses: stats.deadline_misses,
        });
        if let Some(tr) = c.transition {
            let mode = tr.to.number();
            if transitions.len() < transitions.capacity() {
                transitions.push((tr.t, mode));
            }
            raise(
                &mut events,
                Event {
                    t: tr.t,
                    kind: EventKind::ModeSwitch,
                    value: f64::from(mode),
                },
            );
        }
        if let (false, Some((tf, why))) = (fault_reported, stack.estimator_fault()) {
            fault_reported = true;
            raise(
                &mut events,
                Event {
                    t: tf,
                    kind: EventKind::EstimatorInvalid,
                    value: f64::from(why as u8),
                },
            );
        }
        if let Some(tr) = out.mission.transition {
            raise(
                &mut events,
                Event {
                    t: tr.t,
                    kind: EventKind::Phase,
                    value: f64::from(tr.to as u8),
                },
            );
            if tr.to == Phase::Hover && hover_since.is_none() {
                hover_since = Some(tr.t);
            }
            if tr.to == Phase::Disarmed {
                disarmed_at = Some(tr.t);
            }
        }
        if scenario == VisionScenario::Hover
            && out.mission.phase == Phase::Hover
            && hover_since.is_some_and(|s| t >= s + HOVER_SETTLE_S)
        {
            let sp = out.mission.setpoint.position_ned_m;
            hover.push(
                &[truth[state::X], truth[state::Y], truth[state::Z]],
                &sp.into(),
            );
        }
        final_state = world.truth().x.into();
        final_t = world.t();
        let tilt = truth[state::PHI].abs().max(truth[state::THETA].abs());
        if tilt > config.failsafe.max_tilt_rad {
            raise(
                &mut events,
                Event {
                    t,
                    kind: EventKind::TiltLimit,
                    value: tilt,
                },
            );
            stop = StopReason::Failsafe(EventKind::TiltLimit);
            break;
        }
        if stats.consecutive_misses() >= config.failsafe.max_consecutive_deadline_misses
            && !misses_reported
        {
            misses_reported = true;
            raise(
                &mut events,
                Event {
                    t,
                    kind: EventKind::DeadlineMisses,
                    value: f64::from(stats.consecutive_misses()),
                },
            );
            // Drop the optional work: no more camera images in the log.
            if let Some(r) = recorder.filter(|r| r.logs_images()) {
                let queued = r.stop_images();
                raise(
                    &mut events,
                    Event {
                        t,
                        kind: EventKind::ImageLoggingStopped,
                        value: queued as f64,
                    },
                );
            }
            if config.failsafe.abort_on_deadline_misses {
                stop = StopReason::Failsafe(EventKind::DeadlineMisses);
                break;
            }
        }
        if disarmed_at.is_some_and(|d| final_t >= d + 1.0) {
            break;
        }
    }
    let truth = world.truth();
    let touchdown = truth.contact.last_touchdown;
    let final_phase = stack.mission().phase();
    let landed = landed(final_phase, truth);
    let hover_std_m = hover.std_m();
    let st = stack.stats();
    let result = VisionResult {
        start_ne_m,
        touchdown: touchdown.map(|td| (td.position_ned[0], td.position_ned[1], td.speed)),
        landed,
        hover_std_m,
        final_phase: final_phase.name(),
        frames: (st.frames, st.detections),
        landed_in_place: stack.mission().landed_in_place(),
        estimator_fault: stack.estimator_fault().map(|(t, why)| (t, why.name())),
    };
    let outcome = RunOutcome {
        stop,
        stats,
        final_t,
        final_state,
        transitions,
        events,
        wall_s: (monotonic_ns() - wall0) as f64 * 1e-9,
        ipc_send_errors: publishers.map_or(0, |p| p.send_errors),
    };
    Ok((outcome, result))
}

/// Whether a finished vision run met its mission: landing must land; hover must have held.
pub fn mission_met(scenario: VisionScenario, r: &VisionResult) -> bool {
    match scenario {
        // Landing on the marker; a failsafe landing (in place, or on a failed estimator) is
        // safe but not the mission.
        VisionScenario::Landing => r.landed && !r.landed_in_place && r.estimator_fault.is_none(),
        VisionScenario::Hover => r.hover_std_m.is_some(),
    }
}
