//! Every message the daemon publishes, defined once: the `#[repr(C)]` zero-copy payloads of the
//! iceoryx2 services `quadd/<instance>/<topic>` and the topic names shared with the MCAP log.
//!
//! Frames and units follow docs/README.md: SI units, inertial frame NED (z down), body frame FRD,
//! ZYX Euler angles (paper eq. 6), the pinned state order `[x y z vx vy vz phi theta psi p q r]`.
//! Every payload starts with `t`, the time its data is valid for, in seconds since the start of
//! the run (simulated time in `--sim`, monotonic time since start on hardware).
//!
//! The payloads are plain C structs (no pointers, no `Drop`), so a subscriber in another
//! process — Rust, C, or Python through the official iceoryx2 bindings with a `ctypes.Structure`
//! of the same layout — reads them directly from shared memory. Only [`StateSample`] is pinned;
//! the others are documented here and versioned by their `type_name`.

#[cfg(feature = "iceoryx2")]
use iceoryx2::prelude::ZeroCopySend;
use quadd_flight::paper::StateFeedbackOutput;
use quadd_flight::stack::StackOutput;
use quadd_vision::detect::RawMarker;

/// One topic: its MCAP name and its iceoryx2 service suffix.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Topic {
    /// MCAP topic (with the leading slash), e.g. `/estimate/state`.
    pub log: &'static str,
}

impl Topic {
    /// The iceoryx2 service name suffix: the log topic without its leading slash.
    pub fn service_suffix(&self) -> &'static str {
        self.log.trim_start_matches('/')
    }

    /// The full iceoryx2 service name `quadd/<instance>/<topic>` (allocates; call at start-up).
    pub fn service_name(&self, instance: &str) -> String {
        format!("quadd/{instance}/{}", self.service_suffix())
    }
}

/// `/truth/state`: the simulated vehicle's true state ([`StateSample`]); sim only.
pub const TRUTH_STATE: Topic = Topic {
    log: "/truth/state",
};
/// `/estimate/state`: the state the controller used ([`StateSample`]).
pub const ESTIMATE_STATE: Topic = Topic {
    log: "/estimate/state",
};
/// `/control/command`: the controller's output ([`CommandSample`]).
pub const CONTROL_COMMAND: Topic = Topic {
    log: "/control/command",
};
/// `/vision/marker`: the marker observation ([`MarkerSample`]).
pub const VISION_MARKER: Topic = Topic {
    log: "/vision/marker",
};
/// `/imu`: the IMU sample ([`ImuPayload`]).
pub const IMU: Topic = Topic { log: "/imu" };
/// `/loop/timing`: per-tick timing ([`TimingSample`]).
pub const LOOP_TIMING: Topic = Topic {
    log: "/loop/timing",
};
/// `/pose`: the vehicle pose ([`PoseSample`]; `foxglove.PoseInFrame` in the log).
pub const POSE: Topic = Topic { log: "/pose" };
/// `camera/image`: the camera frames of the vision scenarios. On iceoryx2 every frame
/// ([`CameraFrame`]), written straight into shared memory and read by subscribers in place; in
/// the log every `log.image_every_n_frames`-th processed frame as `foxglove.CompressedImage`
/// (JPEG or PNG, encoded by the recorder thread), `t` and `timestamp` its capture time.
pub const CAMERA_IMAGE: Topic = Topic {
    log: "/camera/image",
};
/// `/baro` (log only): each barometer sample the estimator received ([`BaroPayload`]), a
/// replay input of the vision scenarios.
pub const BARO: Topic = Topic { log: "/baro" };
/// `/vision/detection` (log only): per processed camera frame, the detector's raw ArUco
/// corners ([`DetectionSample`]) — the camera input replay feeds to the pose stage.
pub const VISION_DETECTION: Topic = Topic {
    log: "/vision/detection",
};
/// `/events`: mode switches, failsafes and other discrete events (log only, not pinned).
pub const EVENTS: Topic = Topic { log: "/events" };

