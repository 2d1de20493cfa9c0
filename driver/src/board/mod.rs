//! The board protocols: the sequences of `docs/bioler3-interface.md` section 9 on top of a
//! [`Device`].
//!
//! A [`Board`] owns a `Box<dyn Device>` (the VFIO backend, the software board of
//! `progrape-mock`, or a mock) and drives the register interface of [`crate::regs`]:
//!
//! - [`Board::open`]: identify (9.1), then a pipeline and DMA reset for a clean start;
//! - [`Board::configure`]: load the four FPGAs (9.2) and check what they report;
//! - [`Board::write_j`], [`Board::set_nj`], [`Board::write_i`], [`Board::set_ni`] (9.3, 9.4);
//! - [`Board::run`] (or [`Board::start_run`] then [`Board::wait_run`]) (9.5);
//! - [`Board::read_results`]: one DMA of the whole run, checked, retried (9.6);
//! - [`Board::reset`] (9.7).
//!
//! Every wait has a timeout ([`Timeouts`]). A timeout or a device error resets the board
//! (9.8: pipelines and DMA first, the whole board if that fails) and returns an error that
//! says which reset was done ([`Recovery`]); a register that reads `0xFFFF_FFFF` means the
//! board is gone ([`TransportError::BoardVanished`]) and nothing more is touched. Requests the
//! loaded design cannot take are refused before any register is written. Results reach the
//! caller's buffer only from a block that passed every check of
//! [`regs::parse_dma_block`].

mod compute;
mod config;
mod results;

use std::fmt;
use std::time::{Duration, Instant};

use crate::bus::{Bar, Device, DmaBuffer, InterruptMode, WaitOutcome};
use crate::error::{Error, Result, TransportError};
use crate::regs::{self, BoardStatus, Caps, CfgStatus, ChipGeometry, Irq, NCHIP, Reg, ResetBits};

pub use crate::outcome::{ConfigStep, DmaFault, Recovery, pipe_status_text};
pub use compute::PIO_BURST_WORDS;
pub use config::{CONFIG_FIFO_WORDS, ChipLoad};

/// The BAR of the control and status registers.
pub const BAR0: Bar = Bar(0);
/// The BAR of the j-memory and i-register windows.
pub const BAR1: Bar = Bar(1);

/// Timeouts of the waits. The defaults are twice the maxima of [`regs::timing`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Timeouts {
    /// A reset ([`BoardStatus::RESET_BUSY`] to clear).
    pub reset: Duration,
    /// [`CfgStatus::INIT`] after PROG.
    pub init: Duration,
    /// [`CfgStatus::DONE`] after the last configuration word.
    pub done: Duration,
    /// A DMA transfer ([`regs::DmaStatus::BUSY`] to clear).
    pub dma: Duration,
    /// Added to four times the modelled run time for a run to finish.
    pub run_margin: Duration,
}

impl Default for Timeouts {
    fn default() -> Self {
        Timeouts {
            reset: regs::timing::RESET_MAX * 2,
            init: regs::timing::INIT_MAX * 2,
            done: regs::timing::DONE_MAX * 2,
            dma: regs::timing::DMA_MAX * 2,
            run_margin: Duration::from_millis(100),
        }
    }
}

/// How a [`Board`] drives the device.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BoardOptions {
    /// Wait for interrupts (MSI, else INTx) when the board and backend offer them; poll
    /// the status registers otherwise.
    pub interrupts: bool,
    /// DMA transfers tried again after a bad block (stale, torn, short, bus error) before
    /// the results are refused. The interface text says 3.
    pub dma_retries: u32,
    /// Times a chip's configuration is tried again after a CRC error (1 in the text).
    pub config_retries: u32,
    /// Timeouts of the waits.
    pub timeouts: Timeouts,
}

impl Default for BoardOptions {
    fn default() -> Self {
        BoardOptions {
            interrupts: true,
            dma_retries: 3,
            config_retries: 1,
            timeouts: Timeouts::default(),
        }
    }
}

