//! The controllers for a user's own loop in Python: Lemma 1 and 2, pole placement, the
//! allocator (mixer H of eq. 12 with priority saturation), and the two-mode controller in the
//! paper and flight profiles.

use nalgebra::{Complex, DMatrix, Matrix3, Vector3};
use numpy::{PyArray1, PyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use quadd_controller::controller::{Controller as RsController, ControllerConfig, Setpoint};
use quadd_controller::mode2::{self, ChainPoles};
use quadd_controller::profile::{self, FlightDesign};
use quadd_controller::supervisor::SwitchPolicy;
use quadd_controller::{
    AltitudeGuards, AltitudeLaw as RsAltitudeLaw, AttitudeLaw as RsAttitudeLaw,
};
use quadd_dynamics::State;
use quadd_dynamics::linearize::{InputMatrix, StateMatrix};

use crate::arrays::{Given, matrix, real, scalar, to_py1, to_py2, vector};
use crate::errors::{ParameterError, ShapeError, SolverError};
use crate::params::{PyParams, params_or_default};

fn ctrl_err(e: quadd_controller::ControllerError) -> PyErr {
    use quadd_controller::ControllerError as E;
    match e {
        E::Dynamics(d) => crate::errors::dynamics_err(d),
        E::NonFinite { .. } => crate::errors::NonFiniteError::new_err(e.to_string()),
        E::Invalid { .. } => ParameterError::new_err(e.to_string()),
        _ => SolverError::new_err(e.to_string()),
    }
}

fn mat3(m: &DMatrix<f64>) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| m[(i, j)])
}

/// Lemma 1 (eq. 15): `AttitudeLaw(K=None, B=None)` — 3×3 symmetric positive-definite gains,
/// Table 1's 180 I and 240 I by default. `moments(state, xi_d=(0, 0, 0))` → M_b (3,) [N m];
/// `lyapunov(state, xi_d, params)` → V_a of eq. (16).
#[pyclass(module = "quadrs._quadrs")]
pub struct AttitudeLaw {
    law: RsAttitudeLaw,
}

#[pymethods]
impl AttitudeLaw {
    #[new]
    #[pyo3(signature = (k=None, b=None))]
    fn new(k: Option<&Bound<'_, PyAny>>, b: Option<&Bound<'_, PyAny>>) -> PyResult<Self> {
        let law = match (k, b) {
            (None, None) => RsAttitudeLaw::paper(),
            (Some(k), Some(b)) => RsAttitudeLaw::new(
                mat3(&matrix(k, "K", (Some(3), Some(3)))?),
                mat3(&matrix(b, "B", (Some(3), Some(3)))?),
            )
            .map_err(ctrl_err)?,
            _ => {
                return Err(ParameterError::new_err(
                    "give both K and B (3x3 symmetric positive definite), or neither for Table 1",
                ));
            }
        };
        Ok(Self { law })
    }

    /// M_b = −(L_ibᵀ(ξ) K (ξ − ξ_d) + B ω_b) [N m].
    #[pyo3(signature = (state, xi_d=None))]
    fn moments<'py>(
        &self,
        py: Python<'py>,
        state: &Bound<'py, PyAny>,
        xi_d: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let x = vector::<12>(state, "state")?;
        let xd = xi_d.map_or(Ok(Vector3::zeros()), |v| vector::<3>(v, "xi_d"))?;
        let m = self.law.update(&x, &xd).map_err(ctrl_err)?;
        Ok(to_py1(py, m.as_slice()))
    }

    /// V_a = ½ (ξᵀ K ξ + ωᵀ J ω) of eq. (16).
    #[pyo3(signature = (state, xi_d=None, params=None))]
    fn lyapunov(
        &self,
        state: &Bound<'_, PyAny>,
        xi_d: Option<&Bound<'_, PyAny>>,
        params: Option<PyRef<'_, PyParams>>,
    ) -> PyResult<f64> {
        let p = params_or_default(params.as_deref())?;
        let x = vector::<12>(state, "state")?;
        let xd = xi_d.map_or(Ok(Vector3::zeros()), |v| vector::<3>(v, "xi_d"))?;
        Ok(self.law.lyapunov(&x, &xd, &p.inertia()))
    }
}

