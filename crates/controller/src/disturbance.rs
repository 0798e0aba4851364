//! Horizontal disturbance-acceleration observer for both modes (an extension of the paper's
//! laws).
//!
//! Mode 2's state feedback (eq. 24–26) is proportional: a horizontal force it does not model —
//! a gust pushing through the airframe's drag — is rejected only after it has displaced the
//! vehicle by F / (m k), several centimetres for a 3 m/s gust. The accelerometer, though, sees
//! that force at once: it measures the specific force f_b = (T + F_ext) / m, with the thrust
//! T = −u e₃ (body) known from the rotors. So
//!
//! ```text
//! a_ext = F_ext / m = R f_b + (u / m) R e₃        (NED; R body → NED, eq. 6)
//! ```
//!
//! and its horizontal part, low-pass filtered (time constant τ, first order), is the
//! disturbance the law can cancel by tilting ahead of the error: the mode-2 setpoint carries
//! the feed-forward acceleration −k·â ([`crate::controller::Setpoint::acceleration_ned_m_s2`]),
//! which [`crate::mode2::LinearFeedback`] turns into an attitude offset. This is the
//! acceleration feedback of incremental (INDI) multirotor control, reduced to its horizontal
//! part; the paper's profile never uses it (its setpoints carry zero). Mode 1, which has no
//! position feedback, takes the same feed-forward as a tilt set-point
//! ([`crate::controller::Controller::law`]): the flight stack uses that while it climbs,
//! searches or holds without a fix, so a gust does not carry the vehicle away from the pad.
//!
//! What is fed forward is â shrunk by a dead band d₀ (soft threshold: â (1 − d₀/|â|) when
//! |â| > d₀, else 0). Below it lie the accelerometer's bias and filtered noise and the drag of
//! the vehicle's own slow motion, which the feedback handles better: fed forward, they would
//! tilt the vehicle by their own error and undo the drag's damping (measured: calm landings'
//! touchdown error doubled without the band). A 3 m/s gust's push, ≈ 0.5 m/s² through the
//! airframe's drag, lies well above it.

use nalgebra::{Matrix3, Vector2, Vector3};

use crate::ControllerError;

/// The observer (see the [module docs](self)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DisturbanceObserver {
    time_constant_s: f64,
    deadband_m_s2: f64,
    limit_m_s2: f64,
    estimate: Vector2<f64>,
}

impl DisturbanceObserver {
    /// An observer with low-pass time constant `time_constant_s` [s] (> 0), feed-forward dead
    /// band `deadband_m_s2` [m/s²] (≥ 0) and its estimate limited to `limit_m_s2` [m/s²] in
    /// magnitude (≥ 0; 0 disables it).
    pub fn new(
        time_constant_s: f64,
        deadband_m_s2: f64,
        limit_m_s2: f64,
    ) -> Result<Self, ControllerError> {
        check_observer(
            [
                "disturbance observer time constant",
                "disturbance observer dead band",
                "disturbance observer limit",
            ],
            time_constant_s,
            deadband_m_s2,
            limit_m_s2,
        )?;
        Ok(Self {
            time_constant_s,
            deadband_m_s2,
            limit_m_s2,
            estimate: Vector2::zeros(),
        })
    }

    /// The raw horizontal external acceleration [m/s², NED x y] of one accelerometer sample:
    /// specific force `accel_body_m_s2` (FRD), attitude `r_nb` (body → NED) and total thrust
    /// `thrust_n` [N] of a vehicle of `mass_kg`.
    pub fn measure(
        accel_body_m_s2: &Vector3<f64>,
        r_nb: &Matrix3<f64>,
        thrust_n: f64,
        mass_kg: f64,
    ) -> Vector2<f64> {
        let a = r_nb * accel_body_m_s2 + r_nb.column(2) * (thrust_n / mass_kg);
        Vector2::new(a.x, a.y)
    }

