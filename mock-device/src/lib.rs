//! The Bioler-3 board in software, on the driver's own device trait.
//!
//! [`MockBoard`] implements [`progrape_driver::bus::Device`] with the register interface of
//! `progrape_iface` (prose: `docs/bioler3-interface.md`): identity and version
//! registers, resets, interrupt status and mask, four compute chips with their
//! configuration ports, j-memories, i-registers and results, pipeline control, and a DMA
//! engine that writes result blocks (header, CRC-32C, trailer, via
//! `regs::write_dma_block`) into DMA buffers it hands out itself ([`MockDmaBuffer`]), as a
//! bus master would. What the chips compute is the business of an [`Engine`] per chip;
//! the PGR emulator provides one elsewhere. Time is simulated by a calibrated model
//! ([`TimingModel`]) on a virtual clock ([`MockBoard::elapsed`]); nothing sleeps. Faults
//! can be injected ([`Fault`]) for the reliability tests, and counters ([`MockStats`])
//! show that memory and mapped DMA stay flat over many runs.
//!
//! # Using it
//!
//! Build a board with one engine per chip, then drive it as any [`progrape_driver::bus::Device`]:
//!
//! ```
//! use progrape_driver::bus::{Bar, Device};
//! use progrape_iface::{self as regs, CfgCtrl, CfgStatus, ChipGeometry, Reg};
//! use progrape_mock::{Engine, EngineError, Identity, Job, MockBoard, MockConfig};
//!
//! /// An engine that accepts any payload as a one-pipeline design and returns zeros.
//! struct Zeros;
//! impl Engine for Zeros {
//!     fn load(&mut self, _payload: &[u8]) -> Result<Identity, EngineError> {
//!         let geometry = ChipGeometry::new(1, 1, 16, 1, 1, 1)
//!             .map_err(|e| EngineError::BadPayload { reason: e.to_string() })?;
//!         Ok(Identity { design_id: 7, geometry, latency_cycles: 10 })
//!     }
//!     fn compute(&mut self, _job: &Job<'_>, results: &mut [u64]) -> Result<(), EngineError> {
//!         results.fill(0);
//!         Ok(())
//!     }
//! }
//!
//! let board = MockBoard::new(MockConfig::default(), |_| Box::new(Zeros)).expect("board");
//! let reg = |r: Reg| u64::from(r.offset());
//! assert_eq!(board.read32(Bar(0), reg(Reg::ID)).ok(), Some(regs::ID_MAGIC));
//! // Configure chip 0: PROG, then the framed payload word by word.
//! let chip0 = |f: fn(usize) -> Result<Reg, regs::RegError>| f(0).map(reg).expect("chip 0");
//! board.write32(Bar(0), chip0(Reg::cfg_ctrl), CfgCtrl::PROG.bits()).expect("PROG");
//! let image = progrape_mock::config_image(b"any payload").expect("frame");
//! for word in regs::config_words(&image).expect("whole words") {
//!     board.write32(Bar(0), chip0(Reg::cfg_data), word).expect("data");
//! }
//! let status = board.read32(Bar(0), chip0(Reg::cfg_status)).expect("status");
//! assert!(CfgStatus::from_bits_retain(status).contains(CfgStatus::DONE));
//! assert_eq!(board.read32(Bar(0), chip0(Reg::design_id_lo)).ok(), Some(7));
//! ```
//!
//! The configuration data a mock chip takes is the frame of [`config_image`] around the
//! payload its engine understands: whoever configures a mock board through the driver
//! passes `config_image(payload)` as the bitstream (the driver writes it unchanged, and
//! `CFG_COUNT` then equals the frame's length).
//! The board's own route, a `.pgb` whose `xilinx` payload is a `.bit` file streamed by its
//! data field, runs on mock chips with [`xilinx_route`]: the frame sits in the `.bit` data.
//!
//! # Choices where the register map is silent
//!
//! - **Completion.** With [`MockConfig::busy_polls`] = 0 (the default) a run or a DMA
//!   finishes within the write that starts it: the clock jumps by the modelled time and
//!   `BUSY` is never seen. With `n > 0`, `BUSY` stays set for the next `n` reads of the
//!   status register concerned (`PIPE_STATUS` for a run, `DMA_STATUS` for a DMA, `STATUS`
//!   for both); the read after them sees the operation finished. A wait for an interrupt
//!   finishes whatever is in flight at once. The DMA block is written to host memory at
//!   completion, built from the results and `DMA_SEQ` as they were at `START`.
//! - **Inputs are latched at `RUN`**: the engines compute from the j-memory, i-registers
//!   and counts of that moment; later writes change the next run. Engines that batch
//!   ([`Engine::batches`], the PGR emulator's) compute the chips of one design in one
//!   call, and with [`MockConfig::speculate`] (the default) when the host next looks at
//!   the board rather than at `RUN`: if the host has written the next run's i-registers
//!   and counts by then, that run is computed in the same call and a `RUN` with exactly
//!   those inputs takes its results. With [`MockConfig::parallel_chips`] (the default)
//!   that next run computes in the background, on a worker thread with the engine of
//!   another chip of the design, while the host goes on (as a board's pipelines run
//!   beside the host): two runs compute at once, one thread each. Otherwise it computes
//!   in the same engine call as the run in flight. Either way a run starts on the
//!   modelled clock at its `RUN`, and nothing the host can read tells the ways apart
//!   (`runtime/tests/mock_ahead.rs`); [`MockStats::runs_ahead`] counts the runs taken.
//! - `RUN` while a run is busy and `START` while a DMA is busy are ignored (with a warning
//!   in the log); `START` while a run is busy sets `ERR_NO_RESULTS`. `ABORT` wins over
//!   `RUN`/`START` written in the same word.
//! - **Configuration.** After a board reset a chip's `CFG_STATUS` reads 0 (no `INIT`)
//!   until `PROG`; `PROG` raises `INIT` at once, clears the chip's j-memory and
//!   i-registers (its design is gone) and loses the chip's results of the last run. The
//!   frame a mock chip expects on its data port is [`config_image`]; `CFG_STATUS.BUSY`
//!   never rises (the FIFO never fills). `CFG_COUNT` counts the words a chip took while
//!   `INIT` was set and neither `DONE` nor `CRC_ERROR`.
//! - The BAR1 windows are packed: the j-memory window's word `k` is word `k % JWORDS` of
//!   j-particle `k / JWORDS` in every chip selected by `JMEM_CHIPMASK` (each with its own
//!   design), the i-register window's word `k` of chip `c` is word `k % IWORDS` of slot
//!   `k / IWORDS`. If the configured chips of the mask have different `JWORDS`, a j-memory
//!   write goes to no chip and sets the sticky `PIPE_STATUS.ERR_JMEM` (and
//!   `INT_STATUS.ERROR`); runs are refused until `JMEM_CHIPMASK` is written or the
//!   pipelines are reset. Writes to an unconfigured chip, or past its design's depth or
//!   slots, are ignored. i-registers read back what was written; the j-memory reads 0
//!   (write only).
//! - `write_fifo` feeds every word to the one register, in order; like `write_burst` it is
//!   one PIO transfer for the timing model (one per-transfer cost, then the bytes).
//! - No register but the data registers of `Reg::may_read_all_ones` ever reads all ones:
//!   `CFG_COUNT` and the cycle counter saturate with their top bit clear, and a design id
//!   outside `regs::DESIGN_ID_MASK` (or 0) from an engine fails the configuration
//!   (`CRC_ERROR`, with the reason in `MockBoard::load_error`).
//! - `read64`/`write64` are two 32-bit accesses, low word first, at an 8-byte aligned
//!   offset (the interface defines only 32-bit registers; the trait offers 64-bit ones).
//! - Resets finish at once (`RESET_BUSY` is never seen) and take no simulated time. Faults
//!   survive resets. The IOMMU mappings (DMA buffers) are the host's and survive resets.
//! - A torn block on `DMA_CTRL.ABORT` is the first half of the block (no trailer).
//! - Interrupts: MSI counts one message per enabled source bit rising from 0 to 1 (and
//!   one when `INT_MASK` enables a bit already set); INTx reports one interrupt per wait
//!   while `INT_STATUS & INT_MASK` is not 0. A wait with nothing pending returns
//!   `TimedOut` at once and advances the clock by the timeout.

