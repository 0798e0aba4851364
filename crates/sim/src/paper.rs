//! The paper profile (Examples 1–3, paper §6.2) on the one stepper: the rigid body of eq. (13)
//! with ideal actuators and the scenario's disturbances, flown by the paper's state-feedback
//! controller ([`StateFeedback`]).
//!
//! **The world.** An adaptive integrator integrates eq. (13) with the control law evaluated
//! **continuously** inside it (Table 1's gains are too stiff for any zero-order hold,
//! docs/paper.md "Errata"): by default the implicit Radau IIA of order 5
//! ([`Method::Radau5`]), which the stiff attitude-rate pole B/J ≈ 3·10⁴ s⁻¹ does not hold to
//! tiny steps, or the explicit Dormand–Prince 5(4) ([`Method::Dopri5`]), which it holds to
//! ≈ 0.1 ms. Each tick the session hands the world the law with its
//! updated supervisor ([`StateFeedbackOutput::law`]), so the integrator lands exactly on every
//! tick and on the disturbance breakpoints, which are whole milliseconds in the pinned
//! examples. Dormand–Prince also lands on every physics sub-step (`physics_step_s`, 1 ms by
//! default: five per 5 ms tick); Radau takes steps up to the whole tick (its Newton matrices
//! are then reused from tick to tick) and samples the sub-steps from its collocation
//! polynomial over the step that covers them (stage order 3: ≈ 1e-11 m from scipy's Radau on
//! Example 3, py/bench/bench_paper_scipy.py). The disturbances and the law are piecewise
//! constant: each integration segment uses the disturbance and the law of its interior, so no
//! Runge–Kutta stage straddles a jump. No allocation per step.
//!
//! **The sensors.** The full state at the tick time (the paper's state feedback) and an IMU
//! sample of the true specific force, which the run logs; the law does not use it.
//!
//! **A run** ([`PaperRun::session`]) ticks `round(duration / period)` times; the truth after
//! the last tick is at the scenario's end time. [`PaperTraceObserver`] samples every physics
//! step from t = 0, with the wrench the continuous law applied at that instant.

use nalgebra::Vector3;
use quadd_controller::{Controller, ControllerConfig, ControllerError, Setpoint, SwitchPolicy};
use quadd_dynamics::environment::DisturbanceSchedule;
use quadd_dynamics::integrate::{Adaptive, AdaptiveConfig, IntegratorStats, Method};
use quadd_dynamics::model::deriv_with_force;
use quadd_dynamics::plant::PlantState;
use quadd_dynamics::sensors::{Imu, ImuConfig, ImuSample};
use quadd_dynamics::state;
use quadd_dynamics::{DynamicsError, Params, State};
use quadd_flight::paper::{StateFeedback, StateFeedbackOutput, StateInput};

use crate::SimError;
use crate::session::{Flow, Observer, Session, World};

/// Everything that defines a paper-profile scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct PaperScenario {
    /// Initial state ζ(0) (pinned order).
    pub initial: State,
    /// Regulation target.
    pub setpoint: Setpoint,
    /// External disturbances (torque pulse of Examples 2–3).
    pub disturbances: DisturbanceSchedule,
    /// Controller (laws + supervisor).
    pub controller: ControllerConfig,
    /// The scenario's own duration [s].
    pub default_duration_s: f64,
}

