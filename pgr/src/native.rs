//! A Phantom-GRAPE-class `f32` gravity kernel: the baseline the emulator's speed is
//! quoted against, and a direct-summation backend for hosts without a board.
//!
//! [`gravity_f32`] computes, for every i-particle,
//!
//! ```text
//! a_i = sum_j m_j (x_j - x_i) / (r^2 + eps^2)^(3/2)
//! p_i = sum_j m_j / (r^2 + eps^2)^(1/2)
//! ```
//!
//! (the potential positive, as in the GRAPE-5 convention of `gravity_g5`), in the way of
//! Phantom-GRAPE (Tanikawa, Yoshikawa, Okamoto and Nitadori 2012, 2013; its PG5 kernel,
//! `ccsoni/Phantom-GRAPE`): i-particles in the lanes of vector registers, j-particles
//! streamed from memory and broadcast, `1 / sqrt` from the hardware's approximate
//! reciprocal square root refined by one Newton-Raphson step, accumulation in `f32`.
//!
//! # Levels
//!
//! The kernel runs at the instruction-set level of [`crate::simd::level`] (so `PGR_SIMD`
//! and [`crate::simd::force`] cap it as they cap the emulator):
//! * [`Level::Avx512`]: 16 lanes, two registers of i (32 i-particles per j sweep),
//!   `vrsqrt14ps` (relative error below 2^-14), FMA;
//! * [`Level::Avx2`]: 8 lanes, two registers of i, `vrsqrtps` (below 1.5 * 2^-12), FMA
//!   (when the processor has no FMA the portable kernel runs instead: [`kernel_level`]);
//! * [`Level::Portable`]: SSE2, 4 lanes, two registers of i, `rsqrtps`, no FMA.
//!
//! After the Newton step the reciprocal square root is within a few `f32` ulps, so the
//! force error is set by `f32` positions and accumulation: on the `emulator` benchmark's
//! ball of 4096 particles the relative rms force error against `f64` is about `1e-6`, well
//! below PG5's `2.5e-5`.
//!
//! # Reference twin
//!
//! [`gravity_f32_scalar`] is the same arithmetic written as plain scalar Rust, one pair at
//! a time, with the level's seed instruction and the level's use of FMA; the tests prove
//! the vector kernels equal to it bit for bit on every level the processor has. (The seed
//! differs between processors and between `rsqrtps` and `vrsqrt14ps`, so results are
//! reproducible per processor and level, not across them.)
//!
//! # Special cases
//!
//! A pair at zero distance with `eps2 == 0` contributes nothing (as on the board: the
//! zero separation is a zero everywhere), instead of infinity. Inputs must be finite and
//! `eps2 >= 0`; anything else is a [`NativeError`].

#![allow(unsafe_code)]

pub mod mixed;

use crate::simd::Level;

/// Errors of [`gravity_f32`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NativeError {
    /// The output does not have one entry per i-particle.
    #[error(
        "gravity_f32: {i} i-particles but {out} output entries; give one [ax, ay, az, p] per i-particle"
    )]
    Length {
        /// i-particles given.
        i: usize,
        /// Output entries given.
        out: usize,
    },
    /// A position or mass is NaN or infinite.
    #[error("gravity_f32: {role}-particle {index} has a non-finite coordinate or mass {value}")]
    NotFinite {
        /// `i` or `j`.
        role: &'static str,
        /// The particle.
        index: usize,
        /// The offending value.
        value: f32,
    },
    /// The softening is negative, NaN or infinite.
    #[error("gravity_f32: eps2 = {0}; the squared softening must be finite and >= 0")]
    Eps2(f32),
}

/// The level [`gravity_f32`] runs at on this thread: [`crate::simd::level`], lowered to
/// [`Level::Portable`] from [`Level::Avx2`] when the processor lacks FMA.
pub fn kernel_level() -> Level {
    let l = crate::simd::level();
    #[cfg(target_arch = "x86_64")]
    if l >= Level::Avx2 && !std::is_x86_feature_detected!("fma") {
        return Level::Portable;
    }
    l
}

