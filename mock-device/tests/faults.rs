//! Each injected fault produces its documented symptom, once or persistently.

mod common;

use std::time::Duration;

use common::*;
use progrape_driver::TransportError;
use progrape_driver::bus::{Device, DmaBuffer, WaitOutcome, poll32};
use progrape_iface::{
    self as regs, BoardStatus, CfgStatus, DmaBlockError, DmaCtrl, DmaStatus, Irq, PipeCtrl,
    PipeStatus, Reg, ResetBits,
};
use progrape_mock::{Fault, MockBoard, MockConfig, Persistence};

/// A board with results ready: chip 0 has 2 i-particles (6 result words).
fn ready() -> (MockBoard, Vec<u64>) {
    let b = board(MockConfig::default());
    let d = TestDesign::small();
    let js = particles(11, 9, d.jwords as usize);
    let is = loaded(&b, &d, &js, &[2, 0, 0, 0]);
    assert_eq!(run(&b), PipeStatus::DONE);
    let want = expected(&js, &is[0], &d);
    (b, want)
}

const WORDS: usize = 6;

fn zeroed(buf: &dyn DmaBuffer) -> bool {
    let mut bytes = vec![0u8; buf.size()];
    buf.read(0, &mut bytes).expect("read");
    bytes.iter().all(|&x| x == 0)
}

#[test]
fn dma_error_once_and_always() {
    let (b, want) = ready();
    let buf = b.alloc_dma(4096).expect("buffer");
    b.inject(Fault::DmaError, Persistence::Once);
    assert_eq!(start_dma(&b, buf.as_ref(), 1), DmaStatus::ERR_BUS);
    assert!(zeroed(buf.as_ref()), "a bus abort writes nothing");
    assert!(Irq::from_bits_retain(r(&b, Reg::INT_STATUS)).contains(Irq::ERROR));
    assert!(BoardStatus::from_bits_retain(r(&b, Reg::STATUS)).contains(BoardStatus::ERROR));
    assert!(b.armed_faults().is_empty(), "one-shot fault disarmed");
    assert_eq!(start_dma(&b, buf.as_ref(), 2), DmaStatus::DONE);
    assert_eq!(read_block(buf.as_ref(), 2, WORDS).expect("retry"), want);

    b.inject(Fault::DmaError, Persistence::Always);
    for seq in 3..6 {
        assert_eq!(start_dma(&b, buf.as_ref(), seq), DmaStatus::ERR_BUS);
    }
    assert!(matches!(
        read_block(buf.as_ref(), 5, WORDS),
        Err(DmaBlockError::Stale { found: 2, .. })
    ));
    b.clear_faults();
    assert_eq!(start_dma(&b, buf.as_ref(), 6), DmaStatus::DONE);
}

#[test]
fn torn_block_fails_its_crc() {
    let (b, want) = ready();
    let buf = b.alloc_dma(4096).expect("buffer");
    b.inject(Fault::TornBlock, Persistence::Once);
    assert_eq!(
        start_dma(&b, buf.as_ref(), 1),
        DmaStatus::DONE,
        "the DMA itself succeeds"
    );
    assert!(matches!(
        read_block(buf.as_ref(), 1, WORDS),
        Err(DmaBlockError::Checksum { seq: 1, .. })
    ));
    assert_eq!(start_dma(&b, buf.as_ref(), 2), DmaStatus::DONE);
    assert_eq!(read_block(buf.as_ref(), 2, WORDS).expect("retry"), want);
    b.inject(Fault::TornBlock, Persistence::Always);
    for seq in 3..6 {
        start_dma(&b, buf.as_ref(), seq);
        assert!(matches!(
            read_block(buf.as_ref(), seq, WORDS),
            Err(DmaBlockError::Checksum { .. })
        ));
    }
}

