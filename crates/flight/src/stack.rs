//! The onboard flight software: detector → estimator → mission → two-mode controller →
//! allocation. It sees sensor data only; nothing here reads the truth.
//!
//! [`FlightStack::tick`] runs the stages in the executor's fixed order; the daemon may call the
//! stage methods one by one to publish each output.
//!
//! **Replay.** The stack's inputs are the IMU and barometer samples and, per camera frame, the
//! detector's raw ArUco corners ([`FlightStack::last_detection`]); everything after the image
//! search is a function of those. [`FlightStack::tick_with`] given
//! [`CameraInput::Recorded`] corners runs the same stages as given the image, so a log of the
//! inputs reproduces the commands bit for bit.

use std::cell::Cell;

use nalgebra::{Matrix3, Vector2, Vector3};
use opencv::core::Mat;
use quadd_controller::ControllerConfig;
use quadd_controller::attitude_target::{AttitudeTarget, AttitudeTargetLaw};
use quadd_controller::disturbance::{DisturbanceObserver, VerticalDisturbanceObserver};
use quadd_controller::mission::{Mission, MissionInput, MissionOutput, Phase};
use quadd_controller::profile;
use quadd_controller::trim::SetpointTrim;
use quadd_controller::{Command, Controller, Mode};
use quadd_dynamics::Params;
use quadd_dynamics::sensors::{BaroSample, ImuSample};
use quadd_vision::detect::{FrameDetections, MarkerDetector, RawMarker};
use quadd_vision::estimator::{Estimate, Estimator};
use quadd_vision::kalman::UpdateOutcome;
use quadd_vision::pad::PadPose;

use crate::FlightError;
use crate::config::FlightConfig;
use crate::health::{EstimatorFault, EstimatorMonitor};

/// What the sensors report at one tick: the stack's whole non-camera input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorFrame {
    /// Time of the tick [s] (the world's clock: simulated, recorded or the vehicle's).
    pub t: f64,
    /// The IMU sample of this tick (body FRD: gyro [rad/s], specific force [m/s²], field);
    /// `None` when no new sample arrived since the last tick (a vehicle's IMU stream is slower
    /// than the loop, or silent). The estimator then extrapolates, and the health monitor
    /// declares `ImuStale` once no sample was accepted for `health.imu_timeout_s`: a world
    /// never repeats an old sample or invents one.
    pub imu: Option<ImuSample>,
    /// A barometer sample, when one is due (altitude above the pad [m]).
    pub baro: Option<BaroSample>,
    /// Capture time [s] of the camera frame delivered with this tick, if any.
    pub frame_capture_t: Option<f64>,
}

/// Largest plausible body rate [rad/s] (a 2000 °/s MEMS gyro's range).
pub const MAX_PLAUSIBLE_RATE_RAD_S: f64 = 35.0;
/// Largest plausible specific force [m/s²] (a 16 g accelerometer's range).
pub const MAX_PLAUSIBLE_ACCEL_M_S2: f64 = 160.0;
/// Largest plausible magnetometer reading [gauss-like units] (Earth's field is ≈ 0.5).
pub const MAX_PLAUSIBLE_MAG: f64 = 100.0;
/// Plausible barometric altitudes above the pad [m].
pub const PLAUSIBLE_BARO_ALTITUDE_M: std::ops::RangeInclusive<f64> = -1000.0..=10_000.0;

/// Whether an IMU sample is physically possible: finite, within a MEMS sensor's range, and
/// stamped with a finite time. Anything else (a corrupt log, a garbage telemetry field) is
/// rejected at the stack's input, before it reaches a filter or a law.
pub fn imu_plausible(imu: &ImuSample) -> bool {
    let within =
        |v: &nalgebra::Vector3<f64>, max: f64| v.iter().all(|c| c.is_finite() && c.abs() <= max);
    imu.t.is_finite()
        && within(&imu.gyro, MAX_PLAUSIBLE_RATE_RAD_S)
        && within(&imu.accel, MAX_PLAUSIBLE_ACCEL_M_S2)
        && within(&imu.mag, MAX_PLAUSIBLE_MAG)
}

/// Whether a barometer sample is physically possible (finite time, altitude in range).
pub fn baro_plausible(b: &BaroSample) -> bool {
    b.t.is_finite() && PLAUSIBLE_BARO_ALTITUDE_M.contains(&b.altitude_m)
}

/// One processed camera frame, as logged on `/vision/marker`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarkerReport {
    /// Capture time of the frame [s].
    pub t_capture: f64,
    /// ArUco id used (−1 when none was found).
    pub id: i32,
    /// A pad marker was found and accepted.
    pub visible: bool,
    /// Marker centre relative to the vehicle, NED [m] (zero when not visible).
    pub relative_ned_m: Vector3<f64>,
    /// RMS corner reprojection error [px] (NaN when not visible).
    pub reprojection_error_px: f64,
}

