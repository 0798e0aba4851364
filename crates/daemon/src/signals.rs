//! SIGINT / SIGTERM: the handler only stores the signal number in an atomic; the executor
//! polls it once per tick and stops cleanly, so the recorder can finish the MCAP file. The
//! handler also counts the signals: on a real vehicle the first one lands, the second one
//! stops at once ([`count`]).

use std::sync::atomic::{AtomicI32, AtomicU32, Ordering};

static STOP: AtomicI32 = AtomicI32::new(0);
static COUNT: AtomicU32 = AtomicU32::new(0);

extern "C" fn on_signal(sig: libc::c_int) {
    STOP.store(sig, Ordering::SeqCst);
    COUNT.fetch_add(1, Ordering::SeqCst);
}

/// Installs the handler for SIGINT and SIGTERM (async-signal-safe: lock-free atomics only).
pub fn install() -> std::io::Result<()> {
    for sig in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: a zeroed sigaction with a valid handler and an empty mask is well formed;
        // the handler only performs an atomic store.
        unsafe {
            let mut action: libc::sigaction = std::mem::zeroed();
            action.sa_sigaction = on_signal as *const () as libc::sighandler_t;
            libc::sigemptyset(&raw mut action.sa_mask);
            action.sa_flags = 0;
            if libc::sigaction(sig, &raw const action, std::ptr::null_mut()) != 0 {
                return Err(std::io::Error::last_os_error());
            }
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

/// How many SIGINT/SIGTERM arrived since the handler was installed.
pub fn count() -> u32 {
    COUNT.load(Ordering::Relaxed)
}
