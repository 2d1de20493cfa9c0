//! The Bioler-3 register interface (`docs/bioler3-interface.md`) in one place: the board
//! limits, the register map with its bit fields, the BAR windows and chip geometry, the
//! DMA result block format, CRC-32C and the timing constants. Used by the driver
//! (`progrape_driver::regs` re-exports it), the mock device and the bitstream container's
//! checks (`progrape_bitstreams::pgb::limits`), so that a design the container accepts is
//! one the board takes and the mock models the board the driver drives. The tests in
//! `iface/tests/interface_doc.rs` check its tables against the interface text, read as a
//! document, independently of this code.
//!
//! Sources: the Bioler-3 host headers (`thamada/fpl.05`, `Final/mat/PairWiseErr/b3vhdl.h`)
//! and the PROGRAPE-4 library (`thamada/PROGRAPE-LinuxDriver`, `progrape/libpgr/pgrapi.c`).

/// Number of compute FPGAs on the board (`NCHIP` in `thamada/fpl.05` `b3vhdl.h`).
pub const NCHIP: usize = 4;
/// Largest number of 32-bit words in one j-particle (`JDIM` in `b3vhdl.h`).
pub const JDIM: usize = 16;
/// Largest number of 32-bit words in one i-particle.
pub const IDIM: usize = 16;
/// Largest number of 64-bit result words per i-particle (`FDIM` in `b3vhdl.h`).
pub const FDIM: usize = 8;
/// Largest number of pipeline slots (physical pipelines x virtual pipelines) on one chip.
/// The PROGRAPE-4 library refuses more than 256 pipelines per chip
/// (`pgr_set_npipe_per_chip` in `thamada/PROGRAPE-LinuxDriver`, `progrape/libpgr/pgrapi.c`).
pub const MAX_SLOTS_PER_CHIP: usize = 256;
/// Largest j-memory depth (j-particles per chip) the window can address.
pub const JMEM_MAX_DEPTH: usize = 16384;
/// Design ids keep bit 31 of each 32-bit half clear (the design id registers are never
/// all ones on a live board): the bits an id may use.
pub const DESIGN_ID_MASK: u64 = 0x7FFF_FFFF_7FFF_FFFF;

mod regs;

pub use regs::*;
