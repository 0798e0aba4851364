//! ArUco marker detection and pose (OpenCV 4.6 `aruco` contrib module), with region-of-interest
//! tracking.
//!
//! Per frame: `aruco::detect_markers` on a region of interest around the predicted marker
//! location, falling back to the full frame, with sub-pixel corners from line fits to each
//! marker's four outer border edges ([`crate::edge_refine`], by default), then for each pad
//! marker IPPE for a square ([`crate::pnp::ippe_square`]: OpenCV's `solvePnPGeneric` with
//! `SOLVEPNP_IPPE_SQUARE`, in nalgebra and without allocation) on the object points (−h, h),
//! (h, h), (h, −h), (−h, −h) (see [`crate::pad`] for the marker frame). IPPE returns the two poses a
//! planar square admits; the one whose marker normal agrees with the known attitude (the pad is
//! level) is kept, and a detection is rejected when its RMS reprojection error is too large,
//! when no solution has a plausible normal, or — without an attitude — when the two solutions
//! are too close to call (ambiguous).
//!
//! Output: the marker centre in the camera frame (OpenCV axes), in the body frame (through the
//! extrinsics) and, given the attitude, the pad origin relative to the vehicle in NED — the
//! measurement of paper §5 ("the position of the origin of the target relative to drone, using
//! the IMU data to calculate the orientation").
//!
//! The two steps are separable: the image step yields [`RawMarker`]s (id and corner pixels,
//! [`FrameDetections::raw`]), and [`MarkerDetector::poses_from_corners`] runs the pose step —
//! the only one whose result reaches the estimator — on recorded corners without an image, so
//! a run can be replayed from its logged detections. The ROI track is an output of the pose
//! step and an input of the image step only.

use nalgebra::{Matrix3, Rotation3, Vector2, Vector3};
use opencv::aruco::{self, DetectorParameters, Dictionary};
use opencv::core::{self as cvcore, Mat, Point2f, Ptr, Rect, ToInputArray, Vector};
use opencv::imgproc;
use opencv::prelude::*;
use serde::{Deserialize, Serialize};

use quadd_dynamics::state::State;

use crate::camera::{CameraConfig, Extrinsics, Intrinsics};
use crate::edge_refine::EdgeRefiner;
use crate::error::{Result, VisionError};
use crate::estimator::MarkerObservation;
use crate::pad::PadConfig;
use crate::pnp;

/// ArUco corner refinement (OpenCV `CornerRefineMethod`).
///
/// Measured on rendered frames of the default pad (OpenCV 4.6, noise 2 DN): `Subpixel` with a
/// 5 px half-window leaves corners ≈ 0.1 px inside the marker (range error 0.1–0.6%, more with
/// blur); `Contour` leaves them ≈ 0.5–0.7 px inside (range error up to 2.8%); `None` gives
/// integer corners; `Edges` leaves no measurable bias (worst pad error 0.04 of the bound
/// 1 % of range + 5 mm from 0.4 to 2.5 m, against 0.32 for `Subpixel`: the `accuracy` example;
/// on OpenCV-Python renders `py/bench/bench_detector_opencv.py`, docs/landing.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CornerRefinement {
    /// Integer contour corners.
    None,
    /// `cornerSubPix` on each corner's neighbourhood (`CORNER_REFINE_SUBPIX`, or the
    /// per-marker window of [`DetectorConfig::refinement_window_cells`]).
    Subpixel,
    /// Lines fitted to the contour's sides, intersected (`CORNER_REFINE_CONTOUR`).
    Contour,
    /// Sub-pixel step-edge fits along the marker's four outer border lines, corners at the
    /// lines' intersections ([`crate::edge_refine`], AprilTag's refinement), on ArUco's contour
    /// corners; `cornerSubPix` with the per-marker window where the edge fit fails. The
    /// default: unbiased under any symmetric blur, where a corner window is pulled inside.
    Edges,
}

/// Detector and tracker options.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DetectorConfig {
    /// Sub-pixel corner refinement method.
    pub refinement: CornerRefinement,
    /// Half-size of the `Subpixel` refinement window \[px\] when `refinement_window_cells` is 0.
    pub refinement_window_px: i32,
    /// `Subpixel` with a window per marker: half-size = this × the marker's cell (bit) size in
    /// the image, within 2..=`refinement_window_max_px` (0: one fixed `refinement_window_px`
    /// for all). A blurred square's corner is rounded over about the blur radius, which pulls a
    /// small window's `cornerSubPix` solution inside the marker (a range bias); a window near
    /// one cell sees mostly the straight border edges and stays clear of the inner bits.
    pub refinement_window_cells: f64,
    /// Largest per-marker refinement half-window \[px\].
    pub refinement_window_max_px: i32,
    /// Reject a pose whose RMS corner reprojection error exceeds this \[px\].
    pub max_reprojection_error_px: f64,
    /// With an attitude: reject a pose whose marker normal is further than this from vertical
    /// \[deg\] (the pad is level).
    pub max_normal_error_deg: f64,
    /// Without an attitude: the second IPPE solution's reprojection error must exceed the
    /// first's by this factor, or the detection is flagged ambiguous and not used for the best
    /// marker.
    pub ambiguity_ratio: f64,
    /// Reject markers whose shortest side is below this \[px\]: tiny markers give poor depth.
    pub min_side_px: f64,
    /// Reject markers with a corner closer to the image border than this fraction of their
    /// side (a marker cut by the border can still decode, with a shrunken quad).
    pub min_border_margin_frac: f64,
    /// Search a region of interest around the predicted marker location first.
    pub roi_tracking: bool,
    /// ROI margin around the predicted marker bounding box, as a fraction of its larger side,
    /// capped at `roi_max_margin_px`.
    pub roi_margin: f64,
    /// Largest ROI margin \[px\] (inter-frame motion left after prediction).
    pub roi_max_margin_px: i32,
    /// Smallest ROI side \[px\].
    pub roi_min_size_px: i32,
    /// OpenCV adaptive-threshold window sizes for full-frame searches: min, max, step \[px\]
    /// (OpenCV defaults 3, 23, 10). Each window is one thresholding pass over the image, the
    /// detector's main cost.
    pub adaptive_thresh_win: [i32; 3],
    /// In ROI searches use one threshold window matched to the tracked marker's cell size
    /// (cell side rounded to an odd size, 5..=31 px).
    pub roi_single_threshold_window: bool,
    /// Minimum marker perimeter as a fraction of the larger image (or ROI) side.
    pub min_marker_perimeter_rate: f64,
    /// Use the ArUco3 speed-up (`useAruco3Detection`).
    pub use_aruco3: bool,
    /// Position noise model: 1σ per axis = `position_std_base_m + position_std_range_k · r²/s`
    /// for range r \[m\] and marker side s \[m\]: the depth error of a square seen with a fixed
    /// pixel noise σ_px grows as r² σ_px / (f s), so `position_std_range_k` ≈ σ_px / f plus
    /// margin for corner bias (dimensionless).
    pub position_std_base_m: f64,
    /// See `position_std_base_m` (dimensionless).
    pub position_std_range_k: f64,
    /// Board fusion: a marker joins the pad solve when its own pose puts the pad origin within
    /// this fraction of the range (+ 2 cm) of the best marker's (dimensionless).
    pub fusion_gate_frac: f64,
    /// Board fusion: Levenberg–Marquardt iterations ([`crate::pnp::refine_lm`]).
    pub fusion_lm_iterations: i32,
}

