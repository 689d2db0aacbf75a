//! Record layouts: the named fields of a flat `f32` replay record, each with its width, the
//! offsets derived in declaration order.
//!
//! ```
//! use ites::record_layout;
//! record_layout! {
//!     /// `[s, a, r]`.
//!     pub struct Step(obs, act) { s: obs, a: act, r: 1 }
//! }
//! let l = Step::new(3, 2);
//! assert_eq!((l.s.off, l.a.off, l.r.off, l.width()), (0, 3, 5, 6));
//! let rec = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0];
//! assert_eq!(l.a.of(&rec), &[3.0, 4.0]);
//! assert_eq!(l.r.scalar(&rec), 5.0);
//! ```

use core::ops::Range;

/// One field of a record: `len` floats from `off`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Field {
    pub off: usize,
    pub len: usize,
}

impl Field {
    /// The field's floats in `rec`.
    #[inline]
    pub fn of(self, rec: &[f32]) -> &[f32] {
        &rec[self.off..self.off + self.len]
    }

    /// The field's floats in `rec`, mutable.
    #[inline]
    pub fn of_mut(self, rec: &mut [f32]) -> &mut [f32] {
        &mut rec[self.off..self.off + self.len]
    }

    /// The field's single float in `rec`.
    #[inline]
    pub fn scalar(self, rec: &[f32]) -> f32 {
        debug_assert_eq!(self.len, 1, "Field::scalar on a field of {} floats", self.len);
        rec[self.off]
    }

    /// The field's column range.
    #[inline]
    pub fn range(self) -> Range<usize> {
        self.off..self.off + self.len
    }
}

/// Declares a record layout: a `Copy` struct with one public [`Field`] per named field, a
/// constructor taking the sizes the widths are written in, and `width()`, the record's total
/// floats. Fields are laid out in declaration order.
#[macro_export]
macro_rules! record_layout {
    (
        $(#[$meta:meta])*
        $vis:vis struct $name:ident ( $($arg:ident),* $(,)? ) {
            $( $(#[$fmeta:meta])* $field:ident : $len:expr ),+ $(,)?
        }
    ) => {
        $(#[$meta])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq)]
        $vis struct $name {
            $( $(#[$fmeta])* pub $field: $crate::rl::record::Field, )+
            width: usize,
        }

        impl $name {
            /// The layout for these sizes.
            #[allow(clippy::too_many_arguments, unused_assignments)]
            pub fn new($($arg: usize),*) -> $name {
                let mut off = 0usize;
                $(
                    let $field = {
                        let len: usize = $len;
                        let f = $crate::rl::record::Field { off, len };
                        off += len;
                        f
                    };
                )+
                $name { $($field,)+ width: off }
            }

            /// Floats per record.
            #[allow(dead_code)]
            pub fn width(&self) -> usize {
                self.width
            }
        }
    };
}
