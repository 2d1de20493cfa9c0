//! The narrow fast evaluator (the integer pipelines `gravity_g5` and `gravity_lns17` on
//! 32-bit lanes) equals the reference interpreter bit for bit, words and range report, on
//! device words that host conversion would never produce: random patterns and the edges
//! of every field (zero flags, signs, the largest logarithms and positions), on each
//! instruction-set level the processor has (each test says which ran and which did not:
//! an AVX2-only machine never covers AVX-512), with j blocks of one element, blocks that
//! do not divide nj and several threads; and on mass sweeps that overflow the ltof
//! conversions and the 64-bit accumulators.

mod emu_common;

use emu_common::*;
use pgr::emu::{DeviceWords, Emulator, Evaluator, RangeKind, RangeReport};
use pgr::ir::Role;
use pgr::simd::force;

const PIPELINES: [&str; 3] = ["gravity_g5", "gravity_g5u", "gravity_lns17"];

/// The width of every word of a particle of `role`, in word order.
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
    let edges = [
        0,
        m,
        1 << (w - 1),
        1 << (w - 2),
        m >> 1,
        m >> 2,
        (1 << (w - 2)) | (m >> 2),
        (1 << (w - 2)) | 1,
        1,
    ];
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

/// Reference and fast agree (words and report) in every configuration and on every level;
/// returns the reference's report and words.
fn agree(emu: &Emulator, i: &DeviceWords, j: &DeviceWords, what: &str) -> (RangeReport, Vec<u128>) {
    let (rw, rr) = emu.run_words_checked(i, j, Evaluator::Reference).unwrap();
    for (threads, block) in [(1, 0), (1, 1), (2, 7), (3, 1024)] {
        let (fw, fr) = emu
            .run_words_checked(i, j, Evaluator::Fast { threads, block })
            .unwrap();
        assert_eq!(
            fw, rw,
            "{what}: words differ (threads {threads}, block {block})"
        );
        assert_eq!(
            fr, rr,
            "{what}: reports differ (threads {threads}, block {block})"
        );
    }
    // Only the levels the processor has: a forced level above it would silently run the
    // highest one again. The tests report what was not covered (`simd_coverage`).
    for level in simd_split().0 {
        force(Some(level));
        assert_eq!(
            pgr::simd::level(),
            level,
            "{what}: forcing {level:?} did not take"
        );
        let f = emu.run_words_checked(
            i,
            j,
            Evaluator::Fast {
                threads: 1,
                block: 5,
            },
        );
        force(None);
        let (fw, fr) = f.unwrap();
        assert_eq!(fw, rw, "{what}: words differ at {level:?}");
        assert_eq!(fr, rr, "{what}: reports differ at {level:?}");
    }
    (rr, rw.words)
}

#[test]
fn random_and_edge_words_fast_equals_reference() {
    for name in PIPELINES {
        let emu = emulator(&pipeline(name, &[]));
        let (wi, wj) = (widths(&emu, Role::I), widths(&emu, Role::J));
        let mut rng = Rng(0x5eed);
        let mut events = 0;
        let mut nonzero = 0;
        for round in 0..6 {
            let i = words(&mut rng, 7, &wi);
            let j = words(&mut rng, 333, &wj);
            let (r, w) = agree(&emu, &i, &j, &format!("{name} round {round}"));
            events += r.events.len();
            nonzero += w.iter().filter(|&&x| x != 0).count();
        }
        // Not vacuous: results, and events of the range checks too.
        assert!(
            nonzero > 0 && events > 0,
            "{name}: {nonzero} results, {events} events"
        );
    }
    let (ran, missing) = simd_split();
    simd_coverage("emu_narrow::random_and_edge_words", &ran, &missing);
}

#[test]
fn mass_sweep_overflows_agree() {
    for name in PIPELINES {
        let emu = emulator(&pipeline(name, &[]));
        let (wi, wj) = (widths(&emu, Role::I), widths(&emu, Role::J));
        // i at the origin with a small eps^2, 300 identical j at a few units on x: the
        // mass's log exponent sweeps the terms through the conversion and accumulator
        // limits.
        let log_one = |e: u128| (1u128 << 15) | (e << 8) | 0x5a;
        let mut i = DeviceWords {
            n: 1,
            per_particle: wi.len(),
            words: vec![0; wi.len()],
        };
        i.words[wi.len() - 1] = log_one(3);
        let mut kinds = Vec::new();
        for e in 0..128u128 {
            let mut j = DeviceWords {
                n: 300,
                per_particle: wj.len(),
                words: vec![0; 300 * wj.len()],
            };
            for p in 0..300 {
                let w = &mut j.words[p * wj.len()..(p + 1) * wj.len()];
                w[0] = 5 + (p as u128 % 3);
                w[wj.len() - 1] = log_one(e);
            }
            let (r, _) = agree(&emu, &i, &j, &format!("{name} mass exponent {e}"));
            kinds.extend(r.events.iter().map(|ev| ev.kind));
        }
        assert!(
            kinds.contains(&RangeKind::FixConversionOverflow),
            "{name}: the sweep never overflowed a conversion"
        );
        assert!(
            kinds.contains(&RangeKind::AccumulatorOverflow),
            "{name}: the sweep never overflowed an accumulator"
        );
    }
    let (ran, missing) = simd_split();
    simd_coverage("emu_narrow::mass_sweep_overflows", &ran, &missing);
}
