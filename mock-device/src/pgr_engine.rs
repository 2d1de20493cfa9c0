//! The PGR emulator as the arithmetic of a mock chip: [`PgrEngine`].
//!
//! A mock chip configured with a `.pgb` container (`docs/bitstream-format.md`) computes
//! what the pipeline in it computes, bit for bit: [`PgrEngine::load`](Engine::load) parses
//! the container with `progrape_bitstreams::pgb`, rebuilds the pipeline from its `mock`
//! payload and binds a [`pgr::emu::Emulator`] to it; [`PgrEngine::compute`](Engine::compute)
//! unpacks the chip's i-registers and j-memory into device words ([`pack::BusLayout`]),
//! runs the emulator on them ([`pgr::emu::Emulator::run_prepared`] over the j-memory
//! prepared once per load, bit for bit [`pgr::emu::Emulator::run_words`]: no host
//! conversion inside the board, the host has converted already) and packs the accumulators into the
//! chip's 64-bit result words, slot after slot, `FWORDS` each: the layout of a DMA block's
//! payload (`progrape_iface::write_dma_block`).
//!
//! The engine batches ([`Engine::batches`]): the board gives it the jobs of all chips of
//! its design at once, and it runs their i-particles side by side in one emulator call
//! over the j-memory, unpacked once while its words stay the same (the board broadcasts
//! j to all four chips); the evaluator's threads split that call's i-particles.
//!
//! # The payload
//!
//! The driver streams whatever bytes it is given; for a mock chip those are
//! [`crate::config_image`] of the **whole `.pgb` file**. The container carries what the
//! chip must report (design id and geometry, the design block of
//! `docs/bioler3-interface.md`) next to the program, so the chip reports exactly what the
//! host will compare against. The latency reported is the pipeline's
//! ([`pgr::ir::Timing::latency`]). Anything the container reader refuses (bad magic,
//! truncation, checksum, another part, a geometry the board cannot hold), a container
//! without a `mock` payload or one whose pipeline the emulator cannot evaluate is an
//! [`EngineError::BadPayload`], which the board reports as `CFG_STATUS.CRC_ERROR`.
//!
//! # Using it
//!
//! ```no_run
//! use progrape_driver::board::{Board, BoardOptions, ChipLoad, Design};
//! use progrape_iface::ChipGeometry;
//! use progrape_mock::pgr_engine::PgrEngine;
//! use progrape_mock::{MockBoard, MockConfig, config_image};
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let bytes = std::fs::read("bitstreams/gravity_g5.pgb")?;
//! let bs = progrape_bitstreams::Bitstream::parse(&bytes)?;
//! let mock = MockBoard::new(MockConfig::default(), |_| Box::new(PgrEngine::new()))?;
//! let mut board = Board::open(Box::new(mock.clone()), BoardOptions::default())?;
//! let g = bs.geometry();
//! let geometry = ChipGeometry::new(
//!     g.npipe as usize, g.nvmp as usize, g.jmem_depth as usize,
//!     g.jwords as usize, g.iwords as usize, g.fwords as usize,
//! )?;
//! let expected = Design { id: bs.design_id(), geometry };
//! let image = config_image(&bytes)?;
//! let loads: Vec<ChipLoad<'_>> = (0..4)
//!     .map(|chip| ChipLoad { chip, payload: &image, expected })
//!     .collect();
//! board.configure(&loads)?;
//! # Ok(())
//! # }
//! ```

// The emulator's errors are `pgr`'s; see `pack`.
#![allow(clippy::result_large_err)]

/// The bus layout and the host codec, shared with the host (they live in `pgr::emu`).
pub use pgr::emu::pack;

use pgr::emu::{DeviceWords, Emulator, Evaluator, PreparedJ};
use pgr::ir::Role;
use progrape_bitstreams::pgb::Bitstream;
use progrape_iface::ChipGeometry;

use crate::engine::{Engine, EngineError, Identity, Job};
pub use pack::{BusLayout, HostCodec, PackError};

