//! Range and consistency checks of a parsed configuration ("parse, don't validate").

use quadd_dynamics::Params;

use crate::{Config, Invalid, LoopSection, MAX_DURATION_S, invalid, landing_defaults};

impl Config {
    /// Every section's checks in file order, then the flight design's; the first failure is
    /// the error.
    pub(crate) fn validate(&self) -> Result<(), Invalid> {
        self.validate_vehicle_and_controller()?;
        self.validate_loop()?;
        self.validate_sim()?;
        self.validate_camera_and_pad()?;
        self.validate_link()?;
        self.validate_mission()?;
        self.validate_failsafe()?;
        self.validate_log()?;
        // The paper profile flies its rigid body on ideal actuators: the flight design's
        // limits are not its own.
        let paper = quadd_sim::ScenarioName::parse(&self.sim.scenario)
            .is_some_and(|s| s.vision().is_none());
        if paper {
            Ok(())
        } else {
            self.check_flight_design()
        }
    }

    /// `[vehicle]` (the rigid body and rotors) and `[controller]` (the gains).
    fn validate_vehicle_and_controller(&self) -> Result<(), Invalid> {
        self.vehicle.validate().map_err(|e| match e {
            quadd_dynamics::ParamsError::Invalid { field, value, why } => {
                invalid(&format!("vehicle.{field}"), format!("{value}: {why}"))
            }
            quadd_dynamics::ParamsError::Toml(m) => invalid("vehicle", m),
        })?;
        let c = &self.controller;
        positive_all("controller.attitude_k_nm_per_rad", &c.attitude_k_nm_per_rad)?;
        positive_all(
            "controller.attitude_b_nm_s_per_rad",
            &c.attitude_b_nm_s_per_rad,
        )?;
        positive_all(
            "controller.altitude_alpha_per_s2",
            &[c.altitude_alpha_per_s2],
        )?;
        positive_all("controller.altitude_beta_per_s", &[c.altitude_beta_per_s])?;
        positive_all("controller.lqr_q_diag", &c.lqr_q_diag)?;
        positive_all("controller.lqr_r_diag", &c.lqr_r_diag)?;
        lqr_weights_solve(&self.vehicle, &c.lqr_q_diag, &c.lqr_r_diag)?;
        non_negative("controller.mode2_switch_time_s", c.mode2_switch_time_s)?;
        non_negative("controller.blend_s", c.blend_s)?;
        positive_all(
            "controller.gust_feedforward_time_constant_s",
            &[c.gust_feedforward_time_constant_s],
        )?;
        non_negative(
            "controller.gust_feedforward_deadband_m_s2",
            c.gust_feedforward_deadband_m_s2,
        )?;
        non_negative(
            "controller.gust_feedforward_limit_m_s2",
            c.gust_feedforward_limit_m_s2,
        )?;
        Ok(())
    }

    /// `[loop]`: the rate, the physics step that divides the period, the real-time settings.
    fn validate_loop(&self) -> Result<(), Invalid> {
        let l = &self.loop_;
        if !(10..=2000).contains(&l.rate_hz) {
            return Err(invalid(
                "loop.rate_hz",
                format!("{}: must be in 10..=2000", l.rate_hz),
            ));
        }
        positive_all("loop.physics_step_s", &[l.physics_step_s])?;
        let ratio = l.period_s() / l.physics_step_s;
        if ratio > quadd_sim::profile::MAX_SUBSTEPS_PER_TICK {
            return Err(invalid(
                "loop.physics_step_s",
                format!(
                    "{}: {ratio:.0} physics steps per tick; at most {} are allowed",
                    l.physics_step_s,
                    quadd_sim::profile::MAX_SUBSTEPS_PER_TICK
                ),
            ));
        }
        if ratio < 0.999_999 || (ratio - ratio.round()).abs() > 1e-6 * ratio {
            return Err(invalid(
                "loop.physics_step_s",
                format!(
                    "{}: the tick period {} s must be a whole number (>= 1) of physics steps",
                    l.physics_step_s,
                    l.period_s()
                ),
            ));
        }
        if !(1..=99).contains(&l.realtime_priority) {
            return Err(invalid(
                "loop.realtime_priority",
                format!("{}: must be in 1..=99", l.realtime_priority),
            ));
        }
        if l.cpu < -2 {
            return Err(invalid("loop.cpu", format!("{}: must be >= -2", l.cpu)));
        }
        let name_ok = !l.instance.is_empty()
            && l.instance.len() <= 64
            && l.instance
                .chars()
                .all(|ch| ch.is_ascii_alphanumeric() || ch == '_' || ch == '-');
        if !name_ok {
            return Err(invalid(
                "loop.instance",
                format!(
                    "{:?}: must be 1..=64 characters of [A-Za-z0-9_-]",
                    l.instance
                ),
            ));
        }
        Ok(())
    }

