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
        if !(time_constant_s.is_finite() && time_constant_s > 0.0) {
            return Err(ControllerError::Invalid {
                what: "disturbance observer time constant",
                why: "must be finite and > 0 s",
            });
        }
        if !(deadband_m_s2.is_finite() && deadband_m_s2 >= 0.0) {
            return Err(ControllerError::Invalid {
                what: "disturbance observer dead band",
                why: "must be finite and >= 0 m/s²",
            });
        }
        if !(limit_m_s2.is_finite() && limit_m_s2 >= 0.0) {
            return Err(ControllerError::Invalid {
                what: "disturbance observer limit",
                why: "must be finite and >= 0 m/s²",
            });
        }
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
    fn the_dead_band_shrinks_the_feed_forward_and_hides_what_is_below_it() {
        let mut o = DisturbanceObserver::new(0.1, 0.15, 3.0).unwrap();
        o.update(1.0, &Vector2::new(0.06, -0.08)); // |â| = 0.1 < 0.15
        assert_eq!(o.feedforward(), Vector2::zeros());
        o.update(1.0, &Vector2::new(0.3, -0.4)); // |â| = 0.5: 0.35 left, same direction
        assert!((o.feedforward() - Vector2::new(0.21, -0.28)).norm() < 1e-15);
    }
}
