//! The two SPH stages at mantissa 16 and 23 against float64 written here from the same
//! equations (the seed's eqs. 4-13 as the PGDL files state them: cubic spline
//! `w(q) / (pi h^3)`, `h_ij = (h_i + h_j) / 2`, the viscosity of eqs. 10 and 13 on
//! approaching pairs only, `(0.1 h_ij)^2` in the denominator, the switch `f_ij` of eq. 11),
//! chained as a simulation step chains them. Printed with `--nocapture`; tabulated in
//! `docs/accuracy.md`.
//!
//! # The chain
//!
//! Stage 1 (`sph_density`) runs on the emulator and gives rho, `rho div v`, `rho curl v`
//! (and the neighbour count). The host derives stage 2's inputs from them in float64 with
//! an ideal-gas EOS, `P = (gamma - 1) rho u`, **gamma = 5/3**: `pr = P / rho^2`,
//! `c = sqrt(gamma P / rho)` (which depends on u only), and the switch of eq. 12,
//! `f = |div v| / (|div v| + |curl v| + 1e-4 c / h)`. Stage 2 (`sph_force`) runs on the
//! emulator with those. The float64 chain does the same from float64 stage 1. Both chains
//! see the same primary inputs (x, v, m, h, u rounded to the pipeline's `M + 1` bits) and
//! the same constants (0.01 of eq. 13 as the format holds it); what differs is the
//! pipelines' arithmetic and, for stage 2, everything stage 1 and the host conversion of
//! rho, pr, c, f did to its inputs. Sets (512 particles each): an 8^3 lattice in a
//! converging flow (h +-5 % per particle; and with one h for all), a uniform random cloud
//! with random velocities, and a contact discontinuity (density 1.5 | 0.5, pressure
//! balanced) whose sides slide past and into each other (curl v, div v < 0: the switch
//! spans 0 .. 0.72, the viscosity acts at the interface).
//!
//! # The error model, from the formats
//!
//! Every operation of the pipelines rounds to nearest even into `p = M + 1` bits, and
//! the accumulator rounds every partial sum (`pgr::prim::float` docs). The test carries a
//! float64 twin of each pipeline's pair chain, operation for operation (`density_pair`,
//! `force_pair`), and per output of particle i derives a standard deviation:
//!
//! * one rounding of a result `y` is an error of variance `ulp(y)^2 / 12` (uniform within
//!   half an ulp, `ulp(y) = 2^(floor(log2 |y|) - M)`), except where it is known exactly:
//!   an operation on format values (inputs, constants, exact differences) has its very
//!   error `rnd(y) - y`; a zero result, a product by a power of two (equal masses), the
//!   `expadd` halvings and the host's scalings of `c` and `f` by alpha / beta = 1/2 and
//!   beta = 2 (`pgr::sph::Viscosity::pipeline`) are exact;
//! * it reaches a term `t_ij` with the derivative `dt_ij / dy` (a reverse sweep over the
//!   chain's exact partial derivatives, the kernels' `dk/dq^2` included), which
//!   carries the kernels' steepness near `q = 2` and every cancellation inside a term
//!   (`v_ij . r_ij`, the cross product, `mu^2 - c' mu`);
//! * roundings of the same value at the same operation are one error (on a lattice every
//!   pair of a shell rounds the same kernel value): their derivatives add before squaring;
//!   different roundings are independent, so variances add;
//! * the accumulator's step `s_k = s_{k-1} + t_k` adds `ulp(s_k)^2 / 12`: the cancellation
//!   of the sum is in the partial sums' magnitudes (none for the first term, `0 + t`);
//! * stage 2 adds what propagates from its inputs: with `J = d out_i / d (rho, pr, c, f)_k`
//!   (all j for k = i, the pair (i, k) otherwise), and the host's derivatives of
//!   `(rho, pr, c, f)_k` by stage 1's five outputs of particle k (`d pr / d rho = -pr / rho`,
//!   the switch's by rho, div and curl), the variance of stage 1's outputs (this same model)
//!   and of the four conversions into the format (`ulp^2 / 12` each) propagate linearly,
//!   particles independent.
//!
//! With `z = (out_emu - out_f64) / sigma`, the test asserts per output, set and mantissa:
//! rms of z in [0.7, 1.4] and max |z| <= 5; for stage 2, also the propagated part alone
//! (float64 stage 2 on the emulated chain's inputs against float64, over its own sigma) in
//! the same band. Measured rms are 0.92 .. 1.09 (stage 2's propagated part 0.92 .. 1.11),
//! maxima <= 3.7. The band is tight: with two mantissa bits fewer every error is 4 times
//! larger and `sph_chain_bounds_fail_two_bits_narrower` proves the NMAN 14 and 21
//! pipelines fail it on every output (rms of z 3.7 .. 5.2; one bit fewer gave 2.0 .. 2.6,
//! measured once, not asserted). The lattice with one h for all particles shares its
//! roundings of `1/h, 1/h^2, ...` between all of them: one draw, so the rms over particles
//! is no average; it gets the max |z| and worst-case checks only.
//!
//! # The worst-case bounds
//!
//! Each output is a sum `sum_j t_ij` over the `n_i` neighbours. Each emulated term carries
//! a relative error of at most `K u` (`u = 2^-(M+1)`, `K` the rounding count along its
//! path, weighted by how the term depends on each rounded value) against its magnitude
//! with every sum inside it taken in magnitudes, and with the kernels replaced by their
//! envelopes `|k(q)| + |q^2 dk/dq^2|` (`w_env`): near `q = 2` `w ~ (2 - q)^3` falls
//! faster than its slope, so a term's relative error there is unbounded (found on the
//! discontinuity: up to 135 u against the plain magnitudes) but its error against the
//! envelope is not. `q^2 = r^2 / h^2` carries about 8 roundings. The accumulator rounds
//! each partial sum, at most `S_i` (the sum of the envelope magnitudes): to first order
//! `|out_emu - out_f64| <= (K + n_i) u S_i`, with
//!
//! * `rho`: `K = 16 + 4` (the kernel's 8 roundings on `q^2`, twice; the `h^-3` products,
//!   `m w`);
//! * `div v`, `curl v`: `K = 16 + 12` (the `h^-5` products, two more products, the dot or
//!   cross product with its sums);
//! * `a`, `du/dt`: `K = 16 + 24` (the viscosity's quotient, its means, the pressure sums),
//!   plus what propagates: `sum_k |J| |d(inputs) / d(source)| B_source` over particle k's
//!   sources, `B` stage 1's bound for its outputs and half an ulp for the conversions.
//!
//! Measured errors stay within 0.01 .. 0.11 of these bounds: they are the safety net, the
//! rms band is the tight check. The stage-1 tests below (lattice, shear, cloud) print
//! `rms(e / (sqrt(K + n) u))` with `e = |out_emu - out_f64| / S_i` (0.02 .. 0.11) and
//! assert the same z-score band as the chain tests (rms only where the set has more than
//! one h), which `sph_density_fails_two_bits_narrower` proves fails at NMAN 14 and 21.
//!
//! The neighbour count is an integer: the emulator's count must equal the float64 count
//! except for pairs so close to `q = 2` that the rounded `q^2` can land on either side
//! (within `8 * 4 * 2u` of 4).

// Index loops mirror the formulas (particle i, component c); EmuError is returned
// unboxed as pgr::emu does, so that tests can match on it.
#![allow(clippy::needless_range_loop, clippy::result_large_err)]

mod emu_common;

use emu_common::*;
use pgr::emu::{Emulator, Evaluator, HostArrays};
use std::collections::HashMap;

/// Round to `p` significant bits, nearest even (the host conversion of `float(8, p - 1)`
/// for normal values).
fn rnd(x: f64, p: i32) -> f64 {
    if x == 0.0 {
        return 0.0;
    }
    let e = ((x.abs().to_bits() >> 52) & 0x7ff) as i32 - 1023;
    let s = pow2(p - 1 - e);
    (x * s).round_ties_even() / s
}

/// `2^k` for `-1022 <= k <= 1023`, from its bits.
fn pow2(k: i32) -> f64 {
    f64::from_bits(((1023 + k) as u64) << 52)
}

fn w(q: f64) -> f64 {
    if q < 1.0 {
        1.0 - 1.5 * q * q + 0.75 * q * q * q
    } else if q < 2.0 {
        0.25 * (2.0 - q).powi(3)
    } else {
        0.0
    }
}

fn dw(q: f64) -> f64 {
    if q < 1.0 {
        -3.0 + 2.25 * q
    } else if q < 2.0 {
        -0.75 * (2.0 - q).powi(2) / q
    } else {
        0.0
    }
}

/// Stage 1's particle fields in host units, rounded to the format by [`Set::rounded`].
#[derive(Clone)]
struct Set {
    n: usize,
    x: Vec<f64>,
    v: Vec<f64>,
    m: Vec<f64>,
    h: Vec<f64>,
}

impl Set {
    fn rounded(mut self, p: i32) -> Set {
        for a in [&mut self.x, &mut self.v, &mut self.m, &mut self.h] {
            for e in a.iter_mut() {
                *e = rnd(*e, p);
            }
        }
        self
    }

    fn host(&self) -> HostArrays {
        HostArrays::new(self.n)
            .with("x", self.x.clone())
            .with("v", self.v.clone())
            .with("m", self.m.clone())
            .with("h", self.h.clone())
    }
}

fn fields(rng: &mut Rng, x: Vec<f64>, v: Vec<f64>, h: f64) -> Set {
    let n = x.len() / 3;
    Set {
        n,
        x,
        v,
        m: rng.vec(n, 0.5 / n as f64, 1.5 / n as f64),
        h: rng.vec(n, 0.9 * h, 1.1 * h),
    }
}

/// An 8^3 cubic lattice in the unit cube, spacing 1/8, h = 1.2 spacing (about 58
/// neighbours inside), with a uniform flow.
fn lattice(rng: &mut Rng) -> Set {
    let k = 8;
    let mut x = Vec::new();
    for a in 0..k {
        for b in 0..k {
            for c in 0..k {
                for e in [a, b, c] {
                    x.push((e as f64 + 0.5) / k as f64);
                }
            }
        }
    }
    let n = x.len() / 3;
    let v: Vec<f64> = (0..n).flat_map(|_| [0.3, -0.2, 0.1]).collect();
    let mut s = fields(rng, x, v, 1.2 / k as f64);
    // Equal masses and smoothing lengths: the density is uniform in the interior.
    s.m = vec![1.0 / n as f64; n];
    s.h = vec![1.2 / k as f64; n];
    s
}

/// 512 particles uniform in the unit cube with random velocities, h ~ 0.15.
fn cloud(rng: &mut Rng) -> Set {
    let n = 512;
    let x = rng.vec(3 * n, 0.0, 1.0);
    let v = rng.vec(3 * n, -1.0, 1.0);
    fields(rng, x, v, 0.15)
}

