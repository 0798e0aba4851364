//! Mahony explicit complementary filter on SO(3) (Mahony, Hamel & Pflimlin, "Nonlinear
//! complementary filters on the special orthogonal group", IEEE TAC 2008, §V "explicit
//! complementary filter with bias correction"), as the paper's §5 uses (Mahony 2005).
//!
//! With R̂ the estimated rotation body → NED (eq. 6), gyro Ω_y, and vector measurements v_i in
//! body axes whose NED directions v₀ᵢ are known:
//!
//! ```text
//! ω_mes = Σ k_i v_i × v̂_i,        v̂_i = R̂ᵀ v₀ᵢ
//! R̂̇   = R̂ [Ω_y − b̂ + k_P ω_mes]×
//! b̂̇   = −k_I ω_mes
//! ```
//!
//! The accelerometer gives the "up" direction: at rest or in hover its specific force is
//! f_b = Rᵀ(a − g e₃) ≈ Rᵀ(−g e₃), so v_a = f/|f| is the body-axes image of v₀ = −e₃ (up in
//! NED). It is used only while |f| is within [`MahonyConfig::accel_gate`] of g, so strong
//! manoeuvres do not tilt the estimate.
//! The magnetometer corrects heading only (as in PX4's `attitude_estimator_q`): the heading
//! error of R̂ m_b against the field's declination is fed back about the NED down axis, so a
//! disturbed field cannot tilt roll and pitch.
//!
//! Error dynamics: to first order the attitude error θ obeys θ̈ + k_P θ̇ + k_I θ = 0 per
//! observed axis, so the defaults k_P = 2.5 s⁻¹, k_I = 0.3 s⁻² give poles at −2.37 and
//! −0.127 s⁻¹: a 30° error falls below 1° in ≈ 1.5 s and a gyro bias is learnt with an ≈ 8 s
//! time constant. Bias integration pauses while the correction is large (> `bias_gate_rad`),
//! so a large initial error is not integrated into the bias.

use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use quadd_dynamics::kinematics::{euler_from_rotation, wrap_angle};
use quadd_dynamics::sensors::ImuSample;

use crate::error::{Result, VisionError};

/// Filter gains and gates.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MahonyConfig {
    /// Proportional gain k_P [1/s] on the accelerometer direction error.
    pub kp: f64,
    /// Integral (bias) gain k_I [1/s²].
    pub ki: f64,
    /// Gain on the magnetometer heading error [1/s] (0 = gyro-only heading).
    pub k_mag: f64,
    /// Use the accelerometer only while | |f| − g | ≤ `accel_gate` · g.
    pub accel_gate: f64,
    /// Pause bias integration while |ω_mes| exceeds this \[rad\] (large transient errors).
    pub bias_gate_rad: f64,
    /// Largest bias estimate per axis [rad/s].
    pub max_bias_rad_s: f64,
    /// Gravity g [m/s²].
    pub gravity: f64,
    /// Earth magnetic field in NED \[gauss\] (only its horizontal direction is used).
    pub mag_field_ned_gauss: [f64; 3],
}

impl Default for MahonyConfig {
    fn default() -> Self {
        Self {
            kp: 2.5,
            ki: 0.3,
            k_mag: 2.5,
            accel_gate: 0.15,
            bias_gate_rad: 0.1,
            max_bias_rad_s: 0.2,
            gravity: 9.81,
            mag_field_ned_gauss: [0.35, 0.0, 0.35],
        }
    }
}

impl MahonyConfig {
    /// Checks ranges.
    pub fn validate(&self) -> Result<()> {
        let v = [
            self.kp,
            self.ki,
            self.k_mag,
            self.accel_gate,
            self.bias_gate_rad,
            self.max_bias_rad_s,
            self.gravity,
        ];
        if v.iter().any(|x| !x.is_finite() || *x < 0.0) {
            return Err(VisionError::InvalidConfig(
                "mahony: gains and gates must be finite and non-negative".into(),
            ));
        }
        let [n, e, _] = self.mag_field_ned_gauss;
        if self.k_mag > 0.0 && !(n.hypot(e) > 1e-6) {
            return Err(VisionError::InvalidConfig(
                "mahony: the magnetic field needs a horizontal component for heading".into(),
            ));
        }
        Ok(())
    }
}

