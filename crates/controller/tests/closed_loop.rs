//! Closed-loop tests of the flight profile's sampled design, and of why the paper profile cannot
//! be sampled (the paper's lemmas and examples in continuous time are tested on the one stepper:
//! `quadd-sim`'s `tests/paper.rs` and `quadd-daemon`'s `scenario` tests). Run in release:
//! `cargo test -p quadd-controller --release`.

// Reason: test helpers outside #[test] functions panic on failure by design.
#![allow(clippy::unwrap_used)]

use harness::{Actuators, SampledRun, Trace};
use nalgebra::Vector4;
use quadd_controller::controller::{Controller, Setpoint};
use quadd_controller::profile::{self, FlightDesign};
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
fn paper_gains_under_a_1_khz_zero_order_hold_diverge() {
    // docs/paper.md (errata): the fast attitude pole B/J ≈ 3e4 s⁻¹ makes the sampled rate loop's pole
    // 1 − Ts B/J ≈ −29 at Ts = 1 ms. From Example 1's initial state the rates explode within a
    // few ticks and the run ends at the Euler singularity or with non-finite numbers.
    let params = Params::default();
    let cfg = profile::paper_config(&params, SwitchPolicy::Never).unwrap();
    // Example 1's initial state: 30° of roll and pitch at 10 m.
    let mut x0 = State::zeros();
    x0[state::Z] = -10.0;
    x0[state::PHI] = std::f64::consts::FRAC_PI_6;
    x0[state::THETA] = -std::f64::consts::FRAC_PI_6;
    let run = SampledRun {
        params,
        environment: Environment::default(),
        initial_state: x0,
        setpoint: Setpoint::at(0.0, 0.0, -10.0),
        sample_period_s: 1e-3,
        duration_s: 0.05,
        actuators: Actuators::Ideal,
    };
    match harness::run_sampled(&run, &cfg) {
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
    harness::run_flight(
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
    let tr = harness::run_sampled(&run, &cfg).unwrap();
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

/// The zero-order-hold harness of these tests: at each tick the controller steps on the true
/// state and its command is held for Ts while [`Plant::step`] advances the vehicle — a check of
/// the controller design in isolation (the product loop is `quadd_sim::session`).
mod harness {
    use quadd_controller::ControllerError;
    use quadd_controller::controller::{Controller, ControllerConfig, Setpoint};
    use quadd_controller::profile::{self, FlightDesign};
    use quadd_dynamics::Params;
    use quadd_dynamics::environment::Environment;
    use quadd_dynamics::plant::{Actuation, Plant, PlantState};
    use quadd_dynamics::state::State;

    /// How the harness drives the plant.
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    pub enum Actuators {
        /// The law's wrench applied exactly (no rotor limits, no lag).
        Ideal,
        /// The allocator's rotor speeds, clipped to the rotor limits and lagged.
        Rotors,
    }

    /// A sampled closed loop.
    pub struct SampledRun {
        pub params: Params,
        pub environment: Environment,
        pub initial_state: State,
        pub setpoint: Setpoint,
        pub sample_period_s: f64,
        pub duration_s: f64,
        pub actuators: Actuators,
    }

    /// One row per tick.
    #[derive(Debug, Default)]
    pub struct Trace {
        pub t: Vec<f64>,
        pub state: Vec<[f64; 12]>,
        pub u: Vec<f64>,
        pub moments: Vec<[f64; 3]>,
        pub mode: Vec<u8>,
        pub omega: Vec<[f64; 4]>,
    }

    impl Trace {
        pub fn len(&self) -> usize {
            self.t.len()
        }

        pub fn final_state(&self) -> Option<[f64; 12]> {
            self.state.last().copied()
        }
    }

    pub fn run_sampled(
        run: &SampledRun,
        config: &ControllerConfig,
    ) -> Result<Trace, ControllerError> {
        let dt = run.sample_period_s;
        let n = (run.duration_s / dt).round() as usize;
        let plant = Plant::new(run.params, run.environment.clone());
        let mut ctrl = Controller::new(config, &run.params)?;
        let mut s = PlantState::new(&run.params, run.initial_state);
        let mut trace = Trace::default();
        for k in 0..=n {
            let t = k as f64 * dt;
            let cmd = ctrl.step(t, &s.x, &run.setpoint)?;
            let m = cmd.wrench.moments;
            trace.t.push(t);
            trace.state.push(s.x.into());
            trace.u.push(cmd.wrench.u);
            trace.moments.push([m.x, m.y, m.z]);
            trace.mode.push(cmd.mode.number());
            trace.omega.push(cmd.allocation.omega_rad_s);
            if k == n {
                break;
            }
            let act = match run.actuators {
                Actuators::Ideal => Actuation::Wrench {
                    u: cmd.wrench.u,
                    moments: cmd.wrench.moments,
                },
                Actuators::Rotors => Actuation::RotorSpeeds(cmd.allocation.omega_rad_s),
            };
            s.t = t;
            plant.step(&mut s, &act, dt)?;
        }
        Ok(trace)
    }

    /// The flight profile: its gains, 200 Hz zero-order hold, rotor limits and motor lag.
    pub fn run_flight(
        base: &Params,
        design: &FlightDesign,
        initial_state: State,
        setpoint: Setpoint,
        duration_s: f64,
        environment: Environment,
    ) -> Result<Trace, ControllerError> {
        let params = profile::flight_params(base, design);
        let (config, _) = profile::flight_config(&params, design)?;
        run_sampled(
            &SampledRun {
                params,
                environment,
                initial_state,
                setpoint,
                sample_period_s: design.sample_period_s,
                duration_s,
                actuators: Actuators::Rotors,
            },
            &config,
        )
    }
}
