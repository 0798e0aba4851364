//! A batch of `n` independent vehicles of eq. (13), stepped together with RK4 (u and M held over
//! the step: ideal actuators) — the batched plant of Monte Carlo campaigns and parameter sweeps.
//!
//! The state is stored structure-of-arrays: one contiguous `f64` slice of length `n` per entry of
//! the pinned state order `[x y z vx vy vz φ θ ψ p q r]` (position [m] and velocity [m/s] in NED,
//! Euler angles [rad], body rates [rad/s] in FRD). A step walks the vehicles in chunks of
//! [`LANES`], loads each chunk into fixed-size lane arrays and evaluates eq. (13) with plain loops
//! over those lanes, which the compiler turns into SIMD arithmetic (AVX2 when the CPU has it,
//! chosen at run time). [`BatchSim::step_n`] takes several steps with the inputs held (a
//! zero-order hold, e.g. 5 plant steps of 1 ms per 200 Hz control tick): each chunk stays in the
//! L1 cache for all of them, so memory is touched once per call, not once per step. Nothing is
//! allocated per step on one thread.
//!
//! On several threads ([`BatchSim::set_threads`]) the rows are split into contiguous ranges of at
//! most [`MAX_SHARE_ROWS`] that shrink towards the end (guided scheduling: each a share of the
//! rows still left, down to [`MIN_SHARE_ROWS`]), which the calling thread and a pool of worker
//! threads (started once per batch, spinning briefly and then parked between calls) take in turn
//! until none is left, so a thread the OS delays on a busy machine does less work instead of
//! holding up the others, and the last range to finish is short. The pool is shut down (its
//! threads joined) when the batch is dropped.
//!
//! **Each row is bit for bit [`crate::integrate::rk4_step`] of [`crate::model::deriv`]**, the step
//! of `quadrs.Simulator`: the lane code performs the same IEEE-754 operations in the same order
//! as the scalar code (Rust never contracts `a * b + c` into a fused multiply-add, and SIMD lanes
//! round exactly like scalar instructions), including the terms nalgebra's matrix–vector product
//! and the zero external force contribute (`0·p`, `+ 0·(1/m)`, which matter for signed zeros).
//! The sines and cosines are the crate's own ([`crate::trig`]): the scalar model calls
//! [`crate::trig::sin_cos`] and the lanes run the same code vectorized, so nothing in a step
//! stays scalar.
//!
//! Errors are the scalar step's: the lanes evaluate the scalar step's own tests of each stage
//! input (`model::check_finite`'s sum of the state and inputs, in its order, and the
//! pitch bound of [`crate::kinematics::check_pitch`]) as branch-free lane masks, so exactly the
//! rows the scalar step rejects are flagged; a flagged row is recomputed by the scalar step
//! itself, so the error is exactly the scalar one, tagged with the row index. A failed call
//! leaves the batch unchanged.

#![allow(
    clippy::needless_range_loop,
    reason = "index loops over the lanes of several arrays at once are what vectorizes"
)]
#![allow(
    clippy::inline_always,
    reason = "the lane kernels must inline into the AVX2 entry point to be compiled for AVX2"
)]

use std::mem::MaybeUninit;
use std::num::NonZeroUsize;
use std::sync::atomic::{AtomicUsize, Ordering};

use nalgebra::Vector3;

use crate::kinematics::SINGULARITY_MARGIN;
use crate::state::{self, State};
use crate::trig::sin_cos_lanes;
use crate::{DynamicsError, Params};

mod pool;

use pool::Pool;

/// Vehicles per chunk: the lane width of the kernel (four AVX2 registers of four `f64` each).
/// Chosen by measurement (n = 4096, 5 held steps per call, one core of the AMD EPYC with AVX2
/// this was developed on, median on-CPU time per vehicle-step): 16 lanes ≈ 68 ns, 32 ≈ 75 ns,
/// 8 ≈ 85 ns, 4 ≈ 105 ns. Wider chunks amortize the per-chunk work; at 32 the stage blocks
/// (7 × 3 KB) crowd the 32 KB L1.
pub const LANES: usize = 16;

/// The largest batch [`BatchSim::new`] accepts: 10⁸ vehicles (about 10 GB of state and scratch).
pub const MAX_VEHICLES: usize = 100_000_000;

/// A step uses at most one thread per this many vehicles: waking a parked worker and waiting
/// for it costs several µs, the time of a few hundred vehicle-steps.
pub const MIN_VEHICLES_PER_THREAD: usize = 1024;

/// The shortest unit of work on several threads (4 chunks, ≈ 5 µs of one step on one core): the
/// most a thread can be left waiting for the last range of a call. Taking a unit (an atomic
/// increment, an uncontended lock) costs ≈ 0.1 µs.
const MIN_SHARE_ROWS: usize = 4 * LANES;

/// The longest unit of work on several threads (16 chunks, ≈ 20 µs of one step on one core): a
/// thread that the OS preempts while it holds a unit keeps the others waiting at most that long.
const MAX_SHARE_ROWS: usize = 16 * LANES;

/// Rows of the next unit of work of a step on `parts` threads with `left` rows not yet handed
/// out: a `1/(2·parts)` share of them in whole chunks, within [`MIN_SHARE_ROWS`] ..=
/// [`MAX_SHARE_ROWS`] (and at most `left`). The split depends on `n` and `parts` only, never on
/// timing.
fn share_rows(left: usize, parts: usize) -> usize {
    (left / (2 * parts))
        .next_multiple_of(LANES)
        .clamp(MIN_SHARE_ROWS, MAX_SHARE_ROWS)
        .min(left)
}

/// |θ| must stay below this [rad]: the bound of [`crate::kinematics::check_pitch`].
const PITCH_LIMIT: f64 = std::f64::consts::FRAC_PI_2 - SINGULARITY_MARGIN;

/// A batch step that failed: which vehicle, and the scalar step's error for it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BatchError {
    /// Vehicle `row` could not be stepped in sub-step `sub_step` of the call (0-based; always 0
    /// for [`BatchSim::step`]); `source` is exactly what the scalar RK4 step of eq. (13) returns
    /// for that row's state at that sub-step. The error reported is the one a sequence of
    /// single steps would meet first: the earliest failing sub-step, and in it the lowest row.
    #[error("row {row}{}: {source}", sub_step_note(*.sub_step))]
    Row {
        /// Index of the vehicle (0-based).
        row: usize,
        /// Index of the failing step within the call (0-based).
        sub_step: usize,
        /// The scalar step's error.
        source: DynamicsError,
    },
    /// The batch size is 0 or above [`MAX_VEHICLES`].
    #[error("batch size n = {n} is out of range: it must be in 1..={MAX_VEHICLES}")]
    BadSize {
        /// The rejected size.
        n: usize,
    },
    /// An input slice had the wrong length.
    #[error("{what} has length {got}, expected {expected}")]
    Length {
        /// Which input.
        what: &'static str,
        /// Required length.
        expected: usize,
        /// Given length.
        got: usize,
    },
    /// The step size was not finite and positive.
    #[error("dt must be a finite number > 0 [s], got {dt}")]
    BadStep {
        /// The rejected step [s].
        dt: f64,
    },
}

/// `""` for the first sub-step (so a single step's message is the plain `row i: …`), else
/// `" at sub-step k of the call"` (1-based).
fn sub_step_note(sub_step: usize) -> String {
    if sub_step == 0 {
        String::new()
    } else {
        format!(" at sub-step {} of the call", sub_step + 1)
    }
}

/// A row's failure inside one call: ordered by (sub-step, row), the order in which a sequence of
/// single steps would meet it.
#[derive(Debug, Clone, PartialEq)]
struct RowFailure {
    sub_step: usize,
    row: usize,
    source: DynamicsError,
}

impl RowFailure {
    /// The failure met first of `a` and `b`.
    fn earliest(a: Option<Self>, b: Option<Self>) -> Option<Self> {
        match (a, b) {
            (Some(a), Some(b)) => Some(if (b.sub_step, b.row) < (a.sub_step, a.row) {
                b
            } else {
                a
            }),
            (a, b) => a.or(b),
        }
    }

