//! The 200 Hz executor. Each tick runs its stages in a fixed order:
//!
//! 1. **sensors in** — the world advances to the tick time (lockstep, `loop.physics_step_s`
//!    sub-steps) and the IMU is sampled;
//! 2. **vision** — a marker observation when a camera frame is due (`vision.camera_rate_hz`);
//! 3. **estimator** — the state the controller will use;
//! 4. **supervisor / controller** — mode decision and the law's wrench ([`control_stage`]);
//! 5. **allocation** — H⁻¹ of eq. (12) to rotor speeds;
//! 6. **actuators out** — the command is handed to the world (for the paper profile, the
//!    controller with its updated supervisor, evaluated continuously until the next tick);
//!
//! then the tick's messages are published on iceoryx2 and queued for the recorder, and the
//! failsafes are checked. The tick's own code does not allocate (a unit test counts), does no
//! blocking I/O (the recorder queue never blocks in real time) and reports every failure as a
//! value. One exception sits inside iceoryx2 0.10: each loaned sample allocates one small `Rc`
//! (48 B, `ChunkMutSharedState::new`), i.e. 6–7 small allocations per tick from the
//! publishers; the test pins that count so any further allocation fails it.
//!
//! **Paper profile** (Examples 1–3): the estimator stage is state feedback, estimate = truth,
//! as in the paper; the vision stage publishes `/vision/marker` at the camera rate with
//! `visible = 0` (there is no camera in these scenarios); actuators are ideal, so the command's
//! rotor speeds are √(H⁻¹ [u, M]) and never saturate.
//!
//! **Determinism.** The same configuration and seed give bit-identical state, command, marker
//! and IMU messages in lockstep and in real time: the physics and the controller only see
//! simulated time. `/loop/timing` carries wall-clock measurements and differs between runs.

use quadd_controller::supervisor::Transition;
use quadd_controller::{Controller, ControllerError, Setpoint};
use quadd_dynamics::integrate::AdaptiveConfig;
use quadd_dynamics::mixer::speeds_from_squares;
use quadd_dynamics::state;

use crate::clock::{Clock, monotonic_ns};
use crate::config::Config;
use crate::ipc::Publishers;
use crate::recorder::Recorder;
use crate::scenario::PaperScenario;
use crate::stats::Histogram;
use crate::topics::{
    CommandSample, Event, EventKind, ImuPayload, MarkerSample, StateSample, TickRecord,
    TimingSample,
};
use crate::world::{PaperWorld, WorldError};

/// Why a run ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StopReason {
    /// All ticks ran.
    Completed,
    /// SIGINT or SIGTERM (the signal number).
    Signal(i32),
    /// A failsafe aborted the run (mission failed).
    Failsafe(EventKind),
}

/// A failure inside the tick that ends the run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TickError {
    /// The simulated world failed.
    #[error(transparent)]
    World(#[from] WorldError),
    /// The controller failed.
    #[error("controller failed at t = {t} s: {source}")]
    Controller {
        /// Tick time [s].
        t: f64,
        /// The cause.
        source: ControllerError,
    },
}

/// Stages 4 and 5 for the paper profile: supervisor update at sample time `t` on the estimate
/// `x`, the active law's wrench, and the ideal-actuator allocation. Pure apart from the
/// controller's own state; [`crate::replay`] calls the same function on logged estimates.
pub fn control_stage(
    controller: &mut Controller,
    t: f64,
    x: &StateSample,
    setpoint: &Setpoint,
) -> Result<(CommandSample, Option<Transition>), ControllerError> {
    let xs = quadd_dynamics::State::from(x.state);
    let transition = controller.update_mode(t, &xs, setpoint)?;
    let w = controller.wrench(t, &xs, setpoint)?;
    let omega = speeds_from_squares(&controller.allocator().unconstrained(w.u, &w.moments));
    Ok((
        CommandSample {
            t,
            u: w.u,
            moments: [w.moments.x, w.moments.y, w.moments.z],
            omega,
            mode: u32::from(controller.mode().number()),
            saturated: 0,
        },
        transition,
    ))
}

/// Loop statistics of a run.
#[derive(Debug, Clone, Default)]
pub struct LoopStats {
    /// Ticks run.
    pub ticks: u64,
    /// Tick periods [µs] (simulated in lockstep, wall-clock in real time).
    pub period: Histogram,
    /// Wall-clock compute time of the stages [µs].
    pub compute: Histogram,
    /// Start latency after the release time [µs] (real time only).
    pub latency: Histogram,
    /// Ticks that missed their deadline.
    pub deadline_misses: u64,
    /// Largest run of consecutive misses.
    pub max_consecutive_misses: u32,
    consecutive: u32,
}

