//! The register state machine of the board: [`MockBoard`].

use std::io;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use progrape_driver::bus::{
    Bar, Device, DmaBuffer, InterruptMode, ResetOutcome, WaitOutcome, check_access,
};
use progrape_driver::{TransportError, TransportResult};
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
    /// Whether the chips of a run whose engines do not batch ([`Engine::batches`])
    /// compute side by side, one thread each, as the board's chips do (the default);
    /// `false` runs them one after another on the thread that starts the run (for tests
    /// that count allocations per thread, or for debugging). Chips whose engines batch
    /// compute in one engine call, on the engine's threads; with `speculate` too, the next
    /// run computes in the background (see `speculate`), which `false` also turns off.
    pub parallel_chips: bool,
    /// Whether the mock computes two runs in one engine call where it can (the default):
    /// a run is computed when the host next looks at the board rather than at `RUN`, and
    /// if by then the host has written the next run's i-registers and counts (as it does
    /// when it overlaps its writes with a run), the engine computes that run too, over the
    /// same j-memory; its results wait for a `RUN` with exactly those inputs. With
    /// `parallel_chips`, and another chip configured with the design, that next run
    /// computes in the background instead, on one of two worker threads of the board,
    /// beside the run in flight and the host (each engine call on one thread,
    /// [`Engine::compute_batch_alone`]). The host sees the same registers, interrupts,
    /// DMA blocks and modelled times either way; only engines that batch
    /// ([`Engine::batches`]) take part.
    pub speculate: bool,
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
            speculate: true,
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
    /// Of those, runs whose results the engine had computed ahead, with the run before
    /// ([`MockConfig::speculate`]).
    pub runs_ahead: u64,
    /// Runs computed ahead that no `RUN` took (the host changed the inputs first).
    pub runs_ahead_missed: u64,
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
    /// The engine is lent to a background run (`engine` is a stand-in meanwhile).
    lent: bool,
    init: bool,
    done: bool,
    crc_error: bool,
    count: u32,
    loader: Loader,
    identity: Option<Identity>,
    load_error: Option<String>,
    /// j-memory, `jwords` words per j-particle, packed; shared with the runs computed in
    /// the background (`ahead.rs`), copied on write if one still holds it.
    jmem: Arc<Vec<u32>>,
    /// i-registers, `iwords` words per slot, packed.
    ireg: Vec<u32>,
    /// Results of the last run, `fwords` words per slot.
    results: Vec<u64>,
    nj: u32,
    ni: u32,
    /// Slots of this chip in the last run (0: idle).
    run_ni: usize,
    /// The i-registers a deferred run latched at `RUN` (`State::settle`).
    latched_i: Vec<u32>,
    /// The j generation: changes with every write to the j-memory and every
    /// reconfiguration, numbered board-wide so that two chips have the same one only
    /// when their j-memories hold the same words (chips filled by the same broadcasts).
    jgen: u64,
    /// The inputs of the run computed ahead (`MockConfig::speculate`), and its results.
    spec: Option<SpecKey>,
    spec_i: Vec<u32>,
    spec_results: Vec<u64>,
}

/// What a run computed ahead was computed from, per chip.
#[derive(Debug, Clone)]
struct SpecKey {
    ni: usize,
    nj: u32,
    jgen: u64,
    identity: Option<Identity>,
    /// The engine's error, if it failed this chip.
    error: Option<String>,
}

