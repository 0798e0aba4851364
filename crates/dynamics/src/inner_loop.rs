//! An autopilot's own attitude loop: what a PX4 or ArduPilot vehicle does with an attitude
//! setpoint (SET_ATTITUDE_TARGET) before the mixer.
//!
//! Both autopilots run the same cascade (PX4 `mc_att_control` + `mc_rate_control`, ArduPilot
//! `AC_AttitudeControl`): a proportional attitude loop on the quaternion error turns the attitude
//! error into a body-rate setpoint, and a rate loop turns the rate error into a moment,
//!
//! ```text
//! q_e = q⁻¹ ⊗ q_d,   e = 2 sign(q_e,w) q_e,xyz      (attitude error, body FRD)  [rad]
//! ω_d = clamp(K_att ⊙ e, ±ω_max)                                                 [rad/s]
//! M   = J (K_rate ⊙ (ω_d − ω)) + ω × J ω                                         [N·m]
//! ```
//!
//! with J = diag(Jx, Jy, Jz) of the vehicle (the paper's eq. 2 rotational dynamics are then
//! ω̇ = K_rate (ω_d − ω) while the motors keep up). With the rate loop much faster than the
//! attitude loop, an attitude step settles like a first-order lag of time constant
//! ≈ 1/K_att + 1/K_rate ([`AttitudeLoop::time_constant_s`]) — the figure the flight design of the
//! `attitude` command profile is given as `link.inner_loop_time_constant_s`.
//!
//! The gains of [`AttitudeLoop::px4`] and [`AttitudeLoop::ardupilot`] are the autopilots'
//! default attitude gains (PX4 `MC_ROLL_P` = `MC_PITCH_P` = 6.5, `MC_YAW_P` = 2.8, rate limits
//! `MC_ROLLRATE_MAX` = `MC_PITCHRATE_MAX` = 220 °/s, `MC_YAWRATE_MAX` = 200 °/s; ArduCopter
//! `ATC_ANG_RLL_P` = `ATC_ANG_PIT_P` = `ATC_ANG_YAW_P` = 4.5), with a rate loop of 25 rad/s
//! bandwidth (damping ≈ 0.7 against a 20 ms motor lag).

use nalgebra::{UnitQuaternion, Vector3};

use crate::{Params, State, state};

/// The cascaded attitude loop (see the [module docs](self)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeLoop {
    /// K_att: attitude error to body-rate setpoint, per axis [1/s] (roll, pitch, yaw).
    pub attitude_gain_per_s: [f64; 3],
    /// K_rate: rate error to angular acceleration, per axis [1/s].
    pub rate_gain_per_s: [f64; 3],
    /// ω_max: body-rate setpoint limits, per axis [rad/s].
    pub max_rate_rad_s: [f64; 3],
}

impl AttitudeLoop {
    /// PX4's default multicopter attitude gains (see the [module docs](self)).
    pub fn px4() -> Self {
        Self {
            attitude_gain_per_s: [6.5, 6.5, 2.8],
            rate_gain_per_s: [25.0, 25.0, 12.0],
            max_rate_rad_s: [
                220f64.to_radians(),
                220f64.to_radians(),
                200f64.to_radians(),
            ],
        }
    }

    /// ArduCopter's default attitude gains (see the [module docs](self)).
    pub fn ardupilot() -> Self {
        Self {
            attitude_gain_per_s: [4.5, 4.5, 4.5],
            rate_gain_per_s: [25.0, 25.0, 12.0],
            max_rate_rad_s: [360f64.to_radians(), 360f64.to_radians(), 90f64.to_radians()],
        }
    }

    /// A loop whose roll and pitch settle with time constant `tau_s` [s] (> 1/K_rate): K_att
    /// = 1 / (τ − 1/K_rate), yaw half as fast, PX4's rate limits.
    pub fn with_time_constant(tau_s: f64) -> Self {
        let rate = 25.0;
        let k = 1.0 / (tau_s - 1.0 / rate).max(1e-3);
        Self {
            attitude_gain_per_s: [k, k, 0.5 * k],
            rate_gain_per_s: [rate, rate, 12.0],
            ..Self::px4()
        }
    }

    /// The roll/pitch step-response time constant ≈ 1/K_att + 1/K_rate [s].
    pub fn time_constant_s(&self) -> f64 {
        1.0 / self.attitude_gain_per_s[0] + 1.0 / self.rate_gain_per_s[0]
    }

