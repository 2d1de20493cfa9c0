//! The mock board's runs and DMA transfers: start, simulated progress, completion and
//! abort.

use super::*;

impl State {
    /// The host waits for the last run (a status read, an interrupt wait, a DMA start or
    /// the next run): the modelled clock reaches the run's end if it was not there yet.
    pub(super) fn observe_run(&mut self) {
        self.now = self.now.max(self.run_done_at);
    }

    pub(super) fn start_run(&mut self) {
        if self.run.is_some() {
            tracing::warn!("mock board: PIPE_CTRL.RUN while a run is busy; ignored");
            return;
        }
        // The pipelines start when the last run has finished.
        self.observe_run();
        // ERR_JMEM survives the run's clearing and refuses it: the j-memory is not what the
        // host wrote.
        self.pipe_status &= PipeStatus::ERR_JMEM;
        self.run_chip_faults = 0;
        let mut err = self.pipe_status;
        let mut active = false;
        for chip in &self.chips {
            let ni = chip.ni as usize;
            if ni == 0 {
                continue;
            }
            active = true;
            match chip.identity.filter(|_| chip.done) {
                None => err |= PipeStatus::ERR_NOT_CONFIGURED,
                Some(id) => {
                    if ni > id.geometry.slots() {
                        err |= PipeStatus::ERR_NI;
                    }
                    let nj = chip.nj as usize;
                    if nj == 0 || nj > id.geometry.jmem_depth() {
                        err |= PipeStatus::ERR_NJ;
                    }
                }
            }
        }
        if !active {
            err |= PipeStatus::ERR_NI;
        }
        for chip in &mut self.chips {
            chip.run_ni = 0;
        }
        if !err.is_empty() {
            tracing::warn!(status = ?err, "mock board: run refused");
            self.pipe_status = err;
            self.raise(Irq::ERROR);
            return;
        }
        let mut cycles = 0u64;
        let mut active: Vec<(usize, &mut Chip)> = Vec::new();
        for (c, chip) in self.chips.iter_mut().enumerate() {
            let ni = chip.ni as usize;
            let Some(id) = chip.identity.filter(|_| ni > 0) else {
                continue;
            };
            let g = id.geometry;
            cycles = cycles.max(run_cycles(
                u64::from(chip.nj),
                g.nvmp() as u64,
                u64::from(id.latency_cycles),
            ));
            chip.run_ni = ni;
            active.push((c, chip));
        }
        // The chips compute side by side, as on the board: one thread per active chip
        // (each engine's results depend on its own chip only, so the order is free).
        let failed: Vec<(usize, String)> = if active.len() <= 1 || !self.cfg.parallel_chips {
            active
                .into_iter()
                .filter_map(|(c, chip)| chip.compute().err().map(|e| (c, e.to_string())))
                .collect()
        } else {
            std::thread::scope(|s| {
                let handles: Vec<_> = active
                    .into_iter()
                    .map(|(c, chip)| (c, s.spawn(move || chip.compute())))
                    .collect();
                handles
                    .into_iter()
                    .filter_map(|(c, h)| match h.join() {
                        Ok(Ok(())) => None,
                        Ok(Err(e)) => Some((c, e.to_string())),
                        Err(_) => Some((c, "the engine panicked".to_string())),
                    })
                    .collect()
            })
        };
        for (c, e) in failed {
            tracing::warn!(chip = c, error = %e, "mock chip: run failed");
            self.run_chip_faults |= 1 << c;
        }
        for c in 0..NCHIP {
            if self.chips[c].run_ni > 0 && self.faults.fire(Fault::WrongResult { chip: c }) {
                self.chips[c].results[0] ^= 1 << 20;
            }
        }
        let stuck = self.faults.fire(Fault::StuckRunBusy);
        self.pipe_status = PipeStatus::BUSY;
        self.run_pending_cycles = cycles;
        self.run = Some(InFlight {
            done_at: self.now + self.cfg.timing.run_seconds(cycles),
            polls_left: self.cfg.busy_polls,
            stuck,
        });
        self.runs += 1;
        if self.cfg.busy_polls == 0 && !stuck {
            self.complete_run();
        }
    }

