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
//! Each kernel runs the 8-lane step of `lanes_avx2` (the datapath of the primitive's
//! `eval_narrow` / `eval_narrow_accum` in `prim::log`, written on 8 lanes, step for step)
//! over the block; the tail shorter than 8 runs through the primitive's own scalar code. The tests of
//! `narrow.rs` compare them with `eval_ref` on the same inputs as every other kernel.

#![allow(unsafe_code)]

use std::arch::x86_64::*;

use super::lanes_avx2::{
    AddLanes, FtoLLanes, LtoFAccLanes, add_step, ftol_step, hmax64, hsum64, load8, ltof_acc_split,
    ltof_acc_step, store8,
};
use super::poly::PolyTable;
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
    let Some(lanes) = AddLanes::new(n, tin, table) else {
        scalar(&x[..len], &y[..len], &mut z[..len]);
        return;
    };
    let full = len / 8 * 8;
    // Over chunks of exactly 8 (no bounds tests in the loop), the table read's branch
    // taken once outside it.
    let chunks = x[..full]
        .chunks_exact(8)
        .zip(y[..full].chunks_exact(8))
        .zip(z[..full].chunks_exact_mut(8));
    if lanes.gather {
        for ((a, b), o) in chunks {
            store8(o, 0, add_step!(lanes, load8(a, 0), load8(b, 0)));
        }
    } else {
        for ((a, b), o) in chunks {
            store8(o, 0, add_step!(lanes, load8(a, 0), load8(b, 0)));
        }
    }
    scalar(&x[full..len], &y[full..len], &mut z[full..len]);
}

/// `l.eval_narrow_accum::<CHECK>(p, x, s, check)` on 8 lanes (see there for the result);
/// `table`: `l`'s table (or an equal copy); `poly`: its polynomial, if it has one (then no
/// gathers).
pub(super) fn ltof_accum<const CHECK: bool>(
    t: Avx2Token,
    (l, table, poly): (&PgConvLtoF, &[u32], Option<&PolyTable>),
    p: &PgFixAccum,
    x: &[u32],
    s: u64,
    check: (u64, u64),
) -> (u64, u64, u64, bool) {
    let _ = t;
    // SAFETY: as in `log_add`.
    unsafe { ltof_accum_avx2::<CHECK>(l, table, poly, p, x, s, check) }
}

