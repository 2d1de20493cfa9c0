//! The mock board driven register by register: identity, configuration, j and i writes,
//! runs, DMA and the checks of every misuse.

mod common;

use std::time::Duration;

use common::*;
use progrape_driver::TransportError;
use progrape_driver::bus::{Bar, Device, InterruptMode, ResetOutcome, WaitOutcome};
use progrape_iface::{
    self as regs, BoardStatus, Caps, CfgCtrl, CfgStatus, DmaCtrl, DmaStatus, Irq, PipeCtrl,
    PipeStatus, Reg, ResetBits,
};
use progrape_mock::{MockConfig, config_image};

#[test]
fn identify() {
    let b = board(MockConfig::default());
    let dev: &dyn Device = &b;
    assert_eq!(dev.bar_size(BAR0), Some(regs::BAR0_SIZE));
    assert_eq!(dev.bar_size(BAR1), Some(regs::BAR1_SIZE));
    assert_eq!(dev.bar_size(Bar(2)), None);
    assert_eq!(r(dev, Reg::ID), regs::ID_MAGIC);
    assert_eq!(r(dev, Reg::VERSION), regs::VERSION);
    assert_eq!(r(dev, Reg::BOARD_ID), 0x01_0001);
    let caps = Caps::from_bits_retain(r(dev, Reg::CAPS));
    assert_eq!(caps.nchip(), 4);
    assert!(caps.contains(Caps::MSI | Caps::INTX_MASKABLE));
    assert_eq!(r(dev, Reg::CLOCK_KHZ), 133_333);
    // Scratch reads back, then its inverse.
    for v in [0x5A5A_0F0F, !0x5A5A_0F0Fu32] {
        w(dev, Reg::SCRATCH, v);
        assert_eq!(r(dev, Reg::SCRATCH), v);
    }
    // Read-only registers ignore writes; write-only ones read 0; holes read 0.
    w(dev, Reg::ID, 0);
    assert_eq!(r(dev, Reg::ID), regs::ID_MAGIC);
    assert_eq!(r(dev, Reg::PIPE_CTRL), 0);
    assert_eq!(dev.read32(BAR0, 0x018).ok(), Some(0));
    dev.write32(BAR0, 0x018, 7).expect("hole write ignored");
    // Reset values.
    assert_eq!(r(dev, Reg::JMEM_CHIPMASK), 0xF);
    assert_eq!(r(dev, Reg::INT_MASK), 0);
    assert_eq!(r(dev, Reg::STATUS), 0);
    for c in 0..4 {
        assert_eq!(
            r(dev, chip(Reg::cfg_status, c)),
            0,
            "unconfigured before PROG"
        );
        assert_eq!(r(dev, chip(Reg::design_id_lo, c)), 0);
        assert_eq!(r(dev, chip(Reg::npipe, c)), 0);
    }
    // Bounds and alignment.
    assert!(matches!(
        dev.read32(BAR0, 0x1000),
        Err(TransportError::OutOfBounds { .. })
    ));
    assert!(matches!(
        dev.read32(BAR0, 0x2),
        Err(TransportError::Misaligned { .. })
    ));
    assert!(matches!(
        dev.read32(Bar(3), 0),
        Err(TransportError::NoSuchBar { bar: 3 })
    ));
    assert!(matches!(
        dev.read64(BAR0, 0x4),
        Err(TransportError::Misaligned { .. })
    ));
    assert!(matches!(
        dev.write_burst(BAR1, regs::BAR1_SIZE - 4, &[1, 2]),
        Err(TransportError::OutOfBounds { .. })
    ));
    // 64-bit access: two 32-bit ones, low word first.
    assert_eq!(
        dev.read64(BAR0, 0).ok(),
        Some(u64::from(regs::ID_MAGIC) | (u64::from(regs::VERSION) << 32))
    );
    dev.write64(
        BAR0,
        u64::from(Reg::DMA_ADDR_LO.offset()),
        0x0000_0002_0000_1000,
    )
    .expect("write64");
    assert_eq!(r(dev, Reg::DMA_ADDR_LO), 0x1000);
    assert_eq!(r(dev, Reg::DMA_ADDR_HI), 2);
}