/// Per particle and output: the float64 value and the sum of the terms' magnitudes.
struct Ref {
    /// name -> (values, magnitude sums), one per particle (vector outputs flattened).
    out: Vec<(&'static str, Vec<f64>, Vec<f64>)>,
    /// Neighbour counts, and the number of pairs ambiguous at q = 2.
    nnb: Vec<f64>,
    ambiguous: Vec<f64>,
}

fn reference_density(s: &Set, u: f64) -> Ref {
    let n = s.n;
    let pi = std::f64::consts::PI;
    let mut rho = (vec![0.0; n], vec![0.0; n]);
    let mut divv = (vec![0.0; n], vec![0.0; n]);
    let mut rot = (vec![0.0; 3 * n], vec![0.0; 3 * n]);
    let mut nnb = vec![0.0; n];
    let mut amb = vec![0.0; n];
    for i in 0..n {
        for j in 0..n {
            let dx: Vec<f64> = (0..3).map(|c| s.x[3 * i + c] - s.x[3 * j + c]).collect();
            let dv: Vec<f64> = (0..3).map(|c| s.v[3 * i + c] - s.v[3 * j + c]).collect();
            let r2: f64 = dx.iter().map(|a| a * a).sum();
            let h = 0.5 * (s.h[i] + s.h[j]);
            let q2 = r2 / (h * h);
            let q = q2.sqrt();
            if q2 < 4.0 {
                nnb[i] += 1.0;
            }
            if (q2 - 4.0).abs() < 64.0 * u {
                amb[i] += 1.0;
            }
            let m = s.m[j];
            let t = m * w(q) / (pi * h.powi(3));
            rho.0[i] += t;
            // Magnitudes with the kernels' envelopes (see `w_env`).
            rho.1[i] += m * w_env(q) / (pi * h.powi(3));
            let g = m * dw(q) / (pi * h.powi(5));
            let genv = m * dw_env(q) / (pi * h.powi(5));
            let vr: f64 = (0..3).map(|c| dv[c] * dx[c]).sum();
            let vra: f64 = (0..3).map(|c| (dv[c] * dx[c]).abs()).sum();
            divv.0[i] -= g * vr;
            divv.1[i] += genv * vra;
            let cr = [
                dv[1] * dx[2] - dv[2] * dx[1],
                dv[2] * dx[0] - dv[0] * dx[2],
                dv[0] * dx[1] - dv[1] * dx[0],
            ];
            let cra = [
                (dv[1] * dx[2]).abs() + (dv[2] * dx[1]).abs(),
                (dv[2] * dx[0]).abs() + (dv[0] * dx[2]).abs(),
                (dv[0] * dx[1]).abs() + (dv[1] * dx[0]).abs(),
            ];
            for c in 0..3 {
                rot.0[3 * i + c] += g * cr[c];
                rot.1[3 * i + c] += genv * cra[c];
            }
        }
    }
    Ref {
        out: vec![
            ("rho", rho.0, rho.1),
            ("divv", divv.0, divv.1),
            ("rot", rot.0, rot.1),
        ],
        nnb,
        ambiguous: amb,
    }
}

fn run(emu: &Emulator, s: &Set) -> HostArrays {
    run_gas(emu, &s.host())
}

/// Compare every output; returns (name, rms e, max e) and asserts the bounds.
fn compare(
    label: &str,
    man: i32,
    got: &HostArrays,
    r: &Ref,
    nnb: &[f64],
    k_of: impl Fn(&str) -> f64,
) -> Vec<(String, f64, f64)> {
    let u = 2f64.powi(-(man + 1));
    let mut rows = Vec::new();
    for (name, val, mag) in &r.out {
        let per = val.len() / nnb.len();
        let emu: Vec<f64> = if *name == "rot" {
            let (x, y, z) = (
                &got.values["rotx"],
                &got.values["roty"],
                &got.values["rotz"],
            );
            (0..nnb.len()).flat_map(|i| [x[i], y[i], z[i]]).collect()
        } else {
            got.values[*name].clone()
        };
        let k = k_of(name);
        let (mut s2, mut mx, mut cnt) = (0.0f64, 0.0f64, 0usize);
        let (mut rs2, mut rmx) = (0.0f64, 0.0f64);
        for idx in 0..val.len() {
            let nb = nnb[idx / per];
            if mag[idx] == 0.0 {
                assert_eq!(
                    emu[idx], 0.0,
                    "{label} {name}[{idx}]: no terms, got {}",
                    emu[idx]
                );
                continue;
            }
            let e = (emu[idx] - val[idx]).abs() / mag[idx];
            assert!(
                e <= (k + nb) * u,
                "{label} M={man} {name}[{idx}]: normalised error {e:.3e} above (K + n) u = {:.3e}",
                (k + nb) * u
            );
            s2 += e * e / ((k + nb) * u * u);
            mx = mx.max(e);
            cnt += 1;
            // Plain relative error only where the value is not a near-cancellation.
            if val[idx].abs() > 1e-3 * mag[idx] {
                let rel = (emu[idx] - val[idx]) / val[idx];
                rs2 += rel * rel;
                rmx = rmx.max(rel.abs());
            }
        }
        // rms of e / (sqrt(K + n) u), printed only: it measures 0.02 .. 0.11, so a bound of
        // 1 would let several bits go. The tight check is the error model's z-score band
        // (`density_z_rows`, applied by `density_case`).
        let ratio = (s2 / cnt.max(1) as f64).sqrt();
        let rrms = (rs2 / cnt.max(1) as f64).sqrt();
        eprintln!(
            "{label:8} M={man:2} {name:5} max e {mx:.2e} ({:.2} u), rms e/(sqrt(K+n)u) {ratio:.3}; relative (|v| > 1e-3 S): rms {rrms:.2e} max {rmx:.2e}",
            mx / u
        );
        rows.push((name.to_string(), rrms, rmx));
    }
    rows
}

/// Stage 1 on the emulator with `man_pipe` mantissa bits (on `s0` rounded to them)
/// against float64 with the chain tests' error model of `man_model` bits
/// ([`stage1_model`]: per output a standard deviation from every rounding of the pair
/// chain and of the accumulator's partial sums): the emulated outputs and the rows of z.
fn density_z_rows(s0: &Set, man_pipe: i32, man_model: i32) -> (HostArrays, Vec<Row>, Model) {
    let s = s0.clone().rounded(man_pipe + 1);
    let nman = man_pipe.to_string();
    let emu = emulator(&pipeline("sph_density", &[("NMAN", nman.as_str())]));
    let got = run(&emu, &s);
    let g = Gas {
        n: s.n,
        x: s.x,
        v: s.v,
        m: s.m,
        h: s.h,
        ui: vec![1.0; s.n],
    };
    let p = man_model + 1;
    let model = stage1_model(&g, p);
    let rows = rows(&model, &got, None, 2f64.powi(-p));
    (got, rows, model)
}

/// Stage 1 at `man` bits: the worst-case bounds (`compare`), the neighbour counts, and
/// the z-score band of the chain tests (rms of z in [`Z_RMS`] where `band`, max |z| <=
/// [`Z_MAX`] always; `band` is off for sets with one h for all, whose shared roundings of
/// `1/h, 1/h^2, ...` are one draw for all particles). `sph_density_fails_two_bits_narrower`
/// proves the band fails for the NMAN 14 and 21 pipelines.
fn density_case(label: &str, s0: &Set, man: i32, band: bool) -> (Set, HostArrays) {
    let s = s0.clone().rounded(man + 1);
    let (got, zrows, _) = density_z_rows(s0, man, man);
    print_rows(label, man, &zrows);
    check(label, man, &zrows, band);
    let u = 2f64.powi(-(man + 1));
    let r = reference_density(&s, u);
    compare(label, man, &got, &r, &r.nnb, |name| match name {
        "rho" => 20.0,
        _ => 28.0,
    });
    // Neighbour counts: equal up to the pairs ambiguous at q = 2.
    let nb = &got.values["nnb"];
    let differ = (0..s.n).filter(|&i| nb[i] != r.nnb[i]).count();
    let ambiguous: f64 = r.ambiguous.iter().sum();
    for i in 0..s.n {
        assert!(
            (nb[i] - r.nnb[i]).abs() <= r.ambiguous[i],
            "{label} M={man} particle {i}: {} neighbours, float64 {} ({} ambiguous)",
            nb[i],
            r.nnb[i],
            r.ambiguous[i]
        );
    }
    let mean = r.nnb.iter().sum::<f64>() / s.n as f64;
    eprintln!(
        "{label:8} M={man:2} neighbours: mean {mean:.1}; {differ} counts differ from float64 \
         ({ambiguous} pairs ambiguous at q = 2)"
    );
    (s, got)
}

#[test]
fn sph_density_lattice() {
    for man in [16, 23] {
        let mut rng = Rng(7);
        let (s, got) = density_case("lattice", &lattice(&mut rng), man, false);
        // Uniform flow: v_i - v_j is exactly 0, so every div and curl term is an exact
        // zero and the sums must be exactly 0.
        for name in ["divv", "rotx", "roty", "rotz"] {
            assert!(
                got.values[name].iter().all(|&v| v == 0.0),
                "M={man}: {name} not exactly zero in a uniform flow"
            );
        }
        // Interior particles (2h = 2.4 spacings from every face, so 3 layers) all see the
        // same neighbourhood: their float64 densities are equal up to f64 rounding, and the
        // emulated ones differ only by accumulation order effects, within (K + n) u.
        let k = 8usize;
        let rho = &got.values["rho"];
        let interior: Vec<f64> = (0..s.n)
            .filter(|&p| {
                let c = [p / (k * k), (p / k) % k, p % k];
                c.iter().all(|&e| (3..k - 3).contains(&e))
            })
            .map(|p| rho[p])
            .collect();
        assert!(!interior.is_empty());
        let (lo, hi) = interior
            .iter()
            .fold((f64::MAX, 0.0f64), |(l, h), &v| (l.min(v), h.max(v)));
        let spread = (hi - lo) / lo;
        eprintln!(
            "lattice  M={man:2} interior density spread {spread:.2e} = {:.2} u over {} particles",
            spread / 2f64.powi(-(man + 1)),
            interior.len()
        );
        // Exactly 0, derived: with equal masses and h, every interior particle's pairs are
        // the same offsets on the lattice (exact differences of the exact coordinates
        // (e + 0.5) / 8), so the same terms, bit for bit; j runs in lattice order, so every
        // interior particle meets its non-zero terms in the same order (the pairs beyond
        // 2h add exact zeros, which leave the partial sums alone): the same roundings,
        // the same sum. Any spread is an order or lane bug, at any mantissa width.
        assert_eq!(spread, 0.0, "M={man}: interior densities differ");
    }
}

/// The shear lattice of `sph_density_lattice_shear_flow` at `man_pipe` bits: the row of
/// div v (all particles) against the error model of `man_model` bits.
fn shear_divv_row(man_pipe: i32, man_model: i32) -> Row {
    let mut rng = Rng(7);
    let mut s0 = lattice(&mut rng);
    s0.v = (0..s0.n)
        .flat_map(|p| {
            let y = s0.x[3 * p + 1];
            [0.5 * (std::f64::consts::TAU * y).sin(), 0.0, 0.0]
        })
        .collect();
    let (_, rows, _) = density_z_rows(&s0, man_pipe, man_model);
    let r = rows.into_iter().find(|r| r.name == "divv").unwrap();
    assert!(r.count > 0, "shear: the model leaves div v exact");
    r
}

#[test]
fn sph_density_lattice_shear_flow() {
    // A divergence-free shear v = (0.5 sin(2 pi y), 0, 0) on the lattice: an interior
    // particle's neighbours at offsets (a, b, c) and (-a, b, c) have the same v_ij (v
    // depends on y only) and opposite x-separations, and div v's terms are
    // dv_x dx_x w'(q)/q: exactly opposite, roundings and all (every operation rounds
    // symmetrically). The float64 div v is zero up to f64 rounding, and the emulated one
    // is what the accumulator leaves: half an ulp of each partial sum at most, modelled as
    // ulp(s_k)^2 / 12 per step (`accum_var`; the pair chain's shared roundings cancel
    // between opposite terms). Asserted on div v over all particles: rms of z <= 1.4 (the
    // band's top; its floor 0.7 does not apply, the uniform model overstates sums of
    // opposite terms: measured rms 1.03 at M = 16, 0.67 at 23) and max |z| <= Z_MAX
    // (measured 1.91, 1.41); `sph_density_fails_two_bits_narrower` proves both fail at
    // NMAN 14 and 21. Printed too: interior |div v| in units of u S_i (0.04; S_i the
    // terms' magnitude sum), which the worst-case bound of `density_case` covers.
    for man in [16, 23] {
        let mut rng = Rng(7);
        let mut s0 = lattice(&mut rng);
        s0.v = (0..s0.n)
            .flat_map(|p| {
                let y = s0.x[3 * p + 1];
                [0.5 * (std::f64::consts::TAU * y).sin(), 0.0, 0.0]
            })
            .collect();
        let (s, got) = density_case("shear", &s0, man, false);
        let u = 2f64.powi(-(man + 1));
        let r = reference_density(&s, u);
        let k = 8usize;
        let mag = &r.out[1].2;
        let worst = (0..s.n)
            .filter(|&p| {
                let c = [p / (k * k), (p / k) % k, p % k];
                c.iter().all(|&e| (3..k - 3).contains(&e))
            })
            .map(|p| got.values["divv"][p].abs() / (mag[p] * u))
            .fold(0.0f64, f64::max);
        eprintln!("shear    M={man:2} interior |div v| <= {worst:.2} u S_i");
        let r = shear_divv_row(man, man);
        assert!(
            r.z_rms <= Z_RMS.1 && r.z_max <= Z_MAX,
            "shear M={man}: div v rms of z {:.2}, max {:.2}",
            r.z_rms,
            r.z_max
        );
    }
}

/// The stage-1 bounds are tight: the NMAN 14 and 21 pipelines, held to the error model of
/// 16 and 23 bits, fail the z-score band on every output (errors 4 times larger), and so
/// does the shear lattice's div v.
#[test]
fn sph_density_fails_two_bits_narrower() {
    for man in [16, 23] {
        let mut rng = Rng(11);
        let (_, rows, _) = density_z_rows(&cloud(&mut rng), man - 2, man);
        print_rows("cloud", man - 2, &rows);
        for r in &rows {
            assert!(
                r.z_rms > Z_RMS.1 && r.z_max > Z_MAX,
                "cloud NMAN={} against the model of {man}: {} rms of z {:.2}, max {:.2} still \
                 inside the bounds",
                man - 2,
                r.name,
                r.z_rms,
                r.z_max
            );
        }
        let r = shear_divv_row(man - 2, man);
        eprintln!(
            "shear    M={:2} against the model of {man}: div v rms of z {:.2}, max {:.2}",
            man - 2,
            r.z_rms,
            r.z_max
        );
        assert!(
            r.z_rms > Z_RMS.1 && r.z_max > Z_MAX,
            "shear NMAN={}: div v rms of z {:.2}, max {:.2} still inside the bounds",
            man - 2,
            r.z_rms,
            r.z_max
        );
    }
}

#[test]
fn sph_density_cloud() {
    for man in [16, 23] {
        let mut rng = Rng(11);
        density_case("cloud", &cloud(&mut rng), man, true);
    }
}

// ---------------------------------------------------------------------------------------
// The chained stages: stage 1 on the emulator, the EOS and the switch on the host, stage 2
// on the emulator fed with them; against the same chain in float64.

/// Adiabatic index of the host's ideal-gas EOS `P = (GAMMA - 1) rho u` (monatomic gas).
const GAMMA: f64 = 5.0 / 3.0;
/// The floor of the switch of eq. 12, `f = |div v| / (|div v| + |curl v| + 1e-4 c / h)`.
const SWITCH_FLOOR: f64 = pgr::sph::SWITCH_FLOOR;
/// Accepted band of the rms of `z = (out_emu - out_f64) / sigma` (see the module docs).
const Z_RMS: (f64, f64) = (0.7, 1.4);
/// Largest accepted `|z|`.
const Z_MAX: f64 = 5.0;

/// Unbiased exponent of a non-zero `f64`.
fn expo(v: f64) -> i32 {
    ((v.abs().to_bits() >> 52) & 0x7ff) as i32 - 1023
}

/// The unit in the last place of `v` with `p` significant bits.
fn ulp(v: f64, p: i32) -> f64 {
    pow2(expo(v) - (p - 1))
}

/// The variance of rounding the result `v` of an operation on the inputs `ins` to `p`
/// bits: its very error squared when every input is a format value (then the binary64
/// result is the exact one, or within 2^-53 of it, and the pipeline's operand is the same
/// value), else the uniform model `ulp^2 / 12`. A zero result is exact, and so is an
/// operation given no inputs (a product by a power of two).
fn rounding_var(v: f64, ins: &[f64], p: i32) -> f64 {
    if v == 0.0 || ins.is_empty() {
        0.0
    } else if ins.iter().all(|&a| rnd(a, p) == a) {
        (rnd(v, p) - v).powi(2)
    } else {
        ulp(v, p).powi(2) / 12.0
    }
}

/// A value of the binary64 twin: its node on the tape and the value.
#[derive(Clone, Copy)]
struct V {
    i: usize,
    v: f64,
}

/// One operation: its rounding variance (0 for inputs and exact operations) and its
/// operands with the partial derivatives by them.
struct Node {
    v: f64,
    var: f64,
    parents: [(usize, f64); 2],
    n: usize,
}

/// The binary64 twin of a pipeline's pair chain, one node per operation (a straight-line
/// chain: every pair gives the same nodes in the same order), differentiated in reverse.
/// With `record` off the rounding variances are not computed (value passes).
struct Tape {
    p: i32,
    record: bool,
    nodes: Vec<Node>,
}

impl Tape {
    fn new(p: i32) -> Tape {
        Tape {
            p,
            record: false,
            nodes: Vec::new(),
        }
    }