/// The camera input of one tick.
#[derive(Debug, Clone, Copy)]
pub enum CameraInput<'a> {
    /// No frame this tick.
    None,
    /// The delivered frame (8-bit gray), to run the detector on.
    Image(&'a Mat),
    /// A frame's recorded detector output ([`FlightStack::last_detection`] of the run), to run
    /// only the pose stage on; `None` when the detector failed on that frame.
    Recorded(Option<&'a [RawMarker]>),
}

thread_local! {
    /// The last flight design made on this thread: the nominal vehicle and design inputs, and
    /// the controller configuration [`profile::flight_config`] gave for them.
    static LAST_DESIGN: Cell<Option<(Params, profile::FlightDesign, ControllerConfig)>> =
        const { Cell::new(None) };
}

/// The flight profile's controller for `nominal` and `design` ([`profile::flight_config`]:
/// the Lemma 1/2 gains, the mode-2 DLQR Riccati solve and the sampled closed-loop check, ≈ 4 %
/// of a projected landing when done per run). It is a pure function of its inputs, so the
/// last result on this thread is reused when they are equal — a campaign builds one stack per
/// run for the same vehicle — and the stack is the same bit for bit.
fn designed(
    nominal: &Params,
    design: &profile::FlightDesign,
) -> Result<ControllerConfig, FlightError> {
    if let Some((p, d, c)) = LAST_DESIGN.with(Cell::get)
        && p == *nominal
        && d == *design
    {
        return Ok(c);
    }
    let (config, _analysis) = profile::flight_config(nominal, design)?;
    LAST_DESIGN.with(|l| l.set(Some((*nominal, *design, config))));
    Ok(config)
}

/// The camera input of a world that hands the stack recorded detector output instead of
/// images (replay of a log, a vehicle's camera thread): one frame's raw ArUco corners, kept in
/// a buffer that is reused from frame to frame.
#[derive(Debug, Clone, Default)]
pub struct RecordedCorners {
    raw: Vec<RawMarker>,
    /// `None`: no frame this tick; `Some(ok)`: a frame, `ok` when the detector ran on it.
    frame: Option<bool>,
}

impl RecordedCorners {
    /// An empty buffer with room for `markers` markers, so a frame of up to that many
    /// allocates nothing.
    pub fn with_capacity(markers: usize) -> Self {
        Self {
            raw: Vec::with_capacity(markers),
            frame: None,
        }
    }

    /// No frame this tick.
    pub fn clear(&mut self) {
        self.frame = None;
    }

    /// A frame whose detector output was `raw` (`None`: the detector failed on it).
    pub fn set(&mut self, raw: Option<impl IntoIterator<Item = RawMarker>>) {
        self.raw.clear();
        self.frame = Some(raw.is_some());
        if let Some(raw) = raw {
            self.raw.extend(raw);
        }
    }

    /// The stack's camera input for this tick.
    pub fn input(&self) -> CameraInput<'_> {
        match self.frame {
            None => CameraInput::None,
            Some(false) => CameraInput::Recorded(None),
            Some(true) => CameraInput::Recorded(Some(&self.raw)),
        }
    }
}

/// Counters of the stack.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StackStats {
    /// Frames processed.
    pub frames: u64,
    /// Frames with an accepted marker.
    pub detections: u64,
    /// Detector failures (counted, not fatal).
    pub vision_errors: u64,
    /// Rejected sensor samples or marker updates (counted, not fatal).
    pub estimator_errors: u64,
}

/// The output of one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StackOutput {
    /// The state estimate the controller used.
    pub estimate: Estimate,
    /// The frame processed in this tick, if any.
    pub marker: Option<MarkerReport>,
    /// The mission's phase and setpoint.
    pub mission: MissionOutput,
    /// The controller's command (law wrench and allocation).
    pub command: Command,
    /// Rotor speed commands of the stack's allocation [rad/s] (idle while disarmed or on the
    /// ground): what flies in the [`crate::Actuation::Rotors`] actuation. In
    /// [`crate::Actuation::AttitudeTarget`] they are still computed (and logged) but the attitude
    /// target flies.
    pub rotor_speeds_rad_s: [f64; 4],
    /// The attitude target for an autopilot's attitude loop, every tick in the
    /// [`crate::Actuation::AttitudeTarget`] actuation (`None` in [`crate::Actuation::Rotors`]): the law's
    /// target while armed and airborne; on the ground and disarmed a level target at the
    /// setpoint's heading with zero thrust and climb rate ([`AttitudeTarget::idle`]: motors
    /// idle), so a link can stream setpoints before and after the flight.
    pub attitude_target: Option<AttitudeTarget>,
}

/// What the vertical disturbance observer does with the IMU samples until the next control
/// tick ([`FlightStack::observe_vertical`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum VerticalGate {
    /// Flying clear of the ground: measure and filter.
    Observe,
    /// In flight close to the ground, or touching down: keep the estimate.
    Hold,
    /// On the ground, disarmed, or in the estimator failsafe: forget it.
    Reset,
}

/// Sums of the IMU samples taken while the vehicle stands on the ground before take-off.
#[derive(Debug, Clone, Copy, Default)]
struct GroundAlignment {
    n: u32,
    gyro: Vector3<f64>,
    accel: Vector3<f64>,
    mag: Vector3<f64>,
}

