//! The SPH kernel units `pg_float_wtable` / `pg_float_dwtable` as a board computes them: a
//! fixed composition of the float primitives of the pipeline's format, every rounding one
//! of theirs.
//!
//! # Definition (what the HDL builds)
//!
//! The unit takes `x = q^2` in the float format `F = float(e, m)` of its call (PGDL
//! `pg_float_wtable(q2, z, NFLO, NMAN, NST)`, `F = pgdl_format(NFLO, NMAN)`) and gives `z` in
//! `F`. Every operation below is the float primitive of `F` with nearest-even rounding
//! (`pg_float_sqrt`, `pg_float_mult`, `pg_float_add`, `pg_float_sub`, `pg_float_div`,
//! [`reference`](super::reference)): rounded once, saturated above the largest magnitude,
//! flushed below the smallest, a zero result the canonical zero.
//!
//! 1. `a = |x|`: the sign bit is ignored (a square is never negative; this is what
//!    `pg_float_sqrt` does with it too). A zero pattern is `a = 0`.
//! 2. The region is chosen from `a`'s fields alone (no rounding): **inner** when `a` is
//!    zero or its exponent field `E` (the exponent of the leading bit) is negative
//!    (`a < 1`); **outer** when `E` is 0 or 1 (`1 <= a < 4`, so `q = 1` belongs to the outer
//!    piece); **beyond** when `E >= 2` (`a >= 4`, `q >= 2`): `z = 0` (the canonical zero).
//!    Formats whose largest value is below 4 (`e = 2`) have no beyond region.
//! 3. The constants are the values `0.25, 0.75, 1, 1.5, 2, 2.25, 3, -0.75` rounded to `F`
//!    (nearest even; all exact once `m >= 3`).
//! 4. `q = sqrt(a)`, then, with `C(v)` the constant `v`:
//!
//! | unit | piece | operations, in order |
//! |---|---|---|
//! | `w` (`pg_float_wtable`) | inner | `s1 = mult(C(0.75), q)`, `s2 = sub(s1, C(1.5))`, `s3 = mult(a, s2)`, `z = add(C(1), s3)` (`1 + q^2 (0.75 q - 1.5)`) |
//! | `w` | outer | `t = sub(C(2), q)`, `t2 = mult(t, t)`, `t3 = mult(t2, t)`, `z = mult(C(0.25), t3)` (`(2 - q)^3 / 4`) |
//! | `w'/q` (`pg_float_dwtable`) | inner | `d1 = mult(C(2.25), q)`, `z = sub(d1, C(3))` (`2.25 q - 3`) |
//! | `w'/q` | outer | `t = sub(C(2), q)`, `t2 = mult(t, t)`, `d2 = mult(C(-0.75), t2)`, `z = div(d2, q)` (`-0.75 (2 - q)^2 / q`) |
//!
//! So `w(0) = 1` and `w'/q (0) = -3` exactly; at `q^2` just below 4 the root may round to 2,
//! and then `t = 0` and `z = 0` exactly. In the outer piece `t = 2 - q` is exact (`q` in
//! `[1, 2]`), so `w` keeps its relative precision up to the edge of the support.
//!
//! A hardware unit computes both pieces side by side and selects with a multiplexer driven by
//! the two exponent tests; `NST` is the unit's latency, which must cover the composition
//! (at the shipped widths `sqrt` + `mult` + `sub` + `mult` + `add` on the inner path of `w`;
//! the emulator only uses `NST` for the schedule).
//!
//! # Why a composition and not a table
//!
//! PGR's kernel tables (`pg_wtable`) are LNS tables. A float table with linear interpolation
//! needs about `2^(p/2)` segments per binade of `q^2` to stay within the format's unit (`p =
//! m + 1`): 512 per binade at `m = 16`, over some 20 binades, and an impossible table at the
//! `m = 52` of the binary64 twin test. The composition is defined at every width, each of
//! its roundings is a primitive the HDL already has (`pg_float_bin`, `pg_float_un`), and its
//! error is a few units in the last place (measured by the test
//! `kernel_error_against_the_exact_spline`; figures in `docs/accuracy.md`).
//!
//! # Operation count (the `flops` convention: `sqrt` and `div` 10, `add`/`sub`/`mult` 1, a
//! multiplication by a power of two 0, selects 0)
//!
//! `w`: `sqrt` 10 + inner 4 + outer 3 (the multiplication by 0.25 is a scaling) = 17.
//! `w'/q`: `sqrt` 10 + inner 2 + outer 13 (`sub`, `mult`, `mult`, `div`) = 25.
//!
//! # Reference and fast paths
//!
//! [`kernel_ref`] composes the reference primitives on patterns; [`kernel_fast`] and
//! [`kernel_pair_fast`] compose the fast primitives' element functions on values, which
//! equal the reference bit for bit on format values, so the compositions do too (tests
//! prove it on every value of a 16-bit-mantissa format and on samples at other widths).

