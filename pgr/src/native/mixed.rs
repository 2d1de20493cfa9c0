//! Direct-summation gravity for `f64` callers: `f32` pair arithmetic, `f64` sums.
//!
//! This is the kernel of the runtime's `native` backend (the GRAPE-5 calls without a
//! board). It computes, for every i-particle,
//!
//! ```text
//! a_i = sum_j m_j (x_j - x_i) / (r^2 + eps_i^2)^(3/2)
//! p_i = sum_j m_j / (r^2 + eps_i^2)^(1/2)
//! ```
//!
//! (G = 1, the potential positive with the self term, as GRAPE-5 returns them), with one
//! softening for all i or one per i-particle.
//!
//! # Method
//!
//! The j-set is prepared once ([`JSet::new`]): positions relative to the centre of the
//! j-particles' bounding box, rounded to `f32` with the masses, as `[x, y, z, m]` rows.
//! i-positions are taken relative to the same origin and rounded to `f32`. Per pair the
//! kernel forms the separation, `r^2 + eps^2` by fused multiply-adds, the processor's
//! approximate reciprocal square root `y0` and one Newton-Raphson step. It does this in a
//! scaled form: `z = y0 (3 - r^2 y0^2)` is `2 / r` to within a few `f32` ulps, and the sums
//! of `m z^3 dx` and `m z` get the factors 1/8 and 1/2 exactly at the end. A pair with
//! `r^2 + eps^2 == 0` contributes nothing. The pair terms are summed in `f32` over blocks
//! of [`JBLOCK`] j-particles, and the block sums are added in `f64`. This is Phantom-GRAPE's
//! scheme (Tanikawa et al. 2012, 2013: i in registers, j streamed and broadcast, refined
//! rsqrt) with the long sums in `f64`.
//!
//! # Levels and the twin
//!
//! The AVX2 + FMA kernel takes 8 i-particles at a time (one register of 8 lanes). It runs
//! when [`super::kernel_level`] is [`Level::Avx2`] or higher, so `PGR_SIMD` and
//! [`crate::simd::force`] cap it. On other levels the plain twin [`gravity_scalar`] runs.
//! The twin is the same arithmetic in the same order for one pair at a time, with the same
//! seed instruction (`rsqrtss`, which equals `vrsqrtps` lane by lane) and the same fused
//! multiply-adds (`f32::mul_add`). The tests prove that the two give the same bits.
//!
//! # Errors
//!
//! Non-finite inputs, positions that do not fit `f32` after the shift, and negative
//! softenings are refused with a [`MixedError`] that names the particle. On an error the
//! outputs are left as they were.

#![allow(unsafe_code)]

use crate::simd::Level;

/// j-particles summed in `f32` before the block sum is added in `f64`.
pub const JBLOCK: usize = 256;

/// The largest distance from the j-particles' centre a position may have.
pub const XMAX: f32 = 1e18;

/// i-particles per step of the AVX2 kernel (one register of 8 lanes).
pub const IBLOCK: usize = 8;

/// How the kernel refines the processor's approximate `1 / sqrt`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Refine {
    /// One Newton-Raphson step per pair (3 operations): `1 / r` within a few `f32` ulps,
    /// rms force errors of about `1e-7` against `f64`.
    #[default]
    Newton,
    /// The seed as it is, its mean error over the mantissas removed by one factor on the
    /// sums (Phantom-GRAPE's PG5 does the same): the seed's error (below `1.5 * 2^-12` per
    /// pair) averaged over the j-particles, about PG5's accuracy at fewer operations.
    Raw,
}

impl Refine {
    fn id(self) -> u8 {
        match self {
            Refine::Newton => 0,
            Refine::Raw => 1,
        }
    }

    /// The factors of the `f64` sums of `[a, p]`: the Newton form's `z = 2 / r` gives 1/8
    /// and 1/2; the raw seed's mean relative error `b` gives `1 - 3 b` and `1 - b`.
    fn scale(self) -> (f64, f64) {
        match self {
            Refine::Newton => (0.125, 0.5),
            Refine::Raw => {
                let b = seed_bias();
                (1.0 - 3.0 * b, 1.0 - b)
            }
        }
    }
}

