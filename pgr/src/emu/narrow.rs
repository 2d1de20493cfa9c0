//! The narrow fast evaluator: integer pipelines (fixed point and logarithms, such as the
//! GRAPE-5 and LNS gravity pipelines) on 32-bit lanes.
//!
//! A pipeline qualifies when every node evaluated per j block is an input, a fixed-point
//! or log primitive of at most 32 bits, a `pg_conv_ltof` (32-bit log in, fixed point of up
//! to 64 bits out), or a fixed-point accumulator ([`Narrow::new`] says `None` otherwise,
//! and the general evaluator runs). Its block values then live in `u32` buffers (16 lanes
//! of an AVX-512 vector instead of 8), the `ltof` outputs in `u64` buffers, and every table
//! lookup is a load on a 32-bit index below `2^31` from a table sliced to its exact
//! power-of-two length, which the compiler turns into a 16-lane vector gather inside the
//! single pass of the unit (on the benchmark machine, a Xeon with AVX-512, that beats the
//! wide evaluator's split passes with scalar loads; `gravity_g5` went from 64 to about 180
//! million interactions per second on one thread, range checks included).
//!
//! Each unit's loop (`eval_narrow` of its primitive) runs through
//! [`crate::simd::slices1`] / [`crate::simd::slices2`]: compiled for the instruction set,
//! in a function whose parameters are the slices, so that the compiler knows the output
//! overlaps nothing else (without that a loop with table loads stays scalar). On the AVX2
//! level the compiler still leaves the table-driven loops scalar (it costs `vpgatherdd`
//! high there): the log adders, `pg_conv_ftol` and the fused ltof + accumulator run the
//! explicit 8-lane gather kernels of `emu/narrow_avx2.rs` instead (a `perf` profile of
//! `gravity_g5` on an AMD EPYC showed the scalar adder and ltof + accumulator loops as the
//! largest part of its time). A
//! `pg_conv_ltof` read only by a `pg_fix_accum` is fused into it ([`Op::LtoFAcc`]): the
//! conversions are summed as they are made, never stored.
//!
//! Layout: per-thread `u32` and `u64` buffers of `block` elements, shared by liveness (a
//! node's output takes the buffer of a node no later op reads, never one of its inputs),
//! so that few are live and blocks stay in the L1 cache; j inputs are read in place from
//! their columns (converted to `u32` once per run); i-only nodes and constants are
//! evaluated by the reference once per i-particle and broadcast into buffers of their own.
//! After each op, the op's output buffer holds the node's values over the block.
//!
//! Range checks (`guard`): a qualifying pipeline has only those of the ltof inputs (any
//! other check sends the pipeline to the general evaluator). They are made on the input
//! block before the conversion (inside the fused loop, a scalar search only when one
//! fired), giving the first (j, node) as the reference's pair-by-pair walk does; every
//! accumulator keeps an exact `i128` shadow, from the block's wrapping sum when its
//! largest term times its length is below 2^63, else term by term.
//!
//! Bit-exactness: each `eval_narrow` is the primitive's datapath on 32-bit words (the
//! transformations are argued at each one); the tests below compare every kernel with
//! `eval_ref` on every instruction-set level, exhaustively where the inputs have up to 20
//! bits (pairs up to 10) and on edge and random values beyond, and the pipeline tests
//! (`tests/emu_exact.rs`, `tests/simd_levels.rs`) the whole evaluator with the reference
//! interpreter.

use super::bind::Unit;
use super::guard::{self, RangeEvent, Val};
use super::poly::PolyTable;
use super::{DeviceWords, Emulator};
use crate::format::Format;
use crate::prim::fix::{PgFixAddSub, PgFixMult};
use crate::prim::log::{
    PgConvFtoL, PgConvLtoF, PgLogExpAdd, PgLogMulDiv, PgLogShift, PgLogUnsignedAdd,
    PgLogUnsignedAddItp,
};
use crate::simd::{Kernel1, Kernel2, slices1, slices2};

/// The narrow loops as [`crate::simd`] kernels.
macro_rules! kernels {
    (2: $($t:ty),*; 1: $($u:ty => $o:ty),*) => {
        $(impl Kernel2<u32, u32, u32> for $t {
            #[inline(always)]
            fn run(&self, x: &[u32], y: &[u32], z: &mut [u32]) {
                self.eval_narrow(x, y, z)
            }
        })*
        $(impl Kernel1<u32, $o> for $u {
            #[inline(always)]
            fn run(&self, x: &[u32], z: &mut [$o]) {
                self.eval_narrow(x, z)
            }
        })*
    };
}
kernels!(
    2: PgFixAddSub, PgFixMult, PgLogMulDiv, PgLogUnsignedAdd, PgLogUnsignedAddItp;
    1: PgLogShift => u32, PgLogExpAdd => u32, PgConvFtoL => u32, PgConvLtoF => u64
);

/// Where a node's values of the current block are.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Slot {
    /// Not needed per block.
    None,
    /// Buffer `k` of the 32-bit arena.
    W(usize),
    /// Buffer `k` of the 64-bit arena.
    D(usize),
    /// j-input column `k`, read in place.
    Col(usize),
}

/// One per-block step.
#[derive(Clone, Copy, Debug)]
enum Op {
    /// A two-input 32-bit unit (node `id`): inputs `a`, `b`, output buffer `z` (32-bit).
    Bin {
        id: usize,
        a: Slot,
        b: Slot,
        z: usize,
    },
    /// A one-input 32-bit unit.
    Un { id: usize, a: Slot, z: usize },
    /// `pg_conv_ltof`: 32-bit input, output buffer `z` of the 64-bit arena.
    Wide { id: usize, a: Slot, z: usize },
    /// A fixed-point accumulator: input `a`, running sum `acc`.
    Acc { id: usize, a: Slot, acc: usize },
    /// A `pg_conv_ltof` (node `ltof`, input `a`) whose only reader is the fixed-point
    /// accumulator `id` (running sum `acc`), fused: the conversions are not stored.
    LtoFAcc {
        ltof: usize,
        id: usize,
        a: Slot,
        acc: usize,
    },
}

/// The plan of a qualifying pipeline.
pub(super) struct Narrow {
    ops: Vec<Op>,
    /// i-only nodes and constants evaluated per i-particle (topological order), with the
    /// 32-bit buffer of those that a per-block node reads.
    per_i: Vec<(usize, Option<usize>)>,
    /// j-input columns as `u32`.
    cols: Vec<Vec<u32>>,
    /// Buffers in the 32-bit and 64-bit arenas.
    nw: usize,
    nd: usize,
    /// Accumulator node of every running sum.
    acc_ids: Vec<usize>,
}

