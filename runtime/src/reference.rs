//! Plain `f64` kernels of the shipped pipelines' physics, the float64 references that
//! benchmarks and accuracy checks compare the board against.
//!
//! Each follows its PGDL file's formulas (`bitstreams/pgdl/*.pgdl`) in double precision,
//! direct summation over all pairs, i split over threads. Inputs and outputs are host
//! arrays keyed by the pipelines' host names, so a kernel's output compares with the
//! board's results name by name.
//!
//! - [`gravity`]: `a_i = sum_j m_j (x_j - x_i) / (r^2 + eps^2)^(3/2)` and the potential
//!   `p_i = sum_j m_j / (r^2 + eps^2)^(1/2)` (positive, the GRAPE-5 convention; pairs at
//!   distance 0 count in `p` with the softening alone), for `gravity_g5`,
//!   `gravity_lns17` and `gravity_f32`.
//! - [`sph_density`]: stage 1 of the seed's SPH (eqs. 4 to 7): `rho`, `divv`, `rotx`,
//!   `roty`, `rotz`, `nnb`, with the cubic spline `W = w(q) / (pi h^3)`, `h = (h_i + h_j) /
//!   2`.
//! - [`sph_force_with`]: stage 2 (eqs. 8 to 13): `a` and `dudt` with the artificial
//!   viscosity of parameters alpha and beta ([`Viscosity`], eta 0.01) from the physical
//!   sound speed `c` and switch `f`; [`sph_force`] the same on the pipeline's own inputs,
//!   `c = (alpha / beta) c_s` and `f = beta s` ([`Viscosity::pipeline`]), which is what the
//!   `sph_force` pipeline computes from the same host arrays.

use pgr::emu::HostArrays;
pub use pgr::sph::Viscosity;

use crate::error::{Error, Result};

/// An input array of `n * len` values (or `len` for a one-for-all value when
/// `broadcast`).
fn input<'a>(h: &'a HostArrays, name: &str, len: usize, broadcast: bool) -> Result<&'a [f64]> {
    let v = h.values.get(name).ok_or_else(|| Error::BadRequest {
        reason: format!("the float64 reference needs the array `{name}`"),
    })?;
    if v.len() == h.n * len || (broadcast && v.len() == len) {
        Ok(v)
    } else {
        Err(Error::BadRequest {
            reason: format!(
                "`{name}` holds {} values, {} particles of {len} need {}",
                v.len(),
                h.n,
                h.n * len
            ),
        })
    }
}

/// Fills `out` (`width` values per i-particle) row by row with `row(p, &mut out_row)`,
/// the rows split over `threads` threads (0: all cores).
fn rows(out: &mut [f64], width: usize, threads: usize, row: impl Fn(usize, &mut [f64]) + Sync) {
    let n = out.len() / width.max(1);
    let threads = match threads {
        0 => std::thread::available_parallelism().map_or(1, |t| t.get()),
        t => t,
    }
    .clamp(1, n.max(1));
    let per = n.div_ceil(threads).max(1);
    std::thread::scope(|s| {
        for (k, part) in out.chunks_mut(per * width).enumerate() {
            let row = &row;
            s.spawn(move || {
                for (q, o) in part.chunks_mut(width).enumerate() {
                    row(k * per + q, o);
                }
            });
        }
    });
}

/// Splits `flat` (`width` values per particle) into the named arrays of `names` with
/// their lengths.
fn unflatten(n: usize, flat: &[f64], names: &[(&str, usize)]) -> HostArrays {
    let width: usize = names.iter().map(|(_, l)| l).sum();
    let mut out = HostArrays::new(n);
    let mut at = 0;
    for (name, len) in names {
        let mut v = Vec::with_capacity(n * len);
        for p in 0..n {
            v.extend_from_slice(&flat[p * width + at..p * width + at + len]);
        }
        out.values.insert(name.to_string(), v);
        at += len;
    }
    out
}

