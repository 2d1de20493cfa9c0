//! The two evaluators: the per-pair reference interpreter and the batched fast one.

use std::mem::take;

use super::bind::{Rep, Unit, compz_fast, kernel_fast, kernel_pair_fast, mask_fast, rep_of};
use super::bounds::{self, Bound};
use super::guard::{self, RangeEvent, Val};
use super::{DeviceWords, EmuError, Emulator, narrow};
use crate::format::Format;
use crate::pgdl::catalog::Kernel;
use crate::prim::float::fast::{self, K};
use crate::prim::float::{BinaryOp, kernel};

/// The reference: every pair, every node, `eval_ref` on patterns; the range checks of
/// `guard` on every pair, and an exact `i128` shadow of every fixed-point sum.
pub(super) fn run_reference(
    em: &Emulator,
    i: &DeviceWords,
    j: &DeviceWords,
    checked: bool,
) -> (Vec<u128>, Vec<RangeEvent>) {
    let nodes = &em.pipeline.nodes;
    let nres = em.acc_nodes.len();
    let mut out = vec![0u128; i.n * nres];
    let mut val = vec![0u128; nodes.len()];
    let mut acc = vec![0u128; nodes.len()];
    let mut shadow = vec![0i128; nodes.len()];
    let mut taint = vec![guard::CLEAN; nodes.len()];
    let mut events = Vec::new();
    let as_val = |id: usize, w: u128| match nodes[id].format {
        Format::Float(f) => Val::F(f.pattern_to_value(w)),
        _ => Val::U(w as u64),
    };
    for ip in 0..i.n {
        acc.iter_mut().for_each(|a| *a = 0);
        shadow.iter_mut().for_each(|a| *a = 0);
        let mut event = None;
        for jp in 0..j.n {
            for (id, node) in nodes.iter().enumerate() {
                let u = &em.units[id];
                let a = node.inputs.first().map_or(0, |&x| val[x]);
                val[id] = match u {
                    Unit::InputI(k) => i.words[ip * i.per_particle + k],
                    Unit::InputJ(k) => j.words[jp * j.per_particle + k],
                    Unit::Const(c) => *c,
                    _ if u.is_accumulator() => {
                        shadow[id] += match u {
                            _ if !checked => 0,
                            Unit::FixAccum(p) => guard::fix_term(p, a as u64),
                            Unit::FFixAccum(p) => {
                                let x = node.inputs.first().map_or(Val::F(0.0), |&x| as_val(x, a));
                                guard::ffix_term(p, x.f())
                            }
                            _ => 0,
                        };
                        acc[id] = u.acc_ref(acc[id], a);
                        acc[id]
                    }
                    _ => {
                        let b = node.inputs.get(1).map_or(0, |&x| val[x]);
                        u.eval_ref(a, b)
                    }
                };
            }
            if checked && event.is_none() {
                event = guard::pair_event(em, |id| as_val(id, val[id]), &mut taint).map(
                    |(node, kind)| RangeEvent {
                        i: ip,
                        j: Some(jp),
                        node,
                        kind,
                    },
                );
            }
        }
        if checked && event.is_none() {
            event = em.acc_nodes.iter().find_map(|&id| {
                guard::end_event(em, id, shadow[id], as_val(id, acc[id])).map(|kind| RangeEvent {
                    i: ip,
                    j: None,
                    node: id,
                    kind,
                })
            });
        }
        events.extend(event);
        for (r, &id) in em.acc_nodes.iter().enumerate() {
            out[ip * nres + r] = acc[id];
        }
    }
    (out, events)
}

/// Dependency class bits: 1 = depends on i, 2 = depends on j.
const DEP_I: u8 = 1;
const DEP_J: u8 = 2;

/// What the fast evaluator precomputes once per run.
pub(super) struct Plan {
    /// Fast representation of every node.
    rep: Vec<Rep>,
    /// Nodes evaluated once per i-particle (i-only and constants), topological order.
    per_i: Vec<usize>,
    /// Nodes evaluated per j block (j inputs, j-dependent operations, accumulators).
    per_block: Vec<usize>,
    /// Lanes of i-particles evaluated together in full blocks ([`LANES`] with float
    /// accumulators, else 1); a [`Workspace`] runs with this many lanes or with one.
    lanes: usize,
    /// j inputs read in place from their columns (never copied into a buffer) by a
    /// workspace of one lane.
    jdirect: Vec<bool>,
    /// j inputs as fast values over all j.
    jcol_u: Vec<Vec<u64>>,
    jcol_f: Vec<Vec<f64>>,
    /// The bounds of the float j inputs over all j (`bounds`), `None` elsewhere.
    jbound: Vec<Option<Bound>>,
    /// Float accumulators of one format and mode, stepped together (interleaved chains)
    /// after the other nodes of each block: `(nodes, their inputs, constants, needs the
    /// error term)`.
    acc_groups: Vec<AccGroup>,
    /// Whether the range checks run (`guard`; `run_words_checked`).
    checked: bool,
    /// The pairs whose accumulator terms are all exact zeros, skipped in unchecked runs.
    gate: Option<Gate>,
    /// Per node: kernel tables `W` and `DW` of one input evaluated together (one square
    /// root for both).
    kpair: Vec<KPair>,
}

/// A node's part in a pair of kernel tables evaluated together.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum KPair {
    /// Not paired.
    No,
    /// The first of the pair in evaluation order: evaluates both tables.
    Lead {
        /// The `W` node.
        w: usize,
        /// The `DW` node.
        dw: usize,
    },
    /// Evaluated by its lead.
    Follow,
}

/// The [`KPair`] of every node: per-block `W` and `DW` tables of one input and format,
/// both early or both late in the [`Gate`] if there is one.
fn kernel_pairs(em: &Emulator, per_block: &[usize], gate: Option<&Gate>) -> Vec<KPair> {
    let nodes = &em.pipeline.nodes;
    let mut kp = vec![KPair::No; nodes.len()];
    let phase = |id: usize| gate.map(|g| g.early.contains(&id));
    for (n, &w) in per_block.iter().enumerate() {
        let Unit::FKernel {
            kernel: Kernel::W,
            float,
        } = em.units[w]
        else {
            continue;
        };
        let partner = per_block.iter().copied().find(|&d| {
            kp[d] == KPair::No
                && nodes[d].inputs.first() == nodes[w].inputs.first()
                && phase(d) == phase(w)
                && matches!(em.units[d], Unit::FKernel { kernel: Kernel::DW, float: f } if f == float)
        });
        if let Some(dw) = partner {
            let d_first = per_block[..n].contains(&dw);
            let (lead, follow) = if d_first { (dw, w) } else { (w, dw) };
            kp[lead] = KPair::Lead { w, dw };
            kp[follow] = KPair::Follow;
        }
    }
    kp
}

/// Skipping the elements (pairs) of a block where every float accumulator's term is an
/// exact zero, in unchecked runs: those terms leave the sums unchanged, bit for bit, and
/// nothing else of such a pair is observed there (the range checks, which look at every
/// node, run the whole block).
///
/// Why a zero term changes nothing: a float accumulator steps `s = fin(s + x)` (see
/// `FloatAccum::eval_fast`); `s` is a format value and never `-0.0` (`fin` gives `+0.0`
/// for every zero), so `s + (+-0) = s` exactly, its error term is 0, and `fin` returns a
/// format value unchanged. Why the terms are zeros: every accumulator's input is a product
/// (`pg_float_mult`, exponent width at most 10, no reference fix-up) of which some factor
/// is, through further products, one of the `zero` nodes (kernel tables and masks, whose
/// zeros are `+0.0`), and a product with a `+0.0` factor and a finite other factor (every
/// fast value is finite) rounds to `+0.0`. Where every `zero` node is `0.0`, every term is.
struct Gate {
    /// The nodes tested for zero (kernel table and mask outputs).
    zero: Vec<usize>,
    /// Per-block nodes evaluated over the whole block: the `zero` nodes, every node they
    /// read, and the j inputs; topological order.
    early: Vec<usize>,
    /// The other per-block nodes, evaluated only at the elements where some `zero` node is
    /// not zero (gathered into the front of the buffers); topological order.
    late: Vec<usize>,
    /// Nodes that are not late but that late nodes or float accumulators read: gathered
    /// at those elements before the late nodes run.
    gathered: Vec<usize>,
}