/// What the board said about itself at [`Board::open`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BoardInfo {
    /// [`Reg::VERSION`]: major in 31:16, minor in 15:0.
    pub version: u32,
    /// [`Reg::BOARD_ID`]: serial number in 15:0, hardware revision in 23:16.
    pub board_id: u32,
    /// [`Reg::CAPS`].
    pub caps: Caps,
    /// [`Reg::CLOCK_KHZ`]: the pipeline clock in kHz.
    pub clock_khz: u32,
}

/// The design loaded in a chip: its 64-bit id (recorded in the `.pgb` container) and its
/// geometry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Design {
    /// The design id ([`Reg::design_id_lo`], [`Reg::design_id_hi`]).
    pub id: u64,
    /// Pipelines, slots, j-memory depth and word counts.
    pub geometry: ChipGeometry,
}

/// The narrowest reset a failure needs (9.8); [`Board::recover`] widens it when it fails.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Scope {
    /// A DMA failure: `RESET = DMA` keeps the run's results.
    Dma,
    /// A run, PIO or wait failure: `RESET = PIPE | DMA`.
    Pipelines,
    /// A configuration failure: `RESET = BOARD`.
    Board,
}

/// A failure inside a protocol, before the recovery has been decided.
#[derive(Debug)]
pub(crate) enum Fail {
    /// A device error (or a vanished board, which gets no reset).
    Dev(Error),
    /// A wait ran out of time.
    Stalled {
        what: &'static str,
        timeout: Duration,
        register: Reg,
        value: u32,
    },
    /// A run failed.
    Run(u32),
    /// The DMA engine refused the request.
    Dma(u32),
    /// No good block after every attempt.
    Refused { attempts: u32, last: DmaFault },
    /// A configuration step failed.
    Config {
        chip: usize,
        step: ConfigStep,
        detail: String,
    },
}

impl From<Error> for Fail {
    fn from(e: Error) -> Self {
        Fail::Dev(e)
    }
}

impl From<TransportError> for Fail {
    fn from(e: TransportError) -> Self {
        Fail::Dev(e.into())
    }
}

impl Fail {
    fn into_error(self, recovery: Recovery) -> Error {
        match self {
            Fail::Dev(e) => e,
            Fail::Stalled {
                what,
                timeout,
                register,
                value,
            } => Error::Stalled {
                what,
                timeout,
                register: register.to_string(),
                value,
                recovery,
            },
            Fail::Run(status) => Error::RunFailed { status, recovery },
            Fail::Dma(status) => Error::DmaRefused { status, recovery },
            Fail::Refused { attempts, last } => Error::ResultsRefused {
                attempts,
                last,
                recovery,
            },
            Fail::Config { chip, step, detail } => Error::ConfigFailed {
                chip,
                step,
                detail,
                recovery,
            },
        }
    }
}

/// The outcome of a wait on a status register.
enum Waited {
    /// The condition held; the value read.
    Ok(u32),
    /// The timeout passed; the last value read.
    TimedOut(u32),
}

/// A Bioler-3 board behind a [`Device`], with the host's record of what is loaded and
/// which counts are set.
pub struct Board {
    dev: Box<dyn Device>,
    opts: BoardOptions,
    info: BoardInfo,
    irq: InterruptMode,
    irq_mask_set: bool,
    designs: [Option<Design>; NCHIP],
    /// Chips whose design block could not be read as a valid design at the last
    /// [`Board::identify`] (loaded by JTAG or another tool, or a broken design): why.
    unknown: [Option<String>; NCHIP],
    /// j counts as written (0: not set since the last reset).
    nj: [usize; NCHIP],
    /// i counts as written.
    ni: [usize; NCHIP],
    /// i counts of the run in progress or last finished.
    run_ni: [usize; NCHIP],
    /// Timeout of the run in progress (`None`: no run started).
    running: Option<Duration>,
    /// A run finished and its results are on the board.
    results_ready: bool,
    /// The last DMA sequence number used.
    seq: u32,
    /// The result DMA buffer, reused and grown only when needed.
    dma: Option<Box<dyn DmaBuffer>>,
    /// Host copy of the last block.
    block: Vec<u8>,
}

impl fmt::Debug for Board {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Board")
            .field("info", &self.info)
            .field("irq", &self.irq)
            .field("designs", &self.designs)
            .field("nj", &self.nj)
            .field("ni", &self.ni)
            .field("seq", &self.seq)
            .finish_non_exhaustive()
    }
}