/// Width of a non-float format.
fn int_width(f: &Format) -> Option<u32> {
    match f {
        Format::Fix(x) => Some(x.bits()),
        Format::Log(l) => Some(l.bits()),
        Format::Float(_) => None,
    }
}

impl Narrow {
    /// The plan, or `None` when the pipeline does not qualify (see the module docs).
    pub(super) fn new(em: &Emulator, j: &DeviceWords) -> Option<Narrow> {
        let nodes = &em.pipeline.nodes;
        let mut dep_j = vec![false; nodes.len()];
        let mut slot = vec![Slot::None; nodes.len()];
        let mut per_i = Vec::new();
        let mut cols: Vec<Vec<u32>> = Vec::new();
        let mut ops = Vec::new();
        let mut acc_ids = Vec::new();
        let (mut nw, mut nd) = (0usize, 0usize);
        // Which nodes some per-block node reads (filled below as they are met: inputs come
        // before their consumers).
        for (id, node) in nodes.iter().enumerate() {
            let u = &em.units[id];
            let is_acc = u.is_accumulator();
            dep_j[id] = match u {
                Unit::InputJ(_) => true,
                Unit::InputI(_) | Unit::Const(_) => false,
                _ if is_acc => true,
                _ => node.inputs.iter().any(|&x| dep_j[x]),
            };
            // No node may read an accumulator (its running value is not in a buffer).
            if node.inputs.iter().any(|&x| em.units[x].is_accumulator()) {
                return None;
            }
            // The range checks handled here: those of ltof inputs (`blocks`), per block.
            let check_ok = match (&em.checks[id], u) {
                (guard::Check::None, _) => true,
                (guard::Check::LtoF { .. }, Unit::LtoF(_)) => dep_j[id],
                _ => false,
            };
            if !check_ok {
                return None;
            }
            if !dep_j[id] {
                per_i.push((id, None));
                continue;
            }
            // The per-block node's inputs: i-only ones get a 32-bit buffer.
            for &x in &node.inputs {
                if slot[x] == Slot::None && !dep_j[x] {
                    if int_width(&nodes[x].format)? > 32 {
                        return None;
                    }
                    slot[x] = Slot::W(nw);
                    let e = per_i.iter_mut().find(|(p, _)| *p == x)?;
                    e.1 = Some(nw);
                    nw += 1;
                }
            }
            let a = node.inputs.first().map_or(Slot::None, |&x| slot[x]);
            let b = node.inputs.get(1).map_or(Slot::None, |&x| slot[x]);
            let narrow_in = |s: Slot| matches!(s, Slot::W(_) | Slot::Col(_));
            let w32 = int_width(&node.format)? <= 32;
            let mut next_w = || {
                nw += 1;
                nw - 1
            };
            match u {
                Unit::InputJ(k) => {
                    if !w32 {
                        return None;
                    }
                    slot[id] = Slot::Col(cols.len());
                    cols.push(
                        (0..j.n)
                            .map(|p| j.words[p * j.per_particle + k] as u32)
                            .collect(),
                    );
                }
                Unit::FixAddSub(p) if p.narrow_ok() && w32 => {
                    let z = next_w();
                    ops.push(Op::Bin { id, a, b, z });
                    slot[id] = Slot::W(z);
                }
                Unit::FixMult(p) if p.narrow_ok() && w32 => {
                    let z = next_w();
                    ops.push(Op::Bin { id, a, b, z });
                    slot[id] = Slot::W(z);
                }
                Unit::LogMulDiv(p) if p.narrow_ok() && w32 => {
                    let z = next_w();
                    ops.push(Op::Bin { id, a, b, z });
                    slot[id] = Slot::W(z);
                }
                Unit::LogAdd(p) if p.narrow_ok() && w32 => {
                    let z = next_w();
                    ops.push(Op::Bin { id, a, b, z });
                    slot[id] = Slot::W(z);
                }
                Unit::LogAddItp(p) if p.narrow_ok() && w32 => {
                    let z = next_w();
                    ops.push(Op::Bin { id, a, b, z });
                    slot[id] = Slot::W(z);
                }
                Unit::LogShift(p) if p.narrow_ok() && w32 => {
                    let z = next_w();
                    ops.push(Op::Un { id, a, z });
                    slot[id] = Slot::W(z);
                }
                Unit::LogExpAdd(p) if p.narrow_ok() && w32 => {
                    let z = next_w();
                    ops.push(Op::Un { id, a, z });
                    slot[id] = Slot::W(z);
                }
                Unit::FtoL(p) if p.narrow_ok() && w32 => {
                    let z = next_w();
                    ops.push(Op::Un { id, a, z });
                    slot[id] = Slot::W(z);
                }
                Unit::LtoF(p) if p.narrow_ok() => {
                    ops.push(Op::Wide { id, a, z: nd });
                    slot[id] = Slot::D(nd);
                    nd += 1;
                }
                Unit::FixAccum(_) => {
                    if a == Slot::None {
                        return None;
                    }
                    ops.push(Op::Acc {
                        id,
                        a,
                        acc: acc_ids.len(),
                    });
                    acc_ids.push(id);
                    continue;
                }
                _ => return None,
            }
            // Every unit above but the accumulator takes 32-bit inputs.
            let ins_ok = match ops.last() {
                Some(Op::Bin { a, b, .. }) => narrow_in(*a) && narrow_in(*b),
                Some(Op::Un { a, .. }) | Some(Op::Wide { a, .. }) => narrow_in(*a),
                _ => true,
            };
            if !ins_ok && !matches!(u, Unit::InputJ(_)) {
                return None;
            }
        }
        // Every accumulator of the results is one of ours.
        if em.acc_nodes.iter().any(|id| !acc_ids.contains(id)) {
            return None;
        }
        fuse_ltof_accum(em, &mut ops);
        let (nw, nd) = share_buffers(&mut ops, &mut per_i, nw, nd);
        Some(Narrow {
            ops,
            per_i,
            cols,
            nw,
            nd,
            acc_ids,
        })
    }
}

