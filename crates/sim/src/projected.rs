//! The **projected camera**: the pad's marker corners projected through the calibrated camera
//! model, with pixel noise and detection dropout fitted to the rendered pipeline — a landing
//! without rendering or ArUco.
//!
//! The rendered camera ([`quadd_vision::render::SyntheticCamera`] + ArUco in the flight stack)
//! is the reference and the default. This model replaces exactly the image and the ArUco
//! search: at each capture it computes where every pad marker's four corners image (the pad
//! layout of [`quadd_vision::pad`], at the pad's true pose, through the pinhole + OpenCV
//! distortion model of [`quadd_vision::camera::Intrinsics::project`]), drops markers the
//! rendered pipeline would not have found, perturbs the rest as ArUco's corners are perturbed,
//! and hands them to the flight stack as raw detector output
//! ([`quadd_flight::stack::CameraInput::Recorded`]). The pose stage (IPPE, the checks, marker
//! choice), the estimator and the mission are the ones that fly on rendered frames. Frame
//! timing (capture instants at the frame rate, delivery `latency_s` later on the tick grid) is
//! the world's, shared with the rendered camera.
//!
//! # Model (per marker and frame)
//!
//! With `s` the shortest side of the projected quad \[px\]:
//!
//! * **visible** when all four corners lie inside the image, at least
//!   [`ProjectedModel::border_px`] from its edge (ArUco needs the marker's whole border);
//! * **detected** with probability `p(s) = 1 / (1 + exp(−(s − s₅₀) / w))`
//!   ([`ProjectedModel::detect_side50_px`], [`ProjectedModel::detect_width_px`]);
//! * each detected corner moves **inward** (towards the quad's centre) by
//!   [`ProjectedModel::corner_bias_px`] — `cornerSubPix` on an area-sampled edge settles
//!   slightly inside the black square — and gets independent Gaussian noise of standard
//!   deviation `σ(s) = σ₀ + σ₁ · 100 px / s` per image axis ([`ProjectedModel::corner_std_px`],
//!   [`ProjectedModel::corner_std_per_100px`]): small markers give noisier corners;
//! * the corners are rounded to `f32` as OpenCV returns them.
//!
//! The parameters' defaults come from `cargo run --release --example fit_projected_camera -p
//! quadd-sim`, which renders frames along seeded landings, runs ArUco on them and compares the
//! corners with the exact projection (docs/projected-camera.md has the fit and its numbers).
//! The world's true pad pose enters through one value, [`PadPose`].

use nalgebra::{Matrix3, Vector2, Vector3};
use quadd_dynamics::sensors::Rng;
use quadd_dynamics::state::State;
use quadd_vision::camera::{CameraConfig, Extrinsics, Intrinsics};
use quadd_vision::detect::RawMarker;
use quadd_vision::pad::{PadConfig, PadPose};
use serde::{Deserialize, Serialize};

use crate::SimError;

/// Which camera the simulated world has: config `sim.camera`, Python `camera=`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CameraModel {
    /// Frames rendered from the true pose, ArUco in the flight stack (the reference).
    #[default]
    Rendered,
    /// Marker corners projected from the true pose with the fitted noise and dropout
    /// ([`ProjectedCamera`]), fed to the flight stack's pose stage.
    Projected,
}

impl CameraModel {
    /// The names accepted, for messages.
    pub const ALL_NAMES: &'static str = "rendered, projected";

    /// Parses `"rendered"` or `"projected"`.
    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "rendered" => Some(Self::Rendered),
            "projected" => Some(Self::Projected),
            _ => None,
        }
    }

    /// The name as written in configs.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Rendered => "rendered",
            Self::Projected => "projected",
        }
    }
}

