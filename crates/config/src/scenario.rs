//! The scenarios of `quadd --sim`: the paper's Examples 1–3 (§6, paper profile) with their
//! pinned initial conditions, disturbances, switching rules and durations, and the controller
//! each one runs.
//!
//! `hover` and `landing` (the vision mission) run on `quadd-sim`'s world and flight stack
//! ([`crate::vision_run`]); [`paper_scenario`] refuses them with
//! [`ScenarioError::NotAvailable`] because they are not paper-profile scenarios.

use std::cell::Cell;

use nalgebra::SMatrix;
use quadd_controller::altitude::{AltitudeGuards, AltitudeLaw};
use quadd_controller::attitude::AttitudeLaw;
use quadd_controller::mode2::{self, Gain, LinearFeedback};
use quadd_controller::profile::paper_supervisor;
use quadd_controller::{ControllerConfig, ControllerError, Setpoint, SwitchPolicy};
use quadd_dynamics::environment::{Disturbance, DisturbanceSchedule};
use quadd_dynamics::integrate::AdaptiveConfig;
use quadd_dynamics::state;
use quadd_dynamics::{Params, State};

use crate::Config;

pub use quadd_sim::paper::{PaperRun, PaperScenario};
pub use quadd_sim::scenario::ScenarioName;

/// Why a scenario cannot run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScenarioError {
    /// The scenario needs parts that are not in this build.
    #[error("scenario `{0}` is not a paper-profile scenario (example1, example2, example3)")]
    NotAvailable(&'static str),
    /// The controller could not be built from the configuration.
    #[error("controller configuration: {0}")]
    Controller(#[from] ControllerError),
}

/// The one definition of the paper examples under `config`, which the daemon flies and
/// `quadrs.run_scenario` starts from: Example `name` from the `[mission]` keys (initial state,
/// torque pulse; their defaults are the paper's), the `[controller]` gains and the vehicle.
pub fn paper_scenario(name: ScenarioName, config: &Config) -> Result<PaperScenario, ScenarioError> {
    let m = &config.mission;
    let (initial, setpoint, disturbances, policy, duration) = match name {
        ScenarioName::Example1 => {
            let mut x = State::zeros();
            x[state::Z] = m.example1_z_m;
            x[state::PHI] = m.example1_attitude_rad[0];
            x[state::THETA] = m.example1_attitude_rad[1];
            x[state::PSI] = m.example1_attitude_rad[2];
            (
                x,
                Setpoint::at(0.0, 0.0, m.example1_z_m),
                DisturbanceSchedule::default(),
                SwitchPolicy::Never,
                10.0,
            )
        }
        ScenarioName::Example2 | ScenarioName::Example3 => {
            let pulse = DisturbanceSchedule::new(vec![Disturbance {
                start_s: m.example2_torque_start_s,
                end_s: m.example2_torque_end_s,
                force_ned_n: [0.0; 3],
                torque_body_nm: m.example2_torque_nm,
            }]);
            let policy = if name == ScenarioName::Example3 {
                SwitchPolicy::AtTime {
                    t_s: config.controller.mode2_switch_time_s,
                }
            } else {
                SwitchPolicy::Never
            };
            (
                State::zeros(),
                Setpoint::at(0.0, 0.0, 0.0),
                pulse,
                policy,
                20.0,
            )
        }
        ScenarioName::Hover | ScenarioName::Landing => {
            return Err(ScenarioError::NotAvailable(name.as_str()));
        }
    };
    Ok(PaperScenario {
        initial,
        setpoint,
        disturbances,
        controller: paper_controller(config, policy)?,
        default_duration_s: duration,
    })
}

/// The paper run of `scenario` under `config`: its vehicle's rigid body with ideal actuators
/// ([`Config::paper_vehicle`]), the `sim.integrator` with its `sim.rtol`, `sim.atol` and
/// `sim.h_max_s` settings, the `sim.imu_*` IMU with seed `sim.seed`, and the tick of
/// `loop.rate_hz` with `loop.physics_step_s` sub-steps; length `duration_s` (`None`: the
/// scenario's own).
pub fn paper_run(scenario: PaperScenario, config: &Config, duration_s: Option<f64>) -> PaperRun {
    PaperRun {
        scenario,
        params: config.paper_vehicle(),
        integrator: AdaptiveConfig {
            rtol: config.sim.rtol,
            atol: config.sim.atol,
            h_max: config.sim.h_max_s,
            h_init: config.sim.h_max_s.min(1e-4),
            ..AdaptiveConfig::default()
        },
        method: config.sim.integrator,
        imu: (config.sim.imu(), config.sim.seed),
        period_s: config.loop_.period_s(),
        substeps: config.loop_.substeps(),
        duration_s,
    }
}

/// The inputs of a mode-2 LQR design: the vehicle and the diagonals of Q and R.
#[derive(Debug, Clone, Copy, PartialEq)]
struct LqrInputs {
    params: Params,
    q_diag: [f64; 12],
    r_diag: [f64; 4],
}

thread_local! {
    /// The last mode-2 LQR design made on this thread: its inputs and the gain.
    static LAST_LQR: Cell<Option<(LqrInputs, Gain)>> = const { Cell::new(None) };
}

/// The mode-2 LQR gain for `params` and the diagonal weights `q_diag`, `r_diag`
/// ([`mode2::lqr_gain`]: the continuous Riccati solve, ≈ 1.8 ms, about a tenth of an Example 3
/// run). A pure function of its inputs, so the last result on this thread is reused when they
/// are equal (`run_scenario` and Monte Carlo fly the same vehicle run after run); the gain is
/// the same bit for bit.
fn lqr_gain_cached(
    params: &Params,
    q_diag: &[f64; 12],
    r_diag: &[f64; 4],
) -> Result<Gain, ControllerError> {
    let inputs = LqrInputs {
        params: *params,
        q_diag: *q_diag,
        r_diag: *r_diag,
    };
    if let Some((last, k)) = LAST_LQR.with(Cell::get)
        && last == inputs
    {
        return Ok(k);
    }
    let q = SMatrix::<f64, 12, 12>::from_diagonal(&SMatrix::<f64, 12, 1>::from(*q_diag));
    let r = SMatrix::<f64, 4, 4>::from_diagonal(&SMatrix::<f64, 4, 1>::from(*r_diag));
    let (k, _) = mode2::lqr_gain(params, &q, &r)?;
    LAST_LQR.with(|l| l.set(Some((inputs, k))));
    Ok(k)
}

/// The paper profile's controller with the gains of `[controller]`: Lemma 1 (K, B), Lemma 2
/// (α, β) with the paper guards, mode-2 continuous LQR with Q = diag(q), R = diag(r) on the
/// hover linearization, and the paper supervisor with `policy` and `blend_s`.
pub fn paper_controller(
    config: &Config,
    policy: SwitchPolicy,
) -> Result<ControllerConfig, ControllerError> {
    let c = &config.controller;
    let params = &config.paper_vehicle();
    let guards = AltitudeGuards::paper(params);
    let k = lqr_gain_cached(params, &c.lqr_q_diag, &c.lqr_r_diag)?;
    let mut supervisor = paper_supervisor(policy);
    supervisor.blend_s = c.blend_s;
    Ok(ControllerConfig {
        attitude: AttitudeLaw::diagonal(c.attitude_k_nm_per_rad, c.attitude_b_nm_s_per_rad)?,
        altitude: AltitudeLaw::new(
            c.altitude_alpha_per_s2,
            c.altitude_beta_per_s,
            params,
            guards,
        )?,
        mode2: LinearFeedback::new(k, params, &guards, f64::INFINITY)?,
        supervisor,
    })
}

#[cfg(test)]
#[allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "tests: a panic is the failure report"
)]
mod tests {
    use super::*;