    fn into_error(self) -> BatchError {
        BatchError::Row {
            row: self.row,
            sub_step: self.sub_step,
            source: self.source,
        }
    }
}

/// `n` vehicles of eq. (13) with one parameter set, stored structure-of-arrays.
///
/// `x[c][i]` is entry `c` of the pinned state order of vehicle `i`. The time `t` [s] is shared.
#[derive(Debug)]
pub struct BatchSim {
    params: Params,
    dt: f64,
    t: f64,
    n: usize,
    threads: usize,
    /// The state, one slice per state entry.
    x: [Vec<f64>; 12],
    /// Scratch for the next state: a failed step must leave `x` untouched.
    next: [Vec<f64>; 12],
    /// Worker threads for ranges 1.. (`threads − 1` of them), started on the first step that
    /// uses them. `None` on one thread, or if the OS refused to start a thread (the step then
    /// runs on the calling thread alone).
    pool: Option<Pool>,
}

impl Clone for BatchSim {
    /// A copy of the state and settings; the copy starts its own workers when it needs them.
    fn clone(&self) -> Self {
        Self {
            params: self.params,
            dt: self.dt,
            t: self.t,
            n: self.n,
            threads: self.threads,
            x: self.x.clone(),
            next: self.next.clone(),
            pool: None,
        }
    }
}

/// The constants of eq. (13) and RK4 that every lane shares.
#[derive(Debug, Clone, Copy)]
struct Consts {
    inv_m: f64,
    /// The zero external force's acceleration 0·(1/m) = +0 that [`crate::model::deriv`] adds.
    force_acc: f64,
    g: f64,
    jx: f64,
    jy: f64,
    jz: f64,
    dt: f64,
    h2: f64,
    dt6: f64,
}

impl Consts {
    fn new(p: &Params, dt: f64) -> Self {
        let inv_m = 1.0 / p.m;
        Self {
            inv_m,
            force_acc: 0.0 * inv_m,
            g: p.g,
            jx: p.jx,
            jy: p.jy,
            jz: p.jz,
            dt,
            h2: 0.5 * dt,
            dt6: dt / 6.0,
        }
    }
}

/// One chunk: 12 state entries × [`LANES`] vehicles.
type Block = [[f64; LANES]; 12];

/// The RK4 stages of one chunk, allocated (on the stack) once per thread of a call and
/// overwritten by every step: zeroing them per step would cost a tenth of the step.
struct Stages {
    k1: Block,
    k2: Block,
    k3: Block,
    k4: Block,
    /// The stage input x + k·h.
    s: Block,
}

/// What a thread of a call steps its chunks in: the RK4 stages, and the chunk's state before and
/// after a sub-step (alternating, no copy between steps). Created once per thread and call
/// (≈ 11 KB zeroed), not once per range of rows.
struct Scratch {
    stages: Stages,
    bufs: [Block; 2],
}

impl Scratch {
    fn new() -> Self {
        const ZERO: Block = [[0.0; LANES]; 12];
        Self {
            stages: Stages {
                k1: ZERO,
                k2: ZERO,
                k3: ZERO,
                k4: ZERO,
                s: ZERO,
            },
            bufs: [ZERO; 2],
        }
    }
}

impl BatchSim {
    /// `n` vehicles at the zero state (level, at rest, at the origin), time 0, step `dt` [s].
    ///
    /// Errors: `n` = 0 or `n` > [`MAX_VEHICLES`], or `dt` not finite and positive.
    pub fn new(n: usize, params: Params, dt: f64) -> Result<Self, BatchError> {
        if n == 0 || n > MAX_VEHICLES {
            return Err(BatchError::BadSize { n });
        }
        if !(dt.is_finite() && dt > 0.0) {
            return Err(BatchError::BadStep { dt });
        }
        let zeros = || std::array::from_fn(|_| vec![0.0; n]);
        Ok(Self {
            params,
            dt,
            t: 0.0,
            n,
            threads: 1,
            x: zeros(),
            next: zeros(),
            pool: None,
        })
    }

