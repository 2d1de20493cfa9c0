//! AVX2 kernels of the narrow evaluator for the table-driven units, with explicit 8-lane
//! gathers.
//!
//! Why: on AVX2 the compiler does not vectorise the narrow loops that load from a table
//! (`vpgatherdd` is costed high for AVX2 targets), so the log adders and the fused
//! `ltof` + accumulator ran one element at a time, with a branch per element; a `perf`
//! profile of `gravity_g5` on an AMD EPYC (Zen 3) showed those two scalar loops as the
//! largest part of the emulator's time. On AVX-512 the compiler does emit 16-lane gathers
//! for the same loops, so these kernels are used on the AVX2 level only.
//!
//! Each kernel is the datapath of the primitive's `eval_narrow` / `eval_narrow_accum`
//! (in `prim::log`) written on 8 lanes, step for step (the argument is beside each step);
//! the tail shorter than 8 runs through the primitive's own scalar code. The tests of
//! `narrow.rs` compare them with `eval_ref` on the same inputs as every other kernel.

#![allow(unsafe_code)]

use std::arch::x86_64::*;

use crate::prim::fix::PgFixAccum;
use crate::prim::log::{PgConvFtoL, PgConvLtoF};
use crate::simd::Avx2Token;

/// `z[k] = add(x[k], y[k])` of a log adder of width `n` (at most 32) with table `table`
/// of `2^tin` entries (`narrow_fits` holds): `add_narrow` of `prim::log::add` on 8 lanes.
/// `scalar` is the primitive's own `eval_narrow`, run on the tail (and on everything when
/// the table does not have the expected length).
#[allow(clippy::too_many_arguments)]
pub(super) fn log_add(
    t: Avx2Token,
    n: u32,
    tin: u32,
    table: &[u32],
    x: &[u32],
    y: &[u32],
    z: &mut [u32],
    scalar: impl Fn(&[u32], &[u32], &mut [u32]),
) {
    let _ = t;
    // SAFETY: an `Avx2Token` exists only when `crate::simd::detect` found avx2, bmi1,
    // bmi2 and lzcnt on this processor (`simd::tokens`).
    unsafe { log_add_avx2(n, tin, table, x, y, z, scalar) }
}

#[target_feature(enable = "avx2")]
fn log_add_avx2(
    n: u32,
    tin: u32,
    table: &[u32],
    x: &[u32],
    y: &[u32],
    z: &mut [u32],
    scalar: impl Fn(&[u32], &[u32], &mut [u32]),
) {
    let len = z.len().min(x.len()).min(y.len());
    let lmask = (if tin >= 32 {
        u32::MAX
    } else {
        (1u32 << tin) - 1
    }) & (u32::MAX >> 1);
    // The masked index must be in bounds (`narrow_fits` checks the exact length).
    if table.len() <= lmask as usize || !(2..=32).contains(&n) {
        scalar(&x[..len], &y[..len], &mut z[..len]);
        return;
    }
    let vmask = if n - 1 >= 32 {
        u32::MAX
    } else {
        (1u32 << (n - 1)) - 1
    };
    let up = _mm_cvtsi32_si128((33 - n) as i32);
    let vm = _mm256_set1_epi32(vmask as i32);
    let lm = _mm256_set1_epi32(lmask as i32);
    let sb = _mm256_set1_epi32((1u32 << (n - 1)) as i32);
    // `d < 2^tin`: d < 2^31 always (both operands are below 2^31), so with tin >= 31 the
    // test always holds; below, a signed compare of non-negative values.
    let all = tin >= 31;
    let tl = _mm256_set1_epi32(if all { 0 } else { (1u32 << tin) as i32 });
    let base = table.as_ptr() as *const i32;
    let full = len / 8 * 8;
    let mut k = 0;
    while k < full {
        // SAFETY: k + 8 <= len <= x.len(), y.len(): 8 u32s are read from each.
        let (a, b) = unsafe {
            (
                _mm256_loadu_si256(x.as_ptr().add(k) as *const __m256i),
                _mm256_loadu_si256(y.as_ptr().add(k) as *const __m256i),
            )
        };
        // The non-zero flags (bit n-2) moved to bit 31 and spread over the lane.
        let ma = _mm256_srai_epi32::<31>(_mm256_sll_epi32(a, up));
        let mb = _mm256_srai_epi32::<31>(_mm256_sll_epi32(b, up));
        let x1 = _mm256_and_si256(_mm256_and_si256(a, vm), ma);
        let y1 = _mm256_and_si256(_mm256_and_si256(b, vm), mb);
        // Sign: x's if x is non-zero, else y's if y is non-zero.
        let sign = _mm256_or_si256(
            _mm256_and_si256(ma, a),
            _mm256_andnot_si256(ma, _mm256_and_si256(mb, b)),
        );
        let big = _mm256_max_epu32(x1, y1);
        // Both below 2^31: the difference's magnitude without overflow.
        let d = _mm256_abs_epi32(_mm256_sub_epi32(x1, y1));
        let inside = if all {
            _mm256_set1_epi32(-1)
        } else {
            _mm256_cmpgt_epi32(tl, d)
        };
        let idx = _mm256_and_si256(d, lm);
        // SAFETY: every index is `d & lmask <= lmask < table.len()` (checked above), so
        // each of the (masked) lanes loads an element of `table`; scale 4 = size of u32.
        let tv =
            unsafe { _mm256_mask_i32gather_epi32::<4>(_mm256_setzero_si256(), base, idx, inside) };
        let r = _mm256_or_si256(
            _mm256_and_si256(sign, sb),
            _mm256_and_si256(_mm256_add_epi32(big, tv), vm),
        );
        // SAFETY: k + 8 <= len <= z.len(): 8 u32s are written.
        unsafe { _mm256_storeu_si256(z.as_mut_ptr().add(k) as *mut __m256i, r) };
        k += 8;
    }
    scalar(&x[full..len], &y[full..len], &mut z[full..len]);
}

