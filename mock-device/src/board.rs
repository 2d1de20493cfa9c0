//! The register state machine of the board: [`MockBoard`].

use std::io;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use progrape_driver::bus::{
    Bar, Device, DmaBuffer, InterruptMode, ResetOutcome, WaitOutcome, check_access,
};
use progrape_driver::{Error, Result};
use progrape_iface::{
    self as regs, Access, BAR0_SIZE, BAR1_SIZE, Bar1Target, BoardStatus, CFG_COUNT_MAX, Caps,
    CfgCtrl, CfgStatus, ChipReg, DMA_ADDR_ALIGN, DMA_HEADER_LEN, DMA_LEN_ALIGN, DMA_MASK,
    DMA_MAX_LEN, DmaCtrl, DmaStatus, FDIM, ID_MAGIC, IDIM, Irq, JDIM, JMEM_MAX_DEPTH,
    MAX_SLOTS_PER_CHIP, NCHIP, PipeCtrl, PipeStatus, RUN_CYCLES_MAX, Reg, ResetBits,
};

use crate::MockError;
use crate::config::{Loader, Step};
use crate::dma::{self, DmaSpace, MockDmaBuffer, SharedDma};
use crate::engine::{Engine, EngineError, Identity, Job};
use crate::fault::{Fault, Faults, Persistence};
use crate::timing::{TimingModel, run_cycles};

/// The PCI address the mock board gives in error messages.
pub const MOCK_BDF: &str = "mock-bioler3";

/// The largest DMA payload: every slot of every chip with `FDIM` words.
const MAX_PAYLOAD_WORDS: usize = NCHIP * MAX_SLOTS_PER_CHIP * FDIM;

/// How the mock board is built.
#[derive(Debug, Clone, PartialEq)]
pub struct MockConfig {
    /// `BOARD_ID`: serial number in 15:0, hardware revision in 23:16 (bits above 23 are
    /// dropped).
    pub board_id: u32,
    /// The interrupt the board offers: MSI (and INTx), INTx only, or none (`Polling`).
    pub interrupts: InterruptMode,
    /// The timing model.
    pub timing: TimingModel,
    /// Status reads that still see `BUSY` after a run or DMA starts (see the crate text).
    pub busy_polls: u32,
    /// Lowest IOVA handed out.
    pub iova_base: u64,
    /// Width of the board's DMA addressing, in bits (32 for the Bioler-3).
    pub dma_mask_bits: u8,
    /// Most bytes of DMA buffers mapped at once (the stand-in of `RLIMIT_MEMLOCK`).
    pub memlock_bytes: u64,
    /// Whether the chips of a run compute side by side, one thread each, as the board's
    /// chips do (the default); `false` runs them one after another on the thread that
    /// starts the run (for tests that count allocations per thread, or for debugging).
    pub parallel_chips: bool,
}

/// Environment variable that sets [`MockConfig::default`]'s `busy_polls` (a number), so that
/// a whole test suite runs against a board that keeps the driver waiting.
pub const ENV_BUSY_POLLS: &str = "PROGRAPE_MOCK_BUSY_POLLS";
/// Environment variable that sets [`MockConfig::default`]'s `interrupts`: `msi`, `intx` or
/// `polling` (no interrupt), so that a whole test suite runs in that mode.
pub const ENV_INTERRUPTS: &str = "PROGRAPE_MOCK_INTERRUPTS";

impl Default for MockConfig {
    /// The seed board: MSI, no busy polls, unless [`ENV_BUSY_POLLS`] or [`ENV_INTERRUPTS`]
    /// say otherwise (a value that does not parse is ignored with a warning).
    fn default() -> Self {
        let mut cfg = MockConfig {
            board_id: 0x01_0001,
            interrupts: InterruptMode::Msi,
            timing: TimingModel::seed(),
            busy_polls: 0,
            iova_base: 0x10_0000,
            dma_mask_bits: 32,
            memlock_bytes: 64 << 20,
            parallel_chips: true,
        };
        cfg.apply_env(
            std::env::var(ENV_BUSY_POLLS).ok().as_deref(),
            std::env::var(ENV_INTERRUPTS).ok().as_deref(),
        );
        cfg
    }
}

