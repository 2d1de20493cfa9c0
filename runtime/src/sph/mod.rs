//! SPH on the board: the seed paper's two stages (section 3, eqs. 4-13), the host step
//! between them, smoothing lengths adapted to a neighbour count, and the neighbour
//! algorithms of its section 4.2 (direct, A, B).
//!
//! A step is [`Sph::plan`] (the cell list and the j-lists of the chosen [`Algorithm`]),
//! [`Sph::density`] (stage 1, `sph_density`: rho, rho div v, rho curl v, the neighbour
//! count), [`Sph::host_step`] (the ideal-gas pressure, the sound speed and the switch of
//! eq. 12, written once in [`pgr::sph`]), and [`Sph::force`] (stage 2, `sph_force`: the
//! acceleration and du/dt); [`Sph::step`] does all four. Each runs on a [`Device`]:
//!
//! * [`Device::Board`]: a [`Session`] (the real board or the mock), which loads
//!   `sph_density` / `sph_force` as the stage needs them. Each group's j-list goes to the
//!   j-memory (in chunks of the j-memory's depth when longer), the group's i-particles to
//!   the pipelines in batches of the chips' slots ([`Session::run`]);
//! * [`Device::Emulator`]: the same pipelines on the bit-exact emulator, chunked alike,
//!   so that it gives the board's bits;
//! * [`Device::Native`]: float64 ([`crate::reference`]) over the same lists, the
//!   reference every error is measured against.
//!
//! # One physics, three algorithms
//!
//! The lists of every algorithm are subsequences of one global order (the cell list's,
//! [`index`]), and pairs beyond `2 h_ij` contribute exact zeros to the pipelines' float
//! accumulators. So direct, A and B give the same bits as long as no list is cut into
//! j-memory chunks (the host sums chunks in float64 on the decoded values, which rounds
//! differently from one long accumulation); with chunks the difference is that of the
//! accumulators' rounding, within the precision's bound (tests `runtime/tests/sph.rs`).
//!
//! # Departures from the printed equations
//!
//! The pipelines follow `bitstreams/pgdl/sph_*.pgdl`, which state where they depart from
//! eqs. 4-13 of the seed: the sign of eq. 5 is in the host scale (`rho div v = -sum m_j
//! v_ij . grad_i W_ij`); `mu_ij = 0` for receding pairs (eq. 13 applies to approaching
//! ones); the neighbour count of eq. 7 is a top-hat at `r < 2 h_ij = h_i + h_j`, so every
//! list is built with radius `h_i + h_max`; eq. 12 is computed here, on the host; alpha
//! and beta of eq. 10 are host parameters ([`Sph::with_viscosity`], by default the seed's
//! 1 and 2) that reach the pipeline folded into its inputs `c` and `f`
//! ([`Viscosity::pipeline`]: `(alpha / beta) c` and `beta f`; at the default the same bits
//! as a pipeline with the constants 1 and 2).
//!
//! # Viscosity
//!
//! [`Sph::with_viscosity`] refuses NaN, infinite and negative alpha or beta, and `beta = 0`
//! with `alpha > 0` (which the pipeline's `alpha / beta` cannot carry); `alpha = beta = 0`
//! is no viscosity. The host step's [`ForceInputs`] keep the physical `c` and `f`; the
//! board and the emulator get the scaled ones, the native backend uses alpha and beta in
//! float64 ([`crate::reference::sph_force_with`]).
//!
//! # Bad input
//!
//! [`Sph::plan`] refuses (naming the particle) `h <= 0`, NaN or infinite fields, `m <= 0`,
//! `u < 0`, coordinates beyond what the pipelines' float(8, 16) holds, and two particles at
//! different places whose positions round to the same float(8, 16) value. A particle
//! with no neighbour but itself gets its self-density, zero div v and curl v, `f = 0`
//! and its pressure force from nobody: zero acceleration. A result that is not finite is
//! an error naming the particle ([`SphError::BadResult`]); none is ever returned as NaN.

pub mod error;
pub mod index;

use pgr::emu::pack::HostCodec;
use pgr::emu::{Evaluator, HostArrays};
use pgr::sph::ForceInputs;
pub use pgr::sph::{BadViscosity, Viscosity};
use progrape_bitstreams::Bitstream;

use crate::run::{accumulate, run_direct};
use crate::session::{Session, design_of, shipped_bytes};

