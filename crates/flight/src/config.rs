//! [`FlightConfig`]: everything the onboard software is configured with.
//!
//! The defaults are the tuned values the simulation's 100-run landing statistics were measured
//! with (`quadd-sim`'s "paper-like" profile documents the sensors they assume). The loop rate
//! is part of it: the flight-profile controller is designed for the loop's own sample period
//! (the discrete LQR and the verification of the sampled closed loop use `1 / loop_rate_hz`).

use quadd_controller::attitude_target::{
    AttitudeTargetAnalysis, AttitudeTargetDesign, AttitudeTargetLaw, MAX_INNER_LOOP_TIME_CONSTANT_S,
};
use quadd_controller::mission::MissionConfig;
use quadd_controller::profile::{self, FlightAnalysis, FlightDesign};
use quadd_dynamics::Params;
use quadd_dynamics::mixer::Mixer;
use quadd_vision::camera::CameraConfig;
use quadd_vision::detect::DetectorConfig;
use quadd_vision::estimator::EstimatorConfig;
use quadd_vision::mahony::MahonyConfig;
use quadd_vision::pad::PadConfig;

use crate::FlightError;
use crate::health::HealthConfig;

/// What the stack's command drives: the rotors themselves, or an autopilot's attitude loop.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Actuation {
    /// Rotor speeds from the two-mode controller's allocation
    /// ([`crate::StackOutput::rotor_speeds_rad_s`]; thrust and body moments on a link: the
    /// `torque` command profile). The default.
    #[default]
    Rotors,
    /// An attitude target (attitude + thrust + climb rate) for an autopilot's own attitude loop
    /// ([`crate::StackOutput::attitude_target`]; the `attitude` command profile,
    /// SET_ATTITUDE_TARGET), from `quadd_controller::attitude_target`, designed for that loop.
    AttitudeTarget {
        /// The autopilot's roll/pitch step-response time constant τ [s] the design models as a
        /// first-order lag (`link.inner_loop_time_constant_s`; PX4's default gains ≈ 0.19 s,
        /// ArduPilot's ≈ 0.26 s: `quadd_dynamics::inner_loop::AttitudeLoop::time_constant_s`).
        inner_loop_time_constant_s: f64,
    },
}

/// The onboard software's configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct FlightConfig {
    /// The vehicle the controller is designed for (`[vehicle]`): mass, arm, inertia, rotor
    /// constants and limits, motor lag, frame. The design does not model its drag or ground
    /// effect (the linearization of eq. 24–26 has neither); the allocation uses its mixer and
    /// rotor limits.
    pub vehicle: Params,
    /// Control loop rate [Hz]; also the controller design's sample rate.
    pub loop_rate_hz: f64,
    /// The camera as calibrated (intrinsics, distortion, mount, frame rate, latency).
    pub camera: CameraConfig,
    /// The landing pad's known marker layout.
    pub pad: PadConfig,
    /// Marker detector.
    pub detector: DetectorConfig,
    /// Estimator.
    pub estimator: EstimatorConfig,
    /// Flight-profile controller design (its `sample_period_s` is replaced by the loop's).
    pub design: FlightDesign,
    /// Mission.
    pub mission: MissionConfig,
    /// Estimator health monitor (the estimator failsafe).
    pub health: HealthConfig,
    /// Mode-2 horizontal integral trim gain [1/s] (`quadd_controller::trim`).
    pub trim_ki_per_s: f64,
    /// Largest trim [m].
    pub trim_limit_m: f64,
    /// Low-pass time constant of the mode-2 disturbance observer [s]
    /// (`quadd_controller::disturbance`).
    pub disturbance_time_constant_s: f64,
    /// Dead band of the gust feed-forward [m/s²]: the observed disturbance is shrunk by it.
    pub disturbance_deadband_m_s2: f64,
    /// Largest disturbance acceleration the observer cancels [m/s²]; 0 turns the gust
    /// feed-forward off.
    pub disturbance_limit_m_s2: f64,
    /// Low-pass time constant of the vertical disturbance observer [s]
    /// (`quadd_controller::disturbance::VerticalDisturbanceObserver`).
    pub vertical_disturbance_time_constant_s: f64,
    /// The vertical observer feeds its estimate forward once |â_z| exceeds this [m/s²]
    /// (released below half of it): a vehicle the design describes within ≈ 4 % of its
    /// thrust flies the proportional laws alone.
    pub vertical_disturbance_engage_m_s2: f64,
    /// Largest vertical disturbance cancelled [m/s²]; 0 turns the vertical feed-forward off.
    pub vertical_disturbance_limit_m_s2: f64,
    /// Height above the landing gear's resting height below which the vertical observer holds
    /// its estimate [m].
    pub vertical_disturbance_clearance_m: f64,
    /// What the command drives (default [`Actuation::Rotors`]).
    pub actuation: Actuation,
}

