//! Hard cases of the gravity pipelines: each must give a correct result or a clear error,
//! never silent garbage. Each test states the correct behaviour; `docs/accuracy.md` lists
//! the outcomes. What the board computes wrongly without complaint (a conversion that
//! wraps or clips, an accumulator that overflows, a float that saturates into a result)
//! `run_words_checked` reports beside the board's words, and `run` refuses with
//! `EmuError::Range`, naming i-particle, node and what to do.
//!
//! Units used below (`gravity_g5` at its demo scaling, xsize and mmin the host
//! parameters): positions are `fix(32)` of `x * 2^32 / xsize`, so one position unit is
//! `xsize 2^-32` and a difference wraps at `xsize / 2`; masses are `log(17, 8)` of
//! `m 2^95.38 / mmin`, whose field holds `1 <= v < 2^128`, so `m / mmin` must lie in
//! `[2^-95.38, 2^32.62)`; the force unit is `u_F = 2^-0.38 mmin / xsize^2`
//! (emu/bias.md), every pair term is converted to a 57-bit sign-magnitude integer
//! (`|term| < 2^56 u_F`) and summed in 64-bit two's complement (`|sum| < 2^63 u_F`).

// Index loops mirror the formulas (particle i, component c); EmuError is returned
// unboxed as pgr::emu does, so that tests can match on it.
#![allow(clippy::needless_range_loop, clippy::result_large_err)]

mod emu_common;

use emu_common::*;
use pgr::ConvertError;
use pgr::emu::{EmuError, Emulator, Evaluator, HostArrays, RangeKind, RangeReport, RunOutput};
use pgr::ir::Role;

const GRAVITY: [&str; 3] = ["gravity_g5", "gravity_lns17", "gravity_f32"];

/// Run with both evaluators, assert they agree bit for bit, return the output.
fn run_both(
    emu: &Emulator,
    i: &HostArrays,
    j: &HostArrays,
    params: &[(String, f64)],
) -> Result<RunOutput, EmuError> {
    let params = emu.params(params)?;
    let r = emu.run(i, j, &params, Evaluator::Reference);
    let f = emu.run(
        i,
        j,
        &params,
        Evaluator::Fast {
            threads: 2,
            block: 3,
        },
    );
    assert_eq!(r, f, "fast and reference evaluators differ");
    r
}

/// The board's run with both evaluators (`run_words_checked`): words and range reports
/// equal; the decoded host values and the report.
fn board(
    emu: &Emulator,
    i: &HostArrays,
    j: &HostArrays,
    params: &[(String, f64)],
) -> (RunOutput, RangeReport) {
    let params = emu.params(params).unwrap();
    let iw = emu.encode(Role::I, i, &params).unwrap();
    let jw = emu.encode(Role::J, j, &params).unwrap();
    let r = emu
        .run_words_checked(&iw, &jw, Evaluator::Reference)
        .unwrap();
    let f = emu
        .run_words_checked(
            &iw,
            &jw,
            Evaluator::Fast {
                threads: 2,
                block: 3,
            },
        )
        .unwrap();
    assert_eq!(
        r, f,
        "fast and reference evaluators differ (words or report)"
    );
    let host = emu.decode(&r.0, &params).unwrap();
    (RunOutput { host, words: r.0 }, r.1)
}

/// The names of the nodes of a report's events.
fn event_nodes(emu: &Emulator, r: &RangeReport) -> Vec<String> {
    r.events
        .iter()
        .map(|e| emu.pipeline().nodes[e.node].name())
        .collect()
}

/// A range error of `kind` at a node whose name starts with `node`, for i-particle 0.
fn assert_range(r: Result<RunOutput, EmuError>, kind: RangeKind, node: &str, what: &str) {
    match r {
        Err(EmuError::Range {
            kind: k,
            node: n,
            i_particle: 0,
            ..
        }) if k == kind && n.starts_with(node) => {}
        other => panic!("{what}: expected a {kind:?} error at `{node}`, got {other:?}"),
    }
}

fn one(x: [f64; 3]) -> Vec<f64> {
    x.to_vec()
}

fn iset(x: Vec<f64>, eps2: f64) -> HostArrays {
    HostArrays::new(x.len() / 3)
        .with("x", x)
        .with("eps2", vec![eps2])
}