/// The topics published on iceoryx2 every tick, in publication order.
pub const PUBLISHED: [Topic; 7] = [
    TRUTH_STATE,
    ESTIMATE_STATE,
    CONTROL_COMMAND,
    VISION_MARKER,
    IMU,
    LOOP_TIMING,
    POSE,
];

/// **Pinned** (docs/shared-memory.md) payload of `truth/state` and `estimate/state`, published every tick,
/// no user header.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
#[cfg_attr(feature = "iceoryx2", type_name("quadd::StateSample"))]
pub struct StateSample {
    /// Seconds since start [s].
    pub t: f64,
    /// The pinned state order: position NED [m], velocity NED [m/s], Euler angles φ θ ψ [rad]
    /// (ZYX, eq. 6), body rates p q r [rad/s] (FRD).
    pub state: [f64; 12],
}

/// Payload of `control/command`: the commanded wrench and the rotor speeds that realize it.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
#[cfg_attr(feature = "iceoryx2", type_name("quadd::CommandSample"))]
pub struct CommandSample {
    /// Seconds since start [s] (the sample the command was computed for).
    pub t: f64,
    /// Total thrust u [N], along −z_b.
    pub u: f64,
    /// Body moments [Mα, Mβ, Mγ] [N·m], FRD.
    pub moments: [f64; 3],
    /// Rotor speeds Ω₁..Ω₄ [rad/s], rotor order of the paper's Fig. 2 (for ideal actuators:
    /// √ of H⁻¹ [u, M], negative squares shown as 0).
    pub omega: [f64; 4],
    /// Control mode: 1 (Lemma 1 + 2) or 2 (linear state feedback), paper §4.
    pub mode: u32,
    /// 1 when the allocation saturated a rotor, else 0.
    pub saturated: u32,
}

/// Payload of `vision/marker`: the landing marker as seen by the camera.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
#[cfg_attr(feature = "iceoryx2", type_name("quadd::MarkerSample"))]
pub struct MarkerSample {
    /// Capture time of the frame [s since start].
    pub t: f64,
    /// Marker centre relative to the vehicle, NED [m] (zeros when not visible).
    pub position_ned_m: [f64; 3],
    /// RMS corner reprojection error [px] (0 when not visible).
    pub reproj_err_px: f64,
    /// ArUco id of the marker (−1 when none).
    pub id: i32,
    /// 1 when the marker was detected in this frame, else 0.
    pub visible: u32,
}

/// Payload of `imu`: one IMU sample, body frame FRD.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
#[cfg_attr(feature = "iceoryx2", type_name("quadd::ImuPayload"))]
pub struct ImuPayload {
    /// Sample time [s since start].
    pub t: f64,
    /// Angular rate [rad/s], FRD.
    pub gyro: [f64; 3],
    /// Specific force [m/s²], FRD (≈ [0, 0, −g] at rest, level).
    pub accel: [f64; 3],
    /// Magnetic field [gauss], FRD.
    pub mag: [f64; 3],
}

/// Payload of `loop/timing`: how one tick went.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
#[cfg_attr(feature = "iceoryx2", type_name("quadd::TimingSample"))]
pub struct TimingSample {
    /// The tick's nominal time [s since start].
    pub t: f64,
    /// Time since the previous tick started [µs]: wall-clock in real time, the simulated period
    /// in lockstep simulation.
    pub period_us: f64,
    /// Wall-clock time spent in the tick's stages [µs].
    pub compute_us: f64,
    /// Tick index since start.
    pub tick: u64,
    /// 1 when the tick missed its deadline (real time: started more than one period late or
    /// computed longer than a period; lockstep sim: computed longer than a period), else 0.
    pub deadline_miss: u32,
    /// Padding, always 0 (explicit so foreign layouts match).
    pub reserved: u32,
}

