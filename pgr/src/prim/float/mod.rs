//! Primitives on PGR's float format ([`Float`]), each with a bit-exact reference on
//! patterns and a fast version over slices of values.
//!
//! # Representations
//!
//! * `eval_ref` works on bit patterns (`u128`) with plain integer arithmetic
//!   ([`reference`](mod@reference)): the exact result (or the exact result truncated plus a sticky bit),
//!   rounded once from its guard and sticky bits.
//! * `eval_fast` works on values: `&[f64]` in, `&mut [f64]` out, every `f64` holding a value
//!   of the format exactly ([`Float::pattern_to_value`], [`Float::value_to_pattern`]; inputs
//!   that are not format values give unspecified but non-panicking results). It computes in
//!   binary64 and rounds once to `p = man + 1` bits by bit manipulation; where the
//!   double-rounding theorem does not cover the width or the mode (see below) it also forms
//!   the exact error of the binary64 operation and uses its sign. The loops are plain,
//!   branch-light and free of FMA. Tests prove `eval_fast == eval_ref` bit for bit.
//!
//! Overflow saturates to the largest magnitude (sign kept), underflow flushes to the
//! canonical zero, both *after rounding*; zero results are always the canonical zero
//! (`+0.0`, pattern 0). See [`crate::format::Float`] for the format and its range.
//!
//! # Signatures
//!
//! | type | `eval_ref` | `eval_fast` | PGDL constructor |
//! |---|---|---|---|
//! | [`FloatBinary`] | `(x: u128, y: u128) -> u128` | `(&[f64], &[f64], &mut [f64])` | `from_pgdl(op, NFLO, NMAN, NST, RM?)` |
//! | [`FloatUnary`] | `(x: u128) -> u128` | `(&[f64], &mut [f64])` | `from_pgdl(op, NFLO, NMAN, NST, RM?)` |
//! | [`FloatCompare`] | `(x: u128, y: u128) -> u64` (0/1) | `(&[f64], &[f64], &mut [u64])` | `from_pgdl(abs, NFLO, NMAN, NST)` |
//! | [`FloatAccum`] | `(acc: u128, xs: &[u128]) -> u128` | `(acc: f64, xs: &[f64]) -> f64` | `from_pgdl(NFLO, NMAN, NACC, NACCMAN, NST, RM?)` |
//! | [`FloatFixAccum`] | `(acc: u64, xs: &[u128]) -> u64` | `(acc: u64, xs: &[f64]) -> u64` | `from_pgdl(NFLO, NMAN, NFIX, NACC, NST, RM?)` |
//! | [`FloatToFix`] | `(x: u128) -> u64` | `(&[f64], &mut [u64])` | `from_pgdl(NFLO, NMAN, NFIX, NST, RM?)` |
//! | [`FixToFloat`] | `(x: u64) -> u128` | `(&[u64], &mut [f64])` | `from_pgdl(NFIX, NFLO, NMAN, NST, RM?)` |
//! | [`FloatToLog`] | `(x: u128) -> u64` | `(&[f64], &mut [u64])` | `from_pgdl(NFLO, NMAN, NLOG, NLMAN, NST, RM?)` |
//! | [`LogToFloat`] | `(x: u64) -> u128` | `(&[u64], &mut [f64])` | `from_pgdl(NLOG, NLMAN, NFLO, NMAN, NST, RM?)` |
//!
//! `NFLO`/`NMAN` are PGDL's float word and mantissa widths ([`pgdl_format`]), `NST` the
//! pipeline stages (kept as `latency`), `RM` an optional PGR rounding code (0 truncate,
//! 6 nearest even; [`Round::from_pgr_code`]). Fast functions return an error, and leave
//! the output untouched, when slice lengths differ.
//!
//! # The primitives
//!
//! `p = man + 1`; "ulp" is the unit in the last place of the result's binade; the error
//! bound holds for results inside the range (outside, saturation and flush apply).
//! RNE = [`Round::NearestEven`], TR = [`Round::Truncate`].
//!
//! | PGR name | type | computes | error vs exact | fast path |
//! |---|---|---|---|---|
//! | `pg_float_add` | [`FloatBinary`] `Add` | `x + y` | RNE 0.5 ulp, TR < 1 ulp | binary64 sum; TwoSum error if TR or `p > 26` |
//! | `pg_float_sub` | [`FloatBinary`] `Sub` | `x - y` | as add | as add |
//! | `pg_float_unsigned_add` | [`FloatBinary`] `UnsignedAdd` | `\|x\| + \|y\|` with the sign of `x` (PGPG's unsigned adder; `x + y` for operands of one sign) | as add | as add |
//! | `pg_float_mult` | [`FloatBinary`] `Mult` | `x * y` | as add | product, exact if `p <= 26`; else Dekker TwoProduct |
//! | `pg_float_div` | [`FloatBinary`] `Div` | `x / y`; `x/0 = ±max` (sign of `x`), `0/y = 0` | as add | quotient; residual `x - q*y` if `p > 26`; TR at `p <= 26`: `x - t*y` with `t` the truncated quotient (one exact product) |
//! | `pg_float_square` | [`FloatUnary`] `Square` | `x * x` | as add | as mult |
//! | `pg_float_sqrt` | [`FloatUnary`] `Sqrt` | `sqrt(\|x\|)` (sign bit ignored) | as add | binary64 sqrt; residual `x - s*s` if `p > 25`; TR at `p <= 26`: `x - t*t`, `t` the truncated root |
//! | `pg_float_recipro` | [`FloatUnary`] `Recipro` | `1 / x`; `1/0 = +max` | as add | as div |
//! | `pg_float_expadd` | [`FloatUnary`] `ExpAdd(k)` | `x * 2^k` | exact in range | multiply by `2^k` (exponent arithmetic for `exp = 11`) |
//! | `pg_float_negate` | [`FloatUnary`] `Negate` | `-x` | exact | `0 - x` |
//! | (abs) | [`FloatUnary`] `Abs` | `\|x\|` | exact | `abs` |
//! | `pg_float_compare` | [`FloatCompare`] | 1-bit flag, 1 iff `x > y` | exact | `>` |
//! | `pg_float_compare_abs` | [`FloatCompare`] (abs) | 1 iff `\|x\| > \|y\|` | exact | `>` on `abs` |
//! | `pg_float_accum`, `pg_float_accum_wide` (the sum in its own format, at least as wide as the terms') | [`FloatAccum`] | `acc += x` in order, each sum rounded to the accumulator format | one rounding (as add, in the accumulator's ulp) per step | TwoSum per step (none for RNE when input and accumulator `p <= 26`, input no wider) |
//! | `pg_float_fixaccum` | [`FloatFixAccum`] | `acc += int(x)` | `int` rounds to an integer (TR default: < 1; RNE 0.5); magnitude saturated to `nfix-1` bits; accumulator wraps | `trunc` / `round_ties_even` |
//! | `pg_conv_floattofix` | [`FloatToFix`] | `x` as a two's-complement integer | TR (default) < 1, RNE 0.5; saturated to the fix range | as fixaccum |
//! | `pg_conv_fixtofloat` | [`FixToFloat`] | a fix integer as float | as add; saturated | `i64 -> f64`, error by `i128` |
//! | `pg_conv_floattolog` | [`FloatToLog`] | `L = int(2^frac log2\|x\|)`; `\|x\| < 1` flushes to zero, large `L` saturates | TR (default): `L/2^frac <= log2\|x\| < (L+1)/2^frac`, value error < `2^(2^-frac) - 1`; RNE half of that in the log | binary64 `log2`, reference near boundaries |
//! | `pg_conv_logtofloat` | [`LogToFloat`] | `2^(L/2^frac)` as float | as add; saturated | binary64 `exp2`, reference near boundaries |
//!
//! PGR's sources fix some of these choices: `pg_float_compare` gives 1 iff `x > y`
//! (PGR's emulator module `pg_float_compare_26_16`, comment "if(x>y) f=1; else f=0;");
//! `pg_float_fixaccum` is `pg_conv_floattofix` followed by `pg_fix_accum`, its rounding
//! mode defaults to truncation and its word is sign-magnitude of `NFIX` bits (PGR's manual
//! page `pg_float_fixaccum.md`); PGPG's float-to-fix converter truncates the magnitude
//! (`thamada/pgpg`, `generate_c_pg_conv_floattofix`), where it lets overflow wrap and ours
//! saturates; PGPG's unsigned adder takes the sign of its first operand and lets the
//! exponent wrap (ours saturates), and after a carry out of the mantissa sum it rounds with
//! the guard bit of the unshifted sum, which is not always correctly rounded: ours is.
//! PGR's own float adder, multiplier and divider sources were not found, so bit
//! compatibility with PGR's float units is not established. The other choices
//! (saturation, flush, the sign rules of `sqrt` and division by zero) are progrape's.
//!
//! # Fast-path coverage
//!
//! Every fast function is branch-light straight-line arithmetic per element, at every width
//! and in both modes, with one exception: for exponent width 11 (where the format's range
//! reaches binary64's limits) `mult`, `div`, `square`, `recipro` and `sqrt` recompute with
//! the reference path every element whose operands or result lie outside about
//! `[2^-900, 2^900]`, where Dekker's error terms could underflow or overflow.