    pub(super) fn tick_run(&mut self) {
        if let Some(r) = self.run.as_mut() {
            if r.stuck {
                return;
            }
            if r.polls_left == 0 {
                self.complete_run();
            } else {
                r.polls_left -= 1;
            }
        }
    }

    pub(super) fn complete_run(&mut self) {
        let Some(r) = self.run.take() else {
            return;
        };
        // The clock moves to the end when the host waits for it (observe_run).
        self.run_done_at = r.done_at;
        self.pipe_status.remove(PipeStatus::BUSY);
        self.run_cycles = self.run_pending_cycles.min(RUN_CYCLES_MAX);
        if self.run_chip_faults != 0 {
            for c in 0..NCHIP {
                if self.run_chip_faults & (1 << c) != 0 {
                    if let Some(bit) = PipeStatus::err_chip(c) {
                        self.pipe_status |= bit;
                    }
                }
            }
            self.raise(Irq::ERROR);
        } else {
            self.pipe_status |= PipeStatus::DONE;
            self.raise(Irq::RUN_DONE);
        }
    }

    pub(super) fn abort_run(&mut self) {
        if self.run.take().is_some() {
            tracing::debug!("mock board: run aborted");
            self.pipe_status.remove(PipeStatus::BUSY | PipeStatus::DONE);
            for chip in &mut self.chips {
                chip.run_ni = 0;
            }
        }
    }

    /// Finishes whatever is in flight and not stuck (a wait for an interrupt).
    pub(super) fn finish_in_flight(&mut self) {
        if self.run.is_some_and(|r| !r.stuck) {
            self.complete_run();
        }
        if self.dma.is_some_and(|d| !d.stuck) {
            self.complete_dma();
        }
    }

    // ---- DMA ----

    pub(super) fn start_dma(&mut self) {
        if self.dma.is_some() {
            tracing::warn!("mock board: DMA_CTRL.START while a DMA is busy; ignored");
            return;
        }
        self.observe_run();
        self.dma_status = DmaStatus::empty();
        self.dma_bytes = 0;
        let mut err = DmaStatus::empty();
        let addr = u64::from(self.dma_addr_lo);
        let len = self.dma_len;
        if self.dma_addr_hi != 0 || addr + u64::from(len) > DMA_MASK + 1 {
            err |= DmaStatus::ERR_ADDR;
        }
        if addr % DMA_ADDR_ALIGN != 0 {
            err |= DmaStatus::ERR_ALIGN;
        }
        if len == 0 || len % DMA_LEN_ALIGN != 0 || len > DMA_MAX_LEN {
            err |= DmaStatus::ERR_LEN;
        }
        if err.is_empty() && !self.pipe_status.contains(PipeStatus::DONE) {
            err |= DmaStatus::ERR_NO_RESULTS;
        }
        let mut results = 0u32;
        if err.is_empty() {
            self.payload.clear();
            for chip in &self.chips {
                if let Some(id) = chip.identity.filter(|_| chip.run_ni > 0) {
                    let n = chip.run_ni * id.geometry.fwords();
                    self.payload.extend_from_slice(&chip.results[..n]);
                    // At most 4 x 256 slots: fits 32 bits.
                    results += chip.run_ni as u32;
                }
            }
            if (len as usize) < regs::dma_block_len(self.payload.len()) {
                err |= DmaStatus::ERR_LEN;
            }
        }
        if !err.is_empty() {
            tracing::warn!(status = ?err, "mock board: DMA refused");
            self.dma_status = err;
            self.raise(Irq::ERROR);
            return;
        }
        let seq = if self.faults.fire(Fault::StaleBlock) {
            self.last_seq.filter(|&s| s != self.dma_seq).unwrap_or(
                match self.dma_seq.wrapping_sub(1) {
                    0 => u32::MAX,
                    s => s,
                },
            )
        } else {
            self.dma_seq
        };
        let block_len = regs::dma_block_len(self.payload.len());
        let written = regs::write_dma_block(
            &mut self.block[..block_len],
            seq,
            self.pipe_status.bits(),
            results,
            &self.payload,
        );
        if let Err(e) = written {
            // Cannot happen: the scratch block holds the largest payload.
            tracing::error!(error = %e, "mock board: cannot build the DMA block");
            self.dma_status = DmaStatus::ERR_LEN;
            self.raise(Irq::ERROR);
            return;
        }
        if self.faults.fire(Fault::TornBlock) {
            let k = DMA_HEADER_LEN + 8 * (self.payload.len() / 2);
            self.block[k] ^= 0x01;
        }
        self.dma_bus_error = self.faults.fire(Fault::DmaError);
        let stuck = self.faults.fire(Fault::StuckDmaBusy);
        self.dma_status = DmaStatus::BUSY;
        self.dma_target = addr;
        self.dma_block_len = block_len;
        self.dma_block_seq = seq;
        self.dma = Some(InFlight {
            done_at: self.now + self.cfg.timing.dma_seconds(block_len),
            polls_left: self.cfg.busy_polls,
            stuck,
        });
        if self.cfg.busy_polls == 0 && !stuck {
            self.complete_dma();
        }
    }

