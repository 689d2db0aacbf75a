//! Field-by-field validation helpers: each check names the field and the allowed range.

use core::fmt::Display;

/// An invalid configuration field and what is wrong with it.
#[derive(Clone, Debug, PartialEq)]
pub struct FieldError {
    /// The field's full name (for example `manager.td3.gamma`).
    pub field: &'static str,
    pub message: String,
}

impl Display for FieldError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{}: {}", self.field, self.message)
    }
}

pub type Checked = Result<(), FieldError>;

/// An error for `field`.
pub fn fail(field: &'static str, message: String) -> Checked {
    Err(FieldError { field, message })
}

/// `lo ≤ v ≤ hi`.
pub fn count(field: &'static str, v: usize, lo: usize, hi: usize) -> Checked {
    if v < lo || v > hi { fail(field, format!("{v} is outside [{lo}, {hi}]")) } else { Ok(()) }
}

/// `got == want` entries.
pub fn entries(field: &'static str, got: usize, want: usize) -> Checked {
    if got != want { fail(field, format!("has {got} entries, expected {want}")) } else { Ok(()) }
}

/// Finite.
pub fn finite<T: Copy + Into<f64> + Display>(field: &'static str, v: T) -> Checked {
    if v.into().is_finite() { Ok(()) } else { fail(field, format!("{v} is not finite")) }
}

/// Finite and in `(0, hi]`.
pub fn positive<T: Copy + Into<f64> + Display>(field: &'static str, v: T, hi: f64) -> Checked {
    let x = v.into();
    if x.is_finite() && x > 0.0 && x <= hi {
        Ok(())
    } else {
        fail(field, format!("{v} is outside (0, {hi}]"))
    }
}

/// Finite and in `[0, hi]`.
pub fn non_negative<T: Copy + Into<f64> + Display>(field: &'static str, v: T, hi: f64) -> Checked {
    let x = v.into();
    if x.is_finite() && (0.0..=hi).contains(&x) {
        Ok(())
    } else {
        fail(field, format!("{v} is outside [0, {hi}]"))
    }
}

/// Hidden widths: 1 to 16 layers of 1 to 8192 units.
pub fn hidden(field: &'static str, h: &[usize]) -> Checked {
    if h.is_empty() || h.len() > 16 {
        return fail(field, format!("has {} layers, expected 1 to 16", h.len()));
    }
    for &w in h {
        count(field, w, 1, 8192)?;
    }
    Ok(())
}
