//! `quadrs.BatchSimulator`: n vehicles of eq. (13) stepped together in Rust
//! (`quadd_dynamics::batch`); each row is exactly `quadrs.Simulator`'s RK4 step.

use std::num::NonZeroUsize;

use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;
use quadd_dynamics::DynamicsError;
use quadd_dynamics::batch::{BatchError, BatchSim, MAX_VEHICLES};

use crate::errors::{NonFiniteError, ParameterError, ShapeError, SingularityError, SolverError};
use crate::params::{PyParams, params_or_default};

/// A batch of `n` vehicles of eq. (13) with one parameter set: `BatchSimulator(n, params=None,
/// dt=1e-3, threads=1)`; `reset(states (n, 12))`, `step(u (n,), moments (n, 3), steps=1) ->
/// (n, 12)`, attributes `state` (n, 12), `t` [s], `n`, `dt` [s], `threads`.
///
/// Row i of every step is bit for bit `Simulator.step(u[i], moments[i])` from state row i;
/// `steps=k` is k such steps with the inputs held (a zero-order hold), in one call.
#[pyclass(module = "quadrs._quadrs")]
pub struct BatchSimulator {
    sim: BatchSim,
    /// `u` copied out of numpy when it is not a contiguous float64 array (else read in place).
    u: Vec<f64>,
    /// The moments (n, 3) de-interleaved into structure-of-arrays, reused every step.
    m: [Vec<f64>; 3],
}

#[pymethods]
impl BatchSimulator {
    #[new]
    #[pyo3(signature = (n, params=None, dt=1e-3, threads=1))]
    fn new(
        n: &Bound<'_, PyAny>,
        params: Option<PyRef<'_, PyParams>>,
        dt: f64,
        threads: Option<usize>,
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
        let params = params_or_default(params.as_deref())?;
        let mut sim = BatchSim::new(n, params, dt).map_err(batch_err)?;
        let threads = match threads {
            Some(t) => NonZeroUsize::new(t).ok_or_else(|| {
                ParameterError::new_err("threads must be >= 1 (or None: all cores)")
            })?,
            // None: every core this process may use.
            None => std::thread::available_parallelism().unwrap_or(NonZeroUsize::MIN),
        };
        sim.set_threads(threads);
        Ok(Self {
            sim,
            u: vec![0.0; n],
            m: std::array::from_fn(|_| vec![0.0; n]),
        })
    }

    /// Sets every state (n, 12) float64, pinned order, and the time back to 0.
    fn reset(&mut self, states: &Bound<'_, PyAny>) -> PyResult<()> {
        let n = self.sim.n();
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
        self.sim.set_rows(&flat).map_err(batch_err)
    }

    /// `steps` RK4 steps of `dt` (default 1) for every vehicle with thrust `u` (n,) [N] and
    /// moments (n, 3) [N m] held over all of them (a zero-order hold: `steps=5` is a 200 Hz
    /// control tick over the 1 kHz plant); returns the new states (n, 12). The result is bit for
    /// bit `steps` calls with `steps=1`; the time advances by `dt` per step. The GIL is released
    /// while stepping. On error (the earliest failing sub-step, and in it the lowest failing row)
    /// nothing changes, not even the sub-steps before the failing one.
    #[pyo3(signature = (u, moments, steps=None), text_signature = "(self, u, moments, steps=1)")]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        u: &Bound<'py, PyAny>,
        moments: &Bound<'py, PyAny>,
        steps: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        // None (the default) is 1 step.
        let steps = steps.map_or(Ok(NonZeroUsize::MIN), read_steps)?;
        let n = self.sim.n();
        let u_arr = read_1d(u, "u", n)?;
        // A contiguous float64 `u` is read in place; anything else is copied once.
        let u_in_place = u_arr.as_slice().ok();
        if u_in_place.is_none() {
            for (dst, v) in self.u.iter_mut().zip(u_arr.as_array().iter()) {
                *dst = *v;
            }
        }
        let u_slice: &[f64] = u_in_place.unwrap_or(self.u.as_slice());
        if let Some(i) = u_slice.iter().position(|v| !v.is_finite()) {
            return Err(NonFiniteError::new_err(format!(
                "u[{i}] must be finite, got {}",
                u_slice[i]
            )));
        }
        {
            let m_arr = read_2d(moments, "moments", n, 3)?;
            let [m0, m1, m2] = &mut self.m;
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
        let (sim, m) = (&mut self.sim, &self.m);
        // The new states are written row-major chunk by chunk during the step (on every thread
        // of it), straight into the buffer of the returned array.
        let mut rows = vec![0.0; 12 * n];
        py.detach(|| sim.step_n_rows(u_slice, [&m[0], &m[1], &m[2]], steps, &mut rows))
            .map_err(batch_err)?;
        let out = Array2::from_shape_vec((n, 12), rows)
            .map_err(|e| ShapeError::new_err(format!("internal: state rows: {e}")))?;
        Ok(out.into_pyarray(py))
    }

    /// The current states (a copy), shape (n, 12).
    #[getter]
    fn state<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let mut out = Array2::<f64>::zeros((self.sim.n(), 12));
        if let Some(flat) = out.as_slice_mut() {
            // A fresh standard-layout array is contiguous and has exactly n × 12 entries.
            let _ = self.sim.write_rows(flat);
        }
        out.into_pyarray(py)
    }

    /// The current time [s].
    #[getter]
    fn t(&self) -> f64 {
        self.sim.t()
    }

    /// The number of vehicles.
    #[getter]
    fn n(&self) -> usize {
        self.sim.n()
    }

    /// The step size [s].
    #[getter]
    fn dt(&self) -> f64 {
        self.sim.dt()
    }

    /// The most threads a step may use (a step uses one per 1024 vehicles at most).
    #[getter]
    fn threads(&self) -> usize {
        self.sim.threads()
    }

    fn __len__(&self) -> usize {
        self.sim.n()
    }
}

/// `steps` as a positive integer (bools and non-integers are rejected).
fn read_steps(steps: &Bound<'_, PyAny>) -> PyResult<NonZeroUsize> {
    let bad = || {
        ParameterError::new_err(format!(
            "steps must be an integer >= 1 (plant steps per call, inputs held), got {}",
            steps
                .repr()
                .map_or_else(|_| "?".to_string(), |r| r.to_string())
        ))
    };
    if steps.is_instance_of::<pyo3::types::PyBool>() {
        return Err(bad());
    }
    let k: usize = steps.extract().map_err(|_| bad())?;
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