pub mod reference;

pub(crate) mod fast;
pub mod kernel;
mod logconv;

pub use logconv::{FloatToLog, LogToFloat};

use crate::error::{Error, Result};
use crate::format::{Fix, Float, Round};
use fast::K;

/// The float format of PGDL's `(NFLO, NMAN)` pair: word width and mantissa width
/// (exponent `NFLO - NMAN - 2` bits), e.g. `(26, 16)` is `float(8, 16)`.
pub fn pgdl_format(nflo: u32, nman: u32) -> Result<Float> {
    if nflo < nman + 4 {
        return Err(Error::InvalidFormat {
            format: format!("float word {nflo} bits, mantissa {nman} bits"),
            reason: "the word must hold sign, non-zero flag, at least 2 exponent bits and the \
                     mantissa (NFLO >= NMAN + 4)"
                .into(),
        });
    }
    Float::new(nflo - nman - 2, nman)
}

fn round_of(code: Option<u32>, default: Round) -> Result<Round> {
    code.map_or(Ok(default), Round::from_pgr_code)
}

fn check_len(primitive: &'static str, lens: &[usize]) -> Result<()> {
    if lens.iter().any(|&l| l != lens[0]) {
        return Err(Error::InvalidParameter {
            primitive,
            reason: format!("the slices must have equal lengths, got {lens:?}"),
        });
    }
    Ok(())
}

