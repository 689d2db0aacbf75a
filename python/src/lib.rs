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

/// `ites replay [--resimulate] FILE`: re-runs a recording and compares every output bit for
/// bit. Returns a dict: `identical`, `steps`, `updates`, `episodes`, `final_digest`,
/// `truncated` (why, or None) and `difference` (a dict `at`, `step`, `field`, `recorded`,
/// `replayed`, or None). A file that cannot be replayed raises RecordingError.
#[pyfunction]
#[pyo3(signature = (path, resimulate = false))]
fn replay<'py>(
    py: Python<'py>,
    path: std::path::PathBuf,
    resimulate: bool,
) -> PyResult<Bound<'py, pyo3::types::PyDict>> {
    let r = py
        .detach(|| {
            let rec = ites_record::read_file(&path)?;
            if resimulate { ites_record::resimulate(&rec) } else { ites_record::replay(&rec) }
        })
        .map_err(errors::record_err)?;
    let d = pyo3::types::PyDict::new(py);
    d.set_item("identical", r.difference.is_none())?;
    d.set_item("steps", r.steps)?;
    d.set_item("updates", r.updates)?;
    d.set_item("episodes", r.episodes)?;
    d.set_item("final_digest", r.final_digest)?;
    d.set_item("truncated", r.truncated)?;
    match r.difference {
        None => d.set_item("difference", py.None())?,
        Some(x) => {
            let e = pyo3::types::PyDict::new(py);
            e.set_item("at", x.at)?;
            e.set_item("step", x.step)?;
            e.set_item("field", x.field)?;
            e.set_item("recorded", x.recorded)?;
            e.set_item("replayed", x.replayed)?;
            d.set_item("difference", e)?;
        }
    }
    Ok(d)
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
    m.add_function(wrap_pyfunction!(replay, m)?)?;
    m.add_function(wrap_pyfunction!(presets, m)?)?;
    m.add_function(wrap_pyfunction!(default_preset, m)?)?;
    m.add_function(wrap_pyfunction!(default_steps_for, m)?)?;
    config::register(m)?;
    agent::register(m)?;
    env::register(m)?;
    train::register(m)?;
    Ok(())
}