use crate::error::Result;
use crate::format::{Float, Round};
use crate::pgdl::catalog::Kernel;

use super::fast::{self, K};
use super::reference as r;

const RNE: Round = Round::NearestEven;

/// The constants of one format, as values of the format.
#[derive(Clone, Copy, Debug)]
struct Consts {
    q1: f64,
    q3: f64,
    one: f64,
    p3h: f64,
    two: f64,
    n9q: f64,
    three: f64,
    m3q: f64,
}

impl Consts {
    fn new(f: &Float) -> Consts {
        let c = |v: f64| f.round_value(v, RNE);
        Consts {
            q1: c(0.25),
            q3: c(0.75),
            one: c(1.0),
            p3h: c(1.5),
            two: c(2.0),
            n9q: c(2.25),
            three: c(3.0),
            m3q: c(-0.75),
        }
    }
}

/// The region of `a = |x|` (a format value): 0 inner, 1 outer, 2 beyond.
fn region_of_pattern(f: &Float, a: u128) -> u8 {
    let d = f.decode(a);
    if !d.nonzero || d.exp < 0 {
        0
    } else if d.exp < 2 {
        1
    } else {
        2
    }
}

/// The reference unit on patterns: the operations of the module's definition with the
/// reference primitives.
pub fn kernel_ref(kernel: Kernel, f: &Float, x: u128) -> u128 {
    let c = Consts::new(f);
    let p = |v: f64| f.value_to_pattern(v);
    let a = r::abs_pattern(f, x);
    let region = region_of_pattern(f, a);
    if region == 2 {
        return f.zero();
    }
    let q = r::sqrt(f, a, RNE);
    match (kernel, region) {
        (Kernel::W, 0) => {
            let s1 = r::mult(f, p(c.q3), q, RNE);
            let s2 = r::sub(f, s1, p(c.p3h), RNE);
            let s3 = r::mult(f, a, s2, RNE);
            r::add(f, p(c.one), s3, RNE)
        }
        (Kernel::W, _) => {
            let t = r::sub(f, p(c.two), q, RNE);
            let t2 = r::mult(f, t, t, RNE);
            let t3 = r::mult(f, t2, t, RNE);
            r::mult(f, p(c.q1), t3, RNE)
        }
        (Kernel::DW, 0) => {
            let d1 = r::mult(f, p(c.n9q), q, RNE);
            r::sub(f, d1, p(c.three), RNE)
        }
        (Kernel::DW, _) => {
            let t = r::sub(f, p(c.two), q, RNE);
            let t2 = r::mult(f, t, t, RNE);
            let d2 = r::mult(f, p(c.m3q), t2, RNE);
            r::div(f, d2, q, RNE)
        }
    }
}

/// Both kernels of one `a = |x|` on values, with the residual level `L` (see
/// [`fast::level`]); `W` / `DW` select which are formed (the unused one is `0.0`).
#[inline(always)]
fn pair1<const L: u8, const W: bool, const DW: bool>(x: f64, c: &Consts, k: &K) -> (f64, f64) {
    let a = x.abs();
    let q = fast::sqrt1(a, k, L, true);
    let t = fast::add1(c.two, -q, k, L, true);
    let t2 = fast::mul1(t, t, k, L, true);
    let inner = a < 1.0;
    let beyond = a >= 4.0;
    let w = if W {
        let s1 = fast::mul1(c.q3, q, k, L, true);
        let s2 = fast::add1(s1, -c.p3h, k, L, true);
        let s3 = fast::mul1(a, s2, k, L, true);
        let wi = fast::add1(c.one, s3, k, L, true);
        let t3 = fast::mul1(t2, t, k, L, true);
        let wo = fast::mul1(c.q1, t3, k, L, true);
        let v = if inner { wi } else { wo };
        if beyond { 0.0 } else { v }
    } else {
        0.0
    };
    let dw = if DW {
        let d1 = fast::mul1(c.n9q, q, k, L, true);
        let di = fast::add1(d1, -c.three, k, L, true);
        let d2 = fast::mul1(c.m3q, t2, k, L, true);
        let d_o = fast::div1(d2, q, k, L, true);
        let v = if inner { di } else { d_o };
        if beyond { 0.0 } else { v }
    } else {
        0.0
    };
    (w, dw)
}

