//! The full controller: supervisor + the active law + bumpless blend + allocation, as one pure
//! core with explicit state (PX4 style). No I/O, no clock (time is an argument), no allocation.

use nalgebra::{Vector3, Vector4};
use quadd_dynamics::Params;
use quadd_dynamics::state::State;

use crate::ControllerError;
use crate::allocation::{Allocation, Allocator};
use crate::altitude::AltitudeLaw;
use crate::attitude::AttitudeLaw;
use crate::mode2::LinearFeedback;
use crate::supervisor::{Mode, Supervisor, SupervisorConfig, Transition, pack};

/// The regulation target: position ζ_d and yaw ψ_d (ξ_d = [0, 0, ψ_d], velocities and rates 0).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Setpoint {
    /// Desired position [x_d, y_d, z_d], NED \[m\] (z_d = −h). Mode 1 uses z_d only.
    pub position_ned_m: Vector3<f64>,
    /// Desired yaw ψ_d \[rad\].
    pub yaw_rad: f64,
    /// Acceleration feed-forward [m/s², NED]: the acceleration the law produces on top of its
    /// feedback. Horizontal: mode 2 takes it in its error
    /// ([`crate::mode2::LinearFeedback::error`]); mode 1 tilts to produce it (the attitude
    /// set-point of [`Controller::law`]). Vertical (down): both laws add −m·a_z to the thrust
    /// (eq. 19's g becomes g − a_z; mode 2's u = m (g − u₁ − a_z)). Zero in the paper's laws.
    pub acceleration_ned_m_s2: Vector3<f64>,
}

impl Setpoint {
    /// Hold position (x, y, z) NED \[m\] with yaw 0.
    pub fn at(x: f64, y: f64, z: f64) -> Self {
        Self {
            position_ned_m: Vector3::new(x, y, z),
            yaw_rad: 0.0,
            acceleration_ned_m_s2: Vector3::zeros(),
        }
    }
}

/// Total thrust u \[N\] (along −z_b) and body moments M_b [N·m] (FRD).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wrench {
    /// Total thrust u \[N\].
    pub u: f64,
    /// Body moments [Mα, Mβ, Mγ] [N·m].
    pub moments: Vector3<f64>,
}

/// The output of one [`Controller::step`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    /// Sample time \[s\].
    pub t: f64,
    /// Mode in force for this command.
    pub mode: Mode,
    /// The law's wrench (before allocation).
    pub wrench: Wrench,
    /// Rotor speeds and the wrench they really produce (rotor limits applied).
    pub allocation: Allocation,
    /// Set when the mode changed at this sample.
    pub transition: Option<Transition>,
}

/// Everything that defines a controller (see [`crate::profile`] for the paper and flight sets).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerConfig {
    /// Mode 1 torque law (eq. 15).
    pub attitude: AttitudeLaw,
    /// Mode 1 thrust law (eq. 19).
    pub altitude: AltitudeLaw,
    /// Mode 2 linear feedback (eq. 24–26).
    pub mode2: LinearFeedback,
    /// Mode switching.
    pub supervisor: SupervisorConfig,
}

/// The two-mode controller of §4 with allocation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Controller {
    attitude: AttitudeLaw,
    altitude: AltitudeLaw,
    mode2: LinearFeedback,
    supervisor: Supervisor,
    allocator: Allocator,
    /// Gravity [m/s²] (mode 1's tilt for an acceleration feed-forward).
    gravity: f64,
}

impl Controller {
    /// A controller in mode 1 for the vehicle `params` (used for the allocator).
    pub fn new(config: &ControllerConfig, params: &Params) -> Result<Self, ControllerError> {
        Ok(Self {
            attitude: config.attitude,
            altitude: config.altitude,
            mode2: config.mode2,
            supervisor: Supervisor::new(config.supervisor)?,
            allocator: Allocator::new(params),
            gravity: params.g,
        })
    }

    /// The active mode.
    pub fn mode(&self) -> Mode {
        self.supervisor.mode()
    }

    /// The supervisor (mode, last transition).
    pub fn supervisor(&self) -> &Supervisor {
        &self.supervisor
    }

    /// Mutable access to the supervisor (e.g. to force a mode).
    pub fn supervisor_mut(&mut self) -> &mut Supervisor {
        &mut self.supervisor
    }

    /// The allocator.
    pub fn allocator(&self) -> &Allocator {
        &self.allocator
    }

