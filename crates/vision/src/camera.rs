//! Camera model: pinhole intrinsics with the OpenCV distortion model, camera-to-body extrinsics,
//! frame rate and latency, and OpenCV calibration YAML I/O.
//!
//! # Frames
//!
//! * **Camera frame** (OpenCV): origin at the optical centre, x to the right in the image, y down
//!   in the image, z along the optical axis (out of the lens).
//! * **Body frame** FRD (docs/README.md): x forward, y right, z down.
//! * The default mount ([`Extrinsics::downward`]) looks straight down, with the top of the image
//!   pointing forward: camera x = body y (right), camera y = −body x (backward), camera z = body
//!   z (down). As a rotation, `v_body = R_bc v_cam` with
//!   `R_bc = [[0, −1, 0], [1, 0, 0], [0, 0, 1]]` (columns are the camera axes in body axes).
//!   The paper (§5) mounts an Android phone *inverted* under the cross-frame: its screen faces up
//!   and its rear camera faces down, which is this default; a phone rotated in its own plane is
//!   modelled with [`ExtrinsicsConfig::mount_rpy_rad`].
//!
//! # Distortion
//!
//! OpenCV's five-parameter model (k1, k2, p1, p2, k3) on normalized coordinates (x, y) = (X/Z,
//! Y/Z): r² = x² + y², x_d = x(1 + k1 r² + k2 r⁴ + k3 r⁶) + 2 p1 x y + p2 (r² + 2x²),
//! y_d = y(1 + k1 r² + k2 r⁴ + k3 r⁶) + p1 (r² + 2y²) + 2 p2 x y, then u = fx x_d + cx,
//! v = fy y_d + cy. Pixel coordinates put (0, 0) at the centre of the top-left pixel.

use std::path::Path;

use nalgebra::{Matrix3, Vector2, Vector3};
use opencv::core::{self as cvcore, FileStorage, Mat, MatTraitConst};
use opencv::prelude::*;
use serde::{Deserialize, Serialize};

use quadd_dynamics::kinematics::rotation_matrix;
use quadd_dynamics::state::{self, State};

use crate::error::{Result, VisionError};

/// Pinhole intrinsics with OpenCV distortion, for images of `width` × `height` pixels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Intrinsics {
    /// Focal length along image x \[px\].
    pub fx: f64,
    /// Focal length along image y \[px\].
    pub fy: f64,
    /// Principal point x \[px\].
    pub cx: f64,
    /// Principal point y \[px\].
    pub cy: f64,
    /// Distortion coefficients `[k1, k2, p1, p2, k3]` (OpenCV order, dimensionless).
    pub distortion: [f64; 5],
    /// Image width \[px\].
    pub width: i32,
    /// Image height \[px\].
    pub height: i32,
}

impl Default for Intrinsics {
    /// A 640×480 camera with a 62.7° horizontal field of view (fx = fy = 525 px), no distortion.
    fn default() -> Self {
        Self {
            fx: 525.0,
            fy: 525.0,
            cx: 319.5,
            cy: 239.5,
            distortion: [0.0; 5],
            width: 640,
            height: 480,
        }
    }
}

impl Intrinsics {
    /// Checks that focal lengths and size are positive and everything is finite.
    pub fn validate(&self) -> Result<()> {
        let finite = [self.fx, self.fy, self.cx, self.cy]
            .iter()
            .chain(self.distortion.iter())
            .all(|v| v.is_finite());
        if !finite {
            return Err(VisionError::InvalidConfig(
                "camera intrinsics must be finite".into(),
            ));
        }
        if self.fx <= 0.0 || self.fy <= 0.0 {
            return Err(VisionError::InvalidConfig(format!(
                "focal lengths must be positive (fx = {}, fy = {})",
                self.fx, self.fy
            )));
        }
        if self.width <= 0 || self.height <= 0 {
            return Err(VisionError::InvalidConfig(format!(
                "image size must be positive ({}x{})",
                self.width, self.height
            )));
        }
        Ok(())
    }

