//! Reading a run's results by DMA (interface text 9.6).

use super::{Board, DmaFault, Fail, Scope, Waited};
use crate::error::{Error, Result};
use crate::regs::{self, DMA_HEADER_LEN, DmaBlockError, DmaCtrl, DmaStatus, NCHIP, Reg};

/// Bytes a result DMA buffer is rounded up to when it is (re)allocated, so that small
/// changes of the i count do not reallocate.
const DMA_BUFFER_GRANULE: usize = 4096;

impl Board {
    /// 64-bit result words of the last finished run: for chip 0 to 3, its i count times its
    /// design's result words.
    pub fn result_words(&self) -> usize {
        (0..NCHIP)
            .map(|c| self.designs[c].map_or(0, |d| self.run_ni[c] * d.geometry.fwords()))
            .sum()
    }

    /// Reads the results of the last finished run by one DMA into `out` and returns the
    /// number of words written (see [`Board::result_words`]; the layout is that of the
    /// block's payload: chip 0's slots `0..ni` with `FWORDS` words each, then chip 1's...).
    ///
    /// Per attempt: clear the block header in the DMA buffer, write `DMA_ADDR_LO/HI`,
    /// `DMA_LEN`, a fresh `DMA_SEQ` and `DMA_CTRL = START`, wait for the engine, check
    /// `DMA_STATUS` and `DMA_BYTES`, copy the block out and check it with
    /// [`regs::parse_dma_block`]. A stale, torn or short block or a bus error is tried
    /// again [`super::BoardOptions::dma_retries`] times, then the DMA engine alone is
    /// reset and [`Error::ResultsRefused`] returned: the run's results stay on the board,
    /// and a later call may read them ([`super::Recovery::Dma`]). A refused request or a
    /// timeout resets the DMA engine at once; a run error in the block resets the
    /// pipelines (the run failed, not the transfer). `out` is written only from a block that passed every
    /// check; on any error it is left as it was.
    ///
    /// The DMA buffer is allocated at the first call and reused; it grows only when a run
    /// has more results than it holds.
    pub fn read_results(&mut self, out: &mut [u64]) -> Result<usize> {
        if !self.results_ready {
            return Err(Error::BadRequest {
                reason: "no results to read: start a run and wait for it first".to_string(),
            });
        }
        let words = self.result_words();
        if out.len() < words {
            return Err(Error::ResultBufferTooSmall {
                len: out.len(),
                needed: words,
            });
        }
        let results: usize = self.run_ni.iter().sum();
        let needed = regs::dma_block_len(words);
        self.ensure_dma_buffer(needed)?;
        match self.dma_attempts(words, results, needed, out) {
            Ok(()) => Ok(words),
            // A run error the block reports is the run's: the pipelines are reset. Any
            // other failure is the DMA's alone, and a DMA reset keeps the results.
            Err(f @ Fail::Run(_)) => Err(self.fail(Scope::Pipelines, f)),
            Err(f) => Err(self.fail(Scope::Dma, f)),
        }
    }

    /// Makes sure the DMA buffer holds `needed` bytes at an address the engine accepts.
    fn ensure_dma_buffer(&mut self, needed: usize) -> Result<()> {
        if self.dma.as_ref().is_none_or(|b| b.size() < needed) {
            let size = needed.div_ceil(DMA_BUFFER_GRANULE) * DMA_BUFFER_GRANULE;
            tracing::debug!(size, "allocating the result DMA buffer");
            // Drop the old buffer first: its IOVA range and pinned pages are freed.
            self.dma = None;
            self.dma = Some(self.dev.alloc_dma(size)?);
        }
        if let Some(buf) = &self.dma {
            regs::check_dma_request(buf.iova().0, needed as u64, needed as u64)?;
        }
        if self.block.len() < needed {
            self.block.resize(needed, 0);
        }
        Ok(())
    }

    /// The DMA attempts of one read.
    fn dma_attempts(
        &mut self,
        words: usize,
        results: usize,
        needed: usize,
        out: &mut [u64],
    ) -> std::result::Result<(), Fail> {
        const DURING: &str = "reading results by DMA";
        let timeout = self.opts.timeouts.dma
            + std::time::Duration::from_secs_f64(regs::timing::dma_seconds(needed) * 4.0);
        let attempts = 1 + self.opts.dma_retries;
        let mut last = None;
        for attempt in 1..=attempts {
            let Some(buf) = self.dma.as_ref() else {
                return Err(Fail::Dev(Error::BadRequest {
                    reason: "no DMA buffer".to_string(),
                }));
            };
            let iova = buf.iova().0;
            buf.write(0, &[0u8; DMA_HEADER_LEN])?;
            self.seq = regs::next_seq(self.seq);
            let seq = self.seq;
            tracing::debug!(
                attempt,
                seq,
                bytes = needed,
                iova = format_args!("{iova:#x}"),
                "DMA"
            );
            // check_dma_request put the buffer below 4 GiB, so the halves are exact.
            self.wr(Reg::DMA_ADDR_LO, iova as u32)?;
            self.wr(Reg::DMA_ADDR_HI, (iova >> 32) as u32)?;
            self.wr(Reg::DMA_LEN, needed as u32)?;
            self.wr(Reg::DMA_SEQ, seq)?;
            self.ensure_irq_mask()?;
            self.wr(Reg::DMA_CTRL, DmaCtrl::START.bits())?;
            let what = "the DMA to finish";
            let status =
                match self.wait_idle(Reg::DMA_STATUS, DmaStatus::BUSY.bits(), timeout, what)? {
                    Waited::Ok(v) => v,
                    Waited::TimedOut(value) => {
                        return Err(Fail::Stalled {
                            what,
                            timeout,
                            register: Reg::DMA_STATUS,
                            value,
                        });
                    }
                };
            let s = DmaStatus::from_bits_retain(status);
            let fault = if s.intersects(DmaStatus::ERRORS & !DmaStatus::ERR_BUS) {
                // A request the engine refuses will be refused again.
                return Err(Fail::Dma(status));
            } else if s.contains(DmaStatus::ERR_BUS) {
                DmaFault::Bus { status }
            } else if !s.contains(DmaStatus::DONE) {
                DmaFault::NotDone { status }
            } else {
                let bytes = self.rd(Reg::DMA_BYTES, DURING)?;
                if bytes as usize != needed {
                    DmaFault::Length { bytes, needed }
                } else {
                    let Some(buf) = self.dma.as_ref() else {
                        return Err(Fail::Dev(Error::BadRequest {
                            reason: "no DMA buffer".to_string(),
                        }));
                    };
                    buf.read(0, &mut self.block[..needed])?;
                    // words <= 4 chips x 256 slots x 8, so it fits u32.
                    match regs::parse_dma_block(&self.block[..needed], seq, words as u32) {
                        Ok(block) if block.header.results as usize != results => {
                            DmaFault::Results {
                                found: block.header.results,
                                expected: results,
                            }
                        }
                        Ok(block) => {
                            for (o, w) in out.iter_mut().zip(block.words()) {
                                *o = w;
                            }
                            tracing::debug!(seq, words, "result block accepted");
                            return Ok(());
                        }
                        Err(DmaBlockError::RunFailed { status, .. }) => {
                            return Err(Fail::Run(status.bits()));
                        }
                        Err(e) => DmaFault::Block(e),
                    }
                }
            };
            tracing::warn!(attempt, attempts, seq, fault = %fault, "result block refused");
            last = Some(fault);
        }
        Err(Fail::Refused {
            attempts,
            last: last.unwrap_or(DmaFault::NotDone { status: 0 }),
        })
    }
}
