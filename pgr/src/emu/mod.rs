//! The bit-exact emulator of a pipeline: one [`Emulator`] per [`Pipeline`], evaluating
//! `F_i = sum_j f(X_i, X_j)` exactly as the board would.
//!
//! # Layers
//!
//! 1. **Host conversion** ([`Emulator::encode`]): host `f64` arrays (per interface
//!    variable, in host units) to device words, exactly as the host library converts them:
//!    `device = (host + offset) * scale` with the interface's scale and offset at the given
//!    host parameters, then the format's conversion:
//!    * `fix(N)`: round to nearest (ties to even), refused outside the signed range
//!      ([`Fix::from_f64`](crate::format::Fix::from_f64)); `ufix(N)`: the same into
//!      `0 <= v < 2^N` ([`Fix::from_f64_unsigned`](crate::format::Fix::from_f64_unsigned));
//!    * `log(N, F)`: PGR's truncation of `2^F log2 v`, the *refusing* variant
//!      ([`Log::from_f64`](crate::format::Log::from_f64)): a value whose log would wrap
//!      (below 1 after scaling, or beyond the field) is an error, never garbage. Negative
//!      values are refused as well: every log input of the shipped pipelines is a
//!      magnitude (mass, eps^2), and a negative mass is a caller's mistake. The wrapping
//!      variant ([`Log::from_f64_wrapping`](crate::format::Log::from_f64_wrapping)) is not
//!      used: it reproduces PGR's silent garbage.
//!    * `float(E, M)`: round to nearest even; NaN, infinities and values beyond the largest
//!      magnitude are refused, non-zero values below the smallest normal are flushed to zero
//!      (as the arithmetic flushes: [`Float::from_f64_flush`](crate::format::Float::from_f64_flush)).
//!
//!    Every refusal is an [`EmuError::Convert`] naming the variable, its element and the
//!    particle index. `/CONST` values are converted the same way when the emulator is built.
//! 2. **Device run** ([`Emulator::run_words`]): device words in, accumulator words out,
//!    exactly the board's (wrapped and saturated where the board wraps and saturates).
//!    [`Emulator::run_words_checked`] adds a [`RangeReport`]: every i-particle whose result
//!    a format's range spoiled (a conversion that wrapped or clipped, an accumulator that
//!    overflowed, a float that saturated into a result), with the pair and the node; the
//!    checks are described in the `guard` module's source docs and `docs/accuracy.md`.
//!    [`Emulator::prepare_j`] checks and plans a j-set once ([`PreparedJ`], with reusable
//!    workspaces) and [`Emulator::run_prepared`] runs any number of i batches over it, bit
//!    for bit as `run_words` (a board's j-memory serves many runs of a few i-particles).
//! 3. **Result conversion** ([`Emulator::decode`]): accumulator words decoded (fix as a
//!    two's-complement integer, float as its value) and multiplied by the result's scale
//!    (the interface's convention: host = device * scale).
//!
//! [`Emulator::run`] does all three, and refuses a run whose separations would wrap
//! ([`EmuError::WrappedDifference`], checked before) or whose report is not empty
//! ([`EmuError::Range`]). The mock device and the host packing use layers 1 and
//! 3 on their own ([`Emulator::encode`] / [`Emulator::decode`] for whole arrays,
//! [`host_to_device`] / [`device_to_host`] for one value of one variable), so that every
//! path converts the same way.
//!
//! # Device words
//!
//! [`DeviceWords`] holds one `u128` pattern (low bits) per element and particle, particle
//! by particle, and within a particle the role's variables in declaration order, a vector
//! in element order: the order of [`Interface::packing`](crate::ir::Interface::packing)'s
//! slots, so slot `k` of particle `p` is `words[p * per_particle + k]`.
//!
//! # Semantics
//!
//! One run is one run of the board over all the given j-particles: every accumulator starts
//! at zero, and each i-particle accumulates its j-particles *in the order given* (float
//! accumulation is order-dependent; both evaluators keep that order exactly). `/NPIPE` and
//! `/NVMP` do not change results: every physical or virtual pipeline holds its own
//! accumulators and sees the same j sequence, so which pipeline serves an i-particle, and
//! how many i-particles share one, only changes the timing (the mock device's business) and
//! how the host splits i into runs. A host that splits j over several runs (j-memory size)
//! sums the decoded results itself.
//!
//! # Evaluators
//!
//! * [`Evaluator::Reference`]: for every pair (i, j), walk the nodes in topological order
//!   calling each primitive's `eval_ref` on bit patterns. Slow and obvious.
//! * [`Evaluator::Fast`]: j in blocks, every node's output a slice, the primitives'
//!   `eval_fast`, float values as `f64` (the float module's value representation); nodes
//!   that depend on i only (and constants) are evaluated once per i-particle, outside the
//!   j loop; pipelines with float accumulators take 8 i-particles at a time (lanes), and
//!   their accumulators of one format are stepped together after each block, the
//!   independent chains of every accumulator and lane side by side in one vectorised loop
//!   (each chain in j order, with the very steps of `FloatAccum::eval_fast`); i-particles split over threads (`std::thread::scope`, one
//!   contiguous range of i and one set of buffers per thread, nothing allocated inside the
//!   loops). Integer pipelines whose units all fit 32 bits (`gravity_g5`, `gravity_lns17`)
//!   take the narrow variant instead (`emu/narrow.rs`): 32-bit lanes, table loads as
//!   vector gathers, an ltof fused into its accumulator, buffers shared by liveness.
//!   With [`fused::set_enabled`] (or `PGR_FUSED=1`), unchecked runs on the AVX2 level of
//!   `gravity_g5` and `gravity_lns17` run a fused kernel instead ([`fused`]: one loop per
//!   i-particle over groups of 8 j, every unit on the same 8 pairs with the intermediates
//!   in registers, generated from the pipelines and committed), the rest of fewer than 8
//!   j through the narrow loops; it is off by default because it measured no faster.
//!   Unchecked AVX2 runs of `gravity_g5` as shipped take a kernel written by hand
//!   instead ([`fused::g5`]: constant widths, no table read from memory, five passes
//!   over blocks of j), on by default, 1.74 - 1.79 times the narrow evaluator.
//!   In unchecked runs ([`Emulator::run_words`]) of pipelines whose float accumulators all
//!   take products of a kernel table or mask (the SPH stages), the pairs whose every term
//!   is an exact `+0` (beyond 2h) are dropped per block before the remaining nodes run
//!   (adding `+0` leaves a sum unchanged; the argument is on `Gate` in `eval.rs`); checked
//!   runs evaluate every pair. In unchecked runs the float units whose results provably
//!   neither saturate nor flush (bounds from the i block's and the j-set's values,
//!   [`bounds`]) run their loops without the range clamp, with the same bits.
//!   Threads take whole 8-lane blocks, and a rest of fewer than
//!   7 i-particles runs one lane at a time, so short runs (the mock device's few slots per
//!   chip) do no wasted work. Tests prove both evaluators equal to the reference bit for
//!   bit on every shipped pipeline.
//!
//! # Limits
//!
//! * Primitives without a descriptor in [`crate::prim`] are refused when the emulator is
//!   built ([`EmuError::Unsupported`], naming node, line and primitive):
//!   `pg_fix_unsigned_mult`, the signed `pg_log_add`, the `_itp` variants of
//!   `pg_conv_ftol` / `pg_conv_ltof`, `pg_float_unsigned_sub`. None of the shipped pipelines
//!   uses them. `pg_float_mask`, `pg_float_compz(_abs)` and the kernel units
//!   (`pg_float_wtable` / `pg_float_dwtable`: the float composition of
//!   [`crate::prim::float::kernel`]) are evaluated here, with the same definition in both
//!   evaluators.
//! * Fixed-point results are decoded as two's-complement integers to `f64` (exact up to
//!   2^53 in magnitude, rounded beyond).
//! * `gravity_g5` at its demo scaling resolves a single pair's force only to about
//!   `0.77 (mmin / m) (r / xsize)^2` (see the bias note below); coincident particles with
//!   `eps2 = 0` contribute nothing to force or potential (the zero separation becomes a log
//!   zero and every product with it a zero), with `eps2 > 0` the potential gets the self term
//!   `m / eps` as on GRAPE-5.
//!
//! # The `gravity_g5` force bias
//!
//! Its total forces come out about 0.2 % too large against float64 because `r^2` comes
//! out too small: the interpolating log adders (`NCUT` 6) under-estimate every sum by
//! 8e-4 on average, and the root by shift always drops half an ulp; the host's truncation
//! of the mass logarithm pulls the other way. The measurement, unit by unit, is in
//! [`BIAS_NOTE`]:
//!
#![doc = include_str!("bias.md")]
// Errors are built once per failed call, off every hot path; their fields stay unboxed so
// that callers can match on them (`EmuError::Convert { source: ConvertError::.. }`).
#![allow(clippy::result_large_err)]