/// Payload of `pose`: the vehicle pose (the log writes it as `foxglove.PoseInFrame`).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
#[cfg_attr(feature = "iceoryx2", type_name("quadd::PoseSample"))]
pub struct PoseSample {
    /// Seconds since start [s].
    pub t: f64,
    /// Position of the body origin, NED [m].
    pub position_ned_m: [f64; 3],
    /// Hamilton quaternion [x, y, z, w] rotating body FRD vectors into NED.
    pub orientation_xyzw: [f64; 4],
}

impl PoseSample {
    /// The pose of state `x` (pinned order) at time `t` [s].
    pub fn from_state(t: f64, x: &[f64; 12]) -> Self {
        let (phi, theta, psi) = (x[6] * 0.5, x[7] * 0.5, x[8] * 0.5);
        let (sr, cr) = phi.sin_cos();
        let (sp, cp) = theta.sin_cos();
        let (sy, cy) = psi.sin_cos();
        // q = q_z(ψ) ⊗ q_y(θ) ⊗ q_x(φ): the ZYX sequence of eq. (6).
        let w = cr * cp * cy + sr * sp * sy;
        let qx = sr * cp * cy - cr * sp * sy;
        let qy = cr * sp * cy + sr * cp * sy;
        let qz = cr * cp * sy - sr * sp * cy;
        Self {
            t,
            position_ned_m: [x[0], x[1], x[2]],
            orientation_xyzw: [qx, qy, qz, w],
        }
    }
}

/// Width of a [`CameraFrame`] [px].
pub const FRAME_WIDTH: usize = 640;
/// Height of a [`CameraFrame`] [px].
pub const FRAME_HEIGHT: usize = 480;

/// Payload of `camera/image`: one 8-bit gray camera frame, row-major, 640 × 480 (the default
/// synthetic camera). Frames of another size are not published.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
#[cfg_attr(feature = "iceoryx2", type_name("quadd::CameraFrame"))]
pub struct CameraFrame {
    /// Capture (exposure) time [s since start].
    pub t: f64,
    /// Frame counter since start.
    pub index: u64,
    /// Width [px] (= [`FRAME_WIDTH`]).
    pub width: u32,
    /// Height [px] (= [`FRAME_HEIGHT`]).
    pub height: u32,
    /// Gray levels, row-major, `width × height` bytes.
    pub pixels: [u8; FRAME_WIDTH * FRAME_HEIGHT],
}

/// A barometer sample (log topic `/baro`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaroPayload {
    /// Time the sample is valid for [s since start].
    pub t: f64,
    /// Pressure altitude above the start point [m] (h = −z), noisy and quantized.
    pub altitude_m: f64,
}

/// Markers one [`DetectionSample`] holds (the default pad has 2; more raw detections of pad
/// ids in one frame, e.g. reflections, are counted in [`DetectionSample::overflow`]).
pub const MAX_LOGGED_MARKERS: usize = 8;

/// One marker of a [`DetectionSample`]: ArUco id and corners.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RawMarkerSample {
    /// ArUco id.
    pub id: i32,
    /// Corners [u, v] in ArUco order (top-left, top-right, bottom-right, bottom-left of the
    /// printed marker) [px, distorted full-image coordinates, origin at the top-left pixel].
    pub corners_px: [[f64; 2]; 4],
}

/// The detector's raw output for one processed camera frame (log topic `/vision/detection`):
/// every pad-id marker ArUco found in the search that gave the frame's result, before any
/// pose. Fixed size, so the tick never allocates to log it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectionSample {
    /// The tick that processed the frame [s since start].
    pub t: f64,
    /// Capture time of the frame [s since start].
    pub t_capture: f64,
    /// False when the detector failed on the frame (nothing reached the estimator).
    pub ok: bool,
    /// Markers used in `markers`.
    pub n: usize,
    /// The markers, `n` of them.
    pub markers: [RawMarkerSample; MAX_LOGGED_MARKERS],
    /// Raw markers beyond [`MAX_LOGGED_MARKERS`], not logged (such a frame cannot be replayed
    /// exactly).
    pub overflow: u32,
}

