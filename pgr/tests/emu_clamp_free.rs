//! The float units' loops without their range clamp (`pgr::emu::bounds`: run where the
//! bounds of the run's values prove that no result saturates or flushes) give the words
//! of the clamped loops and of the reference interpreter, bit for bit: the SPH stages at
//! mantissas 16 and 23 on ordinary particles, coincident ones (zero separations), random
//! words, and sets made for the clamp: separations whose squares flush, products that
//! saturate, and blocks where one pair of many leaves the range (its j first, in the
//! middle and last of a block), on every SIMD level the machine has, blocks of several
//! sizes, 1 and 2 threads. With the proof switched off (`set_unproved`: every unit free)
//! the sets made for the clamp give other words, so they do test the proof; on ordinary
//! particles the free loops are taken.

// One test: the switches of `pgr::emu::bounds` are per process.

mod emu_common;

use emu_common::*;
use pgr::emu::{DeviceWords, Emulator, Evaluator, HostArrays, bounds};
use pgr::ir::Role;

fn words(emu: &Emulator, role: Role, h: &HostArrays) -> DeviceWords {
    let params = emu.params(&[]).unwrap();
    emu.encode(role, h, &params)
        .unwrap_or_else(|e| panic!("encoding: {e}"))
}

/// SPH particles with positions `x`, the other fields ordinary.
fn with_x(rng: &mut Rng, x: Vec<f64>, h: f64) -> HostArrays {
    let n = x.len() / 3;
    let mut p = sph_particles(rng, n);
    p.values.insert("x".into(), x);
    p.values.insert("h".into(), vec![h; n]);
    p
}

/// The fast words (unchecked, `run_words`) with the clamp-free loops on and off, for
/// several blocks and thread counts, all equal to the reference's; returns them.
fn check(emu: &Emulator, i: &DeviceWords, j: &DeviceWords, what: &str) -> Vec<u128> {
    let r = emu.run_words(i, j, Evaluator::Reference).unwrap().words;
    for on in [true, false] {
        bounds::set_enabled(on);
        for (threads, block) in [(1, 512), (2, 7), (1, 3)] {
            let f = emu
                .run_words(i, j, Evaluator::Fast { threads, block })
                .unwrap()
                .words;
            if let Some(k) = (0..r.len()).find(|&k| r[k] != f[k]) {
                panic!(
                    "{what}: clamp-free {on}, {threads} threads, block {block}: word {k} \
                     {:#x} against the reference's {:#x}",
                    f[k], r[k]
                );
            }
        }
    }
    bounds::set_enabled(true);
    r
}

/// Whether the fast words differ from `r` with every unit free, proved or not.
fn unproved_differs(emu: &Emulator, i: &DeviceWords, j: &DeviceWords, r: &[u128]) -> bool {
    bounds::set_unproved(true);
    let f = emu
        .run_words(
            i,
            j,
            Evaluator::Fast {
                threads: 1,
                block: 512,
            },
        )
        .unwrap()
        .words;
    bounds::set_unproved(false);
    f != r
}

