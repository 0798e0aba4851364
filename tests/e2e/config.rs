//! Configuration errors exit 2 naming file, line and key; `--print-config` round-trips.

use crate::support::{TempDir, expect_code, instance, run_in};

fn error_of(dir: &TempDir, file: &str, text: &str) -> String {
    std::fs::write(dir.path(file), text).unwrap();
    let out = run_in(
        &dir.0,
        &[
            "--sim",
            "--duration",
            "0.1",
            "--config",
            file,
            "--instance",
            &instance("cfg"),
        ],
    );
    expect_code(&out, 2);
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn bad_configurations_exit_2_with_file_line_and_key() {
    let dir = TempDir::new("cfg");
    let e = error_of(
        &dir,
        "unknown.toml",
        "[loop]\nrate_hz = 200\nrate_hzz = 1\n",
    );
    assert!(e.contains("unknown.toml:3:1: `loop.rate_hzz`"), "{e}");
    assert!(e.contains("unknown field"), "{e}");
    let e = error_of(&dir, "type.toml", "[sim]\nseed = \"seven\"\n");
    assert!(
        e.contains("type.toml:2:") && e.contains("`sim.seed`"),
        "{e}"
    );
    let e = error_of(
        &dir,
        "range.toml",
        "# vehicle\n[vehicle]\nm = 0.8\njx = -0.01\n",
    );
    assert!(
        e.contains("range.toml:4:1: `vehicle.jx`") && e.contains("> 0"),
        "{e}"
    );
    let e = error_of(&dir, "section.toml", "[vehicel]\nm = 1\n");
    assert!(
        e.contains("section.toml:1:") && e.contains("vehicel"),
        "{e}"
    );
}

#[test]
fn print_config_round_trips_and_flags_override_the_file() {
    let dir = TempDir::new("print");
    let out = run_in(&dir.0, &["--print-config"]);
    expect_code(&out, 0);
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains("rate_hz = 200") && text.contains("# tick rate [Hz]"),
        "{text}"
    );
    let parsed = quadd_config::Config::from_toml_str(&text, "printed").unwrap();
    assert_eq!(parsed, quadd_config::Config::default());
    // The printed file runs, and --duration / --seed override it.
    std::fs::write(dir.path("c.toml"), &text).unwrap();
    let out = run_in(
        &dir.0,
        &[
            "--sim",
            "--config",
            "c.toml",
            "--scenario",
            "example2",
            "--duration",
            "0.5",
            "--seed",
            "9",
            "--summary",
            "s.json",
            "--instance",
            &instance("print"),
        ],
    );
    expect_code(&out, 0);
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path("s.json")).unwrap()).unwrap();
    assert_eq!(s["duration_s"].as_f64(), Some(0.5));
    assert_eq!(s["seed"].as_u64(), Some(9));
    assert_eq!(s["scenario"], "example2");
}

#[test]
fn options_of_the_wrong_mode_are_usage_errors() {
    let dir = TempDir::new("usage");
    for args in [
        &["--hardware", "/dev/null", "--realtime"][..],
        &["--sim", "--baud", "9600"],
        &["--sim", "--hardware", "/dev/null"],
        &[],
    ] {
        expect_code(&run_in(&dir.0, args), 2);
    }
}

#[test]
fn a_vehicle_the_design_cannot_fly_and_a_moved_key_exit_2_naming_the_keys() {
    let dir = TempDir::new("vehicle");
    // Thrust-to-weight 4 b Omega_max^2 / (m g) = 1.05 with the default rotors.
    let m = 4.0 * 2.88e-7 * 3690.0_f64.powi(2) / (1.05 * 9.81);
    let e = error_of(&dir, "weak.toml", &format!("# heavy\n[vehicle]\nm = {m}\n"));
    assert!(e.contains("weak.toml") && e.contains("`vehicle.b`"), "{e}");
    assert!(
        e.contains("1.050") && e.contains("vehicle.rotor_speed_max_rad_s"),
        "{e}"
    );
    let e = error_of(&dir, "old.toml", "[vision]\nmarker_id = 7\n");
    assert!(e.contains("old.toml:2:1: `vision.marker_id`"), "{e}");
    assert!(e.contains("[[pad.markers]]"), "{e}");
    let e = error_of(&dir, "rate.toml", "[vision]\ncamera_rate_hz = 15\n");
    assert!(e.contains("`camera.rate_hz`"), "{e}");
}

