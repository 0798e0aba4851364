//! Estimator health and the fallback the failsafe flies on.
//!
//! The estimator (Mahony attitude + Kalman position/velocity) can fail in ways its own
//! covariance does not show: an accelerometer that reads wrong (damaged, clipping, a loose
//! mount) drives the Kalman filter's prediction away from the truth while its covariance stays
//! small. PX4's EKF2 and ArduPilot's EKF watch the innovation tests for exactly this; so does
//! [`EstimatorMonitor`]. The estimate is declared **invalid** — latched for the rest of the
//! flight — on the first of:
//!
//! * a non-finite state or covariance ([`EstimatorFault::NonFinite`]);
//! * no accepted IMU sample for [`HealthConfig::imu_timeout_s`] ([`EstimatorFault::ImuStale`]);
//! * every barometer update rejected by the filter's χ² gate for
//!   [`HealthConfig::baro_rejected_for_s`] ([`EstimatorFault::BaroInconsistent`]): the
//!   vertical channel has left the barometer, which a healthy filter does not do for long
//!   (one gated sample is a 0.1 % event);
//! * the filter's climb rate and the climb rate of the [`VerticalChannel`] apart by
//!   more than [`HealthConfig::max_climb_rate_disagreement_m_s`] for
//!   [`HealthConfig::disagreement_for_s`] ([`EstimatorFault::ClimbRateInconsistent`]). Vision
//!   fixes can hold the filter's *position* on the truth while a wrong accelerometer biases
//!   its velocity (the filter has no accelerometer-bias state): then no measurement is gated,
//!   but the climb rate is off by the bias over the fix gain — and the mission, which needs
//!   "no longer descending" to declare touchdown, would hover a few centimetres up forever.
//!
//! **Fallback.** The failsafe (`Phase::FailsafeDescent` of the mission: level in mode 1,
//! descend) needs attitude, rates, altitude and climb rate only. The attitude filter keeps its
//! attitude (it normalises the accelerometer, so an offset along the thrust axis barely moves
//! it); the altitude and climb rate come from the [`VerticalChannel`], a barometer-aided
//! vertical channel that estimates the accelerometer's vertical bias (so a failing
//! accelerometer is learnt out of it) and runs all flight long, so it is warm when needed.

use quadd_dynamics::sensors::BaroSample;
use quadd_dynamics::state;
use quadd_vision::estimator::Estimate;

use crate::FlightError;

/// Health-monitor settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HealthConfig {
    /// The estimate is invalid after this long without an accepted IMU sample [s].
    pub imu_timeout_s: f64,
    /// The estimate is invalid once every barometer update has been gated for this long [s].
    pub baro_rejected_for_s: f64,
    /// Time constant of the barometer–accelerometer vertical channel [s].
    pub vertical_tau_s: f64,
    /// Largest tolerated difference between the filter's and the barometer's climb rates
    /// [m/s] (the vertical channel's rate is good to a few cm/s rms).
    pub max_climb_rate_disagreement_m_s: f64,
    /// How long the climb rates must disagree for a fault [s].
    pub disagreement_for_s: f64,
}

impl Default for HealthConfig {
    fn default() -> Self {
        Self {
            imu_timeout_s: 0.1,
            baro_rejected_for_s: 0.5,
            vertical_tau_s: 0.5,
            max_climb_rate_disagreement_m_s: 0.3,
            disagreement_for_s: 1.0,
        }
    }
}

impl HealthConfig {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), FlightError> {
        for (what, v) in [
            ("health.imu_timeout_s", self.imu_timeout_s),
            ("health.baro_rejected_for_s", self.baro_rejected_for_s),
            ("health.vertical_tau_s", self.vertical_tau_s),
            (
                "health.max_climb_rate_disagreement_m_s",
                self.max_climb_rate_disagreement_m_s,
            ),
            ("health.disagreement_for_s", self.disagreement_for_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(FlightError::Config(format!(
                    "{what} = {v}: must be finite and > 0"
                )));
            }
        }
        Ok(())
    }
}

/// Why the estimate was declared invalid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EstimatorFault {
    /// Non-finite state or covariance.
    NonFinite,
    /// No accepted IMU sample for too long.
    ImuStale,
    /// The barometer rejected by the innovation gate for too long.
    BaroInconsistent,
    /// The filter's climb rate and the barometer's disagree for too long.
    ClimbRateInconsistent,
}

impl EstimatorFault {
    /// The name used in logs and summaries.
    pub fn name(self) -> &'static str {
        match self {
            EstimatorFault::NonFinite => "non_finite",
            EstimatorFault::ImuStale => "imu_stale",
            EstimatorFault::BaroInconsistent => "baro_inconsistent",
            EstimatorFault::ClimbRateInconsistent => "climb_rate_inconsistent",
        }
    }
}

