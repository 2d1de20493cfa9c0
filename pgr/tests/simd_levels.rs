//! The fast paths give the reference's bits on each instruction-set level of [`pgr::simd`]
//! that the processor has: portable, AVX2 and AVX-512, each forced on this thread. A level
//! the processor lacks is NOT run (its kernels cannot execute here); every test says on
//! stderr which levels it ran and which it did not (an AVX2-only machine never covers
//! AVX-512), and `PGR_REQUIRE_SIMD=avx512` makes a missing level fail.

mod emu_common;

use emu_common::*;
use pgr::emu::{Evaluator, HostArrays};
use pgr::format::{Float, Round};
use pgr::ir::Role;
use pgr::prim::fix::{AddSub, PgFixAccum, PgFixAddSub};
use pgr::prim::float::{BinaryOp, FloatBinary, FloatUnary, UnaryOp};
use pgr::prim::log::{
    MulDiv, PgConvFtoL, PgConvLtoF, PgLogExpAdd, PgLogMulDiv, PgLogShift, PgLogUnsignedAdd,
    PgLogUnsignedAddItp,
};
use pgr::simd::Level;

/// Random patterns of `bits` bits, with the all-zero, all-one and single-bit edges.
fn patterns(rng: &mut Rng, bits: u32, n: usize) -> Vec<u64> {
    let m = u64::MAX >> (64 - bits);
    let mut v: Vec<u64> = (0..n).map(|_| rng.next_u64() & m).collect();
    v.extend([0, m, 1, m >> 1, 1 << (bits - 1), (1 << (bits - 1)) - 1]);
    v.extend((0..bits).map(|b| 1u64 << b));
    v
}

fn check_u2(
    what: &str,
    l: Level,
    x: &[u64],
    y: &[u64],
    fast: impl Fn(&[u64], &[u64], &mut [u64]),
    r: impl Fn(u64, u64) -> u64,
) {
    let mut z = vec![0; x.len()];
    fast(x, y, &mut z);
    for k in 0..x.len() {
        assert_eq!(
            z[k],
            r(x[k], y[k]),
            "{what} at {l:?}: x {:#x} y {:#x}",
            x[k],
            y[k]
        );
    }
}

fn check_u1(
    what: &str,
    l: Level,
    x: &[u64],
    fast: impl Fn(&[u64], &mut [u64]),
    r: impl Fn(u64) -> u64,
) {
    let mut z = vec![0; x.len()];
    fast(x, &mut z);
    for k in 0..x.len() {
        assert_eq!(z[k], r(x[k]), "{what} at {l:?}: x {:#x}", x[k]);
    }
}

#[test]
fn log_and_fix_primitives_equal_reference_on_each_available_level() {
    let mut rng = Rng(77);
    let n = 4000;
    let add = PgLogUnsignedAdd::new(17, 8, 1).unwrap();
    let itp = PgLogUnsignedAddItp::new(17, 8, 9, 6).unwrap();
    let ftol = PgConvFtoL::new(32, 17, 8, 4).unwrap();
    let ltof = PgConvLtoF::new(17, 8, 57, 5).unwrap();
    let shifts = [
        PgLogShift::new(1, 17).unwrap(),
        PgLogShift::new(-1, 17).unwrap(),
    ];
    let expadd = PgLogExpAdd::new(-31, 17, 8, 1).unwrap();
    let muldivs =
        [MulDiv::Mul, MulDiv::Div, MulDiv::Sdiv].map(|o| PgLogMulDiv::new(o, 17, 2).unwrap());
    let sub = PgFixAddSub::new(AddSub::Sub, 32, 3).unwrap();
    let acc = PgFixAccum::new(57, 64, 4).unwrap();
    let (x17, y17) = (patterns(&mut rng, 17, n), patterns(&mut rng, 17, n));
    // Pairs close together, where the adders' tables are read.
    let near: Vec<u64> = x17
        .iter()
        .map(|&a| (a & !0xfff) | (rng.next_u64() & 0xfff))
        .collect();
    let (x32, y32) = (patterns(&mut rng, 32, n), patterns(&mut rng, 32, n));
    let x57 = patterns(&mut rng, 57, n);
    each_simd_level(
        "simd_levels::log_and_fix_primitives_equal_reference_on_each_available_level",
        |l| {
            for y in [&y17, &near] {
                check_u2(
                    "log add",
                    l,
                    &x17,
                    y,
                    |a, b, z| add.eval_fast(a, b, z).unwrap(),
                    |a, b| add.eval_ref(a, b),
                );
                check_u2(
                    "log add itp",
                    l,
                    &x17,
                    y,
                    |a, b, z| itp.eval_fast(a, b, z).unwrap(),
                    |a, b| itp.eval_ref(a, b),
                );
            }
            for m in &muldivs {
                check_u2(
                    "log muldiv",
                    l,
                    &x17,
                    &y17,
                    |a, b, z| m.eval_fast(a, b, z).unwrap(),
                    |a, b| m.eval_ref(a, b),
                );
            }
            check_u2(
                "fix sub",
                l,
                &x32,
                &y32,
                |a, b, z| sub.eval_fast(a, b, z).unwrap(),
                |a, b| sub.eval_ref(a, b),
            );
            check_u1(
                "ftol",
                l,
                &x32,
                |a, z| ftol.eval_fast(a, z).unwrap(),
                |a| ftol.eval_ref(a),
            );
            check_u1(
                "ltof",
                l,
                &x17,
                |a, z| ltof.eval_fast(a, z).unwrap(),
                |a| ltof.eval_ref(a),
            );
            check_u1(
                "expadd",
                l,
                &x17,
                |a, z| expadd.eval_fast(a, z).unwrap(),
                |a| expadd.eval_ref(a),
            );
            for s in &shifts {
                check_u1(
                    "log shift",
                    l,
                    &x17,
                    |a, z| s.eval_fast(a, z).unwrap(),
                    |a| s.eval_ref(a),
                );
            }
            let want = x57.iter().fold(12345u64, |s, &v| acc.eval_ref(v, s));
            assert_eq!(acc.eval_fast(&x57, 12345), want, "fix accum at {l:?}");
        },
    );
}