#[target_feature(enable = "avx2")]
fn ltof_accum_avx2<const CHECK: bool>(
    l: &PgConvLtoF,
    table: &[u32],
    poly: Option<&PolyTable>,
    p: &PgFixAccum,
    x: &[u32],
    s: u64,
    (cmask, at): (u64, u64),
) -> (u64, u64, u64, bool) {
    let full = x.len() / 8 * 8;
    // Only on the shapes the 8-lane step covers; anything else runs the scalar code whole.
    let lanes = match LtoFAccLanes::new(l, p, table, poly) {
        Some(lanes) if full > 0 => lanes,
        _ => return l.eval_narrow_accum::<CHECK>(p, x, s, (cmask, at)),
    };
    // The check `(x & cmask) >= at` on 32 bits: never when `at` is beyond them.
    let check_on = CHECK && at <= u64::from(u32::MAX);
    let cm = _mm256_set1_epi32(cmask as u32 as i32);
    let atv = _mm256_set1_epi32(at as u32 as i32);
    let mut sum = _mm256_setzero_si256();
    let mut mx = _mm256_setzero_si256();
    let mut any = _mm256_setzero_si256();
    let mut k = 0;
    if lanes.split {
        // The signed terms as `w` plus one per negative lane (`ltof_acc_split!`): the
        // negative lanes counted (as -1 each) in `negs`.
        let mut negs = _mm256_setzero_si256();
        // Over chunks of exactly 8 (no bounds tests), the table read's branch taken once
        // outside the loop.
        macro_rules! run {
            () => {
                for c in x[..full].chunks_exact(8) {
                    let v = load8(c, 0);
                    let (ws, mags, neg) = ltof_acc_split!(lanes, v);
                    sum = _mm256_add_epi64(_mm256_add_epi64(sum, ws[0]), ws[1]);
                    negs = _mm256_add_epi32(negs, neg);
                    if CHECK {
                        for mag in mags {
                            mx = _mm256_blendv_epi8(mx, mag, _mm256_cmpgt_epi64(mag, mx));
                        }
                    }
                    if check_on {
                        let c = _mm256_and_si256(v, cm);
                        any = _mm256_or_si256(any, _mm256_cmpeq_epi32(_mm256_max_epu32(c, atv), c));
                    }
                }
            };
        }
        match (&lanes.poly, lanes.gather) {
            (Some(_), _) => run!(),
            (None, true) => run!(),
            (None, false) => run!(),
        }
        k = full;
        // `negs` holds minus the count of negative lanes per 32-bit lane (at most the
        // slice length): negated, widened to 64 bits and added.
        let lo = _mm256_set1_epi64x(u32::MAX as i64);
        let n0 = _mm256_and_si256(_mm256_sub_epi32(_mm256_setzero_si256(), negs), lo);
        let n1 = _mm256_srli_epi64::<32>(_mm256_sub_epi32(_mm256_setzero_si256(), negs));
        sum = _mm256_add_epi64(sum, _mm256_add_epi64(n0, n1));
    }
    while k < full {
        let v = load8(x, k);
        let (terms, mags) = ltof_acc_step!(lanes, v);
        for (term, mag) in terms.into_iter().zip(mags) {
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
    let mut vsum = hsum64(sum);
    let mut vmax = hmax64(mx);
    let mut vany = _mm256_movemask_epi8(any) != 0;
    // The tail through the scalar code, from a zero sum (the sums are associative).
    let (_, tsum, tmax, tany) = l.eval_narrow_accum::<CHECK>(p, &x[full..], 0, (cmask, at));
    vsum = vsum.wrapping_add(tsum);
    vmax = vmax.max(tmax);
    vany |= tany;
    let amask = lanes.acc_mask();
    if CHECK {
        (s.wrapping_add(vsum) & amask, vsum, vmax, vany)
    } else {
        (s.wrapping_add(vsum) & amask, vsum, 0, false)
    }
}

/// `p.eval_narrow(x, z)` of a `pg_conv_ftol` (with `p.narrow_ok()`) on 8 lanes
/// ([`FtoLLanes`]).
/// `table` is `p`'s table (`p.narrow_table()` or an equal copy).
pub(super) fn ftol(t: Avx2Token, (p, table): (&PgConvFtoL, &[u32]), x: &[u32], z: &mut [u32]) {
    let _ = t;
    // SAFETY: as in `log_add`.
    unsafe { ftol_avx2(p, table, x, z) }
}

#[target_feature(enable = "avx2")]
fn ftol_avx2(p: &PgConvFtoL, table: &[u32], x: &[u32], z: &mut [u32]) {
    let len = z.len().min(x.len());
    // `narrow_ok` (checked once when the plan is made; it scans the table, so not here)
    // bounds every entry by 2^NMAN, which the datapath relies on as the scalar one.
    debug_assert!(p.narrow_ok());
    let Some(lanes) = FtoLLanes::new(p, table) else {
        p.eval_narrow(&x[..len], &mut z[..len]);
        return;
    };
    let full = len / 8 * 8;
    // As in `log_add_avx2`.
    let chunks = x[..full].chunks_exact(8).zip(z[..full].chunks_exact_mut(8));
    match (lanes.gather, lanes.flt) {
        (true, true) => chunks.for_each(|(a, o)| store8(o, 0, ftol_step!(lanes, load8(a, 0)))),
        (true, false) => chunks.for_each(|(a, o)| store8(o, 0, ftol_step!(lanes, load8(a, 0)))),
        _ => chunks.for_each(|(a, o)| store8(o, 0, ftol_step!(lanes, load8(a, 0)))),
    }
    p.eval_narrow(&x[full..len], &mut z[full..len]);
}
