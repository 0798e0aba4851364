//! The projected camera against the rendered one on a seeded batch of landings: the same
//! mission outcome and touchdown statistics, and detection rates that match. Run in release:
//! `cargo test -p quadd-sim --release --test projected`.

#![allow(missing_docs, reason = "test binary")]
#![allow(
    clippy::unwrap_used,
    clippy::cast_precision_loss,
    reason = "tests: a panic is the failure report"
)]

use quadd_sim::CameraModel;
use quadd_sim::metrics::RunMetrics;
use quadd_sim::scenario::{self, VisionOptions, VisionScenario};

/// Seeds of the batch (the benchmark, py/bench/bench_projected.py, uses 5000…).
const SEEDS: std::ops::Range<u64> = 300..320;

fn landing(seed: u64, camera: CameraModel) -> RunMetrics {
    let mut o = VisionOptions::new(VisionScenario::Landing);
    o.seed = seed;
    o.config.camera = camera;
    o.record_trace = false;
    scenario::run(&o).unwrap().metrics.unwrap()
}

/// The batch on two threads.
fn batch(camera: CameraModel) -> Vec<RunMetrics> {
    let seeds: Vec<u64> = SEEDS.collect();
    let (a, b) = seeds.split_at(seeds.len() / 2);
    std::thread::scope(|s| {
        let h = s.spawn(|| a.iter().map(|&k| landing(k, camera)).collect::<Vec<_>>());
        let mut out: Vec<RunMetrics> = b.iter().map(|&k| landing(k, camera)).collect();
        let mut first = h.join().unwrap();
        first.append(&mut out);
        first
    })
}

fn percentile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    let pos = q * (v.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    v[lo] + (v[hi] - v[lo]) * (pos - lo as f64)
}

#[test]
fn projected_landings_match_rendered_ones_on_a_seeded_batch() {
    // GIVEN 20 seeded landings flown with each camera
    let rendered = batch(CameraModel::Rendered);
    let projected = batch(CameraModel::Projected);
    let ok = |m: &RunMetrics| m.mission_met(VisionScenario::Landing);
    // THEN the same number land on the marker
    let (nr, np) = (
        rendered.iter().filter(|m| ok(m)).count(),
        projected.iter().filter(|m| ok(m)).count(),
    );
    assert_eq!(nr, np, "successes: rendered {nr}, projected {np}");
    // AND the touchdown error's p50 and p95 agree within 2 mm (both are ≈ 0.5–0.9 cm and
    // agreed to 0.1 mm when this was written; the figure's goal is 1 cm on 100 seeds)
    let errs = |v: &[RunMetrics]| -> Vec<f64> {
        v.iter()
            .filter(|m| ok(m))
            .map(|m| m.touchdown_error_m.unwrap())
            .collect()
    };
    let (mut er, mut ep) = (errs(&rendered), errs(&projected));
    for q in [0.5, 0.95] {
        let (r, p) = (percentile(&mut er, q), percentile(&mut ep, q));
        eprintln!("p{:.0}: rendered {r:.4} m, projected {p:.4} m", 100.0 * q);
        assert!(
            (r - p).abs() <= 0.002,
            "p{:.0}: rendered {r:.4} m, projected {p:.4} m",
            100.0 * q
        );
    }
    // AND the pose stage accepts a marker in the same share of frames (±2 points; 0.659 and
    // 0.660 when this was written): dropout and noise are neither missing nor overdone
    let rate = |v: &[RunMetrics]| {
        let (d, f) = v
            .iter()
            .fold((0u64, 0u64), |a, m| (a.0 + m.detections, a.1 + m.frames));
        d as f64 / f as f64
    };
    let (rr, rp) = (rate(&rendered), rate(&projected));
    eprintln!("successes {nr}/{np}; accepted frames: rendered {rr:.3}, projected {rp:.3}");
    assert!(
        (rr - rp).abs() <= 0.02,
        "accepted frames: rendered {rr:.3}, projected {rp:.3}"
    );
}

#[test]
fn a_projected_landing_is_deterministic_per_seed_and_differs_between_seeds() {
    let a = landing(7, CameraModel::Projected);
    let b = landing(7, CameraModel::Projected);
    let c = landing(8, CameraModel::Projected);
    assert_eq!(a, b);
    assert_ne!(a.touchdown_error_m, c.touchdown_error_m);
    assert!(a.detections > 100, "{} detections", a.detections);
}
