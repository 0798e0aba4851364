//! Kalman filter for the vehicle's position and velocity relative to the landing pad (paper §5:
//! "A Kalman filter is then implemented in order to improve the estimation of the speed and
//! position of the marker").
//!
//! State `x = [p, v, w]` (8): p the vehicle position relative to the pad origin in NED \[m\],
//! v the vehicle's velocity over the ground (NED) [m/s], and w = [w_N, w_E] the pad's horizontal
//! velocity over the ground [m/s] — the target-motion model of a moving pad (constant velocity
//! plus a white acceleration of PSD q_w). Input: the vehicle's acceleration a = R̂ f_b + g e₃
//! [m/s², NED] from the IMU specific force rotated by the attitude estimate, held constant over
//! a step of length dt (E = [e_N e_E], the pad moves on the ground):
//!
//! ```text
//! p⁺ = p + (v − E w) dt + ½ a dt²,   v⁺ = v + a dt,   w⁺ = w
//! Q  = σ_a² B Bᵀ + q_c [[dt³/3, dt²/2], [dt²/2, dt]] ⊗ I₃   (on p, v)
//!    + q_w [[dt³/3, −dt²/2], [−dt²/2, dt]] ⊗ I₂             (on p_NE, w)
//! B  = [½dt² I; dt I]
//! ```
//!
//! Only the pad-relative velocity v − E w is observed by the vision fixes; v alone is known
//! from the ground alignment (at rest) and the integrated acceleration, so w is estimated with
//! the uncertainty that leaves. With a still pad w stays near zero within its covariance.
//! σ_a is the per-sample noise of the acceleration input (accelerometer noise plus g times the
//! attitude error), q_c a small continuous acceleration PSD for unmodelled effects.
//! Measurements: barometer (z = −h + pad altitude), vision position (z = p + noise). Both are
//! gated on the Mahalanobis distance d² = yᵀ S⁻¹ y against a χ² threshold; gated measurements
//! are counted and not applied. The covariance update uses the Joseph form.
//!
//! # Latency compensation
//!
//! Every step pushes a slot (prior state and covariance at the step's start, the input, the
//! step length, and any measurement applied in it) into a fixed ring buffer allocated at
//! construction. A vision measurement captured at t_m < now is applied by restoring the slot
//! containing t_m, propagating to t_m, updating there, and re-propagating the stored inputs —
//! re-applying the stored barometer and vision updates — up to now. Measurements older than the
//! buffer are rejected and counted. No step allocates.

use nalgebra::{Matrix3, SMatrix, SVector, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{Result, VisionError};

/// Number of filter states: position (3), vehicle velocity (3), pad velocity (2).
pub const STATES: usize = 8;
/// The state vector `[p, v, w]`.
pub type StateVector = SVector<f64, STATES>;
/// A covariance of the state.
pub type StateMatrix = SMatrix<f64, STATES, STATES>;
/// Index of the pad velocity's north component in the state.
const W: usize = 6;

/// Filter tuning.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct KalmanConfig {
    /// Per-sample 1σ noise of the acceleration input [m/s²] (accelerometer noise plus g times
    /// the attitude error).
    pub accel_noise_std: f64,
    /// Continuous acceleration noise PSD for unmodelled effects [m²/s³].
    pub accel_psd: f64,
    /// Barometer 1σ noise \[m\].
    pub baro_std_m: f64,
    /// Altitude of the pad above the barometer's zero \[m\].
    pub pad_altitude_m: f64,
    /// χ² gate for 3-D vision updates (16.27 = 99.9% for 3 degrees of freedom).
    pub vision_gate_chi2: f64,
    /// χ² gate for barometer updates (10.83 = 99.9% for 1 degree of freedom).
    pub baro_gate_chi2: f64,
    /// Ring-buffer length in steps (bounds the latency that can be compensated: 64 steps at
    /// 200 Hz = 320 ms).
    pub history_len: usize,
    /// Initial 1σ position uncertainty per axis \[m\].
    pub initial_position_std_m: f64,
    /// Initial 1σ velocity uncertainty per axis [m/s].
    pub initial_velocity_std_m_s: f64,
    /// Longest accepted prediction step \[s\].
    pub max_step_s: f64,
    /// Prior 1σ of the pad's horizontal velocity per axis [m/s] (the pad may move this fast).
    pub initial_pad_velocity_std_m_s: f64,
    /// Continuous acceleration PSD of the pad's velocity random walk q_w [m²/s³] (a pad that
    /// drives, turns or changes speed).
    pub pad_accel_psd: f64,
}

impl Default for KalmanConfig {
    fn default() -> Self {
        Self {
            accel_noise_std: 0.3,
            accel_psd: 0.02,
            baro_std_m: 0.08,
            pad_altitude_m: 0.0,
            vision_gate_chi2: 16.27,
            baro_gate_chi2: 10.83,
            history_len: 64,
            initial_position_std_m: 10.0,
            initial_velocity_std_m_s: 1.0,
            max_step_s: 0.5,
            initial_pad_velocity_std_m_s: 1.0,
            pad_accel_psd: 0.005,
        }
    }
}

