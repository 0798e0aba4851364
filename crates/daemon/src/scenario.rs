//! The scenarios of `quadd --sim`: the paper's Examples 1–3 (§6, paper profile) with their
//! pinned initial conditions, disturbances, switching rules and durations, and the controller
//! each one runs.
//!
//! `hover` and `landing` (the vision mission) run on `quadd-sim`'s world and flight stack
//! ([`crate::vision_run`]); [`PaperScenario::new`] refuses them with
//! [`ScenarioError::NotAvailable`] because they are not paper-profile scenarios.

use nalgebra::SMatrix;
use quadd_controller::altitude::{AltitudeGuards, AltitudeLaw};
use quadd_controller::attitude::AttitudeLaw;
use quadd_controller::mode2::{self, LinearFeedback};
use quadd_controller::profile::paper_supervisor;
use quadd_controller::{ControllerConfig, ControllerError, Setpoint, SwitchPolicy};
use quadd_dynamics::State;
use quadd_dynamics::environment::{Disturbance, DisturbanceSchedule};
use quadd_dynamics::state;

use crate::config::Config;

/// A scenario name (docs/cli.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScenarioName {
    /// Example 1: ξ(0) = [π/6, −π/6, 0], z(0) = z_d = −10 m, 10 s, mode 1 only.
    Example1,
    /// Example 2: all states 0, z_d = 0, torque [2, 2, 0] N·m for 5 s ≤ t < 7 s, 20 s, mode 1.
    Example2,
    /// Example 3: as Example 2, switching to mode 2 at t = 8 s.
    Example3,
    /// Vision hover (issue 8).
    Hover,
    /// Vision landing (issue 8).
    Landing,
}

impl ScenarioName {
    /// The names accepted, for messages.
    pub const ALL_NAMES: &'static str = "example1, example2, example3, hover, landing";

    /// Parses a scenario name.
    pub fn parse(name: &str) -> Option<Self> {
        Some(match name {
            "example1" => Self::Example1,
            "example2" => Self::Example2,
            "example3" => Self::Example3,
            "hover" => Self::Hover,
            "landing" => Self::Landing,
            _ => return None,
        })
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
}

/// Why a scenario cannot run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScenarioError {
    /// The scenario needs parts that are not in this build.
    #[error("scenario `{0}` is not a paper-profile scenario (example1, example2, example3)")]
    NotAvailable(&'static str),
    /// The controller could not be built from the configuration.
    #[error("controller configuration: {0}")]
    Controller(#[from] ControllerError),
}

/// Everything that defines a paper-profile run.
#[derive(Debug, Clone)]
pub struct PaperScenario {
    /// Which example.
    pub name: ScenarioName,
    /// Initial state (pinned order).
    pub initial: State,
    /// Regulation target.
    pub setpoint: Setpoint,
    /// External disturbances.
    pub disturbances: DisturbanceSchedule,
    /// Controller (laws + supervisor).
    pub controller: ControllerConfig,
    /// The scenario's own duration [s].
    pub default_duration_s: f64,
}

impl PaperScenario {
    /// Builds scenario `name` from `config` (vehicle, controller gains, mission definitions).
    pub fn new(name: ScenarioName, config: &Config) -> Result<Self, ScenarioError> {
        let m = &config.mission;
        let (initial, setpoint, disturbances, policy, duration) = match name {
            ScenarioName::Example1 => {
                let mut x = State::zeros();
                x[state::Z] = m.example1_z_m;
                x[state::PHI] = m.example1_attitude_rad[0];
                x[state::THETA] = m.example1_attitude_rad[1];
                x[state::PSI] = m.example1_attitude_rad[2];
                (
                    x,
                    Setpoint::at(0.0, 0.0, m.example1_z_m),
                    DisturbanceSchedule::default(),
                    SwitchPolicy::Never,
                    10.0,
                )
            }
            ScenarioName::Example2 | ScenarioName::Example3 => {
                let pulse = DisturbanceSchedule::new(vec![Disturbance {
                    start_s: m.example2_torque_start_s,
                    end_s: m.example2_torque_end_s,
                    force_ned_n: [0.0; 3],
                    torque_body_nm: m.example2_torque_nm,
                }]);
                let policy = if name == ScenarioName::Example3 {
                    SwitchPolicy::AtTime {
                        t_s: config.controller.mode2_switch_time_s,
                    }
                } else {
                    SwitchPolicy::Never
                };
                (
                    State::zeros(),
                    Setpoint::at(0.0, 0.0, 0.0),
                    pulse,
                    policy,
                    20.0,
                )
            }
            ScenarioName::Hover | ScenarioName::Landing => {
                return Err(ScenarioError::NotAvailable(name.as_str()));
            }
        };
        Ok(Self {
            name,
            initial,
            setpoint,
            disturbances,
            controller: paper_controller(config, policy)?,
            default_duration_s: duration,
        })
    }
}

/// The paper profile's controller with the gains of `[controller]`: Lemma 1 (K, B), Lemma 2
/// (α, β) with the paper guards, mode-2 continuous LQR with Q = diag(q), R = diag(r) on the
/// hover linearization, and the paper supervisor with `policy` and `blend_s`.
pub fn paper_controller(
    config: &Config,
    policy: SwitchPolicy,
) -> Result<ControllerConfig, ControllerError> {
    let c = &config.controller;
    let params = &config.vehicle;
    let guards = AltitudeGuards::paper(params);
    let q = SMatrix::<f64, 12, 12>::from_diagonal(&SMatrix::<f64, 12, 1>::from(c.lqr_q_diag));
    let r = SMatrix::<f64, 4, 4>::from_diagonal(&SMatrix::<f64, 4, 1>::from(c.lqr_r_diag));
    let (k, _) = mode2::lqr_gain(params, &q, &r)?;
    let mut supervisor = paper_supervisor(policy);
    supervisor.blend_s = c.blend_s;
    Ok(ControllerConfig {
        attitude: AttitudeLaw::diagonal(c.attitude_k_nm_per_rad, c.attitude_b_nm_s_per_rad)?,
        altitude: AltitudeLaw::new(
            c.altitude_alpha_per_s2,
            c.altitude_beta_per_s,
            params,
            guards,
        )?,
        mode2: LinearFeedback::new(k, params, &guards, f64::INFINITY)?,
        supervisor,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use quadd_controller::profile::paper_config;

    #[test]
    fn default_gains_equal_the_controller_crates_paper_profile() {
        let config = Config::default();
        let ours = paper_controller(&config, SwitchPolicy::AtTime { t_s: 8.0 }).unwrap();
        let theirs = paper_config(&config.vehicle, SwitchPolicy::AtTime { t_s: 8.0 }).unwrap();
        assert_eq!(ours, theirs);
    }

    #[test]
    fn vision_scenarios_are_not_paper_scenarios() {
        let e = PaperScenario::new(ScenarioName::Landing, &Config::default()).unwrap_err();
        assert!(
            e.to_string().contains("not a paper-profile scenario"),
            "{e}"
        );
    }
}
