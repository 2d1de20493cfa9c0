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
fn zero_or_negative_smoothing_length_is_refused() {
    // Correct: h <= 0 has no kernel (h = 0 a delta function, h < 0 a negative density):
    // both stages declare h `pfloat`, so the host conversion refuses it, naming the
    // particle and `h` (before, h = -0.25 gave rho = -20.4 and stage 2 took h = 0). A
    // positive h so small that it flushes to zero in float(8, 16) is refused alike.
    for bad in [0.0, -0.25, -0.0, 1e-45] {
        let p = parts(
            vec![0.0, 0.0, 0.0, 0.1, 0.0, 0.0, 5.0, 0.0, 0.0],
            vec![0.25, bad, 0.25],
            vec![1.0; 3],
        );
        for emu in stages() {
            for role in [Role::I, Role::J] {
                let e = emu
                    .encode(role, &p, &emu.params(&[]).unwrap())
                    .expect_err("h <= 0 must be refused");
                assert!(
                    matches!(&e, EmuError::Convert { particle: 1, source: ConvertError::NotPositive { .. }, host, .. } if host == "h"),
                    "h = {bad}: {e:?}"
                );
                let msg = e.to_string();
                assert!(msg.contains("particle 1") && msg.contains("> 0"), "{msg}");
            }
            assert!(run_both(&emu, &p).is_err());
        }
    }
}

/// The device words of `p` in `role` with particle `k`'s `h` replaced by the pattern 0
/// (h = 0), which the host conversion refuses but a raw board run takes: the word that
/// differs between two encodings that differ only in particle k's h.
fn with_zero_h(emu: &Emulator, role: Role, p: &HostArrays, k: usize) -> pgr::emu::DeviceWords {
    let params = emu.params(&[]).unwrap();
    let mut w = emu.encode(role, p, &params).unwrap();
    let mut q = p.clone();
    q.values.get_mut("h").unwrap()[k] *= 2.0;
    let w2 = emu.encode(role, &q, &params).unwrap();
    let per = w.per_particle;
    let diff: Vec<usize> = (0..per)
        .filter(|&e| w.words[k * per + e] != w2.words[k * per + e])
        .collect();
    assert_eq!(diff.len(), 1, "h is one word");
    w.words[k * per + diff[0]] = 0;
    w
}

#[test]
fn zero_smoothing_length_saturates_on_the_raw_board() {
    // What the board does with h = 0 words (a caller bypassing the host conversion): the
    // self term W(0) / h^3 saturates, rho = max / pi exactly (the accumulator saturates at
    // max; the host scale is 1/pi), reported at `hinv` for both particles; the force
    // stage's terms are exact zeros (its gradient vanishes at r = 0 and beyond 2h).
    let p = parts(
        vec![0.0, 0.0, 0.0, 0.1, 0.0, 0.0],
        vec![0.25; 2],
        vec![1.0; 2],
    );
    let [d, f] = stages();
    let params = d.params(&[]).unwrap();
    let zero = |emu: &Emulator, role| {
        let a = with_zero_h(emu, role, &p, 0);
        let mut b = with_zero_h(emu, role, &p, 1);
        b.words[..a.per_particle].copy_from_slice(&a.words[..a.per_particle]);
        b
    };
    let (iw, jw) = (zero(&d, Role::I), zero(&d, Role::J));
    let r = d.run_words_checked(&iw, &jw, Evaluator::Reference).unwrap();
    for block in [2, 3] {
        let fast = d
            .run_words_checked(&iw, &jw, Evaluator::Fast { threads: 2, block })
            .unwrap();
        assert_eq!(r, fast, "fast (block {block}) and reference differ");
    }
    let report = &r.1;
    assert_eq!(report.events.len(), 2, "{report:?}");
    for e in &report.events {
        assert_eq!(d.pipeline().nodes[e.node].name(), "hinv");
        assert_eq!((e.kind, e.j), (RangeKind::FloatSaturation, Some(e.i)));
    }
    let host = d.decode(&r.0, &params).unwrap();
    let rho = host.values["rho"][0];
    assert_eq!(rho, fmax16() * std::f64::consts::FRAC_1_PI, "{rho:e}");
    let (iw, jw) = (zero(&f, Role::I), zero(&f, Role::J));
    let r = f.run_words_checked(&iw, &jw, Evaluator::Reference).unwrap();
    let host = f.decode(&r.0, &params).unwrap();
    assert!(host.values.values().flatten().all(|&v| v == 0.0));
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
    // the host's 1/pi. The format has no infinity; the board's m / h (`mh`) saturates at
    // max (documented in pgr::format::Float), and so do m h^-3, the term and the sum: rho = max /
    // pi exactly.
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
        }) => assert_eq!(node, "mh"),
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

