//! `quadd --hardware DEVICE --camera FILE` against `quadd emulate --pty`, with a real video
//! file: frames rendered by the synthetic camera (the marker at a known pose relative to the
//! vehicle), written by OpenCV's `VideoWriter` (MJPG in AVI) and read back by quadd's capture
//! thread through `VideoCapture`, with the matching calibration YAML, whose raw ArUco corners
//! the flight stack's pose stage turns into marker fixes. And the refusals: no such camera, a
//! missing calibration file, a calibration of another size, a file that is not a video.

use std::process::{Child, Output, Stdio};
use std::time::{Duration, Instant};

use opencv::core::{Mat, Size};
use opencv::prelude::*;
use opencv::{imgproc, videoio};
use quadd_vision::camera::{CameraConfig, Intrinsics};
use quadd_vision::pad::PadConfig;
use quadd_vision::render::{RenderConfig, SyntheticCamera};

use crate::hardware::{emulator, sigint};
use crate::support::{TempDir, expect_code, instance, json_of, quadd, read_mcap};

/// Marker centre relative to the vehicle in the rendered frames, NED [m]: the marker (id 0,
/// 32 cm) lies 15 cm north and 10 cm east of the vehicle, 1.5 m below its body origin.
const TRUTH_REL_NED: [f64; 3] = [0.15, 0.10, 1.5];
/// Frames in the clip, and its rate [Hz]: a 10 s clip.
const CLIP_FRAMES: usize = 300;
const CLIP_FPS: f64 = 30.0;
/// Clips that end after the pre-arm checks and before the take-off (see the test), shortest
/// first.
const CLIP_SHORT_FRAMES: [usize; 3] = [90, 150, 240];

/// Writes a `CLIP_FRAMES`-frame MJPG/AVI of the level vehicle hovering at `-TRUTH_REL_NED`
/// over marker 0 of side 0.32 m, rendered with the default camera; returns its intrinsics.
fn write_clip(path: &std::path::Path) -> Intrinsics {
    write_clip_of(path, CLIP_FRAMES)
}

/// [`write_clip`] with `frames` frames.
fn write_clip_of(path: &std::path::Path, frames: usize) -> Intrinsics {
    let camera = CameraConfig::default();
    let pad = PadConfig::single(0, 0.32);
    let mut cam = SyntheticCamera::new(&camera, &pad, RenderConfig::default(), 7).unwrap();
    let mut x = quadd_dynamics::State::zeros();
    for i in 0..3 {
        x[i] = -TRUTH_REL_NED[i];
    }
    let mut bgr = Mat::default();
    write_frames(path, frames, || {
        let gray = cam.render(&x).unwrap();
        imgproc::cvt_color_def(gray, &mut bgr, imgproc::COLOR_GRAY2BGR).unwrap();
        bgr.clone()
    })
}

/// Writes a `frames`-frame MJPG/AVI of plain grey ground (no marker) at the default camera's
/// size; returns its intrinsics.
fn write_blank_clip(path: &std::path::Path, frames: usize) -> Intrinsics {
    let i = CameraConfig::default().intrinsics;
    let grey = Mat::new_rows_cols_with_default(
        i.height,
        i.width,
        opencv::core::CV_8UC3,
        opencv::core::Scalar::all(128.0),
    )
    .unwrap();
    write_frames(path, frames, || grey.clone())
}

/// Writes `frames` BGR frames of the default camera's size from `frame` as an MJPG/AVI at
/// `CLIP_FPS`; returns the default camera's intrinsics.
fn write_frames(
    path: &std::path::Path,
    frames: usize,
    mut frame: impl FnMut() -> Mat,
) -> Intrinsics {
    let i = CameraConfig::default().intrinsics;
    let fourcc = videoio::VideoWriter::fourcc('M', 'J', 'P', 'G').unwrap();
    let mut w = videoio::VideoWriter::new(
        path.display().to_string(),
        fourcc,
        CLIP_FPS,
        Size::new(i.width, i.height),
        true,
    )
    .unwrap();
    assert!(w.is_opened().unwrap(), "OpenCV cannot write MJPG/AVI here");
    for _ in 0..frames {
        w.write(&frame()).unwrap();
    }
    w.release().unwrap();
    i
}

