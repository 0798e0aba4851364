//! The paper's lemmas in closed loop on the one stepper: the continuous-law paper world flown by
//! the state-feedback controller, against Lyapunov's function and a closed-form solution. (The
//! pinned Examples 1–3 are defined, and tested, where the configuration defines them:
//! `quadd-daemon`'s `scenario` module.) Run in release: `cargo test -p quadd-sim --release`.

#![allow(clippy::unwrap_used, reason = "tests: a panic is the failure report")]

use nalgebra::Vector3;
use quadd_controller::attitude::AttitudeLaw;
use quadd_controller::controller::Setpoint;
use quadd_controller::profile;
use quadd_controller::supervisor::SwitchPolicy;
use quadd_dynamics::Params;
use quadd_dynamics::environment::{Disturbance, DisturbanceSchedule};
use quadd_dynamics::integrate::{AdaptiveConfig, Method};
use quadd_dynamics::sensors::ImuConfig;
use quadd_dynamics::state::{self, State};
use quadd_sim::paper::{PaperRun, PaperScenario, PaperTrace, run_paper};

/// The paper run from `initial` with `disturbances`, switching by `policy`, at 200 Hz with
/// 1 ms physics steps, integrated by `method` at `rtol` (atol = rtol/1000, no step bound but
/// the landings: the daemon's default `sim.h_max_s`).
fn run(
    initial: State,
    setpoint: Setpoint,
    (disturbances, policy): (DisturbanceSchedule, SwitchPolicy),
    duration_s: f64,
    (method, rtol): (Method, f64),
) -> PaperTrace {
    let params = Params::default();
    let run = PaperRun {
        scenario: PaperScenario {
            initial,
            setpoint,
            disturbances,
            controller: profile::paper_config(&params, policy).unwrap(),
            default_duration_s: duration_s,
        },
        params,
        integrator: AdaptiveConfig {
            rtol,
            atol: rtol * 1e-3,
            h_max: 0.1,
            ..AdaptiveConfig::default()
        },
        method,
        imu: (ImuConfig::default(), 0),
        period_s: 5e-3,
        substeps: 5,
        duration_s: None,
    };
    run_paper(&run, None).unwrap()
}

/// The paper controller (mode 1 only) from `initial` to `setpoint` for `duration_s` with the
/// daemon's default tolerance (rtol 1e-9).
fn fly(initial: State, setpoint: Setpoint, duration_s: f64, method: Method) -> PaperTrace {
    let quiet = (DisturbanceSchedule::default(), SwitchPolicy::Never);
    run(initial, setpoint, quiet, duration_s, (method, 1e-9))
}

/// Example 3 (paper §6.2): at rest at the origin, the torque pulse [2, 2, 0] N·m over
/// 5 s ≤ t < 7 s, mode 2 from 8 s, 20 s.
fn example3(method: Method, rtol: f64) -> PaperTrace {
    let pulse = DisturbanceSchedule::new(vec![Disturbance {
        start_s: 5.0,
        end_s: 7.0,
        force_ned_n: [0.0; 3],
        torque_body_nm: [2.0, 2.0, 0.0],
    }]);
    let policy = SwitchPolicy::AtTime { t_s: 8.0 };
    let origin = Setpoint::at(0.0, 0.0, 0.0);
    run(
        State::zeros(),
        origin,
        (pulse, policy),
        20.0,
        (method, rtol),
    )
}

/// Largest difference of two traces' positions [m] and Euler angles [rad] over all samples.
fn largest_difference(a: &PaperTrace, b: &PaperTrace) -> (f64, f64) {
    assert_eq!(a.t, b.t);
    let mut d: (f64, f64) = (0.0, 0.0);
    for (ra, rb) in a.state.iter().zip(&b.state) {
        for i in [state::X, state::Y, state::Z] {
            d.0 = d.0.max((ra[i] - rb[i]).abs());
        }
        for i in [state::PHI, state::THETA, state::PSI] {
            d.1 = d.1.max((ra[i] - rb[i]).abs());
        }
    }
    d
}

fn attitude_norm(row: &[f64; 12]) -> f64 {
    row[state::PHI]
        .abs()
        .max(row[state::THETA].abs())
        .max(row[state::PSI].abs())
}

fn rate_norm(row: &[f64; 12]) -> f64 {
    row[state::P]
        .abs()
        .max(row[state::Q].abs())
        .max(row[state::R].abs())
}

