//! Magnitude bounds of the float nodes over one block of i-particles against the whole
//! j-set, so that a float unit whose results provably neither saturate nor flush runs
//! its loop without the range clamp (`fast::LVL_FREE`, `fast::round0`), with the same
//! bits.
//!
//! A `Bound` says: every value `v` of the node is zero or `lo <= |v| <= hi`. The j
//! inputs' bounds are taken from their columns once per j-set, the per-i nodes' (i inputs,
//! constants, i-only operations) from their values in the block's lanes; every other node's
//! follows from its inputs' by the rules of `derive`, each a bound of the exact result
//! widened for the roundings (`widen`), with the signs where they are known (all values
//! `>= 0`, or all `<= 0`). A sum of operands of one sign is at least its smaller non-zero
//! operand; any other sum or difference is bounded below by the granularity of format
//! values rather than their size (a difference of close values can be arbitrarily smaller
//! than its operands): a value of a format with `m` mantissa bits and `|v| >= lo` is a
//! multiple of `2^(floor(log2 lo) - m)`, so a non-zero sum or difference of two such
//! values is at least the smaller of the two powers (and stays so through both roundings,
//! which are monotone and keep powers of two).
//!
//! A unit runs free when its results' bound (for a divide or reciprocal: of the quotients
//! of non-zero operands; a zero divisor or dividend is overridden after the rounding) lies
//! in `[min, max]` of its format: there `fast::round0` gives the bits of the clamp
//! (`fast::fin0`). Checked runs (`run_words_checked`) always run the clamped loops.
//! A bound that cannot be made (a node type without a rule, a NaN from the arithmetic of
//! the bounds) is `None`, and nothing that reads it runs free.
//!
//! The path is on by default; [`set_enabled`] or `PGR_CLAMP_FREE=0` turns it off (the
//! benchmark and the tests compare both).

use std::sync::atomic::{AtomicU8, AtomicU64, Ordering};

use super::Emulator;
use super::bind::Unit;
use crate::format::{Float, Format};
use crate::pgdl::catalog::Kernel;
use crate::prim::float::kernel;
use crate::prim::float::{BinaryOp, UnaryOp};

static MODE: AtomicU8 = AtomicU8::new(0);

/// Turns the clamp-free loops on or off for every later run in this process (on unless
/// `PGR_CLAMP_FREE=0` is set); for benchmarks and tests that compare both.
pub fn set_enabled(on: bool) {
    MODE.store(if on { 1 } else { 2 }, Ordering::Relaxed);
}

/// Whether the clamp-free loops are on ([`set_enabled`], else not `PGR_CLAMP_FREE=0`).
pub fn enabled() -> bool {
    match MODE.load(Ordering::Relaxed) {
        0 => {
            let on = std::env::var("PGR_CLAMP_FREE").map_or(true, |v| v != "0");
            set_enabled(on);
            on
        }
        m => m != 2,
    }
}

/// For tests only: every unit with a clamp-free loop runs it, proved or not (wrong
/// results where some result leaves the range: the tests show that their particle sets
/// need the proof). `false` goes back to [`set_enabled`]`(true)`.
#[doc(hidden)]
pub fn set_unproved(on: bool) {
    MODE.store(if on { 3 } else { 1 }, Ordering::Relaxed);
}

fn unproved() -> bool {
    MODE.load(Ordering::Relaxed) == 3
}

static FREE_NODES: AtomicU64 = AtomicU64::new(0);

/// For tests: the number of (i block, node) pairs that ran clamp-free in this process so
/// far (every node that ran without its clamp over one block of i-particles counts once).
#[doc(hidden)]
pub fn free_node_blocks() -> u64 {
    FREE_NODES.load(Ordering::Relaxed)
}

/// Every value of a node is zero or has a magnitude in `[lo, hi]` (`lo = inf`, `hi = 0`
/// when every value is zero); `pos`: no value is negative, `neg`: none is positive;
/// `zero`: a value may be zero.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Bound {
    pub lo: f64,
    pub hi: f64,
    pub pos: bool,
    pub neg: bool,
    pub zero: bool,
}

impl Bound {
    /// No non-zero value yet.
    pub const EMPTY: Bound = Bound {
        lo: f64::INFINITY,
        hi: 0.0,
        pos: true,
        neg: true,
        zero: false,
    };