    /// Filters one raw measurement `raw` [m/s²] taken `dt` [s] after the previous one and
    /// returns the estimate. A non-finite input or `dt` leaves the estimate unchanged.
    pub fn update(&mut self, dt: f64, raw: &Vector2<f64>) -> Vector2<f64> {
        if dt.is_finite() && dt > 0.0 && raw.iter().all(|v| v.is_finite()) {
            let alpha = (dt / self.time_constant_s).min(1.0);
            self.estimate += (raw - self.estimate) * alpha;
            let n = self.estimate.norm();
            if n > self.limit_m_s2 {
                // n > limit ≥ 0, so n > 0.
                self.estimate *= self.limit_m_s2 / n;
            }
        }
        self.estimate
    }

    /// Forgets the estimate (on the ground, where the ground reaction is not a disturbance).
    pub fn reset(&mut self) {
        self.estimate = Vector2::zeros();
    }

    /// The current estimate [m/s², NED x y].
    pub fn estimate(&self) -> Vector2<f64> {
        self.estimate
    }

    /// The disturbance to cancel [m/s², NED x y]: the estimate shrunk by the dead band.
    pub fn feedforward(&self) -> Vector2<f64> {
        let n = self.estimate.norm();
        if n > self.deadband_m_s2 {
            self.estimate * (1.0 - self.deadband_m_s2 / n)
        } else {
            Vector2::zeros()
        }
    }
}

/// The settings both observers share: a time constant > 0 s, a threshold (dead band or
/// engage level) ≥ 0 m/s² and a limit ≥ 0 m/s², all finite; `what` names each.
fn check_observer(
    what: [&'static str; 3],
    time_constant_s: f64,
    threshold_m_s2: f64,
    limit_m_s2: f64,
) -> Result<(), ControllerError> {
    if !(time_constant_s.is_finite() && time_constant_s > 0.0) {
        return Err(ControllerError::Invalid {
            what: what[0],
            why: "must be finite and > 0 s",
        });
    }
    for (what, v) in [(what[1], threshold_m_s2), (what[2], limit_m_s2)] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(ControllerError::Invalid {
                what,
                why: "must be finite and >= 0 m/s²",
            });
        }
    }
    Ok(())
}

/// Vertical disturbance-acceleration observer: the thrust the model does not predict.
///
/// The same measurement as [`DisturbanceObserver`], its vertical part: a_z = (R f_b + (u/m) R
/// e₃)_z [m/s², NED down] — positive when the vehicle is heavier or its rotors weaker than the
/// design assumes, or a down-draught pushes it. The altitude laws (eq. 19, and mode 2's u = m(g −
/// u₁)) are proportional: a thrust deficit of a is held at an altitude error of a/α below the
/// setpoint (≈ 0.7 m for a 20 % heavier vehicle with 15 % weaker rotors, enough to stop the
/// climb short of the hover height). Fed forward (the setpoint's vertical acceleration −â,
/// [`crate::controller::Setpoint::acceleration_ned_m_s2`]), the estimate cancels it: at the
/// fixed point the thrust is exactly what the truth needs.
///
/// Unlike the horizontal observer it feeds its estimate forward whole, not shrunk: a residual
/// of the dead band would be an altitude error. Instead a hysteresis switch keeps it out of a
/// vehicle the design describes well: it engages when |â| exceeds `engage_m_s2` and lets go
/// when |â| falls below half of it, so accelerometer bias, noise and the drag of the climb
/// (all well below it) never reach the thrust. The flight stack holds the estimate (neither
/// updates nor forgets it) close to the ground, where the ground effect and the contact are
/// external forces of their own, and forgets it on the ground.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VerticalDisturbanceObserver {
    time_constant_s: f64,
    engage_m_s2: f64,
    limit_m_s2: f64,
    estimate: f64,
    engaged: bool,
}

impl VerticalDisturbanceObserver {
    /// An observer with low-pass time constant `time_constant_s` [s] (> 0), engaging above
    /// `engage_m_s2` [m/s²] (≥ 0), its estimate limited to `limit_m_s2` [m/s²] in magnitude
    /// (≥ 0; 0 disables it).
    pub fn new(
        time_constant_s: f64,
        engage_m_s2: f64,
        limit_m_s2: f64,
    ) -> Result<Self, ControllerError> {
        check_observer(
            [
                "vertical disturbance observer time constant",
                "vertical disturbance observer threshold",
                "vertical disturbance observer limit",
            ],
            time_constant_s,
            engage_m_s2,
            limit_m_s2,
        )?;
        Ok(Self {
            time_constant_s,
            engage_m_s2,
            limit_m_s2,
            estimate: 0.0,
            engaged: false,
        })
    }