/// The projected camera's error model (see the [module docs](self)); the defaults are the
/// fit to the rendered pipeline (640×480, 2 DN noise, `Subpixel` refinement, default pad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProjectedModel {
    /// Corner offset towards the quad's centre \[px\].
    pub corner_bias_px: f64,
    /// Constant part σ₀ of the per-axis corner noise \[px\].
    pub corner_std_px: f64,
    /// Size-dependent part σ₁ of the per-axis corner noise: σ = σ₀ + σ₁ · (100 px / s) \[px\].
    pub corner_std_per_100px: f64,
    /// Shortest side at which half of the visible markers are detected \[px\].
    pub detect_side50_px: f64,
    /// Width of the logistic detection curve \[px\].
    pub detect_width_px: f64,
    /// A corner closer than this to the image edge makes the marker invisible \[px\].
    pub border_px: f64,
}

impl Default for ProjectedModel {
    fn default() -> Self {
        // Fitted by examples/fit_projected_camera.rs (docs/projected-camera.md).
        Self {
            corner_bias_px: FIT_CORNER_BIAS_PX,
            corner_std_px: FIT_CORNER_STD_PX,
            corner_std_per_100px: FIT_CORNER_STD_PER_100PX,
            detect_side50_px: FIT_DETECT_SIDE50_PX,
            detect_width_px: FIT_DETECT_WIDTH_PX,
            border_px: FIT_BORDER_PX,
        }
    }
}

/// Fitted inward corner bias \[px\].
pub const FIT_CORNER_BIAS_PX: f64 = 0.002;
/// Fitted constant corner noise \[px\].
pub const FIT_CORNER_STD_PX: f64 = 0.040;
/// Fitted size-dependent corner noise \[px at 100 px side\].
pub const FIT_CORNER_STD_PER_100PX: f64 = 0.002;
/// Fitted 50 % detection side \[px\].
pub const FIT_DETECT_SIDE50_PX: f64 = 12.0;
/// Fitted detection curve width \[px\].
pub const FIT_DETECT_WIDTH_PX: f64 = 2.5;
/// Visibility border \[px\]: OpenCV's `minDistanceToBorder` default, which the flight stack's
/// detector keeps (not fitted).
pub const FIT_BORDER_PX: f64 = 3.0;

impl ProjectedModel {
    /// Checks that every parameter is finite and in range.
    pub fn validate(&self) -> Result<(), SimError> {
        let all = [
            ("corner_bias_px", self.corner_bias_px),
            ("corner_std_px", self.corner_std_px),
            ("corner_std_per_100px", self.corner_std_per_100px),
            ("detect_side50_px", self.detect_side50_px),
            ("border_px", self.border_px),
        ];
        for (k, v) in all {
            if !(v.is_finite() && v >= 0.0) {
                return Err(SimError::Config(format!(
                    "projected camera {k} must be finite and >= 0, got {v}"
                )));
            }
        }
        if !(self.detect_width_px.is_finite() && self.detect_width_px > 0.0) {
            return Err(SimError::Config(format!(
                "projected camera detect_width_px must be finite and > 0, got {}",
                self.detect_width_px
            )));
        }
        Ok(())
    }

    /// Per-axis corner noise σ \[px\] for a marker of shortest side `side_px`.
    pub fn corner_std(&self, side_px: f64) -> f64 {
        self.corner_std_px + self.corner_std_per_100px * 100.0 / side_px.max(1.0)
    }

    /// Probability that a visible marker of shortest side `side_px` is detected.
    pub fn detect_probability(&self, side_px: f64) -> f64 {
        1.0 / (1.0 + (-(side_px - self.detect_side50_px) / self.detect_width_px).exp())
    }
}

/// One marker's exact image, before noise and dropout.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProjectedMarker {
    /// ArUco id.
    pub id: i32,
    /// Corners in ArUco order \[px, distorted full-image coordinates\].
    pub corners_px: [Vector2<f64>; 4],
    /// Shortest side of the quad \[px\].
    pub min_side_px: f64,
    /// Whether all four corners lie inside the image, `border_px` from its edge.
    pub visible: bool,
    /// Distance from the optical centre to the marker centre \[m\].
    pub range_m: f64,
    /// Angle between the line of sight and the marker's normal \[rad\].
    pub view_angle_rad: f64,
}

