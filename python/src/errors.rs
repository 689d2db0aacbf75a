//! Kernel errors as Python exceptions.
//!
//! The exception classes live in `ites/errors.py` (Python), so that each can derive from both
//! `ites.Error` and the built-in class a Python user expects (`ValueError`, `RuntimeError`,
//! `MemoryError`). They are looked up when an error is raised, never on the success path.

use ites::ites::{CheckpointErrorKind, Error};
use ites::sim::SimError;
use ites::train::TrainError;
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;

/// An instance of `ites.errors.<class>` with message `msg`; `attrs` sets its attributes.
pub fn raise(class: &str, msg: String, attrs: impl FnOnce(&Bound<'_, PyAny>) -> PyResult<()>) -> PyErr {
    Python::attach(|py| {
        let make = || -> PyResult<PyErr> {
            let cls = PyModule::import(py, "ites.errors")?.getattr(class)?;
            let e = cls.call1((msg.clone(),))?;
            attrs(&e)?;
            Ok(PyErr::from_value(e))
        };
        make().unwrap_or_else(|e| {
            let err = PyRuntimeError::new_err(msg.clone());
            err.set_cause(py, Some(e));
            err
        })
    })
}

fn checkpoint_kind(k: CheckpointErrorKind) -> &'static str {
    match k {
        CheckpointErrorKind::Corrupt => "corrupt",
        CheckpointErrorKind::Version => "version",
        CheckpointErrorKind::ConfigMismatch => "config_mismatch",
        CheckpointErrorKind::WrongKind => "wrong_kind",
        CheckpointErrorKind::Io => "io",
    }
}

/// A kernel error as the matching `ites.errors` exception.
pub fn agent_err(e: Error) -> PyErr {
    let msg = e.to_string();
    match e {
        Error::Config { field, .. } => raise("ConfigError", msg, |x| x.setattr("field", field)),
        Error::WrongLength { what, .. } | Error::InvalidArgument { what, .. } => {
            raise("InputError", msg, |x| {
                x.setattr("what", what)?;
                x.setattr("index", None::<usize>)
            })
        }
        Error::NonFinite { what, index } | Error::OutOfRange { what, index, .. } => {
            raise("InputError", msg, |x| {
                x.setattr("what", what)?;
                x.setattr("index", index)
            })
        }
        Error::BufferTooSmall { .. } => raise("InputError", msg, |x| {
            x.setattr("what", "buffer")?;
            x.setattr("index", None::<usize>)
        }),
        Error::State(_) => raise("StateError", msg, |_| Ok(())),
        Error::OutOfMemory { needed, limit } => raise("AgentMemoryError", msg, |x| {
            x.setattr("needed", needed)?;
            x.setattr("limit", limit)
        }),
        Error::Checkpoint { kind, .. } => {
            raise("CheckpointError", msg, |x| x.setattr("kind", checkpoint_kind(kind)))
        }
        Error::Diverged { what } => raise("DivergedError", msg, |x| x.setattr("what", what)),
    }
}

/// A recording error: the agent's own errors as theirs, the rest as `RecordingError`.
pub fn record_err(e: ites_record::RecordError) -> PyErr {
    match e {
        ites_record::RecordError::Agent(e) => agent_err(e),
        e => raise("RecordingError", e.to_string(), |_| Ok(())),
    }
}

/// A simulation error as `ites.errors.EnvError`.
pub fn sim_err(e: SimError) -> PyErr {
    raise("EnvError", e.to_string(), |_| Ok(()))
}

/// A training-loop error.
pub fn train_err(e: TrainError) -> PyErr {
    match e {
        TrainError::Sim(e) => sim_err(e),
        TrainError::Agent(e) => agent_err(e),
    }
}

/// `Result<T, kernel Error>` → `PyResult<T>`.
pub trait AgentResult<T> {
    fn py(self) -> PyResult<T>;
}

impl<T> AgentResult<T> for Result<T, Error> {
    fn py(self) -> PyResult<T> {
        self.map_err(agent_err)
    }
}

impl<T> AgentResult<T> for Result<T, SimError> {
    fn py(self) -> PyResult<T> {
        self.map_err(sim_err)
    }
}

impl<T> AgentResult<T> for Result<T, TrainError> {
    fn py(self) -> PyResult<T> {
        self.map_err(train_err)
    }
}
