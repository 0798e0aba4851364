//! The live status line: a real-time run whose stderr is a terminal refreshes one line in place
//! (`\r`, at most 10 Hz, time increasing) and erases it before the summary; with stderr to a
//! file, or with `--quiet`, nothing of it appears.

use std::io::Read as _;
use std::os::fd::{FromRawFd as _, OwnedFd};
use std::process::Stdio;
use std::time::Instant;

use crate::support::{TempDir, instance, quadd};

/// A pseudo-terminal: (master, slave).
fn openpty() -> (OwnedFd, OwnedFd) {
    let (mut master, mut slave) = (-1, -1);
    // SAFETY: two writable ints; no name, termios or window size requested.
    let rc = unsafe {
        libc::openpty(
            &raw mut master,
            &raw mut slave,
            std::ptr::null_mut(),
            std::ptr::null(),
            std::ptr::null(),
        )
    };
    assert_eq!(rc, 0, "openpty: {}", std::io::Error::last_os_error());
    // SAFETY: openpty returned two fresh descriptors that we now own.
    unsafe { (OwnedFd::from_raw_fd(master), OwnedFd::from_raw_fd(slave)) }
}

/// `quadd --sim --scenario hover --realtime --duration 2 [extra]` with stderr on `stderr`;
/// returns the wall time of the run [s].
fn run_hover(dir: &TempDir, stderr: Stdio, extra: &[&str]) -> f64 {
    let inst = instance("status");
    let mut args = vec![
        "--sim",
        "--scenario",
        "hover",
        "--realtime",
        "--duration",
        "2",
        "--log",
        "s.mcap",
        "--instance",
        &inst,
    ];
    args.extend_from_slice(extra);
    let t0 = Instant::now();
    let out = quadd()
        .current_dir(&dir.0)
        .args(&args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(stderr)
        .output()
        .unwrap();
    let wall = t0.elapsed().as_secs_f64();
    // Two seconds never complete the hover hold: exit 1 (mission not met) is the normal end.
    assert!(matches!(out.status.code(), Some(0 | 1)), "{out:?}");
    let summary = String::from_utf8_lossy(&out.stdout);
    assert!(summary.contains("scenario hover"), "{summary}");
    assert!(
        !summary.contains('\r'),
        "status line on stdout: {summary:?}"
    );
    wall
}

/// Runs the hover with stderr on a fresh pty; returns what the terminal received and the wall
/// time.
fn run_on_pty(extra: &[&str]) -> (String, f64) {
    let dir = TempDir::new("status");
    let (master, slave) = openpty();
    let reader = std::thread::spawn(move || {
        let mut f = std::fs::File::from(master);
        let mut out = Vec::new();
        let mut buf = [0u8; 4096];
        // Reading the master ends with EIO once every slave descriptor is closed.
        while let Ok(n) = f.read(&mut buf) {
            if n == 0 {
                break;
            }
            out.extend_from_slice(&buf[..n]);
        }
        String::from_utf8_lossy(&out).into_owned()
    });
    let wall = run_hover(&dir, Stdio::from(slave), extra);
    (reader.join().unwrap(), wall)
}

/// The status refreshes in `tty`: the `quadd t <seconds> s ...` segments between `\r`s.
fn refreshes(tty: &str) -> Vec<(f64, String)> {
    tty.split('\r')
        .filter_map(|seg| {
            let rest = seg.strip_prefix("quadd t ")?;
            let t: f64 = rest.split_whitespace().next()?.parse().ok()?;
            Some((t, seg.to_string()))
        })
        .collect()
}

#[test]
fn on_a_terminal_the_status_line_refreshes_at_most_10_hz_and_is_erased_at_the_end() {
    let (tty, wall) = run_on_pty(&[]);
    let r = refreshes(&tty);
    // Several distinct refreshes with increasing simulated time ...
    assert!(r.len() >= 5, "{} refreshes in {tty:?}", r.len());
    for w in r.windows(2) {
        assert!(
            w[1].0 > w[0].0,
            "time not increasing: {:?} then {:?}",
            w[0].1,
            w[1].1
        );
    }
    assert!(r.last().unwrap().0 >= 1.0, "{:?}", r.last());
    // ... never more often than every 100 ms of wall time ...
    assert!(
        r.len() as f64 <= wall * 10.0 + 1.0,
        "{} refreshes in {wall:.2} s",
        r.len()
    );
    // ... each showing the phase, the mode, the altitude, the marker and the misses, and
    // erasing the rest of the line.
    let last = &r.last().unwrap().1;
    for part in [" | mode ", " | h ", " m | marker ", " | misses "] {
        assert!(last.contains(part), "{last:?} lacks {part:?}");
    }
    assert!(last.ends_with("\x1b[K"), "{last:?}");
    // The line is erased once the run ends: the terminal's last status write is `\r` + erase.
    let after = &tty[tty.rfind("quadd t ").unwrap()..];
    assert!(after.contains("\r\x1b[K"), "not erased: {after:?}");
}

#[test]
fn with_stderr_to_a_file_there_is_no_status_line() {
    let dir = TempDir::new("status-file");
    let path = dir.path("stderr.txt");
    let file = std::fs::File::create(&path).unwrap();
    run_hover(&dir, Stdio::from(file), &[]);
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(
        !text.contains('\r') && !text.contains("quadd t "),
        "{text:?}"
    );
}

#[test]
fn quiet_silences_the_status_line_on_a_terminal() {
    let (tty, _) = run_on_pty(&["--quiet"]);
    assert!(refreshes(&tty).is_empty(), "{tty:?}");
    assert!(!tty.contains("quadd t "), "{tty:?}");
}