    /// Number of vehicles.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Step size [s].
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Time since the last reset [s] (the number of successful steps times `dt`, summed as the
    /// scalar simulator sums it).
    pub fn t(&self) -> f64 {
        self.t
    }

    /// The parameters every vehicle shares.
    pub fn params(&self) -> &Params {
        &self.params
    }

    /// The most threads a step may use (1 by default). A step uses at most one thread per
    /// [`MIN_VEHICLES_PER_THREAD`] vehicles. The `threads − 1` worker threads are started by the
    /// first step that needs them and parked between steps. Results do not depend on the thread
    /// count.
    pub fn set_threads(&mut self, threads: NonZeroUsize) {
        if threads.get() != self.threads {
            // Joins the old workers, if any.
            self.pool = None;
        }
        self.threads = threads.get();
    }

    /// The configured thread limit.
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// State entry `c` (pinned order, [`state::X`] … [`state::R`]) of every vehicle.
    ///
    /// # Panics
    /// If `c` ≥ 12.
    pub fn component(&self, c: usize) -> &[f64] {
        &self.x[c]
    }

    /// The state of vehicle `i`.
    ///
    /// # Panics
    /// If `i` ≥ n.
    pub fn row(&self, i: usize) -> State {
        State::from_fn(|c, _| self.x[c][i])
    }

    /// Sets every state from `rows`, row-major (n × 12, pinned order), and the time back to 0.
    /// Nothing is checked here (the step reports bad rows), as `Simulator.reset` checks only
    /// finiteness, which its callers do.
    pub fn set_rows(&mut self, rows: &[f64]) -> Result<(), BatchError> {
        Self::check_len("states", rows.len(), 12 * self.n)?;
        for (i, row) in rows.chunks_exact(12).enumerate() {
            for (c, v) in row.iter().enumerate() {
                self.x[c][i] = *v;
            }
        }
        self.t = 0.0;
        Ok(())
    }

    /// Sets every state from `rows` (as [`BatchSim::set_rows`]) and the time to `t` [s]: puts
    /// back a snapshot taken with [`BatchSim::write_rows`] and [`BatchSim::t`] (Python's
    /// `BatchSimulator` undoes the blocks of a long call when a later block fails).
    pub fn restore(&mut self, rows: &[f64], t: f64) -> Result<(), BatchError> {
        self.set_rows(rows)?;
        self.t = t;
        Ok(())
    }

    /// Writes every state into `rows`, row-major (n × 12, pinned order).
    pub fn write_rows(&self, rows: &mut [f64]) -> Result<(), BatchError> {
        // Transposed in blocks of 8 rows with fixed-size arrays (no bounds checks in the loop):
        // about 2× faster than entry by entry, which matters next to a fast step.
        const ROWS: usize = 8;
        Self::check_len("output rows", rows.len(), 12 * self.n)?;
        let mut blocks = rows.chunks_exact_mut(12 * ROWS);
        let mut i0 = 0;
        for block in &mut blocks {
            let cols: [&[f64; ROWS]; 12] = std::array::from_fn(|c| {
                self.x[c][i0..i0 + ROWS]
                    .try_into()
                    .unwrap_or_else(|_| unreachable!("a slice of ROWS entries"))
            });
            for (r, row) in block.chunks_exact_mut(12).enumerate() {
                for c in 0..12 {
                    row[c] = cols[c][r];
                }
            }
            i0 += ROWS;
        }
        for (i, row) in blocks.into_remainder().chunks_exact_mut(12).enumerate() {
            for (c, v) in row.iter_mut().enumerate() {
                *v = self.x[c][i0 + i];
            }
        }
        Ok(())
    }

    fn check_len(what: &'static str, got: usize, expected: usize) -> Result<(), BatchError> {
        if got == expected {
            Ok(())
        } else {
            Err(BatchError::Length {
                what,
                expected,
                got,
            })
        }
    }

    /// One RK4 step of eq. (13) for every vehicle: thrust `u[i]` [N] along −z_b and body moments
    /// `(mx[i], my[i], mz[i])` [N·m] held over the step; the time advances by `dt`.
    ///
    /// Row `i` of the result equals `rk4_step(|_, s| deriv(params, s, u[i], M[i]), t, x[i], dt)`
    /// bit for bit. On error (the lowest failing row, with the scalar step's error) nothing
    /// changes.
    pub fn step(&mut self, u: &[f64], moments: [&[f64]; 3]) -> Result<(), BatchError> {
        self.step_n(u, moments, NonZeroUsize::MIN)
    }

    /// `steps` RK4 steps of eq. (13) for every vehicle with the same thrust `u` [N] and moments
    /// M [N·m] held over all of them (a zero-order hold: a controller at 1/(steps·dt) Hz over
    /// the plant at 1/dt Hz); the time advances by `dt` per step, summed step by step.
    ///
    /// The result is bit for bit `steps` calls of [`BatchSim::step`] with these inputs, and so
    /// every row is the scalar step repeated. On error nothing changes (not even the steps
    /// before the failing one); the error is the one those single steps would meet first: the
    /// earliest failing sub-step and, in it, the lowest failing row.
    pub fn step_n(
        &mut self,
        u: &[f64],
        moments: [&[f64]; 3],
        steps: NonZeroUsize,
    ) -> Result<(), BatchError> {
        self.advance(u, moments, steps, None)
    }

    /// [`BatchSim::step_n`], also writing the new states into `rows`, row-major (n × 12, pinned
    /// order), as [`BatchSim::write_rows`] would after the step — but chunk by chunk while the
    /// chunk is in cache and on every thread of the step, instead of in a second pass over the
    /// whole state. On error the state is unchanged and `rows` partly written.
    pub fn step_n_rows(
        &mut self,
        u: &[f64],
        moments: [&[f64]; 3],
        steps: NonZeroUsize,
        rows: &mut [f64],
    ) -> Result<(), BatchError> {
        // SAFETY: `MaybeUninit<f64>` has the size, alignment and validity of `f64` where it is
        // initialized, and the step only ever writes initialized values into `rows`, so the
        // slice stays a valid `[f64]` for the caller.
        let rows = unsafe { &mut *(std::ptr::from_mut(rows) as *mut [MaybeUninit<f64>]) };
        self.step_n_rows_uninit(u, moments, steps, rows)
    }

    /// [`BatchSim::step_n_rows`] into a buffer that need not be initialized (a fresh numpy
    /// array: zeroing 12·n values first would cost as much as writing them). On success every
    /// entry of `rows` is written; on error the state is unchanged and `rows` partly written.
    pub fn step_n_rows_uninit(
        &mut self,
        u: &[f64],
        moments: [&[f64]; 3],
        steps: NonZeroUsize,
        rows: &mut [MaybeUninit<f64>],
    ) -> Result<(), BatchError> {
        Self::check_len("output rows", rows.len(), 12 * self.n)?;
        self.advance(u, moments, steps, Some(rows))
    }

    fn advance(
        &mut self,
        u: &[f64],
        moments: [&[f64]; 3],
        steps: NonZeroUsize,
        rows: Option<&mut [MaybeUninit<f64>]>,
    ) -> Result<(), BatchError> {
        let n = self.n;
        Self::check_len("u", u.len(), n)?;
        Self::check_len("moments[0]", moments[0].len(), n)?;
        Self::check_len("moments[1]", moments[1].len(), n)?;
        Self::check_len("moments[2]", moments[2].len(), n)?;
        let steps = steps.get();
        let c = Consts::new(&self.params, self.dt);
        let input = Input {
            x: std::array::from_fn(|k| self.x[k].as_slice()),
            u,
            m: moments,
        };
        let mut parts = self.threads.min(n / MIN_VEHICLES_PER_THREAD).max(1);
        if self.pool.as_ref().is_some_and(Pool::is_stale) {
            // This process is a fork of the one that started the workers: start our own.
            self.pool = None;
        }
        if parts > 1 && self.pool.is_none() {
            self.pool = Pool::new(self.threads - 1);
        }
        let pool = match &self.pool {
            Some(pool) if parts > 1 => Some(pool),
            _ => {
                parts = 1;
                None
            }
        };
        let mut out = Out {
            soa: self.next.each_mut().map(Vec::as_mut_slice),
            rows,
        };
        let failure = match pool {
            None => step_range(
                &self.params,
                &c,
                &input,
                0,
                &mut out,
                steps,
                &mut Scratch::new(),
            ),
            Some(pool) => {
                // Contiguous ranges of shrinking length (whole chunks but the last), handed out
                // in row order to whichever thread asks next: a thread the OS delays does less,
                // instead of the others waiting for it.
                let mut ranges: Vec<std::sync::Mutex<Range<'_>>> = Vec::new();
                let mut rest = out;
                let mut start = 0;
                while start < n {
                    let len = share_rows(n - start, parts);
                    let (head, tail) = rest.split_at(len);
                    ranges.push(std::sync::Mutex::new(Range {
                        start,
                        out: head,
                        failure: None,
                    }));
                    rest = tail;
                    start += len;
                }
                let params = &self.params;
                let input = &input;
                let next_range = AtomicUsize::new(0);
                // Part `i` of the job (the pool may have more workers than this step uses
                // threads): take ranges until none is left. Each range is taken once, so its
                // lock is never contended.
                let job = |part: usize| {
                    if part >= parts {
                        return;
                    }
                    let mut scratch = Scratch::new();
                    while let Some(range) = ranges.get(next_range.fetch_add(1, Ordering::Relaxed)) {
                        let mut r = range
                            .lock()
                            .unwrap_or_else(std::sync::PoisonError::into_inner);
                        let start = r.start;
                        r.failure =
                            step_range(params, &c, input, start, &mut r.out, steps, &mut scratch);
                    }
                };
                pool.run(&job);
                ranges
                    .into_iter()
                    .map(|r| {
                        r.into_inner()
                            .unwrap_or_else(std::sync::PoisonError::into_inner)
                            .failure
                    })
                    .fold(None, RowFailure::earliest)
            }
        };
        if let Some(f) = failure {
            return Err(f.into_error());
        }
        std::mem::swap(&mut self.x, &mut self.next);
        for _ in 0..steps {
            self.t += self.dt;
        }
        Ok(())
    }
}

/// A unit of work of a multi-threaded step: rows `start .. start + out.len()` and what became
/// of them.
struct Range<'a> {
    start: usize,
    out: Out<'a>,
    failure: Option<RowFailure>,
}

/// Where a range's new states go: structure-of-arrays (the next state) and, optionally, also
/// row-major (12 entries per row).
struct Out<'a> {
    soa: [&'a mut [f64]; 12],
    rows: Option<&'a mut [MaybeUninit<f64>]>,
}

impl Out<'_> {
    /// Rows of this output.
    fn len(&self) -> usize {
        self.soa[0].len()
    }

    /// The first `len` rows, and the rest.
    fn split_at(self, len: usize) -> (Self, Self) {
        let mut head: [&mut [f64]; 12] = Default::default();
        let mut tail: [&mut [f64]; 12] = Default::default();
        for (k, s) in self.soa.into_iter().enumerate() {
            let (a, b) = s.split_at_mut(len);
            head[k] = a;
            tail[k] = b;
        }
        let (rows_head, rows_tail) = match self.rows {
            Some(r) => {
                let (a, b) = r.split_at_mut(12 * len);
                (Some(a), Some(b))
            }
            None => (None, None),
        };
        (
            Self {
                soa: head,
                rows: rows_head,
            },
            Self {
                soa: tail,
                rows: rows_tail,
            },
        )
    }
}

/// The inputs of one step, borrowed structure-of-arrays.
struct Input<'a> {
    x: [&'a [f64]; 12],
    u: &'a [f64],
    m: [&'a [f64]; 3],
}

/// Steps rows `start .. start + out.len()` `steps` times into `out` (indexed from 0 at
/// `start`). Returns the range's earliest failure; `out` is then partly written.
fn step_range(
    params: &Params,
    c: &Consts,
    input: &Input<'_>,
    start: usize,
    out: &mut Out<'_>,
    steps: usize,
    scratch: &mut Scratch,
) -> Option<RowFailure> {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above), the only requirement of a
            // `#[target_feature(enable = "avx2")]` function.
            return unsafe { step_range_avx2(params, c, input, start, out, steps, scratch) };
        }
    }
    step_range_body(params, c, input, start, out, steps, scratch)
}

