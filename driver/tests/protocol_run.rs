//! Protocol tests of j-particles, i-registers, counts, runs and the DMA read-back
//! (interface text 9.3 to 9.6, 9.8) against mockall mocks: each test scripts the exact
//! register traffic in order and checks the outcome. A result block that is stale, torn,
//! short or came with a DMA error must never reach the caller's buffer.

mod protocol_support;

use std::time::Duration;

use progrape_driver::board::{Board, DmaFault, PIO_BURST_WORDS, Recovery};
use progrape_driver::bus::{InterruptMode, WaitOutcome};
use progrape_driver::regs::{
    self, DmaBlockError, DmaStatus, Irq, PipeCtrl, PipeStatus, Reg, ResetBits,
};
use progrape_driver::{Error, TransportError};
use protocol_support::{Script, caps, gravity, quick_options, wide};

const IOVA: u64 = 0x10_0000;
const BUSY: u32 = PipeStatus::BUSY.bits();
const DONE: u32 = PipeStatus::DONE.bits();
const DMA_DONE: u32 = DmaStatus::DONE.bits();
/// What the caller's result buffer holds before a read.
const UNTOUCHED: u64 = 0xDEAD_BEEF_DEAD_BEEF;

fn all_gravity() -> [Option<progrape_driver::board::Design>; 4] {
    [
        Some(gravity(1)),
        Some(gravity(1)),
        Some(gravity(1)),
        Some(gravity(1)),
    ]
}

#[test]
fn sixteen_thousand_gravity_j_particles_go_in_four_packed_bursts() {
    // 16 000 j-particles of 4 words: 64 000 words back to back from offset 0, split only at
    // PIO_BURST_WORDS (64 KiB), not per particle.
    let n = 16_000;
    let words: Vec<u32> = (0..(n * 4) as u32).collect();
    let mut s = Script::new();
    s.open_polling(&all_gravity())
        .write(Reg::JMEM_CHIPMASK, 0xF);
    for (k, chunk) in words.chunks(PIO_BURST_WORDS).enumerate() {
        s.burst((k * PIO_BURST_WORDS * 4) as u64, chunk.to_vec());
    }
    s.write(Reg::NJ_ALL, n as u32);
    assert_eq!(words.chunks(PIO_BURST_WORDS).count(), 4);
    let mut board = s.open(quick_options()).expect("open");
    assert_eq!(board.write_j(0xF, &words).expect("written"), n);
    board.set_nj(0xF, n).expect("count");
}

#[test]
fn narrow_j_particles_go_in_one_packed_burst() {
    let words: Vec<u32> = (100..112).collect();
    let mut s = Script::new();
    s.open_polling(&all_gravity())
        .write(Reg::JMEM_CHIPMASK, 0b0011)
        .burst(0, words.clone())
        .write(Reg::nj(0).expect("chip"), 3)
        .write(Reg::nj(1).expect("chip"), 3);
    let mut board = s.open(quick_options()).expect("open");
    assert_eq!(board.write_j(0b0011, &words).expect("written"), 3);
    board.set_nj(0b0011, 3).expect("counts");
}

#[test]
fn wide_j_particles_fill_the_window_in_bursts_of_pio_burst_words() {
    let d = wide(3, 2500);
    let n = 2500;
    let words: Vec<u32> = (0..(n * 16) as u32).collect();
    let mut s = Script::new();
    s.open_polling(&[Some(d); 4]).write(Reg::JMEM_CHIPMASK, 0xF);
    for (k, chunk) in words.chunks(PIO_BURST_WORDS).enumerate() {
        s.burst((k * PIO_BURST_WORDS * 4) as u64, chunk.to_vec());
    }
    let mut board = s.open(quick_options()).expect("open");
    assert_eq!(board.write_j(0xF, &words).expect("written"), n);
}

