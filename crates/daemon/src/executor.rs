//! The daemon's loop: every run — `--sim` (paper examples and vision scenarios), replay and
//! `--hardware` — is one [`quadd_sim::session::Session`] driven by the daemon's observer
//! ([`crate::observer::DaemonObserver`]). Each tick runs its stages in a fixed order:
//!
//! 1. **sensors in** — the world advances to the tick time (lockstep, `loop.physics_step_s`
//!    sub-steps) and its sensors are sampled;
//! 2. **vision** — a marker observation when a camera frame is due (`camera.rate_hz`);
//! 3. **estimator** — the state the controller will use (the truth in the paper profile, as in
//!    the paper);
//! 4. **supervisor / controller** — mission setpoint, mode decision and the law's wrench;
//! 5. **allocation** — H⁻¹ of eq. (12) to rotor speeds;
//! 6. **actuators out** — the command is handed to the world (for the paper profile, the
//!    controller with its updated supervisor, evaluated continuously until the next tick);
//!
//! then the tick's messages are published on iceoryx2 and queued for the recorder, and the
//! failsafes are checked. This module holds what every run reports: why it stopped
//! ([`StopReason`]), its loop statistics ([`LoopStats`]) and outcome ([`RunOutcome`]), and
//! [`run_paper`], the paper examples' run.
//!
//! The tick's own code does not allocate (a unit test counts), does no blocking I/O (the
//! recorder queue never blocks in real time) and reports every failure as a value. One
//! exception sits inside iceoryx2 0.10: each loaned sample allocates one small `Rc` (48 B,
//! `ChunkMutSharedState::new`), i.e. 6–7 small allocations per tick from the publishers; the
//! test pins that count so any further allocation fails it.

use quadd_sim::SimError;
use quadd_sim::paper::PaperRun;

use crate::clock::{Clock, monotonic_ns};
use crate::ipc::Publishers;
use crate::observer::DaemonObserver;
use crate::stats::Histogram;
use quadd_config::Config;
use quadd_log::recorder::Recorder;
use quadd_log::topics::{Event, EventKind};

/// Why a run ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StopReason {
    /// All ticks ran.
    Completed,
    /// SIGINT or SIGTERM (the signal number).
    Signal(i32),
    /// A failsafe aborted the run (mission failed).
    Failsafe(EventKind),
    /// The control law or the simulation failed mid-run (the Euler singularity, a non-finite
    /// state); [`RunOutcome::failure`] says how. The log and the summary are still written;
    /// exit 1.
    Failed,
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

/// The outcome of a run.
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
    /// How the run failed ([`StopReason::Failed`]).
    pub failure: Option<String>,
}

impl RunOutcome {
    /// Ends the outcome as [`StopReason::Failed`] by `e`, stamped with the last tick's time
    /// unless the error already says when.
    pub fn failed(&mut self, e: &SimError) {
        let why = e.to_string();
        self.stop = StopReason::Failed;
        self.failure = Some(if why.contains("t = ") {
            why
        } else {
            format!("at t = {} s: {why}", self.final_t)
        });
    }
}

/// Transitions and events kept in memory for the summary (preallocated; more are only logged).
pub const MAX_TRANSITIONS_KEPT: usize = 64;

/// Runs the paper example `run` under `config` on `clock`, publishing on `publishers` and
/// recording to `recorder` when given: the run's session driven by a [`DaemonObserver`].
pub fn run_paper<C: Clock>(
    run: &PaperRun,
    config: &Config,
    clock: &mut C,
    publishers: Option<&mut Publishers>,
    recorder: Option<&Recorder>,
) -> Result<RunOutcome, SimError> {
    let mut session = run.session()?;
    let wall0 = monotonic_ns();
    let mut observer = DaemonObserver::new(clock, publishers, recorder, config, run.period_s);
    let result = session.run(&mut observer);
    let mut outcome = observer.outcome((monotonic_ns() - wall0) as f64 * 1e-9);
    match result {
        Ok(_) => {}
        // A configuration the session refuses is the caller's error (exit 2), not a run.
        Err(e @ SimError::Config(_)) => return Err(e),
        Err(e) => outcome.failed(&e),
    }
    Ok(outcome)
}

/// The log's closing outcome ([`quadd_log::recorder::OUTCOME_METADATA`]) of runs that ended.
pub mod log_outcome {
    use quadd_log::recorder::LogOutcome;

    use super::{RunOutcome, StopReason};

