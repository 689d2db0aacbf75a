//! `ites._ites.Env`: a built-in simulation, driven from Python (the gymnasium classes in
//! `ites/envs.py` wrap it).

use ites::math::Rng;
use ites::sim::registry::{self, Family};
use ites::sim::{Env, ResetMode};
use numpy::{PyArray1, PyArray3, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::arrays::{input, output, slice, slice_mut, to_array};
use crate::config::PyTask;
use crate::errors::AgentResult;

/// A built-in environment (`Env` is `Send + Sync`, as a `pyclass` field must be; Python
/// reaches it only through PyO3's borrow checking, `&mut` for every call that changes it).
type SharedEnv = Box<dyn Env>;

pub fn family_name(f: Family) -> &'static str {
    match f {
        Family::SafetyGym => "safety-gym",
        Family::AntMaze => "antmaze",
        Family::Pusher => "pusher",
        Family::HazardReach => "hazard-reach",
    }
}

/// A built-in environment. `stream` names the random stream its resets draw from after
/// `seed(s)` (`ites.train`'s loop uses `train.reset` for training episodes and `eval.reset`
/// for evaluation episodes, each seeded with the run's seed).
#[pyclass(name = "Env", module = "ites._ites")]
pub struct PyEnv {
    env: SharedEnv,
    rng: Rng,
    stream: String,
    seeded: bool,
}

#[pymethods]
impl PyEnv {
    #[new]
    #[pyo3(signature = (name, stream = "train.reset"))]
    fn new(name: &str, stream: &str) -> PyResult<PyEnv> {
        let env = registry::make(name).py()?;
        Ok(PyEnv { env, rng: Rng::stream(0, stream), stream: stream.to_string(), seeded: false })
    }

    /// Restarts the reset stream from `seed`.
    fn seed(&mut self, seed: u64) {
        self.rng = Rng::stream(seed, &self.stream);
        self.seeded = true;
    }

    /// Whether `seed` was called.
    #[getter]
    fn seeded(&self) -> bool {
        self.seeded
    }

    /// Starts an episode: the training distribution, or evaluation task `eval_task`
    /// (modulo `eval_tasks`; the training distribution where there is no task list).
    #[pyo3(signature = (eval_task = None))]
    fn reset(&mut self, eval_task: Option<usize>) {
        let mode = match eval_task {
            None => ResetMode::Train,
            Some(k) => ResetMode::Eval(k),
        };
        self.env.reset(&mut self.rng, mode);
    }

    /// Applies one agent step (a float32 array, not copied); returns
    /// `(reward, cost, terminated, truncated, goal_met, success, action_clipped)`.
    fn step(&mut self, action: &Bound<'_, PyAny>) -> PyResult<(f32, f32, bool, bool, bool, bool, bool)> {
        let a = input(action, "action")?;
        let s = self.env.step(slice(&a)).py()?;
        Ok((s.reward, s.cost, s.terminated, s.truncated, s.goal_met, s.success, s.action_clipped))
    }

    /// A copy of the observation (or written into `out`, a float32 array of obs_dim).
    #[pyo3(signature = (out = None))]
    fn observation<'py>(
        &self,
        py: Python<'py>,
        out: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        copy_out(py, self.env.observation(), out, "out")
    }

    /// A copy of the achieved goal (or written into `out`).
    #[pyo3(signature = (out = None))]
    fn achieved_goal<'py>(
        &self,
        py: Python<'py>,
        out: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        copy_out(py, self.env.achieved_goal(), out, "out")
    }

    /// A copy of the desired goal (or written into `out`).
    #[pyo3(signature = (out = None))]
    fn desired_goal<'py>(
        &self,
        py: Python<'py>,
        out: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        copy_out(py, self.env.desired_goal(), out, "out")
    }

    /// A top-down picture of the scene, `(height, width, 3)` uint8.
    #[pyo3(signature = (width = 400))]
    fn render<'py>(&self, py: Python<'py>, width: usize) -> PyResult<Bound<'py, PyArray3<u8>>> {
        let img = ites::sim::render::render(&self.env.scene(), &[], width.max(16));
        let (w, h) = (img.width(), img.height());
        let flat = PyArray1::from_slice(py, img.data());
        flat.reshape([h, w, 3])
    }

    /// The task the agent sees (as `ites train` builds it).
    fn task(&self) -> PyTask {
        PyTask::from_task(&ites::train::task_from_spec(self.env.spec()))
    }

    /// The spec: sizes, bounds, horizon, cost limit.
    fn spec<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = self.env.spec();
        let d = PyDict::new(py);
        d.set_item("name", &s.name)?;
        d.set_item("obs_dim", s.obs_dim)?;
        d.set_item("goal_dim", s.goal_dim)?;
        d.set_item("action_dim", s.action_dim)?;
        d.set_item("action_low", to_array(py, &s.action_low))?;
        d.set_item("action_high", to_array(py, &s.action_high))?;
        d.set_item("max_episode_steps", s.max_episode_steps)?;
        d.set_item("cost_limit", s.cost_limit)?;
        d.set_item("goal_in_obs", s.goal_in_obs.clone())?;
        d.set_item("controller_sees_xy", s.controller_sees_xy)?;
        d.set_item("subgoal_scale", to_array(py, &s.subgoal_scale))?;
        d.set_item("eval_tasks", self.env.eval_tasks())?;
        d.set_item("description", registry::description(&s.name).unwrap_or(""))?;
        d.set_item("family", registry::family(&s.name).map(family_name).unwrap_or(""))?;
        Ok(d)
    }
}

fn copy_out<'py>(
    py: Python<'py>,
    v: &[f32],
    out: Option<&Bound<'py, PyAny>>,
    what: &str,
) -> PyResult<Bound<'py, PyAny>> {
    match out {
        None => Ok(to_array(py, v).into_any()),
        Some(o) => {
            let mut a = output(o, what)?;
            let s = slice_mut(&mut a);
            if s.len() != v.len() {
                return Err(pyo3::exceptions::PyValueError::new_err(format!(
                    "{what} has length {}, expected {}",
                    s.len(),
                    v.len()
                )));
            }
            s.copy_from_slice(v);
            drop(a);
            Ok(o.clone())
        }
    }
}

/// The built-in environments: name, description, family and sizes.
#[pyfunction]
fn envs<'py>(py: Python<'py>) -> PyResult<Vec<Bound<'py, PyDict>>> {
    let mut out = Vec::new();
    for &name in registry::names() {
        let env = PyEnv::new(name, "train.reset")?;
        out.push(env.spec(py)?);
    }
    Ok(out)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyEnv>()?;
    m.add_function(wrap_pyfunction!(envs, m)?)?;
    Ok(())
}
