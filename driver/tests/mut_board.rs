//! Kills for the mutation audit of the board protocol (`driver/src/board/`; docs/testing.md):
//! the waits' timeouts. A run or a DMA that never finishes must be given up after a time
//! derived from the modelled transfer (interface text 9.5 step 2: "the modelled run time
//! (`NJ * NVMP + latency` clocks at `CLOCK_KHZ`) times a safety factor plus a fixed
//! margin"; 9.6 step 4: the DMA limit plus the modelled time), and the error must say how
//! long was waited. The protocol tests only checked that a stall is reported, so any
//! arithmetic of the timeouts passed them. Here the board waits on MSI and the scripted
//! device answers every wait with "timed out" at once, so a test takes no time whatever the
//! timeout, and the timeout the driver computed is read from [`Error::Stalled`].

mod protocol_support;

use std::time::Duration;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use progrape_driver::board::{BAR1, Board, Design, DmaFault, Recovery};
use progrape_driver::bus::{
    Bar, BurstPath, Device, DmaBuffer, InterruptMode, ResetOutcome, WaitOutcome,
};
use progrape_driver::regs::{
    self, ChipGeometry, DmaStatus, Irq, PipeCtrl, PipeStatus, Reg, ResetBits,
};
use progrape_driver::{Error, TransportError, TransportResult};
use protocol_support::{Script, caps, quick_options};

const IOVA: u64 = 0x10_0000;
const BUSY: u32 = PipeStatus::BUSY.bits();
const DONE: u32 = PipeStatus::DONE.bits();
/// `CLOCK_KHZ` as `Script::board_checks` reports it.
const CLOCK_HZ: f64 = 133_333_000.0;
/// The design on chip 0: 64 pipelines x 4 virtual pipelines (256 slots; `NJ * NVMP`
/// differs from `NJ + NVMP`), the largest j-memory (16 384 particles), 16-word particles,
/// 8 result words per slot.
fn design() -> Design {
    Design {
        id: 5,
        geometry: ChipGeometry::new(64, 4, 16_384, 16, 16, 8).expect("valid geometry"),
    }
}

/// Opens a board on MSI with `design()` on chip 0 alone; `then` scripts what follows.
fn open_msi(then: impl FnOnce(&mut Script)) -> Board {
    let mut s = Script::new();
    s.board_checks(caps(true))
        .chips(&[Some(design()), None, None, None]);
    s.dev
        .expect_enable_interrupts()
        .times(1)
        .in_sequence(&mut s.seq)
        .return_once(|| Ok(InterruptMode::Msi));
    s.reset(ResetBits::PIPE | ResetBits::DMA);
    then(&mut s);
    let mut opts = quick_options();
    opts.interrupts = true;
    let board = s.open(opts).expect("open");
    assert_eq!(board.interrupt_mode(), InterruptMode::Msi);
    board
}

/// One wait on the interrupt that ends without one.
fn no_interrupt(s: &mut Script) {
    s.dev
        .expect_wait_interrupt()
        .times(1)
        .in_sequence(&mut s.seq)
        .return_once(|_| Ok(WaitOutcome::TimedOut));
}

/// One wait on the interrupt that gets one, acknowledged and unmasked.
fn interrupt(s: &mut Script, irq: Irq) {
    s.dev
        .expect_wait_interrupt()
        .times(1)
        .in_sequence(&mut s.seq)
        .return_once(|_| Ok(WaitOutcome::Interrupt { count: 1 }));
    s.read(Reg::INT_STATUS, irq.bits())
        .write(Reg::INT_STATUS, irq.bits());
    s.dev
        .expect_unmask_interrupt()
        .times(1)
        .in_sequence(&mut s.seq)
        .return_once(|| Ok(()));
}

/// The interrupt sources the first run enables.
fn irq_mask(s: &mut Script) {
    s.write(Reg::INT_STATUS, Irq::all().bits()).write(
        Reg::INT_MASK,
        (Irq::RUN_DONE | Irq::DMA_DONE | Irq::ERROR).bits(),
    );
}

/// The stall's timeout, after checking what else it says.
fn stalled(err: &Error, register: &str, value: u32, recovery: Recovery) -> Duration {
    match err {
        Error::Stalled {
            timeout,
            register: r,
            value: v,
            recovery: rc,
            ..
        } => {
            assert_eq!(r, register, "{err}");
            assert_eq!(*v, value, "{err}");
            assert_eq!(*rc, recovery, "{err}");
            *timeout
        }
        other => panic!("expected a stall, got {other:?}"),
    }
}

