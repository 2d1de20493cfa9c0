//! Log-format addition of magnitudes: [`PgLogUnsignedAdd`] (`pg_log_unsigned_add`, a
//! full table) and [`PgLogUnsignedAddItp`] (`pg_log_unsigned_add_itp`, a table of
//! Chebyshev coefficients with first-order interpolation of the low `NCUT` bits).
//!
//! The datapath they share is described in the [family's documentation](crate::prim::log).

use super::{LogRound, check_len, check_log, mask, rne_shift};
use crate::error::{Error, Result};
use crate::format::Log;
use std::f64::consts::{LN_2, SQRT_2};

/// `F(x) = log2(1 + 2^-x)` in binary64, in PGR's order of operations (PGR writes
/// `pow(2.0, -1.0*x)`; multiplying by -1 is an exact negation).
fn f_plus(x: f64) -> f64 {
    (1.0 + 2f64.powf(-x)).ln() / LN_2
}

/// PGR's full table `T(d) = (int)(2^NMAN * F((d + 0.25) / 2^NMAN) + 0.5)` before masking
/// (with [`LogRound::Nearest`], `F(d / 2^NMAN)`: the exact sum rounded to nearest).
fn ladd_table(d: u64, nman: u32, round: LogRound) -> u64 {
    let scale = (1u64 << nman) as f64;
    let offset = match round {
        LogRound::Pgr => 0.25,
        LogRound::Nearest => 0.0,
    };
    let x = (d as f64 + offset) / scale;
    let mut z = f_plus(x);
    z *= scale;
    (z + 0.5) as u64
}

/// Bits needed for `v` (PGR's `calc_bitlength`: 1 for 0).
fn bit_length(v: u64) -> u32 {
    (64 - v.leading_zeros()).max(1)
}

/// Largest table address width this crate builds (a table of `2^20` entries).
const MAX_TABLE_BITS: u32 = 20;

/// The common datapath, one pair, given the table output for `low` (already masked).
#[inline(always)]
fn add_core(n: u32, tin: u32, x: u64, y: u64, table: impl Fn(u64) -> u64) -> u64 {
    let signx = (x >> (n - 1)) & 1;
    let signy = (y >> (n - 1)) & 1;
    let nzx = (x >> (n - 2)) & 1;
    let nzy = (y >> (n - 2)) & 1;
    let signz = match (nzx, nzy) {
        (0, 0) => 0,
        (0, _) => signy,
        _ => signx,
    };
    let x = if nzx == 0 { 0 } else { x };
    let y = if nzy == 0 { 0 } else { y };
    let x1 = x & mask(n - 1);
    let y1 = y & mask(n - 1);
    let yx = y1.wrapping_sub(x1) & mask(n);
    let xy = x1.wrapping_sub(y1) & mask(n);
    let yx_msb = (yx >> (n - 1)) & 1;
    let (x2, d0) = if yx_msb == 1 {
        (x1, xy & mask(n - 1))
    } else {
        (y1, yx & mask(n - 1))
    };
    let low = d0 & mask(tin);
    let high = d0 >> tin;
    let t = if high == 0 { table(low) } else { 0 };
    (signz << (n - 1)) | ((x2 + t) & mask(n - 1))
}

/// The common datapath over slices, branch-light, with a precomputed table.
#[inline(always)]
fn add_fast(n: u32, tin: u32, table: &[u32], x: &[u64], y: &[u64], z: &mut [u64]) {
    let vmask = mask(n - 1);
    let lmask = mask(tin);
    let tmask = table.len().wrapping_sub(1);
    for (zi, (&a, &b)) in z.iter_mut().zip(x.iter().zip(y)) {
        let sa = (a >> (n - 1)) & 1;
        let sb = (b >> (n - 1)) & 1;
        let ma = ((a >> (n - 2)) & 1).wrapping_neg();
        let mb = ((b >> (n - 2)) & 1).wrapping_neg();
        let signz = (sa & ma) | (sb & mb & !ma);
        let x1 = a & vmask & ma;
        let y1 = b & vmask & mb;
        // Both are below 2^63: the top bit of x1 - y1 says y1 > x1. Select the larger and
        // the absolute difference with masks.
        let diff = x1.wrapping_sub(y1);
        let m = (diff >> 63).wrapping_neg();
        let big = (y1 & m) | (x1 & !m);
        let d = (diff ^ m).wrapping_sub(m);
        // The table has 2^TIN entries: masking the index by its length lets the compiler
        // drop the bounds check.
        let t = u64::from(table[(d & lmask) as usize & tmask])
            & u64::from(d >> tin == 0).wrapping_neg();
        *zi = (signz << (n - 1)) | ((big + t) & vmask);
    }
}