/// A design loaded into a [`PgrEngine`].
#[derive(Debug, Clone)]
struct Loaded {
    emu: Emulator,
    layout: BusLayout,
    identity: Identity,
}

/// A mock chip's arithmetic: the emulator of the pipeline in the `.pgb` container it was
/// configured with (see the module documentation). A clone has the same design and
/// evaluator and an empty j-memory cache (it prepares its own on its first run).
#[derive(Debug)]
pub struct PgrEngine {
    evaluator: Evaluator,
    loaded: Option<Loaded>,
    /// The j-memory words of the last run and their device words prepared for the
    /// emulator ([`Emulator::prepare_j`]: unpacked, checked and planned once, with the
    /// evaluator's workspaces kept between runs): a j-set the host loaded once serves
    /// many runs (one per i batch), and unpacking and planning it again for each would
    /// cost more than the emulator's own work on a few i-particles.
    j_cache: Option<JCache>,
    /// The i-registers of a batch of chips side by side (kept between runs).
    i_words: Vec<u32>,
}

/// The cached j-set of a [`PgrEngine`]: the j-memory words, prepared for the engine's
/// evaluator (run on its threads, or on one for [`Engine::compute_batch_alone`]).
#[derive(Debug)]
struct JCache {
    words: Vec<u32>,
    nj: usize,
    prepared: PreparedJ,
}

impl Clone for PgrEngine {
    fn clone(&self) -> Self {
        PgrEngine {
            evaluator: self.evaluator,
            loaded: self.loaded.clone(),
            j_cache: None,
            i_words: Vec::new(),
        }
    }
}

impl Default for PgrEngine {
    fn default() -> Self {
        PgrEngine::new()
    }
}

impl PgrEngine {
    /// An unconfigured engine using the fast evaluator on all cores (bit-identical to the
    /// reference evaluator; `pgr`'s tests prove it).
    pub fn new() -> PgrEngine {
        PgrEngine::with_evaluator(Evaluator::fast())
    }

    /// An unconfigured engine using `evaluator` (for example one thread per chip, or the
    /// reference interpreter).
    pub fn with_evaluator(evaluator: Evaluator) -> PgrEngine {
        PgrEngine {
            evaluator,
            loaded: None,
            j_cache: None,
            i_words: Vec::new(),
        }
    }

    /// The emulator of the loaded design, if any.
    pub fn emulator(&self) -> Option<&Emulator> {
        self.loaded.as_ref().map(|l| &l.emu)
    }

    /// Reads a container and builds everything a run needs.
    fn build(payload: &[u8]) -> Result<Loaded, String> {
        let bs = Bitstream::parse(payload).map_err(|e| format!("not a loadable .pgb: {e}"))?;
        let pipeline = bs
            .mock_pipeline()
            .ok_or_else(|| {
                format!(
                    "container `{}` has no `mock` payload (a hardware-only container): \
                     rebuild it with the emulator program",
                    bs.name()
                )
            })?
            .map_err(|e| format!("the mock program of `{}` does not build: {e}", bs.name()))?;
        let emu = Emulator::new(&pipeline)
            .map_err(|e| format!("the emulator cannot run `{}`: {e}", bs.name()))?;
        let layout = BusLayout::new(&pipeline.interface).map_err(|e| e.to_string())?;
        layout.check_emulator(&emu).map_err(|e| e.to_string())?;
        let g = bs.geometry();
        let as_usize = |v: u32| v as usize;
        let geometry = ChipGeometry::new(
            as_usize(g.npipe),
            as_usize(g.nvmp),
            as_usize(g.jmem_depth),
            as_usize(g.jwords),
            as_usize(g.iwords),
            as_usize(g.fwords),
        )
        .map_err(|e| format!("container `{}`: {e}", bs.name()))?;
        for (what, header, packed) in [
            ("JWORDS", geometry.jwords(), layout.words(Role::J)),
            ("IWORDS", geometry.iwords(), layout.words(Role::I)),
            ("FWORDS", geometry.fwords(), layout.words(Role::Result)),
        ] {
            if header != packed {
                return Err(format!(
                    "container `{}` says {what} = {header}, its pipeline packs into {packed}",
                    bs.name()
                ));
            }
        }
        let latency_cycles = pipeline.timing().latency;
        tracing::debug!(
            name = bs.name(),
            id = format_args!("{:#x}", bs.design_id()),
            latency_cycles,
            "pgr engine: design loaded"
        );
        Ok(Loaded {
            emu,
            layout,
            identity: Identity {
                design_id: bs.design_id(),
                geometry,
                latency_cycles,
            },
        })
    }
}

