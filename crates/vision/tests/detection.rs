//! Detection and pose against ground truth on rendered frames, ROI tracking, and rejection of
//! marker-free and malformed images.

use nalgebra::{Vector2, Vector3};
use opencv::core::{self as cvcore, Mat, Scalar};
use opencv::prelude::*;
use quadd_dynamics::kinematics::rotation_matrix;
use quadd_dynamics::sensors::Rng;
use quadd_dynamics::state::{self, State};
use quadd_vision::VisionError;
use quadd_vision::camera::{CameraConfig, Intrinsics};
use quadd_vision::detect::{DetectorConfig, MarkerDetector, SearchMode};
use quadd_vision::pad::PadConfig;
use quadd_vision::render::{RenderConfig, SyntheticCamera};

fn state(n: f64, e: f64, h: f64, phi: f64, theta: f64, psi: f64) -> State {
    let mut x = State::zeros();
    x[state::X] = n;
    x[state::Y] = e;
    x[state::Z] = -h;
    x[state::PHI] = phi;
    x[state::THETA] = theta;
    x[state::PSI] = psi;
    x
}

/// Ids of the pad markers whose four corners project at least `margin` px inside the image
/// with a side of at least `min_side` px, and their projected perimeters.
fn visible(
    cam: &CameraConfig,
    pad: &PadConfig,
    x: &State,
    margin: f64,
    min_side: f64,
) -> Vec<(i32, f64)> {
    let (r_nc, c) = cam.extrinsics().camera_pose_ned(x);
    let r_nm = pad.r_ned_marker();
    let intr = &cam.intrinsics;
    let mut out = Vec::new();
    for m in &pad.markers {
        let h = 0.5 * m.size_m;
        let mut pts = Vec::new();
        for (a, b) in [(-h, h), (h, h), (h, -h), (-h, -h)] {
            let p = pad.marker_center_ned(m) + r_nm * Vector3::new(a, b, 0.0);
            match intr.project(&(r_nc.transpose() * (p - c))) {
                Some(uv) => pts.push(uv),
                None => break,
            }
        }
        if pts.len() < 4 {
            continue;
        }
        let inside = pts.iter().all(|p| {
            p.x >= margin
                && p.y >= margin
                && p.x <= f64::from(intr.width) - 1.0 - margin
                && p.y <= f64::from(intr.height) - 1.0 - margin
        });
        let sides: Vec<f64> = (0..4).map(|k| (pts[(k + 1) % 4] - pts[k]).norm()).collect();
        if inside && sides.iter().all(|&s| s >= min_side) {
            out.push((m.id, sides.iter().sum()));
        }
    }
    out
}