/// Altitude above the pad and climb rate from the barometer and the vertical acceleration,
/// with the accelerometer's vertical bias estimated: the third-order complementary filter of
/// ArduPilot's former `AP_InertialNav`. With e = h_baro − ĥ (the latest barometer sample against
/// the current estimate), every IMU step of length dt integrates
///
/// ```text
/// ĥ  += (ĥ' + k₁ e) dt,   ĥ' += (a_up + b̂ + k₂ e) dt,   b̂ += k₃ e dt,
/// k₁ = 3/τ, k₂ = 3/τ², k₃ = 1/τ³   (all three error poles at −1/τ)
/// ```
///
/// so a step in the accelerometer's bias (a failing accelerometer) is learnt in a few τ and
/// leaves no steady-state error, and the climb rate has no lag in a climb (the accelerometer
/// carries the fast part).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VerticalChannel {
    k: [f64; 3],
    pad_altitude_m: f64,
    /// Latest barometer height above the pad [m].
    h_baro: Option<f64>,
    /// (time [s], height above the pad [m], climb rate [m/s], accelerometer bias [m/s²]).
    state: Option<(f64, f64, f64, f64)>,
}

impl VerticalChannel {
    /// A filter of time constant `tau_s` for a barometer that reads `pad_altitude_m` on the pad.
    pub fn new(tau_s: f64, pad_altitude_m: f64) -> Self {
        Self {
            k: [
                3.0 / tau_s,
                3.0 / (tau_s * tau_s),
                1.0 / (tau_s * tau_s * tau_s),
            ],
            pad_altitude_m,
            h_baro: None,
            state: None,
        }
    }

    /// One barometer sample (non-finite ones are ignored). The first one starts the filter.
    pub fn baro(&mut self, b: &BaroSample) {
        let h = b.altitude_m - self.pad_altitude_m;
        if !(h.is_finite() && b.t.is_finite()) {
            return;
        }
        self.h_baro = Some(h);
        if self.state.is_none() {
            self.state = Some((b.t, h, 0.0, 0.0));
        }
    }

    /// One IMU step to `t` with the upward acceleration `a_up` [m/s²] (specific force rotated
    /// to NED plus gravity, sign flipped; non-finite steps are ignored).
    pub fn predict(&mut self, t: f64, a_up: f64) {
        let (Some((t0, h, hd, b)), Some(hb)) = (self.state, self.h_baro) else {
            return;
        };
        let dt = t - t0;
        if !(a_up.is_finite() && dt > 0.0 && dt < 0.1) {
            if dt >= 0.1 {
                // A gap: restart the clock, keep the estimate.
                self.state = Some((t, h, hd, b));
            }
            return;
        }
        let e = hb - h;
        let [k1, k2, k3] = self.k;
        self.state = Some((
            t,
            h + (hd + k1 * e) * dt,
            hd + (a_up + b + k2 * e) * dt,
            b + k3 * e * dt,
        ));
    }

    /// Height above the pad [m] and climb rate [m/s] at the last step, once started.
    pub fn estimate(&self) -> Option<(f64, f64)> {
        self.state.map(|(_, h, hd, _)| (h, hd))
    }

    /// The estimated accelerometer bias along the vertical [m/s²] (added to the measured
    /// upward acceleration).
    pub fn accel_bias(&self) -> Option<f64> {
        self.state.map(|s| s.3)
    }
}

/// Watches the estimator and builds the fallback estimate once it has failed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatorMonitor {
    cfg: HealthConfig,
    last_imu_t: Option<f64>,
    baro_gated_since: Option<f64>,
    disagree_since: Option<f64>,
    vertical: VerticalChannel,
    fault: Option<(f64, EstimatorFault)>,
    /// Horizontal position when the fault was declared [m] (held: nothing measures it since).
    held_xy: [f64; 2],
}

impl EstimatorMonitor {
    /// A monitor; `pad_altitude_m` is the barometer reading on the pad (as the Kalman filter's).
    pub fn new(cfg: HealthConfig, pad_altitude_m: f64) -> Result<Self, FlightError> {
        cfg.validate()?;
        Ok(Self {
            cfg,
            last_imu_t: None,
            baro_gated_since: None,
            disagree_since: None,
            vertical: VerticalChannel::new(cfg.vertical_tau_s, pad_altitude_m),
            fault: None,
            held_xy: [0.0; 2],
        })
    }

    /// An IMU sample at `t` was accepted by the estimator; `a_up` is its upward
    /// acceleration [m/s²] with the estimator's attitude (NaN if unknown).
    pub fn imu_accepted(&mut self, t: f64, a_up: f64) {
        self.last_imu_t = Some(t);
        self.vertical.predict(t, a_up);
    }

