//! Fits the projected camera's error model ([`quadd_sim::projected::ProjectedModel`]) to the
//! rendered pipeline, and checks the model against it.
//!
//! 1. Flies `LANDINGS` seeded landings with the rendered camera (seeds 9000…, not used by any
//!    test) and keeps the true vehicle state every 7th tick (≈ 29 Hz), so the viewpoints are
//!    the ones a landing really has: ranges from 3.5 m down to touchdown, tilts of manoeuvres.
//! 2. For each kept state renders a frame (the default renderer: 2 DN noise, distortion as
//!    configured), runs the flight stack's ArUco detector on it (full frame, its default
//!    options) and compares each found marker's corners with the exact projection of the pad.
//! 3. Fits: the inward corner bias (mean offset towards the quad's centre), the per-axis noise
//!    σ(s) = σ₀ + σ₁·100/s (least squares on the per-bin spread), and the logistic detection
//!    curve p(s) (maximum likelihood) over visible markers.
//! 4. Draws the same statistics from the projected camera with the fitted defaults on the same
//!    states, and the frame-delivery delay (delivery − capture) of a rendered and a projected
//!    landing, and prints both side by side.
//!
//! `cargo run --release --locked -p quadd-sim --example fit_projected_camera [LANDINGS]`

#![allow(
    clippy::unwrap_used,
    clippy::cast_precision_loss,
    clippy::print_stdout,
    reason = "a measurement script: a panic is the error report, counts are small"
)]

use std::fmt::Write as _;
use std::time::Instant;

use nalgebra::Vector2;
use quadd_dynamics::kinematics::rotation_matrix;
use quadd_dynamics::state::State;
use quadd_flight::stack::FlightStack;
use quadd_sim::projected::{ProjectedCamera, ProjectedMarker, ProjectedModel};
use quadd_sim::session::{Flow, Observer, Tick};
use quadd_sim::{CameraModel, VisionOptions, VisionScenario};
use quadd_vision::detect::{DetectorConfig, MarkerDetector, RawMarker};
use quadd_vision::pad::PadPose;
use quadd_vision::render::SyntheticCamera;

/// Keeps the true state every 7th tick and each frame's delivery delay.
#[derive(Default)]
struct Collect {
    states: Vec<State>,
    delays_s: Vec<f64>,
}

impl Observer for Collect {
    fn on_tick(&mut self, tick: &Tick<'_, FlightStack>) -> Flow {
        if tick.k.is_multiple_of(7)
            && let Some(x) = tick.truth
        {
            self.states.push(*x);
        }
        if let Some(tc) = tick.sensors.frame_capture_t {
            self.delays_s.push(tick.sensors.t - tc);
        }
        Flow::Continue
    }
}

fn fly(seed: u64, camera: CameraModel) -> Collect {
    let mut opts = VisionOptions::new(VisionScenario::Landing);
    opts.seed = seed;
    opts.config.camera = camera;
    let mut s = opts.session().unwrap();
    let mut c = Collect::default();
    s.run(&mut c).unwrap();
    c
}

/// One visible marker in one frame: its exact image and what the camera under test returned.
struct Sample {
    exact: ProjectedMarker,
    found: Option<[Vector2<f64>; 4]>,
}

/// Side bins [px] for the tables.
const BINS: [f64; 10] = [8.0, 16.0, 24.0, 32.0, 48.0, 64.0, 96.0, 128.0, 192.0, 400.0];

/// (inward offset, perpendicular offset) of each corner [px].
fn corner_errors(s: &Sample) -> Option<[(f64, f64); 4]> {
    let f = s.found?;
    let e = &s.exact.corners_px;
    let centre = e.iter().sum::<Vector2<f64>>() / 4.0;
    let mut out = [(0.0, 0.0); 4];
    for k in 0..4 {
        let inward = (centre - e[k]).try_normalize(1e-12)?;
        let perp = Vector2::new(-inward.y, inward.x);
        let d = f[k] - e[k];
        out[k] = (d.dot(&inward), d.dot(&perp));
    }
    Some(out)
}

struct Stats {
    bias_px: f64,
    /// Per bin: (lower edge [px], mean 100/s, n visible, n detected, detection rate, per-axis
    /// σ after removing the pooled bias, the bin's own inward bias).
    bins: Vec<(f64, f64, usize, usize, f64, f64, f64)>,
}

