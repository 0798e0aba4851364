//! What the configuration implies: the truth vehicle, the landing mission, normalizations.

use std::fmt::Write as _;

use quadd_dynamics::Params;

use crate::{Config, Invalid, KEYS, SECTIONS, TRUTH_CAMERA_LATENCY, invalid};

impl Config {
    /// A warning when no pad marker is whole in the camera's view at touchdown
    /// ([`quadd_flight::FlightConfig::markers_in_view_at_touchdown`]): the last part of the
    /// descent would be flown blind. `None` when one is.
    pub fn touchdown_view_warning(&self) -> Option<String> {
        let stack = crate::vision::sim_config(self).stack;
        if !stack.markers_in_view_at_touchdown().is_empty() {
            return None;
        }
        let [n, e, _] = self.camera.mount_position_m;
        Some(format!(
            "warning: no marker of the pad is whole in the camera's view at touchdown (the camera \
             at `camera.mount_position_m` = {:?} looks past the `[[pad.markers]]`): the end of the \
             descent is flown without a fix. Put a marker small enough to fit the view at the \
             camera's spot, pad (north, east) = ({n:.3}, {e:.3}) m (docs/vehicle.md)",
            self.camera.mount_position_m
        ))
    }

    /// The torque profile's command normalization: `link.thrust_max_n` / `link.moment_max_nm`
    /// where set, else derived from `[vehicle]` (docs/vehicle.md,
    /// `quadd_link::command::Normalization::from_params`).
    pub fn torque_normalization(&self) -> quadd_link::command::Normalization {
        let derived = quadd_link::command::Normalization::from_params(&self.vehicle);
        quadd_link::command::Normalization {
            thrust_max_n: self.link.thrust_max_n.unwrap_or(derived.thrust_max_n),
            moment_max_nm: self.link.moment_max_nm.unwrap_or(derived.moment_max_nm),
        }
    }

    /// Refuses a configuration a simulated vision run cannot fly as it says: the
    /// landing-target profile's landing is the autopilot's own precision landing, which only
    /// the emulator (`quadd emulate --autopilot px4|ardupilot`) and a vehicle have.
    pub fn check_simulated_profile(&self) -> Result<(), String> {
        if self.link.profile == quadd_link::CommandProfile::LandingTarget {
            return Err(
                "`link.profile` = \"landing-target\" is flown by the autopilot's own precision \
                 landing, which the simulation does not have: rehearse it with `quadd emulate \
                 --pty --camera-port 0 --autopilot px4|ardupilot` and `quadd --hardware` \
                 (docs/hardware.md), or simulate the torque or attitude profile"
                    .into(),
            );
        }
        Ok(())
    }

    /// The attitude profile's normalized hover thrust: `link.hover_thrust`, else m g / (4 b
    /// Ω_max²) of `[vehicle]` (the torque profile's throttle at hover).
    pub fn hover_thrust(&self) -> f64 {
        self.link
            .hover_thrust
            .unwrap_or_else(|| self.vehicle.hover_thrust() / self.vehicle.max_thrust())
    }

    /// The attitude profile's inner-loop time constant [s]: `link.inner_loop_time_constant_s`,
    /// else that of the autopilot's default attitude gains.
    pub fn inner_loop_time_constant_s(&self) -> f64 {
        self.link
            .inner_loop_time_constant_s
            .unwrap_or_else(|| match self.link.autopilot {
                quadd_link::Autopilot::Px4 => {
                    quadd_dynamics::inner_loop::AttitudeLoop::px4().time_constant_s()
                }
                quadd_link::Autopilot::ArduPilot => {
                    quadd_dynamics::inner_loop::AttitudeLoop::ardupilot().time_constant_s()
                }
                quadd_link::Autopilot::Generic => 0.2,
            })
    }

    /// The vehicle the paper profile (Examples 1–3) flies: `[vehicle]`'s rigid body (m, l, J,
    /// b, d, g, rotor limits, frame) with ideal actuators — no motor lag, drag or ground
    /// effect, as the paper's model (§2) and the paper profile (docs/paper.md) define it.
    pub fn paper_vehicle(&self) -> Params {
        Params {
            motor_time_constant_s: 0.0,
            linear_drag_n_s_per_m: [0.0; 3],
            ground_effect: false,
            ..self.vehicle
        }
    }

    /// The simulated vehicle: `[vehicle]` with the `[truth]` section's vehicle keys on top
    /// (`[truth]` absent: the vehicle itself). Errors name the `truth.` key.
    ///
    /// A loaded [`Config`] has been checked; one changed in code since falls back to
    /// `[vehicle]` where `[truth]` no longer fits it ([`Config::check`] reports why).
    pub fn truth_vehicle(&self) -> Params {
        self.checked_truth_vehicle().unwrap_or(self.vehicle)
    }

