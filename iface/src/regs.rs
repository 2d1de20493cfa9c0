//! The register interface of the Bioler-3 board, as typed constants.
//!
//! This is the contract between the driver protocols and the mock device; the prose version,
//! with the protocol sequences and the reasons behind each choice, is
//! `docs/bioler3-interface.md`. The board's own register map is not public: this map is
//! ours, shaped after the PROGRAPE-4 host library (`thamada/PROGRAPE-LinuxDriver`: reset
//! through a control register, j-particles broadcast through one window, i-particles
//! addressed by pipeline, a j count, a run bit and a polled status, results read as
//! chips x pipelines x `FDIM` 64-bit words) and the Bioler-3 host headers
//! (`thamada/fpl.05`, `Final/mat/PairWiseErr/b3vhdl.h`: `NCHIP 4`, `FDIM 8`, `JDIM 16`).
//!
//! Two BARs:
//! - BAR0 ([`BAR0_SIZE`]): 32-bit little-endian control and status registers ([`Reg`]).
//! - BAR1 ([`BAR1_SIZE`]): the packed j-memory window (written to every chip selected by
//!   [`Reg::JMEM_CHIPMASK`], all four by default; consecutive j-particles back to back at
//!   the design's `JWORDS` words each, so one PIO burst fills the j-memory) and the packed
//!   i-register window (per chip, consecutive slots at the design's `IWORDS` words each).
//!   See [`jmem_packed_offset`] and [`ireg_packed_offset`], and [`ChipGeometry`] for the
//!   checks against the loaded design.
//!
//! Results come back by one bus-master DMA of a whole block ([`DmaHeader`],
//! [`write_dma_block`], [`parse_dma_block`]), checked with CRC-32C ([`crc32c`]).
//!
//! Every register except the data registers of [`Reg::may_read_all_ones`] keeps bit 31
//! clear (write-only registers and holes read 0), so a read of `0xFFFF_FFFF` (what a PCI
//! read returns when the board has gone away) from any of them means the board is gone:
//! see [`Reg::reads_vanished`] and [`is_vanished`]. Design ids are 62-bit for that reason
//! ([`DESIGN_ID_MASK`]).

use std::fmt;

use bitflags::bitflags;
use thiserror::Error;

/// PCI vendor id of the Bioler-3: a PLACEHOLDER. The real ids are not public; 0xFFFF is
/// what PCI returns for an empty slot, so it can never match a real device by accident.
/// Must agree with `PROGRAPE_PCI_IDS` in `udev/progrape.conf` (a test checks it). For
/// comparison, the PROGRAPE-4 driver matches 0x1679:0x0005
/// (`thamada/PROGRAPE-LinuxDriver`, `progrape/driver/progrape.h`).
pub const PCI_VENDOR_ID: u16 = 0xFFFF;
/// PCI device id of the Bioler-3: a PLACEHOLDER, see [`PCI_VENDOR_ID`].
pub const PCI_DEVICE_ID: u16 = 0xB003;

use crate::{FDIM, IDIM, JDIM, JMEM_MAX_DEPTH, MAX_SLOTS_PER_CHIP, NCHIP};

/// Size of BAR0, the control and status registers.
pub const BAR0_SIZE: u64 = 0x1000;
/// Size of BAR1, the j-memory and i-register windows.
pub const BAR1_SIZE: u64 = 0x20_0000;

/// Offset of the packed j-memory window in BAR1.
pub const JMEM_BASE: u64 = 0x00_0000;
/// Size of the packed j-memory window in BAR1: the largest j-memory, [`JMEM_MAX_DEPTH`]
/// j-particles of [`JDIM`] words (1 MiB).
pub const JMEM_WINDOW_SIZE: u64 = (JMEM_MAX_DEPTH * JDIM * 4) as u64;
/// Offset of the packed i-register window in BAR1.
pub const IREG_BASE: u64 = 0x10_0000;
/// Bytes between two chips in the i-register window: the largest i-register file,
/// [`MAX_SLOTS_PER_CHIP`] slots of [`IDIM`] words (16 KiB).
pub const IREG_CHIP_STRIDE: u64 = (MAX_SLOTS_PER_CHIP * IDIM * 4) as u64;
/// Size of the i-register window in BAR1.
pub const IREG_WINDOW_SIZE: u64 = NCHIP as u64 * IREG_CHIP_STRIDE;

use crate::DESIGN_ID_MASK;

/// Where `CFG_COUNT[c]` saturates: bit 31 stays clear, so it never reads all ones.
pub const CFG_COUNT_MAX: u32 = 0x7FFF_FFFF;
/// Where the run cycle counter (`RUN_CYCLES_HI:LO`) saturates: bit 63 stays clear, so
/// `RUN_CYCLES_HI` never reads all ones.
pub const RUN_CYCLES_MAX: u64 = 0x7FFF_FFFF_FFFF_FFFF;

/// Is `id` a design id the interface can report: non-zero (0 means unconfigured) and
/// within [`DESIGN_ID_MASK`]?
pub const fn is_valid_design_id(id: u64) -> bool {
    id != 0 && id & !DESIGN_ID_MASK == 0
}

/// What [`Reg::ID`] reads on a Bioler-3 running our interface: ASCII `PGB3`.
pub const ID_MAGIC: u32 = 0x5047_4233;
/// Major version of this register interface, in bits 31:16 of [`Reg::VERSION`]. Version 2
/// replaced the fixed-stride BAR1 windows of version 1 (64 bytes per particle) by packed
/// ones, so a version-1 driver would write the wrong words.
pub const VERSION_MAJOR: u16 = 2;
/// Minor version of this register interface, in bits 15:0 of [`Reg::VERSION`].
pub const VERSION_MINOR: u16 = 0;
/// The value of [`Reg::VERSION`] for this interface.
pub const VERSION: u32 = ((VERSION_MAJOR as u32) << 16) | VERSION_MINOR as u32;

/// The DMA engine addresses host memory with 32 bits only (PCI without dual address
/// cycles): every DMA buffer must lie below 4 GiB.
pub const DMA_MASK: u64 = 0xFFFF_FFFF;
/// Alignment of [`Reg::DMA_ADDR_LO`], in bytes.
pub const DMA_ADDR_ALIGN: u64 = 64;
/// [`Reg::DMA_LEN`] must be a multiple of this many bytes.
pub const DMA_LEN_ALIGN: u32 = 8;
/// Largest value of [`Reg::DMA_LEN`], in bytes.
pub const DMA_MAX_LEN: u32 = 0x10_0000;

// The windows do not overlap and fit BAR1; checked when compiling.
const _: () = {
    assert!(JMEM_BASE + JMEM_WINDOW_SIZE <= IREG_BASE);
    assert!(IREG_BASE + IREG_WINDOW_SIZE <= BAR1_SIZE);
    assert!(timing::PIO_WRITE_BYTES_PER_S < timing::PCI_PEAK_BYTES_PER_S);
};

/// Is this register value what a read of a vanished board returns?
pub const fn is_vanished(value: u32) -> bool {
    value == u32::MAX
}

/// Errors of the register-level helpers: an address, geometry or DMA request outside what
/// the board accepts.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum RegError {
    /// A chip index past the board's four chips.
    #[error("chip {chip} does not exist: the board has chips 0..{NCHIP}")]
    ChipOutOfRange {
        /// The chip asked for.
        chip: usize,
    },
    /// A pipeline index past the loaded design's pipelines.
    #[error("pipeline {pipe} does not exist: the design has {npipe} pipelines per chip")]
    PipeOutOfRange {
        /// The pipeline asked for.
        pipe: usize,
        /// Pipelines per chip in the design.
        npipe: usize,
    },
    /// A virtual pipeline index past the design's virtual pipelines.
    #[error("virtual pipeline {vpipe} does not exist: the design has {nvmp} per pipeline")]
    VpipeOutOfRange {
        /// The virtual pipeline asked for.
        vpipe: usize,
        /// Virtual pipelines per physical pipeline.
        nvmp: usize,
    },
    /// A slot index past the window's slots or the design's slots.
    #[error("pipeline slot {slot} does not exist: {slots} slots per chip")]
    SlotOutOfRange {
        /// The slot asked for.
        slot: usize,
        /// Slots available.
        slots: usize,
    },
    /// A word index past the words of one particle.
    #[error("word {word} is past the {words} words of one {what}")]
    WordOutOfRange {
        /// The word asked for.
        word: usize,
        /// Words available.
        words: usize,
        /// `j-particle`, `i-particle` or `result`.
        what: &'static str,
    },
    /// A j index past the j-memory.
    #[error("j-particle {j} does not fit: the j-memory holds {depth} j-particles")]
    JOutOfRange {
        /// The j index asked for.
        j: usize,
        /// The j-memory depth.
        depth: usize,
    },
    /// A geometry (read from the design registers) the interface cannot have.
    #[error("invalid chip geometry: {reason}")]
    BadGeometry {
        /// What is wrong, and the allowed range.
        reason: String,
    },
    /// A design id the interface cannot report (0, or bit 31 or 63 set).
    #[error(
        "design id {id:#018x} is invalid: ids are non-zero with bits 31 and 63 clear \
         (DESIGN_ID_MASK {DESIGN_ID_MASK:#018x})"
    )]
    BadDesignId {
        /// The id.
        id: u64,
    },
    /// A DMA request the engine would refuse.
    #[error("invalid DMA request (address {addr:#x}, length {len}): {reason}")]
    BadDmaRequest {
        /// The bus address asked for.
        addr: u64,
        /// The length asked for, in bytes.
        len: u64,
        /// Which rule it breaks.
        reason: &'static str,
    },
    /// A configuration payload that is not a whole number of 32-bit words.
    #[error("FPGA configuration data of {len} bytes is not a multiple of 4 bytes")]
    ConfigLength {
        /// Its length in bytes.
        len: usize,
    },
}

/// How the host may access a register.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    /// Read only; writes are ignored.
    ReadOnly,
    /// Read and write.
    ReadWrite,
    /// Write only; reads return 0.
    WriteOnly,
    /// Read; writing a 1 bit clears that bit.
    Write1Clear,
}

/// A per-chip register, by kind ([`Reg::chip_reg`]): what the device side dispatches on
/// and what [`Reg::may_read_all_ones`] tests, instead of register names as strings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ChipReg {
    /// [`Reg::cfg_ctrl`].
    CfgCtrl,
    /// [`Reg::cfg_status`].
    CfgStatus,
    /// [`Reg::cfg_data`].
    CfgData,
    /// [`Reg::cfg_count`].
    CfgCount,
    /// [`Reg::design_id_lo`].
    DesignIdLo,
    /// [`Reg::design_id_hi`].
    DesignIdHi,
    /// [`Reg::npipe`].
    Npipe,
    /// [`Reg::nvmp`].
    Nvmp,
    /// [`Reg::jmem_depth`].
    JmemDepth,
    /// [`Reg::jwords`].
    Jwords,
    /// [`Reg::iwords`].
    Iwords,
    /// [`Reg::fwords`].
    Fwords,
    /// [`Reg::nj`].
    Nj,
    /// [`Reg::ni`].
    Ni,
}

impl ChipReg {
    /// Every kind, configuration port first, then the design block, in offset order.
    pub const ALL: [ChipReg; 14] = [
        ChipReg::CfgCtrl,
        ChipReg::CfgStatus,
        ChipReg::CfgData,
        ChipReg::CfgCount,
        ChipReg::DesignIdLo,
        ChipReg::DesignIdHi,
        ChipReg::Npipe,
        ChipReg::Nvmp,
        ChipReg::JmemDepth,
        ChipReg::Jwords,
        ChipReg::Iwords,
        ChipReg::Fwords,
        ChipReg::Nj,
        ChipReg::Ni,
    ];