    /// A barometer sample and whether the estimator applied it (false: gated or refused).
    pub fn baro(&mut self, b: &BaroSample, applied: bool) {
        self.vertical.baro(b);
        if applied {
            self.baro_gated_since = None;
        } else if self.baro_gated_since.is_none() {
            self.baro_gated_since = Some(b.t);
        }
    }

    /// The fault, once declared: (time [s], reason).
    pub fn fault(&self) -> Option<(f64, EstimatorFault)> {
        self.fault
    }

    /// The barometer–accelerometer vertical channel.
    pub fn vertical(&self) -> &VerticalChannel {
        &self.vertical
    }

    /// Checks `est` (the estimate at `t`); latches and returns the fault on the first failure.
    pub fn check(&mut self, t: f64, est: &Estimate) -> Option<EstimatorFault> {
        if let Some((_, f)) = self.fault {
            return Some(f);
        }
        let finite = est.state.iter().all(|v| v.is_finite())
            && est.position_cov.iter().all(|v| v.is_finite())
            && est.velocity_cov.iter().all(|v| v.is_finite());
        let disagree = self.vertical.estimate().is_some_and(|(_, hd)| {
            (est.state[state::VZ] + hd).abs() > self.cfg.max_climb_rate_disagreement_m_s
        });
        if !disagree {
            self.disagree_since = None;
        } else if self.disagree_since.is_none() {
            self.disagree_since = Some(t);
        }
        let fault = if !finite {
            Some(EstimatorFault::NonFinite)
        } else if self
            .last_imu_t
            .is_some_and(|l| t - l > self.cfg.imu_timeout_s)
        {
            Some(EstimatorFault::ImuStale)
        } else if self
            .baro_gated_since
            .is_some_and(|s| t - s >= self.cfg.baro_rejected_for_s)
        {
            Some(EstimatorFault::BaroInconsistent)
        } else if self
            .disagree_since
            .is_some_and(|s| t - s >= self.cfg.disagreement_for_s)
        {
            Some(EstimatorFault::ClimbRateInconsistent)
        } else {
            None
        };
        if let Some(f) = fault {
            self.fault = Some((t, f));
            self.held_xy = if finite {
                [est.state[state::X], est.state[state::Y]]
            } else {
                [0.0; 2]
            };
        }
        fault
    }