/// The first pass of the split datapath: `z[i]` = the table address of the pair.
#[inline(always)]
fn add_index(n: u32, tin: u32, x: &[u64], y: &[u64], z: &mut [u64]) {
    let vmask = mask(n - 1);
    let lmask = mask(tin);
    for (zi, (&a, &b)) in z.iter_mut().zip(x.iter().zip(y)) {
        let ma = ((a >> (n - 2)) & 1).wrapping_neg();
        let mb = ((b >> (n - 2)) & 1).wrapping_neg();
        let diff = (a & vmask & ma).wrapping_sub(b & vmask & mb);
        let m = (diff >> 63).wrapping_neg();
        *zi = ((diff ^ m).wrapping_sub(m)) & lmask;
    }
}

/// The last pass of the split datapath: `z[i]` holds the table entry of the pair (as
/// [`add_index`] addressed it); the rest as [`add_fast`].
#[inline(always)]
fn add_finish(n: u32, tin: u32, x: &[u64], y: &[u64], z: &mut [u64]) {
    let vmask = mask(n - 1);
    for (zi, (&a, &b)) in z.iter_mut().zip(x.iter().zip(y)) {
        let sa = (a >> (n - 1)) & 1;
        let sb = (b >> (n - 1)) & 1;
        let ma = ((a >> (n - 2)) & 1).wrapping_neg();
        let mb = ((b >> (n - 2)) & 1).wrapping_neg();
        let signz = (sa & ma) | (sb & mb & !ma);
        let x1 = a & vmask & ma;
        let y1 = b & vmask & mb;
        let diff = x1.wrapping_sub(y1);
        let m = (diff >> 63).wrapping_neg();
        let big = (y1 & m) | (x1 & !m);
        let d = (diff ^ m).wrapping_sub(m);
        let t = *zi & u64::from(d >> tin == 0).wrapping_neg();
        *zi = (signz << (n - 1)) | ((big + t) & vmask);
    }
}

/// [`add_fast`] on 32-bit lanes (`n <= 32`, inputs below `2^n`): the same datapath with
/// fewer vector operations (both fields are below `2^31`, so the larger is an unsigned
/// maximum and the difference a signed one; the sign a bitwise select). Not dispatched: the
/// emulator's narrow evaluator runs it inside [`crate::simd`]'s dispatch, where the table
/// loads compile to vector gathers on 32-bit indices.
#[inline(always)]
pub(crate) fn add_narrow(n: u32, tin: u32, table: &[u32], x: &[u32], y: &[u32], z: &mut [u32]) {
    let vmask = mask(n - 1) as u32;
    // Below 2^31 as well (a constant bound), so that the compiler may use gathers on 32-bit
    // signed indices.
    let lmask = mask(tin) as u32 & (u32::MAX >> 1);
    // Exactly 2^TIN entries (`narrow_ok` checks the length): the masked index is then
    // provably in bounds, so the loop has no panic path and vectorises, gathers included.
    let Some(table) = table.get(..=lmask as usize) else {
        z.fill(0);
        return;
    };
    // The non-zero flag (bit n-2) moved to bit 31, and the sign bit.
    let up = 33 - n;
    let sbit = 1u32 << (n - 1);
    let tlen = 1u32 << tin;
    for (zi, (&a, &b)) in z.iter_mut().zip(x.iter().zip(y)) {
        let ma = ((a << up) as i32 >> 31) as u32;
        let mb = ((b << up) as i32 >> 31) as u32;
        let x1 = a & vmask & ma;
        let y1 = b & vmask & mb;
        // PGR's sign: x's if x is non-zero, else y's if y is non-zero, else 0 (bit n-1).
        let sign = (ma & a) | (!ma & mb & b);
        // Both below 2^31: the larger, and the difference's magnitude without overflow.
        let big = x1.max(y1);
        let d = (x1 as i32).wrapping_sub(y1 as i32).unsigned_abs();
        let t = if d < tlen {
            table[(d & lmask) as usize]
        } else {
            0
        };
        *zi = (sign & sbit) | ((big + t) & vmask);
    }
}