#[test]
fn clamp_free_equals_clamped_and_reference() {
    let mut rng = Rng(0x5eed_c1a0);
    let mut ran = Vec::new();
    for (name, nman) in [
        ("sph_density", "16"),
        ("sph_force", "16"),
        ("sph_density", "23"),
    ] {
        let emu = emulator(&pipeline(name, &[("NMAN", nman)]));
        let what = |s: &str| format!("{name} NMAN {nman}: {s}");
        each_simd_level(&what("levels"), |level| {
            // Ordinary particles, i = j (every i meets itself: zero separations): the free
            // loops are taken.
            let p = sph_particles(&mut rng, 24);
            let (i, j) = (words(&emu, Role::I, &p), words(&emu, Role::J, &p));
            let before = bounds::free_node_blocks();
            let r = check(&emu, &i, &j, &what("ordinary"));
            assert!(
                bounds::free_node_blocks() > before,
                "{}: no unit ran clamp-free",
                what("ordinary")
            );
            assert!(!unproved_differs(&emu, &i, &j, &r), "{}", what("ordinary"));
            // Coincident particles: pairs of equal positions and velocities.
            let mut q = sph_particles(&mut rng, 16);
            let x = q.values["x"].clone();
            let v = q.values["v"].clone();
            let dup = |a: &[f64]| {
                a.chunks(6)
                    .flat_map(|c| [c[0], c[1], c[2], c[0], c[1], c[2]])
                    .collect::<Vec<_>>()
            };
            q.values.insert("x".into(), dup(&x));
            q.values.insert("v".into(), dup(&v));
            check(
                &emu,
                &words(&emu, Role::I, &q),
                &words(&emu, Role::J, &q),
                &what("coincident"),
            );
            // Random words: every field anywhere in its format.
            let (ri, rj) = (
                random_words(&emu, Role::I, 11, &mut rng),
                random_words(&emu, Role::J, 37, &mut rng),
            );
            check(&emu, &ri, &rj, &what("random words"));
            // Separations whose squares flush: positions near 1e-30 a few 1e-36 apart.
            let x: Vec<f64> = (0..3 * 20)
                .map(|k| 1e-30 + (k % 7) as f64 * 3e-36 + rng.f() * 1e-36)
                .collect();
            let t = with_x(&mut rng, x, 1e-35);
            let (ti, tj) = (words(&emu, Role::I, &t), words(&emu, Role::J, &t));
            let r = check(&emu, &ti, &tj, &what("flushing squares"));
            assert!(
                unproved_differs(&emu, &ti, &tj, &r),
                "{}: the set does not flush",
                what("tiny")
            );
            // Products that saturate: masses near the largest value and a small h.
            let mut s = sph_particles(&mut rng, 20);
            s.values.insert("x".into(), rng.vec(60, 0.0, 2e-3));
            s.values.insert("m".into(), rng.vec(20, 1e37, 3e38));
            s.values.insert("h".into(), vec![1e-3; 20]);
            let (si, sj) = (words(&emu, Role::I, &s), words(&emu, Role::J, &s));
            let r = check(&emu, &si, &sj, &what("saturating products"));
            assert!(
                unproved_differs(&emu, &si, &sj, &r),
                "{}: the set does not saturate",
                what("large")
            );
            // One pair of many out of range: the first i and one j (first, in the middle
            // and last of the j-set and of blocks of 7 and 3) a few 1e-20 apart near 1e-19
            // with h = 1e-19 (their separation squared flushes), every other particle
            // ordinary.
            for at in [0usize, 10, 20, 33] {
                let mut o = sph_particles(&mut rng, 34);
                let put = |o: &mut HostArrays, k: usize, dx: f64| {
                    let mut x = o.values["x"].clone();
                    x[3 * k..3 * k + 3].copy_from_slice(&[1e-19 + dx, 1e-19, 1e-19]);
                    o.values.insert("x".into(), x);
                    let mut h = o.values["h"].clone();
                    h[k] = 1e-19;
                    o.values.insert("h".into(), h);
                    let mut m = o.values["m"].clone();
                    m[k] = 1e-20;
                    o.values.insert("m".into(), m);
                };
                put(&mut o, at, 3e-20);
                let oj = words(&emu, Role::J, &o);
                let mut pi = sph_particles(&mut rng, 9);
                put(&mut pi, 0, 0.0);
                let oi = words(&emu, Role::I, &pi);
                let r = check(&emu, &oi, &oj, &what(&format!("one pair at j {at}")));
                assert!(
                    unproved_differs(&emu, &oi, &oj, &r),
                    "{}: pair at j {at}",
                    what("one pair")
                );
            }
            ran.push(level);
        });
    }
    assert!(!ran.is_empty());
}
