//! Primitives on GRAPE's logarithmic format ([`Log`]) and the conversions between it and
//! fixed point: the units of the GRAPE-5 / LNS gravity pipelines.
//!
//! Every unit reproduces, bit for bit, the C emulator that PGR generates for it, including
//! its edges (wrap-around of the logarithm field, garbage fields behind a cleared non-zero
//! flag, the sign kept on zeros). The sources read are `thamada/fpl.05`
//! (`Final/mat/PairWiseErr/pglib.c`, an LNS17 gravity pipeline) and
//! `thamada/PROGRAPE-LinuxDriver` (`progrape/demo/grav1/pg_module.c`, the PROGRAPE-4 gravity
//! demo with the interpolated adder), and the generators in PGPG's `pgpgc` sources for how
//! the widths follow the parameters. Each type's documentation states the exact definition.
//!
//! Inputs are bit patterns in the low bits of a `u64`; bits above a unit's input width are
//! ignored, and outputs never have bits above the output width.
//!
//! | primitive | PGDL call | output | error against exact arithmetic |
//! |---|---|---|---|
//! | [`PgConvFtoL`] | `pg_conv_ftol(x, z, NFIX, NLOG, NMAN, lat)` | `log(NLOG, NMAN)` | log error <= `0.6803 * 2^-NMAN`; rel. <= 1.84e-3 at NMAN 8 |
//! | [`PgConvLtoF`] | `pg_conv_ltof(x, z, NLOG, NMAN, NFIX, lat)` | sign-magnitude `NFIX` | rel. <= `2^-(NMAN+1)` (1.95e-3), plus < 1 absolute when `e < NMAN` |
//! | [`PgLogMulDiv`] | `pg_log_muldiv(MUL\|DIV\|SDIV, x, y, z, NLOG, lat)` | `log(NLOG, ·)` | exact (field wraps on overflow; SDIV clamps to 1) |
//! | [`PgLogShift`] | `pg_log_shift(NSHIFT, x, z, NLOG)` | `NLOG-1` bits, no sign | square exact; root truncates: rel. in `[0, 1.36e-3)` at NMAN 8 |
//! | [`PgLogUnsignedAdd`] | `pg_log_unsigned_add(x, y, z, NLOG, NMAN, lat)` | `log(NLOG, NMAN)` | log error <= `0.625 * 2^-NMAN`; rel. <= 1.69e-3 at NMAN 8 |
//! | [`PgLogUnsignedAddItp`] | `pg_log_unsigned_add_itp(x, y, z, NLOG, NMAN, lat, NCUT)` | `log(NLOG, NMAN)` | log error <= `(1 + 0.0108 * 2^(2NCUT-NMAN) + 0.125 * 2^(NCUT-NMAN)) * 2^-NMAN`; rel. <= 3.27e-3 at (8, 6) |
//! | [`PgLogExpAdd`] | `pg_log_expadd(x, z, NEXAD, NLOG, NMAN, lat)` | `log(NLOG, NMAN)` | exact, or flushed to zero |
//!
//! Relative errors are of the value, `|got - exact| / |exact|`, for exact (representable)
//! operands and no overflow of a field; the tests check each bound exhaustively at 10 bits
//! and over all table entries at the gravity widths.
//!
//! # The adders' datapath
//!
//! [`PgLogUnsignedAdd`] and [`PgLogUnsignedAddItp`] compute
//! `log2(2^a + 2^b) = max(a, b) + F(d)`, `F(x) = log2(1 + 2^-x)`, `d = |a - b|`,
//! with PGR's datapath (`thamada/fpl.05`, `Final/mat/PairWiseErr/pglib.c`,
//! `pg_log_unsigned_add_log17_man8`; `thamada/PROGRAPE-LinuxDriver`,
//! `progrape/demo/grav1/pg_module.c`, `pg_log_unsigned_add_itp_log17_man8_cut6`):
//!
//! 1. Sign: `sign(x)` if `x` is non-zero, else `sign(y)` if `y` is non-zero, else 0.
//! 2. Reset: an operand whose non-zero flag is clear becomes all zeros.
//! 3. `x1`, `y1`: the low `NLOG-1` bits (non-zero flag and logarithm, *compared together*,
//!    so a zero operand is always the smaller one).
//! 4. If `y1 < x1` the larger is `x1` and `d = x1 - y1`, else the larger is `y1` and
//!    `d = y1 - x1`.
//! 5. The low `TIN` bits of `d` address the table; if any bit of `d` above them is set the
//!    table output is replaced by 0.
//! 6. `z = sign << (NLOG-1) | ((larger + table) & mask(NLOG-1))`. The sum is not saturated:
//!    an overflow of the logarithm field carries into the non-zero flag, and one past it is
//!    lost (the result then reads as zero, or with a cleared flag). Two zeros give a zero
//!    whose logarithm field holds the table's `T(0)`.
//!
//! The table widths follow PGR's generator (`generate_c_pg_log_unsigned_add` and
//! `generate_c_pg_log_unsigned_add_itp` in PGPG's `pgpgc`): see each type.

