//! Shared pieces of the protocol tests: mockall mocks of [`Device`] and [`DmaBuffer`]
//! (made here with `mock!`, so that the tests need no crate feature) and [`Script`], which
//! lays down the expected register traffic as one mockall [`Sequence`]: every access must
//! come in the scripted order with the scripted offset and value, an access that is not
//! scripted fails the test, and a scripted one that does not happen fails it when the
//! mocks are dropped.

#![allow(dead_code)]

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use mockall::{Sequence, mock};
use progrape_driver::TransportResult as Result;
use progrape_driver::board::{BAR0, BAR1, Board, BoardOptions, Design, Timeouts};
use progrape_driver::bus::{
    Bar, Device, DmaBuffer, InterruptMode, Iova, ResetOutcome, WaitOutcome,
};
use progrape_driver::regs::{self, CfgStatus, ChipGeometry, NCHIP, Reg, ResetBits};

mock! {
    /// A device whose every access is an expectation.
    pub Dev {}
    impl Device for Dev {
        fn bar_size(&self, bar: Bar) -> Option<u64>;
        fn read32(&self, bar: Bar, offset: u64) -> Result<u32>;
        fn write32(&self, bar: Bar, offset: u64, value: u32) -> Result<()>;
        fn read64(&self, bar: Bar, offset: u64) -> Result<u64>;
        fn write64(&self, bar: Bar, offset: u64, value: u64) -> Result<()>;
        fn write_burst(&self, bar: Bar, offset: u64, words: &[u32]) -> Result<()>;
        fn write_fifo(&self, bar: Bar, offset: u64, words: &[u32]) -> Result<()>;
        fn alloc_dma(&self, size: usize) -> Result<Box<dyn DmaBuffer>>;
        fn enable_interrupts(&self) -> Result<InterruptMode>;
        fn wait_interrupt(&self, timeout: Duration) -> Result<WaitOutcome>;
        fn unmask_interrupt(&self) -> Result<()>;
        fn reset(&self) -> Result<ResetOutcome>;
    }
}

mock! {
    /// A DMA buffer whose every copy is an expectation.
    pub Buf {}
    impl DmaBuffer for Buf {
        fn iova(&self) -> Iova;
        fn size(&self) -> usize;
        fn read(&self, offset: usize, out: &mut [u8]) -> Result<()>;
        fn write(&self, offset: usize, data: &[u8]) -> Result<()>;
    }
}

/// The gravity design of the seed: 16 pipelines, 4-word j- and i-particles, 3 results.
pub fn gravity(id: u64) -> Design {
    Design {
        id,
        geometry: ChipGeometry::new(16, 1, 16384, 4, 4, 3).expect("valid geometry"),
    }
}

/// A design whose particles fill the windows' whole stride (16 words), with a j-memory of
/// `depth` particles and 2 pipelines x 4 virtual pipelines.
pub fn wide(id: u64, depth: usize) -> Design {
    Design {
        id,
        geometry: ChipGeometry::new(2, 4, depth, 16, 16, 8).expect("valid geometry"),
    }
}

/// Short timeouts, polling, the default retry counts.
pub fn quick_options() -> BoardOptions {
    BoardOptions {
        interrupts: false,
        dma_retries: 3,
        config_retries: 1,
        timeouts: Timeouts {
            reset: Duration::from_millis(20),
            init: Duration::from_millis(20),
            done: Duration::from_millis(20),
            dma: Duration::from_millis(20),
            run_margin: Duration::from_millis(20),
        },
    }
}

/// A value of CAPS: 4 chips, and MSI when asked.
pub fn caps(msi: bool) -> u32 {
    4 | if msi { regs::Caps::MSI.bits() } else { 0 }
}

/// The expected traffic of a test, in order.
pub struct Script {
    /// The device mock.
    pub dev: MockDev,
    /// The order every expectation belongs to.
    pub seq: Sequence,
    buf: Option<MockBuf>,
    slot: Arc<Mutex<Option<MockBuf>>>,
    /// How many scripted accesses have happened (advanced by each one).
    pos: Arc<AtomicUsize>,
    /// How many scripted accesses there are so far.
    count: usize,
}

impl Default for Script {
    fn default() -> Self {
        Self::new()
    }
}

impl Script {
    /// An empty script.
    pub fn new() -> Self {
        Script {
            dev: MockDev::new(),
            seq: Sequence::new(),
            buf: None,
            slot: Arc::new(Mutex::new(None)),
            pos: Arc::new(AtomicUsize::new(0)),
            count: 0,
        }
    }

