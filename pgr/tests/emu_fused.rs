//! The fused per-pipeline kernels (`pgr::emu::fused`: the generated AVX2 loops of
//! `gravity_g5` and `gravity_lns17`) equal the reference interpreter bit for bit in
//! unchecked runs (`run_words`, the path of the mock device and the runtime), on random
//! device words and field edges, on physical particle sets, on j counts with and without
//! a rest beyond the last group of 8, with several threads and blocks, on every level the
//! processor has, with the hand-written `gravity_g5` kernel (`pgr::emu::fused::g5`) on
//! and off, the generated kernels on and off, and every way of reading the tables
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
    // The hand-written gravity_g5 kernel on (the default; on the AVX-512 level too, where
    // it runs only when asked) and off, then the generated kernels on and off under each
    // way of reading the tables.
    let runs = [(true, true, Lookup::Gather)].into_iter().chain(
        [true, false]
            .into_iter()
            .flat_map(|o| ways.map(|w| (false, o, w))),
    );
    for (g5, on, way) in runs {
        fused::g5::set_enabled(g5);
        fused::g5::set_on_avx512(g5);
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
                    "{what}: g5 kernel {g5}, fused {on}, {way:?}, {level:?}, threads {threads}, \
                     block {block}"
                );
            }
            force(None);
        }
    }
    fused::g5::set_enabled(true);
    fused::g5::set_on_avx512(false);
    fused::set_enabled(true);
    poly::set_lookup(Lookup::Gather);
    want.words.iter().filter(|&&w| w != 0).count()
}

#[test]
fn fused_kernels_equal_reference_on_words_and_edges() {
    for name in fused::SHIPPED {
        let emu = emulator(&pipeline(name, &[]));
        // The generated kernels are x86-64 code: elsewhere none is found, and the runs
        // below compare the narrow evaluator with the reference.
        assert_eq!(
            fused::kernel_name(&emu),
            cfg!(target_arch = "x86_64").then_some(name),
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
    assert_eq!(
        fused::g5::applies(&emu),
        fused::g5::available(),
        "gravity_g5 as shipped"
    );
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

/// Pairs whose differences vanish in some components (coincident coordinates, and the
/// wrapping difference -2^31), against every pattern class of eps2 and of the mass: the
/// flags and signs of the log adders' operands, which random words rarely reach.
#[test]
fn gravity_g5_kernels_on_coincident_coordinates_and_flag_edges() {
    let emu = emulator(&pipeline("gravity_g5", &[]));
    let mut rng = Rng(0xc01d);
    // eps2 (17 bits): zero, the sign alone, the flag alone, sign and flag with fields,
    // a field without its flag (with and without the sign), all ones, random.
    let eps = [
        0u128,
        1 << 16,
        1 << 15,
        (1 << 16) | (1 << 15) | 77,
        (1 << 15) | 0x7fff,
        0x1234,
        (1 << 16) | 0x1234,
        0x1ffff,
        0x0bcde,
        0x18000 | 5000,
    ];
    let mut iw = Vec::new();
    for (k, &e) in eps.iter().enumerate() {
        let x = [
            rng.next_u64() as u32,
            rng.next_u64() as u32,
            rng.next_u64() as u32,
        ];
        let x = if k % 3 == 0 { [x[0], x[0], x[0]] } else { x };
        iw.extend(x.iter().map(|&v| u128::from(v)));
        iw.push(e);
    }
    let i = DeviceWords {
        n: eps.len(),
        per_particle: 4,
        words: iw.clone(),
    };
    let mut jw = Vec::new();
    let nj = 8 * 40 + 3;
    for p in 0..nj {
        let ip = p % eps.len();
        let xi = [iw[4 * ip], iw[4 * ip + 1], iw[4 * ip + 2]];
        let mut x = [0u128; 3];
        for (c, v) in x.iter_mut().enumerate() {
            let r = rng.next_u64();
            *v = match r % 5 {
                // coincident with i-particle ip in this component
                0 | 1 => xi[c],
                // the difference -2^31 (wraps to the most negative value)
                2 => (xi[c] + (1 << 31)) & 0xffff_ffff,
                // a difference of one or two units
                3 => (xi[c] + 1 + u128::from((r >> 40) % 2)) & 0xffff_ffff,
                _ => u128::from(rng.next_u64() as u32),
            };
        }
        let m = [0u128, 1 << 16, 1 << 15, 0x1ffff, 0x8000 | 0x7fff, 0xc000]
            [(rng.next_u64() % 6) as usize]
            | if p % 7 == 0 {
                u128::from(rng.next_u64()) & 0x1ffff
            } else {
                0
            };
        jw.extend(x);
        jw.push(m & 0x1ffff);
    }
    let j = DeviceWords {
        n: nj,
        per_particle: 4,
        words: jw,
    };
    let nonzero = agree(&emu, &i, &j, "gravity_g5 coincident");
    assert!(nonzero > 0, "every result zero");
}
