//! The `hover` and `landing` scenarios of §6.3: world and flight stack in lockstep.
//!
//! * `hover`: take off, find the marker, hold 1.5 m above it; the metric is the standard
//!   deviation of the true position error in x, y, z over the hold (the paper reports 1.81,
//!   1.48 and 8.47 cm on its hardware). The hold window starts `hover_settle_s` after the
//!   mission enters its hover phase.
//! * `landing`: start on the ground at a seeded random offset of up to `start_offset_max_m`
//!   from the marker, take off, find the marker, slide over it, descend and land; the metrics
//!   are the touchdown position (marker-relative) and speed, and whether it landed.
//!
//! The trace is sampled every physics step (1 ms, from t = 0): truth at every sample; the
//! estimate, command, mode, marker flag and phase of the tick that holds over it.

use quadd_dynamics::plant::PlantState;
use quadd_dynamics::sensors::Rng;
use quadd_flight::stack::{FlightStack, StackOutput};

use crate::SimError;
use crate::faults::FaultSchedule;
use crate::metrics::RunMetrics;
use crate::profile::SimConfig;
use crate::session::{Flow, Observer, Session, SessionSpec};
use crate::world::VisionWorld;

/// A scenario of `quadd --sim --scenario`, `quadrs.run_scenario` and Monte Carlo: the one name
/// type of all front ends (docs/cli.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScenarioName {
    /// Example 1: ξ(0) = [π/6, −π/6, 0], z(0) = z_d = −10 m, 10 s, mode 1 only (Fig. 3).
    Example1,
    /// Example 2: all states 0, z_d = 0, torque [2, 2, 0] N·m for 5 s ≤ t < 7 s, 20 s, mode 1
    /// (Fig. 4).
    Example2,
    /// Example 3: as Example 2, switching to mode 2 at t = 8 s (Fig. 5).
    Example3,
    /// Vision hover (§6.3).
    Hover,
    /// Vision landing (§6.3).
    Landing,
}

impl ScenarioName {
    /// Every scenario, paper examples first.
    pub const ALL: [ScenarioName; 5] = [
        Self::Example1,
        Self::Example2,
        Self::Example3,
        Self::Hover,
        Self::Landing,
    ];

    /// The names accepted, for messages.
    pub const ALL_NAMES: &'static str = "example1, example2, example3, hover, landing";

    /// Parses a scenario name.
    pub fn parse(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.as_str() == name)
    }

    /// The name as written in logs and summaries.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Example1 => "example1",
            Self::Example2 => "example2",
            Self::Example3 => "example3",
            Self::Hover => "hover",
            Self::Landing => "landing",
        }
    }

    /// One line on what the scenario flies (the CLI's help).
    pub fn summary(self) -> &'static str {
        match self {
            Self::Example1 => {
                "Paper Example 1: attitude recovery from ξ(0) = [π/6, −π/6, 0] at z = −10 m, 10 s"
            }
            Self::Example2 => {
                "Paper Example 2: torque pulse [2, 2, 0] N·m for 5–7 s, mode 1 only, 20 s"
            }
            Self::Example3 => {
                "Paper Example 3: as Example 2, switching to mode 2 at 8 s (back to the origin), 20 s"
            }
            Self::Hover => {
                "Vision hover: take off, find the marker, hold 1.5 m above it (paper §6.3), 30 s"
            }
            Self::Landing => {
                "Vision-based landing from a seeded random start up to 1 m from the marker, 60 s \
                 (it stops 1 s after disarming)"
            }
        }
    }

    /// The vision scenario, for `hover` and `landing`; `None` for the paper examples.
    pub fn vision(self) -> Option<VisionScenario> {
        match self {
            Self::Hover => Some(VisionScenario::Hover),
            Self::Landing => Some(VisionScenario::Landing),
            Self::Example1 | Self::Example2 | Self::Example3 => None,
        }
    }
}

impl std::str::FromStr for ScenarioName {
    type Err = SimError;

