//! The whole loop on simulated data: a known smooth trajectory → IMU, barometer and rendered
//! camera frames (with latency) → detector → estimator, compared against the truth.

use nalgebra::Vector3;
use quadd_dynamics::kinematics::rotation_matrix;
use quadd_dynamics::sensors::{BaroConfig, Barometer, Imu, ImuConfig, ImuSample};
use quadd_dynamics::state::{self, State};
use quadd_vision::VisionError;
use quadd_vision::camera::CameraConfig;
use quadd_vision::detect::{DetectorConfig, MarkerDetector};
use quadd_vision::estimator::{Estimator, EstimatorConfig};
use quadd_vision::pad::PadConfig;
use quadd_vision::render::{RenderConfig, SyntheticCamera};

/// Truth: position, velocity, acceleration (NED), Euler angles and their rates, in closed form.
fn truth(t: f64) -> (State, Vector3<f64>) {
    let p = Vector3::new(
        0.3 * (0.5 * t).sin(),
        0.2 * (0.4 * t).cos(),
        -1.5 + 0.1 * (0.3 * t).sin(),
    );
    let v = Vector3::new(
        0.15 * (0.5 * t).cos(),
        -0.08 * (0.4 * t).sin(),
        0.03 * (0.3 * t).cos(),
    );
    let a = Vector3::new(
        -0.075 * (0.5 * t).sin(),
        -0.032 * (0.4 * t).cos(),
        -0.009 * (0.3 * t).sin(),
    );
    let e = Vector3::new(
        0.05 * t.sin(),
        0.04 * (0.7 * t).cos(),
        0.3 + 0.1 * (0.2 * t).sin(),
    );
    let ed = Vector3::new(
        0.05 * t.cos(),
        -0.028 * (0.7 * t).sin(),
        0.02 * (0.2 * t).cos(),
    );
    // Body rates from Euler rates (inverse of eq. 8).
    let (sf, cf) = e.x.sin_cos();
    let (st, ct) = e.y.sin_cos();
    let w = Vector3::new(
        ed.x - ed.z * st,
        ed.y * cf + ed.z * sf * ct,
        -ed.y * sf + ed.z * cf * ct,
    );
    (state::from_parts(&p, &v, &e, &w), a)
}

