//! Board fusion and range accuracy on rendered frames (issue 16): the fused pad pose with all
//! markers, with one hidden, and with an inconsistent one; the 1 % + 5 mm bound from 0.4 m to
//! 2.5 m at up to 15° tilt; dictionaries with ids beyond 255.

use nalgebra::{Vector2, Vector3};
use quadd_dynamics::kinematics::rotation_matrix;
use quadd_dynamics::state::{self, State};
use quadd_vision::camera::CameraConfig;
use quadd_vision::detect::{DetectorConfig, FrameDetections, MarkerDetector, RawMarker};
use quadd_vision::pad::{PadConfig, PadMarker};
use quadd_vision::render::{RenderConfig, SyntheticCamera};

/// The vehicle state whose camera sits `range` m back along its optical axis from `aim` (NED),
/// with roll `phi`, pitch `theta`, yaw `psi` [rad].
fn vehicle_at(
    cam: &CameraConfig,
    aim: &Vector3<f64>,
    range: f64,
    phi: f64,
    theta: f64,
    psi: f64,
) -> State {
    let mut x = State::zeros();
    x[state::PHI] = phi;
    x[state::THETA] = theta;
    x[state::PSI] = psi;
    let (r_nc, c0) = cam.extrinsics().camera_pose_ned(&x);
    let p = aim - r_nc * Vector3::z() * range - c0;
    x[state::X] = p.x;
    x[state::Y] = p.y;
    x[state::Z] = p.z;
    x
}

fn bound(range: f64) -> f64 {
    0.01 * range + 0.005
}

/// Detects `x`'s frame and checks every accepted marker (at its centre) and the fused pad
/// origin against the truth within 1 % of range + 5 mm; returns the frame and the worst
/// error / bound.
fn check_frame(
    cam: &CameraConfig,
    pad: &PadConfig,
    renderer: &mut SyntheticCamera,
    det: &mut MarkerDetector,
    x: &State,
    label: &str,
) -> (FrameDetections, f64) {
    let img = renderer.render(x).expect("render").clone();
    let r_nb = rotation_matrix(x[state::PHI], x[state::THETA], x[state::PSI]);
    let frame = det.detect(&img, Some(&r_nb), None).expect("detect");
    let (_, c) = cam.extrinsics().camera_pose_ned(x);
    let mut worst: f64 = 0.0;
    for m in &frame.markers {
        let pm = pad.marker(m.id).expect("a pad id");
        let centre = pad.marker_center_ned(pm);
        let err = (m.position_ned_m(&r_nb) - (centre - state::position(x))).norm();
        let b = bound((centre - c).norm());
        worst = worst.max(err / b);
        assert!(
            err <= b,
            "{label}: marker {} error {err:.4} m > {b:.4} m",
            m.id
        );
    }
    let p = frame
        .pad
        .as_ref()
        .unwrap_or_else(|| panic!("{label}: no pad pose; markers {:?}", frame.markers));
    let err = (p.position_ned_m(&r_nb) + state::position(x)).norm();
    let b = bound(c.norm());
    worst = worst.max(err / b);
    assert!(
        err <= b,
        "{label}: pad (ids {:?}) error {err:.4} m > {b:.4} m",
        p.ids
    );
    (frame, worst)
}

fn tilts() -> Vec<(f64, f64)> {
    // Level, and 15° towards four azimuths.
    let mut v = vec![(0.0, 0.0)];
    for k in 0..4 {
        let a = f64::from(k) * std::f64::consts::FRAC_PI_2 + 1.1;
        let t = 15f64.to_radians();
        v.push((t * a.cos(), t * a.sin()));
    }
    v
}

fn full_frame() -> DetectorConfig {
    DetectorConfig {
        roi_tracking: false,
        ..DetectorConfig::default()
    }
}