mod bind;
pub mod bounds;
mod eval;
pub mod fused;
mod guard;
#[cfg(target_arch = "x86_64")]
mod lanes_avx2;
mod narrow;
#[cfg(target_arch = "x86_64")]
mod narrow_avx2;
pub mod pack;
pub mod poly;
mod prepared;
mod switch;

use std::collections::BTreeMap;

use crate::error::ConvertError;
use crate::format::{Format, Round};
use crate::ir::{IfaceVar, Node, Pipeline, Role};

use bind::Unit;
pub(crate) use bind::const_pattern;
pub use guard::{Extremes, RangeEvent, RangeKind, RangeReport};
pub use prepared::PreparedJ;

/// What the emulator found measuring the `gravity_g5` force bias (see the module docs).
pub const BIAS_NOTE: &str = include_str!("bias.md");

/// Errors of building or running an emulator.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EmuError {
    /// A primitive the emulator cannot evaluate yet.
    #[error("line {line}: `{node}` uses {primitive}, which the emulator cannot evaluate: {reason}")]
    Unsupported {
        /// The node, `dx[0]`.
        node: String,
        /// Its source line.
        line: usize,
        /// The primitive.
        primitive: &'static str,
        /// Why.
        reason: String,
    },
    /// A primitive's parameters were refused by its descriptor.
    #[error("line {line}: `{node}`: {source}")]
    Parameter {
        /// The node.
        node: String,
        /// Its source line.
        line: usize,
        /// The descriptor's error.
        source: crate::Error,
    },
    /// A `/CONST` value has no representation in its format.
    #[error("line {line}: constant `{name}`: {source}")]
    Const {
        /// The constant.
        name: String,
        /// Its source line.
        line: usize,
        /// Why.
        source: ConvertError,
    },
    /// A host parameter is unknown, or a scale does not evaluate.
    #[error("host parameter: {0}")]
    Param(String),
    /// An input array is missing.
    #[error("no values given for {role} variable `{host}` (pipeline variable `{var}`)")]
    Missing {
        /// `i` or `j`.
        role: &'static str,
        /// Host name, `x` for `x[]`.
        host: String,
        /// Pipeline name.
        var: String,
    },
    /// An input array has the wrong length.
    #[error("{role} variable `{host}`: {got} values given, expected {expected}")]
    Length {
        /// `i` or `j`.
        role: &'static str,
        /// Host name.
        host: String,
        /// Values given.
        got: usize,
        /// Values expected.
        expected: String,
    },
    /// A host value has no representation in its device format.
    #[error("{role} particle {particle}, `{host}` (into `{var}`, host value {value}): {source}")]
    Convert {
        /// `i` or `j`.
        role: &'static str,
        /// Host name with the element, `x[1]`.
        host: String,
        /// Pipeline name with the element, `xi[1]`.
        var: String,
        /// Particle index (0-based).
        particle: usize,
        /// The host value, before scaling.
        value: f64,
        /// Why.
        source: ConvertError,
    },
    /// A fixed-point sum or difference of an i- and a j-input would wrap around for a
    /// pair (GRAPE: a separation of half the position range or more).
    #[error(
        "line {line}: `{node}` is {value} for i particle {i_particle} and j particle \
         {j_particle}, outside the {bits}-bit signed range, so the board's difference \
         would wrap around (a periodic image): keep every separation under half the \
         position range (widen the range given to set_range)"
    )]
    WrappedDifference {
        /// The node, `dx[0]`.
        node: String,
        /// Its source line.
        line: usize,
        /// The i-particle (0-based).
        i_particle: usize,
        /// The j-particle (0-based).
        j_particle: usize,
        /// The exact result in device units.
        value: i128,
        /// The node's width.
        bits: u32,
    },
    /// A run whose result the board would compute wrongly without complaint: a value went
    /// out of its format's range inside the pipeline (see [`RangeReport`]). The first
    /// affected i-particle is named.
    #[error(
        "i particle {i_particle}{}: `{node}` (line {line}) {}{}; {advice}",
        j_particle.map_or(String::new(), |j| format!(", j particle {j}")),
        kind.describe(),
        if *affected > 1 { format!(" ({affected} i particles affected)") } else { String::new() }
    )]
    Range {
        /// The node, `ffx[0]`.
        node: String,
        /// Its source line.
        line: usize,
        /// The first affected i-particle (0-based).
        i_particle: usize,
        /// The pair's j-particle, `None` for an accumulator's sum.
        j_particle: Option<usize>,
        /// What happened.
        kind: RangeKind,
        /// How many i-particles have an event.
        affected: usize,
        /// What to do about it.
        advice: String,
    },
    /// Device words of the wrong shape.
    #[error("device words: {0}")]
    Shape(String),
    /// An internal inconsistency (a bug): please report it.
    #[error("internal emulator error: {0}")]
    Internal(String),
}