fn jset(x: Vec<f64>, m: Vec<f64>) -> HostArrays {
    HostArrays::new(m.len()).with("x", x).with("m", m)
}

fn emu_of(name: &str) -> Emulator {
    emulator(&pipeline(name, &[]))
}

#[test]
fn coincident_particles_with_and_without_softening() {
    // Correct: a particle exerts no force on one at the same place (the direction is
    // undefined, the softened force m r / (r^2 + eps^2)^(3/2) is 0 at r = 0). With
    // eps > 0 the potential has the finite self term m / eps (GRAPE-5's convention); with
    // eps = 0 it is infinite, and the pipelines document that the pair contributes 0
    // (the zero separation is a log zero in g5, every product with it a zero).
    for name in GRAVITY {
        let emu = emu_of(name);
        for eps2 in [1e-4, 0.0] {
            let x = one([0.125, -0.25, 0.0625]);
            let out = run_both(&emu, &iset(x.clone(), eps2), &jset(x, vec![0.5]), &[])
                .unwrap_or_else(|e| panic!("{name} eps2 {eps2}: {e}"));
            assert!(
                out.host.values["a"].iter().all(|&a| a == 0.0),
                "{name} eps2 {eps2}: self force {:?}",
                out.host.values["a"]
            );
            if let Some(p) = out.host.values.get("p") {
                if eps2 > 0.0 {
                    let exact = 0.5 / eps2.sqrt();
                    let rel = (p[0] - exact) / exact;
                    // The pair potential's worst case (emu_accuracy.rs): 2.5e-2.
                    assert!(
                        rel.abs() < 2.5e-2,
                        "{name}: self potential {} vs {exact}",
                        p[0]
                    );
                } else {
                    assert_eq!(p[0], 0.0, "{name}: eps = 0 self potential");
                }
            }
        }
    }
}

#[test]
fn unsoftened_pairs_are_correct_down_to_the_term_limit() {
    // eps = 0 in general: correct to the pair bound (2.5e-2, emu_accuracy.rs) as long as
    // the pair term fits the 57-bit conversion: m/r^2 < 2^56 u_F, that is
    // r > xsize sqrt(m / mmin) 2^-27.81 (g5). With m = mmin and xsize 2: r > 2^-26.81,
    // about 18.3 position units. Pairs at 19 .. 2^20 units are checked here. The
    // potential's term, (m/mmin) 2^43.38 / n at n units (device m / r times 2^NEXADP =
    // 2^-52), stays below its limit 2^56 u_P down to (m/mmin) 2^-12.62 units: no event.
    let emu = emu_of("gravity_g5");
    let (xsize, mmin) = (2.0, 1e-2);
    for n in [19.0, 24.0, 64.0, 1024.0, 16384.0, 1048576.0] {
        let r = n * xsize * 2f64.powi(-32);
        let i = iset(one([0.0, 0.0, 0.0]), 0.0);
        let j = jset(one([r, 0.0, 0.0]), vec![mmin]);
        let host = run_both(&emu, &i, &j, &[])
            .unwrap_or_else(|e| panic!("r = {n} units: {e}"))
            .host;
        let exact = mmin / (r * r);
        let a = host.values["a"][0];
        assert!(
            ((a - exact) / exact).abs() < 2.5e-2,
            "r = {n} units: a {a:e} vs {exact:e}"
        );
        let exact_p = mmin / r;
        let p = host.values["p"][0];
        assert!(
            ((p - exact_p) / exact_p).abs() < 2.5e-2,
            "r = {n} units: p {p:e} vs {exact_p:e}"
        );
    }
}

