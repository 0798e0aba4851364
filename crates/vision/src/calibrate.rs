//! Camera calibration.
//!
//! * **Intrinsics** from chessboard views (`findChessboardCorners` → `cornerSubPix` →
//!   `calibrateCamera`), as the daemon's `quadd calibrate --images DIR --board COLSxROWS
//!   --square METRES` runs it. The board size counts *inner* corners (OpenCV's pattern size):
//!   a board of 10×7 squares is `9x6`.
//! * **Position bias / mount rotation** from marker observations whose true positions are
//!   known. The paper (§5) found its marker positions inaccurate and "developed some tools to
//!   include a calibration process in order to fix the accuracy of the position"; here the
//!   model is `measured ≈ R · true + b` (camera frame), fitted by least squares (Kabsch/Umeyama
//!   without scale for R, then b), and [`BiasCalibration::correct`] inverts it.

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};
use opencv::core::{self as cvcore, Mat, Point2f, Point3f, Size, TermCriteria, Vector};
use opencv::prelude::*;
use opencv::{calib3d, imgproc};

use crate::camera::Intrinsics;
use crate::error::{Result, VisionError};

/// A chessboard target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Chessboard {
    /// Inner corners per row.
    pub cols: i32,
    /// Inner corners per column.
    pub rows: i32,
    /// Square side \[m\].
    pub square_m: f64,
}

impl Chessboard {
    /// Parses `"COLSxROWS"` (inner corners, e.g. `"9x6"`) with square side `square_m` \[m\].
    pub fn parse(spec: &str, square_m: f64) -> Result<Self> {
        let bad = || {
            VisionError::InvalidConfig(format!(
                "board `{spec}`: expected COLSxROWS of inner corners, e.g. 9x6"
            ))
        };
        let (c, r) = spec.trim().split_once(['x', 'X', '×']).ok_or_else(bad)?;
        let cols: i32 = c.trim().parse().map_err(|_| bad())?;
        let rows: i32 = r.trim().parse().map_err(|_| bad())?;
        let b = Self {
            cols,
            rows,
            square_m,
        };
        b.validate()?;
        Ok(b)
    }

    /// Checks sizes.
    pub fn validate(&self) -> Result<()> {
        if self.cols < 2 || self.rows < 2 || self.cols > 100 || self.rows > 100 {
            return Err(VisionError::InvalidConfig(format!(
                "board must have 2..=100 inner corners per side, got {}x{}",
                self.cols, self.rows
            )));
        }
        if !(self.square_m.is_finite() && self.square_m > 0.0) {
            return Err(VisionError::InvalidConfig(format!(
                "square size must be positive, got {}",
                self.square_m
            )));
        }
        Ok(())
    }

    fn object_points(&self) -> Vector<Point3f> {
        let mut v = Vector::with_capacity((self.cols * self.rows) as usize);
        for i in 0..self.rows {
            for j in 0..self.cols {
                v.push(Point3f::new(
                    (f64::from(j) * self.square_m) as f32,
                    (f64::from(i) * self.square_m) as f32,
                    0.0,
                ));
            }
        }
        v
    }
}

/// Result of an intrinsic calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationResult {
    /// The calibrated intrinsics (k1, k2, p1, p2 estimated; k3 fixed at 0 unless asked).
    pub intrinsics: Intrinsics,
    /// RMS reprojection error over all corners \[px\].
    pub rms_px: f64,
    /// Views in which the board was found and used.
    pub views_used: usize,
    /// Views (index in the input, or file name) in which the board was not found.
    pub views_rejected: Vec<String>,
}

/// Options of [`calibrate_from_mats`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrationOptions {
    /// Estimate k3 as well (usually only for wide-angle lenses).
    pub estimate_k3: bool,
    /// Fewest views with a detected board.
    pub min_views: usize,
}

impl Default for CalibrationOptions {
    fn default() -> Self {
        Self {
            estimate_k3: false,
            min_views: 5,
        }
    }
}

fn criteria(max_count: i32, eps: f64) -> Result<TermCriteria> {
    Ok(TermCriteria::new(
        cvcore::TermCriteria_Type::COUNT as i32 + cvcore::TermCriteria_Type::EPS as i32,
        max_count,
        eps,
    )?)
}

/// Fewest pixels per chessboard square an image must allow [px] (board and image sides
/// matched smallest to smallest).
pub const MIN_SQUARE_PX: i32 = 3;

/// Smallest image side [px] the chessboard search takes: OpenCV's `findChessboardCorners`
/// thresholds with a block of 0.1 × the smaller side, rounded and made odd, and asserts that
/// block is > 1 (a raw `adaptiveThreshold` assertion on, e.g., a 1×1 image).
pub const MIN_IMAGE_SIDE_PX: i32 = 16;

