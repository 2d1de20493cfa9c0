//! Primitives on two's-complement fixed point ([`Fix`](crate::format::Fix)):
//! [`PgFixAddSub`] (`pg_fix_addsub`), [`PgFixMult`] (`pg_fix_mult`) and [`PgFixAccum`]
//! (`pg_fix_accum`).
//!
//! | primitive | PGDL call | output | error |
//! |---|---|---|---|
//! | [`PgFixAddSub`] | `pg_fix_addsub(ADD\|SUB, x, y, z, NBIT, lat)` | `fix(NBIT)` | exact modulo `2^NBIT` |
//! | [`PgFixMult`] | `pg_fix_mult(x, y, z, NX, NY, NZ, lat)` | `fix(NZ)` | exact modulo `2^NZ` |
//! | [`PgFixAccum`] | `pg_fix_accum(x, s, NFOR, NACC, lat)` | `fix(NACC)` | exact modulo `2^NACC` |

use crate::error::{Error, Result};
use crate::prim::log::check_len;
use crate::prim::log::mask;

/// The operation of [`PgFixAddSub`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum AddSub {
    /// `x + y`.
    Add,
    /// `x - y`.
    Sub,
}

fn check_width(primitive: &'static str, what: &str, n: u32, min: u32) -> Result<()> {
    if !(min..=64).contains(&n) {
        return Err(Error::InvalidParameter {
            primitive,
            reason: format!("{what} {n}: must be {min} to 64 bits"),
        });
    }
    Ok(())
}

/// `pg_fix_addsub(ADD|SUB, x, y, z, NBIT, latency)`: `z = x +/- y` modulo `2^NBIT`, as
/// PGR's emulator (`thamada/fpl.05`, `Final/mat/PairWiseErr/pglib.c`, `pg_fix_sub_32`:
/// unsigned arithmetic masked to `NBIT` bits). Two's complement and unsigned patterns give
/// the same bits, so GRAPE's unsigned positions subtract to the wrapped separation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct PgFixAddSub {
    op: AddSub,
    nbit: u32,
    /// The pipeline latency (PGDL's last argument).
    pub latency: u32,
}

impl PgFixAddSub {
    /// The unit, in PGDL's argument order (`nbit` 1 to 64).
    pub fn new(op: AddSub, nbit: u32, latency: u32) -> Result<PgFixAddSub> {
        check_width("pg_fix_addsub", "width", nbit, 1)?;
        Ok(PgFixAddSub { op, nbit, latency })
    }

    /// The operation.
    pub fn op(&self) -> AddSub {
        self.op
    }

    /// The width in bits.
    pub fn nbit(&self) -> u32 {
        self.nbit
    }

    /// Reference: one pair.
    pub fn eval_ref(&self, x: u64, y: u64) -> u64 {
        let m = mask(self.nbit);
        let (x, y) = (x & m, y & m);
        let z = match self.op {
            AddSub::Add => x.wrapping_add(y),
            AddSub::Sub => x.wrapping_sub(y),
        };
        z & m
    }

    /// Fast: `z[i] = eval_ref(x[i], y[i])`, over slices of equal length.
    pub fn eval_fast(&self, x: &[u64], y: &[u64], z: &mut [u64]) -> Result<()> {
        check_len("pg_fix_addsub", &[x.len(), y.len()], z.len())?;
        let m = mask(self.nbit);
        crate::simd::dispatch!({
            let it = z.iter_mut().zip(x.iter().zip(y));
            match self.op {
                AddSub::Add => it.for_each(|(zi, (&a, &b))| *zi = a.wrapping_add(b) & m),
                AddSub::Sub => it.for_each(|(zi, (&a, &b))| *zi = a.wrapping_sub(b) & m),
            }
        });
        Ok(())
    }

    /// Whether [`eval_narrow`](Self::eval_narrow) applies: a width of at most 32 bits.
    pub(crate) fn narrow_ok(&self) -> bool {
        self.nbit <= 32
    }

