//! Partial occlusion of the pad (issue 16): with the large marker of the board covered through
//! the descent (or the whole run), the fused pad pose from the small one (at the touchdown
//! point) carries the landing. (Covering the small one cannot land on the default layout:
//! below ≈ 0.5 m the large marker, 30 cm off the touchdown point, leaves the field of view.)

#![allow(missing_docs, reason = "test binary")]

use quadd_sim::scenario::{self, VisionOptions, VisionScenario};

fn landing_hiding(seed: u64, hidden: &[i32], below_m: f64) -> VisionOptions {
    let mut o = VisionOptions::new(VisionScenario::Landing);
    o.seed = seed;
    o.config.hidden_marker_ids = hidden.to_vec();
    o.config.hidden_marker_below_m = below_m;
    o
}

#[test]
fn seeded_landings_with_the_large_marker_hidden_through_the_descent_land_on_the_pad() {
    // Hidden below 1.6 m of camera height: from the end of the slide at the 1.5 m hover on.
    for seed in [12, 4242] {
        let tr = scenario::run(&landing_hiding(seed, &[0], 1.6)).unwrap();
        let m = tr.metrics.as_ref().unwrap();
        assert!(m.landed && !m.landed_in_place, "seed {seed}: {m:#?}");
        let err = m.touchdown_error_m.unwrap();
        assert!(err <= 0.05, "seed {seed}: touchdown error {err} m");
    }
}

#[test]
fn a_seeded_landing_with_the_large_marker_hidden_the_whole_run_lands_on_the_pad() {
    // Found from the climb when the start is near enough for the small marker (8 cm) to be
    // seen (≥ 24 px: below ≈ 1.75 m); seed 12 starts 0.7 m off.
    let tr = scenario::run(&landing_hiding(12, &[0], 0.0)).unwrap();
    let m = tr.metrics.as_ref().unwrap();
    assert!(m.landed && !m.landed_in_place, "{m:#?}");
    let err = m.touchdown_error_m.unwrap();
    assert!(err <= 0.05, "touchdown error {err} m");
}

#[test]
fn hiding_an_id_that_is_not_on_the_pad_is_a_config_error() {
    let o = landing_hiding(1, &[7], 0.0);
    let e = scenario::run(&o).unwrap_err().to_string();
    assert!(e.contains("hidden_marker_ids") && e.contains('7'), "{e}");
}
