//! `quadd --sim --scenario example3`: exit code, summary, every pinned topic at its rate.

use crate::support::{TempDir, expect_code, instance, json_of, read_mcap, run_in};

#[test]
fn example3_run_logs_every_pinned_topic_at_its_rate_and_returns_to_the_origin() {
    // GIVEN the paper's Example 3 (torque pulse 5-7 s, mode 2 from 8 s), 20 s.
    let dir = TempDir::new("ex3");
    let inst = instance("ex3");
    // WHEN quadd runs it with a log and a summary.
    let out = run_in(
        &dir.0,
        &[
            "--sim",
            "--scenario",
            "example3",
            "--log",
            "x.mcap",
            "--summary",
            "s.json",
            "--instance",
            &inst,
        ],
    );
    // THEN it succeeds, says so, and ...
    expect_code(&out, 0);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("scenario example3"), "{stdout}");
    assert!(stdout.contains("mode 2"), "{stdout}");

    // ... the summary has the pinned keys and the vehicle is back at the origin (as the
    // controller's example3 test: |x|, |y| < 1 cm at 20 s).
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path("s.json")).unwrap()).unwrap();
    assert_eq!(s["scenario"], "example3");
    crate::support::assert_summary_declared(&s, quadd_daemon::summary::Runs::PAPER);
    assert_eq!(s["duration_s"].as_f64(), Some(20.0));
    // Ticks 0 … 3999 (the last at 19.995 s); the truth after it is at 20 s.
    assert_eq!(s["ticks"].as_u64(), Some(4000));
    assert!(s["deadline_misses"].as_u64().is_some());
    for k in ["p50", "p99", "max"] {
        assert_eq!(s["loop_period_us"][k].as_f64(), Some(5000.0), "{k}");
    }
    let fs: Vec<f64> = s["final_state"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(fs.len(), 12);
    assert!(fs[0].abs() < 0.01 && fs[1].abs() < 0.01, "{fs:?}");
    assert!(fs.iter().all(|v| v.abs() < 0.01), "{fs:?}");
    assert_eq!(s["mode_switches"][0]["t"].as_f64(), Some(8.0));

    // ... and the MCAP (read strictly by the `mcap` crate) has every pinned topic.
    let path = dir.path("x.mcap");
    let log = read_mcap(&path);
    for topic in [
        "/truth/state",
        "/estimate/state",
        "/control/command",
        "/imu",
        "/loop/timing",
        "/pose",
    ] {
        let msgs = &log[topic];
        assert_eq!(msgs.len(), 4000, "{topic}");
        // 200 Hz exactly: log times 5 ms apart.
        for w in msgs.windows(2) {
            assert_eq!(w[1].log_time - w[0].log_time, 5_000_000, "{topic}");
        }
    }
    // The camera topic at 30 Hz (paper profile: no camera, visible = false).
    let marker = json_of(&log, "/vision/marker");
    assert_eq!(marker.len(), 600);
    assert!(marker.iter().all(|m| m["visible"] == false));
    // Each message carries t; commands carry the pinned fields and switch to mode 2 at 8 s.
    let cmds = json_of(&log, "/control/command");
    for c in &cmds {
        for k in ["t", "mode", "u", "mx", "my", "mz"] {
            assert!(c[k].is_number(), "{k}: {c}");
        }
        assert_eq!(c["omega"].as_array().unwrap().len(), 4);
        let expected = if c["t"].as_f64().unwrap() >= 8.0 {
            2
        } else {
            1
        };
        assert_eq!(c["mode"].as_u64(), Some(expected), "{c}");
    }
    let pose = json_of(&log, "/pose");
    assert!(pose[10]["pose"]["orientation"]["w"].is_number());
    assert!(pose[10]["timestamp"]["sec"].is_u64());
    let timing = json_of(&log, "/loop/timing");
    assert!(
        timing
            .iter()
            .all(|t| t["period_us"].is_number() && t["deadline_miss"].is_boolean())
    );

    // Encodings as pinned: JSON messages with JSON Schemas, zstd chunks.
    let bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    for ch in summary.channels.values() {
        assert_eq!(ch.message_encoding, "json", "{}", ch.topic);
        let schema = ch.schema.as_ref().unwrap();
        assert_eq!(schema.encoding, "jsonschema");
        let _: serde_json::Value = serde_json::from_slice(&schema.data).unwrap();
    }
    assert!(!summary.chunk_indexes.is_empty());
    assert!(
        summary
            .chunk_indexes
            .iter()
            .all(|c| c.compression == "zstd")
    );
    let pose_ch = summary
        .channels
        .values()
        .find(|c| c.topic == "/pose")
        .unwrap();
    assert_eq!(
        pose_ch.schema.as_ref().unwrap().name,
        "foxglove.PoseInFrame"
    );
}

