//! The one stepper: a world and the flight stack, advanced one tick at a time.
//!
//! Every way quadd flies a vehicle drives a [`Session`]: `quadrs.run_scenario` and Monte Carlo
//! (the simulated [`crate::world::VisionWorld`], with a trace observer or none), the daemon's
//! `quadd --sim` (the same world, with an observer that paces a clock, publishes on iceoryx2 and
//! records MCAP), `quadd replay` (a world that plays the recorded sensor inputs back) and
//! `quadd --hardware` (a world of link telemetry and camera frames whose actuators are MAVLink
//! commands). Like rapier's `PhysicsPipeline::step` with caller-supplied hooks and copper-rs's
//! one runtime whose simulation swaps sources and sinks, what differs between them is only the
//! [`World`] and the [`Observer`]; the tick itself — fault schedule, sensors, stack, metrics,
//! actuators, the stop 1 s after disarming — is written once, here.
//!
//! One tick `k`:
//! 1. the fault schedule's effects are handed to the world ([`World::inject`]);
//! 2. the world's sensors are sampled at its current time ([`World::sense`]);
//! 3. the flight stack runs on them and the camera input ([`FlightStack::tick_with`]);
//! 4. mission transitions arm faults; the run's metrics book the tick (against the truth,
//!    where the world has one);
//! 5. the world holds the command over the tick ([`World::actuate`]), calling
//!    [`Observer::on_step`] after every physics step of a simulated world;
//! 6. [`Observer::on_tick`] sees everything the tick produced.

use quadd_controller::mission::Phase;
use quadd_dynamics::State;
use quadd_dynamics::plant::PlantState;
use quadd_flight::health::EstimatorFault;
use quadd_flight::stack::{CameraInput, FlightStack, SensorFrame, StackOutput};

use crate::SimError;
use crate::faults::{ActiveFaults, FaultSchedule, FaultTimeline};
use crate::metrics::{RunMetrics, RunMetricsAccumulator};
use crate::scenario::VisionScenario;

/// Where the stack's inputs come from and where its commands go.
pub trait World {
    /// Samples the sensors at the world's current time; `None` when the world has no more
    /// ticks to give (a replayed log ran out, a vehicle link closed for good).
    fn sense(&mut self) -> Result<Option<SensorFrame>, SimError>;

    /// The camera input that goes with the frame [`Self::sense`] last returned
    /// ([`CameraInput::None`] when it delivered no frame).
    fn camera(&self) -> CameraInput<'_>;

    /// Holds the stack's command over the tick: a simulated world steps its plant (calling
    /// `on_step` with the truth after every physics step), a vehicle world sends it.
    fn actuate(
        &mut self,
        out: &StackOutput,
        on_step: &mut dyn FnMut(&PlantState),
    ) -> Result<(), SimError>;

    /// The true plant state, where the world has one (simulation only).
    fn truth(&self) -> Option<&PlantState> {
        None
    }

    /// Applies the faults in force (a simulated world covers the marker, offsets the
    /// accelerometer); worlds without fault injection ignore them.
    fn inject(&mut self, _faults: &ActiveFaults) {}

    /// The world's current time [s] (the time of the next [`Self::sense`]).
    fn t(&self) -> f64;

    /// The state of the link to a vehicle (`up`, `degraded`, …) as of the last
    /// [`Self::sense`]; `None` for worlds without one.
    fn link_state(&self) -> Option<&'static str> {
        None
    }

    /// Whether the operator asks to land now (a vehicle world's "land" switch: the daemon's
    /// first SIGINT). Asked after every [`Self::sense`]; once true the session passes it to
    /// the mission ([`FlightStack::request_land`]). Simulated worlds never ask.
    fn land_requested(&self) -> bool {
        false
    }
}

/// Whether to go on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    /// Run the next tick.
    Continue,
    /// End the run after this tick.
    Stop,
}

/// Everything one tick produced, for an [`Observer`].
pub struct Tick<'a> {
    /// Tick index (0 at t = 0).
    pub k: u64,
    /// The stack's sensor input.
    pub sensors: &'a SensorFrame,
    /// The camera input of the tick (the image in simulation).
    pub camera: CameraInput<'a>,
    /// The stack's output.
    pub out: &'a StackOutput,
    /// The true state at the tick time, where the world has one.
    pub truth: Option<&'a State>,
    /// The true plant state after the tick's physics steps, where the world has one.
    pub truth_after: Option<&'a PlantState>,
    /// The world's time after the tick [s].
    pub t_after: f64,
    /// The vehicle link's state ([`World::link_state`]).
    pub link: Option<&'static str>,
    /// The stack after the tick (raw detections for the log, counters, the estimator fault).
    pub stack: &'a FlightStack,
    /// The estimator fault, on the tick it was declared.
    pub new_estimator_fault: Option<(f64, EstimatorFault)>,
}

/// Side effects of a run: pacing, publishing, recording, tracing. Every method has a default
/// that does nothing, so an observer implements only what it needs.
pub trait Observer {
    /// Before tick `k`: a real-time executor waits for the tick's release here and checks
    /// for a stop request. [`Flow::Stop`] ends the run before the tick.
    fn before_tick(&mut self, _k: u64) -> Flow {
        Flow::Continue
    }

    /// After every physics step of a simulated world (and once at t = 0, before the first):
    /// the truth, and the tick's output held over the step.
    fn on_step(&mut self, _truth: &PlantState, _out: &StackOutput) {}

