//! The simulated vehicle: rigid body (eq. 13) + rotors (T = bΩ², mixer H of eq. 12, optional
//! first-order motor lag) + environment (drag and wind, ground effect, ground contact,
//! disturbances), advanced by one explicit [`Plant::step`] with fixed-step RK4.
//!
//! # Ground contact
//! With a ground plane at z_g, a step that would end below it is cut at the crossing, found on
//! the cubic Hermite interpolant of (z, ż) over the step (exact for constant acceleration). The
//! velocity at the crossing is recorded as a [`Touchdown`], and the vehicle then rests on its
//! legs: z = z_g, velocity and body rates zero, roll and pitch levelled, yaw kept. It lifts off
//! when thrust (with ground effect) plus external force accelerate it upwards.

use nalgebra::{SVector, Vector3, Vector4};

use crate::environment::{Environment, ground_effect_factor};
use crate::integrate::rk4_step;
use crate::mixer::{Mixer, Saturation, speeds_from_squares};
use crate::model::{check_finite, deriv_unchecked};
use crate::state::{self, State};
use crate::{DynamicsError, Params, kinematics};

/// What drives the vehicle for one step (held constant over it: zero-order hold).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Actuation {
    /// Ideal actuators: total thrust u [N] along −z_b and body moments M [N·m] applied exactly,
    /// without rotor limits or lag (the paper's profile).
    Wrench {
        /// Total thrust u [N].
        u: f64,
        /// Body moments M_b [N·m].
        moments: Vector3<f64>,
    },
    /// Commanded rotor speeds Ω_cmd [rad/s], rotor order of Fig. 2; clipped to
    /// [Ω_min, Ω_max] and followed with the motor time constant.
    RotorSpeeds([f64; 4]),
}

/// The velocity at which the vehicle met the ground.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Touchdown {
    /// Time of contact [s].
    pub t: f64,
    /// Position at contact, NED [m].
    pub position_ned: [f64; 3],
    /// Velocity at contact, NED [m/s].
    pub velocity_ned: [f64; 3],
    /// Speed |v| at contact [m/s].
    pub speed: f64,
}

/// Ground-contact state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Contact {
    /// Resting on the ground.
    pub on_ground: bool,
    /// The most recent touchdown.
    pub last_touchdown: Option<Touchdown>,
    /// Number of touchdowns so far (bounces count).
    pub touchdowns: u32,
}

/// Everything about the plant that feeds the next step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantState {
    /// Simulation time [s].
    pub t: f64,
    /// Rigid-body state in the pinned order.
    pub x: State,
    /// Actual rotor speeds Ω [rad/s].
    pub rotor_speed_rad_s: [f64; 4],
    /// Ground contact.
    pub contact: Contact,
}

impl PlantState {
    /// Airborne at `x`, time 0, rotors at hover speed.
    pub fn new(params: &Params, x: State) -> Self {
        let w = params.hover_rotor_speed();
        Self {
            t: 0.0,
            x,
            rotor_speed_rad_s: [w; 4],
            contact: Contact::default(),
        }
    }

    /// Resting on the ground at z_g with rotors idle.
    pub fn on_ground(params: &Params, ground_z_m: f64, north_m: f64, east_m: f64) -> Self {
        let mut x = State::zeros();
        x[state::X] = north_m;
        x[state::Y] = east_m;
        x[state::Z] = ground_z_m;
        Self {
            t: 0.0,
            x,
            rotor_speed_rad_s: [params.rotor_speed_min_rad_s; 4],
            contact: Contact {
                on_ground: true,
                ..Contact::default()
            },
        }
    }
}

/// What happened during one step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepInfo {
    /// Which rotor commands were clipped to their limits.
    pub saturation: Saturation,
    /// Set if the vehicle touched down during this step.
    pub touchdown: Option<Touchdown>,
    /// Thrust u [N] produced at the end of the step (with ground effect).
    pub thrust: f64,
    /// Body moments [N·m] produced by the rotors at the end of the step.
    pub moments: Vector3<f64>,
    /// Specific force at the end of the step, NED [m/s²] (a − g e₃; what an accelerometer
    /// measures before rotation into the body frame).
    pub specific_force_ned: Vector3<f64>,
}