/// The [`Gate`] of a pipeline, if every accumulator is a float accumulator whose input
/// is a product with a kernel-table or mask factor, and some per-block nodes can be left
/// out; `per_block` is the plan's list.
fn gate_of(em: &Emulator, per_block: &[usize]) -> Option<Gate> {
    let nodes = &em.pipeline.nodes;
    let n = nodes.len();
    if em
        .units
        .iter()
        .any(|u| u.is_accumulator() && !matches!(u, Unit::FAccum(_)))
    {
        return None;
    }
    // Per node: `zero` nodes whose zeros make it an exact zero, if there are any.
    let mut leaves: Vec<Option<Vec<usize>>> = vec![None; n];
    for (id, node) in nodes.iter().enumerate() {
        let l = match &em.units[id] {
            Unit::FKernel { .. } | Unit::FMask { .. } => Some(vec![id]),
            Unit::FBin(p) if p.op == BinaryOp::Mult && p.format.exp_bits() <= 10 => node
                .inputs
                .iter()
                .filter(|&&x| x < id)
                .find_map(|&x| leaves[x].clone()),
            _ => None,
        };
        leaves[id] = l;
    }
    let mut zero = Vec::new();
    let mut any_acc = false;
    for (id, node) in nodes.iter().enumerate() {
        if let Unit::FAccum(_) = em.units[id] {
            any_acc = true;
            let x = *node.inputs.first()?;
            zero.extend(leaves.get(x)?.as_ref()?.iter().copied());
        }
    }
    if !any_acc {
        return None;
    }
    zero.sort_unstable();
    zero.dedup();
    let mut up = vec![false; n];
    for &z in &zero {
        up[z] = true;
    }
    for id in (0..n).rev() {
        if up[id] {
            for &x in &nodes[id].inputs {
                if x < n {
                    up[x] = true;
                }
            }
        }
    }
    let (early, late): (Vec<usize>, Vec<usize>) = per_block
        .iter()
        .partition(|&&id| up[id] || matches!(em.units[id], Unit::InputJ(_)));
    if late.is_empty() {
        return None;
    }
    let mut is_late = vec![false; n];
    for &id in &late {
        is_late[id] = true;
    }
    let mut gathered: Vec<usize> = late
        .iter()
        .flat_map(|&id| nodes[id].inputs.iter().copied())
        .chain(
            (0..n)
                .filter(|&id| matches!(em.units[id], Unit::FAccum(_)))
                .filter_map(|id| nodes[id].inputs.first().copied()),
        )
        .filter(|&x| x < n && !is_late[x])
        .collect();
    gathered.sort_unstable();
    gathered.dedup();
    Some(Gate {
        zero,
        early,
        late,
        gathered,
    })
}

/// Float accumulators that share format and rounding.
struct AccGroup {
    ids: Vec<usize>,
    inputs: Vec<usize>,
    k: K,
    /// The binary64 sum is not always exact enough: TwoSum needed (as `FloatAccum`).
    full: bool,
    key: (crate::format::Float, crate::format::Round, bool),
}

fn plan(em: &Emulator, j: &DeviceWords) -> Plan {
    let nodes = &em.pipeline.nodes;
    let mut dep = vec![0u8; nodes.len()];
    let rep: Vec<Rep> = nodes.iter().map(|n| rep_of(&n.format)).collect();
    let (mut per_i, mut per_block) = (Vec::new(), Vec::new());
    let mut jcol_u = vec![Vec::new(); nodes.len()];
    let mut jcol_f = vec![Vec::new(); nodes.len()];
    let mut acc_groups: Vec<AccGroup> = Vec::new();
    // Lanes of i only where float accumulators are: their serial chains then run across
    // the lanes (one chain per i), side by side.
    let lanes = if em.units.iter().any(|u| matches!(u, Unit::FAccum(_))) {
        LANES
    } else {
        1
    };
    for (id, node) in nodes.iter().enumerate() {
        let u = &em.units[id];
        if let Unit::FAccum(p) = u {
            // The same choice of error term as `FloatAccum::eval_fast`.
            let k = K::new(&p.acc, p.round);
            let full = !(k.rne && k.p <= 26 && p.input.precision() <= k.p);
            let key = (p.acc, p.round, full);
            match acc_groups.iter_mut().find(|g| g.key == key) {
                Some(g) => {
                    g.ids.push(id);
                    g.inputs.push(node.inputs[0]);
                }
                None => acc_groups.push(AccGroup {
                    ids: vec![id],
                    inputs: vec![node.inputs[0]],
                    k,
                    full,
                    key,
                }),
            }
            dep[id] = DEP_I | DEP_J;
            continue;
        }
        dep[id] = match u {
            Unit::InputI(_) => DEP_I,
            Unit::InputJ(_) => DEP_J,
            Unit::Const(_) => 0,
            _ if u.is_accumulator() => DEP_I | DEP_J,
            _ => node.inputs.iter().fold(0, |d, &x| d | dep[x]),
        };
        if dep[id] & DEP_J != 0 {
            per_block.push(id);
        } else {
            per_i.push(id);
        }
        if let Unit::InputJ(k) = u {
            let col = (0..j.n).map(|p| j.words[p * j.per_particle + k]);
            match node.format {
                Format::Float(f) => jcol_f[id] = col.map(|w| f.pattern_to_value(w)).collect(),
                _ => jcol_u[id] = col.map(|w| w as u64).collect(),
            }
        }
    }
    // With one lane, j inputs that no accumulator reads are read in place from their
    // columns; the others are broadcast into their buffers, block by block.
    let jdirect = (0..nodes.len())
        .map(|id| {
            matches!(em.units[id], Unit::InputJ(_))
                && !nodes
                    .iter()
                    .enumerate()
                    .any(|(c, n)| em.units[c].is_accumulator() && n.inputs.contains(&id))
        })
        .collect();
    let gate = gate_of(em, &per_block);
    let kpair = kernel_pairs(em, &per_block, gate.as_ref());
    let jbound = (0..nodes.len())
        .map(|id| match (&em.units[id], nodes[id].format) {
            (Unit::InputJ(_), Format::Float(_)) => Some(Bound::of(&jcol_f[id])),
            _ => None,
        })
        .collect();
    Plan {
        kpair,
        jbound,
        gate,
        rep,
        lanes,
        jdirect,
        per_i,
        per_block,
        jcol_u,
        jcol_f,
        acc_groups,
        checked: false,
    }
}

/// `N` float accumulation chains stepped together over one block: the same steps as
/// `FloatAccum::eval_fast` for each chain, in j order, interleaved so that the
/// independent chains overlap in the processor.
// Indexing by element and chain is the point: the chains interleave.
#[allow(clippy::needless_range_loop)]
#[inline(always)]
fn acc_chains<const N: usize, const FULL: bool, const RNE: bool>(
    ws: &mut Workspace,
    ids: &[usize],
    inputs: &[usize],
    k: &K,
    len: usize,
) {
    let mut acc: [f64; N] = std::array::from_fn(|a| ws.acc_f[ids[a]]);
    let xs: [&[f64]; N] = std::array::from_fn(|a| &ws.f[inputs[a]][..len]);
    let lvl = if FULL { fast::LVL_FULL } else { fast::LVL_NONE };
    // Serial chains: nothing to vectorise, and branch-free selects compiled for AVX would
    // lengthen the dependency chain, so this loop is not dispatched.
    for e in 0..len {
        for a in 0..N {
            acc[a] = fast::add1(acc[a], xs[a][e], k, lvl, RNE);
        }
    }
    for a in 0..N {
        ws.acc_f[ids[a]] = acc[a];
    }
}

/// Lanes of i-particles evaluated together when the pipeline has float accumulators.
const LANES: usize = 8;

/// Float accumulators `ids` (inputs `inputs`) over one block with the i-particles in
/// [`LANES`] lanes: every lane's chain takes the same steps as `FloatAccum::eval_fast`, in
/// j order. The block buffers hold the lanes of one j side by side (`[j][lane]`), so the
/// `N` accumulators step as `N` vectors of [`LANES`] chains, read in place.
fn acc_lanes<const FULL: bool, const RNE: bool>(
    ws: &mut Workspace,
    ids: &[usize],
    inputs: &[usize],
    k: &K,
    len: usize,
) {
    match ids.len() {
        0 => {}
        1 => acc_lanes_n::<1, FULL, RNE>(ws, ids, inputs, k, len),
        2 => acc_lanes_n::<2, FULL, RNE>(ws, ids, inputs, k, len),
        3 => acc_lanes_n::<3, FULL, RNE>(ws, ids, inputs, k, len),
        4 => acc_lanes_n::<4, FULL, RNE>(ws, ids, inputs, k, len),
        5 => acc_lanes_n::<5, FULL, RNE>(ws, ids, inputs, k, len),
        6 => acc_lanes_n::<6, FULL, RNE>(ws, ids, inputs, k, len),
        7 => acc_lanes_n::<7, FULL, RNE>(ws, ids, inputs, k, len),
        _ => {
            acc_lanes_n::<8, FULL, RNE>(ws, &ids[..8], &inputs[..8], k, len);
            acc_lanes::<FULL, RNE>(ws, &ids[8..], &inputs[8..], k, len);
        }
    }
}

/// [`acc_lanes`] for `N` accumulators.
fn acc_lanes_n<const N: usize, const FULL: bool, const RNE: bool>(
    ws: &mut Workspace,
    ids: &[usize],
    inputs: &[usize],
    k: &K,
    len: usize,
) {
    let mut acc = [[0.0f64; LANES]; N];
    for (s, &id) in acc.iter_mut().zip(ids) {
        s.copy_from_slice(&ws.acc_f[id * LANES..(id + 1) * LANES]);
    }
    let xs: [&[f64]; N] = std::array::from_fn(|a| &ws.f[inputs[a]][..len * LANES]);
    let lvl = if FULL { fast::LVL_FULL } else { fast::LVL_NONE };
    let k = *k;
    // As `dispatch512!`, with the closure inlined into the level's frame for certain: left
    // to itself, the compiler keeps the larger variants out of line, compiled for SSE2.
    match crate::simd::tokens() {
        crate::simd::Tokens::Avx512(t) => crate::simd::with_avx512(
            t,
            #[inline(always)]
            || lanes_loop::<N, RNE>(&mut acc, &xs, len, &k, lvl),
        ),
        crate::simd::Tokens::Avx2(t) => crate::simd::with_avx2(
            t,
            #[inline(always)]
            || lanes_loop::<N, RNE>(&mut acc, &xs, len, &k, lvl),
        ),
        crate::simd::Tokens::Portable => lanes_loop::<N, RNE>(&mut acc, &xs, len, &k, lvl),
    }
    for (s, &id) in acc.iter().zip(ids) {
        ws.acc_f[id * LANES..(id + 1) * LANES].copy_from_slice(s);
    }
}

