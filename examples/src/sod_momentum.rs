//! Momentum conservation of the SPH force: measured, and bounded by the accumulator's
//! rounding.
//!
//! Why it is conserved: eq. 8's pair term `t_ij = m_j (pr_i + pr_j + Pi_ij) grad_i W_ij`
//! is antisymmetric, `m_i t_ij = -m_j t_ji`. For **equal masses** it is so bit for bit in
//! `sph_force.pgdl` and in the float64 reference: `x_i - x_j` and `v_i - v_j` change sign
//! exactly (the inputs are rounded once per particle, and the subtraction's rounding to
//! nearest is symmetric in sign), their products and squares and every mean of i and j
//! (`h_ij`, `c_ij`, `rho_ij`, `f_ij`, `pr_i + pr_j`) are the same numbers either way round,
//! and `m_j grad W` is `m_i grad W` when `m_i = m_j`. So the exact sum of all terms is
//! zero and the total momentum changes only by the rounding of the accumulations.
//!
//! The bound, per component: particle i's accumulator adds its `n_i` non-zero terms one
//! at a time, each addition rounded with a relative error below `u`, so (Higham, *Accuracy
//! and Stability of Numerical Algorithms*, eq. 4.4) `|acc_i - sum_j t_ij| <= gamma_{n_i -
//! 1} sum_j |t_ij|`, `gamma_k = k u / (1 - k u)`. `u = 2^-NMAN` for the pipelines (their
//! accumulator is in the pipeline's float format, rounded to nearest: half of that; the
//! bound also covers truncation) and `u = 2^-53` for float64. Terms beyond `2 h_ij` are
//! exact zeros and add nothing. The host's float64 sums of j chunks, its scaling by
//! `-1/pi` and the diagnostic's own sum add float64 roundings, bounded alike. Summed over
//! particles: `|sum_i m a_i| <= m sum_i gamma_{n_i - 1} S_i + (float64 terms)` with
//! `S_i = sum_j |t_ij|`.
//!
//! `t_ij` and `n_i` are measured in the same run with the same arithmetic: the force stage
//! run for all i against one j at a time gives each `t_ij` exactly (one term accumulates
//! without rounding), so the bound uses the pipeline's own terms, not a float64 stand-in.
//!
//! The gas: `n` equal-mass particles uniform in the unit cube (isolated: no images, so
//! every pair is a pair of real particles), velocities uniform in `[-1/2, 1/2]^3` so that
//! the viscosity acts on the approaching pairs, `u` in `[1/2, 3/2]`, `h` spread by 20 %
//! around `(3 * 50 / (4 pi n))^(1/3) / 2` (about 50 neighbours).

use pgr::emu::pack::HostCodec;
use pgr::emu::{Evaluator, HostArrays};
use pgr::sph::ForceInputs;
use progrape::sph::{Algorithm, Device, Particles, Sph};
use progrape_bitstreams::Bitstream;
use progrape_bitstreams::pgb::BuildOptions;
use progrape_bitstreams::shipped::{overrides_of, pgdl_dir};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

use crate::sod::{Width, emulators};

/// The random gas of the module text.
pub fn random_gas(n: usize, seed: u64) -> Particles {
    let mut r = StdRng::seed_from_u64(seed);
    let h0 = 0.5 * (3.0 * 50.0 / (4.0 * std::f64::consts::PI * n as f64)).cbrt();
    let mut p = Particles::default();
    for _ in 0..n {
        p.x.push([r.random(), r.random(), r.random()]);
        p.v.push([
            r.random::<f64>() - 0.5,
            r.random::<f64>() - 0.5,
            r.random::<f64>() - 0.5,
        ]);
        p.m.push(1.0 / n as f64);
        p.u.push(0.5 + r.random::<f64>());
        p.h.push(h0 * (0.9 + 0.2 * r.random::<f64>()));
    }
    p
}

/// `gamma_k = k u / (1 - k u)`.
pub fn gamma_k(k: usize, u: f64) -> f64 {
    let ku = k as f64 * u;
    ku / (1.0 - ku)
}

/// The unit roundoff the bound uses: `2^-NMAN` (covers rounding to nearest and
/// truncation), `2^-53` for float64.
pub fn unit_roundoff(w: Width) -> f64 {
    match w {
        Width::Mantissa(n) => 2f64.powi(-(n as i32)),
        Width::F64 => 2f64.powi(-53),
    }
}

/// Sum with Neumaier's compensation: error below `2 u |s| + 4 n u^2 sum |x|` (u = 2^-53).
pub fn neumaier(xs: impl IntoIterator<Item = f64>) -> f64 {
    let (mut s, mut c) = (0.0f64, 0.0f64);
    for x in xs {
        let t = s + x;
        c += if s.abs() >= x.abs() {
            (s - t) + x
        } else {
            (x - t) + s
        };
        s = t;
    }
    s + c
}

