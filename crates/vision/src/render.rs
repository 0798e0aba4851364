//! Synthetic camera: renders the landing pad as the configured camera sees it from a vehicle
//! pose, for putting the vision pipeline in the simulated loop.
//!
//! The pad is pre-rendered once as a texture (`aruco::draw_marker` on a white pad, one texel =
//! [`RenderConfig::texture_resolution_m`]) with a mip-map pyramid (each level the area average of
//! the one below). Each frame resamples the level whose texel is just larger than a pixel's
//! footprint on the ground, so edges are area-integrated as a real sensor does: without this,
//! point-sampling a fine texture puts every edge on the pixel grid (±0.5 px), which biases
//! marker ranges by ≈ 1%. Each frame is one resampling of that level through
//! the ground-plane homography (`warp_perspective`, or `remap` with a per-pixel map when lens
//! distortion is on), an optional Gaussian blur, then a single pass applying gain/offset and
//! additive Gaussian pixel noise. Noise comes from a table drawn at construction from the seed
//! (`quadd_dynamics::sensors::Rng`) and read at a per-frame random offset, so a renderer is
//! deterministic per seed and frame sequence, and no frame allocates a large buffer.
//!
//! Cost per frame: only the pad's image box is resampled (the rest of the frame is ground),
//! and only the last frame's box is reset to ground; the gain/noise pass is a vectorized
//! formula when the gain LUT is affine (the default); [`SyntheticCamera::render_with_pad_into`]
//! writes the frame straight into the caller's buffer (the simulated world's frame ring). The
//! frames are the same bytes as resetting the whole frame and applying the LUT per pixel (test
//! `frames_are_the_full_reset_and_lut_path_s_bit_for_bit`). What is left is OpenCV's
//! `warp_perspective` of the box (≈ 18 % of a rendered landing's CPU time, against ≈ 37 % for
//! the detector): `cargo bench -p quadd-vision --bench vision -- render`.
//!
//! # Geometry
//!
//! A texel (u, v) (OpenCV pixel-centre convention) is the pad point north = n_max − (v + ½)·r,
//! east = e_min + (u + ½)·r, which sits at `p = R_ned_pad (north, east, 0)` in NED. It images at
//! `λ (x, y, 1)ᵀ = K R_cn (p − c)`, where (`R_nc`, `c`) is the camera pose from
//! [`crate::camera::Extrinsics::camera_pose_ned`]. Marker sizes and positions are snapped to the
//! texel grid (exact for the default layout at 1 mm). The horizon is not modelled: keep
//! tilt + half the field of view below 90°.

use nalgebra::{Matrix3, Vector3};
use opencv::core::{self as cvcore, Mat, Rect, Scalar, Size};
use opencv::prelude::*;
use opencv::{aruco, imgproc};
use serde::{Deserialize, Serialize};

use quadd_dynamics::sensors::Rng;
use quadd_dynamics::state::State;

use crate::camera::{CameraConfig, Extrinsics, Intrinsics};
use crate::error::{Result, VisionError};
use crate::pad::{PadConfig, PadPose};

/// Rendering options.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RenderConfig {
    /// Standard deviation of additive Gaussian pixel noise [DN, 8-bit levels]; 0 = none.
    pub noise_std_dn: f64,
    /// Gaussian blur σ \[px\]; 0 = none (kernel 2⌈3σ⌉ + 1).
    pub blur_sigma_px: f64,
    /// Exposure × analogue gain, multiplies scene radiance (1 = nominal).
    pub gain: f64,
    /// Black level added after the gain \[DN\].
    pub offset_dn: f64,
    /// Apply the intrinsics' lens distortion (ignored if all coefficients are 0).
    pub apply_distortion: bool,
    /// Grey level of the ground around the pad \[DN\].
    pub ground_dn: f64,
    /// Grey level of the white pad surface and marker cells \[DN\].
    pub white_dn: f64,
    /// Grey level of black marker cells \[DN\].
    pub black_dn: f64,
    /// Texel size of the pre-rendered pad \[m\].
    pub texture_resolution_m: f64,
    /// White quiet zone around the outermost markers \[m\].
    pub pad_margin_m: f64,
}

impl Default for RenderConfig {
    fn default() -> Self {
        Self {
            noise_std_dn: 2.0,
            blur_sigma_px: 0.0,
            gain: 1.0,
            offset_dn: 0.0,
            apply_distortion: true,
            ground_dn: 110.0,
            white_dn: 225.0,
            black_dn: 25.0,
            texture_resolution_m: 0.001,
            pad_margin_m: 0.06,
        }
    }
}

impl RenderConfig {
    /// Checks ranges.
    pub fn validate(&self) -> Result<()> {
        let bad = |what: &str| Err(VisionError::InvalidConfig(format!("render: {what}")));
        let all = [
            self.noise_std_dn,
            self.blur_sigma_px,
            self.gain,
            self.offset_dn,
            self.ground_dn,
            self.white_dn,
            self.black_dn,
            self.texture_resolution_m,
            self.pad_margin_m,
        ];
        if all.iter().any(|v| !v.is_finite()) {
            return bad("all values must be finite");
        }
        if self.noise_std_dn < 0.0 || self.noise_std_dn > 100.0 {
            return bad("noise_std_dn must be in [0, 100]");
        }
        if self.blur_sigma_px < 0.0 || self.blur_sigma_px > 20.0 {
            return bad("blur_sigma_px must be in [0, 20]");
        }
        if self.gain < 0.0 {
            return bad("gain must be non-negative");
        }
        if self.texture_resolution_m <= 0.0 {
            return bad("texture_resolution_m must be positive");
        }
        if self.pad_margin_m < 0.0 {
            return bad("pad_margin_m must be non-negative");
        }
        for v in [self.ground_dn, self.white_dn, self.black_dn] {
            if !(0.0..=255.0).contains(&v) {
                return bad("grey levels must be in [0, 255]");
            }
        }
        Ok(())
    }
}