/// Which evaluator runs the interactions.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Evaluator {
    /// The plain per-pair interpreter on bit patterns.
    Reference,
    /// The batched, multithreaded evaluator.
    Fast {
        /// Threads over i (0: as many as the machine has).
        threads: usize,
        /// Elements per block buffer (0: the default, [`DEFAULT_BLOCK`]): j-particles per
        /// block, divided by the lanes of i evaluated together (8 for pipelines with float
        /// accumulators, else 1).
        block: usize,
    },
}

/// The default j block of the fast evaluator (measured with the `emulator` benchmark:
/// 512 is a few per cent faster than 256 for the SPH pipelines, no different for gravity;
/// the narrow evaluator's 32-bit buffers take twice as many elements).
pub const DEFAULT_BLOCK: usize = 512;

/// The fast evaluator's `threads` and `block` with their defaults filled in (0 threads: all
/// cores; 0 block: [`DEFAULT_BLOCK`]).
fn fast_settings(threads: usize, block: usize) -> (usize, usize) {
    let threads = if threads == 0 {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        threads
    };
    (threads, if block == 0 { DEFAULT_BLOCK } else { block })
}

impl Evaluator {
    /// The fast evaluator on all cores with the default block.
    pub fn fast() -> Evaluator {
        Evaluator::Fast {
            threads: 0,
            block: 0,
        }
    }
}