/// Both adders over slices: the single pass on the portable level, the split passes with
/// scalar table loads on the AVX levels ([`crate::simd`]).
fn add_slices(n: u32, tin: u32, table: &[u32], x: &[u64], y: &[u64], z: &mut [u64]) {
    crate::simd::with_lookup!(
        add_index(n, tin, x, y, z),
        add_finish(n, tin, x, y, z),
        table,
        z,
        add_fast(n, tin, table, x, y, z)
    );
}

/// The fast path of both adders: lengths checked, then [`add_slices`].
fn table_add_fast(
    name: &'static str,
    n: u32,
    tin: u32,
    table: &[u32],
    x: &[u64],
    y: &[u64],
    z: &mut [u64],
) -> Result<()> {
    check_len(name, &[x.len(), y.len()], z.len())?;
    add_slices(n, tin, table, x, y, z);
    Ok(())
}

/// Whether [`add_narrow`] serves an adder of width `n` with this table.
fn narrow_fits(n: u32, tin: u32, table: &[u32]) -> bool {
    n <= 32 && table.len() == 1 << tin
}

/// `pg_log_unsigned_add(x, y, z, NLOG, NMAN, latency)`: `|x| + |y|` with the full table.
///
/// The table (PGR's generator, `get_LNSimage_Z_div_X_from_LNSimage_X_sub_LNSimage_Y`):
/// `T(d) = (int)(2^NMAN * ln(1 + pow(2, -(d + 0.25) / 2^NMAN)) / ln 2 + 0.5)`, binary64,
/// masked to `TOUT` bits, where `TOUT` is the bit length of `T(0)` (9 for `NMAN = 8`) and
/// the address width `TIN` is the bit length of the first `d` with `T(d) = 0` (12 for
/// `NMAN = 8`: `T(2439)` is the first 0). The datapath is described in the
/// [family's documentation](crate::prim::log).
///
/// Error against exact `log2(2^a + 2^b)` (exact operands, no field overflow): the table is
/// `F` at `d + 0.25` instead of `d` (`|F'| <= 1/2`: `0.125 * 2^-NMAN`), rounded to nearest
/// (`0.5 * 2^-NMAN`), and past the table `F < 0.625 * 2^-NMAN`; so at most
/// `0.625 * 2^-NMAN` in the logarithm, a relative error of the value of at most
/// `2^(0.625 * 2^-NMAN) - 1` (1.69e-3 for `NMAN = 8`).
///
/// With [`LogRound::Nearest`] (PGDL: `pg_log_unsigned_add(x, y, z, NLOG, NMAN, NST, 6)`,
/// a progrape option) the table is `F` at `d` itself, rounded: `max + T(d)` is then the
/// exact sum rounded to nearest, error at most `0.5 * 2^-NMAN` (past the table, `F <
/// 0.5 * 2^-NMAN` too). `TIN` and `TOUT` follow from the table as above (12 and 9 for
/// `NMAN = 8`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PgLogUnsignedAdd {
    log: Log,
    round: LogRound,
    tin: u32,
    tout: u32,
    /// The pipeline latency (PGDL's last argument).
    pub latency: u32,
    table: Vec<u32>,
}

impl PgLogUnsignedAdd {
    /// The adder, in PGDL's argument order.
    pub fn new(nlog: u32, nman: u32, latency: u32) -> Result<PgLogUnsignedAdd> {
        PgLogUnsignedAdd::with_round(nlog, nman, latency, LogRound::Pgr)
    }