    /// The command [u, Mα, Mβ, Mγ] of `mode`'s law alone at state `x` (no blend).
    #[inline]
    pub fn law(
        &self,
        mode: Mode,
        x: &State,
        setpoint: &Setpoint,
    ) -> Result<Vector4<f64>, ControllerError> {
        if !(setpoint.position_ned_m.sum()
            + setpoint.yaw_rad
            + setpoint.acceleration_ned_m_s2.sum())
        .is_finite()
        {
            return Err(ControllerError::NonFinite { what: "setpoint" });
        }
        match mode {
            Mode::AttitudeAltitude => {
                // Eq. (15) about ξ_d = [φ_d, θ_d, ψ_d]: level (the paper's law) unless an
                // acceleration feed-forward asks for a tilt. With the thrust ≈ m g, eq. (6)'s
                // thrust direction gives a_N ≈ −g (θ cos ψ + φ sin ψ), a_E ≈ −g (θ sin ψ −
                // φ cos ψ), so θ_d = −(a_N cos ψ + a_E sin ψ)/g, φ_d = (a_E cos ψ − a_N sin ψ)/g.
                let a = setpoint.acceleration_ned_m_s2;
                let (s, c) = setpoint.yaw_rad.sin_cos();
                let xi_d = Vector3::new(
                    (a.y * c - a.x * s) / self.gravity,
                    -(a.x * c + a.y * s) / self.gravity,
                    setpoint.yaw_rad,
                );
                let m = self.attitude.update(x, &xi_d)?;
                let u = self
                    .altitude
                    .update_with_feedforward(x, setpoint.position_ned_m.z, a.z)?;
                Ok(pack(u, &m))
            }
            Mode::LinearPosition => {
                let (u, m) = self.mode2.update(
                    x,
                    &setpoint.position_ned_m,
                    setpoint.yaw_rad,
                    &setpoint.acceleration_ned_m_s2,
                )?;
                Ok(pack(u, &m))
            }
        }
    }

    /// The wrench of the active mode plus the bumpless offset at time `t` — a pure function of
    /// (t, x) between supervisor updates, so it can be evaluated inside an integrator.
    #[inline]
    pub fn wrench(
        &self,
        t: f64,
        x: &State,
        setpoint: &Setpoint,
    ) -> Result<Wrench, ControllerError> {
        let c = self.law(self.supervisor.mode(), x, setpoint)? + self.supervisor.offset_at(t);
        Ok(Wrench {
            u: c[0].max(self.altitude.guards().thrust_min_n),
            moments: Vector3::new(c[1], c[2], c[3]),
        })
    }

    /// Runs the supervisor at sample time `t`; on a switch, starts the bumpless blend so that
    /// the command at `t` is unchanged (see [`crate::supervisor`] for the bound).
    pub fn update_mode(
        &mut self,
        t: f64,
        x: &State,
        setpoint: &Setpoint,
    ) -> Result<Option<Transition>, ControllerError> {
        let before = self.supervisor;
        let tr = self
            .supervisor
            .update(t, x, setpoint.position_ned_m.z, setpoint.yaw_rad);
        if let Some(tr) = tr {
            let old = self.law(tr.from, x, setpoint)? + before.offset_at(t);
            let new = self.law(tr.to, x, setpoint)?;
            self.supervisor.start_blend(t, old - new);
        }
        Ok(tr)
    }

