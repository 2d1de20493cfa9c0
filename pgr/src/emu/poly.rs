//! Small lookup tables as polynomials in registers: the AVX2 kernels' replacement for
//! `vpgatherdd` where a unit's table is the rounding of a smooth function.
//!
//! Why: a `perf` profile of `gravity_g5` on an AMD EPYC (Zen 3, AVX2) put 77 % of the
//! narrow evaluator's time in its three table-driven units, whose ten 8-lane gathers per 8
//! pairs cost about as much as ten simple vector operations each (a `vpgatherdd ymm` ran at
//! 3.4 ns against 0.35-0.45 ns for a `vpermd`, `vmulps` or `vpsllvq` on this machine). The
//! `pg_conv_ltof` table (`2^NMAN | T(m)`, `T(m)` PGR's rounding of `2^NMAN (2^(m/2^NMAN) -
//! 1)`) and the `pg_conv_ftol` table (PGR's rounding of `2^NMAN log2(1 + (a + 1/2) /
//! 2^(NMAN+2))`) are such roundings: a polynomial of degree 4 (ltof) or 6 (ftol) in
//! binary32, truncated to an integer, gives every entry of the `NMAN = 8` tables.
//!
//! Measured: **not faster** there. The narrow evaluator's unit loops overlap a gather with
//! the 25 - 36 other vector operations of their unit, so the 14 operations of the degree-4
//! polynomial cost more than the gather they replace (`gravity_g5`: 0.95 - 1.01 of the
//! gathering loops, alternating runs of `cargo bench -p pgr --bench emulator`), and in
//! the fused kernel, which is bound by the latency of its chain of table units, the
//! polynomial's latency is no shorter than a gather's. So the kernels gather by default
//! and the polynomials are an option (`PGR_TABLES=poly`), kept exact and tested, for
//! processors where gathers cost more.
//!
//! A `PolyTable` is found once per unit when the emulator is built (`PolyTable::fit`):
//! a least-squares fit in binary64 to the unit's unrounded values, coefficients rounded to
//! binary32, then **every entry** of the table recomputed with the binary32 arithmetic the
//! vector code does (`PolyTable::eval`, the plain twin) and compared with the table; one
//! entry off and that degree is refused (the next is tried; past `MAX_DEG`, or for tables
//! of more than `MAX_LEN` entries, there is no polynomial and the kernels gather). So the
//! polynomial equals the table on its whole domain by exhaustion, not by an error bound.
//!
//! The arithmetic is plain IEEE binary32 `*` and `+` (round to nearest, no FMA: on Zen the
//! separate multiply and add issue to four pipes, as fast as FMA on two), and a truncating
//! conversion to `i32`; the vector code (`lanes_avx2::poly_step`) does the same operations
//! in the same order on 8 lanes, so its results are the twin's bit for bit (the tests run
//! both over every entry).
//!
//! How the AVX2 kernels read their tables is a process-wide choice, [`Lookup`]
//! (`PGR_TABLES=gather|loads|poly`, read once, or [`set_lookup`]): `vpgatherdd` (the
//! default: the fastest of the three on the benchmark machine, an AMD EPYC; see
//! `docs/host-performance.md`), eight scalar loads, or these polynomials where a table has
//! one (gathers elsewhere); all give the same bits.

use std::cell::Cell;
use std::sync::atomic::{AtomicU8, Ordering};

use super::bind::Unit;

/// How the AVX2 kernels read a unit's table (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Lookup {
    /// Eight scalar loads, the lanes then put together (`PGR_TABLES=loads`).
    Loads,
    /// One `vpgatherdd` (`PGR_TABLES=gather`, the default).
    Gather,
    /// The table's polynomial where it has one, else gathers (`PGR_TABLES=poly`).
    Poly,
}

/// 0: not read yet, else `1 + Lookup as u8`.
static LOOKUP: AtomicU8 = AtomicU8::new(0);

/// Sets how the AVX2 kernels read their tables for every later run in this process; for
/// benchmarks and tests that compare the ways.
pub fn set_lookup(l: Lookup) {
    LOOKUP.store(1 + l as u8, Ordering::Relaxed);
}

thread_local! {
    /// A per-thread choice set by [`force_lookup`] (0: none).
    static FORCED: Cell<u8> = const { Cell::new(0) };
}

