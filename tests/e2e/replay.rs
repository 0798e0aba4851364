//! `quadd replay`: a recorded run replays with zero mismatches; an altered input is caught.

use std::borrow::Cow;
use std::path::Path;

use crate::support::{TempDir, expect_code, instance, run_in};

/// Copies an MCAP file, applying `alter` to the JSON of every message of `topic`.
fn rewrite(
    src: &Path,
    dst: &Path,
    topic: &str,
    mut alter: impl FnMut(usize, &mut serde_json::Value),
) {
    let bytes = std::fs::read(src).unwrap();
    let mut w =
        mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(dst).unwrap())).unwrap();
    for r in mcap::read::LinearReader::new(&bytes).unwrap() {
        if let mcap::records::Record::Metadata(m) = r.unwrap() {
            w.write_metadata(&m).unwrap();
        }
    }
    let mut i = 0;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let mut m = m.unwrap();
        if m.channel.topic == topic {
            let mut v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            alter(i, &mut v);
            m.data = Cow::Owned(serde_json::to_vec(&v).unwrap());
            i += 1;
        }
        w.write(&m).unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn replay_of_a_recorded_run_is_identical_and_an_altered_input_is_reported() {
    // GIVEN a recorded Example 3 run through its mode switch at 8 s.
    let dir = TempDir::new("replay");
    let out = run_in(
        &dir.0,
        &[
            "--sim",
            "--scenario",
            "example3",
            "--duration",
            "10",
            "--log",
            "run.mcap",
            "--instance",
            &instance("replay"),
        ],
    );
    expect_code(&out, 0);

    // WHEN it is replayed THEN every command is reproduced.
    let out = run_in(&dir.0, &["replay", "run.mcap", "--summary", "r.json"]);
    expect_code(&out, 0);
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path("r.json")).unwrap()).unwrap();
    assert_eq!(r["compared"].as_u64(), Some(2001));
    assert_eq!(r["mismatches"].as_u64(), Some(0));

    // A faithful copy (re-encoded JSON) still replays identically: the check is on values.
    rewrite(
        &dir.path("run.mcap"),
        &dir.path("copy.mcap"),
        "/estimate/state",
        |_, _| {},
    );
    expect_code(&run_in(&dir.0, &["replay", "copy.mcap"]), 0);

    // WHEN one recorded estimate (tick 300, t = 1.5 s) is altered by 1 mrad of roll
    rewrite(
        &dir.path("run.mcap"),
        &dir.path("bad.mcap"),
        "/estimate/state",
        |i, v| {
            if i == 300 {
                v["phi"] = serde_json::json!(v["phi"].as_f64().unwrap() + 1e-3);
            }
        },
    );
    // THEN replay exits 1 and names that tick as the first mismatch.
    let out = run_in(&dir.0, &["replay", "bad.mcap", "--summary", "b.json"]);
    expect_code(&out, 1);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("first mismatch  tick 300 (t = 1.500 s)"),
        "{stdout}"
    );
    let b: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path("b.json")).unwrap()).unwrap();
    assert_eq!(b["first_mismatch"]["tick"].as_u64(), Some(300));
    // Roll enters the thrust law through cos(phi) cos(theta) (eq. 19) before the moments.
    assert_eq!(b["first_mismatch"]["field"], "u");
}