    /// `(block base, stride between chips, offset in the block)`.
    const fn layout(self) -> (u32, u32, u32) {
        let field = match self {
            ChipReg::CfgCtrl => 0x0,
            ChipReg::CfgStatus => 0x4,
            ChipReg::CfgData => 0x8,
            ChipReg::CfgCount => 0xC,
            ChipReg::DesignIdLo => 0x00,
            ChipReg::DesignIdHi => 0x04,
            ChipReg::Npipe => 0x08,
            ChipReg::Nvmp => 0x0C,
            ChipReg::JmemDepth => 0x10,
            ChipReg::Jwords => 0x14,
            ChipReg::Iwords => 0x18,
            ChipReg::Fwords => 0x1C,
            ChipReg::Nj => 0x20,
            ChipReg::Ni => 0x24,
        };
        match self {
            ChipReg::CfgCtrl | ChipReg::CfgStatus | ChipReg::CfgData | ChipReg::CfgCount => {
                (CFG_BASE, CFG_STRIDE, field)
            }
            _ => (CHIP_BASE, CHIP_STRIDE, field),
        }
    }

    /// The register's name in the interface text, e.g. `CFG_STATUS`.
    pub const fn name(self) -> &'static str {
        match self {
            ChipReg::CfgCtrl => "CFG_CTRL",
            ChipReg::CfgStatus => "CFG_STATUS",
            ChipReg::CfgData => "CFG_DATA",
            ChipReg::CfgCount => "CFG_COUNT",
            ChipReg::DesignIdLo => "DESIGN_ID_LO",
            ChipReg::DesignIdHi => "DESIGN_ID_HI",
            ChipReg::Npipe => "NPIPE",
            ChipReg::Nvmp => "NVMP",
            ChipReg::JmemDepth => "JMEM_DEPTH",
            ChipReg::Jwords => "JWORDS",
            ChipReg::Iwords => "IWORDS",
            ChipReg::Fwords => "FWORDS",
            ChipReg::Nj => "NJ",
            ChipReg::Ni => "NI",
        }
    }

    /// How the host may access it.
    pub const fn access(self) -> Access {
        match self {
            ChipReg::CfgCtrl | ChipReg::CfgData => Access::WriteOnly,
            ChipReg::Nj | ChipReg::Ni => Access::ReadWrite,
            _ => Access::ReadOnly,
        }
    }

    /// This register of chip `chip`.
    pub fn of(self, chip: usize) -> Result<Reg, RegError> {
        let (base, stride, field) = self.layout();
        Reg::per_chip(chip, base, stride, field)
    }

    /// The kind and chip of the per-chip register at `offset`, if it is one.
    fn decode(offset: u32) -> Option<(ChipReg, usize)> {
        ChipReg::ALL.into_iter().find_map(|k| {
            let (base, stride, field) = k.layout();
            let rel = offset.checked_sub(base)?;
            let chip = (rel / stride) as usize;
            (chip < NCHIP && rel % stride == field).then_some((k, chip))
        })
    }
}

/// Offset of a 32-bit register in BAR0. Only aligned 32-bit accesses are defined.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Reg(u32);

/// Offset of chip 0's configuration port; chip `c` is at `CFG_BASE + c * CFG_STRIDE`.
const CFG_BASE: u32 = 0x100;
/// Bytes between two chips' configuration ports.
const CFG_STRIDE: u32 = 0x10;
/// Offset of chip 0's design block; chip `c` is at `CHIP_BASE + c * CHIP_STRIDE`.
const CHIP_BASE: u32 = 0x400;
/// Bytes between two chips' design blocks.
const CHIP_STRIDE: u32 = 0x40;

impl Reg {
    /// Identity, read only: [`ID_MAGIC`].
    pub const ID: Reg = Reg(0x000);
    /// Interface version, read only: [`VERSION`] (major in 31:16, minor in 15:0).
    pub const VERSION: Reg = Reg(0x004);
    /// Board id, read only: serial number in 15:0, hardware revision in 23:16.
    pub const BOARD_ID: Reg = Reg(0x008);
    /// Scratch, read/write: reads back what was last written (0 after reset). A liveness
    /// check.
    pub const SCRATCH: Reg = Reg(0x00C);
    /// Capabilities, read only: [`Caps`].
    pub const CAPS: Reg = Reg(0x010);
    /// Pipeline clock in kHz, read only (133 333 for 133.3 MHz).
    pub const CLOCK_KHZ: Reg = Reg(0x014);
    /// Reset, write only, self-clearing: [`ResetBits`].
    pub const RESET: Reg = Reg(0x020);
    /// Board status, read only: [`BoardStatus`].
    pub const STATUS: Reg = Reg(0x024);
    /// Interrupt status, write 1 to clear: [`Irq`].
    pub const INT_STATUS: Reg = Reg(0x030);
    /// Interrupt mask, read/write: [`Irq`], a 1 enables that source. 0 after reset.
    pub const INT_MASK: Reg = Reg(0x034);
    /// Configuration data for all four chips at once, write only: each word goes to every
    /// chip whose [`CfgStatus::INIT`] is set and whose configuration is not done.
    pub const CFG_DATA_ALL: Reg = Reg(0x140);
    /// Pipeline control, write only: [`PipeCtrl`].
    pub const PIPE_CTRL: Reg = Reg(0x200);
    /// Pipeline status, read only: [`PipeStatus`].
    pub const PIPE_STATUS: Reg = Reg(0x204);
    /// Chips that j-memory writes go to, read/write, bits 3:0 (`0xF` after reset). The
    /// configured chips selected must share one `JWORDS` ([`PipeStatus::ERR_JMEM`]); a
    /// write clears that error bit.
    pub const JMEM_CHIPMASK: Reg = Reg(0x208);
    /// j count for every chip at once, write only: sets each chip's [`Reg::nj`].
    pub const NJ_ALL: Reg = Reg(0x20C);
    /// Clock cycles of the last run, low 32 bits, read only.
    pub const RUN_CYCLES_LO: Reg = Reg(0x210);
    /// Clock cycles of the last run, high 32 bits, read only.
    pub const RUN_CYCLES_HI: Reg = Reg(0x214);
    /// DMA host bus address, low 32 bits, read/write; aligned to [`DMA_ADDR_ALIGN`].
    pub const DMA_ADDR_LO: Reg = Reg(0x300);
    /// DMA host bus address, high 32 bits, read/write; must be 0 (no dual address cycles).
    pub const DMA_ADDR_HI: Reg = Reg(0x304);
    /// DMA buffer length in bytes, read/write: a multiple of [`DMA_LEN_ALIGN`], at most
    /// [`DMA_MAX_LEN`], and at least the block size ([`dma_block_len`]).
    pub const DMA_LEN: Reg = Reg(0x308);
    /// Sequence number stamped into the next DMA block, read/write; the host writes a new
    /// non-zero number before each start ([`next_seq`]).
    pub const DMA_SEQ: Reg = Reg(0x30C);
    /// DMA control, write only: [`DmaCtrl`].
    pub const DMA_CTRL: Reg = Reg(0x310);
    /// DMA status, read only: [`DmaStatus`].
    pub const DMA_STATUS: Reg = Reg(0x314);
    /// Bytes written to host memory by the last DMA, read only.
    pub const DMA_BYTES: Reg = Reg(0x318);

    /// Every register that is not per chip, in offset order.
    pub const FIXED: [Reg; 24] = [
        Reg::ID,
        Reg::VERSION,
        Reg::BOARD_ID,
        Reg::SCRATCH,
        Reg::CAPS,
        Reg::CLOCK_KHZ,
        Reg::RESET,
        Reg::STATUS,
        Reg::INT_STATUS,
        Reg::INT_MASK,
        Reg::CFG_DATA_ALL,
        Reg::PIPE_CTRL,
        Reg::PIPE_STATUS,
        Reg::JMEM_CHIPMASK,
        Reg::NJ_ALL,
        Reg::RUN_CYCLES_LO,
        Reg::RUN_CYCLES_HI,
        Reg::DMA_ADDR_LO,
        Reg::DMA_ADDR_HI,
        Reg::DMA_LEN,
        Reg::DMA_SEQ,
        Reg::DMA_CTRL,
        Reg::DMA_STATUS,
        Reg::DMA_BYTES,
    ];

    /// The byte offset in BAR0.
    pub const fn offset(self) -> u32 {
        self.0
    }

    fn per_chip(chip: usize, base: u32, stride: u32, field: u32) -> Result<Reg, RegError> {
        if chip >= NCHIP {
            return Err(RegError::ChipOutOfRange { chip });
        }
        // chip < 4, so the cast and the arithmetic cannot overflow.
        Ok(Reg(base + chip as u32 * stride + field))
    }

    /// Chip `chip`'s configuration control, write only: [`CfgCtrl`].
    pub fn cfg_ctrl(chip: usize) -> Result<Reg, RegError> {
        ChipReg::CfgCtrl.of(chip)
    }
    /// Chip `chip`'s configuration status, read only: [`CfgStatus`].
    pub fn cfg_status(chip: usize) -> Result<Reg, RegError> {
        ChipReg::CfgStatus.of(chip)
    }
    /// Chip `chip`'s configuration data, write only: four bytes of the bitstream per write,
    /// the first byte in bits 31:24 ([`config_words`]).
    pub fn cfg_data(chip: usize) -> Result<Reg, RegError> {
        ChipReg::CfgData.of(chip)
    }
    /// Bytes of configuration data chip `chip` has taken since its last
    /// [`CfgCtrl::PROG`], read only.
    pub fn cfg_count(chip: usize) -> Result<Reg, RegError> {
        ChipReg::CfgCount.of(chip)
    }
    /// Low 32 bits of the 64-bit id of the design loaded in chip `chip`, read only (0 when
    /// unconfigured). Bit 31 is always clear ([`DESIGN_ID_MASK`]).
    pub fn design_id_lo(chip: usize) -> Result<Reg, RegError> {
        ChipReg::DesignIdLo.of(chip)
    }
    /// High 32 bits of the design id of chip `chip`, read only. Bit 31 (bit 63 of the id) is
    /// always clear.
    pub fn design_id_hi(chip: usize) -> Result<Reg, RegError> {
        ChipReg::DesignIdHi.of(chip)
    }
    /// Physical pipelines in chip `chip`'s design, read only.
    pub fn npipe(chip: usize) -> Result<Reg, RegError> {
        ChipReg::Npipe.of(chip)
    }
    /// Virtual pipelines per physical pipeline in chip `chip`'s design (PGDL `/NVMP`, 1
    /// when not used), read only.
    pub fn nvmp(chip: usize) -> Result<Reg, RegError> {
        ChipReg::Nvmp.of(chip)
    }
    /// j-memory depth of chip `chip`'s design in j-particles, read only.
    pub fn jmem_depth(chip: usize) -> Result<Reg, RegError> {
        ChipReg::JmemDepth.of(chip)
    }
    /// 32-bit words per j-particle in chip `chip`'s design, read only.
    pub fn jwords(chip: usize) -> Result<Reg, RegError> {
        ChipReg::Jwords.of(chip)
    }
    /// 32-bit words per i-particle in chip `chip`'s design, read only.
    pub fn iwords(chip: usize) -> Result<Reg, RegError> {
        ChipReg::Iwords.of(chip)
    }
    /// 64-bit result words per i-particle in chip `chip`'s design, read only.
    pub fn fwords(chip: usize) -> Result<Reg, RegError> {
        ChipReg::Fwords.of(chip)
    }
    /// j count of chip `chip` for the next run, read/write.
    pub fn nj(chip: usize) -> Result<Reg, RegError> {
        ChipReg::Nj.of(chip)
    }
    /// i count (active pipeline slots) of chip `chip` for the next run, read/write; chips
    /// with 0 stay idle.
    pub fn ni(chip: usize) -> Result<Reg, RegError> {
        ChipReg::Ni.of(chip)
    }