    /// Widened to hold `v` too.
    #[inline]
    pub fn add(&mut self, v: f64) {
        let a = v.abs();
        if a != 0.0 {
            self.lo = self.lo.min(a);
            self.hi = self.hi.max(a);
            self.pos &= v > 0.0;
            self.neg &= v < 0.0;
        } else {
            self.zero = true;
        }
    }

    /// The bound of the values `xs` (format values: finite).
    pub fn of(xs: &[f64]) -> Bound {
        let mut b = Bound::EMPTY;
        for &v in xs {
            b.add(v);
        }
        b
    }

    /// Whether every non-zero value is inside `f`'s range `[min, max]`.
    fn inside(&self, f: &Float) -> bool {
        self.lo >= f.min_positive() && self.hi <= f.max_value()
    }

    /// The granularity of values of a format with `m` mantissa bits and this bound: every
    /// non-zero one is a multiple of the power of two returned (`inf` for no non-zero one).
    fn quantum(&self, m: u32) -> f64 {
        if !(self.lo.is_finite() && self.lo > 0.0) {
            return f64::INFINITY;
        }
        let e = ((self.lo.to_bits() >> 52) & 0x7ff) as i32 - 1023;
        // A binary64 subnormal `lo` (never a value of an `exp <= 10` format) gives a
        // quantum below its own, which is still a lower bound.
        2f64.powi(e - m as i32)
    }

    /// With these signs.
    fn signs(self, pos: bool, neg: bool) -> Bound {
        Bound { pos, neg, ..self }
    }

    /// With this `zero`.
    fn zero(self, zero: bool) -> Bound {
        Bound { zero, ..self }
    }
}

/// The bound of exact results in `[lo, hi]` once rounded to a format of `m` mantissa
/// bits (and before that to binary64, and with the bound's own binary64 arithmetic): each
/// of those roundings moves a value by a relative `2^-m` at most (`2^-53` for binary64,
/// twice), so `lo (1 - 2^(1-m))` and `hi (1 + 2^(1-m))` hold (`m <= 25`, where the loops
/// without the clamp exist). Signs unknown, zero possible.
fn widen(lo: f64, hi: f64, m: u32) -> Bound {
    let r = 2f64.powi(1 - m as i32);
    Bound {
        lo: lo * (1.0 - r),
        hi: hi * (1.0 + r),
        pos: false,
        neg: false,
        zero: true,
    }
}

/// The largest magnitude of `f` (a result of a division by zero), as a bound of the
/// sign of the dividend.
fn union_max(c: Bound, f: &Float, pos: bool) -> Bound {
    let m = f.max_value();
    Bound {
        lo: c.lo.min(m),
        hi: c.hi.max(m),
        pos,
        neg: false,
        zero: c.zero,
    }
}

/// The float format of node `id`, if it has one.
fn float_of(em: &Emulator, id: usize) -> Option<Float> {
    match em.pipeline.nodes.get(id)?.format {
        Format::Float(f) => Some(f),
        _ => None,
    }
}