impl KalmanConfig {
    /// Checks ranges.
    pub fn validate(&self) -> Result<()> {
        // Gates may be +∞ (gating off), never NaN or ≤ 0.
        if !(self.vision_gate_chi2 > 0.0 && self.baro_gate_chi2 > 0.0) {
            return Err(VisionError::InvalidConfig(
                "kalman: χ² gates must be positive (∞ = off)".into(),
            ));
        }
        let pos = [
            self.baro_std_m,
            self.initial_position_std_m,
            self.initial_velocity_std_m_s,
            self.max_step_s,
            self.initial_pad_velocity_std_m_s,
        ];
        let nonneg = [self.accel_noise_std, self.accel_psd, self.pad_accel_psd];
        if pos.iter().any(|v| !(v.is_finite() && *v > 0.0))
            || nonneg.iter().any(|v| !(v.is_finite() && *v >= 0.0))
            || !self.pad_altitude_m.is_finite()
        {
            return Err(VisionError::InvalidConfig(
                "kalman: noises, gates and initial uncertainties must be finite and positive"
                    .into(),
            ));
        }
        if self.history_len < 2 || self.history_len > 100_000 {
            return Err(VisionError::InvalidConfig(
                "kalman: history_len must be in 2..=100000".into(),
            ));
        }
        Ok(())
    }
}

/// The map H_r (3 × 8) from the state to the vehicle's velocity relative to the pad, v − E w.
fn relative_velocity_map() -> SMatrix<f64, 3, STATES> {
    let mut h = SMatrix::<f64, 3, STATES>::zeros();
    for i in 0..3 {
        h[(i, i + 3)] = 1.0;
    }
    for i in 0..2 {
        h[(i, W + i)] = -1.0;
    }
    h
}

/// Outcome of a measurement update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum UpdateOutcome {
    /// Applied; `replayed_steps` steps were re-propagated after it (0 = applied now).
    Applied {
        /// Squared Mahalanobis distance of the innovation.
        mahalanobis2: f64,
        /// Steps re-propagated from the measurement time to now.
        replayed_steps: usize,
    },
    /// Rejected by the χ² gate (an outlier).
    Gated {
        /// Squared Mahalanobis distance of the innovation.
        mahalanobis2: f64,
    },
    /// Older than the history buffer (or its step already carries a vision update).
    TooOld,
}

/// Counters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct KalmanStats {
    /// Prediction steps.
    pub predictions: u64,
    /// Vision updates applied.
    pub vision_applied: u64,
    /// Vision updates rejected by the gate.
    pub vision_gated: u64,
    /// Vision updates too old for the buffer.
    pub vision_too_old: u64,
    /// Barometer updates applied.
    pub baro_applied: u64,
    /// Barometer updates rejected by the gate.
    pub baro_gated: u64,
}

#[derive(Debug, Clone, Copy)]
struct VisionMeas {
    /// Offset of the measurement time into the step \[s\].
    tau: f64,
    z: Vector3<f64>,
    var: f64,
}

#[derive(Debug, Clone, Copy)]
struct Slot {
    t: f64,
    x: StateVector,
    p: StateMatrix,
    u: Vector3<f64>,
    dt: f64,
    baro: Option<(f64, f64)>,
    vision: Option<VisionMeas>,
}

/// The filter.
#[derive(Debug, Clone)]
pub struct KalmanFilter {
    cfg: KalmanConfig,
    t: f64,
    x: StateVector,
    p: StateMatrix,
    /// Prior at `t` (before the measurements applied at `t`).
    x_prior: StateVector,
    p_prior: StateMatrix,
    now_baro: Option<(f64, f64)>,
    now_vision: Option<VisionMeas>,
    ring: Vec<Slot>,
    /// Index of the oldest slot and number of slots held.
    head: usize,
    len: usize,
    stats: KalmanStats,
}

impl KalmanFilter {
    /// A filter at time `t0` \[s\] with zero position and velocity and the configured initial
    /// uncertainty.
    pub fn new(cfg: KalmanConfig, t0: f64) -> Result<Self> {
        cfg.validate()?;
        if !t0.is_finite() {
            return Err(VisionError::NonFinite("kalman: start time"));
        }
        let mut p = StateMatrix::zeros();
        let (sp, sv) = (cfg.initial_position_std_m, cfg.initial_velocity_std_m_s);
        for i in 0..3 {
            p[(i, i)] = sp * sp;
            p[(i + 3, i + 3)] = sv * sv;
        }
        for i in 0..2 {
            p[(W + i, W + i)] = cfg.initial_pad_velocity_std_m_s.powi(2);
        }
        let empty = Slot {
            t: t0,
            x: StateVector::zeros(),
            p,
            u: Vector3::zeros(),
            dt: 0.0,
            baro: None,
            vision: None,
        };
        Ok(Self {
            cfg,
            t: t0,
            x: StateVector::zeros(),
            p,
            x_prior: StateVector::zeros(),
            p_prior: p,
            now_baro: None,
            now_vision: None,
            ring: vec![empty; cfg.history_len],
            head: 0,
            len: 0,
            stats: KalmanStats::default(),
        })
    }

