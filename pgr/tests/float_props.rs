//! Fast == reference, bit for bit, by property tests at the widths the pipelines use and at
//! widths past the double-rounding limit (p > 25), which exercise the error-term paths.
//! Operands are drawn to hit the hard cases: close exponents (cancellation, ties of sums),
//! mantissas with many trailing zeros (exact products, ties of products), quotients and
//! square roots crafted to land next to a rounding boundary, and the range's edges.

use pgr::format::{Float, Round};
use pgr::prim::float::{BinaryOp, FloatAccum, FloatBinary, FloatUnary, UnaryOp};
use proptest::prelude::*;

const FORMATS: [(u32, u32); 8] = [
    (8, 25),
    (8, 16),
    (8, 23),
    (8, 8),
    (8, 30),
    (11, 40),
    (10, 26),
    (11, 52),
];
const MODES: [Round; 2] = [Round::NearestEven, Round::Truncate];

/// A value of `f` from random bits: exponent anywhere (a quarter of the time near the
/// edges), mantissa with a random number of trailing zeros, random sign, sometimes zero.
fn value(f: &Float, r: u64, s: u64) -> f64 {
    let span = (f.emax() - f.emin() + 1) as u64;
    let e = match s % 8 {
        0 => f.emin() + (r % 3) as i32,
        1 => f.emax() - (r % 3) as i32,
        _ => f.emin() + ((r >> 8) % span) as i32,
    };
    let tz = ((s >> 8) % (f.man_bits() as u64 + 1)) as u32;
    let full = (1u64 << f.man_bits()) - 1;
    let man = match (s >> 32) % 4 {
        // Sparse mantissas (one to three bits set) and runs of ones: their products and
        // sums land exactly on, or right next to, rounding boundaries.
        0 => {
            let b = |k: u64| 1u64 << ((r >> k) % f.man_bits() as u64);
            (b(40) | b(46) | if (s >> 36) & 1 == 1 { b(52) } else { 0 }) & full
        }
        1 => full >> ((r >> 40) % f.man_bits() as u64) << ((r >> 50) % 3) & full,
        _ => ((r >> 20) & full) >> tz << tz,
    };
    if (s >> 16).is_multiple_of(64) {
        return 0.0;
    }
    let p = f.encode(pgr::format::FloatParts {
        sign: (s >> 24) & 1 == 1,
        nonzero: true,
        exp: e,
        man,
    });
    f.pattern_to_value(p)
}

/// A second operand related to `x`: near it (cancellation), a few binades away (guard and
/// sticky bits of sums), or independent.
fn partner(f: &Float, x: f64, r: u64, s: u64) -> f64 {
    let k = pgr::format::Round::NearestEven;
    match s % 4 {
        0 if x != 0.0 => {
            // x with its low mantissa bits changed, maybe the sign flipped.
            let ulp = x.abs() * (2.0f64).powi(-(f.man_bits() as i32));
            let d = ((r % 16) as f64 - 8.0) * ulp;
            let y = f.round_value(x + d, k);
            if (s >> 3) & 1 == 1 { -y } else { y }
        }
        1 if x != 0.0 => {
            let sh = (r % (f.precision() as u64 + 4)) as i32;
            let m = value(f, r.rotate_left(17), s.rotate_left(9)).abs();
            let y = f.round_value(x.abs() * (2.0f64).powi(-sh) * (1.0 + m.fract() * 0.5), k);
            if (s >> 3) & 1 == 1 { -y } else { y }
        }
        2 if x != 0.0 => {
            // Half an ulp of x plus low bits: sums whose binary64 rounding lands on a midpoint.
            let e = x.abs().log2().floor() as i32 - f.man_bits() as i32 - 1;
            let j = (r % (1u64 << f.man_bits())).max(1) as f64;
            let y = (2.0f64).powi(e) * (1.0 + j * (2.0f64).powi(-(f.man_bits() as i32)));
            let y = f.round_value(y, k);
            if (s >> 3) & 1 == 1 { -y } else { y }
        }
        _ => value(f, r.rotate_left(29), s.rotate_left(13)),
    }
}

/// `a^-1 mod m` for odd `m` (extended Euclid).
fn inv_mod(a: i128, m: i128) -> i128 {
    let (mut r0, mut r1, mut s0, mut s1) = (a.rem_euclid(m), m, 1i128, 0i128);
    while r1 != 0 {
        let q = r0 / r1;
        (r0, r1) = (r1, r0 - q * r1);
        (s0, s1) = (s1, s0 - q * s1);
    }
    s0.rem_euclid(m)
}

