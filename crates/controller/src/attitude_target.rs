//! The outer loop of the `attitude` command profile: position and altitude in, an attitude
//! target (SET_ATTITUDE_TARGET: attitude + thrust) out, for an autopilot whose own inner loop
//! tracks the attitude.
//!
//! PX4 (≥ 1.14) and ArduPilot accept no body moments from a companion computer; they take an
//! attitude and a thrust and close the attitude loop themselves. What quadd keeps is the
//! mission, the estimator and the outer loop. The inner loop is not instantaneous: both
//! autopilots' cascades settle like a first-order lag of a few tenths of a second
//! (`quadd_dynamics::inner_loop::AttitudeLoop::time_constant_s`), comparable with the outer
//! loop's own time scale, so the outer loop here is **designed for that lag**
//! (`link.inner_loop_time_constant_s`, τ).
//!
//! # The design model (per horizontal axis of the heading frame)
//!
//! Linearized about hover (eq. 24–26: in the frame turned by ψ_d, ẍ′ = −g θ and ÿ′ = g φ), the
//! autopilot's attitude loop makes the tilt — and with it the horizontal thrust acceleration
//! a = g·tilt — follow the commanded one through the lag:
//!
//! ```text
//! ė = v,   v̇ = a,   ȧ = (a_cmd − a) / τ          x = [e, v, a]ᵀ  [m, m/s, m/s²]
//! ```
//!
//! sampled with a zero-order hold at the loop period Ts. The gain is a discrete LQR
//! ([`crate::lqr::dare`]) with Bryson weights Q = diag(1/e_max², 1/v_max², 1/a_max²),
//! R = 1/a_cmd,max² — the bounds mode 2 uses for position, velocity and tilt (g·θ_max)
//! ([`AttitudeTargetDesign`]). The design is verified: the sampled closed loop on the design
//! model, and (with [`AttitudeTargetDesign::computation_delay`]) the same loop with a
//! one-sample delay, must be Schur; otherwise the design is refused with an error naming
//! `link.inner_loop_time_constant_s`.
//!
//! Why the lag state: a law designed for an instantaneous attitude (τ ≈ 0, or the naive PD on
//! position and velocity) feeds the lag with a command it assumes is already achieved; on a
//! τ = 0.25 s autopilot that phase lag turns a well-damped design into an oscillatory one
//! (the tests below measure it). The third gain, on the achieved acceleration, is the lead
//! that compensates the lag.
//!
//! # The law (one step)
//!
//! * The achieved acceleration is read from the estimated attitude: the thrust axis of eq. (6)
//!   carrying g_eff vertically gives a_h = −g_eff [R₁₃, R₂₃] / R₃₃ (NED), turned into the
//!   heading frame of ψ_d. g_eff = g − a_z,ff (the setpoint's vertical feed-forward, down).
//! * Mode 2 ([`Mode::LinearPosition`]): a_cmd = a_ff − K [e, v, a − a_ff] per axis, e the
//!   position error (clamped to ±`max_position_error_m`), a_ff the setpoint's horizontal
//!   acceleration feed-forward ([`Setpoint::acceleration_ned_m_s2`], which carries the
//!   disturbance observer's cancellation — the equilibrium tilt is a = a_ff).
//!   Mode 1 ([`Mode::AttitudeAltitude`]): no position feedback, as in the paper's mode 1:
//!   a_cmd = a_ff (level unless the feed-forward asks for a tilt, [`crate::Controller::law`]).
//!   A mode change blends the command linearly over `blend_s` from the old law's to the new.
//! * Acceleration → attitude (exact for level flight: the thrust along the body axis of
//!   ξ_d = [φ_d, θ_d, ψ_d] holding g_eff vertically produces a_cmd horizontally):
//!   θ_d = −atan(a_fwd / g_eff), φ_d = atan(a_right cos θ_d / g_eff), each limited to
//!   ±`max_tilt_rad` (after |a_cmd| is limited to g_eff tan(max_tilt)); ψ_d = the setpoint's.
//! * Thrust: Lemma 2 (eq. 19) with its vertical feed-forward on the estimate,
//!   u = m (g − a_z + α e_z + β ż) / (cos θ cos φ) ([`AltitudeLaw::update_with_feedforward`]).
//! * Climb rate (ArduPilot GUIDED_NOGPS reads SET_ATTITUDE_TARGET's thrust field as one):
//!   v_up = ḣ_d + k_h (h_d − h), limited to ±`max_climb_rate_m_s`, with ḣ_d the altitude
//!   setpoint's rate between steps (a jump of the setpoint is no rate: it counts as 0).
//!
//! Nothing here does I/O or reads a clock; time is an argument. The step does not allocate;
//! the design (a Riccati solve) does and runs once.

