//! Total-force and potential error distributions of the three gravity pipelines against
//! float64 computed here: N = 512 particles of a truncated Plummer sphere, all pairs, every
//! i-particle against every j-particle (itself included, as on the board).
//!
//! Measured figures are printed with `--nocapture` and tabulated in `docs/accuracy.md`.
//!
//! # The bounds and where they come from
//!
//! Write the emulated pair force as `F_ij (1 + d_ij)` plus a conversion residue `r_ij`
//! (the truncation of `pg_conv_ltof` / `pg_float_fixaccum` to the accumulator unit `u_F`,
//! `|r_ij| < u_F` per component). The error of the total force of particle i is then
//! `sum_j d_ij F_ij + sum_j r_ij`, and by Cauchy-Schwarz
//! `|sum_j d_ij F_ij| <= sqrt(sum_j w_ij d_ij^2) * S_i` with `S_i = sum_j |F_ij|` and the
//! weights `w_ij = |F_ij| / S_i`. So the *normalised* error
//! `e_i = |a_emu - a_f64| / S_i` is bounded by
//!
//! * every pair's worst case: `e_i <= max |d| + N sqrt(3) u_F / S_i`;
//! * on average by the weighted rms of `d` (flat over separations, `emu_accuracy.rs`), so
//!   `rms_i e_i <= rms d` plus the residue.
//!
//! The pair figures are those derived in `emu_accuracy.rs` from the unit error table of
//! `pgr::prim::log`: `log(17, 8)` pipelines rms `d` below 4e-3, every pair below 2.5e-2;
//! `float(8, 23)` about 12 roundings of `2^-24` on the path to `r^-3 m dx` (four for `r^2`,
//! weighted 1.5 by the power -3/2, sqrt, two products, the reciprocal, the mass and the
//! `dx` products), worst case `12 * 2^-24 = 7.2e-7`, rms well below; we assert 5e-7 as the
//! pairwise test does. The bias (mean signed relative error of `|a_i|`) is part of `d`
//! and bounded by its rms. The relative error of `|a_i|` itself is `e_i * S_i / |a_i|`: at
//! the centre of the sphere `|a_i| << S_i` (the pulls cancel), so its quantiles are printed
//! and bounded only through the normalised error.
//!
//! The potential terms are all positive (`S_i = p_i`), so the normalised error is the
//! relative error; the pairwise test bounds the potential's pair rms by 3e-3.

// Index loops mirror the formulas (particle i, component c); EmuError is returned
// unboxed as pgr::emu does, so that tests can match on it.
#![allow(clippy::needless_range_loop, clippy::result_large_err)]

mod emu_common;

use emu_common::*;
use pgr::emu::{Evaluator, HostArrays};

/// Particles of a Plummer sphere (scale radius `a`, total mass 1, equal masses), radii
/// truncated below `rmax`, positions rounded to multiples of 2^-24 so that they are exact
/// in `fix(32)` at xsize 2 and in `float(8, 23)`: the test measures the arithmetic.
fn plummer(n: usize, a: f64, rmax: f64, seed: u64) -> (Vec<f64>, Vec<f64>) {
    let mut rng = Rng(seed);
    let mut x = Vec::with_capacity(3 * n);
    while x.len() < 3 * n {
        // The cumulative mass of a Plummer sphere: M(r) = r^3 / (r^2 + a^2)^(3/2).
        let u: f64 = rng.range(1e-6, 1.0);
        let r = a / (u.powf(-2.0 / 3.0) - 1.0).sqrt();
        if r >= rmax {
            continue;
        }
        let (z, phi) = (rng.range(-1.0, 1.0), rng.range(0.0, std::f64::consts::TAU));
        let s = (1.0 - z * z).sqrt();
        for c in [s * phi.cos(), s * phi.sin(), z] {
            x.push((r * c * (1u64 << 24) as f64).round() / (1u64 << 24) as f64);
        }
    }
    (x, vec![1.0 / n as f64; n])
}

/// Sorted-sample quantile.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let k = ((sorted.len() as f64 - 1.0) * q).round() as usize;
    sorted[k.min(sorted.len() - 1)]
}

