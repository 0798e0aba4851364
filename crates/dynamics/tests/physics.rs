//! Physical checks of the plant against closed-form solutions and conservation laws.

#![allow(missing_docs, reason = "test binary")]

use nalgebra::Vector3;
use quadd_dynamics::integrate::{AdaptiveConfig, Dopri5, rk4_step};
use quadd_dynamics::model::{angular_momentum_ned, deriv, rotational_energy};
use quadd_dynamics::state::{self, State};
use quadd_dynamics::{DynamicsError, Params};

#[test]
fn free_fall_follows_half_g_t_squared() {
    let p = Params::default();
    let z0 = -100.0;
    let mut x = State::zeros();
    x[state::Z] = z0;
    let dt = 1e-3;
    let zero = Vector3::zeros();
    for k in 1..=3000 {
        x = rk4_step(|_t, s| deriv(&p, s, 0.0, &zero), 0.0, &x, dt).unwrap();
        let t = f64::from(k) * dt;
        // RK4 is exact for this quadratic; only rounding remains.
        assert!(
            (x[state::Z] - (z0 + 0.5 * p.g * t * t)).abs() < 1e-9,
            "t = {t}"
        );
        assert!((x[state::VZ] - p.g * t).abs() < 1e-10);
    }
}

#[test]
fn hover_stays_put_for_ten_seconds() {
    let p = Params::default();
    let mut x = State::zeros();
    x[state::Z] = -1.5;
    x[state::PSI] = 0.7;
    let x0 = x;
    let zero = Vector3::zeros();
    let dt = 1e-3;
    for _ in 0..10_000 {
        x = rk4_step(|_t, s| deriv(&p, s, p.m * p.g, &zero), 0.0, &x, dt).unwrap();
    }
    assert!(
        (x - x0).abs().max() < 1e-12,
        "drift {}",
        (x - x0).abs().max()
    );
}

#[test]
fn torque_free_tumbling_conserves_momentum_and_energy() {
    let p = Params::default();
    // A generic spin about all three axes whose pitch stays clear of ±π/2 over the 10 s.
    let mut x = State::zeros();
    x[state::P] = 0.3;
    x[state::Q] = 0.05;
    x[state::R] = 0.4;
    let l0 = angular_momentum_ned(&p, &x);
    let e0 = rotational_energy(&p, &x);
    let zero = Vector3::zeros();
    let dt = 1e-4;
    let mut t = 0.0;
    for _ in 0..100_000 {
        x = rk4_step(|_t, s| deriv(&p, s, 0.0, &zero), t, &x, dt).unwrap();
        t += dt;
    }
    assert!((t - 10.0).abs() < 1e-9);
    let l = angular_momentum_ned(&p, &x);
    let e = rotational_energy(&p, &x);
    assert!(
        (l - l0).norm() / l0.norm() < 1e-9,
        "ΔL/L = {}",
        (l - l0).norm() / l0.norm()
    );
    assert!((e - e0).abs() / e0 < 1e-9, "ΔE/E = {}", (e - e0).abs() / e0);
    // The body really tumbled (the test would be trivial otherwise).
    assert!((state::body_rates(&x) - Vector3::new(0.3, 0.05, 0.4)).norm() > 1e-3);
}

#[test]
fn dopri5_matches_a_fine_rk4_reference_on_the_full_model() {
    let p = Params::default();
    let mut x0 = State::zeros();
    x0[state::PHI] = 0.4;
    x0[state::THETA] = -0.3;
    x0[state::P] = 1.0;
    x0[state::R] = -0.5;
    x0[state::VX] = 2.0;
    let u = 0.9 * p.m * p.g;
    let m = Vector3::new(0.001, -0.002, 0.0005);
    let f = |_t: f64, s: &State| deriv(&p, s, u, &m);

    // Reference: RK4 at 1e-5 s (error ≈ 1e-13 here).
    let mut xr = x0;
    let mut t = 0.0;
    for _ in 0..200_000 {
        xr = rk4_step(f, t, &xr, 1e-5).unwrap();
        t += 1e-5;
    }

    for rtol in [1e-6, 1e-9] {
        let cfg = AdaptiveConfig {
            rtol,
            atol: rtol,
            ..AdaptiveConfig::default()
        };
        let mut s = Dopri5::new(cfg, 0.0, x0);
        s.advance_to(f, 2.0).unwrap();
        let err = (s.state() - xr).abs().max();
        assert!(err < 100.0 * rtol, "rtol {rtol}: error {err}");
    }
}

#[test]
fn integrators_refuse_the_euler_singularity() {
    let p = Params::default();
    let mut x = State::zeros();
    x[state::Q] = 10.0; // pitch up fast: θ reaches π/2 in ≈ 0.16 s
    let zero = Vector3::zeros();
    let mut s = Dopri5::new(AdaptiveConfig::default(), 0.0, x);
    let r = s.advance_to(|_t, y| deriv(&p, y, 0.0, &zero), 1.0);
    assert!(
        matches!(
            r,
            Err(DynamicsError::EulerSingularity { .. } | DynamicsError::StepSizeUnderflow { .. })
        ),
        "{r:?}"
    );
    assert!(s.state().iter().all(|v| v.is_finite()));
}