/// Fuses every `pg_conv_ltof` whose only reader is a fixed-point accumulator into it
/// ([`Op::LtoFAcc`]).
fn fuse_ltof_accum(em: &Emulator, ops: &mut Vec<Op>) {
    let nodes = &em.pipeline.nodes;
    let readers = |id: usize| nodes.iter().filter(|n| n.inputs.contains(&id)).count();
    let mut t = 0;
    while t < ops.len() {
        if let Op::Acc {
            id,
            a: Slot::D(k),
            acc,
        } = ops[t]
        {
            // The ltof writing the accumulator's input, when the two can be fused.
            let fusable = |(w, o): (usize, &Op)| match *o {
                Op::Wide { id: ltof, a, z } if z == k => match (&em.units[ltof], &em.units[id]) {
                    (Unit::LtoF(l), Unit::FixAccum(f))
                        if l.narrow_accum_ok(f) && readers(ltof) == 1 =>
                    {
                        Some((w, ltof, a))
                    }
                    _ => None,
                },
                _ => None,
            };
            if let Some((w, ltof, a)) = ops[..t].iter().enumerate().find_map(fusable) {
                ops[t] = Op::LtoFAcc { ltof, id, a, acc };
                ops.remove(w);
                continue;
            }
        }
        t += 1;
    }
}

/// The input slots of an op and its output slot.
fn slots(op: &Op) -> ([Slot; 2], Slot) {
    match *op {
        Op::Bin { a, b, z, .. } => ([a, b], Slot::W(z)),
        Op::Un { a, z, .. } => ([a, Slot::None], Slot::W(z)),
        Op::Wide { a, z, .. } => ([a, Slot::None], Slot::D(z)),
        Op::Acc { a, .. } | Op::LtoFAcc { a, .. } => ([a, Slot::None], Slot::None),
    }
}

/// Buffer sharing: the ops come with one buffer per node (`nw` and `nd` of them); give
/// every output the buffer of a node no later op reads (never one of its own inputs), so
/// that few buffers are live and long blocks stay in the L1 cache. The broadcast i-only
/// buffers keep theirs. Returns the buffers now needed in each arena.
fn share_buffers(
    ops: &mut [Op],
    per_i: &mut [(usize, Option<usize>)],
    nw: usize,
    nd: usize,
) -> (usize, usize) {
    // Index 0: the 32-bit arena, 1: the 64-bit one.
    let key = |s: Slot| match s {
        Slot::W(k) => Some((0, k)),
        Slot::D(k) => Some((1, k)),
        _ => None,
    };
    let mut last = [vec![None; nw], vec![None; nd]];
    for (t, op) in ops.iter().enumerate() {
        for s in slots(op).0 {
            if let Some((r, k)) = key(s) {
                last[r][k] = Some(t);
            }
        }
    }
    let mut phys: [Vec<Option<usize>>; 2] = [vec![None; nw], vec![None; nd]];
    let mut count = [0usize; 2];
    let mut free: [Vec<usize>; 2] = [Vec::new(), Vec::new()];
    for e in per_i.iter_mut() {
        if let Some(k) = e.1 {
            phys[0][k] = Some(count[0]);
            e.1 = Some(count[0]);
            count[0] += 1;
        }
    }
    let permanent = phys[0].clone();
    let map = |s: Slot, phys: &[Vec<Option<usize>>; 2]| match s {
        Slot::W(k) => Slot::W(phys[0][k].unwrap_or(usize::MAX)),
        Slot::D(k) => Slot::D(phys[1][k].unwrap_or(usize::MAX)),
        other => other,
    };
    for (t, op) in ops.iter_mut().enumerate() {
        let (ins, out) = slots(op);
        if let Some((r, k)) = key(out) {
            let b = free[r].pop().unwrap_or_else(|| {
                count[r] += 1;
                count[r] - 1
            });
            phys[r][k] = Some(b);
        }
        let (a, b) = (map(ins[0], &phys), map(ins[1], &phys));
        let z = map(out, &phys);
        *op = match (*op, z) {
            (Op::Bin { id, .. }, Slot::W(z)) => Op::Bin { id, a, b, z },
            (Op::Un { id, .. }, Slot::W(z)) => Op::Un { id, a, z },
            (Op::Wide { id, .. }, Slot::D(z)) => Op::Wide { id, a, z },
            (Op::Acc { id, acc, .. }, _) => Op::Acc { id, a, acc },
            (Op::LtoFAcc { ltof, id, acc, .. }, _) => Op::LtoFAcc { ltof, id, a, acc },
            (o, _) => o,
        };
        // Inputs read for the last time, and an output nobody reads, free their buffers
        // (each once, even when both inputs are the same node).
        let mut done: Vec<(usize, usize)> = Vec::new();
        for s in ins.into_iter().chain([out]) {
            if let Some((r, k)) = key(s) {
                let dead = last[r][k].is_none_or(|l| l == t);
                let perm = r == 0 && permanent[k].is_some();
                if dead && !perm && !done.contains(&(r, k)) {
                    if let Some(b) = phys[r][k] {
                        free[r].push(b);
                    }
                    done.push((r, k));
                }
            }
        }
    }
    (count[0], count[1])
}

/// One thread's buffers.
pub(super) struct Ws {
    w: Vec<Vec<u32>>,
    d: Vec<Vec<u64>>,
    acc: Vec<u64>,
    /// Exact sums of the accumulators (`guard`'s overflow shadow).
    shadow: Vec<i128>,
    ival: Vec<u128>,
    /// The fused kernel's sums, in the order of the results.
    sums: Vec<u64>,
    block: usize,
    /// Whether the range checks run (`run_words_checked`).
    checked: bool,
}

impl Ws {
    /// Buffers of `block` elements for `plan`, with the range checks or without.
    pub(super) fn new(plan: &Narrow, em: &Emulator, block: usize, checked: bool) -> Ws {
        Ws {
            w: vec![vec![0; block]; plan.nw],
            d: vec![vec![0; block]; plan.nd],
            acc: vec![0; plan.acc_ids.len()],
            shadow: vec![0; plan.acc_ids.len()],
            ival: vec![0; em.pipeline.nodes.len()],
            sums: Vec::with_capacity(em.acc_nodes.len()),
            block,
            checked,
        }
    }
}

/// The 32-bit values of slot `s` for the block at `j0` of `len` j.
#[inline(always)]
fn src<'a>(s: Slot, w: &'a [Vec<u32>], cols: &'a [Vec<u32>], j0: usize, len: usize) -> &'a [u32] {
    let v = match s {
        Slot::W(k) => w.get(k).and_then(|b| b.get(..len)),
        Slot::Col(k) => cols.get(k).and_then(|c| c.get(j0..j0 + len)),
        Slot::None | Slot::D(_) => None,
    };
    v.unwrap_or(&[])
}

/// The earlier of two (j, node) events.
fn earlier(a: Option<(usize, usize)>, b: Option<(usize, usize)>) -> Option<(usize, usize)> {
    match (a, b) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, b) => a.or(b),
    }
}

