//! Python bindings of the quadd simulator and controllers: the private module `quadrs._quadrs`.
//!
//! The pure-Python package `quadrs` (in `py/python/quadrs`) re-exports everything here and adds
//! helpers. Every function checks shapes and finiteness and raises a `quadrs.QuadrsError`
//! subclass (a `ValueError`) with a message that says what was expected; no Rust panic reaches
//! Python (pyo3 turns any into `PanicException`, and the crates below do not panic on finite
//! input).

#![allow(
    clippy::needless_pass_by_value,
    reason = "pyo3 extracts arguments by value (PyRef, Bound) at the FFI boundary"
)]

mod arrays;
mod batch;
mod control;
mod errors;
mod params;
mod scenario;
mod simulator;
mod vision;

use numpy::{PyArray1, PyArray2};
use pyo3::prelude::*;

use crate::arrays::{matrix, scalar, to_py1, to_py2, vector};
use crate::errors::{SolverError, dynamics_err};
use crate::params::{PyParams, params_or_default};

/// eq. (13): the state derivative for thrust `u` [N] and body moments `moments` [N m].
#[pyfunction]
#[pyo3(signature = (state, u, moments, params=None))]
fn deriv<'py>(
    py: Python<'py>,
    state: &Bound<'py, PyAny>,
    u: &Bound<'py, PyAny>,
    moments: &Bound<'py, PyAny>,
    params: Option<PyRef<'py, PyParams>>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let p = params_or_default(params.as_deref())?;
    let x = vector::<12>(state, "state")?;
    let u = scalar(u, "u")?;
    let m = vector::<3>(moments, "moments")?;
    let d = quadd_dynamics::model::deriv(&p, &x, u, &m).map_err(dynamics_err)?;
    Ok(to_py1(py, d.as_slice()))
}

/// Two numpy matrices.
type MatrixPair<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>);

/// (A, B) of eq. (24)-(26) about hover, with the J⁻¹ eq. (26) omits; input μ = [u1, Mα, Mβ, Mγ].
#[pyfunction]
#[pyo3(signature = (params=None))]
fn linearize<'py>(
    py: Python<'py>,
    params: Option<PyRef<'py, PyParams>>,
) -> PyResult<MatrixPair<'py>> {
    let p = params_or_default(params.as_deref())?;
    let (a, b) = quadd_dynamics::linearize::hover_linearization(&p);
    let a = nalgebra::DMatrix::from_column_slice(12, 12, a.as_slice());
    let b = nalgebra::DMatrix::from_column_slice(12, 4, b.as_slice());
    Ok((to_py2(py, &a), to_py2(py, &b)))
}

/// Continuous-time LQR gain K (m, n) for ẋ = Ax + Bu minimizing ∫ xᵀQx + uᵀRu; u = −Kx.
/// The arguments are named as in the stub (`lqr(A=..., B=..., Q=..., R=...)` works).
#[pyfunction]
#[pyo3(signature = (A, B, Q, R))]
#[expect(
    non_snake_case,
    reason = "the matrices' names in control texts and in the stub"
)]
fn lqr<'py>(
    py: Python<'py>,
    A: &Bound<'py, PyAny>,
    B: &Bound<'py, PyAny>,
    Q: &Bound<'py, PyAny>,
    R: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let a = matrix(A, "A", (None, None))?;
    let n = a.nrows();
    if a.ncols() != n {
        return Err(errors::ShapeError::new_err(format!(
            "A must be square, got ({n}, {})",
            a.ncols()
        )));
    }
    let b = matrix(B, "B", (Some(n), None))?;
    let m = b.ncols();
    let q = matrix(Q, "Q", (Some(n), Some(n)))?;
    let r = matrix(R, "R", (Some(m), Some(m)))?;
    let sol = py
        .detach(|| quadd_controller::lqr::care(&a, &b, &q, &r))
        .map_err(|e| SolverError::new_err(e.to_string()))?;
    Ok(to_py2(py, &sol.k))
}

/// The integrity check every quadd log reader runs first (`quadd_log::integrity::check`,
/// the one `quadd replay` and `quadd report` run) on the bytes of a log: `(kind, valid_len,
/// message)`, `kind` one of `"complete"`, `"truncated"` (cut short: the first `valid_len` bytes
/// are the magic and whole, checked records), `"corrupted"` or `"not_mcap"` (`message` says
/// what is wrong; `valid_len` is 0). `quadrs.read_log` turns these into its result and errors.
#[pyfunction]
fn _check_log(py: Python<'_>, data: &[u8]) -> (&'static str, usize, String) {
    use quadd_log::integrity::{LogCheckError, check};
    match py.detach(|| check(data)) {
        Ok(c) if c.complete => ("complete", c.valid_len, String::new()),
        Ok(c) => ("truncated", c.valid_len, String::new()),
        Err(e @ LogCheckError::NotMcap) => ("not_mcap", 0, e.to_string()),
        Err(e) => ("corrupted", 0, e.to_string()),
    }
}

/// The native module.
#[pymodule]
fn _quadrs(m: &Bound<'_, PyModule>) -> PyResult<()> {
    errors::register(m)?;
    m.add_class::<PyParams>()?;
    m.add_class::<simulator::Simulator>()?;
    m.add_class::<batch::BatchSimulator>()?;
    m.add_function(wrap_pyfunction!(deriv, m)?)?;
    m.add_function(wrap_pyfunction!(linearize, m)?)?;
    m.add_function(wrap_pyfunction!(lqr, m)?)?;
    m.add_class::<scenario::MonteCarloJob>()?;
    m.add_function(wrap_pyfunction!(scenario::_failed_runs, m)?)?;
    m.add_function(wrap_pyfunction!(scenario::_check_scenario, m)?)?;
    m.add_class::<control::AttitudeLaw>()?;
    m.add_class::<control::AltitudeLaw>()?;
    m.add_class::<control::Mixer>()?;
    m.add_class::<control::Controller>()?;
    m.add_function(wrap_pyfunction!(control::place_poles, m)?)?;
    m.add_function(wrap_pyfunction!(vision::detect_markers, m)?)?;
    m.add_function(wrap_pyfunction!(vision::render_camera, m)?)?;
    m.add_function(wrap_pyfunction!(scenario::_run_scenario, m)?)?;
    m.add_function(wrap_pyfunction!(_check_log, m)?)?;
    m.add("SCENARIO_NAMES", scenario::scenario_names())?;
    m.add("STATE_NAMES", quadd_dynamics::state::NAMES.to_vec())?;
    Ok(())
}
