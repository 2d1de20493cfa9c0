//! The range report (`Emulator::run_words_checked`): both evaluators give the same words
//! and the same events, with every thread count and j block, on the shipped pipelines
//! (where legitimate runs must report nothing) and on sets that mix good and bad
//! i-particles (where exactly the bad ones must be named).

// EmuError is returned unboxed as pgr::emu does, so that tests can match on it.
#![allow(clippy::result_large_err)]

mod emu_common;

use emu_common::*;
use pgr::emu::{EmuError, Emulator, Evaluator, HostArrays, RangeKind, RangeReport};
use pgr::ir::Role;

/// Fast configurations: one thread, several, blocks of 1 (every element its own block),
/// blocks that do not divide nj, a block larger than nj.
const FAST: [(usize, usize); 5] = [(1, 0), (2, 3), (3, 1), (1, 1024), (4, 16)];

/// Run with the reference and every fast configuration; all must agree (words and
/// report). Returns the reference's report.
fn reports(emu: &Emulator, i: &HostArrays, j: &HostArrays, what: &str) -> RangeReport {
    let params = emu.params(&[]).unwrap();
    let iw = emu.encode(Role::I, i, &params).unwrap();
    let jw = emu.encode(Role::J, j, &params).unwrap();
    let r = emu
        .run_words_checked(&iw, &jw, Evaluator::Reference)
        .unwrap();
    // `run_words` (no checks) returns the same words.
    assert_eq!(emu.run_words(&iw, &jw, Evaluator::Reference).unwrap(), r.0);
    for (threads, block) in FAST {
        let f = emu
            .run_words_checked(&iw, &jw, Evaluator::Fast { threads, block })
            .unwrap();
        assert_eq!(
            r.0, f.0,
            "{what}: words differ (threads {threads}, block {block})"
        );
        assert_eq!(
            r.1, f.1,
            "{what}: reports differ (threads {threads}, block {block})"
        );
        // `run_words` (no checks) returns the same words.
        assert_eq!(
            emu.run_words(&iw, &jw, Evaluator::Fast { threads, block })
                .unwrap(),
            r.0
        );
    }
    r.1
}

/// `(i, j, node name, kind)` of every event.
fn summary(emu: &Emulator, r: &RangeReport) -> Vec<(usize, Option<usize>, String, RangeKind)> {
    r.events
        .iter()
        .map(|e| (e.i, e.j, emu.pipeline().nodes[e.node].name(), e.kind))
        .collect()
}

#[test]
fn shipped_pipelines_report_nothing_on_legitimate_runs() {
    let mut rng = Rng(11);
    for (name, half, m0, m1) in [
        ("gravity_g5", 0.45, 0.01, 0.1),
        ("gravity_lns17", 1.4, 1.0, 3.0),
        ("gravity_f32", 1.0, 0.01, 0.1),
    ] {
        let emu = emulator(&pipeline(name, &[]));
        let j = gravity_particles(&mut rng, 37, half, m0, m1);
        let i = gravity_particles(&mut rng, 11, half, m0, m1).with("eps2", vec![1e-4]);
        let r = reports(&emu, &i, &j, name);
        assert!(r.is_empty(), "{name}: {r:?}");
        // The j set against itself without softening: coincident self pairs (whose
        // gravity_f32 1/r^3 saturates, times a zero separation) are no event.
        let i = j.clone().with("eps2", vec![0.0]);
        let r = reports(&emu, &i, &j, name);
        assert!(r.is_empty(), "{name}, self pairs: {r:?}");
    }
    for name in ["sph_density", "sph_force"] {
        let emu = emulator(&pipeline(name, &[]));
        let p = sph_particles(&mut rng, 21);
        let r = reports(&emu, &p, &p, name);
        assert!(r.is_empty(), "{name}: {r:?}");
    }
}

fn one(x: [f64; 3]) -> Vec<f64> {
    x.to_vec()
}

#[test]
fn f32_mixed_set_names_exactly_the_bad_particles() {
    // j: unit masses at the origin and at x = 0.5. i: a term beyond 2^17 against j 0
    // (clipped conversion), a good one, a separation whose square saturates against j 0,
    // a coincident one (eps = 0, no event), a term beyond 2^17 against j 1 only.
    let emu = emulator(&pipeline("gravity_f32", &[]));
    let j = HostArrays::new(2)
        .with("x", vec![0.0, 0.0, 0.0, 0.5, 0.0, 0.0])
        .with("m", vec![1.0, 1.0]);
    let xs = [1e-3, 0.25, 1e30, 0.0, 0.5 + 1e-3];
    let i = HostArrays::new(xs.len())
        .with("x", xs.iter().flat_map(|&x| one([x, 0.0, 0.0])).collect())
        .with("eps2", vec![0.0]);
    let r = reports(&emu, &i, &j, "f32 mixed");
    assert_eq!(
        summary(&emu, &r),
        [
            (0, Some(0), "sx[0]".into(), RangeKind::ConversionSaturation),
            (2, Some(0), "x2[0]".into(), RangeKind::FloatSaturation),
            (4, Some(1), "sx[0]".into(), RangeKind::ConversionSaturation),
        ]
    );
    // The host level refuses, naming the first and counting all.
    let params = emu.params(&[]).unwrap();
    let e = emu
        .run(&i, &j, &params, Evaluator::fast())
        .expect_err("must be refused");
    let msg = e.to_string();
    assert!(
        matches!(
            e,
            EmuError::Range {
                i_particle: 0,
                j_particle: Some(0),
                affected: 3,
                ..
            }
        ),
        "{e:?}"
    );
    assert!(
        msg.contains("i particle 0, j particle 0")
            && msg.contains("`sx[0]`")
            && msg.contains("3 i particles affected"),
        "{msg}"
    );
}

