//! The fast evaluator equals the reference interpreter bit for bit on every shipped
//! pipeline, with several threads and j blocks that do not divide nj.

mod emu_common;

use emu_common::*;
use pgr::emu::{Evaluator, HostArrays};
use pgr::ir::Role;

fn check(name: &str, macros: &[(&str, &str)], i: &HostArrays, j: &HostArrays) {
    let p = pipeline(name, macros);
    let emu = emulator(&p);
    let params = emu.params(&[]).unwrap();
    let iw = emu.encode(Role::I, i, &params).unwrap();
    let jw = emu.encode(Role::J, j, &params).unwrap();
    let r = emu.run_words(&iw, &jw, Evaluator::Reference).unwrap();
    let mut nonzero = 0;
    for (threads, block) in [(1, 0), (3, 16), (2, 7), (1, 1), (4, 1024)] {
        let f = emu
            .run_words(&iw, &jw, Evaluator::Fast { threads, block })
            .unwrap();
        assert_eq!(f.n, r.n);
        for (k, (a, b)) in r.words.iter().zip(&f.words).enumerate() {
            assert_eq!(
                a,
                b,
                "{name} {macros:?}: word {k} (i {}, result element {}) differs: reference \
                 {a:#x}, fast {b:#x} (threads {threads}, block {block})",
                k / r.per_particle,
                k % r.per_particle
            );
        }
        nonzero = f.words.iter().filter(|&&w| w != 0).count();
    }
    // Not vacuous: most result words are non-zero.
    assert!(
        nonzero * 2 > r.words.len(),
        "{name}: only {nonzero} of {} result words are non-zero",
        r.words.len()
    );
}

#[test]
fn gravity_g5_fast_equals_reference() {
    let mut rng = Rng(1);
    let i = gravity_particles(&mut rng, 11, 0.45, 0.01, 0.1).with("eps2", vec![1e-4]);
    let j = gravity_particles(&mut rng, 37, 0.45, 0.01, 0.1);
    check("gravity_g5", &[], &i, &j);
}

#[test]
fn gravity_lns17_fast_equals_reference() {
    let mut rng = Rng(2);
    let i = gravity_particles(&mut rng, 11, 1.4, 1.0, 3.0).with("eps2", vec![1e-4]);
    let j = gravity_particles(&mut rng, 37, 1.4, 1.0, 3.0);
    check("gravity_lns17", &[], &i, &j);
}

#[test]
fn gravity_f32_fast_equals_reference() {
    let mut rng = Rng(3);
    let i = gravity_particles(&mut rng, 11, 1.0, 0.01, 0.1).with("eps2", vec![1e-4]);
    let j = gravity_particles(&mut rng, 37, 1.0, 0.01, 0.1);
    check("gravity_f32", &[], &i, &j);
}

#[test]
fn sph_density_fast_equals_reference() {
    for man in ["16", "23", "8", "52"] {
        let mut rng = Rng(4);
        let i = sph_particles(&mut rng, 9);
        let j = sph_particles(&mut rng, 41);
        check("sph_density", &[("NMAN", man)], &i, &j);
    }
}

#[test]
fn sph_force_fast_equals_reference() {
    for man in ["16", "23"] {
        let mut rng = Rng(5);
        let i = sph_particles(&mut rng, 9);
        let j = sph_particles(&mut rng, 41);
        check("sph_force", &[("NMAN", man)], &i, &j);
    }
}

/// Mantissas across the range that `sph_density.pgdl` says sweeps use (8 to 52), including
/// 27..51, where the fast evaluator's float accumulators must switch from the plain binary64
/// sum to TwoSum; and exponent widths beside 8. 64 i x 600 j, so that an error term that is
/// dropped on a few pairs in a thousand still shows.
const SWEEP: [(&str, &str); 14] = [
    ("8", "8"),
    ("8", "12"),
    ("8", "20"),
    ("8", "26"),
    ("8", "27"),
    ("8", "30"),
    ("8", "36"),
    ("8", "40"),
    ("8", "44"),
    ("8", "48"),
    ("8", "51"),
    ("8", "52"),
    ("6", "30"),
    ("11", "48"),
];

fn sweep(name: &str, seed: u64) {
    for (exp, man) in SWEEP {
        let mut rng = Rng(seed);
        let i = sph_particles(&mut rng, 64);
        let j = sph_particles(&mut rng, 600);
        check(name, &[("NEXP", exp), ("NMAN", man)], &i, &j);
    }
}

#[test]
fn sph_density_mantissa_sweep_fast_equals_reference() {
    sweep("sph_density", 6);
}

#[test]
fn sph_force_mantissa_sweep_fast_equals_reference() {
    sweep("sph_force", 7);
}