/// The projected camera (see the [module docs](self)). Build once per run; deterministic per
/// seed and capture sequence.
#[derive(Debug, Clone)]
pub struct ProjectedCamera {
    intr: Intrinsics,
    extr: Extrinsics,
    pad: PadConfig,
    model: ProjectedModel,
    rng: Rng,
}

impl ProjectedCamera {
    /// A projected camera for `camera` looking at the markers of `pad` (their layout; the
    /// pose comes with each capture), with error `model` and noise `seed`.
    pub fn new(
        camera: &CameraConfig,
        pad: &PadConfig,
        model: ProjectedModel,
        seed: u64,
    ) -> Result<Self, SimError> {
        camera.validate()?;
        pad.validate()?;
        model.validate()?;
        Ok(Self {
            intr: camera.intrinsics,
            extr: camera.extrinsics(),
            pad: pad.clone(),
            model,
            rng: Rng::stream(seed, 0x960C),
        })
    }

    /// The error model.
    pub fn model(&self) -> &ProjectedModel {
        &self.model
    }

    /// The exact image of every pad marker seen from vehicle state `x` (pinned order) with the
    /// pad at `pose`; markers with a corner behind the camera are left out.
    pub fn project(&mut self, x: &State, pose: &PadPose, out: &mut Vec<ProjectedMarker>) {
        out.clear();
        let (r_nc, c) = self.extr.camera_pose_ned(x);
        let r_cn: Matrix3<f64> = r_nc.transpose();
        let r_np = pose.r_ned_pad();
        let r_nm = r_np * self.pad.r_ned_marker();
        let normal_ned = r_nm * Vector3::z();
        let (w, h) = (
            f64::from(self.intr.width) - 1.0,
            f64::from(self.intr.height) - 1.0,
        );
        let b = self.model.border_px;
        for m in &self.pad.markers {
            let hs = 0.5 * m.size_m;
            let centre = pose.origin_ned() + r_np * self.pad.marker_center_ned(m);
            let mut corners_px = [Vector2::zeros(); 4];
            let mut in_front = true;
            for (k, (a, bb)) in [(-hs, hs), (hs, hs), (hs, -hs), (-hs, -hs)]
                .into_iter()
                .enumerate()
            {
                let p_ned = centre + r_nm * Vector3::new(a, bb, 0.0);
                match self.intr.project(&(r_cn * (p_ned - c))) {
                    Some(uv) => corners_px[k] = uv,
                    None => in_front = false,
                }
            }
            if !in_front {
                continue;
            }
            let min_side_px = (0..4)
                .map(|k| (corners_px[(k + 1) % 4] - corners_px[k]).norm())
                .fold(f64::INFINITY, f64::min);
            let visible = corners_px
                .iter()
                .all(|p| p.x >= b && p.y >= b && p.x <= w - b && p.y <= h - b);
            let los = centre - c;
            let range_m = los.norm();
            let view_angle_rad = (-los.dot(&normal_ned) / range_m.max(1e-9))
                .clamp(-1.0, 1.0)
                .acos();
            out.push(ProjectedMarker {
                id: m.id,
                corners_px,
                min_side_px,
                visible,
                range_m,
                view_angle_rad,
            });
        }
    }