/// The bound of node `id`'s results from its inputs' (`b`, every earlier node), and
/// whether the node may run without its clamp. `(None, false)` where no rule applies.
fn derive(em: &Emulator, b: &[Option<Bound>], id: usize) -> (Option<Bound>, bool) {
    let node = &em.pipeline.nodes[id];
    let input = |k: usize| -> Option<(Bound, Float)> {
        let x = *node.inputs.get(k)?;
        if x >= id {
            return None;
        }
        Some((b[x]?, float_of(em, x)?))
    };
    match &em.units[id] {
        Unit::FBin(p) => {
            let (Some((x, fx)), Some((y, fy))) = (input(0), input(1)) else {
                return (None, false);
            };
            let m = p.format.man_bits();
            // `core`: the results that go through the rounding; `out`: every result.
            let (core, out) = match p.op {
                BinaryOp::Add | BinaryOp::Sub => {
                    // Operands of one sign (for `x - y`: of opposite signs) add magnitudes:
                    // a non-zero result is at least the smaller non-zero operand. Else
                    // the granularity of the operands bounds a non-zero result.
                    let (ys_pos, ys_neg) = if p.op == BinaryOp::Sub {
                        (y.neg, y.pos)
                    } else {
                        (y.pos, y.neg)
                    };
                    let same = (x.pos && ys_pos) || (x.neg && ys_neg);
                    let lo = if same {
                        // At least each operand that is never zero (both >= 0, or both
                        // <= 0), and a non-zero operand when both may be zero.
                        match (x.zero, y.zero) {
                            (false, false) => x.lo.max(y.lo),
                            (true, false) => y.lo,
                            (false, true) => x.lo,
                            (true, true) => x.lo.min(y.lo),
                        }
                    } else {
                        x.quantum(fx.man_bits()).min(y.quantum(fy.man_bits()))
                    };
                    let c = widen(lo, x.hi + y.hi, m)
                        .signs(x.pos && ys_pos, x.neg && ys_neg)
                        .zero(!same || (x.zero && y.zero));
                    (c, c)
                }
                BinaryOp::UnsignedAdd => {
                    let c = widen(x.lo.min(y.lo), x.hi + y.hi, m)
                        .signs(x.pos, x.neg)
                        .zero(x.zero && y.zero);
                    (c, c)
                }
                BinaryOp::Mult => {
                    // A node times itself is a square.
                    let square = node.inputs.first() == node.inputs.get(1);
                    let c = widen(x.lo * y.lo, x.hi * y.hi, m)
                        .signs(
                            square || (x.pos && y.pos) || (x.neg && y.neg),
                            (x.pos && y.neg) || (x.neg && y.pos),
                        )
                        .zero(x.zero || y.zero);
                    (c, c)
                }
                BinaryOp::Div => {
                    let c = widen(x.lo / y.hi, x.hi / y.lo, m).zero(x.zero);
                    // A zero divisor gives the largest magnitude with the dividend's sign.
                    let out = if y.zero {
                        union_max(c, &p.format, x.pos && y.pos)
                    } else {
                        c
                    };
                    (c, out)
                }
            };
            finish(core, out, &p.format, p.can_run_free())
        }
        Unit::FUn(p) => {
            let Some((x, _)) = input(0) else {
                return (None, false);
            };
            let m = p.format.man_bits();
            let (core, out) = match p.op {
                UnaryOp::Sqrt => {
                    let c = widen(x.lo.sqrt(), x.hi.sqrt(), m)
                        .signs(true, false)
                        .zero(x.zero);
                    (c, c)
                }
                UnaryOp::Square => {
                    let c = widen(x.lo * x.lo, x.hi * x.hi, m)
                        .signs(true, false)
                        .zero(x.zero);
                    (c, c)
                }
                UnaryOp::Recipro => {
                    let c = widen(1.0 / x.hi, 1.0 / x.lo, m).zero(false);
                    // `1 / 0` is the largest magnitude, positive.
                    let out = if x.zero {
                        union_max(c, &p.format, x.pos)
                    } else {
                        c
                    };
                    (c, out)
                }
                UnaryOp::ExpAdd(sh) => {
                    let s = 2f64.powi(sh);
                    let c = widen(x.lo * s, x.hi * s, m)
                        .signs(x.pos, x.neg)
                        .zero(x.zero);
                    (c, c)
                }
                UnaryOp::Abs => return (Some(x.signs(true, false)), false),
                UnaryOp::Negate => return (Some(x.signs(x.neg, x.pos)), false),
            };
            finish(core, out, &p.format, p.can_run_free())
        }
        Unit::FMask { .. } => (input(0).map(|(x, _)| x.zero(true)), false),
        Unit::FKernel { kernel: k, float } => {
            let Some(a0) = kernel::free_from(float) else {
                return (None, false);
            };
            let m = float.man_bits() as i32;
            // Bounds of the unit's results (see `kernel::free_from`), whatever its input:
            // `w` in `{0} + [2^(-3m-3), 2]`, `w'/q` in `{0} + [-6, -2^(-2m-3)]`.
            let out = match k {
                Kernel::W => Bound {
                    lo: 2f64.powi(-3 * m - 3),
                    hi: 2.0,
                    pos: true,
                    neg: false,
                    zero: true,
                },
                Kernel::DW => Bound {
                    lo: 2f64.powi(-2 * m - 3),
                    hi: 6.0,
                    pos: false,
                    neg: true,
                    zero: true,
                },
            };
            let free = input(0).is_some_and(|(x, _)| x.lo >= a0);
            (Some(out), free)
        }
        _ => (None, false),
    }
}