/// The onboard software.
pub struct FlightStack {
    detector: MarkerDetector,
    estimator: Estimator,
    controller: Controller,
    mission: Mission,
    /// The attitude-target law ([`crate::Actuation::AttitudeTarget`] only).
    attitude_law: Option<AttitudeTargetLaw>,
    trim: SetpointTrim,
    /// Horizontal disturbance observer (gust feed-forward), run while airborne clear of the
    /// ground ([`Self::observe_disturbance`]).
    disturbance: DisturbanceObserver,
    /// Time of the last IMU sample the observer took [s].
    disturbance_t: Option<f64>,
    /// Vertical disturbance observer (the thrust the design does not predict: a heavier
    /// vehicle, weaker rotors), fed forward while flying clear of the ground.
    vertical: VerticalDisturbanceObserver,
    /// Time of the last IMU sample the vertical observer took [s].
    vertical_t: Option<f64>,
    /// What the vertical observer does with the next IMU samples, from the last control tick.
    vertical_gate: VerticalGate,
    /// Height above the pad below which the vertical observer holds its estimate [m].
    vertical_hold_below_m: f64,
    /// Thrust of the last command [N] (what the rotors, or the autopilot, were asked for), for
    /// the observers.
    last_thrust_n: Option<f64>,
    /// The nominal mass the controller is designed for [kg].
    mass_kg: f64,
    alignment: GroundAlignment,
    last_control_t: Option<f64>,
    idle_rad_s: f64,
    small_marker_id: Option<i32>,
    /// Ids of the pad's markers (heading fixes come from these only).
    pad_ids: Vec<i32>,
    /// Camera mount: camera axes to body axes.
    r_body_camera: Matrix3<f64>,
    health: EstimatorMonitor,
    gravity: f64,
    /// Raw detector output of the last processed frame; `raw_ok` is false when it failed.
    raw: Vec<RawMarker>,
    raw_ok: bool,
    /// The pose stage's output for recorded corners, reused from frame to frame (a frame
    /// allocates nothing once its buffers have grown).
    frame: FrameDetections,
    stats: StackStats,
}

impl FlightStack {
    /// Builds the stack: the flight-profile controller is designed (and its sampled closed loop
    /// verified) for the configured vehicle ([`FlightConfig::vehicle`], its motor lag included)
    /// — the controller does not model drag or ground effect — and, for
    /// [`crate::Actuation::AttitudeTarget`], the attitude-target law for the autopilot's inner loop
    /// ([`FlightConfig::attitude_target_design`]).
    pub fn new(cfg: &FlightConfig) -> Result<Self, FlightError> {
        cfg.validate()?;
        let design = cfg.design();
        let nominal = profile::flight_params(&cfg.vehicle, &design);
        let config = designed(&nominal, &design)?;
        let attitude_law = cfg
            .attitude_target_design()
            .map(|d| AttitudeTargetLaw::new(&d, config.altitude, &nominal).map(|(law, _)| law))
            .transpose()?;
        let small_marker_id = cfg
            .pad
            .markers
            .iter()
            .min_by(|a, b| a.size_m.total_cmp(&b.size_m))
            .filter(|_| cfg.pad.markers.len() > 1)
            .map(|m| m.id);
        Ok(Self {
            detector: MarkerDetector::new(&cfg.camera, &cfg.pad, cfg.detector)?,
            estimator: Estimator::new(cfg.estimator_config())?,
            controller: Controller::new(&config, &nominal)?,
            mission: Mission::new(cfg.mission)?,
            attitude_law,
            trim: SetpointTrim::new(cfg.trim_ki_per_s, cfg.trim_limit_m)?,
            disturbance: DisturbanceObserver::new(
                cfg.disturbance_time_constant_s,
                cfg.disturbance_deadband_m_s2,
                cfg.disturbance_limit_m_s2,
            )?,
            disturbance_t: None,
            vertical: VerticalDisturbanceObserver::new(
                cfg.vertical_disturbance_time_constant_s,
                cfg.vertical_disturbance_engage_m_s2,
                cfg.vertical_disturbance_limit_m_s2,
            )?,
            vertical_t: None,
            vertical_gate: VerticalGate::Reset,
            vertical_hold_below_m: cfg.mission.landed_height_m
                + cfg.vertical_disturbance_clearance_m,
            last_thrust_n: None,
            mass_kg: nominal.m,
            alignment: GroundAlignment::default(),
            last_control_t: None,
            idle_rad_s: nominal.rotor_speed_min_rad_s,
            small_marker_id,
            pad_ids: cfg.pad.markers.iter().map(|m| m.id).collect(),
            r_body_camera: cfg.camera.extrinsics().r_body_camera,
            health: EstimatorMonitor::new(cfg.health, cfg.estimator.kalman.pad_altitude_m)?,
            gravity: cfg.estimator.mahony.gravity,
            raw: Vec::with_capacity(cfg.pad.markers.len().max(4)),
            raw_ok: false,
            frame: FrameDetections::with_capacity(cfg.pad.markers.len().max(4)),
            stats: StackStats::default(),
        })
    }

