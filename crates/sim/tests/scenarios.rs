//! Closed-loop vision scenarios (issue 8): the camera, the filters, the mission and the
//! two-mode controller in the loop, the controller seeing only the estimate.

#![allow(missing_docs, reason = "test binary")]

use quadd_controller::mission::Phase;
use quadd_dynamics::state;
use quadd_flight::health::EstimatorFault;
use quadd_sim::faults::{AccelFault, Occlusion};
use quadd_sim::scenario::{self, VisionOptions, VisionScenario};

fn landing(seed: u64) -> VisionOptions {
    let mut o = VisionOptions::new(VisionScenario::Landing);
    o.seed = seed;
    o
}

#[test]
fn given_a_seeded_landing_when_flown_then_it_lands_on_the_marker_gently() {
    let tr = scenario::run(&landing(3)).unwrap();
    let m = tr.metrics.as_ref().unwrap();
    assert!(m.landed, "{m:#?}");
    assert!(!m.landed_in_place);
    let td = m.touchdown.unwrap();
    let err = m.touchdown_error_m.unwrap();
    assert!(err <= 0.05, "touchdown error {err} m");
    assert!(td.speed <= 0.3, "touchdown speed {} m/s", td.speed);
    // It really started away from the marker (up to 1 m) and flew the paper's phases.
    assert!(m.start_ne_m[0].hypot(m.start_ne_m[1]) > 0.05);
    let phases: Vec<Phase> = m.transitions.iter().map(|t| t.to).collect();
    for p in [
        Phase::Climb,
        Phase::Align,
        Phase::Slide,
        Phase::Hover,
        Phase::Descend,
        Phase::Touchdown,
    ] {
        assert!(phases.contains(&p), "{p:?} missing from {phases:?}");
    }
    // A healthy estimator never trips the failsafe.
    assert_eq!(m.estimator_fault, None);
    assert!(!phases.contains(&Phase::FailsafeDescent));
    // Mode 1 while levelling, mode 2 while sliding over the marker.
    let align = m
        .transitions
        .iter()
        .find(|t| t.to == Phase::Align)
        .unwrap()
        .t;
    let i_align = tr.t.iter().position(|&t| t >= align).unwrap();
    assert_eq!(tr.mode[i_align], 1);
    assert!(tr.mode.contains(&2));
}

#[test]
fn runs_are_deterministic_per_seed() {
    let mut o = landing(5);
    o.duration_s = Some(8.0);
    let a = scenario::run(&o).unwrap();
    let b = scenario::run(&o).unwrap();
    assert_eq!(a.state, b.state);
    assert_eq!(a.estimate, b.estimate);
    assert_eq!(a.omega, b.omega);
    o.seed = 6;
    let c = scenario::run(&o).unwrap();
    assert_ne!(a.state, c.state);
}

#[test]
fn given_a_hover_then_the_position_error_std_beats_the_papers_hardware() {
    let mut o = VisionOptions::new(VisionScenario::Hover);
    o.seed = 1;
    let tr = scenario::run(&o).unwrap();
    let m = tr.metrics.unwrap();
    let std = m.hover_std_m.expect("a hover window");
    assert!(
        m.hover_samples > 400,
        "only {} samples in the hold",
        m.hover_samples
    );
    // The paper's hardware: 1.81, 1.48, 8.47 cm (§6.3).
    assert!(
        std[0] <= 0.0181 && std[1] <= 0.0148 && std[2] <= 0.0847,
        "{std:?}"
    );
    assert_eq!(m.final_phase, Phase::Hover);
    assert!(!m.landed);
}

#[test]
fn given_a_one_second_occlusion_in_the_descent_then_it_holds_reacquires_and_lands() {
    let mut o = landing(3);
    o.faults.occlusion = Some(Occlusion {
        phase: Phase::Descend,
        after_phase_s: 1.0,
        duration_s: 1.0,
    });
    let tr = scenario::run(&o).unwrap();
    let m = tr.metrics.unwrap();
    let phases: Vec<Phase> = m.transitions.iter().map(|t| t.to).collect();
    let lost = phases
        .iter()
        .position(|&p| p == Phase::LostHold)
        .expect("marker lost");
    assert!(phases[lost + 1..].contains(&Phase::Descend), "{phases:?}");
    assert!(m.landed && !m.landed_in_place, "{m:#?}");
    assert!(m.touchdown_error_m.unwrap() <= 0.05);
}