#[test]
fn g5_mixed_set_names_exactly_the_bad_particles() {
    // j: mass 2^30 mmin at the origin; eps = 2^16 position units. i at 2^15.5 units
    // (about eps / sqrt 2, where the force term peaks: (m/mmin) 0.385 2^64.38 / eps^2 =
    // 2^61 u_F wraps), at 0.25 (good), and on the j-particle (no force; the potential's
    // self term (m/mmin) 2^43.38 / eps = 2^57.38 u_P wraps).
    let emu = emulator(&pipeline("gravity_g5", &[]));
    let unit = 2.0 * 2f64.powi(-32);
    let eps = 2f64.powi(16) * unit;
    let j = HostArrays::new(1)
        .with("x", vec![0.0; 3])
        .with("m", vec![2f64.powi(30) * 1e-2]);
    let xs = [2f64.powf(15.5) * unit, 0.25, 0.0];
    let i = HostArrays::new(xs.len())
        .with("x", xs.iter().flat_map(|&x| one([x, 0.0, 0.0])).collect())
        .with("eps2", vec![eps * eps]);
    let r = reports(&emu, &i, &j, "g5 mixed");
    assert_eq!(
        summary(&emu, &r),
        [
            (
                0,
                Some(0),
                "ffx[0]".into(),
                RangeKind::FixConversionOverflow
            ),
            (2, Some(0), "fp".into(), RangeKind::FixConversionOverflow),
        ]
    );
}

#[test]
fn sph_mixed_set_names_exactly_the_bad_particles() {
    // 20 particles, so that the fast evaluator's 8 lanes of i end with a short block;
    // h = 1e-20 for particles 3 and 17 (h <= 0 is refused at conversion: `pfloat`): only
    // their own density is refused, at `hinv2` (1e40 saturates; their self pair's m h^-3
    // depends on it). A far heavy particle makes no event (its terms are 0 beyond 2h).
    let emu = emulator(&pipeline("sph_density", &[]));
    let mut rng = Rng(12);
    let mut p = sph_particles(&mut rng, 20);
    let h = p.values.get_mut("h").unwrap();
    h[3] = 1e-20;
    h[17] = 1e-20;
    p.values.get_mut("x").unwrap()[3 * 9] = 1e30;
    let r = reports(&emu, &p, &p, "sph mixed");
    assert_eq!(
        summary(&emu, &r),
        [
            (3, Some(3), "hinv2".into(), RangeKind::FloatSaturation),
            (17, Some(17), "hinv2".into(), RangeKind::FloatSaturation),
        ]
    );
    // sph_force: every term of the self pair is an exact 0 (r_ij = 0, v_ij = 0, mu = 0
    // for a pair that does not approach), so nothing is reported.
    let f = emulator(&pipeline("sph_force", &[]));
    assert!(reports(&f, &p, &p, "sph_force mixed").is_empty());
}

#[test]
fn f32_accumulator_overflow_in_a_mixed_set() {
    // j: 200 unit masses at x = 10^-2.5 (each term 1e5, 2e7 in all: beyond the 64-bit
    // sum's 2^24). i at the origin and at 2 x (the same terms, opposite sign) overflow;
    // i at -1 does not. The fast evaluator bounds these sums and asks the reference for
    // the particles whose bound reaches the range: the same report, in i order, with any
    // threads and blocks.
    let emu = emulator(&pipeline("gravity_f32", &[]));
    let r = 10f64.powf(-2.5);
    let n = 200;
    let j = HostArrays::new(n)
        .with("x", (0..n).flat_map(|_| one([r, 0.0, 0.0])).collect())
        .with("m", vec![1.0; n]);
    let xs = [0.0, -1.0, 2.0 * r, -1.0, 0.0];
    let i = HostArrays::new(xs.len())
        .with("x", xs.iter().flat_map(|&x| one([x, 0.0, 0.0])).collect())
        .with("eps2", vec![0.0]);
    let rep = reports(&emu, &i, &j, "f32 sums");
    let sx = |i| (i, None, "sx[0]".to_string(), RangeKind::AccumulatorOverflow);
    assert_eq!(summary(&emu, &rep), [sx(0), sx(2), sx(4)]);
}