/// The synthetic camera. Build once, then call [`SyntheticCamera::render`] per frame.
pub struct SyntheticCamera {
    intr: Intrinsics,
    extr: Extrinsics,
    pad: PadConfig,
    cfg: RenderConfig,
    /// Mip-map levels: texture and texel (u, v, 1) → pad (north, east, 1), texel size 2^L·r.
    levels: Vec<(Mat, Matrix3<f64>)>,
    /// Normalized undistorted coordinates of every output pixel (distortion mode), row-major.
    undist_norm: Vec<[f32; 2]>,
    map_x: Mat,
    map_y: Mat,
    warped: Mat,
    blurred: Mat,
    out: Mat,
    /// The part of `warped` (and `blurred`) that may differ from the ground colour: the pad's
    /// box of the last frame (grown by the blur kernel for `blurred`); the rest of both is
    /// ground already, so a frame resets only this.
    warped_dirty: Option<Rect>,
    blurred_dirty: Option<Rect>,
    noise: Vec<i16>,
    rng: Rng,
    frames: u64,
    /// Ids of pad markers covered (drawn as plain pad surface), see
    /// [`SyntheticCamera::set_hidden_markers`].
    hidden: Vec<i32>,
}

/// Fixed-point scale of the noise table and gain LUT (1/16 DN).
const FP: i32 = 16;

impl SyntheticCamera {
    /// A renderer for `camera` looking at `pad`, with `render` options and noise `seed`.
    pub fn new(
        camera: &CameraConfig,
        pad: &PadConfig,
        render: RenderConfig,
        seed: u64,
    ) -> Result<Self> {
        camera.validate()?;
        pad.validate()?;
        render.validate()?;
        let intr = camera.intrinsics;
        let levels = build_texture(pad, &render, &[])?;
        let (w, h) = (intr.width, intr.height);
        let use_dist = render.apply_distortion && intr.has_distortion();
        let mut undist_norm = Vec::new();
        if use_dist {
            undist_norm.reserve((w * h) as usize);
            for v in 0..h {
                for u in 0..w {
                    let n =
                        intr.undistort_pixel(nalgebra::Vector2::new(f64::from(u), f64::from(v)));
                    undist_norm.push([n.x as f32, n.y as f32]);
                }
            }
        }
        let zeros = |t: i32| Mat::new_rows_cols_with_default(h, w, t, Scalar::all(0.0));
        let mut rng = Rng::stream(seed, 0xCA3E);
        // Twice the frame plus a little: each frame reads a contiguous window at a random offset.
        let npx = (w * h) as usize;
        let noise = if render.noise_std_dn > 0.0 {
            let len = 2 * npx + 4096;
            let s = render.noise_std_dn * f64::from(FP);
            (0..len)
                .map(|_| (rng.gaussian() * s).round().clamp(-30000.0, 30000.0) as i16)
                .collect()
        } else {
            Vec::new()
        };
        Ok(Self {
            intr,
            extr: camera.extrinsics(),
            pad: pad.clone(),
            cfg: render,
            levels,
            undist_norm,
            map_x: if use_dist {
                zeros(cvcore::CV_32FC1)?
            } else {
                Mat::default()
            },
            map_y: if use_dist {
                zeros(cvcore::CV_32FC1)?
            } else {
                Mat::default()
            },
            warped: zeros(cvcore::CV_8UC1)?,
            blurred: zeros(cvcore::CV_8UC1)?,
            out: zeros(cvcore::CV_8UC1)?,
            // Both start all zeros, not ground: reset whole on the first frame.
            warped_dirty: Some(Rect::new(0, 0, w, h)),
            blurred_dirty: Some(Rect::new(0, 0, w, h)),
            noise,
            rng,
            frames: 0,
            hidden: Vec::new(),
        })
    }

    /// Covers the pad markers with ids `ids` (partial occlusion: each is drawn as plain white
    /// pad surface, the pad's extent unchanged), replacing any earlier set; `&[]` shows all.
    /// An id that is not on the pad is an error and changes nothing.
    pub fn set_hidden_markers(&mut self, ids: &[i32]) -> Result<()> {
        if let Some(id) = ids.iter().find(|&&id| self.pad.marker(id).is_none()) {
            return Err(VisionError::InvalidConfig(format!(
                "render: hidden marker id {id} is not on the pad"
            )));
        }
        if ids != self.hidden.as_slice() {
            self.levels = build_texture(&self.pad, &self.cfg, ids)?;
            self.hidden = ids.to_vec();
        }
        Ok(())
    }

    /// Ids of the covered pad markers.
    pub fn hidden_markers(&self) -> &[i32] {
        &self.hidden
    }

    /// The pre-rendered pad texture (mip level 0, 8-bit gray; the top row is the pad's
    /// northern edge, columns run west to east).
    pub fn texture(&self) -> &Mat {
        &self.levels[0].0
    }

    /// The intrinsics used.
    pub fn intrinsics(&self) -> &Intrinsics {
        &self.intr
    }

    /// The pad rendered.
    pub fn pad(&self) -> &PadConfig {
        &self.pad
    }