/// Starts `quadd --hardware DEVICE --camera CLIP --calibration cam.yaml` in `dir` (its
/// default scenario, the landing), logging to `hw.mcap` and `s.json`, output piped.
fn fly_hardware(dir: &TempDir, device: &str, clip: &str, tag: &str) -> Child {
    quadd()
        .current_dir(&dir.0)
        .args([
            "--hardware",
            device,
            "--camera",
            clip,
            "--calibration",
            "cam.yaml",
            "--log",
            "hw.mcap",
            "--summary",
            "s.json",
            "--instance",
            &instance(tag),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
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
fn hardware_camera_corners_reach_the_stacks_pose_stage_and_a_contradicting_camera_refuses_the_take_off()
 {
    // GIVEN a 10 s video of the marker 15 cm north, 10 cm east and 1.5 m below the vehicle,
    // its calibration, and a vehicle emulator on a pty resting on the ground
    let dir = TempDir::new("camera");
    let intr = write_clip(&dir.path("clip.avi"));
    intr.save_yaml(dir.path("cam.yaml"), None).unwrap();
    let (emu, device) = emulator();
    let mut emu = Reap(Some(emu));
    // WHEN quadd flies it with the clip as its camera (the default scenario: landing)
    let hw = fly_hardware(&dir, &device, "clip.avi", "cam");
    let out = wait_with_limit(hw, Duration::from_secs(40));
    let emu = emu.take();
    sigint(&emu);
    assert_eq!(emu.wait_with_output().unwrap().status.code(), Some(0));
    let text = format!(
        "stdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    // THEN the pre-arm checks saw the camera deliver ...
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("pre-arm checks passed") && err.contains("camera at"),
        "{text}"
    );
    // ... the stack's pose stage turned the camera thread's raw corners into fixes of marker
    // 0 within a few cm of the rendered truth (the vehicle level on the ground) ...
    let log = read_mcap(&dir.path("hw.mcap"));
    let detections = json_of(&log, "/vision/detection");
    assert!(!detections.is_empty(), "{text}");
    assert!(
        detections
            .iter()
            .all(|d| d["ok"] == true && d["markers"].as_array().is_some_and(|m| !m.is_empty())),
        "{detections:?}"
    );
    let markers = json_of(&log, "/vision/marker");
    assert_eq!(markers.len(), detections.len());
    // The frames captured on the ground, before the take-off or the estimator's failure
    // (after it, the failsafe tilts and moves the vehicle the clip shows standing still).
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path("s.json")).unwrap()).unwrap();
    let events = json_of(&log, "/events");
    let takeoff = events
        .iter()
        .find(|e| e["kind"] == "mission_phase" && e["value"] == 2.0)
        .map_or(f64::INFINITY, |e| e["t"].as_f64().unwrap());
    let ground_until = takeoff.min(s["estimator_fault"]["t"].as_f64().unwrap_or(f64::INFINITY));
    let on_ground: Vec<_> = markers
        .iter()
        .filter(|m| m["t"].as_f64().unwrap() < ground_until)
        .collect();
    assert!(
        on_ground.len() >= 10,
        "{} frames on the ground\n{text}",
        on_ground.len()
    );
    let visible: Vec<_> = on_ground
        .iter()
        .filter(|m| m["visible"] == true)
        .copied()
        .collect();
    assert!(visible.len() * 10 >= on_ground.len() * 8, "{text}");
    for (axis, truth) in ["x", "y", "z"].iter().zip(TRUTH_REL_NED) {
        let err: Vec<f64> = visible
            .iter()
            .map(|m| m[axis].as_f64().unwrap() - truth)
            .collect();
        let worst = err.iter().fold(0.0f64, |a, e| a.max(e.abs()));
        let med = median(err);
        // (rotated into NED by the estimated attitude, which on the ground is levelled by the
        // accelerometer: the emulator's turn-on accelerometer bias, 0.05 m/s² std per axis,
        // tilts it by up to 3 · 0.05 / 9.81 = 15 mrad, which moves the 1.5 m-down vector by
        // 2.3 cm sideways; plus 1 cm for the detection)
        assert!(med.abs() < 0.035, "{axis}: median error {med}");
        assert!(worst < 0.07, "{axis}: worst error {worst}");
    }
    assert!(visible.iter().all(|m| m["id"] == 0));
    let t_capture: Vec<f64> = markers.iter().map(|m| m["t"].as_f64().unwrap()).collect();
    assert!(
        t_capture.windows(2).all(|w| w[1] > w[0]),
        "capture times increase"
    );
    // ... and a camera that puts the vehicle 1.5 m above the marker while the barometer and
    // the accelerometer say it stands on the ground makes the health monitor declare the
    // estimator invalid (the barometer gated for 0.5 s): during the ground alignment that
    // refuses the take-off, just after it the failsafe descends; either way the mission ends
    // disarmed, not met, exit 1.
    assert_eq!(out.status.code(), Some(1), "{text}");
    let fault_t = s["estimator_fault"]["t"].as_f64().unwrap();
    if fault_t < 2.0 {
        assert!(err.contains("take-off refused"), "{text}");
    }
    assert_eq!(s["final_phase"], "disarmed");
    assert_eq!(s["mission_met"], false);
    assert_eq!(s["mission"], "landing");
    assert!(s["estimator_fault"].is_object(), "{s}");
    let cam = &s["camera"];
    assert_eq!(cam["width"], 640);
    assert!(cam["frames_used"].as_u64().unwrap() >= markers.len() as u64);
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
    let e = run(&["--camera", "clip.avi", "--calibration", "nope.yaml"]);
    assert!(
        e.contains("camera.calibration_file") && e.contains("nope.yaml"),
        "{e}"
    );
    let e = run(&["--camera", "clip.avi", "--calibration", "small.yaml"]);
    assert!(
        e.contains("640x480")
            && e.contains("320x240")
            && e.contains("camera.calibration_file")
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

/// A one-shot HTTP server on 127.0.0.1 that answers every request with `head` and then holds
/// the connection open without a byte more; returns its URL.
fn http_server(head: &'static str) -> String {
    use std::io::{Read as _, Write as _};
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let url = format!("http://{}/video.mjpg", listener.local_addr().unwrap());
    std::thread::spawn(move || {
        for mut conn in listener.incoming().flatten() {
            std::thread::spawn(move || {
                let mut buf = [0u8; 4096];
                let _ = conn.read(&mut buf);
                let _ = conn.write_all(head.as_bytes());
                std::thread::sleep(Duration::from_secs(30));
            });
        }
    });
    url
}

#[test]
fn a_camera_url_that_answers_404_and_one_that_stalls_are_the_same_fault_with_the_http_status() {
    // GIVEN an IP camera URL that answers 404, and one that answers 200 with an MJPEG
    // header and then sends nothing
    let not_found = http_server("HTTP/1.0 404 Not Found\r\nContent-Length: 0\r\n\r\n");
    let stalled = http_server(
        "HTTP/1.0 200 OK\r\nContent-Type: multipart/x-mixed-replace; boundary=frame\r\n\r\n",
    );
    let dir = TempDir::new("camera-http");
    let run = |url: &str| {
        let inst = instance("camhttp");
        let out = quadd()
            .current_dir(&dir.0)
            .args([
                "--hardware",
                "/nonexistent/tty",
                "--instance",
                &inst,
                "--camera",
                url,
            ])
            .output()
            .unwrap();
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    // THEN both are refused before the link opens with the same exit code (2: the camera
    // cannot be used), and each says what the server answered
    let (code, e) = run(&not_found);
    assert_eq!(code, Some(2), "{e}");
    assert!(
        e.contains(&not_found) && e.contains("HTTP 404 Not Found"),
        "{e}"
    );
    let (code, e) = run(&stalled);
    assert_eq!(code, Some(2), "{e}");
    assert!(
        e.contains(&stalled) && e.contains("no first frame") && e.contains("HTTP 200 OK"),
        "{e}"
    );
}

#[test]
fn a_camera_that_stops_before_the_take_off_keeps_the_vehicle_on_the_ground() {
    // GIVEN a clip of the bare ground (no marker, so nothing contradicts the vehicle at rest)
    // that ends during the ground alignment (after the pre-arm checks have seen it deliver,
    // before the mission's take-off 2 s after arming), and a vehicle emulator on a pty. The
    // clip plays from before the pre-arm checks, so on a machine slow enough that they
    // outlast it (they refuse a stopped camera too) the next, longer clip is tried.
    let dir = TempDir::new("camera-ends");
    let fly = |frames: usize| {
        let name = format!("short{frames}.avi");
        let intr = write_blank_clip(&dir.path(&name), frames);
        intr.save_yaml(dir.path("cam.yaml"), None).unwrap();
        let (emu, device) = emulator();
        let mut emu = Reap(Some(emu));
        let hw = fly_hardware(&dir, &device, &name, "camends");
        let out = wait_with_limit(hw, Duration::from_secs(40));
        let emu = emu.take();
        sigint(&emu);
        let _ = emu.wait_with_output();
        out
    };
    // WHEN quadd is asked to land with it
    let mut tried = Vec::new();
    let out = CLIP_SHORT_FRAMES
        .iter()
        .map(|&frames| {
            let out = fly(frames);
            tried.push(frames);
            out
        })
        .find(|out| !String::from_utf8_lossy(&out.stderr).contains("pre-arm checks failed"))
        .unwrap_or_else(|| panic!("every clip ({tried:?} frames) ended within the pre-arm checks"));
    let text = format!(
        "stdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    // THEN it does not take off: exit 1, the reason on stderr, the mission disarmed from the
    // arming phase, the summary's stop is the camera's, and the vehicle never climbed (it
    // used to fly on for ≈ 70 s without a camera)
    assert_eq!(out.status.code(), Some(1), "{text}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("camera stopped before the take-off"), "{text}");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path("s.json")).unwrap()).unwrap();
    assert_eq!(s["stop"], "camera_stopped", "{s}");
    assert_eq!(s["final_phase"], "disarmed", "{s}");
    assert_eq!(s["mission_met"], false, "{s}");
    let log = read_mcap(&dir.path("hw.mcap"));
    let phases: Vec<f64> = json_of(&log, "/events")
        .iter()
        .filter(|e| e["kind"] == "mission_phase")
        .map(|e| e["value"].as_f64().unwrap())
        .collect();
    // PHASE_NAMES: 1 arming, 2 takeoff, 13 disarmed.
    assert!(!phases.contains(&2.0), "{phases:?}\n{text}");
    assert!(phases.contains(&13.0), "{phases:?}\n{text}");
}

/// The shared libraries `program` needs, by soname (`ldd`: the dynamic loader's own answer).
fn needed_libraries(program: &str) -> Vec<String> {
    let out = std::process::Command::new("ldd")
        .arg(program)
        .output()
        .unwrap();
    assert!(out.status.success(), "ldd {program}");
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().next().map(str::to_string))
        .collect()
}

/// Issue 27: every `quadd` start paid 0.1–0.3 s for OpenCV's videoio and imgcodecs (FFmpeg,
/// GStreamer, GDAL, ...: ≈ 220 libraries). Only the capture process may link them.
#[test]
fn only_the_capture_process_links_videoio_and_imgcodecs() {
    let main = std::path::Path::new(env!("CARGO_BIN_EXE_quadd")).with_file_name("quadd-main");
    let main_libs = needed_libraries(main.to_str().unwrap());
    let capture_libs = needed_libraries(env!("CARGO_BIN_EXE_quadd-capture"));
    for lib in [
        "libopencv_videoio",
        "libopencv_imgcodecs",
        "libavcodec",
        "libgdal",
    ] {
        assert!(
            !main_libs.iter().any(|l| l.starts_with(lib)),
            "quadd-main loads {lib}: {main_libs:?}"
        );
    }
    assert!(
        main_libs.iter().any(|l| l.starts_with("libopencv_aruco")),
        "{main_libs:?}"
    );
    assert!(
        capture_libs
            .iter()
            .any(|l| l.starts_with("libopencv_videoio")),
        "{capture_libs:?}"
    );
    assert!(
        main_libs.len() < 40,
        "{} libraries: {main_libs:?}",
        main_libs.len()
    );
}
