//! Host-side guards: runs whose result the board would compute without complaint but
//! wrongly, refused before they start.
//!
//! The board (and the emulator's evaluators, which reproduce it bit for bit) cannot know
//! that a fixed-point difference wrapped around. GRAPE's positions are unsigned fixed point
//! over the range set by `set_range`, and `xi - xj` wraps modulo `2^N`: a separation of
//! half the range or more comes out as that of the periodic image, a silent error for an
//! open system. [`Emulator::check_differences`] finds every fixed-point add or subtract
//! whose two operands are an i-input and a j-input, and refuses the run when the exact
//! result for some pair falls outside the output's signed range, naming the pair. It looks
//! only at the extremes of each operand over its particles, so it costs `O(ni + nj)`.
//!
//! Everything else that goes out of range inside the pipeline is found while it runs: the
//! [`RangeReport`] of [`Emulator::run_words_checked`]. Each node has one [`Check`], a
//! predicate on its values defined here once for both evaluators:
//!
//! * `pg_conv_ltof`: an input whose magnitude is `2^(NFIX-1)` or more (the field wraps),
//!   or whose shift leaves the unit's 64-bit register;
//! * `pg_conv_floattofix` and the conversion inside `pg_float_fixaccum`: an input whose
//!   rounded value is outside the fixed-point range (it is clipped);
//! * float operations: a result whose magnitude reached the format's largest, `max` (it
//!   saturated). This one is *soft*: a saturated value is often harmless (a coincident
//!   pair's `1/r^3` times a zero separation), so it only taints what depends on it, and
//!   the pair is an event when a tainted non-zero term reaches an accumulator (see
//!   [`pair_event`]). A float accumulator that ends at `max` is an event too;
//! * float products, quotients, squares, reciprocals, sums and differences: a result
//!   flushed to zero (below the format's smallest magnitude) whose exact value is not
//!   zero (the product of two non-zero values, the sum of two that do not cancel). Soft
//!   as well: it taints what depends on it, a sum or difference whose result is not zero
//!   is clean again (the other operand dominated; the flush moved it by less than the
//!   smallest magnitude), and the pair is an event when a tainted term reaches an
//!   accumulator, zero or not ([`RangeKind::FloatFlush`]). The SPH pipelines
//!   formed `h^-5` alone before they were reordered: at `h > 5e7` it flushed, and every
//!   gradient term came out an exact, unreported 0;
//! * fixed-point accumulators: their sum wraps exactly modulo `2^NACC`, so the result is
//!   wrong exactly when the true sum of the terms leaves the signed range; each keeps an
//!   `i128` shadow sum, compared at the end.
//!
//! The reference evaluator runs [`pair_event`] on every pair. The fast one OR-reduces each
//! checked node's predicate over its block buffer (one pass per checked node), and only for
//! a block where some predicate fired runs [`pair_event`] on each of its pairs, from the
//! block buffers: both give the same events, which tests prove on the hard cases. A
//! `pg_float_fixaccum` sum is not shadowed exactly in the fast evaluator: it bounds the sum
//! by `sum |x|` and, for the rare i-particle whose bound reaches the range, takes the event
//! from the reference on that particle. [`Emulator::run_words`] runs none of the checks.
//!
//! Not checked: fixed-point multiplies and adds other than the i/j differences above
//! (none of the shipped pipelines can wrap there), log-format exponent overflow in
//! `pg_log_muldiv` / `pg_log_expadd`, and a float accumulator that saturates in the middle
//! of its sum but ends below `max`.

use super::bind::Unit;
use super::{DeviceWords, EmuError, Emulator, role_idx};
use crate::format::Format;
use crate::ir::{NodeKind, PrimOp, Role};
use crate::prim::fix::{AddSub, PgFixAccum};
use crate::prim::float::{BinaryOp, FloatFixAccum, UnaryOp};

/// One operand: which role and word of a particle it reads, and how to read the word.
#[derive(Clone, Copy)]
struct Operand {
    role: Role,
    word: usize,
    bits: u32,
    unsigned: bool,
}

impl Operand {
    fn value(&self, w: u128) -> i128 {
        let w = w as u64;
        if self.unsigned {
            return w as i128;
        }
        let shift = 64 - self.bits;
        (((w << shift) as i64) >> shift) as i128
    }

    /// (min, index of min, max, index of max) over `n` particles whose word is `word(p)`.
    fn extremes_by(
        &self,
        n: usize,
        word: impl Fn(usize) -> u128,
    ) -> Option<(i128, usize, i128, usize)> {
        let mut best: Option<(i128, usize, i128, usize)> = None;
        for p in 0..n {
            let v = self.value(word(p));
            best = Some(match best {
                None => (v, p, v, p),
                Some((lo, il, hi, ih)) => {
                    let (lo, il) = if v < lo { (v, p) } else { (lo, il) };
                    let (hi, ih) = if v > hi { (v, p) } else { (hi, ih) };
                    (lo, il, hi, ih)
                }
            });
        }
        best
    }
}

