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
//! The onboard part is a type parameter too ([`Onboard`]): the flight stack of `quadd-flight`
//! for the vision scenarios and on hardware (the default), or the paper's full-state-feedback
//! controller ([`quadd_flight::paper::StateFeedback`]) for Examples 1–3, which
//! [`crate::paper::PaperWorld`] evaluates continuously between ticks.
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
use quadd_flight::paper::{StateFeedback, StateFeedbackOutput, StateInput};
use quadd_flight::stack::{CameraInput, FlightStack, SensorFrame, StackOutput};

use crate::SimError;
use crate::faults::{ActiveFaults, FaultSchedule, FaultTimeline};
use crate::metrics::{RunMetrics, RunMetricsAccumulator};
use crate::scenario::VisionScenario;
use quadd_controller::mission::PhaseTransition;

/// The onboard software a [`Session`] flies: what it takes in each tick, what it puts out, and
/// the few things the stepper asks of it. It never sees the truth.
pub trait Onboard {
    /// The non-camera input of one tick (a sensor frame, a full-state measurement).
    type Input;
    /// What one tick hands to the world's actuators and to the observer.
    type Output;

    /// Starts the mission at time `t` [s].
    fn arm(&mut self, t: f64);

    /// One tick on `input` and the camera input of the tick.
    fn tick(
        &mut self,
        input: &Self::Input,
        camera: CameraInput<'_>,
    ) -> Result<Self::Output, SimError>;

    /// The time stamp of an input [s].
    fn input_time(input: &Self::Input) -> f64;

    /// The mission's phase change in a tick's output, if any (it arms faults and ends the run
    /// one second after disarming).
    fn phase_transition(_out: &Self::Output) -> Option<PhaseTransition> {
        None
    }

    /// Asks the mission to land now (the operator's "land" switch); ignored by onboard parts
    /// without a mission.
    fn request_land(&mut self) {}

    /// Whether a land request is already in force.
    fn land_requested(&self) -> bool {
        false
    }

    /// The estimator fault, once declared: (time [s], reason).
    fn estimator_fault(&self) -> Option<(f64, EstimatorFault)> {
        None
    }

    /// Books a tick at `t` [s] into a vision scenario's metrics (against the truth, where the
    /// world has one); onboard parts without a mission book nothing.
    fn book(
        &self,
        _metrics: &mut RunMetricsAccumulator,
        _t: f64,
        _truth: Option<&State>,
        _out: &Self::Output,
    ) {
    }
}

impl Onboard for FlightStack {
    type Input = SensorFrame;
    type Output = StackOutput;

    fn arm(&mut self, t: f64) {
        FlightStack::arm(self, t);
    }

    fn tick(
        &mut self,
        input: &SensorFrame,
        camera: CameraInput<'_>,
    ) -> Result<StackOutput, SimError> {
        Ok(self.tick_with(input, camera)?)
    }

    fn input_time(input: &SensorFrame) -> f64 {
        input.t
    }

    fn phase_transition(out: &StackOutput) -> Option<PhaseTransition> {
        out.mission.transition
    }

    fn request_land(&mut self) {
        FlightStack::request_land(self);
    }

    fn land_requested(&self) -> bool {
        self.mission().land_requested()
    }

    fn estimator_fault(&self) -> Option<(f64, EstimatorFault)> {
        FlightStack::estimator_fault(self)
    }

    fn book(
        &self,
        metrics: &mut RunMetricsAccumulator,
        t: f64,
        truth: Option<&State>,
        out: &StackOutput,
    ) {
        metrics.book(t, truth, out, self);
    }
}

/// The paper profile: no mission (the run lasts the scenario's duration), no estimator.
impl Onboard for StateFeedback {
    type Input = StateInput;
    type Output = StateFeedbackOutput;

    fn arm(&mut self, _t: f64) {}

    fn tick(
        &mut self,
        input: &StateInput,
        _camera: CameraInput<'_>,
    ) -> Result<StateFeedbackOutput, SimError> {
        Ok(StateFeedback::tick(self, input)?)
    }

    fn input_time(input: &StateInput) -> f64 {
        input.t
    }
}

/// Where the onboard part's inputs come from and where its commands go.
pub trait World<S: Onboard = FlightStack> {
    /// Samples the sensors at the world's current time; `None` when the world has no more
    /// ticks to give (a replayed log ran out, a vehicle link closed for good).
    fn sense(&mut self) -> Result<Option<S::Input>, SimError>;