    /// After the tick's command was applied. [`Flow::Stop`] ends the run (a failsafe).
    fn on_tick(&mut self, _tick: &Tick<'_>) -> Flow {
        Flow::Continue
    }
}

/// The observer that observes nothing (Monte Carlo).
impl Observer for () {}

/// Why a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum End {
    /// All ticks of the scenario's duration ran.
    Completed,
    /// The mission disarmed, and the second after it ran.
    Disarmed,
    /// The world had no more input.
    WorldEnded,
    /// The observer stopped it (signal, failsafe).
    Stopped,
}

/// What defines a run besides its world: which scenario is measured, its length and faults.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SessionSpec {
    /// The scenario, for its metrics (hover statistics or touchdown).
    pub scenario: VisionScenario,
    /// Ticks to run at most (`None`: until the world ends).
    pub ticks: Option<u64>,
    /// The fault schedule.
    pub faults: FaultSchedule,
    /// Hover: time after entering the hover phase before the statistics window opens [s].
    pub hover_settle_s: f64,
}

/// A world and the flight stack, stepped tick by tick (see the [module docs](self)).
pub struct Session<W: World> {
    world: W,
    stack: FlightStack,
    faults: FaultTimeline,
    metrics: RunMetricsAccumulator,
    ticks: Option<u64>,
    k: u64,
    disarmed_at: Option<f64>,
    fault_reported: bool,
}

impl<W: World> Session<W> {
    /// A session of `stack` in `world`; the mission is armed at the world's current time.
    pub fn new(world: W, mut stack: FlightStack, spec: &SessionSpec) -> Self {
        stack.arm(world.t());
        Self {
            world,
            stack,
            faults: FaultTimeline::new(spec.faults),
            metrics: RunMetricsAccumulator::new(spec.scenario, spec.hover_settle_s),
            ticks: spec.ticks,
            k: 0,
            disarmed_at: None,
            fault_reported: false,
        }
    }

    /// The world.
    pub fn world(&self) -> &W {
        &self.world
    }

    /// The world, mutably (a hardware world's link, between runs).
    pub fn world_mut(&mut self) -> &mut W {
        &mut self.world
    }

    /// The flight stack.
    pub fn stack(&self) -> &FlightStack {
        &self.stack
    }

    /// Ticks run so far.
    pub fn ticks_run(&self) -> u64 {
        self.k
    }

    /// Runs one tick (see the [module docs](self)); `Ok(Flow::Stop)` when the world had no
    /// more input or the observer asked to stop.
    pub fn tick<O: Observer + ?Sized>(&mut self, obs: &mut O) -> Result<Flow, SimError> {
        let k = self.k;
        self.world.inject(&self.faults.active(self.world.t()));
        let Some(sensors) = self.world.sense()? else {
            return Ok(Flow::Stop);
        };
        if self.world.land_requested() && !self.stack.mission().land_requested() {
            self.stack.request_land();
        }
        let truth_now: Option<State> = self.world.truth().map(|s| s.x);
        let out = self.stack.tick_with(&sensors, self.world.camera())?;
        if let Some(tr) = out.mission.transition {
            self.faults.on_transition(&tr);
            if tr.to == Phase::Disarmed {
                self.disarmed_at = Some(tr.t);
            }
        }
        self.metrics
            .book(sensors.t, truth_now.as_ref(), &out, &self.stack);
        let new_estimator_fault = match self.stack.estimator_fault() {
            Some(f) if !self.fault_reported => {
                self.fault_reported = true;
                Some(f)
            }
            _ => None,
        };
        if k == 0
            && let Some(s) = self.world.truth()
        {
            obs.on_step(s, &out);
        }
        self.world.actuate(&out, &mut |s| obs.on_step(s, &out))?;
        self.k += 1;
        let tick = Tick {
            k,
            sensors: &sensors,
            camera: self.world.camera(),
            out: &out,
            truth: truth_now.as_ref(),
            truth_after: self.world.truth(),
            t_after: self.world.t(),
            link: self.world.link_state(),
            stack: &self.stack,
            new_estimator_fault,
        };
        Ok(obs.on_tick(&tick))
    }

    /// Runs ticks until the scenario's length, one second after the mission disarmed, the end
    /// of the world's input, or the observer's stop.
    pub fn run<O: Observer + ?Sized>(&mut self, obs: &mut O) -> Result<End, SimError> {
        loop {
            if self.ticks.is_some_and(|n| self.k >= n) {
                return Ok(End::Completed);
            }
            if obs.before_tick(self.k) == Flow::Stop {
                return Ok(End::Stopped);
            }
            let before = self.k;
            if self.tick(obs)? == Flow::Stop {
                return Ok(if self.k == before {
                    End::WorldEnded
                } else {
                    End::Stopped
                });
            }
            if self.disarmed_at.is_some_and(|d| self.world.t() >= d + 1.0) {
                return Ok(End::Disarmed);
            }
        }
    }

    /// The run's metrics so far (truth-based parts are empty for worlds without truth).
    pub fn metrics(&self) -> RunMetrics {
        self.metrics
            .finish(self.world.t(), self.world.truth(), &self.stack)
    }

    /// Ends the session: the world and the stack back.
    pub fn into_parts(self) -> (W, FlightStack) {
        (self.world, self.stack)
    }
}
