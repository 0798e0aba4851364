//! The worker threads of a multi-threaded [`super::BatchSim`]: started once, woken per call, joined
//! on drop. std only.
//!
//! A call ([`Pool::run`]) publishes one job, a `Fn(part)` borrowed from the caller's stack; the
//! calling thread runs part 0 and worker `w` part `w + 1`, and `run` returns only when every worker
//! has finished its part — also if the caller's own part panics (a guard waits in its `Drop`), so
//! the borrow never outlives the call. A panic in a worker is caught there (the worker lives on)
//! and re-raised on the calling thread, as `std::thread::scope` does. Nothing here waits without a
//! matching wake-up: a worker only waits for a new job or shutdown, the caller only for workers
//! that were handed a job, and every worker hands its part back whether it returned or panicked.
//!
//! **Waking.** A call of the batch at n = 4096, one step, takes ≈ 0.2 ms; parking a worker on a
//! condition variable and waking it again (two futex system calls and a reschedule, more in a
//! VM) costs tens of µs of that, and the caller used to park the same way for the last worker.
//! So both sides first spin for a bounded time ([`SPIN`], 50 µs) on an atomic before they park:
//! a worker that finished a job watches the job counter, and a job published within 50 µs (the
//! next call of a loop that steps the batch, after the Python code between two calls) starts at
//! once; the caller watches the count of unfinished parts. Only after the spin does a thread
//! park (on the same mutex and condition variables as before, so no wake-up can be lost), and
//! the other side makes the `notify` system call only if someone is parked. An idle batch
//! therefore costs at most 50 µs of one core after each call, never more. The spinner yields the
//! core about every µs, so on an overloaded machine it does not keep the thread it waits for (or
//! anyone else) from running.

use std::any::Any;
use std::panic::{AssertUnwindSafe, catch_unwind, resume_unwind};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How long a thread spins on an atomic before it parks: a worker waiting for the next job, the
/// caller waiting for the workers' last parts. Short enough that an idle batch burns at most this
/// much of a core after a call; long enough to cover the Python code between two calls of a loop
/// (≈ 10–20 µs) and the last unit of work of a call (one range of 256 rows, ≈ 20 µs per step).
pub(super) const SPIN: Duration = Duration::from_micros(50);

/// Looks at the atomic (with a `pause` between two) before a spinning thread reads the clock and
/// yields the core (`sched_yield`): ≈ 1 µs. The yield returns at once on an idle machine; on an
/// overloaded one it lets the thread the spinner waits for run instead of the spinner. Measured
/// with an ad-hoc harness against the condition-variable-only pool (one worker, 80 µs of work
/// per part, 15 µs between calls, load ≈ 8 on 2 cores): pure `pause` spinning for the first
/// 10 µs cost ≈ 20 µs per call whenever both threads shared one core, yielding from the start
/// cost nothing there, and both cut the overhead per call from 17–23 µs (futex wake-ups) to
/// 0.4 µs whenever a core was free.
const SPINS_PER_YIELD: u32 = 32;

/// A job: part index → work. The lifetime is erased while it is published (see [`Pool::run`]).
type Job<'a> = dyn Fn(usize) + Sync + 'a;

/// Worker threads that run the parts `1..=workers` of each job.
pub(super) struct Pool {
    shared: Arc<Shared>,
    handles: Vec<JoinHandle<()>>,
    /// The process that started the workers. A `fork` copies the pool but not its threads: in
    /// the child the pool is stale, must not be run (nobody would answer) nor joined.
    pid: u32,
}

impl std::fmt::Debug for Pool {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Pool")
            .field("workers", &self.handles.len())
            .finish_non_exhaustive()
    }
}

/// An atomic on a cache line of its own: the spinning threads read it in a loop, and must not
/// slow down writes to the neighbouring fields.
#[repr(align(64))]
struct Padded<T>(T);

struct Shared {
    state: Mutex<State>,
    /// Signalled when a job is published or on shutdown, if a worker is parked.
    wake: Condvar,
    /// Signalled when the last worker hands its part back, if the caller is parked.
    done: Condvar,
    /// `State::generation`, readable without the lock (written under it, with `Release`).
    generation: Padded<AtomicU64>,
    /// `State::pending`, readable without the lock (written under it, with `Release`).
    pending: Padded<AtomicUsize>,
}

struct State {
    /// Incremented per published job (and on shutdown); each worker runs a job once.
    generation: u64,
    /// The current job, valid until `pending` drops to 0.
    job: Option<JobPtr>,
    /// Workers that have not yet handed back their part of the current job.
    pending: usize,
    /// The first panic of a worker in the current job.
    panic: Option<Box<dyn Any + Send>>,
    shutdown: bool,
    /// Workers parked on `wake`.
    parked_workers: usize,
    /// Whether the caller is parked on `done`.
    caller_parked: bool,
}