#[test]
fn given_a_long_occlusion_then_it_lands_in_place_and_says_so() {
    let mut o = landing(3);
    o.faults.occlusion = Some(Occlusion {
        phase: Phase::Descend,
        after_phase_s: 1.0,
        duration_s: 60.0,
    });
    o.duration_s = Some(60.0);
    let tr = scenario::run(&o).unwrap();
    let m = tr.metrics.unwrap();
    assert!(m.landed_in_place, "{m:#?}");
    assert!(m.transitions.iter().any(|t| t.to == Phase::LandInPlace));
    assert!(m.landed, "landed in place, gently: {m:#?}");
}

#[test]
fn the_estimate_stays_within_its_reported_covariance() {
    let tr = scenario::run(&landing(4)).unwrap();
    let m = tr.metrics.unwrap();
    // Position error within 3σ on > 99 % of the flying ticks after the first fix, and never
    // wildly outside it.
    assert!(
        m.fraction_beyond_3_sigma < 0.01,
        "{}",
        m.fraction_beyond_3_sigma
    );
    assert!(
        m.max_position_error_sigma.iter().all(|&s| s < 5.0),
        "{:?}",
        m.max_position_error_sigma
    );
}

#[test]
fn a_marker_out_of_view_at_hover_height_is_found_by_the_search_turn_despite_the_attitude_bias() {
    // Seed 11654236353377934551 (from the 100-run benchmark) starts 0.78 m south of the
    // marker, along the camera's narrow field of view, with an accelerometer bias that leaves
    // a 0.4° tilt after the ground alignment: the marker is not in view at the hover height,
    // and a level climb drifted out of the footprint as fast as it grew (it landed in place).
    // The search turn sweeps the long side of the footprint round and averages the drift out.
    let tr = scenario::run(&landing(11_654_236_353_377_934_551)).unwrap();
    let m = tr.metrics.as_ref().unwrap();
    let phases: Vec<Phase> = m.transitions.iter().map(|t| t.to).collect();
    assert!(phases.contains(&Phase::Search), "{phases:?}");
    assert!(m.landed && !m.landed_in_place, "{m:#?}");
    let err = m.touchdown_error_m.unwrap();
    assert!(err <= 0.05, "touchdown error {err} m");
}

#[test]
fn given_an_accelerometer_failure_in_the_hover_then_the_failsafe_descends_level_and_lands() {
    // GIVEN a landing run whose accelerometer reads 3 m/s² too little specific force along the
    // thrust axis from 1 s into the hover hold (the Kalman filter's altitude runs away, the
    // barometer disagrees).
    let mut o = landing(3);
    o.faults.accel_fault = Some(AccelFault {
        phase: Phase::Hover,
        after_phase_s: 1.0,
        offset_body_m_s2: [0.0, 0.0, 3.0],
    });
    let tr = scenario::run(&o).unwrap();
    let m = tr.metrics.as_ref().unwrap();
    let hover = m
        .transitions
        .iter()
        .find(|t| t.to == Phase::Hover)
        .unwrap()
        .t;
    let t_fault = hover + 1.0;
    // THEN the estimator is declared invalid within 4 s: vision keeps its position on the
    // truth, but its climb rate leaves the barometer's
    let (t_invalid, why) = m.estimator_fault.expect("fault declared");
    assert_eq!(why, EstimatorFault::ClimbRateInconsistent);
    assert!(
        t_invalid > t_fault && t_invalid < t_fault + 4.0,
        "{t_invalid} vs {t_fault}"
    );
    let fs = m
        .transitions
        .iter()
        .find(|t| t.to == Phase::FailsafeDescent)
        .expect("failsafe entered");
    assert!((fs.t - t_invalid).abs() < 0.01);
    // and the vehicle descends level in mode 1 at a controlled rate to a gentle touchdown
    // (it need not be on the marker: nothing measures the horizontal position any more).
    let i0 = tr.t.iter().position(|&t| t >= fs.t + 0.5).unwrap();
    let td = m.touchdown.expect("touched down");
    let i1 = tr.t.iter().position(|&t| t >= td.t).unwrap();
    let mut max_tilt = 0.0f64;
    let mut max_sink = 0.0f64;
    for i in i0..i1 {
        let x = &tr.state[i];
        max_tilt = max_tilt.max(x[state::PHI].abs().max(x[state::THETA].abs()));
        max_sink = max_sink.max(x[state::VZ]);
        assert_eq!(tr.mode[i], 1, "mode 2 at t {}", tr.t[i]);
    }
    assert!(max_tilt < 5f64.to_radians(), "tilt {max_tilt}");
    assert!(max_sink < 0.8, "sink rate {max_sink} m/s");
    assert!(td.speed <= 0.5, "touchdown at {} m/s", td.speed);
    assert!(m.landed, "{m:#?}");
    assert_eq!(m.final_phase, Phase::Disarmed);
}