/// Recompute with the reference the elements of an `exp = 11` fast result that lie where
/// the binary64 error terms may be inexact.
fn fixup_binary(
    f: &Float,
    x: &[f64],
    y: &[f64],
    z: &mut [f64],
    reference: impl Fn(u128, u128) -> u128,
) {
    for ((&a, &b), r) in x.iter().zip(y).zip(z.iter_mut()) {
        if fast::outside_safe(a) || fast::outside_safe(b) || fast::outside_safe(*r) {
            *r = f.pattern_to_value(reference(f.value_to_pattern(a), f.value_to_pattern(b)));
        }
    }
}

/// The operation of a [`FloatBinary`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum BinaryOp {
    /// `pg_float_add`: `x + y`.
    Add,
    /// `pg_float_sub`: `x - y`.
    Sub,
    /// `pg_float_unsigned_add`: `|x| + |y|` with the sign of `x`.
    UnsignedAdd,
    /// `pg_float_mult`: `x * y`.
    Mult,
    /// `pg_float_div`: `x / y`.
    Div,
}

impl BinaryOp {
    /// The PGDL name.
    pub fn name(&self) -> &'static str {
        match self {
            BinaryOp::Add => "pg_float_add",
            BinaryOp::Sub => "pg_float_sub",
            BinaryOp::UnsignedAdd => "pg_float_unsigned_add",
            BinaryOp::Mult => "pg_float_mult",
            BinaryOp::Div => "pg_float_div",
        }
    }
}

/// A two-operand float unit: `z = x op y`, all three in one format.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct FloatBinary {
    /// The operation.
    pub op: BinaryOp,
    /// The format of operands and result.
    pub format: Float,
    /// The rounding mode.
    pub round: Round,
    /// Pipeline stages (the last PGDL argument), for the HDL.
    pub latency: u32,
}

impl FloatBinary {
    /// The unit from its parts.
    pub fn new(op: BinaryOp, format: Float, round: Round, latency: u32) -> FloatBinary {
        FloatBinary {
            op,
            format,
            round,
            latency,
        }
    }

    /// The unit from PGDL parameters `op(x, y, z, NFLO, NMAN, NST[, RM])`: word width,
    /// mantissa width, stages and an optional PGR rounding code (default 6, nearest even).
    pub fn from_pgdl(
        op: BinaryOp,
        nflo: u32,
        nman: u32,
        stages: u32,
        rm: Option<u32>,
    ) -> Result<FloatBinary> {
        Ok(FloatBinary::new(
            op,
            pgdl_format(nflo, nman)?,
            round_of(rm, Round::NearestEven)?,
            stages,
        ))
    }

    /// The reference on patterns.
    pub fn eval_ref(&self, x: u128, y: u128) -> u128 {
        let (f, r) = (&self.format, self.round);
        match self.op {
            BinaryOp::Add => reference::add(f, x, y, r),
            BinaryOp::Sub => reference::sub(f, x, y, r),
            BinaryOp::UnsignedAdd => reference::unsigned_add(f, x, y, r),
            BinaryOp::Mult => reference::mult(f, x, y, r),
            BinaryOp::Div => reference::div(f, x, y, r),
        }
    }

    /// The fast version over values: `z[i] = x[i] op y[i]`. The slices must have equal
    /// lengths.
    pub fn eval_fast(&self, x: &[f64], y: &[f64], z: &mut [f64]) -> Result<()> {
        self.fast_impl::<false, false>(x, y, z).map(|_| ())
    }