/// Lemma 2 (eq. 19): `AltitudeLaw(alpha=4, beta=4, params=None, guards="paper")`;
/// `thrust(state, z_d)` → u [N]. `guards`: "paper" (tilt ≤ 80°, u > 0) or "rotor_limited"
/// (tilt ≤ 60°, u within the rotors' thrust range).
#[pyclass(module = "quadrs._quadrs")]
pub struct AltitudeLaw {
    law: RsAltitudeLaw,
}

#[pymethods]
impl AltitudeLaw {
    #[new]
    #[pyo3(
        signature = (alpha=Given::Unset, beta=Given::Unset, params=None, guards="paper"),
        text_signature = "(alpha=4.0, beta=4.0, params=None, guards=\"paper\")"
    )]
    fn new(
        alpha: Given<'_>,
        beta: Given<'_>,
        params: Option<PyRef<'_, PyParams>>,
        guards: &str,
    ) -> PyResult<Self> {
        let alpha = alpha.real_or(4.0, "alpha [1/s^2]")?;
        let beta = beta.real_or(4.0, "beta [1/s]")?;
        let p = params_or_default(params.as_deref())?;
        let g = match guards {
            "paper" => AltitudeGuards::paper(&p),
            "rotor_limited" => AltitudeGuards::rotor_limited(&p),
            other => {
                return Err(ParameterError::new_err(format!(
                    "guards must be \"paper\" or \"rotor_limited\", got {other:?}"
                )));
            }
        };
        Ok(Self {
            law: RsAltitudeLaw::new(alpha, beta, &p, g).map_err(ctrl_err)?,
        })
    }

    /// u = m (g + α (z − z_d) + β ż) / (cos θ cos φ) [N], with the guards applied.
    fn thrust(&self, state: &Bound<'_, PyAny>, z_d: &Bound<'_, PyAny>) -> PyResult<f64> {
        let x = vector::<12>(state, "state")?;
        self.law.update(&x, scalar(z_d, "z_d")?).map_err(ctrl_err)
    }
}

fn poles<const N: usize>(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<[Complex<f64>; N]> {
    let np = obj.py().import("numpy")?;
    let arr = np.call_method1("asarray", (obj, "complex128"))?;
    let v: Vec<Complex<f64>> = arr
        .call_method0("tolist")?
        .extract::<Vec<num_complex_shim::C>>()
        .map_err(|_| ShapeError::new_err(format!("{name} must be {N} (complex) poles")))?
        .into_iter()
        .map(|c| Complex::new(c.re, c.im))
        .collect();
    v.try_into().map_err(|v: Vec<Complex<f64>>| {
        ShapeError::new_err(format!("{name} must have {N} poles, got {}", v.len()))
    })
}

mod num_complex_shim {
    use pyo3::prelude::*;
    use pyo3::types::PyComplex;

    /// A Python complex (or real) read as two floats.
    pub struct C {
        pub re: f64,
        pub im: f64,
    }

    impl<'py> FromPyObject<'_, 'py> for C {
        type Error = PyErr;
        fn extract(ob: Borrowed<'_, 'py, PyAny>) -> PyResult<Self> {
            if let Ok(c) = ob.cast::<PyComplex>() {
                Ok(Self {
                    re: c.real(),
                    im: c.imag(),
                })
            } else {
                Ok(Self {
                    re: ob.extract()?,
                    im: 0.0,
                })
            }
        }
    }
}

/// Pole placement per decoupled chain (Ackermann): `place_poles(A, B, x, y, z, psi)` with 4
/// poles for the x–θ–q chain, 4 for y–φ–p, 2 for z and 2 for ψ–r (complex pairs conjugate).
/// Works on the continuous linearization (s-plane poles) or its sampled form (z-plane).
/// Returns K (4, 12) with μ = −K ζ.
#[pyfunction]
#[pyo3(signature = (a, b, x, y, z, psi))]
pub fn place_poles<'py>(
    py: Python<'py>,
    a: &Bound<'py, PyAny>,
    b: &Bound<'py, PyAny>,
    x: &Bound<'py, PyAny>,
    y: &Bound<'py, PyAny>,
    z: &Bound<'py, PyAny>,
    psi: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let am = matrix(a, "A", (Some(12), Some(12)))?;
    let bm = matrix(b, "B", (Some(12), Some(4)))?;
    let a_s = StateMatrix::from_fn(|i, j| am[(i, j)]);
    let b_s = InputMatrix::from_fn(|i, j| bm[(i, j)]);
    let cp = ChainPoles {
        x: poles::<4>(x, "x")?,
        y: poles::<4>(y, "y")?,
        z: poles::<2>(z, "z")?,
        psi: poles::<2>(psi, "psi")?,
    };
    let k = mode2::place_chains(&a_s, &b_s, &cp).map_err(ctrl_err)?;
    Ok(to_py2(py, &DMatrix::from_fn(4, 12, |i, j| k[(i, j)])))
}