    /// The adder with the table option `round`.
    pub fn with_round(
        nlog: u32,
        nman: u32,
        latency: u32,
        round: LogRound,
    ) -> Result<PgLogUnsignedAdd> {
        const NAME: &str = "pg_log_unsigned_add";
        let log = check_log(NAME, nlog, nman)?;
        if !(1..=14).contains(&nman) {
            return Err(Error::InvalidParameter {
                primitive: NAME,
                reason: format!(
                    "NMAN {nman}: the full table is built for 1 to 14 fractional bits \
                     (use pg_log_unsigned_add_itp beyond)"
                ),
            });
        }
        // PGR's generator scans d = 0, 1, ... for the first zero of the table.
        let mut index = 0u64;
        while ladd_table(index, nman, round) != 0 {
            index += 1;
        }
        if index <= 1 {
            return Err(Error::InvalidParameter {
                primitive: NAME,
                reason: format!("NMAN {nman}: the table would be empty"),
            });
        }
        let tin = bit_length(index);
        let tout = bit_length(ladd_table(0, nman, round));
        if nlog <= tin + 1 || tin > MAX_TABLE_BITS {
            return Err(Error::InvalidParameter {
                primitive: NAME,
                reason: format!(
                    "{log}: the {tin}-bit table address leaves no bits above it in the \
                     {}-bit difference (PGR: \"d0_high_part becomes under 0-bit\")",
                    nlog - 1
                ),
            });
        }
        let table = (0..1u64 << tin)
            .map(|d| (ladd_table(d, nman, round) & mask(tout)) as u32)
            .collect();
        Ok(PgLogUnsignedAdd {
            log,
            round,
            tin,
            tout,
            latency,
            table,
        })
    }

    /// The format.
    pub fn log(&self) -> Log {
        self.log
    }

    /// The table option.
    pub fn round(&self) -> LogRound {
        self.round
    }

    /// Table address width `TIN`.
    pub fn table_in_bits(&self) -> u32 {
        self.tin
    }

    /// Table output width `TOUT`.
    pub fn table_out_bits(&self) -> u32 {
        self.tout
    }

    /// The table `T(d)` for `d` in `0..2^TIN`, as the fast path uses it.
    pub fn table(&self) -> &[u32] {
        &self.table
    }

    /// Reference: one pair, step by step as PGR's emulator, the table computed from its
    /// formula.
    pub fn eval_ref(&self, x: u64, y: u64) -> u64 {
        let (nman, tout, round) = (self.log.frac(), self.tout, self.round);
        add_core(self.log.bits(), self.tin, x, y, |d| {
            ladd_table(d, nman, round) & mask(tout)
        })
    }

    /// Fast: `z[i] = eval_ref(x[i], y[i])`, over slices of equal length.
    pub fn eval_fast(&self, x: &[u64], y: &[u64], z: &mut [u64]) -> Result<()> {
        table_add_fast(
            "pg_log_unsigned_add",
            self.log.bits(),
            self.tin,
            &self.table,
            x,
            y,
            z,
        )
    }

    /// Whether [`eval_narrow`](Self::eval_narrow) applies: a width of at most 32 bits.
    pub(crate) fn narrow_ok(&self) -> bool {
        narrow_fits(self.log.bits(), self.tin, &self.table)
    }

    /// The fast path on 32-bit lanes (width at most 32, inputs below `2^NLOG`):
    /// `z[i] = eval_ref(x[i], y[i])` over the common length, not dispatched.
    #[inline(always)]
    pub(crate) fn eval_narrow(&self, x: &[u32], y: &[u32], z: &mut [u32]) {
        add_narrow(self.log.bits(), self.tin, &self.table, x, y, z);
    }
}

/// Bit extension of the coefficient ROMs (fixed to 2 in PGR's generator).
const BIT_EXT: u32 = 2;

/// Safety margin: a binary64 value this close to a rounding boundary might round
/// differently in PGR's `long double` arithmetic.
const MARGIN: f64 = 1e-9;

/// Distance of `v` from the nearest integer (where `(long long)(v)` could flip).
fn boundary_distance(v: f64) -> f64 {
    let f = v - v.floor();
    f.min(1.0 - f)
}

/// The Chebyshev coefficients of one segment, as PGR's `calc_chebyshev_coefficient`:
/// the linear fit through `F` at the two Chebyshev nodes of `[xmin, xmax]`, written as
/// value at `xmin` and (positive) downward slope.
fn chebyshev(xmin: f64, xmax: f64) -> (f64, f64) {
    let x0 = -0.5 * SQRT_2;
    let x1 = 0.5 * SQRT_2;
    let bma = 0.5 * (xmax - xmin);
    let bpa = 0.5 * (xmax + xmin);
    let f0 = f_plus(x0 * bma + bpa);
    let f1 = f_plus(x1 * bma + bpa);
    let cc0 = 0.5 * (f0 + f1);
    let cc1 = 0.5 * SQRT_2 * (f1 - f0);
    // PGR: (-1.0)*cc1/bma; the negation is exact, so -(cc1 / bma) is the same value.
    (cc0 - cc1, -(cc1 / bma))
}