    /// The register at `offset`, if there is one (for the device side's decoder).
    pub fn decode(offset: u32) -> Option<Reg> {
        let reg = Reg(offset);
        reg.describe().map(|_| reg)
    }

    /// Name, chip (for per-chip registers) and access of this register, or `None` when the
    /// offset holds no register.
    fn describe(self) -> Option<(&'static str, Option<usize>, Access)> {
        use Access::*;
        let fixed = match self {
            Reg::ID => Some(("ID", ReadOnly)),
            Reg::VERSION => Some(("VERSION", ReadOnly)),
            Reg::BOARD_ID => Some(("BOARD_ID", ReadOnly)),
            Reg::SCRATCH => Some(("SCRATCH", ReadWrite)),
            Reg::CAPS => Some(("CAPS", ReadOnly)),
            Reg::CLOCK_KHZ => Some(("CLOCK_KHZ", ReadOnly)),
            Reg::RESET => Some(("RESET", WriteOnly)),
            Reg::STATUS => Some(("STATUS", ReadOnly)),
            Reg::INT_STATUS => Some(("INT_STATUS", Write1Clear)),
            Reg::INT_MASK => Some(("INT_MASK", ReadWrite)),
            Reg::CFG_DATA_ALL => Some(("CFG_DATA_ALL", WriteOnly)),
            Reg::PIPE_CTRL => Some(("PIPE_CTRL", WriteOnly)),
            Reg::PIPE_STATUS => Some(("PIPE_STATUS", ReadOnly)),
            Reg::JMEM_CHIPMASK => Some(("JMEM_CHIPMASK", ReadWrite)),
            Reg::NJ_ALL => Some(("NJ_ALL", WriteOnly)),
            Reg::RUN_CYCLES_LO => Some(("RUN_CYCLES_LO", ReadOnly)),
            Reg::RUN_CYCLES_HI => Some(("RUN_CYCLES_HI", ReadOnly)),
            Reg::DMA_ADDR_LO => Some(("DMA_ADDR_LO", ReadWrite)),
            Reg::DMA_ADDR_HI => Some(("DMA_ADDR_HI", ReadWrite)),
            Reg::DMA_LEN => Some(("DMA_LEN", ReadWrite)),
            Reg::DMA_SEQ => Some(("DMA_SEQ", ReadWrite)),
            Reg::DMA_CTRL => Some(("DMA_CTRL", WriteOnly)),
            Reg::DMA_STATUS => Some(("DMA_STATUS", ReadOnly)),
            Reg::DMA_BYTES => Some(("DMA_BYTES", ReadOnly)),
            _ => None,
        };
        if let Some((name, access)) = fixed {
            return Some((name, None, access));
        }
        ChipReg::decode(self.0).map(|(k, chip)| (k.name(), Some(chip), k.access()))
    }

    /// The kind and chip of a per-chip register, `None` for board-wide ones.
    pub fn chip_reg(self) -> Option<(ChipReg, usize)> {
        ChipReg::decode(self.0)
    }

    /// Whether this register may read `0xFFFF_FFFF` on a live board: only the data
    /// registers that read back what the host wrote or count freely ([`Reg::SCRATCH`],
    /// [`Reg::RUN_CYCLES_LO`], [`Reg::DMA_ADDR_LO`], [`Reg::DMA_ADDR_HI`], [`Reg::DMA_LEN`],
    /// [`Reg::DMA_SEQ`], every [`Reg::nj`] and [`Reg::ni`]). Every other register keeps
    /// bit 31 clear: identity and version, `BOARD_ID` (bits 31:24 zero), the capability,
    /// clock, status, interrupt and configuration registers (`CFG_COUNT` saturates at
    /// `0x7FFF_FFFF`), `JMEM_CHIPMASK` (bits 3:0), `RUN_CYCLES_HI` (the cycle counter
    /// saturates at 2^63 - 1), `DMA_BYTES`, the design block (ids within
    /// [`DESIGN_ID_MASK`]); write-only registers and undefined offsets read 0.
    pub fn may_read_all_ones(self) -> bool {
        matches!(
            self,
            Reg::SCRATCH
                | Reg::RUN_CYCLES_LO
                | Reg::DMA_ADDR_LO
                | Reg::DMA_ADDR_HI
                | Reg::DMA_LEN
                | Reg::DMA_SEQ
        ) || matches!(self.chip_reg(), Some((ChipReg::Nj | ChipReg::Ni, _)))
    }

    /// Does `value`, read from this register, mean the board is gone? True for
    /// `0xFFFF_FFFF` from any register but those of [`Reg::may_read_all_ones`].
    pub fn reads_vanished(self, value: u32) -> bool {
        is_vanished(value) && !self.may_read_all_ones()
    }

    /// The register's name, e.g. `PIPE_STATUS` or `CFG_STATUS` (see [`Reg::chip`]).
    pub fn name(self) -> &'static str {
        self.describe().map_or("UNDEFINED", |d| d.0)
    }

    /// The chip of a per-chip register, `None` for board-wide ones.
    pub fn chip(self) -> Option<usize> {
        self.describe().and_then(|d| d.1)
    }

    /// How the host may access this register (`None` for an offset without a register).
    pub fn access(self) -> Option<Access> {
        self.describe().map(|d| d.2)
    }
}

impl fmt::Display for Reg {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.describe() {
            Some((name, Some(chip), _)) => write!(f, "{name}[{chip}]@{:#05x}", self.0),
            Some((name, None, _)) => write!(f, "{name}@{:#05x}", self.0),
            None => write!(f, "UNDEFINED@{:#05x}", self.0),
        }
    }
}

bitflags! {
    /// [`Reg::CAPS`]: what the board offers.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
    pub struct Caps: u32 {
        /// The board can signal through MSI.
        const MSI = 1 << 8;
        /// The board can signal through INTx with the PCI 2.3 interrupt disable bit, as
        /// vfio-pci needs for INTx.
        const INTX_MASKABLE = 1 << 9;
        /// Bits 3:0: the number of chips (always 4); read with [`Caps::nchip`].
        const NCHIP_FIELD = 0xF;
    }

    /// [`Reg::RESET`]: what to reset. Self-clearing; [`BoardStatus::RESET_BUSY`] is set
    /// until it completes (within [`timing::RESET_MAX`]).
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
    pub struct ResetBits: u32 {
        /// Everything: all chips back to unconfigured, all registers to their reset values,
        /// any run or DMA aborted.
        const BOARD = 1 << 0;
        /// The pipelines: abort a run, clear [`Reg::PIPE_STATUS`], the j and i counts and
        /// the results. Configuration, j-memory and i-registers are kept.
        const PIPE = 1 << 1;
        /// The DMA engine: abort a transfer, clear [`Reg::DMA_STATUS`] and the DMA
        /// registers.
        const DMA = 1 << 2;
    }

    /// [`Reg::STATUS`]: a summary of the board.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
    pub struct BoardStatus: u32 {
        /// Every chip is configured ([`CfgStatus::DONE`] on all four).
        const CONFIGURED = 1 << 0;
        /// A run is in progress ([`PipeStatus::BUSY`]).
        const RUN_BUSY = 1 << 1;
        /// A DMA is in progress ([`DmaStatus::BUSY`]).
        const DMA_BUSY = 1 << 2;
        /// A reset is in progress.
        const RESET_BUSY = 1 << 3;
        /// Some error bit is set in [`Reg::PIPE_STATUS`], [`Reg::DMA_STATUS`] or a
        /// [`Reg::cfg_status`].
        const ERROR = 1 << 4;
    }

    /// [`Reg::INT_STATUS`] and [`Reg::INT_MASK`]: interrupt sources. The interrupt is
    /// asserted while `INT_STATUS & INT_MASK` is non-zero.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
    pub struct Irq: u32 {
        /// A run finished ([`PipeStatus::DONE`] rose).
        const RUN_DONE = 1 << 0;
        /// A DMA finished ([`DmaStatus::DONE`] rose).
        const DMA_DONE = 1 << 1;
        /// An error bit rose in [`Reg::PIPE_STATUS`] or [`Reg::DMA_STATUS`].
        const ERROR = 1 << 2;
        /// A chip finished configuration ([`CfgStatus::DONE`] rose).
        const CFG_DONE = 1 << 3;
        /// A chip's configuration failed ([`CfgStatus::CRC_ERROR`] rose).
        const CFG_ERROR = 1 << 4;
    }

    /// [`Reg::cfg_ctrl`]: a chip's configuration control.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
    pub struct CfgCtrl: u32 {
        /// Pulse PROG_B: clear the chip's configuration and start a new one. The chip
        /// raises [`CfgStatus::INIT`] when it is ready for data (within
        /// [`timing::INIT_MAX`]).
        const PROG = 1 << 0;
    }

    /// [`Reg::cfg_status`]: a chip's configuration status.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
    pub struct CfgStatus: u32 {
        /// INIT_B is high: the chip has cleared its memory and takes configuration data.
        const INIT = 1 << 0;
        /// DONE is high: the chip is configured and running its design.
        const DONE = 1 << 1;
        /// INIT_B fell after data started: the chip found a CRC error in the bitstream.
        /// Cleared by the next [`CfgCtrl::PROG`].
        const CRC_ERROR = 1 << 2;
        /// The configuration data FIFO is full: wait before writing more.
        const BUSY = 1 << 3;
    }

    /// [`Reg::PIPE_CTRL`]: pipeline control.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
    pub struct PipeCtrl: u32 {
        /// Start a run on every chip with a non-zero [`Reg::ni`]: clear the accumulators,
        /// stream j-particles `0..nj`, keep the results. Clears [`PipeStatus::DONE`].
        const RUN = 1 << 0;
        /// Abort a run; its results are discarded.
        const ABORT = 1 << 1;
    }

    /// [`Reg::PIPE_STATUS`]: pipeline status. Error bits stay set until the next
    /// [`PipeCtrl::RUN`] or a [`ResetBits::PIPE`] ([`PipeStatus::ERR_JMEM`] survives a
    /// run).
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
    pub struct PipeStatus: u32 {
        /// A run is in progress.
        const BUSY = 1 << 0;
        /// The last run finished; its results can be read by DMA (more than once).
        const DONE = 1 << 1;
        /// A chip's [`Reg::nj`] is 0 or past its j-memory depth.
        const ERR_NJ = 1 << 4;
        /// A chip's [`Reg::ni`] is past its pipeline slots, or every chip's is 0.
        const ERR_NI = 1 << 5;
        /// A run was started with a non-zero [`Reg::ni`] on an unconfigured chip.
        const ERR_NOT_CONFIGURED = 1 << 6;
        /// A j-memory window write found configured chips of different `JWORDS` selected by
        /// [`Reg::JMEM_CHIPMASK`]: the packed window has no single stride, so the write
        /// went to no chip. Sticky: [`PipeCtrl::RUN`] does not clear it and refuses to run
        /// while it is set; cleared by writing [`Reg::JMEM_CHIPMASK`] or a
        /// [`ResetBits::PIPE`].
        const ERR_JMEM = 1 << 7;
        /// Chip 0 reported an internal fault (lost DONE, pipeline overrun).
        const ERR_CHIP0 = 1 << 8;
        /// Chip 1 reported an internal fault.
        const ERR_CHIP1 = 1 << 9;
        /// Chip 2 reported an internal fault.
        const ERR_CHIP2 = 1 << 10;
        /// Chip 3 reported an internal fault.
        const ERR_CHIP3 = 1 << 11;
    }

    /// [`Reg::DMA_CTRL`]: DMA control.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
    pub struct DmaCtrl: u32 {
        /// Write the results of the last run as one block ([`write_dma_block`]) to
        /// [`Reg::DMA_ADDR_LO`] with the sequence number [`Reg::DMA_SEQ`].
        const START = 1 << 0;
        /// Abort a transfer; the block in host memory is then torn.
        const ABORT = 1 << 1;
    }

    /// [`Reg::DMA_STATUS`]: DMA status. Error bits stay set until the next
    /// [`DmaCtrl::START`] or a [`ResetBits::DMA`].
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
    pub struct DmaStatus: u32 {
        /// A transfer is in progress.
        const BUSY = 1 << 0;
        /// The last transfer completed; [`Reg::DMA_BYTES`] says how much it wrote.
        const DONE = 1 << 1;
        /// [`Reg::DMA_ADDR_LO`] is not aligned to [`DMA_ADDR_ALIGN`].
        const ERR_ALIGN = 1 << 4;
        /// [`Reg::DMA_LEN`] is unaligned, past [`DMA_MAX_LEN`] or too short for the block.
        const ERR_LEN = 1 << 5;
        /// [`Reg::DMA_ADDR_HI`] is not 0, or the buffer crosses 4 GiB.
        const ERR_ADDR = 1 << 6;
        /// The bus reported a master or target abort (e.g. an IOMMU fault): the block may
        /// be partly written.
        const ERR_BUS = 1 << 7;
        /// There are no results to send: no run has finished since the last reset or run.
        const ERR_NO_RESULTS = 1 << 8;
    }
}