    fn from_str(s: &str) -> Result<Self, SimError> {
        Self::parse(s).ok_or_else(|| {
            SimError::Config(format!(
                "unknown scenario `{s}`; valid: {}",
                Self::ALL_NAMES
            ))
        })
    }
}

/// The vision scenarios.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VisionScenario {
    /// Hold 1.5 m above the marker.
    Hover,
    /// Land on the marker from a random start.
    Landing,
}

impl VisionScenario {
    /// The scenario's name.
    pub fn name(self) -> &'static str {
        match self {
            VisionScenario::Hover => "hover",
            VisionScenario::Landing => "landing",
        }
    }

    /// Parses `hover` / `landing`.
    pub fn from_name(name: &str) -> Option<Self> {
        ScenarioName::parse(name).and_then(ScenarioName::vision)
    }

    /// Default length [s].
    pub fn default_duration_s(self) -> f64 {
        match self {
            VisionScenario::Hover => 30.0,
            // A landing from the search height (5 m) takes up to ≈ 45 s.
            VisionScenario::Landing => 60.0,
        }
    }
}

/// Options of a vision scenario run.
#[derive(Debug, Clone, PartialEq)]
pub struct VisionOptions {
    /// Which scenario.
    pub scenario: VisionScenario,
    /// Length [s] (`None`: the scenario's default). A landing ends early 1 s after disarm.
    pub duration_s: Option<f64>,
    /// Seed of every random draw (sensor noise, start offset, gusts).
    pub seed: u64,
    /// The simulated loop.
    pub config: SimConfig,
    /// Largest start offset from the marker [m] (landing; hover starts on the marker).
    pub start_offset_max_m: f64,
    /// An explicit start offset (north, east) [m], overriding the random one.
    pub start_ne_m: Option<[f64; 2]>,
    /// What goes wrong, and when.
    pub faults: FaultSchedule,
    /// Hover: time after entering the hover phase before the statistics window opens [s].
    pub hover_settle_s: f64,
    /// Record the per-sample trace (Monte Carlo turns it off and keeps the metrics).
    pub record_trace: bool,
}

impl VisionOptions {
    /// The scenario with default options (seed 0).
    pub fn new(scenario: VisionScenario) -> Self {
        Self {
            scenario,
            duration_s: None,
            seed: 0,
            config: SimConfig::default(),
            start_offset_max_m: 1.0,
            start_ne_m: None,
            faults: FaultSchedule::default(),
            hover_settle_s: 3.0,
            record_trace: true,
        }
    }
}

/// A run's samples (every physics step) and metrics.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct VisionTrace {
    /// Time [s].
    pub t: Vec<f64>,
    /// True state.
    pub state: Vec<[f64; 12]>,
    /// Estimated state (held between ticks).
    pub estimate: Vec<[f64; 12]>,
    /// Estimated position 1σ [m] (held).
    pub estimate_std: Vec<[f64; 3]>,
    /// Commanded thrust u [N] of the law (held).
    pub u: Vec<f64>,
    /// Commanded moments [N m] (held).
    pub moments: Vec<[f64; 3]>,
    /// Mode 1 or 2 (held).
    pub mode: Vec<u8>,
    /// Rotor speed commands [rad/s] (held).
    pub omega: Vec<[f64; 4]>,
    /// The estimator's marker-visible flag (held).
    pub marker_visible: Vec<bool>,
    /// Mission phase index (held): `Phase as u8`.
    pub phase: Vec<u8>,
    /// Metrics (also present when the trace was not recorded).
    pub metrics: Option<RunMetrics>,
}

/// The phase names indexed by `Phase as u8`.
pub const PHASE_NAMES: [&str; 15] = [
    "idle",
    "arming",
    "takeoff",
    "climb",
    "acquire",
    "search",
    "align",
    "slide",
    "hover",
    "descend",
    "lost_hold",
    "land_in_place",
    "touchdown",
    "disarmed",
    "failsafe_descent",
];