    /// The fallback estimate built on `est` (the estimate at the vertical channel's last step): attitude and rates kept (non-finite ones
    /// zeroed: level), horizontal position held at the fault, horizontal velocity zero,
    /// altitude and climb rate from the vertical channel; no marker.
    pub fn fallback(&self, est: &Estimate) -> Estimate {
        let mut e = *est;
        for i in [
            state::PHI,
            state::THETA,
            state::PSI,
            state::P,
            state::Q,
            state::R,
        ] {
            if !e.state[i].is_finite() {
                e.state[i] = 0.0;
            }
        }
        let (h, hd) = self.vertical.estimate().unwrap_or((0.0, 0.0));
        e.state[state::X] = self.held_xy[0];
        e.state[state::Y] = self.held_xy[1];
        e.state[state::Z] = -h;
        e.state[state::VX] = 0.0;
        e.state[state::VY] = 0.0;
        e.state[state::VZ] = -hd;
        e.marker_visible = false;
        e.time_since_fix_s = f64::INFINITY;
        e
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use quadd_dynamics::sensors::{BaroConfig, Barometer};
    use quadd_dynamics::state::State;

    #[test]
    fn the_vertical_channel_learns_an_accelerometer_fault_and_tracks_a_descent_without_lag() {
        // GIVEN the simulated barometer (5 cm noise, 10 cm quantization) at 50 Hz, a 200 Hz
        // accelerometer with 0.02 m/s² noise that starts reading 3 m/s² too little upward
        // acceleration at t = 2 s, on a vehicle that hovers at 3 m over a pad at 100 m, then
        // descends at 0.3 m/s from t = 10 s.
        let mut baro = Barometer::new(
            BaroConfig {
                noise_std_m: 0.05,
                resolution_m: 0.1,
            },
            7,
        );
        let mut rng = quadd_dynamics::sensors::Rng::stream(7, 1);
        let mut f = VerticalChannel::new(0.5, 100.0);
        let mut x = State::zeros();
        let (mut sq_h, mut sq_v, mut n) = (0.0, 0.0, 0.0);
        for k in 0..4000 {
            let t = f64::from(k) * 0.005;
            let (h, hd) = if t < 10.0 {
                (3.0, 0.0)
            } else {
                (3.0 - 0.3 * (t - 10.0), -0.3)
            };
            if k % 4 == 0 {
                x[state::Z] = -(h + 100.0);
                f.baro(&baro.sample(t, &x));
            }
            let fault = if t >= 2.0 { -3.0 } else { 0.0 };
            f.predict(t, fault + 0.02 * rng.gaussian());
            if t > 12.0 {
                let (he, hde) = f.estimate().unwrap();
                sq_h += (he - h).powi(2);
                sq_v += (hde - hd).powi(2);
                n += 1.0;
            }
        }
        // THEN the bias is learnt (it adds +3 back), and after the transients the altitude
        // and climb-rate errors are a fraction of the barometer's noise.
        let b = f.accel_bias().unwrap();
        assert!((b - 3.0).abs() < 0.1, "bias {b}");
        let (rms_h, rms_v) = ((sq_h / n).sqrt(), (sq_v / n).sqrt());
        assert!(rms_h < 0.04, "altitude rms {rms_h}");
        assert!(rms_v < 0.06, "climb-rate rms {rms_v}");
    }

    fn estimate(t: f64) -> Estimate {
        Estimate {
            t,
            state: State::zeros(),
            position_cov: nalgebra::Matrix3::identity() * 1e-4,
            velocity_cov: nalgebra::Matrix3::identity() * 1e-4,
            relative_cov: nalgebra::Matrix6::identity() * 1e-4,
            pad_velocity_ne_m_s: [0.0; 2],
            pad_heading_rad: None,
            pad_heading_std_rad: f64::INFINITY,
            marker_visible: true,
            time_since_fix_s: 0.0,
            last_marker_id: Some(0),
            gyro_bias: nalgebra::Vector3::zeros(),
            attitude_valid: true,
            stats: quadd_vision::estimator::EstimatorStats::default(),
        }
    }

    #[test]
    fn faults_latch_on_gated_baro_stale_imu_and_nan_but_not_on_one_outlier() {
        let cfg = HealthConfig::default();
        let b = |t: f64| BaroSample { t, altitude_m: 1.0 };
        // One gated sample among applied ones is not a fault.
        let mut m = EstimatorMonitor::new(cfg, 0.0).unwrap();
        for k in 0..100 {
            let t = f64::from(k) * 0.02;
            m.imu_accepted(t, 0.0);
            m.baro(&b(t), k != 50);
            assert_eq!(m.check(t, &estimate(t)), None, "t {t}");
        }
        // Gated continuously: a fault after baro_rejected_for_s, latched.
        let mut m = EstimatorMonitor::new(cfg, 0.0).unwrap();
        let mut when = None;
        for k in 0..100 {
            let t = f64::from(k) * 0.02;
            m.imu_accepted(t, 0.0);
            m.baro(&b(t), k < 10);
            if when.is_none() && m.check(t, &estimate(t)).is_some() {
                when = Some(t);
            }
        }
        let t_fault = when.unwrap();
        assert!(
            (t_fault - (0.2 + cfg.baro_rejected_for_s)).abs() < 1e-9,
            "{t_fault}"
        );
        assert_eq!(m.fault().unwrap().1, EstimatorFault::BaroInconsistent);
        // The filter's climb rate 0.5 m/s off the barometer's (steady at 1 m) for 1 s.
        let mut m = EstimatorMonitor::new(cfg, 0.0).unwrap();
        let mut when = None;
        for k in 0..200 {
            let t = f64::from(k) * 0.02;
            m.imu_accepted(t, 0.0);
            m.baro(&b(t), true);
            let mut e = estimate(t);
            e.state[state::VZ] = if t >= 1.0 { 0.5 } else { 0.1 };
            if when.is_none() && m.check(t, &e).is_some() {
                when = Some(t);
            }
        }
        let t_fault = when.unwrap();
        assert!((t_fault - 2.0).abs() < 0.021, "{t_fault}");
        assert_eq!(m.fault().unwrap().1, EstimatorFault::ClimbRateInconsistent);
        // IMU silent.
        let mut m = EstimatorMonitor::new(cfg, 0.0).unwrap();
        m.imu_accepted(0.0, 0.0);
        assert_eq!(m.check(0.1, &estimate(0.1)), None);
        assert_eq!(
            m.check(0.11, &estimate(0.11)),
            Some(EstimatorFault::ImuStale)
        );
        // NaN, and the fallback then carries the barometer's altitude, level.
        let mut m = EstimatorMonitor::new(cfg, 0.0).unwrap();
        m.baro(&b(0.0), true);
        let mut bad = estimate(0.0);
        bad.state[state::VX] = f64::NAN;
        bad.state[state::PHI] = f64::NAN;
        assert_eq!(m.check(0.0, &bad), Some(EstimatorFault::NonFinite));
        let fb = m.fallback(&bad);
        assert!(fb.state.iter().all(|v| v.is_finite()));
        assert!((fb.state[state::Z] + 1.0).abs() < 1e-12);
        assert!(fb.state[state::PHI].abs() < 1e-12);
        assert!(!fb.marker_visible);
    }
}