#[test]
fn configure_all_chips_then_run_and_dma() {
    let b = board(MockConfig::default());
    let dev: &dyn Device = &b;
    let d = TestDesign::small();
    let js = particles(7, 50, d.jwords as usize);
    let ni = [8, 3, 0, 5];
    let is = loaded(dev, &d, &js, &ni);
    let image_len = config_image(&d.payload()).expect("image").len() as u32;
    for (c, is_c) in is.iter().enumerate() {
        assert_eq!(
            r(dev, chip(Reg::cfg_count, c)),
            image_len,
            "CFG_COUNT of chip {c}"
        );
        assert_eq!(r(dev, chip(Reg::design_id_lo, c)), d.design_id as u32);
        assert_eq!(
            r(dev, chip(Reg::design_id_hi, c)),
            (d.design_id >> 32) as u32
        );
        assert_eq!(r(dev, chip(Reg::npipe, c)), d.npipe);
        assert_eq!(r(dev, chip(Reg::nvmp, c)), d.nvmp);
        assert_eq!(r(dev, chip(Reg::jmem_depth, c)), d.depth);
        assert_eq!(r(dev, chip(Reg::jwords, c)), d.jwords);
        assert_eq!(r(dev, chip(Reg::iwords, c)), d.iwords);
        assert_eq!(r(dev, chip(Reg::fwords, c)), d.fwords);
        assert_eq!(r(dev, chip(Reg::nj, c)), 50);
        // i-registers read back.
        for (s, i) in is_c.iter().enumerate() {
            let off = regs::ireg_packed_offset(c, d.iwords as usize, s, 1).expect("slot");
            assert_eq!(dev.read32(BAR1, off).ok(), Some(i[1]));
        }
    }
    assert!(BoardStatus::from_bits_retain(r(dev, Reg::STATUS)).contains(BoardStatus::CONFIGURED));
    assert_eq!(dev.read32(BAR1, 0).ok(), Some(0), "j-memory is write only");
    // Every chip raised CFG_DONE.
    assert!(Irq::from_bits_retain(r(dev, Reg::INT_STATUS)).contains(Irq::CFG_DONE));

    let st = run(dev);
    assert_eq!(st, PipeStatus::DONE);
    let cycles = 50 * u64::from(d.nvmp) + u64::from(d.latency);
    assert_eq!(r(dev, Reg::RUN_CYCLES_LO), cycles as u32);
    assert_eq!(r(dev, Reg::RUN_CYCLES_HI), 0);

    let total: usize = ni.iter().sum();
    let nwords = total * d.fwords as usize;
    let buf = dev.alloc_dma(regs::dma_block_len(nwords)).expect("buffer");
    assert_eq!(buf.size() % 4096, 0);
    assert!(buf.iova().0 + buf.size() as u64 <= 1 << 32, "below 4 GiB");
    let ds = start_dma(dev, buf.as_ref(), 77);
    assert_eq!(ds, DmaStatus::DONE);
    assert_eq!(r(dev, Reg::DMA_BYTES) as usize, regs::dma_block_len(nwords));
    let got = read_block(buf.as_ref(), 77, nwords).expect("a good block");
    let mut want = Vec::new();
    for is_c in &is {
        want.extend(expected(&js, is_c, &d));
    }
    assert_eq!(got, want);
    // The header's counts.
    let mut hdr = [0u8; 24];
    buf.read(0, &mut hdr).expect("read");
    assert_eq!(
        u32::from_le_bytes([hdr[16], hdr[17], hdr[18], hdr[19]]) as usize,
        total
    );
    assert_eq!(
        u32::from_le_bytes([hdr[12], hdr[13], hdr[14], hdr[15]]),
        PipeStatus::DONE.bits()
    );
    // Results stay: a second DMA with a new sequence number gives the same payload.
    let ds = start_dma(dev, buf.as_ref(), regs::next_seq(77));
    assert_eq!(ds, DmaStatus::DONE);
    assert_eq!(read_block(buf.as_ref(), 78, nwords).expect("again"), want);
    let irq = Irq::from_bits_retain(r(dev, Reg::INT_STATUS));
    assert!(irq.contains(Irq::RUN_DONE | Irq::DMA_DONE));
    // W1C.
    w(dev, Reg::INT_STATUS, (Irq::RUN_DONE | Irq::CFG_DONE).bits());
    assert_eq!(
        Irq::from_bits_retain(r(dev, Reg::INT_STATUS)),
        Irq::DMA_DONE
    );
}

#[test]
fn chip_mask_and_different_designs_per_chip() {
    let b = board(MockConfig::default());
    let dev: &dyn Device = &b;
    let d0 = TestDesign::small();
    let d1 = TestDesign {
        design_id: 0x42,
        npipe: 2,
        nvmp: 1,
        depth: 16,
        jwords: 5,
        iwords: 4,
        fwords: 2,
        latency: 9,
        fail: false,
    };
    for c in 0..2 {
        configure(dev, Some(c), &d0.payload());
    }
    for c in 2..4 {
        configure(dev, Some(c), &d1.payload());
    }
    assert_eq!(r(dev, chip(Reg::jwords, 2)), 5);
    // Chips 0-1 get js0, chips 2-3 get js1.
    let js0 = particles(3, 20, d0.jwords as usize);
    let js1 = particles(9, 12, d1.jwords as usize);
    w(dev, Reg::JMEM_CHIPMASK, 0b0011);
    write_j(dev, &js0);
    w(dev, Reg::JMEM_CHIPMASK, 0b1100);
    write_j(dev, &js1);
    w(dev, chip(Reg::nj, 0), 20);
    w(dev, chip(Reg::nj, 1), 20);
    let is0 = particles(50, 8, d0.iwords as usize);
    let is2 = particles(60, 2, d1.iwords as usize);
    write_i(dev, 0, &is0);
    write_i(dev, 2, &is2);
    assert_eq!(run(dev), PipeStatus::DONE);
    let nwords = 8 * 3 + 2 * 2;
    let buf = dev.alloc_dma(4096).expect("buffer");
    assert_eq!(start_dma(dev, buf.as_ref(), 5), DmaStatus::DONE);
    let got = read_block(buf.as_ref(), 5, nwords).expect("block");
    let mut want = expected(&js0, &is0, &d0);
    want.extend(expected(&js1, &is2, &d1));
    assert_eq!(got, want);
    // The slowest chip sets the cycle count: chip 0 (20 x 2 + 40 clocks), not the last
    // active one, chip 2 (12 x 1 + 9).
    assert_eq!(r(dev, Reg::RUN_CYCLES_LO), 20 * 2 + 40);
}

#[test]
fn configuration_failures_set_crc_error() {
    let b = board(MockConfig::default());
    let dev: &dyn Device = &b;
    let d = TestDesign::small();
    // A flipped payload bit: the frame's CRC does not match.
    let mut image = config_image(&d.payload()).expect("image");
    image[20] ^= 0x04;
    w(dev, chip(Reg::cfg_ctrl, 1), 1);
    for word in regs::config_words(&image).expect("words") {
        w(dev, chip(Reg::cfg_data, 1), word);
    }
    assert_eq!(
        r(dev, chip(Reg::cfg_status, 1)),
        CfgStatus::CRC_ERROR.bits()
    );
    assert!(b.load_error(1).is_some_and(|e| e.contains("CRC")));
    assert!(Irq::from_bits_retain(r(dev, Reg::INT_STATUS)).contains(Irq::CFG_ERROR));
    assert!(BoardStatus::from_bits_retain(r(dev, Reg::STATUS)).contains(BoardStatus::ERROR));
    assert_eq!(r(dev, chip(Reg::npipe, 1)), 0, "design block reads 0");
    // Data after the error is not taken.
    let count = r(dev, chip(Reg::cfg_count, 1));
    w(dev, chip(Reg::cfg_data, 1), 0);
    assert_eq!(r(dev, chip(Reg::cfg_count, 1)), count);
    // PROG clears it; a good image then configures the chip.
    configure(dev, Some(1), &d.payload());
    assert_eq!(
        r(dev, chip(Reg::cfg_status, 1)),
        (CfgStatus::INIT | CfgStatus::DONE).bits()
    );
    assert_eq!(b.load_error(1), None);

    // A Xilinx-looking stream: padding, sync, then a type-1 packet header, not our magic.
    configure_raw(
        dev,
        2,
        &[0xFFFF_FFFF, 0xAA99_5566, 0x3000_8001, 0x0000_0007],
    );
    assert_eq!(
        r(dev, chip(Reg::cfg_status, 2)),
        CfgStatus::CRC_ERROR.bits()
    );
    // A good frame whose payload the engine refuses.
    configure(dev, Some(3), b"not a design");
    assert_eq!(
        r(dev, chip(Reg::cfg_status, 3)),
        CfgStatus::CRC_ERROR.bits()
    );
    assert!(b.load_error(3).is_some_and(|e| e.contains("refuses")));
    // A geometry the interface cannot have is refused too.
    let huge = TestDesign {
        npipe: 200,
        nvmp: 2,
        ..d
    };
    configure(dev, Some(0), &huge.payload());
    assert_eq!(
        r(dev, chip(Reg::cfg_status, 0)),
        CfgStatus::CRC_ERROR.bits()
    );
    // Words before PROG go nowhere; a chip without INIT does not count them.
    w(dev, Reg::RESET, ResetBits::BOARD.bits());
    w(dev, chip(Reg::cfg_data, 0), 0xAA99_5566);
    assert_eq!(r(dev, chip(Reg::cfg_count, 0)), 0);
}