#[test]
fn stale_block_repeats_the_previous_sequence_number() {
    let (b, want) = ready();
    let buf = b.alloc_dma(4096).expect("buffer");
    // No previous block: the number before DMA_SEQ.
    b.inject(Fault::StaleBlock, Persistence::Once);
    assert_eq!(start_dma(&b, buf.as_ref(), 10), DmaStatus::DONE);
    assert_eq!(
        read_block(buf.as_ref(), 10, WORDS),
        Err(DmaBlockError::Stale {
            found: 9,
            expected: 10
        })
    );
    assert_eq!(start_dma(&b, buf.as_ref(), 11), DmaStatus::DONE);
    assert_eq!(read_block(buf.as_ref(), 11, WORDS).expect("good"), want);
    b.inject(Fault::StaleBlock, Persistence::Always);
    for seq in 12..15 {
        start_dma(&b, buf.as_ref(), seq);
        assert_eq!(
            read_block(buf.as_ref(), seq, WORDS),
            Err(DmaBlockError::Stale {
                found: 11,
                expected: seq
            }),
            "the last good block's number repeats"
        );
    }
    // Sequence number 1 with nothing before: wraps past 0.
    let (b, _) = ready();
    b.inject(Fault::StaleBlock, Persistence::Once);
    let buf = b.alloc_dma(4096).expect("buffer");
    start_dma(&b, buf.as_ref(), 1);
    assert!(matches!(
        read_block(buf.as_ref(), 1, WORDS),
        Err(DmaBlockError::Stale {
            found: u32::MAX,
            ..
        })
    ));
}

#[test]
fn stuck_run_busy() {
    let (b, want) = ready();
    b.enable_interrupts().expect("msi");
    // Clear first, then unmask: unmasking a pending bit would send a message.
    w(&b, Reg::INT_STATUS, Irq::all().bits());
    w(&b, Reg::INT_MASK, Irq::all().bits());
    b.inject(Fault::StuckRunBusy, Persistence::Once);
    assert_eq!(run(&b), PipeStatus::BUSY);
    for _ in 0..100 {
        assert_eq!(r(&b, Reg::PIPE_STATUS), PipeStatus::BUSY.bits());
    }
    assert!(BoardStatus::from_bits_retain(r(&b, Reg::STATUS)).contains(BoardStatus::RUN_BUSY));
    assert_eq!(
        b.wait_interrupt(Duration::from_millis(5)).ok(),
        Some(WaitOutcome::TimedOut)
    );
    let e = poll32(
        &b,
        BAR0,
        u64::from(Reg::PIPE_STATUS.offset()),
        PipeStatus::BUSY.bits(),
        0,
        Duration::from_millis(3),
        "the run to finish",
    );
    assert!(matches!(e, Err(TransportError::Timeout { .. })));
    // No results while busy.
    let buf = b.alloc_dma(4096).expect("buffer");
    assert_eq!(start_dma(&b, buf.as_ref(), 1), DmaStatus::ERR_NO_RESULTS);
    // ABORT clears it; the one-shot fault is spent, so the retry runs.
    w(&b, Reg::PIPE_CTRL, PipeCtrl::ABORT.bits());
    assert_eq!(r(&b, Reg::PIPE_STATUS), 0);
    assert_eq!(run(&b), PipeStatus::DONE);
    assert_eq!(start_dma(&b, buf.as_ref(), 2), DmaStatus::DONE);
    assert_eq!(read_block(buf.as_ref(), 2, WORDS).expect("retry"), want);
    // Persistent: every run sticks, a pipeline reset clears each one.
    b.inject(Fault::StuckRunBusy, Persistence::Always);
    for _ in 0..3 {
        w(&b, chip(Reg::ni, 0), 2);
        w(&b, Reg::NJ_ALL, 9);
        assert_eq!(run(&b), PipeStatus::BUSY);
        w(&b, Reg::RESET, ResetBits::PIPE.bits());
        assert_eq!(r(&b, Reg::PIPE_STATUS), 0);
    }
}

#[test]
fn stuck_dma_busy() {
    let (b, want) = ready();
    let buf = b.alloc_dma(4096).expect("buffer");
    b.inject(Fault::StuckDmaBusy, Persistence::Once);
    assert_eq!(start_dma(&b, buf.as_ref(), 1), DmaStatus::BUSY);
    for _ in 0..50 {
        assert_eq!(r(&b, Reg::DMA_STATUS), DmaStatus::BUSY.bits());
    }
    assert!(BoardStatus::from_bits_retain(r(&b, Reg::STATUS)).contains(BoardStatus::DMA_BUSY));
    assert!(zeroed(buf.as_ref()));
    w(&b, Reg::RESET, ResetBits::DMA.bits());
    assert_eq!(r(&b, Reg::DMA_STATUS), 0);
    assert_eq!(start_dma(&b, buf.as_ref(), 2), DmaStatus::DONE);
    assert_eq!(read_block(buf.as_ref(), 2, WORDS).expect("retry"), want);
    b.inject(Fault::StuckDmaBusy, Persistence::Always);
    for seq in 3..5 {
        assert_eq!(start_dma(&b, buf.as_ref(), seq), DmaStatus::BUSY);
        w(&b, Reg::DMA_CTRL, DmaCtrl::ABORT.bits());
    }
}

