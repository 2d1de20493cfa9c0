//! The fused path: for each shipped integer pipeline, one loop per i-particle over the j
//! in groups of 8, every unit of the pipeline applied to the same 8 pairs with the
//! intermediate values in AVX2 registers (the narrow evaluator instead runs each unit
//! over a block of j and keeps its outputs in buffers). PGR itself generated a C emulator
//! per pipeline; this is the same idea for the emulator's AVX2 level.
//!
//! # Generation
//!
//! The loops are Rust source generated from the pipelines by [`emit`] (from the node
//! kinds and their wiring; the units' constants and tables are read at run time from the
//! emulator's units) and committed as `generated.rs`; the test `generated_is_current`
//! compiles every shipped `.pgdl`, emits again and fails when the file differs
//! (`PGR_REGENERATE=1` rewrites it). A pipeline is fused when its [`signature`] (node
//! kinds, operations and wiring, the accumulators' order) equals the signature a kernel
//! was generated from, so an edited pipeline falls back to the narrow evaluator instead
//! of running a stale kernel; any other PGDL runs the narrow or general evaluators as
//! before, and those stay the reference twins.
//!
//! # Scope
//!
//! * The pipelines the narrow evaluator takes whose per-block units all have an 8-lane
//!   step in `lanes_avx2` (fixed-point add/sub, log mul/div/sdiv, shift, expadd, the two
//!   log adders, `ftol`, and an `ltof` read only by a fixed-point accumulator, PGR's
//!   truncating shift): `gravity_g5` and `gravity_lns17`. `gravity_g5u` (the rounding
//!   `ltof`) is not fused.
//! * Unchecked runs ([`Emulator::run_words`], which the mock device and the runtime use)
//!   on the AVX2 level only. Checked runs (the range report) keep the narrow evaluator; on
//!   the AVX-512 level the narrow evaluator's 16-lane gathers run (the fused loops are
//!   8-lane AVX2 code; no AVX-512 machine was at hand to compare them).
//! * The j beyond the last full group of 8 run through the narrow evaluator, onto the
//!   same accumulators (their wrapping sums are associative).
//!
//! # The hand-written `gravity_g5` kernel
//!
//! [`g5`] is a kernel written by hand for `gravity_g5` as shipped, with its widths as
//! constants and no table read from memory; it is on by default (`PGR_G5=0` or
//! [`g5::set_enabled`] turns it off) and runs 1.74 - 1.79 times the narrow evaluator's
//! speed. The generated kernels below stay opt-in.
//!
//! # Measured: the generated kernels not faster on AVX2 (Zen), so off by default
//!
//! On the development machine (AMD EPYC, AVX2 only; `cargo bench -p pgr --bench
//! emulator`, rows `gravity_g5` and `gravity_g5 node by node` of one run) the fused
//! kernel ran 0.58 times the narrow evaluator's speed with the table-driven steps as
//! out-of-line methods (vectors passed through memory), 0.88 with them inlined, 1.01 with
//! two groups of 8 j per iteration (the shipped form) and 0.62 with four (spills). A
//! profile (`perf record -e cpu-clock`) shows why: 77 % of the narrow evaluator's
//! `gravity_g5` time is in its three table-driven units, ten gathers per 8 pairs (3
//! `ftol`, 3 log adders, 4 `ltof` + accumulator), whose latency the short
//! independent iterations of a per-unit loop overlap; the fused body is a chain five
//! gathers deep, hundreds of instructions long, with its constants and live values
//! spilled, and buffers between nodes (all in L1) were never the cost. So the fused path
//! is opt-in: [`set_enabled`] or `PGR_FUSED=1` turns it on (tests and the benchmark
//! compare both), and the default stays the narrow evaluator. It may pay on a processor
//! with cheaper gathers (AVX-512 machines; not measured here).

#![allow(unsafe_code)]

use super::bind::Unit;
use super::switch::Switch;
use super::{DeviceWords, Emulator};
use crate::prim::fix::AddSub;
use crate::prim::log::MulDiv;

pub mod g5;
#[cfg(target_arch = "x86_64")]
#[rustfmt::skip]
mod generated;
#[cfg(target_arch = "x86_64")]
mod rt;

/// Off unless `PGR_FUSED=1`.
static ENABLED: Switch = Switch::new("PGR_FUSED", false);

