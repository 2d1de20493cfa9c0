//! The mock board's BAR0: register reads and writes, interrupts, resets and the
//! configuration ports.

use super::*;

impl State {
    pub(super) fn vanished(&self) -> bool {
        self.faults.is_persistent(Fault::Vanish)
    }

    /// Charges one PIO call of `bytes` bytes by stores of `access` bytes.
    pub(super) fn charge_pio(&mut self, bytes: usize, access: usize) {
        self.now += self.cfg.timing.pio_seconds_at(bytes, access);
        self.pio_bytes += bytes as u64;
        self.pio_transfers += 1;
    }

    pub(super) fn read(&mut self, bar: Bar, offset: u64) -> u32 {
        if self.faults.fire(Fault::Vanish) {
            return u32::MAX;
        }
        if bar.0 == 0 {
            // BAR0 is 4 KiB: the offset fits 32 bits.
            self.read_reg(offset as u32)
        } else {
            self.read_window(offset)
        }
    }

    pub(super) fn write(&mut self, bar: Bar, offset: u64, value: u32) {
        if !self.for_next_run(bar, offset) {
            self.settle();
        }
        if bar.0 == 0 {
            self.write_reg(offset as u32, value);
        } else {
            self.write_window(offset, value);
        }
    }

    /// Whether a write to `offset` of `bar` is one a run does not see, so that a
    /// deferred run need not be computed first: the i-registers and the NI registers
    /// (the run latched them at `RUN`).
    fn for_next_run(&self, bar: Bar, offset: u64) -> bool {
        if bar.0 == 0 {
            u32::try_from(offset)
                .ok()
                .and_then(Reg::decode)
                .and_then(|r| r.chip_reg())
                .is_some_and(|(kind, _)| kind == ChipReg::Ni)
        } else {
            matches!(regs::decode_bar1(offset), Some(Bar1Target::Ireg { .. }))
        }
    }

    // ---- BAR0 ----

    pub(super) fn read_reg(&mut self, offset: u32) -> u32 {
        let Some(reg) = Reg::decode(offset) else {
            return 0;
        };
        if reg.access() == Some(Access::WriteOnly) {
            return 0;
        }
        if let Some((kind, c)) = reg.chip_reg() {
            return self.read_chip_reg(kind, c);
        }
        match reg {
            Reg::ID => ID_MAGIC,
            Reg::VERSION => regs::VERSION,
            Reg::BOARD_ID => self.cfg.board_id & 0x00FF_FFFF,
            Reg::SCRATCH => self.scratch,
            Reg::CAPS => {
                let irq = match self.cfg.interrupts {
                    InterruptMode::Msi => Caps::MSI | Caps::INTX_MASKABLE,
                    InterruptMode::Intx => Caps::INTX_MASKABLE,
                    InterruptMode::Polling => Caps::empty(),
                };
                irq.bits() | NCHIP as u32
            }
            Reg::CLOCK_KHZ => self.cfg.timing.clock_khz(),
            Reg::STATUS => {
                self.tick_run();
                self.tick_dma();
                self.observe_run();
                self.board_status().bits()
            }
            Reg::INT_STATUS => self.int_status.bits(),
            Reg::INT_MASK => self.int_mask.bits(),
            Reg::PIPE_STATUS => {
                self.tick_run();
                self.observe_run();
                self.pipe_status.bits()
            }
            Reg::JMEM_CHIPMASK => self.jmem_chipmask,
            Reg::RUN_CYCLES_LO => self.run_cycles as u32,
            Reg::RUN_CYCLES_HI => (self.run_cycles >> 32) as u32,
            Reg::DMA_ADDR_LO => self.dma_addr_lo,
            Reg::DMA_ADDR_HI => self.dma_addr_hi,
            Reg::DMA_LEN => self.dma_len,
            Reg::DMA_SEQ => self.dma_seq,
            Reg::DMA_STATUS => {
                self.tick_dma();
                self.dma_status.bits()
            }
            Reg::DMA_BYTES => self.dma_bytes,
            _ => 0,
        }
    }

    pub(super) fn read_chip_reg(&self, kind: ChipReg, c: usize) -> u32 {
        let chip = &self.chips[c];
        match kind {
            ChipReg::CfgStatus => return chip.cfg_status().bits(),
            ChipReg::CfgCount => return chip.count,
            ChipReg::Nj => return chip.nj,
            ChipReg::Ni => return chip.ni,
            _ => {}
        }
        let Some(id) = chip.identity.filter(|_| chip.done) else {
            return 0;
        };
        let g = id.geometry;
        // Geometry fields are at most 16384 (checked by ChipGeometry): they fit 32 bits.
        match kind {
            ChipReg::DesignIdLo => id.design_id as u32,
            ChipReg::DesignIdHi => (id.design_id >> 32) as u32,
            ChipReg::Npipe => g.npipe() as u32,
            ChipReg::Nvmp => g.nvmp() as u32,
            ChipReg::JmemDepth => g.jmem_depth() as u32,
            ChipReg::Jwords => g.jwords() as u32,
            ChipReg::Iwords => g.iwords() as u32,
            ChipReg::Fwords => g.fwords() as u32,
            ChipReg::CfgCtrl
            | ChipReg::CfgData
            | ChipReg::CfgStatus
            | ChipReg::CfgCount
            | ChipReg::Nj
            | ChipReg::Ni => 0,
        }
    }

