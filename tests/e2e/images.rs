//! Decimated camera images in the log (`/camera/image`, `foxglove.CompressedImage`): present at
//! the configured rate, decodable by OpenCV, showing the pad; dropped by the deadline-miss
//! failsafe.

use opencv::core::{MatTraitConst, Vector};
use opencv::imgcodecs;

use crate::support::{TempDir, expect_code, instance, json_of, read_mcap, run_in};

/// Standard base64 (RFC 4648, padded) decoding; `None` on a bad symbol or length.
fn base64_decode(s: &str) -> Option<Vec<u8>> {
    let val = |c: u8| match c {
        b'A'..=b'Z' => Some(c - b'A'),
        b'a'..=b'z' => Some(c - b'a' + 26),
        b'0'..=b'9' => Some(c - b'0' + 52),
        b'+' => Some(62),
        b'/' => Some(63),
        _ => None,
    };
    let b = s.as_bytes();
    if !b.len().is_multiple_of(4) {
        return None;
    }
    let mut out = Vec::with_capacity(b.len() / 4 * 3);
    for q in b.chunks(4) {
        let pad = q.iter().rev().take_while(|&&c| c == b'=').count();
        let mut n = 0u32;
        for &c in &q[..4 - pad] {
            n = (n << 6) | u32::from(val(c)?);
        }
        n <<= 6 * pad as u32;
        let bytes = [(n >> 16) as u8, (n >> 8) as u8, n as u8];
        out.extend_from_slice(&bytes[..3 - pad]);
    }
    Some(out)
}

#[test]
fn base64_decoder_matches_rfc_4648_vectors() {
    for (plain, coded) in [
        ("", ""),
        ("f", "Zg=="),
        ("fo", "Zm8="),
        ("foo", "Zm9v"),
        ("foob", "Zm9vYg=="),
        ("fooba", "Zm9vYmE="),
        ("foobar", "Zm9vYmFy"),
    ] {
        assert_eq!(base64_decode(coded).unwrap(), plain.as_bytes(), "{coded}");
    }
    assert!(base64_decode("Zm9").is_none());
}

#[test]
fn a_landing_log_holds_decimated_jpeg_frames_that_decode_and_show_the_pad() {
    // GIVEN an 8 s landing (the marker is in view from ≈ 5 s) with the default image logging
    // (every 6th of the 30 Hz frames)
    let dir = TempDir::new("images");
    let out = run_in(
        &dir.0,
        &[
            "--sim",
            "--scenario",
            "landing",
            "--duration",
            "8",
            "--log",
            "run.mcap",
            "--summary",
            "s.json",
            "--instance",
            &instance("images"),
        ],
    );
    // (8 s is too short to land: exit 1, a failed mission, with a complete log.)
    expect_code(&out, 1);
    let log = read_mcap(&dir.path("run.mcap"));
    // THEN one image per 6 processed frames, the first frame included,
    let frames = json_of(&log, "/vision/marker");
    let images = json_of(&log, "/camera/image");
    assert_eq!(
        images.len(),
        frames.len().div_ceil(6),
        "{} frames",
        frames.len()
    );
    for (k, img) in images.iter().enumerate() {
        assert_eq!(img["t"], frames[6 * k]["t"], "image {k}: capture time");
        assert_eq!(img["format"], "jpeg");
        assert_eq!(img["frame_id"], "camera");
        let ns = (img["t"].as_f64().unwrap() * 1e9).round() as u64;
        assert_eq!(img["timestamp"]["sec"].as_u64(), Some(ns / 1_000_000_000));
        assert_eq!(img["timestamp"]["nsec"].as_u64(), Some(ns % 1_000_000_000));
    }
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path("s.json")).unwrap()).unwrap();
    assert_eq!(
        s["log"]["images_written"].as_u64(),
        Some(images.len() as u64)
    );
    assert_eq!(s["log"]["images_dropped"].as_u64(), Some(0));
    // with Foxglove's schema name and JSON Schema (data: base64 string),
    let bytes = std::fs::read(dir.path("run.mcap")).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let ch = summary
        .channels
        .values()
        .find(|c| c.topic == "/camera/image")
        .unwrap();
    let schema = ch.schema.as_ref().unwrap();
    assert_eq!(schema.name, "foxglove.CompressedImage");
    assert_eq!(schema.encoding, "jsonschema");
    let js: serde_json::Value = serde_json::from_slice(&schema.data).unwrap();
    assert_eq!(js["properties"]["data"]["contentEncoding"], "base64");
    // AND every image whose frame gave a marker fix decodes (OpenCV) to the camera's 640 x 480
    // gray frame, in which the detector finds that marker again — the pad's marker 0 among
    // them.
    let cfg = quadd_sim::SimConfig::default();
    let intr = cfg.stack.camera.intrinsics;
    let (mut checked, mut with_id0) = (0, 0);
    for (k, img) in images.iter().enumerate() {
        let f = &frames[6 * k];
        if f["visible"] != true {
            continue;
        }
        let id = i32::try_from(f["id"].as_i64().unwrap()).unwrap();
        let jpeg = base64_decode(img["data"].as_str().unwrap()).unwrap();
        let gray = imgcodecs::imdecode(
            &Vector::<u8>::from_slice(&jpeg),
            imgcodecs::IMREAD_UNCHANGED,
        )
        .unwrap();
        assert_eq!((gray.cols(), gray.rows(), gray.channels()), (640, 480, 1));
        assert_eq!((gray.cols(), gray.rows()), (intr.width, intr.height));
        let size = cfg.stack.pad.marker(id).unwrap().size_m;
        let found =
            quadd_vision::detect::detect_markers_with_intrinsics(&gray, &intr, size, "4X4_50")
                .unwrap();
        let ids: Vec<i32> = found.iter().map(|m| m.id).collect();
        assert!(
            ids.contains(&id),
            "image {k} (t = {}): ids {ids:?}, fix on {id}",
            img["t"]
        );
        with_id0 += usize::from(ids.contains(&0));
        checked += 1;
    }
    assert!(
        checked >= 5,
        "only {checked} images with the marker in view"
    );
    assert!(with_id0 >= 1, "marker 0 in none of {checked} images");
}