/// Turns the fused path on or off for every later run in this process (it is off unless
/// `PGR_FUSED=1` is set: see the module docs for why); for benchmarks and tests that
/// compare it with the narrow evaluator.
pub fn set_enabled(on: bool) {
    ENABLED.set(on);
}

/// Whether the fused path is on ([`set_enabled`], else `PGR_FUSED=1`).
pub fn enabled() -> bool {
    ENABLED.get()
}

/// The name of the generated kernel this emulator's pipeline matches, if any.
pub fn kernel_name(em: &Emulator) -> Option<&'static str> {
    #[cfg(target_arch = "x86_64")]
    {
        em.fused.map(|k| generated::KERNELS[k].0)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = em;
        None
    }
}

/// The index of the generated kernel of `em`'s pipeline (the one whose signature it
/// has), computed once when the emulator is built.
pub(super) fn find(em: &Emulator) -> Option<usize> {
    #[cfg(target_arch = "x86_64")]
    {
        let sig = signature(em)?;
        generated::KERNELS.iter().position(|k| k.1 == sig)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = em;
        None
    }
}

/// A fused run prepared for one call: the kernel, the units' lane constants and the j
/// columns.
pub(super) struct Fused<'a> {
    #[cfg(target_arch = "x86_64")]
    inner: rt::Prepared<'a>,
    #[cfg(not(target_arch = "x86_64"))]
    _em: &'a Emulator,
}