    /// Whether [`eval_fast_free`](Self::eval_fast_free) leaves out the range clamp: the
    /// binary64 result needs no error term and no `exp = 11` fix-up.
    pub(crate) fn can_run_free(&self) -> bool {
        let k = K::new(&self.format, self.round);
        fast::free_ok(&k)
            && match self.op {
                BinaryOp::Add | BinaryOp::Sub | BinaryOp::UnsignedAdd => {
                    fast::level(&k, 26, false) == fast::LVL_NONE
                }
                BinaryOp::Mult => k.p <= 26,
                BinaryOp::Div => fast::level(&k, 26, true) == fast::LVL_NONE,
            }
    }

    /// [`eval_fast`](Self::eval_fast) without the range clamp where
    /// [`can_run_free`](Self::can_run_free) (else the same loop as `eval_fast`): the same
    /// bits as `eval_fast` wherever every exact result of non-zero operands (and non-zero
    /// divisor) is, once rounded, in `[min, max]` in magnitude; the caller proves that
    /// (`emu::bounds`).
    pub(crate) fn eval_fast_free(&self, x: &[f64], y: &[f64], z: &mut [f64]) -> Result<()> {
        self.fast_impl::<false, true>(x, y, z).map(|_| ())
    }

    /// [`eval_fast`](Self::eval_fast), and whether some result's magnitude reached the
    /// format's largest (the emulator's saturation check), found in the same loop; `None`
    /// where the loop's results are patched afterwards (`exp = 11` edges), so the caller
    /// must look at them itself.
    pub(crate) fn eval_fast_max(
        &self,
        x: &[f64],
        y: &[f64],
        z: &mut [f64],
    ) -> Result<Option<bool>> {
        self.fast_impl::<true, false>(x, y, z)
    }

    fn fast_impl<const MAX: bool, const FREE: bool>(
        &self,
        x: &[f64],
        y: &[f64],
        z: &mut [f64],
    ) -> Result<Option<bool>> {
        check_len(self.op.name(), &[x.len(), y.len(), z.len()])?;
        let k = K::new(&self.format, self.round);
        // Without the clamp where asked for and possible.
        let free = |lvl: u8| {
            if FREE && lvl == fast::LVL_NONE && fast::free_ok(&k) {
                fast::LVL_FREE
            } else {
                lvl
            }
        };
        let add_lvl = free(fast::level(&k, 26, false));
        let hit = match self.op {
            BinaryOp::Add => fast::map2::<MAX>(x, y, z, &k, add_lvl, |a, b, k, e, r| {
                fast::add1(a, b, k, e, r)
            }),
            BinaryOp::Sub => fast::map2::<MAX>(x, y, z, &k, add_lvl, |a, b, k, e, r| {
                fast::add1(a, -b, k, e, r)
            }),
            BinaryOp::UnsignedAdd => {
                // Both rounding modes are symmetric: round the magnitude sum, then give it
                // the sign of a non-zero x.
                fast::map2::<MAX>(x, y, z, &k, add_lvl, |a, b, k, e, r| {
                    let s = fast::add1(a.abs(), b.abs(), k, e, r);
                    let neg = if a != 0.0 { a.to_bits() & (1 << 63) } else { 0 };
                    f64::from_bits(s.to_bits() | neg)
                })
            }
            BinaryOp::Mult => {
                // Products of two p <= 26 bit significands are exact in binary64.
                let lvl = free(if k.p > 26 {
                    fast::LVL_FULL
                } else {
                    fast::LVL_NONE
                });
                let hit = fast::map2::<MAX>(x, y, z, &k, lvl, fast::mul1);
                if k.edge {
                    fixup_binary(&self.format, x, y, z, |a, b| self.eval_ref(a, b));
                }
                hit
            }
            BinaryOp::Div => {
                let lvl = free(fast::level(&k, 26, true));
                let hit = fast::map2::<MAX>(x, y, z, &k, lvl, fast::div1);
                if k.edge {
                    fixup_binary(&self.format, x, y, z, |a, b| self.eval_ref(a, b));
                }
                hit
            }
        };
        Ok((!k.edge).then_some(hit))
    }
}

/// The operation of a [`FloatUnary`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum UnaryOp {
    /// `pg_float_sqrt`: `sqrt(|x|)`.
    Sqrt,
    /// `pg_float_square`: `x * x`.
    Square,
    /// `pg_float_recipro`: `1 / x`.
    Recipro,
    /// `|x|`.
    Abs,
    /// `pg_float_negate`: `-x`.
    Negate,
    /// `pg_float_expadd`: `x * 2^k`.
    ExpAdd(i32),
}

impl UnaryOp {
    /// The PGDL name.
    pub fn name(&self) -> &'static str {
        match self {
            UnaryOp::Sqrt => "pg_float_sqrt",
            UnaryOp::Square => "pg_float_square",
            UnaryOp::Recipro => "pg_float_recipro",
            UnaryOp::Abs => "pg_float_abs",
            UnaryOp::Negate => "pg_float_negate",
            UnaryOp::ExpAdd(_) => "pg_float_expadd",
        }
    }
}