impl MockConfig {
    /// Applies the values of [`ENV_BUSY_POLLS`] and [`ENV_INTERRUPTS`] (`None`: unset).
    /// Returns whether every value given was taken.
    pub fn apply_env(&mut self, busy_polls: Option<&str>, interrupts: Option<&str>) -> bool {
        let mut ok = true;
        if let Some(v) = busy_polls {
            match v.trim().parse::<u32>() {
                Ok(n) => self.busy_polls = n,
                Err(_) => {
                    tracing::warn!(value = v, "{ENV_BUSY_POLLS} is not a number; ignored");
                    ok = false;
                }
            }
        }
        if let Some(v) = interrupts {
            match v.trim().to_ascii_lowercase().as_str() {
                "msi" => self.interrupts = InterruptMode::Msi,
                "intx" => self.interrupts = InterruptMode::Intx,
                "polling" | "none" => self.interrupts = InterruptMode::Polling,
                _ => {
                    tracing::warn!(
                        value = v,
                        "{ENV_INTERRUPTS} is not msi, intx or polling; ignored"
                    );
                    ok = false;
                }
            }
        }
        ok
    }
}

/// Counters of the mock board, to check that nothing grows over many runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MockStats {
    /// DMA buffers mapped now.
    pub dma_buffers_live: usize,
    /// Bytes of DMA buffers mapped now.
    pub dma_bytes_mapped: u64,
    /// Most bytes of DMA buffers ever mapped at once.
    pub dma_bytes_mapped_peak: u64,
    /// DMA buffers allocated since the board was built.
    pub dma_allocs: u64,
    /// DMA buffers freed since the board was built.
    pub dma_frees: u64,
    /// Bytes the board holds for its own state (memories, scratch, fault list): the
    /// capacities of its buffers, which only grow when they reallocate.
    pub internal_bytes: usize,
    /// Runs started (that passed the checks).
    pub runs: u64,
    /// DMA blocks written to host memory.
    pub dma_blocks: u64,
    /// Bytes written by PIO (registers and windows).
    pub pio_bytes: u64,
    /// PIO transfers: each `write32`, `write64`, `write_burst` and `write_fifo` call that
    /// reached the board is one (each pays the model's per-transfer cost once).
    pub pio_transfers: u64,
    /// Bytes written to host memory by DMA.
    pub dma_bytes: u64,
    /// Waits for an interrupt that returned one.
    pub irq_wakeups: u64,
    /// Of those, wake-ups with no enabled interrupt pending (INTx re-signalled because it
    /// was unmasked before the status was acknowledged).
    pub irq_spurious: u64,
    /// Waits for an interrupt that timed out.
    pub irq_timeouts: u64,
}

/// An operation in flight.
#[derive(Debug, Clone, Copy)]
struct InFlight {
    /// Virtual time at which it finishes.
    done_at: f64,
    /// Status reads left that still see `BUSY`.
    polls_left: u32,
    /// It never finishes (an injected stuck busy bit).
    stuck: bool,
}

/// One compute chip.
struct Chip {
    engine: Box<dyn Engine>,
    init: bool,
    done: bool,
    crc_error: bool,
    count: u32,
    loader: Loader,
    identity: Option<Identity>,
    load_error: Option<String>,
    /// j-memory, `jwords` words per j-particle, packed.
    jmem: Vec<u32>,
    /// i-registers, `iwords` words per slot, packed.
    ireg: Vec<u32>,
    /// Results of the last run, `fwords` words per slot.
    results: Vec<u64>,
    nj: u32,
    ni: u32,
    /// Slots of this chip in the last run (0: idle).
    run_ni: usize,
}

impl Chip {
    /// Runs the engine on this chip's `run_ni` slots and `nj` j-particles (a chip with an
    /// identity), results into `results`.
    fn compute(&mut self) -> std::result::Result<(), EngineError> {
        let Some(id) = self.identity else {
            return Ok(());
        };
        let g = id.geometry;
        let (ni, nj) = (self.run_ni, self.nj as usize);
        let job = Job {
            geometry: g,
            ni,
            nj,
            i_words: &self.ireg[..ni * g.iwords()],
            j_words: &self.jmem[..nj * g.jwords()],
        };
        self.engine
            .compute(&job, &mut self.results[..ni * g.fwords()])
    }

