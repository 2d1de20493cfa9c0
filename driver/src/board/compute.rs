//! j-particles, i-registers, counts and runs (interface text 9.3 to 9.5).

use std::time::Duration;

use super::{BAR1, Board, Design, Fail, Scope, Waited, chips_of};
use crate::error::{Error, Result};
use crate::regs::{self, NCHIP, PipeCtrl, PipeStatus, Reg};

/// Most 32-bit words in one PIO burst (64 KiB). The windows are packed, so a whole
/// j-memory goes in `ceil(nj * jwords / PIO_BURST_WORDS)` bursts (4 for 16 000 gravity
/// j-particles of 4 words). The limit bounds the staging copy of the VFIO backend's
/// `pwrite` fallback; at 64 KiB a burst's fixed cost is already negligible next to its
/// bytes (0.3 ms at 220 MB/s).
pub const PIO_BURST_WORDS: usize = 16 * 1024;

/// Clock cycles allowed for a pipeline's latency (its depth) on top of `nj * nvmp` when
/// the run timeout is computed: far more than any pipeline of the seed has stages.
const LATENCY_ALLOWANCE_CYCLES: u64 = 65_536;

impl Board {
    /// The designs of the chips in `mask`, refusing an unconfigured one.
    fn designs_of(&self, mask: u32) -> Result<Vec<(usize, Design)>> {
        chips_of(mask)?
            .map(|c| {
                self.designs[c]
                    .map(|d| (c, d))
                    .ok_or_else(|| self.unusable(c))
            })
            .collect()
    }

    /// Writes j-particles `0..n` into the j-memory of the chips in `chip_mask` (bit c for
    /// chip c; `0xF` for all four, the broadcast): `words` holds `n` particles of the
    /// design's `JWORDS` words each. Writes [`Reg::JMEM_CHIPMASK`], then the words as they
    /// are into the packed j-memory window: one PIO burst per [`PIO_BURST_WORDS`] words.
    /// Returns `n`; set the count with [`Board::set_nj`].
    ///
    /// Refused before anything is written: unconfigured chips, chips with different j
    /// layouts, a slice that is not whole particles, more particles than the smallest
    /// j-memory of the chips holds ([`Error::TooManyParticles`]). A device error resets
    /// the pipelines and is returned.
    ///
    /// Refused too while a run is in progress ([`Board::start_run`] without
    /// [`Board::wait_run`]): the pipelines stream the j-memory until the run ends, and the
    /// board drops such writes (`ERR_JMEM`, docs/bioler3-interface.md 3.1).
    pub fn write_j(&mut self, chip_mask: u32, words: &[u32]) -> Result<usize> {
        if self.running.is_some() {
            return Err(Error::BadRequest {
                reason: "a run is in progress and the pipelines read the j-memory until it \
                         ends: wait for the run (Board::wait_run) before writing j-particles"
                    .to_string(),
            });
        }
        let designs = self.designs_of(chip_mask)?;
        // chips_of refuses an empty mask, so there is a first design.
        let jwords = designs.first().map_or(1, |(_, d)| d.geometry.jwords());
        if let Some((c, _)) = designs.iter().find(|(_, d)| d.geometry.jwords() != jwords) {
            return Err(Error::BadRequest {
                reason: format!(
                    "chips {chip_mask:#x} have j-particles of different sizes (chip {c}): \
                     write their j-memories one chip mask at a time"
                ),
            });
        }
        if words.len() % jwords != 0 {
            return Err(Error::ParticleWords {
                what: "j-particles",
                len: words.len(),
                words: jwords,
            });
        }
        let n = words.len() / jwords;
        // The smallest j-memory of the chips bounds the count; chips_of refuses an empty
        // mask, so there is one.
        let Some(smallest) = designs
            .iter()
            .map(|(_, d)| d.geometry)
            .min_by_key(|g| g.jmem_depth())
        else {
            return Err(Error::NotConfigured { chip: 0 });
        };
        let base = smallest
            .jmem_burst(0, n)
            .map_err(|_| Error::TooManyParticles {
                what: "j-particles",
                count: n,
                max: smallest.jmem_depth(),
            })?;
        tracing::debug!(chip_mask, n, jwords, "writing j-particles");
        let r = self.write_j_bursts(chip_mask, base, words);
        r.map_err(|e| self.fail_write("j-particles", "j-memory", e))?;
        Ok(n)
    }