/// One force evaluation's momentum check.
#[derive(Debug, Clone, PartialEq)]
pub struct MomentumCheck {
    /// `sum_i m_i a_i` per component (compensated sum).
    pub total: [f64; 3],
    /// The bound on each component (module text).
    pub bound: [f64; 3],
    /// `sum_i m_i |a_i|` per component: the scale the total is small against.
    pub scale: [f64; 3],
    /// Mean number of non-zero terms per particle.
    pub mean_terms: f64,
    /// The accelerations.
    pub a: Vec<[f64; 3]>,
}

/// The force stage's host arrays of every particle (caller's order), `c` and `f` as the
/// pipeline takes them.
fn force_arrays(p: &Particles, s: &[ForceInputs]) -> HostArrays {
    let mut h = HostArrays::new(p.len());
    let flat = |v: &[[f64; 3]]| v.iter().flatten().copied().collect::<Vec<f64>>();
    h.values.insert("x".into(), flat(&p.x));
    h.values.insert("v".into(), flat(&p.v));
    h.values.insert("m".into(), p.m.clone());
    h.values.insert("h".into(), p.h.clone());
    h.values
        .insert("rho".into(), s.iter().map(|f| f.rho).collect());
    h.values
        .insert("pr".into(), s.iter().map(|f| f.pr).collect());
    // The pipeline's c and f carry alpha and beta (the default 1 and 2).
    let visc = pgr::sph::Viscosity::default();
    let (c, f): (Vec<f64>, Vec<f64>) = s.iter().map(|x| visc.pipeline(x.c, x.f)).unzip();
    h.values.insert("c".into(), c);
    h.values.insert("f".into(), f);
    h
}

fn one(h: &HostArrays, q: usize) -> HostArrays {
    let mut o = HostArrays::new(1);
    for (name, v) in &h.values {
        let w = v.len() / h.n;
        o.values
            .insert(name.clone(), v[q * w..(q + 1) * w].to_vec());
    }
    o
}

/// The force stage's codec at `mantissa` bits.
fn force_codec(mantissa: u32) -> Result<HostCodec, String> {
    let path = pgdl_dir().join("sph_force.pgdl");
    let src = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let m = mantissa.to_string();
    let mut ov: Vec<(&str, &str)> = overrides_of("sph_force")
        .iter()
        .copied()
        .filter(|(k, _)| *k != "NMAN")
        .collect();
    ov.push(("NMAN", &m));
    let bs = Bitstream::from_pipeline("sph_force", &src, &ov, &BuildOptions::default())
        .map_err(|e| e.to_string())?;
    let pipe = bs
        .mock_pipeline()
        .ok_or("no mock payload")?
        .map_err(|e| e.to_string())?;
    HostCodec::new(&pipe).map_err(|e| e.to_string())
}

/// Every pair term `t_ij` of particle i summed in absolute value per component, and the
/// number of non-zero terms, from the stage run against one j at a time.
fn term_sums(
    w: Width,
    arr: &HostArrays,
    threads: usize,
) -> Result<(Vec<[f64; 3]>, Vec<usize>), String> {
    let n = arr.n;
    let codec = match w {
        Width::Mantissa(m) => Some(force_codec(m)?),
        Width::F64 => None,
    };
    let ev = Evaluator::Fast { threads, block: 0 };
    let mut s = vec![[0.0; 3]; n];
    let mut k = vec![0usize; n];
    for q in 0..n {
        let j = one(arr, q);
        let r = match &codec {
            Some(c) => {
                let r = progrape::run_direct(c, arr, &j, 1, ev).map_err(|e| e.to_string())?;
                progrape::accumulate(c, n, &r).map_err(|e| e.to_string())?
            }
            None => progrape::reference::sph_force(arr, &j, threads).map_err(|e| e.to_string())?,
        };
        let a = &r.values["a"];
        for i in 0..n {
            let t = [a[3 * i], a[3 * i + 1], a[3 * i + 2]];
            if t.iter().any(|c| *c != 0.0) {
                k[i] += 1;
            }
            for c in 0..3 {
                s[i][c] += t[c].abs();
            }
        }
    }
    Ok((s, k))
}

