//! `quadd calibrate --images DIR --board COLSxROWS --square METRES --out FILE.yaml` against
//! chessboard views rendered with known intrinsics (`quadd_vision::calibration_views`: a
//! textured board warped through K [R | t], with noise).

use opencv::core::Vector;
use opencv::imgcodecs;
use quadd_vision::calibrate::Chessboard;
use quadd_vision::calibration_views::calibration_views;
use quadd_vision::camera::Intrinsics;

use crate::support::{TempDir, expect_code, run_in};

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
    for (i, img) in calibration_views(&truth, &board, 3)
        .unwrap()
        .iter()
        .enumerate()
    {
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