impl Chip {
    /// Whether the run just started on this chip has the inputs `key` and `i` (the
    /// i-registers a run was computed ahead from): the same slot count, and for a
    /// computing chip the same design, j count, j generation and i-registers.
    fn started_from(&self, key: &SpecKey, i: &[u32]) -> bool {
        if key.ni != self.run_ni {
            return false;
        }
        if key.ni == 0 {
            return true;
        }
        let Some(id) = self
            .identity
            .filter(|_| self.done && key.identity == self.identity)
        else {
            return false;
        };
        let n = key.ni * id.geometry.iwords();
        key.nj == self.nj && key.jgen == self.jgen && i[..n] == self.ireg[..n]
    }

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
            lent: false,
            init: false,
            done: false,
            crc_error: false,
            count: 0,
            loader: Loader::new(),
            identity: None,
            load_error: None,
            jmem: Arc::new(vec![0; JMEM_MAX_DEPTH * JDIM]),
            ireg: vec![0; MAX_SLOTS_PER_CHIP * IDIM],
            results: vec![0; MAX_SLOTS_PER_CHIP * FDIM],
            nj: 0,
            ni: 0,
            run_ni: 0,
            latched_i: vec![0; MAX_SLOTS_PER_CHIP * IDIM],
            jgen: 0,
            spec: None,
            spec_i: vec![0; MAX_SLOTS_PER_CHIP * IDIM],
            spec_results: vec![0; MAX_SLOTS_PER_CHIP * FDIM],
        }
    }

    /// Back to unconfigured, memories cleared, with the fresh j generation `jgen`.
    fn unconfigure(&mut self, jgen: u64) {
        self.init = false;
        self.done = false;
        self.crc_error = false;
        self.count = 0;
        self.loader.restart();
        self.identity = None;
        self.load_error = None;
        Arc::make_mut(&mut self.jmem).fill(0);
        self.jgen = jgen;
        self.ireg.fill(0);
        self.results.fill(0);
        self.spec = None;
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
        self.jmem.as_ref().capacity() * 4
            + self.ireg.capacity() * 4
            + self.results.capacity() * 8
            + self.latched_i.capacity() * 4
            + self.spec_i.capacity() * 4
            + self.spec_results.capacity() * 8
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
    /// When the last finished run finished on the modelled clock. The run's status bits
    /// may change before (a run with `busy_polls: 0` is done at once), but the clock moves
    /// there only when the host waits for the run ([`State::observe_run`]), so that PIO
    /// between starting a run and waiting for it overlaps the run, as on the board.
    run_done_at: f64,
    /// Chips that failed during the run in flight (bit per chip).
    run_chip_faults: u8,
    /// The next fresh j generation (`Chip::jgen`).
    jgen_next: u64,
    /// When the last run started on the modelled clock (at `RUN`, also for a run the mock
    /// computes later: see `State::settle`).
    run_started_at: f64,
    /// A run started but not computed yet (its cycles): see `State::settle`.
    deferred: Option<u64>,
    /// Whether the chips hold a run computed ahead (`Chip::spec`).
    spec_valid: bool,
    /// The next run, computed in the background since the host wrote it (`ahead.rs`).
    spec_bg: Option<ahead::Bg>,
    /// The run started, whose results the background computation of `spec_bg` gives (its
    /// cycles and the background computation).
    running_bg: Option<(u64, ahead::Bg)>,
    /// The threads that compute in the background (started at the first use).
    workers: ahead::Workers,
    runs_ahead: u64,
    runs_ahead_missed: u64,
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
        let mut chips = engines.map(Chip::new);
        for (c, chip) in chips.iter_mut().enumerate() {
            chip.jgen = c as u64;
        }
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
            run_done_at: 0.0,
            run_chip_faults: 0,
            jgen_next: NCHIP as u64,
            run_started_at: 0.0,
            deferred: None,
            spec_valid: false,
            spec_bg: None,
            running_bg: None,
            workers: ahead::Workers::default(),
            runs_ahead: 0,
            runs_ahead_missed: 0,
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

    /// The state, with a deferred run computed (`State::settle`): what every access but
    /// a write sees.
    fn lock(&self) -> MutexGuard<'_, State> {
        let mut st = self.lock_raw();
        st.settle();
        st
    }

    /// The state as it is (writes settle a deferred run themselves where they must).
    fn lock_raw(&self) -> MutexGuard<'_, State> {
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
        let mut st = self.lock();
        // A run computing in the background comes home first (its buffers are the board's).
        st.park_spec();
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
            runs_ahead: st.runs_ahead,
            runs_ahead_missed: st.runs_ahead_missed,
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
    pub fn alloc_dma_buffer(&self, size: usize) -> TransportResult<MockDmaBuffer> {
        MockDmaBuffer::new(&self.dma_space, size)
    }
}