/// The two ROM words of segment `adr`, with the binary64 values before truncation.
fn rom_words(adr: u64, nman: u32, ncut: u32) -> ([i64; 2], [f64; 2]) {
    let scale = (1u64 << nman) as f64;
    let xmin = ((adr << ncut) as f64 + 0.25) / scale;
    let xmax = ((((adr + 1) << ncut) - 1) as f64 + 0.25) / scale;
    let (c0, c1) = chebyshev(xmin, xmax);
    let ext = (1u64 << (nman + BIT_EXT)) as f64;
    let v = [c0 * ext + 0.5, c1 * ext + 0.5];
    ([v[0] as i64, v[1] as i64], v)
}

/// The interpolated table output for the low part `low` of the difference.
fn itp_value(low: u64, nman: u32, ncut: u32) -> u64 {
    let adr = low >> ncut;
    let dx = (low & mask(ncut)) as i64;
    let ([c0, c1], _) = rom_words(adr, nman, ncut);
    let mut f = (c0 - ((c1 * dx) >> nman)) >> BIT_EXT;
    if f < 0 {
        f = 0;
    }
    let mut f = (f as u64) & mask(nman);
    if low == 0 {
        f = 1u64 << nman;
    }
    f
}

/// The centred interpolation's datapath ([`LogRound::Nearest`]): for `low = a << NCUT |
/// dx` and ROM words `[c0, c1]` of row `a`,
/// `v = c0 - rne(c1 * dx, NMAN)`, `f = rne(v, 2)`, clamped to `[0, 2^NMAN]`, and `2^NMAN`
/// when `low == 0` (as PGR's), where `rne(v, s)` is `v / 2^s` rounded to nearest, ties to
/// even ([`rne_shift`]).
fn centred_value(c: [i64; 2], low: u64, nman: u32, ncut: u32) -> u64 {
    if low == 0 {
        return 1u64 << nman;
    }
    let dx = (low & mask(ncut)) as i64;
    let v = c[0] - rne_shift(c[1] * dx, nman);
    rne_shift(v, BIT_EXT).clamp(0, 1i64 << nman) as u64
}

/// `2^NMAN F(d / 2^NMAN)`: the exact table value at `d`, in units of the output's ulp.
fn exact_table(d: u64, nman: u32) -> f64 {
    let scale = (1u64 << nman) as f64;
    scale * f_plus(d as f64 / scale)
}

/// The centred ROM row `adr` ([`LogRound::Nearest`]): the least-squares line through the
/// segment's `2^NCUT` exact values `2^NMAN F(d / 2^NMAN)` (in the ROM's units, `2^-(NMAN +
/// 2)`), then, among the integer words near it (`c0` -4 .. +5, `c1` -8 .. +16 units, `c1 >=
/// 0`; up to `2^(NMAN+1)` units more where `F` is below one ulp, so that the output can
/// switch from 1 to 0 at the right place) whose datapath output ([`centred_value`]) stays
/// within 1 ulp of the exact value at every `d` of the segment, the one whose mean error
/// over the segment is smallest (ties: the smaller sum of squared errors, then the first in
/// that order). At the gravity widths the segments' mean errors are then within 0.043 ulp
/// (the table's mean +0.001 ulp) instead of PGR's -0.23 ulp on average.
fn centred_rom_words(adr: u64, nman: u32, ncut: u32) -> [i64; 2] {
    let n = 1u64 << ncut;
    let ext = (1u64 << BIT_EXT) as f64;
    let t: Vec<f64> = (0..n)
        .map(|dx| exact_table((adr << ncut) + dx, nman))
        .collect();
    let nf = n as f64;
    let mx = (nf - 1.0) / 2.0;
    let my = t.iter().sum::<f64>() * ext / nf;
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for (dx, &ti) in t.iter().enumerate() {
        let dxf = dx as f64 - mx;
        sxy += dxf * (ti * ext - my);
        sxx += dxf * dxf;
    }
    // y = a - b dx in ROM units; c1 = b 2^NMAN.
    let b = -sxy / sxx;
    let a = my + b * mx;
    let (a0, b0) = (a.floor() as i64, (b * (1u64 << nman) as f64).floor() as i64);
    let mut best: Option<(f64, f64, [i64; 2])> = None;
    // Where F is below one ulp the output is a few ones then zeros: the slope places the
    // switch, and may be steep.
    let top = if t[0] < 1.0 {
        b0 + (2i64 << nman)
    } else {
        b0 + 16
    };
    for c1 in (b0 - 8..=top).filter(|&c| c >= 0) {
        for c0 in a0 - 4..=a0 + 5 {
            let c = [c0, c1];
            let (mut sum, mut sq, mut worst) = (0.0f64, 0.0f64, 0.0f64);
            for (dx, &ti) in t.iter().enumerate() {
                let e = centred_value(c, (adr << ncut) | dx as u64, nman, ncut) as f64 - ti;
                sum += e;
                sq += e * e;
                worst = worst.max(e.abs());
            }
            if worst > 1.0 {
                continue;
            }
            let better = match best {
                None => true,
                Some((bs, bq, _)) => sum.abs() < bs || (sum.abs() == bs && sq < bq),
            };
            if better {
                best = Some((sum.abs(), sq, c));
            }
        }
    }
    // The least-squares words themselves if no candidate keeps within 1 ulp (not the case
    // at the widths the tests cover; the bound is then not guaranteed).
    best.map_or(
        [a.round() as i64, (b * (1u64 << nman) as f64).round() as i64],
        |b| b.2,
    )
}

