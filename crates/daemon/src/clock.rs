//! Time for the executor. The executor owns a [`Clock`]: [`SimClock`] runs ticks back to back
//! in lockstep with the simulated physics (as fast as possible), [`RealtimeClock`] releases
//! tick k at the absolute deadline `start + k · period` with
//! `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`, so sleep jitter never accumulates.
//! Both read the monotonic clock to measure compute time.
//!
//! [`realtime_setup`] asks for SCHED_FIFO, `mlockall` and CPU affinity and reports what the
//! system refused, so the caller can print one clear warning.

/// Monotonic time [ns] (CLOCK_MONOTONIC).
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe {
        libc::clock_gettime(libc::CLOCK_MONOTONIC, &raw mut ts);
    }
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// The executor's source of tick releases.
pub trait Clock {
    /// Blocks (real time) or returns at once (lockstep) until tick `k` is released; returns the
    /// monotonic time [ns] at which the tick really starts.
    fn wait_for_tick(&mut self, k: u64) -> u64;
    /// Whether ticks are paced on the wall clock.
    fn is_realtime(&self) -> bool;
    /// The nominal release time of tick `k` [ns, monotonic].
    fn release_ns(&self, k: u64) -> u64;
}

/// Lockstep simulated clock: no waiting; the tick's period is the simulated one.
#[derive(Debug, Clone)]
pub struct SimClock {
    period_ns: u64,
    start_ns: u64,
}

impl SimClock {
    /// A lockstep clock with tick period `period_ns`.
    pub fn new(period_ns: u64) -> Self {
        Self {
            period_ns,
            start_ns: monotonic_ns(),
        }
    }
}

impl Clock for SimClock {
    fn wait_for_tick(&mut self, _k: u64) -> u64 {
        monotonic_ns()
    }

    fn is_realtime(&self) -> bool {
        false
    }

    fn release_ns(&self, k: u64) -> u64 {
        self.start_ns + k * self.period_ns
    }
}

/// Absolute-deadline real-time clock.
#[derive(Debug, Clone)]
pub struct RealtimeClock {
    period_ns: u64,
    start_ns: u64,
}

impl RealtimeClock {
    /// A clock whose tick 0 is released now, with period `period_ns`.
    pub fn new(period_ns: u64) -> Self {
        Self {
            period_ns,
            start_ns: monotonic_ns(),
        }
    }
}

impl Clock for RealtimeClock {
    fn wait_for_tick(&mut self, k: u64) -> u64 {
        let release = self.release_ns(k);
        let ts = libc::timespec {
            tv_sec: (release / 1_000_000_000) as libc::time_t,
            tv_nsec: (release % 1_000_000_000) as libc::c_long,
        };
        loop {
            // SAFETY: `ts` is a valid timespec; the remaining-time pointer may be null with
            // TIMER_ABSTIME.
            let rc = unsafe {
                libc::clock_nanosleep(
                    libc::CLOCK_MONOTONIC,
                    libc::TIMER_ABSTIME,
                    &raw const ts,
                    std::ptr::null_mut(),
                )
            };
            // EINTR: a signal arrived; the caller checks for a stop request after the tick.
            if rc != libc::EINTR || quadd_process::signals::stop_requested().is_some() {
                break;
            }
        }
        monotonic_ns()
    }

    fn is_realtime(&self) -> bool {
        true
    }

    fn release_ns(&self, k: u64) -> u64 {
        self.start_ns + k * self.period_ns
    }
}

/// What [`realtime_setup`] obtained.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RealtimeReport {
    /// SCHED_FIFO was granted.
    pub fifo: bool,
    /// `mlockall` succeeded.
    pub locked: bool,
    /// The CPU the thread is pinned to, if any.
    pub cpu: Option<usize>,
    /// What was refused, with the OS error, for one warning line.
    pub refused: Vec<String>,
}

fn errno_text() -> String {
    std::io::Error::last_os_error().to_string()
}

/// Requests SCHED_FIFO at `priority`, `mlockall` (if `lock_memory`) and pins the calling thread
/// to `cpu` (−1: the last online CPU, −2: no pinning). Never fails: what the system refuses is
/// listed in the report.
pub fn realtime_setup(priority: i32, lock_memory: bool, cpu: i64) -> RealtimeReport {
    let mut report = RealtimeReport::default();
    if lock_memory {
        // SAFETY: plain syscall with flag arguments.
        let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
        if rc == 0 {
            report.locked = true;
        } else {
            report.refused.push(format!("mlockall ({})", errno_text()));
        }
    }
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: `param` is a valid sched_param; pid 0 is the calling thread.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &raw const param) };
    if rc == 0 {
        report.fifo = true;
    } else {
        report
            .refused
            .push(format!("SCHED_FIFO priority {priority} ({})", errno_text()));
    }
    if cpu != -2 {
        // SAFETY: sysconf has no preconditions.
        let online = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) }.max(1) as usize;
        let target = if cpu == -1 { online - 1 } else { cpu as usize };
        // SAFETY: cpu_set_t is plain data; CPU_SET indexes within its fixed size (checked).
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            if target < 8 * std::mem::size_of::<libc::cpu_set_t>() {
                libc::CPU_SET(target, &mut set);
                let rc = libc::sched_setaffinity(
                    0,
                    std::mem::size_of::<libc::cpu_set_t>(),
                    &raw const set,
                );
                if rc == 0 {
                    report.cpu = Some(target);
                } else {
                    report
                        .refused
                        .push(format!("CPU affinity to CPU {target} ({})", errno_text()));
                }
            } else {
                report
                    .refused
                    .push(format!("CPU affinity to CPU {target} (no such CPU)"));
            }
        }
    }
    report
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn realtime_clock_releases_on_absolute_deadlines() {
        // Tick k is released at start + k·period, whatever happened before it: after a stall of
        // 3.5 periods the overdue ticks 1–3 are released at once and tick 4 on its own deadline
        // (4 periods after the start). A clock that slept one period per tick would release
        // tick 4 no earlier than 3.5 + 4 periods. The bound between them (6 periods, 100 ms of
        // slack) holds on a loaded machine; the period is long so that scheduling delays
        // cannot blur the two.
        let period = 50_000_000;
        let mut c = RealtimeClock::new(period);
        for k in 0..5 {
            assert_eq!(c.release_ns(k), c.release_ns(0) + k * period);
        }
        std::thread::sleep(std::time::Duration::from_nanos(3 * period + period / 2));
        for k in 1..=4 {
            let t = c.wait_for_tick(k);
            assert!(t >= c.release_ns(k), "tick {k} released early");
        }
        let elapsed = monotonic_ns() - c.release_ns(0);
        assert!(
            elapsed < 6 * period,
            "tick 4 released {elapsed} ns after the start"
        );
    }

    #[test]
    fn sim_clock_never_waits() {
        let mut c = SimClock::new(1_000_000_000);
        let t0 = monotonic_ns();
        c.wait_for_tick(10);
        assert!(monotonic_ns() - t0 < 100_000_000);
        assert!(!c.is_realtime());
    }
}