/// Host-side arrays of one role, keyed by host name without `[]` (`x`, `m`, `eps2`).
///
/// A vector variable of length `len` holds `n * len` values, particle by particle
/// (`values["x"][3 * p + e]`). A variable whose host name has no `[]` (one value for all
/// particles, like `eps2`) may hold `len` values (broadcast) or `n * len`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct HostArrays {
    /// Number of particles.
    pub n: usize,
    /// The arrays.
    pub values: BTreeMap<String, Vec<f64>>,
}

impl HostArrays {
    /// Empty arrays for `n` particles.
    pub fn new(n: usize) -> HostArrays {
        HostArrays {
            n,
            values: BTreeMap::new(),
        }
    }

    /// Add (or replace) an array; builder style.
    pub fn with(mut self, host: &str, values: Vec<f64>) -> HostArrays {
        self.values.insert(host.to_string(), values);
        self
    }

    /// `None` when `self` and `other` are equal bit for bit (`f64::to_bits`: `-0.0` and
    /// `0.0` differ, equal NaN patterns are equal): the same particle count, the same names
    /// and every value's bits; else the first difference in words, `self`'s value first.
    pub fn first_bit_difference(&self, other: &HostArrays) -> Option<String> {
        if self.n != other.n {
            return Some(format!("{} vs {} particles", self.n, other.n));
        }
        let (ka, kb): (Vec<_>, Vec<_>) =
            (self.values.keys().collect(), other.values.keys().collect());
        if ka != kb {
            return Some(format!("names {ka:?} vs {kb:?}"));
        }
        for (k, va) in &self.values {
            let vb = &other.values[k];
            if va.len() != vb.len() {
                return Some(format!("`{k}`: {} vs {} values", va.len(), vb.len()));
            }
            if let Some(p) = va
                .iter()
                .zip(vb)
                .position(|(x, y)| x.to_bits() != y.to_bits())
            {
                return Some(format!("`{k}`[{p}]: {:e} vs {:e}", va[p], vb[p]));
            }
        }
        None
    }
}

/// Device words of one role: `per_particle` patterns per particle (see the module docs).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct DeviceWords {
    /// Number of particles.
    pub n: usize,
    /// Elements per particle.
    pub per_particle: usize,
    /// The patterns, `n * per_particle`.
    pub words: Vec<u128>,
}

/// The output of [`Emulator::run`]: host values and the raw accumulator words.
#[derive(Clone, Debug, PartialEq)]
pub struct RunOutput {
    /// Results in host units, keyed by host name without `[]`.
    pub host: HostArrays,
    /// The accumulator words.
    pub words: DeviceWords,
}

/// One element of an interface variable.
#[derive(Clone, Debug)]
struct Elem {
    var: usize,
    elem: u32,
}