/// The mean relative error `b` of the rsqrt seed (`seed(x) ~ (1 + b) / sqrt(x)` on
/// average): half the mean of `x seed(x)^2 - 1` over every 16th mantissa of the two binades
/// of `[1, 4)` (the seed's error repeats with period 4 in `x`), weighted by `1 / x`
/// (separations spread evenly in `log r`). Computed once per process.
pub fn seed_bias() -> f64 {
    static BIAS: std::sync::OnceLock<f64> = std::sync::OnceLock::new();
    *BIAS.get_or_init(|| {
        let (mut sw, mut se) = (0f64, 0f64);
        for e in [127u32, 128] {
            for m in (0..1u32 << 23).step_by(16) {
                let x = f32::from_bits((e << 23) | m);
                let y = f64::from(seed(x));
                let w = 1.0 / f64::from(x);
                sw += w;
                se += w * (f64::from(x) * y * y - 1.0);
            }
        }
        0.5 * se / sw
    })
}

/// Errors of [`JSet::new`] and [`gravity`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MixedError {
    /// Two arrays disagree in length.
    #[error("native gravity: {what} has {got} values, {want} expected")]
    Length {
        /// Which array.
        what: &'static str,
        /// Values given.
        got: usize,
        /// Values expected.
        want: usize,
    },
    /// A coordinate, mass or softening is NaN or infinite, or a position lies [`XMAX`] or
    /// more from the j-particles' centre (its squared separations would overflow `f32`).
    #[error(
        "native gravity: {role}-particle {index} has {what} {value}; give finite values within 1e18 of the j-particles' centre"
    )]
    NotFinite {
        /// `i` or `j`.
        role: &'static str,
        /// The particle.
        index: usize,
        /// `a coordinate`, `a mass` or `eps2`.
        what: &'static str,
        /// The offending value.
        value: f64,
    },
    /// A squared softening is negative.
    #[error("native gravity: eps2 = {value} for i-particle {index}; softenings must be >= 0")]
    NegativeEps2 {
        /// The i-particle (0 for a value common to all).
        index: usize,
        /// The value.
        value: f64,
    },
}

/// A prepared j-set: `f32` rows `[x, y, z, m]` relative to `origin`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct JSet {
    origin: [f64; 3],
    rows: Vec<[f32; 4]>,
}

impl JSet {
    /// Prepares `n` j-particles from their positions `x` (`3 n` values, `x y z` per
    /// particle) and masses `m` (`n` values).
    pub fn new(x: &[f64], m: &[f64]) -> Result<JSet, MixedError> {
        if x.len() != 3 * m.len() {
            return Err(MixedError::Length {
                what: "the j positions",
                got: x.len(),
                want: 3 * m.len(),
            });
        }
        let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for (k, p) in x.chunks_exact(3).enumerate() {
            for d in 0..3 {
                if !p[d].is_finite() {
                    return Err(not_finite("j", k, "a coordinate", p[d]));
                }
                lo[d] = lo[d].min(p[d]);
                hi[d] = hi[d].max(p[d]);
            }
        }
        let origin: [f64; 3] = if m.is_empty() {
            [0.0; 3]
        } else {
            std::array::from_fn(|d| lo[d] / 2.0 + hi[d] / 2.0)
        };
        let mut rows = Vec::with_capacity(m.len());
        for (k, (p, &mass)) in x.chunks_exact(3).zip(m).enumerate() {
            let mut r = [0f32; 4];
            for d in 0..3 {
                r[d] = (p[d] - origin[d]) as f32;
                if r[d].abs().partial_cmp(&XMAX) != Some(std::cmp::Ordering::Less) {
                    return Err(not_finite("j", k, "a coordinate", p[d]));
                }
            }
            r[3] = mass as f32;
            if !mass.is_finite() || !r[3].is_finite() {
                return Err(not_finite("j", k, "a mass", mass));
            }
            rows.push(r);
        }
        Ok(JSet { origin, rows })
    }

    /// j-particles.
    pub fn len(&self) -> usize {
        self.rows.len()
    }

