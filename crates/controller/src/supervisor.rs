//! The two-mode supervisor of §4: mode 1 (Lemma 1 + Lemma 2, attitude/altitude regulation, the
//! position drifts) and mode 2 (linear state feedback that brings the vehicle back to x_d, y_d).
//!
//! The supervisor is discrete: [`Supervisor::update`] is called at sample times (every tick of
//! a sampled loop, or every trace sample of a continuous-time run) and decides the mode. The
//! control law itself may be evaluated continuously in between (paper profile).
//!
//! # Switching rules
//!
//! * **Mode 1 → 2.** [`SwitchPolicy::AtTime`]: the first time t ≥ t_switch (Example 3: 8 s).
//!   [`SwitchPolicy::WhenConverged`]: once the state has stayed inside the `enter` [`Region`]
//!   for `dwell_s` without leaving it. After a fall-back (below), re-entry always uses the
//!   convergence rule, whatever the policy — a time switch fires once. [`SwitchPolicy::Never`]
//!   stays in mode 1 (Examples 1 and 2).
//! * **Mode 2 → 1 (fall-back).** When `exit` is set and the state leaves the `exit` region.
//!   `exit` must contain `enter` (each threshold ≥): the gap between the two is the hysteresis
//!   that stops chattering at the boundary.
//!
//! # Bumpless transfer and its bound
//!
//! At a switch at sample time t_s with state ζ_s, the supervisor stores the offset
//! Δ = c_old(t_s, ζ_s) − c_new(ζ_s) between the commands (c = [u, Mα, Mβ, Mγ]) of the old and new
//! law, and the output becomes c_new(ζ) + w(t) Δ with w(t) = max(0, 1 − (t − t_s)/`blend_s`).
//! Hence:
//!
//! 1. At the switching instant the command is exactly the old law's command: **the switch itself
//!    adds no jump**. In a sampled loop the step between the last sample before and the first at
//!    the switch is bounded by the old law's own sample-to-sample change,
//!    |c(t_s) − c(t_s − Ts)| = |c_old(ζ_s) − c_old(ζ_{s−1})|.
//! 2. During the blend the transfer adds at most |Δ| · Ts / `blend_s` per sample (|Δ| / `blend_s`
//!    per second) to the new law's own change, and nothing after t_s + `blend_s`.
//!
//! `blend_s = 0` gives the paper's hard switch (jump |Δ|).

use nalgebra::{Vector3, Vector4};
use quadd_dynamics::kinematics::wrap_angle;
use quadd_dynamics::state::{self, State};

use crate::ControllerError;

/// The active control mode (§4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Mode {
    /// Mode 1: Lemma 1 torque (eq. 15) + Lemma 2 thrust (eq. 19).
    AttitudeAltitude,
    /// Mode 2: μ = −K (ζ − ζ_d) on the linearization (eq. 24–26).
    LinearPosition,
}

impl Mode {
    /// 1 or 2, as logged (`/control/command.mode`).
    pub fn number(self) -> u8 {
        match self {
            Mode::AttitudeAltitude => 1,
            Mode::LinearPosition => 2,
        }
    }
}

/// When to enter mode 2.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SwitchPolicy {
    /// Stay in mode 1.
    Never,
    /// Switch the first time t ≥ `t_s` \[s\].
    AtTime {
        /// Switching time \[s\].
        t_s: f64,
    },
    /// Switch after the state has stayed in the `enter` region for `dwell_s`.
    WhenConverged,
}

/// A box around the attitude/altitude setpoint (each a bound on an absolute value, ∞-norm).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Region {
    /// max |ξᵢ − ξ_dᵢ| \[rad\] (ξ_d = [0, 0, ψ_d], yaw wrapped).
    pub attitude_rad: f64,
    /// max |ωᵢ| [rad/s].
    pub rate_rad_s: f64,
    /// |z − z_d| \[m\].
    pub altitude_m: f64,
    /// |ż| [m/s].
    pub climb_m_s: f64,
}