/// [`step_range_body`] compiled for AVX2 (4 `f64` lanes per instruction instead of SSE2's 2).
/// Same operations, same rounding: only the instruction width differs.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn step_range_avx2(
    params: &Params,
    c: &Consts,
    input: &Input<'_>,
    start: usize,
    out: &mut Out<'_>,
    steps: usize,
    scratch: &mut Scratch,
) -> Option<RowFailure> {
    step_range_body(params, c, input, start, out, steps, scratch)
}

/// The chunk loop: each chunk is loaded once, stepped `steps` times in lane arrays and stored.
#[inline(always)]
fn step_range_body(
    params: &Params,
    c: &Consts,
    input: &Input<'_>,
    start: usize,
    out: &mut Out<'_>,
    steps: usize,
    scratch: &mut Scratch,
) -> Option<RowFailure> {
    let len = out.len();
    let mut failure: Option<RowFailure> = None;
    let Scratch { stages, bufs } = scratch;
    let mut base = 0;
    while base < len {
        // After a failure at sub-step j in a lower chunk, only a failure before j can come
        // first, so later chunks are stepped no further than that (and not stored).
        let limit = failure.as_ref().map_or(steps, |f| f.sub_step);
        if limit == 0 {
            break;
        }
        let row0 = start + base;
        let lanes = LANES.min(len - base);
        let x = &mut bufs[0];
        let mut u = [0.0; LANES];
        let mut m = [[0.0; LANES]; 3];
        if lanes == LANES {
            // Fixed-length copies: a few vector loads, no call.
            for k in 0..12 {
                x[k] = lane_array(&input.x[k][row0..]);
            }
            u = lane_array(&input.u[row0..]);
            for k in 0..3 {
                m[k] = lane_array(&input.m[k][row0..]);
            }
        } else {
            // A partial last chunk is padded with the zero state and zero input, which stays
            // finite and far from the singularity for any number of steps (it only falls).
            *x = [[0.0; LANES]; 12];
            for k in 0..12 {
                x[k][..lanes].copy_from_slice(&input.x[k][row0..row0 + lanes]);
            }
            u[..lanes].copy_from_slice(&input.u[row0..row0 + lanes]);
            for k in 0..3 {
                m[k][..lanes].copy_from_slice(&input.m[k][row0..row0 + lanes]);
            }
        }
        let m_sum = moment_sums(&m);
        let mut failed = None;
        for sub_step in 0..limit {
            let [a, b] = &mut *bufs;
            let (x, next) = if sub_step % 2 == 0 {
                (&*a, b)
            } else {
                (&*b, a)
            };
            let flagged = rk4_lanes(c, x, &u, &m, &m_sum, stages, next);
            if flagged != 0 {
                // Rare: recompute the flagged lanes with the scalar step (in lane order, so the
                // first error is the chunk's lowest failing row at this sub-step).
                for lane in 0..lanes {
                    if flagged & (1 << lane) == 0 {
                        continue;
                    }
                    let row = row0 + lane;
                    let s = State::from_fn(|k, _| x[k][lane]);
                    let mi = Vector3::new(m[0][lane], m[1][lane], m[2][lane]);
                    match scalar_step(params, c.dt, &s, u[lane], &mi) {
                        Ok(s) => {
                            for k in 0..12 {
                                next[k][lane] = s[k];
                            }
                        }
                        Err(source) => {
                            failed = Some(RowFailure {
                                sub_step,
                                row,
                                source,
                            });
                            break;
                        }
                    }
                }
                if failed.is_some() {
                    break;
                }
            }
        }
        if failed.is_some() {
            failure = RowFailure::earliest(failure, failed);
        } else if failure.is_none() {
            // After `limit` sub-steps the state is in buffer `limit mod 2`.
            let x = &bufs[limit % 2];
            let o = base;
            if lanes == LANES {
                for k in 0..12 {
                    out.soa[k][o..o + LANES].copy_from_slice(&x[k]);
                }
            } else {
                for k in 0..12 {
                    out.soa[k][o..o + lanes].copy_from_slice(&x[k][..lanes]);
                }
            }
            if let Some(rows) = out.rows.as_deref_mut() {
                // Row-major while the chunk is in L1.
                for (r, row) in rows[12 * o..12 * (o + lanes)]
                    .chunks_exact_mut(12)
                    .enumerate()
                {
                    for k in 0..12 {
                        row[k] = MaybeUninit::new(x[k][r]);
                    }
                }
            }
        }
        base += lanes;
    }
    failure
}

/// The first [`LANES`] entries of `s` as an array.
#[inline(always)]
fn lane_array(s: &[f64]) -> [f64; LANES] {
    let mut a = [0.0; LANES];
    a.copy_from_slice(&s[..LANES]);
    a
}

/// `M.sum()` per lane, as [`crate::model::check_finite`] sums it (nalgebra folds from +0): the
/// inputs are held over the call, so this part of its test is summed once per chunk.
#[inline(always)]
fn moment_sums(m: &[[f64; LANES]; 3]) -> [f64; LANES] {
    let mut sum = [0.0; LANES];
    for i in 0..LANES {
        sum[i] = ((0.0 + m[0][i]) + m[1][i]) + m[2][i];
    }
    sum
}

/// The scalar step that `quadrs.Simulator` takes (the reference each row must equal).
fn scalar_step(
    params: &Params,
    dt: f64,
    x: &State,
    u: f64,
    m: &Vector3<f64>,
) -> Result<State, DynamicsError> {
    crate::integrate::rk4_step(|_t, s| crate::model::deriv(params, s, u, m), 0.0, x, dt)
}

/// RK4 of eq. (13) on one chunk, in the operation order of [`crate::integrate::rk4_step`].
/// `m_sum` is [`moment_sums`] of `m`. Returns a bit mask of the lanes that the scalar step
/// rejects (at some stage input).
#[inline(always)]
fn rk4_lanes(
    c: &Consts,
    x: &Block,
    u: &[f64; LANES],
    m: &[[f64; LANES]; 3],
    m_sum: &[f64; LANES],
    stages: &mut Stages,
    next: &mut Block,
) -> u32 {
    let Stages { k1, k2, k3, k4, s } = stages;
    let mut ok = [true; LANES];
    deriv_lanes(c, x, u, m, m_sum, k1, &mut ok);
    axpy(x, k1, c.h2, s);
    deriv_lanes(c, s, u, m, m_sum, k2, &mut ok);
    axpy(x, k2, c.h2, s);
    deriv_lanes(c, s, u, m, m_sum, k3, &mut ok);
    axpy(x, k3, c.dt, s);
    deriv_lanes(c, s, u, m, m_sum, k4, &mut ok);
    // x + (k1 + (k2 + k3)·2 + k4)·(dt/6), as nalgebra evaluates it element by element.
    for k in 0..12 {
        for i in 0..LANES {
            next[k][i] = x[k][i] + (k1[k][i] + (k2[k][i] + k3[k][i]) * 2.0 + k4[k][i]) * c.dt6;
        }
    }
    let mut mask = 0u32;
    for (i, o) in ok.iter().enumerate() {
        mask |= u32::from(!o) << i;
    }
    mask
}

