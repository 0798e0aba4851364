//! The `attitude` command profile in the closed loop: the flight stack's attitude-target law
//! (`quadd_controller::attitude_target`) flown by a simulated autopilot's own attitude loop
//! (`SimConfig::autopilot_inner_loop`: PX4's and ArduPilot's default gains), and the default
//! (`Rotors`) actuation unchanged bit for bit. Run in release:
//! `cargo test -p quadd-sim --release --test attitude_target -- --nocapture` (prints the
//! figures).

#![allow(missing_docs, reason = "test binary")]
#![allow(clippy::unwrap_used, reason = "tests: a panic is the failure report")]

use quadd_dynamics::inner_loop::AttitudeLoop;
use quadd_flight::Actuation;
use quadd_sim::CameraModel;
use quadd_sim::metrics::RunMetrics;
use quadd_sim::scenario::{self, VisionOptions, VisionScenario, VisionTrace};

/// FNV-1a over the bits of every sample of the trace (truth, estimate, rotor commands).
fn fingerprint(tr: &VisionTrace) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |v: f64| {
        for b in v.to_bits().to_le_bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    };
    for ((s, e), w) in tr.state.iter().zip(&tr.estimate).zip(&tr.omega) {
        s.iter().chain(e).chain(w).for_each(|&v| eat(v));
    }
    h
}

fn landing(seed: u64, camera: CameraModel) -> VisionOptions {
    let mut o = VisionOptions::new(VisionScenario::Landing);
    o.seed = seed;
    o.config.camera = camera;
    o
}

/// The landing of `seed` flown in the attitude actuation against `autopilot`, the law designed
/// for that autopilot's own time constant.
fn attitude_landing(seed: u64, autopilot: AttitudeLoop) -> RunMetrics {
    let mut o = landing(seed, CameraModel::Projected);
    o.record_trace = false;
    o.config.stack.actuation = Actuation::AttitudeTarget {
        inner_loop_time_constant_s: autopilot.time_constant_s(),
    };
    o.config.autopilot_inner_loop = Some(autopilot);
    scenario::run(&o).unwrap().metrics.unwrap()
}

/// Seeds of the batch.
const SEEDS: std::ops::Range<u64> = 0..12;

#[test]
fn seeded_landings_in_the_attitude_actuation_land_on_the_pad_with_px4_and_ardupilot_loops() {
    for (name, autopilot) in [
        ("px4", AttitudeLoop::px4()),
        ("ardupilot", AttitudeLoop::ardupilot()),
    ] {
        // GIVEN a batch of seeded landings, the law designed for the autopilot's τ
        let seeds: Vec<u64> = SEEDS.collect();
        let (a, b) = seeds.split_at(seeds.len() / 2);
        let runs: Vec<(u64, RunMetrics)> = std::thread::scope(|s| {
            let h = s.spawn(|| {
                a.iter()
                    .map(|&k| (k, attitude_landing(k, autopilot)))
                    .collect::<Vec<_>>()
            });
            let mut rest: Vec<_> = b
                .iter()
                .map(|&k| (k, attitude_landing(k, autopilot)))
                .collect();
            let mut all = h.join().unwrap();
            all.append(&mut rest);
            all
        });
        // THEN every one lands on the pad (not in place), within 5 cm, gently
        let mut errs = Vec::new();
        for (seed, m) in &runs {
            let err = m.touchdown_error_m.unwrap_or(f64::NAN);
            let speed = m.touchdown.map_or(f64::NAN, |t| t.speed);
            eprintln!(
                "{name} (τ {:.3} s) seed {seed}: landed {} in place {} error {:.2} cm speed \
                 {speed:.3} m/s",
                autopilot.time_constant_s(),
                m.landed,
                m.landed_in_place,
                100.0 * err
            );
            assert!(m.landed && !m.landed_in_place, "{name} seed {seed}: {m:#?}");
            assert!(err <= 0.05, "{name} seed {seed}: touchdown error {err} m");
            assert!(
                speed <= 0.3,
                "{name} seed {seed}: touchdown speed {speed} m/s"
            );
            assert_eq!(m.estimator_fault, None, "{name} seed {seed}");
            errs.push(err);
        }
        errs.sort_by(f64::total_cmp);
        eprintln!(
            "{name}: {} / {} landed; touchdown error median {:.2} cm, max {:.2} cm",
            runs.len(),
            runs.len(),
            100.0 * errs[errs.len() / 2],
            100.0 * errs[errs.len() - 1]
        );
    }
}

