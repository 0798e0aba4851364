//! The log opens with Python's standard `mcap` package, without project code (docs/log-topics.md).
//! Uses `$QUADD_PYTHON`, else the repository's `.venv/bin/python` (created by `make setup`);
//! when neither has `mcap` the test says so and passes vacuously (the Rust-reader tests still
//! check the format).

use std::path::PathBuf;

use crate::support::{TempDir, expect_code, instance, run_in};

fn python() -> Option<PathBuf> {
    let p = std::env::var_os("QUADD_PYTHON").map_or_else(
        || PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../.venv/bin/python"),
        PathBuf::from,
    );
    let ok = std::process::Command::new(&p)
        .args(["-c", "import mcap"])
        .output()
        .is_ok_and(|o| o.status.success());
    ok.then_some(p)
}

#[test]
fn python_mcap_reads_every_pinned_topic() {
    let Some(py) = python() else {
        eprintln!("python with the `mcap` package not found: skipped (set QUADD_PYTHON)");
        return;
    };
    let dir = TempDir::new("py");
    let out = run_in(
        &dir.0,
        &[
            "--sim",
            "--scenario",
            "example3",
            "--duration",
            "2",
            "--log",
            "p.mcap",
            "--instance",
            &instance("py"),
        ],
    );
    expect_code(&out, 0);
    let script = r#"
import json, sys, collections
from mcap.reader import make_reader
with open(sys.argv[1], "rb") as f:
    r = make_reader(f)
    n = collections.Counter()
    for schema, channel, message in r.iter_messages():
        assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
        d = json.loads(message.data)
        assert "t" in d, channel.topic
        n[channel.topic] += 1
print(json.dumps(n))
"#;
    let out = std::process::Command::new(py)
        .args(["-c", script, dir.path("p.mcap").to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let n: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for topic in [
        "/truth/state",
        "/estimate/state",
        "/control/command",
        "/imu",
        "/loop/timing",
        "/pose",
    ] {
        assert_eq!(n[topic].as_u64(), Some(400), "{topic}: {n}");
    }
    assert_eq!(n["/vision/marker"].as_u64(), Some(60), "{n}");
}