/// The pattern written to SCRATCH at open (and then its inverse).
const SCRATCH_PATTERN: u32 = 0x5A5A_C3C3;

impl Board {
    /// Opens the board behind `dev` (9.1): checks ID, VERSION, the chip count in CAPS and
    /// the register path (SCRATCH), reads what each chip has loaded, enables interrupts if
    /// asked and offered, and resets the pipelines and the DMA engine so that no count or
    /// result of an earlier user remains (configuration and j-memory are kept).
    pub fn open(dev: Box<dyn Device>, opts: BoardOptions) -> Result<Board> {
        let mut board = Board {
            dev,
            opts,
            info: BoardInfo {
                version: 0,
                board_id: 0,
                caps: Caps::empty(),
                clock_khz: 0,
            },
            irq: InterruptMode::Polling,
            irq_mask_set: false,
            designs: [None; NCHIP],
            unknown: Default::default(),
            nj: [0; NCHIP],
            ni: [0; NCHIP],
            run_ni: [0; NCHIP],
            running: None,
            results_ready: false,
            seq: 0,
            dma: None,
            block: Vec::new(),
        };
        board.identify_board()?;
        board.identify()?;
        if board.opts.interrupts && board.info.caps.intersects(Caps::MSI | Caps::INTX_MASKABLE) {
            match board.dev.enable_interrupts() {
                Ok(mode) => board.irq = mode,
                Err(e) => {
                    tracing::warn!(error = %e, "interrupts unavailable, polling instead");
                }
            }
        }
        tracing::debug!(mode = ?board.irq, "interrupt mode");
        board
            .reset_bits(ResetBits::PIPE | ResetBits::DMA)
            .map_err(|f| f.into_error(Recovery::Failed))?;
        Ok(board)
    }

    /// Opens the board again on a device that `open` makes, for the same hardware (after an
    /// error that asks for it, [`Recovery::Failed`]), with the same options.
    ///
    /// The device and the result DMA buffer are released FIRST, then `open` is called:
    /// Linux lets a process open a VFIO group once, and a DMA buffer holds the group open
    /// as long as it lives, so opening before releasing would always fail with
    /// [`TransportError::DeviceBusy`] on a real board. If `open` or [`Board::open`] fails, the board
    /// stays released: every later call fails with [`TransportError::BoardClosed`] until a
    /// `reopen_with` succeeds.
    pub fn reopen_with<E: Into<Error>>(
        &mut self,
        open: impl FnOnce() -> std::result::Result<Box<dyn Device>, E>,
    ) -> Result<()> {
        tracing::debug!("releasing the device before opening it again");
        self.release();
        let dev = open().map_err(Into::into)?;
        *self = Board::open(dev, self.opts)?;
        Ok(())
    }

    /// Drops the result buffer, then the device (in that order: the buffer belongs to the
    /// device), and forgets what was loaded; the board answers [`TransportError::BoardClosed`] from
    /// then on.
    fn release(&mut self) {
        self.dma = None;
        self.dev = Box::new(Closed);
        self.forget(ResetBits::BOARD);
        self.irq = InterruptMode::Polling;
    }