/// The first j of `x` (the block from `j0`) where `check` fires, if any: one vectorised
/// OR over the block of the predicate of `Check::hit_u` for an ltof input, written out on
/// 32-bit lanes (test builds compare it with `hit_u` itself), then a scalar search only
/// when it fired.
fn first_hit(check: &guard::Check, x: &[u32], j0: usize) -> Option<usize> {
    let guard::Check::LtoF { mask, at } = *check else {
        return None;
    };
    // A 32-bit log: the mask fits 32 bits, and a threshold beyond them never fires.
    let (Ok(mask), Ok(at)) = (u32::try_from(mask), u32::try_from(at)) else {
        return None;
    };
    let hit = |v: u32| v & mask >= at;
    let any = crate::simd::dispatch!(x.iter().fold(false, |a, &v| a | hit(v)));
    debug_assert_eq!(any, x.iter().any(|&v| check.hit_u(v.into())));
    if !any {
        return None;
    }
    x.iter().position(|&v| hit(v)).map(|k| j0 + k)
}

/// A log adder's narrow loop (`p.eval_narrow`) at the level of `tok`: on AVX2 the
/// gathering kernel of `narrow_avx2` (the compiler leaves this loop scalar there).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn log_add<K: Kernel2<u32, u32, u32>>(
    tok: crate::simd::Tokens,
    p: &K,
    n: u32,
    tin: u32,
    table: &[u32],
    x: &[u32],
    y: &[u32],
    z: &mut [u32],
) {
    #[cfg(target_arch = "x86_64")]
    if let crate::simd::Tokens::Avx2(t) = tok {
        return super::narrow_avx2::log_add(t, n, tin, table, x, y, z, |a, b, c| p.run(a, b, c));
    }
    let _ = (n, tin, table);
    slices2(tok, p, x, y, z)
}

/// A `pg_conv_ftol`'s narrow loop at the level of `tok`: on AVX2 the gathering kernel of
/// `narrow_avx2`.
#[inline(always)]
fn ftol(tok: crate::simd::Tokens, (p, table): (&PgConvFtoL, &[u32]), x: &[u32], z: &mut [u32]) {
    #[cfg(target_arch = "x86_64")]
    if let crate::simd::Tokens::Avx2(t) = tok {
        return super::narrow_avx2::ftol(t, (p, table), x, z);
    }
    let _ = table;
    slices1(tok, p, x, z)
}

/// The fused ltof + accumulator (`l.eval_narrow_accum`) at the level of `tok`: on AVX2
/// the 8-lane kernel of `narrow_avx2` (with `poly`, the polynomial of `l`'s table, if it
/// has one; else gathers).
#[inline(always)]
fn ltof_accum<const CHECK: bool>(
    tok: crate::simd::Tokens,
    (l, table, poly): (&PgConvLtoF, &[u32], Option<&PolyTable>),
    p: &crate::prim::fix::PgFixAccum,
    x: &[u32],
    s: u64,
    check: (u64, u64),
) -> (u64, u64, u64, bool) {
    #[cfg(target_arch = "x86_64")]
    if let crate::simd::Tokens::Avx2(t) = tok {
        return super::narrow_avx2::ltof_accum::<CHECK>(t, (l, table, poly), p, x, s, check);
    }
    let _ = (tok, table, poly);
    crate::simd::dispatch!(l.eval_narrow_accum::<CHECK>(p, x, s, check))
}

/// Every op over every j block of one i-particle; returns the first range event of the
/// pairs (the smallest j, then the first node), as `guard::pair_event` finds it pair by
/// pair in the reference: in a qualifying pipeline the only checks are those of the ltof
/// inputs (`Narrow::new` refuses any other), which are read here before their op.
fn blocks(
    plan: &Narrow,
    em: &Emulator,
    ws: &mut Ws,
    (start, nj): (usize, usize),
    checked: bool,
) -> Option<(usize, usize)> {
    let tok = crate::simd::tokens();
    let blk = ws.block;
    let cols = &plan.cols[..];
    let mut event: Option<(usize, usize)> = None;
    let mut j0 = start;
    while j0 < nj {
        let len = blk.min(nj - j0);
        let mut hit: Option<(usize, usize)> = None;
        for op in &plan.ops {
            match *op {
                Op::Bin { id, a, b, z } => {
                    let Some(buf) = ws.w.get_mut(z) else { continue };
                    let mut out = std::mem::take(buf);
                    let (x, y) = (src(a, &ws.w, cols, j0, len), src(b, &ws.w, cols, j0, len));
                    let o = &mut out[..len];
                    match &em.units[id] {
                        Unit::FixAddSub(p) => slices2(tok, p, x, y, o),
                        Unit::FixMult(p) => slices2(tok, p, x, y, o),
                        Unit::LogMulDiv(p) => slices2(tok, p, x, y, o),
                        Unit::LogAdd(p) => {
                            let (n, tin) = (p.log().bits(), p.table_in_bits());
                            log_add(tok, p, n, tin, em.table(id).unwrap_or(p.table()), x, y, o)
                        }
                        Unit::LogAddItp(p) => {
                            let (n, tin) = (p.log().bits(), p.table_in_bits());
                            log_add(
                                tok,
                                &**p,
                                n,
                                tin,
                                em.table(id).unwrap_or(p.table()),
                                x,
                                y,
                                o,
                            )
                        }
                        _ => {}
                    }
                    ws.w[z] = out;
                }
                Op::Un { id, a, z } => {
                    let Some(buf) = ws.w.get_mut(z) else { continue };
                    let mut out = std::mem::take(buf);
                    let x = src(a, &ws.w, cols, j0, len);
                    let o = &mut out[..len];
                    match &em.units[id] {
                        Unit::LogShift(p) => slices1(tok, p, x, o),
                        Unit::LogExpAdd(p) => slices1(tok, p, x, o),
                        Unit::FtoL(p) => {
                            ftol(tok, (p, em.table(id).unwrap_or(p.narrow_table())), x, o)
                        }
                        _ => {}
                    }
                    ws.w[z] = out;
                }
                Op::Wide { id, a, z } => {
                    let x = src(a, &ws.w, cols, j0, len);
                    if checked && event.is_none() {
                        hit = earlier(hit, first_hit(&em.checks[id], x, j0).map(|j| (j, id)));
                    }
                    if let (Some(out), Unit::LtoF(p)) = (ws.d.get_mut(z), &em.units[id]) {
                        slices1(tok, p, x, &mut out[..len]);
                    }
                }
                Op::LtoFAcc { ltof, id, a, acc } => {
                    if let (Unit::LtoF(l), Unit::FixAccum(p)) = (&em.units[ltof], &em.units[id]) {
                        let x = src(a, &ws.w, cols, j0, len);
                        // The ltof input's range check, made in the same loop.
                        let check = match em.checks[ltof] {
                            guard::Check::LtoF { mask, at } if checked && event.is_none() => {
                                (mask, at)
                            }
                            _ => (0, u64::MAX),
                        };
                        let s = ws.acc[acc];
                        let lp = (l, em.table(ltof).unwrap_or(l.narrow_table()), em.poly(ltof));
                        let (s, sum, mx, any) = if checked {
                            ltof_accum::<true>(tok, lp, p, x, s, check)
                        } else {
                            ltof_accum::<false>(tok, lp, p, x, s, check)
                        };
                        if any && check.1 != u64::MAX {
                            let first = first_hit(&em.checks[ltof], x, j0).map(|j| (j, ltof));
                            hit = earlier(hit, first);
                        }
                        ws.acc[acc] = s;
                        // The block's terms are below 2^63 in total: their wrapping sum
                        // is the exact one; else (only near an overflow) sum them exactly.
                        ws.shadow[acc] += if !checked {
                            0
                        } else if u128::from(mx) * (len as u128) < 1 << 63 {
                            i128::from(sum as i64)
                        } else {
                            x.iter()
                                .map(|&v| guard::fix_term(p, l.eval_ref(v.into())))
                                .sum()
                        };
                    }
                }
                Op::Acc { id, a, acc } => {
                    if let Unit::FixAccum(p) = &em.units[id] {
                        let s = ws.acc[acc];
                        let (s, exact) = match a {
                            Slot::D(k) => {
                                let x = ws.d.get(k).map_or(&[][..], |b| &b[..len]);
                                (
                                    crate::simd::dispatch!(p.eval_narrow(x, s)),
                                    guard::fix_sum(p, x),
                                )
                            }
                            _ => {
                                let x = src(a, &ws.w, cols, j0, len);
                                let exact: i128 =
                                    x.iter().map(|&v| guard::fix_term(p, v.into())).sum();
                                (crate::simd::dispatch!(p.eval_narrow(x, s)), exact)
                            }
                        };
                        ws.acc[acc] = s;
                        ws.shadow[acc] += exact;
                    }
                }
            }
        }
        event = event.or(hit);
        j0 += len;
    }
    event
}

