//! The fast float arithmetic on values (`f64` holding format values exactly).
//!
//! Each operation computes in binary64 and rounds once to `p = man + 1` bits by bit
//! manipulation of the binary64 pattern ([`fin`]), then clamps the exponent range. Where
//! that single rounding is not enough (round-to-nearest-even when `p` is too large for the
//! double-rounding theorem: `p > 26` for `+ - * /`, `p > 25` for `sqrt`; truncation at every
//! `p`, because the binary64 rounding may have crossed a `p`-bit number), the exact error of
//! the binary64 operation is computed too (TwoSum for `+ -`; Dekker's TwoProduct with
//! Veltkamp splitting for `*`, and for the residuals `a - q*b` of `/` and `x - s*s` of
//! `sqrt`), and [`fin`] uses its sign: the binary64 result is moved by one binary64 ulp
//! towards the exact value when it sits exactly on a `p`-bit rounding boundary (a midpoint
//! for nearest-even, a `p`-bit number for truncation). No FMA is used: every `*` and `+` is
//! a separate binary64 operation, and Rust never fuses them.
//!
//! Truncated `/` and `sqrt` at `p <= 26` use a cheaper exact residual: with `t` the binary64
//! result truncated to `p` bits, `t * y` (or `t * t`) has at most 52 bits and is exact, and
//! so is `x - t * y` by Sterbenz's lemma; its sign tells whether `t` overshot. (For
//! `p <= 25` the binary64 quotient or root can in fact never land on a `p`-bit number
//! unless it is exact, so the residual only matters at `p = 26`; it costs two operations.)
//!
//! The error terms are exact only while no intermediate product underflows or overflows
//! binary64. For exponent widths up to 10 the format's range `[2^-512, 2^512)` keeps them
//! exact whenever the result is in range (out-of-range results saturate or flush whatever
//! the error term says). For `exp = 11` the fast functions recompute with the reference
//! path every element whose operands or result lie outside `[2^-900, 2^900]`.

/// Sign bit of a binary64 pattern.
const SIGN: u64 = 1 << 63;

/// Constants of one format and rounding mode for [`fin`].
#[derive(Clone, Copy, Debug)]
pub(crate) struct K {
    /// Dropped bits, `52 - man`.
    d: u32,
    /// Mask of the dropped bits.
    mask: u64,
    /// Pattern of a midpoint's dropped bits (never matches when `d = 0`).
    half: u64,
    /// Added before masking for nearest-even (`half - 1`, or 0 when `d = 0`).
    bias: u64,
    /// 1, or 0 when `d = 0`.
    lsb: u64,
    /// Smallest non-zero magnitude.
    min: f64,
    /// Largest magnitude.
    max: f64,
    /// `-max`.
    nmax: f64,
    /// `2^d + 1`, Veltkamp's splitting factor ([`round0`]).
    split: f64,
    /// Round to nearest even (else truncate).
    pub rne: bool,
    /// Precision `p`.
    pub p: u32,
    /// `exp = 11`: the fast paths need the reference fix-up at the range's edges.
    pub edge: bool,
}

impl K {
    pub(crate) fn new(f: &crate::format::Float, round: crate::format::Round) -> K {
        let d = 52 - f.man_bits();
        let mask = if d == 0 { 0 } else { (1u64 << d) - 1 };
        K {
            d,
            mask,
            half: if d == 0 { u64::MAX } else { 1u64 << (d - 1) },
            bias: if d == 0 { 0 } else { (1u64 << (d - 1)) - 1 },
            lsb: if d == 0 { 0 } else { 1 },
            min: f.min_positive(),
            max: f.max_value(),
            nmax: -f.max_value(),
            split: (d as f64).exp2() + 1.0,
            rne: round == crate::format::Round::NearestEven,
            p: f.precision(),
            edge: f.exp_bits() == 11,
        }
    }
}