    /// The camera matrix K.
    pub fn k(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// Whether any distortion coefficient is non-zero.
    pub fn has_distortion(&self) -> bool {
        self.distortion.iter().any(|&d| d != 0.0)
    }

    /// K as a 3×3 `CV_64F` Mat.
    pub fn camera_matrix_mat(&self) -> Result<Mat> {
        Ok(Mat::from_slice_2d(&[
            [self.fx, 0.0, self.cx],
            [0.0, self.fy, self.cy],
            [0.0, 0.0, 1.0],
        ])?)
    }

    /// The distortion coefficients as a 1×5 `CV_64F` Mat.
    pub fn distortion_mat(&self) -> Result<Mat> {
        Ok(Mat::from_slice_2d(&[self.distortion])?)
    }

    /// Applies the distortion model to normalized coordinates (X/Z, Y/Z).
    pub fn distort_normalized(&self, xn: Vector2<f64>) -> Vector2<f64> {
        let [k1, k2, p1, p2, k3] = self.distortion;
        let (x, y) = (xn.x, xn.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        Vector2::new(
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        )
    }

    /// Projects a point in the camera frame \[m\] to pixel coordinates \[px\] (with distortion).
    /// Returns `None` for points at or behind the optical centre (Z ≤ 1 mm).
    pub fn project(&self, p_cam: &Vector3<f64>) -> Option<Vector2<f64>> {
        if !(p_cam.z > 1e-3) {
            return None;
        }
        let d = self.distort_normalized(Vector2::new(p_cam.x / p_cam.z, p_cam.y / p_cam.z));
        Some(Vector2::new(
            self.fx * d.x + self.cx,
            self.fy * d.y + self.cy,
        ))
    }

    /// Inverts the distortion model for pixel `uv` \[px\] by fixed-point iteration (as OpenCV's
    /// `undistortPoints`), returning normalized coordinates (X/Z, Y/Z).
    pub fn undistort_pixel(&self, uv: Vector2<f64>) -> Vector2<f64> {
        let xd = Vector2::new((uv.x - self.cx) / self.fx, (uv.y - self.cy) / self.fy);
        if !self.has_distortion() {
            return xd;
        }
        let [k1, k2, p1, p2, k3] = self.distortion;
        let mut x = xd;
        for _ in 0..20 {
            let r2 = x.norm_squared();
            let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
            let dx = 2.0 * p1 * x.x * x.y + p2 * (r2 + 2.0 * x.x * x.x);
            let dy = p1 * (r2 + 2.0 * x.y * x.y) + 2.0 * p2 * x.x * x.y;
            if radial.abs() < 1e-9 {
                break;
            }
            x = Vector2::new((xd.x - dx) / radial, (xd.y - dy) / radial);
        }
        x
    }

    /// Loads intrinsics from an OpenCV calibration YAML/XML file with the keys `camera_matrix`
    /// (3×3), `distortion_coefficients` (1×N or N×1, N ∈ {4, 5, 8, 12, 14}; terms past k3 must be
    /// zero), `image_width` and `image_height` — the layout written by OpenCV's
    /// `calibration.cpp` sample, ROS `camera_calibration` exports and [`Intrinsics::save_yaml`].
    ///
    /// Errors name the file and, for content problems, the key.
    pub fn load_yaml(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        if !path.is_file() {
            return Err(VisionError::CalibrationFile {
                path: path.to_path_buf(),
                reason: "no such file".into(),
            });
        }
        let file_err = |reason: String| VisionError::CalibrationFile {
            path: path.to_path_buf(),
            reason,
        };
        let fs = FileStorage::new_def(path, cvcore::FileStorage_Mode::READ as i32)
            .map_err(|e| file_err(format!("cannot parse: {}", e.message)))?;
        if !fs.is_opened().map_err(|e| file_err(e.message))? {
            return Err(file_err("cannot open or parse".into()));
        }
        let key_err = |key: &'static str, reason: String| VisionError::CalibrationKey {
            path: path.to_path_buf(),
            key,
            reason,
        };
        let read_int = |key: &'static str| -> Result<i32> {
            let node = fs.get(key).map_err(|e| key_err(key, e.message))?;
            if node.empty().unwrap_or(true) || node.is_none().unwrap_or(true) {
                return Err(key_err(key, "missing".into()));
            }
            if !(node.is_int().unwrap_or(false) || node.is_real().unwrap_or(false)) {
                return Err(key_err(key, "expected a number".into()));
            }
            let v = node.to_f64().map_err(|e| key_err(key, e.message))?;
            if !(v.is_finite() && v >= 1.0 && v.fract() == 0.0 && v < 1e6) {
                return Err(key_err(
                    key,
                    format!("expected a positive integer, got {v}"),
                ));
            }
            Ok(v as i32)
        };
        let read_mat = |key: &'static str| -> Result<Vec<f64>> {
            let node = fs.get(key).map_err(|e| key_err(key, e.message))?;
            if node.empty().unwrap_or(true) || node.is_none().unwrap_or(true) {
                return Err(key_err(key, "missing".into()));
            }
            let m = node
                .mat()
                .map_err(|e| key_err(key, format!("not a matrix: {}", e.message)))?;
            if m.empty() {
                return Err(key_err(
                    key,
                    "not a matrix (expected an opencv-matrix)".into(),
                ));
            }
            let mut m64 = Mat::default();
            m.convert_to_def(&mut m64, cvcore::CV_64F)
                .map_err(|e| key_err(key, e.message))?;
            let m64 = if m64.is_continuous() {
                m64
            } else {
                m64.try_clone().map_err(|e| key_err(key, e.message))?
            };
            let rows = m64.rows();
            let cols = m64.cols();
            let data = m64
                .data_typed::<f64>()
                .map_err(|e| key_err(key, e.message))?
                .to_vec();
            if key == "camera_matrix" && (rows != 3 || cols != 3) {
                return Err(key_err(key, format!("expected 3x3, got {rows}x{cols}")));
            }
            if data.iter().any(|v| !v.is_finite()) {
                return Err(key_err(key, "contains non-finite values".into()));
            }
            Ok(data)
        };
        let width = read_int("image_width")?;
        let height = read_int("image_height")?;
        let k = read_mat("camera_matrix")?;
        let d = read_mat("distortion_coefficients")?;
        if !matches!(d.len(), 4 | 5 | 8 | 12 | 14) {
            return Err(key_err(
                "distortion_coefficients",
                format!("expected 4, 5, 8, 12 or 14 coefficients, got {}", d.len()),
            ));
        }
        if d.iter().skip(5).any(|&v| v != 0.0) {
            return Err(key_err(
                "distortion_coefficients",
                "only the k1, k2, p1, p2, k3 model is supported; higher terms must be 0".into(),
            ));
        }
        let mut distortion = [0.0; 5];
        for (dst, src) in distortion.iter_mut().zip(d.iter()) {
            *dst = *src;
        }
        let no_skew = [k[1], k[3], k[6], k[7]].iter().all(|v| v.abs() < 1e-12);
        if !no_skew || (k[8] - 1.0).abs() > 1e-12 {
            return Err(key_err(
                "camera_matrix",
                "expected [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (no skew)".into(),
            ));
        }
        let intr = Self {
            fx: k[0],
            fy: k[4],
            cx: k[2],
            cy: k[5],
            distortion,
            width,
            height,
        };
        intr.validate()
            .map_err(|e| key_err("camera_matrix", e.to_string()))?;
        Ok(intr)
    }

    /// Saves in the OpenCV calibration layout read by [`Intrinsics::load_yaml`] (format chosen
    /// by extension: `.yaml`/`.yml` or `.xml`), plus `avg_reprojection_error` when given \[px\].
    pub fn save_yaml(&self, path: impl AsRef<Path>, rms_px: Option<f64>) -> Result<()> {
        let path = path.as_ref();
        let file_err = |reason: String| VisionError::CalibrationFile {
            path: path.to_path_buf(),
            reason,
        };
        let mut fs = FileStorage::new_def(path, cvcore::FileStorage_Mode::WRITE as i32)
            .map_err(|e| file_err(format!("cannot create: {}", e.message)))?;
        if !fs.is_opened().map_err(|e| file_err(e.message))? {
            return Err(file_err("cannot create".into()));
        }
        let w = |fs: &mut FileStorage| -> opencv::Result<()> {
            fs.write_i32("image_width", self.width)?;
            fs.write_i32("image_height", self.height)?;
            fs.write_mat("camera_matrix", &self.camera_matrix_mat().map_err(to_cv)?)?;
            fs.write_mat(
                "distortion_coefficients",
                &self.distortion_mat().map_err(to_cv)?,
            )?;
            if let Some(rms) = rms_px {
                fs.write_f64("avg_reprojection_error", rms)?;
            }
            fs.release()
        };
        w(&mut fs).map_err(|e| file_err(e.message))
    }
}