fn check(bar: Bar, offset: u64, width: u64) -> TransportResult<()> {
    let len = bar_len(bar).ok_or(TransportError::NoSuchBar { bar: bar.0 })?;
    check_access(bar, offset, width, width, len)
}

impl Device for MockBoard {
    fn bar_size(&self, bar: Bar) -> Option<u64> {
        bar_len(bar)
    }

    fn read32(&self, bar: Bar, offset: u64) -> TransportResult<u32> {
        check(bar, offset, 4)?;
        Ok(self.lock().read(bar, offset))
    }

    fn write32(&self, bar: Bar, offset: u64, value: u32) -> TransportResult<()> {
        check(bar, offset, 4)?;
        let mut st = self.lock_raw();
        if st.vanished() {
            return Ok(());
        }
        st.charge_pio(4, 4);
        st.write(bar, offset, value);
        Ok(())
    }

    fn read64(&self, bar: Bar, offset: u64) -> TransportResult<u64> {
        check(bar, offset, 8)?;
        let mut st = self.lock();
        let lo = st.read(bar, offset);
        let hi = st.read(bar, offset + 4);
        Ok(u64::from(lo) | (u64::from(hi) << 32))
    }

    fn write64(&self, bar: Bar, offset: u64, value: u64) -> TransportResult<()> {
        check(bar, offset, 8)?;
        let mut st = self.lock_raw();
        if st.vanished() {
            return Ok(());
        }
        st.charge_pio(8, 8);
        st.write(bar, offset, value as u32);
        st.write(bar, offset + 4, (value >> 32) as u32);
        Ok(())
    }

    fn burst_path(&self, bar: Bar) -> Option<progrape_driver::bus::BurstPath> {
        bar_len(bar)?;
        Some(progrape_driver::bus::BurstPath::Modelled {
            access_bytes: self.lock().cfg.timing.pio_access_bytes,
        })
    }

    fn write_burst(&self, bar: Bar, offset: u64, words: &[u32]) -> TransportResult<()> {
        let len = bar_len(bar).ok_or(TransportError::NoSuchBar { bar: bar.0 })?;
        let bytes = (words.len() as u64).saturating_mul(4);
        check_access(bar, offset, bytes, 4, len)?;
        let mut st = self.lock_raw();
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

    fn write_fifo(&self, bar: Bar, offset: u64, words: &[u32]) -> TransportResult<()> {
        check(bar, offset, 4)?;
        let mut st = self.lock_raw();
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

    fn alloc_dma(&self, size: usize) -> TransportResult<Box<dyn DmaBuffer>> {
        Ok(Box::new(self.alloc_dma_buffer(size)?))
    }

    fn enable_interrupts(&self) -> TransportResult<InterruptMode> {
        let mut st = self.lock();
        let mode = st.cfg.interrupts;
        if mode != InterruptMode::Polling {
            st.irq_mode = Some(mode);
        }
        Ok(mode)
    }

    fn wait_interrupt(&self, timeout: Duration) -> TransportResult<WaitOutcome> {
        let mut st = self.lock();
        let Some(mode) = st.irq_mode else {
            return Err(TransportError::InterruptsUnavailable {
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
        st.observe_run();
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

    fn unmask_interrupt(&self) -> TransportResult<()> {
        let mut st = self.lock();
        if st.irq_mode == Some(InterruptMode::Intx) {
            st.intx_masked = false;
            st.intx_update();
        }
        Ok(())
    }

    fn reset(&self) -> TransportResult<ResetOutcome> {
        let mut st = self.lock();
        if st.faults.is_persistent(Fault::Vanish) {
            return Err(TransportError::Io {
                op: "resetting the device",
                bdf: MOCK_BDF.to_string(),
                source: io::Error::from_raw_os_error(libc::ENODEV),
            });
        }
        st.board_reset();
        Ok(ResetOutcome::Done)
    }
}

mod ahead;
mod engine_run;
mod registers;
mod windows;