/// The loop of [`acc_lanes`]: `acc[a][l] += xs[a][e][l]` for every j `e`, in order.
// Indexing by j and accumulator is the point: the chains of one j step together.
#[allow(clippy::needless_range_loop)]
#[inline(always)]
fn lanes_loop<const N: usize, const RNE: bool>(
    acc: &mut [[f64; LANES]; N],
    xs: &[&[f64]; N],
    len: usize,
    k: &K,
    lvl: u8,
) {
    for e in 0..len {
        for a in 0..N {
            let x = &xs[a][e * LANES..(e + 1) * LANES];
            for l in 0..LANES {
                acc[a][l] = fast::add1(acc[a][l], x[l], k, lvl, RNE);
            }
        }
    }
}

fn acc_group_n<const FULL: bool, const RNE: bool>(
    ws: &mut Workspace,
    ids: &[usize],
    inputs: &[usize],
    k: &K,
    len: usize,
    ni: usize,
) {
    if ni == LANES {
        acc_lanes::<FULL, RNE>(ws, ids, inputs, k, len);
        return;
    }
    match ids.len() {
        1 => acc_chains::<1, FULL, RNE>(ws, ids, inputs, k, len),
        2 => acc_chains::<2, FULL, RNE>(ws, ids, inputs, k, len),
        3 => acc_chains::<3, FULL, RNE>(ws, ids, inputs, k, len),
        4 => acc_chains::<4, FULL, RNE>(ws, ids, inputs, k, len),
        5 => acc_chains::<5, FULL, RNE>(ws, ids, inputs, k, len),
        6 => acc_chains::<6, FULL, RNE>(ws, ids, inputs, k, len),
        7 => acc_chains::<7, FULL, RNE>(ws, ids, inputs, k, len),
        _ => {
            acc_chains::<8, FULL, RNE>(ws, &ids[..8], &inputs[..8], k, len);
            if ids.len() > 8 {
                acc_group_n::<FULL, RNE>(ws, &ids[8..], &inputs[8..], k, len, ni);
            }
        }
    }
}

fn accumulate(plan: &Plan, ws: &mut Workspace, len: usize) {
    let ni = ws.ni;
    for g in &plan.acc_groups {
        match (g.full, g.k.rne) {
            (false, true) => acc_group_n::<false, true>(ws, &g.ids, &g.inputs, &g.k, len, ni),
            (false, false) => acc_group_n::<false, false>(ws, &g.ids, &g.inputs, &g.k, len, ni),
            (true, true) => acc_group_n::<true, true>(ws, &g.ids, &g.inputs, &g.k, len, ni),
            (true, false) => acc_group_n::<true, false>(ws, &g.ids, &g.inputs, &g.k, len, ni),
        }
    }
}

/// One thread's buffers, for blocks of `ni` lanes.
pub(super) struct Workspace {
    /// i-particles evaluated together (lanes): element `e * ni + l` of a block buffer is
    /// j `e` of the block against lane `l`'s i-particle. [`Plan::lanes`] or 1.
    ni: usize,
    u: Vec<Vec<u64>>,
    f: Vec<Vec<f64>>,
    ival: Vec<u128>,
    /// Accumulators, `id * ni + lane`.
    acc_u: Vec<u64>,
    acc_f: Vec<f64>,
    /// One lane's inputs of a fixed-point accumulator, gathered.
    lane_u: Vec<u64>,
    lane_f: Vec<f64>,
    /// Range checks (`guard`): exact sums of the fixed-point accumulators (`id * ni +
    /// lane`), per-pair taint scratch, elements of a block to check exactly, the per-i
    /// nodes whose check fired, and the first event of each lane.
    shadow: Vec<i128>,
    /// Bounds of the float-to-fix accumulators' sums (`guard::abs_sum`), `id * ni + lane`.
    fbound: Vec<f64>,
    taint: Vec<u32>,
    mark: Vec<bool>,
    /// The elements of a block a [`Gate`] keeps, 0 or 1.
    keep: Vec<u64>,
    fired_i: Vec<usize>,
    lane_ev: Vec<Option<RangeEvent>>,
    /// Per node, whether its loop over the current block found a value at the format's
    /// largest magnitude (`None`: not known, scan the block).
    maxhit: Vec<Option<bool>>,
    /// The late nodes of a [`Gate`] are running over gathered elements: every node's
    /// values are in its buffer (no j input read in place).
    compact: bool,
    /// The elements of the block that a [`Gate`] keeps.
    idx: Vec<usize>,
    /// Spare buffers of the gathered nodes of a [`Gate`] (swapped with their own).
    spare_u: Vec<Vec<u64>>,
    spare_f: Vec<Vec<f64>>,
    /// Per node, its bound over the current i block (`bounds`), and whether its loop
    /// runs without the range clamp there.
    bound: Vec<Option<Bound>>,
    free: Vec<bool>,
    /// Some node was not proved free for the whole i block: the bounds are refined block by
    /// block, from the values of the nodes that ran with their clamp (`bounds::refine`).
    refine: bool,
    /// With `refine`: the nodes whose bound is measured over each block, and those
    /// derived again before each block (`bounds::plan_refine`).
    meas: Vec<bool>,
    redo: Vec<bool>,
}

impl Workspace {
    /// Buffers of `block` elements for blocks of `ni` lanes.
    fn new(plan: &Plan, block: usize, ni: usize) -> Workspace {
        let n = plan.rep.len();
        let mut u = vec![Vec::new(); n];
        let mut f = vec![Vec::new(); n];
        for (id, r) in plan.rep.iter().enumerate() {
            match r {
                Rep::U => u[id] = vec![0; block],
                Rep::F => f[id] = vec![0.0; block],
            }
        }
        let mut spare_u = vec![Vec::new(); n];
        let mut spare_f = vec![Vec::new(); n];
        for &x in plan.gate.iter().flat_map(|g| &g.gathered) {
            match plan.rep[x] {
                Rep::U => spare_u[x] = vec![0; block],
                Rep::F => spare_f[x] = vec![0.0; block],
            }
        }
        Workspace {
            ni,
            u,
            f,
            ival: vec![0; n],
            acc_u: vec![0; n * ni],
            acc_f: vec![0.0; n * ni],
            lane_u: vec![0; block],
            lane_f: vec![0.0; block],
            shadow: vec![0; n * ni],
            fbound: vec![0.0; n * ni],
            taint: vec![guard::CLEAN; n],
            mark: vec![false; block],
            keep: vec![0; block],
            fired_i: Vec::new(),
            lane_ev: vec![None; ni],
            maxhit: vec![None; n],
            compact: false,
            idx: Vec::with_capacity(block),
            spare_u,
            spare_f,
            bound: vec![None; n],
            free: vec![false; n],
            refine: false,
            meas: vec![false; n],
            redo: vec![false; n],
        }
    }
}

type R = crate::Result<()>;

/// The `len` values of node `id` from element `q0` of the run: a j input read in place
/// from its column, any other node from its block buffer.
#[inline(always)]
fn src_u<'a>(plan: &'a Plan, ws: &'a Workspace, id: usize, q0: usize, len: usize) -> &'a [u64] {
    if ws.ni == 1 && !ws.compact && plan.jdirect[id] {
        &plan.jcol_u[id][q0..q0 + len]
    } else {
        &ws.u[id][..len]
    }
}

/// As [`src_u`] for float nodes.
#[inline(always)]
fn src_f<'a>(plan: &'a Plan, ws: &'a Workspace, id: usize, q0: usize, len: usize) -> &'a [f64] {
    if ws.ni == 1 && !ws.compact && plan.jdirect[id] {
        &plan.jcol_f[id][q0..q0 + len]
    } else {
        &ws.f[id][..len]
    }
}

fn uu(
    ws: &mut Workspace,
    plan: &Plan,
    q0: usize,
    id: usize,
    a: usize,
    len: usize,
    op: impl FnOnce(&[u64], &mut [u64]) -> R,
) -> R {
    let mut z = take(&mut ws.u[id]);
    let r = op(src_u(plan, ws, a, q0, len), &mut z[..len]);
    ws.u[id] = z;
    r
}

#[allow(clippy::too_many_arguments)]
fn uuu(
    ws: &mut Workspace,
    plan: &Plan,
    q0: usize,
    id: usize,
    a: usize,
    b: usize,
    len: usize,
    op: impl FnOnce(&[u64], &[u64], &mut [u64]) -> R,
) -> R {
    let mut z = take(&mut ws.u[id]);
    let r = op(
        src_u(plan, ws, a, q0, len),
        src_u(plan, ws, b, q0, len),
        &mut z[..len],
    );
    ws.u[id] = z;
    r
}

