//! Log-format units that work on the logarithm field by integer addition:
//! [`PgLogMulDiv`] (`pg_log_muldiv`), [`PgLogShift`] (`pg_log_shift`) and
//! [`PgLogExpAdd`] (`pg_log_expadd`).

use super::check_len;
use super::{LogRound, mask};
use crate::error::{Error, Result};

/// The operation of [`PgLogMulDiv`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum MulDiv {
    /// `x * y`: the logarithms are added.
    Mul,
    /// `x / y`: the logarithms are subtracted, wrapping around.
    Div,
    /// `x / y` clamped: when `log y > log x` the logarithm of the result is 0 (value 1),
    /// instead of wrapping.
    Sdiv,
}

/// `pg_log_muldiv(MUL|DIV|SDIV, x, y, z, NLOG, latency)`.
///
/// Exactly PGR's generated emulator (`thamada/fpl.05`, `Final/mat/PairWiseErr/pglib.c`,
/// `pg_log_mul_17`, `pg_log_div_17`, `pg_log_sdiv_17`):
///
/// * sign = `sx ^ sy`; non-zero flag = `nzx & nzy` (a zero operand gives a zero, but the
///   logarithm field is computed regardless, and the sign too);
/// * MUL: `(lx + ly) & mask(NLOG-2)`: an overflow of the field wraps around;
/// * DIV: `(lx - ly) & mask(NLOG-2)`: a negative result wraps around;
/// * SDIV: `lx - ly`, or 0 when `ly > lx` (the clamp; the non-zero flag stays set).
///
/// Error: none beyond the operands' (exact in the log domain) while the field does not
/// overflow.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct PgLogMulDiv {
    op: MulDiv,
    nlog: u32,
    /// The pipeline latency (PGDL's last argument).
    pub latency: u32,
}

impl PgLogMulDiv {
    /// The unit, in PGDL's argument order (`nlog` is the total width, 4 to 64).
    pub fn new(op: MulDiv, nlog: u32, latency: u32) -> Result<PgLogMulDiv> {
        if !(4..=64).contains(&nlog) {
            return Err(Error::InvalidParameter {
                primitive: "pg_log_muldiv",
                reason: format!("log width {nlog}: must be 4 to 64 bits"),
            });
        }
        Ok(PgLogMulDiv { op, nlog, latency })
    }

    /// The operation.
    pub fn op(&self) -> MulDiv {
        self.op
    }

    /// The log width in bits.
    pub fn nlog(&self) -> u32 {
        self.nlog
    }

    /// Reference: one pair, as PGR's emulator.
    pub fn eval_ref(&self, x: u64, y: u64) -> u64 {
        let n = self.nlog;
        let sign = ((x >> (n - 1)) & 1) ^ ((y >> (n - 1)) & 1);
        let nonzero = ((x >> (n - 2)) & 1) & ((y >> (n - 2)) & 1);
        let lx = x & mask(n - 2);
        let ly = y & mask(n - 2);
        let lz = match self.op {
            MulDiv::Mul => lx.wrapping_add(ly),
            MulDiv::Div => lx.wrapping_sub(ly),
            // PGR: `_z = _x - _y; if (_y > _x) _z = 0;`, a saturating subtraction.
            MulDiv::Sdiv => lx.saturating_sub(ly),
        } & mask(n - 2);
        (sign << (n - 1)) | (nonzero << (n - 2)) | lz
    }

    /// Fast: `z[i] = eval_ref(x[i], y[i])`, over slices of equal length.
    pub fn eval_fast(&self, x: &[u64], y: &[u64], z: &mut [u64]) -> Result<()> {
        check_len("pg_log_muldiv", &[x.len(), y.len()], z.len())?;
        let n = self.nlog;
        let lmask = mask(n - 2);
        let sbit = 1u64 << (n - 1);
        let nbit = 1u64 << (n - 2);
        crate::simd::dispatch!({
            let it = z.iter_mut().zip(x.iter().zip(y));
            match self.op {
                MulDiv::Mul => {
                    for (zi, (&a, &b)) in it {
                        let flags = ((a ^ b) & sbit) | (a & b & nbit);
                        *zi = flags | ((a & lmask).wrapping_add(b & lmask) & lmask);
                    }
                }
                MulDiv::Div => {
                    for (zi, (&a, &b)) in it {
                        let flags = ((a ^ b) & sbit) | (a & b & nbit);
                        *zi = flags | ((a & lmask).wrapping_sub(b & lmask) & lmask);
                    }
                }
                MulDiv::Sdiv => {
                    for (zi, (&a, &b)) in it {
                        let flags = ((a ^ b) & sbit) | (a & b & nbit);
                        // Both fields are below 2^62: the difference's top bit says lb > la
                        // (a shift and a subtraction instead of a 64-bit compare, for SSE2).
                        let diff = (a & lmask).wrapping_sub(b & lmask);
                        *zi = flags | (diff & (diff >> 63).wrapping_sub(1));
                    }
                }
            }
        });
        Ok(())
    }