fn configure_raw(dev: &dyn Device, c: usize, words: &[u32]) {
    w(dev, chip(Reg::cfg_ctrl, c), 1);
    for &word in words {
        w(dev, chip(Reg::cfg_data, c), word);
    }
}

#[test]
fn run_misuse_sets_error_bits() {
    let b = board(MockConfig::default());
    let dev: &dyn Device = &b;
    // Nothing configured.
    w(dev, chip(Reg::ni, 0), 1);
    w(dev, Reg::NJ_ALL, 1);
    assert_eq!(run(dev), PipeStatus::ERR_NOT_CONFIGURED);
    assert!(Irq::from_bits_retain(r(dev, Reg::INT_STATUS)).contains(Irq::ERROR));
    assert!(BoardStatus::from_bits_retain(r(dev, Reg::STATUS)).contains(BoardStatus::ERROR));
    let d = TestDesign::small();
    let js = particles(1, 10, 3);
    loaded(dev, &d, &js, &[0, 0, 0, 0]);
    // Every NI zero.
    assert_eq!(run(dev), PipeStatus::ERR_NI);
    // NI past the slots (4 x 2 = 8).
    w(dev, chip(Reg::ni, 1), 9);
    assert_eq!(run(dev), PipeStatus::ERR_NI);
    w(dev, chip(Reg::ni, 1), 8);
    // NJ zero, then past the depth.
    w(dev, chip(Reg::nj, 1), 0);
    assert_eq!(run(dev), PipeStatus::ERR_NJ);
    w(dev, chip(Reg::nj, 1), d.depth + 1);
    assert_eq!(run(dev), PipeStatus::ERR_NJ);
    w(dev, chip(Reg::nj, 1), d.depth);
    // A refused run leaves no results to DMA.
    let buf = dev.alloc_dma(4096).expect("buffer");
    assert_eq!(start_dma(dev, buf.as_ref(), 1), DmaStatus::ERR_NO_RESULTS);
    // A good run clears the error bits.
    assert_eq!(run(dev), PipeStatus::DONE);
    // A failing engine: ERR_CHIPn, DONE clear.
    let bad = TestDesign { fail: true, ..d };
    configure(dev, Some(2), &bad.payload());
    write_i(dev, 2, &particles(5, 1, 2));
    w(dev, chip(Reg::nj, 2), 3);
    assert_eq!(run(dev), PipeStatus::ERR_CHIP2);
    assert_eq!(start_dma(dev, buf.as_ref(), 2), DmaStatus::ERR_NO_RESULTS);
}

#[test]
fn dma_request_checks() {
    let b = board(MockConfig::default());
    let dev: &dyn Device = &b;
    let d = TestDesign::small();
    loaded(dev, &d, &particles(1, 4, 3), &[2, 0, 0, 0]);
    assert_eq!(run(dev), PipeStatus::DONE);
    let buf = dev.alloc_dma(4096).expect("buffer");
    let iova = buf.iova().0 as u32;
    let start = |lo: u32, hi: u32, len: u32| {
        w(dev, Reg::DMA_ADDR_LO, lo);
        w(dev, Reg::DMA_ADDR_HI, hi);
        w(dev, Reg::DMA_LEN, len);
        w(dev, Reg::DMA_SEQ, 9);
        w(dev, Reg::DMA_CTRL, DmaCtrl::START.bits());
        DmaStatus::from_bits_retain(r(dev, Reg::DMA_STATUS))
    };
    assert_eq!(start(iova + 8, 0, 4096), DmaStatus::ERR_ALIGN);
    assert_eq!(start(iova, 0, 4092), DmaStatus::ERR_LEN);
    assert_eq!(start(iova, 0, 0), DmaStatus::ERR_LEN);
    assert_eq!(start(iova, 0, regs::DMA_MAX_LEN + 8), DmaStatus::ERR_LEN);
    assert_eq!(
        start(iova, 0, 16),
        DmaStatus::ERR_LEN,
        "shorter than the block"
    );
    assert_eq!(start(iova, 1, 4096), DmaStatus::ERR_ADDR);
    assert_eq!(
        start(0xFFFF_F000, 0, 0x2000),
        DmaStatus::ERR_ADDR,
        "crosses 4 GiB"
    );
    assert!(Irq::from_bits_retain(r(dev, Reg::INT_STATUS)).contains(Irq::ERROR));
    // Nothing was written by any refused request.
    let mut bytes = vec![0xAAu8; 4096];
    buf.read(0, &mut bytes).expect("read");
    assert!(bytes.iter().all(|&x| x == 0));
    // An address no buffer maps: a bus abort, and nothing lands anywhere.
    let unmapped = iova + 0x10_0000;
    assert_eq!(start(unmapped, 0, 4096), DmaStatus::ERR_BUS);
    assert_eq!(r(dev, Reg::DMA_BYTES), 0);
    buf.read(0, &mut bytes).expect("read");
    assert!(bytes.iter().all(|&x| x == 0));
    // A block that would run past the end of the buffer: also a bus abort.
    assert_eq!(start(iova + 4096 - 64, 0, 4096), DmaStatus::ERR_BUS);
    // A freed buffer is no longer mapped.
    drop(buf);
    assert_eq!(start(iova, 0, 4096), DmaStatus::ERR_BUS);
    // Errors clear at the next good start.
    let buf = dev.alloc_dma(4096).expect("buffer");
    assert_eq!(
        buf.iova().0 as u32,
        iova,
        "the freed IOVA is handed out again"
    );
    assert_eq!(start_dma(dev, buf.as_ref(), 10), DmaStatus::DONE);
    assert!(read_block(buf.as_ref(), 10, 2 * d.fwords as usize).is_ok());
}