#[test]
fn too_many_j_particles_are_refused_before_any_write() {
    let mut s = Script::new();
    s.open_polling(&[Some(gravity(1)), Some(gravity(1)), None, Some(wide(2, 100))]);
    let mut board = s.open(quick_options()).expect("open");
    // No access is scripted after open: any write would fail the test.
    let words = vec![0u32; (16384 + 1) * 4];
    let err = board.write_j(0b0011, &words).expect_err("too many");
    assert!(
        matches!(
            err,
            Error::TooManyParticles {
                what: "j-particles",
                count: 16385,
                max: 16384
            }
        ),
        "{err:?}"
    );
    assert!(
        err.to_string().contains("split them into several runs"),
        "{err}"
    );
    let err = board.set_nj(0b0011, 16385).expect_err("count too big");
    assert!(matches!(err, Error::TooManyParticles { .. }), "{err:?}");
    let err = board
        .write_j(0b0111, &[0; 4])
        .expect_err("chip 2 unconfigured");
    assert!(matches!(err, Error::NotConfigured { chip: 2 }), "{err:?}");
    let err = board.write_j(0b1001, &[0; 16]).expect_err("mixed layouts");
    assert!(matches!(err, Error::BadRequest { .. }), "{err:?}");
    let err = board
        .write_j(0b0001, &[0; 6])
        .expect_err("not whole particles");
    assert!(
        matches!(
            err,
            Error::ParticleWords {
                len: 6,
                words: 4,
                ..
            }
        ),
        "{err:?}"
    );
    assert!(board.write_j(0, &[0; 4]).is_err());
    assert!(board.write_j(0x10, &[0; 4]).is_err());
    let err = board
        .write_i(0, 15, &[0; 8])
        .expect_err("slots 15 and 16 of 16");
    assert!(
        matches!(
            err,
            Error::TooManyParticles {
                what: "i-particles",
                count: 17,
                max: 16
            }
        ),
        "{err:?}"
    );
    assert!(matches!(
        board.set_ni(0, 17),
        Err(Error::TooManyParticles { .. })
    ));
    assert!(matches!(
        board.set_ni(2, 1),
        Err(Error::NotConfigured { chip: 2 })
    ));
    assert!(board.set_ni(4, 0).is_err());
    assert!(matches!(board.start_run(), Err(Error::BadRequest { .. })));
    assert!(matches!(board.wait_run(), Err(Error::BadRequest { .. })));
    let mut out = [UNTOUCHED; 4];
    assert!(matches!(
        board.read_results(&mut out),
        Err(Error::BadRequest { .. })
    ));
    assert_eq!(out, [UNTOUCHED; 4]);
}

#[test]
fn i_particles_go_to_their_chip_and_slot_in_one_packed_burst() {
    let g: Vec<u32> = (1..=8).collect();
    let w: Vec<u32> = (0..32).collect();
    let mut s = Script::new();
    s.open_polling(&[None, Some(gravity(1)), None, Some(wide(2, 100))])
        .burst(
            regs::ireg_packed_offset(1, 4, 2, 0).expect("slot"),
            g.clone(),
        )
        .write(Reg::ni(1).expect("chip"), 4)
        .burst(
            regs::ireg_packed_offset(3, 16, 6, 0).expect("slot"),
            w.clone(),
        )
        .write(Reg::ni(3).expect("chip"), 8);
    assert_eq!(
        regs::ireg_packed_offset(1, 4, 2, 0),
        Ok(regs::IREG_BASE + regs::IREG_CHIP_STRIDE + 2 * 16)
    );
    let mut board = s.open(quick_options()).expect("open");
    assert_eq!(board.write_i(1, 2, &g).expect("chip 1"), 2);
    board.set_ni(1, 4).expect("ni");
    assert_eq!(board.write_i(3, 6, &w).expect("chip 3"), 2);
    board.set_ni(3, 8).expect("ni");
}

