//! The board's timing model: what a transfer or a run costs in simulated time.
//!
//! Calibrated on the seed paper's PROGRAPE-3 measurements (the figures are in
//! `progrape_iface::timing` and `docs/bioler3-interface.md`, section 8):
//! PIO writes 220 MB/s raw, DMA 400 MB/s for 64 KiB transfers and 110 MB/s for 512-byte
//! ones, PCI 64/66 peak 533 MB/s, pipelines at 133.3 MHz.
//!
//! A DMA of `n` bytes costs `t0 + n / rate` ([`TimingModel::dma_seconds`]); the pair
//! `(t0, rate)` is the straight line through the two measured points ([`fit_transfer`]):
//! about 3.40 us and 408.5 MB/s.
//!
//! PIO is charged by access width ([`TimingModel::pio_seconds`]): every bus write
//! transaction pays a fixed overhead (address phase, turnaround, the host bridge) on top of
//! its data phases at the bus rate, and a store of `w` bytes is one transaction (an
//! uncached mapping neither merges nor splits stores). The overhead is calibrated so that a
//! 64-byte transaction, what a write-combining mapping sends per cache line, gives the
//! seed's measured 220 MB/s with data at the PCI 64/66 peak: `64 / 220e6 - 64 / 533e6 =
//! 170.8 ns`. Then 64-bit stores (the VFIO backend's bursts, [`TimingModel::pio_access_bytes`]
//! = 8) give 43 MB/s and 32-bit stores (register writes, FIFO writes) 22 MB/s. A PIO
//! call may carry a fixed software cost too (`pio_setup_s`, 0 by default). A run costs
//! `max over active chips of (NJ * NVMP + latency)` pipeline clocks. Register reads cost
//! nothing in the model.

use progrape_iface::timing as seed;

use crate::MockError;

/// Rates, per-transfer costs and the pipeline clock of the modelled board.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimingModel {
    /// Fixed cost of one PIO call (one register write, one burst, one FIFO write), in
    /// seconds.
    pub pio_setup_s: f64,
    /// Data rate of PIO writes within a bus transaction, in bytes per second (the bus
    /// peak by default).
    pub pio_bytes_per_s: f64,
    /// Overhead of one PIO write transaction on the bus beyond its data, in seconds.
    pub pio_transaction_s: f64,
    /// Bytes per store of a PIO burst: 8 for the VFIO backend's 64-bit stores into an
    /// uncached mapping, 64 for a write-combining mapping, 4 for 32-bit stores.
    pub pio_access_bytes: usize,
    /// Fixed cost of one DMA transfer, in seconds.
    pub dma_setup_s: f64,
    /// DMA streaming rate, board to host, in bytes per second.
    pub dma_bytes_per_s: f64,
    /// Peak rate of the bus; no rate may exceed it.
    pub pci_peak_bytes_per_s: f64,
    /// Pipeline clock in Hz (`CLOCK_KHZ` reads it in kHz, rounded).
    pub pipe_clock_hz: f64,
}

/// Fits `t(n) = t0 + n / rate` through two measurements `(bytes, bytes per second)` and
/// returns `(t0 in seconds, rate in bytes per second)`. Refuses points that do not give a
/// positive rate and a non-negative `t0`.
pub fn fit_transfer(a: (f64, f64), b: (f64, f64)) -> Result<(f64, f64), MockError> {
    let ((n1, r1), (n2, r2)) = (a, b);
    let bad = |reason: &str| MockError::BadTiming {
        reason: format!("cannot fit a transfer model through {a:?} and {b:?}: {reason}"),
    };
    let ok = [n1, n2, r1, r2].iter().all(|v| v.is_finite() && *v > 0.0);
    if !ok {
        return Err(bad("sizes and rates must be positive"));
    }
    let (t1, t2) = (n1 / r1, n2 / r2);
    if n1 == n2 || (t2 - t1) * (n2 - n1) <= 0.0 {
        return Err(bad("the larger transfer must take longer"));
    }
    let rate = (n2 - n1) / (t2 - t1);
    let t0 = t1 - n1 / rate;
    if t0 < 0.0 {
        return Err(bad("the fixed cost comes out negative"));
    }
    Ok((t0, rate))
}

