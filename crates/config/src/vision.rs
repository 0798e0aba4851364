//! The vision scenarios' simulated loop under the configuration: the one mapping from the TOML
//! to `quadd_sim`'s [`SimConfig`] and [`VisionOptions`] that `quadd --sim`, replay and
//! `quadrs.run_scenario(..., config=...)` share.

use quadd_log::recorder::ImageLogConfig;
use quadd_sim::SimConfig;
use quadd_sim::faults::{AccelFault, FaultSchedule, Occlusion};
use quadd_sim::scenario::{VisionOptions, VisionScenario};

use crate::Config;

/// The simulated loop under `config`: `quadd_sim::SimConfig`'s defaults (the "paper-like"
/// profile) with the configured vehicle (the stack's design: `[vehicle]`; the simulated truth:
/// `[vehicle]` under `[truth]`), the `[camera]` and `[pad]`, the daemon's `loop.rate_hz` (the
/// tick and the controller design's sample period), `loop.physics_step_s`, the `sim.imu_*`,
/// `sim.baro_*`, `sim.gust*`, `sim.camera`, `sim.hidden_marker_*` and `sim.pad_*` keys (the
/// pad's true pose and motion), the landing mission's `[mission]` keys
/// ([`Config::landing_mission`]) and `failsafe.imu_timeout_s`.
pub fn sim_config(config: &Config) -> SimConfig {
    let s = &config.sim;
    let mut cfg = SimConfig {
        params: config.truth_vehicle(),
        camera_latency_s: config.truth_camera_latency_s(),
        physics_step_s: config.loop_.physics_step_s,
        imu: s.imu(),
        gusts: s.gusts,
        gust_interval_s: s.gust_interval_s,
        gust_peak_m_s: s.gust_peak_m_s,
        gust_duration_s: s.gust_duration_s,
        pad_yaw_rad: s.pad_yaw_rad,
        pad_velocity_m_s: s.pad_velocity_m_s,
        pad_yaw_rate_rad_s: s.pad_yaw_rate_rad_s,
        pad_pass_time_s: s.pad_pass_time_s,
        camera: s.camera,
        hidden_marker_ids: s.hidden_marker_ids.clone(),
        hidden_marker_below_m: s.hidden_marker_below_m,
        ..SimConfig::default()
    };
    cfg.baro.noise_std_m = s.baro_noise_std_m;
    cfg.baro.resolution_m = s.baro_resolution_m;
    cfg.stack.vehicle = config.vehicle;
    cfg.stack.loop_rate_hz = f64::from(config.loop_.rate_hz);
    cfg.stack.camera = config.camera.camera_config();
    cfg.stack.pad = config.pad.clone();
    cfg.stack.mission = config.landing_mission(cfg.stack.mission);
    // The vehicle stands on the gear the mission expects.
    cfg.gear_height_m = config.mission.landed_height_m;
    cfg.stack.health.imu_timeout_s = config.failsafe.imu_timeout_s;
    cfg.stack.disturbance_time_constant_s = config.controller.gust_feedforward_time_constant_s;
    cfg.stack.disturbance_deadband_m_s2 = config.controller.gust_feedforward_deadband_m_s2;
    cfg.stack.disturbance_limit_m_s2 = config.controller.gust_feedforward_limit_m_s2;
    // The attitude profile: the stack flies an attitude target designed for the autopilot's
    // inner loop, and the simulated vehicle has that autopilot's attitude loop.
    if config.link.profile == quadd_link::CommandProfile::Attitude {
        let tau = config.inner_loop_time_constant_s();
        cfg.stack.actuation = quadd_flight::Actuation::AttitudeTarget {
            inner_loop_time_constant_s: tau,
        };
        cfg.autopilot_inner_loop = Some(simulated_inner_loop(config.link.autopilot, tau));
    }
    cfg
}

/// The attitude loop of the simulated autopilot: PX4's or ArduPilot's default gains
/// (`quadd_dynamics::inner_loop`), a generic one with the configured time constant `tau_s`.
pub fn simulated_inner_loop(
    autopilot: quadd_link::Autopilot,
    tau_s: f64,
) -> quadd_dynamics::inner_loop::AttitudeLoop {
    use quadd_dynamics::inner_loop::AttitudeLoop;
    match autopilot {
        quadd_link::Autopilot::Px4 => AttitudeLoop::px4(),
        quadd_link::Autopilot::ArduPilot => AttitudeLoop::ardupilot(),
        quadd_link::Autopilot::Generic => AttitudeLoop::with_time_constant(tau_s),
    }
}

/// The one definition of a vision run under `config` — the daemon flies it, and
/// `quadrs.run_scenario(name, config=...)` starts from it: seed `sim.seed`, length
/// `duration_s` (0: `sim.duration_s`, and if that is 0 too the scenario's own), start offset
/// drawn within `sim.start_offset_max_m`, hover window after `sim.hover_settle_s`, and the
/// fault schedule of `sim.occlusion_*` (in the descent) and `sim.accel_fault_*` (in the hover).
pub fn vision_options(scenario: VisionScenario, config: &Config, duration_s: f64) -> VisionOptions {
    let s = &config.sim;
    let duration = if duration_s > 0.0 {
        duration_s
    } else {
        s.duration_s
    };
    let mut o = VisionOptions::new(scenario);
    o.config = sim_config(config);
    o.seed = s.seed;
    o.duration_s = (duration > 0.0).then_some(duration);
    o.start_offset_max_m = s.start_offset_max_m;
    o.hover_settle_s = s.hover_settle_s;
    o.record_trace = false;
    o.faults = FaultSchedule {
        occlusion: (s.occlusion_duration_s > 0.0).then_some(Occlusion {
            phase: quadd_controller::mission::Phase::Descend,
            after_phase_s: s.occlusion_after_descent_s,
            duration_s: s.occlusion_duration_s,
        }),
        accel_fault: s
            .accel_fault_body_m_s2
            .iter()
            .any(|v| *v != 0.0)
            .then_some(AccelFault {
                phase: quadd_controller::mission::Phase::Hover,
                after_phase_s: s.accel_fault_after_hover_s,
                offset_body_m_s2: s.accel_fault_body_m_s2,
            }),
    };
    o
}

/// The image logging of `scenario` under `config` (`None`: `log.image_every_n_frames` is 0).
pub fn image_log_config(config: &Config) -> Option<ImageLogConfig> {
    let intr = sim_config(config).stack.camera.intrinsics;
    (config.log.image_every_n_frames > 0).then(|| ImageLogConfig {
        width: u32::try_from(intr.width).unwrap_or(0),
        height: u32::try_from(intr.height).unwrap_or(0),
        format: config.log.image_format,
        jpeg_quality: config.log.image_jpeg_quality,
    })
}