/// The filter state.
#[derive(Debug, Clone)]
pub struct Mahony {
    cfg: MahonyConfig,
    q: UnitQuaternion<f64>,
    bias: Vector3<f64>,
    declination: f64,
    last_t: Option<f64>,
    rate: Vector3<f64>,
}

impl Mahony {
    /// A filter at identity attitude and zero bias.
    pub fn new(cfg: MahonyConfig) -> Result<Self> {
        cfg.validate()?;
        let [n, e, _] = cfg.mag_field_ned_gauss;
        Ok(Self {
            cfg,
            q: UnitQuaternion::identity(),
            bias: Vector3::zeros(),
            declination: e.atan2(n),
            last_t: None,
            rate: Vector3::zeros(),
        })
    }

    /// Sets the attitude estimate (body → NED).
    pub fn set_attitude(&mut self, r_nb: &Matrix3<f64>) {
        self.q = UnitQuaternion::from_matrix(r_nb);
    }

    /// Sets the bias estimate [rad/s].
    pub fn set_bias(&mut self, bias: Vector3<f64>) {
        self.bias = bias;
    }

    /// Initializes roll and pitch from the accelerometer and heading from the magnetometer of
    /// one sample (for start-up at rest). Returns false (and changes nothing) if the sample is
    /// not finite or the specific force is far from g.
    pub fn initialize(&mut self, s: &ImuSample) -> bool {
        let f = s.accel;
        let g = self.cfg.gravity;
        if !f.iter().chain(s.mag.iter()).all(|v| v.is_finite()) || (f.norm() - g).abs() > 0.3 * g {
            return false;
        }
        // f_b ≈ −g Rᵀ e₃: roll and pitch of eq. (6).
        let phi = (-f.y).atan2(-f.z);
        let theta = f.x.atan2(f.y.hypot(f.z));
        let level = UnitQuaternion::from_euler_angles(phi, theta, 0.0);
        let m_level = level * s.mag;
        let psi = if self.cfg.k_mag > 0.0 && m_level.xy().norm() > 1e-9 {
            wrap_angle(self.declination - m_level.y.atan2(m_level.x))
        } else {
            0.0
        };
        self.q = UnitQuaternion::from_euler_angles(phi, theta, psi);
        self.last_t = Some(s.t);
        true
    }

    /// One filter step with sample `s`; the interval is the time since the previous sample
    /// (the first sample only sets the clock). Non-finite samples and non-increasing or
    /// implausible (> 0.5 s) intervals are rejected with an error and leave the state unchanged.
    pub fn update(&mut self, s: &ImuSample) -> Result<()> {
        if !(s.t.is_finite()
            && s.gyro
                .iter()
                .chain(s.accel.iter())
                .chain(s.mag.iter())
                .all(|v| v.is_finite()))
        {
            return Err(VisionError::NonFinite("IMU sample"));
        }
        let Some(t0) = self.last_t else {
            self.last_t = Some(s.t);
            self.rate = s.gyro - self.bias;
            return Ok(());
        };
        let dt = s.t - t0;
        if !(dt > 0.0 && dt <= 0.5) {
            return Err(VisionError::Timestamp(format!(
                "mahony: IMU interval {dt} s (samples must advance by at most 0.5 s)"
            )));
        }
        self.step(s, dt);
        self.last_t = Some(s.t);
        Ok(())
    }

    /// Restarts the clock at sample `s` without integrating (after a gap in the IMU stream the
    /// missing rotation is unknown; the accelerometer and magnetometer corrections then pull
    /// the attitude back). Non-finite samples are refused.
    pub fn resync(&mut self, s: &ImuSample) -> Result<()> {
        if !(s.t.is_finite() && s.gyro.iter().all(|v| v.is_finite())) {
            return Err(VisionError::NonFinite("IMU sample"));
        }
        self.last_t = Some(s.t);
        self.rate = s.gyro - self.bias;
        Ok(())
    }