    /// Whether [`eval_narrow`](Self::eval_narrow) applies: a width of at most 32 bits.
    pub(crate) fn narrow_ok(&self) -> bool {
        self.nlog <= 32
    }

    /// The fast path on 32-bit lanes (width at most 32, inputs below `2^NLOG`):
    /// `z[i] = eval_ref(x[i], y[i])` over the common length. Not dispatched: the caller
    /// runs it inside [`crate::simd`]'s dispatch, with its neighbours.
    #[inline(always)]
    pub(crate) fn eval_narrow(&self, x: &[u32], y: &[u32], z: &mut [u32]) {
        let n = self.nlog;
        let lmask = mask(n - 2) as u32;
        let sbit = 1u32 << (n - 1);
        let nbit = 1u32 << (n - 2);
        let it = z.iter_mut().zip(x.iter().zip(y));
        match self.op {
            MulDiv::Mul => {
                for (zi, (&a, &b)) in it {
                    let flags = ((a ^ b) & sbit) | (a & b & nbit);
                    *zi = flags | ((a & lmask).wrapping_add(b & lmask) & lmask);
                }
            }
            MulDiv::Div => {
                for (zi, (&a, &b)) in it {
                    let flags = ((a ^ b) & sbit) | (a & b & nbit);
                    *zi = flags | ((a & lmask).wrapping_sub(b & lmask) & lmask);
                }
            }
            MulDiv::Sdiv => {
                for (zi, (&a, &b)) in it {
                    let flags = ((a ^ b) & sbit) | (a & b & nbit);
                    // Both fields are below 2^30: the difference's top bit says lb > la.
                    let diff = (a & lmask).wrapping_sub(b & lmask);
                    *zi = flags | (diff & (diff >> 31).wrapping_sub(1));
                }
            }
        }
    }
}

/// `pg_log_shift(NSHIFT, x, z, NLOG)`: `x^(2^NSHIFT)`, that is square (+1), fourth power
/// (+2), square root (-1) and fourth root (-2). PGDL gives it no latency: it is wiring
/// (`latency` is 0).
///
/// Exactly PGR's generated emulator (`thamada/fpl.05`, `Final/mat/PairWiseErr/pglib.c`,
/// `pg_log_shift_log17_1` and `pg_log_shift_log17_m1`; "nshift must be 2, 1, -1 or -2"):
/// the output is `NLOG-1` bits wide, **the sign is dropped** (bit `NLOG-1` is 0), the
/// non-zero flag is kept, and the logarithm field is `(l << NSHIFT) & mask(NLOG-2)` (the
/// top bits are lost: an overflow of the field wraps) or `l >> -NSHIFT` (the low bits are
/// dropped: truncation, never rounding).
///
/// Error: squaring is exact while the field does not overflow; the square root drops the
/// lowest bit of the logarithm, a relative error in `[0, 1 - 2^(-2^-(NMAN+1)))`
/// (below 1.36e-3 for `NMAN = 8`), the fourth root twice that (the value is never above the
/// exact one).
///
/// With [`LogRound::Nearest`] (PGDL: `pg_log_shift(N, x, z, NLOG, NST, 6)`, a progrape
/// option) a root rounds instead: `l / 2^-NSHIFT` to nearest, ties to even (the exact
/// square root of an odd field is a tie; ties to even round half of them up), one
/// incrementer on the shifted field (the result is below `2^(NLOG-3) + 1`, so it fits).
/// The log error is then at most half an ulp (`2^-(NMAN+1)`), with mean zero over the
/// field's parities. Squares are exact and unchanged.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct PgLogShift {
    nshift: i32,
    nlog: u32,
    round: LogRound,
    /// The pipeline latency: 0 (PGDL's call has none).
    pub latency: u32,
}

impl PgLogShift {
    /// The unit, in PGDL's argument order (PGR's datapath).
    pub fn new(nshift: i32, nlog: u32) -> Result<PgLogShift> {
        PgLogShift::with_round(nshift, nlog, LogRound::Pgr)
    }

    /// The unit with the rounding option `round`.
    pub fn with_round(nshift: i32, nlog: u32, round: LogRound) -> Result<PgLogShift> {
        const NAME: &str = "pg_log_shift";
        if !matches!(nshift, -2 | -1 | 1 | 2) {
            return Err(Error::InvalidParameter {
                primitive: NAME,
                reason: format!("shift {nshift}: PGR allows 2, 1, -1 or -2"),
            });
        }
        if !(4..=64).contains(&nlog) {
            return Err(Error::InvalidParameter {
                primitive: NAME,
                reason: format!("log width {nlog}: must be 4 to 64 bits"),
            });
        }
        Ok(PgLogShift {
            nshift,
            nlog,
            round,
            latency: 0,
        })
    }

