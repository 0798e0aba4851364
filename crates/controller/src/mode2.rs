//! Mode 2 of the two-mode controller (paper §4, §6.2): linear state feedback
//! μ = [u₁, Mα, Mβ, Mγ]ᵀ = −K (ζ − ζ_d) on the hover linearization of eq. (24)–(26) (with the J⁻¹
//! the paper's eq. 26 omits), and the design of K by LQR or by pole placement per decoupled chain.
//!
//! The thrust is u = m g − m u₁ (§4): z points down, so u₁ > 0 accelerates the vehicle
//! downwards (ż̈ = u₁ in the linear model).
//!
//! # The four chains
//!
//! The linearization decouples into four single-input chains (states in the pinned order):
//!
//! | chain | states | input | dynamics |
//! | --- | --- | --- | --- |
//! | x–θ–q | x, vx, θ, q | Mβ | ẍ = −g θ, θ̈ = Mβ / Jβ |
//! | y–φ–p | y, vy, φ, p | Mα | ÿ = g φ, φ̈ = Mα / Jα |
//! | z | z, vz | u₁ | z̈ = u₁ |
//! | ψ–r | ψ, r | Mγ | ψ̈ = Mγ / Jγ |
//!
//! [`place_chains`] places each chain's poles with Ackermann's formula, so "smooth convergence"
//! (the paper's conclusion) can be asked for directly, e.g. all x/y poles real.

use nalgebra::{Complex, DMatrix, DVector, SMatrix, Vector2, Vector3, Vector4};
use quadd_dynamics::Params;
use quadd_dynamics::kinematics::wrap_angle;
use quadd_dynamics::linearize::{InputMatrix, StateMatrix, hover_linearization};
use quadd_dynamics::state::{self, State};

use crate::ControllerError;
use crate::altitude::AltitudeGuards;
use crate::lqr;

/// The mode-2 gain K (4 × 12): rows μ = [u₁, Mα, Mβ, Mγ], columns the pinned state order.
pub type Gain = SMatrix<f64, 4, 12>;

/// The mode-2 law μ = −K (ζ − ζ_d), u = m (g − u₁), with the thrust bounds of
/// [`AltitudeGuards`] and an optional clamp on the horizontal position error.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinearFeedback {
    k: Gain,
    mass: f64,
    g: f64,
    thrust_min_n: f64,
    thrust_max_n: f64,
    max_position_error_m: f64,
}

impl LinearFeedback {
    /// A law with gain `k` for the vehicle `params`, thrust bounds from `guards`, and each of
    /// x − x_d, y − y_d clamped to ±`max_position_error_m` \[m\] (use +∞ for the plain law). The
    /// clamp keeps a far setpoint from commanding a tilt outside the linear model's validity.
    pub fn new(
        k: Gain,
        params: &Params,
        guards: &AltitudeGuards,
        max_position_error_m: f64,
    ) -> Result<Self, ControllerError> {
        if !k.iter().all(|v| v.is_finite()) {
            return Err(ControllerError::Invalid {
                what: "mode-2 gain K",
                why: "must be finite",
            });
        }
        if max_position_error_m.is_nan() || max_position_error_m <= 0.0 {
            return Err(ControllerError::Invalid {
                what: "mode-2 max_position_error_m",
                why: "must be > 0 (may be infinite)",
            });
        }
        Ok(Self {
            k,
            mass: params.m,
            g: params.g,
            thrust_min_n: guards.thrust_min_n,
            thrust_max_n: guards.thrust_max_n,
            max_position_error_m,
        })
    }

    /// The gain K.
    pub fn gain(&self) -> &Gain {
        &self.k
    }