#[test]
fn unsoftened_pair_beyond_the_term_limit_is_refused_or_saturated() {
    // Correct: either an error (the host knows xsize, mmin, eps and could refuse) or a
    // value no smaller than the largest representable term, with the right sign; never a
    // wrapped value. The exact force of mass mmin at one position unit is
    // mmin / (xsize 2^-32)^2 = 2^64 mmin / xsize^2 = 2^64.38 u_F, beyond 2^56 u_F; at n
    // units 2^64.38 / n^2 u_F, beyond for n < 2^4.19 = 18.3. The board wraps the term
    // (its words are garbage); `run` refuses, naming the force conversion `ffx[0]`.
    let emu = emu_of("gravity_g5");
    let (xsize, mmin) = (2.0, 1e-2);
    for units in [1.0, 4.0, 16.0, 18.0] {
        let r = units * xsize * 2f64.powi(-32);
        let i = iset(one([0.0, 0.0, 0.0]), 0.0);
        let j = jset(one([r, 0.0, 0.0]), vec![mmin]);
        let out = run_both(&emu, &i, &j, &[]);
        if let Err(e) = &out {
            let msg = e.to_string();
            assert!(msg.contains("ffx[0]") && msg.contains("eps > 0"), "{msg}");
        }
        assert_range(
            out,
            RangeKind::FixConversionOverflow,
            "ffx[0]",
            &format!("{units} units"),
        );
        let (_, report) = board(&emu, &i, &j, &[]);
        assert_eq!(report.events.len(), 1);
        assert_eq!(report.events[0].j, Some(0));
    }
}

#[test]
fn g5_potential_term_limit_is_refused() {
    // The potential term of gravity_g5, (m/mmin) 2^43.38 / n at n position units (r
    // including eps), passes 2^56 (the 57-bit conversion) for (m/mmin)/n > 2^12.62. A pair
    // reaches the force's limit first, but the self term of a particle among the
    // j-particles has no force: m = 2^30 mmin with eps = 2^16 units gives 2^57.38 u_P:
    // refused, naming `fp`; with eps = 2^18 units, 2^55.38 u_P: p = m / eps to the pair
    // bound.
    let emu = emu_of("gravity_g5");
    let (xsize, mmin) = (2.0, 1e-2);
    let m = 2f64.powi(30) * mmin;
    for units in [2f64.powi(16), 2f64.powi(18)] {
        let eps = units * xsize * 2f64.powi(-32);
        let i = iset(one([0.1, 0.0, 0.0]), eps * eps);
        let j = jset(one([0.1, 0.0, 0.0]), vec![m]);
        let out = run_both(&emu, &i, &j, &[]);
        if units < 2f64.powi(17) {
            assert_range(out, RangeKind::FixConversionOverflow, "fp", "potential");
        } else {
            let host = out.unwrap().host;
            let (p, exact) = (host.values["p"][0], m / eps);
            assert!(((p - exact) / exact).abs() < 2.5e-2, "p {p:e} vs {exact:e}");
            assert_eq!(host.values["a"][..3], [0.0; 3], "self force");
        }
    }
}

#[test]
fn a_particle_far_outside_the_range_is_refused_by_name() {
    // Correct: an error naming role, particle, host variable and element.
    let cases: [(&str, f64); 3] = [
        ("gravity_g5", 1.0),    // xsize 2: fix(32) holds [-1, 1)
        ("gravity_lns17", 3.0), // [xmin, xmax) = [-3, 3)
        ("gravity_f32", 1e39),  // beyond float(8, 23)'s largest magnitude, (2 - 2^-23) 2^127
    ];
    for (name, bad) in cases {
        let emu = emu_of(name);
        let good = one([0.0, 0.0, 0.0]);
        let mut far = vec![0.0; 9];
        far[7] = bad; // particle 2, y
        let e = run_both(
            &emu,
            &iset(good.clone(), 1e-4),
            &jset(far.clone(), vec![1.0; 3]),
            &[],
        )
        .expect_err("a position outside the range must be refused");
        match &e {
            EmuError::Convert {
                role: "j",
                host,
                particle: 2,
                source: ConvertError::OutOfRange { .. },
                ..
            } if host == "x[1]" => {}
            other => panic!("{name}: unexpected {other:?}"),
        }
        let msg = e.to_string();
        assert!(msg.contains("particle 2") && msg.contains("x[1]"), "{msg}");
        let e = run_both(&emu, &iset(far, 1e-4), &jset(good, vec![1.0]), &[])
            .expect_err("an i position outside the range must be refused");
        assert!(
            matches!(&e, EmuError::Convert { role: "i", particle: 2, host, .. } if host == "x[1]"),
            "{name}: {e:?}"
        );
        // Far but representable in f32, 1e6 (r^2 = 1e12 is far from overflowing): the
        // force 1e-12 is below the accumulator unit 2^-39 = 1.8e-12, so 0 or one unit.
        if name == "gravity_f32" {
            let mut x = vec![0.0; 6];
            x[3] = 1e6;
            let out = run_both(
                &emu,
                &iset(one([0.0; 3]), 0.0),
                &jset(x, vec![1.0, 1.0]),
                &[],
            )
            .unwrap();
            let a = out.host.values["a"][0];
            assert!((a - 1e-12).abs() <= 2f64.powi(-39), "{a:e}");
        }
    }
}