#[test]
fn image_logging_off_writes_no_images() {
    let dir = TempDir::new("noimages");
    std::fs::write(dir.path("c.toml"), "[log]\nimage_every_n_frames = 0\n").unwrap();
    let out = run_in(
        &dir.0,
        &[
            "--sim",
            "--scenario",
            "hover",
            "--duration",
            "2",
            "--config",
            "c.toml",
            "--log",
            "run.mcap",
            "--instance",
            &instance("noimages"),
        ],
    );
    // (2 s is too short to hold a hover: exit 1, a failed mission, with a complete log.)
    expect_code(&out, 1);
    let log = read_mcap(&dir.path("run.mcap"));
    assert!(!json_of(&log, "/vision/marker").is_empty());
    assert!(log.get("/camera/image").is_none_or(Vec::is_empty));
}

#[test]
fn repeated_deadline_misses_stop_image_logging_and_say_so() {
    // GIVEN a 1 kHz loop (a tick that renders or detects a frame takes longer than 1 ms) and
    // a failsafe that trips on the first miss
    let dir = TempDir::new("imgfailsafe");
    std::fs::write(
        dir.path("c.toml"),
        "[loop]\nrate_hz = 1000\n\n[failsafe]\nmax_consecutive_deadline_misses = 1\n",
    )
    .unwrap();
    let out = run_in(
        &dir.0,
        &[
            "--sim",
            "--scenario",
            "landing",
            "--duration",
            "2",
            "--config",
            "c.toml",
            "--log",
            "run.mcap",
            "--summary",
            "s.json",
            "--instance",
            &instance("imgfailsafe"),
        ],
    );
    expect_code(&out, 1);
    let log = read_mcap(&dir.path("run.mcap"));
    let events = json_of(&log, "/events");
    // THEN the failsafe is reported, followed by the end of image logging, once,
    let miss = events
        .iter()
        .position(|e| e["kind"] == "failsafe_deadline_misses")
        .expect("deadline-miss failsafe");
    let stops: Vec<_> = events
        .iter()
        .filter(|e| e["kind"] == "image_logging_stopped")
        .collect();
    assert_eq!(stops.len(), 1, "{events:?}");
    assert_eq!(events[miss + 1]["kind"], "image_logging_stopped");
    let t_stop = stops[0]["t"].as_f64().unwrap();
    // AND no image captured after it is in the log, the event counting those before
    let images = log.get("/camera/image").map_or(0, Vec::len);
    assert_eq!(stops[0]["value"].as_f64(), Some(images as f64));
    if images > 0 {
        let last = json_of(&log, "/camera/image").last().unwrap()["t"]
            .as_f64()
            .unwrap();
        assert!(last <= t_stop);
    }
    // while the control loop itself carried on to the end (the failsafe only reports),
    assert_eq!(log["/control/command"].len(), 2000);
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path("s.json")).unwrap()).unwrap();
    assert_eq!(s["log"]["images_written"].as_u64(), Some(images as u64));
    assert!(s["deadline_misses"].as_u64().unwrap() >= 1);
}
