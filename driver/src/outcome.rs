//! What the board protocols report about a failure: which recovery they made
//! ([`Recovery`]), which configuration step failed ([`ConfigStep`]), what was wrong with a
//! refused DMA block ([`DmaFault`]). Defined below both [`crate::error`] and
//! [`crate::board`] (which re-exports them), so that the error type does not depend on the
//! protocols that return it: `error` uses only `regs` and this module, `board` uses `error`.

use std::fmt;

use crate::regs::{DmaBlockError, PipeStatus};

/// What the driver did after a failure (9.8).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Recovery {
    /// `RESET = DMA`: only the DMA engine was reset, after a DMA failure; the run's
    /// results, the counts, configuration, j-memory and i-registers are kept, so the
    /// results may be read again without running again.
    Dma,
    /// `RESET = PIPE | DMA`: the run and the DMA were aborted; configuration, j-memory
    /// and i-registers are kept (the j and i counts are cleared), so the run may be tried
    /// again after setting the counts.
    Pipelines,
    /// `RESET = BOARD` (or a bus reset): every chip is unconfigured and must be loaded
    /// again.
    Board,
    /// The reset did not complete either: the board is in an unknown state.
    Failed,
}

impl fmt::Display for Recovery {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Recovery::Dma => {
                "the DMA engine was reset (the run's results are kept on the board: read them \
                 again)"
            }
            Recovery::Pipelines => {
                "the pipelines and DMA engine were reset (configuration and j-memory kept; \
                 set the counts and run again)"
            }
            Recovery::Board => "the board was reset: configure it again",
            Recovery::Failed => {
                "resetting the board failed as well: open it again, or reset it by the bus"
            }
        })
    }
}

/// A step of the configuration sequence (9.2), named in [`Error::ConfigFailed`](crate::Error::ConfigFailed).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ConfigStep {
    /// Writing PROG to [`Reg::cfg_ctrl`](crate::regs::Reg::cfg_ctrl).
    Prog,
    /// Waiting for [`CfgStatus::INIT`](crate::regs::CfgStatus::INIT).
    WaitInit,
    /// Streaming the payload through [`Reg::cfg_data`](crate::regs::Reg::cfg_data).
    Data,
    /// Checking [`Reg::cfg_count`](crate::regs::Reg::cfg_count) against the payload length.
    Count,
    /// The chip flagged [`CfgStatus::CRC_ERROR`](crate::regs::CfgStatus::CRC_ERROR).
    Crc,
    /// Waiting for [`CfgStatus::DONE`](crate::regs::CfgStatus::DONE).
    WaitDone,
    /// Checking the loaded design's id and geometry against what was expected.
    Verify,
}

impl fmt::Display for ConfigStep {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            ConfigStep::Prog => "PROG",
            ConfigStep::WaitInit => "wait for INIT",
            ConfigStep::Data => "configuration data",
            ConfigStep::Count => "byte count",
            ConfigStep::Crc => "CRC check",
            ConfigStep::WaitDone => "wait for DONE",
            ConfigStep::Verify => "design check",
        })
    }
}

/// What was wrong with a DMA transfer whose block was not taken ([`Error::ResultsRefused`](crate::Error::ResultsRefused)).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DmaFault {
    /// The block failed a check of [`regs::parse_dma_block`](crate::regs::parse_dma_block) (stale, torn, corrupt).
    #[error("{0}")]
    Block(DmaBlockError),
    /// The transfer stopped with a bus error ([`regs::DmaStatus::ERR_BUS`](crate::regs::DmaStatus::ERR_BUS)).
    #[error("bus error, DMA_STATUS {status:#06x}")]
    Bus {
        /// DMA_STATUS as read.
        status: u32,
    },
    /// The engine went idle without DONE.
    #[error("the transfer ended without DONE, DMA_STATUS {status:#06x}")]
    NotDone {
        /// DMA_STATUS as read.
        status: u32,
    },
    /// [`Reg::DMA_BYTES`](crate::regs::Reg::DMA_BYTES) is not the block's length: a short transfer.
    #[error("the transfer wrote {bytes} bytes, the block has {needed}")]
    Length {
        /// Bytes the engine wrote.
        bytes: u32,
        /// The block's length.
        needed: usize,
    },
    /// The block's result count is not the run's.
    #[error("the block holds {found} results, the run had {expected}")]
    Results {
        /// The header's count.
        found: u32,
        /// The i-particles of the run.
        expected: usize,
    },
}

/// The names of the bits set in a PIPE_STATUS value, for messages.
pub fn pipe_status_text(status: u32) -> String {
    let s = PipeStatus::from_bits_truncate(status);
    if s.is_empty() {
        return "no bit set".to_string();
    }
    let names: Vec<&str> = s.iter_names().map(|(n, _)| n).collect();
    names.join(" | ")
}
