//! One helper per pattern: NULL and alignment checks for buffers, struct size checks, strings.

use core::ffi::{CStr, c_char};

use crate::status::{Fail, fail, ites_status::*};

/// A caller buffer of `len` floats as a slice.
///
/// # Safety
/// `p` is NULL or points to `len` readable floats that stay valid and unaliased by writes
/// for `'a`.
pub(crate) unsafe fn floats<'a>(p: *const f32, len: usize, what: &str) -> Result<&'a [f32], Fail> {
    check_ptr(p, len, what)?;
    // SAFETY: non-NULL, aligned, and `len` readable floats by the caller's contract.
    Ok(unsafe { core::slice::from_raw_parts(p, len) })
}

/// A writable caller buffer of `len` floats as a slice.
///
/// # Safety
/// `p` is NULL or points to `len` writable floats used by nobody else for `'a`.
pub(crate) unsafe fn floats_mut<'a>(p: *mut f32, len: usize, what: &str) -> Result<&'a mut [f32], Fail> {
    check_ptr(p.cast_const(), len, what)?;
    // SAFETY: non-NULL, aligned, and `len` writable floats by the caller's contract.
    Ok(unsafe { core::slice::from_raw_parts_mut(p, len) })
}

fn check_ptr(p: *const f32, len: usize, what: &str) -> Result<(), Fail> {
    if p.is_null() {
        return Err(fail!(ITES_NULL_ARGUMENT, "{what} is NULL"));
    }
    if !p.is_aligned() {
        return Err(fail!(ITES_INVALID_ARGUMENT, "{what} is not aligned for float"));
    }
    if len > isize::MAX as usize / size_of::<f32>() {
        return Err(fail!(ITES_WRONG_LENGTH, "{what}: length {len} is impossibly large"));
    }
    Ok(())
}

/// Writes `src` into the caller buffer `(p, len)`, which must hold exactly `src.len()` values.
///
/// # Safety
/// As [`floats_mut`].
pub(crate) unsafe fn copy_out(p: *mut f32, len: usize, src: &[f32], what: &str) -> Result<(), Fail> {
    // SAFETY: forwarded contract.
    let dst = unsafe { floats_mut(p, len, what)? };
    if dst.len() != src.len() {
        return Err(fail!(ITES_WRONG_LENGTH, "{what} has length {len}, expected {}", src.len()));
    }
    dst.copy_from_slice(src);
    Ok(())
}

/// Checks that `p` is non-NULL and that the struct's leading `size` field equals `size_of::<T>()`.
///
/// # Safety
/// `p` is NULL or points to a readable `T` whose first field is a `size_t`.
pub(crate) unsafe fn check_size<'a, T>(p: *const T, what: &str) -> Result<&'a T, Fail> {
    if p.is_null() {
        return Err(fail!(ITES_NULL_ARGUMENT, "{what} is NULL"));
    }
    if !p.is_aligned() {
        return Err(fail!(ITES_INVALID_ARGUMENT, "{what} is misaligned"));
    }
    // SAFETY: non-NULL, aligned; every ABI struct starts with its `size_t size` field.
    let size = unsafe { p.cast::<usize>().read() };
    let want = size_of::<T>();
    if size != want {
        return Err(fail!(
            ITES_STRUCT_SIZE,
            "{what}->size is {size}, this libites expects {want} (set it to sizeof the struct)"
        ));
    }
    // SAFETY: the caller's contract: a readable `T`.
    Ok(unsafe { &*p })
}

/// Checks an out-struct like [`check_size`] and returns it writable.
///
/// # Safety
/// As [`check_size`], and the struct is writable.
pub(crate) unsafe fn check_size_mut<'a, T>(p: *mut T, what: &str) -> Result<&'a mut T, Fail> {
    // SAFETY: forwarded contract.
    unsafe { check_size(p.cast_const(), what)? };
    // SAFETY: checked non-NULL and aligned; writable by contract.
    Ok(unsafe { &mut *p })
}

/// A NUL-terminated name argument (of an environment, preset or algorithm). Every name is
/// ASCII, so bytes that are not UTF-8 name nothing: `ITES_UNKNOWN_NAME`, as the header says.
///
/// # Safety
/// `p` is NULL or a NUL-terminated string.
pub(crate) unsafe fn cstr<'a>(p: *const c_char, what: &str) -> Result<&'a str, Fail> {
    if p.is_null() {
        return Err(fail!(ITES_NULL_ARGUMENT, "{what} is NULL"));
    }
    // SAFETY: NUL-terminated by the caller's contract.
    let c = unsafe { CStr::from_ptr(p) };
    c.to_str().map_err(|_| fail!(ITES_UNKNOWN_NAME, "{what} is not UTF-8, so it names nothing"))
}

/// Writes `v` through an out-pointer.
///
/// # Safety
/// `p` is NULL or points to a writable `T`.
pub(crate) unsafe fn write_out<T>(p: *mut T, v: T, what: &str) -> Result<(), Fail> {
    if p.is_null() {
        return Err(fail!(ITES_NULL_ARGUMENT, "{what} is NULL"));
    }
    if !p.is_aligned() {
        return Err(fail!(ITES_INVALID_ARGUMENT, "{what} is misaligned"));
    }
    // SAFETY: non-NULL, aligned, writable by contract.
    unsafe { p.write(v) };
    Ok(())
}

/// Whether a text fitted its buffer ([`copy_text`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum TextCopy {
    /// The whole text was copied, or only its length was asked (`len == 0`).
    Whole,
    /// The buffer was too small: a prefix was copied.
    Truncated,
}

/// The text functions' one convention: `*written` receives the text's full length in bytes
/// (without the NUL) in every case; `len == 0` only asks that length (`buf` may be NULL then);
/// otherwise the text is copied into `buf`, cut at a UTF-8 boundary to fit, NUL-terminated.
///
/// # Safety
/// `written` is valid for a write; `buf` names `len` writable bytes when `len > 0`.
pub(crate) unsafe fn copy_text(text: &[u8], buf: *mut c_char, len: usize, written: *mut usize) -> TextCopy {
    // SAFETY: caller's contract.
    unsafe { *written = text.len() };
    if len == 0 {
        return TextCopy::Whole;
    }
    let mut n = text.len().min(len - 1);
    while n > 0 && n < text.len() && (text[n] & 0xC0) == 0x80 {
        n -= 1;
    }
    // SAFETY: `buf` has `len > n` writable bytes by the caller's contract.
    unsafe {
        core::ptr::copy_nonoverlapping(text.as_ptr(), buf.cast::<u8>(), n);
        *buf.add(n) = 0;
    }
    if n < text.len() { TextCopy::Truncated } else { TextCopy::Whole }
}
