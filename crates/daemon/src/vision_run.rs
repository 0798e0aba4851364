//! The vision scenarios `hover` and `landing` (paper §6.3) on the daemon's executor: the
//! `quadd-sim` crate's truth world (flight-profile plant with rotor limits, motor lag, ground
//! effect and contact, IMU, barometer, synthetic camera with latency) and its onboard flight
//! stack (ArUco detection, Mahony + Kalman estimator, mission state machine, two-mode flight
//! controller, allocation), driven stage by stage at 200 Hz:
//!
//! 1. **sensors in** — `VisionWorld::sense` (IMU every tick, barometer and camera when due);
//! 2. **vision** — detection on the delivered frame (inside `FlightStack::tick`);
//! 3. **estimator** — IMU, barometer and latency-compensated marker updates;
//! 4. **supervisor / controller** — mission setpoint, two-mode controller on the *estimate*;
//! 5. **allocation** — rotor speeds within the rotor limits;
//! 6. **actuators out** — the rotor speeds held over the tick's physics steps (zero-order hold).
//!
//! The control loop never sees truth; `/truth/state` is logged beside `/estimate/state`.
//! `/vision/marker` is written per processed camera frame with the detection result, and the
//! frame itself goes to iceoryx2's `camera/image` ([`quadd_log::topics::CameraFrame`]) and, every
//! `log.image_every_n_frames`-th frame, to the log's `/camera/image` (encoded by the recorder
//! thread). The stack's inputs are logged too — `/imu`, `/baro` and `/vision/detection` (the
//! detector's raw corners) — so [`quadd_logtools::replay`] re-runs the stack from the log.
//!
//! Failsafe: after `failsafe.max_consecutive_deadline_misses` missed deadlines in a row the
//! run reports `failsafe_deadline_misses`, stops image logging (`image_logging_stopped`: the
//! optional work is dropped) and, with `failsafe.abort_on_deadline_misses`, aborts.
//! The loop settings are `quadd_sim::SimConfig`'s documented "paper-like" defaults, with the
//! daemon's `loop.rate_hz`, `loop.physics_step_s`, `camera.rate_hz`,
//! `mission.hover_height_m`, `sim.seed`, `sim.duration_s` and `failsafe.max_tilt_rad`
//! ([`quadd_config::vision::sim_config`]).

use std::fmt::Write as _;

use quadd_sim::metrics::RunMetrics;
use quadd_sim::scenario::VisionScenario;
use quadd_sim::session::End;
use serde_json::json;

use crate::clock::{Clock, monotonic_ns};
use crate::executor::RunOutcome;
use crate::ipc::Publishers;
pub use crate::observer::DaemonObserver;
use quadd_config::Config;
use quadd_log::recorder::Recorder;