#[test]
fn resets() {
    let b = board(MockConfig::default());
    let dev: &dyn Device = &b;
    let d = TestDesign::small();
    let js = particles(2, 6, 3);
    let is = loaded(dev, &d, &js, &[3, 0, 0, 0]);
    assert_eq!(run(dev), PipeStatus::DONE);
    w(dev, Reg::SCRATCH, 5);
    w(dev, Reg::DMA_SEQ, 5);
    // PIPE: counts, status and results cleared; configuration, j-memory, i-registers kept.
    w(dev, Reg::RESET, ResetBits::PIPE.bits());
    assert_eq!(r(dev, Reg::PIPE_STATUS), 0);
    assert_eq!(r(dev, chip(Reg::ni, 0)), 0);
    assert_eq!(r(dev, chip(Reg::nj, 0)), 0);
    assert_eq!(r(dev, Reg::DMA_SEQ), 5, "PIPE keeps the DMA registers");
    let buf = dev.alloc_dma(4096).expect("buffer");
    assert_eq!(start_dma(dev, buf.as_ref(), 6), DmaStatus::ERR_NO_RESULTS);
    w(dev, chip(Reg::ni, 0), 3);
    w(dev, Reg::NJ_ALL, 6);
    assert_eq!(run(dev), PipeStatus::DONE);
    assert_eq!(start_dma(dev, buf.as_ref(), 7), DmaStatus::DONE);
    assert_eq!(
        read_block(buf.as_ref(), 7, 9).expect("block"),
        expected(&js, &is[0], &d),
        "j-memory and i-registers survived the pipeline reset"
    );
    // DMA: its registers and status.
    w(dev, Reg::RESET, ResetBits::DMA.bits());
    assert_eq!(r(dev, Reg::DMA_STATUS), 0);
    assert_eq!(r(dev, Reg::DMA_SEQ), 0);
    assert_eq!(r(dev, Reg::DMA_ADDR_LO), 0);
    assert_eq!(
        r(dev, Reg::PIPE_STATUS),
        PipeStatus::DONE.bits(),
        "DMA keeps the results"
    );
    // BOARD: unconfigured, registers back to reset values.
    w(dev, Reg::INT_MASK, Irq::all().bits());
    w(dev, Reg::JMEM_CHIPMASK, 1);
    w(dev, Reg::RESET, ResetBits::BOARD.bits());
    assert_eq!(r(dev, Reg::STATUS), 0);
    assert_eq!(r(dev, Reg::SCRATCH), 0);
    assert_eq!(r(dev, Reg::INT_MASK), 0);
    assert_eq!(r(dev, Reg::INT_STATUS), 0);
    assert_eq!(r(dev, Reg::JMEM_CHIPMASK), 0xF);
    for c in 0..4 {
        assert_eq!(r(dev, chip(Reg::cfg_status, c)), 0);
        assert_eq!(r(dev, chip(Reg::design_id_lo, c)), 0);
    }
    // The bus reset does the same.
    loaded(dev, &d, &js, &[1, 0, 0, 0]);
    assert_eq!(dev.reset().ok(), Some(ResetOutcome::Done));
    assert_eq!(r(dev, chip(Reg::cfg_status, 0)), 0);
    // After PROG, the old j-memory is gone.
    loaded(dev, &d, &js[..1], &[1, 0, 0, 0]);
    w(dev, Reg::NJ_ALL, 6);
    assert_eq!(run(dev), PipeStatus::DONE);
    assert_eq!(start_dma(dev, buf.as_ref(), 8), DmaStatus::DONE);
    let got = read_block(buf.as_ref(), 8, 3).expect("block");
    let i0 = particles(1000, 1, 2);
    assert_eq!(
        got,
        expected(&js[..1], &i0, &d),
        "j-particles 1..6 read as zero"
    );
}