    /// The shift.
    pub fn nshift(&self) -> i32 {
        self.nshift
    }

    /// The rounding option.
    pub fn round(&self) -> LogRound {
        self.round
    }

    /// The log width in bits.
    pub fn nlog(&self) -> u32 {
        self.nlog
    }

    /// Reference: one value, as PGR's emulator (or, with [`LogRound::Nearest`], the root
    /// rounded: the quotient, plus one when the dropped bits are above half, or exactly
    /// half and the quotient odd).
    pub fn eval_ref(&self, x: u64) -> u64 {
        let n = self.nlog;
        let nonzero = (x >> (n - 2)) & 1;
        let body = x & mask(n - 2);
        let shifted = if self.nshift > 0 {
            body << self.nshift
        } else {
            let s = (-self.nshift) as u32;
            let q = body >> s;
            match self.round {
                LogRound::Pgr => q,
                LogRound::Nearest => {
                    let rem = body & mask(s);
                    let half = 1u64 << (s - 1);
                    if rem > half || (rem == half && q & 1 == 1) {
                        q + 1
                    } else {
                        q
                    }
                }
            }
        };
        ((nonzero << (n - 2)) | (shifted & mask(n - 2))) & mask(n - 1)
    }

    /// Fast: `z[i] = eval_ref(x[i])`, over slices of equal length.
    pub fn eval_fast(&self, x: &[u64], z: &mut [u64]) -> Result<()> {
        check_len("pg_log_shift", &[x.len()], z.len())?;
        let n = self.nlog;
        let lmask = mask(n - 2);
        let nbit = 1u64 << (n - 2);
        crate::simd::dispatch!({
            if self.nshift > 0 {
                let s = self.nshift as u32;
                for (zi, &a) in z.iter_mut().zip(x) {
                    *zi = (a & nbit) | ((a << s) & lmask);
                }
            } else if self.round == LogRound::Nearest {
                let s = (-self.nshift) as u32;
                let bias = (1u64 << (s - 1)) - 1;
                for (zi, &a) in z.iter_mut().zip(x) {
                    let l = a & lmask;
                    // Ties to even: the carry-in is the quotient's lowest bit.
                    *zi = (a & nbit) | ((l + bias + ((l >> s) & 1)) >> s);
                }
            } else {
                let s = (-self.nshift) as u32;
                for (zi, &a) in z.iter_mut().zip(x) {
                    *zi = (a & nbit) | ((a & lmask) >> s);
                }
            }
        });
        Ok(())
    }

    /// Whether [`eval_narrow`](Self::eval_narrow) applies: a width of at most 32 bits.
    pub(crate) fn narrow_ok(&self) -> bool {
        self.nlog <= 32
    }

    /// The fast path on 32-bit lanes (width at most 32, inputs below `2^NLOG`), not
    /// dispatched (see [`PgLogMulDiv::eval_narrow`]).
    #[inline(always)]
    pub(crate) fn eval_narrow(&self, x: &[u32], z: &mut [u32]) {
        let n = self.nlog;
        let lmask = mask(n - 2) as u32;
        let nbit = 1u32 << (n - 2);
        if self.nshift > 0 {
            let s = self.nshift as u32;
            for (zi, &a) in z.iter_mut().zip(x) {
                *zi = (a & nbit) | ((a << s) & lmask);
            }
        } else if self.round == LogRound::Nearest {
            let s = (-self.nshift) as u32;
            let bias = (1u32 << (s - 1)) - 1;
            for (zi, &a) in z.iter_mut().zip(x) {
                let l = a & lmask;
                *zi = (a & nbit) | ((l + bias + ((l >> s) & 1)) >> s);
            }
        } else {
            let s = (-self.nshift) as u32;
            for (zi, &a) in z.iter_mut().zip(x) {
                *zi = (a & nbit) | ((a & lmask) >> s);
            }
        }
    }
}

/// `pg_log_expadd(x, z, NEXAD, NLOG, NMAN, latency)`: `x * 2^NEXAD`, by adding `NEXAD` to
/// the integer part of the logarithm.
///
/// Exactly PGR's generated emulator (`thamada/PROGRAPE-LinuxDriver`,
/// `progrape/demo/grav1/pg_module.c`, `pg_log_expadd_m31_17_8`, "8-bit signed arithmetic",
/// "it doesn't treat overflow"): with `E = NLOG-2-NMAN` integer bits, the sum
/// `(e + NEXAD) mod 2^(E+1)` is formed in `E+1` bits; its low `E` bits are the new integer
/// part, and when bit `E` is set the non-zero flag is cleared (underflow flushes to zero).
/// Because the sum is read as a signed `E+1`-bit number, a positive `NEXAD` that carries the
/// integer part past `2^E - 1` also sets bit `E` and so also flushes to zero. Sign and
/// fraction pass unchanged (also when flushed).
///
/// Error: none (a scaling by a power of two) unless it flushes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct PgLogExpAdd {
    nexad: i32,
    nlog: u32,
    nman: u32,
    /// The pipeline latency (PGDL's last argument).
    pub latency: u32,
}