    /// Frames rendered so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// The homography from texel coordinates to ideal (undistorted) image pixels for vehicle
    /// state `x`, or `None` if the camera is at or below the ground plane.
    pub fn homography(&self, x: &State) -> Option<Matrix3<f64>> {
        self.tex_to_normalized(x, 0).map(|h| self.intr.k() * h)
    }

    /// The mip level for state `x`: the finest whose texel is at least the ground footprint of a
    /// pixel on the optical axis.
    fn level_for(&self, x: &State) -> usize {
        let (r_nc, c) = self.extr.camera_pose_ned(x);
        let axis_down = r_nc[(2, 2)];
        let dist = -c.z / axis_down.max(0.05);
        let footprint = dist / self.intr.fx.max(self.intr.fy);
        let ratio = footprint / self.cfg.texture_resolution_m;
        if ratio <= 1.0 || !ratio.is_finite() {
            0
        } else {
            (ratio.log2().ceil() as usize).min(self.levels.len() - 1)
        }
    }

    fn tex_to_normalized(&self, x: &State, level: usize) -> Option<Matrix3<f64>> {
        let (r_nc, c) = self.extr.camera_pose_ned(x);
        if !(c.z < -1e-3) || !c.iter().all(|v| v.is_finite()) || !r_nc.iter().all(|v| v.is_finite())
        {
            return None;
        }
        let r_cn = r_nc.transpose();
        let r_np = self.pad.r_ned_pad();
        let mut m = Matrix3::zeros();
        m.set_column(0, &(r_cn * r_np.column(0)));
        m.set_column(1, &(r_cn * r_np.column(1)));
        m.set_column(2, &(-(r_cn * c)));
        Some(m * self.levels[level].1)
    }

    /// Renders the frame seen from vehicle state `x` (NED/FRD) with the pad at `pad` (its true
    /// pose at the frame's capture time): the scene is rendered from the vehicle's pose in the
    /// pad's frame ([`PadPose::vehicle_in_pad_frame`]), which images the pad exactly as the pad
    /// at `pad` images from `x`.
    pub fn render_with_pad(&mut self, x: &State, pad: &PadPose) -> Result<&Mat> {
        let rel = pad.vehicle_in_pad_frame(x);
        self.render(&rel)
    }

    /// [`SyntheticCamera::render_with_pad`] written into `out` (8-bit gray of the intrinsics'
    /// size, reallocated only if it is not), the same bytes without the copy out of the
    /// internal buffer. On an error `out` is left as it was.
    pub fn render_with_pad_into(&mut self, x: &State, pad: &PadPose, out: &mut Mat) -> Result<()> {
        let rel = pad.vehicle_in_pad_frame(x);
        let blurred = self.resample(&rel)?;
        let (w, h) = (self.intr.width, self.intr.height);
        if out.rows() != h || out.cols() != w || out.typ() != cvcore::CV_8UC1 {
            *out = Mat::new_rows_cols_with_default(h, w, cvcore::CV_8UC1, Scalar::all(0.0))?;
        }
        let lut = self.gain_lut();
        let n = out.total();
        let noise = match self.noise_offset(n) {
            Some(off) => &self.noise[off..off + n],
            None => &[],
        };
        let src: &Mat = if blurred { &self.blurred } else { &self.warped };
        apply_gain_and_noise(&lut, src.data_bytes()?, noise, out.data_bytes_mut()?);
        self.frames += 1;
        Ok(())
    }

    /// Renders the frame seen from vehicle state `x` (pinned order, NED/FRD) into the internal
    /// buffer and returns it (8-bit gray, intrinsics' size). Errors if the camera is not above
    /// the ground or the pose is not finite.
    pub fn render(&mut self, x: &State) -> Result<&Mat> {
        let blurred = self.resample(x)?;
        self.finish(blurred)
    }

    /// Resets `m`'s region `dirty` (if any) to the ground colour; afterwards all of `m` is.
    fn reset_to_ground(m: &mut Mat, dirty: &mut Option<Rect>, ground: Scalar) -> Result<()> {
        if let Some(r) = dirty.take() {
            let mut part = Mat::roi_mut(m, r)?;
            part.set_to_def(&ground)?;
        }
        Ok(())
    }