    pub(super) fn board_status(&self) -> BoardStatus {
        let mut s = BoardStatus::empty();
        s.set(BoardStatus::CONFIGURED, self.chips.iter().all(|c| c.done));
        s.set(
            BoardStatus::RUN_BUSY,
            self.pipe_status.contains(PipeStatus::BUSY),
        );
        s.set(
            BoardStatus::DMA_BUSY,
            self.dma_status.contains(DmaStatus::BUSY),
        );
        let error = self.pipe_status.intersects(PipeStatus::ERRORS)
            || self.dma_status.intersects(DmaStatus::ERRORS)
            || self.chips.iter().any(|c| c.crc_error);
        s.set(BoardStatus::ERROR, error);
        s
    }

    pub(super) fn write_reg(&mut self, offset: u32, value: u32) {
        let Some(reg) = Reg::decode(offset) else {
            tracing::trace!(
                offset,
                value,
                "mock board: write to an undefined offset ignored"
            );
            return;
        };
        if reg.access() == Some(Access::ReadOnly) {
            tracing::trace!(%reg, value, "mock board: write to a read-only register ignored");
            return;
        }
        if let Some((kind, c)) = reg.chip_reg() {
            self.write_chip_reg(kind, c, value);
            return;
        }
        match reg {
            Reg::SCRATCH => self.scratch = value,
            Reg::RESET => self.reset_bits(ResetBits::from_bits_truncate(value)),
            Reg::INT_STATUS => self.int_status &= !Irq::from_bits_truncate(value),
            Reg::INT_MASK => {
                let mask = Irq::from_bits_truncate(value);
                let newly = mask & !self.int_mask;
                self.int_mask = mask;
                if newly.intersects(self.int_status) {
                    self.msi_pending += 1;
                }
                self.intx_update();
            }
            Reg::CFG_DATA_ALL => {
                for c in 0..NCHIP {
                    if self.chips[c].takes_data() {
                        self.feed_config(c, value);
                    }
                }
            }
            Reg::PIPE_CTRL => {
                let ctrl = PipeCtrl::from_bits_truncate(value);
                if ctrl.contains(PipeCtrl::ABORT) {
                    self.abort_run();
                } else if ctrl.contains(PipeCtrl::RUN) {
                    self.start_run();
                }
            }
            Reg::JMEM_CHIPMASK => {
                self.jmem_chipmask = value & 0xF;
                self.pipe_status.remove(PipeStatus::ERR_JMEM);
            }
            Reg::NJ_ALL => self.chips.iter_mut().for_each(|c| c.nj = value),
            Reg::DMA_ADDR_LO => self.dma_addr_lo = value,
            Reg::DMA_ADDR_HI => self.dma_addr_hi = value,
            Reg::DMA_LEN => self.dma_len = value,
            Reg::DMA_SEQ => self.dma_seq = value,
            Reg::DMA_CTRL => {
                let ctrl = DmaCtrl::from_bits_truncate(value);
                if ctrl.contains(DmaCtrl::ABORT) {
                    self.abort_dma();
                } else if ctrl.contains(DmaCtrl::START) {
                    self.start_dma();
                }
            }
            _ => {}
        }
    }

    pub(super) fn write_chip_reg(&mut self, kind: ChipReg, c: usize, value: u32) {
        match kind {
            ChipReg::CfgCtrl if CfgCtrl::from_bits_truncate(value).contains(CfgCtrl::PROG) => {
                self.prog(c)
            }
            ChipReg::CfgData if self.chips[c].takes_data() => self.feed_config(c, value),
            ChipReg::Nj => self.chips[c].nj = value,
            ChipReg::Ni => self.chips[c].ni = value,
            _ => {}
        }
    }

    // ---- interrupts ----

    pub(super) fn raise(&mut self, irq: Irq) {
        let rising = irq & !self.int_status;
        self.int_status |= irq;
        if rising.intersects(self.int_mask) {
            self.msi_pending += 1;
        }
        self.intx_update();
    }

    /// Whether the INTx line is asserted: an enabled interrupt is pending.
    pub(super) fn intx_line(&self) -> bool {
        self.int_status.intersects(self.int_mask)
    }

