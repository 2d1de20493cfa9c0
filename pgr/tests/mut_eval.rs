//! Mutation kills for the fast evaluator (`pgr/src/emu/eval.rs`), found by cargo-mutants
//! (docs/testing.md, "Mutation testing"): pipelines that the shipped ones do not contain,
//! on which a wrong plan gives wrong words.
//!
//! The fast evaluator's gate skips the late nodes of a pair whose kernel-table or mask
//! factor is zero: that is exact only where every path from the zero node to the
//! accumulator is a product (`0 * x = 0`). The shipped SPH pipelines multiply the kernel
//! into every accumulated term, so a gate that also treated a sum as zero-propagating
//! (eval.rs `gate_of`, guard `p.op == BinaryOp::Mult && ...` -> `true`) passed every shipped
//! test. Here the kernel is added to a constant before it is accumulated: a gated pair would
//! lose its `+ 1`.

mod emu_common;

use emu_common::Rng;
use pgr::emu::{Emulator, Evaluator, HostArrays};
use pgr::ir::Role;

/// Fast (several splits) == reference on `src`; returns the reference's words.
fn fast_equals_reference(src: &str, i: &HostArrays, j: &HostArrays) -> Vec<u128> {
    let p = pgr::pgdl::parse_str("mut", src).unwrap_or_else(|e| panic!("{}", e.render()));
    let emu = Emulator::new(&p).unwrap_or_else(|e| panic!("{e}"));
    let params = emu.params(&[]).unwrap();
    let iw = emu.encode(Role::I, i, &params).unwrap();
    let jw = emu.encode(Role::J, j, &params).unwrap();
    let r = emu.run_words(&iw, &jw, Evaluator::Reference).unwrap();
    for (threads, block) in [(1, 0), (2, 7), (1, 64)] {
        let f = emu
            .run_words(&iw, &jw, Evaluator::Fast { threads, block })
            .unwrap();
        for (k, (a, b)) in r.words.iter().zip(&f.words).enumerate() {
            assert_eq!(
                a, b,
                "word {k}: reference {a:#x}, fast {b:#x} (threads {threads}, block {block})"
            );
        }
    }
    r.words
}

/// `sum_j (w(q_ij) + 1)`: the kernel is zero for `q >= 2`, the sum is not.
const KERNEL_PLUS_ONE: &str = "
/NPIPE 1;
/NVMP 1;
/MEM xj <= x[] : float(8, 20);
/REG xi <= x[] : float(8, 20);
/REG s => s[] : float(8, 20);
/CONST one = 1.0 : float(8, 20);
pg_float_sub(xi, xj, dx, 30, 20, 4);
pg_float_mult(dx, dx, q2, 30, 20, 2);
pg_float_wtable(q2, w, 30, 20, 3);
pg_float_add(w, one, wp, 30, 20, 4);
pg_float_accum(wp, s, 30, 20, 2);
";

#[test]
fn kernel_plus_constant_is_not_gated() {
    // Positions in [0, 6): most pairs have |dx| >= 2, where w = 0.
    let mut rng = Rng(16);
    let i = HostArrays::new(8).with("x", rng.vec(8, 0.0, 6.0));
    let xj = rng.vec(200, 0.0, 6.0);
    let outside = i.values["x"]
        .iter()
        .flat_map(|a| xj.iter().map(move |b| (a - b).abs()))
        .filter(|d| *d > 2.0)
        .count();
    assert!(
        outside > 400,
        "the test needs pairs outside the kernel: {outside}"
    );
    let j = HostArrays::new(200).with("x", xj);
    let words = fast_equals_reference(KERNEL_PLUS_ONE, &i, &j);
    // Not vacuous: every i sums 200 terms of at least 1.
    assert!(words.iter().all(|&w| w != 0));
}

/// Two float accumulators of different widths: the plan groups accumulators by format and
/// rounding, and each group sums with its own width. Kills `g.key == key` -> `!=` in
/// eval.rs `plan` (the 40-bit sum then joins the 20-bit group and is rounded to 21 bits);
/// every shipped pipeline has one accumulator format, so `emu_exact` cannot see it.
const TWO_WIDTHS: &str = "
/NPIPE 1;
/NVMP 1;
/MEM aj <= a[] : float(8, 20);
/MEM bj <= a[] : float(8, 40);
/REG xi <= x[] : float(8, 20);
/REG yi <= x[] : float(8, 40);
/REG s20 => s[] : float(8, 20);
/REG s40 => t[] : float(8, 40);
pg_float_mult(xi, aj, p20, 30, 20, 2);
pg_float_mult(yi, bj, p40, 50, 40, 2);
pg_float_accum(p20, s20, 30, 20, 2);
pg_float_accum(p40, s40, 50, 40, 2);
";

#[test]
fn accumulators_of_two_widths_keep_their_own() {
    let mut rng = Rng(17);
    let i = HostArrays::new(8).with("x", rng.vec(8, 0.5, 2.0));
    let j = HostArrays::new(300).with("a", rng.vec(300, -1.0, 1.0));
    let words = fast_equals_reference(TWO_WIDTHS, &i, &j);
    assert!(words.iter().filter(|&&w| w != 0).count() * 2 > words.len());
}
