//! Intrinsic calibration against rendered chessboard views with known intrinsics, through the
//! same file-based entry point `quadd calibrate` uses.

use nalgebra::{Matrix3, Rotation3, Vector3};
use opencv::core::{self as cvcore, Mat, Scalar, Size, Vector};
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc};
use quadd_dynamics::sensors::Rng;
use quadd_vision::VisionError;
use quadd_vision::calibrate::{
    CalibrationOptions, Chessboard, calibrate_from_dir, calibrate_from_mats,
};
use quadd_vision::camera::Intrinsics;

const SQUARE_PX: i32 = 40;
const MARGIN_PX: i32 = 40;

/// A white-margined chessboard of (cols + 1) × (rows + 1) squares.
fn board_texture(b: &Chessboard) -> Mat {
    let w = (b.cols + 1) * SQUARE_PX + 2 * MARGIN_PX;
    let h = (b.rows + 1) * SQUARE_PX + 2 * MARGIN_PX;
    let mut m =
        Mat::new_rows_cols_with_default(h, w, cvcore::CV_8UC1, Scalar::all(235.0)).expect("mat");
    for i in 0..=b.rows {
        for j in 0..=b.cols {
            if (i + j) % 2 == 0 {
                let r = cvcore::Rect::new(
                    MARGIN_PX + j * SQUARE_PX,
                    MARGIN_PX + i * SQUARE_PX,
                    SQUARE_PX,
                    SQUARE_PX,
                );
                imgproc::rectangle(&mut m, r, Scalar::all(20.0), -1, imgproc::LINE_8, 0)
                    .expect("draw");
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
    .expect("mat");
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
    .expect("warp");
    let px = out.data_bytes_mut().expect("bytes");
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
fn calibration_recovers_focal_length_and_principal_point() {
    let truth = Intrinsics {
        fx: 600.0,
        fy: 605.0,
        cx: 330.0,
        cy: 235.0,
        ..Intrinsics::default()
    };
    let board = Chessboard::parse("9x6", 0.03).expect("board");
    let imgs = views(&truth, &board);

    // Through files, as the CLI does.
    let dir = std::env::temp_dir().join(format!("quadd-vision-calib-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    for (i, img) in imgs.iter().enumerate() {
        let ok = imgcodecs::imwrite(dir.join(format!("view{i:02}.png")), img, &Vector::new())
            .expect("write");
        assert!(ok);
    }
    std::fs::write(dir.join("notes.txt"), "not an image").expect("write");
    let res =
        calibrate_from_dir(&dir, &board, &CalibrationOptions::default()).expect("calibration");
    let c = res.intrinsics;
    eprintln!(
        "{c:?} rms {:.3} px, used {}, rejected {:?}",
        res.rms_px, res.views_used, res.views_rejected
    );
    for (name, est, tru) in [
        ("fx", c.fx, truth.fx),
        ("fy", c.fy, truth.fy),
        ("cx", c.cx, truth.cx),
        ("cy", c.cy, truth.cy),
    ] {
        assert!((est / tru - 1.0).abs() < 0.01, "{name}: {est} vs {tru}");
    }
    assert!(res.views_used >= 10, "{res:?}");
    assert!(res.rms_px < 0.5, "rms {}", res.rms_px);
    assert!(
        c.distortion.iter().all(|d| d.abs() < 0.05),
        "{:?}",
        c.distortion
    );
    assert_eq!((c.width, c.height), (640, 480));

    // Saved and reloaded through the OpenCV YAML layout.
    let yaml = dir.join("camera.yaml");
    c.save_yaml(&yaml, Some(res.rms_px)).expect("save");
    assert_eq!(Intrinsics::load_yaml(&yaml).expect("load"), c);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn calibration_input_errors_are_clear() {
    let board = Chessboard::parse("9x6", 0.03).expect("board");
    // Blank images: no board.
    let blank: Vec<Mat> = (0..6)
        .map(|_| {
            Mat::new_rows_cols_with_default(480, 640, cvcore::CV_8UC1, Scalar::all(128.0))
                .expect("mat")
        })
        .collect();
    let err =
        calibrate_from_mats(&blank, &board, &CalibrationOptions::default()).expect_err("no board");
    assert!(
        matches!(err, VisionError::Calibration(_)) && err.to_string().contains("found in 0 of 6"),
        "{err}"
    );
    // Missing or empty directory.
    let missing = std::env::temp_dir().join("quadd-vision-no-such-dir");
    let err = calibrate_from_dir(&missing, &board, &CalibrationOptions::default())
        .expect_err("missing dir");
    assert!(
        err.to_string().contains("quadd-vision-no-such-dir"),
        "{err}"
    );
    // A corrupt image file is named.
    let dir = std::env::temp_dir().join(format!("quadd-vision-calib-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    std::fs::write(dir.join("broken.png"), b"not a png").expect("write");
    let err =
        calibrate_from_dir(&dir, &board, &CalibrationOptions::default()).expect_err("corrupt");
    assert!(err.to_string().contains("broken.png"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
    // Colour images are refused.
    let colour = vec![
        Mat::new_rows_cols_with_default(480, 640, cvcore::CV_8UC3, Scalar::all(128.0))
            .expect("mat"),
    ];
    assert!(matches!(
        calibrate_from_mats(&colour, &board, &CalibrationOptions::default()),
        Err(VisionError::NotGray { .. })
    ));
}