    fn write_j_bursts(&mut self, chip_mask: u32, base: u64, words: &[u32]) -> Result<()> {
        self.wr(Reg::JMEM_CHIPMASK, chip_mask)?;
        for (k, chunk) in words.chunks(PIO_BURST_WORDS).enumerate() {
            let off = base + (k * PIO_BURST_WORDS * 4) as u64;
            self.dev.write_burst(BAR1, off, chunk)?;
        }
        Ok(())
    }

    /// Sets the j count of the chips in `chip_mask` for the next run: [`Reg::NJ_ALL`] for
    /// all four, each [`Reg::nj`] otherwise. Refuses 0 and counts past a chip's j-memory.
    pub fn set_nj(&mut self, chip_mask: u32, nj: usize) -> Result<()> {
        let designs = self.designs_of(chip_mask)?;
        let depth = designs
            .iter()
            .map(|(_, d)| d.geometry.jmem_depth())
            .min()
            .unwrap_or(0);
        if nj == 0 {
            return Err(Error::BadRequest {
                reason: "a j count of 0 cannot run: write j-particles first".to_string(),
            });
        }
        if nj > depth {
            return Err(Error::TooManyParticles {
                what: "j-particles",
                count: nj,
                max: depth,
            });
        }
        tracing::debug!(chip_mask, nj, "setting the j count");
        // nj <= JMEM_MAX_DEPTH, so it fits a register.
        let value = nj as u32;
        let r = if chip_mask == (1 << NCHIP) - 1 {
            self.wr(Reg::NJ_ALL, value)
        } else {
            designs
                .iter()
                .try_for_each(|(c, _)| self.wr(Reg::nj(*c)?, value))
        };
        r.map_err(|e| self.fail(Scope::Pipelines, Fail::Dev(e)))?;
        for (c, _) in designs {
            self.nj[c] = nj;
        }
        Ok(())
    }

    /// Writes i-particles into chip `chip`'s pipeline slots `first_slot..first_slot + n`
    /// (slot = pipeline * nvmp + virtual pipeline, see [`regs::ChipGeometry::slot`]):
    /// `words` holds `n` particles of the design's `IWORDS` words, written as they are in
    /// one PIO burst into the packed i-register window. Returns `n`; set the count with
    /// [`Board::set_ni`]. Refused before anything is written: an unconfigured
    /// chip, a slice that is not whole particles, slots past the design's.
    ///
    /// Allowed while a run is in progress: the board copied the i-registers (and the
    /// counts) into the pipelines at `RUN`, so what is written now is for the next run,
    /// and the host may write the next batch while this one computes
    /// (docs/bioler3-interface.md 3.1).
    pub fn write_i(&mut self, chip: usize, first_slot: usize, words: &[u32]) -> Result<usize> {
        let g = self.design_of(chip)?.geometry;
        let iwords = g.iwords();
        if words.len() % iwords != 0 {
            return Err(Error::ParticleWords {
                what: "i-particles",
                len: words.len(),
                words: iwords,
            });
        }
        let n = words.len() / iwords;
        let off = g
            .ireg_burst(chip, first_slot, n)
            .map_err(|_| Error::TooManyParticles {
                what: "i-particles",
                count: first_slot.saturating_add(n),
                max: g.slots(),
            })?;
        if n == 0 {
            return Ok(0);
        }
        tracing::debug!(chip, first_slot, n, iwords, "writing i-particles");
        // At most 256 slots x 16 words: far below PIO_BURST_WORDS, one burst.
        let r = self.dev.write_burst(BAR1, off, words);
        r.map_err(|e| self.fail_write("i-particles", "i-registers", e.into()))?;
        Ok(n)
    }

    /// Sets chip `chip`'s i count ([`Reg::ni`]): its slots `0..ni` take part in the next
    /// run; 0 leaves the chip idle. Refuses more than the design's slots.
    pub fn set_ni(&mut self, chip: usize, ni: usize) -> Result<()> {
        if chip >= NCHIP {
            return Err(regs::RegError::ChipOutOfRange { chip }.into());
        }
        let slots = if ni == 0 {
            0
        } else {
            self.design_of(chip)?.geometry.slots()
        };
        if ni > slots {
            return Err(Error::TooManyParticles {
                what: "i-particles",
                count: ni,
                max: slots,
            });
        }
        tracing::debug!(chip, ni, "setting the i count");
        // ni <= MAX_SLOTS_PER_CHIP, so it fits a register.
        let r = Reg::ni(chip)
            .map_err(Error::from)
            .and_then(|reg| self.wr(reg, ni as u32));
        r.map_err(|e| self.fail(Scope::Pipelines, Fail::Dev(e)))?;
        self.ni[chip] = ni;
        Ok(())
    }