/// The node's bound and whether it runs free: its `core` results (those that go through
/// the rounding) inside the format's range and a loop without the clamp available. A node
/// that keeps its clamp saturates and flushes, so its bound is `out` brought into the
/// range (a flush making a zero possible). `(None, false)` for a bound that is not a
/// number.
fn finish(core: Bound, out: Bound, f: &Float, can: bool) -> (Option<Bound>, bool) {
    let nan = |b: &Bound| b.lo.is_nan() || b.hi.is_nan();
    if nan(&core) || nan(&out) {
        return (None, false);
    }
    let free = can && core.inside(f);
    if free {
        return (Some(out), true);
    }
    let (min, max) = (f.min_positive(), f.max_value());
    let flush = out.lo < min;
    let b = Bound {
        lo: out.lo.max(min),
        hi: out.hi.min(max),
        zero: out.zero || flush,
        ..out
    };
    (Some(b), false)
}

/// The bounds of every node (`b`: the known ones, the per-i nodes' and j inputs', `None`
/// elsewhere, filled in here) and whether each runs free (`free`, one per node). Returns
/// whether some node with a loop without the clamp was not proved free: then the
/// evaluator refines the bounds block by block ([`refine`], [`measured`]).
pub(super) fn free_nodes(
    em: &Emulator,
    per_block: &[usize],
    b: &mut [Option<Bound>],
    free: &mut [bool],
) -> bool {
    free.fill(false);
    let mut n = 0;
    let mut left = false;
    for &id in per_block {
        if matches!(em.units[id], Unit::InputJ(_)) {
            continue;
        }
        free[id] = refine(em, b, id);
        n += u64::from(free[id]);
        left |= !free[id] && can_run_free(em, id);
    }
    FREE_NODES.fetch_add(n, Ordering::Relaxed);
    left
}

/// Which nodes the evaluator handles block by block after [`free_nodes`] left some unit
/// unproved: `meas[id]`, its bound is measured over each block ([`measured`]; the masks and
/// the units not proved free, where a node of `redo` reads them), and `redo[id]`, its
/// bound and freedom are derived again before each block ([`refine`]; every node that reads
/// a measured one, directly or through others). Returns whether there is any.
pub(super) fn plan_refine(
    em: &Emulator,
    per_block: &[usize],
    free: &[bool],
    meas: &mut [bool],
    redo: &mut [bool],
) -> bool {
    let nodes = &em.pipeline.nodes;
    meas.fill(false);
    redo.fill(false);
    let mut seed = vec![false; nodes.len()];
    for &id in per_block {
        seed[id] =
            matches!(em.units[id], Unit::FMask { .. }) || (can_run_free(em, id) && !free[id]);
    }
    for &id in per_block {
        if matches!(em.units[id], Unit::InputJ(_)) || em.units[id].is_accumulator() {
            continue;
        }
        redo[id] = nodes[id]
            .inputs
            .iter()
            .any(|&x| x < id && (seed[x] || redo[x]));
    }
    for &id in per_block {
        for &x in &nodes[id].inputs {
            if x < id && redo[id] && (seed[x] || redo[x]) && measures(em, x, false) {
                meas[x] = true;
            }
        }
    }
    redo.iter().any(|&r| r)
}

/// Node `id`'s bound from its inputs' (into `b[id]`), and whether it runs free. The
/// evaluator calls it before each block's loop of the node where [`free_nodes`] left
/// some node unproved, after replacing the bounds of the nodes that ran with their clamp
/// by their values' over the block ([`measured`]): tighter than any derived bound.
pub(super) fn refine(em: &Emulator, b: &mut [Option<Bound>], id: usize) -> bool {
    if matches!(em.units[id], Unit::InputJ(_)) {
        return false;
    }
    let (bound, f) = derive(em, b, id);
    b[id] = bound;
    f || (unproved() && can_run_free(em, id))
}

