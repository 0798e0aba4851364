//! The truth side of the simulation: plant, IMU, barometer and the synthetic camera.
//!
//! One [`VisionWorld::sense`] per control tick samples the sensors at the current time; one
//! [`VisionWorld::actuate`] holds the rotor command for the tick's physics steps (zero-order
//! hold). With a simulated autopilot ([`SimConfig::autopilot_inner_loop`]) the stack's
//! attitude target is held instead, and the autopilot's attitude loop turns it into rotor
//! speeds at every physics step (its own fast loop, on its own attitude estimate: the truth). Camera frames are captured at the frame rate into a small pre-allocated ring and
//! handed out `latency_s` later, as a real camera pipeline delivers them: rendered images
//! (`sim.camera = "rendered"`, the default, for ArUco in the stack) or the projected marker
//! corners of [`crate::projected`] (`"projected"`, for the stack's pose stage), on the same
//! frame clock. While
//! [`VisionWorld::set_occluded`] is on, frames show bare ground (the marker is covered).
//! [`VisionWorld::set_accel_fault`] injects a sensor failure: an offset on the accelerometer's
//! reading (as a damaged or clipping accelerometer gives), the way PX4's `failure` command
//! injects faults in simulation.
//!
//! The pad is part of the truth: [`PadMotion::pose_at`] is the one function that says where it
//! is and which way it faces at a time (constant velocity, optionally turning); frames are
//! rendered with the pad at its pose at their capture time, and the metrics measure the
//! touchdown relative to the pad at touchdown. The onboard stack is never told any of it.

use nalgebra::Vector3;
use opencv::core::{CV_8UC1, Mat, MatTrait, MatTraitConst, Scalar};
use quadd_controller::attitude_target::AttitudeTarget;
use quadd_dynamics::environment::{Environment, Gust, Wind};
use quadd_dynamics::inner_loop::AttitudeLoop;
use quadd_dynamics::mixer::speeds_from_squares;
use quadd_dynamics::plant::{Actuation, Plant, PlantState, StepInfo, Touchdown};
use quadd_dynamics::sensors::{Barometer, Imu, Rng};
use quadd_dynamics::state::State;
use quadd_flight::stack::{CameraInput, RecordedCorners, SensorFrame, StackOutput};
use quadd_vision::detect::RawMarker;
use quadd_vision::pad::PadPose;
use quadd_vision::render::SyntheticCamera;

use crate::SimError;
use crate::profile::SimConfig;
use crate::projected::{CameraModel, ProjectedCamera, ProjectedMarker, ProjectedModel};

/// The pad's true motion over the ground: heading ψ(t) = ψ₀ + ω t, velocity turning with it,
/// w(t) = R_z(ω t) w₀, and the position the integral of w, offset so that the pad's origin is
/// at the NED origin at `pass_time_s` (a still pad sits at the origin).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PadMotion {
    /// Heading at t = 0 [rad].
    pub yaw0_rad: f64,
    /// Velocity at t = 0, (north, east) [m/s].
    pub velocity0_ne_m_s: [f64; 2],
    /// Turn rate ω about down [rad/s].
    pub yaw_rate_rad_s: f64,
    /// Time the pad's origin passes the NED origin [s].
    pub pass_time_s: f64,
}

impl PadMotion {
    /// ∫₀ᵗ R_z(ω s) ds w₀ (closed form; the straight-line limit for ω → 0).
    fn travelled(&self, t: f64) -> [f64; 2] {
        let [wn, we] = self.velocity0_ne_m_s;
        let w = self.yaw_rate_rad_s;
        let (a, b) = if (w * t).abs() < 1e-6 {
            // sin(ωt)/ω ≈ t, (1 − cos ωt)/ω ≈ ω t²/2.
            (t, 0.5 * w * t * t)
        } else {
            ((w * t).sin() / w, (1.0 - (w * t).cos()) / w)
        };
        [a * wn - b * we, b * wn + a * we]
    }