/// A one-operand float unit: `z = op(x)`, both in one format.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct FloatUnary {
    /// The operation.
    pub op: UnaryOp,
    /// The format of operand and result.
    pub format: Float,
    /// The rounding mode (unused by `Abs`, `Negate` and `ExpAdd`, which are exact).
    pub round: Round,
    /// Pipeline stages (the last PGDL argument), for the HDL.
    pub latency: u32,
}

impl FloatUnary {
    /// The unit from its parts.
    pub fn new(op: UnaryOp, format: Float, round: Round, latency: u32) -> FloatUnary {
        FloatUnary {
            op,
            format,
            round,
            latency,
        }
    }

    /// The unit from PGDL parameters `op(x, z, NFLO, NMAN, NST[, RM])` (for `ExpAdd`, pass
    /// its `NEXAD` in the op: `pg_float_expadd(x, z, NEXAD, NFLO, NMAN, NST)`). A shift
    /// `NEXAD` wider than the exponent range is refused.
    pub fn from_pgdl(
        op: UnaryOp,
        nflo: u32,
        nman: u32,
        stages: u32,
        rm: Option<u32>,
    ) -> Result<FloatUnary> {
        let format = pgdl_format(nflo, nman)?;
        if let UnaryOp::ExpAdd(k) = op {
            let span = format.emax() - format.emin();
            if k.abs() > span {
                return Err(Error::InvalidParameter {
                    primitive: "pg_float_expadd",
                    reason: format!(
                        "NEXAD = {k} is larger in magnitude than the exponent span {span} of \
                         {format}"
                    ),
                });
            }
        }
        Ok(FloatUnary::new(
            op,
            format,
            round_of(rm, Round::NearestEven)?,
            stages,
        ))
    }

    /// The reference on patterns.
    pub fn eval_ref(&self, x: u128) -> u128 {
        let (f, r) = (&self.format, self.round);
        match self.op {
            UnaryOp::Sqrt => reference::sqrt(f, x, r),
            UnaryOp::Square => reference::square(f, x, r),
            UnaryOp::Recipro => reference::recipro(f, x, r),
            UnaryOp::Abs => reference::abs_pattern(f, x),
            UnaryOp::Negate => reference::negate(f, x),
            UnaryOp::ExpAdd(k) => reference::expadd(f, x, k),
        }
    }

    /// The fast version over values: `z[i] = op(x[i])`. The slices must have equal lengths.
    pub fn eval_fast(&self, x: &[f64], z: &mut [f64]) -> Result<()> {
        self.fast_impl::<false, false>(x, z).map(|_| ())
    }

    /// Whether [`eval_fast_free`](Self::eval_fast_free) leaves out the range clamp (as
    /// [`FloatBinary::can_run_free`]; `Abs` and `Negate` have none).
    pub(crate) fn can_run_free(&self) -> bool {
        let k = K::new(&self.format, self.round);
        fast::free_ok(&k)
            && match self.op {
                UnaryOp::Sqrt => fast::level(&k, 25, true) == fast::LVL_NONE,
                UnaryOp::Square => k.p <= 26,
                UnaryOp::Recipro => fast::level(&k, 26, true) == fast::LVL_NONE,
                UnaryOp::ExpAdd(sh) => sh.unsigned_abs() <= 1022,
                UnaryOp::Abs | UnaryOp::Negate => false,
            }
    }

    /// [`eval_fast`](Self::eval_fast) without the range clamp where
    /// [`can_run_free`](Self::can_run_free), as [`FloatBinary::eval_fast_free`].
    pub(crate) fn eval_fast_free(&self, x: &[f64], z: &mut [f64]) -> Result<()> {
        self.fast_impl::<false, true>(x, z).map(|_| ())
    }

    /// [`eval_fast`](Self::eval_fast), and whether some result's magnitude reached the
    /// format's largest, found in the same loop (as [`FloatBinary::eval_fast_max`]); `None`
    /// where the results come from another loop or are patched afterwards.
    pub(crate) fn eval_fast_max(&self, x: &[f64], z: &mut [f64]) -> Result<Option<bool>> {
        self.fast_impl::<true, false>(x, z)
    }

