//! Fault injection: the board misbehaving on purpose, for the reliability tests.
//!
//! A fault is armed with [`crate::MockBoard::inject`] as [`Persistence::Once`] (it fires
//! at the next occasion and is then disarmed) or [`Persistence::Always`] (it fires at every
//! occasion until [`crate::MockBoard::clear_faults`]). Resets do not disarm faults: they
//! belong to the test harness, not to the board. The symptom of each is listed on
//! [`Fault`].

/// What goes wrong, and what the host sees.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Fault {
    /// The next DMA ends in a bus abort: `DMA_STATUS.ERR_BUS` (and `INT_STATUS.ERROR`),
    /// `DONE` clear, nothing written to host memory.
    DmaError,
    /// The next DMA block is corrupted after its CRC was computed (one payload word has a
    /// bit flipped): `DMA_STATUS.DONE` as usual, but the block fails its CRC-32C
    /// (`DmaBlockError::Checksum`).
    TornBlock,
    /// The next DMA block carries the sequence number of the previous block (the number
    /// before `DMA_SEQ` if there was none): an intact block that
    /// `parse_dma_block` calls stale.
    StaleBlock,
    /// The next run never finishes: `PIPE_STATUS.BUSY` stays set until `PIPE_CTRL.ABORT` or
    /// a pipeline or board reset; no `RUN_DONE` interrupt.
    StuckRunBusy,
    /// The next DMA never finishes: `DMA_STATUS.BUSY` stays set until `DMA_CTRL.ABORT` or a
    /// DMA or board reset; nothing is written.
    StuckDmaBusy,
    /// The next configuration of chip `chip` ends in `CFG_STATUS.CRC_ERROR` (INIT drops,
    /// DONE stays clear, `INT_STATUS.CFG_ERROR`) even though its payload is good.
    ConfigCrcError {
        /// The chip, 0 to 3.
        chip: usize,
    },
    /// The next run of chip `chip` (if it takes part) computes a wrong result: bit 20 of
    /// its first result word is flipped after the engine computed it, so the DMA block is
    /// intact and only a comparison with the emulator sees it (`progrape-ctl selftest`).
    WrongResult {
        /// The chip, 0 to 3.
        chip: usize,
    },
    /// The board is gone: every register and window read returns `0xFFFF_FFFF`, writes are
    /// ignored, waits time out, a bus reset fails with `ENODEV`. As [`Persistence::Once`]:
    /// only the next read returns all ones (a link glitch), the board is otherwise intact.
    Vanish,
}

/// How long an injected fault stays armed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Persistence {
    /// Fires once, at the next occasion.
    Once,
    /// Fires at every occasion until cleared.
    Always,
}

/// The armed faults of one board.
#[derive(Debug, Default)]
pub(crate) struct Faults {
    armed: Vec<(Fault, Persistence)>,
}

impl Faults {
    pub(crate) fn arm(&mut self, fault: Fault, persistence: Persistence) {
        // A fault armed again replaces its earlier persistence.
        self.armed.retain(|(f, _)| *f != fault);
        self.armed.push((fault, persistence));
    }

    pub(crate) fn clear(&mut self) {
        self.armed.clear();
    }

    /// Is `fault` armed persistently?
    pub(crate) fn is_persistent(&self, fault: Fault) -> bool {
        self.armed
            .iter()
            .any(|(f, p)| *f == fault && *p == Persistence::Always)
    }

    /// Fires `fault` if armed: true if it fires; a one-shot fault is disarmed.
    pub(crate) fn fire(&mut self, fault: Fault) -> bool {
        let Some(k) = self.armed.iter().position(|(f, _)| *f == fault) else {
            return false;
        };
        if self.armed[k].1 == Persistence::Once {
            self.armed.swap_remove(k);
        }
        true
    }

    /// The armed faults.
    pub(crate) fn list(&self) -> &[(Fault, Persistence)] {
        &self.armed
    }
}