/// Why a `width` × `height` image cannot hold `board`, if it cannot: smaller than
/// [`MIN_IMAGE_SIDE_PX`], or too small for (cols + 1) × (rows + 1) squares of
/// [`MIN_SQUARE_PX`] each.
pub fn too_small_for(width: i32, height: i32, board: &Chessboard) -> Option<String> {
    let (small, large) = (width.min(height), width.max(height));
    let squares = (
        board.cols.min(board.rows) + 1,
        board.cols.max(board.rows) + 1,
    );
    let need = (
        (squares.0 * MIN_SQUARE_PX).max(MIN_IMAGE_SIDE_PX),
        (squares.1 * MIN_SQUARE_PX).max(MIN_IMAGE_SIDE_PX),
    );
    (small < need.0 || large < need.1).then(|| {
        format!(
            "{width}x{height} px is too small for a {}x{} board: the chessboard search needs \
             at least {}x{} px ({MIN_SQUARE_PX} px per square, {MIN_IMAGE_SIDE_PX} px per side)",
            board.cols, board.rows, need.1, need.0
        )
    })
}

/// Finds the chessboard's inner corners in a gray image, refined to sub-pixel accuracy.
pub fn find_corners(gray: &Mat, board: &Chessboard) -> Result<Option<Vector<Point2f>>> {
    if gray.empty() {
        return Err(VisionError::EmptyImage);
    }
    if let Some(why) = too_small_for(gray.cols(), gray.rows(), board) {
        return Err(VisionError::Calibration(why));
    }
    if gray.typ() != cvcore::CV_8UC1 {
        return Err(VisionError::NotGray {
            typ: gray.typ(),
            channels: gray.channels(),
        });
    }
    let mut corners = Vector::<Point2f>::new();
    let found = calib3d::find_chessboard_corners(
        gray,
        Size::new(board.cols, board.rows),
        &mut corners,
        calib3d::CALIB_CB_ADAPTIVE_THRESH | calib3d::CALIB_CB_NORMALIZE_IMAGE,
    )?;
    if !found || corners.len() != (board.cols * board.rows) as usize {
        return Ok(None);
    }
    imgproc::corner_sub_pix(
        gray,
        &mut corners,
        Size::new(11, 11),
        Size::new(-1, -1),
        criteria(50, 1e-4)?,
    )?;
    Ok(Some(corners))
}

/// Calibrates from in-memory gray images (all the same size).
pub fn calibrate_from_mats(
    images: &[Mat],
    board: &Chessboard,
    opts: &CalibrationOptions,
) -> Result<CalibrationResult> {
    let named: Vec<(String, &Mat)> = images
        .iter()
        .enumerate()
        .map(|(i, m)| (format!("image {i}"), m))
        .collect();
    calibrate_named(&named, board, opts)
}

fn calibrate_named(
    images: &[(String, &Mat)],
    board: &Chessboard,
    opts: &CalibrationOptions,
) -> Result<CalibrationResult> {
    board.validate()?;
    let Some((_, first)) = images.first() else {
        return Err(VisionError::Calibration("no images".into()));
    };
    let size = first.size()?;
    let obj = board.object_points();
    let mut object_points = Vector::<Vector<Point3f>>::new();
    let mut image_points = Vector::<Vector<Point2f>>::new();
    let mut rejected = Vec::new();
    for (name, img) in images {
        if let Some(why) = too_small_for(img.cols(), img.rows(), board) {
            return Err(VisionError::Calibration(format!("{name}: {why}")));
        }
        if img.size()? != size {
            return Err(VisionError::Calibration(format!(
                "{name} is {}x{} px, the first image is {}x{} px",
                img.cols(),
                img.rows(),
                size.width,
                size.height
            )));
        }
        match find_corners(img, board)? {
            Some(c) => {
                object_points.push(obj.clone());
                image_points.push(c);
            }
            None => rejected.push(name.clone()),
        }
    }
    if object_points.len() < opts.min_views.max(3) {
        return Err(VisionError::Calibration(format!(
            "board {}x{} found in {} of {} images, need at least {}",
            board.cols,
            board.rows,
            object_points.len(),
            images.len(),
            opts.min_views.max(3)
        )));
    }
    let mut k = Mat::default();
    let mut d = Mat::default();
    let mut rvecs = Vector::<Mat>::new();
    let mut tvecs = Vector::<Mat>::new();
    let flags = if opts.estimate_k3 {
        0
    } else {
        calib3d::CALIB_FIX_K3
    };
    let rms = calib3d::calibrate_camera(
        &object_points,
        &image_points,
        size,
        &mut k,
        &mut d,
        &mut rvecs,
        &mut tvecs,
        flags,
        criteria(100, f64::EPSILON)?,
    )?;
    let kv = mat_to_vec(&k)?;
    let dv = mat_to_vec(&d)?;
    if kv.len() != 9 || dv.len() < 5 {
        return Err(VisionError::Calibration(
            "calibrateCamera returned malformed matrices".into(),
        ));
    }
    let intrinsics = Intrinsics {
        fx: kv[0],
        fy: kv[4],
        cx: kv[2],
        cy: kv[5],
        distortion: [dv[0], dv[1], dv[2], dv[3], dv[4]],
        width: size.width,
        height: size.height,
    };
    intrinsics.validate()?;
    if !rms.is_finite() {
        return Err(VisionError::Calibration(
            "non-finite reprojection error".into(),
        ));
    }
    Ok(CalibrationResult {
        intrinsics,
        rms_px: rms,
        views_used: object_points.len(),
        views_rejected: rejected,
    })
}

