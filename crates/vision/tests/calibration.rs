//! Intrinsic calibration against rendered chessboard views with known intrinsics, through the
//! same file-based entry point `quadd calibrate` uses.

use opencv::core::{self as cvcore, Mat, Scalar, Vector};
use opencv::imgcodecs;
use quadd_vision::VisionError;
use quadd_vision::calibrate::{
    CalibrationOptions, Chessboard, calibrate_from_dir, calibrate_from_mats,
};
use quadd_vision::calibration_views::calibration_views;
use quadd_vision::camera::Intrinsics;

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
    let imgs = calibration_views(&truth, &board, 3).unwrap();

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

#[test]
fn images_too_small_for_the_board_are_refused_before_opencv_sees_them() {
    use quadd_vision::calibrate::too_small_for;
    let board = Chessboard::parse("9x6", 0.03).expect("board");
    // 10 x 7 squares of 3 px: 30 x 21 px, in either orientation.
    assert_eq!(too_small_for(30, 21, &board), None);
    assert_eq!(too_small_for(21, 30, &board), None);
    for (w, h) in [(29, 21), (30, 20), (1, 1), (0, 0), (20, 30)] {
        let why = too_small_for(w, h, &board).unwrap_or_else(|| panic!("{w}x{h} accepted"));
        assert!(
            why.contains(&format!("{w}x{h} px")) && why.contains("30x21"),
            "{why}"
        );
    }
    // A small board still needs 16 px per side (OpenCV's threshold block is 0.1 x the side).
    let small = Chessboard::parse("2x2", 0.03).expect("board");
    assert_eq!(too_small_for(16, 16, &small), None);
    assert!(too_small_for(15, 16, &small).is_some());
    // Before the check, 1x1 images reached findChessboardCorners: OpenCV's raw
    // `(-215:Assertion failed) blockSize % 2 == 1 && blockSize > 1 in function 'adaptiveThreshold'`.
    let tiny: Vec<Mat> = (0..6)
        .map(|_| {
            Mat::new_rows_cols_with_default(1, 1, cvcore::CV_8UC1, Scalar::all(128.0)).expect("mat")
        })
        .collect();
    let err = calibrate_from_mats(&tiny, &board, &CalibrationOptions::default()).expect_err("tiny");
    assert!(matches!(err, VisionError::Calibration(_)), "{err}");
    assert!(
        err.to_string().contains("image 0: 1x1 px is too small"),
        "{err}"
    );
}