    /// The raw vertical external acceleration [m/s², NED down] of one accelerometer sample
    /// (arguments as [`DisturbanceObserver::measure`]).
    pub fn measure(
        accel_body_m_s2: &Vector3<f64>,
        r_nb: &Matrix3<f64>,
        thrust_n: f64,
        mass_kg: f64,
    ) -> f64 {
        (r_nb.row(2) * accel_body_m_s2)[0] + r_nb[(2, 2)] * (thrust_n / mass_kg)
    }

    /// Filters one raw measurement taken `dt` [s] after the previous one and returns the
    /// estimate. A non-finite input or `dt` leaves it unchanged.
    pub fn update(&mut self, dt: f64, raw: f64) -> f64 {
        if dt.is_finite() && dt > 0.0 && raw.is_finite() {
            let alpha = (dt / self.time_constant_s).min(1.0);
            self.estimate += (raw - self.estimate) * alpha;
            self.estimate = self.estimate.clamp(-self.limit_m_s2, self.limit_m_s2);
            let n = self.estimate.abs();
            if n > self.engage_m_s2 && self.limit_m_s2 > 0.0 {
                self.engaged = true;
            } else if n < 0.5 * self.engage_m_s2 {
                self.engaged = false;
            }
        }
        self.estimate
    }

    /// Forgets the estimate (on the ground).
    pub fn reset(&mut self) {
        self.estimate = 0.0;
        self.engaged = false;
    }

    /// The current estimate [m/s², down].
    pub fn estimate(&self) -> f64 {
        self.estimate
    }

    /// The disturbance to cancel [m/s², down]: the estimate while engaged, else 0.
    pub fn feedforward(&self) -> f64 {
        if self.engaged { self.estimate } else { 0.0 }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, reason = "tests: a panic is the failure report")]
mod tests {
    use super::*;
    use quadd_dynamics::kinematics::rotation_matrix;

    #[test]
    fn hover_in_still_air_measures_no_disturbance_at_any_attitude() {
        // A vehicle whose only force besides gravity is its thrust: f_b = −(u/m) e₃.
        let (m, u) = (1.2, 14.0);
        for (phi, theta, psi) in [(0.0, 0.0, 0.0), (0.2, -0.1, 1.3), (-0.3, 0.25, -2.0)] {
            let r = rotation_matrix(phi, theta, psi);
            let f = Vector3::new(0.0, 0.0, -u / m);
            let d = DisturbanceObserver::measure(&f, &r, u, m);
            assert!(d.norm() < 1e-14, "{d:?} at {phi} {theta} {psi}");
        }
    }

    #[test]
    fn a_horizontal_force_is_measured_as_its_acceleration_in_ned() {
        // GIVEN a tilted, turned vehicle pushed by 0.6 N north-east plus its thrust
        let (m, u) = (1.2, 12.0);
        let r = rotation_matrix(0.1, -0.05, 0.7);
        let f_ext_ned = Vector3::new(0.6, -0.3, 0.0);
        let f = (Vector3::new(0.0, 0.0, -u) + r.transpose() * f_ext_ned) / m;
        // THEN the observer's raw measurement is F/m in NED
        let d = DisturbanceObserver::measure(&f, &r, u, m);
        assert!((d - Vector2::new(0.5, -0.25)).norm() < 1e-14, "{d:?}");
    }

