//! `quadd convert` against an independent MAVLink implementation: a tlog written with
//! pymavlink's encoders (MAVLink 1 and 2, three systems, garbage in the middle) is converted,
//! then `tlog_check.py` reads the tlog back with pymavlink's tlog reader and the MCAP with the
//! `mcap` package, and compares counts per message, every field value and the timestamps, and
//! validates every message against its JSON Schema (`jsonschema`). Needs the repository's
//! `.venv` (scripts/setup.sh installs pymavlink, mcap, jsonschema) or `$QUADD_PYTHON`; without
//! a venv the test says so and passes vacuously, with a venv lacking them it fails.

use std::path::PathBuf;
use std::process::Command;

use crate::support::{TempDir, expect_code, run_in};

fn python() -> Option<PathBuf> {
    let p = std::env::var_os("QUADD_PYTHON").map_or_else(
        || PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../.venv/bin/python"),
        PathBuf::from,
    );
    p.exists().then_some(p)
}

fn script() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/e2e/tlog_check.py")
}

#[test]
fn pymavlink_tlog_converts_with_equal_counts_values_and_valid_schemas() {
    let Some(py) = python() else {
        eprintln!("no Python venv (.venv or $QUADD_PYTHON): skipped");
        return;
    };
    let dir = TempDir::new("convert");
    let tlog = dir.path("flight.tlog");
    let out = Command::new(&py)
        .arg(script())
        .args(["write", tlog.to_str().unwrap()])
        .output()
        .unwrap();
    expect_code(&out, 0);
    // Default output name: flight.mcap beside the input.
    let out = run_in(&dir.0, &["convert", "flight.tlog"]);
    expect_code(&out, 0);
    let stdout = String::from_utf8_lossy(&out.stdout);
    // The 53 garbage bytes the writer put in the middle are skipped and reported.
    assert!(stdout.contains("53 bytes skipped in 1 run(s)"), "{stdout}");
    let out = Command::new(&py)
        .arg(script())
        .args(["check", tlog.to_str().unwrap()])
        .arg(dir.path("flight.mcap"))
        .output()
        .unwrap();
    expect_code(&out, 0);
    let counts: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(counts["ATTITUDE"], 400, "{counts}");
    assert_eq!(counts["HEARTBEAT"], 200, "{counts}");
    assert_eq!(counts["PARAM_VALUE"], 20, "{counts}");
    assert_eq!(counts["/pose"], 399, "{counts}");
}

#[test]
fn convert_of_a_file_that_is_not_a_tlog_exits_2_and_writes_nothing() {
    let dir = TempDir::new("convert-bad");
    std::fs::write(dir.path("notes.tlog"), "not a tlog\n".repeat(1000)).unwrap();
    let out = run_in(&dir.0, &["convert", "notes.tlog", "-o", "x.mcap"]);
    expect_code(&out, 2);
    assert!(!dir.path("x.mcap").exists());
    let out = run_in(&dir.0, &["convert", "missing.tlog"]);
    expect_code(&out, 2);
}