/// A pipeline bound to its primitives, ready to run.
#[derive(Clone, Debug)]
pub struct Emulator {
    pipeline: Pipeline,
    units: Vec<Unit>,
    /// Elements of the i-variables, j-variables and results, in word order.
    elems: [Vec<Elem>; 3],
    /// For every result element, its accumulator node.
    acc_nodes: Vec<usize>,
    /// The range check of every node (`guard`).
    checks: Vec<guard::Check>,
    /// The generated fused kernel of the pipeline, if it has one (`fused`).
    fused: Option<usize>,
    /// The hand-written `gravity_g5` kernel's data, when the pipeline is that one
    /// (`fused::g5`).
    #[cfg(target_arch = "x86_64")]
    g5: Option<fused::g5::G5>,
    /// The in-register polynomial of every `pg_conv_ftol` / `pg_conv_ltof` table that has
    /// one (`poly`), by node; the AVX2 kernels use it instead of gathers.
    polys: Vec<Option<poly::PolyTable>>,
    /// The lookup tables of the table-driven units, one copy of each distinct table
    /// (`shared`), and by node the index of its unit's (`tables`): a pipeline with three
    /// equal log adders gathers from one table instead of three, so that the tables stay in
    /// the L1 cache (`gravity_g5`: 21 KiB instead of 64 KiB).
    shared: Vec<Vec<u32>>,
    tables: Vec<Option<usize>>,
    /// Which build this is (clones share it): a [`PreparedJ`] runs only on the emulator
    /// that prepared it.
    id: u64,
}

fn role_idx(r: Role) -> usize {
    match r {
        Role::I => 0,
        Role::J => 1,
        Role::Result => 2,
    }
}

fn role_name(r: Role) -> &'static str {
    match r {
        Role::I => "i",
        Role::J => "j",
        Role::Result => "result",
    }
}

/// The host name without `[]`, and whether it is per particle.
fn host_base(host: &str) -> (&str, bool) {
    match host.strip_suffix("[]") {
        Some(b) => (b, true),
        None => (host, false),
    }
}

impl Emulator {
    /// Bind every node of `pipeline` to its primitive (validating parameters).
    pub fn new(pipeline: &Pipeline) -> Result<Emulator, EmuError> {
        let iface = &pipeline.interface;
        let mut elems: [Vec<Elem>; 3] = [Vec::new(), Vec::new(), Vec::new()];
        for (vi, v) in iface.vars.iter().enumerate() {
            for e in 0..v.len {
                elems[role_idx(v.role)].push(Elem { var: vi, elem: e });
            }
        }
        let index_of = |node: &Node, role: Role| -> Result<usize, EmuError> {
            let e = node.elem.unwrap_or(0);
            elems[role_idx(role)]
                .iter()
                .position(|x| iface.vars[x.var].name == node.var && x.elem == e)
                .ok_or_else(|| {
                    EmuError::Internal(format!(
                        "input node `{}` is not in the interface",
                        node.name()
                    ))
                })
        };
        let units = bind::bind(pipeline, |node| match node.kind {
            crate::ir::NodeKind::Input { role } => index_of(node, role),
            _ => Err(EmuError::Internal("not an input".into())),
        })?;
        let mut acc_nodes = Vec::new();
        for e in &elems[2] {
            let v = &iface.vars[e.var];
            let id = pipeline
                .nodes
                .iter()
                .position(|n| {
                    n.var == v.name
                        && n.elem.unwrap_or(0) == e.elem
                        && n.op().is_some_and(|o| o.is_accumulator())
                })
                .ok_or_else(|| {
                    EmuError::Internal(format!("result `{}` has no accumulator", v.name))
                })?;
            acc_nodes.push(id);
        }
        let checks = guard::checks(&units);
        let mut em = Emulator {
            pipeline: pipeline.clone(),
            checks,
            units,
            elems,
            acc_nodes,
            fused: None,
            #[cfg(target_arch = "x86_64")]
            g5: None,
            polys: Vec::new(),
            shared: Vec::new(),
            tables: Vec::new(),
            id: prepared::next_id(),
        };
        em.polys = em.units.iter().map(poly::of_unit).collect();
        for u in &em.units {
            let t = match u {
                bind::Unit::LogAdd(p) => Some(p.table()),
                bind::Unit::LogAddItp(p) => Some(p.table()),
                bind::Unit::FtoL(p) => Some(p.narrow_table()),
                bind::Unit::LtoF(p) => Some(p.narrow_table()),
                _ => None,
            };
            let k = t.map(|t| match em.shared.iter().position(|s| s[..] == t[..]) {
                Some(k) => k,
                None => {
                    em.shared.push(t.to_vec());
                    em.shared.len() - 1
                }
            });
            em.tables.push(k);
        }
        em.fused = fused::find(&em);
        #[cfg(target_arch = "x86_64")]
        {
            em.g5 = fused::g5::G5::new(&em);
        }
        Ok(em)
    }