#[test]
fn g5_checked_runs_name_the_same_pairs_with_the_hand_written_kernel() {
    // The checked form of the hand-written gravity_g5 kernel (`pgr::emu::fused::g5`) works
    // on full groups of 8 j: these sets have 40 and more j-particles, so that it runs, and
    // the pairs it cannot clear go to the checked loops. The kernel on and off, every
    // fast configuration, against the reference.
    let emu = emulator(&pipeline("gravity_g5", &[]));
    let unit = 2.0 * 2f64.powi(-32);
    let eps = 2f64.powi(16) * unit;
    let mut rng = Rng(5);
    // 39 light j-particles well away, one heavy at the origin (j 21): the pairs of the
    // mixed set above, now among many (the force term of i 0 and the potential's self
    // term of i 2 wrap).
    let mut j = gravity_particles(&mut rng, 40, 0.45, 0.01, 0.1);
    for k in 0..40 {
        let x = &mut j.values.get_mut("x").unwrap()[3 * k..3 * k + 3];
        if k == 21 {
            x.copy_from_slice(&[0.0; 3]);
        } else {
            x[0] = 0.3 + 0.1 * x[0].abs();
        }
    }
    j.values.get_mut("m").unwrap()[21] = 2f64.powi(30) * 1e-2;
    let xs = [2f64.powf(15.5) * unit, 0.25, 0.0, -0.2];
    let i = HostArrays::new(xs.len())
        .with("x", xs.iter().flat_map(|&x| one([x, 0.0, 0.0])).collect())
        .with("eps2", vec![eps * eps]);
    // Terms of 2^55.88 force units each at r = xsize 2^-11.75 (`emu_hard_gravity`): 120
    // of them sum below the 64-bit accumulator's range, 200 beyond it.
    let r = 2.0 * 2f64.powf(-11.75);
    let heavy = |n: usize| {
        let x: Vec<f64> = (0..n).flat_map(|_| [r, 0.0, 0.0]).collect();
        HostArrays::new(n)
            .with("x", x)
            .with("m", vec![2f64.powi(32) * 1e-2; n])
    };
    let origin = HostArrays::new(1)
        .with("x", vec![0.0; 3])
        .with("eps2", vec![0.0]);
    // The force term's limit (`emu_hard_gravity`): mass mmin at 18 position units gives
    // 2^56.04 force units, the first exponent the 57-bit conversion refuses; at 19, 2^55.88.
    let at_units = |units: f64| {
        let mut j = gravity_particles(&mut Rng(9), 16, 0.45, 0.01, 0.1);
        for k in 0..16 {
            let x = &mut j.values.get_mut("x").unwrap()[3 * k..3 * k + 3];
            x.copy_from_slice(&[0.3 + 0.01 * k as f64, 0.0, 0.0]);
        }
        j.values.get_mut("x").unwrap()[27..30].copy_from_slice(&[units * unit, 0.0, 0.0]);
        j.values.get_mut("m").unwrap()[9] = 1e-2;
        j
    };
    for g5 in [true, false] {
        pgr::emu::fused::g5::set_enabled(g5);
        let rep = reports(
            &emu,
            &origin,
            &at_units(18.0),
            &format!("g5 kernel {g5}, 18 units"),
        );
        assert_eq!(
            summary(&emu, &rep),
            [(
                0,
                Some(9),
                "ffx[0]".into(),
                RangeKind::FixConversionOverflow
            )],
            "g5 kernel {g5}, 18 units"
        );
        let rep = reports(
            &emu,
            &origin,
            &at_units(19.0),
            &format!("g5 kernel {g5}, 19 units"),
        );
        assert!(rep.is_empty(), "g5 kernel {g5}, 19 units: {rep:?}");
        let rep = reports(&emu, &i, &j, &format!("g5 kernel {g5}, mixed among 40"));
        assert_eq!(
            summary(&emu, &rep),
            [
                (
                    0,
                    Some(21),
                    "ffx[0]".into(),
                    RangeKind::FixConversionOverflow
                ),
                (2, Some(21), "fp".into(), RangeKind::FixConversionOverflow),
            ],
            "g5 kernel {g5}"
        );
        let rep = reports(
            &emu,
            &origin,
            &heavy(120),
            &format!("g5 kernel {g5}, 120 terms"),
        );
        assert!(rep.is_empty(), "g5 kernel {g5}, 120 terms: {rep:?}");
        let rep = reports(
            &emu,
            &origin,
            &heavy(200),
            &format!("g5 kernel {g5}, 200 terms"),
        );
        assert_eq!(
            summary(&emu, &rep),
            [(0, None, "sx[0]".into(), RangeKind::AccumulatorOverflow)],
            "g5 kernel {g5}, 200 terms"
        );
    }
    pgr::emu::fused::g5::set_enabled(true);
}