/// The residual level of the whole composition: none when every primitive's binary64
/// result rounds correctly by itself (nearest even, `p <= 25`), else the full error terms
/// (correct at every width).
fn level_of(k: &K) -> u8 {
    if k.p <= 25 {
        fast::LVL_NONE
    } else {
        fast::LVL_FULL
    }
}

/// For `exp = 11`, recompute with the reference the elements whose input lies where the
/// binary64 error terms may be inexact (the intermediates of the selected piece stay within
/// `[2^-1000, 2^8]` once the input is inside the safe range).
fn fixup(f: &Float, kernel: Kernel, x: &[f64], z: &mut [f64]) {
    for (&v, r) in x.iter().zip(z.iter_mut()) {
        if fast::outside_safe(v) {
            *r = f.pattern_to_value(kernel_ref(kernel, f, f.value_to_pattern(v)));
        }
    }
}

/// The fast unit over values (format values in, format values out); the same bits as
/// [`kernel_ref`]. The slices must have equal lengths.
pub fn kernel_fast(kernel: Kernel, f: &Float, x: &[f64], z: &mut [f64]) -> Result<()> {
    kernel_fast_impl(kernel, f, x, z, false)
}

/// Whether the unit of format `f` has a loop without the range clamps of its steps
/// ([`kernel_fast_free`]), and the smallest non-zero `|x|` for which it gives the same
/// bits. `None` where there is no such loop (error terms needed, the `exp = 11` fix-up,
/// or a range too narrow for the proof below).
///
/// Why the same bits: the unit's result is one piece's, selected by `a = |x|` (zero
/// beyond); the other piece's steps are not observed. Every step of the selected piece
/// is a primitive whose clamped and unclamped results agree when the rounded result is
/// zero or in `[min, max]` ([`fast::round0`]; the products add `+0.0`). Inner piece
/// (`a < 1`, `a >= a0 > 0`, or `a = 0`): `q = sqrt(a)` in `[sqrt(a0) / 2, 1]`,
/// `s1 = 0.75 q`, `s2 = s1 - 1.5` in `[-1.5, -0.75]` (rounded, within a factor 2),
/// `s3 = a s2` at least `a0 / 2` in magnitude (or `-0.0 + 0.0 = +0.0` for `a = 0`, as the
/// clamp gives), `1 + s3` in `[0.25, 1]`; `d1 = 2.25 q`, `d1 - 3` in `[-3, -0.75]`. Outer
/// piece (`1 <= a < 4`): `q` in `[1, 2]` is a multiple of `2^-m`, so `t = 2 - q` is zero or at
/// least `2^-m`, `t^2 >= 2^-2m`, `t^3 >= 2^-3m`, `t^3 / 4 >= 2^(-3m-2)`,
/// `0.75 t^2 >= 2^(-2m-1)`, its quotient by `q <= 2` at least `2^(-2m-2)`; every one at
/// most 8 in magnitude. So with `min <= 2^(-3m-3)`, `max >= 8` and `a0 >= 2 min` (every
/// bound above halved once more for the roundings) no selected step leaves the range.
pub(crate) fn free_from(f: &Float) -> Option<f64> {
    let k = K::new(f, RNE);
    let m = f.man_bits() as i32;
    let ok = level_of(&k) == fast::LVL_NONE
        && fast::free_ok(&k)
        && f.min_positive() <= 2f64.powi(-3 * m - 3)
        && f.max_value() >= 8.0;
    ok.then(|| 2.0 * f.min_positive())
}

/// [`kernel_fast`] without the range clamps of the steps where [`free_from`] allows it:
/// the same bits as [`kernel_fast`] when every non-zero `|x|` is at least `free_from(f)`
/// (the caller proves it); else the same loop as [`kernel_fast`].
pub(crate) fn kernel_fast_free(kernel: Kernel, f: &Float, x: &[f64], z: &mut [f64]) -> Result<()> {
    kernel_fast_impl(kernel, f, x, z, free_from(f).is_some())
}