/// The simulated vehicle: parameters, mixer and environment. Immutable while it runs; all that
/// changes lives in [`PlantState`].
#[derive(Debug, Clone)]
pub struct Plant {
    params: Params,
    mixer: Mixer,
    environment: Environment,
}

/// Augmented state: rigid body (12) + rotor speeds (4).
type Augmented = SVector<f64, 16>;

impl Plant {
    /// A plant from validated parameters and an environment.
    pub fn new(params: Params, environment: Environment) -> Self {
        Self {
            mixer: Mixer::new(&params),
            params,
            environment,
        }
    }

    /// The parameters.
    pub fn params(&self) -> &Params {
        &self.params
    }

    /// The mixer (H of eq. 12).
    pub fn mixer(&self) -> &Mixer {
        &self.mixer
    }

    /// The environment.
    pub fn environment(&self) -> &Environment {
        &self.environment
    }

    fn ground_factor(&self, z: f64) -> f64 {
        match (self.params.ground_effect, self.environment.ground_z_m) {
            (true, Some(zg)) => ground_effect_factor(self.params.rotor_radius_m, zg - z),
            _ => 1.0,
        }
    }

    /// External force NED [N] (drag with wind + scheduled force) and body torque [N·m] at t.
    fn external(&self, t: f64, x: &State) -> (Vector3<f64>, Vector3<f64>) {
        let (mut f, m) = self.environment.disturbances.at(t);
        let c = self.params.linear_drag_n_s_per_m;
        if c.iter().any(|v| v.abs() > 0.0) {
            let rel = state::velocity(x) - self.environment.wind.at(t);
            f -= Vector3::new(c[0] * rel.x, c[1] * rel.y, c[2] * rel.z);
        }
        (f, m)
    }

    /// Thrust and moments of rotor speeds `omega` at height z (ground effect scales thrust
    /// and, with it, the roll/pitch moments; yaw drag torque is unaffected).
    fn rotor_wrench(&self, omega: &[f64; 4], z: f64) -> (f64, Vector3<f64>) {
        let (u, m) = self.mixer.wrench_from_speeds(omega);
        let k = self.ground_factor(z);
        (u * k, Vector3::new(m.x * k, m.y * k, m.z))
    }

    fn body_deriv(
        &self,
        t: f64,
        x: &State,
        u: f64,
        moments: &Vector3<f64>,
    ) -> Result<State, DynamicsError> {
        kinematics::check_pitch(x[state::THETA])?;
        let (f, m_ext) = self.external(t, x);
        let m = moments + m_ext;
        check_finite(x, u, &m, &f)?;
        Ok(deriv_unchecked(&self.params, x, u, &m, &f))
    }