    /// 9.1 steps 1 to 4.
    fn identify_board(&mut self) -> Result<()> {
        const DURING: &str = "identifying the board";
        let id = self.dev.read32(BAR0, Reg::ID.offset().into())?;
        if regs::is_vanished(id) {
            return Err(vanished(Reg::ID, DURING));
        }
        if id != regs::ID_MAGIC {
            return Err(Error::WrongIdentity { id });
        }
        let version = self.rd(Reg::VERSION, DURING)?;
        let (major, minor) = ((version >> 16) as u16, version as u16);
        if major != regs::VERSION_MAJOR {
            return Err(Error::UnsupportedVersion { major, minor });
        }
        let board_id = self.rd(Reg::BOARD_ID, DURING)?;
        let caps = Caps::from_bits_retain(self.rd(Reg::CAPS, DURING)?);
        if caps.nchip() as usize != NCHIP {
            return Err(Error::BoardCheck {
                reason: format!(
                    "CAPS reports {} chips, a Bioler-3 has {NCHIP}",
                    caps.nchip()
                ),
            });
        }
        let clock_khz = self.rd(Reg::CLOCK_KHZ, DURING)?;
        for pattern in [SCRATCH_PATTERN, !SCRATCH_PATTERN] {
            self.wr(Reg::SCRATCH, pattern)?;
            // SCRATCH may hold all ones, but neither pattern is all ones: a board that
            // returns them is gone.
            let back = self.dev.read32(BAR0, Reg::SCRATCH.offset().into())?;
            if regs::is_vanished(back) {
                return Err(vanished(Reg::SCRATCH, DURING));
            }
            if back != pattern {
                return Err(Error::BoardCheck {
                    reason: format!(
                        "SCRATCH read back {back:#010x} after {pattern:#010x} was written: \
                         the register path to the board is broken"
                    ),
                });
            }
        }
        self.info = BoardInfo {
            version,
            board_id,
            caps,
            clock_khz,
        };
        tracing::debug!(
            version = format_args!("{major}.{minor}"),
            board_id = format_args!("{board_id:#x}"),
            clock_khz,
            caps = ?caps,
            "board identified"
        );
        Ok(())
    }

    /// Reads what each chip has loaded (9.1 step 5): [`CfgStatus`], and for configured
    /// chips the design block, checked with [`ChipGeometry::new`]. Updates and returns the
    /// board's record.
    ///
    /// A configured chip whose design block is not a valid design (a bitstream loaded by
    /// JTAG or another tool, or a broken one) does not fail the open: it is recorded as
    /// unknown ([`Board::unknown_design`], a warning in the log) and reads as `None` here.
    /// [`Board::write_j`], [`Board::write_i`], the counts and runs refuse such a chip
    /// ([`Error::UnknownDesign`]); [`Board::configure`] and [`Board::reset`] take it.
    pub fn identify(&mut self) -> Result<[Option<Design>; NCHIP]> {
        for chip in 0..NCHIP {
            self.unknown[chip] = None;
            self.designs[chip] = match self.read_design(chip) {
                Ok(d) => d,
                Err(Error::BadDesign { chip, source }) => {
                    tracing::warn!(
                        chip,
                        reason = %source,
                        "chip holds a design the driver cannot use: configure it or reset the board"
                    );
                    self.unknown[chip] = Some(source.to_string());
                    None
                }
                Err(e) => return Err(e),
            };
            tracing::debug!(chip, design = ?self.designs[chip], "chip identified");
        }
        Ok(self.designs)
    }

    /// Why chip `chip` holds a design the driver cannot use, if it does (see
    /// [`Board::identify`]); `None` for a chip that is unconfigured or holds a valid design,
    /// and for a chip number out of range.
    pub fn unknown_design(&self, chip: usize) -> Option<&str> {
        self.unknown.get(chip).and_then(|u| u.as_deref())
    }

    /// The error for a request on `chip` when it has no usable design.
    fn unusable(&self, chip: usize) -> Error {
        match self.unknown_design(chip) {
            Some(reason) => Error::UnknownDesign {
                chip,
                reason: reason.to_string(),
            },
            None => Error::NotConfigured { chip },
        }
    }

    /// The design of `chip`, or `None` when it is not configured.
    fn read_design(&self, chip: usize) -> Result<Option<Design>> {
        const DURING: &str = "reading the loaded designs";
        let status = CfgStatus::from_bits_retain(self.rd(Reg::cfg_status(chip)?, DURING)?);
        if !status.contains(CfgStatus::DONE) {
            return Ok(None);
        }
        self.read_design_block(chip).map(Some)
    }