impl Region {
    /// True when `x` is inside the region around (z_d, ψ_d).
    #[inline]
    pub fn contains(&self, x: &State, z_d: f64, psi_d: f64) -> bool {
        let att = x[state::PHI]
            .abs()
            .max(x[state::THETA].abs())
            .max(wrap_angle(x[state::PSI] - psi_d).abs());
        let rate = x[state::P]
            .abs()
            .max(x[state::Q].abs())
            .max(x[state::R].abs());
        att <= self.attitude_rad
            && rate <= self.rate_rad_s
            && (x[state::Z] - z_d).abs() <= self.altitude_m
            && x[state::VZ].abs() <= self.climb_m_s
    }

    fn values(&self) -> [f64; 4] {
        [
            self.attitude_rad,
            self.rate_rad_s,
            self.altitude_m,
            self.climb_m_s,
        ]
    }
}

/// Configuration of the [`Supervisor`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SupervisorConfig {
    /// When to enter mode 2.
    pub policy: SwitchPolicy,
    /// Convergence region for entering mode 2 (used by `WhenConverged` and for re-entry).
    pub enter: Region,
    /// How long the state must stay in `enter` before switching \[s\].
    pub dwell_s: f64,
    /// Mode 2's region: leaving it falls back to mode 1 (`None`: never fall back).
    pub exit: Option<Region>,
    /// Duration of the bumpless blend \[s\] (0: hard switch).
    pub blend_s: f64,
}

impl SupervisorConfig {
    /// Checks thresholds (finite or +∞, ≥ 0), dwell and blend (finite, ≥ 0), and exit ⊇ enter.
    pub fn validate(&self) -> Result<(), ControllerError> {
        if self.enter.values().iter().any(|v| v.is_nan() || *v < 0.0) {
            return Err(ControllerError::Invalid {
                what: "supervisor enter region",
                why: "thresholds must be >= 0",
            });
        }
        if let Some(exit) = self.exit
            && exit
                .values()
                .iter()
                .zip(self.enter.values())
                .any(|(x, e)| x.is_nan() || *x < e)
        {
            return Err(ControllerError::Invalid {
                what: "supervisor exit region",
                why: "each threshold must be >= the enter threshold (hysteresis)",
            });
        }
        for (what, v) in [
            ("supervisor dwell_s", self.dwell_s),
            ("supervisor blend_s", self.blend_s),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(ControllerError::Invalid {
                    what,
                    why: "must be finite and >= 0",
                });
            }
        }
        if let SwitchPolicy::AtTime { t_s } = self.policy
            && !t_s.is_finite()
        {
            return Err(ControllerError::Invalid {
                what: "supervisor switch time",
                why: "must be finite",
            });
        }
        Ok(())
    }
}

/// A mode change decided by [`Supervisor::update`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition {
    /// Sample time of the switch \[s\].
    pub t: f64,
    /// Previous mode.
    pub from: Mode,
    /// New mode.
    pub to: Mode,
}

/// The mode state machine with the bumpless-transfer offset. Explicit state, no allocation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Supervisor {
    config: SupervisorConfig,
    mode: Mode,
    inside_since: Option<f64>,
    time_switch_done: bool,
    last: Option<Transition>,
    offset: Vector4<f64>,
    offset_t: f64,
}