/// Sets chip 0's i count to `ni` and every chip's j count to 10, then runs to DONE.
fn script_run(s: &mut Script, ni: u32) {
    s.write(Reg::ni(0).expect("chip"), ni)
        .write(Reg::NJ_ALL, 10)
        .write(Reg::PIPE_CTRL, PipeCtrl::RUN.bits())
        .read(Reg::PIPE_STATUS, BUSY)
        .read(Reg::PIPE_STATUS, BUSY)
        .read(Reg::PIPE_STATUS, DONE);
}

fn run(board: &mut Board, ni: usize) {
    board.set_ni(0, ni).expect("ni");
    board.set_nj(0xF, 10).expect("nj");
    board.run().expect("run");
}

#[test]
fn a_run_is_started_and_polled_to_done() {
    let mut s = Script::new();
    s.open_polling(&all_gravity());
    script_run(&mut s, 2);
    s.read(Reg::RUN_CYCLES_LO, 1234).read(Reg::RUN_CYCLES_HI, 1);
    let mut board = s.open(quick_options()).expect("open");
    run(&mut board, 2);
    assert_eq!(board.result_words(), 6);
    assert_eq!(board.last_run_cycles().expect("cycles"), (1 << 32) + 1234);
}

#[test]
fn a_run_that_never_finishes_times_out_resets_and_fails() {
    let mut s = Script::new();
    s.open_polling(&all_gravity())
        .write(Reg::ni(0).expect("chip"), 2)
        .write(Reg::NJ_ALL, 10)
        .write(Reg::PIPE_CTRL, PipeCtrl::RUN.bits())
        .read_repeatedly(Reg::PIPE_STATUS, BUSY)
        .recover_pipelines();
    let mut board = s.open(quick_options()).expect("open");
    board.set_ni(0, 2).expect("ni");
    board.set_nj(0xF, 10).expect("nj");
    let err = board.run().expect_err("stuck busy");
    match &err {
        Error::Stalled {
            register,
            value,
            recovery,
            ..
        } => {
            assert_eq!(register, "PIPE_STATUS@0x204");
            assert_eq!(*value, BUSY);
            assert_eq!(*recovery, Recovery::Pipelines);
        }
        other => panic!("expected a stall, got {other:?}"),
    }
    assert!(
        err.to_string().contains("waiting for the run to finish"),
        "{err}"
    );
    // The reset cleared the counts and there are no results: both refused without traffic.
    assert!(matches!(board.start_run(), Err(Error::BadRequest { .. })));
    let mut out = [UNTOUCHED; 6];
    assert!(board.read_results(&mut out).is_err());
    assert_eq!(out, [UNTOUCHED; 6]);
    // The designs survive a pipeline reset.
    assert_eq!(board.designs(), &all_gravity());
}

#[test]
fn a_pipeline_error_resets_and_fails() {
    let err_bits = PipeStatus::ERR_CHIP1.bits();
    let mut s = Script::new();
    s.open_polling(&all_gravity())
        .write(Reg::ni(0).expect("chip"), 2)
        .write(Reg::NJ_ALL, 10)
        .write(Reg::PIPE_CTRL, PipeCtrl::RUN.bits())
        .read(Reg::PIPE_STATUS, err_bits)
        .recover_pipelines();
    let mut board = s.open(quick_options()).expect("open");
    board.set_ni(0, 2).expect("ni");
    board.set_nj(0xF, 10).expect("nj");
    let err = board.run().expect_err("chip fault");
    assert!(
        matches!(err, Error::RunFailed { status, recovery: Recovery::Pipelines } if status == err_bits),
        "{err:?}"
    );
    assert!(err.to_string().contains("ERR_CHIP1"), "{err}");
}

/// The block the board writes for seq `seq` with `payload` (2 results).
fn block(seq: u32, payload: &[u64], status: u32) -> Vec<u8> {
    let mut b = vec![0u8; regs::dma_block_len(payload.len())];
    regs::write_dma_block(&mut b, seq, status, (payload.len() / 3) as u32, payload).expect("fits");
    b
}

const PAYLOAD: [u64; 6] = [11, 12, 13, 0xFFFF_FFFF_FFFF_FFF1, 22, 23];
const BLOCK_LEN: usize = 32 + 6 * 8;

