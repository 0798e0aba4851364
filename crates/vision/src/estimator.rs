//! The 200 Hz state estimator: Mahony attitude ([`crate::mahony`]) + marker-relative Kalman
//! filter ([`crate::kalman`]) → the pinned 12-state `[x, y, z, vx, vy, vz, phi, theta, psi, p,
//! q, r]` (docs/README.md) the two-mode controller consumes.
//!
//! Frames: position and velocity are the vehicle's relative to the landing pad, in NED axes
//! with the origin at the pad's origin — x, y, z = vehicle position relative to the pad, vx,
//! vy, vz = its velocity relative to the (possibly moving) pad, so the controller's set-point
//! for landing is x = y = 0 with zero velocity, and the set-point moves with the pad (for a
//! linear law this is the velocity feed-forward of the estimated pad velocity). Euler angles
//! are the Mahony estimate in the eq. (6) convention; body rates are the bias-corrected gyro
//! (FRD). The pad's own velocity over the ground and its heading in NED are estimated too
//! ([`Estimate::pad_velocity_ne_m_s`], [`Estimate::pad_heading_rad`]): the heading by a scalar
//! Kalman filter on the heading fixes of [`crate::pad::pad_heading_ned`] (a random walk of PSD
//! [`EstimatorConfig::pad_heading_rate_psd`] for a turning pad), which also turns the pad
//! layout's marker offsets into NED before the marker fixes enter the position filter.
//!
//! Data flow per IMU sample (typically 200 Hz): Mahony step → a = R̂ f + g e₃ → Kalman predict.
//! Barometer samples update the altitude. Marker observations carry their capture time; the
//! estimator rotates the body-frame marker vector with the attitude *at capture time* (kept in
//! a fixed ring buffer), and the Kalman filter applies it at that time and re-propagates to now.

use nalgebra::{Matrix3, Matrix6, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use quadd_dynamics::sensors::{BaroSample, ImuSample};
use quadd_dynamics::state::{self, State};

use crate::error::{Result, VisionError};
use crate::kalman::{KalmanConfig, KalmanFilter, UpdateOutcome};
use crate::mahony::{Mahony, MahonyConfig};
use crate::pad::{pad_heading_ned, rot_z};
use quadd_dynamics::kinematics::wrap_angle;

/// IMU gap after which the attitude clock is restarted instead of integrating \[s\].
pub const MAX_IMU_GAP_S: f64 = 0.5;

/// A marker measurement for the estimator, produced by
/// [`crate::detect::MarkerDetector::observation`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarkerObservation {
    /// Capture (exposure) time of the frame [s since start] — not the time it was processed.
    pub t: f64,
    /// ArUco id of the marker used.
    pub id: i32,
    /// Marker centre relative to the vehicle (body origin), body frame FRD \[m\].
    pub marker_body_m: Vector3<f64>,
    /// Marker centre relative to the pad origin in the pad's north/east/down axes \[m\] (the
    /// layout; the estimator turns it into NED with the estimated pad heading).
    pub marker_offset_ned_m: Vector3<f64>,
    /// 1σ position noise per axis \[m\].
    pub std_m: f64,
    /// RMS corner reprojection error \[px\] (for logging).
    pub reprojection_error_px: f64,
}

/// Estimator configuration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EstimatorConfig {
    /// Attitude filter.
    pub mahony: MahonyConfig,
    /// Position/velocity filter.
    pub kalman: KalmanConfig,
    /// The marker counts as visible while the last accepted fix is younger than this \[s\].
    pub fix_timeout_s: f64,
    /// 1σ attitude error assumed when rotating marker vectors to NED \[rad\]; adds
    /// (range · σ)² to the vision variance.
    pub attitude_std_rad: f64,
    /// Initialize roll/pitch/heading from the first IMU sample (vehicle at rest at start-up).
    pub init_from_first_sample: bool,
    /// Attitude history length in IMU samples (bounds the camera latency handled: 128 samples
    /// at 200 Hz = 0.64 s).
    pub attitude_history_len: usize,
    /// 1σ noise of one pad-heading fix from a marker's rotation \[rad\].
    pub pad_heading_std_rad: f64,
    /// PSD of the pad heading's random walk \[rad²/s\] (a pad that turns).
    pub pad_heading_rate_psd: f64,
    /// χ² gate of the pad-heading fixes (1 degree of freedom; 10.83 = 99.9 %).
    pub pad_heading_gate_chi2: f64,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        Self {
            mahony: MahonyConfig::default(),
            kalman: KalmanConfig::default(),
            fix_timeout_s: 0.3,
            attitude_std_rad: 0.01,
            init_from_first_sample: true,
            attitude_history_len: 128,
            pad_heading_std_rad: 0.03,
            pad_heading_rate_psd: 1e-3,
            pad_heading_gate_chi2: 10.83,
        }
    }
}

