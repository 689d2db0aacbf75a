//! numpy arrays in and out without copies: 1-D, C-contiguous `float32` arrays are borrowed
//! as slices; anything else is a `TypeError` that says what was given and how to convert it.

use numpy::{
    PyArray1, PyArrayMethods, PyReadonlyArray1, PyReadwriteArray1, PyUntypedArray, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;

const FIX: &str = "numpy.ascontiguousarray(x, dtype=numpy.float32)";

/// Why `obj` is not a 1-D C-contiguous float32 array.
fn not_f32(obj: &Bound<'_, PyAny>, what: &str) -> PyErr {
    if let Ok(a) = obj.cast::<PyUntypedArray>() {
        let dtype = a.dtype();
        let ndim = a.ndim();
        let problem = if ndim != 1 {
            format!("a {ndim}-dimensional array of {dtype}")
        } else {
            format!("an array of dtype {dtype}")
        };
        PyTypeError::new_err(format!(
            "{what} must be a 1-D C-contiguous numpy array of float32, got {problem} (convert with {FIX})"
        ))
    } else {
        let ty = obj.get_type().name().map(|n| n.to_string()).unwrap_or_else(|_| "?".into());
        PyTypeError::new_err(format!(
            "{what} must be a 1-D C-contiguous numpy array of float32, got {ty} (convert with {FIX})"
        ))
    }
}

fn not_contiguous(what: &str) -> PyErr {
    PyTypeError::new_err(format!(
        "{what} must be a C-contiguous float32 array, got a non-contiguous view (copy it with {FIX})"
    ))
}

/// A read-only borrow of `obj` as a float32 vector (no copy).
pub fn input<'py>(obj: &Bound<'py, PyAny>, what: &str) -> PyResult<PyReadonlyArray1<'py, f32>> {
    let a = obj.cast::<PyArray1<f32>>().map_err(|_| not_f32(obj, what))?;
    if !a.is_c_contiguous() {
        return Err(not_contiguous(what));
    }
    a.try_readonly().map_err(|e| PyValueError::new_err(format!("{what}: the array cannot be read now ({e})")))
}

/// A writable borrow of `obj` as a float32 vector (no copy).
pub fn output<'py>(obj: &Bound<'py, PyAny>, what: &str) -> PyResult<PyReadwriteArray1<'py, f32>> {
    let a = obj.cast::<PyArray1<f32>>().map_err(|_| not_f32(obj, what))?;
    if !a.is_c_contiguous() {
        return Err(not_contiguous(what));
    }
    a.try_readwrite().map_err(|e| {
        PyValueError::new_err(format!(
            "{what}: the array cannot be written ({e}; it must be writeable and not also passed as an input)"
        ))
    })
}

/// The slice of a borrow made by [`input`] (always contiguous there).
pub fn slice<'a>(a: &'a PyReadonlyArray1<'_, f32>) -> &'a [f32] {
    a.as_slice().expect("checked C-contiguous")
}

/// The slice of a borrow made by [`output`].
pub fn slice_mut<'a>(a: &'a mut PyReadwriteArray1<'_, f32>) -> &'a mut [f32] {
    a.as_slice_mut().expect("checked C-contiguous")
}

/// A new float32 array holding `v`.
pub fn to_array<'py>(py: Python<'py>, v: &[f32]) -> Bound<'py, PyArray1<f32>> {
    PyArray1::from_slice(py, v)
}