impl LoopStats {
    /// Books one tick that started at `start_ns` (released at `release_ns`, the previous tick
    /// started at `prev_start_ns`) and finished its stages at `end_ns`, for nominal period
    /// `period_us`. Returns (period [µs], compute [µs], deadline missed). A tick misses its
    /// deadline when its start latency plus compute exceeds the period. No allocation.
    pub fn book(
        &mut self,
        realtime: bool,
        (release_ns, prev_start_ns, start_ns, end_ns): (u64, Option<u64>, u64, u64),
        period_us: f64,
    ) -> (f64, f64, bool) {
        let compute_us = end_ns.saturating_sub(start_ns) as f64 * 1e-3;
        let (period, late_us) = if realtime {
            let p = prev_start_ns.map_or(period_us, |p| start_ns.saturating_sub(p) as f64 * 1e-3);
            (p, start_ns.saturating_sub(release_ns) as f64 * 1e-3)
        } else {
            (period_us, 0.0)
        };
        let miss = late_us + compute_us > period_us;
        self.ticks += 1;
        self.period.add(period);
        self.compute.add(compute_us);
        if realtime {
            self.latency.add(late_us);
        }
        if miss {
            self.deadline_misses += 1;
            self.consecutive += 1;
            self.max_consecutive_misses = self.max_consecutive_misses.max(self.consecutive);
        } else {
            self.consecutive = 0;
        }
        (period, compute_us, miss)
    }

    /// Current run of consecutive misses.
    pub fn consecutive_misses(&self) -> u32 {
        self.consecutive
    }
}

/// The outcome of [`Executor::run`].
#[derive(Debug, Clone)]
pub struct RunOutcome {
    /// Why it ended.
    pub stop: StopReason,
    /// Loop statistics.
    pub stats: LoopStats,
    /// Last tick time [s].
    pub final_t: f64,
    /// Last true state.
    pub final_state: [f64; 12],
    /// Mode switches (t [s], new mode), at most [`MAX_TRANSITIONS_KEPT`] kept.
    pub transitions: Vec<(f64, u8)>,
    /// Events raised.
    pub events: Vec<Event>,
    /// Wall-clock duration of the loop [s].
    pub wall_s: f64,
    /// iceoryx2 sends that failed.
    pub ipc_send_errors: u64,
}

/// Transitions and events kept in memory for the summary (preallocated; more are only logged).
pub const MAX_TRANSITIONS_KEPT: usize = 64;

/// The executor of a paper-profile scenario.
#[derive(Debug)]
pub struct Executor {
    world: PaperWorld,
    controller: Controller,
    setpoint: Setpoint,
    period_s: f64,
    rate_hz: f64,
    camera_rate_hz: f64,
    marker_id: i32,
    last_frame: Option<u64>,
    max_tilt_rad: f64,
    max_misses: u32,
    abort_on_misses: bool,
    publishers: Option<Publishers>,
    recorder: Option<Recorder>,
}

impl Executor {
    /// An executor for `scenario` under `config`, publishing on `publishers` and recording to
    /// `recorder` when given.
    pub fn new(
        scenario: &PaperScenario,
        config: &Config,
        publishers: Option<Publishers>,
        recorder: Option<Recorder>,
    ) -> Result<Self, ControllerError> {
        let controller = Controller::new(&scenario.controller, &config.vehicle)?;
        let integrator = AdaptiveConfig {
            rtol: config.sim.rtol,
            atol: config.sim.atol,
            h_max: config.sim.h_max_s,
            h_init: config.sim.h_max_s.min(1e-4),
            ..AdaptiveConfig::default()
        };
        let world = PaperWorld::new(
            config.vehicle,
            scenario.disturbances.clone(),
            integrator,
            scenario.initial,
            controller,
            scenario.setpoint,
            (config.sim.imu(), config.sim.seed),
            config.loop_.physics_step_s,
            config.loop_.substeps(),
        );
        Ok(Self {
            world,
            controller,
            setpoint: scenario.setpoint,
            period_s: config.loop_.period_s(),
            rate_hz: f64::from(config.loop_.rate_hz),
            camera_rate_hz: config.vision.camera_rate_hz,
            marker_id: config.vision.marker_id,
            last_frame: None,
            max_tilt_rad: config.failsafe.max_tilt_rad,
            max_misses: config.failsafe.max_consecutive_deadline_misses,
            abort_on_misses: config.failsafe.abort_on_deadline_misses,
            publishers,
            recorder,
        })
    }