impl Default for DetectorConfig {
    fn default() -> Self {
        Self {
            refinement: CornerRefinement::Edges,
            refinement_window_px: 5,
            refinement_window_cells: 0.7,
            refinement_window_max_px: 12,
            max_reprojection_error_px: 1.5,
            max_normal_error_deg: 30.0,
            ambiguity_ratio: 1.2,
            min_side_px: 24.0,
            min_border_margin_frac: 0.1,
            roi_tracking: true,
            roi_margin: 0.3,
            roi_max_margin_px: 40,
            roi_min_size_px: 48,
            adaptive_thresh_win: [5, 23, 9],
            roi_single_threshold_window: true,
            min_marker_perimeter_rate: 0.03,
            use_aruco3: false,
            position_std_base_m: 0.004,
            position_std_range_k: 1e-3,
            fusion_gate_frac: 0.05,
            fusion_lm_iterations: 20,
        }
    }
}

impl DetectorConfig {
    /// Checks ranges.
    pub fn validate(&self) -> Result<()> {
        let bad = |w: &str| Err(VisionError::InvalidConfig(format!("detector: {w}")));
        if !(self.max_reprojection_error_px.is_finite() && self.max_reprojection_error_px > 0.0) {
            return bad("max_reprojection_error_px must be positive");
        }
        if !(self.max_normal_error_deg.is_finite() && self.max_normal_error_deg > 0.0) {
            return bad("max_normal_error_deg must be positive");
        }
        if !(self.ambiguity_ratio.is_finite() && self.ambiguity_ratio >= 1.0) {
            return bad("ambiguity_ratio must be ≥ 1");
        }
        if !(self.roi_margin.is_finite() && self.roi_margin >= 0.0) || self.roi_min_size_px < 8 {
            return bad("roi_margin must be ≥ 0 and roi_min_size_px ≥ 8");
        }
        let [lo, hi, step] = self.adaptive_thresh_win;
        if lo < 3 || hi < lo || step < 1 {
            return bad("adaptive_thresh_win must be [min ≥ 3, max ≥ min, step ≥ 1]");
        }
        if !(self.min_marker_perimeter_rate > 0.0 && self.min_marker_perimeter_rate < 4.0) {
            return bad("min_marker_perimeter_rate must be in (0, 4)");
        }
        if !(self.min_side_px >= 0.0 && self.min_border_margin_frac >= 0.0) {
            return bad("min_side_px and min_border_margin_frac must be ≥ 0");
        }
        if self.refinement_window_px < 1 {
            return bad("refinement_window_px must be ≥ 1");
        }
        if !(self.refinement_window_cells.is_finite() && self.refinement_window_cells >= 0.0)
            || self.refinement_window_max_px < 2
        {
            return bad("refinement_window_cells must be ≥ 0 and refinement_window_max_px ≥ 2");
        }
        if !(self.position_std_base_m > 0.0 && self.position_std_range_k >= 0.0) {
            return bad("position_std_base_m must be > 0 and position_std_range_k ≥ 0");
        }
        if !(self.fusion_gate_frac.is_finite() && self.fusion_gate_frac >= 0.0)
            || self.fusion_lm_iterations < 1
        {
            return bad("fusion_gate_frac must be ≥ 0 and fusion_lm_iterations ≥ 1");
        }
        Ok(())
    }
}

/// One marker found in a frame, with its pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarkerPose {
    /// ArUco id.
    pub id: i32,
    /// Side length used for the pose \[m\].
    pub size_m: f64,
    /// Corners in ArUco order (top-left, top-right, bottom-right, bottom-left of the printed
    /// marker) [px, distorted image coordinates].
    pub corners_px: [Vector2<f64>; 4],
    /// Rotation marker → camera (`p_cam = R p_marker + t`).
    pub r_cam_marker: Matrix3<f64>,
    /// Marker centre in the camera frame \[m\] (OpenCV axes: x right, y down, z optical axis).
    pub position_cam_m: Vector3<f64>,
    /// Marker centre relative to the vehicle (body origin) in the body frame FRD \[m\].
    pub position_body_m: Vector3<f64>,
    /// RMS corner reprojection error of the chosen solution \[px\].
    pub reprojection_error_px: f64,
    /// RMS reprojection error of the other IPPE solution \[px\].
    pub alternative_error_px: f64,
    /// Angle between the chosen solution's marker normal and vertical \[rad\] (NaN without an
    /// attitude).
    pub normal_error_rad: f64,
    /// The two IPPE solutions could not be told apart (only set without an attitude).
    pub ambiguous: bool,
    /// Marker perimeter in the image \[px\].
    pub perimeter_px: f64,
}

impl MarkerPose {
    /// Distance from the camera to the marker centre \[m\].
    pub fn range_m(&self) -> f64 {
        self.position_cam_m.norm()
    }

    /// Marker centre relative to the vehicle in NED \[m\], for body-to-NED rotation `r_nb`
    /// (eq. 6) — the `/vision/marker` `x y z`.
    pub fn position_ned_m(&self, r_nb: &Matrix3<f64>) -> Vector3<f64> {
        r_nb * self.position_body_m
    }
}

/// How a frame was searched.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SearchMode {
    /// Only the region of interest was searched and it held the marker(s).
    Roi(Rect),
    /// The whole frame was searched (no track, or tracking off).
    FullFrame,
    /// The ROI held no pad marker, so the whole frame was searched too.
    RoiThenFullFrame(Rect),
    /// No image: the poses come from recorded corners ([`MarkerDetector::poses_from_corners`]).
    Recorded,
}

