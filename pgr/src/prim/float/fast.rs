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

/// Pattern of `+inf`.
const INF: u64 = 0x7ff0_0000_0000_0000;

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
#[inline(always)]
pub(crate) fn fin(hi: f64, lo: f64, k: &K, rne: bool) -> f64 {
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
    // The clamp on the magnitude pattern (ordered as the values for non-negative
    // binary64): `r` in `[min, +inf]` saturates to `max`; anything else (below `min`, a
    // NaN pattern, or a pattern wrapped past the sign bit) flushes to `+0.0`. One unsigned
    // range compare and a minimum, so the loops get vector integer compares and selects.
    let lo_b = k.min.to_bits();
    let ok = r.wrapping_sub(lo_b) <= INF - lo_b;
    let a = r.min(k.max.to_bits()) | sign;
    f64::from_bits(if ok { a } else { 0 })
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
    let lo = if lvl > 0 { two_sum_err(x, y, s) } else { 0.0 };
    fin(s, lo, k, rne)
}

/// `x * y`.
#[inline(always)]
pub(crate) fn mul1(x: f64, y: f64, k: &K, lvl: u8, rne: bool) -> f64 {
    let h = x * y;
    let lo = if lvl > 0 { two_prod_err(x, y, h) } else { 0.0 };
    fin(h, lo, k, rne)
}

/// `x / y` (a zero divisor gives the largest magnitude with the sign of `x`).
#[inline(always)]
pub(crate) fn div1(x: f64, y: f64, k: &K, lvl: u8, rne: bool) -> f64 {
    let q = x / y;
    let (hi, lo) = match lvl {
        0 => (q, 0.0),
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
    let r = fin(hi, lo, k, rne);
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
    let (hi, lo) = match lvl {
        0 => (s, 0.0),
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
    op: impl Fn(f64, f64, &K, u8, bool) -> f64,
) -> bool {
    let max = k.max;
    macro_rules! lp {
        ($e:expr, $r:expr) => {{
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
    op: impl Fn(f64, &K, u8, bool) -> f64,
) -> bool {
    let max = k.max;
    macro_rules! lp {
        ($e:expr, $r:expr) => {{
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
        (LVL_NONE, false) => lp!(LVL_NONE, false),
        (LVL_NONE, true) => lp!(LVL_NONE, true),
        (LVL_CHEAP, false) => lp!(LVL_CHEAP, false),
        (LVL_CHEAP, true) => lp!(LVL_CHEAP, true),
        (_, false) => lp!(LVL_FULL, false),
        (_, true) => lp!(LVL_FULL, true),
    })
}
