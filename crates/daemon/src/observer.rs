//! The daemon's observer of the one stepper ([`quadd_sim::session::Session`]), for every
//! onboard part it flies: the flight stack (`hover`, `landing`, `--hardware`) and the paper's
//! state-feedback controller (Examples 1–3).
//!
//! Before each tick it waits for the tick's release on its clock (lockstep or real time) and
//! checks for SIGINT/SIGTERM; after it, it publishes the tick on iceoryx2, queues it for the
//! MCAP recorder, books the loop timing, shows the status line, streams to `--gcs`, raises the
//! tick's events and runs the daemon's failsafes (tilt limit, deadline misses). What differs
//! between onboard parts — which record a tick makes, which inputs are logged for replay — is
//! the [`Logged`] trait.
//!
//! **Paper profile.** The estimate is the state feedback (the truth), `/vision/marker` is
//! published at the camera rate with `visible = 0` (there is no camera in these scenarios), and
//! the command's rotor speeds are √(H⁻¹ [u, M]), never saturated.
//!
//! **Determinism.** The same configuration and seed give bit-identical state, command, marker
//! and IMU messages in lockstep and in real time: the physics and the onboard software only see
//! simulated time. `/loop/timing` carries wall-clock measurements and differs between runs.

use opencv::prelude::MatTraitConstManual;
use quadd_dynamics::state;
use quadd_flight::paper::StateFeedback;
use quadd_flight::stack::{CameraInput, FlightStack};
use quadd_sim::session::{Flow, Observer, Onboard, Tick};

use crate::clock::{Clock, monotonic_ns};
use crate::executor::{LoopStats, MAX_TRANSITIONS_KEPT, RunOutcome, StopReason};
use crate::ipc::Publishers;
use quadd_config::Config;
use quadd_log::recorder::Recorder;
use quadd_log::topics::{
    BaroPayload, CommandSample, Event, EventKind, ImuPayload, MarkerSample, StateSample,
    TickRecord, TimingSample,
};

/// What a tick of an onboard part puts in the log, on iceoryx2, on the status line and to the
/// ground station.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickView {
    /// The state the controller used (pinned order).
    pub estimate: [f64; 12],
    /// The command.
    pub command: CommandSample,
    /// The camera frame processed in this tick, if any.
    pub marker: Option<MarkerSample>,
    /// The tick's IMU sample, if any.
    pub imu: Option<ImuPayload>,
    /// A mode switch decided in this tick: (time [s], new mode).
    pub mode_switch: Option<(f64, u8)>,
    /// A mission phase change in this tick: (time [s], new phase number).
    pub phase_change: Option<(f64, u8)>,
    /// The mission phase's name (empty without a mission).
    pub phase: &'static str,
    /// Whether the marker is seen now (`None` without a camera).
    pub marker_seen: Option<bool>,
    /// Motors armed.
    pub armed: bool,
    /// A failsafe is in force.
    pub failsafe: bool,
    /// The estimator health monitor's verdict.
    pub estimator_healthy: bool,
}