/// Sets how the AVX2 kernels read their tables on the calling thread only (`None`: as the
/// process says), for tests that run every way side by side. Threads spawned by the
/// emulator do not inherit it: use one thread when it matters.
pub fn force_lookup(l: Option<Lookup>) {
    FORCED.with(|c| c.set(l.map_or(0, |l| 1 + l as u8)));
}

/// How the AVX2 kernels read their tables ([`force_lookup`], else [`set_lookup`], else
/// `PGR_TABLES`, else [`Lookup::Gather`]).
pub fn lookup() -> Lookup {
    match FORCED.with(Cell::get) {
        0 => {}
        1 => return Lookup::Loads,
        2 => return Lookup::Gather,
        _ => return Lookup::Poly,
    }
    match LOOKUP.load(Ordering::Relaxed) {
        1 => Lookup::Loads,
        2 => Lookup::Gather,
        3 => Lookup::Poly,
        _ => {
            let l = match std::env::var("PGR_TABLES").ok().as_deref() {
                Some("loads") => Lookup::Loads,
                Some("poly") => Lookup::Poly,
                _ => Lookup::Gather,
            };
            set_lookup(l);
            l
        }
    }
}

/// Highest degree tried.
pub(in crate::emu) const MAX_DEG: usize = 8;

/// Largest table fitted (entries).
pub(in crate::emu) const MAX_LEN: usize = 4096;

/// A table `T` of `2^k` entries computed as `T(i) = base + slope * i + trunc(p(t))` with
/// `t = i * 2^-k - offset` (exact in binary32; `offset` is 1/2 but where a caller asks for
/// another) and `p` a binary32 polynomial evaluated by Horner's rule; equal to the table at
/// every `i` (checked when it is made).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(in crate::emu) struct PolyTable {
    /// Horner coefficients, highest degree first, padded in front with zeros to
    /// `MAX_DEG + 1` (a zero leading coefficient leaves Horner's result unchanged: `0 * t
    /// + c = c` exactly).
    pub(in crate::emu) c: [f32; MAX_DEG + 1],
    /// The degree: the first `MAX_DEG - deg` coefficients are zero.
    pub(in crate::emu) deg: usize,
    /// `2^-k`.
    pub(in crate::emu) scale: f32,
    /// `t = i * scale - offset`: 1/2 (`t` in `[-1/2, 1/2)`) from [`PolyTable::fit`], 1/2
    /// or -1 from [`PolyTable::fit_fma`].
    pub(in crate::emu) offset: f32,
    /// The integer part: `base + slope * i`.
    pub(in crate::emu) base: i32,
    pub(in crate::emu) slope: i32,
    /// Horner's steps as fused multiply-adds (one rounding each: [`f32::mul_add`], the
    /// vector `vfmadd`) instead of a rounded product and a rounded sum.
    pub(in crate::emu) fma: bool,
}

impl PolyTable {
    /// The polynomial of `table` (`2^k` entries, `1 <= k <= 12`), fitted to `exact(i)`, a
    /// real value whose floor is `table[i]` (the unit's value before its rounding), or
    /// `None` when no degree up to [`MAX_DEG`] reproduces every entry.
    pub(in crate::emu) fn fit(table: &[u32], exact: impl Fn(u64) -> f64) -> Option<PolyTable> {
        PolyTable::fit_by(table, exact, false, 0.5)
    }

    /// [`PolyTable::fit`] for Horner's rule by fused multiply-adds (`fma` set), in `t = i *
    /// 2^-k - offset` (`offset` 1/2 or -1: `t` in `[-1/2, 1/2)` or `[1, 2)`, exact in
    /// binary32 either way; the second for code that has `t` cheaper there, as a
    /// significand with the exponent of 1): the least-squares coefficients in that
    /// variable, every entry checked in that arithmetic. (Read by the x86-64 kernel and
    /// the tests.)
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    pub(in crate::emu) fn fit_fma(
        table: &[u32],
        exact: impl Fn(u64) -> f64,
        offset: f32,
    ) -> Option<PolyTable> {
        if offset != 0.5 && offset != -1.0 {
            return None;
        }
        PolyTable::fit_by(table, exact, true, offset)
    }

