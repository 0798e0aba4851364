//! `quadd`: the command users run. It blocks SIGINT, SIGTERM and SIGHUP and replaces itself
//! (execve(2), same process id) with `quadd-main` from its own directory, the program that does
//! the work.
//!
//! Why: `quadd-main` links OpenCV (27 shared libraries: ≈ 9 ms from exec to its handlers on
//! an idle machine, tens of ms under load; until the camera moved to the
//! `quadd-capture` process it was ≈ 240 libraries and 0.1–0.3 s). A signal in that window,
//! before any handler exists, would kill quadd with no message and no log. A blocked signal is
//! held instead, and the signal mask and the pending signals survive execve: `quadd-main`
//! installs its handlers first thing and then unblocks them
//! ([`quadd_process::signals::install`]), so a Ctrl-C at any moment after this launcher's first
//! instructions (≈ 1 ms after exec) stops the run cleanly. This program links nothing but the C
//! library, so its own start is not that window.
//!
//! `std::process::Command::exec` resets the signal mask before exec (on purpose, for
//! children); that is exactly what must not happen here, so this calls `execv` itself.

use std::ffi::{CString, OsString};
use std::os::unix::ffi::OsStrExt as _;
use std::process::ExitCode;

/// The program this launcher runs, next to it.
const MAIN: &str = "quadd-main";

fn block_stop_signals() {
    // SAFETY: a sigset_t initialised by sigemptyset, filled with valid signal numbers, given
    // to pthread_sigmask with a null old-set pointer.
    unsafe {
        let mut set: libc::sigset_t = std::mem::zeroed();
        libc::sigemptyset(&raw mut set);
        for sig in [libc::SIGINT, libc::SIGTERM, libc::SIGHUP] {
            libc::sigaddset(&raw mut set, sig);
        }
        libc::pthread_sigmask(libc::SIG_BLOCK, &raw const set, std::ptr::null_mut());
    }
}

fn c_string(s: &OsString) -> Option<CString> {
    CString::new(s.as_bytes()).ok()
}

fn main() -> ExitCode {
    block_stop_signals();
    let exe = match std::env::current_exe() {
        Ok(p) => p.with_file_name(MAIN),
        Err(e) => {
            eprintln!("quadd: error: cannot find my own path to run {MAIN}: {e}");
            return ExitCode::from(1);
        }
    };
    // argv[0] stays what the user typed: help, errors and completions say `quadd`.
    let args: Option<Vec<CString>> = std::env::args_os().map(|a| c_string(&a)).collect();
    let (Some(args), Some(path)) = (args, c_string(&exe.clone().into_os_string())) else {
        eprintln!("quadd: error: an argument contains a NUL byte");
        return ExitCode::from(2);
    };
    let mut argv: Vec<*const libc::c_char> = args.iter().map(|a| a.as_ptr()).collect();
    argv.push(std::ptr::null());
    // SAFETY: `path` and every `argv` entry are NUL-terminated strings that outlive the call;
    // `argv` ends with a null pointer. execv returns only on failure.
    unsafe {
        libc::execv(path.as_ptr(), argv.as_ptr());
    }
    let err = std::io::Error::last_os_error();
    eprintln!(
        "quadd: error: cannot run {} (installed beside quadd): {err}",
        exe.display()
    );
    ExitCode::from(1)
}