    /// The pad's true pose at time `t` [s]: the one definition the renderer, the metrics and
    /// the projected camera use.
    pub fn pose_at(&self, t: f64) -> PadPose {
        let p = self.travelled(t);
        let p0 = self.travelled(self.pass_time_s);
        PadPose {
            north_m: p[0] - p0[0],
            east_m: p[1] - p0[1],
            yaw_rad: quadd_dynamics::kinematics::wrap_angle(
                self.yaw0_rad + self.yaw_rate_rad_s * t,
            ),
        }
    }

    /// The pad's true velocity over the ground at `t` [s], (north, east) [m/s].
    pub fn velocity_at(&self, t: f64) -> [f64; 2] {
        let (s, c) = (self.yaw_rate_rad_s * t).sin_cos();
        let [wn, we] = self.velocity0_ne_m_s;
        [c * wn - s * we, s * wn + c * we]
    }

    /// Whether the pad stands still.
    pub fn is_still(&self) -> bool {
        self.velocity0_ne_m_s.iter().all(|v| v.abs() < 1e-12) && self.yaw_rate_rad_s.abs() < 1e-12
    }
}

/// Partial occlusion of the pad ([`SimConfig::hidden_marker_ids`],
/// [`SimConfig::hidden_marker_below_m`]): which pad markers the camera cannot see, for the
/// whole run or only while the camera is below a height above the ground. The one rule the
/// simulated world and the HIL emulator's camera both apply.
#[derive(Debug, Clone, PartialEq)]
pub struct HiddenMarkers {
    ids: Vec<i32>,
    below_m: f64,
    extrinsics: quadd_vision::camera::Extrinsics,
}

impl HiddenMarkers {
    /// The covered markers of `cfg`.
    pub fn new(cfg: &SimConfig) -> Self {
        Self {
            ids: cfg.hidden_marker_ids.clone(),
            below_m: cfg.hidden_marker_below_m,
            extrinsics: cfg.stack.camera.extrinsics(),
        }
    }

    /// The ids covered with the vehicle at `x` (pinned order; `None`: before the first frame,
    /// when only a whole-run cover applies); empty when none is.
    pub fn covered(&self, x: Option<&State>) -> &[i32] {
        let hide = match x {
            _ if self.below_m <= 0.0 => true,
            Some(x) => -self.extrinsics.camera_pose_ned(x).1.z < self.below_m,
            None => false,
        };
        if hide { &self.ids } else { &[] }
    }
}

/// Frames in flight between capture and delivery (latency / frame period, rounded up, + 1).
pub(crate) const FRAME_RING: usize = 8;

/// The camera of the world and its frames in flight (one slot per ring entry).
enum Camera {
    /// Rendered images.
    Rendered {
        camera: SyntheticCamera,
        ring: Vec<Mat>,
        delivered: Mat,
    },
    /// Projected marker corners (detector output).
    Projected {
        camera: ProjectedCamera,
        ring: Vec<Vec<RawMarker>>,
        scratch: Vec<ProjectedMarker>,
        delivered: RecordedCorners,
    },
}

/// The simulated world (truth).
pub struct VisionWorld {
    plant: Plant,
    state: PlantState,
    imu: Imu,
    baro: Barometer,
    camera: Camera,
    pad: PadMotion,
    /// Capture time of each ring slot [s].
    ring_t: [f64; FRAME_RING],
    ring_head: usize,
    ring_len: usize,
    frame_period_s: f64,
    latency_s: f64,
    frame_index: u64,
    baro_period_s: f64,
    baro_index: u64,
    tick_s: f64,
    physics_step_s: f64,
    substeps: u32,
    tick: u64,
    specific_force_ned: Vector3<f64>,
    occluded: bool,
    /// Pad markers covered, and below which camera height \[m\] (0: always).
    hidden: HiddenMarkers,
    accel_fault_m_s2: Vector3<f64>,
    ground_dn: f64,
    render_failures: u64,
    last_step: StepInfo,
    frame_delivered: bool,
    /// The vehicle has left the ground since the start.
    lifted_off: bool,
    /// The first touchdown after lift-off and the vehicle's true heading then [rad].
    first_touchdown: Option<(Touchdown, f64)>,
    /// The simulated autopilot's attitude loop (flies the stack's attitude target).
    autopilot: Option<AttitudeLoop>,
}