    fn fast_impl<const MAX: bool, const FREE: bool>(
        &self,
        x: &[f64],
        z: &mut [f64],
    ) -> Result<Option<bool>> {
        check_len(self.op.name(), &[x.len(), z.len()])?;
        let f = &self.format;
        let k = K::new(f, self.round);
        let free = |lvl: u8| {
            if FREE && lvl == fast::LVL_NONE && fast::free_ok(&k) {
                fast::LVL_FREE
            } else {
                lvl
            }
        };
        let fixup = |z: &mut [f64]| {
            if k.edge {
                for (&a, r) in x.iter().zip(z.iter_mut()) {
                    if fast::outside_safe(a) || fast::outside_safe(*r) {
                        *r = f.pattern_to_value(self.eval_ref(f.value_to_pattern(a)));
                    }
                }
            }
        };
        let hit = match self.op {
            UnaryOp::Sqrt => {
                let lvl = free(fast::level(&k, 25, true));
                let hit = fast::map1::<MAX>(x, z, &k, lvl, fast::sqrt1);
                fixup(z);
                (!k.edge).then_some(hit)
            }
            UnaryOp::Square => {
                let lvl = free(if k.p > 26 {
                    fast::LVL_FULL
                } else {
                    fast::LVL_NONE
                });
                let hit = fast::map1::<MAX>(x, z, &k, lvl, |a, k, e, r| fast::mul1(a, a, k, e, r));
                fixup(z);
                (!k.edge).then_some(hit)
            }
            UnaryOp::Recipro => {
                let lvl = free(fast::level(&k, 26, true));
                let hit =
                    fast::map1::<MAX>(x, z, &k, lvl, |a, k, e, r| fast::div1(1.0, a, k, e, r));
                fixup(z);
                (!k.edge).then_some(hit)
            }
            UnaryOp::Abs => {
                for (&a, r) in x.iter().zip(z.iter_mut()) {
                    *r = a.abs();
                }
                None
            }
            UnaryOp::Negate => {
                for (&a, r) in x.iter().zip(z.iter_mut()) {
                    *r = 0.0 - a;
                }
                None
            }
            UnaryOp::ExpAdd(sh) if !k.edge && sh.unsigned_abs() <= 1022 => {
                // Exponent widths up to 10: multiplying by 2^sh is exact unless the result
                // leaves binary64's normal range, far outside the format's, where `fin`
                // saturates or flushes.
                let scale = f64::from_bits(((sh + 1023) as u64) << 52);
                Some(fast::map1::<MAX>(
                    x,
                    z,
                    &k,
                    free(fast::LVL_NONE),
                    move |a, k, e, r| {
                        if e == fast::LVL_FREE {
                            // `a * 2^sh` of a `+0.0` is `+0.0`.
                            fast::round0(a * scale, k, r)
                        } else {
                            fast::fin0(a * scale, k, r)
                        }
                    },
                ))
            }
            UnaryOp::ExpAdd(sh) => {
                let (emin, emax) = (f.emin() as i64, f.emax() as i64);
                let max = f.max_value();
                for (&a, r) in x.iter().zip(z.iter_mut()) {
                    let bits = a.to_bits();
                    let e = ((bits >> 52) & 0x7ff) as i64 - 1023 + sh as i64;
                    let moved = f64::from_bits(
                        (bits & !(0x7ffu64 << 52)) | (((e.clamp(-1022, 1023) + 1023) as u64) << 52),
                    );
                    let v = if e > emax {
                        f64::from_bits(max.to_bits() | (bits & (1 << 63)))
                    } else {
                        moved
                    };
                    *r = if e < emin || a == 0.0 { 0.0 } else { v };
                }
                None
            }
        };
        Ok(hit)
    }
}

/// `pg_float_compare` (1 iff `x > y`) and `pg_float_compare_abs` (1 iff `|x| > |y|`): two
/// floats in, a 1-bit flag out (as a `u64` 0 or 1).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct FloatCompare {
    /// Compare magnitudes (`pg_float_compare_abs`).
    pub abs: bool,
    /// The operands' format.
    pub format: Float,
    /// Pipeline stages (the last PGDL argument), for the HDL.
    pub latency: u32,
}

impl FloatCompare {
    /// The unit from PGDL parameters `pg_float_compare[_abs](x, y, f, NFLO, NMAN, NST)`.
    pub fn from_pgdl(abs: bool, nflo: u32, nman: u32, stages: u32) -> Result<FloatCompare> {
        Ok(FloatCompare {
            abs,
            format: pgdl_format(nflo, nman)?,
            latency: stages,
        })
    }

    /// The reference on patterns.
    pub fn eval_ref(&self, x: u128, y: u128) -> u64 {
        if self.abs {
            reference::compare_abs(&self.format, x, y)
        } else {
            reference::compare(&self.format, x, y)
        }
    }

    /// The fast version over values. The slices must have equal lengths.
    pub fn eval_fast(&self, x: &[f64], y: &[f64], flag: &mut [u64]) -> Result<()> {
        let name = if self.abs {
            "pg_float_compare_abs"
        } else {
            "pg_float_compare"
        };
        check_len(name, &[x.len(), y.len(), flag.len()])?;
        crate::simd::dispatch!(if self.abs {
            for ((&a, &b), r) in x.iter().zip(y).zip(flag.iter_mut()) {
                *r = (a.abs() > b.abs()) as u64;
            }
        } else {
            for ((&a, &b), r) in x.iter().zip(y).zip(flag.iter_mut()) {
                *r = (a > b) as u64;
            }
        });
        Ok(())
    }
}