use nalgebra::{Complex, DMatrix, UnitQuaternion, Vector2, Vector3};
use quadd_dynamics::Params;
use quadd_dynamics::kinematics::rotation_matrix;
use quadd_dynamics::state::{self, State};

use crate::ControllerError;
use crate::altitude::AltitudeLaw;
use crate::controller::Setpoint;
use crate::linalg;
use crate::lqr;
use crate::supervisor::Mode;

/// The configuration key of the inner loop's time constant, named by the design's errors.
pub const INNER_LOOP_KEY: &str = "link.inner_loop_time_constant_s";

/// Largest inner-loop time constant the design accepts [s]: beyond it the outer loop would
/// have to be slower than a precision landing allows (the autopilot's attitude gains are
/// mistuned, or the figure is in the wrong unit).
pub const MAX_INNER_LOOP_TIME_CONSTANT_S: f64 = 1.0;

/// g_eff is at least this fraction of g (a feed-forward asking to fall faster than that
/// leaves the tilt mapping meaningless).
const MIN_G_FRACTION: f64 = 0.3;

/// Design inputs of the attitude-target law (see the [module docs](self)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeTargetDesign {
    /// τ: time constant of the autopilot's roll/pitch loop, modelled as a first-order lag
    /// [s] (`link.inner_loop_time_constant_s`), in (0, [`MAX_INNER_LOOP_TIME_CONSTANT_S`]].
    pub inner_loop_time_constant_s: f64,
    /// Ts: the loop's sample period [s] (the design's zero-order hold).
    pub sample_period_s: f64,
    /// Bryson bound on the horizontal position error [m].
    pub position_bound_m: f64,
    /// Bryson bound on the horizontal velocity [m/s].
    pub velocity_bound_m_s: f64,
    /// Bryson bound on the achieved tilt acceleration g·tilt [m/s²].
    pub acceleration_bound_m_s2: f64,
    /// Bryson bound on the commanded tilt acceleration [m/s²] (R = 1/bound²).
    pub command_bound_m_s2: f64,
    /// Largest commanded roll or pitch [rad], in (0, 1.2].
    pub max_tilt_rad: f64,
    /// Clamp on each horizontal position error in the heading frame [m] (> 0, may be ∞).
    pub max_position_error_m: f64,
    /// k_h: climb-rate setpoint per metre of altitude error [1/s] (≥ 0).
    pub climb_rate_gain_per_s: f64,
    /// Largest climb-rate setpoint magnitude [m/s] (> 0).
    pub max_climb_rate_m_s: f64,
    /// Length of the linear blend of the acceleration command after a mode change [s] (≥ 0).
    pub blend_s: f64,
    /// Also verify the loop with a one-sample computation delay.
    pub computation_delay: bool,
}

impl Default for AttitudeTargetDesign {
    /// τ = 0.2 s (PX4's default attitude gains give 0.194 s), 200 Hz, the flight stack's
    /// mode-2 bounds (0.3 m, 0.5 m/s, g·0.15 rad for the tilt and its command), a 0.35 rad
    /// tilt limit, k_h = 1 /s (ArduPilot's PSC_POSZ_P), 1.5 m/s, a 0.2 s blend, the delay
    /// verified.
    fn default() -> Self {
        let g_tilt = 9.81 * 0.15;
        Self {
            inner_loop_time_constant_s: 0.2,
            sample_period_s: 0.005,
            position_bound_m: 0.3,
            velocity_bound_m_s: 0.5,
            acceleration_bound_m_s2: g_tilt,
            command_bound_m_s2: g_tilt,
            max_tilt_rad: 0.35,
            max_position_error_m: 2.0,
            climb_rate_gain_per_s: 1.0,
            max_climb_rate_m_s: 1.5,
            blend_s: 0.2,
            computation_delay: true,
        }
    }
}

/// What the design found: the gain and the sampled closed loop's spectrum.
#[derive(Debug, Clone, PartialEq)]
pub struct AttitudeTargetAnalysis {
    /// K = [k_e [1/s²], k_v [1/s], k_a [-]]: a_cmd = a_ff − K [e, v, a − a_ff].
    pub gain: [f64; 3],
    /// Eigenvalues of the sampled closed loop on the design model (z-plane).
    pub eigenvalues: Vec<Complex<f64>>,
    /// Their largest magnitude (< 1).
    pub spectral_radius: f64,
    /// max |λ| with a one-sample computation delay (< 1 when verified; NaN when not asked).
    pub delayed_spectral_radius: f64,
}

/// The attitude target of one step: what SET_ATTITUDE_TARGET carries.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeTarget {
    /// ξ_d = [φ_d, θ_d, ψ_d] [rad]: ZYX Euler angles of eq. (6), NED → body FRD.
    pub euler_rad: Vector3<f64>,
    /// Collective thrust u [N] along −z_b (0: motors idle, as on the ground).
    pub thrust_n: f64,
    /// Climb-rate setpoint [m/s], positive up (ArduPilot GUIDED_NOGPS's reading of the thrust
    /// field); 0 on the ground.
    pub climb_rate_m_s: f64,
}