fn mat_to_vec(m: &Mat) -> Result<Vec<f64>> {
    let mut d = Mat::default();
    m.convert_to_def(&mut d, cvcore::CV_64F)?;
    let d = if d.is_continuous() { d } else { d.try_clone()? };
    Ok(d.data_typed::<f64>()?.to_vec())
}

/// Image file extensions read by [`calibrate_from_dir`].
pub const IMAGE_EXTENSIONS: [&str; 7] = ["png", "jpg", "jpeg", "bmp", "tif", "tiff", "pgm"];

/// Calibrates from image files (read as gray by [`crate::image_io::read_gray`]). Errors name the file that
/// cannot be read.
pub fn calibrate_from_images(
    paths: &[PathBuf],
    board: &Chessboard,
    opts: &CalibrationOptions,
) -> Result<CalibrationResult> {
    let mut mats = Vec::with_capacity(paths.len());
    for p in paths {
        let img = crate::image_io::read_gray(p)?;
        if let Some(reason) = too_small_for(img.cols(), img.rows(), board) {
            return Err(VisionError::Io {
                path: p.clone(),
                reason,
            });
        }
        mats.push((p.display().to_string(), img));
    }
    let named: Vec<(String, &Mat)> = mats.iter().map(|(n, m)| (n.clone(), m)).collect();
    calibrate_named(&named, board, opts)
}

/// Calibrates from every image in `dir` (extensions in [`IMAGE_EXTENSIONS`], sorted by name).
pub fn calibrate_from_dir(
    dir: &Path,
    board: &Chessboard,
    opts: &CalibrationOptions,
) -> Result<CalibrationResult> {
    let io = |reason: String| VisionError::Io {
        path: dir.to_path_buf(),
        reason,
    };
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| io(e.to_string()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| IMAGE_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
        })
        .collect();
    paths.sort();
    if paths.is_empty() {
        return Err(io(format!(
            "no images ({}) in the directory",
            IMAGE_EXTENSIONS.join(", ")
        )));
    }
    calibrate_from_images(&paths, board, opts)
}

/// A fitted position-bias (and optional rotation) model: `measured ≈ rotation · true + bias`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BiasCalibration {
    /// Constant offset b \[m\] (in the frame of the measurements).
    pub bias_m: Vector3<f64>,
    /// Rotation R (identity unless estimated).
    pub rotation: Matrix3<f64>,
    /// RMS of measured − true before correction \[m\].
    pub rms_before_m: f64,
    /// RMS of corrected − true after correction \[m\].
    pub rms_after_m: f64,
    /// Pairs used.
    pub samples: usize,
}

impl BiasCalibration {
    /// Corrects a measurement: Rᵀ (measured − b).
    pub fn correct(&self, measured: &Vector3<f64>) -> Vector3<f64> {
        self.rotation.transpose() * (measured - self.bias_m)
    }
}

