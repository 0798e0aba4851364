//! Scenario runners shared by the daemon and the Python bindings: the paper's Examples 1–3
//! (paper profile, continuous-time control inside the adaptive integrator) and a sampled-loop
//! runner for the flight profile (plant with rotor limits and motor lag, zero-order hold).
//!
//! # Pinned examples (docs/paper.md, paper §6.2)
//!
//! | name | initial state | setpoint | disturbance | duration | modes |
//! | --- | --- | --- | --- | --- | --- |
//! | `example1` | ξ(0) = [π/6, −π/6, 0], z(0) = −10 m, rest 0 | z_d = −10 m | none | 10 s | mode 1 |
//! | `example2` | 0 | z_d = 0 | M = [2, 2, 0] N·m, 5 ≤ t < 7 s | 20 s | mode 1 |
//! | `example3` | 0 | 0 | as example2 | 20 s | mode 2 from t = 8 s |
//!
//! # How a paper-profile run works
//!
//! The trace is sampled every `sample_period_s` (1 ms). Between samples [`Dopri5`] integrates
//! eq. (13) with the control law evaluated *inside* the derivative (the law is continuous in
//! (t, ζ) between supervisor updates, including the bumpless blend); at each sample the
//! supervisor decides the mode. Integration intervals are split at disturbance breakpoints, and
//! the disturbance is constant over each interval, so no step straddles the pulse's edges.
//! Allocation happens once before the run (the trace); nothing allocates per step.

use std::str::FromStr;

use nalgebra::Vector3;
use quadd_dynamics::environment::{DisturbanceSchedule, Environment};
use quadd_dynamics::integrate::{AdaptiveConfig, Dopri5, IntegratorStats};
use quadd_dynamics::model::deriv_with_force;
use quadd_dynamics::plant::{Actuation, Plant, PlantState};
use quadd_dynamics::state::{self, State};
use quadd_dynamics::{DynamicsError, Params};

use crate::ControllerError;
use crate::controller::{Controller, ControllerConfig, Setpoint};
use crate::profile::{self, FlightDesign};
use crate::supervisor::SwitchPolicy;

/// The paper's examples.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scenario {
    /// Attitude recovery from ξ(0) = [π/6, −π/6, 0] at 10 m (Fig. 3).
    Example1,
    /// Torque pulse and x/y drift under mode 1 (Fig. 4).
    Example2,
    /// As Example 2, switching to mode 2 at t = 8 s (Fig. 5).
    Example3,
}

/// The valid scenario names, as listed in errors.
pub const SCENARIO_NAMES: &str = "example1, example2, example3";

impl Scenario {
    /// All scenarios.
    pub const ALL: [Scenario; 3] = [Scenario::Example1, Scenario::Example2, Scenario::Example3];

    /// The name (`example1`, …).
    pub fn name(self) -> &'static str {
        match self {
            Scenario::Example1 => "example1",
            Scenario::Example2 => "example2",
            Scenario::Example3 => "example3",
        }
    }

    /// The pinned definition, with `switch_time_s` overriding the switch (any scenario: `Some`
    /// enables mode 2 at that time) and `duration_s` the length.
    pub fn spec(self, options: &ScenarioOptions) -> ScenarioSpec {
        let mut x0 = State::zeros();
        let (setpoint, disturbances, policy, duration) = match self {
            Scenario::Example1 => {
                x0[state::PHI] = std::f64::consts::FRAC_PI_6;
                x0[state::THETA] = -std::f64::consts::FRAC_PI_6;
                x0[state::Z] = -10.0;
                (
                    Setpoint::at(0.0, 0.0, -10.0),
                    DisturbanceSchedule::default(),
                    SwitchPolicy::Never,
                    10.0,
                )
            }
            Scenario::Example2 => (
                Setpoint::at(0.0, 0.0, 0.0),
                DisturbanceSchedule::example2_pulse(),
                SwitchPolicy::Never,
                20.0,
            ),
            Scenario::Example3 => (
                Setpoint::at(0.0, 0.0, 0.0),
                DisturbanceSchedule::example2_pulse(),
                SwitchPolicy::AtTime { t_s: 8.0 },
                20.0,
            ),
        };
        ScenarioSpec {
            initial_state: x0,
            setpoint,
            disturbances,
            policy: options
                .switch_time_s
                .map_or(policy, |t_s| SwitchPolicy::AtTime { t_s }),
            duration_s: options.duration_s.unwrap_or(duration),
        }
    }
}