/// One pad marker as ArUco found it in a frame, before any pose: the detector's raw
/// measurement (what the daemon logs on `/vision/detection`, and replays).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RawMarker {
    /// ArUco id (one of the detector's targets).
    pub id: i32,
    /// Corners in ArUco order (top-left, top-right, bottom-right, bottom-left of the printed
    /// marker) [px, distorted full-image coordinates: an ROI search's offset is added]. OpenCV
    /// returns them as `f32`, and the border-edge refinement rounds to `f32` too, so each value
    /// is an `f32` widened to `f64` (plus an integer ROI offset for unrefined corners).
    pub corners_px: [Vector2<f64>; 4],
}

/// The pad's pose from all its accepted markers at once (board fusion): one Perspective-n-Point
/// problem over the corners of every marker consistent with the best one, each corner's object
/// point taken from the pad layout ([`PadConfig`]), solved by Levenberg–Marquardt
/// ([`crate::pnp::refine_lm`], OpenCV's `solvePnPRefineLM`) from the best marker's IPPE pose.
/// More corners spread over a larger area constrain depth and tilt better than one marker, and
/// the pad stays found while any one of its markers is.
///
/// The pad object frame has the marker frame's axes (x = pad east, y = pad north, z = up, see
/// [`crate::pad`]) and its origin at the pad origin (the touchdown point).
#[derive(Debug, Clone, PartialEq)]
pub struct PadPose {
    /// Ids of the markers whose corners were used, ascending.
    pub ids: Vec<i32>,
    /// Id of the marker whose pose seeded the solve (the best marker).
    pub seed_id: i32,
    /// Rotation pad object frame → camera (`p_cam = R p_pad + t`).
    pub r_cam_pad: Matrix3<f64>,
    /// Pad origin in the camera frame \[m\] (OpenCV axes: x right, y down, z optical axis).
    pub position_cam_m: Vector3<f64>,
    /// Pad origin relative to the vehicle (body origin) in the body frame FRD \[m\].
    pub position_body_m: Vector3<f64>,
    /// The anchor: the area-weighted mean of the used markers' centres, in the pad object
    /// frame \[m\]. The solution's translation is best determined there; the pad origin is
    /// `anchor_cam_m − r_cam_pad · anchor_pad_m`, which adds the rotation error times the lever
    /// arm. The estimator takes the anchor with the IMU attitude instead
    /// ([`MarkerDetector::pad_observation`]).
    pub anchor_pad_m: Vector3<f64>,
    /// The anchor relative to the pad origin in NED \[m\] (through the pad's configured yaw).
    pub anchor_ned_offset_m: Vector3<f64>,
    /// The anchor in the camera frame \[m\].
    pub anchor_cam_m: Vector3<f64>,
    /// The anchor relative to the vehicle in the body frame FRD \[m\].
    pub anchor_body_m: Vector3<f64>,
    /// RMS reprojection error over all corners used \[px\].
    pub reprojection_error_px: f64,
    /// Angle between the pad normal and vertical \[rad\] (NaN without an attitude).
    pub normal_error_rad: f64,
    /// Side of the largest marker used \[m\] (for the noise model).
    pub largest_size_m: f64,
}

impl PadPose {
    /// Distance from the camera to the pad origin \[m\].
    pub fn range_m(&self) -> f64 {
        self.position_cam_m.norm()
    }

    /// Pad origin relative to the vehicle in NED \[m\] from the anchor and the attitude
    /// `r_nb` (body → NED, eq. 6): `R_nb · anchor_body − anchor_ned_offset` — the estimator's
    /// measurement (paper §5: the target's position from the camera with the IMU's orientation).
    pub fn position_ned_m(&self, r_nb: &Matrix3<f64>) -> Vector3<f64> {
        r_nb * self.anchor_body_m - self.anchor_ned_offset_m
    }
}

/// The result of one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameDetections {
    /// Accepted pad markers.
    pub markers: Vec<MarkerPose>,
    /// Index into `markers` of the one to use (largest in the image, unambiguous).
    pub best: Option<usize>,
    /// The fused pad pose from all consistent accepted markers ([`PadPose`]); `None` without
    /// a best marker, for [`MarkerDetector::any_id`] detectors, or when the joint solution fails
    /// the reprojection or normal checks.
    pub pad: Option<PadPose>,
    /// Detections rejected by the reprojection, normal or ambiguity checks in this frame.
    pub rejected: u32,
    /// How the frame was searched.
    pub search: SearchMode,
    /// The raw ArUco output of the search that produced `markers` (for a ROI miss, the
    /// full-frame search): every target id with four corners, duplicates included, in OpenCV's
    /// order. [`MarkerDetector::poses_from_corners`] on these (and the same attitude) gives
    /// the same `markers`, `best` and track.
    pub raw: Vec<RawMarker>,
}

impl FrameDetections {
    /// A frame with nothing in it (the start of [`MarkerDetector::poses_from_corners_into`]'s
    /// buffers); allocates nothing.
    pub fn empty() -> Self {
        Self::with_capacity(0)
    }

    /// An empty frame with room for `markers` markers (and raw detections).
    pub fn with_capacity(markers: usize) -> Self {
        Self {
            markers: Vec::with_capacity(markers),
            best: None,
            pad: None,
            rejected: 0,
            search: SearchMode::Recorded,
            raw: Vec::with_capacity(markers),
        }
    }

    /// The marker to use, if any.
    pub fn best_marker(&self) -> Option<&MarkerPose> {
        self.best.and_then(|i| self.markers.get(i))
    }
}

/// Running counters of a detector.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DetectorStats {
    /// Frames processed.
    pub frames: u64,
    /// Frames whose ROI search found the marker.
    pub roi_hits: u64,
    /// Frames whose ROI search failed and fell back to the full frame.
    pub roi_misses: u64,
    /// Frames searched on the full frame only.
    pub full_frame: u64,
    /// Frames with a usable (best) marker.
    pub with_marker: u64,
    /// Rejected detections (bad reprojection, implausible normal, ambiguous).
    pub rejected: u64,
}

/// A sized marker id set: either the pad's markers or "every id with one size".
#[derive(Debug, Clone)]
enum Targets {
    Pad(PadConfig),
    AnyId { size_m: f64 },
}

