//! The live status line of a real-time run: one line on stderr, rewritten in place (`\r`) at
//! most every [`REFRESH_NS`] (10 Hz), showing the time, the mission phase, the control mode,
//! the altitude, whether the marker is seen, the link state (hardware) and the deadline misses.
//! It is shown only when the run is paced on the wall clock (`--realtime`, `--hardware`),
//! stderr is a terminal and `--quiet` was not given; the line is erased when the
//! [`StatusLine`] drops, so the run's summary replaces it.
//!
//! # How a loop calls it
//!
//! ```text
//! let mut status = StatusLine::new(clock.is_realtime());   // once, before the loop
//! for k in .. {
//!     let start = clock.wait_for_tick(k);
//!     … the tick's stages …
//!     let end = monotonic_ns();
//!     … publish, record …
//!     status.maybe_show(end, || StatusSnapshot { t_s: t, … });   // once per tick
//! }
//! // `status` drops when the loop's function returns (also on `?`), erasing the line before
//! // the caller prints the summary.
//! ```
//!
//! `now_ns` is the monotonic time [ns] the tick already read (no extra clock read). The
//! closure is only called when a refresh is due, so building the snapshot costs nothing on the
//! other ticks. When disabled, or within [`REFRESH_NS`] of the last refresh, `maybe_show` does
//! no allocation and no system call: one branch and one comparison. A refresh formats into a
//! buffer allocated once by [`StatusLine::new`], asks `poll` (timeout 0) whether stderr takes
//! bytes without blocking and issues one `write(2)`; a stderr that is full, closed or gone is
//! skipped and never an error or a panic (Rust ignores SIGPIPE, so a closed pipe is `EPIPE`).
//!
//! Whether the line may be shown at all is set once per process by the binary
//! ([`allow`], from `--quiet`); a library caller that never calls [`allow`] gets no output.
//!
//! Hooked in the daemon's observer of the one stepper ([`crate::observer::DaemonObserver`],
//! which every `--sim` scenario and `--hardware` use): one `StatusLine::new` when the observer
//! is made and one `maybe_show` per tick, marked `// Status line`.

use std::fmt::Write as _;
use std::sync::atomic::{AtomicBool, Ordering};

/// Minimum time between two refreshes [ns] (10 Hz).
pub const REFRESH_NS: u64 = 100_000_000;

/// Longest line written [bytes] (the buffer's capacity; a longer line is cut).
const LINE_CAPACITY: usize = 160;

static ALLOWED: AtomicBool = AtomicBool::new(false);

/// Allows (or forbids) the status line for this process. The binary calls it once with
/// `!--quiet`; the default is forbidden.
pub fn allow(allowed: bool) {
    ALLOWED.store(allowed, Ordering::Relaxed);
}

/// The status line's name of a link state.
pub fn link_name(state: quadd_link::LinkState) -> &'static str {
    match state {
        quadd_link::LinkState::Connecting => "connecting",
        quadd_link::LinkState::Up => "up",
        quadd_link::LinkState::Degraded => "DEGRADED",
        quadd_link::LinkState::Lost => "LOST",
    }
}

/// What the status line shows, built by the loop only when a refresh is due.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StatusSnapshot {
    /// Time since the start of the run [s] (simulated in `--sim`, flown on hardware).
    pub t_s: f64,
    /// The mission phase (e.g. `hover`, `descend`), empty when the run has none.
    pub phase: &'static str,
    /// Control mode: 1 (Lemma 1 + 2) or 2 (linear state feedback); 0 when unknown.
    pub mode: u32,
    /// Altitude h = −z of the estimate [m] (NED z, so above the start point or the pad).
    pub altitude_m: f64,
    /// Whether the marker is seen now; `None` when the run has no camera.
    pub marker_seen: Option<bool>,
    /// The vehicle link's state (`up`, `degraded`, …); `None` without a link (simulation).
    pub link: Option<&'static str>,
    /// Deadline misses since the start.
    pub deadline_misses: u64,
}