#[test]
fn interrupts_msi_intx_and_polling() {
    let d = TestDesign::small();
    // MSI: one message per enabled source rising.
    let b = board(MockConfig::default());
    let dev: &dyn Device = &b;
    assert!(matches!(
        dev.wait_interrupt(Duration::from_millis(1)),
        Err(TransportError::InterruptsUnavailable { .. })
    ));
    assert_eq!(dev.enable_interrupts().ok(), Some(InterruptMode::Msi));
    assert_eq!(dev.enable_interrupts().ok(), Some(InterruptMode::Msi));
    loaded(dev, &d, &particles(1, 4, 3), &[1, 0, 0, 0]);
    // CFG_DONE rose while masked: no message.
    let t0 = b.elapsed_seconds();
    assert_eq!(
        dev.wait_interrupt(Duration::from_millis(2)).ok(),
        Some(WaitOutcome::TimedOut)
    );
    assert!(
        (b.elapsed_seconds() - t0 - 2e-3).abs() < 1e-12,
        "a timeout costs its time"
    );
    w(
        dev,
        Reg::INT_MASK,
        (Irq::RUN_DONE | Irq::DMA_DONE | Irq::ERROR).bits(),
    );
    w(dev, Reg::PIPE_CTRL, PipeCtrl::RUN.bits());
    assert_eq!(
        dev.wait_interrupt(Duration::from_secs(1)).ok(),
        Some(WaitOutcome::Interrupt { count: 1 })
    );
    assert!(Irq::from_bits_retain(r(dev, Reg::INT_STATUS)).contains(Irq::RUN_DONE));
    // Not cleared: the bit is already set, so the next run sends no new message.
    w(dev, Reg::PIPE_CTRL, PipeCtrl::RUN.bits());
    assert_eq!(
        dev.wait_interrupt(Duration::from_millis(1)).ok(),
        Some(WaitOutcome::TimedOut)
    );
    w(dev, Reg::INT_STATUS, Irq::RUN_DONE.bits());
    w(dev, Reg::PIPE_CTRL, PipeCtrl::RUN.bits());
    let buf = dev.alloc_dma(4096).expect("buffer");
    start_dma(dev, buf.as_ref(), 3);
    assert_eq!(
        dev.wait_interrupt(Duration::from_secs(1)).ok(),
        Some(WaitOutcome::Interrupt { count: 2 })
    );

    // INTx as vfio-pci delivers it: the line masks at each signal and stays masked until
    // unmask_interrupt; unmasked while still asserted, it signals again at once.
    let cfg = MockConfig {
        interrupts: InterruptMode::Intx,
        ..MockConfig::default()
    };
    let b = board(cfg);
    let dev: &dyn Device = &b;
    assert_eq!(
        Caps::from_bits_retain(r(dev, Reg::CAPS)) & !Caps::NCHIP_FIELD,
        Caps::INTX_MASKABLE
    );
    assert_eq!(dev.enable_interrupts().ok(), Some(InterruptMode::Intx));
    loaded(dev, &d, &particles(1, 4, 3), &[1, 0, 0, 0]);
    w(dev, Reg::INT_MASK, Irq::RUN_DONE.bits());
    run(dev);
    assert_eq!(
        dev.wait_interrupt(Duration::from_secs(1)).ok(),
        Some(WaitOutcome::Interrupt { count: 1 })
    );
    // Masked: still asserted, but no second signal.
    assert_eq!(
        dev.wait_interrupt(Duration::from_millis(1)).ok(),
        Some(WaitOutcome::TimedOut)
    );
    // Unmasked before the acknowledge: a spurious wake-up follows.
    dev.unmask_interrupt().expect("unmask");
    w(dev, Reg::INT_STATUS, Irq::RUN_DONE.bits());
    assert_eq!(
        dev.wait_interrupt(Duration::from_millis(1)).ok(),
        Some(WaitOutcome::Interrupt { count: 1 })
    );
    assert_eq!(b.stats().irq_spurious, 1);
    // Acknowledge, then unmask: the next run signals once, and nothing after it.
    dev.unmask_interrupt().expect("unmask");
    run(dev);
    assert_eq!(
        dev.wait_interrupt(Duration::from_secs(1)).ok(),
        Some(WaitOutcome::Interrupt { count: 1 })
    );
    w(dev, Reg::INT_STATUS, Irq::RUN_DONE.bits());
    dev.unmask_interrupt().expect("unmask");
    assert_eq!(
        dev.wait_interrupt(Duration::from_millis(1)).ok(),
        Some(WaitOutcome::TimedOut)
    );
    let st = b.stats();
    assert_eq!((st.irq_wakeups, st.irq_spurious), (3, 1), "{st:?}");

    // No interrupts at all: polling.
    let cfg = MockConfig {
        interrupts: InterruptMode::Polling,
        ..MockConfig::default()
    };
    let b = board(cfg);
    let dev: &dyn Device = &b;
    assert_eq!(
        Caps::from_bits_retain(r(dev, Reg::CAPS)),
        Caps::from_bits_retain(4)
    );
    assert_eq!(dev.enable_interrupts().ok(), Some(InterruptMode::Polling));
    assert!(matches!(
        dev.wait_interrupt(Duration::from_millis(1)),
        Err(TransportError::InterruptsUnavailable { .. })
    ));
}

#[test]
fn busy_clears_after_the_configured_polls() {
    let cfg = MockConfig {
        busy_polls: 3,
        ..MockConfig::default()
    };
    let b = board(cfg);
    let dev: &dyn Device = &b;
    let d = TestDesign::small();
    let js = particles(4, 10, 3);
    let is = loaded(dev, &d, &js, &[2, 0, 0, 0]);
    w(dev, Reg::PIPE_CTRL, PipeCtrl::RUN.bits());
    let before = b.elapsed_seconds();
    for _ in 0..3 {
        assert_eq!(r(dev, Reg::PIPE_STATUS), PipeStatus::BUSY.bits());
    }
    // The fourth status read (here STATUS) sees the run finished.
    assert!(!BoardStatus::from_bits_retain(r(dev, Reg::STATUS)).contains(BoardStatus::RUN_BUSY));
    assert_eq!(r(dev, Reg::PIPE_STATUS), PipeStatus::DONE.bits());
    let run_s = (10.0 * 2.0 + 40.0) / b.timing().pipe_clock_hz;
    assert!((b.elapsed_seconds() - before - run_s).abs() < 1e-15);
    // A second RUN while busy is ignored; DMA before the run finishes has no results.
    w(dev, Reg::PIPE_CTRL, PipeCtrl::RUN.bits());
    w(dev, Reg::PIPE_CTRL, PipeCtrl::RUN.bits());
    let buf = dev.alloc_dma(4096).expect("buffer");
    w(dev, Reg::DMA_ADDR_LO, buf.iova().0 as u32);
    w(dev, Reg::DMA_LEN, 4096);
    w(dev, Reg::DMA_SEQ, 1);
    w(dev, Reg::DMA_CTRL, DmaCtrl::START.bits());
    assert_eq!(r(dev, Reg::DMA_STATUS), DmaStatus::ERR_NO_RESULTS.bits());
    for _ in 0..3 {
        r(dev, Reg::PIPE_STATUS);
    }
    assert_eq!(r(dev, Reg::PIPE_STATUS), PipeStatus::DONE.bits());
    // The DMA block lands only when BUSY clears.
    w(dev, Reg::DMA_SEQ, 2);
    w(dev, Reg::DMA_CTRL, DmaCtrl::START.bits());
    assert_eq!(r(dev, Reg::DMA_STATUS), DmaStatus::BUSY.bits());
    let mut magic = [0u8; 4];
    buf.read(0, &mut magic).expect("read");
    assert_eq!(magic, [0; 4], "nothing written while busy");
    assert_eq!(r(dev, Reg::DMA_STATUS), DmaStatus::BUSY.bits());
    assert_eq!(r(dev, Reg::DMA_STATUS), DmaStatus::BUSY.bits());
    assert_eq!(r(dev, Reg::DMA_STATUS), DmaStatus::DONE.bits());
    assert_eq!(
        read_block(buf.as_ref(), 2, 6).expect("block"),
        expected(&js, &is[0], &d)
    );
    // ABORT of a DMA in flight leaves a torn block.
    w(dev, Reg::DMA_SEQ, 3);
    w(dev, Reg::DMA_CTRL, DmaCtrl::START.bits());
    w(dev, Reg::DMA_CTRL, DmaCtrl::ABORT.bits());
    assert_eq!(r(dev, Reg::DMA_STATUS), 0);
    assert!(read_block(buf.as_ref(), 3, 6).is_err());
    // ABORT of a run in flight discards its results.
    w(dev, Reg::PIPE_CTRL, PipeCtrl::RUN.bits());
    w(dev, Reg::PIPE_CTRL, PipeCtrl::ABORT.bits());
    assert_eq!(r(dev, Reg::PIPE_STATUS), 0);
    // A wait for an interrupt finishes a run at once.
    dev.enable_interrupts().expect("msi");
    w(dev, Reg::INT_MASK, Irq::RUN_DONE.bits());
    w(dev, Reg::PIPE_CTRL, PipeCtrl::RUN.bits());
    assert_eq!(
        dev.wait_interrupt(Duration::from_secs(1)).ok(),
        Some(WaitOutcome::Interrupt { count: 1 })
    );
    assert_eq!(r(dev, Reg::PIPE_STATUS), PipeStatus::DONE.bits());
}