#[test]
fn the_default_scenario_is_a_seeded_vision_landing_that_lands_on_the_marker() {
    // GIVEN `quadd --sim` with no scenario (docs/cli.md: the vision-based landing), seed 3
    let dir = TempDir::new("landing");
    let out = run_in(
        &dir.0,
        &[
            "--sim",
            "--seed",
            "3",
            "--summary",
            "s.json",
            "--instance",
            &instance("landing"),
        ],
    );
    // THEN it lands: exit 0, summary with the pinned landing keys, within issue 8's bounds
    // (touchdown error <= 5 cm, speed <= 0.3 m/s), and says so to a newcomer.
    expect_code(&out, 0);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("LANDED"), "{stdout}");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path("s.json")).unwrap()).unwrap();
    assert_eq!(s["scenario"], "landing");
    crate::support::assert_summary_declared(&s, quadd_daemon::summary::Runs::VISION);
    assert_eq!(s["touchdown_source"], "truth");
    assert_eq!(s["landed"], true);
    let (x, y, v) = (
        s["touchdown"]["x"].as_f64().unwrap(),
        s["touchdown"]["y"].as_f64().unwrap(),
        s["touchdown"]["speed"].as_f64().unwrap(),
    );
    assert!(x.hypot(y) <= 0.05 && v <= 0.3, "{}", s["touchdown"]);
    // The log is the default one, with the camera topic holding real detections and the
    // estimate differing from the truth (the loop never sees truth).
    let log = read_mcap(&dir.path("quadd-landing.mcap"));
    let marker = json_of(&log, "/vision/marker");
    assert!(marker.iter().filter(|m| m["visible"] == true).count() > 100);
    let est = json_of(&log, "/estimate/state");
    let truth = json_of(&log, "/truth/state");
    assert_eq!(est.len(), truth.len());
    assert!(est.iter().zip(&truth).any(|(e, t)| e["x"] != t["x"]));
    assert!(
        json_of(&log, "/events")
            .iter()
            .any(|e| e["kind"] == "mission_phase")
    );
}

#[test]
fn hover_holds_above_the_marker_at_least_as_well_as_the_papers_hardware() {
    let dir = TempDir::new("hover");
    let out = run_in(
        &dir.0,
        &[
            "--sim",
            "--scenario",
            "hover",
            "--duration",
            "20",
            "--summary",
            "s.json",
            "--instance",
            &instance("hover"),
        ],
    );
    expect_code(&out, 0);
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path("s.json")).unwrap()).unwrap();
    let h = &s["hover_std_m"];
    // Paper, hardware: 1.81 / 1.48 / 8.47 cm.
    for (k, bound) in [("x", 0.0181), ("y", 0.0148), ("z", 0.0847)] {
        assert!(h[k].as_f64().unwrap() <= bound, "{k}: {h}");
    }
}

#[test]
fn a_landing_cut_short_fails_its_mission_with_exit_1() {
    let dir = TempDir::new("short");
    let out = run_in(
        &dir.0,
        &[
            "--sim",
            "--scenario",
            "landing",
            "--duration",
            "2",
            "--instance",
            &instance("short"),
        ],
    );
    expect_code(&out, 1);
    assert!(String::from_utf8_lossy(&out.stdout).contains("NOT LANDED"));
}