impl Caps {
    /// The number of chips, from bits 3:0.
    pub fn nchip(self) -> u32 {
        (self & Caps::NCHIP_FIELD).bits()
    }
}

impl PipeStatus {
    /// Every error bit.
    pub const ERRORS: PipeStatus = PipeStatus::ERR_NJ
        .union(PipeStatus::ERR_NI)
        .union(PipeStatus::ERR_NOT_CONFIGURED)
        .union(PipeStatus::ERR_JMEM)
        .union(PipeStatus::ERR_CHIP0)
        .union(PipeStatus::ERR_CHIP1)
        .union(PipeStatus::ERR_CHIP2)
        .union(PipeStatus::ERR_CHIP3);

    /// The error bit of chip `chip` (`None` past chip 3).
    pub fn err_chip(chip: usize) -> Option<PipeStatus> {
        [
            PipeStatus::ERR_CHIP0,
            PipeStatus::ERR_CHIP1,
            PipeStatus::ERR_CHIP2,
            PipeStatus::ERR_CHIP3,
        ]
        .get(chip)
        .copied()
    }
}

impl DmaStatus {
    /// Every error bit.
    pub const ERRORS: DmaStatus = DmaStatus::ERR_ALIGN
        .union(DmaStatus::ERR_LEN)
        .union(DmaStatus::ERR_ADDR)
        .union(DmaStatus::ERR_BUS)
        .union(DmaStatus::ERR_NO_RESULTS);
}

/// The design loaded in one chip, as read from its design block ([`Reg::npipe`] and the
/// registers after it), checked against the limits of the windows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChipGeometry {
    npipe: usize,
    nvmp: usize,
    jmem_depth: usize,
    jwords: usize,
    iwords: usize,
    fwords: usize,
}

fn check_range(what: &str, value: usize, max: usize) -> Result<(), RegError> {
    if value == 0 || value > max {
        return Err(RegError::BadGeometry {
            reason: format!("{what} is {value}, must be 1..={max}"),
        });
    }
    Ok(())
}

impl ChipGeometry {
    /// Checks and builds a geometry: every field at least 1, `npipe * nvmp` at most
    /// [`MAX_SLOTS_PER_CHIP`], `jmem_depth` at most [`JMEM_MAX_DEPTH`], `jwords` at most
    /// [`JDIM`], `iwords` at most [`IDIM`], `fwords` at most [`FDIM`].
    pub fn new(
        npipe: usize,
        nvmp: usize,
        jmem_depth: usize,
        jwords: usize,
        iwords: usize,
        fwords: usize,
    ) -> Result<Self, RegError> {
        check_range("pipelines per chip", npipe, MAX_SLOTS_PER_CHIP)?;
        check_range("virtual pipelines per pipeline", nvmp, MAX_SLOTS_PER_CHIP)?;
        let slots = npipe.saturating_mul(nvmp);
        if slots > MAX_SLOTS_PER_CHIP {
            return Err(RegError::BadGeometry {
                reason: format!(
                    "{npipe} pipelines x {nvmp} virtual pipelines = {slots} slots, \
                     more than the {MAX_SLOTS_PER_CHIP} a chip's i-register window holds"
                ),
            });
        }
        check_range("j-memory depth", jmem_depth, JMEM_MAX_DEPTH)?;
        check_range("words per j-particle", jwords, JDIM)?;
        check_range("words per i-particle", iwords, IDIM)?;
        check_range("result words per i-particle", fwords, FDIM)?;
        Ok(ChipGeometry {
            npipe,
            nvmp,
            jmem_depth,
            jwords,
            iwords,
            fwords,
        })
    }

    /// Physical pipelines.
    pub fn npipe(&self) -> usize {
        self.npipe
    }
    /// Virtual pipelines per physical pipeline.
    pub fn nvmp(&self) -> usize {
        self.nvmp
    }
    /// j-memory depth in j-particles.
    pub fn jmem_depth(&self) -> usize {
        self.jmem_depth
    }
    /// 32-bit words per j-particle.
    pub fn jwords(&self) -> usize {
        self.jwords
    }
    /// 32-bit words per i-particle.
    pub fn iwords(&self) -> usize {
        self.iwords
    }
    /// 64-bit result words per i-particle.
    pub fn fwords(&self) -> usize {
        self.fwords
    }
    /// Pipeline slots: i-particles the chip holds at once (`npipe * nvmp`).
    pub fn slots(&self) -> usize {
        self.npipe * self.nvmp
    }

    /// The slot of pipeline `pipe`, virtual pipeline `vpipe`: `pipe * nvmp + vpipe`. This
    /// is also the order of the chip's results in a DMA block.
    pub fn slot(&self, pipe: usize, vpipe: usize) -> Result<usize, RegError> {
        if pipe >= self.npipe {
            return Err(RegError::PipeOutOfRange {
                pipe,
                npipe: self.npipe,
            });
        }
        if vpipe >= self.nvmp {
            return Err(RegError::VpipeOutOfRange {
                vpipe,
                nvmp: self.nvmp,
            });
        }
        Ok(pipe * self.nvmp + vpipe)
    }

    /// BAR1 offset of word `word` of the i-register of chip `chip`, pipeline `pipe`,
    /// virtual pipeline `vpipe` in the packed i-register window, checked against this
    /// design.
    pub fn ireg_offset(
        &self,
        chip: usize,
        pipe: usize,
        vpipe: usize,
        word: usize,
    ) -> Result<u64, RegError> {
        let slot = self.slot(pipe, vpipe)?;
        ireg_packed_offset(chip, self.iwords, slot, word)
    }

    /// BAR1 offset of word `word` of j-particle `j` in the packed j-memory window, checked
    /// against this design.
    pub fn jmem_offset(&self, j: usize, word: usize) -> Result<u64, RegError> {
        if j >= self.jmem_depth {
            return Err(RegError::JOutOfRange {
                j,
                depth: self.jmem_depth,
            });
        }
        jmem_packed_offset(self.jwords, j, word)
    }

    /// BAR1 offset of one PIO burst that writes j-particles `first .. first + count`
    /// (`count * jwords` words, back to back) into the packed j-memory window, after
    /// checking that they fit this design's j-memory (`first + count <= jmem_depth`).
    pub fn jmem_burst(&self, first: usize, count: usize) -> Result<u64, RegError> {
        let end = first.saturating_add(count);
        if end > self.jmem_depth {
            return Err(RegError::JOutOfRange {
                j: end - 1,
                depth: self.jmem_depth,
            });
        }
        // first <= depth <= JMEM_MAX_DEPTH and jwords <= JDIM: inside the window.
        Ok(JMEM_BASE + (first * self.jwords * 4) as u64)
    }

    /// BAR1 offset of one PIO burst that writes the i-registers of chip `chip`'s slots
    /// `first .. first + count` (`count * iwords` words, back to back), after checking
    /// that they are slots of this design (`first + count <= slots`).
    pub fn ireg_burst(&self, chip: usize, first: usize, count: usize) -> Result<u64, RegError> {
        if chip >= NCHIP {
            return Err(RegError::ChipOutOfRange { chip });
        }
        let end = first.saturating_add(count);
        if end > self.slots() {
            return Err(RegError::SlotOutOfRange {
                slot: end - 1,
                slots: self.slots(),
            });
        }
        // first <= slots <= MAX_SLOTS_PER_CHIP and iwords <= IDIM: inside the chip's part.
        Ok(IREG_BASE + chip as u64 * IREG_CHIP_STRIDE + (first * self.iwords * 4) as u64)
    }
}

fn check_words(what: &'static str, words: usize, max: usize) -> Result<(), RegError> {
    if words == 0 || words > max {
        return Err(RegError::BadGeometry {
            reason: format!("{what} has {words} words, must be 1..={max}"),
        });
    }
    Ok(())
}

/// BAR1 offset of word `word` of pipeline slot `slot` of chip `chip` in the packed
/// i-register window, for a design of `iwords` words per i-particle:
/// `IREG_BASE + chip * IREG_CHIP_STRIDE + (slot * iwords + word) * 4`. Checked against the
/// window's limits (`iwords` 1..=[`IDIM`], `slot` below [`MAX_SLOTS_PER_CHIP`], `word`
/// below `iwords`); [`ChipGeometry::ireg_offset`] also checks the design's slots.
pub fn ireg_packed_offset(
    chip: usize,
    iwords: usize,
    slot: usize,
    word: usize,
) -> Result<u64, RegError> {
    if chip >= NCHIP {
        return Err(RegError::ChipOutOfRange { chip });
    }
    check_words("an i-particle", iwords, IDIM)?;
    if slot >= MAX_SLOTS_PER_CHIP {
        return Err(RegError::SlotOutOfRange {
            slot,
            slots: MAX_SLOTS_PER_CHIP,
        });
    }
    if word >= iwords {
        return Err(RegError::WordOutOfRange {
            word,
            words: iwords,
            what: "i-particle",
        });
    }
    Ok(IREG_BASE + chip as u64 * IREG_CHIP_STRIDE + ((slot * iwords + word) * 4) as u64)
}

/// BAR1 offset of word `word` of j-particle `j` in the packed j-memory window, for a
/// design of `jwords` words per j-particle: `JMEM_BASE + (j * jwords + word) * 4`. Checked
/// against the window's limits (`jwords` 1..=[`JDIM`], `j` below [`JMEM_MAX_DEPTH`],
/// `word` below `jwords`); [`ChipGeometry::jmem_offset`] also checks the design's depth.
pub fn jmem_packed_offset(jwords: usize, j: usize, word: usize) -> Result<u64, RegError> {
    check_words("a j-particle", jwords, JDIM)?;
    if j >= JMEM_MAX_DEPTH {
        return Err(RegError::JOutOfRange {
            j,
            depth: JMEM_MAX_DEPTH,
        });
    }
    if word >= jwords {
        return Err(RegError::WordOutOfRange {
            word,
            words: jwords,
            what: "j-particle",
        });
    }
    Ok(JMEM_BASE + ((j * jwords + word) * 4) as u64)
}