/// `pg_log_unsigned_add_itp(x, y, z, NLOG, NMAN, latency, NCUT)`: `|x| + |y|` with a
/// table of Chebyshev coefficients and first-order interpolation of the low `NCUT` bits
/// of the difference (PGDL's argument order: the latency comes before `NCUT`).
///
/// Exactly PGR's generated emulator (`thamada/PROGRAPE-LinuxDriver`,
/// `progrape/demo/grav1/pg_module.c`, `pg_log_unsigned_add_itp_log17_man8_cut6`, and its
/// generator `generate_c_pg_log_unsigned_add_itp`):
///
/// * ROM rows: the segment count `R` is the first `i` with
///   `(long)(F(i / 2^(NMAN-NCUT)) * 2^NMAN + 0.5) == 0` (39 for `NMAN = 8, NCUT = 6`); the
///   ROM address has `bit_length(R - 1)` bits (6), the table input
///   `TIN = NCUT + bit_length(R - 1)` bits (12).
/// * Row `a` covers `d` in `[a << NCUT, (a+1) << NCUT)`: with
///   `xmin = ((a << NCUT) + 0.25) / 2^NMAN`, `xmax = (((a+1) << NCUT) - 1 + 0.25) / 2^NMAN`,
///   `bma = (xmax - xmin)/2`, `bpa = (xmax + xmin)/2`, `f0 = F(bpa - bma/sqrt 2)`,
///   `f1 = F(bpa + bma/sqrt 2)`, `cc0 = (f0 + f1)/2`, `cc1 = (f1 - f0)/sqrt 2`:
///   `c0 = (long)((cc0 - cc1) * 2^(NMAN+2) + 0.5)`, `c1 = (long)(-cc1/bma * 2^(NMAN+2) + 0.5)`.
/// * Output for `low = a << NCUT | dx`:
///   `f = (c0 - ((c1 * dx) >> NMAN)) >> 2` (arithmetic shifts), 0 if negative, masked to
///   `NMAN` bits, and `2^NMAN` when `low == 0`.
///
/// PGR evaluates the coefficients in `long double`; this crate does it in binary64 and
/// refuses ([`new`](Self::new) fails) a format where any value lies within 1e-9 of a
/// truncation boundary, so the ROM is PGR's bit for bit where it is accepted (checked in
/// the tests against values computed with x87 `long double`).
///
/// Error against exact `log2(2^a + 2^b)` (exact operands, no field overflow), in units of
/// `2^-NMAN` of the logarithm: evaluation at `d + 0.25` (0.125), linear interpolation
/// (`max|F''| w^2 / 16` with `w = 2^(NCUT-NMAN)`, `|F''| <= ln2 / 4`: `0.0108 * 2^(2 NCUT -
/// NMAN)`, 0.173 for `NMAN = 8, NCUT = 6`), rounding of `c0` (0.125) and `c1` (`0.125 *
/// 2^(NCUT - NMAN)`), the two truncations (`[-0.75, +0.25)`): at most
/// `1.0 + 0.0108 * 2^(2 NCUT - NMAN) + 0.125 * 2^(NCUT - NMAN)` (1.204 for the gravity
/// widths), a relative error of the value of at most `2^(that * 2^-NMAN) - 1` (3.27e-3).
///
/// ## The centred option
///
/// PGR's interpolation is biased low: the ROM fits `F` at `d + 0.25`, and the two floor
/// shifts of the datapath, `(c1 * dx) >> NMAN` (which lowers the subtrahend: up to +1 ROM
/// unit) and the final `>> 2` (up to -3 ROM units, -0.375 ulp on average), leave every sum
/// about 0.3 ulp too small (`pgr/src/emu/bias.md`). With [`LogRound::Nearest`] (PGDL:
/// `pg_log_unsigned_add_itp(x, y, z, NLOG, NMAN, NST, NCUT, 6)`, a progrape option) the
/// same ROM shape (rows, address, word count) holds *centred* words (`centred_rom_words`:
/// per segment, the words whose mean error over the segment's `2^NCUT` differences is
/// smallest), both shifts round to nearest with ties to even (an adder with a carry-in
/// each), and the output saturates at `2^NMAN` instead of wrapping (it is `NMAN + 1` bits
/// wide: rounding can reach 1.0 near `d = 0`). The error is within 1 ulp of the logarithm
/// (`2^-NMAN`) at every `d` (checked when the ROM is built); at the gravity widths each
/// segment's mean error is within 0.043 ulp and the whole table's is +0.001 ulp
/// (`pgr/tests/log_round.rs`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PgLogUnsignedAddItp {
    log: Log,
    round: LogRound,
    ncut: u32,
    tin: u32,
    /// The pipeline latency (PGDL's sixth argument).
    pub latency: u32,
    rom: Vec<[i64; 2]>,
    table: Vec<u32>,
}

