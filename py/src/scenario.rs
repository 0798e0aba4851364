//! `run_scenario` and `monte_carlo`: the paper's examples from Python, single and in parallel.
//!
//! Monte Carlo runs are independent and seeded per run (`Rng::stream(seed, run_index)`), so the
//! results do not depend on how many workers share them, nor on which process runs them: a job
//! covers run indices `[first, first + n)` of a campaign, so a campaign split into chunks (one
//! job per chunk, on any executor) gives the rows of one job over all its runs. The job runs on
//! Rust threads with the GIL released; Python polls its progress (for a progress bar) and joins
//! it.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use nalgebra::Vector3;
use numpy::PyArray1;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use quadd_config::Config;
use quadd_config::scenario::{ScenarioName, paper_run, paper_scenario};
use quadd_controller::{ControllerError, SwitchPolicy};
use quadd_dynamics::environment::{Disturbance, DisturbanceSchedule};
use quadd_dynamics::sensors::Rng;
use quadd_dynamics::state;
use quadd_sim::faults::{AccelFault, Occlusion};
use quadd_sim::metrics::RunMetrics;
use quadd_sim::paper::{PaperRun, PaperTrace};
use quadd_sim::scenario::{self as vision, VisionOptions, VisionScenario, VisionTrace};

use crate::arrays::{bounded_int, real, to_py1};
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

/// Any scenario: a paper example or a vision scenario.
#[derive(Debug, Clone)]
#[allow(
    clippy::large_enum_variant,
    reason = "built once per run request, never stored in bulk"
)]
pub enum AnySpec {
    /// `example1..3` (paper profile).
    Paper(RunSpec),
    /// `hover`, `landing` (flight profile, vision in the loop).
    Vision(VisionOptions),
}

/// Everything that defines one paper-profile run: the daemon's run of the example under the
/// configuration, the seed of the perturbations, and the perturbations.
#[derive(Debug, Clone)]
pub struct RunSpec {
    run: PaperRun,
    seed: u64,
    perturbations: Perturbations,
}

/// The scenario names, paper examples first.
pub const ALL_NAMES: &str = ScenarioName::ALL_NAMES;

/// A TOML value from a Python value of a config dict (bool, int, float, str, list, dict).
fn toml_value(key: &str, v: &Bound<'_, PyAny>) -> PyResult<toml::Value> {
    use pyo3::types::{PyBool, PyDict as Dict, PyFloat, PyInt, PyList, PyString, PyTuple};
    if v.is_instance_of::<PyBool>() {
        return Ok(toml::Value::Boolean(v.extract()?));
    }
    if v.is_instance_of::<PyInt>() {
        let i: i64 = v.extract().map_err(|_| {
            ParameterError::new_err(format!(
                "config key {key}: {v} does not fit a 64-bit integer"
            ))
        })?;
        return Ok(toml::Value::Integer(i));
    }
    if v.is_instance_of::<PyFloat>() {
        return Ok(toml::Value::Float(v.extract()?));
    }
    if v.is_instance_of::<PyString>() {
        return Ok(toml::Value::String(v.extract()?));
    }
    if v.is_instance_of::<PyList>() || v.is_instance_of::<PyTuple>() {
        let items: Vec<Bound<'_, PyAny>> = v.try_iter()?.collect::<PyResult<_>>()?;
        return items
            .iter()
            .map(|x| toml_value(key, x))
            .collect::<PyResult<Vec<_>>>()
            .map(toml::Value::Array);
    }
    if let Ok(d) = v.cast::<Dict>() {
        let mut t = toml::Table::new();
        for (k, x) in d.iter() {
            let k: String = k.extract().map_err(|_| {
                ParameterError::new_err(format!("config keys must be strings, got {k} in {key}"))
            })?;
            let full = if key.is_empty() {
                k.clone()
            } else {
                format!("{key}.{k}")
            };
            t.insert(k, toml_value(&full, &x)?);
        }
        return Ok(toml::Value::Table(t));
    }
    Err(ParameterError::new_err(format!(
        "config key {key}: {v} is not a TOML value (bool, int, float, str, list or dict)"
    )))
}

/// The daemon's configuration from `config=`: a path to a quadd TOML file (str or
/// os.PathLike), or a dict of its sections (`{"sim": {"seed": 3}, "loop": {"rate_hz": 400}}`).
/// Errors name the file (or `<config dict>`), the line and the key, as `quadd` does.
pub fn parse_config(config: &Bound<'_, PyAny>) -> PyResult<Config> {
    if let Ok(d) = config.cast::<PyDict>() {
        let toml::Value::Table(table) = toml_value("", d.as_any())? else {
            return Err(ParameterError::new_err("config must be a dict of sections"));
        };
        let text = toml::to_string(&table)
            .map_err(|e| ParameterError::new_err(format!("config dict: {e}")))?;
        return Config::from_toml_str(&text, "<config dict>")
            .map_err(|e| ParameterError::new_err(e.to_string()));
    }
    let path: std::path::PathBuf = config.extract().map_err(|_| {
        ParameterError::new_err(format!(
            "config must be a path to a quadd TOML file or a dict of its sections, got {config}"
        ))
    })?;
    Config::load(&path).map_err(|e| ParameterError::new_err(e.to_string()))
}

