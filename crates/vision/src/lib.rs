//! Vision and state estimation for the `quadd` quadrotor (paper §5, `shared/paper.md`): the
//! vehicle carries a downward camera, detects a landing marker and fuses the marker position with
//! an IMU attitude (Mahony filter) in a Kalman filter to produce the 12-state estimate the
//! two-mode controller needs, at 200 Hz.
//!
//! * [`camera`] — pinhole + OpenCV distortion intrinsics, camera-to-body extrinsics, calibration
//!   YAML I/O.
//! * [`calibrate`] — intrinsic calibration from chessboard images; position-bias / rotation-offset
//!   calibration from observations with known marker poses.
//! * [`pad`] — the landing pad: ArUco dictionary, marker ids, sizes and positions.
//! * [`render`] — synthetic camera: the pad as seen from a vehicle pose (homography warp), with
//!   noise, blur, exposure and lens distortion, deterministic per seed.
//! * [`detect`] — ArUco detection with sub-pixel corners, IPPE-square pose, ambiguity and
//!   reprojection checks, ROI tracking.
//! * [`mahony`] — explicit complementary filter on SO(3) with gyro-bias estimation.
//! * [`kalman`] — marker-relative position/velocity Kalman filter with Mahalanobis gating and
//!   latency compensation.
//! * [`estimator`] — the 200 Hz estimator producing the pinned state.
//!
//! # Frames and units
//!
//! SI units. NED inertial frame with its origin at the landing pad (so the estimated position
//! is the vehicle's position relative to the pad), body frame FRD, Euler angles in the eq. (6)
//! ZYX sequence, OpenCV camera frame (x right, y down, z optical axis); see [`camera`] for the
//! mount and [`pad`] for the marker frame.

#![allow(
    clippy::neg_cmp_op_on_partial_ord,
    reason = "negated comparisons reject NaN on purpose: `!(x > 0.0)` is true for NaN, `x <= 0.0` is not"
)]

pub mod calibrate;
pub mod camera;
pub mod detect;
pub mod error;
pub mod estimator;
pub mod kalman;
pub mod mahony;
pub mod pad;
pub mod render;

pub use error::{Result, VisionError};