mod add;
mod conv;
mod muldiv;

pub use add::{PgLogUnsignedAdd, PgLogUnsignedAddItp};
pub use conv::{PgConvFtoL, PgConvLtoF};
pub use muldiv::{MulDiv, PgLogExpAdd, PgLogMulDiv, PgLogShift};

use crate::error::{Error, Result};
use crate::format::Log;

/// How a log unit treats what it cannot represent: PGR's own datapath (the default, bit for
/// bit PGR's emulator), or the progrape option that rounds to nearest (PGDL's `RM` argument
/// 6, the float units' code for nearest-even). PGR's units truncate or use tables offset
/// to one side, which biases every value the same way (`pgr/src/emu/bias.md`); the
/// `Nearest` variants remove that bias at the same widths:
///
/// | unit | `Pgr` | `Nearest` |
/// |---|---|---|
/// | [`PgLogShift`] (roots) | drops the low bits (truncates) | rounds to nearest, ties to even |
/// | [`PgLogUnsignedAdd`] | `T(d)` of `F((d + 0.25) / 2^NMAN)`, rounded | `T(d)` of `F(d / 2^NMAN)`, rounded: the exact sum rounded to nearest |
/// | [`PgLogUnsignedAddItp`] | Chebyshev ROM at `d + 0.25`, two floor shifts | a ROM chosen so that each segment's mean error is zero, both shifts rounding to nearest even |
/// | [`PgConvLtoF`] | the final shift truncates | the final shift rounds to nearest, ties to even |
///
/// The host's conversion of a value into the log format (`Log::from_f64`) truncates the
/// logarithm; a pipeline rounds it to nearest by scaling the value by `2^(2^-(NMAN+1))`
/// before the conversion (`gravity_g5u.pgdl`'s `/SCALE`): for `v >= 1` that is
/// `floor(2^NMAN log2 v + 1/2)`, the nearest logarithm (checked in `pgr/tests/log_round.rs`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum LogRound {
    /// PGR's datapath (truncation, offset tables).
    #[default]
    Pgr,
    /// Round to nearest (ties to even), or centred tables.
    Nearest,
}

impl LogRound {
    /// PGDL's rounding-mode argument: 0 is PGR's datapath, 6 rounds to nearest (the
    /// float units' code for nearest-even); other codes are refused (`None`).
    pub fn from_code(code: u32) -> Option<LogRound> {
        match code {
            0 => Some(LogRound::Pgr),
            6 => Some(LogRound::Nearest),
            _ => None,
        }
    }

    /// The PGDL code (0 or 6).
    pub fn code(self) -> u32 {
        match self {
            LogRound::Pgr => 0,
            LogRound::Nearest => 6,
        }
    }
}

/// `v / 2^s` rounded to nearest, ties to even (`s >= 1`; arithmetic shifts, so negative
/// `v` rounds the same way): one adder with a carry-in from bit `s` of `v`.
#[inline(always)]
pub(crate) const fn rne_shift(v: i64, s: u32) -> i64 {
    (v + (1i64 << (s - 1)) - 1 + ((v >> s) & 1)) >> s
}

/// The mask of the low `n` bits (`n` up to 64).
pub(crate) const fn mask(n: u32) -> u64 {
    if n >= 64 { u64::MAX } else { (1u64 << n) - 1 }
}

/// Check that every input slice has the output's length.
pub(crate) fn check_len(primitive: &'static str, inputs: &[usize], out: usize) -> Result<()> {
    if let Some(&bad) = inputs.iter().find(|&&n| n != out) {
        return Err(Error::InvalidParameter {
            primitive,
            reason: format!(
                "slice lengths differ: an input has {bad} elements, the output {out}; pass \
                 slices of equal length"
            ),
        });
    }
    Ok(())
}

/// The log format of a primitive's `NLOG, NMAN`, with the primitive named in the error.
pub(crate) fn check_log(primitive: &'static str, nlog: u32, nman: u32) -> Result<Log> {
    Log::new(nlog, nman).map_err(|e| Error::InvalidParameter {
        primitive,
        reason: e.to_string(),
    })
}
