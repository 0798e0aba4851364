//! Benchmarks of the plant's hot paths: the eq. (13) derivative, one RK4 step with ideal
//! actuators, and one full `Plant::step` with rotors and motor lag.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Vector3;
use quadd_dynamics::environment::Environment;
use quadd_dynamics::integrate::rk4_step;
use quadd_dynamics::model::deriv;
use quadd_dynamics::plant::{Actuation, Plant, PlantState};
use quadd_dynamics::{Params, State};

fn sample_state() -> State {
    State::from_column_slice(&[
        0.1, -0.2, -1.5, 0.3, 0.1, -0.05, 0.2, -0.1, 0.4, 0.5, -0.3, 0.1,
    ])
}

fn benches(c: &mut Criterion) {
    let p = Params::default();
    let x = sample_state();
    let m = Vector3::new(0.01, -0.02, 0.001);
    let u = 8.0;

    c.bench_function("deriv", |b| {
        b.iter(|| deriv(black_box(&p), black_box(&x), black_box(u), black_box(&m)));
    });

    c.bench_function("rk4_step_ideal", |b| {
        b.iter(|| {
            rk4_step(
                |_t, s| deriv(&p, s, u, &m),
                0.0,
                black_box(&x),
                black_box(1e-3),
            )
        });
    });

    let flight = Params {
        motor_time_constant_s: 0.02,
        ..Params::default()
    };
    let plant = Plant::new(flight, Environment::default());
    let mut s = PlantState::new(&flight, x);
    let cmd = Actuation::RotorSpeeds([2600.0, 2610.0, 2620.0, 2605.0]);
    c.bench_function("plant_step_rotor_lag", |b| {
        b.iter(|| {
            s.x = x;
            plant.step(black_box(&mut s), black_box(&cmd), 1e-3)
        });
    });
}

criterion_group!(model, benches);
criterion_main!(model);