/// Direct-summation gravity in `f64`: `a` (3 per particle) and `p` (see the module text).
/// i needs `x` and `eps2` (one value or one per particle), j needs `x` and `m`.
pub fn gravity(i: &HostArrays, j: &HostArrays, threads: usize) -> Result<HostArrays> {
    let (xi, e2) = (input(i, "x", 3, false)?, input(i, "eps2", 1, true)?);
    let (xj, mj) = (input(j, "x", 3, false)?, input(j, "m", 1, false)?);
    let mut flat = vec![0.0; 4 * i.n];
    rows(&mut flat, 4, threads, |p, o| {
        let eps2 = if e2.len() == 1 { e2[0] } else { e2[p] };
        let (px, py, pz) = (xi[3 * p], xi[3 * p + 1], xi[3 * p + 2]);
        let mut acc = [0.0f64; 4];
        for (q, &m) in mj.iter().enumerate() {
            let dx = xj[3 * q] - px;
            let dy = xj[3 * q + 1] - py;
            let dz = xj[3 * q + 2] - pz;
            let r2 = dx * dx + dy * dy + dz * dz + eps2;
            if r2 <= 0.0 {
                continue;
            }
            let rinv = 1.0 / r2.sqrt();
            let mr3 = m * rinv * rinv * rinv;
            acc[0] += mr3 * dx;
            acc[1] += mr3 * dy;
            acc[2] += mr3 * dz;
            acc[3] += m * rinv;
        }
        o.copy_from_slice(&acc);
    });
    Ok(unflatten(i.n, &flat, &[("a", 3), ("p", 1)]))
}

/// The cubic spline's `w(q)` from `q^2` (`W = w(q) / (pi h^3)`), zero from `q = 2` on.
pub fn spline_w(q2: f64) -> f64 {
    let q = q2.sqrt();
    match q {
        q if q < 1.0 => 1.0 - 1.5 * q2 + 0.75 * q2 * q,
        q if q < 2.0 => 0.25 * (2.0 - q) * (2.0 - q) * (2.0 - q),
        _ => 0.0,
    }
}

/// The cubic spline's `w'(q) / q` from `q^2` (`grad W = r w'(q)/q / (pi h^5)`).
pub fn spline_dw_over_q(q2: f64) -> f64 {
    let q = q2.sqrt();
    match q {
        q if q < 1.0 => -3.0 + 2.25 * q,
        q if q < 2.0 => -0.75 * (2.0 - q) * (2.0 - q) / q,
        _ => 0.0,
    }
}