/// The status line of one run (see the module documentation for how a loop calls it).
#[derive(Debug)]
pub struct StatusLine {
    enabled: bool,
    /// Monotonic time of the last refresh [ns]; `None` before the first.
    last_ns: Option<u64>,
    buf: String,
    /// Whether a line is on the terminal (to erase on drop).
    shown: bool,
    /// Refreshes written.
    refreshes: u64,
    /// Where the line goes: stderr (a test writes into a pipe).
    fd: libc::c_int,
}

impl StatusLine {
    /// The status line of a run paced on the wall clock when `realtime`: enabled when the
    /// process allows it ([`allow`]) and stderr is a terminal.
    pub fn new(realtime: bool) -> Self {
        // SAFETY: isatty only inspects file descriptor 2.
        let tty = unsafe { libc::isatty(libc::STDERR_FILENO) } == 1;
        Self::on_fd(
            realtime && tty && ALLOWED.load(Ordering::Relaxed),
            libc::STDERR_FILENO,
        )
    }

    /// A status line that never shows anything.
    pub fn disabled() -> Self {
        Self::on_fd(false, libc::STDERR_FILENO)
    }

    fn on_fd(enabled: bool, fd: libc::c_int) -> Self {
        Self {
            fd,
            enabled,
            last_ns: None,
            buf: if enabled {
                String::with_capacity(LINE_CAPACITY + 16)
            } else {
                String::new()
            },
            shown: false,
            refreshes: 0,
        }
    }

    /// Whether this line shows anything.
    pub fn is_enabled(&self) -> bool {
        self.enabled
    }

    /// Refreshes written so far.
    pub fn refreshes(&self) -> u64 {
        self.refreshes
    }

    /// Shows `snapshot()` if enabled and at least [`REFRESH_NS`] passed since the last refresh
    /// (`now_ns`: monotonic time [ns]); otherwise does nothing, without allocating or calling
    /// the system.
    #[inline]
    pub fn maybe_show(&mut self, now_ns: u64, snapshot: impl FnOnce() -> StatusSnapshot) {
        if !self.enabled {
            return;
        }
        if let Some(last) = self.last_ns
            && now_ns.saturating_sub(last) < REFRESH_NS
        {
            return;
        }
        self.last_ns = Some(now_ns);
        self.format(&snapshot());
        if write_nonblocking(self.fd, self.buf.as_bytes()) {
            self.shown = true;
            self.refreshes += 1;
        }
    }

    /// The text of one refresh: `\r`, the fields, and "erase to the end of the line".
    fn format(&mut self, s: &StatusSnapshot) {
        self.buf.clear();
        let _ = write!(self.buf, "\rquadd t {:7.2} s", s.t_s);
        if !s.phase.is_empty() {
            let _ = write!(self.buf, " | {}", s.phase);
        }
        if s.mode != 0 {
            let _ = write!(self.buf, " | mode {}", s.mode);
        }
        let _ = write!(self.buf, " | h {:+6.2} m", s.altitude_m);
        if let Some(seen) = s.marker_seen {
            self.buf.push_str(if seen {
                " | marker seen"
            } else {
                " | marker --"
            });
        }
        if let Some(link) = s.link {
            let _ = write!(self.buf, " | link {link}");
        }
        let _ = write!(self.buf, " | misses {}", s.deadline_misses);
        if self.buf.len() > LINE_CAPACITY {
            let mut cut = LINE_CAPACITY;
            while !self.buf.is_char_boundary(cut) {
                cut -= 1;
            }
            self.buf.truncate(cut);
        }
        self.buf.push_str("\x1b[K");
    }

    /// Erases the line (the summary follows on a clean line). Called by `drop`.
    pub fn clear(&mut self) {
        if self.shown {
            write_nonblocking(self.fd, b"\r\x1b[K");
            self.shown = false;
        }
    }
}

impl Drop for StatusLine {
    fn drop(&mut self) {
        self.clear();
    }
}

/// Writes `bytes` to `fd` if it takes them without blocking; true when all were written.
fn write_nonblocking(fd: libc::c_int, bytes: &[u8]) -> bool {
    let mut pfd = libc::pollfd {
        fd,
        events: libc::POLLOUT,
        revents: 0,
    };
    // SAFETY: one valid pollfd, timeout 0 (never blocks).
    let ready = unsafe { libc::poll(&raw mut pfd, 1, 0) };
    if ready != 1 || pfd.revents & libc::POLLOUT == 0 {
        return false;
    }
    // SAFETY: `bytes` is a valid buffer of `bytes.len()` bytes; errors are only counted.
    let n = unsafe { libc::write(fd, bytes.as_ptr().cast(), bytes.len()) };
    n == bytes.len() as isize
}