impl PaperScenario {
    /// Whether a run of this scenario that ended in `final_state` met its aim — the success rule
    /// of Python's `success` and the daemon's summary key `regulated` (the daemon's exit code is
    /// the run's: 0 when every tick ran, since a shortened example need not have converged
    /// yet): the attitude regulated
    /// (|ξ| < 1e-3 rad) and the altitude held (|z − z_d| < 1 cm), and, when the supervisor
    /// switches to mode 2, the position regulated too (|x − x_d|, |y − y_d| < 1 cm). (Mode 1
    /// alone does not regulate x and y: Example 2 drifts, as in the paper's Fig. 4.)
    pub fn regulated(&self, final_state: &[f64; 12]) -> bool {
        let sp = self.setpoint.position_ned_m;
        let x = final_state;
        let attitude = Vector3::new(x[state::PHI], x[state::THETA], x[state::PSI]).norm();
        let mut ok = attitude < 1e-3 && (x[state::Z] - sp.z).abs() < 1e-2;
        if !matches!(self.controller.supervisor.policy, SwitchPolicy::Never) {
            ok &= (x[state::X] - sp.x).abs() < 1e-2 && (x[state::Y] - sp.y).abs() < 1e-2;
        }
        ok
    }
}

/// A paper-profile run: the scenario and the loop that flies it.
#[derive(Debug, Clone, PartialEq)]
pub struct PaperRun {
    /// The scenario.
    pub scenario: PaperScenario,
    /// The vehicle (Table 1 by default).
    pub params: Params,
    /// The adaptive integrator's tolerances and largest step.
    pub integrator: AdaptiveConfig,
    /// Which adaptive integrator (Radau IIA by default: the loop is stiff).
    pub method: Method,
    /// The IMU model and its seed.
    pub imu: (ImuConfig, u64),
    /// The tick period [s] (the supervisor's update period).
    pub period_s: f64,
    /// Physics sub-steps per tick (the trace's sampling: `period_s / substeps`).
    pub substeps: u32,
    /// Length [s] (`None`: the scenario's own).
    pub duration_s: Option<f64>,
}

impl PaperRun {
    /// The run's length [s], checked.
    pub fn duration(&self) -> Result<f64, SimError> {
        let d = self.duration_s.unwrap_or(self.scenario.default_duration_s);
        let max = crate::MAX_DURATION_S;
        if d.is_finite() && (0.0..=max).contains(&d) {
            Ok(d)
        } else {
            Err(SimError::Config(format!(
                "duration must be in [0, {max}] s, got {d}"
            )))
        }
    }

    /// Ticks the run lasts.
    pub fn ticks(&self) -> Result<u64, SimError> {
        if !(self.period_s.is_finite() && self.period_s > 0.0 && self.substeps >= 1) {
            return Err(SimError::Config(format!(
                "tick period {} s with {} sub-steps",
                self.period_s, self.substeps
            )));
        }
        let n = (self.duration()? / self.period_s).round();
        if n > 5e8 {
            return Err(SimError::Config("more than 5e8 ticks".into()));
        }
        Ok(n as u64)
    }

    /// The world, the controller and the stepper of this run, ready to tick.
    pub fn session(&self) -> Result<Session<PaperWorld, StateFeedback>, SimError> {
        self.params
            .validate()
            .map_err(|e| SimError::Config(format!("vehicle parameters: {e}")))?;
        let ticks = self.ticks()?;
        let onboard = StateFeedback::new(
            &self.scenario.controller,
            &self.params,
            self.scenario.setpoint,
        )?;
        let world = PaperWorld::new(
            self.params,
            self.scenario.disturbances.clone(),
            (self.method, self.integrator),
            self.scenario.initial,
            (*onboard.controller(), self.scenario.setpoint),
            self.imu,
            self.period_s / f64::from(self.substeps),
            self.substeps,
        );
        Ok(Session::with_onboard(world, onboard, Some(ticks)))
    }
}

/// The paper-profile world (see the [module docs](self)).
#[derive(Debug, Clone)]
pub struct PaperWorld {
    params: Params,
    disturbances: DisturbanceSchedule,
    integrator: Adaptive<12>,
    law: Controller,
    setpoint: Setpoint,
    imu: Imu,
    physics_step_s: f64,
    substeps: u32,
    step_index: u64,
    breakpoints: Vec<f64>,
    truth: PlantState,
}

