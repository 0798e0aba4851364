//! `quadrs.BatchSimulator`: n vehicles of eq. (13) stepped together in Rust
//! (`quadd_dynamics::batch`); each row is exactly `quadrs.Simulator`'s RK4 step.

use std::mem::MaybeUninit;
use std::num::NonZeroUsize;
use std::sync::{Mutex, MutexGuard, TryLockError};
use std::thread::ThreadId;

use numpy::ndarray::Array2;
use numpy::{
    IntoPyArray, PyArray2, PyArrayDescrMethods, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2,
    PyUntypedArray, PyUntypedArrayMethods,
};
use pyo3::prelude::*;
use quadd_dynamics::DynamicsError;
use quadd_dynamics::batch::{BatchError, BatchSim, LANES, MAX_VEHICLES};

use crate::arrays::{Given, bounded_int};
use crate::errors::{
    NonFiniteError, ParameterError, QuadrsError, ShapeError, SingularityError, SolverError,
};
use crate::params::{PyParams, params_or_default};

/// Most plant steps one `step` call takes (`BatchSimulator.MAX_STEPS`): 10⁷, 10⁴ s at the
/// default dt = 1 ms. A longer propagation is several calls (bit for bit the same).
pub const MAX_STEPS: usize = 10_000_000;

/// Most threads a batch may use (`BatchSimulator.MAX_THREADS`), as `monte_carlo`'s `workers`.
pub const MAX_THREADS: usize = 4096;

/// Vehicle-steps of one block of a long call (the batch counted in whole chunks of [`LANES`]
/// vehicles, as it is stepped): between two blocks the call takes the GIL back to ask Python
/// whether Ctrl-C is pending. About 25–35 ms of RK4 on one core here; a call of at most this
/// much work runs in one piece.
const BLOCK_VEHICLE_STEPS: usize = 1 << 18;

/// What a step changes: the batch and its reused input buffers.
struct Stepper {
    sim: BatchSim,
    /// `u` copied out of numpy when it is not a contiguous float64 array (else read in place).
    u: Vec<f64>,
    /// The moments (n, 3) de-interleaved into structure-of-arrays, reused every step.
    m: [Vec<f64>; 3],
}

/// A batch of `n` vehicles of eq. (13) with one parameter set: `BatchSimulator(n, params=None,
/// dt=1e-3, threads=1)`; `reset(states (n, 12))`, `step(u (n,), moments (n, 3), steps=1) ->
/// (n, 12)`, attributes `state` (n, 12), `t` [s], `n`, `dt` [s], `threads`.
///
/// Row i of every step is bit for bit `Simulator.step(u[i], moments[i])` from state row i;
/// `steps=k` is k such steps with the inputs held (a zero-order hold), in one call.
///
/// One batch may be used from several Python threads: each call (a step, a reset, reading the
/// state) happens whole, one at a time, in the order the threads get to it — as with appends
/// to one list. A thread that finds the batch busy waits with the GIL released. A step is one
/// trajectory's next piece, so serializing is the only meaning concurrent steps can have;
/// refusing them (pyo3's "Already borrowed") would only move the lock into every caller.
#[pyclass(module = "quadrs._quadrs", frozen)]
pub struct BatchSimulator {
    n: usize,
    dt: f64,
    threads: usize,
    inner: Mutex<Stepper>,
    /// The thread that holds `inner`: a signal handler run on it during a step (between two
    /// blocks) that uses the batch gets an error instead of waiting for itself.
    owner: Mutex<Option<ThreadId>>,
}

/// `inner` locked by this thread, recorded in `owner` until dropped.
struct Held<'a> {
    stepper: MutexGuard<'a, Stepper>,
    owner: &'a Mutex<Option<ThreadId>>,
}

impl Drop for Held<'_> {
    fn drop(&mut self) {
        if let Ok(mut o) = self.owner.lock() {
            *o = None;
        }
    }
}