#[test]
fn dma_buffers_and_allocator() {
    let cfg = MockConfig {
        memlock_bytes: 64 * 1024,
        ..MockConfig::default()
    };
    let b = board(cfg);
    let dev: &dyn Device = &b;
    let a = dev.alloc_dma(100).expect("a");
    assert_eq!(a.size(), 4096);
    let c = dev.alloc_dma(5000).expect("c");
    assert_eq!(c.size(), 8192);
    assert_ne!(a.iova(), c.iova());
    assert_eq!(a.iova().0 % regs::DMA_ADDR_ALIGN, 0);
    a.write(4090, &[1, 2, 3, 4, 5, 6])
        .expect("write at the end");
    let mut out = [0u8; 6];
    a.read(4090, &mut out).expect("read");
    assert_eq!(out, [1, 2, 3, 4, 5, 6]);
    assert!(matches!(
        a.write(4091, &[0; 6]),
        Err(TransportError::DmaOutOfBounds { .. })
    ));
    assert!(matches!(
        a.read(usize::MAX, &mut out),
        Err(TransportError::DmaOutOfBounds { .. })
    ));
    assert!(matches!(
        dev.alloc_dma(0),
        Err(TransportError::BadDmaSize { .. })
    ));
    assert!(matches!(
        dev.alloc_dma(1 << 33),
        Err(TransportError::BadDmaSize { .. })
    ));
    assert!(matches!(
        dev.alloc_dma(60 * 1024),
        Err(TransportError::MemlockTooLow { .. })
    ));
    let s = b.stats();
    assert_eq!((s.dma_buffers_live, s.dma_bytes_mapped), (2, 12288));
    drop(a);
    drop(c);
    let s = b.stats();
    assert_eq!(
        (
            s.dma_buffers_live,
            s.dma_bytes_mapped,
            s.dma_allocs,
            s.dma_frees
        ),
        (0, 0, 2, 2)
    );
    // IOVA exhaustion under a narrow DMA mask.
    let cfg = MockConfig {
        dma_mask_bits: 21,
        iova_base: 0x10_0000,
        ..MockConfig::default()
    };
    let b = board(cfg);
    let big = b.alloc_dma_buffer(0x10_0000).expect("the whole space");
    assert!(matches!(
        b.alloc_dma_buffer(4096),
        Err(TransportError::IovaExhausted { .. })
    ));
    drop(big);
    assert!(b.alloc_dma_buffer(4096).is_ok());
}

#[test]
fn configuration_frame_details() {
    let b = board(MockConfig::default());
    let dev: &dyn Device = &b;
    let d = TestDesign::small();
    // Padding words before the sync word are taken (and counted) but ignored.
    let image = config_image(&d.payload()).expect("image");
    w(dev, chip(Reg::cfg_ctrl, 0), 1);
    for word in [0xFFFF_FFFF, 0xFFFF_FFFF, 0x0000_00BB]
        .into_iter()
        .chain(regs::config_words(&image).expect("words"))
    {
        w(dev, chip(Reg::cfg_data, 0), word);
    }
    assert_eq!(
        r(dev, chip(Reg::cfg_status, 0)),
        (CfgStatus::INIT | CfgStatus::DONE).bits()
    );
    assert_eq!(r(dev, chip(Reg::cfg_count, 0)) as usize, image.len() + 12);
    // Words after DONE are not taken.
    w(dev, chip(Reg::cfg_data, 0), 0);
    assert_eq!(r(dev, chip(Reg::cfg_count, 0)) as usize, image.len() + 12);
    // A payload that is not a whole number of words: padded in the frame, and the CRC
    // covers the payload bytes only, so the engine gets exactly those 13 bytes (and
    // refuses them as not its format, rather than the chip reporting a CRC mismatch).
    let odd = b"thirteen byte";
    let image = config_image(odd).expect("image");
    assert_eq!(image.len(), 12 + 16 + 4);
    configure(dev, Some(1), odd);
    assert!(
        b.load_error(1)
            .is_some_and(|e| e.contains("not a SUMTEST1")),
        "{:?}",
        b.load_error(1)
    );
    // An empty payload is framed too (the engine decides).
    assert_eq!(config_image(&[]).expect("empty").len(), 16);
    // Too large for a chip.
    let huge = vec![0u8; progrape_mock::MAX_PAYLOAD + 1];
    assert!(matches!(
        config_image(&huge),
        Err(progrape_mock::MockError::PayloadTooLarge { .. })
    ));
    // A frame announcing a payload past the limit is refused on the length word.
    configure_raw(
        dev,
        2,
        &[
            progrape_mock::SYNC_WORD,
            progrape_mock::CONFIG_MAGIC,
            progrape_mock::MAX_PAYLOAD as u32 + 1,
        ],
    );
    assert_eq!(
        r(dev, chip(Reg::cfg_status, 2)),
        CfgStatus::CRC_ERROR.bits()
    );
    assert!(b.load_error(2).is_some_and(|e| e.contains("16 MiB")));
}