/// One full DMA attempt whose engine finishes and copies `data` out.
fn attempt(s: &mut Script, seq: u32, data: Vec<u8>) {
    s.clear_header()
        .dma_start(IOVA, BLOCK_LEN, seq)
        .read(Reg::DMA_STATUS, DMA_DONE)
        .read(Reg::DMA_BYTES, BLOCK_LEN as u32)
        .dma_copy(data);
}

/// A board after a finished run with 2 results on chip 0, the DMA buffer scripted.
fn after_run(setup: impl FnOnce(&mut Script)) -> Board {
    let mut s = Script::new();
    s.open_polling(&all_gravity());
    script_run(&mut s, 2);
    s.alloc(4096, IOVA);
    setup(&mut s);
    let mut board = s.open(quick_options()).expect("open");
    run(&mut board, 2);
    board
}

#[test]
fn a_good_block_is_accepted_and_the_buffer_reused() {
    let mut board = after_run(|s| {
        attempt(s, 1, block(1, &PAYLOAD, DONE));
        // The results stay on the board: a second read, same buffer, next sequence number.
        attempt(s, 2, block(2, &PAYLOAD, DONE));
    });
    let mut out = [UNTOUCHED; 8];
    assert_eq!(board.read_results(&mut out).expect("results"), 6);
    assert_eq!(&out[..6], &PAYLOAD);
    assert_eq!(&out[6..], &[UNTOUCHED; 2]);
    let mut again = [0u64; 6];
    assert_eq!(board.read_results(&mut again).expect("results"), 6);
    assert_eq!(again, PAYLOAD);
}

/// Checks a refusal after every attempt failed: the error, the pipeline reset, and the
/// caller's buffer.
fn refused(board: &mut Board, check: impl Fn(&DmaFault) -> bool) {
    let mut out = [UNTOUCHED; 6];
    let err = board.read_results(&mut out).expect_err("refused");
    match &err {
        Error::ResultsRefused {
            attempts,
            last,
            recovery,
        } => {
            assert_eq!(*attempts, 4);
            assert!(check(last), "{last:?}");
            assert_eq!(*recovery, Recovery::Dma);
        }
        other => panic!("expected a refusal, got {other:?}"),
    }
    assert!(err.to_string().contains("after 4 DMA attempts"), "{err}");
    assert_eq!(
        out, [UNTOUCHED; 6],
        "nothing of a bad block reaches the caller"
    );
}

#[test]
fn a_stale_block_is_retried_then_refused() {
    let mut board = after_run(|s| {
        for seq in 1..=4 {
            // An intact block of an earlier transfer.
            attempt(s, seq, block(seq + 100, &PAYLOAD, DONE));
        }
        s.recover_dma();
    });
    refused(&mut board, |f| {
        matches!(
            f,
            DmaFault::Block(DmaBlockError::Stale {
                found: 104,
                expected: 4
            })
        )
    });
}

#[test]
fn a_torn_block_is_retried_then_refused() {
    let mut board = after_run(|s| {
        for seq in 1..=4 {
            let mut b = block(seq, &PAYLOAD, DONE);
            // Part of the payload from elsewhere: the CRC no longer matches.
            b[regs::DMA_HEADER_LEN + 9] ^= 0x40;
            attempt(s, seq, b);
        }
        s.recover_dma();
    });
    refused(&mut board, |f| {
        matches!(f, DmaFault::Block(DmaBlockError::Checksum { .. }))
    });
}

#[test]
fn a_short_transfer_is_retried_then_refused() {
    let mut board = after_run(|s| {
        for seq in 1..=4 {
            s.clear_header()
                .dma_start(IOVA, BLOCK_LEN, seq)
                .read(Reg::DMA_STATUS, DMA_DONE)
                .read(Reg::DMA_BYTES, (BLOCK_LEN - 8) as u32);
        }
        s.recover_dma();
    });
    refused(&mut board, |f| {
        matches!(
            f,
            DmaFault::Length {
                bytes: 72,
                needed: 80
            }
        )
    });
}

