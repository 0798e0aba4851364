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

/// Runs `quadd` with `args` in `dir`, killed (and the test failed) after `secs` seconds: for
/// commands that must refuse at once what an older build read or waited on forever.
pub fn run_in_within(dir: &Path, args: &[&str], secs: u64) -> Output {
    let mut child = quadd()
        .current_dir(dir)
        .args(args)
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t0.elapsed().as_secs() >= secs {
            let _ = child.kill();
            let out = child.wait_with_output().unwrap();
            panic!(
                "quadd {args:?} still running after {secs} s\nstderr:\n{}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
}

/// Panics unless `out` exited 2 with a message on stderr naming every one of `needles`.
pub fn expect_refused(out: &Output, needles: &[&str]) {
    expect_code(out, 2);
    let err = String::from_utf8_lossy(&out.stderr);
    for n in needles {
        assert!(err.contains(n), "stderr does not name {n:?}:\n{err}");
    }
}

/// A small valid MCAP file (one JSON channel, three messages) that `quadd report` reads.
pub fn tiny_mcap(path: &Path) {
    let mut w = mcap::Writer::new(std::io::BufWriter::new(
        std::fs::File::create(path).unwrap(),
    ))
    .unwrap();
    let ch = w
        .add_channel(0, "/notes", "json", &BTreeMap::new())
        .unwrap();
    for i in 0..3u32 {
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: ch,
                sequence: i,
                log_time: u64::from(i) * 1_000_000,
                publish_time: u64::from(i) * 1_000_000,
            },
            format!("{{\"i\":{i}}}").as_bytes(),
        )
        .unwrap();
    }
    w.finish().unwrap();
}

/// A valid tlog of `n` HEARTBEAT records, 10 ms apart.
pub fn tiny_tlog(n: usize) -> Vec<u8> {
    let mut enc = quadd_link::Encoder::new(1, 1, None);
    let mut out = Vec::new();
    for i in 0..n {
        let t = 1_700_000_000_000_000u64 + i as u64 * 10_000;
        out.extend_from_slice(&t.to_be_bytes());
        out.extend_from_slice(enc.encode(&quadd_link::MavMessage::HEARTBEAT(
            quadd_link::dialect::HEARTBEAT_DATA::default(),
        )));
    }
    out
}

/// The names in `dir`, sorted.
pub fn names_in(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// Makes a FIFO at `path`.
pub fn mkfifo(path: &Path) {
    use std::os::unix::ffi::OsStrExt as _;
    let c = std::ffi::CString::new(path.as_os_str().as_bytes()).unwrap();
    // SAFETY: a valid NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o644) }, 0);
}

/// The spellings of `dir/name` a command must see as that one file: `./name` (run in `dir`),
/// the absolute path, `../DIR/name`, a symbolic link and a hard link (both made in `dir`).
pub fn same_file_spellings(dir: &Path, name: &str, ext: &str) -> Vec<String> {
    let link = format!("link.{ext}");
    let hard = format!("hard.{ext}");
    std::os::unix::fs::symlink(name, dir.join(&link)).unwrap();
    std::fs::hard_link(dir.join(name), dir.join(&hard)).unwrap();
    let folder = dir.file_name().unwrap().to_string_lossy().into_owned();
    vec![
        format!("./{name}"),
        dir.join(name).display().to_string(),
        format!("../{folder}/{name}"),
        link,
        hard,
    ]
}

/// Fails unless `summary` has exactly the keys `docs/summary.md` declares for `runs`
/// (`quadd_daemon::summary::FIELDS`): none undeclared, none of the required ones missing.
pub fn assert_summary_declared(summary: &serde_json::Value, runs: quadd_daemon::summary::Runs) {
    let (undeclared, missing) = quadd_daemon::summary::check(summary, runs);
    assert!(
        undeclared.is_empty() && missing.is_empty(),
        "the summary and quadd_daemon::summary::FIELDS ({}) disagree: undeclared {undeclared:?}, \
         missing {missing:?}\n{summary:#}",
        runs.names()
    );
}