    /// The filter step proper for a finite sample and interval `dt` \[s\].
    pub fn step(&mut self, s: &ImuSample, dt: f64) {
        let c = &self.cfg;
        let r = self.q.to_rotation_matrix();
        let mut w_mes = Vector3::zeros();
        let fn_ = s.accel.norm();
        if c.kp > 0.0 && fn_ > 1e-6 && (fn_ - c.gravity).abs() <= c.accel_gate * c.gravity {
            // Measured "up" in body axes: f/|f| ≈ Rᵀ(−e₃).
            let v = s.accel / fn_;
            let v_hat = r.inverse_transform_vector(&Vector3::new(0.0, 0.0, -1.0));
            w_mes += v.cross(&v_hat);
        }
        let mut w_mag = Vector3::zeros();
        if c.k_mag > 0.0 {
            let m_ned = r * s.mag;
            if m_ned.xy().norm() > 1e-9 {
                let err = wrap_angle(m_ned.y.atan2(m_ned.x) - self.declination);
                w_mag = r.inverse_transform_vector(&Vector3::new(0.0, 0.0, -err));
            }
        }
        let k_ratio = if c.kp > 0.0 { c.k_mag / c.kp } else { 0.0 };
        let w_err = w_mes + w_mag * k_ratio;
        if c.ki > 0.0 && w_err.norm() < c.bias_gate_rad {
            self.bias -= c.ki * w_err * dt;
            let m = c.max_bias_rad_s;
            self.bias = self.bias.map(|b| b.clamp(-m, m));
        }
        let omega = s.gyro - self.bias;
        self.rate = omega;
        let corr = omega + c.kp * w_mes + c.k_mag * w_mag;
        self.q *= UnitQuaternion::from_scaled_axis(corr * dt);
        // Keep the quaternion unit (from_scaled_axis is unit; renormalize against drift).
        self.q.renormalize_fast();
    }

    /// The attitude estimate, body → NED.
    pub fn rotation(&self) -> Matrix3<f64> {
        self.q.to_rotation_matrix().into_inner()
    }

    /// The attitude estimate as a unit quaternion (Hamilton, body → NED).
    pub fn quaternion(&self) -> UnitQuaternion<f64> {
        self.q
    }

    /// Euler angles [φ, θ, ψ] in the paper's eq. (6) convention \[rad\]; errors at the pitch
    /// singularity.
    pub fn euler(&self) -> Result<Vector3<f64>> {
        euler_from_rotation(&self.rotation()).map_err(|_| {
            VisionError::InvalidConfig(
                "mahony: attitude at the Euler singularity (|θ| ≈ π/2)".into(),
            )
        })
    }

    /// The gyro bias estimate [rad/s, body].
    pub fn bias(&self) -> Vector3<f64> {
        self.bias
    }

    /// Bias-corrected body rates of the last sample [rad/s, body FRD].
    pub fn rate(&self) -> Vector3<f64> {
        self.rate
    }

