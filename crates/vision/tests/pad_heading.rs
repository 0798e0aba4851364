//! Round trip through OpenCV: a pad turned and moved in NED, rendered at its pose, detected,
//! and its heading read back from the marker rotation (issue 16).

#![allow(missing_docs, clippy::unwrap_used, reason = "test binary")]

use quadd_dynamics::kinematics::{rotation_matrix, wrap_angle};
use quadd_dynamics::state::{self, State};
use quadd_vision::camera::CameraConfig;
use quadd_vision::detect::{DetectorConfig, MarkerDetector};
use quadd_vision::pad::{PadConfig, PadPose, pad_heading_ned};
use quadd_vision::render::{RenderConfig, SyntheticCamera};

#[test]
fn a_turned_moved_pad_rendered_at_its_pose_is_detected_there_and_its_heading_recovered() {
    let cam = CameraConfig::default();
    let pad = PadConfig::default();
    let mut renderer = SyntheticCamera::new(&cam, &pad, RenderConfig::default(), 3).unwrap();
    let r_bc = cam.extrinsics().r_body_camera;
    for (pose, yaw_vehicle) in [
        (
            PadPose {
                north_m: 2.0,
                east_m: -1.0,
                yaw_rad: 0.7,
            },
            0.0,
        ),
        (
            PadPose {
                north_m: -0.5,
                east_m: 3.0,
                yaw_rad: -2.5,
            },
            1.0,
        ),
        (
            PadPose {
                north_m: 0.0,
                east_m: 0.0,
                yaw_rad: 3.0,
            },
            -3.0,
        ),
    ] {
        // The vehicle 1.5 m above a point 10 cm beside the pad's origin, slightly tilted.
        let mut x = State::zeros();
        x[state::X] = pose.north_m + 0.1;
        x[state::Y] = pose.east_m - 0.05;
        x[state::Z] = -1.5;
        x[state::PHI] = 0.03;
        x[state::THETA] = -0.02;
        x[state::PSI] = yaw_vehicle;
        // A fresh detector: no region of interest carried over from the previous pose.
        let mut detector = MarkerDetector::new(&cam, &pad, DetectorConfig::default()).unwrap();
        let img = renderer.render_with_pad(&x, &pose).unwrap().clone();
        let r_nb = rotation_matrix(x[state::PHI], x[state::THETA], x[state::PSI]);
        let det = detector.detect(&img, Some(&r_nb), None).unwrap();
        let large = det
            .markers
            .iter()
            .find(|m| m.id == 0)
            .expect("the large marker is seen");
        let psi = pad_heading_ned(&r_nb, &r_bc, &large.r_cam_marker).unwrap();
        assert!(
            wrap_angle(psi - pose.yaw_rad).abs() < 1f64.to_radians(),
            "heading {psi} vs {}",
            pose.yaw_rad
        );
        // The large marker's centre is where the pad's pose puts it (0.30 m along pad north).
        let m = pad.marker(0).unwrap();
        let truth = pose.origin_ned() + pose.r_ned_pad() * pad.marker_center_ned(m);
        let seen = state::position(&x) + large.position_ned_m(&r_nb);
        assert!((seen - truth).norm() < 0.02, "marker at {seen} vs {truth}");
    }
}