    /// The fast path on 32-bit lanes (width at most 32, inputs below `2^width`):
    /// `z[i] = eval_ref(x[i], y[i])` over the common length. Not dispatched: the caller
    /// runs it inside [`crate::simd`]'s dispatch, with its neighbours.
    #[inline(always)]
    pub(crate) fn eval_narrow(&self, x: &[u32], y: &[u32], z: &mut [u32]) {
        let m = mask(self.nbit) as u32;
        let it = z.iter_mut().zip(x.iter().zip(y));
        match self.op {
            AddSub::Add => it.for_each(|(zi, (&a, &b))| *zi = a.wrapping_add(b) & m),
            AddSub::Sub => it.for_each(|(zi, (&a, &b))| *zi = a.wrapping_sub(b) & m),
        }
    }
}

/// `pg_fix_mult(x, y, z, NX, NY, NZ, latency)`: the signed product of `fix(NX)` and
/// `fix(NY)`, kept modulo `2^NZ` (the low `NZ` bits of the exact `NX + NY`-bit product;
/// `NZ >= NX + NY` loses nothing).
///
/// PGR lists `pg_fix_mult` (the FPL 2005 paper's table of modules) but no generated
/// emulator of it was found in the public sources, so this definition (integer product,
/// wrap-around, no rounding) is this crate's; a scaled product is a multiply followed by
/// the pipeline's own shift.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct PgFixMult {
    nx: u32,
    ny: u32,
    nz: u32,
    /// The pipeline latency (PGDL's last argument).
    pub latency: u32,
}

fn sign_extend(v: u64, n: u32) -> i64 {
    ((v << (64 - n)) as i64) >> (64 - n)
}

impl PgFixMult {
    /// The unit, in argument order `NX, NY, NZ, latency` (each width 1 to 64).
    pub fn new(nx: u32, ny: u32, nz: u32, latency: u32) -> Result<PgFixMult> {
        const NAME: &str = "pg_fix_mult";
        check_width(NAME, "x width", nx, 1)?;
        check_width(NAME, "y width", ny, 1)?;
        check_width(NAME, "z width", nz, 1)?;
        Ok(PgFixMult {
            nx,
            ny,
            nz,
            latency,
        })
    }

    /// Reference: one pair, through the exact 128-bit product.
    pub fn eval_ref(&self, x: u64, y: u64) -> u64 {
        let p = i128::from(sign_extend(x, self.nx)) * i128::from(sign_extend(y, self.ny));
        (p as u64) & mask(self.nz)
    }

    /// Fast: `z[i] = eval_ref(x[i], y[i])`, over slices of equal length. The low 64 bits
    /// of a product only depend on the low 64 bits of the factors: one wrapping multiply.
    pub fn eval_fast(&self, x: &[u64], y: &[u64], z: &mut [u64]) -> Result<()> {
        check_len("pg_fix_mult", &[x.len(), y.len()], z.len())?;
        let (sx, sy, m) = (64 - self.nx, 64 - self.ny, mask(self.nz));
        crate::simd::dispatch!({
            for (zi, (&a, &b)) in z.iter_mut().zip(x.iter().zip(y)) {
                let a = (((a << sx) as i64) >> sx) as u64;
                let b = (((b << sy) as i64) >> sy) as u64;
                *zi = a.wrapping_mul(b) & m;
            }
        });
        Ok(())
    }

    /// Whether [`eval_narrow`](Self::eval_narrow) applies: all widths at most 32 bits.
    pub(crate) fn narrow_ok(&self) -> bool {
        self.nx <= 32 && self.ny <= 32 && self.nz <= 32
    }