/// Height of the centre of mass above the ground when resting on the landing gear [m], as the
/// mission's default `landed_height_m` assumes (md4-200 class legs).
pub const DEFAULT_GEAR_HEIGHT_M: f64 = 0.15;

/// The default vehicle of the flight profile: Table 1's md4-200 (mass, arm, inertia, b, d) with
/// its rotor limits, a 20 ms motor lag (small brushless motors with ESCs), 0.2 N·s/m linear drag
/// per axis and the Cheeseman–Bennett ground effect with 0.12 m rotors. `[vehicle]` defaults to
/// it; the paper profile flies only its rigid body ([`Params`] with ideal actuators).
pub fn flight_vehicle() -> Params {
    Params {
        motor_time_constant_s: 0.02,
        ground_effect: true,
        linear_drag_n_s_per_m: [0.2; 3],
        ..Params::default()
    }
}

/// The longest camera latency (capture to delivery) the estimator compensates [s]: a fix
/// older than its histories cannot be applied at its capture time ([`FlightConfig::estimator_config`]).
pub const MAX_CAMERA_LATENCY_S: f64 = 0.3;

/// The time the Kalman filter's replay history spans at any loop rate [s] (64 steps at 200 Hz).
pub const KALMAN_HISTORY_S: f64 = 0.32;

/// The time the attitude history spans at any loop rate [s] (128 samples at 200 Hz).
pub const ATTITUDE_HISTORY_S: f64 = 0.64;

/// Smallest thrust-to-weight ratio 4bΩ_max²/(mg) the flight design accepts: below it the
/// altitude law and the attitude law cannot both be served at full tilt authority.
pub const MIN_THRUST_TO_WEIGHT: f64 = 1.3;

/// The roll/pitch attitude error [rad] whose Lemma 1 response (M = K e, eq. 15) the rotors
/// must deliver at hover without losing thrust: the mode-2 design's attitude bound.
pub const AUTHORITY_ROLL_PITCH_ERROR_RAD: f64 = 0.15;

/// The yaw error [rad] whose Lemma 1 response the rotors must deliver at hover (yaw has the
/// lowest priority in the allocation, so less is asked of it).
pub const AUTHORITY_YAW_ERROR_RAD: f64 = 0.1;

/// Why the flight design refuses a vehicle: each names the `[vehicle]` keys that decide it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum VehicleError {
    /// The rotors cannot lift the vehicle with margin.
    #[error(
        "thrust-to-weight ratio 4 b Omega_max^2 / (m g) = {ratio:.3} is below {MIN_THRUST_TO_WEIGHT}: \
         the vehicle cannot climb and steer with margin (vehicle.b, vehicle.rotor_speed_max_rad_s, vehicle.m)"
    )]
    ThrustToWeight {
        /// 4bΩ_max²/(mg).
        ratio: f64,
    },
    /// The vehicle cannot hover inside its rotor limits.
    #[error(
        "the hover rotor speed {hover_rad_s:.0} rad/s is outside the rotor limits [{min_rad_s}, {max_rad_s}] rad/s \
         (vehicle.rotor_speed_min_rad_s, vehicle.rotor_speed_max_rad_s, vehicle.b, vehicle.m)"
    )]
    Hover {
        /// √(mg / 4b) [rad/s].
        hover_rad_s: f64,
        /// Ω_min [rad/s].
        min_rad_s: f64,
        /// Ω_max [rad/s].
        max_rad_s: f64,
    },
    /// The rotors cannot deliver the attitude law's moments at hover.
    #[error(
        "{axis} authority at hover is {available_nm:.4} N m, below the {needed_nm:.4} N m the attitude law asks for a \
         {error_rad} rad error (vehicle.{keys})"
    )]
    Authority {
        /// "roll", "pitch" or "yaw".
        axis: &'static str,
        /// Largest moment at hover thrust [N·m].
        available_nm: f64,
        /// K·e of eq. (15) for the reference error [N·m].
        needed_nm: f64,
        /// The reference error [rad].
        error_rad: f64,
        /// The keys that decide it.
        keys: &'static str,
    },
    /// The sampled closed loop of the design is not stable for this vehicle.
    #[error(
        "the flight design is not stable for this vehicle ({0}): check vehicle.m, vehicle.jx, vehicle.jy, \
         vehicle.jz, vehicle.motor_time_constant_s and loop.rate_hz"
    )]
    Design(String),
}