    /// The resampling (and blur) of a frame seen from `x` into `warped` (or `blurred`, then
    /// `true`): everything before gain and noise.
    fn resample(&mut self, x: &State) -> Result<bool> {
        if !x.iter().all(|v| v.is_finite()) {
            return Err(VisionError::NonFinite("render: vehicle state"));
        }
        let level = self.level_for(x);
        let h_norm = self.tex_to_normalized(x, level).ok_or_else(|| {
            VisionError::InvalidConfig("render: the camera must be above the ground (z < 0)".into())
        })?;
        let border = Scalar::all(self.cfg.ground_dn);
        // Only the pad's image needs resampling; the rest of the frame is uniform ground
        // (only last frame's pad box is reset: the rest still is).
        Self::reset_to_ground(&mut self.warped, &mut self.warped_dirty, border)?;
        let Some(roi) = self.pad_bbox(&h_norm, level) else {
            return Ok(false);
        };
        let roi_rect = Rect::new(roi.0, roi.1, roi.2 - roi.0, roi.3 - roi.1);
        self.warped_dirty = Some(roi_rect);
        let inv_norm = h_norm
            .try_inverse()
            .ok_or_else(|| VisionError::InvalidConfig("render: degenerate view".into()))?;
        if self.undist_norm.is_empty() {
            // ROI pixel (x', y') → image pixel (x' + x0, y' + y0) → normalized → texel.
            let k_inv = self
                .intr
                .k()
                .try_inverse()
                .unwrap_or_else(Matrix3::identity);
            let shift = Matrix3::new(
                1.0,
                0.0,
                f64::from(roi.0),
                0.0,
                1.0,
                f64::from(roi.1),
                0.0,
                0.0,
                1.0,
            );
            let inv = inv_norm * k_inv * shift;
            let m = Mat::from_slice_2d(&[
                [inv[(0, 0)], inv[(0, 1)], inv[(0, 2)]],
                [inv[(1, 0)], inv[(1, 1)], inv[(1, 2)]],
                [inv[(2, 0)], inv[(2, 1)], inv[(2, 2)]],
            ])?;
            let mut dst = Mat::roi_mut(&mut self.warped, roi_rect)?;
            imgproc::warp_perspective(
                &self.levels[level].0,
                &mut dst,
                &m,
                roi_rect.size(),
                imgproc::INTER_LINEAR | imgproc::WARP_INVERSE_MAP,
                cvcore::BORDER_CONSTANT,
                border,
            )?;
        } else {
            let g = inv_norm.map(|v| v as f32);
            let w = self.intr.width as usize;
            for v in roi.1..roi.3 {
                let row0 = v as usize * w;
                let mx = self.map_x.at_row_mut::<f32>(v)?;
                let my = self.map_y.at_row_mut::<f32>(v)?;
                for u in roi.0 as usize..roi.2 as usize {
                    let [a, b] = self.undist_norm[row0 + u];
                    let wq = g[(2, 0)] * a + g[(2, 1)] * b + g[(2, 2)];
                    if wq > 1e-9 {
                        let iw = 1.0 / wq;
                        mx[u] = (g[(0, 0)] * a + g[(0, 1)] * b + g[(0, 2)]) * iw;
                        my[u] = (g[(1, 0)] * a + g[(1, 1)] * b + g[(1, 2)]) * iw;
                    } else {
                        // Beyond the horizon: outside the texture → ground colour.
                        mx[u] = -1e6;
                        my[u] = -1e6;
                    }
                }
            }
            let map_x = Mat::roi(&self.map_x, roi_rect)?;
            let map_y = Mat::roi(&self.map_y, roi_rect)?;
            let mut dst = Mat::roi_mut(&mut self.warped, roi_rect)?;
            imgproc::remap(
                &self.levels[level].0,
                &mut dst,
                &map_x,
                &map_y,
                imgproc::INTER_LINEAR,
                cvcore::BORDER_CONSTANT,
                border,
            )?;
        }
        if self.cfg.blur_sigma_px > 0.0 {
            let k = 2 * (3.0 * self.cfg.blur_sigma_px).ceil() as i32 + 1;
            // Blur the pad's box grown by the kernel radius; outside it the frame is uniform.
            let r = k / 2 + 1;
            let x0 = (roi.0 - r).max(0);
            let y0 = (roi.1 - r).max(0);
            let x1 = (roi.2 + r).min(self.intr.width);
            let y1 = (roi.3 + r).min(self.intr.height);
            let grown = Rect::new(x0, y0, x1 - x0, y1 - y0);
            Self::reset_to_ground(&mut self.blurred, &mut self.blurred_dirty, border)?;
            self.blurred_dirty = Some(grown);
            let src = Mat::roi(&self.warped, grown)?;
            let mut dst = Mat::roi_mut(&mut self.blurred, grown)?;
            imgproc::gaussian_blur(
                &src,
                &mut dst,
                Size::new(k, k),
                self.cfg.blur_sigma_px,
                self.cfg.blur_sigma_px,
                cvcore::BORDER_REPLICATE,
            )?;
            return Ok(true);
        }
        Ok(false)
    }

    /// Bounding box [x0, y0, x1, y1) (pixels) of the pad texture's image, from 16 samples per
    /// edge plus a 3 px margin; the whole frame if part of the pad is behind the camera, `None`
    /// if it is entirely outside the frame.
    fn pad_bbox(&self, h_norm: &Matrix3<f64>, level: usize) -> Option<(i32, i32, i32, i32)> {
        const N: usize = 16;
        let tex = &self.levels[level].0;
        let (tw, th) = (f64::from(tex.cols()) - 0.5, f64::from(tex.rows()) - 0.5);
        let (w, h) = (self.intr.width, self.intr.height);
        let full = Some((0, 0, w, h));
        let distort = !self.undist_norm.is_empty();
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for e in 0..4 {
            for i in 0..N {
                let s = i as f64 / N as f64;
                let (u, v) = match e {
                    0 => (-0.5 + s * (tw + 0.5), -0.5),
                    1 => (tw, -0.5 + s * (th + 0.5)),
                    2 => (tw - s * (tw + 0.5), th),
                    _ => (-0.5, th - s * (th + 0.5)),
                };
                let p = h_norm * Vector3::new(u, v, 1.0);
                if !(p.z > 1e-9) {
                    return full;
                }
                let n = nalgebra::Vector2::new(p.x / p.z, p.y / p.z);
                // Far outside the field of view the distortion polynomial is meaningless.
                if n.norm() > 3.0 {
                    return full;
                }
                let d = if distort {
                    self.intr.distort_normalized(n)
                } else {
                    n
                };
                let (px, py) = (
                    self.intr.fx * d.x + self.intr.cx,
                    self.intr.fy * d.y + self.intr.cy,
                );
                x0 = x0.min(px);
                y0 = y0.min(py);
                x1 = x1.max(px);
                y1 = y1.max(py);
            }
        }
        let m = 3.0;
        let bx0 = ((x0 - m).floor().max(0.0)) as i32;
        let by0 = ((y0 - m).floor().max(0.0)) as i32;
        let bx1 = ((x1 + m).ceil().min(f64::from(w))) as i32;
        let by1 = ((y1 + m).ceil().min(f64::from(h))) as i32;
        if bx1 <= bx0 || by1 <= by0 {
            return None;
        }
        Some((bx0, by0, bx1, by1))
    }

