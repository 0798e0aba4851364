//! Synthetic chessboard views for testing a calibration pipeline end to end: a white-margined
//! board texture warped through K [R | t] (the board plane Z = 0 in the camera's view), with
//! Gaussian pixel noise, from a fixed set of twelve poses that cover the field of view and tilt
//! the board up to 30° — the kind of set OpenCV's calibration tutorial asks for. The inner
//! corner (0, 0) is the board frame's origin, as [`crate::calibrate`] numbers the object points.

use nalgebra::{Matrix3, Rotation3, Vector3};
use opencv::core::{self as cvcore, Mat, Scalar, Size};
use opencv::imgproc;
use opencv::prelude::*;
use quadd_dynamics::sensors::Rng;

use crate::Result;
use crate::calibrate::Chessboard;
use crate::camera::Intrinsics;

/// Texture pixels per board square.
const SQUARE_PX: i32 = 40;
/// White margin around the board in the texture [px].
const MARGIN_PX: i32 = 40;
/// Gray level of the background outside the board.
const BACKGROUND_DN: f64 = 120.0;
/// 1σ pixel noise added to every view [DN].
const NOISE_DN: f64 = 1.5;

/// The twelve poses: rotation about x, y, z [deg] and board-centre position in the camera
/// frame (x right, y down, z along the axis) [m].
const POSES: [(f64, f64, f64, f64, f64, f64); 12] = [
    (0.0, 0.0, 0.0, 0.0, 0.0, 0.55),
    (25.0, 0.0, 5.0, -0.05, 0.03, 0.6),
    (-25.0, 0.0, -5.0, 0.06, -0.02, 0.6),
    (0.0, 25.0, 10.0, 0.04, 0.05, 0.65),
    (0.0, -25.0, -10.0, -0.05, -0.04, 0.65),
    (18.0, 18.0, 0.0, -0.08, 0.06, 0.7),
    (-18.0, 18.0, 20.0, 0.08, -0.06, 0.7),
    (18.0, -18.0, -20.0, 0.09, 0.07, 0.75),
    (-18.0, -18.0, 0.0, -0.09, -0.07, 0.75),
    (10.0, -5.0, 30.0, 0.0, 0.0, 0.5),
    (-30.0, 10.0, 0.0, 0.0, 0.05, 0.7),
    (5.0, 30.0, -15.0, 0.05, 0.0, 0.7),
];

/// A white-margined chessboard of (cols + 1) × (rows + 1) squares, 8-bit gray.
pub fn board_texture(b: &Chessboard) -> Result<Mat> {
    let w = (b.cols + 1) * SQUARE_PX + 2 * MARGIN_PX;
    let h = (b.rows + 1) * SQUARE_PX + 2 * MARGIN_PX;
    let mut m = Mat::new_rows_cols_with_default(h, w, cvcore::CV_8UC1, Scalar::all(235.0))?;
    for i in 0..=b.rows {
        for j in 0..=b.cols {
            if (i + j) % 2 == 0 {
                let r = cvcore::Rect::new(
                    MARGIN_PX + j * SQUARE_PX,
                    MARGIN_PX + i * SQUARE_PX,
                    SQUARE_PX,
                    SQUARE_PX,
                );
                imgproc::rectangle(&mut m, r, Scalar::all(20.0), -1, imgproc::LINE_8, 0)?;
            }
        }
    }
    Ok(m)
}

/// Renders the board texture `tex` of `b` seen by a camera of intrinsic matrix `k` and image
/// `size`, the board at rotation `r` (board → camera) with its origin (inner corner 0, 0) at
/// `t` [m], plus noise from `rng`.
pub fn render_board(
    tex: &Mat,
    b: &Chessboard,
    k: &Matrix3<f64>,
    size: Size,
    r: &Matrix3<f64>,
    t: &Vector3<f64>,
    rng: &mut Rng,
) -> Result<Mat> {
    // Texel (u, v) → board (X, Y): inner corner (0, 0) is at texel MARGIN + SQUARE − ½.
    let s = b.square_m / f64::from(SQUARE_PX);
    let o = f64::from(MARGIN_PX + SQUARE_PX) - 0.5;
    let a = Matrix3::new(s, 0.0, -o * s, 0.0, s, -o * s, 0.0, 0.0, 1.0);
    let mut m = Matrix3::zeros();
    m.set_column(0, &r.column(0));
    m.set_column(1, &r.column(1));
    m.set_column(2, t);
    let h = k * m * a;
    let hm = Mat::from_slice_2d(&[
        [h[(0, 0)], h[(0, 1)], h[(0, 2)]],
        [h[(1, 0)], h[(1, 1)], h[(1, 2)]],
        [h[(2, 0)], h[(2, 1)], h[(2, 2)]],
    ])?;
    let mut out = Mat::default();
    imgproc::warp_perspective(
        tex,
        &mut out,
        &hm,
        size,
        imgproc::INTER_AREA,
        cvcore::BORDER_CONSTANT,
        Scalar::all(BACKGROUND_DN),
    )?;
    for p in out.data_bytes_mut()?.iter_mut() {
        *p = (f64::from(*p) + NOISE_DN * rng.gaussian())
            .round()
            .clamp(0.0, 255.0) as u8;
    }
    Ok(out)
}

/// The twelve calibration views of board `b` through a pinhole camera `truth` (distortion is
/// not rendered), noise drawn from `seed`.
pub fn calibration_views(truth: &Intrinsics, b: &Chessboard, seed: u64) -> Result<Vec<Mat>> {
    let tex = board_texture(b)?;
    let k = truth.k();
    let size = Size::new(truth.width, truth.height);
    let mut rng = Rng::new(seed);
    let (bw, bh) = (
        f64::from(b.cols - 1) * b.square_m,
        f64::from(b.rows - 1) * b.square_m,
    );
    POSES
        .iter()
        .map(|&(ax, ay, az, dx, dy, dist)| {
            let r = Rotation3::from_euler_angles(ax.to_radians(), ay.to_radians(), az.to_radians())
                .into_inner();
            // The board centre at (dx, dy, dist) in the camera frame.
            let t = Vector3::new(dx, dy, dist) - r * Vector3::new(0.5 * bw, 0.5 * bh, 0.0);
            render_board(&tex, b, &k, size, &r, &t, &mut rng)
        })
        .collect()
}
