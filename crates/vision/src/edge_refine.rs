//! Sub-pixel marker corners from the marker's four outer border edges (the refinement that
//! makes AprilTag's corners accurate, E. Olson, "AprilTag: A robust and flexible visual
//! fiducial system", ICRA 2011, §III-B; J. Wang and E. Olson, "AprilTag 2", IROS 2016,
//! "edge refinement"), in the image around a marker ArUco has found.
//!
//! A marker is a black square on a white ground, so each side of its quad is a straight
//! dark-to-light step edge in the undistorted image (a pinhole maps lines to lines). The edge is
//! located, at samples along each side, as the centroid (first moment) of the intensity
//! gradient along the side's outward normal — for a step edge seen through any symmetric
//! point-spread function (pixel area, defocus, a centred motion streak, JPEG's ringing on
//! average) the gradient profile is symmetric about the edge, so its centroid is the edge,
//! without a blur model; and the first moment of a profile interpolated linearly between
//! area-sampled pixels is the edge at any sub-pixel phase. A line is
//! fitted to each side's edge points (total least squares) and the corners are the
//! intersections of adjacent lines. The window along the normal is re-centred on the fitted
//! lines and the fit repeated ([`PASSES`]), which removes the pull of an off-centre window
//! towards the initial (contour) corners.
//!
//! A corner-window method (`cornerSubPix`) sees the corner's rounding by the blur instead,
//! which pulls the corner inside the marker by a fraction of the blur radius: a range bias that
//! grows with blur. Edge points are taken away from the corners (where the adjacent side's
//! transition would enter the profile), so the corners here are extrapolated from the straight
//! parts of the sides only.
//!
//! # Conventions
//!
//! Pixel centres are at integer coordinates (OpenCV's convention): pixel (i, j) covers
//! [i − ½, i + ½] × [j − ½, j + ½], and the image between centres is interpolated bilinearly.
//! With lens distortion, sides are straight in *ideal* pixel coordinates
//! (`K · undistort(uv)`), so the samples are placed and the lines fitted there; the image is
//! sampled at the distorted positions, and the corners are distorted back.

use nalgebra::{Matrix2, Vector2};
use opencv::core::{self as cvcore, Mat};
use opencv::prelude::*;

use crate::camera::Intrinsics;

/// Refinement passes: each re-centres the normal windows on the last pass's lines.
pub const PASSES: usize = 3;

/// Step of the intensity profile along the normal \[px\].
const PROFILE_STEP_PX: f64 = 0.25;

/// Edge samples per side, at most (the fit's noise falls as 1/√n; more costs time only).
const MAX_SAMPLES_PER_SIDE: usize = 40;

/// Fewest edge points a side's line is fitted to.
const MIN_POINTS_PER_SIDE: usize = 4;

/// Smallest accepted dark-to-light step across an edge sample's window \[grey levels\]: below
/// it the sample sees no edge (an occlusion, a glare spot) and is dropped.
const MIN_STEP_DN: f64 = 8.0;

/// A borrowed 8-bit single-channel image: rows of `width` bytes, `stride` bytes apart.
struct Gray<'a> {
    data: &'a [u8],
    width: usize,
    height: usize,
    stride: usize,
}

impl<'a> Gray<'a> {
    fn new(img: &'a Mat) -> Option<Self> {
        if img.typ() != cvcore::CV_8UC1 || !img.is_continuous() {
            return None;
        }
        let data = img.data_bytes().ok()?;
        let width = usize::try_from(img.cols()).ok()?;
        let height = usize::try_from(img.rows()).ok()?;
        (data.len() >= width * height).then_some(Self {
            data,
            width,
            height,
            stride: width,
        })
    }

    /// Bilinear interpolation at (x, y) \[px, pixel centres at integers\]; `None` outside the
    /// centres' hull.
    fn sample(&self, x: f64, y: f64) -> Option<f64> {
        if !(x >= 0.0 && y >= 0.0) {
            return None;
        }
        let (x0, y0) = (x.floor(), y.floor());
        let (i, j) = (x0 as usize, y0 as usize);
        if i + 1 >= self.width || j + 1 >= self.height {
            return None;
        }
        let (fx, fy) = (x - x0, y - y0);
        let o = j * self.stride + i;
        let p = |k: usize| f64::from(self.data[k]);
        let top = p(o) + fx * (p(o + 1) - p(o));
        let bottom = p(o + self.stride) + fx * (p(o + self.stride + 1) - p(o + self.stride));
        Some(top + fy * (bottom - top))
    }
}

/// Pixel ↔ ideal (undistorted) pixel coordinates for one camera.
struct Lens<'a> {
    intr: &'a Intrinsics,
    distorted: bool,
}