impl FromStr for Scenario {
    type Err = ControllerError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Scenario::ALL
            .into_iter()
            .find(|sc| sc.name() == s)
            .ok_or_else(|| ControllerError::UnknownScenario {
                name: s.to_owned(),
                valid: SCENARIO_NAMES,
            })
    }
}

/// Overrides for a scenario run.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioOptions {
    /// Length \[s\] (`None`: the scenario's own).
    pub duration_s: Option<f64>,
    /// Random seed. The paper examples are noise-free and deterministic, so it does not change
    /// them; it is accepted so every scenario takes the same options.
    pub seed: u64,
    /// Switch to mode 2 at this time \[s\] (`None`: the scenario's own rule).
    pub switch_time_s: Option<f64>,
    /// Vehicle parameters (Table 1 by default).
    pub params: Params,
    /// Trace sampling period \[s\] (1e-3), also the supervisor's update period.
    pub sample_period_s: f64,
    /// Adaptive integrator settings.
    pub integrator: AdaptiveConfig,
}

impl Default for ScenarioOptions {
    fn default() -> Self {
        Self {
            duration_s: None,
            seed: 0,
            switch_time_s: None,
            params: Params::default(),
            sample_period_s: 1e-3,
            integrator: AdaptiveConfig {
                rtol: 1e-8,
                atol: 1e-10,
                ..AdaptiveConfig::default()
            },
        }
    }
}

/// A scenario's concrete definition.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioSpec {
    /// ζ(0) in the pinned order.
    pub initial_state: State,
    /// Regulation target.
    pub setpoint: Setpoint,
    /// External torques/forces.
    pub disturbances: DisturbanceSchedule,
    /// Mode-2 switching.
    pub policy: SwitchPolicy,
    /// Length \[s\].
    pub duration_s: f64,
}

/// A sampled trajectory. Row i of every field belongs to time `t[i]`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Trace {
    /// Sample times \[s\].
    pub t: Vec<f64>,
    /// States, pinned order.
    pub state: Vec<[f64; 12]>,
    /// Commanded thrust u \[N\] (the law's output; applied as is in the paper profile).
    pub u: Vec<f64>,
    /// Commanded body moments [Mα, Mβ, Mγ] [N·m].
    pub moments: Vec<[f64; 3]>,
    /// Active mode (1 or 2).
    pub mode: Vec<u8>,
    /// Rotor speed commands Ω [rad/s]: the allocator's output in a sampled run, √max(0, H⁻¹[u, M])
    /// (unconstrained) in the ideal-actuator paper profile.
    pub omega: Vec<[f64; 4]>,
    /// Integrator counters (paper profile; zero for sampled runs).
    pub stats: IntegratorStats,
}

impl Trace {
    fn with_capacity(n: usize) -> Self {
        Self {
            t: Vec::with_capacity(n),
            state: Vec::with_capacity(n),
            u: Vec::with_capacity(n),
            moments: Vec::with_capacity(n),
            mode: Vec::with_capacity(n),
            omega: Vec::with_capacity(n),
            stats: IntegratorStats::default(),
        }
    }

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

    fn push(&mut self, t: f64, x: &State, u: f64, m: &Vector3<f64>, mode: u8, omega: [f64; 4]) {
        self.t.push(t);
        let mut s = [0.0; 12];
        s.copy_from_slice(x.as_slice());
        self.state.push(s);
        self.u.push(u);
        self.moments.push([m.x, m.y, m.z]);
        self.mode.push(mode);
        self.omega.push(omega);
    }
}

/// Runs the scenario called `name` (see [`SCENARIO_NAMES`]) in the paper profile.
pub fn run(name: &str, options: &ScenarioOptions) -> Result<Trace, ControllerError> {
    run_scenario(name.parse()?, options)
}

