//! The floating-point environment the learning code computes in: subnormal numbers flushed
//! to zero.
//!
//! A subnormal operand or result (|x| < 2⁻¹²⁶ ≈ 1.2e-38) sends an x86 floating-point unit
//! to a micro-code assist that costs on the order of a hundred cycles, in every lane of a
//! vector instruction. Training produces such values on its own: Adam moments of parameters
//! whose gradient has stopped, gradients and activations of units that have gone quiet.
//! Once they appear, the matrix kernels slow down by an order of magnitude; a flat TD3-LAG
//! run on PointGoal1 ran at 250 steps/s with them and at 1 860 steps/s without.
//!
//! [`FlushDenormals`] sets the MXCSR bits FTZ (results that would be subnormal become zero)
//! and DAZ (subnormal inputs are read as zero) for as long as it lives and then restores the
//! caller's MXCSR. The agent's public entry points ([`crate::ites::Agent`]) and
//! [`crate::rl::Td3`]'s hold one, so
//!
//! - their results do not depend on the host's floating-point state (a C program built
//!   with `-ffast-math` starts with FTZ/DAZ set; one that is not, does not): the same seed
//!   gives the same bits in either;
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

/// MXCSR bits 0–5: the sticky exception flags (status, not control).
#[cfg(target_arch = "x86_64")]
const FLAGS: u32 = 0x3F;

/// While alive, subnormal floating-point values are flushed to zero on this thread; the
/// previous state comes back on drop. Nesting is fine.
#[must_use = "the flush lasts only as long as the guard lives"]
#[derive(Debug)]
pub struct FlushDenormals {
    #[cfg(target_arch = "x86_64")]
    saved: u32,
}

impl FlushDenormals {
    /// Sets FTZ and DAZ (if they are not set already).
    #[inline]
    pub fn new() -> FlushDenormals {
        #[cfg(target_arch = "x86_64")]
        {
            let saved = read_mxcsr();
            let want = saved | FTZ | DAZ;
            if want != saved {
                // SAFETY: differs from the current MXCSR only in FTZ/DAZ.
                unsafe { write_mxcsr(want) };
            }
            FlushDenormals { saved }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            FlushDenormals {}
        }
    }
}

impl Default for FlushDenormals {
    fn default() -> Self {
        FlushDenormals::new()
    }
}

impl Drop for FlushDenormals {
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
/// break what the compiler assumes about floating-point code.
#[cfg(target_arch = "x86_64")]
#[inline]
pub unsafe fn write_mxcsr(csr: u32) {
    // SAFETY: `ldmxcsr` reads 32 bits from the local; the value is the caller's promise.
    unsafe {
        core::arch::asm!("ldmxcsr [{p}]", p = in(reg) &csr, options(nostack, readonly, preserves_flags));
    }
}