    #[test]
    fn the_cached_lqr_gain_is_the_fresh_solve_and_follows_its_inputs() {
        let params = Params::default();
        let (q, r) = ([1.0; 12], [1.0; 4]);
        let fresh = |p: &Params, q: &[f64; 12], r: &[f64; 4]| {
            let qm = SMatrix::<f64, 12, 12>::from_diagonal(&SMatrix::<f64, 12, 1>::from(*q));
            let rm = SMatrix::<f64, 4, 4>::from_diagonal(&SMatrix::<f64, 4, 1>::from(*r));
            mode2::lqr_gain(p, &qm, &rm).unwrap().0
        };
        let k1 = lqr_gain_cached(&params, &q, &r).unwrap();
        assert_eq!(k1, fresh(&params, &q, &r));
        assert_eq!(lqr_gain_cached(&params, &q, &r).unwrap(), k1, "reused");
        // Another weight, another vehicle: a new design, not the cached one.
        let mut q2 = q;
        q2[2] = 50.0;
        let k2 = lqr_gain_cached(&params, &q2, &r).unwrap();
        assert_eq!(k2, fresh(&params, &q2, &r));
        assert_ne!(k2, k1);
        // (The hover linearization of eq. (24)–(26) sees the vehicle through g and J only.)
        let stiffer = Params {
            jx: params.jx * 1.5,
            ..params
        };
        let k3 = lqr_gain_cached(&stiffer, &q2, &r).unwrap();
        assert_eq!(k3, fresh(&stiffer, &q2, &r));
        assert_ne!(k3, k2);
    }
    use nalgebra::Vector4;
    use quadd_controller::Controller;
    use quadd_controller::profile::paper_config;
    use quadd_dynamics::Params;
    use quadd_dynamics::integrate::Method;
    use quadd_sim::paper::{PaperTrace, run_paper};