impl PaperWorld {
    /// A world at t = 0 in state `initial`, driven by `law` towards its setpoint until the
    /// first [`World::actuate`].
    #[expect(
        clippy::too_many_arguments,
        reason = "each argument is one independent part of the world"
    )]
    pub fn new(
        params: Params,
        disturbances: DisturbanceSchedule,
        (method, integrator): (Method, AdaptiveConfig),
        initial: State,
        (law, setpoint): (Controller, Setpoint),
        imu: (ImuConfig, u64),
        physics_step_s: f64,
        substeps: u32,
    ) -> Self {
        let mut truth = PlantState::new(&params, initial);
        truth.t = 0.0;
        Self {
            params,
            breakpoints: disturbances.breakpoints(),
            disturbances,
            integrator: Adaptive::new(method, integrator, 0.0, initial),
            law,
            setpoint,
            imu: Imu::new(imu.0, imu.1),
            physics_step_s,
            substeps,
            step_index: 0,
            truth,
        }
    }

    /// Current true state.
    pub fn state(&self) -> State {
        *self.integrator.state()
    }

    /// The integrator's counters so far.
    pub fn integrator_stats(&self) -> IntegratorStats {
        self.integrator.stats()
    }

    /// Integrates to `t_end` with the disturbance of time `t_dist` held.
    ///
    /// Like the disturbance, the law is the one of the segment's interior: at the segment's
    /// start it is evaluated just after it (one ulp). A law that has just switched at this tick
    /// still reports the old command *at* the tick (the supervisor's offset holds for
    /// t ≤ t_switch, [`quadd_controller::supervisor::Supervisor::offset_at`]); its value there
    /// is no part of the integral over the segment, and an integrator that also uses
    /// f(t_start) for its error estimate (Radau's) would see a jump that no step size removes.
    fn advance_segment<G>(&mut self, t_dist: f64, t_end: f64, each_step: G) -> Result<(), SimError>
    where
        G: FnMut(f64, &dyn Fn(f64) -> Option<State>),
    {
        let mut law_error = None;
        let (params, law, setpoint) = (&self.params, &self.law, &self.setpoint);
        let (force, torque) = self.disturbances.at(t_dist);
        let t_interior = self.integrator.t().next_up();
        let res = self.integrator.advance_to_observed(
            |t, x| {
                derivative(
                    params,
                    (&force, &torque),
                    law,
                    setpoint,
                    t.max(t_interior),
                    x,
                    &mut law_error,
                )
            },
            t_end,
            each_step,
        );
        if let Some(source) = law_error {
            return Err(law_failed(self.integrator.t(), &source));
        }
        res.map_err(SimError::Dynamics)
    }

    /// Samples the IMU at the current time; `dt` [s] is the sample interval.
    fn sample_imu(&mut self, dt: f64) -> Result<ImuSample, SimError> {
        let t = self.t();
        let x = self.state();
        let mut law_error = None;
        // The disturbance active over the sub-step just integrated.
        let (force, torque) = self.disturbances.at(t - 0.5 * self.physics_step_s);
        let d = derivative(
            &self.params,
            (&force, &torque),
            &self.law,
            &self.setpoint,
            t,
            &x,
            &mut law_error,
        )
        .map_err(|source| match &law_error {
            Some(e) => law_failed(t, e),
            None => SimError::Dynamics(source),
        })?;
        let accel = Vector3::new(d[state::VX], d[state::VY], d[state::VZ]);
        let specific_force = accel - Vector3::new(0.0, 0.0, self.params.g);
        Ok(self.imu.sample(t, &x, &specific_force, dt))
    }
}

fn law_failed(t: f64, e: &ControllerError) -> SimError {
    SimError::Law {
        t,
        source: e.clone(),
    }
}

impl World<StateFeedback> for PaperWorld {
    fn sense(&mut self) -> Result<Option<StateInput>, SimError> {
        let dt = self.physics_step_s * f64::from(self.substeps);
        let imu = self.sample_imu(dt)?;
        Ok(Some(StateInput {
            t: self.t(),
            state: self.state(),
            imu: Some(imu),
        }))
    }