pub use error::SphError;
pub use index::{CellList, Group};

/// The result type of the SPH calls.
pub type Result<T, E = SphError> = std::result::Result<T, E>;

/// Mantissa bits of the shipped SPH pipelines' float format (`NMAN` of
/// `sph_density.pgdl` and `sph_force.pgdl`).
pub const PIPELINE_MANTISSA: u32 = 16;
/// Largest coordinate magnitude taken: well inside float(8, 16)'s range (2^127), so that
/// squares of differences of the box's size do not overflow either.
pub const MAX_COORDINATE: f64 = 1e18;

/// The particles of a step, in the caller's order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Particles {
    /// Positions.
    pub x: Vec<[f64; 3]>,
    /// Velocities.
    pub v: Vec<[f64; 3]>,
    /// Masses (> 0).
    pub m: Vec<f64>,
    /// Internal energies per unit mass (>= 0).
    pub u: Vec<f64>,
    /// Smoothing lengths (> 0); the kernel reaches to `2 h_ij`, `h_ij = (h_i + h_j) / 2`.
    pub h: Vec<f64>,
}

impl Particles {
    /// Number of particles.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Checks every field (module text, "Bad input").
    pub fn validate(&self) -> Result<()> {
        let n = self.x.len();
        for (what, got) in [
            ("v", self.v.len()),
            ("m", self.m.len()),
            ("u", self.u.len()),
            ("h", self.h.len()),
        ] {
            if got != n {
                return Err(SphError::Lengths { what, got, n });
            }
        }
        let bad = |index, field, value, need| SphError::BadParticle {
            index,
            field,
            value,
            need,
        };
        for k in 0..n {
            for &c in &self.x[k] {
                if !(c.is_finite() && c.abs() <= MAX_COORDINATE) {
                    return Err(bad(k, "x", c, "finite, |x| <= 1e18"));
                }
            }
            for &c in &self.v[k] {
                if !c.is_finite() {
                    return Err(bad(k, "v", c, "finite"));
                }
            }
            let m = self.m[k];
            if !(m.is_finite() && m > 0.0) {
                return Err(bad(k, "m", m, "positive and finite"));
            }
            let u = self.u[k];
            if !(u.is_finite() && u >= 0.0) {
                return Err(bad(k, "u", u, "at least 0 and finite"));
            }
            let h = self.h[k];
            if !(h.is_finite() && h > 0.0) {
                return Err(bad(k, "h", h, "positive and finite"));
            }
        }
        Ok(())
    }
}

/// The ideal-gas equation of state `P = (gamma - 1) rho u`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IdealGas {
    /// The adiabatic index (> 1).
    pub gamma: f64,
}

impl Default for IdealGas {
    /// A monatomic gas, gamma = 5/3.
    fn default() -> Self {
        IdealGas { gamma: 5.0 / 3.0 }
    }
}

/// Which j-particles each pipeline sees (the seed's section 4.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Algorithm {
    /// Every i against every j.
    Direct,
    /// One list per i-particle: the j within `h_i + h_max`.
    A,
    /// One list per group of about `n_group` i-particles: the j within `h_gmax + h_max`
    /// of the group's bounding box ([`index`]; the seed: its bounding sphere plus
    /// `2 h_max`).
    B {
        /// Target group size (the seed found 100 - 200 best on its system).
        n_group: usize,
    },
}

/// The neighbour search of a step: the global order and the groups with their lists.
#[derive(Debug, Clone)]
pub struct Plan {
    /// The cell list (global order, sorted positions).
    pub cells: CellList,
    /// The units of work, i and j as positions in the global order.
    pub groups: Vec<Group>,
    /// The algorithm that built them.
    pub algorithm: Algorithm,
}

impl Plan {
    /// Pairs the pipelines evaluate per stage: `sum over groups of |i| |j|`.
    pub fn pairs(&self) -> u64 {
        self.groups
            .iter()
            .map(|g| g.i.len() as u64 * g.j.len() as u64)
            .sum()
    }

    /// j-particles sent to the j-memory per stage: `sum over groups of |j|`.
    pub fn j_sent(&self) -> u64 {
        self.groups.iter().map(|g| g.j.len() as u64).sum()
    }
}

