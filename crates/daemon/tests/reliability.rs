//! Issue 13 (reliability), through the real `quadd` binary: output-path collisions, the
//! `--hardware` device opened at once, signals at start-up and SIGHUP, a full disk and
//! `--duration` values. Each test names the defect it guards against.

#![allow(clippy::unwrap_used, reason = "tests")]

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

static COUNTER: AtomicU32 = AtomicU32::new(0);

fn quadd() -> Command {
    Command::new(env!("CARGO_BIN_EXE_quadd"))
}

/// A fresh folder for one test.
struct Scratch(PathBuf);

impl Scratch {
    fn new(tag: &str) -> Self {
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let p = std::env::temp_dir().join(format!("quadd-rel-{tag}-{}-{n}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).unwrap();
        Self(p)
    }
    fn path(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn instance(tag: &str) -> String {
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    format!("rel_{tag}_{}_{n}", std::process::id())
}

fn run_in(dir: &Path, args: &[&str]) -> Output {
    quadd().current_dir(dir).args(args).output().unwrap()
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// A short paper example: the fastest complete run.
fn short_sim<'a>(inst: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut v = vec![
        "--sim",
        "--scenario",
        "example1",
        "--duration",
        "0.2",
        "--instance",
        inst,
    ];
    v.extend_from_slice(extra);
    v
}

/// Whether `path` is a finished MCAP file (the strict reader needs the summary and end magic)
/// and how many `/estimate/state` messages it holds.
fn finished_estimates(path: &Path) -> Result<usize, String> {
    let bytes = std::fs::read(path).map_err(|e| e.to_string())?;
    let mut n = 0;
    for m in mcap::MessageStream::new(&bytes).map_err(|e| e.to_string())? {
        let m = m.map_err(|e| e.to_string())?;
        n += usize::from(m.channel.topic == "/estimate/state");
    }
    Ok(n)
}

#[test]
fn an_output_equal_to_another_output_or_an_input_is_refused_before_anything_is_written() {
    let d = Scratch::new("collide");
    std::fs::write(d.path("cfg.toml"), "[sim]\nseed = 3\n").unwrap();
    std::fs::write(d.path("notes.txt"), "precious").unwrap();
    let inst = instance("collide");
    for (args, expect) in [
        (vec!["--log", "X", "--summary", "X"], "are the same file"),
        (vec!["--log", "X", "--summary", "./X"], "are the same file"),
        (
            vec!["--log", "cfg.toml", "--config", "cfg.toml"],
            "an output would overwrite an input",
        ),
        (
            vec!["--config", "cfg.toml", "--summary", "cfg.toml"],
            "an output would overwrite an input",
        ),
        (vec!["--log", "notes.txt"], "not an MCAP file"),
        (vec!["--log", "missing/x.mcap"], "missing"),
        (vec!["--summary", "missing/x.json"], "missing"),
        (vec!["--log", "."], "is a directory"),
    ] {
        let out = run_in(&d.0, &short_sim(&inst, &args));
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", stderr(&out));
        assert!(stderr(&out).contains(expect), "{args:?}: {}", stderr(&out));
        // Nothing was created or overwritten.
        assert!(!d.path("X").exists(), "{args:?}");
        assert_eq!(std::fs::read(d.path("notes.txt")).unwrap(), b"precious");
        assert_eq!(
            std::fs::read(d.path("cfg.toml")).unwrap(),
            b"[sim]\nseed = 3\n"
        );
    }
    // `quadd replay LOG --summary LOG` would overwrite the log with JSON.
    let ok = run_in(&d.0, &short_sim(&inst, &["--log", "run.mcap"]));
    assert_eq!(ok.status.code(), Some(0), "{}", stderr(&ok));
    let before = std::fs::read(d.path("run.mcap")).unwrap();
    let out = run_in(&d.0, &["replay", "run.mcap", "--summary", "run.mcap"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert_eq!(std::fs::read(d.path("run.mcap")).unwrap(), before);
    // A log replaces an earlier log.
    let again = run_in(&d.0, &short_sim(&inst, &["--log", "run.mcap"]));
    assert_eq!(again.status.code(), Some(0), "{}", stderr(&again));
}

#[test]
fn hardware_reports_a_device_that_cannot_be_opened_at_once() {
    let d = Scratch::new("device");
    std::fs::write(d.path("plain.txt"), "not a tty").unwrap();
    for device in [
        d.path("nonexistent").display().to_string(),
        d.0.display().to_string(),
        d.path("plain.txt").display().to_string(),
        "/dev/null".to_string(),
    ] {
        let t0 = Instant::now();
        let out = run_in(
            &d.0,
            &[
                "--hardware",
                &device,
                "--log",
                "h.mcap",
                "--instance",
                &instance("device"),
            ],
        );
        let took = t0.elapsed();
        assert_eq!(out.status.code(), Some(2), "{device}: {}", stderr(&out));
        let err = stderr(&out);
        assert!(
            err.contains("cannot open the serial device"),
            "{device}: {err}"
        );
        assert!(!err.contains("telemetry"), "{device}: {err}");
        // The heartbeat wait is 10 s; an open error is reported without waiting.
        assert!(took < Duration::from_secs(5), "{device}: {took:?}");
    }
}

/// Whether process `pid` has a handler for signal `sig` (the `SigCgt` mask of /proc).
fn catches(pid: u32, sig: i32) -> bool {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("SigCgt:"))
        .and_then(|m| u64::from_str_radix(m.trim(), 16).ok())
        .is_some_and(|mask| mask & (1 << (sig - 1)) != 0)
}

#[test]
fn a_signal_at_the_first_instant_of_start_up_still_gives_a_finished_log() {
    // Before the fix the handlers were installed after iceoryx2 was set up: SIGINT or SIGTERM
    // in the first ~0.2 s killed quadd with no log; SIGHUP killed it at any time.
    for sig in [libc::SIGINT, libc::SIGTERM, libc::SIGHUP] {
        let d = Scratch::new("early");
        let child = quadd()
            .current_dir(&d.0)
            .args([
                "--sim",
                "--realtime",
                "--scenario",
                "example1",
                "--log",
                "early.mcap",
                "--summary",
                "early.json",
                "--instance",
                &instance("early"),
            ])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // The earliest moment a handler can exist: as soon as main has installed it (the
        // dynamic loader's work before main cannot be covered by any handler).
        let t0 = Instant::now();
        while !catches(child.id(), sig) {
            assert!(
                t0.elapsed() < Duration::from_secs(30),
                "no handler for {sig}"
            );
            std::thread::sleep(Duration::from_micros(200));
        }
        // SAFETY: plain kill(2) on our own child.
        assert_eq!(unsafe { libc::kill(child.id() as i32, sig) }, 0);
        let out = child.wait_with_output().unwrap();
        assert_eq!(out.status.code(), Some(0), "signal {sig}: {}", stderr(&out));
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            stdout.contains(&format!("stopped by signal {sig}")),
            "{sig}: {stdout}"
        );
        finished_estimates(&d.path("early.mcap")).unwrap_or_else(|e| panic!("{sig}: {e}"));
        let summary: serde_json::Value =
            serde_json::from_slice(&std::fs::read(d.path("early.json")).unwrap()).unwrap();
        assert_eq!(summary["stop"], format!("signal {sig}"));
    }
}

#[test]
fn sighup_mid_run_finishes_the_log_like_sigterm() {
    let d = Scratch::new("hup");
    let child = quadd()
        .current_dir(&d.0)
        .args([
            "--sim",
            "--realtime",
            "--scenario",
            "example1",
            "--log",
            "hup.mcap",
            "--instance",
            &instance("hup"),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while std::fs::metadata(d.path("hup.mcap")).map_or(0, |m| m.len()) < 1 {
        assert!(t0.elapsed() < Duration::from_mins(1));
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(1500));
    // SAFETY: plain kill(2) on our own child.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGHUP) }, 0);
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    // About 1.5 s of a 200 Hz run, and the file finished (the last second is not lost).
    let n = finished_estimates(&d.path("hup.mcap")).unwrap();
    assert!(n >= 100, "{n} estimates");
}

#[test]
fn a_full_disk_names_the_cause_and_the_path_and_still_writes_the_summary() {
    let d = Scratch::new("full");
    for realtime in [false, true] {
        let inst = instance("full");
        let mut args = short_sim(&inst, &["--log", "/dev/full", "--summary", "s.json"]);
        if realtime {
            args.push("--realtime");
        }
        let out = run_in(&d.0, &args);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(1), "{err}");
        assert!(
            err.contains("/dev/full: No space left on device"),
            "realtime {realtime}: {err}"
        );
        // Reported as it happened, not only at the end.
        assert!(err.contains("recording stopped"), "{err}");
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(stdout.contains("LOG INCOMPLETE"), "{stdout}");
        let s: serde_json::Value =
            serde_json::from_slice(&std::fs::read(d.path("s.json")).unwrap()).unwrap();
        assert!(
            s["log_error"]
                .as_str()
                .unwrap()
                .contains("No space left on device"),
            "{s}"
        );
        // The run itself went on to its end.
        assert!(s["ticks"].as_u64().unwrap() >= 40, "{s}");
        std::fs::remove_file(d.path("s.json")).unwrap();
    }
}

#[test]
fn duration_values_parse_and_are_refused_with_their_bound() {
    let d = Scratch::new("duration");
    for v in ["-1", "-0.5", "0", "nan", "inf", "86400.5", "1e9"] {
        let out = run_in(
            &d.0,
            &[
                "--sim",
                "--scenario",
                "example1",
                "--duration",
                v,
                "--log",
                "d.mcap",
            ],
        );
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{v}: {err}");
        assert!(err.contains("--duration"), "{v}: {err}");
        assert!(err.contains("at most 86400"), "{v}: {err}");
        assert!(!err.contains("unexpected argument"), "{v}: {err}");
        assert!(!d.path("d.mcap").exists());
    }
    // The bound in a configuration file too, naming the key.
    std::fs::write(d.path("long.toml"), "[sim]\nduration_s = 1e7\n").unwrap();
    let out = run_in(&d.0, &["--sim", "--config", "long.toml", "--log", "d.mcap"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("long.toml:2:1: `sim.duration_s`"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn a_config_that_is_a_device_or_too_large_is_refused_naming_the_file() {
    let d = Scratch::new("bigcfg");
    // 2 MiB of comments, over the 1 MiB bound.
    std::fs::write(d.path("big.toml"), "#".repeat(2 << 20)).unwrap();
    for (cfg, expect) in [
        ("/dev/zero", "not a regular file"),
        ("big.toml", "at most 1048576 bytes"),
        (".", "not a regular file"),
    ] {
        let t0 = Instant::now();
        let out = run_in(&d.0, &["--sim", "--config", cfg, "--log", "c.mcap"]);
        assert_eq!(out.status.code(), Some(2), "{cfg}: {}", stderr(&out));
        let err = stderr(&out);
        assert!(err.contains(cfg) && err.contains(expect), "{cfg}: {err}");
        assert!(t0.elapsed() < Duration::from_secs(10), "{cfg}");
    }
}

/// Copies the MCAP log `src` to `dst` (metadata, schemas and channels kept), passing every
/// message's JSON through `edit`, which may change it or drop it (false).
fn rewrite(
    src: &Path,
    dst: &Path,
    mut edit: impl FnMut(&str, usize, &mut serde_json::Value) -> bool,
) {
    let bytes = std::fs::read(src).unwrap();
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .create(std::io::BufWriter::new(std::fs::File::create(dst).unwrap()))
        .unwrap();
    for r in mcap::read::LinearReader::new(&bytes).unwrap() {
        if let mcap::records::Record::Metadata(m) = r.unwrap() {
            w.write_metadata(&m).unwrap();
        }
    }
    let mut channels = std::collections::BTreeMap::new();
    let mut seen = std::collections::BTreeMap::<String, usize>::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let topic = m.channel.topic.clone();
        let id = *channels.entry(topic.clone()).or_insert_with(|| {
            let s = m.channel.schema.as_ref().unwrap();
            let sid = w.add_schema(&s.name, &s.encoding, &s.data).unwrap();
            w.add_channel(sid, &topic, "json", &std::collections::BTreeMap::new())
                .unwrap()
        });
        let k = seen.entry(topic.clone()).or_default();
        let mut v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        let keep = edit(&topic, *k, &mut v);
        *k += 1;
        if keep {
            let data = serde_json::to_vec(&v).unwrap();
            w.write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: id,
                    sequence: m.sequence,
                    log_time: m.log_time,
                    publish_time: m.publish_time,
                },
                &data,
            )
            .unwrap();
        }
    }
    w.finish().unwrap();
}

fn replay_of(dir: &Path, log: &str) -> (Option<i32>, String, serde_json::Value) {
    let out = run_in(dir, &["replay", log, "--summary", "replay.json"]);
    let s = serde_json::from_slice(&std::fs::read(dir.join("replay.json")).unwrap()).unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned() + &stderr(&out),
        s,
    )
}

#[test]
fn replay_fails_unless_every_tick_is_paired() {
    // Before the fix, deleting 30 % of /control/command or negating the times still said
    // "identical", exit 0.
    let d = Scratch::new("pairing");
    for (scenario, duration) in [("example3", "2"), ("hover", "2")] {
        let inst = instance("pairing");
        let out = run_in(
            &d.0,
            &[
                "--sim",
                "--scenario",
                scenario,
                "--duration",
                duration,
                "--log",
                "run.mcap",
                "--instance",
                &inst,
            ],
        );
        // A 2 s hover does not complete its mission (exit 1); its log is what matters.
        assert!(matches!(out.status.code(), Some(0 | 1)), "{}", stderr(&out));
        // The untouched copy is identical (the rewrite itself changes nothing).
        rewrite(&d.path("run.mcap"), &d.path("copy.mcap"), |_, _, _| true);
        let (code, text, s) = replay_of(&d.0, "copy.mcap");
        assert_eq!(code, Some(0), "{scenario}: {text}");
        assert_eq!(s["unpaired"], 0);
        let ticks = s["compared"].as_u64().unwrap();
        assert_eq!(ticks, 400, "{scenario}");
        // 30 % of the commands deleted: every third-ish (k % 10 < 3).
        rewrite(&d.path("run.mcap"), &d.path("cut.mcap"), |topic, k, _| {
            topic != "/control/command" || k % 10 >= 3
        });
        let (code, text, s) = replay_of(&d.0, "cut.mcap");
        assert_eq!(code, Some(1), "{scenario}: {text}");
        assert_eq!(s["unpaired"].as_u64().unwrap(), 120, "{scenario}: {s}");
        assert!(text.contains("120 recorded ticks unpaired"), "{text}");
        // Negated times on the commands only: none pairs.
        rewrite(&d.path("run.mcap"), &d.path("neg.mcap"), |topic, _, v| {
            if topic == "/control/command" {
                let t = v["t"].as_f64().unwrap();
                v["t"] = serde_json::json!(-t - 1.0);
            }
            true
        });
        let (code, text, s) = replay_of(&d.0, "neg.mcap");
        assert_eq!(code, Some(1), "{scenario}: {text}");
        assert!(s["unpaired"].as_u64().unwrap() >= 400, "{scenario}: {s}");
        // Negated times on every topic: pairs, but the ticks run backwards.
        rewrite(&d.path("run.mcap"), &d.path("back.mcap"), |_, _, v| {
            if let Some(t) = v.get("t").and_then(serde_json::Value::as_f64) {
                v["t"] = serde_json::json!(-t - 1.0);
            }
            true
        });
        let (code, text, s) = replay_of(&d.0, "back.mcap");
        assert_eq!(code, Some(1), "{scenario}: {text}");
        assert!(
            s["unpaired"].as_u64().unwrap() + s["mismatches"].as_u64().unwrap() > 0,
            "{scenario}: {s}"
        );
    }
}

/// Flies `example3` for 3 s into `run.mcap` in `d` (instance named after `tag`) and returns
/// the log's bytes.
fn example3_log(d: &Scratch, tag: &str) -> Vec<u8> {
    let inst = instance(tag);
    let out = run_in(
        &d.0,
        &[
            "--sim",
            "--scenario",
            "example3",
            "--duration",
            "3",
            "--log",
            "run.mcap",
            "--instance",
            &inst,
        ],
    );
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    std::fs::read(d.path("run.mcap")).unwrap()
}

/// The file offset of the middle of each chunk's compressed records, in file order.
fn chunk_middles(bytes: &[u8]) -> Vec<usize> {
    mcap::read::LinearReader::new(bytes)
        .unwrap()
        .filter_map(|r| match r.unwrap() {
            mcap::records::Record::Chunk { data, .. } => bytes
                .windows(32)
                .position(|w| w == &data[..32])
                .map(|start| start + data.len() / 2),
            _ => None,
        })
        .collect()
}

#[test]
fn a_flipped_byte_is_corruption_and_a_cut_log_is_truncation() {
    // Before the fix chunk CRCs were not checked: one flipped byte mid-file replayed as
    // "log truncated ... identical", exit 0.
    let d = Scratch::new("crc");
    let bytes = example3_log(&d, "crc");
    // One bit in the middle of the first chunk's compressed records.
    let mid = chunk_middles(&bytes)[0];
    let mut flipped = bytes.clone();
    flipped[mid] ^= 0x01;
    std::fs::write(d.path("flipped.mcap"), &flipped).unwrap();
    let out = run_in(&d.0, &["replay", "flipped.mcap"]);
    let text = String::from_utf8_lossy(&out.stdout).into_owned() + &stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{text}");
    assert!(text.contains("corrupted"), "{text}");
    assert!(!text.contains("identical"), "{text}");
    // Cut at 60 %: the prefix replays, and says it was truncated.
    std::fs::write(d.path("cut.mcap"), &bytes[..bytes.len() * 3 / 5]).unwrap();
    let out = run_in(&d.0, &["replay", "cut.mcap"]);
    let text = String::from_utf8_lossy(&out.stdout).into_owned() + &stderr(&out);
    assert_eq!(out.status.code(), Some(0), "{text}");
    assert!(text.contains("log truncated"), "{text}");
}

#[test]
fn report_refuses_a_corrupted_log_and_draws_a_cut_one_saying_so() {
    // Before the fix `quadd report` ran no chunk check: a flipped byte mid-file drew the page
    // from whatever decoded ("cut short"), exit 0, and nothing on the terminal said so.
    let d = Scratch::new("reportcrc");
    let bytes = example3_log(&d, "reportcrc");
    // One bit in the middle of the second chunk's compressed records.
    let mid = chunk_middles(&bytes)[1];
    let mut flipped = bytes.clone();
    flipped[mid] ^= 0x01;
    std::fs::write(d.path("flipped.mcap"), &flipped).unwrap();
    let out = run_in(&d.0, &["report", "flipped.mcap", "-o", "flipped.html"]);
    let text = String::from_utf8_lossy(&out.stdout).into_owned() + &stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{text}");
    assert!(text.contains("corrupted"), "{text}");
    assert!(!text.contains("was cut short"), "{text}");
    assert!(
        !d.path("flipped.html").exists(),
        "no page for a corrupted log"
    );
    // Cut at 60 %: the page is drawn from the whole records, and both stderr and the page say
    // the log was cut short.
    std::fs::write(d.path("cut.mcap"), &bytes[..bytes.len() * 3 / 5]).unwrap();
    let out = run_in(&d.0, &["report", "cut.mcap", "-o", "cut.html"]);
    let text = String::from_utf8_lossy(&out.stdout).into_owned() + &stderr(&out);
    assert_eq!(out.status.code(), Some(0), "{text}");
    assert!(stderr(&out).contains("was cut short"), "{text}");
    let page = std::fs::read_to_string(d.path("cut.html")).unwrap();
    assert!(page.contains("was cut short"), "the page says so");
    // The complete log's page says nothing of the kind.
    let out = run_in(&d.0, &["report", "run.mcap", "-o", "run.html"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert!(!stderr(&out).contains("was cut short"));
    assert!(
        !std::fs::read_to_string(d.path("run.html"))
            .unwrap()
            .contains("was cut short")
    );
}

#[test]
fn calibrate_on_tiny_or_garbage_images_names_the_file_and_exits_2() {
    // Before the fix six 1x1 images gave OpenCV's raw `(-215:Assertion failed) blockSize % 2
    // == 1 && blockSize > 1 in function 'adaptiveThreshold'`, exit 1, naming no file.
    let pgm = |w: usize, h: usize| {
        let mut b = format!("P5\n{w} {h}\n255\n").into_bytes();
        b.extend((0..w * h).map(|k| (k * 37 % 251) as u8));
        b
    };
    for (case, bad, bytes) in [
        ("1x1", "a.pgm", pgm(1, 1)),
        ("10x10", "a.pgm", pgm(10, 10)),
        ("29x21", "a.pgm", pgm(29, 21)),
        ("garbage", "a.png", b"\x89PNG\r\n\x1a\n garbage".to_vec()),
        ("empty", "a.png", Vec::new()),
    ] {
        let d = Scratch::new("calib");
        std::fs::create_dir_all(d.path("images")).unwrap();
        std::fs::write(d.path("images").join(bad), &bytes).unwrap();
        for k in 0..5 {
            std::fs::write(d.path("images").join(format!("b{k}.pgm")), pgm(640, 480)).unwrap();
        }
        let out = run_in(
            &d.0,
            &[
                "calibrate",
                "--images",
                "images",
                "--board",
                "9x6",
                "--square",
                "0.03",
                "--out",
                "cam.yaml",
            ],
        );
        let text = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{case}: {text}");
        assert!(text.contains(bad), "{case}: names the file: {text}");
        assert!(!text.contains("Assertion"), "{case}: {text}");
        assert!(!d.path("cam.yaml").exists(), "{case}");
    }
}

#[test]
fn a_log_write_that_fails_mid_run_stops_recording_cleanly_and_the_prefix_replays() {
    // The disk cannot be filled unprivileged, so the file-size limit stands in for it:
    // RLIMIT_FSIZE = 1 MiB in the child (SIGXFSZ ignored, so the write fails instead of the
    // process dying) makes the log's write fail mid-run with EFBIG ("File too large") — the
    // same failing write(2) as ENOSPC, with another errno. The /dev/full test above covers
    // ENOSPC's own message. 1 MiB is above what the paper example's iceoryx2 segments need
    // (they are files in /dev/shm, under the same limit) and 40 % of its 2.5 MB log.
    use std::os::unix::process::CommandExt as _;
    let d = Scratch::new("fsize");
    let inst = instance("fsize");
    std::fs::write(d.path("c.toml"), "[log]\nchunk_size_bytes = 4096\n").unwrap();
    let mut cmd = quadd();
    cmd.current_dir(&d.0).args([
        "--sim",
        "--scenario",
        "example2",
        "--config",
        "c.toml",
        "--log",
        "run.mcap",
        "--summary",
        "s.json",
        "--instance",
        &inst,
    ]);
    // SAFETY: only async-signal-safe calls (signal, setrlimit) between fork and exec.
    unsafe {
        cmd.pre_exec(|| {
            libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
            let lim = libc::rlimit {
                rlim_cur: 1 << 20,
                rlim_max: 1 << 20,
            };
            if libc::setrlimit(libc::RLIMIT_FSIZE, &raw const lim) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let out = cmd.output().unwrap();
    let err = stderr(&out);
    // The run failed (exit 1) and said so as it happened, naming the file and the cause ...
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("run.mcap: File too large"), "{err}");
    assert!(err.contains("recording stopped"), "{err}");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("LOG INCOMPLETE"), "{stdout}");
    // ... flew to its end (20 s at 200 Hz) and still wrote the summary with the log error ...
    let s: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.path("s.json")).unwrap()).unwrap();
    assert!(
        s["log_error"].as_str().unwrap().contains("File too large"),
        "{s}"
    );
    assert_eq!(s["ticks"].as_u64(), Some(4000), "{s}");
    // ... and the log stops at the limit as a cut, not a damaged, file: its prefix replays
    // identically and says it was truncated.
    assert_eq!(
        std::fs::metadata(d.path("run.mcap")).unwrap().len(),
        1 << 20
    );
    let (code, text, r) = replay_of(&d.0, "run.mcap");
    assert_eq!(code, Some(0), "{text}");
    assert!(text.contains("log truncated"), "{text}");
    assert_eq!(r["mismatches"], 0, "{r}");
    assert!(r["compared"].as_u64().unwrap() > 1000, "{r}");
    assert_eq!(r["unpaired"], 0, "{r}");
}

#[test]
fn a_service_left_unfinished_by_a_killed_quadd_does_not_block_the_instance() {
    // A quadd SIGKILLed while iceoryx2 was creating one of its services leaves that service's
    // static configuration at its creation permissions (0600) forever; before the fix every
    // later run of the instance failed at start, exit 1 and no log:
    // `iceoryx2: opening service quadd/<instance>/control/command: …(HangsInCreation)` (the
    // soak script's unexplained "runs killed before any log"). The state is made exactly: the
    // finished configuration of a live run's service, put back after the run at 0600.
    use std::os::unix::fs::PermissionsExt as _;
    let d = Scratch::new("unfinished");
    let inst = instance("unfinished");
    let services = Path::new("/tmp/iceoryx2/services");
    let own = format!("service_name = \"quadd/{inst}/control/command\"");
    let find = || {
        std::fs::read_dir(services).ok()?.flatten().find_map(|e| {
            let text = std::fs::read_to_string(e.path()).ok()?;
            text.lines().any(|l| l == own).then(|| (e.path(), text))
        })
    };
    let mut child = quadd()
        .current_dir(&d.0)
        .args([
            "--sim",
            "--realtime",
            "--quiet",
            "--scenario",
            "example1",
            "--log",
            "a.mcap",
        ])
        .args(["--instance", &inst])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    let (path, text) = loop {
        if let Some(found) = find() {
            break found;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "the service never appeared"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    // SAFETY: plain kill(2) on our own child.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGTERM) }, 0);
    assert!(child.wait().unwrap().success() || find().is_none());
    assert!(find().is_none(), "a finished run removes its services");
    std::fs::write(&path, &text).unwrap();
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).unwrap();
    // The next run of the instance, started at once (as the soak script restarts a killed
    // run: the file is younger than iceoryx2's 1 s creation time-out, which the cleanup
    // waits out), removes it, says so, and flies.
    let out = run_in(
        &d.0,
        &short_sim(&inst, &["--log", "b.mcap", "--summary", "s.json"]),
    );
    let err = stderr(&out);
    let _ = std::fs::remove_file(&path);
    assert_eq!(out.status.code(), Some(0), "{err}");
    assert!(
        err.contains("removed 1 iceoryx2 service(s) of instance"),
        "{err}"
    );
    assert!(finished_estimates(&d.path("b.mcap")).unwrap() > 0);
}