/// Stage 1, the host step and stage 2 of `p` on `w`, and the momentum check of the
/// result.
pub fn check(p: &Particles, w: Width, threads: usize) -> Result<MomentumCheck, String> {
    let sph = Sph::new(5.0 / 3.0, Algorithm::B { n_group: 64 }).map_err(|e| e.to_string())?;
    let emu = match w {
        Width::Mantissa(n) => Some(emulators(n, threads)?),
        Width::F64 => None,
    };
    let mut dev = match &emu {
        Some(e) => Device::Emulator(e),
        None => Device::Native { threads },
    };
    let st = sph.step(&mut dev, p).map_err(|e| e.to_string())?;
    let a = st.forces.a;
    let n = p.len();
    let m = p.m[0];
    if p.m.iter().any(|&x| x != m) {
        return Err("the momentum check needs equal masses (module text)".into());
    }
    let (s, k) = term_sums(w, &force_arrays(p, &st.inputs), threads)?;
    let u = unit_roundoff(w);
    let e = 2f64.powi(-53);
    let mut total = [0.0; 3];
    let mut bound = [0.0; 3];
    let mut scale = [0.0; 3];
    for c in 0..3 {
        total[c] = neumaier(a.iter().map(|a| m * a[c]));
        scale[c] = neumaier(a.iter().map(|a| m * a[c].abs()));
        // The accumulators, the float64 chunk sums (gamma_{n_i} in float64), the terms'
        // own scaling in term_sums (one rounding each).
        let acc: f64 = (0..n)
            .map(|i| {
                let nk = k[i].max(1);
                (gamma_k(nk - 1, u) + gamma_k(nk, e)) * s[i][c] * (1.0 + 2.0 * e)
            })
            .sum();
        // The scaling of each a_i (one rounding), the product m a_i (one), the
        // compensated sum's own error.
        bound[c] = m * acc * (1.0 + 2.0 * e)
            + 2.0 * e * scale[c]
            + 2.0 * e * total[c].abs()
            + 4.0 * n as f64 * e * e * scale[c];
    }
    Ok(MomentumCheck {
        total,
        bound,
        scale,
        mean_terms: k.iter().sum::<usize>() as f64 / n as f64,
        a,
    })
}

/// A short run's momentum drift against its bound.
#[derive(Debug, Clone, PartialEq)]
pub struct MomentumDrift {
    /// `|P_c(t) - P_c(0)|` per component after the run.
    pub drift: [f64; 3],
    /// Its bound: the evaluations' bounds times their half steps, the kicks' float64
    /// roundings and the two diagnostics' own error.
    pub bound: [f64; 3],
    /// `sum_i m |v_i|` per component at the end (the scale of P).
    pub scale: [f64; 3],
    /// Steps taken.
    pub steps: usize,
}

/// `steps` kick-drift-kick steps of `dt` on `w` (the force at the drifted positions and
/// half-kicked velocities), the total momentum measured before and after.
pub fn drift(
    p: &Particles,
    w: Width,
    steps: usize,
    dt: f64,
    threads: usize,
) -> Result<MomentumDrift, String> {
    let mut p = p.clone();
    let m = p.m[0];
    let n = p.len() as f64;
    let e = 2f64.powi(-53);
    // A diagnostic's error per component: the products m v (one rounding each) and the
    // compensated sum.
    let momentum = |p: &Particles| -> ([f64; 3], [f64; 3]) {
        let mut total = [0.0; 3];
        let mut err = [0.0; 3];
        for c in 0..3 {
            total[c] = neumaier(p.v.iter().map(|v| m * v[c]));
            let s = neumaier(p.v.iter().map(|v| m * v[c].abs()));
            err[c] = e * s + 2.0 * e * total[c].abs() + 4.0 * n * e * e * s;
        }
        (total, err)
    };
    let (p0, err0) = momentum(&p);
    let mut bound = err0;
    let mut ev = check(&p, w, threads)?;
    let kick = |p: &mut Particles, a: &[[f64; 3]], bound: &mut [f64; 3]| {
        for (v, a) in p.v.iter_mut().zip(a) {
            for c in 0..3 {
                let d = 0.5 * dt * a[c];
                v[c] += d;
                // The product and the sum, one rounding each.
                bound[c] += m * e * (d.abs() + v[c].abs());
            }
        }
    };
    for _ in 0..steps {
        for (b, eb) in bound.iter_mut().zip(&ev.bound) {
            *b += 0.5 * dt * eb;
        }
        kick(&mut p, &ev.a, &mut bound);
        for (x, v) in p.x.iter_mut().zip(&p.v) {
            for c in 0..3 {
                x[c] += dt * v[c];
            }
        }
        ev = check(&p, w, threads)?;
        for (b, eb) in bound.iter_mut().zip(&ev.bound) {
            *b += 0.5 * dt * eb;
        }
        kick(&mut p, &ev.a, &mut bound);
    }
    let (p1, err1) = momentum(&p);
    let mut drift = [0.0; 3];
    let mut scale = [0.0; 3];
    for c in 0..3 {
        drift[c] = (p1[c] - p0[c]).abs();
        bound[c] += err1[c];
        scale[c] = p.v.iter().map(|v| m * v[c].abs()).sum();
    }
    Ok(MomentumDrift {
        drift,
        bound,
        scale,
        steps,
    })
}