#[test]
fn a_dma_bus_error_is_retried_then_refused() {
    let bus = DmaStatus::ERR_BUS.bits();
    let mut board = after_run(|s| {
        for seq in 1..=4 {
            s.clear_header()
                .dma_start(IOVA, BLOCK_LEN, seq)
                .read(Reg::DMA_STATUS, bus);
        }
        s.recover_dma();
    });
    refused(
        &mut board,
        |f| matches!(f, DmaFault::Bus { status } if *status == bus),
    );
}

#[test]
fn a_torn_block_then_a_good_one_is_accepted() {
    let mut board = after_run(|s| {
        let mut torn = block(1, &PAYLOAD, DONE);
        torn[BLOCK_LEN - 8] = 0; // the trailer of another transfer
        attempt(s, 1, torn);
        attempt(s, 2, block(2, &PAYLOAD, DONE));
    });
    let mut out = [UNTOUCHED; 6];
    assert_eq!(board.read_results(&mut out).expect("second try"), 6);
    assert_eq!(out, PAYLOAD);
}

#[test]
fn a_refused_dma_request_is_not_retried() {
    let align = DmaStatus::ERR_ALIGN.bits();
    let mut board = after_run(|s| {
        s.clear_header()
            .dma_start(IOVA, BLOCK_LEN, 1)
            .read(Reg::DMA_STATUS, align)
            .recover_dma();
    });
    let mut out = [UNTOUCHED; 6];
    let err = board.read_results(&mut out).expect_err("refused");
    assert!(
        matches!(err, Error::DmaRefused { status, recovery: Recovery::Dma } if status == align),
        "{err:?}"
    );
    assert_eq!(out, [UNTOUCHED; 6]);
}

#[test]
fn a_run_error_in_the_block_is_never_data() {
    // (A run's error is the pipelines': they are reset, unlike after a DMA failure.)
    let failed = DONE | PipeStatus::ERR_CHIP0.bits();
    let mut board = after_run(|s| {
        attempt(s, 1, block(1, &PAYLOAD, failed));
        s.recover_pipelines();
    });
    let mut out = [UNTOUCHED; 6];
    let err = board.read_results(&mut out).expect_err("run failed");
    assert!(
        matches!(err, Error::RunFailed { status, .. } if status == PipeStatus::ERR_CHIP0.bits()),
        "{err:?}"
    );
    assert_eq!(out, [UNTOUCHED; 6]);
}

#[test]
fn a_dma_that_never_finishes_times_out_and_resets() {
    let mut board = after_run(|s| {
        s.clear_header()
            .dma_start(IOVA, BLOCK_LEN, 1)
            .read_repeatedly(Reg::DMA_STATUS, DmaStatus::BUSY.bits())
            .recover_dma();
    });
    let mut out = [UNTOUCHED; 6];
    let err = board.read_results(&mut out).expect_err("stuck");
    assert!(
        matches!(&err, Error::Stalled { register, recovery: Recovery::Dma, .. } if register == "DMA_STATUS@0x314"),
        "{err:?}"
    );
    assert_eq!(out, [UNTOUCHED; 6]);
}

#[test]
fn a_result_buffer_too_small_is_refused_without_traffic() {
    let mut s = Script::new();
    s.open_polling(&all_gravity());
    script_run(&mut s, 2);
    let mut board = s.open(quick_options()).expect("open");
    run(&mut board, 2);
    let mut out = [UNTOUCHED; 5];
    let err = board.read_results(&mut out).expect_err("small");
    assert!(
        matches!(err, Error::ResultBufferTooSmall { len: 5, needed: 6 }),
        "{err:?}"
    );
    assert_eq!(out, [UNTOUCHED; 5]);
}