/// What the design check found for a vehicle it can fly.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleReport {
    /// 4bΩ_max²/(mg).
    pub thrust_to_weight: f64,
    /// Hover rotor speed √(mg/4b) [rad/s].
    pub hover_rotor_speed_rad_s: f64,
    /// Largest roll, pitch, yaw moments at hover thrust [N·m].
    pub authority_nm: [f64; 3],
    /// The sampled closed loops' spectra.
    pub analysis: FlightAnalysis,
    /// The attitude-target law's gain and spectrum ([`Actuation::AttitudeTarget`] only).
    pub attitude_target: Option<AttitudeTargetAnalysis>,
}

impl Default for FlightConfig {
    fn default() -> Self {
        Self {
            vehicle: flight_vehicle(),
            loop_rate_hz: 200.0,
            camera: CameraConfig::default(),
            pad: PadConfig::default(),
            detector: DetectorConfig::default(),
            estimator: EstimatorConfig {
                mahony: MahonyConfig {
                    kp: 0.1,
                    ki: 0.01,
                    ..MahonyConfig::default()
                },
                ..EstimatorConfig::default()
            },
            design: FlightDesign {
                // Tighter horizontal position and velocity weights than the generic flight
                // design (Bryson bounds 0.3 m, 0.5 m/s instead of 1 m, 1 m/s): precision
                // landing wants the vehicle held over the marker against gusts.
                state_bounds: [
                    0.3, 0.3, 0.5, // position
                    0.5, 0.5, 1.0, // velocity
                    0.15, 0.15, 0.3, // attitude
                    1.5, 1.5, 1.5, // rates
                ],
                ..FlightDesign::default()
            },
            mission: MissionConfig {
                landed_height_m: DEFAULT_GEAR_HEIGHT_M,
                // Two seconds on the ground for the ground alignment (stack::FlightStack):
                // the mean of 400 gyro samples leaves ≈ 1e-4 rad/s of bias.
                arm_time_s: 2.0,
                // A brisk climb (the search climb's rate): before the marker is seen nothing
                // measures the horizontal drift, which grows with the square of the time in
                // the air, and a pad driving past within 1 m of the start is in the camera's
                // view only once the vehicle is about 2.5 m up by the time it passes
                // (docs/landing.md, moving pad).
                climb_rate_m_s: 1.5,
                search_height_m: 6.0,
                ..MissionConfig::default()
            },
            health: HealthConfig::default(),
            trim_ki_per_s: 0.3,
            trim_limit_m: 0.3,
            disturbance_time_constant_s: 0.1,
            disturbance_deadband_m_s2: 0.15,
            disturbance_limit_m_s2: 3.0,
            vertical_disturbance_time_constant_s: 0.3,
            vertical_disturbance_engage_m_s2: 0.4,
            vertical_disturbance_limit_m_s2: 5.0,
            vertical_disturbance_clearance_m: 0.35,
            actuation: Actuation::Rotors,
        }
    }
}

impl FlightConfig {
    /// Control period [s].
    pub fn tick_s(&self) -> f64 {
        1.0 / self.loop_rate_hz
    }

    /// The controller design for [`Self::vehicle`] at the loop's sample period: the vehicle's
    /// motor lag, and the Bryson moment bounds (given for Table 1's inertia) scaled with the
    /// vehicle's inertia per axis, so the mode-2 LQR asks the same angular accelerations of
    /// any vehicle (for Table 1's inertia the bounds are unchanged).
    pub fn design(&self) -> FlightDesign {
        let table1 = Params::default();
        let mut input_bounds = self.design.input_bounds;
        for (bound, ratio) in input_bounds[1..].iter_mut().zip([
            self.vehicle.jx / table1.jx,
            self.vehicle.jy / table1.jy,
            self.vehicle.jz / table1.jz,
        ]) {
            *bound *= ratio;
        }
        FlightDesign {
            sample_period_s: self.tick_s(),
            motor_time_constant_s: self.vehicle.motor_time_constant_s,
            input_bounds,
            ..self.design
        }
    }