    /// The camera input that goes with the frame [`Self::sense`] last returned
    /// ([`CameraInput::None`] when it delivered no frame, or the world has no camera).
    fn camera(&self) -> CameraInput<'_> {
        CameraInput::None
    }

    /// Holds the command over the tick: a simulated world steps its plant (calling `on_step`
    /// with the truth after every physics step), a vehicle world sends it.
    fn actuate(
        &mut self,
        out: &S::Output,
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
pub struct Tick<'a, S: Onboard = FlightStack> {
    /// Tick index (0 at t = 0).
    pub k: u64,
    /// The onboard part's sensor input.
    pub sensors: &'a S::Input,
    /// The camera input of the tick (the image in simulation).
    pub camera: CameraInput<'a>,
    /// The onboard part's output.
    pub out: &'a S::Output,
    /// The true state at the tick time, where the world has one.
    pub truth: Option<&'a State>,
    /// The true plant state after the tick's physics steps, where the world has one.
    pub truth_after: Option<&'a PlantState>,
    /// The world's time after the tick [s].
    pub t_after: f64,
    /// The vehicle link's state ([`World::link_state`]).
    pub link: Option<&'static str>,
    /// The onboard part after the tick (raw detections for the log, counters, the estimator
    /// fault).
    pub stack: &'a S,
    /// The estimator fault, on the tick it was declared.
    pub new_estimator_fault: Option<(f64, EstimatorFault)>,
}

/// Side effects of a run: pacing, publishing, recording, tracing. Every method has a default
/// that does nothing, so an observer implements only what it needs.
pub trait Observer<S: Onboard = FlightStack> {
    /// Before tick `k`: a real-time executor waits for the tick's release here and checks
    /// for a stop request. [`Flow::Stop`] ends the run before the tick.
    fn before_tick(&mut self, _k: u64) -> Flow {
        Flow::Continue
    }

    /// After every physics step of a simulated world (and once at t = 0, before the first):
    /// the truth, and the tick's output held over the step.
    fn on_step(&mut self, _truth: &PlantState, _out: &S::Output) {}

    /// After the tick's command was applied. [`Flow::Stop`] ends the run (a failsafe).
    fn on_tick(&mut self, _tick: &Tick<'_, S>) -> Flow {
        Flow::Continue
    }
}

/// The observer that observes nothing (Monte Carlo).
impl<S: Onboard> Observer<S> for () {}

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

/// A world and the onboard part, stepped tick by tick (see the [module docs](self)).
pub struct Session<W: World<S>, S: Onboard = FlightStack> {
    world: W,
    stack: S,
    faults: FaultTimeline,
    /// The vision scenarios' metrics (`None` for onboard parts without a mission).
    metrics: Option<RunMetricsAccumulator>,
    ticks: Option<u64>,
    k: u64,
    disarmed_at: Option<f64>,
    fault_reported: bool,
}

impl<W: World> Session<W> {
    /// A session of the flight stack in `world`, measured as `spec.scenario`; the mission is
    /// armed at the world's current time.
    pub fn new(world: W, stack: FlightStack, spec: &SessionSpec) -> Self {
        let mut s = Session::with_onboard(world, stack, spec.ticks);
        s.faults = FaultTimeline::new(spec.faults);
        s.metrics = Some(RunMetricsAccumulator::new(
            spec.scenario,
            spec.hover_settle_s,
        ));
        s
    }

    /// The run's metrics so far (truth-based parts are empty for worlds without truth);
    /// `None` for a session built without a scenario ([`Session::with_onboard`]).
    pub fn metrics(&self) -> Option<RunMetrics> {
        self.metrics
            .as_ref()
            .map(|m| m.finish(self.world.t(), self.world.truth(), &self.stack))
    }
}

impl<W: World<S>, S: Onboard> Session<W, S> {
    /// A session of any onboard part in `world`, for at most `ticks` ticks, without faults or
    /// scenario metrics; the onboard part is armed at the world's current time.
    pub fn with_onboard(world: W, mut stack: S, ticks: Option<u64>) -> Self {
        stack.arm(world.t());
        Self {
            world,
            stack,
            faults: FaultTimeline::new(FaultSchedule::default()),
            metrics: None,
            ticks,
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

    /// The onboard part.
    pub fn stack(&self) -> &S {
        &self.stack
    }

    /// Ticks run so far.
    pub fn ticks_run(&self) -> u64 {
        self.k
    }

    /// Runs one tick (see the [module docs](self)); `Ok(Flow::Stop)` when the world had no
    /// more input or the observer asked to stop.
    pub fn tick<O: Observer<S> + ?Sized>(&mut self, obs: &mut O) -> Result<Flow, SimError> {
        let k = self.k;
        self.world.inject(&self.faults.active(self.world.t()));
        let Some(sensors) = self.world.sense()? else {
            return Ok(Flow::Stop);
        };
        if self.world.land_requested() && !self.stack.land_requested() {
            self.stack.request_land();
        }
        let truth_now: Option<State> = self.world.truth().map(|s| s.x);
        let out = self.stack.tick(&sensors, self.world.camera())?;
        if let Some(tr) = S::phase_transition(&out) {
            self.faults.on_transition(&tr);
            if tr.to == Phase::Disarmed {
                self.disarmed_at = Some(tr.t);
            }
        }
        if let Some(m) = self.metrics.as_mut() {
            self.stack
                .book(m, S::input_time(&sensors), truth_now.as_ref(), &out);
        }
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
    pub fn run<O: Observer<S> + ?Sized>(&mut self, obs: &mut O) -> Result<End, SimError> {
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

    /// Ends the session: the world and the onboard part back.
    pub fn into_parts(self) -> (W, S) {
        (self.world, self.stack)
    }
}