/// A discrete event of the run (log topic `/events`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Event {
    /// Time [s since start].
    pub t: f64,
    /// What happened.
    pub kind: EventKind,
    /// A number qualifying it (see [`EventKind`]).
    pub value: f64,
}

/// The kinds of [`Event`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EventKind {
    /// The supervisor switched mode; `value` is the new mode (1 or 2).
    ModeSwitch,
    /// Failsafe: tilt beyond `failsafe.max_tilt_rad`; `value` is the tilt [rad]. The run aborts.
    TiltLimit,
    /// Failsafe: paper profile — the state became non-finite or the integrator failed, the run
    /// aborts; hover/landing — the estimator health monitor (`quadd_sim::health`) declared the
    /// estimate invalid, `value` the reason (0 non-finite, 1 IMU silent, 2 barometer gated,
    /// 3 climb rate inconsistent), and the mission descends level (`failsafe_descent`).
    EstimatorInvalid,
    /// Failsafe: `failsafe.max_consecutive_deadline_misses` reached; `value` is the count.
    DeadlineMisses,
    /// Optional work dropped after [`EventKind::DeadlineMisses`]: camera images are no longer
    /// logged for the rest of the run; `value` is the number of images queued until then.
    ImageLoggingStopped,
    /// A stop was requested by SIGINT/SIGTERM; `value` is the signal number.
    Stop,
    /// Failsafe (`--hardware`): the link to the vehicle was lost; commanding stops, exit 1.
    LinkLost,
    /// `--hardware`: the vehicle accepted the arm command (`value` 1) after the pre-arm checks.
    Armed,
    /// Vision scenarios: the mission entered a phase; `value` is its index in
    /// `quadd_sim::scenario::PHASE_NAMES` (idle 0 … disarmed 13, failsafe_descent 14).
    Phase,
    /// `--hardware --camera`: the capture stopped (end of the video file, device gone);
    /// `value` is the number of frames delivered. The loop carries on; the mission's
    /// marker-lost rules take over.
    CameraStopped,
    /// Failsafe (`--hardware`): no disarm within `failsafe.land_timeout_s` of the land request
    /// (the first SIGINT/SIGTERM); the vehicle is force-disarmed, exit 1; `value` the time-out [s].
    LandTimeout,
    /// `--hardware`: the vehicle's HEARTBEAT showed a new flight mode; `value` is its
    /// `custom_mode` (decoded by `quadd_link::autopilot::mode_name`; the summary's
    /// `autopilot.modes` has the names).
    VehicleMode,
    /// Failsafe (`--hardware`, a profile with a flight mode): the vehicle left it on its own
    /// (its failsafe, the pilot); quadd stops commanding, exit 1; `value` the new custom mode.
    AutopilotTookOver,
}

impl EventKind {
    /// The name written to the log.
    pub fn name(self) -> &'static str {
        match self {
            EventKind::ModeSwitch => "mode_switch",
            EventKind::TiltLimit => "failsafe_tilt_limit",
            EventKind::EstimatorInvalid => "failsafe_estimator_invalid",
            EventKind::DeadlineMisses => "failsafe_deadline_misses",
            EventKind::ImageLoggingStopped => "image_logging_stopped",
            EventKind::Stop => "stop_requested",
            EventKind::LinkLost => "failsafe_link_lost",
            EventKind::Armed => "armed",
            EventKind::Phase => "mission_phase",
            EventKind::CameraStopped => "camera_stopped",
            EventKind::LandTimeout => "failsafe_land_timeout",
            EventKind::VehicleMode => "vehicle_mode",
            EventKind::AutopilotTookOver => "failsafe_autopilot_took_over",
        }
    }
}

/// Everything one tick produced: what the recorder writes and the publishers send.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickRecord {
    /// Truth (sim only).
    pub truth: Option<StateSample>,
    /// The estimate the controller used.
    pub estimate: StateSample,
    /// The command.
    pub command: CommandSample,
    /// The marker observation, when a camera frame was due this tick.
    pub marker: Option<MarkerSample>,
    /// The IMU sample the stack got this tick (`None`: no new sample; `/imu` is not written).
    pub imu: Option<ImuPayload>,
    /// Timing.
    pub timing: TimingSample,
}