impl PgLogExpAdd {
    /// The unit, in PGDL's argument order. `|nexad|` must be below `2^E`.
    pub fn new(nexad: i32, nlog: u32, nman: u32, latency: u32) -> Result<PgLogExpAdd> {
        const NAME: &str = "pg_log_expadd";
        let log = super::check_log(NAME, nlog, nman)?;
        let e = log.int_bits();
        if e < 31 && i64::from(nexad).unsigned_abs() >= 1u64 << e {
            return Err(Error::InvalidParameter {
                primitive: NAME,
                reason: format!(
                    "NEXAD {nexad}: {log} has {e} integer bits, so |NEXAD| must be below {}",
                    1u64 << e
                ),
            });
        }
        Ok(PgLogExpAdd {
            nexad,
            nlog,
            nman,
            latency,
        })
    }

    /// The exponent added.
    pub fn nexad(&self) -> i32 {
        self.nexad
    }

    /// The log width and mantissa (fraction) bits.
    pub fn widths(&self) -> (u32, u32) {
        (self.nlog, self.nman)
    }

    /// Reference: one value, as PGR's emulator.
    pub fn eval_ref(&self, x: u64) -> u64 {
        let (n, m) = (self.nlog, self.nman);
        let e = n - 2 - m;
        let sign = (x >> (n - 1)) & 1;
        let nonzero = (x >> (n - 2)) & 1;
        let expx = (x >> m) & mask(e);
        let man = x & mask(m);
        let eadd = (i64::from(self.nexad) as u64) & mask(e + 1);
        let expz0 = (expx + eadd) & mask(e + 1);
        let expz = expz0 & mask(e);
        let underflow = (expz0 >> e) & 1;
        let nonzero = if underflow == 1 { 0 } else { nonzero };
        (sign << (n - 1)) | (nonzero << (n - 2)) | (expz << m) | man
    }

    /// Fast: `z[i] = eval_ref(x[i])`, over slices of equal length.
    pub fn eval_fast(&self, x: &[u64], z: &mut [u64]) -> Result<()> {
        check_len("pg_log_expadd", &[x.len()], z.len())?;
        let (n, m) = (self.nlog, self.nman);
        let e = n - 2 - m;
        let eadd = ((i64::from(self.nexad) as u64) & mask(e + 1)) << m;
        let keep = (1u64 << (n - 1)) | mask(m);
        let field = mask(e + 1) << m;
        let flag = 1u64 << (n - 2);
        crate::simd::dispatch!({
            for (zi, &a) in z.iter_mut().zip(x) {
                // The integer part and the non-zero flag sit side by side: adding into the
                // E+1 bits starting at the integer part leaves the underflow bit where the
                // flag is, and the flag survives only if both it and the sum's top bit say so.
                let sum = ((a & (mask(e) << m)) + eadd) & field;
                let nz = a & flag & !sum;
                *zi = (a & keep) | (sum & !flag) | nz;
            }
        });
        Ok(())
    }

    /// Whether [`eval_narrow`](Self::eval_narrow) applies: a width of at most 32 bits.
    pub(crate) fn narrow_ok(&self) -> bool {
        self.nlog <= 32
    }

    /// The fast path on 32-bit lanes (width at most 32, inputs below `2^NLOG`), not
    /// dispatched (see [`PgLogMulDiv::eval_narrow`]); the steps of
    /// [`eval_fast`](Self::eval_fast).
    #[inline(always)]
    pub(crate) fn eval_narrow(&self, x: &[u32], z: &mut [u32]) {
        let (n, m) = (self.nlog, self.nman);
        let e = n - 2 - m;
        let eadd = (((i64::from(self.nexad) as u64) & mask(e + 1)) << m) as u32;
        let keep = ((1u64 << (n - 1)) | mask(m)) as u32;
        let field = (mask(e + 1) << m) as u32;
        let ifield = (mask(e) << m) as u32;
        let flag = 1u32 << (n - 2);
        for (zi, &a) in z.iter_mut().zip(x) {
            let sum = ((a & ifield) + eadd) & field;
            let nz = a & flag & !sum;
            *zi = (a & keep) | (sum & !flag) | nz;
        }
    }
}
