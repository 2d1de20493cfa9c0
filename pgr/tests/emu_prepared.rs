//! A prepared j-set ([`Emulator::prepare_j`] / [`Emulator::run_prepared`]) gives exactly
//! the words of [`Emulator::run_words`] on the same words, bit for bit: every shipped
//! pipeline, random words (every bit pattern within the widths) and encoded particles,
//! j counts 0 to 2000, several i batches one after another over one prepared set (its
//! workspaces reused between them, batches of 1 to 40 so that lanes and single
//! particles alternate), every SIMD level the machine has, 1 and 2 threads, the
//! reference evaluator too. Bad words and another emulator's set are refused.

mod emu_common;

use emu_common::*;
use pgr::emu::{DeviceWords, EmuError, Emulator, Evaluator, HostArrays};
use pgr::ir::Role;

/// i batches run one after another over one prepared set.
const BATCHES: [usize; 6] = [1, 8, 7, 17, 40, 2];

/// Encoded particles of `role` (host units the pipelines take).
fn particles(emu: &Emulator, name: &str, role: Role, n: usize, rng: &mut Rng) -> DeviceWords {
    let h: HostArrays = if name.starts_with("sph") {
        sph_particles(rng, n)
    } else if name == "gravity_lns17" {
        gravity_particles(rng, n, 0.4, 1.0, 3.0).with("eps2", vec![1e-4])
    } else {
        gravity_particles(rng, n, 0.45, 0.01, 0.1).with("eps2", vec![1e-4])
    };
    let params = emu.params(&[]).unwrap();
    emu.encode(role, &h, &params)
        .unwrap_or_else(|e| panic!("{name}: encoding {n} particles: {e}"))
}

/// The i words of batch sizes [`BATCHES`], all prepared over `j` and compared with
/// `run_words`; returns the non-zero result words seen.
fn same(emu: &Emulator, j: &DeviceWords, is: &[DeviceWords], ev: Evaluator, what: &str) -> usize {
    let prep = emu.prepare_j(j, ev).unwrap();
    assert_eq!(prep.nj(), j.n);
    let mut nonzero = 0;
    let want: Vec<DeviceWords> = is
        .iter()
        .map(|i| emu.run_words(i, j, ev).unwrap())
        .collect();
    // Twice over, so that the second round runs on workspaces the first left behind.
    for round in 0..2 {
        for (i, want) in is.iter().zip(&want) {
            let got = emu.run_prepared(&prep, i).unwrap();
            assert_eq!(got.n, want.n, "{what}");
            assert_eq!(got.per_particle, want.per_particle, "{what}");
            if let Some(k) = (0..want.words.len()).find(|&k| want.words[k] != got.words[k]) {
                panic!(
                    "{what}, round {round}, ni {}: word {k} (i {}) differs: run_words {:#x}, \
                     prepared {:#x}",
                    i.n,
                    k / want.per_particle.max(1),
                    want.words[k],
                    got.words[k]
                );
            }
            nonzero += got.words.iter().filter(|&&w| w != 0).count();
        }
    }
    nonzero
}

/// [`same`] for pipeline `name` over j counts 0 to 2000, random and encoded words, every
/// SIMD level, 1 and 2 threads, the default block and one of 5 (small j counts only).
fn check(name: &str) {
    let emu = emulator(&pipeline(name, &[]));
    let mut rng = Rng(0x5eed ^ name.len() as u64);
    let mut nonzero = 0;
    let mut sets = Vec::new();
    for nj in [0usize, 1, 9, 300, 2000] {
        let rand_i: Vec<DeviceWords> = BATCHES
            .iter()
            .map(|&n| random_words(&emu, Role::I, n, &mut rng))
            .collect();
        let enc_i: Vec<DeviceWords> = BATCHES
            .iter()
            .map(|&n| particles(&emu, name, Role::I, n, &mut rng))
            .collect();
        let rand_j = random_words(&emu, Role::J, nj, &mut rng);
        let enc_j = particles(&emu, name, Role::J, nj, &mut rng);
        if nj <= 9 {
            let what = format!("{name}, nj {nj}, reference");
            same(&emu, &rand_j, &rand_i, Evaluator::Reference, &what);
        }
        sets.push((nj, rand_i, enc_i, rand_j, enc_j));
    }
    each_simd_level("emu_prepared", |level| {
        for (nj, rand_i, enc_i, rand_j, enc_j) in &sets {
            for threads in [1, 2] {
                let blocks: &[usize] = if *nj <= 300 { &[0, 5] } else { &[0] };
                for &block in blocks {
                    let ev = Evaluator::Fast { threads, block };
                    let what = format!("{name}, nj {nj}, {level:?}, {ev:?}");
                    nonzero += same(&emu, rand_j, rand_i, ev, &format!("{what}, random"));
                    nonzero += same(&emu, enc_j, enc_i, ev, &format!("{what}, encoded"));
                }
            }
        }
    });
    // Not vacuous: some result words are non-zero.
    assert!(nonzero > 0, "{name}: every result word was zero");
}

#[test]
fn gravity_g5_prepared_equals_run_words() {
    check("gravity_g5");
}

#[test]
fn gravity_g5u_prepared_equals_run_words() {
    check("gravity_g5u");
}

#[test]
fn gravity_lns17_prepared_equals_run_words() {
    check("gravity_lns17");
}

#[test]
fn gravity_f32_prepared_equals_run_words() {
    check("gravity_f32");
}

#[test]
fn sph_density_prepared_equals_run_words() {
    check("sph_density");
}

#[test]
fn sph_force_prepared_equals_run_words() {
    check("sph_force");
}

#[test]
fn prepared_refuses_bad_words_and_other_emulators() {
    let emu = emulator(&pipeline("gravity_g5", &[]));
    let mut rng = Rng(7);
    let j = random_words(&emu, Role::J, 10, &mut rng);
    let i = random_words(&emu, Role::I, 3, &mut rng);
    let ev = Evaluator::fast();
    // A j word with a bit above its width, and a j row of the wrong length.
    let mut bad = j.clone();
    bad.words[0] = u128::MAX;
    assert!(matches!(emu.prepare_j(&bad, ev), Err(EmuError::Shape(_))));
    let mut short = j.clone();
    short.words.pop();
    assert!(matches!(emu.prepare_j(&short, ev), Err(EmuError::Shape(_))));
    let prep = emu.prepare_j(&j, ev).unwrap();
    let mut bad_i = i.clone();
    bad_i.words[1] = u128::MAX;
    assert!(matches!(
        emu.run_prepared(&prep, &bad_i),
        Err(EmuError::Shape(_))
    ));
    // A clone is the same emulator; another build (even of the same pipeline) is not.
    let clone = emu.clone();
    assert_eq!(
        clone.run_prepared(&prep, &i).unwrap(),
        emu.run_words(&i, &j, ev).unwrap()
    );
    let other = emulator(&pipeline("gravity_g5", &[]));
    let e = other.run_prepared(&prep, &i).unwrap_err();
    assert!(e.to_string().contains("another emulator"), "{e}");
}