fn ff(
    ws: &mut Workspace,
    plan: &Plan,
    q0: usize,
    id: usize,
    a: usize,
    len: usize,
    op: impl FnOnce(&[f64], &mut [f64]) -> R,
) -> R {
    let mut z = take(&mut ws.f[id]);
    let r = op(src_f(plan, ws, a, q0, len), &mut z[..len]);
    ws.f[id] = z;
    r
}

#[allow(clippy::too_many_arguments)]
fn fff(
    ws: &mut Workspace,
    plan: &Plan,
    q0: usize,
    id: usize,
    a: usize,
    b: usize,
    len: usize,
    op: impl FnOnce(&[f64], &[f64], &mut [f64]) -> R,
) -> R {
    let mut z = take(&mut ws.f[id]);
    let r = op(
        src_f(plan, ws, a, q0, len),
        src_f(plan, ws, b, q0, len),
        &mut z[..len],
    );
    ws.f[id] = z;
    r
}

fn uf(
    ws: &mut Workspace,
    plan: &Plan,
    q0: usize,
    id: usize,
    a: usize,
    len: usize,
    op: impl FnOnce(&[u64], &mut [f64]) -> R,
) -> R {
    let mut z = take(&mut ws.f[id]);
    let r = op(src_u(plan, ws, a, q0, len), &mut z[..len]);
    ws.f[id] = z;
    r
}

fn fu(
    ws: &mut Workspace,
    plan: &Plan,
    q0: usize,
    id: usize,
    a: usize,
    len: usize,
    op: impl FnOnce(&[f64], &mut [u64]) -> R,
) -> R {
    let mut z = take(&mut ws.u[id]);
    let r = op(src_f(plan, ws, a, q0, len), &mut z[..len]);
    ws.u[id] = z;
    r
}

/// Every value of `x` `ni` times in a row into `z`.
#[inline(always)]
fn broadcast<T: Copy>(x: &[T], ni: usize, z: &mut [T]) {
    if ni == 1 {
        z.copy_from_slice(x);
    } else if ni == LANES {
        // Whole vectors of lanes: a store each (AVX2: two of 32 bytes), not a `fill` of
        // unknown length.
        crate::simd::dispatch!(for (d, &v) in z.chunks_exact_mut(LANES).zip(x) {
            d.copy_from_slice(&[v; LANES]);
        })
    } else {
        for (d, &v) in z.chunks_exact_mut(ni).zip(x) {
            d.fill(v);
        }
    }
}

/// Lane `l` of `x` (lanes of `ni`) into the front of `z`.
fn gather<T: Copy>(x: &[T], ni: usize, l: usize, z: &mut [T]) {
    for (r, &v) in z.iter_mut().zip(x.iter().skip(l).step_by(ni)) {
        *r = v;
    }
}

/// Evaluate node `id` over the `len` j of the block starting at j `j0`, every lane.
fn step(em: &Emulator, plan: &Plan, ws: &mut Workspace, id: usize, j0: usize, len: usize) -> R {
    let ni = ws.ni;
    step_elems(em, plan, ws, id, j0, j0 * ni, len * ni)
}

/// Evaluate node `id` over the `n` buffer elements from element `q0` of the run (the
/// block of j `j0`, or the gathered elements of a [`Gate`] with `q0 = 0`).
fn step_elems(
    em: &Emulator,
    plan: &Plan,
    ws: &mut Workspace,
    id: usize,
    j0: usize,
    q0: usize,
    n: usize,
) -> R {
    let ins = &em.pipeline.nodes[id].inputs;
    let a = ins.first().copied().unwrap_or(id);
    let b = ins.get(1).copied().unwrap_or(a);
    let ni = ws.ni;
    let len = n;
    match (plan.kpair[id], &em.units[id]) {
        (KPair::Follow, _) => return Ok(()),
        (KPair::Lead { w, dw }, Unit::FKernel { float, .. }) => {
            if ws.refine && ws.redo[w] {
                ws.free[w] = bounds::refine(em, &mut ws.bound, w);
                ws.free[dw] = bounds::refine(em, &mut ws.bound, dw);
            }
            let (mut zw, mut zd) = (take(&mut ws.f[w]), take(&mut ws.f[dw]));
            let x = src_f(plan, ws, a, q0, len);
            if ws.free[w] && ws.free[dw] {
                let _ = kernel::kernel_pair_fast_free(float, x, &mut zw[..len], &mut zd[..len]);
            } else {
                kernel_pair_fast(float, x, &mut zw[..len], &mut zd[..len]);
            }
            ws.f[w] = zw;
            ws.f[dw] = zd;
            if ws.refine && !(ws.free[w] && ws.free[dw]) {
                if ws.meas[w] {
                    ws.bound[w] = Some(bounds::measured(&ws.f[w][..len]));
                }
                if ws.meas[dw] {
                    ws.bound[dw] = Some(bounds::measured(&ws.f[dw][..len]));
                }
            }
            return Ok(());
        }
        _ => {}
    }
    if ws.refine && ws.redo[id] {
        ws.free[id] = bounds::refine(em, &mut ws.bound, id);
    }
    match &em.units[id] {
        Unit::InputJ(_) if ni == 1 && plan.jdirect[id] => {}
        Unit::InputJ(_) => match plan.rep[id] {
            Rep::U => broadcast(&plan.jcol_u[id][j0..j0 + n / ni], ni, &mut ws.u[id][..n]),
            Rep::F => broadcast(&plan.jcol_f[id][j0..j0 + n / ni], ni, &mut ws.f[id][..n]),
        },
        Unit::InputI(_) | Unit::Const(_) => {}
        Unit::FixAddSub(p) => uuu(ws, plan, q0, id, a, b, len, |x, y, z| p.eval_fast(x, y, z))?,
        Unit::FixMult(p) => uuu(ws, plan, q0, id, a, b, len, |x, y, z| p.eval_fast(x, y, z))?,
        Unit::LogMulDiv(p) => uuu(ws, plan, q0, id, a, b, len, |x, y, z| p.eval_fast(x, y, z))?,
        Unit::LogAdd(p) => uuu(ws, plan, q0, id, a, b, len, |x, y, z| p.eval_fast(x, y, z))?,
        Unit::LogAddItp(p) => uuu(ws, plan, q0, id, a, b, len, |x, y, z| p.eval_fast(x, y, z))?,
        Unit::LogShift(p) => uu(ws, plan, q0, id, a, len, |x, z| p.eval_fast(x, z))?,
        Unit::LogExpAdd(p) => uu(ws, plan, q0, id, a, len, |x, z| p.eval_fast(x, z))?,
        Unit::FtoL(p) => uu(ws, plan, q0, id, a, len, |x, z| p.eval_fast(x, z))?,
        Unit::LtoF(p) => uu(ws, plan, q0, id, a, len, |x, z| p.eval_fast(x, z))?,
        Unit::FixToFloat(p) => uf(ws, plan, q0, id, a, len, |x, z| p.eval_fast(x, z))?,
        Unit::LogToFloat(p) => uf(ws, plan, q0, id, a, len, |x, z| p.eval_fast(x, z))?,
        Unit::FloatToFix(p) => fu(ws, plan, q0, id, a, len, |x, z| p.eval_fast(x, z))?,
        Unit::FloatToLog(p) => fu(ws, plan, q0, id, a, len, |x, z| p.eval_fast(x, z))?,
        Unit::FCompz { abs, .. } => fu(ws, plan, q0, id, a, len, |x, z| {
            compz_fast(*abs, x, z);
            Ok(())
        })?,
        // Checked runs: the saturation check of `guard` made in the same loop (see
        // `scan_checks`); unchecked runs skip it (the loop without the comparison).
        Unit::FBin(p) if plan.checked => {
            let mut hit = None;
            fff(ws, plan, q0, id, a, b, len, |x, y, z| {
                hit = p.eval_fast_max(x, y, z)?;
                Ok(())
            })?;
            ws.maxhit[id] = hit;
        }
        // Results proved in range over this i block (`bounds`): the loop without the clamp.
        Unit::FBin(p) if ws.free[id] => fff(ws, plan, q0, id, a, b, len, |x, y, z| {
            p.eval_fast_free(x, y, z)
        })?,
        Unit::FBin(p) => fff(ws, plan, q0, id, a, b, len, |x, y, z| p.eval_fast(x, y, z))?,
        Unit::FUn(p) if plan.checked => {
            let mut hit = None;
            ff(ws, plan, q0, id, a, len, |x, z| {
                hit = p.eval_fast_max(x, z)?;
                Ok(())
            })?;
            ws.maxhit[id] = hit;
        }
        Unit::FUn(p) if ws.free[id] => ff(ws, plan, q0, id, a, len, |x, z| p.eval_fast_free(x, z))?,
        Unit::FUn(p) => ff(ws, plan, q0, id, a, len, |x, z| p.eval_fast(x, z))?,
        Unit::FKernel { kernel: k, float } if ws.free[id] => {
            ff(ws, plan, q0, id, a, len, |x, z| {
                let _ = kernel::kernel_fast_free(*k, float, x, z);
                Ok(())
            })?
        }
        Unit::FKernel { kernel, float } => ff(ws, plan, q0, id, a, len, |x, z| {
            kernel_fast(*kernel, float, x, z);
            Ok(())
        })?,
        Unit::FCmp(p) => {
            let mut z = take(&mut ws.u[id]);
            let r = p.eval_fast(
                src_f(plan, ws, a, q0, len),
                src_f(plan, ws, b, q0, len),
                &mut z[..len],
            );
            ws.u[id] = z;
            r?
        }
        Unit::FMask { .. } => {
            let mut z = take(&mut ws.f[id]);
            mask_fast(
                src_f(plan, ws, a, q0, len),
                src_u(plan, ws, b, q0, len),
                &mut z[..len],
            );
            ws.f[id] = z;
        }
        Unit::FixAccum(p) if ni == 1 => {
            ws.acc_u[id] = p.eval_fast(&ws.u[a][..n], ws.acc_u[id]);
            if plan.checked {
                ws.shadow[id] += guard::fix_sum(p, &ws.u[a][..n]);
            }
        }
        Unit::FixAccum(p) => {
            for l in 0..ni {
                gather(&ws.u[a][..n], ni, l, &mut ws.lane_u);
                let s = &mut ws.acc_u[id * ni + l];
                *s = p.eval_fast(&ws.lane_u[..n / ni], *s);
                if plan.checked {
                    ws.shadow[id * ni + l] += guard::fix_sum(p, &ws.lane_u[..n / ni]);
                }
            }
        }
        // Stepped by `accumulate` (interleaved); kept here for completeness.
        Unit::FAccum(p) if ni == 1 => ws.acc_f[id] = p.eval_fast(ws.acc_f[id], &ws.f[a][..n]),
        Unit::FAccum(p) => {
            for l in 0..ni {
                gather(&ws.f[a][..n], ni, l, &mut ws.lane_f);
                let s = &mut ws.acc_f[id * ni + l];
                *s = p.eval_fast(*s, &ws.lane_f[..n / ni]);
            }
        }
        Unit::FFixAccum(p) if ni == 1 => {
            ws.acc_u[id] = p.eval_fast(ws.acc_u[id], &ws.f[a][..n]);
            if plan.checked {
                ws.fbound[id] += guard::abs_sum(&ws.f[a][..n]);
            }
        }
        Unit::FFixAccum(p) => {
            for l in 0..ni {
                gather(&ws.f[a][..n], ni, l, &mut ws.lane_f);
                let s = &mut ws.acc_u[id * ni + l];
                *s = p.eval_fast(*s, &ws.lane_f[..n / ni]);
                if plan.checked {
                    ws.fbound[id * ni + l] += guard::abs_sum(&ws.lane_f[..n / ni]);
                }
            }
        }
    }
    // A node that ran with its clamp, or a mask: its values' bound over the block, for
    // the nodes that read it.
    if ws.refine && ws.meas[id] && bounds::measures(em, id, ws.free[id]) {
        ws.bound[id] = Some(bounds::measured(&ws.f[id][..len]));
    }
    Ok(())
}

