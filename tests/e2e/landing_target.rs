//! The landing-target profile in HIL: `quadd --hardware` as the vision companion of an emulated
//! PX4 and ArduPilot, whose own precision landing flies the vehicle onto the pad. The
//! LANDING_TARGET messages are read back from the run's `.tlog` with pymavlink (a MAVLink
//! implementation we did not write) and checked against the emulator's true geometry.

use std::time::Duration;

use quadd_sim::scenario::start_offset;

use crate::emulate::{emulator_with_camera, sigterm};
use crate::hardware::wait_with_limit;
use crate::support::{TempDir, assert_summary_declared, instance, quadd};

/// Reads every LANDING_TARGET quadd (1/191) sent from a `.tlog` with pymavlink; prints them as
/// one JSON list of {frame, position_valid, type, x, y, z, target_num}.
const LANDING_TARGETS: &str = r#"
import json, os, sys
os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil
c = mavutil.mavlink_connection(sys.argv[1], dialect="ardupilotmega")
out = []
while True:
    m = c.recv_match(type="LANDING_TARGET")
    if m is None:
        break
    if m.get_srcSystem() == 1 and m.get_srcComponent() == 191:
        out.append({"frame": m.frame, "position_valid": m.position_valid, "type": m.type,
                    "x": m.x, "y": m.y, "z": m.z, "target_num": m.target_num,
                    "distance": m.distance})
print(json.dumps(out))
"#;

