//! `run_scenario` and `monte_carlo`: the paper's examples from Python, single and in parallel.
//!
//! Monte Carlo runs are independent and seeded per run (`Rng::stream(seed, run_index)`), so the
//! results do not depend on how many workers share them. The job runs on Rust threads with the
//! GIL released; Python polls its progress (for a progress bar) and joins it.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use nalgebra::Vector3;
use numpy::PyArray1;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use quadd_controller::ControllerError;
use quadd_controller::profile;
use quadd_controller::scenario::{self, Scenario, ScenarioOptions, Trace};
use quadd_dynamics::environment::{Disturbance, DisturbanceSchedule};
use quadd_dynamics::sensors::Rng;
use quadd_dynamics::state;

use crate::arrays::to_py1;
use crate::errors::{ParameterError, QuadrsError, SolverError};
use crate::params::PyParams;

/// Random perturbations of a paper scenario (all zero: the pinned scenario exactly).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[allow(
    clippy::struct_field_names,
    reason = "the names are the Python keyword arguments (`*_std`)"
)]
pub struct Perturbations {
    /// Standard deviation added to each Euler angle of ζ(0) [rad].
    pub initial_attitude_std: f64,
    /// Standard deviation added to each body rate of ζ(0) [rad/s].
    pub initial_rate_std: f64,
    /// Standard deviation added to each position coordinate of ζ(0) [m].
    pub initial_position_std: f64,
    /// Standard deviation added to each component of every disturbance torque [N m].
    pub torque_std: f64,
}

/// The names `**perturbations` accepts.
pub const PERTURBATION_NAMES: &str =
    "initial_attitude_std, initial_rate_std, initial_position_std, torque_std";

impl Perturbations {
    fn is_zero(&self) -> bool {
        *self == Self::default()
    }

    fn set(&mut self, key: &str, value: f64) -> PyResult<bool> {
        let slot = match key {
            "initial_attitude_std" => &mut self.initial_attitude_std,
            "initial_rate_std" => &mut self.initial_rate_std,
            "initial_position_std" => &mut self.initial_position_std,
            "torque_std" => &mut self.torque_std,
            _ => return Ok(false),
        };
        if !(value.is_finite() && value >= 0.0) {
            return Err(ParameterError::new_err(format!(
                "{key} must be a finite standard deviation >= 0, got {value}"
            )));
        }
        *slot = value;
        Ok(true)
    }
}

/// Everything that defines one run: scenario, options and perturbations. Picklable from
/// Python as its keyword arguments.
#[derive(Debug, Clone)]
pub struct RunSpec {
    scenario: Scenario,
    options: ScenarioOptions,
    perturbations: Perturbations,
}

fn controller_err(e: ControllerError) -> PyErr {
    match e {
        ControllerError::UnknownScenario { .. } | ControllerError::Invalid { .. } => {
            ParameterError::new_err(e.to_string())
        }
        ControllerError::Dynamics(d) => crate::errors::dynamics_err(d),
        _ => SolverError::new_err(e.to_string()),
    }
}