/// ArUco detector, pose estimator and ROI tracker for one camera and pad.
pub struct MarkerDetector {
    intr: Intrinsics,
    extr: Extrinsics,
    targets: Targets,
    cfg: DetectorConfig,
    dict: Ptr<Dictionary>,
    params: Ptr<DetectorParameters>,
    corners: Vector<Vector<Point2f>>,
    ids: Vector<i32>,
    rejected: Vector<Vector<Point2f>>,
    /// Buffers of the border-edge corner refinement.
    edges: EdgeRefiner,
    /// Board fusion: the markers that join (index into the frame's markers, centre in the pad
    /// frame \[m\]), their corners' object points (pad frame, relative to the anchor) \[m\]
    /// and image points \[px\]; reused so a frame allocates nothing once they have grown.
    fuse_used: Vec<(usize, Vector3<f64>)>,
    fuse_obj: Vec<Vector3<f64>>,
    fuse_img: Vec<Vector2<f64>>,
    /// The last fused pose's id list, kept for the next one.
    spare_ids: Vec<i32>,
    /// Bounding box of the markers accepted in the last frame \[px\], if tracking.
    track: Option<Rect>,
    /// Cell size of the tracked marker in the image \[px\].
    track_cell_px: Option<f64>,
    stats: DetectorStats,
}

impl MarkerDetector {
    /// A detector for `camera` and the markers of `pad`.
    pub fn new(camera: &CameraConfig, pad: &PadConfig, cfg: DetectorConfig) -> Result<Self> {
        pad.validate()?;
        let dict = pad.dictionary()?;
        Self::build(camera, Targets::Pad(pad.clone()), dict, cfg)
    }

    /// A detector that reports every id of `dictionary`, all of side `size_m` \[m\] (the
    /// `quadrs.detect_markers` behaviour). No pad offsets: poses are of each marker centre.
    pub fn any_id(
        camera: &CameraConfig,
        dictionary: &str,
        size_m: f64,
        cfg: DetectorConfig,
    ) -> Result<Self> {
        if !(size_m.is_finite() && size_m > 0.0) {
            return Err(VisionError::InvalidConfig(format!(
                "marker size must be positive, got {size_m}"
            )));
        }
        let dict = aruco::get_predefined_dictionary(crate::pad::parse_dictionary(dictionary)?)?;
        Self::build(camera, Targets::AnyId { size_m }, dict, cfg)
    }

    fn build(
        camera: &CameraConfig,
        targets: Targets,
        dict: Ptr<Dictionary>,
        cfg: DetectorConfig,
    ) -> Result<Self> {
        camera.validate()?;
        cfg.validate()?;
        let mut params = DetectorParameters::create()?;
        params.set_corner_refinement_method(match cfg.refinement {
            // Edges and per-marker windows: refined in `find_corners`, after ArUco.
            CornerRefinement::None | CornerRefinement::Edges => aruco::CORNER_REFINE_NONE,
            CornerRefinement::Subpixel if cfg.refinement_window_cells > 0.0 => {
                aruco::CORNER_REFINE_NONE
            }
            CornerRefinement::Subpixel => aruco::CORNER_REFINE_SUBPIX,
            CornerRefinement::Contour => aruco::CORNER_REFINE_CONTOUR,
        });
        params.set_corner_refinement_win_size(cfg.refinement_window_px);
        params.set_corner_refinement_max_iterations(30);
        params.set_corner_refinement_min_accuracy(0.01);
        let [lo, hi, step] = cfg.adaptive_thresh_win;
        params.set_adaptive_thresh_win_size_min(lo);
        params.set_adaptive_thresh_win_size_max(hi);
        params.set_adaptive_thresh_win_size_step(step);
        params.set_min_marker_perimeter_rate(cfg.min_marker_perimeter_rate);
        params.set_use_aruco3_detection(cfg.use_aruco3);
        let intr = camera.intrinsics;
        Ok(Self {
            intr,
            extr: camera.extrinsics(),
            targets,
            cfg,
            dict,
            params,
            corners: Vector::new(),
            ids: Vector::new(),
            rejected: Vector::new(),
            edges: EdgeRefiner::new(),
            fuse_used: Vec::with_capacity(8),
            fuse_obj: Vec::with_capacity(32),
            fuse_img: Vec::with_capacity(32),
            spare_ids: Vec::with_capacity(8),
            track: None,
            track_cell_px: None,
            stats: DetectorStats::default(),
        })
    }

    /// Counters so far.
    pub fn stats(&self) -> DetectorStats {
        self.stats
    }

    /// The configuration.
    pub fn config(&self) -> &DetectorConfig {
        &self.cfg
    }

    /// The current track (ROI seed), if any.
    pub fn track(&self) -> Option<Rect> {
        self.track
    }

    /// Forgets the track: the next frame is searched in full.
    pub fn reset_tracking(&mut self) {
        self.track = None;
        self.track_cell_px = None;
    }

    fn check_image(&self, image: &Mat) -> Result<()> {
        if image.empty() || image.rows() == 0 || image.cols() == 0 {
            return Err(VisionError::EmptyImage);
        }
        if image.typ() != cvcore::CV_8UC1 {
            return Err(VisionError::NotGray {
                typ: image.typ(),
                channels: image.channels(),
            });
        }
        if image.cols() != self.intr.width || image.rows() != self.intr.height {
            return Err(VisionError::ImageSize {
                width: self.intr.width,
                height: self.intr.height,
                got_width: image.cols(),
                got_height: image.rows(),
            });
        }
        Ok(())
    }

