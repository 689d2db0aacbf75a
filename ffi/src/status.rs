//! Status codes, the per-thread last-error message, and the panic boundary.
//!
//! Every fallible entry point returns an [`ites_status`]. A failing call also records a
//! message for the calling thread, which [`ites_last_error`] copies into a caller buffer.
//! The message lives in a fixed per-thread buffer, so recording it allocates nothing.

use core::cell::{Cell, RefCell};
use core::ffi::c_char;
use core::fmt::{self, Write};
use std::panic::{AssertUnwindSafe, catch_unwind};

use kernel::ites::{CheckpointErrorKind, Error as AgentError};
use kernel::sim::SimError;

use crate::abi_enum::{AbiEnum, abi_enum};

/// The result of every fallible call. `ITES_OK` is 0; the errors live in a range of their own
/// (0x1D750001 and up) so they are not confused with errno values or other libraries' codes.
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ites_status {
    /// Success.
    ITES_OK = 0,
    /// A required pointer argument (handle, buffer, struct) was NULL.
    ITES_NULL_ARGUMENT = 0x1D75_0001,
    /// A buffer length does not match the dimension it holds.
    ITES_WRONG_LENGTH = 0x1D75_0002,
    /// An input value is NaN or infinite.
    ITES_NON_FINITE = 0x1D75_0003,
    /// A configuration field is out of range (the message names the field).
    ITES_INVALID_CONFIG = 0x1D75_0004,
    /// An argument is out of range (an enum value, a misaligned pointer, ...).
    ITES_INVALID_ARGUMENT = 0x1D75_0005,
    /// The call is not valid in the handle's state (e.g. `act` before `begin_episode`).
    ITES_BAD_STATE = 0x1D75_0006,
    /// A struct's `size` field does not match the size this library expects.
    ITES_STRUCT_SIZE = 0x1D75_0007,
    /// A caller-provided buffer or memory block is too small.
    ITES_BUFFER_TOO_SMALL = 0x1D75_0008,
    /// The handle panicked in an earlier call and refuses every call but `*_free`.
    ITES_POISONED = 0x1D75_0009,
    /// A panic was caught at the boundary (a bug in libites); the handle is now poisoned.
    ITES_PANIC = 0x1D75_000A,
    /// No environment, preset or algorithm has this name.
    ITES_UNKNOWN_NAME = 0x1D75_000B,
    /// A fixed capacity of the library is exhausted (e.g. too many agents in caller blocks).
    ITES_RESOURCE_LIMIT = 0x1D75_000C,
    /// A finite input lies outside its accepted range (`config.input_limit`; costs below 0).
    ITES_OUT_OF_RANGE = 0x1D75_000D,
    /// The agent's memory cannot be had: more than `config.memory_limit`, or more than the
    /// system gives (the message says how many bytes).
    ITES_OUT_OF_MEMORY = 0x1D75_000E,
    /// A checkpoint or policy file is not one, is truncated, fails a CRC, or its contents do
    /// not fit the layout (the message says which section and byte).
    ITES_BAD_CHECKPOINT = 0x1D75_000F,
    /// A checkpoint or policy file was written by another major version of the format.
    ITES_VERSION_MISMATCH = 0x1D75_0010,
    /// A checkpoint was written by an agent of another configuration than the one loading it.
    ITES_CONFIG_MISMATCH = 0x1D75_0011,
    /// A policy file where a checkpoint is expected, or the reverse.
    ITES_WRONG_KIND = 0x1D75_0012,
    /// A file could not be read or written (the message names the path and the reason).
    ITES_IO_ERROR = 0x1D75_0013,
    /// An update made a loss or a weight NaN or infinite; it was rolled back and the agent is
    /// as it was before it (the episode's data stays stored). The message names what diverged.
    ITES_DIVERGED = 0x1D75_0014,
}