/// Parses the scenario name and `**overrides` (duration, seed, switch_time, params,
/// sample_period, rtol, and the perturbations).
pub fn parse_spec(name: &str, overrides: Option<&Bound<'_, PyDict>>) -> PyResult<RunSpec> {
    let scenario: Scenario = name.parse().map_err(controller_err)?;
    let mut options = ScenarioOptions::default();
    let mut perturbations = Perturbations::default();
    if let Some(kw) = overrides {
        for (k, v) in kw.iter() {
            let key: String = k.extract()?;
            let num = |what: &str| -> PyResult<f64> {
                let x: f64 = v.extract().map_err(|_| {
                    ParameterError::new_err(format!("{what} must be a number, got {v}"))
                })?;
                if x.is_finite() {
                    Ok(x)
                } else {
                    Err(ParameterError::new_err(format!(
                        "{what} must be finite, got {x}"
                    )))
                }
            };
            match key.as_str() {
                "duration" => {
                    let d = num("duration [s]")?;
                    if d <= 0.0 {
                        return Err(ParameterError::new_err(format!(
                            "duration must be > 0 s, got {d}"
                        )));
                    }
                    options.duration_s = Some(d);
                }
                "seed" => {
                    options.seed = v.extract().map_err(|_| {
                        ParameterError::new_err(format!(
                            "seed must be a non-negative integer, got {v}"
                        ))
                    })?;
                }
                "switch_time" => {
                    options.switch_time_s = if v.is_none() {
                        None
                    } else {
                        Some(num("switch_time [s]")?)
                    };
                }
                "params" => {
                    let p: PyRef<'_, PyParams> = v
                        .extract()
                        .map_err(|_| ParameterError::new_err("params must be a quadrs.Params"))?;
                    options.params = p.to_rust()?;
                }
                "sample_period" => {
                    let dt = num("sample_period [s]")?;
                    if dt <= 0.0 {
                        return Err(ParameterError::new_err(format!(
                            "sample_period must be > 0 s, got {dt}"
                        )));
                    }
                    options.sample_period_s = dt;
                }
                "rtol" => {
                    let r = num("rtol")?;
                    if !(r > 0.0 && r < 1.0) {
                        return Err(ParameterError::new_err(format!(
                            "rtol must be in (0, 1), got {r}"
                        )));
                    }
                    options.integrator.rtol = r;
                    options.integrator.atol = r * 1e-2;
                }
                other => {
                    if !perturbations.set(other, num(other)?)? {
                        return Err(ParameterError::new_err(format!(
                            "unknown scenario option {other:?}; valid: duration, seed, \
                             switch_time, params, sample_period, rtol, {PERTURBATION_NAMES}"
                        )));
                    }
                }
            }
        }
    }
    Ok(RunSpec {
        scenario,
        options,
        perturbations,
    })
}

/// Runs one (possibly perturbed) scenario. Pure Rust: no GIL needed.
pub fn run_spec(spec: &RunSpec, run_index: u64) -> Result<Trace, ControllerError> {
    if spec.perturbations.is_zero() {
        return scenario::run_scenario(spec.scenario, &spec.options);
    }
    let mut s = spec.scenario.spec(&spec.options);
    let mut rng = Rng::stream(spec.options.seed, run_index);
    let pert = spec.perturbations;
    for i in 0..3 {
        s.initial_state[state::X + i] += pert.initial_position_std * rng.gaussian();
        s.initial_state[state::PHI + i] += pert.initial_attitude_std * rng.gaussian();
        s.initial_state[state::P + i] += pert.initial_rate_std * rng.gaussian();
    }
    if pert.torque_std > 0.0 {
        let items: Vec<Disturbance> = s
            .disturbances
            .items()
            .iter()
            .map(|d| {
                let mut d = *d;
                for c in &mut d.torque_body_nm {
                    *c += pert.torque_std * rng.gaussian();
                }
                d
            })
            .collect();
        s.disturbances = DisturbanceSchedule::new(items);
    }
    let config = profile::paper_config(&spec.options.params, s.policy)?;
    scenario::run_continuous(&s, &config, &spec.options)
}

/// An (N, K) float64 array from N rows of K numbers.
fn rows_to_array<'py, const K: usize>(
    py: Python<'py>,
    rows: &[[f64; K]],
) -> PyResult<Bound<'py, PyAny>> {
    let flat: Vec<f64> = rows.iter().flat_map(|r| r.iter().copied()).collect();
    PyArray1::from_vec(py, flat).call_method1("reshape", ((rows.len(), K),))
}

/// Flat per-sample columns of a trace as numpy arrays.
pub fn trace_to_dict<'py>(py: Python<'py>, tr: &Trace) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("t", to_py1(py, &tr.t))?;
    d.set_item("state", rows_to_array(py, &tr.state)?)?;
    d.set_item("u", to_py1(py, &tr.u))?;
    d.set_item("moments", rows_to_array(py, &tr.moments)?)?;
    d.set_item("omega", rows_to_array(py, &tr.omega)?)?;
    let mode: Vec<f64> = tr.mode.iter().map(|&m| f64::from(m)).collect();
    d.set_item(
        "mode",
        PyArray1::from_vec(py, mode).call_method1("astype", ("int8",))?,
    )?;
    let stats = PyDict::new(py);
    stats.set_item("accepted_steps", tr.stats.accepted)?;
    stats.set_item("rejected_steps", tr.stats.rejected)?;
    stats.set_item("evaluations", tr.stats.evaluations)?;
    d.set_item("integrator", stats)?;
    Ok(d)
}