impl<'a> Fused<'a> {
    /// The fused run of `em` on `j`, when this thread's level is AVX2 and either the
    /// pipeline is `gravity_g5` with its hand-written kernel on ([`g5`]) or it has a
    /// generated kernel, the generated kernels are on and the run is unchecked; on the
    /// AVX-512 level, the hand-written kernel when [`g5::on_avx512`]. A range-checked run
    /// (`checked`) takes the hand-written kernel only, in its checking form, and only
    /// where the pipeline's checks have the shape it checks.
    pub(super) fn new(em: &'a Emulator, j: &DeviceWords, checked: bool) -> Option<Fused<'a>> {
        #[cfg(target_arch = "x86_64")]
        {
            let g5 = em
                .g5
                .as_ref()
                .filter(|g| g5::enabled() && (!checked || g.checkable()));
            if checked && g5.is_none() {
                return None;
            }
            let t = match crate::simd::tokens() {
                crate::simd::Tokens::Avx2(t) => t,
                // The hand-written kernel (AVX2 code) on the AVX-512 level only when asked.
                crate::simd::Tokens::Avx512(t) if g5.is_some() && g5::on_avx512() => t.avx2(),
                _ => return None,
            };
            if g5.is_none() && !enabled() {
                return None;
            }
            rt::Prepared::new(t, em, em.fused?, g5, j, checked).map(|inner| Fused { inner })
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            let _ = (em, j, checked);
            None
        }
    }

    /// Runs the kernel for one i-particle (the i-only node values `ival`, by node id)
    /// over the first `nj / 8 * 8` j; adds the accumulators' sums (masked to their
    /// widths) to `sums` (in the order of the emulator's results) and returns the number
    /// of j done, and whether the range checks are idle on them (always, unchecked;
    /// in a checked run, where not, the sums are not to be used: the caller runs the
    /// i-particle through the checked loops instead).
    pub(super) fn run(&self, ival: &[u128], sums: &mut [u64]) -> (usize, bool) {
        #[cfg(target_arch = "x86_64")]
        {
            self.inner.run(ival, sums)
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            let _ = (ival, sums);
            (0, true)
        }
    }
}

/// Which nodes depend on j (j inputs, accumulators and everything reading them).
fn dep_j(em: &Emulator) -> Vec<bool> {
    let mut d = vec![false; em.pipeline.nodes.len()];
    for (id, node) in em.pipeline.nodes.iter().enumerate() {
        d[id] = match &em.units[id] {
            Unit::InputJ(_) => true,
            Unit::InputI(_) | Unit::Const(_) => false,
            u if u.is_accumulator() => true,
            _ => node.inputs.iter().any(|&x| d[x]),
        };
    }
    d
}

/// The lane kind of a per-block unit, as the generated code names its step (`None`: no
/// 8-lane step).
fn kind(u: &Unit) -> Option<String> {
    Some(match u {
        Unit::InputJ(k) => format!("j{k}"),
        Unit::FixAddSub(p) => match p.op() {
            AddSub::Add => "fix_add".into(),
            AddSub::Sub => "fix_sub".into(),
        },
        Unit::LogMulDiv(p) => match p.op() {
            MulDiv::Mul => "log_mul".into(),
            MulDiv::Div => "log_div".into(),
            MulDiv::Sdiv => "log_sdiv".into(),
        },
        Unit::LogShift(_) => "log_shift".into(),
        Unit::LogExpAdd(_) => "log_expadd".into(),
        Unit::LogAdd(_) => "log_add".into(),
        Unit::LogAddItp(_) => "log_add_itp".into(),
        Unit::FtoL(_) => "ftol".into(),
        Unit::LtoF(_) => "ltof".into(),
        Unit::FixAccum(_) => "fix_accum".into(),
        _ => return None,
    })
}

/// The structure the generated code relies on, one line per node: an i-only node (its
/// value comes from the per-i-particle evaluation) or a per-block node's kind and inputs;
/// then the accumulators of the results in order. `None` where the pipeline has a
/// per-block unit without an 8-lane step, an `ltof` not read by exactly one accumulator,
/// an accumulator not fed by an `ltof`, or a node reading an accumulator.
pub fn signature(em: &Emulator) -> Option<String> {
    let nodes = &em.pipeline.nodes;
    let dj = dep_j(em);
    let readers = |id: usize| -> Vec<usize> {
        (0..nodes.len())
            .filter(|&r| nodes[r].inputs.contains(&id))
            .collect()
    };
    let mut s = String::new();
    for (id, node) in nodes.iter().enumerate() {
        let u = &em.units[id];
        if node.inputs.iter().any(|&x| em.units[x].is_accumulator()) {
            return None;
        }
        if !dj[id] {
            s.push_str(&format!("{id} i\n"));
            continue;
        }
        let k = kind(u)?;
        match u {
            Unit::LtoF(_) => match readers(id)[..] {
                [r] if matches!(em.units[r], Unit::FixAccum(_)) => {}
                _ => return None,
            },
            Unit::FixAccum(_) => {
                let &[a] = &node.inputs[..] else { return None };
                if !matches!(em.units[a], Unit::LtoF(_)) {
                    return None;
                }
            }
            _ => {}
        }
        s.push_str(&format!("{id} {k} {:?}\n", node.inputs));
    }
    if em
        .acc_nodes
        .iter()
        .any(|&a| !matches!(em.units[a], Unit::FixAccum(_)))
    {
        return None;
    }
    s.push_str(&format!("acc {:?}\n", em.acc_nodes));
    Some(s)
}

/// The Rust source of the fused kernel of `em`'s pipeline, a function `name` (see the
/// module docs), or `None` when the pipeline cannot be fused ([`signature`]).
pub fn emit(em: &Emulator, name: &str) -> Option<String> {
    let sig = signature(em)?;
    let nodes = &em.pipeline.nodes;
    let dj = dep_j(em);
    let mut pre = String::new();
    let mut body = String::new();
    let mut post = String::new();
    let v = |x: usize| {
        if dj[x] {
            format!("v{x}")
        } else {
            format!("i{x}")
        }
    };
    let mut broadcast = vec![false; nodes.len()];
    for (id, node) in nodes.iter().enumerate() {
        if !dj[id] {
            continue;
        }
        for &x in &node.inputs {
            if !dj[x] && !broadcast[x] {
                broadcast[x] = true;
                pre.push_str(&format!("    let i{x} = bcast(ival, {x});\n"));
            }
        }
        let a = node.inputs.first().map_or(String::new(), |&x| v(x));
        let b = node.inputs.get(1).map_or(String::new(), |&x| v(x));
        let k = kind(&em.units[id])?;
        let lanes = |variant: &str| {
            format!(
                "    let Some(Lanes::{variant}(u{id})) = u.get({id}) else {{\n        return false;\n    }};\n"
            )
        };
        let line = match k.as_str() {
            "fix_add" | "fix_sub" => {
                pre.push_str(&lanes("Fix"));
                let op = &k[4..];
                format!("        let v{id} = u{id}.{op}({a}, {b});\n")
            }
            "log_mul" | "log_div" | "log_sdiv" => {
                pre.push_str(&lanes("MulDiv"));
                let op = &k[4..];
                format!("        let v{id} = u{id}.{op}({a}, {b});\n")
            }
            "log_shift" => {
                pre.push_str(&lanes("Shift"));
                format!("        let v{id} = shift_step!(u{id}, {a});\n")
            }
            "log_expadd" => {
                pre.push_str(&lanes("ExpAdd"));
                format!("        let v{id} = expadd_step!(u{id}, {a});\n")
            }
            "log_add" | "log_add_itp" => {
                pre.push_str(&lanes("Add"));
                format!("        let v{id} = add_step!(u{id}, {a}, {b});\n")
            }
            "ftol" => {
                pre.push_str(&lanes("FtoL"));
                format!("        let v{id} = ftol_step!(u{id}, {a});\n")
            }
            "ltof" => {
                pre.push_str(&lanes("LtoFAcc"));
                format!("        let t{id} = ltof_acc_step!(u{id}, {a}).0;\n")
            }
            "fix_accum" => {
                let l = node.inputs[0];
                let r = em.acc_nodes.iter().position(|&x| x == id)?;
                pre.push_str(&format!("    let mut s{id} = [zero(), zero()];\n"));
                post.push_str(&format!(
                    "    sums[{r}] = sums[{r}].wrapping_add(hsum64(add64(s{id}[0], s{id}[1]))) & u{l}.acc_mask();\n"
                ));
                format!("        s{id} = [add64(s{id}[0], t{l}[0]), add64(s{id}[1], t{l}[1])];\n")
            }
            j => {
                let k: usize = j.strip_prefix('j')?.parse().ok()?;
                pre.push_str(&format!("    let c{id} = col(cols, {k}, n);\n"));
                format!("        let v{id} = load8(c{id}, k);\n")
            }
        };
        body.push_str(&line);
    }
    // The main loop takes GROUPS groups of 8 j per iteration, each group's values under
    // its own names, so that the processor overlaps the groups' table loads (gathers); the
    // second loop takes the last groups of 8.
    let wide: String = (0..GROUPS).map(|g| rename(&body, g)).collect();
    let step = 8 * GROUPS;
    let nacc = em.acc_nodes.len();
    let sig_lines: String = sig.lines().map(|l| format!("// {l}\n")).collect();
    Some(format!(
        "/// The fused kernel of `{name}` (signature: [`SIG_{upper}`]).\n\
         #[target_feature(enable = \"avx2\")]\n\
         pub(super) fn {name}(\n    u: &[Lanes<'_>],\n    ival: &[u128],\n    cols: &[Vec<u32>],\n    n: usize,\n    sums: &mut [u64],\n) -> bool {{\n\
         \x20   if sums.len() != {nacc} {{\n        return false;\n    }}\n\
         {pre}\
         \x20   let mut k = 0;\n    while k + {step} <= n {{\n\
         {wide}\
         \x20       k += {step};\n    }}\n\
         \x20   while k + 8 <= n {{\n\
         {body}\
         \x20       k += 8;\n    }}\n\
         {post}\
         \x20   true\n}}\n\n\
         /// The signature `{name}` was generated from.\n\
         {sig_lines}\
         pub(super) const SIG_{upper}: &str = {sig:?};\n",
        upper = name.to_uppercase(),
    ))
}

/// Groups of 8 j per iteration of a kernel's main loop: one, since with the tables shared
/// and every step inlined, two groups spilled more than they overlapped (`gravity_g5` on the
/// AVX2 benchmark machine: 0.92 of the narrow evaluator with two, 0.95 - 0.97 with one).
const GROUPS: usize = 1;

/// The loop body `body` (one group of 8 j at `k`) for group `g`: its values `vN` / `tN`
/// renamed `vN_g` / `tN_g`, its loads at `k + 8 g`.
fn rename(body: &str, g: usize) -> String {
    let mut out = String::with_capacity(body.len() + body.len() / 4);
    let b = body.as_bytes();
    let mut p = 0;
    while p < b.len() {
        let c = b[p];
        let starts = (c == b'v' || c == b't')
            && (p == 0 || !(b[p - 1].is_ascii_alphanumeric() || b[p - 1] == b'_'))
            && b.get(p + 1).is_some_and(u8::is_ascii_digit);
        if starts {
            let mut q = p + 1;
            while q < b.len() && b[q].is_ascii_digit() {
                q += 1;
            }
            out.push_str(&body[p..q]);
            out.push_str(&format!("_{g}"));
            p = q;
        } else if g > 0 && body[p..].starts_with(", k)") {
            out.push_str(&format!(", k + {})", 8 * g));
            p += 4;
        } else {
            out.push(c as char);
            p += 1;
        }
    }
    out
}

/// The shipped pipelines that are fused, by file stem.
pub const SHIPPED: [&str; 2] = ["gravity_g5", "gravity_lns17"];

/// The whole `generated.rs` for the emulators of the [`SHIPPED`] pipelines (name and
/// emulator each); `None` if one cannot be fused.
pub fn emit_file(ems: &[(&str, &Emulator)]) -> Option<String> {
    let mut s = String::from(
        "//! Fused kernels of the shipped pipelines, generated by `pgr::emu::fused::emit_file`\n\
         //! from `bitstreams/pgdl/*.pgdl`: do not edit (the test `generated_is_current`\n\
         //! checks this file; `PGR_REGENERATE=1` rewrites it).\n\n\
         use std::arch::x86_64::*;\n\n\
         use super::rt::{\n    Lanes, add_step, add64, bcast, col, expadd_step, ftol_step, hsum64, load8, ltof_acc_step,\n    shift_step, zero,\n};\n\n\
         /// A generated kernel (see [`super::rt::Prepared::run`]).\n\
         pub(super) type Kernel = unsafe fn(&[Lanes<'_>], &[u128], &[Vec<u32>], usize, &mut [u64]) -> bool;\n\n\
         /// Every kernel: name, signature, function.\n\
         pub(super) const KERNELS: &[(&str, &str, Kernel)] = &[\n",
    );
    for (name, _) in ems {
        s.push_str(&format!(
            "    (\"{name}\", SIG_{}, {name}),\n",
            name.to_uppercase()
        ));
    }
    s.push_str("];\n");
    for (name, em) in ems {
        s.push('\n');
        s.push_str(&emit(em, name)?);
    }
    Some(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped() -> Vec<(&'static str, Emulator)> {
        SHIPPED
            .iter()
            .map(|&name| {
                let path = format!(
                    "{}/../bitstreams/pgdl/{name}.pgdl",
                    env!("CARGO_MANIFEST_DIR")
                );
                let p = crate::pgdl::parse_file_with(&path, &[])
                    .unwrap_or_else(|e| panic!("{}", e.render()));
                (name, Emulator::new(&p).unwrap_or_else(|e| panic!("{e}")))
            })
            .collect()
    }

    /// `generated.rs` is what [`emit_file`] makes of the shipped pipelines today.
    #[test]
    fn generated_is_current() {
        let ems = shipped();
        let refs: Vec<(&str, &Emulator)> = ems.iter().map(|(n, e)| (*n, e)).collect();
        let want = emit_file(&refs).expect("every SHIPPED pipeline can be fused");
        let path = format!("{}/src/emu/fused/generated.rs", env!("CARGO_MANIFEST_DIR"));
        if std::env::var("PGR_REGENERATE").is_ok_and(|v| v == "1") {
            std::fs::write(&path, &want).unwrap();
        }
        let have = std::fs::read_to_string(&path).unwrap();
        assert!(
            have == want,
            "{path} is stale: run `PGR_REGENERATE=1 cargo test -p pgr --lib generated_is_current`"
        );
    }

    /// Every shipped pipeline that is fused finds its kernel; the others (and an edited
    /// pipeline) do not. Off x86-64 there are no generated kernels: none is found.
    #[test]
    fn shipped_pipelines_find_their_kernels() {
        let found = |name| cfg!(target_arch = "x86_64").then_some(name);
        for (name, em) in shipped() {
            assert_eq!(kernel_name(&em), found(name), "{name}");
        }
        // gravity_g5u has gravity_g5's wiring, but its rounding `ltof` has no 8-lane
        // step: the kernel is found and then refused when the run is prepared.
        let g5u = {
            let path = format!(
                "{}/../bitstreams/pgdl/gravity_g5u.pgdl",
                env!("CARGO_MANIFEST_DIR")
            );
            Emulator::new(&crate::pgdl::parse_file_with(&path, &[]).unwrap()).unwrap()
        };
        assert_eq!(kernel_name(&g5u), found("gravity_g5"));
        #[cfg(target_arch = "x86_64")]
        assert!(rt::lanes(&g5u).is_none());
        for name in ["gravity_f32", "sph_density", "sph_force"] {
            let path = format!(
                "{}/../bitstreams/pgdl/{name}.pgdl",
                env!("CARGO_MANIFEST_DIR")
            );
            let p = crate::pgdl::parse_file_with(&path, &[]).unwrap();
            let em = Emulator::new(&p).unwrap();
            assert_eq!(kernel_name(&em), None, "{name}");
        }
    }
}