    /// The in-register polynomial of node `id`'s table, when it has one and the kernels
    /// use them ([`poly::Lookup::Poly`]).
    fn poly(&self, id: usize) -> Option<&poly::PolyTable> {
        let on = poly::lookup() == poly::Lookup::Poly;
        self.polys.get(id)?.as_ref().filter(|_| on)
    }

    /// The table of node `id`'s unit (a log adder, `ftol` or `ltof`): the one copy of it
    /// the emulator keeps for all units with the same table (equal to the unit's own).
    fn table(&self, id: usize) -> Option<&[u32]> {
        Some(&self.shared.get((*self.tables.get(id)?)?)?[..])
    }

    /// The pipeline.
    pub fn pipeline(&self) -> &Pipeline {
        &self.pipeline
    }

    /// Elements per particle of a role (the length of a particle's [`DeviceWords`] row).
    pub fn per_particle(&self, role: Role) -> usize {
        self.elems[role_idx(role)].len()
    }

    /// The host parameters: the pipeline's defaults with `overrides` applied. An override
    /// naming no `/PARAM` is refused.
    pub fn params(&self, overrides: &[(String, f64)]) -> Result<BTreeMap<String, f64>, EmuError> {
        let mut p = self.pipeline.interface.param_values();
        for (n, v) in overrides {
            match p.get_mut(n) {
                Some(slot) => *slot = *v,
                None => {
                    let known: Vec<&str> = p.keys().map(String::as_str).collect();
                    return Err(EmuError::Param(format!(
                        "`{n}` is not a parameter of pipeline {}; its parameters are: {}",
                        self.pipeline.name(),
                        if known.is_empty() {
                            "(none)".to_string()
                        } else {
                            known.join(", ")
                        }
                    )));
                }
            }
        }
        Ok(p)
    }

    /// The host names (without `[]`) and lengths of a role's variables, with whether each
    /// is per particle (`x[]`) or one value for all (`eps2`).
    pub fn host_vars(&self, role: Role) -> Vec<(String, u32, bool)> {
        self.pipeline
            .interface
            .vars_of(role)
            .map(|v| {
                let (b, per) = host_base(&v.host);
                (b.to_string(), v.len, per)
            })
            .collect()
    }

    fn scale(&self, var: usize, params: &BTreeMap<String, f64>) -> Result<(f64, f64), EmuError> {
        self.pipeline.interface.vars[var]
            .scale_at(params)
            .map_err(EmuError::Param)
    }

    /// Host `f64` arrays to device words for `role` (i or j), as the host library converts
    /// them (see the module docs).
    pub fn encode(
        &self,
        role: Role,
        data: &HostArrays,
        params: &BTreeMap<String, f64>,
    ) -> Result<DeviceWords, EmuError> {
        if role == Role::Result {
            return Err(EmuError::Shape(
                "results are not encoded; use decode".into(),
            ));
        }
        let rn = role_name(role);
        let iface = &self.pipeline.interface;
        let elems = &self.elems[role_idx(role)];
        let n = data.n;
        let per = elems.len();
        let mut words = vec![0u128; n * per];
        let mut k0 = 0;
        for (vi, v) in iface
            .vars
            .iter()
            .enumerate()
            .filter(|(_, v)| v.role == role)
        {
            let (base, per_particle) = host_base(&v.host);
            let len = v.len as usize;
            let vals = data.values.get(base).ok_or_else(|| EmuError::Missing {
                role: rn,
                host: base.to_string(),
                var: v.name.clone(),
            })?;
            let broadcast = !per_particle && vals.len() == len;
            if !broadcast && vals.len() != n * len {
                return Err(EmuError::Length {
                    role: rn,
                    host: base.to_string(),
                    got: vals.len(),
                    expected: if per_particle {
                        format!("{} ({n} particles x {len})", n * len)
                    } else {
                        format!("{len} (one for all) or {} ({n} particles x {len})", n * len)
                    },
                });
            }
            let (scale, offset) = self.scale(vi, params)?;
            for p in 0..n {
                for e in 0..len {
                    let x = if broadcast {
                        vals[e]
                    } else {
                        vals[p * len + e]
                    };
                    let w = host_to_device(v, x, scale, offset).map_err(|source| {
                        let el = if v.len > 1 {
                            format!("[{e}]")
                        } else {
                            String::new()
                        };
                        EmuError::Convert {
                            role: rn,
                            host: format!("{base}{el}"),
                            var: format!("{}{el}", v.name),
                            particle: p,
                            value: x,
                            source,
                        }
                    })?;
                    words[p * per + k0 + e] = w;
                }
            }
            k0 += len;
        }
        Ok(DeviceWords {
            n,
            per_particle: per,
            words,
        })
    }