impl VisionWorld {
    /// A world whose vehicle rests on its gear at horizontal offset `start_ne_m` [m] from the
    /// pad, with all noise drawn from `seed`; gusts (if configured) cover `duration_s`.
    pub fn new(
        cfg: &SimConfig,
        start_ne_m: [f64; 2],
        duration_s: f64,
        seed: u64,
    ) -> Result<Self, SimError> {
        cfg.validate()?;
        let mut wind = Wind::default();
        if cfg.gusts {
            let mut rng = Rng::stream(seed, 0x6057);
            let mut t = rng.uniform_range(0.5, 1.5) * cfg.gust_interval_s;
            while t < duration_s {
                let heading = rng.uniform_range(0.0, std::f64::consts::TAU);
                let peak = rng.uniform_range(0.5, 1.0) * cfg.gust_peak_m_s;
                wind.gusts.push(Gust {
                    start_s: t,
                    duration_s: cfg.gust_duration_s,
                    peak_ned_m_s: [peak * heading.cos(), peak * heading.sin(), 0.0],
                });
                t += rng.uniform_range(0.5, 1.5) * cfg.gust_interval_s;
            }
        }
        let environment = Environment {
            // The pad is the plane z = 0; the centre of mass rests gear_height above it.
            ground_z_m: Some(-cfg.gear_height_m),
            wind,
            ..Environment::default()
        };
        let plant = Plant::new(cfg.params, environment);
        let state = PlantState::on_ground(
            &cfg.params,
            -cfg.gear_height_m,
            start_ne_m[0],
            start_ne_m[1],
        );
        let camera = match cfg.camera {
            CameraModel::Rendered => {
                let mut camera =
                    SyntheticCamera::new(&cfg.stack.camera, &cfg.stack.pad, cfg.render, seed)?;
                camera.set_hidden_markers(HiddenMarkers::new(cfg).covered(None))?;
                let (w, h) = (
                    cfg.stack.camera.intrinsics.width,
                    cfg.stack.camera.intrinsics.height,
                );
                let blank = || {
                    Mat::new_rows_cols_with_default(h, w, CV_8UC1, Scalar::all(0.0))
                        .map_err(quadd_vision::VisionError::from)
                };
                let mut ring = Vec::with_capacity(FRAME_RING);
                for _ in 0..FRAME_RING {
                    ring.push(blank()?);
                }
                Camera::Rendered {
                    camera,
                    ring,
                    delivered: blank()?,
                }
            }
            CameraModel::Projected => {
                let n = cfg.stack.pad.markers.len();
                Camera::Projected {
                    camera: ProjectedCamera::new(
                        &cfg.stack.camera,
                        &cfg.stack.pad,
                        ProjectedModel::default(),
                        seed,
                    )?,
                    ring: (0..FRAME_RING).map(|_| Vec::with_capacity(n)).collect(),
                    scratch: Vec::with_capacity(n),
                    delivered: RecordedCorners::with_capacity(n),
                }
            }
        };
        Ok(Self {
            plant,
            state,
            imu: Imu::new(cfg.imu, seed),
            baro: Barometer::new(cfg.baro, seed),
            camera,
            pad: cfg.pad_motion(),
            ring_t: [f64::NEG_INFINITY; FRAME_RING],
            ring_head: 0,
            ring_len: 0,
            frame_period_s: 1.0 / cfg.stack.camera.frame_rate_hz,
            latency_s: cfg.true_camera_latency_s(),
            frame_index: 0,
            baro_period_s: 1.0 / cfg.baro_rate_hz,
            baro_index: 0,
            tick_s: cfg.tick_s(),
            physics_step_s: cfg.physics_step_s,
            substeps: cfg.substeps(),
            tick: 0,
            specific_force_ned: Vector3::new(0.0, 0.0, -cfg.params.g),
            occluded: false,
            hidden: HiddenMarkers::new(cfg),
            accel_fault_m_s2: Vector3::zeros(),
            ground_dn: cfg.render.ground_dn,
            render_failures: 0,
            last_step: StepInfo::default(),
            frame_delivered: false,
            lifted_off: false,
            first_touchdown: None,
            autopilot: cfg.autopilot_inner_loop,
        })
    }