    /// Advances `s` by `dt` [s] under `actuation`, held constant over the step.
    pub fn step(
        &self,
        s: &mut PlantState,
        actuation: &Actuation,
        dt: f64,
    ) -> Result<StepInfo, DynamicsError> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(DynamicsError::InvalidStep {
                what: "dt must be finite and > 0",
            });
        }
        let mut info = StepInfo::default();
        let t0 = s.t;
        let x0 = s.x;

        // Commanded rotor speeds (or the ideal wrench).
        let (cmd, ideal) = match *actuation {
            Actuation::Wrench { u, moments } => {
                if !(u.is_finite() && moments.iter().all(|v| v.is_finite())) {
                    return Err(DynamicsError::NonFinite {
                        what: "actuation wrench",
                    });
                }
                (
                    speeds_from_squares(&self.mixer.omega_sq_unconstrained(u, &moments)),
                    Some((u, moments)),
                )
            }
            Actuation::RotorSpeeds(w) => {
                if !w.iter().all(|v| v.is_finite()) {
                    return Err(DynamicsError::NonFinite {
                        what: "rotor speed command",
                    });
                }
                let sq = Vector4::new(w[0] * w[0], w[1] * w[1], w[2] * w[2], w[3] * w[3]);
                let (clipped, sat) = self.mixer.clip(&sq);
                info.saturation = sat;
                (speeds_from_squares(&clipped), None)
            }
        };

        let tau = self.params.motor_time_constant_s;
        let lagged = ideal.is_none() && tau > 0.0;

        let (x1, omega1) = if lagged {
            let mut y0 = Augmented::zeros();
            y0.fixed_rows_mut::<12>(0).copy_from(&x0);
            for i in 0..4 {
                y0[12 + i] = s.rotor_speed_rad_s[i];
            }
            let on_ground = s.contact.on_ground;
            let f = |t: f64, y: &Augmented| -> Result<Augmented, DynamicsError> {
                let x: State = y.fixed_rows::<12>(0).into_owned();
                let om = [y[12], y[13], y[14], y[15]];
                let mut dy = Augmented::zeros();
                for i in 0..4 {
                    dy[12 + i] = (cmd[i] - om[i]) / tau;
                }
                if !on_ground {
                    let (u, m) = self.rotor_wrench(&om, x[state::Z]);
                    dy.fixed_rows_mut::<12>(0)
                        .copy_from(&self.body_deriv(t, &x, u, &m)?);
                }
                Ok(dy)
            };
            let y1 = rk4_step(f, t0, &y0, dt)?;
            let x1: State = y1.fixed_rows::<12>(0).into_owned();
            (x1, [y1[12], y1[13], y1[14], y1[15]])
        } else {
            let (u, m) = match ideal {
                Some((u, m)) => (u, m),
                None => self.rotor_wrench(&cmd, x0[state::Z]),
            };
            let x1 = if s.contact.on_ground {
                x0
            } else if ideal.is_some() || !self.params.ground_effect {
                rk4_step(|t, x| self.body_deriv(t, x, u, &m), t0, &x0, dt)?
            } else {
                // Ground effect varies with height inside the step.
                rk4_step(
                    |t, x| {
                        let (u, m) = self.rotor_wrench(&cmd, x[state::Z]);
                        self.body_deriv(t, x, u, &m)
                    },
                    t0,
                    &x0,
                    dt,
                )?
            };
            (x1, cmd)
        };

        s.t = t0 + dt;
        s.rotor_speed_rad_s = omega1;
        s.x = x1;

        let (u_end, m_end) = match ideal {
            Some(w) => w,
            None => self.rotor_wrench(&omega1, s.x[state::Z]),
        };
        info.thrust = u_end;
        info.moments = m_end;

        if let Some(zg) = self.environment.ground_z_m {
            if s.contact.on_ground {
                // Lift off when the vertical acceleration would point up (−z).
                let d = self.body_deriv(s.t, &s.x, u_end, &m_end)?;
                if d[state::VZ] < 0.0 {
                    s.contact.on_ground = false;
                } else {
                    rest_on_ground(&mut s.x, zg);
                }
            } else if s.x[state::Z] > zg {
                let td = locate_touchdown(t0, &x0, s.t, &s.x, zg);
                s.contact.on_ground = true;
                s.contact.last_touchdown = Some(td);
                s.contact.touchdowns += 1;
                info.touchdown = Some(td);
                rest_on_ground(&mut s.x, zg);
            }
        }

        info.specific_force_ned = if s.contact.on_ground {
            Vector3::new(0.0, 0.0, -self.params.g)
        } else {
            let d = self.body_deriv(s.t, &s.x, u_end, &m_end)?;
            Vector3::new(d[state::VX], d[state::VY], d[state::VZ] - self.params.g)
        };
        Ok(info)
    }
}