    /// Gain and offset as a LUT in 1/16 DN ([`FP`]).
    fn gain_lut(&self) -> [i32; 256] {
        let mut lut = [0i32; 256];
        for (i, l) in lut.iter_mut().enumerate() {
            *l = ((self.cfg.gain * i as f64 + self.cfg.offset_dn) * f64::from(FP))
                .round()
                .clamp(-1e6, 1e6) as i32;
        }
        lut
    }

    /// Where this frame's window of `n` pixels starts in the noise table (one draw of the
    /// frame's random offset); `None` without noise (no draw).
    fn noise_offset(&mut self, n: usize) -> Option<usize> {
        if self.noise.is_empty() {
            return None;
        }
        let span = self.noise.len() - n;
        Some((self.rng.next_u64() % span as u64) as usize)
    }

    /// Gain/offset, noise, rounding and saturation of the resampled (or blurred) buffer into
    /// the output.
    fn finish(&mut self, blurred: bool) -> Result<&Mat> {
        let lut = self.gain_lut();
        let n = self.out.total();
        let noise = match self.noise_offset(n) {
            Some(off) => &self.noise[off..off + n],
            None => &[],
        };
        let src: &Mat = if blurred { &self.blurred } else { &self.warped };
        apply_gain_and_noise(&lut, src.data_bytes()?, noise, self.out.data_bytes_mut()?);
        self.frames += 1;
        Ok(&self.out)
    }

    /// Where the centre of pad marker `id` images for state `x` (distorted pixel coordinates),
    /// or `None` if the id is not on the pad or the point is behind the camera.
    pub fn project_marker_center(&self, x: &State, id: i32) -> Option<nalgebra::Vector2<f64>> {
        let m = self.pad.marker(id)?;
        let (r_nc, c) = self.extr.camera_pose_ned(x);
        let p_cam = r_nc.transpose() * (self.pad.marker_center_ned(m) - c);
        self.intr.project(&p_cam)
    }
}

/// `out[i] = clamp(round((lut[input[i]] + noise[i]) / FP), 0, 255)` (`noise` empty: zero), in
/// 1/[`FP`] DN fixed point with round-half-up, as a sensor quantizes. When the LUT is affine
/// in whole 1/FP steps (`lut[i] = a·i + b`: the default gain 1 and offset 0, and any integer
/// gain and 1/16-DN offset), it is applied as that formula, which vectorizes; the bytes are
/// the same (test `gain_and_noise_fast_path_is_the_lut_s`).
fn apply_gain_and_noise(lut: &[i32; 256], input: &[u8], noise: &[i16], out: &mut [u8]) {
    // Floor division by FP = 16 is an arithmetic shift (`div_euclid` for a positive divisor).
    const SHIFT: u32 = FP.trailing_zeros();
    const _: () = assert!(FP == 1 << SHIFT);
    let (a, b) = (lut[1] - lut[0], lut[0]);
    let affine = (0..256).all(|i| lut[i] == a * i as i32 + b);
    let q = |v: i32| (v >> SHIFT).clamp(0, 255) as u8;
    match (affine, noise.is_empty()) {
        (true, true) => {
            for (o, &i) in out.iter_mut().zip(input) {
                *o = q(a * i32::from(i) + b + FP / 2);
            }
        }
        (true, false) => {
            for ((o, &i), &n) in out.iter_mut().zip(input).zip(noise) {
                *o = q(a * i32::from(i) + b + i32::from(n) + FP / 2);
            }
        }
        (false, true) => {
            for (o, &i) in out.iter_mut().zip(input) {
                *o = q(lut[usize::from(i)] + FP / 2);
            }
        }
        (false, false) => {
            for ((o, &i), &n) in out.iter_mut().zip(input).zip(noise) {
                *o = q(lut[usize::from(i)] + i32::from(n) + FP / 2);
            }
        }
    }
}

/// Mip levels built (texel sizes r, 2r, …, 32r).
const MIP_LEVELS: usize = 6;

