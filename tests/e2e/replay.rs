//! `quadd replay`: a recorded run replays with zero mismatches; an altered input is caught.

use std::borrow::Cow;
use std::path::Path;

use crate::support::{TempDir, expect_code, instance, run_in};

/// Copies an MCAP file, applying `alter` to the JSON of every message of `topic`.
fn rewrite(
    src: &Path,
    dst: &Path,
    topic: &str,
    mut alter: impl FnMut(usize, &mut serde_json::Value),
) {
    let bytes = std::fs::read(src).unwrap();
    let mut w =
        mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(dst).unwrap())).unwrap();
    for r in mcap::read::LinearReader::new(&bytes).unwrap() {
        if let mcap::records::Record::Metadata(m) = r.unwrap() {
            w.write_metadata(&m).unwrap();
        }
    }
    let mut i = 0;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let mut m = m.unwrap();
        if m.channel.topic == topic {
            let mut v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            alter(i, &mut v);
            m.data = Cow::Owned(serde_json::to_vec(&v).unwrap());
            i += 1;
        }
        w.write(&m).unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn replay_of_a_recorded_run_is_identical_and_an_altered_input_is_reported() {
    // GIVEN a recorded Example 3 run through its mode switch at 8 s.
    let dir = TempDir::new("replay");
    let out = run_in(
        &dir.0,
        &[
            "--sim",
            "--scenario",
            "example3",
            "--duration",
            "10",
            "--log",
            "run.mcap",
            "--instance",
            &instance("replay"),
        ],
    );
    expect_code(&out, 0);

    // WHEN it is replayed THEN every command is reproduced.
    let out = run_in(&dir.0, &["replay", "run.mcap", "--summary", "r.json"]);
    expect_code(&out, 0);
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path("r.json")).unwrap()).unwrap();
    assert_eq!(r["compared"].as_u64(), Some(2000));
    assert_eq!(r["mismatches"].as_u64(), Some(0));

    // A faithful copy (re-encoded JSON) still replays identically: the check is on values.
    rewrite(
        &dir.path("run.mcap"),
        &dir.path("copy.mcap"),
        "/estimate/state",
        |_, _| {},
    );
    expect_code(&run_in(&dir.0, &["replay", "copy.mcap"]), 0);

    // WHEN one recorded estimate (tick 300, t = 1.5 s) is altered by 1 mrad of roll
    rewrite(
        &dir.path("run.mcap"),
        &dir.path("bad.mcap"),
        "/estimate/state",
        |i, v| {
            if i == 300 {
                v["phi"] = serde_json::json!(v["phi"].as_f64().unwrap() + 1e-3);
            }
        },
    );
    // THEN replay exits 1 and names that tick as the first mismatch.
    let out = run_in(&dir.0, &["replay", "bad.mcap", "--summary", "b.json"]);
    expect_code(&out, 1);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("first mismatch  tick 300 (t = 1.500 s)"),
        "{stdout}"
    );
    let b: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path("b.json")).unwrap()).unwrap();
    assert_eq!(b["first_mismatch"]["tick"].as_u64(), Some(300));
    // Roll enters the thrust law through cos(phi) cos(theta) (eq. 19) before the moments.
    assert_eq!(b["first_mismatch"]["field"], "u");
}

/// Runs `quadd replay` on `log` in `dir`; returns (exit code, JSON summary, stdout).
fn replay_in(dir: &TempDir, log: &str) -> (Option<i32>, serde_json::Value, String) {
    let out = run_in(&dir.0, &["replay", log, "--summary", "r.json"]);
    let r = serde_json::from_str(&std::fs::read_to_string(dir.path("r.json")).unwrap()).unwrap();
    (
        out.status.code(),
        r,
        String::from_utf8_lossy(&out.stdout).into_owned(),
    )
}