/// Two runs that never finish, with 1 000 and 16 000 j-particles. The run's modelled
/// length is `NJ * NVMP` clocks plus a pipeline latency allowance; the timeout is that times
/// a safety factor plus the margin (`quick_options`: 20 ms). The difference of the two
/// timeouts is the factor times the 15 000 x 4 extra clocks (the allowance cancels): the
/// factor must be a real safety factor (2 to 8; the driver documents 4). Then the allowance
/// from the first timeout must be some latency (1 to 10^6 clocks; the seed's pipelines
/// have tens to hundreds of stages).
#[test]
fn a_run_timeout_is_the_modelled_run_times_a_safety_factor_plus_the_margin() {
    let (nj1, nj2) = (1_000u32, 16_000u32);
    let mut board = open_msi(|s| {
        s.write(Reg::ni(0).expect("chip"), 1)
            .write(Reg::nj(0).expect("chip"), nj1);
        irq_mask(s);
        s.write(Reg::PIPE_CTRL, PipeCtrl::RUN.bits());
        no_interrupt(s);
        s.read(Reg::PIPE_STATUS, BUSY).recover_pipelines();
        s.write(Reg::ni(0).expect("chip"), 1)
            .write(Reg::nj(0).expect("chip"), nj2)
            .write(Reg::PIPE_CTRL, PipeCtrl::RUN.bits());
        no_interrupt(s);
        s.read(Reg::PIPE_STATUS, BUSY).recover_pipelines();
    });
    let mut timeouts = Vec::new();
    for nj in [nj1, nj2] {
        board.set_ni(0, 1).expect("ni");
        board.set_nj(0b0001, nj as usize).expect("nj");
        let err = board.run().expect_err("never finishes");
        timeouts.push(stalled(
            &err,
            "PIPE_STATUS@0x204",
            BUSY,
            Recovery::Pipelines,
        ));
    }
    let margin = quick_options().timeouts.run_margin;
    let nvmp = design().geometry.nvmp() as f64;
    assert_eq!(nvmp, 4.0);
    let extra = timeouts[1].as_secs_f64() - timeouts[0].as_secs_f64();
    let factor = extra / (f64::from(nj2 - nj1) * nvmp / CLOCK_HZ);
    assert!(
        (2.0..=8.0).contains(&factor),
        "run timeouts {timeouts:?}: {extra:e} s for 60 000 more clocks is a factor {factor} \
         of the modelled time, not a safety factor of 2 to 8"
    );
    let first = timeouts[0]
        .checked_sub(margin)
        .unwrap_or_else(|| panic!("run timeout {:?} below the margin {margin:?}", timeouts[0]));
    let latency = first.as_secs_f64() / factor * CLOCK_HZ - f64::from(nj1) * nvmp;
    assert!(
        (1.0..=1e6).contains(&latency),
        "run timeout {:?}: a latency allowance of {latency} clocks",
        timeouts[0]
    );
}

/// A result DMA that never finishes is given up after the DMA limit plus (a safety factor
/// times) the modelled transfer of the block (`regs::timing::dma_seconds`), here a block of
/// 256 slots x 8 words, 16 KiB: at least the limit plus the model, at most the limit plus 8
/// times the model.
#[test]
fn a_dma_timeout_is_the_limit_plus_the_modelled_transfer() {
    let slots = 256u32;
    let words = slots as usize * 8;
    let len = regs::dma_block_len(words);
    let size = len.div_ceil(4096) * 4096;
    let mut board = open_msi(|s| {
        s.write(Reg::ni(0).expect("chip"), slots)
            .write(Reg::nj(0).expect("chip"), 10);
        irq_mask(s);
        s.write(Reg::PIPE_CTRL, PipeCtrl::RUN.bits());
        interrupt(s, Irq::RUN_DONE);
        s.read(Reg::PIPE_STATUS, DONE)
            .alloc(size, IOVA)
            .clear_header()
            .dma_start(IOVA, len, 1);
        no_interrupt(s);
        s.read(Reg::DMA_STATUS, DmaStatus::BUSY.bits())
            .recover_dma();
    });
    board.set_ni(0, slots as usize).expect("ni");
    board.set_nj(0b0001, 10).expect("nj");
    board.run().expect("run");
    let mut out = vec![7u64; words];
    let err = board.read_results(&mut out).expect_err("never finishes");
    let timeout = stalled(
        &err,
        "DMA_STATUS@0x314",
        DmaStatus::BUSY.bits(),
        Recovery::Dma,
    );
    assert!(
        out.iter().all(|&w| w == 7),
        "the caller's buffer was written"
    );
    let limit = quick_options().timeouts.dma.as_secs_f64();
    let model = regs::timing::dma_seconds(len);
    assert!(model > 1e-5, "the model of {len} bytes: {model} s");
    let t = timeout.as_secs_f64();
    assert!(
        t >= limit + model * 0.999 && t <= limit + 8.0 * model,
        "DMA timeout {timeout:?} for {len} bytes: not the limit {limit} s plus 1 to 8 times \
         the modelled {model:e} s"
    );
}