/// The overrides whose names are dotted configuration keys (`"truth.m"`, `"camera.fx_px"`,
/// `"sim.gust_peak_m_s"`) set those keys on the configuration (without `config`: the
/// defaults the scenario flies without one, so a dotted key changes only itself) and are checked by the configuration's own validation (file
/// `<overrides>`, the key named); the other overrides are returned for the scenario.
fn apply_dotted<'py>(
    config: Option<Config>,
    overrides: Option<&Bound<'py, PyDict>>,
    vision: bool,
) -> PyResult<(Option<Config>, Option<Bound<'py, PyDict>>)> {
    let Some(kw) = overrides else {
        return Ok((config, None));
    };
    let rest = PyDict::new(kw.py());
    let mut dotted = Vec::new();
    for (k, v) in kw.iter() {
        let key: String = k.extract()?;
        match key.split_once('.') {
            Some((section, name)) if !section.is_empty() && !name.is_empty() => {
                dotted.push((section.to_string(), name.to_string(), toml_value(&key, &v)?));
            }
            _ => rest.set_item(k, v)?,
        }
    }
    if dotted.is_empty() {
        return Ok((config, Some(rest)));
    }
    // Without `config` a vision scenario flies Python's defaults (seed 0, docs/python.md): the
    // dotted keys change only themselves.
    let base = config.unwrap_or_else(|| {
        let mut c = Config::default();
        if vision {
            c.sim.seed = VisionOptions::new(VisionScenario::Landing).seed;
        }
        c
    });
    let mut table = toml::Table::try_from(&base)
        .map_err(|e| ParameterError::new_err(format!("config: {e}")))?;
    for (section, name, value) in dotted {
        let Some(toml::Value::Table(t)) = table.get_mut(&section) else {
            return Err(ParameterError::new_err(format!(
                "{section}.{name}: no configuration section [{section}]; sections: {}",
                quadd_config::SECTIONS.join(", ")
            )));
        };
        t.insert(name, value);
    }
    let text = toml::to_string(&table)
        .map_err(|e| ParameterError::new_err(format!("config overrides: {e}")))?;
    let config = Config::from_toml_str(&text, "<overrides>")
        .map_err(|e| ParameterError::new_err(e.to_string()))?;
    Ok((Some(config), Some(rest)))
}

/// Parses any scenario name, its configuration and its overrides.
pub fn parse_any(
    name: &str,
    config: Option<&Bound<'_, PyAny>>,
    overrides: Option<&Bound<'_, PyDict>>,
) -> PyResult<AnySpec> {
    let config = config
        .filter(|c| !c.is_none())
        .map(parse_config)
        .transpose()?;
    let Some(scenario) = ScenarioName::parse(name) else {
        return Err(ParameterError::new_err(format!(
            "unknown scenario {name:?}; valid: {ALL_NAMES}"
        )));
    };
    let (config, rest) = apply_dotted(config, overrides, scenario.vision().is_some())?;
    let overrides = rest.as_ref();
    match scenario.vision() {
        Some(v) => parse_vision(v, config.as_ref(), overrides).map(AnySpec::Vision),
        None => parse_spec(scenario, config, overrides).map(AnySpec::Paper),
    }
}

fn number(key: &str, v: &Bound<'_, PyAny>) -> PyResult<f64> {
    let x: f64 = v
        .extract()
        .map_err(|_| ParameterError::new_err(format!("{key} must be a number, got {v}")))?;
    if x.is_finite() {
        Ok(x)
    } else {
        Err(ParameterError::new_err(format!(
            "{key} must be finite, got {x}"
        )))
    }
}

/// A `duration` override [s]: finite and > 0.
fn duration(v: &Bound<'_, PyAny>) -> PyResult<f64> {
    let d = number("duration [s]", v)?;
    if d <= 0.0 {
        return Err(ParameterError::new_err(format!(
            "duration must be > 0 s, got {d}"
        )));
    }
    Ok(d)
}

/// A `seed` override: a non-negative integer.
fn seed(v: &Bound<'_, PyAny>) -> PyResult<u64> {
    v.extract().map_err(|_| {
        ParameterError::new_err(format!("seed must be a non-negative integer, got {v}"))
    })
}