    /// Takes the recorder back (to finish the file after the run).
    pub fn take_recorder(&mut self) -> Option<Recorder> {
        self.recorder.take()
    }

    /// Stages 1–6 of tick `k` (see the [module docs](self)); the timing is filled in later.
    pub fn stages(&mut self, k: u64) -> Result<(TickRecord, Option<Transition>), TickError> {
        let t = self.world.tick_time(k);
        // 1. Sensors in.
        self.world.advance_to_tick(k)?;
        let truth = StateSample {
            t,
            state: self.world.state().into(),
        };
        let imu = self.world.sample_imu(self.period_s)?;
        let imu = ImuPayload {
            t,
            gyro: imu.gyro.into(),
            accel: imu.accel.into(),
            mag: imu.mag.into(),
        };
        // 2. Vision: a frame is due when the camera's frame counter advances.
        let frame = (k as f64 * self.camera_rate_hz / self.rate_hz).floor() as u64;
        let marker = (self.last_frame != Some(frame)).then(|| {
            self.last_frame = Some(frame);
            MarkerSample {
                t,
                position_ned_m: [0.0; 3],
                reproj_err_px: 0.0,
                id: self.marker_id,
                visible: 0,
            }
        });
        // 3. Estimator: state feedback (paper profile).
        let estimate = truth;
        // 4.–5. Supervisor, law, allocation.
        let (command, transition) =
            control_stage(&mut self.controller, t, &estimate, &self.setpoint)
                .map_err(|source| TickError::Controller { t, source })?;
        // 6. Actuators out: the continuous law until the next tick.
        self.world.set_law(&self.controller);
        Ok((
            TickRecord {
                truth: Some(truth),
                estimate,
                command,
                marker,
                imu: Some(imu),
                timing: TimingSample {
                    t,
                    period_us: 0.0,
                    compute_us: 0.0,
                    tick: k,
                    deadline_miss: 0,
                    reserved: 0,
                },
            },
            transition,
        ))
    }

    fn raise(&self, events: &mut Vec<Event>, e: Event) {
        if let Some(r) = &self.recorder {
            r.event(&e);
        }
        if events.len() < events.capacity() {
            events.push(e);
        }
    }