/// A result block of exactly the DMA buffer's size (4096 bytes: 127 slots of 4 words) fits
/// the buffer: the next read reuses it instead of allocating again (every allocation pins
/// and maps pages; the protocol tests' blocks were all smaller than the buffer).
#[test]
fn a_block_of_exactly_the_buffer_size_reuses_the_buffer() {
    let d = Design {
        id: 6,
        geometry: ChipGeometry::new(64, 4, 1024, 16, 16, 4).expect("valid geometry"),
    };
    let slots = 127u32;
    let payload: Vec<u64> = (0..u64::from(slots) * 4).map(|k| k * 7 + 1).collect();
    let len = regs::dma_block_len(payload.len());
    assert_eq!(len, 4096);
    let block = |seq: u32| {
        let mut b = vec![0u8; len];
        regs::write_dma_block(&mut b, seq, DONE, slots, &payload).expect("fits");
        b
    };
    let mut s = Script::new();
    s.open_polling(&[Some(d), None, None, None])
        .write(Reg::ni(0).expect("chip"), slots)
        .write(Reg::nj(0).expect("chip"), 10)
        .write(Reg::PIPE_CTRL, PipeCtrl::RUN.bits())
        .read(Reg::PIPE_STATUS, DONE)
        .alloc(4096, IOVA);
    for seq in 1..=2 {
        s.clear_header()
            .dma_start(IOVA, len, seq)
            .read(Reg::DMA_STATUS, DmaStatus::DONE.bits())
            .read(Reg::DMA_BYTES, len as u32)
            .dma_copy(block(seq));
    }
    let mut board = s.open(quick_options()).expect("open");
    board.set_ni(0, slots as usize).expect("ni");
    board.set_nj(0b0001, 10).expect("nj");
    board.run().expect("run");
    for _ in 0..2 {
        let mut out = vec![0u64; payload.len()];
        assert_eq!(
            board.read_results(&mut out).expect("results"),
            payload.len()
        );
        assert_eq!(out, payload);
    }
}

/// A block whose header counts other results than the run had (here 1 instead of 2: a
/// block of another run's shape that happens to carry as many words) is never data: every
/// attempt is refused with `DmaFault::Results`, then the DMA alone is reset, and the
/// caller's buffer is left as it was. (The protocol tests' blocks always carried the right
/// count, so accepting any count passed them.)
#[test]
fn a_block_with_another_result_count_is_refused() {
    let d = protocol_support::gravity(1);
    let payload: [u64; 6] = [11, 12, 13, 21, 22, 23];
    let len = regs::dma_block_len(payload.len());
    let mut s = Script::new();
    s.open_polling(&[Some(d), None, None, None])
        .write(Reg::ni(0).expect("chip"), 2)
        .write(Reg::nj(0).expect("chip"), 10)
        .write(Reg::PIPE_CTRL, PipeCtrl::RUN.bits())
        .read(Reg::PIPE_STATUS, DONE)
        .alloc(4096, IOVA);
    for seq in 1..=4 {
        let mut b = vec![0u8; len];
        regs::write_dma_block(&mut b, seq, DONE, 1, &payload).expect("fits");
        s.clear_header()
            .dma_start(IOVA, len, seq)
            .read(Reg::DMA_STATUS, DmaStatus::DONE.bits())
            .read(Reg::DMA_BYTES, len as u32)
            .dma_copy(b);
    }
    s.recover_dma();
    let mut board = s.open(quick_options()).expect("open");
    board.set_ni(0, 2).expect("ni");
    board.set_nj(0b0001, 10).expect("nj");
    board.run().expect("run");
    let mut out = [7u64; 6];
    let err = board.read_results(&mut out).expect_err("refused");
    match &err {
        Error::ResultsRefused {
            attempts,
            last,
            recovery,
        } => {
            assert_eq!(*attempts, 4, "{err}");
            assert!(
                matches!(
                    last,
                    DmaFault::Results {
                        found: 1,
                        expected: 2
                    }
                ),
                "{last:?}"
            );
            assert_eq!(*recovery, Recovery::Dma, "{err}");
        }
        other => panic!("expected a refusal, got {other:?}"),
    }
    assert_eq!(out, [7; 6], "nothing of a refused block reaches the caller");
}

