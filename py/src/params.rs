//! `quadrs.Params`: Table 1 parameters (and the plant's extra figures) as a picklable class.

use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

use crate::errors::ParameterError;

/// Quadrotor parameters; defaults are Table 1 of the paper (MKS units).
///
/// `Params(**overrides)`, e.g. `Params(m=1.0, ground_effect=True)`. Attributes: `m` [kg], `l` [m],
/// `jx jy jz` [kg m²], `b` [N s²], `d` [N m s²], `g` [m/s²], `rotor_speed_min_rad_s`,
/// `rotor_speed_max_rad_s`, `motor_time_constant_s`, `linear_drag_n_s_per_m` (3 floats),
/// `ground_effect` (bool), `rotor_radius_m`, `frame` (`"plus"`, eq. 12, or `"x"`, rotors at
/// ±45°; `quadd_dynamics::Frame`). Validated on construction and on use.
#[pyclass(module = "quadrs._quadrs", name = "Params", eq, from_py_object)]
#[derive(Debug, Clone, PartialEq)]
pub struct PyParams {
    /// Mass m [kg].
    #[pyo3(get, set)]
    pub m: f64,
    /// Arm length l [m].
    #[pyo3(get, set)]
    pub l: f64,
    /// Roll inertia [kg m²].
    #[pyo3(get, set)]
    pub jx: f64,
    /// Pitch inertia [kg m²].
    #[pyo3(get, set)]
    pub jy: f64,
    /// Yaw inertia [kg m²].
    #[pyo3(get, set)]
    pub jz: f64,
    /// Thrust factor b.
    #[pyo3(get, set)]
    pub b: f64,
    /// Drag factor d.
    #[pyo3(get, set)]
    pub d: f64,
    /// Gravity g [m/s²].
    #[pyo3(get, set)]
    pub g: f64,
    /// Minimum rotor speed [rad/s].
    #[pyo3(get, set)]
    pub rotor_speed_min_rad_s: f64,
    /// Maximum rotor speed [rad/s].
    #[pyo3(get, set)]
    pub rotor_speed_max_rad_s: f64,
    /// Motor time constant [s] (0: ideal).
    #[pyo3(get, set)]
    pub motor_time_constant_s: f64,
    /// Linear drag per NED axis [N s/m].
    #[pyo3(get, set)]
    pub linear_drag_n_s_per_m: [f64; 3],
    /// Ground effect on/off.
    #[pyo3(get, set)]
    pub ground_effect: bool,
    /// Rotor radius [m].
    #[pyo3(get, set)]
    pub rotor_radius_m: f64,
    /// Rotor layout; Python sees its name (`"plus"` or `"x"`) through the `frame` property.
    pub frame: quadd_dynamics::Frame,
}

/// The attribute names, in the order `repr` and `to_dict` use.
pub const FIELDS: [&str; 15] = [
    "m",
    "l",
    "jx",
    "jy",
    "jz",
    "b",
    "d",
    "g",
    "rotor_speed_min_rad_s",
    "rotor_speed_max_rad_s",
    "motor_time_constant_s",
    "linear_drag_n_s_per_m",
    "ground_effect",
    "rotor_radius_m",
    "frame",
];

impl From<quadd_dynamics::Params> for PyParams {
    fn from(p: quadd_dynamics::Params) -> Self {
        Self {
            m: p.m,
            l: p.l,
            jx: p.jx,
            jy: p.jy,
            jz: p.jz,
            b: p.b,
            d: p.d,
            g: p.g,
            rotor_speed_min_rad_s: p.rotor_speed_min_rad_s,
            rotor_speed_max_rad_s: p.rotor_speed_max_rad_s,
            motor_time_constant_s: p.motor_time_constant_s,
            linear_drag_n_s_per_m: p.linear_drag_n_s_per_m,
            ground_effect: p.ground_effect,
            rotor_radius_m: p.rotor_radius_m,
            frame: p.frame,
        }
    }
}

impl PyParams {
    /// The validated Rust parameters (ParameterError names the bad field).
    pub fn to_rust(&self) -> PyResult<quadd_dynamics::Params> {
        let p = quadd_dynamics::Params {
            m: self.m,
            l: self.l,
            jx: self.jx,
            jy: self.jy,
            jz: self.jz,
            b: self.b,
            d: self.d,
            g: self.g,
            rotor_speed_min_rad_s: self.rotor_speed_min_rad_s,
            rotor_speed_max_rad_s: self.rotor_speed_max_rad_s,
            motor_time_constant_s: self.motor_time_constant_s,
            linear_drag_n_s_per_m: self.linear_drag_n_s_per_m,
            ground_effect: self.ground_effect,
            rotor_radius_m: self.rotor_radius_m,
            frame: self.frame,
        };
        p.validate()
            .map_err(|e| ParameterError::new_err(e.to_string()))?;
        Ok(p)
    }

