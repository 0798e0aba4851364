//! Writing to the terminal without ever panicking.
//!
//! `print!` panics when standard output is closed or full (`quadd … | head -1`, `>/dev/full`),
//! which would lose the run's `--summary` and leave the log unfinished. Everything `quadd`
//! prints goes through these functions instead: a failed write is dropped (the run's files are
//! what matters; the terminal is a courtesy), never a panic. Summaries are written to their
//! files before the human report is printed.

use std::io::Write as _;

/// Writes `text` to standard output (errors ignored).
pub fn say(text: &str) {
    let mut out = std::io::stdout().lock();
    let _ = out.write_all(text.as_bytes());
    let _ = out.flush();
}

/// Writes `text` and a newline to standard error (errors ignored).
pub fn warn(text: &str) {
    let mut err = std::io::stderr().lock();
    let _ = writeln!(err, "{text}");
}