    /// Simulated time [s].
    pub fn t(&self) -> f64 {
        self.state.t
    }

    /// The true plant state.
    pub fn truth(&self) -> &PlantState {
        &self.state
    }

    /// The plant (parameters, environment).
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// The last physics step's report (saturation, produced wrench). Touchdowns are in
    /// [`PlantState::contact`] of [`Self::truth`].
    pub fn last_step(&self) -> &StepInfo {
        &self.last_step
    }

    /// The pad's true motion.
    pub fn pad_motion(&self) -> &PadMotion {
        &self.pad
    }

    /// The pad's true pose at time `t` [s] ([`PadMotion::pose_at`]).
    pub fn pad_pose_at(&self, t: f64) -> PadPose {
        self.pad.pose_at(t)
    }

    /// The first touchdown after lift-off (truth) and the vehicle's true heading at it [rad]:
    /// where it landed, before the (still) ground plane carried it apart from a moving pad.
    pub fn first_touchdown(&self) -> Option<(Touchdown, f64)> {
        self.first_touchdown
    }

    /// Covers or uncovers the marker.
    pub fn set_occluded(&mut self, occluded: bool) {
        self.occluded = occluded;
    }

    /// Adds `offset_m_s2` (body FRD, m/s²) to every accelerometer reading from now on (zero:
    /// the accelerometer is healthy again).
    pub fn set_accel_fault(&mut self, offset_m_s2: Vector3<f64>) {
        self.accel_fault_m_s2 = offset_m_s2;
    }

    /// Frames that could not be rendered or projected (camera at or below the ground).
    pub fn render_failures(&self) -> u64 {
        self.render_failures
    }

    /// The image delivered by the last [`Self::sense`] that reported a frame (`None` for the
    /// projected camera, which has no images).
    pub fn frame_image(&self) -> Option<&Mat> {
        match &self.camera {
            Camera::Rendered { delivered, .. } => Some(delivered),
            Camera::Projected { .. } => None,
        }
    }

    /// Samples the sensors at the current time: IMU always, barometer and camera when due.
    pub fn sense(&mut self) -> Result<SensorFrame, SimError> {
        let t = self.state.t;
        let mut imu = self
            .imu
            .sample(t, &self.state.x, &self.specific_force_ned, self.tick_s);
        imu.accel += self.accel_fault_m_s2;
        let eps = 1e-9;
        let baro = if t + eps >= self.baro_index as f64 * self.baro_period_s {
            self.baro_index += 1;
            Some(self.baro.sample(t, &self.state.x))
        } else {
            None
        };
        // Capture.
        if t + eps >= self.frame_index as f64 * self.frame_period_s {
            self.frame_index += 1;
            self.capture(t)?;
        }
        // Deliver the oldest frame whose latency has elapsed (newer ones wait for later ticks).
        let mut frame_capture_t = None;
        if self.ring_len > 0 {
            let tc = self.ring_t[self.ring_head];
            if t + eps >= tc + self.latency_s {
                match &mut self.camera {
                    Camera::Rendered {
                        ring, delivered, ..
                    } => ring[self.ring_head]
                        .copy_to(delivered)
                        .map_err(quadd_vision::VisionError::from)?,
                    Camera::Projected {
                        ring, delivered, ..
                    } => delivered.set(Some(ring[self.ring_head].iter().copied())),
                }
                self.ring_head = (self.ring_head + 1) % FRAME_RING;
                self.ring_len -= 1;
                frame_capture_t = Some(tc);
            }
        }
        self.frame_delivered = frame_capture_t.is_some();
        Ok(SensorFrame {
            t,
            imu: Some(imu),
            baro,
            frame_capture_t,
        })
    }