#[test]
fn replay_of_a_landing_run_is_identical_and_altered_sensor_data_is_reported() {
    // GIVEN a recorded 8 s landing: take-off, climb, acquisition of the marker, mode 2 over it
    let dir = TempDir::new("replayland");
    let out = run_in(
        &dir.0,
        &[
            "--sim",
            "--scenario",
            "landing",
            "--duration",
            "8",
            "--log",
            "run.mcap",
            "--instance",
            &instance("replayland"),
        ],
    );
    // (8 s is too short to land: exit 1 for the mission; the log is complete.)
    expect_code(&out, 1);
    let log = crate::support::read_mcap(&dir.path("run.mcap"));
    let detections = crate::support::json_of(&log, "/vision/detection");
    let commands = crate::support::json_of(&log, "/control/command");
    assert!(
        commands.iter().any(|c| c["mode"] == 2),
        "never reached mode 2"
    );
    // The stack's inputs are all there: a barometer sample every 20 ms (50 Hz), one raw
    // detection per processed frame.
    let baro = crate::support::json_of(&log, "/baro");
    assert_eq!(baro.len(), 400);
    assert!(baro.iter().all(|b| b["altitude_m"].is_number()));
    assert_eq!(
        detections.len(),
        crate::support::json_of(&log, "/vision/marker").len()
    );

    // WHEN it is replayed THEN every estimate and command is reproduced bit for bit.
    let (code, r, stdout) = replay_in(&dir, "run.mcap");
    assert_eq!(code, Some(0), "{stdout}");
    assert_eq!(r["compared"].as_u64(), Some(1600));
    assert_eq!(r["mismatches"].as_u64(), Some(0));
    assert_eq!(r["unpaired"].as_u64(), Some(0));

    // WHEN one gyro reading (tick 700, t = 3.5 s) is altered by 1e-9 rad/s
    rewrite(
        &dir.path("run.mcap"),
        &dir.path("imu.mcap"),
        "/imu",
        |i, v| {
            if i == 700 {
                v["gyro"][0] = serde_json::json!(v["gyro"][0].as_f64().unwrap() + 1e-9);
            }
        },
    );
    // THEN replay exits 1 and names that tick: the attitude estimate moves first.
    let (code, r, stdout) = replay_in(&dir, "imu.mcap");
    assert_eq!(code, Some(1), "{stdout}");
    assert_eq!(r["first_mismatch"]["tick"].as_u64(), Some(700), "{stdout}");
    assert!(
        stdout.contains("first mismatch  tick 700 (t = 3.500 s)"),
        "{stdout}"
    );

    // WHEN one corner of a frame whose marker fix reached the estimator is moved by 0.01 px
    let markers = crate::support::json_of(&log, "/vision/marker");
    let k = markers
        .iter()
        .enumerate()
        .filter(|(_, m)| m["visible"] == true)
        .nth(20)
        .map(|(k, _)| k)
        .expect("at least 21 frames with the marker");
    assert!(detections[k]["ok"] == true && !detections[k]["markers"][0].is_null());
    let t_frame = detections[k]["t"].as_f64().unwrap();
    rewrite(
        &dir.path("run.mcap"),
        &dir.path("corner.mcap"),
        "/vision/detection",
        |i, v| {
            if i == k {
                let u = &mut v["markers"][0]["corners"][2][0];
                *u = serde_json::json!(u.as_f64().unwrap() + 0.01);
            }
        },
    );
    // THEN the first mismatch is that frame's tick, in the marker-relative position estimate.
    let (code, r, stdout) = replay_in(&dir, "corner.mcap");
    assert_eq!(code, Some(1), "{stdout}");
    let tick = (t_frame * 200.0).round() as u64;
    assert_eq!(r["first_mismatch"]["tick"].as_u64(), Some(tick), "{stdout}");
    assert!(
        r["first_mismatch"]["field"]
            .as_str()
            .unwrap()
            .starts_with("estimate."),
        "{stdout}"
    );
}

#[test]
fn replay_refuses_what_is_not_a_log_file_at_once() {
    let dir = TempDir::new("replaybad");
    std::fs::write(dir.path("notes.txt"), "not an mcap file\n").unwrap();
    // A device that never ends (it used to be read until memory ran out), a directory and a
    // text file are bad arguments: exit 2, naming what is wrong.
    for (arg, needle) in [
        ("/dev/zero", "not a regular file"),
        (".", "not a regular file"),
        ("notes.txt", "not a quadd log"),
    ] {
        let out = run_in(&dir.0, &["replay", arg]);
        expect_code(&out, 2);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{arg}: {err}");
    }
}

#[test]
fn replay_names_a_damaged_index_and_summary_that_it_did_not_use() {
    // GIVEN a recorded run, and a copy with one bit flipped in a message index entry and one
    // in the summary's first schema (the messages themselves intact)
    let dir = TempDir::new("replayidx");
    let out = run_in(
        &dir.0,
        &[
            "--sim",
            "--scenario",
            "example1",
            "--duration",
            "2",
            "--log",
            "run.mcap",
            "--instance",
            &instance("replayidx"),
        ],
    );
    expect_code(&out, 0);
    let (found, at) =
        crate::report::damage_index_and_summary(&dir.path("run.mcap"), &dir.path("bad.mcap"));
    assert!(found);
    // WHEN it is replayed
    let (code, r, stdout) = replay_in(&dir, "bad.mcap");
    // THEN every tick still replays identically, and the damage is named as not used
    assert_eq!(code, Some(0), "{stdout}");
    assert_eq!(r["compared"].as_u64(), Some(400));
    assert_eq!(r["mismatches"].as_u64(), Some(0));
    let d = r["log_damage"].as_str().unwrap_or_default();
    assert!(
        d.contains("message index is damaged") && d.contains(&format!("byte {}", at - 15)),
        "{r}"
    );
    assert!(
        d.contains("summary section is damaged") && d.contains("not used"),
        "{r}"
    );
    assert!(stdout.contains("log damage"), "{stdout}");
    // and the intact log has none.
    let (_, r, _) = replay_in(&dir, "run.mcap");
    assert!(r["log_damage"].is_null(), "{r}");
}