    fn start(&mut self, record: bool) {
        self.record = record;
        self.nodes.clear();
    }

    fn node(&mut self, v: f64, var: f64, parents: &[(usize, f64)]) -> V {
        let mut p = [(0, 0.0); 2];
        p[..parents.len()].copy_from_slice(parents);
        self.nodes.push(Node {
            v,
            var,
            parents: p,
            n: parents.len(),
        });
        V {
            i: self.nodes.len() - 1,
            v,
        }
    }

    /// A rounded result of the operands `ins`.
    fn rounded(&mut self, v: f64, ins: &[f64], parents: &[(usize, f64)]) -> V {
        let var = if self.record {
            rounding_var(v, ins, self.p)
        } else {
            0.0
        };
        self.node(v, var, parents)
    }

    fn input(&mut self, v: f64) -> V {
        self.node(v, 0.0, &[])
    }
    fn add(&mut self, a: V, b: V) -> V {
        self.rounded(a.v + b.v, &[a.v, b.v], &[(a.i, 1.0), (b.i, 1.0)])
    }
    fn sub(&mut self, a: V, b: V) -> V {
        self.rounded(a.v - b.v, &[a.v, b.v], &[(a.i, 1.0), (b.i, -1.0)])
    }
    fn mul(&mut self, a: V, b: V) -> V {
        // A format value times a power of two is exact (the masses of equal-mass sets).
        let is_pow2 = |x: f64| x != 0.0 && rnd(x, 1) == x;
        let ins: &[f64] = if self.record && (is_pow2(a.v) || is_pow2(b.v)) {
            &[]
        } else {
            &[a.v, b.v]
        };
        self.rounded(a.v * b.v, ins, &[(a.i, b.v), (b.i, a.v)])
    }
    fn div(&mut self, a: V, b: V) -> V {
        let q = a.v / b.v;
        self.rounded(q, &[a.v, b.v], &[(a.i, 1.0 / b.v), (b.i, -q / b.v)])
    }
    fn recip(&mut self, a: V) -> V {
        let r = 1.0 / a.v;
        self.rounded(r, &[a.v], &[(a.i, -r * r)])
    }
    /// `x * 2^k`, exact (`pg_float_expadd`).
    fn scale2(&mut self, a: V, f: f64) -> V {
        self.node(a.v * f, 0.0, &[(a.i, f)])
    }
    /// `pg_float_mask`: `a` where `on`, else an exact zero.
    fn mask(&mut self, a: V, on: bool) -> V {
        if on {
            self.node(a.v, 0.0, &[(a.i, 1.0)])
        } else {
            self.node(0.0, 0.0, &[])
        }
    }
    /// A kernel unit: `k(q)`, `q = sqrt(q2)`, zero from `q2 = 4` on; `dk` is
    /// `dk/dq^2 = k'(q) / (2q)`.
    fn table(&mut self, k: fn(f64) -> f64, dk: fn(f64) -> f64, q2: V) -> V {
        let q = q2.v.sqrt();
        self.rounded(k(q), &[q2.v], &[(q2.i, dk(q))])
    }