    /// `[sim]`: the scenario, duration, sensors, gusts, the pad's motion, the integrator.
    fn validate_sim(&self) -> Result<(), Invalid> {
        let s = &self.sim;
        if quadd_sim::ScenarioName::parse(&s.scenario).is_none() {
            return Err(invalid(
                "sim.scenario",
                format!(
                    "{:?}: expected one of {}",
                    s.scenario,
                    quadd_sim::ScenarioName::ALL_NAMES
                ),
            ));
        }
        non_negative("sim.duration_s", s.duration_s)?;
        if s.duration_s > MAX_DURATION_S {
            return Err(invalid(
                "sim.duration_s",
                format!("{}: at most {MAX_DURATION_S} s (one day)", s.duration_s),
            ));
        }
        positive_all("sim.rtol", &[s.rtol])?;
        positive_all("sim.atol", &[s.atol])?;
        positive_all("sim.h_max_s", &[s.h_max_s])?;
        for (key, v) in [
            ("sim.imu_gyro_noise_density", s.imu_gyro_noise_density),
            ("sim.imu_gyro_bias_random_walk", s.imu_gyro_bias_random_walk),
            ("sim.imu_gyro_initial_bias_std", s.imu_gyro_initial_bias_std),
            ("sim.imu_accel_noise_density", s.imu_accel_noise_density),
            (
                "sim.imu_accel_bias_random_walk",
                s.imu_accel_bias_random_walk,
            ),
            (
                "sim.imu_accel_initial_bias_std",
                s.imu_accel_initial_bias_std,
            ),
            ("sim.imu_mag_noise_std_gauss", s.imu_mag_noise_std_gauss),
        ] {
            non_negative(key, v)?;
        }
        finite_all("sim.imu_mag_field_ned_gauss", &s.imu_mag_field_ned_gauss)?;
        non_negative("sim.baro_noise_std_m", s.baro_noise_std_m)?;
        non_negative("sim.baro_resolution_m", s.baro_resolution_m)?;
        positive_all("sim.gust_interval_s", &[s.gust_interval_s])?;
        non_negative("sim.gust_peak_m_s", s.gust_peak_m_s)?;
        positive_all("sim.gust_duration_s", &[s.gust_duration_s])?;
        finite_all("sim.accel_fault_body_m_s2", &s.accel_fault_body_m_s2)?;
        non_negative("sim.accel_fault_after_hover_s", s.accel_fault_after_hover_s)?;
        non_negative("sim.occlusion_duration_s", s.occlusion_duration_s)?;
        non_negative("sim.occlusion_after_descent_s", s.occlusion_after_descent_s)?;
        non_negative("sim.start_offset_max_m", s.start_offset_max_m)?;
        non_negative("sim.hover_settle_s", s.hover_settle_s)?;
        finite_all("sim.pad_yaw_rad", &[s.pad_yaw_rad])?;
        finite_all("sim.pad_yaw_rate_rad_s", &[s.pad_yaw_rate_rad_s])?;
        finite_all("sim.pad_pass_time_s", &[s.pad_pass_time_s])?;
        finite_all("sim.pad_velocity_m_s", &s.pad_velocity_m_s)?;
        if s.pad_velocity_m_s[0].hypot(s.pad_velocity_m_s[1]) > 5.0 {
            return Err(invalid(
                "sim.pad_velocity_m_s",
                format!("{:?}: at most 5 m/s", s.pad_velocity_m_s),
            ));
        }
        if s.pad_yaw_rate_rad_s.abs() > 1.0 {
            return Err(invalid(
                "sim.pad_yaw_rate_rad_s",
                format!("{}: must be in [-1, 1] rad/s", s.pad_yaw_rate_rad_s),
            ));
        }
        non_negative("sim.hidden_marker_below_m", s.hidden_marker_below_m)?;
        let pad = &self.pad;
        if let Some(id) = s
            .hidden_marker_ids
            .iter()
            .find(|&&id| pad.marker(id).is_none())
        {
            let ids: Vec<i32> = pad.markers.iter().map(|m| m.id).collect();
            return Err(invalid(
                "sim.hidden_marker_ids",
                format!("{id}: not a marker of the pad (ids {ids:?})"),
            ));
        }
        if !(s.rtol > 0.0 && s.rtol <= 1e-2) {
            return Err(invalid(
                "sim.rtol",
                format!("{}: must be in (0, 1e-2]", s.rtol),
            ));
        }
        if !(s.atol > 0.0 && s.atol <= 1e-2) {
            return Err(invalid(
                "sim.atol",
                format!("{}: must be in (0, 1e-2]", s.atol),
            ));
        }
        let h_min = quadd_dynamics::integrate::AdaptiveConfig::default().h_min;
        if !(s.h_max_s >= 1e3 * h_min && s.h_max_s <= 1.0) {
            return Err(invalid(
                "sim.h_max_s",
                format!(
                    "{}: must be in [{}, 1] s (the integrator's smallest step is {h_min} s)",
                    s.h_max_s,
                    1e3 * h_min,
                ),
            ));
        }
        Ok(())
    }