/// `pg_float_accum`: a float accumulator (format `acc`) adding float inputs (format
/// `input`, possibly narrower or wider) in order, each sum rounded once into `acc`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct FloatAccum {
    /// Format of the inputs.
    pub input: Float,
    /// Format of the accumulator.
    pub acc: Float,
    /// The rounding mode of each addition.
    pub round: Round,
    /// Pipeline stages (the last PGDL argument), for the HDL.
    pub latency: u32,
}

impl FloatAccum {
    /// The unit from PGDL parameters `pg_float_accum(x, z, NFLO, NMAN, NACC, NACCMAN, NST[, RM])`
    /// (input word and mantissa widths, accumulator word and mantissa widths).
    pub fn from_pgdl(
        nflo: u32,
        nman: u32,
        nacc: u32,
        naccman: u32,
        stages: u32,
        rm: Option<u32>,
    ) -> Result<FloatAccum> {
        Ok(FloatAccum {
            input: pgdl_format(nflo, nman)?,
            acc: pgdl_format(nacc, naccman)?,
            round: round_of(rm, Round::NearestEven)?,
            latency: stages,
        })
    }

    /// The reference: `acc` (a pattern of `self.acc`) plus every `x` (patterns of
    /// `self.input`), in order.
    pub fn eval_ref(&self, acc: u128, xs: &[u128]) -> u128 {
        xs.iter().fold(acc, |a, &x| {
            reference::accum_step(&self.acc, &self.input, a, x, self.round)
        })
    }

    /// The fast version over values.
    pub fn eval_fast(&self, acc: f64, xs: &[f64]) -> f64 {
        // Sums never need the exp = 11 fix-up: TwoSum is exact down to binary64's subnormals.
        // Nearest-even sums of operands of at most p <= 26 bits need no error term.
        let k = K::new(&self.acc, self.round);
        if k.rne && k.p <= 26 && self.input.precision() <= k.p {
            xs.iter()
                .fold(acc, |a, &x| fast::add1(a, x, &k, fast::LVL_NONE, true))
        } else {
            xs.iter()
                .fold(acc, |a, &x| fast::add1(a, x, &k, fast::LVL_FULL, k.rne))
        }
    }
}

/// `pg_float_fixaccum`: each float input rounded to an integer, its magnitude saturated to
/// the `nfix - 1` bits of a sign-magnitude word of `nfix` bits, and added into a
/// two's-complement accumulator (`acc`) that wraps around.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct FloatFixAccum {
    /// Format of the inputs.
    pub input: Float,
    /// Width of the sign-magnitude word the input is converted to (2 to 64; a value
    /// outside is used as the nearer bound).
    pub nfix: u32,
    /// The accumulator.
    pub acc: Fix,
    /// Rounding of the conversion (PGR's default: truncation).
    pub round: Round,
    /// Pipeline stages (the last PGDL argument), for the HDL.
    pub latency: u32,
}

impl FloatFixAccum {
    /// The unit from PGDL parameters `pg_float_fixaccum(x, z, NFLO, NMAN, NFIX, NACC, NST[, RM])`
    /// (PGR's manual page `pg_float_fixaccum.md`: RM defaults to truncation, NST >= 2).
    pub fn from_pgdl(
        nflo: u32,
        nman: u32,
        nfix: u32,
        nacc: u32,
        stages: u32,
        rm: Option<u32>,
    ) -> Result<FloatFixAccum> {
        if !(2..=64).contains(&nfix) {
            return Err(Error::InvalidParameter {
                primitive: "pg_float_fixaccum",
                reason: format!("NFIX = {nfix}: the sign-magnitude word must be 2 to 64 bits"),
            });
        }
        Ok(FloatFixAccum {
            input: pgdl_format(nflo, nman)?,
            nfix,
            acc: Fix::new(nacc)?,
            round: round_of(rm, Round::Truncate)?,
            latency: stages,
        })
    }

    /// The reference: the accumulator pattern `acc` plus every `x` (patterns), in order.
    pub fn eval_ref(&self, acc: u64, xs: &[u128]) -> u64 {
        xs.iter().fold(self.acc.wrap(acc), |a, &x| {
            reference::fixaccum_step(&self.input, self.nfix, &self.acc, a, x, self.round)
        })
    }