#[test]
fn f32_far_particle_gives_no_force() {
    // Correct: a unit mass at 1e30 exerts 1e-60, i.e. 0 in the accumulator (unit 2^-39);
    // or an error. Positions up to (2 - 2^-23) 2^127 are accepted by the conversion. The
    // board's dx^2 saturates and its force is 2.9e-9; `run` refuses, naming `x2[0]`.
    let emu = emu_of("gravity_f32");
    let mut x = vec![0.0; 3];
    x[0] = 1e30;
    let (i, j) = (iset(one([0.0; 3]), 0.0), jset(x, vec![1.0]));
    let (out, report) = board(&emu, &i, &j, &[]);
    assert!(
        out.host.values["a"][0].abs() > 1e-9,
        "the board's force changed"
    );
    assert_eq!(event_nodes(&emu, &report), ["x2[0]"]);
    let out = run_both(&emu, &i, &j, &[]);
    assert_range(out, RangeKind::FloatSaturation, "x2[0]", "far particle");
    // At 1e18, r^3 = 1e54 saturates too, but the board's term 1/max 2^39 1e18 = 1.6e-9
    // accumulator units truncates to 0, as the exact 1e-36 does: no event, no error.
    let mut x = vec![0.0; 3];
    x[0] = 1e18;
    let o = run_both(&emu, &i, &jset(x, vec![1.0]), &[]).unwrap();
    assert_eq!(o.host.values["a"][0], 0.0);
}

#[test]
fn zero_mass_exerts_exactly_no_force() {
    // Correct: a zero mass adds exactly nothing: the run with it equals the run without
    // it, bit for bit (the log formats encode 0 as the zero pattern, not as a logarithm;
    // float has an exact zero). Its own force (as an i-particle) is the normal one.
    let mut rng = Rng(5);
    for name in GRAVITY {
        let emu = emu_of(name);
        let x = rng.vec(3 * 5, -0.4, 0.4);
        let m = vec![1.0, 2.0, 0.0, 1.5, 0.0];
        let i = iset(x.clone(), 1e-4);
        let with = run_both(&emu, &i, &jset(x.clone(), m.clone()), &[]).unwrap();
        let keep = [0usize, 1, 3];
        let xk: Vec<f64> = keep
            .iter()
            .flat_map(|&k| x[3 * k..3 * k + 3].to_vec())
            .collect();
        let mk: Vec<f64> = keep.iter().map(|&k| m[k]).collect();
        let without = run_both(&emu, &i, &jset(xk, mk), &[]).unwrap();
        assert_eq!(
            with.words, without.words,
            "{name}: a zero mass changed the sums"
        );
        let only_zero = run_both(&emu, &i, &jset(x[..3].to_vec(), vec![0.0]), &[]).unwrap();
        assert!(only_zero.words.words.iter().all(|&w| w == 0), "{name}");
    }
}