impl AttitudeTarget {
    /// A level target at heading `yaw_rad` with zero thrust (motors idle).
    pub fn idle(yaw_rad: f64) -> Self {
        Self {
            euler_rad: Vector3::new(0.0, 0.0, yaw_rad),
            thrust_n: 0.0,
            climb_rate_m_s: 0.0,
        }
    }

    /// The attitude as a Hamilton unit quaternion rotating body FRD vectors into NED (the
    /// rotation R(ξ_d) of eq. 6; MAVLink's `q` = [w, x, y, z] of it).
    pub fn quaternion(&self) -> UnitQuaternion<f64> {
        let e = &self.euler_rad;
        UnitQuaternion::from_euler_angles(e.x, e.y, e.z)
    }
}

/// The discrete per-axis design model [e, v, a] under a zero-order hold at `ts` [s] with the
/// lag `tau_s` [s] (> 0): (Φ 3×3, Γ 3×1).
pub fn axis_model(tau_s: f64, ts: f64) -> Result<(DMatrix<f64>, DMatrix<f64>), ControllerError> {
    if !(tau_s.is_finite() && tau_s > 0.0) {
        return Err(ControllerError::Invalid {
            what: "link.inner_loop_time_constant_s",
            why: "must be finite and > 0 s",
        });
    }
    #[rustfmt::skip]
    let a = DMatrix::from_row_slice(3, 3, &[
        0.0, 1.0, 0.0,
        0.0, 0.0, 1.0,
        0.0, 0.0, -1.0 / tau_s,
    ]);
    let b = DMatrix::from_row_slice(3, 1, &[0.0, 0.0, 1.0 / tau_s]);
    linalg::zoh(&a, &b, ts)
}

/// The sampled closed loop of gain `k` = [k_e, k_v, k_a] on the per-axis plant with lag
/// `plant_tau_s` [s] (> 0) at period `ts` [s]: the transition matrix of [e, v, a] (and, with
/// `delay`, the held command: a_cmd,k computed from x_{k−1}). Stable iff its spectral radius is
/// below 1. This is how a gain designed for one τ is judged on another.
pub fn axis_closed_loop(
    k: &[f64; 3],
    plant_tau_s: f64,
    ts: f64,
    delay: bool,
) -> Result<DMatrix<f64>, ControllerError> {
    let (phi, gamma) = axis_model(plant_tau_s, ts)?;
    let kk = DMatrix::from_row_slice(1, 3, k);
    if delay {
        let mut m = DMatrix::<f64>::zeros(4, 4);
        m.view_mut((0, 0), (3, 3)).copy_from(&phi);
        m.view_mut((0, 3), (3, 1)).copy_from(&gamma);
        m.view_mut((3, 0), (1, 3)).copy_from(&(-kk));
        Ok(m)
    } else {
        Ok(&phi - &gamma * kk)
    }
}

/// The DLQR gain of the per-axis design model for `design` (τ, Ts, Bryson bounds), verified
/// (see the [module docs](self)).
pub fn design_gain(
    design: &AttitudeTargetDesign,
) -> Result<AttitudeTargetAnalysis, ControllerError> {
    let tau = design.inner_loop_time_constant_s;
    if !(tau.is_finite() && tau > 0.0 && tau <= MAX_INNER_LOOP_TIME_CONSTANT_S) {
        return Err(ControllerError::Invalid {
            what: "link.inner_loop_time_constant_s",
            why: "must be finite, > 0 s and at most 1 s (the autopilot's roll/pitch \
                  step-response time constant)",
        });
    }
    let ts = design.sample_period_s;
    if !(ts.is_finite() && ts > 0.0) {
        return Err(ControllerError::Invalid {
            what: "attitude-target sample period",
            why: "must be finite and > 0 s",
        });
    }
    let bounds = [
        design.position_bound_m,
        design.velocity_bound_m_s,
        design.acceleration_bound_m_s2,
        design.command_bound_m_s2,
    ];
    if !bounds.iter().all(|v| v.is_finite() && *v > 0.0) {
        return Err(ControllerError::Invalid {
            what: "attitude-target Bryson bounds",
            why: "must be finite and > 0",
        });
    }
    let (phi, gamma) = axis_model(tau, ts)?;
    let q = DMatrix::from_diagonal(&nalgebra::DVector::from_iterator(
        3,
        bounds[..3].iter().map(|v| 1.0 / (v * v)),
    ));
    let r = DMatrix::from_element(1, 1, 1.0 / (bounds[3] * bounds[3]));
    let sol = lqr::dare(&phi, &gamma, &q, &r)?;
    let gain = [sol.k[(0, 0)], sol.k[(0, 1)], sol.k[(0, 2)]];
    let eigenvalues = linalg::eigenvalues(&axis_closed_loop(&gain, tau, ts, false)?)?;
    let radius = |ev: &[Complex<f64>]| ev.iter().map(|l| l.norm()).fold(0.0, f64::max);
    let spectral_radius = radius(&eigenvalues);
    if spectral_radius.is_nan() || spectral_radius >= 1.0 {
        return Err(ControllerError::Unstable {
            what: "attitude-target loop for link.inner_loop_time_constant_s",
            value: spectral_radius,
        });
    }
    let delayed_spectral_radius = if design.computation_delay {
        let r = radius(&linalg::eigenvalues(&axis_closed_loop(
            &gain, tau, ts, true,
        )?)?);
        if r.is_nan() || r >= 1.0 {
            return Err(ControllerError::Unstable {
                what: "attitude-target loop with a one-sample delay for \
                       link.inner_loop_time_constant_s",
                value: r,
            });
        }
        r
    } else {
        f64::NAN
    };
    Ok(AttitudeTargetAnalysis {
        gain,
        eigenvalues,
        spectral_radius,
        delayed_spectral_radius,
    })
}