fn sub3(a: &[f64], p: usize, b: &[f64], q: usize) -> [f64; 3] {
    [
        a[3 * p] - b[3 * q],
        a[3 * p + 1] - b[3 * q + 1],
        a[3 * p + 2] - b[3 * q + 2],
    ]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// SPH stage 1 in `f64`: `rho`, `divv` (`rho div v`), `rotx`, `roty`, `rotz` (`rho curl
/// v`) and `nnb` (pairs with `r < 2 h_ij`, the particle itself included). i needs `x`,
/// `v`, `h`; j needs `x`, `v`, `m`, `h`.
pub fn sph_density(i: &HostArrays, j: &HostArrays, threads: usize) -> Result<HostArrays> {
    let (xi, vi, hi) = (
        input(i, "x", 3, false)?,
        input(i, "v", 3, false)?,
        input(i, "h", 1, false)?,
    );
    let (xj, vj, mj, hj) = (
        input(j, "x", 3, false)?,
        input(j, "v", 3, false)?,
        input(j, "m", 1, false)?,
        input(j, "h", 1, false)?,
    );
    let mut flat = vec![0.0; 6 * i.n];
    rows(&mut flat, 6, threads, |p, o| {
        let mut acc = [0.0f64; 6];
        for q in 0..j.n {
            let dx = sub3(xi, p, xj, q);
            let dv = sub3(vi, p, vj, q);
            let hinv = 2.0 / (hi[p] + hj[q]);
            let hinv2 = hinv * hinv;
            let q2 = dot(dx, dx) * hinv2;
            let w = spline_w(q2) * hinv2 * hinv;
            let mgw = mj[q] * spline_dw_over_q(q2) * hinv2 * hinv2 * hinv;
            acc[0] += mj[q] * w;
            acc[1] += mgw * dot(dv, dx);
            acc[2] += mgw * (dv[1] * dx[2] - dv[2] * dx[1]);
            acc[3] += mgw * (dv[2] * dx[0] - dv[0] * dx[2]);
            acc[4] += mgw * (dv[0] * dx[1] - dv[1] * dx[0]);
            if q2 < 4.0 {
                acc[5] += 1.0;
            }
        }
        let s = std::f64::consts::FRAC_1_PI;
        o.copy_from_slice(&[
            acc[0] * s,
            -acc[1] * s,
            acc[2] * s,
            acc[3] * s,
            acc[4] * s,
            acc[5],
        ]);
    });
    Ok(unflatten(
        i.n,
        &flat,
        &[
            ("rho", 1),
            ("divv", 1),
            ("rotx", 1),
            ("roty", 1),
            ("rotz", 1),
            ("nnb", 1),
        ],
    ))
}

/// SPH stage 2 in `f64` on the `sph_force` pipeline's host arrays: `a` (3 per particle)
/// and `dudt`. i and j need `x`, `v`, `h`, `rho`, `pr` (`P / rho^2`), `c` and `f` as the
/// pipeline takes them (`(alpha / beta) c_s` and `beta s`, [`Viscosity::pipeline`]: the
/// viscosity is `f_ij (mu^2 - c_ij mu) / rho_ij`); j also `m`.
pub fn sph_force(i: &HostArrays, j: &HostArrays, threads: usize) -> Result<HostArrays> {
    force_kernel(i, j, threads, 1.0, 1.0)
}

/// SPH stage 2 in `f64` with the physical sound speed `c` and switch `f` of eq. 12 in the
/// host arrays and the viscosity `visc`: `Pi_ij = f_ij (beta mu^2 - alpha c_ij mu) /
/// rho_ij` (eq. 10); the other arrays as [`sph_force`].
pub fn sph_force_with(
    i: &HostArrays,
    j: &HostArrays,
    threads: usize,
    visc: Viscosity,
) -> Result<HostArrays> {
    force_kernel(i, j, threads, visc.alpha(), visc.beta())
}

fn force_kernel(
    i: &HostArrays,
    j: &HostArrays,
    threads: usize,
    alpha: f64,
    beta: f64,
) -> Result<HostArrays> {
    fn side(h: &HostArrays) -> Result<[&[f64]; 7]> {
        Ok([
            input(h, "x", 3, false)?,
            input(h, "v", 3, false)?,
            input(h, "h", 1, false)?,
            input(h, "rho", 1, false)?,
            input(h, "pr", 1, false)?,
            input(h, "c", 1, false)?,
            input(h, "f", 1, false)?,
        ])
    }
    let [xi, vi, hi, ri, pi, ci, fi] = side(i)?;
    let [xj, vj, hj, rj, pj, cj, fj] = side(j)?;
    let mj = input(j, "m", 1, false)?;
    const ETA: f64 = 0.01;
    let mut flat = vec![0.0; 4 * i.n];
    rows(&mut flat, 4, threads, |p, o| {
        let mut acc = [0.0f64; 4];
        for q in 0..j.n {
            let dx = sub3(xi, p, xj, q);
            let dv = sub3(vi, p, vj, q);
            let r2 = dot(dx, dx);
            let vdotr = dot(dv, dx);
            let h = 0.5 * (hi[p] + hj[q]);
            let hinv = 1.0 / h;
            let hinv2 = hinv * hinv;
            let mgw = mj[q] * spline_dw_over_q(r2 * hinv2) * hinv2 * hinv2 * hinv;
            let mu = if vdotr < 0.0 {
                h * vdotr / (r2 + ETA * h * h)
            } else {
                0.0
            };
            let c = 0.5 * (ci[p] + cj[q]);
            let rho = 0.5 * (ri[p] + rj[q]);
            let f = 0.5 * (fi[p] + fj[q]);
            let visc = (beta * mu * mu - alpha * c * mu) * f / rho;
            let k = (pi[p] + pj[q] + visc) * mgw;
            acc[0] += k * dx[0];
            acc[1] += k * dx[1];
            acc[2] += k * dx[2];
            acc[3] += (pi[p] + 0.5 * visc) * mgw * vdotr;
        }
        let s = std::f64::consts::FRAC_1_PI;
        o.copy_from_slice(&[-acc[0] * s, -acc[1] * s, -acc[2] * s, acc[3] * s]);
    });
    Ok(unflatten(i.n, &flat, &[("a", 3), ("dudt", 1)]))
}

/// The float64 reference of a shipped pipeline by name, `None` for a pipeline without
/// one.
pub fn for_pipeline(
    name: &str,
    i: &HostArrays,
    j: &HostArrays,
    threads: usize,
) -> Option<Result<HostArrays>> {
    match name {
        "gravity_g5" | "gravity_g5u" | "gravity_lns17" | "gravity_f32" => {
            Some(gravity(i, j, threads))
        }
        "sph_density" => Some(sph_density(i, j, threads)),
        "sph_force" => Some(sph_force(i, j, threads)),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_bodies_attract_with_the_right_magnitude() {
        let x = vec![0.0, 0.0, 0.0, 0.5, 0.0, 0.0];
        let i = HostArrays::new(2)
            .with("x", x.clone())
            .with("eps2", vec![0.0]);
        let j = HostArrays::new(2).with("x", x).with("m", vec![1.0, 2.0]);
        let g = gravity(&i, &j, 2).expect("gravity");
        // a_0 = 2 / 0.25 towards +x, a_1 = 1 / 0.25 towards -x; p_0 = 2 / 0.5.
        assert_eq!(g.values["a"], vec![8.0, 0.0, 0.0, -4.0, 0.0, 0.0]);
        assert_eq!(g.values["p"], vec![4.0, 2.0]);
    }

    #[test]
    fn threads_do_not_change_the_sums() {
        let n = 37;
        let x: Vec<f64> = (0..3 * n)
            .map(|k| ((k * 7919) % 101) as f64 / 101.0)
            .collect();
        let i = HostArrays::new(n)
            .with("x", x.clone())
            .with("eps2", vec![1e-3]);
        let j = HostArrays::new(n).with("x", x).with("m", vec![0.1; n]);
        let one = gravity(&i, &j, 1).expect("1 thread");
        for t in [2, 3, 8, 64] {
            assert_eq!(gravity(&i, &j, t).expect("threads"), one, "{t} threads");
        }
    }

    #[test]
    fn the_spline_is_normalised_and_smooth() {
        // 4 pi int_0^2 q^2 w(q) dq = pi: W integrates to 1.
        let steps = 200_000;
        let dq = 2.0 / steps as f64;
        let integral: f64 = (0..steps)
            .map(|k| {
                let q = (k as f64 + 0.5) * dq;
                4.0 * q * q * spline_w(q * q) * dq
            })
            .sum();
        assert!((integral - 1.0).abs() < 1e-6, "{integral}");
        // Continuous at q = 1 and zero at q = 2; w'(q)/q matches the derivative of w.
        assert!((spline_w(1.0 - 1e-12) - spline_w(1.0 + 1e-12)).abs() < 1e-9);
        assert_eq!(spline_w(4.0), 0.0);
        for q in [0.3, 0.9, 1.2, 1.7] {
            let d = (spline_w((q + 1e-6) * (q + 1e-6)) - spline_w((q - 1e-6) * (q - 1e-6))) / 2e-6;
            assert!((d / q - spline_dw_over_q(q * q)).abs() < 1e-6, "q {q}");
        }
    }

    #[test]
    fn missing_or_short_arrays_are_refused() {
        let i = HostArrays::new(2).with("x", vec![0.0; 6]);
        let j = HostArrays::new(2)
            .with("x", vec![0.0; 6])
            .with("m", vec![1.0; 2]);
        assert!(matches!(gravity(&i, &j, 1), Err(Error::BadRequest { .. })));
        let i = i.with("eps2", vec![0.1]).with("x", vec![0.0; 5]);
        assert!(matches!(gravity(&i, &j, 1), Err(Error::BadRequest { .. })));
    }
}