/// A vision scenario: the daemon's definition under `config` when given (the same
/// [`quadd_config::vision::vision_options`] `quadd --sim` flies, so the same TOML and seed
/// give the daemon's run exactly), else the paper-like defaults with seed 0; then the
/// overrides: duration, seed, gusts, gust_peak (m/s; > 0 turns gusts on), start_offset_max,
/// start (north, east), occlusion_after_descent, occlusion_duration, hover_settle,
/// accel_fault (body FRD offset of the accelerometer, m/s²), accel_fault_after_hover (s,
/// default 1), camera ("rendered" | "projected"), hidden_markers (ids of pad markers covered),
/// hidden_markers_below (m: cover them only while the camera is below this height; 0, the
/// default, for the whole run), and the pad's true pose and motion: pad_yaw (rad),
/// pad_velocity ([vn, ve] m/s) and pad_yaw_rate (rad/s) — the `[sim]` keys `pad_yaw_rad`,
/// `pad_velocity_m_s`, `pad_yaw_rate_rad_s`.
pub fn parse_vision(
    scenario: VisionScenario,
    config: Option<&Config>,
    overrides: Option<&Bound<'_, PyDict>>,
) -> PyResult<VisionOptions> {
    let mut o = match config {
        Some(c) => {
            c.check_simulated_profile()
                .map_err(ParameterError::new_err)?;
            let mut o = quadd_config::vision::vision_options(scenario, c, 0.0);
            o.record_trace = true;
            o
        }
        None => VisionOptions::new(scenario),
    };
    let mut occl_after: Option<f64> = None;
    let mut occl_dur: Option<f64> = None;
    let mut fault: Option<[f64; 3]> = None;
    let mut fault_after: Option<f64> = None;
    if let Some(kw) = overrides {
        for (k, v) in kw.iter() {
            let key: String = k.extract()?;
            match key.as_str() {
                "duration" => o.duration_s = Some(duration(&v)?),
                "seed" => o.seed = seed(&v)?,
                "gusts" => {
                    o.config.gusts = v.extract().map_err(|_| {
                        ParameterError::new_err(format!("gusts must be a bool, got {v}"))
                    })?;
                }
                "gust_peak" => {
                    let g = number("gust_peak [m/s]", &v)?;
                    if g < 0.0 {
                        return Err(ParameterError::new_err("gust_peak must be >= 0 m/s"));
                    }
                    o.config.gust_peak_m_s = g;
                    o.config.gusts = g > 0.0;
                }
                "start_offset_max" => {
                    let r = number("start_offset_max [m]", &v)?;
                    if r < 0.0 {
                        return Err(ParameterError::new_err("start_offset_max must be >= 0 m"));
                    }
                    o.start_offset_max_m = r;
                }
                "start" => {
                    let ne: [f64; 2] = v.extract().map_err(|_| {
                        ParameterError::new_err(format!(
                            "start must be (north, east) in metres, got {v}"
                        ))
                    })?;
                    if !ne.iter().all(|x| x.is_finite()) {
                        return Err(ParameterError::new_err("start must be finite"));
                    }
                    o.start_ne_m = Some(ne);
                }
                "occlusion_after_descent" => occl_after = Some(number(&key, &v)?),
                "occlusion_duration" => occl_dur = Some(number(&key, &v)?),
                "hover_settle" => o.hover_settle_s = number("hover_settle [s]", &v)?,
                "camera" => {
                    let name: String = v.extract().map_err(|_| {
                        ParameterError::new_err(format!(
                            "camera must be one of {}, got {v}",
                            quadd_sim::CameraModel::ALL_NAMES
                        ))
                    })?;
                    o.config.camera = quadd_sim::CameraModel::parse(&name).ok_or_else(|| {
                        ParameterError::new_err(format!(
                            "camera must be one of {}, got {name:?}",
                            quadd_sim::CameraModel::ALL_NAMES
                        ))
                    })?;
                }
                "hidden_markers" => {
                    let ids: Vec<i32> = v.extract().map_err(|_| {
                        ParameterError::new_err(format!(
                            "hidden_markers must be a list of pad marker ids, got {v}"
                        ))
                    })?;
                    if let Some(id) = ids
                        .iter()
                        .find(|&&id| o.config.stack.pad.marker(id).is_none())
                    {
                        return Err(ParameterError::new_err(format!(
                            "hidden_markers: {id} is not a marker of the pad"
                        )));
                    }
                    o.config.hidden_marker_ids = ids;
                }
                "hidden_markers_below" => {
                    let h = number("hidden_markers_below [m]", &v)?;
                    if h < 0.0 {
                        return Err(ParameterError::new_err(
                            "hidden_markers_below must be >= 0 m (0: the whole run)",
                        ));
                    }
                    o.config.hidden_marker_below_m = h;
                }
                "accel_fault" => {
                    let f: [f64; 3] = v.extract().map_err(|_| {
                        ParameterError::new_err(format!(
                            "accel_fault must be 3 numbers (body FRD, m/s^2), got {v}"
                        ))
                    })?;
                    if !f.iter().all(|x| x.is_finite()) {
                        return Err(ParameterError::new_err("accel_fault must be finite"));
                    }
                    fault = Some(f);
                }
                "pad_yaw" => o.config.pad_yaw_rad = number("pad_yaw [rad]", &v)?,
                "pad_velocity" => {
                    let w: [f64; 2] = v.extract().map_err(|_| {
                        ParameterError::new_err(format!(
                            "pad_velocity must be [vn, ve] in m/s, got {v}"
                        ))
                    })?;
                    if !w.iter().all(|x| x.is_finite()) {
                        return Err(ParameterError::new_err("pad_velocity must be finite"));
                    }
                    o.config.pad_velocity_m_s = w;
                }
                "pad_yaw_rate" => {
                    o.config.pad_yaw_rate_rad_s = number("pad_yaw_rate [rad/s]", &v)?;
                }
                "accel_fault_after_hover" => {
                    let a = number("accel_fault_after_hover [s]", &v)?;
                    if a < 0.0 {
                        return Err(ParameterError::new_err(
                            "accel_fault_after_hover must be >= 0 s",
                        ));
                    }
                    fault_after = Some(a);
                }
                other => {
                    return Err(ParameterError::new_err(format!(
                        "unknown option {other:?} for scenario {:?}; valid: duration, seed, gusts, \
                         gust_peak, start_offset_max, start, occlusion_after_descent, occlusion_duration, \
                         hover_settle, accel_fault, accel_fault_after_hover, camera, hidden_markers, \
                         hidden_markers_below, pad_yaw, pad_velocity, pad_yaw_rate",
                        scenario.name()
                    )));
                }
            }
        }
    }
    match (occl_after, occl_dur) {
        (None, None) => {}
        (a, Some(d)) if d > 0.0 => {
            o.faults.occlusion = Some(Occlusion {
                phase: quadd_controller::mission::Phase::Descend,
                after_phase_s: a.unwrap_or(0.0).max(0.0),
                duration_s: d,
            });
        }
        _ => {
            return Err(ParameterError::new_err(
                "occlusion_duration must be > 0 s (occlusion_after_descent alone is not enough)",
            ));
        }
    }
    match (fault, fault_after) {
        (Some(f), a) => {
            o.faults.accel_fault = Some(AccelFault {
                phase: quadd_controller::mission::Phase::Hover,
                after_phase_s: a.unwrap_or(1.0),
                offset_body_m_s2: f,
            });
        }
        (None, Some(_)) => {
            return Err(ParameterError::new_err(
                "accel_fault_after_hover needs accel_fault",
            ));
        }
        (None, None) => {}
    }
    Ok(o)
}