/// A 6^3 cubic lattice of spacing `l / 6` (h = 1.2 spacing, density 1), in a flow that
/// converges, shears and rotates (`v = A (x - centre)`, A in units of 1/l, so that the
/// velocities do not scale with `l`), with the inputs of stage 2 that do not scale either
/// (rho = 1, pr = P / rho^2 and c in velocity units, f): under `x, h -> l x, l h`,
/// `m -> l^3 m`, rho is unchanged and div v, curl v, a and du/dt scale as `1 / l`.
fn scaled_lattice(l: f64) -> HostArrays {
    scaled_lattice_rho(l, 1.0)
}

/// [`scaled_lattice`] with density `rho`: masses `rho (l / 6)^3`, stage 2's rho = `rho`
/// and pr = P / rho^2 = `0.5 / rho` (P = 0.5 rho, u unchanged), so that a and du/dt do
/// not scale with rho.
fn scaled_lattice_rho(l: f64, rho: f64) -> HostArrays {
    let k = 6;
    let s = l / k as f64;
    let a = [[-1.0, 0.5, 0.0], [-0.5, -1.0, 0.25], [0.125, -0.25, -0.5]];
    let (mut x, mut v) = (Vec::new(), Vec::new());
    for i in 0..k {
        for j in 0..k {
            for m in 0..k {
                let p = [i, j, m].map(|e| (e as f64 + 0.5) * s);
                let d = p.map(|c| (c - 0.5 * l) / l);
                for r in 0..3 {
                    x.push(p[r]);
                    v.push((0..3).map(|c| a[r][c] * d[c]).sum::<f64>());
                }
            }
        }
    }
    let n = k * k * k;
    HostArrays::new(n)
        .with("x", x)
        .with("v", v)
        .with("m", vec![rho * s * s * s; n])
        .with("h", vec![1.2 * s; n])
        .with("rho", vec![rho; n])
        .with("pr", vec![0.5 / rho; n])
        .with("c", vec![1.0; n])
        .with("f", vec![0.5; n])
}

/// `sph_density` as it was before its products were reordered: `h^-5` formed alone.
fn density_with_hinv5() -> Emulator {
    let src = std::fs::read_to_string(pgdl_path("sph_density")).unwrap();
    let mut old = src.clone();
    for (a, b) in [
        (
            "pg_float_mult(mj, hinv, mh,",
            "pg_float_mult(hinv2, hinv, hinv3,",
        ),
        (
            "pg_float_mult(mh, hinv2, mh3,",
            "pg_float_mult(hinv3, hinv2, hinv5,",
        ),
        (
            "pg_float_mult(dw, hinv2, gw,",
            "pg_float_mult(dw, hinv5, gw,",
        ),
        (
            "pg_float_mult(mh3, w, mw,",
            "pg_float_mult(w, hinv3, wh, NFLO, NMAN, NMUL);\npg_float_mult(mj, wh, mw,",
        ),
        ("pg_float_mult(mh3, gw, mgw,", "pg_float_mult(mj, gw, mgw,"),
    ] {
        assert_eq!(old.matches(a).count(), 1, "{a}");
        old = old.replace(a, b);
    }
    let p = pgr::pgdl::parse_str("sph_density_hinv5", &old).unwrap_or_else(|e| panic!("{e}"));
    emulator(&p)
}

