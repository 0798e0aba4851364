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
use quadd_dynamics::environment::DisturbanceSchedule;
use quadd_dynamics::integrate::AdaptiveConfig;
use quadd_dynamics::sensors::ImuConfig;
use quadd_dynamics::state::{self, State};
use quadd_sim::paper::{PaperRun, PaperScenario, PaperTrace, run_paper};

/// The paper controller from `initial` to `setpoint` for `duration_s`, at 200 Hz with 1 ms
/// physics steps and the daemon's default tolerances.
fn fly(initial: State, setpoint: Setpoint, duration_s: f64) -> PaperTrace {
    let params = Params::default();
    let run = PaperRun {
        scenario: PaperScenario {
            initial,
            setpoint,
            disturbances: DisturbanceSchedule::default(),
            controller: profile::paper_config(&params, SwitchPolicy::Never).unwrap(),
            default_duration_s: duration_s,
        },
        params,
        integrator: AdaptiveConfig {
            rtol: 1e-9,
            atol: 1e-12,
            h_max: 1e-3,
            ..AdaptiveConfig::default()
        },
        imu: (ImuConfig::default(), 0),
        period_s: 5e-3,
        substeps: 5,
        duration_s: None,
    };
    run_paper(&run, None).unwrap()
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
    let tr = fly(x0, Setpoint::at(0.0, 0.0, -10.0), 20.0);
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

#[test]
fn lemma2_from_a_level_attitude_the_altitude_follows_the_closed_form_to_1e_8() {
    // z̈ = −α e − β ż with α = β = 4: double root −2, e(t) = (e₀ + (2e₀ + v₀) t) e^{−2t}.
    let (z_d, e0, v0) = (-10.0, 1.0, 0.5);
    let mut x0 = State::zeros();
    x0[state::Z] = z_d + e0;
    x0[state::VZ] = v0;
    let tr = fly(x0, Setpoint::at(0.0, 0.0, z_d), 8.0);
    let mut worst: f64 = 0.0;
    for (t, row) in tr.t.iter().zip(&tr.state) {
        let e = (e0 + (2.0 * e0 + v0) * t) * (-2.0 * t).exp();
        worst = worst.max((row[state::Z] - z_d - e).abs());
        assert!(attitude_norm(row) == 0.0, "attitude moved: {row:?}");
    }
    assert!(worst < 1e-8, "max |z − z_closed_form| = {worst:e}");
}
