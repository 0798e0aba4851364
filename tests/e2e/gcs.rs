//! `--gcs` streamer (`quadd_daemon::gcs`) received by pymavlink on 127.0.0.1: a 200 Hz tick
//! paced in real time for 3 s streams to a pymavlink `udpin` listener, which must receive every
//! message at its rate, with the values sent. Needs the `.venv` with pymavlink; without a venv
//! the test says so and passes vacuously.

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use quadd_daemon::gcs::{GcsConfig, GcsStatus, GcsStream};

const LISTEN: &str = r#"
import json, os, sys, time, collections
os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil
c = mavutil.mavlink_connection("udpin:127.0.0.1:" + sys.argv[1], dialect="ardupilotmega")
print("ready", flush=True)
n = collections.Counter()
by_src = collections.Counter()
first = last = None
sample = {}
sample_src = {}
while True:
    m = c.recv_match(blocking=True, timeout=1.5 if first else 20)
    if m is None:
        break
    if m.get_type() == "BAD_DATA":
        n["BAD_DATA"] += 1
        continue
    now = time.monotonic()
    first = first or now
    last = now
    n[m.get_type()] += 1
    sample[m.get_type()] = m.to_dict()
    sample[m.get_type()]["_src"] = [m.get_srcSystem(), m.get_srcComponent()]
    key = "%s/%d/%d" % (m.get_type(), m.get_srcSystem(), m.get_srcComponent())
    by_src[key] += 1
    sample_src[key] = sample[m.get_type()]
print(json.dumps({"counts": n, "by_src": by_src, "seconds": (last - first) if first else 0,
                  "sample": sample, "sample_src": sample_src}))
"#;

/// A pymavlink `udpin` listener on a free 127.0.0.1 port, ready to receive: (child, its
/// stdout, port); `None` without the venv. It prints one JSON line 1.5 s after the last
/// message: `counts` per type, `by_src` per `TYPE/sysid/compid`, `seconds` from the first to
/// the last message, and the last message of each type (`sample`) and source (`sample_src`).
pub fn listener() -> Option<(
    std::process::Child,
    BufReader<std::process::ChildStdout>,
    u16,
)> {
    let py = std::env::var_os("QUADD_PYTHON").map_or_else(
        || PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../.venv/bin/python"),
        PathBuf::from,
    );
    if !py.exists() {
        eprintln!("no Python venv: skipped");
        return None;
    }
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let mut child = Command::new(py)
        .args(["-c", LISTEN, &port.to_string()])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut out = BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    out.read_line(&mut line).unwrap();
    assert_eq!(line.trim(), "ready");
    Some((child, out, port))
}

#[test]
fn a_realtime_sim_run_streams_to_pymavlink_what_its_log_says() {
    // GIVEN a pymavlink ground station on 127.0.0.1,
    let Some((mut child, mut out, port)) = listener() else {
        return;
    };
    // WHEN a 4 s real-time hover streams to it,
    let dir = crate::support::TempDir::new("gcsrun");
    let run = crate::support::run_in(
        &dir.0,
        &[
            "--sim",
            "--scenario",
            "hover",
            "--realtime",
            "--duration",
            "4",
            "--gcs",
            &format!("udp:127.0.0.1:{port}"),
            "--log",
            "g.mcap",
            "--summary",
            "g.json",
            "--instance",
            &crate::support::instance("gcsrun"),
        ],
    );
    // (4 s is too short to reach the hover hold: exit 1 for the mission.)
    crate::support::expect_code(&run, 1);
    let mut json = String::new();
    out.read_line(&mut json).unwrap();
    assert!(child.wait().unwrap().success());
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    let c = &v["counts"];
    // THEN it receives, without a bad byte, everything the summary says was sent: the
    // heartbeat of a quadrotor at 1 Hz and the state at 20 Hz of the ticks that ran,
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path("g.json")).unwrap()).unwrap();
    let sent = summary["gcs"]["sent"].as_u64().unwrap();
    let received: u64 = c
        .as_object()
        .unwrap()
        .values()
        .map(|n| n.as_u64().unwrap())
        .sum();
    assert_eq!(received, sent, "{v} vs {summary}");
    assert!(c.get("BAD_DATA").is_none(), "{v}");
    let ticks = summary["ticks"].as_u64().unwrap();
    assert_eq!(c["ATTITUDE"].as_u64().unwrap(), ticks.div_ceil(10), "{v}");
    assert!(c["HEARTBEAT"].as_u64().unwrap() >= ticks / 200, "{v}");
    let s = &v["sample"];
    assert_eq!(s["HEARTBEAT"]["type"], 2, "MAV_TYPE_QUADROTOR: {v}");
    // AND the last position sent is one the log's estimate went through.
    let log = crate::support::read_mcap(&dir.path("g.mcap"));
    let est = crate::support::json_of(&log, "/estimate/state");
    let z = s["LOCAL_POSITION_NED"]["z"].as_f64().unwrap();
    assert!(
        est.iter()
            .any(|e| (e["z"].as_f64().unwrap() - z).abs() < 1e-6),
        "z {z} not in the log"
    );
}