    /// Whether there are no j-particles.
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// The origin the `f32` positions are relative to.
    pub fn origin(&self) -> [f64; 3] {
        self.origin
    }
}

fn not_finite(role: &'static str, index: usize, what: &'static str, value: f64) -> MixedError {
    MixedError::NotFinite {
        role,
        index,
        what,
        value,
    }
}

/// The i-particles in kernel form: `f32` positions relative to the j origin and `f32`
/// squared softenings, padded to a multiple of [`IBLOCK`] with copies of the last one.
struct IRows {
    x: [Vec<f32>; 3],
    e2: Vec<f32>,
    n: usize,
}

fn prepare_i(j: &JSet, xi: &[f64], eps2: &[f64]) -> Result<IRows, MixedError> {
    if !xi.len().is_multiple_of(3) {
        return Err(MixedError::Length {
            what: "the i positions",
            got: xi.len(),
            want: xi.len() / 3 * 3 + 3,
        });
    }
    let n = xi.len() / 3;
    if !(eps2.len() == 1 || eps2.len() == n) {
        return Err(MixedError::Length {
            what: "eps2",
            got: eps2.len(),
            want: n,
        });
    }
    let padded = n.div_ceil(IBLOCK) * IBLOCK;
    let mut x: [Vec<f32>; 3] = std::array::from_fn(|_| Vec::with_capacity(padded));
    let mut e2 = Vec::with_capacity(padded);
    for (k, p) in xi.chunks_exact(3).enumerate() {
        for d in 0..3 {
            let v = (p[d] - j.origin[d]) as f32;
            if v.abs().partial_cmp(&XMAX) != Some(std::cmp::Ordering::Less) {
                return Err(not_finite("i", k, "a coordinate", p[d]));
            }
            x[d].push(v);
        }
        let e = eps2[if eps2.len() == 1 { 0 } else { k }];
        if !e.is_finite() || !(e as f32).is_finite() {
            return Err(not_finite("i", k, "eps2", e));
        }
        if e < 0.0 {
            return Err(MixedError::NegativeEps2 { index: k, value: e });
        }
        e2.push(e as f32);
    }
    if n > 0 {
        for _ in n..padded {
            for c in &mut x {
                c.push(c[n - 1]);
            }
            e2.push(e2[n - 1]);
        }
    }
    Ok(IRows { x, e2, n })
}

fn check_out(n: usize, a: &[f64], p: &[f64]) -> Result<(), MixedError> {
    if a.len() != 3 * n {
        return Err(MixedError::Length {
            what: "the accelerations",
            got: a.len(),
            want: 3 * n,
        });
    }
    if p.len() != n {
        return Err(MixedError::Length {
            what: "the potentials",
            got: p.len(),
            want: n,
        });
    }
    Ok(())
}

/// Accelerations `a` (`3 n`) and potentials `p` (`n`) of the `n` i-particles at `xi`
/// (`3 n` values) with squared softenings `eps2` (one for all or `n`) from the j-set `j`,
/// on the kernel of this thread's level (see the module text). On an error `a` and `p` are
/// left as they were.
pub fn gravity(
    refine: Refine,
    j: &JSet,
    xi: &[f64],
    eps2: &[f64],
    a: &mut [f64],
    p: &mut [f64],
) -> Result<(), MixedError> {
    gravity_at(super::kernel_level(), refine, j, xi, eps2, a, p)
}

/// [`gravity`] at `level`, capped by [`super::kernel_level`]: the AVX2 kernel from
/// [`Level::Avx2`] on, the plain twin below.
pub fn gravity_at(
    level: Level,
    refine: Refine,
    j: &JSet,
    xi: &[f64],
    eps2: &[f64],
    a: &mut [f64],
    p: &mut [f64],
) -> Result<(), MixedError> {
    let rows = prepare_i(j, xi, eps2)?;
    check_out(rows.n, a, p)?;
    #[cfg(target_arch = "x86_64")]
    if level.min(super::kernel_level()) >= Level::Avx2 {
        let scale = refine.scale();
        match refine {
            // SAFETY: `kernel_level` reports Avx2 or higher only when avx2 was detected by
            // `crate::simd` and fma by `kernel_level` itself.
            Refine::Newton => unsafe { x86::avx2::<0>(&j.rows, &rows, scale, a, p) },
            // SAFETY: as above.
            Refine::Raw => unsafe { x86::avx2::<1>(&j.rows, &rows, scale, a, p) },
        }
        return Ok(());
    }
    let _ = level;
    twin(refine, &j.rows, &rows, a, p);
    Ok(())
}

