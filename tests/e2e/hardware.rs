//! `quadd --hardware` on the flight stack, over real pseudo-terminals: a vehicle that sends
//! only heartbeats is refused at pre-arm (and a SIGINT during the checks stops quadd at
//! once); against the link crate's emulator (which also streams LOCAL_POSITION_NED and
//! ATTITUDE, never fed to the stack) the hover takes off and climbs on the onboard estimator,
//! the first SIGINT lands in place, the second disarms at once; killing the vehicle triggers
//! the link-lost failsafe (exit 1). A flight with `--gcs` writes its `.tlog` (read back by
//! pymavlink and `quadd convert`) and streams to a pymavlink ground station, vehicle frames
//! forwarded.

use std::io::{BufRead, BufReader, Read};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::process::{Child, Output, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use quadd_link::dialect::HEARTBEAT_DATA;
use quadd_link::{Decoder, Emulator, EmulatorConfig, Encoder, MavMessage};

use crate::support::{TempDir, instance, json_of, quadd, read_mcap, state_of};

/// Starts `quadd emulate --pty`; returns the process and the pty path it serves on.
pub fn emulator() -> (Child, String) {
    let mut child = quadd()
        .args(["emulate", "--pty"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.as_mut().unwrap())
        .read_line(&mut line)
        .unwrap();
    let path = line.trim().to_string();
    assert!(path.starts_with("/dev/"), "{path}");
    (child, path)
}

/// Sends SIGINT to `child`.
pub fn sigint(child: &Child) {
    // SAFETY: plain kill(2) on our own child.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGINT) }, 0);
}

/// Waits for `child` for at most `limit`; kills it and fails if it is still running.
pub fn wait_with_limit(mut child: Child, limit: Duration) -> (Output, Duration) {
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
        std::thread::sleep(Duration::from_millis(20));
    }
    (child.wait_with_output().unwrap(), t0.elapsed())
}

fn text(out: &Output) -> String {
    format!(
        "stdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

/// A vehicle that only sends HEARTBEAT (1 Hz, like an autopilot's) on a pty it owns, and
/// records the message ids it receives.
struct HeartbeatOnlyVehicle {
    path: String,
    stop: Arc<AtomicBool>,
    received: Arc<Mutex<Vec<MavMessage>>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl HeartbeatOnlyVehicle {
    fn start() -> Self {
        // SAFETY: plain pty syscalls; the fd is owned by the OwnedFd below.
        let (master, path) = unsafe {
            let fd = libc::posix_openpt(libc::O_RDWR | libc::O_NOCTTY | libc::O_NONBLOCK);
            assert!(fd >= 0);
            assert_eq!(libc::grantpt(fd), 0);
            assert_eq!(libc::unlockpt(fd), 0);
            let mut buf = [0 as libc::c_char; 128];
            assert_eq!(libc::ptsname_r(fd, buf.as_mut_ptr(), buf.len()), 0);
            let path = std::ffi::CStr::from_ptr(buf.as_ptr())
                .to_string_lossy()
                .into_owned();
            (OwnedFd::from_raw_fd(fd), path)
        };
        let stop = Arc::new(AtomicBool::new(false));
        let received = Arc::new(Mutex::new(Vec::new()));
        let (s, r) = (Arc::clone(&stop), Arc::clone(&received));
        let thread = std::thread::spawn(move || {
            let mut enc = Encoder::new(1, 1, None);
            let mut dec = Decoder::default();
            let mut file = std::fs::File::from(master);
            let mut next_hb = Instant::now();
            let mut buf = [0u8; 512];
            while !s.load(Ordering::Relaxed) {
                if Instant::now() >= next_hb {
                    next_hb += Duration::from_secs(1);
                    let bytes = enc.encode(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
                    // SAFETY: write(2) of a valid buffer on our own fd.
                    let _ = unsafe {
                        libc::write(file.as_raw_fd(), bytes.as_ptr().cast(), bytes.len())
                    };
                }
                if let Ok(n) = file.read(&mut buf) {
                    dec.push(&buf[..n]);
                    while let Some(f) = dec.next_frame() {
                        r.lock().unwrap().push(f.message);
                    }
                }
                std::thread::sleep(Duration::from_millis(5));
            }
        });
        Self {
            path,
            stop,
            received,
            thread: Some(thread),
        }
    }
}

impl Drop for HeartbeatOnlyVehicle {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Whether the vehicle received an ARM (COMMAND_LONG MAV_CMD_COMPONENT_ARM_DISARM).
fn got_command(v: &HeartbeatOnlyVehicle) -> bool {
    v.received.lock().unwrap().iter().any(|m| {
        matches!(m, MavMessage::COMMAND_LONG(c)
            if c.command == quadd_link::dialect::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM)
    })
}

#[test]
fn a_vehicle_that_sends_only_heartbeats_is_refused_at_pre_arm_and_sigint_stops_the_wait() {
    // GIVEN a vehicle that sends HEARTBEAT and nothing else
    let vehicle = HeartbeatOnlyVehicle::start();
    let dir = TempDir::new("hw-hb");
    let hw = |tag: &str| {
        quadd()
            .current_dir(&dir.0)
            .args([
                "--hardware",
                &vehicle.path,
                "--scenario",
                "hover",
                "--log",
                &format!("{tag}.mcap"),
                "--instance",
                &instance(tag),
                "--summary",
                &format!("{tag}.json"),
            ])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    // WHEN quadd is asked to fly it
    let (out, took) = wait_with_limit(hw("hb"), Duration::from_secs(40));
    // THEN the pre-arm checks refuse it, naming the missing IMU and barometer, exit 1, after
    // the rate requests it does not answer (2 × 1.5 s), the checks' 5 s and the last window ...
    let t = text(&out);
    assert_eq!(out.status.code(), Some(1), "{t}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("pre-arm checks failed")
            && err.contains("IMU telemetry")
            && err.contains("no barometer in the telemetry")
            && err.contains("not armed"),
        "{t}"
    );
    assert!(took < Duration::from_secs(25), "{took:?}");
    // ... and still writes its summary: nothing flown, the reason, each failed check, with
    // exactly the keys docs/summary.md declares for a run that did not fly.
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path("hb.json")).unwrap()).unwrap();
    assert_eq!(s["stop"], "prearm_failed", "{s}");
    // The log says so too: its report states the run was not flown, and why.
    let out = crate::support::run_in(&dir.0, &["report", "hb.mcap", "-o", "hb.html"]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let page = std::fs::read_to_string(dir.path("hb.html")).unwrap();
    assert!(
        page.contains("not flown: prearm_failed (exit 1): pre-arm checks failed"),
        "the report does not say the pre-arm checks failed"
    );
    assert_eq!(s["landed"], false);
    assert!(
        s["reason"]
            .as_str()
            .unwrap()
            .contains("pre-arm checks failed"),
        "{s}"
    );
    let failures = s["prearm_failures"].as_array().unwrap();
    assert!(
        failures
            .iter()
            .any(|f| f.as_str().unwrap().contains("no barometer")),
        "{s}"
    );
    crate::support::assert_summary_declared(&s, quadd_daemon::summary::Runs::NOT_FLOWN);
    // ... and never sends ARM (COMMAND_LONG).
    assert!(!got_command(&vehicle), "ARM was sent");
    // (the host's own heartbeats did arrive: the vehicle side really was listening)
    assert!(
        vehicle
            .received
            .lock()
            .unwrap()
            .iter()
            .any(|m| matches!(m, MavMessage::HEARTBEAT(_)))
    );
    // WHEN a SIGINT arrives during the pre-arm wait
    let child = hw("hb-int");
    std::thread::sleep(Duration::from_millis(2500));
    sigint(&child);
    let t_sig = Instant::now();
    let (out, _) = wait_with_limit(child, Duration::from_secs(10));
    // THEN quadd stops at once (the waits poll every 5-10 ms; 1 s covers a loaded machine),
    // exit 1, saying the vehicle was not armed.
    let stopped_in = t_sig.elapsed();
    let t = text(&out);
    assert_eq!(out.status.code(), Some(1), "{t}");
    assert!(stopped_in < Duration::from_secs(1), "{stopped_in:?}\n{t}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("stopped by signal 2 before arming") && err.contains("not armed"),
        "{t}"
    );
    assert!(!got_command(&vehicle));
    // ... and writes the summary it was asked for: not flown, stopped by the signal.
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path("hb-int.json")).unwrap()).unwrap();
    assert_eq!(s["stop"], "signal", "{s}");
    assert_eq!(s["armed"], false, "{s}");
    crate::support::assert_summary_declared(&s, quadd_daemon::summary::Runs::NOT_FLOWN);
}

/// The emulator's true altitude above its start [m], sampled every 10 ms with the wall time.
struct TruthLog {
    samples: Arc<Mutex<Vec<(Instant, f64)>>>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl TruthLog {
    fn start(emu: &Arc<Emulator>) -> Self {
        let samples = Arc::new(Mutex::new(Vec::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let (s, q, e) = (Arc::clone(&samples), Arc::clone(&stop), Arc::clone(emu));
        let thread = std::thread::spawn(move || {
            let z0 = e.status().state[2];
            while !q.load(Ordering::Relaxed) {
                let z = e.status().state[2];
                s.lock().unwrap().push((Instant::now(), z0 - z));
                std::thread::sleep(Duration::from_millis(10));
            }
        });
        Self {
            samples,
            stop,
            thread: Some(thread),
        }
    }

    fn latest(&self) -> f64 {
        self.samples.lock().unwrap().last().map_or(0.0, |s| s.1)
    }

    /// The sample nearest `at`.
    fn at(&self, at: Instant) -> f64 {
        let s = self.samples.lock().unwrap();
        s.iter()
            .min_by_key(|(t, _)| if *t > at { *t - at } else { at - *t })
            .unwrap()
            .1
    }

    fn wait_for(&self, altitude_m: f64, limit: Duration) {
        let t0 = Instant::now();
        while self.latest() < altitude_m {
            assert!(
                t0.elapsed() < limit,
                "the vehicle did not reach {altitude_m} m within {limit:?}"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

impl Drop for TruthLog {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Starts `quadd --hardware DEVICE --scenario hover`. The emulator and quadd share this
/// machine's two loaded cores (a real autopilot has its own CPU): a starved emulator thread
/// leaves gaps in its IMU stream longer than the default 0.1 s stale-IMU limit, so the test
/// allows 0.5 s (`failsafe.imu_timeout_s`).
fn spawn_hover(dir: &TempDir, device: &str, tag: &str) -> Child {
    spawn_hover_with(dir, device, tag, &[])
}

/// [`spawn_hover`] with more arguments.
fn spawn_hover_with(dir: &TempDir, device: &str, tag: &str, extra: &[&str]) -> Child {
    std::fs::write(dir.path("c.toml"), "[failsafe]\nimu_timeout_s = 0.5\n").unwrap();
    quadd()
        .current_dir(&dir.0)
        .args(extra)
        .args([
            "--hardware",
            device,
            "--config",
            "c.toml",
            "--scenario",
            "hover",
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

fn phase_events(
    log: &std::collections::BTreeMap<String, Vec<crate::support::Msg>>,
) -> Vec<(f64, u64)> {
    json_of(log, "/events")
        .iter()
        .filter(|e| e["kind"] == "mission_phase")
        .map(|e| {
            (
                e["t"].as_f64().unwrap(),
                e["value"].as_f64().unwrap() as u64,
            )
        })
        .collect()
}

#[test]
fn hardware_hover_climbs_on_the_onboard_estimator_and_the_first_sigint_lands_the_second_disarms() {
    // GIVEN the emulated vehicle on a pty (in this process, so the test reads its truth)
    let emu = Arc::new(Emulator::spawn_pty(EmulatorConfig::default()).unwrap());
    let device = emu.device_path().unwrap().display().to_string();
    let truth = TruthLog::start(&emu);
    let dir = TempDir::new("hw-hover");
    // WHEN quadd flies the hover and the vehicle has climbed to 1 m
    let hw = spawn_hover(&dir, &device, "hwhover");
    truth.wait_for(1.0, Duration::from_secs(40));
    sigint(&hw);
    let t_land = Instant::now();
    let h_land = truth.at(t_land);
    // ... and, 6 s after the first SIGINT, a second one
    std::thread::sleep(Duration::from_secs(6));
    let h_late = truth.latest();
    sigint(&hw);
    let (out, _) = wait_with_limit(hw, Duration::from_secs(10));
    let t = text(&out);
    // THEN the second signal stopped it in the air (exit 1) after the land request ...
    assert_eq!(out.status.code(), Some(1), "{t}");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path("s.json")).unwrap()).unwrap();
    assert_eq!(s["land_requested"], true, "{t}");
    crate::support::assert_summary_declared(&s, quadd_daemon::summary::Runs::HARDWARE);
    assert_eq!(s["mission_met"], false);
    assert_eq!(s["final_phase"], "land_in_place", "{s}");
    assert_eq!(s["telemetry"]["imu_source"], "HIGHRES_IMU (id 0)");
    assert_eq!(s["telemetry"]["barometer_source"], "SCALED_PRESSURE");
    // ... the vehicle, commanded to disarm, is disarmed, and the truth descended after the
    // first signal: at the final descent rate (0.15 m/s) the setpoint falls 0.9 m in 6 s
    // from where it led the climb; 0.2 m is a margin for the catch-up of the climb.
    std::thread::sleep(Duration::from_millis(500));
    assert!(!emu.status().armed, "not disarmed");
    assert!(h_late < h_land - 0.2, "{h_land} -> {h_late}");
    // ... the log: armed, take-off, climb, the stop request and land_in_place at once.
    let log = read_mcap(&dir.path("hw.mcap"));
    let events = json_of(&log, "/events");
    assert!(
        events
            .iter()
            .any(|e| e["kind"] == "armed" && e["value"] == 1.0)
    );
    let stops: Vec<f64> = events
        .iter()
        .filter(|e| e["kind"] == "stop_requested")
        .map(|e| e["t"].as_f64().unwrap())
        .collect();
    assert_eq!(stops.len(), 2, "{events:?}");
    let phases = phase_events(&log);
    let names: Vec<u64> = phases.iter().map(|p| p.1).collect();
    // takeoff 2, climb 3, land_in_place 11 (quadd_controller::mission::Phase::ALL)
    assert!(names.starts_with(&[2, 3]), "{phases:?}");
    let landing = phases.iter().find(|p| p.1 == 11).expect("land_in_place");
    assert!(
        (landing.0 - stops[0]).abs() < 0.011,
        "{landing:?} vs {stops:?}"
    );
    assert!(phases.iter().all(|p| p.0 <= landing.0 || p.1 == 11));
    // ... every tick commanded, the IMU fed when it arrived (the emulator's 50 Hz)
    let cmds = json_of(&log, "/control/command");
    let ticks = json_of(&log, "/loop/timing").len();
    assert_eq!(cmds.len(), ticks);
    let imu = json_of(&log, "/imu").len() as f64 / ticks as f64;
    assert!((0.15..=0.3).contains(&imu), "IMU on {imu} of the ticks");
    assert!(!log.contains_key("/truth/state"));
    // ... and the onboard estimate climbed with the truth: at the first signal the climb
    // above the start agrees within 0.3 m (barometer noise 5 cm quantized to 10 cm, filtered;
    // the 10 ms truth sampling and the link's latency at 0.8 m/s: < 5 cm; the rest is margin
    // for a loaded machine), and it came down afterwards.
    let states: Vec<(f64, [f64; 12])> = json_of(&log, "/estimate/state")
        .iter()
        .map(|v| (v["t"].as_f64().unwrap(), state_of(v)))
        .collect();
    let h0 = -states[0].1[2];
    let h_est = |t: f64| {
        -states
            .iter()
            .min_by(|a, b| (a.0 - t).abs().total_cmp(&(b.0 - t).abs()))
            .unwrap()
            .1[2]
            - h0
    };
    let peak = states.iter().map(|s| -s.1[2] - h0).fold(f64::MIN, f64::max);
    assert!(peak > 0.5, "estimate peak {peak}");
    let at_signal = h_est(stops[0]);
    assert!(
        (at_signal - h_land).abs() < 0.3,
        "estimate {at_signal} m vs truth {h_land} m above the start"
    );
    let h_est_late = h_est(stops[1]);
    assert!(
        (h_est_late - h_late).abs() < 0.3 && h_est_late < peak - 0.2,
        "estimate {h_est_late} m vs truth {h_late} m, peak {peak}"
    );
    drop(truth);
    let Ok(e) = Arc::try_unwrap(emu) else {
        panic!("emulator still shared")
    };
    e.stop();
}

#[test]
fn hardware_mode_fails_safe_when_the_link_is_lost() {
    // GIVEN quadd flying the emulated vehicle's hover
    let emu = Arc::new(Emulator::spawn_pty(EmulatorConfig::default()).unwrap());
    let device = emu.device_path().unwrap().display().to_string();
    let truth = TruthLog::start(&emu);
    let dir = TempDir::new("hw-lost");
    let hw = spawn_hover(&dir, &device, "hwlost");
    truth.wait_for(0.5, Duration::from_secs(40));
    // WHEN the vehicle goes away
    drop(truth);
    let Ok(e) = Arc::try_unwrap(emu) else {
        panic!("emulator still shared")
    };
    e.stop();
    // THEN quadd reports the link-lost failsafe and exits 1, with a finished log
    let (out, _) = wait_with_limit(hw, Duration::from_secs(15));
    let t = text(&out);
    assert_eq!(out.status.code(), Some(1), "{t}");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path("s.json")).unwrap()).unwrap();
    assert_eq!(s["stop"], "failsafe_link_lost", "{t}");
    // ... says so on stderr, naming what flies the vehicle now, and in the summary.
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("lost") && err.contains("command timeout") || err.contains("own failsafe"),
        "{t}"
    );
    assert!(s["autopilot"]["failsafe"].as_str().is_some(), "{s}");
    let log = read_mcap(&dir.path("hw.mcap"));
    let events = json_of(&log, "/events");
    assert!(events.iter().any(|e| e["kind"] == "failsafe_link_lost"));
    let states = json_of(&log, "/estimate/state");
    assert!(
        states.iter().map(state_of).any(|x| -x[2] > 0.5),
        "climbed on the estimate"
    );
}

/// Reads a `.tlog` with pymavlink: counts per `TYPE/sysid/compid`, bad data, and the range of
/// the record timestamps [s since the UNIX epoch].
const TLOG_READ: &str = r#"
import json, os, sys, collections
os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil
c = mavutil.mavlink_connection(sys.argv[1], dialect="ardupilotmega")
n = collections.Counter()
t = []
while True:
    m = c.recv_match()
    if m is None:
        break
    if m.get_type() == "BAD_DATA":
        n["BAD_DATA"] += 1
        continue
    n["%s/%d/%d" % (m.get_type(), m.get_srcSystem(), m.get_srcComponent())] += 1
    t.append(m._timestamp)
print(json.dumps({"counts": n, "t_min": min(t), "t_max": max(t)}))
"#;

fn unix_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_secs_f64()
}

/// Sum of the counts whose `TYPE/sysid/compid` key satisfies `pred`.
fn sum_where(counts: &serde_json::Value, pred: impl Fn(&str) -> bool) -> u64 {
    counts
        .as_object()
        .unwrap()
        .iter()
        .filter(|(k, _)| pred(k))
        .map(|(_, v)| v.as_u64().unwrap())
        .sum()
}

#[test]
fn a_hardware_flight_writes_its_tlog_both_ways_and_streams_to_a_ground_station() {
    // GIVEN a pymavlink ground station on 127.0.0.1 and the emulated vehicle on a pty
    let Some((mut station, mut station_out, port)) = crate::gcs::listener() else {
        return;
    };
    let emu = Arc::new(Emulator::spawn_pty(EmulatorConfig::default()).unwrap());
    let device = emu.device_path().unwrap().display().to_string();
    let truth = TruthLog::start(&emu);
    let dir = TempDir::new("hw-taps");
    // WHEN quadd flies the hover with --gcs and --log, and is stopped by two signals once
    // it has climbed 0.5 m
    let t0 = unix_s();
    let gcs = format!("udp:127.0.0.1:{port}");
    let hw = spawn_hover_with(&dir, &device, "hwtaps", &["--gcs", &gcs]);
    truth.wait_for(0.5, Duration::from_secs(40));
    sigint(&hw);
    std::thread::sleep(Duration::from_secs(1));
    sigint(&hw);
    let (out, _) = wait_with_limit(hw, Duration::from_secs(10));
    let t1 = unix_s();
    let t = text(&out);
    assert_eq!(out.status.code(), Some(1), "{t}");
    drop(truth);
    let Ok(e) = Arc::try_unwrap(emu) else {
        panic!("emulator still shared")
    };
    e.stop();
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path("s.json")).unwrap()).unwrap();
    let log = read_mcap(&dir.path("hw.mcap"));
    let ticks = json_of(&log, "/loop/timing").len() as u64;
    let imu_used = json_of(&log, "/imu").len() as u64;

    // THEN the .tlog beside the log holds both directions, as pymavlink reads it: exactly the
    // frames the summary counts, ours (component 191) sent and the vehicle's received,
    let tl = &s["tlog"];
    assert_eq!(tl["path"], "hw.tlog", "{s}");
    assert!(tl["error"].is_null(), "{s}");
    let py = crate::support::python();
    let read = std::process::Command::new(&py)
        .args(["-c", TLOG_READ])
        .arg(dir.path("hw.tlog"))
        .output()
        .unwrap();
    crate::support::expect_code(&read, 0);
    let v: serde_json::Value = serde_json::from_slice(&read.stdout).unwrap();
    let c = &v["counts"];
    assert!(c.get("BAD_DATA").is_none(), "{v}");
    let n = |k: &str| c.get(k).and_then(serde_json::Value::as_u64).unwrap_or(0);
    let ours = sum_where(c, |k| k.ends_with("/1/191"));
    let theirs = sum_where(c, |k| k.ends_with("/1/1"));
    assert_eq!(ours, tl["frames_tx"].as_u64().unwrap(), "{v} {s}");
    assert_eq!(theirs, tl["frames_rx"].as_u64().unwrap(), "{v} {s}");
    assert_eq!(ours + theirs, sum_where(c, |_| true), "{v}");
    // ... heartbeats both ways, ARM (answered) and the forced disarm of the second signal, a
    // setpoint on most ticks (never more than one per tick, plus the idle one of
    // the forced disarm), and every IMU sample the stack used (it takes the newest of those
    // received, so it used no more than arrived),
    assert!(n("HEARTBEAT/1/191") >= 1 && n("HEARTBEAT/1/1") >= 1, "{v}");
    assert!(
        n("COMMAND_LONG/1/191") >= 2 && n("COMMAND_ACK/1/1") >= 1,
        "{v}"
    );
    let setpoints = n("SET_ACTUATOR_CONTROL_TARGET/1/191");
    assert!(
        setpoints <= ticks + 1 && 2 * setpoints >= ticks,
        "{setpoints} setpoints in {ticks} ticks"
    );
    assert!(
        imu_used > 0 && n("HIGHRES_IMU/1/1") >= imu_used,
        "{v}: {imu_used} used"
    );
    assert!(
        n("SCALED_PRESSURE/1/1") > 0 && n("TIMESYNC/1/191") > 0,
        "{v}"
    );
    // ... stamped with the wall clock of the run,
    let (a, b) = (v["t_min"].as_f64().unwrap(), v["t_max"].as_f64().unwrap());
    assert!(
        t0 - 1.0 <= a && a <= b && b <= t1 + 1.0,
        "{a}..{b} outside {t0}..{t1}"
    );
    // ... and `quadd convert` reads every record of it without a corrupt byte.
    let conv = crate::support::run_in(&dir.0, &["convert", "hw.tlog", "-o", "tlog.mcap"]);
    crate::support::expect_code(&conv, 0);
    let stdout = String::from_utf8_lossy(&conv.stdout);
    assert!(stdout.contains("corrupt         0 bytes"), "{stdout}");
    assert!(
        stdout.contains(&format!("{} records", ours + theirs)),
        "{stdout}"
    );

    // AND the ground station saw the vehicle: our heartbeat as an onboard controller of its
    // system, the onboard estimate, and the vehicle's own frames forwarded unchanged,
    let mut json = String::new();
    station_out.read_line(&mut json).unwrap();
    assert!(station.wait().unwrap().success());
    let g: serde_json::Value = serde_json::from_str(&json).unwrap();
    let by = &g["by_src"];
    assert!(g["counts"].get("BAD_DATA").is_none(), "{g}");
    let got = |k: &str| by.get(k).and_then(serde_json::Value::as_u64).unwrap_or(0);
    assert_eq!(g["sample_src"]["HEARTBEAT/1/191"]["type"], 18, "{g}");
    assert_eq!(
        g["sample_src"]["HEARTBEAT/1/1"]["type"], 2,
        "quadrotor: {g}"
    );
    for k in [
        "ATTITUDE/1/191",
        "LOCAL_POSITION_NED/1/191",
        "SYS_STATUS/1/191",
        "HIGHRES_IMU/1/1",
        "SCALED_PRESSURE/1/1",
    ] {
        assert!(got(k) > 0, "{k}: {g}");
    }
    // ... no more than the summary says was sent; every received vehicle frame (the tlog's)
    // was handed to the forwarder.
    let gs = &s["gcs"];
    let sent = gs["sent"].as_u64().unwrap();
    let forwarded = gs["forwarded"].as_u64().unwrap();
    assert!(sum_where(by, |k| k.ends_with("/1/191")) <= sent, "{g} {s}");
    assert!(
        sum_where(by, |k| k.ends_with("/1/1")) <= forwarded,
        "{g} {s}"
    );
    let handed = forwarded
        + gs["forward_dropped"].as_u64().unwrap()
        + gs["forward_errors"].as_u64().unwrap();
    assert_eq!(handed, tl["frames_rx"].as_u64().unwrap(), "{s}");
    let secs = g["seconds"].as_f64().unwrap().max(1e-9);
    eprintln!(
        "gcs: {:.0} messages/s received over {secs:.1} s ({} of {} sent, {} of {} forwarded)",
        sum_where(by, |_| true) as f64 / secs,
        sum_where(by, |k| k.ends_with("/1/191")),
        sent,
        sum_where(by, |k| k.ends_with("/1/1")),
        forwarded
    );
}

#[test]
fn a_vehicle_that_has_not_disarmed_by_the_land_timeout_is_force_disarmed_and_the_run_fails() {
    // GIVEN the emulated vehicle and a land time-out of 2 s (`failsafe.land_timeout_s`; the
    // default 30 s would make the test slow): from 1 m at the final descent rate (0.15 m/s)
    // the landing takes ~7 s, so the vehicle is still in the air and armed when it expires.
    let emu = Arc::new(Emulator::spawn_pty(EmulatorConfig::default()).unwrap());
    let device = emu.device_path().unwrap().display().to_string();
    let truth = TruthLog::start(&emu);
    let dir = TempDir::new("hw-landtimeout");
    std::fs::write(
        dir.path("c.toml"),
        "[failsafe]\nimu_timeout_s = 0.5\nland_timeout_s = 2.0\n",
    )
    .unwrap();
    let hw = quadd()
        .current_dir(&dir.0)
        .args([
            "--hardware",
            &device,
            "--config",
            "c.toml",
            "--scenario",
            "hover",
            "--log",
            "hw.mcap",
            "--summary",
            "s.json",
            "--instance",
            &instance("hwlandtimeout"),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // WHEN the vehicle has climbed to 1 m and one SIGINT (land) arrives
    truth.wait_for(1.0, Duration::from_secs(40));
    sigint(&hw);
    let t_sig = Instant::now();
    let (out, _) = wait_with_limit(hw, Duration::from_secs(15));
    let stopped_after = t_sig.elapsed();
    let t = text(&out);
    // THEN quadd gives up 2 s after the request (not 30 s, not never): exit 1, saying why ...
    assert_eq!(out.status.code(), Some(1), "{t}");
    assert!(
        stopped_after > Duration::from_millis(1900) && stopped_after < Duration::from_secs(8),
        "{stopped_after:?}\n{t}"
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("did not land within 2 s") && err.contains("forced disarm"),
        "{t}"
    );
    // ... the vehicle, still in the air, was force-disarmed ...
    std::thread::sleep(Duration::from_millis(300));
    assert!(!emu.status().armed, "not disarmed");
    assert!(
        truth.at(t_sig + Duration::from_secs(2)) > 0.5,
        "it had landed already"
    );
    // ... and the log has the land request and, 2 s of tick time later, the failsafe event
    // with the time-out as its value; the summary says the land was requested and not met.
    let log = read_mcap(&dir.path("hw.mcap"));
    let events = json_of(&log, "/events");
    let stop = events
        .iter()
        .find(|e| e["kind"] == "stop_requested")
        .expect("stop_requested")["t"]
        .as_f64()
        .unwrap();
    let timeout = events
        .iter()
        .find(|e| e["kind"] == "failsafe_land_timeout")
        .unwrap_or_else(|| panic!("no failsafe_land_timeout in {events:?}"));
    assert_eq!(timeout["value"], 2.0);
    let dt = timeout["t"].as_f64().unwrap() - stop;
    assert!(
        (2.0..2.02).contains(&dt),
        "time-out {dt} s after the request"
    );
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path("s.json")).unwrap()).unwrap();
    assert_eq!(s["land_requested"], true, "{s}");
    assert_eq!(s["mission_met"], false, "{s}");
    drop(truth);
    let Ok(e) = Arc::try_unwrap(emu) else {
        panic!("emulator still shared")
    };
    e.stop();
}