    /// Hands the world the tick's law and integrates through the tick's physics sub-steps.
    fn actuate(
        &mut self,
        out: &StateFeedbackOutput,
        on_step: &mut dyn FnMut(&PlantState),
    ) -> Result<(), SimError> {
        self.law = out.law;
        self.setpoint = out.setpoint;
        self.truth.rotor_speed_rad_s = out.rotor_speeds_rad_s;
        let h = self.physics_step_s;
        let last = self.step_index + u64::from(self.substeps);
        // Dormand–Prince lands on every physics sub-step; Radau only on the tick (and the
        // breakpoints), taking steps as long as the tick, and samples the sub-steps from its
        // collocation polynomial.
        let mut land = match self.integrator.method() {
            Method::Dopri5 => self.step_index + 1,
            Method::Radau5 => last,
        };
        let mut truth = self.truth;
        let mut next = self.step_index + 1;
        let mut unsampled = false;
        loop {
            let t_land = step_time(h, land);
            loop {
                let t0 = self.integrator.t();
                let seg_end = self
                    .breakpoints
                    .iter()
                    .copied()
                    .find(|&b| b > t0 && b < t_land)
                    .unwrap_or(t_land);
                self.advance_segment(0.5 * (t0 + seg_end), seg_end, |t_reached, at| {
                    while next <= last && step_time(h, next) <= t_reached {
                        let t = step_time(h, next);
                        let Some(x) = at(t) else {
                            unsampled = true;
                            return;
                        };
                        truth.t = t;
                        truth.x = x;
                        on_step(&truth);
                        next += 1;
                    }
                })?;
                if unsampled {
                    return Err(SimError::Dynamics(DynamicsError::InvalidStep {
                        what: "a physics sub-step fell outside the integrator's last step",
                    }));
                }
                if seg_end >= t_land {
                    break;
                }
            }
            if land == last {
                break;
            }
            land += 1;
        }
        self.step_index = last;
        self.truth = truth;
        self.truth.t = self.integrator.t();
        self.truth.x = *self.integrator.state();
        Ok(())
    }

    fn truth(&self) -> Option<&PlantState> {
        Some(&self.truth)
    }

    fn t(&self) -> f64 {
        self.integrator.t()
    }
}

/// The time of physics step `i` [s] for steps of `physics_step_s`, computed from the integer
/// index so that tick times are exact multiples of the step (i · 1 ms lands exactly on 8 s,
/// 5 s, ...).
fn step_time(physics_step_s: f64, i: u64) -> f64 {
    let per_second = (1.0 / physics_step_s).round();
    if (per_second * physics_step_s - 1.0).abs() < 1e-12 {
        i as f64 / per_second
    } else {
        i as f64 * physics_step_s
    }
}

/// The derivative of eq. (13) under the continuous law plus the held disturbance (force NED
/// [N], torque body [N·m]); a law failure is stored in `law_error` (the integrator only
/// carries [`DynamicsError`]s).
fn derivative(
    params: &Params,
    (force, torque): (&Vector3<f64>, &Vector3<f64>),
    law: &Controller,
    setpoint: &Setpoint,
    t: f64,
    x: &State,
    law_error: &mut Option<ControllerError>,
) -> Result<State, DynamicsError> {
    let w = match law.wrench(t, x, setpoint) {
        Ok(w) => w,
        Err(e) => {
            *law_error = Some(e);
            return Err(DynamicsError::NonFinite {
                what: "control law output",
            });
        }
    };
    deriv_with_force(params, x, w.u, &(w.moments + torque), force)
}