/// The j count may be exactly the j-memory's depth (every particle the memory holds; 16 384
/// for the gravity design), and one more is refused before any register is written. The
/// protocol tests set counts well below the depth and refused only depth + 1, so refusing
/// the full memory too (`nj > depth` -> `nj >= depth` in `set_nj`) passed them.
#[test]
fn a_j_count_of_exactly_the_memory_depth_is_accepted() {
    let d = protocol_support::gravity(3);
    let depth = d.geometry.jmem_depth();
    assert_eq!(depth, 16_384);
    let mut s = Script::new();
    s.open_polling(&[Some(d), Some(d), None, None])
        .write(Reg::nj(0).expect("chip"), depth as u32)
        .write(Reg::nj(1).expect("chip"), depth as u32);
    let mut board = s.open(quick_options()).expect("open");
    board.set_nj(0b0011, depth).expect("the whole j-memory");
    let err = board
        .set_nj(0b0011, depth + 1)
        .expect_err("one past the memory");
    assert!(
        matches!(
            err,
            Error::TooManyParticles {
                what: "j-particles",
                count: 16_385,
                max: 16_384
            }
        ),
        "{err:?}"
    );
}

/// `run_in_progress` says whether a run was started and not yet waited for: false after
/// open, true between `start_run` and `wait_run`, false again after it (the runtime's
/// double buffering asks it before writing the next j-particles). No protocol test asked.
#[test]
fn run_in_progress_is_true_from_start_run_to_wait_run() {
    let d = protocol_support::gravity(4);
    let mut s = Script::new();
    s.open_polling(&[Some(d), None, None, None])
        .write(Reg::ni(0).expect("chip"), 1)
        .write(Reg::nj(0).expect("chip"), 10)
        .write(Reg::PIPE_CTRL, PipeCtrl::RUN.bits())
        .read(Reg::PIPE_STATUS, DONE);
    let mut board = s.open(quick_options()).expect("open");
    assert!(!board.run_in_progress(), "after open");
    board.set_ni(0, 1).expect("ni");
    board.set_nj(0b0001, 10).expect("nj");
    board.start_run().expect("start");
    assert!(board.run_in_progress(), "after start_run");
    board.wait_run().expect("wait");
    assert!(!board.run_in_progress(), "after wait_run");
}

/// The scripted device, with a burst path for the windows' BAR if `path` is set, and a flag
/// raised when it is dropped (the board released it).
struct Wrapped {
    dev: protocol_support::MockDev,
    path: Option<BurstPath>,
    dropped: Arc<AtomicBool>,
}

impl Wrapped {
    fn new(s: &mut Script) -> (Wrapped, Arc<AtomicBool>) {
        let dropped = Arc::new(AtomicBool::new(false));
        let w = Wrapped {
            dev: std::mem::take(&mut s.dev),
            path: None,
            dropped: Arc::clone(&dropped),
        };
        (w, dropped)
    }
}

impl Drop for Wrapped {
    fn drop(&mut self) {
        self.dropped.store(true, Ordering::SeqCst);
    }
}

impl Device for Wrapped {
    fn bar_size(&self, bar: Bar) -> Option<u64> {
        self.dev.bar_size(bar)
    }
    fn read32(&self, bar: Bar, off: u64) -> TransportResult<u32> {
        self.dev.read32(bar, off)
    }
    fn write32(&self, bar: Bar, off: u64, v: u32) -> TransportResult<()> {
        self.dev.write32(bar, off, v)
    }
    fn read64(&self, bar: Bar, off: u64) -> TransportResult<u64> {
        self.dev.read64(bar, off)
    }
    fn write64(&self, bar: Bar, off: u64, v: u64) -> TransportResult<()> {
        self.dev.write64(bar, off, v)
    }
    fn write_burst(&self, bar: Bar, off: u64, w: &[u32]) -> TransportResult<()> {
        self.dev.write_burst(bar, off, w)
    }
    fn alloc_dma(&self, size: usize) -> TransportResult<Box<dyn DmaBuffer>> {
        self.dev.alloc_dma(size)
    }
    fn enable_interrupts(&self) -> TransportResult<InterruptMode> {
        self.dev.enable_interrupts()
    }
    fn wait_interrupt(&self, t: Duration) -> TransportResult<WaitOutcome> {
        self.dev.wait_interrupt(t)
    }
    fn reset(&self) -> TransportResult<ResetOutcome> {
        self.dev.reset()
    }
    fn burst_path(&self, bar: Bar) -> Option<BurstPath> {
        if bar == BAR1 { self.path.clone() } else { None }
    }
}

