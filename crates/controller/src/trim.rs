//! Integral trim of the horizontal setpoint for mode 2.
//!
//! Mode 2's state feedback (eq. 24–26) is proportional: a small constant bias in the attitude
//! estimate (an accelerometer bias of 0.02 m/s² tilts the estimated vertical by ≈ 0.1°) is
//! balanced by a horizontal position offset of K_θ/K_x times that bias — several centimetres,
//! since the attitude gain dwarfs the position gain. This trim integrates the horizontal
//! position error while a position fix is available and shifts the setpoint against it, which
//! removes any constant offset: `x_sp,eff = x_sp − ∫ k_i (x − x_sp) dt`, clamped to
//! `limit_m`. Its time constant 1/k_i (≈ 3 s) is well below the mode-2 loop's bandwidth, so it
//! does not change the loop's stability margins noticeably.

use nalgebra::Vector2;

use crate::ControllerError;

/// The integral trim (see the [module docs](self)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SetpointTrim {
    ki_per_s: f64,
    limit_m: f64,
    integral_m: Vector2<f64>,
}

impl SetpointTrim {
    /// A trim with gain `ki_per_s` [1/s] (0 disables it) and magnitude limit `limit_m` [m].
    pub fn new(ki_per_s: f64, limit_m: f64) -> Result<Self, ControllerError> {
        if !(ki_per_s.is_finite() && ki_per_s >= 0.0) {
            return Err(ControllerError::Invalid {
                what: "trim gain",
                why: "must be finite and >= 0",
            });
        }
        if !(limit_m.is_finite() && limit_m >= 0.0) {
            return Err(ControllerError::Invalid {
                what: "trim limit",
                why: "must be finite and >= 0",
            });
        }
        Ok(Self {
            ki_per_s,
            limit_m,
            integral_m: Vector2::zeros(),
        })
    }

    /// Integrates the horizontal error `error_m` = estimate − setpoint over `dt` [s] when
    /// `active` (a fix is available and mode 2 is flying), and returns the offset to add to
    /// the setpoint (−integral). Non-finite inputs leave the trim unchanged.
    pub fn update(&mut self, dt: f64, active: bool, error_m: &Vector2<f64>) -> Vector2<f64> {
        if active && dt.is_finite() && dt > 0.0 && error_m.iter().all(|v| v.is_finite()) {
            self.integral_m += error_m * (self.ki_per_s * dt);
            let n = self.integral_m.norm();
            if n > self.limit_m {
                self.integral_m *= self.limit_m / n;
            }
        }
        -self.integral_m
    }

    /// The current offset (−integral) [m].
    pub fn offset(&self) -> Vector2<f64> {
        -self.integral_m
    }

    /// Clears the integral.
    pub fn reset(&mut self) {
        self.integral_m = Vector2::zeros();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_constant_error_ramps_the_offset_at_ki_until_the_limit() {
        let mut t = SetpointTrim::new(0.5, 0.2).unwrap();
        let e = Vector2::new(0.1, 0.0);
        for _ in 0..100 {
            t.update(0.01, true, &e);
        }
        // 1 s × 0.5/s × 0.1 m = 0.05 m against the error.
        assert!((t.offset() - Vector2::new(-0.05, 0.0)).norm() < 1e-12);
        for _ in 0..10_000 {
            t.update(0.01, true, &e);
        }
        assert!((t.offset().norm() - 0.2).abs() < 1e-12);
    }

    #[test]
    fn inactive_or_bad_input_freezes_it() {
        let mut t = SetpointTrim::new(0.5, 1.0).unwrap();
        t.update(0.1, true, &Vector2::new(0.2, -0.2));
        let o = t.offset();
        t.update(0.1, false, &Vector2::new(5.0, 5.0));
        t.update(f64::NAN, true, &Vector2::new(5.0, 5.0));
        t.update(0.1, true, &Vector2::new(f64::NAN, 0.0));
        assert_eq!(t.offset(), o);
        t.reset();
        assert_eq!(t.offset(), Vector2::zeros());
        assert!(SetpointTrim::new(-1.0, 1.0).is_err());
    }

    #[test]
    fn it_removes_the_offset_of_a_biased_proportional_loop() {
        // A first-order position loop ẋ = −(x − x_sp,eff) + d with a constant disturbance d
        // settles at x = d without the trim and at 0 with it.
        let mut t = SetpointTrim::new(0.3, 1.0).unwrap();
        let (mut x, d, dt) = (0.0f64, 0.1, 0.005);
        for _ in 0..(60.0 / dt) as usize {
            let off = t.update(dt, true, &Vector2::new(x, 0.0));
            x += dt * (-(x - off.x) + d);
        }
        assert!(x.abs() < 1e-3, "x = {x}");
    }
}