    /// `[camera]` (rate, mount, latency, intrinsics) and `[pad]`.
    fn validate_camera_and_pad(&self) -> Result<(), Invalid> {
        let cam = &self.camera;
        if !(cam.rate_hz.is_finite()
            && cam.rate_hz > 0.0
            && cam.rate_hz <= f64::from(self.loop_.rate_hz))
        {
            return Err(invalid(
                "camera.rate_hz",
                format!("{}: must be in (0, loop.rate_hz]", cam.rate_hz),
            ));
        }
        for (key, v) in [
            ("camera.width_px", cam.width_px),
            ("camera.height_px", cam.height_px),
        ] {
            if !(16..=8192).contains(&v) {
                return Err(invalid(key, format!("{v}: must be in 16..=8192 px")));
            }
        }
        positive_all("camera.fx_px", &[cam.fx_px])?;
        positive_all("camera.fy_px", &[cam.fy_px])?;
        finite_all("camera.cx_px", &[cam.cx_px])?;
        finite_all("camera.cy_px", &[cam.cy_px])?;
        finite_all("camera.distortion", &cam.distortion)?;
        finite_all("camera.mount_position_m", &cam.mount_position_m)?;
        if cam.mount_position_m.iter().any(|v| v.abs() > 2.0) {
            return Err(invalid(
                "camera.mount_position_m",
                format!(
                    "{:?}: at most 2 m from the centre of mass",
                    cam.mount_position_m
                ),
            ));
        }
        finite_all("camera.mount_rpy_rad", &cam.mount_rpy_rad)?;
        if cam.mount_rpy_rad[1].abs() >= 1.5 {
            return Err(invalid(
                "camera.mount_rpy_rad",
                "pitch must stay clear of the Euler singularity (|pitch| < 1.5 rad)",
            ));
        }
        non_negative("camera.latency_s", cam.latency_s)?;
        if cam.latency_s > quadd_flight::config::MAX_CAMERA_LATENCY_S {
            return Err(invalid(
                "camera.latency_s",
                format!(
                    "{} s: at most {} s (the longest delay the estimator's histories compensate)",
                    cam.latency_s,
                    quadd_flight::config::MAX_CAMERA_LATENCY_S
                ),
            ));
        }
        if let Err(e) = self.camera.from_keys().intrinsics.validate() {
            return Err(invalid("camera.fx_px", e.to_string()));
        }
        self.pad.validate().map_err(|e| {
            let key = if e.to_string().contains("dictionary") {
                "pad.dictionary"
            } else {
                "pad.markers"
            };
            invalid(key, e.to_string())
        })?;
        Ok(())
    }