impl Emulator {
    fn operand(&self, node: usize) -> Option<Operand> {
        let n = &self.pipeline.nodes[node];
        let NodeKind::Input { role } = n.kind else {
            return None;
        };
        let Format::Fix(fix) = n.format else {
            return None;
        };
        let iface = &self.pipeline.interface;
        let e = n.elem.unwrap_or(0);
        let word = self.elems[role_idx(role)]
            .iter()
            .position(|x| iface.vars[x.var].name == n.var && x.elem == e)?;
        let unsigned = iface.vars[self.elems[role_idx(role)][word].var].unsigned;
        Some(Operand {
            role,
            word,
            bits: fix.bits(),
            unsigned,
        })
    }

    /// Every fixed-point add or subtract whose operands are an i-input and a j-input:
    /// the node, its operation and width, and the two operands.
    fn difference_nodes(&self) -> Vec<(usize, AddSub, u32, Operand, Operand)> {
        let mut out = Vec::new();
        for (id, node) in self.pipeline.nodes.iter().enumerate() {
            let Some(PrimOp::FixAddSub { op, fix, .. }) = node.op() else {
                continue;
            };
            let (Some(&a), Some(&b)) = (node.inputs.first(), node.inputs.get(1)) else {
                continue;
            };
            let (Some(a), Some(b)) = (self.operand(a), self.operand(b)) else {
                continue;
            };
            if a.role == b.role {
                continue;
            }
            out.push((id, *op, fix.bits(), a, b));
        }
        out
    }

    /// The [`Extremes`] of `role` over `n` particles whose element `k` of particle `p` is
    /// `word(p, k)` (a device word, low bits). Only the elements that
    /// [`Emulator::check_differences`] reads are visited, once each.
    pub fn extremes_with(
        &self,
        role: Role,
        n: usize,
        word: impl Fn(usize, usize) -> u128,
    ) -> Extremes {
        let mut elems = vec![None; self.per_particle(role)];
        let mut seen = vec![false; elems.len()];
        for (_, _, _, a, b) in self.difference_nodes() {
            for o in [a, b] {
                if o.role != role || seen.get(o.word) != Some(&false) {
                    continue;
                }
                seen[o.word] = true;
                elems[o.word] = o.extremes_by(n, |p| word(p, o.word));
            }
        }
        Extremes { elems }
    }

    /// The elements of `role` that [`Emulator::check_differences`] reads, each once, with
    /// how their words read as numbers: `(element, bits, unsigned)` (a signed word is
    /// sign-extended from `bits`). A converter that finds the extremes while it converts
    /// reads these and builds [`Extremes::from_elements`].
    pub fn difference_elements(&self, role: Role) -> Vec<(usize, u32, bool)> {
        let mut out: Vec<(usize, u32, bool)> = Vec::new();
        for (_, _, _, a, b) in self.difference_nodes() {
            for o in [a, b] {
                if o.role == role && !out.iter().any(|e| e.0 == o.word) {
                    out.push((o.word, o.bits, o.unsigned));
                }
            }
        }
        out
    }

    /// The [`Extremes`] of `role` in device words as [`Emulator::encode`] gives them.
    pub fn extremes(&self, role: Role, words: &DeviceWords) -> Extremes {
        self.extremes_with(role, words.n, |p, k| {
            words.words[p * words.per_particle + k]
        })
    }

    /// Refuse a run in which a fixed-point sum or difference of an i-input and a j-input
    /// wraps around for some pair: the board would return the
    /// force of a periodic image instead. `i` and `j` are device words as
    /// [`Emulator::encode`] gives them. [`Emulator::run`] calls it; the raw
    /// [`Emulator::run_words`] does not, since it models the board.
    pub fn check_differences(&self, i: &DeviceWords, j: &DeviceWords) -> Result<(), EmuError> {
        self.check_extremes(&self.extremes(Role::I, i), &self.extremes(Role::J, j))
    }

    /// [`Emulator::check_differences`] on the [`Extremes`] of the i- and the j-particles
    /// (for a host that keeps those of a j-set across many i-sets).
    pub fn check_extremes(&self, i: &Extremes, j: &Extremes) -> Result<(), EmuError> {
        for (id, op, bits, a, b) in self.difference_nodes() {
            let node = &self.pipeline.nodes[id];
            let ext = |o: &Operand| {
                let e = if o.role == Role::I { i } else { j };
                e.elems.get(o.word).copied().flatten()
            };
            let (Some(ea), Some(eb)) = (ext(&a), ext(&b)) else {
                continue;
            };
            let (alo, ial, ahi, iah) = ea;
            let (blo, ibl, bhi, ibh) = eb;
            // The exact result's extremes, and the pair of particles that reach each.
            let (lo, lo_pair, hi, hi_pair) = match op {
                AddSub::Sub => (alo - bhi, (ial, ibh), ahi - blo, (iah, ibl)),
                AddSub::Add => (alo + blo, (ial, ibl), ahi + bhi, (iah, ibh)),
            };
            let half = 1i128 << (bits - 1);
            let bad = if hi >= half {
                Some((hi, hi_pair))
            } else if lo < -half {
                Some((lo, lo_pair))
            } else {
                None
            };
            if let Some((value, (pa, pb))) = bad {
                let (ip, jp) = if a.role == Role::I {
                    (pa, pb)
                } else {
                    (pb, pa)
                };
                return Err(EmuError::WrappedDifference {
                    node: node.name(),
                    line: node.line,
                    i_particle: ip,
                    j_particle: jp,
                    value,
                    bits,
                });
            }
        }
        Ok(())
    }
}