    fn new(engine: Box<dyn Engine>) -> Self {
        Chip {
            engine,
            init: false,
            done: false,
            crc_error: false,
            count: 0,
            loader: Loader::new(),
            identity: None,
            load_error: None,
            jmem: vec![0; JMEM_MAX_DEPTH * JDIM],
            ireg: vec![0; MAX_SLOTS_PER_CHIP * IDIM],
            results: vec![0; MAX_SLOTS_PER_CHIP * FDIM],
            nj: 0,
            ni: 0,
            run_ni: 0,
        }
    }

    /// Back to unconfigured, memories cleared.
    fn unconfigure(&mut self) {
        self.init = false;
        self.done = false;
        self.crc_error = false;
        self.count = 0;
        self.loader.restart();
        self.identity = None;
        self.load_error = None;
        self.jmem.fill(0);
        self.ireg.fill(0);
        self.results.fill(0);
    }

    fn cfg_status(&self) -> CfgStatus {
        let mut s = CfgStatus::empty();
        s.set(CfgStatus::INIT, self.init);
        s.set(CfgStatus::DONE, self.done);
        s.set(CfgStatus::CRC_ERROR, self.crc_error);
        s
    }

    fn takes_data(&self) -> bool {
        self.init && !self.done && !self.crc_error
    }

    fn bytes(&self) -> usize {
        self.jmem.capacity() * 4
            + self.ireg.capacity() * 4
            + self.results.capacity() * 8
            + self.loader.payload.capacity()
    }
}

/// Everything behind the board's lock.
struct State {
    cfg: MockConfig,
    dma_space: SharedDma,
    chips: [Chip; NCHIP],
    faults: Faults,
    now: f64,
    scratch: u32,
    int_status: Irq,
    int_mask: Irq,
    irq_mode: Option<InterruptMode>,
    msi_pending: u64,
    /// INTx as vfio-pci delivers it: the host masks the line at each signal, and
    /// `Device::unmask_interrupt` unmasks it (signalling again at once if the line is
    /// still asserted).
    intx_masked: bool,
    /// INTx signals not yet taken by a wait (the eventfd's count).
    intx_signals: u64,
    irq_wakeups: u64,
    irq_spurious: u64,
    irq_timeouts: u64,
    pipe_status: PipeStatus,
    run: Option<InFlight>,
    run_pending_cycles: u64,
    /// Chips that failed during the run in flight (bit per chip).
    run_chip_faults: u8,
    run_cycles: u64,
    jmem_chipmask: u32,
    dma_addr_lo: u32,
    dma_addr_hi: u32,
    dma_len: u32,
    dma_seq: u32,
    dma_status: DmaStatus,
    dma_bytes: u32,
    dma: Option<InFlight>,
    dma_target: u64,
    dma_block_len: usize,
    dma_bus_error: bool,
    dma_block_seq: u32,
    last_seq: Option<u32>,
    payload: Vec<u64>,
    block: Vec<u8>,
    runs: u64,
    dma_blocks: u64,
    pio_bytes: u64,
    pio_transfers: u64,
    dma_bytes_total: u64,
}

/// The Bioler-3 in software. See the crate documentation for its semantics.
///
/// A `MockBoard` is a handle: clones share one board, so a test can hand one clone to the
/// driver (`Box<dyn Device>`) and keep another to inject faults and read the counters.
#[derive(Clone)]
pub struct MockBoard {
    state: Arc<Mutex<State>>,
    dma_space: SharedDma,
}

impl std::fmt::Debug for MockBoard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MockBoard")
            .field("stats", &self.stats())
            .finish_non_exhaustive()
    }
}

fn bar_len(bar: Bar) -> Option<u64> {
    match bar.0 {
        0 => Some(BAR0_SIZE),
        1 => Some(BAR1_SIZE),
        _ => None,
    }
}

impl MockBoard {
    /// A board whose chip `c` computes with `engine(c)`.
    pub fn new(
        cfg: MockConfig,
        mut engine: impl FnMut(usize) -> Box<dyn Engine>,
    ) -> std::result::Result<Self, MockError> {
        Self::with_engines(cfg, std::array::from_fn(&mut engine))
    }

