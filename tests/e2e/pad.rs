//! `quadd pad [--config FILE] --out FILE.svg|FILE.pdf|FILE.png [--dpi N]`: the `[pad]` of the
//! configuration file is what gets printed (read back with OpenCV's detector), and bad
//! arguments are exit 2 with nothing written.

use opencv::aruco::{self, DetectorParameters};
use opencv::core::{Point2f, Vector};
use opencv::imgcodecs;
use opencv::prelude::*;
use quadd_vision::pad::{PadConfig, PadMarker};
use quadd_vision::pad_print;

use crate::support::{TempDir, expect_code, run_in};

const CONFIG: &str = "[pad]\ndictionary = \"DICT_5X5_100\"\n\
    [[pad.markers]]\nid = 3\nsize_m = 0.06\nnorth_m = 0.05\neast_m = -0.04\n\
    [[pad.markers]]\nid = 17\nsize_m = 0.04\nnorth_m = -0.03\neast_m = 0.06\n";

#[test]
fn pad_prints_the_configured_pad_and_refuses_bad_arguments() {
    let dir = TempDir::new("pad");
    std::fs::write(dir.path("pad.toml"), CONFIG).unwrap();
    // WHEN quadd prints the configured pad at 150 dpi
    let out = run_in(
        &dir.0,
        &[
            "pad", "--config", "pad.toml", "--out", "p.png", "--dpi", "150",
        ],
    );
    expect_code(&out, 0);
    assert!(String::from_utf8_lossy(&out.stdout).contains("print at 100 %"));
    // THEN the image is the library's sheet of that pad and OpenCV finds both ids in it.
    let pad = PadConfig {
        dictionary: "DICT_5X5_100".into(),
        markers: vec![
            PadMarker {
                id: 3,
                size_m: 0.06,
                center_north_m: 0.05,
                center_east_m: -0.04,
            },
            PadMarker {
                id: 17,
                size_m: 0.04,
                center_north_m: -0.03,
                center_east_m: 0.06,
            },
        ],
    };
    let img = imgcodecs::imread(
        dir.path("p.png").to_str().unwrap(),
        imgcodecs::IMREAD_GRAYSCALE,
    )
    .unwrap();
    let (w, h) = pad_print::sheet(&pad).unwrap().png_size_px(150);
    assert_eq!((img.cols() as u64, img.rows() as u64), (w, h));
    let mut corners = Vector::<Vector<Point2f>>::new();
    let mut ids = Vector::<i32>::new();
    let mut rejected = Vector::<Vector<Point2f>>::new();
    aruco::detect_markers(
        &img,
        &pad.dictionary().unwrap(),
        &mut corners,
        &mut ids,
        &DetectorParameters::create().unwrap(),
        &mut rejected,
    )
    .unwrap();
    let mut found = ids.to_vec();
    found.sort_unstable();
    assert_eq!(found, [3, 17]);
    // The default pad without --config, as SVG and PDF.
    for name in ["d.svg", "d.pdf"] {
        expect_code(&run_in(&dir.0, &["pad", "--out", name]), 0);
    }
    let svg = std::fs::read_to_string(dir.path("d.svg")).unwrap();
    assert_eq!(svg, pad_print::svg(&PadConfig::default()).unwrap());

    // Bad arguments and configurations: exit 2, the message says why, nothing is written
    // and the configuration is never overwritten.
    std::fs::write(dir.path("bad.toml"), "[pad]\ndictionary = \"DICT_9X9_1\"\n").unwrap();
    for (args, what) in [
        (&["pad", "--out", "p.jpg"][..], ".svg, .pdf or .png"),
        (&["pad", "--out", "q.png", "--dpi", "71"], "[72, 2400]"),
        (
            &["pad", "--out", "q.svg", "--dpi", "300"],
            "PNG output only",
        ),
        (
            &["pad", "--config", "pad.toml", "--out", "pad.toml"],
            "same file",
        ),
        (
            &["pad", "--config", "bad.toml", "--out", "q.svg"],
            "DICT_9X9_1",
        ),
        (
            &["pad", "--config", "missing.toml", "--out", "q.svg"],
            "missing.toml",
        ),
        (&["pad", "--out", "nowhere/q.svg"], "nowhere"),
    ] {
        let out = run_in(&dir.0, args);
        expect_code(&out, 2);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(what), "{args:?}: {err}");
    }
    assert_eq!(
        std::fs::read_to_string(dir.path("pad.toml")).unwrap(),
        CONFIG
    );
    let mut names: Vec<String> = std::fs::read_dir(&dir.0)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names, ["bad.toml", "d.pdf", "d.svg", "p.png", "pad.toml"]);
}