/// `_run_scenario(name, **overrides) -> dict` (the Python layer wraps it in a `Trace`).
#[pyfunction]
#[pyo3(signature = (name, **overrides))]
pub fn _run_scenario<'py>(
    py: Python<'py>,
    name: &str,
    overrides: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyDict>> {
    let spec = parse_spec(name, overrides)?;
    let tr = py.detach(|| run_spec(&spec, 0)).map_err(controller_err)?;
    trace_to_dict(py, &tr)
}

/// The metrics of one Monte Carlo run.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Metrics {
    /// Final x, y, z [m] (NED).
    pub final_position: [f64; 3],
    /// |final position − setpoint| [m].
    pub final_position_error_m: f64,
    /// |ξ| at the end [rad].
    pub final_attitude_rad: f64,
    /// Largest tilt acos(cos φ cos θ) over the run [rad].
    pub max_tilt_rad: f64,
    /// Largest horizontal distance from the setpoint over the run [m].
    pub max_horizontal_error_m: f64,
    /// Converged: |ξ| < 1e-3 rad and |z − z_d| < 1 cm at the end, and, for scenarios with a
    /// mode-2 switch, also |x − x_d|, |y − y_d| < 1 cm.
    pub success: bool,
    /// The run completed without a numerical error (a failed run has success = false).
    pub completed: bool,
}

fn metrics(spec: &RunSpec, tr: &Trace) -> Metrics {
    let sp = spec.scenario.spec(&spec.options).setpoint.position_ned_m;
    let has_switch = !matches!(
        spec.scenario.spec(&spec.options).policy,
        quadd_controller::supervisor::SwitchPolicy::Never
    );
    let Some(last) = tr.final_state() else {
        return Metrics::default();
    };
    let pos = Vector3::new(last[state::X], last[state::Y], last[state::Z]);
    let err = pos - sp;
    let att = Vector3::new(last[state::PHI], last[state::THETA], last[state::PSI]).norm();
    let mut max_tilt = 0.0f64;
    let mut max_h = 0.0f64;
    for s in &tr.state {
        let c = (s[state::PHI].cos() * s[state::THETA].cos()).clamp(-1.0, 1.0);
        max_tilt = max_tilt.max(c.acos());
        max_h = max_h.max((s[state::X] - sp.x).hypot(s[state::Y] - sp.y));
    }
    let mut success = att < 1e-3 && err.z.abs() < 1e-2;
    if has_switch {
        success &= err.x.abs() < 1e-2 && err.y.abs() < 1e-2;
    }
    Metrics {
        final_position: pos.into(),
        final_position_error_m: err.norm(),
        final_attitude_rad: att,
        max_tilt_rad: max_tilt,
        max_horizontal_error_m: max_h,
        success,
        completed: true,
    }
}

struct Shared {
    done: AtomicUsize,
    next: AtomicUsize,
    cancel: AtomicBool,
    results: Mutex<Vec<Option<Metrics>>>,
}

/// A Monte Carlo job running on Rust threads (`quadrs.monte_carlo` drives it).
#[pyclass(module = "quadrs._quadrs")]
pub struct MonteCarloJob {
    n: usize,
    workers: usize,
    shared: Arc<Shared>,
    handle: Option<JoinHandle<()>>,
}