/// `Board::burst_path` reports the device's path for the windows' BAR (BAR1), which
/// `progrape-ctl` prints and the benchmarks record. The protocol tests' mock has none.
#[test]
fn burst_path_is_the_devices_path_for_the_windows() {
    let mut s = Script::new();
    s.open_polling(&[None; 4]);
    let (mut dev, _) = Wrapped::new(&mut s);
    dev.path = Some(BurstPath::Uncached);
    let board = Board::open(Box::new(dev), quick_options()).expect("open");
    assert_eq!(board.burst_path(), Some(BurstPath::Uncached));
}

/// `reopen_with` releases the old device FIRST (Linux lets a process open a VFIO group once,
/// so opening before releasing fails on a real board), then opens the new one and takes
/// what it reports; if opening fails, the board stays released and says so on every call.
/// No driver test called it.
#[test]
fn reopen_releases_the_old_device_before_opening_the_new_one() {
    let (d1, d2) = (
        protocol_support::gravity(0x10),
        protocol_support::gravity(0x20),
    );
    let mut s1 = Script::new();
    s1.open_polling(&[Some(d1), None, None, None]);
    let (old, old_dropped) = Wrapped::new(&mut s1);
    let mut board = Board::open(Box::new(old), quick_options()).expect("open");
    assert_eq!(board.designs()[0], Some(d1));
    let mut s2 = Script::new();
    s2.open_polling(&[None, Some(d2), None, None]);
    let (new, new_dropped) = Wrapped::new(&mut s2);
    board
        .reopen_with(|| {
            assert!(
                old_dropped.load(Ordering::SeqCst),
                "the old device is still open while the new one is opened"
            );
            Ok::<_, progrape_driver::Error>(Box::new(new) as Box<dyn Device>)
        })
        .expect("reopen");
    assert!(!new_dropped.load(Ordering::SeqCst));
    assert_eq!(board.designs(), &[None, Some(d2), None, None]);
    // A failed reopen leaves the board released: the next call says it is closed.
    let err = board
        .reopen_with(|| {
            Err::<Box<dyn Device>, _>(progrape_driver::Error::from(TransportError::BoardClosed))
        })
        .expect_err("the open fails");
    assert!(
        matches!(err, Error::Transport(TransportError::BoardClosed)),
        "{err:?}"
    );
    assert!(
        new_dropped.load(Ordering::SeqCst),
        "the device was not released"
    );
    assert_eq!(
        board.designs(),
        &[None; 4],
        "a released board knows no designs"
    );
    let err = board.set_ni(1, 1).expect_err("closed");
    assert!(matches!(err, Error::NotConfigured { chip: 1 }), "{err:?}");
    let err = board.last_run_cycles().expect_err("closed");
    assert!(
        matches!(err, Error::Transport(TransportError::BoardClosed)),
        "{err:?}"
    );
}

/// Interrupts are enabled only when the options ask for them AND the board offers them:
/// with `interrupts: false` a board with MSI is polled and `enable_interrupts` is never
/// called (the scripted device would fail the test), and with `interrupts: true` a board
/// without MSI or maskable INTx is polled too. The protocol tests opened MSI boards with
/// interrupts asked, and polling boards without, so `&&` -> `||` passed them.
#[test]
fn interrupts_need_both_the_option_and_the_board() {
    let mut s = Script::new();
    s.board_checks(caps(true))
        .chips(&[None; 4])
        .reset(ResetBits::PIPE | ResetBits::DMA);
    let board = s.open(quick_options()).expect("open");
    assert_eq!(board.interrupt_mode(), InterruptMode::Polling);
    let mut s = Script::new();
    s.board_checks(caps(false))
        .chips(&[None; 4])
        .reset(ResetBits::PIPE | ResetBits::DMA);
    let mut opts = quick_options();
    opts.interrupts = true;
    let board = s.open(opts).expect("open");
    assert_eq!(board.interrupt_mode(), InterruptMode::Polling);
}