/// Two `p`-bit significands `X, Y` (in `[2^(p-1), 2^p)`, returned scaled into `[1, 2)`)
/// with `X * 2^k - M * Y = ±1` for some `M` in `[2^k, 2^(k+1))`: with `k = p` (`mid`) `M`
/// is odd and `X / Y` lies within `1 / (Y 2^p)` of a midpoint between `p`-bit numbers; with
/// `k = p - 1` it lies as close to the `p`-bit number `M / 2^k`. For `p >= 29` that is
/// closer than binary64 resolves, so the binary64 quotient lands exactly on the boundary
/// and only the residual can tell the side.
fn near_boundary_quotient(p: u32, r: u64, mid: bool) -> Option<(f64, f64)> {
    let k = if mid { p } else { p - 1 };
    let lo = 1i128 << (p - 1);
    let y = (lo | (r as i128 & (lo - 1))) | 1;
    let inv = inv_mod((1i128 << k) % y, y);
    for sign in [1i128, -1] {
        let mut x = (sign * inv).rem_euclid(y);
        while x < lo {
            x += y;
        }
        if x >= 2 * lo {
            continue;
        }
        let num = (x << k) - sign;
        let m = num / y;
        if num % y == 0 && m >= 1i128 << k && m < 1i128 << (k + 1) {
            let sc = (2.0f64).powi(-(p as i32 - 1));
            return Some((x as f64 * sc, y as f64 * sc));
        }
    }
    None
}

/// For `x / y`: an `x` such that `x / y` lies next to a `p`-bit number or a midpoint.
fn crafted_dividend(f: &Float, y: f64, q: f64, mid: bool) -> f64 {
    let q = if mid {
        q * (1.0 + (2.0f64).powi(-(f.precision() as i32)))
    } else {
        q
    };
    f.round_value(q * y, Round::NearestEven)
}

fn assert_same(f: &Float, what: &str, x: f64, y: f64, fast: f64, want: u128) {
    assert_eq!(
        fast.to_bits(),
        f.pattern_to_value(want).to_bits(),
        "{what} {f}: x={x:e} y={y:e} fast={fast:e} ref={:e}",
        f.pattern_to_value(want)
    );
}

fn run_binary(seed: &[(u64, u64, u64, u64)]) {
    for &(e, m) in &FORMATS {
        let f = Float::new(e, m).unwrap();
        let mut xs = Vec::new();
        let mut ys = Vec::new();
        for &(a, b, c, d) in seed {
            let x = value(&f, a, b);
            xs.push(x);
            ys.push(partner(&f, x, c, d));
        }
        // Quotients next to rounding boundaries.
        let mut dx = Vec::new();
        let mut dy = Vec::new();
        for (i, &(a, b, c, d)) in seed.iter().enumerate() {
            let y = value(&f, c, d);
            let q = value(&f, a, b);
            dx.push(crafted_dividend(&f, y, q, i % 2 == 0));
            dy.push(y);
        }
        // Quotients closer to a rounding boundary than binary64 resolves (p >= 28 only).
        if f.precision() >= 28 {
            for (i, &(a, b, _, _)) in seed.iter().enumerate() {
                if let Some((x, y)) = near_boundary_quotient(f.precision(), a, i % 2 == 0) {
                    let sh = (b % 40) as i32 - 20;
                    let sy = if (b >> 8) & 1 == 1 { -1.0 } else { 1.0 };
                    dx.push(x);
                    dy.push(sy * y * (2.0f64).powi(sh));
                }
            }
            assert!(
                dx.len() > seed.len() + seed.len() / 8,
                "too few crafted quotients"
            );
        }
        for op in [
            BinaryOp::Add,
            BinaryOp::Sub,
            BinaryOp::UnsignedAdd,
            BinaryOp::Mult,
            BinaryOp::Div,
        ] {
            for round in MODES {
                let u = FloatBinary::new(op, f, round, 1);
                for (xs, ys) in [(&xs, &ys), (&dx, &dy)] {
                    let mut z = vec![0.0; xs.len()];
                    u.eval_fast(xs, ys, &mut z).unwrap();
                    for i in 0..xs.len() {
                        let want = u.eval_ref(f.value_to_pattern(xs[i]), f.value_to_pattern(ys[i]));
                        assert_same(
                            &f,
                            &format!("{} {round}", op.name()),
                            xs[i],
                            ys[i],
                            z[i],
                            want,
                        );
                    }
                }
            }
        }
    }
}