    /// Runs ticks `0..=last_tick` on `clock` (tick `last_tick` is at the scenario's end time).
    pub fn run<C: Clock>(
        &mut self,
        clock: &mut C,
        last_tick: u64,
    ) -> Result<RunOutcome, TickError> {
        let period_us = self.period_s * 1e6;
        let mut stats = LoopStats::default();
        let mut transitions = Vec::with_capacity(MAX_TRANSITIONS_KEPT);
        let mut events = Vec::with_capacity(MAX_TRANSITIONS_KEPT);
        let mut prev_start: Option<u64> = None;
        let mut stop = StopReason::Completed;
        let mut final_state = [0.0; 12];
        let mut final_t = 0.0;
        let mut misses_reported = false;
        let wall0 = monotonic_ns();
        // Status line (crate::status): erased when it drops, before the caller's summary.
        let mut status = crate::status::StatusLine::new(clock.is_realtime());
        for k in 0..=last_tick {
            let start = clock.wait_for_tick(k);
            if let Some(sig) = crate::signals::stop_requested() {
                let e = Event {
                    t: final_t,
                    kind: EventKind::Stop,
                    value: f64::from(sig),
                };
                self.raise(&mut events, e);
                stop = StopReason::Signal(sig);
                break;
            }
            let result = self.stages(k);
            let (mut record, transition) = match result {
                Ok(v) => v,
                Err(err) => {
                    let e = Event {
                        t: self.world.t(),
                        kind: EventKind::EstimatorInvalid,
                        value: f64::NAN,
                    };
                    self.raise(&mut events, e);
                    return Err(err);
                }
            };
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
            record.timing.period_us = period;
            record.timing.compute_us = compute_us;
            record.timing.deadline_miss = u32::from(miss);
            if let Some(p) = &mut self.publishers {
                p.publish(&record);
            }
            if let Some(r) = &self.recorder {
                r.tick(&record);
            }
            // Status line (crate::status): at most every 100 ms, nothing when disabled.
            status.maybe_show(end, || crate::status::StatusSnapshot {
                t_s: record.timing.t,
                phase: "",
                mode: record.command.mode,
                altitude_m: -record.estimate.state[state::Z],
                marker_seen: None,
                link: None,
                deadline_misses: stats.deadline_misses,
            });
            final_state = record.truth.unwrap_or(record.estimate).state;
            final_t = record.timing.t;
            if let Some(tr) = transition {
                let mode = tr.to.number();
                if transitions.len() < transitions.capacity() {
                    transitions.push((tr.t, mode));
                }
                let e = Event {
                    t: tr.t,
                    kind: EventKind::ModeSwitch,
                    value: f64::from(mode),
                };
                self.raise(&mut events, e);
            }
            // Failsafes.
            let est = &record.estimate.state;
            let tilt = est[state::PHI].abs().max(est[state::THETA].abs());
            if !est.iter().all(|v| v.is_finite()) {
                let e = Event {
                    t: final_t,
                    kind: EventKind::EstimatorInvalid,
                    value: f64::NAN,
                };
                self.raise(&mut events, e);
                stop = StopReason::Failsafe(EventKind::EstimatorInvalid);
                break;
            }
            if tilt > self.max_tilt_rad {
                let e = Event {
                    t: final_t,
                    kind: EventKind::TiltLimit,
                    value: tilt,
                };
                self.raise(&mut events, e);
                stop = StopReason::Failsafe(EventKind::TiltLimit);
                break;
            }
            if stats.consecutive >= self.max_misses && !misses_reported {
                misses_reported = true;
                let e = Event {
                    t: final_t,
                    kind: EventKind::DeadlineMisses,
                    value: f64::from(stats.consecutive),
                };
                self.raise(&mut events, e);
                if self.abort_on_misses {
                    stop = StopReason::Failsafe(EventKind::DeadlineMisses);
                    break;
                }
            }
        }
        Ok(RunOutcome {
            stop,
            stats,
            final_t,
            final_state,
            transitions,
            events,
            wall_s: (monotonic_ns() - wall0) as f64 * 1e-9,
            ipc_send_errors: self.publishers.as_ref().map_or(0, |p| p.send_errors),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recorder::Recorder;
    use crate::scenario::ScenarioName;
    use quadd_controller::scenario::{Scenario, ScenarioOptions, run_scenario};
    use std::alloc::{GlobalAlloc, Layout, System};
    use std::cell::Cell;
    use std::sync::atomic::{AtomicU64, Ordering};

    /// Counts allocations made by a thread while its `TRACK` flag is set.
    struct Counting;

    static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
    thread_local! {
        static TRACK: Cell<bool> = const { Cell::new(false) };
    }

    // SAFETY: forwards to the system allocator; the counter is a relaxed atomic.
    unsafe impl GlobalAlloc for Counting {
        unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
            if TRACK.with(Cell::get) {
                ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
            }
            // SAFETY: same contract as the caller's.
            unsafe { System.alloc(layout) }
        }

        unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
            // SAFETY: same contract as the caller's.
            unsafe { System.dealloc(ptr, layout) }
        }

        unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
            if TRACK.with(Cell::get) {
                ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
            }
            // SAFETY: same contract as the caller's.
            unsafe { System.realloc(ptr, layout, new_size) }
        }
    }

    #[global_allocator]
    static GLOBAL: Counting = Counting;