fn run_grid(cam: &CameraConfig, label: &str, heights: &[f64]) {
    let pad = PadConfig::default();
    let mut renderer =
        SyntheticCamera::new(cam, &pad, RenderConfig::default(), 11).expect("renderer");
    let cfg = DetectorConfig {
        roi_tracking: false,
        ..DetectorConfig::default()
    };
    let mut det = MarkerDetector::new(cam, &pad, cfg).expect("detector");
    let tilts = [(0.0, 0.0), (20.0, 0.0), (0.0, -20.0), (-14.0, 14.0)];
    let (mut eligible, mut total, mut worst) = (0, 0, 0.0f64);
    for &h in heights {
        for &(phi_deg, theta_deg) in &tilts {
            for &psi in &[0.0, 0.8] {
                for &(fn_, fe) in &[
                    (0.0, 0.0),
                    (0.2, 0.0),
                    (-0.15, 0.2),
                    (0.0, -0.25),
                    (0.2, 0.2),
                ] {
                    total += 1;
                    // Aim the optical axis at the marker that should be used at this height
                    // (small one low, large one high), then offset by a fraction of the height.
                    let (phi, theta) = (f64::to_radians(phi_deg), f64::to_radians(theta_deg));
                    let probe = state(0.0, 0.0, h, phi, theta, psi);
                    let (r_nc, c) = cam.extrinsics().camera_pose_ned(&probe);
                    let axis = r_nc * Vector3::z();
                    let hit = c + axis * (-c.z / axis.z);
                    let target =
                        pad.marker_center_ned(pad.marker(i32::from(h < 1.0)).expect("pad"));
                    let x = state(
                        target.x - hit.x + fn_ * h,
                        target.y - hit.y + fe * h,
                        h,
                        phi,
                        theta,
                        psi,
                    );
                    let vis = visible(cam, &pad, &x, 30.0, 28.0);
                    if vis.is_empty() {
                        continue;
                    }
                    eligible += 1;
                    let img = renderer.render(&x).expect("render").clone();
                    let r_nb = rotation_matrix(x[state::PHI], x[state::THETA], x[state::PSI]);
                    let frame = det.detect(&img, Some(&r_nb), None).expect("detect");
                    for m in &frame.markers {
                        assert!(
                            pad.marker(m.id).is_some(),
                            "{label}: wrong id {} at h={h} tilt=({phi_deg},{theta_deg}) psi={psi}",
                            m.id
                        );
                    }
                    let best = frame.best_marker().unwrap_or_else(|| {
                        panic!("{label}: nothing detected at h={h} tilt=({phi_deg},{theta_deg}) psi={psi} off=({fn_},{fe}); visible {vis:?}")
                    });
                    let in_view = visible(cam, &pad, &x, 0.0, 0.0);
                    assert!(
                        in_view.iter().any(|v| v.0 == best.id),
                        "{label}: id {} not in view at h={h} tilt=({phi_deg},{theta_deg}) psi={psi} off=({fn_},{fe}): corners {:?}, in view {in_view:?}",
                        best.id,
                        best.corners_px
                    );
                    // The marker used must give the pad origin within tolerance.
                    if let Some(m) = frame.best_marker() {
                        let obs = det.observation(m, 0.0).expect("pad marker");
                        let origin_rel = r_nb * obs.marker_body_m - obs.marker_offset_ned_m;
                        let truth = -state::position(&x);
                        let err = (origin_rel - truth).norm();
                        let range = m.range_m();
                        let tol = 0.01 * range + 0.005;
                        worst = worst.max(err / tol);
                        assert!(
                            err <= tol,
                            "{label}: id {} at h={h} tilt=({phi_deg},{theta_deg}) psi={psi} off=({fn_},{fe}): error {:.4} m > {:.4} m (range {range:.2} m, reproj {:.2} px)",
                            m.id,
                            err,
                            tol,
                            m.reprojection_error_px
                        );
                    }
                }
            }
        }
    }
    eprintln!(
        "{label}: {eligible}/{total} poses with the pad in view, worst error/tolerance {worst:.2}"
    );
    assert!(
        eligible * 10 >= total * 8,
        "{label}: the grid must mostly see the pad ({eligible}/{total})"
    );
}

#[test]
fn pose_grid_meets_the_accuracy_budget() {
    run_grid(
        &CameraConfig::default(),
        "pinhole",
        &[0.3, 0.45, 0.7, 1.0, 1.5, 2.2, 3.0],
    );
}

#[test]
fn pose_grid_with_lens_distortion() {
    let cam = CameraConfig {
        intrinsics: Intrinsics {
            distortion: [-0.12, 0.03, 0.0005, -0.0003, 0.0],
            ..Intrinsics::default()
        },
        ..CameraConfig::default()
    };
    run_grid(&cam, "distorted", &[0.3, 1.0, 2.2, 3.0]);
}