    /// One frame's detector output for vehicle state `x` and pad `pose`: the visible markers
    /// that survive dropout, with biased, noisy, `f32`-rounded corners, into `raw` (cleared
    /// first). `scratch` is a reusable buffer. Returns `false` (and no markers) when the
    /// camera is not above the ground plane or the state is not finite, where the renderer
    /// fails too.
    pub fn capture(
        &mut self,
        x: &State,
        pose: &PadPose,
        scratch: &mut Vec<ProjectedMarker>,
        raw: &mut Vec<RawMarker>,
    ) -> bool {
        raw.clear();
        let (_, c) = self.extr.camera_pose_ned(x);
        let above_ground = c.z < -1e-3;
        if !above_ground || !x.iter().all(|v| v.is_finite()) {
            return false;
        }
        self.project(x, pose, scratch);
        for pm in scratch.iter() {
            // Draw for every marker in front of the camera, so one marker's visibility does
            // not shift the other's random stream.
            let u = self.rng.uniform();
            let mut noise = [0.0; 8];
            for n in &mut noise {
                *n = self.rng.gaussian();
            }
            if !pm.visible || u >= self.model.detect_probability(pm.min_side_px) {
                continue;
            }
            let centre = pm.corners_px.iter().sum::<Vector2<f64>>() / 4.0;
            let sigma = self.model.corner_std(pm.min_side_px);
            let mut corners_px = pm.corners_px;
            for (k, p) in corners_px.iter_mut().enumerate() {
                let inward = (centre - *p)
                    .try_normalize(1e-12)
                    .unwrap_or_else(Vector2::zeros);
                let q = *p
                    + inward * self.model.corner_bias_px
                    + Vector2::new(noise[2 * k], noise[2 * k + 1]) * sigma;
                *p = Vector2::new(f64::from(q.x as f32), f64::from(q.y as f32));
            }
            raw.push(RawMarker {
                id: pm.id,
                corners_px,
            });
        }
        true
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, reason = "tests: a panic is the failure report")]
mod tests {
    use super::*;
    use quadd_vision::render::{RenderConfig, SyntheticCamera};

    fn hover_state(h: f64, north: f64, east: f64) -> State {
        let mut x = State::zeros();
        x[0] = north;
        x[1] = east;
        x[2] = -h;
        x
    }

    #[test]
    fn exact_projection_matches_the_renderers_marker_centres() {
        // GIVEN the default camera and pad, the vehicle 2 m up, 0.2 m east, tilted and yawed
        let cam = CameraConfig::default();
        let pad = PadConfig::default();
        let mut x = hover_state(2.0, 0.1, 0.2);
        x[6] = 0.05;
        x[7] = -0.04;
        x[8] = 0.3;
        let renderer = SyntheticCamera::new(&cam, &pad, RenderConfig::default(), 1).unwrap();
        let mut pc = ProjectedCamera::new(&cam, &pad, ProjectedModel::default(), 1).unwrap();
        let pose = PadPose::default();
        let mut out = Vec::new();
        pc.project(&x, &pose, &mut out);
        // THEN the mean of the four corners is (to first order) the renderer's projected centre
        // and the 0.32 m marker spans about f·s/h px
        assert_eq!(out.len(), 2);
        for m in &out {
            let c = m.corners_px.iter().sum::<Vector2<f64>>() / 4.0;
            let r = renderer.project_marker_center(&x, m.id).unwrap();
            assert!((c - r).norm() < 0.5, "id {}: {c} vs {r}", m.id);
            assert!(m.visible);
        }
        let big = out.iter().find(|m| m.id == 0).unwrap();
        let expect = 525.0 * 0.32 / 2.0;
        assert!(
            (big.min_side_px - expect).abs() < 0.08 * expect,
            "{}",
            big.min_side_px
        );
    }

    #[test]
    fn a_moved_and_turned_pad_moves_its_corners() {
        // GIVEN the vehicle 1.5 m above the NED origin
        let cam = CameraConfig::default();
        let pad = PadConfig::default();
        let x = hover_state(1.5, 0.0, 0.0);
        let mut pc = ProjectedCamera::new(&cam, &pad, ProjectedModel::default(), 1).unwrap();
        let mut at_origin = Vec::new();
        let mut moved = Vec::new();
        pc.project(&x, &PadPose::default(), &mut at_origin);
        // WHEN the pad moves 0.1 m east: THEN the small marker's image moves +x by f·0.1/h px
        // (camera x = body right = east for a level, north-facing vehicle)
        pc.project(
            &x,
            &PadPose {
                north_m: 0.0,
                east_m: 0.1,
                yaw_rad: 0.0,
            },
            &mut moved,
        );
        let small = |v: &Vec<ProjectedMarker>| v.iter().find(|m| m.id == 1).unwrap().corners_px;
        let dx = (small(&moved)[0] - small(&at_origin)[0]).x;
        let f_over_depth = 525.0 / (1.5 - 0.05);
        assert!((dx - 0.1 * f_over_depth).abs() < 0.5, "dx = {dx}");
        // WHEN the pad turns by π/2: THEN the large marker (0.3 m pad-north) is now east
        let mut turned = Vec::new();
        pc.project(
            &x,
            &PadPose {
                yaw_rad: std::f64::consts::FRAC_PI_2,
                ..PadPose::default()
            },
            &mut turned,
        );
        let big = turned.iter().find(|m| m.id == 0).unwrap();
        let c = big.corners_px.iter().sum::<Vector2<f64>>() / 4.0;
        assert!(
            (c.x - (319.5 + 0.3 * f_over_depth)).abs() < 1.0 && (c.y - 239.5).abs() < 1.0,
            "{c}"
        );
    }