    /// The attitude-target law's design for [`Actuation::AttitudeTarget`] (`None` for
    /// [`Actuation::Rotors`]): the inner loop's τ, the loop's sample period, and the Bryson
    /// bounds, position-error clamp and blend of the mode-2 design ([`Self::design`]) — the
    /// same position, velocity and tilt bounds, the tilt bound as an acceleration g·θ_max —
    /// with the climb-rate gain α/β of Lemma 2's closed loop.
    pub fn attitude_target_design(&self) -> Option<AttitudeTargetDesign> {
        use quadd_dynamics::state::{PHI, THETA, VX, VY, X, Y};
        let Actuation::AttitudeTarget {
            inner_loop_time_constant_s,
        } = self.actuation
        else {
            return None;
        };
        let d = self.design();
        let b = &d.state_bounds;
        let g_tilt = self.vehicle.g * b[THETA].min(b[PHI]);
        Some(AttitudeTargetDesign {
            inner_loop_time_constant_s,
            sample_period_s: self.tick_s(),
            position_bound_m: b[X].min(b[Y]),
            velocity_bound_m_s: b[VX].min(b[VY]),
            acceleration_bound_m_s2: g_tilt,
            command_bound_m_s2: g_tilt,
            max_position_error_m: d.max_position_error_m,
            climb_rate_gain_per_s: d.alpha / d.beta,
            blend_s: profile::flight_supervisor().blend_s,
            computation_delay: d.computation_delay,
            ..AttitudeTargetDesign::default()
        })
    }

    /// The ids of the pad's markers the camera sees whole from the touchdown pose: the centre
    /// of mass `mission.landed_height_m` over the pad origin, level, heading pad north (the
    /// mission turns to it, `mission.align_yaw`). Empty: the last part of the descent is flown
    /// without a fix (a camera mounted away from the centre of mass looks past a marker at the
    /// touchdown point) — a pad for this camera has a marker at the camera's spot,
    /// (north, east) = `camera.mount_position_m`'s (x, y).
    pub fn markers_in_view_at_touchdown(&self) -> Vec<i32> {
        let mut x = quadd_dynamics::State::zeros();
        x[quadd_dynamics::state::Z] = -self.mission.landed_height_m;
        let (r_nc, c) = self.camera.extrinsics().camera_pose_ned(&x);
        let i = &self.camera.intrinsics;
        let inside = |n: f64, e: f64| {
            let p_cam = r_nc.transpose() * (nalgebra::Vector3::new(n, e, 0.0) - c);
            i.project(&p_cam).is_some_and(|uv| {
                uv.x >= 1.0
                    && uv.y >= 1.0
                    && uv.x <= f64::from(i.width) - 2.0
                    && uv.y <= f64::from(i.height) - 2.0
            })
        };
        self.pad
            .markers
            .iter()
            .filter(|m| {
                let h = m.size_m / 2.0;
                [(-h, -h), (-h, h), (h, h), (h, -h)]
                    .iter()
                    .all(|(dn, de)| inside(m.center_north_m + dn, m.center_east_m + de))
            })
            .map(|m| m.id)
            .collect()
    }