impl Engine for PgrEngine {
    fn load(&mut self, payload: &[u8]) -> Result<Identity, EngineError> {
        // A failed load leaves the chip unconfigured: forget the old design first.
        self.loaded = None;
        self.j_cache = None;
        let loaded =
            PgrEngine::build(payload).map_err(|reason| EngineError::BadPayload { reason })?;
        let identity = loaded.identity;
        self.loaded = Some(loaded);
        Ok(identity)
    }

    fn compute(&mut self, job: &Job<'_>, results: &mut [u64]) -> Result<(), EngineError> {
        self.compute_batch(std::slice::from_ref(job), &mut [results])
            .pop()
            .unwrap_or_else(|| {
                Err(EngineError::Compute {
                    reason: "no outcome".to_string(),
                })
            })
    }

    fn batches(&self) -> bool {
        true
    }

    /// One emulator call for every job whose j-memory holds the same j-particles as the
    /// first's (the board broadcasts j to all four chips): their i-particles side by
    /// side over the j-set unpacked once, on the evaluator's threads. A job with other
    /// j-particles runs on its own after them.
    fn compute_batch(
        &mut self,
        jobs: &[Job<'_>],
        results: &mut [&mut [u64]],
    ) -> Vec<Result<(), EngineError>> {
        self.batch(jobs, results, false)
    }

    /// As `compute_batch`, on one thread of the evaluator (bit for bit the same results:
    /// the thread split does not change any, `pgr`'s tests).
    fn compute_batch_alone(
        &mut self,
        jobs: &[Job<'_>],
        results: &mut [&mut [u64]],
    ) -> Vec<Result<(), EngineError>> {
        self.batch(jobs, results, true)
    }
}

impl PgrEngine {
    /// `compute_batch` with the evaluator of the engine, or on one thread (`alone`).
    fn batch(
        &mut self,
        jobs: &[Job<'_>],
        results: &mut [&mut [u64]],
        alone: bool,
    ) -> Vec<Result<(), EngineError>> {
        let fail = |reason: String| Err(EngineError::Compute { reason });
        let mut outcomes: Vec<Result<(), EngineError>> = Vec::with_capacity(jobs.len());
        let Some(loaded) = self.loaded.as_ref() else {
            return jobs
                .iter()
                .map(|_| fail("no design is loaded".to_string()))
                .collect();
        };
        // The jobs that may run, each checked as a chip checks its run.
        let mut ok = Vec::with_capacity(jobs.len());
        for (job, out) in jobs.iter().zip(results.iter()) {
            let g = loaded.identity.geometry;
            let checked = if job.geometry != g {
                fail(format!(
                    "the run is for {:?}, the loaded design is {g:?}",
                    job.geometry
                ))
            } else if job.ni > g.slots() || job.nj > g.jmem_depth() {
                fail(format!(
                    "{} i-particles and {} j-particles: the design has {} slots and a \
                     j-memory of {}",
                    job.ni,
                    job.nj,
                    g.slots(),
                    g.jmem_depth()
                ))
            } else if job.i_words.len() != job.ni * g.iwords()
                || job.j_words.len() != job.nj * g.jwords()
                || out.len() != job.ni * g.fwords()
            {
                fail(format!(
                    "{} i-register words, {} j-memory words and room for {} results for \
                     {} i- and {} j-particles of {}, {} and {} words",
                    job.i_words.len(),
                    job.j_words.len(),
                    out.len(),
                    job.ni,
                    job.nj,
                    g.iwords(),
                    g.jwords(),
                    g.fwords()
                ))
            } else {
                Ok(())
            };
            ok.push(checked.is_ok());
            outcomes.push(checked);
        }
        // The first runnable job's j-memory, and the runnable jobs that hold the same.
        let mut pending: Vec<usize> = (0..jobs.len()).filter(|&k| ok[k]).collect();
        while let Some(&first) = pending.first() {
            if let Err(reason) = self.cache_j(&jobs[first]) {
                for &k in &pending {
                    outcomes[k] = fail(reason.clone());
                }
                break;
            }
            // A job whose j-memory is the first's very slice (the board hands chips
            // filled alike one slice) holds the cached set without a comparison.
            let lead = jobs[first].j_words;
            let (now, later): (Vec<usize>, Vec<usize>) = pending.iter().partition(|&&k| {
                let j = jobs[k].j_words;
                k == first
                    || (jobs[k].nj == jobs[first].nj
                        && std::ptr::eq(j.as_ptr(), lead.as_ptr())
                        && j.len() == lead.len())
                    || self.holds_j(&jobs[k])
            });
            pending = later;
            if let Err(reason) = self.run_group(jobs, results, &now, alone) {
                for &k in &now {
                    outcomes[k] = fail(reason.clone());
                }
            }
        }
        outcomes
    }
}

impl PgrEngine {
    /// Makes the j-memory of `job` the cached j-set, prepared for the evaluator: unpacked
    /// again only when its words or its count changed (a comparison of the words, far
    /// cheaper than unpacking them).
    fn cache_j(&mut self, job: &Job<'_>) -> Result<(), String> {
        if self.holds_j(job) {
            return Ok(());
        }
        self.j_cache = None;
        let loaded = self.loaded.as_ref().ok_or("no design is loaded")?;
        let j = loaded
            .layout
            .unpack32(Role::J, job.j_words, job.nj)
            .map_err(|e| e.to_string())?;
        let prepared = loaded
            .emu
            .prepare_j(&j, self.evaluator)
            .map_err(|e| e.to_string())?;
        self.j_cache = Some(JCache {
            words: job.j_words.to_vec(),
            nj: job.nj,
            prepared,
        });
        Ok(())
    }

    /// Whether the cached j-set is the j-memory of `job`.
    fn holds_j(&self, job: &Job<'_>) -> bool {
        match &self.j_cache {
            Some(c) => c.nj == job.nj && c.words.as_slice() == job.j_words,
            None => false,
        }
    }

    /// Runs the jobs `group` (all on the cached j-set) in one emulator call: their
    /// i-registers side by side, the results split back per job.
    fn run_group(
        &mut self,
        jobs: &[Job<'_>],
        results: &mut [&mut [u64]],
        group: &[usize],
        alone: bool,
    ) -> Result<(), String> {
        let loaded = self.loaded.as_ref().ok_or("no design is loaded")?;
        let Some(j) = self.j_cache.as_ref().map(|c| &c.prepared) else {
            return Err("the j-memory cache is empty".to_string());
        };
        self.i_words.clear();
        let mut ni = 0;
        for &k in group {
            self.i_words.extend_from_slice(jobs[k].i_words);
            ni += jobs[k].ni;
        }
        let i = loaded
            .layout
            .unpack32(Role::I, &self.i_words, ni)
            .map_err(|e| e.to_string())?;
        // One call: the emulator splits the i-particles over its threads itself (or runs
        // them on this one, `alone`), over the j-set planned once per j-memory load (bit
        // for bit `run_words`).
        let acc = if alone {
            loaded.emu.run_prepared_on(j, &i, 1)
        } else {
            loaded.emu.run_prepared(j, &i)
        }
        .map_err(|e| e.to_string())?;
        let mut first = 0;
        for &k in group {
            let n = jobs[k].ni;
            let part = DeviceWords {
                n,
                per_particle: acc.per_particle,
                words: acc.words[first * acc.per_particle..(first + n) * acc.per_particle].to_vec(),
            };
            first += n;
            loaded
                .layout
                .pack_results(&part, results[k])
                .map_err(|e| e.to_string())?;
        }
        Ok(())
    }
}