    /// Resets the state at time `t` to `position` and vehicle `velocity` with 1σ uncertainties
    /// `position_std` \[m\] and `velocity_std` [m/s] per axis, the pad velocity to its prior
    /// (zero, [`KalmanConfig::initial_pad_velocity_std_m_s`]), and clears the history.
    pub fn reset(
        &mut self,
        t: f64,
        position: &Vector3<f64>,
        velocity: &Vector3<f64>,
        position_std: f64,
        velocity_std: f64,
    ) {
        self.t = t;
        self.x = StateVector::zeros();
        self.x.fixed_rows_mut::<3>(0).copy_from(position);
        self.x.fixed_rows_mut::<3>(3).copy_from(velocity);
        self.p = StateMatrix::zeros();
        for i in 0..3 {
            self.p[(i, i)] = position_std * position_std;
            self.p[(i + 3, i + 3)] = velocity_std * velocity_std;
        }
        for i in 0..2 {
            self.p[(W + i, W + i)] = self.cfg.initial_pad_velocity_std_m_s.powi(2);
        }
        self.x_prior = self.x;
        self.p_prior = self.p;
        self.now_baro = None;
        self.now_vision = None;
        self.head = 0;
        self.len = 0;
    }

    /// Current time \[s\].
    pub fn time(&self) -> f64 {
        self.t
    }

    /// Position relative to the pad, NED \[m\].
    pub fn position(&self) -> Vector3<f64> {
        self.x.fixed_rows::<3>(0).into_owned()
    }

    /// The vehicle's velocity over the ground, NED [m/s].
    pub fn velocity(&self) -> Vector3<f64> {
        self.x.fixed_rows::<3>(3).into_owned()
    }

    /// The pad's velocity over the ground [m/s] (north, east).
    pub fn pad_velocity(&self) -> Vector2<f64> {
        self.x.fixed_rows::<2>(W).into_owned()
    }

    /// The vehicle's velocity relative to the pad, v − E w, NED [m/s].
    pub fn relative_velocity(&self) -> Vector3<f64> {
        relative_velocity_map() * self.x
    }

    /// Covariance of the relative velocity v − E w [m²/s²].
    pub fn relative_velocity_cov(&self) -> Matrix3<f64> {
        let h = relative_velocity_map();
        h * self.p * h.transpose()
    }

    /// Joint covariance of the pad-relative position and velocity [p, v − E w] (6 × 6).
    pub fn relative_cov(&self) -> nalgebra::Matrix6<f64> {
        let mut h = SMatrix::<f64, 6, STATES>::zeros();
        for i in 0..3 {
            h[(i, i)] = 1.0;
        }
        h.fixed_view_mut::<3, STATES>(3, 0)
            .copy_from(&relative_velocity_map());
        h * self.p * h.transpose()
    }

    /// Covariance of the pad velocity [m²/s²].
    pub fn pad_velocity_cov(&self) -> nalgebra::Matrix2<f64> {
        self.p.fixed_view::<2, 2>(W, W).into_owned()
    }

    /// Full covariance of [p, v, w].
    pub fn covariance(&self) -> StateMatrix {
        self.p
    }

    /// The state [p, v, w].
    pub fn state(&self) -> StateVector {
        self.x
    }

    /// Position covariance \[m²\].
    pub fn position_cov(&self) -> Matrix3<f64> {
        self.p.fixed_view::<3, 3>(0, 0).into_owned()
    }

    /// Counters.
    pub fn stats(&self) -> KalmanStats {
        self.stats
    }

    /// The configuration.
    pub fn config(&self) -> &KalmanConfig {
        &self.cfg
    }

    fn propagate(
        cfg: &KalmanConfig,
        x: &mut StateVector,
        p: &mut StateMatrix,
        u: &Vector3<f64>,
        dt: f64,
    ) {
        if dt <= 0.0 {
            return;
        }
        let dt2 = dt * dt;
        let rel = relative_velocity_map() * *x;
        let pos = x.fixed_rows::<3>(0).into_owned();
        let vel = x.fixed_rows::<3>(3).into_owned();
        x.fixed_rows_mut::<3>(0)
            .copy_from(&(pos + rel * dt + u * (0.5 * dt2)));
        x.fixed_rows_mut::<3>(3).copy_from(&(vel + u * dt));
        // P⁺ = F P Fᵀ + Q, F = I + dt (∂p/∂v = I, ∂p/∂w = −E).
        let mut f = StateMatrix::identity();
        for i in 0..3 {
            f[(i, i + 3)] = dt;
        }
        for i in 0..2 {
            f[(i, W + i)] = -dt;
        }
        let mut np = f * *p * f.transpose();
        let s2 = cfg.accel_noise_std * cfg.accel_noise_std;
        let q = cfg.accel_psd;
        let qpp = s2 * dt2 * dt2 / 4.0 + q * dt2 * dt / 3.0;
        let qpv = s2 * dt2 * dt / 2.0 + q * dt2 / 2.0;
        let qvv = s2 * dt2 + q * dt;
        let qw = cfg.pad_accel_psd;
        for i in 0..3 {
            np[(i, i)] += qpp;
            np[(i, i + 3)] += qpv;
            np[(i + 3, i)] += qpv;
            np[(i + 3, i + 3)] += qvv;
        }
        for i in 0..2 {
            np[(i, i)] += qw * dt2 * dt / 3.0;
            np[(i, W + i)] -= qw * dt2 / 2.0;
            np[(W + i, i)] -= qw * dt2 / 2.0;
            np[(W + i, W + i)] += qw * dt;
        }
        *p = np;
    }