    /// Detects the pad in `image` (8-bit gray, the calibrated size).
    ///
    /// `r_nb` is the attitude (body → NED, eq. 6) at the frame's capture time, used to pick
    /// between the two IPPE solutions and to reject implausible ones; without it the
    /// lower-error solution is used and close calls are flagged ambiguous. `predicted` is the
    /// estimator's state at capture time, used to place the ROI where the tracked markers are
    /// expected; without it the ROI is the last detection's box. Both may be `None`.
    pub fn detect(
        &mut self,
        image: &Mat,
        r_nb: Option<&Matrix3<f64>>,
        predicted: Option<&State>,
    ) -> Result<FrameDetections> {
        self.check_image(image)?;
        self.stats.frames += 1;
        let roi = if self.cfg.roi_tracking {
            self.roi_for(predicted)
        } else {
            None
        };
        let mut out = FrameDetections {
            markers: Vec::new(),
            best: None,
            pad: None,
            rejected: 0,
            search: SearchMode::FullFrame,
            raw: Vec::new(),
        };
        if let Some(rect) = roi {
            let sub = Mat::roi(image, rect)?;
            // One adaptive-threshold window sized to the tracked marker's cells (the window
            // count dominates the detector's cost), restored for a full-frame fallback.
            let single = self.cfg.roi_single_threshold_window && self.track_cell_px.is_some();
            if let Some(cell) = self.track_cell_px.filter(|_| single) {
                let w = (2.0 * (0.5 * cell).round() + 1.0).clamp(5.0, 31.0) as i32;
                self.params.set_adaptive_thresh_win_size_min(w);
                self.params.set_adaptive_thresh_win_size_max(w);
                self.params.set_adaptive_thresh_win_size_step(1);
            }
            let searched = self.find_corners(
                &sub,
                image,
                Vector2::new(f64::from(rect.x), f64::from(rect.y)),
                &mut out.raw,
            );
            if single {
                let [lo, hi, step] = self.cfg.adaptive_thresh_win;
                self.params.set_adaptive_thresh_win_size_min(lo);
                self.params.set_adaptive_thresh_win_size_max(hi);
                self.params.set_adaptive_thresh_win_size_step(step);
            }
            searched?;
            self.add_poses(r_nb, &mut out);
            if out.best.is_some() {
                out.search = SearchMode::Roi(rect);
                self.stats.roi_hits += 1;
            } else {
                out.markers.clear();
                out.raw.clear();
                self.find_corners(image, image, Vector2::zeros(), &mut out.raw)?;
                self.add_poses(r_nb, &mut out);
                out.search = SearchMode::RoiThenFullFrame(rect);
                self.stats.roi_misses += 1;
            }
        } else {
            self.find_corners(image, image, Vector2::zeros(), &mut out.raw)?;
            self.add_poses(r_nb, &mut out);
            self.stats.full_frame += 1;
        }
        self.finish_frame(&out);
        Ok(out)
    }

    /// The pose stage alone, on corners `raw` found earlier (e.g. [`FrameDetections::raw`] of
    /// a recorded run): IPPE poses with the checks of the module docs for attitude `r_nb`
    /// (body → NED, as in [`Self::detect`]), the best marker, and the track update. Ids that
    /// are not targets of this detector are skipped. Nothing here depends on the image search,
    /// so the result equals that of the [`Self::detect`] call that produced `raw`.
    pub fn poses_from_corners(
        &mut self,
        raw: &[RawMarker],
        r_nb: Option<&Matrix3<f64>>,
    ) -> Result<FrameDetections> {
        let mut out = FrameDetections::empty();
        self.poses_from_corners_into(raw, r_nb, &mut out)?;
        Ok(out)
    }

    /// [`Self::poses_from_corners`] into `out`, reusing its buffers (its previous content is
    /// replaced): once they have grown to a frame's size, a frame allocates nothing.
    pub fn poses_from_corners_into(
        &mut self,
        raw: &[RawMarker],
        r_nb: Option<&Matrix3<f64>>,
        out: &mut FrameDetections,
    ) -> Result<()> {
        self.stats.frames += 1;
        out.markers.clear();
        out.best = None;
        if let Some(p) = out.pad.take() {
            self.spare_ids = p.ids;
        }
        out.rejected = 0;
        out.search = SearchMode::Recorded;
        out.raw.clear();
        out.raw.extend_from_slice(raw);
        self.add_poses(r_nb, out);
        self.finish_frame(out);
        Ok(())
    }

    /// Counters and the track after a frame's final search.
    fn finish_frame(&mut self, out: &FrameDetections) {
        self.stats.rejected += u64::from(out.rejected);
        if out.best.is_some() {
            self.stats.with_marker += 1;
            // Track the markers in use (the fused pad's, else the best one): the smallest ROI
            // that keeps the fix and the board fusion.
            self.track = match &out.pad {
                Some(p) => bounding_box(out.markers.iter().filter(|m| p.ids.contains(&m.id))),
                None => bounding_box(out.best_marker().into_iter()),
            };
            let cells = f64::from(self.dict.marker_size() + 2);
            self.track_cell_px = out.best_marker().map(|m| 0.25 * m.perimeter_px / cells);
        } else {
            self.track = None;
        }
    }

    /// The ROI. With a prediction: the predicted image box of every pad marker expected fully
    /// in view with its shortest side ≥ `min_side_px` (united with the last detection's box
    /// when the two agree), so the board fusion sees all of them. Without one: the last
    /// detection's box. Then grown by the margin and clamped to the image.
    fn roi_for(&self, predicted: Option<&State>) -> Option<Rect> {
        let last = self.track?;
        let mut bbox = last;
        if let (Some(x), Targets::Pad(pad)) = (predicted, &self.targets) {
            let (r_nc, c) = self.extr.camera_pose_ned(x);
            let r_cn = r_nc.transpose();
            let r_nm = pad.r_ned_marker();
            let (w, h) = (
                f64::from(self.intr.width) - 1.0,
                f64::from(self.intr.height) - 1.0,
            );
            // Every pad marker expected fully in view and large enough: the board fusion
            // wants them all in the ROI.
            let mut predicted_box: Option<Rect> = None;
            for m in &pad.markers {
                let hs = 0.5 * m.size_m;
                let centre = pad.marker_center_ned(m);
                let mut pts = [Vector2::zeros(); 4];
                let mut ok = true;
                for (k, (a, b)) in [(-hs, hs), (hs, hs), (hs, -hs), (-hs, -hs)]
                    .into_iter()
                    .enumerate()
                {
                    match self
                        .intr
                        .project(&(r_cn * (centre + r_nm * Vector3::new(a, b, 0.0) - c)))
                    {
                        Some(uv) => pts[k] = uv,
                        None => ok = false,
                    }
                }
                if !ok {
                    continue;
                }
                let min_side = (0..4)
                    .map(|k| (pts[(k + 1) % 4] - pts[k]).norm())
                    .fold(f64::INFINITY, f64::min);
                let margin = (self.cfg.min_border_margin_frac * min_side).max(2.0);
                let inside = pts.iter().all(|p| {
                    p.x >= margin && p.y >= margin && p.x <= w - margin && p.y <= h - margin
                });
                if inside
                    && min_side >= self.cfg.min_side_px
                    && let Some(r) = rect_of(pts.iter())
                {
                    predicted_box = Some(predicted_box.map_or(r, |b| union(&b, &r)));
                }
            }
            if let Some(p) = predicted_box {
                bbox = if overlaps(&p, &expand(&last, 1.0)) {
                    union(&last, &p)
                } else {
                    p
                };
            }
        }
        let margin = self.cfg.roi_margin * f64::from(bbox.width.max(bbox.height));
        let grow = (margin.ceil() as i32).clamp(4, self.cfg.roi_max_margin_px.max(4));
        let mut r = Rect::new(
            bbox.x - grow,
            bbox.y - grow,
            bbox.width + 2 * grow,
            bbox.height + 2 * grow,
        );
        let min = self.cfg.roi_min_size_px;
        if r.width < min {
            r.x -= (min - r.width) / 2;
            r.width = min;
        }
        if r.height < min {
            r.y -= (min - r.height) / 2;
            r.height = min;
        }
        let x0 = r.x.clamp(0, self.intr.width - 1);
        let y0 = r.y.clamp(0, self.intr.height - 1);
        let x1 = (r.x + r.width).clamp(x0 + 1, self.intr.width);
        let y1 = (r.y + r.height).clamp(y0 + 1, self.intr.height);
        let r = Rect::new(x0, y0, x1 - x0, y1 - y0);
        if r.width < 16
            || r.height < 16
            || (r.width == self.intr.width && r.height == self.intr.height)
        {
            None
        } else {
            Some(r)
        }
    }