/// Round the exact value `hi + lo` (`hi` the binary64 result, `lo` anything with the sign of
/// the exact error `exact - hi`, zero when `hi` is exact) to the format: `p` bits, then
/// saturate above `max`, flush below `min` (to `+0.0`). NaN gives `+0.0`. `rne` must be
/// `k.rne`; it is a separate argument so that callers can make it a compile-time constant.
/// Where `lo` is always zero, [`fin0`] gives the same bits with fewer operations.
#[inline(always)]
pub(crate) fn fin(hi: f64, lo: f64, k: &K, rne: bool) -> f64 {
    let (sign, r) = round_mag(hi, lo, k, rne);
    // The range of the rounded magnitude pattern `r`, on its value: `r` in `[min, +inf]`
    // saturates to `max`; anything else (below `min`, a NaN pattern, or a pattern wrapped
    // past the sign bit, a negative value) flushes to `+0.0`. As binary64 compares and a
    // minimum (vector float operations on every level; AVX2 has no unsigned 64-bit
    // compare or minimum).
    let a = f64::from_bits(r);
    let ok = a >= k.min;
    let c = if a < k.max { a } else { k.max };
    f64::from_bits(if ok { c.to_bits() | sign } else { 0 })
}

/// The rounding step of [`fin`]: `hi`'s sign bit and its magnitude pattern rounded to `p`
/// bits (the tie and the truncation steered by the sign of `lo`), before the range clamp.
#[inline(always)]
fn round_mag(hi: f64, lo: f64, k: &K, rne: bool) -> (u64, u64) {
    let bits = hi.to_bits();
    let sign = bits & SIGN;
    let mag = bits ^ sign;
    let same = (lo.to_bits() ^ bits) & SIGN == 0;
    let inexact = lo != 0.0;
    let rem = mag & k.mask;
    let adj = if rne {
        if inexact && rem == k.half {
            if same { 1 } else { u64::MAX }
        } else {
            0
        }
    } else if inexact && !same {
        u64::MAX
    } else {
        0
    };
    let m = mag.wrapping_add(adj);
    let r = if rne {
        m.wrapping_add(k.bias + ((m >> k.d) & k.lsb)) & !k.mask
    } else {
        m & !k.mask
    };
    (sign, r)
}

/// [`fin`] with `lo = 0` (the binary64 result rounds correctly by itself, or is exact): the
/// same bits for every `hi`, NaN and infinities included (tested against [`fin`]), rounding
/// the whole pattern, sign and all, instead of its magnitude.
///
/// Why the same: with `lo = 0`, [`fin`] rounds `mag` to `r` with no adjustment; rounding
/// `bits = sign + mag` instead (the same shift, bias and mask: the low bits are the
/// magnitude's) gives `sign + r` modulo `2^64`. Where `r < 2^63` that is `r` with the sign
/// bit of `hi`, so its magnitude is `r` and its sign `hi`'s, and the symmetric clamp below
/// gives [`fin`]'s result. Where `r >= 2^63` ([`fin`] flushes), its magnitude is `r - 2^63 <
/// 2^51` (the bias is below `2^51`), a binary64 subnormal below every format's `min`, so
/// this flushes too. The clamp: `min(v, max)` then `max(., -max)` saturates both signs
/// (a NaN `v` becomes `max` there and is flushed by the magnitude test, as in [`fin`]).
#[inline(always)]
pub(crate) fn fin0(hi: f64, k: &K, rne: bool) -> f64 {
    let bits = hi.to_bits();
    let r = if rne {
        bits.wrapping_add(k.bias + ((bits >> k.d) & k.lsb)) & !k.mask
    } else {
        bits & !k.mask
    };
    let v = f64::from_bits(r);
    let ok = v.abs() >= k.min;
    let c = if v < k.max { v } else { k.max };
    let c = if c > k.nmax { c } else { k.nmax };
    f64::from_bits(if ok { c.to_bits() } else { 0 })
}

/// [`fin0`]'s rounding without its range clamp: for callers that proved every result of
/// the run either zero or in `[min, max]` in magnitude ([`LVL_FREE`]). There it gives
/// [`fin0`]'s bits, except that a zero `hi` keeps its sign: [`fin0`] gives `+0.0` for
/// `-0.0` (a zero is below `min`), so the callers whose binary64 result can be `-0.0`
/// from operands that are never `-0.0` (only a product: `x * 0` with `x < 0`) add `+0.0`
/// (which changes no other value). Proof of the equality: with `|v| >= min` the flush
/// test passes, and with `|v| <= max` both clamps return `v`; a zero `hi` rounds to a
/// zero of the same sign.
///
/// Nearest even by Veltkamp's splitting, three binary64 operations instead of five on the
/// pattern: with `c = hi (2^d + 1)`, `c - (c - hi)` is `hi` rounded to nearest even on
/// `53 - d` bits (binary64 arithmetic in nearest-even, no overflow or underflow: true for
/// the results of formats with up to 10 exponent bits inside their range; the callers
/// have `d >= 27`, see [`free_ok`]). Tested against the pattern rounding of [`fin0`]
/// (the test `round0_is_fin0_inside_the_range`: every kind of pattern inside the range,
/// ties included).
#[inline(always)]
pub(crate) fn round0(hi: f64, k: &K, rne: bool) -> f64 {
    if rne {
        let c = hi * k.split;
        c - (c - hi)
    } else {
        f64::from_bits(hi.to_bits() & !k.mask)
    }
}