/// A sampled paper-profile trajectory. Row i of every field belongs to time `t[i]`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PaperTrace {
    /// Sample times [s] (every physics step from t = 0).
    pub t: Vec<f64>,
    /// True states, pinned order.
    pub state: Vec<[f64; 12]>,
    /// Thrust u [N] the continuous law applied at the sample.
    pub u: Vec<f64>,
    /// Body moments [Mα, Mβ, Mγ] [N·m] the law applied at the sample.
    pub moments: Vec<[f64; 3]>,
    /// Active mode (1 or 2) over the step ending at the sample.
    pub mode: Vec<u8>,
    /// Rotor speed commands √max(0, H⁻¹[u, M]) of the tick [rad/s] (ideal actuators).
    pub omega: Vec<[f64; 4]>,
    /// Integrator counters.
    pub stats: IntegratorStats,
}

impl PaperTrace {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// The last state.
    pub fn final_state(&self) -> Option<[f64; 12]> {
        self.state.last().copied()
    }
}

/// Records every physics step into a [`PaperTrace`] and asks `stop` before each tick.
#[derive(Default)]
pub struct PaperTraceObserver<'a> {
    /// The trace so far.
    pub trace: PaperTrace,
    /// Asked before tick `k`: give up?
    pub stop: Option<&'a mut dyn FnMut(u64) -> bool>,
    /// `stop` said yes.
    pub interrupted: bool,
    /// The law failed at a sample (reported by [`run_paper`]).
    pub law_error: Option<(f64, ControllerError)>,
}

impl Observer<StateFeedback> for PaperTraceObserver<'_> {
    fn before_tick(&mut self, k: u64) -> Flow {
        if self.stop.as_mut().is_some_and(|stop| stop(k)) {
            self.interrupted = true;
            Flow::Stop
        } else {
            Flow::Continue
        }
    }

    fn on_step(&mut self, s: &PlantState, out: &StateFeedbackOutput) {
        let w = match out.law.wrench(s.t, &s.x, &out.setpoint) {
            Ok(w) => w,
            Err(e) => {
                self.law_error.get_or_insert((s.t, e));
                return;
            }
        };
        let tr = &mut self.trace;
        tr.t.push(s.t);
        tr.state.push(s.x.into());
        tr.u.push(w.u);
        tr.moments.push([w.moments.x, w.moments.y, w.moments.z]);
        tr.mode.push(out.mode.number());
        tr.omega.push(out.rotor_speeds_rad_s);
    }
}

/// Runs `run` to its end, sampled every physics step; `stop(k)` is asked before every tick
/// whether to give up (Python's Ctrl-C): then the run ends with [`SimError::Interrupted`].
pub fn run_paper(
    run: &PaperRun,
    stop: Option<&mut dyn FnMut(u64) -> bool>,
) -> Result<PaperTrace, SimError> {
    let mut session = run.session()?;
    let n = usize::try_from(session_samples(run)?).unwrap_or(usize::MAX);
    let mut obs = PaperTraceObserver {
        stop,
        ..PaperTraceObserver::default()
    };
    obs.trace.t.reserve(n);
    obs.trace.state.reserve(n);
    obs.trace.u.reserve(n);
    obs.trace.moments.reserve(n);
    obs.trace.mode.reserve(n);
    obs.trace.omega.reserve(n);
    session.run(&mut obs)?;
    if obs.interrupted {
        return Err(SimError::Interrupted);
    }
    if let Some((t, e)) = obs.law_error {
        return Err(law_failed(t, &e));
    }
    let mut trace = obs.trace;
    trace.stats = session.world().integrator_stats();
    Ok(trace)
}

/// Samples of a run's trace (every physics step and t = 0), bounded.
fn session_samples(run: &PaperRun) -> Result<u64, SimError> {
    let n = run.ticks()?.saturating_mul(u64::from(run.substeps)) + 1;
    if n > 50_000_001 {
        return Err(SimError::Config(format!(
            "{n} trace samples: at most 5e7 (shorten the run or lengthen the physics step)"
        )));
    }
    Ok(n)
}
