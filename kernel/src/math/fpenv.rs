//! The floating-point environment the learning code computes in: round to nearest, every
//! exception masked, subnormal numbers flushed to zero.
//!
//! A subnormal operand or result (|x| < 2⁻¹²⁶ ≈ 1.2e-38) sends an x86 floating-point unit
//! to a micro-code assist that costs on the order of a hundred cycles, in every lane of a
//! vector instruction. Training produces such values on its own: Adam moments of parameters
//! whose gradient has stopped, gradients and activations of units that have gone quiet.
//! Once they appear, the matrix kernels slow down by an order of magnitude; a flat TD3-LAG
//! run on PointGoal1 ran at 250 steps/s with them and at 1 860 steps/s without.
//!
//! [`AgentFpEnv`] sets, for as long as it lives, the MXCSR bits FTZ (results that would be
//! subnormal become zero) and DAZ (subnormal inputs are read as zero), the rounding control to
//! round-to-nearest-even (the mode the compiler and every kernel assume; a host may have
//! chosen toward zero, up or down with `fesetround`) and every exception mask (a host that
//! unmasked an exception with `feenableexcept` would otherwise take a trap inside the agent),
//! and then restores the caller's MXCSR. The agent's public entry points
//! ([`crate::ites::Agent`]) and [`crate::rl::Td3`]'s hold one, so
//!
//! - their results do not depend on the host's floating-point state (a C program built
//!   with `-ffast-math` starts with FTZ/DAZ set; one that is not, does not; a host may round
//!   another way): the same seed gives the same bits in every such state;
//! - the SIMD and scalar paths still agree bit for bit, since both run under the same MXCSR;
//! - nothing the host computes is affected after the call returns.
//!
//! On targets other than x86-64 the guard does nothing (the numerics there are IEEE with
//! subnormals, which is also deterministic, only slower when subnormals occur).

/// MXCSR bit 15: flush to zero.
#[cfg(target_arch = "x86_64")]
const FTZ: u32 = 1 << 15;
/// MXCSR bit 6: denormals are zero.
#[cfg(target_arch = "x86_64")]
const DAZ: u32 = 1 << 6;

/// MXCSR bits 13–14: rounding control (00: to nearest, even on ties).
#[cfg(target_arch = "x86_64")]
pub const ROUNDING: u32 = 0b11 << 13;
/// MXCSR bits 7–12: the exception masks (1: masked).
#[cfg(target_arch = "x86_64")]
const MASKS: u32 = 0x3F << 7;

/// MXCSR bits 0–5: the sticky exception flags (status, not control).
#[cfg(target_arch = "x86_64")]
const FLAGS: u32 = 0x3F;

/// The control bits the agent computes with, given the thread's MXCSR `csr`: FTZ, DAZ, every
/// exception masked, round to nearest; the flags as they are.
#[cfg(target_arch = "x86_64")]
#[inline]
fn agent_csr(csr: u32) -> u32 {
    (csr | FTZ | DAZ | MASKS) & !ROUNDING
}

/// While alive, this thread computes in the agent's floating-point environment (round to
/// nearest, exceptions masked, subnormals flushed to zero); the previous state comes back on
/// drop. Nesting is fine.
#[must_use = "the environment lasts only as long as the guard lives"]
#[derive(Debug)]
pub struct AgentFpEnv {
    #[cfg(target_arch = "x86_64")]
    saved: u32,
}

impl AgentFpEnv {
    /// Enters the agent's environment (writing MXCSR only when it differs).
    #[inline]
    pub fn new() -> AgentFpEnv {
        #[cfg(target_arch = "x86_64")]
        {
            let saved = read_mxcsr();
            let want = agent_csr(saved);
            if want != saved {
                // SAFETY: the agent's control bits (the default ones but FTZ/DAZ), which is
                // what the compiled code assumes.
                unsafe { write_mxcsr(want) };
            }
            AgentFpEnv { saved }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            AgentFpEnv {}
        }
    }
}

impl AgentFpEnv {
    /// Runs `f` in the agent's environment and returns its result.
    ///
    /// Compilers do not know that floating-point arithmetic depends on MXCSR: left to
    /// themselves they may move arithmetic across the instructions that switch it, so that
    /// part of the work runs in the host's mode. Here `f` runs inside a function that is
    /// never inlined, called between the switches, so all of its work stays inside.
    #[inline]
    pub fn run<R>(f: impl FnOnce() -> R) -> R {
        let _env = AgentFpEnv::new();
        opaque(f)
    }
}

/// Calls `f` from a function of its own (see [`AgentFpEnv::run`]).
#[inline(never)]
fn opaque<R>(f: impl FnOnce() -> R) -> R {
    f()
}

impl Default for AgentFpEnv {
    fn default() -> Self {
        AgentFpEnv::new()
    }
}

impl Drop for AgentFpEnv {
    #[inline]
    fn drop(&mut self) {
        #[cfg(target_arch = "x86_64")]
        // The control bits come back; the exception flags raised meanwhile stay raised,
        // as if the host had done the arithmetic itself.
        let now = read_mxcsr();
        if now & !FLAGS != self.saved & !FLAGS {
            // SAFETY: the control bits this thread had when the guard was made.
            unsafe { write_mxcsr((self.saved & !FLAGS) | (now & FLAGS)) };
        }
    }
}

/// Whether FTZ and DAZ are both set on this thread now (always `false` off x86-64).
pub fn flushing() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        read_mxcsr() & (FTZ | DAZ) == FTZ | DAZ
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// The thread's MXCSR register.
#[cfg(target_arch = "x86_64")]
#[inline]
pub fn read_mxcsr() -> u32 {
    let mut csr: u32 = 0;
    // SAFETY: `stmxcsr` stores the 32-bit MXCSR into the local, which is valid for writes.
    unsafe {
        core::arch::asm!("stmxcsr [{p}]", p = in(reg) &mut csr, options(nostack, preserves_flags));
    }
    csr
}

/// Loads `csr` into the thread's MXCSR (tests use it to play a host with another
/// floating-point state).
///
/// # Safety
///
/// `csr` must differ from the current MXCSR at most in FTZ (bit 15) and DAZ (bit 6), or be
/// a value read earlier on this thread: other bits (rounding mode, unmasked exceptions)
/// break what the compiler assumes about floating-point code. (Tests that play a host with
/// another rounding mode set one for a moment and call straight into the agent, whose guard
/// puts round-to-nearest back before it computes.)
#[cfg(target_arch = "x86_64")]
#[inline]
pub unsafe fn write_mxcsr(csr: u32) {
    // SAFETY: `ldmxcsr` reads 32 bits from the local; the value is the caller's promise.
    unsafe {
        core::arch::asm!("ldmxcsr [{p}]", p = in(reg) &csr, options(nostack, readonly, preserves_flags));
    }
}