impl PgLogUnsignedAddItp {
    /// The adder, in PGDL's argument order. `ncut` must be 2 to `nman` (PGR's generator
    /// silently replaces other values by `round(nman / 2)`; this constructor refuses them).
    pub fn new(nlog: u32, nman: u32, latency: u32, ncut: u32) -> Result<PgLogUnsignedAddItp> {
        PgLogUnsignedAddItp::with_round(nlog, nman, latency, ncut, LogRound::Pgr)
    }

    /// The adder with the ROM option `round` (the centred ROM with
    /// [`LogRound::Nearest`]).
    pub fn with_round(
        nlog: u32,
        nman: u32,
        latency: u32,
        ncut: u32,
        round: LogRound,
    ) -> Result<PgLogUnsignedAddItp> {
        const NAME: &str = "pg_log_unsigned_add_itp";
        let log = check_log(NAME, nlog, nman)?;
        if ncut < 2 || ncut > nman {
            return Err(Error::InvalidParameter {
                primitive: NAME,
                reason: format!("NCUT {ncut}: must be 2 to NMAN ({nman})"),
            });
        }
        if nman > 18 {
            return Err(Error::InvalidParameter {
                primitive: NAME,
                reason: format!(
                    "NMAN {nman}: this crate builds the adder up to 18 fractional bits"
                ),
            });
        }
        let refuse = |what: String| Error::InvalidParameter {
            primitive: NAME,
            reason: format!(
                "{log} NCUT {ncut}: {what} lies within {MARGIN:e} of a rounding boundary, \
                 where binary64 cannot be trusted to reproduce PGR's long double table"
            ),
        };
        // ROM rows: the first segment whose start rounds to a zero table value.
        let rows_max = 1u64 << (nlog - 1 - ncut).min(40);
        let scale = (1u64 << nman) as f64;
        let mut rows = rows_max;
        for i in 0..rows_max {
            let x = i as f64 / (1u64 << (nman - ncut)) as f64;
            let v = f_plus(x) * scale + 0.5;
            // Only the comparison with zero matters here: is v just around 1? (PGR's
            // long double matters only for PGR's datapath.)
            if (v - 1.0).abs() < MARGIN && round == LogRound::Pgr {
                return Err(refuse(format!("the ROM length test at segment {i}")));
            }
            if v as i64 == 0 {
                rows = i;
                break;
            }
        }
        let rom_bits = bit_length(rows.saturating_sub(1));
        let tin = ncut + rom_bits;
        if nlog <= tin + 1 || tin > MAX_TABLE_BITS {
            return Err(Error::InvalidParameter {
                primitive: NAME,
                reason: format!(
                    "{log} NCUT {ncut}: the {tin}-bit table address leaves no bits above it \
                     in the {}-bit difference (PGR: \"d0_high_part becomes under 0-bit\")",
                    nlog - 1
                ),
            });
        }
        let mut rom = Vec::with_capacity(1 << rom_bits);
        for a in 0..1u64 << rom_bits {
            match round {
                LogRound::Pgr => {
                    let (w, v) = rom_words(a, nman, ncut);
                    if v.iter().any(|&v| boundary_distance(v) < MARGIN) {
                        return Err(refuse(format!("ROM row {a}")));
                    }
                    rom.push(w);
                }
                LogRound::Nearest => rom.push(centred_rom_words(a, nman, ncut)),
            }
        }
        let table = (0..1u64 << tin)
            .map(|low| match round {
                LogRound::Pgr => itp_value(low, nman, ncut) as u32,
                LogRound::Nearest => {
                    centred_value(rom[(low >> ncut) as usize], low, nman, ncut) as u32
                }
            })
            .collect();
        Ok(PgLogUnsignedAddItp {
            log,
            round,
            ncut,
            tin,
            latency,
            rom,
            table,
        })
    }