impl Lens<'_> {
    /// Ideal pixel `K · undistort(uv)` of image pixel `uv` \[px\].
    fn ideal(&self, uv: Vector2<f64>) -> Vector2<f64> {
        if !self.distorted {
            return uv;
        }
        let n = self.intr.undistort_pixel(uv);
        Vector2::new(
            self.intr.fx * n.x + self.intr.cx,
            self.intr.fy * n.y + self.intr.cy,
        )
    }

    /// Image pixel of ideal pixel `q` \[px\] (the inverse of [`Self::ideal`]).
    fn image(&self, q: Vector2<f64>) -> Vector2<f64> {
        if !self.distorted {
            return q;
        }
        let n = Vector2::new(
            (q.x - self.intr.cx) / self.intr.fx,
            (q.y - self.intr.cy) / self.intr.fy,
        );
        let d = self.intr.distort_normalized(n);
        Vector2::new(
            self.intr.fx * d.x + self.intr.cx,
            self.intr.fy * d.y + self.intr.cy,
        )
    }
}

/// A line through `point` along unit `dir` (ideal pixel coordinates).
#[derive(Debug, Clone, Copy)]
struct Line {
    point: Vector2<f64>,
    dir: Vector2<f64>,
}

impl Line {
    /// Total-least-squares line through `pts` (the principal axis of their scatter).
    fn fit(pts: &[Vector2<f64>]) -> Option<Self> {
        if pts.len() < 2 {
            return None;
        }
        let n = pts.len() as f64;
        let mean = pts.iter().sum::<Vector2<f64>>() / n;
        let mut c = Matrix2::zeros();
        for p in pts {
            let d = p - mean;
            c += d * d.transpose();
        }
        // Larger eigenvector of the symmetric 2×2 scatter, in closed form.
        let (a, b, d) = (c[(0, 0)], c[(0, 1)], c[(1, 1)]);
        let angle = 0.5 * (2.0 * b).atan2(a - d);
        let dir = Vector2::new(angle.cos(), angle.sin());
        dir.iter()
            .all(|v| v.is_finite())
            .then_some(Self { point: mean, dir })
    }

    /// Intersection with `other`, `None` when (nearly) parallel.
    fn intersect(&self, other: &Self) -> Option<Vector2<f64>> {
        let cross = self.dir.x * other.dir.y - self.dir.y * other.dir.x;
        if cross.abs() < 1e-6 {
            return None;
        }
        let w = other.point - self.point;
        let s = (w.x * other.dir.y - w.y * other.dir.x) / cross;
        Some(self.point + s * self.dir)
    }
}

/// Reusable buffers of [`EdgeRefiner::refine`], so a frame allocates nothing once grown.
#[derive(Debug, Default)]
pub struct EdgeRefiner {
    points: Vec<Vector2<f64>>,
    profile: Vec<f64>,
}

impl EdgeRefiner {
    /// A refiner with empty buffers.
    pub fn new() -> Self {
        Self::default()
    }

    /// Corners of the marker whose approximate corners are `corners` \[px, image coordinates,
    /// ArUco order: the quad's vertices in turn\], refined on its four outer border edges in
    /// `img` (8-bit gray, continuous, the full frame `intr` describes). `cell_px` is the
    /// marker's cell (bit) size in the image \[px\]: the normal window's half-width is 0.45 of
    /// it (1.5..=4 px), so it never reaches the border's inner edge one cell in.
    ///
    /// `None` when the image cannot be read, a side has too few edge samples (low contrast,
    /// the image border) or the refined corners moved further than the window from `corners`
    /// (the fit went astray); the caller then keeps its corners.
    pub fn refine(
        &mut self,
        img: &Mat,
        intr: &Intrinsics,
        corners: &[Vector2<f64>; 4],
        cell_px: f64,
    ) -> Option<[Vector2<f64>; 4]> {
        let gray = Gray::new(img)?;
        let lens = Lens {
            intr,
            distorted: intr.has_distortion(),
        };
        let half = (0.45 * cell_px).clamp(1.5, 4.0);
        let start = corners.map(|c| lens.ideal(c));
        // Orientation: the outward normal of side a → b is (d.y, −d.x) for a quad whose
        // shoelace sum is positive (clockwise on screen, image y down), else the opposite.
        let shoelace: f64 = (0..4)
            .map(|k| {
                let (a, b) = (start[k], start[(k + 1) % 4]);
                a.x * b.y - b.x * a.y
            })
            .sum();
        let outward = if shoelace > 0.0 { 1.0 } else { -1.0 };
        let mut q = start;
        for _ in 0..PASSES {
            let mut lines = [Line {
                point: Vector2::zeros(),
                dir: Vector2::zeros(),
            }; 4];
            for (k, line) in lines.iter_mut().enumerate() {
                *line = self.fit_side(&gray, &lens, q[k], q[(k + 1) % 4], outward, half)?;
            }
            for k in 0..4 {
                q[k] = lines[(k + 3) % 4].intersect(&lines[k])?;
            }
        }
        // A fit that wandered off (another edge captured the windows) is not a refinement.
        let limit = half + 1.0;
        if q.iter()
            .zip(&start)
            .any(|(a, b)| !((a - b).norm() <= limit))
        {
            return None;
        }
        Some(q.map(|c| lens.image(c)))
    }

