//! `ites.Task` and `ites.Config`.

use ites::ites::{Algo, Config, Preset, Task};
use ites::sim::registry;
use ites::train::{default_preset_for_env, default_steps, task_from_spec};
use pyo3::exceptions::{PyKeyError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString};

use crate::errors::AgentResult;

pub fn parse_algo(s: &str) -> PyResult<Algo> {
    Algo::parse(s).ok_or_else(|| {
        let names: Vec<_> = Algo::ALL.iter().map(|a| a.name()).collect();
        PyValueError::new_err(format!("unknown algorithm `{s}` (one of {})", names.join(", ")))
    })
}

pub fn parse_preset(s: &str) -> PyResult<Preset> {
    Preset::parse(s).ok_or_else(|| {
        let names: Vec<_> = Preset::ALL.iter().map(|p| p.name()).collect();
        PyValueError::new_err(format!("unknown preset `{s}` (one of {})", names.join(", ")))
    })
}

/// The task of a built-in environment.
pub fn env_task(name: &str) -> PyResult<Task> {
    let env = registry::make(name).py()?;
    Ok(task_from_spec(env.spec()))
}

/// The task as the agent sees it: sizes, bounds, horizon and cost limit.
#[pyclass(name = "Task", module = "ites", eq, from_py_object)]
#[derive(Clone, PartialEq)]
pub struct PyTask {
    #[pyo3(get, set)]
    pub obs_dim: usize,
    #[pyo3(get, set)]
    pub goal_dim: usize,
    #[pyo3(get, set)]
    pub action_dim: usize,
    /// Symmetric action bound per dimension (|a_i| <= action_scale[i]).
    #[pyo3(get, set)]
    pub action_scale: Vec<f32>,
    /// Observation indices of the achieved goal.
    #[pyo3(get, set)]
    pub goal_in_obs: Vec<usize>,
    /// Whether the controller sees its achieved-goal coordinates.
    #[pyo3(get, set)]
    pub controller_sees_xy: bool,
    /// Relative subgoal range per goal dimension.
    #[pyo3(get, set)]
    pub subgoal_scale: Vec<f32>,
    /// Agent steps per episode.
    #[pyo3(get, set)]
    pub episode_len: usize,
    /// The episode cost limit d.
    #[pyo3(get, set)]
    pub cost_limit: f32,
}

impl PyTask {
    pub fn from_task(t: &Task) -> PyTask {
        PyTask {
            obs_dim: t.obs_dim,
            goal_dim: t.goal_dim,
            action_dim: t.action_dim,
            action_scale: t.action_scale.clone(),
            goal_in_obs: t.goal_in_obs.clone(),
            controller_sees_xy: t.controller_sees_xy,
            subgoal_scale: t.subgoal_scale.clone(),
            episode_len: t.episode_len,
            cost_limit: t.cost_limit,
        }
    }

    pub fn to_task(&self) -> Task {
        Task {
            obs_dim: self.obs_dim,
            goal_dim: self.goal_dim,
            action_dim: self.action_dim,
            action_scale: self.action_scale.clone(),
            goal_in_obs: self.goal_in_obs.clone(),
            controller_sees_xy: self.controller_sees_xy,
            subgoal_scale: self.subgoal_scale.clone(),
            episode_len: self.episode_len,
            cost_limit: self.cost_limit,
        }
    }
}

#[pymethods]
impl PyTask {
    #[new]
    #[pyo3(signature = (*, obs_dim, goal_dim, action_dim, action_scale, goal_in_obs, subgoal_scale,
                        episode_len, cost_limit, controller_sees_xy = true))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        obs_dim: usize,
        goal_dim: usize,
        action_dim: usize,
        action_scale: Vec<f32>,
        goal_in_obs: Vec<usize>,
        subgoal_scale: Vec<f32>,
        episode_len: usize,
        cost_limit: f32,
        controller_sees_xy: bool,
    ) -> PyTask {
        PyTask {
            obs_dim,
            goal_dim,
            action_dim,
            action_scale,
            goal_in_obs,
            controller_sees_xy,
            subgoal_scale,
            episode_len,
            cost_limit,
        }
    }

    /// The task of the built-in environment `name` (as `ites train` builds it).
    #[staticmethod]
    fn from_env(name: &str) -> PyResult<PyTask> {
        Ok(PyTask::from_task(&env_task(name)?))
    }

    fn __repr__(&self) -> String {
        format!(
            "Task(obs_dim={}, goal_dim={}, action_dim={}, action_scale={:?}, goal_in_obs={:?}, \
             subgoal_scale={:?}, episode_len={}, cost_limit={}, controller_sees_xy={})",
            self.obs_dim,
            self.goal_dim,
            self.action_dim,
            self.action_scale,
            self.goal_in_obs,
            self.subgoal_scale,
            self.episode_len,
            self.cost_limit,
            if self.controller_sees_xy { "True" } else { "False" }
        )
    }
}