fn run_unary(seed: &[(u64, u64)]) {
    for &(e, m) in &FORMATS {
        let f = Float::new(e, m).unwrap();
        let mut xs: Vec<f64> = seed.iter().map(|&(a, b)| value(&f, a, b)).collect();
        // Squares of values and of midpoints: square roots next to rounding boundaries.
        for (i, &(a, b)) in seed.iter().enumerate() {
            let s = value(&f, b, a).abs();
            xs.push(crafted_dividend(&f, s, s, i % 2 == 0));
        }
        for op in [
            UnaryOp::Sqrt,
            UnaryOp::Square,
            UnaryOp::Recipro,
            UnaryOp::Negate,
            UnaryOp::Abs,
            UnaryOp::ExpAdd(3),
            UnaryOp::ExpAdd(-70),
        ] {
            for round in MODES {
                let u = FloatUnary::new(op, f, round, 1);
                let mut z = vec![0.0; xs.len()];
                u.eval_fast(&xs, &mut z).unwrap();
                for i in 0..xs.len() {
                    let want = u.eval_ref(f.value_to_pattern(xs[i]));
                    assert_same(&f, &format!("{op:?} {round}"), xs[i], 0.0, z[i], want);
                }
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn binary_fast_equals_reference(seed in prop::collection::vec(any::<(u64, u64, u64, u64)>(), 256)) {
        run_binary(&seed);
    }

    #[test]
    fn unary_fast_equals_reference(seed in prop::collection::vec(any::<(u64, u64)>(), 256)) {
        run_unary(&seed);
    }

    #[test]
    fn accum_fast_equals_reference(seed in prop::collection::vec(any::<(u64, u64)>(), 64), which in 0usize..4) {
        // Accumulators of the same, a wider and a narrower format than the input.
        let pairs = [((8, 16), (8, 16)), ((8, 16), (11, 40)), ((8, 23), (8, 16)), ((11, 52), (11, 52))];
        let ((ie, im), (ae, am)) = pairs[which];
        let fi = Float::new(ie, im).unwrap();
        let fa = Float::new(ae, am).unwrap();
        let xs: Vec<f64> = seed.iter().map(|&(a, b)| value(&fi, a, b)).collect();
        for round in MODES {
            let u = FloatAccum { input: fi, acc: fa, round, latency: 1 };
            let pats: Vec<u128> = xs.iter().map(|&x| fi.value_to_pattern(x)).collect();
            let want = u.eval_ref(0, &pats);
            let got = u.eval_fast(0.0, &xs);
            prop_assert_eq!(got.to_bits(), fa.pattern_to_value(want).to_bits(), "{} {} {}", fi, fa, round);
        }
    }
}
#[test]
fn crafted_quotients_hit_midpoints() {
    // The crafted operands must really put the binary64 quotient on a rounding boundary,
    // or the residual path above would go untested.
    for (p, mid) in [(31u32, true), (31, false), (41, true), (41, false)] {
        let d = 53 - p;
        let mut hits = 0;
        for r in 0..64u64 {
            if let Some((x, y)) =
                near_boundary_quotient(p, r.wrapping_mul(0x9e37_79b9_7f4a_7c15), mid)
            {
                let low = (x / y).to_bits() & ((1u64 << d) - 1);
                assert_eq!(low, if mid { 1 << (d - 1) } else { 0 }, "p={p} x={x} y={y}");
                hits += 1;
            }
        }
        assert!(hits >= 16, "p={p}: only {hits} crafted quotients");
    }
}

/// A value of `f` with its exponent in `lo..=hi`.
fn value_in(f: &Float, r: u64, lo: i32, hi: i32) -> f64 {
    let e = lo + (r % (hi - lo + 1) as u64) as i32;
    let man = (r >> 11) & ((1u64 << f.man_bits()) - 1);
    let p = f.encode(pgr::format::FloatParts {
        sign: r >> 63 == 1,
        nonzero: true,
        exp: e,
        man,
    });
    f.pattern_to_value(p)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 32, ..ProptestConfig::default() })]

    /// Exponent width 11 reaches binary64's limits, where Dekker's splitting overflows and
    /// its error terms underflow: the fast path must hand those elements to the reference.
    #[test]
    fn exp11_range_edges(seed in prop::collection::vec(any::<(u64, u64)>(), 256)) {
        for man in [52, 40, 20] {
            let f = Float::new(11, man).unwrap();
            let mut xs = Vec::new();
            let mut ys = Vec::new();
            for &(a, b) in &seed {
                let (x, y) = match a % 4 {
                    0 => (value_in(&f, a, 990, 1023), value_in(&f, b, -1022, -960)),
                    1 => (value_in(&f, a, -1022, -1000), value_in(&f, b, -30, 30)),
                    2 => (value_in(&f, a, 960, 1023), value_in(&f, b, 960, 1023)),
                    _ => (value_in(&f, a, -520, -500), value_in(&f, b, -520, -500)),
                };
                xs.push(x);
                ys.push(y);
            }
            for round in MODES {
                for op in [BinaryOp::Mult, BinaryOp::Div] {
                    let u = FloatBinary::new(op, f, round, 1);
                    let mut z = vec![0.0; xs.len()];
                    u.eval_fast(&xs, &ys, &mut z).unwrap();
                    for i in 0..xs.len() {
                        let want = u.eval_ref(f.value_to_pattern(xs[i]), f.value_to_pattern(ys[i]));
                        prop_assert_eq!(z[i].to_bits(), f.pattern_to_value(want).to_bits(), "{} {} {} x={:e} y={:e}", op.name(), f, round, xs[i], ys[i]);
                    }
                }
                for op in [UnaryOp::Sqrt, UnaryOp::Square, UnaryOp::Recipro] {
                    let u = FloatUnary::new(op, f, round, 1);
                    let mut z = vec![0.0; xs.len()];
                    u.eval_fast(&xs, &mut z).unwrap();
                    for i in 0..xs.len() {
                        let want = u.eval_ref(f.value_to_pattern(xs[i]));
                        prop_assert_eq!(z[i].to_bits(), f.pattern_to_value(want).to_bits(), "{:?} {} {} x={:e}", op, f, round, xs[i]);
                    }
                }
            }
        }
    }
}