    /// Vision update of (x, P) with position measurement z, variance `var` per axis; returns d²
    /// and whether it was applied.
    fn vision_update(
        gate: f64,
        x: &mut StateVector,
        p: &mut StateMatrix,
        z: &Vector3<f64>,
        var: f64,
    ) -> (f64, bool) {
        let y = z - x.fixed_rows::<3>(0);
        let mut s = p.fixed_view::<3, 3>(0, 0).into_owned();
        for i in 0..3 {
            s[(i, i)] += var;
        }
        let Some(chol) = s.cholesky() else {
            return (f64::INFINITY, false);
        };
        let s_inv_y = chol.solve(&y);
        let d2 = y.dot(&s_inv_y);
        if !(d2 <= gate) {
            return (d2, false);
        }
        // K = P Hᵀ S⁻¹ (8×3), with P Hᵀ = first three columns of P.
        let pht: SMatrix<f64, STATES, 3> = p.fixed_view::<STATES, 3>(0, 0).into_owned();
        let k = pht * chol.inverse();
        *x += k * y;
        // Joseph form: (I − KH) P (I − KH)ᵀ + K R Kᵀ.
        let mut ikh = StateMatrix::identity();
        let mut block = ikh.fixed_view_mut::<STATES, 3>(0, 0);
        block -= &k;
        *p = ikh * *p * ikh.transpose() + k * k.transpose() * var;
        (d2, true)
    }

    /// Scalar update of z_down with measurement `zd` and variance `var`.
    fn baro_update(
        gate: f64,
        x: &mut StateVector,
        p: &mut StateMatrix,
        zd: f64,
        var: f64,
    ) -> (f64, bool) {
        let y = zd - x[2];
        let s = p[(2, 2)] + var;
        if !(s > 0.0) {
            return (f64::INFINITY, false);
        }
        let d2 = y * y / s;
        if !(d2 <= gate) {
            return (d2, false);
        }
        let k: StateVector = p.column(2) / s;
        *x += k * y;
        let mut ikh = StateMatrix::identity();
        let mut col = ikh.column_mut(2);
        col -= &k;
        *p = ikh * *p * ikh.transpose() + k * k.transpose() * var;
        (d2, true)
    }

    /// Propagates to time `t` \[s\] with acceleration `accel_ned` [m/s², NED] held over the step.
    pub fn predict(&mut self, t: f64, accel_ned: &Vector3<f64>) -> Result<()> {
        if !(t.is_finite() && accel_ned.iter().all(|v| v.is_finite())) {
            return Err(VisionError::NonFinite("kalman: prediction input"));
        }
        let dt = t - self.t;
        if !(dt > 0.0 && dt <= self.cfg.max_step_s * (1.0 + 1e-9)) {
            return Err(VisionError::Timestamp(format!(
                "kalman: prediction step {dt} s (must be in (0, {}])",
                self.cfg.max_step_s
            )));
        }
        let slot = Slot {
            t: self.t,
            x: self.x_prior,
            p: self.p_prior,
            u: *accel_ned,
            dt,
            baro: self.now_baro.take(),
            vision: self.now_vision.take(),
        };
        let cap = self.ring.len();
        if self.len < cap {
            self.ring[(self.head + self.len) % cap] = slot;
            self.len += 1;
        } else {
            self.ring[self.head] = slot;
            self.head = (self.head + 1) % cap;
        }
        Self::propagate(&self.cfg, &mut self.x, &mut self.p, accel_ned, dt);
        self.t = t;
        self.x_prior = self.x;
        self.p_prior = self.p;
        self.stats.predictions += 1;
        Ok(())
    }