    /// Runs ArUco on `img` (a full frame or ROI whose top-left is at `offset` px) and appends
    /// the corners of every target id to `raw` (refined on the full frame `full` with a
    /// per-marker window when [`DetectorConfig::refinement_window_cells`] is set, so an ROI
    /// search and a full-frame search give the same corners).
    fn find_corners(
        &mut self,
        img: &impl ToInputArray,
        full: &Mat,
        offset: Vector2<f64>,
        raw: &mut Vec<RawMarker>,
    ) -> Result<()> {
        aruco::detect_markers(
            img,
            &self.dict,
            &mut self.corners,
            &mut self.ids,
            &self.params,
            &mut self.rejected,
        )?;
        for i in 0..self.ids.len() {
            let id = self.ids.get(i)?;
            if self.target_size_m(id).is_none() {
                continue;
            }
            let mut c = self.corners.get(i)?;
            if c.len() != 4 {
                continue;
            }
            let cell_px = || -> Result<f64> {
                let mut perimeter = 0.0f32;
                for k in 0..4 {
                    let (a, b) = (c.get(k)?, c.get((k + 1) % 4)?);
                    perimeter += (a.x - b.x).hypot(a.y - b.y);
                }
                Ok(f64::from(perimeter) / 4.0 / f64::from(self.dict.marker_size() + 2))
            };
            let mut corners_px = [Vector2::zeros(); 4];
            for (k, dst) in corners_px.iter_mut().enumerate() {
                let p = c.get(k)?;
                *dst = Vector2::new(f64::from(p.x), f64::from(p.y)) + offset;
            }
            let edges = self.cfg.refinement == CornerRefinement::Edges;
            if edges {
                let cell = cell_px()?;
                if let Some(r) = self.edges.refine(full, &self.intr, &corners_px, cell) {
                    // As f32, the precision of OpenCV's corners (and of a replayed log).
                    corners_px =
                        r.map(|p| Vector2::new(f64::from(p.x as f32), f64::from(p.y as f32)));
                    raw.push(RawMarker { id, corners_px });
                    continue;
                }
            }
            if (edges || self.cfg.refinement == CornerRefinement::Subpixel)
                && self.cfg.refinement_window_cells > 0.0
            {
                // Per-marker `cornerSubPix` window, on the full frame.
                let cell = cell_px()?;
                let half = ((self.cfg.refinement_window_cells * cell).round() as i32)
                    .clamp(2, self.cfg.refinement_window_max_px);
                let off = Point2f::new(offset.x as f32, offset.y as f32);
                for k in 0..4 {
                    c.set(k, c.get(k)? + off)?;
                }
                imgproc::corner_sub_pix(
                    full,
                    &mut c,
                    cvcore::Size::new(half, half),
                    cvcore::Size::new(-1, -1),
                    cvcore::TermCriteria::new(
                        cvcore::TermCriteria_COUNT + cvcore::TermCriteria_EPS,
                        30,
                        0.01,
                    )?,
                )?;
                for (k, dst) in corners_px.iter_mut().enumerate() {
                    let p = c.get(k)?;
                    *dst = Vector2::new(f64::from(p.x), f64::from(p.y));
                }
            }
            raw.push(RawMarker { id, corners_px });
        }
        Ok(())
    }

    /// Side length of target `id` \[m\], `None` when it is not a target.
    fn target_size_m(&self, id: i32) -> Option<f64> {
        match &self.targets {
            Targets::Pad(p) => p.marker(id).map(|m| m.size_m),
            Targets::AnyId { size_m } => Some(*size_m),
        }
    }

    /// Poses of `out.raw`, appended to `out.markers` (rejections counted), and the best one.
    fn add_poses(&mut self, r_nb: Option<&Matrix3<f64>>, out: &mut FrameDetections) {
        for i in 0..out.raw.len() {
            let RawMarker { id, corners_px } = out.raw[i];
            let Some(size_m) = self.target_size_m(id) else {
                continue;
            };
            if out.markers.iter().any(|m| m.id == id) {
                // Duplicate id in one frame (a reflection or a second print): keep the first.
                continue;
            }
            match self.pose(id, size_m, corners_px, r_nb) {
                Some(p) => out.markers.push(p),
                None => out.rejected += 1,
            }
        }
        out.best = out
            .markers
            .iter()
            .enumerate()
            .filter(|(_, m)| !m.ambiguous)
            .max_by(|a, b| a.1.perimeter_px.total_cmp(&b.1.perimeter_px))
            .map(|(i, _)| i);
        out.pad = match out.best {
            Some(best) => self.fuse_pad(&out.markers, best, r_nb),
            None => None,
        };
    }