#[test]
fn the_stages_work_over_the_whole_range_of_h() {
    // Correct: a lattice scaled by l = 1e9 (cgs-like units, h ~ 2e8, rho ~ 1) or 1e-9
    // (h ~ 2e-10), and at l = 3e14 with rho = 1e-6 or l = 1e-13 with rho = 1e6 (where even
    // h^-3 alone would flush or saturate), gives every result of the unit lattice, scaled
    // (rho by rho, rho div v and rho curl v by rho / l, a and du/dt by 1 / l): the
    // pipelines form no intermediate without a physical size (m / h, m h^-3, h^-2 w'/q;
    // h^-5 alone flushed to zero at h > ~5e7 and saturated at h < ~2e-8). The difference
    // is the inputs' rounding at the other scale (l is not a power of 2) and what it does
    // to the sums: a few 2^-17 of the typical magnitude. `run` refuses any result that went
    // out of range, so this also says there were no range events.
    let [d, f] = stages();
    let unit = scaled_lattice(1.0);
    let base: Vec<_> = [&d, &f].map(|e| run_both(e, &unit).unwrap()).into();
    for (l, rho) in [(1e9, 1.0), (1e-9, 1.0), (3e14, 1e-6), (1e-13, 1e6)] {
        let p = scaled_lattice_rho(l, rho);
        for (k, emu) in [&d, &f].into_iter().enumerate() {
            let out = run_both(emu, &p).unwrap();
            for (name, vals) in &out.host.values {
                let want = &base[k].host.values[name];
                let s = match name.as_str() {
                    "nnb" => 1.0,
                    "rho" => 1.0 / rho,
                    "a" | "dudt" => l,
                    _ => l / rho,
                };
                let rms =
                    |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
                let scale = rms(want);
                assert!(scale > 0.0, "{name} is zero on the unit lattice");
                let diff: Vec<f64> = vals.iter().zip(want).map(|(g, w)| g * s - w).collect();
                let rel = rms(&diff) / scale;
                // A flushed term shows as an exact zero; a sum that cancels to rounding noise
                // on the unit lattice (a central particle's a: 1.6e-5 of the rms with the
                // kernel units' compositions) may cancel exactly at another scale.
                let zeros = vals
                    .iter()
                    .zip(want)
                    .filter(|(g, w)| **g == 0.0 && w.abs() > 1e-4 * scale)
                    .count();
                assert_eq!(
                    zeros, 0,
                    "l = {l:e}: {name} has exact zeros where it should not"
                );
                assert!(
                    rel < 4e-4,
                    "l = {l:e}, rho = {rho:e}: {name} differs by {rel:e} (rms, relative)"
                );
                if name == "nnb" {
                    assert_eq!(vals, want, "l = {l:e}: the neighbour counts");
                }
            }
        }
    }
}

#[test]
fn a_flush_to_zero_of_a_nonzero_term_is_reported() {
    // Correct: the old product order (h^-5 alone) flushes it to zero at l = 1e9 and every
    // gradient term becomes an exact 0 (div v = curl v = 0, no error, before the range
    // report knew flushes). Now the report names `hinv5` with `FloatFlush` for every
    // particle (both evaluators agree), and `run` refuses the run; at l = 1 it is silent.
    let old = density_with_hinv5();
    let (host, report) = board(&old, &scaled_lattice(1.0));
    assert!(report.is_empty(), "{report:?}");
    assert!(host.values["divv"].iter().any(|&v| v != 0.0));
    let p = scaled_lattice(1e9);
    let (host, report) = board(&old, &p);
    assert!(host.values["divv"].iter().all(|&v| v == 0.0));
    assert!(host.values["rotx"].iter().all(|&v| v == 0.0));
    assert!(
        host.values["rho"].iter().all(|&v| v > 0.1),
        "the density is right"
    );
    assert_eq!(report.events.len(), p.n, "{:?}", &report.events[..3]);
    for e in &report.events {
        assert_eq!(old.pipeline().nodes[e.node].name(), "hinv5");
        assert_eq!(e.kind, RangeKind::FloatFlush);
    }
    match run_both(&old, &p) {
        Err(
            e @ EmuError::Range {
                kind: RangeKind::FloatFlush,
                ..
            },
        ) => {
            let msg = e.to_string();
            assert!(msg.contains("`hinv5`") && msg.contains("flushed"), "{msg}");
        }
        other => panic!("the flush was not refused: {other:?}"),
    }
    // The shipped order at the same scale: no event (the test above checks the values).
    let [d, _] = stages();
    let (_, report) = board(&d, &p);
    assert!(report.is_empty(), "{report:?}");
}