#[test]
fn no_detections_on_marker_free_images() {
    let cam = CameraConfig::default();
    let pad = PadConfig::default();
    let mut det = MarkerDetector::new(&cam, &pad, DetectorConfig::default()).expect("detector");
    let mut any =
        MarkerDetector::any_id(&cam, "4X4_50", 0.1, DetectorConfig::default()).expect("detector");
    let mut rng = Rng::new(77);
    for k in 0..12 {
        let mut img = Mat::new_rows_cols_with_default(480, 640, cvcore::CV_8UC1, Scalar::all(0.0))
            .expect("mat");
        {
            let px = img.data_bytes_mut().expect("bytes");
            match k % 3 {
                // White noise.
                0 => px
                    .iter_mut()
                    .for_each(|p| *p = (rng.uniform() * 256.0) as u8),
                // Blocky texture: random grey 8×8 tiles (square edges everywhere).
                1 => {
                    let tiles: Vec<u8> = (0..80 * 60)
                        .map(|_| (rng.uniform() * 256.0) as u8)
                        .collect();
                    for (i, p) in px.iter_mut().enumerate() {
                        let (u, v) = (i % 640, i / 640);
                        *p = tiles[(v / 8) * 80 + u / 8];
                    }
                }
                // Random dark rectangles on a light floor.
                _ => {
                    px.fill(200);
                    for _ in 0..25 {
                        let (x0, y0) = (
                            (rng.uniform() * 600.0) as usize,
                            (rng.uniform() * 440.0) as usize,
                        );
                        let (w, h) = (
                            5 + (rng.uniform() * 60.0) as usize,
                            5 + (rng.uniform() * 60.0) as usize,
                        );
                        let g = (rng.uniform() * 120.0) as u8;
                        for v in y0..(y0 + h).min(480) {
                            for u in x0..(x0 + w).min(640) {
                                px[v * 640 + u] = g;
                            }
                        }
                    }
                }
            }
        }
        let r_nb = nalgebra::Matrix3::identity();
        let f = det.detect(&img, Some(&r_nb), None).expect("detect");
        assert!(
            f.markers.is_empty(),
            "image {k}: false pad detection {:?}",
            f.markers
        );
        let f = any.detect(&img, None, None).expect("detect");
        assert!(
            f.markers.is_empty(),
            "image {k}: false detection of id {:?}",
            f.markers.iter().map(|m| m.id).collect::<Vec<_>>()
        );
    }
}

#[test]
fn malformed_images_are_errors() {
    let cam = CameraConfig::default();
    let mut det = MarkerDetector::new(&cam, &PadConfig::default(), DetectorConfig::default())
        .expect("detector");
    let empty = Mat::default();
    assert!(matches!(
        det.detect(&empty, None, None),
        Err(VisionError::EmptyImage)
    ));
    let color = Mat::new_rows_cols_with_default(480, 640, cvcore::CV_8UC3, Scalar::all(100.0))
        .expect("mat");
    assert!(matches!(
        det.detect(&color, None, None),
        Err(VisionError::NotGray { channels: 3, .. })
    ));
    let float = Mat::new_rows_cols_with_default(480, 640, cvcore::CV_32FC1, Scalar::all(100.0))
        .expect("mat");
    assert!(matches!(
        det.detect(&float, None, None),
        Err(VisionError::NotGray { channels: 1, .. })
    ));
    let odd = Mat::new_rows_cols_with_default(479, 641, cvcore::CV_8UC1, Scalar::all(100.0))
        .expect("mat");
    let err = det.detect(&odd, None, None).expect_err("odd size");
    assert!(
        matches!(
            err,
            VisionError::ImageSize {
                got_width: 641,
                got_height: 479,
                ..
            }
        ),
        "{err}"
    );
    assert!(err.to_string().contains("641x479"), "{err}");
    // The error leaves the detector usable.
    assert_eq!(det.stats().frames, 0);
}

