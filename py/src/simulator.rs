//! `quadrs.Simulator`: RK4 of eq. (13) with u and M held over each step (ideal actuators).

use numpy::PyArray1;
use pyo3::prelude::*;
use quadd_dynamics::State;

use crate::arrays::{Given, scalar, to_py1, vector};
use crate::errors::{ParameterError, dynamics_err};
use crate::params::{PyParams, params_or_default};

/// A fixed-step simulator of eq. (13): `Simulator(params=None, dt=1e-3)`; `reset(state)`,
/// `step(u, moments) -> state`, attributes `state` (12,) and `t` [s].
#[pyclass(module = "quadrs._quadrs")]
pub struct Simulator {
    params: quadd_dynamics::Params,
    dt: f64,
    t: f64,
    x: State,
}

#[pymethods]
impl Simulator {
    #[new]
    #[pyo3(
        signature = (params=None, dt=Given::Unset),
        text_signature = "(params=None, dt=1e-3)"
    )]
    fn new(params: Option<PyRef<'_, PyParams>>, dt: Given<'_>) -> PyResult<Self> {
        let dt = dt.real_or(1e-3, "dt [s]")?;
        if !(dt.is_finite() && dt > 0.0) {
            return Err(ParameterError::new_err(format!(
                "dt must be a finite number > 0 [s], got {dt}"
            )));
        }
        Ok(Self {
            params: params_or_default(params.as_deref())?,
            dt,
            t: 0.0,
            x: State::zeros(),
        })
    }

    /// Sets the state (pinned order, (12,)) and the time back to 0.
    fn reset(&mut self, state: &Bound<'_, PyAny>) -> PyResult<()> {
        self.x = vector::<12>(state, "state")?;
        self.t = 0.0;
        Ok(())
    }

    /// One RK4 step of `dt` with thrust `u` [N] and moments (3,) [N m]; returns the new state.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        u: &Bound<'py, PyAny>,
        moments: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let u = scalar(u, "u")?;
        let m = vector::<3>(moments, "moments")?;
        let p = &self.params;
        let next = quadd_dynamics::integrate::rk4_step(
            |_t, s| quadd_dynamics::model::deriv(p, s, u, &m),
            self.t,
            &self.x,
            self.dt,
        )
        .map_err(dynamics_err)?;
        self.x = next;
        self.t += self.dt;
        Ok(to_py1(py, self.x.as_slice()))
    }

    /// The current state (a copy), shape (12,).
    #[getter]
    fn state<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        to_py1(py, self.x.as_slice())
    }

    /// The current time [s].
    #[getter]
    fn t(&self) -> f64 {
        self.t
    }

    /// The step size [s].
    #[getter]
    fn dt(&self) -> f64 {
        self.dt
    }
}