#[pymethods]
impl MonteCarloJob {
    /// Starts `n` runs of `name` on `workers` threads (default: all cores).
    #[new]
    #[pyo3(signature = (name, n, seed=0, workers=None, **perturbations))]
    fn new(
        name: &str,
        n: usize,
        seed: u64,
        workers: Option<usize>,
        perturbations: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        if n == 0 {
            return Err(ParameterError::new_err("n must be >= 1"));
        }
        let mut spec = parse_spec(name, perturbations)?;
        if perturbations.is_some_and(|p| p.contains("seed").unwrap_or(false)) {
            return Err(ParameterError::new_err(
                "pass seed as monte_carlo's own argument, not as a perturbation",
            ));
        }
        spec.options.seed = seed;
        let cores = std::thread::available_parallelism().map_or(1, std::num::NonZero::get);
        let workers = workers.unwrap_or(cores);
        if workers == 0 {
            return Err(ParameterError::new_err("workers must be >= 1"));
        }
        let workers = workers.min(n);
        let shared = Arc::new(Shared {
            done: AtomicUsize::new(0),
            next: AtomicUsize::new(0),
            cancel: AtomicBool::new(false),
            results: Mutex::new(vec![None; n]),
        });
        let sh = Arc::clone(&shared);
        let handle = std::thread::Builder::new()
            .name("quadrs-monte-carlo".into())
            .spawn(move || {
                std::thread::scope(|scope| {
                    for _ in 0..workers {
                        scope.spawn(|| {
                            loop {
                                if sh.cancel.load(Ordering::Relaxed) {
                                    break;
                                }
                                let i = sh.next.fetch_add(1, Ordering::Relaxed);
                                if i >= n {
                                    break;
                                }
                                let m = run_spec(&spec, i as u64)
                                    .map_or_else(|_| Metrics::default(), |tr| metrics(&spec, &tr));
                                if let Ok(mut r) = sh.results.lock() {
                                    r[i] = Some(m);
                                }
                                sh.done.fetch_add(1, Ordering::Relaxed);
                            }
                        });
                    }
                });
            })
            .map_err(|e| QuadrsError::new_err(format!("could not start worker threads: {e}")))?;
        Ok(Self {
            n,
            workers,
            shared,
            handle: Some(handle),
        })
    }

    /// Runs finished so far.
    fn done(&self) -> usize {
        self.shared.done.load(Ordering::Relaxed)
    }

    /// Total runs.
    #[getter]
    fn n(&self) -> usize {
        self.n
    }

    /// Worker threads used.
    #[getter]
    fn workers(&self) -> usize {
        self.workers
    }

    /// Asks the workers to stop after their current run.
    fn cancel(&self) {
        self.shared.cancel.store(true, Ordering::Relaxed);
    }

    /// Waits for the job (GIL released) and returns the metrics as numpy arrays.
    fn join<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        if let Some(h) = self.handle.take() {
            py.detach(|| h.join())
                .map_err(|_| QuadrsError::new_err("a Monte Carlo worker panicked"))?;
        }
        let results = self
            .shared
            .results
            .lock()
            .map_err(|_| QuadrsError::new_err("Monte Carlo results are poisoned"))?;
        if results.iter().any(Option::is_none) {
            return Err(QuadrsError::new_err("the Monte Carlo job was cancelled"));
        }
        let ms: Vec<Metrics> = results.iter().map(|m| m.unwrap_or_default()).collect();
        let d = PyDict::new(py);
        let col = |f: &dyn Fn(&Metrics) -> f64| -> Vec<f64> { ms.iter().map(f).collect() };
        d.set_item("run", (0..self.n).map(|i| i as f64).collect::<Vec<_>>())?;
        d.set_item("final_x", col(&|m| m.final_position[0]))?;
        d.set_item("final_y", col(&|m| m.final_position[1]))?;
        d.set_item("final_z", col(&|m| m.final_position[2]))?;
        d.set_item("final_position_error_m", col(&|m| m.final_position_error_m))?;
        d.set_item("final_attitude_rad", col(&|m| m.final_attitude_rad))?;
        d.set_item("max_tilt_rad", col(&|m| m.max_tilt_rad))?;
        d.set_item("max_horizontal_error_m", col(&|m| m.max_horizontal_error_m))?;
        d.set_item("success", ms.iter().map(|m| m.success).collect::<Vec<_>>())?;
        d.set_item(
            "completed",
            ms.iter().map(|m| m.completed).collect::<Vec<_>>(),
        )?;
        Ok(d)
    }
}

/// The scenario names `run_scenario` accepts.
pub fn scenario_names() -> Vec<&'static str> {
    Scenario::ALL.iter().map(|s| s.name()).collect()
}