fn kernel_fast_impl(kernel: Kernel, f: &Float, x: &[f64], z: &mut [f64], free: bool) -> Result<()> {
    super::check_len(
        match kernel {
            Kernel::W => "pg_float_wtable",
            Kernel::DW => "pg_float_dwtable",
        },
        &[x.len(), z.len()],
    )?;
    let k = K::new(f, RNE);
    let c = Consts::new(f);
    macro_rules! lp {
        ($l:expr) => {
            match kernel {
                Kernel::W => {
                    for (r, &v) in z.iter_mut().zip(x) {
                        *r = pair1::<{ $l }, true, false>(v, &c, &k).0;
                    }
                }
                Kernel::DW => {
                    for (r, &v) in z.iter_mut().zip(x) {
                        *r = pair1::<{ $l }, false, true>(v, &c, &k).1;
                    }
                }
            }
        };
    }
    crate::simd::dispatch512!(if free {
        lp!(fast::LVL_FREE)
    } else if level_of(&k) == fast::LVL_NONE {
        lp!(fast::LVL_NONE)
    } else {
        lp!(fast::LVL_FULL)
    });
    if k.edge {
        fixup(f, kernel, x, z);
    }
    Ok(())
}

/// Both units on one input at once (`zw` the `w` unit, `zdw` the `w'/q` unit), sharing `q`,
/// `2 - q` and its square: the same operations, so the same bits as [`kernel_fast`] of each.
/// The slices must have equal lengths.
pub fn kernel_pair_fast(f: &Float, x: &[f64], zw: &mut [f64], zdw: &mut [f64]) -> Result<()> {
    kernel_pair_impl(f, x, zw, zdw, false)
}

/// [`kernel_pair_fast`] without the range clamps, as [`kernel_fast_free`].
pub(crate) fn kernel_pair_fast_free(
    f: &Float,
    x: &[f64],
    zw: &mut [f64],
    zdw: &mut [f64],
) -> Result<()> {
    kernel_pair_impl(f, x, zw, zdw, free_from(f).is_some())
}

