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
        // On the modelled clock the run starts now, however late the mock computes it.
        self.run_started_at = self.now;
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
        for chip in self.chips.iter_mut() {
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
        }
        if let Some(failed) = self.take_speculation() {
            self.finish_start(cycles, failed);
        } else if self.take_background(cycles) {
            // Computing in the background already: it lands when the host next looks.
        } else if self.cfg.speculate && self.batch_of_run().is_some() {
            // Computed when the host next looks (`settle`), with the next run's
            // i-registers if it has written them by then.
            for chip in self.chips.iter_mut() {
                let Chip {
                    identity,
                    ireg,
                    latched_i,
                    run_ni,
                    ..
                } = chip;
                if let Some(id) = identity.filter(|_| *run_ni > 0) {
                    let n = *run_ni * id.geometry.iwords();
                    latched_i[..n].copy_from_slice(&ireg[..n]);
                }
            }
            self.deferred = Some(cycles);
        } else {
            let failed = self.compute_chips();
            self.finish_start(cycles, failed);
        }
    }

    /// Computes a deferred run (see `start_run`) and finishes starting it: called before
    /// anything the host does that could see the run or its results (everything but
    /// writes to the i-registers and the NI registers, which the run does not read: it
    /// latched them), so that the host sees the board exactly as if the run had been
    /// computed at RUN.
    ///
    /// When the host has written the next run by then, and another chip's engine is free,
    /// the next run goes to the background (`ahead.rs`) before this one is computed or
    /// waited for, so that the two compute side by side.
    pub(super) fn settle(&mut self) {
        if let Some((cycles, bg)) = self.running_bg.take() {
            if self.can_launch(1) {
                self.launch();
            }
            let failed = self.land_running(&bg);
            self.finish_start(cycles, failed);
            return;
        }
        let Some(cycles) = self.deferred.take() else {
            return;
        };
        let failed = if self.can_launch(2) {
            self.launch();
            self.compute_latched_alone()
        } else {
            self.compute_deferred()
        };
        self.finish_start(cycles, failed);
    }

    /// Computes the deferred run from the i-registers it latched, on this thread alone
    /// (the next run computes beside it in the background), with the engine of a chip of
    /// its design that is at home. Returns the run's failed chips.
    fn compute_latched_alone(&mut self) -> Vec<(usize, String)> {
        let Some((_, id)) = self.batch_of_run() else {
            return self.compute_chips();
        };
        let Some(x) = self.free_engines(id).next() else {
            return self.compute_deferred();
        };
        let g = id.geometry;
        let mut engine = std::mem::replace(
            &mut self.chips[x].engine,
            Box::new(ahead::Lent { batches: true }),
        );
        let mut jobs = Vec::with_capacity(NCHIP);
        let mut outs: Vec<&mut [u64]> = Vec::with_capacity(NCHIP);
        let mut whose = Vec::with_capacity(NCHIP);
        let mut seen = Vec::with_capacity(NCHIP);
        for (c, chip) in self.chips.iter_mut().enumerate() {
            if chip.run_ni == 0 {
                continue;
            }
            let Chip {
                jmem,
                latched_i,
                results,
                nj,
                run_ni,
                jgen,
                ..
            } = chip;
            let jbuf = twin(&mut seen, *jgen, jmem);
            jobs.push(Job {
                geometry: g,
                ni: *run_ni,
                nj: *nj as usize,
                i_words: &latched_i[..*run_ni * g.iwords()],
                j_words: &jbuf[..*nj as usize * g.jwords()],
            });
            outs.push(&mut results[..*run_ni * g.fwords()]);
            whose.push(c);
        }
        let outcomes = compute_batch(&mut engine, &jobs, &mut outs, true);
        drop(outs);
        drop(jobs);
        self.chips[x].engine = engine;
        whose
            .into_iter()
            .zip(outcomes)
            .filter_map(|(c, o)| o.err().map(|e| (c, e)))
            .collect()
    }

    /// The second half of `start_run`, once the chips have computed (`failed`: the chips
    /// whose engine failed).
    fn finish_start(&mut self, cycles: u64, failed: Vec<(usize, String)>) {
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
            done_at: self.run_started_at + self.cfg.timing.run_seconds(cycles),
            polls_left: self.cfg.busy_polls,
            stuck,
        });
        self.runs += 1;
        if self.cfg.busy_polls == 0 && !stuck {
            self.complete_run();
        }
    }

    /// Computes the chips of the run just started (`run_ni > 0`); returns the chips that
    /// failed, with why. Chips configured with one design whose engines batch
    /// ([`Engine::batches`]) go to the first one's engine in one
    /// [`Engine::compute_batch`] call (which uses its own threads); every other chip
    /// computes on its own thread, side by side as on the board (each engine's results
    /// depend on its own chip only, so the order is free), or one after another without
    /// `parallel_chips`.
    fn compute_chips(&mut self) -> Vec<(usize, String)> {
        let mut failed = Vec::new();
        let lead = self
            .chips
            .iter()
            .position(|c| c.run_ni > 0 && c.identity.is_some() && c.engine.batches());
        let lead_id = lead.and_then(|c| self.chips[c].identity);
        let mut batch: Vec<usize> = Vec::new();
        if let Some(id) = lead_id {
            batch = (0..NCHIP)
                .filter(|&c| {
                    let chip = &self.chips[c];
                    chip.run_ni > 0 && chip.identity == Some(id) && chip.engine.batches()
                })
                .collect();
        }
        if batch.len() > 1 {
            let mut engine: Option<&mut Box<dyn Engine>> = None;
            let mut jobs = Vec::with_capacity(batch.len());
            let mut outs: Vec<&mut [u64]> = Vec::with_capacity(batch.len());
            let mut seen = Vec::with_capacity(NCHIP);
            for (c, chip) in self.chips.iter_mut().enumerate() {
                if !batch.contains(&c) {
                    continue;
                }
                let Chip {
                    engine: e,
                    identity,
                    jmem,
                    ireg,
                    results,
                    nj,
                    run_ni,
                    jgen,
                    ..
                } = chip;
                let Some(id) = *identity else {
                    continue;
                };
                let g = id.geometry;
                let (ni, nj) = (*run_ni, *nj as usize);
                let jbuf = twin(&mut seen, *jgen, jmem);
                jobs.push(Job {
                    geometry: g,
                    ni,
                    nj,
                    i_words: &ireg[..ni * g.iwords()],
                    j_words: &jbuf[..nj * g.jwords()],
                });
                outs.push(&mut results[..ni * g.fwords()]);
                if engine.is_none() {
                    engine = Some(e);
                }
            }
            if let Some(e) = engine {
                for (&c, outcome) in batch.iter().zip(compute_batch(e, &jobs, &mut outs, false)) {
                    if let Err(err) = outcome {
                        failed.push((c, err));
                    }
                }
            }
        } else {
            batch.clear();
        }
        let rest: Vec<(usize, &mut Chip)> = self
            .chips
            .iter_mut()
            .enumerate()
            .filter(|(c, chip)| chip.run_ni > 0 && !batch.contains(c))
            .collect();
        if rest.len() <= 1 || !self.cfg.parallel_chips {
            failed.extend(
                rest.into_iter()
                    .filter_map(|(c, chip)| chip.compute().err().map(|e| (c, e.to_string()))),
            );
        } else {
            std::thread::scope(|s| {
                let handles: Vec<_> = rest
                    .into_iter()
                    .map(|(c, chip)| (c, s.spawn(move || chip.compute())))
                    .collect();
                failed.extend(handles.into_iter().filter_map(|(c, h)| match h.join() {
                    Ok(Ok(())) => None,
                    Ok(Err(e)) => Some((c, e.to_string())),
                    Err(_) => Some((c, "the engine panicked".to_string())),
                }));
            });
        }
        failed
    }

    /// The chips of the run just started if they all go to one batching engine: the
    /// lead chip and its identity.
    pub(super) fn batch_of_run(&self) -> Option<(usize, Identity)> {
        let lead = self.chips.iter().position(|c| c.run_ni > 0)?;
        let id = self.chips[lead].identity?;
        if !self.chips[lead].engine.batches() {
            return None;
        }
        self.chips
            .iter()
            .all(|c| c.run_ni == 0 || (c.identity == Some(id) && c.engine.batches()))
            .then_some((lead, id))
    }

    /// The next run as far as the host has written it (its i-registers and counts), if it
    /// is one the engine of this run's chips can compute with it: another run (some
    /// chip's i-registers or count differ from what this run latched), every active chip
    /// of design `id` with a valid count.
    pub(super) fn next_run(&self, id: Identity) -> bool {
        let g = id.geometry;
        let mut active = false;
        let mut differs = false;
        for chip in &self.chips {
            let ni = chip.ni as usize;
            if ni != chip.run_ni {
                differs = true;
            }
            if ni == 0 {
                continue;
            }
            active = true;
            let nj = chip.nj as usize;
            if chip.identity != Some(id) || !chip.done || ni > g.slots() || nj == 0 {
                return false;
            }
            if nj > g.jmem_depth() {
                return false;
            }
            let n = ni * g.iwords();
            if ni == chip.run_ni && chip.ireg[..n] != chip.latched_i[..n] {
                differs = true;
            }
        }
        active && differs
    }

    /// Computes the deferred run from the i-registers it latched, and with it, in the same
    /// engine call, the next run when the host has written that already (`next_run`):
    /// its results wait in `spec_results` for a RUN with exactly those inputs
    /// (`take_speculation`). Returns the run's failed chips.
    fn compute_deferred(&mut self) -> Vec<(usize, String)> {
        self.spec_valid = false;
        let Some((_, id)) = self.batch_of_run() else {
            return self.compute_chips();
        };
        let g = id.geometry;
        let ahead = self.next_run(id);
        let mut engine: Option<&mut Box<dyn Engine>> = None;
        let mut jobs = Vec::with_capacity(2 * NCHIP);
        let mut outs: Vec<&mut [u64]> = Vec::with_capacity(2 * NCHIP);
        // (chip, whether the job is the next run's)
        let mut whose: Vec<(usize, bool)> = Vec::with_capacity(2 * NCHIP);
        let mut next_jobs = Vec::with_capacity(NCHIP);
        let mut next_outs: Vec<&mut [u64]> = Vec::with_capacity(NCHIP);
        let mut next_whose = Vec::with_capacity(NCHIP);
        let mut seen = Vec::with_capacity(NCHIP);
        for (c, chip) in self.chips.iter_mut().enumerate() {
            let Chip {
                engine: e,
                jmem,
                ireg,
                latched_i,
                results,
                spec_results,
                spec_i,
                spec,
                nj,
                ni,
                run_ni,
                jgen,
                identity,
                ..
            } = chip;
            let j_words = &twin(&mut seen, *jgen, jmem)[..*nj as usize * g.jwords()];
            if *run_ni > 0 {
                jobs.push(Job {
                    geometry: g,
                    ni: *run_ni,
                    nj: *nj as usize,
                    i_words: &latched_i[..*run_ni * g.iwords()],
                    j_words,
                });
                outs.push(&mut results[..*run_ni * g.fwords()]);
                whose.push((c, false));
                if engine.is_none() {
                    engine = Some(e);
                }
            }
            *spec = None;
            if ahead {
                let n = *ni as usize;
                spec_i[..n * g.iwords()].copy_from_slice(&ireg[..n * g.iwords()]);
                *spec = Some(SpecKey {
                    ni: n,
                    nj: *nj,
                    jgen: *jgen,
                    identity: *identity,
                    error: None,
                });
                if n > 0 {
                    next_jobs.push(Job {
                        geometry: g,
                        ni: n,
                        nj: *nj as usize,
                        i_words: &spec_i[..n * g.iwords()],
                        j_words,
                    });
                    next_outs.push(&mut spec_results[..n * g.fwords()]);
                    next_whose.push((c, true));
                }
            }
        }
        jobs.extend(next_jobs);
        outs.extend(next_outs);
        whose.extend(next_whose);
        let Some(e) = engine else {
            return Vec::new();
        };
        let outcomes = compute_batch(e, &jobs, &mut outs, false);
        drop(outs);
        drop(jobs);
        let mut failed = Vec::new();
        for (&(c, next), outcome) in whose.iter().zip(outcomes) {
            match (next, outcome) {
                (false, Err(e)) => failed.push((c, e)),
                (true, Err(e)) => {
                    if let Some(key) = self.chips[c].spec.as_mut() {
                        key.error = Some(e);
                    }
                }
                _ => {}
            }
        }
        self.spec_valid = ahead;
        failed
    }

    /// At RUN: the results computed ahead for exactly this run's inputs (every chip's
    /// count, i-registers, j-memory and design as they were when they were computed),
    /// moved into the chips' results; returns the chips whose engine failed on it. `None`
    /// (and nothing moved) when there are none or the inputs changed since.
    fn take_speculation(&mut self) -> Option<Vec<(usize, String)>> {
        if !std::mem::take(&mut self.spec_valid) {
            return None;
        }
        let hit = self.chips.iter().all(|chip| {
            chip.spec
                .as_ref()
                .is_some_and(|key| chip.started_from(key, &chip.spec_i))
        });
        if !hit {
            self.runs_ahead_missed += 1;
            return None;
        }
        self.runs_ahead += 1;
        let mut failed = Vec::new();
        for (c, chip) in self.chips.iter_mut().enumerate() {
            let Some(key) = chip.spec.take() else {
                continue;
            };
            if key.ni > 0 {
                std::mem::swap(&mut chip.results, &mut chip.spec_results);
                if let Some(e) = key.error {
                    failed.push((c, e));
                }
            }
        }
        Some(failed)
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

/// The j-memory of a chip as the jobs of one engine call see it: the first seen of the
/// chips with the same j generation (`seen`), so that chips a broadcast filled alike
/// hand the engine one slice (an engine may take equal slices for equal words without
/// comparing them), or the chip's own.
pub(super) fn twin<'a, T: ?Sized>(seen: &mut Vec<(u64, &'a T)>, jgen: u64, own: &'a T) -> &'a T {
    if let Some(&(_, b)) = seen.iter().find(|(g, _)| *g == jgen) {
        return b;
    }
    seen.push((jgen, own));
    own
}

/// One [`Engine::compute_batch`] call, one outcome per job (`Err` with why): as a chip's
/// thread would, a panicking engine (or one giving too few outcomes) fails its chips, not
/// the host (the board's state stays consistent register by register).
///
/// `alone`: on the calling thread only ([`Engine::compute_batch_alone`]), for a run
/// computed beside another.
pub(super) fn compute_batch(
    engine: &mut Box<dyn Engine>,
    jobs: &[Job<'_>],
    outs: &mut [&mut [u64]],
    alone: bool,
) -> Vec<Result<(), String>> {
    let outcomes = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        if alone {
            engine.compute_batch_alone(jobs, outs)
        } else {
            engine.compute_batch(jobs, outs)
        }
    }))
    .unwrap_or_default();
    (0..jobs.len())
        .map(|k| match outcomes.get(k) {
            Some(Ok(())) => Ok(()),
            Some(Err(err)) => Err(err.to_string()),
            None => Err("the engine panicked or gave no outcome".to_string()),
        })
        .collect()
}