/// The mixer H of eq. (12) with the priority allocator: `Mixer(params=None)`; attributes `H`,
/// `H_inv`; `allocate(u, moments)` → dict(omega, u, moments, thrust_change_n,
/// roll_pitch_scale, yaw_scale); `wrench(omega)` → (u, moments).
#[pyclass(module = "quadrs._quadrs")]
pub struct Mixer {
    alloc: quadd_controller::allocation::Allocator,
}

#[pymethods]
impl Mixer {
    #[new]
    #[pyo3(signature = (params=None))]
    fn new(params: Option<PyRef<'_, PyParams>>) -> PyResult<Self> {
        let p = params_or_default(params.as_deref())?;
        Ok(Self {
            alloc: quadd_controller::allocation::Allocator::new(&p),
        })
    }

    /// H (4, 4): [u, M]ᵀ = H Ω².
    #[getter(H)]
    fn h<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let h = self.alloc.mixer().h();
        to_py2(py, &DMatrix::from_fn(4, 4, |i, j| h[(i, j)]))
    }

    /// H⁻¹ (4, 4).
    #[getter(H_inv)]
    fn h_inv<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let h = self.alloc.mixer().h_inv();
        to_py2(py, &DMatrix::from_fn(4, 4, |i, j| h[(i, j)]))
    }

    /// Rotor speeds for (u, M) within [Ω_min, Ω_max], thrust and roll/pitch before yaw.
    fn allocate<'py>(
        &self,
        py: Python<'py>,
        u: &Bound<'py, PyAny>,
        moments: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let u = scalar(u, "u")?;
        let m = vector::<3>(moments, "moments")?;
        let a = self.alloc.allocate(u, &m).map_err(ctrl_err)?;
        let d = PyDict::new(py);
        d.set_item("omega", to_py1(py, &a.omega_rad_s))?;
        d.set_item("u", a.u)?;
        d.set_item("moments", to_py1(py, a.moments.as_slice()))?;
        d.set_item("thrust_change_n", a.saturation.thrust_change_n)?;
        d.set_item("roll_pitch_scale", a.saturation.roll_pitch_scale)?;
        d.set_item("yaw_scale", a.saturation.yaw_scale)?;
        Ok(d)
    }

    /// (u [N], M (3,) [N m]) produced by rotor speeds Ω (4,) [rad/s].
    fn wrench<'py>(
        &self,
        py: Python<'py>,
        omega: &Bound<'py, PyAny>,
    ) -> PyResult<(f64, Bound<'py, PyArray1<f64>>)> {
        let w = vector::<4>(omega, "omega")?;
        let (u, m) = self
            .alloc
            .mixer()
            .wrench_from_speeds(&[w[0], w[1], w[2], w[3]]);
        Ok((u, to_py1(py, m.as_slice())))
    }
}

/// The two-mode controller of §4 with allocation, in a profile:
/// `Controller(profile="paper", params=None, switch_time=None)`. The paper profile switches
/// at `switch_time` (never when None); the flight profile switches when converged.
/// `step(t, state, setpoint=(0, 0, 0), yaw=0)` → dict(mode, u, moments, omega,
/// transition). Attribute `mode` (1 or 2); `info()` describes the gains.
#[pyclass(module = "quadrs._quadrs")]
pub struct Controller {
    ctrl: RsController,
    config: ControllerConfig,
    profile: &'static str,
    analysis: Option<(f64, f64)>,
}

