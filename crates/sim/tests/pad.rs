//! Issue 16: heading-aligned touchdown and a moving pad, through the one flight stack. The
//! pad's pose is the world's truth; the stack measures the heading from the marker and tracks
//! the pad's velocity in its Kalman filter.

#![allow(missing_docs, reason = "test binary")]

use nalgebra::Vector6;
use quadd_dynamics::state;
use quadd_flight::stack::StackOutput;
use quadd_sim::scenario::{self, VisionOptions, VisionScenario};
use quadd_sim::session::{Flow, Observer, Tick};
use quadd_sim::world::PadMotion;

fn landing(seed: u64) -> VisionOptions {
    let mut o = VisionOptions::new(VisionScenario::Landing);
    o.seed = seed;
    o.record_trace = false;
    o
}

#[test]
fn given_a_pad_turned_0_7_rad_then_it_lands_on_it_within_5_cm_and_2_degrees() {
    for seed in [21, 22] {
        let mut o = landing(seed);
        o.config.pad_yaw_rad = 0.7;
        let m = scenario::run(&o).unwrap().metrics.unwrap();
        assert!(
            m.mission_met(VisionScenario::Landing),
            "seed {seed}: {m:#?}"
        );
        let err = m.touchdown_error_m.unwrap();
        let yaw = m.touchdown_yaw_error_rad.unwrap();
        assert!(err <= 0.05, "seed {seed}: touchdown error {err} m");
        assert!(
            yaw.abs() <= 2f64.to_radians(),
            "seed {seed}: heading error {} deg",
            yaw.to_degrees()
        );
    }
}

#[test]
fn without_align_yaw_the_vehicle_keeps_its_heading_and_lands_0_7_rad_off() {
    // The same landing with the alignment off: the heading error is the pad's 0.7 rad, so the
    // aligned test above measures the alignment, not a pad the vehicle happened to face.
    let mut o = landing(21);
    o.config.pad_yaw_rad = 0.7;
    o.config.stack.mission.align_yaw = false;
    let m = scenario::run(&o).unwrap().metrics.unwrap();
    assert!(m.mission_met(VisionScenario::Landing), "{m:#?}");
    let yaw = m.touchdown_yaw_error_rad.unwrap();
    assert!((yaw + 0.7).abs() < 0.05, "heading error {yaw} rad");
}

#[test]
fn given_a_pad_moving_at_0_5_m_s_then_it_lands_on_it_within_10_cm() {
    for seed in [31, 32] {
        let mut o = landing(seed);
        o.config.pad_velocity_m_s = [0.5, 0.0];
        let m = scenario::run(&o).unwrap().metrics.unwrap();
        assert!(
            m.mission_met(VisionScenario::Landing),
            "seed {seed}: {m:#?}"
        );
        let err = m.touchdown_error_m.unwrap();
        assert!(err <= 0.10, "seed {seed}: touchdown error {err} m");
        // It really chased the pad: the touchdown is metres from where the vehicle started.
        let td = m.touchdown.unwrap();
        let pad = o.config.pad_motion().pose_at(td.t);
        assert!(pad.north_m.hypot(pad.east_m) > 3.0, "pad at {pad:?}");
    }
}

/// Records, every tick after the first marker fix while flying, the NEES of the pad-relative
/// position and velocity (6 degrees of freedom) against the truth.
struct Nees {
    pad: PadMotion,
    samples: Vec<f64>,
    first_fix: bool,
}

impl Observer for Nees {
    fn on_tick(&mut self, tick: &Tick<'_>) -> Flow {
        let out: &StackOutput = tick.out;
        let est = &out.estimate;
        self.first_fix |= est.marker_visible;
        let Some(x) = tick.truth else {
            return Flow::Continue;
        };
        if !(self.first_fix && out.mission.phase.airborne()) || -x[state::Z] < 0.4 {
            // Close to the ground the plant's ground effect is not in the filter's model.
            return Flow::Continue;
        }
        let t = est.t;
        let pose = self.pad.pose_at(t);
        let w = self.pad.velocity_at(t);
        let truth = Vector6::new(
            x[state::X] - pose.north_m,
            x[state::Y] - pose.east_m,
            x[state::Z],
            x[state::VX] - w[0],
            x[state::VY] - w[1],
            x[state::VZ],
        );
        let e = truth
            - Vector6::new(
                est.state[state::X],
                est.state[state::Y],
                est.state[state::Z],
                est.state[state::VX],
                est.state[state::VY],
                est.state[state::VZ],
            );
        if let Some(inv) = est.relative_cov.try_inverse() {
            self.samples.push((e.transpose() * inv * e)[(0, 0)]);
        }
        Flow::Continue
    }
}