    /// Checks that the flight design can fly [`Self::vehicle`]: thrust-to-weight at least
    /// [`MIN_THRUST_TO_WEIGHT`], a hover inside the rotor limits, roll/pitch/yaw authority at
    /// hover for the attitude law's response to [`AUTHORITY_ROLL_PITCH_ERROR_RAD`] /
    /// [`AUTHORITY_YAW_ERROR_RAD`], and the sampled closed loops of both modes stable
    /// ([`profile::flight_config`]); with [`Actuation::AttitudeTarget`] also the attitude-target
    /// law's (a [`VehicleError::Design`] whose message names
    /// `link.inner_loop_time_constant_s`).
    pub fn check_vehicle(&self) -> Result<VehicleReport, VehicleError> {
        let v = &self.vehicle;
        let design = self.design();
        let weight = v.m * v.g;
        let thrust_to_weight = 4.0 * v.b * v.rotor_speed_max_rad_s.powi(2) / weight;
        if thrust_to_weight.is_nan() || thrust_to_weight < MIN_THRUST_TO_WEIGHT {
            return Err(VehicleError::ThrustToWeight {
                ratio: thrust_to_weight,
            });
        }
        let hover_sq = weight / (4.0 * v.b);
        let hover = hover_sq.sqrt();
        if !(hover > v.rotor_speed_min_rad_s && hover < v.rotor_speed_max_rad_s) {
            return Err(VehicleError::Hover {
                hover_rad_s: hover,
                min_rad_s: v.rotor_speed_min_rad_s,
                max_rad_s: v.rotor_speed_max_rad_s,
            });
        }
        // Each axis's largest moment with the hover thrust kept: the mixer's column pattern
        // for that axis, scaled so no rotor leaves [Ω_min², Ω_max²].
        let mixer = Mixer::new(v);
        let room = (mixer.omega_sq_max() - hover_sq).min(hover_sq - mixer.omega_sq_min());
        let h_inv = mixer.h_inv();
        let mut authority_nm = [0.0; 3];
        for (axis, a) in authority_nm.iter_mut().enumerate() {
            // Ω² = Ω_h² + M H⁻¹ e_axis: the largest M keeps every |ΔΩ²| ≤ room.
            let worst = (0..4)
                .map(|i| h_inv[(i, axis + 1)].abs())
                .fold(0.0, f64::max);
            *a = room / worst;
        }
        let (config, analysis) =
            profile::flight_config(v, &design).map_err(|e| VehicleError::Design(e.to_string()))?;
        let k = config.attitude.k();
        for (axis, name, keys, error_rad) in [
            (
                0,
                "roll",
                "l, vehicle.b, vehicle.jx",
                AUTHORITY_ROLL_PITCH_ERROR_RAD,
            ),
            (
                1,
                "pitch",
                "l, vehicle.b, vehicle.jy",
                AUTHORITY_ROLL_PITCH_ERROR_RAD,
            ),
            (2, "yaw", "d, vehicle.jz", AUTHORITY_YAW_ERROR_RAD),
        ] {
            let needed_nm = k[(axis, axis)] * error_rad;
            if authority_nm[axis].is_nan() || authority_nm[axis] < needed_nm {
                return Err(VehicleError::Authority {
                    axis: name,
                    available_nm: authority_nm[axis],
                    needed_nm,
                    error_rad,
                    keys,
                });
            }
        }
        let attitude_target = self
            .attitude_target_design()
            .map(|d| {
                AttitudeTargetLaw::new(&d, config.altitude, v)
                    .map(|(_, a)| a)
                    .map_err(|e| VehicleError::Design(format!("the attitude-target design: {e}")))
            })
            .transpose()?;
        Ok(VehicleReport {
            thrust_to_weight,
            hover_rotor_speed_rad_s: hover,
            authority_nm,
            analysis,
            attitude_target,
        })
    }

    /// The estimator's configuration with its histories long enough for the loop rate: the
    /// Kalman replay ring spans at least [`KALMAN_HISTORY_S`] and the attitude history
    /// [`ATTITUDE_HISTORY_S`] (the estimator steps once per tick), so a fix delayed by up to
    /// [`MAX_CAMERA_LATENCY_S`] is applied at its capture time whatever the rate — a fixed
    /// number of steps would span 32 ms at 2000 Hz, less than the camera's latency.
    pub fn estimator_config(&self) -> EstimatorConfig {
        let steps = |span_s: f64| (span_s * self.loop_rate_hz).ceil() as usize + 1;
        let mut e = self.estimator;
        e.kalman.history_len = e.kalman.history_len.max(steps(KALMAN_HISTORY_S));
        e.attitude_history_len = e.attitude_history_len.max(steps(ATTITUDE_HISTORY_S));
        e
    }