    /// Starts the mission at time `t`.
    pub fn arm(&mut self, t: f64) {
        self.mission.arm(t);
    }

    /// The mission state machine.
    pub fn mission(&self) -> &Mission {
        &self.mission
    }

    /// The controller.
    pub fn controller(&self) -> &Controller {
        &self.controller
    }

    /// Counters.
    pub fn stats(&self) -> StackStats {
        self.stats
    }

    /// Asks the mission to land now ([`Mission::request_land`]: land in place when airborne,
    /// disarm on the ground); the operator's "land" switch.
    pub fn request_land(&mut self) {
        self.mission.request_land();
    }

    /// Stage 1: sensors into the estimator. Bad samples are rejected and counted. While the
    /// mission waits on the ground the samples are also averaged for the ground alignment.
    /// `imu` is `None` on a tick without a new IMU sample (see [`SensorFrame::imu`]).
    pub fn sense(&mut self, imu: Option<&ImuSample>, baro: Option<&BaroSample>) {
        if let Some(imu) = imu {
            self.sense_imu(imu);
        }
        if let Some(b) = baro {
            if !baro_plausible(b) {
                self.stats.estimator_errors += 1;
                return;
            }
            let outcome = self.estimator.update_baro(b);
            if outcome.is_err() {
                self.stats.estimator_errors += 1;
            }
            let applied = matches!(outcome, Ok(UpdateOutcome::Applied { .. }));
            self.health.baro(b, applied);
        }
    }

    fn sense_imu(&mut self, imu: &ImuSample) {
        if !imu_plausible(imu) || self.estimator.update_imu(imu).is_err() {
            self.stats.estimator_errors += 1;
        } else {
            let a_up = self
                .estimator
                .attitude_at(imu.t)
                .map_or(f64::NAN, |r| -(r * imu.accel).z - self.gravity);
            self.health.imu_accepted(imu.t, a_up);
            self.observe_disturbance(imu);
            self.observe_vertical(imu);
            if matches!(self.mission.phase(), Phase::Idle | Phase::Arming) {
                let a = &mut self.alignment;
                a.n += 1;
                a.gyro += imu.gyro;
                a.accel += imu.accel;
                a.mag += imu.mag;
            }
        }
    }

    /// The disturbance observer's sample: while flying clear of the ground, the
    /// accelerometer's horizontal external acceleration (`quadd_controller::disturbance`).
    /// Mode 2 cancels it in its error; mode 1 (climbing, searching, holding after a loss)
    /// tilts against it, so a gust does not carry the vehicle away while it has no fix.
    /// On the ground, in the take-off and touchdown, and in the estimator failsafe (whose
    /// accelerometer may be the failed sensor) the estimate is forgotten.
    fn observe_disturbance(&mut self, imu: &ImuSample) {
        let phase = self.mission.phase();
        let observing = (self.controller.mode() == Mode::LinearPosition
            && matches!(phase, Phase::Slide | Phase::Hover | Phase::Descend))
            || matches!(
                phase,
                Phase::Climb
                    | Phase::Acquire
                    | Phase::Search
                    | Phase::Align
                    | Phase::LostHold
                    | Phase::LandInPlace
            );
        let (Some(u), Some(r), true) = (
            self.last_thrust_n,
            self.estimator.attitude_at(imu.t),
            observing,
        ) else {
            self.disturbance.reset();
            self.disturbance_t = None;
            return;
        };
        // A thrust the design mispredicts (a heavier vehicle, weaker rotors) acts along body z:
        // its horizontal part is the tilt times the vertical observer's thrust error, not a
        // gust — fed forward it would ask for more tilt. The vertical feed-forward (0 unless
        // engaged) removes it: â_z / R₂₂ along R e₃.
        let thrust_error = self.vertical.feedforward() / r[(2, 2)].max(0.5);
        let raw = DisturbanceObserver::measure(&imu.accel, &r, u, self.mass_kg)
            - Vector2::new(r[(0, 2)], r[(1, 2)]) * thrust_error;
        let dt = self.disturbance_t.map_or(0.0, |t0| imu.t - t0);
        self.disturbance.update(dt, &raw);
        self.disturbance_t = Some(imu.t);
    }

    /// The vertical observer's sample ([`VerticalDisturbanceObserver`]), as the last control
    /// tick's [`VerticalGate`] says: observed while flying clear of the ground, held close to
    /// it (the ground effect and the contact push of their own; the thrust deficit does not
    /// go away in the last centimetres), forgotten on the ground and in the estimator failsafe
    /// (its accelerometer may be the failed sensor, and what it measured then was the fault).
    fn observe_vertical(&mut self, imu: &ImuSample) {
        match self.vertical_gate {
            VerticalGate::Reset => {
                self.vertical.reset();
                self.vertical_t = None;
            }
            VerticalGate::Hold => self.vertical_t = None,
            VerticalGate::Observe => {
                let (Some(u), Some(r)) = (self.last_thrust_n, self.estimator.attitude_at(imu.t))
                else {
                    return;
                };
                let raw = VerticalDisturbanceObserver::measure(&imu.accel, &r, u, self.mass_kg);
                let dt = self.vertical_t.map_or(0.0, |t0| imu.t - t0);
                self.vertical.update(dt, raw);
                self.vertical_t = Some(imu.t);
            }
        }
    }