    /// Example `name` as `quadd --sim` flies it under the default configuration (200 Hz,
    /// 1 ms physics steps), with `edit` applied to its definition first.
    fn fly(name: ScenarioName, edit: impl FnOnce(&mut PaperScenario)) -> PaperTrace {
        let config = Config::default();
        let mut scenario = paper_scenario(name, &config).unwrap();
        edit(&mut scenario);
        run_paper(&paper_run(scenario, &config, None), None).unwrap()
    }

    fn at(trace: &PaperTrace, t: f64) -> usize {
        trace
            .t
            .iter()
            .position(|&s| s >= t - 1e-9)
            .expect("time inside the trace")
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
    fn default_gains_equal_the_controller_crates_paper_profile() {
        let config = Config::default();
        let ours = paper_controller(&config, SwitchPolicy::AtTime { t_s: 8.0 }).unwrap();
        let theirs =
            paper_config(&config.paper_vehicle(), SwitchPolicy::AtTime { t_s: 8.0 }).unwrap();
        assert_eq!(ours, theirs);
    }

    #[test]
    fn vision_scenarios_are_not_paper_scenarios() {
        let e = paper_scenario(ScenarioName::Landing, &Config::default()).unwrap_err();
        assert!(
            e.to_string().contains("not a paper-profile scenario"),
            "{e}"
        );
    }

    #[test]
    fn example1_attitude_converges_and_altitude_stays_at_minus_10() {
        let tr = fly(ScenarioName::Example1, |_| {});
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
        let tr = fly(ScenarioName::Example2, |_| {});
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
    fn sim_integrator_selects_the_paper_integrator_and_both_fly_example3_alike() {
        // GIVEN the default configuration (Radau IIA) and one that selects Dormand–Prince
        let dopri_config =
            Config::from_toml_str("[sim]\nintegrator = \"dopri5\"\n", "test.toml").unwrap();
        let radau_config = Config::default();
        assert_eq!(radau_config.sim.integrator, Method::Radau5);
        assert!(Config::from_toml_str("[sim]\nintegrator = \"euler\"\n", "t.toml").is_err());
        let fly_with = |config: &Config| {
            let scenario = paper_scenario(ScenarioName::Example3, config).unwrap();
            let run = paper_run(scenario, config, None);
            (run.method, run_paper(&run, None).unwrap())
        };
        let (radau_method, radau) = fly_with(&radau_config);
        let (dopri_method, dopri) = fly_with(&dopri_config);
        // THEN the key reaches the run and changes how it is integrated …
        assert_eq!(
            (radau_method, dopri_method),
            (Method::Radau5, Method::Dopri5)
        );
        assert!(radau.stats.jacobians > 0 && dopri.stats.jacobians == 0);
        assert_ne!(radau.state, dopri.state);
        // … and not what is flown: the same trajectory to within the tolerance
        for (a, b) in radau.state.iter().zip(&dopri.state) {
            for i in 0..12 {
                assert!((a[i] - b[i]).abs() < 1e-8, "{a:?} vs {b:?}");
            }
        }
    }

    #[test]
    fn example3_switches_at_8_s_and_returns_to_the_origin() {
        let tr = fly(ScenarioName::Example3, |_| {});
        // The sample at 8 s ends the last step flown in mode 1; mode 2 flies from 8 s on.
        let i8 = at(&tr, 8.0);
        assert!(tr.mode[..=i8].iter().all(|&m| m == 1));
        assert!(
            tr.mode[i8 + 1..].iter().all(|&m| m == 2),
            "fell back to mode 1"
        );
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
    fn example3_switch_is_bumpless_within_the_documented_bound_with_the_blend_option() {
        // GIVEN Example 3 with the bumpless-transfer option (the default is the paper's hard
        // switch, checked at the end),
        let blend = 0.1;
        let tr = fly(ScenarioName::Example3, |s| {
            s.controller.supervisor.blend_s = blend;
        });
        let params = Params::default();
        let cfg = paper_config(&params, SwitchPolicy::Never).unwrap();
        let probe = Controller::new(&cfg, &params).unwrap();
        let sp = Setpoint::at(0.0, 0.0, 0.0);
        let cmd = |tr: &PaperTrace, i: usize| {
            Vector4::new(
                tr.u[i],
                tr.moments[i][0],
                tr.moments[i][1],
                tr.moments[i][2],
            )
        };
        let law = |mode, i: usize| {
            probe
                .law(mode, &State::from_column_slice(&tr.state[i]), &sp)
                .unwrap()
        };
        let old = |i| law(quadd_controller::Mode::AttitudeAltitude, i);
        let new = |i| law(quadd_controller::Mode::LinearPosition, i);
        // The switch is decided at the 8 s tick: the sample at 8 s is still mode 1's.
        let i8 = at(&tr, 8.0);
        assert!((cmd(&tr, i8) - old(i8)).norm() < 1e-9);
        // Bound 1: across the switch the command moves at most as the old law itself does.
        let jump = (cmd(&tr, i8 + 1) - cmd(&tr, i8)).norm();
        let bound = (old(i8 + 1) - old(i8)).norm();
        assert!(jump <= bound + 1e-9, "jump {jump} > bound {bound}");
        // Bound 2: during the blend each sample changes by at most the new law's own change
        // plus |Δ| Ts / blend_s.
        let delta = (old(i8) - new(i8)).norm();
        for i in i8 + 2..at(&tr, 8.0 + blend + 0.01) {
            let step = (cmd(&tr, i) - cmd(&tr, i - 1)).norm();
            let b = (new(i) - new(i - 1)).norm() + delta * 1e-3 / blend;
            assert!(step <= b + 1e-9, "sample {i}: step {step} > {b}");
        }
        // A hard switch (blend 0, the default) breaks bound 1 here, so the test can fail.
        assert_eq!(Config::default().controller.blend_s, 0.0);
        let hard = fly(ScenarioName::Example3, |_| {});
        let hard_jump = (cmd(&hard, i8 + 1) - cmd(&hard, i8)).norm();
        assert!(
            hard_jump > 3.0 * bound,
            "hard switch jump {hard_jump} vs bound {bound}"
        );
    }

    #[test]
    fn example3_with_pole_placed_mode2_returns_smoothly() {
        // The paper's conclusion: pole placement for "smooth convergence". All chain poles real
        // and slow on position: after the switch the x/y error decays without oscillation.
        use nalgebra::Complex;
        use quadd_controller::mode2::ChainPoles;
        let params = Params::default();
        let r = |s: f64| Complex::new(s, 0.0);
        let poles = ChainPoles {
            x: [r(-0.8), r(-1.2), r(-8.0), r(-10.0)],
            y: [r(-0.8), r(-1.2), r(-8.0), r(-10.0)],
            z: [r(-2.0), r(-3.0)],
            psi: [r(-3.0), r(-4.0)],
        };
        let (a, b) = quadd_dynamics::linearize::hover_linearization(&params);
        let k = mode2::place_chains(&a, &b, &poles).unwrap();
        let tr = fly(ScenarioName::Example3, |s| {
            s.controller.mode2 =
                LinearFeedback::new(k, &params, &AltitudeGuards::paper(&params), f64::INFINITY)
                    .unwrap();
        });
        let last = tr.final_state().unwrap();
        assert!(
            last[state::X].abs() < 0.01 && last[state::Y].abs() < 0.01,
            "{last:?}"
        );
        // Smooth: once the distance to the origin starts to shrink (the vehicle first coasts on
        // its drift velocity), it never grows again by more than integration noise.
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
}
