//! Hard cases of the SPH stages (`sph_density`, `sph_force`, mantissa 16 unless stated):
//! each gives a correct result or a clear error; each test states the correct behaviour.
//! A float that saturates into a result is reported by `run_words_checked` beside the
//! board's words, and refused by `run` (`EmuError::Range`).
//!
//! The float format `float(8, M)` has exponents `-128..=127` (two's complement, no bias):
//! largest magnitude `max = (2 - 2^-M) 2^127 ~ 3.4e38`, smallest `2^-128 ~ 2.9e-39`. Host
//! conversion refuses values beyond `max`; arithmetic saturates at `max` and flushes below
//! the smallest (`pgr::format::Float`).

// Index loops mirror the formulas (particle i, component c); EmuError is returned
// unboxed as pgr::emu does, so that tests can match on it.
#![allow(clippy::needless_range_loop, clippy::result_large_err)]

mod emu_common;

use emu_common::*;
use pgr::ConvertError;
use pgr::emu::{EmuError, Emulator, Evaluator, HostArrays, RangeKind, RangeReport, RunOutput};
use pgr::ir::Role;

fn run_both(emu: &Emulator, p: &HostArrays) -> Result<RunOutput, EmuError> {
    let params = emu.params(&[])?;
    let r = emu.run(p, p, &params, Evaluator::Reference);
    let f = emu.run(
        p,
        p,
        &params,
        Evaluator::Fast {
            threads: 2,
            block: 2,
        },
    );
    assert_eq!(r, f, "fast and reference evaluators differ");
    r
}

/// The board's run with both evaluators (`run_words_checked`, blocks of 2 and 3 on 2
/// threads): words and reports equal; the decoded results and the report.
fn board(emu: &Emulator, p: &HostArrays) -> (HostArrays, RangeReport) {
    let params = emu.params(&[]).unwrap();
    let iw = emu.encode(Role::I, p, &params).unwrap();
    let jw = emu.encode(Role::J, p, &params).unwrap();
    let r = emu
        .run_words_checked(&iw, &jw, Evaluator::Reference)
        .unwrap();
    for block in [2, 3] {
        let f = emu
            .run_words_checked(&iw, &jw, Evaluator::Fast { threads: 2, block })
            .unwrap();
        assert_eq!(
            r, f,
            "fast (block {block}) and reference differ (words or report)"
        );
    }
    (emu.decode(&r.0, &params).unwrap(), r.1)
}

/// Particles with the fields of both stages: positions, h, m given; v, rho, pr, c, f
/// fixed representable values.
fn parts(x: Vec<f64>, h: Vec<f64>, m: Vec<f64>) -> HostArrays {
    let n = m.len();
    let v: Vec<f64> = (0..3 * n)
        .map(|k| [0.25, -0.5, 0.125][k % 3] * (k / 3) as f64)
        .collect();
    HostArrays::new(n)
        .with("x", x)
        .with("v", v)
        .with("m", m)
        .with("h", h)
        .with("rho", vec![1.0; n])
        .with("pr", vec![0.5; n])
        .with("c", vec![1.0; n])
        .with("f", vec![1.0; n])
}

fn stages() -> [Emulator; 2] {
    [
        emulator(&pipeline("sph_density", &[])),
        emulator(&pipeline("sph_force", &[])),
    ]
}

/// The largest magnitude of float(8, 16).
fn fmax16() -> f64 {
    (2.0 - 2f64.powi(-16)) * 2f64.powi(127)
}

