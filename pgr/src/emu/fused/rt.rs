//! What the generated kernels call: the units' 8-lane steps by node, and small helpers.

use std::arch::x86_64::*;

use super::super::lanes_avx2::{
    AddLanes, ExpAddLanes, FixLanes, FtoLLanes, LtoFAccLanes, MulDivLanes, ShiftLanes,
};
pub(super) use super::super::lanes_avx2::{
    add_step, expadd_step, ftol_step, hsum64, load8, ltof_acc_step, shift_step,
};
use super::generated::KERNELS;
use crate::emu::bind::Unit;
use crate::emu::{DeviceWords, Emulator};
use crate::simd::Avx2Token;

/// A node's 8-lane step (by node id; `None` for nodes the kernel does not step: inputs,
/// i-only nodes, accumulators).
#[derive(Clone, Copy, Debug)]
pub(in crate::emu) enum Lanes<'a> {
    None,
    Fix(FixLanes),
    MulDiv(MulDivLanes),
    Shift(ShiftLanes),
    ExpAdd(ExpAddLanes),
    Add(AddLanes<'a>),
    FtoL(FtoLLanes<'a>),
    LtoFAcc(LtoFAccLanes<'a>),
}

/// The lanes of every node of `em`, `None` where some per-block unit's shape has no step
/// (the narrow evaluator runs then).
pub(super) fn lanes(em: &Emulator) -> Option<Vec<Lanes<'_>>> {
    let nodes = &em.pipeline.nodes;
    let dj = super::dep_j(em);
    let mut v = Vec::with_capacity(nodes.len());
    for (id, u) in em.units.iter().enumerate() {
        let l = match u {
            _ if !dj[id] => Lanes::None,
            Unit::FixAddSub(p) => Lanes::Fix(FixLanes::new(p)?),
            Unit::LogMulDiv(p) => Lanes::MulDiv(MulDivLanes::new(p)?),
            Unit::LogShift(p) => Lanes::Shift(ShiftLanes::new(p)?),
            Unit::LogExpAdd(p) => Lanes::ExpAdd(ExpAddLanes::new(p)?),
            Unit::LogAdd(p) if p.narrow_ok() => Lanes::Add(AddLanes::new(
                p.log().bits(),
                p.table_in_bits(),
                em.table(id).unwrap_or(p.table()),
            )?),
            Unit::LogAddItp(p) if p.narrow_ok() => Lanes::Add(AddLanes::new(
                p.log().bits(),
                p.table_in_bits(),
                em.table(id).unwrap_or(p.table()),
            )?),
            Unit::FtoL(p) if p.narrow_ok() => {
                Lanes::FtoL(FtoLLanes::new(p, em.table(id).unwrap_or(p.narrow_table()))?)
            }
            Unit::LtoF(l) => {
                // Its one reader, an accumulator (`signature`).
                let r = nodes.iter().position(|n| n.inputs.contains(&id))?;
                let Unit::FixAccum(p) = &em.units[r] else {
                    return None;
                };
                Lanes::LtoFAcc(LtoFAccLanes::new(
                    l,
                    p,
                    em.table(id).unwrap_or(l.narrow_table()),
                    em.poly(id),
                )?)
            }
            Unit::InputJ(_) | Unit::FixAccum(_) => Lanes::None,
            _ => return None,
        };
        v.push(l);
    }
    Some(v)
}

/// A kernel ready to run over one call's j.
pub(super) struct Prepared<'a> {
    t: Avx2Token,
    kernel: super::generated::Kernel,
    /// The hand-written `gravity_g5` kernel, run instead of `kernel` when set.
    g5: Option<&'a super::g5::G5>,
    lanes: Vec<Lanes<'a>>,
    /// j word `k` of every j-particle, as `u32` (the narrow widths).
    cols: Vec<Vec<u32>>,
    /// The j done by the kernel: the full groups of 8.
    n: usize,
    /// A range-checked run (`super::Fused::new` prepares one with the hand-written kernel
    /// only).
    checked: bool,
}

impl<'a> Prepared<'a> {
    pub(super) fn new(
        t: Avx2Token,
        em: &'a Emulator,
        k: usize,
        g5: Option<&'a super::g5::G5>,
        j: &DeviceWords,
        checked: bool,
    ) -> Option<Prepared<'a>> {
        let kernel = KERNELS.get(k)?.2;
        let lanes = if g5.is_some() { Vec::new() } else { lanes(em)? };
        let cols = (0..j.per_particle)
            .map(|k| {
                (0..j.n)
                    .map(|p| j.words[p * j.per_particle + k] as u32)
                    .collect()
            })
            .collect();
        Some(Prepared {
            t,
            kernel,
            g5,
            lanes,
            cols,
            n: j.n / 8 * 8,
            checked,
        })
    }

    /// See [`super::Fused::run`]; 0 (nothing done) if the kernel refused the lanes.
    pub(super) fn run(&self, ival: &[u128], sums: &mut [u64]) -> (usize, bool) {
        let _ = self.t;
        if let Some(g) = self.g5 {
            let r = if self.checked {
                // SAFETY: `G5::new` found AVX2 and FMA on this processor.
                unsafe { g.run::<true>(ival, &self.cols, self.n, sums) }
            } else {
                // SAFETY: as above.
                unsafe { g.run::<false>(ival, &self.cols, self.n, sums) }
            };
            return r.map_or((0, true), |clean| (self.n, clean));
        }
        // SAFETY: the kernel is a `#[target_feature(enable = "avx2")]` function, and an
        // `Avx2Token` exists only when `crate::simd::detect` found avx2 (with bmi1, bmi2
        // and lzcnt) on this processor (`simd::tokens`).
        let done = unsafe { (self.kernel)(&self.lanes, ival, &self.cols, self.n, sums) };
        (if done { self.n } else { 0 }, true)
    }
}

/// The i-only value of node `id`, broadcast (the narrow widths: 32 bits).
#[target_feature(enable = "avx2")]
#[inline]
pub(super) fn bcast(ival: &[u128], id: usize) -> __m256i {
    _mm256_set1_epi32(ival.get(id).copied().unwrap_or(0) as u32 as i32)
}

/// The first `n` values of j column `k` (fewer if there are fewer).
#[inline]
pub(super) fn col(cols: &[Vec<u32>], k: usize, n: usize) -> &[u32] {
    cols.get(k).map_or(&[][..], |c| &c[..n.min(c.len())])
}

/// Zero.
#[target_feature(enable = "avx2")]
#[inline]
pub(super) fn zero() -> __m256i {
    _mm256_setzero_si256()
}

/// Lane-wise wrapping sum of four `u64`s.
#[target_feature(enable = "avx2")]
#[inline]
pub(super) fn add64(a: __m256i, b: __m256i) -> __m256i {
    _mm256_add_epi64(a, b)
}