/// What a BAR1 offset addresses (for the device side's decoder). The windows are packed,
/// so the decoder gives a word index; the design's `JWORDS` or `IWORDS` splits it into a
/// particle and a word (`index / words`, `index % words`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Bar1Target {
    /// Word `index` of the packed j-memory of the chips selected by
    /// [`Reg::JMEM_CHIPMASK`].
    Jmem {
        /// Word index from the start of the j-memory.
        index: usize,
    },
    /// Word `index` of chip `chip`'s packed i-registers.
    Ireg {
        /// The chip.
        chip: usize,
        /// Word index from the start of the chip's i-registers.
        index: usize,
    },
}

/// Decodes a 32-bit aligned BAR1 offset; `None` for unaligned offsets and holes.
pub fn decode_bar1(offset: u64) -> Option<Bar1Target> {
    if offset % 4 != 0 {
        return None;
    }
    if (JMEM_BASE..JMEM_BASE + JMEM_WINDOW_SIZE).contains(&offset) {
        return Some(Bar1Target::Jmem {
            index: ((offset - JMEM_BASE) / 4) as usize,
        });
    }
    if (IREG_BASE..IREG_BASE + IREG_WINDOW_SIZE).contains(&offset) {
        let rel = offset - IREG_BASE;
        return Some(Bar1Target::Ireg {
            chip: (rel / IREG_CHIP_STRIDE) as usize,
            index: ((rel % IREG_CHIP_STRIDE) / 4) as usize,
        });
    }
    None
}

/// The configuration data words of a Xilinx bitstream payload, as written to
/// [`Reg::cfg_data`]: four bytes per word in file order, the first in bits 31:24 (so the
/// sync word reads `0xAA995566`). Refuses a payload that is not a whole number of words.
pub fn config_words(payload: &[u8]) -> Result<impl Iterator<Item = u32> + '_, RegError> {
    if payload.len() % 4 != 0 {
        return Err(RegError::ConfigLength { len: payload.len() });
    }
    Ok(payload
        .chunks_exact(4)
        .map(|c| u32::from_be_bytes([c[0], c[1], c[2], c[3]])))
}

/// Checks a DMA request the way the engine does: the buffer at bus address `addr` with
/// length `len` must be 64-byte aligned, a multiple of 8 bytes long, at most
/// [`DMA_MAX_LEN`], below 4 GiB as a whole, and at least `needed` bytes (the block size).
pub fn check_dma_request(addr: u64, len: u64, needed: u64) -> Result<(), RegError> {
    let bad = |reason| RegError::BadDmaRequest { addr, len, reason };
    if addr % DMA_ADDR_ALIGN != 0 {
        return Err(bad("the address must be aligned to 64 bytes"));
    }
    if len == 0 || len % u64::from(DMA_LEN_ALIGN) != 0 {
        return Err(bad("the length must be a non-zero multiple of 8 bytes"));
    }
    if len > u64::from(DMA_MAX_LEN) {
        return Err(bad("the length is past the engine's maximum of 1 MiB"));
    }
    match addr.checked_add(len) {
        Some(end) if end <= DMA_MASK + 1 => {}
        _ => {
            return Err(bad(
                "the buffer must lie below 4 GiB: the board has 32-bit bus addressing",
            ));
        }
    }
    if len < needed {
        return Err(bad("the buffer is shorter than the result block"));
    }
    Ok(())
}

/// Where each result lies in a DMA block's payload: chip 0's `ni` results, then chip 1's,
/// and so on, each result `fwords` words of its chip. Built from each chip's [`Reg::ni`]
/// and [`Reg::fwords`], so that the driver and the device agree on the order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ResultLayout {
    ni: [usize; NCHIP],
    fwords: [usize; NCHIP],
    start: [usize; NCHIP],
    words: usize,
}

impl ResultLayout {
    /// The layout for `(ni, fwords)` of each chip. `ni` may be 0 (an idle chip, whose
    /// `fwords` is then not checked); otherwise `ni` is at most [`MAX_SLOTS_PER_CHIP`] and
    /// `fwords` in `1..=FDIM`.
    pub fn new(chips: [(usize, usize); NCHIP]) -> Result<Self, RegError> {
        let mut layout = ResultLayout {
            ni: [0; NCHIP],
            fwords: [0; NCHIP],
            start: [0; NCHIP],
            words: 0,
        };
        for (c, &(ni, fwords)) in chips.iter().enumerate() {
            if ni > MAX_SLOTS_PER_CHIP {
                return Err(RegError::SlotOutOfRange {
                    slot: ni,
                    slots: MAX_SLOTS_PER_CHIP,
                });
            }
            if ni > 0 {
                check_range("result words per i-particle", fwords, FDIM)?;
            }
            layout.ni[c] = ni;
            layout.fwords[c] = if ni > 0 { fwords } else { 0 };
            layout.start[c] = layout.words;
            layout.words += ni * layout.fwords[c];
        }
        Ok(layout)
    }

    /// Payload words of the block.
    pub fn words(&self) -> usize {
        self.words
    }

    /// Results (i-particles) in the block.
    pub fn results(&self) -> usize {
        self.ni.iter().sum()
    }

    /// Index in the payload of word `word` of the result of chip `chip`, slot `slot`.
    pub fn index(&self, chip: usize, slot: usize, word: usize) -> Result<usize, RegError> {
        if chip >= NCHIP {
            return Err(RegError::ChipOutOfRange { chip });
        }
        if slot >= self.ni[chip] {
            return Err(RegError::SlotOutOfRange {
                slot,
                slots: self.ni[chip],
            });
        }
        if word >= self.fwords[chip] {
            return Err(RegError::WordOutOfRange {
                word,
                words: self.fwords[chip],
                what: "result",
            });
        }
        Ok(self.start[chip] + slot * self.fwords[chip] + word)
    }
}

/// Magic of a DMA block header: ASCII `GBLK` in memory order.
pub const DMA_BLOCK_MAGIC: u32 = u32::from_le_bytes(*b"GBLK");
/// Magic of a DMA block trailer: ASCII `GEND` in memory order.
pub const DMA_TRAILER_MAGIC: u32 = u32::from_le_bytes(*b"GEND");
/// Bytes of a DMA block header.
pub const DMA_HEADER_LEN: usize = 24;
/// Bytes of a DMA block trailer.
pub const DMA_TRAILER_LEN: usize = 8;

/// Size in bytes of a DMA block with `words` payload words: header, payload, trailer.
/// Saturates instead of overflowing, so a huge count is simply too long for any buffer.
pub const fn dma_block_len(words: usize) -> usize {
    DMA_HEADER_LEN
        .saturating_add(words.saturating_mul(8))
        .saturating_add(DMA_TRAILER_LEN)
}

/// The next DMA sequence number after `seq`: wraps and skips 0, which never names a block
/// (a zeroed buffer must not pass as a block).
pub const fn next_seq(seq: u32) -> u32 {
    match seq.wrapping_add(1) {
        0 => 1,
        s => s,
    }
}

/// The header of a DMA block, as written by the board. All fields little-endian:
///
/// | offset | field | meaning |
/// |---|---|---|
/// | 0 | magic | [`DMA_BLOCK_MAGIC`] |
/// | 4 | seq | [`Reg::DMA_SEQ`] at start |
/// | 8 | words | payload words (64-bit) |
/// | 12 | status | [`Reg::PIPE_STATUS`] of the run whose results these are |
/// | 16 | results | i-particles in the payload (sum of [`Reg::ni`]) |
/// | 20 | crc | [`crc32c`] of header bytes 0..20 followed by the payload |
///
/// The payload follows at offset 24: for chip 0 to 3, for each of its `ni` slots in slot
/// order, the chip's `fwords` result words. Then the trailer: `seq` again and
/// [`DMA_TRAILER_MAGIC`]. The board writes the block in address order, trailer last.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DmaHeader {
    /// The sequence number.
    pub seq: u32,
    /// Payload words.
    pub words: u32,
    /// [`PipeStatus`] bits of the run.
    pub status: u32,
    /// Results (i-particles) in the payload.
    pub results: u32,
    /// The stored CRC-32C.
    pub crc: u32,
}

/// A DMA block that passed every check of [`parse_dma_block`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DmaBlock<'a> {
    /// Its header.
    pub header: DmaHeader,
    payload: &'a [u8],
}

impl DmaBlock<'_> {
    /// Payload word `k` (`None` past the end).
    pub fn word(&self, k: usize) -> Option<u64> {
        let start = k.checked_mul(8)?;
        let bytes = self.payload.get(start..start.checked_add(8)?)?;
        let mut w = [0u8; 8];
        w.copy_from_slice(bytes);
        Some(u64::from_le_bytes(w))
    }

    /// The payload words in order.
    pub fn words(&self) -> impl Iterator<Item = u64> + '_ {
        self.payload.chunks_exact(8).map(|c| {
            let mut w = [0u8; 8];
            w.copy_from_slice(c);
            u64::from_le_bytes(w)
        })
    }

    /// The number of payload words.
    pub fn len(&self) -> usize {
        self.payload.len() / 8
    }

    /// Whether the payload is empty.
    pub fn is_empty(&self) -> bool {
        self.payload.is_empty()
    }
}

/// Why a DMA block is refused. None of these may ever be returned as data.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum DmaBlockError {
    /// The buffer cannot hold the block the host expects.
    #[error("DMA buffer of {len} bytes is too short for a block of {needed} bytes")]
    TooShort {
        /// The buffer's length.
        len: usize,
        /// The block's length.
        needed: usize,
    },
    /// No block header: the DMA did not happen, or something else wrote the buffer.
    #[error(
        "DMA block has magic {found:#010x}, not {DMA_BLOCK_MAGIC:#010x}: \
         the board did not write this buffer"
    )]
    BadMagic {
        /// The magic found.
        found: u32,
    },
    /// The header announces another payload size than the host expects.
    #[error("DMA block has {found} payload words, expected {expected}")]
    WordCount {
        /// The word count in the header.
        found: u32,
        /// The word count the host expects.
        expected: u32,
    },
    /// The checksum does not match: the block is torn (partly old, partly new) or corrupt.
    #[error(
        "DMA block {seq} fails its CRC-32C (stored {stored:#010x}, computed {computed:#010x}): \
         torn or corrupted block"
    )]
    Checksum {
        /// The sequence number in the header.
        seq: u32,
        /// The CRC in the header.
        stored: u32,
        /// The CRC of the bytes.
        computed: u32,
    },
    /// The trailer does not close this block: the transfer stopped part way.
    #[error(
        "DMA block {seq} has trailer seq {trailer_seq} magic {trailer_magic:#010x}: \
         torn block (the transfer did not complete)"
    )]
    Trailer {
        /// The sequence number in the header.
        seq: u32,
        /// The sequence number in the trailer.
        trailer_seq: u32,
        /// The magic in the trailer.
        trailer_magic: u32,
    },
    /// An intact block, but from another transfer.
    #[error("stale DMA block: sequence number {found}, expected {expected}")]
    Stale {
        /// The sequence number found.
        found: u32,
        /// The sequence number the host wrote to [`Reg::DMA_SEQ`].
        expected: u32,
    },
    /// The board flagged the run as failed.
    #[error("DMA block {seq} carries pipeline error status {status:?}")]
    RunFailed {
        /// The sequence number.
        seq: u32,
        /// The error bits.
        status: PipeStatus,
    },
    /// The payload does not fit the header or the buffer (writer side).
    #[error("DMA block of {words} words does not fit: {reason}")]
    Layout {
        /// The payload words.
        words: usize,
        /// Why.
        reason: &'static str,
    },
}