    /// Time of the last sample accepted \[s\].
    pub fn last_time(&self) -> Option<f64> {
        self.last_t
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use quadd_dynamics::kinematics::rotation_matrix;
    use quadd_dynamics::sensors::{Imu, ImuConfig};
    use quadd_dynamics::state::{self, State};

    /// Angle of the rotation between two attitudes \[rad\].
    fn angle(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
        let c = ((a.transpose() * b).trace() - 1.0) / 2.0;
        c.clamp(-1.0, 1.0).acos()
    }

    /// A true motion with closed-form attitude: constant body rate ω about a fixed body axis
    /// from R₀, so R(t) = R₀ exp(t [ω]×).
    fn truth(t: f64, r0: &Matrix3<f64>, w: &Vector3<f64>) -> Matrix3<f64> {
        r0 * nalgebra::Rotation3::from_scaled_axis(w * t).into_inner()
    }

    fn state_of(r: &Matrix3<f64>, w: &Vector3<f64>) -> State {
        let e = euler_from_rotation(r).expect("no singularity");
        let mut x = State::zeros();
        x[state::PHI] = e.x;
        x[state::THETA] = e.y;
        x[state::PSI] = e.z;
        x[state::P] = w.x;
        x[state::Q] = w.y;
        x[state::R] = w.z;
        x
    }

    #[test]
    fn converges_from_a_30_degree_error_within_2_s() {
        let dt = 0.005;
        let r0 = rotation_matrix(0.1, -0.05, 0.4);
        let w = Vector3::new(0.0, 0.0, 0.2);
        let mut imu = Imu::new(ImuConfig::default(), 4);
        for axis in [
            Vector3::x(),
            Vector3::y(),
            Vector3::z(),
            Vector3::new(1.0, 1.0, 1.0),
        ] {
            let mut f = Mahony::new(MahonyConfig::default()).expect("filter");
            // 30° off about `axis`.
            let err = nalgebra::Rotation3::from_scaled_axis(
                axis.try_normalize(1e-12).expect("non-zero axis") * 30f64.to_radians(),
            )
            .into_inner();
            f.set_attitude(&(r0 * err));
            assert!((angle(&f.rotation(), &r0).to_degrees() - 30.0).abs() < 1e-6);
            let mut e_end = 0.0;
            for k in 0..=400 {
                let t = f64::from(k) * dt;
                let r = truth(t, &r0, &w);
                let s = imu.sample(t, &state_of(&r, &w), &Vector3::new(0.0, 0.0, -9.81), dt);
                f.update(&s).expect("finite");
                e_end = angle(&f.rotation(), &r).to_degrees();
            }
            assert!(e_end < 1.0, "axis {axis:?}: error after 2 s = {e_end}°");
        }
    }

    #[test]
    fn learns_the_gyro_bias_within_30_s() {
        let dt = 0.005;
        let cfg = ImuConfig {
            gyro_initial_bias_std: 0.0,
            gyro_bias_random_walk: 0.0,
            ..ImuConfig::default()
        };
        let mut imu = Imu::new(cfg, 8);
        // A typical MEMS turn-on bias (≈ 1.1–1.4 °/s). The estimate's noise from the default
        // magnetometer (5 mG) is ≈ 6e-4 rad/s (1σ) on the heading axis, so 10% of 0.02 is ≈ 3σ.
        let bias = Vector3::new(0.02, -0.025, 0.02);
        let r0 = rotation_matrix(0.05, 0.08, -0.3);
        // A slow coning motion so every axis is exercised.
        let w = Vector3::new(0.05, -0.04, 0.1);
        let mut f = Mahony::new(MahonyConfig::default()).expect("filter");
        f.set_attitude(&r0);
        for k in 0..=6000 {
            let t = f64::from(k) * dt;
            let r = truth(t, &r0, &w);
            let mut s = imu.sample(t, &state_of(&r, &w), &Vector3::new(0.0, 0.0, -9.81), dt);
            s.gyro += bias;
            f.update(&s).expect("finite");
        }
        let b = f.bias();
        for i in 0..3 {
            assert!(
                (b[i] - bias[i]).abs() <= 0.1 * bias[i].abs(),
                "axis {i}: {} vs {}",
                b[i],
                bias[i]
            );
        }
        // And with the bias learnt the attitude is accurate to the accelerometer's own bias
        // (drawn with σ = 0.05 m/s², i.e. ≈ 0.3° of tilt per axis, which no attitude filter
        // can observe).
        let r = truth(30.0, &r0, &w);
        let e = angle(&f.rotation(), &r).to_degrees();
        assert!(e < 1.0, "attitude error {e}°");
    }

    #[test]
    fn initialize_recovers_a_static_attitude() {
        let mut imu = Imu::new(ImuConfig::ideal(), 1);
        let r = rotation_matrix(0.2, -0.3, 1.1);
        let s = imu.sample(
            0.0,
            &state_of(&r, &Vector3::zeros()),
            &Vector3::new(0.0, 0.0, -9.81),
            0.005,
        );
        let mut f = Mahony::new(MahonyConfig::default()).expect("filter");
        assert!(f.initialize(&s));
        assert!(
            angle(&f.rotation(), &r) < 1e-9,
            "{}",
            angle(&f.rotation(), &r)
        );
        let e = f.euler().expect("euler");
        assert!((e - Vector3::new(0.2, -0.3, 1.1)).norm() < 1e-9);
    }

    #[test]
    fn nan_samples_are_rejected_without_changing_state() {
        let mut f = Mahony::new(MahonyConfig::default()).expect("filter");
        let good = ImuSample {
            t: 0.0,
            gyro: Vector3::zeros(),
            accel: Vector3::new(0.0, 0.0, -9.81),
            mag: Vector3::new(0.35, 0.0, 0.35),
        };
        f.update(&good).expect("ok");
        let before = f.quaternion();
        let mut bad = good;
        bad.t = 0.005;
        bad.gyro.x = f64::NAN;
        assert!(matches!(f.update(&bad), Err(VisionError::NonFinite(_))));
        assert_eq!(f.quaternion(), before);
        assert!(f.quaternion().coords.iter().all(|v| v.is_finite()));
        let mut back = good;
        back.t = -1.0;
        assert!(f.update(&back).is_err(), "time going backwards");
    }
}
