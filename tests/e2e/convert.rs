//! `quadd convert` against an independent MAVLink implementation: a tlog written with
//! pymavlink's encoders (MAVLink 1 and 2, three systems, garbage in the middle) is converted,
//! then `tlog_check.py` reads the tlog back with pymavlink's tlog reader and the MCAP with the
//! `mcap` package, and compares counts per message, every field value and the timestamps, and
//! validates every message against its JSON Schema (`jsonschema`). Needs the repository's
//! `.venv` (scripts/setup.sh installs pymavlink, mcap, jsonschema) or `$QUADD_PYTHON`; without
//! a venv the test says so and passes vacuously, with a venv lacking them it fails.

use std::path::PathBuf;
use std::process::Command;

use crate::support::{
    TempDir, expect_code, expect_refused, mkfifo, names_in, run_in, run_in_within,
    same_file_spellings, tiny_tlog,
};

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
fn pymavlink_tlog_of_many_chunks_converts_message_for_message() {
    // GIVEN pymavlink's tlog repeated 30 times (≈ 37 000 messages, 1.7 MB: several MCAP
    // chunks, JSON written and compressed by the parallel workers)
    let Some(py) = python() else {
        eprintln!("no Python venv (.venv or $QUADD_PYTHON): skipped");
        return;
    };
    let dir = TempDir::new("convert-long");
    let one = dir.path("one.tlog");
    let out = Command::new(&py)
        .arg(script())
        .args(["write", one.to_str().unwrap()])
        .output()
        .unwrap();
    expect_code(&out, 0);
    let tlog = dir.path("long.tlog");
    std::fs::write(&tlog, std::fs::read(&one).unwrap().repeat(30)).unwrap();
    // WHEN it is converted
    let out = run_in(&dir.0, &["convert", "long.tlog", "-o", "long.mcap"]);
    expect_code(&out, 0);
    // THEN pymavlink's decode of the tlog and the MCAP reader agree message for message
    let out = Command::new(&py)
        .arg(script())
        .args(["check", tlog.to_str().unwrap()])
        .arg(dir.path("long.mcap"))
        .output()
        .unwrap();
    expect_code(&out, 0);
    let counts: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(counts["ATTITUDE"], 30 * 400, "{counts}");
    assert_eq!(counts["/pose"], 30 * 400 - 1, "{counts}");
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

#[test]
fn convert_refuses_an_output_that_is_its_input_however_spelled() {
    // GIVEN a valid tlog and every other spelling of it
    let dir = TempDir::new("convert-same");
    let tlog = tiny_tlog(50);
    std::fs::write(dir.path("ov.tlog"), &tlog).unwrap();
    for o in same_file_spellings(&dir.0, "ov.tlog", "tlog") {
        let before = names_in(&dir.0);
        // WHEN it is converted onto itself
        let out = run_in(&dir.0, &["convert", "ov.tlog", "-o", &o]);
        // THEN exit 2 naming -o and the spelling, and the tlog is untouched
        expect_refused(&out, &["-o", &o, "same file"]);
        assert_eq!(std::fs::read(dir.path("ov.tlog")).unwrap(), tlog, "-o {o}");
        assert_eq!(names_in(&dir.0), before, "-o {o}");
    }
}

#[test]
fn convert_refuses_non_regular_inputs_and_unwritable_outputs() {
    let dir = TempDir::new("convert-bad-io");
    // A device and a FIFO as input: refused at once, no output made.
    let out = run_in_within(&dir.0, &["convert", "/dev/zero", "-o", "z.mcap"], 20);
    expect_refused(&out, &["/dev/zero", "not a regular file"]);
    mkfifo(&dir.path("pipe.tlog"));
    let out = run_in_within(&dir.0, &["convert", "pipe.tlog", "-o", "p.mcap"], 20);
    expect_refused(&out, &["pipe.tlog", "not a regular file"]);
    assert_eq!(names_in(&dir.0), ["pipe.tlog"]);
    // A folder, a full device and a missing folder as output: bad arguments, exit 2.
    let tlog = tiny_tlog(50);
    std::fs::write(dir.path("ok.tlog"), &tlog).unwrap();
    std::fs::create_dir(dir.path("folder")).unwrap();
    for o in ["folder", "/dev/full", "missing/x.mcap"] {
        let out = run_in_within(&dir.0, &["convert", "ok.tlog", "-o", o], 20);
        expect_refused(&out, &["-o", o]);
        assert_eq!(std::fs::read(dir.path("ok.tlog")).unwrap(), tlog, "-o {o}");
    }
    assert_eq!(names_in(&dir.0), ["folder", "ok.tlog", "pipe.tlog"]);
}

#[test]
fn convert_stopped_by_a_signal_leaves_the_earlier_output() {
    use std::os::unix::process::ExitStatusExt as _;
    // GIVEN a good earlier conversion and a large tlog (≈ 150 MB) converted over it
    let dir = TempDir::new("convert-sigint");
    let block = tiny_tlog(10_000);
    std::fs::write(dir.path("big.tlog"), &block).unwrap();
    expect_code(
        &run_in(&dir.0, &["convert", "big.tlog", "-o", "big.mcap"]),
        0,
    );
    let earlier = std::fs::read(dir.path("big.mcap")).unwrap();
    let big = block.repeat(700);
    std::fs::write(dir.path("big.tlog"), &big).unwrap();
    let child = crate::support::quadd()
        .current_dir(&dir.0)
        .args(["convert", "big.tlog", "-o", "big.mcap"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // WHEN SIGINT arrives mid-conversion (a temporary file is being written, or, in a build
    // that writes in place, the earlier output has been touched)
    let t0 = std::time::Instant::now();
    loop {
        let names = names_in(&dir.0);
        let tmp = names.iter().any(|n| n.starts_with(".big.mcap.tmp"));
        let touched = std::fs::read(dir.path("big.mcap")).map_or(true, |b| b != earlier);
        if tmp || touched {
            break;
        }
        assert!(
            t0.elapsed().as_secs() < 20,
            "convert never started: {names:?}"
        );
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    // SAFETY: plain kill(2) on our own child.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGINT) }, 0);
    let out = child.wait_with_output().unwrap();
    // THEN it ends as SIGINT does, says so naming the output, and leaves the earlier output
    // whole, no temporary file, and the input untouched
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        out.status.signal(),
        Some(libc::SIGINT),
        "{:?}\n{err}",
        out.status
    );
    assert!(
        err.contains("big.mcap") && err.contains("stopped by signal 2"),
        "{err}"
    );
    assert!(
        std::fs::read(dir.path("big.mcap")).unwrap() == earlier,
        "output replaced"
    );
    assert_eq!(names_in(&dir.0), ["big.mcap", "big.tlog"]);
    assert!(
        std::fs::read(dir.path("big.tlog")).unwrap() == big,
        "input changed"
    );
}
