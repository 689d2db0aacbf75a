//! `ites._ites`: the native module of the `ites` Python package (PyO3, abi3 for CPython 3.10
//! and later). The Python package (`python/ites/`) re-exports it and adds the gymnasium
//! environments, `ites.train`'s result and the sweeps.

mod agent;
mod arrays;
mod config;
mod env;
mod errors;
mod train;

use ites::ites::config::{ALGOS, PRESETS};
use ites::train::{default_preset_for_env, default_steps};
use pyo3::prelude::*;

/// The algorithm variants: `(name, description)`.
#[pyfunction]
fn algos() -> Vec<(&'static str, &'static str)> {
    ALGOS.iter().map(|a| (a.name, a.description)).collect()
}

/// The preset names.
#[pyfunction]
fn presets() -> Vec<&'static str> {
    PRESETS.iter().map(|p| p.name).collect()
}

/// The preset `ites train` uses on `env` when none is given.
#[pyfunction]
fn default_preset(env: &str) -> &'static str {
    default_preset_for_env(env).name()
}

/// The step budget `ites train` uses with `preset` when none is given.
#[pyfunction]
fn default_steps_for(preset: &str) -> PyResult<u64> {
    Ok(default_steps(config::parse_preset(preset)?))
}

#[pymodule]
fn _ites(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("KERNEL_VERSION", ites::ites::checkpoint::KERNEL_VERSION)?;
    m.add_function(wrap_pyfunction!(algos, m)?)?;
    m.add_function(wrap_pyfunction!(presets, m)?)?;
    m.add_function(wrap_pyfunction!(default_preset, m)?)?;
    m.add_function(wrap_pyfunction!(default_steps_for, m)?)?;
    config::register(m)?;
    agent::register(m)?;
    env::register(m)?;
    train::register(m)?;
    Ok(())
}