/// Draws the pad texture and its mip pyramid, each with its texel → pad (north, east) map. The
/// markers with ids in `hidden` are left out (white pad surface); the extent is the full pad's.
fn build_texture(
    pad: &PadConfig,
    cfg: &RenderConfig,
    hidden: &[i32],
) -> Result<Vec<(Mat, Matrix3<f64>)>> {
    let r = cfg.texture_resolution_m;
    let m = cfg.pad_margin_m;
    let (mut n_min, mut n_max, mut e_min, mut e_max) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for mk in &pad.markers {
        let h = 0.5 * mk.size_m;
        n_min = n_min.min(mk.center_north_m - h - m);
        n_max = n_max.max(mk.center_north_m + h + m);
        e_min = e_min.min(mk.center_east_m - h - m);
        e_max = e_max.max(mk.center_east_m + h + m);
    }
    // Snap the extents to the texel grid (rounding off float noise first), and make the size a
    // multiple of the coarsest level's texel.
    let snap = |v: f64, f: fn(f64) -> f64| f((v / r * 1e6).round() / 1e6) * r;
    n_max = snap(n_max, f64::ceil);
    e_min = snap(e_min, f64::floor);
    let block = 1i32 << (MIP_LEVELS - 1);
    let round_up = |n: i32| (n + block - 1) / block * block;
    let cols = round_up((((e_max - e_min) / r * 1e6).round() / 1e6).ceil() as i32);
    let rows = round_up((((n_max - n_min) / r * 1e6).round() / 1e6).ceil() as i32);
    if cols <= 0 || rows <= 0 || i64::from(cols) * i64::from(rows) > 64_000_000 {
        return Err(VisionError::InvalidConfig(format!(
            "render: pad texture of {cols}x{rows} texels (reduce the pad or coarsen texture_resolution_m)"
        )));
    }
    let dict = pad.dictionary()?;
    let mut tex = Mat::new_rows_cols_with_default(rows, cols, cvcore::CV_8UC1, Scalar::all(255.0))?;
    for mk in &pad.markers {
        let side = (mk.size_m / r).round() as i32;
        let min_side = dict.marker_size() + 2;
        if side < min_side {
            return Err(VisionError::InvalidConfig(format!(
                "render: marker {} is {side} texels wide, needs at least {min_side}",
                mk.id
            )));
        }
        if hidden.contains(&mk.id) {
            continue;
        }
        let col0 = ((mk.center_east_m - 0.5 * mk.size_m - e_min) / r).round() as i32;
        let row0 = ((n_max - (mk.center_north_m + 0.5 * mk.size_m)) / r).round() as i32;
        let mut img = Mat::default();
        aruco::draw_marker(&dict, mk.id, side, &mut img, 1)?;
        let mut dst = Mat::roi_mut(&mut tex, Rect::new(col0, row0, side, side))?;
        img.copy_to(&mut dst)?;
    }
    // Map 0 → black_dn, 255 → white_dn.
    let mut scaled = Mat::default();
    tex.convert_to(
        &mut scaled,
        cvcore::CV_8U,
        (cfg.white_dn - cfg.black_dn) / 255.0,
        cfg.black_dn,
    )?;
    let tex_to_pad = Matrix3::new(
        0.0,
        -r,
        n_max - 0.5 * r,
        r,
        0.0,
        e_min + 0.5 * r,
        0.0,
        0.0,
        1.0,
    );
    let mut levels = vec![(scaled, tex_to_pad)];
    for l in 1..MIP_LEVELS {
        let (prev, _) = &levels[l - 1];
        let mut next = Mat::default();
        imgproc::resize(
            prev,
            &mut next,
            Size::new(prev.cols() / 2, prev.rows() / 2),
            0.0,
            0.0,
            imgproc::INTER_AREA,
        )?;
        // Texel u of level l covers base texels s·u … s·u + s − 1: base coordinate s·u + (s − 1)/2.
        let s = f64::from(1u32 << l);
        let to_base = Matrix3::new(
            s,
            0.0,
            0.5 * (s - 1.0),
            0.0,
            s,
            0.5 * (s - 1.0),
            0.0,
            0.0,
            1.0,
        );
        levels.push((next, tex_to_pad * to_base));
    }
    Ok(levels)
}

#[cfg(test)]
mod tests {
    use super::*;
    use quadd_dynamics::state;

    fn hover(z: f64) -> State {
        let mut x = State::zeros();
        x[state::Z] = z;
        x
    }

    #[test]
    fn rendering_is_deterministic_per_seed() {
        let cam = CameraConfig::default();
        let pad = PadConfig::default();
        let mut a = SyntheticCamera::new(&cam, &pad, RenderConfig::default(), 5).expect("a");
        let mut b = SyntheticCamera::new(&cam, &pad, RenderConfig::default(), 5).expect("b");
        let mut c = SyntheticCamera::new(&cam, &pad, RenderConfig::default(), 6).expect("c");
        let x = hover(-1.5);
        for _ in 0..3 {
            let fa = a
                .render(&x)
                .expect("render")
                .data_bytes()
                .expect("bytes")
                .to_vec();
            let fb = b
                .render(&x)
                .expect("render")
                .data_bytes()
                .expect("bytes")
                .to_vec();
            let fc = c
                .render(&x)
                .expect("render")
                .data_bytes()
                .expect("bytes")
                .to_vec();
            assert_eq!(fa, fb);
            assert_ne!(fa, fc);
        }
    }

    #[test]
    fn marker_centre_lands_where_projected() {
        // Noise-free render: the small marker (id 1, at the origin) is a dark-bordered square
        // whose centroid of dark pixels must sit at the projected centre.
        let cam = CameraConfig::default();
        let pad = PadConfig::single(1, 0.2);
        let cfg = RenderConfig {
            noise_std_dn: 0.0,
            ..RenderConfig::default()
        };
        let mut r = SyntheticCamera::new(&cam, &pad, cfg, 1).expect("renderer");
        let mut x = hover(-1.0);
        x[state::X] = 0.1; // vehicle 10 cm north of the pad: pad appears below image centre.
        let uv = r.project_marker_center(&x, 1).expect("visible");
        assert!(uv.y > cam.intrinsics.cy + 40.0, "{uv}");
        let img = r.render(&x).expect("render");
        // The camera sits 5 cm below the body origin, 0.95 m above the pad: the 0.2 m marker
        // spans 0.2 · 525 / 0.95 ≈ 110.5 px; its dark border ring is symmetric, so the bounding
        // box of dark pixels is centred on the marker centre.
        let (mut umin, mut umax, mut vmin, mut vmax) = (i32::MAX, i32::MIN, i32::MAX, i32::MIN);
        for v in 0..img.rows() {
            for u in 0..img.cols() {
                if *img.at_2d::<u8>(v, u).expect("px") < 60 {
                    umin = umin.min(u);
                    umax = umax.max(u);
                    vmin = vmin.min(v);
                    vmax = vmax.max(v);
                }
            }
        }
        let cu = 0.5 * f64::from(umin + umax);
        let cv = 0.5 * f64::from(vmin + vmax);
        assert!(
            (cu - uv.x).abs() < 1.0 && (cv - uv.y).abs() < 1.0,
            "{cu},{cv} vs {uv}"
        );
        let width = f64::from(umax - umin + 1);
        assert!((width - 0.2 * 525.0 / 0.95).abs() < 1.5, "width {width}");
    }