struct Dist {
    rms: f64,
    q50: f64,
    q90: f64,
    q99: f64,
    max: f64,
}

fn dist(v: &[f64]) -> Dist {
    let mut s: Vec<f64> = v.iter().map(|e| e.abs()).collect();
    s.sort_by(f64::total_cmp);
    Dist {
        rms: (v.iter().map(|e| e * e).sum::<f64>() / v.len() as f64).sqrt(),
        q50: quantile(&s, 0.5),
        q90: quantile(&s, 0.9),
        q99: quantile(&s, 0.99),
        max: s[s.len() - 1],
    }
}

fn show(name: &str, what: &str, d: &Dist) {
    eprintln!(
        "{name:14} {what:28} rms {:.3e}  q50 {:.3e}  q90 {:.3e}  q99 {:.3e}  max {:.3e}",
        d.rms, d.q50, d.q90, d.q99, d.max
    );
}

struct Totals {
    /// Normalised force error e_i = |da_i| / S_i.
    norm: Vec<f64>,
    /// Relative error of |a_i| (signed).
    mag: Vec<f64>,
    /// Relative error of the potential (signed), if any.
    pot: Vec<f64>,
    /// The accumulator's residue bound of each particle, N sqrt(3) u_F / S_i.
    residue: Vec<f64>,
    /// `N sqrt(3) u_F`, the residue of one total force in host units.
    unit_residue: f64,
    /// The device and the float64 total forces.
    a: Vec<[f64; 3]>,
    exact: Vec<[f64; 3]>,
}

impl Totals {
    /// The mean signed relative force error, force-weighted:
    /// `b = sum_i (a_i - e_i) . e_i / sum_i |e_i|^2` (a scale error of the forces; noise
    /// in `a_i` averages out instead of adding to `|a_i|` as in the mean of the relative
    /// `|a_i|` error, and particles whose pulls cancel do not dominate), and its standard
    /// error over the particles: `b = sum_i w_i c_i / sum_i w_i` with `w_i = |e_i|^2`,
    /// `c_i = (a_i - e_i) . e_i / |e_i|^2`, `se = sqrt(sum_i w_i^2 (c_i - b)^2) / sum_i w_i`.
    fn force_bias(&self) -> (f64, f64) {
        weighted_bias(&self.a, &self.exact)
    }

    /// The mean signed relative error of the potential and its standard error.
    fn potential_bias(&self) -> (f64, f64) {
        mean_se(&self.pot)
    }
}

/// [`Totals::force_bias`] of device forces `a` against exact `e`.
fn weighted_bias(a: &[[f64; 3]], e: &[[f64; 3]]) -> (f64, f64) {
    let w: Vec<f64> = e.iter().map(|e| e.iter().map(|v| v * v).sum()).collect();
    let c: Vec<f64> = a
        .iter()
        .zip(e)
        .zip(&w)
        .map(|((a, e), &w)| (0..3).map(|k| (a[k] - e[k]) * e[k]).sum::<f64>() / w)
        .collect();
    let sw: f64 = w.iter().sum();
    let b = w.iter().zip(&c).map(|(w, c)| w * c).sum::<f64>() / sw;
    let se = w
        .iter()
        .zip(&c)
        .map(|(w, c)| (w * (c - b)).powi(2))
        .sum::<f64>()
        .sqrt()
        / sw;
    (b, se)
}