    /// Propagates to time `t` across a gap longer than `max_step_s` in steps of at most
    /// `max_step_s`, holding `accel_ned` (the covariance grows accordingly). A no-op if `t` is
    /// not later than the filter time.
    pub fn coast_to(&mut self, t: f64, accel_ned: &Vector3<f64>) -> Result<()> {
        if !(t.is_finite() && accel_ned.iter().all(|v| v.is_finite())) {
            return Err(VisionError::NonFinite("kalman: coast input"));
        }
        // Bounded: a gap of more than 10⁴ steps is refused rather than looped over.
        let steps = ((t - self.t) / self.cfg.max_step_s).ceil();
        if steps > 1e4 {
            return Err(VisionError::Timestamp(format!(
                "kalman: gap of {} s is too long to coast",
                t - self.t
            )));
        }
        while t - self.t > 1e-12 {
            let next = (self.t + self.cfg.max_step_s).min(t);
            self.predict(next, accel_ned)?;
        }
        Ok(())
    }

    /// Barometer update at the current time with altitude `altitude_m` [m above the baro zero].
    pub fn update_baro(&mut self, altitude_m: f64) -> Result<UpdateOutcome> {
        if !altitude_m.is_finite() {
            return Err(VisionError::NonFinite("kalman: barometer altitude"));
        }
        let zd = -(altitude_m - self.cfg.pad_altitude_m);
        let var = self.cfg.baro_std_m * self.cfg.baro_std_m;
        let (d2, ok) =
            Self::baro_update(self.cfg.baro_gate_chi2, &mut self.x, &mut self.p, zd, var);
        if ok {
            self.stats.baro_applied += 1;
            // Keep the update for replays (one per step; a second one at the same time is
            // applied now but not replayed).
            if self.now_baro.is_none() {
                self.now_baro = Some((zd, var));
            }
            Ok(UpdateOutcome::Applied {
                mahalanobis2: d2,
                replayed_steps: 0,
            })
        } else {
            self.stats.baro_gated += 1;
            Ok(UpdateOutcome::Gated { mahalanobis2: d2 })
        }
    }

    /// Vision position update: `position` [m, NED, relative to the pad] captured at `t_meas`
    /// \[s\] with 1σ noise `std_m` \[m\] per axis. A measurement from the past is applied at its
    /// time and re-propagated to now (see the module docs).
    pub fn update_position(
        &mut self,
        t_meas: f64,
        position: &Vector3<f64>,
        std_m: f64,
    ) -> Result<UpdateOutcome> {
        if !(t_meas.is_finite() && std_m.is_finite() && position.iter().all(|v| v.is_finite())) {
            return Err(VisionError::NonFinite("kalman: vision measurement"));
        }
        if !(std_m > 0.0) {
            return Err(VisionError::InvalidConfig(
                "kalman: vision std must be positive".into(),
            ));
        }
        let var = std_m * std_m;
        let gate = self.cfg.vision_gate_chi2;
        if t_meas >= self.t - 1e-9 {
            let (d2, ok) = Self::vision_update(gate, &mut self.x, &mut self.p, position, var);
            if !ok {
                self.stats.vision_gated += 1;
                return Ok(UpdateOutcome::Gated { mahalanobis2: d2 });
            }
            self.stats.vision_applied += 1;
            // Kept for replays (one per step; a second one in the same step is not replayed).
            if self.now_vision.is_none() {
                self.now_vision = Some(VisionMeas {
                    tau: 0.0,
                    z: *position,
                    var,
                });
            }
            return Ok(UpdateOutcome::Applied {
                mahalanobis2: d2,
                replayed_steps: 0,
            });
        }
        // Find the slot holding t_meas.
        let cap = self.ring.len();
        let found = (0..self.len).rev().find(|&i| {
            let s = &self.ring[(self.head + i) % cap];
            s.t <= t_meas && t_meas < s.t + s.dt
        });
        let Some(i0) = found else {
            self.stats.vision_too_old += 1;
            return Ok(UpdateOutcome::TooOld);
        };
        let k0 = (self.head + i0) % cap;
        if self.ring[k0].vision.is_some() {
            self.stats.vision_too_old += 1;
            return Ok(UpdateOutcome::TooOld);
        }
        // Replay from slot i0.
        let s0 = self.ring[k0];
        let (mut x, mut p) = (s0.x, s0.p);
        if let Some((zd, bv)) = s0.baro {
            Self::baro_update(f64::INFINITY, &mut x, &mut p, zd, bv);
        }
        let tau = t_meas - s0.t;
        Self::propagate(&self.cfg, &mut x, &mut p, &s0.u, tau);
        let (d2, ok) = Self::vision_update(gate, &mut x, &mut p, position, var);
        if !ok {
            self.stats.vision_gated += 1;
            return Ok(UpdateOutcome::Gated { mahalanobis2: d2 });
        }
        self.ring[k0].vision = Some(VisionMeas {
            tau,
            z: *position,
            var,
        });
        Self::propagate(&self.cfg, &mut x, &mut p, &s0.u, s0.dt - tau);
        for i in (i0 + 1)..self.len {
            let k = (self.head + i) % cap;
            self.ring[k].x = x;
            self.ring[k].p = p;
            let s = self.ring[k];
            Self::replay_slot(&self.cfg, &mut x, &mut p, &s);
        }
        self.x_prior = x;
        self.p_prior = p;
        if let Some((zd, bv)) = self.now_baro {
            Self::baro_update(f64::INFINITY, &mut x, &mut p, zd, bv);
        }
        if let Some(v) = self.now_vision {
            Self::vision_update(f64::INFINITY, &mut x, &mut p, &v.z, v.var);
        }
        self.x = x;
        self.p = p;
        self.stats.vision_applied += 1;
        Ok(UpdateOutcome::Applied {
            mahalanobis2: d2,
            replayed_steps: self.len - i0,
        })
    }