    fn set(&mut self, key: &str, value: &Bound<'_, PyAny>) -> PyResult<()> {
        let bad = |e: PyErr| {
            ParameterError::new_err(format!(
                "Params.{key}: expected a number, got {value} ({e})"
            ))
        };
        match key {
            "m" => self.m = value.extract().map_err(bad)?,
            "l" => self.l = value.extract().map_err(bad)?,
            "jx" => self.jx = value.extract().map_err(bad)?,
            "jy" => self.jy = value.extract().map_err(bad)?,
            "jz" => self.jz = value.extract().map_err(bad)?,
            "b" => self.b = value.extract().map_err(bad)?,
            "d" => self.d = value.extract().map_err(bad)?,
            "g" => self.g = value.extract().map_err(bad)?,
            "rotor_speed_min_rad_s" => self.rotor_speed_min_rad_s = value.extract().map_err(bad)?,
            "rotor_speed_max_rad_s" => self.rotor_speed_max_rad_s = value.extract().map_err(bad)?,
            "motor_time_constant_s" => self.motor_time_constant_s = value.extract().map_err(bad)?,
            "linear_drag_n_s_per_m" => {
                self.linear_drag_n_s_per_m = value.extract().map_err(|e| {
                    ParameterError::new_err(format!(
                        "Params.linear_drag_n_s_per_m: expected 3 numbers, got {value} ({e})"
                    ))
                })?;
            }
            "ground_effect" => self.ground_effect = value.extract().map_err(bad)?,
            "rotor_radius_m" => self.rotor_radius_m = value.extract().map_err(bad)?,
            "frame" => self.frame = frame_from_py(value)?,
            _ => {
                return Err(ParameterError::new_err(format!(
                    "Params has no parameter {key:?}; valid names: {}",
                    FIELDS.join(", ")
                )));
            }
        }
        Ok(())
    }

    fn apply(&mut self, kwargs: Option<&Bound<'_, PyDict>>) -> PyResult<()> {
        if let Some(kw) = kwargs {
            for (k, v) in kw.iter() {
                let key: String = k.extract()?;
                self.set(&key, &v)?;
            }
        }
        Ok(())
    }
}

#[pymethods]
impl PyParams {
    #[new]
    #[pyo3(signature = (**overrides))]
    fn new(overrides: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let mut p = Self::from(quadd_dynamics::Params::default());
        p.apply(overrides)?;
        p.to_rust()?;
        Ok(p)
    }

    /// The parameters as a plain dict.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("m", self.m)?;
        d.set_item("l", self.l)?;
        d.set_item("jx", self.jx)?;
        d.set_item("jy", self.jy)?;
        d.set_item("jz", self.jz)?;
        d.set_item("b", self.b)?;
        d.set_item("d", self.d)?;
        d.set_item("g", self.g)?;
        d.set_item("rotor_speed_min_rad_s", self.rotor_speed_min_rad_s)?;
        d.set_item("rotor_speed_max_rad_s", self.rotor_speed_max_rad_s)?;
        d.set_item("motor_time_constant_s", self.motor_time_constant_s)?;
        d.set_item("linear_drag_n_s_per_m", self.linear_drag_n_s_per_m.to_vec())?;
        d.set_item("ground_effect", self.ground_effect)?;
        d.set_item("rotor_radius_m", self.rotor_radius_m)?;
        d.set_item("frame", self.frame.as_str())?;
        Ok(d)
    }

    /// A copy with some parameters replaced: `p.replace(m=1.0)`.
    #[pyo3(signature = (**overrides))]
    fn replace(&self, overrides: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let mut p = self.clone();
        p.apply(overrides)?;
        p.to_rust()?;
        Ok(p)
    }

    /// Rotor layout: `"plus"` (eq. 12) or `"x"` (rotors at ±45°: 1 front-right, 2 back-right,
    /// 3 back-left, 4 front-left).
    #[getter]
    fn frame(&self) -> &'static str {
        self.frame.as_str()
    }

    #[setter(frame)]
    fn set_frame(&mut self, value: &Bound<'_, PyAny>) -> PyResult<()> {
        self.frame = frame_from_py(value)?;
        Ok(())
    }

    /// Hover thrust m g [N].
    fn hover_thrust(&self) -> f64 {
        self.m * self.g
    }

    /// Hover rotor speed sqrt(m g / 4 b) [rad/s].
    fn hover_rotor_speed(&self) -> f64 {
        (self.m * self.g / (4.0 * self.b)).sqrt()
    }

    fn __getstate__<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        self.to_dict(py)
    }

    fn __setstate__(&mut self, state: &Bound<'_, PyDict>) -> PyResult<()> {
        self.apply(Some(state))
    }

    #[allow(clippy::unused_self, reason = "pickle protocol method")]
    fn __getnewargs__<'py>(&self, py: Python<'py>) -> Bound<'py, PyTuple> {
        PyTuple::empty(py)
    }

    fn __repr__(&self) -> String {
        format!(
            "Params(m={}, l={}, jx={}, jy={}, jz={}, b={:e}, d={:e}, g={}, rotor_speed_min_rad_s={}, \
             rotor_speed_max_rad_s={}, motor_time_constant_s={}, linear_drag_n_s_per_m={:?}, \
             ground_effect={}, rotor_radius_m={}, frame='{}')",
            self.m,
            self.l,
            self.jx,
            self.jy,
            self.jz,
            self.b,
            self.d,
            self.g,
            self.rotor_speed_min_rad_s,
            self.rotor_speed_max_rad_s,
            self.motor_time_constant_s,
            self.linear_drag_n_s_per_m,
            if self.ground_effect { "True" } else { "False" },
            self.rotor_radius_m,
            self.frame.as_str()
        )
    }
}

/// `"plus"` or `"x"` as a [`quadd_dynamics::Frame`]; anything else is a ParameterError naming
/// the accepted values.
fn frame_from_py(value: &Bound<'_, PyAny>) -> PyResult<quadd_dynamics::Frame> {
    let expected = || {
        ParameterError::new_err(format!(
            "Params.frame: expected one of {}, got {value}",
            quadd_dynamics::Frame::NAMES
                .map(|n| format!("{n:?}"))
                .join(", ")
        ))
    };
    let name: String = value.extract().map_err(|_| expected())?;
    name.parse().map_err(|_| expected())
}

/// The Rust parameters of an optional `params=` argument (Table 1 when `None`).
pub fn params_or_default(params: Option<&PyParams>) -> PyResult<quadd_dynamics::Params> {
    params.map_or_else(|| Ok(quadd_dynamics::Params::default()), PyParams::to_rust)
}