    fn fit_by(
        table: &[u32],
        exact: impl Fn(u64) -> f64,
        fma: bool,
        offset: f32,
    ) -> Option<PolyTable> {
        let n = table.len();
        if !(2..=MAX_LEN).contains(&n) || !n.is_power_of_two() {
            return None;
        }
        // The entries must be i32 values for the integer part below.
        if table.iter().any(|&v| v > i32::MAX as u32 / 2) {
            return None;
        }
        let k = n.trailing_zeros();
        let scale = 1.0 / (1u64 << k) as f32;
        let last = n - 1;
        // A slope of one entry per index when the table rises about that fast (ltof's
        // `2^NMAN + m + ...`), so that the polynomial's values, and its rounding errors,
        // stay small; else none.
        let rise = f64::from(table[last]) - f64::from(table[0]);
        let slope = i32::from((rise / last as f64 - 1.0).abs() < 0.5);
        // `p(t) >= 1` everywhere (so that truncation is the floor).
        let base = (0..n).map(|i| table[i] as i32 - slope * i as i32).min()? - 1;
        // The moments of the normal equations, once for every degree: sum t^k (k <= 2
        // MAX_DEG) and sum t^k y (k <= MAX_DEG).
        let mut tk = [0.0f64; 2 * MAX_DEG + 1];
        let mut ty = [0.0f64; MAX_DEG + 1];
        for i in 0..n {
            let t = f64::from(t_of(i as u32, scale, offset));
            let y = exact(i as u64) - f64::from(base) - f64::from(slope) * i as f64;
            let mut p = 1.0;
            for (k, v) in tk.iter_mut().enumerate() {
                *v += p;
                if let Some(w) = ty.get_mut(k) {
                    *w += p * y;
                }
                p *= t;
            }
        }
        for deg in 2..=MAX_DEG {
            let Some(c64) = least_squares(&tk, &ty, deg) else {
                continue;
            };
            let mut c = [0f32; MAX_DEG + 1];
            // c64 is lowest degree first; Horner order is highest first.
            for (d, &v) in c64.iter().enumerate() {
                c[MAX_DEG - d] = v as f32;
            }
            let p = PolyTable {
                c,
                deg,
                scale,
                offset,
                base,
                slope,
                fma,
            };
            if (0..n).all(|i| p.eval(i as u32) == table[i]) {
                return Some(p);
            }
        }
        None
    }

    /// The entry at `i` (below the table's length), in the vector code's arithmetic: the
    /// plain twin of `lanes_avx2::poly_step`.
    pub(in crate::emu) fn eval(&self, i: u32) -> u32 {
        let t = t_of(i, self.scale, self.offset);
        let mut p = 0f32;
        for &c in &self.c[MAX_DEG - self.deg..] {
            p = if self.fma { p.mul_add(t, c) } else { p * t + c };
        }
        // In the table's domain `p` lies in [1, 2^30) (checked in `fit`): `as` and
        // `cvttps2dq` truncate alike there.
        (p as i32)
            .wrapping_add(self.base)
            .wrapping_add(self.slope.wrapping_mul(i as i32)) as u32
    }
}

/// How many of `em`'s tables have a polynomial (used with [`Lookup::Poly`]).
pub fn count(em: &super::Emulator) -> usize {
    em.polys.iter().flatten().count()
}

/// The polynomial of a unit's table, for the units whose AVX2 step can use one: a
/// `pg_conv_ltof` of the narrow evaluator (a table of at most [`MAX_LEN`] entries that
/// [`PolyTable::fit`] reproduces). `pg_conv_ftol`'s table has one too (degree 6 at `NMAN =
/// 8`, `tests`), but its step does not use it: its loop is bound by the gather's throughput
/// with about 25 other operations beside it, and 12 more floating-point ones cost more than
/// the gather they replace (measured with the `ltof` case, where degree 4 already lost).
pub(in crate::emu) fn of_unit(u: &Unit) -> Option<PolyTable> {
    match u {
        Unit::LtoF(p) if p.narrow_ok() => PolyTable::fit(p.narrow_table(), |m| p.table_target(m)),
        _ => None,
    }
}

/// `i * scale - offset` in binary32: exact for `i < 2^k`, `scale = 2^-k`, `k <= 12` and
/// `offset` 1/2 or -1.
#[inline]
fn t_of(i: u32, scale: f32, offset: f32) -> f32 {
    i as f32 * scale - offset
}

