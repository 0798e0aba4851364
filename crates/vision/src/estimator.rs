//! The 200 Hz state estimator.

use nalgebra::Vector3;

/// A marker measurement for the estimator, produced by
/// [`crate::detect::MarkerDetector::observation`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarkerObservation {
    /// Capture (exposure) time of the frame [s since start] — not the time it was processed.
    pub t: f64,
    /// ArUco id of the marker used.
    pub id: i32,
    /// Marker centre relative to the vehicle (body origin), body frame FRD [m].
    pub marker_body_m: Vector3<f64>,
    /// Marker centre relative to the pad origin, NED [m].
    pub marker_offset_ned_m: Vector3<f64>,
    /// 1σ position noise per axis [m].
    pub std_m: f64,
    /// RMS corner reprojection error [px] (for logging).
    pub reprojection_error_px: f64,
}