    /// Stage 2: one camera frame captured at `t_capture` through the detector, and its marker
    /// fix into the estimator (latency-compensated there).
    pub fn vision(&mut self, image: &Mat, t_capture: f64, prefer_small: bool) -> MarkerReport {
        let r_nb: Option<Matrix3<f64>> = self.estimator.attitude_at(t_capture);
        // The detector predicts where the pad's markers are from the vehicle's state in the
        // pad's own axes (the layout's frame): the estimate is pad-relative in NED axes, so it
        // is turned by the estimated pad heading.
        let estimate = self.estimator.estimate(t_capture);
        let heading = PadPose {
            yaw_rad: estimate.pad_heading_rad.unwrap_or(0.0),
            ..PadPose::default()
        };
        let predicted = heading.vehicle_in_pad_frame(&estimate.state);
        let det = self.detector.detect(image, r_nb.as_ref(), Some(&predicted));
        self.raw.clear();
        self.raw_ok = false;
        if let Ok(d) = &det {
            self.raw.extend_from_slice(&d.raw);
            self.raw_ok = true;
        }
        self.marker_report(det.as_ref().ok(), t_capture, r_nb, prefer_small)
    }

    /// Stage 2 from a frame's recorded detector output (`None`: the detector failed on it):
    /// the pose stage on the raw corners, then the same path into the estimator as
    /// [`Self::vision`].
    pub fn vision_recorded(
        &mut self,
        raw: Option<&[RawMarker]>,
        t_capture: f64,
        prefer_small: bool,
    ) -> MarkerReport {
        let r_nb: Option<Matrix3<f64>> = self.estimator.attitude_at(t_capture);
        self.raw.clear();
        self.raw_ok = raw.is_some();
        // The frame buffer is taken out while the report borrows the stack (an empty
        // `FrameDetections` holds no allocation) and put back after.
        let mut frame = std::mem::replace(&mut self.frame, FrameDetections::empty());
        let ok = raw.is_some_and(|raw| {
            self.raw.extend_from_slice(raw);
            self.detector
                .poses_from_corners_into(raw, r_nb.as_ref(), &mut frame)
                .is_ok()
        });
        let report = self.marker_report(ok.then_some(&frame), t_capture, r_nb, prefer_small);
        self.frame = frame;
        report
    }

    /// The raw ArUco corners of the last frame processed by [`Self::vision`] or
    /// [`Self::vision_recorded`] — the input a replay needs — or `None` when the detector
    /// failed on it (or no frame was processed yet).
    pub fn last_detection(&self) -> Option<&[RawMarker]> {
        self.raw_ok.then_some(self.raw.as_slice())
    }

    /// The shared tail of stage 2: marker choice, observation and estimator update (`det`
    /// `None`: the detector failed, counted).
    fn marker_report(
        &mut self,
        det: Option<&FrameDetections>,
        t_capture: f64,
        r_nb: Option<Matrix3<f64>>,
        prefer_small: bool,
    ) -> MarkerReport {
        self.stats.frames += 1;
        let mut report = MarkerReport {
            t_capture,
            id: -1,
            visible: false,
            relative_ned_m: Vector3::zeros(),
            reprojection_error_px: f64::NAN,
        };
        let Some(det) = det else {
            self.stats.vision_errors += 1;
            return report;
        };
        self.pad_heading_fix(det, t_capture);
        // The fused pad pose (every consistent pad marker in one solve, so the pad stays found
        // while any one marker is; reported at its anchor, for one marker that marker's
        // centre); without it (a joint solve failed its checks) one marker:
        // the small one near the ground, else the best.
        let r = r_nb.unwrap_or_else(Matrix3::identity);
        let fix = if let Some(pad) = &det.pad {
            self.detector
                .pad_observation(pad, t_capture)
                .map(|obs| (obs, r * pad.anchor_body_m, pad.reprojection_error_px))
        } else {
            let small = self
                .small_marker_id
                .filter(|_| prefer_small)
                .and_then(|id| det.markers.iter().find(|m| m.id == id));
            small.or_else(|| det.best_marker()).and_then(|pose| {
                self.detector
                    .observation(pose, t_capture)
                    .map(|obs| (obs, pose.position_ned_m(&r), pose.reprojection_error_px))
            })
        };
        let Some((obs, relative_ned_m, reprojection_error_px)) = fix else {
            return report;
        };
        if self.estimator.update_marker(&obs).is_err() {
            self.stats.estimator_errors += 1;
            return report;
        }
        self.stats.detections += 1;
        report.id = obs.id;
        report.visible = true;
        report.relative_ned_m = relative_ned_m;
        report.reprojection_error_px = reprojection_error_px;
        report
    }