/// The attitude-target law (see the [module docs](self)). Its state between steps is the
/// previous altitude setpoint (for ḣ_d) and the mode-change blend.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeTargetLaw {
    k: [f64; 3],
    altitude: AltitudeLaw,
    g: f64,
    max_tilt_rad: f64,
    max_position_error_m: f64,
    climb_rate_gain_per_s: f64,
    max_climb_rate_m_s: f64,
    blend_s: f64,
    /// (time [s], z_d [m]) of the previous step.
    last_z_d: Option<(f64, f64)>,
    /// Mode of the previous step.
    last_mode: Option<Mode>,
    /// (start [s], heading-frame acceleration offset old − new [m/s²]) of the blend.
    blend: Option<(f64, Vector2<f64>)>,
}

impl AttitudeTargetLaw {
    /// Designs the law for `design` (verified: [`design_gain`]) with the thrust law `altitude`
    /// (Lemma 2, eq. 19, of the flight profile) for the vehicle `params` (g).
    pub fn new(
        design: &AttitudeTargetDesign,
        altitude: AltitudeLaw,
        params: &Params,
    ) -> Result<(Self, AttitudeTargetAnalysis), ControllerError> {
        let analysis = design_gain(design)?;
        if !(design.max_tilt_rad > 0.0 && design.max_tilt_rad <= 1.2) {
            return Err(ControllerError::Invalid {
                what: "attitude-target max_tilt_rad",
                why: "must be in (0, 1.2] rad",
            });
        }
        if design.max_position_error_m.is_nan() || design.max_position_error_m <= 0.0 {
            return Err(ControllerError::Invalid {
                what: "attitude-target max_position_error_m",
                why: "must be > 0 (may be infinite)",
            });
        }
        if !(design.climb_rate_gain_per_s.is_finite() && design.climb_rate_gain_per_s >= 0.0) {
            return Err(ControllerError::Invalid {
                what: "attitude-target climb_rate_gain_per_s",
                why: "must be finite and >= 0",
            });
        }
        if !(design.max_climb_rate_m_s.is_finite() && design.max_climb_rate_m_s > 0.0) {
            return Err(ControllerError::Invalid {
                what: "attitude-target max_climb_rate_m_s",
                why: "must be finite and > 0",
            });
        }
        if !(design.blend_s.is_finite() && design.blend_s >= 0.0) {
            return Err(ControllerError::Invalid {
                what: "attitude-target blend_s",
                why: "must be finite and >= 0",
            });
        }
        Ok((
            Self {
                k: analysis.gain,
                altitude,
                g: params.g,
                max_tilt_rad: design.max_tilt_rad,
                max_position_error_m: design.max_position_error_m,
                climb_rate_gain_per_s: design.climb_rate_gain_per_s,
                max_climb_rate_m_s: design.max_climb_rate_m_s,
                blend_s: design.blend_s,
                last_z_d: None,
                last_mode: None,
                blend: None,
            },
            analysis,
        ))
    }

    /// K = [k_e, k_v, k_a].
    pub fn gain(&self) -> [f64; 3] {
        self.k
    }

    /// Forgets the step-to-step state (the vehicle is on the ground: the next flight starts
    /// without a setpoint rate or a blend).
    pub fn reset(&mut self) {
        self.last_z_d = None;
        self.last_mode = None;
        self.blend = None;
    }

