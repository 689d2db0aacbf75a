//! libites: the C ABI of the ITES agent and the built-in simulations.
//!
//! A thin, mechanical layer over the safe Rust kernel, in the style of rustls-ffi:
//!
//! - every name starts with `ites_`; handles are opaque, made by `*_create` and released by
//!   `*_free` (which accepts NULL);
//! - every fallible call returns an [`ites_status`] (`ITES_OK` = 0, errors from
//!   0x1D750001) and writes its out-parameters only on success; the message of the last
//!   failure of the calling thread is copied out by [`ites_last_error`];
//! - every entry point catches panics; a handle that panicked is poisoned and refuses every
//!   further call but `*_free`;
//! - buffers are caller-owned `(pointer, length)` pairs, checked for NULL, alignment, length
//!   and (for inputs) finiteness;
//! - every struct that crosses the boundary begins with its own `size` field, set by the
//!   caller to `sizeof` the struct, so the ABI can grow.
//!
//! The header `include/ites.h` is generated from this crate by cbindgen; `docs/c-api.md` is
//! the user's guide (lifecycle, threading, errors, memory, replay guarantees).
//!
//! The safety contract of every `unsafe extern "C"` function is the same: each pointer is
//! NULL or valid for what its documentation says (a readable struct, `len` readable or
//! writable floats, a NUL-terminated string), handles are live, and a handle is used by one
//! thread at a time.
#![allow(non_camel_case_types)]

mod abi_enum;
mod agent;
mod alloc;
mod checkpoint;
mod config;
mod env;
mod record;
mod status;
mod util;

pub use agent::*;
pub use checkpoint::*;
pub use config::*;
pub use env::*;
pub use record::*;
pub use status::{ITES_ERROR_MESSAGE_MAX, ites_last_error, ites_status, ites_status_str};

/// Major version of this libites (checked against `Cargo.toml` by the tests).
pub const ITES_VERSION_MAJOR: u32 = 0;
/// Minor version.
pub const ITES_VERSION_MINOR: u32 = 1;
/// Patch version.
pub const ITES_VERSION_PATCH: u32 = 0;

/// The library's version as a static NUL-terminated string, `"MAJOR.MINOR.PATCH"`. Compare
/// it with the `ITES_VERSION_*` macros of the header the program was compiled with.
#[unsafe(no_mangle)]
pub extern "C" fn ites_version() -> *const core::ffi::c_char {
    concat!(env!("CARGO_PKG_VERSION"), "\0").as_ptr().cast()
}

/// The library's version as `MAJOR * 10000 + MINOR * 100 + PATCH`.
#[unsafe(no_mangle)]
pub extern "C" fn ites_version_number() -> u32 {
    ITES_VERSION_MAJOR * 10000 + ITES_VERSION_MINOR * 100 + ITES_VERSION_PATCH
}

/// Hooks for Rust code that builds this source as a Rust library (`ffi/rlib`, for the fuzz
/// targets). Not part of the C ABI.
#[doc(hidden)]
pub mod rust_hooks {
    /// Bytes the calling thread holds from the system allocator through libites' allocator
    /// (allocated minus freed; memory inside caller blocks is not counted): the difference
    /// of two readings is what the code in between kept.
    pub fn thread_live_bytes() -> i64 {
        crate::alloc::thread_live_bytes()
    }
}

// libites' own tests run in the `ites-ffi` package; the same source built as `ites-ffi-rlib`
// (feature `rlib`, for the fuzz targets) does not run them a second time.
#[cfg(all(test, not(feature = "rlib")))]
mod tests;

#[cfg(all(test, not(feature = "rlib")))]
mod testing {
    //! Hooks for libites' own Rust tests.

    /// Creates an agent for `config` the way `ites_agent_create_in` does, with a block of one
    /// byte, so every allocation overflows to the heap; returns the block bytes the creation
    /// needed (`None` if the configuration is invalid).
    pub fn measure_block_bytes(config: &kernel::ites::Config, seed: u64) -> Option<usize> {
        config.validate().ok()?;
        let mut byte = 0u8;
        let base = &mut byte as *mut u8 as usize;
        let slot = crate::alloc::register(base, 1).ok()?;
        let used = {
            let scope = crate::alloc::ArenaScope::enter(base, 1);
            let agent = kernel::ites::Agent::new_reserved(config, seed).ok();
            let h = agent.map(Box::new);
            let used = scope.used();
            drop(scope);
            drop(h);
            used
        };
        crate::alloc::unregister(slot);
        Some(used)
    }

    /// The kernel task of a C task.
    pub fn task_of(t: &crate::ites_task) -> kernel::ites::Task {
        crate::config::task_from_c(t).expect("a valid ites_task")
    }

    /// The kernel configuration of a C configuration (not validated), or the error message.
    pub fn config_of(c: &crate::ites_config) -> Result<kernel::ites::Config, String> {
        crate::config::config_from_c(c).map_err(|f| format!("{:?}", f.0))
    }

    /// The block size `ites_agent_memory_size` reports for `config`.
    pub fn block_bytes_for(config: &kernel::ites::Config) -> usize {
        crate::alloc::arena_bytes_for(config.memory_bytes()) + crate::agent::ITES_BLOCK_ALIGN
    }
}
