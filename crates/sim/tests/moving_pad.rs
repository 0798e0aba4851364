//! Issue 26: a pad driving past at 1 m/s, 0.9 m to the side of where the vehicle starts, is
//! caught and landed on — through the one flight stack on the lockstep simulation (seeded, no
//! clock). The projected camera (the detector's fitted output) keeps the runs fast; the pad's
//! motion is the world's truth and the stack only sees the marker corners.
//!
//! The pad drives east along the line 0.9 m north or south of the start and passes the start's
//! abeam point at 6 s, while the vehicle climbs. South of the pad's line is the hard side: the
//! pad's large marker sits 0.30 m north of its origin, so it passes 1.2 m from the vehicle.

#![allow(missing_docs, reason = "test binary")]

use quadd_sim::projected::CameraModel;
use quadd_sim::scenario::{self, VisionOptions, VisionScenario};

/// A landing from `start` (north, east) [m] with the pad driving east at 1 m/s.
fn pad_driving_past(start: [f64; 2], seed: u64) -> VisionOptions {
    let mut o = VisionOptions::new(VisionScenario::Landing);
    o.seed = seed;
    o.record_trace = false;
    o.start_ne_m = Some(start);
    o.config.camera = CameraModel::Projected;
    o.config.pad_velocity_m_s = [0.0, 1.0];
    o
}

#[test]
fn given_a_pad_driving_past_0_9_m_to_the_side_at_1_m_s_then_it_is_caught_and_landed_on() {
    for (start, seed) in [
        ([0.9, 0.0], 60),
        ([0.9, 0.0], 61),
        ([-0.9, 0.0], 60),
        ([-0.9, 0.0], 63),
    ] {
        let o = pad_driving_past(start, seed);
        let m = scenario::run(&o).unwrap().metrics.unwrap();
        assert!(
            m.mission_met(VisionScenario::Landing),
            "start {start:?} seed {seed}: {m:#?}"
        );
        let err = m.touchdown_error_m.unwrap();
        assert!(
            err <= 0.05,
            "start {start:?} seed {seed}: touchdown error {err} m"
        );
        // It chased the pad: the touchdown is metres east of where the pad passed the start.
        let td = m.touchdown.unwrap();
        let pad = o.config.pad_motion().pose_at(td.t);
        assert!(
            pad.east_m > 10.0,
            "start {start:?} seed {seed}: pad at {pad:?}"
        );
    }
}

/// The same hard-side runs with issue 16's search — a 1 s wait at the hover height and a
/// 0.8 m/s climb — never see the pad (it passes while the view at 1.5 m is ±0.65 m across) and
/// land in place: the test above measures the search, not an easy geometry.
#[test]
fn with_the_old_wait_and_climb_the_same_pad_drives_past_unseen() {
    for seed in [60, 63] {
        let mut o = pad_driving_past([-0.9, 0.0], seed);
        o.config.stack.mission.acquire_timeout_s = 1.0;
        o.config.stack.mission.climb_rate_m_s = 0.8;
        let m = scenario::run(&o).unwrap().metrics.unwrap();
        assert!(
            !m.mission_met(VisionScenario::Landing),
            "seed {seed}: {m:#?}"
        );
        assert!(m.landed_in_place, "seed {seed}: {m:#?}");
        assert_eq!(m.detections, 0, "seed {seed}");
    }
}