abi_enum! {
    ites_status {
        ITES_OK => c"ok",
        ITES_NULL_ARGUMENT => c"null argument",
        ITES_WRONG_LENGTH => c"wrong length",
        ITES_NON_FINITE => c"non-finite value",
        ITES_INVALID_CONFIG => c"invalid configuration",
        ITES_INVALID_ARGUMENT => c"invalid argument",
        ITES_BAD_STATE => c"bad state",
        ITES_STRUCT_SIZE => c"wrong struct size",
        ITES_BUFFER_TOO_SMALL => c"buffer too small",
        ITES_POISONED => c"poisoned handle",
        ITES_PANIC => c"panic",
        ITES_UNKNOWN_NAME => c"unknown name",
        ITES_RESOURCE_LIMIT => c"resource limit",
        ITES_OUT_OF_RANGE => c"value out of range",
        ITES_OUT_OF_MEMORY => c"out of memory",
        ITES_BAD_CHECKPOINT => c"bad checkpoint",
        ITES_VERSION_MISMATCH => c"format version mismatch",
        ITES_CONFIG_MISMATCH => c"configuration mismatch",
        ITES_WRONG_KIND => c"wrong file kind",
        ITES_IO_ERROR => c"i/o error",
        ITES_DIVERGED => c"update diverged",
    }
}

use ites_status::*;

/// Size of a buffer that always holds the whole last-error message (including its NUL).
pub const ITES_ERROR_MESSAGE_MAX: usize = 512;

thread_local! {
    static MESSAGE: RefCell<MessageBuf> = const { RefCell::new(MessageBuf { bytes: [0; ITES_ERROR_MESSAGE_MAX - 1], len: 0 }) };
    static IN_MESSAGE: Cell<bool> = const { Cell::new(false) };
}

struct MessageBuf {
    bytes: [u8; ITES_ERROR_MESSAGE_MAX - 1],
    len: usize,
}

impl Write for MessageBuf {
    fn write_str(&mut self, s: &str) -> fmt::Result {
        // Truncate on a character boundary so the message stays valid UTF-8.
        let room = self.bytes.len() - self.len;
        let mut n = s.len().min(room);
        while !s.is_char_boundary(n) {
            n -= 1;
        }
        self.bytes[self.len..self.len + n].copy_from_slice(&s.as_bytes()[..n]);
        self.len += n;
        Ok(())
    }
}

/// Records `args` as the calling thread's last-error message.
pub(crate) fn set_message(args: fmt::Arguments<'_>) {
    // A Display impl that itself fails at the boundary must not re-enter the buffer.
    if IN_MESSAGE.with(|f| f.replace(true)) {
        return;
    }
    MESSAGE.with(|m| {
        if let Ok(mut m) = m.try_borrow_mut() {
            m.len = 0;
            let _ = m.write_fmt(args);
        }
    });
    IN_MESSAGE.with(|f| f.set(false));
}

/// A failed call: the status to return; the message is already recorded.
#[derive(Debug)]
pub(crate) struct Fail(pub ites_status);

/// Records the message and returns the failure.
pub(crate) fn fail_with(status: ites_status, args: fmt::Arguments<'_>) -> Fail {
    set_message(args);
    Fail(status)
}

/// `fail!(STATUS, "format", args...)`.
macro_rules! fail {
    ($status:expr, $($arg:tt)*) => {
        $crate::status::fail_with($status, format_args!($($arg)*))
    };
}
pub(crate) use fail;