#[test]
fn reprogramming_a_chip_loses_its_results() {
    let d = TestDesign::small();
    let js = particles(3, 5, 3);
    // After a finished run: PROG of an active chip clears DONE.
    let b = board(MockConfig::default());
    let dev: &dyn Device = &b;
    loaded(dev, &d, &js, &[1, 1, 0, 0]);
    assert_eq!(run(dev), PipeStatus::DONE);
    w(dev, chip(Reg::cfg_ctrl, 3), 1);
    assert_eq!(
        r(dev, Reg::PIPE_STATUS),
        PipeStatus::DONE.bits(),
        "chip 3 was idle"
    );
    w(dev, chip(Reg::cfg_ctrl, 1), 1);
    assert_eq!(r(dev, Reg::PIPE_STATUS), 0);
    let buf = dev.alloc_dma(4096).expect("buffer");
    assert_eq!(start_dma(dev, buf.as_ref(), 1), DmaStatus::ERR_NO_RESULTS);
    // During a run: the chip reports a fault when the run ends.
    let cfg = MockConfig {
        busy_polls: 2,
        ..MockConfig::default()
    };
    let b = board(cfg);
    let dev: &dyn Device = &b;
    loaded(dev, &d, &js, &[1, 1, 0, 0]);
    w(dev, Reg::PIPE_CTRL, PipeCtrl::RUN.bits());
    w(dev, chip(Reg::cfg_ctrl, 1), 1);
    let mut st = PipeStatus::BUSY;
    for _ in 0..3 {
        st = PipeStatus::from_bits_retain(r(dev, Reg::PIPE_STATUS));
    }
    assert_eq!(st, PipeStatus::ERR_CHIP1);
}

#[test]
fn huge_waits_saturate_the_clock() {
    let b = board(MockConfig::default());
    b.enable_interrupts().expect("msi");
    for _ in 0..2 {
        assert_eq!(
            b.wait_interrupt(Duration::MAX).ok(),
            Some(WaitOutcome::TimedOut)
        );
    }
    assert_eq!(b.elapsed(), Duration::MAX);
}

#[test]
fn clones_share_one_board() {
    let b = board(MockConfig::default());
    let dev: Box<dyn Device> = Box::new(b.clone());
    w(dev.as_ref(), Reg::SCRATCH, 0xC0FFEE);
    assert_eq!(r(&b, Reg::SCRATCH), 0xC0FFEE);
    b.inject(
        progrape_mock::Fault::Vanish,
        progrape_mock::Persistence::Always,
    );
    assert!(regs::is_vanished(r(dev.as_ref(), Reg::ID)));
    b.clear_faults();
    let buf = dev.alloc_dma(4096).expect("buffer");
    assert_eq!(b.stats().dma_buffers_live, 1);
    drop(buf);
    assert_eq!(b.stats().dma_buffers_live, 0);
}

#[test]
fn packed_windows_and_a_mask_of_mixed_jwords() {
    let b = board(MockConfig::default());
    let dev: &dyn Device = &b;
    let d0 = TestDesign::small();
    let d1 = TestDesign {
        design_id: 0x43,
        jwords: 5,
        ..d0
    };
    configure(dev, Some(0), &d0.payload());
    configure(dev, Some(1), &d0.payload());
    configure(dev, Some(2), &d1.payload());
    // Chips 0 and 1: 10 j-particles of 3 words back to back, one burst.
    let js = particles(4, 10, 3);
    w(dev, Reg::JMEM_CHIPMASK, 0b0011);
    let before = b.stats().pio_transfers;
    write_j(dev, &js);
    assert_eq!(b.stats().pio_transfers, before + 2, "one burst and NJ_ALL");
    let is = particles(8, 3, 2);
    write_i(dev, 1, &is);
    // i-registers read back packed: slot 2 word 1 is word 5 of the chip's part.
    let off = regs::ireg_packed_offset(1, 2, 2, 1).expect("slot");
    assert_eq!(off, regs::IREG_BASE + regs::IREG_CHIP_STRIDE + 5 * 4);
    assert_eq!(dev.read32(BAR1, off).ok(), Some(is[2][1]));
    // A mask over chips of 3 and 5 words: the write goes nowhere and ERR_JMEM sticks.
    w(dev, Reg::JMEM_CHIPMASK, 0b0111);
    dev.write_burst(BAR1, regs::JMEM_BASE, &[0xDEAD; 15])
        .expect("burst");
    assert_eq!(r(dev, Reg::PIPE_STATUS), PipeStatus::ERR_JMEM.bits());
    assert!(Irq::from_bits_retain(r(dev, Reg::INT_STATUS)).contains(Irq::ERROR));
    assert!(BoardStatus::from_bits_retain(r(dev, Reg::STATUS)).contains(BoardStatus::ERROR));
    // A run is refused while it is set, and the bit survives the run's clearing.
    assert_eq!(run(dev), PipeStatus::ERR_JMEM);
    // Writing the mask clears it; the dropped write changed no j-memory.
    w(dev, Reg::JMEM_CHIPMASK, 0b0011);
    assert_eq!(r(dev, Reg::PIPE_STATUS), 0);
    w(dev, chip(Reg::ni, 1), 3);
    assert_eq!(run(dev), PipeStatus::DONE);
    let buf = dev.alloc_dma(4096).expect("buffer");
    assert_eq!(start_dma(dev, buf.as_ref(), 3), DmaStatus::DONE);
    assert_eq!(
        read_block(buf.as_ref(), 3, 9).expect("block"),
        expected(&js, &is, &d0)
    );
    // A pipeline reset clears it as well.
    w(dev, Reg::JMEM_CHIPMASK, 0b0110);
    dev.write32(BAR1, regs::JMEM_BASE, 1).expect("word");
    assert_eq!(
        r(dev, Reg::PIPE_STATUS),
        (PipeStatus::ERR_JMEM | PipeStatus::DONE).bits(),
        "the last run's results stay"
    );
    w(dev, Reg::RESET, ResetBits::PIPE.bits());
    assert_eq!(r(dev, Reg::PIPE_STATUS), 0);
    // Unconfigured chips in the mask do not count: chip 3 has no design.
    w(dev, Reg::JMEM_CHIPMASK, 0b1100);
    dev.write32(BAR1, regs::JMEM_BASE, 1).expect("word");
    assert_eq!(r(dev, Reg::PIPE_STATUS), 0);
}