#[test]
fn particles_beyond_two_h_contribute_exactly_nothing() {
    // Correct: the kernel and its gradient vanish for r >= 2 h_ij, so adding particles at
    // or beyond 2h changes no result bit of any particle already there (both stages,
    // both evaluators), and they are not counted as neighbours. h = 0.25: a particle at
    // exactly r = 0.5 (q^2 = 4, exact in the format) and ones just beyond and far.
    let h = 0.25;
    let near = vec![0.0, 0.0, 0.0, 0.125, 0.0625, 0.0];
    let mut far = near.clone();
    far.extend_from_slice(&[-0.5, 0.0, 0.0]); // q = 2 exactly from particle 0
    far.extend_from_slice(&[0.0, -0.6, 0.0625]); // beyond 2h from both
    far.extend_from_slice(&[100.0, 100.0, 100.0]);
    for emu in stages() {
        let a = run_both(&emu, &parts(near.clone(), vec![h; 2], vec![1.0, 2.0])).unwrap();
        let b = run_both(
            &emu,
            &parts(far.clone(), vec![h; 5], vec![1.0, 2.0, 3.0, 4.0, 5.0]),
        )
        .unwrap();
        let per = a.words.per_particle;
        assert_eq!(a.words.words[..2 * per], b.words.words[..2 * per]);
        if let Some(nb) = b.host.values.get("nnb") {
            assert_eq!(nb[0], 2.0, "the particle at q = 2 was counted");
            assert_eq!(nb[4], 1.0, "the far particle sees only itself");
        }
    }
}

#[test]
fn coincident_sph_particles() {
    // Correct: r = 0 gives W(0) = 1 / (pi h^3) to the density and nothing to the
    // gradient sums (r_ij = 0): div v, curl v, a and du/dt exactly 0.
    let x = vec![0.25, 0.5, 0.75, 0.25, 0.5, 0.75];
    let p = parts(x, vec![0.5; 2], vec![1.0, 1.0]);
    let [d, f] = stages();
    let out = run_both(&d, &p).unwrap();
    let exact = 2.0 / (std::f64::consts::PI * 0.125);
    let rho = out.host.values["rho"][0];
    // Two terms, each exact but for the 1/pi of the scale: (2 + 4) roundings of 2^-17.
    assert!(
        ((rho - exact) / exact).abs() < 6.0 * 2f64.powi(-17),
        "{rho} vs {exact}"
    );
    for name in ["divv", "rotx", "roty", "rotz"] {
        assert_eq!(out.host.values[name][0], 0.0, "{name}");
    }
    let out = run_both(&f, &p).unwrap();
    assert!(out.host.values["a"].iter().all(|&v| v == 0.0));
    assert!(out.host.values["dudt"].iter().all(|&v| v == 0.0));
}

#[test]
fn zero_smoothing_length_is_refused() {
    // Correct: h = 0 has no kernel (a delta function): an error naming particle and `h`,
    // or at least no finite-looking density. The density is refused (the self term
    // W(0) / h^3 saturates). The force stage is correct: its kernel gradient vanishes at
    // r = 0 and beyond 2h, so every term is an exact 0 (the limit of a delta kernel).
    let p = parts(
        vec![0.0, 0.0, 0.0, 0.1, 0.0, 0.0],
        vec![0.0; 2],
        vec![1.0; 2],
    );
    let [d, f] = stages();
    let out = run_both(&f, &p).unwrap();
    assert!(out.host.values.values().flatten().all(|&v| v == 0.0));
    for emu in [d] {
        match run_both(&emu, &p) {
            Err(
                e @ EmuError::Range {
                    kind: RangeKind::FloatSaturation,
                    i_particle: 0,
                    ..
                },
            ) => {
                let msg = e.to_string();
                assert!(
                    msg.contains("`hinv`") && msg.contains("h must be > 0"),
                    "{msg}"
                );
            }
            Err(e) => panic!("h = 0: unexpected error {e:?}"),
            Ok(out) => panic!("h = 0 accepted: {:?}", out.host.values),
        }
    }
    // One particle with h = 0 among good ones: only its self pair has h_ij = 0 (for the
    // others h_ij = (h_i + h_j) / 2 > 0), so only its own density is refused.
    let p = parts(
        vec![0.0, 0.0, 0.0, 0.1, 0.0, 0.0, 5.0, 0.0, 0.0],
        vec![0.25, 0.0, 0.25],
        vec![1.0; 3],
    );
    let [d, _] = stages();
    let (_, report) = board(&d, &p);
    let is: Vec<usize> = report.events.iter().map(|e| e.i).collect();
    assert_eq!(is, [1], "{report:?}");
}

