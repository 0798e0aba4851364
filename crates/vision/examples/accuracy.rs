//! Detector accuracy table by range and tilt, and the per-frame detection time, on rendered
//! frames of the default pad (issue 16: marker position error ≤ 1 % of range + 5 mm from 0.4 m
//! to 2.5 m with 15° tilt, ≤ 3 ms median per frame).
//!
//! `cargo run --release --locked -p quadd-vision --example accuracy [-- SEED [HIDDEN_ID...]]`
//! (`QV_REFINEMENT=subpixel` for the `cornerSubPix` corners instead of the border-edge fits)
//!
//! For each range r (camera centre to the aimed marker's centre, m) and tilt (vehicle roll/pitch
//! magnitude, in 4 azimuths × 3 headings × 3 small offsets of the optical axis), the camera is
//! placed at distance r from the marker it aims at (the large one from 0.7 m, the small one
//! below) and the frame is rendered with the default noise. Reported: for each marker's own pose
//! (IPPE-square + LM) and for the fused pad pose, the median and worst position error \[mm\],
//! the worst error as a fraction of the bound 1 % r + 5 mm, and the worst error along the optical
//! axis. Then the median/p95 time of `MarkerDetector::detect` per frame, full frame and with
//! ROI tracking, single-threaded OpenCV. The seeds and poses are not those of the tests.

use std::time::Instant;

use nalgebra::Vector3;
use quadd_dynamics::kinematics::rotation_matrix;
use quadd_dynamics::state::{self, State};
use quadd_vision::camera::CameraConfig;
use quadd_vision::detect::{CornerRefinement, DetectorConfig, MarkerDetector};
use quadd_vision::pad::PadConfig;
use quadd_vision::render::{RenderConfig, SyntheticCamera};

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
    let axis = r_nc * Vector3::z();
    // Camera centre at `range` back along the optical axis from the aim point.
    let c = aim - axis * range;
    let p = c - c0;
    x[state::X] = p.x;
    x[state::Y] = p.y;
    x[state::Z] = p.z;
    x
}

#[derive(Default)]
struct Cell {
    errs: Vec<f64>,
    worst_frac: f64,
    worst_axial: f64,
}

impl Cell {
    fn push(&mut self, err: f64, tol: f64, axial: f64) {
        self.errs.push(err);
        self.worst_frac = self.worst_frac.max(err / tol);
        if axial.abs() > self.worst_axial.abs() {
            self.worst_axial = axial;
        }
    }
    fn row(&mut self) -> String {
        if self.errs.is_empty() {
            return format!("{:>28}", "—");
        }
        self.errs.sort_by(f64::total_cmp);
        let med = self.errs[self.errs.len() / 2];
        let max = self.errs[self.errs.len() - 1];
        format!(
            "{:>3} {:>6.1} {:>6.1} {:>5.2} {:>6.1}",
            self.errs.len(),
            1e3 * med,
            1e3 * max,
            self.worst_frac,
            1e3 * self.worst_axial
        )
    }
}