    /// The format.
    pub fn log(&self) -> Log {
        self.log
    }

    /// `NCUT`.
    pub fn ncut(&self) -> u32 {
        self.ncut
    }

    /// The ROM option.
    pub fn round(&self) -> LogRound {
        self.round
    }

    /// Table input width `TIN` (ROM address plus `NCUT`).
    pub fn table_in_bits(&self) -> u32 {
        self.tin
    }

    /// The coefficient ROM, `[c0, c1]` per row.
    pub fn rom(&self) -> &[[i64; 2]] {
        &self.rom
    }

    /// The interpolated table output for every `d` in `0..2^TIN`, as the fast path uses it.
    pub fn table(&self) -> &[u32] {
        &self.table
    }

    /// Reference: one pair, step by step as PGR's emulator, the coefficients computed from
    /// their formula on the fly (the centred option: the ROM read and the datapath's
    /// arithmetic done step by step, `centred_value`; the ROM's construction is checked
    /// against its definition in the tests).
    pub fn eval_ref(&self, x: u64, y: u64) -> u64 {
        let (nman, ncut) = (self.log.frac(), self.ncut);
        match self.round {
            LogRound::Pgr => add_core(self.log.bits(), self.tin, x, y, |low| {
                itp_value(low, nman, ncut)
            }),
            LogRound::Nearest => add_core(self.log.bits(), self.tin, x, y, |low| {
                centred_value(self.rom[(low >> ncut) as usize], low, nman, ncut)
            }),
        }
    }

    /// The centred ROM row `adr` computed from its definition (the tests compare it with
    /// [`rom`](Self::rom)); PGR's ROM row for [`LogRound::Pgr`].
    pub fn rom_row_from_definition(&self, adr: u64) -> [i64; 2] {
        let (nman, ncut) = (self.log.frac(), self.ncut);
        match self.round {
            LogRound::Pgr => rom_words(adr, nman, ncut).0,
            LogRound::Nearest => centred_rom_words(adr, nman, ncut),
        }
    }

    /// Fast: `z[i] = eval_ref(x[i], y[i])`, over slices of equal length (the interpolation
    /// is folded into a precomputed table of `2^TIN` entries).
    pub fn eval_fast(&self, x: &[u64], y: &[u64], z: &mut [u64]) -> Result<()> {
        table_add_fast(
            "pg_log_unsigned_add_itp",
            self.log.bits(),
            self.tin,
            &self.table,
            x,
            y,
            z,
        )
    }

    /// Whether [`eval_narrow`](Self::eval_narrow) applies: a width of at most 32 bits.
    pub(crate) fn narrow_ok(&self) -> bool {
        narrow_fits(self.log.bits(), self.tin, &self.table)
    }

    /// The fast path on 32-bit lanes (width at most 32, inputs below `2^NLOG`):
    /// `z[i] = eval_ref(x[i], y[i])` over the common length, not dispatched.
    #[inline(always)]
    pub(crate) fn eval_narrow(&self, x: &[u32], y: &[u32], z: &mut [u32]) {
        add_narrow(self.log.bits(), self.tin, &self.table, x, y, z);
    }
}
