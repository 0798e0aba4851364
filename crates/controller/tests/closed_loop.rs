//! Closed-loop tests of the paper's lemmas and examples (paper profile) and of the flight
//! profile. Run in release: `cargo test -p quadd-controller --release`.

// Reason: test helpers outside #[test] functions panic on failure by design.
#![allow(clippy::unwrap_used)]

use nalgebra::{Vector3, Vector4};
use quadd_controller::attitude::AttitudeLaw;
use quadd_controller::controller::{Controller, Setpoint};
use quadd_controller::profile::{self, FlightDesign};
use quadd_controller::scenario::{
    self, Actuators, SampledRun, ScenarioOptions, ScenarioSpec, Trace,
};
use quadd_controller::supervisor::SwitchPolicy;
use quadd_dynamics::Params;
use quadd_dynamics::environment::{Disturbance, DisturbanceSchedule, Environment};
use quadd_dynamics::state::{self, State};

fn st(row: &[f64; 12]) -> State {
    State::from_column_slice(row)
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

fn at(trace: &Trace, t: f64) -> usize {
    trace
        .t
        .iter()
        .position(|&s| s >= t - 1e-9)
        .expect("time inside the trace")
}

#[test]
fn given_lemma1_from_30_deg_when_closed_loop_then_lyapunov_never_increases_and_attitude_converges()
{
    let opts = ScenarioOptions {
        duration_s: Some(20.0),
        ..ScenarioOptions::default()
    };
    let tr = scenario::run("example1", &opts).unwrap();
    let law = AttitudeLaw::paper();
    let j = opts.params.inertia();
    let v: Vec<f64> = tr
        .state
        .iter()
        .map(|r| law.lyapunov(&st(r), &Vector3::zeros(), &j))
        .collect();
    let v0 = v[0];
    assert!((v0 - 0.5 * 180.0 * 2.0 * (std::f64::consts::FRAC_PI_6).powi(2)).abs() < 1e-9);
    let worst_rise = v
        .windows(2)
        .map(|w| w[1] - w[0])
        .fold(f64::NEG_INFINITY, f64::max);
    assert!(worst_rise <= 1e-9 * v0, "V_a rose by {worst_rise:e}");
    // ξ, ω → 0: the slow root −K/B = −0.75 s⁻¹ gives (π/6) e^{−15} ≈ 1.6e-7 at 20 s.
    let last = tr.final_state().unwrap();
    assert!(attitude_norm(&last) < 1e-6, "{last:?}");
    assert!(rate_norm(&last) < 1e-6, "{last:?}");
    assert!(v.last().unwrap() / v0 < 1e-12);
}

#[test]
fn given_level_attitude_when_lemma2_then_z_matches_closed_form_to_1e_8() {
    // z̈ = −α e − β ż with α = β = 4: double root −2, e(t) = (e₀ + (2e₀ + v₀) t) e^{−2t}.
    let (z_d, e0, v0) = (-10.0, 1.0, 0.5);
    let mut x0 = State::zeros();
    x0[state::Z] = z_d + e0;
    x0[state::VZ] = v0;
    let spec = ScenarioSpec {
        initial_state: x0,
        setpoint: Setpoint::at(0.0, 0.0, z_d),
        disturbances: DisturbanceSchedule::default(),
        policy: SwitchPolicy::Never,
        duration_s: 8.0,
    };
    let opts = ScenarioOptions::default();
    let cfg = profile::paper_config(&opts.params, SwitchPolicy::Never).unwrap();
    let tr = scenario::run_continuous(&spec, &cfg, &opts).unwrap();
    let mut worst: f64 = 0.0;
    for (t, row) in tr.t.iter().zip(&tr.state) {
        let e = (e0 + (2.0 * e0 + v0) * t) * (-2.0 * t).exp();
        worst = worst.max((row[state::Z] - z_d - e).abs());
        assert!(attitude_norm(row) == 0.0, "attitude moved: {row:?}");
    }
    assert!(worst < 1e-8, "max |z − z_closed_form| = {worst:e}");
}

#[test]
fn example1_attitude_converges_and_altitude_stays_at_minus_10() {
    let tr = scenario::run("example1", &ScenarioOptions::default()).unwrap();
    assert_eq!(tr.len(), 10_001);
    let worst_z = tr
        .state
        .iter()
        .map(|r| (r[state::Z] + 10.0).abs())
        .fold(0.0, f64::max);
    assert!(worst_z < 1e-6, "altitude left −10 m by {worst_z}");
    let last = tr.final_state().unwrap();
    // (π/6) e^{−7.5} ≈ 2.9e-4 rad at 10 s.
    assert!(attitude_norm(&last) < 5e-4, "{last:?}");
    assert!(rate_norm(&last) < 5e-4, "{last:?}");
    // Monotone decay after the initial transient (Fig. 3).
    let i2 = at(&tr, 2.0);
    assert!(attitude_norm(&tr.state[i2]) < 0.25 * std::f64::consts::FRAC_PI_6);
    assert!(tr.mode.iter().all(|&m| m == 1));
    assert!(tr.u.iter().all(|&u| u > 0.0));
}

#[test]
fn example2_torque_pulse_drifts_x_y_and_attitude_returns_to_zero() {
    let tr = scenario::run("example2", &ScenarioOptions::default()).unwrap();
    assert_eq!(tr.len(), 20_001);
    // Nothing moves before the pulse.
    let i5 = at(&tr, 5.0);
    assert!(tr.state[..i5].iter().all(|r| r.iter().all(|v| *v == 0.0)));
    // The pulse M = [2, 2, 0] rolls right (φ > 0 → ÿ = gφ > 0) and pitches up
    // (θ > 0 → ẍ = −gθ < 0): the vehicle drifts to −x, +y and keeps drifting (Fig. 4).
    let i7 = at(&tr, 7.0);
    assert!(tr.state[i7][state::PHI] > 5e-3 && tr.state[i7][state::THETA] > 5e-3);
    let last = tr.final_state().unwrap();
    assert!(last[state::X] < -0.5 && last[state::Y] > 0.5, "{last:?}");
    let i15 = at(&tr, 15.0);
    assert!(last[state::X] < tr.state[i15][state::X]);
    assert!(last[state::Y] > tr.state[i15][state::Y]);
    // Attitude back to 0 (e^{−0.75·13} ≈ 6e-5 of the peak) and altitude held.
    assert!(attitude_norm(&last) < 1e-5, "{last:?}");
    assert!(last[state::Z].abs() < 1e-3, "{last:?}");
    assert!(tr.mode.iter().all(|&m| m == 1));
}

#[test]
fn example3_switches_at_8_s_and_returns_to_the_origin() {
    let tr = scenario::run("example3", &ScenarioOptions::default()).unwrap();
    let i8 = at(&tr, 8.0);
    assert!(tr.mode[..i8].iter().all(|&m| m == 1));
    assert!(tr.mode[i8..].iter().all(|&m| m == 2), "fell back to mode 1");
    // Drift had built up before the switch …
    let d8 = tr.state[i8][state::X].hypot(tr.state[i8][state::Y]);
    assert!(d8 > 0.05, "drift at 8 s: {d8}");
    // … and mode 2 removes it.
    let last = tr.final_state().unwrap();
    assert!(
        last[state::X].abs() < 0.01 && last[state::Y].abs() < 0.01,
        "{last:?}"
    );
    assert!(
        last[state::Z].abs() < 0.01 && attitude_norm(&last) < 0.01,
        "{last:?}"
    );
}

#[test]
fn example3_switch_is_bumpless_within_the_documented_bound() {
    // GIVEN Example 3 with the bumpless-transfer option (the paper profile's default is the
    // paper's hard switch, checked at the end),
    let opts = ScenarioOptions::default();
    let spec3 = scenario::Scenario::Example3.spec(&opts);
    let mut bumpless = profile::paper_config(&opts.params, spec3.policy).unwrap();
    bumpless.supervisor.blend_s = 0.1;
    let tr = scenario::run_continuous(&spec3, &bumpless, &opts).unwrap();
    let cfg = profile::paper_config(&opts.params, SwitchPolicy::Never).unwrap();
    let probe = Controller::new(&cfg, &opts.params).unwrap();
    let sp = Setpoint::at(0.0, 0.0, 0.0);
    let cmd = |i: usize| {
        Vector4::new(
            tr.u[i],
            tr.moments[i][0],
            tr.moments[i][1],
            tr.moments[i][2],
        )
    };
    let i8 = at(&tr, 8.0);
    let old = |i: usize| {
        probe
            .law(
                quadd_controller::Mode::AttitudeAltitude,
                &st(&tr.state[i]),
                &sp,
            )
            .unwrap()
    };
    // Bound 1: across the switching sample the jump is at most the old law's own change.
    let jump = (cmd(i8) - cmd(i8 - 1)).norm();
    let bound = (old(i8) - old(i8 - 1)).norm();
    assert!(jump <= bound + 1e-9, "jump {jump} > bound {bound}");
    // The command at the switch is exactly mode 1's.
    assert!((cmd(i8) - old(i8)).norm() < 1e-9);
    // Bound 2: during the blend each sample changes by at most the new law's own change plus
    // |Δ| Ts / blend_s.
    let new = |i: usize| {
        probe
            .law(
                quadd_controller::Mode::LinearPosition,
                &st(&tr.state[i]),
                &sp,
            )
            .unwrap()
    };
    let delta = (old(i8) - new(i8)).norm();
    let blend = bumpless.supervisor.blend_s;
    for i in i8 + 1..at(&tr, 8.0 + blend + 0.01) {
        let step = (cmd(i) - cmd(i - 1)).norm();
        let b = (new(i) - new(i - 1)).norm() + delta * 1e-3 / blend;
        assert!(step <= b + 1e-9, "sample {i}: step {step} > {b}");
    }
    // A hard switch (blend 0, the paper profile's default) breaks bound 1 here, so the test
    // can fail.
    let hard = profile::paper_config(&opts.params, spec3.policy).unwrap();
    assert!(
        hard.supervisor.blend_s == 0.0,
        "the paper's hard switch is the default"
    );
    let tr_hard = scenario::run("example3", &opts).unwrap();
    let hard_cmd = |i: usize| {
        Vector4::new(
            tr_hard.u[i],
            tr_hard.moments[i][0],
            tr_hard.moments[i][1],
            tr_hard.moments[i][2],
        )
    };
    let hard_jump = (hard_cmd(i8 + 1) - hard_cmd(i8)).norm();
    assert!(
        hard_jump > 10.0 * bound,
        "hard switch jump {hard_jump} vs bound {bound}"
    );
}

#[test]
fn paper_gains_under_a_1_khz_zero_order_hold_diverge() {
    // docs/paper.md (errata): the fast attitude pole B/J ≈ 3e4 s⁻¹ makes the sampled rate loop's pole
    // 1 − Ts B/J ≈ −29 at Ts = 1 ms. From Example 1's initial state the rates explode within a
    // few ticks and the run ends at the Euler singularity or with non-finite numbers.
    let params = Params::default();
    let cfg = profile::paper_config(&params, SwitchPolicy::Never).unwrap();
    let spec = scenario::Scenario::Example1.spec(&ScenarioOptions::default());
    let run = SampledRun {
        params,
        environment: Environment::default(),
        initial_state: spec.initial_state,
        setpoint: spec.setpoint,
        sample_period_s: 1e-3,
        duration_s: 0.05,
        actuators: Actuators::Ideal,
    };
    match scenario::run_sampled(&run, &cfg) {
        Err(e) => eprintln!("diverged as expected: {e}"),
        Ok(tr) => {
            let worst = tr.state.iter().map(rate_norm).fold(0.0, f64::max);
            assert!(
                worst > 1e3,
                "the sampled loop stayed bounded: max rate {worst}"
            );
        }
    }
    // The same initial state with the continuous-time paper profile is fine (Example 1).
}

fn flight_from_tilt(phi: f64, theta: f64, duration: f64) -> Trace {
    let mut x0 = State::zeros();
    x0[state::Z] = -10.0;
    x0[state::PHI] = phi;
    x0[state::THETA] = theta;
    scenario::run_flight(
        &Params::default(),
        &FlightDesign::default(),
        x0,
        Setpoint::at(0.0, 0.0, -10.0),
        duration,
        Environment::default(),
    )
    .unwrap()
}

#[test]
fn flight_profile_at_200_hz_recovers_from_30_deg_tilt_and_holds_altitude() {
    let d30 = 30f64.to_radians();
    for (phi, theta) in [(d30, 0.0), (0.0, -d30), (d30, -d30)] {
        let tr = flight_from_tilt(phi, theta, 12.0);
        assert!((tr.t[1] - tr.t[0] - 0.005).abs() < 1e-12);
        let i2 = at(&tr, 2.0);
        for row in &tr.state[i2..] {
            assert!(attitude_norm(row) < 0.05, "tilt {phi},{theta}: {row:?}");
        }
        let worst_z = tr
            .state
            .iter()
            .map(|r| (r[state::Z] + 10.0).abs())
            .fold(0.0, f64::max);
        assert!(
            worst_z < 0.5,
            "tilt {phi},{theta}: altitude error {worst_z}"
        );
        let last = tr.final_state().unwrap();
        assert!((last[state::Z] + 10.0).abs() < 0.02, "{last:?}");
        assert!(attitude_norm(&last) < 0.01, "{last:?}");
        // Mode 2 took over once converged and brought the drift back.
        assert_eq!(*tr.mode.last().unwrap(), 2);
        assert!(
            last[state::X].abs() < 0.1 && last[state::Y].abs() < 0.1,
            "{last:?}"
        );
        // Rotor commands stay within limits.
        let p = Params::default();
        for w in tr.omega.iter().flatten() {
            assert!(*w >= p.rotor_speed_min_rad_s - 1e-6 && *w <= p.rotor_speed_max_rad_s + 1e-6);
        }
    }
}

#[test]
fn flight_profile_switches_on_convergence_after_dwell_and_falls_back_under_a_big_kick() {
    // Hover at the setpoint; a 0.6 N·m roll pulse at 4 s tips the vehicle past mode 2's exit
    // region (0.5 rad): the supervisor falls back to mode 1, which recovers, then re-enters
    // mode 2 after the dwell.
    let design = FlightDesign::default();
    let params = profile::flight_params(&Params::default(), &design);
    let (cfg, _) = profile::flight_config(&params, &design).unwrap();
    let mut x0 = State::zeros();
    x0[state::Z] = -5.0;
    let env = Environment {
        disturbances: DisturbanceSchedule::new(vec![Disturbance {
            start_s: 4.0,
            end_s: 4.5,
            force_ned_n: [0.0; 3],
            torque_body_nm: [0.6, 0.0, 0.0],
        }]),
        ..Environment::default()
    };
    let run = SampledRun {
        params,
        environment: env,
        initial_state: x0,
        setpoint: Setpoint::at(0.0, 0.0, -5.0),
        sample_period_s: design.sample_period_s,
        duration_s: 12.0,
        actuators: Actuators::Rotors,
    };
    let tr = scenario::run_sampled(&run, &cfg).unwrap();
    // Converged from the start: mode 2 after exactly the dwell (0.5 s), not before.
    let first2 = tr.mode.iter().position(|&m| m == 2).unwrap();
    assert!(
        (tr.t[first2] - cfg.supervisor.dwell_s).abs() < 1e-9,
        "{}",
        tr.t[first2]
    );
    // The kick forces a fall-back, after which mode 2 is re-entered.
    let fallback = (first2..tr.len())
        .find(|&i| tr.mode[i] == 1)
        .expect("fall-back");
    assert!(
        tr.t[fallback] > 4.0 && tr.t[fallback] < 5.0,
        "{}",
        tr.t[fallback]
    );
    let exit = cfg.supervisor.exit.unwrap();
    let row = &tr.state[fallback];
    assert!(row[state::PHI].abs() > exit.attitude_rad || rate_norm(row) > exit.rate_rad_s);
    assert!(
        (fallback..tr.len()).any(|i| tr.mode[i] == 2),
        "never re-entered mode 2"
    );
    assert_eq!(*tr.mode.last().unwrap(), 2);
    let last = tr.final_state().unwrap();
    assert!(
        attitude_norm(&last) < 0.02 && (last[state::Z] + 5.0).abs() < 0.05,
        "{last:?}"
    );
    // Every switch is bumpless: no blend is active at a switching tick here (switches are
    // further apart than blend_s), so the command across it changes exactly as the old law's
    // own command does (bound 1 of `supervisor`), and never by the raw law difference |Δ|.
    let cmd = |i: usize| {
        Vector4::new(
            tr.u[i],
            tr.moments[i][0],
            tr.moments[i][1],
            tr.moments[i][2],
        )
    };
    let probe = Controller::new(&cfg, &params).unwrap();
    let mut switches = 0;
    for i in 1..tr.len() {
        if tr.mode[i] != tr.mode[i - 1] {
            switches += 1;
            let (from, to) = if tr.mode[i - 1] == 1 {
                (
                    quadd_controller::Mode::AttitudeAltitude,
                    quadd_controller::Mode::LinearPosition,
                )
            } else {
                (
                    quadd_controller::Mode::LinearPosition,
                    quadd_controller::Mode::AttitudeAltitude,
                )
            };
            let (xi, xp) = (st(&tr.state[i]), st(&tr.state[i - 1]));
            let own = (probe.law(from, &xi, &run.setpoint).unwrap()
                - probe.law(from, &xp, &run.setpoint).unwrap())
            .norm();
            let jump = (cmd(i) - cmd(i - 1)).norm();
            let raw = (probe.law(to, &xi, &run.setpoint).unwrap()
                - probe.law(from, &xi, &run.setpoint).unwrap())
            .norm();
            eprintln!(
                "switch at {:.3} s: jump {jump:.3e}, old law's own change {own:.3e}, |Δ| {raw:.3e}",
                tr.t[i]
            );
            assert!(jump <= own + 1e-9, "tick {i}: jump {jump} > bound {own}");
        }
    }
    assert!(switches >= 3, "{switches}");
}

#[test]
fn example3_with_pole_placed_mode2_returns_smoothly() {
    // The paper's conclusion: pole placement for "smooth convergence". All chain poles real and
    // slow on position: after the switch the x/y error decays without oscillation.
    use nalgebra::Complex;
    use quadd_controller::mode2::{self, ChainPoles, LinearFeedback};
    let opts = ScenarioOptions::default();
    let params = opts.params;
    let r = |s: f64| Complex::new(s, 0.0);
    let poles = ChainPoles {
        x: [r(-0.8), r(-1.2), r(-8.0), r(-10.0)],
        y: [r(-0.8), r(-1.2), r(-8.0), r(-10.0)],
        z: [r(-2.0), r(-3.0)],
        psi: [r(-3.0), r(-4.0)],
    };
    let (a, b) = quadd_dynamics::linearize::hover_linearization(&params);
    let k = mode2::place_chains(&a, &b, &poles).unwrap();
    let spec = scenario::Scenario::Example3.spec(&opts);
    let mut cfg = profile::paper_config(&params, spec.policy).unwrap();
    cfg.mode2 = LinearFeedback::new(
        k,
        &params,
        &quadd_controller::AltitudeGuards::paper(&params),
        f64::INFINITY,
    )
    .unwrap();
    let tr = scenario::run_continuous(&spec, &cfg, &opts).unwrap();
    let last = tr.final_state().unwrap();
    assert!(
        last[state::X].abs() < 0.01 && last[state::Y].abs() < 0.01,
        "{last:?}"
    );
    // Smooth: once the distance to the origin starts to shrink (the vehicle first coasts on its
    // drift velocity), it never grows again by more than integration noise.
    let i8 = at(&tr, 8.0);
    let dist: Vec<f64> = tr.state[i8..]
        .iter()
        .map(|s| s[state::X].hypot(s[state::Y]))
        .collect();
    let peak = dist
        .iter()
        .enumerate()
        .fold(
            (0, 0.0),
            |best, (i, &d)| if d > best.1 { (i, d) } else { best },
        )
        .0;
    let worst_rise = dist[peak..]
        .windows(2)
        .map(|w| w[1] - w[0])
        .fold(f64::NEG_INFINITY, f64::max);
    assert!(
        worst_rise <= 1e-9,
        "distance rose by {worst_rise} after its peak"
    );
}