impl BatchSimulator {
    /// Takes the batch for one call, waiting (GIL released) while another thread uses it.
    fn lock(&self, py: Python<'_>) -> PyResult<Held<'_>> {
        let me = std::thread::current().id();
        loop {
            match self.inner.try_lock() {
                Ok(stepper) => {
                    if let Ok(mut o) = self.owner.lock() {
                        *o = Some(me);
                    }
                    return Ok(Held {
                        stepper,
                        owner: &self.owner,
                    });
                }
                Err(TryLockError::Poisoned(_)) => {
                    return Err(QuadrsError::new_err(
                        "this BatchSimulator is unusable: a step panicked inside it",
                    ));
                }
                Err(TryLockError::WouldBlock) => {
                    if self.owner.lock().is_ok_and(|o| *o == Some(me)) {
                        return Err(QuadrsError::new_err(
                            "this BatchSimulator is in the middle of a step on this thread (a \
                             signal handler or an input's __array__ called it back); use it \
                             after that step returns",
                        ));
                    }
                    // Wait for the holder without the GIL (it needs the GIL to finish), then
                    // race for the lock again with the GIL held.
                    py.detach(|| drop(self.inner.lock()));
                }
            }
        }
    }
}

#[pymethods]
impl BatchSimulator {
    /// `BatchSimulator.MAX_STEPS`: the most plant steps of one `step` call.
    #[classattr]
    const MAX_STEPS: usize = MAX_STEPS;

    /// `BatchSimulator.MAX_THREADS`: the most threads a batch may use.
    #[classattr]
    const MAX_THREADS: usize = MAX_THREADS;