/// Every difference the adders' tables see (and past them), for several larger operands,
/// signs and non-zero flags, in both orders, on every level.
#[test]
fn log_adders_every_difference_on_each_available_level() {
    let add = PgLogUnsignedAdd::new(17, 8, 1).unwrap();
    let itp = PgLogUnsignedAddItp::new(17, 8, 9, 6).unwrap();
    let field = (1u64 << 15) - 1;
    let mut x = Vec::new();
    let mut y = Vec::new();
    for base in [0u64, 1, 0x1234, 0x3fff, 0x7ff0] {
        for flags in [0b01u64, 0b11, 0b00, 0b10] {
            let fx = flags << 15;
            let fy = (flags ^ 0b10) << 15 | 1 << 15;
            for d in 0..1u64 << 14 {
                let big = (base + d) & field;
                x.push(fx | big);
                y.push(fy | base);
            }
        }
    }
    each_simd_level(
        "simd_levels::log_adders_every_difference_on_each_available_level",
        |l| {
            for (a, b) in [(&x, &y), (&y, &x)] {
                check_u2(
                    "log add",
                    l,
                    a,
                    b,
                    |a, b, z| add.eval_fast(a, b, z).unwrap(),
                    |a, b| add.eval_ref(a, b),
                );
                check_u2(
                    "log add itp",
                    l,
                    a,
                    b,
                    |a, b, z| itp.eval_fast(a, b, z).unwrap(),
                    |a, b| itp.eval_ref(a, b),
                );
            }
        },
    );
}

/// Every 17-bit log pattern through ltof, and every 32-bit fix pattern with up to 14
/// significant bits (or their negations) plus strided ones through ftol, on every level.
#[test]
fn log_converters_exhaustive_on_each_available_level() {
    let ltof = PgConvLtoF::new(17, 8, 57, 5).unwrap();
    let ftol = PgConvFtoL::new(32, 17, 8, 4).unwrap();
    let logs: Vec<u64> = (0..1u64 << 17).collect();
    let mut fixes: Vec<u64> = (0..1u64 << 14)
        .flat_map(|v| [v, v.wrapping_neg() & 0xffff_ffff])
        .collect();
    fixes.extend((0..1u64 << 17).map(|k| k.wrapping_mul(0x9e37_79b9) & 0xffff_ffff));
    fixes.extend((0..32).map(|b| 1u64 << b));
    each_simd_level(
        "simd_levels::log_converters_exhaustive_on_each_available_level",
        |l| {
            check_u1(
                "ltof",
                l,
                &logs,
                |a, z| ltof.eval_fast(a, z).unwrap(),
                |a| ltof.eval_ref(a),
            );
            check_u1(
                "ftol",
                l,
                &fixes,
                |a, z| ftol.eval_fast(a, z).unwrap(),
                |a| ftol.eval_ref(a),
            );
        },
    );
}