    /// Board fusion ([`PadPose`]): the markers whose own pose puts the pad origin within
    /// [`DetectorConfig::fusion_gate_frac`] of the range (+ 2 cm) of the seed's (the best
    /// marker) contribute their four corners, with object points from the pad layout; the
    /// pad pose minimises the sum of squared reprojection errors over all of them
    /// (Levenberg–Marquardt, [`pnp::refine_lm`], from the seed's IPPE pose). The result passes
    /// the same reprojection, depth and normal checks as a single marker. Deterministic in its
    /// inputs, so recorded corners reproduce it exactly.
    fn fuse_pad(
        &mut self,
        markers: &[MarkerPose],
        best: usize,
        r_nb: Option<&Matrix3<f64>>,
    ) -> Option<PadPose> {
        let Targets::Pad(pad) = &self.targets else {
            return None;
        };
        let seed = markers.get(best)?;
        // Marker centre in the pad object frame (x = pad east, y = pad north, z = up).
        let centre = |id: i32| {
            pad.marker(id)
                .map(|m| Vector3::new(m.center_east_m, m.center_north_m, 0.0))
        };
        let c_seed = centre(seed.id)?;
        let origin_seed = seed.position_cam_m - seed.r_cam_marker * c_seed;
        let gate = self.cfg.fusion_gate_frac * origin_seed.norm() + 0.02;
        // The markers that join, and the anchor: their centres' mean weighted by area (where
        // the solution's translation is best determined; the pad origin lies a lever arm away).
        self.fuse_used.clear();
        for (i, m) in markers.iter().enumerate() {
            let Some(c) = centre(m.id) else {
                continue;
            };
            let origin = m.position_cam_m - m.r_cam_marker * c;
            if m.id == seed.id || (origin - origin_seed).norm() <= gate {
                self.fuse_used.push((i, c));
            }
        }
        let area: f64 = self
            .fuse_used
            .iter()
            .map(|&(i, _)| markers[i].size_m * markers[i].size_m)
            .sum();
        let anchor = self
            .fuse_used
            .iter()
            .map(|&(i, c)| c * (markers[i].size_m * markers[i].size_m))
            .sum::<Vector3<f64>>()
            / area;
        self.fuse_obj.clear();
        self.fuse_img.clear();
        let mut largest_size_m: f64 = 0.0;
        for &(i, c) in &self.fuse_used {
            let m = &markers[i];
            let h = 0.5 * m.size_m;
            let c = c - anchor;
            for ((a, b), px) in [(-h, h), (h, h), (h, -h), (-h, -h)]
                .into_iter()
                .zip(m.corners_px.iter())
            {
                self.fuse_obj.push(Vector3::new(c.x + a, c.y + b, c.z));
                self.fuse_img.push(*px);
            }
            largest_size_m = largest_size_m.max(m.size_m);
        }
        let anchor_seed = origin_seed + seed.r_cam_marker * anchor;
        let rv0 = Rotation3::from_matrix_unchecked(seed.r_cam_marker).scaled_axis();
        let pnp::Refined {
            rvec: rv,
            t: anchor_cam,
            ..
        } = pnp::refine_lm(
            &self.intr,
            &self.fuse_obj,
            &self.fuse_img,
            rv0,
            anchor_seed,
            usize::try_from(self.cfg.fusion_lm_iterations).unwrap_or(1),
            pnp::REFINE_STEP_TOLERANCE,
        );
        let r_cp = pnp::rotation_from_rvec(&rv);
        let t = anchor_cam - r_cp * anchor;
        if !(t.iter().all(|v| v.is_finite()) && anchor_cam.z > 0.0) {
            return None;
        }
        let sq: f64 = self
            .fuse_obj
            .iter()
            .zip(&self.fuse_img)
            .map(|(p, u)| {
                (pnp::project_point(&self.intr, &(r_cp * p + anchor_cam)) - u).norm_squared()
            })
            .sum();
        let err = (sq / self.fuse_img.len().max(1) as f64).sqrt();
        if !(err <= self.cfg.max_reprojection_error_px) {
            return None;
        }
        let normal_error_rad = match r_nb {
            Some(r_nb) => {
                let n = r_nb * self.extr.r_body_camera * r_cp.column(2);
                (-n.z).clamp(-1.0, 1.0).acos()
            }
            None => f64::NAN,
        };
        if normal_error_rad > self.cfg.max_normal_error_deg.to_radians() {
            return None;
        }
        let mut ids = std::mem::take(&mut self.spare_ids);
        ids.clear();
        ids.extend(self.fuse_used.iter().map(|&(i, _)| markers[i].id));
        ids.sort_unstable();
        Some(PadPose {
            ids,
            seed_id: seed.id,
            r_cam_pad: r_cp,
            position_cam_m: t,
            position_body_m: self.extr.camera_point_to_body(&t),
            anchor_pad_m: anchor,
            anchor_ned_offset_m: pad.r_ned_marker() * anchor,
            anchor_cam_m: anchor_cam,
            anchor_body_m: self.extr.camera_point_to_body(&anchor_cam),
            reprojection_error_px: err,
            normal_error_rad,
            largest_size_m,
        })
    }

    /// IPPE-square pose of one marker, with the checks of the module docs.
    fn pose(
        &mut self,
        id: i32,
        size_m: f64,
        corners: [Vector2<f64>; 4],
        r_nb: Option<&Matrix3<f64>>,
    ) -> Option<MarkerPose> {
        let sides = (0..4).map(|k| (corners[(k + 1) % 4] - corners[k]).norm());
        let min_side = sides.clone().fold(f64::INFINITY, f64::min);
        let perimeter_px: f64 = sides.sum();
        let margin = (self.cfg.min_border_margin_frac * min_side).max(2.0);
        let (w, hgt) = (
            f64::from(self.intr.width) - 1.0,
            f64::from(self.intr.height) - 1.0,
        );
        let near_border = corners
            .iter()
            .any(|c| c.x < margin || c.y < margin || c.x > w - margin || c.y > hgt - margin);
        if min_side < self.cfg.min_side_px || near_border {
            return None;
        }
        // The object and image points as the f32 values OpenCV's IPPE was given (the pose
        // agrees with `solvePnPGeneric(SOLVEPNP_IPPE_SQUARE)` on them, `crate::pnp`).
        let h = f64::from((0.5 * size_m) as f32);
        let corners_f32 =
            corners.map(|c| Vector2::new(f64::from(c.x as f32), f64::from(c.y as f32)));
        let solutions = pnp::ippe_square(&self.intr, h, &corners_f32)?;
        let sols: [(Matrix3<f64>, Vector3<f64>, f64); 2] =
            solutions.map(|s| (s.r_cam_marker, s.t_cam_m, s.reprojection_error_px));
        let (chosen, other, normal_err, ambiguous) = if let Some(r_nb) = r_nb {
            // Marker normal (object z) in NED should point up: n_ned = R_nb R_bc R_cm e_z.
            let normal_error = |r_cm: &Matrix3<f64>| {
                let n = r_nb * self.extr.r_body_camera * r_cm.column(2);
                (-n.z).clamp(-1.0, 1.0).acos()
            };
            let e0 = normal_error(&sols[0].0);
            let e1 = if sols[1].2.is_finite() {
                normal_error(&sols[1].0)
            } else {
                f64::INFINITY
            };
            if e1 < e0 {
                (1, 0, e1, false)
            } else {
                (0, 1, e0, false)
            }
        } else {
            let amb =
                sols[1].2.is_finite() && sols[1].2 < self.cfg.ambiguity_ratio * sols[0].2.max(0.05);
            (0, 1, f64::NAN, amb)
        };
        let (r_cm, t, err) = sols[chosen];
        if !(err <= self.cfg.max_reprojection_error_px)
            || !t.iter().all(|v| v.is_finite())
            || t.z <= 0.0
        {
            return None;
        }
        if normal_err.is_finite() && normal_err > self.cfg.max_normal_error_deg.to_radians() {
            return None;
        }
        Some(MarkerPose {
            id,
            size_m,
            corners_px: corners,
            r_cam_marker: r_cm,
            position_cam_m: t,
            position_body_m: self.extr.camera_point_to_body(&t),
            reprojection_error_px: err,
            alternative_error_px: sols[other].2,
            normal_error_rad: normal_err,
            ambiguous,
            perimeter_px,
        })
    }