/// Stage 1's results per particle (caller's order), as the pipeline sums them.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Density {
    /// Density (eq. 4).
    pub rho: Vec<f64>,
    /// `rho div v` (eq. 5).
    pub rho_divv: Vec<f64>,
    /// `rho curl v` (eq. 6).
    pub rho_curl: Vec<[f64; 3]>,
    /// Neighbours within `2 h_ij`, the particle itself included (eq. 7 as a top-hat).
    pub nnb: Vec<f64>,
}

impl Density {
    /// `div v` of particle `k`.
    pub fn div_v(&self, k: usize) -> f64 {
        self.rho_divv[k] / self.rho[k]
    }

    /// `curl v` of particle `k`.
    pub fn curl_v(&self, k: usize) -> [f64; 3] {
        self.rho_curl[k].map(|c| c / self.rho[k])
    }
}

/// Stage 2's results per particle (caller's order).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Forces {
    /// Acceleration (eq. 8).
    pub a: Vec<[f64; 3]>,
    /// `du/dt` (eq. 9).
    pub dudt: Vec<f64>,
}

/// The containers of the two stages (`sph_density`, `sph_force`), by default the
/// shipped ones.
#[derive(Debug, Clone)]
pub struct Pipelines {
    density: Bitstream,
    force: Bitstream,
    bytes: [Vec<u8>; 2],
}

fn parse(what: &str, bytes: &[u8]) -> Result<Bitstream> {
    Ok(
        Bitstream::parse(bytes).map_err(|e| crate::Error::BadContainer {
            what: what.into(),
            reason: e.to_string(),
        })?,
    )
}

impl Pipelines {
    /// The shipped containers.
    pub fn shipped() -> Result<Pipelines> {
        Pipelines::from_bytes(shipped_bytes("sph_density")?, shipped_bytes("sph_force")?)
    }

    /// Containers given as bytes (stage 1, stage 2).
    pub fn from_bytes(density: Vec<u8>, force: Vec<u8>) -> Result<Pipelines> {
        Ok(Pipelines {
            density: parse("the density stage", &density)?,
            force: parse("the force stage", &force)?,
            bytes: [density, force],
        })
    }

    /// The same pipelines rebuilt with a j-memory of `depth` particles (a smaller board,
    /// or a test of lists longer than the j-memory).
    pub fn with_jmem_depth(&self, depth: u32) -> Result<Pipelines> {
        let rebuild = |bs: &Bitstream| -> Result<Vec<u8>> {
            let bad = |reason: String| crate::Error::BadContainer {
                what: bs.name().into(),
                reason,
            };
            let prog = bs
                .host_program()
                .ok_or_else(|| bad("no host program to rebuild from".into()))?;
            let ov: Vec<(&str, &str)> = prog
                .overrides
                .iter()
                .map(|(a, b)| (a.as_str(), b.as_str()))
                .collect();
            let opts = progrape_bitstreams::pgb::BuildOptions {
                jmem_depth: depth,
                ..Default::default()
            };
            let out = Bitstream::from_pipeline(bs.name(), &prog.source, &ov, &opts)
                .map_err(|e| bad(e.to_string()))?;
            Ok(out.to_bytes().map_err(|e| bad(e.to_string()))?)
        };
        Pipelines::from_bytes(rebuild(&self.density)?, rebuild(&self.force)?)
    }

    fn stage(&self, s: Stage) -> (&Bitstream, &[u8]) {
        match s {
            Stage::Density => (&self.density, &self.bytes[0]),
            Stage::Force => (&self.force, &self.bytes[1]),
        }
    }

    /// The j-memory depth of the two designs (the smaller).
    pub fn jmem_depth(&self) -> Result<usize> {
        Ok(design_of(&self.density)?
            .geometry
            .jmem_depth()
            .min(design_of(&self.force)?.geometry.jmem_depth()))
    }
}

/// The two SPH pipelines on the bit-exact emulator, with the j chunking of the board
/// ([`Device::Emulator`]).
pub struct Emulators {
    density: HostCodec,
    force: HostCodec,
    chunk: usize,
    evaluator: Evaluator,
}

impl Emulators {
    /// The shipped `sph_density` and `sph_force`, j in chunks of their j-memory depth.
    pub fn shipped(evaluator: Evaluator) -> Result<Emulators> {
        Emulators::new(&Pipelines::shipped()?, evaluator)
    }