    /// The body-rate setpoint ω_d [rad/s] that turns attitude `euler` = ξ towards `euler_d`
    /// (ZYX Euler angles, NED → body FRD, eq. 6).
    pub fn rate_setpoint(&self, euler: &Vector3<f64>, euler_d: &Vector3<f64>) -> Vector3<f64> {
        let q = UnitQuaternion::from_euler_angles(euler.x, euler.y, euler.z);
        let qd = UnitQuaternion::from_euler_angles(euler_d.x, euler_d.y, euler_d.z);
        let qe = q.inverse() * qd;
        let sign = if qe.w < 0.0 { -1.0 } else { 1.0 };
        let e = 2.0 * sign * qe.imag();
        Vector3::from_fn(|i, _| {
            let w = self.attitude_gain_per_s[i] * e[i];
            w.clamp(-self.max_rate_rad_s[i], self.max_rate_rad_s[i])
        })
    }

    /// The moment M [N·m] (body FRD) the loop asks of the mixer at state `x` (pinned order) for
    /// the attitude setpoint `euler_d` [rad].
    pub fn moments(&self, params: &Params, x: &State, euler_d: &Vector3<f64>) -> Vector3<f64> {
        let w = state::body_rates(x);
        let wd = self.rate_setpoint(&state::euler(x), euler_d);
        let j = params.inertia();
        let k = Vector3::from(self.rate_gain_per_s);
        let jw = j.component_mul(&w);
        j.component_mul(&k.component_mul(&(wd - w))) + w.cross(&jw)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::rotation_matrix;

    /// nalgebra's Euler convention is the paper's: the quaternion of ξ rotates body vectors
    /// into NED like R(ξ) of eq. (6), so the error is the body-frame rotation from ξ to ξ_d.
    #[test]
    fn the_quaternion_of_xi_is_eq_6() {
        let e = Vector3::new(0.3, -0.2, 1.1);
        let q = UnitQuaternion::from_euler_angles(e.x, e.y, e.z);
        assert!((q.to_rotation_matrix().matrix() - rotation_matrix(e.x, e.y, e.z)).norm() < 1e-12);
    }

    #[test]
    fn a_small_error_about_one_axis_gives_that_axis_rate() {
        let l = AttitudeLoop::px4();
        let w = l.rate_setpoint(&Vector3::zeros(), &Vector3::new(0.01, 0.0, 0.0));
        assert!(
            (w.x - 6.5 * 0.01).abs() < 1e-6 && w.y.abs() < 1e-9 && w.z.abs() < 1e-9,
            "{w}"
        );
        let w = l.rate_setpoint(&Vector3::zeros(), &Vector3::new(0.0, 0.0, -0.02));
        assert!((w.z + 2.8 * 0.02).abs() < 1e-6, "{w}");
        // The error wraps: 179° to −179° is 2°, not 358°.
        let w = l.rate_setpoint(
            &Vector3::new(0.0, 0.0, 179f64.to_radians()),
            &Vector3::new(0.0, 0.0, -179f64.to_radians()),
        );
        // e = 2 sin(θ/2) about z for a turn of θ = 2°.
        assert!(
            (w.z - 2.8 * 2.0 * 1f64.to_radians().sin()).abs() < 1e-12,
            "{w}"
        );
        // Large errors are rate-limited.
        let w = l.rate_setpoint(&Vector3::zeros(), &Vector3::new(1.2, 0.0, 0.0));
        assert!((w.x - 220f64.to_radians()).abs() < 1e-12, "{w}");
    }

    /// Integrated on the rigid body (eq. 2 with ideal motors), a small roll step settles like a
    /// first-order lag of `time_constant_s`: 63 % of the step after about τ.
    #[test]
    fn a_roll_step_settles_with_the_stated_time_constant() {
        let params = Params::default();
        for l in [
            AttitudeLoop::px4(),
            AttitudeLoop::ardupilot(),
            AttitudeLoop::with_time_constant(0.3),
        ] {
            let tau = l.time_constant_s();
            let target = Vector3::new(0.05, 0.0, 0.0);
            let mut x = State::zeros();
            let dt = 1e-4;
            let mut t = 0.0;
            let mut t63 = None;
            while t < 3.0 {
                let m = l.moments(&params, &x, &target);
                // ω̇ = J⁻¹(M − ω × Jω), ξ̇ ≈ ω for small angles (level start).
                let j = params.inertia();
                let w = state::body_rates(&x);
                let wdot = (m - w.cross(&j.component_mul(&w))).component_div(&j);
                for i in 0..3 {
                    x[state::P + i] += wdot[i] * dt;
                    x[state::PHI + i] += x[state::P + i] * dt;
                }
                t += dt;
                if t63.is_none() && x[state::PHI] >= 0.632 * target.x {
                    t63 = Some(t);
                }
            }
            let t63 = t63.unwrap();
            assert!(
                (t63 / tau - 1.0).abs() < 0.15,
                "τ {tau:.3} s, 63 % at {t63:.3} s"
            );
            assert!((x[state::PHI] - target.x).abs() < 1e-4, "{}", x[state::PHI]);
        }
        assert!((AttitudeLoop::with_time_constant(0.3).time_constant_s() - 0.3).abs() < 1e-12);
    }
}