    #[test]
    fn the_tick_does_not_allocate_apart_from_iceoryx2s_per_sample_loan() {
        // GIVEN an executor with its iceoryx2 publishers and recorder, past start-up,
        let config = Config::default();
        let scenario = PaperScenario::new(ScenarioName::Example3, &config).unwrap();
        let instance = format!("unit_alloc_{}", std::process::id());
        crate::ipc::quiet_logs();
        let publishers =
            Publishers::new(crate::ipc::create_node(&instance).unwrap(), &instance).unwrap();
        let path = std::env::temp_dir().join(format!("quadd-alloc-{}.mcap", std::process::id()));
        let recorder = Recorder::start(&crate::recorder::RecorderConfig {
            path: path.clone(),
            chunk_size_bytes: 64 * 1024,
            zstd_level: 3,
            queue_capacity: 4096,
            drop_when_full: true,
            metadata: std::collections::BTreeMap::new(),
        })
        .unwrap();
        let mut exec = Executor::new(&scenario, &config, Some(publishers), Some(recorder)).unwrap();
        let mut stats = LoopStats::default();
        // Allocations of (stages + timing, iceoryx2 publish, recorder enqueue); samples sent.
        let mut counts = [0u64; 3];
        let mut samples = 0u64;
        let mut tick = |exec: &mut Executor, k: u64, counts: &mut [u64; 3]| {
            let a0 = ALLOCATIONS.load(Ordering::Relaxed);
            let start = crate::clock::monotonic_ns();
            let (mut r, _) = exec.stages(k).unwrap();
            let (period, compute, miss) = stats.book(
                false,
                (start, None, start, crate::clock::monotonic_ns()),
                5000.0,
            );
            r.timing.period_us = period;
            r.timing.compute_us = compute;
            r.timing.deadline_miss = u32::from(miss);
            let a1 = ALLOCATIONS.load(Ordering::Relaxed);
            exec.publishers.as_mut().unwrap().publish(&r);
            let a2 = ALLOCATIONS.load(Ordering::Relaxed);
            exec.recorder.as_ref().unwrap().tick(&r);
            let a3 = ALLOCATIONS.load(Ordering::Relaxed);
            counts[0] += a1 - a0;
            counts[1] += a2 - a1;
            counts[2] += a3 - a2;
            6 + u64::from(r.marker.is_some())
        };
        for k in 0..10 {
            tick(&mut exec, k, &mut counts);
        }
        counts = [0; 3];
        // WHEN it ticks through the torque pulse (5-7 s) and the mode switch (8 s),
        TRACK.with(|t| t.set(true));
        for k in 980..1700 {
            samples += tick(&mut exec, k, &mut counts);
        }
        TRACK.with(|t| t.set(false));
        // THEN the stages, the loop bookkeeping and the recorder queue never allocate, and
        // publishing allocates exactly what iceoryx2 0.10 itself allocates per loaned sample
        // (one `Rc` of its chunk state, `ChunkMutSharedState::new`) and nothing more.
        assert_eq!(counts[0], 0, "stages");
        assert_eq!(counts[2], 0, "recorder");
        assert_eq!(counts[1], samples, "iceoryx2 publish");
        exec.take_recorder().unwrap().finish().unwrap();
        let _ = std::fs::remove_file(path);
    }

    /// The estimate and command of every tick of `name` over `duration_s`.
    fn ticks(name: ScenarioName, duration_s: f64) -> Vec<TickRecord> {
        let config = Config::default();
        let scenario = PaperScenario::new(name, &config).unwrap();
        let mut exec = Executor::new(&scenario, &config, None, None).unwrap();
        let last = (duration_s * 200.0).round() as u64;
        (0..=last).map(|k| exec.stages(k).unwrap().0).collect()
    }

    #[test]
    fn the_executor_reproduces_the_controller_crates_paper_examples() {
        // GIVEN the controller crate's own runner of the examples (supervisor at 1 kHz),
        // WHEN the executor runs the same scenarios with 200 Hz ticks,
        // THEN states and commands agree to integration accuracy at every tick, through
        // Example 1's large initial tilt and Example 3's pulse (5-7 s) and switch (8 s).
        for (name, reference, duration) in [
            (ScenarioName::Example1, Scenario::Example1, 2.0),
            (ScenarioName::Example3, Scenario::Example3, 9.0),
        ] {
            let ours = ticks(name, duration);
            let options = ScenarioOptions {
                duration_s: Some(duration),
                ..ScenarioOptions::default()
            };
            let trace = run_scenario(reference, &options).unwrap();
            let (mut dx, mut du) = (0.0f64, 0.0f64);
            for (k, r) in ours.iter().enumerate() {
                let j = k * 5;
                assert!((trace.t[j] - r.estimate.t).abs() < 1e-12);
                assert_eq!(
                    u8::try_from(r.command.mode).unwrap(),
                    trace.mode[j],
                    "t = {}",
                    r.estimate.t
                );
                for i in 0..12 {
                    dx = dx.max((r.estimate.state[i] - trace.state[j][i]).abs());
                }
                du = du.max((r.command.u - trace.u[j]).abs());
                for i in 0..3 {
                    du = du.max((r.command.moments[i] - trace.moments[j][i]).abs());
                }
            }
            assert!(dx < 1e-6 && du < 1e-4, "{name:?}: state {dx}, command {du}");
        }
    }
}