/// The start offset of a landing run: uniform over the disc of radius `r_max` (seeded).
pub fn start_offset(seed: u64, r_max: f64) -> [f64; 2] {
    let mut rng = Rng::stream(seed, 0x57A2);
    let r = r_max * rng.uniform().sqrt();
    let a = rng.uniform_range(0.0, std::f64::consts::TAU);
    [r * a.cos(), r * a.sin()]
}

impl VisionOptions {
    /// The run's length [s] (checked: finite, in (0, [`crate::MAX_DURATION_S`]], and at
    /// most [`MAX_TRACED_DURATION_S`] when the trace is recorded).
    pub fn duration(&self) -> Result<f64, SimError> {
        let d = self
            .duration_s
            .unwrap_or_else(|| self.scenario.default_duration_s());
        let max = crate::MAX_DURATION_S;
        if !(d.is_finite() && d > 0.0 && d <= max) {
            return Err(SimError::Config(format!(
                "duration must be in (0, {max}] s, got {d}"
            )));
        }
        if self.record_trace && d > MAX_TRACED_DURATION_S {
            return Err(SimError::Config(format!(
                "duration {d} s: a run that records its trace keeps every physics step (about \
                 1 GB per simulated hour), so at most {MAX_TRACED_DURATION_S} s; longer runs \
                 without a trace: quadrs.monte_carlo or quadd --sim"
            )));
        }
        Ok(d)
    }

    /// The start offset (north, east) from the pad [m]: the explicit one, or the seeded draw.
    pub fn start(&self) -> [f64; 2] {
        self.start_ne_m.unwrap_or_else(|| match self.scenario {
            VisionScenario::Hover => [0.0, 0.0],
            VisionScenario::Landing => start_offset(self.seed, self.start_offset_max_m),
        })
    }

    /// The simulated loop as this scenario flies it (a hover never lands).
    pub fn sim_config(&self) -> SimConfig {
        let mut c = self.config.clone();
        if self.scenario == VisionScenario::Hover {
            c.stack.mission.land = false;
        }
        c
    }

    /// The world, the stack and the stepper of this run, ready to tick.
    pub fn session(&self) -> Result<Session<VisionWorld>, SimError> {
        let cfg = self.sim_config();
        let duration = self.duration()?;
        let world = VisionWorld::new(&cfg, self.start(), duration, self.seed)?;
        let stack = FlightStack::new(&cfg.stack)?;
        let ticks = (duration / cfg.tick_s()).round() as u64;
        Ok(Session::new(
            world,
            stack,
            &SessionSpec {
                scenario: self.scenario,
                ticks: Some(ticks),
                faults: self.faults,
                hover_settle_s: self.hover_settle_s,
            },
        ))
    }
}

/// The longest run that records its trace [s]: a trace keeps every physics step (≈ 290 bytes,
/// 1000 per simulated second: ≈ 1 GB per hour), so a traced day would not fit in memory. An
/// untraced run (the daemon, Monte Carlo) may last [`crate::MAX_DURATION_S`].
pub const MAX_TRACED_DURATION_S: f64 = 3600.0;

/// Records every physics step into a [`VisionTrace`] (when `record` is set): truth as it
/// evolves, the tick's estimate and command held over it; and asks `stop` before each tick.
#[derive(Default)]
pub struct TraceObserver<'a> {
    /// Record the trace.
    pub record: bool,
    /// The trace so far.
    pub trace: VisionTrace,
    /// Asked before tick `k`: give up?
    pub stop: Option<&'a mut dyn FnMut(u64) -> bool>,
    /// `stop` said yes.
    pub interrupted: bool,
}