    /// Reads and checks the design block of a configured chip.
    fn read_design_block(&self, chip: usize) -> Result<Design> {
        const DURING: &str = "reading a design block";
        // Design ids keep bit 31 of each half clear, so all ones means the board is gone.
        let lo = self.rd(Reg::design_id_lo(chip)?, DURING)?;
        let hi = self.rd(Reg::design_id_hi(chip)?, DURING)?;
        let mut g = [0usize; 6];
        let regs_: [fn(usize) -> std::result::Result<Reg, regs::RegError>; 6] = [
            Reg::npipe,
            Reg::nvmp,
            Reg::jmem_depth,
            Reg::jwords,
            Reg::iwords,
            Reg::fwords,
        ];
        for (v, r) in g.iter_mut().zip(regs_) {
            *v = self.rd(r(chip)?, DURING)? as usize;
        }
        let geometry = ChipGeometry::new(g[0], g[1], g[2], g[3], g[4], g[5])
            .map_err(|source| Error::BadDesign { chip, source })?;
        let id = (u64::from(hi) << 32) | u64::from(lo);
        if !regs::is_valid_design_id(id) {
            return Err(Error::BadDesign {
                chip,
                source: regs::RegError::BadDesignId { id },
            });
        }
        Ok(Design { id, geometry })
    }

    /// What the board said about itself at open.
    pub fn info(&self) -> &BoardInfo {
        &self.info
    }

    /// The designs loaded, as last read ([`Board::identify`], [`Board::configure`]).
    pub fn designs(&self) -> &[Option<Design>; NCHIP] {
        &self.designs
    }

    /// How the board signals: MSI, INTx or polling.
    pub fn interrupt_mode(&self) -> InterruptMode {
        self.irq
    }

    /// Clock cycles of the last run ([`Reg::RUN_CYCLES_LO`], [`Reg::RUN_CYCLES_HI`]).
    pub fn last_run_cycles(&self) -> Result<u64> {
        const DURING: &str = "reading the run's cycle count";
        let lo = self.rd(Reg::RUN_CYCLES_LO, DURING)?;
        let hi = self.rd(Reg::RUN_CYCLES_HI, DURING)?;
        Ok((u64::from(hi) << 32) | u64::from(lo))
    }

    /// Resets what `what` names (9.7): writes [`Reg::RESET`], waits for
    /// [`BoardStatus::RESET_BUSY`] to clear and checks ID. After [`ResetBits::BOARD`] every
    /// chip must be configured again; after [`ResetBits::PIPE`] the j and i counts must be
    /// set again.
    pub fn reset(&mut self, what: ResetBits) -> Result<()> {
        self.reset_bits(what).map_err(|f| match f {
            Fail::Dev(e) => e,
            Fail::Stalled { value, .. } => Error::ResetFailed {
                detail: format!("STATUS still reads {value:#010x} (RESET_BUSY)"),
            },
            other => Error::ResetFailed {
                detail: format!("{other:?}"),
            },
        })
    }

    /// Writes RESET, waits, checks ID, and forgets the host state the reset cleared.
    fn reset_bits(&mut self, what: ResetBits) -> std::result::Result<(), Fail> {
        const DURING: &str = "resetting the board";
        tracing::debug!(bits = ?what, "reset");
        self.wr(Reg::RESET, what.bits())?;
        let timeout = self.opts.timeouts.reset;
        match self.wait_bits(
            Reg::STATUS,
            BoardStatus::RESET_BUSY.bits(),
            0,
            timeout,
            "the reset to complete",
            DURING,
        )? {
            Waited::Ok(_) => {}
            Waited::TimedOut(value) => {
                return Err(Fail::Stalled {
                    what: "the reset to complete",
                    timeout,
                    register: Reg::STATUS,
                    value,
                });
            }
        }
        let id = self.rd(Reg::ID, DURING)?;
        if id != regs::ID_MAGIC {
            return Err(Fail::Dev(Error::ResetFailed {
                detail: format!("ID reads {id:#010x} after the reset"),
            }));
        }
        self.forget(what);
        Ok(())
    }

    /// Drops the host's record of what a reset cleared on the board.
    fn forget(&mut self, what: ResetBits) {
        if what.intersects(ResetBits::PIPE | ResetBits::BOARD) {
            self.nj = [0; NCHIP];
            self.ni = [0; NCHIP];
            self.run_ni = [0; NCHIP];
            self.running = None;
            self.results_ready = false;
        }
        if what.contains(ResetBits::BOARD) {
            self.designs = [None; NCHIP];
            self.unknown = Default::default();
            self.irq_mask_set = false;
        }
    }

