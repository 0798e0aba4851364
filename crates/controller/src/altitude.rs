//! The altitude law of Lemma 2 (eq. 19) with its guards.
//!
//! ```text
//! u = m (g + α (z − z_d) + β ż) / (cos θ cos φ)          (eq. 19, setpoint z_d)
//! ```
//!
//! With attitude held level this makes the altitude error obey z̈ = −α (z − z_d) − β ż (eq. 20),
//! exponentially stable for every α, β > 0. z is down (NED), so z_d = −10 m is 10 m above ground
//! and u > 0 (thrust along −z_b).
//!
//! # Guards
//!
//! Lemma 2 only holds near the origin; away from it the raw formula can ask for a negative thrust
//! (commanded downward acceleration above g) or divide by a vanishing cos θ cos φ. The law applies,
//! in this order:
//!
//! 1. **Tilt limit.** The divisor c = cos θ cos φ (the cosine of the thrust axis' tilt from
//!    vertical) is replaced by max(c, `min_cos_tilt`). Beyond that tilt the law stops boosting the
//!    thrust (which would only push sideways) and acts as if tilted by arccos(`min_cos_tilt`).
//!    Because `min_cos_tilt` > 0, the division never blows up.
//! 2. **Thrust bounds.** u is clamped to [`thrust_min_n`, `thrust_max_n`], with
//!    `thrust_min_n` > 0 (eq. 11 requires u > 0) and `thrust_max_n` ≥ `thrust_min_n`
//!    (e.g. 4bΩ_max², the rotor limit).
//!
//! Inside both bounds the guards are inactive and the law is exactly eq. (19).

use quadd_dynamics::Params;
use quadd_dynamics::state::{self, State};

use crate::ControllerError;

/// Limits applied to eq. (19); see the [module docs](self).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AltitudeGuards {
    /// Lower bound on cos θ cos φ used as the divisor, in (0, 1] [-].
    pub min_cos_tilt: f64,
    /// Minimum thrust \[N\], > 0.
    pub thrust_min_n: f64,
    /// Maximum thrust \[N\] (may be +∞).
    pub thrust_max_n: f64,
}

impl AltitudeGuards {
    /// The paper profile's guards: tilt limit 80° (cos = 0.174), thrust in [1e-3 mg, ∞). Neither
    /// binds in Examples 1–3 (the largest tilt there is 41.4°, at t = 0 of Example 1).
    pub fn paper(params: &Params) -> Self {
        Self {
            min_cos_tilt: 80f64.to_radians().cos(),
            thrust_min_n: 1e-3 * params.hover_thrust(),
            thrust_max_n: f64::INFINITY,
        }
    }

    /// Guards at the rotor limits: thrust in [4bΩ_min², 4bΩ_max²] (at least 1e-3 mg), tilt 60°.
    pub fn rotor_limited(params: &Params) -> Self {
        Self {
            min_cos_tilt: 0.5,
            thrust_min_n: params.min_thrust().max(1e-3 * params.hover_thrust()),
            thrust_max_n: params.max_thrust(),
        }
    }

    fn validate(&self) -> Result<(), ControllerError> {
        if !(self.min_cos_tilt > 0.0 && self.min_cos_tilt <= 1.0) {
            return Err(ControllerError::Invalid {
                what: "altitude guard min_cos_tilt",
                why: "must be in (0, 1]",
            });
        }
        if !(self.thrust_min_n.is_finite() && self.thrust_min_n > 0.0) {
            return Err(ControllerError::Invalid {
                what: "altitude guard thrust_min_n",
                why: "must be finite and > 0 (eq. 11 needs u > 0)",
            });
        }
        if self.thrust_max_n.is_nan() || self.thrust_max_n < self.thrust_min_n {
            return Err(ControllerError::Invalid {
                what: "altitude guard thrust_max_n",
                why: "must be >= thrust_min_n",
            });
        }
        Ok(())
    }
}

/// The thrust of eq. (19) and which guards bound.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThrustCommand {
    /// Total thrust u \[N\] (along −z_b).
    pub u: f64,
    /// The tilt limit replaced cos θ cos φ.
    pub tilt_limited: bool,
    /// u was clamped to the thrust bounds.
    pub thrust_limited: bool,
}

/// Lemma 2's thrust law with gains α [1/s²] and β [1/s], mass m \[kg\] and gravity g [m/s²].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AltitudeLaw {
    alpha: f64,
    beta: f64,
    mass: f64,
    g: f64,
    guards: AltitudeGuards,
}