    /// Checks every part.
    pub fn validate(&self) -> Result<(), FlightError> {
        self.vehicle
            .validate()
            .map_err(|e| FlightError::Config(format!("vehicle: {e}")))?;
        if !(self.loop_rate_hz.is_finite() && (10.0..=2000.0).contains(&self.loop_rate_hz)) {
            return Err(FlightError::Config(format!(
                "loop_rate_hz must be in [10, 2000] Hz, got {}",
                self.loop_rate_hz
            )));
        }
        for (k, v) in [
            ("trim_ki_per_s", self.trim_ki_per_s),
            ("trim_limit_m", self.trim_limit_m),
            ("disturbance_limit_m_s2", self.disturbance_limit_m_s2),
            ("disturbance_deadband_m_s2", self.disturbance_deadband_m_s2),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(FlightError::Config(format!(
                    "{k} must be finite and >= 0, got {v}"
                )));
            }
        }
        if !(self.vertical_disturbance_clearance_m.is_finite()
            && self.vertical_disturbance_clearance_m >= 0.0)
        {
            return Err(FlightError::Config(format!(
                "vertical_disturbance_clearance_m must be finite and >= 0 m, got {}",
                self.vertical_disturbance_clearance_m
            )));
        }
        if !(self.disturbance_time_constant_s.is_finite() && self.disturbance_time_constant_s > 0.0)
        {
            return Err(FlightError::Config(format!(
                "disturbance_time_constant_s must be finite and > 0 s, got {}",
                self.disturbance_time_constant_s
            )));
        }
        if let Actuation::AttitudeTarget {
            inner_loop_time_constant_s: tau,
        } = self.actuation
            && !(tau.is_finite() && tau > 0.0 && tau <= MAX_INNER_LOOP_TIME_CONSTANT_S)
        {
            return Err(FlightError::Config(format!(
                "link.inner_loop_time_constant_s must be finite, > 0 s and at most \
                 {MAX_INNER_LOOP_TIME_CONSTANT_S} s (the autopilot's roll/pitch time constant), \
                 got {tau}"
            )));
        }
        self.camera.validate()?;
        if self.camera.latency_s > MAX_CAMERA_LATENCY_S {
            return Err(FlightError::Config(format!(
                "camera latency_s {} s: at most {MAX_CAMERA_LATENCY_S} s (the longest delay the \
                 estimator's histories compensate)",
                self.camera.latency_s
            )));
        }
        self.pad.validate()?;
        self.detector.validate()?;
        self.estimator.validate()?;
        self.mission.validate()?;
        self.health.validate()?;
        Ok(())
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, reason = "tests: a panic is the failure report")]
mod tests {
    use super::*;

    #[test]
    fn the_small_marker_is_in_view_at_touchdown_unless_the_camera_looks_past_it() {
        // GIVEN the default pad and camera: the 8 cm marker at the touchdown point is whole in
        // the view 0.10 m above it (the camera 5 cm below the centre of mass on 0.15 m legs)
        let c = FlightConfig::default();
        assert_eq!(c.markers_in_view_at_touchdown(), vec![1]);
        // WHEN the camera sits 10 cm ahead of the centre of mass, it looks past it,
        let mut ahead = c.clone();
        ahead.camera.extrinsics.offset_body_m = [0.10, 0.0, 0.05];
        assert!(ahead.markers_in_view_at_touchdown().is_empty());
        // AND a marker at the camera's spot (pad north 0.10 m) is in view again.
        ahead.pad.markers[1].center_north_m = 0.10;
        assert_eq!(ahead.markers_in_view_at_touchdown(), vec![1]);
        // A 90° turn about the optical axis keeps the marker under the camera in view.
        ahead.camera.extrinsics.mount_rpy_rad = [0.0, 0.0, std::f64::consts::FRAC_PI_2];
        assert_eq!(ahead.markers_in_view_at_touchdown(), vec![1]);
    }

    #[test]
    fn check_vehicle_reports_the_default_vehicles_margins() {
        let r = FlightConfig::default().check_vehicle().unwrap();
        // 4 b Omega_max^2 / (m g) = 4 * 2.88e-7 * 3690^2 / (0.8 * 9.81)
        assert!(
            (r.thrust_to_weight - 4.0 * 2.88e-7 * 3690.0f64.powi(2) / (0.8 * 9.81)).abs() < 1e-12
        );
        assert!(
            (r.hover_rotor_speed_rad_s - (0.8_f64 * 9.81 / (4.0 * 2.88e-7)).sqrt()).abs() < 1e-9
        );
        assert!(r.analysis.mode1_spectral_radius < 1.0 && r.analysis.mode2_spectral_radius < 1.0);
        // Plus frame: roll authority 2 l b (Omega_max^2 - Omega_h^2) when that side binds.
        let h2 = 0.8_f64 * 9.81 / (4.0 * 2.88e-7);
        let room = (3690.0f64.powi(2) - h2).min(h2 - 800.0f64.powi(2));
        assert!(
            (r.authority_nm[0] - 2.0 * 0.27 * 2.88e-7 * room).abs() < 1e-9,
            "{:?}",
            r.authority_nm
        );
    }
}