    fn capture(&mut self, t: f64) -> Result<(), SimError> {
        if self.ring_len == FRAME_RING {
            // The consumer fell behind: drop the oldest frame.
            self.ring_head = (self.ring_head + 1) % FRAME_RING;
            self.ring_len -= 1;
        }
        let slot = (self.ring_head + self.ring_len) % FRAME_RING;
        let x = self.state.x;
        let pad = self.pad_pose_at(t);
        let covered = self.hidden.covered(Some(&x));
        match &mut self.camera {
            Camera::Rendered { camera, ring, .. } => {
                // The texture is rebuilt only when the covered set changes.
                camera.set_hidden_markers(covered)?;
                let ok = if self.occluded {
                    false
                } else if camera
                    .render_with_pad_into(&x, &pad, &mut ring[slot])
                    .is_ok()
                {
                    true
                } else {
                    // The camera is at or below the pad plane (on the ground): nothing to see.
                    self.render_failures += 1;
                    false
                };
                if !ok {
                    ring[slot]
                        .set_to_def(&Scalar::all(self.ground_dn))
                        .map_err(quadd_vision::VisionError::from)?;
                }
            }
            Camera::Projected {
                camera,
                ring,
                scratch,
                ..
            } => {
                // Covered, or the camera at or below the pad plane: a frame without markers
                // (what ArUco finds in the rendered camera's bare-ground frame).
                if self.occluded {
                    ring[slot].clear();
                } else if !camera.capture(&x, &pad, scratch, &mut ring[slot]) {
                    self.render_failures += 1;
                } else if !covered.is_empty() {
                    // Covered markers are simply not there, as in the rendered frame.
                    ring[slot].retain(|m| !covered.contains(&m.id));
                }
            }
        }
        self.ring_t[slot] = t;
        self.ring_len += 1;
        Ok(())
    }

    /// Holds `actuation` for one control tick of physics steps.
    pub fn actuate(&mut self, actuation: &Actuation) -> Result<(), SimError> {
        self.actuate_observed(actuation, |_| {})
    }

    /// As [`Self::actuate`], calling `on_step` with the plant state after every physics step.
    pub fn actuate_observed(
        &mut self,
        actuation: &Actuation,
        on_step: impl FnMut(&PlantState),
    ) -> Result<(), SimError> {
        self.step_tick(|_, _| *actuation, on_step)
    }

    /// Holds the attitude `target` for one control tick, flown by the autopilot's attitude
    /// loop `autopilot` at every physics step: moments M = `autopilot.moments` on the true
    /// state (the autopilot's own attitude estimate), the target's collective thrust, rotor
    /// speeds through the truth's mixer clipped to its rotor limits (as the link's vehicle
    /// emulator does). A target without thrust is the motors' idle (`idle_rad_s`, [rad/s]).
    pub fn actuate_attitude_target(
        &mut self,
        autopilot: &AttitudeLoop,
        target: &AttitudeTarget,
        idle_rad_s: [f64; 4],
        on_step: impl FnMut(&PlantState),
    ) -> Result<(), SimError> {
        if target.thrust_n <= 0.0 {
            return self.actuate_observed(&Actuation::RotorSpeeds(idle_rad_s), on_step);
        }
        self.step_tick(
            |plant, s| {
                let m = autopilot.moments(plant.params(), &s.x, &target.euler_rad);
                let (sq, _) = plant.mixer().omega_sq_clipped(target.thrust_n, &m);
                Actuation::RotorSpeeds(speeds_from_squares(&sq))
            },
            on_step,
        )
    }

