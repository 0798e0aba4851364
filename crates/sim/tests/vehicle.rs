//! The vehicle, camera and pad the configuration describes fly in the closed loop: the
//! simulated truth and the flight stack's design both take them (docs/vehicle.md).

#![allow(missing_docs, reason = "test binary")]
#![allow(clippy::unwrap_used, reason = "tests: a panic is the failure report")]

use quadd_dynamics::Params;
use quadd_dynamics::params::Frame;
use quadd_sim::scenario::{self, VisionOptions, VisionScenario};
use quadd_vision::pad::{PadConfig, PadMarker};

fn landing(seed: u64) -> VisionOptions {
    let mut o = VisionOptions::new(VisionScenario::Landing);
    o.seed = seed;
    o
}

/// The heavier X-frame vehicle of docs/vehicle.md, with the flight profile's air.
fn x_vehicle() -> Params {
    Params {
        m: 1.4,
        l: 0.22,
        jx: 0.015,
        jy: 0.016,
        jz: 0.028,
        b: 5.5e-7,
        d: 1.1e-8,
        rotor_speed_min_rad_s: 900.0,
        rotor_speed_max_rad_s: 3300.0,
        motor_time_constant_s: 0.03,
        frame: Frame::X,
        ..quadd_flight::config::flight_vehicle()
    }
}

fn lands(o: &VisionOptions) -> scenario::VisionTrace {
    let tr = scenario::run(o).unwrap();
    let m = tr.metrics.as_ref().unwrap();
    assert!(m.landed && !m.landed_in_place, "{m:#?}");
    let err = m.touchdown_error_m.unwrap();
    assert!(err <= 0.05, "touchdown error {err} m");
    tr
}

#[test]
fn a_heavier_x_frame_vehicle_is_the_truth_and_the_design_and_lands() {
    // GIVEN the default landing and the same seed with the X-frame vehicle
    let default = lands(&landing(11));
    let mut o = landing(11);
    o.config.params = x_vehicle();
    o.config.stack.vehicle = x_vehicle();
    let heavy = lands(&o);
    // THEN it lands, and flies differently: its hover needs more thrust (u = m g).
    let hover_u = |tr: &scenario::VisionTrace| {
        let i = tr.t.iter().position(|&t| t >= 10.0).unwrap();
        tr.u[i]
    };
    assert!((hover_u(&default) / (0.8 * 9.81) - 1.0).abs() < 0.1);
    assert!((hover_u(&heavy) / (1.4 * 9.81) - 1.0).abs() < 0.1);
    assert_ne!(default.state, heavy.state);
}

#[test]
fn a_model_error_flies_against_the_unchanged_design() {
    // GIVEN a truth 20 % heavier than the design, with 15 % weaker rotors
    let mut o = landing(12);
    o.config.params.m *= 1.2;
    o.config.params.b *= 0.85;
    // WHEN it flies without the vertical disturbance observer, the proportional altitude laws
    // hold it a/α below the climb's set-point: it never reaches the hover height.
    let mut without = o.clone();
    without.config.stack.vertical_disturbance_limit_m_s2 = 0.0;
    without.duration_s = Some(20.0);
    let stalled = scenario::run(&without).unwrap();
    assert!(!stalled.metrics.unwrap().landed);
    // THEN with it, it lands, and at the end of the hover hold it is at the hover height
    // within 5 cm on a thrust command of the truth's weight over the truth's rotor factor.
    let tr = lands(&o);
    let hover = quadd_sim::scenario::PHASE_NAMES
        .iter()
        .position(|p| *p == "hover")
        .unwrap();
    let i = tr
        .phase
        .iter()
        .rposition(|&p| usize::from(p) == hover)
        .unwrap();
    let need = 0.96 * 9.81 / 0.85;
    assert!(
        (tr.u[i] / need - 1.0).abs() < 0.05,
        "u = {} N, need {need}",
        tr.u[i]
    );
    let height = -tr.state[i][quadd_dynamics::state::Z];
    assert!(
        (height - 1.5).abs() < 0.05,
        "height {height} m at t = {}",
        tr.t[i]
    );
}

#[test]
fn a_turned_offset_camera_with_its_own_intrinsics_lands() {
    // GIVEN the camera 10 cm ahead of the centre of mass, turned 90° about its optical axis,
    // with fx = fy = 600 px and k1 = -0.1 (the renderer distorts, the detector undistorts)
    let mut o = landing(13);
    let cam = &mut o.config.stack.camera;
    cam.extrinsics.offset_body_m = [0.10, 0.0, 0.05];
    cam.extrinsics.mount_rpy_rad = [0.0, 0.0, std::f64::consts::FRAC_PI_2];
    cam.intrinsics.fx = 600.0;
    cam.intrinsics.fy = 600.0;
    cam.intrinsics.distortion[0] = -0.1;
    // AND the pad's small marker at the camera's spot at touchdown (pad north 0.10 m), so the
    // end of the descent keeps a fix (docs/vehicle.md)
    o.config.stack.pad.markers[1].center_north_m = 0.10;
    o.config.stack.pad.markers[0].center_north_m = 0.40;
    assert_eq!(o.config.stack.markers_in_view_at_touchdown(), vec![1]);
    lands(&o);
}

#[test]
fn a_pad_of_other_markers_from_another_dictionary_lands() {
    // GIVEN a pad of DICT_5X5_100 ids 42 (0.30 m, 0.30 m pad-east) and 7 (0.08 m at the origin)
    let mut o = landing(14);
    o.config.stack.pad = PadConfig {
        dictionary: "DICT_5X5_100".into(),
        markers: vec![
            PadMarker {
                id: 42,
                size_m: 0.30,
                center_north_m: 0.0,
                center_east_m: 0.30,
            },
            PadMarker {
                id: 7,
                size_m: 0.08,
                center_north_m: 0.0,
                center_east_m: 0.0,
            },
        ],
    };
    let tr = lands(&o);
    assert!(tr.metrics.unwrap().detections > 100);
}
