//! SIGINT / SIGTERM / SIGHUP: the handler only stores the signal number in an atomic; the
//! executor polls it once per tick and stops cleanly, so the recorder can finish the MCAP file.
//! The handler also counts the signals: on a real vehicle the first one lands, the second one
//! stops at once ([`count`]).
//!
//! `quadd-main` installs the handler before anything else ([`install`], from its
//! `.preinit_array`: before the shared libraries' constructors, and again first thing in `main`,
//! which reports an error), so a signal during the start-up (iceoryx2, the recorder, the
//! camera) is held until the loop sees it at its first tick, and the log is finished. SIGHUP
//! (the terminal closed) is handled like SIGTERM. `convert` and `report` poll it too: a stop
//! drops their temporary output (the earlier file stays) and then [`release`] ends them as the
//! signal would have. Commands that never poll (`replay`, ...) give the default action back
//! ([`release`]): Ctrl-C ends them at once, as for any other tool. The dynamic loader's work
//! before that (≈ 9 ms: OpenCV's shared libraries) is covered by the `quadd` launcher
//! (`crates/daemon/src/launcher.rs`), which execs `quadd-main` with the three signals blocked:
//! one that arrives then is held, and [`install`] unblocks it once the handler is in.

use std::sync::atomic::{AtomicI32, AtomicU32, Ordering};

static STOP: AtomicI32 = AtomicI32::new(0);
static COUNT: AtomicU32 = AtomicU32::new(0);

/// The signals that stop a run.
pub const STOP_SIGNALS: [libc::c_int; 3] = [libc::SIGINT, libc::SIGTERM, libc::SIGHUP];

extern "C" fn on_signal(sig: libc::c_int) {
    STOP.store(sig, Ordering::SeqCst);
    COUNT.fetch_add(1, Ordering::SeqCst);
}

fn set_action(sig: libc::c_int, handler: libc::sighandler_t) -> std::io::Result<()> {
    // SAFETY: a zeroed sigaction with a valid handler (ours, which only performs atomic
    // operations, or SIG_DFL) and an empty mask is well formed.
    unsafe {
        let mut action: libc::sigaction = std::mem::zeroed();
        action.sa_sigaction = handler;
        libc::sigemptyset(&raw mut action.sa_mask);
        action.sa_flags = 0;
        if libc::sigaction(sig, &raw const action, std::ptr::null_mut()) != 0 {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok(())
}

/// Installs the handler for SIGINT, SIGTERM and SIGHUP (async-signal-safe: lock-free atomics
/// only). Idempotent.
pub fn install() -> std::io::Result<()> {
    for sig in STOP_SIGNALS {
        set_action(sig, on_signal as *const () as libc::sighandler_t)?;
    }
    unblock()
}

/// Unblocks SIGINT, SIGTERM and SIGHUP in the calling thread: the `quadd` launcher
/// (src/launcher.rs) execs this program with them blocked, so one that arrived during the
/// dynamic loading is pending and is delivered to the handler now.
fn unblock() -> std::io::Result<()> {
    // SAFETY: a sigset_t initialised by sigemptyset and filled with valid signal numbers.
    let rc = unsafe {
        let mut set: libc::sigset_t = std::mem::zeroed();
        libc::sigemptyset(&raw mut set);
        for sig in STOP_SIGNALS {
            libc::sigaddset(&raw mut set, sig);
        }
        libc::pthread_sigmask(libc::SIG_UNBLOCK, &raw const set, std::ptr::null_mut())
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::from_raw_os_error(rc))
    }
}

/// Gives SIGINT, SIGTERM and SIGHUP their default action back (commands that never poll
/// [`stop_requested`]); a signal that arrived while the handler was installed is raised again,
/// so it ends the process as it would have.
pub fn release() -> std::io::Result<()> {
    for sig in STOP_SIGNALS {
        set_action(sig, libc::SIG_DFL)?;
    }
    if let Some(sig) = stop_requested() {
        // SAFETY: raise(3) with a valid signal number.
        unsafe {
            libc::raise(sig);
        }
    }
    Ok(())
}

/// The signal that asked to stop, if any.
pub fn stop_requested() -> Option<i32> {
    match STOP.load(Ordering::Relaxed) {
        0 => None,
        s => Some(s),
    }
}

/// How many SIGINT/SIGTERM/SIGHUP arrived since the handler was installed.
pub fn count() -> u32 {
    COUNT.load(Ordering::Relaxed)
}