impl EstimatorConfig {
    /// Checks ranges.
    pub fn validate(&self) -> Result<()> {
        self.mahony.validate()?;
        self.kalman.validate()?;
        if !(self.fix_timeout_s.is_finite() && self.fix_timeout_s > 0.0) {
            return Err(VisionError::InvalidConfig(
                "estimator: fix_timeout_s must be positive".into(),
            ));
        }
        if !(self.attitude_std_rad.is_finite() && self.attitude_std_rad >= 0.0) {
            return Err(VisionError::InvalidConfig(
                "estimator: attitude_std_rad must be ≥ 0".into(),
            ));
        }
        let heading_ok = self.pad_heading_std_rad.is_finite()
            && self.pad_heading_std_rad > 0.0
            && self.pad_heading_rate_psd.is_finite()
            && self.pad_heading_rate_psd >= 0.0
            && self.pad_heading_gate_chi2 > 0.0;
        if !heading_ok {
            return Err(VisionError::InvalidConfig(
                "estimator: pad_heading_std_rad and pad_heading_gate_chi2 must be > 0, \
                 pad_heading_rate_psd >= 0"
                    .into(),
            ));
        }
        if self.attitude_history_len < 2 || self.attitude_history_len > 100_000 {
            return Err(VisionError::InvalidConfig(
                "estimator: attitude_history_len must be in 2..=100000".into(),
            ));
        }
        Ok(())
    }
}

/// Counters of the estimator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct EstimatorStats {
    /// IMU samples used.
    pub imu_accepted: u64,
    /// IMU samples rejected (non-finite values, time not advancing).
    pub imu_rejected: u64,
    /// Gaps in the IMU stream longer than 0.5 s (attitude clock restarted, position coasted).
    pub imu_gaps: u64,
    /// Barometer samples applied.
    pub baro_applied: u64,
    /// Barometer samples rejected (non-finite or gated).
    pub baro_rejected: u64,
    /// Marker observations applied.
    pub marker_applied: u64,
    /// Marker observations rejected by the Mahalanobis gate.
    pub marker_gated: u64,
    /// Marker observations too old (or malformed).
    pub marker_rejected: u64,
    /// Pad-heading fixes applied.
    pub heading_applied: u64,
    /// Pad-heading fixes rejected by the gate.
    pub heading_gated: u64,
}

/// The estimate at one time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// Time the estimate is valid for \[s\].
    pub t: f64,
    /// The pinned 12-state (position relative to the pad, NED; velocity relative to the pad,
    /// NED; Euler eq. 6; body rates FRD).
    pub state: State,
    /// Position covariance \[m²\], NED.
    pub position_cov: Matrix3<f64>,
    /// Covariance of the pad-relative velocity [m²/s²], NED.
    pub velocity_cov: Matrix3<f64>,
    /// Joint covariance of the pad-relative position and velocity (state order x y z vx vy
    /// vz) [m², m²/s, m²/s²].
    pub relative_cov: Matrix6<f64>,
    /// The pad's velocity over the ground (north, east) [m/s].
    pub pad_velocity_ne_m_s: [f64; 2],
    /// Heading of the pad's north axis in NED \[rad\], once a heading fix was taken.
    pub pad_heading_rad: Option<f64>,
    /// 1σ of the pad heading \[rad\] (∞ before the first fix).
    pub pad_heading_std_rad: f64,
    /// A marker fix was accepted within [`EstimatorConfig::fix_timeout_s`].
    pub marker_visible: bool,
    /// Time since the capture of the last accepted marker fix \[s\] (∞ if none yet).
    pub time_since_fix_s: f64,
    /// Id of the marker of the last accepted fix.
    pub last_marker_id: Option<i32>,
    /// Gyro bias estimate [rad/s], body.
    pub gyro_bias: Vector3<f64>,
    /// The Euler angles are current (false only near the pitch singularity, where the last
    /// valid angles are held).
    pub attitude_valid: bool,
    /// Counters.
    pub stats: EstimatorStats,
}

#[derive(Debug, Clone, Copy)]
struct AttitudeSample {
    t: f64,
    q: UnitQuaternion<f64>,
}