    /// The pad's heading from this frame, into the estimator before the position fix (which
    /// turns the layout's marker offsets into NED with it): from the fused pad pose's rotation
    /// when the joint solve passed its checks (every marker's corners in one rotation), else
    /// from the pad marker seen largest in the image (the best-conditioned single rotation).
    /// A rejected fix is counted.
    fn pad_heading_fix(&mut self, det: &FrameDetections, t_capture: f64) {
        let r_cam_pad = det.pad.as_ref().map(|p| &p.r_cam_pad).or_else(|| {
            det.markers
                .iter()
                .filter(|m| self.pad_ids.contains(&m.id))
                .max_by(|a, b| a.perimeter_px.total_cmp(&b.perimeter_px))
                .map(|m| &m.r_cam_marker)
        });
        if let Some(r_cam_pad) = r_cam_pad
            && self
                .estimator
                .update_pad_heading(t_capture, r_cam_pad, &self.r_body_camera)
                .is_err()
        {
            self.stats.estimator_errors += 1;
        }
    }

    /// Stage 3: the estimate at `t`.
    ///
    /// The estimate is checked by the [`EstimatorMonitor`] first: once it has failed
    /// (latched), this is the monitor's fallback — attitude kept, altitude and climb rate from
    /// its barometer-aided vertical channel — and the mission flies its failsafe descent on it.
    pub fn estimate(&mut self, t: f64) -> Estimate {
        let e = self.estimator.estimate(t);
        if self.health.check(t, &e).is_some() {
            self.health.fallback(&e)
        } else {
            e
        }
    }

    /// The estimator fault, once declared: (time [s], reason).
    pub fn estimator_fault(&self) -> Option<(f64, EstimatorFault)> {
        self.health.fault()
    }

    /// Stages 4–5: mission, supervisor, law and allocation on the estimate; with
    /// [`crate::Actuation::AttitudeTarget`] also the attitude target (see
    /// [`StackOutput::attitude_target`]) on the same setpoint, trims and feed-forwards, with the
    /// supervisor's mode in force.
    pub fn control(
        &mut self,
        t: f64,
        estimate: &Estimate,
    ) -> Result<(MissionOutput, Command, [f64; 4], Option<AttitudeTarget>), FlightError> {
        let mission = self.mission.update(&MissionInput {
            t,
            estimate: estimate.state,
            marker_visible: estimate.marker_visible,
            time_since_fix_s: estimate.time_since_fix_s,
            in_mode2: self.controller.mode() == Mode::LinearPosition,
            estimate_valid: self.health.fault().is_none(),
            pad_heading_rad: estimate.pad_heading_rad,
        })?;
        if mission
            .transition
            .is_some_and(|tr| tr.from == Phase::Arming && tr.to == Phase::TakeOff)
        {
            self.align_on_ground(t);
        }
        if !mission.mode2_allowed {
            self.controller
                .supervisor_mut()
                .force_mode(Mode::AttitudeAltitude);
        }
        // Integral trim while mode 2 flies over a visible marker (see quadd_controller::trim).
        let dt = self.last_control_t.map_or(0.0, |l| t - l);
        self.last_control_t = Some(t);
        let sp = mission.setpoint.position_ned_m;
        let err = Vector2::new(
            estimate.state[quadd_dynamics::state::X] - sp.x,
            estimate.state[quadd_dynamics::state::Y] - sp.y,
        );
        let trim_active = estimate.marker_visible
            && self.controller.mode() == Mode::LinearPosition
            && matches!(mission.phase, Phase::Slide | Phase::Hover | Phase::Descend);
        let off = self.trim.update(dt, trim_active, &err);
        let mut setpoint = mission.setpoint;
        setpoint.position_ned_m.x += off.x;
        setpoint.position_ned_m.y += off.y;
        // Cancel the observed horizontal disturbance (zero on the ground and in the failsafe),
        // and the thrust the design does not predict.
        let ff = self.disturbance.feedforward();
        setpoint.acceleration_ned_m_s2 -= Vector3::new(ff.x, ff.y, self.vertical.feedforward());
        self.vertical_gate = match mission.phase {
            Phase::Climb
            | Phase::Acquire
            | Phase::Search
            | Phase::Align
            | Phase::Slide
            | Phase::Hover
            | Phase::Descend
            | Phase::LostHold
            | Phase::LandInPlace
            | Phase::Touchdown
                if self.health.fault().is_none() =>
            {
                if -estimate.state[quadd_dynamics::state::Z] >= self.vertical_hold_below_m
                    && mission.phase != Phase::Touchdown
                {
                    VerticalGate::Observe
                } else {
                    VerticalGate::Hold
                }
            }
            _ => VerticalGate::Reset,
        };
        let command = self.controller.step(t, &estimate.state, &setpoint)?;
        let flying = mission.armed && mission.phase.airborne();
        let attitude_target = match &mut self.attitude_law {
            None => None,
            Some(law) if flying => Some(law.update(t, command.mode, &estimate.state, &setpoint)?),
            Some(law) => {
                law.reset();
                Some(AttitudeTarget::idle(setpoint.yaw_rad))
            }
        };
        // The observers compare the accelerometer with the thrust that was asked for.
        self.last_thrust_n = Some(attitude_target.map_or(command.allocation.u, |a| a.thrust_n));
        let rotors = if flying {
            command.allocation.omega_rad_s
        } else {
            [self.idle_rad_s; 4]
        };
        Ok((mission, command, rotors, attitude_target))
    }