    /// One full control step at sample time `t`: supervisor, law, blend, allocation.
    #[inline]
    pub fn step(
        &mut self,
        t: f64,
        x: &State,
        setpoint: &Setpoint,
    ) -> Result<Command, ControllerError> {
        let transition = self.update_mode(t, x, setpoint)?;
        let wrench = self.wrench(t, x, setpoint)?;
        let allocation = self.allocator.allocate(wrench.u, &wrench.moments)?;
        Ok(Command {
            t,
            mode: self.supervisor.mode(),
            wrench,
            allocation,
            transition,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::profile::{self, FlightDesign};
    use crate::supervisor::SwitchPolicy;
    use nalgebra::Vector2;
    use proptest::prelude::*;
    use quadd_dynamics::state;

    /// Built once: the flight design solves a DARE and checks eigenvalues (slow in debug).
    static CONTROLLERS: std::sync::LazyLock<[Controller; 2]> = std::sync::LazyLock::new(build);

    fn controllers() -> [Controller; 2] {
        *CONTROLLERS
    }

    fn build() -> [Controller; 2] {
        let p = Params::default();
        let paper = profile::paper_config(&p, SwitchPolicy::AtTime { t_s: 0.5 }).unwrap();
        let design = FlightDesign::default();
        let fp = profile::flight_params(&p, &design);
        let (flight, _) = profile::flight_config(&fp, &design).unwrap();
        [
            Controller::new(&paper, &p).unwrap(),
            Controller::new(&flight, &fp).unwrap(),
        ]
    }

    #[test]
    fn hover_at_the_setpoint_commands_mg_and_no_moment_in_both_modes() {
        let p = Params::default();
        for mut c in controllers() {
            let mut x = State::zeros();
            x[state::Z] = -2.0;
            let sp = Setpoint::at(0.0, 0.0, -2.0);
            for mode in [Mode::AttitudeAltitude, Mode::LinearPosition] {
                let w = c.law(mode, &x, &sp).unwrap();
                assert!((w[0] - p.m * p.g).abs() < 1e-12, "{w}");
                assert!(w.fixed_rows::<3>(1).norm() < 1e-12);
            }
            let cmd = c.step(0.0, &x, &sp).unwrap();
            assert!(!cmd.allocation.saturation.any());
            assert!((cmd.allocation.u - p.m * p.g).abs() < 1e-9);
        }
    }

    #[test]
    fn non_finite_input_is_an_error() {
        for mut c in controllers() {
            let mut x = State::zeros();
            x[state::VX] = f64::NAN;
            let sp = Setpoint::at(0.0, 0.0, 0.0);
            c.supervisor_mut().force_mode(Mode::LinearPosition);
            assert!(c.step(1.0, &x, &sp).is_err());
            let sp = Setpoint::at(f64::INFINITY, 0.0, 0.0);
            assert!(c.step(1.0, &State::zeros(), &sp).is_err());
        }
    }

    proptest! {
        /// DESIGN invariant: never panic on finite input; either a finite command with rotor
        /// speeds inside the limits (flight) or an error (e.g. the Euler singularity).
        #[test]
        fn finite_input_never_panics_and_gives_finite_commands(
            pos in prop::array::uniform3(-1e4f64..1e4),
            vel in prop::array::uniform3(-1e3f64..1e3),
            phi in -10.0f64..10.0, theta in -1.5f64..1.5, psi in -10.0f64..10.0,
            rates in prop::array::uniform3(-1e3f64..1e3),
            t in 0.0f64..10.0,
        ) {
            let x = state::from_parts(
                &Vector3::from(pos), &Vector3::from(vel),
                &Vector3::new(phi, theta, psi), &Vector3::from(rates),
            );
            for mut c in controllers() {
                for _ in 0..3 {
                    if let Ok(cmd) = c.step(t, &x, &Setpoint::at(1.0, -2.0, -3.0)) {
                        prop_assert!(cmd.wrench.u.is_finite() && cmd.wrench.u > 0.0);
                        prop_assert!(cmd.wrench.moments.iter().all(|v| v.is_finite()));
                        prop_assert!(cmd.allocation.omega_rad_s.iter().all(|v| v.is_finite()));
                    }
                    c.supervisor_mut().force_mode(Mode::LinearPosition);
                }
            }
        }
    }

    /// Mode 1 with an acceleration feed-forward against a constant horizontal push (a steady
    /// wind) on the nonlinear model (eq. 13): without it the level law lets the push
    /// accelerate the vehicle away; with `a_ff = −F/m` it tilts into the push and the
    /// horizontal velocity stays near zero, at any heading. (The flight profile's mode 1: the
    /// paper's attitude gains are too stiff for a 1 ms explicit step without the motors' lag.)
    #[test]
    fn mode1_tilts_against_a_constant_push_with_the_acceleration_feed_forward() {
        let p = Params::default();
        let [_, flight] = controllers();
        let force = Vector3::new(0.5, -0.35, 0.0);
        for psi_d in [0.0, 0.9, -2.5] {
            let drift = |ff: Vector2<f64>| {
                let mut x = State::zeros();
                x[state::Z] = -1.5;
                x[state::PSI] = psi_d;
                let sp = Setpoint {
                    position_ned_m: Vector3::new(0.0, 0.0, -1.5),
                    yaw_rad: psi_d,
                    acceleration_ned_m_s2: Vector3::new(ff.x, ff.y, 0.0),
                };
                for k in 0..3000 {
                    let w = flight.law(Mode::AttitudeAltitude, &x, &sp).unwrap();
                    let m = Vector3::new(w[1], w[2], w[3]);
                    x = quadd_dynamics::integrate::rk4_step(
                        |_, s| quadd_dynamics::model::deriv_with_force(&p, s, w[0], &m, &force),
                        f64::from(k) * 1e-3,
                        &x,
                        1e-3,
                    )
                    .unwrap_or_else(|e| panic!("ψ_d {psi_d} ff {ff:?} t {k} ms: {e} at {x:?}"));
                }
                x[state::VX].hypot(x[state::VY])
            };
            let without = drift(Vector2::zeros());
            let with = drift(-Vector2::new(force.x, force.y) / p.m);
            assert!(
                without > 1.0,
                "ψ_d {psi_d}: the push accelerates the level law to {without} m/s"
            );
            assert!(
                with < 0.05 * without,
                "ψ_d {psi_d}: {with} m/s with the feed-forward, {without} m/s without"
            );
        }
    }
}