#[test]
fn a_buffer_above_4_gib_is_refused_before_the_dma() {
    let mut s = Script::new();
    s.open_polling(&all_gravity());
    script_run(&mut s, 2);
    s.alloc(4096, 0x1_0000_0000);
    let mut board = s.open(quick_options()).expect("open");
    run(&mut board, 2);
    let mut out = [UNTOUCHED; 6];
    let err = board.read_results(&mut out).expect_err("above 4 GiB");
    assert!(
        matches!(err, Error::Interface(regs::RegError::BadDmaRequest { .. })),
        "{err:?}"
    );
}

#[test]
fn the_dma_buffer_grows_only_when_a_run_needs_more() {
    let big = progrape_driver::board::Design {
        id: 9,
        geometry: regs::ChipGeometry::new(64, 4, 1024, 16, 16, 8).expect("geometry"),
    };
    let one: Vec<u64> = (0..8).collect();
    let many: Vec<u64> = (0..2048).map(|k| k * 3).collect();
    let block_of = |seq, p: &[u64], results| {
        let mut b = vec![0u8; regs::dma_block_len(p.len())];
        regs::write_dma_block(&mut b, seq, DONE, results, p).expect("fits");
        b
    };
    let mut s = Script::new();
    s.open_polling(&[Some(big), None, None, None]);
    let scripted_run = |s: &mut Script, ni: u32| {
        s.write(Reg::ni(0).expect("chip"), ni)
            .write(Reg::nj(0).expect("chip"), 10)
            .write(Reg::PIPE_CTRL, PipeCtrl::RUN.bits())
            .read(Reg::PIPE_STATUS, DONE);
    };
    scripted_run(&mut s, 1);
    s.alloc(4096, IOVA).clear_header().dma_start(IOVA, 96, 1);
    s.read(Reg::DMA_STATUS, DMA_DONE)
        .read(Reg::DMA_BYTES, 96)
        .dma_copy(block_of(1, &one, 1));
    scripted_run(&mut s, 1);
    s.clear_header().dma_start(IOVA, 96, 2);
    s.read(Reg::DMA_STATUS, DMA_DONE)
        .read(Reg::DMA_BYTES, 96)
        .dma_copy(block_of(2, &one, 1));
    scripted_run(&mut s, 256);
    let len = regs::dma_block_len(2048);
    s.alloc(20480, 0x20_0000)
        .clear_header()
        .dma_start(0x20_0000, len, 3);
    s.read(Reg::DMA_STATUS, DMA_DONE)
        .read(Reg::DMA_BYTES, len as u32)
        .dma_copy(block_of(3, &many, 256));
    let mut board = s.open(quick_options()).expect("open");
    let mut out = vec![UNTOUCHED; 2048];
    for ni in [1, 1, 256] {
        board.set_ni(0, ni).expect("ni");
        board.set_nj(0b0001, 10).expect("nj");
        board.run().expect("run");
        let n = board.read_results(&mut out).expect("results");
        assert_eq!(n, ni * 8);
        let expect = if ni == 1 { &one } else { &many };
        assert_eq!(&out[..n], expect.as_slice());
    }
}