    /// Error recovery (9.8): notes the status registers, then the reset `scope` names
    /// (`RESET = DMA` after a DMA failure, which keeps the run's results; `PIPE | DMA`;
    /// or `BOARD` straight away), the next wider one if that fails, a bus reset if
    /// `BOARD` fails. A vanished board is reported as such and not touched further.
    fn recover(&mut self, scope: Scope, cause: &Fail) -> std::result::Result<Recovery, Error> {
        const DURING: &str = "noting the status after a failure";
        // The snapshot is for the log only: a read that fails (other than a vanished
        // board) must not replace the real cause, nor stop the reset.
        let mut snapshot = [0u32; 3];
        for (v, reg) in snapshot
            .iter_mut()
            .zip([Reg::STATUS, Reg::PIPE_STATUS, Reg::DMA_STATUS])
        {
            *v = match self.rd(reg, DURING) {
                Ok(x) => x,
                Err(e @ Error::Transport(TransportError::BoardVanished { .. })) => return Err(e),
                Err(e) => {
                    tracing::warn!(register = %reg, error = %e, "status unreadable after a failure");
                    u32::MAX
                }
            };
        }
        tracing::warn!(
            cause = ?cause,
            status = format_args!("{:#x}", snapshot[0]),
            pipe_status = format_args!("{:#x}", snapshot[1]),
            dma_status = format_args!("{:#x}", snapshot[2]),
            ?scope,
            "protocol failure, resetting the board"
        );
        if scope == Scope::Dma {
            match self.reset_bits(ResetBits::DMA) {
                Ok(()) => return Ok(Recovery::Dma),
                Err(Fail::Dev(e @ Error::Transport(TransportError::BoardVanished { .. }))) => {
                    return Err(e);
                }
                Err(f) => {
                    tracing::warn!(failure = ?f, "DMA reset failed, resetting the pipelines")
                }
            }
        }
        if scope != Scope::Board {
            match self.reset_bits(ResetBits::PIPE | ResetBits::DMA) {
                Ok(()) => return Ok(Recovery::Pipelines),
                Err(Fail::Dev(e @ Error::Transport(TransportError::BoardVanished { .. }))) => {
                    return Err(e);
                }
                Err(f) => {
                    tracing::warn!(failure = ?f, "pipeline reset failed, resetting the board")
                }
            }
        }
        match self.reset_bits(ResetBits::BOARD) {
            Ok(()) => return Ok(Recovery::Board),
            Err(Fail::Dev(e @ Error::Transport(TransportError::BoardVanished { .. }))) => {
                return Err(e);
            }
            Err(f) => tracing::warn!(failure = ?f, "board reset failed, trying a bus reset"),
        }
        self.forget(ResetBits::BOARD);
        match self.dev.reset() {
            Ok(crate::bus::ResetOutcome::Done) => match self.rd(Reg::ID, DURING) {
                Ok(regs::ID_MAGIC) => Ok(Recovery::Board),
                Ok(id) => {
                    tracing::warn!(id = format_args!("{id:#x}"), "wrong ID after a bus reset");
                    Ok(Recovery::Failed)
                }
                Err(e @ Error::Transport(TransportError::BoardVanished { .. })) => Err(e),
                Err(e) => {
                    tracing::warn!(error = %e, "ID unreadable after a bus reset");
                    Ok(Recovery::Failed)
                }
            },
            Ok(crate::bus::ResetOutcome::Unsupported) => Ok(Recovery::Failed),
            Err(e) => {
                tracing::warn!(error = %e, "bus reset failed");
                Ok(Recovery::Failed)
            }
        }
    }

    /// Recovers from a device error while writing `what` into `memory` (PIO), and returns
    /// [`Error::WriteFailed`]: the memory is partly rewritten whatever the reset kept.
    pub(crate) fn fail_write(
        &mut self,
        what: &'static str,
        memory: &'static str,
        e: Error,
    ) -> Error {
        if let e @ Error::Transport(TransportError::BoardVanished { .. }) = e {
            return e;
        }
        let fail = Fail::Dev(e);
        match self.recover(Scope::Pipelines, &fail) {
            Ok(recovery) => match fail {
                Fail::Dev(source) => Error::WriteFailed {
                    what,
                    memory,
                    recovery,
                    source: Box::new(source),
                },
                other => other.into_error(recovery),
            },
            Err(vanished) => vanished,
        }
    }

