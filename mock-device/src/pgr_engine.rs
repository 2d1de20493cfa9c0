//! The PGR emulator as the arithmetic of a mock chip: [`PgrEngine`].
//!
//! A mock chip configured with a `.pgb` container (`docs/bitstream-format.md`) computes
//! what the pipeline in it computes, bit for bit: [`PgrEngine::load`](Engine::load) parses
//! the container with `progrape_bitstreams::pgb`, rebuilds the pipeline from its `mock`
//! payload and binds a [`pgr::emu::Emulator`] to it; [`PgrEngine::compute`](Engine::compute)
//! unpacks the chip's i-registers and j-memory into device words ([`pack::BusLayout`]),
//! runs the emulator on them ([`pgr::emu::Emulator::run_words`]: no host conversion
//! inside the board, the host has converted already) and packs the accumulators into the
//! chip's 64-bit result words, slot after slot, `FWORDS` each: the layout of a DMA block's
//! payload (`progrape_iface::write_dma_block`).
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

use pgr::emu::{DeviceWords, Emulator, Evaluator};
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
/// configured with (see the module documentation).
#[derive(Debug, Clone)]
pub struct PgrEngine {
    evaluator: Evaluator,
    loaded: Option<Loaded>,
    /// The j-memory words of the last run and their unpacked device words: a j-set the
    /// host loaded once serves many runs (one per i batch), and unpacking it again for
    /// each would cost more than the emulator's own work on a few i-particles.
    j_cache: Option<(Vec<u32>, DeviceWords)>,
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
        let fail = |reason: String| EngineError::Compute { reason };
        let loaded = self
            .loaded
            .as_ref()
            .ok_or_else(|| fail("no design is loaded".to_string()))?;
        let g = loaded.identity.geometry;
        if job.geometry != g {
            return Err(fail(format!(
                "the run is for {:?}, the loaded design is {g:?}",
                job.geometry
            )));
        }
        if job.ni > g.slots() || job.nj > g.jmem_depth() {
            return Err(fail(format!(
                "{} i-particles and {} j-particles: the design has {} slots and a j-memory \
                 of {}",
                job.ni,
                job.nj,
                g.slots(),
                g.jmem_depth()
            )));
        }
        let i = loaded
            .layout
            .unpack32(Role::I, job.i_words, job.ni)
            .map_err(|e| fail(e.to_string()))?;
        // The j-memory as of this run: unpacked again only when its words or its count
        // changed (a comparison of the words, far cheaper than unpacking them).
        let fresh = match &self.j_cache {
            Some((words, j)) => j.n != job.nj || words.as_slice() != job.j_words,
            None => true,
        };
        if fresh {
            self.j_cache = None;
            let j = loaded
                .layout
                .unpack32(Role::J, job.j_words, job.nj)
                .map_err(|e| fail(e.to_string()))?;
            self.j_cache = Some((job.j_words.to_vec(), j));
        }
        let Some((_, j)) = &self.j_cache else {
            return Err(fail("the j-memory cache is empty".to_string()));
        };
        let acc = loaded
            .emu
            .run_words(&i, j, self.evaluator)
            .map_err(|e| fail(e.to_string()))?;
        loaded
            .layout
            .pack_results(&acc, results)
            .map_err(|e| fail(e.to_string()))
    }
}