/// A published job: a pointer to the caller's closure with its lifetime erased.
#[derive(Clone, Copy)]
struct JobPtr(*const Job<'static>);

// SAFETY: the pointee is `Sync` (so `&Job` may be shared with other threads), and `Pool::run`
// keeps it alive until every worker has stopped using it.
unsafe impl Send for JobPtr {}

fn lock(m: &Mutex<State>) -> MutexGuard<'_, State> {
    // No code panics while holding the lock; should that change, the state stays consistent
    // (every update is a single assignment), so poisoning is ignored rather than propagated.
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// Spins until `done()` or for [`SPIN`]; whether `done()` became true.
fn spin_until(done: impl Fn() -> bool) -> bool {
    let start = Instant::now();
    loop {
        for _ in 0..SPINS_PER_YIELD {
            if done() {
                return true;
            }
            std::hint::spin_loop();
        }
        if start.elapsed() >= SPIN {
            return done();
        }
        std::thread::yield_now();
    }
}

impl Pool {
    /// Starts `workers` threads; `None` if `workers` is 0 or the OS refuses a thread (any
    /// started ones are shut down again).
    pub(super) fn new(workers: usize) -> Option<Self> {
        if workers == 0 {
            return None;
        }
        let shared = Arc::new(Shared {
            state: Mutex::new(State {
                generation: 0,
                job: None,
                pending: 0,
                panic: None,
                shutdown: false,
                parked_workers: 0,
                caller_parked: false,
            }),
            wake: Condvar::new(),
            done: Condvar::new(),
            generation: Padded(AtomicU64::new(0)),
            pending: Padded(AtomicUsize::new(0)),
        });
        let mut pool = Self {
            shared,
            handles: Vec::with_capacity(workers),
            pid: std::process::id(),
        };
        for w in 0..workers {
            let shared = Arc::clone(&pool.shared);
            let spawned = std::thread::Builder::new()
                .name(format!("quadd-batch-{}", w + 1))
                .spawn(move || worker(&shared, w + 1));
            match spawned {
                Ok(h) => pool.handles.push(h),
                // Dropping `pool` joins the workers started so far.
                Err(_) => return None,
            }
        }
        Some(pool)
    }

    /// Whether this pool's threads live in another process (this one is a `fork` child).
    pub(super) fn is_stale(&self) -> bool {
        self.pid != std::process::id()
    }

    /// Number of worker threads (parts per job: this plus the caller's).
    #[cfg(test)]
    pub(super) fn workers(&self) -> usize {
        self.handles.len()
    }

    /// Runs `job(0)` on the calling thread and `job(1)` … `job(workers)` on the workers, and
    /// returns when all have finished. A panic in any part is re-raised here after all parts
    /// have finished.
    pub(super) fn run(&self, job: &Job<'_>) {
        // SAFETY: only the lifetime is changed. The pointer is published below and read by the
        // workers only until each has decremented `pending`; `Finish` (also run when the caller's
        // part unwinds) waits for `pending == 0` and withdraws the job before `run` returns, so
        // no worker touches `job` after its borrow ends.
        let ptr = JobPtr(unsafe { std::mem::transmute::<&Job<'_>, &'static Job<'static>>(job) });
        let parked = {
            let mut s = lock(&self.shared.state);
            s.generation = s.generation.wrapping_add(1);
            s.job = Some(ptr);
            s.pending = self.handles.len();
            s.panic = None;
            self.shared
                .pending
                .0
                .store(self.handles.len(), Ordering::Release);
            self.shared
                .generation
                .0
                .store(s.generation, Ordering::Release);
            s.parked_workers > 0
        };
        if parked {
            self.shared.wake.notify_all();
        }
        let finish = Finish(&self.shared);
        job(0);
        let panic = finish.wait();
        if let Some(p) = panic {
            resume_unwind(p);
        }
    }
}

/// Waits for the workers of the current job (in `Drop` too, so an unwinding caller waits).
struct Finish<'a>(&'a Shared);

impl Finish<'_> {
    fn wait(self) -> Option<Box<dyn Any + Send>> {
        let panic = wait_all(self.0);
        std::mem::forget(self);
        panic
    }
}

impl Drop for Finish<'_> {
    fn drop(&mut self) {
        // The caller's part panicked: let the workers finish before the job's borrow ends.
        let _ = wait_all(self.0);
    }
}

fn wait_all(shared: &Shared) -> Option<Box<dyn Any + Send>> {
    // The workers' last parts usually end within the spin; the lock below then is uncontended.
    spin_until(|| shared.pending.0.load(Ordering::Acquire) == 0);
    let mut s = lock(&shared.state);
    while s.pending > 0 {
        s.caller_parked = true;
        s = shared.done.wait(s).unwrap_or_else(PoisonError::into_inner);
    }
    s.caller_parked = false;
    s.job = None;
    s.panic.take()
}

