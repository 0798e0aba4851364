//! The onboard part of the paper's Examples 1–3 (§6.2, paper profile): the two-mode controller
//! of §4 on **full-state feedback**, as in the paper — the controller's input is the state ζ
//! itself (a motion-capture–like full-state sensor; estimate = truth), and the actuators are
//! ideal (the wrench is applied as commanded, rotor speeds √(H⁻¹ [u, M]) of eq. (12), never
//! saturated).
//!
//! One tick at sample time t: the supervisor decides the mode on ζ(t) (switch at a set time,
//! or on convergence), the active law gives the wrench (Lemma 1 and 2 in mode 1, eq. (25)'s
//! linear feedback in mode 2), and the allocation of eq. (12) gives the rotor speeds. Table 1's
//! gains are too stiff for any zero-order hold (docs/paper.md, errata), so the output also
//! carries the law itself, with its updated supervisor, for the paper world to evaluate
//! continuously until the next tick: the command of this profile is the control law.
//!
//! Nothing here reads a clock or a device: time and state come in with [`StateInput`].

use quadd_controller::supervisor::Transition;
use quadd_controller::{Controller, ControllerConfig, Mode, Setpoint, Wrench};
use quadd_dynamics::mixer::speeds_from_squares;
use quadd_dynamics::sensors::ImuSample;
use quadd_dynamics::{Params, State};

use crate::FlightError;

/// What the full-state sensor reports at one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StateInput {
    /// Sample time [s].
    pub t: f64,
    /// The state ζ in the pinned order (position NED [m], Euler angles [rad], velocity NED
    /// [m/s], body rates [rad/s]).
    pub state: State,
    /// The IMU sample of the tick (body FRD), logged with the run; the state-feedback law does
    /// not use it.
    pub imu: Option<ImuSample>,
}

/// The output of one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StateFeedbackOutput {
    /// Sample time [s].
    pub t: f64,
    /// The law's wrench at the sample: thrust u [N], body moments [N·m].
    pub wrench: Wrench,
    /// Rotor speed commands of the ideal allocation, √max(0, H⁻¹ [u, M]) [rad/s].
    pub rotor_speeds_rad_s: [f64; 4],
    /// The active mode after the supervisor's decision.
    pub mode: Mode,
    /// The mode switch decided at this sample, if any.
    pub transition: Option<Transition>,
    /// The control law with its updated supervisor, to be evaluated continuously until the
    /// next tick.
    pub law: Controller,
    /// The regulation target.
    pub setpoint: Setpoint,
}

/// The paper's state-feedback controller (see the [module docs](self)).
#[derive(Debug, Clone)]
pub struct StateFeedback {
    controller: Controller,
    setpoint: Setpoint,
}

impl StateFeedback {
    /// The controller `config` for the vehicle `params`, regulating to `setpoint`.
    pub fn new(
        config: &ControllerConfig,
        params: &Params,
        setpoint: Setpoint,
    ) -> Result<Self, FlightError> {
        Ok(Self {
            controller: Controller::new(config, params)?,
            setpoint,
        })
    }

    /// The controller (its supervisor holds the mode).
    pub fn controller(&self) -> &Controller {
        &self.controller
    }

    /// The regulation target.
    pub fn setpoint(&self) -> &Setpoint {
        &self.setpoint
    }

    /// One tick: supervisor, law and allocation on the sensed state (see the
    /// [module docs](self)). Pure apart from the supervisor's own state.
    pub fn tick(&mut self, input: &StateInput) -> Result<StateFeedbackOutput, FlightError> {
        let (t, x, sp) = (input.t, &input.state, &self.setpoint);
        let transition = self.controller.update_mode(t, x, sp)?;
        let wrench = self.controller.wrench(t, x, sp)?;
        let rotor_speeds_rad_s = speeds_from_squares(
            &self
                .controller
                .allocator()
                .unconstrained(wrench.u, &wrench.moments),
        );
        Ok(StateFeedbackOutput {
            t,
            wrench,
            rotor_speeds_rad_s,
            mode: self.controller.mode(),
            transition,
            law: self.controller,
            setpoint: self.setpoint,
        })
    }
}

#[cfg(test)]
#[allow(
    clippy::unwrap_used,
    clippy::float_cmp,
    reason = "tests: a panic is the failure report; the allocation is compared bit for bit"
)]
mod tests {
    use super::*;
    use quadd_controller::SwitchPolicy;
    use quadd_controller::profile::paper_config;

    #[test]
    fn hover_at_the_setpoint_commands_the_weight_and_the_hover_speed_on_every_rotor() {
        // GIVEN the paper's controller at its setpoint, level and at rest
        let p = Params::default();
        let cfg = paper_config(&p, SwitchPolicy::Never).unwrap();
        let mut fb = StateFeedback::new(&cfg, &p, Setpoint::at(0.0, 0.0, -1.0)).unwrap();
        let mut x = State::zeros();
        x[quadd_dynamics::state::Z] = -1.0;
        // WHEN one tick runs
        let out = fb
            .tick(&StateInput {
                t: 0.0,
                state: x,
                imu: None,
            })
            .unwrap();
        // THEN the thrust is m·g (Lemma 2 at rest), no moment, and each rotor turns at the
        // speed whose thrust b·Ω² carries a quarter of the weight (eq. (12))
        assert!((out.wrench.u - p.m * p.g).abs() < 1e-12, "{}", out.wrench.u);
        assert!(out.wrench.moments.norm() < 1e-12);
        let hover = (p.m * p.g / (4.0 * p.b)).sqrt();
        for w in out.rotor_speeds_rad_s {
            assert!((w - hover).abs() < 1e-9 * hover, "{w} vs {hover}");
        }
        assert_eq!(out.mode, Mode::AttitudeAltitude);
        assert_eq!(out.transition, None);
        // AND the law handed on is the controller after the tick
        assert_eq!(&out.law, fb.controller());
    }

    #[test]
    fn the_switch_time_changes_the_mode_at_that_sample_and_reports_the_transition() {
        let p = Params::default();
        let cfg = paper_config(&p, SwitchPolicy::AtTime { t_s: 0.01 }).unwrap();
        let mut fb = StateFeedback::new(&cfg, &p, Setpoint::at(0.0, 0.0, 0.0)).unwrap();
        let input = |t| StateInput {
            t,
            state: State::zeros(),
            imu: None,
        };
        assert_eq!(fb.tick(&input(0.005)).unwrap().transition, None);
        let out = fb.tick(&input(0.01)).unwrap();
        let tr = out.transition.unwrap();
        assert_eq!(
            (tr.t, tr.from, tr.to),
            (0.01, Mode::AttitudeAltitude, Mode::LinearPosition)
        );
        assert_eq!(out.mode, Mode::LinearPosition);
    }
}
