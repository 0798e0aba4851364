//! Vision and state estimation for the `quadd` quadrotor (paper §5, `docs/paper.md`): the
//! vehicle carries a downward camera, detects a landing marker and fuses the marker position with
//! an IMU attitude (Mahony filter) in a Kalman filter to produce the 12-state estimate the
//! two-mode controller needs, at 200 Hz.
//!
//! * [`camera`] — pinhole + OpenCV distortion intrinsics, camera-to-body extrinsics, calibration
//!   YAML I/O.
//! * [`calibrate`] — intrinsic calibration from chessboard images; position-bias / rotation-offset
//!   calibration from observations with known marker poses.
//! * [`calibration_views`] — synthetic chessboard views with known intrinsics, to test a
//!   calibration end to end.
//! * [`pad`] — the landing pad: ArUco dictionary, marker ids, sizes and positions.
//! * [`pad_print`] — the pad as a printable 1:1 sheet (SVG, PDF, PNG) for `quadd pad`.
//! * [`render`] — synthetic camera: the pad as seen from a vehicle pose (homography warp), with
//!   noise, blur, exposure and lens distortion, deterministic per seed.
//! * [`detect`] — ArUco detection with sub-pixel corners, IPPE-square pose, ambiguity and
//!   reprojection checks, ROI tracking.
//! * [`edge_refine`] — sub-pixel marker corners from line fits to the four outer border edges.
//! * [`pnp`] — IPPE-square pose and Levenberg–Marquardt refinement in nalgebra, without
//!   allocation (agreeing with OpenCV 4.6 on the same corners).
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
pub mod calibration_views;
pub mod camera;
pub mod detect;
pub mod edge_refine;
pub mod error;
pub mod estimator;
pub mod image_io;
pub mod kalman;
pub mod mahony;
pub mod pad;
pub mod pad_print;
pub mod pnp;
pub mod render;

pub use error::{Result, VisionError};

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

/// Everything the vision pipeline needs, as one serializable section (the daemon's `vision`
/// TOML table): camera, optional calibration file, pad, detector, renderer and estimator.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VisionConfig {
    /// Camera model (intrinsics are replaced by `calibration_file` if given).
    pub camera: camera::CameraConfig,
    /// OpenCV calibration YAML to load the intrinsics from.
    pub calibration_file: Option<PathBuf>,
    /// Landing pad.
    pub pad: pad::PadConfig,
    /// Detector and tracker.
    pub detector: detect::DetectorConfig,
    /// Synthetic camera (simulation only).
    pub render: render::RenderConfig,
    /// Estimator (Mahony + Kalman).
    pub estimator: estimator::EstimatorConfig,
}

impl VisionConfig {
    /// Loads `calibration_file` (if set) into the camera intrinsics, then validates every part.
    pub fn resolve(&mut self) -> Result<()> {
        if let Some(path) = &self.calibration_file {
            self.camera.intrinsics = camera::Intrinsics::load_yaml(path)?;
        }
        self.validate()
    }

    /// Validates every part.
    pub fn validate(&self) -> Result<()> {
        self.camera.validate()?;
        self.pad.validate()?;
        self.detector.validate()?;
        self.render.validate()?;
        self.estimator.validate()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_config_is_valid_and_a_bad_part_is_reported() {
        let mut c = VisionConfig::default();
        c.resolve().expect("defaults are valid");
        c.detector.max_reprojection_error_px = -1.0;
        assert!(
            matches!(c.validate(), Err(VisionError::InvalidConfig(m)) if m.contains("max_reprojection_error_px"))
        );
        let mut c = VisionConfig {
            calibration_file: Some(PathBuf::from("/nonexistent/cam.yaml")),
            ..VisionConfig::default()
        };
        let err = c.resolve().expect_err("missing file");
        assert!(err.to_string().contains("/nonexistent/cam.yaml"), "{err}");
    }
}