    /// The line of the edge near side `a` → `b` (ideal pixels), from edge samples along it.
    fn fit_side(
        &mut self,
        gray: &Gray<'_>,
        lens: &Lens<'_>,
        a: Vector2<f64>,
        b: Vector2<f64>,
        outward: f64,
        half: f64,
    ) -> Option<Line> {
        let len = (b - a).norm();
        let d = (b - a) / len;
        let n = outward * Vector2::new(d.y, -d.x);
        // Keep the samples clear of the corners, where the adjacent side's transition (its
        // blur and the window) would enter the profile.
        let end_gap = half + 2.0;
        let usable = len - 2.0 * end_gap;
        if !(usable > 2.0) {
            return None;
        }
        let count = (usable as usize).clamp(MIN_POINTS_PER_SIDE, MAX_SAMPLES_PER_SIDE);
        // Profile positions s_j = −(half + ½) + j·step, j = 0..m; the gradient at s is
        // I(s + ½) − I(s − ½) (outside minus inside: positive on the border's outer edge).
        let lag = (0.5 / PROFILE_STEP_PX).round() as usize;
        let m = ((2.0 * half + 1.0) / PROFILE_STEP_PX).round() as usize + 1;
        let s0 = -(half + 0.5);
        self.points.clear();
        for i in 0..count {
            let t = end_gap + usable * (i as f64 + 0.5) / count as f64;
            let p = a + t * d;
            // The normal in the image (distortion bends it slightly away from n).
            let pi = lens.image(p);
            let ni = lens.image(p + n) - pi;
            self.profile.clear();
            let mut inside = true;
            for j in 0..m {
                let s = s0 + j as f64 * PROFILE_STEP_PX;
                let Some(v) = gray.sample(pi.x + s * ni.x, pi.y + s * ni.y) else {
                    inside = false;
                    break;
                };
                self.profile.push(v);
            }
            if !inside {
                continue;
            }
            // First moment of the gradient: Σ g s / Σ g. Unweighted (not g², not clamped), so
            // the noise enters with mean zero, and for an area-sampled edge interpolated
            // linearly between pixel centres the moment is the edge whatever its sub-pixel
            // phase (a weight g² is pulled towards the nearest pixel centre).
            let (mut sg, mut sgs) = (0.0, 0.0);
            for j in lag..m - lag {
                let g = self.profile[j + lag] - self.profile[j - lag];
                sg += g;
                sgs += g * (s0 + j as f64 * PROFILE_STEP_PX);
            }
            // Σ g · step ≈ the step's height (the gradient over a 1 px base integrates to it).
            if !(sg * PROFILE_STEP_PX >= MIN_STEP_DN) {
                continue;
            }
            let offset = sgs / sg;
            if !(offset.abs() <= half) {
                continue;
            }
            self.points.push(p + offset * n);
        }
        if self.points.len() < MIN_POINTS_PER_SIDE {
            return None;
        }
        Line::fit(&self.points)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An image of a dark square with corners `quad` [px] on a light ground, each pixel the
    /// exact area fraction of the square over the pixel's footprint (16×16 sub-samples).
    fn area_sampled_square(w: i32, h: i32, quad: &[Vector2<f64>; 4], dark: f64, light: f64) -> Mat {
        let inside = |x: f64, y: f64| {
            (0..4).all(|k| {
                let (a, b) = (quad[k], quad[(k + 1) % 4]);
                (b.x - a.x) * (y - a.y) - (b.y - a.y) * (x - a.x) >= 0.0
            })
        };
        let mut m = Mat::new_rows_cols_with_default(h, w, cvcore::CV_8UC1, 0.into()).expect("mat");
        let n = 16;
        for j in 0..h {
            for i in 0..w {
                let mut c = 0;
                for a in 0..n {
                    for b in 0..n {
                        let x = f64::from(i) - 0.5 + (f64::from(a) + 0.5) / f64::from(n);
                        let y = f64::from(j) - 0.5 + (f64::from(b) + 0.5) / f64::from(n);
                        c += i32::from(inside(x, y));
                    }
                }
                let f = f64::from(c) / f64::from(n * n);
                *m.at_2d_mut::<u8>(j, i).expect("px") = (light + f * (dark - light)).round() as u8;
            }
        }
        m
    }

    #[test]
    fn corners_of_an_area_sampled_square_to_a_two_hundredth_of_a_pixel() {
        // GIVEN a rotated, perspective-skewed dark quad on a light ground, area-sampled with
        // the pixel-centre-at-integer convention, and corners 1 px off (as a contour gives)
        let quad = [
            Vector2::new(40.3, 30.7),
            Vector2::new(101.9, 36.2),
            Vector2::new(96.4, 95.1),
            Vector2::new(35.6, 89.8),
        ];
        let img = area_sampled_square(140, 130, &quad, 30.0, 210.0);
        let intr = Intrinsics {
            width: 140,
            height: 130,
            ..Intrinsics::default()
        };
        let off = [
            Vector2::new(0.8, 0.6),
            Vector2::new(-0.7, 0.9),
            Vector2::new(-0.9, -0.5),
            Vector2::new(0.6, -0.8),
        ];
        let start = [0, 1, 2, 3].map(|k| quad[k] + off[k]);
        // WHEN the corners are refined on the border edges
        let got = EdgeRefiner::new()
            .refine(&img, &intr, &start, 10.0)
            .expect("refined");
        // THEN they are the true corners within the 8-bit quantisation's effect
        for k in 0..4 {
            assert!(
                (got[k] - quad[k]).norm() < 0.005,
                "corner {k}: {:?} vs {:?}",
                got[k],
                quad[k]
            );
        }
    }

    #[test]
    fn blur_does_not_pull_the_corners_inside_as_it_pulls_corner_sub_pix() {
        // GIVEN an area-sampled square blurred with a Gaussian of σ 1.2 px (defocus), and the
        // true corners 1 px off
        let quad = [
            Vector2::new(50.2, 40.6),
            Vector2::new(90.7, 44.1),
            Vector2::new(87.3, 84.9),
            Vector2::new(46.8, 81.5),
        ];
        let sharp = area_sampled_square(140, 130, &quad, 30.0, 210.0);
        let mut img = Mat::default();
        opencv::imgproc::gaussian_blur(
            &sharp,
            &mut img,
            cvcore::Size::new(0, 0),
            1.2,
            1.2,
            cvcore::BORDER_REPLICATE,
        )
        .expect("blur");
        let intr = Intrinsics {
            width: 140,
            height: 130,
            ..Intrinsics::default()
        };
        let start = quad.map(|c| c + Vector2::new(0.7, -0.6));
        // WHEN refined on the border edges, and by `cornerSubPix` with a 5 px half-window
        let got = EdgeRefiner::new()
            .refine(&img, &intr, &start, 7.0)
            .expect("refined");
        let mut pts = cvcore::Vector::<cvcore::Point2f>::new();
        for c in &start {
            pts.push(cvcore::Point2f::new(c.x as f32, c.y as f32));
        }
        opencv::imgproc::corner_sub_pix(
            &img,
            &mut pts,
            cvcore::Size::new(5, 5),
            cvcore::Size::new(-1, -1),
            cvcore::TermCriteria::new(
                cvcore::TermCriteria_COUNT + cvcore::TermCriteria_EPS,
                30,
                0.01,
            )
            .expect("criteria"),
        )
        .expect("cornerSubPix");
        // THEN the edge corners stay within 0.01 px, while cornerSubPix's are pulled towards
        // the centre by more than 0.1 px (the range bias this module removes)
        let centre = quad.iter().sum::<Vector2<f64>>() / 4.0;
        for k in 0..4 {
            assert!(
                (got[k] - quad[k]).norm() < 0.01,
                "corner {k}: {:?} vs {:?}",
                got[k],
                quad[k]
            );
            let p = pts.get(k).expect("corner");
            let sub = Vector2::new(f64::from(p.x), f64::from(p.y));
            let inward = (quad[k] - centre).norm() - (sub - centre).norm();
            assert!(
                inward > 0.1,
                "cornerSubPix corner {k} only {inward} px inside"
            );
        }
    }

    #[test]
    fn a_flat_image_is_no_refinement() {
        let img =
            Mat::new_rows_cols_with_default(100, 100, cvcore::CV_8UC1, 128.into()).expect("mat");
        let intr = Intrinsics {
            width: 100,
            height: 100,
            ..Intrinsics::default()
        };
        let q = [
            Vector2::new(20.0, 20.0),
            Vector2::new(80.0, 20.0),
            Vector2::new(80.0, 80.0),
            Vector2::new(20.0, 80.0),
        ];
        assert!(EdgeRefiner::new().refine(&img, &intr, &q, 8.0).is_none());
    }
}