fn le_u32(buf: &[u8], at: usize) -> u32 {
    let mut w = [0u8; 4];
    if let Some(b) = buf.get(at..at + 4) {
        w.copy_from_slice(b);
    }
    u32::from_le_bytes(w)
}

/// Writes a DMA block (header, payload, trailer) into `buf`, as the board does; returns its
/// length. `status` is the run's [`PipeStatus`] bits, `results` the i-particles in the
/// payload.
pub fn write_dma_block(
    buf: &mut [u8],
    seq: u32,
    status: u32,
    results: u32,
    payload: &[u64],
) -> Result<usize, DmaBlockError> {
    let words = u32::try_from(payload.len()).map_err(|_| DmaBlockError::Layout {
        words: payload.len(),
        reason: "more than 2^32 words",
    })?;
    let len = dma_block_len(payload.len());
    if buf.len() < len {
        return Err(DmaBlockError::TooShort {
            len: buf.len(),
            needed: len,
        });
    }
    buf[0..4].copy_from_slice(&DMA_BLOCK_MAGIC.to_le_bytes());
    buf[4..8].copy_from_slice(&seq.to_le_bytes());
    buf[8..12].copy_from_slice(&words.to_le_bytes());
    buf[12..16].copy_from_slice(&status.to_le_bytes());
    buf[16..20].copy_from_slice(&results.to_le_bytes());
    let body = DMA_HEADER_LEN..DMA_HEADER_LEN + 8 * payload.len();
    for (dst, w) in buf[body.clone()].chunks_exact_mut(8).zip(payload) {
        dst.copy_from_slice(&w.to_le_bytes());
    }
    let crc = crc32c_finish(crc32c_update(
        crc32c_update(CRC32C_INIT, &buf[0..20]),
        &buf[body.clone()],
    ));
    buf[20..24].copy_from_slice(&crc.to_le_bytes());
    let t = body.end;
    buf[t..t + 4].copy_from_slice(&seq.to_le_bytes());
    buf[t + 4..t + 8].copy_from_slice(&DMA_TRAILER_MAGIC.to_le_bytes());
    Ok(len)
}

/// Checks a DMA block the host asked for with sequence number `expected_seq` and a payload
/// of `expected_words` words. The checks, in order: the buffer is long enough, the magic,
/// the word count, the CRC (a torn or corrupt block), the trailer (a transfer that stopped
/// part way), the sequence number (a stale block), the run's status. Only a block that
/// passes all of them is returned.
pub fn parse_dma_block(
    buf: &[u8],
    expected_seq: u32,
    expected_words: u32,
) -> Result<DmaBlock<'_>, DmaBlockError> {
    let words = expected_words as usize;
    let needed = dma_block_len(words);
    if buf.len() < needed {
        return Err(DmaBlockError::TooShort {
            len: buf.len(),
            needed,
        });
    }
    let magic = le_u32(buf, 0);
    if magic != DMA_BLOCK_MAGIC {
        return Err(DmaBlockError::BadMagic { found: magic });
    }
    let header = DmaHeader {
        seq: le_u32(buf, 4),
        words: le_u32(buf, 8),
        status: le_u32(buf, 12),
        results: le_u32(buf, 16),
        crc: le_u32(buf, 20),
    };
    if header.words != expected_words {
        return Err(DmaBlockError::WordCount {
            found: header.words,
            expected: expected_words,
        });
    }
    let body = &buf[DMA_HEADER_LEN..DMA_HEADER_LEN + 8 * words];
    let computed = crc32c_finish(crc32c_update(crc32c_update(CRC32C_INIT, &buf[0..20]), body));
    if computed != header.crc {
        return Err(DmaBlockError::Checksum {
            seq: header.seq,
            stored: header.crc,
            computed,
        });
    }
    let t = DMA_HEADER_LEN + 8 * words;
    let trailer_seq = le_u32(buf, t);
    let trailer_magic = le_u32(buf, t + 4);
    if trailer_seq != header.seq || trailer_magic != DMA_TRAILER_MAGIC {
        return Err(DmaBlockError::Trailer {
            seq: header.seq,
            trailer_seq,
            trailer_magic,
        });
    }
    if header.seq != expected_seq {
        return Err(DmaBlockError::Stale {
            found: header.seq,
            expected: expected_seq,
        });
    }
    let errors = PipeStatus::from_bits_retain(header.status) & PipeStatus::ERRORS;
    if !errors.is_empty() {
        return Err(DmaBlockError::RunFailed {
            seq: header.seq,
            status: errors,
        });
    }
    Ok(DmaBlock {
        header,
        payload: body,
    })
}

/// CRC-32C (Castagnoli) as used by iSCSI (RFC 3720) and ext4: reflected polynomial
/// `0x82F63B78`, initial value and final xor `0xFFFF_FFFF`. `crc32c(b"123456789")` is
/// `0xE306_9283`.
pub fn crc32c(data: &[u8]) -> u32 {
    crc32c_finish(crc32c_update(CRC32C_INIT, data))
}

/// The running value a CRC-32C starts from.
pub const CRC32C_INIT: u32 = 0xFFFF_FFFF;

/// Feeds `data` into a running CRC-32C (table driven, one byte per step).
pub fn crc32c_update(mut crc: u32, data: &[u8]) -> u32 {
    for &b in data {
        crc = CRC32C_TABLE[((crc ^ u32::from(b)) & 0xFF) as usize] ^ (crc >> 8);
    }
    crc
}

/// Turns a running CRC-32C into the checksum (the final xor).
pub const fn crc32c_finish(crc: u32) -> u32 {
    !crc
}

/// The reflected CRC-32C polynomial.
const CRC32C_POLY: u32 = 0x82F6_3B78;

/// The CRC-32C of one byte, bit by bit: the plain reference the table is built from and
/// tested against.
const fn crc32c_byte_bitwise(mut crc: u32) -> u32 {
    let mut k = 0;
    while k < 8 {
        crc = if crc & 1 != 0 {
            (crc >> 1) ^ CRC32C_POLY
        } else {
            crc >> 1
        };
        k += 1;
    }
    crc
}

const CRC32C_TABLE: [u32; 256] = {
    let mut t = [0u32; 256];
    let mut i = 0;
    while i < 256 {
        t[i] = crc32c_byte_bitwise(i as u32);
        i += 1;
    }
    t
};

/// CRC-32C computed bit by bit: the reference twin of [`crc32c`].
pub fn crc32c_reference(data: &[u8]) -> u32 {
    let mut crc = CRC32C_INIT;
    for &b in data {
        crc = crc32c_byte_bitwise(crc ^ u32::from(b));
    }
    !crc
}

/// Timings and limits the mock device models and the driver's timeouts rest on.
///
/// Transfer figures are those measured on PROGRAPE-3 in the seed paper (Nakasato & Hamada):
/// PIO writes 220 MB/s raw, DMA reads 400 MB/s for 64 KiB transfers and 110 MB/s for
/// 512-byte ones, on PCI 64-bit/66 MHz (peak 533 MB/s), pipelines at up to 133.3 MHz.
pub mod timing {
    use std::time::Duration;

    /// Pipeline clock of the seed's designs, in Hz (133.3 MHz).
    pub const PIPE_CLOCK_HZ: f64 = 133.333e6;
    /// Peak of PCI 64-bit/66 MHz in bytes per second.
    pub const PCI_PEAK_BYTES_PER_S: f64 = 533.0e6;
    /// PIO write rate from host to board, bytes per second (seed: 220 MB/s raw).
    pub const PIO_WRITE_BYTES_PER_S: f64 = 220.0e6;
    /// Measured DMA read rate for 64 KiB transfers (seed: about 400 MB/s).
    pub const DMA_RATE_64K: f64 = 400.0e6;
    /// Measured DMA read rate for 512-byte transfers (seed: about 110 MB/s).
    pub const DMA_RATE_512: f64 = 110.0e6;

    /// The DMA time model `t(n) = setup + n / rate` through the seed's two measurements:
    /// `(setup in seconds, rate in bytes per second)`. About 3.4 us and 408 MB/s.
    pub fn dma_model() -> (f64, f64) {
        let (n1, n2) = (512.0, 65536.0);
        let (t1, t2) = (n1 / DMA_RATE_512, n2 / DMA_RATE_64K);
        let rate = (n2 - n1) / (t2 - t1);
        (t1 - n1 / rate, rate)
    }

    /// Modelled time of one DMA of `bytes` bytes.
    pub fn dma_seconds(bytes: usize) -> f64 {
        let (setup, rate) = dma_model();
        setup + bytes as f64 / rate
    }

    /// Modelled time of a PIO write of `bytes` bytes.
    pub fn pio_seconds(bytes: usize) -> f64 {
        bytes as f64 / PIO_WRITE_BYTES_PER_S
    }

    /// Bytes a write-combining mapping sends in one bus transaction on x86 (one cache
    /// line).
    pub const WC_LINE_BYTES: usize = 64;

    /// Overhead of one PIO write transaction on the bus beyond its data phases, in
    /// seconds: what makes a [`WC_LINE_BYTES`] transaction give the seed's
    /// [`PIO_WRITE_BYTES_PER_S`] at the bus peak [`PCI_PEAK_BYTES_PER_S`]
    /// (`64 / 220e6 - 64 / 533e6`, 170.8 ns).
    pub fn pio_transaction_seconds() -> f64 {
        let line = WC_LINE_BYTES as f64;
        line / PIO_WRITE_BYTES_PER_S - line / PCI_PEAK_BYTES_PER_S
    }

    /// Modelled rate of PIO writes made of `access`-byte stores, one bus transaction each
    /// (`access / (overhead + access / peak)`): 22 MB/s for 32-bit stores, 43 MB/s for
    /// 64-bit ones, the seed's 220 MB/s for write-combined cache lines.
    pub fn pio_rate_at(access: usize) -> f64 {
        let a = access as f64;
        a / (pio_transaction_seconds() + a / PCI_PEAK_BYTES_PER_S)
    }

    /// Longest time a reset may take ([`super::BoardStatus::RESET_BUSY`] set).
    pub const RESET_MAX: Duration = Duration::from_millis(10);
    /// Longest time from [`super::CfgCtrl::PROG`] to [`super::CfgStatus::INIT`].
    pub const INIT_MAX: Duration = Duration::from_millis(10);
    /// Longest time from the last configuration word to [`super::CfgStatus::DONE`].
    pub const DONE_MAX: Duration = Duration::from_millis(100);
    /// Longest time the DMA engine takes for [`super::DMA_MAX_LEN`] bytes, with margin.
    pub const DMA_MAX: Duration = Duration::from_millis(50);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pci_ids_agree_with_the_udev_configuration() {
        let conf = include_str!("../../udev/progrape.conf");
        let line = conf
            .lines()
            .find(|l| l.starts_with("PROGRAPE_PCI_IDS="))
            .expect("PROGRAPE_PCI_IDS in udev/progrape.conf");
        let ids = format!("{PCI_VENDOR_ID:04x}:{PCI_DEVICE_ID:04x}");
        assert!(line.contains(&ids), "{line} does not name {ids}");
    }

