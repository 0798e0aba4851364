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
use quadd_dynamics::state;
use quadd_flight::stack::{CameraInput, StackOutput};
use quadd_sim::SimConfig;
use quadd_sim::faults::{AccelFault, FaultSchedule, Occlusion};
use quadd_sim::metrics::RunMetrics;
use quadd_sim::scenario::{VisionOptions, VisionScenario};
use quadd_sim::session::{End, Flow, Observer, Tick};
use quadd_vision::detect::RawMarker;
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
    /// The run met its mission ([`RunMetrics::mission_met`]).
    pub mission_met: bool,
    /// What `--gcs` sent, when it streamed.
    pub gcs: Option<crate::gcs::GcsStats>,
}

impl VisionResult {
    /// The summary of a run's metrics.
    pub fn from_metrics(scenario: VisionScenario, m: &RunMetrics) -> Self {
        Self {
            start_ne_m: m.start_ne_m,
            touchdown: m
                .touchdown
                .map(|td| (td.position_ned[0], td.position_ned[1], td.speed)),
            landed: m.landed,
            hover_std_m: m.hover_std_m,
            final_phase: m.final_phase.name(),
            frames: (m.frames, m.detections),
            landed_in_place: m.landed_in_place,
            estimator_fault: m.estimator_fault.map(|(t, why)| (t, why.name())),
            mission_met: m.mission_met(scenario),
            gcs: None,
        }
    }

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
        if let Some(g) = self.gcs {
            m.insert(
                "gcs".into(),
                json!({"sent": g.sent, "dropped": g.dropped, "errors": g.errors}),
            );
        }
        match scenario {
            VisionScenario::Landing => {
                m.insert(
                    "touchdown".into(),
                    self.touchdown.map_or(
                        serde_json::Value::Null,
                        |(x, y, speed)| {
                            json!({"x": x, "y": y, "speed": speed, "error_m": x.hypot(y)})
                        },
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
                // A vehicle world has no truth: the mission's own verdict (touchdown detected,
                // disarmed) is all there is.
                None if self.landed => format!(
                    "  landing         LANDED (the mission detected the touchdown and disarmed; \
                     the true touchdown is not known on hardware), final phase {}\n",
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

/// The simulated loop under `config`: `quadd_sim::SimConfig`'s defaults (the "paper-like"
/// profile) with the daemon's `loop.rate_hz` (the tick and the controller design's sample
/// period), `loop.physics_step_s`, the `sim.imu_*`, `sim.baro_*` and `sim.gust*` keys,
/// `vision.camera_rate_hz`, `mission.hover_height_m` and `failsafe.imu_timeout_s`.
pub fn sim_config(config: &Config) -> SimConfig {
    let s = &config.sim;
    let mut cfg = SimConfig {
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
    cfg.stack.loop_rate_hz = f64::from(config.loop_.rate_hz);
    cfg.stack.camera.frame_rate_hz = config.vision.camera_rate_hz;
    cfg.stack.mission.hover_height_m = config.mission.hover_height_m;
    cfg.stack.health.imu_timeout_s = config.failsafe.imu_timeout_s;
    cfg
}

/// The one definition of a vision run under `config` — the daemon flies it, and
/// `quadrs.run_scenario(name, config=...)` starts from it: seed `sim.seed`, length
/// `duration_s` (0: `sim.duration_s`, and if that is 0 too the scenario's own), start offset
/// drawn within `sim.start_offset_max_m`, hover window after `sim.hover_settle_s`, and the
/// fault schedule of `sim.occlusion_*` (in the descent) and `sim.accel_fault_*` (in the hover).
pub fn vision_options(scenario: VisionScenario, config: &Config, duration_s: f64) -> VisionOptions {
    let s = &config.sim;
    let duration = if duration_s > 0.0 {
        duration_s
    } else {
        s.duration_s
    };
    let mut o = VisionOptions::new(scenario);
    o.config = sim_config(config);
    o.seed = s.seed;
    o.duration_s = (duration > 0.0).then_some(duration);
    o.start_offset_max_m = s.start_offset_max_m;
    o.hover_settle_s = s.hover_settle_s;
    o.record_trace = false;
    o.faults = FaultSchedule {
        occlusion: (s.occlusion_duration_s > 0.0).then_some(Occlusion {
            phase: quadd_controller::mission::Phase::Descend,
            after_phase_s: s.occlusion_after_descent_s,
            duration_s: s.occlusion_duration_s,
        }),
        accel_fault: s
            .accel_fault_body_m_s2
            .iter()
            .any(|v| *v != 0.0)
            .then_some(AccelFault {
                phase: quadd_controller::mission::Phase::Hover,
                after_phase_s: s.accel_fault_after_hover_s,
                offset_body_m_s2: s.accel_fault_body_m_s2,
            }),
    };
    o
}

/// The image logging of `scenario` under `config` (`None`: `log.image_every_n_frames` is 0).
pub fn image_log_config(config: &Config) -> Option<ImageLogConfig> {
    let intr = sim_config(config).stack.camera.intrinsics;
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
/// at `t` [s]: the stack's [`quadd_flight::FlightStack::last_detection`] (`None`: the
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

/// The daemon's side effects of a run on the one stepper: it paces the ticks on its clock and
/// checks for SIGINT/SIGTERM before each, then publishes every tick on iceoryx2, queues it for
/// the MCAP recorder (the stack's inputs first, so replay finds a tick complete at its
/// `/imu`), books the loop timing and runs the daemon's failsafes (tilt limit, deadline
/// misses).
pub struct DaemonObserver<'a, C: Clock> {
    clock: &'a mut C,
    publishers: Option<&'a mut Publishers>,
    recorder: Option<&'a Recorder>,
    config: &'a Config,
    period_us: f64,
    stats: LoopStats,
    events: Vec<Event>,
    transitions: Vec<(f64, u8)>,
    tick_start: u64,
    prev_start: Option<u64>,
    misses_reported: bool,
    image_every: u64,
    frames_seen: u64,
    stop: StopReason,
    final_state: [f64; 12],
    final_t: f64,
    /// The live status line; erased when the observer is dropped, before the summary.
    status: crate::status::StatusLine,
    /// `--gcs`: MAVLink to a ground station.
    gcs: Option<crate::gcs::GcsStream>,
    land_on_first_signal: bool,
    land_signal_seen: bool,
}

impl<'a, C: Clock> DaemonObserver<'a, C> {
    /// An observer for a loop of period `period_s` [s].
    pub fn new(
        clock: &'a mut C,
        publishers: Option<&'a mut Publishers>,
        recorder: Option<&'a Recorder>,
        config: &'a Config,
        period_s: f64,
    ) -> Self {
        let status = crate::status::StatusLine::new(clock.is_realtime());
        Self {
            status,
            gcs: None,
            clock,
            publishers,
            recorder,
            config,
            period_us: period_s * 1e6,
            stats: LoopStats::default(),
            events: Vec::with_capacity(MAX_TRANSITIONS_KEPT),
            transitions: Vec::with_capacity(MAX_TRANSITIONS_KEPT),
            tick_start: 0,
            prev_start: None,
            misses_reported: false,
            image_every: u64::from(config.log.image_every_n_frames),
            frames_seen: 0,
            stop: StopReason::Completed,
            final_state: [0.0; 12],
            final_t: 0.0,
            land_on_first_signal: false,
            land_signal_seen: false,
        }
    }

    /// A real vehicle's signal policy: the first SIGINT/SIGTERM is logged (`stop_requested`)
    /// and the run goes on — the world passes it to the mission as a land request
    /// ([`quadd_sim::session::World::land_requested`]) — and the second stops the run at once.
    #[must_use]
    pub fn land_on_first_signal(mut self) -> Self {
        self.land_on_first_signal = true;
        self
    }

    /// Raises an event from outside the tick (arming, a failsafe the world detected): it is
    /// logged and goes into the summary's events.
    pub fn event(&mut self, e: Event) {
        self.raise(e);
    }

    /// Sets why the run ended (a failsafe the world detected, such as a lost link).
    pub fn set_stop(&mut self, stop: StopReason) {
        self.stop = stop;
    }

    fn raise(&mut self, e: Event) {
        if let Some(r) = self.recorder {
            r.event(&e);
        }
        if self.events.len() < self.events.capacity() {
            self.events.push(e);
        }
    }

    /// Streams every tick to a ground station (`--gcs`).
    #[must_use]
    pub fn with_gcs(mut self, gcs: Option<crate::gcs::GcsStream>) -> Self {
        self.gcs = gcs;
        self
    }

    /// What `--gcs` sent so far.
    pub fn gcs_stats(&self) -> Option<crate::gcs::GcsStats> {
        self.gcs.as_ref().map(crate::gcs::GcsStream::stats)
    }

    /// The loop's outcome, `wall_s` after the start.
    pub fn outcome(self, wall_s: f64) -> RunOutcome {
        RunOutcome {
            stop: self.stop,
            stats: self.stats,
            final_t: self.final_t,
            final_state: self.final_state,
            transitions: self.transitions,
            events: self.events,
            wall_s,
            ipc_send_errors: self.publishers.map_or(0, |p| p.send_errors),
        }
    }

    /// The stack's inputs of the tick (for replay) and the decimated camera image, queued
    /// before the tick's record.
    fn record_inputs(&mut self, tick: &Tick<'_>, image: Option<&opencv::core::Mat>) {
        let Some(r) = self.recorder else {
            return;
        };
        let sensors = tick.sensors;
        if let Some(b) = &sensors.baro {
            r.baro(&BaroPayload {
                t: b.t,
                altitude_m: b.altitude_m,
            });
        }
        if let Some(m) = &tick.out.marker {
            r.detection(&detection_sample(
                sensors.t,
                m.t_capture,
                tick.stack.last_detection(),
            ));
        }
        if let (Some(tc), Some(img)) = (sensors.frame_capture_t, image) {
            if self.image_every > 0
                && self.frames_seen.is_multiple_of(self.image_every)
                && r.logs_images()
                && let Ok(bytes) = img.data_bytes()
            {
                r.image(tc, bytes);
            }
            self.frames_seen += 1;
        }
    }
}

impl<C: Clock> Observer for DaemonObserver<'_, C> {
    fn before_tick(&mut self, k: u64) -> Flow {
        self.tick_start = self.clock.wait_for_tick(k);
        if let Some(sig) = crate::signals::stop_requested() {
            if self.land_on_first_signal && crate::signals::count() < 2 {
                if !self.land_signal_seen {
                    self.land_signal_seen = true;
                    self.stop = StopReason::Signal(sig);
                    self.raise(Event {
                        t: self.final_t,
                        kind: EventKind::Stop,
                        value: f64::from(sig),
                    });
                }
                return Flow::Continue;
            }
            self.raise(Event {
                t: self.final_t,
                kind: EventKind::Stop,
                value: f64::from(sig),
            });
            self.stop = StopReason::Signal(sig);
            return Flow::Stop;
        }
        Flow::Continue
    }

    fn on_tick(&mut self, tick: &Tick<'_>) -> Flow {
        let k = tick.k;
        let end = monotonic_ns();
        let sensors = tick.sensors;
        let t = sensors.t;
        let out = tick.out;
        let image = match tick.camera {
            CameraInput::Image(img) => Some(img),
            _ => None,
        };
        self.record_inputs(tick, image);
        // The frame itself, zero-copy to subscribers of camera/image.
        if let (Some(tc), Some(img), Some(cam)) = (
            sensors.frame_capture_t,
            image,
            self.publishers
                .as_deref_mut()
                .and_then(|p| p.camera.as_mut()),
        ) {
            match img.data_bytes() {
                Ok(bytes) => {
                    cam.publish(tc, bytes);
                }
                Err(_) => cam.errors += 1,
            }
        }
        let (period, compute_us, miss) = self.stats.book(
            self.clock.is_realtime(),
            (
                self.clock.release_ns(k),
                self.prev_start,
                self.tick_start,
                end,
            ),
            self.period_us,
        );
        self.prev_start = Some(self.tick_start);
        if !miss {
            self.misses_reported = false;
        }
        let est = &out.estimate;
        let record = TickRecord {
            truth: tick.truth.map(|x| StateSample {
                t,
                state: (*x).into(),
            }),
            estimate: StateSample {
                t,
                state: est.state.into(),
            },
            command: command_sample(t, out),
            marker: out.marker.map(|m| MarkerSample {
                t: m.t_capture,
                position_ned_m: m.relative_ned_m.into(),
                reproj_err_px: m.reprojection_error_px,
                id: m.id,
                visible: u32::from(m.visible),
            }),
            imu: sensors.imu.map(|i| ImuPayload {
                t,
                gyro: i.gyro.into(),
                accel: i.accel.into(),
                mag: i.mag.into(),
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
        if let Some(p) = self.publishers.as_deref_mut() {
            p.publish(&record);
        }
        if let Some(r) = self.recorder {
            r.tick(&record);
        }
        if let Some(g) = self.gcs.as_mut() {
            g.on_tick(
                t,
                &record.estimate.state,
                &crate::gcs::GcsStatus {
                    armed: out.mission.armed,
                    mode: record.command.mode,
                    failsafe: tick.stack.estimator_fault().is_some()
                        || tick.stack.mission().landed_in_place(),
                    estimator_healthy: tick.stack.estimator_fault().is_none(),
                    compute_fraction: compute_us / self.period_us,
                    marker_ned_m: out
                        .marker
                        .filter(|m| m.visible)
                        .map(|m| m.relative_ned_m.into()),
                },
            );
        }
        // Status line (crate::status): at most every 100 ms, nothing when disabled.
        let misses = self.stats.deadline_misses;
        self.status
            .maybe_show(end, || crate::status::StatusSnapshot {
                t_s: t,
                phase: out.mission.phase.name(),
                mode: record.command.mode,
                altitude_m: -est.state[state::Z],
                marker_seen: Some(est.marker_visible),
                link: None,
                deadline_misses: misses,
            });
        if let Some(tr) = out.command.transition {
            let mode = tr.to.number();
            if self.transitions.len() < self.transitions.capacity() {
                self.transitions.push((tr.t, mode));
            }
            self.raise(Event {
                t: tr.t,
                kind: EventKind::ModeSwitch,
                value: f64::from(mode),
            });
        }
        if let Some((tf, why)) = tick.new_estimator_fault {
            self.raise(Event {
                t: tf,
                kind: EventKind::EstimatorInvalid,
                value: f64::from(why as u8),
            });
        }
        if let Some(tr) = out.mission.transition {
            self.raise(Event {
                t: tr.t,
                kind: EventKind::Phase,
                value: f64::from(tr.to as u8),
            });
        }
        if let Some(after) = tick.truth_after {
            self.final_state = after.x.into();
        } else {
            self.final_state = est.state.into();
        }
        self.final_t = tick.t_after;
        // Failsafes: the tilt of the vehicle (the truth in simulation, else the estimate).
        let x = tick.truth.map_or(est.state, |x| *x);
        let tilt = x[state::PHI].abs().max(x[state::THETA].abs());
        if tilt > self.config.failsafe.max_tilt_rad {
            self.raise(Event {
                t,
                kind: EventKind::TiltLimit,
                value: tilt,
            });
            self.stop = StopReason::Failsafe(EventKind::TiltLimit);
            return Flow::Stop;
        }
        if self.stats.consecutive_misses() >= self.config.failsafe.max_consecutive_deadline_misses
            && !self.misses_reported
        {
            self.misses_reported = true;
            self.raise(Event {
                t,
                kind: EventKind::DeadlineMisses,
                value: f64::from(self.stats.consecutive_misses()),
            });
            // Drop the optional work: no more camera images in the log.
            if let Some(r) = self.recorder.filter(|r| r.logs_images()) {
                let queued = r.stop_images();
                self.raise(Event {
                    t,
                    kind: EventKind::ImageLoggingStopped,
                    value: queued as f64,
                });
            }
            if self.config.failsafe.abort_on_deadline_misses {
                self.stop = StopReason::Failsafe(EventKind::DeadlineMisses);
                return Flow::Stop;
            }
        }
        Flow::Continue
    }
}

/// Runs `scenario` for `duration_s` (0: `sim.duration_s` or the scenario's own) on `clock`:
/// the scenario's [`VisionOptions::session`] driven by a [`DaemonObserver`].
pub fn run<C: Clock>(
    scenario: VisionScenario,
    config: &Config,
    duration_s: f64,
    clock: &mut C,
    publishers: Option<&mut Publishers>,
    recorder: Option<&Recorder>,
    gcs: Option<crate::gcs::GcsStream>,
) -> Result<(RunOutcome, VisionResult), VisionRunError> {
    let opts = vision_options(scenario, config, duration_s);
    let mut session = opts.session()?;
    let period_s = opts.config.tick_s();
    let wall0 = monotonic_ns();
    let mut observer =
        DaemonObserver::new(clock, publishers, recorder, config, period_s).with_gcs(gcs);
    let end = session.run(&mut observer)?;
    debug_assert!(end != End::WorldEnded, "a simulated world never runs out");
    let mut metrics = session.metrics();
    metrics.start_ne_m = opts.start();
    let mut result = VisionResult::from_metrics(scenario, &metrics);
    result.gcs = observer.gcs_stats();
    let outcome = observer.outcome((monotonic_ns() - wall0) as f64 * 1e-9);
    Ok((outcome, result))
}