#[test]
fn zero_smoothing_length_saturates() {
    // The board's words for the test above: rho = max / pi exactly (the accumulator
    // saturates at max; the host scale is 1/pi), reported at `hinv` for both particles.
    let p = parts(
        vec![0.0, 0.0, 0.0, 0.1, 0.0, 0.0],
        vec![0.0; 2],
        vec![1.0; 2],
    );
    let [d, _] = stages();
    let (host, report) = board(&d, &p);
    assert_eq!(report.events.len(), 2, "{report:?}");
    for e in &report.events {
        assert_eq!(d.pipeline().nodes[e.node].name(), "hinv");
        // The self pair (r = 0, W(0) / h^3 = max); the other pair's q^2 saturates too, but
        // the kernel is 0 there, a correct term.
        assert_eq!((e.kind, e.j), (RangeKind::FloatSaturation, Some(e.i)));
    }
    let rho = host.values["rho"][0];
    assert_eq!(rho, fmax16() * std::f64::consts::FRAC_1_PI, "{rho:e}");
}

#[test]
fn huge_values_refused_on_input_and_saturated_in_the_sums() {
    // Input beyond max: refused by name. m = 1e39 > 3.4e38.
    let [d, _] = stages();
    let p = parts(vec![0.0; 6], vec![0.5; 2], vec![1.0, 1e39]);
    let e = run_both(&d, &p).expect_err("m = 1e39 must be refused");
    assert!(
        matches!(&e, EmuError::Convert { role: "j", particle: 1, source: ConvertError::OutOfRange { .. }, host, .. } if host == "m"),
        "{e:?}"
    );
    // A density beyond max: m = 1e37 in h = 1e-3 gives m W(0) = 1e37 / 1e-9 = 1e46 before
    // the host's 1/pi. The format has no infinity; the board's term m W / h^3 saturates at
    // max (documented in pgr::format::Float), and so does the sum: rho = max / pi exactly.
    // `run` refuses it (a saturated term reaches the density sum).
    let p = parts(
        vec![0.0, 0.0, 0.0, 0.0005, 0.0, 0.0],
        vec![1e-3; 2],
        vec![1e37; 2],
    );
    match run_both(&d, &p) {
        Err(EmuError::Range {
            kind: RangeKind::FloatSaturation,
            node,
            ..
        }) => assert_eq!(node, "mw"),
        other => panic!("a saturated density was not refused: {other:?}"),
    }
    let (host, report) = board(&d, &p);
    assert_eq!(report.events.len(), 2);
    let rho = &host.values["rho"];
    assert!(
        rho.iter()
            .all(|&r| r == fmax16() * std::f64::consts::FRAC_1_PI),
        "{rho:?}"
    );
}

#[test]
fn tiny_masses_are_flushed_on_input() {
    // Documented conversion (pgr::emu, Float::from_f64_flush): a magnitude below 2^-128 is
    // flushed to zero, so m = 1e-40 contributes nothing. Correct to the format's absolute
    // resolution only where the density itself would be below 2^-128 / pi; here
    // m / (pi h^3) = 1e-40 / (pi 1e-3) = 3e-38 would have been representable, so the
    // flush loses it silently; recorded in docs/accuracy.md as a limit of the conversion.
    let [d, _] = stages();
    let p = parts(vec![0.0; 3], vec![0.1], vec![1e-40]);
    let out = run_both(&d, &p).unwrap();
    assert_eq!(out.host.values["rho"][0], 0.0);
    // The smallest normal mass, 2^-128, is kept.
    let p = parts(vec![0.0; 3], vec![0.5], vec![2f64.powi(-128)]);
    let out = run_both(&d, &p).unwrap();
    let exact = 2f64.powi(-128) / (std::f64::consts::PI * 0.125);
    let rho = out.host.values["rho"][0];
    assert!(
        ((rho - exact) / exact).abs() < 4.0 * 2f64.powi(-17),
        "{rho:e} vs {exact:e}"
    );
}
