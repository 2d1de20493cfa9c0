//! The float primitives' fast paths choose their method by the precision `p`: a plain
//! binary64 operation where it is exact or rounds correctly (`p <= 26` for `+ - *`, sums of
//! `pg_float_accum`), an error term (TwoSum, Dekker's TwoProduct) above. The boundary is
//! where double rounding starts: the binary64 result lands exactly on a midpoint between
//! `p`-bit numbers although the exact result lies off it, and the second rounding (ties to
//! even) then goes the wrong way. Random operands almost never hit that (about one pair in
//! `2^(53 - p)`), so this file builds such operands at every mantissa width 8..=52 (exponent
//! widths 8 and 11) and checks fast == reference == the correctly rounded result computed in
//! integers. It also checks that the hard cases exist wherever the threshold matters, so a
//! threshold moved up by even one bit fails here (see docs/testing.md).

use pgr::format::{Float, Round};
use pgr::prim::float::{BinaryOp, FloatAccum, FloatBinary, FloatUnary, UnaryOp};

/// SplitMix64.
fn mix(s: &mut u64) -> u64 {
    *s = s.wrapping_add(0x9e37_79b9_7f4a_7c15);
    let mut z = *s;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

fn bits(x: u128) -> u32 {
    128 - x.leading_zeros()
}

/// `x` rounded to `p` significant bits, nearest-even, as an integer times `2^shift`.
fn rne(x: u128, p: u32) -> (u128, u32) {
    let b = bits(x);
    if b <= p {
        return (x, 0);
    }
    let d = b - p;
    let (q, rem, half) = (x >> d, x & ((1u128 << d) - 1), 1u128 << (d - 1));
    let up = rem > half || (rem == half && q & 1 == 1);
    (q + up as u128, d)
}

/// The product of two `p`-bit significands rounded once to `p` bits and, for comparison,
/// rounded first to binary64's 53 bits and then to `p` (double rounding), both as values of
/// `X Y 2^-(2p - 2)` (operands in `[1, 2)`).
fn product_roundings(x: u128, y: u128, p: u32) -> (f64, f64) {
    let prod = x * y;
    let sc = -2 * (p as i32 - 1);
    let (q, d) = rne(prod, p);
    let once = q as f64 * (2.0f64).powi(d as i32 + sc);
    let (q53, d53) = rne(prod, 53);
    let (q2, d2) = rne(q53, p);
    let twice = q2 as f64 * (2.0f64).powi((d53 + d2) as i32 + sc);
    (once, twice)
}

/// `a^-1 mod 2^k` for odd `a` (Newton's iteration).
fn inv_pow2(a: u128, k: u32) -> u128 {
    let mask = if k >= 128 {
        u128::MAX
    } else {
        (1u128 << k) - 1
    };
    let mut inv = 1u128;
    for _ in 0..7 {
        inv = inv.wrapping_mul(2u128.wrapping_sub(a.wrapping_mul(inv))) & mask;
    }
    inv
}

/// Pairs of `p`-bit significands (in `[2^(p-1), 2^p)`) whose exact product lies one unit
/// (of the product's last bit) off a midpoint between `p`-bit numbers: `X Y = 2^(D-1) ± 1
/// mod 2^D` with `D` the product's bits beyond `p`. `X = t Y^-1 mod 2^D`, then moved into
/// range.
fn near_midpoint_products(p: u32, seed: u64, want: usize) -> Vec<(u128, u128)> {
    let (lo, hi) = (1u128 << (p - 1), 1u128 << p);
    let mut s = seed;
    let mut out = Vec::new();
    for _ in 0..4000 {
        if out.len() >= want {
            break;
        }
        let y = lo | (mix(&mut s) as u128 & (lo - 1)) | 1;
        for b in [2 * p, 2 * p - 1] {
            let d = b - p;
            if d < 2 {
                continue;
            }
            let m = 1u128 << d;
            for t in [m / 2 + 1, m / 2 - 1] {
                let mut x = t * inv_pow2(y, d) % m;
                while x < lo {
                    x += m;
                }
                if x < hi && bits(x * y) == b {
                    out.push((x, y));
                }
            }
        }
    }
    out
}

fn formats() -> Vec<Float> {
    let mut v = Vec::new();
    for man in 8..=52 {
        v.push(Float::new(8, man).unwrap());
    }
    for man in [20, 26, 27, 30, 40, 52] {
        v.push(Float::new(11, man).unwrap());
    }
    v
}

fn check_binary(f: &Float, op: BinaryOp, xs: &[f64], ys: &[f64], want: &[f64]) {
    let u = FloatBinary::new(op, *f, Round::NearestEven, 1);
    let mut z = vec![0.0; xs.len()];
    u.eval_fast(xs, ys, &mut z).unwrap();
    for k in 0..xs.len() {
        let r =
            f.pattern_to_value(u.eval_ref(f.value_to_pattern(xs[k]), f.value_to_pattern(ys[k])));
        assert_eq!(
            r.to_bits(),
            want[k].to_bits(),
            "{} {f}: reference {r:e}, correctly rounded {:e} (x={:e} y={:e})",
            op.name(),
            want[k],
            xs[k],
            ys[k]
        );
        assert_eq!(
            z[k].to_bits(),
            r.to_bits(),
            "{} {f}: fast {:e}, reference {r:e} (x={:e} y={:e})",
            op.name(),
            z[k],
            xs[k],
            ys[k]
        );
    }
}

/// Sums just above a midpoint: `x = 1 + j 2^-(p-1)` (any `p`-bit number in `[1, 2)`), `y =
/// 2^-p (1 + 2^-(p-1))` (half an ulp of `x` and a little), so the correct sum is `x` plus one
/// ulp; binary64 keeps the little part (`2^-(2p-1)`) only for `p <= 26`, else it rounds onto
/// the midpoint and ties to even pick `x` when `j` is even. Checked through `+`, `-` (with
/// `-y`), the unsigned add and `pg_float_accum`, at scales `2^-20 .. 2^20` and both signs.
#[test]
fn sums_next_to_midpoints_at_every_width() {
    for f in formats() {
        let p = f.precision();
        let ulp = (2.0f64).powi(-(p as i32 - 1));
        let little = (2.0f64).powi(-(2 * p as i32 - 1));
        let (mut xs, mut ys, mut nys, mut want) = (vec![], vec![], vec![], vec![]);
        let mut s = p as u64;
        for k in 0..64 {
            // j even (the hard case for ties to even) and odd, the ends of the binade too.
            let j = match k {
                0 => 0,
                1 => (1u64 << (p - 1)) - 1,
                _ => mix(&mut s) % (1u64 << (p - 1)),
            };
            let sc = (2.0f64).powi((k % 41) - 20) * if k % 3 == 0 { -1.0 } else { 1.0 };
            let x = (1.0 + j as f64 * ulp) * sc;
            let y = (0.5 * ulp + little) * sc;
            xs.push(x);
            ys.push(y);
            nys.push(-y);
            want.push((1.0 + (j + 1) as f64 * ulp) * sc);
        }
        // The case is hard: binary64 alone gets it wrong for 26 < p < 53 (j = 0 is even).
        let naive = f.round_value(xs[0] + ys[0], Round::NearestEven);
        assert_eq!(
            naive == want[0],
            p <= 26 || p == 53,
            "{f}: binary64 sum {naive:e}"
        );
        check_binary(&f, BinaryOp::Add, &xs, &ys, &want);
        check_binary(&f, BinaryOp::Sub, &xs, &nys, &want);
        let uw: Vec<f64> = want.iter().map(|w| w.abs() * xs[0].signum()).collect();
        let ux: Vec<f64> = xs.iter().map(|x| x.abs() * xs[0].signum()).collect();
        check_binary(&f, BinaryOp::UnsignedAdd, &ux, &ys, &uw);
        for round in [Round::NearestEven, Round::Truncate] {
            let u = FloatAccum {
                input: f,
                acc: f,
                round,
                latency: 1,
            };
            for k in 0..xs.len() {
                let pats = [f.value_to_pattern(xs[k]), f.value_to_pattern(ys[k])];
                let r = f.pattern_to_value(u.eval_ref(0, &pats));
                if round == Round::NearestEven {
                    assert_eq!(r.to_bits(), want[k].to_bits(), "accum {f}: reference {r:e}");
                }
                let got = u.eval_fast(0.0, &[xs[k], ys[k]]);
                assert_eq!(
                    got.to_bits(),
                    r.to_bits(),
                    "accum {f} {round}: fast {got:e}, reference {r:e}"
                );
            }
        }
    }
}

/// Products one unit off a midpoint (see [`near_midpoint_products`]), through `*` and, with
/// `x = y` where such squares exist, the square unit. For `p >= 28` the binary64 product of
/// every such pair rounds onto the midpoint; the test asserts that at least some pairs are
/// hard (double rounding wrong) at every `p >= 27`, and that there are none at `p <= 26`.
#[test]
fn products_next_to_midpoints_at_every_width() {
    for f in formats() {
        let p = f.precision();
        let pairs = near_midpoint_products(p, 17 * p as u64, 64);
        assert!(
            pairs.len() >= 32,
            "{f}: only {} crafted products",
            pairs.len()
        );
        let sc = (2.0f64).powi(-(p as i32 - 1));
        let (mut xs, mut ys, mut want) = (vec![], vec![], vec![]);
        let mut hard = 0;
        for (k, &(x, y)) in pairs.iter().enumerate() {
            let (once, twice) = product_roundings(x, y, p);
            hard += (once != twice) as usize;
            let sh = (2.0f64).powi((k % 21) as i32 - 10);
            let sx = if k % 2 == 0 { -sh } else { sh };
            xs.push(x as f64 * sc * sx);
            ys.push(y as f64 * sc * sh);
            want.push(once * sx * sh);
        }
        if p <= 26 || p == 53 {
            assert_eq!(
                hard, 0,
                "{f}: no double rounding at p <= 26 (exact) or p = 53"
            );
        } else {
            assert!(
                hard > 0,
                "{f}: no crafted product is a double-rounding case"
            );
        }
        check_binary(&f, BinaryOp::Mult, &xs, &ys, &want);
    }
}

/// Squares next to midpoints: `x` with `x^2 = 2^(D-1) ± 1 mod 2^D` (square roots modulo a
/// power of two, by Hensel lifting; the target is 1 mod 8, so they exist), through the
/// square unit.
#[test]
fn squares_next_to_midpoints_at_every_width() {
    for f in formats() {
        let p = f.precision();
        let (lo, hi) = (1u128 << (p - 1), 1u128 << p);
        let (mut xs, mut want) = (vec![], vec![]);
        let mut hard = 0;
        for b in [2 * p, 2 * p - 1] {
            let d = b - p;
            if d < 4 {
                continue;
            }
            let m = 1u128 << d;
            for t in [m / 2 + 1, m / 2 - 1] {
                if t % 8 != 1 {
                    continue;
                }
                // r^2 = t mod 2^k, lifted one bit at a time.
                let mut r = 1u128;
                for k in 3..d {
                    if (r * r).wrapping_sub(t) & ((1u128 << (k + 1)) - 1) != 0 {
                        r += 1u128 << (k - 1);
                    }
                }
                for c in [r, m - r, (r + m / 2) % m, (m + m / 2 - r) % m] {
                    let mut x = c;
                    while x < lo {
                        x += m;
                    }
                    while x < hi {
                        if bits(x * x) == b && (x * x) % m == t {
                            let (once, twice) = product_roundings(x, x, p);
                            hard += (once != twice) as usize;
                            xs.push(x as f64 * (2.0f64).powi(-(p as i32 - 1)));
                            want.push(once);
                        }
                        x += m;
                    }
                }
            }
        }
        if (28..=52).contains(&p) {
            assert!(
                hard > 0,
                "{f}: no crafted square is a double-rounding case ({} squares)",
                xs.len()
            );
        }
        let u = FloatUnary::new(UnaryOp::Square, f, Round::NearestEven, 1);
        let mut z = vec![0.0; xs.len()];
        u.eval_fast(&xs, &mut z).unwrap();
        for k in 0..xs.len() {
            let r = f.pattern_to_value(u.eval_ref(f.value_to_pattern(xs[k])));
            assert_eq!(
                r.to_bits(),
                want[k].to_bits(),
                "square {f}: reference {r:e}, want {:e}",
                want[k]
            );
            assert_eq!(
                z[k].to_bits(),
                r.to_bits(),
                "square {f}: fast {:e}, reference {r:e} (x={:e})",
                z[k],
                xs[k]
            );
        }
    }
}

/// `a^-1 mod m` for `a` coprime to `m` (extended Euclid).
fn inv_mod(a: i128, m: i128) -> i128 {
    let (mut r0, mut r1, mut s0, mut s1) = (a.rem_euclid(m), m, 1i128, 0i128);
    while r1 != 0 {
        let q = r0 / r1;
        (r0, r1) = (r1, r0 - q * r1);
        (s0, s1) = (s1, s0 - q * s1);
    }
    s0.rem_euclid(m)
}

/// Quotients next to rounding boundaries at every width: `X 2^k - M Y = s` (`s = ±1`) for
/// `p`-bit `X, Y`, so `X / Y = M 2^-k + s / (Y 2^k)`. With `k = p` (`M` odd) that is a
/// midpoint and a little, and nearest-even must go to `M + s`; with `k = p - 1` it is a
/// `p`-bit number and a little, and truncation must give `M` (s = +1) or `M - 1` (s = -1).
/// For `p >= 28` the little part is below binary64's resolution: only the residual can tell
/// the side.
#[test]
fn quotients_next_to_boundaries_at_every_width() {
    for f in formats() {
        let p = f.precision();
        let (lo, hi) = (1i128 << (p - 1), 1i128 << p);
        let sc = (2.0f64).powi(-(p as i32 - 1));
        for (round, k) in [(Round::NearestEven, p), (Round::Truncate, p - 1)] {
            let (mut xs, mut ys, mut want) = (vec![], vec![], vec![]);
            let mut s = 31 * p as u64 + k as u64;
            for _ in 0..400 {
                let y = lo | (mix(&mut s) as i128 & (lo - 1)) | 1;
                for sign in [1i128, -1] {
                    let mut x = (sign * inv_mod((1i128 << k) % y, y)).rem_euclid(y);
                    while x < lo {
                        x += y;
                    }
                    if x >= hi {
                        continue;
                    }
                    let num = (x << k) - sign;
                    let m = num / y;
                    if num % y != 0 || m < 1i128 << k || m >= 1i128 << (k + 1) {
                        continue;
                    }
                    let q = match round {
                        Round::NearestEven => m + sign,
                        Round::Truncate => m - (sign < 0) as i128,
                    };
                    xs.push(x as f64 * sc);
                    ys.push(y as f64 * sc);
                    want.push(q as f64 * (2.0f64).powi(-(k as i32)));
                }
            }
            assert!(
                xs.len() >= 16,
                "{f} {round}: only {} crafted quotients",
                xs.len()
            );
            let u = FloatBinary::new(BinaryOp::Div, f, round, 1);
            let mut z = vec![0.0; xs.len()];
            u.eval_fast(&xs, &ys, &mut z).unwrap();
            for i in 0..xs.len() {
                let r = f.pattern_to_value(
                    u.eval_ref(f.value_to_pattern(xs[i]), f.value_to_pattern(ys[i])),
                );
                assert_eq!(
                    r.to_bits(),
                    want[i].to_bits(),
                    "div {f} {round}: reference {r:e}, want {:e}",
                    want[i]
                );
                assert_eq!(
                    z[i].to_bits(),
                    r.to_bits(),
                    "div {f} {round}: fast {:e}, reference {r:e} (x={:e} y={:e})",
                    z[i],
                    xs[i],
                    ys[i]
                );
            }
        }
    }
}

/// Square roots next to rounding boundaries at every width, at scales `4^-8 .. 4^8`.
/// Nearest even: `sqrt(4 - 2^(2-p)) = 2 - 2^-p - 2^-(2p+2) - ...`, just below the midpoint
/// `2 - 2^-p` between the largest `p`-bit number under 2 and 2; binary64 lands on that
/// midpoint for `p >= 26` (the bound of 25 where `sqrt` needs its residual), and ties to even
/// would then give 2. Truncation: `sqrt(1 + 2^-(p-2)) = 1 + 2^-(p-1) - 2^-(2p-1) + ...`, just
/// below a `p`-bit number, onto which binary64 rounds for `p >= 27`.
#[test]
fn square_roots_next_to_boundaries_at_every_width() {
    for f in formats() {
        let p = f.precision() as i32;
        for (round, x, want) in [
            (
                Round::NearestEven,
                4.0 - (2.0f64).powi(2 - p),
                2.0 - (2.0f64).powi(1 - p),
            ),
            (Round::Truncate, 1.0 + (2.0f64).powi(2 - p), 1.0),
        ] {
            let xs: Vec<f64> = (-8..=8).map(|e| x * (4.0f64).powi(e)).collect();
            let u = FloatUnary::new(UnaryOp::Sqrt, f, round, 1);
            let mut z = vec![0.0; xs.len()];
            u.eval_fast(&xs, &mut z).unwrap();
            for (k, e) in (-8..=8).enumerate() {
                let w = want * (2.0f64).powi(e);
                let r = f.pattern_to_value(u.eval_ref(f.value_to_pattern(xs[k])));
                assert_eq!(
                    r.to_bits(),
                    w.to_bits(),
                    "sqrt {f} {round}: reference {r:e}, want {w:e}"
                );
                assert_eq!(
                    z[k].to_bits(),
                    r.to_bits(),
                    "sqrt {f} {round}: fast {:e}, reference {r:e}",
                    z[k]
                );
            }
        }
    }
}

/// Reciprocals whose binary64 value lands exactly on a midpoint between `p`-bit numbers
/// on the wrong side's tie (double rounding would be wrong), found by search over odd
/// `p`-bit divisors `y` (about one in `2^(54-p)` is such a case; up to four per width),
/// checked through the reciprocal unit. At `p = 27` (mantissa 26, the first width above
/// the plain path's limit) the search takes a few million divisions.
#[test]
fn reciprocals_on_binary64_midpoints() {
    for man in [26, 27, 29, 35, 44, 51] {
        let f = Float::new(8, man).unwrap();
        let p = f.precision();
        let d = 53 - p;
        let (mid, low) = (1u64 << (d - 1), (1u64 << d) - 1);
        let sc = (2.0f64).powi(-(p as i32 - 1));
        let u = FloatUnary::new(UnaryOp::Recipro, f, Round::NearestEven, 1);
        let mut ys = Vec::new();
        let mut y = (1u64 << (p - 1)) + 1;
        while ys.len() < 4 && y < 1u64 << p {
            let yv = y as f64 * sc;
            let q = 1.0 / yv;
            if q.to_bits() & low == mid {
                let r = f.pattern_to_value(u.eval_ref(f.value_to_pattern(yv)));
                if r != f.round_value(q, Round::NearestEven) {
                    ys.push(yv);
                }
            }
            y += 2;
        }
        assert!(
            !ys.is_empty(),
            "{f}: no reciprocal is a double-rounding case"
        );
        let mut z = vec![0.0; ys.len()];
        u.eval_fast(&ys, &mut z).unwrap();
        for k in 0..ys.len() {
            let r = f.pattern_to_value(u.eval_ref(f.value_to_pattern(ys[k])));
            assert_eq!(
                z[k].to_bits(),
                r.to_bits(),
                "recipro {f}: fast {:e}, reference {r:e} (y={:e})",
                z[k],
                ys[k]
            );
        }
    }
}
