//! Errors of the agent layer.

/// What went wrong. Every error leaves the agent unchanged.
#[derive(Clone, Debug, PartialEq)]
pub enum Error {
    /// A configuration field is out of its allowed range.
    Config { field: &'static str, message: String },
    /// A slice has the wrong length.
    WrongLength { what: &'static str, expected: usize, got: usize },
    /// A value is NaN or infinite: element `index` of a slice, or a scalar (`None`).
    NonFinite { what: &'static str, index: Option<usize> },
    /// A finite value lies outside its accepted range `[lo, hi]` (see `Config::input_limit`).
    /// (`index`: the element of a slice, `None` for a scalar.)
    OutOfRange { what: &'static str, index: Option<usize>, value: f32, lo: f32, hi: f32 },
    /// The call is not valid in the agent's current state (e.g. `act` before `begin_episode`).
    State(&'static str),
    /// A scalar argument of the call is outside what it accepts (e.g. `update_slice(0)`).
    InvalidArgument { what: &'static str, message: &'static str },
    /// The agent needs `needed` bytes: more than the configured `memory_limit` (`Some`), or
    /// more than the system could give (`None`).
    OutOfMemory { needed: usize, limit: Option<usize> },
    /// A checkpoint or policy file could not be read or written (see the kind).
    Checkpoint { kind: CheckpointErrorKind, message: String },
    /// The caller's buffer holds `got` bytes; `needed` are needed.
    BufferTooSmall { needed: usize, got: usize },
    /// An update produced a non-finite loss or weight (`what`); it was rolled back, and the
    /// agent is as it was before the update (the episode's data stays stored).
    Diverged { what: &'static str },
}

/// What is wrong with a checkpoint or policy file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CheckpointErrorKind {
    /// Not a checkpoint, truncated, a CRC mismatch, or contents that do not fit the layout.
    Corrupt,
    /// Written by another major version of the format.
    Version,
    /// Written by an agent of another configuration than the one asked to load it.
    ConfigMismatch,
    /// A policy where a checkpoint is expected, or the reverse.
    WrongKind,
    /// The file could not be read or written.
    Io,
}

impl core::fmt::Display for Error {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Error::Config { field, message } => write!(f, "config.{field}: {message}"),
            Error::WrongLength { what, expected, got } => {
                write!(f, "{what} has length {got}, expected {expected}")
            }
            Error::NonFinite { what, index: Some(i) } => write!(f, "{what}[{i}] is not finite"),
            Error::NonFinite { what, index: None } => write!(f, "{what} is not finite"),
            Error::OutOfRange { what, index, value, lo, hi } => {
                match index {
                    Some(i) => write!(f, "{what}[{i}]")?,
                    None => write!(f, "{what}")?,
                }
                write!(f, " = {value:e} is outside [{lo:e}, {hi:e}] (config input_limit)")
            }
            Error::State(m) => write!(f, "{m}"),
            Error::InvalidArgument { what, message } => write!(f, "{what}: {message}"),
            Error::OutOfMemory { needed, limit: Some(limit) } => {
                write!(f, "the agent needs {needed} bytes, more than config memory_limit = {limit}")
            }
            Error::OutOfMemory { needed, limit: None } => {
                write!(f, "the agent needs {needed} bytes and the system could not provide them")
            }
            Error::Checkpoint { message, .. } => write!(f, "checkpoint: {message}"),
            Error::Diverged { what } => write!(
                f,
                "the update diverged ({what} not finite) and was rolled back: the agent is as before the update"
            ),
            Error::BufferTooSmall { needed, got } => {
                write!(f, "the buffer holds {got} bytes, {needed} are needed")
            }
        }
    }
}

impl std::error::Error for Error {}

impl From<crate::rl::check::FieldError> for Error {
    fn from(e: crate::rl::check::FieldError) -> Error {
        Error::Config { field: e.field, message: e.message }
    }
}

/// Checks a slice's length and that every value is finite.
pub fn check_input(what: &'static str, v: &[f32], expected: usize) -> Result<(), Error> {
    if v.len() != expected {
        return Err(Error::WrongLength { what, expected, got: v.len() });
    }
    if let Some(index) = v.iter().position(|x| !x.is_finite()) {
        return Err(Error::NonFinite { what, index: Some(index) });
    }
    Ok(())
}

/// [`check_input`], and every value within `±limit`.
pub fn check_bounded(what: &'static str, v: &[f32], expected: usize, limit: f32) -> Result<(), Error> {
    check_input(what, v, expected)?;
    if let Some(index) = v.iter().position(|x| x.abs() > limit) {
        return Err(Error::OutOfRange { what, index: Some(index), value: v[index], lo: -limit, hi: limit });
    }
    Ok(())
}

/// A scalar input: finite and within `[lo, hi]`.
pub fn check_scalar(what: &'static str, v: f32, lo: f32, hi: f32) -> Result<(), Error> {
    if !v.is_finite() {
        return Err(Error::NonFinite { what, index: None });
    }
    if !(lo..=hi).contains(&v) {
        return Err(Error::OutOfRange { what, index: None, value: v, lo, hi });
    }
    Ok(())
}