    /// `[link]`: normalization, rates, the line budget, the MAVLink ids.
    fn validate_link(&self) -> Result<(), Invalid> {
        if let Some(t) = self.link.thrust_max_n {
            positive_all("link.thrust_max_n", &[t])?;
        }
        if let Some(m) = &self.link.moment_max_nm {
            positive_all("link.moment_max_nm", m)?;
        }
        self.checked_truth_vehicle()?;
        if let Some(lat) = self.checked_truth_camera_latency_s()? {
            non_negative("truth.camera_latency_s", lat)?;
        }
        if self.link.baud == 0 {
            return Err(invalid("link.baud", "0: must be > 0"));
        }
        if let Some(h) = self.link.hover_thrust
            && !(h.is_finite() && h > 0.0 && h < 1.0)
        {
            return Err(invalid(
                "link.hover_thrust",
                format!("{h}: must be in (0, 1) (a fraction of full thrust)"),
            ));
        }
        if let Some(tau) = self.link.inner_loop_time_constant_s
            && !(tau.is_finite() && tau > 0.045 && tau <= 2.0)
        {
            return Err(invalid(
                "link.inner_loop_time_constant_s",
                format!(
                    "{tau}: must be in (0.045, 2] s (slower than the 25 rad/s rate loop it sits \
                     on, and not so slow that no outer loop can ride on it)"
                ),
            ));
        }
        for (key, hz) in [
            ("link.imu_rate_hz", self.link.imu_rate_hz),
            ("link.baro_rate_hz", self.link.baro_rate_hz),
        ] {
            if !(hz.is_finite() && (1.0..=1000.0).contains(&hz)) {
                return Err(invalid(key, format!("{hz}: must be in [1, 1000] Hz")));
            }
        }
        {
            use quadd_link::{Autopilot, CommandProfile};
            match (self.link.profile, self.link.autopilot) {
                (CommandProfile::Torque, a @ (Autopilot::Px4 | Autopilot::ArduPilot)) => {
                    return Err(invalid(
                        "link.profile",
                        format!(
                            "\"torque\" with link.autopilot = \"{}\": {} does not accept \
                             SET_ACTUATOR_CONTROL_TARGET torque setpoints (PX4 dropped direct \
                             actuator control from offboard mode in v1.14, ArduPilot never had \
                             it); use profile = \"attitude\" or \"landing-target\"",
                            a.as_str(),
                            if a == Autopilot::Px4 {
                                "PX4"
                            } else {
                                "ArduPilot"
                            }
                        ),
                    ));
                }
                (CommandProfile::LandingTarget, Autopilot::Generic) => {
                    return Err(invalid(
                        "link.profile",
                        "\"landing-target\" needs the autopilot's own precision landing: set \
                         link.autopilot = \"px4\" or \"ardupilot\"",
                    ));
                }
                _ => {}
            }
        }
        if self.link.request_message_rates {
            let need = crate::downlink::downlink_bytes_per_s(self);
            let have = f64::from(self.link.baud) / 10.0;
            if need > 0.8 * have {
                return Err(invalid(
                    "link.imu_rate_hz",
                    format!(
                        "{} Hz IMU and {} Hz barometer telemetry need {need:.0} B/s, more than \
                         80 % of the {have:.0} B/s link.baud = {} carries: lower the rates or \
                         raise the baud rate",
                        self.link.imu_rate_hz, self.link.baro_rate_hz, self.link.baud
                    ),
                ));
            }
        }
        if self.link.system_id == 0 || self.link.vehicle_system_id == 0 {
            return Err(invalid(
                if self.link.system_id == 0 {
                    "link.system_id"
                } else {
                    "link.vehicle_system_id"
                },
                "0: MAVLink system ids are 1..255 (0 is broadcast)",
            ));
        }
        Ok(())
    }

    /// `[mission]`: heights, the examples' settings.
    fn validate_mission(&self) -> Result<(), Invalid> {
        let m = &self.mission;
        if !(m.hover_height_m.is_finite() && m.hover_height_m > 0.0 && m.hover_height_m <= 20.0) {
            return Err(invalid(
                "mission.hover_height_m",
                format!("{}: must be in (0, 20]", m.hover_height_m),
            ));
        }
        if let Err(quadd_controller::ControllerError::Invalid { what, why }) =
            self.landing_mission(landing_defaults()).validate()
        {
            return Err(invalid(what, why));
        }
        finite_all("mission.example1_attitude_rad", &m.example1_attitude_rad)?;
        if m.example1_attitude_rad[1].abs() >= 1.5 {
            return Err(invalid(
                "mission.example1_attitude_rad",
                "theta must stay clear of the Euler singularity (|theta| < 1.5 rad)",
            ));
        }
        finite_all("mission.example1_z_m", &[m.example1_z_m])?;
        finite_all("mission.example2_torque_nm", &m.example2_torque_nm)?;
        non_negative("mission.example2_torque_start_s", m.example2_torque_start_s)?;
        if !(m.example2_torque_end_s.is_finite()
            && m.example2_torque_end_s >= m.example2_torque_start_s)
        {
            return Err(invalid(
                "mission.example2_torque_end_s",
                format!(
                    "{}: must be finite and >= example2_torque_start_s",
                    m.example2_torque_end_s
                ),
            ));
        }
        Ok(())
    }