    /// The achieved horizontal thrust acceleration [m/s², NED north, east] of attitude
    /// (φ, θ, ψ) holding `g_eff` vertically: −g_eff [R₁₃, R₂₃] / R₃₃ (eq. 6).
    #[inline]
    pub fn tilt_acceleration(phi: f64, theta: f64, psi: f64, g_eff: f64) -> Vector2<f64> {
        let r = rotation_matrix(phi, theta, psi);
        // R₃₃ = cos θ cos φ; the mapping is meaningless beyond 80°.
        let r33 = r[(2, 2)].max(80f64.to_radians().cos());
        Vector2::new(-g_eff * r[(0, 2)] / r33, -g_eff * r[(1, 2)] / r33)
    }

    /// The heading-frame acceleration command [forward, right] [m/s²] of `mode`'s law.
    #[inline]
    fn command(
        &self,
        mode: Mode,
        x: &State,
        setpoint: &Setpoint,
        ff: &Vector2<f64>,
        g_eff: f64,
    ) -> Vector2<f64> {
        match mode {
            Mode::AttitudeAltitude => *ff,
            Mode::LinearPosition => {
                let (s, c) = setpoint.yaw_rad.sin_cos();
                let turn = |n: f64, e: f64| Vector2::new(c * n + s * e, -s * n + c * e);
                let lim = self.max_position_error_m;
                let e = turn(
                    x[state::X] - setpoint.position_ned_m.x,
                    x[state::Y] - setpoint.position_ned_m.y,
                )
                .map(|v| v.clamp(-lim, lim));
                let v = turn(x[state::VX], x[state::VY]);
                let a_ned =
                    Self::tilt_acceleration(x[state::PHI], x[state::THETA], x[state::PSI], g_eff);
                let a = turn(a_ned.x, a_ned.y);
                let [ke, kv, ka] = self.k;
                ff - e * ke - v * kv - (a - ff) * ka
            }
        }
    }

    /// One step at time `t` [s] on the state estimate `x` (pinned order) for `setpoint`, with
    /// the supervisor's `mode` in force: the attitude target (see the [module docs](self)).
    pub fn update(
        &mut self,
        t: f64,
        mode: Mode,
        x: &State,
        setpoint: &Setpoint,
    ) -> Result<AttitudeTarget, ControllerError> {
        let a_ff = setpoint.acceleration_ned_m_s2;
        if !(setpoint.position_ned_m.sum() + setpoint.yaw_rad + a_ff.sum() + t).is_finite() {
            return Err(ControllerError::NonFinite {
                what: "attitude-target setpoint or time",
            });
        }
        if !x.iter().all(|v| v.is_finite()) {
            return Err(ControllerError::NonFinite {
                what: "attitude-target state",
            });
        }
        let g_eff = (self.g - a_ff.z).max(MIN_G_FRACTION * self.g);
        let (s, c) = setpoint.yaw_rad.sin_cos();
        let ff = Vector2::new(c * a_ff.x + s * a_ff.y, -s * a_ff.x + c * a_ff.y);
        let mut a_cmd = self.command(mode, x, setpoint, &ff, g_eff);
        // A mode change starts a blend from the old law's command.
        if let Some(old) = self.last_mode
            && old != mode
        {
            let before = self.command(old, x, setpoint, &ff, g_eff);
            self.blend = (self.blend_s > 0.0).then_some((t, before - a_cmd));
        }
        self.last_mode = Some(mode);
        if let Some((t0, offset)) = self.blend {
            let w = 1.0 - (t - t0) / self.blend_s;
            if w > 0.0 {
                a_cmd += offset * w.min(1.0);
            } else {
                self.blend = None;
            }
        }
        // Tilt limit, then the exact level-flight mapping.
        let a_max = g_eff * self.max_tilt_rad.tan();
        let norm = a_cmd.norm();
        if norm > a_max {
            a_cmd *= a_max / norm;
        }
        let theta_d = (-(a_cmd.x / g_eff).atan()).clamp(-self.max_tilt_rad, self.max_tilt_rad);
        let phi_d = (a_cmd.y * theta_d.cos() / g_eff)
            .atan()
            .clamp(-self.max_tilt_rad, self.max_tilt_rad);
        let thrust_n =
            self.altitude
                .update_with_feedforward(x, setpoint.position_ned_m.z, a_ff.z)?;
        // Climb rate: the setpoint's rate (a jump is no rate) plus k_h on the error.
        let z_d = setpoint.position_ned_m.z;
        let rate_d = match self.last_z_d {
            Some((t0, z0)) if t > t0 => {
                let r = -(z_d - z0) / (t - t0);
                if r.abs() <= self.max_climb_rate_m_s {
                    r
                } else {
                    0.0
                }
            }
            _ => 0.0,
        };
        self.last_z_d = Some((t, z_d));
        let climb = (rate_d + self.climb_rate_gain_per_s * (x[state::Z] - z_d))
            .clamp(-self.max_climb_rate_m_s, self.max_climb_rate_m_s);
        Ok(AttitudeTarget {
            euler_rad: Vector3::new(phi_d, theta_d, setpoint.yaw_rad),
            thrust_n,
            climb_rate_m_s: climb,
        })
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, reason = "tests: a panic is the failure report")]
mod tests {
    use super::*;
    use crate::altitude::AltitudeGuards;