/// `l.eval_narrow_accum::<CHECK>(p, x, s, check)` on 8 lanes (see there for the result):
/// the table loads as gathers, the 64-bit shifts as `vpsllvq` (which gives 0 for a count
/// of 64 or more, the `e < 64` case of the scalar code).
pub(super) fn ltof_accum<const CHECK: bool>(
    t: Avx2Token,
    l: &PgConvLtoF,
    p: &PgFixAccum,
    x: &[u32],
    s: u64,
    check: (u64, u64),
) -> (u64, u64, u64, bool) {
    let _ = t;
    // SAFETY: as in `log_add`.
    unsafe { ltof_accum_avx2::<CHECK>(l, p, x, s, check) }
}

#[target_feature(enable = "avx2")]
fn ltof_accum_avx2<const CHECK: bool>(
    l: &PgConvLtoF,
    p: &PgFixAccum,
    x: &[u32],
    s: u64,
    (cmask, at): (u64, u64),
) -> (u64, u64, u64, bool) {
    let (nlog, nman, nfix) = (l.log().bits(), l.log().frac(), l.nfix());
    let table = l.narrow_table();
    let mmask = ((1u64 << nman) - 1) as u32 & (u32::MAX >> 1);
    let full = x.len() / 8 * 8;
    // Only on the shapes `narrow_accum_ok` admits (and a table indexable by the mask);
    // anything else runs the scalar code whole.
    if !l.narrow_accum_ok(p)
        || table.len() <= mmask as usize
        || full == 0
        || !(3..=32).contains(&nlog)
    {
        return l.eval_narrow_accum::<CHECK>(p, x, s, (cmask, at));
    }
    let ib = l.log().int_bits();
    let fmask = if nfix - 1 >= 64 {
        u64::MAX
    } else {
        (1u64 << (nfix - 1)) - 1
    };
    let base = table.as_ptr() as *const i32;
    let mm = _mm256_set1_epi32(mmask as i32);
    let em = _mm256_set1_epi32(if ib >= 32 {
        -1
    } else {
        ((1u64 << ib) - 1) as i32
    });
    let sh_man = _mm_cvtsi32_si128(nman as i32);
    // Sign (bit nlog-1) and non-zero flag (bit nlog-2) spread over their lanes.
    let up_sign = _mm_cvtsi32_si128((32 - nlog) as i32);
    let up_nz = _mm_cvtsi32_si128((33 - nlog) as i32);
    let fm = _mm256_set1_epi64x(fmask as i64);
    // The check `(x & cmask) >= at` on 32 bits: never when `at` is beyond them.
    let check_on = CHECK && at <= u64::from(u32::MAX);
    let cm = _mm256_set1_epi32(cmask as u32 as i32);
    let atv = _mm256_set1_epi32(at as u32 as i32);
    let mut sum = _mm256_setzero_si256();
    let mut mx = _mm256_setzero_si256();
    let mut any = _mm256_setzero_si256();
    let mut k = 0;
    while k < full {
        // SAFETY: k + 8 <= full <= x.len(): 8 u32s are read.
        let v = unsafe { _mm256_loadu_si256(x.as_ptr().add(k) as *const __m256i) };
        let idx = _mm256_and_si256(v, mm);
        // SAFETY: every index is `x & mmask <= mmask < table.len()` (checked above);
        // scale 4 = size of u32.
        let tv = unsafe { _mm256_i32gather_epi32::<4>(base, idx) };
        let neg = _mm256_srai_epi32::<31>(_mm256_sll_epi32(v, up_sign));
        let nz = _mm256_srai_epi32::<31>(_mm256_sll_epi32(v, up_nz));
        // The exponent field: bits nman .. nman + int_bits of the input.
        let e = _mm256_and_si256(_mm256_srl_epi32(v, sh_man), em);
        let tnz = _mm256_and_si256(tv, nz);
        let halves = [
            (
                _mm256_castsi256_si128(tnz),
                _mm256_castsi256_si128(e),
                _mm256_castsi256_si128(neg),
            ),
            (
                _mm256_extracti128_si256::<1>(tnz),
                _mm256_extracti128_si256::<1>(e),
                _mm256_extracti128_si256::<1>(neg),
            ),
        ];
        for (t4, e4, n4) in halves {
            let t64 = _mm256_cvtepu32_epi64(t4);
            let e64 = _mm256_cvtepu32_epi64(e4);
            let n64 = _mm256_cvtepi32_epi64(n4);
            // `(t << e) >> nman & fmask`; a count of 64 or more shifts everything out.
            let seed = _mm256_sllv_epi64(t64, e64);
            let mag = _mm256_and_si256(_mm256_srl_epi64(seed, sh_man), fm);
            let term = _mm256_sub_epi64(_mm256_xor_si256(mag, n64), n64);
            sum = _mm256_add_epi64(sum, term);
            if CHECK {
                // Magnitudes are below 2^63 (fmask has at most 63 bits): a signed compare.
                mx = _mm256_blendv_epi8(mx, mag, _mm256_cmpgt_epi64(mag, mx));
            }
        }
        if check_on {
            // (v & cmask) >= at, unsigned: max(c, at) == c.
            let c = _mm256_and_si256(v, cm);
            any = _mm256_or_si256(any, _mm256_cmpeq_epi32(_mm256_max_epu32(c, atv), c));
        }
        k += 8;
    }
    let mut lanes = [0u64; 4];
    let mut maxes = [0u64; 4];
    // SAFETY: `lanes` and `maxes` are 4 u64s = 32 bytes each.
    unsafe {
        _mm256_storeu_si256(lanes.as_mut_ptr() as *mut __m256i, sum);
    }
    // SAFETY: as above.
    unsafe {
        _mm256_storeu_si256(maxes.as_mut_ptr() as *mut __m256i, mx);
    }
    let mut vsum = lanes.iter().fold(0u64, |a, &b| a.wrapping_add(b));
    let mut vmax = maxes.iter().copied().max().unwrap_or(0);
    let mut vany = _mm256_movemask_epi8(any) != 0;
    // The tail through the scalar code, from a zero sum (the sums are associative).
    let (_, tsum, tmax, tany) = l.eval_narrow_accum::<CHECK>(p, &x[full..], 0, (cmask, at));
    vsum = vsum.wrapping_add(tsum);
    vmax = vmax.max(tmax);
    vany |= tany;
    let nacc = p.nacc();
    let amask = if nacc >= 64 {
        u64::MAX
    } else {
        (1u64 << nacc) - 1
    };
    if CHECK {
        (s.wrapping_add(vsum) & amask, vsum, vmax, vany)
    } else {
        (s.wrapping_add(vsum) & amask, vsum, 0, false)
    }
}