    /// The pipelines of `p`, j in chunks of their j-memory depth.
    pub fn new(p: &Pipelines, evaluator: Evaluator) -> Result<Emulators> {
        let codec = |bs: &Bitstream| -> Result<HostCodec> {
            let bad = |reason: String| crate::Error::BadContainer {
                what: bs.name().into(),
                reason,
            };
            let pipe = bs
                .host_pipeline()
                .ok_or_else(|| {
                    bad("no host program (mock payload or version-2 host section)".into())
                })?
                .map_err(|e| bad(format!("its pipeline does not build: {e}")))?;
            Ok(HostCodec::new(&pipe).map_err(crate::Error::from)?)
        };
        Ok(Emulators {
            density: codec(&p.density)?,
            force: codec(&p.force)?,
            chunk: p.jmem_depth()?,
            evaluator,
        })
    }

    /// The same with j chunks of at most `chunk` (> 0) particles, as a smaller j-memory
    /// would take them.
    pub fn with_chunk(mut self, chunk: usize) -> Result<Emulators> {
        if chunk == 0 {
            return Err(SphError::Settings("a j chunk of 0 particles".into()));
        }
        self.chunk = chunk;
        Ok(self)
    }

    /// The j chunk length.
    pub fn chunk(&self) -> usize {
        self.chunk
    }
}

/// Where the stages compute (module text).
pub enum Device<'a> {
    /// A board session (real or mock) with the shipped pipelines, loaded as each stage
    /// needs them.
    Board(&'a mut Session),
    /// A board session with the pipelines of `pipelines`.
    BoardWith {
        /// The session.
        session: &'a mut Session,
        /// The containers it loads.
        pipelines: &'a Pipelines,
    },
    /// The pipelines on the emulator.
    Emulator(&'a Emulators),
    /// float64 over the same lists, on `threads` threads per group (0: all cores).
    Native {
        /// Threads.
        threads: usize,
    },
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Stage {
    Density,
    Force,
}

impl Stage {
    fn name(self) -> &'static str {
        match self {
            Stage::Density => "sph_density",
            Stage::Force => "sph_force",
        }
    }
}

/// Loads `stage` of `p` into the session unless its design is loaded already, then runs.
fn on_board(
    s: &mut Session,
    p: &Pipelines,
    stage: Stage,
    i: &HostArrays,
    j: &HostArrays,
) -> Result<HostArrays> {
    let (bs, bytes) = p.stage(stage);
    let loaded = s.design().map(|d| d.id == bs.design_id());
    if !matches!(loaded, Ok(true)) {
        s.load_bytes(bytes.to_vec(), stage.name())?;
    }
    Ok(s.run(i, j)?)
}

impl Device<'_> {
    fn run(
        &mut self,
        stage: Stage,
        shipped: &mut Option<Pipelines>,
        i: &HostArrays,
        j: &HostArrays,
        visc: Viscosity,
    ) -> Result<HostArrays> {
        Ok(match self {
            Device::Board(s) => {
                let p = match shipped {
                    Some(p) => p,
                    None => shipped.insert(Pipelines::shipped()?),
                };
                on_board(s, p, stage, i, j)?
            }
            Device::BoardWith { session, pipelines } => on_board(session, pipelines, stage, i, j)?,
            Device::Emulator(e) => {
                let codec = match stage {
                    Stage::Density => &e.density,
                    Stage::Force => &e.force,
                };
                let r = run_direct(codec, i, j, e.chunk, e.evaluator)?;
                accumulate(codec, i.n, &r)?
            }
            Device::Native { threads } => match stage {
                Stage::Density => crate::reference::sph_density(i, j, *threads)?,
                Stage::Force => crate::reference::sph_force_with(i, j, *threads, visc)?,
            },
        })
    }
}

/// Rounds `x` to `p` significant bits, to nearest even (the host conversion of a float
/// format, exponent range aside).
fn round_bits(x: f64, p: u32) -> f64 {
    let drop = 52 - (p - 1);
    let b = x.to_bits();
    let mask = (1u64 << drop) - 1;
    let (low, half) = (b & mask, 1u64 << (drop - 1));
    let mut hi = b & !mask;
    if low > half || (low == half && (b >> drop) & 1 == 1) {
        hi += 1 << drop;
    }
    f64::from_bits(hi)
}

/// The SPH scheme of a simulation: the equation of state and the neighbour algorithm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sph {
    /// The equation of state.
    pub eos: IdealGas,
    /// The neighbour algorithm.
    pub algorithm: Algorithm,
    /// The artificial viscosity's alpha and beta (eq. 10; by default 1 and 2).
    pub viscosity: Viscosity,
}