mod board;
mod config;
mod dma;
mod engine;
mod fault;
pub mod pgr_engine;
mod timing;
pub mod xilinx_route;

pub use board::{ENV_BUSY_POLLS, ENV_INTERRUPTS, MOCK_BDF, MockBoard, MockConfig, MockStats};
pub use config::{CONFIG_MAGIC, MAX_PAYLOAD, SYNC_WORD, config_image};
pub use dma::MockDmaBuffer;
pub use engine::{Engine, EngineError, Identity, Job};
pub use fault::{Fault, Persistence};
pub use timing::{TimingModel, fit_transfer, run_cycles};

/// Errors of the mock board's own API (the `Device` trait returns the driver's errors).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MockError {
    /// A timing model that cannot describe a board.
    #[error("invalid timing model: {reason}")]
    BadTiming {
        /// What is wrong.
        reason: String,
    },
    /// A configuration payload past what a mock chip takes.
    #[error(
        "configuration payload of {len} bytes is larger than the {max} bytes a mock chip takes"
    )]
    PayloadTooLarge {
        /// Its length.
        len: usize,
        /// The limit.
        max: usize,
    },
    /// A board configuration that cannot work.
    #[error("invalid mock board configuration: {reason}")]
    BadConfig {
        /// What is wrong.
        reason: String,
    },
}