    /// A board with the given engines, chip 0 first.
    pub fn with_engines(
        cfg: MockConfig,
        engines: [Box<dyn Engine>; NCHIP],
    ) -> std::result::Result<Self, MockError> {
        cfg.timing.validate()?;
        if !(12..=32).contains(&cfg.dma_mask_bits) {
            return Err(MockError::BadConfig {
                reason: format!(
                    "dma_mask_bits is {}, must be 12..=32 (the board is a 32-bit PCI master)",
                    cfg.dma_mask_bits
                ),
            });
        }
        let dma_space: SharedDma = Arc::new(Mutex::new(DmaSpace::new(
            cfg.iova_base,
            cfg.dma_mask_bits,
            cfg.memlock_bytes,
        )));
        let chips = engines.map(Chip::new);
        let state = State {
            cfg,
            dma_space: dma_space.clone(),
            chips,
            faults: Faults::default(),
            now: 0.0,
            scratch: 0,
            int_status: Irq::empty(),
            int_mask: Irq::empty(),
            irq_mode: None,
            msi_pending: 0,
            intx_masked: false,
            intx_signals: 0,
            irq_wakeups: 0,
            irq_spurious: 0,
            irq_timeouts: 0,
            pipe_status: PipeStatus::empty(),
            run: None,
            run_pending_cycles: 0,
            run_chip_faults: 0,
            run_cycles: 0,
            jmem_chipmask: 0xF,
            dma_addr_lo: 0,
            dma_addr_hi: 0,
            dma_len: 0,
            dma_seq: 0,
            dma_status: DmaStatus::empty(),
            dma_bytes: 0,
            dma: None,
            dma_target: 0,
            dma_block_len: 0,
            dma_bus_error: false,
            dma_block_seq: 0,
            last_seq: None,
            payload: Vec::with_capacity(MAX_PAYLOAD_WORDS),
            block: vec![0; regs::dma_block_len(MAX_PAYLOAD_WORDS)],
            runs: 0,
            dma_blocks: 0,
            pio_bytes: 0,
            pio_transfers: 0,
            dma_bytes_total: 0,
        };
        Ok(MockBoard {
            state: Arc::new(Mutex::new(state)),
            dma_space,
        })
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        // A panic inside an engine while the lock was held poisons it; the state is still
        // consistent register by register, so carry on with it.
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Simulated time since the board was built.
    pub fn elapsed(&self) -> Duration {
        // Saturates: waits with huge timeouts can push the clock past what Duration holds.
        Duration::try_from_secs_f64(self.elapsed_seconds()).unwrap_or(Duration::MAX)
    }

    /// Simulated time since the board was built, in seconds.
    pub fn elapsed_seconds(&self) -> f64 {
        self.lock().now
    }

    /// The timing model in use.
    pub fn timing(&self) -> TimingModel {
        self.lock().cfg.timing
    }

    /// Arms a fault (see [`Fault`] for the symptoms); arming an armed fault again replaces
    /// its persistence.
    pub fn inject(&self, fault: Fault, persistence: Persistence) {
        tracing::debug!(?fault, ?persistence, "mock board: fault armed");
        self.lock().faults.arm(fault, persistence);
    }

    /// Disarms every fault (a vanished board comes back as it was).
    pub fn clear_faults(&self) {
        self.lock().faults.clear();
    }

    /// The faults armed now.
    pub fn armed_faults(&self) -> Vec<(Fault, Persistence)> {
        self.lock().faults.list().to_vec()
    }

    /// Why the last configuration of chip `chip` failed (`CRC_ERROR`), if it did.
    pub fn load_error(&self, chip: usize) -> Option<String> {
        self.lock()
            .chips
            .get(chip)
            .and_then(|c| c.load_error.clone())
    }

    /// The design chip `chip` runs, if configured.
    pub fn identity(&self, chip: usize) -> Option<Identity> {
        self.lock().chips.get(chip).and_then(|c| c.identity)
    }

    /// The counters.
    pub fn stats(&self) -> MockStats {
        let st = self.lock();
        let space = dma::lock(&self.dma_space);
        MockStats {
            dma_buffers_live: space.live(),
            dma_bytes_mapped: space.mapped_bytes,
            dma_bytes_mapped_peak: space.peak_mapped_bytes,
            dma_allocs: space.allocs,
            dma_frees: space.frees,
            internal_bytes: st.chips.iter().map(Chip::bytes).sum::<usize>()
                + st.payload.capacity() * 8
                + st.block.capacity()
                + std::mem::size_of_val(st.faults.list()),
            runs: st.runs,
            dma_blocks: st.dma_blocks,
            pio_bytes: st.pio_bytes,
            pio_transfers: st.pio_transfers,
            dma_bytes: st.dma_bytes_total,
            irq_wakeups: st.irq_wakeups,
            irq_spurious: st.irq_spurious,
            irq_timeouts: st.irq_timeouts,
        }
    }

    /// Allocates a DMA buffer and returns it with its concrete type.
    pub fn alloc_dma_buffer(&self, size: usize) -> Result<MockDmaBuffer> {
        MockDmaBuffer::new(&self.dma_space, size)
    }
}

fn check(bar: Bar, offset: u64, width: u64) -> Result<()> {
    let len = bar_len(bar).ok_or(Error::NoSuchBar { bar: bar.0 })?;
    check_access(bar, offset, width, width, len)
}

impl Device for MockBoard {
    fn bar_size(&self, bar: Bar) -> Option<u64> {
        bar_len(bar)
    }

