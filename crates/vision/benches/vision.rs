//! Hot paths of the vision pipeline: render, full-frame and ROI-tracked detection + pose,
//! Mahony update, Kalman predict + update, and the pose from corners (nalgebra against
//! OpenCV, per marker and fused).

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Matrix3, Vector3};
use opencv::prelude::*;
use quadd_dynamics::sensors::ImuSample;
use quadd_dynamics::state::{self, State};
use quadd_vision::camera::CameraConfig;
use quadd_vision::detect::{CornerRefinement, DetectorConfig, MarkerDetector};
use quadd_vision::kalman::{KalmanConfig, KalmanFilter};
use quadd_vision::mahony::{Mahony, MahonyConfig};
use quadd_vision::pad::PadConfig;
use quadd_vision::render::{RenderConfig, SyntheticCamera};

fn hover() -> State {
    let mut x = State::zeros();
    x[state::X] = -0.1;
    x[state::Y] = 0.05;
    x[state::Z] = -1.5;
    x[state::PHI] = 0.05;
    x[state::PSI] = 0.3;
    x
}

fn bench_render(c: &mut Criterion) {
    if std::env::var("QV_THREADS").is_ok() {
        opencv::core::set_num_threads(
            std::env::var("QV_THREADS")
                .ok()
                .and_then(|v| v.parse().ok())
                .unwrap_or(1),
        )
        .expect("threads");
    }
    let cam = CameraConfig::default();
    let pad = PadConfig::default();
    let mut r = SyntheticCamera::new(&cam, &pad, RenderConfig::default(), 1).expect("renderer");
    let x = hover();
    c.bench_function("render_640x480", |b| {
        b.iter(|| {
            r.render(black_box(&x))
                .map(MatTraitConst::rows)
                .expect("render")
        });
    });
    // Worst case: 0.3 m over the small marker, the pad fills the frame.
    let mut low = x;
    low[state::X] = 0.0;
    low[state::Y] = 0.0;
    low[state::Z] = -0.3;
    c.bench_function("render_640x480_pad_fills_frame", |b| {
        b.iter(|| {
            r.render(black_box(&low))
                .map(MatTraitConst::rows)
                .expect("render")
        });
    });
    let mut blur = SyntheticCamera::new(
        &cam,
        &pad,
        RenderConfig {
            blur_sigma_px: 0.7,
            ..RenderConfig::default()
        },
        1,
    )
    .expect("renderer");
    c.bench_function("render_640x480_blur", |b| {
        b.iter(|| {
            blur.render(black_box(&x))
                .map(MatTraitConst::rows)
                .expect("render")
        });
    });
    let dist_cam = CameraConfig {
        intrinsics: quadd_vision::camera::Intrinsics {
            distortion: [-0.12, 0.03, 0.0, 0.0, 0.0],
            ..Default::default()
        },
        ..cam
    };
    let mut dist =
        SyntheticCamera::new(&dist_cam, &pad, RenderConfig::default(), 1).expect("renderer");
    c.bench_function("render_640x480_distortion", |b| {
        b.iter(|| {
            dist.render(black_box(&x))
                .map(MatTraitConst::rows)
                .expect("render")
        });
    });
}

fn bench_detect(c: &mut Criterion) {
    let cam = CameraConfig::default();
    let pad = PadConfig::default();
    let mut r = SyntheticCamera::new(&cam, &pad, RenderConfig::default(), 1).expect("renderer");
    let x = hover();
    let img = r.render(&x).expect("render").clone();
    let r_nb =
        quadd_dynamics::kinematics::rotation_matrix(x[state::PHI], x[state::THETA], x[state::PSI]);
    for (name, cfg) in [
        (
            "detect_full_frame",
            DetectorConfig {
                roi_tracking: false,
                ..DetectorConfig::default()
            },
        ),
        (
            // The corners of before the border-edge fits (issue 26), for comparison.
            "detect_full_frame_subpixel_corners",
            DetectorConfig {
                roi_tracking: false,
                refinement: CornerRefinement::Subpixel,
                ..DetectorConfig::default()
            },
        ),
        (
            "detect_full_frame_opencv_default_thresholds",
            DetectorConfig {
                roi_tracking: false,
                adaptive_thresh_win: [3, 23, 10],
                ..DetectorConfig::default()
            },
        ),
        (
            "detect_full_frame_aruco3",
            DetectorConfig {
                roi_tracking: false,
                use_aruco3: true,
                ..DetectorConfig::default()
            },
        ),
    ] {
        let mut det = MarkerDetector::new(&cam, &pad, cfg).expect("detector");
        assert!(
            det.detect(&img, Some(&r_nb), None)
                .expect("detect")
                .best
                .is_some(),
            "{name}"
        );
        c.bench_function(name, |b| {
            b.iter(|| {
                det.detect(black_box(&img), Some(&r_nb), None)
                    .expect("detect")
                    .best
            });
        });
    }
    for (name, refinement) in [
        ("detect_roi_tracked", CornerRefinement::Edges),
        (
            "detect_roi_tracked_subpixel_corners",
            CornerRefinement::Subpixel,
        ),
    ] {
        let cfg = DetectorConfig {
            refinement,
            ..DetectorConfig::default()
        };
        let mut det = MarkerDetector::new(&cam, &pad, cfg).expect("detector");
        assert!(
            det.detect(&img, Some(&r_nb), Some(&x))
                .expect("detect")
                .best
                .is_some()
        );
        c.bench_function(name, |b| {
            b.iter(|| {
                let f = det
                    .detect(black_box(&img), Some(&r_nb), Some(&x))
                    .expect("detect");
                assert!(matches!(f.search, quadd_vision::detect::SearchMode::Roi(_)));
                f.best
            });
        });
    }
}