#[test]
fn estimator_tracks_the_truth_through_the_full_vision_loop() {
    let cam = CameraConfig::default();
    let pad = PadConfig::default();
    let mut renderer =
        SyntheticCamera::new(&cam, &pad, RenderConfig::default(), 21).expect("renderer");
    let mut det = MarkerDetector::new(&cam, &pad, DetectorConfig::default()).expect("detector");
    let mut imu = Imu::new(ImuConfig::default(), 21);
    let mut baro = Barometer::new(BaroConfig::default(), 21);
    let mut est = Estimator::new(EstimatorConfig::default()).expect("estimator");
    let dt = 0.005;
    let latency_steps = 10; // 50 ms from exposure to detection
    let mut pending: Vec<(usize, quadd_vision::estimator::MarkerObservation)> = Vec::new();
    let (mut se_p, mut se_v, mut max_att, mut n) = (0.0, 0.0, 0.0f64, 0);
    let mut se_axis = Vector3::zeros();
    for k in 0..=3000usize {
        let t = k as f64 * dt;
        let (x, a) = truth(t);
        let s = imu.sample(t, &x, &(a - Vector3::new(0.0, 0.0, 9.81)), dt);
        est.update_imu(&s).expect("imu");
        if k % 4 == 0 {
            est.update_baro(&baro.sample(t, &x)).expect("baro");
        }
        // Camera at 200/7 ≈ 28.6 Hz: capture now, deliver `latency_steps` later.
        if k % 7 == 0 {
            let img = renderer.render(&x).expect("render").clone();
            let r_cap = est.attitude_at(t).expect("attitude");
            let predicted = est.estimate(t).state;
            let f = det
                .detect(&img, Some(&r_cap), Some(&predicted))
                .expect("detect");
            if let Some(m) = f.best_marker() {
                pending.push((
                    k + latency_steps,
                    det.observation(m, t).expect("pad marker"),
                ));
            }
        }
        while pending.first().is_some_and(|(due, _)| *due <= k) {
            let (_, obs) = pending.remove(0);
            est.update_marker(&obs).expect("marker");
        }
        if t > 3.0 {
            let e = est.estimate(t);
            assert!((e.t - t).abs() < 1e-12, "estimate time {} vs {t}", e.t);
            let dp = state::position(&e.state) - state::position(&x);
            se_p += dp.norm_squared();
            se_axis += dp.component_mul(&dp);
            se_v += (state::velocity(&e.state) - state::velocity(&x)).norm_squared();
            let r_est = rotation_matrix(
                e.state[state::PHI],
                e.state[state::THETA],
                e.state[state::PSI],
            );
            let r_true = rotation_matrix(x[state::PHI], x[state::THETA], x[state::PSI]);
            let c = ((r_est.transpose() * r_true).trace() - 1.0) / 2.0;
            max_att = max_att.max(c.clamp(-1.0, 1.0).acos().to_degrees());
            assert!(e.marker_visible, "t = {t}: marker lost");
            assert!(e.time_since_fix_s < 0.2);
            assert!(e.state.iter().all(|v| v.is_finite()));
            let rate_err = (state::body_rates(&e.state) - state::body_rates(&x)).norm();
            assert!(rate_err < 0.05, "t = {t}: body-rate error {rate_err}");
            n += 1;
        }
    }
    let rms_p = (se_p / f64::from(n)).sqrt();
    let rms_v = (se_v / f64::from(n)).sqrt();
    let s = est.stats();
    let rms_axis = (se_axis / f64::from(n)).map(f64::sqrt);
    eprintln!(
        "rms position {rms_p:.4} m (per axis {:.4} {:.4} {:.4}), rms velocity {rms_v:.4} m/s, max attitude error {max_att:.2}°, stats {s:?}",
        rms_axis.x, rms_axis.y, rms_axis.z
    );
    assert!(rms_p < 0.02, "position RMS {rms_p} m");
    assert!(rms_v < 0.06, "velocity RMS {rms_v} m/s");
    assert!(max_att < 1.5, "attitude error {max_att}°");
    assert!(s.marker_applied > 350, "{s:?}");
    assert_eq!(s.imu_rejected, 0);
}

#[test]
fn nan_imu_samples_are_rejected_and_counted() {
    let mut est = Estimator::new(EstimatorConfig::default()).expect("estimator");
    let good = |t: f64| ImuSample {
        t,
        gyro: Vector3::zeros(),
        accel: Vector3::new(0.0, 0.0, -9.81),
        mag: Vector3::new(0.35, 0.0, 0.35),
    };
    for k in 0..100 {
        est.update_imu(&good(f64::from(k) * 0.005))
            .expect("good sample");
    }
    let before = est.estimate(0.495);
    let mut bad = good(0.5);
    bad.accel.y = f64::NAN;
    assert!(matches!(
        est.update_imu(&bad),
        Err(VisionError::NonFinite(_))
    ));
    bad = good(0.5);
    bad.gyro.z = f64::INFINITY;
    assert!(est.update_imu(&bad).is_err());
    bad = good(f64::NAN);
    assert!(est.update_imu(&bad).is_err());
    let after = est.estimate(0.495);
    assert_eq!(after.stats.imu_rejected, 3);
    assert_eq!(
        after.state, before.state,
        "rejected samples must not move the state"
    );
    // And the filter keeps working.
    est.update_imu(&good(0.5)).expect("good sample");
    let e = est.estimate(0.5);
    assert!(e.state.iter().all(|v| v.is_finite()));
    assert_eq!(e.stats.imu_accepted, 101);
    assert!(!e.marker_visible && e.time_since_fix_s.is_infinite());
}

fn hover_imu(t: f64) -> ImuSample {
    ImuSample {
        t,
        gyro: Vector3::zeros(),
        accel: Vector3::new(0.0, 0.0, -9.81),
        mag: Vector3::new(0.35, 0.0, 0.35),
    }
}

fn observation(t: f64, vehicle: Vector3<f64>) -> quadd_vision::estimator::MarkerObservation {
    // Level, heading north: body axes = NED axes; marker 1 sits at the pad origin.
    quadd_vision::estimator::MarkerObservation {
        t,
        id: 1,
        marker_body_m: -vehicle,
        marker_offset_ned_m: Vector3::zeros(),
        std_m: 0.01,
        reprojection_error_px: 0.1,
    }
}