impl CommandSample {
    /// The `/control/command` of a tick at `t` [s] (shared with [`quadd_logtools::replay`]).
    pub fn of_stack(t: f64, out: &StackOutput) -> Self {
        let c = &out.command;
        Self {
            t,
            u: c.wrench.u,
            moments: [c.wrench.moments.x, c.wrench.moments.y, c.wrench.moments.z],
            omega: out.rotor_speeds_rad_s,
            mode: u32::from(c.mode.number()),
            saturated: u32::from(c.allocation.saturation.any()),
        }
    }

    /// The `/control/command` of a paper-profile tick (ideal actuators: never saturated).
    pub fn of_paper(out: &StateFeedbackOutput) -> Self {
        Self {
            t: out.t,
            u: out.wrench.u,
            moments: [
                out.wrench.moments.x,
                out.wrench.moments.y,
                out.wrench.moments.z,
            ],
            omega: out.rotor_speeds_rad_s,
            mode: u32::from(out.mode.number()),
            saturated: 0,
        }
    }
}

impl DetectionSample {
    /// The `/vision/detection` record of a frame captured at `t_capture` and processed by the tick
    /// at `t` [s]: the stack's [`quadd_flight::FlightStack::last_detection`] (`None`: the
    /// detector failed).
    pub fn of_markers(t: f64, t_capture: f64, raw: Option<&[RawMarker]>) -> Self {
        let mut d = Self {
            t,
            t_capture,
            ok: raw.is_some(),
            n: 0,
            markers: [RawMarkerSample::default(); MAX_LOGGED_MARKERS],
            overflow: 0,
        };
        for m in raw.unwrap_or_default() {
            if d.n == MAX_LOGGED_MARKERS {
                d.overflow += 1;
                continue;
            }
            let c = &m.corners_px;
            d.markers[d.n] = RawMarkerSample {
                id: m.id,
                corners_px: [
                    [c[0].x, c[0].y],
                    [c[1].x, c[1].y],
                    [c[2].x, c[2].y],
                    [c[3].x, c[3].y],
                ],
            };
            d.n += 1;
        }
        d
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn service_names_follow_the_pinned_scheme() {
        assert_eq!(
            ESTIMATE_STATE.service_name("default"),
            "quadd/default/estimate/state"
        );
        assert_eq!(LOOP_TIMING.service_name("a"), "quadd/a/loop/timing");
    }

    #[test]
    fn state_sample_layout_is_thirteen_doubles() {
        assert_eq!(core::mem::size_of::<StateSample>(), 13 * 8);
        assert_eq!(core::mem::align_of::<StateSample>(), 8);
    }

    #[test]
    fn pose_quaternion_rotates_body_vectors_like_eq_6() {
        let x = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.3, -0.2, 1.1, 0.0, 0.0, 0.0];
        let p = PoseSample::from_state(0.0, &x);
        let [qx, qy, qz, w] = p.orientation_xyzw;
        let r = quadd_dynamics::kinematics::rotation_matrix(0.3, -0.2, 1.1);
        // Rotation matrix of the quaternion.
        let q = [
            [
                1.0 - 2.0 * (qy * qy + qz * qz),
                2.0 * (qx * qy - qz * w),
                2.0 * (qx * qz + qy * w),
            ],
            [
                2.0 * (qx * qy + qz * w),
                1.0 - 2.0 * (qx * qx + qz * qz),
                2.0 * (qy * qz - qx * w),
            ],
            [
                2.0 * (qx * qz - qy * w),
                2.0 * (qy * qz + qx * w),
                1.0 - 2.0 * (qx * qx + qy * qy),
            ],
        ];
        for (i, row) in q.iter().enumerate() {
            for (j, v) in row.iter().enumerate() {
                assert!((v - r[(i, j)]).abs() < 1e-12, "{i}{j}");
            }
        }
    }
}