/// One block of `ni` i-particles (`iws`, one word row per lane; a short last block repeats
/// its last particle): the i-only nodes by the reference, broadcast into their lanes of
/// the buffers, then the j blocks. `out` takes the results of the first `out.len() / nres`
/// lanes.
#[allow(clippy::too_many_arguments)]
fn one_iblock(
    em: &Emulator,
    plan: &Plan,
    ws: &mut Workspace,
    iws: &[&[u128]],
    nj: usize,
    jb: usize,
    out: &mut [u128],
    ip0: usize,
    events: &mut Vec<RangeEvent>,
    exact: &mut Vec<usize>,
) -> R {
    let nodes = &em.pipeline.nodes;
    let ni = ws.ni;
    let free = !plan.checked && bounds::enabled();
    if free {
        ws.bound.clone_from(&plan.jbound);
        for &id in &plan.per_i {
            if let Format::Float(_) = nodes[id].format {
                ws.bound[id] = Some(Bound::EMPTY);
            }
        }
    }
    for (l, iw) in iws.iter().enumerate() {
        for &id in &plan.per_i {
            let node = &nodes[id];
            let u = &em.units[id];
            let a = node.inputs.first().map_or(0, |&x| ws.ival[x]);
            let b = node.inputs.get(1).map_or(0, |&x| ws.ival[x]);
            let v = match u {
                Unit::InputI(k) => iw[*k],
                Unit::Const(c) => *c,
                _ => u.eval_ref(a, b),
            };
            ws.ival[id] = v;
            match node.format {
                Format::Float(f) => {
                    let x = f.pattern_to_value(v);
                    ws.f[id].iter_mut().skip(l).step_by(ni).for_each(|r| *r = x);
                    if let Some(b) = ws.bound[id].as_mut() {
                        b.add(x);
                    }
                }
                _ => ws.u[id]
                    .iter_mut()
                    .skip(l)
                    .step_by(ni)
                    .for_each(|r| *r = v as u64),
            }
        }
    }
    if free {
        ws.refine = bounds::free_nodes(em, &plan.per_block, &mut ws.bound, &mut ws.free)
            && bounds::plan_refine(em, &plan.per_block, &ws.free, &mut ws.meas, &mut ws.redo);
    } else {
        ws.free.fill(false);
        ws.refine = false;
    }
    let nres = em.acc_nodes.len();
    let real = out.len() / nres.max(1);
    for &id in em.acc_nodes.iter() {
        ws.acc_u[id * ni..(id + 1) * ni].fill(0);
        ws.acc_f[id * ni..(id + 1) * ni].fill(0.0);
        ws.shadow[id * ni..(id + 1) * ni].fill(0);
        ws.fbound[id * ni..(id + 1) * ni].fill(0.0);
    }
    ws.lane_ev.fill(None);
    let mut fired = take(&mut ws.fired_i);
    fired.clear();
    if plan.checked {
        scan_checks(em, plan, ws, &plan.per_i, 0, ws.mark.len(), &mut fired);
    }
    let n_fired_i = fired.len();
    let mut j0 = 0;
    while j0 < nj {
        let len = jb.min(nj - j0);
        match &plan.gate {
            Some(g) if !plan.checked => gated_block(em, plan, g, ws, j0, len)?,
            _ => {
                for &id in &plan.per_block {
                    step(em, plan, ws, id, j0, len)?;
                }
                accumulate(plan, ws, len);
            }
        }
        if plan.checked {
            fired.truncate(n_fired_i);
            scan_checks(em, plan, ws, &plan.per_block, j0 * ni, len * ni, &mut fired);
            if !fired.is_empty() {
                exact_checks(em, plan, ws, &fired, j0, len, real);
            }
        }
        j0 += len;
    }
    ws.fired_i = fired;
    if plan.checked {
        end_checks(em, ws, ni, real, nj, ip0, events, exact);
    }
    for (l, o) in out.chunks_mut(nres).enumerate() {
        for (r, &id) in em.acc_nodes.iter().enumerate() {
            o[r] = match (&em.units[id], nodes[id].format) {
                (Unit::FAccum(_), Format::Float(f)) => f.value_to_pattern(ws.acc_f[id * ni + l]),
                _ => u128::from(ws.acc_u[id * ni + l]),
            };
        }
    }
    Ok(())
}

/// A [`Gate`] gathers the kept elements of a block only when at most `1 / GATE_DENSE` of
/// them are kept; else the late nodes run over the whole block.
const GATE_DENSE: usize = 4;

/// One block of `len` j from j `j0` through a [`Gate`]: the early nodes over the whole
/// block, then the late nodes and the float accumulators over the elements where some
/// zero node is not zero, gathered in element order (so every lane's sum takes its terms
/// in j order, as over the whole block).
fn gated_block(
    em: &Emulator,
    plan: &Plan,
    g: &Gate,
    ws: &mut Workspace,
    j0: usize,
    len: usize,
) -> R {
    for &id in &g.early {
        step(em, plan, ws, id, j0, len)?;
    }
    let ni = ws.ni;
    let (n, q0) = (len * ni, j0 * ni);
    let mut keep = take(&mut ws.keep);
    let mut idx = take(&mut ws.idx);
    keep[..n].fill(0);
    for &z in &g.zero {
        keep_nonzero(src_f(plan, ws, z, q0, n), &mut keep[..n]);
    }
    let m = count_kept(&keep[..n]);
    if m > n / GATE_DENSE {
        // Many pairs kept: the late nodes over the whole block are cheaper than gathering
        // (the same values; early then late is a topological order).
        ws.keep = keep;
        ws.idx = idx;
        for &id in &g.late {
            step(em, plan, ws, id, j0, len)?;
        }
        accumulate(plan, ws, len);
        return Ok(());
    }
    idx.clear();
    idx.extend((0..n).filter(|&q| keep[q] != 0));
    ws.keep = keep;
    let mut r = Ok(());
    if m > 0 {
        gather_swap(plan, g, ws, q0, n, &idx);
        ws.compact = true;
        r = g
            .late
            .iter()
            .try_for_each(|&id| step_elems(em, plan, ws, id, j0, 0, m));
        if r.is_ok() {
            accumulate_gathered(plan, ws, &idx);
        }
        ws.compact = false;
        // The spare buffers hold the originals (per-i values are kept for the next block).
        for &x in &g.gathered {
            match plan.rep[x] {
                Rep::U => std::mem::swap(&mut ws.u[x], &mut ws.spare_u[x]),
                Rep::F => std::mem::swap(&mut ws.f[x], &mut ws.spare_f[x]),
            }
        }
    }
    ws.idx = idx;
    r
}