    /// The outcome of a `--sim` run that ended with `run` (its stop reason and whether its
    /// mission was met, or the error that ended it), with `quadd --sim`'s exit codes: a
    /// signal is a normal end (0), a failsafe or a mission not met 1, a configuration error 2.
    pub fn of_sim(run: Result<(&RunOutcome, bool), &quadd_sim::SimError>) -> LogOutcome {
        match run.map(|(o, met)| (&o.stop, met, o.failure.as_deref())) {
            Ok((StopReason::Completed, true, _)) => LogOutcome::new("completed", 0, String::new()),
            Ok((StopReason::Completed, false, _)) => LogOutcome::new(
                "mission_failed",
                1,
                "all ticks ran; the mission was not met".into(),
            ),
            Ok((StopReason::Signal(s), _, _)) => {
                LogOutcome::new("signal", 0, format!("stopped by signal {s}"))
            }
            Ok((StopReason::Failsafe(k), _, _)) => LogOutcome::new("failsafe", 1, k.name().into()),
            Ok((StopReason::Failed, _, why)) => {
                LogOutcome::new("control_law_failure", 1, why.unwrap_or_default().into())
            }
            Err(e) => LogOutcome::of_error(e),
        }
    }

    /// The outcome of a `--hardware` flight: exit 0 exactly when its mission was met.
    pub fn of_hardware(run: &RunOutcome, mission_met: bool) -> LogOutcome {
        let mut o = of_sim(Ok((run, mission_met)));
        o.exit_code = u8::from(!mission_met);
        o
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::SimClock;
    use quadd_config::scenario::{ScenarioName, paper_run, paper_scenario};
    use quadd_flight::paper::StateFeedback;
    use quadd_log::recorder::Recorder;
    use quadd_sim::session::Observer;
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
        // GIVEN the daemon's run of Example 3 with its iceoryx2 publishers and recorder, past
        // start-up,
        let config = Config::default();
        let scenario = paper_scenario(ScenarioName::Example3, &config).unwrap();
        let run = paper_run(scenario, &config, None);
        let instance = format!("unit_alloc_{}", std::process::id());
        crate::ipc::quiet_logs();
        let mut publishers =
            Publishers::new(crate::ipc::create_node(&instance).unwrap(), &instance).unwrap();
        let path = std::env::temp_dir().join(format!("quadd-alloc-{}.mcap", std::process::id()));
        let recorder = Recorder::start(&quadd_log::recorder::RecorderConfig {
            path: path.clone(),
            chunk_size_bytes: 64 * 1024,
            zstd_level: 3,
            queue_capacity: 4096,
            drop_when_full: true,
            metadata: std::collections::BTreeMap::new(),
        })
        .unwrap();
        let mut clock = SimClock::new(5_000_000);
        let mut session = run.session().unwrap();
        let mut observer = DaemonObserver::new(
            &mut clock,
            Some(&mut publishers),
            Some(&recorder),
            &config,
            run.period_s,
        );
        let mut tick = |k: u64| {
            assert_eq!(
                Observer::<StateFeedback>::before_tick(&mut observer, k),
                quadd_sim::session::Flow::Continue
            );
            session.tick(&mut observer).unwrap();
        };
        for k in 0..980 {
            tick(k);
        }
        // WHEN it ticks through the torque pulse (5-7 s) and the mode switch (8 s),
        let a0 = ALLOCATIONS.load(Ordering::Relaxed);
        TRACK.with(|t| t.set(true));
        for k in 980..1700 {
            tick(k);
        }
        TRACK.with(|t| t.set(false));
        let allocations = ALLOCATIONS.load(Ordering::Relaxed) - a0;
        // THEN the world, the controller, the observer's bookkeeping and the recorder queue
        // never allocate, and publishing allocates exactly what iceoryx2 0.10 itself allocates
        // per loaned sample (one `Rc` of its chunk state, `ChunkMutSharedState::new`): six
        // samples every tick (truth, estimate, command, IMU, timing, pose) and the marker at
        // the camera rate (30 of 200 ticks per second).
        let markers = (980..1700u64)
            .filter(|&k| (k * 30 / 200) != ((k - 1) * 30 / 200))
            .count() as u64;
        assert_eq!(allocations, 6 * 720 + markers, "allocations in 720 ticks");
        drop(observer);
        recorder.finish().unwrap();
        let _ = std::fs::remove_file(path);
    }
}