    fn design_of(&self, chip: usize) -> Result<Design> {
        if chip >= NCHIP {
            return Err(regs::RegError::ChipOutOfRange { chip }.into());
        }
        self.designs[chip].ok_or_else(|| self.unusable(chip))
    }

    /// Starts a run and waits for it: [`Board::start_run`] then [`Board::wait_run`].
    pub fn run(&mut self) -> Result<()> {
        self.start_run()?;
        self.wait_run()
    }

    /// Starts a run on every chip with a non-zero i count (`PIPE_CTRL = RUN`). Refused
    /// before anything is written when no chip has an i count, or an active chip has no
    /// j count or is not configured.
    pub fn start_run(&mut self) -> Result<()> {
        let mut cycles = 0u64;
        let mut active = 0;
        for c in 0..NCHIP {
            if self.ni[c] == 0 {
                continue;
            }
            active += 1;
            let d = self.design_of(c)?;
            if self.nj[c] == 0 {
                return Err(Error::BadRequest {
                    reason: format!("chip {c} has i-particles but no j count: call set_nj first"),
                });
            }
            cycles = cycles.max(self.nj[c] as u64 * d.geometry.nvmp() as u64);
        }
        if active == 0 {
            return Err(Error::BadRequest {
                reason: "no chip has i-particles: call set_ni first".to_string(),
            });
        }
        let timeout = self.run_timeout(cycles);
        tracing::debug!(ni = ?self.ni, nj = ?self.nj, ?timeout, "run");
        self.results_ready = false;
        let r = self
            .ensure_irq_mask()
            .and_then(|()| self.wr(Reg::PIPE_CTRL, PipeCtrl::RUN.bits()));
        r.map_err(|e| self.fail(Scope::Pipelines, Fail::Dev(e)))?;
        self.run_ni = self.ni;
        self.running = Some(timeout);
        Ok(())
    }

    /// The path the PIO bursts into the windows (BAR1) take: write-combining or uncached
    /// on a real board ([`crate::bus::BurstPath`]).
    pub fn burst_path(&self) -> Option<crate::bus::BurstPath> {
        self.dev.burst_path(BAR1)
    }

    /// Whether a run was started ([`Board::start_run`]) and not yet waited for.
    pub fn run_in_progress(&self) -> bool {
        self.running.is_some()
    }

    /// Four times the modelled run time at the board's clock, plus the margin.
    fn run_timeout(&self, cycles: u64) -> Duration {
        let hz = u64::from(self.info.clock_khz.max(1000)) * 1000;
        let cycles = cycles + LATENCY_ALLOWANCE_CYCLES;
        let model = Duration::from_nanos(cycles.saturating_mul(1_000_000_000) / hz);
        model * 4 + self.opts.timeouts.run_margin
    }

    /// Waits for the run started by [`Board::start_run`] to finish: `PIPE_STATUS.BUSY`
    /// clear, on the interrupt where enabled, by polling otherwise. An error bit, a run
    /// that ends without DONE, or a timeout resets the pipelines and returns
    /// [`Error::RunFailed`] or [`Error::Stalled`].
    pub fn wait_run(&mut self) -> Result<()> {
        let Some(timeout) = self.running.take() else {
            return Err(Error::BadRequest {
                reason: "no run was started: call start_run first".to_string(),
            });
        };
        let what = "the run to finish";
        let waited = self.wait_idle(Reg::PIPE_STATUS, PipeStatus::BUSY.bits(), timeout, what);
        let status = match waited {
            Ok(Waited::Ok(v)) => v,
            Ok(Waited::TimedOut(value)) => {
                return Err(self.fail(
                    Scope::Pipelines,
                    Fail::Stalled {
                        what,
                        timeout,
                        register: Reg::PIPE_STATUS,
                        value,
                    },
                ));
            }
            Err(e) => return Err(self.fail(Scope::Pipelines, Fail::Dev(e))),
        };
        let s = PipeStatus::from_bits_retain(status);
        if s.intersects(PipeStatus::ERRORS) || !s.contains(PipeStatus::DONE) {
            return Err(self.fail(Scope::Pipelines, Fail::Run(status)));
        }
        tracing::debug!(status = format_args!("{status:#x}"), "run done");
        self.results_ready = true;
        Ok(())
    }
}