/// The results of i-particle `ip` (device words `iw`) against all `nj` j-particles into
/// `out` (one word per result), and its first range event (as the reference reports it:
/// the first pair's, else the first overflowed accumulator's). With `fused`
/// (`Fused::new`), its kernel runs the full groups of 8 j and the ops below the rest (in a
/// checked run, all of them where the kernel could not rule out an event).
#[allow(clippy::too_many_arguments)]
pub(super) fn one_i(
    plan: &Narrow,
    em: &Emulator,
    ws: &mut Ws,
    iw: &[u128],
    nj: usize,
    out: &mut [u128],
    ip: usize,
    fused: Option<&super::fused::Fused<'_>>,
) -> Option<RangeEvent> {
    let checked = ws.checked;
    let nodes = &em.pipeline.nodes;
    for &(id, _) in &plan.per_i {
        let node = &nodes[id];
        let u = &em.units[id];
        let a = node.inputs.first().map_or(0, |&x| ws.ival[x]);
        let b = node.inputs.get(1).map_or(0, |&x| ws.ival[x]);
        let v = match u {
            Unit::InputI(k) => iw.get(*k).copied().unwrap_or(0),
            Unit::Const(c) => *c,
            _ => u.eval_ref(a, b),
        };
        ws.ival[id] = v;
    }
    ws.acc.fill(0);
    ws.shadow.fill(0);
    let mut start = 0;
    if let Some(f) = fused {
        // The kernel's sums are in the order of the results (`em.acc_nodes`).
        let mut sums = std::mem::take(&mut ws.sums);
        sums.clear();
        sums.resize(em.acc_nodes.len(), 0);
        let (done, clean) = f.run(&ws.ival, &mut sums);
        // In a checked run, only where the kernel found the checks idle on its j: then no
        // pair of them has an event and each sum is exact as a signed 64-bit value (its
        // shadow); else the checked loops below run this i-particle from its first j.
        if clean {
            start = done.min(nj);
            for (r, id) in plan.acc_ids.iter().enumerate() {
                if let Some(p) = em.acc_nodes.iter().position(|a| a == id) {
                    ws.acc[r] = sums[p];
                    if checked {
                        ws.shadow[r] = i128::from(sums[p] as i64);
                    }
                }
            }
        }
        ws.sums = sums;
    }
    // The per-i values broadcast into their block buffers, for the j the loops below run
    // (none where a fused kernel took them all).
    if start < nj {
        for &(id, buf) in &plan.per_i {
            let v = ws.ival[id];
            if let Some(b) = buf.and_then(|k| ws.w.get_mut(k)) {
                b.fill(v as u32);
            }
        }
    }
    let pair = blocks(plan, em, ws, (start, nj), checked);
    let acc_of = |id: &usize| plan.acc_ids.iter().position(|a| a == id);
    for (o, id) in out.iter_mut().zip(&em.acc_nodes) {
        *o = acc_of(id).map_or(0, |r| u128::from(ws.acc[r]));
    }
    if !checked {
        return None;
    }
    if let Some((j, node)) = pair {
        return Some(RangeEvent {
            i: ip,
            j: Some(j),
            node,
            // The only checks a qualifying pipeline has (`Narrow::new`).
            kind: guard::RangeKind::FixConversionOverflow,
        });
    }
    em.acc_nodes.iter().find_map(|id| {
        let r = acc_of(id)?;
        guard::end_event(em, *id, ws.shadow[r], Val::U(ws.acc[r])).map(|kind| RangeEvent {
            i: ip,
            j: None,
            node: *id,
            kind,
        })
    })
}

#[cfg(test)]
mod tests {
    //! Every narrow kernel against its primitive's `eval_ref`, through the dispatch the
    //! evaluator uses, on every instruction-set level, on lengths with vector tails.

    use super::*;
    use crate::emu::poly::{Lookup, force_lookup};
    use crate::prim::fix::{AddSub, PgFixAccum};
    use crate::prim::log::MulDiv;
    use crate::simd::{Level, force, tokens};

    const LEVELS: [Level; 3] = [Level::Portable, Level::Avx2, Level::Avx512];

    /// The ways the AVX2 kernels read their tables (the other levels ignore them).
    const LOOKUPS: [Lookup; 3] = [Lookup::Loads, Lookup::Gather, Lookup::Poly];