/// What [`Emulator::check_differences`] needs of one role's particles: for every element
/// that a fixed-point i/j add or subtract reads, its smallest and largest value and the
/// particles holding them ([`Emulator::extremes`], [`Emulator::extremes_with`]). A host
/// that converts a j-set once keeps its extremes and checks each i-set against them
/// ([`Emulator::check_extremes`]) in `O(ni)`.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Extremes {
    /// Per element of the role: (min, its particle, max, its particle); `None` for an
    /// element no such node reads, or no particle.
    elems: Vec<Option<(i128, usize, i128, usize)>>,
}

impl Extremes {
    /// The extremes of a role of `per_particle` elements from `(element, (min, its
    /// particle, max, its particle))` for the elements of
    /// [`Emulator::difference_elements`], as [`Emulator::extremes_with`] gives them when
    /// the particle of each is the first that holds it.
    pub fn from_elements(
        per_particle: usize,
        found: impl IntoIterator<Item = (usize, (i128, usize, i128, usize))>,
    ) -> Extremes {
        let mut elems = vec![None; per_particle];
        for (k, e) in found {
            if let Some(slot) = elems.get_mut(k) {
                *slot = Some(e);
            }
        }
        Extremes { elems }
    }
}

// ---------------------------------------------------------------------------------------
// Range events: what the board computes silently wrong, reported beside its words.
// ---------------------------------------------------------------------------------------

/// What went out of range in a node (see [`RangeEvent`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum RangeKind {
    /// `pg_conv_ltof`: the value is `2^(NFIX-1)` or more, beyond the sign-magnitude field,
    /// and wraps (its high bits are lost).
    FixConversionOverflow,
    /// A fixed-point accumulator (`pg_fix_accum`, `pg_float_fixaccum`): the exact sum of
    /// the terms left the accumulator's signed range, so the wrapped sum is wrong.
    AccumulatorOverflow,
    /// A float operation's result reached the format's largest magnitude (saturated), and
    /// a non-zero term of an accumulator depends on it; or a float accumulator ended at
    /// the largest magnitude.
    FloatSaturation,
    /// A float-to-fixed conversion (`pg_conv_floattofix`, the input of
    /// `pg_float_fixaccum`) was clipped to the fixed-point range.
    ConversionSaturation,
    /// A float operation's result was flushed to zero although its exact value is not
    /// zero (an underflow below the format's smallest magnitude), and an accumulator's
    /// term depends on it.
    FloatFlush,
}

impl RangeKind {
    /// A short description.
    pub fn describe(self) -> &'static str {
        match self {
            RangeKind::FixConversionOverflow => "overflowed its fixed-point conversion field",
            RangeKind::AccumulatorOverflow => "overflowed its fixed-point accumulator",
            RangeKind::FloatSaturation => "saturated at the float format's largest magnitude",
            RangeKind::ConversionSaturation => "was clipped by its float-to-fixed conversion",
            RangeKind::FloatFlush => {
                "flushed to zero below the float format's smallest magnitude (its exact value is not zero)"
            }
        }
    }
}

/// One i-particle whose result is wrong: the first out-of-range event found for it (in j
/// order, and within a pair in the pipeline's node order; the accumulators' end-of-sum
/// checks come last).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct RangeEvent {
    /// The i-particle (0-based).
    pub i: usize,
    /// The j-particle of the pair, `None` for an accumulator's end-of-sum check.
    pub j: Option<usize>,
    /// The node (index into the pipeline's nodes) where it happened: for
    /// [`RangeKind::FloatSaturation`] of a pair, the first node that saturated.
    pub node: usize,
    /// What happened.
    pub kind: RangeKind,
}

/// The range events of one run, one per affected i-particle, in i order. Empty when every
/// result is what the exact arithmetic of the formats gives.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RangeReport {
    /// The events.
    pub events: Vec<RangeEvent>,
}

impl RangeReport {
    /// Whether no event was found.
    pub fn is_empty(&self) -> bool {
        self.events.is_empty()
    }
}

/// A node's value as the checks see it: a fix/log/flag pattern or a float value.
#[derive(Clone, Copy, Debug)]
pub(super) enum Val {
    U(u64),
    F(f64),
}

impl Val {
    pub(super) fn f(self) -> f64 {
        match self {
            Val::F(x) => x,
            Val::U(_) => 0.0,
        }
    }
    fn u(self) -> u64 {
        match self {
            Val::U(x) => x,
            Val::F(_) => 0,
        }
    }
}