/// `out = x + k·h` per element (an RK4 stage input).
#[inline(always)]
fn axpy(x: &Block, k: &Block, h: f64, out: &mut Block) {
    for c in 0..12 {
        for i in 0..LANES {
            out[c][i] = x[c][i] + k[c][i] * h;
        }
    }
}
/// eq. (13) on one chunk: `d = ζ̇(x, u, M)`, in the operation order of
/// [`crate::model::deriv`]. Clears `ok` for exactly the lanes that [`crate::model::deriv`]
/// rejects (`m_sum` is [`moment_sums`] of `m`).
#[inline(always)]
fn deriv_lanes(
    c: &Consts,
    x: &Block,
    u: &[f64; LANES],
    m: &[[f64; LANES]; 3],
    m_sum: &[f64; LANES],
    d: &mut Block,
    ok: &mut [bool; LANES],
) {
    // model::check_finite: x.sum() + u + M.sum() + F.sum() is finite, summed in its order (the
    // zero external force adds +0, which changes no sum's finiteness); and
    // kinematics::check_pitch: θ finite and |θ| < the limit (false for NaN).
    for i in 0..LANES {
        let mut sum = 0.0;
        for k in 0..12 {
            sum += x[k][i];
        }
        let sum = (sum + u[i]) + m_sum[i];
        ok[i] &= sum.is_finite() & (x[state::THETA][i].abs() < PITCH_LIMIT);
    }
    let mut sf = [0.0; LANES];
    let mut cf = [0.0; LANES];
    let mut st = [0.0; LANES];
    let mut ct = [0.0; LANES];
    let mut sp = [0.0; LANES];
    let mut cp = [0.0; LANES];
    sin_cos_lanes(&x[state::PHI], &mut sf, &mut cf);
    sin_cos_lanes(&x[state::THETA], &mut st, &mut ct);
    sin_cos_lanes(&x[state::PSI], &mut sp, &mut cp);
    for i in 0..LANES {
        let (sf, cf, st, ct, sp, cp) = (sf[i], cf[i], st[i], ct[i], sp[i], cp[i]);
        // Translational part: third column of R (eq. 6) times −u/m, plus g e₃ (eq. 13).
        let thrust_acc = -u[i] * c.inv_m;
        d[state::X][i] = x[state::VX][i];
        d[state::Y][i] = x[state::VY][i];
        d[state::Z][i] = x[state::VZ][i];
        d[state::VX][i] = (cp * st * cf + sf * sp) * thrust_acc + c.force_acc;
        d[state::VY][i] = (-sf * cp + st * cf * sp) * thrust_acc + c.force_acc;
        d[state::VZ][i] = ct * cf * thrust_acc + c.g + c.force_acc;

        // ξ̇ = L_ib ω (eq. 7, 8), summed column by column as nalgebra's gemv does.
        let (p, q, r) = (x[state::P][i], x[state::Q][i], x[state::R][i]);
        let sec = 1.0 / ct;
        let tan = st * sec;
        d[state::PHI][i] = (1.0 * p + sf * tan * q) + cf * tan * r;
        d[state::THETA][i] = (0.0 * p + cf * q) + -sf * r;
        d[state::PSI][i] = (0.0 * p + sf * sec * q) + cf * sec * r;

        // ω̇ = J⁻¹ ((Jω) × ω + M) with diagonal J (eq. 9, 10).
        let (jwx, jwy, jwz) = (c.jx * p, c.jy * q, c.jz * r);
        let gx = jwy * r - jwz * q;
        let gy = jwz * p - jwx * r;
        let gz = jwx * q - jwy * p;
        d[state::P][i] = (gx + m[0][i]) / c.jx;
        d[state::Q][i] = (gy + m[1][i]) / c.jy;
        d[state::R][i] = (gz + m[2][i]) / c.jz;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensors::Rng;

    /// A random state well inside the envelope (|θ| ≤ 1, |ω| ≤ 1 rad/s) so that 200 steps of
    /// 1 ms cannot reach the singularity, with yaw far from 0 to exercise argument reduction.
    fn mild_state(rng: &mut Rng) -> State {
        let mut s = State::zeros();
        for k in 0..6 {
            s[k] = rng.uniform_range(-20.0, 20.0);
        }
        s[state::PHI] = rng.uniform_range(-3.2, 3.2);
        s[state::THETA] = rng.uniform_range(-1.0, 1.0);
        s[state::PSI] = rng.uniform_range(-40.0, 40.0);
        for k in state::P..=state::R {
            s[k] = rng.uniform_range(-1.0, 1.0);
        }
        s
    }

    fn batch_of(params: Params, rows: &[State]) -> BatchSim {
        let mut b = BatchSim::new(rows.len(), params, 1e-3).unwrap();
        let flat: Vec<f64> = rows.iter().flat_map(|r| r.iter().copied()).collect();
        b.set_rows(&flat).unwrap();
        b
    }

    fn scalar(p: &Params, x: &State, u: f64, m: &Vector3<f64>) -> Result<State, DynamicsError> {
        crate::integrate::rk4_step(|_t, s| crate::model::deriv(p, s, u, m), 0.0, x, 1e-3)
    }

    fn assert_rows_bitwise(b: &BatchSim, expected: &[State], step: usize) {
        for (i, e) in expected.iter().enumerate() {
            let got = b.row(i);
            for k in 0..12 {
                assert_eq!(
                    got[k].to_bits(),
                    e[k].to_bits(),
                    "step {step}, row {i}, entry {}: batch {} vs scalar {}",
                    state::NAMES[k],
                    got[k],
                    e[k]
                );
            }
        }
    }

    /// Runs `steps` random-input steps of a batch and of the scalar step side by side.
    fn compare_over_steps(n: usize, steps: usize, threads: usize, seed: u64) {
        let p = Params {
            m: 1.3,
            jx: 0.011,
            jy: 0.013,
            jz: 0.029,
            ..Params::default()
        };
        let mut rng = Rng::new(seed);
        let mut rows: Vec<State> = (0..n).map(|_| mild_state(&mut rng)).collect();
        let mut b = batch_of(p, &rows);
        b.set_threads(NonZeroUsize::new(threads).unwrap());
        let mut u = vec![0.0; n];
        let mut m = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
        for step in 0..steps {
            for i in 0..n {
                u[i] = rng.uniform_range(0.0, 25.0);
                for axis in &mut m {
                    axis[i] = rng.uniform_range(-0.05, 0.05);
                }
                let mi = Vector3::new(m[0][i], m[1][i], m[2][i]);
                rows[i] = scalar(&p, &rows[i], u[i], &mi).unwrap();
            }
            b.step(&u, [&m[0], &m[1], &m[2]]).unwrap();
            assert_rows_bitwise(&b, &rows, step);
        }
        assert_eq!(
            b.t().to_bits(),
            (0..steps).fold(0.0, |t, _| t + 1e-3f64).to_bits()
        );
    }

    #[test]
    fn rows_equal_scalar_rk4_bit_for_bit_over_many_steps() {
        // 37 is not a multiple of LANES: the padded last chunk is covered too.
        compare_over_steps(37, 200, 1, 1);
    }

    #[test]
    fn rows_equal_scalar_rk4_bit_for_bit_on_several_threads() {
        compare_over_steps(3 * MIN_VEHICLES_PER_THREAD + 5, 20, 3, 2);
    }

    #[test]
    fn shares_cover_the_rows_in_whole_chunks_and_shrink_to_the_minimum() {
        for (n, parts) in [
            (4096, 2),
            (2051, 2),
            (3 * 1024 + 5, 3),
            (100_000, 4),
            (1024, 1),
        ] {
            let mut lens = Vec::new();
            let mut start = 0;
            while start < n {
                let len = share_rows(n - start, parts);
                assert!(len > 0);
                lens.push(len);
                start += len;
            }
            assert_eq!(start, n);
            let (last, whole) = lens.split_last().unwrap();
            assert!(*last <= MIN_SHARE_ROWS.max(n - whole.iter().sum::<usize>()));
            for w in whole.windows(2) {
                assert!(w[1] <= w[0], "{lens:?}");
            }
            for len in whole {
                assert!(len % LANES == 0, "{lens:?}");
                assert!((MIN_SHARE_ROWS..=MAX_SHARE_ROWS).contains(len), "{lens:?}");
            }
        }
        // The benchmark's case: 13 full units, then shrinking ones.
        let mut lens = Vec::new();
        let mut left = 4096;
        while left > 0 {
            let len = share_rows(left, 2);
            lens.push(len);
            left -= len;
        }
        let mut want = vec![MAX_SHARE_ROWS; 13];
        want.extend([192, 144, 112, 80, 64, 64, 64, 48]);
        assert_eq!(lens, want);
    }

    #[test]
    fn rows_equal_scalar_rk4_bit_for_bit_on_two_threads_one_step_per_call() {
        // The benchmark's case: n = 4096 on 2 threads, one step per call, the returned rows
        // written during the step into a buffer that starts uninitialized. Calls follow each
        // other at once (the worker still spinning) or after a pause longer than the spin (the
        // worker parked): both wake-ups must hand out every range exactly once.
        let p = Params::default();
        let n = 4096;
        let mut rng = Rng::new(4);
        let mut rows: Vec<State> = (0..n).map(|_| mild_state(&mut rng)).collect();
        let mut b = batch_of(p, &rows);
        b.set_threads(NonZeroUsize::new(2).unwrap());
        let mut u = vec![0.0; n];
        let mut m = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
        let mut out = vec![MaybeUninit::<f64>::uninit(); 12 * n];
        for call in 0..12 {
            for i in 0..n {
                u[i] = rng.uniform_range(0.0, 25.0);
                for axis in &mut m {
                    axis[i] = rng.uniform_range(-0.05, 0.05);
                }
                let mi = Vector3::new(m[0][i], m[1][i], m[2][i]);
                rows[i] = scalar(&p, &rows[i], u[i], &mi).unwrap();
            }
            if call % 3 == 2 {
                std::thread::sleep(4 * pool::SPIN);
            }
            b.step_n_rows_uninit(&u, [&m[0], &m[1], &m[2]], NonZeroUsize::MIN, &mut out)
                .unwrap();
            assert_rows_bitwise(&b, &rows, call);
            for (i, want) in rows.iter().enumerate() {
                for k in 0..12 {
                    // SAFETY: a successful step wrote every entry.
                    let got = unsafe { out[12 * i + k].assume_init() };
                    assert_eq!(got.to_bits(), want[k].to_bits(), "call {call}, row {i}");
                }
            }
        }
    }

    /// `calls` calls of `step_n(steps)` with random inputs against the scalar step repeated
    /// `steps` times per call with the same (held) input, and against `steps` single steps.
    fn compare_held_steps(n: usize, calls: usize, steps: usize, threads: usize, seed: u64) {
        let p = Params::default();
        let mut rng = Rng::new(seed);
        let mut rows: Vec<State> = (0..n).map(|_| mild_state(&mut rng)).collect();
        let mut held = batch_of(p, &rows);
        held.set_threads(NonZeroUsize::new(threads).unwrap());
        let mut single = held.clone();
        let mut u = vec![0.0; n];
        let mut m = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
        let k = NonZeroUsize::new(steps).unwrap();
        for call in 0..calls {
            for i in 0..n {
                u[i] = rng.uniform_range(0.0, 25.0);
                for axis in &mut m {
                    axis[i] = rng.uniform_range(-0.05, 0.05);
                }
                let mi = Vector3::new(m[0][i], m[1][i], m[2][i]);
                for _ in 0..steps {
                    rows[i] = scalar(&p, &rows[i], u[i], &mi).unwrap();
                }
            }
            held.step_n(&u, [&m[0], &m[1], &m[2]], k).unwrap();
            for _ in 0..steps {
                single.step(&u, [&m[0], &m[1], &m[2]]).unwrap();
            }
            assert_rows_bitwise(&held, &rows, call);
            assert_eq!(held.t().to_bits(), single.t().to_bits());
        }
        let t = (0..calls * steps).fold(0.0, |t, _| t + 1e-3f64);
        assert_eq!(held.t().to_bits(), t.to_bits());
    }

    #[test]
    fn held_steps_equal_the_scalar_step_repeated_bit_for_bit() {
        // 37: a padded partial chunk stepped many times over.
        for steps in [1, 2, 5, 7] {
            compare_held_steps(37, 6, steps, 1, 20 + steps as u64);
        }
    }

    #[test]
    fn held_steps_equal_the_scalar_step_repeated_on_several_threads() {
        // Ranges of unequal length (the last one short and ending in a partial chunk), and a
        // pool reused over several calls.
        compare_held_steps(3 * MIN_VEHICLES_PER_THREAD + 5, 3, 5, 3, 30);
        compare_held_steps(2 * MIN_VEHICLES_PER_THREAD + 1, 2, 3, 2, 31);
    }

    #[test]
    fn rows_written_during_the_step_equal_write_rows_after_it() {
        let p = Params::default();
        for (n, threads) in [(37, 1), (3 * MIN_VEHICLES_PER_THREAD + 5, 3)] {
            let mut rng = Rng::new(50 + n as u64);
            let rows: Vec<State> = (0..n).map(|_| mild_state(&mut rng)).collect();
            let mut a = batch_of(p, &rows);
            a.set_threads(NonZeroUsize::new(threads).unwrap());
            let mut b = a.clone();
            let u: Vec<f64> = (0..n).map(|_| rng.uniform_range(0.0, 25.0)).collect();
            let m: [Vec<f64>; 3] =
                std::array::from_fn(|_| (0..n).map(|_| rng.uniform_range(-0.05, 0.05)).collect());
            let k = NonZeroUsize::new(3).unwrap();
            let mut during = vec![f64::NAN; 12 * n];
            a.step_n_rows(&u, [&m[0], &m[1], &m[2]], k, &mut during)
                .unwrap();
            b.step_n(&u, [&m[0], &m[1], &m[2]], k).unwrap();
            let mut after = vec![0.0; 12 * n];
            b.write_rows(&mut after).unwrap();
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<u64>>();
            assert_eq!(bits(&during), bits(&after), "n = {n}");
            a.write_rows(&mut after).unwrap();
            assert_eq!(bits(&during), bits(&after), "n = {n}: the state itself");
        }
        let mut b = BatchSim::new(3, p, 1e-3).unwrap();
        assert_eq!(
            b.step_n_rows(&[0.0; 3], [&[0.0; 3]; 3], NonZeroUsize::MIN, &mut [0.0; 35]),
            Err(BatchError::Length {
                what: "output rows",
                expected: 36,
                got: 35
            })
        );
        assert_eq!(b.t(), 0.0);
    }

    /// A state that steps into the Euler singularity in exactly sub-step `j` (0-based) of
    /// 1 ms steps: θ climbs at q = 10 rad/s (φ = p = r = 0 keeps q constant) and the k4 stage of
    /// step `j` is the first to cross the limit.
    fn fails_in_step(j: usize) -> State {
        let mut s = State::zeros();
        let q = 10.0;
        s[state::Q] = q;
        s[state::THETA] = PITCH_LIMIT - q * 1e-3 * (j as f64 + 0.5);
        s
    }

    #[test]
    fn held_step_error_is_the_first_a_sequence_of_steps_meets_and_changes_nothing() {
        let p = Params::default();
        let n = 2 * MIN_VEHICLES_PER_THREAD + 3;
        let mut rng = Rng::new(40);
        let mut rows: Vec<State> = (0..n)
            .map(|_| {
                let mut s = mild_state(&mut rng);
                s[state::THETA] *= 0.3;
                s
            })
            .collect();
        // In chunk 0: row 2 fails in sub-step 4, row 5 (higher) earlier, in sub-step 3. In the
        // last range (with two threads): row 2000 fails in sub-step 1, before both.
        rows[2] = fails_in_step(4);
        rows[5] = fails_in_step(3);
        rows[2000] = fails_in_step(1);
        let zero = vec![0.0; n];
        let u = vec![0.0; n];
        let k = NonZeroUsize::new(6).unwrap();
        for (rows, want_row, want_sub_step) in [
            (rows.clone(), 2000, 1),
            (
                {
                    let mut r = rows.clone();
                    r[2000] = State::zeros();
                    r
                },
                5,
                3,
            ),
        ] {
            for threads in [1, 2] {
                let mut b = batch_of(p, &rows);
                b.set_threads(NonZeroUsize::new(threads).unwrap());
                // The reference: single steps until the first error.
                let mut seq = b.clone();
                let mut seq_err = None;
                for j in 0..6 {
                    if let Err(BatchError::Row { row, source, .. }) =
                        seq.step(&u, [&zero, &zero, &zero])
                    {
                        seq_err = Some((j, row, source));
                        break;
                    }
                }
                let (j, row, source) = seq_err.expect("a row fails within 6 steps");
                assert_eq!((row, j), (want_row, want_sub_step));
                let err = b.step_n(&u, [&zero, &zero, &zero], k).unwrap_err();
                assert_eq!(
                    err,
                    BatchError::Row {
                        row,
                        sub_step: j,
                        source
                    }
                );
                assert!(
                    err.to_string().starts_with(&format!(
                        "row {row} at sub-step {} of the call: Euler singularity",
                        j + 1
                    )),
                    "{err}"
                );
                // Nothing changed, not even the sub-steps before the failing one.
                assert_eq!(b.t(), 0.0);
                for (i, r) in rows.iter().enumerate() {
                    assert_eq!(&b.row(i), r, "row {i}");
                }
            }
        }
    }

    #[test]
    fn rows_equal_scalar_rk4_bit_for_bit_across_the_envelope() {
        // One step from many states spread over the whole valid envelope: large angles (argument
        // reduction of sin/cos), θ close to the limit, fast rates, signed zeros, large thrust.
        let p = Params::default();
        let mut rng = Rng::new(3);
        let n = 4099;
        let mut rows = Vec::with_capacity(n);
        let mut u = vec![0.0; n];
        let mut m = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
        for i in 0..n {
            let mut s = State::zeros();
            for k in 0..12 {
                s[k] = rng.uniform_range(-50.0, 50.0);
            }
            s[state::PHI] = rng.uniform_range(-1e3, 1e3);
            s[state::PSI] = rng.uniform_range(-1e5, 1e5);
            s[state::THETA] = rng.uniform_range(-1.5, 1.5);
            match i % 5 {
                0 => s[state::THETA] = (1.570_796_2 - 1e-4) * if i % 2 == 0 { 1.0 } else { -1.0 },
                // Every entry a zero of random sign: the 0·p terms of nalgebra's L_ib ω and the
                // +0 external force decide the sign of the result here.
                1 => s = State::from_fn(|_, _| if rng.uniform() < 0.5 { -0.0 } else { 0.0 }),
                _ => {}
            }
            let signed_zero = |rng: &mut Rng| if rng.uniform() < 0.5 { -0.0 } else { 0.0 };
            u[i] = if i % 5 == 1 {
                signed_zero(&mut rng)
            } else {
                rng.uniform_range(-10.0, 100.0)
            };
            for axis in &mut m {
                axis[i] = if i % 5 == 1 {
                    signed_zero(&mut rng)
                } else {
                    rng.uniform_range(-2.0, 2.0)
                };
            }
            rows.push(s);
        }
        let expected: Vec<Result<State, DynamicsError>> = (0..n)
            .map(|i| scalar(&p, &rows[i], u[i], &Vector3::new(m[0][i], m[1][i], m[2][i])))
            .collect();
        // The whole batch fails on the first row the scalar step rejects (a fast pitch rate near
        // the limit can step into the singularity), with that row's scalar error.
        let first_bad = (0..n).find(|&i| expected[i].is_err()).unwrap();
        let mut all = batch_of(p, &rows);
        assert_eq!(
            all.step(&u, [&m[0], &m[1], &m[2]]),
            Err(BatchError::Row {
                row: first_bad,
                sub_step: 0,
                source: expected[first_bad].unwrap_err()
            })
        );
        // Without the rejected rows, every row is the scalar step's.
        let keep: Vec<usize> = (0..n).filter(|&i| expected[i].is_ok()).collect();
        assert!(keep.len() > n / 2, "{} of {n} rows kept", keep.len());
        let rows_kept: Vec<State> = keep.iter().map(|&i| rows[i]).collect();
        let pick = |v: &[f64]| keep.iter().map(|&i| v[i]).collect::<Vec<f64>>();
        let (uk, m0, m1, m2) = (pick(&u), pick(&m[0]), pick(&m[1]), pick(&m[2]));
        let mut b = batch_of(p, &rows_kept);
        b.step(&uk, [&m0, &m1, &m2]).unwrap();
        let want: Vec<State> = keep.iter().map(|&i| expected[i].unwrap()).collect();
        assert_rows_bitwise(&b, &want, 0);
    }

    /// Distance in units in the last place (same sign assumed; a sign change counts as far).

    #[test]
    fn lane_derivative_equals_model_deriv_bit_for_bit_at_signed_zeros() {
        // The RK4 sums rarely let the sign of a zero derivative through, so check eq. (13) itself:
        // every combination of signed zeros in (p, q, r, φ) and of the thrust sign.
        let p = Params::default();
        let c = Consts::new(&p, 1e-3);
        let mut cases = Vec::new();
        for bits in 0..32u32 {
            let z = |k: u32| if bits & (1 << k) == 0 { 0.0 } else { -0.0 };
            let mut s = State::from_fn(|_, _| z(4));
            s[state::PHI] = z(0);
            s[state::P] = z(1);
            s[state::Q] = z(2);
            s[state::R] = z(3);
            cases.push((s, z(4), Vector3::new(z(1), z(2), z(3))));
        }
        let mut rng = Rng::new(13);
        for _ in 0..64 {
            cases.push((
                mild_state(&mut rng),
                rng.uniform_range(0.0, 20.0),
                Vector3::zeros(),
            ));
        }
        for chunk in cases.chunks(LANES) {
            let mut x: Block = [[0.0; LANES]; 12];
            let mut u = [0.0; LANES];
            let mut m = [[0.0; LANES]; 3];
            for (i, (s, ui, mi)) in chunk.iter().enumerate() {
                for k in 0..12 {
                    x[k][i] = s[k];
                }
                u[i] = *ui;
                for a in 0..3 {
                    m[a][i] = mi[a];
                }
            }
            let mut d: Block = [[0.0; LANES]; 12];
            let mut ok = [true; LANES];
            deriv_lanes(&c, &x, &u, &m, &moment_sums(&m), &mut d, &mut ok);
            for (i, (s, ui, mi)) in chunk.iter().enumerate() {
                let want = crate::model::deriv(&p, s, *ui, mi).unwrap();
                for k in 0..12 {
                    assert_eq!(
                        d[k][i].to_bits(),
                        want[k].to_bits(),
                        "entry {}: lanes {} vs deriv {} for {s:?}",
                        state::NAMES[k],
                        d[k][i],
                        want[k]
                    );
                }
            }
        }
    }

    #[test]
    fn hover_stays_put() {
        let p = Params::default();
        let mut hover = State::zeros();
        hover[state::Z] = -2.0;
        hover[state::PSI] = 0.7;
        let mut b = batch_of(p, &[hover; 11]);
        let u = vec![p.m * p.g; 11];
        let zero = vec![0.0; 11];
        for _ in 0..1000 {
            b.step(&u, [&zero, &zero, &zero]).unwrap();
        }
        for i in 0..11 {
            assert!((b.row(i) - hover).abs().max() < 1e-12, "{}", b.row(i));
        }
    }

    #[test]
    fn singularity_error_names_the_lowest_row_and_changes_nothing() {
        let p = Params::default();
        let n = 2 * MIN_VEHICLES_PER_THREAD + 3;
        let mut rows = vec![State::zeros(); n];
        rows[n - 2][state::THETA] = std::f64::consts::FRAC_PI_2 - 1e-5;
        rows[1500][state::THETA] = -std::f64::consts::FRAC_PI_2;
        for threads in [1, 2] {
            let mut b = batch_of(p, &rows);
            b.set_threads(NonZeroUsize::new(threads).unwrap());
            let u = vec![1.0; n];
            let zero = vec![0.0; n];
            let err = b.step(&u, [&zero, &zero, &zero]).unwrap_err();
            assert_eq!(
                err,
                BatchError::Row {
                    row: 1500,
                    sub_step: 0,
                    source: DynamicsError::EulerSingularity {
                        theta: -std::f64::consts::FRAC_PI_2
                    }
                }
            );
            assert!(
                err.to_string().starts_with("row 1500: Euler singularity"),
                "{err}"
            );
            assert_eq!(b.t(), 0.0);
            for (i, r) in rows.iter().enumerate() {
                assert_eq!(&b.row(i), r);
            }
        }
    }

    #[test]
    fn stepping_into_the_singularity_is_the_scalar_error() {
        // θ just inside the limit with a fast pitch rate: a later RK4 stage crosses it.
        let p = Params::default();
        let mut rows = vec![State::zeros(); 9];
        rows[6][state::THETA] = PITCH_LIMIT - 1e-6;
        rows[6][state::Q] = 10.0;
        let expected = scalar(&p, &rows[6], 0.0, &Vector3::zeros()).unwrap_err();
        assert!(
            matches!(expected, DynamicsError::EulerSingularity { theta } if theta > PITCH_LIMIT)
        );
        let mut b = batch_of(p, &rows);
        let zero = vec![0.0; 9];
        let err = b.step(&zero, [&zero, &zero, &zero]).unwrap_err();
        assert_eq!(
            err,
            BatchError::Row {
                row: 6,
                sub_step: 0,
                source: expected
            }
        );
    }

    #[test]
    fn non_finite_inputs_are_the_scalar_errors_with_their_row() {
        let p = Params::default();
        let n = 12;
        let zero = vec![0.0; n];
        let mut b = BatchSim::new(n, p, 1e-3).unwrap();
        let mut u = vec![p.m * p.g; n];
        u[10] = f64::NAN;
        assert_eq!(
            b.step(&u, [&zero, &zero, &zero]),
            Err(BatchError::Row {
                row: 10,
                sub_step: 0,
                source: DynamicsError::NonFinite { what: "thrust u" }
            })
        );
        let u = vec![p.m * p.g; n];
        let mut my = zero.clone();
        my[3] = f64::INFINITY;
        assert_eq!(
            b.step(&u, [&zero, &my, &zero]),
            Err(BatchError::Row {
                row: 3,
                sub_step: 0,
                source: DynamicsError::NonFinite { what: "moments M" }
            })
        );
        let mut rows = vec![0.0; 12 * n];
        rows[12 * 7 + state::VY] = f64::NAN;
        b.set_rows(&rows).unwrap();
        assert_eq!(
            b.step(&u, [&zero, &zero, &zero]),
            Err(BatchError::Row {
                row: 7,
                sub_step: 0,
                source: DynamicsError::NonFinite { what: "state" }
            })
        );
    }

    #[test]
    fn the_lane_flags_are_exactly_the_rows_the_scalar_step_rejects() {
        // Rows with a few entries (state, u or M) of any magnitude up to f64::MAX, infinities
        // and NaN, so that the scalar step's sum overflows in some summation orders and not in
        // others: each row, alone in a batch (a chunk padded with zero lanes), is accepted with
        // the scalar step's bits or rejected with its error.
        let p = Params::default();
        let mut rng = Rng::new(77);
        let mut accepted_huge = 0;
        let mut rejected = 0;
        for _ in 0..6000 {
            let mut v = [0.0; 16];
            for (k, e) in v.iter_mut().enumerate() {
                *e = match k {
                    state::THETA => rng.uniform_range(-1.0, 1.0),
                    12 => rng.uniform_range(0.0, 20.0),
                    _ => rng.uniform_range(-2.0, 2.0),
                };
            }
            for _ in 0..=((rng.uniform() * 3.0) as usize) {
                let k = ((rng.uniform() * 16.0) as usize).min(15);
                let sign = if rng.uniform() < 0.5 { -1.0 } else { 1.0 };
                let r = rng.uniform();
                v[k] = sign
                    * if r < 0.7 {
                        10f64.powf(rng.uniform_range(300.0, 308.25))
                    } else if r < 0.85 {
                        f64::MAX
                    } else if r < 0.95 {
                        f64::INFINITY
                    } else {
                        f64::NAN
                    };
            }
            let row = State::from_fn(|k, _| v[k]);
            let (u, m) = (v[12], Vector3::new(v[13], v[14], v[15]));
            let want = scalar(&p, &row, u, &m);
            let mut b = batch_of(p, &[row]);
            let got = b.step(&[u], [&[m[0]], &[m[1]], &[m[2]]]);
            match want {
                Ok(s) => {
                    assert_eq!(got, Ok(()), "{row:?}, u {u}, M {m:?}");
                    accepted_huge += usize::from(v.iter().any(|e| e.abs() > 1e300));
                    for k in 0..12 {
                        let (g, w) = (b.row(0)[k], s[k]);
                        assert!(
                            g.to_bits() == w.to_bits() || (g.is_nan() && w.is_nan()),
                            "entry {k}: batch {g} vs scalar {w} for {row:?}"
                        );
                    }
                }
                Err(source) => {
                    rejected += 1;
                    assert_eq!(
                        got,
                        Err(BatchError::Row {
                            row: 0,
                            sub_step: 0,
                            source
                        }),
                        "{row:?}, u {u}, M {m:?}"
                    );
                }
            }
        }
        // Both outcomes are well represented.
        assert!(
            accepted_huge > 500 && rejected > 500,
            "{accepted_huge} {rejected}"
        );
    }

    #[test]
    fn huge_but_finite_rows_match_the_scalar_step_and_its_overflow_error() {
        // 1e301 is accepted by the scalar step, and so must it be by the batch, with the scalar
        // result. 1e308 twice overflows the scalar sum: its error.
        let p = Params::default();
        let mut rows = vec![State::zeros(); 5];
        rows[2][state::X] = 1e301;
        rows[4][state::X] = 1e308;
        rows[4][state::Y] = 1e308;
        let zero = vec![0.0; 5];
        let mut b = batch_of(p, &rows[..3]);
        b.step(&zero[..3], [&zero[..3], &zero[..3], &zero[..3]])
            .unwrap();
        let want: Vec<State> = rows[..3]
            .iter()
            .map(|r| scalar(&p, r, 0.0, &Vector3::zeros()).unwrap())
            .collect();
        assert_rows_bitwise(&b, &want, 0);
        let mut b = batch_of(p, &rows);
        assert_eq!(
            b.step(&zero, [&zero, &zero, &zero]),
            Err(BatchError::Row {
                row: 4,
                sub_step: 0,
                source: scalar(&p, &rows[4], 0.0, &Vector3::zeros()).unwrap_err()
            })
        );
    }

    #[test]
    fn sizes_lengths_and_step_are_validated() {
        let p = Params::default();
        assert_eq!(
            BatchSim::new(0, p, 1e-3).unwrap_err(),
            BatchError::BadSize { n: 0 }
        );
        assert_eq!(
            BatchSim::new(MAX_VEHICLES + 1, p, 1e-3).unwrap_err(),
            BatchError::BadSize {
                n: MAX_VEHICLES + 1
            }
        );
        assert!(matches!(
            BatchSim::new(3, p, 0.0),
            Err(BatchError::BadStep { .. })
        ));
        assert!(matches!(
            BatchSim::new(3, p, f64::NAN),
            Err(BatchError::BadStep { .. })
        ));
        let mut b = BatchSim::new(3, p, 1e-3).unwrap();
        let three = [0.0; 3];
        assert_eq!(
            b.step(&[0.0; 2], [&three, &three, &three]),
            Err(BatchError::Length {
                what: "u",
                expected: 3,
                got: 2
            })
        );
        assert_eq!(
            b.step(&three, [&three, &[0.0; 4], &three]),
            Err(BatchError::Length {
                what: "moments[1]",
                expected: 3,
                got: 4
            })
        );
        assert_eq!(
            b.set_rows(&[0.0; 35]),
            Err(BatchError::Length {
                what: "states",
                expected: 36,
                got: 35
            })
        );
    }

    #[test]
    fn row_round_trip_through_the_row_major_layout() {
        let mut rng = Rng::new(9);
        let rows: Vec<f64> = (0..12 * 19).map(|_| rng.uniform()).collect();
        let mut b = BatchSim::new(19, Params::default(), 1e-3).unwrap();
        b.set_rows(&rows).unwrap();
        let mut back = vec![0.0; rows.len()];
        b.write_rows(&mut back).unwrap();
        assert_eq!(back, rows);
        assert_eq!(b.component(state::PSI)[4], rows[12 * 4 + state::PSI]);
        assert_eq!(b.row(5)[state::Q], rows[12 * 5 + state::Q]);
    }
}