/// Runs `scenario` in the paper profile.
pub fn run_scenario(
    scenario: Scenario,
    options: &ScenarioOptions,
) -> Result<Trace, ControllerError> {
    let spec = scenario.spec(options);
    let config = profile::paper_config(&options.params, spec.policy)?;
    run_continuous(&spec, &config, options)
}

fn sample_count(duration_s: f64, dt: f64) -> Result<usize, ControllerError> {
    if !(0.0..=1e6).contains(&duration_s) {
        return Err(ControllerError::Invalid {
            what: "duration",
            why: "must be finite, >= 0 and <= 1e6 s",
        });
    }
    if !(dt.is_finite() && dt > 0.0) {
        return Err(ControllerError::Invalid {
            what: "sample period",
            why: "must be finite and > 0",
        });
    }
    let n = (duration_s / dt).round();
    if n > 5e7 {
        return Err(ControllerError::Invalid {
            what: "duration / sample period",
            why: "at most 5e7 samples",
        });
    }
    Ok(n as usize)
}

/// Runs `spec` with `config` in continuous time (control law inside [`Dopri5`]), ideal actuators,
/// sampling the trace every `options.sample_period_s`.
pub fn run_continuous(
    spec: &ScenarioSpec,
    config: &ControllerConfig,
    options: &ScenarioOptions,
) -> Result<Trace, ControllerError> {
    let params = options.params;
    params.validate().map_err(|_| ControllerError::Invalid {
        what: "vehicle parameters",
        why: "failed validation (see Params::validate)",
    })?;
    let dt = options.sample_period_s;
    let n = sample_count(spec.duration_s, dt)?;
    let mut ctrl = Controller::new(config, &params)?;
    let sp = spec.setpoint;
    let breaks = spec.disturbances.breakpoints();
    let mut integ = Dopri5::new(options.integrator, 0.0, spec.initial_state);
    let mut trace = Trace::with_capacity(n + 1);
    let mut t_prev = 0.0;
    for k in 0..=n {
        let t_k = k as f64 * dt;
        if k > 0 {
            // Integrate (t_prev, t_k], split at the disturbance breakpoints inside it.
            let mut a = t_prev;
            let inner = breaks.iter().copied().filter(|&b| b > t_prev && b < t_k);
            for b in inner.chain(std::iter::once(t_k)) {
                let (force, torque) = spec.disturbances.at(0.5 * (a + b));
                let mut law_error: Option<ControllerError> = None;
                let res = integ.advance_to(
                    |t, x| {
                        let w = ctrl.wrench(t, x, &sp).map_err(|e| {
                            law_error = Some(e);
                            DynamicsError::NonFinite {
                                what: "control law",
                            }
                        })?;
                        deriv_with_force(&params, x, w.u, &(w.moments + torque), &force)
                    },
                    b,
                );
                if let Err(e) = res {
                    return Err(law_error.unwrap_or(ControllerError::Dynamics(e)));
                }
                a = b;
            }
        }
        let x = *integ.state();
        ctrl.update_mode(t_k, &x, &sp)?;
        let w = ctrl.wrench(t_k, &x, &sp)?;
        let omega = quadd_dynamics::mixer::speeds_from_squares(
            &ctrl.allocator().unconstrained(w.u, &w.moments),
        );
        trace.push(t_k, &x, w.u, &w.moments, ctrl.mode().number(), omega);
        t_prev = t_k;
    }
    trace.stats = integ.stats();
    Ok(trace)
}

/// How a sampled run drives the plant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Actuators {
    /// The law's wrench applied exactly (no rotor limits, no lag).
    Ideal,
    /// The allocator's rotor speeds, clipped to the rotor limits and lagged by the motor model.
    Rotors,
}