/// The estimator.
#[derive(Debug, Clone)]
pub struct Estimator {
    cfg: EstimatorConfig,
    mahony: Mahony,
    kf: Option<KalmanFilter>,
    last_accel_ned: Vector3<f64>,
    euler: Vector3<f64>,
    attitude_valid: bool,
    history: Vec<AttitudeSample>,
    hist_head: usize,
    hist_len: usize,
    last_fix_t: Option<f64>,
    last_id: Option<i32>,
    /// Pad heading filter: (time [s], heading [rad], variance [rad²]) once initialized.
    heading: Option<(f64, f64, f64)>,
    stats: EstimatorStats,
}

impl Estimator {
    /// A new estimator; it starts on the first IMU sample.
    pub fn new(cfg: EstimatorConfig) -> Result<Self> {
        cfg.validate()?;
        Ok(Self {
            mahony: Mahony::new(cfg.mahony)?,
            kf: None,
            last_accel_ned: Vector3::zeros(),
            euler: Vector3::zeros(),
            attitude_valid: true,
            history: vec![
                AttitudeSample {
                    t: f64::NEG_INFINITY,
                    q: UnitQuaternion::identity(),
                };
                cfg.attitude_history_len
            ],
            hist_head: 0,
            hist_len: 0,
            last_fix_t: None,
            last_id: None,
            heading: None,
            stats: EstimatorStats::default(),
            cfg,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &EstimatorConfig {
        &self.cfg
    }

    /// The attitude filter (e.g. to seed a known initial attitude in tests).
    pub fn mahony_mut(&mut self) -> &mut Mahony {
        &mut self.mahony
    }

    /// Resets the position/velocity estimate (e.g. when the vehicle is known to sit on the pad).
    pub fn reset_position(
        &mut self,
        position: &Vector3<f64>,
        velocity: &Vector3<f64>,
        position_std: f64,
        velocity_std: f64,
    ) {
        if let Some(kf) = &mut self.kf {
            let t = kf.time();
            kf.reset(t, position, velocity, position_std, velocity_std);
        }
    }

    /// Feeds one IMU sample (body FRD; see [`ImuSample`]). Non-finite samples and samples that
    /// do not advance time are rejected, counted and not propagated.
    pub fn update_imu(&mut self, s: &ImuSample) -> Result<()> {
        let finite = s.t.is_finite()
            && s.gyro
                .iter()
                .chain(s.accel.iter())
                .chain(s.mag.iter())
                .all(|v| v.is_finite());
        if !finite {
            self.stats.imu_rejected += 1;
            return Err(VisionError::NonFinite("estimator: IMU sample"));
        }
        if self.kf.is_none() {
            // The first sample sets the clock (and, if configured, the attitude).
            if !(self.cfg.init_from_first_sample && self.mahony.initialize(s)) {
                self.mahony.update(s)?;
            }
            self.kf = Some(KalmanFilter::new(self.cfg.kalman, s.t)?);
        } else if self
            .mahony
            .last_time()
            .is_some_and(|t0| s.t - t0 > MAX_IMU_GAP_S)
        {
            // A gap in the IMU stream: restart the attitude clock and coast the position
            // filter across it (its covariance grows), then carry on.
            self.mahony.resync(s)?;
            if let Some(kf) = &mut self.kf {
                kf.coast_to(s.t, &self.last_accel_ned)?;
            }
            self.stats.imu_gaps += 1;
        } else {
            if let Err(e) = self.mahony.update(s) {
                self.stats.imu_rejected += 1;
                return Err(e);
            }
            let r = self.mahony.rotation();
            let a = r * s.accel + Vector3::new(0.0, 0.0, self.cfg.mahony.gravity);
            if let Some(kf) = &mut self.kf
                && let Err(e) = kf.predict(s.t, &a)
            {
                self.stats.imu_rejected += 1;
                return Err(e);
            }
            self.last_accel_ned = a;
        }
        match self.mahony.euler() {
            Ok(e) => {
                self.euler = e;
                self.attitude_valid = true;
            }
            Err(_) => self.attitude_valid = false,
        }
        let cap = self.history.len();
        let sample = AttitudeSample {
            t: s.t,
            q: self.mahony.quaternion(),
        };
        if self.hist_len < cap {
            self.history[(self.hist_head + self.hist_len) % cap] = sample;
            self.hist_len += 1;
        } else {
            self.history[self.hist_head] = sample;
            self.hist_head = (self.hist_head + 1) % cap;
        }
        self.stats.imu_accepted += 1;
        Ok(())
    }

    /// Feeds one barometer sample (applied at the current filter time).
    pub fn update_baro(&mut self, b: &BaroSample) -> Result<UpdateOutcome> {
        let Some(kf) = &mut self.kf else {
            self.stats.baro_rejected += 1;
            return Ok(UpdateOutcome::TooOld);
        };
        match kf.update_baro(b.altitude_m) {
            Ok(o @ UpdateOutcome::Applied { .. }) => {
                self.stats.baro_applied += 1;
                Ok(o)
            }
            Ok(o) => {
                self.stats.baro_rejected += 1;
                Ok(o)
            }
            Err(e) => {
                self.stats.baro_rejected += 1;
                Err(e)
            }
        }
    }

    /// The attitude estimate (body → NED) at time `t` \[s\], interpolated from the history;
    /// `None` if `t` is outside it.
    pub fn attitude_at(&self, t: f64) -> Option<Matrix3<f64>> {
        if self.hist_len == 0 || !t.is_finite() {
            return None;
        }
        let cap = self.history.len();
        let at = |i: usize| self.history[(self.hist_head + i) % cap];
        let newest = at(self.hist_len - 1);
        if t >= newest.t {
            return (t - newest.t <= 0.1).then(|| newest.q.to_rotation_matrix().into_inner());
        }
        for i in (0..self.hist_len - 1).rev() {
            let a = at(i);
            if a.t <= t {
                let b = at(i + 1);
                let w = if b.t > a.t {
                    (t - a.t) / (b.t - a.t)
                } else {
                    0.0
                };
                let q = a.q.try_slerp(&b.q, w, 1e-9).unwrap_or(a.q);
                return Some(q.to_rotation_matrix().into_inner());
            }
        }
        None
    }

    /// Feeds one marker observation (stamped with its capture time).
    pub fn update_marker(&mut self, obs: &MarkerObservation) -> Result<UpdateOutcome> {
        let finite = obs.t.is_finite()
            && obs.std_m.is_finite()
            && obs.std_m > 0.0
            && obs
                .marker_body_m
                .iter()
                .chain(obs.marker_offset_ned_m.iter())
                .all(|v| v.is_finite());
        if !finite {
            self.stats.marker_rejected += 1;
            return Err(VisionError::NonFinite("estimator: marker observation"));
        }
        let Some(r) = self.attitude_at(obs.t) else {
            self.stats.marker_rejected += 1;
            return Ok(UpdateOutcome::TooOld);
        };
        let Some(kf) = &mut self.kf else {
            self.stats.marker_rejected += 1;
            return Ok(UpdateOutcome::TooOld);
        };
        // Vehicle position relative to the pad origin: −(R m_b − R_np offset), the layout's
        // offset turned into NED by the estimated pad heading (its uncertainty adds
        // (|offset| σ_ψ)² to the variance).
        let (psi_pad, var_psi) = self.heading.map_or((0.0, 0.0), |(_, h, v)| (h, v));
        let offset = rot_z(psi_pad) * obs.marker_offset_ned_m;
        let z = -(r * obs.marker_body_m - offset);
        let range = obs.marker_body_m.norm();
        let std = (obs.std_m * obs.std_m
            + (range * self.cfg.attitude_std_rad).powi(2)
            + obs.marker_offset_ned_m.norm_squared() * var_psi)
            .sqrt();
        let out = kf.update_position(obs.t.min(kf.time()), &z, std)?;
        match out {
            UpdateOutcome::Applied { .. } => {
                self.stats.marker_applied += 1;
                if self.last_fix_t.is_none_or(|t| obs.t > t) {
                    self.last_fix_t = Some(obs.t);
                    self.last_id = Some(obs.id);
                }
            }
            UpdateOutcome::Gated { .. } => self.stats.marker_gated += 1,
            UpdateOutcome::TooOld => self.stats.marker_rejected += 1,
        }
        Ok(out)
    }

    /// Feeds one pad-heading fix: `r_cam_pad`, the rotation of the pad's marker frame (x = pad
    /// east, y = pad north, z = up) into the camera for a frame captured at `t_capture` \[s\]
    /// (one marker's `r_cam_marker` or a fused board pose), and the camera mount
    /// `r_body_camera`. The heading is [`pad_heading_ned`] with the attitude at capture time;
    /// the scalar filter predicts its random walk to the capture time (fixes arrive in capture
    /// order) and applies the wrapped innovation, gated.
    pub fn update_pad_heading(
        &mut self,
        t_capture: f64,
        r_cam_pad: &Matrix3<f64>,
        r_body_camera: &Matrix3<f64>,
    ) -> Result<UpdateOutcome> {
        if !(t_capture.is_finite() && r_cam_pad.iter().all(|v| v.is_finite())) {
            return Err(VisionError::NonFinite("estimator: pad heading fix"));
        }
        let Some(r_nb) = self.attitude_at(t_capture) else {
            return Ok(UpdateOutcome::TooOld);
        };
        let Some(z) = pad_heading_ned(&r_nb, r_body_camera, r_cam_pad) else {
            return Ok(UpdateOutcome::TooOld);
        };
        let r = self.cfg.pad_heading_std_rad.powi(2);
        let Some((t0, h, v)) = self.heading else {
            self.heading = Some((t_capture, z, r));
            self.stats.heading_applied += 1;
            return Ok(UpdateOutcome::Applied {
                mahalanobis2: 0.0,
                replayed_steps: 0,
            });
        };
        let v = v + self.cfg.pad_heading_rate_psd * (t_capture - t0).max(0.0);
        let y = wrap_angle(z - h);
        let s = v + r;
        let d2 = y * y / s;
        if !(d2 <= self.cfg.pad_heading_gate_chi2) {
            self.stats.heading_gated += 1;
            self.heading = Some((t_capture.max(t0), h, v));
            return Ok(UpdateOutcome::Gated { mahalanobis2: d2 });
        }
        let k = v / s;
        self.heading = Some((t_capture.max(t0), wrap_angle(h + k * y), (1.0 - k) * v));
        self.stats.heading_applied += 1;
        Ok(UpdateOutcome::Applied {
            mahalanobis2: d2,
            replayed_steps: 0,
        })
    }

    /// Counters.
    pub fn stats(&self) -> EstimatorStats {
        self.stats
    }

    /// The estimate at time `t` \[s\]: the filter state at its last IMU sample, extrapolated to
    /// `t` (at most 0.1 s ahead) with the last acceleration; `t` earlier than the filter time
    /// returns the filter state as is (stamped with the filter time). Before the first IMU
    /// sample the state is zero with the initial covariance.
    pub fn estimate(&self, t: f64) -> Estimate {
        let (t_f, mut p, mut v, pc, vc, w, jc) = if let Some(kf) = &self.kf {
            let w = kf.pad_velocity();
            (
                kf.time(),
                kf.position(),
                kf.relative_velocity(),
                kf.position_cov(),
                kf.relative_velocity_cov(),
                [w.x, w.y],
                kf.relative_cov(),
            )
        } else {
            let sp = self.cfg.kalman.initial_position_std_m.powi(2);
            let sv = self.cfg.kalman.initial_velocity_std_m_s.powi(2)
                + self.cfg.kalman.initial_pad_velocity_std_m_s.powi(2);
            (
                if t.is_finite() { t } else { 0.0 },
                Vector3::zeros(),
                Vector3::zeros(),
                Matrix3::identity() * sp,
                Matrix3::identity() * sv,
                [0.0; 2],
                Matrix6::from_diagonal(&nalgebra::Vector6::new(sp, sp, sp, sv, sv, sv)),
            )
        };
        let dt = if t.is_finite() {
            (t - t_f).clamp(0.0, 0.1)
        } else {
            0.0
        };
        if self.kf.is_some() && dt > 0.0 {
            p += v * dt + self.last_accel_ned * (0.5 * dt * dt);
            v += self.last_accel_ned * dt;
        }
        let te = t_f + dt;
        let state = state::from_parts(&p, &v, &self.euler, &self.mahony.rate());
        let since = self
            .last_fix_t
            .map_or(f64::INFINITY, |tf| (te - tf).max(0.0));
        Estimate {
            t: te,
            state,
            position_cov: pc,
            velocity_cov: vc,
            relative_cov: jc,
            pad_velocity_ne_m_s: w,
            pad_heading_rad: self.heading.map(|(_, h, _)| h),
            pad_heading_std_rad: self.heading.map_or(f64::INFINITY, |(th, _, var)| {
                (var + self.cfg.pad_heading_rate_psd * (te - th).max(0.0))
                    .max(0.0)
                    .sqrt()
            }),
            marker_visible: since <= self.cfg.fix_timeout_s,
            time_since_fix_s: since,
            last_marker_id: self.last_id,
            gyro_bias: self.mahony.bias(),
            attitude_valid: self.attitude_valid,
            stats: self.stats,
        }
    }
}