    /// Reverse sweep from the outputs `outs`: the derivatives of every output by every
    /// node, `adj[node][output]`.
    fn adjoints<const NO: usize>(&self, outs: &[V; NO], adj: &mut Vec<[f64; NO]>) {
        adj.clear();
        adj.resize(self.nodes.len(), [0.0; NO]);
        for (c, o) in outs.iter().enumerate() {
            adj[o.i][c] += 1.0;
        }
        for k in (0..self.nodes.len()).rev() {
            let g = adj[k];
            if g.iter().all(|&x| x == 0.0) {
                continue;
            }
            let nd = &self.nodes[k];
            for &(p, d) in &nd.parents[..nd.n] {
                for c in 0..NO {
                    adj[p][c] += g[c] * d;
                }
            }
        }
    }
}

/// `dw/dq^2 = w'(q) / (2q)`, which is `dw(q) / 2`.
fn w_dq2(q: f64) -> f64 {
    0.5 * dw(q)
}

/// `d(w'/q)/dq^2 = (w'/q)'(q) / (2q)`; 0 at `q = 0` (only the self pair, whose terms are
/// all zero, has it).
fn dw_dq2(q: f64) -> f64 {
    let d = if q < 1.0 {
        2.25
    } else if q < 2.0 {
        0.75 * (2.0 - q) * (q + 2.0) / (q * q)
    } else {
        0.0
    };
    if q > 0.0 { d / (2.0 * q) } else { 0.0 }
}

/// Stage 1's pair chain, operation for operation as `sph_density.pgdl` (unscaled: the
/// host scales `1/pi`, `-1/pi` come after). Inputs `[xi(3), vi(3), hi, xj(3), vj(3), mj,
/// hj]`; outputs the terms `[rho, divv, rotx, roty, rotz]` and `q^2`.
fn density_pair(t: &mut Tape, a: &[V]) -> [V; 6] {
    let (xi, vi, hi) = (&a[0..3], &a[3..6], a[6]);
    let (xj, vj, mj, hj) = (&a[7..10], &a[10..13], a[13], a[14]);
    let dx: [V; 3] = std::array::from_fn(|c| t.sub(xi[c], xj[c]));
    let dv: [V; 3] = std::array::from_fn(|c| t.sub(vi[c], vj[c]));
    let x2: [V; 3] = std::array::from_fn(|c| t.mul(dx[c], dx[c]));
    let xy2 = t.add(x2[0], x2[1]);
    let r2 = t.add(xy2, x2[2]);
    let hs = t.add(hi, hj);
    let hij = t.scale2(hs, 0.5);
    let hinv = t.recip(hij);
    let hinv2 = t.mul(hinv, hinv);
    let mh = t.mul(mj, hinv);
    let mh3 = t.mul(mh, hinv2);
    let q2 = t.mul(r2, hinv2);
    let wv = t.table(w, w_dq2, q2);
    let dwv = t.table(dw, dw_dq2, q2);
    let gw = t.mul(dwv, hinv2);
    let mw = t.mul(mh3, wv);
    let mgw = t.mul(mh3, gw);
    let vx: [V; 3] = std::array::from_fn(|c| t.mul(dv[c], dx[c]));
    let vxy = t.add(vx[0], vx[1]);
    let vdotr = t.add(vxy, vx[2]);
    let fdiv = t.mul(mgw, vdotr);
    let c0a = t.mul(dv[1], dx[2]);
    let c0b = t.mul(dv[2], dx[1]);
    let c1a = t.mul(dv[2], dx[0]);
    let c1b = t.mul(dv[0], dx[2]);
    let c2a = t.mul(dv[0], dx[1]);
    let c2b = t.mul(dv[1], dx[0]);
    let rx = t.sub(c0a, c0b);
    let ry = t.sub(c1a, c1b);
    let rz = t.sub(c2a, c2b);
    let frx = t.mul(rx, mgw);
    let fry = t.mul(ry, mgw);
    let frz = t.mul(rz, mgw);
    [mw, fdiv, frx, fry, frz, q2]
}

/// The kernels' envelopes for the worst-case bounds: `|k(q)| + |q^2 dk/dq^2|`, the value
/// plus what a relative error of `q^2` moves it by (per unit relative error). Near `q = 2`
/// the kernels fall faster than their slopes (`w ~ (2 - q)^3`, `w'/q ~ (2 - q)^2`), so the
/// relative error of a term there is not bounded, but its error against the envelope is.
fn w_env(q: f64) -> f64 {
    w(q).abs() + 0.5 * (q * q * dw(q)).abs()
}

/// As [`w_env`] for `w'(q)/q`: `|F| + |q F'(q)| / 2`.
fn dw_env(q: f64) -> f64 {
    let slope = if q < 1.0 {
        1.125 * q
    } else if q < 2.0 {
        0.375 * (2.0 - q) * (q + 2.0) / q
    } else {
        0.0
    };
    dw(q).abs() + slope
}

/// The magnitudes stage 1's worst-case bound scales with, per term (unscaled): the
/// terms with the kernels replaced by their envelopes and every sum inside them
/// (`v_ij . r_ij`, the cross product's differences) by the sum of the magnitudes.
fn density_mags(a: &[f64]) -> [f64; 5] {
    let dx: [f64; 3] = std::array::from_fn(|c| a[c] - a[7 + c]);
    let dv: [f64; 3] = std::array::from_fn(|c| a[3 + c] - a[10 + c]);
    let r2: f64 = dx.iter().map(|d| d * d).sum();
    let h = 0.5 * (a[6] + a[14]);
    let q = (r2 / (h * h)).sqrt();
    let m = a[13].abs();
    let vr: f64 = (0..3).map(|c| (dv[c] * dx[c]).abs()).sum();
    let cr = |p: usize, q: usize| (dv[p] * dx[q]).abs() + (dv[q] * dx[p]).abs();
    let g = m * dw_env(q) / h.powi(5);
    [
        m * w_env(q) / h.powi(3),
        g * vr,
        g * cr(1, 2),
        g * cr(2, 0),
        g * cr(0, 1),
    ]
}

/// The magnitudes stage 2's worst-case bound scales with, per term (unscaled): as
/// [`density_mags`] (kernel envelope, sums of magnitudes), and `|Pi_ij|` with `|v_ij . r_ij|` replaced by the sum of the
/// magnitudes of its products.
fn force_mags(a: &[f64], eta: f64) -> [f64; 4] {
    let dx: [f64; 3] = std::array::from_fn(|c| a[c] - a[11 + c]);
    let dv: [f64; 3] = std::array::from_fn(|c| a[3 + c] - a[14 + c]);
    let r2: f64 = dx.iter().map(|d| d * d).sum();
    let vr: f64 = (0..3).map(|c| dv[c] * dx[c]).sum();
    let vra: f64 = (0..3).map(|c| (dv[c] * dx[c]).abs()).sum();
    let h = 0.5 * (a[6] + a[18]);
    let g = a[17].abs() * dw_env((r2 / (h * h)).sqrt()) / h.powi(5);
    let mu = if vr < 0.0 {
        h * vra / (r2 + eta * h * h)
    } else {
        0.0
    };
    let (c, rho, f) = (
        0.5 * (a[9] + a[21]),
        0.5 * (a[7] + a[19]),
        0.5 * (a[10] + a[22]),
    );
    // c and f as the pipeline takes them: (alpha / beta) c_s and beta s.
    let pij = f * (c * mu + mu * mu) / rho;
    let (pri, prj) = (a[8].abs(), a[20].abs());
    let ka = g * (pri + prj + pij);
    [
        ka * dx[0].abs(),
        ka * dx[1].abs(),
        ka * dx[2].abs(),
        g * (pri + 0.5 * pij) * vra,
    ]
}

/// Index of `rho` among stage 2's pair inputs (i side; `+ 12` on the j side), then `pr`,
/// `c`, `f`.
const F_RHO_I: usize = 7;
const F_RHO_J: usize = 19;

/// Stage 2's pair chain, operation for operation as `sph_force.pgdl` (unscaled). Inputs
/// `[xi(3), vi(3), hi, rhoi, pri, ci, fi, xj(3), vj(3), mj, hj, rhoj, prj, cj, fj]`;
/// outputs `[ax, ay, az, dudt]`. `eta` is the pipeline's constant 0.01 as the format holds
/// it; `c` and `f` are the pipeline's inputs, `(alpha / beta) c_s` and `beta s`.
fn force_pair(t: &mut Tape, a: &[V], eta: V) -> [V; 4] {
    let (xi, vi, hi) = (&a[0..3], &a[3..6], a[6]);
    let (rhoi, pri, ci, fi) = (a[7], a[8], a[9], a[10]);
    let (xj, vj, mj, hj) = (&a[11..14], &a[14..17], a[17], a[18]);
    let (rhoj, prj, cj, fj) = (a[19], a[20], a[21], a[22]);
    let dx: [V; 3] = std::array::from_fn(|c| t.sub(xi[c], xj[c]));
    let dv: [V; 3] = std::array::from_fn(|c| t.sub(vi[c], vj[c]));
    let x2: [V; 3] = std::array::from_fn(|c| t.mul(dx[c], dx[c]));
    let xy2 = t.add(x2[0], x2[1]);
    let r2 = t.add(xy2, x2[2]);
    let vx: [V; 3] = std::array::from_fn(|c| t.mul(dv[c], dx[c]));
    let vxy = t.add(vx[0], vx[1]);
    let vdotr = t.add(vxy, vx[2]);
    let hs = t.add(hi, hj);
    let hij = t.scale2(hs, 0.5);
    let hinv = t.recip(hij);
    let hinv2 = t.mul(hinv, hinv);
    let mh = t.mul(mj, hinv);
    let mh3 = t.mul(mh, hinv2);
    let q2 = t.mul(r2, hinv2);
    let dwv = t.table(dw, dw_dq2, q2);
    let gw = t.mul(dwv, hinv2);
    let mgw = t.mul(mh3, gw);
    let hij2 = t.mul(hij, hij);
    let eh2 = t.mul(hij2, eta);
    let den = t.add(r2, eh2);
    let num = t.mul(hij, vdotr);
    let mu0 = t.div(num, den);
    let mu = t.mask(mu0, 0.0 > vdotr.v);
    let cs = t.add(ci, cj);
    let cij = t.scale2(cs, 0.5);
    let rs = t.add(rhoi, rhoj);
    let rhoij = t.scale2(rs, 0.5);
    let fs = t.add(fi, fj);
    let fij = t.scale2(fs, 0.5);
    let cmu = t.mul(cij, mu);
    let mu2 = t.mul(mu, mu);
    let visc0 = t.sub(mu2, cmu);
    let visc1 = t.mul(visc0, fij);
    let pij = t.div(visc1, rhoij);
    let pp = t.add(pri, prj);
    let ppv = t.add(pp, pij);
    let k = t.mul(ppv, mgw);
    let fa: [V; 3] = std::array::from_fn(|c| t.mul(k, dx[c]));
    let hpij = t.scale2(pij, 0.5);
    let pu = t.add(pri, hpij);
    let ku = t.mul(pu, mgw);
    let fu = t.mul(ku, vdotr);
    [fa[0], fa[1], fa[2], fu]
}

/// Roundings of one output sum, keyed by operation and value: pairs that round the same
/// value at the same operation (on a lattice: every pair's `1/h`, every pair of one shell's
/// kernel value) make the same error, so their sensitivities add before squaring. Value:
/// the rounding's variance and the summed derivatives of the terms by it.
type Roundings<const NO: usize> = HashMap<(usize, u64), (f64, [f64; NO])>;

/// One pair through a chain: its terms, its roundings added to `rounds` (with the
/// derivatives of the terms by each rounded value, from the reverse sweep), and the
/// derivatives of the terms by the inputs `wrt`. `adj` is scratch.
fn analyse<const NO: usize>(
    t: &mut Tape,
    a: &[f64],
    chain: &dyn Fn(&mut Tape, &[V]) -> [V; NO],
    wrt: &[usize],
    rounds: &mut Roundings<NO>,
    adj: &mut Vec<[f64; NO]>,
) -> ([f64; NO], Vec<[f64; NO]>) {
    t.start(true);
    let ins: Vec<V> = a.iter().map(|&x| t.input(x)).collect();
    let outs = chain(t, &ins);
    t.adjoints(&outs, adj);
    for (k, nd) in t.nodes.iter().enumerate() {
        if nd.var == 0.0 {
            continue;
        }
        let e = rounds
            .entry((k, nd.v.to_bits()))
            .or_insert((nd.var, [0.0; NO]));
        for c in 0..NO {
            e.1[c] += adj[k][c];
        }
    }
    (
        outs.map(|o| o.v),
        wrt.iter().map(|&w| adj[ins[w].i]).collect(),
    )
}

/// One pair through a chain, values only.
fn values<const NO: usize>(
    t: &mut Tape,
    a: &[f64],
    chain: &dyn Fn(&mut Tape, &[V]) -> [V; NO],
) -> [f64; NO] {
    t.start(false);
    let ins: Vec<V> = a.iter().map(|&x| t.input(x)).collect();
    chain(t, &ins).map(|o| o.v)
}

/// The variance of the summed errors of `rounds`, per output.
fn rounds_var<const NO: usize>(rounds: &Roundings<NO>) -> [f64; NO] {
    let mut var = [0.0; NO];
    for (v, s) in rounds.values() {
        for c in 0..NO {
            var[c] += s[c] * s[c] * v;
        }
    }
    var
}

/// The variance of one accumulator step `s + x` (rounded to `p` bits): none for the first
/// term (`0 + x` is exact) nor for a zero term.
fn accum_var(s: f64, x: f64, p: i32) -> f64 {
    if s == 0.0 || x == 0.0 {
        0.0
    } else {
        rounding_var(s + x, &[s, x], p)
    }
}

/// A gas in host units: positions, velocities, masses, smoothing lengths, internal
/// energies, rounded to `p` bits by [`Gas::rounded`].
#[derive(Clone)]
struct Gas {
    n: usize,
    x: Vec<f64>,
    v: Vec<f64>,
    m: Vec<f64>,
    h: Vec<f64>,
    ui: Vec<f64>,
}

impl Gas {
    fn rounded(mut self, p: i32) -> Gas {
        for a in [
            &mut self.x,
            &mut self.v,
            &mut self.m,
            &mut self.h,
            &mut self.ui,
        ] {
            for e in a.iter_mut() {
                *e = rnd(*e, p);
            }
        }
        self
    }
}

/// The 8^3 lattice of the stage-1 tests (spacing 1/8, equal masses), u = 1, in a
/// converging flow `v = -0.5 (x - 0.5)`: every pair approaches, the viscosity acts
/// everywhere, curl v = 0 (exactly: every curl term is an exact zero) so the switch is
/// near 1. With `jitter`, h = 1.2 spacings +-5 % per particle; without, h = 1.2 spacings
/// for all.
fn gas_lattice(jitter: bool) -> Gas {
    let s = lattice(&mut Rng(13));
    let v = s.x.iter().map(|&x| -0.5 * (x - 0.5)).collect();
    let mut r = Rng(5);
    let h = if jitter {
        s.h.iter().map(|&h| h * r.range(0.95, 1.05)).collect()
    } else {
        s.h
    };
    Gas {
        n: s.n,
        x: s.x,
        v,
        m: s.m,
        h,
        ui: vec![1.0; s.n],
    }
}

/// 512 particles uniform in the unit cube, random velocities in [-1, 1), masses in
/// [0.5, 1.5)/n, h in [0.135, 0.165), u in [0.8, 1.2).
fn gas_cloud() -> Gas {
    let mut rng = Rng(17);
    let n = 512;
    Gas {
        n,
        x: rng.vec(3 * n, 0.0, 1.0),
        v: rng.vec(3 * n, -1.0, 1.0),
        m: rng.vec(n, 0.5 / n as f64, 1.5 / n as f64),
        h: rng.vec(n, 0.135, 0.165),
        ui: rng.vec(n, 0.8, 1.2),
    }
}

/// A contact discontinuity with a colliding shear flow: 384 particles uniform in
/// `x < 0.5` and 128 in `x > 0.5` (equal masses 1/512: densities 1.5 and 0.5), h scaled
/// as `rho^(-1/3)` (0.12 and 0.173, +-5 %; 33 neighbours on average on both sides, the
/// cube's faces cutting many), u = 1 and 3 (pressure balance), and `v = (-0.3 t, 0.5 t, 0)`
/// with `t = tanh((x - 0.5) / 0.05)`: the two sides slide past each other (curl v) and
/// collide (div v < 0) at the interface, where the switch rises to 0.72 and the viscosity
/// acts; away from it the flow is uniform and the switch near 0. Measured (M = 16):
/// densities 1.63 and 0.54 away from the interface.
fn gas_jump() -> Gas {
    let mut rng = Rng(19);
    let (nl, nr) = (384, 128);
    let n = nl + nr;
    let mut x = Vec::with_capacity(3 * n);
    let mut h = Vec::with_capacity(n);
    let mut ui = Vec::with_capacity(n);
    for p in 0..n {
        let left = p < nl;
        x.push(if left {
            rng.range(0.0, 0.5)
        } else {
            rng.range(0.5, 1.0)
        });
        x.push(rng.f());
        x.push(rng.f());
        let h0 = if left { 0.12 } else { 0.12 * 3f64.cbrt() };
        h.push(h0 * rng.range(0.95, 1.05));
        ui.push(if left { 1.0 } else { 3.0 });
    }
    let v = (0..n)
        .flat_map(|p| {
            let t = ((x[3 * p] - 0.5) / 0.05).tanh();
            [-0.3 * t, 0.5 * t, 0.0]
        })
        .collect();
    Gas {
        n,
        x,
        v,
        m: vec![1.0 / n as f64; n],
        h,
        ui,
    }
}

/// Per output and particle: the float64 value, its modelled standard deviation, the sum
/// of the terms' magnitudes (all in host units), and a worst-case bound (0 if none).
struct Model {
    names: Vec<&'static str>,
    val: Vec<Vec<f64>>,
    sd: Vec<Vec<f64>>,
    /// The part of `sd` propagated from stage 1 and the conversions (stage 2 only).
    sd_prop: Vec<Vec<f64>>,
    mag: Vec<Vec<f64>>,
    worst: Vec<Vec<f64>>,
    nnb: Vec<f64>,
}

/// Whether the pair (i, j) is clearly beyond the kernel's reach (`q^2 > 4.0001`): its
/// terms are exact zeros in both chains, and the twins need not run.
fn far(g: &Gas, i: usize, j: usize) -> bool {
    let r2: f64 = (0..3)
        .map(|c| (g.x[3 * i + c] - g.x[3 * j + c]).powi(2))
        .sum();
    let h = 0.5 * (g.h[i] + g.h[j]);
    r2 > 4.0001 * h * h
}

/// Stage 1 in float64 with its error model, at `p` bits.
fn stage1_model(g: &Gas, p: i32) -> Model {
    let n = g.n;
    let u = 2f64.powi(-p);
    let pi = std::f64::consts::PI;
    let scale = [1.0 / pi, -1.0 / pi, 1.0 / pi, 1.0 / pi, 1.0 / pi];
    let kk = [20.0, 28.0, 28.0, 28.0, 28.0];
    let mut m = Model {
        names: vec!["rho", "divv", "rotx", "roty", "rotz"],
        val: vec![vec![0.0; n]; 5],
        sd: vec![vec![0.0; n]; 5],
        sd_prop: vec![vec![0.0; n]; 5],
        mag: vec![vec![0.0; n]; 5],
        worst: vec![vec![0.0; n]; 5],
        nnb: vec![0.0; n],
    };
    let mut t = Tape::new(p);
    let mut a = [0.0; 15];
    let chain = |t: &mut Tape, a: &[V]| density_pair(t, a);
    let mut adj = Vec::new();
    let mut rounds: Roundings<6> = HashMap::new();
    for i in 0..n {
        let (mut sum, mut mag, mut var) = ([0.0; 5], [0.0; 5], [0.0; 5]);
        rounds.clear();
        for j in 0..n {
            if far(g, i, j) {
                continue;
            }
            a[0..3].copy_from_slice(&g.x[3 * i..3 * i + 3]);
            a[3..6].copy_from_slice(&g.v[3 * i..3 * i + 3]);
            a[6] = g.h[i];
            a[7..10].copy_from_slice(&g.x[3 * j..3 * j + 3]);
            a[10..13].copy_from_slice(&g.v[3 * j..3 * j + 3]);
            a[13] = g.m[j];
            a[14] = g.h[j];
            let o = values(&mut t, &a, &chain);
            if o[5] < 4.0 {
                m.nnb[i] += 1.0;
            }
            if o[..5].iter().all(|&v| v == 0.0) {
                continue;
            }
            let (terms, _) = analyse(&mut t, &a, &chain, &[], &mut rounds, &mut adj);
            let tm = density_mags(&a);
            for c in 0..5 {
                var[c] += accum_var(sum[c], terms[c], p);
                sum[c] += terms[c];
                mag[c] += tm[c];
            }
        }
        let tv = rounds_var(&rounds);
        for c in 0..5 {
            var[c] += tv[c];
            let s = scale[c].abs();
            m.val[c][i] = sum[c] * scale[c];
            m.sd[c][i] = var[c].sqrt() * s;
            m.mag[c][i] = mag[c] * s;
            m.worst[c][i] = (kk[c] + m.nnb[i]) * u * mag[c] * s;
        }
    }
    m
}

/// Stage 2's inputs from stage 1's results, as the host computes them in float64: `[rho,
/// pr = P / rho^2, c, f]` with `P = (GAMMA - 1) rho u`, the sound speed `c_s = sqrt(GAMMA
/// P / rho)` and the switch `s` of eq. 12 (`div v = divv / rho`, `|curl v| = |rot| /
/// rho`) as the pipeline takes them at the default viscosity, `c = c_s / 2`, `f = 2 s`,
/// and their derivatives by stage 1's outputs `[rho, divv, rotx, roty, rotz]`.
fn derive(rho: f64, divv: f64, rot: [f64; 3], ui: f64, h: f64) -> ([f64; 4], [[f64; 5]; 4]) {
    // The values are the host step every SPH caller uses (`pgr::sph`); the derivatives
    // are this test's error model.
    let s = pgr::sph::force_inputs(GAMMA, rho, divv, rot, ui, h);
    let (pr, c) = (s.pr, s.c);
    let d = divv.abs();
    let cr = (rot[0] * rot[0] + rot[1] * rot[1] + rot[2] * rot[2]).sqrt();
    let e = SWITCH_FLOOR * c / h;
    // f = |divv| / (|divv| + |rot| + e rho): rho cancels from div v and curl v.
    let den = d + cr + e * rho;
    let mut df = [0.0; 5];
    df[0] = -d * e / (den * den);
    df[1] = divv.signum() * (cr + e * rho) / (den * den);
    if cr > 0.0 {
        for k in 0..3 {
            df[2 + k] = -d * rot[k] / (cr * den * den);
        }
    }
    let drho = [1.0, 0.0, 0.0, 0.0, 0.0];
    let dpr = [-pr / rho, 0.0, 0.0, 0.0, 0.0];
    let visc = pgr::sph::Viscosity::default();
    let (cp, fp) = visc.pipeline(c, s.f);
    let dfp = df.map(|d| d * visc.beta());
    ([rho, pr, cp, fp], [drho, dpr, [0.0; 5], dfp])
}

/// Stage 2 in float64 with its error model at `p` bits, from the float64 stage 1 `s1`:
/// the arithmetic of stage 2 plus the propagation of stage 1's errors (sd and worst-case
/// bound of `s1`) and of the host conversion of `rho, pr, c, f` into the format.
fn stage2_model(g: &Gas, s1: &Model, p: i32) -> Model {
    let n = g.n;
    let u = 2f64.powi(-p);
    let pi = std::f64::consts::PI;
    let scale = [-1.0 / pi, -1.0 / pi, -1.0 / pi, 1.0 / pi];
    let eta = rnd(0.01, p);
    // Per particle: the inputs, their derivatives by the 9 error sources (stage 1's five
    // outputs, then the conversions of rho, pr, c, f), the sources' sd and bound.
    let mut inp = vec![[0.0; 4]; n];
    let mut dsrc = vec![[[0.0; 9]; 4]; n];
    let mut sd_src = vec![[0.0; 9]; n];
    let mut wc_src = vec![[0.0; 9]; n];
    for k in 0..n {
        let o = |c: usize| s1.val[c][k];
        let (x, d) = derive(o(0), o(1), [o(2), o(3), o(4)], g.ui[k], g.h[k]);
        inp[k] = x;
        for a in 0..4 {
            dsrc[k][a][..5].copy_from_slice(&d[a]);
            dsrc[k][a][5 + a] = 1.0;
        }
        for c in 0..5 {
            sd_src[k][c] = s1.sd[c][k];
            wc_src[k][c] = s1.worst[c][k];
        }
        for a in 0..4 {
            sd_src[k][5 + a] = ulp(x[a], p) / 12f64.sqrt();
            wc_src[k][5 + a] = u * x[a].abs();
        }
    }
    // d out_i / d source_k for one particle k's sources, from d out_i / d inputs_k.
    let prop = |jac: &[[f64; 4]], k: usize, var: &mut [f64; 4], wc: &mut [f64; 4]| {
        for s in 0..9 {
            for o in 0..4 {
                let d: f64 = (0..4).map(|a| jac[a][o] * dsrc[k][a][s]).sum();
                var[o] += d * d * sd_src[k][s] * sd_src[k][s];
                wc[o] += d.abs() * wc_src[k][s];
            }
        }
    };
    let mut m = Model {
        names: vec!["ax", "ay", "az", "dudt"],
        val: vec![vec![0.0; n]; 4],
        sd: vec![vec![0.0; n]; 4],
        sd_prop: vec![vec![0.0; n]; 4],
        mag: vec![vec![0.0; n]; 4],
        worst: vec![vec![0.0; n]; 4],
        nnb: s1.nnb.clone(),
    };
    let mut t = Tape::new(p);
    let mut a = [0.0; 23];
    let chain = |t: &mut Tape, a: &[V]| {
        let e = t.input(eta);
        force_pair(t, a, e)
    };
    let mut adj = Vec::new();
    let wrt = [
        F_RHO_I,
        F_RHO_I + 1,
        F_RHO_I + 2,
        F_RHO_I + 3,
        F_RHO_J,
        F_RHO_J + 1,
        F_RHO_J + 2,
        F_RHO_J + 3,
    ];
    let mut rounds: Roundings<4> = HashMap::new();
    for i in 0..n {
        let (mut sum, mut mag, mut var) = ([0.0; 4], [0.0; 4], [0.0; 4]);
        rounds.clear();
        let (mut pvar, mut pwc) = ([0.0; 4], [0.0; 4]);
        let mut jac_i = [[0.0; 4]; 4];
        for j in 0..n {
            if far(g, i, j) {
                continue;
            }
            stage2_pair_inputs(g, &inp, i, j, &mut a);
            let o = values(&mut t, &a, &chain);
            if o.iter().all(|&v| v == 0.0) {
                continue;
            }
            let (terms, jac) = analyse(&mut t, &a, &chain, &wrt, &mut rounds, &mut adj);
            let tm = force_mags(&a, eta);
            for c in 0..4 {
                var[c] += accum_var(sum[c], terms[c], p);
                sum[c] += terms[c];
                mag[c] += tm[c];
                for x in 0..4 {
                    jac_i[x][c] += jac[x][c];
                }
            }
            // j's inputs enter out_i through this pair only (the self pair has no terms).
            prop(&jac[4..8], j, &mut pvar, &mut pwc);
        }
        prop(&jac_i, i, &mut pvar, &mut pwc);
        let tv = rounds_var(&rounds);
        for c in 0..4 {
            var[c] += tv[c];
            let s = scale[c].abs();
            m.val[c][i] = sum[c] * scale[c];
            m.sd[c][i] = (var[c] + pvar[c]).sqrt() * s;
            m.sd_prop[c][i] = pvar[c].sqrt() * s;
            m.mag[c][i] = mag[c] * s;
            m.worst[c][i] = ((40.0 + m.nnb[i]) * u * mag[c] + pwc[c]) * s;
        }
    }
    m
}

/// The 23 inputs of stage 2's pair chain for pair `(i, j)`: x, v, h and `inp` (`[rho, pr,
/// c, f]`) of i, then x, v, m, h and `inp` of j.
fn stage2_pair_inputs(g: &Gas, inp: &[[f64; 4]], i: usize, j: usize, a: &mut [f64; 23]) {
    a[0..3].copy_from_slice(&g.x[3 * i..3 * i + 3]);
    a[3..6].copy_from_slice(&g.v[3 * i..3 * i + 3]);
    a[6] = g.h[i];
    a[7..11].copy_from_slice(&inp[i]);
    a[11..14].copy_from_slice(&g.x[3 * j..3 * j + 3]);
    a[14..17].copy_from_slice(&g.v[3 * j..3 * j + 3]);
    a[17] = g.m[j];
    a[18] = g.h[j];
    a[19..23].copy_from_slice(&inp[j]);
}

/// Stage 2 in float64 alone (no error model) on the given per-particle inputs `[rho, pr,
/// c, f]`: `[ax, ay, az, dudt]` in host units.
fn stage2_plain(g: &Gas, inp: &[[f64; 4]], eta: f64) -> Vec<Vec<f64>> {
    let n = g.n;
    let pi = std::f64::consts::PI;
    let scale = [-1.0 / pi, -1.0 / pi, -1.0 / pi, 1.0 / pi];
    let mut out = vec![vec![0.0; n]; 4];
    let mut t = Tape::new(53);
    let mut a = [0.0; 23];
    let chain = |t: &mut Tape, a: &[V]| {
        let e = t.input(eta);
        force_pair(t, a, e)
    };
    for i in 0..n {
        let mut sum = [0.0; 4];
        for j in 0..n {
            if far(g, i, j) {
                continue;
            }
            stage2_pair_inputs(g, inp, i, j, &mut a);
            let o = values(&mut t, &a, &chain);
            for c in 0..4 {
                sum[c] += o[c];
            }
        }
        for c in 0..4 {
            out[c][i] = sum[c] * scale[c];
        }
    }
    out
}

/// One output's figures against float64 in one run.
struct Row {
    name: &'static str,
    /// rms and max of `|z|`, `z = (emu - f64) / sd`.
    z_rms: f64,
    z_max: f64,
    /// max of `|emu - f64| / S` in units of `u`.
    e_max_u: f64,
    /// Plain relative error where `|f64| > 1e-3 S`: rms, max.
    rel_rms: f64,
    rel_max: f64,
    /// max of `|emu - f64| / worst-case bound`.
    worst: f64,
    /// Outputs whose sd is 0 but whose emulated value differs from float64's.
    inexact_zeros: usize,
    /// Outputs with a non-zero sd (the others are exact in both).
    count: usize,
    /// Stage 2: rms of `z_prop = (f64 on the emulated chain's inputs - f64) / sd_prop`,
    /// the propagated part alone, and rms(sd_prop) / rms(sd), its share.
    prop_z_rms: f64,
    prop_share: f64,
}

/// The rows of one stage; `mid` (stage 2) is float64 stage 2 on the emulated chain's
/// inputs.
fn rows(model: &Model, got: &HostArrays, mid: Option<&[Vec<f64>]>, u: f64) -> Vec<Row> {
    let mut out = Vec::new();
    for (c, &name) in model.names.iter().enumerate() {
        let emu: Vec<f64> = match name {
            "ax" | "ay" | "az" => {
                let e = ["ax", "ay", "az"]
                    .iter()
                    .position(|&s| s == name)
                    .unwrap_or(0);
                got.values["a"].iter().skip(e).step_by(3).copied().collect()
            }
            _ => got.values[name].clone(),
        };
        let (mut z2, mut zmax, mut emax, mut r2, mut rmax, mut worst) =
            (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
        let (mut cnt, mut rcnt, mut zeros) = (0usize, 0usize, 0usize);
        let (mut pz2, mut pcnt, mut sp2, mut st2) = (0.0f64, 0usize, 0.0f64, 0.0f64);
        for i in 0..emu.len() {
            let err = emu[i] - model.val[c][i];
            let sd = model.sd[c][i];
            if sd == 0.0 {
                if err != 0.0 {
                    zeros += 1;
                }
                continue;
            }
            let z = err / sd;
            z2 += z * z;
            let sp = model.sd_prop[c][i];
            sp2 += sp * sp;
            st2 += sd * sd;
            if let Some(mid) = mid
                && sp > 0.0
            {
                let zp = (mid[c][i] - model.val[c][i]) / sp;
                pz2 += zp * zp;
                pcnt += 1;
            }
            zmax = zmax.max(z.abs());
            cnt += 1;
            let mag = model.mag[c][i];
            emax = emax.max(err.abs() / (mag * u));
            worst = worst.max(err.abs() / model.worst[c][i]);
            if model.val[c][i].abs() > 1e-3 * mag {
                let r = err / model.val[c][i];
                r2 += r * r;
                rmax = rmax.max(r.abs());
                rcnt += 1;
            }
        }
        out.push(Row {
            name,
            z_rms: (z2 / cnt.max(1) as f64).sqrt(),
            z_max: zmax,
            e_max_u: emax,
            rel_rms: (r2 / rcnt.max(1) as f64).sqrt(),
            rel_max: rmax,
            worst,
            inexact_zeros: zeros,
            count: cnt,
            prop_z_rms: (pz2 / pcnt.max(1) as f64).sqrt(),
            prop_share: (sp2 / st2.max(f64::MIN_POSITIVE)).sqrt(),
        });
    }
    out
}

/// Stage 2's per-particle inputs `[rho, pr, c, f]` from stage 1's results `s1` on the gas
/// `g` (the pipeline's scaled c and f: the host step of [`derive`]).
fn stage2_inputs(s1: &HostArrays, g: &Gas) -> Vec<[f64; 4]> {
    (0..g.n)
        .map(|k| {
            let o = |q: &str| s1.values[q][k];
            derive(
                o("rho"),
                o("divv"),
                [o("rotx"), o("roty"), o("rotz")],
                g.ui[k],
                g.h[k],
            )
            .0
        })
        .collect()
}

fn run_gas(emu: &Emulator, h: &HostArrays) -> HostArrays {
    let params = match emu.params(&[]) {
        Ok(p) => p,
        Err(e) => panic!("{e}"),
    };
    match emu.run(h, h, &params, Evaluator::fast()) {
        Ok(o) => o.host,
        Err(e) => panic!("{e}"),
    }
}

/// The chain on the emulator with `man_pipe` mantissa bits, against float64 with the
/// error model of `man_model` bits: the rows of stage 1 then of stage 2.
fn chain_case(g0: &Gas, man_pipe: i32, man_model: i32) -> (Vec<Row>, Vec<Row>) {
    let nman = man_pipe.to_string();
    let e2 = emulator(&pipeline("sph_force", &[("NMAN", nman.as_str())]));
    chain_case_with(g0, man_pipe, man_model, &e2)
}

/// [`chain_case`] with stage 2 on `e2` (built with `man_pipe` mantissa bits).
fn chain_case_with(g0: &Gas, man_pipe: i32, man_model: i32, e2: &Emulator) -> (Vec<Row>, Vec<Row>) {
    let g = g0.clone().rounded(man_pipe + 1);
    let p = man_model + 1;
    let u = 2f64.powi(-p);
    let nman = man_pipe.to_string();
    let e1 = emulator(&pipeline("sph_density", &[("NMAN", nman.as_str())]));
    let h1 = HostArrays::new(g.n)
        .with("x", g.x.clone())
        .with("v", g.v.clone())
        .with("m", g.m.clone())
        .with("h", g.h.clone());
    let got1 = run_gas(&e1, &h1);
    let s1 = stage1_model(&g, p);
    let r1 = rows(&s1, &got1, None, u);
    // The host's step between the stages, on the emulated stage 1.
    let (mut rho, mut pr, mut c, mut f) = (vec![], vec![], vec![], vec![]);
    let mut inp_emu = Vec::with_capacity(g.n);
    for k in 0..g.n {
        let o = |s: &str| got1.values[s][k];
        let (x, _) = derive(
            o("rho"),
            o("divv"),
            [o("rotx"), o("roty"), o("rotz")],
            g.ui[k],
            g.h[k],
        );
        rho.push(x[0]);
        pr.push(x[1]);
        c.push(x[2]);
        f.push(x[3]);
        inp_emu.push(x.map(|v| rnd(v, man_pipe + 1)));
    }
    let h2 = h1.with("rho", rho).with("pr", pr).with("c", c).with("f", f);
    let got2 = run_gas(e2, &h2);
    let s2 = stage2_model(&g, &s1, p);
    let mid = stage2_plain(&g, &inp_emu, rnd(0.01, man_pipe + 1));
    let r2 = rows(&s2, &got2, Some(&mid), u);
    (r1, r2)
}

fn print_rows(label: &str, man: i32, rows: &[Row]) {
    for r in rows {
        eprintln!(
            "{label:8} M={man:2} {:5} z rms {:.2} max {:.2}; max e {:.2} u; rel rms {:.2e} max {:.2e}; \
             err/worst-case {:.3}; propagated: share {:.2}, z rms {:.2}",
            r.name,
            r.z_rms,
            r.z_max,
            r.e_max_u,
            r.rel_rms,
            r.rel_max,
            r.worst,
            r.prop_share,
            r.prop_z_rms
        );
    }
}

fn gases() -> [(&'static str, Gas); 4] {
    [
        ("lattice", gas_lattice(true)),
        ("lattice1", gas_lattice(false)),
        ("cloud", gas_cloud()),
        ("jump", gas_jump()),
    ]
}

/// Check one run's rows against the bounds; `band` also checks the rms of z (not for
/// the equal-h lattice, whose shared roundings are one draw for all particles).
fn check(label: &str, man: i32, rows: &[Row], band: bool) {
    for r in rows {
        let what = format!("{label} M={man} {}", r.name);
        assert_eq!(
            r.inexact_zeros, 0,
            "{what}: an exact float64 zero is not exact"
        );
        if r.count == 0 {
            continue;
        }
        if band {
            assert!(
                (Z_RMS.0..=Z_RMS.1).contains(&r.z_rms),
                "{what}: rms of z {:.3} outside {Z_RMS:?}",
                r.z_rms
            );
            // Stage 2: the propagated part on its own.
            assert!(
                r.prop_share == 0.0 || (Z_RMS.0..=Z_RMS.1).contains(&r.prop_z_rms),
                "{what}: rms of the propagated part's z {:.3} outside {Z_RMS:?}",
                r.prop_z_rms
            );
        }
        assert!(r.z_max <= Z_MAX, "{what}: max |z| {:.2} > {Z_MAX}", r.z_max);
        assert!(
            r.worst <= 1.0,
            "{what}: error {:.3} x the worst-case bound",
            r.worst
        );
    }
}

#[test]
fn sph_chain_density_then_force() {
    for (label, g) in gases() {
        for man in [16, 23] {
            let (r1, r2) = chain_case(&g, man, man);
            print_rows(label, man, &r1);
            print_rows(label, man, &r2);
            check(label, man, &r1, label != "lattice1");
            check(label, man, &r2, label != "lattice1");
        }
    }
}

/// The bounds are tight: the pipelines built with 2 mantissa bits fewer (NMAN 14 and 21),
/// held to the error model of 16 and 23 bits, fail the rms band on every output of both
/// stages (their errors are 4 times larger, the rms of z near 4).
#[test]
fn sph_chain_bounds_fail_two_bits_narrower() {
    for (label, g) in [("cloud", gas_cloud()), ("jump", gas_jump())] {
        for man in [16, 23] {
            let (r1, r2) = chain_case(&g, man - 2, man);
            print_rows(label, man - 2, &r1);
            print_rows(label, man - 2, &r2);
            for r in r1.iter().chain(&r2) {
                assert!(
                    r.z_rms > Z_RMS.1 && r.z_max > Z_MAX,
                    "{label} NMAN={} against the model of {man}: {} rms of z {:.2} or max {:.2} still \
                     inside the bounds",
                    man - 2,
                    r.name,
                    r.z_rms,
                    r.z_max
                );
            }
        }
    }
}

/// The float64 twin of the pipelines (`density_pair`, `force_pair`) against the emulator
/// built at exponent 11 and mantissa 52 (binary64's precision, every operation rounded to
/// nearest even as binary64 rounds): a mistake shared by the PGDL and its twin would pass
/// the error model above, but the twin must also agree with the emulator here, where the
/// kernel units are the spline evaluated in binary64 and rounded once (the identity at 53
/// bits), as the twin's table is, and the sums run in the same order: measured equal bit
/// for bit on all four sets (0 difference); asserted below 1e-14 of the terms' magnitudes
/// (stage 1) and 1e-13 of the rms (stage 2), so that a reordering of the sums would still
/// pass. Stage 2 runs on the emulated stage 1's inputs in both.
#[test]
fn sph_twin_equals_the_emulator_at_binary64() {
    let defs = [("NEXP", "11"), ("NMAN", "52")];
    let e1 = emulator(&pipeline("sph_density", &defs));
    let e2 = emulator(&pipeline("sph_force", &defs));
    for (label, g0) in gases() {
        let g = g0.clone().rounded(53);
        let h1 = HostArrays::new(g.n)
            .with("x", g.x.clone())
            .with("v", g.v.clone())
            .with("m", g.m.clone())
            .with("h", g.h.clone());
        let got1 = run_gas(&e1, &h1);
        let s1 = stage1_model(&g, 53);
        let mut worst1: f64 = 0.0;
        for (c, name) in s1.names.iter().enumerate() {
            for i in 0..g.n {
                let (got, want, mag) = (got1.values[*name][i], s1.val[c][i], s1.mag[c][i]);
                if mag == 0.0 {
                    assert_eq!(got, want, "{label} {name} {i}");
                    continue;
                }
                worst1 = worst1.max((got - want).abs() / mag);
            }
        }
        let inp = stage2_inputs(&got1, &g);
        let col = |q: usize| inp.iter().map(|x| x[q]).collect::<Vec<_>>();
        let h2 = h1
            .with("rho", col(0))
            .with("pr", col(1))
            .with("c", col(2))
            .with("f", col(3));
        let got2 = run_gas(&e2, &h2);
        let mid = stage2_plain(&g, &inp, 0.01);
        let mut worst2: f64 = 0.0;
        for (k, (name, comp)) in [("a", 0), ("a", 1), ("a", 2), ("dudt", 0)]
            .into_iter()
            .enumerate()
        {
            let width = if name == "a" { 3 } else { 1 };
            let want = &mid[k];
            let rms = (want.iter().map(|v| v * v).sum::<f64>() / g.n as f64).sqrt();
            assert!(rms > 0.0, "{label}: {name} is zero");
            for i in 0..g.n {
                let got = got2.values[name][width * i + comp];
                worst2 = worst2.max((got - want[i]).abs() / rms);
            }
        }
        println!(
            "{label}: binary64 twin vs emulator(11, 52): stage 1 {worst1:.2e} of the terms' magnitudes, stage 2 {worst2:.2e} of the rms"
        );
        assert!(worst1 < 1e-14, "{label}: stage 1 {worst1:e}");
        assert!(worst2 < 1e-13, "{label}: stage 2 {worst2:e}");
    }
}

/// `sph_force` with its acceleration accumulator `sacc` in float(8, `acc_man`)
/// (`pg_float_accum_wide`), the terms still in float(8, `man`): the shipped source with
/// the accumulator's line and the result's declaration rewritten.
fn force_with_wide_acceleration(man: i32, acc_man: i32) -> Emulator {
    let src = std::fs::read_to_string(pgdl_path("sph_force")).expect("sph_force.pgdl");
    let (acc, decl) = (
        "pg_float_accum(fa, sacc,                   NFLO, NMAN, NACC);",
        "/REG sacc[3] => a[]    : float(NEXP, NMAN);",
    );
    assert!(
        src.contains(acc) && src.contains(decl),
        "sph_force.pgdl changed"
    );
    let src = src
        .replace(
            acc,
            &format!(
                "pg_float_accum_wide(fa, sacc, NFLO, NMAN, {}, {acc_man}, NACC);",
                10 + acc_man
            ),
        )
        .replace(
            decl,
            &format!("/REG sacc[3] => a[] : float(NEXP, {acc_man});"),
        );
    let nman = man.to_string();
    match pgr::pgdl::parse_str_with("sph_force", &src, &[("NMAN", nman.as_str())]) {
        Ok(p) => emulator(&p),
        Err(e) => panic!("{}", e.render()),
    }
}

/// What a wider float accumulator buys on the near-cancelling pressure sum: the
/// acceleration of the jittered lattice, with the sum in the terms' float(8, 16) and in
/// float(8, 24) and float(8, 32) (`pg_float_accum_wide`). Measured: relative rms 6.85e-4,
/// 6.41e-4 and 6.41e-4, so the accumulator's roundings are a small part; the terms' own
/// roundings and stage 1's, propagated, dominate. Asserted: the wider sum changes the bits
/// and helps, by at most 20 %, and widening past 24 bits gives nothing more than 1 %.
#[test]
fn sph_force_wider_acceleration_accumulator_on_the_lattice() {
    let g = gas_lattice(true);
    let rel = |rows: &[Row]| {
        let a: Vec<&Row> = rows.iter().filter(|r| r.name.starts_with('a')).collect();
        assert_eq!(a.len(), 3, "three components of a");
        (a.iter().map(|r| r.rel_rms * r.rel_rms).sum::<f64>() / 3.0).sqrt()
    };
    let (_, base) = chain_case(&g, 16, 16);
    let base = rel(&base);
    let mut wide = Vec::new();
    for acc_man in [24, 32] {
        let (_, r2) = chain_case_with(&g, 16, 16, &force_with_wide_acceleration(16, acc_man));
        let w = rel(&r2);
        eprintln!(
            "lattice M=16: a rel rms {base:.3e} with the sum in float(8, 16), {w:.3e} in float(8, {acc_man}) ({:.3}x)",
            base / w
        );
        assert!(w < base, "a wider sum must help: {w:.3e} vs {base:.3e}");
        assert!(
            w > 0.8 * base,
            "the terms' roundings dominate: {w:.3e} vs {base:.3e}"
        );
        wide.push(w);
    }
    assert!(
        (wide[1] / wide[0] - 1.0).abs() < 0.01,
        "24 bits already hold the sum: {:.3e} vs {:.3e}",
        wide[1],
        wide[0]
    );
}

/// The wide accumulator on both evaluators: the fast one equals the reference
/// interpreter bit for bit (sums in float(8, 24) and float(8, 32), the latter past the
/// 26 bits where the fast path needs TwoSum), and its words differ from the shipped
/// pipeline's (the sum is really kept wider).
#[test]
fn wide_accumulator_fast_equals_reference() {
    use pgr::ir::Role;
    let mut rng = Rng(21);
    let i = sph_particles(&mut rng, 9);
    let j = sph_particles(&mut rng, 41);
    let words = |emu: &Emulator, ev: Evaluator| {
        let params = emu.params(&[]).unwrap();
        let iw = emu.encode(Role::I, &i, &params).unwrap();
        let jw = emu.encode(Role::J, &j, &params).unwrap();
        emu.run_words(&iw, &jw, ev).unwrap()
    };
    let shipped = words(&emulator(&pipeline("sph_force", &[])), Evaluator::Reference);
    for acc_man in [24, 32] {
        let emu = force_with_wide_acceleration(16, acc_man);
        let r = words(&emu, Evaluator::Reference);
        for (threads, block) in [(1, 0), (2, 7), (3, 16)] {
            let f = words(&emu, Evaluator::Fast { threads, block });
            assert_eq!(
                r.words, f.words,
                "float(8, {acc_man}) sum, threads {threads}, block {block}"
            );
        }
        let nonzero = r.words.iter().filter(|&&w| w != 0).count();
        assert!(nonzero * 2 > r.words.len(), "most result words non-zero");
        let a = emu.decode(&r, &emu.params(&[]).unwrap()).unwrap();
        let b = emulator(&pipeline("sph_force", &[]))
            .decode(&shipped, &emu.params(&[]).unwrap())
            .unwrap();
        assert_ne!(
            a.values["a"], b.values["a"],
            "the wider sum gives other values"
        );
        assert_eq!(
            a.values["dudt"], b.values["dudt"],
            "du/dt's sum is as shipped"
        );
    }
}

/// The shipped `sph_force` (alpha and beta through the inputs `c` and `f`) at the default
/// alpha = 1, beta = 2 gives the same bits as the pipeline before the change (alpha and
/// beta constants of the pipeline, `pgr/tests/data/sph/sph_force_constant_viscosity.pgdl`):
/// the host's `c / 2` and `2 f` are powers of two, which commute with every rounding. On
/// random particles (every pair of i and j approaching or not), on the chain's gases with
/// stage 2's inputs from the emulated stage 1 (the converging lattice, where every pair
/// approaches, and the contact discontinuity), at
/// mantissas 16, 23 and 52 (exponent 11), on both evaluators. And the change is not
/// vacuous: the shipped pipeline given the unscaled `c` and `f` differs.
#[test]
fn viscosity_as_host_inputs_gives_the_bits_of_the_constant_pipeline() {
    use pgr::ir::Role;
    let old_path = format!(
        "{}/tests/data/sph/sph_force_constant_viscosity.pgdl",
        env!("CARGO_MANIFEST_DIR")
    );
    let visc = pgr::sph::Viscosity::default();
    let scaled = |h: &HostArrays| -> HostArrays {
        let (c, f) = (&h.values["c"], &h.values["f"]);
        let (cp, fp): (Vec<f64>, Vec<f64>) =
            c.iter().zip(f).map(|(&c, &f)| visc.pipeline(c, f)).unzip();
        h.clone().with("c", cp).with("f", fp)
    };
    let words = |emu: &Emulator, i: &HostArrays, j: &HostArrays, ev: Evaluator| {
        let params = emu.params(&[]).unwrap();
        let iw = emu.encode(Role::I, i, &params).unwrap();
        let jw = emu.encode(Role::J, j, &params).unwrap();
        emu.run_words(&iw, &jw, ev).unwrap().words
    };
    // Sets: random i and j; the chain's gases with stage 2's inputs from the emulated stage 1.
    let mut rng = Rng(77);
    let mut sets = vec![(
        "random".to_string(),
        sph_particles(&mut rng, 13),
        sph_particles(&mut rng, 57),
    )];
    let e1 = emulator(&pipeline("sph_density", &[]));
    for (label, g0) in gases() {
        let g = g0.rounded(17);
        let h1 = HostArrays::new(g.n)
            .with("x", g.x.clone())
            .with("v", g.v.clone())
            .with("m", g.m.clone())
            .with("h", g.h.clone());
        let s1 = run_gas(&e1, &h1);
        let inp = stage2_inputs(&s1, &g);
        let rho: Vec<f64> = inp.iter().map(|x| x[0]).collect();
        let pr: Vec<f64> = inp.iter().map(|x| x[1]).collect();
        // Back to the physical c_s and s, as the old pipeline takes them.
        let c: Vec<f64> = inp.iter().map(|x| 2.0 * x[2]).collect();
        let f: Vec<f64> = inp.iter().map(|x| 0.5 * x[3]).collect();
        let h = HostArrays::new(g.n)
            .with("x", g.x.clone())
            .with("v", g.v.clone())
            .with("m", g.m.clone())
            .with("h", g.h.clone())
            .with("rho", rho)
            .with("pr", pr)
            .with("c", c)
            .with("f", f);
        // 64 i-particles spread over the set against all of its j.
        let mut i = HostArrays::new(64);
        for (name, v) in &h.values {
            let w = v.len() / g.n;
            let pick: Vec<f64> = (0..64)
                .flat_map(|q| v[(q * g.n / 64) * w..(q * g.n / 64 + 1) * w].to_vec())
                .collect();
            i.values.insert(name.clone(), pick);
        }
        sets.push((label.to_string(), i, h));
    }
    for defs in [
        vec![],
        vec![("NMAN", "23")],
        vec![("NEXP", "11"), ("NMAN", "52")],
    ] {
        let old = match pgr::pgdl::parse_file_with(&old_path, &defs) {
            Ok(p) => emulator(&p),
            Err(e) => panic!("{}", e.render()),
        };
        let new = emulator(&pipeline("sph_force", &defs));
        for (label, i, j) in &sets {
            let want = words(&old, i, j, Evaluator::Reference);
            let (i2, j2) = (scaled(i), scaled(j));
            for ev in [Evaluator::Reference, Evaluator::fast()] {
                assert_eq!(
                    words(&new, &i2, &j2, ev),
                    want,
                    "{label} {defs:?} {ev:?}: not the constant pipeline's bits"
                );
            }
            let nonzero = want.iter().filter(|&&w| w != 0).count();
            assert!(
                nonzero * 2 > want.len(),
                "{label}: most result words non-zero"
            );
            assert_ne!(
                words(&new, i, j, Evaluator::Reference),
                want,
                "{label} {defs:?}: unscaled c and f must change the viscosity"
            );
        }
    }
}