    #[test]
    fn pad_box_rendering_matches_a_full_frame_warp() {
        let cam = CameraConfig::default();
        let pad = PadConfig::default();
        let cfg = RenderConfig {
            noise_std_dn: 0.0,
            ..RenderConfig::default()
        };
        let mut r = SyntheticCamera::new(&cam, &pad, cfg, 1).expect("renderer");
        for (h, phi, psi, n) in [
            (0.4, 0.1, 0.3, 0.05),
            (1.5, -0.2, 1.2, -0.2),
            (3.0, 0.3, -0.5, 0.4),
        ] {
            let mut x = hover(-h);
            x[state::PHI] = phi;
            x[state::PSI] = psi;
            x[state::X] = n;
            let level = r.level_for(&x);
            let hn = r.tex_to_normalized(&x, level).expect("above ground");
            let inv = (r.intr.k() * hn).try_inverse().expect("invertible");
            let m = Mat::from_slice_2d(&[
                [inv[(0, 0)], inv[(0, 1)], inv[(0, 2)]],
                [inv[(1, 0)], inv[(1, 1)], inv[(1, 2)]],
                [inv[(2, 0)], inv[(2, 1)], inv[(2, 2)]],
            ])
            .expect("mat");
            let mut full = Mat::default();
            imgproc::warp_perspective(
                &r.levels[level].0,
                &mut full,
                &m,
                Size::new(640, 480),
                imgproc::INTER_LINEAR | imgproc::WARP_INVERSE_MAP,
                cvcore::BORDER_CONSTANT,
                Scalar::all(cfg.ground_dn),
            )
            .expect("warp");
            let img = r.render(&x).expect("render");
            let a = img.data_bytes().expect("bytes");
            let b = full.data_bytes().expect("bytes");
            let max = a
                .iter()
                .zip(b)
                .map(|(p, q)| (i32::from(*p) - i32::from(*q)).abs())
                .max()
                .unwrap_or(0);
            let differing = a.iter().zip(b).filter(|(p, q)| p != q).count();
            assert!(
                max <= 3 && differing < a.len() / 200,
                "h={h}: max diff {max}, {differing} px differ"
            );
        }
    }

    /// The gain/noise pass as it was written before the affine fast path: the LUT per pixel.
    fn finish_by_lut(cfg: &RenderConfig, input: &[u8], noise: &[i16]) -> Vec<u8> {
        let mut lut = [0i32; 256];
        for (i, l) in lut.iter_mut().enumerate() {
            *l = ((cfg.gain * i as f64 + cfg.offset_dn) * f64::from(FP))
                .round()
                .clamp(-1e6, 1e6) as i32;
        }
        if noise.is_empty() {
            input
                .iter()
                .map(|&i| ((lut[usize::from(i)] + FP / 2) / FP).clamp(0, 255) as u8)
                .collect()
        } else {
            input
                .iter()
                .zip(noise)
                .map(|(&i, &n)| {
                    let v = lut[usize::from(i)] + i32::from(n) + FP / 2;
                    (v.div_euclid(FP)).clamp(0, 255) as u8
                })
                .collect()
        }
    }

    /// A descent over a pad that moves and turns, with attitude, leaving the frame and coming
    /// back: the poses of a landing and its hard cases.
    fn descent() -> Vec<(State, PadPose)> {
        (0..60)
            .map(|k| {
                let s = f64::from(k) / 59.0;
                let mut x = hover(-(3.2 - 2.95 * s));
                x[state::X] = 0.4 * (7.0 * s).sin();
                x[state::Y] = if (20..24).contains(&k) { 9.0 } else { -0.3 * s };
                x[state::PHI] = 0.15 * (11.0 * s).cos();
                x[state::THETA] = -0.1 * (5.0 * s).sin();
                x[state::PSI] = 2.0 * s;
                let pad = PadPose {
                    north_m: 0.05 * s,
                    east_m: -0.02 * s,
                    yaw_rad: 0.3 * s,
                };
                (x, pad)
            })
            .collect()
    }