    #[new]
    #[pyo3(
        signature = (n, params=None, dt=Given::Unset, threads=Given::Unset),
        text_signature = "(n, params=None, dt=1e-3, threads=1)"
    )]
    fn new(
        n: &Bound<'_, PyAny>,
        params: Option<PyRef<'_, PyParams>>,
        dt: Given<'_>,
        threads: Given<'_>,
    ) -> PyResult<Self> {
        let size_err = || {
            ParameterError::new_err(format!(
                "n must be an integer in 1..={MAX_VEHICLES} (vehicles), got {}",
                n.repr().map_or_else(|_| "?".to_string(), |r| r.to_string())
            ))
        };
        if n.is_instance_of::<pyo3::types::PyBool>() {
            return Err(size_err());
        }
        let n: usize = n.extract().map_err(|_| size_err())?;
        if n == 0 || n > MAX_VEHICLES {
            return Err(size_err());
        }
        let dt = dt.real_or(1e-3, "dt [s]")?;
        let params = params_or_default(params.as_deref())?;
        let mut sim = BatchSim::new(n, params, dt).map_err(batch_err)?;
        let threads = match threads {
            // The default: one thread.
            Given::Unset => NonZeroUsize::MIN,
            // None: every core this process may use.
            Given::Value(t) if t.is_none() => {
                std::thread::available_parallelism().unwrap_or(NonZeroUsize::MIN)
            }
            Given::Value(t) => {
                let t = bounded_int("threads (or None: all cores)", &t, 1, MAX_THREADS as i128)?;
                // In [1, MAX_THREADS], so it fits and is not zero.
                usize::try_from(t)
                    .ok()
                    .and_then(NonZeroUsize::new)
                    .unwrap_or(NonZeroUsize::MIN)
            }
        };
        sim.set_threads(threads);
        Ok(Self {
            n,
            dt,
            threads: sim.threads(),
            inner: Mutex::new(Stepper {
                sim,
                u: vec![0.0; n],
                m: std::array::from_fn(|_| vec![0.0; n]),
            }),
            owner: Mutex::new(None),
        })
    }

    /// Sets every state (n, 12) float64, pinned order, and the time back to 0.
    fn reset(&self, py: Python<'_>, states: &Bound<'_, PyAny>) -> PyResult<()> {
        let n = self.n;
        let arr = read_2d(states, "states", n, 12)?;
        let view = arr.as_array();
        let mut flat = Vec::with_capacity(12 * n);
        for (i, row) in view.rows().into_iter().enumerate() {
            if !row.iter().all(|v| v.is_finite()) {
                return Err(NonFiniteError::new_err(format!(
                    "states row {i} contains NaN or infinity: {:?}",
                    row.to_vec()
                )));
            }
            flat.extend(row.iter().copied());
        }
        self.lock(py)?
            .stepper
            .sim
            .set_rows(&flat)
            .map_err(batch_err)
    }

    /// `steps` RK4 steps of `dt` (default 1, at most `BatchSimulator.MAX_STEPS`) for every
    /// vehicle with thrust `u` (n,) [N] and moments (n, 3) [N m] held over all of them (a
    /// zero-order hold: `steps=5` is a 200 Hz control tick over the 1 kHz plant); returns the
    /// new states (n, 12). The result is bit for bit `steps` calls with `steps=1`; the time
    /// advances by `dt` per step. The GIL is released while stepping; a long call takes it
    /// back between blocks of steps to check for Ctrl-C (KeyboardInterrupt). On error (the
    /// earliest failing sub-step, and in it the lowest failing row) or interrupt nothing
    /// changes, not even the sub-steps before the failing one.
    #[pyo3(signature = (u, moments, steps=None), text_signature = "(self, u, moments, steps=1)")]
    fn step<'py>(
        &self,
        py: Python<'py>,
        u: &Bound<'py, PyAny>,
        moments: &Bound<'py, PyAny>,
        steps: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        // None (the default) is 1 step.
        let steps = steps.map_or(Ok(NonZeroUsize::MIN), read_steps)?;
        let n = self.n;
        let block = block_steps(n);
        // A call cut into blocks holds its own copy of `u` (Python code runs between blocks).
        let blocked = steps > block;
        let mut held = self.lock(py)?;
        let st = &mut *held.stepper;
        let u_arr = read_1d(u, "u", n)?;
        // A contiguous float64 `u` is read in place; anything else is copied once.
        let u_in_place = u_arr.as_slice().ok().filter(|_| !blocked);
        if u_in_place.is_none() {
            for (dst, v) in st.u.iter_mut().zip(u_arr.as_array().iter()) {
                *dst = *v;
            }
        }
        let u_slice: &[f64] = u_in_place.unwrap_or(st.u.as_slice());
        if let Some(i) = u_slice.iter().position(|v| !v.is_finite()) {
            return Err(NonFiniteError::new_err(format!(
                "u[{i}] must be finite, got {}",
                u_slice[i]
            )));
        }
        {
            let m_arr = read_2d(moments, "moments", n, 3)?;
            let [m0, m1, m2] = &mut st.m;
            let mut bad_row = None;
            // `as_slice` also accepts a Fortran-ordered array (columns first): check the order.
            let c_order = if m_arr.is_c_contiguous() {
                m_arr.as_slice().ok()
            } else {
                None
            };
            if let Some(flat) = c_order {
                // C-contiguous (n, 3): de-interleave straight from the buffer.
                for (i, row) in flat.chunks_exact(3).enumerate() {
                    let (a, b, c) = (row[0], row[1], row[2]);
                    if !(a.is_finite() && b.is_finite() && c.is_finite()) {
                        bad_row = Some(i);
                        break;
                    }
                    m0[i] = a;
                    m1[i] = b;
                    m2[i] = c;
                }
            } else {
                for (i, row) in m_arr.as_array().rows().into_iter().enumerate() {
                    let (a, b, c) = (row[0], row[1], row[2]);
                    if !(a.is_finite() && b.is_finite() && c.is_finite()) {
                        bad_row = Some(i);
                        break;
                    }
                    m0[i] = a;
                    m1[i] = b;
                    m2[i] = c;
                }
            }
            if let Some(i) = bad_row {
                return Err(NonFiniteError::new_err(format!(
                    "moments row {i} contains NaN or infinity: {:?}",
                    m_arr.as_array().row(i).to_vec()
                )));
            }
        }
        let (sim, m) = (&mut st.sim, &st.m);
        let m = [m[0].as_slice(), m[1].as_slice(), m[2].as_slice()];
        if blocked {
            let mut rows = vec![0.0; 12 * n];
            step_in_blocks(py, sim, u_slice, m, steps, block, &mut rows)?;
            drop(held);
            let out = Array2::from_shape_vec((n, 12), rows)
                .map_err(|e| ShapeError::new_err(format!("internal: state rows: {e}")))?;
            return Ok(out.into_pyarray(py));
        }
        // The new states are written row-major straight into the returned array, chunk by
        // chunk during the step, on every thread of it; not zeroed first (that would cost a
        // tenth of a one-step call at n = 4096).
        // SAFETY: a new C-ordered (n, 12) float64 array, not yet visible to Python code; it is
        // returned only after the step succeeded, which writes every entry (on error it is
        // dropped unread).
        let out = unsafe { PyArray2::<f64>::new(py, [n, 12], false) };
        // SAFETY: the array's buffer holds exactly 12·n contiguous f64, and nothing else refers
        // to it until `out` is returned.
        let rows: &mut [MaybeUninit<f64>] =
            unsafe { std::slice::from_raw_parts_mut(out.data().cast(), 12 * n) };
        py.detach(|| sim.step_n_rows_uninit(u_slice, m, steps, rows))
            .map_err(batch_err)?;
        drop(held);
        Ok(out)
    }

    /// The current states (a copy), shape (n, 12).
    #[getter]
    fn state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let mut out = Array2::<f64>::zeros((self.n, 12));
        if let Some(flat) = out.as_slice_mut() {
            // A fresh standard-layout array is contiguous and has exactly n × 12 entries.
            let _ = self.lock(py)?.stepper.sim.write_rows(flat);
        }
        Ok(out.into_pyarray(py))
    }

    /// The current time [s].
    #[getter]
    fn t(&self, py: Python<'_>) -> PyResult<f64> {
        Ok(self.lock(py)?.stepper.sim.t())
    }

    /// The number of vehicles.
    #[getter]
    fn n(&self) -> usize {
        self.n
    }

    /// The step size [s].
    #[getter]
    fn dt(&self) -> f64 {
        self.dt
    }

    /// The most threads a step may use (a step uses one per 1024 vehicles at most).
    #[getter]
    fn threads(&self) -> usize {
        self.threads
    }

    fn __len__(&self) -> usize {
        self.n
    }
}