    fn design(tau: f64) -> AttitudeTargetDesign {
        AttitudeTargetDesign {
            inner_loop_time_constant_s: tau,
            ..AttitudeTargetDesign::default()
        }
    }

    fn law(tau: f64) -> AttitudeTargetLaw {
        let p = Params::default();
        let alt = AltitudeLaw::new(4.0, 4.0, &p, AltitudeGuards::rotor_limited(&p)).unwrap();
        AttitudeTargetLaw::new(&design(tau), alt, &p).unwrap().0
    }

    /// The response of [e, v, a] (from e = −1 m: a 1 m setpoint step) under the transition
    /// matrix `m` for `n` steps: (overshoot [m], time [s] after which |e| stays below 5 cm,
    /// largest |e| over the last second [m]).
    fn step_response(m: &DMatrix<f64>, ts: f64, n: usize) -> (f64, f64, f64) {
        let mut x = nalgebra::DVector::zeros(m.nrows());
        x[0] = -1.0;
        let (mut overshoot, mut settled, mut tail) = (0.0f64, 0.0, 0.0f64);
        for k in 1..=n {
            x = m * x;
            overshoot = overshoot.max(x[0]);
            if x[0].abs() > 0.05 {
                settled = k as f64 * ts;
            }
            if k as f64 * ts > n as f64 * ts - 1.0 {
                tail = tail.max(x[0].abs());
            }
        }
        (overshoot, settled, tail)
    }

    /// The smallest damping ratio ζ = −Re s / |s| of the loop's poles (s = ln z / Ts).
    fn min_damping(m: &DMatrix<f64>, ts: f64) -> f64 {
        linalg::eigenvalues(m)
            .unwrap()
            .iter()
            .filter(|z| z.norm() > 1e-9)
            .map(|z| {
                let s = z.ln() / ts;
                -s.re / s.norm()
            })
            .fold(1.0, f64::min)
    }

    /// After a 1 m/s velocity kick (a gust's impulse) from rest on the setpoint: how far the
    /// error swings back past the setpoint, as a fraction of its first excursion.
    fn kick_reversal(m: &DMatrix<f64>, n: usize) -> f64 {
        let mut x = nalgebra::DVector::zeros(m.nrows());
        x[1] = 1.0;
        let (mut peak, mut back) = (0.0f64, 0.0f64);
        for _ in 0..n {
            x = m * x;
            peak = peak.max(x[0]);
            back = back.min(x[0]);
        }
        -back / peak
    }

    #[test]
    fn the_design_is_schur_on_its_model_and_a_one_metre_step_settles() {
        for tau in [0.05, 0.194, 0.262, 0.5] {
            // GIVEN the design for an inner loop of time constant τ
            let a = design_gain(&design(tau)).unwrap();
            // THEN its sampled closed loop, with and without the one-sample delay, is Schur
            assert!(
                a.spectral_radius < 1.0 && a.delayed_spectral_radius < 1.0,
                "{a:?}"
            );
            // AND a 1 m step on the design model (with the delay) settles within 5 cm in under
            // 3 s with less than 2 cm of overshoot, and is well damped
            let m = axis_closed_loop(&a.gain, tau, 0.005, true).unwrap();
            let (overshoot, settled, tail) = step_response(&m, 0.005, 2000);
            let zeta = min_damping(&m, 0.005);
            eprintln!(
                "τ {tau}: K {:?} |λ| {:.5} (delayed {:.5}) ζ_min {zeta:.3} overshoot \
                 {overshoot:.4} m settled {settled:.2} s",
                a.gain, a.spectral_radius, a.delayed_spectral_radius
            );
            assert!(overshoot < 0.02, "τ {tau}: overshoot {overshoot} m");
            assert!(settled < 3.0, "τ {tau}: settled after {settled} s");
            assert!(tail < 1e-3, "τ {tau}: {tail}");
            assert!(zeta > 0.7, "τ {tau}: ζ {zeta}");
        }
    }

    /// The largest autopilot lag [s] (in 10 ms steps up to 5 s) on which gain `k` still gives
    /// a Schur loop (with the one-sample delay).
    fn lag_margin_s(k: &[f64; 3]) -> f64 {
        let mut tau = 0.01;
        while tau < 5.0 {
            let m = axis_closed_loop(k, tau + 0.01, 0.005, true).unwrap();
            if linalg::spectral_radius(&m).unwrap() >= 1.0 {
                break;
            }
            tau += 0.01;
        }
        tau
    }