    /// Recovers from `fail` with a reset of `scope` (at least) and turns it into the error
    /// to return.
    fn fail(&mut self, scope: Scope, fail: Fail) -> Error {
        if let Fail::Dev(e @ Error::Transport(TransportError::BoardVanished { .. })) = fail {
            return e;
        }
        match self.recover(scope, &fail) {
            Ok(recovery) => fail.into_error(recovery),
            Err(vanished) => vanished,
        }
    }

    /// Reads a BAR0 register; all ones from a register that never reads all ones on a live
    /// board ([`Reg::reads_vanished`]) means the board is gone.
    fn rd(&self, reg: Reg, during: &'static str) -> Result<u32> {
        let v = self.dev.read32(BAR0, reg.offset().into())?;
        if reg.reads_vanished(v) {
            return Err(vanished(reg, during));
        }
        Ok(v)
    }

    /// Writes a BAR0 register.
    fn wr(&self, reg: Reg, value: u32) -> Result<()> {
        Ok(self.dev.write32(BAR0, reg.offset().into(), value)?)
    }

    /// Polls `reg` until `value & mask == expected`, checking EVERY read for a vanished
    /// board ([`Reg::reads_vanished`]): a board that drops off the bus is reported at the
    /// first all-ones read, not after the timeout, and also when all ones happen to match.
    /// The pause between reads starts at 1 µs and doubles up to 1 ms, as in
    /// [`crate::bus::poll32`].
    /// The last read is at or after the deadline, so a timed-out value is current.
    fn wait_bits(
        &self,
        reg: Reg,
        mask: u32,
        expected: u32,
        timeout: Duration,
        what: &'static str,
        during: &'static str,
    ) -> Result<Waited> {
        const MAX_PAUSE: Duration = Duration::from_millis(1);
        let start = Instant::now();
        let mut pause = Duration::from_micros(1);
        loop {
            let v = self.rd(reg, during)?;
            if v & mask == expected {
                return Ok(Waited::Ok(v));
            }
            if start.elapsed() >= timeout {
                tracing::debug!(register = %reg, value = v, what, ?timeout, "wait timed out");
                return Ok(Waited::TimedOut(v));
            }
            std::thread::sleep(pause);
            pause = (pause * 2).min(MAX_PAUSE);
        }
    }

    /// Enables the interrupt sources the protocols wait for, once after each board reset.
    fn ensure_irq_mask(&mut self) -> Result<()> {
        if self.irq == InterruptMode::Polling || self.irq_mask_set {
            return Ok(());
        }
        self.wr(Reg::INT_STATUS, Irq::all().bits())?;
        self.wr(
            Reg::INT_MASK,
            (Irq::RUN_DONE | Irq::DMA_DONE | Irq::ERROR).bits(),
        )?;
        self.irq_mask_set = true;
        Ok(())
    }

    /// Waits until `busy` clears in `reg`: on the interrupt eventfd where enabled
    /// (clearing [`Reg::INT_STATUS`] after each interrupt), by polling otherwise.
    fn wait_idle(
        &mut self,
        reg: Reg,
        busy: u32,
        timeout: Duration,
        what: &'static str,
    ) -> Result<Waited> {
        const DURING: &str = "waiting for the board";
        if self.irq == InterruptMode::Polling {
            return self.wait_bits(reg, busy, 0, timeout, what, DURING);
        }
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.dev.wait_interrupt(left) {
                Ok(WaitOutcome::Interrupt { count }) => {
                    // Acknowledge (W1C), then unmask INTx: in the other order the
                    // still-asserted line signals again at once.
                    let pending = self.rd(Reg::INT_STATUS, DURING)?;
                    if pending != 0 {
                        self.wr(Reg::INT_STATUS, pending)?;
                    }
                    self.dev.unmask_interrupt()?;
                    let v = self.rd(reg, DURING)?;
                    tracing::debug!(count, pending, value = v, "interrupt");
                    if v & busy == 0 {
                        return Ok(Waited::Ok(v));
                    }
                }
                Ok(WaitOutcome::TimedOut) => {
                    let v = self.rd(reg, DURING)?;
                    if v & busy == 0 {
                        tracing::warn!(register = %reg, "done without an interrupt");
                        return Ok(Waited::Ok(v));
                    }
                    return Ok(Waited::TimedOut(v));
                }
                Err(TransportError::InterruptsUnavailable { .. }) => {
                    tracing::warn!("interrupts went away, polling instead");
                    self.irq = InterruptMode::Polling;
                    let left = deadline.saturating_duration_since(Instant::now());
                    return self.wait_bits(reg, busy, 0, left, what, DURING);
                }
                Err(e) => return Err(e.into()),
            }
        }
    }
}

