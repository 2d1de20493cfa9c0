//! The mock board's BAR1 windows: the packed j-memory and i-registers.

use super::*;

impl State {
    pub(super) fn read_window(&self, offset: u64) -> u32 {
        match regs::decode_bar1(offset) {
            Some(Bar1Target::Ireg { chip, index }) => {
                let ch = &self.chips[chip];
                match ch.identity.map(|id| id.geometry) {
                    Some(g) if index < g.slots() * g.iwords() => ch.ireg[index],
                    _ => 0,
                }
            }
            _ => 0,
        }
    }

    /// The one `JWORDS` of the configured chips selected by `JMEM_CHIPMASK`: `Ok(None)`
    /// when none is configured, `Err(())` when they differ (the packed window then has no
    /// stride).
    pub(super) fn jmem_stride(&self) -> std::result::Result<Option<usize>, ()> {
        let mut stride = None;
        for (c, chip) in self.chips.iter().enumerate() {
            if self.jmem_chipmask & (1 << c) == 0 {
                continue;
            }
            if let Some(g) = chip.identity.map(|id| id.geometry) {
                match stride {
                    None => stride = Some(g.jwords()),
                    Some(s) if s != g.jwords() => return Err(()),
                    Some(_) => {}
                }
            }
        }
        Ok(stride)
    }

    pub(super) fn write_window(&mut self, offset: u64, value: u32) {
        match regs::decode_bar1(offset) {
            Some(Bar1Target::Jmem { index }) => {
                // The pipelines stream the j-memory during a run: a write while BUSY is
                // dropped and flagged (docs/bioler3-interface.md 3.1, what RUN latches).
                if self.run.is_some() {
                    if !self.pipe_status.contains(PipeStatus::ERR_JMEM) {
                        tracing::warn!("mock board: j-memory write while a run is busy; dropped");
                        self.pipe_status |= PipeStatus::ERR_JMEM;
                        self.raise(Irq::ERROR);
                    }
                    return;
                }
                if self.jmem_stride().is_err() {
                    if !self.pipe_status.contains(PipeStatus::ERR_JMEM) {
                        tracing::warn!(
                            mask = self.jmem_chipmask,
                            "mock board: j-memory write to chips of different JWORDS; dropped"
                        );
                        self.pipe_status |= PipeStatus::ERR_JMEM;
                        self.raise(Irq::ERROR);
                    }
                    return;
                }
                // Chips that held the same words (the same j generation) still do after
                // the same write: they share the new generation; any other gets its own.
                let mut renamed = [(0u64, 0u64); NCHIP];
                let mut nr = 0;
                let mut next = self.jgen_next;
                for (c, chip) in self.chips.iter_mut().enumerate() {
                    if self.jmem_chipmask & (1 << c) == 0 {
                        continue;
                    }
                    if let Some(g) = chip.identity.map(|id| id.geometry) {
                        // Packed: word index % JWORDS of j-particle index / JWORDS, which
                        // is how the chip stores its j-memory.
                        if index < g.jmem_depth() * g.jwords() {
                            Arc::make_mut(&mut chip.jmem)[index] = value;
                            chip.jgen = match renamed[..nr].iter().find(|(o, _)| *o == chip.jgen) {
                                Some(&(_, n)) => n,
                                None => {
                                    renamed[nr] = (chip.jgen, next);
                                    nr += 1;
                                    next = next.wrapping_add(1);
                                    next.wrapping_sub(1)
                                }
                            };
                        }
                    }
                }
                self.jgen_next = next;
            }
            // The i-registers (like NI and NJ) are copied into the pipelines at RUN: a
            // write while BUSY is for the next run and leaves the running one alone (the
            // mock's chips computed the run from the copy when it started).
            Some(Bar1Target::Ireg { chip, index }) => {
                let ch = &mut self.chips[chip];
                if let Some(g) = ch.identity.map(|id| id.geometry) {
                    if index < g.slots() * g.iwords() {
                        ch.ireg[index] = value;
                    }
                }
            }
            None => {}
        }
    }
}