    #[test]
    fn a_design_that_ignores_the_lag_is_markedly_worse_on_a_lagging_autopilot() {
        // GIVEN an autopilot whose roll/pitch loop lags with τ = 0.25 s
        let plant_tau = 0.25;
        let ts = 0.005;
        let judge = |k: &[f64; 3]| {
            let m = axis_closed_loop(k, plant_tau, ts, true).unwrap();
            (
                min_damping(&m, ts),
                kick_reversal(&m, 2000),
                lag_margin_s(k),
            )
        };
        // WHEN the law is designed for that τ
        let matched = design_gain(&design(plant_tau)).unwrap().gain;
        let (zeta_m, rev_m, margin_m) = judge(&matched);
        // AND the same structure is designed for an instantaneous attitude (τ = 1 ms)
        let ignorant = design_gain(&design(0.001)).unwrap().gain;
        let (zeta_i, rev_i, margin_i) = judge(&ignorant);
        // AND the naive PD of the matched design (its lag gain dropped: k_a = 0)
        let pd = [matched[0], matched[1], 0.0];
        let (zeta_pd, rev_pd, margin_pd) = judge(&pd);
        eprintln!(
            "on τ = {plant_tau} s: matched K {matched:.3?} ζ_min {zeta_m:.3} kick reversal \
             {rev_m:.4} stable up to τ {margin_m:.2} s; τ≈0 design K {ignorant:.3?} ζ_min \
             {zeta_i:.3} reversal {rev_i:.4} stable up to {margin_i:.2} s; PD ζ_min \
             {zeta_pd:.3} reversal {rev_pd:.4} stable up to {margin_pd:.2} s"
        );
        // THEN the matched design is well damped (no swing back after a gust's velocity kick)
        // and keeps its stability up to an autopilot eight times slower
        assert!(zeta_m > 0.85 && rev_m < 0.005, "{zeta_m} {rev_m}");
        assert!(margin_m > 8.0 * plant_tau, "{margin_m}");
        // AND the designs that ignore the lag have a ringing pole pair (ζ < 0.45) and go
        // unstable on an autopilot four times slower; the τ ≈ 0 design swings back past the
        // setpoint after a kick by over 5 % of its excursion, twenty times the matched one
        for (zeta, margin) in [(zeta_i, margin_i), (zeta_pd, margin_pd)] {
            assert!(zeta < 0.45, "ζ {zeta}");
            assert!(margin < 4.5 * plant_tau, "stable up to τ {margin} s");
        }
        assert!(
            rev_i > 0.05 && rev_i > 20.0 * rev_m,
            "reversal {rev_i} vs {rev_m}"
        );
    }

    #[test]
    fn tau_out_of_range_is_refused_naming_the_key() {
        for tau in [0.0, -0.1, f64::NAN, f64::INFINITY, 5.0] {
            let e = design_gain(&design(tau)).unwrap_err();
            assert!(e.to_string().contains(INNER_LOOP_KEY), "{e}");
        }
    }

    #[test]
    fn hover_on_the_setpoint_is_level_at_the_heading_with_hover_thrust() {
        let p = Params::default();
        let mut l = law(0.2);
        let mut x = State::zeros();
        x[state::Z] = -1.5;
        x[state::PSI] = 0.7;
        let sp = Setpoint {
            yaw_rad: 0.7,
            ..Setpoint::at(0.0, 0.0, -1.5)
        };
        for mode in [Mode::AttitudeAltitude, Mode::LinearPosition] {
            l.reset();
            let t = l.update(0.0, mode, &x, &sp).unwrap();
            assert!(t.euler_rad.x.abs() < 1e-12 && t.euler_rad.y.abs() < 1e-12);
            assert!((t.euler_rad.z - 0.7).abs() < 1e-15);
            assert!((t.thrust_n - p.m * p.g).abs() < 1e-12);
            assert!(t.climb_rate_m_s.abs() < 1e-12);
        }
    }

    #[test]
    fn the_attitude_mapping_is_the_inverse_of_the_tilt_acceleration() {
        // The target produced for a feed-forward (mode 1) tilts the thrust axis of eq. (6) so
        // that, holding g_eff vertically, it accelerates exactly as asked — at any heading.
        let mut l = law(0.2);
        for (psi, a) in [(0.0, [1.0, -0.5]), (2.1, [-0.8, 1.3]), (-1.0, [0.2, 0.1])] {
            let mut x = State::zeros();
            x[state::Z] = -2.0;
            let sp = Setpoint {
                position_ned_m: Vector3::new(0.0, 0.0, -2.0),
                yaw_rad: psi,
                acceleration_ned_m_s2: Vector3::new(a[0], a[1], 0.4),
            };
            l.reset();
            let t = l.update(0.0, Mode::AttitudeAltitude, &x, &sp).unwrap();
            let back = AttitudeTargetLaw::tilt_acceleration(
                t.euler_rad.x,
                t.euler_rad.y,
                t.euler_rad.z,
                9.81 - 0.4,
            );
            assert!(
                (back - Vector2::new(a[0], a[1])).norm() < 1e-12,
                "ψ {psi}: {back} vs {a:?}"
            );
        }
    }