    pub(crate) fn checked_truth_vehicle(&self) -> Result<Params, Invalid> {
        let overrides: Vec<(&String, &toml::Value)> = self
            .truth
            .iter()
            .filter(|(k, _)| k.as_str() != TRUTH_CAMERA_LATENCY)
            .collect();
        if overrides.is_empty() {
            return Ok(self.vehicle);
        }
        let mut table = toml::Table::try_from(self.vehicle)
            .map_err(|e| invalid("truth", format!("cannot serialize [vehicle]: {e}")))?;
        for (k, v) in &overrides {
            if !table.contains_key(k.as_str()) {
                return Err(invalid(
                    &format!("truth.{k}"),
                    format!(
                        "unknown key: [truth] takes the [vehicle] keys ({}) and {TRUTH_CAMERA_LATENCY}",
                        table
                            .keys()
                            .map(String::as_str)
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                ));
            }
            table.insert((*k).clone(), (*v).clone());
        }
        let params: Params =
            toml::Value::Table(table)
                .try_into()
                .map_err(|e: toml::de::Error| {
                    let key = overrides
                        .first()
                        .map_or("truth".to_string(), |(k, _)| format!("truth.{k}"));
                    invalid(&key, e.message().trim().to_string())
                })?;
        params.validate().map_err(|e| match e {
            quadd_dynamics::ParamsError::Invalid { field, value, why } => {
                invalid(&format!("truth.{field}"), format!("{value}: {why}"))
            }
            quadd_dynamics::ParamsError::Toml(m) => invalid("truth", m),
        })?;
        Ok(params)
    }

    /// `truth.camera_latency_s`, if set [s] (a checked configuration's: a non-number is
    /// refused at load).
    pub fn truth_camera_latency_s(&self) -> Option<f64> {
        self.checked_truth_camera_latency_s().ok().flatten()
    }

    pub(crate) fn checked_truth_camera_latency_s(&self) -> Result<Option<f64>, Invalid> {
        match self.truth.get(TRUTH_CAMERA_LATENCY) {
            None => Ok(None),
            Some(v) => v
                .as_float()
                .or_else(|| v.as_integer().map(|i| i as f64))
                .map(Some)
                .ok_or_else(|| {
                    invalid(
                        "truth.camera_latency_s",
                        format!("{v}: must be a number [s]"),
                    )
                }),
        }
    }

    /// The landing mission of `hover`, `landing` and `--hardware` under this configuration:
    /// `base` (the flight stack's mission, e.g. with its gear height) with the `[mission]` keys.
    pub fn landing_mission(
        &self,
        base: quadd_controller::mission::MissionConfig,
    ) -> quadd_controller::mission::MissionConfig {
        let m = &self.mission;
        quadd_controller::mission::MissionConfig {
            hover_height_m: m.hover_height_m,
            climb_rate_m_s: m.climb_rate_m_s,
            acquire_timeout_s: m.acquire_timeout_s,
            search_height_m: m.search_height_m,
            search_yaw_rate_rad_s: m.search_yaw_rate_rad_s,
            search_timeout_s: m.search_timeout_s,
            centred_tolerance_m: m.centred_tolerance_m,
            hover_hold_s: m.hover_hold_s,
            descent_rate_m_s: m.descent_rate_m_s,
            final_descent_rate_m_s: m.final_descent_rate_m_s,
            slow_height_m: m.slow_height_m,
            descent_max_error_m: m.descent_max_error_m,
            marker_lost_after_s: m.marker_lost_after_s,
            land_in_place_after_s: m.land_in_place_after_s,
            align_yaw: m.align_yaw,
            align_yaw_rate_rad_s: m.align_yaw_rate_rad_s,
            align_yaw_tolerance_rad: m.align_yaw_tolerance_rad,
            landed_height_m: m.landed_height_m,
            ..base
        }
    }

    /// The configuration as a log records it: the calibration file's intrinsics written into
    /// the `[camera]` keys (and `calibration_file` emptied), so that a replay of the log needs
    /// no file outside it and flies the intrinsics the run flew.
    #[must_use]
    pub fn resolved(&self) -> Config {
        let mut c = self.clone();
        if let Some(i) = self.camera.calibrated {
            let cam = &mut c.camera;
            (cam.fx_px, cam.fy_px, cam.cx_px, cam.cy_px) = (i.fx, i.fy, i.cx, i.cy);
            (cam.width_px, cam.height_px, cam.distortion) = (i.width, i.height, i.distortion);
            cam.calibration_file.clear();
            cam.calibrated = None;
        }
        c
    }

    /// The full configuration as TOML, every key preceded by its documentation.
    pub fn to_documented_toml(&self) -> String {
        let table = toml::Table::try_from(self).unwrap_or_default();
        let mut out = String::from(
            "# quadd configuration (all keys with their defaults; units in the name or comment).\n",
        );
        for section in SECTIONS {
            let _ = write!(out, "\n[{section}]\n");
            let values = table.get(section).and_then(toml::Value::as_table);
            for (s, key, doc) in KEYS {
                if *s != section {
                    continue;
                }
                match values.and_then(|t| t.get(*key)) {
                    Some(v) => {
                        let _ = write!(out, "# {doc}\n{key} = {v}\n");
                    }
                    None => {
                        let _ = write!(out, "# {doc}\n# {key} = (unset)\n");
                    }
                }
            }
            if section == "truth" {
                for (key, v) in self
                    .truth
                    .iter()
                    .filter(|(k, _)| *k != TRUTH_CAMERA_LATENCY)
                {
                    let _ = writeln!(out, "{key} = {v}");
                }
            }
        }
        out
    }
}