impl From<AgentError> for Fail {
    fn from(e: AgentError) -> Fail {
        let status = match &e {
            AgentError::Config { .. } => ITES_INVALID_CONFIG,
            AgentError::WrongLength { .. } => ITES_WRONG_LENGTH,
            AgentError::NonFinite { .. } => ITES_NON_FINITE,
            AgentError::OutOfRange { .. } => ITES_OUT_OF_RANGE,
            AgentError::State(_) => ITES_BAD_STATE,
            AgentError::InvalidArgument { .. } => ITES_INVALID_ARGUMENT,
            AgentError::OutOfMemory { .. } => ITES_OUT_OF_MEMORY,
            AgentError::BufferTooSmall { .. } => ITES_BUFFER_TOO_SMALL,
            AgentError::Diverged { .. } => ITES_DIVERGED,
            AgentError::Checkpoint { kind, .. } => match kind {
                CheckpointErrorKind::Corrupt => ITES_BAD_CHECKPOINT,
                CheckpointErrorKind::Version => ITES_VERSION_MISMATCH,
                CheckpointErrorKind::ConfigMismatch => ITES_CONFIG_MISMATCH,
                CheckpointErrorKind::WrongKind => ITES_WRONG_KIND,
                CheckpointErrorKind::Io => ITES_IO_ERROR,
            },
        };
        fail_with(status, format_args!("{e}"))
    }
}

impl From<SimError> for Fail {
    fn from(e: SimError) -> Fail {
        let status = match &e {
            SimError::WrongLength { .. } => ITES_WRONG_LENGTH,
            SimError::NonFinite { .. } => ITES_NON_FINITE,
            SimError::UnknownEnv(_) => ITES_UNKNOWN_NAME,
            SimError::NotRunning => ITES_BAD_STATE,
            SimError::Invalid(_) => ITES_INVALID_ARGUMENT,
        };
        fail_with(status, format_args!("{e}"))
    }
}

pub(crate) fn record_panic(payload: &(dyn core::any::Any + Send)) {
    let what = if let Some(s) = payload.downcast_ref::<&str>() {
        s
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.as_str()
    } else {
        "(no message)"
    };
    match PANIC_AT.with(|w| w.borrow_mut().take()) {
        Some(at) => set_message(format_args!("panic inside libites at {at}: {what}")),
        None => set_message(format_args!("panic inside libites: {what}")),
    }
}

thread_local! {
    /// Depth of libites calls on this thread inside [`catch`].
    static INSIDE: Cell<u32> = const { Cell::new(0) };
}

/// `catch_unwind` for the ABI boundary, without the default hook's printing: a panic inside
/// a libites call writes nothing to the host's stderr (its message, with where it happened,
/// becomes the last error). Panics elsewhere in the process go to the hook that was installed
/// before libites's first call.
pub(crate) fn catch<R>(f: impl FnOnce() -> R) -> std::thread::Result<R> {
    static HOOK: std::sync::Once = std::sync::Once::new();
    HOOK.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if INSIDE.with(Cell::get) > 0 {
                if let Some(l) = info.location() {
                    PANIC_AT.with(|w| *w.borrow_mut() = Some(format!("{}:{}", l.file(), l.line())));
                }
            } else {
                previous(info);
            }
        }));
    });
    INSIDE.with(|d| d.set(d.get() + 1));
    let r = catch_unwind(AssertUnwindSafe(f));
    INSIDE.with(|d| d.set(d.get() - 1));
    r
}

thread_local! {
    /// Where the last quiet panic happened.
    static PANIC_AT: core::cell::RefCell<Option<String>> = const { core::cell::RefCell::new(None) };
}

/// The panic boundary for calls without a handle.
pub(crate) fn guard(f: impl FnOnce() -> Result<(), Fail>) -> ites_status {
    match catch(f) {
        Ok(Ok(())) => ITES_OK,
        Ok(Err(Fail(s))) => s,
        Err(payload) => {
            record_panic(payload.as_ref());
            ITES_PANIC
        }
    }
}

/// A handle that can be poisoned by a panic.
pub(crate) trait Handle {
    /// What the handle is called in messages (`agent`, `env`).
    const WHAT: &'static str;
    fn poisoned(&self) -> &Cell<bool>;
}