/// The flight tuning's covariance over a moving pad is honest in the safe direction: the
/// pad-relative NEES (6 degrees of freedom) stays below the upper edge of its two-sided 95 %
/// band on ≥ 97 % of the flying ticks after the first fix — the filter is never confidently
/// wrong about where the pad is going. A filter without the target-motion states (or with the
/// pad velocity's sign wrong) sees a 0.5 m/s relative-velocity error against a few cm/s of σ
/// and fails this by orders of magnitude. It is conservative (time-averaged NEES ≈ 0.4, not
/// 6): the flight noise levels are set for the landings (issue 16's closing note gives the
/// tighter tuning that centres the NEES and what it costs); `kalman::tests::nees_is_consistent`
/// checks the filter's consistency with truth-matched noise.
#[test]
fn on_a_pad_moving_at_0_5_m_s_the_filter_is_never_overconfident() {
    let mut o = landing(41);
    o.config.pad_velocity_m_s = [0.5, 0.0];
    let mut session = o.session().unwrap();
    let mut obs = Nees {
        pad: o.config.pad_motion(),
        samples: Vec::new(),
        first_fix: false,
    };
    session.run(&mut obs).unwrap();
    let m = session.metrics().unwrap();
    assert!(m.landed, "{m:#?}");
    let n = obs.samples.len();
    assert!(n > 1000, "{n} samples");
    // χ²(6): the upper edge of the two-sided 95 % band.
    let hi = 14.449;
    let below = obs.samples.iter().filter(|&&s| s <= hi).count();
    let frac = below as f64 / n as f64;
    let mean = obs.samples.iter().sum::<f64>() / n as f64;
    eprintln!(
        "NEES: {:.1} % of {n} samples below {hi}, mean {mean:.2}",
        100.0 * frac
    );
    assert!(
        frac >= 0.97,
        "only {:.1} % below {hi} (mean {mean:.2})",
        100.0 * frac
    );
}

#[test]
fn the_pad_motion_is_a_constant_speed_turn_through_the_origin_at_the_pass_time() {
    let pad = PadMotion {
        yaw0_rad: 0.3,
        velocity0_ne_m_s: [0.5, 0.2],
        yaw_rate_rad_s: 0.1,
        pass_time_s: 6.0,
    };
    let at = pad.pose_at(6.0);
    assert!(at.north_m.hypot(at.east_m) < 1e-12, "{at:?}");
    // The velocity is the derivative of the position (central differences) …
    for t in [0.0, 3.3, 17.0] {
        let h = 1e-4;
        let (a, b) = (pad.pose_at(t + h), pad.pose_at(t - h));
        let v = pad.velocity_at(t);
        assert!(((a.north_m - b.north_m) / (2.0 * h) - v[0]).abs() < 1e-8);
        assert!(((a.east_m - b.east_m) / (2.0 * h) - v[1]).abs() < 1e-8);
        assert!(
            (v[0].hypot(v[1]) - 0.5f64.hypot(0.2)).abs() < 1e-12,
            "constant speed"
        );
    }
    // … the heading turns at the rate, and a full turn closes the circle of radius |w|/ω.
    let turn = std::f64::consts::TAU / 0.1;
    let (p0, p1) = (pad.pose_at(1.0), pad.pose_at(1.0 + turn));
    assert!((p0.north_m - p1.north_m).hypot(p0.east_m - p1.east_m) < 1e-9);
    assert!((pad.pose_at(2.0).yaw_rad - 0.5).abs() < 1e-12);
    let still = PadMotion {
        yaw0_rad: 0.7,
        pass_time_s: 6.0,
        ..PadMotion::default()
    };
    assert!(still.is_still());
    let p = still.pose_at(25.0);
    assert_eq!((p.north_m, p.east_m, p.yaw_rad), (0.0, 0.0, 0.7));
}