impl AltitudeLaw {
    /// Table 1's gains α = β = 4 with the paper guards.
    pub fn paper(params: &Params) -> Self {
        Self {
            alpha: 4.0,
            beta: 4.0,
            mass: params.m,
            g: params.g,
            guards: AltitudeGuards::paper(params),
        }
    }

    /// A law with gains `alpha` (α, 1/s²) and `beta` (β, 1/s), both finite and > 0, for the
    /// vehicle `params` (m, g), with `guards`.
    pub fn new(
        alpha: f64,
        beta: f64,
        params: &Params,
        guards: AltitudeGuards,
    ) -> Result<Self, ControllerError> {
        for (what, v) in [("altitude gain alpha", alpha), ("altitude gain beta", beta)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ControllerError::Invalid {
                    what,
                    why: "must be finite and > 0 (Lemma 2)",
                });
            }
        }
        guards.validate()?;
        Ok(Self {
            alpha,
            beta,
            mass: params.m,
            g: params.g,
            guards,
        })
    }

    /// α [1/s²].
    pub fn alpha(&self) -> f64 {
        self.alpha
    }

    /// β [1/s].
    pub fn beta(&self) -> f64 {
        self.beta
    }

    /// The guards.
    pub fn guards(&self) -> &AltitudeGuards {
        &self.guards
    }

    /// Thrust u \[N\] of eq. (19) for state `x` and altitude setpoint `z_d` [m, NED down].
    #[inline]
    pub fn update(&self, x: &State, z_d: f64) -> Result<f64, ControllerError> {
        self.update_report(x, z_d).map(|c| c.u)
    }

    /// As [`Self::update`] with a vertical acceleration feed-forward `a_z` [m/s², NED down]:
    /// u = m (g − a_z + α e_z + β ż) / (cos θ cos φ), so the closed loop is
    /// z̈ = a_z − α e_z − β ż about the setpoint (`a_z` = 0: eq. 19 exactly).
    #[inline]
    pub fn update_with_feedforward(
        &self,
        x: &State,
        z_d: f64,
        a_z: f64,
    ) -> Result<f64, ControllerError> {
        let c = x[state::THETA].cos() * x[state::PHI].cos();
        self.thrust_from_cos(c, x[state::Z] - z_d, x[state::VZ], a_z)
            .map(|c| c.u)
    }

    /// As [`Self::update`], also reporting which guards bound.
    #[inline]
    pub fn update_report(&self, x: &State, z_d: f64) -> Result<ThrustCommand, ControllerError> {
        let c = x[state::THETA].cos() * x[state::PHI].cos();
        self.thrust_from_cos(c, x[state::Z] - z_d, x[state::VZ], 0.0)
    }

    /// eq. (19) from c = cos θ cos φ, the altitude error `ez` = z − z_d \[m\], ż [m/s] and a
    /// vertical acceleration feed-forward `a_z` [m/s², down].
    #[inline]
    pub(crate) fn thrust_from_cos(
        &self,
        c: f64,
        ez: f64,
        vz: f64,
        a_z: f64,
    ) -> Result<ThrustCommand, ControllerError> {
        let tilt_limited = c.is_nan() || c < self.guards.min_cos_tilt;
        let c = if tilt_limited {
            self.guards.min_cos_tilt
        } else {
            c
        };
        // a_z = 0 leaves eq. (19) bit for bit (g − 0 = g).
        let raw = self.mass * (self.g - a_z + self.alpha * ez + self.beta * vz) / c;
        if !raw.is_finite() {
            return Err(ControllerError::NonFinite {
                what: "altitude state or setpoint",
            });
        }
        let u = raw.clamp(self.guards.thrust_min_n, self.guards.thrust_max_n);
        Ok(ThrustCommand {
            u,
            tilt_limited,
            thrust_limited: raw < self.guards.thrust_min_n || raw > self.guards.thrust_max_n,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_zero_vertical_feed_forward_is_eq_19_bit_for_bit_and_a_nonzero_one_shifts_the_thrust() {
        let p = Params::default();
        let law = AltitudeLaw::paper(&p);
        let mut x = State::zeros();
        x[state::Z] = -9.7;
        x[state::VZ] = 0.3;
        x[state::PHI] = 0.2;
        x[state::THETA] = -0.1;
        let eq19 = law.update(&x, -10.0).unwrap();
        let ff0 = law.update_with_feedforward(&x, -10.0, 0.0).unwrap();
        assert_eq!(eq19.to_bits(), ff0.to_bits());
        // z̈ = g − u c / m = a_z − α e − β ż: the thrust drops by m a_z / c for a downward a_z.
        let c = 0.2f64.cos() * 0.1f64.cos();
        let a_z = 1.5;
        let ff = law.update_with_feedforward(&x, -10.0, a_z).unwrap();
        assert!((eq19 - ff - p.m * a_z / c).abs() < 1e-12, "{eq19} {ff}");
        let zdd = p.g - ff * c / p.m;
        assert!(
            (zdd - (a_z - law.alpha() * 0.3 - law.beta() * 0.3)).abs() < 1e-12,
            "{zdd}"
        );
    }

    #[test]
    fn hover_gives_mg_and_tilt_boosts_by_one_over_cos() {
        let p = Params::default();
        let law = AltitudeLaw::paper(&p);
        let mut x = State::zeros();
        x[state::Z] = -10.0;
        let u = law.update(&x, -10.0).unwrap();
        assert!((u - p.m * p.g).abs() < 1e-12);
        x[state::PHI] = std::f64::consts::FRAC_PI_6;
        x[state::THETA] = -std::f64::consts::FRAC_PI_6;
        let u = law.update(&x, -10.0).unwrap();
        assert!((u - p.m * p.g / 0.75).abs() < 1e-12);
    }

    #[test]
    fn below_setpoint_means_more_thrust() {
        // z > z_d is below the setpoint (NED): the law must push up, u > mg.
        let p = Params::default();
        let law = AltitudeLaw::paper(&p);
        let mut x = State::zeros();
        x[state::Z] = -9.0;
        let c = law.update_report(&x, -10.0).unwrap();
        assert!((c.u - p.m * (p.g + 4.0)).abs() < 1e-12);
        assert!(!c.tilt_limited && !c.thrust_limited);
    }

    #[test]
    fn guards_keep_thrust_positive_bounded_and_finite() {
        let p = Params::default();
        let law = AltitudeLaw::new(4.0, 4.0, &p, AltitudeGuards::rotor_limited(&p)).unwrap();
        let mut x = State::zeros();
        // Far below the setpoint and sinking: raw u far above the rotor limit.
        x[state::Z] = 50.0;
        x[state::VZ] = 5.0;
        let c = law.update_report(&x, 0.0).unwrap();
        assert!(c.thrust_limited && (c.u - p.max_thrust()).abs() < 1e-12);
        // Far above the setpoint: raw u negative → clamped to the positive minimum.
        x[state::Z] = -50.0;
        x[state::VZ] = 0.0;
        let c = law.update_report(&x, 0.0).unwrap();
        assert!(c.thrust_limited && c.u > 0.0);
        // Rolled 90°: cos θ cos φ = 0; the tilt limit keeps u finite.
        let mut x = State::zeros();
        x[state::PHI] = std::f64::consts::FRAC_PI_2;
        let c = law.update_report(&x, 0.0).unwrap();
        assert!(c.tilt_limited && c.u.is_finite());
        assert!((c.u - (p.m * p.g / 0.5).min(p.max_thrust())).abs() < 1e-9);
        // Upside down: still finite and positive.
        x[state::PHI] = std::f64::consts::PI;
        assert!(law.update(&x, 0.0).unwrap() > 0.0);
    }

    #[test]
    fn nan_is_an_error_and_bad_gains_are_refused() {
        let p = Params::default();
        let law = AltitudeLaw::paper(&p);
        let mut x = State::zeros();
        x[state::VZ] = f64::NAN;
        assert!(law.update(&x, 0.0).is_err());
        assert!(law.update(&State::zeros(), f64::NAN).is_err());
        assert!(AltitudeLaw::new(0.0, 4.0, &p, AltitudeGuards::paper(&p)).is_err());
        assert!(AltitudeLaw::new(4.0, -1.0, &p, AltitudeGuards::paper(&p)).is_err());
        let bad = AltitudeGuards {
            min_cos_tilt: 0.0,
            ..AltitudeGuards::paper(&p)
        };
        assert!(AltitudeLaw::new(4.0, 4.0, &p, bad).is_err());
        let bad = AltitudeGuards {
            thrust_min_n: 0.0,
            ..AltitudeGuards::paper(&p)
        };
        assert!(AltitudeLaw::new(4.0, 4.0, &p, bad).is_err());
    }
}
