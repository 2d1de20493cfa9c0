//! Short i runs: the fast evaluator runs blocks of 8 lanes of i, a rest of a few particles
//! one particle at a time, and splits a run shorter than one block by particle over the
//! threads. Every split must give the reference's words and range report, bit for bit:
//! ni = 1, 2, 7, 8, 9 (and 15, 17) with 1 to 3 threads, on sph_density and sph_force.
//! Also sets where most pairs lie beyond 2h (the fast evaluator skips the pairs whose
//! accumulator terms are all exact zeros in unchecked runs) and where none do.

mod emu_common;

use emu_common::*;
use pgr::emu::{Emulator, Evaluator, HostArrays, RangeKind};
use pgr::ir::Role;

const NI: [usize; 7] = [1, 2, 7, 8, 9, 15, 17];

/// Reference against every fast split (threads 1 to 3; the default block and one that
/// does not divide nj): the unchecked words, the checked words and the checked report.
/// Returns the reference's report events as `(i, j, node name, kind)`.
fn same(
    emu: &Emulator,
    i: &HostArrays,
    j: &HostArrays,
    what: &str,
) -> Vec<(usize, Option<usize>, String, RangeKind)> {
    let params = emu.params(&[]).unwrap();
    let iw = emu.encode(Role::I, i, &params).unwrap();
    let jw = emu.encode(Role::J, j, &params).unwrap();
    let (rw, rr) = emu
        .run_words_checked(&iw, &jw, Evaluator::Reference)
        .unwrap();
    let nonzero = rw.words.iter().filter(|&&w| w != 0).count();
    assert!(
        nonzero * 2 > rw.words.len(),
        "{what}: only {nonzero} of {} result words are non-zero",
        rw.words.len()
    );
    for threads in 1..=3 {
        for block in [0, 5] {
            let ev = Evaluator::Fast { threads, block };
            let cfg = format!("{what}, ni {}, threads {threads}, block {block}", i.n);
            let fw = emu.run_words(&iw, &jw, ev).unwrap();
            if let Some(k) = (0..rw.words.len()).find(|&k| rw.words[k] != fw.words[k]) {
                panic!(
                    "{cfg}: unchecked word {k} (i {}) differs: reference {:#x}, fast {:#x}",
                    k / rw.per_particle,
                    rw.words[k],
                    fw.words[k]
                );
            }
            let (cw, cr) = emu.run_words_checked(&iw, &jw, ev).unwrap();
            assert_eq!(cw, rw, "{cfg}: checked words differ");
            assert_eq!(cr, rr, "{cfg}: range reports differ");
        }
    }
    rr.events
        .iter()
        .map(|e| (e.i, e.j, emu.pipeline().nodes[e.node].name(), e.kind))
        .collect()
}

#[test]
fn sph_density_short_runs_equal_reference() {
    let emu = emulator(&pipeline("sph_density", &[]));
    for ni in NI {
        let mut rng = Rng(40 + ni as u64);
        let i = sph_particles(&mut rng, ni);
        let j = sph_particles(&mut rng, 23);
        assert!(same(&emu, &i, &j, "sph_density").is_empty());
        // The last i and the first j at one place with h = 1e-20 (h <= 0 is refused at
        // conversion): h_ij^-2 = 1e40 saturates, and then the density term of that pair
        // only, so exactly that particle is reported, whichever lane or thread it is in.
        let mut bi = i.clone();
        bi.values.get_mut("h").unwrap()[ni - 1] = 1e-20;
        let mut bj = j.clone();
        bj.values.get_mut("h").unwrap()[0] = 1e-20;
        let at: Vec<f64> = bi.values["x"][3 * (ni - 1)..3 * ni].to_vec();
        bj.values.get_mut("x").unwrap()[..3].copy_from_slice(&at);
        assert_eq!(
            same(&emu, &bi, &bj, "sph_density h = 1e-20"),
            [(ni - 1, Some(0), "hinv2".into(), RangeKind::FloatSaturation)]
        );
    }
}

