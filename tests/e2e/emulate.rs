//! `quadd emulate --pty --camera-port PORT`: the HIL emulator's MJPEG camera stream, decoded by
//! OpenCV's VideoCapture as an IP camera's would be, shows the pad where the emulator's truth
//! says; `--summary` holds the true touchdown of a vehicle `quadd --hardware` flew and landed;
//! bad ports are refused. Plus the stream's latency through FFmpeg, measured on frames that
//! carry their own number.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::Path;
use std::process::{Child, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use opencv::core::{Mat, Scalar, Vector};
use opencv::imgcodecs;
use opencv::prelude::*;
use quadd_daemon::camera::{CameraOptions, CameraSource};
use quadd_daemon::capture::{CaptureProcess, Grab};
use quadd_daemon::clock::monotonic_ns;
use quadd_daemon::emulate::MjpegServer;
use quadd_sim::profile::SimConfig;
use quadd_sim::scenario::start_offset;

use crate::support::{TempDir, expect_refused, instance, quadd, run_in_within};

/// Starts `quadd emulate --pty --camera-port 0` with `args`; returns the process, the pty path
/// (stdout line 1) and the camera URL (line 2, `camera URL`).
pub fn emulator_with_camera(args: &[&str]) -> (Child, String, String) {
    let mut child = quadd()
        .args(["emulate", "--pty", "--camera-port", "0"])
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut r = BufReader::new(child.stdout.take().unwrap());
    let (mut l1, mut l2) = (String::new(), String::new());
    r.read_line(&mut l1).unwrap();
    r.read_line(&mut l2).unwrap();
    // Keep draining stdout so the status lines never block the emulator.
    std::thread::spawn(move || {
        let mut sink = Vec::new();
        let _ = r.read_to_end(&mut sink);
    });
    let path = l1.trim().to_string();
    assert!(path.starts_with("/dev/"), "{path}");
    let url = l2
        .trim()
        .strip_prefix("camera ")
        .unwrap_or_else(|| panic!("line 2: {l2:?}"))
        .to_string();
    assert!(
        url.starts_with("http://127.0.0.1:") && url.ends_with("/stream.mjpg"),
        "{url}"
    );
    (child, path, url)
}

/// The emulator's true status from `GET /state.json` beside the stream.
pub fn truth(url: &str) -> serde_json::Value {
    let addr = url
        .strip_prefix("http://")
        .unwrap()
        .split('/')
        .next()
        .unwrap();
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    write!(s, "GET /state.json HTTP/1.0\r\n\r\n").unwrap();
    let mut body = String::new();
    s.read_to_string(&mut body).unwrap();
    let json = body.split("\r\n\r\n").nth(1).unwrap();
    serde_json::from_str(json).unwrap()
}

pub fn state_of(v: &serde_json::Value) -> [f64; 12] {
    let s = v["state"].as_array().unwrap();
    std::array::from_fn(|i| s[i].as_f64().unwrap())
}

pub fn sigterm(child: &Child) {
    // SAFETY: plain kill(2) on our own child.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGTERM) }, 0);
}

fn camera_options() -> CameraOptions {
    let sim = SimConfig::default();
    CameraOptions {
        intrinsics: sim.stack.camera.intrinsics,
        intrinsics_source: "the default camera".into(),
        fallback_rate_hz: 30.0,
        pad: sim.stack.pad.clone(),
    }
}

/// `quadd --hardware` exited 0 and its `hw.json` summary in `dir` says it landed, having found
/// the marker in more than 30 frames.
fn expect_landed_on_the_marker(hw_out: &std::process::Output, dir: &TempDir) {
    assert_eq!(
        hw_out.status.code(),
        Some(0),
        "{}{}",
        String::from_utf8_lossy(&hw_out.stdout),
        String::from_utf8_lossy(&hw_out.stderr)
    );
    let h: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path("hw.json")).unwrap()).unwrap();
    assert_eq!(h["landed"], true, "{h}");
    assert!(h["marker_detections"].as_u64().unwrap() > 30, "{h}");
    crate::support::assert_summary_declared(&h, quadd_daemon::summary::Runs::HARDWARE);
    // No truth on a vehicle: the touchdown is the onboard estimate's, and nothing was drawn.
    assert_eq!(h["touchdown_source"], "estimate", "{h}");
    assert!(h["touchdown"]["error_m"].as_f64().unwrap() < 0.1, "{h}");
    assert!(h["seed"].is_null() && h["start_offset_m"].is_null(), "{h}");
    let cam = &h["camera"];
    // The stream's nominal rate and what it delivered: the emulator renders at 30 Hz.
    let measured = cam["measured_rate_hz"].as_f64().unwrap();
    assert!((measured - 30.0).abs() < 6.0, "{cam}");
}