    #[test]
    fn the_filter_is_first_order_with_its_time_constant_and_limit() {
        let mut o = DisturbanceObserver::new(0.1, 0.0, 10.0).unwrap();
        let step = Vector2::new(1.0, -2.0);
        // 100 steps of 1 ms on a 0.1 s filter: 1 − (1 − 0.01)¹⁰⁰ of the step.
        for _ in 0..100 {
            o.update(1e-3, &step);
        }
        let want = 1.0 - 0.99f64.powi(100);
        assert!((o.estimate() - step * want).norm() < 1e-12);
        // Non-finite input changes nothing; the limit caps the magnitude.
        let before = o.estimate();
        o.update(1e-3, &Vector2::new(f64::NAN, 0.0));
        o.update(f64::NAN, &step);
        assert_eq!(o.estimate(), before);
        let mut capped = DisturbanceObserver::new(0.1, 0.0, 0.5).unwrap();
        capped.update(1.0, &Vector2::new(3.0, 4.0));
        assert!((capped.estimate() - Vector2::new(0.3, 0.4)).norm() < 1e-15);
        capped.reset();
        assert_eq!(capped.estimate(), Vector2::zeros());
        assert!(DisturbanceObserver::new(0.0, 0.0, 1.0).is_err());
        assert!(DisturbanceObserver::new(0.1, -0.1, 1.0).is_err());
        assert!(DisturbanceObserver::new(0.1, 0.0, f64::NAN).is_err());
    }

    #[test]
    fn a_heavier_vehicle_with_weaker_rotors_is_measured_as_its_thrust_deficit() {
        // GIVEN a design of 0.8 kg commanding u, a truth 20 % heavier whose rotors give 85 %
        // of it, tilted and turned
        let (m, u) = (0.8, 11.0);
        let r = rotation_matrix(0.1, -0.05, 0.7);
        let f = Vector3::new(0.0, 0.0, -0.85 * u / (1.2 * m));
        let a = VerticalDisturbanceObserver::measure(&f, &r, u, m);
        // THEN a_z = (u/m) cos φ cos θ (1 − 0.85/1.2): what the thrust falls short by, down
        let want = u / m * r[(2, 2)] * (1.0 - 0.85 / 1.2);
        assert!((a - want).abs() < 1e-12, "{a} vs {want}");
        // AND a vehicle the design describes exactly measures nothing.
        let exact = Vector3::new(0.0, 0.0, -u / m);
        assert!(VerticalDisturbanceObserver::measure(&exact, &r, u, m).abs() < 1e-14);
    }

    #[test]
    #[allow(
        clippy::float_cmp,
        reason = "disengaged the feed-forward is exactly 0, engaged exactly the estimate"
    )]
    fn the_vertical_observer_engages_above_its_threshold_with_hysteresis() {
        let mut o = VerticalDisturbanceObserver::new(0.1, 0.3, 5.0).unwrap();
        o.update(1.0, 0.25);
        assert_eq!(o.feedforward(), 0.0, "below the threshold: nothing");
        o.update(1.0, 2.0);
        assert_eq!(o.feedforward(), 2.0, "engaged: the whole estimate");
        o.update(1.0, 0.2);
        assert!(
            (o.feedforward() - 0.2).abs() < 1e-12,
            "between half and the threshold: still engaged"
        );
        o.update(1.0, 0.1);
        assert_eq!(o.feedforward(), 0.0, "below half: released");
        o.update(1.0, -9.0);
        assert_eq!(o.estimate(), -5.0, "limited");
        o.reset();
        assert_eq!((o.estimate(), o.feedforward()), (0.0, 0.0));
        assert!(VerticalDisturbanceObserver::new(0.0, 0.3, 5.0).is_err());
        assert!(VerticalDisturbanceObserver::new(0.1, -0.3, 5.0).is_err());
        let mut off = VerticalDisturbanceObserver::new(0.1, 0.0, 0.0).unwrap();
        off.update(1.0, 3.0);
        assert_eq!(off.feedforward(), 0.0, "limit 0 disables it");
    }

    #[test]
    fn the_dead_band_shrinks_the_feed_forward_and_hides_what_is_below_it() {
        let mut o = DisturbanceObserver::new(0.1, 0.15, 3.0).unwrap();
        o.update(1.0, &Vector2::new(0.06, -0.08)); // |â| = 0.1 < 0.15
        assert_eq!(o.feedforward(), Vector2::zeros());
        o.update(1.0, &Vector2::new(0.3, -0.4)); // |â| = 0.5: 0.35 left, same direction
        assert!((o.feedforward() - Vector2::new(0.21, -0.28)).norm() < 1e-15);
    }
}