/// Fits [`BiasCalibration`] by least squares to pairs of measured and true positions \[m\] (same
/// frame, e.g. marker centre in the camera frame from [`crate::detect::MarkerPose`] against the
/// surveyed pose). With `estimate_rotation`, R is the Kabsch solution (needs ≥ 3 pairs not on
/// one line); otherwise R = I and b is the mean difference.
pub fn calibrate_position_bias(
    measured: &[Vector3<f64>],
    truth: &[Vector3<f64>],
    estimate_rotation: bool,
) -> Result<BiasCalibration> {
    let n = measured.len();
    if n != truth.len() {
        return Err(VisionError::Calibration(format!(
            "{n} measurements but {} true positions",
            truth.len()
        )));
    }
    let need = if estimate_rotation { 3 } else { 1 };
    if n < need {
        return Err(VisionError::Calibration(format!(
            "need at least {need} pairs, got {n}"
        )));
    }
    if measured
        .iter()
        .chain(truth)
        .any(|v| !v.iter().all(|c| c.is_finite()))
    {
        return Err(VisionError::NonFinite("bias calibration samples"));
    }
    let nf = n as f64;
    let mean_m = measured.iter().sum::<Vector3<f64>>() / nf;
    let mean_t = truth.iter().sum::<Vector3<f64>>() / nf;
    let rotation = if estimate_rotation {
        // Cross-covariance H = Σ (m − m̄)(t − t̄)ᵀ; R = U diag(1, 1, det) Vᵀ of H = U S Vᵀ
        // maximizes Σ (m − m̄)ᵀ R (t − t̄).
        let mut h = Matrix3::zeros();
        for (m, t) in measured.iter().zip(truth) {
            h += (m - mean_m) * (t - mean_t).transpose();
        }
        let svd = h.svd(true, true);
        let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
            return Err(VisionError::Calibration("SVD failed".into()));
        };
        let mut s = svd.singular_values;
        s.as_mut_slice().sort_by(|a, b| b.total_cmp(a));
        if s[1] < 1e-9 * s[0].max(1e-12) {
            return Err(VisionError::Calibration(
                "true positions are collinear: rotation is not observable".into(),
            ));
        }
        let d = (u * vt).determinant().signum();
        u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * vt
    } else {
        Matrix3::identity()
    };
    let bias_m = mean_m - rotation * mean_t;
    let cal = BiasCalibration {
        bias_m,
        rotation,
        rms_before_m: 0.0,
        rms_after_m: 0.0,
        samples: n,
    };
    let rms = |f: &dyn Fn(&Vector3<f64>) -> Vector3<f64>| {
        (measured
            .iter()
            .zip(truth)
            .map(|(m, t)| (f(m) - t).norm_squared())
            .sum::<f64>()
            / nf)
            .sqrt()
    };
    Ok(BiasCalibration {
        rms_before_m: rms(&|m| *m),
        rms_after_m: rms(&|m| cal.correct(m)),
        ..cal
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use quadd_dynamics::kinematics::rotation_matrix;
    use quadd_dynamics::sensors::Rng;

    #[test]
    fn board_spec_parsing() {
        let b = Chessboard::parse("9x6", 0.025).expect("valid");
        assert_eq!((b.cols, b.rows), (9, 6));
        assert!(Chessboard::parse("9-6", 0.025).is_err());
        assert!(Chessboard::parse("1x6", 0.025).is_err());
        assert!(Chessboard::parse("9x6", 0.0).is_err());
    }

    #[test]
    fn bias_and_rotation_are_recovered() {
        let mut rng = Rng::new(5);
        let r = rotation_matrix(0.02, -0.03, 0.015);
        let b = Vector3::new(0.01, -0.02, 0.03);
        let truth: Vec<Vector3<f64>> = (0..60)
            .map(|_| {
                Vector3::new(
                    rng.uniform_range(-0.5, 0.5),
                    rng.uniform_range(-0.4, 0.4),
                    rng.uniform_range(0.3, 3.0),
                )
            })
            .collect();
        let measured: Vec<Vector3<f64>> = truth
            .iter()
            .map(|t| r * t + b + rng.gaussian3(0.002))
            .collect();
        let cal = calibrate_position_bias(&measured, &truth, true).expect("fit");
        let ang = (((cal.rotation.transpose() * r).trace() - 1.0) / 2.0)
            .clamp(-1.0, 1.0)
            .acos();
        assert!(ang < 2e-3, "rotation error {ang} rad");
        assert!((cal.bias_m - b).norm() < 3e-3, "{:?}", cal.bias_m);
        assert!(
            cal.rms_after_m < 0.004 && cal.rms_before_m > 0.03,
            "{cal:?}"
        );
        // Bias only, no rotation.
        let measured: Vec<Vector3<f64>> =
            truth.iter().map(|t| t + b + rng.gaussian3(0.002)).collect();
        let cal = calibrate_position_bias(&measured, &truth, false).expect("fit");
        assert!((cal.bias_m - b).norm() < 1e-3);
        assert_eq!(cal.rotation, Matrix3::identity());
        // Degenerate inputs.
        assert!(calibrate_position_bias(&measured[..2], &truth[..2], true).is_err());
        assert!(calibrate_position_bias(&measured[..3], &truth[..2], false).is_err());
        let line: Vec<Vector3<f64>> = (0..5)
            .map(|i| Vector3::new(0.0, 0.0, f64::from(i)))
            .collect();
        assert!(calibrate_position_bias(&line, &line, true).is_err());
    }
}