/// Whether the loops without the clamp ([`LVL_FREE`], [`round0`]) are correct for the
/// format of `k`: exponent width at most 10 (no overflow or underflow inside binary64) and
/// `p <= 26` (Veltkamp's splitting on `d >= 27` bits).
pub(crate) fn free_ok(k: &K) -> bool {
    !k.edge && k.p <= 26 && k.max < 1e300
}

/// Knuth's TwoSum: the error `a + b - fl(a + b)`, exact barring overflow.
#[inline(always)]
pub(crate) fn two_sum_err(a: f64, b: f64, s: f64) -> f64 {
    let bb = s - a;
    let aa = s - bb;
    (a - aa) + (b - bb)
}

/// Veltkamp's splitting of `x` into a high half of 26 bits and the rest.
#[inline(always)]
fn split(x: f64) -> (f64, f64) {
    let c = 134_217_729.0 * x; // 2^27 + 1
    let h = c - (c - x);
    (h, x - h)
}

/// Dekker's TwoProduct: the error `a * b - fl(a * b)`, exact barring underflow and
/// overflow (`p` is `fl(a * b)`).
#[inline(always)]
pub(crate) fn two_prod_err(a: f64, b: f64, p: f64) -> f64 {
    let (ah, al) = split(a);
    let (bh, bl) = split(b);
    ((ah * bh - p) + ah * bl + al * bh) + al * bl
}

/// Whether an `exp = 11` operand or result lies where the error terms may be inexact.
#[inline(always)]
pub(crate) fn outside_safe(x: f64) -> bool {
    let a = x.abs();
    a != 0.0 && !(1.0e-271..=1.0e271).contains(&a) // about 2^-900 and 2^900
}

/// Sign of `x` as +1/-1, or 0 for zero (`x` not NaN).
#[inline(always)]
fn signum0(x: f64) -> f64 {
    if x == 0.0 {
        0.0
    } else {
        f64::from_bits(1.0f64.to_bits() | (x.to_bits() & SIGN))
    }
}

/// `x + y`.
#[inline(always)]
pub(crate) fn add1(x: f64, y: f64, k: &K, lvl: u8, rne: bool) -> f64 {
    let s = x + y;
    if lvl == LVL_FREE {
        // `x + y` is `-0.0` only for two `-0.0` operands (nearest-even binary64).
        return round0(s, k, rne);
    }
    if lvl == LVL_NONE {
        return fin0(s, k, rne);
    }
    fin(s, two_sum_err(x, y, s), k, rne)
}

/// `x * y`.
#[inline(always)]
pub(crate) fn mul1(x: f64, y: f64, k: &K, lvl: u8, rne: bool) -> f64 {
    let h = x * y;
    if lvl == LVL_FREE {
        // `x * 0.0` is `-0.0` for a negative `x`: made `+0.0` as `fin0` does.
        return round0(h, k, rne) + 0.0;
    }
    if lvl == LVL_NONE {
        return fin0(h, k, rne);
    }
    fin(h, two_prod_err(x, y, h), k, rne)
}

/// `x / y` (a zero divisor gives the largest magnitude with the sign of `x`).
#[inline(always)]
pub(crate) fn div1(x: f64, y: f64, k: &K, lvl: u8, rne: bool) -> f64 {
    let q = x / y;
    let (hi, lo) = match lvl {
        LVL_NONE | LVL_FREE => (q, 0.0),
        LVL_CHEAP => {
            // Truncation with p <= 26: q truncated to p bits times y is exact, and so is
            // x minus that product (Sterbenz); its sign says whether t overshot.
            let t = f64::from_bits(q.to_bits() & !k.mask);
            let r = x - t * y;
            (t, signum0(r) * signum0(y))
        }
        _ => {
            let ph = q * y;
            let pl = two_prod_err(q, y, ph);
            let r = (x - ph) - pl;
            (q, signum0(r) * signum0(y))
        }
    };
    // A zero divisor and a zero dividend are overridden below, so `round0` only needs
    // the quotients of non-zero operands in range.
    let r = if lvl == LVL_FREE {
        round0(hi, k, rne)
    } else if lvl == LVL_NONE {
        fin0(hi, k, rne)
    } else {
        fin(hi, lo, k, rne)
    };
    let r = if y == 0.0 {
        f64::from_bits(k.max.to_bits() | (x.to_bits() & SIGN))
    } else {
        r
    };
    if x == 0.0 { 0.0 } else { r }
}

