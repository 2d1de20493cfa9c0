//! The compute engine behind each chip: what a configuration payload turns into.
//!
//! The board model knows registers, memories and DMA; what the pipelines compute is an
//! [`Engine`]'s business. Each of the four chips owns one engine instance. On a successful
//! configuration the chip hands the payload (the bytes framed by
//! [`crate::config_image`]) to [`Engine::load`], which says what design it now runs
//! ([`Identity`]); on `PIPE_CTRL.RUN` the chip hands the engine its i-registers and
//! j-memory ([`Job`]) and stores what [`Engine::compute`] writes as the chip's results.
//!
//! The PGR emulator binding implements this trait elsewhere; this crate ships no engine.

use progrape_iface::ChipGeometry;

/// What a chip reports once configured: its design block registers and its latency.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Identity {
    /// The 64-bit design id (`DESIGN_ID_LO/HI`), the one recorded in the `.pgb` container.
    pub design_id: u64,
    /// Pipelines, virtual pipelines, j-memory depth and word counts (`NPIPE` .. `FWORDS`).
    pub geometry: ChipGeometry,
    /// Pipeline latency in clocks (the depth of the design): a run takes
    /// `NJ * NVMP + latency` clocks (`docs/bioler3-interface.md`, section 8).
    pub latency_cycles: u32,
}

/// One run of one chip, as the engine sees it.
#[derive(Debug, Clone, Copy)]
pub struct Job<'a> {
    /// The chip's design (as returned by [`Engine::load`]).
    pub geometry: ChipGeometry,
    /// Active slots (`NI` of the chip).
    pub ni: usize,
    /// j-particles to stream (`NJ` of the chip).
    pub nj: usize,
    /// The i-registers of slots `0..ni`: `ni * iwords` words, slot after slot.
    pub i_words: &'a [u32],
    /// The j-memory rows `0..nj`: `nj * jwords` words, j-particle after j-particle.
    pub j_words: &'a [u32],
}

/// Why an engine refused a payload or failed a run.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EngineError {
    /// The payload is not a design this engine can run (the chip reports `CRC_ERROR`).
    #[error("the engine refuses the configuration payload: {reason}")]
    BadPayload {
        /// What is wrong with it.
        reason: String,
    },
    /// The run failed inside the chip (the board reports `ERR_CHIPn`).
    #[error("the engine failed the run: {reason}")]
    Compute {
        /// What went wrong.
        reason: String,
    },
}

/// The arithmetic of one chip.
///
/// `compute` takes `&mut self` so that an engine may keep scratch space between runs
/// without interior mutability.
pub trait Engine: Send {
    /// Loads a configuration payload and says which design the chip now runs. An error
    /// makes the chip report `CFG_STATUS.CRC_ERROR` (a bitstream for another part or a
    /// corrupt one, as far as the host can tell).
    fn load(&mut self, payload: &[u8]) -> Result<Identity, EngineError>;

    /// Computes the results of `job` into `results`, which holds exactly
    /// `job.ni * geometry.fwords()` words: slot after slot, `fwords` words each. An error
    /// makes the board report the chip's `ERR_CHIPn` and no results.
    fn compute(&mut self, job: &Job<'_>, results: &mut [u64]) -> Result<(), EngineError>;

    /// Whether this engine computes the jobs of several chips in one go
    /// ([`Engine::compute_batch`]) better than one call per chip: an engine whose cost per
    /// call (setting up for the j-memory, threads) is high against its cost per i-particle.
    /// The board then hands the jobs of every active chip whose engine batches and which
    /// is configured with the same design (an equal [`Identity`]) to the first such
    /// chip's engine, instead of running one thread per chip; a chip whose engine does
    /// not batch computes on its own. `false` by default.
    fn batches(&self) -> bool {
        false
    }

    /// Computes `jobs` (the chips of one run, all of this engine's design), the results of
    /// `jobs[k]` into `results[k]` (each exactly `ni * fwords` words, as for
    /// [`Engine::compute`]); one outcome per job, so that the board reports exactly the
    /// chips that failed. Each job's results must be those [`Engine::compute`] would give
    /// it alone. The default computes the jobs one after another.
    fn compute_batch(
        &mut self,
        jobs: &[Job<'_>],
        results: &mut [&mut [u64]],
    ) -> Vec<Result<(), EngineError>> {
        jobs.iter()
            .zip(results.iter_mut())
            .map(|(job, out)| self.compute(job, out))
            .collect()
    }

    /// As [`Engine::compute_batch`], on the calling thread only: the board computes two
    /// runs side by side this way, each on its own thread, when the host has written the
    /// next run while one is in flight ([`crate::MockConfig::speculate`]). The results
    /// must be those of [`Engine::compute_batch`]. The default is `compute_batch`.
    fn compute_batch_alone(
        &mut self,
        jobs: &[Job<'_>],
        results: &mut [&mut [u64]],
    ) -> Vec<Result<(), EngineError>> {
        self.compute_batch(jobs, results)
    }
}