#[test]
fn hil_quadd_hardware_lands_the_emulated_vehicle_on_the_marker_through_the_http_camera() {
    // GIVEN the emulated landing vehicle resting at a seeded offset from the pad (here 0.85 m,
    // outside the camera's view from the hover height), its synthetic camera served as MJPEG
    // over HTTP, and no position of its own (it never sends LOCAL_POSITION_NED),
    let seed = 5u64;
    let dir = TempDir::new("hil");
    let summary = dir.path("emu.json");
    let (emu, device, url) = emulator_with_camera(&[
        "--seed",
        &seed.to_string(),
        "--summary",
        summary.to_str().unwrap(),
        "--no-local-position",
    ]);
    let start = start_offset(seed, 1.0);
    let x0 = state_of(&truth(&url));
    assert_eq!([x0[0], x0[1], x0[2]], [start[0], start[1], -0.15]);
    // WHEN `quadd --hardware DEV --camera URL` flies its default scenario (landing) on the
    // vehicle's IMU, barometer and the stream alone (the same flight stack as `--sim`),
    let src = CameraSource::parse(&url).unwrap();
    assert_eq!(src, CameraSource::Stream(url.clone()));
    let hw = quadd()
        .current_dir(&dir.0)
        .args([
            "--hardware",
            &device,
            "--camera",
            &url,
            "--log",
            "hw.mcap",
            "--summary",
            "hw.json",
            "--instance",
            &instance("hil"),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let hw_out = hw.wait_with_output().unwrap();
    let before = truth(&url);
    sigterm(&emu);
    let out = emu.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(0));
    // THEN it lands and says so (exit 0), having found the marker with the camera,
    expect_landed_on_the_marker(&hw_out, &dir);
    // AND the emulator's truth agrees: on the ground after one gentle touchdown within 10 cm
    // of the pad — the summary holds the emulator's own contact record.
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    crate::support::assert_summary_declared(&s, quadd_daemon::summary::Runs::EMULATE);
    assert_eq!(s["seed"], seed);
    assert_eq!(s["start_offset_m"][0].as_f64().unwrap(), start[0]);
    let td = before["last_touchdown"].clone();
    assert_eq!(s["touchdown"]["x"], td["position_ned_m"][0]);
    assert_eq!(s["touchdown"]["speed"], td["speed_m_s"]);
    assert_eq!(s["landed"], true, "{s}");
    let (x, y) = (
        s["touchdown"]["x"].as_f64().unwrap(),
        s["touchdown"]["y"].as_f64().unwrap(),
    );
    let speed = s["touchdown"]["speed"].as_f64().unwrap();
    println!(
        "HIL landing, seed {seed}: touchdown {:.1} cm from the pad at {speed:.2} m/s",
        100.0 * x.hypot(y)
    );
    assert!(x.hypot(y) < 0.10, "touchdown ({x}, {y}) m from the pad");
    assert!(speed < 0.5, "touchdown speed {speed}");
    assert!(s["camera"]["frames"].as_u64().unwrap() > 100);
}

#[test]
fn emulate_refuses_bad_and_busy_camera_ports_with_exit_2() {
    // A port out of range or not a number: a usage error from the command line.
    for port in ["70000", "http"] {
        let out = quadd()
            .args(["emulate", "--pty", "--camera-port", port])
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{port}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("--camera-port"), "{port}: {err}");
    }
    // A port in use: refused before anything starts, naming the port.
    let busy = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = busy.local_addr().unwrap().port().to_string();
    let out = quadd()
        .args(["emulate", "--pty", "--camera-port", &port])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!("--camera-port {port}")) && err.contains("in use"),
        "{err}"
    );
    assert!(out.stdout.is_empty(), "nothing served: {:?}", out.stdout);
    // No --pty.
    let out = quadd().args(["emulate"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
}

/// Bits of a frame number, drawn as 16 vertical bands (white = 1) of a 640×480 frame.
const BANDS: i32 = 16;

fn numbered_frame(n: u64) -> Vector<u8> {
    let mut img =
        Mat::new_rows_cols_with_default(480, 640, opencv::core::CV_8UC1, Scalar::all(0.0)).unwrap();
    let w = 640 / BANDS;
    for b in 0..BANDS {
        if n >> b & 1 == 1 {
            let mut roi =
                Mat::roi_mut(&mut img, opencv::core::Rect::new(b * w, 0, w, 480)).unwrap();
            roi.set_to_def(&Scalar::all(255.0)).unwrap();
        }
    }
    let mut buf = Vector::new();
    imgcodecs::imencode_def(".jpg", &img, &mut buf).unwrap();
    buf
}

/// The number of a 640×480 gray frame (row-major bytes) drawn by [`numbered_frame`].
fn frame_number(gray: &[u8]) -> u64 {
    let w = (640 / BANDS) as usize;
    (0..BANDS as usize)
        .map(|b| u64::from(gray[240 * 640 + b * w + w / 2] > 128) << b)
        .sum()
}

/// Publish → grab latency of the MJPEG stream through OpenCV's FFmpeg backend: frames are
/// numbered in their pixels, published at 30 Hz with their publish time, and read back with
/// `open_capture` (the `--camera URL` path). Checks that every decoded frame is one that was
/// published, that numbers only increase (newest wins, nothing replayed), and prints the
/// latency quantiles (the figure depends on the machine, so it is reported, not asserted).
#[test]
fn mjpeg_stream_delivers_published_frames_in_order_through_videocapture() {
    let srv = MjpegServer::bind(0).unwrap();
    let publisher = srv.publisher();
    let times = Arc::new(Mutex::new(Vec::<u64>::new()));
    let quit = Arc::new(AtomicBool::new(false));
    let (t2, q2) = (Arc::clone(&times), Arc::clone(&quit));
    let producer = std::thread::spawn(move || {
        let t0 = monotonic_ns();
        let mut n = 0u64;
        while !q2.load(Ordering::Relaxed) && n < 60_000 {
            let release = t0 + n * 33_333_333;
            let now = monotonic_ns();
            if now < release {
                std::thread::sleep(Duration::from_nanos(release - now));
            }
            let jpeg = numbered_frame(n).to_vec();
            t2.lock().unwrap().push(monotonic_ns());
            publisher.publish(jpeg);
            n += 1;
        }
    });
    let src = CameraSource::parse(&srv.url()).unwrap();
    let i = camera_options().intrinsics;
    let mut pixels = Vec::new();
    let (mut cap, opened, _) = CaptureProcess::spawn(
        Path::new(env!("CARGO_BIN_EXE_quadd-capture")),
        src.kind_of_capture(),
        &srv.url(),
        (i.width, i.height),
        &mut pixels,
        |_| {},
    )
    .unwrap();
    assert_eq!(opened.backend, "FFMPEG");
    let mut last = None;
    let mut latency_ms = Vec::new();
    for _ in 0..150 {
        let Grab::Frame {
            grab_ns: t_grab,
            width: 640,
            height: 480,
            ..
        } = cap.grab(&mut pixels).unwrap()
        else {
            panic!("no 640x480 frame");
        };
        let n = frame_number(&pixels);
        let published = times.lock().unwrap().get(n as usize).copied();
        let tp = published.unwrap_or_else(|| panic!("frame {n} was never published"));
        if let Some(l) = last {
            assert!(n > l, "frame {n} after {l}");
        }
        last = Some(n);
        latency_ms.push((t_grab as f64 - tp as f64) * 1e-6);
    }
    quit.store(true, Ordering::Relaxed);
    producer.join().unwrap();
    // The first frames include the open's probing; the steady state is the rest.
    let mut steady = latency_ms[30..].to_vec();
    steady.sort_by(f64::total_cmp);
    let q = |p: f64| steady[((steady.len() - 1) as f64 * p).round() as usize];
    println!(
        "mjpeg publish->grab latency over {} frames ({}={}): median {:.1} ms, p90 {:.1} ms, max \
         {:.1} ms",
        steady.len(),
        quadd_daemon::camera::FFMPEG_OPTIONS_ENV,
        std::env::var(quadd_daemon::camera::FFMPEG_OPTIONS_ENV).unwrap_or_default(),
        q(0.5),
        q(0.9),
        q(1.0)
    );
}

/// A vehicle, camera and pad described only by docs/vehicle.md: the heavier X frame, a camera
/// 10 cm ahead turned 90° about its optical axis with its own intrinsics, a DICT_5X5_100 pad
/// whose small marker sits at the camera's spot at touchdown.
const USER_VEHICLE_TOML: &str = "[vehicle]\nm = 1.4\nl = 0.22\njx = 0.015\njy = 0.016\n\
    jz = 0.028\nb = 5.5e-7\nd = 1.1e-8\nrotor_speed_min_rad_s = 900.0\n\
    rotor_speed_max_rad_s = 3300.0\nmotor_time_constant_s = 0.03\nframe = \"x\"\n\n\
    [camera]\nfx_px = 600.0\nfy_px = 600.0\ndistortion = [-0.1, 0.0, 0.0, 0.0, 0.0]\n\
    mount_position_m = [0.1, 0.0, 0.05]\nmount_rpy_rad = [0.0, 0.0, 1.5707963267948966]\n\n\
    [pad]\ndictionary = \"DICT_5X5_100\"\n\n[[pad.markers]]\nid = 42\nsize_m = 0.3\n\
    north_m = 0.0\neast_m = 0.3\n\n[[pad.markers]]\nid = 7\nsize_m = 0.08\nnorth_m = 0.1\n\
    east_m = 0.0\n";

#[test]
fn hil_the_users_vehicle_camera_and_pad_land_through_the_emulator() {
    // GIVEN one TOML file describing the vehicle, the camera and the pad, given to the emulator
    // (its plant, mixer, rendered camera and pad) and to `quadd --hardware` (its design,
    // detector, pose stage and torque scaling),
    let dir = TempDir::new("hiluser");
    let cfg = dir.path("mine.toml");
    std::fs::write(&cfg, USER_VEHICLE_TOML).unwrap();
    let summary = dir.path("emu.json");
    let (emu, device, url) = emulator_with_camera(&[
        "--seed",
        "9",
        "--config",
        cfg.to_str().unwrap(),
        "--summary",
        summary.to_str().unwrap(),
        "--no-local-position",
    ]);
    // WHEN `quadd --hardware` flies its landing through the pty and the MJPEG stream,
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
            &instance("hiluser"),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let hw_out = hw.wait_with_output().unwrap();
    sigterm(&emu);
    let out = emu.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(0));
    // THEN it lands on the configured pad (its markers found: ids 42 and 7 of DICT_5X5_100),
    expect_landed_on_the_marker(&hw_out, &dir);
    // AND the emulator's truth agrees: one gentle touchdown within 10 cm of the pad.
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    assert_eq!(s["landed"], true, "{s}");
    let (x, y) = (
        s["touchdown"]["x"].as_f64().unwrap(),
        s["touchdown"]["y"].as_f64().unwrap(),
    );
    println!(
        "HIL landing of the user's vehicle: touchdown {:.1} cm from the pad",
        100.0 * x.hypot(y)
    );
    assert!(x.hypot(y) < 0.10, "touchdown ({x}, {y}) m from the pad");
}

#[test]
fn emulate_checks_the_summary_path_at_start_up() {
    // GIVEN a --summary in a folder that does not exist, and one that is the --config
    let dir = TempDir::new("emulate-summary");
    let cfg = "[sim]\nseed = 3\n";
    std::fs::write(dir.path("cfg.toml"), cfg).unwrap();
    for (args, needles) in [
        (
            vec!["emulate", "--pty", "--summary", "/nonexistent/x.json"],
            vec!["--summary", "/nonexistent/x.json", "/nonexistent"],
        ),
        (
            vec![
                "emulate",
                "--pty",
                "--config",
                "cfg.toml",
                "--summary",
                "./cfg.toml",
            ],
            vec!["--summary", "./cfg.toml", "same file"],
        ),
    ] {
        // WHEN the emulator starts
        let out = run_in_within(&dir.0, &args, 20);
        // THEN it is refused at once (exit 2, naming --summary), before serving anything
        expect_refused(&out, &needles);
        assert!(
            out.stdout.is_empty(),
            "{}",
            String::from_utf8_lossy(&out.stdout)
        );
        assert_eq!(std::fs::read_to_string(dir.path("cfg.toml")).unwrap(), cfg);
    }
}
