//! A progress line on stderr for long batch work (`quadd convert`, `quadd replay`).
//!
//! Drawn only when stderr is a terminal; anything else (a pipe, a file, a test harness) gets
//! no byte of it, so the commands' output is the same with and without it. The line appears
//! only once the work has run for [`FIRST_DRAW`] (short work prints nothing), is redrawn at
//! most every [`REDRAW`] with `\r`, and is erased by [`Progress::finish`] (or on drop), before
//! the command prints its summary. When disabled, [`Progress::update`] is one branch.

use std::io::{IsTerminal, Write};
use std::time::{Duration, Instant};

/// Work shorter than this draws nothing.
pub const FIRST_DRAW: Duration = Duration::from_millis(500);
/// Shortest time between two redraws.
pub const REDRAW: Duration = Duration::from_millis(200);
/// Width of the bar [characters].
const BAR: usize = 30;

/// What the progress counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unit {
    /// Input bytes (shown in MB and MB/s).
    Bytes,
    /// Seconds of log time (shown in s and as a multiple of real time).
    LogSeconds,
}

/// The progress line of one piece of work (see the [module docs](self)).
#[derive(Debug)]
pub struct Progress {
    label: &'static str,
    unit: Unit,
    total: Option<f64>,
    start: Instant,
    last: Option<Instant>,
    on: bool,
}

impl Progress {
    /// A line labelled `label` for work of `total` (in `unit`; `None`: unknown, no bar),
    /// shown when stderr is a terminal.
    pub fn new(label: &'static str, unit: Unit, total: Option<f64>) -> Self {
        Self::with_output(label, unit, total, std::io::stderr().is_terminal())
    }

    /// As [`Progress::new`], drawn only if `on`.
    pub fn with_output(label: &'static str, unit: Unit, total: Option<f64>, on: bool) -> Self {
        Self {
            label,
            unit,
            total: total.filter(|t| t.is_finite() && *t > 0.0),
            start: Instant::now(),
            last: None,
            on,
        }
    }

    /// `done` of the total is done; redraws when due.
    pub fn update(&mut self, done: f64) {
        if !self.on {
            return;
        }
        let now = Instant::now();
        let due = match self.last {
            None => now.duration_since(self.start) >= FIRST_DRAW,
            Some(l) => now.duration_since(l) >= REDRAW,
        };
        if !due {
            return;
        }
        self.last = Some(now);
        let line = self.line(done, now.duration_since(self.start).as_secs_f64());
        let mut err = std::io::stderr().lock();
        // A stderr that fails is not worth failing the work for.
        let _ = err.write_all(line.as_bytes()).and_then(|()| err.flush());
    }

    /// The text of the line after `elapsed_s` [s] with `done` done.
    fn line(&self, done: f64, elapsed_s: f64) -> String {
        let rate = done / elapsed_s.max(1e-9);
        let bar = match self.total {
            Some(total) => {
                let frac = (done / total).clamp(0.0, 1.0);
                let filled = ((frac * BAR as f64) as usize).min(BAR);
                format!(
                    "[{}{}] {:5.1}%  ",
                    "#".repeat(filled),
                    " ".repeat(BAR - filled),
                    frac * 100.0
                )
            }
            None => String::new(),
        };
        let amount = match (self.unit, self.total) {
            (Unit::Bytes, Some(t)) => format!(
                "{:.1}/{:.1} MB  {:.0} MB/s",
                done * 1e-6,
                t * 1e-6,
                rate * 1e-6
            ),
            (Unit::Bytes, None) => format!("{:.1} MB  {:.0} MB/s", done * 1e-6, rate * 1e-6),
            (Unit::LogSeconds, Some(t)) => format!("t = {done:.1}/{t:.1} s  {rate:.0}x real time"),
            (Unit::LogSeconds, None) => format!("t = {done:.1} s  {rate:.0}x real time"),
        };
        format!("\r{} {bar}{amount} ", self.label)
    }

    /// Erases the line if it was drawn.
    pub fn finish(&mut self) {
        if self.on && self.last.is_some() {
            let mut err = std::io::stderr().lock();
            let _ = write!(err, "\r{}\r", " ".repeat(80)).and_then(|()| err.flush());
        }
        self.last = None;
        self.on = false;
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        self.finish();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_line_shows_the_fraction_and_the_rate_and_stays_within_a_terminal_line() {
        let p = Progress::with_output("convert", Unit::Bytes, Some(100e6), false);
        let l = p.line(25e6, 0.5);
        assert!(l.starts_with("\rconvert [#######"), "{l}");
        assert!(
            l.contains(" 25.0%") && l.contains("25.0/100.0 MB") && l.contains("50 MB/s"),
            "{l}"
        );
        let r = Progress::with_output("replay", Unit::LogSeconds, None, false);
        let l = r.line(30.0, 0.1);
        assert_eq!(l, "\rreplay t = 30.0 s  300x real time ");
        // The eraser covers the longest line.
        let full = p.line(100e6, 1e-3);
        assert!(full.len() < 80, "{}", full.len());
        assert!(full.contains("100.0%"));
    }

    #[test]
    fn disabled_progress_draws_nothing_and_a_bad_total_is_unknown() {
        let mut p = Progress::with_output("x", Unit::Bytes, Some(f64::NAN), false);
        assert_eq!(p.total, None);
        std::thread::sleep(FIRST_DRAW);
        p.update(1.0);
        assert!(p.last.is_none());
    }
}