/// The Euclidean norm.
fn norm(v: &[f64; 3]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// Mean and standard error of the mean.
fn mean_se(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
    (m, (var / n).sqrt())
}

const N: usize = 512;
const EPS2: f64 = 1e-4;
/// A softening on the logarithm's grid at xsize 2: `eps2 xscale^2` just above `2^48.75`,
/// exact in `log(17, 8)` after either pipeline's conversion (`EPS2 = 1e-4` is `2^(12470.35 /
/// 256)` there: the board's eps^2 is 0.35 ulp, or 9.5e-4, low with either conversion; a
/// slightly different softening rather than an arithmetic error, but it moves the
/// potential of this Plummer set by about -8e-5).
const EPS2_GRID: f64 = 1.026_484_881_902e-4;

/// Run `name` on the Plummer set and compare with float64. `u_f`: the force accumulator's
/// unit in host units.
fn totals(name: &str, params: &[(String, f64)], u_f: f64) -> Totals {
    totals_of(name, params, u_f, plummer(N, 0.1, 0.45, 2026))
}

/// A uniform ball of radius `rmax`, equal masses, positions on the 2^-24 grid.
fn uniform_ball(n: usize, rmax: f64, seed: u64) -> (Vec<f64>, Vec<f64>) {
    let mut rng = Rng(seed);
    let mut x = Vec::with_capacity(3 * n);
    while x.len() < 3 * n {
        let p = rng.vec(3, -rmax, rmax);
        if p.iter().map(|v| v * v).sum::<f64>() < rmax * rmax {
            x.extend(
                p.iter()
                    .map(|v| (v * (1u64 << 24) as f64).round() / (1u64 << 24) as f64),
            );
        }
    }
    (x, vec![1.0 / n as f64; n])
}

fn totals_of(name: &str, params: &[(String, f64)], u_f: f64, set: (Vec<f64>, Vec<f64>)) -> Totals {
    totals_eps(name, params, u_f, set, EPS2)
}

/// [`totals_of`] with the softening `eps2`.
fn totals_eps(
    name: &str,
    params: &[(String, f64)],
    u_f: f64,
    (x, m): (Vec<f64>, Vec<f64>),
    eps2: f64,
) -> Totals {
    let n = m.len();
    let p = pipeline(name, &[]);
    let emu = emulator(&p);
    let params = emu.params(params).unwrap();
    let i = HostArrays::new(n)
        .with("x", x.clone())
        .with("eps2", vec![eps2]);
    let j = HostArrays::new(n).with("x", x.clone()).with("m", m.clone());
    let out = match emu.run(&i, &j, &params, Evaluator::fast()) {
        Ok(o) => o,
        Err(e) => panic!("{name}: {e}"),
    };
    let a = &out.host.values["a"];
    let pv = out.host.values.get("p");
    let mut t = Totals {
        norm: Vec::new(),
        mag: Vec::new(),
        pot: Vec::new(),
        residue: Vec::new(),
        unit_residue: n as f64 * 3f64.sqrt() * u_f,
        a: Vec::new(),
        exact: Vec::new(),
    };
    for k in 0..n {
        let (mut f, mut s, mut pot) = ([0.0f64; 3], 0.0f64, 0.0f64);
        for jj in 0..n {
            let d: Vec<f64> = (0..3).map(|c| x[3 * jj + c] - x[3 * k + c]).collect();
            let r2 = d.iter().map(|v| v * v).sum::<f64>() + eps2;
            let w = m[jj] / (r2 * r2.sqrt());
            for c in 0..3 {
                f[c] += w * d[c];
            }
            s += w * (r2 - eps2).sqrt();
            pot += m[jj] / r2.sqrt();
        }
        let da = (0..3)
            .map(|c| (a[3 * k + c] - f[c]).powi(2))
            .sum::<f64>()
            .sqrt();
        let fm = f.iter().map(|v| v * v).sum::<f64>().sqrt();
        let am = (0..3).map(|c| a[3 * k + c].powi(2)).sum::<f64>().sqrt();
        t.norm.push(da / s);
        t.mag.push((am - fm) / fm);
        t.residue.push(n as f64 * 3f64.sqrt() * u_f / s);
        t.a.push([0, 1, 2].map(|c| a[3 * k + c]));
        t.exact.push(f);
        if let Some(pv) = pv {
            t.pot.push((pv[k] - pot) / pot);
        }
    }
    let bias = t.mag.iter().sum::<f64>() / n as f64;
    let (fb, fse) = t.force_bias();
    show(name, "normalised force |da|/S", &dist(&t.norm));
    show(name, "relative |a|", &dist(&t.mag));
    eprintln!(
        "{name:14} bias: mean signed rel. |a| {bias:+.3e}, force-weighted {fb:+.3e} (se \
         {fse:.1e}); residue bound max {:.1e}, median {:.1e}",
        t.residue.iter().copied().fold(0.0, f64::max),
        {
            let mut r = t.residue.clone();
            r.sort_by(f64::total_cmp);
            r[r.len() / 2]
        }
    );
    if !t.pot.is_empty() {
        let (pb, pse) = t.potential_bias();
        show(name, "relative potential", &dist(&t.pot));
        eprintln!("{name:14} potential bias {pb:+.3e} (se {pse:.1e})");
    }
    t
}

/// The bounds of the module docs with each particle's own residue: particle i's
/// normalised error less its residue `N sqrt(3) u_F / S_i` is at most the pair worst case,
/// and the rms over particles of that excess (0 where the error is within the residue) at
/// most the pair rms; the force-weighted bias at most the pair rms plus the weighted mean
/// residue `sum_i N sqrt(3) u_F |e_i| / sum_i |e_i|^2`.
fn check(name: &str, t: &Totals, rms_pair: f64, max_pair: f64) {
    let d = dist(&t.norm);
    assert!(d.max > 0.0, "{name}: no error at all (suspicious)");
    let excess: Vec<f64> = t
        .norm
        .iter()
        .zip(&t.residue)
        .map(|(e, r)| (e - r).max(0.0))
        .collect();
    let de = dist(&excess);
    assert!(
        de.max <= max_pair,
        "{name}: max normalised error beyond its particle's residue {:.3e} above {max_pair:.1e}",
        de.max
    );
    assert!(
        de.rms <= rms_pair,
        "{name}: rms normalised error beyond the residue {:.3e} above {rms_pair:.1e}",
        de.rms
    );
    let (b, _) = t.force_bias();
    // The residue's share of the weighted bias: |sum_i r_i . e_i| <= N sqrt(3) u_F |e_i|.
    let wres = t.unit_residue * t.exact.iter().map(norm).sum::<f64>()
        / t.exact.iter().map(|e| norm(e).powi(2)).sum::<f64>();
    eprintln!(
        "{name:14} excess over the residue: rms {:.3e}, max {:.3e}; force-weighted bias \
         {b:+.3e}, bound {:.2e}",
        de.rms,
        de.max,
        rms_pair + wres
    );
    assert!(
        b.abs() <= rms_pair + wres,
        "{name}: force-weighted bias {b:+.3e} above the pair rms {rms_pair:.1e} + {wres:.1e}"
    );
}

#[test]
fn gravity_g5_total_force_and_potential() {
    // GRAPE-5 convention: mmin is the smallest mass. u_F = 2^-0.38 mmin / xsize^2 (the
    // bias note): 2^-0.38 / 512 / 4 = 3.8e-4, against S_i of order 10..1000. At this
    // scaling many pair forces are only a few units, and `pg_conv_ltof` truncates them:
    // the bias is negative (emu/bias.md, "a second effect").
    let mmin = 1.0 / N as f64;
    let u_f = 2f64.powf(-0.38) * mmin / 4.0;
    let t = totals("gravity_g5", &[("mmin".to_string(), mmin)], u_f);
    check("gravity_g5", &t, 4e-3, 2.5e-2);
    let dp = dist(&t.pot);
    assert!(dp.rms <= 3e-3, "g5 potential rms {:.3e}", dp.rms);
    assert!(dp.max <= 2.5e-2, "g5 potential max {:.3e}", dp.max);
}

#[test]
fn gravity_g5_total_force_resolved() {
    // mmin = m / 2^14: every pair force is thousands of accumulator units, ltof's
    // truncation vanishes and the log units' bias shows: r^2 too small, forces too large
    // by +0.1 .. +0.25 % (emu/bias.md). Asserted: positive and above 5e-4.
    let mmin = 1.0 / N as f64 / 16384.0;
    let u_f = 2f64.powf(-0.38) * mmin / 4.0;
    let t = totals("gravity_g5", &[("mmin".to_string(), mmin)], u_f);
    check("gravity_g5", &t, 4e-3, 2.5e-2);
    let bias = t.mag.iter().sum::<f64>() / N as f64;
    assert!(
        bias > 5e-4,
        "g5 bias {bias:+.3e}: the documented bias vanished?"
    );
}

#[test]
fn gravity_lns17_total_force() {
    // u_F: the force is read as sum * xscale^2 2^23 / mscale with xscale 2^32 / 6 and
    // mscale 2^95.38 / mmin: u_F = 2^64 2^23 / 36 / 2^95.38 * mmin = 2^-8.38 mmin / 36.
    let mmin = 1.0 / N as f64;
    let u_f = 2f64.powf(-8.38) * mmin / 36.0;
    let t = totals("gravity_lns17", &[("mmin".to_string(), mmin)], u_f);
    check("gravity_lns17", &t, 4e-3, 2.5e-2);
}

#[test]
fn gravity_f32_total_force() {
    // u_F = 2^-39 (NEXAD 39, scale 1).
    let t = totals("gravity_f32", &[], 2f64.powi(-39));
    check("gravity_f32", &t, 5e-7, 12.0 * 2f64.powi(-24));
}

/// A pipeline with its parameters, accumulator unit and pair bounds.
type Case = (&'static str, Vec<(String, f64)>, f64, f64, f64);

#[test]
fn uniform_ball_total_forces() {
    // The same bounds on a uniform ball of radius 0.45 (no central concentration; |a|
    // grows linearly with the radius, so near the centre the pulls cancel and the plain
    // relative error of |a_i| is large while the normalised error is not).
    let mmin = 1.0 / N as f64;
    // (pipeline, host parameters, u_F, pair rms bound, pair max bound)
    let cases: [Case; 3] = [
        (
            "gravity_g5",
            vec![("mmin".to_string(), mmin / 16384.0)],
            2f64.powf(-0.38) * mmin / 16384.0 / 4.0,
            4e-3,
            2.5e-2,
        ),
        (
            "gravity_lns17",
            vec![("mmin".to_string(), mmin)],
            2f64.powf(-8.38) * mmin / 36.0,
            4e-3,
            2.5e-2,
        ),
        (
            "gravity_f32",
            vec![],
            2f64.powi(-39),
            5e-7,
            12.0 * 2f64.powi(-24),
        ),
    ];
    for (name, params, u_f, rms, max) in cases {
        eprintln!("uniform ball:");
        let t = totals_of(name, &params, u_f, uniform_ball(N, 0.45, 99));
        check(name, &t, rms, max);
    }
}

/// A Plummer sphere as [`plummer`] whose masses are spread log-uniformly over a factor
/// 2^10 (total mass 1); returns the lightest mass too. With `grid` the ratios to the
/// lightest are powers of `2^(1/256)`, so that `gravity_g5u` (whose mass scale is on the
/// logarithm's grid) holds every mass exactly: the set then measures the arithmetic, not
/// the rounding of this sample's few heaviest masses (with a spread of 2^10 the force is
/// dominated by about 0.29 N of them, whose rounding errors, rms 7.8e-4 each, leave a
/// sample-dependent 3e-5 at N = 2048 that the particles' standard error does not see).
fn plummer_spread(n: usize, seed: u64, grid: bool) -> (Vec<f64>, Vec<f64>, f64) {
    let (x, _) = plummer(n, 0.1, 0.45, seed);
    let mut rng = Rng(seed ^ 0x5eed);
    let w: Vec<f64> = (0..n)
        .map(|_| {
            let e = rng.range(0.0, 10.0);
            if grid {
                ((e * 256.0).round() / 256.0).exp2()
            } else {
                e.exp2()
            }
        })
        .collect();
    let total: f64 = w.iter().sum();
    let m: Vec<f64> = w.iter().map(|v| v / total).collect();
    let lightest = m.iter().copied().fold(f64::INFINITY, f64::min);
    (x, m, lightest)
}

/// The host parameters and the force accumulator's unit `u_F` of the three integer
/// gravity pipelines at `mmin` (xsize 2 for g5 and g5u, [-3, 3) for lns17):
/// g5 `2^-0.38 mmin / 4` (NEXAD -31), g5u `2^-8.375 mmin / 4` (NEXAD -23, masses scaled
/// by 2^95.375), lns17
/// `2^-8.38 mmin / 36`.
fn scaling(name: &str, mmin: f64) -> (Vec<(String, f64)>, f64) {
    let p = vec![("mmin".to_string(), mmin)];
    match name {
        "gravity_g5" => (p, 2f64.powf(-0.38) * mmin / 4.0),
        "gravity_g5u" => (p, 2f64.powf(-8.375) * mmin / 4.0),
        _ => (p, 2f64.powf(-8.38) * mmin / 36.0),
    }
}

/// The target of issue 14: on every set (equal masses at mmin = m, the pair forces resolved
/// with mmin = m / 2^14, a uniform ball, masses spread over 2^10 with mmin the lightest;
/// N = 512, the last two 2048 so that the standard error is small enough; eps^2 on the
/// logarithm's grid, [`EPS2_GRID`]) `gravity_g5u`'s mean signed relative force error (force-weighted,
/// [`Totals::force_bias`]) is below 1e-4 in magnitude *with two standard errors of the
/// sample to spare* (`|b| + 2 se < 1e-4`: the bound follows from the sample size, and the
/// sample resolves it), its rms normalised error is no larger than `gravity_g5`'s, and its
/// potential's mean signed error is below 1e-4 the same way. `gravity_g5`'s bias is
/// printed beside (and asserted to be resolved, above 4 se, where it is above 5e-4), and
/// `gravity_lns17`'s.
#[test]
fn gravity_g5u_is_unbiased_on_every_set() {
    let m = 1.0 / N as f64;
    let (xs, ms, lightest) = plummer_spread(2048, 77, true);
    let sets: Vec<(&str, (Vec<f64>, Vec<f64>), f64)> = vec![
        ("Plummer, mmin = m", plummer(N, 0.1, 0.45, 2026), m),
        (
            "Plummer, mmin = m / 2^14",
            plummer(N, 0.1, 0.45, 2026),
            m / 16384.0,
        ),
        (
            "uniform ball N = 2048, mmin = m",
            uniform_ball(2048, 0.45, 99),
            1.0 / 2048.0,
        ),
        (
            "Plummer N = 2048, masses over 2^10 on the grid",
            (xs, ms),
            lightest,
        ),
    ];
    eprintln!(
        "| set | pipeline | force bias (se) | rms normalised | potential bias (se) |\n|---|---|---|---|---|"
    );
    for (set, data, mmin) in sets {
        let mut rows = Vec::new();
        for name in ["gravity_g5", "gravity_g5u", "gravity_lns17"] {
            let (params, u_f) = scaling(name, mmin);
            let t = totals_eps(name, &params, u_f, data.clone(), EPS2_GRID);
            let (fb, fse) = t.force_bias();
            let rms = dist(&t.norm).rms;
            let pot = (!t.pot.is_empty()).then(|| t.potential_bias());
            rows.push((name, fb, fse, rms, pot, t));
        }
        for (name, fb, fse, rms, pot, _) in &rows {
            let p = pot.map_or("-".to_string(), |(b, se)| format!("{b:+.2e} ({se:.0e})"));
            eprintln!("| {set} | {name} | {fb:+.2e} ({fse:.0e}) | {rms:.2e} | {p} |");
        }
        let (_, g5b, g5se, g5rms, _, _) = rows[0];
        let (_, b, se, rms, pot, ref t) = rows[1];
        assert!(
            b.abs() + 2.0 * se < 1e-4,
            "{set}: g5u force bias {b:+.2e} (se {se:.1e}) not below 1e-4"
        );
        assert!(
            rms <= g5rms,
            "{set}: g5u rms {rms:.3e} above g5's {g5rms:.3e}"
        );
        let (pb, pse) = pot.expect("g5u has a potential");
        assert!(
            pb.abs() + 2.0 * pse < 1e-4,
            "{set}: g5u potential bias {pb:+.2e} (se {pse:.1e}) not below 1e-4"
        );
        check("gravity_g5u", t, 4e-3, 2.5e-2);
        if g5b.abs() > 5e-4 {
            assert!(g5b.abs() > 4.0 * g5se, "{set}: g5's bias not resolved");
        }
    }
}