/// When a zero result of a float operation is a flush (its exact value is not zero), by
/// the operation's inputs `a`, `b` (see [`Flush::flushed`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Flush {
    /// Never (the operation cannot underflow, or is not checked).
    Never,
    /// `a * b`: both non-zero.
    Product,
    /// `a / b`, `a * a`, `1 / a`: `a` non-zero.
    First,
    /// `a + b`: `a != -b`.
    Sum,
    /// `a - b`: `a != b`.
    Difference,
}

impl Flush {
    /// Whether the result `z` of inputs `a`, `b` is a flush to zero.
    #[inline(always)]
    pub(super) fn flushed(self, z: f64, a: f64, b: f64) -> bool {
        z == 0.0
            && match self {
                Flush::Never => false,
                Flush::Product => a != 0.0 && b != 0.0,
                Flush::First => a != 0.0,
                Flush::Sum => a != -b,
                Flush::Difference => a != b,
            }
    }

    /// Whether some element of a block is a flush (OR-reduced, no early exit).
    #[inline(always)]
    pub(super) fn any(self, z: &[f64], a: &[f64], b: &[f64]) -> bool {
        if self == Flush::Never {
            return false;
        }
        let b = if b.len() == z.len() { b } else { a };
        z.iter().zip(a).zip(b).fold(0u64, |acc, ((&z, &a), &b)| {
            acc | u64::from(self.flushed(z, a, b))
        }) != 0
    }
}

/// The range check of one node, defined once for both evaluators.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Check {
    /// Nothing to check.
    None,
    /// The float result saturates when its magnitude reaches `max`, and is flushed when
    /// `flush` says so (both soft: they matter only when they reach an accumulator term).
    FloatMax { max: f64, flush: Flush },
    /// `pg_conv_ltof` input (a log pattern): non-zero with an integer part `e` at or above
    /// `limit = min(NFIX - 1, 64 - NMAN)`: a magnitude of `2^(NFIX-1)` or more, or a seed
    /// `1.m 2^NMAN` whose shift by `e` leaves the unit's 64-bit register.
    /// In one compare: `x & mask >= at`, `mask` the non-zero flag and the integer field,
    /// `at` the flag with `limit` in the field (never, if `limit` exceeds the field).
    LtoF { mask: u64, at: u64 },
    /// A float-to-fix input: the rounded value `r` is clipped when `r >= hi` or `r <= -hi`
    /// (`sym`, sign-magnitude) or `r < -hi` (two's complement); `hi = 2^(NFIX-1)`.
    ToFix { hi: f64, sym: bool, trunc: bool },
}

impl Check {
    /// The node whose values the check reads: the node itself or its first input.
    pub(super) fn on_input(&self) -> bool {
        matches!(self, Check::LtoF { .. } | Check::ToFix { .. })
    }

    /// The predicate on a pattern (fix/log nodes).
    #[inline(always)]
    pub(super) fn hit_u(&self, x: u64) -> bool {
        match *self {
            Check::LtoF { mask, at } => x & mask >= at,
            _ => false,
        }
    }

    /// The predicate on a float value.
    #[inline(always)]
    pub(super) fn hit_f(&self, x: f64) -> bool {
        match *self {
            Check::FloatMax { max, .. } => x.abs() >= max,
            Check::ToFix { hi, sym, trunc } => {
                let r = if trunc {
                    x.trunc()
                } else {
                    x.round_ties_even()
                };
                r >= hi || r < -hi || (sym && r == -hi)
            }
            _ => false,
        }
    }

    /// The predicate over a block (OR-reduced, no early exit so that it vectorises).
    #[cfg(test)]
    pub(super) fn any_u(&self, xs: &[u64]) -> bool {
        crate::simd::dispatch!(self.any_u_in(xs))
    }

    /// [`Check::any_u`] for a caller that dispatches (inlined into its frame).
    #[inline(always)]
    pub(super) fn any_u_in(&self, xs: &[u64]) -> bool {
        match *self {
            Check::LtoF { mask, at } => or_ge_u(xs, mask, at) != 0,
            _ => false,
        }
    }

    /// Whether the predicate may hold somewhere in a block of float values: exactly for
    /// [`Check::FloatMax`], a superset for [`Check::ToFix`] (`|x| >= hi - 1`, no
    /// rounding: a value that rounds to `hi` or beyond is at least `hi - 1/2`). Integer
    /// OR-reductions of compares, no early exit, so that they vectorise.
    #[cfg(test)]
    pub(super) fn any_f(&self, xs: &[f64]) -> bool {
        crate::simd::dispatch512!(self.any_f_in(xs))
    }

    /// [`Check::any_f`] for a caller that dispatches (inlined into its frame).
    #[inline(always)]
    pub(super) fn any_f_in(&self, xs: &[f64]) -> bool {
        let thr = match *self {
            Check::FloatMax { max, .. } => max,
            Check::ToFix { hi, .. } => hi - 1.0,
            _ => return false,
        };
        or_ge_f(xs, thr) != 0
    }

    fn hit(&self, v: Val) -> bool {
        match v {
            Val::U(x) => self.hit_u(x),
            Val::F(x) => self.hit_f(x),
        }
    }