impl Supervisor {
    /// A supervisor in mode 1.
    pub fn new(config: SupervisorConfig) -> Result<Self, ControllerError> {
        config.validate()?;
        Ok(Self {
            config,
            mode: Mode::AttitudeAltitude,
            inside_since: None,
            time_switch_done: false,
            last: None,
            offset: Vector4::zeros(),
            offset_t: f64::NEG_INFINITY,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &SupervisorConfig {
        &self.config
    }

    /// The active mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The last transition, if any.
    pub fn last_transition(&self) -> Option<Transition> {
        self.last
    }

    /// Decides the mode at sample time `t` \[s\] for state `x` and the setpoint's z_d \[m\] and ψ_d
    /// \[rad\]. Returns the transition when the mode changed; the caller then sets the bumpless
    /// offset with [`Self::start_blend`].
    pub fn update(&mut self, t: f64, x: &State, z_d: f64, psi_d: f64) -> Option<Transition> {
        let from = self.mode;
        match self.mode {
            Mode::AttitudeAltitude => {
                let inside = self.config.enter.contains(x, z_d, psi_d);
                if inside {
                    if self.inside_since.is_none() {
                        self.inside_since = Some(t);
                    }
                } else {
                    self.inside_since = None;
                }
                let converged = self
                    .inside_since
                    .is_some_and(|t0| t - t0 >= self.config.dwell_s);
                let go = match self.config.policy {
                    SwitchPolicy::Never => false,
                    SwitchPolicy::AtTime { t_s } if !self.time_switch_done => t >= t_s,
                    SwitchPolicy::AtTime { .. } | SwitchPolicy::WhenConverged => converged,
                };
                if go {
                    self.mode = Mode::LinearPosition;
                    self.time_switch_done = true;
                }
            }
            Mode::LinearPosition => {
                if let Some(exit) = self.config.exit
                    && !exit.contains(x, z_d, psi_d)
                {
                    self.mode = Mode::AttitudeAltitude;
                    self.inside_since = None;
                }
            }
        }
        if self.mode == from {
            None
        } else {
            let tr = Transition {
                t,
                from,
                to: self.mode,
            };
            self.last = Some(tr);
            Some(tr)
        }
    }

    /// Starts the bumpless blend at `t` with offset Δ = c_old − c_new ([u, Mα, Mβ, Mγ]).
    pub fn start_blend(&mut self, t: f64, delta: Vector4<f64>) {
        self.offset = delta;
        self.offset_t = t;
    }

    /// The blend offset w(t) Δ added to the active law's command at time `t`.
    #[inline]
    pub fn offset_at(&self, t: f64) -> Vector4<f64> {
        let w = if self.config.blend_s > 0.0 {
            (1.0 - (t - self.offset_t) / self.config.blend_s).clamp(0.0, 1.0)
        } else if t <= self.offset_t {
            1.0
        } else {
            0.0
        };
        if w > 0.0 {
            self.offset * w
        } else {
            Vector4::zeros()
        }
    }

    /// Forces the mode (e.g. a mission state machine or a test); clears dwell and blend.
    pub fn force_mode(&mut self, mode: Mode) {
        self.mode = mode;
        self.inside_since = None;
        self.offset = Vector4::zeros();
    }
}

/// The [u, Mα, Mβ, Mγ] vector of a wrench.
#[inline]
pub(crate) fn pack(u: f64, m: &Vector3<f64>) -> Vector4<f64> {
    Vector4::new(u, m.x, m.y, m.z)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn region(s: f64) -> Region {
        Region {
            attitude_rad: 0.01 * s,
            rate_rad_s: 0.05 * s,
            altitude_m: 0.05 * s,
            climb_m_s: 0.05 * s,
        }
    }

    fn config(policy: SwitchPolicy) -> SupervisorConfig {
        SupervisorConfig {
            policy,
            enter: region(1.0),
            dwell_s: 0.5,
            exit: Some(region(3.0)),
            blend_s: 0.1,
        }
    }

    #[test]
    fn given_time_policy_when_time_passes_then_switches_exactly_once() {
        let mut s = Supervisor::new(config(SwitchPolicy::AtTime { t_s: 8.0 })).unwrap();
        let mut x = State::zeros();
        x[state::PHI] = 0.02; // outside `enter` but inside `exit`: the time rule ignores `enter`
        assert_eq!(s.update(7.999, &x, 0.0, 0.0), None);
        let tr = s.update(8.0, &x, 0.0, 0.0).unwrap();
        assert_eq!(
            (tr.from, tr.to, tr.t),
            (Mode::AttitudeAltitude, Mode::LinearPosition, 8.0)
        );
        assert_eq!(s.mode().number(), 2);
        assert_eq!(s.update(8.001, &x, 0.0, 0.0), None);
    }

    #[test]
    fn given_converged_state_when_dwell_elapses_then_switches_and_a_blip_resets_dwell() {
        let mut s = Supervisor::new(config(SwitchPolicy::WhenConverged)).unwrap();
        let calm = State::zeros();
        let mut blip = State::zeros();
        blip[state::VZ] = 0.06;
        let mut t = 0.0;
        assert_eq!(s.update(t, &calm, 0.0, 0.0), None);
        t += 0.4;
        assert_eq!(s.update(t, &calm, 0.0, 0.0), None);
        t += 0.01;
        assert_eq!(s.update(t, &blip, 0.0, 0.0), None); // leaves enter: dwell restarts
        t += 0.01;
        assert_eq!(s.update(t, &calm, 0.0, 0.0), None);
        let t_restart = t;
        while t < t_restart + 0.49 {
            t += 0.01;
            assert_eq!(s.update(t, &calm, 0.0, 0.0), None, "switched early at {t}");
        }
        t += 0.02;
        assert!(s.update(t, &calm, 0.0, 0.0).is_some());
        assert_eq!(s.mode(), Mode::LinearPosition);
    }

    #[test]
    fn given_mode_2_when_state_leaves_exit_region_then_falls_back_with_hysteresis() {
        let mut s = Supervisor::new(config(SwitchPolicy::AtTime { t_s: 0.0 })).unwrap();
        assert!(s.update(0.0, &State::zeros(), 0.0, 0.0).is_some());
        // Between enter (0.01 rad) and exit (0.03 rad): stays in mode 2.
        let mut x = State::zeros();
        x[state::THETA] = 0.025;
        assert_eq!(s.update(0.1, &x, 0.0, 0.0), None);
        // Beyond exit: back to mode 1.
        x[state::THETA] = 0.031;
        let tr = s.update(0.2, &x, 0.0, 0.0).unwrap();
        assert_eq!(tr.to, Mode::AttitudeAltitude);
        // Back between the thresholds: no re-entry (the time rule fired once; entry needs enter).
        x[state::THETA] = 0.025;
        for k in 0..100 {
            assert_eq!(s.update(0.3 + f64::from(k) * 0.01, &x, 0.0, 0.0), None);
        }
        // Inside enter for the dwell: re-enters.
        let mut t = 1.5;
        let mut switched = false;
        while t < 2.2 {
            switched |= s.update(t, &State::zeros(), 0.0, 0.0).is_some();
            t += 0.01;
        }
        assert!(switched && s.mode() == Mode::LinearPosition);
    }

    #[test]
    fn blend_offset_decays_linearly_to_zero() {
        let mut s = Supervisor::new(config(SwitchPolicy::Never)).unwrap();
        let d = Vector4::new(1.0, -2.0, 0.5, 0.0);
        s.start_blend(3.0, d);
        assert_eq!(s.offset_at(3.0), d);
        assert!((s.offset_at(3.05) - d * 0.5).norm() < 1e-12);
        assert_eq!(s.offset_at(3.1), Vector4::zeros());
        assert_eq!(s.offset_at(10.0), Vector4::zeros());
    }

    #[test]
    fn invalid_configs_are_refused() {
        let mut c = config(SwitchPolicy::WhenConverged);
        c.exit = Some(region(0.5));
        assert!(Supervisor::new(c).is_err());
        let mut c = config(SwitchPolicy::WhenConverged);
        c.dwell_s = -1.0;
        assert!(Supervisor::new(c).is_err());
        let c = config(SwitchPolicy::AtTime { t_s: f64::NAN });
        assert!(Supervisor::new(c).is_err());
        let mut c = config(SwitchPolicy::Never);
        c.enter.altitude_m = f64::NAN;
        assert!(Supervisor::new(c).is_err());
    }
}