    fn read32(&self, bar: Bar, offset: u64) -> Result<u32> {
        check(bar, offset, 4)?;
        Ok(self.lock().read(bar, offset))
    }

    fn write32(&self, bar: Bar, offset: u64, value: u32) -> Result<()> {
        check(bar, offset, 4)?;
        let mut st = self.lock();
        if st.vanished() {
            return Ok(());
        }
        st.charge_pio(4, 4);
        st.write(bar, offset, value);
        Ok(())
    }

    fn read64(&self, bar: Bar, offset: u64) -> Result<u64> {
        check(bar, offset, 8)?;
        let mut st = self.lock();
        let lo = st.read(bar, offset);
        let hi = st.read(bar, offset + 4);
        Ok(u64::from(lo) | (u64::from(hi) << 32))
    }

    fn write64(&self, bar: Bar, offset: u64, value: u64) -> Result<()> {
        check(bar, offset, 8)?;
        let mut st = self.lock();
        if st.vanished() {
            return Ok(());
        }
        st.charge_pio(8, 8);
        st.write(bar, offset, value as u32);
        st.write(bar, offset + 4, (value >> 32) as u32);
        Ok(())
    }

    fn write_burst(&self, bar: Bar, offset: u64, words: &[u32]) -> Result<()> {
        let len = bar_len(bar).ok_or(Error::NoSuchBar { bar: bar.0 })?;
        let bytes = (words.len() as u64).saturating_mul(4);
        check_access(bar, offset, bytes, 4, len)?;
        let mut st = self.lock();
        if st.vanished() {
            return Ok(());
        }
        let access = st.cfg.timing.pio_access_bytes;
        st.charge_pio(words.len() * 4, access);
        for (k, &w) in words.iter().enumerate() {
            st.write(bar, offset + 4 * k as u64, w);
        }
        Ok(())
    }

    fn write_fifo(&self, bar: Bar, offset: u64, words: &[u32]) -> Result<()> {
        check(bar, offset, 4)?;
        let mut st = self.lock();
        if st.vanished() {
            return Ok(());
        }
        // One call is one transfer for the model (the host's cost), then one 32-bit store
        // per word into the one register.
        st.charge_pio(words.len() * 4, 4);
        for &w in words {
            st.write(bar, offset, w);
        }
        Ok(())
    }

    fn alloc_dma(&self, size: usize) -> Result<Box<dyn DmaBuffer>> {
        Ok(Box::new(self.alloc_dma_buffer(size)?))
    }

    fn enable_interrupts(&self) -> Result<InterruptMode> {
        let mut st = self.lock();
        let mode = st.cfg.interrupts;
        if mode != InterruptMode::Polling {
            st.irq_mode = Some(mode);
        }
        Ok(mode)
    }