/// `keep[q] |= 1` where `x[q]` is not zero (the marks of a [`Gate`], as words so that the
/// loop vectorises).
fn keep_nonzero(x: &[f64], keep: &mut [u64]) {
    crate::simd::dispatch!(for (k, &v) in keep.iter_mut().zip(x) {
        *k |= u64::from(v != 0.0);
    })
}

/// The number of kept elements (marks 0 or 1).
fn count_kept(keep: &[u64]) -> usize {
    crate::simd::dispatch!(keep.iter().sum::<u64>()) as usize
}

/// The values of every gathered node of `g` at elements `idx` of its `n` from `q0`, into
/// the front of its spare buffer, which is then swapped with its own.
fn gather_swap(plan: &Plan, g: &Gate, ws: &mut Workspace, q0: usize, n: usize, idx: &[usize]) {
    for &x in &g.gathered {
        match plan.rep[x] {
            Rep::U => {
                let mut c = take(&mut ws.spare_u[x]);
                let src = src_u(plan, ws, x, q0, n);
                for (d, &q) in c.iter_mut().zip(idx) {
                    *d = src[q];
                }
                ws.spare_u[x] = std::mem::replace(&mut ws.u[x], c);
            }
            Rep::F => {
                let mut c = take(&mut ws.spare_f[x]);
                let src = src_f(plan, ws, x, q0, n);
                for (d, &q) in c.iter_mut().zip(idx) {
                    *d = src[q];
                }
                ws.spare_f[x] = std::mem::replace(&mut ws.f[x], c);
            }
        }
    }
}

/// The float accumulators over gathered elements: the term of element `idx[k]` (in the
/// front of the input's buffer) to the sum of its lane, in order; the same steps as
/// [`accumulate`] takes for those terms.
fn accumulate_gathered(plan: &Plan, ws: &mut Workspace, idx: &[usize]) {
    let ni = ws.ni;
    for g in &plan.acc_groups {
        let lvl = if g.full {
            fast::LVL_FULL
        } else {
            fast::LVL_NONE
        };
        for (&id, &x) in g.ids.iter().zip(&g.inputs) {
            let acc = &mut ws.acc_f[id * ni..(id + 1) * ni];
            for (&v, &q) in ws.f[x].iter().zip(idx) {
                let s = &mut acc[q % ni];
                *s = fast::add1(*s, v, &g.k, lvl, g.k.rne);
            }
        }
    }
}

/// The end-of-sum checks of the `real` lanes of an i block (first i `ip0`) without a pair
/// event, and the lanes' events into `events`. A float-to-fix sum whose bound reaches its
/// range is left to the reference: its i goes to `exact`.
#[allow(clippy::too_many_arguments)]
fn end_checks(
    em: &Emulator,
    ws: &Workspace,
    ni: usize,
    real: usize,
    nj: usize,
    ip0: usize,
    events: &mut Vec<RangeEvent>,
    exact: &mut Vec<usize>,
) {
    for l in 0..real {
        if let Some(e) = ws.lane_ev[l] {
            events.push(RangeEvent { i: ip0 + l, ..e });
            continue;
        }
        let unsure = em.acc_nodes.iter().any(|&id| match &em.units[id] {
            Unit::FFixAccum(p) => guard::ffix_may_overflow(p, ws.fbound[id * ni + l], nj),
            _ => false,
        });
        if unsure {
            exact.push(ip0 + l);
            continue;
        }
        let ev = em.acc_nodes.iter().find_map(|&id| {
            let acc = match &em.units[id] {
                Unit::FAccum(_) => Val::F(ws.acc_f[id * ni + l]),
                Unit::FFixAccum(_) => return None,
                _ => Val::U(ws.acc_u[id * ni + l]),
            };
            guard::end_event(em, id, ws.shadow[id * ni + l], acc).map(|kind| RangeEvent {
                i: ip0 + l,
                j: None,
                node: id,
                kind,
            })
        });
        events.extend(ev);
    }
}

/// The range checks of nodes `ids` over `n` elements from element `q0` of the run,
/// OR-reduced over the block (one pass per checked node, all in one frame compiled for
/// the processor's level); the nodes whose check fired are appended to `fired`.
fn scan_checks(
    em: &Emulator,
    plan: &Plan,
    ws: &Workspace,
    ids: &[usize],
    q0: usize,
    n: usize,
    fired: &mut Vec<usize>,
) {
    crate::simd::dispatch512!(scan_loop(em, plan, ws, ids, q0, n, fired))
}

#[inline(always)]
fn scan_loop(
    em: &Emulator,
    plan: &Plan,
    ws: &Workspace,
    ids: &[usize],
    q0: usize,
    n: usize,
    fired: &mut Vec<usize>,
) {
    for &id in ids {
        let c = &em.checks[id];
        if *c == guard::Check::None || matches!(em.units[id], Unit::FAccum(_)) {
            continue;
        }
        let t = guard::target(em, id);
        let hit = match (plan.rep[t], c, ws.maxhit[t]) {
            // Found by the node's own loop over this block (`step`; per-i nodes are not
            // stepped and keep `None`); test builds compare with the scan.
            (_, guard::Check::FloatMax { .. }, Some(hit)) if t == id => {
                debug_assert_eq!(hit, c.any_f_in(src_f(plan, ws, t, q0, n)), "node {id}");
                hit
            }
            (Rep::U, _, _) => c.any_u_in(src_u(plan, ws, t, q0, n)),
            (Rep::F, _, _) => c.any_f_in(src_f(plan, ws, t, q0, n)),
        };
        if hit || flush_any(em, plan, ws, id, q0, n) {
            fired.push(id);
        }
    }
}

/// The inputs of float node `id` over the block (the second is the first for one-input
/// nodes).
#[inline(always)]
fn float_inputs<'a>(
    em: &Emulator,
    plan: &'a Plan,
    ws: &'a Workspace,
    id: usize,
    q0: usize,
    n: usize,
) -> (&'a [f64], &'a [f64]) {
    let ins = &em.pipeline.nodes[id].inputs;
    let a = ins.first().map_or(&[][..], |&x| src_f(plan, ws, x, q0, n));
    let b = ins.get(1).map_or(a, |&x| src_f(plan, ws, x, q0, n));
    (a, b)
}

/// Whether some element of the block is a flush to zero at node `id` (`guard::Flush`).
#[inline(always)]
fn flush_any(em: &Emulator, plan: &Plan, ws: &Workspace, id: usize, q0: usize, n: usize) -> bool {
    let fl = em.checks[id].flush();
    if fl == guard::Flush::Never {
        return false;
    }
    let (a, b) = float_inputs(em, plan, ws, id, q0, n);
    fl.any(src_f(plan, ws, id, q0, n), a, b)
}

/// A block where some check fired (`fired`): the elements where one fired are checked
/// exactly by `guard::pair_event`, in j order, from the block buffers; the first event of
/// each of the `real` lanes is kept.
fn exact_checks(
    em: &Emulator,
    plan: &Plan,
    ws: &mut Workspace,
    fired: &[usize],
    j0: usize,
    len: usize,
    real: usize,
) {
    let ni = ws.ni;
    let (n, q0) = (len * ni, j0 * ni);
    let mut mark = take(&mut ws.mark);
    let mut taint = take(&mut ws.taint);
    mark[..n].fill(false);
    for &id in fired {
        let c = &em.checks[id];
        let t = guard::target(em, id);
        match plan.rep[t] {
            Rep::U => {
                for (m, &x) in mark.iter_mut().zip(src_u(plan, ws, t, q0, n)) {
                    *m |= c.hit_u(x);
                }
            }
            Rep::F => {
                for (m, &x) in mark.iter_mut().zip(src_f(plan, ws, t, q0, n)) {
                    *m |= c.hit_f(x);
                }
                let fl = c.flush();
                if fl != guard::Flush::Never {
                    let (a, b) = float_inputs(em, plan, ws, id, q0, n);
                    let z = src_f(plan, ws, id, q0, n);
                    for k in 0..n {
                        mark[k] |= fl.flushed(z[k], a[k], b[k]);
                    }
                }
            }
        }
    }
    for idx in (0..n).filter(|&k| mark[k]) {
        let (e, l) = (idx / ni, idx % ni);
        if l >= real || ws.lane_ev[l].is_some() {
            continue;
        }
        let value = |id: usize| match plan.rep[id] {
            Rep::U => Val::U(src_u(plan, ws, id, q0, n)[idx]),
            Rep::F => Val::F(src_f(plan, ws, id, q0, n)[idx]),
        };
        ws.lane_ev[l] = guard::pair_event(em, value, &mut taint).map(|(node, kind)| RangeEvent {
            i: 0,
            j: Some(j0 + e),
            node,
            kind,
        });
    }
    ws.mark = mark;
    ws.taint = taint;
}