impl TimingModel {
    /// The model calibrated on the seed paper (see the module text).
    pub fn seed() -> Self {
        // The seed's points give a valid fit; the fallback only guards against edits of
        // the constants, and is the same line computed by the driver's helper.
        let (dma_setup_s, dma_bytes_per_s) =
            fit_transfer((512.0, seed::DMA_RATE_512), (65536.0, seed::DMA_RATE_64K))
                .unwrap_or_else(|_| seed::dma_model());
        TimingModel {
            pio_setup_s: 0.0,
            pio_bytes_per_s: seed::PCI_PEAK_BYTES_PER_S,
            pio_transaction_s: seed::pio_transaction_seconds(),
            pio_access_bytes: 8,
            dma_setup_s,
            dma_bytes_per_s,
            pci_peak_bytes_per_s: seed::PCI_PEAK_BYTES_PER_S,
            pipe_clock_hz: seed::PIPE_CLOCK_HZ,
        }
    }

    /// Checks the model: costs finite and non-negative, rates and clock positive, no rate
    /// above the bus peak.
    pub fn validate(&self) -> Result<(), MockError> {
        let bad = |reason: String| Err(MockError::BadTiming { reason });
        if !matches!(self.pio_access_bytes, 4 | 8 | 16 | 32 | 64) {
            return bad(format!(
                "pio_access_bytes is {}, must be 4, 8, 16, 32 or 64",
                self.pio_access_bytes
            ));
        }
        for (name, v) in [
            ("pio_setup_s", self.pio_setup_s),
            ("pio_transaction_s", self.pio_transaction_s),
            ("dma_setup_s", self.dma_setup_s),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(format!("{name} is {v}, must be finite and at least 0"));
            }
        }
        for (name, v) in [
            ("pio_bytes_per_s", self.pio_bytes_per_s),
            ("dma_bytes_per_s", self.dma_bytes_per_s),
            ("pci_peak_bytes_per_s", self.pci_peak_bytes_per_s),
            ("pipe_clock_hz", self.pipe_clock_hz),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(format!("{name} is {v}, must be finite and positive"));
            }
        }
        for (name, v) in [
            ("pio_bytes_per_s", self.pio_bytes_per_s),
            ("dma_bytes_per_s", self.dma_bytes_per_s),
        ] {
            if v > self.pci_peak_bytes_per_s {
                return bad(format!(
                    "{name} is {v}, above the bus peak of {} bytes/s",
                    self.pci_peak_bytes_per_s
                ));
            }
        }
        Ok(())
    }

    /// Modelled time of one PIO burst of `bytes` bytes by stores of
    /// [`TimingModel::pio_access_bytes`] (0 for an empty one).
    pub fn pio_seconds(&self, bytes: usize) -> f64 {
        self.pio_seconds_at(bytes, self.pio_access_bytes)
    }

    /// Modelled time of one PIO call of `bytes` bytes by stores of `access` bytes each
    /// (4 for a register or FIFO write): the call's fixed cost, one transaction overhead
    /// per store, the data at the bus rate.
    pub fn pio_seconds_at(&self, bytes: usize, access: usize) -> f64 {
        if bytes == 0 {
            return 0.0;
        }
        let stores = bytes.div_ceil(access.max(1));
        self.pio_setup_s
            + stores as f64 * self.pio_transaction_s
            + bytes as f64 / self.pio_bytes_per_s
    }

    /// Effective rate of a long PIO burst by stores of `access` bytes, in bytes per second.
    pub fn pio_rate_at(&self, access: usize) -> f64 {
        let a = access.max(1) as f64;
        a / (self.pio_transaction_s + a / self.pio_bytes_per_s)
    }

    /// Modelled time of one DMA transfer of `bytes` bytes.
    pub fn dma_seconds(&self, bytes: usize) -> f64 {
        self.dma_setup_s + bytes as f64 / self.dma_bytes_per_s
    }

    /// Effective rate of one DMA of `bytes` bytes, in bytes per second.
    pub fn dma_rate(&self, bytes: usize) -> f64 {
        bytes as f64 / self.dma_seconds(bytes)
    }

    /// Modelled time of `cycles` pipeline clocks.
    pub fn run_seconds(&self, cycles: u64) -> f64 {
        cycles as f64 / self.pipe_clock_hz
    }

    /// The pipeline clock in kHz, as `CLOCK_KHZ` reads it.
    pub fn clock_khz(&self) -> u32 {
        // Validated positive and finite; a clock past 2^31 kHz is clamped (bit 31 clear).
        (self.pipe_clock_hz / 1000.0)
            .round()
            .clamp(0.0, f64::from(i32::MAX)) as u32
    }
}

impl Default for TimingModel {
    fn default() -> Self {
        Self::seed()
    }
}

/// Clock cycles of a run of one chip: `nj * nvmp + latency` (each j-particle is held
/// `nvmp` clocks, then the pipeline drains).
pub fn run_cycles(nj: u64, nvmp: u64, latency: u64) -> u64 {
    nj.saturating_mul(nvmp).saturating_add(latency)
}
