//! The simulated world of the paper profile: the rigid body of eq. (13) with ideal actuators and
//! the scenario's disturbances, integrated by Dormand–Prince 5(4) with the control law evaluated
//! **continuously** inside the integrator (Table 1's gains are too stiff for any zero-order
//! hold, docs/paper.md "Errata"). The executor's tick only samples this trajectory and, between
//! ticks, hands the world the controller with its updated supervisor (mode and bumpless blend).
//!
//! The world lands exactly on every physics sub-step (`loop.physics_step_s`, 1 ms by default:
//! five per 5 ms tick) and on the disturbance breakpoints, which are whole milliseconds in the
//! pinned examples. No allocation per step.

use nalgebra::Vector3;
use quadd_controller::{Controller, ControllerError, Setpoint};
use quadd_dynamics::environment::DisturbanceSchedule;
use quadd_dynamics::integrate::{AdaptiveConfig, Dopri5};
use quadd_dynamics::model::deriv_with_force;
use quadd_dynamics::sensors::{Imu, ImuConfig, ImuSample};
use quadd_dynamics::state;
use quadd_dynamics::{DynamicsError, Params, State};

/// A failure of the simulated world.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WorldError {
    /// The integrator or the model failed (singularity, non-finite state, step underflow).
    #[error("plant integration failed at t = {t} s: {source}")]
    Dynamics {
        /// Simulated time reached [s].
        t: f64,
        /// The cause.
        source: DynamicsError,
    },
    /// The control law failed inside the integrator.
    #[error("control law failed at t = {t} s: {source}")]
    Controller {
        /// Simulated time reached [s].
        t: f64,
        /// The cause.
        source: ControllerError,
    },
}

/// The paper-profile world (see the [module docs](self)).
#[derive(Debug, Clone)]
pub struct PaperWorld {
    params: Params,
    disturbances: DisturbanceSchedule,
    integrator: Dopri5<12>,
    law: Controller,
    setpoint: Setpoint,
    imu: Imu,
    physics_step_s: f64,
    substeps: u32,
    step_index: u64,
    breakpoints: Vec<f64>,
}

impl PaperWorld {
    /// A world at t = 0 in state `initial`, driven by `law` towards `setpoint`.
    #[expect(
        clippy::too_many_arguments,
        reason = "each argument is one independent part of the world"
    )]
    pub fn new(
        params: Params,
        disturbances: DisturbanceSchedule,
        integrator: AdaptiveConfig,
        initial: State,
        law: Controller,
        setpoint: Setpoint,
        imu: (ImuConfig, u64),
        physics_step_s: f64,
        substeps: u32,
    ) -> Self {
        Self {
            params,
            breakpoints: disturbances.breakpoints(),
            disturbances,
            integrator: Dopri5::new(integrator, 0.0, initial),
            law,
            setpoint,
            imu: Imu::new(imu.0, imu.1),
            physics_step_s,
            substeps,
            step_index: 0,
        }
    }

    /// Current simulated time [s].
    pub fn t(&self) -> f64 {
        self.integrator.t()
    }

    /// Current true state.
    pub fn state(&self) -> State {
        *self.integrator.state()
    }

    /// Replaces the controller used inside the integrator (mode, blend) from the next step on.
    pub fn set_law(&mut self, law: &Controller) {
        self.law = *law;
    }

    /// The time of physics step `i` [s], computed from the integer index so that tick times
    /// are exact multiples of the step (i · 1 ms lands exactly on 8 s, 5 s, ...).
    fn step_time(&self, i: u64) -> f64 {
        let per_second = (1.0 / self.physics_step_s).round();
        if (per_second * self.physics_step_s - 1.0).abs() < 1e-12 {
            i as f64 / per_second
        } else {
            i as f64 * self.physics_step_s
        }
    }

    /// The time of tick `k` [s].
    pub fn tick_time(&self, k: u64) -> f64 {
        self.step_time(k * u64::from(self.substeps))
    }

    /// Advances through the physics sub-steps of one tick, to tick `k`'s time.
    ///
    /// The disturbances are piecewise constant: each integration segment (a sub-step, split at
    /// any disturbance breakpoint inside it) uses the disturbance active in its interior, so no
    /// Runge–Kutta stage straddles a jump (a stage evaluated exactly at a switch-on time would
    /// otherwise see the next segment's torque and stall the step-size control).
    pub fn advance_to_tick(&mut self, k: u64) -> Result<(), WorldError> {
        let end = k * u64::from(self.substeps);
        while self.step_index < end {
            let next = self.step_index + 1;
            let t_next = self.step_time(next);
            loop {
                let t0 = self.integrator.t();
                let seg_end = self
                    .breakpoints
                    .iter()
                    .copied()
                    .find(|&b| b > t0 && b < t_next)
                    .unwrap_or(t_next);
                self.advance_segment(0.5 * (t0 + seg_end), seg_end)?;
                if seg_end >= t_next {
                    break;
                }
            }
            self.step_index = next;
        }
        Ok(())
    }

    /// Integrates to `t_end` with the disturbance of time `t_dist` held.
    fn advance_segment(&mut self, t_dist: f64, t_end: f64) -> Result<(), WorldError> {
        let mut law_error = None;
        let (params, law, setpoint) = (&self.params, &self.law, &self.setpoint);
        let (force, torque) = self.disturbances.at(t_dist);
        let res = self.integrator.advance_to(
            |t, x| {
                derivative(
                    params,
                    (&force, &torque),
                    law,
                    setpoint,
                    t,
                    x,
                    &mut law_error,
                )
            },
            t_end,
        );
        if let Some(source) = law_error {
            return Err(WorldError::Controller {
                t: self.integrator.t(),
                source,
            });
        }
        res.map_err(|source| WorldError::Dynamics {
            t: self.integrator.t(),
            source,
        })
    }

    /// Samples the IMU at the current time; `dt` [s] is the sample interval.
    pub fn sample_imu(&mut self, dt: f64) -> Result<ImuSample, WorldError> {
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
        .map_err(|source| match law_error {
            Some(e) => WorldError::Controller { t, source: e },
            None => WorldError::Dynamics { t, source },
        })?;
        let accel = Vector3::new(d[state::VX], d[state::VY], d[state::VZ]);
        let specific_force = accel - Vector3::new(0.0, 0.0, self.params.g);
        Ok(self.imu.sample(t, &x, &specific_force, dt))
    }
}

/// The derivative of eq. (13) under the continuous law plus the held disturbance (force NED
/// [N], torque body [N·m]); a law failure is
/// stored in `law_error` (the integrator only carries [`DynamicsError`]s).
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