/// The fast evaluator: the narrow one ([`super::narrow`]) for the integer pipelines that
/// qualify, else the general one over `u64` and `f64` buffers.
pub(super) fn run_fast(
    em: &Emulator,
    i: &DeviceWords,
    j: &DeviceWords,
    threads: usize,
    block: usize,
    checked: bool,
) -> Result<(Vec<u128>, Vec<RangeEvent>), EmuError> {
    let nres = em.acc_nodes.len();
    if i.n == 0 || nres == 0 {
        return Ok((vec![0u128; i.n * nres], Vec::new()));
    }
    let fj = prepare_fast(em, j, block, checked);
    // The workspaces of the call's chunks (a thread runs several, `over_chunks`).
    let pool = WsPool::default();
    run_prepared(em, &fj, i, j, threads, Some(&pool))
}

/// What the fast evaluator makes of one j-set, for any number of i-particles: the plan
/// (the j words decoded into columns) and the block lengths. [`run_fast`] makes one per
/// call; `super::prepared` keeps one per j-memory load.
// One per call or per j-memory load: the size of the small variant does not matter.
#[allow(clippy::large_enum_variant)]
pub(super) enum FastJ {
    /// The 32-bit plan of a qualifying integer pipeline (`narrow`).
    Narrow {
        nar: narrow::Narrow,
        /// Elements per `u32` block buffer.
        block: usize,
        checked: bool,
    },
    /// The general plan.
    General {
        plan: Plan,
        /// j per block with [`Plan::lanes`] lanes, and with one.
        jb_lanes: usize,
        jb_one: usize,
    },
}

/// The [`FastJ`] of `j` (`block`: the evaluator's block, not 0).
pub(super) fn prepare_fast(em: &Emulator, j: &DeviceWords, block: usize, checked: bool) -> FastJ {
    if let Some(nar) = narrow::Narrow::new(em, j) {
        // `u32` buffers: twice the elements of a `u64` block in the same bytes (and no
        // longer than the run: a huge `block` must not allocate huge buffers).
        let block = block.saturating_mul(2).min(j.n.max(1));
        return FastJ::Narrow {
            nar,
            block,
            checked,
        };
    }
    let mut plan = plan(em, j);
    plan.checked = checked;
    // `block` j per block, but no more than `block` buffer elements over the lanes.
    let nj1 = j.n.max(1);
    let jb_lanes = (block / plan.lanes).clamp(1, nj1);
    let jb_one = block.clamp(1, nj1);
    FastJ::General {
        plan,
        jb_lanes,
        jb_one,
    }
}

/// One thread's buffers for a [`FastJ`], kept between calls by `super::prepared`.
// A pool holds one per thread: the size of the small variant does not matter.
#[allow(clippy::large_enum_variant)]
pub(super) enum FastWs {
    Narrow(narrow::Ws),
    General {
        lanes: Option<Workspace>,
        one: Option<Workspace>,
    },
}

/// A pool of [`FastWs`], one taken per thread range of a call and given back after it.
pub(super) type WsPool = std::sync::Mutex<Vec<FastWs>>;

/// A workspace from `pool` (any one: they are all of the same plan), or a new one.
fn take_ws(pool: Option<&WsPool>, make: impl FnOnce() -> FastWs) -> FastWs {
    pool.and_then(|p| p.lock().ok().and_then(|mut v| v.pop()))
        .unwrap_or_else(make)
}

/// Gives `ws` back to `pool` (dropped without one).
fn give_ws(pool: Option<&WsPool>, ws: FastWs) {
    if let Some(mut v) = pool.and_then(|p| p.lock().ok()) {
        v.push(ws);
    }
}

/// Runs the i-particles `i` over the prepared j-set `fj` of `j` (the words it was made
/// from) on up to `threads` threads, with the workspaces of `pool` when given.
pub(super) fn run_prepared(
    em: &Emulator,
    fj: &FastJ,
    i: &DeviceWords,
    j: &DeviceWords,
    threads: usize,
    pool: Option<&WsPool>,
) -> Result<(Vec<u128>, Vec<RangeEvent>), EmuError> {
    let nres = em.acc_nodes.len();
    let mut out = vec![0u128; i.n * nres];
    if i.n == 0 || nres == 0 {
        return Ok((out, Vec::new()));
    }
    let row = |ip: usize| &i.words[ip * i.per_particle..(ip + 1) * i.per_particle];
    let result = match fj {
        FastJ::Narrow {
            nar,
            block,
            checked,
        } => {
            let (block, checked) = (*block, *checked);
            // The per-pipeline loop where there is one (AVX2 runs of the shipped integer
            // pipelines, `super::fused`; in checked runs the hand-written `gravity_g5`
            // kernel only, in its checking form); its threads use this thread's level.
            let fused = super::fused::Fused::new(em, j, checked);
            over_chunks(i.n, nres, threads, &mut out, |first, out| {
                let mut events = Vec::new();
                let mut ws = match take_ws(pool, || {
                    FastWs::Narrow(narrow::Ws::new(nar, em, block, checked))
                }) {
                    FastWs::Narrow(ws) => ws,
                    FastWs::General { .. } => narrow::Ws::new(nar, em, block, checked),
                };
                for (k, o) in out.chunks_mut(nres).enumerate() {
                    let ip = first + k;
                    let f = fused.as_ref();
                    events.extend(narrow::one_i(nar, em, &mut ws, row(ip), j.n, o, ip, f));
                }
                give_ws(pool, FastWs::Narrow(ws));
                Ok(events)
            })
        }
        FastJ::General {
            plan,
            jb_lanes,
            jb_one,
        } => {
            let (jb_lanes, jb_one) = (*jb_lanes, *jb_one);
            let lanes = plan.lanes;
            let unit = split_unit(lanes, i.n);
            over_chunks(i.n, nres * unit, threads, &mut out, |first, out| {
                let mut events = Vec::new();
                let mut exact = Vec::new();
                let (mut ws_lanes, mut ws_one) = match take_ws(pool, || FastWs::General {
                    lanes: None,
                    one: None,
                }) {
                    FastWs::General { lanes, one } => (lanes, one),
                    FastWs::Narrow(_) => (None, None),
                };
                let mut iws: Vec<&[u128]> = Vec::with_capacity(lanes);
                let m = out.len() / nres;
                let mut k = 0;
                let mut r = Ok(());
                while k < m {
                    let ni = lanes_for(lanes, m - k);
                    let real = ni.min(m - k);
                    let (ws, jb) = if ni == 1 {
                        let ws = ws_one.get_or_insert_with(|| Workspace::new(plan, jb_one, 1));
                        (ws, jb_one)
                    } else {
                        let ws =
                            ws_lanes.get_or_insert_with(|| Workspace::new(plan, jb_lanes * ni, ni));
                        (ws, jb_lanes)
                    };
                    let ip0 = first + k;
                    iws.clear();
                    iws.extend((0..ni).map(|l| row(ip0 + l.min(real - 1))));
                    r = one_iblock(
                        em,
                        plan,
                        ws,
                        &iws,
                        j.n,
                        jb,
                        &mut out[k * nres..(k + real) * nres],
                        ip0,
                        &mut events,
                        &mut exact,
                    );
                    if r.is_err() {
                        break;
                    }
                    k += real;
                }
                // A workspace an error left half way through a block is not given back.
                if r.is_ok() {
                    give_ws(
                        pool,
                        FastWs::General {
                            lanes: ws_lanes,
                            one: ws_one,
                        },
                    );
                }
                r?;
                // The i-particles whose float-to-fix sums may have overflowed: their event
                // from the reference, on that particle alone (rare: a sum of magnitudes
                // near the range).
                for &ip in &exact {
                    let one = DeviceWords {
                        n: 1,
                        per_particle: i.per_particle,
                        words: row(ip).to_vec(),
                    };
                    let (_, ev) = run_reference(em, &one, j, true);
                    events.extend(ev.into_iter().map(|e| RangeEvent { i: ip, ..e }));
                }
                if !exact.is_empty() {
                    events.sort_by_key(|e| e.i);
                }
                Ok(events)
            })
        }
    };
    let events = result.map_err(|e| EmuError::Internal(e.to_string()))?;
    Ok((out, events))
}

/// Fewest i-particles a block of [`LANES`] lanes is run for: a shorter rest of a range
/// runs one particle at a time (one lane). With `LANES` lanes every node's work is per
/// lane, real or repeated; with one lane the float accumulators step as scalar chains,
/// slower per particle, but nothing is repeated. Measured with the `emulator` benchmark
/// (`sph_density` NMAN 16, one thread, every particle run with one lane): 33.8 against
/// 42.3 M/s with lanes when every pair is summed, so lanes pay from 8 / 1.25 = 6.4
/// particles on; where most pairs lie beyond 2h (the benchmark's set, [`Gate`]) one lane
/// is as fast (59 M/s both), so the choice is made for the dense case.
const MIN_LANES_FILLED: usize = 7;

/// The lanes to run the next block with, of a plan of `lanes` lanes, when `rest`
/// particles of the range are left.
fn lanes_for(lanes: usize, rest: usize) -> usize {
    if lanes > 1 && rest >= MIN_LANES_FILLED.min(lanes) {
        lanes
    } else {
        1
    }
}