fn worker(shared: &Shared, part: usize) {
    let mut seen = 0u64;
    loop {
        // A job published soon after the last one (a loop of calls) is seen here, unparked.
        spin_until(|| shared.generation.0.load(Ordering::Acquire) != seen);
        let job = {
            let mut s = lock(&shared.state);
            while s.generation == seen && !s.shutdown {
                s.parked_workers += 1;
                s = shared.wake.wait(s).unwrap_or_else(PoisonError::into_inner);
                s.parked_workers -= 1;
            }
            if s.shutdown {
                return;
            }
            seen = s.generation;
            s.job
        };
        let result = match job {
            // SAFETY: the job stays alive until this worker decrements `pending` below
            // (see `Pool::run`).
            Some(JobPtr(f)) => catch_unwind(AssertUnwindSafe(|| unsafe { (*f)(part) })),
            None => Ok(()),
        };
        let mut s = lock(&shared.state);
        if let Err(p) = result {
            s.panic.get_or_insert(p);
        }
        s.pending -= 1;
        shared.pending.0.store(s.pending, Ordering::Release);
        if s.pending == 0 && s.caller_parked {
            shared.done.notify_all();
        }
    }
}

impl Drop for Pool {
    fn drop(&mut self) {
        if self.is_stale() {
            // A fork child: the threads exist only in the parent. Leak their handles rather than
            // join (or detach) threads that are not here; the shared state is never locked again.
            for h in self.handles.drain(..) {
                std::mem::forget(h);
            }
            return;
        }
        {
            let mut s = lock(&self.shared.state);
            s.shutdown = true;
            // Ends the spin of a worker that just finished a job.
            s.generation = s.generation.wrapping_add(1);
            self.shared
                .generation
                .0
                .store(s.generation, Ordering::Release);
        }
        self.shared.wake.notify_all();
        for h in self.handles.drain(..) {
            // A worker never panics outside `catch_unwind`; there is nothing to report.
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    #[test]
    fn every_part_runs_once_per_call_over_many_calls() {
        let pool = Pool::new(3).expect("threads");
        assert_eq!(pool.workers(), 3);
        let counts: Vec<AtomicUsize> = (0..4).map(|_| AtomicUsize::new(0)).collect();
        for _ in 0..2000 {
            pool.run(&|i| {
                counts[i].fetch_add(1, Ordering::Relaxed);
            });
        }
        for (i, c) in counts.iter().enumerate() {
            assert_eq!(c.load(Ordering::Relaxed), 2000, "part {i}");
        }
    }

    #[test]
    fn parked_and_spinning_workers_both_take_the_next_job() {
        // Calls at once after each other (workers spinning), after a pause beyond the spin
        // (workers parked on the condition variable), and with a part that outlasts the
        // caller's spin (the caller parks): every part runs once per call either way.
        let pool = Pool::new(2).expect("threads");
        let counts: Vec<AtomicUsize> = (0..3).map(|_| AtomicUsize::new(0)).collect();
        for call in 0..30 {
            if call % 3 == 1 {
                std::thread::sleep(4 * SPIN);
            }
            pool.run(&|i| {
                if call % 5 == 0 && i == 2 {
                    std::thread::sleep(3 * SPIN);
                }
                counts[i].fetch_add(1, Ordering::Relaxed);
            });
            for (i, c) in counts.iter().enumerate() {
                assert_eq!(
                    c.load(Ordering::Relaxed),
                    call + 1,
                    "part {i} after call {call}"
                );
            }
        }
    }

    #[test]
    fn a_worker_panic_reaches_the_caller_and_the_pool_lives_on() {
        let pool = Pool::new(1).expect("threads");
        let r = catch_unwind(AssertUnwindSafe(|| {
            pool.run(&|i| assert!(i != 1, "part {i} fails"));
        }));
        let msg = r.expect_err("the panic is re-raised");
        assert_eq!(
            msg.downcast_ref::<String>().map(String::as_str),
            Some("part 1 fails")
        );
        // The worker caught its panic and takes the next job.
        let hits = AtomicUsize::new(0);
        pool.run(&|_| {
            hits.fetch_add(1, Ordering::Relaxed);
        });
        assert_eq!(hits.load(Ordering::Relaxed), 2);
    }

    #[test]
    fn a_caller_panic_waits_for_the_workers_first() {
        let pool = Pool::new(2).expect("threads");
        let finished = AtomicUsize::new(0);
        let r = catch_unwind(AssertUnwindSafe(|| {
            pool.run(&|i| {
                assert!(i != 0, "caller part");
                std::thread::sleep(std::time::Duration::from_millis(20));
                finished.fetch_add(1, Ordering::SeqCst);
            });
        }));
        assert!(r.is_err());
        // Both workers were done before the unwinding left `run`.
        assert_eq!(finished.load(Ordering::SeqCst), 2);
    }

    #[test]
    fn drop_joins_the_workers() {
        let pool = Pool::new(2).expect("threads");
        let shared = Arc::clone(&pool.shared);
        pool.run(&|_| {});
        drop(pool);
        // Only this handle is left: every worker has exited and dropped its clone.
        assert_eq!(Arc::strong_count(&shared), 1);
    }
}