/// The device of a board whose device was released ([`Board::reopen_with`]): every access
/// fails with [`TransportError::BoardClosed`].
struct Closed;

impl Device for Closed {
    fn bar_size(&self, _: Bar) -> Option<u64> {
        None
    }
    fn read32(&self, _: Bar, _: u64) -> crate::error::TransportResult<u32> {
        Err(TransportError::BoardClosed)
    }
    fn write32(&self, _: Bar, _: u64, _: u32) -> crate::error::TransportResult<()> {
        Err(TransportError::BoardClosed)
    }
    fn read64(&self, _: Bar, _: u64) -> crate::error::TransportResult<u64> {
        Err(TransportError::BoardClosed)
    }
    fn write64(&self, _: Bar, _: u64, _: u64) -> crate::error::TransportResult<()> {
        Err(TransportError::BoardClosed)
    }
    fn write_burst(&self, _: Bar, _: u64, _: &[u32]) -> crate::error::TransportResult<()> {
        Err(TransportError::BoardClosed)
    }
    fn write_fifo(&self, _: Bar, _: u64, _: &[u32]) -> crate::error::TransportResult<()> {
        Err(TransportError::BoardClosed)
    }
    fn alloc_dma(&self, _: usize) -> crate::error::TransportResult<Box<dyn DmaBuffer>> {
        Err(TransportError::BoardClosed)
    }
    fn enable_interrupts(&self) -> crate::error::TransportResult<InterruptMode> {
        Err(TransportError::BoardClosed)
    }
    fn wait_interrupt(&self, _: Duration) -> crate::error::TransportResult<WaitOutcome> {
        Err(TransportError::BoardClosed)
    }
    fn reset(&self) -> crate::error::TransportResult<crate::bus::ResetOutcome> {
        Err(TransportError::BoardClosed)
    }
}

/// The error of a register that read all ones.
fn vanished(reg: Reg, during: &'static str) -> Error {
    TransportError::BoardVanished {
        register: reg.to_string(),
        sign: crate::error::VANISHED_ALL_ONES,
        during,
    }
    .into()
}

/// The chips selected by a chip mask, refusing an empty mask or bits past chip 3.
fn chips_of(mask: u32) -> Result<impl Iterator<Item = usize>> {
    if mask == 0 || mask >> NCHIP != 0 {
        return Err(Error::BadRequest {
            reason: format!("chip mask {mask:#x} must select some of chips 0..{NCHIP} (bits 3:0)"),
        });
    }
    Ok((0..NCHIP).filter(move |c| mask & (1 << c) != 0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn status_text_names_bits() {
        assert_eq!(pipe_status_text(0), "no bit set");
        let t = pipe_status_text((regs::PipeStatus::DONE | regs::PipeStatus::ERR_CHIP2).bits());
        assert_eq!(t, "DONE | ERR_CHIP2");
    }

    #[test]
    fn chip_masks() {
        assert!(chips_of(0).is_err());
        assert!(chips_of(0x10).is_err());
        assert_eq!(
            chips_of(0b1010).map(|c| c.collect::<Vec<_>>()).ok(),
            Some(vec![1, 3])
        );
    }

    #[test]
    fn recovery_messages_say_what_to_do() {
        assert!(Recovery::Board.to_string().contains("configure it again"));
        assert!(Recovery::Pipelines.to_string().contains("run again"));
        let e = Fail::Config {
            chip: 2,
            step: ConfigStep::WaitInit,
            detail: "INIT not set".into(),
        }
        .into_error(Recovery::Board);
        assert_eq!(
            e.to_string(),
            "configuring chip 2 failed at step `wait for INIT`: INIT not set; the board was \
             reset: configure it again"
        );
    }
}