/// The board's `Debug` form names what it holds (the runtime logs it).
#[test]
fn the_debug_form_names_the_board_state() {
    let d = protocol_support::gravity(0x31);
    let mut s = Script::new();
    s.open_polling(&[Some(d), None, None, None]);
    let board = s.open(quick_options()).expect("open");
    let text = format!("{board:?}");
    for want in [
        "Board",
        "info",
        "designs",
        "jmem_depth: 16384",
        "nj",
        "ni",
        "seq",
        "133333",
    ] {
        assert!(text.contains(want), "{want:?} not in {text}");
    }
}

/// A run must end with DONE and no error bit (interface text 9.5 step 3): an error bit
/// beside DONE (a chip that faulted while the others finished) and a run that ended
/// without DONE (BUSY clear, nothing else) both fail with the status and a pipeline reset.
/// The protocol tests' failing runs had an error bit and no DONE, so requiring both
/// conditions at once (`||` -> `&&` in `wait_run`) passed them.
#[test]
fn a_run_must_end_with_done_and_no_error_bit() {
    let d = protocol_support::gravity(4);
    let statuses = [DONE | PipeStatus::ERR_CHIP2.bits(), 0];
    let mut s = Script::new();
    s.open_polling(&[Some(d), None, None, None]);
    for status in statuses {
        s.write(Reg::ni(0).expect("chip"), 1)
            .write(Reg::nj(0).expect("chip"), 10)
            .write(Reg::PIPE_CTRL, PipeCtrl::RUN.bits())
            .read(Reg::PIPE_STATUS, status)
            .recover_pipelines();
    }
    let mut board = s.open(quick_options()).expect("open");
    for want in statuses {
        board.set_ni(0, 1).expect("ni");
        board.set_nj(0b0001, 10).expect("nj");
        let err = board.run().expect_err("not a good end");
        assert!(
            matches!(
                err,
                Error::RunFailed {
                    status,
                    recovery: Recovery::Pipelines
                } if status == want
            ),
            "status {want:#x}: {err:?}"
        );
    }
}

/// A poll backs off: the pause between reads starts at 1 µs and doubles up to 1 ms, so a
/// reset that never completes within the 20 ms limit reads STATUS at most about 10 + 20
/// times (sleeps last at least as long as asked, so a loaded machine reads fewer). A pause
/// that shrank instead (`pause * 2` -> `pause / 2` in `wait_bits`) spins on the register,
/// thousands of reads over the bus for one timeout, with the same outcome: only the count
/// tells.
#[test]
fn a_poll_backs_off_to_a_millisecond_between_reads() {
    let reads = Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let mut s = Script::new();
    s.open_polling(&[None; 4])
        .write(Reg::RESET, ResetBits::DMA.bits());
    let status = u64::from(Reg::STATUS.offset());
    let busy = regs::BoardStatus::RESET_BUSY.bits();
    let n = Arc::clone(&reads);
    s.dev
        .expect_read32()
        .withf(move |b, o| *b == progrape_driver::board::BAR0 && *o == status)
        .times(1..)
        .returning(move |_, _| {
            n.fetch_add(1, Ordering::SeqCst);
            Ok(busy)
        });
    let mut board = s.open(quick_options()).expect("open");
    let err = board.reset(ResetBits::DMA).expect_err("never completes");
    assert!(matches!(err, Error::ResetFailed { .. }), "{err:?}");
    let n = reads.load(Ordering::SeqCst);
    assert!(
        (2..=40).contains(&n),
        "{n} reads of STATUS in a 20 ms wait: not a poll that backs off to 1 ms"
    );
}

/// On MSI, a wait whose interrupt never comes reads the register once more at the
/// deadline: a run that finished without signalling (a lost interrupt) is done, with a
/// warning, not a stall. The protocol tests' timed-out waits always read BUSY, so never
/// taking that exit (`v & busy == 0` -> `v | busy == 0`) passed them.
#[test]
fn a_run_done_without_an_interrupt_is_done() {
    let mut board = open_msi(|s| {
        s.write(Reg::ni(0).expect("chip"), 1)
            .write(Reg::nj(0).expect("chip"), 10);
        irq_mask(s);
        s.write(Reg::PIPE_CTRL, PipeCtrl::RUN.bits());
        no_interrupt(s);
        s.read(Reg::PIPE_STATUS, DONE);
    });
    board.set_ni(0, 1).expect("ni");
    board.set_nj(0b0001, 10).expect("nj");
    board.run().expect("done, the interrupt lost");
    assert!(!board.run_in_progress());
}