impl Observer for TraceObserver<'_> {
    fn before_tick(&mut self, k: u64) -> Flow {
        self.stop_requested(k)
    }

    fn on_step(&mut self, s: &PlantState, out: &StackOutput) {
        if !self.record {
            return;
        }
        let tr = &mut self.trace;
        let est = &out.estimate;
        let m = out.command.wrench.moments;
        tr.t.push(s.t);
        tr.state.push(s.x.into());
        tr.estimate.push(est.state.into());
        tr.estimate_std.push([
            est.position_cov[(0, 0)].max(0.0).sqrt(),
            est.position_cov[(1, 1)].max(0.0).sqrt(),
            est.position_cov[(2, 2)].max(0.0).sqrt(),
        ]);
        tr.u.push(out.command.wrench.u);
        tr.moments.push([m.x, m.y, m.z]);
        tr.mode.push(out.command.mode.number());
        tr.omega.push(out.rotor_speeds_rad_s);
        tr.marker_visible.push(est.marker_visible);
        tr.phase.push(out.mission.phase as u8);
    }
}

impl TraceObserver<'_> {
    fn stop_requested(&mut self, k: u64) -> Flow {
        if self.stop.as_mut().is_some_and(|stop| stop(k)) {
            self.interrupted = true;
            Flow::Stop
        } else {
            Flow::Continue
        }
    }
}

/// Runs a vision scenario: its [`VisionOptions::session`] to the end, traced when
/// `record_trace` is set.
pub fn run(opts: &VisionOptions) -> Result<VisionTrace, SimError> {
    run_until(opts, None)
}

/// [`run`], asking `stop(k)` before every tick `k` whether to give up (Python's Ctrl-C):
/// then the run ends with [`SimError::Interrupted`].
pub fn run_until(
    opts: &VisionOptions,
    stop: Option<&mut dyn FnMut(u64) -> bool>,
) -> Result<VisionTrace, SimError> {
    let mut session = opts.session()?;
    let mut obs = TraceObserver {
        record: opts.record_trace,
        stop,
        ..TraceObserver::default()
    };
    let mut trace = if opts.record_trace {
        let n = (opts.duration()? / opts.config.physics_step_s).round() as usize + 1;
        obs.trace.t.reserve(n);
        obs.trace.state.reserve(n);
        session.run(&mut obs)?;
        std::mem::take(&mut obs.trace)
    } else {
        session.run(&mut obs)?;
        VisionTrace::default()
    };
    if obs.interrupted {
        return Err(SimError::Interrupted);
    }
    let Some(mut metrics) = session.metrics() else {
        return Err(SimError::Config("a vision session without metrics".into()));
    };
    metrics.start_ne_m = opts.start();
    metrics.relative_to_pad(session.world());
    trace.metrics = Some(metrics);
    Ok(trace)
}

#[cfg(test)]
mod tests {
    use super::*;
    use quadd_controller::mission::Phase;

    #[test]
    fn phase_names_are_indexed_by_the_phase_number() {
        assert_eq!(Phase::ALL.len(), PHASE_NAMES.len());
        for (i, p) in Phase::ALL.into_iter().enumerate() {
            assert_eq!(p as usize, i);
            assert_eq!(PHASE_NAMES[i], p.name());
        }
    }

    #[test]
    fn one_duration_cap_for_untraced_runs_and_a_lower_one_for_traces() {
        // Two hours: past the traced cap, inside the one cap every front end shares.
        let mut o = VisionOptions::new(VisionScenario::Landing);
        o.duration_s = Some(7200.0);
        o.record_trace = false;
        assert!(o.duration().is_ok_and(|d| d.to_bits() == 7200f64.to_bits()));
        o.record_trace = true;
        let e = o.duration().unwrap_err().to_string();
        assert!(e.contains("records its trace") && e.contains("3600"), "{e}");
        o.record_trace = false;
        o.duration_s = Some(crate::MAX_DURATION_S);
        assert!(
            o.duration()
                .is_ok_and(|d| d.to_bits() == 86_400f64.to_bits())
        );
        o.duration_s = Some(crate::MAX_DURATION_S * 1.0001);
        assert!(o.duration().is_err());
    }
}