/// The agent's whole configuration: a preset, then fields set by name.
#[pyclass(name = "Config", module = "ites", from_py_object)]
#[derive(Clone)]
pub struct PyConfig {
    pub inner: Config,
}

/// A Python value as the text [`Config::set`] parses.
fn value_text(v: &Bound<'_, PyAny>) -> PyResult<String> {
    if v.is_instance_of::<PyBool>() {
        return Err(PyTypeError::new_err("a configuration value is a number, not a bool"));
    }
    if v.is_instance_of::<PyInt>() {
        return Ok(v.str()?.to_string());
    }
    if v.is_instance_of::<PyFloat>() {
        // repr is the shortest decimal that reads back to the same double.
        return Ok(v.repr()?.to_string());
    }
    if let Ok(s) = v.cast::<PyString>() {
        return Ok(s.to_string());
    }
    // numpy scalars and other number-likes.
    if v.hasattr("__index__")? {
        let i = PyModule::import(v.py(), "operator")?.getattr("index")?.call1((v,))?;
        return Ok(i.str()?.to_string());
    }
    if v.hasattr("__float__")? {
        let f: f64 = v.extract()?;
        return Ok(PyFloat::new(v.py(), f).repr()?.to_string());
    }
    let ty = v.get_type().name().map(|n| n.to_string()).unwrap_or_else(|_| "?".into());
    Err(PyTypeError::new_err(format!("a configuration value must be an int, a float or a str, got {ty}")))
}

/// Whether the field's text value is a comma-separated list, and whether of reals.
fn list_key(key: &str) -> Option<bool> {
    let last = key.rsplit('.').next().unwrap_or(key);
    match last {
        "action_scale" | "subgoal_scale" | "layer_decay" => Some(true),
        "goal_in_obs" | "hidden" => Some(false),
        _ => None,
    }
}

/// A text value of [`Config::to_text`] as a Python object.
fn text_value<'py>(py: Python<'py>, key: &str, v: &str) -> PyResult<Bound<'py, PyAny>> {
    let real = list_key(key) == Some(true);
    let scalar = |s: &str| -> PyResult<Bound<'py, PyAny>> {
        if !real && let Ok(i) = s.parse::<i64>() {
            return Ok(i.into_pyobject(py)?.into_any());
        }
        if let Ok(f) = s.parse::<f64>() {
            return Ok(PyFloat::new(py, f).into_any());
        }
        match s {
            "true" => Ok(PyBool::new(py, true).to_owned().into_any()),
            "false" => Ok(PyBool::new(py, false).to_owned().into_any()),
            _ => Ok(PyString::new(py, s).into_any()),
        }
    };
    if list_key(key).is_some() {
        let items: Vec<Bound<'py, PyAny>> = if v.is_empty() {
            Vec::new()
        } else {
            v.split(',').map(|s| scalar(s.trim())).collect::<PyResult<_>>()?
        };
        Ok(PyList::new(py, items)?.into_any())
    } else {
        scalar(v)
    }
}

/// `(key, value)` pairs of the canonical text.
fn text_pairs(text: &str) -> impl Iterator<Item = (&str, &str)> {
    text.lines().filter(|l| !l.trim().is_empty() && !l.starts_with('#')).filter_map(|l| {
        let (k, v) = l.split_once('=')?;
        Some((k.trim(), v.trim()))
    })
}

fn task_arg(task: &Bound<'_, PyAny>) -> PyResult<Task> {
    if let Ok(t) = task.cast::<PyTask>() {
        return Ok(t.borrow().to_task());
    }
    if let Ok(s) = task.cast::<PyString>() {
        return env_task(&s.to_cow()?);
    }
    Err(PyTypeError::new_err("task must be an ites.Task or the name of a built-in environment"))
}

#[pymethods]
impl PyConfig {
    /// The preset `preset` (antmaze, pusher, safety-gym, safety-gym-small, small, tiny) of
    /// algorithm `algo` for `task` (an `ites.Task` or a built-in environment's name).
    #[staticmethod]
    fn preset(preset: &str, algo: &str, task: &Bound<'_, PyAny>) -> PyResult<PyConfig> {
        let cfg = Config::preset(parse_preset(preset)?, parse_algo(algo)?, task_arg(task)?);
        Ok(PyConfig { inner: cfg })
    }