fn stats(samples: &[Sample]) -> Stats {
    let mut sum_in = 0.0_f64;
    let mut n_in = 0.0_f64;
    for s in samples.iter().filter(|s| s.exact.min_side_px >= 24.0) {
        if let Some(e) = corner_errors(s) {
            for (i, _) in e {
                sum_in += i;
                n_in += 1.0;
            }
        }
    }
    let bias = sum_in / n_in.max(1.0);
    let mut bins = Vec::new();
    for w in BINS.windows(2) {
        let in_bin: Vec<&Sample> = samples
            .iter()
            .filter(|s| s.exact.min_side_px >= w[0] && s.exact.min_side_px < w[1])
            .collect();
        let detected: Vec<&&Sample> = in_bin.iter().filter(|s| s.found.is_some()).collect();
        let (mut ss, mut n, mut inv, mut bin_in) = (0.0, 0.0, 0.0, 0.0);
        for s in &detected {
            inv += 100.0 / s.exact.min_side_px;
            for (i, p) in corner_errors(s).unwrap() {
                ss += (i - bias).powi(2) + p * p;
                bin_in += i;
                n += 2.0;
            }
        }
        let sigma = if n > 0.0 { (ss / n).sqrt() } else { f64::NAN };
        let rate = if in_bin.is_empty() {
            f64::NAN
        } else {
            detected.len() as f64 / in_bin.len() as f64
        };
        bins.push((
            w[0],
            inv / (detected.len().max(1) as f64),
            in_bin.len(),
            detected.len(),
            rate,
            sigma,
            2.0 * bin_in / n.max(1.0),
        ));
    }
    Stats {
        bias_px: bias,
        bins,
    }
}