    pub(super) fn tick_dma(&mut self) {
        if let Some(d) = self.dma.as_mut() {
            if d.stuck {
                return;
            }
            if d.polls_left == 0 {
                self.complete_dma();
            } else {
                d.polls_left -= 1;
            }
        }
    }

    pub(super) fn complete_dma(&mut self) {
        let Some(d) = self.dma.take() else {
            return;
        };
        self.now = self.now.max(d.done_at);
        self.dma_status.remove(DmaStatus::BUSY);
        if self.dma_bus_error {
            tracing::warn!("mock board: injected bus abort, DMA block not written");
            self.dma_status |= DmaStatus::ERR_BUS;
            self.raise(Irq::ERROR);
            return;
        }
        let len = self.dma_block_len;
        let landed = {
            let mut space = dma::lock(&self.dma_space);
            match space.range_mut(self.dma_target, len) {
                Some(dst) => {
                    dst.copy_from_slice(&self.block[..len]);
                    true
                }
                None => false,
            }
        };
        if !landed {
            tracing::warn!(
                addr = self.dma_target,
                len,
                "mock board: DMA to an unmapped bus address (IOMMU fault); nothing written"
            );
            self.dma_status |= DmaStatus::ERR_BUS;
            self.raise(Irq::ERROR);
            return;
        }
        // At most 65 568 bytes: fits 32 bits.
        self.dma_bytes = len as u32;
        self.last_seq = Some(self.dma_block_seq);
        self.dma_blocks += 1;
        self.dma_bytes_total += len as u64;
        self.dma_status |= DmaStatus::DONE;
        self.raise(Irq::DMA_DONE);
    }

    pub(super) fn abort_dma(&mut self) {
        let Some(_) = self.dma.take() else {
            return;
        };
        self.dma_status.remove(DmaStatus::BUSY);
        if self.dma_bus_error {
            return;
        }
        // The transfer stops half way: the first half of the block lands, no trailer.
        let part = (self.dma_block_len / 2) & !7;
        let mut space = dma::lock(&self.dma_space);
        if let Some(dst) = space.range_mut(self.dma_target, part) {
            dst.copy_from_slice(&self.block[..part]);
            self.dma_bytes = part as u32;
        }
        tracing::debug!(bytes = part, "mock board: DMA aborted, block torn");
    }
}