#[test]
fn lemma1_from_30_deg_the_lyapunov_function_never_increases_and_the_attitude_converges() {
    // GIVEN 30° of roll and pitch at 10 m (Example 1's start) under the paper's laws
    let mut x0 = State::zeros();
    x0[state::Z] = -10.0;
    x0[state::PHI] = std::f64::consts::FRAC_PI_6;
    x0[state::THETA] = -std::f64::consts::FRAC_PI_6;
    for method in Method::ALL {
        let tr = fly(x0, Setpoint::at(0.0, 0.0, -10.0), 20.0, method);
        // THEN the trace has every physics step from 0 to 20 s
        assert_eq!(tr.len(), 20_001);
        assert!((tr.t[20_000] - 20.0).abs() < 1e-12);
        // AND V_a of eq. (16) starts at ½ K |ξ|² and never rises along the trajectory
        let law = AttitudeLaw::paper();
        let j = Params::default().inertia();
        let v: Vec<f64> = tr
            .state
            .iter()
            .map(|r| law.lyapunov(&State::from_column_slice(r), &Vector3::zeros(), &j))
            .collect();
        let v0 = v[0];
        assert!((v0 - 0.5 * 180.0 * 2.0 * (std::f64::consts::FRAC_PI_6).powi(2)).abs() < 1e-9);
        let worst_rise = v
            .windows(2)
            .map(|w| w[1] - w[0])
            .fold(f64::NEG_INFINITY, f64::max);
        assert!(worst_rise <= 1e-9 * v0, "V_a rose by {worst_rise:e}");
        // AND ξ, ω → 0: the slow root −K/B = −0.75 s⁻¹ gives (π/6) e^{−15} ≈ 1.6e-7 at 20 s
        let last = tr.final_state().unwrap();
        assert!(attitude_norm(&last) < 1e-6, "{last:?}");
        assert!(rate_norm(&last) < 1e-6, "{last:?}");
        assert!(v.last().unwrap() / v0 < 1e-12);
    }
}

#[test]
fn lemma2_from_a_level_attitude_the_altitude_follows_the_closed_form_to_1e_8() {
    // z̈ = −α e − β ż with α = β = 4: double root −2, e(t) = (e₀ + (2e₀ + v₀) t) e^{−2t}.
    let (z_d, e0, v0) = (-10.0, 1.0, 0.5);
    let mut x0 = State::zeros();
    x0[state::Z] = z_d + e0;
    x0[state::VZ] = v0;
    for method in Method::ALL {
        let tr = fly(x0, Setpoint::at(0.0, 0.0, z_d), 8.0, method);
        let mut worst: f64 = 0.0;
        for (t, row) in tr.t.iter().zip(&tr.state) {
            let e = (e0 + (2.0 * e0 + v0) * t) * (-2.0 * t).exp();
            worst = worst.max((row[state::Z] - z_d - e).abs());
            assert!(attitude_norm(row) == 0.0, "attitude moved: {row:?}");
        }
        assert!(
            worst < 1e-8,
            "{method:?}: max |z − z_closed_form| = {worst:e}"
        );
    }
}

#[test]
fn radau_agrees_with_dormand_prince_on_example3_at_tight_tolerance() {
    // GIVEN Example 3's stiff closed loop (Lemma 1 and 2, the torque pulse, the hard switch to
    // mode 2 at 8 s) integrated by both methods at rtol 1e-11
    let radau = example3(Method::Radau5, 1e-11);
    let dopri = example3(Method::Dopri5, 1e-11);
    // THEN every 1 ms sample agrees — Radau's sub-step samples come from its collocation
    // polynomial, Dormand–Prince lands on each — far below the 1e-9 m of issue 27
    let (dpos, dang) = largest_difference(&radau, &dopri);
    assert!(
        dpos < 1e-10 && dang < 1e-11,
        "position {dpos:e} m, angles {dang:e} rad"
    );
    // AND at the default rtol 1e-9 Radau is within 1e-9 m of that reference
    let (dpos, dang) = largest_difference(&example3(Method::Radau5, 1e-9), &dopri);
    assert!(
        dpos < 1e-9 && dang < 1e-10,
        "position {dpos:e} m, angles {dang:e} rad"
    );
    // AND the trajectory really is Example 3's: drift before the switch, removed by mode 2
    let i8 = 8000;
    assert!((radau.t[i8] - 8.0).abs() < 1e-12);
    assert!(radau.state[i8][state::X].hypot(radau.state[i8][state::Y]) > 0.05);
    assert!(
        radau.final_state().unwrap()[..3]
            .iter()
            .all(|v| v.abs() < 0.01)
    );
}

#[test]
fn the_method_decides_the_integrator_that_flies_the_loop() {
    // Radau forms Jacobians and takes about one step per 5 ms tick; Dormand–Prince forms none
    // and is held to ≈ 0.1 ms steps by the attitude-rate pole B/J ≈ 3e4 s⁻¹ while mode 1 flies.
    let radau = example3(Method::Radau5, 1e-9).stats;
    let dopri = example3(Method::Dopri5, 1e-9).stats;
    assert!(radau.jacobians > 0 && radau.factorizations > 0, "{radau:?}");
    assert_eq!((dopri.jacobians, dopri.factorizations), (0, 0), "{dopri:?}");
    assert!(
        5 * radau.accepted < dopri.accepted,
        "{radau:?} vs {dopri:?}"
    );
    assert!(
        5 * radau.evaluations < dopri.evaluations,
        "{radau:?} vs {dopri:?}"
    );
}