    /// The flush rule of the check ([`Flush::Never`] for checks on non-float nodes).
    pub(super) fn flush(&self) -> Flush {
        match *self {
            Check::FloatMax { flush, .. } => flush,
            _ => Flush::Never,
        }
    }

    fn kind(&self) -> RangeKind {
        match self {
            Check::LtoF { .. } => RangeKind::FixConversionOverflow,
            Check::ToFix { .. } => RangeKind::ConversionSaturation,
            _ => RangeKind::FloatSaturation,
        }
    }
}

/// `OR (x & m >= t)` over `xs`, as an integer (vectorisable).
#[inline(always)]
fn or_ge_u(xs: &[u64], m: u64, t: u64) -> u64 {
    xs.iter().fold(0, |a, &x| a | u64::from(x & m >= t))
}

/// `OR (|x| >= t)` over `xs`, as an integer (vectorisable).
#[inline(always)]
fn or_ge_f(xs: &[f64], t: f64) -> u64 {
    xs.iter().fold(0, |a, &x| a | u64::from(x.abs() >= t))
}

fn to_fix_check(nfix: u32, sym: bool, round: crate::format::Round) -> Check {
    Check::ToFix {
        hi: 2f64.powi(nfix.clamp(2, 64) as i32 - 1),
        sym,
        trunc: round == crate::format::Round::Truncate,
    }
}

/// The check of every unit.
pub(super) fn checks(units: &[Unit]) -> Vec<Check> {
    units
        .iter()
        .map(|u| match u {
            Unit::FBin(p) => Check::FloatMax {
                max: p.format.max_value(),
                flush: match p.op {
                    BinaryOp::Mult => Flush::Product,
                    BinaryOp::Div => Flush::First,
                    BinaryOp::Add => Flush::Sum,
                    BinaryOp::Sub => Flush::Difference,
                    // |x| + |y| underflows only when both are tiny: not checked.
                    BinaryOp::UnsignedAdd => Flush::Never,
                },
            },
            // Results that cannot reach `max` from inputs below it are not scanned (a
            // saturated input still taints them): roots, magnitudes, negations, scalings
            // down, and fixed-point values far inside the float range.
            Unit::FUn(p)
                if matches!(
                    p.op,
                    UnaryOp::Sqrt | UnaryOp::Abs | UnaryOp::Negate | UnaryOp::ExpAdd(..=0)
                ) =>
            {
                Check::None
            }
            Unit::FixToFloat(p) if 2f64.powi(p.fix.bits() as i32 - 1) < p.format.max_value() => {
                Check::None
            }
            Unit::FUn(p) => Check::FloatMax {
                max: p.format.max_value(),
                flush: match p.op {
                    UnaryOp::Square | UnaryOp::Recipro => Flush::First,
                    _ => Flush::Never,
                },
            },
            Unit::FixToFloat(p) => Check::FloatMax {
                max: p.format.max_value(),
                flush: Flush::Never,
            },
            Unit::LogToFloat(p) => Check::FloatMax {
                max: p.format.max_value(),
                flush: Flush::Never,
            },
            Unit::FAccum(p) => Check::FloatMax {
                max: p.acc.max_value(),
                flush: Flush::Never,
            },
            Unit::LtoF(p) => {
                let log = p.log();
                let emask = crate::prim::log::mask(log.int_bits());
                let limit = u64::from((p.nfix() - 1).min(64 - log.frac()));
                let nz = 1u64 << (log.bits() - 2);
                Check::LtoF {
                    mask: nz | (emask << log.frac()),
                    at: if limit > emask {
                        u64::MAX
                    } else {
                        nz | (limit << log.frac())
                    },
                }
            }
            Unit::FloatToFix(p) => to_fix_check(p.fix.bits(), false, p.round),
            Unit::FFixAccum(p) => to_fix_check(p.nfix, true, p.round),
            _ => Check::None,
        })
        .collect()
}

/// The node whose values the check of node `id` reads: its first input for the checks
/// on inputs, else the node itself.
pub(super) fn target(em: &Emulator, id: usize) -> usize {
    if em.checks[id].on_input() {
        em.pipeline.nodes[id].inputs.first().copied().unwrap_or(id)
    } else {
        id
    }
}

/// A clean (untainted) node.
pub(super) const CLEAN: u32 = u32::MAX;