#[test]
fn mass_ratios_the_log_field_and_the_accumulator() {
    // The usable mass range of g5/lns17 is m / mmin in [2^-95.38, 2^32.62): beyond it the
    // conversion must refuse (Underflow / OutOfRange), inside it the value is taken. The
    // accumulator is exact integer arithmetic, so heavy and light contributions add
    // exactly: a light particle's force survives next to a heavy one up to the total's
    // range 2^63 u_F; what is lost is only what is below u_F per term.
    for name in ["gravity_g5", "gravity_lns17"] {
        let emu = emu_of(name);
        let mmin = 1e-2;
        let p = [("mmin".to_string(), mmin)];
        let i = iset(one([0.0, 0.0, 0.0]), 1e-4);
        for ratio in [1e10, 2f64.powf(32.63)] {
            let e = run_both(
                &emu,
                &i,
                &jset(one([0.5, 0.0, 0.0]), vec![ratio * mmin]),
                &p,
            )
            .expect_err("m / mmin beyond 2^32.62 must be refused");
            assert!(
                matches!(&e, EmuError::Convert { host, particle: 0, .. } if host == "m"),
                "{name}: {e:?}"
            );
        }
        let e = run_both(
            &emu,
            &i,
            &jset(one([0.5, 0.0, 0.0]), vec![1e-30 * mmin]),
            &p,
        )
        .expect_err("m / mmin below 2^-95.38 must be refused");
        assert!(
            matches!(
                &e,
                EmuError::Convert {
                    source: ConvertError::Underflow { .. },
                    ..
                }
            ),
            "{name}: {e:?}"
        );
        // Ratios 1e-10 .. 1e9: each alone within the pair bound where resolved, and the
        // sum of all equal to the sum of the separate runs' words (exact accumulation).
        let ratios = [1e-10, 1e-5, 1.0, 1e5, 1e9];
        let xs: Vec<f64> = (0..ratios.len())
            .flat_map(|k| [0.1 + 0.05 * k as f64, 0.02 * k as f64, 0.0])
            .collect();
        let ms: Vec<f64> = ratios.iter().map(|r| r * mmin).collect();
        // Every term within range (g5's potential of the heaviest, m / mmin = 1e9 at r ~
        // 0.3: (m/mmin) 2^43.38 / n ~ 2^44 u_P): no event.
        let (all, report) = board(&emu, &i, &jset(xs.clone(), ms.clone()), &p);
        assert!(report.is_empty(), "{name}: {report:?}");
        let mut sum = [0i128; 3];
        for k in 0..ratios.len() {
            let (o, report) = board(
                &emu,
                &i,
                &jset(xs[3 * k..3 * k + 3].to_vec(), vec![ms[k]]),
                &p,
            );
            assert!(report.is_empty(), "{name}: {report:?}");
            for c in 0..3 {
                sum[c] += o.words.words[c] as u64 as i64 as i128;
            }
            let (dx, dy) = (xs[3 * k], xs[3 * k + 1]);
            let r2 = dx * dx + dy * dy + 1e-4;
            let exact = ms[k] * dx / (r2 * r2.sqrt());
            let a = o.host.values["a"][0];
            // The accumulator unit u_F in host units (`2^-0.38 mmin / xsize^2` for g5 at
            // xsize 2; lns17's force is read back as sum * xsize^2 2^-23 / mscale at xsize 6).
            let unit = if name == "gravity_g5" {
                2f64.powf(-0.38) * mmin / 4.0
            } else {
                2f64.powf(-8.38) * mmin / 36.0
            };
            // The board's result is a whole number of units: the word (one term here;
            // the read-back scale is negative, so the word's sign is the opposite).
            let count = -(o.words.words[0] as u64 as i64) as f64;
            assert!(
                (a - count * unit).abs() <= 1e-12 * a.abs(),
                "{name}: {a:e} is not the word {count} times the unit {unit:e}"
            );
            let want = exact / unit;
            eprintln!(
                "{name}: m/mmin {:.0e}: a {a:.6e} exact {exact:.6e}: {count} units of \
                 {unit:.1e}, exact {want:.4e} units",
                ratios[k]
            );
            if want < 1.0 {
                // Below one unit the result is a fixed count, not "within one unit" (one
                // unit is 1.9e7 times the exact force at m/mmin = 1e-10). g5: pg_conv_ltof
                // keeps the integer part of the term, 0. lns17: the force is divided by
                // 2^23 in the log domain by SDIV, which clamps at log 0, i.e. at the value
                // 1 (the non-zero flag stays set): a non-zero term never comes out below one
                // unit, so 1.2e-4 of a unit (at 1e-10) and 2e-3 alike give one unit.
                let expected = if name == "gravity_g5" { 0.0 } else { 1.0 };
                assert_eq!(
                    count, expected,
                    "{name} m/mmin {:e}: {count} units where {want:.2e} is exact",
                    ratios[k]
                );
            } else {
                // Resolved: within the pair bound (2.5e-2, the documented worst-case sum of
                // a pair's roundings, emu_accuracy.rs) plus the one unit that ltof's
                // truncation of the fraction can lose.
                assert!(
                    (count - want).abs() <= 2.5e-2 * want + 1.0,
                    "{name} m/mmin {:e}: {count} units vs {want:.4e}",
                    ratios[k]
                );
            }
        }
        for c in 0..3 {
            assert_eq!(all.words.words[c] as u64 as i64 as i128, sum[c], "{name}");
        }
    }
}

