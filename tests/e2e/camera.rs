//! `quadd --hardware DEVICE --camera FILE` against `quadd emulate --pty`, with a real video
//! file: frames rendered by the synthetic camera (the marker at a known pose relative to the
//! vehicle), written by OpenCV's `VideoWriter` (MJPG in AVI) and read back by quadd's capture
//! thread through `VideoCapture`, with the matching calibration YAML. And the refusals: no
//! such camera, no calibration, a calibration of another size, a file that is not a video.

use std::process::{Child, Output, Stdio};
use std::time::{Duration, Instant};

use opencv::core::{Mat, Size};
use opencv::prelude::*;
use opencv::{imgproc, videoio};
use quadd_vision::camera::{CameraConfig, Intrinsics};
use quadd_vision::pad::PadConfig;
use quadd_vision::render::{RenderConfig, SyntheticCamera};

use crate::hardware::{emulator, sigint};
use crate::support::{TempDir, expect_code, instance, json_of, quadd, read_mcap, state_of};

/// Marker centre relative to the vehicle in the rendered frames, NED [m]: the marker (id 0,
/// 32 cm) lies 15 cm north and 10 cm east of the vehicle, 1.5 m below its body origin.
const TRUTH_REL_NED: [f64; 3] = [0.15, 0.10, 1.5];
/// Frames in the clip, and its rate [Hz]: a 3 s clip.
const CLIP_FRAMES: usize = 90;
const CLIP_FPS: f64 = 30.0;

/// Writes a `CLIP_FRAMES`-frame MJPG/AVI of the level vehicle hovering at `-TRUTH_REL_NED`
/// over marker 0 of side 0.32 m, rendered with the default camera; returns its intrinsics.
fn write_clip(path: &std::path::Path) -> Intrinsics {
    let camera = CameraConfig::default();
    let pad = PadConfig::single(0, 0.32);
    let mut cam = SyntheticCamera::new(&camera, &pad, RenderConfig::default(), 7).unwrap();
    let mut x = quadd_dynamics::State::zeros();
    for i in 0..3 {
        x[i] = -TRUTH_REL_NED[i];
    }
    let fourcc = videoio::VideoWriter::fourcc('M', 'J', 'P', 'G').unwrap();
    let i = camera.intrinsics;
    let mut w = videoio::VideoWriter::new(
        path.display().to_string(),
        fourcc,
        CLIP_FPS,
        Size::new(i.width, i.height),
        true,
    )
    .unwrap();
    assert!(w.is_opened().unwrap(), "OpenCV cannot write MJPG/AVI here");
    let mut bgr = Mat::default();
    for _ in 0..CLIP_FRAMES {
        let gray = cam.render(&x).unwrap();
        imgproc::cvt_color_def(gray, &mut bgr, imgproc::COLOR_GRAY2BGR).unwrap();
        w.write(&bgr).unwrap();
    }
    w.release().unwrap();
    i
}

/// Kills and reaps a child when the test ends, whatever happens.
struct Reap(Option<Child>);

impl Reap {
    fn take(&mut self) -> Child {
        self.0.take().unwrap()
    }
}