/// A vision-scenario failure.
#[derive(Debug, thiserror::Error)]
#[error("vision scenario: {0}")]
pub struct VisionRunError(#[from] pub quadd_sim::SimError);

/// What a vision run measured (the pinned summary keys of `hover` and `landing`).
#[derive(Debug, Clone, PartialEq)]
pub struct VisionResult {
    /// Start offset (north, east) from the marker [m].
    pub start_ne_m: [f64; 2],
    /// Touchdown position relative to the pad at touchdown (x, y) [m] and speed relative to
    /// the pad [m/s].
    pub touchdown: Option<(f64, f64, f64)>,
    /// Touchdown heading error, vehicle minus pad, wrapped to [−π, π] [rad].
    pub touchdown_yaw_error_rad: Option<f64>,
    /// The mission reached touchdown and the vehicle rests on the ground after touching down
    /// at under 1 m/s.
    pub landed: bool,
    /// Hover: std of the true position error about the setpoint (x, y, z) [m].
    pub hover_std_m: Option<[f64; 3]>,
    /// The mission's last phase.
    pub final_phase: &'static str,
    /// Camera frames processed / with an accepted marker.
    pub frames: (u64, u64),
    /// The mission landed in place (marker not found or lost too long).
    pub landed_in_place: bool,
    /// The estimator failsafe: when the estimate was declared invalid [s], and why.
    pub estimator_fault: Option<(f64, &'static str)>,
    /// The run met its mission ([`RunMetrics::mission_met`]).
    pub mission_met: bool,
    /// What `--gcs` sent, when it streamed.
    pub gcs: Option<crate::gcs::GcsStats>,
    /// Where `touchdown` comes from: `"truth"` (a simulated world) or `"estimate"` (the onboard
    /// estimate on a vehicle, which has no truth).
    pub touchdown_source: &'static str,
}

impl VisionResult {
    /// The summary of a run's metrics.
    pub fn from_metrics(scenario: VisionScenario, m: &RunMetrics) -> Self {
        Self {
            start_ne_m: m.start_ne_m,
            touchdown: m
                .touchdown
                .map(|td| (td.position_ned[0], td.position_ned[1], td.speed)),
            touchdown_yaw_error_rad: m.touchdown_yaw_error_rad,
            landed: m.landed,
            hover_std_m: m.hover_std_m,
            final_phase: m.final_phase.name(),
            frames: (m.frames, m.detections),
            landed_in_place: m.landed_in_place,
            estimator_fault: m.estimator_fault.map(|(t, why)| (t, why.name())),
            mission_met: m.mission_met(scenario),
            gcs: None,
            touchdown_source: "truth",
        }
    }

    /// On a vehicle: the touchdown is the onboard estimate's at the mission's touchdown
    /// (position relative to the pad (x, y) [m], speed [m/s]; heading error [rad]).
    pub fn set_estimated_touchdown(
        &mut self,
        touchdown: Option<(f64, f64, f64)>,
        yaw_error_rad: Option<f64>,
    ) {
        self.touchdown = touchdown;
        self.touchdown_yaw_error_rad = yaw_error_rad;
        self.touchdown_source = "estimate";
    }

    /// The scenario-specific summary keys.
    pub fn json(&self, scenario: VisionScenario) -> serde_json::Map<String, serde_json::Value> {
        let mut m = serde_json::Map::new();
        m.insert("start_offset_m".into(), json!(self.start_ne_m));
        m.insert("final_phase".into(), json!(self.final_phase));
        m.insert("camera_frames".into(), json!(self.frames.0));
        m.insert("landed_in_place".into(), json!(self.landed_in_place));
        m.insert(
            "estimator_fault".into(),
            self.estimator_fault.map_or(
                serde_json::Value::Null,
                |(t, why)| json!({"t": t, "reason": why}),
            ),
        );
        m.insert("marker_detections".into(), json!(self.frames.1));
        if let Some(g) = self.gcs {
            m.insert(
                "gcs".into(),
                json!({"sent": g.sent, "dropped": g.dropped, "errors": g.errors}),
            );
        }
        match scenario {
            VisionScenario::Landing => {
                m.insert(
                    "touchdown".into(),
                    self.touchdown
                        .map_or(serde_json::Value::Null, |(x, y, speed)| {
                            json!({"x": x, "y": y, "speed": speed, "error_m": x.hypot(y),
                                   "yaw_error_rad": self.touchdown_yaw_error_rad})
                        }),
                );
                m.insert("touchdown_source".into(), json!(self.touchdown_source));
                m.insert("landed".into(), json!(self.landed));
            }
            VisionScenario::Hover => {
                m.insert(
                    "hover_std_m".into(),
                    self.hover_std_m.map_or(
                        serde_json::Value::Null,
                        |s| json!({"x": s[0], "y": s[1], "z": s[2]}),
                    ),
                );
            }
        }
        m
    }

    /// The scenario-specific lines of the human summary.
    pub fn human(&self, scenario: VisionScenario) -> String {
        let mut out = String::new();
        if let Some((t, why)) = self.estimator_fault {
            let _ = writeln!(
                out,
                "  failsafe        estimator invalid ({why}) at t = {t:.2} s: level descent on the \
                 barometer/accelerometer vertical channel, no longer over the marker"
            );
        }
        if self.landed_in_place {
            out.push_str("  failsafe        marker not found or lost too long: landed in place\n");
        }
        out + &match scenario {
            VisionScenario::Landing => match self.touchdown {
                Some((x, y, v)) => format!(
                    "  landing         {}{}: touchdown {:.1} cm \
                     from the pad ([{:+.3}, {:+.3}] m) at {:.2} m/s, heading {:+.2} deg off \
                     the pad's, final phase {}\n",
                    if self.landed { "LANDED" } else { "NOT LANDED" },
                    if self.touchdown_source == "estimate" {
                        " (the onboard estimate's touchdown)".to_string()
                    } else {
                        format!(
                            " (start offset [{:+.2}, {:+.2}] m)",
                            self.start_ne_m[0], self.start_ne_m[1]
                        )
                    },
                    100.0 * x.hypot(y),
                    x,
                    y,
                    v,
                    self.touchdown_yaw_error_rad
                        .unwrap_or(f64::NAN)
                        .to_degrees(),
                    self.final_phase
                ),
                // A vehicle world has no truth: the mission's own verdict (touchdown detected,
                // disarmed) is all there is.
                None if self.landed => format!(
                    "  landing         LANDED (the mission detected the touchdown and disarmed; \
                     the true touchdown is not known on hardware), final phase {}\n",
                    self.final_phase
                ),
                None => format!(
                    "  landing         NOT LANDED: no touchdown, final phase {}\n",
                    self.final_phase
                ),
            },
            VisionScenario::Hover => match self.hover_std_m {
                Some(s) => format!(
                    "  hover           position-error std x {:.2} cm, y {:.2} cm, z {:.2} cm \
                     (paper hardware: 1.81 / 1.48 / 8.47 cm)\n",
                    100.0 * s[0],
                    100.0 * s[1],
                    100.0 * s[2]
                ),
                None => format!(
                    "  hover           never held (final phase {})\n",
                    self.final_phase
                ),
            },
        }
    }
}

/// Runs `scenario` for `duration_s` (0: `sim.duration_s` or the scenario's own) on `clock`:
/// the scenario's [`VisionOptions::session`] driven by a [`DaemonObserver`].
pub fn run<C: Clock>(
    scenario: VisionScenario,
    config: &Config,
    duration_s: f64,
    clock: &mut C,
    publishers: Option<&mut Publishers>,
    recorder: Option<&Recorder>,
    gcs: Option<crate::gcs::GcsStream>,
) -> Result<(RunOutcome, VisionResult), VisionRunError> {
    let opts = quadd_config::vision::vision_options(scenario, config, duration_s);
    let mut session = opts.session()?;
    let period_s = opts.config.tick_s();
    let wall0 = monotonic_ns();
    let mut observer =
        DaemonObserver::new(clock, publishers, recorder, config, period_s).with_gcs(gcs);
    let end = session.run(&mut observer);
    let failure = match end {
        Ok(end) => {
            debug_assert!(end != End::WorldEnded, "a simulated world never runs out");
            None
        }
        // A configuration the session refuses is the caller's error (exit 2), not a run.
        Err(e @ quadd_sim::SimError::Config(_)) => return Err(VisionRunError(e)),
        // Failed mid-run: the metrics and the log up to here are the run's record.
        Err(e) => Some(e),
    };
    let Some(mut metrics) = session.metrics() else {
        return Err(VisionRunError(quadd_sim::SimError::Config(
            "a vision session without metrics".into(),
        )));
    };
    metrics.start_ne_m = opts.start();
    metrics.relative_to_pad(session.world());
    let mut result = VisionResult::from_metrics(scenario, &metrics);
    result.gcs = observer.gcs_stats();
    if let Some(w) = result.gcs.as_ref().and_then(crate::gcs::GcsStats::warning) {
        quadd_files::output::warn(&w);
    }
    let mut outcome = observer.outcome((monotonic_ns() - wall0) as f64 * 1e-9);
    if let Some(e) = failure {
        outcome.failed(&e);
    }
    Ok((outcome, result))
}