    /// Accumulator words to host values: each word decoded and multiplied by its result's
    /// scale at `params`.
    pub fn decode(
        &self,
        words: &DeviceWords,
        params: &BTreeMap<String, f64>,
    ) -> Result<HostArrays, EmuError> {
        let per = self.elems[2].len();
        if words.per_particle != per || words.words.len() != words.n * per {
            return Err(EmuError::Shape(format!(
                "expected {per} result words per particle, got {} words for {} particles",
                words.words.len(),
                words.n
            )));
        }
        let iface = &self.pipeline.interface;
        let mut out = HostArrays::new(words.n);
        let mut k0 = 0;
        for (vi, v) in iface
            .vars
            .iter()
            .enumerate()
            .filter(|(_, v)| v.role == Role::Result)
        {
            let (scale, _) = self.scale(vi, params)?;
            let len = v.len as usize;
            let mut vals = Vec::with_capacity(words.n * len);
            for p in 0..words.n {
                for e in 0..len {
                    let w = words.words[p * per + k0 + e];
                    vals.push(device_to_host(v, w, scale));
                }
            }
            out.values.insert(host_base(&v.host).0.to_string(), vals);
            k0 += len;
        }
        Ok(out)
    }

    /// Run every interaction on device words: `i` and `j` as [`Emulator::encode`] gives
    /// them; returns the accumulator words of every i-particle, exactly as the board
    /// computes them (wrapped and saturated where it wraps and saturates). Words of the
    /// wrong count, or with bits set above their variable's width, are refused
    /// ([`EmuError::Shape`]). It runs no range checks (and costs nothing for them);
    /// [`Emulator::run_words_checked`] returns the same words and says which are wrong.
    pub fn run_words(
        &self,
        i: &DeviceWords,
        j: &DeviceWords,
        evaluator: Evaluator,
    ) -> Result<DeviceWords, EmuError> {
        Ok(self.run_words_inner(i, j, evaluator, false)?.0)
    }

    /// As [`Emulator::run_words`], with the [`RangeReport`] of the run beside the words:
    /// for every i-particle whose result the formats' ranges spoiled (a conversion that
    /// wrapped or clipped, an accumulator that overflowed, a float that saturated into a
    /// result), the first such event. Both evaluators give the same report.
    pub fn run_words_checked(
        &self,
        i: &DeviceWords,
        j: &DeviceWords,
        evaluator: Evaluator,
    ) -> Result<(DeviceWords, RangeReport), EmuError> {
        self.run_words_inner(i, j, evaluator, true)
    }

    fn run_words_inner(
        &self,
        i: &DeviceWords,
        j: &DeviceWords,
        evaluator: Evaluator,
        checked: bool,
    ) -> Result<(DeviceWords, RangeReport), EmuError> {
        self.check_words(i, Role::I)?;
        self.check_words(j, Role::J)?;
        let (words, events) = match evaluator {
            Evaluator::Reference => eval::run_reference(self, i, j, checked),
            Evaluator::Fast { threads, block } => {
                let (threads, block) = fast_settings(threads, block);
                eval::run_fast(self, i, j, threads, block, checked)?
            }
        };
        Ok((self.result_words(i.n, words), RangeReport { events }))
    }

    /// The accumulator words of `n` i-particles as [`DeviceWords`].
    fn result_words(&self, n: usize, words: Vec<u128>) -> DeviceWords {
        DeviceWords {
            n,
            per_particle: self.elems[2].len(),
            words,
        }
    }