/// `sqrt(|x|)`.
#[inline(always)]
pub(crate) fn sqrt1(x: f64, k: &K, lvl: u8, rne: bool) -> f64 {
    let a = x.abs();
    let s = a.sqrt();
    if lvl == LVL_FREE {
        // `sqrt(|x|)` is never `-0.0`.
        return round0(s, k, rne);
    }
    if lvl == LVL_NONE {
        return fin0(s, k, rne);
    }
    let (hi, lo) = match lvl {
        LVL_CHEAP => {
            // Truncation with p <= 26: t * t is exact, and so is a - t * t (Sterbenz).
            let t = f64::from_bits(s.to_bits() & !k.mask);
            (t, a - t * t)
        }
        _ => {
            let ph = s * s;
            let pl = two_prod_err(s, s, ph);
            (s, (a - ph) - pl)
        }
    };
    fin(hi, lo, k, rne)
}

/// Residual level: no error term (the double-rounding theorem covers the width and mode).
pub(crate) const LVL_NONE: u8 = 0;
/// Residual level: truncation at `p <= 26`, where `/` and `sqrt` get their error sign from
/// one exact product of the truncated result.
pub(crate) const LVL_CHEAP: u8 = 1;
/// Residual level: the full error term (TwoSum, or Dekker's TwoProduct).
pub(crate) const LVL_FULL: u8 = 2;
/// Residual level: as [`LVL_NONE`] (no error term), and no range clamp either
/// ([`round0`]): only where the caller proved every result zero or in range
/// (`emu::bounds`).
pub(crate) const LVL_FREE: u8 = 3;

/// The residual level of `+ -` (`p` limit 26), `*` (exact up to 26), `/` (26) and `sqrt` (25).
pub(crate) fn level(k: &K, limit: u32, cheap_trunc: bool) -> u8 {
    match (k.rne, k.p > limit) {
        (true, false) => LVL_NONE,
        (false, false) if cheap_trunc && k.p <= 26 => LVL_CHEAP,
        _ => LVL_FULL,
    }
}

/// `z[i] = op(x[i], y[i], k, lvl, rne)`, with the residual level `lvl` and `rne` turned into
/// compile-time constants (one loop per combination) so that each loop is straight-line code.
/// With `MAX`, also returns whether some `|z[i]|` reached the format's largest magnitude
/// (the emulator's saturation check, made while the values are in registers).
#[inline(always)]
pub(crate) fn map2<const MAX: bool>(
    x: &[f64],
    y: &[f64],
    z: &mut [f64],
    k: &K,
    lvl: u8,
    op: impl Fn(f64, f64, &K, u8, bool) -> f64 + Copy,
) -> bool {
    let max = k.max;
    macro_rules! lp {
        ($e:expr, $r:expr) => {{
            // Copies inside the level's frame of the constants and of the operation (with
            // whatever it captured by value): the loop's stores cannot alias them, so they
            // stay in registers (read through the closure's references, the compiler
            // reloaded them every element and left the `expadd` loop scalar).
            let k_local = *k;
            let k = &k_local;
            let op_local = op;
            let op = &op_local;
            let mut hit = false;
            for ((&a, &b), r) in x.iter().zip(y).zip(z.iter_mut()) {
                let v = op(a, b, k, $e, $r);
                *r = v;
                if MAX {
                    hit |= v.abs() >= max;
                }
            }
            hit
        }};
    }
    crate::simd::dispatch512!(match (lvl, k.rne) {
        (LVL_FREE, false) => lp!(LVL_FREE, false),
        (LVL_FREE, true) => lp!(LVL_FREE, true),
        (LVL_NONE, false) => lp!(LVL_NONE, false),
        (LVL_NONE, true) => lp!(LVL_NONE, true),
        (LVL_CHEAP, false) => lp!(LVL_CHEAP, false),
        (LVL_CHEAP, true) => lp!(LVL_CHEAP, true),
        (_, false) => lp!(LVL_FULL, false),
        (_, true) => lp!(LVL_FULL, true),
    })
}