/// How the daemon logs an onboard part's ticks.
pub trait Logged: Onboard + Sized {
    /// The tick's record, under the run's `config`.
    fn view(tick: &Tick<'_, Self>, config: &Config) -> TickView;

    /// The tick's inputs beyond its record (what replay needs) and its camera image, logged
    /// and published before the record. Nothing by default.
    fn log_inputs(_tick: &Tick<'_, Self>, _log: &mut InputLog<'_, '_>) {}
}

/// Where [`Logged::log_inputs`] writes: the recorder, the publishers, and the image decimation.
pub struct InputLog<'r, 'p> {
    /// The MCAP recorder.
    pub recorder: Option<&'r Recorder>,
    /// The iceoryx2 publishers.
    pub publishers: Option<&'p mut Publishers>,
    /// Log every n-th camera frame (0: none).
    pub image_every: u64,
    /// Camera frames seen so far.
    pub frames_seen: &'p mut u64,
}

impl Logged for FlightStack {
    fn view(tick: &Tick<'_, Self>, _config: &Config) -> TickView {
        let (t, out, stack) = (tick.sensors.t, tick.out, tick.stack);
        let est = &out.estimate;
        TickView {
            estimate: est.state.into(),
            command: CommandSample::of_stack(t, out),
            marker: out.marker.map(|m| MarkerSample {
                t: m.t_capture,
                position_ned_m: m.relative_ned_m.into(),
                reproj_err_px: m.reprojection_error_px,
                id: m.id,
                visible: u32::from(m.visible),
            }),
            imu: tick.sensors.imu.map(|i| ImuPayload {
                t,
                gyro: i.gyro.into(),
                accel: i.accel.into(),
                mag: i.mag.into(),
            }),
            mode_switch: out.command.transition.map(|tr| (tr.t, tr.to.number())),
            phase_change: out.mission.transition.map(|tr| (tr.t, tr.to as u8)),
            phase: out.mission.phase.name(),
            marker_seen: Some(est.marker_visible),
            armed: out.mission.armed,
            failsafe: stack.estimator_fault().is_some() || stack.mission().landed_in_place(),
            estimator_healthy: stack.estimator_fault().is_none(),
        }
    }

    /// The stack's inputs (for replay: `/baro`, `/vision/detection`), the decimated camera
    /// image for the log, and the frame itself, zero-copy to subscribers of `camera/image`.
    fn log_inputs(tick: &Tick<'_, Self>, log: &mut InputLog<'_, '_>) {
        let sensors = tick.sensors;
        let image = match tick.camera {
            CameraInput::Image(img) => Some(img),
            _ => None,
        };
        if let Some(r) = log.recorder {
            if let Some(b) = &sensors.baro {
                r.baro(&BaroPayload {
                    t: b.t,
                    altitude_m: b.altitude_m,
                });
            }
            if let Some(m) = &tick.out.marker {
                r.detection(&quadd_log::topics::DetectionSample::of_markers(
                    sensors.t,
                    m.t_capture,
                    tick.stack.last_detection(),
                ));
            }
            if let (Some(tc), Some(img)) = (sensors.frame_capture_t, image) {
                if log.image_every > 0
                    && log.frames_seen.is_multiple_of(log.image_every)
                    && r.logs_images()
                    && let Ok(bytes) = img.data_bytes()
                {
                    r.image(tc, bytes);
                }
                *log.frames_seen += 1;
            }
        }
        if let (Some(tc), Some(img), Some(cam)) = (
            sensors.frame_capture_t,
            image,
            log.publishers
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
    }
}

impl Logged for StateFeedback {
    fn view(tick: &Tick<'_, Self>, config: &Config) -> TickView {
        let (k, input, out) = (tick.k, tick.sensors, tick.out);
        let t = input.t;
        // A camera frame is due when the camera's frame counter advances.
        let frame = |k: u64| {
            (k as f64 * config.camera.rate_hz / f64::from(config.loop_.rate_hz)).floor() as u64
        };
        let frame_due = k == 0 || frame(k) != frame(k - 1);
        TickView {
            estimate: input.state.into(),
            command: CommandSample::of_paper(out),
            marker: frame_due.then_some(MarkerSample {
                t,
                position_ned_m: [0.0; 3],
                reproj_err_px: 0.0,
                id: config.pad.markers.first().map_or(0, |m| m.id),
                visible: 0,
            }),
            imu: input.imu.map(|i| ImuPayload {
                t,
                gyro: i.gyro.into(),
                accel: i.accel.into(),
                mag: i.mag.into(),
            }),
            mode_switch: out.transition.map(|tr| (tr.t, tr.to.number())),
            phase_change: None,
            phase: "",
            marker_seen: None,
            armed: true,
            failsafe: false,
            estimator_healthy: true,
        }
    }
}

/// The daemon's side effects of a run on the one stepper (see the [module docs](self)): the
/// onboard part's inputs are queued before the tick's record, so replay finds a tick complete
/// at its `/imu`.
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
            failure: None,
        }
    }
}

impl<C: Clock, S: Logged> Observer<S> for DaemonObserver<'_, C> {
    fn before_tick(&mut self, k: u64) -> Flow {
        self.tick_start = self.clock.wait_for_tick(k);
        if let Some(sig) = quadd_process::signals::stop_requested() {
            if self.land_on_first_signal && quadd_process::signals::count() < 2 {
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

    fn on_tick(&mut self, tick: &Tick<'_, S>) -> Flow {
        let k = tick.k;
        let end = monotonic_ns();
        let t = S::input_time(tick.sensors);
        let view = S::view(tick, self.config);
        S::log_inputs(
            tick,
            &mut InputLog {
                recorder: self.recorder,
                publishers: self.publishers.as_deref_mut(),
                image_every: self.image_every,
                frames_seen: &mut self.frames_seen,
            },
        );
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
        let record = TickRecord {
            truth: tick.truth.map(|x| StateSample {
                t,
                state: (*x).into(),
            }),
            estimate: StateSample {
                t,
                state: view.estimate,
            },
            command: view.command,
            marker: view.marker,
            imu: view.imu,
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
                    armed: view.armed,
                    mode: record.command.mode,
                    failsafe: view.failsafe,
                    estimator_healthy: view.estimator_healthy,
                    compute_fraction: compute_us / self.period_us,
                    marker_ned_m: view
                        .marker
                        .filter(|m| m.visible != 0)
                        .map(|m| m.position_ned_m),
                },
            );
        }
        // Status line (crate::status): at most every 100 ms, nothing when disabled.
        let misses = self.stats.deadline_misses;
        self.status
            .maybe_show(end, || crate::status::StatusSnapshot {
                t_s: t,
                phase: view.phase,
                mode: record.command.mode,
                altitude_m: -view.estimate[state::Z],
                marker_seen: view.marker_seen,
                link: tick.link,
                deadline_misses: misses,
            });
        if let Some((t_switch, mode)) = view.mode_switch {
            if self.transitions.len() < self.transitions.capacity() {
                self.transitions.push((t_switch, mode));
            }
            self.raise(Event {
                t: t_switch,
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
        if let Some((t_phase, phase)) = view.phase_change {
            self.raise(Event {
                t: t_phase,
                kind: EventKind::Phase,
                value: f64::from(phase),
            });
        }
        self.final_state = tick
            .truth_after
            .map_or(view.estimate, |after| after.x.into());
        self.final_t = tick.t_after;
        // Failsafes: the tilt of the vehicle (the truth in simulation, else the estimate).
        let x: [f64; 12] = tick.truth.map_or(view.estimate, |x| (*x).into());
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
