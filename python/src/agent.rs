//! `ites.Agent` and `ites.UpdateReport`.

use std::fs::File;
use std::io::BufWriter;
use std::path::PathBuf;

use ites::ites::checkpoint;
use ites::ites::{ActInfo, Agent, Mode, Transition, UpdateReport};
use numpy::{PyArray1, PyArrayMethods};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};

use crate::arrays::{input, output, slice, slice_mut, to_array};
use crate::config::PyConfig;
use crate::errors::{AgentResult, raise, record_err};
use ites_record::{Recorder, Session};

/// What one `update` or `update_slice` did.
#[pyclass(name = "UpdateReport", module = "ites", frozen)]
pub struct PyUpdateReport {
    r: UpdateReport,
}

macro_rules! report_getters {
    ($($name:ident: $ty:ty),* $(,)?) => {
        #[pymethods]
        impl PyUpdateReport {
            $(
                #[getter]
                fn $name(&self) -> $ty {
                    self.r.$name
                }
            )*

            /// Every field as a dict.
            fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
                let d = PyDict::new(py);
                $( d.set_item(stringify!($name), self.r.$name)?; )*
                Ok(d)
            }

            fn __repr__(&self) -> String {
                let mut s = String::from("UpdateReport(");
                let mut first = true;
                $(
                    if !first { s.push_str(", "); }
                    first = false;
                    s.push_str(&format!("{}={:?}", stringify!($name), self.r.$name));
                )*
                let _ = first;
                s.push(')');
                s.replace("=true", "=True").replace("=false", "=False")
            }
        }
    };
}

report_getters! {
    warm_up: bool,
    pretrain_rounds: u32,
    cost_model_iterations: u32,
    cost_model_loss: f32,
    world_model_trained: bool,
    world_model_epochs: u32,
    world_model_holdout_mse: f32,
    controller_iterations: u32,
    controller_critic_loss: f32,
    controller_actor_loss: f32,
    imagined_safety: f32,
    manager_iterations: u32,
    manager_critic_loss: f32,
    manager_actor_loss: f32,
    adjacency_trained: bool,
    adjacency_loss: f32,
    lambda: f64,
    eval_due: bool,
    ran: bool,
    finished: bool,
    units: u64,
    units_left: u64,
    total_steps: u64,
    episodes: u64,
}

/// The ITES agent (or one of its variants, as configured). Everything is allocated when it
/// is created; `act`, `step` and `update` allocate nothing in the kernel.
#[pyclass(name = "Agent", module = "ites")]
pub struct PyAgent {
    pub inner: Agent,
    info: ActInfo,
    /// The open recording (`Agent.record`) and its path.
    recording: Option<(Session<BufWriter<File>>, PathBuf)>,
    /// Made by `Agent(config, seed)` and given no call yet: a recording of it needs no start
    /// checkpoint.
    fresh: bool,
}

impl PyAgent {
    pub fn wrap(inner: Agent, fresh: bool) -> PyAgent {
        PyAgent { inner, info: ActInfo { new_subgoal: false, warm_up: false }, recording: None, fresh }
    }

    fn recording_check(&self) -> PyResult<()> {
        match &self.recording {
            Some((s, path)) if s.error().is_some() => Err(raise(
                "RecordingError",
                format!("recording {}: {}", path.display(), s.error().unwrap_or_default()),
                |_| Ok(()),
            )),
            _ => Ok(()),
        }
    }
}

impl Drop for PyAgent {
    fn drop(&mut self) {
        // An open recording is finished (its last episode ended, the summary written).
        if let Some((s, _)) = self.recording.take() {
            let _ = s.finish(&self.inner);
        }
    }
}

fn parse_mode(mode: &str) -> PyResult<Mode> {
    match mode {
        "train" => Ok(Mode::Train),
        "eval" => Ok(Mode::Eval),
        _ => Err(PyValueError::new_err(format!("mode must be 'train' or 'eval', got '{mode}'"))),
    }
}

/// The bytes of a checkpoint or policy: `bytes`/`bytearray`/`memoryview`, or a path.
fn file_bytes(source: &Bound<'_, PyAny>) -> PyResult<Vec<u8>> {
    if let Ok(b) = source.cast::<PyBytes>() {
        return Ok(b.as_bytes().to_vec());
    }
    if let Ok(p) = source.extract::<PathBuf>() {
        return checkpoint::read(&p).py();
    }
    if let Ok(v) = source.extract::<Vec<u8>>() {
        return Ok(v);
    }
    Err(PyTypeError::new_err("expected the bytes of a checkpoint or policy file, or a path"))
}