fn main() {
    let mut args = std::env::args().skip(1);
    let seed: u64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(2027);
    let hidden: Vec<i32> = args.filter_map(|s| s.parse().ok()).collect();
    opencv::core::set_num_threads(1).expect("threads");
    let cam = CameraConfig::default();
    let pad = PadConfig::default();
    let render = RenderConfig::default();
    let mut renderer = SyntheticCamera::new(&cam, &pad, render, seed).expect("renderer");
    renderer.set_hidden_markers(&hidden).expect("hidden ids");
    // `QV_WINDOW_PX` overrides the sub-pixel refinement half-window (for the window study).
    let window = std::env::var("QV_WINDOW_PX")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(DetectorConfig::default().refinement_window_px);
    // `QV_REFINEMENT` (`edges`, `subpixel`, `contour`, `none`) overrides the corner refinement
    // (to compare them on the same frames).
    let refinement = match std::env::var("QV_REFINEMENT").as_deref() {
        Ok("subpixel") => CornerRefinement::Subpixel,
        Ok("contour") => CornerRefinement::Contour,
        Ok("none") => CornerRefinement::None,
        Ok("edges") | Err(_) => CornerRefinement::Edges,
        Ok(other) => panic!("QV_REFINEMENT: unknown refinement {other}"),
    };
    let mut det = MarkerDetector::new(
        &cam,
        &pad,
        DetectorConfig {
            roi_tracking: false,
            refinement,
            refinement_window_px: window,
            ..DetectorConfig::default()
        },
    )
    .expect("detector");
    println!("corner refinement {refinement:?}, sub-pixel half-window {window} px");
    let ranges = [0.4, 0.55, 0.7, 1.0, 1.25, 1.5, 1.75, 2.0, 2.25, 2.5];
    let tilts = [0.0, 7.5, 15.0];
    println!("seed {seed}, hidden markers {hidden:?}");
    println!(
        "{:>6} {:>5} | {:>36} | {:>36} | {:>36}",
        "range",
        "tilt",
        "marker: n med max err/bound axial [mm]",
        "pad:   n med max err/bound axial [mm]",
        "pad 6-DoF: n med max err/bound ax [mm]"
    );
    let mut full_times = Vec::new();
    let mut worst_pad: f64 = 0.0;
    for &r in &ranges {
        for &tilt_deg in &tilts {
            let mut marker_cell = Cell::default();
            let mut pad_cell = Cell::default();
            let mut six_cell = Cell::default();
            let aim_id = i32::from(r < 0.7);
            let aim = pad.marker_center_ned(pad.marker(aim_id).expect("pad marker"));
            for az in 0..4 {
                let a = f64::from(az) * std::f64::consts::FRAC_PI_2 + 0.4;
                let tilt = f64::to_radians(tilt_deg);
                let (phi, theta) = (tilt * a.cos(), tilt * a.sin());
                for &psi in &[0.25, 1.7, -2.6] {
                    for &(dn, de) in &[(0.0, 0.0), (0.013, -0.02), (-0.021, 0.008)] {
                        let target = aim + Vector3::new(dn, de, 0.0) * r;
                        let x = vehicle_at(&cam, &target, r, phi, theta, psi);
                        let img = renderer.render(&x).expect("render").clone();
                        let r_nb = rotation_matrix(phi, theta, psi);
                        let t0 = Instant::now();
                        let frame = det.detect(&img, Some(&r_nb), None).expect("detect");
                        full_times.push(t0.elapsed().as_secs_f64());
                        let (r_nc, c) = cam.extrinsics().camera_pose_ned(&x);
                        let axis = r_nc * Vector3::z();
                        for m in &frame.markers {
                            let pm = pad.marker(m.id).expect("pad marker");
                            let truth = pad.marker_center_ned(pm) - state::position(&x);
                            let e = m.position_ned_m(&r_nb) - truth;
                            let range = (pad.marker_center_ned(pm) - c).norm();
                            if m.id == aim_id {
                                marker_cell.push(e.norm(), 0.01 * range + 0.005, e.dot(&axis));
                            }
                        }
                        if let Some(p) = &frame.pad {
                            let truth = -state::position(&x);
                            let e = p.position_ned_m(&r_nb) - truth;
                            let e6 = r_nb * p.position_body_m - truth;
                            six_cell.push(e6.norm(), 0.01 * c.norm() + 0.005, e6.dot(&axis));
                            let range = c.norm();
                            let frac = e.norm() / (0.01 * range + 0.005);
                            worst_pad = worst_pad.max(frac);
                            pad_cell.push(e.norm(), 0.01 * range + 0.005, e.dot(&axis));
                        }
                    }
                }
            }
            println!(
                "{r:>6.2} {tilt_deg:>5.1} | {:>36} | {:>36} | {:>36}",
                marker_cell.row(),
                pad_cell.row(),
                six_cell.row()
            );
        }
    }
    // Per-frame time of the flown configuration: ROI tracking on a slow pass at 1.5 m, 15° tilt.
    let mut tracked = MarkerDetector::new(&cam, &pad, DetectorConfig::default()).expect("detector");
    let mut roi_times = Vec::new();
    for k in 0..300 {
        let t = f64::from(k) / 30.0;
        let (phi, theta, psi) = (0.26 * (0.7 * t).cos(), 0.1 * (0.5 * t).sin(), 0.3);
        let aim = Vector3::new(0.15 + 0.1 * (0.3 * t).sin(), 0.05, 0.0);
        let x = vehicle_at(&cam, &aim, 1.5, phi, theta, psi);
        let img = renderer.render(&x).expect("render").clone();
        let r_nb = rotation_matrix(phi, theta, psi);
        let t0 = Instant::now();
        let _ = tracked.detect(&img, Some(&r_nb), Some(&x)).expect("detect");
        roi_times.push(t0.elapsed().as_secs_f64());
    }
    let pct = |v: &mut Vec<f64>, q: f64| {
        v.sort_by(f64::total_cmp);
        1e3 * v[((v.len() - 1) as f64 * q).round() as usize]
    };
    println!("worst pad error / bound over the grid: {worst_pad:.2}");
    println!(
        "detect per frame, full frame ({} frames): median {:.2} ms, p95 {:.2} ms",
        full_times.len(),
        pct(&mut full_times, 0.5),
        pct(&mut full_times, 0.95)
    );
    println!(
        "detect per frame, ROI tracking ({} frames, 1.5 m pass): median {:.2} ms, p95 {:.2} ms (stats {:?})",
        roi_times.len(),
        pct(&mut roi_times, 0.5),
        pct(&mut roi_times, 0.95),
        tracked.stats()
    );
}