    /// The estimator measurement for `pose`, captured at `t_capture` \[s\]: the marker centre in
    /// body axes plus its offset from the pad origin, and a 1σ noise from the range model.
    /// `None` for detectors built with [`MarkerDetector::any_id`] or ids not on the pad.
    pub fn observation(&self, pose: &MarkerPose, t_capture: f64) -> Option<MarkerObservation> {
        let Targets::Pad(pad) = &self.targets else {
            return None;
        };
        let m = pad.marker(pose.id)?;
        let range = pose.range_m();
        Some(MarkerObservation {
            t: t_capture,
            id: pose.id,
            marker_body_m: pose.position_body_m,
            marker_offset_ned_m: pad.marker_center_ned(m),
            std_m: self.cfg.position_std_base_m
                + self.cfg.position_std_range_k * range * range / m.size_m,
            reprojection_error_px: pose.reprojection_error_px,
        })
    }
}

impl MarkerDetector {
    /// The estimator measurement for the fused pad pose, captured at `t_capture` \[s\]: the
    /// anchor ([`PadPose::anchor_pad_m`]) in body axes and its offset from the pad origin (for
    /// a single marker, that marker's centre, as [`Self::observation`]), with the range noise
    /// model of [`DetectorConfig::position_std_base_m`] for the largest marker used. `id` is
    /// the seed marker's. `None` for [`MarkerDetector::any_id`] detectors.
    pub fn pad_observation(&self, pose: &PadPose, t_capture: f64) -> Option<MarkerObservation> {
        let Targets::Pad(_) = &self.targets else {
            return None;
        };
        let range = pose.anchor_cam_m.norm();
        Some(MarkerObservation {
            t: t_capture,
            id: pose.seed_id,
            marker_body_m: pose.anchor_body_m,
            marker_offset_ned_m: pose.anchor_ned_offset_m,
            std_m: self.cfg.position_std_base_m
                + self.cfg.position_std_range_k * range * range / pose.largest_size_m,
            reprojection_error_px: pose.reprojection_error_px,
        })
    }
}

fn rect_of<'a>(pts: impl Iterator<Item = &'a Vector2<f64>>) -> Option<Rect> {
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    let mut any = false;
    for p in pts {
        if !(p.x.is_finite() && p.y.is_finite()) {
            continue;
        }
        any = true;
        x0 = x0.min(p.x);
        y0 = y0.min(p.y);
        x1 = x1.max(p.x);
        y1 = y1.max(p.y);
    }
    if !any {
        return None;
    }
    let clamp = |v: f64| v.clamp(-1e6, 1e6);
    let (x0, y0) = (clamp(x0).floor() as i32, clamp(y0).floor() as i32);
    let (x1, y1) = (clamp(x1).ceil() as i32, clamp(y1).ceil() as i32);
    Some(Rect::new(x0, y0, (x1 - x0).max(1), (y1 - y0).max(1)))
}

fn bounding_box<'a>(ms: impl Iterator<Item = &'a MarkerPose>) -> Option<Rect> {
    rect_of(ms.flat_map(|m| m.corners_px.iter()))
}

fn expand(r: &Rect, frac: f64) -> Rect {
    let g = (frac * f64::from(r.width.max(r.height))).ceil() as i32;
    Rect::new(r.x - g, r.y - g, r.width + 2 * g, r.height + 2 * g)
}

fn overlaps(a: &Rect, b: &Rect) -> bool {
    a.x < b.x + b.width && b.x < a.x + a.width && a.y < b.y + b.height && b.y < a.y + a.height
}

fn union(a: &Rect, b: &Rect) -> Rect {
    let x0 = a.x.min(b.x);
    let y0 = a.y.min(b.y);
    let x1 = (a.x + a.width).max(b.x + b.width);
    let y1 = (a.y + a.height).max(b.y + b.height);
    Rect::new(x0, y0, x1 - x0, y1 - y0)
}

/// Detects every marker of `dictionary` in `gray` and returns their poses, all of side
/// `marker_size_m` \[m\], for a camera with `intrinsics` (its size must match the image) — see
/// [`detect_markers`]. Ambiguous poses are included and flagged.
pub fn detect_markers_with_intrinsics(
    gray: &Mat,
    intrinsics: &Intrinsics,
    marker_size_m: f64,
    dictionary: &str,
) -> Result<Vec<MarkerPose>> {
    let camera = CameraConfig {
        intrinsics: *intrinsics,
        ..CameraConfig::default()
    };
    let cfg = DetectorConfig {
        roi_tracking: false,
        ..DetectorConfig::default()
    };
    let mut det = MarkerDetector::any_id(&camera, dictionary, marker_size_m, cfg)?;
    Ok(det.detect(gray, None, None)?.markers)
}

/// The function behind `quadrs.detect_markers(gray, fx, fy, cx, cy, marker_size, dictionary)`
/// (docs/python.md): every marker of `dictionary` (e.g. `"4X4_50"`) in the 8-bit gray image, all of
/// side `marker_size_m` \[m\], seen by an undistorted pinhole camera with focal lengths `fx`, `fy`
/// and principal point `cx`, `cy` \[px\]; the image size is taken from `gray`. Each result's
/// [`MarkerPose::position_cam_m`] is the marker centre in the OpenCV camera frame (x right,
/// y down, z along the optical axis) \[m\] and [`MarkerPose::corners_px`] its corners (4×2 px).
pub fn detect_markers(
    gray: &Mat,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    marker_size_m: f64,
    dictionary: &str,
) -> Result<Vec<MarkerPose>> {
    if gray.empty() {
        return Err(VisionError::EmptyImage);
    }
    let intrinsics = Intrinsics {
        fx,
        fy,
        cx,
        cy,
        distortion: [0.0; 5],
        width: gray.cols(),
        height: gray.rows(),
    };
    detect_markers_with_intrinsics(gray, &intrinsics, marker_size_m, dictionary)
}