/// Least squares σ = σ₀ + σ₁·(100/s) on the bins with ≥ 20 detections whose markers the
/// pose stage keeps (side ≥ `min_side_px`), weighted by count.
fn fit_sigma(st: &Stats, min_side_px: f64) -> (f64, f64) {
    let (mut sw, mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for &(lo, x, _, nd, _, y, _) in &st.bins {
        if nd < 20 || !y.is_finite() || lo < min_side_px {
            continue;
        }
        let w = nd as f64;
        sw += w;
        sx += w * x;
        sy += w * y;
        sxx += w * x * x;
        sxy += w * x * y;
    }
    let det = sw * sxx - sx * sx;
    let s1 = ((sw * sxy - sx * sy) / det).max(0.0);
    let s0 = ((sy - s1 * sx) / sw).max(0.0);
    (s0, s1)
}

/// Maximum-likelihood logistic detection curve over visible markers (grid search).
fn fit_detection(samples: &[Sample]) -> (f64, f64) {
    let mut best = (f64::NEG_INFINITY, 0.0, 1.0);
    for i in 0..=160 {
        let s50 = 2.0 + 0.25 * f64::from(i);
        for j in 1..=40 {
            let w = 0.25 * f64::from(j);
            let m = ProjectedModel {
                detect_side50_px: s50,
                detect_width_px: w,
                ..ProjectedModel::default()
            };
            let ll: f64 = samples
                .iter()
                .map(|s| {
                    let p = m
                        .detect_probability(s.exact.min_side_px)
                        .clamp(1e-9, 1.0 - 1e-9);
                    if s.found.is_some() {
                        p.ln()
                    } else {
                        (1.0 - p).ln()
                    }
                })
                .sum();
            if ll > best.0 {
                best = (ll, s50, w);
            }
        }
    }
    (best.1, best.2)
}

fn print_stats(name: &str, st: &Stats) {
    println!(
        "{name}: inward corner bias (side >= 24 px) = {:.3} px",
        st.bias_px
    );
    println!("  side px       visible  detected  rate    sigma px  bias px");
    for (w, &(_, _, nv, nd, rate, sigma, b)) in BINS.windows(2).zip(&st.bins) {
        println!(
            "  [{:>3}, {:>3})  {nv:>7}  {nd:>8}  {rate:>5.3}  {sigma:>8.3}  {b:>7.3}",
            w[0], w[1]
        );
    }
}

fn main() {
    let landings: u64 = std::env::args()
        .nth(1)
        .map_or(10, |a| a.parse().expect("LANDINGS: a number"));
    let opts = VisionOptions::new(VisionScenario::Landing);
    let cfg = opts.config.clone();
    let cam = cfg.stack.camera;
    let pad = cfg.stack.pad.clone();
    let pose = PadPose::default();

    let t0 = Instant::now();
    let mut states = Vec::new();
    for seed in 9000..9000 + landings {
        states.extend(fly(seed, CameraModel::Rendered).states);
    }
    println!(
        "{} states from {landings} rendered landings ({:.1} s)",
        states.len(),
        t0.elapsed().as_secs_f64()
    );

    // The rendered pipeline: render, ArUco (the stack's detector options, full frame).
    let mut renderer = SyntheticCamera::new(&cam, &pad, cfg.render, 4242).unwrap();
    let det_cfg = DetectorConfig {
        roi_tracking: false,
        ..cfg.stack.detector
    };
    let mut detector = MarkerDetector::new(&cam, &pad, det_cfg).unwrap();
    // The exact projection (and, with the fitted defaults, the model under test).
    let mut exact_cam = ProjectedCamera::new(&cam, &pad, ProjectedModel::default(), 1).unwrap();
    let mut model_cam = ProjectedCamera::new(&cam, &pad, ProjectedModel::default(), 4242).unwrap();
    let border = ProjectedModel::default().border_px;

    let (mut rendered, mut modelled) = (Vec::new(), Vec::new());
    let (mut exact, mut scratch, mut raw) = (Vec::new(), Vec::new(), Vec::<RawMarker>::new());
    let (mut t_render, mut t_project) = (0.0, 0.0);
    let mut frames = 0u32;
    for x in &states {
        exact_cam.project(x, &pose, &mut exact);
        if exact.iter().all(|m| !m.visible) {
            continue;
        }
        let r_nb = rotation_matrix(x[6], x[7], x[8]);
        let t = Instant::now();
        let Ok(img) = renderer.render(x) else {
            continue;
        };
        let det = detector.detect(img, Some(&r_nb), None).unwrap();
        t_render += t.elapsed().as_secs_f64();
        let t = Instant::now();
        model_cam.capture(x, &pose, &mut scratch, &mut raw);
        t_project += t.elapsed().as_secs_f64();
        frames += 1;
        for m in exact.iter().filter(|m| m.visible) {
            rendered.push(Sample {
                exact: *m,
                found: det.raw.iter().find(|r| r.id == m.id).map(|r| r.corners_px),
            });
            modelled.push(Sample {
                exact: *m,
                found: raw.iter().find(|r| r.id == m.id).map(|r| r.corners_px),
            });
        }
    }
    println!(
        "{frames} frames with a visible marker (all corners >= {border} px inside), {} marker \
         samples; per frame: render + ArUco {:.3} ms, projected model {:.4} ms",
        rendered.len(),
        1e3 * t_render / f64::from(frames),
        1e3 * t_project / f64::from(frames)
    );

    let st = stats(&rendered);
    print_stats("rendered + ArUco", &st);
    let (s0, s1) = fit_sigma(&st, cfg.stack.detector.min_side_px);
    let (s50, w) = fit_detection(&rendered);
    println!(
        "FIT corner_bias_px = {:.3}, corner_std_px = {s0:.3}, corner_std_per_100px = {s1:.3}, \
         detect_side50_px = {s50:.2}, detect_width_px = {w:.2}",
        st.bias_px
    );
    let d = ProjectedModel::default();
    println!(
        "DEFAULTS corner_bias_px = {:.3}, corner_std_px = {:.3}, corner_std_per_100px = {:.3}, \
         detect_side50_px = {:.2}, detect_width_px = {:.2}, border_px = {:.1}",
        d.corner_bias_px,
        d.corner_std_px,
        d.corner_std_per_100px,
        d.detect_side50_px,
        d.detect_width_px,
        d.border_px
    );
    print_stats("projected model (defaults)", &stats(&modelled));

    // View angle: the model has none beyond the foreshortened side; check the residual.
    for (name, s) in [("rendered", &rendered), ("projected", &modelled)] {
        let mut line = format!("{name}: detection rate of 24-48 px markers by view angle:");
        for (lo, hi) in [(0.0, 5.0), (5.0, 10.0), (10.0, 20.0), (20.0, 90.0)] {
            let sel: Vec<&Sample> = s
                .iter()
                .filter(|q| {
                    let a = q.exact.view_angle_rad.to_degrees();
                    q.exact.min_side_px >= 24.0 && q.exact.min_side_px < 48.0 && a >= lo && a < hi
                })
                .collect();
            let det = sel.iter().filter(|q| q.found.is_some()).count();
            let _ = write!(
                line,
                "  [{lo}, {hi})° {det}/{} = {:.3}",
                sel.len(),
                det as f64 / sel.len().max(1) as f64
            );
        }
        println!("{line}");
    }

    // Latency: delivery − capture of every frame of one landing with each camera.
    for camera in [CameraModel::Rendered, CameraModel::Projected] {
        let c = fly(9000, camera);
        let n = c.delays_s.len() as f64;
        let mean = c.delays_s.iter().sum::<f64>() / n;
        let sd = (c.delays_s.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / n).sqrt();
        let lo = c.delays_s.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = c.delays_s.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        println!(
            "{} latency over {n} frames: mean {:.2} ms, std {:.2} ms, min {:.2} ms, max {:.2} ms",
            camera.as_str(),
            1e3 * mean,
            1e3 * sd,
            1e3 * lo,
            1e3 * hi
        );
    }
}