fn to_cv(e: VisionError) -> opencv::Error {
    match e {
        VisionError::OpenCv(e) => e,
        other => opencv::Error::new(cvcore::StsError, other.to_string()),
    }
}

/// Serializable description of the camera mount (see [`Extrinsics`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExtrinsicsConfig {
    /// Extra rotation of the camera relative to the nominal downward mount, as roll, pitch, yaw
    /// \[rad\] about the body axes in the eq. (6) sequence: `R_bc = R(rpy) · R_down`.
    pub mount_rpy_rad: [f64; 3],
    /// Position of the camera's optical centre in the body frame (FRD) \[m\].
    pub offset_body_m: [f64; 3],
}

impl Default for ExtrinsicsConfig {
    /// Nominal downward mount, 5 cm below the centre of mass.
    fn default() -> Self {
        Self {
            mount_rpy_rad: [0.0; 3],
            offset_body_m: [0.0, 0.0, 0.05],
        }
    }
}

/// Camera-to-body extrinsics: `v_body = r_body_camera · v_cam + offset_body_m`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Extrinsics {
    /// Rotation from camera axes to body axes, `R_bc`.
    pub r_body_camera: Matrix3<f64>,
    /// Optical centre in the body frame \[m\].
    pub offset_body_m: Vector3<f64>,
}