    /// The state error ζ − ζ_d for position setpoint `position_d` (NED, m) and yaw `psi_d` \[rad\]
    /// (ξ_d = [0, 0, ψ_d], velocities and rates 0), yaw wrapped, x/y clamped.
    ///
    /// **Heading frame.** The hover linearization of eq. (24)–(26) is taken at ψ = 0, where
    /// ẍ = −g θ and ÿ = g φ. At a heading ψ_d the same holds for the horizontal position and
    /// velocity errors expressed in the frame turned by ψ_d about z (x′ = cψ x + sψ y,
    /// y′ = −sψ x + cψ y: ẍ′ = −g θ, ÿ′ = g φ to first order, since φ and θ of the ZYX Euler
    /// angles tilt about the heading frame's axes). So those four errors are rotated into it
    /// before K is applied, and the clamp acts there. At ψ_d = 0 the rotation is exactly the
    /// identity (sin 0 = 0, cos 0 = 1), so the paper's examples are unchanged bit for bit.
    ///
    /// **Acceleration feed-forward.** `accel_ff` [m/s², NED x y] is a horizontal acceleration
    /// the law produces on top of its feedback (the disturbance observer's cancellation,
    /// [`crate::disturbance`]): in the heading frame ẍ′ = −g θ and ÿ′ = g φ, so the attitude
    /// reference becomes θ_d = −a′_x / g, φ_d = a′_y / g and the loop holds x_d while the
    /// vehicle tilts against the disturbance. With zero feed-forward θ − 0 = θ exactly, so the
    /// paper's law is unchanged bit for bit.
    #[inline]
    pub fn error(
        &self,
        x: &State,
        position_d: &Vector3<f64>,
        psi_d: f64,
        accel_ff: &Vector2<f64>,
    ) -> State {
        let mut e = *x;
        let lim = self.max_position_error_m;
        let (s, c) = psi_d.sin_cos();
        let (ex, ey) = (x[state::X] - position_d.x, x[state::Y] - position_d.y);
        let (vx, vy) = (x[state::VX], x[state::VY]);
        e[state::X] = (c * ex + s * ey).clamp(-lim, lim);
        e[state::Y] = (-s * ex + c * ey).clamp(-lim, lim);
        e[state::VX] = c * vx + s * vy;
        e[state::VY] = -s * vx + c * vy;
        e[state::Z] = x[state::Z] - position_d.z;
        e[state::PSI] = wrap_angle(x[state::PSI] - psi_d);
        let (ax, ay) = (
            c * accel_ff.x + s * accel_ff.y,
            -s * accel_ff.x + c * accel_ff.y,
        );
        e[state::THETA] = x[state::THETA] - (-ax / self.g);
        e[state::PHI] = x[state::PHI] - ay / self.g;
        e
    }

    /// μ = −K (ζ − ζ_d).
    #[inline]
    pub fn mu(
        &self,
        x: &State,
        position_d: &Vector3<f64>,
        psi_d: f64,
        accel_ff: &Vector2<f64>,
    ) -> Vector4<f64> {
        -(self.k * self.error(x, position_d, psi_d, accel_ff))
    }

    /// Thrust u \[N\] and body moments M_b [N·m]: u = m (g − u₁ − a_z) clamped to the thrust
    /// bounds, with `accel_ff` [m/s², NED] the acceleration feed-forward: its horizontal part
    /// enters the error ([`Self::error`]), its vertical part a_z the thrust (zero: the paper's
    /// law bit for bit).
    #[inline]
    pub fn update(
        &self,
        x: &State,
        position_d: &Vector3<f64>,
        psi_d: f64,
        accel_ff: &Vector3<f64>,
    ) -> Result<(f64, Vector3<f64>), ControllerError> {
        let mu = self.mu(x, position_d, psi_d, &Vector2::new(accel_ff.x, accel_ff.y));
        let u = self.mass * (self.g - mu[0] - accel_ff.z);
        if !(u.is_finite() && mu.iter().all(|v| v.is_finite())) {
            return Err(ControllerError::NonFinite {
                what: "mode-2 state or setpoint",
            });
        }
        Ok((
            u.clamp(self.thrust_min_n, self.thrust_max_n),
            Vector3::new(mu[1], mu[2], mu[3]),
        ))
    }
}

