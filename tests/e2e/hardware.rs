//! `quadd --hardware` against `quadd emulate --pty`: heartbeats and commands flow, the
//! emulated vehicle takes off and holds 1.5 m; killing the emulator triggers the link-lost
//! failsafe (exit 1).

use std::io::{BufRead, BufReader};
use std::process::{Child, Stdio};
use std::time::Duration;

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

#[test]
fn hardware_mode_flies_the_emulator_and_fails_safe_when_the_link_is_lost() {
    // GIVEN a vehicle emulator on a pty
    let (emu, device) = emulator();
    let dir = TempDir::new("hw");
    // WHEN quadd flies it for 5 s
    let hw = quadd()
        .current_dir(&dir.0)
        .args([
            "--hardware",
            &device,
            "--log",
            "hw.mcap",
            "--summary",
            "s.json",
            "--instance",
            &instance("hw"),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(5));
    // ... and then the emulator dies,
    sigint(&emu);
    let emu_out = emu.wait_with_output().unwrap();
    assert_eq!(emu_out.status.code(), Some(0));
    // THEN quadd reports the link-lost failsafe and exits 1 ...
    let out = hw.wait_with_output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(1),
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path("s.json")).unwrap()).unwrap();
    assert_eq!(s["stop"], "failsafe_link_lost");
    // ... with a finished log: the vehicle was armed, commanded at 200 Hz, climbed and held
    // the hover height (1.5 m) in mode 2.
    let log = read_mcap(&dir.path("hw.mcap"));
    let events = json_of(&log, "/events");
    assert!(
        events
            .iter()
            .any(|e| e["kind"] == "armed" && e["value"] == 1.0),
        "{events:?}"
    );
    assert!(events.iter().any(|e| e["kind"] == "failsafe_link_lost"));
    let cmds = json_of(&log, "/control/command");
    assert!(cmds.len() > 700, "{}", cmds.len());
    assert!(cmds.iter().any(|c| c["mode"] == 2));
    let states: Vec<[f64; 12]> = json_of(&log, "/estimate/state")
        .iter()
        .map(state_of)
        .collect();
    let tail = &states[states.len() - 200..];
    for x in tail {
        assert!((x[2] + 1.5).abs() < 0.15, "altitude {}", -x[2]);
        assert!(x[6].abs() < 0.1 && x[7].abs() < 0.1, "attitude {x:?}");
    }
    assert!(!log.contains_key("/truth/state"));
}