/// The plain twin of [`gravity`]: one pair at a time, the AVX2 kernel's arithmetic in its
/// order. It is the kernel below [`Level::Avx2`].
pub fn gravity_scalar(
    refine: Refine,
    j: &JSet,
    xi: &[f64],
    eps2: &[f64],
    a: &mut [f64],
    p: &mut [f64],
) -> Result<(), MixedError> {
    gravity_at(Level::Portable, refine, j, xi, eps2, a, p)
}

/// The approximate `1 / sqrt(x)` the kernels start from.
fn seed(x: f32) -> f32 {
    #[cfg(target_arch = "x86_64")]
    {
        // SAFETY: SSE is part of the x86-64 baseline every such processor has.
        unsafe { seed_sse(x) }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        1.0 / x.sqrt()
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "sse")]
fn seed_sse(x: f32) -> f32 {
    use std::arch::x86_64::*;
    _mm_cvtss_f32(_mm_rsqrt_ss(_mm_set_ss(x)))
}

fn twin(refine: Refine, j: &[[f32; 4]], i: &IRows, a: &mut [f64], p: &mut [f64]) {
    let (fa, fp) = refine.scale();
    let raw = refine.id() == 1;
    for k in 0..i.n {
        let (xi, yi, zi, e2) = (i.x[0][k], i.x[1][k], i.x[2][k], i.e2[k]);
        let mut sum = [0f64; 4];
        for block in j.chunks(JBLOCK) {
            let mut acc = [0f32; 4];
            for q in block {
                let dx = q[0] - xi;
                let dy = q[1] - yi;
                let dz = q[2] - zi;
                let r2 = dz.mul_add(dz, dy.mul_add(dy, dx.mul_add(dx, e2)));
                let y0 = seed(r2);
                let (mz, mz3) = if raw {
                    let y = if r2 != 0.0 { y0 } else { 0.0 };
                    let s = y * y;
                    let my = q[3] * y;
                    (my, my * s)
                } else {
                    let t = r2 * y0;
                    let u = (-t).mul_add(y0, 3.0);
                    let z = if r2 != 0.0 { y0 * u } else { 0.0 };
                    let mz = q[3] * z;
                    let z2 = z * z;
                    (mz, mz * z2)
                };
                acc[0] = mz3.mul_add(dx, acc[0]);
                acc[1] = mz3.mul_add(dy, acc[1]);
                acc[2] = mz3.mul_add(dz, acc[2]);
                acc[3] += mz;
            }
            for d in 0..4 {
                sum[d] += f64::from(acc[d]);
            }
        }
        for d in 0..3 {
            a[3 * k + d] = sum[d] * fa;
        }
        p[k] = sum[3] * fp;
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    //! The AVX2 + FMA kernel: [`super::IBLOCK`] i-particles in one register per
    //! coordinate (so that the i-values, the accumulators and one j-particle's temporaries
    //! fit the 16 registers), every j broadcast once per block of i, the `f32` sums of a j
    //! block widened to `f64` and added lane by lane (the twin's order). A block of i whose
    //! softenings are all positive has `r^2 > 0` for every pair and skips the mask.

    use super::{IBLOCK, IRows, JBLOCK};
    use std::arch::x86_64::*;

    /// # Safety
    /// The processor must have AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn avx2<const R: u8>(
        j: &[[f32; 4]],
        i: &IRows,
        (fa, fp): (f64, f64),
        a: &mut [f64],
        p: &mut [f64],
    ) {
        let load = |v: &[f32], k: usize| -> __m256 {
            let s: &[f32; 8] = v[k..k + 8].try_into().expect("8 lanes");
            // SAFETY: `s` is 8 contiguous f32s; `_mm256_loadu_ps` reads exactly those,
            // unaligned.
            unsafe { _mm256_loadu_ps(s.as_ptr()) }
        };
        let mut k0 = 0;
        while k0 < i.n {
            let xi = [load(&i.x[0], k0), load(&i.x[1], k0), load(&i.x[2], k0)];
            let e2 = load(&i.e2, k0);
            let positive = i.e2[k0..k0 + IBLOCK].iter().all(|&e| e > 0.0);
            // f64 sums: [quantity][low / high 4 lanes].
            let mut sum = [[_mm256_setzero_pd(); 2]; 4];
            for block in j.chunks(JBLOCK) {
                let acc = if positive {
                    sweep::<R, false>(block, xi, e2)
                } else {
                    sweep::<R, true>(block, xi, e2)
                };
                for d in 0..4 {
                    let lo = _mm256_cvtps_pd(_mm256_castps256_ps128(acc[d]));
                    let hi = _mm256_cvtps_pd(_mm256_extractf128_ps::<1>(acc[d]));
                    sum[d][0] = _mm256_add_pd(sum[d][0], lo);
                    sum[d][1] = _mm256_add_pd(sum[d][1], hi);
                }
            }
            let mut lanes = [[0f64; IBLOCK]; 4];
            for (d, row) in lanes.iter_mut().enumerate() {
                for (c, s) in row.chunks_exact_mut(4).enumerate() {
                    let s: &mut [f64; 4] = s.try_into().expect("4 lanes");
                    // SAFETY: `s` is 4 contiguous f64s; `_mm256_storeu_pd` writes exactly
                    // those, unaligned.
                    unsafe { _mm256_storeu_pd(s.as_mut_ptr(), sum[d][c]) };
                }
            }
            let m = IBLOCK.min(i.n - k0);
            for (l, (ak, pk)) in a[3 * k0..3 * (k0 + m)]
                .chunks_exact_mut(3)
                .zip(&mut p[k0..k0 + m])
                .enumerate()
            {
                for (d, v) in ak.iter_mut().enumerate() {
                    *v = lanes[d][l] * fa;
                }
                *pk = lanes[3][l] * fp;
            }
            k0 += IBLOCK;
        }
    }

    /// The `f32` sums `[ax, ay, az, p]` (scaled by 8 and 2) of one j block on the i lanes.
    /// `MASK`: zero the pairs with `r^2 == 0`.
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    fn sweep<const R: u8, const MASK: bool>(
        block: &[[f32; 4]],
        xi: [__m256; 3],
        e2: __m256,
    ) -> [__m256; 4] {
        let three = _mm256_set1_ps(3.0);
        let mut acc = [_mm256_setzero_ps(); 4];
        for q in block {
            let dx = _mm256_sub_ps(_mm256_set1_ps(q[0]), xi[0]);
            let dy = _mm256_sub_ps(_mm256_set1_ps(q[1]), xi[1]);
            let dz = _mm256_sub_ps(_mm256_set1_ps(q[2]), xi[2]);
            let r2 = _mm256_fmadd_ps(dx, dx, e2);
            let r2 = _mm256_fmadd_ps(dy, dy, r2);
            let r2 = _mm256_fmadd_ps(dz, dz, r2);
            let y0 = _mm256_rsqrt_ps(r2);
            let mut z = if R == 1 {
                y0
            } else {
                let t = _mm256_mul_ps(r2, y0);
                let u = _mm256_fnmadd_ps(t, y0, three);
                _mm256_mul_ps(y0, u)
            };
            if MASK {
                let nz = _mm256_cmp_ps::<_CMP_NEQ_UQ>(r2, _mm256_setzero_ps());
                z = _mm256_and_ps(z, nz);
            }
            let mz = _mm256_mul_ps(_mm256_set1_ps(q[3]), z);
            let z2 = _mm256_mul_ps(z, z);
            let mz3 = _mm256_mul_ps(mz, z2);
            acc[0] = _mm256_fmadd_ps(mz3, dx, acc[0]);
            acc[1] = _mm256_fmadd_ps(mz3, dy, acc[1]);
            acc[2] = _mm256_fmadd_ps(mz3, dz, acc[2]);
            acc[3] = _mm256_add_ps(acc[3], mz);
        }
        acc
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cloud(n: usize, seed: u64, centre: f64) -> (Vec<f64>, Vec<f64>) {
        let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        let mut u = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        let x = (0..3 * n).map(|_| centre + u() - 0.5).collect();
        let m = (0..n).map(|_| (0.5 + u()) / n as f64).collect();
        (x, m)
    }

    fn f64_direct(xj: &[f64], m: &[f64], xi: &[f64], eps2: f64) -> (Vec<f64>, Vec<f64>) {
        let n = xi.len() / 3;
        let (mut a, mut p) = (vec![0.0; 3 * n], vec![0.0; n]);
        for k in 0..n {
            for (q, &mq) in m.iter().enumerate() {
                let d: [f64; 3] = std::array::from_fn(|c| xj[3 * q + c] - xi[3 * k + c]);
                let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2] + eps2;
                if r2 == 0.0 {
                    continue;
                }
                let ri = 1.0 / r2.sqrt();
                for c in 0..3 {
                    a[3 * k + c] += mq * ri * ri * ri * d[c];
                }
                p[k] += mq * ri;
            }
        }
        (a, p)
    }

    /// rms over i of |a - a64| / |a64|, and of the potential's relative error.
    fn rms_errors(a: &[f64], p: &[f64], a64: &[f64], p64: &[f64]) -> (f64, f64) {
        let n = p.len() as f64;
        let mut fe = 0.0;
        for (g, w) in a.chunks_exact(3).zip(a64.chunks_exact(3)) {
            let e2: f64 = (0..3).map(|c| (g[c] - w[c]).powi(2)).sum();
            let w2: f64 = w.iter().map(|v| v * v).sum();
            fe += e2 / w2;
        }
        let pe: f64 = p.iter().zip(p64).map(|(g, w)| ((g - w) / w).powi(2)).sum();
        ((fe / n).sqrt(), (pe / n).sqrt())
    }

    #[test]
    fn kernel_equals_twin_bit_for_bit() {
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for r in [Refine::Newton, Refine::Raw] {
            // Sizes around the blocks of i and j; one softening for all, positive ones per
            // particle, and per-particle ones with zeros (the masked sweep).
            for (ni, nj, kind) in [(1, 1, 0), (15, 300, 1), (17, 513, 0), (40, 40, 2)] {
                let (xj, m) = cloud(nj, nj as u64, 0.0);
                let (xi, _) = cloud(ni, ni as u64 + 7, 0.1);
                let eps2: Vec<f64> = match kind {
                    0 => vec![1e-4],
                    1 => (0..ni).map(|k| 1e-4 * (1 + k % 3) as f64).collect(),
                    _ => (0..ni).map(|k| 1e-4 * (k % 2) as f64).collect(),
                };
                let j = JSet::new(&xj, &m).unwrap();
                let (mut a, mut p) = (vec![1.0; 3 * ni], vec![1.0; ni]);
                let (mut a2, mut p2) = (vec![2.0; 3 * ni], vec![2.0; ni]);
                gravity(r, &j, &xi, &eps2, &mut a, &mut p).unwrap();
                gravity_scalar(r, &j, &xi, &eps2, &mut a2, &mut p2).unwrap();
                assert_eq!(bits(&a), bits(&a2), "{r:?} a, ni {ni} nj {nj}");
                assert_eq!(bits(&p), bits(&p2), "{r:?} p, ni {ni} nj {nj}");
                assert!(a.iter().chain(&p).all(|v| v.is_finite() && *v != 1.0));
            }
            // eps2 = 0 on the j-set itself: the self pairs contribute nothing.
            let (x, m) = cloud(37, 5, 0.0);
            let j = JSet::new(&x, &m).unwrap();
            let (mut a, mut p) = (vec![0.0; 111], vec![0.0; 37]);
            let (mut a2, mut p2) = (vec![0.0; 111], vec![0.0; 37]);
            gravity(r, &j, &x, &[0.0], &mut a, &mut p).unwrap();
            gravity_scalar(r, &j, &x, &[0.0], &mut a2, &mut p2).unwrap();
            assert_eq!(bits(&a), bits(&a2), "{r:?}");
            assert_eq!(bits(&p), bits(&p2), "{r:?}");
            assert!(a.iter().chain(&p).all(|v| v.is_finite()));
        }
        if super::super::kernel_level() < Level::Avx2 {
            eprintln!("native::mixed: no AVX2+FMA here; the kernel was the twin itself");
        }
    }

    #[test]
    fn error_against_f64_within_bounds() {
        // PG5's rms relative force error on a uniform cube of 16384 is 2.6e-5
        // (docs/host-performance.md). The Newton form measures about 2e-7 here, also far
        // from the origin. The raw seed's error averages down as 1 / sqrt(N): it measures
        // 6.8e-5 at this N = 2048 (PG5's figure scaled to this N would be 7e-5).
        let (x, m) = cloud(2048, 11, 0.0);
        let eps2 = (1.0f64 / 64.0).powi(2);
        let (a64, p64) = f64_direct(&x, &m, &x, eps2);
        for (r, centre, bound) in [
            (Refine::Newton, 0.0, 1e-6),
            (Refine::Newton, 1000.0, 1e-6),
            (Refine::Raw, 0.0, 1e-4),
        ] {
            let xs: Vec<f64> = x.iter().map(|v| v + centre).collect();
            let j = JSet::new(&xs, &m).unwrap();
            let (mut a, mut p) = (vec![0.0; x.len()], vec![0.0; m.len()]);
            gravity(r, &j, &xs, &[eps2], &mut a, &mut p).unwrap();
            let (fe, pe) = rms_errors(&a, &p, &a64, &p64);
            eprintln!(
                "native::mixed {r:?}, centre {centre}: force rms {fe:e}, potential rms {pe:e}"
            );
            assert!(
                fe < bound && pe < bound,
                "{r:?}, centre {centre}: force rms {fe:e}, potential rms {pe:e}"
            );
        }
        let b = seed_bias();
        assert!(b.abs() < 1e-3 && b != 0.0, "seed bias {b}");
    }

    #[test]
    fn bad_input_is_refused_and_outputs_untouched() {
        let (x, m) = cloud(4, 1, 0.0);
        let mut bad = x.clone();
        bad[7] = f64::NAN;
        let e = JSet::new(&bad, &m).unwrap_err();
        assert!(e.to_string().contains("j-particle 2"), "{e}");
        let mut bm = m.clone();
        bm[1] = f64::INFINITY;
        assert!(matches!(
            JSet::new(&x, &bm),
            Err(MixedError::NotFinite { index: 1, .. })
        ));
        assert!(matches!(
            JSet::new(&x[..11], &m),
            Err(MixedError::Length { .. })
        ));
        let j = JSet::new(&x, &m).unwrap();
        let (mut a, mut p) = (vec![5.0; 12], vec![5.0; 4]);
        let far = [1e18, 0.0, 0.0];
        let e = gravity(Refine::Newton, &j, &far, &[0.0], &mut a[..3], &mut p[..1]).unwrap_err();
        assert!(e.to_string().contains("i-particle 0"), "{e}");
        let e = gravity(Refine::Raw, &j, &x, &[1e-4, -1.0, 0.0, 0.0], &mut a, &mut p).unwrap_err();
        assert_eq!(
            e,
            MixedError::NegativeEps2 {
                index: 1,
                value: -1.0
            }
        );
        assert!(gravity(Refine::Raw, &j, &x, &[f64::NAN], &mut a, &mut p).is_err());
        assert!(gravity(Refine::Raw, &j, &x, &[1e-4, 1e-4], &mut a, &mut p).is_err());
        assert!(gravity(Refine::Raw, &j, &x, &[1e-4], &mut a[..11], &mut p).is_err());
        assert!(a.iter().chain(&p).all(|v| *v == 5.0));
        // No j: zeros.
        let none = JSet::new(&[], &[]).unwrap();
        gravity(Refine::Newton, &none, &x, &[1e-4], &mut a, &mut p).unwrap();
        assert!(a.iter().chain(&p).all(|v| *v == 0.0));
    }
}