/// The continuous-time LQR gain on the hover linearization (eq. 24–26 with J⁻¹) for weights
/// `q` (12 × 12) and `r` (4 × 4). The paper profile uses Q = I₁₂, R = I₄ (docs/paper.md).
pub fn lqr_gain(
    params: &Params,
    q: &SMatrix<f64, 12, 12>,
    r: &SMatrix<f64, 4, 4>,
) -> Result<(Gain, lqr::LqrSolution), ControllerError> {
    let (a, b) = hover_linearization(params);
    let sol = lqr::care(
        &lqr::dyn_of(&a),
        &lqr::dyn_of(&b),
        &lqr::dyn_of(q),
        &lqr::dyn_of(r),
    )?;
    Ok((Gain::from_column_slice(sol.k.as_slice()), sol))
}

/// The discrete-time LQR gain for the hover linearization sampled with a zero-order hold at
/// `ts` \[s\] (Φ = e^{A Ts}, Γ = ∫ e^{As} ds B), weights `q`, `r` per sample.
pub fn dlqr_gain(
    params: &Params,
    ts: f64,
    q: &SMatrix<f64, 12, 12>,
    r: &SMatrix<f64, 4, 4>,
) -> Result<(Gain, lqr::LqrSolution), ControllerError> {
    let (a, b) = hover_linearization(params);
    let (phi, gamma) = crate::linalg::zoh(&lqr::dyn_of(&a), &lqr::dyn_of(&b), ts)?;
    let sol = lqr::dare(&phi, &gamma, &lqr::dyn_of(q), &lqr::dyn_of(r))?;
    Ok((Gain::from_column_slice(sol.k.as_slice()), sol))
}

/// Requested closed-loop poles per chain (continuous: s-plane, discrete: z-plane). Each set must
/// be closed under complex conjugation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChainPoles {
    /// Poles of the x–θ–q chain (x, vx, θ, q).
    pub x: [Complex<f64>; 4],
    /// Poles of the y–φ–p chain (y, vy, φ, p).
    pub y: [Complex<f64>; 4],
    /// Poles of the z chain (z, vz).
    pub z: [Complex<f64>; 2],
    /// Poles of the ψ–r chain (ψ, r).
    pub psi: [Complex<f64>; 2],
}

/// State indices and input column of each chain, in the order of [`ChainPoles`].
pub const CHAINS: [(&[usize], usize); 4] = [
    (&[state::X, state::VX, state::THETA, state::Q], 2),
    (&[state::Y, state::VY, state::PHI, state::P], 1),
    (&[state::Z, state::VZ], 0),
    (&[state::PSI, state::R], 3),
];

/// Places the poles of each chain of (a, b) — the hover linearization or its ZOH sampling —
/// with Ackermann's formula, and assembles the 4 × 12 gain. Errors if (a, b) does not decouple
/// into the chains of the [module docs](self), or a chain is uncontrollable, or a pole set is not
/// closed under conjugation.
pub fn place_chains(
    a: &StateMatrix,
    b: &InputMatrix,
    poles: &ChainPoles,
) -> Result<Gain, ControllerError> {
    let sets: [&[Complex<f64>]; 4] = [&poles.x, &poles.y, &poles.z, &poles.psi];
    let scale = a.abs().max().max(b.abs().max());
    let mut k = Gain::zeros();
    for ((idx, input), p) in CHAINS.iter().zip(sets) {
        // Decoupling check: chain rows see no state outside the chain, and only their input.
        for &i in *idx {
            for j in 0..12 {
                if !idx.contains(&j) && a[(i, j)].abs() > 1e-12 * scale {
                    return Err(ControllerError::PolePlacement {
                        why: "the model does not decouple into the x-θ-q, y-φ-p, z, ψ-r chains",
                    });
                }
            }
            for c in 0..4 {
                if c != *input && b[(i, c)].abs() > 1e-12 * scale {
                    return Err(ControllerError::PolePlacement {
                        why: "a chain is driven by more than its own input",
                    });
                }
            }
        }
        let n = idx.len();
        let ac = DMatrix::from_fn(n, n, |r, c| a[(idx[r], idx[c])]);
        let bc = DVector::from_fn(n, |r, _| b[(idx[r], *input)]);
        let kc = ackermann(&ac, &bc, p)?;
        for (c, &j) in idx.iter().enumerate() {
            k[(*input, j)] = kc[c];
        }
    }
    Ok(k)
}

