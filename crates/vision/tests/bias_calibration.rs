//! Extrinsic/bias calibration from images with known marker poses: frames rendered by a camera
//! whose real mount differs from the nominal one are detected with the nominal extrinsics, and
//! the least-squares fit recovers the mount rotation and offset.

use quadd_dynamics::kinematics::rotation_matrix;
use quadd_dynamics::state::{self, State};
use quadd_vision::calibrate::calibrate_position_bias;
use quadd_vision::camera::{CameraConfig, ExtrinsicsConfig};
use quadd_vision::detect::{DetectorConfig, MarkerDetector};
use quadd_vision::pad::PadConfig;
use quadd_vision::render::{RenderConfig, SyntheticCamera};

#[test]
fn mount_rotation_and_offset_are_recovered_from_known_poses() {
    let nominal = CameraConfig::default();
    let actual = CameraConfig {
        extrinsics: ExtrinsicsConfig {
            mount_rpy_rad: [0.03, -0.02, 0.015],
            offset_body_m: [0.012, -0.008, 0.05],
        },
        ..nominal
    };
    let pad = PadConfig::default();
    let mut renderer =
        SyntheticCamera::new(&actual, &pad, RenderConfig::default(), 7).expect("renderer");
    let mut det = MarkerDetector::new(
        &nominal,
        &pad,
        DetectorConfig {
            roi_tracking: false,
            ..DetectorConfig::default()
        },
    )
    .expect("detector");
    let e_nom = nominal.extrinsics();
    let e_act = actual.extrinsics();
    let (mut measured, mut truth) = (Vec::new(), Vec::new());
    for &h in &[0.6, 0.9, 1.3, 1.8] {
        for &(n, e, phi, theta, psi) in &[
            (0.0, 0.0, 0.0, 0.0, 0.0),
            (0.15, -0.1, 0.08, 0.0, 0.5),
            (-0.1, 0.12, 0.0, -0.1, -0.4),
            (0.2, 0.15, -0.06, 0.06, 1.2),
            (-0.15, -0.15, 0.1, 0.1, 2.5),
        ] {
            let target = i32::from(h < 1.0);
            let c = pad.marker_center_ned(pad.marker(target).expect("pad"));
            let mut x = State::zeros();
            x[state::X] = c.x + n * h;
            x[state::Y] = c.y + e * h;
            x[state::Z] = -h;
            x[state::PHI] = phi;
            x[state::THETA] = theta;
            x[state::PSI] = psi;
            let img = renderer.render(&x).expect("render").clone();
            let r_nb = rotation_matrix(phi, theta, psi);
            let f = det.detect(&img, Some(&r_nb), None).expect("detect");
            let Some(m) = f.best_marker() else { continue };
            let centre = pad.marker_center_ned(pad.marker(m.id).expect("pad"));
            let p_body = r_nb.transpose() * (centre - state::position(&x));
            measured.push(m.position_cam_m);
            truth.push(e_nom.body_point_to_camera(&p_body));
        }
    }
    assert!(measured.len() >= 15, "only {} detections", measured.len());
    let cal = calibrate_position_bias(&measured, &truth, true).expect("fit");
    // measured = R_actᵀ R_nom · truth + R_actᵀ (o_nom − o_act).
    let r_true = e_act.r_body_camera.transpose() * e_nom.r_body_camera;
    let b_true = e_act.r_body_camera.transpose() * (e_nom.offset_body_m - e_act.offset_body_m);
    let ang = (((cal.rotation.transpose() * r_true).trace() - 1.0) / 2.0)
        .clamp(-1.0, 1.0)
        .acos();
    eprintln!(
        "{cal:?}\nrotation error {:.3}°, bias error {:.4} m",
        ang.to_degrees(),
        (cal.bias_m - b_true).norm()
    );
    assert!(
        ang.to_degrees() < 0.3,
        "rotation error {}°",
        ang.to_degrees()
    );
    assert!(
        (cal.bias_m - b_true).norm() < 0.004,
        "bias {:?} vs {:?}",
        cal.bias_m,
        b_true
    );
    assert!(cal.rms_after_m < cal.rms_before_m / 3.0, "{cal:?}");
}