    /// A splitmix64 stream.
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> u64 {
            self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            z ^ (z >> 31)
        }
    }

    /// Values of `n` bits: all of them up to 2^20, else the edges of every field
    /// (zero, the top bits, all ones, a single bit) and random ones.
    fn values(n: u32, rng: &mut Rng) -> Vec<u32> {
        let m = if n >= 32 { u32::MAX } else { (1u32 << n) - 1 };
        if n <= 20 {
            return (0..=m).collect();
        }
        let mut v = vec![0, 1, 2, m, m - 1, m >> 1, (m >> 1) + 1, (m >> 2) + 1];
        for b in 0..n {
            v.extend([1u32 << b, (1u32 << b) - 1, m ^ (1u32 << b)]);
        }
        v.extend((0..200_003).map(|_| rng.next() as u32 & m));
        v
    }

    /// Pairs of `n`-bit values: every pair for `n <= 10`, else edge values against each
    /// other and random pairs, with close values (differences around the tables' ends).
    fn pairs(n: u32, rng: &mut Rng) -> (Vec<u32>, Vec<u32>) {
        let m = if n >= 32 { u32::MAX } else { (1u32 << n) - 1 };
        if n <= 10 {
            let all: Vec<u32> = (0..=m).collect();
            let x = all
                .iter()
                .flat_map(|&a| std::iter::repeat_n(a, all.len()))
                .collect();
            let y = all
                .iter()
                .cycle()
                .take(all.len() * all.len())
                .copied()
                .collect();
            return (x, y);
        }
        let top = 3u32 << (n - 2);
        let edges = [
            0,
            1,
            m,
            m >> 1,
            m >> 2,
            (m >> 2) + 1,
            top,
            top | 1,
            m ^ top,
            1 << (n - 1),
        ];
        let (mut x, mut y) = (Vec::new(), Vec::new());
        for &a in &edges {
            for &b in &edges {
                x.push(a);
                y.push(b);
            }
        }
        for _ in 0..300_001 {
            let a = rng.next() as u32 & m;
            let d = (rng.next() as u32) & 0x1fff;
            let b = if rng.next() & 1 == 0 {
                a ^ (rng.next() as u32 & m)
            } else {
                a.wrapping_add(d) & m
            };
            x.push(a);
            y.push(b);
        }
        (x, y)
    }

    fn check2<K: Kernel2<u32, u32, u32>>(
        what: &str,
        k: &K,
        x: &[u32],
        y: &[u32],
        r: impl Fn(u64, u64) -> u64,
    ) {
        let want: Vec<u32> = x
            .iter()
            .zip(y)
            .map(|(&a, &b)| r(a.into(), b.into()) as u32)
            .collect();
        assert!(want.iter().any(|&w| w != 0), "{what}: all zero");
        for l in LEVELS {
            force(Some(l));
            let mut z = vec![0xdead_beef; x.len()];
            slices2(tokens(), k, x, y, &mut z);
            force(None);
            for (e, (&g, &w)) in z.iter().zip(&want).enumerate() {
                assert_eq!(g, w, "{what} at {l:?}: x {:#x} y {:#x}", x[e], y[e]);
            }
        }
    }

    /// A log adder through the evaluator's `log_add` (the AVX2 gathering kernel on that
    /// level) against `eval_ref`, on every level, on the whole input and on a length
    /// with a tail.
    fn check_add<K: Kernel2<u32, u32, u32> + RefAdd>(
        what: &str,
        k: &K,
        tin: u32,
        table: &[u32],
        x: &[u32],
        y: &[u32],
    ) {
        let n = k.width();
        for cut in [0, 3] {
            let (x, y) = (&x[..x.len() - cut], &y[..y.len() - cut]);
            for (l, lk) in LEVELS.into_iter().flat_map(|l| LOOKUPS.map(|k| (l, k))) {
                force(Some(l));
                force_lookup(Some(lk));
                let mut z = vec![0xdead_beef; x.len()];
                log_add(tokens(), k, n, tin, table, x, y, &mut z);
                force(None);
                force_lookup(None);
                for (e, (&g, (&a, &b))) in z.iter().zip(x.iter().zip(y)).enumerate() {
                    let w = k.reference(a.into(), b.into()) as u32;
                    assert_eq!(g, w, "{what} at {l:?} {lk:?}, {e}: x {a:#x} y {b:#x}");
                }
            }
        }
    }

    /// The adders' width and reference, for [`check_add`].
    trait RefAdd {
        fn width(&self) -> u32;
        fn reference(&self, a: u64, b: u64) -> u64;
    }
    impl RefAdd for PgLogUnsignedAdd {
        fn width(&self) -> u32 {
            self.log().bits()
        }
        fn reference(&self, a: u64, b: u64) -> u64 {
            self.eval_ref(a, b)
        }
    }
    impl RefAdd for PgLogUnsignedAddItp {
        fn width(&self) -> u32 {
            self.log().bits()
        }
        fn reference(&self, a: u64, b: u64) -> u64 {
            self.eval_ref(a, b)
        }
    }

    fn check1<V: Copy + PartialEq + std::fmt::Debug + Default, K: Kernel1<u32, V>>(
        what: &str,
        k: &K,
        x: &[u32],
        r: impl Fn(u64) -> V,
    ) {
        let want: Vec<V> = x.iter().map(|&a| r(a.into())).collect();
        assert!(want.iter().any(|&w| w != V::default()), "{what}: all zero");
        for l in LEVELS {
            force(Some(l));
            let mut z = vec![V::default(); x.len()];
            slices1(tokens(), k, x, &mut z);
            force(None);
            for (e, (&g, &w)) in z.iter().zip(&want).enumerate() {
                assert_eq!(g, w, "{what} at {l:?}: x {:#x}", x[e]);
            }
        }
    }

    #[test]
    fn fix_kernels_equal_reference() {
        let mut rng = Rng(11);
        for n in [32, 17, 8] {
            let (x, y) = pairs(n, &mut rng);
            for op in [AddSub::Add, AddSub::Sub] {
                let p = PgFixAddSub::new(op, n, 1).unwrap();
                assert!(p.narrow_ok());
                check2(&format!("addsub {op:?} {n}"), &p, &x, &y, |a, b| {
                    p.eval_ref(a, b)
                });
            }
        }
        for (nx, ny, nz) in [(32, 32, 32), (16, 16, 32), (8, 12, 20), (32, 5, 7)] {
            let mut rng = Rng(u64::from(nx * ny));
            let (x, y) = pairs(32, &mut rng);
            let (mx, my) = ((1u64 << nx) - 1, (1u64 << ny) - 1);
            let (x, y): (Vec<u32>, Vec<u32>) = x
                .iter()
                .zip(&y)
                .map(|(&a, &b)| ((u64::from(a) & mx) as u32, (u64::from(b) & my) as u32))
                .unzip();
            let p = PgFixMult::new(nx, ny, nz, 1).unwrap();
            assert!(p.narrow_ok());
            check2(&format!("mult {nx} {ny} {nz}"), &p, &x, &y, |a, b| {
                p.eval_ref(a, b)
            });
        }
        assert!(!PgFixAddSub::new(AddSub::Add, 33, 1).unwrap().narrow_ok());
    }

    #[test]
    fn log_arith_kernels_equal_reference() {
        let mut rng = Rng(12);
        for n in [17, 10, 32] {
            let (x, y) = pairs(n, &mut rng);
            for op in [MulDiv::Mul, MulDiv::Div, MulDiv::Sdiv] {
                let p = PgLogMulDiv::new(op, n, 1).unwrap();
                assert!(p.narrow_ok());
                check2(&format!("muldiv {op:?} {n}"), &p, &x, &y, |a, b| {
                    p.eval_ref(a, b)
                });
            }
            let xs = values(n, &mut rng);
            for s in [-2, -1, 1, 2] {
                let p = PgLogShift::new(s, n).unwrap();
                assert!(p.narrow_ok());
                check1(&format!("shift {s} {n}"), &p, &xs, |a| p.eval_ref(a) as u32);
            }
        }
        for (nexad, n, m) in [
            (-31, 17, 8),
            (5, 17, 8),
            (-1, 10, 3),
            (-100, 32, 20),
            (3, 32, 23),
        ] {
            let xs = values(n, &mut rng);
            let p = PgLogExpAdd::new(nexad, n, m, 1).unwrap();
            assert!(p.narrow_ok());
            check1(&format!("expadd {nexad} {n} {m}"), &p, &xs, |a| {
                p.eval_ref(a) as u32
            });
        }
    }

    #[test]
    fn log_add_kernels_equal_reference() {
        let mut rng = Rng(13);
        for (n, m) in [(17, 8), (10, 2), (32, 8), (20, 10)] {
            let (x, y) = pairs(n, &mut rng);
            let p = PgLogUnsignedAdd::new(n, m, 1).unwrap();
            assert!(p.narrow_ok());
            check2(&format!("add {n} {m}"), &p, &x, &y, |a, b| p.eval_ref(a, b));
            let (n, tin) = (p.log().bits(), p.table_in_bits());
            check_add(
                &format!("add {n} {m} (evaluator)"),
                &p,
                tin,
                p.table(),
                &x,
                &y,
            );
        }
        for (n, m, cut) in [(17, 8, 6), (17, 8, 3), (32, 8, 6), (10, 3, 2)] {
            let (x, y) = pairs(n, &mut rng);
            let p = PgLogUnsignedAddItp::new(n, m, 1, cut).unwrap();
            assert!(p.narrow_ok());
            check2(&format!("add itp {n} {m} {cut}"), &p, &x, &y, |a, b| {
                p.eval_ref(a, b)
            });
            let tin = p.table_in_bits();
            check_add(
                &format!("add itp {n} {m} {cut} (evaluator)"),
                &p,
                tin,
                p.table(),
                &x,
                &y,
            );
        }
    }

    #[test]
    fn conversion_kernels_equal_reference() {
        let mut rng = Rng(14);
        for (nfix, nlog, nman) in [
            (32, 17, 8),
            (16, 12, 4),
            (20, 20, 12),
            (32, 32, 18),
            (2, 8, 2),
        ] {
            let xs = values(nfix, &mut rng);
            let p = PgConvFtoL::new(nfix, nlog, nman, 1).unwrap();
            assert!(p.narrow_ok());
            // The AVX2 step reads the address off a binary32 conversion up to 17 address
            // bits (`ftol_step_f!`), by shifts beyond (`ftol_step_lz!`, NMAN 18 here).
            #[cfg(target_arch = "x86_64")]
            {
                let lanes = super::super::lanes_avx2::FtoLLanes::new(&p, p.narrow_table());
                assert_eq!(lanes.map(|c| c.flt), Some(nman + 2 <= 17), "ftol {nman}");
            }
            check1(&format!("ftol {nfix} {nlog} {nman}"), &p, &xs, |a| {
                p.eval_ref(a) as u32
            });
            // Through the evaluator's `ftol` (the AVX2 gathering kernel on that level),
            // also on a length with a tail.
            for cut in [0, 5] {
                let xs = &xs[..xs.len().saturating_sub(cut)];
                for (l, lk) in LEVELS.into_iter().flat_map(|l| LOOKUPS.map(|k| (l, k))) {
                    force(Some(l));
                    force_lookup(Some(lk));
                    let mut z = vec![0xdead_beef; xs.len()];
                    ftol(tokens(), (&p, p.narrow_table()), xs, &mut z);
                    force(None);
                    force_lookup(None);
                    for (&g, &a) in z.iter().zip(xs) {
                        let w = p.eval_ref(a.into()) as u32;
                        assert_eq!(g, w, "ftol {nfix} {nlog} {nman} at {l:?} {lk:?}: x {a:#x}");
                    }
                }
            }
        }
        for (nlog, nman, nfix) in [
            (17, 8, 57),
            (17, 8, 32),
            (12, 4, 64),
            (32, 20, 64),
            (10, 3, 5),
        ] {
            let xs = values(nlog, &mut rng);
            let p = PgConvLtoF::new(nlog, nman, nfix, 1).unwrap();
            assert!(p.narrow_ok());
            check1(&format!("ltof {nlog} {nman} {nfix}"), &p, &xs, |a| {
                p.eval_ref(a)
            });
        }
    }

    /// The AVX2 `ftol` step reads the leading one and the address off a binary32
    /// conversion (`lanes_avx2::ftol_step_f!`), whose rounding would change both where the
    /// bits below the address are all ones: every leading-one position of a 32-bit input,
    /// with every address below it, the bits below the address all zeros, all ones and
    /// random, of either sign, on every level and way of reading the table.
    #[test]
    fn ftol_every_leading_one_and_address() {
        let mut rng = Rng(17);
        // Every address up to 10 bits; at 17 (the widest the step takes) 3000 random ones
        // per leading one, with the first and last.
        for (nfix, nlog, nman) in [(32, 17, 8), (24, 17, 8), (16, 12, 4), (32, 22, 15)] {
            let p = PgConvFtoL::new(nfix, nlog, nman, 1).unwrap();
            let ta = nman + 2;
            let mut xs = Vec::new();
            for lead in 0..nfix - 1 {
                let low = lead.saturating_sub(ta);
                let n = 1u64 << ta.min(lead);
                let adrs: Vec<u64> = if n <= 1024 {
                    (0..n).collect()
                } else {
                    [0, n - 1]
                        .into_iter()
                        .chain((0..3000).map(|_| rng.next() % n))
                        .collect()
                };
                for adr in adrs {
                    let top = (1u64 << lead) | adr << low;
                    for rest in [0, u64::MAX, rng.next()] {
                        let v = top | (rest & ((1u64 << low) - 1));
                        xs.push(v as u32);
                        xs.push((v as u32).wrapping_neg() & ((1u64 << nfix) - 1) as u32);
                    }
                }
            }
            let want: Vec<u32> = xs.iter().map(|&a| p.eval_ref(a.into()) as u32).collect();
            for (l, lk) in LEVELS.into_iter().flat_map(|l| LOOKUPS.map(|k| (l, k))) {
                force(Some(l));
                force_lookup(Some(lk));
                let mut z = vec![0xdead_beef; xs.len()];
                ftol(tokens(), (&p, p.narrow_table()), &xs, &mut z);
                force(None);
                force_lookup(None);
                for ((&g, &w), &a) in z.iter().zip(&want).zip(&xs) {
                    assert_eq!(g, w, "ftol {nfix} {nlog} {nman} at {l:?} {lk:?}: x {a:#x}");
                }
            }
        }
    }

    #[test]
    fn fused_ltof_accum_equals_reference() {
        let mut rng = Rng(16);
        use crate::prim::log::LogRound;
        for (nlog, nman, nfix, nacc, round) in [
            (17, 8, 57, 64, LogRound::Pgr),
            (17, 8, 32, 40, LogRound::Pgr),
            (12, 4, 64, 64, LogRound::Pgr),
            (17, 8, 57, 64, LogRound::Nearest),
        ] {
            let l = PgConvLtoF::with_round(nlog, nman, nfix, 1, round).unwrap();
            let p = PgFixAccum::new(nfix, nacc, 1).unwrap();
            assert!(l.narrow_accum_ok(&p));
            // The AVX2 kernel's shorter step (`ltof_acc_split!`) covers the gravity shape
            // and (12, 4, 64) here; (17, 8, 32) keeps the widening step.
            #[cfg(target_arch = "x86_64")]
            if round == LogRound::Pgr {
                let lanes = super::super::lanes_avx2::LtoFAccLanes::new(&l, &p, l.table(), None);
                assert_eq!(
                    lanes.map(|c| c.split),
                    Some(nfix != 32),
                    "{nlog} {nman} {nfix}"
                );
            }
            let mut x = values(nlog, &mut rng);
            // A length with a tail shorter than any vector.
            x.truncate(x.len() - 5);
            let want = x
                .iter()
                .fold(0x5678, |s, &v| p.eval_ref(l.eval_ref(v.into()), s));
            // The table by scalar loads, by gathers, and by its polynomial (which these
            // widths have).
            let poly = super::super::poly::of_unit(&Unit::LtoF(l.clone()));
            assert!(poly.is_some(), "ltof {nlog} {nman} has a polynomial");
            let ways = [
                (Lookup::Loads, None),
                (Lookup::Gather, None),
                (Lookup::Poly, poly.as_ref()),
            ];
            for (lv, (lk, poly)) in LEVELS.into_iter().flat_map(|l| ways.map(|w| (l, w))) {
                let l = (&l, l.narrow_table(), poly);
                force_lookup(Some(lk));
                force(Some(lv));
                let (got, _, _, _) =
                    ltof_accum::<false>(tokens(), l, &p, &x, 0x5678, (0, u64::MAX));
                force(None);
                assert_eq!(
                    got, want,
                    "ltof+accum {nlog} {nman} {nfix} {nacc} at {lv:?}"
                );
                // With the checks: the same sum, the block's exact wrapping sum and largest
                // magnitude, and the overflow predicate of every input.
                let (nz, limit) = (1u64 << (nlog - 2), 20u64);
                let m = nz | (((1u64 << (nlog - 2 - nman)) - 1) << nman);
                let check = (m, nz | (limit << nman));
                force(Some(lv));
                let (g2, sum, mx, any) = ltof_accum::<true>(tokens(), l, &p, &x, 0x5678, check);
                force(None);
                assert_eq!(g2, want);
                let terms: Vec<(u64, i128)> = x
                    .iter()
                    .map(|&v| {
                        let c = l.0.eval_ref(v.into());
                        (c & ((1u64 << (nfix - 1)) - 1), guard::fix_term(&p, c))
                    })
                    .collect();
                let exact: i128 = terms.iter().map(|t| t.1).sum();
                assert_eq!(sum, exact as u64, "wrapping block sum at {lv:?}");
                assert_eq!(mx, terms.iter().map(|t| t.0).max().unwrap_or(0));
                let fires = x.iter().any(|&v| u64::from(v) & check.0 >= check.1);
                assert!(fires, "the test's threshold is reached somewhere");
                assert_eq!(any, fires, "overflow predicate at {lv:?}");
                let quiet = (check.0, u64::MAX);
                force(Some(lv));
                let (_, _, _, none) = ltof_accum::<true>(tokens(), l, &p, &x, 0x5678, quiet);
                force(None);
                force_lookup(None);
                assert!(!none);
            }
        }
        let l = PgConvLtoF::new(17, 8, 57, 1).unwrap();
        assert!(!l.narrow_accum_ok(&PgFixAccum::new(56, 64, 1).unwrap()));
    }

    #[test]
    fn fix_accum_narrow_equals_reference() {
        let mut rng = Rng(15);
        for (nfor, nacc) in [(57, 64), (32, 40), (20, 24), (64, 64)] {
            let p = PgFixAccum::new(nfor, nacc, 1).unwrap();
            let m = if nfor == 64 {
                u64::MAX
            } else {
                (1u64 << nfor) - 1
            };
            let x: Vec<u64> = (0..10_007).map(|_| rng.next() & m).collect();
            let want = x.iter().fold(0x1234, |s, &v| p.eval_ref(v, s));
            for l in LEVELS {
                force(Some(l));
                let got = crate::simd::dispatch!(p.eval_narrow(&x, 0x1234));
                force(None);
                assert_eq!(got, want, "accum {nfor} {nacc} at {l:?}");
            }
            if nfor <= 32 {
                let x32: Vec<u32> = x.iter().map(|&v| v as u32).collect();
                assert_eq!(
                    p.eval_narrow(&x32, 0x1234),
                    want,
                    "accum {nfor} {nacc} on u32"
                );
            }
        }
    }
}