fn bench_filters(c: &mut Criterion) {
    let mut m = Mahony::new(MahonyConfig::default()).expect("mahony");
    let mut s = ImuSample {
        t: 0.0,
        gyro: Vector3::new(0.01, -0.02, 0.03),
        accel: Vector3::new(0.1, -0.2, -9.8),
        mag: Vector3::new(0.35, 0.01, 0.35),
    };
    c.bench_function("mahony_update", |b| {
        b.iter(|| {
            s.t += 0.005;
            m.step(black_box(&s), 0.005);
        });
    });
    let mut kf = KalmanFilter::new(KalmanConfig::default(), 0.0).expect("kalman");
    let mut t = 0.0;
    let z = Vector3::new(0.0, 0.0, 0.0);
    c.bench_function("kalman_predict_update", |b| {
        b.iter(|| {
            t += 0.005;
            kf.predict(t, black_box(&Vector3::new(0.01, 0.0, -0.02)))
                .expect("predict");
            kf.update_position(t, black_box(&z), 0.01).expect("update")
        });
    });
    let mut kf = KalmanFilter::new(KalmanConfig::default(), 0.0).expect("kalman");
    let mut t = 0.0;
    c.bench_function("kalman_predict_delayed_update_10_steps", |b| {
        b.iter(|| {
            t += 0.005;
            kf.predict(t, black_box(&Vector3::new(0.01, 0.0, -0.02)))
                .expect("predict");
            kf.update_position(t - 0.0475, black_box(&z), 0.01)
                .expect("update")
        });
    });
    let _ = Matrix3::<f64>::identity();
}