#[test]
fn range_accuracy_within_one_percent_plus_5_mm_from_0_4_to_2_5_m_at_15_deg_tilt() {
    let cam = CameraConfig::default();
    let pad = PadConfig::default();
    let mut renderer =
        SyntheticCamera::new(&cam, &pad, RenderConfig::default(), 31).expect("renderer");
    let mut det = MarkerDetector::new(&cam, &pad, full_frame()).expect("detector");
    let mut worst: f64 = 0.0;
    let mut frames = 0;
    for &range in &[0.42, 0.6, 0.85, 1.15, 1.6, 2.05, 2.35, 2.5] {
        // The small marker is the one that fits close up, the large one from 0.7 m.
        let aim_id = i32::from(range < 0.7);
        let aim = pad.marker_center_ned(pad.marker(aim_id).expect("pad"));
        for (phi, theta) in tilts() {
            for &psi in &[0.6, -1.3] {
                let x = vehicle_at(&cam, &aim, range, phi, theta, psi);
                let label = format!("range {range} m, tilt ({phi:.3}, {theta:.3}), psi {psi}");
                let (frame, w) = check_frame(&cam, &pad, &mut renderer, &mut det, &x, &label);
                assert!(
                    frame.markers.iter().any(|m| m.id == aim_id),
                    "{label}: the aimed marker {aim_id} was not found"
                );
                worst = worst.max(w);
                frames += 1;
            }
        }
    }
    eprintln!("{frames} frames, worst error / bound {worst:.2}");
}

#[test]
fn the_fused_pad_pose_uses_every_marker_and_survives_one_hidden() {
    let cam = CameraConfig::default();
    let pad = PadConfig::default();
    let mut det = MarkerDetector::new(&cam, &pad, full_frame()).expect("detector");
    // Aim between the markers so both are in view from 0.9 m to 1.6 m.
    let mid = Vector3::new(0.15, 0.0, 0.0);
    for (hidden, expect_ids) in [(vec![], vec![0, 1]), (vec![1], vec![0]), (vec![0], vec![1])] {
        let mut renderer =
            SyntheticCamera::new(&cam, &pad, RenderConfig::default(), 47).expect("renderer");
        renderer.set_hidden_markers(&hidden).expect("pad ids");
        for &range in &[0.95, 1.2, 1.5] {
            for (phi, theta) in tilts() {
                let x = vehicle_at(&cam, &mid, range, phi, theta, 2.2);
                let label =
                    format!("hidden {hidden:?}, range {range}, tilt ({phi:.3}, {theta:.3})");
                let (frame, _) = check_frame(&cam, &pad, &mut renderer, &mut det, &x, &label);
                let p = frame.pad.expect("checked");
                assert_eq!(p.ids, expect_ids, "{label}");
                // A hidden marker is really not seen.
                for id in &hidden {
                    assert!(frame.markers.iter().all(|m| m.id != *id), "{label}");
                }
                // The anchor is the area-weighted centre of the markers used.
                let w: f64 = expect_ids
                    .iter()
                    .map(|&id| pad.marker(id).expect("pad").size_m.powi(2))
                    .sum();
                let north: f64 = expect_ids
                    .iter()
                    .map(|&id| {
                        let m = pad.marker(id).expect("pad");
                        m.center_north_m * m.size_m.powi(2)
                    })
                    .sum::<f64>()
                    / w;
                assert!((p.anchor_pad_m.y - north).abs() < 1e-12, "{label}");
            }
        }
    }
    // An id that is not on the pad cannot be hidden.
    let mut renderer =
        SyntheticCamera::new(&cam, &pad, RenderConfig::default(), 47).expect("renderer");
    assert!(renderer.set_hidden_markers(&[7]).is_err());
    assert!(renderer.hidden_markers().is_empty());
}