#[test]
fn the_configured_vehicle_reaches_the_landing() {
    // GIVEN the default landing and the same landing of a heavier X-frame vehicle
    let dir = TempDir::new("xveh");
    std::fs::write(
        dir.path("x.toml"),
        "[vehicle]\nm = 1.4\nl = 0.22\njx = 0.015\njy = 0.016\njz = 0.028\nb = 5.5e-7\n\
         d = 1.1e-8\nrotor_speed_min_rad_s = 900.0\nrotor_speed_max_rad_s = 3300.0\n\
         motor_time_constant_s = 0.03\nframe = \"x\"\n",
    )
    .unwrap();
    let fly = |extra: &[&str], tag: &str| {
        let summary = format!("{tag}.json");
        let log = format!("{tag}.mcap");
        let inst = instance(tag);
        let mut args = vec![
            "--sim",
            "--seed",
            "3",
            "--summary",
            &summary,
            "--log",
            &log,
            "--instance",
            &inst,
        ];
        args.extend_from_slice(extra);
        let out = run_in(&dir.0, &args);
        expect_code(&out, 0);
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.path(&summary)).unwrap()).unwrap();
        s
    };
    let default = fly(&[], "def");
    let heavy = fly(&["--config", "x.toml"], "heavy");
    // THEN both land on the pad, and the touchdowns differ: the vehicle is not ignored.
    for s in [&default, &heavy] {
        assert_eq!(s["landed"], true, "{s}");
        assert!(s["touchdown"]["error_m"].as_f64().unwrap() < 0.05, "{s}");
    }
    assert_ne!(default["touchdown"], heavy["touchdown"]);
    assert_ne!(default["final_state"], heavy["final_state"]);
}

#[test]
fn values_the_stack_cannot_use_exit_2_naming_their_own_key_and_line() {
    let dir = TempDir::new("badvals");
    // A pad velocity has two components (north, east): a third one used to be dropped.
    let e = error_of(
        &dir,
        "v3.toml",
        "[sim]\npad_velocity_m_s = [0.0, 0.0, 5.0]\n",
    );
    assert!(
        e.contains("v3.toml:2:") && e.contains("`sim.pad_velocity_m_s`"),
        "{e}"
    );
    assert!(e.contains("2 values") && e.contains("got 3"), "{e}");
    // NaN in one key of the pad's motion is reported at that key and its line, not at
    // `sim.pad_yaw_rad`.
    for key in ["pad_pass_time_s", "pad_yaw_rate_rad_s", "pad_yaw_rad"] {
        let e = error_of(&dir, "nan.toml", &format!("[sim]\nseed = 4\n{key} = nan\n"));
        assert!(
            e.contains("nan.toml:3:") && e.contains(&format!("`sim.{key}`")),
            "{key}: {e}"
        );
    }
    // A 10 Hz loop the flight design cannot stabilise is a configuration error that names
    // the loop rate, not the vehicle.
    let e = error_of(
        &dir,
        "slow.toml",
        "[loop]\nrate_hz = 10\n\n[camera]\nrate_hz = 10\n",
    );
    assert!(
        e.contains("slow.toml:2:") && e.contains("`loop.rate_hz`"),
        "{e}"
    );
    // A camera latency beyond what the estimator's histories compensate is refused.
    let e = error_of(&dir, "late.toml", "[camera]\nlatency_s = 0.35\n");
    assert!(
        e.contains("late.toml:2:") && e.contains("`camera.latency_s`"),
        "{e}"
    );
    assert!(e.contains("at most 0.3 s"), "{e}");
}