#[test]
fn pymavlink_receives_every_gcs_message_at_its_rate() {
    let Some((mut child, mut out, port)) = listener() else {
        return;
    };
    let mut g = GcsStream::open(&format!("udp:127.0.0.1:{port}"), GcsConfig::default()).unwrap();
    let x = [
        1.0, 2.0, -3.0, 0.1, 0.2, 0.3, 0.05, -0.04, 1.2, 0.01, 0.02, 0.03,
    ];
    let start = Instant::now();
    for k in 0..600u32 {
        let t = f64::from(k) * 0.005;
        let status = GcsStatus {
            armed: true,
            mode: 1,
            estimator_healthy: true,
            compute_fraction: 0.02,
            marker_ned_m: (t >= 1.5).then_some([0.0, 0.0, 2.0]),
            ..GcsStatus::default()
        };
        g.on_tick(t, &x, &status);
        let due = start + Duration::from_micros(5000 * u64::from(k + 1));
        std::thread::sleep(due.saturating_duration_since(Instant::now()));
    }
    let mut json = String::new();
    out.read_line(&mut json).unwrap();
    assert!(child.wait().unwrap().success());
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    let c = &v["counts"];
    // 3 s of ticks: 1 Hz heartbeat and status, 20 Hz state, 10 Hz target over its 1.5 s.
    assert_eq!(c["HEARTBEAT"], 3, "{v}");
    assert_eq!(c["SYS_STATUS"], 3, "{v}");
    assert_eq!(c["ATTITUDE"], 60, "{v}");
    assert_eq!(c["LOCAL_POSITION_NED"], 60, "{v}");
    assert_eq!(c["LANDING_TARGET"], 15, "{v}");
    assert!(c.get("BAD_DATA").is_none(), "{v}");
    assert_eq!(g.stats().sent, 141);
    let s = &v["sample"];
    assert_eq!(
        s["HEARTBEAT"]["type"], 18,
        "MAV_TYPE_ONBOARD_CONTROLLER: {v}"
    );
    assert_eq!(s["HEARTBEAT"]["_src"], serde_json::json!([1, 191]));
    assert_eq!(
        s["HEARTBEAT"]["base_mode"].as_u64().unwrap() & 128,
        128,
        "armed"
    );
    let yaw = s["ATTITUDE"]["yaw"].as_f64().unwrap();
    assert!((yaw - 1.2).abs() < 1e-6, "{v}");
    assert!((s["LOCAL_POSITION_NED"]["z"].as_f64().unwrap() + 3.0).abs() < 1e-6);
    assert!((s["LANDING_TARGET"]["distance"].as_f64().unwrap() - 2.0).abs() < 1e-6);
    assert!((s["LANDING_TARGET"]["z"].as_f64().unwrap() + 1.0).abs() < 1e-6);
}

#[test]
fn a_ground_station_that_is_not_there_is_said_on_stderr_and_port_0_is_refused() {
    let dir = crate::support::TempDir::new("gcs-absent");
    let run = |spec: &str| {
        crate::support::quadd()
            .current_dir(&dir.0)
            .args([
                "--sim",
                "--realtime",
                "--quiet",
                "--scenario",
                "hover",
                "--duration",
                "1",
                "--gcs",
                spec,
                "--log",
                "g.mcap",
                "--summary",
                "g.json",
                "--instance",
                &crate::support::instance("gcsabsent"),
            ])
            .output()
            .unwrap()
    };
    // GIVEN --gcs at port 0 (no station's port: every send used to fail, said only in the
    // summary) THEN it is refused at once as a bad argument
    let out = run("udp:127.0.0.1:0");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("port 0 is not a destination"));
    // GIVEN a port where nothing listens (UDP to a closed local port is refused) THEN the run
    // flies and says on stderr how many messages were lost, as its summary counts them
    let closed = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = closed.local_addr().unwrap().port();
    drop(closed);
    let out = run(&format!("udp:127.0.0.1:{port}"));
    let err = String::from_utf8_lossy(&out.stderr);
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path("g.json")).unwrap()).unwrap();
    let errors = s["gcs"]["errors"].as_u64().unwrap();
    assert!(errors > 0, "{s}");
    assert!(
        err.contains("--gcs") && err.contains(&format!("{errors} of ")),
        "{err}"
    );
}
