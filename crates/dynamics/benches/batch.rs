//! The batched plant against a loop of scalar RK4 steps, in one run: n = 4096 vehicles of
//! eq. (13), RK4 steps of 1 ms, reported as vehicle-steps per second (criterion's element
//! throughput). The batch (rows bit for bit the scalar step) runs on 1 and 2 threads, one step
//! per call (`step`) and five steps per call with the inputs held (`step_n`, a 200 Hz control
//! tick over the 1 kHz plant).
//!
//! Run: `cargo bench --locked -p quadd-dynamics --bench batch`

use std::hint::black_box;
use std::num::NonZeroUsize;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use nalgebra::Vector3;
use quadd_dynamics::batch::BatchSim;
use quadd_dynamics::integrate::rk4_step;
use quadd_dynamics::model::deriv;
use quadd_dynamics::sensors::Rng;
use quadd_dynamics::{Params, State};

const N: usize = 4096;
const DT: f64 = 1e-3;

/// Random states near hover with slow body rates (|ω| ≤ 0.009 rad/s) and zero moments, so that
/// stepping on in place for a whole measurement (≤ 5·10⁴ steps, 50 s simulated) stays far from
/// the Euler singularity: torque-free, |ω| is conserved and θ moves by at most 0.45 rad.
fn fleet() -> (Vec<State>, Vec<f64>, [Vec<f64>; 3]) {
    let mut rng = Rng::new(4096);
    let states = (0..N)
        .map(|_| {
            let mut s = State::zeros();
            for k in 0..9 {
                s[k] = rng.uniform_range(-0.5, 0.5);
            }
            for k in 9..12 {
                s[k] = rng.uniform_range(-0.005, 0.005);
            }
            s
        })
        .collect();
    let u = (0..N).map(|_| rng.uniform_range(7.0, 9.0)).collect();
    let m = std::array::from_fn(|_| vec![0.0; N]);
    (states, u, m)
}

fn benches(c: &mut Criterion) {
    let p = Params::default();
    let (states, u, m) = fleet();
    let flat: Vec<f64> = states.iter().flat_map(|s| s.iter().copied()).collect();

    let mut group = c.benchmark_group("rk4_4096_vehicles");
    group.throughput(Throughput::Elements(N as u64));

    // Both step on in place from the same start: nothing but the steps is timed.
    let moments: Vec<Vector3<f64>> = (0..N)
        .map(|i| Vector3::new(m[0][i], m[1][i], m[2][i]))
        .collect();
    group.bench_function("scalar_loop", |b| {
        let mut xs = states.clone();
        b.iter(|| {
            for ((x, ui), mi) in xs.iter_mut().zip(&u).zip(&moments) {
                *x = rk4_step(|_t, s| deriv(&p, s, *ui, mi), 0.0, x, DT)
                    .expect("states inside the envelope");
            }
            black_box(&xs);
        });
    });

    for threads in [1, 2] {
        for steps in [1, 5] {
            let mut batch = BatchSim::new(N, p, DT).expect("a valid batch");
            batch.set_threads(NonZeroUsize::new(threads).expect("threads > 0"));
            batch.set_rows(&flat).expect("n x 12 rows");
            let k = NonZeroUsize::new(steps).expect("steps > 0");
            group.throughput(Throughput::Elements((N * steps) as u64));
            group.bench_function(format!("batch_threads_{threads}_steps_{steps}"), |b| {
                b.iter(|| {
                    batch
                        .step_n(black_box(&u), [&m[0], &m[1], &m[2]], k)
                        .expect("states inside the envelope");
                });
            });
        }
    }
    group.finish();
}

criterion_group!(batch, benches);
criterion_main!(batch);