/// Values per particle of a host array.
fn gather(src: &[f64], width: usize, idx: &[u32], out: &mut Vec<f64>) {
    out.clear();
    out.reserve(idx.len() * width);
    for &k in idx {
        let k = k as usize;
        out.extend_from_slice(&src[k * width..(k + 1) * width]);
    }
}

/// Per-particle arrays in global order, keyed by host name with their widths.
struct Sorted {
    arrays: Vec<(&'static str, usize, Vec<f64>)>,
}

impl Sorted {
    fn new(order: &[u32], fields: Vec<(&'static str, usize, Vec<f64>)>) -> Sorted {
        let mut arrays = Vec::new();
        for (name, width, caller) in fields {
            let mut v = Vec::new();
            gather(&caller, width, order, &mut v);
            arrays.push((name, width, v));
        }
        Sorted { arrays }
    }

    fn host(&self, names: &[&str], idx: &[u32]) -> HostArrays {
        let mut h = HostArrays::new(idx.len());
        for (name, width, v) in &self.arrays {
            if names.contains(name) {
                let mut out = Vec::new();
                gather(v, *width, idx, &mut out);
                h.values.insert(name.to_string(), out);
            }
        }
        h
    }
}

fn flat3(v: &[[f64; 3]]) -> Vec<f64> {
    v.iter().flatten().copied().collect()
}

impl Sph {
    /// An ideal gas of adiabatic index `gamma` with `algorithm`.
    pub fn new(gamma: f64, algorithm: Algorithm) -> Result<Sph> {
        if !(gamma.is_finite() && gamma > 1.0) {
            return Err(SphError::Settings(format!(
                "gamma = {gamma}: the adiabatic index must be finite and above 1"
            )));
        }
        if let Algorithm::B { n_group: 0 } = algorithm {
            return Err(SphError::Settings(
                "algorithm B with n_group = 0: give the group size (the seed: 100 - 200)".into(),
            ));
        }
        Ok(Sph {
            eos: IdealGas { gamma },
            algorithm,
            viscosity: Viscosity::default(),
        })
    }

    /// The same scheme with the artificial viscosity's `alpha` and `beta` (eq. 10; module
    /// text "Viscosity" for what is refused).
    pub fn with_viscosity(self, alpha: f64, beta: f64) -> Result<Sph> {
        let viscosity =
            Viscosity::new(alpha, beta).map_err(|e| SphError::Settings(e.to_string()))?;
        Ok(Sph { viscosity, ..self })
    }

    /// Checks the particles and builds the cell list and the j-lists of the algorithm.
    pub fn plan(&self, p: &Particles) -> Result<Plan> {
        p.validate()?;
        let h_max = p.h.iter().copied().fold(0.0, f64::max);
        let x_max = p.x.iter().flatten().map(|c| c.abs()).fold(0.0, f64::max);
        let width = index::radius(h_max, h_max, x_max);
        // Cells of the positions as the pipelines hold them: particles that the format
        // cannot tell apart share a cell (the margins of the radii cover the rounding).
        let xr: Vec<[f64; 3]> =
            p.x.iter()
                .map(|x| x.map(|c| round_bits(c, PIPELINE_MANTISSA + 1)))
                .collect();
        let cells = CellList::new(&xr, width);
        self.check_separation(p, &cells)?;
        let h: Vec<f64> = cells.order.iter().map(|&k| p.h[k as usize]).collect();
        let groups = match self.algorithm {
            Algorithm::Direct => {
                let all: Vec<u32> = (0..p.len() as u32).collect();
                vec![Group {
                    i: all.clone(),
                    j: all,
                }]
            }
            Algorithm::A => index::lists_a(&cells, &h, h_max, x_max),
            Algorithm::B { n_group } => index::lists_b(&cells, &h, h_max, x_max, n_group),
        };
        Ok(Plan {
            cells,
            groups,
            algorithm: self.algorithm,
        })
    }

