//! `quadd emulate --pty --camera-port PORT`: the HIL emulator's MJPEG camera stream, decoded by
//! OpenCV's VideoCapture as an IP camera's would be, shows the pad where the emulator's truth
//! says; `--summary` holds the true touchdown of a vehicle `quadd --hardware` flew and landed;
//! bad ports are refused. Plus the stream's latency through FFmpeg, measured on frames that
//! carry their own number.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{TcpListener, TcpStream};
use std::process::{Child, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use opencv::core::{Mat, MatTraitConst, Scalar, Vector};
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc};
use quadd_daemon::camera::{Camera, CameraOptions, CameraSource, open_capture};
use quadd_daemon::clock::monotonic_ns;
use quadd_daemon::emulate::MjpegServer;
use quadd_dynamics::kinematics::rotation_matrix;
use quadd_sim::profile::SimConfig;
use quadd_sim::scenario::start_offset;
use quadd_vision::detect::MarkerDetector;

use crate::hardware::sigint;
use crate::support::{TempDir, instance, quadd};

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

fn wait_for(timeout: Duration, mut f: impl FnMut() -> bool) -> bool {
    let end = Instant::now() + timeout;
    while Instant::now() < end {
        if f() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    false
}

fn camera_options() -> CameraOptions {
    let sim = SimConfig::default();
    CameraOptions {
        intrinsics: sim.stack.camera.intrinsics,
        calibration_file: String::new(),
        marker_id: 0,
        marker_size_m: 0.32,
        fallback_rate_hz: 30.0,
    }
}

fn gray(frame: &Mat) -> Mat {
    let mut g = Mat::default();
    if frame.channels() == 1 {
        frame.copy_to(&mut g).unwrap();
    } else {
        imgproc::cvt_color_def(frame, &mut g, imgproc::COLOR_BGR2GRAY).unwrap();
    }
    g
}

#[test]
fn hil_camera_stream_shows_the_pad_where_the_truth_says_and_the_summary_holds_the_true_touchdown() {
    // GIVEN the emulated landing vehicle, seeded so that it starts within 0.4 m of the pad
    // (the pad stays in view from the hover height above the start) ...
    let seed = (1..1000u64)
        .find(|&s| {
            let o = start_offset(s, 1.0);
            o[0].hypot(o[1]) < 0.4 && o[0].hypot(o[1]) > 0.1
        })
        .unwrap();
    let dir = TempDir::new("hil");
    let summary = dir.path("emu.json");
    let seed_arg = seed.to_string();
    let (emu, device, url) =
        emulator_with_camera(&["--seed", &seed_arg, "--summary", summary.to_str().unwrap()]);
    let start = start_offset(seed, 1.0);
    let t0 = truth(&url);
    let x0 = state_of(&t0);
    // ... resting on its gear at the seeded offset from the pad
    assert_eq!([x0[0], x0[1], x0[2]], [start[0], start[1], -0.15]);
    assert_eq!(t0["on_ground"], true);
    // WHEN quadd --hardware flies it up to the hover 1.5 m above the start
    let hw = quadd()
        .current_dir(&dir.0)
        .args([
            "--hardware",
            &device,
            "--log",
            "hw.mcap",
            "--instance",
            &instance("hil"),
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let hovering = wait_for(Duration::from_secs(45), || {
        let x = state_of(&truth(&url));
        (x[2] + 1.65).abs() < 0.1 && x[3].hypot(x[4]).hypot(x[5]) < 0.1
    });
    assert!(hovering, "no hover: {}", truth(&url));
    // THEN the camera URL opens in OpenCV's VideoCapture (FFmpeg, as an IP camera) and the
    // decoded frames show the marker where the truth puts it: marker = vehicle + the
    // detector's vehicle-to-marker offset, and the pad's marker 0 is 0.30 m north of the
    // landing point (the origin).
    let src = CameraSource::parse(&url).unwrap();
    assert_eq!(src, CameraSource::Stream(url.clone()));
    let mut cap = open_capture(&src, &camera_options()).unwrap();
    let sim = SimConfig::default();
    let mut detector =
        MarkerDetector::new(&sim.stack.camera, &sim.stack.pad, sim.stack.detector).unwrap();
    let mut frame = Mat::default();
    let mut errors = Vec::new();
    let mut frames = 0;
    while errors.len() < 10 && frames < 150 {
        assert!(cap.read(&mut frame).unwrap(), "no frame");
        frames += 1;
        let x = state_of(&truth(&url));
        let g = gray(&frame);
        assert_eq!((g.cols(), g.rows()), (640, 480));
        let r_nb = rotation_matrix(x[6], x[7], x[8]);
        let det = detector.detect(&g, Some(&r_nb), None).unwrap();
        let Some(m) = det.markers.iter().find(|m| m.id == 0) else {
            continue;
        };
        let rel = m.position_ned_m(&r_nb);
        let expected = sim
            .stack
            .pad
            .marker_center_ned(sim.stack.pad.marker(0).unwrap());
        let marker = [x[0] + rel.x, x[1] + rel.y, x[2] + rel.z];
        errors.push(
            (marker[0] - expected.x)
                .hypot(marker[1] - expected.y)
                .hypot(marker[2] - expected.z),
        );
    }
    assert!(
        errors.len() >= 10,
        "marker 0 seen in {} of {frames} frames",
        errors.len()
    );
    errors.sort_by(f64::total_cmp);
    let median = errors[errors.len() / 2];
    assert!(median < 0.04, "marker error vs truth {errors:?}");
    println!(
        "marker 0 from the stream vs truth: median error {:.1} mm over {} frames",
        median * 1e3,
        errors.len()
    );
    drop(cap);
    // ... and the `--camera URL` capture thread (grab, decode, gray, detect) finds it in most
    // frames; its grab-to-result time is reported.
    let mut camera = Camera::open(&src, &camera_options()).unwrap();
    assert_eq!(camera.info().backend, "FFMPEG");
    assert_eq!((camera.info().width, camera.info().height), (640, 480));
    camera.start(monotonic_ns());
    std::thread::sleep(Duration::from_secs(3));
    let cs = camera.finish();
    assert!(cs.frames >= 30, "{} frames in 3 s", cs.frames);
    assert!(
        2 * cs.with_marker >= cs.frames,
        "{} of {}",
        cs.with_marker,
        cs.frames
    );
    println!(
        "--camera {url}: {} frames, {} with the marker; grab-to-result median {:.2} ms, p90 \
         {:.2} ms (detect median {:.2} ms)",
        cs.frames,
        cs.with_marker,
        cs.process_us.quantile(0.5) * 1e-3,
        cs.process_us.quantile(0.9) * 1e-3,
        cs.detect_us.quantile(0.5) * 1e-3,
    );
    // WHEN quadd --hardware is stopped (Ctrl-C: descend, disarm on the ground)
    sigint(&hw);
    let hw_out = hw.wait_with_output().unwrap();
    assert_eq!(
        hw_out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&hw_out.stderr)
    );
    let before = truth(&url);
    // ... and then the emulator (SIGTERM)
    sigterm(&emu);
    let out = emu.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(0));
    // THEN the summary holds the true touchdown (the emulator's own record) relative to the
    // pad, the seed and its start offset, and the vehicle counts as landed
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    assert_eq!(s["seed"], seed);
    assert_eq!(s["start_offset_m"][0].as_f64().unwrap(), start[0]);
    assert_eq!(s["start_offset_m"][1].as_f64().unwrap(), start[1]);
    let td = before["last_touchdown"].clone();
    assert_eq!(s["touchdown"]["x"], td["position_ned_m"][0]);
    assert_eq!(s["touchdown"]["y"], td["position_ned_m"][1]);
    assert_eq!(s["touchdown"]["speed"], td["speed_m_s"]);
    // The landing rule on the truth: on the ground after a touchdown under 1 m/s (today's
    // --hardware Ctrl-C descent touches down at 0.5–1 m/s, so the rule is checked, not the
    // verdict).
    assert_eq!(s["on_ground"], true, "{s}");
    assert!(s["touchdowns"].as_u64().unwrap() >= 1, "{s}");
    // ... where the vehicle now rests (the contact record agrees with the final true state),
    // touched down by a descent (not resting from the start)
    let (x, y) = (
        s["touchdown"]["x"].as_f64().unwrap(),
        s["touchdown"]["y"].as_f64().unwrap(),
    );
    let fin = &s["final_state"];
    assert!(
        (x - fin["x"].as_f64().unwrap()).hypot(y - fin["y"].as_f64().unwrap()) < 0.02,
        "touchdown ({x}, {y}) vs final {fin}"
    );
    assert!((fin["z"].as_f64().unwrap() + 0.15).abs() < 1e-6, "{fin}");
    let speed = s["touchdown"]["speed"].as_f64().unwrap();
    assert!((0.2..1.5).contains(&speed), "touchdown speed {speed}");
    assert_eq!(s["landed"], speed < 1.0, "{s}");
    assert!(s["camera"]["frames"].as_u64().unwrap() > 30);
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

fn frame_number(gray: &Mat) -> u64 {
    let w = 640 / BANDS;
    (0..BANDS)
        .map(|b| {
            let v = *gray.at_2d::<u8>(240, b * w + w / 2).unwrap();
            u64::from(v > 128) << b
        })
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
    let mut cap = open_capture(&src, &camera_options()).unwrap();
    let mut frame = Mat::default();
    let mut last = None;
    let mut latency_ms = Vec::new();
    for _ in 0..150 {
        assert!(cap.grab().unwrap());
        let t_grab = monotonic_ns();
        assert!(cap.retrieve_def(&mut frame).unwrap());
        let n = frame_number(&gray(&frame));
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