/// `z[i] = op(x[i], k, lvl, rne)`, as [`map2`].
#[inline(always)]
pub(crate) fn map1<const MAX: bool>(
    x: &[f64],
    z: &mut [f64],
    k: &K,
    lvl: u8,
    op: impl Fn(f64, &K, u8, bool) -> f64 + Copy,
) -> bool {
    let max = k.max;
    macro_rules! lp {
        ($e:expr, $r:expr) => {{
            // Copies inside the level's frame of the constants and of the operation (with
            // whatever it captured by value): the loop's stores cannot alias them, so they
            // stay in registers (read through the closure's references, the compiler
            // reloaded them every element and left the `expadd` loop scalar).
            let k_local = *k;
            let k = &k_local;
            let op_local = op;
            let op = &op_local;
            let mut hit = false;
            for (&a, r) in x.iter().zip(z.iter_mut()) {
                let v = op(a, k, $e, $r);
                *r = v;
                if MAX {
                    hit |= v.abs() >= max;
                }
            }
            hit
        }};
    }
    crate::simd::dispatch512!(match (lvl, k.rne) {
        (LVL_FREE, false) => lp!(LVL_FREE, false),
        (LVL_FREE, true) => lp!(LVL_FREE, true),
        (LVL_NONE, false) => lp!(LVL_NONE, false),
        (LVL_NONE, true) => lp!(LVL_NONE, true),
        (LVL_CHEAP, false) => lp!(LVL_CHEAP, false),
        (LVL_CHEAP, true) => lp!(LVL_CHEAP, true),
        (_, false) => lp!(LVL_FULL, false),
        (_, true) => lp!(LVL_FULL, true),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::format::{Float, Round};

    /// The rounding as it was written before its clamp became binary64 compares: integer
    /// range compare and minimum on the magnitude pattern (the rounding step shared). Kept as
    /// the twin of the clamps of [`fin`] and [`fin0`].
    fn fin_int(hi: f64, lo: f64, k: &K, rne: bool) -> f64 {
        const INF: u64 = 0x7ff0_0000_0000_0000;
        let (sign, r) = round_mag(hi, lo, k, rne);
        let lo_b = k.min.to_bits();
        let ok = r.wrapping_sub(lo_b) <= INF - lo_b;
        let a = r.min(k.max.to_bits()) | sign;
        f64::from_bits(if ok { a } else { 0 })
    }

    /// `fin`, `fin0` and the integer twin agree bit for bit on random patterns (every
    /// exponent, NaNs and infinities included), on the patterns next to each format's
    /// `min`, `max`, rounding midpoints and the wrap past the sign bit, for exponent
    /// widths 2 to 11, several mantissas and both modes.
    #[test]
    fn fin_forms_agree_on_every_kind_of_pattern() {
        let mut s = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            s
        };
        let mut n = 0;
        for (e, m) in [
            (2, 1),
            (3, 5),
            (5, 8),
            (8, 16),
            (8, 23),
            (8, 25),
            (9, 30),
            (10, 40),
            (11, 52),
            (11, 20),
        ] {
            let f = Float::new(e, m).unwrap();
            for round in [Round::NearestEven, Round::Truncate] {
                let k = K::new(&f, round);
                let mut pats: Vec<u64> = (0..20_000).map(|_| next()).collect();
                let d = 52 - m;
                for base in [
                    k.min.to_bits(),
                    k.max.to_bits(),
                    0x7ff0_0000_0000_0000,
                    0x7fff_ffff_ffff_ffff,
                    0x7ff8_0000_0000_0000,
                    0x3ff0_0000_0000_0000,
                    0,
                    1,
                ] {
                    for delta in [0u64, 1, 2, 3] {
                        for off in [0u64, k.half, k.mask, 1 << d, 2 << d] {
                            for sign in [0, SIGN] {
                                pats.push((base.wrapping_add(off).wrapping_add(delta)) | sign);
                                pats.push((base.wrapping_sub(off).wrapping_sub(delta)) | sign);
                            }
                        }
                    }
                }
                for &p in &pats {
                    let hi = f64::from_bits(p);
                    let want = fin_int(hi, 0.0, &k, k.rne);
                    assert_eq!(
                        fin(hi, 0.0, &k, k.rne).to_bits(),
                        want.to_bits(),
                        "{f} {p:#x}"
                    );
                    assert_eq!(
                        fin0(hi, &k, k.rne).to_bits(),
                        want.to_bits(),
                        "{f} {p:#x} fin0"
                    );
                    for lo in [1e-300, -1e-300, f64::from_bits(next())] {
                        assert_eq!(
                            fin(hi, lo, &k, k.rne).to_bits(),
                            fin_int(hi, lo, &k, k.rne).to_bits(),
                            "{f} {p:#x} lo {lo:e}"
                        );
                    }
                    n += 1;
                }
            }
        }
        assert!(n > 400_000, "{n}");
    }

    /// [`round0`] equals [`fin0`] bit for bit on every pattern whose rounded value is zero
    /// (`+0.0`) or inside `[min, max]` in magnitude, and differs on the others (the ones the
    /// clamp exists for: rounded past `max`, below `min`, infinities and NaNs), for the
    /// patterns around each format's `min`, `max` and rounding midpoints and random ones,
    /// exponent widths 2 to 10 and both modes. Also what the element functions at
    /// [`LVL_FREE`] give: [`mul1`] makes a `-0.0` product `+0.0`, as the clamp does.
    #[test]
    fn round0_is_fin0_inside_the_range() {
        let mut s = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            s
        };
        let (mut same, mut differ) = (0, 0);
        for (e, m) in [(2, 1), (3, 5), (5, 8), (8, 16), (8, 23), (8, 25), (10, 20)] {
            let f = Float::new(e, m).unwrap();
            for round in [Round::NearestEven, Round::Truncate] {
                let k = K::new(&f, round);
                let mut pats: Vec<u64> = (0..5_000).map(|_| next()).collect();
                // Random binary64 values inside the format's exponent range.
                let span = (f.emax() - f.emin() + 1) as u64;
                for _ in 0..5_000 {
                    let r = next();
                    let e = (f.emin() as i64 + (r % span) as i64 + 1023) as u64;
                    let v = (r & SIGN) | (e << 52) | (next() >> 12);
                    pats.push(v);
                    // Ties and their neighbours (the dropped bits exactly half, or next to it).
                    let t = (v & !k.mask) | k.half;
                    pats.extend([t, t.wrapping_add(1), t.wrapping_sub(1)]);
                }
                for base in [k.min.to_bits(), k.max.to_bits(), 0x7ff0_0000_0000_0000, 0] {
                    for delta in 0..4u64 {
                        for off in [0u64, k.half, k.mask, k.mask + 1] {
                            for sign in [0, SIGN] {
                                pats.push(base.wrapping_add(off).wrapping_add(delta) | sign);
                                pats.push(base.wrapping_sub(off).wrapping_sub(delta) | sign);
                            }
                        }
                    }
                }
                for &p in &pats {
                    let hi = f64::from_bits(p);
                    let r = round0(hi, &k, k.rne);
                    let c = fin0(hi, &k, k.rne);
                    let a = r.abs();
                    if r.to_bits() == 0 || (a >= k.min && a <= k.max) {
                        assert_eq!(r.to_bits(), c.to_bits(), "{f} {round:?} {p:#x}");
                        same += 1;
                    } else if a != 0.0 {
                        assert_ne!(r.to_bits(), c.to_bits(), "{f} {round:?} {p:#x}");
                        differ += 1;
                    } else {
                        // `-0.0`: the clamp gives `+0.0`.
                        assert_eq!(c.to_bits(), 0);
                    }
                }
                // The element functions, free and clamped, on operands whose results are
                // in range, and on a `-0.0` product.
                let ops = if e >= 3 {
                    &[(1.5, -2.25), (-3.0, 0.0), (0.0, -1.0), (0.75, 0.5)][..]
                } else {
                    &[]
                };
                for &(x, y) in ops {
                    let x = f.round_value(x, Round::NearestEven);
                    let y = f.round_value(y, Round::NearestEven);
                    assert_eq!(
                        mul1(x, y, &k, LVL_FREE, k.rne).to_bits(),
                        mul1(x, y, &k, LVL_NONE, k.rne).to_bits(),
                        "{f} {x} * {y}"
                    );
                    assert_eq!(
                        add1(x, -y, &k, LVL_FREE, k.rne).to_bits(),
                        add1(x, -y, &k, LVL_NONE, k.rne).to_bits(),
                        "{f} {x} - {y}"
                    );
                }
            }
        }
        assert!(same > 60_000 && differ > 50_000, "{same} {differ}");
    }
}