    #[test]
    fn frames_are_the_full_reset_and_lut_path_s_bit_for_bit() {
        // GIVEN the default camera (and one with lens distortion), renderers with noise, blur,
        // a non-affine gain and offset, and none of them
        let mut dist_cam = CameraConfig::default();
        dist_cam.intrinsics.distortion = [-0.12, 0.05, 0.001, -0.002, 0.0];
        let configs = [
            RenderConfig::default(),
            RenderConfig {
                blur_sigma_px: 1.3,
                ..RenderConfig::default()
            },
            RenderConfig {
                gain: 1.37,
                offset_dn: -4.3,
                ..RenderConfig::default()
            },
            RenderConfig {
                noise_std_dn: 0.0,
                gain: 2.0,
                offset_dn: 0.5,
                ..RenderConfig::default()
            },
            RenderConfig {
                noise_std_dn: 0.0,
                gain: 0.8,
                ..RenderConfig::default()
            },
        ];
        let pad = PadConfig::default();
        let mut frames = 0;
        for cam in [CameraConfig::default(), dist_cam] {
            for cfg in configs {
                let mut fast = SyntheticCamera::new(&cam, &pad, cfg, 9).expect("renderer");
                let mut into = SyntheticCamera::new(&cam, &pad, cfg, 9).expect("renderer");
                let mut reference = SyntheticCamera::new(&cam, &pad, cfg, 9).expect("renderer");
                let mut out = Mat::default();
                let full = Rect::new(0, 0, cam.intrinsics.width, cam.intrinsics.height);
                for (x, pad_pose) in descent() {
                    // WHEN one renders with the last box reset and the fast gain pass, one
                    // into a caller's buffer, and the reference resets the whole frame (as
                    // every frame did before) and applies the LUT per pixel
                    let a = fast
                        .render_with_pad(&x, &pad_pose)
                        .expect("render")
                        .data_bytes()
                        .expect("bytes")
                        .to_vec();
                    into.render_with_pad_into(&x, &pad_pose, &mut out)
                        .expect("render into");
                    reference.warped_dirty = Some(full);
                    reference.blurred_dirty = Some(full);
                    let rel = pad_pose.vehicle_in_pad_frame(&x);
                    let blurred = reference.resample(&rel).expect("resample");
                    let n = reference.out.total();
                    let noise = match reference.noise_offset(n) {
                        Some(off) => &reference.noise[off..off + n],
                        None => &[],
                    };
                    let src = if blurred {
                        &reference.blurred
                    } else {
                        &reference.warped
                    };
                    let b = finish_by_lut(&cfg, src.data_bytes().expect("bytes"), noise);
                    // THEN the three frames are the same bytes
                    assert!(a == b, "{cfg:?} at {x:?}");
                    assert!(out.data_bytes().expect("bytes") == &a[..], "{cfg:?} into");
                    frames += 1;
                }
                assert_eq!(fast.frames(), into.frames());
            }
        }
        assert_eq!(frames, 2 * 5 * 60);
    }

    #[test]
    fn gain_and_noise_fast_path_is_the_lut_s() {
        let mut rng = Rng::stream(3, 1);
        let input: Vec<u8> = (0..4096).map(|k| (k % 256) as u8).collect();
        let noise: Vec<i16> = (0..4096)
            .map(|_| (rng.gaussian() * 300.0).round() as i16)
            .collect();
        for (gain, offset_dn) in [
            (1.0, 0.0),
            (2.0, 0.0),
            (1.0, -3.0),
            (3.0, 0.5),
            (0.0, 0.0),
            (1.0, -300.0),
            (0.5, 0.0),
            (1.1, 7.7),
            (40.0, 0.0),
            (1e5, 0.0),
        ] {
            let cfg = RenderConfig {
                gain,
                offset_dn,
                ..RenderConfig::default()
            };
            let mut lut = [0i32; 256];
            for (i, l) in lut.iter_mut().enumerate() {
                *l = ((gain * i as f64 + offset_dn) * f64::from(FP))
                    .round()
                    .clamp(-1e6, 1e6) as i32;
            }
            for noise in [&noise[..], &[]] {
                let mut out = vec![0u8; input.len()];
                apply_gain_and_noise(&lut, &input, noise, &mut out);
                assert_eq!(
                    out,
                    finish_by_lut(&cfg, &input, noise),
                    "{gain} {offset_dn}"
                );
            }
        }
    }

    #[test]
    fn noise_has_the_configured_std() {
        let cam = CameraConfig::default();
        let pad = PadConfig::default();
        let cfg = RenderConfig {
            noise_std_dn: 4.0,
            ..RenderConfig::default()
        };
        let mut r = SyntheticCamera::new(&cam, &pad, cfg, 2).expect("renderer");
        // High up and far off the pad: the frame is uniform ground.
        let mut x = hover(-2.0);
        x[state::X] = 50.0;
        let img = r.render(&x).expect("render");
        let px = img.data_bytes().expect("bytes");
        let n = px.len() as f64;
        let mean = px.iter().map(|&p| f64::from(p)).sum::<f64>() / n;
        let var = px
            .iter()
            .map(|&p| (f64::from(p) - mean).powi(2))
            .sum::<f64>()
            / n;
        assert!((mean - 110.0).abs() < 0.1, "mean {mean}");
        // Rounding to integers adds 1/12 DN² of variance.
        assert!(
            (var.sqrt() - (16.0f64 + 1.0 / 12.0).sqrt()).abs() < 0.1,
            "std {}",
            var.sqrt()
        );
    }

    #[test]
    fn below_ground_and_nan_poses_are_errors() {
        let mut r = SyntheticCamera::new(
            &CameraConfig::default(),
            &PadConfig::default(),
            RenderConfig::default(),
            1,
        )
        .expect("renderer");
        assert!(r.render(&hover(0.5)).is_err());
        let mut x = hover(-1.0);
        x[state::PHI] = f64::NAN;
        assert!(matches!(r.render(&x), Err(VisionError::NonFinite(_))));
    }
}