#[test]
fn sph_force_short_runs_equal_reference() {
    for man in ["16", "23"] {
        let emu = emulator(&pipeline("sph_force", &[("NMAN", man)]));
        for ni in NI {
            let mut rng = Rng(60 + ni as u64);
            let i = sph_particles(&mut rng, ni);
            let j = sph_particles(&mut rng, 23);
            assert!(same(&emu, &i, &j, "sph_force").is_empty());
        }
    }
}

/// Smoothing lengths scaled by `f`: with small ones most pairs lie beyond 2 h_ij (whole
/// blocks without a neighbour), with large ones none do.
fn scaled_h(p: &HostArrays, f: f64) -> HostArrays {
    let mut p = p.clone();
    for h in p.values.get_mut("h").unwrap() {
        *h *= f;
    }
    p
}

#[test]
fn sph_sparse_and_dense_neighbours_equal_reference() {
    for name in ["sph_density", "sph_force"] {
        let emu = emulator(&pipeline(name, &[]));
        for ni in [2, 9, 17] {
            let mut rng = Rng(80 + ni as u64);
            let i = sph_particles(&mut rng, ni);
            let mut j = sph_particles(&mut rng, 40);
            // The i-particles among the j, so that each has its own pair within 2h.
            j.values.get_mut("x").unwrap()[..3 * ni].copy_from_slice(&i.values["x"]);
            for f in [0.05, 0.3, 10.0] {
                let (si, sj) = (scaled_h(&i, f), scaled_h(&j, f));
                let what = format!("{name} h x {f}");
                if f > 1.0 {
                    assert!(same(&emu, &si, &sj, &what).is_empty());
                    continue;
                }
                // Small h: few pairs within 2h, so many result words are zero (with
                // h x 0.05 all of sph_force's: only the self pairs, whose terms vanish).
                let params = emu.params(&[]).unwrap();
                let iw = emu.encode(Role::I, &si, &params).unwrap();
                let jw = emu.encode(Role::J, &sj, &params).unwrap();
                let r = emu.run_words(&iw, &jw, Evaluator::Reference).unwrap();
                if name == "sph_density" || f == 0.3 {
                    assert!(r.words.iter().any(|&w| w != 0), "{what}: all zero");
                }
                for threads in 1..=3 {
                    for block in [0, 5] {
                        let ev = Evaluator::Fast { threads, block };
                        assert_eq!(emu.run_words(&iw, &jw, ev).unwrap(), r, "{what}");
                        assert_eq!(
                            emu.run_words_checked(&iw, &jw, ev).unwrap(),
                            emu.run_words_checked(&iw, &jw, Evaluator::Reference)
                                .unwrap(),
                            "{what}"
                        );
                    }
                }
            }
        }
    }
}

/// Short runs at widths beside the shipped 16 bits, where the float accumulators need
/// TwoSum (27..52) or the exponent is not 8: the lane and thread splits must still give the
/// reference's words. j runs of 300 so that rare dropped error terms show.
#[test]
fn sph_short_runs_across_widths_equal_reference() {
    for name in ["sph_density", "sph_force"] {
        for (exp, man) in [
            ("8", "30"),
            ("8", "44"),
            ("8", "51"),
            ("6", "40"),
            ("11", "52"),
        ] {
            let emu = emulator(&pipeline(name, &[("NEXP", exp), ("NMAN", man)]));
            for ni in [1, 7, 9, 17] {
                let mut rng = Rng(100 + ni as u64);
                let i = sph_particles(&mut rng, ni);
                let j = sph_particles(&mut rng, 300);
                let what = format!("{name} NEXP {exp} NMAN {man}");
                let ev = same(&emu, &i, &j, &what);
                // At exponent 6 (magnitudes down to 2^-32 ~ 2e-10) the smallest terms of
                // these random pairs (a product of two small separations) flush to zero:
                // genuine flushes, reported as such (and alike by both evaluators).
                if exp == "6" {
                    assert!(
                        ev.iter().all(|e| e.3 == RangeKind::FloatFlush),
                        "{what}: {ev:?}"
                    );
                } else {
                    assert!(ev.is_empty(), "{what}: range events {ev:?}");
                }
            }
        }
    }
}