#[test]
fn marker_outliers_are_gated_counted_and_do_not_move_the_estimate() {
    let mut est = Estimator::new(EstimatorConfig::default()).expect("estimator");
    let truth = Vector3::new(0.2, -0.1, -1.5);
    for k in 0..400 {
        let t = f64::from(k) * 0.005;
        est.update_imu(&hover_imu(t)).expect("imu");
        if k % 7 == 0 {
            est.update_marker(&observation(t - 0.02_f64.min(t), truth))
                .expect("marker");
        }
    }
    let before = est.estimate(1.995);
    assert!(
        (state::position(&before.state) - truth).norm() < 0.01,
        "{:?}",
        before.state
    );
    assert!(before.marker_visible && before.last_marker_id == Some(1));
    let out = est
        .update_marker(&observation(1.99, truth + Vector3::new(0.8, 0.0, 0.0)))
        .expect("marker");
    assert!(
        matches!(out, quadd_vision::kalman::UpdateOutcome::Gated { .. }),
        "{out:?}"
    );
    let after = est.estimate(1.995);
    assert_eq!(after.stats.marker_gated, 1);
    assert!((state::position(&after.state) - state::position(&before.state)).norm() < 1e-12);
    // Non-finite observations are errors and counted.
    let mut bad = observation(1.99, truth);
    bad.marker_body_m.x = f64::NAN;
    assert!(est.update_marker(&bad).is_err());
    assert_eq!(est.stats().marker_rejected, 1);
    // Without fixes the marker stops being visible after the timeout.
    for k in 400..500 {
        est.update_imu(&hover_imu(f64::from(k) * 0.005))
            .expect("imu");
    }
    let late = est.estimate(2.495);
    assert!(
        !late.marker_visible && late.time_since_fix_s > 0.3,
        "{late:?}"
    );
}

#[test]
fn the_loop_is_deterministic_per_seed() {
    let run = |seed: u64| {
        let cam = CameraConfig::default();
        let pad = PadConfig::default();
        let mut renderer =
            SyntheticCamera::new(&cam, &pad, RenderConfig::default(), seed).expect("renderer");
        let mut det = MarkerDetector::new(&cam, &pad, DetectorConfig::default()).expect("detector");
        let mut imu = Imu::new(ImuConfig::default(), seed);
        let mut est = Estimator::new(EstimatorConfig::default()).expect("estimator");
        let mut trace = Vec::new();
        for k in 0..300usize {
            let t = k as f64 * 0.005;
            let (x, a) = truth(t);
            est.update_imu(&imu.sample(t, &x, &(a - Vector3::new(0.0, 0.0, 9.81)), 0.005))
                .expect("imu");
            if k % 7 == 0 {
                let img = renderer.render(&x).expect("render").clone();
                let f = det
                    .detect(
                        &img,
                        est.attitude_at(t).as_ref(),
                        Some(&est.estimate(t).state),
                    )
                    .expect("detect");
                if let Some(m) = f.best_marker() {
                    est.update_marker(&det.observation(m, t).expect("pad"))
                        .expect("marker");
                }
            }
            trace.push(est.estimate(t).state);
        }
        trace
    };
    let a = run(5);
    assert_eq!(a, run(5));
    assert_ne!(a, run(6));
}

#[test]
fn an_imu_gap_is_bridged_not_fatal() {
    let mut est = Estimator::new(EstimatorConfig::default()).expect("estimator");
    for k in 0..200 {
        est.update_imu(&hover_imu(f64::from(k) * 0.005))
            .expect("imu");
    }
    let before = est.estimate(0.995);
    // 1.5 s without samples, then the stream resumes.
    for k in 500..700 {
        est.update_imu(&hover_imu(f64::from(k) * 0.005))
            .expect("imu after the gap");
    }
    let after = est.estimate(3.495);
    assert_eq!(after.stats.imu_gaps, 1);
    assert_eq!(after.stats.imu_accepted, 400);
    assert!((after.t - 3.495).abs() < 1e-9);
    assert!(after.position_cov.trace() > before.position_cov.trace());
    assert!(after.state.iter().all(|v| v.is_finite()));
}