    /// One control tick of physics steps, each under `actuation(plant, state)` of the state
    /// it starts from.
    fn step_tick(
        &mut self,
        mut actuation: impl FnMut(&Plant, &PlantState) -> Actuation,
        mut on_step: impl FnMut(&PlantState),
    ) -> Result<(), SimError> {
        self.tick += 1;
        let t_end = self.tick as f64 * self.tick_s;
        for k in 0..self.substeps {
            // Land exactly on the tick time (no drift from summing steps).
            let dt = if k + 1 == self.substeps {
                t_end - self.state.t
            } else {
                self.physics_step_s
            };
            let act = actuation(&self.plant, &self.state);
            self.last_step = self.plant.step(&mut self.state, &act, dt)?;
            let c = &self.state.contact;
            if !c.on_ground {
                self.lifted_off = true;
            } else if self.lifted_off && self.first_touchdown.is_none() {
                self.first_touchdown = c
                    .last_touchdown
                    .map(|td| (td, self.state.x[quadd_dynamics::state::PSI]));
            }
            on_step(&self.state);
        }
        self.specific_force_ned = self.last_step.specific_force_ned;
        Ok(())
    }
}

impl crate::session::World for VisionWorld {
    fn sense(&mut self) -> Result<Option<SensorFrame>, SimError> {
        VisionWorld::sense(self).map(Some)
    }

    fn camera(&self) -> CameraInput<'_> {
        if !self.frame_delivered {
            return CameraInput::None;
        }
        match &self.camera {
            Camera::Rendered { delivered, .. } => CameraInput::Image(delivered),
            Camera::Projected { delivered, .. } => delivered.input(),
        }
    }

    fn actuate(
        &mut self,
        out: &StackOutput,
        on_step: &mut dyn FnMut(&PlantState),
    ) -> Result<(), SimError> {
        match (self.autopilot, &out.attitude_target) {
            (Some(autopilot), Some(target)) => {
                self.actuate_attitude_target(&autopilot, target, out.rotor_speeds_rad_s, on_step)
            }
            _ => self.actuate_observed(&Actuation::RotorSpeeds(out.rotor_speeds_rad_s), on_step),
        }
    }

    fn truth(&self) -> Option<&PlantState> {
        Some(&self.state)
    }

    fn t(&self) -> f64 {
        self.state.t
    }

    fn inject(&mut self, faults: &crate::faults::ActiveFaults) {
        self.occluded = faults.occluded;
        self.accel_fault_m_s2 = faults.accel_offset_body_m_s2.into();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The cover applies by the camera's height above the ground, and a whole-run cover from
    /// the start.
    #[test]
    fn hidden_markers_are_covered_below_their_height_only() {
        let mut cfg = SimConfig {
            hidden_marker_ids: vec![0],
            hidden_marker_below_m: 1.0,
            ..SimConfig::default()
        };
        let h = HiddenMarkers::new(&cfg);
        let at = |height: f64| {
            let mut x = State::zeros();
            x[quadd_dynamics::state::Z] = -height;
            x
        };
        assert_eq!(h.covered(None), &[] as &[i32]);
        assert_eq!(h.covered(Some(&at(2.0))), &[] as &[i32]);
        assert_eq!(h.covered(Some(&at(0.5))), &[0]);
        cfg.hidden_marker_below_m = 0.0;
        let whole = HiddenMarkers::new(&cfg);
        assert_eq!(whole.covered(None), &[0]);
        assert_eq!(whole.covered(Some(&at(2.0))), &[0]);
    }
}