/// The exact check of one pair, the same in both evaluators: `value(id)` gives every
/// node's value for the pair, `taint` is scratch of one entry per node. Returns the first
/// event (node, kind).
///
/// Hard events (a conversion that wraps or clips) are reported where they happen. A
/// saturated float is *soft*: it taints what depends on it, and is an event only when a
/// tainted, non-zero term reaches an accumulator (for `pg_float_fixaccum`: non-zero after
/// its conversion to an integer). A product with a clean exact zero, or a
/// mask with a clean zero flag, is clean: so a coincident pair with `eps = 0`, whose
/// `1/r^3` saturates but whose force term is `max * 0 = 0`, is correct and no event, as
/// is a kernel evaluated at a saturated `q^2`, which is 0 (beyond the support).
pub(super) fn pair_event(
    em: &Emulator,
    value: impl Fn(usize) -> Val,
    taint: &mut [u32],
) -> Option<(usize, RangeKind)> {
    let nodes = &em.pipeline.nodes;
    for (id, node) in nodes.iter().enumerate() {
        let check = &em.checks[id];
        let u = &em.units[id];
        let ins = &node.inputs;
        let mut t = ins
            .iter()
            .map(|&x| taint[x])
            .find(|&t| t != CLEAN)
            .unwrap_or(CLEAN);
        if t != CLEAN {
            let clean_zero =
                |x: usize| taint[x] == CLEAN && matches!(value(x), Val::F(v) if v == 0.0);
            // A non-zero sum with a flushed operand: the other operand dominated it, and the
            // flush moved the result by less than the format's smallest magnitude.
            match u {
                Unit::FBin(p)
                    if matches!(p.op, BinaryOp::Add | BinaryOp::Sub | BinaryOp::UnsignedAdd)
                        && is_flush(&value, t)
                        && value(id).f() != 0.0 =>
                {
                    t = CLEAN
                }
                Unit::FBin(p)
                    if p.op == crate::prim::float::BinaryOp::Mult
                        && ins.iter().any(|&x| clean_zero(x)) =>
                {
                    t = CLEAN
                }
                Unit::FMask { .. }
                    if ins
                        .get(1)
                        .is_some_and(|&f| taint[f] == CLEAN && value(f).u() & 1 == 0) =>
                {
                    t = CLEAN
                }
                _ => {}
            }
        }
        if u.is_accumulator() {
            let Some(&x) = ins.first() else { continue };
            let v = value(x);
            if matches!(u, Unit::FFixAccum(_)) && check.hit(v) {
                return Some((id, check.kind()));
            }
            let nonzero = match (u, v) {
                (Unit::FixAccum(p), Val::U(w)) => w & crate::prim::log::mask(p.nfor() - 1) != 0,
                (Unit::FFixAccum(p), Val::F(f)) => ffix_term(p, f) != 0,
                (_, Val::F(f)) => f != 0.0,
                (_, Val::U(w)) => w != 0,
            };
            if t != CLEAN && is_flush(&value, t) {
                return Some((t as usize, RangeKind::FloatFlush));
            }
            if t != CLEAN && nonzero {
                return Some((t as usize, RangeKind::FloatSaturation));
            }
            continue;
        }
        if check.on_input() {
            if let Some(&x) = ins.first()
                && check.hit(value(x))
            {
                return Some((id, check.kind()));
            }
        } else if t == CLEAN && *check != Check::None && check.hit(value(id)) {
            t = id as u32;
        } else if t == CLEAN && check.flush() != Flush::Never {
            let a = ins.first().map_or(0.0, |&x| value(x).f());
            let b = ins.get(1).map_or(a, |&x| value(x).f());
            if check.flush().flushed(value(id).f(), a, b) {
                t = id as u32;
            }
        }
        taint[id] = t;
    }
    None
}

/// Whether taint `t` (a node) is a flush: the node's value is zero (a saturated node's
/// is `max`).
fn is_flush(value: &impl Fn(usize) -> Val, t: u32) -> bool {
    matches!(value(t as usize), Val::F(v) if v == 0.0)
}

/// The exact signed term a fixed-point accumulator adds for input `x`.
#[inline(always)]
pub(super) fn fix_term(p: &PgFixAccum, x: u64) -> i128 {
    let m = (x & crate::prim::log::mask(p.nfor() - 1)) as i128;
    if (x >> (p.nfor() - 1)) & 1 == 1 {
        -m
    } else {
        m
    }
}

/// The exact sum of the terms of a block (the shadow of the wrapping sum): `i64` sums
/// over chunks of `2^(64 - NFOR)` terms (each below `2^(NFOR-1)` in magnitude, so a chunk's
/// sum cannot leave `i64`), vectorisable, added up in `i128`.
pub(super) fn fix_sum(p: &PgFixAccum, xs: &[u64]) -> i128 {
    let nfor = p.nfor();
    let (fmask, shift) = (crate::prim::log::mask(nfor - 1), nfor - 1);
    let chunk = 1usize << (64 - nfor).min(16);
    crate::simd::dispatch!(fix_chunks(xs, chunk, fmask, shift))
}

#[inline(always)]
fn fix_chunks(xs: &[u64], chunk: usize, fmask: u64, shift: u32) -> i128 {
    xs.chunks(chunk)
        .map(|c| {
            let s = c.iter().fold(0i64, |a, &v| {
                let neg = ((v >> shift) & 1).wrapping_neg();
                a.wrapping_add(((v & fmask) ^ neg).wrapping_sub(neg) as i64)
            });
            i128::from(s)
        })
        .sum()
}

/// The exact (clipped) term `pg_float_fixaccum` adds for the value `x`.
#[inline(always)]
pub(super) fn ffix_term(p: &FloatFixAccum, x: f64) -> i128 {
    let lim = ((1u64 << (p.nfix.clamp(2, 64) - 1)) - 1) as i64;
    let r = if p.round == crate::format::Round::Truncate {
        x.trunc()
    } else {
        x.round_ties_even()
    };
    i128::from((r as i64).clamp(-lim, lim))
}