/// Writes `bytes` to `path` (atomically) or returns them.
fn bytes_or_file(py: Python<'_>, bytes: Vec<u8>, path: Option<PathBuf>) -> PyResult<Option<Py<PyBytes>>> {
    match path {
        Some(p) => {
            checkpoint::save(&p, &bytes).py()?;
            Ok(None)
        }
        None => Ok(Some(PyBytes::new(py, &bytes).unbind())),
    }
}

#[pymethods]
impl PyAgent {
    /// Creates the agent: validates the configuration and allocates everything.
    #[new]
    #[pyo3(signature = (config, seed = 0))]
    fn new(config: PyRef<'_, PyConfig>, seed: u64) -> PyResult<PyAgent> {
        let agent = Agent::new(&config.inner, seed).py()?;
        Ok(PyAgent::wrap(agent, true))
    }

    /// Starts an episode from the first observation; `mode` is 'train' (explores, learns)
    /// or 'eval' (deterministic policies, nothing stored).
    #[pyo3(signature = (obs, achieved_goal, goal, mode = "train"))]
    fn begin_episode(
        &mut self,
        obs: &Bound<'_, PyAny>,
        achieved_goal: &Bound<'_, PyAny>,
        goal: &Bound<'_, PyAny>,
        mode: &str,
    ) -> PyResult<()> {
        let mode = parse_mode(mode)?;
        let (o, ag, g) = (input(obs, "obs")?, input(achieved_goal, "achieved_goal")?, input(goal, "goal")?);
        self.inner.begin_episode(slice(&o), slice(&ag), slice(&g), mode).py()?;
        self.fresh = false;
        if let Some((s, _)) = &mut self.recording {
            s.begin(&self.inner);
        }
        Ok(())
    }