fn validate(
    i: &[[f32; 3]],
    j: &[[f32; 4]],
    eps2: f32,
    out: &[[f32; 4]],
) -> Result<(), NativeError> {
    if out.len() != i.len() {
        return Err(NativeError::Length {
            i: i.len(),
            out: out.len(),
        });
    }
    if !(eps2.is_finite() && eps2 >= 0.0) {
        return Err(NativeError::Eps2(eps2));
    }
    let bad = |role, p: &[f32], index| {
        p.iter()
            .find(|v| !v.is_finite())
            .map(|&value| NativeError::NotFinite { role, index, value })
    };
    for (k, p) in i.iter().enumerate() {
        if let Some(e) = bad("i", p, k) {
            return Err(e);
        }
    }
    for (k, p) in j.iter().enumerate() {
        if let Some(e) = bad("j", p, k) {
            return Err(e);
        }
    }
    Ok(())
}

/// Accelerations and potentials of the i-particles `i` (positions) from the j-particles
/// `j` (`[x, y, z, m]`) with squared softening `eps2`, into `out` (`[ax, ay, az, p]` per
/// i-particle; see the module docs for the formulas and the levels). On an error `out` is
/// left as it was.
pub fn gravity_f32(
    i: &[[f32; 3]],
    j: &[[f32; 4]],
    eps2: f32,
    out: &mut [[f32; 4]],
) -> Result<(), NativeError> {
    validate(i, j, eps2, out)?;
    run(kernel_level(), i, j, eps2, out);
    Ok(())
}

/// [`gravity_f32`] at `level`, capped by [`kernel_level`] (a level the processor does not
/// have runs the highest one it has).
pub fn gravity_f32_at(
    level: Level,
    i: &[[f32; 3]],
    j: &[[f32; 4]],
    eps2: f32,
    out: &mut [[f32; 4]],
) -> Result<(), NativeError> {
    validate(i, j, eps2, out)?;
    run(level.min(kernel_level()), i, j, eps2, out);
    Ok(())
}

/// The reference twin of [`gravity_f32_at`]: the same arithmetic one pair at a time in
/// scalar code, with the seed and the FMA use of `level` (capped as there).
pub fn gravity_f32_scalar(
    level: Level,
    i: &[[f32; 3]],
    j: &[[f32; 4]],
    eps2: f32,
    out: &mut [[f32; 4]],
) -> Result<(), NativeError> {
    validate(i, j, eps2, out)?;
    let level = level.min(kernel_level());
    let fma = level >= Level::Avx2;
    let mad = |a: f32, b: f32, c: f32| if fma { a.mul_add(b, c) } else { a * b + c };
    for (xi, o) in i.iter().zip(out.iter_mut()) {
        let mut acc = [0f32; 4];
        for p in j {
            let dx = p[0] - xi[0];
            let dy = p[1] - xi[1];
            let dz = p[2] - xi[2];
            let r2 = mad(dz, dz, mad(dy, dy, mad(dx, dx, eps2)));
            let y0 = seed(level, r2);
            let h = r2 * 0.5;
            let t = h * y0;
            let u = if fma {
                (-t).mul_add(y0, 1.5)
            } else {
                1.5 - t * y0
            };
            let y1 = if r2 != 0.0 { y0 * u } else { 0.0 };
            let mr = p[3] * y1;
            let y2 = y1 * y1;
            let mr3 = mr * y2;
            acc[0] = mad(mr3, dx, acc[0]);
            acc[1] = mad(mr3, dy, acc[1]);
            acc[2] = mad(mr3, dz, acc[2]);
            acc[3] += mr;
        }
        *o = acc;
    }
    Ok(())
}