    /// `[failsafe]`.
    fn validate_failsafe(&self) -> Result<(), Invalid> {
        let f = &self.failsafe;
        if !(f.max_tilt_rad > 0.0 && f.max_tilt_rad < 1.5) {
            return Err(invalid(
                "failsafe.max_tilt_rad",
                format!("{}: must be in (0, 1.5)", f.max_tilt_rad),
            ));
        }
        positive_all("failsafe.imu_timeout_s", &[f.imu_timeout_s])?;
        if !(f.link_lost_after_s.is_finite() && f.link_lost_after_s > 0.0) {
            return Err(invalid(
                "failsafe.link_lost_after_s",
                format!("{}: must be finite and > 0", f.link_lost_after_s),
            ));
        }
        if !(f.land_timeout_s > 0.0 && f.land_timeout_s <= 3600.0) {
            return Err(invalid(
                "failsafe.land_timeout_s",
                format!("{}: must be in (0, 3600] s", f.land_timeout_s),
            ));
        }
        if f.max_consecutive_deadline_misses == 0 {
            return Err(invalid(
                "failsafe.max_consecutive_deadline_misses",
                "0: must be >= 1",
            ));
        }
        Ok(())
    }

    /// `[log]`: the recorder.
    fn validate_log(&self) -> Result<(), Invalid> {
        let g = &self.log;
        if g.chunk_size_bytes < 1024 {
            return Err(invalid(
                "log.chunk_size_bytes",
                format!("{}: must be >= 1024", g.chunk_size_bytes),
            ));
        }
        if !(1..=19).contains(&g.zstd_level) {
            return Err(invalid(
                "log.zstd_level",
                format!("{}: must be in 1..=19", g.zstd_level),
            ));
        }
        if g.queue_capacity_ticks < 16 {
            return Err(invalid(
                "log.queue_capacity_ticks",
                format!("{}: must be >= 16", g.queue_capacity_ticks),
            ));
        }
        if !(1..=100).contains(&g.image_jpeg_quality) {
            return Err(invalid(
                "log.image_jpeg_quality",
                format!("{}: must be in 1..=100", g.image_jpeg_quality),
            ));
        }
        Ok(())
    }

    /// The flight design's check of `[vehicle]` at this loop rate, for every scenario but the
    /// paper's examples (`sim.scenario`)
    /// ([`quadd_flight::FlightConfig::check_vehicle`]): a vehicle it cannot fly is refused here,
    /// naming the keys, never found out in the air.
    pub(crate) fn check_flight_design(&self) -> Result<(), Invalid> {
        use quadd_flight::config::VehicleError;
        // The stack that flies: the same FlightConfig every front end builds.
        let flight = crate::vision::sim_config(self).stack;
        flight.check_vehicle().map(|_| ()).map_err(|e| {
            let key = match &e {
                VehicleError::ThrustToWeight { .. } => "vehicle.b",
                VehicleError::Hover { .. } => "vehicle.rotor_speed_min_rad_s",
                VehicleError::Authority { axis: "yaw", .. } => "vehicle.d",
                VehicleError::Authority { .. } => "vehicle.l",
                VehicleError::Design(why)
                    if why.contains(quadd_controller::attitude_target::INNER_LOOP_KEY) =>
                {
                    quadd_controller::attitude_target::INNER_LOOP_KEY
                }
                VehicleError::Design(why) => {
                    // The same vehicle at the default loop rate: if that design is stable,
                    // the rate is what the design cannot fly, not the vehicle.
                    let default_rate_hz = LoopSection::default().rate_hz;
                    let mut at_default = flight.clone();
                    at_default.loop_rate_hz = f64::from(default_rate_hz);
                    if self.loop_.rate_hz != default_rate_hz && at_default.check_vehicle().is_ok() {
                        return invalid(
                            "loop.rate_hz",
                            format!(
                                "{} Hz: the flight design is not stable at this rate (it is at \
                                 {} Hz): raise loop.rate_hz ({why})",
                                flight.loop_rate_hz, at_default.loop_rate_hz
                            ),
                        );
                    }
                    "vehicle.m"
                }
            };
            invalid(key, e.to_string())
        })
    }
}