/// `sum |x|` over a block, in eight interleaved partial sums (vectorisable): with the
/// number of terms, an upper bound of the magnitude of `pg_float_fixaccum`'s exact sum
/// (each term is `|round(x)| <= |x| + 1/2`, clipped).
pub(super) fn abs_sum(xs: &[f64]) -> f64 {
    crate::simd::dispatch512!(abs_sum_loop(xs))
}

#[inline(always)]
fn abs_sum_loop(xs: &[f64]) -> f64 {
    let mut acc = [0.0f64; 8];
    let mut it = xs.chunks_exact(8);
    for c in &mut it {
        for (a, &x) in acc.iter_mut().zip(c) {
            *a += x.abs();
        }
    }
    let rest: f64 = it.remainder().iter().map(|x| x.abs()).sum();
    acc.iter().sum::<f64>() + rest
}

/// Whether `pg_float_fixaccum`'s sum may have left its range, given `bound`, the sum of
/// [`abs_sum`] over all its inputs, and `terms`, their number: `bound + terms` (the
/// rounding's half units, generously) reaches `2^(NACC-1)` less a relative margin far
/// above the binary64 sum's rounding error. Where it does, the exact sum must be found
/// (the fast evaluator asks the reference); where it does not, the sum cannot overflow.
pub(super) fn ffix_may_overflow(p: &FloatFixAccum, bound: f64, terms: usize) -> bool {
    let half = 2f64.powi(p.acc.bits() as i32 - 1);
    bound + terms as f64 >= half * (1.0 - 2f64.powi(-30))
}

/// The end-of-sum check of accumulator `id`: `shadow` is the exact sum of its terms (fixed
/// point), `acc` its final value (float accumulators).
pub(super) fn end_event(em: &Emulator, id: usize, shadow: i128, acc: Val) -> Option<RangeKind> {
    let bits = match &em.units[id] {
        Unit::FixAccum(p) => p.nacc(),
        Unit::FFixAccum(p) => p.acc.bits(),
        Unit::FAccum(_) => {
            return em.checks[id].hit(acc).then_some(RangeKind::FloatSaturation);
        }
        _ => return None,
    };
    let half = 1i128 << (bits - 1);
    (shadow >= half || shadow < -half).then_some(RangeKind::AccumulatorOverflow)
}