#[test]
fn a_marker_inconsistent_with_the_best_one_is_left_out_of_the_fusion() {
    // GIVEN a frame where both markers are found and fused,
    let cam = CameraConfig::default();
    let pad = PadConfig::default();
    let mut renderer =
        SyntheticCamera::new(&cam, &pad, RenderConfig::default(), 5).expect("renderer");
    let mut det = MarkerDetector::new(&cam, &pad, full_frame()).expect("detector");
    let x = vehicle_at(&cam, &Vector3::new(0.15, 0.0, 0.0), 1.1, 0.1, -0.05, 0.4);
    let img = renderer.render(&x).expect("render").clone();
    let r_nb = rotation_matrix(x[state::PHI], x[state::THETA], x[state::PSI]);
    let frame = det.detect(&img, Some(&r_nb), None).expect("detect");
    assert_eq!(frame.pad.as_ref().expect("pad").ids, vec![0, 1]);
    // WHEN the small marker's corners are moved 50 px sideways (≈ 10 cm) (a print in the wrong place:
    // still a perfect square, so its own pose passes every check),
    let moved: Vec<RawMarker> = frame
        .raw
        .iter()
        .map(|r| RawMarker {
            id: r.id,
            corners_px: if r.id == 1 {
                r.corners_px.map(|c| c + Vector2::new(50.0, 0.0))
            } else {
                r.corners_px
            },
        })
        .collect();
    let alone: Vec<RawMarker> = frame.raw.iter().filter(|r| r.id == 0).copied().collect();
    let with_moved = det.poses_from_corners(&moved, Some(&r_nb)).expect("poses");
    let large_only = det.poses_from_corners(&alone, Some(&r_nb)).expect("poses");
    // THEN it is still accepted as a marker but the pad pose is the large marker's alone,
    assert!(with_moved.markers.iter().any(|m| m.id == 1));
    let p = with_moved.pad.expect("pad");
    assert_eq!(p.ids, vec![0]);
    assert_eq!(Some(&p), large_only.pad.as_ref());
    // AND fusing it would have moved the pad by far more than the accuracy bound (the gate
    // is what keeps it out): with the gate opened wide, the fused origin moves.
    let mut open = MarkerDetector::new(
        &cam,
        &pad,
        DetectorConfig {
            fusion_gate_frac: 10.0,
            max_reprojection_error_px: 50.0,
            ..full_frame()
        },
    )
    .expect("detector");
    let fused = open.poses_from_corners(&moved, Some(&r_nb)).expect("poses");
    let q = fused.pad.expect("pad");
    assert_eq!(q.ids, vec![0, 1]);
    // (The pose rotates about the large marker to meet the moved one, so the 6-DoF origin —
    // the small marker's place — moves by centimetres.)
    let shift = (q.position_cam_m - p.position_cam_m).norm();
    assert!(shift > 2.0 * bound(1.1), "shift {shift} m");
}

#[test]
fn dictionaries_with_ids_beyond_255_work_end_to_end() {
    let cam = CameraConfig::default();
    for (dictionary, large, small) in [
        ("4X4_1000", 300, 777),
        ("ARUCO_ORIGINAL", 1000, 256),
        ("APRILTAG_36h11", 586, 411),
    ] {
        let pad = PadConfig {
            dictionary: dictionary.into(),
            markers: vec![
                PadMarker {
                    id: large,
                    size_m: 0.32,
                    center_north_m: 0.30,
                    center_east_m: 0.0,
                },
                PadMarker {
                    id: small,
                    size_m: 0.08,
                    center_north_m: 0.0,
                    center_east_m: 0.0,
                },
            ],
        };
        let mut renderer =
            SyntheticCamera::new(&cam, &pad, RenderConfig::default(), 9).expect("renderer");
        let mut det = MarkerDetector::new(&cam, &pad, full_frame()).expect("detector");
        let mut replay = MarkerDetector::new(&cam, &pad, full_frame()).expect("detector");
        let x = vehicle_at(&cam, &Vector3::new(0.15, 0.0, 0.0), 1.0, 0.12, 0.05, -0.7);
        let label = dictionary.to_string();
        let (frame, _) = check_frame(&cam, &pad, &mut renderer, &mut det, &x, &label);
        let mut ids: Vec<i32> = frame.markers.iter().map(|m| m.id).collect();
        ids.sort_unstable();
        let mut want = vec![large, small];
        want.sort_unstable();
        assert_eq!(ids, want, "{label}");
        let p = frame.pad.as_ref().expect("pad");
        assert_eq!(p.seed_id, large, "{label}");
        let r_nb = rotation_matrix(x[state::PHI], x[state::THETA], x[state::PSI]);
        let obs = det.pad_observation(p, 0.25).expect("pad detector");
        assert_eq!(obs.id, large);
        // The recorded corners (ids included) reproduce the frame.
        let again = replay
            .poses_from_corners(&frame.raw, Some(&r_nb))
            .expect("poses");
        assert_eq!(format!("{:?}", again.pad), format!("{:?}", frame.pad));
    }
}
