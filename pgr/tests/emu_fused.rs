//! The fused per-pipeline kernels (`pgr::emu::fused`: the generated AVX2 loops of
//! `gravity_g5` and `gravity_lns17`) equal the reference interpreter bit for bit in
//! unchecked runs (`run_words`, the path of the mock device and the runtime), on random
//! device words and field edges, on physical particle sets, on j counts with and without
//! a rest beyond the last group of 8, with several threads and blocks, on every level the
//! processor has, with the fused path on and off, and every way of reading the tables
//! (`pgr::emu::poly::Lookup`).

mod emu_common;

use emu_common::*;
use pgr::emu::poly::{self, Lookup};
use pgr::emu::{DeviceWords, Emulator, Evaluator, fused};
use pgr::ir::Role;
use pgr::simd::force;

fn widths(emu: &Emulator, role: Role) -> Vec<u32> {
    emu.pipeline()
        .interface
        .vars_of(role)
        .flat_map(|v| std::iter::repeat_n(v.format.width(), v.len as usize))
        .collect()
}

/// A pattern of `w` bits: random, or (one time in three) an edge of the fields.
fn pattern(rng: &mut Rng, w: u32) -> u128 {
    let m = (1u128 << w) - 1;
    let r = rng.next_u64();
    if !r.is_multiple_of(3) {
        return u128::from(rng.next_u64()) & m;
    }
    let edges = [0, m, 1 << (w - 1), 1 << (w - 2), m >> 1, m >> 2, 1];
    edges[(r / 3) as usize % edges.len()]
}

fn words(rng: &mut Rng, n: usize, w: &[u32]) -> DeviceWords {
    DeviceWords {
        n,
        per_particle: w.len(),
        words: (0..n * w.len())
            .map(|k| pattern(rng, w[k % w.len()]))
            .collect(),
    }
}

/// Fast (fused on and off, several threads and blocks, every level) equals the reference.
fn agree(emu: &Emulator, i: &DeviceWords, j: &DeviceWords, what: &str) -> usize {
    let want = emu.run_words(i, j, Evaluator::Reference).unwrap();
    let (ran, _) = simd_split();
    // Every way the AVX2 kernels read their tables (process-wide, so that the emulator's
    // threads see it too; the other test of this file sets the same values, and every
    // way gives the same bits).
    let ways = [Lookup::Gather, Lookup::Loads, Lookup::Poly];
    for (on, way) in [true, false].into_iter().flat_map(|o| ways.map(|w| (o, w))) {
        fused::set_enabled(on);
        poly::set_lookup(way);
        for &level in &ran {
            force(Some(level));
            for (threads, block) in [(1, 0), (1, 1), (2, 7), (3, 64)] {
                let got = emu
                    .run_words(i, j, Evaluator::Fast { threads, block })
                    .unwrap();
                assert_eq!(
                    got, want,
                    "{what}: fused {on}, {way:?}, {level:?}, threads {threads}, block {block}"
                );
            }
            force(None);
        }
    }
    fused::set_enabled(true);
    poly::set_lookup(Lookup::Gather);
    want.words.iter().filter(|&&w| w != 0).count()
}

#[test]
fn fused_kernels_equal_reference_on_words_and_edges() {
    for name in fused::SHIPPED {
        let emu = emulator(&pipeline(name, &[]));
        assert_eq!(
            fused::kernel_name(&emu),
            Some(name),
            "{name} has its kernel"
        );
        let (wi, wj) = (widths(&emu, Role::I), widths(&emu, Role::J));
        let mut rng = Rng(0xf05e);
        let mut nonzero = 0;
        for (round, nj) in [0usize, 5, 8, 16, 333, 1027].into_iter().enumerate() {
            let i = words(&mut rng, 9, &wi);
            let j = words(&mut rng, nj, &wj);
            nonzero += agree(&emu, &i, &j, &format!("{name} round {round} nj {nj}"));
        }
        assert!(nonzero > 0, "{name}: every result zero");
    }
    let (ran, missing) = simd_split();
    simd_coverage("emu_fused::words_and_edges", &ran, &missing);
}

#[test]
fn fused_kernels_equal_reference_on_particles() {
    for name in fused::SHIPPED {
        let emu = emulator(&pipeline(name, &[]));
        let mut rng = Rng(0xba11);
        let params = emu.params(&[]).unwrap();
        for nj in [7usize, 64, 517] {
            let hi = gravity_particles(&mut rng, 11, 0.4, 0.5, 1.5).with("eps2", vec![1e-4]);
            let hj = gravity_particles(&mut rng, nj, 0.4, 0.5, 1.5);
            let i = emu.encode(Role::I, &hi, &params).unwrap();
            let j = emu.encode(Role::J, &hj, &params).unwrap();
            let nonzero = agree(&emu, &i, &j, &format!("{name} particles nj {nj}"));
            assert!(nonzero > 0, "{name}: every result zero");
        }
    }
}

#[test]
fn the_hand_written_gravity_g5_kernel_applies_to_the_shipped_pipeline() {
    let emu = emulator(&pipeline("gravity_g5", &[]));
    let avx2_fma = std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma");
    assert_eq!(fused::g5::applies(&emu), avx2_fma, "gravity_g5 as shipped");
    // Another width: not the kernel's.
    let other = emulator(&pipeline("gravity_g5", &[("NMAN", "9")]));
    assert!(!fused::g5::applies(&other), "gravity_g5 at NMAN 9");
    for name in ["gravity_lns17", "gravity_g5u", "sph_density"] {
        assert!(
            !fused::g5::applies(&emulator(&pipeline(name, &[]))),
            "{name}"
        );
    }
}