/// Options of a sampled (zero-order-hold) closed-loop run.
#[derive(Debug, Clone, PartialEq)]
pub struct SampledRun {
    /// Plant parameters (rotor limits, motor time constant).
    pub params: Params,
    /// Environment (ground, disturbances, wind).
    pub environment: Environment,
    /// ζ(0).
    pub initial_state: State,
    /// Regulation target.
    pub setpoint: Setpoint,
    /// Control period Ts \[s\]: one controller step and one plant step per tick.
    pub sample_period_s: f64,
    /// Length \[s\].
    pub duration_s: f64,
    /// Actuation model.
    pub actuators: Actuators,
}

/// A sampled closed loop: at each tick the controller steps on the true state and its command is
/// held for Ts (zero-order hold) while [`Plant::step`] advances the vehicle. The trace has one
/// row per tick. The state feedback is the truth (estimation belongs to `quadd-vision`).
pub fn run_sampled(run: &SampledRun, config: &ControllerConfig) -> Result<Trace, ControllerError> {
    let dt = run.sample_period_s;
    let n = sample_count(run.duration_s, dt)?;
    let plant = Plant::new(run.params, run.environment.clone());
    let mut ctrl = Controller::new(config, &run.params)?;
    let mut s = PlantState::new(&run.params, run.initial_state);
    let mut trace = Trace::with_capacity(n + 1);
    for k in 0..=n {
        let t = k as f64 * dt;
        let cmd = ctrl.step(t, &s.x, &run.setpoint)?;
        trace.push(
            t,
            &s.x,
            cmd.wrench.u,
            &cmd.wrench.moments,
            cmd.mode.number(),
            cmd.allocation.omega_rad_s,
        );
        if k == n {
            break;
        }
        let act = match run.actuators {
            Actuators::Ideal => Actuation::Wrench {
                u: cmd.wrench.u,
                moments: cmd.wrench.moments,
            },
            Actuators::Rotors => Actuation::RotorSpeeds(cmd.allocation.omega_rad_s),
        };
        s.t = t;
        plant.step(&mut s, &act, dt)?;
    }
    Ok(trace)
}

/// The flight profile closed loop: [`profile::flight_config`] gains, 200 Hz zero-order hold,
/// rotor limits and motor lag ([`profile::flight_params`]), from `initial_state` to `setpoint`.
pub fn run_flight(
    base: &Params,
    design: &FlightDesign,
    initial_state: State,
    setpoint: Setpoint,
    duration_s: f64,
    environment: Environment,
) -> Result<Trace, ControllerError> {
    let params = profile::flight_params(base, design);
    let (config, _) = profile::flight_config(&params, design)?;
    run_sampled(
        &SampledRun {
            params,
            environment,
            initial_state,
            setpoint,
            sample_period_s: design.sample_period_s,
            duration_s,
            actuators: Actuators::Rotors,
        },
        &config,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_names_list_the_valid_ones() {
        let err = run("example9", &ScenarioOptions::default()).unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("example9"), "{msg}");
        for n in ["example1", "example2", "example3"] {
            assert!(msg.contains(n), "{msg}");
            assert_eq!(n.parse::<Scenario>().unwrap().name(), n);
        }
    }

    #[test]
    fn bad_durations_are_errors() {
        let opts = ScenarioOptions {
            duration_s: Some(f64::NAN),
            ..ScenarioOptions::default()
        };
        assert!(run("example1", &opts).is_err());
        let opts = ScenarioOptions {
            duration_s: Some(-1.0),
            ..ScenarioOptions::default()
        };
        assert!(run("example1", &opts).is_err());
    }

    #[test]
    fn trace_is_sampled_every_millisecond() {
        let opts = ScenarioOptions {
            duration_s: Some(0.05),
            ..ScenarioOptions::default()
        };
        let tr = run("example1", &opts).unwrap();
        assert_eq!(tr.len(), 51);
        assert!((tr.t[50] - 0.05).abs() < 1e-15);
        assert!(tr.t.windows(2).all(|w| (w[1] - w[0] - 1e-3).abs() < 1e-12));
        assert!((tr.state[0][state::PHI] - std::f64::consts::FRAC_PI_6).abs() < f64::EPSILON);
        assert!(tr.mode.iter().all(|&m| m == 1));
    }
}