#[test]
fn separations_just_under_half_the_range_are_correct() {
    // g5 at xsize 2: positions in [-1, 1), differences wrap at 1 (2^31 units). At
    // 1 - 2^-20 the pair is still correct.
    let emu = emu_of("gravity_g5");
    let d = 1.0 - 2f64.powi(-20);
    let out = run_both(
        &emu,
        &iset(one([-0.5, 0.0, 0.0]), 0.0),
        &jset(one([-0.5 + d, 0.0, 0.0]), vec![1.0]),
        &[],
    )
    .unwrap();
    let a = out.host.values["a"][0];
    assert!(((a - 1.0 / (d * d)) * d * d).abs() < 2.5e-2, "{a}");
}

#[test]
fn separations_beyond_half_the_range_wrap_on_the_board() {
    // The board (and `run_words`, which models it) wraps the 32-bit difference: a
    // separation d >= xsize / 2 acts as d - xsize, the nearest periodic image. The force of
    // a particle at +0.6 on one at -0.6 (d = 1.2) comes out as that of one at d = -0.8.
    // The host-level `run` refuses such a run (next test).
    let emu = emu_of("gravity_g5");
    let params = emu.params(&[]).unwrap();
    let i = emu
        .encode(Role::I, &iset(one([-0.6, 0.0, 0.0]), 0.0), &params)
        .unwrap();
    let j = emu
        .encode(Role::J, &jset(one([0.6, 0.0, 0.0]), vec![1.0]), &params)
        .unwrap();
    let r = emu.run_words(&i, &j, Evaluator::Reference).unwrap();
    let f = emu.run_words(&i, &j, Evaluator::fast()).unwrap();
    assert_eq!(r, f, "fast and reference evaluators differ");
    let a = emu.decode(&r, &params).unwrap().values["a"][0];
    let image = -1.0 / (0.8 * 0.8);
    assert!(
        ((a - image) / image).abs() < 2.5e-2,
        "{a} vs the image's {image}"
    );
    assert!(matches!(
        emu.check_differences(&i, &j),
        Err(EmuError::WrappedDifference { .. })
    ));
}

#[test]
fn separations_beyond_half_the_range_are_refused() {
    // Correct for an open system: an error naming the pair (the host checks that the i- and
    // j-positions span less than half the range per axis).
    for (name, a, b) in [("gravity_g5", -0.6, 0.6), ("gravity_lns17", -2.0, 2.0)] {
        let emu = emu_of(name);
        let r = run_both(
            &emu,
            &iset(one([a, 0.0, 0.0]), 0.0),
            &jset(one([b, 0.0, 0.0]), vec![1.0]),
            &[],
        );
        match r {
            Err(EmuError::WrappedDifference {
                node,
                i_particle: 0,
                j_particle: 0,
                bits: 32,
                ..
            }) => assert_eq!(node, "xij[0]", "{name}"),
            other => panic!("{name}: a wrapped separation was not refused: {other:?}"),
        }
    }
    // Just under half the range on every axis is accepted (the previous test's pair).
    let emu = emu_of("gravity_g5");
    let d = 1.0 - 2f64.powi(-20);
    assert!(
        run_both(
            &emu,
            &iset(one([-0.5, -0.5, -0.5]), 0.0),
            &jset(one([-0.5 + d, -0.5 + d, -0.5 + d]), vec![1.0]),
            &[],
        )
        .is_ok()
    );
}

#[test]
fn f32_forces_beyond_the_accumulator_range_are_refused() {
    // Correct: an error or a saturated sum flagged as such. A pair of mass 1 at 1e-3
    // exerts 1e6, beyond the largest term 2^56 2^-39 = 2^17 = 131072.
    let emu = emu_of("gravity_f32");
    let out = run_both(
        &emu,
        &iset(one([0.0, 0.0, 0.0]), 0.0),
        &jset(one([1e-3, 0.0, 0.0]), vec![1.0]),
        &[],
    );
    assert_range(
        out,
        RangeKind::ConversionSaturation,
        "sx[0]",
        "a term beyond 2^17",
    );
    // The sum's range, 2^63 2^-39 = 2^24: 200 pairs of 1e5 each (2e7 > 1.7e7) wrap the
    // 64-bit sum without clipping any term: an accumulator overflow.
    let n = 200;
    let r = 10f64.powf(-2.5);
    let x: Vec<f64> = (0..n).flat_map(|_| [r, 0.0, 0.0]).collect();
    let (i, j) = (iset(one([0.0; 3]), 0.0), jset(x, vec![1.0; n]));
    let out = run_both(&emu, &i, &j, &[]);
    assert_range(
        out,
        RangeKind::AccumulatorOverflow,
        "sx[0]",
        "a sum beyond 2^24",
    );
    let (_, report) = board(&emu, &i, &j, &[]);
    assert_eq!(report.events[0].j, None, "an end-of-sum event");
    // 160 of them (1.6e7 < 2^24 = 1.68e7) are correct.
    let x: Vec<f64> = (0..160).flat_map(|_| [r, 0.0, 0.0]).collect();
    let o = run_both(&emu, &i, &jset(x, vec![1.0; 160]), &[]).unwrap();
    let a = o.host.values["a"][0];
    assert!(((a - 1.6e7) / 1.6e7).abs() < 1e-5, "{a:e}");
}