/// What to do about an event, in words.
pub(super) fn advice(em: &Emulator, e: &RangeEvent) -> String {
    let params: Vec<String> = em.pipeline.interface.param_values().into_keys().collect();
    let scales = if params.is_empty() {
        "the pipeline's scales".to_string()
    } else {
        format!("the scale parameters ({})", params.join(", "))
    };
    let node = em.pipeline.nodes.get(e.node);
    match e.kind {
        RangeKind::FixConversionOverflow | RangeKind::ConversionSaturation => format!(
            "one pair's term is beyond the conversion's range: the pair is too close (or too \
             heavy) for the scaling; soften it (eps > 0) or change {scales} so that the terms \
             are smaller"
        ),
        RangeKind::AccumulatorOverflow => format!(
            "the sum over the j-particles is beyond the accumulator's range: too many close \
             or heavy j-particles at this scaling; change {scales} so that the terms are \
             smaller, or split the j-particles over runs and add the results"
        ),
        RangeKind::FloatFlush => {
            let min = match node.map(|n| n.format) {
                Some(Format::Float(f)) => format!(" ({:.3e})", f.min_positive()),
                _ => String::new(),
            };
            format!(
                "a result depends on a value flushed to zero below the format's smallest \
                 magnitude{min}: the inputs are too small or too large for the format (order \
                 the pipeline's products so that each follows a physical size, or change \
                 {scales} so that the values are nearer 1)"
            )
        }
        RangeKind::FloatSaturation => {
            let max = match node.map(|n| n.format) {
                Some(Format::Float(f)) => format!(" ({:.3e})", f.max_value()),
                _ => String::new(),
            };
            format!(
                "a result depends on the saturated value{max}: a divisor is zero or an input \
                 is extreme (a smoothing length h must be > 0; separations and masses must \
                 stay far inside the format)"
            )
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::format::{Fix, Float, Round};
    use crate::prim::float::FloatToFix;
    use crate::prim::log::PgConvLtoF;

    /// The `pg_conv_ltof` predicate fires exactly when the unit's result differs from the
    /// exact magnitude (its shift without losing bits): every pattern of `log(17, 8)` at
    /// three widths (the g5 width 57, a narrow 20 and the widest 64, where the 64-bit
    /// shift register, not the field, loses the bits).
    #[test]
    fn ltof_check_is_exact() {
        for nfix in [57, 20, 64] {
            let p = PgConvLtoF::new(17, 8, nfix, 1).unwrap();
            let units = [Unit::LtoF(p.clone())];
            let check = checks(&units)[0];
            let (nman, emask) = (8u32, mask(7));
            let mut hits = 0;
            for x in 0..1u64 << 17 {
                let nonzero = (x >> 15) & 1 == 1;
                let e = (x >> nman) & emask;
                // The table entry `1 << NMAN | T(m)`: the unit's magnitude at exponent NMAN.
                let seed = p.eval_ref((1 << 15) | (u64::from(nman) << nman) | (x & mask(nman)));
                let seed = u128::from(seed & mask(nfix - 1));
                // Exponents up to 127 (the 7-bit field): u128 holds the 9-bit seed
                // shifted by up to 100; beyond, the magnitude is 2^100 or more anyway.
                let exact = if nonzero {
                    (seed << e.min(100)) >> nman
                } else {
                    0
                };
                let wrong = u128::from(p.eval_ref(x) & mask(nfix - 1)) != exact;
                assert_eq!(check.hit_u(x), wrong, "nfix {nfix} pattern {x:#x}");
                assert_eq!(check.any_u(&[0, x, 0]), wrong);
                hits += usize::from(wrong);
            }
            assert!(hits > 0 && hits < 1 << 16, "nfix {nfix}: {hits}");
        }
    }

    fn mask(n: u32) -> u64 {
        crate::prim::log::mask(n)
    }

    /// The float-to-fix predicates fire exactly when the unit clips: `pg_conv_floattofix`
    /// (two's complement) and `pg_float_fixaccum`'s conversion (sign-magnitude), both
    /// rounding modes, on values around the limits and spread over the range.
    #[test]
    fn to_fix_checks_are_exact() {
        let f = Float::new(8, 23).unwrap();
        let mut vals = vec![0.0, 0.4, -0.6, 1.5, -2.5, 1e30, -1e30];
        for n in [8, 57, 64] {
            let h = 2f64.powi(n - 1);
            for d in [-1.5, -1.0, -0.5, 0.0, 0.5, 1.0] {
                let ulp = (h * 2f64.powi(-23)).max(1.0);
                vals.extend([h + d * ulp, -h - d * ulp, h - 0.5 + d, -h + 0.5 - d]);
            }
        }
        let vals: Vec<f64> = vals
            .into_iter()
            .map(|v| f.pattern_to_value(f.value_to_pattern(v)))
            .collect();
        for round in [Round::Truncate, Round::NearestEven] {
            let rm = if round == Round::Truncate { 0 } else { 6 };
            for nfix in [8u32, 57, 64] {
                let tf = FloatToFix::from_pgdl(33, 23, nfix, 1, Some(rm)).unwrap();
                let fa = FloatFixAccum::from_pgdl(33, 23, nfix, 64, 2, Some(rm)).unwrap();
                assert_eq!(tf.round, round);
                let units = [Unit::FloatToFix(tf), Unit::FFixAccum(fa)];
                let c = checks(&units);
                let fix = Fix::new(nfix).unwrap();
                for &v in &vals {
                    let r = if round == Round::Truncate {
                        v.trunc()
                    } else {
                        v.round_ties_even()
                    };
                    let got = i128::from(fix.decode(tf.eval_ref(f.value_to_pattern(v))));
                    assert_eq!(
                        c[0].hit_f(v),
                        got != r as i128,
                        "floattofix {nfix} {round:?} {v:e}"
                    );
                    let lim = 2f64.powi(nfix as i32 - 1);
                    assert_eq!(
                        c[1].hit_f(v),
                        r.abs() >= lim,
                        "fixaccum {nfix} {round:?} {v:e}"
                    );
                    // The term equals the unit's own step from zero.
                    let step = fa.eval_ref(0, &[f.value_to_pattern(v)]) as i64 as i128;
                    assert_eq!(
                        ffix_term(&fa, v),
                        step,
                        "fixaccum term {nfix} {round:?} {v:e}"
                    );
                }
            }
        }
    }

    /// The fixed-point shadow term is the accumulator's own step: `eval_ref(x, s)` is
    /// `s + fix_term(x)` modulo `2^NACC`, for sign-magnitude inputs over the field.
    #[test]
    fn fix_term_is_the_accumulator_step() {
        let p = PgFixAccum::new(57, 64, 1).unwrap();
        let mut x = 0x9e37_79b9_7f4a_7c15u64;
        for _ in 0..20000 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let (w, s) = (x & mask(57), x.rotate_left(17));
            let want = p.eval_ref(w, s);
            assert_eq!((s as i128 + fix_term(&p, w)) as u64, want);
        }
        assert_eq!(fix_sum(&p, &[5, (1 << 56) | 3, 1 << 56]), 2);
    }

    /// The float-saturation check fires at the format's largest magnitude, not below.
    #[test]
    fn float_max_check() {
        let f = Float::new(8, 16).unwrap();
        let max = f.max_value();
        let c = Check::FloatMax {
            max,
            flush: Flush::Product,
        };
        let below = f.pattern_to_value(f.value_to_pattern(max) - 1);
        assert!(c.hit_f(max) && c.hit_f(-max) && !c.hit_f(below) && !c.hit_f(0.0));
        assert!(c.any_f(&[0.0, -max, 1.0]) && !c.any_f(&[below, -below, 0.0]));
    }
}