/// Whether node `id` gets its bound measured over each block ([`measured`]) when the
/// bounds are refined block by block (`free`: it ran without its clamp): the float units
/// that ran with their clamp (the derived bound did not prove them in range, so their
/// values' bound is tighter), and the masks (`pg_float_mask`), whose derived bound is
/// their input's, though they keep only some of its values (in `sph_force`, `mu` keeps
/// the negative `mu_ij` of approaching pairs: measured, it has a sign, and every unit
/// after it runs free).
pub(super) fn measures(em: &Emulator, id: usize, free: bool) -> bool {
    match em.units[id] {
        Unit::FBin(_) | Unit::FUn(_) | Unit::FKernel { .. } => !free,
        Unit::FMask { .. } => true,
        _ => false,
    }
}

/// The bound of the values `xs` (a block of one node), in one pass that vectorises.
pub(super) fn measured(xs: &[f64]) -> Bound {
    const W: usize = 8;
    let mut lo = [f64::INFINITY; W];
    let mut hi = [0.0f64; W];
    let (mut npos, mut nneg, mut nzero) = ([0u64; W], [0u64; W], [0u64; W]);
    // One value into lane `l` (a macro, so that it inlines into each level's loop).
    macro_rules! take {
        ($l:expr, $v:expr) => {{
            let (l, v): (usize, f64) = ($l, $v);
            let a = v.abs();
            // A zero (or NaN: never a format value) leaves `lo` alone.
            let nz = if a > 0.0 { a } else { f64::INFINITY };
            lo[l] = if nz < lo[l] { nz } else { lo[l] };
            hi[l] = if a > hi[l] { a } else { hi[l] };
            npos[l] += u64::from(v > 0.0);
            nneg[l] += u64::from(v < 0.0);
            nzero[l] += u64::from(a == 0.0);
        }};
    }
    crate::simd::dispatch!({
        let mut chunks = xs.chunks_exact(W);
        for c in &mut chunks {
            for (l, &v) in c.iter().enumerate() {
                take!(l, v);
            }
        }
        for (l, &v) in chunks.remainder().iter().enumerate() {
            take!(l, v);
        }
    });
    let sum = |x: &[u64; W]| x.iter().sum::<u64>();
    let n = xs.len() as u64;
    let (p, q, z) = (sum(&npos), sum(&nneg), sum(&nzero));
    Bound {
        lo: lo.iter().fold(f64::INFINITY, |a, &b| a.min(b)),
        hi: hi.iter().fold(0.0, |a, &b| a.max(b)),
        pos: q == 0,
        neg: p == 0,
        // Anything not counted (a NaN) makes the bound useless: no sign, and `lo` 0.
        zero: z > 0 || p + q + z != n,
    }
    .nan_safe(p + q + z == n)
}

impl Bound {
    /// `self` if `ok`, else a bound that proves nothing.
    fn nan_safe(self, ok: bool) -> Bound {
        if ok {
            self
        } else {
            Bound {
                lo: 0.0,
                hi: f64::INFINITY,
                pos: false,
                neg: false,
                zero: true,
            }
        }
    }
}

/// Whether node `id` has a loop without the clamp.
fn can_run_free(em: &Emulator, id: usize) -> bool {
    match &em.units[id] {
        Unit::FBin(p) => p.can_run_free(),
        Unit::FUn(p) => p.can_run_free(),
        Unit::FKernel { float, .. } => kernel::free_from(float).is_some(),
        _ => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// [`measured`] (the vectorised pass) equals [`Bound::of`] (the plain one) on blocks of
    /// every length to 40 with zeros, both signs and a wide range of magnitudes, and proves
    /// nothing about a block with a NaN.
    #[test]
    fn measured_equals_the_plain_bound() {
        let mut s = 0x1234_5678_9abc_def1u64;
        let mut next = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            s
        };
        for len in 0..40 {
            for kind in 0..4 {
                let xs: Vec<f64> = (0..len)
                    .map(|_| {
                        let r = next();
                        let v = f64::from_bits((r >> 12) | (((r % 200) + 923) << 52));
                        match (kind, r % 5) {
                            (0, _) => v,
                            (1, _) => -v,
                            (_, 0) => 0.0,
                            (_, 1) => -v,
                            _ => v,
                        }
                    })
                    .collect();
                assert_eq!(measured(&xs), Bound::of(&xs), "{xs:?}");
                if len > 0 {
                    let mut bad = xs.clone();
                    bad[len / 2] = f64::NAN;
                    let b = measured(&bad);
                    assert!(b.lo == 0.0 && b.hi == f64::INFINITY && b.zero, "{b:?}");
                }
            }
        }
    }
}