/// The panic boundary for calls on a handle: NULL check, poison check, `catch_unwind`;
/// a panic poisons the handle.
///
/// # Safety
/// `h` is NULL or a live handle of this type that no other thread is using.
pub(crate) unsafe fn with_handle<H: Handle>(
    h: *mut H,
    f: impl FnOnce(&mut H) -> Result<(), Fail>,
) -> ites_status {
    if h.is_null() {
        set_message(format_args!("{} is NULL", H::WHAT));
        return ITES_NULL_ARGUMENT;
    }
    // SAFETY: non-NULL and live by the caller's contract; used by this thread only.
    let hr = unsafe { &mut *h };
    if hr.poisoned().get() {
        set_message(format_args!("{} is poisoned by an earlier panic; free it", H::WHAT));
        return ITES_POISONED;
    }
    match catch(|| f(hr)) {
        Ok(Ok(())) => ITES_OK,
        Ok(Err(Fail(s))) => s,
        Err(payload) => {
            record_panic(payload.as_ref());
            // SAFETY: the closure's borrow ended with the unwind.
            unsafe { (*h).poisoned().set(true) };
            ITES_PANIC
        }
    }
}

/// As [`with_handle`] for calls that only read the handle.
///
/// # Safety
/// `h` is NULL or a live handle of this type that no other thread is using.
pub(crate) unsafe fn with_handle_ref<H: Handle>(
    h: *const H,
    f: impl FnOnce(&H) -> Result<(), Fail>,
) -> ites_status {
    if h.is_null() {
        set_message(format_args!("{} is NULL", H::WHAT));
        return ITES_NULL_ARGUMENT;
    }
    // SAFETY: non-NULL and live by the caller's contract.
    let hr = unsafe { &*h };
    if hr.poisoned().get() {
        set_message(format_args!("{} is poisoned by an earlier panic; free it", H::WHAT));
        return ITES_POISONED;
    }
    match catch(|| f(hr)) {
        Ok(Ok(())) => ITES_OK,
        Ok(Err(Fail(s))) => s,
        Err(payload) => {
            record_panic(payload.as_ref());
            hr.poisoned().set(true);
            ITES_PANIC
        }
    }
}

/// A short description of a status (a static, NUL-terminated string; never NULL).
/// Unknown values give "unknown status".
#[unsafe(no_mangle)]
pub extern "C" fn ites_status_str(status: u32) -> *const c_char {
    ites_status::from_code(status).map_or(c"unknown status", ites_status::text).as_ptr()
}

/// Copies the calling thread's last-error message (UTF-8, NUL-terminated) into `buf`.
///
/// The convention of every text function: `*written` receives the message's full length in
/// bytes, without the NUL, in every case; `len == 0` only asks that length (`buf` may be NULL
/// then) and returns `ITES_OK`. Otherwise the message is copied, cut at a UTF-8 boundary to fit
/// and NUL-terminated, and `ITES_BUFFER_TOO_SMALL` says it did not fit. The message is empty
/// if no call on this thread has failed yet; successful calls leave it unchanged. A buffer of
/// `ITES_ERROR_MESSAGE_MAX` bytes always holds the whole message. This call never changes the
/// message.
///
/// # Safety
/// `buf` points to `len` writable bytes (or is NULL with `len == 0`); `written` to a `size_t`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_last_error(buf: *mut c_char, len: usize, written: *mut usize) -> ites_status {
    if written.is_null() || (buf.is_null() && len > 0) {
        return ITES_NULL_ARGUMENT;
    }
    MESSAGE.with(|m| {
        let Ok(m) = m.try_borrow() else { return ITES_PANIC };
        // SAFETY: the caller's contract, checked for NULL above.
        match unsafe { crate::util::copy_text(&m.bytes[..m.len], buf, len, written) } {
            crate::util::TextCopy::Whole => ITES_OK,
            crate::util::TextCopy::Truncated => ITES_BUFFER_TOO_SMALL,
        }
    })
}