/// A paper example: the daemon's run of it under `config` (the same
/// [`quadd_config::scenario::paper_run`] `quadd --sim` flies, so the same TOML gives the
/// daemon's trajectory exactly; without `config` the defaults), then the overrides: duration,
/// seed, switch_time, params, rtol, and the perturbations.
pub fn parse_spec(
    scenario: ScenarioName,
    config: Option<Config>,
    overrides: Option<&Bound<'_, PyDict>>,
) -> PyResult<RunSpec> {
    let mut config = config.unwrap_or_default();
    let mut duration_s = None;
    let mut switch: Option<Option<f64>> = None;
    let mut perturbations = Perturbations::default();
    if let Some(kw) = overrides {
        for (k, v) in kw.iter() {
            let key: String = k.extract()?;
            match key.as_str() {
                "duration" => duration_s = Some(duration(&v)?),
                "seed" => config.sim.seed = seed(&v)?,
                "switch_time" => {
                    switch = Some(if v.is_none() {
                        None
                    } else {
                        Some(number("switch_time [s]", &v)?)
                    });
                }
                "params" => {
                    let p: PyRef<'_, PyParams> = v
                        .extract()
                        .map_err(|_| ParameterError::new_err("params must be a quadrs.Params"))?;
                    config.vehicle = p.to_rust()?;
                }
                "rtol" => {
                    let r = number("rtol", &v)?;
                    if !(r > 0.0 && r < 1.0) {
                        return Err(ParameterError::new_err(format!(
                            "rtol must be in (0, 1), got {r}"
                        )));
                    }
                    config.sim.rtol = r;
                    config.sim.atol = r * 1e-3;
                }
                other => {
                    if !perturbations.set(other, number(other, &v)?)? {
                        return Err(ParameterError::new_err(format!(
                            "unknown scenario option {other:?}; valid: duration, seed, \
                             switch_time, params, rtol, {PERTURBATION_NAMES} (the loop and the \
                             integrator are set with config=, e.g. {{\"loop\": \
                             {{\"physics_step_s\": 0.0005}}}})"
                        )));
                    }
                }
            }
        }
    }
    // The paper example is the scenario the configuration is checked for (its rigid body on
    // ideal actuators: the flight design's vehicle check does not apply).
    config.sim.scenario = scenario.as_str().to_string();
    config
        .check("<overrides>")
        .map_err(|e| ParameterError::new_err(e.to_string()))?;
    let mut paper =
        paper_scenario(scenario, &config).map_err(|e| ParameterError::new_err(e.to_string()))?;
    if let Some(Some(t_s)) = switch {
        paper.controller.supervisor.policy = SwitchPolicy::AtTime { t_s };
    }
    let run = paper_run(paper, &config, duration_s);
    run.ticks()
        .map_err(|e| ParameterError::new_err(e.to_string()))?;
    Ok(RunSpec {
        run,
        seed: config.sim.seed,
        perturbations,
    })
}

/// Runs one (possibly perturbed) paper example on the one stepper. Pure Rust: no GIL needed.
/// Run `run_index` draws its perturbations from `(seed, run_index)` alone.
pub fn run_spec(
    spec: &RunSpec,
    run_index: u64,
    stop: Option<&mut dyn FnMut(u64) -> bool>,
) -> Result<PaperTrace, quadd_sim::SimError> {
    if spec.perturbations.is_zero() {
        return quadd_sim::paper::run_paper(&spec.run, stop);
    }
    let mut run = spec.run.clone();
    let s = &mut run.scenario;
    let mut rng = Rng::stream(spec.seed, run_index);
    let pert = spec.perturbations;
    for i in 0..3 {
        s.initial[state::X + i] += pert.initial_position_std * rng.gaussian();
        s.initial[state::PHI + i] += pert.initial_attitude_std * rng.gaussian();
        s.initial[state::P + i] += pert.initial_rate_std * rng.gaussian();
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
    quadd_sim::paper::run_paper(&run, stop)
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
pub fn trace_to_dict<'py>(py: Python<'py>, tr: &PaperTrace) -> PyResult<Bound<'py, PyDict>> {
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

/// `_run_scenario(name, config=None, **overrides) -> dict` (the Python layer wraps it in a
/// `Trace`).
#[pyfunction]
#[pyo3(signature = (name, config=None, **overrides))]
pub fn _run_scenario<'py>(
    py: Python<'py>,
    name: &str,
    config: Option<&Bound<'py, PyAny>>,
    overrides: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyDict>> {
    // Ctrl-C: every 200 ticks the run briefly takes the GIL back to ask Python whether a
    // signal is pending; KeyboardInterrupt then ends it.
    let mut pending: Option<PyErr> = None;
    let mut check = |k: u64| {
        k % 200 == 199
            && Python::attach(check_signals)
                .map_err(|e| pending = Some(e))
                .is_err()
    };
    match parse_any(name, config, overrides)? {
        AnySpec::Paper(spec) => {
            let result = py.detach(|| run_spec(&spec, 0, Some(&mut check)));
            if let Some(e) = pending {
                return Err(e);
            }
            let tr = result.map_err(|e| sim_err(&e))?;
            trace_to_dict(py, &tr)
        }
        AnySpec::Vision(o) => {
            let result = py.detach(|| vision::run_until(&o, Some(&mut check)));
            if let Some(e) = pending {
                return Err(e);
            }
            let tr = result.map_err(|e| sim_err(&e))?;
            vision_trace_to_dict(py, &tr)
        }
    }
}

/// Asks Python whether a signal (Ctrl-C) is pending; its handler's error if so.
fn check_signals(py: Python<'_>) -> PyResult<()> {
    py.check_signals()
}

/// A simulation error as Python sees it: configuration problems are `ParameterError`s, the
/// rest `SolverError`s.
fn sim_err(e: &quadd_sim::SimError) -> PyErr {
    match e {
        quadd_sim::SimError::Dynamics(d) => crate::errors::dynamics_err(*d),
        quadd_sim::SimError::Config(_)
        | quadd_sim::SimError::Flight(
            quadd_flight::FlightError::Config(_)
            | quadd_flight::FlightError::Controller(ControllerError::Invalid { .. }),
        ) => ParameterError::new_err(e.to_string()),
        _ => SolverError::new_err(e.to_string()),
    }
}

fn vision_trace_to_dict<'py>(py: Python<'py>, tr: &VisionTrace) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("t", to_py1(py, &tr.t))?;
    d.set_item("state", rows_to_array(py, &tr.state)?)?;
    d.set_item("estimate", rows_to_array(py, &tr.estimate)?)?;
    d.set_item("estimate_std", rows_to_array(py, &tr.estimate_std)?)?;
    d.set_item("u", to_py1(py, &tr.u))?;
    d.set_item("moments", rows_to_array(py, &tr.moments)?)?;
    d.set_item("omega", rows_to_array(py, &tr.omega)?)?;
    let mode: Vec<f64> = tr.mode.iter().map(|&m| f64::from(m)).collect();
    d.set_item(
        "mode",
        PyArray1::from_vec(py, mode).call_method1("astype", ("int8",))?,
    )?;
    d.set_item(
        "marker_visible",
        PyArray1::from_vec(py, tr.marker_visible.clone()),
    )?;
    let phase: Vec<f64> = tr.phase.iter().map(|&m| f64::from(m)).collect();
    d.set_item(
        "phase",
        PyArray1::from_vec(py, phase).call_method1("astype", ("int8",))?,
    )?;
    d.set_item("phase_names", vision::PHASE_NAMES.to_vec())?;
    if let Some(m) = &tr.metrics {
        d.set_item("metrics", vision_metrics_dict(py, m)?)?;
    }
    Ok(d)
}

