//! The configuration's unit tests.

use quadd_dynamics::Params;
use quadd_vision::camera::Intrinsics;

use super::*;

/// A fresh directory under the system temp dir for one test.
fn scratch(tag: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("quadd-config-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn load_refuses_non_regular_files_before_reading_them() {
    let dir = scratch("nonregular");
    for (path, kind) in [
        (std::path::PathBuf::from("/dev/zero"), "character device"),
        (std::path::PathBuf::from("/dev/null"), "character device"),
        (dir.clone(), "directory"),
    ] {
        let e = Config::load(&path).unwrap_err();
        assert_eq!(e.file, path.display().to_string());
        assert!(e.message.contains("not a regular file"), "{path:?}: {e}");
        assert!(e.message.contains(kind), "{path:?}: {e}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn load_bounds_the_file_size_and_accepts_the_bound() {
    let dir = scratch("size");
    // A comment-only file of exactly MAX_CONFIG_BYTES bytes loads (the defaults) ...
    let at = dir.join("at.toml");
    let mut text = "#".repeat(MAX_CONFIG_BYTES as usize - 1);
    text.push('\n');
    std::fs::write(&at, &text).unwrap();
    assert_eq!(Config::load(&at).unwrap(), Config::default());
    // ... one byte more is refused, naming the file and the bound.
    let over = dir.join("over.toml");
    text.push('\n');
    std::fs::write(&over, &text).unwrap();
    let e = Config::load(&over).unwrap_err();
    assert_eq!(e.file, over.display().to_string());
    assert!(e.message.contains(&MAX_CONFIG_BYTES.to_string()), "{e}");
    assert!(e.message.contains("1 MiB"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_huge_string_value_is_not_echoed_in_full() {
    // 5 MB as a wrong-typed value (TOML's message echoes strings) and as an unknown key.
    let big = "A".repeat(5_000_000);
    for text in [
        format!("[loop]\nrate_hz = \"{big}\"\n"),
        format!("[loop]\n{big} = 1\n"),
    ] {
        let e = Config::from_toml_str(&text, "big.toml").unwrap_err();
        let shown = e.to_string();
        assert!(shown.starts_with("big.toml:2:"), "{}", &shown[..200]);
        assert!(shown.len() < 1_000, "{} bytes shown", shown.len());
    }
    assert_eq!(clip("short"), "short");
    let cut = clip(&big);
    assert!(cut.ends_with("… (5000000 bytes in all)"), "{cut}");
}

#[test]
fn defaults_are_valid_and_print_config_round_trips() {
    let mut c = Config::default();
    c.check("<defaults>").unwrap();
    let text = c.to_documented_toml();
    let back = Config::from_toml_str(&text, "<printed>").unwrap();
    assert_eq!(back, c);
    assert_eq!(back.to_documented_toml(), text);
}

#[test]
fn every_serialized_key_is_documented_and_every_documented_key_exists() {
    let table = toml::Table::try_from(Config::default()).unwrap();
    let mut serialized = Vec::new();
    for (section, v) in &table {
        assert!(SECTIONS.contains(&section.as_str()), "{section}");
        for key in v.as_table().unwrap().keys() {
            serialized.push((section.clone(), key.clone()));
        }
    }
    for (s, k) in &serialized {
        assert!(
            KEYS.iter().any(|(ds, dk, _)| ds == s && dk == k),
            "{s}.{k} has no documentation"
        );
    }
    // The keys without a fixed default (unset unless a file sets them).
    let optional = [
        ("truth", "<vehicle key>"),
        ("truth", TRUTH_CAMERA_LATENCY),
        ("link", "thrust_max_n"),
        ("link", "moment_max_nm"),
        ("link", "hover_thrust"),
        ("link", "inner_loop_time_constant_s"),
    ];
    for (s, k, _) in KEYS {
        assert!(
            serialized.iter().any(|(ss, sk)| ss == s && sk == k) || optional.contains(&(*s, *k)),
            "{s}.{k} is documented but no key"
        );
    }
    assert_eq!(serialized.len() + optional.len(), KEYS.len());
}

#[test]
fn unknown_key_names_line_and_key() {
    let text = "[loop]\nrate_hz = 200\nrate_hzz = 100\n";
    let e = Config::from_toml_str(text, "a.toml").unwrap_err();
    assert_eq!(e.line, Some(3), "{e}");
    assert_eq!(e.key, "loop.rate_hzz", "{e}");
    assert!(
        e.to_string().starts_with("a.toml:3:1: `loop.rate_hzz`"),
        "{e}"
    );
}

#[test]
fn wrong_type_names_line_and_key() {
    let text = "# c\n[vehicle]\nm = \"heavy\"\n";
    let e = Config::from_toml_str(text, "b.toml").unwrap_err();
    assert_eq!((e.line, e.key.as_str()), (Some(3), "vehicle.m"), "{e}");
}

#[test]
fn the_sim_camera_key_selects_the_simulated_camera_and_a_bad_name_is_located() {
    let c = Config::from_toml_str("[sim]\ncamera = \"projected\"\n", "p.toml").unwrap();
    assert_eq!(c.sim.camera, quadd_sim::CameraModel::Projected);
    assert_eq!(
        crate::vision::sim_config(&c).camera,
        quadd_sim::CameraModel::Projected
    );
    assert_eq!(
        Config::default().sim.camera,
        quadd_sim::CameraModel::Rendered
    );
    let e = Config::from_toml_str("[sim]\nseed = 2\ncamera = \"pinhole\"\n", "q.toml").unwrap_err();
    assert_eq!((e.line, e.key.as_str()), (Some(3), "sim.camera"), "{e}");
    assert!(e.to_string().contains("projected"), "{e}");
}

#[test]
fn out_of_range_names_line_and_key() {
    let text = "[sim]\nseed = 3\n\n[vehicle]\n  m = -1.0\n";
    let e = Config::from_toml_str(text, "c.toml").unwrap_err();
    assert_eq!((e.line, e.key.as_str()), (Some(5), "vehicle.m"), "{e}");
    let text = "[loop]\nrate_hz = 200\nphysics_step_s = 0.003\n";
    let e = Config::from_toml_str(text, "d.toml").unwrap_err();
    assert_eq!(
        (e.line, e.key.as_str()),
        (Some(3), "loop.physics_step_s"),
        "{e}"
    );
}

#[test]
fn image_logging_keys_are_checked_with_their_line() {
    let c = Config::from_toml_str(
        "[log]\nimage_every_n_frames = 0\nimage_format = \"png\"\n",
        "i.toml",
    )
    .unwrap();
    assert_eq!(c.log.image_every_n_frames, 0);
    assert_eq!(c.log.image_format, ImageFormat::Png);
    let e = Config::from_toml_str("[log]\n\nimage_format = \"gif\"\n", "j.toml").unwrap_err();
    assert_eq!(
        (e.line, e.key.as_str()),
        (Some(3), "log.image_format"),
        "{e}"
    );
    let e = Config::from_toml_str("[log]\nimage_jpeg_quality = 0\n", "k.toml").unwrap_err();
    assert_eq!(
        (e.line, e.key.as_str()),
        (Some(2), "log.image_jpeg_quality"),
        "{e}"
    );
}

#[test]
fn missing_keys_take_defaults() {
    let c = Config::from_toml_str("[sim]\nseed = 7\n", "e.toml").unwrap();
    assert_eq!(c.sim.seed, 7);
    assert_eq!(c.loop_.rate_hz, 200);
    assert_eq!(c.loop_.substeps(), 5);
}

#[test]
fn camera_keys_are_range_checked_with_file_line_and_key() {
    let text = "[camera]\nfx_px = 0.0\n";
    let e = Config::from_toml_str(text, "v.toml").unwrap_err();
    assert_eq!((e.line, e.key.as_str()), (Some(2), "camera.fx_px"), "{e}");
    let e = Config::from_toml_str(
        "[camera]\ncalibration_file = \"/nonexistent/cam.yaml\"\n",
        "c.toml",
    )
    .unwrap_err();
    assert_eq!(
        (e.line, e.key.as_str()),
        (Some(2), "camera.calibration_file"),
        "{e}"
    );
    assert!(e.message.contains("/nonexistent/cam.yaml"), "{e}");
}

#[test]
fn the_vision_section_is_refused_naming_the_new_keys() {
    for (text, key, new) in [
        (
            "[vision]\nmarker_id = 7\n",
            "vision.marker_id",
            "[[pad.markers]]",
        ),
        (
            "[vision]\nmarker_size_m = 0.5\n",
            "vision.marker_size_m",
            "[[pad.markers]]",
        ),
        (
            "# x\n[vision]\ncalibration_file = \"c.yaml\"\n",
            "vision.calibration_file",
            "camera.calibration_file",
        ),
        (
            "[vision]\ncamera_rate_hz = 15.0\n",
            "vision.camera_rate_hz",
            "camera.rate_hz",
        ),
    ] {
        let e = Config::from_toml_str(text, "old.toml").unwrap_err();
        assert_eq!(e.key, key, "{e}");
        assert_eq!(e.line, Some(text.lines().count()), "{e}");
        assert!(e.message.contains(new), "{e}");
    }
}

#[test]
fn the_camera_pad_and_vehicle_reach_the_simulation_and_the_stack() {
    let text = "[truth]\nm = 1.5\ncamera_latency_s = 0.08\n\n\
                [camera]\nfx_px = 600.0\nfy_px = 600.0\ndistortion = [-0.1, 0.0, 0.0, 0.0, 0.0]\n\
                mount_position_m = [0.1, 0.0, 0.05]\nmount_rpy_rad = [0.0, 0.0, 1.5707963267948966]\n\
                rate_hz = 20.0\n\n[pad]\ndictionary = \"DICT_5X5_100\"\n\
                [[pad.markers]]\nid = 3\nsize_m = 0.3\nnorth_m = 0.2\neast_m = -0.1\n";
    let c = Config::from_toml_str(&format!("{X_VEHICLE}\n{text}"), "v.toml").unwrap();
    let sim = crate::vision::sim_config(&c);
    assert_eq!(sim.stack.vehicle.m, 1.4);
    assert_eq!(sim.stack.vehicle.frame, quadd_dynamics::params::Frame::X);
    assert_eq!(sim.params.m, 1.5, "[truth] is the simulated vehicle");
    assert_eq!(
        sim.params.frame,
        quadd_dynamics::params::Frame::X,
        "the rest is [vehicle]'s"
    );
    assert_eq!(sim.true_camera_latency_s(), 0.08);
    assert_eq!(sim.stack.camera.latency_s, 0.05);
    assert_eq!(sim.stack.camera.intrinsics.fx, 600.0);
    assert_eq!(sim.stack.camera.intrinsics.distortion[0], -0.1);
    assert_eq!(sim.stack.camera.frame_rate_hz, 20.0);
    assert_eq!(sim.stack.camera.extrinsics.offset_body_m, [0.1, 0.0, 0.05]);
    assert_eq!(sim.stack.pad.dictionary, "DICT_5X5_100");
    assert_eq!(
        sim.stack.pad.markers,
        vec![quadd_vision::pad::PadMarker {
            id: 3,
            size_m: 0.3,
            center_north_m: 0.2,
            center_east_m: -0.1
        }]
    );
    // The paper profile flies the rigid body with ideal actuators.
    let paper = c.paper_vehicle();
    assert_eq!(
        (paper.m, paper.motor_time_constant_s, paper.ground_effect),
        (1.4, 0.0, false)
    );
    // And it round-trips through --print-config.
    let back = Config::from_toml_str(&c.to_documented_toml(), "printed").unwrap();
    assert_eq!(back, c);
    // A calibration file's intrinsics are what a log records, so a replay needs no file.
    let dir = scratch("resolved");
    let yaml = dir.join("cam.yaml");
    let cal = Intrinsics {
        fx: 611.0,
        cx: 330.25,
        distortion: [-0.05, 0.01, 0.0, 0.0, 0.0],
        ..Intrinsics::default()
    };
    cal.save_yaml(&yaml, None).unwrap();
    let text = format!("[camera]\ncalibration_file = \"{}\"\n", yaml.display());
    let c = Config::from_toml_str(&text, "cal.toml").unwrap();
    assert_eq!(c.camera.camera_config().intrinsics, cal);
    let logged = Config::from_toml_str(&c.resolved().to_documented_toml(), "log").unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    assert_eq!(logged.camera.calibration_file, "");
    assert_eq!(logged.camera.camera_config().intrinsics, cal);
}

#[test]
fn a_vehicle_section_leaves_the_keys_it_omits_at_the_default_vehicles() {
    // GIVEN a [vehicle] that sets only the mass
    let c = Config::from_toml_str("[vehicle]\nm = 0.9\n", "v.toml").unwrap();
    // THEN the rest is the default vehicle's (motor lag, drag, ground effect), not Table 1's
    // ideal actuators, and the truth is the same vehicle.
    let expected = Params {
        m: 0.9,
        ..quadd_flight::config::flight_vehicle()
    };
    assert_eq!(c.vehicle, expected);
    assert_eq!(c.truth_vehicle(), expected);
    assert_eq!(crate::vision::sim_config(&c).params, expected);
}

#[test]
fn a_truth_key_that_is_no_vehicle_key_is_located() {
    let e = Config::from_toml_str("[truth]\nmass = 1.0\n", "t.toml").unwrap_err();
    assert_eq!((e.line, e.key.as_str()), (Some(2), "truth.mass"), "{e}");
    let e = Config::from_toml_str("[truth]\nb = -1.0\n", "t.toml").unwrap_err();
    assert_eq!((e.line, e.key.as_str()), (Some(2), "truth.b"), "{e}");
}

#[test]
fn a_vehicle_the_design_cannot_fly_is_refused_naming_the_keys() {
    // GIVEN thrust-to-weight 4 b Omega_max^2 / (m g) = 1.05
    let m = 4.0 * 2.88e-7 * 3690.0_f64.powi(2) / (1.05 * 9.81);
    let e = Config::from_toml_str(&format!("[vehicle]\nm = {m}\n"), "w.toml").unwrap_err();
    assert_eq!(e.key, "vehicle.b", "{e}");
    assert!(
        e.message.contains("1.050") && e.message.contains("vehicle.rotor_speed_max_rad_s"),
        "{e}"
    );
    // GIVEN a yaw drag factor too small to turn the vehicle
    let e = Config::from_toml_str("[vehicle]\nd = 1e-10\n", "d.toml").unwrap_err();
    assert_eq!((e.line, e.key.as_str()), (Some(2), "vehicle.d"), "{e}");
    assert!(e.message.contains("yaw authority"), "{e}");
    // The heavier X-frame vehicle flies.
    Config::from_toml_str(X_VEHICLE, "x.toml").unwrap();
}

/// The heavier X-frame vehicle of docs/vehicle.md.
const X_VEHICLE: &str = "[vehicle]\nm = 1.4\nl = 0.22\njx = 0.015\njy = 0.016\njz = 0.028\n\
                         b = 5.5e-7\nd = 1.1e-8\nrotor_speed_min_rad_s = 900.0\n\
                         rotor_speed_max_rad_s = 3300.0\nmotor_time_constant_s = 0.03\nframe = \"x\"\n";

#[test]
fn the_torque_normalization_defaults_from_the_vehicle_and_the_link_keys_override_it() {
    let c = Config::from_toml_str(X_VEHICLE, "x.toml").unwrap();
    let n = c.torque_normalization();
    let s = 3300.0_f64.powi(2) - 900.0_f64.powi(2);
    assert!((n.thrust_max_n - 4.0 * 5.5e-7 * 3300.0_f64.powi(2)).abs() < 1e-12);
    assert!((n.moment_max_nm[0] - 2.0_f64.sqrt() * 0.22 * 5.5e-7 * s).abs() < 1e-12);
    assert!((n.moment_max_nm[2] - 2.0 * 1.1e-8 * s).abs() < 1e-12);
    let c = Config::from_toml_str(
        "[link]\nthrust_max_n = 20.0\nmoment_max_nm = [1.0, 1.0, 0.2]\n",
        "l.toml",
    )
    .unwrap();
    let n = c.torque_normalization();
    assert_eq!((n.thrust_max_n, n.moment_max_nm), (20.0, [1.0, 1.0, 0.2]));
}

#[test]
fn the_landing_missions_keys_default_to_the_mission_and_reach_it() {
    // GIVEN no [mission] keys THEN the landing mission is the mission crate's default
    let c = Config::default();
    let base = quadd_flight::FlightConfig::default().mission;
    assert_eq!(c.landing_mission(base), base);
    // GIVEN some keys THEN they are the mission's, and the rest stays default
    let c = Config::from_toml_str(
        "[mission]\nsearch_height_m = 4.0\ndescent_rate_m_s = 0.25\n",
        "m.toml",
    )
    .unwrap();
    let m = c.landing_mission(quadd_flight::FlightConfig::default().mission);
    assert_eq!((m.search_height_m, m.descent_rate_m_s), (4.0, 0.25));
    assert_eq!(
        m.climb_rate_m_s, 1.5,
        "the flight stack's climb, not the mission's 0.5"
    );
    // GIVEN a bad value THEN the error names the file, line and key
    let e = Config::from_toml_str("[mission]\n\nhover_hold_s = -1.0\n", "m.toml").unwrap_err();
    assert_eq!(
        (e.line, e.key.as_str()),
        (Some(3), "mission.hover_hold_s"),
        "{e}"
    );
}

#[test]
fn lqr_weights_that_break_the_riccati_solver_name_the_key_and_line() {
    // Positive and finite, so they pass the sign checks, but the mode-2 design fails on
    // each (measured on main: `controller configuration: CARE: relative residual inf …`,
    // `Hamiltonian sign iteration did not converge …` at start, no key).
    for (text, key) in [
        (
            "[controller]\nlqr_r_diag = [1e-300, 1, 1, 1]\n",
            "controller.lqr_r_diag",
        ),
        (
            "[controller]\nlqr_r_diag = [1e300, 1, 1, 1]\n",
            "controller.lqr_r_diag",
        ),
        (
            "[controller]\nlqr_r_diag = [1e30, 1e30, 1e30, 1e30]\n",
            "controller.lqr_r_diag",
        ),
        (
            "[controller]\nlqr_q_diag = [1e300, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1]\n",
            "controller.lqr_q_diag",
        ),
        (
            "[controller]\nlqr_q_diag = [1e-300, 1e-300, 1e-300, 1, 1, 1, 1, 1, 1, 1, 1, 1]\n",
            "controller.lqr_q_diag",
        ),
    ] {
        let e = Config::from_toml_str(text, "w.toml").unwrap_err();
        assert_eq!(e.key, key, "{text}: {e}");
        assert_eq!(e.line, Some(2), "{text}: {e}");
        assert!(e.to_string().starts_with("w.toml:2:"), "{e}");
        assert!(e.message.contains("cannot be designed"), "{e}");
    }
    // Weights far from 1 that the solver handles are accepted, and the gain they give is
    // the one the scenario flies.
    let ok = Config::from_toml_str(
        "[controller]\nlqr_q_diag = [1e6, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1]\nlqr_r_diag = [1e-3, 10, 10, 10]\n",
        "ok.toml",
    )
    .unwrap();
    assert!(
        crate::scenario::paper_controller(&ok, quadd_controller::supervisor::SwitchPolicy::Never)
            .is_ok()
    );
}

#[test]
fn a_landing_as_long_as_the_cli_allows_is_not_refused_by_the_scenario() {
    // `--duration` and `sim.duration_s` take up to MAX_DURATION_S; the vision run the daemon
    // flies (no trace) must take the same, not a lower cap of its own.
    let mut c = Config::default();
    c.sim.duration_s = MAX_DURATION_S;
    c.check("<test>").unwrap();
    let o = crate::vision::vision_options(quadd_sim::VisionScenario::Landing, &c, 0.0);
    assert!(!o.record_trace);
    assert!(
        o.duration()
            .is_ok_and(|d| d.to_bits() == MAX_DURATION_S.to_bits())
    );
    c.sim.duration_s = MAX_DURATION_S * 1.01;
    assert!(c.check("<test>").is_err());
}