    fn wait_interrupt(&self, timeout: Duration) -> Result<WaitOutcome> {
        let mut st = self.lock();
        let Some(mode) = st.irq_mode else {
            return Err(Error::InterruptsUnavailable {
                bdf: MOCK_BDF.to_string(),
            });
        };
        let timed_out = |st: &mut State| {
            st.now += timeout.as_secs_f64();
            st.irq_timeouts += 1;
            Ok(WaitOutcome::TimedOut)
        };
        if st.faults.is_persistent(Fault::Vanish) {
            return timed_out(&mut st);
        }
        if mode == InterruptMode::Intx && st.intx_signals > 0 && !st.intx_line() {
            // A signal whose cause was acknowledged already (INTx unmasked before the
            // acknowledge): the eventfd is readable, so the wait returns at once, before
            // anything in flight finishes.
            st.irq_wakeups += 1;
            st.irq_spurious += 1;
            let count = std::mem::take(&mut st.intx_signals);
            return Ok(WaitOutcome::Interrupt { count });
        }
        st.finish_in_flight();
        match mode {
            InterruptMode::Msi if st.msi_pending > 0 => {
                let count = std::mem::take(&mut st.msi_pending);
                st.irq_wakeups += 1;
                Ok(WaitOutcome::Interrupt { count })
            }
            InterruptMode::Intx if st.intx_signals > 0 => {
                st.msi_pending = 0;
                let count = std::mem::take(&mut st.intx_signals);
                st.irq_wakeups += 1;
                Ok(WaitOutcome::Interrupt { count })
            }
            _ => timed_out(&mut st),
        }
    }

    fn unmask_interrupt(&self) -> Result<()> {
        let mut st = self.lock();
        if st.irq_mode == Some(InterruptMode::Intx) {
            st.intx_masked = false;
            st.intx_update();
        }
        Ok(())
    }

    fn reset(&self) -> Result<ResetOutcome> {
        let mut st = self.lock();
        if st.faults.is_persistent(Fault::Vanish) {
            return Err(Error::Io {
                op: "resetting the device",
                bdf: MOCK_BDF.to_string(),
                source: io::Error::from_raw_os_error(libc::ENODEV),
            });
        }
        st.board_reset();
        Ok(ResetOutcome::Done)
    }
}

impl State {
    fn vanished(&self) -> bool {
        self.faults.is_persistent(Fault::Vanish)
    }

    /// Charges one PIO call of `bytes` bytes by stores of `access` bytes.
    fn charge_pio(&mut self, bytes: usize, access: usize) {
        self.now += self.cfg.timing.pio_seconds_at(bytes, access);
        self.pio_bytes += bytes as u64;
        self.pio_transfers += 1;
    }