    /// Refuses two particles at different places with the same rounded position (the
    /// cells are those of the rounded positions, so only pairs within a cell compare).
    fn check_separation(&self, p: &Particles, cells: &CellList) -> Result<()> {
        let mut cell: Vec<(u64, usize)> = Vec::new();
        // One key per rounded position: bit-equal positions get equal keys; equal keys
        // are then compared in full.
        let key = |x: &[f64; 3]| {
            let b = x.map(f64::to_bits);
            b[0] ^ b[1].rotate_left(21) ^ b[2].rotate_left(42)
        };
        for (a, b) in cells.cells() {
            if b - a < 2 {
                continue;
            }
            cell.clear();
            cell.extend((a..b).map(|s| (key(&cells.x[s]), s)));
            cell.sort_unstable();
            // Every pair within a run of equal keys (almost always one position, or a
            // true duplicate; a collision of different positions only costs compares).
            for run in cell.chunk_by(|u, v| u.0 == v.0).filter(|r| r.len() > 1) {
                for (q, &(_, sa)) in run.iter().enumerate() {
                    for &(_, sb) in &run[q + 1..] {
                        let (a, b) = (cells.order[sa] as usize, cells.order[sb] as usize);
                        if cells.x[sa] == cells.x[sb] && p.x[a] != p.x[b] {
                            let d = [0, 1, 2].map(|c| p.x[a][c] - p.x[b][c]);
                            let (a, b) = (a.min(b), a.max(b));
                            return Err(SphError::Unseparated {
                                a,
                                b,
                                distance: (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt(),
                                mantissa: PIPELINE_MANTISSA,
                            });
                        }
                    }
                }
            }
        }
        Ok(())
    }

    /// Runs `stage` over the plan's groups; returns the named results in global order.
    fn run_groups(
        &self,
        dev: &mut Device<'_>,
        stage: Stage,
        plan: &Plan,
        sorted: &Sorted,
        outputs: &[(&'static str, usize)],
    ) -> Result<Vec<Vec<f64>>> {
        let (i_names, j_names): (&[&str], &[&str]) = match stage {
            Stage::Density => (&["x", "v", "h"], &["x", "v", "m", "h"]),
            Stage::Force => (
                &["x", "v", "h", "rho", "pr", "c", "f"],
                &["x", "v", "m", "h", "rho", "pr", "c", "f"],
            ),
        };
        let n = plan.cells.len();
        let mut out: Vec<Vec<f64>> = outputs.iter().map(|(_, w)| vec![0.0; n * w]).collect();
        let mut shipped = None;
        for g in &plan.groups {
            if g.i.is_empty() {
                continue;
            }
            let i = sorted.host(i_names, &g.i);
            let j = sorted.host(j_names, &g.j);
            let r = dev
                .run(stage, &mut shipped, &i, &j, self.viscosity)
                .map_err(|e| SphError::Group {
                    stage: stage.name(),
                    count: g.i.len(),
                    first: g
                        .i
                        .iter()
                        .take(8)
                        .map(|&k| plan.cells.order[k as usize] as usize)
                        .collect(),
                    more: if g.i.len() > 8 { ", ..." } else { "" },
                    source: Box::new(e),
                })?;
            for ((name, width), dst) in outputs.iter().zip(out.iter_mut()) {
                let v = r
                    .values
                    .get(*name)
                    .ok_or_else(|| crate::Error::WrongPipeline {
                        name: stage.name().into(),
                        reason: format!("it returned no `{name}`"),
                    })?;
                for (q, &k) in g.i.iter().enumerate() {
                    let k = k as usize;
                    dst[k * width..(k + 1) * width].copy_from_slice(&v[q * width..(q + 1) * width]);
                }
            }
        }
        // Never NaN: name the first particle with a result that is not finite.
        for ((name, width), v) in outputs.iter().zip(&out) {
            if let Some(bad) = v.iter().position(|x| !x.is_finite()) {
                return Err(SphError::BadResult {
                    stage: stage.name(),
                    index: plan.cells.order[bad / width] as usize,
                    what: name,
                    value: v[bad],
                });
            }
        }
        Ok(out)
    }

    /// Stage 1 over the plan: density, `rho div v`, `rho curl v`, neighbour count.
    pub fn density(&self, dev: &mut Device<'_>, p: &Particles, plan: &Plan) -> Result<Density> {
        self.check_plan(p, plan)?;
        let order = &plan.cells.order;
        let sorted = Sorted::new(
            order,
            vec![
                ("x", 3, flat3(&p.x)),
                ("v", 3, flat3(&p.v)),
                ("m", 1, p.m.clone()),
                ("h", 1, p.h.clone()),
            ],
        );
        let outs = [
            ("rho", 1),
            ("divv", 1),
            ("rotx", 1),
            ("roty", 1),
            ("rotz", 1),
            ("nnb", 1),
        ];
        let r = self.run_groups(dev, Stage::Density, plan, &sorted, &outs)?;
        let n = p.len();
        let mut d = Density {
            rho: vec![0.0; n],
            rho_divv: vec![0.0; n],
            rho_curl: vec![[0.0; 3]; n],
            nnb: vec![0.0; n],
        };
        for (s, &k) in order.iter().enumerate() {
            let k = k as usize;
            d.rho[k] = r[0][s];
            d.rho_divv[k] = r[1][s];
            d.rho_curl[k] = [r[2][s], r[3][s], r[4][s]];
            d.nnb[k] = r[5][s];
        }
        Ok(d)
    }

    fn check_plan(&self, p: &Particles, plan: &Plan) -> Result<()> {
        if plan.cells.len() != p.len() {
            return Err(SphError::Settings(format!(
                "a plan for {} particles used with {}: call Sph::plan again",
                plan.cells.len(),
                p.len()
            )));
        }
        Ok(())
    }

    /// The host step between the stages for every particle ([`pgr::sph`]): pressure term,
    /// sound speed and the switch of eq. 12 (`f = 0` for cold static gas).
    pub fn host_step(&self, p: &Particles, d: &Density) -> Result<Vec<ForceInputs>> {
        let g = self.eos.gamma;
        let n = p.len();
        // First every check (the first bad particle is named), then a straight loop of
        // the same operations the compiler can vectorise: the same bits as one call of
        // `force_inputs` per particle.
        for k in 0..n {
            pgr::sph::check_inputs(g, d.rho[k], d.rho_divv[k], d.rho_curl[k], p.u[k], p.h[k])
                .map_err(|fault| SphError::HostStep { index: k, fault })?;
        }
        let (rho, divv, curl) = (&d.rho[..n], &d.rho_divv[..n], &d.rho_curl[..n]);
        let (u, h) = (&p.u[..n], &p.h[..n]);
        Ok((0..n)
            .map(|k| pgr::sph::force_inputs(g, rho[k], divv[k], curl[k], u[k], h[k]))
            .collect())
    }

    /// Stage 2 over the plan: acceleration and `du/dt` from the host step's inputs.
    pub fn force(
        &self,
        dev: &mut Device<'_>,
        p: &Particles,
        plan: &Plan,
        s: &[ForceInputs],
    ) -> Result<Forces> {
        self.check_plan(p, plan)?;
        if s.len() != p.len() {
            return Err(SphError::Lengths {
                what: "the host step's inputs",
                got: s.len(),
                n: p.len(),
            });
        }
        let order = &plan.cells.order;
        let col = |f: fn(&ForceInputs) -> f64| s.iter().map(f).collect::<Vec<f64>>();
        // The pipelines take alpha and beta in c and f; float64 takes them as they are.
        let (c, f) = if matches!(dev, Device::Native { .. }) {
            (col(|f| f.c), col(|f| f.f))
        } else {
            let visc = self.viscosity;
            s.iter().map(|x| visc.pipeline(x.c, x.f)).unzip()
        };
        let sorted = Sorted::new(
            order,
            vec![
                ("x", 3, flat3(&p.x)),
                ("v", 3, flat3(&p.v)),
                ("m", 1, p.m.clone()),
                ("h", 1, p.h.clone()),
                ("rho", 1, col(|f| f.rho)),
                ("pr", 1, col(|f| f.pr)),
                ("c", 1, c),
                ("f", 1, f),
            ],
        );
        let r = self.run_groups(dev, Stage::Force, plan, &sorted, &[("a", 3), ("dudt", 1)])?;
        let n = p.len();
        let mut out = Forces {
            a: vec![[0.0; 3]; n],
            dudt: vec![0.0; n],
        };
        for (q, &k) in order.iter().enumerate() {
            let k = k as usize;
            out.a[k] = [r[0][3 * q], r[0][3 * q + 1], r[0][3 * q + 2]];
            out.dudt[k] = r[1][q];
        }
        Ok(out)
    }

    /// One force evaluation of a step: plan, stage 1, host step, stage 2.
    pub fn step(&self, dev: &mut Device<'_>, p: &Particles) -> Result<StepResult> {
        let plan = self.plan(p)?;
        let density = self.density(dev, p, &plan)?;
        let inputs = self.host_step(p, &density)?;
        let forces = self.force(dev, p, &plan, &inputs)?;
        Ok(StepResult {
            plan,
            density,
            inputs,
            forces,
        })
    }

    /// Adapts the smoothing lengths to `target` neighbours within `2 h_ij` (the count
    /// stage 1 reports, the particle itself included), for at most `max_iter` rounds of
    /// stage 1. Every particle whose count is more than `tol` off moves its h: by `(target
    /// / n)^(1/3)` (kept within 1/2 .. 2) until its count has been seen on both sides of
    /// the target, then by bisection (geometric mean) between the largest h seen too low
    /// and the smallest seen too high (the neighbours' h move too, so a bound the count
    /// contradicts is dropped, and so is a bracket narrower than 1/64 in h). Returns the last stage 1 (the one of the final h)
    /// and the rounds taken; an error naming a particle whose count is still off after
    /// `max_iter` rounds.
    pub fn adapt_h(
        &self,
        dev: &mut Device<'_>,
        p: &mut Particles,
        target: f64,
        tol: f64,
        max_iter: usize,
    ) -> Result<(Density, usize)> {
        if !(target.is_finite() && target >= 1.0 && tol.is_finite() && tol >= 0.0) {
            return Err(SphError::Settings(format!(
                "target {target} neighbours with tolerance {tol}: need target >= 1, tol >= 0"
            )));
        }
        let n = p.len();
        let (mut lo, mut hi) = (vec![0.0f64; n], vec![f64::INFINITY; n]);
        let mut rounds = 0;
        loop {
            let plan = self.plan(p)?;
            let d = self.density(dev, p, &plan)?;
            rounds += 1;
            let off: Vec<usize> = (0..n)
                .filter(|&k| (d.nnb[k] - target).abs() > tol)
                .collect();
            if off.is_empty() {
                return Ok((d, rounds));
            }
            if rounds >= max_iter {
                let k = off[0];
                return Err(SphError::Settings(format!(
                    "smoothing lengths: after {rounds} rounds particle {k} has {} neighbours \
                     (target {target} +- {tol}, h = {}): allow more rounds or a wider tolerance",
                    d.nnb[k], p.h[k]
                )));
            }
            for k in off {
                let h = p.h[k];
                // The neighbours' h move too: a bound the count contradicts is stale.
                if d.nnb[k] < target {
                    lo[k] = lo[k].max(h);
                    if hi[k] <= h {
                        hi[k] = f64::INFINITY;
                    }
                } else {
                    hi[k] = hi[k].min(h);
                    if lo[k] >= h {
                        lo[k] = 0.0;
                    }
                }
                // A bracket narrower than the count resolves (about 1.5 % in h) with the
                // count still off is stale on one side we cannot tell: drop it.
                if hi[k] < lo[k] * (1.0 + 1.0 / 64.0) {
                    (lo[k], hi[k]) = (0.0, f64::INFINITY);
                }
                p.h[k] = if lo[k] > 0.0 && hi[k].is_finite() && lo[k] < hi[k] {
                    (lo[k] * hi[k]).sqrt()
                } else {
                    h * (target / d.nnb[k].max(1.0)).cbrt().clamp(0.5, 2.0)
                };
            }
        }
    }
}

/// What [`Sph::step`] computed.
#[derive(Debug, Clone)]
pub struct StepResult {
    /// The neighbour search.
    pub plan: Plan,
    /// Stage 1.
    pub density: Density,
    /// The host step.
    pub inputs: Vec<ForceInputs>,
    /// Stage 2.
    pub forces: Forces,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rounding_to_the_pipelines_bits() {
        assert_eq!(round_bits(1.0, 17), 1.0);
        // 1 + 2^-17 is a tie between 1 and 1 + 2^-16: to even, 1.
        assert_eq!(round_bits(1.0 + 2f64.powi(-17), 17), 1.0);
        assert_eq!(
            round_bits(1.0 + 3.0 * 2f64.powi(-17), 17),
            1.0 + 2f64.powi(-15)
        );
        assert_eq!(round_bits(-1.0 - 2f64.powi(-16), 17), -1.0 - 2f64.powi(-16));
        assert_eq!(round_bits(0.0, 17), 0.0);
    }
}