    /// The fast version over values.
    pub fn eval_fast(&self, acc: u64, xs: &[f64]) -> u64 {
        let lim = ((1u64 << (self.nfix.clamp(2, 64) - 1)) - 1) as i64;
        // Compiled for AVX-512 where available: the rounding is then one instruction (the
        // portable build calls the C library's `trunc`); the wrapping sum is associative.
        let sum = crate::simd::dispatch512!(match self.round {
            Round::Truncate => xs.iter().fold(acc, |sum, &x| {
                sum.wrapping_add((x.trunc() as i64).clamp(-lim, lim) as u64)
            }),
            Round::NearestEven => xs.iter().fold(acc, |sum, &x| {
                sum.wrapping_add((x.round_ties_even() as i64).clamp(-lim, lim) as u64)
            }),
        });
        self.acc.wrap(sum)
    }
}

/// `pg_conv_floattofix`: a float to a two's-complement integer of `fix` bits, rounded in
/// mode `round` (default truncation, as PGPG's converter) and saturated to the fix range.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct FloatToFix {
    /// The input format.
    pub format: Float,
    /// The output format.
    pub fix: Fix,
    /// Rounding to an integer.
    pub round: Round,
    /// Pipeline stages (the last PGDL argument), for the HDL.
    pub latency: u32,
}

impl FloatToFix {
    /// The unit from PGDL parameters `pg_conv_floattofix(x, z, NFLO, NMAN, NFIX, NST[, RM])`.
    pub fn from_pgdl(
        nflo: u32,
        nman: u32,
        nfix: u32,
        stages: u32,
        rm: Option<u32>,
    ) -> Result<FloatToFix> {
        Ok(FloatToFix {
            format: pgdl_format(nflo, nman)?,
            fix: Fix::new(nfix)?,
            round: round_of(rm, Round::Truncate)?,
            latency: stages,
        })
    }

    /// The reference on patterns.
    pub fn eval_ref(&self, x: u128) -> u64 {
        reference::float_to_fix(&self.format, &self.fix, x, self.round)
    }

    /// The fast version: values in, fix patterns out. The slices must have equal lengths.
    pub fn eval_fast(&self, x: &[f64], z: &mut [u64]) -> Result<()> {
        check_len("pg_conv_floattofix", &[x.len(), z.len()])?;
        let (lo, hi) = (self.fix.min_value(), self.fix.max_value());
        let mask = self.fix.mask();
        match self.round {
            Round::Truncate => {
                for (&a, r) in x.iter().zip(z.iter_mut()) {
                    *r = ((a.trunc() as i64).clamp(lo, hi) as u64) & mask;
                }
            }
            Round::NearestEven => {
                for (&a, r) in x.iter().zip(z.iter_mut()) {
                    *r = ((a.round_ties_even() as i64).clamp(lo, hi) as u64) & mask;
                }
            }
        }
        Ok(())
    }
}

/// `pg_conv_fixtofloat`: a two's-complement integer of `fix` bits to a float, rounded in
/// mode `round` and saturated.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct FixToFloat {
    /// The input format.
    pub fix: Fix,
    /// The output format.
    pub format: Float,
    /// The rounding mode.
    pub round: Round,
    /// Pipeline stages (the last PGDL argument), for the HDL.
    pub latency: u32,
}

impl FixToFloat {
    /// The unit from PGDL parameters `pg_conv_fixtofloat(x, z, NFIX, NFLO, NMAN, NST[, RM])`.
    pub fn from_pgdl(
        nfix: u32,
        nflo: u32,
        nman: u32,
        stages: u32,
        rm: Option<u32>,
    ) -> Result<FixToFloat> {
        Ok(FixToFloat {
            fix: Fix::new(nfix)?,
            format: pgdl_format(nflo, nman)?,
            round: round_of(rm, Round::NearestEven)?,
            latency: stages,
        })
    }

    /// The reference on patterns.
    pub fn eval_ref(&self, x: u64) -> u128 {
        reference::fix_to_float(&self.fix, &self.format, x, self.round)
    }

    /// The fast version: fix patterns in, values out. The slices must have equal lengths.
    pub fn eval_fast(&self, x: &[u64], z: &mut [f64]) -> Result<()> {
        check_len("pg_conv_fixtofloat", &[x.len(), z.len()])?;
        let k = K::new(&self.format, self.round);
        let shift = 64 - self.fix.bits();
        if self.fix.bits() <= 53 {
            // The integer is exact in binary64: one rounding, no error term.
            for (&p, r) in x.iter().zip(z.iter_mut()) {
                let v = ((p << shift) as i64) >> shift;
                *r = fast::fin0(v as f64, &k, k.rne);
            }
        } else {
            for (&p, r) in x.iter().zip(z.iter_mut()) {
                let v = ((p << shift) as i64) >> shift;
                let hi = v as f64;
                let lo = (v as i128 - hi as i128) as f64;
                *r = fast::fin(hi, lo, &k, k.rne);
            }
        }
        Ok(())
    }
}