/// Flies the landing-target profile on `autopilot` from seed `seed`; returns the hardware
/// summary, the emulator's summary and the LANDING_TARGETs pymavlink read from the `.tlog`.
fn fly(
    autopilot: &str,
    seed: u64,
) -> (
    serde_json::Value,
    serde_json::Value,
    Vec<serde_json::Value>,
    TempDir,
) {
    let dir = TempDir::new(&format!("lt-{autopilot}"));
    std::fs::write(
        dir.path("lt.toml"),
        format!("[link]\nprofile = \"landing-target\"\nautopilot = \"{autopilot}\"\n"),
    )
    .unwrap();
    let cfg = dir.path("lt.toml");
    let emu_summary = dir.path("emu.json");
    let (emu, device, url) = emulator_with_camera(&[
        "--seed",
        &seed.to_string(),
        "--config",
        cfg.to_str().unwrap(),
        "--summary",
        emu_summary.to_str().unwrap(),
    ]);
    let hw = quadd()
        .current_dir(&dir.0)
        .args([
            "--hardware",
            &device,
            "--camera",
            &url,
            "--config",
            cfg.to_str().unwrap(),
            "--log",
            "hw.mcap",
            "--summary",
            "hw.json",
            "--instance",
            &instance(&format!("lt{autopilot}")),
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let (out, _) = wait_with_limit(hw, Duration::from_secs(150));
    sigterm(&emu);
    let _ = emu.wait_with_output();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let read = |p: &std::path::Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
    };
    let (h, e) = (read(&dir.path("hw.json")), read(&emu_summary));
    let py = std::process::Command::new(crate::support::python())
        .args(["-c", LANDING_TARGETS])
        .arg(dir.path("hw.tlog"))
        .output()
        .unwrap();
    crate::support::expect_code(&py, 0);
    let targets: Vec<serde_json::Value> = serde_json::from_slice(&py.stdout).unwrap();
    (h, e, targets, dir)
}

/// What both autopilots' runs must show.
fn expect_precision_landing(
    h: &serde_json::Value,
    e: &serde_json::Value,
    targets: &[serde_json::Value],
    precland_mode: &str,
    frame: u64,
) {
    // quadd: landed by the autopilot's precision landing, with the keys declared ...
    assert_summary_declared(h, quadd_daemon::summary::Runs::HARDWARE);
    assert_eq!(h["landed"], true, "{h}");
    assert_eq!(h["autopilot"]["companion"], "precision_landing", "{h}");
    assert_eq!(h["autopilot"]["landed_by_autopilot"], true, "{h}");
    let modes: Vec<&str> = h["autopilot"]["modes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["mode"].as_str().unwrap())
        .collect();
    assert!(modes.contains(&precland_mode), "{modes:?}");
    // ... the emulator's truth: down on the pad within the issue's 15 cm, gently, having used
    // the targets ...
    assert_summary_declared(e, quadd_daemon::summary::Runs::EMULATE);
    assert_eq!(e["landed"], true, "{e}");
    let err = e["touchdown"]["error_m"].as_f64().unwrap();
    assert!(err <= 0.15, "touchdown {err} m from the pad: {e}");
    assert!(
        e["autopilot"]["landing_targets_used"].as_u64().unwrap() > 10,
        "{e}"
    );
    assert_eq!(e["autopilot"]["unsupported_setpoints"], 0, "{e}");
    // ... and every LANDING_TARGET, as pymavlink decodes it, is a valid vision-fiducial
    // position in the autopilot's frame (MAV_FRAME_LOCAL_NED 1, MAV_FRAME_BODY_FRD 12), as
    // many as the summary says were sent.
    assert_eq!(
        targets.len() as u64,
        h["autopilot"]["landing_targets_sent"].as_u64().unwrap(),
        "{h}"
    );
    assert!(targets.len() > 30, "{} targets", targets.len());
    for t in targets {
        assert_eq!(t["frame"], frame, "{t}");
        assert_eq!(t["position_valid"], 1, "{t}");
        assert_eq!(t["type"], 2, "LANDING_TARGET_TYPE_VISION_FIDUCIAL: {t}");
        let d = t["distance"].as_f64().unwrap();
        let n = (0..3)
            .map(|i| t[["x", "y", "z"][i]].as_f64().unwrap().powi(2))
            .sum::<f64>()
            .sqrt();
        if frame == 12 {
            // Relative to the vehicle: `distance` is the vector's length.
            assert!((d - n).abs() < 1e-3, "{t}");
        }
    }
}

#[test]
fn landing_target_px4_precision_lands_on_the_pad_from_quadds_fixes() {
    // GIVEN an emulated PX4 resting 0.9 m or so from the pad (seed 43), and quadd in the
    // landing-target profile
    let seed = 43;
    // WHEN quadd arms it, has it take off, and sends the pad on every marker fix
    let (h, e, targets, _dir) = fly("px4", seed);
    // THEN PX4's AUTO.PRECLAND lands it on the pad ...
    expect_precision_landing(&h, &e, &targets, "AUTO.PRECLAND", 1);
    // ... and the targets are the pad in PX4's local frame (origin where the vehicle stood,
    // its centre of mass 0.15 m above the ground): at minus the start offset, 0.15 m down —
    // the truth the emulator started from, within the estimator's error.
    let start = start_offset(seed, 1.0);
    let last = targets.last().unwrap();
    let (x, y, z) = (
        last["x"].as_f64().unwrap(),
        last["y"].as_f64().unwrap(),
        last["z"].as_f64().unwrap(),
    );
    assert!(
        (x + start[0]).abs() < 0.1 && (y + start[1]).abs() < 0.1 && (z - 0.15).abs() < 0.15,
        "last target ({x:.3}, {y:.3}, {z:.3}) vs pad at ({:.3}, {:.3}, 0.15) in the local frame",
        -start[0],
        -start[1]
    );
}

#[test]
fn landing_target_ardupilot_precision_lands_on_the_pad_from_quadds_fixes() {
    // GIVEN an emulated ArduCopter (PLND_ENABLED, a companion source), seed 44
    let (h, e, targets, _dir) = fly("ardupilot", 44);
    // THEN its LAND with precision landing puts it on the pad, the targets in body FRD ...
    expect_precision_landing(&h, &e, &targets, "LAND", 12);
    // ... below the vehicle (z > 0) and, where the autopilot held (the search height above the
    // pad: the profile climbs there so a pad off to the side is in view), that far below.
    let zs: Vec<f64> = targets.iter().map(|t| t["z"].as_f64().unwrap()).collect();
    assert!(zs.iter().all(|z| *z > 0.0), "{zs:?}");
    let top = zs.iter().copied().fold(f64::MIN, f64::max);
    let hold = quadd_config::Config::default().mission.search_height_m;
    assert!(
        (top - hold).abs() < 0.3,
        "highest target {top} m below the vehicle, held at {hold} m"
    );
}