    fn read(&mut self, bar: Bar, offset: u64) -> u32 {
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

    fn write(&mut self, bar: Bar, offset: u64, value: u32) {
        if bar.0 == 0 {
            self.write_reg(offset as u32, value);
        } else {
            self.write_window(offset, value);
        }
    }

    // ---- BAR0 ----

    fn read_reg(&mut self, offset: u32) -> u32 {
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
                self.board_status().bits()
            }
            Reg::INT_STATUS => self.int_status.bits(),
            Reg::INT_MASK => self.int_mask.bits(),
            Reg::PIPE_STATUS => {
                self.tick_run();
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

    fn read_chip_reg(&self, kind: ChipReg, c: usize) -> u32 {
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

    fn board_status(&self) -> BoardStatus {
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

    fn write_reg(&mut self, offset: u32, value: u32) {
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

    fn write_chip_reg(&mut self, kind: ChipReg, c: usize, value: u32) {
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

    fn raise(&mut self, irq: Irq) {
        let rising = irq & !self.int_status;
        self.int_status |= irq;
        if rising.intersects(self.int_mask) {
            self.msi_pending += 1;
        }
        self.intx_update();
    }

    /// Whether the INTx line is asserted: an enabled interrupt is pending.
    fn intx_line(&self) -> bool {
        self.int_status.intersects(self.int_mask)
    }

    /// An asserted, unmasked INTx line signals the host, which masks it.
    fn intx_update(&mut self) {
        if self.irq_mode == Some(InterruptMode::Intx) && !self.intx_masked && self.intx_line() {
            self.intx_signals += 1;
            self.intx_masked = true;
        }
    }

    // ---- resets ----

    fn reset_bits(&mut self, bits: ResetBits) {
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

    fn pipe_reset(&mut self) {
        self.run = None;
        self.pipe_status = PipeStatus::empty();
        self.run_chip_faults = 0;
        self.run_cycles = 0;
        for chip in &mut self.chips {
            chip.nj = 0;
            chip.ni = 0;
            chip.run_ni = 0;
        }
    }

    fn dma_reset(&mut self) {
        self.dma = None;
        self.dma_status = DmaStatus::empty();
        self.dma_addr_lo = 0;
        self.dma_addr_hi = 0;
        self.dma_len = 0;
        self.dma_seq = 0;
        self.dma_bytes = 0;
    }

    fn board_reset(&mut self) {
        tracing::debug!("mock board: board reset");
        self.pipe_reset();
        self.dma_reset();
        self.scratch = 0;
        self.int_status = Irq::empty();
        self.int_mask = Irq::empty();
        self.msi_pending = 0;
        self.jmem_chipmask = 0xF;
        for chip in &mut self.chips {
            chip.unconfigure();
        }
    }

    // ---- configuration ----

    fn prog(&mut self, c: usize) {
        let was_active = self.chips[c].run_ni > 0;
        let chip = &mut self.chips[c];
        chip.unconfigure();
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

    fn feed_config(&mut self, c: usize, word: u32) {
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

    fn config_failed(&mut self, c: usize, why: String) {
        tracing::warn!(chip = c, reason = %why, "mock chip: configuration failed (CRC_ERROR)");
        let chip = &mut self.chips[c];
        chip.crc_error = true;
        chip.init = false;
        chip.load_error = Some(why);
        self.raise(Irq::CFG_ERROR);
    }

    // ---- BAR1 ----

    fn read_window(&self, offset: u64) -> u32 {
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
    fn jmem_stride(&self) -> std::result::Result<Option<usize>, ()> {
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

    fn write_window(&mut self, offset: u64, value: u32) {
        match regs::decode_bar1(offset) {
            Some(Bar1Target::Jmem { index }) => {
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
                for (c, chip) in self.chips.iter_mut().enumerate() {
                    if self.jmem_chipmask & (1 << c) == 0 {
                        continue;
                    }
                    if let Some(g) = chip.identity.map(|id| id.geometry) {
                        // Packed: word index % JWORDS of j-particle index / JWORDS, which
                        // is how the chip stores its j-memory.
                        if index < g.jmem_depth() * g.jwords() {
                            chip.jmem[index] = value;
                        }
                    }
                }
            }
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

    // ---- runs ----

    fn start_run(&mut self) {
        if self.run.is_some() {
            tracing::warn!("mock board: PIPE_CTRL.RUN while a run is busy; ignored");
            return;
        }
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

    fn tick_run(&mut self) {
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

    fn complete_run(&mut self) {
        let Some(r) = self.run.take() else {
            return;
        };
        self.now = self.now.max(r.done_at);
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

    fn abort_run(&mut self) {
        if self.run.take().is_some() {
            tracing::debug!("mock board: run aborted");
            self.pipe_status.remove(PipeStatus::BUSY | PipeStatus::DONE);
            for chip in &mut self.chips {
                chip.run_ni = 0;
            }
        }
    }

    /// Finishes whatever is in flight and not stuck (a wait for an interrupt).
    fn finish_in_flight(&mut self) {
        if self.run.is_some_and(|r| !r.stuck) {
            self.complete_run();
        }
        if self.dma.is_some_and(|d| !d.stuck) {
            self.complete_dma();
        }
    }

    // ---- DMA ----

    fn start_dma(&mut self) {
        if self.dma.is_some() {
            tracing::warn!("mock board: DMA_CTRL.START while a DMA is busy; ignored");
            return;
        }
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

    fn tick_dma(&mut self) {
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

    fn complete_dma(&mut self) {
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

    fn abort_dma(&mut self) {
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
