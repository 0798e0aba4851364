//! Partial occlusion of the pad (issue 16): with one marker of the board covered for the whole
//! run, the fused pad pose from the other keeps the landing going.

#![allow(missing_docs, reason = "test binary")]

use quadd_sim::scenario::{self, VisionOptions, VisionScenario};

fn landing_hiding(seed: u64, hidden: &[i32]) -> VisionOptions {
    let mut o = VisionOptions::new(VisionScenario::Landing);
    o.seed = seed;
    o.config.hidden_marker_ids = hidden.to_vec();
    o
}

#[test]
fn a_seeded_landing_with_the_small_marker_hidden_lands_on_the_pad() {
    let tr = scenario::run(&landing_hiding(12, &[1])).unwrap();
    let m = tr.metrics.as_ref().unwrap();
    assert!(m.landed && !m.landed_in_place, "{m:#?}");
    let err = m.touchdown_error_m.unwrap();
    assert!(err <= 0.05, "touchdown error {err} m");
}

#[test]
fn a_seeded_landing_with_the_large_marker_hidden_lands_on_the_pad() {
    let tr = scenario::run(&landing_hiding(12, &[0])).unwrap();
    let m = tr.metrics.as_ref().unwrap();
    assert!(m.landed && !m.landed_in_place, "{m:#?}");
    let err = m.touchdown_error_m.unwrap();
    assert!(err <= 0.05, "touchdown error {err} m");
}

#[test]
fn hiding_an_id_that_is_not_on_the_pad_is_a_config_error() {
    let o = landing_hiding(1, &[7]);
    let e = scenario::run(&o).unwrap_err().to_string();
    assert!(e.contains("hidden_marker_ids") && e.contains('7'), "{e}");
}
