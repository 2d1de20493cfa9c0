//! Kills for the mutation audit of the float fast paths (`pgr/src/prim/float/fast.rs`:
//! `div1`, `sqrt1`, `fin`; docs/testing.md). `float_widths.rs` builds hard cases at every
//! width, but with positive operands only, and `float_props.rs` draws new random cases on
//! each run; a bug that only bites one sign (the truncated quotient's residual with a
//! negative dividend, say) could pass both. This file is deterministic: fast == reference,
//! bit for bit, for `+ - * /`, `sqrt`, `square` and `recipro`, on values of every sign
//! combination, zeros, the range's edges and values with few mantissa bits, at widths on
//! both sides of each method threshold (`p` = 9 to 53), both rounding modes.

use pgr::format::{Float, FloatParts, Round};
use pgr::prim::float::{BinaryOp, FloatBinary, FloatUnary, UnaryOp};

/// SplitMix64.
fn mix(s: &mut u64) -> u64 {
    *s = s.wrapping_add(0x9e37_79b9_7f4a_7c15);
    let mut z = *s;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A value of `f`: any sign; the exponent anywhere, an eighth of the time at either edge of
/// the range; the mantissa random, sparse (one or two bits) or full; one in 32 a zero.
fn value(f: &Float, s: &mut u64) -> f64 {
    let r = mix(s);
    if r.is_multiple_of(32) {
        return 0.0;
    }
    let span = (f.emax() - f.emin() + 1) as u64;
    let exp = match (r >> 8) % 8 {
        0 => f.emin() + ((r >> 16) % 2) as i32,
        1 => f.emax() - ((r >> 16) % 2) as i32,
        // Near 1, where sums and quotients of two values stay in range.
        2 | 3 => ((r >> 16) % 9) as i32 - 4,
        _ => f.emin() + ((r >> 16) % span) as i32,
    };
    let full = (1u64 << f.man_bits()) - 1;
    let m = mix(s);
    let man = match (r >> 24) % 4 {
        0 => {
            (1u64 << (m % u64::from(f.man_bits()))) | (1u64 << ((m >> 8) % u64::from(f.man_bits())))
        }
        1 => full,
        _ => m & full,
    };
    let p = f.encode(FloatParts {
        sign: (r >> 32) & 1 == 1,
        nonzero: true,
        exp,
        man,
    });
    f.pattern_to_value(p)
}

/// Exponent and mantissa widths: around the double-rounding limits (`p` = 25, 26, 27) and
/// the shipped widths, exponent widths 6, 8, 10 and 11 (where the fast paths fix up the
/// range's edges with the reference).
const FORMATS: [(u32, u32); 12] = [
    (8, 8),
    (8, 16),
    (8, 23),
    (8, 24),
    (8, 25),
    (8, 26),
    (6, 20),
    (10, 25),
    (8, 30),
    (8, 44),
    (11, 40),
    (11, 52),
];

const N: usize = 3000;

#[test]
fn binary_operations_of_every_sign_equal_reference() {
    for (e, m) in FORMATS {
        let f = Float::new(e, m).expect("format");
        let mut s = u64::from(e * 100 + m);
        let x: Vec<f64> = (0..N).map(|_| value(&f, &mut s)).collect();
        let mut y: Vec<f64> = (0..N).map(|_| value(&f, &mut s)).collect();
        // Some divisors equal to the dividend's magnitude or sign-flipped (exact quotients
        // and cancellations), a few zero divisors.
        for k in (0..N).step_by(17) {
            y[k] = if k % 2 == 0 { -x[k] } else { x[k] };
        }
        for op in [
            BinaryOp::Add,
            BinaryOp::Sub,
            BinaryOp::UnsignedAdd,
            BinaryOp::Mult,
            BinaryOp::Div,
        ] {
            for round in [Round::NearestEven, Round::Truncate] {
                let u = FloatBinary::new(op, f, round, 1);
                let mut z = vec![f64::NAN; N];
                u.eval_fast(&x, &y, &mut z).expect("lengths");
                for k in 0..N {
                    let want = f.pattern_to_value(
                        u.eval_ref(f.value_to_pattern(x[k]), f.value_to_pattern(y[k])),
                    );
                    assert_eq!(
                        z[k].to_bits(),
                        want.to_bits(),
                        "{} {f} {round}: x {:e} y {:e}: fast {:e}, reference {want:e}",
                        op.name(),
                        x[k],
                        y[k],
                        z[k]
                    );
                }
            }
        }
    }
}

#[test]
fn unary_operations_of_every_sign_equal_reference() {
    for (e, m) in FORMATS {
        let f = Float::new(e, m).expect("format");
        let mut s = u64::from(e * 1000 + m);
        let x: Vec<f64> = (0..N).map(|_| value(&f, &mut s)).collect();
        for op in [UnaryOp::Sqrt, UnaryOp::Square, UnaryOp::Recipro] {
            for round in [Round::NearestEven, Round::Truncate] {
                let u = FloatUnary::new(op, f, round, 1);
                let mut z = vec![f64::NAN; N];
                u.eval_fast(&x, &mut z).expect("lengths");
                for k in 0..N {
                    let want = f.pattern_to_value(u.eval_ref(f.value_to_pattern(x[k])));
                    assert_eq!(
                        z[k].to_bits(),
                        want.to_bits(),
                        "{op:?} {f} {round}: x {:e}: fast {:e}, reference {want:e}",
                        x[k],
                        z[k]
                    );
                }
            }
        }
    }
}