#[test]
fn float_primitives_equal_reference_on_each_available_level() {
    let mut rng = Rng(78);
    let n = 3000;
    for (e, m) in [(8, 16), (8, 23), (8, 30), (11, 52)] {
        let f = Float::new(e, m).unwrap();
        // Any pattern: the exponents spread over the whole range.
        let pat =
            |rng: &mut Rng| (rng.next_u64() as u128 | ((rng.next_u64() as u128) << 64)) & f.mask();
        let xs: Vec<u128> = (0..n).map(|_| pat(&mut rng)).collect();
        let mut ys: Vec<u128> = (0..n).map(|_| pat(&mut rng)).collect();
        // Half the partners share the exponent field of x (cancellation and ties).
        for k in (0..n).step_by(2) {
            let low = (1u128 << m) - 1;
            ys[k] = (xs[k] & !low) ^ (ys[k] & low);
        }
        let xv: Vec<f64> = xs.iter().map(|&p| f.pattern_to_value(p)).collect();
        let yv: Vec<f64> = ys.iter().map(|&p| f.pattern_to_value(p)).collect();
        let xs: Vec<u128> = xv.iter().map(|&v| f.value_to_pattern(v)).collect();
        let ys: Vec<u128> = yv.iter().map(|&v| f.value_to_pattern(v)).collect();
        each_simd_level(
            &format!("simd_levels::float_primitives float({e}, {m})"),
            |l| {
                for round in [Round::NearestEven, Round::Truncate] {
                    for op in [
                        BinaryOp::Add,
                        BinaryOp::Sub,
                        BinaryOp::UnsignedAdd,
                        BinaryOp::Mult,
                        BinaryOp::Div,
                    ] {
                        let u = FloatBinary::new(op, f, round, 1);
                        let mut z = vec![0.0; n];
                        u.eval_fast(&xv, &yv, &mut z).unwrap();
                        for k in 0..n {
                            assert_eq!(
                                f.value_to_pattern(z[k]),
                                u.eval_ref(xs[k], ys[k]),
                                "{op:?} {round:?} float({e}, {m}) at {l:?}: {} {}",
                                xv[k],
                                yv[k]
                            );
                        }
                    }
                    for op in [
                        UnaryOp::Sqrt,
                        UnaryOp::Square,
                        UnaryOp::Recipro,
                        UnaryOp::ExpAdd(-3),
                    ] {
                        let u = FloatUnary::new(op, f, round, 1);
                        let mut z = vec![0.0; n];
                        u.eval_fast(&xv, &mut z).unwrap();
                        for k in 0..n {
                            assert_eq!(
                                f.value_to_pattern(z[k]),
                                u.eval_ref(xs[k]),
                                "{op:?} {round:?} float({e}, {m}) at {l:?}: {}",
                                xv[k]
                            );
                        }
                    }
                }
            },
        );
    }
}

fn check_emu(name: &str, macros: &[(&str, &str)], i: &HostArrays, j: &HostArrays) {
    let p = pipeline(name, macros);
    let emu = emulator(&p);
    let params = emu.params(&[]).unwrap();
    let iw = emu.encode(Role::I, i, &params).unwrap();
    let jw = emu.encode(Role::J, j, &params).unwrap();
    let r = emu.run_words(&iw, &jw, Evaluator::Reference).unwrap();
    assert!(
        r.words.iter().filter(|&&w| w != 0).count() * 2 > r.words.len(),
        "{name}: mostly zero"
    );
    each_simd_level(&format!("simd_levels::emulator {name} {macros:?}"), |l| {
        for block in [0, 7] {
            let f = emu
                .run_words(&iw, &jw, Evaluator::Fast { threads: 1, block })
                .unwrap();
            assert_eq!(
                f.words, r.words,
                "{name} {macros:?}: fast differs from reference at {l:?}, block {block}"
            );
        }
    });
}

#[test]
fn emulator_fast_equals_reference_on_each_available_level() {
    let mut rng = Rng(79);
    let i = gravity_particles(&mut rng, 7, 0.45, 0.01, 0.1).with("eps2", vec![1e-4]);
    let j = gravity_particles(&mut rng, 300, 0.45, 0.01, 0.1);
    check_emu("gravity_g5", &[], &i, &j);
    let i = gravity_particles(&mut rng, 7, 1.0, 0.01, 0.1).with("eps2", vec![1e-4]);
    let j = gravity_particles(&mut rng, 300, 1.0, 0.01, 0.1);
    check_emu("gravity_f32", &[], &i, &j);
    let i = gravity_particles(&mut rng, 7, 1.4, 1.0, 3.0).with("eps2", vec![1e-4]);
    let j = gravity_particles(&mut rng, 300, 1.4, 1.0, 3.0);
    check_emu("gravity_lns17", &[], &i, &j);
    for man in ["16", "23"] {
        let i = sph_particles(&mut rng, 5);
        let j = sph_particles(&mut rng, 300);
        check_emu("sph_density", &[("NMAN", man)], &i, &j);
        check_emu("sph_force", &[("NMAN", man)], &i, &j);
    }
}
