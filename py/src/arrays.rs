//! numpy ⇄ nalgebra conversion with shape and finiteness checks.

use nalgebra::{DMatrix, SVector};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyAnyMethods;

use crate::errors::{NonFiniteError, ParameterError, ShapeError};

/// Reads `obj` as a float64 vector of length `N` (any array-like; a float64 numpy array is read
/// without a copy of the Python object).
pub fn vector<const N: usize>(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<SVector<f64, N>> {
    let v = if let Ok(arr) = obj.extract::<PyReadonlyArray1<'_, f64>>() {
        read_1d::<N>(&arr, name)?
    } else {
        let arr = as_f64_array(obj, name)?;
        let arr = arr.extract::<PyReadonlyArray1<'_, f64>>().map_err(|_| {
            ShapeError::new_err(format!(
                "{name} must be a 1-D array of shape ({N},), got {}",
                describe_shape(obj)
            ))
        })?;
        read_1d::<N>(&arr, name)?
    };
    if v.iter().all(|x| x.is_finite()) {
        Ok(v)
    } else {
        Err(NonFiniteError::new_err(format!(
            "{name} contains NaN or infinity: {:?}",
            v.as_slice()
        )))
    }
}

fn read_1d<const N: usize>(
    arr: &PyReadonlyArray1<'_, f64>,
    name: &str,
) -> PyResult<SVector<f64, N>> {
    let view = arr.as_array();
    if view.len() != N {
        return Err(ShapeError::new_err(format!(
            "{name} must have shape ({N},), got ({},)",
            view.len()
        )));
    }
    Ok(SVector::<f64, N>::from_iterator(view.iter().copied()))
}

/// Reads a finite float scalar.
pub fn scalar(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<f64> {
    let v: f64 = obj
        .extract()
        .map_err(|_| ShapeError::new_err(format!("{name} must be a real number")))?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(NonFiniteError::new_err(format!(
            "{name} must be finite, got {v}"
        )))
    }
}

/// An integer argument in `[lo, hi]`, as a `ParameterError` (a `ValueError`) otherwise — also
/// for bools, non-integers, negative values and Python ints beyond 64 bits (never an
/// `OverflowError`).
pub fn bounded_int(what: &str, v: &Bound<'_, PyAny>, lo: i128, hi: i128) -> PyResult<i128> {
    let bad = || {
        ParameterError::new_err(format!(
            "{what} must be an integer in [{lo}, {hi}], got {}",
            v.repr().map_or_else(|_| "?".to_string(), |r| r.to_string())
        ))
    };
    if v.is_instance_of::<pyo3::types::PyBool>() {
        return Err(bad());
    }
    let x: i128 = v.extract().map_err(|_| bad())?;
    if (lo..=hi).contains(&x) {
        Ok(x)
    } else {
        Err(bad())
    }
}

/// A real-number argument (int, float, numpy scalar) as `f64`; anything else — a string, an
/// int too large for a float — is a `ParameterError` naming `what` (never an `OverflowError`
/// or a `TypeError`). Finiteness and range are the caller's checks.
pub fn real(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<f64> {
    obj.extract::<f64>().map_err(|_| {
        ParameterError::new_err(format!(
            "{what} must be a real number, got {}",
            obj.repr()
                .map_or_else(|_| "?".to_string(), |r| r.to_string())
        ))
    })
}

/// An argument read by hand (so that a bad value is a `ParameterError` naming it): `Unset`
/// when the caller left it out, then the function's default applies.
pub enum Given<'py> {
    /// Not passed.
    Unset,
    /// Passed (possibly `None`).
    Value(Bound<'py, PyAny>),
}

impl Given<'_> {
    /// The value as a real number ([`real`]), or `default` when not passed.
    pub fn real_or(&self, default: f64, what: &str) -> PyResult<f64> {
        match self {
            Self::Unset => Ok(default),
            Self::Value(v) => real(v, what),
        }
    }
}

impl<'py> FromPyObject<'_, 'py> for Given<'py> {
    type Error = PyErr;
    fn extract(ob: Borrowed<'_, 'py, PyAny>) -> PyResult<Self> {
        Ok(Self::Value(ob.to_owned()))
    }
}

/// Reads `obj` as a finite float64 matrix; `shape` gives the required (rows, cols), where
/// `None` accepts any size.
pub fn matrix(
    obj: &Bound<'_, PyAny>,
    name: &str,
    shape: (Option<usize>, Option<usize>),
) -> PyResult<DMatrix<f64>> {
    let arr = as_f64_array(obj, name)?;
    let arr = arr.extract::<PyReadonlyArray2<'_, f64>>().map_err(|_| {
        ShapeError::new_err(format!(
            "{name} must be a 2-D array, got {}",
            describe_shape(obj)
        ))
    })?;
    let view = arr.as_array();
    let (r, c) = view.dim();
    let ok_r = shape.0.is_none_or(|n| n == r);
    let ok_c = shape.1.is_none_or(|n| n == c);
    if !(ok_r && ok_c) {
        let want = |d: Option<usize>| d.map_or_else(|| "n".to_string(), |n| n.to_string());
        return Err(ShapeError::new_err(format!(
            "{name} must have shape ({}, {}), got ({r}, {c})",
            want(shape.0),
            want(shape.1)
        )));
    }
    let m = DMatrix::from_fn(r, c, |i, j| view[[i, j]]);
    if m.iter().all(|x| x.is_finite()) {
        Ok(m)
    } else {
        Err(NonFiniteError::new_err(format!(
            "{name} contains NaN or infinity"
        )))
    }
}

fn as_f64_array<'py>(obj: &Bound<'py, PyAny>, name: &str) -> PyResult<Bound<'py, PyAny>> {
    let np = obj.py().import("numpy")?;
    np.call_method1("asarray", (obj, "float64")).map_err(|e| {
        ShapeError::new_err(format!("{name} could not be read as a float64 array: {e}"))
    })
}

fn describe_shape(obj: &Bound<'_, PyAny>) -> String {
    obj.getattr("shape")
        .and_then(|s| s.str().map(|s| s.to_string()))
        .unwrap_or_else(|_| format!("an object of type {}", type_name(obj)))
}

fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type()
        .name()
        .map_or_else(|_| "?".to_string(), |n| n.to_string())
}

/// A new float64 numpy vector.
pub fn to_py1<'py>(py: Python<'py>, v: &[f64]) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_slice(py, v)
}

/// A new float64 numpy matrix from a nalgebra matrix.
pub fn to_py2<'py>(py: Python<'py>, m: &DMatrix<f64>) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_fn((m.nrows(), m.ncols()), |(i, j)| m[(i, j)]).into_pyarray(py)
}