/// The run and the DMA wait on the interrupt; after each one the driver acknowledges
/// INT_STATUS (W1C) and only then unmasks (INTx: in the other order the still-asserted line
/// signals again at once).
fn waits_on_the_interrupt(mode: InterruptMode) {
    let mut s = Script::new();
    s.board_checks(caps(true)).chips(&all_gravity());
    s.dev
        .expect_enable_interrupts()
        .times(1)
        .in_sequence(&mut s.seq)
        .return_once(move || Ok(mode));
    s.reset(ResetBits::PIPE | ResetBits::DMA)
        .write(Reg::ni(0).expect("chip"), 2)
        .write(Reg::NJ_ALL, 10)
        .write(Reg::INT_STATUS, Irq::all().bits())
        .write(
            Reg::INT_MASK,
            (Irq::RUN_DONE | Irq::DMA_DONE | Irq::ERROR).bits(),
        )
        .write(Reg::PIPE_CTRL, PipeCtrl::RUN.bits());
    let unmask = |s: &mut Script| {
        s.dev
            .expect_unmask_interrupt()
            .times(1)
            .in_sequence(&mut s.seq)
            .return_once(|| Ok(()));
    };
    let interrupt = |s: &mut Script| {
        s.dev
            .expect_wait_interrupt()
            .withf(|t| *t > Duration::ZERO)
            .times(1)
            .in_sequence(&mut s.seq)
            .return_once(|_| Ok(WaitOutcome::Interrupt { count: 1 }));
    };
    interrupt(&mut s);
    s.read(Reg::INT_STATUS, Irq::RUN_DONE.bits())
        .write(Reg::INT_STATUS, Irq::RUN_DONE.bits());
    unmask(&mut s);
    s.read(Reg::PIPE_STATUS, DONE)
        .alloc(4096, IOVA)
        .clear_header()
        .dma_start(IOVA, BLOCK_LEN, 1);
    interrupt(&mut s);
    s.read(Reg::INT_STATUS, Irq::DMA_DONE.bits())
        .write(Reg::INT_STATUS, Irq::DMA_DONE.bits());
    unmask(&mut s);
    s.read(Reg::DMA_STATUS, DMA_DONE)
        .read(Reg::DMA_BYTES, BLOCK_LEN as u32)
        .dma_copy(block(1, &PAYLOAD, DONE));
    let mut opts = quick_options();
    opts.interrupts = true;
    let mut board = s.open(opts).expect("open");
    assert_eq!(board.interrupt_mode(), mode);
    run(&mut board, 2);
    let mut out = [UNTOUCHED; 6];
    assert_eq!(board.read_results(&mut out).expect("results"), 6);
    assert_eq!(out, PAYLOAD);
}

#[test]
fn with_msi_the_run_and_the_dma_wait_on_the_interrupt() {
    waits_on_the_interrupt(InterruptMode::Msi);
}

#[test]
fn with_intx_each_wait_acknowledges_then_unmasks() {
    waits_on_the_interrupt(InterruptMode::Intx);
}

#[test]
fn a_pipeline_reset_that_hangs_escalates_to_a_board_reset() {
    let mut s = Script::new();
    s.open_polling(&all_gravity())
        .write(Reg::ni(0).expect("chip"), 2)
        .write(Reg::NJ_ALL, 10)
        .write(Reg::PIPE_CTRL, PipeCtrl::RUN.bits())
        .read(Reg::PIPE_STATUS, PipeStatus::ERR_NJ.bits())
        .snapshot()
        .write(Reg::RESET, (ResetBits::PIPE | ResetBits::DMA).bits())
        .read_repeatedly(Reg::STATUS, regs::BoardStatus::RESET_BUSY.bits())
        .reset(ResetBits::BOARD);
    let mut board = s.open(quick_options()).expect("open");
    board.set_ni(0, 2).expect("ni");
    board.set_nj(0xF, 10).expect("nj");
    let err = board.run().expect_err("ERR_NJ");
    assert!(
        matches!(
            err,
            Error::RunFailed {
                recovery: Recovery::Board,
                ..
            }
        ),
        "{err:?}"
    );
    assert!(err.to_string().contains("configure it again"), "{err}");
    assert_eq!(
        board.designs(),
        &[None; 4],
        "a board reset unconfigures every chip"
    );
}

#[test]
fn a_board_gone_during_recovery_is_reported_as_gone() {
    let mut s = Script::new();
    s.open_polling(&all_gravity())
        .write(Reg::ni(0).expect("chip"), 2)
        .write(Reg::NJ_ALL, 10)
        .write(Reg::PIPE_CTRL, PipeCtrl::RUN.bits())
        .read(Reg::PIPE_STATUS, PipeStatus::ERR_CHIP3.bits())
        .read(Reg::STATUS, 0xFFFF_FFFF);
    let mut board = s.open(quick_options()).expect("open");
    board.set_ni(0, 2).expect("ni");
    board.set_nj(0xF, 10).expect("nj");
    let err = board.run().expect_err("gone");
    assert!(
        matches!(&err, Error::Transport(TransportError::BoardVanished { register, .. }) if register == "STATUS@0x024"),
        "{err:?}"
    );
}