    /// The configuration `ites train --env ENV --algo ALGO [--preset P] [--steps N]` runs:
    /// the environment's default preset and, unless `reference_schedule`, the schedule
    /// scaled to the step budget (`steps`, default per preset).
    #[staticmethod]
    #[pyo3(signature = (env, algo = "ites", preset = None, steps = None, reference_schedule = false))]
    fn for_env(
        env: &str,
        algo: &str,
        preset: Option<&str>,
        steps: Option<u64>,
        reference_schedule: bool,
    ) -> PyResult<PyConfig> {
        let p = match preset {
            Some(p) => parse_preset(p)?,
            None => default_preset_for_env(env),
        };
        let mut cfg = Config::preset(p, parse_algo(algo)?, env_task(env)?);
        if !reference_schedule {
            cfg.scale_schedule_to(steps.unwrap_or(default_steps(p)));
        }
        Ok(PyConfig { inner: cfg })
    }

    /// A configuration from its canonical text (`to_text`); every field is checked.
    #[staticmethod]
    fn from_text(text: &str) -> PyResult<PyConfig> {
        Ok(PyConfig { inner: Config::from_text(text).py()? })
    }

    /// The names `set` accepts.
    #[staticmethod]
    fn settable() -> Vec<&'static str> {
        Config::settable().collect()
    }

    /// Sets one numeric field by its dotted name, e.g. `controller.beta_imagination` (as
    /// `ites train --set FIELD=VALUE`). The value is range-checked; an unknown name or a bad
    /// value raises `ites.ConfigError` naming the field and changes nothing. Returns the
    /// configuration, so calls chain.
    fn set<'py>(
        mut slf: PyRefMut<'py, Self>,
        field: &str,
        value: &Bound<'py, PyAny>,
    ) -> PyResult<PyRefMut<'py, Self>> {
        let text = value_text(value)?;
        slf.inner.set(field, &text).py()?;
        Ok(slf)
    }

    /// The value of a field by its dotted name (any field of `to_text`, not only the settable ones).
    fn get<'py>(&self, py: Python<'py>, field: &str) -> PyResult<Bound<'py, PyAny>> {
        let text = self.inner.to_text();
        for (k, v) in text_pairs(&text) {
            if k == field {
                return text_value(py, k, v);
            }
        }
        Err(PyKeyError::new_err(format!("no configuration field `{field}`")))
    }

    /// Every field by its dotted name, in the order of the canonical text.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let text = self.inner.to_text();
        for (k, v) in text_pairs(&text) {
            d.set_item(k, text_value(py, k, v)?)?;
        }
        Ok(d)
    }

    /// The canonical text form (what checkpoints hold).
    fn to_text(&self) -> String {
        self.inner.to_text()
    }

    /// Checks every field (raises `ites.ConfigError` naming the first bad one).
    fn validate(&self) -> PyResult<()> {
        self.inner.validate().py()
    }

    /// Scales the schedule to a run of `steps` agent steps, as `ites train` does.
    fn scale_schedule_to(mut slf: PyRefMut<'_, Self>, steps: u64) -> PyRefMut<'_, Self> {
        slf.inner.scale_schedule_to(steps);
        slf
    }

    fn copy(&self) -> PyConfig {
        self.clone()
    }

    fn __copy__(&self) -> PyConfig {
        self.clone()
    }

    fn __deepcopy__(&self, _memo: &Bound<'_, PyAny>) -> PyConfig {
        self.clone()
    }

    /// Pickles through the canonical text.
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, (String,))> {
        let from_text = slf.get_type().getattr("from_text")?;
        Ok((from_text, (slf.borrow().inner.to_text(),)))
    }

    fn __eq__(&self, other: &Bound<'_, PyAny>) -> bool {
        other.cast::<PyConfig>().is_ok_and(|o| o.borrow().inner == self.inner)
    }

    fn __hash__(&self) -> u64 {
        self.inner.text_hash()
    }

    fn __repr__(&self) -> String {
        let t = &self.inner.task;
        format!(
            "Config(algo='{}', obs_dim={}, goal_dim={}, action_dim={}, episode_len={}, memory_bytes={})",
            self.inner.algo.name(),
            t.obs_dim,
            t.goal_dim,
            t.action_dim,
            t.episode_len,
            self.inner.memory_bytes()
        )
    }

    /// The algorithm's name.
    #[getter]
    fn algo(&self) -> &'static str {
        self.inner.algo.name()
    }

    /// A copy of the task.
    #[getter]
    fn task(&self) -> PyTask {
        PyTask::from_task(&self.inner.task)
    }

    /// Heap bytes an agent of this configuration holds.
    #[getter]
    fn memory_bytes(&self) -> usize {
        self.inner.memory_bytes()
    }

    /// FNV-1a hash of the canonical text (equal configurations hash equal).
    #[getter]
    fn text_hash(&self) -> u64 {
        self.inner.text_hash()
    }
}

/// Registers the classes.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyTask>()?;
    m.add_class::<PyConfig>()?;
    Ok(())
}
