//! The exception tree: every error raised by `quadrs` derives from `QuadrsError`, itself a
//! `ValueError`, so `except ValueError` still catches bad input.

use pyo3::create_exception;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

create_exception!(
    _quadrs,
    QuadrsError,
    PyValueError,
    "Base class of quadrs errors (a ValueError)."
);
create_exception!(
    _quadrs,
    ShapeError,
    QuadrsError,
    "An array had the wrong shape or could not be read as float64."
);
create_exception!(
    _quadrs,
    NonFiniteError,
    QuadrsError,
    "An input contained NaN or infinity."
);
create_exception!(
    _quadrs,
    ParameterError,
    QuadrsError,
    "A parameter or option was invalid or unknown."
);
create_exception!(
    _quadrs,
    SingularityError,
    QuadrsError,
    "The pitch angle reached the Euler singularity |theta| -> pi/2 (eq. 8)."
);
create_exception!(
    _quadrs,
    SolverError,
    QuadrsError,
    "A numerical solver (Riccati, integrator) failed."
);

/// Maps a plant error to the matching Python exception.
pub fn dynamics_err(e: quadd_dynamics::DynamicsError) -> PyErr {
    use quadd_dynamics::DynamicsError as E;
    match e {
        E::EulerSingularity { .. } => SingularityError::new_err(e.to_string()),
        E::NonFinite { .. } => NonFiniteError::new_err(e.to_string()),
        E::InvalidStep { .. } => ParameterError::new_err(e.to_string()),
        E::StepSizeUnderflow { .. } | E::TooManySteps { .. } => SolverError::new_err(e.to_string()),
    }
}

/// Registers the exception classes on the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("QuadrsError", py.get_type::<QuadrsError>())?;
    m.add("ShapeError", py.get_type::<ShapeError>())?;
    m.add("NonFiniteError", py.get_type::<NonFiniteError>())?;
    m.add("ParameterError", py.get_type::<ParameterError>())?;
    m.add("SingularityError", py.get_type::<SingularityError>())?;
    m.add("SolverError", py.get_type::<SolverError>())?;
    Ok(())
}