    #[test]
    fn result_layout_orders_chip_then_slot_then_word() {
        let l = ResultLayout::new([(16, 3), (0, 0), (5, 8), (1, 1)]).expect("valid");
        assert_eq!(l.words(), 16 * 3 + 5 * 8 + 1);
        assert_eq!(l.results(), 22);
        assert_eq!(l.index(0, 0, 0), Ok(0));
        assert_eq!(l.index(0, 15, 2), Ok(47));
        assert_eq!(l.index(2, 0, 0), Ok(48));
        assert_eq!(l.index(2, 4, 7), Ok(48 + 39));
        assert_eq!(l.index(3, 0, 0), Ok(88));
        assert!(matches!(
            l.index(1, 0, 0),
            Err(RegError::SlotOutOfRange { slots: 0, .. })
        ));
        assert!(matches!(
            l.index(0, 0, 3),
            Err(RegError::WordOutOfRange { words: 3, .. })
        ));
        assert_eq!(l.index(4, 0, 0), Err(RegError::ChipOutOfRange { chip: 4 }));
        // Every index is hit exactly once.
        let mut seen = vec![0u32; l.words()];
        for (c, (ni, fw)) in [(16, 3), (0, 0), (5, 8), (1, 1)].into_iter().enumerate() {
            for s in 0..ni {
                for w in 0..fw {
                    seen[l.index(c, s, w).expect("in range")] += 1;
                }
            }
        }
        assert!(seen.iter().all(|&n| n == 1));
        assert!(ResultLayout::new([(257, 1), (0, 0), (0, 0), (0, 0)]).is_err());
        assert!(ResultLayout::new([(1, 9), (0, 0), (0, 0), (0, 0)]).is_err());
        assert!(ResultLayout::new([(1, 0), (0, 0), (0, 0), (0, 0)]).is_err());
        let max = ResultLayout::new([(256, 8); NCHIP]).expect("largest");
        assert_eq!(dma_block_len(max.words()), 65568);
        assert!(dma_block_len(max.words()) as u32 <= DMA_MAX_LEN);
    }

    #[test]
    fn crc32c_known_vectors() {
        // RFC 3720 appendix B.4 and the common check value.
        assert_eq!(crc32c(b"123456789"), 0xE306_9283);
        assert_eq!(crc32c(&[0u8; 32]), 0x8A91_36AA);
        assert_eq!(crc32c(&[0xFFu8; 32]), 0x62A8_AB43);
        let inc: Vec<u8> = (0u8..32).collect();
        assert_eq!(crc32c(&inc), 0x46DD_794E);
        let dec: Vec<u8> = (0u8..32).rev().collect();
        assert_eq!(crc32c(&dec), 0x113F_DB5C);
        assert_eq!(crc32c(b""), 0);
    }

    #[test]
    fn crc32c_table_equals_reference() {
        let mut data = Vec::new();
        let mut x = 0x1234_5678u32;
        for len in 0..300 {
            assert_eq!(crc32c(&data), crc32c_reference(&data), "len {len}");
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            data.push(x as u8);
        }
        // Incremental updates equal one pass.
        let (a, b) = data.split_at(123);
        assert_eq!(
            crc32c_finish(crc32c_update(crc32c_update(CRC32C_INIT, a), b)),
            crc32c(&data)
        );
    }

    fn sample_block(seq: u32) -> (Vec<u8>, Vec<u64>) {
        let payload: Vec<u64> = (0..24u64)
            .map(|k| k.wrapping_mul(0x9E37_79B9_7F4A_7C15))
            .collect();
        let mut buf = vec![0u8; dma_block_len(payload.len()) + 16];
        let n = write_dma_block(&mut buf, seq, PipeStatus::DONE.bits(), 3, &payload);
        assert_eq!(n, Ok(dma_block_len(24)));
        (buf, payload)
    }

    #[test]
    fn dma_block_round_trip() {
        let (buf, payload) = sample_block(7);
        let block = parse_dma_block(&buf, 7, 24).expect("valid block");
        assert_eq!(block.header.seq, 7);
        assert_eq!(block.header.results, 3);
        assert_eq!(block.len(), 24);
        assert_eq!(block.words().collect::<Vec<_>>(), payload);
        assert_eq!(block.word(5), Some(payload[5]));
        assert_eq!(block.word(24), None);
        assert_eq!(&buf[0..4], b"GBLK");
        assert_eq!(&buf[dma_block_len(24) - 4..dma_block_len(24)], b"GEND");
    }

    #[test]
    fn dma_block_header_fixed_vector() {
        // One fixed block: pins the layout and the checksum against accidental change.
        let mut buf = [0u8; 40];
        let n = write_dma_block(&mut buf, 1, 2, 1, &[0x0102_0304_0506_0708]);
        assert_eq!(n, Ok(40));
        let mut expect_crc_input = Vec::new();
        expect_crc_input.extend_from_slice(b"GBLK");
        expect_crc_input.extend_from_slice(&[1, 0, 0, 0, 1, 0, 0, 0, 2, 0, 0, 0, 1, 0, 0, 0]);
        expect_crc_input.extend_from_slice(&[8, 7, 6, 5, 4, 3, 2, 1]);
        assert_eq!(&buf[0..20], &expect_crc_input[0..20]);
        assert_eq!(&buf[24..32], &expect_crc_input[20..28]);
        // The CRC as a literal, computed once outside this code base (a bitwise CRC-32C in
        // Python, reflected polynomial 0x82F63B78, itself checked against RFC 3720's
        // vectors: "123456789" -> 0xE3069283, 32 zero bytes -> 0x8A9136AA) over header
        // bytes 0..20 then the payload, as the interface text says. A change of the
        // covered bytes in writer and parser alike changes it (bytes 0..16 only:
        // 0xAE98E099).
        assert_eq!(
            u32::from_le_bytes([buf[20], buf[21], buf[22], buf[23]]),
            0x3D7F_03CA
        );
        assert_eq!(crc32c(&expect_crc_input), 0x3D7F_03CA);
        assert_eq!(&buf[32..36], &[1, 0, 0, 0]);
    }

    #[test]
    fn torn_block_detected() {
        // A newer header over an older payload: the CRC must fail.
        let (old, _) = sample_block(7);
        let (mut new, _) = sample_block(8);
        // Overwrite the payload of the new block with different words, keep its header.
        let payload2: Vec<u64> = (0..24u64).map(|k| k + 1).collect();
        let mut other = vec![0u8; dma_block_len(24)];
        write_dma_block(&mut other, 8, PipeStatus::DONE.bits(), 3, &payload2).expect("fits");
        new[DMA_HEADER_LEN + 64..DMA_HEADER_LEN + 128]
            .copy_from_slice(&other[DMA_HEADER_LEN + 64..DMA_HEADER_LEN + 128]);
        assert!(matches!(
            parse_dma_block(&new, 8, 24),
            Err(DmaBlockError::Checksum { seq: 8, .. })
        ));
        // A transfer that stopped before the trailer: the old block's trailer remains.
        let (mut cut, _) = sample_block(8);
        let t = dma_block_len(24) - DMA_TRAILER_LEN;
        cut[t..t + 8].copy_from_slice(&old[t..t + 8]);
        assert!(matches!(
            parse_dma_block(&cut, 8, 24),
            Err(DmaBlockError::Trailer {
                seq: 8,
                trailer_seq: 7,
                ..
            })
        ));
        // A single flipped bit anywhere in header or payload is caught.
        let (good, _) = sample_block(9);
        for byte in (4..20).chain(DMA_HEADER_LEN..t) {
            let mut bad = good.clone();
            bad[byte] ^= 0x10;
            assert!(parse_dma_block(&bad, 9, 24).is_err(), "byte {byte}");
        }
    }

    #[test]
    fn stale_block_detected() {
        let (buf, _) = sample_block(41);
        assert_eq!(
            parse_dma_block(&buf, 42, 24),
            Err(DmaBlockError::Stale {
                found: 41,
                expected: 42
            })
        );
    }

    #[test]
    fn other_block_errors() {
        let zero = vec![0u8; dma_block_len(24)];
        assert_eq!(
            parse_dma_block(&zero, 1, 24),
            Err(DmaBlockError::BadMagic { found: 0 })
        );
        let (buf, _) = sample_block(3);
        assert_eq!(
            parse_dma_block(&buf, 3, 23),
            Err(DmaBlockError::WordCount {
                found: 24,
                expected: 23
            })
        );
        assert!(matches!(
            parse_dma_block(&buf[..100], 3, 24),
            Err(DmaBlockError::TooShort { len: 100, .. })
        ));
        let mut failed = vec![0u8; dma_block_len(1)];
        let status = (PipeStatus::DONE | PipeStatus::ERR_CHIP2).bits();
        write_dma_block(&mut failed, 5, status, 1, &[0]).expect("fits");
        assert_eq!(
            parse_dma_block(&failed, 5, 1),
            Err(DmaBlockError::RunFailed {
                seq: 5,
                status: PipeStatus::ERR_CHIP2
            })
        );
        let mut short = [0u8; 39];
        assert!(matches!(
            write_dma_block(&mut short, 1, 0, 1, &[0]),
            Err(DmaBlockError::TooShort { needed: 40, .. })
        ));
        let msg = DmaBlockError::Stale {
            found: 1,
            expected: 2,
        }
        .to_string();
        assert!(msg.contains("stale"), "{msg}");
    }

    #[test]
    fn seq_skips_zero() {
        assert_eq!(next_seq(1), 2);
        assert_eq!(next_seq(u32::MAX), 1);
        assert_eq!(next_seq(0), 1);
    }

    #[test]
    fn register_offsets_are_unique_aligned_and_in_bar0() {
        let mut all: Vec<Reg> = Reg::FIXED.to_vec();
        for c in 0..NCHIP {
            for f in [
                Reg::cfg_ctrl,
                Reg::cfg_status,
                Reg::cfg_data,
                Reg::cfg_count,
                Reg::design_id_lo,
                Reg::design_id_hi,
                Reg::npipe,
                Reg::nvmp,
                Reg::jmem_depth,
                Reg::jwords,
                Reg::iwords,
                Reg::fwords,
                Reg::nj,
                Reg::ni,
            ] {
                let r = f(c).expect("chip in range");
                assert_eq!(r.chip(), Some(c), "{r}");
                all.push(r);
            }
        }
        let mut offs: Vec<u32> = all.iter().map(|r| r.offset()).collect();
        offs.sort_unstable();
        offs.dedup();
        assert_eq!(offs.len(), all.len(), "duplicate offsets");
        for r in &all {
            assert_eq!(r.offset() % 4, 0, "{r}");
            assert!(u64::from(r.offset()) < BAR0_SIZE, "{r}");
            assert_eq!(Reg::decode(r.offset()), Some(*r));
            assert!(r.access().is_some());
            assert_ne!(r.name(), "UNDEFINED");
        }
        for off in (0..BAR0_SIZE as u32).step_by(4) {
            if let Some(r) = Reg::decode(off) {
                assert!(all.contains(&r), "decoder knows {r} that the lists do not");
            }
        }
        assert_eq!(Reg::decode(0x002), None);
        assert_eq!(Reg::decode(0x018), None);
        assert_eq!(Reg::cfg_status(2).map(|r| r.offset()), Ok(0x124));
        assert_eq!(Reg::ni(3).map(|r| r.offset()), Ok(0x4E4));
        assert_eq!(Reg::nj(4), Err(RegError::ChipOutOfRange { chip: 4 }));
        assert_eq!(
            Reg::cfg_data(1).map(|r| r.to_string()).as_deref(),
            Ok("CFG_DATA[1]@0x118")
        );
        assert_eq!(Reg::PIPE_STATUS.to_string(), "PIPE_STATUS@0x204");
    }