fn vision_metrics_dict<'py>(py: Python<'py>, m: &RunMetrics) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("duration_s", m.duration_s)?;
    d.set_item("start_ne_m", m.start_ne_m.to_vec())?;
    d.set_item("landed", m.landed)?;
    d.set_item("landed_in_place", m.landed_in_place)?;
    d.set_item("final_phase", m.final_phase.name())?;
    if let Some(td) = m.touchdown {
        let t = PyDict::new(py);
        t.set_item("t", td.t)?;
        t.set_item("x", td.position_ned[0])?;
        t.set_item("y", td.position_ned[1])?;
        t.set_item("speed", td.speed)?;
        t.set_item("error_m", td.position_ned[0].hypot(td.position_ned[1]))?;
        t.set_item(
            "yaw_error_rad",
            m.touchdown_yaw_error_rad.unwrap_or(f64::NAN),
        )?;
        d.set_item("touchdown", t)?;
    } else {
        d.set_item("touchdown", py.None())?;
    }
    match m.hover_std_m {
        Some(s) => d.set_item("hover_std_m", s.to_vec())?,
        None => d.set_item("hover_std_m", py.None())?,
    }
    d.set_item("hover_samples", m.hover_samples)?;
    d.set_item(
        "max_position_error_sigma",
        m.max_position_error_sigma.to_vec(),
    )?;
    d.set_item("fraction_beyond_3_sigma", m.fraction_beyond_3_sigma)?;
    d.set_item("frames", m.frames)?;
    d.set_item("detections", m.detections)?;
    match m.estimator_fault {
        Some((t, why)) => {
            let f = PyDict::new(py);
            f.set_item("t", t)?;
            f.set_item("reason", why.name())?;
            d.set_item("estimator_fault", f)?;
        }
        None => d.set_item("estimator_fault", py.None())?,
    }
    let trans: Vec<(f64, &str, &str)> = m
        .transitions
        .iter()
        .map(|t| (t.t, t.from.name(), t.to.name()))
        .collect();
    d.set_item("transitions", trans)?;
    Ok(d)
}

/// The metrics of one Monte Carlo run.
#[derive(Debug, Clone, PartialEq, Default)]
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
    /// Landing: touchdown position north, east relative to the pad at touchdown [m] (NaN if none).
    pub touchdown: [f64; 2],
    /// Landing: touchdown speed [m/s] (NaN if none).
    pub touchdown_speed_m_s: f64,
    /// Landing: time of touchdown [s] (NaN if none).
    pub touchdown_t_s: f64,
    /// Hover: position-error standard deviations [m] (NaN if none).
    pub hover_std_m: [f64; 3],
    /// Landing: heading error at touchdown, vehicle minus pad, in [−π, π] [rad] (NaN if none).
    pub touchdown_yaw_error_rad: f64,
    /// The seed this run used (vision runs: pass it to `run_scenario` to replay the run).
    pub seed: u64,
    /// Why the run failed (`completed = false`); empty for a completed run.
    pub reason: String,
}

impl Metrics {
    /// A run that failed (numerical error, bad configuration): every figure NaN, never a
    /// plausible 0.0.
    fn failed(seed: u64, reason: String) -> Self {
        let nan = f64::NAN;
        Self {
            final_position: [nan; 3],
            final_position_error_m: nan,
            final_attitude_rad: nan,
            max_tilt_rad: nan,
            max_horizontal_error_m: nan,
            success: false,
            completed: false,
            touchdown: [nan; 2],
            touchdown_speed_m_s: nan,
            touchdown_t_s: nan,
            hover_std_m: [nan; 3],
            touchdown_yaw_error_rad: nan,
            seed,
            reason,
        }
    }
}