fn kernel_pair_impl(
    f: &Float,
    x: &[f64],
    zw: &mut [f64],
    zdw: &mut [f64],
    free: bool,
) -> Result<()> {
    super::check_len("pg_float_wtable", &[x.len(), zw.len(), zdw.len()])?;
    let k = K::new(f, RNE);
    let c = Consts::new(f);
    macro_rules! lp {
        ($l:expr) => {
            for ((w, dw), &v) in zw.iter_mut().zip(zdw.iter_mut()).zip(x) {
                (*w, *dw) = pair1::<{ $l }, true, true>(v, &c, &k);
            }
        };
    }
    crate::simd::dispatch512!(if free {
        lp!(fast::LVL_FREE)
    } else if level_of(&k) == fast::LVL_NONE {
        lp!(fast::LVL_NONE)
    } else {
        lp!(fast::LVL_FULL)
    });
    if k.edge {
        fixup(f, Kernel::W, x, zw);
        fixup(f, Kernel::DW, x, zdw);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every value of `[2^lo, 2^hi)` of a format with `man` mantissa bits, with a stride,
    /// plus zero and a few negative ones.
    fn inputs(f: &Float, lo: i32, hi: i32, stride: u64) -> Vec<f64> {
        let mut x = vec![0.0, -0.5, -1.0, -3.0, -5.0];
        let m = f.man_bits();
        for e in lo.max(f.emin())..hi.min(f.emax() + 1) {
            let mut k = 0u64;
            while k < 1u64 << m {
                x.push(f64::from_bits(
                    (((e + 1023) as u64) << 52) | (k << (52 - m)),
                ));
                k += stride;
            }
        }
        x
    }

    fn check(f: &Float, x: &[f64]) {
        let (mut w, mut dw) = (vec![7.0; x.len()], vec![7.0; x.len()]);
        let (mut w1, mut dw1) = (vec![9.0; x.len()], vec![9.0; x.len()]);
        kernel_pair_fast(f, x, &mut w, &mut dw).unwrap();
        kernel_fast(Kernel::W, f, x, &mut w1).unwrap();
        kernel_fast(Kernel::DW, f, x, &mut dw1).unwrap();
        // The loops without the clamps, where the format has them, on the inputs of the
        // proof (`free_from`): zero, or at least `a0` in magnitude.
        let a0 = free_from(f);
        let xf: Vec<f64> = match a0 {
            Some(a0) => x
                .iter()
                .copied()
                .filter(|v| *v == 0.0 || v.abs() >= a0)
                .collect(),
            None => Vec::new(),
        };
        let (mut wf, mut dwf) = (vec![5.0; xf.len()], vec![5.0; xf.len()]);
        let (mut wf1, mut dwf1) = (vec![3.0; xf.len()], vec![3.0; xf.len()]);
        kernel_pair_fast_free(f, &xf, &mut wf, &mut dwf).unwrap();
        kernel_fast_free(Kernel::W, f, &xf, &mut wf1).unwrap();
        kernel_fast_free(Kernel::DW, f, &xf, &mut dwf1).unwrap();
        for (i, &v) in xf.iter().enumerate() {
            let p = f.value_to_pattern(v);
            let rw = f.pattern_to_value(kernel_ref(Kernel::W, f, p));
            let rd = f.pattern_to_value(kernel_ref(Kernel::DW, f, p));
            assert_eq!(wf[i].to_bits(), rw.to_bits(), "{f} free w pair at {v:e}");
            assert_eq!(wf1[i].to_bits(), rw.to_bits(), "{f} free w at {v:e}");
            assert_eq!(dwf[i].to_bits(), rd.to_bits(), "{f} free dw pair at {v:e}");
            assert_eq!(dwf1[i].to_bits(), rd.to_bits(), "{f} free dw at {v:e}");
        }
        let mut nonzero = 0;
        for (i, &v) in x.iter().enumerate() {
            let p = f.value_to_pattern(v);
            let rw = f.pattern_to_value(kernel_ref(Kernel::W, f, p));
            let rd = f.pattern_to_value(kernel_ref(Kernel::DW, f, p));
            assert_eq!(w[i].to_bits(), rw.to_bits(), "{f} w pair at {v:e}");
            assert_eq!(w1[i].to_bits(), rw.to_bits(), "{f} w at {v:e}");
            assert_eq!(dw[i].to_bits(), rd.to_bits(), "{f} dw pair at {v:e}");
            assert_eq!(dw1[i].to_bits(), rd.to_bits(), "{f} dw at {v:e}");
            nonzero += usize::from(rw != 0.0);
        }
        assert!(nonzero > x.len() / 3, "{f}: {nonzero} of {}", x.len());
    }

    /// Fast equals reference on every value of float(8, 16) in `[2^-24, 8)`, on zero and
    /// negative inputs, on the detected instruction set and on the portable one.
    #[test]
    fn fast_equals_reference_on_every_float_8_16_value() {
        let f = Float::new(8, 16).unwrap();
        let mut x = inputs(&f, -24, 3, 1);
        // The smallest inputs of the loops without the clamps (`free_from`: `2 min`), every
        // mantissa of their binades, and a coarse sweep between.
        x.extend(inputs(&f, -127, -125, 1));
        x.extend(inputs(&f, -125, -24, 251));
        assert!(free_from(&f).is_some_and(|a0| a0 == 2.0 * f.min_positive()));
        for level in [None, Some(crate::simd::Level::Portable)] {
            crate::simd::force(level);
            check(&f, &x);
            crate::simd::force(None);
        }
    }

    /// Fast equals reference at other widths: both sides of the `p = 25/26` residual switch,
    /// binary64's `(11, 52)` with its edge fix-up, and the narrowest formats.
    #[test]
    fn fast_equals_reference_at_other_widths() {
        for (e, m) in [
            (2, 1),
            (2, 3),
            (3, 5),
            (5, 8),
            (8, 23),
            (8, 24),
            (8, 25),
            (9, 30),
            (11, 52),
        ] {
            // About 3000 mantissas a binade, an odd stride so that the low bits vary.
            let stride = ((1u64 << m) / 3000) | 1;
            let f = Float::new(e, m).unwrap();
            let mut x = inputs(&f, -40, 4, stride);
            if e == 11 {
                x.extend([1e-300, 3e-280, 1e280, f.max_value(), f.min_positive()]);
            }
            check(&f, &x);
        }
    }

    /// The defined values: `w(0) = 1`, `w'/q(0) = -3`, zero at and beyond `q^2 = 4`, `q = 1`
    /// in the outer piece (`w = 1/4`, `w'/q = -3/4` exactly), the sign of `x` ignored.
    #[test]
    fn defined_values() {
        let f = Float::new(8, 16).unwrap();
        let v = |k, x: f64| f.pattern_to_value(kernel_ref(k, &f, f.value_to_pattern(x)));
        assert_eq!(v(Kernel::W, 0.0), 1.0);
        assert_eq!(v(Kernel::DW, 0.0), -3.0);
        assert_eq!(v(Kernel::W, 1.0), 0.25);
        assert_eq!(v(Kernel::DW, 1.0), -0.75);
        for x in [4.0, 4.5, 1e30] {
            assert_eq!(v(Kernel::W, x), 0.0);
            assert_eq!(v(Kernel::DW, x), 0.0);
        }
        let below4 = f64::from_bits(4.0f64.to_bits() - (1 << 36));
        assert!(v(Kernel::W, below4) < 1e-6);
        assert_eq!(v(Kernel::W, -0.3), v(Kernel::W, 0.3));
        assert_eq!(v(Kernel::DW, -2.5), v(Kernel::DW, 2.5));
    }

    /// The error against the exact spline ([`Kernel::eval`]) over every value of
    /// float(8, m) in `[2^-24, 4)` (a stride at m = 23): printed, and bounded. Two measures:
    /// the absolute error in units of `u = 2^-m` (the format's unit, the last place of 1;
    /// the kernels' scale is `w(0) = 1`, `|w'/q| <= 3`), and the error in conditioned units.
    /// Towards `q = 2` the relative error grows without bound for any unit fed a rounded
    /// `q^2` (`w ~ (2 - q)^3`: a half-unit change of `q^2 = 4 - d` changes `w` by a relative
    /// `1.5 u / d`), hence the conditioned unit: the last place of the exact value plus the
    /// exact function's change over one last place of the input. Bounds:
    /// the largest measured (m = 16: 0.720 u and 1.574 u; 2.333 and 1.500 conditioned units)
    /// rounded up (docs/accuracy.md).
    #[test]
    fn kernel_error_against_the_exact_spline() {
        for (m, stride, bounds) in [
            (16u32, 1u64, [0.75, 1.6, 2.4, 1.55]),
            (23, 997, [0.75, 1.6, 2.4, 1.55]),
            (10, 1, [0.75, 1.6, 2.4, 1.55]),
        ] {
            let f = Float::new(8, m).unwrap();
            let x = inputs(&f, -24, 2, stride);
            let u = 2f64.powi(-(m as i32));
            for (ki, kernel) in [Kernel::W, Kernel::DW].into_iter().enumerate() {
                let (mut abs_max, mut abs_at, mut rel_max, mut rel_at) = (0.0f64, 0.0, 0.0f64, 0.0);
                for &v in x.iter().filter(|&&v| v > 0.0) {
                    let exact = kernel.eval(v);
                    let got = f.pattern_to_value(kernel_ref(kernel, &f, f.value_to_pattern(v)));
                    let e = (got - exact).abs();
                    if e / u > abs_max {
                        (abs_max, abs_at) = (e / u, v);
                    }
                    if exact != 0.0 {
                        // The conditioned unit: the last place of the exact value plus what
                        // one last place of the input moves the exact function by.
                        let ulp = |y: f64| 2f64.powi(y.abs().log2().floor() as i32 - m as i32);
                        let h = v * 1e-7;
                        let slope = (kernel.eval(v + h) - kernel.eval(v - h)) / (2.0 * h);
                        let unit = ulp(exact) + slope.abs() * ulp(v);
                        if e / unit > rel_max {
                            (rel_max, rel_at) = (e / unit, v);
                        }
                    }
                }
                eprintln!(
                    "float(8, {m}) {kernel:?}: max |error| {abs_max:.3} u at q^2 = {abs_at:e}; \
                     max {rel_max:.3} conditioned units at q^2 = {rel_at:e}"
                );
                assert!(
                    abs_max <= bounds[ki],
                    "{kernel:?} m = {m}: {abs_max} u at {abs_at:e}"
                );
                assert!(
                    rel_max <= bounds[2 + ki],
                    "{kernel:?} m = {m}: {rel_max} at {rel_at:e}"
                );
                assert!(
                    rel_max > 0.4,
                    "the exact spline is not representable: {rel_max}"
                );
            }
        }
    }
}
