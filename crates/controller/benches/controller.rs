//! Hot path: one full controller step (supervisor + law + blend + allocation). A whole
//! Example 3 run on the one stepper is benched in `quadd-daemon` (`benches/executor.rs`).

#![allow(missing_docs)] // Reason: criterion's macros generate undocumented items.
#![allow(clippy::unwrap_used)] // Reason: a bench set-up failure should abort the bench loudly.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use quadd_controller::controller::{Controller, Setpoint};
use quadd_controller::profile::{self, FlightDesign};
use quadd_controller::supervisor::SwitchPolicy;
use quadd_dynamics::Params;
use quadd_dynamics::state::{self, State};

fn bench_step(c: &mut Criterion) {
    let params = Params::default();
    let mut x = State::zeros();
    x[state::Z] = -9.8;
    x[state::PHI] = 0.1;
    x[state::THETA] = -0.05;
    x[state::P] = 0.2;
    x[state::X] = 0.3;
    let sp = Setpoint::at(0.0, 0.0, -10.0);

    let cfg = profile::paper_config(&params, SwitchPolicy::Never).unwrap();
    let mut ctrl = Controller::new(&cfg, &params).unwrap();
    let mut t = 0.0;
    c.bench_function("controller_step_mode1_paper", |b| {
        b.iter(|| {
            t += 1e-3;
            black_box(ctrl.step(black_box(t), black_box(&x), &sp).unwrap())
        });
    });

    let design = FlightDesign::default();
    let fp = profile::flight_params(&params, &design);
    let (fcfg, _) = profile::flight_config(&fp, &design).unwrap();
    let mut ctrl = Controller::new(&fcfg, &fp).unwrap();
    ctrl.supervisor_mut()
        .force_mode(quadd_controller::Mode::LinearPosition);
    let mut t = 0.0;
    c.bench_function("controller_step_mode2_flight", |b| {
        b.iter(|| {
            t += 5e-3;
            black_box(ctrl.step(black_box(t), black_box(&x), &sp).unwrap())
        });
    });
}

criterion_group!(benches, bench_step);
criterion_main!(benches);