    #[test]
    fn position_errors_tilt_towards_the_setpoint_and_are_tilt_limited() {
        let mut l = law(0.2);
        let mut x = State::zeros();
        x[state::Z] = -1.5;
        // 0.3 m north of the setpoint at heading 0: pitch forward is θ < 0, so to go south
        // the vehicle pitches back (θ_d > 0); 0.3 m east: roll left (φ_d < 0).
        x[state::X] = 0.3;
        let sp = Setpoint::at(0.0, 0.0, -1.5);
        let t = l.update(0.0, Mode::LinearPosition, &x, &sp).unwrap();
        assert!(t.euler_rad.y > 0.0 && t.euler_rad.x.abs() < 1e-12, "{t:?}");
        x[state::X] = 0.0;
        x[state::Y] = 0.3;
        l.reset();
        let t = l.update(0.0, Mode::LinearPosition, &x, &sp).unwrap();
        assert!(t.euler_rad.x < 0.0 && t.euler_rad.y.abs() < 1e-12, "{t:?}");
        // Far away and running off: the tilt limit binds.
        x[state::Y] = 1e4;
        x[state::VY] = 10.0;
        l.reset();
        let t = l.update(0.0, Mode::LinearPosition, &x, &sp).unwrap();
        assert!((t.euler_rad.x + 0.35).abs() < 1e-9, "{t:?}");
    }

    #[test]
    fn the_climb_rate_follows_the_setpoint_ramp_and_a_jump_is_no_rate() {
        let mut l = law(0.2);
        let mut x = State::zeros();
        x[state::Z] = -1.0;
        let mut sp = Setpoint::at(0.0, 0.0, -1.0);
        l.update(0.0, Mode::AttitudeAltitude, &x, &sp).unwrap();
        // The setpoint climbs 0.8 m/s; the vehicle is on it.
        sp.position_ned_m.z = -1.0 - 0.8 * 0.005;
        x[state::Z] = sp.position_ned_m.z;
        let t = l.update(0.005, Mode::AttitudeAltitude, &x, &sp).unwrap();
        assert!((t.climb_rate_m_s - 0.8).abs() < 1e-9, "{t:?}");
        // A jump of 1 m in one tick is not a rate; the error term remains, limited.
        sp.position_ned_m.z -= 1.0;
        let t = l.update(0.010, Mode::AttitudeAltitude, &x, &sp).unwrap();
        assert!((t.climb_rate_m_s - 1.0).abs() < 1e-9, "{t:?}");
        sp.position_ned_m.z -= 10.0;
        let t = l.update(0.015, Mode::AttitudeAltitude, &x, &sp).unwrap();
        assert!((t.climb_rate_m_s - 1.5).abs() < 1e-12, "{t:?}");
    }

    #[test]
    fn a_mode_change_blends_the_command() {
        let mut l = law(0.2);
        let mut x = State::zeros();
        x[state::Z] = -1.5;
        x[state::X] = 0.5;
        let sp = Setpoint::at(0.0, 0.0, -1.5);
        let t1 = l.update(0.0, Mode::AttitudeAltitude, &x, &sp).unwrap();
        assert!(t1.euler_rad.y.abs() < 1e-15);
        // At the switch the command is unchanged, then it moves to mode 2's over 0.2 s.
        let t2 = l.update(0.005, Mode::LinearPosition, &x, &sp).unwrap();
        assert!(t2.euler_rad.y.abs() < 1e-15, "{t2:?}");
        let mid = l.update(0.105, Mode::LinearPosition, &x, &sp).unwrap();
        let end = l.update(0.205, Mode::LinearPosition, &x, &sp).unwrap();
        assert!((mid.euler_rad.y.tan() - 0.5 * end.euler_rad.y.tan()).abs() < 1e-9);
        assert!(end.euler_rad.y > 0.0);
    }

    #[test]
    fn non_finite_input_is_an_error() {
        let mut l = law(0.2);
        let mut x = State::zeros();
        x[state::VX] = f64::NAN;
        assert!(
            l.update(0.0, Mode::LinearPosition, &x, &Setpoint::at(0.0, 0.0, 0.0))
                .is_err()
        );
        assert!(
            l.update(
                0.0,
                Mode::LinearPosition,
                &State::zeros(),
                &Setpoint::at(f64::NAN, 0.0, 0.0)
            )
            .is_err()
        );
    }
}
