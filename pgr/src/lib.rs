//! # pgr — the arithmetic and the pipeline compiler of progrape
//!
//! PGR (Hamada & Nakasato, FPL 2005; the seed paper, section 2) builds GRAPE-style
//! pipelines out of a library of arithmetic units in three kinds of number:
//!
//! * [`format::Fix`]: two's-complement fixed point of any width up to 64 bits;
//! * [`format::Log`]: GRAPE's logarithmic number system (sign, non-zero flag, `log2|x|`
//!   in unsigned fixed point);
//! * [`format::Float`]: PGR's floating point (sign, non-zero flag, unbiased two's-complement
//!   exponent, mantissa with a hidden one) of any exponent and mantissa width.
//!
//! The primitives of [`prim`] are the units a PGDL description names. Every primitive
//! has two implementations: a *reference* written for obviousness in plain integer
//! arithmetic on bit patterns, and a *fast* one over slices. Tests prove them equal bit for
//! bit (exhaustively at small widths, by property tests at the widths the pipelines use).
#![deny(unsafe_code)]

pub mod error;
pub mod format;
pub mod native;
pub mod prim;
pub mod simd;
pub mod sph;

pub use error::{ConvertError, Error, Result};
pub mod emu;
pub mod hdl;
pub mod ir;
pub mod pgdl;