/// `R_bc` of the nominal downward mount (camera x = body y, camera y = −body x, camera z =
/// body z).
pub fn downward_rotation() -> Matrix3<f64> {
    Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0)
}

impl Default for Extrinsics {
    fn default() -> Self {
        Self::from_config(&ExtrinsicsConfig::default())
    }
}

impl Extrinsics {
    /// The nominal downward mount with the optical centre at `offset_body_m` [m, FRD].
    pub fn downward(offset_body_m: Vector3<f64>) -> Self {
        Self {
            r_body_camera: downward_rotation(),
            offset_body_m,
        }
    }

    /// Builds the extrinsics from their configuration.
    pub fn from_config(c: &ExtrinsicsConfig) -> Self {
        let [r, p, y] = c.mount_rpy_rad;
        Self {
            r_body_camera: rotation_matrix(r, p, y) * downward_rotation(),
            offset_body_m: Vector3::from(c.offset_body_m),
        }
    }

    /// A point given in the camera frame, expressed in the body frame \[m\].
    pub fn camera_point_to_body(&self, p_cam: &Vector3<f64>) -> Vector3<f64> {
        self.r_body_camera * p_cam + self.offset_body_m
    }

    /// A point given in the body frame, expressed in the camera frame \[m\].
    pub fn body_point_to_camera(&self, p_body: &Vector3<f64>) -> Vector3<f64> {
        self.r_body_camera.transpose() * (p_body - self.offset_body_m)
    }

    /// The camera's pose in NED for vehicle state `x`: (`R_nc`, camera centre in NED \[m\]), so
    /// that `p_ned = R_nc p_cam + c_ned`.
    pub fn camera_pose_ned(&self, x: &State) -> (Matrix3<f64>, Vector3<f64>) {
        let r_nb = rotation_matrix(x[state::PHI], x[state::THETA], x[state::PSI]);
        let c = state::position(x) + r_nb * self.offset_body_m;
        (r_nb * self.r_body_camera, c)
    }
}

/// Complete camera configuration: intrinsics, mount, frame rate and latency.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    /// Intrinsics (replaced by a calibration file's contents when the daemon loads one).
    pub intrinsics: Intrinsics,
    /// Camera mount on the vehicle.
    pub extrinsics: ExtrinsicsConfig,
    /// Frame rate \[Hz\] (the paper's phone runs at 30 fps, §5).
    pub frame_rate_hz: f64,
    /// Time from exposure to the frame being available to the detector \[s\].
    pub latency_s: f64,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            intrinsics: Intrinsics::default(),
            extrinsics: ExtrinsicsConfig::default(),
            frame_rate_hz: 30.0,
            latency_s: 0.05,
        }
    }
}

impl CameraConfig {
    /// Validates ranges (positive frame rate, non-negative latency, valid intrinsics).
    pub fn validate(&self) -> Result<()> {
        self.intrinsics.validate()?;
        if !(self.frame_rate_hz.is_finite() && self.frame_rate_hz > 0.0) {
            return Err(VisionError::InvalidConfig(format!(
                "camera frame_rate_hz must be positive, got {}",
                self.frame_rate_hz
            )));
        }
        if !(self.latency_s.is_finite() && self.latency_s >= 0.0) {
            return Err(VisionError::InvalidConfig(format!(
                "camera latency_s must be non-negative, got {}",
                self.latency_s
            )));
        }
        let e = &self.extrinsics;
        if e.mount_rpy_rad
            .iter()
            .chain(e.offset_body_m.iter())
            .any(|v| !v.is_finite())
        {
            return Err(VisionError::InvalidConfig(
                "camera extrinsics must be finite".into(),
            ));
        }
        Ok(())
    }

