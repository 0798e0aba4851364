//! The `.tlog` tee over a real pty: the vehicle emulator talks MAVLink on one end, the test on
//! the other sends heartbeats and reads the telemetry, teeing both directions into a `.tlog`
//! (`quadd_link::tlog`). pymavlink's own tlog reader must then see exactly the messages the
//! test sent and decoded, and `quadd convert` must read it without a corrupt byte. Needs the
//! `.venv` with pymavlink (scripts/setup.sh); without a venv the pymavlink part is skipped.

use std::collections::BTreeMap;
use std::os::fd::AsRawFd;
use std::path::PathBuf;
use std::process::Command;
use std::time::{Duration, Instant};

use mavlink::Message;
use quadd_link::dialect::{HEARTBEAT_DATA, MavAutopilot, MavType};
use quadd_link::serial::{self, Xfer};
use quadd_link::tlog::{TlogWriter, unix_time_us};
use quadd_link::{Decoder, Emulator, EmulatorConfig, Encoder, MavMessage};

use crate::support::{TempDir, expect_code, run_in};

const COUNT_SCRIPT: &str = r#"
import json, os, sys, collections
os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil
c = mavutil.mavlink_connection(sys.argv[1], dialect="ardupilotmega")
n = collections.Counter()
while True:
    m = c.recv_match()
    if m is None:
        break
    n[m.get_type()] += 1
print(json.dumps(n))
"#;

#[test]
fn emulator_traffic_teed_both_ways_reads_back_in_pymavlink() {
    let dir = TempDir::new("tlog");
    let path = dir.path("run.tlog");
    let emu = Emulator::spawn_pty(EmulatorConfig::default()).unwrap();
    let port = serial::open(emu.device_path().unwrap(), 115_200, false).unwrap();
    let fd = port.as_raw_fd();
    let mut tee = TlogWriter::create(&path).unwrap();
    let mut enc = Encoder::new(255, 190, None);
    let mut dec = Decoder::default();
    let mut expected: BTreeMap<String, u64> = BTreeMap::new();
    let heartbeat = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        mavtype: MavType::MAV_TYPE_GCS,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        ..Default::default()
    });
    let start = Instant::now();
    let mut next_hb = start;
    let mut buf = [0u8; 4096];
    let mut sent = 0u64;
    while start.elapsed() < Duration::from_millis(1500) {
        if Instant::now() >= next_hb {
            let frame = enc.encode(&heartbeat).to_vec();
            let mut rest = &frame[..];
            while !rest.is_empty() {
                match serial::write(fd, rest) {
                    Xfer::Bytes(n) => rest = &rest[n..],
                    Xfer::WouldBlock => {
                        let _ = serial::poll([(fd, true)], Duration::from_millis(5));
                    }
                    other @ Xfer::Gone(_) => panic!("write: {other:?}"),
                }
            }
            tee.sent(unix_time_us(), &frame).unwrap();
            *expected.entry("HEARTBEAT".into()).or_default() += 1;
            sent += 1;
            next_hb += Duration::from_millis(100);
        }
        let _ = serial::poll([(fd, false)], Duration::from_millis(5));
        while let Xfer::Bytes(n) = serial::read(fd, &mut buf) {
            tee.received(unix_time_us(), &buf[..n]).unwrap();
            dec.push(&buf[..n]);
            while let Some(f) = dec.next_frame() {
                *expected
                    .entry(f.message.message_name().to_string())
                    .or_default() += 1;
            }
        }
    }
    emu.stop();
    let stats = tee.finish().unwrap();
    // Every frame the decoder accepted was logged, and nothing else.
    let total: u64 = expected.values().sum();
    assert_eq!(stats.frames_rx + stats.frames_tx, total, "{stats:?}");
    assert_eq!(stats.frames_tx, sent);
    assert!(stats.frames_rx > 50, "{stats:?}");
    assert_eq!(
        stats.skipped_rx_bytes,
        dec.stats().garbage_bytes,
        "{stats:?}"
    );

    // quadd convert reads it whole.
    let out = run_in(&dir.0, &["convert", "run.tlog"]);
    expect_code(&out, 0);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("corrupt         0 bytes"), "{stdout}");
    assert!(stdout.contains(&format!("{total} records")), "{stdout}");

    let py = std::env::var_os("QUADD_PYTHON").map_or_else(
        || PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../.venv/bin/python"),
        PathBuf::from,
    );
    if !py.exists() {
        eprintln!("no Python venv: pymavlink part skipped");
        return;
    }
    let out = Command::new(py)
        .args(["-c", COUNT_SCRIPT])
        .arg(&path)
        .output()
        .unwrap();
    expect_code(&out, 0);
    let got: BTreeMap<String, u64> = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(got, expected);
}