/// The pose from corners: IPPE-square for one marker and the fused pad refinement, in nalgebra
/// (`quadd_vision::pnp`, what the detector runs) against OpenCV 4.6's `solvePnPGeneric` and
/// `solvePnPRefineLM` on the same points (what it ran before), and the detector's whole pose
/// stage on recorded corners (both markers, the checks, the fusion).
fn bench_pose(c: &mut Criterion) {
    use opencv::calib3d;
    use opencv::core::{self as cvcore, Mat, Point2d, Point2f, Point3d, Point3f, Vector};
    use quadd_vision::pnp;

    let cam = CameraConfig::default();
    let pad = PadConfig::default();
    let intr = cam.intrinsics;
    let mut r = SyntheticCamera::new(&cam, &pad, RenderConfig::default(), 1).expect("renderer");
    let x = hover();
    let img = r.render(&x).expect("render").clone();
    let r_nb =
        quadd_dynamics::kinematics::rotation_matrix(x[state::PHI], x[state::THETA], x[state::PSI]);
    let mut det = MarkerDetector::new(
        &cam,
        &pad,
        DetectorConfig {
            roi_tracking: false,
            ..DetectorConfig::default()
        },
    )
    .expect("detector");
    let frame = det.detect(&img, Some(&r_nb), None).expect("detect");
    assert!(
        frame.raw.len() >= 2 && frame.pad.is_some(),
        "both markers and a pad pose"
    );
    let big = frame
        .raw
        .iter()
        .find(|m| m.id == pad.markers[0].id)
        .expect("marker");
    let half32 = (0.5 * pad.markers[0].size_m) as f32;
    let corners = big.corners_px;

    c.bench_function("pose_ippe_square_rust", |b| {
        b.iter(|| pnp::ippe_square(black_box(&intr), f64::from(half32), black_box(&corners)));
    });
    let (k, dist) = (
        intr.camera_matrix_mat().expect("K"),
        intr.distortion_mat().expect("dist"),
    );
    let obj: Vector<Point3f> = [
        (-half32, half32),
        (half32, half32),
        (half32, -half32),
        (-half32, -half32),
    ]
    .iter()
    .map(|&(a, b)| Point3f::new(a, b, 0.0))
    .collect();
    let img_pts: Vector<Point2f> = corners
        .iter()
        .map(|p| Point2f::new(p.x as f32, p.y as f32))
        .collect();
    let (mut rvecs, mut tvecs, mut reproj) =
        (Vector::<Mat>::new(), Vector::<Mat>::new(), Mat::default());
    c.bench_function("pose_ippe_square_opencv", |b| {
        b.iter(|| {
            calib3d::solve_pnp_generic(
                black_box(&obj),
                black_box(&img_pts),
                &k,
                &dist,
                &mut rvecs,
                &mut tvecs,
                false,
                calib3d::SolvePnPMethod::SOLVEPNP_IPPE_SQUARE,
                &cvcore::no_array(),
                &cvcore::no_array(),
                &mut reproj,
            )
            .expect("ippe")
        });
    });

    // The fused problem of this frame: every marker's corners, relative to the pad origin,
    // seeded with the big marker's pose moved there.
    let mut fobj = Vec::new();
    let mut fimg = Vec::new();
    for m in &frame.raw {
        let pm = pad.marker(m.id).expect("pad marker");
        let h = 0.5 * pm.size_m;
        let c = Vector3::new(pm.center_east_m, pm.center_north_m, 0.0);
        for (p, u) in pnp::square_corners(h).iter().zip(&m.corners_px) {
            fobj.push(c + p);
            fimg.push(*u);
        }
    }
    let seed = frame.best_marker().expect("best");
    let c0 = pad
        .marker(seed.id)
        .map(|m| Vector3::new(m.center_east_m, m.center_north_m, 0.0))
        .expect("seed");
    let t0 = seed.position_cam_m - seed.r_cam_marker * c0;
    let rv0 = nalgebra::Rotation3::from_matrix_unchecked(seed.r_cam_marker).scaled_axis();
    c.bench_function("pose_fused_refine_lm_rust", |b| {
        b.iter(|| {
            pnp::refine_lm(
                black_box(&intr),
                &fobj,
                &fimg,
                rv0,
                t0,
                20,
                pnp::REFINE_STEP_TOLERANCE,
            )
        });
    });
    let o: Vector<Point3d> = fobj.iter().map(|p| Point3d::new(p.x, p.y, p.z)).collect();
    let i: Vector<Point2d> = fimg.iter().map(|p| Point2d::new(p.x, p.y)).collect();
    let crit = cvcore::TermCriteria::new(
        cvcore::TermCriteria_COUNT + cvcore::TermCriteria_EPS,
        20,
        f64::EPSILON,
    )
    .expect("criteria");
    c.bench_function("pose_fused_refine_lm_opencv", |b| {
        b.iter(|| {
            let mut rvec = Mat::from_slice(rv0.as_slice())
                .expect("r")
                .reshape(1, 3)
                .expect("r")
                .try_clone()
                .expect("r");
            let mut tvec = Mat::from_slice(t0.as_slice())
                .expect("t")
                .reshape(1, 3)
                .expect("t")
                .try_clone()
                .expect("t");
            calib3d::solve_pnp_refine_lm(
                black_box(&o),
                black_box(&i),
                &k,
                &dist,
                &mut rvec,
                &mut tvec,
                crit,
            )
            .expect("lm");
            rvec
        });
    });

    let raw = frame.raw.clone();
    let mut out = quadd_vision::detect::FrameDetections::empty();
    c.bench_function("pose_stage_recorded_corners", |b| {
        b.iter(|| {
            det.poses_from_corners_into(black_box(&raw), Some(&r_nb), &mut out)
                .expect("poses");
            out.pad.as_ref().map(|p| p.reprojection_error_px)
        });
    });
}

/// The rendered camera over a landing's descent (3 m to 0.25 m over a moving, turning pad,
/// with attitude), written into a caller's frame as the simulated world does: one iteration
/// is the 60 frames of the descent.
fn bench_render_landing(c: &mut Criterion) {
    use quadd_vision::pad::PadPose;
    let cam = CameraConfig::default();
    let pad = PadConfig::default();
    let mut r = SyntheticCamera::new(&cam, &pad, RenderConfig::default(), 1).expect("renderer");
    let frames: Vec<(State, PadPose)> = (0..60)
        .map(|k| {
            let s = f64::from(k) / 59.0;
            let mut x = State::zeros();
            x[state::Z] = -(3.0 - 2.75 * s);
            x[state::X] = 0.3 * (7.0 * s).sin();
            x[state::PHI] = 0.1 * (11.0 * s).cos();
            x[state::PSI] = 1.5 * s;
            let p = PadPose {
                north_m: 0.05 * s,
                east_m: 0.0,
                yaw_rad: 0.2 * s,
            };
            (x, p)
        })
        .collect();
    let mut out = opencv::core::Mat::default();
    c.bench_function("render_into_landing_descent_60_frames", |b| {
        b.iter(|| {
            for (x, p) in &frames {
                r.render_with_pad_into(black_box(x), p, &mut out)
                    .expect("render");
            }
        });
    });
}

criterion_group!(
    benches,
    bench_render,
    bench_detect,
    bench_filters,
    bench_pose
);
criterion_group!(render_landing, bench_render_landing);
criterion_main!(benches, render_landing);