#[test]
fn a_stack_in_the_attitude_actuation_needs_an_autopilot_in_the_world_and_vice_versa() {
    let mut o = landing(1, CameraModel::Projected);
    o.config.autopilot_inner_loop = Some(AttitudeLoop::px4());
    assert!(scenario::run(&o).is_err());
    o.config.autopilot_inner_loop = None;
    o.config.stack.actuation = Actuation::AttitudeTarget {
        inner_loop_time_constant_s: 0.2,
    };
    assert!(scenario::run(&o).is_err());
    // An absurd time constant is refused, naming the key.
    o.config.autopilot_inner_loop = Some(AttitudeLoop::px4());
    o.config.stack.actuation = Actuation::AttitudeTarget {
        inner_loop_time_constant_s: 7.0,
    };
    let e = scenario::run(&o).unwrap_err().to_string();
    assert!(e.contains("link.inner_loop_time_constant_s"), "{e}");
}

/// The fingerprints of seed 3's landing (projected and rendered camera) recorded on the
/// commit before the attitude actuation existed (b344e8f), re-recorded when the marker pose
/// moved from OpenCV to `quadd_vision::pnp` (#27): the pose agrees with OpenCV's to 1e-9 m,
/// not bit for bit. Against the OpenCV pose, the same seed lands at the same tick (same
/// sample count); projected camera: touchdown error 3.5e-10 m and speed 5.4e-9 m/s apart, the
/// truth at most 6.5e-8 m apart over the run; rendered camera, where a pose 1e-9 m away can
/// flip a pixel's 8-bit rounding in a later frame: touchdown error 7.3e-7 m apart, the truth
/// at most 5.5e-5 m. Re-recorded for issue 26's search (1.5 m/s take-off climb, no wait at the
/// hover height, mode 1 following the pad before mode 2): seed 3 lands 1.4 s sooner (projected
/// 21726 samples, was 23141), touchdown error 4.1 mm (was 4.9 mm). The rendered row
/// re-recorded with it for the detector's border-edge corners (issue 26,
/// `quadd_vision::edge_refine`; worst pad error on rendered frames 0.32 → 0.04 of the bound):
/// 21641 samples, touchdown error 4.0616 mm, speed 0.16282 m/s. The projected row re-recorded
/// when the projected camera was re-fitted to those corners (inward bias 0.161 → 0.002 px):
/// 21636 samples, 4.0544 mm, 0.16249 m/s — within 0.01 mm of the rendered landing.
#[test]
fn the_default_rotor_actuation_flies_the_seeded_landing_bit_for_bit_as_before() {
    for (camera, fp, samples, err_bits, speed_bits) in [
        (
            CameraModel::Projected,
            0x33de_f5d7_0d1d_5077_u64,
            21636,
            0x3f70_9b5a_8db2_1ba9_u64,
            0x3fc4_cc69_3538_fc59_u64,
        ),
        (
            CameraModel::Rendered,
            0x9e02_4154_b8bd_331f,
            21641,
            0x3f70_a2ea_e2d7_f5e5,
            0x3fc4_d720_ee2a_e282,
        ),
    ] {
        let tr = scenario::run(&landing(3, camera)).unwrap();
        let m = tr.metrics.as_ref().unwrap();
        eprintln!(
            "{camera:?}: {} samples, fingerprint {:#x}, touchdown error {} m ({:#x}), speed {} m/s ({:#x})",
            tr.t.len(),
            fingerprint(&tr),
            m.touchdown_error_m.unwrap(),
            m.touchdown_error_m.unwrap().to_bits(),
            m.touchdown.unwrap().speed,
            m.touchdown.unwrap().speed.to_bits()
        );
        assert_eq!(tr.t.len(), samples, "{camera:?}");
        assert_eq!(fingerprint(&tr), fp, "{camera:?}");
        assert_eq!(
            m.touchdown_error_m.unwrap().to_bits(),
            err_bits,
            "{camera:?}"
        );
        assert_eq!(
            m.touchdown.unwrap().speed.to_bits(),
            speed_bits,
            "{camera:?}"
        );
    }
}