#[cfg(test)]
mod tests {
    use super::*;

    fn snap(t: f64) -> StatusSnapshot {
        StatusSnapshot {
            t_s: t,
            phase: "hover",
            mode: 2,
            altitude_m: 1.5,
            marker_seen: Some(true),
            link: Some("up"),
            deadline_misses: 3,
        }
    }

    /// A pipe: (read end, write end).
    fn pipe() -> (libc::c_int, libc::c_int) {
        let mut fds = [0; 2];
        // SAFETY: `fds` has room for the two descriptors.
        assert_eq!(unsafe { libc::pipe(fds.as_mut_ptr()) }, 0);
        (fds[0], fds[1])
    }

    fn read_all(fd: libc::c_int) -> String {
        let mut out = Vec::new();
        let mut buf = [0u8; 4096];
        loop {
            // SAFETY: `buf` is writable for its length.
            let n = unsafe { libc::read(fd, buf.as_mut_ptr().cast(), buf.len()) };
            if n <= 0 {
                break;
            }
            out.extend_from_slice(&buf[..n as usize]);
        }
        String::from_utf8(out).unwrap()
    }

    #[test]
    fn a_refresh_shows_every_field_and_erases_the_rest_of_the_line() {
        let mut s = StatusLine::on_fd(true, -1);
        s.format(&snap(12.345));
        assert_eq!(
            s.buf,
            "\rquadd t   12.35 s | hover | mode 2 | h  +1.50 m | marker seen | link up | \
             misses 3\x1b[K"
        );
        let mut sim = snap(1.0);
        sim.marker_seen = None;
        sim.link = None;
        sim.phase = "";
        s.format(&sim);
        assert_eq!(
            s.buf,
            "\rquadd t    1.00 s | mode 2 | h  +1.50 m | misses 3\x1b[K"
        );
    }

    #[test]
    fn disabled_never_builds_a_snapshot() {
        let mut s = StatusLine::disabled();
        for k in 0..100 {
            s.maybe_show(k * REFRESH_NS, || panic!("snapshot built while disabled"));
        }
        assert_eq!(s.refreshes(), 0);
        assert_eq!(s.buf.capacity(), 0);
    }

    #[test]
    fn refreshes_at_most_every_100_ms_and_erases_the_line_on_drop() {
        let (r, w) = pipe();
        let mut s = StatusLine::on_fd(true, w);
        let mut built = 0;
        // 2 s of 5 ms ticks: 20 refreshes (t = 0, 0.1, ..., 1.9 s).
        for k in 0..400u64 {
            s.maybe_show(k * 5_000_000, || {
                built += 1;
                snap(k as f64 * 0.005)
            });
        }
        assert_eq!(built, 20);
        assert_eq!(s.refreshes(), 20);
        drop(s);
        // SAFETY: closing our own write end, so the read below sees end of file.
        unsafe { libc::close(w) };
        let text = read_all(r);
        // SAFETY: our own read end.
        unsafe { libc::close(r) };
        let updates: Vec<&str> = text.split('\r').filter(|u| !u.is_empty()).collect();
        assert_eq!(updates.len(), 21, "{text:?}");
        assert!(
            updates[0].starts_with("quadd t    0.00 s"),
            "{}",
            updates[0]
        );
        assert!(
            updates[19].starts_with("quadd t    1.90 s"),
            "{}",
            updates[19]
        );
        assert_eq!(updates[20], "\x1b[K");
    }

    #[test]
    fn a_closed_reader_is_ignored() {
        let (r, w) = pipe();
        // SAFETY: closing our own read end: writes now fail with EPIPE (SIGPIPE is ignored).
        unsafe { libc::close(r) };
        let mut s = StatusLine::on_fd(true, w);
        s.maybe_show(0, || snap(0.0));
        assert_eq!(s.refreshes(), 0);
        drop(s);
        // SAFETY: our own write end.
        unsafe { libc::close(w) };
    }
}