#[test]
fn f32_term_saturation_is_at_two_to_the_seventeen() {
    // The board's words for the test above: the term saturates at (2^56 - 1) 2^-39, just
    // under 2^17, and the report says so.
    let emu = emu_of("gravity_f32");
    let (out, report) = board(
        &emu,
        &iset(one([0.0, 0.0, 0.0]), 0.0),
        &jset(one([1e-3, 0.0, 0.0]), vec![1.0]),
        &[],
    );
    assert_eq!(event_nodes(&emu, &report), ["sx[0]"]);
    assert_eq!(report.events[0].kind, RangeKind::ConversionSaturation);
    let a = out.host.values["a"][0];
    assert_eq!(a, ((1u64 << 56) - 1) as f64 * 2f64.powi(-39), "{a:e}");
}

#[test]
fn g5_accumulator_overflow_is_refused() {
    // 200 j-particles of m = 2^32 mmin (inside the log field) at r = xsize 2^-11.75 from
    // the i-particle: each term 2^0.38 2^32 2^23.5 = 2^55.88 u_F fits the 57-bit
    // conversion, the sum 200 * 2^55.88 = 2^63.5 u_F does not fit 64 bits. Correct: an
    // error, or the exact 200 m / r^2 to the pair bound. The potential's terms (2^32
    // 2^43.38 / 2^20.25 = 2^55.13 u_P) and their sum (2^62.77) fit: only the force
    // accumulator overflows, and that is what is refused.
    let (xsize, mmin): (f64, f64) = (2.0, 1e-2);
    let r = xsize * 2f64.powf(-11.75);
    let n = 200;
    let m = 2f64.powi(32) * mmin;
    let x: Vec<f64> = (0..n).flat_map(|_| [r, 0.0, 0.0]).collect();
    let (i, j) = (iset(one([0.0; 3]), 0.0), jset(x, vec![m; n]));
    let emu = emu_of("gravity_g5");
    let out = run_both(&emu, &i, &j, &[]);
    if let Err(e) = &out {
        assert!(e.to_string().contains("sx[0]"), "{e}");
    }
    assert_range(out, RangeKind::AccumulatorOverflow, "sx[0]", "g5");
    let (out, report) = board(&emu, &i, &j, &[]);
    assert_eq!((report.events.len(), report.events[0].j), (1, None));
    // The board's wrapped sum is indeed wrong (negative).
    let a = out.host.values["a"][0];
    assert!(a < 0.0, "{a:e}");
}

#[test]
fn g5_accumulator_holds_just_under_its_range() {
    // The same with 120 terms: 120 * 2^55.88 = 2^62.79 u_F < 2^63: correct.
    let emu = emu_of("gravity_g5");
    let (xsize, mmin): (f64, f64) = (2.0, 1e-2);
    let r = xsize * 2f64.powf(-11.75);
    let n = 120;
    let m = 2f64.powi(32) * mmin;
    let x: Vec<f64> = (0..n).flat_map(|_| [r, 0.0, 0.0]).collect();
    let o = run_both(&emu, &iset(one([0.0; 3]), 0.0), &jset(x, vec![m; n]), &[]).unwrap();
    let a = o.host.values["a"][0];
    let exact = n as f64 * m / (r * r);
    assert!(
        ((a - exact) / exact).abs() < 2.5e-2,
        "a = {a:e}, exact {exact:e}"
    );
}