    /// An asserted, unmasked INTx line signals the host, which masks it.
    pub(super) fn intx_update(&mut self) {
        if self.irq_mode == Some(InterruptMode::Intx) && !self.intx_masked && self.intx_line() {
            self.intx_signals += 1;
            self.intx_masked = true;
        }
    }

    // ---- resets ----

    pub(super) fn reset_bits(&mut self, bits: ResetBits) {
        if bits.contains(ResetBits::BOARD) {
            self.board_reset();
            return;
        }
        if bits.contains(ResetBits::PIPE) {
            self.pipe_reset();
        }
        if bits.contains(ResetBits::DMA) {
            self.dma_reset();
        }
    }

    pub(super) fn pipe_reset(&mut self) {
        self.drop_spec();
        self.run = None;
        self.deferred = None;
        self.spec_valid = false;
        self.pipe_status = PipeStatus::empty();
        self.run_chip_faults = 0;
        self.run_cycles = 0;
        for chip in &mut self.chips {
            chip.nj = 0;
            chip.ni = 0;
            chip.run_ni = 0;
        }
    }

    pub(super) fn dma_reset(&mut self) {
        self.dma = None;
        self.dma_status = DmaStatus::empty();
        self.dma_addr_lo = 0;
        self.dma_addr_hi = 0;
        self.dma_len = 0;
        self.dma_seq = 0;
        self.dma_bytes = 0;
    }

    pub(super) fn board_reset(&mut self) {
        tracing::debug!("mock board: board reset");
        self.pipe_reset();
        self.dma_reset();
        self.scratch = 0;
        self.int_status = Irq::empty();
        self.int_mask = Irq::empty();
        self.msi_pending = 0;
        self.jmem_chipmask = 0xF;
        for c in 0..NCHIP {
            let jgen = self.fresh_jgen();
            self.chips[c].unconfigure(jgen);
        }
    }

    // ---- configuration ----

    /// A j generation no chip has had.
    pub(super) fn fresh_jgen(&mut self) -> u64 {
        let g = self.jgen_next;
        self.jgen_next = self.jgen_next.wrapping_add(1);
        g
    }

    pub(super) fn prog(&mut self, c: usize) {
        let was_active = self.chips[c].run_ni > 0;
        let jgen = self.fresh_jgen();
        let chip = &mut self.chips[c];
        chip.unconfigure(jgen);
        chip.init = true;
        if was_active {
            if self.run.is_some() {
                self.run_chip_faults |= 1 << c;
            } else {
                // The chip's part of the last run's results is gone.
                self.pipe_status.remove(PipeStatus::DONE);
            }
        }
    }

    pub(super) fn feed_config(&mut self, c: usize, word: u32) {
        let chip = &mut self.chips[c];
        // Saturates with bit 31 clear: CFG_COUNT never reads all ones.
        chip.count = chip.count.saturating_add(4).min(CFG_COUNT_MAX);
        match chip.loader.feed(word) {
            Step::More => {}
            Step::Broken(why) => self.config_failed(c, why.to_string()),
            Step::Complete { crc } => {
                let computed = regs::crc32c(&self.chips[c].loader.payload);
                if computed != crc {
                    let why =
                        format!("payload CRC-32C is {computed:#010x}, the frame says {crc:#010x}");
                    self.config_failed(c, why);
                } else if self.faults.fire(Fault::ConfigCrcError { chip: c }) {
                    self.config_failed(c, "injected configuration CRC error".to_string());
                } else {
                    // The chip's engine may be lent to a run in the background.
                    self.park_spec();
                    let chip = &mut self.chips[c];
                    match chip.engine.load(&chip.loader.payload) {
                        Ok(id) if !regs::is_valid_design_id(id.design_id) => {
                            let why = format!(
                                "the engine reports design id {:#018x}: ids must be non-zero \
                                 with bits 31 and 63 clear (DESIGN_ID_MASK), so that a \
                                 design id half never reads all ones",
                                id.design_id
                            );
                            self.config_failed(c, why);
                        }
                        Ok(id) => {
                            chip.done = true;
                            chip.identity = Some(id);
                            tracing::debug!(
                                chip = c,
                                design_id = id.design_id,
                                "mock chip configured"
                            );
                            self.raise(Irq::CFG_DONE);
                        }
                        Err(e) => self.config_failed(c, e.to_string()),
                    }
                }
            }
        }
    }

    pub(super) fn config_failed(&mut self, c: usize, why: String) {
        tracing::warn!(chip = c, reason = %why, "mock chip: configuration failed (CRC_ERROR)");
        let chip = &mut self.chips[c];
        chip.crc_error = true;
        chip.init = false;
        chip.load_error = Some(why);
        self.raise(Irq::CFG_ERROR);
    }
}