impl Drop for Reap {
    fn drop(&mut self) {
        if let Some(c) = self.0.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Waits for `child` for at most `limit`, then kills it (and fails).
fn wait_with_limit(mut child: Child, limit: Duration) -> Output {
    let t0 = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t0.elapsed() > limit {
            let _ = child.kill();
            let out = child.wait_with_output().unwrap();
            panic!(
                "quadd did not finish within {limit:?}\nstdout:\n{}\nstderr:\n{}",
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    child.wait_with_output().unwrap()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[test]
fn hardware_camera_file_sees_the_marker_then_holds_altitude_and_lands_when_the_file_ends() {
    // GIVEN a 3 s video of the marker 15 cm north, 10 cm east and 1.5 m below the vehicle,
    // its calibration, a marker-lost landing after 4 s, and a vehicle emulator on a pty
    let dir = TempDir::new("camera");
    let intr = write_clip(&dir.path("clip.avi"));
    intr.save_yaml(dir.path("cam.yaml"), None).unwrap();
    std::fs::write(
        dir.path("c.toml"),
        "[vision]\ncalibration_file = \"cam.yaml\"\n\n[failsafe]\nmarker_lost_land_after_s = 4.0\n",
    )
    .unwrap();
    let (emu, device) = emulator();
    let mut emu = Reap(Some(emu));
    // WHEN quadd flies it with the clip as its camera
    let hw = quadd()
        .current_dir(&dir.0)
        .args([
            "--hardware",
            &device,
            "--camera",
            "clip.avi",
            "--config",
            "c.toml",
            "--log",
            "hw.mcap",
            "--summary",
            "s.json",
            "--instance",
            &instance("cam"),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // (3 s of video, lost 0.5 s later, landing 4 s after the last fix at 0.5 m/s from 1.5 m)
    let out = wait_with_limit(hw, Duration::from_mins(1));
    let emu = emu.take();
    sigint(&emu);
    assert_eq!(emu.wait_with_output().unwrap().status.code(), Some(0));
    let text = format!(
        "stdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    // THEN the run ends with the marker-lost failsafe landing (exit 1) ...
    assert_eq!(out.status.code(), Some(1), "{text}");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path("s.json")).unwrap()).unwrap();
    assert_eq!(s["stop"], "failsafe_marker_lost", "{text}");
    let cam = &s["camera"];
    assert_eq!(cam["frames"], CLIP_FRAMES as u64, "{cam}");
    assert_eq!(cam["width"], 640);
    assert_eq!(cam["stopped"], true);
    assert!(
        cam["stop_reason"]
            .as_str()
            .unwrap()
            .contains("end of the video file")
    );
    // ... the MCAP has the detections: marker 0, within a few cm of the rendered truth ...
    let log = read_mcap(&dir.path("hw.mcap"));
    let markers = json_of(&log, "/vision/marker");
    let visible: Vec<_> = markers.iter().filter(|m| m["visible"] == true).collect();
    assert!(
        visible.len() >= CLIP_FRAMES * 8 / 10,
        "{} of {} frames with the marker\n{text}",
        visible.len(),
        markers.len()
    );
    assert_eq!(
        markers.len() as u64 + cam["frames_dropped"].as_u64().unwrap(),
        CLIP_FRAMES as u64,
        "every frame is logged or counted as dropped"
    );
    for (axis, truth) in ["x", "y", "z"].iter().zip(TRUTH_REL_NED) {
        let err: Vec<f64> = visible
            .iter()
            .map(|m| m[axis].as_f64().unwrap() - truth)
            .collect();
        let worst = err.iter().fold(0.0f64, |a, e| a.max(e.abs()));
        assert!(median(err).abs() < 0.01, "{axis}: median error");
        assert!(worst < 0.05, "{axis}: worst error {worst}");
    }
    assert!(visible.iter().all(|m| m["id"] == 0));
    let t_capture: Vec<f64> = markers.iter().map(|m| m["t"].as_f64().unwrap()).collect();
    assert!(
        t_capture.windows(2).all(|w| w[1] > w[0]),
        "capture times increase"
    );
    let span = t_capture[t_capture.len() - 1] - t_capture[0];
    assert!(
        (span - (CLIP_FRAMES - 1) as f64 / CLIP_FPS).abs() < 0.2,
        "the file plays in real time: {span} s"
    );
    // ... the events: acquired, camera stopped after the last frame, lost, failsafe, landed ...
    let events = json_of(&log, "/events");
    let at = |kind: &str| {
        events
            .iter()
            .find(|e| e["kind"] == kind)
            .and_then(|e| e["t"].as_f64())
            .unwrap_or_else(|| panic!("no {kind} event in {events:?}"))
    };
    let (acquired, stopped, lost, failsafe, landed) = (
        at("marker_acquired"),
        at("camera_stopped"),
        at("marker_lost"),
        at("failsafe_marker_lost"),
        at("landed"),
    );
    let last_fix = visible.last().unwrap()["t"].as_f64().unwrap();
    // (tolerances: a tick, plus the stalls of a loaded 2-core VM)
    assert!(acquired < 1.0, "acquired {acquired}");
    assert!(
        stopped > last_fix && stopped < last_fix + 0.3,
        "stopped {stopped}"
    );
    let late = |t: f64, due: f64| t >= due && t < due + 0.25;
    assert!(
        late(lost, last_fix + 0.5),
        "lost {lost}, last fix {last_fix}"
    );
    assert!(late(failsafe, last_fix + 4.0), "failsafe {failsafe}");
    assert!(landed > failsafe + 2.0);
    // ... and the vehicle kept flying on the emulator: after the camera stopped it held 1.5 m
    // until the failsafe, over the marker's side of its start, then landed.
    let states: Vec<(f64, [f64; 12])> = json_of(&log, "/estimate/state")
        .iter()
        .map(|v| (v["t"].as_f64().unwrap(), state_of(v)))
        .collect();
    let z0 = states[0].1[2];
    let settled = states
        .iter()
        .find(|(t, x)| *t > stopped && (x[2] - z0 + 1.5).abs() < 0.05)
        .map(|(t, _)| *t)
        .expect("reaches 1.5 m after the camera stopped");
    assert!(
        failsafe - settled > 2.0,
        "held for {} s",
        failsafe - settled
    );
    for (t, x) in states
        .iter()
        .filter(|(t, _)| *t >= settled && *t <= failsafe)
    {
        assert!(
            (x[2] - z0 + 1.5).abs() < 0.15,
            "t {t}: altitude {}",
            z0 - x[2]
        );
        assert!(
            x[6].abs() < 0.1 && x[7].abs() < 0.1,
            "t {t}: attitude {x:?}"
        );
    }
    let held = states.iter().find(|(t, _)| *t >= failsafe).unwrap().1;
    assert!(
        held[0] > 0.03 && held[1] > 0.02 && held[0].hypot(held[1]) < 0.6,
        "followed the marker north-east, rate-limited: {held:?}"
    );
    let last = states.last().unwrap().1;
    assert!((last[2] - z0).abs() < 0.1, "on the ground: {last:?}");
    assert!(!log.contains_key("/truth/state"));
}

#[test]
fn hardware_camera_refusals_name_the_problem_and_exit_2() {
    let dir = TempDir::new("camera-refusals");
    let intr = write_clip(&dir.path("clip.avi"));
    intr.save_yaml(dir.path("cam.yaml"), None).unwrap();
    Intrinsics {
        width: 320,
        height: 240,
        cx: 159.5,
        cy: 119.5,
        ..intr
    }
    .save_yaml(dir.path("small.yaml"), None)
    .unwrap();
    std::fs::write(dir.path("notes.txt"), "not a video\n").unwrap();
    // The camera is checked before the link is opened, so no vehicle is needed.
    let run = |args: &[&str]| {
        let inst = instance("camref");
        let mut all = vec![
            "--hardware",
            "/nonexistent/tty",
            "--instance",
            inst.as_str(),
        ];
        all.extend_from_slice(args);
        let out = quadd().current_dir(&dir.0).args(&all).output().unwrap();
        expect_code(&out, 2);
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let e = run(&[
        "--camera",
        "/nonexistent/video0",
        "--calibration",
        "cam.yaml",
    ]);
    assert!(
        e.contains("--camera /nonexistent/video0") && e.contains("No such file"),
        "{e}"
    );
    let e = run(&["--camera", "clip.avi"]);
    assert!(
        e.contains("vision.calibration_file") && e.contains("--calibration"),
        "{e}"
    );
    let e = run(&["--camera", "clip.avi", "--calibration", "nope.yaml"]);
    assert!(
        e.contains("vision.calibration_file") && e.contains("nope.yaml"),
        "{e}"
    );
    let e = run(&["--camera", "clip.avi", "--calibration", "small.yaml"]);
    assert!(
        e.contains("640x480")
            && e.contains("320x240")
            && e.contains("vision.calibration_file")
            && e.contains("small.yaml"),
        "{e}"
    );
    let e = run(&["--camera", "notes.txt", "--calibration", "cam.yaml"]);
    assert!(e.contains("--camera notes.txt"), "{e}");
    // --calibration belongs to --hardware.
    let out = quadd()
        .current_dir(&dir.0)
        .args(["--sim", "--calibration", "cam.yaml"])
        .output()
        .unwrap();
    expect_code(&out, 2);
    assert!(String::from_utf8_lossy(&out.stderr).contains("--calibration needs --hardware"));
}
