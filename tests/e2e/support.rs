//! Helpers shared by the end-to-end tests.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::atomic::{AtomicU32, Ordering};

/// The `quadd` binary under test.
pub fn quadd() -> Command {
    Command::new(env!("CARGO_BIN_EXE_quadd"))
}

static COUNTER: AtomicU32 = AtomicU32::new(0);

/// The Python of the project's venv (`QUADD_PYTHON` overrides it); it may not exist.
pub fn python() -> PathBuf {
    std::env::var_os("QUADD_PYTHON").map_or_else(
        || PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../.venv/bin/python"),
        PathBuf::from,
    )
}

/// A fresh temporary directory for one test, removed on drop.
pub struct TempDir(pub PathBuf);

impl TempDir {
    pub fn new(tag: &str) -> Self {
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let p = std::env::temp_dir().join(format!("quadd-e2e-{tag}-{}-{n}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).unwrap();
        Self(p)
    }

    pub fn path(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A unique iceoryx2 instance name for one test.
pub fn instance(tag: &str) -> String {
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    format!("e2e_{tag}_{}_{n}", std::process::id())
}

/// Runs `quadd` with `args` in `dir`.
pub fn run_in(dir: &Path, args: &[&str]) -> Output {
    quadd().current_dir(dir).args(args).output().unwrap()
}

/// Panics with the process output unless it exited with `code`.
pub fn expect_code(out: &Output, code: i32) {
    assert_eq!(
        out.status.code(),
        Some(code),
        "stdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// One logged message.
#[derive(Debug, Clone)]
pub struct Msg {
    pub log_time: u64,
    pub data: Vec<u8>,
}

/// Every message of a complete MCAP file, by topic (strict reader: the file must be finished).
pub fn read_mcap(path: &Path) -> BTreeMap<String, Vec<Msg>> {
    let bytes = std::fs::read(path).unwrap();
    let mut out: BTreeMap<String, Vec<Msg>> = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        out.entry(m.channel.topic.clone()).or_default().push(Msg {
            log_time: m.log_time,
            data: m.data.into_owned(),
        });
    }
    out
}

/// The messages of `topic`, parsed as JSON.
pub fn json_of(log: &BTreeMap<String, Vec<Msg>>, topic: &str) -> Vec<serde_json::Value> {
    log.get(topic)
        .unwrap_or_else(|| panic!("no topic {topic}"))
        .iter()
        .map(|m| serde_json::from_slice(&m.data).unwrap())
        .collect()
}

/// A state message's 12 numbers in the pinned order.
pub fn state_of(v: &serde_json::Value) -> [f64; 12] {
    let names = [
        "x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "p", "q", "r",
    ];
    let mut s = [0.0; 12];
    for (i, n) in names.iter().enumerate() {
        s[i] = v[n].as_f64().unwrap();
    }
    s
}
