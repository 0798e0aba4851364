//! Hot paths of the vision pipeline: render, full-frame and ROI-tracked detection + pose,
//! Mahony update, Kalman predict + update.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Matrix3, Vector3};
use opencv::prelude::*;
use quadd_dynamics::sensors::ImuSample;
use quadd_dynamics::state::{self, State};
use quadd_vision::camera::CameraConfig;
use quadd_vision::detect::{DetectorConfig, MarkerDetector};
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
    let mut det = MarkerDetector::new(&cam, &pad, DetectorConfig::default()).expect("detector");
    assert!(
        det.detect(&img, Some(&r_nb), Some(&x))
            .expect("detect")
            .best
            .is_some()
    );
    c.bench_function("detect_roi_tracked", |b| {
        b.iter(|| {
            let f = det
                .detect(black_box(&img), Some(&r_nb), Some(&x))
                .expect("detect");
            assert!(matches!(f.search, quadd_vision::detect::SearchMode::Roi(_)));
            f.best
        });
    });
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

criterion_group!(benches, bench_render, bench_detect, bench_filters);
criterion_group!(render_landing, bench_render_landing);
criterion_main!(benches, render_landing);