#[test]
fn an_accelerometer_fault_in_the_hover_trips_the_estimator_failsafe_which_lands_level() {
    // GIVEN a seeded landing whose accelerometer reads 3 m/s^2 off along the thrust axis from
    // 1 s into the hover hold (sim fault injection in the config file)
    let dir = TempDir::new("accelfault");
    std::fs::write(
        dir.path("c.toml"),
        "[sim]\nseed = 3\naccel_fault_body_m_s2 = [0.0, 0.0, 3.0]\naccel_fault_after_hover_s = 1.0\n",
    )
    .unwrap();
    let out = run_in(
        &dir.0,
        &[
            "--sim",
            "--config",
            "c.toml",
            "--summary",
            "s.json",
            "--log",
            "f.mcap",
            "--instance",
            &instance("accelfault"),
        ],
    );
    // THEN the health monitor declares the estimate invalid, the mission descends level to a
    // gentle touchdown, and the run says so and exits 1 (safe, but not on the marker by design).
    expect_code(&out, 1);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("estimator invalid"), "{stdout}");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path("s.json")).unwrap()).unwrap();
    assert_eq!(
        s["estimator_fault"]["reason"], "climb_rate_inconsistent",
        "{s}"
    );
    assert_eq!(s["landed"], true, "{s}");
    assert!(s["touchdown"]["speed"].as_f64().unwrap() <= 0.5, "{s}");
    let events = json_of(&read_mcap(&dir.path("f.mcap")), "/events");
    let t_fault = s["estimator_fault"]["t"].as_f64().unwrap();
    assert!(
        events
            .iter()
            .any(|e| e["kind"] == "failsafe_estimator_invalid"
                && (e["t"].as_f64().unwrap() - t_fault).abs() < 1e-9
                && e["value"] == 3.0)
    );
    assert!(
        events
            .iter()
            .any(|e| e["kind"] == "mission_phase" && e["value"] == 14.0)
    );
    // The same run without the fault lands on the marker with no failsafe.
    std::fs::write(dir.path("ok.toml"), "[sim]\nseed = 3\n").unwrap();
    let out = run_in(
        &dir.0,
        &[
            "--sim",
            "--config",
            "ok.toml",
            "--summary",
            "ok.json",
            "--log",
            "ok.mcap",
            "--instance",
            &instance("accelfault"),
        ],
    );
    expect_code(&out, 0);
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path("ok.json")).unwrap()).unwrap();
    assert!(s["estimator_fault"].is_null(), "{s}");
}

#[test]
fn a_failsafe_abort_exits_1() {
    // Example 1 starts at a 30 deg tilt; a 0.3 rad tilt limit must abort at once.
    let dir = TempDir::new("failsafe");
    std::fs::write(dir.path("c.toml"), "[failsafe]\nmax_tilt_rad = 0.3\n").unwrap();
    let out = run_in(
        &dir.0,
        &[
            "--sim",
            "--scenario",
            "example1",
            "--config",
            "c.toml",
            "--summary",
            "s.json",
            "--instance",
            &instance("failsafe"),
        ],
    );
    expect_code(&out, 1);
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path("s.json")).unwrap()).unwrap();
    assert_eq!(s["stop"], "failsafe_tilt_limit");
    let log = read_mcap(&dir.path("quadd-example1.mcap"));
    let events = json_of(&log, "/events");
    assert!(events.iter().any(|e| e["kind"] == "failsafe_tilt_limit"));
}

#[test]
fn the_configuration_reaches_the_vision_scenarios() {
    // GIVEN a hover height of 1 m and a 15 Hz camera in the file
    let dir = TempDir::new("hovercfg");
    std::fs::write(
        dir.path("c.toml"),
        "[mission]\nhover_height_m = 1.0\n\n[camera]\nrate_hz = 15.0\n",
    )
    .unwrap();
    let out = run_in(
        &dir.0,
        &[
            "--sim",
            "--scenario",
            "hover",
            "--duration",
            "12",
            "--config",
            "c.toml",
            "--log",
            "h.mcap",
            "--instance",
            &instance("hovercfg"),
        ],
    );
    expect_code(&out, 0);
    // THEN the vehicle holds 1 m (not the default 1.5 m) and frames arrive at 15 Hz.
    let log = read_mcap(&dir.path("h.mcap"));
    let truth = json_of(&log, "/truth/state");
    let z = truth.last().unwrap()["z"].as_f64().unwrap();
    assert!((z + 1.0).abs() < 0.1, "z = {z}");
    let frames = log["/vision/marker"].len();
    assert!((170..=190).contains(&frames), "{frames} frames in 12 s");
}