/// Ackermann's formula for a single-input system: the row gain k with eig(A − b k) = `poles`:
/// k = e_nᵀ C⁻¹ p(A), C = [b, Ab, …, Aⁿ⁻¹b], p(s) = Π (s − pᵢ).
pub fn ackermann(
    a: &DMatrix<f64>,
    b: &DVector<f64>,
    poles: &[Complex<f64>],
) -> Result<DVector<f64>, ControllerError> {
    let n = a.nrows();
    if !a.is_square() || b.len() != n || poles.len() != n || n == 0 {
        return Err(ControllerError::PolePlacement {
            why: "A must be n×n, b of length n, and exactly n poles given",
        });
    }
    if !poles.iter().all(|p| p.re.is_finite() && p.im.is_finite()) {
        return Err(ControllerError::PolePlacement {
            why: "poles must be finite",
        });
    }
    // Characteristic polynomial coefficients, highest power first: c[0] = 1.
    let mut c = vec![Complex::new(1.0, 0.0)];
    for p in poles {
        let mut next = vec![Complex::new(0.0, 0.0); c.len() + 1];
        for (i, ci) in c.iter().enumerate() {
            next[i] += *ci;
            next[i + 1] -= *ci * *p;
        }
        c = next;
    }
    let mag = c.iter().map(|v| v.norm()).fold(1.0, f64::max);
    if c.iter().any(|v| v.im.abs() > 1e-9 * mag) {
        return Err(ControllerError::PolePlacement {
            why: "complex poles must come in conjugate pairs",
        });
    }
    // p(A) by Horner.
    let mut pa = DMatrix::<f64>::zeros(n, n);
    for ci in &c {
        pa = &pa * a + DMatrix::<f64>::identity(n, n) * ci.re;
    }
    let mut ctrb = DMatrix::<f64>::zeros(n, n);
    let mut col = b.clone();
    for j in 0..n {
        ctrb.set_column(j, &col);
        col = a * col;
    }
    let ctrb_inv = ctrb.try_inverse().ok_or(ControllerError::PolePlacement {
        why: "the chain is not controllable",
    })?;
    let k = ctrb_inv.row(n - 1) * pa;
    Ok(k.transpose())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg;

    fn sorted(mut v: Vec<Complex<f64>>) -> Vec<Complex<f64>> {
        v.sort_by(|a, b| a.re.total_cmp(&b.re).then(a.im.total_cmp(&b.im)));
        v
    }

    fn assert_poles(achieved: Vec<Complex<f64>>, requested: &[Complex<f64>], tol: f64) {
        let a = sorted(achieved);
        let r = sorted(requested.to_vec());
        assert_eq!(a.len(), r.len());
        for (x, y) in a.iter().zip(&r) {
            assert!(
                (x - y).norm() <= tol * y.norm().max(1.0),
                "achieved {a:?}, requested {r:?}"
            );
        }
    }

    fn c(re: f64, im: f64) -> Complex<f64> {
        Complex::new(re, im)
    }

    #[test]
    fn given_requested_chain_poles_when_placed_then_closed_loop_has_them() {
        let p = Params::default();
        let (a, b) = hover_linearization(&p);
        let poles = ChainPoles {
            x: [c(-1.0, 0.0), c(-2.0, 0.0), c(-6.0, 3.0), c(-6.0, -3.0)],
            y: [c(-1.1, 0.0), c(-2.1, 0.0), c(-7.0, 2.0), c(-7.0, -2.0)],
            z: [c(-2.5, 0.0), c(-3.5, 0.0)],
            psi: [c(-4.0, 1.0), c(-4.0, -1.0)],
        };
        let k = place_chains(&a, &b, &poles).unwrap();
        // Per chain, to 1e-6 relative.
        let sets: [&[Complex<f64>]; 4] = [&poles.x, &poles.y, &poles.z, &poles.psi];
        for ((idx, _), set) in CHAINS.iter().zip(sets) {
            let n = idx.len();
            let acl = a - b * k;
            let sub = DMatrix::from_fn(n, n, |r, cc| acl[(idx[r], idx[cc])]);
            assert_poles(linalg::eigenvalues(&sub).unwrap(), set, 1e-6);
        }
        // And the whole 12-state closed loop.
        let all: Vec<Complex<f64>> = sets.iter().flat_map(|s| s.iter().copied()).collect();
        assert_poles(
            linalg::eigenvalues(&lqr::dyn_of(&(a - b * k))).unwrap(),
            &all,
            1e-6,
        );
    }

    #[test]
    fn discrete_chain_placement_on_the_zoh_model() {
        let p = Params::default();
        let (a, b) = hover_linearization(&p);
        let (phi, gamma) = linalg::zoh(&lqr::dyn_of(&a), &lqr::dyn_of(&b), 0.005).unwrap();
        let phi = StateMatrix::from_column_slice(phi.as_slice());
        let gamma = InputMatrix::from_column_slice(gamma.as_slice());
        let z = |s: f64| c((s * 0.005).exp(), 0.0);
        let poles = ChainPoles {
            x: [z(-1.0), z(-2.0), z(-8.0), z(-9.0)],
            y: [z(-1.5), z(-2.5), z(-8.5), z(-9.5)],
            z: [z(-2.0), z(-3.0)],
            psi: [c(0.97, 0.01), c(0.97, -0.01)],
        };
        let k = place_chains(&phi, &gamma, &poles).unwrap();
        let all: Vec<Complex<f64>> = [&poles.x[..], &poles.y, &poles.z, &poles.psi].concat();
        assert_poles(
            linalg::eigenvalues(&lqr::dyn_of(&(phi - gamma * k))).unwrap(),
            &all,
            1e-6,
        );
    }

    #[test]
    fn bad_pole_sets_are_errors() {
        let p = Params::default();
        let (a, b) = hover_linearization(&p);
        let mut poles = ChainPoles {
            x: [c(-1.0, 0.0); 4],
            y: [c(-1.0, 0.0); 4],
            z: [c(-1.0, 1.0), c(-1.0, 0.5)],
            psi: [c(-1.0, 0.0); 2],
        };
        assert!(place_chains(&a, &b, &poles).is_err());
        poles.z = [c(-1.0, 0.0), c(f64::NAN, 0.0)];
        assert!(place_chains(&a, &b, &poles).is_err());
        // A coupled model is refused.
        poles.z = [c(-1.0, 0.0); 2];
        let mut a2 = a;
        a2[(state::VX, state::PHI)] = 1.0;
        assert!(place_chains(&a2, &b, &poles).is_err());
    }

    #[test]
    fn mode2_sign_convention_u1_positive_accelerates_down() {
        // Below the setpoint (z > z_d) the law must ask for more thrust: u1 < 0, u > mg.
        let p = Params::default();
        let (k, _) = lqr_gain(&p, &SMatrix::identity(), &SMatrix::identity()).unwrap();
        let law = LinearFeedback::new(k, &p, &AltitudeGuards::paper(&p), f64::INFINITY).unwrap();
        let mut x = State::zeros();
        x[state::Z] = 1.0;
        let mu = law.mu(&x, &Vector3::zeros(), 0.0, &Vector2::zeros());
        assert!(mu[0] < 0.0);
        let (u, m) = law
            .update(&x, &Vector3::zeros(), 0.0, &Vector3::zeros())
            .unwrap();
        assert!(u > p.m * p.g);
        assert!(m.norm() < 1e-9);
        // Clamp: a 100 m error acts as a 2 m one.
        let law2 = LinearFeedback::new(k, &p, &AltitudeGuards::paper(&p), 2.0).unwrap();
        let mut far = State::zeros();
        far[state::X] = 100.0;
        let mut near = State::zeros();
        near[state::X] = 2.0;
        assert_eq!(
            law2.mu(&far, &Vector3::zeros(), 0.0, &Vector2::zeros()),
            law2.mu(&near, &Vector3::zeros(), 0.0, &Vector2::zeros())
        );
    }

    /// A constant horizontal push F on the nonlinear model (eq. 13 plus F): the proportional law
    /// settles off the setpoint; fed the push's acceleration as `accel_ff = −F/m` (what the
    /// disturbance observer estimates), it tilts against it and holds the setpoint to within
    /// the small-angle error.
    #[test]
    fn acceleration_feed_forward_cancels_a_constant_push_at_any_heading() {
        let p = Params::default();
        let (k, _) = lqr_gain(&p, &SMatrix::identity(), &SMatrix::identity()).unwrap();
        let law = LinearFeedback::new(k, &p, &AltitudeGuards::paper(&p), f64::INFINITY).unwrap();
        let force = Vector3::new(0.6, -0.3, 0.0);
        let sp = Vector3::new(0.0, 0.0, -1.5);
        for psi_d in [0.0, 0.9, -2.5] {
            let settle = |ff: Vector2<f64>| {
                let mut x = State::zeros();
                x[state::Z] = -1.5;
                x[state::PSI] = psi_d;
                for k in 0..20_000 {
                    let (u, m) = law
                        .update(&x, &sp, psi_d, &Vector3::new(ff.x, ff.y, 0.0))
                        .unwrap();
                    x = quadd_dynamics::integrate::rk4_step(
                        |_, s| quadd_dynamics::model::deriv_with_force(&p, s, u, &m, &force),
                        f64::from(k) * 1e-3,
                        &x,
                        1e-3,
                    )
                    .unwrap();
                }
                (x[state::X] - sp.x).hypot(x[state::Y] - sp.y)
            };
            let without = settle(Vector2::zeros());
            let with = settle(-Vector2::new(force.x, force.y) / p.m);
            assert!(
                without > 0.05,
                "ψ_d {psi_d}: the push moves the plain law {without} m"
            );
            // What is left is the small-angle model's: θ_d = −a/g, where sin θ would be exact.
            assert!(
                with < 0.05 * without,
                "ψ_d {psi_d}: with feed-forward {with} m off, without {without} m"
            );
        }
    }

    /// Closed loop of the nonlinear model (eq. 13) under the mode-2 law, RK4 at 1 ms for `t_s`.
    fn fly(law: &LinearFeedback, p: &Params, x0: State, sp: &Vector3<f64>, psi_d: f64) -> State {
        let mut x = x0;
        for k in 0..4000 {
            let (u, m) = law.update(&x, sp, psi_d, &Vector3::zeros()).unwrap();
            x = quadd_dynamics::integrate::rk4_step(
                |_, s| quadd_dynamics::model::deriv(p, s, u, &m),
                f64::from(k) * 1e-3,
                &x,
                1e-3,
            )
            .unwrap();
        }
        x
    }

    #[test]
    fn given_a_heading_setpoint_when_regulating_then_the_flight_is_the_yaw_rotated_one() {
        // GIVEN the Table-1 vehicle under the paper's LQR, 1 m north and 0.5 m east of the
        // setpoint, facing ψ_d = 0; and the same situation turned by α about the vertical
        // (position, velocity and heading rotated, setpoint heading α).
        let p = Params::default();
        let (k, _) = lqr_gain(&p, &SMatrix::identity(), &SMatrix::identity()).unwrap();
        let law = LinearFeedback::new(k, &p, &AltitudeGuards::paper(&p), f64::INFINITY).unwrap();
        let sp = Vector3::new(0.0, 0.0, -2.0);
        let mut x0 = State::zeros();
        x0[state::X] = 1.0;
        x0[state::Y] = 0.5;
        x0[state::Z] = -2.0;
        x0[state::VX] = 0.2;
        let rot = |x: &State, a: f64| {
            let (s, c) = a.sin_cos();
            let mut y = *x;
            y[state::X] = c * x[state::X] - s * x[state::Y];
            y[state::Y] = s * x[state::X] + c * x[state::Y];
            y[state::VX] = c * x[state::VX] - s * x[state::VY];
            y[state::VY] = s * x[state::VX] + c * x[state::VY];
            y[state::PSI] = x[state::PSI] + a;
            y
        };
        let reference = fly(&law, &p, x0, &sp, 0.0);
        // The law converges at ψ_d = 0 (1 m off in 4 s with Q = I, R = I: not fully).
        assert!(reference[state::X].hypot(reference[state::Y]) < 0.5);
        for alpha in [0.7, std::f64::consts::FRAC_PI_2, 2.5, -2.0] {
            // WHEN the turned situation is flown with ψ_d = α
            let turned = fly(&law, &p, rot(&x0, alpha), &sp, alpha);
            // THEN it is the reference flight turned by α (the model is yaw-invariant), to
            // rounding; without the heading frame it diverges or ends far from this.
            let expect = rot(&reference, alpha);
            for i in 0..12 {
                let d = if i == state::PSI {
                    quadd_dynamics::kinematics::wrap_angle(turned[i] - expect[i])
                } else {
                    turned[i] - expect[i]
                };
                assert!(
                    d.abs() < 1e-9,
                    "α {alpha}: state {i}: {} vs {}",
                    turned[i],
                    expect[i]
                );
            }
        }
    }

    fn mirrored_gain_error(k: &Gain) -> f64 {
        // x → y, θ → −φ, q → −p, Mβ → −Mα maps the x chain onto the y chain (equal for Jα = Jβ):
        // K[Mα, (y, vy, φ, p)] = [−1, −1, +1, +1] ∘ K[Mβ, (x, vx, θ, q)].
        let sign = [-1.0, -1.0, 1.0, 1.0];
        let (xs, ys) = (CHAINS[0].0, CHAINS[1].0);
        (0..4)
            .map(|i| (k[(1, ys[i])] - sign[i] * k[(2, xs[i])]).abs() / k[(2, xs[i])].abs())
            .fold(0.0, f64::max)
    }

    #[test]
    fn default_12_state_lqr_is_verified_and_symmetric_across_x_y() {
        let p = Params::default();
        let (k, sol) = lqr_gain(&p, &SMatrix::identity(), &SMatrix::identity()).unwrap();
        // Residual and stability.
        assert!(sol.residual <= 1e-9, "residual {}", sol.residual);
        let (a, b) = hover_linearization(&p);
        let r_inv = DMatrix::identity(4, 4);
        let res = lqr::care_residual(
            &lqr::dyn_of(&a),
            &lqr::dyn_of(&b),
            &DMatrix::identity(12, 12),
            &r_inv,
            &sol.p,
        );
        assert!(res <= 1e-9 * sol.p.norm(), "{res}");
        assert!(linalg::spectral_abscissa(&lqr::dyn_of(&(a - b * k))).unwrap() < 0.0);
        // No cross-chain gains: e.g. Mα ignores x, Mβ ignores y, u1 ignores attitude.
        for (row, (idx, input)) in [
            (2usize, CHAINS[0]),
            (1, CHAINS[1]),
            (0, CHAINS[2]),
            (3, CHAINS[3]),
        ] {
            assert_eq!(row, input);
            for j in 0..12 {
                if !idx.contains(&j) {
                    assert!(k[(row, j)].abs() < 1e-8, "K[{row},{j}] = {}", k[(row, j)]);
                }
            }
        }
        // Mirror symmetry: exact when Jα = Jβ, within the inertia ratio (2.5 %) for Table 1.
        let eq = Params { jx: p.jy, ..p };
        let (k_eq, _) = lqr_gain(&eq, &SMatrix::identity(), &SMatrix::identity()).unwrap();
        assert!(
            mirrored_gain_error(&k_eq) < 1e-8,
            "{}",
            mirrored_gain_error(&k_eq)
        );
        let err = mirrored_gain_error(&k);
        assert!(err < 0.03, "{err}");
        // The position gains equal √(q/r) = 1 for an integrator chain weighted by I (exact LQR
        // property of chains of integrators with unit weights on the output).
        assert!(
            (k[(0, state::Z)] - 1.0).abs() < 1e-9,
            "{}",
            k[(0, state::Z)]
        );
        assert!(
            (k[(2, state::X)] + 1.0).abs() < 1e-9,
            "{}",
            k[(2, state::X)]
        );
        assert!(
            (k[(1, state::Y)] - 1.0).abs() < 1e-9,
            "{}",
            k[(1, state::Y)]
        );
        assert!(
            (k[(3, state::PSI)] - 1.0).abs() < 1e-9,
            "{}",
            k[(3, state::PSI)]
        );
    }
}