/// `p.eval_narrow(x, z)` of a `pg_conv_ftol` on 8 lanes: the leading-zero count (which
/// AVX2 lacks) from the exponent of the input converted to binary32, corrected where the
/// conversion rounded up to the next power of two; the table load as a gather.
pub(super) fn ftol(t: Avx2Token, p: &PgConvFtoL, x: &[u32], z: &mut [u32]) {
    let _ = t;
    // SAFETY: as in `log_add`.
    unsafe { ftol_avx2(p, x, z) }
}

#[target_feature(enable = "avx2")]
fn ftol_avx2(p: &PgConvFtoL, x: &[u32], z: &mut [u32]) {
    let len = z.len().min(x.len());
    let (nfix, nman, nlog) = (p.nfix(), p.log().frac(), p.log().bits());
    let table = p.narrow_table();
    let ta = nman + 2;
    let amask = ((1u64 << ta) - 1) as u32 & (u32::MAX >> 1);
    if !p.narrow_ok() || table.len() <= amask as usize || !(2..=32).contains(&nlog) || ta > 31 {
        p.eval_narrow(&x[..len], &mut z[..len]);
        return;
    }
    let body_mask = _mm256_set1_epi32(((1u64 << (nfix - 1)) - 1) as i32);
    let sh = _mm_cvtsi32_si128((32 - nfix) as i32);
    let down = _mm_cvtsi32_si128((31 - ta) as i32);
    let am = _mm256_set1_epi32(amask as i32);
    let nz_shift = _mm_cvtsi32_si128((33 - nlog) as i32);
    let nz_bit = _mm256_set1_epi32((1u32 << (nlog - 2)) as i32);
    let sg_shift = _mm_cvtsi32_si128((32 - nlog) as i32);
    let sbit = _mm256_set1_epi32((1u32 << (nlog - 1)) as i32);
    let man = _mm_cvtsi32_si128(nman as i32);
    let one = _mm256_set1_epi32(1);
    let c127 = _mm256_set1_epi32(127);
    let c31 = _mm256_set1_epi32(31);
    let half = _mm256_set1_epi32(i32::MAX);
    let base = table.as_ptr() as *const i32;
    let full = len / 8 * 8;
    let mut k = 0;
    while k < full {
        // SAFETY: k + 8 <= len <= x.len(): 8 u32s are read.
        let xi = unsafe { _mm256_loadu_si256(x.as_ptr().add(k) as *const __m256i) };
        // The input sign-extended from NFIX bits.
        let v = _mm256_sra_epi32(_mm256_sll_epi32(xi, sh), sh);
        let abs = _mm256_and_si256(_mm256_abs_epi32(v), body_mask);
        let a1 = _mm256_or_si256(abs, one);
        // floor(log2(a1)) for 1 <= a1 < 2^31: the binary32 exponent, less one where the
        // rounding carried into the next power of two (then a1 >> e is 0).
        let f = _mm256_castps_si256(_mm256_cvtepi32_ps(a1));
        let e0 = _mm256_sub_epi32(_mm256_srli_epi32::<23>(f), c127);
        let carried = _mm256_cmpeq_epi32(_mm256_srlv_epi32(a1, e0), _mm256_setzero_si256());
        let penc = _mm256_add_epi32(e0, carried);
        let lz = _mm256_sub_epi32(c31, penc);
        let adr = _mm256_and_si256(_mm256_srl_epi32(_mm256_sllv_epi32(abs, lz), down), am);
        // SAFETY: every index is `adr & amask <= amask < table.len()` (checked above);
        // scale 4 = size of u32.
        let tv = unsafe { _mm256_i32gather_epi32::<4>(base, adr) };
        let nz = _mm256_and_si256(
            _mm256_srl_epi32(_mm256_add_epi32(abs, half), nz_shift),
            nz_bit,
        );
        let sign = _mm256_and_si256(_mm256_srl_epi32(v, sg_shift), sbit);
        let r = _mm256_or_si256(
            _mm256_or_si256(sign, nz),
            _mm256_add_epi32(_mm256_sll_epi32(penc, man), tv),
        );
        // SAFETY: k + 8 <= len <= z.len(): 8 u32s are written.
        unsafe { _mm256_storeu_si256(z.as_mut_ptr().add(k) as *mut __m256i, r) };
        k += 8;
    }
    p.eval_narrow(&x[full..len], &mut z[full..len]);
}