    /// Chooses the action for the current state. With `out` (a float32 array of length
    /// action_dim) the action is written into it and `out` is returned; otherwise a new
    /// array is returned.
    #[pyo3(signature = (obs, achieved_goal, goal, out = None))]
    fn act<'py>(
        &mut self,
        py: Python<'py>,
        obs: &Bound<'py, PyAny>,
        achieved_goal: &Bound<'py, PyAny>,
        goal: &Bound<'py, PyAny>,
        out: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (o, ag, g) = (input(obs, "obs")?, input(achieved_goal, "achieved_goal")?, input(goal, "goal")?);
        match out {
            Some(out) => {
                let mut a = output(out, "out")?;
                self.info = self.inner.act(slice(&o), slice(&ag), slice(&g), slice_mut(&mut a)).py()?;
                drop(a);
                self.fresh = false;
                Ok(out.clone())
            }
            None => {
                let n = self.inner.config().task.action_dim;
                let arr = PyArray1::<f32>::zeros(py, n, false);
                {
                    let mut a = arr.readwrite();
                    self.info = self.inner.act(slice(&o), slice(&ag), slice(&g), slice_mut(&mut a)).py()?;
                }
                self.fresh = false;
                Ok(arr.into_any())
            }
        }
    }

    /// Hands the outcome of the environment step to the agent (`done`: terminated or truncated).
    fn step(
        &mut self,
        reward: f32,
        cost: f32,
        next_obs: &Bound<'_, PyAny>,
        next_achieved_goal: &Bound<'_, PyAny>,
        done: bool,
    ) -> PyResult<()> {
        let (o, ag) = (input(next_obs, "next_obs")?, input(next_achieved_goal, "next_achieved_goal")?);
        let tr = Transition { reward, cost, next_obs: slice(&o), next_achieved_goal: slice(&ag), done };
        self.inner.step(&tr).py()?;
        if let Some((s, _)) = &mut self.recording {
            s.step(&self.inner);
        }
        Ok(())
    }

    /// Runs the training due at the end of a training episode (releases the GIL meanwhile).
    /// At any other time it does nothing and says so (`ran` is False).
    fn update(&mut self, py: Python<'_>) -> PyResult<PyUpdateReport> {
        let agent = &mut self.inner;
        let r = py.detach(|| agent.update()).py()?;
        self.fresh = false;
        if let Some((s, _)) = &mut self.recording {
            s.update(&self.inner);
        }
        Ok(PyUpdateReport { r })
    }

    /// Works on the due training for at most `max_units` units (releases the GIL); the
    /// result of all slices is the bits of one `update`.
    fn update_slice(&mut self, py: Python<'_>, max_units: u64) -> PyResult<PyUpdateReport> {
        let agent = &mut self.inner;
        let r = py.detach(|| agent.update_slice(max_units)).py()?;
        self.fresh = false;
        if let Some((s, _)) = &mut self.recording {
            s.update(&self.inner);
        }
        Ok(PyUpdateReport { r })
    }

    /// Records everything this agent is given and produces from now on into the MCAP file
    /// `path` (docs/recording.md; `ites replay FILE` re-runs it bit for bit). `env` and
    /// `env_version` name the environment the host runs. A new agent is replayed from its
    /// configuration and seed; any other from its checkpoint, embedded in the file. An episode
    /// ends in the file when the next one begins, at `end_episode(success)`, or when the
    /// recording closes (`close_recording`, or the agent is deleted). Not while an `act` waits
    /// for its `step` or a sliced update is unfinished (StateError); a policy agent cannot be
    /// recorded. Write failures raise RecordingError; the agent is never affected.
    #[pyo3(signature = (path, env = "python", env_version = ""))]
    fn record(&mut self, path: PathBuf, env: &str, env_version: &str) -> PyResult<()> {
        let state = |m: &str| raise("StateError", m.to_string(), |_| Ok(()));
        if self.recording.is_some() {
            return Err(state("a recording is already open on this agent"));
        }
        let start = if self.fresh {
            None
        } else {
            if self.inner.is_policy() {
                return Err(state("a policy agent cannot be recorded (replay starts from a checkpoint)"));
            }
            if self.inner.awaiting_step() {
                return Err(state("an act is waiting for its step: start recording after the step"));
            }
            if let Some(stage) = self.inner.update_stage() {
                return Err(state(&format!("a sliced update is unfinished (at {stage}): finish it first")));
            }
            Some(self.inner.save_checkpoint(&[]).py()?)
        };
        let rec = Recorder::create_from(&path, &mut self.inner, env, env_version, start.as_deref())
            .map_err(record_err)?;
        self.recording = Some((Session::new(rec, self.inner.in_episode()), path));
        Ok(())
    }

    /// Ends the recorded episode now with the host's `success` (for viewers; replay does not
    /// check it) and writes it; after the episode's last step and, in training, its update.
    fn end_episode(&mut self, success: bool) -> PyResult<()> {
        match &mut self.recording {
            None => Err(raise("StateError", "no recording is open".into(), |_| Ok(()))),
            Some((s, _)) if !s.episode_open() => {
                Err(raise("StateError", "no recorded episode is open".into(), |_| Ok(())))
            }
            Some((s, _)) => {
                let _ = s.end_episode(&self.inner, success);
                self.recording_check()
            }
        }
    }

    /// Finishes the recording (the open episode ended, the summary written) and closes the
    /// file. Raises RecordingError if a write failed at any point. Nothing open: nothing done.
    fn close_recording(&mut self) -> PyResult<()> {
        let Some((s, path)) = self.recording.take() else { return Ok(()) };
        s.finish(&self.inner)
            .map(|_| ())
            .map_err(|e| raise("RecordingError", format!("recording {}: {e}", path.display()), |_| Ok(())))
    }

    /// The path of the open recording, or None.
    #[getter]
    fn recording(&self) -> Option<PathBuf> {
        self.recording.as_ref().map(|(_, p)| p.clone())
    }

    /// The probability that heading for `subgoal` (relative, goal space) from `obs` is unsafe.
    fn safety(&mut self, obs: &Bound<'_, PyAny>, subgoal: &Bound<'_, PyAny>) -> PyResult<f32> {
        let (o, sg) = (input(obs, "obs")?, input(subgoal, "subgoal")?);
        self.inner.safety(slice(&o), slice(&sg)).py()
    }

    /// A digest of every weight and optimiser state (the `digest` of `ites train`'s
    /// summary.json is `f"{agent.digest():016x}"`).
    fn digest(&self) -> u64 {
        self.inner.digest()
    }

    /// The whole agent as checkpoint bytes, or written to `path` (atomically) when given.
    #[pyo3(signature = (path = None))]
    fn save_checkpoint(&self, py: Python<'_>, path: Option<PathBuf>) -> PyResult<Option<Py<PyBytes>>> {
        let bytes = self.inner.save_checkpoint(&[]).py()?;
        bytes_or_file(py, bytes, path)
    }

    /// Loads a checkpoint (bytes or a path) written by an agent of the same configuration;
    /// on an error the agent is unchanged.
    fn load_checkpoint(&mut self, source: &Bound<'_, PyAny>) -> PyResult<()> {
        if self.recording.is_some() {
            return Err(raise(
                "StateError",
                "a recording is open: close it before loading a checkpoint (replay could not follow)".into(),
                |_| Ok(()),
            ));
        }
        let bytes = file_bytes(source)?;
        self.inner.load_checkpoint(&bytes).py()?;
        self.fresh = false;
        Ok(())
    }

    /// A new agent from a checkpoint (bytes or a path); its configuration is the file's.
    #[staticmethod]
    fn from_checkpoint(source: &Bound<'_, PyAny>) -> PyResult<PyAgent> {
        let bytes = file_bytes(source)?;
        Ok(PyAgent::wrap(Agent::from_checkpoint(&bytes).py()?, false))
    }

    /// The policy for deployment (the networks acting and `safety` need), as bytes or
    /// written to `path`.
    #[pyo3(signature = (path = None))]
    fn save_policy(&self, py: Python<'_>, path: Option<PathBuf>) -> PyResult<Option<Py<PyBytes>>> {
        let bytes = self.inner.save_policy().py()?;
        bytes_or_file(py, bytes, path)
    }

    /// An agent from a policy file (bytes or a path): it runs evaluation episodes and
    /// answers `safety`; training is refused.
    #[staticmethod]
    fn from_policy(source: &Bound<'_, PyAny>) -> PyResult<PyAgent> {
        let bytes = file_bytes(source)?;
        Ok(PyAgent::wrap(Agent::from_policy(&bytes).py()?, false))
    }

    /// Pickles through a checkpoint.
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, (Bound<'py, PyBytes>,))> {
        let py = slf.py();
        let this = slf.borrow();
        if this.inner.is_policy() {
            let b = this.inner.save_policy().py()?;
            Ok((slf.get_type().getattr("from_policy")?, (PyBytes::new(py, &b),)))
        } else {
            let b = this.inner.save_checkpoint(&[]).py()?;
            Ok((slf.get_type().getattr("from_checkpoint")?, (PyBytes::new(py, &b),)))
        }
    }

    /// A copy of the configuration.
    #[getter]
    fn config(&self) -> PyConfig {
        PyConfig { inner: self.inner.config().clone() }
    }

    #[getter]
    fn seed(&self) -> u64 {
        self.inner.seed()
    }

    /// The current relative subgoal (a copy; absolute = achieved goal + subgoal).
    #[getter]
    fn subgoal<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        to_array(py, self.inner.subgoal())
    }

    /// Training steps so far.
    #[getter]
    fn total_steps(&self) -> u64 {
        self.inner.total_steps()
    }

    /// Whether the random warm-up is still running.
    #[getter]
    fn in_warm_up(&self) -> bool {
        self.inner.in_warm_up()
    }

    /// λ of the PID Lagrangian (0 when unused).
    #[getter]
    fn lambda_(&self) -> f64 {
        self.inner.lambda()
    }

    /// Whether the agent was made from a policy file.
    #[getter]
    fn is_policy(&self) -> bool {
        self.inner.is_policy()
    }

    /// The part of an unfinished `update_slice` that runs next (None when idle).
    #[getter]
    fn update_stage(&self) -> Option<&'static str> {
        self.inner.update_stage()
    }

    /// What the last `act` did besides writing the action.
    #[getter]
    fn act_info<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("new_subgoal", self.info.new_subgoal)?;
        d.set_item("warm_up", self.info.warm_up)?;
        Ok(d)
    }

    /// Heap bytes the agent holds.
    #[getter]
    fn memory_bytes(&self) -> usize {
        self.inner.config().memory_bytes()
    }

    fn __repr__(&self) -> String {
        format!(
            "Agent(algo='{}', seed={}, total_steps={}, policy={})",
            self.inner.source_config().algo.name(),
            self.inner.seed(),
            self.inner.total_steps(),
            if self.inner.is_policy() { "True" } else { "False" }
        )
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyAgent>()?;
    m.add_class::<PyUpdateReport>()?;
    Ok(())
}