#[test]
fn configuration_crc_error_on_one_chip() {
    let b = board(MockConfig::default());
    let d = TestDesign::small();
    b.inject(Fault::ConfigCrcError { chip: 2 }, Persistence::Once);
    configure(&b, None, &d.payload());
    let done = (CfgStatus::INIT | CfgStatus::DONE).bits();
    for c in 0..4 {
        let want = if c == 2 {
            CfgStatus::CRC_ERROR.bits()
        } else {
            done
        };
        assert_eq!(r(&b, chip(Reg::cfg_status, c)), want, "chip {c}");
    }
    assert!(b.load_error(2).is_some_and(|e| e.contains("injected")));
    assert!(Irq::from_bits_retain(r(&b, Reg::INT_STATUS)).contains(Irq::CFG_ERROR));
    assert!(!BoardStatus::from_bits_retain(r(&b, Reg::STATUS)).contains(BoardStatus::CONFIGURED));
    // A run using chip 2 is refused.
    w(&b, chip(Reg::ni, 2), 1);
    w(&b, Reg::NJ_ALL, 1);
    assert_eq!(run(&b), PipeStatus::ERR_NOT_CONFIGURED);
    // Retry: the one-shot fault is spent.
    configure(&b, Some(2), &d.payload());
    assert_eq!(r(&b, chip(Reg::cfg_status, 2)), done);
    // Persistent: the retry fails too.
    b.inject(Fault::ConfigCrcError { chip: 2 }, Persistence::Always);
    for _ in 0..2 {
        configure(&b, Some(2), &d.payload());
        assert_eq!(r(&b, chip(Reg::cfg_status, 2)), CfgStatus::CRC_ERROR.bits());
    }
    configure(&b, Some(1), &d.payload());
    assert_eq!(
        r(&b, chip(Reg::cfg_status, 1)),
        done,
        "other chips unaffected"
    );
}

#[test]
fn vanished_board() {
    let (b, want) = ready();
    let buf = b.alloc_dma(4096).expect("buffer");
    b.enable_interrupts().expect("msi");
    w(&b, Reg::SCRATCH, 0x1234);
    b.inject(Fault::Vanish, Persistence::Always);
    for reg in [
        Reg::ID,
        Reg::VERSION,
        Reg::STATUS,
        Reg::PIPE_STATUS,
        Reg::DMA_STATUS,
    ] {
        assert!(regs::is_vanished(r(&b, reg)), "{reg}");
    }
    for c in 0..4 {
        assert!(regs::is_vanished(r(&b, chip(Reg::cfg_status, c))));
    }
    assert_eq!(b.read32(BAR1, regs::IREG_BASE).ok(), Some(u32::MAX));
    assert_eq!(b.read64(BAR0, 0).ok(), Some(u64::MAX));
    // Writes are ignored: nothing starts, nothing changes.
    w(&b, Reg::SCRATCH, 0x9999);
    w(&b, Reg::RESET, ResetBits::BOARD.bits());
    start_dma(&b, buf.as_ref(), 1);
    assert!(zeroed(buf.as_ref()));
    assert_eq!(
        b.wait_interrupt(Duration::from_millis(1)).ok(),
        Some(WaitOutcome::TimedOut)
    );
    let e = b.reset().err();
    assert_eq!(
        e.as_ref().and_then(|e| e.raw_os_error()),
        Some(libc::ENODEV)
    );
    // Back: the state from before the fault.
    b.clear_faults();
    assert_eq!(r(&b, Reg::ID), regs::ID_MAGIC);
    assert_eq!(r(&b, Reg::SCRATCH), 0x1234);
    assert_eq!(
        r(&b, chip(Reg::cfg_status, 0)),
        (CfgStatus::INIT | CfgStatus::DONE).bits()
    );
    assert_eq!(start_dma(&b, buf.as_ref(), 2), DmaStatus::DONE);
    assert_eq!(read_block(buf.as_ref(), 2, WORDS).expect("block"), want);
    // Once: a single read of all ones, then the board answers again.
    b.inject(Fault::Vanish, Persistence::Once);
    assert!(regs::is_vanished(r(&b, Reg::ID)));
    assert_eq!(r(&b, Reg::ID), regs::ID_MAGIC);
    assert!(b.armed_faults().is_empty());
}