    /// Re-applies one stored step (its measurements, then its propagation) to (x, P).
    fn replay_slot(cfg: &KalmanConfig, x: &mut StateVector, p: &mut StateMatrix, s: &Slot) {
        if let Some((zd, bv)) = s.baro {
            Self::baro_update(f64::INFINITY, x, p, zd, bv);
        }
        if let Some(v) = s.vision {
            Self::propagate(cfg, x, p, &s.u, v.tau);
            Self::vision_update(f64::INFINITY, x, p, &v.z, v.var);
            Self::propagate(cfg, x, p, &s.u, s.dt - v.tau);
        } else {
            Self::propagate(cfg, x, p, &s.u, s.dt);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use quadd_dynamics::sensors::Rng;

    /// Wilson–Hilferty approximation of the χ²(k) quantile for the standard-normal quantile z.
    fn chi2_quantile(k: f64, z: f64) -> f64 {
        let a = 2.0 / (9.0 * k);
        k * (1.0 - a + z * a.sqrt()).powi(3)
    }

    /// Truth driven by a random piecewise-constant acceleration over a pad moving at a constant
    /// velocity drawn from the filter's prior; the filter gets that acceleration plus white
    /// noise of the configured σ, vision (pad-relative position) at 30 Hz and baro at 50 Hz.
    /// The NEES of all eight states, averaged over the runs, must sit in its 95 % band.
    #[test]
    fn nees_is_consistent() {
        let cfg = KalmanConfig {
            accel_noise_std: 0.3,
            accel_psd: 0.0,
            pad_accel_psd: 0.0,
            baro_std_m: 0.08,
            initial_position_std_m: 0.5,
            initial_velocity_std_m_s: 0.3,
            initial_pad_velocity_std_m_s: 0.5,
            vision_gate_chi2: f64::INFINITY,
            baro_gate_chi2: f64::INFINITY,
            ..KalmanConfig::default()
        };
        let runs = 40;
        let steps = 2000; // 10 s at 200 Hz
        let dt = 0.005;
        let vision_std = 0.02;
        let n = STATES as f64;
        let mut nees_sum = vec![0.0; steps];
        for run in 0..runs {
            let mut rng = Rng::stream(1234, run);
            let mut kf = KalmanFilter::new(cfg, 0.0).expect("filter");
            let mut p = Vector3::new(rng.gaussian(), rng.gaussian(), rng.gaussian()) * 0.5;
            let mut v = Vector3::new(rng.gaussian(), rng.gaussian(), rng.gaussian()) * 0.3;
            let w = Vector2::new(rng.gaussian(), rng.gaussian()) * 0.5;
            let w3 = Vector3::new(w.x, w.y, 0.0);
            let mut a = Vector3::zeros();
            for (k, nees_k) in nees_sum.iter_mut().enumerate() {
                if k % 100 == 0 {
                    a = rng.gaussian3(0.5);
                }
                let t1 = (k + 1) as f64 * dt;
                let meas_a = a + rng.gaussian3(cfg.accel_noise_std);
                kf.predict(t1, &meas_a).expect("predict");
                p += (v - w3) * dt + a * (0.5 * dt * dt);
                v += a * dt;
                if (k + 1) % 4 == 0 {
                    let h = -p.z + cfg.baro_std_m * rng.gaussian();
                    kf.update_baro(h).expect("baro");
                }
                if (k + 1) % 7 == 0 {
                    let z = p + rng.gaussian3(vision_std);
                    kf.update_position(t1, &z, vision_std).expect("vision");
                }
                let mut e = StateVector::zeros();
                e.fixed_rows_mut::<3>(0).copy_from(&(p - kf.position()));
                e.fixed_rows_mut::<3>(3).copy_from(&(v - kf.velocity()));
                e.fixed_rows_mut::<2>(W).copy_from(&(w - kf.pad_velocity()));
                let pinv = kf.covariance().try_inverse().expect("P invertible");
                *nees_k += (e.transpose() * pinv * e)[(0, 0)];
            }
        }
        let m = runs as f64;
        let lo = chi2_quantile(n * m, -1.96) / m;
        let hi = chi2_quantile(n * m, 1.96) / m;
        let inside = nees_sum
            .iter()
            .filter(|&&s| (lo..=hi).contains(&(s / m)))
            .count();
        let mean = nees_sum.iter().sum::<f64>() / (m * steps as f64);
        let frac = inside as f64 / steps as f64;
        eprintln!(
            "NEES: {:.1}% of steps inside [{lo:.2}, {hi:.2}], mean {mean:.3}",
            100.0 * frac
        );
        assert!(
            frac >= 0.9,
            "run-averaged NEES inside [{lo:.2}, {hi:.2}] only {:.1}% of the time (mean {mean:.2})",
            100.0 * frac
        );
        assert!(
            (mean - n).abs() < 0.5,
            "time-averaged NEES {mean:.2} (expected {n})"
        );
    }

    /// A pad driving at 0.5 m/s north under a hovering vehicle: the relative velocity and the
    /// pad velocity are found from the vision fixes alone (the vehicle's own velocity is
    /// known to be zero from the start).
    #[test]
    fn a_moving_pad_is_tracked_and_its_velocity_estimated() {
        let cfg = KalmanConfig::default();
        let mut kf = KalmanFilter::new(cfg, 0.0).expect("filter");
        kf.reset(
            0.0,
            &Vector3::new(0.5, 0.0, -1.5),
            &Vector3::zeros(),
            1.0,
            0.02,
        );
        let mut rng = Rng::new(7);
        let dt = 0.005;
        for k in 0..1200 {
            let t1 = f64::from(k + 1) * dt;
            kf.predict(t1, &rng.gaussian3(0.05)).expect("predict");
            if (k + 1) % 7 == 0 {
                // Vehicle at rest; pad at 0.5 t north: relative position (0.5 − 0.5 t, 0, −1.5).
                let z = Vector3::new(0.5 - 0.5 * t1, 0.0, -1.5) + rng.gaussian3(0.005);
                kf.update_position(t1, &z, 0.005).expect("vision");
            }
        }
        let w = kf.pad_velocity();
        let rel = kf.relative_velocity();
        let s = kf.relative_velocity_cov();
        let sw = kf.pad_velocity_cov();
        // Within 3σ of the truth, and σ small enough to land on.
        assert!(
            (rel.x + 0.5).abs() < 3.0 * s[(0, 0)].sqrt(),
            "relative {rel}, {s}"
        );
        assert!(rel.y.abs() < 3.0 * s[(1, 1)].sqrt(), "relative {rel}, {s}");
        assert!((w.x - 0.5).abs() < 3.0 * sw[(0, 0)].sqrt(), "pad {w}, {sw}");
        assert!(w.y.abs() < 3.0 * sw[(1, 1)].sqrt(), "pad {w}, {sw}");
        assert!((w.x - 0.5).abs() < 0.1, "pad velocity {w}");
        assert!(
            s[(0, 0)].sqrt() < 0.08,
            "relative velocity σ {}",
            s[(0, 0)].sqrt()
        );
    }

    /// GIVEN a hovering vehicle that glimpses a pad driving east at 1 m/s 0.9 m to its side —
    /// 0.5 s of fixes at 30 Hz (σ 2 cm), as at the edge of the view — WHEN the pad is then out
    /// of view for 1 s; THEN the filter's prediction of where the pad is relative to the vehicle
    /// is within 3σ of its own covariance and within 15 cm (a still-pad model would be 1 m off),
    /// which is what the mission follows after a loss.
    #[test]
    fn a_1_m_s_pad_glimpsed_for_half_a_second_is_predicted_through_a_second_out_of_view() {
        let cfg = KalmanConfig::default();
        let mut kf = KalmanFilter::new(cfg, 0.0).expect("filter");
        // Relative position of the vehicle to the pad: (−0.9, 1.5 − t, −2.5) (pad at 1 m/s
        // east, 1.5 m west of the vehicle at t = 0); the vehicle's own velocity is known.
        let truth = |t: f64| Vector3::new(-0.9, 1.5 - t, -2.5);
        kf.reset(
            0.0,
            &Vector3::new(0.0, 0.0, -2.5),
            &Vector3::zeros(),
            3.0,
            0.05,
        );
        let mut rng = Rng::new(26);
        let dt = 0.005;
        let std = 0.02;
        for k in 0..300 {
            let t1 = f64::from(k + 1) * dt;
            kf.predict(t1, &rng.gaussian3(0.05)).expect("predict");
            if k < 100 && (k + 1) % 7 == 0 {
                let z = truth(t1) + rng.gaussian3(std);
                kf.update_position(t1, &z, std).expect("vision");
            }
        }
        let e = kf.position() - truth(1.5);
        let pc = kf.position_cov();
        eprintln!(
            "after 1 s out of view: error ({:.3}, {:.3}) m, σ ({:.3}, {:.3}) m, pad velocity {:.3?}",
            e.x,
            e.y,
            pc[(0, 0)].sqrt(),
            pc[(1, 1)].sqrt(),
            kf.pad_velocity()
        );
        for i in 0..2 {
            assert!(
                e[i].abs() < 3.0 * pc[(i, i)].sqrt(),
                "axis {i}: error {e}, σ {}",
                pc[(i, i)].sqrt()
            );
        }
        assert!(e.xy().norm() < 0.15, "predicted position error {e} m");
        let w = kf.pad_velocity();
        assert!(
            (w.y - 1.0).abs() < 0.15 && w.x.abs() < 0.15,
            "pad velocity {w}"
        );
    }

    /// Constant-velocity flight; vision frames captured every 33 ms but delivered 100 ms late.
    #[test]
    fn latency_compensation_beats_applying_late_measurements_as_current() {
        let cfg = KalmanConfig {
            accel_noise_std: 0.1,
            ..KalmanConfig::default()
        };
        let dt = 0.005;
        let delay_steps = 20;
        let mut rng = Rng::new(99);
        let mut comp = KalmanFilter::new(cfg, 0.0).expect("filter");
        let mut naive = comp.clone();
        let vision_std = 0.01;
        let mut history: Vec<(f64, Vector3<f64>)> = Vec::new();
        let (mut se_comp, mut se_naive, mut n) = (0.0, 0.0, 0);
        let mut replays = 0;
        for k in 0..1200 {
            let t1 = f64::from(k + 1) * dt;
            // Truth: circle of radius 1 m at 1 rad/s (1 m/s, centripetal 1 m/s²).
            let truth = |t: f64| Vector3::new(t.cos(), t.sin(), -1.5);
            let acc = |t: f64| Vector3::new(-t.cos(), -t.sin(), 0.0);
            let a = acc(t1 - 0.5 * dt) + rng.gaussian3(cfg.accel_noise_std);
            comp.predict(t1, &a).expect("predict");
            naive.predict(t1, &a).expect("predict");
            if (k + 1) % 7 == 0 {
                history.push((t1, truth(t1) + rng.gaussian3(vision_std)));
            }
            // Deliver measurements captured delay_steps ago.
            while let Some(&(tm, z)) = history.first() {
                if tm <= t1 - f64::from(delay_steps) * dt + 1e-9 {
                    history.remove(0);
                    if let UpdateOutcome::Applied { replayed_steps, .. } =
                        comp.update_position(tm, &z, vision_std).expect("update")
                    {
                        replays += usize::from(replayed_steps > 0);
                    }
                    naive.update_position(t1, &z, vision_std).expect("update");
                } else {
                    break;
                }
            }
            if k > 200 {
                se_comp += (comp.position() - truth(t1)).norm_squared();
                se_naive += (naive.position() - truth(t1)).norm_squared();
                n += 1;
            }
        }
        let rms_comp = (se_comp / f64::from(n)).sqrt();
        let rms_naive = (se_naive / f64::from(n)).sqrt();
        eprintln!("latency 100 ms: compensated RMS {rms_comp:.4} m, naive RMS {rms_naive:.4} m");
        assert!(
            replays > 100,
            "measurements must have been replayed ({replays})"
        );
        assert!(
            rms_comp < 0.5 * rms_naive,
            "compensated {rms_comp:.4} m vs naive {rms_naive:.4} m"
        );
        assert!(rms_comp < 0.02, "compensated RMS {rms_comp:.4} m");
        assert_eq!(comp.stats().vision_too_old, 0);
    }

    #[test]
    fn outliers_are_gated_and_counted() {
        let mut kf = KalmanFilter::new(KalmanConfig::default(), 0.0).expect("filter");
        for k in 0..400 {
            let t = f64::from(k + 1) * 0.005;
            kf.predict(t, &Vector3::zeros()).expect("predict");
            if k % 7 == 0 {
                kf.update_position(t, &Vector3::new(0.0, 0.0, -1.0), 0.01)
                    .expect("update");
            }
        }
        let before = kf.position();
        let out = kf
            .update_position(2.0, &Vector3::new(1.0, 0.0, -1.0), 0.01)
            .expect("update");
        assert!(matches!(out, UpdateOutcome::Gated { .. }), "{out:?}");
        assert_eq!(kf.position(), before);
        assert_eq!(kf.stats().vision_gated, 1);
        let out = kf.update_baro(30.0).expect("baro");
        assert!(matches!(out, UpdateOutcome::Gated { .. }));
        assert_eq!(kf.stats().baro_gated, 1);
        // Too old for the 64-step buffer.
        assert_eq!(
            kf.update_position(0.5, &Vector3::new(0.0, 0.0, -1.0), 0.01)
                .expect("update"),
            UpdateOutcome::TooOld
        );
        assert_eq!(kf.stats().vision_too_old, 1);
    }

    #[test]
    fn non_finite_inputs_are_errors() {
        let mut kf = KalmanFilter::new(KalmanConfig::default(), 0.0).expect("filter");
        assert!(
            kf.predict(0.005, &Vector3::new(f64::NAN, 0.0, 0.0))
                .is_err()
        );
        assert!(kf.predict(0.0, &Vector3::zeros()).is_err(), "zero step");
        assert!(kf.update_baro(f64::INFINITY).is_err());
        assert!(
            kf.update_position(0.0, &Vector3::new(0.0, f64::NAN, 0.0), 0.01)
                .is_err()
        );
        assert!(kf.position().iter().all(|v| v.is_finite()));
        assert_eq!(kf.stats().predictions, 0);
    }
}