    #[test]
    fn noise_and_bias_have_the_models_statistics() {
        // GIVEN a model with a 0.2 px inward bias and 0.3 px noise, no dropout
        let cam = CameraConfig::default();
        let pad = PadConfig::single(1, 0.2);
        let model = ProjectedModel {
            corner_bias_px: 0.2,
            corner_std_px: 0.3,
            corner_std_per_100px: 0.0,
            detect_side50_px: 0.0,
            detect_width_px: 0.1,
            border_px: 1.0,
        };
        let mut pc = ProjectedCamera::new(&cam, &pad, model, 7).unwrap();
        let x = hover_state(1.0, 0.0, 0.0);
        let pose = PadPose::default();
        let (mut exact, mut scratch, mut raw) = (Vec::new(), Vec::new(), Vec::new());
        pc.project(&x, &pose, &mut exact);
        let (mut sum_in, mut sum_sq_perp, mut n) = (0.0, 0.0, 0.0);
        for _ in 0..2000 {
            pc.capture(&x, &pose, &mut scratch, &mut raw);
            assert_eq!(raw.len(), 1);
            let e = &exact[0].corners_px;
            let centre = e.iter().sum::<Vector2<f64>>() / 4.0;
            for (ek, rk) in e.iter().zip(&raw[0].corners_px) {
                let inward = (centre - ek).try_normalize(1e-12).unwrap();
                let perp = Vector2::new(-inward.y, inward.x);
                let d = rk - ek;
                sum_in += d.dot(&inward);
                sum_sq_perp += d.dot(&perp).powi(2);
                n += 1.0;
            }
        }
        // THEN the inward mean is the bias and the perpendicular spread is σ (8000 samples:
        // the standard errors are 0.0034 px and ~1.6 %)
        let bias = sum_in / n;
        let std = (sum_sq_perp / n).sqrt();
        assert!((bias - 0.2).abs() < 0.015, "bias {bias}");
        assert!((std - 0.3).abs() < 0.015, "std {std}");
    }

    #[test]
    fn dropout_follows_the_logistic_curve_and_cut_markers_are_never_seen() {
        let cam = CameraConfig::default();
        let pad = PadConfig::single(1, 0.08);
        // 0.08 m at 2.95 m depth: f·s/z = 14.2 px; put the 50 % point there
        let x = hover_state(3.0, 0.0, 0.0);
        let model = ProjectedModel {
            detect_side50_px: 525.0 * 0.08 / 2.95,
            detect_width_px: 2.0,
            ..ProjectedModel::default()
        };
        let mut pc = ProjectedCamera::new(&cam, &pad, model, 3).unwrap();
        let pose = PadPose::default();
        let (mut scratch, mut raw) = (Vec::new(), Vec::new());
        let mut seen = 0;
        for _ in 0..4000 {
            pc.capture(&x, &pose, &mut scratch, &mut raw);
            seen += raw.len();
        }
        let p = f64::from(seen as u32) / 4000.0;
        assert!((p - 0.5).abs() < 0.04, "detected fraction {p}");
        // A marker past the image edge (pad 2 m east of a vehicle 1 m up) is never seen.
        let far = PadPose {
            north_m: 0.0,
            east_m: 2.0,
            yaw_rad: 0.0,
        };
        let x = hover_state(1.0, 0.0, 0.0);
        for _ in 0..100 {
            pc.capture(&x, &far, &mut scratch, &mut raw);
            assert!(raw.is_empty());
        }
    }
}