    /// The fast path on 32-bit lanes (widths at most 32, inputs below `2^width`): the low
    /// `NZ <= 32` bits of the product are those of the 32-bit wrapping product.
    #[inline(always)]
    pub(crate) fn eval_narrow(&self, x: &[u32], y: &[u32], z: &mut [u32]) {
        let (sx, sy, m) = (32 - self.nx, 32 - self.ny, mask(self.nz) as u32);
        for (zi, (&a, &b)) in z.iter_mut().zip(x.iter().zip(y)) {
            let a = (((a << sx) as i32) >> sx) as u32;
            let b = (((b << sy) as i32) >> sy) as u32;
            *zi = a.wrapping_mul(b) & m;
        }
    }
}

/// `pg_fix_accum(x, s, NFOR, NACC, latency)`: adds a sign-magnitude `NFOR`-bit input (sign
/// in bit `NFOR-1`, magnitude in the bits below, as [`PgConvLtoF`] produces it) to an
/// `NACC`-bit two's-complement accumulator, modulo `2^NACC`.
///
/// Exactly PGR's emulator (`thamada/fpl.05`, `Final/mat/PairWiseErr/pglib.c`,
/// `pg_fix_accum_f57_s64`): `s += |x|` or `s -= |x|` by the sign bit, masked to `NACC`
/// bits; a negative zero (sign set, magnitude 0) leaves `s` unchanged.
///
/// [`PgConvLtoF`]: crate::prim::log::PgConvLtoF
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct PgFixAccum {
    nfor: u32,
    nacc: u32,
    /// The pipeline latency (PGDL's last argument).
    pub latency: u32,
}

impl PgFixAccum {
    /// The unit, in PGDL's argument order (`nfor` 2 to 64, `nacc` 1 to 64).
    pub fn new(nfor: u32, nacc: u32, latency: u32) -> Result<PgFixAccum> {
        const NAME: &str = "pg_fix_accum";
        check_width(NAME, "input width", nfor, 2)?;
        check_width(NAME, "accumulator width", nacc, 1)?;
        Ok(PgFixAccum {
            nfor,
            nacc,
            latency,
        })
    }

    /// The input width `NFOR`.
    pub fn nfor(&self) -> u32 {
        self.nfor
    }

    /// The accumulator width `NACC`.
    pub fn nacc(&self) -> u32 {
        self.nacc
    }

    /// Reference: the accumulator `s` after adding one input `x`.
    pub fn eval_ref(&self, x: u64, s: u64) -> u64 {
        let sign = (x >> (self.nfor - 1)) & 1;
        let magnitude = x & mask(self.nfor - 1);
        let s = s & mask(self.nacc);
        let s = if sign == 0 {
            s.wrapping_add(magnitude)
        } else {
            s.wrapping_sub(magnitude)
        };
        s & mask(self.nacc)
    }

    /// Fast: the accumulator `s` after adding every input of `x`, in order.
    pub fn eval_fast(&self, x: &[u64], s: u64) -> u64 {
        let fmask = mask(self.nfor - 1);
        let shift = self.nfor - 1;
        // Wrapping addition is associative: sum the signed terms, mask once.
        let sum = crate::simd::dispatch!({
            x.iter().fold(0u64, |acc, &v| {
                let neg = ((v >> shift) & 1).wrapping_neg();
                acc.wrapping_add(((v & fmask) ^ neg).wrapping_sub(neg))
            })
        });
        s.wrapping_add(sum) & mask(self.nacc)
    }

    /// [`eval_fast`](Self::eval_fast) on inputs of any unsigned lane type, not dispatched
    /// (the caller runs it inside [`crate::simd`]'s dispatch).
    #[inline(always)]
    pub(crate) fn eval_narrow<T: Copy + Into<u64>>(&self, x: &[T], s: u64) -> u64 {
        let fmask = mask(self.nfor - 1);
        let shift = self.nfor - 1;
        let sum = x.iter().fold(0u64, |acc, &v| {
            let v: u64 = v.into();
            let neg = ((v >> shift) & 1).wrapping_neg();
            acc.wrapping_add(((v & fmask) ^ neg).wrapping_sub(neg))
        });
        s.wrapping_add(sum) & mask(self.nacc)
    }
}