    /// The mount as [`Extrinsics`].
    pub fn extrinsics(&self) -> Extrinsics {
        Extrinsics::from_config(&self.extrinsics)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn downward_mount_axis_mapping() {
        let e = Extrinsics::downward(Vector3::zeros());
        // Camera x (image right) is body y (right).
        assert!((e.camera_point_to_body(&Vector3::x()) - Vector3::y()).norm() < 1e-15);
        // Camera y (image down) is body −x (backward).
        assert!((e.camera_point_to_body(&Vector3::y()) + Vector3::x()).norm() < 1e-15);
        // The optical axis is body z (down).
        assert!((e.camera_point_to_body(&Vector3::z()) - Vector3::z()).norm() < 1e-15);
        assert!((e.r_body_camera.determinant() - 1.0).abs() < 1e-15);
    }

    #[test]
    fn level_vehicle_sees_the_ground_below_on_the_optical_axis() {
        let intr = Intrinsics::default();
        let e = Extrinsics::downward(Vector3::zeros());
        let mut x = State::zeros();
        x[state::Z] = -2.0;
        let (r_nc, c) = e.camera_pose_ned(&x);
        // A ground point 0.5 m north (ahead) appears above the image centre.
        let p_cam = r_nc.transpose() * (Vector3::new(0.5, 0.0, 0.0) - c);
        let uv = intr.project(&p_cam).expect("in front");
        assert!((uv.x - intr.cx).abs() < 1e-9);
        assert!((uv.y - (intr.cy - 525.0 * 0.25)).abs() < 1e-9, "{uv}");
    }

    #[test]
    fn a_turned_offset_mount_projects_a_known_point_and_back() {
        // GIVEN a camera 10 cm ahead of the centre of mass and 5 cm below it, turned +90° about
        // its optical axis (mount yaw: R_bc = Rz(π/2) · R_down), on a vehicle 2 m up heading
        // east (ψ = π/2)
        let e = Extrinsics::from_config(&ExtrinsicsConfig {
            mount_rpy_rad: [0.0, 0.0, std::f64::consts::FRAC_PI_2],
            offset_body_m: [0.1, 0.0, 0.05],
        });
        let mut x = State::zeros();
        x[state::Z] = -2.0;
        x[state::PSI] = std::f64::consts::FRAC_PI_2;
        // By hand: camera x = Rz(π/2)·(0, 1, 0) = body −x (backward), camera y =
        // Rz(π/2)·(−1, 0, 0) = body −y (left); the camera centre is 0.1 m east, 1.95 m up.
        let (r_nc, c) = e.camera_pose_ned(&x);
        assert!((c - Vector3::new(0.0, 0.1, -1.95)).norm() < 1e-15, "{c}");
        // A ground point 0.3 m further east (ahead of the nose) and 0.2 m north (to the
        // vehicle's left) is, in the camera, x = −0.3 (ahead is backward), y = +0.2 (left),
        // z = 1.95.
        let p_ned = Vector3::new(0.2, 0.4, 0.0);
        let p_cam = r_nc.transpose() * (p_ned - c);
        assert!(
            (p_cam - Vector3::new(-0.3, 0.2, 1.95)).norm() < 1e-12,
            "{p_cam}"
        );
        let intr = Intrinsics::default();
        let uv = intr.project(&p_cam).expect("in front");
        assert!((uv.x - (intr.cx - 525.0 * 0.3 / 1.95)).abs() < 1e-9, "{uv}");
        assert!((uv.y - (intr.cy + 525.0 * 0.2 / 1.95)).abs() < 1e-9, "{uv}");
        // AND back: the pixel's ray through the mount meets the ground at the point.
        let ray_cam = Vector3::new((uv.x - intr.cx) / 525.0, (uv.y - intr.cy) / 525.0, 1.0);
        let ray_ned = r_nc * ray_cam;
        let back = c + ray_ned * (-c.z / ray_ned.z);
        assert!((back - p_ned).norm() < 1e-12, "{back}");
        // AND the body-frame round trip is exact.
        let p_body = Vector3::new(0.3, -0.7, 1.1);
        let rt = e.camera_point_to_body(&e.body_point_to_camera(&p_body));
        assert!((rt - p_body).norm() < 1e-15);
    }

    #[test]
    fn undistort_inverts_distort() {
        let intr = Intrinsics {
            distortion: [-0.2, 0.05, 0.001, -0.0005, 0.0],
            ..Intrinsics::default()
        };
        for &(x, y) in &[(0.1, -0.2), (0.4, 0.3), (-0.5, 0.35)] {
            let p = Vector3::new(x, y, 1.0);
            let uv = intr.project(&p).expect("in front");
            let back = intr.undistort_pixel(uv);
            assert!((back - Vector2::new(x, y)).norm() < 1e-9, "{back}");
        }
    }

    #[test]
    fn yaml_round_trip() {
        let dir = std::env::temp_dir().join(format!("quadd-vision-cam-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("tmp dir");
        let path = dir.join("cam.yaml");
        let intr = Intrinsics {
            fx: 612.25,
            fy: 611.5,
            cx: 322.0,
            cy: 241.75,
            distortion: [-0.1, 0.02, 0.001, 0.0, -0.003],
            width: 640,
            height: 480,
        };
        intr.save_yaml(&path, Some(0.21)).expect("save");
        let text = std::fs::read_to_string(&path).expect("read");
        assert!(text.contains("camera_matrix") && text.contains("distortion_coefficients"));
        let back = Intrinsics::load_yaml(&path).expect("load");
        assert_eq!(back, intr);
        std::fs::remove_dir_all(&dir).ok();
    }

    fn write(dir: &Path, name: &str, text: &str) -> std::path::PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, text).expect("write");
        p
    }

    #[test]
    fn bad_calibration_files_name_the_file_and_key() {
        let dir = std::env::temp_dir().join(format!("quadd-vision-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("tmp dir");
        let missing = dir.join("nope.yaml");
        let err = Intrinsics::load_yaml(&missing).expect_err("missing file");
        assert!(err.to_string().contains("nope.yaml"), "{err}");

        let good_k = "camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 500., 0., 320., 0., 500., 240., 0., 0., 1. ]\n";
        let good_d = "distortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: [ 0., 0., 0., 0., 0. ]\n";

        let no_k = write(
            &dir,
            "no_k.yaml",
            &format!("%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\n{good_d}"),
        );
        let err = Intrinsics::load_yaml(&no_k).expect_err("no camera_matrix");
        let msg = err.to_string();
        assert!(
            msg.contains("no_k.yaml") && msg.contains("camera_matrix"),
            "{msg}"
        );

        let no_w = write(
            &dir,
            "no_w.yaml",
            &format!("%YAML:1.0\n---\nimage_height: 480\n{good_k}{good_d}"),
        );
        let msg = Intrinsics::load_yaml(&no_w)
            .expect_err("no width")
            .to_string();
        assert!(
            msg.contains("no_w.yaml") && msg.contains("image_width"),
            "{msg}"
        );

        let bad_k = write(
            &dir,
            "bad_k.yaml",
            &format!(
                "%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n   rows: 2\n   cols: 2\n   dt: d\n   data: [ 1., 0., 0., 1. ]\n{good_d}"
            ),
        );
        let msg = Intrinsics::load_yaml(&bad_k)
            .expect_err("2x2 K")
            .to_string();
        assert!(
            msg.contains("bad_k.yaml") && msg.contains("camera_matrix"),
            "{msg}"
        );

        let bad_d = write(
            &dir,
            "bad_d.yaml",
            &format!(
                "%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\n{good_k}distortion_coefficients: 3\n"
            ),
        );
        let msg = Intrinsics::load_yaml(&bad_d)
            .expect_err("scalar d")
            .to_string();
        assert!(
            msg.contains("bad_d.yaml") && msg.contains("distortion_coefficients"),
            "{msg}"
        );

        let garbage = write(&dir, "garbage.yaml", "%YAML:1.0\n---\n: : [ {\n");
        let msg = Intrinsics::load_yaml(&garbage)
            .expect_err("garbage")
            .to_string();
        assert!(msg.contains("garbage.yaml"), "{msg}");

        let ok = write(
            &dir,
            "ok.yaml",
            &format!("%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\n{good_k}{good_d}"),
        );
        let intr = Intrinsics::load_yaml(&ok).expect("valid file");
        assert!((intr.fx - 500.0).abs() < 1e-12 && (intr.cy - 240.0).abs() < 1e-12);
        std::fs::remove_dir_all(&dir).ok();
    }
}