#[test]
fn roi_tracking_matches_full_frame_and_reacquires() {
    let cam = CameraConfig::default();
    let pad = PadConfig::default();
    let mut renderer =
        SyntheticCamera::new(&cam, &pad, RenderConfig::default(), 3).expect("renderer");
    let mut tracked = MarkerDetector::new(&cam, &pad, DetectorConfig::default()).expect("tracked");
    let mut full = MarkerDetector::new(
        &cam,
        &pad,
        DetectorConfig {
            roi_tracking: false,
            ..DetectorConfig::default()
        },
    )
    .expect("full");
    // A pass at 1.2 m from 1.3 m south of the pad to 1.5 m north, sampled at 30 Hz, with a
    // gentle roll/pitch oscillation; the pad is out of view at both ends.
    let n: u32 = 360;
    let (mut roi_frames, mut compared, mut reacquired, mut lost_frames) = (0, 0, 0, 0);
    let mut was_lost = false;
    let (mut same_best, mut both) = (0, 0);
    let mut seen_before = false;
    for k in 0..n {
        let t = f64::from(k) / 30.0;
        let north = -1.3 + 2.8 * f64::from(k) / f64::from(n);
        let x = state(
            north,
            0.05,
            1.2,
            0.08 * (2.0 * t).sin(),
            0.05 * (1.3 * t).cos(),
            0.3,
        );
        let img = renderer.render(&x).expect("render").clone();
        let r_nb = rotation_matrix(x[state::PHI], x[state::THETA], x[state::PSI]);
        let a = tracked
            .detect(&img, Some(&r_nb), Some(&x))
            .expect("tracked");
        let b = full.detect(&img, Some(&r_nb), None).expect("full");
        if matches!(a.search, SearchMode::Roi(_)) {
            roi_frames += 1;
        }
        match (a.best_marker(), b.best_marker()) {
            (Some(ma), Some(mb)) => {
                if was_lost && seen_before {
                    reacquired += 1;
                }
                was_lost = false;
                seen_before = true;
                // Same markers, same poses.
                for m in &a.markers {
                    if let Some(o) = b.markers.iter().find(|o| o.id == m.id) {
                        let d = (m.position_cam_m - o.position_cam_m).norm();
                        assert!(
                            d < 1e-3 + 1e-3 * m.range_m(),
                            "frame {k}: id {} ROI vs full differ by {d} m",
                            m.id
                        );
                        compared += 1;
                    }
                }
                assert!(
                    b.markers.iter().any(|o| o.id == ma.id),
                    "frame {k}: tracked marker {} not in the full-frame set",
                    ma.id
                );
                same_best += usize::from(ma.id == mb.id);
                both += 1;
            }
            (None, None) => {
                was_lost = true;
                lost_frames += 1;
            }
            (a, b) => panic!(
                "frame {k}: tracked found {:?}, full found {:?}",
                a.map(|m| m.id),
                b.map(|m| m.id)
            ),
        }
    }
    eprintln!(
        "roi frames {roi_frames}, compared {compared}, lost {lost_frames}, reacquired {reacquired}"
    );
    let with_marker = n as usize - lost_frames;
    assert!(
        roi_frames * 10 >= with_marker * 9,
        "ROI tracking should carry most frames with the pad ({roi_frames} of {with_marker})"
    );
    assert!(compared > 100);
    assert!(
        same_best * 10 >= both * 9,
        "best marker agrees in {same_best} of {both} frames"
    );
    let s = tracked.stats();
    assert_eq!(s.frames, u64::from(n));
    assert!(s.roi_hits as usize == roi_frames);
    assert!(
        lost_frames > 10,
        "the sequence must include frames without the pad"
    );

    // Leave and re-enter: fly off sideways for a while, then come back.
    tracked.reset_tracking();
    let mut phase_seen = [false; 3];
    for k in 0..150 {
        let east = if k < 50 {
            0.0
        } else if k < 100 {
            3.0
        } else {
            0.0
        };
        let x = state(0.1, east, 1.0, 0.0, 0.0, 0.0);
        let img = renderer.render(&x).expect("render").clone();
        let f = tracked
            .detect(&img, Some(&nalgebra::Matrix3::identity()), Some(&x))
            .expect("detect");
        let phase = (k / 50) as usize;
        if f.best_marker().is_some() {
            phase_seen[phase] = true;
            let err = (f
                .best_marker()
                .map(|m| m.position_body_m)
                .unwrap_or_default()
                - Vector3::zeros())
            .norm();
            assert!(err.is_finite());
        }
        if phase == 1 {
            assert!(f.best_marker().is_none(), "frame {k}: pad is out of view");
        }
        if k == 100 {
            assert!(
                f.best_marker().is_some(),
                "re-acquired on the first frame back"
            );
            assert!(matches!(f.search, SearchMode::FullFrame), "{:?}", f.search);
        }
    }
    assert_eq!(phase_seen, [true, false, true]);
    let _ = Vector2::<f64>::zeros();
}