fn vision_metrics(scenario: VisionScenario, tr: &VisionTrace) -> Metrics {
    let Some(m) = &tr.metrics else {
        return Metrics::failed(0, "the run recorded no metrics".into());
    };
    let nan = f64::NAN;
    let td = m.touchdown;
    Metrics {
        final_position: [nan; 3],
        final_position_error_m: m.touchdown_error_m.unwrap_or(nan),
        final_attitude_rad: nan,
        max_tilt_rad: nan,
        max_horizontal_error_m: nan,
        success: m.mission_met(scenario),
        completed: true,
        touchdown: td.map_or([nan; 2], |t| [t.position_ned[0], t.position_ned[1]]),
        touchdown_speed_m_s: td.map_or(nan, |t| t.speed),
        touchdown_t_s: td.map_or(nan, |t| t.t),
        hover_std_m: m.hover_std_m.unwrap_or([nan; 3]),
        touchdown_yaw_error_rad: m.touchdown_yaw_error_rad.unwrap_or(nan),
        seed: 0,
        reason: String::new(),
    }
}

fn metrics(spec: &RunSpec, tr: &PaperTrace) -> Metrics {
    let sc = &spec.run.scenario;
    let sp = sc.setpoint.position_ned_m;
    let Some(last) = tr.final_state() else {
        return Metrics::failed(spec.seed, "the run recorded no state".into());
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
    let success = sc.regulated(&last);
    Metrics {
        final_position: pos.into(),
        final_position_error_m: err.norm(),
        final_attitude_rad: att,
        max_tilt_rad: max_tilt,
        max_horizontal_error_m: max_h,
        success,
        completed: true,
        touchdown: [f64::NAN; 2],
        touchdown_speed_m_s: f64::NAN,
        touchdown_t_s: f64::NAN,
        hover_std_m: [f64::NAN; 3],
        touchdown_yaw_error_rad: f64::NAN,
        seed: spec.seed,
        reason: String::new(),
    }
}

/// Most runs of one Monte Carlo job (their metrics are kept in memory, 128 B each).
pub const MAX_RUNS: usize = 1_000_000;

struct Shared {
    done: AtomicUsize,
    next: AtomicUsize,
    cancel: AtomicBool,
    /// (index in the job, metrics) of the runs finished so far, in the order they finished:
    /// memory grows with the runs done, never `n` rows up front (n = 10⁶ is about 200 MB of
    /// rows).
    results: Mutex<Vec<(usize, Metrics)>>,
    /// Whether the job's thread has ended (every worker returned, or panicked), and its
    /// signal: waiting for the job wakes the moment it ends.
    finished: Mutex<bool>,
    ended: Condvar,
}

impl Shared {
    /// Waits until the job's thread has ended or `limit` has passed; whether it has ended.
    fn wait_finished(&self, limit: Duration) -> bool {
        let Ok(finished) = self.finished.lock() else {
            return true;
        };
        self.ended
            .wait_timeout_while(finished, limit, |f| !*f)
            .map_or(true, |(f, _)| *f)
    }
}

/// Marks the job finished when dropped: at the end of the job's thread, also if a worker
/// panicked (the scope then unwinds through it).
struct FinishOnDrop(Arc<Shared>);

impl Drop for FinishOnDrop {
    fn drop(&mut self) {
        if let Ok(mut f) = self.0.finished.lock() {
            *f = true;
        }
        self.0.ended.notify_all();
    }
}

/// How long a wait for a Monte Carlo job sleeps at most before it asks Python whether Ctrl-C
/// is pending (the job's end wakes it at once).
const SIGNAL_CHECK: Duration = Duration::from_millis(50);

/// A Monte Carlo job running on Rust threads (`quadrs.monte_carlo` drives it): runs
/// `[first, first + n)` of a campaign, run `i` drawn from `(seed, i)` alone.
#[pyclass(module = "quadrs._quadrs")]
pub struct MonteCarloJob {
    first: u64,
    n: usize,
    workers: usize,
    vision: bool,
    shared: Arc<Shared>,
    handle: Option<JoinHandle<()>>,
}

#[pymethods]
impl MonteCarloJob {
    /// Starts runs `first .. first + n` of `name` on `workers` threads (default: all cores).
    #[new]
    #[pyo3(signature = (name, n, seed=None, workers=None, config=None, first=None, **perturbations))]
    #[allow(
        clippy::too_many_arguments,
        reason = "the Python constructor's keyword arguments"
    )]
    fn new(
        name: &str,
        n: &Bound<'_, PyAny>,
        seed: Option<&Bound<'_, PyAny>>,
        workers: Option<&Bound<'_, PyAny>>,
        config: Option<&Bound<'_, PyAny>>,
        first: Option<&Bound<'_, PyAny>>,
        perturbations: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let n = bounded_int("n", n, 1, MAX_RUNS as i128)? as usize;
        let first = first.filter(|f| !f.is_none()).map_or(Ok(0), |f| {
            bounded_int("first", f, 0, i128::from(u64::MAX) - MAX_RUNS as i128)
        })? as u64;
        let seed = seed
            .filter(|s| !s.is_none())
            .map_or(Ok(0), |s| bounded_int("seed", s, 0, i128::from(u64::MAX)))?
            as u64;
        let workers = workers
            .filter(|w| !w.is_none())
            .map(|w| bounded_int("workers", w, 1, 4096).map(|w| w as usize))
            .transpose()?;
        if perturbations.is_some_and(|p| p.contains("seed").unwrap_or(false)) {
            return Err(ParameterError::new_err(
                "pass seed as monte_carlo's own argument, not as a perturbation",
            ));
        }
        let mut spec = parse_any(name, config, perturbations)?;
        match &mut spec {
            AnySpec::Paper(p) => {
                p.seed = seed;
                p.run.imu.1 = seed;
            }
            AnySpec::Vision(v) => {
                v.seed = seed;
                v.record_trace = false;
            }
        }
        let is_vision = matches!(spec, AnySpec::Vision(_));
        let cores = std::thread::available_parallelism().map_or(1, std::num::NonZero::get);
        let workers = workers.unwrap_or(cores).min(n);
        let shared = Arc::new(Shared {
            done: AtomicUsize::new(0),
            next: AtomicUsize::new(0),
            cancel: AtomicBool::new(false),
            results: Mutex::new(Vec::new()),
            finished: Mutex::new(false),
            ended: Condvar::new(),
        });
        let sh = Arc::clone(&shared);
        let handle = std::thread::Builder::new()
            .name("quadrs-monte-carlo".into())
            .spawn(move || {
                let _finish = FinishOnDrop(Arc::clone(&sh));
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
                                let m = run_any(&spec, first + i as u64);
                                if let Ok(mut r) = sh.results.lock() {
                                    r.push((i, m));
                                }
                                sh.done.fetch_add(1, Ordering::Relaxed);
                            }
                        });
                    }
                });
            })
            .map_err(|e| QuadrsError::new_err(format!("could not start worker threads: {e}")))?;
        Ok(Self {
            first,
            n,
            workers,
            vision: is_vision,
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

    /// The index of the first run.
    #[getter]
    fn first(&self) -> u64 {
        self.first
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

    /// Whether the job was cancelled.
    #[getter]
    fn cancelled(&self) -> bool {
        self.shared.cancel.load(Ordering::Relaxed)
    }

    /// Waits (GIL released) until the job has ended or `timeout` [s] has passed (None: no
    /// limit) and returns whether it has ended; it returns the moment the last run finishes.
    /// Ctrl-C raises KeyboardInterrupt within 50 ms (the job goes on: `cancel()` stops it).
    #[pyo3(signature = (timeout=None))]
    fn wait(&self, py: Python<'_>, timeout: Option<&Bound<'_, PyAny>>) -> PyResult<bool> {
        let limit = match timeout {
            None => None,
            Some(t) => {
                let s = real(t, "timeout [s]")?;
                if !(s.is_finite() && s >= 0.0) {
                    return Err(ParameterError::new_err(format!(
                        "timeout must be a finite number >= 0 [s] (or None: no limit), got {s}"
                    )));
                }
                // Longer than a year is no limit.
                Some(Duration::from_secs_f64(s.min(3.2e7)))
            }
        };
        let start = Instant::now();
        loop {
            let slice = limit.map_or(SIGNAL_CHECK, |l| {
                SIGNAL_CHECK.min(l.saturating_sub(start.elapsed()))
            });
            let shared = &self.shared;
            if py.detach(|| shared.wait_finished(slice)) {
                return Ok(true);
            }
            py.check_signals()?;
            if limit.is_some_and(|l| start.elapsed() >= l) {
                return Ok(false);
            }
        }
    }

    /// Waits for the job (GIL released) and returns its rows as a dict of columns, one row per
    /// run in run order. A cancelled job raises, unless `partial`: then the rows of the runs
    /// that finished.
    #[pyo3(signature = (partial=false))]
    fn join<'py>(&mut self, py: Python<'py>, partial: bool) -> PyResult<Bound<'py, PyDict>> {
        if let Some(h) = self.handle.take() {
            // Wait with the GIL released, waking when the job ends or every 50 ms, so Ctrl-C
            // (KeyboardInterrupt) stops the job: the workers are cancelled and the error
            // propagates.
            let shared = &self.shared;
            while !py.detach(|| shared.wait_finished(SIGNAL_CHECK)) {
                if let Err(e) = py.check_signals() {
                    self.shared.cancel.store(true, Ordering::Relaxed);
                    self.handle = Some(h);
                    return Err(e);
                }
            }
            h.join()
                .map_err(|_| QuadrsError::new_err("a Monte Carlo worker panicked"))?;
        }
        let mut results = self
            .shared
            .results
            .lock()
            .map_err(|_| QuadrsError::new_err("Monte Carlo results are poisoned"))?;
        if !partial && results.len() < self.n {
            return Err(QuadrsError::new_err("the Monte Carlo job was cancelled"));
        }
        // Run order, whatever order the workers finished in.
        results.sort_unstable_by_key(|(i, _)| *i);
        let rows: Vec<(u64, &Metrics)> = results
            .iter()
            .map(|(i, m)| (self.first + *i as u64, m))
            .collect();
        rows_dict(py, self.vision, &rows)
    }
}