/// The least-squares polynomial of degree `deg` from the moments `tk[k] = sum t^k` and
/// `ty[k] = sum t^k y`, lowest coefficient first: the normal equations solved in binary64
/// with partial pivoting (`|t| <= 1/2` keeps them well enough conditioned up to
/// [`MAX_DEG`], `t` in `[1, 2)` less so: the result is checked entry by entry anyway).
fn least_squares(tk: &[f64], ty: &[f64], deg: usize) -> Option<Vec<f64>> {
    let m = deg + 1;
    let mut a: Vec<Vec<f64>> = (0..m)
        .map(|r| {
            let mut row: Vec<f64> = (0..m).map(|c| tk[r + c]).collect();
            row.push(ty[r]);
            row
        })
        .collect();
    for col in 0..m {
        let piv = (col..m).max_by(|&x, &y| a[x][col].abs().total_cmp(&a[y][col].abs()))?;
        a.swap(col, piv);
        let d = a[col][col];
        if d == 0.0 || !d.is_finite() {
            return None;
        }
        let (top, rest) = a.split_at_mut(col + 1);
        let pivot = &top[col];
        for row in rest.iter_mut() {
            let f = row[col] / d;
            for (v, &p) in row.iter_mut().zip(pivot).skip(col) {
                *v -= f * p;
            }
        }
    }
    let mut x = vec![0.0f64; m];
    for r in (0..m).rev() {
        let s: f64 = (r + 1..m).map(|c| a[r][c] * x[c]).sum();
        x[r] = (a[r][m] - s) / a[r][r];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::prim::log::{PgConvFtoL, PgConvLtoF};

    #[test]
    fn gravity_tables_have_polynomials() {
        // The shipped pipelines' widths (NMAN 8): ltof at degree 4, ftol at degree 6.
        let l = PgConvLtoF::new(17, 8, 57, 1).unwrap();
        let p = PolyTable::fit(l.table(), |m| l.table_target(m)).expect("ltof NMAN 8");
        assert_eq!((p.deg, p.slope), (4, 1));
        let f = PgConvFtoL::new(32, 17, 8, 1).unwrap();
        let p = PolyTable::fit(f.table(), |a| f.table_target(a)).expect("ftol NMAN 8");
        assert_eq!((p.deg, p.slope), (6, 0));
        for (i, &t) in f.table().iter().enumerate() {
            assert_eq!(p.eval(i as u32), t, "ftol entry {i}");
        }
    }

    #[test]
    fn fused_fits_in_either_variable_equal_every_entry() {
        // The gravity_g5 kernel's fits: by fused multiply-adds, `t` from 1 to 2.
        let l = PgConvLtoF::new(17, 8, 57, 1).unwrap();
        let f = PgConvFtoL::new(32, 17, 8, 1).unwrap();
        for offset in [0.5, -1.0] {
            let p =
                PolyTable::fit_fma(l.table(), |m| l.table_target(m), offset).expect("ltof NMAN 8");
            assert_eq!((p.deg, p.offset, p.fma), (4, offset, true));
            assert!((0..256u32).all(|i| p.eval(i) == l.table()[i as usize]));
            let p =
                PolyTable::fit_fma(f.table(), |a| f.table_target(a), offset).expect("ftol NMAN 8");
            assert_eq!((p.deg, p.offset), (6, offset));
            for (i, &t) in f.table().iter().enumerate() {
                assert_eq!(p.eval(i as u32), t, "ftol entry {i}, offset {offset}");
            }
        }
        // `t = i / 1024 + 1` is `1 + i / 1024` exactly: the kernel builds it from bits.
        assert_eq!(
            t_of(1023, 1.0 / 1024.0, -1.0),
            f32::from_bits(0x3f80_0000 | 1023 << 13)
        );
        // Other offsets are refused (`t` would not be exact, or not where the code has it).
        assert!(PolyTable::fit_fma(l.table(), |m| l.table_target(m), 0.25).is_none());
    }

    #[test]
    fn fit_refuses_what_it_cannot_reproduce() {
        // A table with a jump no low-degree polynomial follows.
        let t: Vec<u32> = (0..256u32)
            .map(|i| if i == 77 { 500 } else { i / 3 + 10 })
            .collect();
        assert!(PolyTable::fit(&t, |i| (i / 3 + 10) as f64 + 0.5).is_none());
        // Wrong lengths.
        assert!(PolyTable::fit(&[1, 2, 3], |i| i as f64).is_none());
        assert!(PolyTable::fit(&vec![1; 8192], |_| 1.5).is_none());
        // A straight line is found, and equals the table.
        let t: Vec<u32> = (0..64u32).map(|i| 3 * i / 2 + 7).collect();
        let p = PolyTable::fit(&t, |i| 1.5 * i as f64 + 7.25).expect("a line");
        assert!((0..64).all(|i| p.eval(i) == t[i as usize]));
    }
}