/// The default vehicle ([`quadd_flight::config::flight_vehicle`]) with the keys `given`.
pub(crate) fn vehicle_over_defaults(given: &toml::Table) -> Result<Params, String> {
    let mut table = toml::Table::try_from(quadd_flight::config::flight_vehicle())
        .map_err(|e| format!("cannot serialize the default vehicle: {e}"))?;
    for (k, v) in given {
        table.insert(k.clone(), v.clone());
    }
    toml::Value::Table(table)
        .try_into()
        .map_err(|e: toml::de::Error| e.message().trim().to_string())
}

/// Keys that moved to another section: a file that still has one is refused, naming the new
/// key (the `[vision]` section became `[camera]` and `[pad]`).
pub(crate) fn moved_keys(table: &toml::Table) -> Result<(), Invalid> {
    let Some(vision) = table.get("vision") else {
        return Ok(());
    };
    let pad = "the pad is `[pad]`: `dictionary` and `[[pad.markers]]` with `id`, `size_m`, \
               `north_m`, `east_m` (docs/vehicle.md)";
    let Some(keys) = vision.as_table() else {
        return Err(invalid(
            "vision",
            "the section moved: the camera is `[camera]`, the pad `[pad]`",
        ));
    };
    let Some(key) = keys.keys().next() else {
        return Err(invalid(
            "vision",
            "the section moved: the camera is `[camera]`, the pad `[pad]`",
        ));
    };
    let message = match key.as_str() {
        "marker_id" | "marker_size_m" => format!("moved: {pad}"),
        "calibration_file" => "moved: now `camera.calibration_file`".into(),
        "camera_rate_hz" => "moved: now `camera.rate_hz`".into(),
        _ => "the section moved: the camera is `[camera]`, the pad `[pad]`".into(),
    };
    Err(invalid(&format!("vision.{key}"), message))
}

pub(crate) fn positive_all(key: &str, values: &[f64]) -> Result<(), Invalid> {
    match values.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
        Some(v) => Err(invalid(key, format!("{v}: must be finite and > 0"))),
        None => Ok(()),
    }
}

/// The mode-2 LQR weights are checked by designing the gain they give (the continuous Riccati
/// equation of `paper_controller`, on the configured vehicle's hover linearization), so weights
/// that are positive but break the solver (1e-300, 1e300: an ill-conditioned Hamiltonian, a
/// residual over the tolerance) are a configuration error naming the key, not a solver error
/// at start. The culprit is found by solving again with one side at its default (I).
pub(crate) fn lqr_weights_solve(
    vehicle: &Params,
    q: &[f64; 12],
    r: &[f64; 4],
) -> Result<(), Invalid> {
    use nalgebra::{SMatrix, SVector};
    use quadd_controller::mode2::lqr_gain;
    let solve = |q: &[f64; 12], r: &[f64; 4]| {
        lqr_gain(
            vehicle,
            &SMatrix::from_diagonal(&SVector::<f64, 12>::from(*q)),
            &SMatrix::from_diagonal(&SVector::<f64, 4>::from(*r)),
        )
        .map(|_| ())
    };
    let Err(e) = solve(q, r) else {
        return Ok(());
    };
    let (key, values) = if solve(&[1.0; 12], r).is_err() {
        ("controller.lqr_r_diag", format!("{r:?}"))
    } else if solve(q, &[1.0; 4]).is_err() {
        ("controller.lqr_q_diag", format!("{q:?}"))
    } else {
        (
            "controller.lqr_r_diag",
            format!("{r:?} with lqr_q_diag = {q:?}"),
        )
    };
    Err(invalid(
        key,
        format!(
            "{values}: the mode-2 LQR cannot be designed with these weights ({e}); keep the \
             weights within a few orders of magnitude of 1"
        ),
    ))
}

pub(crate) fn finite_all(key: &str, values: &[f64]) -> Result<(), Invalid> {
    match values.iter().find(|v| !v.is_finite()) {
        Some(v) => Err(invalid(key, format!("{v}: must be finite"))),
        None => Ok(()),
    }
}

pub(crate) fn non_negative(key: &str, v: f64) -> Result<(), Invalid> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(invalid(key, format!("{v}: must be finite and >= 0")))
    }
}