impl Drop for MonteCarloJob {
    /// A job dropped without `join()` cancels its workers and waits for their current runs.
    fn drop(&mut self) {
        self.shared.cancel.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

/// Runs run `i` of a Monte Carlo job and measures it. Vision runs draw their seed from
/// `(seed, i)`; a failed run reports `completed = false`.
fn run_any(spec: &AnySpec, i: u64) -> Metrics {
    match spec {
        AnySpec::Paper(p) => run_spec(p, i, None).map_or_else(
            |e| Metrics::failed(p.seed, e.to_string()),
            |tr| metrics(p, &tr),
        ),
        AnySpec::Vision(v) => {
            let mut o = v.clone();
            o.seed = vision_run_seed(v.seed, i);
            let mut m = vision::run(&o).map_or_else(
                |e| Metrics::failed(o.seed, e.to_string()),
                |tr| vision_metrics(o.scenario, &tr),
            );
            m.seed = o.seed;
            m
        }
    }
}

/// The seed of run `i` of a vision campaign seeded `seed`.
fn vision_run_seed(seed: u64, i: u64) -> u64 {
    Rng::stream(seed, i).next_u64()
}

/// The rows of runs `(index, metrics)` as a dict of columns (lists), the columns of a paper
/// example or of a vision scenario. Every row has a `reason`, empty unless the run failed.
fn rows_dict<'py>(
    py: Python<'py>,
    vision: bool,
    rows: &[(u64, &Metrics)],
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let col =
        |f: &dyn Fn(&Metrics) -> f64| -> Vec<f64> { rows.iter().map(|(_, m)| f(m)).collect() };
    let flag =
        |f: &dyn Fn(&Metrics) -> bool| -> Vec<bool> { rows.iter().map(|(_, m)| f(m)).collect() };
    d.set_item("run", rows.iter().map(|(i, _)| *i).collect::<Vec<_>>())?;
    if vision {
        d.set_item("touchdown_x", col(&|m| m.touchdown[0]))?;
        d.set_item("touchdown_y", col(&|m| m.touchdown[1]))?;
        d.set_item("touchdown_error_m", col(&|m| m.final_position_error_m))?;
        d.set_item("touchdown_speed", col(&|m| m.touchdown_speed_m_s))?;
        d.set_item("time", col(&|m| m.touchdown_t_s))?;
        d.set_item("hover_std_x", col(&|m| m.hover_std_m[0]))?;
        d.set_item("hover_std_y", col(&|m| m.hover_std_m[1]))?;
        d.set_item("hover_std_z", col(&|m| m.hover_std_m[2]))?;
        d.set_item(
            "touchdown_yaw_error_rad",
            col(&|m| m.touchdown_yaw_error_rad),
        )?;
    } else {
        d.set_item("final_x", col(&|m| m.final_position[0]))?;
        d.set_item("final_y", col(&|m| m.final_position[1]))?;
        d.set_item("final_z", col(&|m| m.final_position[2]))?;
        d.set_item("final_position_error_m", col(&|m| m.final_position_error_m))?;
        d.set_item("final_attitude_rad", col(&|m| m.final_attitude_rad))?;
        d.set_item("max_tilt_rad", col(&|m| m.max_tilt_rad))?;
        d.set_item("max_horizontal_error_m", col(&|m| m.max_horizontal_error_m))?;
    }
    d.set_item("success", flag(&|m| m.success))?;
    d.set_item("completed", flag(&|m| m.completed))?;
    if vision {
        d.set_item("seed", rows.iter().map(|(_, m)| m.seed).collect::<Vec<_>>())?;
    }
    d.set_item(
        "reason",
        rows.iter()
            .map(|(_, m)| m.reason.as_str())
            .collect::<Vec<_>>(),
    )?;
    Ok(d)
}

/// The rows of runs `[first, first + n)` of a campaign of `name` seeded `seed` that could not
/// run (their chunk's worker failed): NaN metrics, `completed` false, `reason` given; the same
/// columns (and, for vision scenarios, the same per-run seeds) as a job's.
#[pyfunction]
#[pyo3(signature = (name, first, n, seed, reason))]
pub fn _failed_runs<'py>(
    py: Python<'py>,
    name: &str,
    first: &Bound<'py, PyAny>,
    n: &Bound<'py, PyAny>,
    seed: &Bound<'py, PyAny>,
    reason: &str,
) -> PyResult<Bound<'py, PyDict>> {
    let Some(scenario) = ScenarioName::parse(name) else {
        return Err(ParameterError::new_err(format!(
            "unknown scenario {name:?}; valid: {ALL_NAMES}"
        )));
    };
    let first = bounded_int("first", first, 0, i128::from(u64::MAX))? as u64;
    let n = bounded_int("n", n, 0, MAX_RUNS as i128)? as u64;
    let seed = bounded_int("seed", seed, 0, i128::from(u64::MAX))? as u64;
    let vision = scenario.vision().is_some();
    let ms: Vec<(u64, Metrics)> = (first..first.saturating_add(n))
        .map(|i| {
            let s = if vision {
                vision_run_seed(seed, i)
            } else {
                seed
            };
            (i, Metrics::failed(s, reason.to_owned()))
        })
        .collect();
    let rows: Vec<(u64, &Metrics)> = ms.iter().map(|(i, m)| (*i, m)).collect();
    rows_dict(py, vision, &rows)
}

/// Checks a scenario, its configuration and its overrides as a campaign would parse them
/// (raising `ParameterError` naming the problem); returns whether it is a vision scenario.
#[pyfunction]
#[pyo3(signature = (name, config=None, **overrides))]
pub fn _check_scenario(
    name: &str,
    config: Option<&Bound<'_, PyAny>>,
    overrides: Option<&Bound<'_, PyDict>>,
) -> PyResult<bool> {
    if overrides.is_some_and(|p| p.contains("seed").unwrap_or(false)) {
        return Err(ParameterError::new_err(
            "pass seed as the campaign's own argument, not as an override",
        ));
    }
    Ok(matches!(
        parse_any(name, config, overrides)?,
        AnySpec::Vision(_)
    ))
}

/// The scenario names `run_scenario` accepts.
pub fn scenario_names() -> Vec<&'static str> {
    ScenarioName::ALL.iter().map(|s| s.as_str()).collect()
}