/// Puts the vehicle at rest on its legs at z_g: level, still, yaw kept.
fn rest_on_ground(x: &mut State, zg: f64) {
    let psi = x[state::PSI];
    let (n, e) = (x[state::X], x[state::Y]);
    *x = State::zeros();
    x[state::X] = n;
    x[state::Y] = e;
    x[state::Z] = zg;
    x[state::PSI] = psi;
}

/// Finds where z(t) crosses z_g within [t0, t1] on the cubic Hermite interpolant of (z, ż) and
/// returns the touchdown there. Exact when the acceleration is constant over the step.
fn locate_touchdown(t0: f64, x0: &State, t1: f64, x1: &State, zg: f64) -> Touchdown {
    let h = t1 - t0;
    let (z0, z1) = (x0[state::Z], x1[state::Z]);
    let (v0, v1) = (x0[state::VZ], x1[state::VZ]);
    // Hermite basis on s ∈ [0, 1].
    let z_at = |s: f64| {
        let s2 = s * s;
        let s3 = s2 * s;
        (2.0 * s3 - 3.0 * s2 + 1.0) * z0
            + (s3 - 2.0 * s2 + s) * h * v0
            + (-2.0 * s3 + 3.0 * s2) * z1
            + (s3 - s2) * h * v1
    };
    let dz_at = |s: f64| {
        let s2 = s * s;
        ((6.0 * s2 - 6.0 * s) * z0
            + (3.0 * s2 - 4.0 * s + 1.0) * h * v0
            + (-6.0 * s2 + 6.0 * s) * z1
            + (3.0 * s2 - 2.0 * s) * h * v1)
            / h
    };
    // Bisection for the first crossing (z0 ≤ zg < z1), then Newton polish.
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if z_at(mid) > zg {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    let mut sc = 0.5 * (lo + hi);
    for _ in 0..3 {
        let d = dz_at(sc) * h;
        if d.abs() > 1e-300 {
            sc = (sc - (z_at(sc) - zg) / d).clamp(0.0, 1.0);
        }
    }
    let vz = dz_at(sc);
    let vx = x0[state::VX] + sc * (x1[state::VX] - x0[state::VX]);
    let vy = x0[state::VY] + sc * (x1[state::VY] - x0[state::VY]);
    let px = x0[state::X] + sc * (x1[state::X] - x0[state::X]);
    let py = x0[state::Y] + sc * (x1[state::Y] - x0[state::Y]);
    Touchdown {
        t: t0 + sc * h,
        position_ned: [px, py, zg],
        velocity_ned: [vx, vy, vz],
        speed: (vx * vx + vy * vy + vz * vz).sqrt(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dropped_vehicle_touches_down_at_sqrt_2gh_and_rests() {
        let p = Params::default();
        let plant = Plant::new(
            p,
            Environment {
                ground_z_m: Some(0.0),
                ..Environment::default()
            },
        );
        let h = 2.0;
        let mut x = State::zeros();
        x[state::Z] = -h;
        x[state::X] = 0.5;
        let mut s = PlantState::new(&p, x);
        let free_fall = Actuation::Wrench {
            u: 0.0,
            moments: Vector3::zeros(),
        };
        let mut touchdowns = 0;
        for _ in 0..2000 {
            let info = plant.step(&mut s, &free_fall, 1e-3).unwrap();
            if info.touchdown.is_some() {
                touchdowns += 1;
            }
            assert!(
                s.x[state::Z] <= 0.0,
                "penetrated the ground: z = {}",
                s.x[state::Z]
            );
        }
        assert_eq!(touchdowns, 1);
        let td = s.contact.last_touchdown.unwrap();
        let expected = (2.0 * p.g * h).sqrt();
        assert!(
            (td.speed - expected).abs() < 1e-9,
            "{} vs {expected}",
            td.speed
        );
        assert!((td.t - (2.0 * h / p.g).sqrt()).abs() < 1e-9);
        assert!(s.contact.on_ground);
        assert_eq!(s.x[state::Z], 0.0);
        assert_eq!(s.x[state::X], 0.5);
        assert_eq!(state::velocity(&s.x), Vector3::zeros());
    }

    #[test]
    fn vehicle_lifts_off_with_enough_thrust() {
        let p = Params::default();
        let plant = Plant::new(
            p,
            Environment {
                ground_z_m: Some(0.0),
                ..Environment::default()
            },
        );
        let mut s = PlantState::on_ground(&p, 0.0, 0.0, 0.0);
        let weak = Actuation::Wrench {
            u: 0.9 * p.m * p.g,
            moments: Vector3::zeros(),
        };
        for _ in 0..100 {
            plant.step(&mut s, &weak, 1e-3).unwrap();
        }
        assert!(s.contact.on_ground && s.x[state::Z] == 0.0);
        let strong = Actuation::Wrench {
            u: 1.2 * p.m * p.g,
            moments: Vector3::zeros(),
        };
        for _ in 0..500 {
            plant.step(&mut s, &strong, 1e-3).unwrap();
        }
        assert!(!s.contact.on_ground);
        assert!(s.x[state::Z] < -0.1, "z = {}", s.x[state::Z]);
    }

    #[test]
    fn motor_lag_is_first_order() {
        let p = Params {
            motor_time_constant_s: 0.02,
            ..Params::default()
        };
        let plant = Plant::new(p, Environment::default());
        let mut s = PlantState::new(&p, State::zeros());
        s.rotor_speed_rad_s = [1000.0; 4];
        let cmd = Actuation::RotorSpeeds([3000.0; 4]);
        for _ in 0..20 {
            plant.step(&mut s, &cmd, 1e-3).unwrap();
        }
        // After one time constant: 1000 + 2000 (1 − e⁻¹).
        let expected = 1000.0 + 2000.0 * (1.0 - (-1.0f64).exp());
        // RK4 on the lag: local error (dt/τ)⁵/120 of the deviation, ≈ 1e-4 rad/s over 20 steps.
        assert!((s.rotor_speed_rad_s[0] - expected).abs() < 1e-3);
    }

    #[test]
    fn rotor_commands_are_clipped_and_reported() {
        let p = Params::default();
        let plant = Plant::new(p, Environment::default());
        let mut s = PlantState::new(&p, State::zeros());
        let info = plant
            .step(
                &mut s,
                &Actuation::RotorSpeeds([5000.0, 2000.0, 100.0, 2000.0]),
                1e-3,
            )
            .unwrap();
        assert_eq!(info.saturation.high, [true, false, false, false]);
        assert_eq!(info.saturation.low, [false, false, true, false]);
        assert_eq!(s.rotor_speed_rad_s[0], p.rotor_speed_max_rad_s);
        assert_eq!(s.rotor_speed_rad_s[2], p.rotor_speed_min_rad_s);
    }

    #[test]
    fn torque_pulse_spins_up_the_body() {
        let p = Params::default();
        let plant = Plant::new(
            p,
            Environment {
                disturbances: crate::environment::tests::pulse(),
                ..Environment::default()
            },
        );
        let mut s = PlantState::new(&p, State::zeros());
        s.t = 5.0;
        let hover = Actuation::Wrench {
            u: p.m * p.g,
            moments: Vector3::zeros(),
        };
        let dt = 1e-4;
        for _ in 0..10 {
            plant.step(&mut s, &hover, dt).unwrap();
        }
        // ω̇ = J⁻¹ M for small rates: p ≈ 2/Jα · 1 ms.
        assert!((s.x[state::P] - 2.0 / p.jx * 1e-3).abs() < 1e-3 * 2.0 / p.jx * 1e-2);
    }

    /// GIVEN an X-frame vehicle at rest, WHEN its left rotors (3 back-left, 4 front-left) spin
    /// faster than its right ones by δ in Ω², THEN the rotors give Mα = (l/√2) b · 4δ > 0 (roll
    /// right wing down, r × F) and no other moment, one derivative evaluation gives
    /// ṗ = Mα / Jx (eq. 13 at ω = 0), and one step of the plant gives p = Mα / Jx · dt.
    #[test]
    fn x_frame_roll_moment_gives_p_dot_m_over_jx() {
        let p = Params {
            frame: crate::Frame::X,
            ..Params::default()
        };
        let plant = Plant::new(p, Environment::default());
        let hover_sq = p.hover_rotor_speed().powi(2);
        let delta = 2.0e5;
        let (slow, fast) = ((hover_sq - delta).sqrt(), (hover_sq + delta).sqrt());
        let omega = [slow, slow, fast, fast];
        let m_alpha = 2.0 * 2.0f64.sqrt() * p.l * p.b * delta;
        assert!(m_alpha > 0.0);

        let (u, m) = plant.rotor_wrench(&omega, 0.0);
        assert!((u / p.hover_thrust() - 1.0).abs() < 1e-12);
        assert!((m.x / m_alpha - 1.0).abs() < 1e-9, "{m} vs {m_alpha}");
        assert!(m.y.abs() < 1e-12 && m.z.abs() < 1e-12, "{m}");

        let d = plant.body_deriv(0.0, &State::zeros(), u, &m).unwrap();
        let p_dot = m_alpha / p.jx;
        assert!(
            (d[state::P] / p_dot - 1.0).abs() < 1e-9,
            "{} vs {p_dot}",
            d[state::P]
        );
        assert!(d[state::Q].abs() < 1e-9 && d[state::R].abs() < 1e-9);

        let mut s = PlantState::new(&p, State::zeros());
        s.rotor_speed_rad_s = omega;
        let dt = 1e-4;
        plant
            .step(&mut s, &Actuation::RotorSpeeds(omega), dt)
            .unwrap();
        assert!(
            (s.x[state::P] / (p_dot * dt) - 1.0).abs() < 1e-9,
            "{}",
            s.x[state::P]
        );
    }

    #[test]
    fn drag_gives_terminal_velocity() {
        let c = 0.5;
        let p = Params {
            linear_drag_n_s_per_m: [c; 3],
            ..Params::default()
        };
        let plant = Plant::new(p, Environment::default());
        let mut s = PlantState::new(&p, State::zeros());
        let fall = Actuation::Wrench {
            u: 0.0,
            moments: Vector3::zeros(),
        };
        for _ in 0..20_000 {
            plant.step(&mut s, &fall, 1e-3).unwrap();
        }
        // m v̇ = m g − c v → v∞ = m g / c; after 20 s = 12.5 τ it is there to e⁻¹²·⁵.
        assert!((s.x[state::VZ] - p.m * p.g / c).abs() < 1e-3);
    }

    #[test]
    fn hover_specific_force_is_minus_g() {
        let p = Params::default();
        let plant = Plant::new(p, Environment::default());
        let mut s = PlantState::new(&p, State::zeros());
        let info = plant
            .step(
                &mut s,
                &Actuation::Wrench {
                    u: p.m * p.g,
                    moments: Vector3::zeros(),
                },
                1e-3,
            )
            .unwrap();
        assert!((info.specific_force_ned - Vector3::new(0.0, 0.0, -p.g)).norm() < 1e-12);
    }

    #[test]
    fn bad_steps_are_errors() {
        let p = Params::default();
        let plant = Plant::new(p, Environment::default());
        let mut s = PlantState::new(&p, State::zeros());
        let a = Actuation::RotorSpeeds([2000.0; 4]);
        assert!(plant.step(&mut s, &a, 0.0).is_err());
        assert!(plant.step(&mut s, &a, f64::NAN).is_err());
        assert!(
            plant
                .step(&mut s, &Actuation::RotorSpeeds([f64::NAN; 4]), 1e-3)
                .is_err()
        );
        assert_eq!(s.t, 0.0, "a refused step must not advance time");
    }
}