#[test]
fn write_fifo_feeds_one_register_in_one_transfer() {
    let b = board(MockConfig::default());
    let dev: &dyn Device = &b;
    let d = TestDesign::small();
    let image = config_image(&d.payload()).expect("image");
    let words: Vec<u32> = regs::config_words(&image).expect("words").collect();
    w(dev, chip(Reg::cfg_ctrl, 2), CfgCtrl::PROG.bits());
    let before = b.stats();
    dev.write_fifo(BAR0, u64::from(chip(Reg::cfg_data, 2).offset()), &words)
        .expect("fifo");
    let after = b.stats();
    assert_eq!(after.pio_transfers, before.pio_transfers + 1);
    assert_eq!(after.pio_bytes, before.pio_bytes + image.len() as u64);
    assert_eq!(r(dev, chip(Reg::cfg_count, 2)), image.len() as u32);
    assert_eq!(
        r(dev, chip(Reg::cfg_status, 2)),
        (CfgStatus::INIT | CfgStatus::DONE).bits()
    );
    assert!(matches!(
        dev.write_fifo(BAR0, 0x1000, &[1]),
        Err(TransportError::OutOfBounds { .. })
    ));
    assert!(matches!(
        dev.write_fifo(BAR0, 0x102, &[1]),
        Err(TransportError::Misaligned { .. })
    ));
}

#[test]
fn design_ids_outside_the_mask_fail_the_configuration() {
    let b = board(MockConfig::default());
    let dev: &dyn Device = &b;
    for id in [1u64 << 31, 1 << 63, 0] {
        let d = TestDesign {
            design_id: id,
            ..TestDesign::small()
        };
        configure(dev, Some(0), &d.payload());
        assert_eq!(
            r(dev, chip(Reg::cfg_status, 0)),
            CfgStatus::CRC_ERROR.bits(),
            "{id:#x}"
        );
        assert!(
            b.load_error(0)
                .is_some_and(|e| e.contains("bits 31 and 63")),
            "{:?}",
            b.load_error(0)
        );
    }
}

/// Every register outside `Reg::may_read_all_ones` keeps bit 31 clear.
fn assert_no_register_reads_bit31(dev: &dyn Device, when: &str) {
    for off in (0..regs::BAR0_SIZE as u32).step_by(4) {
        let reg = Reg::decode(off);
        if reg.is_some_and(|r| r.may_read_all_ones()) {
            continue;
        }
        let v = dev.read32(BAR0, u64::from(off)).expect("read");
        assert_eq!(v & (1 << 31), 0, "{when}: {off:#x} ({reg:?}) reads {v:#x}");
    }
}

#[test]
fn only_data_registers_can_read_all_ones() {
    let b = board(MockConfig {
        busy_polls: 2,
        ..MockConfig::default()
    });
    let dev: &dyn Device = &b;
    assert_no_register_reads_bit31(dev, "after power-up");
    let d = TestDesign {
        design_id: regs::DESIGN_ID_MASK,
        ..TestDesign::small()
    };
    let js = particles(1, 5, 3);
    loaded(dev, &d, &js, &[2, 1, 0, 3]);
    w(dev, Reg::INT_MASK, u32::MAX);
    w(dev, Reg::JMEM_CHIPMASK, u32::MAX);
    for data in [Reg::SCRATCH, Reg::DMA_ADDR_LO, Reg::DMA_SEQ, Reg::DMA_LEN] {
        w(dev, data, u32::MAX);
        assert_eq!(r(dev, data), u32::MAX, "{data} is a data register");
    }
    assert_no_register_reads_bit31(dev, "configured, every writable register all ones");
    assert_eq!(r(dev, chip(Reg::design_id_hi, 0)), 0x7FFF_FFFF);
    w(dev, Reg::DMA_ADDR_HI, 0);
    w(dev, Reg::DMA_LEN, 4096);
    w(dev, Reg::PIPE_CTRL, PipeCtrl::RUN.bits());
    assert_no_register_reads_bit31(dev, "during a run");
    assert_no_register_reads_bit31(dev, "after the run");
    let buf = dev.alloc_dma(4096).expect("buffer");
    start_dma(dev, buf.as_ref(), 1);
    assert_no_register_reads_bit31(dev, "during and after a DMA");
    w(dev, Reg::DMA_CTRL, DmaCtrl::START.bits() | 0x8000_0000);
    w(dev, Reg::RESET, u32::MAX);
    assert_no_register_reads_bit31(dev, "after a reset of everything");
}

#[test]
fn the_environment_sets_busy_polls_and_the_interrupt_mode_of_the_default() {
    let base = MockConfig {
        busy_polls: 0,
        interrupts: InterruptMode::Msi,
        ..MockConfig::default()
    };
    let mut c = base.clone();
    assert!(c.apply_env(None, None));
    assert_eq!(c, base);
    assert!(c.apply_env(Some("5"), Some("intx")));
    assert_eq!((c.busy_polls, c.interrupts), (5, InterruptMode::Intx));
    assert!(c.apply_env(Some(" 2 "), Some("Polling")));
    assert_eq!((c.busy_polls, c.interrupts), (2, InterruptMode::Polling));
    assert!(c.apply_env(None, Some("msi")));
    assert_eq!(c.interrupts, InterruptMode::Msi);
    // Values that do not parse change nothing and say so.
    let before = c.clone();
    assert!(!c.apply_env(Some("many"), Some("nmi")));
    assert_eq!(c, before);
}