    /// A closure that marks one more scripted access as done.
    fn step(&mut self) -> impl Fn() + Send + 'static {
        self.count += 1;
        let pos = Arc::clone(&self.pos);
        move || {
            pos.fetch_add(1, Ordering::SeqCst);
        }
    }

    /// One read of `reg` returning `value`.
    pub fn read(&mut self, reg: Reg, value: u32) -> &mut Self {
        let off = u64::from(reg.offset());
        let step = self.step();
        self.dev
            .expect_read32()
            .withf(move |b, o| *b == BAR0 && *o == off)
            .times(1)
            .in_sequence(&mut self.seq)
            .return_once(move |_, _| {
                step();
                Ok(value)
            });
        self
    }

    /// One or more reads of `reg` returning `value`: a poll that does not end. mockall
    /// sequences take exact counts only, so the first read is in the sequence and the
    /// others are accepted only until the next scripted access happens.
    pub fn read_repeatedly(&mut self, reg: Reg, value: u32) -> &mut Self {
        self.read(reg, value);
        let off = u64::from(reg.offset());
        let (pos, at) = (Arc::clone(&self.pos), self.count);
        self.dev
            .expect_read32()
            .withf(move |b, o| *b == BAR0 && *o == off && pos.load(Ordering::SeqCst) == at)
            .times(0..)
            .returning(move |_, _| Ok(value));
        self
    }

    /// One write of `value` to `reg`.
    pub fn write(&mut self, reg: Reg, value: u32) -> &mut Self {
        let off = u64::from(reg.offset());
        let step = self.step();
        self.dev
            .expect_write32()
            .withf(move |b, o, v| *b == BAR0 && *o == off && *v == value)
            .times(1)
            .in_sequence(&mut self.seq)
            .return_once(move |_, _, _| {
                step();
                Ok(())
            });
        self
    }

    /// One PIO burst of exactly `words` at BAR1 offset `offset`.
    pub fn burst(&mut self, offset: u64, words: Vec<u32>) -> &mut Self {
        let step = self.step();
        self.dev
            .expect_write_burst()
            .withf(move |b, o, w| *b == BAR1 && *o == offset && w == words.as_slice())
            .times(1)
            .in_sequence(&mut self.seq)
            .return_once(move |_, _, _| {
                step();
                Ok(())
            });
        self
    }

    /// One FIFO write of exactly `words` to the BAR0 register `reg`.
    pub fn fifo(&mut self, reg: Reg, words: Vec<u32>) -> &mut Self {
        let off = u64::from(reg.offset());
        let step = self.step();
        self.dev
            .expect_write_fifo()
            .withf(move |b, o, w| *b == BAR0 && *o == off && w == words.as_slice())
            .times(1)
            .in_sequence(&mut self.seq)
            .return_once(move |_, _, _| {
                step();
                Ok(())
            });
        self
    }

    /// The design block reads of `chip` (9.1 step 5) reporting `d`.
    pub fn design_block(&mut self, chip: usize, d: &Design) -> &mut Self {
        let g = d.geometry;
        self.read(Reg::design_id_lo(chip).expect("chip"), d.id as u32)
            .read(Reg::design_id_hi(chip).expect("chip"), (d.id >> 32) as u32)
            .read(Reg::npipe(chip).expect("chip"), g.npipe() as u32)
            .read(Reg::nvmp(chip).expect("chip"), g.nvmp() as u32)
            .read(Reg::jmem_depth(chip).expect("chip"), g.jmem_depth() as u32)
            .read(Reg::jwords(chip).expect("chip"), g.jwords() as u32)
            .read(Reg::iwords(chip).expect("chip"), g.iwords() as u32)
            .read(Reg::fwords(chip).expect("chip"), g.fwords() as u32)
    }

    /// The identity and liveness checks of open (9.1 steps 1 to 4).
    pub fn board_checks(&mut self, caps: u32) -> &mut Self {
        self.read(Reg::ID, regs::ID_MAGIC)
            .read(Reg::VERSION, regs::VERSION)
            .read(Reg::BOARD_ID, 0x0001_002A)
            .read(Reg::CAPS, caps)
            .read(Reg::CLOCK_KHZ, 133_333)
            .write(Reg::SCRATCH, 0x5A5A_C3C3)
            .read(Reg::SCRATCH, 0x5A5A_C3C3)
            .write(Reg::SCRATCH, !0x5A5A_C3C3)
            .read(Reg::SCRATCH, !0x5A5A_C3C3)
    }

    /// What each chip reports (9.1 step 5).
    pub fn chips(&mut self, designs: &[Option<Design>; NCHIP]) -> &mut Self {
        for (chip, d) in designs.iter().enumerate() {
            let status = if d.is_some() {
                (CfgStatus::INIT | CfgStatus::DONE).bits()
            } else {
                0
            };
            self.read(Reg::cfg_status(chip).expect("chip"), status);
            if let Some(d) = d {
                self.design_block(chip, d);
            }
        }
        self
    }

    /// A reset through RESET that completes at the first poll.
    pub fn reset(&mut self, bits: ResetBits) -> &mut Self {
        self.write(Reg::RESET, bits.bits())
            .read(Reg::STATUS, 0)
            .read(Reg::ID, regs::ID_MAGIC)
    }

    /// The whole of a polling open with `designs` loaded.
    pub fn open_polling(&mut self, designs: &[Option<Design>; NCHIP]) -> &mut Self {
        self.board_checks(caps(false))
            .chips(designs)
            .reset(ResetBits::PIPE | ResetBits::DMA)
    }

    /// The status snapshot of 9.8 step 1.
    pub fn snapshot(&mut self) -> &mut Self {
        self.read(Reg::STATUS, 0)
            .read(Reg::PIPE_STATUS, 0)
            .read(Reg::DMA_STATUS, 0)
    }

    /// Recovery by a pipeline and DMA reset.
    pub fn recover_pipelines(&mut self) -> &mut Self {
        self.snapshot().reset(ResetBits::PIPE | ResetBits::DMA)
    }

    /// Recovery by a DMA-only reset (after a DMA failure: the results are kept).
    pub fn recover_dma(&mut self) -> &mut Self {
        self.snapshot().reset(ResetBits::DMA)
    }

    /// Recovery by a whole-board reset.
    pub fn recover_board(&mut self) -> &mut Self {
        self.snapshot().reset(ResetBits::BOARD)
    }

    /// One allocation of a DMA buffer of `size` bytes at `iova`; the buffer's copies are
    /// then scripted with [`Script::clear_header`] and [`Script::dma_copy`].
    pub fn alloc(&mut self, size: usize, iova: u64) -> &mut Self {
        self.hand_over();
        let mut buf = MockBuf::new();
        buf.expect_iova().return_const(Iova(iova));
        buf.expect_size().return_const(size);
        self.buf = Some(buf);
        self.slot = Arc::new(Mutex::new(None));
        let slot = Arc::clone(&self.slot);
        let step = self.step();
        self.dev
            .expect_alloc_dma()
            .withf(move |s| *s == size)
            .times(1)
            .in_sequence(&mut self.seq)
            .return_once(move |_| {
                step();
                let buf = slot.lock().ok().and_then(|mut s| s.take());
                match buf {
                    Some(b) => Ok(Box::new(b) as Box<dyn DmaBuffer>),
                    None => panic!("the script made no buffer"),
                }
            });
        self
    }

    /// The host clears the block header in the buffer before a DMA.
    pub fn clear_header(&mut self) -> &mut Self {
        let step = self.step();
        let Script { buf, seq, .. } = self;
        buf.as_mut()
            .expect("script alloc() before the buffer's copies")
            .expect_write()
            .withf(|off, data| {
                *off == 0 && data.len() == regs::DMA_HEADER_LEN && data.iter().all(|b| *b == 0)
            })
            .times(1)
            .in_sequence(seq)
            .return_once(move |_, _| {
                step();
                Ok(())
            });
        self
    }

    /// The host copies `block` (what the board wrote) out of the buffer.
    pub fn dma_copy(&mut self, block: Vec<u8>) -> &mut Self {
        let len = block.len();
        let step = self.step();
        let Script { buf, seq, .. } = self;
        buf.as_mut()
            .expect("script alloc() before the buffer's copies")
            .expect_read()
            .withf(move |off, out| *off == 0 && out.len() == len)
            .times(1)
            .in_sequence(seq)
            .return_once(move |_, out: &mut [u8]| {
                step();
                out.copy_from_slice(&block);
                Ok(())
            });
        self
    }

    /// The register side of one DMA request: address, length, sequence number, START.
    pub fn dma_start(&mut self, iova: u64, len: usize, seq: u32) -> &mut Self {
        self.write(Reg::DMA_ADDR_LO, iova as u32)
            .write(Reg::DMA_ADDR_HI, (iova >> 32) as u32)
            .write(Reg::DMA_LEN, len as u32)
            .write(Reg::DMA_SEQ, seq)
            .write(Reg::DMA_CTRL, regs::DmaCtrl::START.bits())
    }

    fn hand_over(&mut self) {
        if let Some(buf) = self.buf.take() {
            if let Ok(mut s) = self.slot.lock() {
                *s = Some(buf);
            }
        }
    }

    /// Opens a board on the scripted device.
    pub fn open(mut self, opts: BoardOptions) -> progrape_driver::Result<Board> {
        self.hand_over();
        Board::open(Box::new(self.dev), opts)
    }
}