#[test]
fn reset_by_the_caller_waits_checks_and_forgets() {
    let mut s = Script::new();
    s.open_polling(&all_gravity())
        .write(Reg::RESET, ResetBits::BOARD.bits())
        .read(Reg::STATUS, regs::BoardStatus::RESET_BUSY.bits())
        .read(Reg::STATUS, 0)
        .read(Reg::ID, regs::ID_MAGIC)
        .write(Reg::RESET, ResetBits::DMA.bits())
        .read_repeatedly(Reg::STATUS, regs::BoardStatus::RESET_BUSY.bits());
    let mut board = s.open(quick_options()).expect("open");
    board.reset(ResetBits::BOARD).expect("reset");
    assert_eq!(board.designs(), &[None; 4]);
    let err = board.reset(ResetBits::DMA).expect_err("stuck");
    assert!(matches!(err, Error::ResetFailed { .. }), "{err:?}");
    assert!(err.to_string().contains("RESET_BUSY"), "{err}");
}

#[test]
fn a_device_error_during_a_write_resets_and_is_returned() {
    let mut s = Script::new();
    s.open_polling(&all_gravity())
        .write(Reg::JMEM_CHIPMASK, 0xF);
    s.dev
        .expect_write_burst()
        .times(1)
        .in_sequence(&mut s.seq)
        .return_once(|_, _, _| {
            Err(TransportError::OutOfBounds {
                bar: 1,
                offset: 0,
                width: 16,
                len: 0,
            })
        });
    s.recover_pipelines();
    let mut board = s.open(quick_options()).expect("open");
    let err = board.write_j(0xF, &[1, 2, 3, 4]).expect_err("device error");
    match &err {
        Error::WriteFailed {
            what: "j-particles",
            memory: "j-memory",
            recovery: Recovery::Pipelines,
            source,
        } => assert!(
            matches!(
                **source,
                Error::Transport(TransportError::OutOfBounds { bar: 1, .. })
            ),
            "{source:?}"
        ),
        other => panic!("expected a failed write, got {other:?}"),
    }
    // The message must not claim the j-memory was kept as it was.
    let msg = err.to_string();
    assert!(
        msg.contains("the j-memory is partly rewritten, so write the j-particles again"),
        "{msg}"
    );
}

#[test]
fn a_snapshot_read_error_after_a_failure_does_not_hide_the_cause() {
    let mut s = Script::new();
    s.open_polling(&all_gravity())
        .write(Reg::ni(0).expect("chip"), 2)
        .write(Reg::NJ_ALL, 10)
        .write(Reg::PIPE_CTRL, PipeCtrl::RUN.bits())
        .read(Reg::PIPE_STATUS, PipeStatus::ERR_NJ.bits());
    // The first snapshot read fails with a device error; the reset still happens and the
    // run's failure is what is returned.
    s.dev
        .expect_read32()
        .withf(|b, o| *b == progrape_driver::board::BAR0 && *o == u64::from(Reg::STATUS.offset()))
        .times(1)
        .in_sequence(&mut s.seq)
        .return_once(|_, _| {
            Err(TransportError::OutOfBounds {
                bar: 0,
                offset: 0x24,
                width: 4,
                len: 0,
            })
        });
    s.read(Reg::PIPE_STATUS, 0)
        .read(Reg::DMA_STATUS, 0)
        .reset(ResetBits::PIPE | ResetBits::DMA);
    let mut board = s.open(quick_options()).expect("open");
    board.set_ni(0, 2).expect("ni");
    board.set_nj(0xF, 10).expect("nj");
    let err = board.run().expect_err("ERR_NJ");
    assert!(
        matches!(
            err,
            Error::RunFailed {
                recovery: Recovery::Pipelines,
                ..
            }
        ),
        "{err:?}"
    );
}