    /// Ground alignment at take-off, as autopilots do before arming: the vehicle stood still,
    /// so the mean gyro reading is the gyro bias and the mean specific force and field give
    /// roll, pitch and heading — with the noise of one sample divided by √n. Without it the
    /// turn-on gyro bias (≈ 0.3 °/s) leaks into the attitude during the climb, where the
    /// accelerometer cannot see the tilt (it reads the thrust direction).
    fn align_on_ground(&mut self, t: f64) {
        let a = self.alignment;
        if a.n < 10 {
            return;
        }
        let n = f64::from(a.n);
        let mean = ImuSample {
            t,
            gyro: Vector3::zeros(),
            accel: a.accel / n,
            mag: a.mag / n,
        };
        let m = self.estimator.mahony_mut();
        m.set_bias(a.gyro / n);
        m.initialize(&mean);
        // The vehicle stood still: whatever velocity the filter integrated on the ground is
        // accelerometer error. Keep the (unknown) position, zero the velocity.
        let e = self.estimator.estimate(t);
        let p = Vector3::new(
            e.state[quadd_dynamics::state::X],
            e.state[quadd_dynamics::state::Y],
            e.state[quadd_dynamics::state::Z],
        );
        let p_std = e.position_cov[(0, 0)].max(0.0).sqrt();
        self.estimator
            .reset_position(&p, &Vector3::zeros(), p_std, 0.02);
    }

    /// One tick: all stages in the executor's order.
    pub fn tick(
        &mut self,
        sensors: &SensorFrame,
        image: Option<&Mat>,
    ) -> Result<StackOutput, FlightError> {
        let camera = image.map_or(CameraInput::None, CameraInput::Image);
        self.tick_with(sensors, camera)
    }

    /// One tick with the camera input given explicitly: the frame of
    /// `sensors.frame_capture_t` as an image or as its recorded detector output (replay).
    pub fn tick_with(
        &mut self,
        sensors: &SensorFrame,
        camera: CameraInput<'_>,
    ) -> Result<StackOutput, FlightError> {
        self.sense(sensors.imu.as_ref(), sensors.baro.as_ref());
        let prefer_small = self.prefers_small_marker(sensors.t);
        let marker = match (sensors.frame_capture_t, camera) {
            (Some(tc), CameraInput::Image(img)) => Some(self.vision(img, tc, prefer_small)),
            (Some(tc), CameraInput::Recorded(raw)) => {
                Some(self.vision_recorded(raw, tc, prefer_small))
            }
            _ => None,
        };
        let estimate = self.estimate(sensors.t);
        let (mission, command, rotor_speeds_rad_s, attitude_target) =
            self.control(sensors.t, &estimate)?;
        Ok(StackOutput {
            estimate,
            marker,
            mission,
            command,
            rotor_speeds_rad_s,
            attitude_target,
        })
    }

    /// Near the ground the pad's small marker is the one to track (the large one leaves the
    /// view).
    fn prefers_small_marker(&self, t: f64) -> bool {
        let c = self.mission.config();
        let e = self.estimator.estimate(t);
        -e.state[quadd_dynamics::state::Z] - c.landed_height_m < c.small_marker_height_m
    }
}

#[cfg(test)]
#[allow(
    clippy::unwrap_used,
    clippy::float_cmp,
    reason = "tests: a panic is the failure report; idle speeds are exact copies"
)]
mod tests {
    use super::*;
    use crate::config::DEFAULT_GEAR_HEIGHT_M;
    use crate::health::EstimatorFault;

    #[test]
    fn the_reused_flight_design_is_the_one_flight_config_gives() {
        // GIVEN the default vehicle and a heavier one
        let cfg = FlightConfig::default();
        let design = cfg.design();
        let nominal = profile::flight_params(&cfg.vehicle, &design);
        let mut heavy = nominal;
        heavy.m *= 1.3;
        for p in [nominal, nominal, heavy, heavy, nominal] {
            // WHEN designed (a miss or a hit of the last design) THEN it is flight_config's
            let direct = profile::flight_config(&p, &design).unwrap().0;
            assert_eq!(designed(&p, &design).unwrap(), direct);
        }
        assert_ne!(
            designed(&heavy, &design).unwrap(),
            designed(&nominal, &design).unwrap()
        );
    }

    /// A level vehicle at rest on its gear: the IMU reads −g along z and the field.
    fn at_rest(t: f64) -> ImuSample {
        ImuSample {
            t,
            gyro: Vector3::zeros(),
            accel: Vector3::new(0.0, 0.0, -9.81),
            mag: Vector3::new(0.2, 0.0, 0.4),
        }
    }

