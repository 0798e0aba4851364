//! `quadd calibrate --images DIR --board COLSxROWS --square METRES --out FILE.yaml` against
//! chessboard views rendered with known intrinsics (the renderer of
//! `crates/vision/tests/calibration.rs`: a textured board warped through K [R | t], with noise).

use nalgebra::{Matrix3, Rotation3, Vector3};
use opencv::core::{self as cvcore, Mat, Scalar, Size, Vector};
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc};
use quadd_dynamics::sensors::Rng;
use quadd_vision::calibrate::Chessboard;
use quadd_vision::camera::Intrinsics;

use crate::support::{TempDir, expect_code, run_in};

const SQUARE_PX: i32 = 40;
const MARGIN_PX: i32 = 40;

/// A white-margined chessboard of (cols + 1) × (rows + 1) squares.
fn board_texture(b: &Chessboard) -> Mat {
    let w = (b.cols + 1) * SQUARE_PX + 2 * MARGIN_PX;
    let h = (b.rows + 1) * SQUARE_PX + 2 * MARGIN_PX;
    let mut m = Mat::new_rows_cols_with_default(h, w, cvcore::CV_8UC1, Scalar::all(235.0)).unwrap();
    for i in 0..=b.rows {
        for j in 0..=b.cols {
            if (i + j) % 2 == 0 {
                let r = cvcore::Rect::new(
                    MARGIN_PX + j * SQUARE_PX,
                    MARGIN_PX + i * SQUARE_PX,
                    SQUARE_PX,
                    SQUARE_PX,
                );
                imgproc::rectangle(&mut m, r, Scalar::all(20.0), -1, imgproc::LINE_8, 0).unwrap();
            }
        }
    }
    m
}

/// Renders the board with rotation `r` (board → camera) and board-origin position `t` [m].
fn render(
    tex: &Mat,
    b: &Chessboard,
    k: &Matrix3<f64>,
    r: &Matrix3<f64>,
    t: &Vector3<f64>,
    rng: &mut Rng,
) -> Mat {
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
    ])
    .unwrap();
    let mut out = Mat::default();
    imgproc::warp_perspective(
        tex,
        &mut out,
        &hm,
        Size::new(640, 480),
        imgproc::INTER_AREA,
        cvcore::BORDER_CONSTANT,
        Scalar::all(120.0),
    )
    .unwrap();
    let px = out.data_bytes_mut().unwrap();
    for p in px.iter_mut() {
        *p = (f64::from(*p) + 1.5 * rng.gaussian())
            .round()
            .clamp(0.0, 255.0) as u8;
    }
    out
}

fn views(truth: &Intrinsics, b: &Chessboard) -> Vec<Mat> {
    let tex = board_texture(b);
    let k = truth.k();
    let mut rng = Rng::new(3);
    let mut out = Vec::new();
    let (bw, bh) = (
        f64::from(b.cols - 1) * b.square_m,
        f64::from(b.rows - 1) * b.square_m,
    );
    for (i, &(ax, ay, az, dx, dy, dist)) in [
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
    ]
    .iter()
    .enumerate()
    {
        let r = Rotation3::from_euler_angles(
            f64::to_radians(ax),
            f64::to_radians(ay),
            f64::to_radians(az),
        )
        .into_inner();
        // Place the board centre at (dx, dy, dist) in the camera frame.
        let centre = Vector3::new(dx, dy, dist);
        let t = centre - r * Vector3::new(0.5 * bw, 0.5 * bh, 0.0);
        let img = render(&tex, b, &k, &r, &t, &mut rng);
        assert!(!img.empty(), "view {i}");
        out.push(img);
    }
    out
}

#[test]
fn calibrate_recovers_the_intrinsics_and_writes_opencv_yaml() {
    // GIVEN 12 rendered views of a 9x6 board (3 cm squares) seen by a known camera
    let truth = Intrinsics {
        fx: 600.0,
        fy: 605.0,
        cx: 330.0,
        cy: 235.0,
        ..Intrinsics::default()
    };
    let board = Chessboard::parse("9x6", 0.03).unwrap();
    let dir = TempDir::new("calib");
    let images = dir.path("images");
    std::fs::create_dir_all(&images).unwrap();
    for (i, img) in views(&truth, &board).iter().enumerate() {
        assert!(
            imgcodecs::imwrite(images.join(format!("view{i:02}.png")), img, &Vector::new())
                .unwrap()
        );
    }
    // WHEN quadd calibrates from the folder
    let out = run_in(
        &dir.0,
        &[
            "calibrate",
            "--images",
            "images",
            "--board",
            "9x6",
            "--square",
            "0.03",
            "--out",
            "cam.yaml",
        ],
    );
    // THEN it succeeds and the YAML holds the true focal lengths and principal point (1 %).
    expect_code(&out, 0);
    assert!(String::from_utf8_lossy(&out.stdout).contains("views used"));
    let c = Intrinsics::load_yaml(dir.path("cam.yaml")).unwrap();
    for (name, est, tru) in [
        ("fx", c.fx, truth.fx),
        ("fy", c.fy, truth.fy),
        ("cx", c.cx, truth.cx),
        ("cy", c.cy, truth.cy),
    ] {
        assert!((est / tru - 1.0).abs() < 0.01, "{name}: {est} vs {tru}");
    }
    // A malformed board or a missing folder is a usage error.
    expect_code(
        &run_in(
            &dir.0,
            &[
                "calibrate",
                "--images",
                "images",
                "--board",
                "9by6",
                "--square",
                "0.03",
            ],
        ),
        2,
    );
    expect_code(
        &run_in(
            &dir.0,
            &[
                "calibrate",
                "--images",
                "nowhere",
                "--board",
                "9x6",
                "--square",
                "0.03",
            ],
        ),
        2,
    );
}