#[test]
fn detect_markers_reports_camera_frame_positions() {
    // A single 15 cm marker id 7 at the origin, seen from 1 m with a tilt.
    let cam = CameraConfig::default();
    let pad = PadConfig::single(7, 0.15);
    let mut renderer =
        SyntheticCamera::new(&cam, &pad, RenderConfig::default(), 4).expect("renderer");
    let x = state(0.05, -0.04, 1.0, 0.1, -0.05, 0.7);
    let img = renderer.render(&x).expect("render").clone();
    let i = cam.intrinsics;
    let found = quadd_vision::detect::detect_markers(&img, i.fx, i.fy, i.cx, i.cy, 0.15, "4X4_50")
        .expect("detect");
    assert_eq!(found.len(), 1, "{found:?}");
    let m = &found[0];
    assert_eq!(m.id, 7);
    let (r_nc, c) = cam.extrinsics().camera_pose_ned(&x);
    let truth = r_nc.transpose() * (Vector3::zeros() - c);
    let err = (m.position_cam_m - truth).norm();
    assert!(
        err < 0.01 * truth.norm() + 0.005,
        "error {err} m at range {}",
        truth.norm()
    );
    // Corners are where the marker's corners project.
    let h = 0.075;
    let r_nm = pad.r_ned_marker();
    for (k, (a, b)) in [(-h, h), (h, h), (h, -h), (-h, -h)].into_iter().enumerate() {
        let uv = i
            .project(&(r_nc.transpose() * (r_nm * Vector3::new(a, b, 0.0) - c)))
            .expect("in front");
        assert!(
            (m.corners_px[k] - uv).norm() < 0.5,
            "corner {k}: {:?} vs {uv:?}",
            m.corners_px[k]
        );
    }
    // Wrong dictionary name, empty image.
    assert!(matches!(
        quadd_vision::detect::detect_markers(&img, i.fx, i.fy, i.cx, i.cy, 0.15, "4X4_49"),
        Err(VisionError::UnknownDictionary(_))
    ));
    assert!(matches!(
        quadd_vision::detect::detect_markers(
            &Mat::default(),
            i.fx,
            i.fy,
            i.cx,
            i.cy,
            0.15,
            "4X4_50"
        ),
        Err(VisionError::EmptyImage)
    ));
}

#[test]
fn the_pose_stage_on_recorded_corners_reproduces_detect_exactly() {
    // GIVEN a tracking detector flown over the pad (in and out of view, so ROI hits, ROI
    // misses and full-frame searches all occur), with and without an attitude,
    let cam = CameraConfig::default();
    let pad = PadConfig::default();
    let mut renderer =
        SyntheticCamera::new(&cam, &pad, RenderConfig::default(), 11).expect("renderer");
    let mut live = MarkerDetector::new(&cam, &pad, DetectorConfig::default()).expect("live");
    let mut replayed = MarkerDetector::new(&cam, &pad, DetectorConfig::default()).expect("replay");
    let (mut roi, mut roi_miss, mut full, mut with_marker) = (0, 0, 0, 0);
    let mut fused = 0;
    for k in 0..240u32 {
        let t = f64::from(k) / 30.0;
        let north = -1.0 + 2.0 * f64::from(k) / 240.0;
        let x = state(
            north,
            -0.1,
            1.0 + 0.2 * (0.7 * t).sin(),
            0.1 * (2.0 * t).sin(),
            0.06 * (1.3 * t).cos(),
            0.4,
        );
        let img = renderer.render(&x).expect("render").clone();
        let r_nb = rotation_matrix(x[state::PHI], x[state::THETA], x[state::PSI]);
        let att = (k % 7 != 3).then_some(&r_nb);
        // WHEN the image is detected live and only its raw corners go through the pose stage
        let a = live.detect(&img, att, Some(&x)).expect("detect");
        let b = replayed.poses_from_corners(&a.raw, att).expect("poses");
        // THEN poses (every f64; Debug prints the shortest round-trip form, and NaN — the
        // normal error without an attitude — equal to itself), the best marker and the track
        // are identical.
        assert_eq!(
            format!("{:?}", a.markers),
            format!("{:?}", b.markers),
            "frame {k}"
        );
        assert_eq!(a.best, b.best, "frame {k}");
        assert_eq!(format!("{:?}", a.pad), format!("{:?}", b.pad), "frame {k}");
        fused += usize::from(a.pad.as_ref().is_some_and(|p| p.ids.len() > 1));
        assert_eq!(a.raw, b.raw, "frame {k}");
        assert_eq!(live.track(), replayed.track(), "frame {k}");
        assert!(matches!(b.search, SearchMode::Recorded));
        match a.search {
            SearchMode::Roi(_) => {
                roi += 1;
                assert_eq!(a.rejected, b.rejected, "frame {k}");
            }
            SearchMode::RoiThenFullFrame(_) => roi_miss += 1,
            SearchMode::FullFrame | SearchMode::Recorded => full += 1,
        }
        with_marker += usize::from(a.best.is_some());
    }
    eprintln!(
        "roi {roi}, roi miss {roi_miss}, full {full}, with marker {with_marker}, fused {fused}"
    );
    assert!(fused > 20, "board fusion of both markers in {fused} frames");
    assert!(roi > 50 && roi_miss > 0 && full > 0 && with_marker > 80);
}