    #[test]
    fn status_bit31_is_never_used() {
        for bits in [
            BoardStatus::all().bits(),
            Irq::all().bits(),
            CfgStatus::all().bits(),
            PipeStatus::all().bits(),
            DmaStatus::all().bits(),
            Caps::all().bits(),
        ] {
            assert_eq!(bits & (1 << 31), 0);
            assert!(!is_vanished(bits));
        }
        assert!(is_vanished(0xFFFF_FFFF));
        assert_ne!(ID_MAGIC, u32::MAX);
        assert_eq!(VERSION & (1 << 31), 0);
        assert!(is_valid_design_id(DESIGN_ID_MASK));
        assert!(!is_valid_design_id(0));
        assert!(!is_valid_design_id(1 << 31));
        assert!(!is_valid_design_id(1 << 63));
    }

    #[test]
    fn exactly_the_data_registers_may_read_all_ones() {
        let mut data = Vec::new();
        for off in (0..BAR0_SIZE as u32).step_by(4) {
            let r = Reg(off);
            if r.may_read_all_ones() {
                assert!(Reg::decode(off).is_some(), "{r}");
                data.push(r.to_string());
            } else {
                assert!(r.reads_vanished(u32::MAX), "{r}");
            }
            assert!(!r.reads_vanished(0x7FFF_FFFF), "{r}");
        }
        let mut want: Vec<String> = [
            Reg::SCRATCH,
            Reg::RUN_CYCLES_LO,
            Reg::DMA_ADDR_LO,
            Reg::DMA_ADDR_HI,
            Reg::DMA_LEN,
            Reg::DMA_SEQ,
        ]
        .iter()
        .map(Reg::to_string)
        .collect();
        for c in 0..NCHIP {
            want.push(Reg::nj(c).expect("chip").to_string());
            want.push(Reg::ni(c).expect("chip").to_string());
        }
        data.sort();
        want.sort();
        assert_eq!(data, want);
    }

    #[test]
    fn geometry_checks_and_addresses() {
        let g = ChipGeometry::new(16, 1, 16384, 4, 4, 3).expect("gravity geometry");
        assert_eq!(g.slots(), 16);
        assert_eq!(g.ireg_offset(0, 0, 0, 0), Ok(IREG_BASE));
        // Packed: slot 5 of a 4-word design starts 5 x 16 bytes into the chip's part.
        assert_eq!(
            g.ireg_offset(2, 5, 0, 3),
            Ok(IREG_BASE + 2 * 0x4000 + 5 * 16 + 12)
        );
        assert_eq!(g.jmem_offset(16383, 3), Ok(16383 * 16 + 12));
        assert_eq!(g.jmem_offset(1, 0), Ok(16), "back to back");
        assert_eq!(
            g.jmem_offset(16384, 0),
            Err(RegError::JOutOfRange {
                j: 16384,
                depth: 16384
            })
        );
        assert!(matches!(
            g.jmem_offset(0, 4),
            Err(RegError::WordOutOfRange {
                word: 4,
                words: 4,
                ..
            })
        ));
        assert_eq!(
            g.ireg_offset(0, 16, 0, 0),
            Err(RegError::PipeOutOfRange {
                pipe: 16,
                npipe: 16
            })
        );
        assert_eq!(
            g.ireg_offset(0, 0, 1, 0),
            Err(RegError::VpipeOutOfRange { vpipe: 1, nvmp: 1 })
        );
        assert_eq!(
            g.ireg_offset(4, 0, 0, 0),
            Err(RegError::ChipOutOfRange { chip: 4 })
        );
        assert!(matches!(
            g.ireg_offset(0, 0, 0, 4),
            Err(RegError::WordOutOfRange { word: 4, .. })
        ));
        // Bursts: the whole j-memory in one, checked against the depth.
        assert_eq!(g.jmem_burst(0, 16384), Ok(JMEM_BASE));
        assert_eq!(g.jmem_burst(100, 10), Ok(1600));
        assert_eq!(
            g.jmem_burst(16000, 385),
            Err(RegError::JOutOfRange {
                j: 16384,
                depth: 16384
            })
        );
        assert_eq!(
            g.jmem_burst(usize::MAX, 2).map(|_| ()),
            Err(RegError::JOutOfRange {
                j: usize::MAX - 1,
                depth: 16384
            })
        );
        assert_eq!(g.ireg_burst(3, 0, 16), Ok(IREG_BASE + 3 * IREG_CHIP_STRIDE));
        assert_eq!(g.ireg_burst(1, 4, 2), Ok(IREG_BASE + IREG_CHIP_STRIDE + 64));
        assert_eq!(
            g.ireg_burst(0, 15, 2),
            Err(RegError::SlotOutOfRange {
                slot: 16,
                slots: 16
            })
        );
        assert_eq!(
            g.ireg_burst(4, 0, 1),
            Err(RegError::ChipOutOfRange { chip: 4 })
        );
        let v = ChipGeometry::new(2, 8, 1024, 16, 16, 8).expect("SPH-like geometry");
        assert_eq!(v.slot(1, 3), Ok(11));
        assert_eq!(
            v.ireg_offset(1, 1, 7, 15),
            Ok(IREG_BASE + IREG_CHIP_STRIDE + 15 * 64 + 60)
        );
        for bad in [
            ChipGeometry::new(0, 1, 1, 1, 1, 1),
            ChipGeometry::new(17, 16, 1, 1, 1, 1),
            ChipGeometry::new(1, 1, JMEM_MAX_DEPTH + 1, 1, 1, 1),
            ChipGeometry::new(1, 1, 1, JDIM + 1, 1, 1),
            ChipGeometry::new(1, 1, 1, 1, IDIM + 1, 1),
            ChipGeometry::new(1, 1, 1, 1, 1, FDIM + 1),
            ChipGeometry::new(1, usize::MAX, 1, 1, 1, 1),
        ] {
            assert!(matches!(bad, Err(RegError::BadGeometry { .. })), "{bad:?}");
        }
    }

    #[test]
    fn packed_windows_fit_bar1_and_decode_back() {
        assert!(BAR1_SIZE.is_power_of_two() && BAR0_SIZE.is_power_of_two());
        for jwords in 1..=JDIM {
            for (j, w) in [(0, 0), (1, jwords - 1), (JMEM_MAX_DEPTH - 1, jwords / 2)] {
                let off = jmem_packed_offset(jwords, j, w).expect("in range");
                assert!(off + 4 <= JMEM_BASE + JMEM_WINDOW_SIZE);
                assert_eq!(
                    decode_bar1(off),
                    Some(Bar1Target::Jmem {
                        index: j * jwords + w
                    })
                );
            }
            assert!(jmem_packed_offset(jwords, 0, jwords).is_err());
        }
        for iwords in [1, 3, 16] {
            for (chip, slot, word) in [(0, 0, 0), (3, 255, iwords - 1), (1, 17, iwords / 2)] {
                let off = ireg_packed_offset(chip, iwords, slot, word).expect("in range");
                assert!(off + 4 <= IREG_BASE + IREG_WINDOW_SIZE);
                assert_eq!(
                    decode_bar1(off),
                    Some(Bar1Target::Ireg {
                        chip,
                        index: slot * iwords + word
                    })
                );
            }
        }
        assert_eq!(decode_bar1(2), None);
        assert_eq!(decode_bar1(IREG_BASE + IREG_WINDOW_SIZE), None);
        assert_eq!(
            ireg_packed_offset(0, 4, 256, 0),
            Err(RegError::SlotOutOfRange {
                slot: 256,
                slots: 256
            })
        );
        assert!(matches!(
            jmem_packed_offset(0, 0, 0),
            Err(RegError::BadGeometry { .. })
        ));
        assert!(matches!(
            jmem_packed_offset(JDIM + 1, 0, 0),
            Err(RegError::BadGeometry { .. })
        ));
        assert!(matches!(
            ireg_packed_offset(0, IDIM + 1, 0, 0),
            Err(RegError::BadGeometry { .. })
        ));
        assert_eq!(
            jmem_packed_offset(4, JMEM_MAX_DEPTH, 0),
            Err(RegError::JOutOfRange {
                j: JMEM_MAX_DEPTH,
                depth: JMEM_MAX_DEPTH
            })
        );
        assert_eq!(
            ireg_packed_offset(4, 1, 0, 0),
            Err(RegError::ChipOutOfRange { chip: 4 })
        );
    }

    #[test]
    fn dma_requests() {
        let need = dma_block_len(16 * 4 * 3) as u64;
        assert_eq!(check_dma_request(0x1000, 0x1000, need), Ok(()));
        let reason = |r: Result<(), RegError>| match r {
            Err(RegError::BadDmaRequest { reason, .. }) => reason,
            other => panic!("expected a refusal, got {other:?}"),
        };
        assert!(reason(check_dma_request(0x1008, 0x1000, need)).contains("aligned"));
        assert!(reason(check_dma_request(0x1000, 0x1004, need)).contains("multiple"));
        assert!(reason(check_dma_request(0x1000, 0, 0)).contains("multiple"));
        assert!(reason(check_dma_request(0, 0x20_0000, need)).contains("maximum"));
        assert!(reason(check_dma_request(0x1_0000_0000, 0x1000, need)).contains("4 GiB"));
        assert!(reason(check_dma_request(0xFFFF_F000, 0x2000, need)).contains("4 GiB"));
        assert_eq!(check_dma_request(0xFFFF_F000, 0x1000, 64), Ok(()));
        assert!(reason(check_dma_request(0x1000, 64, need)).contains("shorter"));
    }

    #[test]
    fn config_words_are_big_endian() {
        let words: Vec<u32> = config_words(&[0xAA, 0x99, 0x55, 0x66, 1, 2, 3, 4])
            .expect("whole words")
            .collect();
        assert_eq!(words, [0xAA99_5566, 0x0102_0304]);
        assert!(matches!(
            config_words(&[1, 2, 3]).map(|_| ()),
            Err(RegError::ConfigLength { len: 3 })
        ));
    }

    #[test]
    fn timing_model_reproduces_the_seed() {
        let (setup, rate) = timing::dma_model();
        let r64 = 65536.0 / timing::dma_seconds(65536);
        let r512 = 512.0 / timing::dma_seconds(512);
        assert!((r64 - 400e6).abs() < 1.0, "{r64}");
        assert!((r512 - 110e6).abs() < 1.0, "{r512}");
        assert!(setup > 3.0e-6 && setup < 4.0e-6, "{setup}");
        assert!(
            rate < timing::PCI_PEAK_BYTES_PER_S && rate > 400e6,
            "{rate}"
        );
        assert!((timing::pio_seconds(220_000_000) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn caps_and_versions() {
        let caps = Caps::from_bits_retain(4 | Caps::MSI.bits());
        assert_eq!(caps.nchip(), 4);
        assert!(caps.contains(Caps::MSI));
        assert_eq!(VERSION, 0x0002_0000);
        assert_eq!(&ID_MAGIC.to_be_bytes(), b"PGB3");
        assert_eq!(PipeStatus::err_chip(3), Some(PipeStatus::ERR_CHIP3));
        assert_eq!(PipeStatus::err_chip(4), None);
        assert!(!PipeStatus::ERRORS.contains(PipeStatus::DONE));
        assert!(!DmaStatus::ERRORS.contains(DmaStatus::DONE));
    }
}