    /// Refuses device words of `role` of the wrong count or with bits set above their
    /// variable's width ([`EmuError::Shape`]).
    fn check_words(&self, w: &DeviceWords, role: Role) -> Result<(), EmuError> {
        let per = self.per_particle(role);
        if w.per_particle != per || w.words.len() != w.n * per {
            return Err(EmuError::Shape(format!(
                "{} words: expected {per} per particle, got {} words for {} particles",
                role_name(role),
                w.words.len(),
                w.n
            )));
        }
        let elems = &self.elems[role_idx(role)];
        // The bits each element may not have (those above its width), then one pass over
        // the words by particle; the message is made only for the first offending word.
        let above: Vec<u128> = elems
            .iter()
            .map(|e| {
                let width = self.pipeline.interface.vars[e.var].format.width();
                if width < 128 { !0u128 << width } else { 0 }
            })
            .collect();
        let bad = w
            .words
            .chunks_exact(per.max(1))
            .enumerate()
            .find_map(|(p, row)| {
                row.iter()
                    .zip(&above)
                    .position(|(&word, &a)| word & a != 0)
                    .map(|k| (p, k))
            });
        if let Some((p, k)) = bad {
            let (e, word) = (&elems[k], w.words[p * per + k]);
            let v = &self.pipeline.interface.vars[e.var];
            let width = v.format.width();
            return Err(EmuError::Shape(format!(
                "{} particle {p}, `{}[{}]`: word {word:#x} has bits above the {width} bits of {}",
                role_name(role),
                v.name,
                e.elem,
                v.format
            )));
        }
        Ok(())
    }

    /// The error of a non-empty report: its first event, with advice.
    pub fn range_error(&self, report: &RangeReport) -> Option<EmuError> {
        let e = report.events.first()?;
        let node = self.pipeline.nodes.get(e.node)?;
        Some(EmuError::Range {
            node: node.name(),
            line: node.line,
            i_particle: e.i,
            j_particle: e.j,
            kind: e.kind,
            affected: report.events.len(),
            advice: guard::advice(self, e),
        })
    }

    /// Convert, run and convert back. A run whose result went out of range inside the
    /// pipeline (a non-empty [`RangeReport`]) is refused with [`EmuError::Range`].
    pub fn run(
        &self,
        i: &HostArrays,
        j: &HostArrays,
        params: &BTreeMap<String, f64>,
        evaluator: Evaluator,
    ) -> Result<RunOutput, EmuError> {
        let iw = self.encode(Role::I, i, params)?;
        let jw = self.encode(Role::J, j, params)?;
        self.check_differences(&iw, &jw)?;
        let (words, report) = self.run_words_checked(&iw, &jw, evaluator)?;
        if let Some(e) = self.range_error(&report) {
            return Err(e);
        }
        let host = self.decode(&words, params)?;
        Ok(RunOutput { host, words })
    }
}

/// One host value to the device word of interface variable `var` (an i- or j-variable),
/// with its scale and offset at the host parameters (from
/// [`IfaceVar::scale_at`](crate::ir::IfaceVar::scale_at)): `(host + offset) * scale`, then
/// the format's host conversion as described in the module docs. This is the one
/// conversion the emulator, the mock device and the host packing share.
pub fn host_to_device(
    var: &IfaceVar,
    host: f64,
    scale: f64,
    offset: f64,
) -> Result<u128, ConvertError> {
    convert(var.format, var.unsigned, (host + offset) * scale)
}

/// An accumulator (result) word of interface variable `var` to its host value: the word
/// decoded in the variable's format ([`device_value`]) times the result's `scale`.
pub fn device_to_host(var: &IfaceVar, word: u128, scale: f64) -> f64 {
    device_value(var.format, word) * scale
}

/// Convert one scaled host value.
fn convert(format: Format, unsigned: bool, scaled: f64) -> Result<u128, ConvertError> {
    Ok(match format {
        Format::Fix(f) if unsigned => f.from_f64_unsigned(scaled)?.into(),
        Format::Fix(f) => f.from_f64(scaled)?.into(),
        Format::Log(l) => {
            if scaled < 0.0 {
                return Err(ConvertError::Negative {
                    value: scaled,
                    format: l.to_string(),
                });
            }
            l.from_f64(scaled)?.into()
        }
        Format::Float(f) => {
            let w = f.from_f64_flush(scaled, Round::NearestEven)?;
            // `pfloat`: strictly positive (a value that flushes to zero is not).
            if unsigned && (scaled <= 0.0 || w == 0) {
                return Err(ConvertError::NotPositive {
                    value: scaled,
                    format: format!("p{f}"),
                    min: f.min_positive(),
                });
            }
            w
        }
    })
}

/// The value of a device word in its format (fix: the two's-complement integer).
pub fn device_value(format: Format, word: u128) -> f64 {
    match format {
        Format::Fix(f) => f.to_f64(word as u64),
        Format::Log(l) => l.to_f64(word as u64),
        Format::Float(f) => f.pattern_to_value(word),
    }
}