/// The approximate `1 / sqrt(x)` of `level`'s kernel for one value.
fn seed(level: Level, x: f32) -> f32 {
    #[cfg(target_arch = "x86_64")]
    {
        if level == Level::Avx512 {
            // SAFETY: `level` is capped by `kernel_level`, which reports Avx512 only when
            // `crate::simd::detect` found avx512f (among others) on this processor.
            unsafe { seed14(x) }
        } else {
            // SAFETY: SSE is part of the x86-64 baseline every such processor has.
            unsafe { seed_sse(x) }
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = level;
        1.0 / x.sqrt()
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "sse")]
fn seed_sse(x: f32) -> f32 {
    use std::arch::x86_64::*;
    _mm_cvtss_f32(_mm_rsqrt_ss(_mm_set_ss(x)))
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn seed14(x: f32) -> f32 {
    use std::arch::x86_64::*;
    _mm_cvtss_f32(_mm_rsqrt14_ss(_mm_setzero_ps(), _mm_set_ss(x)))
}

/// Runs the vector kernel of `level` (already capped by [`kernel_level`]).
fn run(level: Level, i: &[[f32; 3]], j: &[[f32; 4]], eps2: f32, out: &mut [[f32; 4]]) {
    #[cfg(target_arch = "x86_64")]
    match level {
        Level::Avx512 => {
            // SAFETY: `level` comes from `kernel_level` (possibly lowered), which reports
            // Avx512 only when avx512f, avx2 and the rest of that level were detected; every
            // AVX-512 processor has FMA, and `kernel_level` also checks it for Avx2 and up.
            unsafe { x86::avx512(i, j, eps2, out) }
        }
        Level::Avx2 => {
            // SAFETY: `kernel_level` reports Avx2 (or higher) only when avx2 was detected
            // by `crate::simd` and fma here.
            unsafe { x86::avx2(i, j, eps2, out) }
        }
        Level::Portable => {
            // SAFETY: SSE2 is part of the x86-64 baseline every such processor has.
            unsafe { x86::sse(i, j, eps2, out) }
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = level;
        // The scalar twin is the kernel elsewhere; its inputs were validated by the caller.
        let _ = gravity_f32_scalar(Level::Portable, i, j, eps2, out);
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    //! The vector kernels. Each takes blocks of `NV` registers of i-particles (padded with
    //! copies of the last one), sweeps all j over them (each j broadcast once per block),
    //! and stores the lanes that hold real i-particles. Per pair: the separation, `r^2` by
    //! (fused) multiply-adds onto `eps2`, the seed, one Newton step
    //! `y1 = y0 (1.5 - (r^2 / 2) y0 y0)` masked to 0 where `r^2 == 0`, `m y1`, `m y1^3`,
    //! three (fused) multiply-adds and one add into the accumulators: the order of
    //! [`super::gravity_f32_scalar`].

    use std::arch::x86_64::*;

    /// i-registers per block.
    const NV: usize = 2;

    /// The block of i-particles from `k0` as coordinate arrays of `NV * W` lanes, padded
    /// with the last particle.
    fn gather_i<const N: usize>(i: &[[f32; 3]], k0: usize) -> [[f32; N]; 3] {
        let last = i.len() - 1;
        let mut c = [[0f32; N]; 3];
        for l in 0..N {
            let p = i[(k0 + l).min(last)];
            for d in 0..3 {
                c[d][l] = p[d];
            }
        }
        c
    }

    /// Copies the accumulated lanes of the block at `k0` into `out`.
    fn scatter<const N: usize>(acc: &[[f32; N]; 4], k0: usize, out: &mut [[f32; 4]]) {
        for (l, o) in out.iter_mut().skip(k0).take(N).enumerate() {
            *o = [acc[0][l], acc[1][l], acc[2][l], acc[3][l]];
        }
    }

    /// SSE2 (portable level): 4 lanes, no FMA.
    #[target_feature(enable = "sse2")]
    pub(super) fn sse(i: &[[f32; 3]], j: &[[f32; 4]], eps2: f32, out: &mut [[f32; 4]]) {
        const W: usize = 4;
        const N: usize = W * NV;
        let mut k0 = 0;
        while k0 < i.len() {
            let c = gather_i::<N>(i, k0);
            let ld = |d: usize, v: usize| {
                let s = &c[d][v * W..v * W + W];
                _mm_setr_ps(s[0], s[1], s[2], s[3])
            };
            let xi: [[__m128; NV]; 3] = std::array::from_fn(|d| std::array::from_fn(|v| ld(d, v)));
            let mut acc = [[_mm_setzero_ps(); NV]; 4];
            let (e2, half, three_half, zero) = (
                _mm_set1_ps(eps2),
                _mm_set1_ps(0.5),
                _mm_set1_ps(1.5),
                _mm_setzero_ps(),
            );
            for p in j {
                let (xj, yj, zj, mj) = (
                    _mm_set1_ps(p[0]),
                    _mm_set1_ps(p[1]),
                    _mm_set1_ps(p[2]),
                    _mm_set1_ps(p[3]),
                );
                for v in 0..NV {
                    let dx = _mm_sub_ps(xj, xi[0][v]);
                    let dy = _mm_sub_ps(yj, xi[1][v]);
                    let dz = _mm_sub_ps(zj, xi[2][v]);
                    let r2 = _mm_add_ps(_mm_mul_ps(dx, dx), e2);
                    let r2 = _mm_add_ps(_mm_mul_ps(dy, dy), r2);
                    let r2 = _mm_add_ps(_mm_mul_ps(dz, dz), r2);
                    let y0 = _mm_rsqrt_ps(r2);
                    let t = _mm_mul_ps(_mm_mul_ps(r2, half), y0);
                    let u = _mm_sub_ps(three_half, _mm_mul_ps(t, y0));
                    let y1 = _mm_and_ps(_mm_mul_ps(y0, u), _mm_cmpneq_ps(r2, zero));
                    let mr = _mm_mul_ps(mj, y1);
                    let mr3 = _mm_mul_ps(mr, _mm_mul_ps(y1, y1));
                    acc[0][v] = _mm_add_ps(_mm_mul_ps(mr3, dx), acc[0][v]);
                    acc[1][v] = _mm_add_ps(_mm_mul_ps(mr3, dy), acc[1][v]);
                    acc[2][v] = _mm_add_ps(_mm_mul_ps(mr3, dz), acc[2][v]);
                    acc[3][v] = _mm_add_ps(acc[3][v], mr);
                }
            }
            let mut a = [[0f32; N]; 4];
            for (d, row) in a.iter_mut().enumerate() {
                for v in 0..NV {
                    let s = &mut row[v * W..v * W + W];
                    // SAFETY: `s` is a slice of W = 4 f32s; `_mm_storeu_ps` writes exactly 4
                    // unaligned f32s to it.
                    unsafe { _mm_storeu_ps(s.as_mut_ptr(), acc[d][v]) };
                }
            }
            scatter(&a, k0, out);
            k0 += N;
        }
    }

    /// AVX2 with FMA: 8 lanes.
    ///
    /// # Safety
    /// The processor must have AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn avx2(i: &[[f32; 3]], j: &[[f32; 4]], eps2: f32, out: &mut [[f32; 4]]) {
        const W: usize = 8;
        const N: usize = W * NV;
        let mut k0 = 0;
        while k0 < i.len() {
            let c = gather_i::<N>(i, k0);
            let ld = |d: usize, v: usize| {
                let s = &c[d][v * W..v * W + W];
                _mm256_setr_ps(s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7])
            };
            let xi: [[__m256; NV]; 3] = std::array::from_fn(|d| std::array::from_fn(|v| ld(d, v)));
            let mut acc = [[_mm256_setzero_ps(); NV]; 4];
            let (e2, half, three_half, zero) = (
                _mm256_set1_ps(eps2),
                _mm256_set1_ps(0.5),
                _mm256_set1_ps(1.5),
                _mm256_setzero_ps(),
            );
            for p in j {
                let (xj, yj, zj, mj) = (
                    _mm256_set1_ps(p[0]),
                    _mm256_set1_ps(p[1]),
                    _mm256_set1_ps(p[2]),
                    _mm256_set1_ps(p[3]),
                );
                for v in 0..NV {
                    let dx = _mm256_sub_ps(xj, xi[0][v]);
                    let dy = _mm256_sub_ps(yj, xi[1][v]);
                    let dz = _mm256_sub_ps(zj, xi[2][v]);
                    let r2 = _mm256_fmadd_ps(dx, dx, e2);
                    let r2 = _mm256_fmadd_ps(dy, dy, r2);
                    let r2 = _mm256_fmadd_ps(dz, dz, r2);
                    let y0 = _mm256_rsqrt_ps(r2);
                    let t = _mm256_mul_ps(_mm256_mul_ps(r2, half), y0);
                    let u = _mm256_fnmadd_ps(t, y0, three_half);
                    let nz = _mm256_cmp_ps::<_CMP_NEQ_UQ>(r2, zero);
                    let y1 = _mm256_and_ps(_mm256_mul_ps(y0, u), nz);
                    let mr = _mm256_mul_ps(mj, y1);
                    let mr3 = _mm256_mul_ps(mr, _mm256_mul_ps(y1, y1));
                    acc[0][v] = _mm256_fmadd_ps(mr3, dx, acc[0][v]);
                    acc[1][v] = _mm256_fmadd_ps(mr3, dy, acc[1][v]);
                    acc[2][v] = _mm256_fmadd_ps(mr3, dz, acc[2][v]);
                    acc[3][v] = _mm256_add_ps(acc[3][v], mr);
                }
            }
            let mut a = [[0f32; N]; 4];
            for (d, row) in a.iter_mut().enumerate() {
                for v in 0..NV {
                    let s = &mut row[v * W..v * W + W];
                    // SAFETY: `s` is a slice of W = 8 f32s; `_mm256_storeu_ps` writes exactly
                    // 8 unaligned f32s to it.
                    unsafe { _mm256_storeu_ps(s.as_mut_ptr(), acc[d][v]) };
                }
            }
            scatter(&a, k0, out);
            k0 += N;
        }
    }

    /// AVX-512 F: 16 lanes.
    ///
    /// # Safety
    /// The processor must have AVX-512 F (which implies FMA on every such processor; the
    /// caller checks FMA as well).
    #[target_feature(enable = "avx512f,avx2,fma")]
    pub(super) unsafe fn avx512(i: &[[f32; 3]], j: &[[f32; 4]], eps2: f32, out: &mut [[f32; 4]]) {
        const W: usize = 16;
        const N: usize = W * NV;
        let mut k0 = 0;
        while k0 < i.len() {
            let c = gather_i::<N>(i, k0);
            let ld = |d: usize, v: usize| {
                let s = &c[d][v * W..v * W + W];
                _mm512_setr_ps(
                    s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7], s[8], s[9], s[10], s[11],
                    s[12], s[13], s[14], s[15],
                )
            };
            let xi: [[__m512; NV]; 3] = std::array::from_fn(|d| std::array::from_fn(|v| ld(d, v)));
            let mut acc = [[_mm512_setzero_ps(); NV]; 4];
            let (e2, half, three_half, zero) = (
                _mm512_set1_ps(eps2),
                _mm512_set1_ps(0.5),
                _mm512_set1_ps(1.5),
                _mm512_setzero_ps(),
            );
            for p in j {
                let (xj, yj, zj, mj) = (
                    _mm512_set1_ps(p[0]),
                    _mm512_set1_ps(p[1]),
                    _mm512_set1_ps(p[2]),
                    _mm512_set1_ps(p[3]),
                );
                for v in 0..NV {
                    let dx = _mm512_sub_ps(xj, xi[0][v]);
                    let dy = _mm512_sub_ps(yj, xi[1][v]);
                    let dz = _mm512_sub_ps(zj, xi[2][v]);
                    let r2 = _mm512_fmadd_ps(dx, dx, e2);
                    let r2 = _mm512_fmadd_ps(dy, dy, r2);
                    let r2 = _mm512_fmadd_ps(dz, dz, r2);
                    let y0 = _mm512_rsqrt14_ps(r2);
                    let t = _mm512_mul_ps(_mm512_mul_ps(r2, half), y0);
                    let u = _mm512_fnmadd_ps(t, y0, three_half);
                    let nz = _mm512_cmp_ps_mask::<_CMP_NEQ_UQ>(r2, zero);
                    let y1 = _mm512_maskz_mul_ps(nz, y0, u);
                    let mr = _mm512_mul_ps(mj, y1);
                    let mr3 = _mm512_mul_ps(mr, _mm512_mul_ps(y1, y1));
                    acc[0][v] = _mm512_fmadd_ps(mr3, dx, acc[0][v]);
                    acc[1][v] = _mm512_fmadd_ps(mr3, dy, acc[1][v]);
                    acc[2][v] = _mm512_fmadd_ps(mr3, dz, acc[2][v]);
                    acc[3][v] = _mm512_add_ps(acc[3][v], mr);
                }
            }
            let mut a = [[0f32; N]; 4];
            for (d, row) in a.iter_mut().enumerate() {
                for v in 0..NV {
                    let s = &mut row[v * W..v * W + W];
                    // SAFETY: `s` is a slice of W = 16 f32s; `_mm512_storeu_ps` writes
                    // exactly 16 unaligned f32s to it.
                    unsafe { _mm512_storeu_ps(s.as_mut_ptr(), acc[d][v]) };
                }
            }
            scatter(&a, k0, out);
            k0 += N;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simd::force;

    fn set(n: usize, seed: u64) -> (Vec<[f32; 3]>, Vec<[f32; 4]>) {
        let mut s = seed;
        let mut f = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 40) as f32 / (1u64 << 24) as f32) - 0.5
        };
        let i: Vec<[f32; 3]> = (0..n).map(|_| [f(), f(), f()]).collect();
        let mut j: Vec<[f32; 4]> = (0..n + 5).map(|_| [f(), f(), f(), f() + 1.0]).collect();
        // Coincident pairs: j 0 sits on i 3 (or the last).
        let c = i[3.min(n - 1)];
        j[0] = [c[0], c[1], c[2], 1.0];
        (i, j)
    }

    #[test]
    fn vector_kernels_equal_scalar_twin_on_every_level() {
        for l in [Level::Portable, Level::Avx2, Level::Avx512] {
            if l > kernel_level() {
                eprintln!("native: level {l:?} not on this processor; not tested here");
                continue;
            }
            for (n, eps2) in [(1, 1e-4), (37, 1e-4), (64, 0.0), (5, 0.25)] {
                let (i, j) = set(n, n as u64);
                let mut got = vec![[7f32; 4]; n];
                let mut want = vec![[9f32; 4]; n];
                gravity_f32_at(l, &i, &j, eps2, &mut got).unwrap();
                gravity_f32_scalar(l, &i, &j, eps2, &mut want).unwrap();
                for (k, (g, w)) in got.iter().zip(&want).enumerate() {
                    let gb = g.map(f32::to_bits);
                    let wb = w.map(f32::to_bits);
                    assert_eq!(
                        gb, wb,
                        "level {l:?}, n {n}, eps2 {eps2}, i {k}: {g:?} vs {w:?}"
                    );
                    assert!(g.iter().all(|v| v.is_finite()));
                }
            }
        }
    }

    #[test]
    fn close_to_f64() {
        let (i, j) = set(50, 3);
        let eps2 = 1e-4f32;
        for l in [Level::Portable, Level::Avx2, Level::Avx512] {
            force(Some(l));
            let mut got = vec![[0f32; 4]; i.len()];
            gravity_f32(&i, &j, eps2, &mut got).unwrap();
            force(None);
            let (mut se, mut sp) = (0f64, 0f64);
            for (xi, g) in i.iter().zip(&got) {
                let mut a = [0f64; 4];
                for p in &j {
                    let d: [f64; 3] = std::array::from_fn(|c| f64::from(p[c]) - f64::from(xi[c]));
                    let r2 = d.iter().map(|v| v * v).sum::<f64>() + f64::from(eps2);
                    if r2 == 0.0 {
                        continue;
                    }
                    let ri = 1.0 / r2.sqrt();
                    let f = f64::from(p[3]) * ri * ri * ri;
                    for c in 0..3 {
                        a[c] += f * d[c];
                    }
                    a[3] += f64::from(p[3]) * ri;
                }
                let e2: f64 = (0..3).map(|c| (f64::from(g[c]) - a[c]).powi(2)).sum();
                let w2: f64 = (0..3).map(|c| a[c] * a[c]).sum();
                se += e2 / w2;
                sp += ((f64::from(g[3]) - a[3]) / a[3]).powi(2);
            }
            let (fe, pe) = ((se / 50.0).sqrt(), (sp / 50.0).sqrt());
            assert!(
                fe < 2.5e-5 && pe < 2.5e-5,
                "{l:?}: force rms {fe:e}, potential rms {pe:e}"
            );
        }
    }

    #[test]
    fn bad_input_is_refused_and_output_untouched() {
        let (i, mut j) = set(4, 1);
        let mut out = vec![[3f32; 4]; 4];
        assert!(matches!(
            gravity_f32(&i, &j, 1e-4, &mut out[..3]),
            Err(NativeError::Length { i: 4, out: 3 })
        ));
        assert!(matches!(
            gravity_f32(&i, &j, -1.0, &mut out),
            Err(NativeError::Eps2(_))
        ));
        assert!(matches!(
            gravity_f32(&i, &j, f32::NAN, &mut out),
            Err(NativeError::Eps2(_))
        ));
        j[2][3] = f32::INFINITY;
        let e = gravity_f32(&i, &j, 1e-4, &mut out).unwrap_err();
        assert!(
            matches!(
                e,
                NativeError::NotFinite {
                    role: "j",
                    index: 2,
                    ..
                }
            ),
            "{e}"
        );
        assert!(e.to_string().contains("j-particle 2"));
        assert!(out.iter().all(|o| *o == [3f32; 4]));
        // No j: zero results.
        gravity_f32(&i, &[], 1e-4, &mut out).unwrap();
        assert!(out.iter().all(|o| *o == [0f32; 4]));
    }
}