#[pymethods]
impl Controller {
    #[new]
    #[pyo3(signature = (profile="paper", params=None, switch_time=None))]
    fn new(
        profile: &str,
        params: Option<PyRef<'_, PyParams>>,
        switch_time: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let switch_time = switch_time
            .map(|t| real(t, "switch_time [s]"))
            .transpose()?;
        let p = params_or_default(params.as_deref())?;
        let (config, name, analysis) = match profile {
            "paper" => {
                let policy =
                    switch_time.map_or(SwitchPolicy::Never, |t_s| SwitchPolicy::AtTime { t_s });
                (
                    profile::paper_config(&p, policy).map_err(ctrl_err)?,
                    "paper",
                    None,
                )
            }
            "flight" => {
                if switch_time.is_some() {
                    return Err(ParameterError::new_err(
                        "the flight profile switches when converged; switch_time is for the paper profile",
                    ));
                }
                let design = FlightDesign::default();
                let fp = profile::flight_params(&p, &design);
                let (c, a) = profile::flight_config(&fp, &design).map_err(ctrl_err)?;
                (
                    c,
                    "flight",
                    Some((a.mode1_spectral_radius, a.mode2_spectral_radius)),
                )
            }
            other => {
                return Err(ParameterError::new_err(format!(
                    "profile must be \"paper\" or \"flight\", got {other:?}"
                )));
            }
        };
        Ok(Self {
            ctrl: RsController::new(&config, &p).map_err(ctrl_err)?,
            config,
            profile: name,
            analysis,
        })
    }

    /// One control step at time `t` [s]: supervisor, law, bumpless blend, allocation.
    #[pyo3(
        signature = (t, state, setpoint=None, yaw=Given::Unset),
        text_signature = "(self, t, state, setpoint=None, yaw=0.0)"
    )]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        t: &Bound<'py, PyAny>,
        state: &Bound<'py, PyAny>,
        setpoint: Option<&Bound<'py, PyAny>>,
        yaw: Given<'py>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let t = real(t, "t [s]")?;
        let yaw = yaw.real_or(0.0, "yaw [rad]")?;
        if !t.is_finite() || !yaw.is_finite() {
            return Err(crate::errors::NonFiniteError::new_err(
                "t and yaw must be finite",
            ));
        }
        let x: State = vector::<12>(state, "state")?;
        let sp = setpoint.map_or(Ok(Vector3::zeros()), |s| vector::<3>(s, "setpoint"))?;
        let c = self
            .ctrl
            .step(
                t,
                &x,
                &Setpoint {
                    position_ned_m: sp,
                    yaw_rad: yaw,
                    acceleration_ned_m_s2: nalgebra::Vector3::zeros(),
                },
            )
            .map_err(ctrl_err)?;
        let d = PyDict::new(py);
        d.set_item("mode", c.mode.number())?;
        d.set_item("u", c.wrench.u)?;
        d.set_item("moments", to_py1(py, c.wrench.moments.as_slice()))?;
        d.set_item("omega", to_py1(py, &c.allocation.omega_rad_s))?;
        d.set_item("transition", c.transition.is_some())?;
        Ok(d)
    }

    /// The active mode, 1 or 2.
    #[getter]
    fn mode(&self) -> u8 {
        self.ctrl.mode().number()
    }

    /// Gains and, for the flight profile, the sampled closed loop's spectral radii.
    fn info<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("profile", self.profile)?;
        let k = self.config.attitude.k();
        let b = self.config.attitude.b();
        d.set_item(
            "attitude_K",
            to_py2(py, &DMatrix::from_fn(3, 3, |i, j| k[(i, j)])),
        )?;
        d.set_item(
            "attitude_B",
            to_py2(py, &DMatrix::from_fn(3, 3, |i, j| b[(i, j)])),
        )?;
        d.set_item("alpha", self.config.altitude.alpha())?;
        d.set_item("beta", self.config.altitude.beta())?;
        let g = self.config.mode2.gain();
        d.set_item(
            "mode2_K",
            to_py2(py, &DMatrix::from_fn(4, 12, |i, j| g[(i, j)])),
        )?;
        if let Some((r1, r2)) = self.analysis {
            d.set_item("mode1_spectral_radius", r1)?;
            d.set_item("mode2_spectral_radius", r2)?;
        }
        Ok(d)
    }
}