/// Steps of one block of a long call on `n` vehicles (at least 1).
fn block_steps(n: usize) -> NonZeroUsize {
    NonZeroUsize::new(BLOCK_VEHICLE_STEPS / n.next_multiple_of(LANES)).unwrap_or(NonZeroUsize::MIN)
}

/// `steps` held steps as blocks of `block` steps, Ctrl-C checked between two blocks, the new
/// states written to `rows`. The blocks are the same sub-steps in the same order (bit for bit
/// one call of `steps`); until the last block is done `rows` keeps the states before the call,
/// so a failing block or an interrupt puts them (and the time) back: nothing changes.
fn step_in_blocks(
    py: Python<'_>,
    sim: &mut BatchSim,
    u: &[f64],
    m: [&[f64]; 3],
    steps: NonZeroUsize,
    block: NonZeroUsize,
    rows: &mut [f64],
) -> PyResult<()> {
    sim.write_rows(rows).map_err(batch_err)?;
    let t0 = sim.t();
    let total = steps.get();
    let mut done = 0;
    let outcome = loop {
        let k = NonZeroUsize::new(block.get().min(total - done)).unwrap_or(NonZeroUsize::MIN);
        if let Err(e) = py.detach(|| sim.step_n(u, m, k)) {
            break Err(batch_err(offset_sub_step(e, done)));
        }
        done += k.get();
        if done >= total {
            break Ok(());
        }
        if let Err(e) = py.check_signals() {
            break Err(e);
        }
    };
    match outcome {
        Ok(()) => sim.write_rows(rows).map_err(batch_err),
        Err(e) => {
            sim.restore(rows, t0).map_err(batch_err)?;
            Err(e)
        }
    }
}

/// A block's error with its sub-step counted from the start of the call.
fn offset_sub_step(e: BatchError, before: usize) -> BatchError {
    match e {
        BatchError::Row {
            row,
            sub_step,
            source,
        } => BatchError::Row {
            row,
            sub_step: sub_step + before,
            source,
        },
        other => other,
    }
}