#[test]
fn a_full_or_closed_stdout_loses_neither_the_summary_nor_the_exit_code() {
    // GIVEN stdout on /dev/full (every write fails with ENOSPC) or on a pipe closed at once,
    let dir = TempDir::new("fullout");
    for (tag, stdout) in [
        (
            "full",
            std::process::Stdio::from(std::fs::File::create("/dev/full").unwrap()),
        ),
        ("closed", std::process::Stdio::piped()),
    ] {
        let mut child = crate::support::quadd()
            .current_dir(&dir.0)
            .args([
                "--sim",
                "--scenario",
                "example1",
                "--duration",
                "1",
                "--log",
                &format!("{tag}.mcap"),
                "--summary",
                &format!("{tag}.json"),
                "--instance",
                &instance(tag),
            ])
            .stdout(stdout)
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        drop(child.stdout.take());
        let out = child.wait_with_output().unwrap();
        // THEN the run succeeds (no panic in the report) and its summary and log are complete.
        expect_code(&out, 0);
        let s: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(dir.path(&format!("{tag}.json"))).unwrap(),
        )
        .unwrap();
        assert_eq!(s["scenario"], "example1", "{tag}");
        assert!(read_mcap(&dir.path(&format!("{tag}.mcap")))["/control/command"].len() > 150);
    }
}

#[test]
fn a_landing_at_the_fastest_loop_rate_the_stack_accepts_lands() {
    // GIVEN a 2000 Hz loop (the top of loop.rate_hz's range) on a 0.5 ms physics step: the
    // estimator's replay histories were a fixed number of steps (64 = 32 ms at 2000 Hz), less
    // than the camera's 50 ms latency, so every fix was too old and the landing searched, then
    // landed in place
    let dir = TempDir::new("rate2000");
    std::fs::write(
        dir.path("c.toml"),
        "[loop]\nrate_hz = 2000\nphysics_step_s = 0.0005\n",
    )
    .unwrap();
    let out = run_in(
        &dir.0,
        &[
            "--sim",
            "--config",
            "c.toml",
            "--summary",
            "s.json",
            "--log",
            "l.mcap",
            "--instance",
            &instance("rate2000"),
        ],
    );
    // THEN it lands on the pad like the 200 Hz loop (exit 0, within 5 cm)
    expect_code(&out, 0);
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path("s.json")).unwrap()).unwrap();
    assert_eq!(s["landed"], true, "{s}");
    assert_eq!(s["loop_period_us"]["p50"], 500.0, "{}", s["loop_period_us"]);
    let (x, y) = (
        s["touchdown"]["x"].as_f64().unwrap(),
        s["touchdown"]["y"].as_f64().unwrap(),
    );
    assert!(x.hypot(y) <= 0.05, "{}", s["touchdown"]);
}

#[test]
fn a_control_law_failure_still_writes_the_log_and_the_summary_and_exits_1() {
    // GIVEN Example 2 with a 1e5 N m disturbance torque: the attitude leaves the Euler chart
    // at the pulse's start (t = 5 s)
    let dir = TempDir::new("lawfail");
    std::fs::write(
        dir.path("c.toml"),
        "[mission]\nexample2_torque_nm = [1e5, 1e5, 0.0]\n",
    )
    .unwrap();
    let out = run_in(
        &dir.0,
        &[
            "--sim",
            "--scenario",
            "example2",
            "--config",
            "c.toml",
            "--summary",
            "s.json",
            "--log",
            "l.mcap",
            "--instance",
            &instance("lawfail"),
        ],
    );
    // THEN exit 1 with the reason on stderr, and the summary says what ended the run and
    // when (it used to be missing), with the declared keys; the example is not "regulated".
    expect_code(&out, 1);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("Euler singularity") && err.contains("t = 5"),
        "{err}"
    );
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path("s.json")).unwrap()).unwrap();
    assert_eq!(s["stop"], "failed", "{s}");
    let reason = s["reason"].as_str().unwrap();
    assert!(reason.contains("Euler singularity"), "{reason}");
    assert_eq!(s["regulated"], false, "{s}");
    assert_eq!(s["ticks"], 1000, "{s}");
    crate::support::assert_summary_declared(&s, quadd_daemon::summary::Runs::PAPER);
    // The log up to the failure is a finished MCAP.
    let log = read_mcap(&dir.path("l.mcap"));
    assert_eq!(log["/truth/state"].len(), 1000);
}