    fn frame(t: f64, imu: bool, k: u64) -> SensorFrame {
        SensorFrame {
            t,
            imu: imu.then(|| at_rest(t)),
            baro: k.is_multiple_of(20).then_some(BaroSample {
                t,
                altitude_m: DEFAULT_GEAR_HEIGHT_M,
            }),
            frame_capture_t: None,
        }
    }

    #[test]
    fn ticks_without_an_imu_sample_extrapolate_and_a_silent_imu_is_declared_stale() {
        // GIVEN the stack on the ground, its IMU at a quarter of the loop rate (a vehicle's
        // 50 Hz HIGHRES_IMU under a 200 Hz loop)
        let cfg = FlightConfig::default();
        let dt = cfg.tick_s();
        let mut stack = FlightStack::new(&cfg).unwrap();
        let mut k = 0u64;
        while k < 200 {
            let t = k as f64 * dt;
            stack
                .tick_with(&frame(t, k.is_multiple_of(4), k), CameraInput::None)
                .unwrap();
            k += 1;
        }
        // THEN the gaps between samples are no fault
        assert_eq!(stack.estimator_fault(), None);
        let last_imu = (k - 4) as f64 * dt;
        // WHEN the IMU goes silent (the barometer goes on)
        let mut declared = None;
        while k < 400 && declared.is_none() {
            let t = k as f64 * dt;
            stack
                .tick_with(&frame(t, false, k), CameraInput::None)
                .unwrap();
            declared = stack.estimator_fault();
            k += 1;
        }
        // THEN `imu_stale` is declared within a tick of `health.imu_timeout_s` without a sample
        let (t_fault, why) = declared.unwrap();
        assert_eq!(why, EstimatorFault::ImuStale);
        let due = last_imu + cfg.health.imu_timeout_s;
        assert!(
            t_fault >= due - 1e-9 && t_fault <= due + dt + 1e-9,
            "{t_fault} vs {due}"
        );
    }

    #[test]
    fn the_attitude_actuation_carries_a_target_every_tick_and_the_rotor_one_none() {
        // GIVEN the stack in the default actuation and in the attitude actuation
        let rotors = FlightConfig::default();
        let attitude = FlightConfig {
            actuation: crate::Actuation::AttitudeTarget {
                inner_loop_time_constant_s: 0.2,
            },
            ..FlightConfig::default()
        };
        let mut a = FlightStack::new(&rotors).unwrap();
        let mut b = FlightStack::new(&attitude).unwrap();
        a.arm(0.0);
        b.arm(0.0);
        // WHEN they tick on the ground through the arming phase
        for k in 0..100u64 {
            let t = k as f64 * rotors.tick_s();
            let oa = a.tick_with(&frame(t, true, k), CameraInput::None).unwrap();
            let ob = b.tick_with(&frame(t, true, k), CameraInput::None).unwrap();
            // THEN the rotor actuation has no target, the attitude one an idle target (level,
            // zero thrust), and everything else is the same
            assert_eq!(oa.attitude_target, None);
            let target = ob.attitude_target.unwrap();
            assert_eq!(target, AttitudeTarget::idle(ob.mission.setpoint.yaw_rad));
            assert_eq!(oa.command, ob.command);
            assert_eq!(oa.rotor_speeds_rad_s, ob.rotor_speeds_rad_s);
        }
        // AND an absurd inner-loop time constant is refused, naming its key
        let bad = FlightConfig {
            actuation: crate::Actuation::AttitudeTarget {
                inner_loop_time_constant_s: 0.0,
            },
            ..FlightConfig::default()
        };
        let e = FlightStack::new(&bad).err().unwrap().to_string();
        assert!(e.contains("link.inner_loop_time_constant_s"), "{e}");
        // AND the vehicle check reports the law's verified spectrum
        let report = attitude.check_vehicle().unwrap();
        let at = report.attitude_target.unwrap();
        assert!(at.spectral_radius < 1.0 && at.delayed_spectral_radius < 1.0);
        assert!(
            FlightConfig::default()
                .check_vehicle()
                .unwrap()
                .attitude_target
                .is_none()
        );
    }

    #[test]
    fn a_land_request_on_the_ground_disarms_without_taking_off() {
        let cfg = FlightConfig::default();
        let mut stack = FlightStack::new(&cfg).unwrap();
        stack.arm(0.0);
        let out = stack
            .tick_with(&frame(0.0, true, 0), CameraInput::None)
            .unwrap();
        assert_eq!(out.mission.phase, Phase::Arming);
        stack.request_land();
        let out = stack
            .tick_with(&frame(cfg.tick_s(), true, 1), CameraInput::None)
            .unwrap();
        assert_eq!(out.mission.phase, Phase::Disarmed);
        assert!(!out.mission.armed);
        assert_eq!(out.rotor_speeds_rad_s, [stack.idle_rad_s; 4]);
    }
}