/// `steps` as an integer in [1, [`MAX_STEPS`]] (bools and non-integers are rejected).
fn read_steps(steps: &Bound<'_, PyAny>) -> PyResult<NonZeroUsize> {
    let bad = || {
        ParameterError::new_err(format!(
            "steps must be an integer >= 1 and at most BatchSimulator.MAX_STEPS = {MAX_STEPS} \
             (plant steps per call, inputs held; call again for more), got {}",
            steps
                .repr()
                .map_or_else(|_| "?".to_string(), |r| r.to_string())
        ))
    };
    if steps.is_instance_of::<pyo3::types::PyBool>() {
        return Err(bad());
    }
    let k: usize = steps.extract().map_err(|_| bad())?;
    if k > MAX_STEPS {
        return Err(bad());
    }
    NonZeroUsize::new(k).ok_or_else(bad)
}

/// Maps a batch error to the exception class its cause has in `quadrs.Simulator`.
fn batch_err(e: BatchError) -> PyErr {
    let msg = e.to_string();
    match e {
        BatchError::Row { source, .. } => match source {
            DynamicsError::EulerSingularity { .. } => SingularityError::new_err(msg),
            DynamicsError::NonFinite { .. } => NonFiniteError::new_err(msg),
            DynamicsError::InvalidStep { .. } => ParameterError::new_err(msg),
            DynamicsError::StepSizeUnderflow { .. } | DynamicsError::TooManySteps { .. } => {
                SolverError::new_err(msg)
            }
        },
        BatchError::BadSize { .. } | BatchError::BadStep { .. } => ParameterError::new_err(msg),
        BatchError::Length { .. } => ShapeError::new_err(msg),
    }
}

/// `obj` as float64 (a float64 numpy array is used as is, anything else through `numpy.asarray`).
fn as_f64<'py>(obj: &Bound<'py, PyAny>, name: &str) -> PyResult<Bound<'py, PyAny>> {
    if let Ok(arr) = obj.cast::<PyUntypedArray>()
        && arr.dtype().is_equiv_to(&numpy::dtype::<f64>(obj.py()))
    {
        // What `numpy.asarray(obj, "float64")` would return (the same data), without the call.
        return Ok(obj.clone());
    }
    let np = obj.py().import("numpy")?;
    np.call_method1("asarray", (obj, "float64")).map_err(|e| {
        ShapeError::new_err(format!("{name} could not be read as a float64 array: {e}"))
    })
}

fn shape_of(obj: &Bound<'_, PyAny>) -> String {
    obj.getattr("shape")
        .and_then(|s| s.str().map(|s| s.to_string()))
        .unwrap_or_else(|_| "a scalar".to_string())
}

/// Reads a float64 array of shape (rows, cols).
fn read_2d<'py>(
    obj: &Bound<'py, PyAny>,
    name: &str,
    rows: usize,
    cols: usize,
) -> PyResult<PyReadonlyArray2<'py, f64>> {
    let arr = as_f64(obj, name)?;
    let wrong = || {
        ShapeError::new_err(format!(
            "{name} must have shape ({rows}, {cols}), got {}",
            shape_of(&arr)
        ))
    };
    let a = arr
        .extract::<PyReadonlyArray2<'py, f64>>()
        .map_err(|_| wrong())?;
    if a.as_array().dim() == (rows, cols) {
        Ok(a)
    } else {
        Err(wrong())
    }
}

/// Reads a float64 array of shape (len,).
fn read_1d<'py>(
    obj: &Bound<'py, PyAny>,
    name: &str,
    len: usize,
) -> PyResult<PyReadonlyArray1<'py, f64>> {
    let arr = as_f64(obj, name)?;
    let wrong = || {
        ShapeError::new_err(format!(
            "{name} must have shape ({len},), got {}",
            shape_of(&arr)
        ))
    };
    let a = arr
        .extract::<PyReadonlyArray1<'py, f64>>()
        .map_err(|_| wrong())?;
    if a.as_array().len() == len {
        Ok(a)
    } else {
        Err(wrong())
    }
}