/// The particles per unit of the thread split of `n` i-particles, with a plan of `lanes`
/// lanes: threads take whole blocks of lanes (so never more threads than blocks); a run
/// shorter than one block is split by particle, each range then running one lane.
fn split_unit(lanes: usize, n: usize) -> usize {
    if n >= lanes { lanes } else { 1 }
}

/// Chunks of i per thread of [`over_chunks`] (at most: a chunk is at least one unit).
const CHUNKS_PER_THREAD: usize = 4;

/// Runs `run_range(first, out)` over contiguous chunks of the `n` i-particles on up to
/// `threads` threads (`out`: the result words of all of them, the same number per
/// particle), and gathers the range events of all chunks in i order. `group` result words
/// are one unit of work (one i-particle, or one block of lanes): every chunk is whole
/// units. There are up to [`CHUNKS_PER_THREAD`] chunks per thread, which the threads take
/// one after another from a queue, the calling thread one of them and the others tasks
/// on rayon's global pool: a thread that the machine holds back (a shared machine)
/// leaves its chunks to the others instead of holding up the call. The results do
/// not depend on the split (every i-particle is computed on its own). A panicking chunk
/// fails the call with an error.
fn over_chunks(
    n: usize,
    group: usize,
    threads: usize,
    out: &mut [u128],
    run_range: impl Fn(usize, &mut [u128]) -> crate::Result<Vec<RangeEvent>> + Sync,
) -> crate::Result<Vec<RangeEvent>> {
    let nres = out.len() / n.max(1);
    let per_group = (group / nres.max(1)).max(1);
    let groups = n.div_ceil(per_group);
    let threads = threads.clamp(1, groups.max(1));
    if threads == 1 {
        return run_range(0, out);
    }
    let chunks = groups.min(threads * CHUNKS_PER_THREAD);
    let per_chunk = groups.div_ceil(chunks) * per_group;
    let queue = std::sync::Mutex::new(out.chunks_mut(per_chunk * nres).enumerate());
    let done = std::sync::Mutex::new(Vec::new());
    let work = || {
        loop {
            let next = match queue.lock() {
                Ok(mut q) => q.next(),
                Err(_) => None,
            };
            let Some((k, o)) = next else {
                break;
            };
            let r = run_range(k * per_chunk, o);
            if let Ok(mut d) = done.lock() {
                d.push((k, r));
            }
        }
    };
    // The other workers are tasks on rayon's pool: its threads sleep between calls and
    // wake at once, where a thread spawned per call starts late on a loaded machine (the
    // scheduler's debit of new tasks) and pays its stack's mapping. A panic in a chunk
    // (on any thread) is a failed call: the chunk is missing from `done`.
    let guarded = || {
        let _ = std::panic::catch_unwind(std::panic::AssertUnwindSafe(&work));
    };
    rayon::in_place_scope(|s| {
        for _ in 1..threads {
            s.spawn(|_| guarded());
        }
        guarded();
    });
    let mut done = done.into_inner().unwrap_or_default();
    let total = n.div_ceil(per_chunk);
    if done.len() != total {
        return Err(crate::Error::InvalidParameter {
            primitive: "emulator",
            reason: "a worker thread panicked".into(),
        });
    }
    done.sort_by_key(|(k, _)| *k);
    let mut all = Vec::new();
    for (_, r) in done {
        all.extend(r?);
    }
    Ok(all)
}

#[cfg(test)]
mod split_tests {
    use super::*;
    use std::sync::Mutex;

    /// The chunks of the thread split cover the run in order, each starting at a multiple
    /// of the unit (whole blocks of lanes), never more of them than [`CHUNKS_PER_THREAD`]
    /// per thread or units; a run shorter than a block of lanes is split by particle.
    #[test]
    fn thread_ranges_are_whole_blocks() {
        let nres = 2;
        for n in 1..=40 {
            for threads in 1..=4 {
                let unit = split_unit(LANES, n);
                assert_eq!(unit, if n >= LANES { LANES } else { 1 });
                let ranges = Mutex::new(Vec::new());
                let mut out = vec![0u128; n * nres];
                let r = over_chunks(n, nres * unit, threads, &mut out, |first, o| {
                    ranges
                        .lock()
                        .map_err(|_| crate::Error::InvalidParameter {
                            primitive: "test",
                            reason: "poisoned".into(),
                        })?
                        .push((first, o.len() / nres));
                    o.fill(first as u128 + 1);
                    Ok(Vec::new())
                });
                assert!(r.is_ok());
                let mut ranges = ranges.into_inner().unwrap_or_default();
                ranges.sort();
                let units = n.div_ceil(unit);
                assert!(
                    !ranges.is_empty() && ranges.len() <= (threads * CHUNKS_PER_THREAD).min(units)
                );
                if threads > 1 && units > 1 {
                    assert!(ranges.len() > 1, "n {n}, threads {threads}: {ranges:?}");
                }
                let mut next = 0;
                for &(first, len) in &ranges {
                    assert_eq!(first, next, "n {n}, threads {threads}: {ranges:?}");
                    assert_eq!(first % unit, 0, "n {n}, threads {threads}: {ranges:?}");
                    assert!(len > 0);
                    for w in &out[first * nres..(first + len) * nres] {
                        assert_eq!(*w, first as u128 + 1);
                    }
                    next = first + len;
                }
                assert_eq!(next, n);
            }
        }
    }

    /// Events come back in i order whichever thread ran which chunk, and a chunk that
    /// panics fails the call (on the calling thread or another).
    #[test]
    fn chunk_events_in_order_and_panics_fail() {
        let n = 64;
        for threads in 1..=3 {
            let mut out = vec![0u128; n];
            let ev = over_chunks(n, 1, threads, &mut out, |first, o| {
                Ok((first..first + o.len())
                    .map(|i| RangeEvent {
                        i,
                        j: None,
                        node: 0,
                        kind: guard::RangeKind::FixConversionOverflow,
                    })
                    .collect())
            })
            .expect("no chunk fails");
            let is: Vec<usize> = ev.iter().map(|e| e.i).collect();
            assert_eq!(is, (0..n).collect::<Vec<_>>(), "threads {threads}");
            // (One thread runs the range on the caller, unguarded, as before.)
            if threads == 1 {
                continue;
            }
            for bad in [0, n - 1] {
                let r = over_chunks(n, 1, threads, &mut out, |first, o| {
                    if (first..first + o.len()).contains(&bad) {
                        panic!("chunk with {bad}");
                    }
                    Ok(Vec::new())
                });
                assert!(r.is_err(), "threads {threads}, bad {bad}");
            }
        }
    }

    /// Blocks of lanes only for a rest of at least [`MIN_LANES_FILLED`] particles; a plan
    /// of one lane always runs one.
    #[test]
    fn lanes_for_short_rests() {
        for rest in 1..=20 {
            let want = if rest >= MIN_LANES_FILLED { LANES } else { 1 };
            assert_eq!(lanes_for(LANES, rest), want, "rest {rest}");
            assert_eq!(lanes_for(1, rest), 1);
        }
    }
}

#[cfg(test)]
mod gate_tests {
    use super::*;

    fn emulator(name: &str, macros: &[(&str, &str)]) -> Emulator {
        let path = format!(
            "{}/../bitstreams/pgdl/{name}.pgdl",
            env!("CARGO_MANIFEST_DIR")
        );
        let p = crate::pgdl::parse_file_with(path, macros);
        let p = p.unwrap_or_else(|e| panic!("{}", e.render()));
        Emulator::new(&p).unwrap_or_else(|e| panic!("{e}"))
    }

    fn names(em: &Emulator, ids: &[usize]) -> Vec<String> {
        ids.iter().map(|&id| em.pipeline.nodes[id].name()).collect()
    }

    /// sph_density: the kernel tables and the neighbour mask are the zero nodes; the
    /// products after the kernel (and the velocity terms) run only where they are not
    /// zero, the separations and h_ij before it over every pair.
    #[test]
    fn sph_density_gate() {
        let em = emulator("sph_density", &[]);
        let j = DeviceWords {
            n: 0,
            per_particle: 0,
            words: Vec::new(),
        };
        let plan = plan(&em, &j);
        let g = plan.gate.as_ref().map(|g| {
            (
                names(&em, &g.zero),
                names(&em, &g.early),
                names(&em, &g.late),
            )
        });
        let (zero, early, late) = g.unwrap_or_default();
        assert_eq!(zero, ["w", "dw", "nb"]);
        for n in ["q2", "hinv", "r2"] {
            assert!(early.iter().any(|e| e == n), "{n} not early: {early:?}");
        }
        for n in ["mw", "mgw", "vdotr", "frx", "mh3"] {
            assert!(late.iter().any(|e| e == n), "{n} not late: {late:?}");
        }
    }

    /// A pipeline with a fixed-point accumulator gets no gate.
    #[test]
    fn no_gate_with_fixed_point_sums() {
        let em = emulator("gravity_g5", &[]);
        let j = DeviceWords {
            n: 0,
            per_particle: 0,
            words: Vec::new(),
        };
        assert!(plan(&em, &j).gate.is_none());
    }
}
