//! The enumerations of the C ABI.
//!
//! Each is declared once, as a `#[repr(u32)]` Rust enum whose variants state their C values
//! (cbindgen writes the header from that declaration), followed by one [`abi_enum!`] table
//! that pairs every variant with what it means in the kernel, or with its message for
//! `ites_status`. The conversions both ways come from that table, through exhaustive
//! matches, so a variant missing on either side does not compile, and no C value depends on
//! the order of a Rust list.

use crate::status::{Fail, fail, ites_status};

/// A C enum of the ABI.
pub(crate) trait AbiEnum: Copy + 'static {
    /// The C type's name, for messages.
    const C_NAME: &'static str;
    /// Every value, each once.
    const ALL: &'static [Self];
    /// The C value.
    fn code(self) -> u32;
    /// The value whose C value is `v`.
    fn from_code(v: u32) -> Option<Self> {
        Self::ALL.iter().copied().find(|x| x.code() == v)
    }
}

/// A C enum that names the values of a kernel enum, one to one.
pub(crate) trait KernelEnum: AbiEnum {
    type Kernel;
    fn to_kernel(self) -> Self::Kernel;
    fn from_kernel(k: Self::Kernel) -> Self;
}

/// The value of the C enum `E` a host passed as `field`; an unknown value fails with
/// `status` and the message `<field>: <v> is not an <E>`.
pub(crate) fn decode<E: AbiEnum>(field: &str, v: u32, status: ites_status) -> Result<E, Fail> {
    E::from_code(v).ok_or_else(|| fail!(status, "{field}: {v} is not an {}", E::C_NAME))
}

/// The table of a C enum, in one of three forms:
///
/// - `abi_enum! { c_enum <=> KernelEnum { C_VARIANT <=> KernelVariant, ... } }` implements
///   [`AbiEnum`] and [`KernelEnum`];
/// - `abi_enum! { c_enum { C_VARIANT => c"message", ... } }` implements [`AbiEnum`] and
///   `c_enum::text`;
/// - `abi_enum! { c_enum { C_VARIANT, ... } }` implements [`AbiEnum`].
macro_rules! abi_enum {
    ($c:ident <=> $k:ident { $($cv:ident <=> $kv:ident),+ $(,)? }) => {
        $crate::abi_enum::abi_enum!($c { $($cv),+ });
        impl $crate::abi_enum::KernelEnum for $c {
            type Kernel = $k;
            fn to_kernel(self) -> $k {
                match self {
                    $($c::$cv => $k::$kv,)+
                }
            }
            fn from_kernel(k: $k) -> $c {
                match k {
                    $($k::$kv => $c::$cv,)+
                }
            }
        }
    };
    ($c:ident { $($cv:ident => $text:literal),+ $(,)? }) => {
        $crate::abi_enum::abi_enum!($c { $($cv),+ });
        impl $c {
            /// The value's message.
            pub(crate) fn text(self) -> &'static core::ffi::CStr {
                match self {
                    $($c::$cv => $text,)+
                }
            }
        }
    };
    ($c:ident { $($cv:ident),+ $(,)? }) => {
        impl $crate::abi_enum::AbiEnum for $c {
            const C_NAME: &'static str = stringify!($c);
            const ALL: &'static [$c] = &[$($c::$cv),+];
            fn code(self) -> u32 {
                // Exhaustive: `ALL` lists every variant.
                match self {
                    $($c::$cv => $c::$cv as u32,)+
                }
            }
        }
    };
}
pub(crate) use abi_enum;
