//! SIGINT during `--realtime` finishes the MCAP; SIGKILL leaves a readable prefix.

use std::process::Stdio;
use std::time::Duration;

use crate::support::{TempDir, instance, quadd, read_mcap};

/// Waits until the run's log holds at least `bytes` bytes (at most 60 s): the recorder starts
/// after the signal handlers are installed, and a loaded machine can take seconds to get there,
/// so a fixed sleep would signal a process that has no handler yet.
fn wait_for_log(dir: &TempDir, bytes: u64) {
    let t0 = std::time::Instant::now();
    while std::fs::metadata(dir.path("rt.mcap")).map_or(0, |m| m.len()) < bytes {
        assert!(
            t0.elapsed() < Duration::from_mins(1),
            "the run did not write {bytes} bytes of log within 60 s"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The log times of the `/estimate/state` messages a linear reader gets from `bytes` (a log
/// that may be cut short).
fn estimate_times(bytes: &[u8]) -> Vec<u64> {
    let Ok(stream) =
        mcap::MessageStream::new_with_options(bytes, mcap::read::Options::IgnoreEndMagic.into())
    else {
        return Vec::new();
    };
    let mut times = Vec::new();
    for m in stream {
        let Ok(m) = m else { break };
        if m.channel.topic == "/estimate/state" {
            times.push(m.log_time);
        }
    }
    times
}

fn start(dir: &TempDir, tag: &str) -> std::process::Child {
    start_as(dir, &instance(tag))
}

fn start_as(dir: &TempDir, inst: &str) -> std::process::Child {
    quadd()
        .current_dir(&dir.0)
        .args([
            "--sim",
            "--realtime",
            "--scenario",
            "example3",
            "--log",
            "rt.mcap",
            "--instance",
            inst,
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

#[test]
fn sigint_during_realtime_leaves_a_finished_valid_mcap() {
    let dir = TempDir::new("sigint");
    let child = start(&dir, "sigint");
    wait_for_log(&dir, 1);
    std::thread::sleep(Duration::from_millis(1500));
    // SAFETY: plain kill(2) on our own child.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGINT) }, 0);
    let out = child.wait_with_output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("stopped by signal 2"));
    // The strict reader needs the summary and end magic: the file was finished.
    let bytes = std::fs::read(dir.path("rt.mcap")).unwrap();
    assert!(mcap::Summary::read(&bytes).unwrap().is_some());
    let log = read_mcap(&dir.path("rt.mcap"));
    let n = log["/estimate/state"].len();
    // Up to the signal: about 1.5 s at 200 Hz (300), far less than the 20 s scenario (4000).
    // The lower bound is loose on purpose: on a loaded machine start-up eats into the 1.5 s and
    // the real-time clock skips missed releases (72 ticks were seen under a parallel benchmark).
    assert!((20..=600).contains(&n), "{n}");
    assert_eq!(log["/control/command"].len(), n);
    assert!(
        log["/events"]
            .iter()
            .any(|m| String::from_utf8_lossy(&m.data).contains("stop_requested"))
    );
}

#[test]
fn sigkill_leaves_a_readable_prefix() {
    let dir = TempDir::new("sigkill");
    let inst = instance("sigkill");
    let mut child = start_as(&dir, &inst);
    // At least one flushed chunk of messages beyond the header (a loaded machine can take
    // seconds to get there), then half a second more.
    let t0 = std::time::Instant::now();
    while estimate_times(&std::fs::read(dir.path("rt.mcap")).unwrap_or_default()).is_empty() {
        assert!(
            t0.elapsed() < Duration::from_mins(1),
            "no chunk flushed in 60 s"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(500));
    child.kill().unwrap();
    child.wait().unwrap();
    let bytes = std::fs::read(dir.path("rt.mcap")).unwrap();
    // No summary, no end magic ...
    assert!(!bytes.ends_with(mcap::MAGIC));
    // ... but a linear reader gets every message of the flushed chunks, in order.
    let times = estimate_times(&bytes);
    // ~2 s at 200 Hz were computed; chunks are flushed at least every second (loose bound: a
    // loaded machine computes fewer ticks in real time, see the SIGINT test).
    assert!(times.len() >= 20, "{}", times.len());
    for w in times.windows(2) {
        assert_eq!(w[1] - w[0], 5_000_000);
    }
    assert_eq!(times[0], 0);
    // And replay accepts the prefix.
    let out = quadd()
        .current_dir(&dir.0)
        .args(["replay", "rt.mcap"])
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("truncated"));

    // The killed process left its iceoryx2 node behind: the next quadd with the same instance
    // removes it and runs (it is not mistaken for a live instance).
    let out = quadd()
        .current_dir(&dir.0)
        .args([
            "--sim",
            "--scenario",
            "example1",
            "--duration",
            "0.1",
            "--log",
            "again.mcap",
            "--instance",
            &inst,
        ])
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // Whichever quadd started first after the kill (this one, or one of a parallel test:
    // the cleanup covers every dead quadd node) removed the dead node's resources.
    let mut dead = 0;
    iceoryx2::prelude::Node::<iceoryx2::prelude::ipc::Service>::list(
        iceoryx2::prelude::Config::global_config(),
        |state| {
            if let iceoryx2::prelude::NodeState::Dead(view) = state {
                use iceoryx2::node::NodeView;
                if view
                    .details()
                    .as_ref()
                    .is_some_and(|d| d.name().as_str() == format!("quadd/{inst}"))
                {
                    dead += 1;
                }
            }
            iceoryx2::prelude::CallbackProgression::Continue
        },
    )
    .unwrap();
    assert_eq!(dead, 0, "the killed node's resources are still there");
}

#[test]
fn a_second_quadd_with_a_live_instance_name_is_refused_and_another_name_runs_alongside() {
    let dir = TempDir::new("twice");
    let inst = instance("twice");
    let first = start_as(&dir, &inst);
    std::thread::sleep(Duration::from_millis(500));
    let same = quadd()
        .current_dir(&dir.0)
        .args([
            "--sim",
            "--scenario",
            "example1",
            "--duration",
            "0.1",
            "--log",
            "b.mcap",
            "--instance",
            &inst,
        ])
        .output()
        .unwrap();
    assert_eq!(same.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&same.stderr).contains("already running"));
    let other = quadd()
        .current_dir(&dir.0)
        .args([
            "--sim",
            "--scenario",
            "example1",
            "--duration",
            "0.1",
            "--log",
            "c.mcap",
            "--instance",
            &instance("other"),
        ])
        .output()
        .unwrap();
    assert_eq!(
        other.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&other.stderr)
    );
    // SAFETY: plain kill(2) on our own child.
    assert_eq!(unsafe { libc::kill(first.id() as i32, libc::SIGTERM) }, 0);
    let out = first.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(0));
    assert!(String::from_utf8_lossy(&out.stdout).contains("stopped by signal 15"));
}

/// The signal mask bits of SIGHUP, SIGINT and SIGTERM (signal n is bit n − 1, proc(5)).
const STOP_BITS: u64 = (1 << 0) | (1 << 1) | (1 << 14);

/// `field` (`SigBlk`, `SigCgt`) of /proc/`pid`/status as a mask; `None` once the process is
/// gone.
fn signal_mask(pid: u32, field: &str) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with(field))?;
    u64::from_str_radix(line.split_whitespace().nth(1)?, 16).ok()
}

#[test]
fn a_signal_during_the_start_up_stops_the_run_cleanly_with_its_log_and_summary() {
    // GIVEN `quadd --sim` just started: the launcher has blocked the stop signals, and
    // quadd-main's handlers are usually not in yet (the dynamic loader maps OpenCV's ~240
    // libraries first, 0.1-0.3 s)
    let dir = TempDir::new("early");
    let mut early = 0;
    for (k, sig) in [libc::SIGTERM, libc::SIGINT, libc::SIGHUP]
        .into_iter()
        .enumerate()
    {
        let log = format!("e{k}.mcap");
        let summary = format!("e{k}.json");
        let child = quadd()
            .current_dir(&dir.0)
            .args([
                "--sim",
                "--log",
                &log,
                "--summary",
                &summary,
                "--instance",
                &instance("early"),
            ])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let pid = child.id();
        // Its first instructions block the signals (SigBlk), or the handlers are in (SigCgt).
        let t0 = std::time::Instant::now();
        loop {
            let blk = signal_mask(pid, "SigBlk").unwrap_or(0);
            let cgt = signal_mask(pid, "SigCgt").unwrap_or(0);
            if blk & STOP_BITS == STOP_BITS || cgt & STOP_BITS == STOP_BITS {
                early += usize::from(cgt & STOP_BITS != STOP_BITS);
                break;
            }
            assert!(t0.elapsed() < Duration::from_secs(30), "never blocked");
            std::thread::yield_now();
        }
        // WHEN a stop signal arrives at once
        // SAFETY: kill(2) on our own child's pid.
        assert_eq!(unsafe { libc::kill(pid as i32, sig) }, 0);
        let out = child.wait_with_output().unwrap();
        // THEN it is held until the handler is in, and the run stops as a signal stops it:
        // exit 0, the log finished, the summary written (it used to die with 128 + signal,
        // no message, no log)
        let text = format!(
            "signal {sig}\nstdout:\n{}\nstderr:\n{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        assert_eq!(out.status.code(), Some(0), "{text}");
        assert!(
            String::from_utf8_lossy(&out.stdout).contains(&format!("stopped by signal {sig}")),
            "{text}"
        );
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.path(&summary)).unwrap()).unwrap();
        assert_eq!(s["stop"], format!("signal {sig}"), "{s}");
        read_mcap(&dir.path(&log));
    }
    // (how many of the three arrived before the handlers: the window the launcher covers)
    eprintln!("{early} of 3 signals arrived before quadd-main's handlers were installed");
}
