//! The driver's own protocols ([`Board`]) running on the software board: identify,
//! configure all four chips, write j- and i-particles through the packed windows, run and
//! read the results by DMA, compared with the test engine's expected results computed from
//! the host's particle arrays. With MSI, INTx and polling; with every injected fault once
//! (a correct retry, the right results) and persistent (the documented error, the caller's
//! buffer untouched); and 10^4 runs in a row without growth of mapped DMA or of the
//! board's buffers.

mod common;

use std::time::Duration;

use common::*;
use progrape_driver::board::{
    Board, BoardOptions, ChipLoad, ConfigStep, Design, DmaFault, Recovery, Timeouts,
};
use progrape_driver::bus::InterruptMode;
use progrape_driver::{Error, TransportError};
use progrape_iface::DmaBlockError;
use progrape_mock::{Fault, MockBoard, MockConfig, Persistence, TimingModel, config_image};

/// i-particles per chip: chip 2 stays idle.
const NI: [usize; 4] = [8, 3, 0, 5];
/// j-particles (the test design holds 64).
const NJ: usize = 40;
/// What the caller's result buffer holds before a read.
const UNTOUCHED: u64 = 0xDEAD_BEEF_DEAD_BEEF;

/// Short timeouts, so that the stuck-busy cases stay quick when polling.
fn options(interrupts: bool) -> BoardOptions {
    let t = Duration::from_millis(20);
    BoardOptions {
        interrupts,
        timeouts: Timeouts {
            reset: t,
            init: t,
            done: t,
            dma: t,
            run_margin: t,
        },
        ..BoardOptions::default()
    }
}

/// A mock board, the driver on it, and the host's copy of the particles.
struct Rig {
    mock: MockBoard,
    board: Board,
    d: TestDesign,
    image: Vec<u8>,
    js: Vec<Vec<u32>>,
    is: Vec<Vec<Vec<u32>>>,
}

impl Rig {
    fn open(cfg: MockConfig, interrupts: bool) -> Rig {
        let mock = board(cfg);
        let board = Board::open(Box::new(mock.clone()), options(interrupts)).expect("open");
        let d = TestDesign::small();
        let image = config_image(&d.payload()).expect("image");
        let js = particles(3, NJ, d.jwords as usize);
        let is = (0..4)
            .map(|c| particles(100 * (c as u32 + 1), NI[c], d.iwords as usize))
            .collect();
        Rig {
            mock,
            board,
            d,
            image,
            js,
            is,
        }
    }

    fn design(&self) -> Design {
        Design {
            id: self.d.design_id,
            geometry: self.d.geometry(),
        }
    }

    /// All four chips with the same bitstream (the broadcast path).
    fn configure(&mut self) -> Result<(), Error> {
        let design = self.design();
        let loads: Vec<ChipLoad<'_>> = (0..4)
            .map(|chip| ChipLoad {
                chip,
                payload: &self.image,
                expected: design,
            })
            .collect();
        self.board.configure(&loads)
    }

    fn write_j(&mut self) -> Result<(), Error> {
        let flat: Vec<u32> = self.js.iter().flatten().copied().collect();
        assert_eq!(self.board.write_j(0xF, &flat)?, NJ);
        self.board.set_nj(0xF, NJ)
    }

    fn write_i(&mut self) -> Result<(), Error> {
        for (c, &ni) in NI.iter().enumerate() {
            let flat: Vec<u32> = self.is[c].iter().flatten().copied().collect();
            assert_eq!(self.board.write_i(c, 0, &flat)?, ni);
            self.board.set_ni(c, ni)?;
        }
        Ok(())
    }

    /// The counts again, as a caller does after [`Recovery::Pipelines`].
    fn set_counts(&mut self) -> Result<(), Error> {
        self.board.set_nj(0xF, NJ)?;
        for (c, &ni) in NI.iter().enumerate() {
            self.board.set_ni(c, ni)?;
        }
        Ok(())
    }

    fn read(&mut self, out: &mut [u64]) -> Result<usize, Error> {
        self.board.read_results(out)
    }

    /// The results the test engine must give, from the host's own arrays.
    fn expected(&self) -> Vec<u64> {
        self.is
            .iter()
            .flat_map(|is| expected(&self.js, is, &self.d))
            .collect()
    }

    fn words(&self) -> usize {
        NI.iter().sum::<usize>() * self.d.fwords as usize
    }

    /// Configure, write, run, read: the results, checked.
    fn full_cycle(&mut self) {
        self.configure().expect("configure");
        self.write_j().expect("j");
        self.write_i().expect("i");
        self.board.run().expect("run");
        self.check_results();
    }

    fn check_results(&mut self) {
        let mut out = vec![UNTOUCHED; self.words() + 2];
        assert_eq!(self.read(&mut out).expect("results"), self.words());
        assert_eq!(&out[..self.words()], self.expected().as_slice());
        assert_eq!(
            &out[self.words()..],
            &[UNTOUCHED; 2],
            "nothing past the results"
        );
    }

    /// A read that must fail and leave the caller's buffer as it was.
    fn read_fails(&mut self) -> Error {
        let mut out = vec![UNTOUCHED; self.words()];
        let err = self.read(&mut out).expect_err("the read must fail");
        assert!(
            out.iter().all(|&w| w == UNTOUCHED),
            "{err}: the caller's buffer was touched"
        );
        err
    }
}

/// The interrupt setups: the board's offer, whether the driver asks, busy polls.
const MODES: [(InterruptMode, bool, u32, InterruptMode); 6] = [
    (InterruptMode::Msi, true, 0, InterruptMode::Msi),
    (InterruptMode::Msi, true, 3, InterruptMode::Msi),
    (InterruptMode::Intx, true, 0, InterruptMode::Intx),
    (InterruptMode::Intx, true, 3, InterruptMode::Intx),
    (InterruptMode::Polling, true, 3, InterruptMode::Polling),
    (InterruptMode::Msi, false, 3, InterruptMode::Polling),
];

fn cfg(offer: InterruptMode, busy_polls: u32) -> MockConfig {
    MockConfig {
        interrupts: offer,
        busy_polls,
        ..MockConfig::default()
    }
}

#[test]
fn the_whole_protocol_with_msi_intx_and_polling() {
    for (offer, ask, polls, mode) in MODES {
        let mut rig = Rig::open(cfg(offer, polls), ask);
        let what = format!("{offer:?} asked {ask} polls {polls}");
        assert_eq!(rig.board.interrupt_mode(), mode, "{what}");
        assert_eq!(rig.board.info().caps.nchip(), 4);
        assert_eq!(rig.board.info().clock_khz, 133_333);
        assert_eq!(rig.board.designs(), &[None; 4], "{what}");
        rig.configure().expect("configure");
        let design = rig.design();
        assert_eq!(rig.board.designs(), &[Some(design); 4], "{what}");
        // identify reads the same back from the board.
        assert_eq!(rig.board.identify().expect("identify"), [Some(design); 4]);
        // The packed window: the mask write and ONE burst of NJ x 3 words.
        let before = rig.mock.stats();
        let flat: Vec<u32> = rig.js.iter().flatten().copied().collect();
        rig.board.write_j(0xF, &flat).expect("j");
        let after = rig.mock.stats();
        assert_eq!(after.pio_transfers - before.pio_transfers, 2, "{what}");
        assert_eq!(
            after.pio_bytes - before.pio_bytes,
            4 + 4 * flat.len() as u64,
            "{what}"
        );
        rig.board.set_nj(0xF, NJ).expect("nj");
        rig.write_i().expect("i");
        rig.board.run().expect("run");
        let cycles = NJ as u64 * u64::from(rig.d.nvmp) + u64::from(rig.d.latency);
        assert_eq!(rig.board.last_run_cycles().expect("cycles"), cycles);
        rig.check_results();
        // Results stay on the board: a second read gives them again.
        rig.check_results();
        // New i-particles on chip 1, the same j-memory: a second run.
        rig.is[1] = particles(777, NI[1], rig.d.iwords as usize);
        rig.write_i().expect("i again");
        rig.board.run().expect("run again");
        rig.check_results();
        // Every wait on an interrupt woke on a real one: no spurious wake-up (INTx
        // unmasked before the acknowledge) and no timeout (INTx never unmasked).
        let st = rig.mock.stats();
        assert_eq!((st.irq_spurious, st.irq_timeouts), (0, 0), "{what}: {st:?}");
        if mode == InterruptMode::Polling {
            assert_eq!(st.irq_wakeups, 0, "{what}");
        } else {
            // Two runs and three result DMAs: one wake-up each at least.
            assert!(st.irq_wakeups >= 5, "{what}: {st:?}");
        }
    }
}

#[test]
fn configuration_data_goes_by_fifo_writes() {
    let mut rig = Rig::open(MockConfig::default(), true);
    let before = rig.mock.stats();
    rig.configure().expect("configure");
    let after = rig.mock.stats();
    // Four PROGs, one FIFO write of the whole image to CFG_DATA_ALL; no per-word writes.
    assert!(
        after.pio_transfers - before.pio_transfers <= 4 + 1,
        "{} transfers",
        after.pio_transfers - before.pio_transfers
    );
    assert_eq!(
        after.pio_bytes - before.pio_bytes,
        4 * 4 + rig.image.len() as u64
    );
}

/// 16 000 gravity-sized j-particles (4 words) through the driver: the mask write and four
/// packed bursts of 64 KiB, not one burst per particle. With a per-transfer cost of 1 us in
/// the model, the simulated PIO time is 5 us of fixed cost plus the bytes at the PIO rate
/// (one burst per particle would have paid 16 000 us of fixed cost).
#[test]
fn sixteen_thousand_gravity_j_particles_cost_four_bursts() {
    let timing = TimingModel {
        pio_setup_s: 1e-6,
        ..TimingModel::seed()
    };
    let mock = board(MockConfig {
        timing,
        ..MockConfig::default()
    });
    let mut b = Board::open(Box::new(mock.clone()), options(true)).expect("open");
    let d = TestDesign {
        design_id: 0x6_0000_0001,
        npipe: 16,
        nvmp: 1,
        depth: 16384,
        jwords: 4,
        iwords: 4,
        fwords: 3,
        latency: 50,
        fail: false,
    };
    let image = config_image(&d.payload()).expect("image");
    let design = Design {
        id: d.design_id,
        geometry: d.geometry(),
    };
    let loads: Vec<ChipLoad<'_>> = (0..4)
        .map(|chip| ChipLoad {
            chip,
            payload: &image,
            expected: design,
        })
        .collect();
    b.configure(&loads).expect("configure");
    let words = words(5, 16_000 * 4);
    let (t0, s0) = (mock.elapsed_seconds(), mock.stats());
    assert_eq!(b.write_j(0xF, &words).expect("j"), 16_000);
    let (t1, s1) = (mock.elapsed_seconds(), mock.stats());
    assert_eq!(s1.pio_transfers - s0.pio_transfers, 1 + 4);
    // The mask (one 32-bit store) and the bursts (64-bit stores).
    let bytes = 4.0 + 4.0 * words.len() as f64;
    let stores = 1.0 + (words.len() / 2) as f64;
    let want = 5.0 * timing.pio_setup_s
        + stores * timing.pio_transaction_s
        + bytes / timing.pio_bytes_per_s;
    assert!(((t1 - t0) - want).abs() < 1e-9, "{} vs {want}", t1 - t0);
    // A run over all 16 000 reads back what the engine computes from the host's arrays.
    b.set_nj(0xF, 16_000).expect("nj");
    let is = particles(9, 16, 4);
    let flat: Vec<u32> = is.iter().flatten().copied().collect();
    b.write_i(3, 0, &flat).expect("i");
    b.set_ni(3, 16).expect("ni");
    b.run().expect("run");
    let mut out = vec![0u64; 48];
    assert_eq!(b.read_results(&mut out).expect("results"), 48);
    let js: Vec<Vec<u32>> = words.chunks(4).map(<[u32]>::to_vec).collect();
    assert_eq!(out, expected(&js, &is, &d));
}

/// A DMA fault once: the driver tries again and returns the right results.
#[test]
fn dma_faults_once_are_retried_to_the_right_results() {
    for (offer, ask, polls, _) in [MODES[0], MODES[3], MODES[4]] {
        for fault in [Fault::DmaError, Fault::TornBlock, Fault::StaleBlock] {
            let mut rig = Rig::open(cfg(offer, polls), ask);
            rig.configure().expect("configure");
            rig.write_j().expect("j");
            rig.write_i().expect("i");
            rig.board.run().expect("run");
            let blocks = rig.mock.stats().dma_blocks;
            rig.mock.inject(fault, Persistence::Once);
            rig.check_results();
            assert!(rig.mock.armed_faults().is_empty(), "{fault:?} fired");
            // A bus abort writes no block; a torn or stale one is a block refused.
            let want = if fault == Fault::DmaError { 1 } else { 2 };
            assert_eq!(rig.mock.stats().dma_blocks - blocks, want, "{fault:?}");
        }
    }
}

/// A DMA fault every time: no data, the documented error, a DMA-only reset that keeps the
/// run's results on the board; once the fault is gone the same results are read again
/// without running again, and a new run works too.
#[test]
fn persistent_dma_faults_refuse_the_results() {
    for (offer, ask, polls, _) in [MODES[0], MODES[4]] {
        for fault in [Fault::DmaError, Fault::TornBlock, Fault::StaleBlock] {
            let mut rig = Rig::open(cfg(offer, polls), ask);
            rig.configure().expect("configure");
            rig.write_j().expect("j");
            rig.write_i().expect("i");
            rig.board.run().expect("run");
            rig.mock.inject(fault, Persistence::Always);
            let err = rig.read_fails();
            match &err {
                Error::ResultsRefused {
                    attempts,
                    last,
                    recovery,
                } => {
                    assert_eq!(*attempts, 4, "{err}");
                    assert_eq!(*recovery, Recovery::Dma, "{err}");
                    let ok = match fault {
                        Fault::DmaError => matches!(last, DmaFault::Bus { .. }),
                        Fault::TornBlock => {
                            matches!(last, DmaFault::Block(DmaBlockError::Checksum { .. }))
                        }
                        _ => matches!(last, DmaFault::Block(DmaBlockError::Stale { .. })),
                    };
                    assert!(ok, "{fault:?}: {err}");
                }
                other => panic!("{fault:?}: expected ResultsRefused, got {other:?}"),
            }
            assert!(
                err.to_string().contains("no valid result block after 4"),
                "{err}"
            );
            assert!(err.to_string().contains("results are kept"), "{err}");
            // The DMA reset kept the results: with the fault gone they read back whole,
            // no run in between.
            let runs = rig.mock.stats().runs;
            rig.mock.clear_faults();
            rig.check_results();
            assert_eq!(rig.mock.stats().runs, runs, "no run between the reads");
            rig.set_counts().expect("counts");
            rig.board.run().expect("run after recovery");
            rig.check_results();
        }
    }
}

#[test]
fn stuck_busy_bits() {
    for (offer, ask, polls, _) in [MODES[0], MODES[2], MODES[4]] {
        // A run that never finishes, once: Stalled, the pipelines reset; j-memory and
        // i-registers survive, so setting the counts and running again gives the results.
        let mut rig = Rig::open(cfg(offer, polls), ask);
        rig.configure().expect("configure");
        rig.write_j().expect("j");
        rig.write_i().expect("i");
        rig.mock.inject(Fault::StuckRunBusy, Persistence::Once);
        let err = rig.board.run().expect_err("stuck run");
        match &err {
            Error::Stalled {
                register, recovery, ..
            } => {
                assert_eq!(register, "PIPE_STATUS@0x204");
                assert_eq!(*recovery, Recovery::Pipelines);
            }
            other => panic!("expected Stalled, got {other:?}"),
        }
        assert!(matches!(rig.read_fails(), Error::BadRequest { .. }));
        rig.set_counts().expect("counts");
        rig.board.run().expect("run");
        rig.check_results();

        // A DMA that never finishes, once: Stalled on DMA_STATUS, buffer untouched; the
        // DMA-only reset kept the results, so they read back without a run.
        rig.mock.inject(Fault::StuckDmaBusy, Persistence::Once);
        let err = rig.read_fails();
        assert!(
            matches!(&err, Error::Stalled { register, recovery: Recovery::Dma, .. }
                if register == "DMA_STATUS@0x314"),
            "{err:?}"
        );
        rig.check_results();
        rig.set_counts().expect("counts");
        rig.board.run().expect("run");
        rig.check_results();

        // Persistent: every run stalls, every DMA stalls, never any data.
        rig.mock.inject(Fault::StuckRunBusy, Persistence::Always);
        for _ in 0..2 {
            rig.set_counts().expect("counts");
            assert!(matches!(
                rig.board.run(),
                Err(Error::Stalled {
                    recovery: Recovery::Pipelines,
                    ..
                })
            ));
            assert!(matches!(rig.read_fails(), Error::BadRequest { .. }));
        }
        rig.mock.clear_faults();
        rig.set_counts().expect("counts");
        rig.board.run().expect("run");
        rig.mock.inject(Fault::StuckDmaBusy, Persistence::Always);
        assert!(matches!(rig.read_fails(), Error::Stalled { .. }));
        rig.set_counts().expect("counts");
        rig.board.run().expect("run");
        assert!(matches!(rig.read_fails(), Error::Stalled { .. }));
    }
}

#[test]
fn configuration_crc_errors() {
    for (offer, ask, polls, _) in [MODES[0], MODES[4]] {
        // Once, on chip 2 of a broadcast: chip 2 alone is loaded again; all four run.
        let mut rig = Rig::open(cfg(offer, polls), ask);
        rig.mock
            .inject(Fault::ConfigCrcError { chip: 2 }, Persistence::Once);
        rig.configure().expect("a CRC error is tried again");
        assert!(rig.mock.armed_faults().is_empty());
        assert_eq!(rig.board.designs(), &[Some(rig.design()); 4]);
        rig.write_j().expect("j");
        rig.write_i().expect("i");
        rig.board.run().expect("run");
        rig.check_results();

        // Persistent: ConfigFailed naming chip 2 and the CRC step, the board reset, so
        // nothing is configured and no results can be read.
        let mut rig = Rig::open(cfg(offer, polls), ask);
        rig.mock
            .inject(Fault::ConfigCrcError { chip: 2 }, Persistence::Always);
        let err = rig.configure().expect_err("CRC every time");
        match &err {
            Error::ConfigFailed {
                chip,
                step,
                recovery,
                ..
            } => {
                assert_eq!((*chip, *step), (2, ConfigStep::Crc), "{err}");
                assert_eq!(*recovery, Recovery::Board, "{err}");
            }
            other => panic!("expected ConfigFailed, got {other:?}"),
        }
        assert!(err.to_string().contains("configure it again"), "{err}");
        assert_eq!(rig.board.designs(), &[None; 4]);
        assert!(
            rig.mock.identity(0).is_none(),
            "the board reset unconfigured it"
        );
        assert!(matches!(
            rig.write_j(),
            Err(Error::NotConfigured { chip: 0 })
        ));
        assert!(matches!(rig.read_fails(), Error::BadRequest { .. }));
        rig.mock.clear_faults();
        rig.full_cycle();
    }
}

/// Step `step` of a cycle: configure, j, i, run, read into `out`.
fn do_step(rig: &mut Rig, step: usize, out: &mut [u64]) -> Result<(), Error> {
    match step {
        0 => rig.configure(),
        1 => rig.write_j(),
        2 => rig.write_i(),
        3 => rig.board.run(),
        _ => rig.read(out).map(drop),
    }
}

/// A one-read glitch before each step: the step either absorbs it (a poll reads again) or
/// fails with BoardVanished and nothing else; repeating that step then works, and the
/// results are right.
#[test]
fn a_vanish_glitch_is_reported_and_the_step_can_be_repeated() {
    for (offer, ask, polls, _) in [MODES[0], MODES[2], MODES[4]] {
        let mut rig = Rig::open(cfg(offer, polls), ask);
        let mut vanished = 0;
        for step in 0..5 {
            rig.mock.inject(Fault::Vanish, Persistence::Once);
            let mut out = vec![UNTOUCHED; rig.words()];
            match do_step(&mut rig, step, &mut out) {
                Ok(()) => {}
                Err(e @ Error::Transport(TransportError::BoardVanished { .. })) => {
                    vanished += 1;
                    assert!(out.iter().all(|&w| w == UNTOUCHED), "step {step}: {e}");
                    assert!(e.to_string().contains("the board is gone"), "{e}");
                    do_step(&mut rig, step, &mut out)
                        .unwrap_or_else(|e| panic!("step {step} again: {e}"));
                }
                Err(e) => panic!("step {step}: expected BoardVanished, got {e:?}"),
            }
            if step == 4 {
                assert_eq!(out, rig.expected(), "{offer:?}");
            }
        }
        assert!(vanished > 0, "{offer:?}: no step saw the glitch");
        assert!(rig.mock.armed_faults().is_empty());
    }
}

/// A board that stays gone: BoardVanished, the buffer untouched, and no reset (the
/// results are still on the board when it comes back).
#[test]
fn a_vanished_board_is_reported_and_not_reset() {
    for (offer, ask, polls, _) in [MODES[0], MODES[4]] {
        let mut rig = Rig::open(cfg(offer, polls), ask);
        rig.configure().expect("configure");
        rig.write_j().expect("j");
        rig.write_i().expect("i");
        rig.board.run().expect("run");
        rig.mock.inject(Fault::Vanish, Persistence::Always);
        let err = rig.read_fails();
        assert!(
            matches!(err, Error::Transport(TransportError::BoardVanished { .. })),
            "{err:?}"
        );
        assert!(matches!(
            rig.board.run(),
            Err(Error::Transport(TransportError::BoardVanished { .. }))
        ));
        let err = rig.configure().expect_err("gone");
        assert!(
            matches!(err, Error::Transport(TransportError::BoardVanished { .. })),
            "{err:?}"
        );
        rig.mock.clear_faults();
        // Nothing was reset: the chips are configured (the failed configure wrote into a
        // vanished board) and a new run reads back correctly.
        assert!(rig.mock.identity(3).is_some());
        rig.board.identify().expect("identify");
        rig.set_counts().expect("counts");
        rig.board.run().expect("run");
        rig.check_results();
    }
}

/// 10^4 runs in a row through the driver: the DMA buffer is allocated once and reused,
/// mapped bytes and the board's own buffers stay flat, every result is right.
#[test]
fn ten_thousand_runs_without_growth() {
    const RUNS: usize = 10_000;
    let mut rig = Rig::open(MockConfig::default(), true);
    rig.configure().expect("configure");
    rig.write_j().expect("j");
    rig.write_i().expect("i");
    rig.board.run().expect("run");
    rig.check_results();
    let first = rig.mock.stats();
    assert_eq!(first.dma_buffers_live, 1);
    let mut out = vec![0u64; rig.words()];
    for k in 0..RUNS {
        // New i-particles on chip 0 every run, new j-particles now and then.
        rig.is[0] = particles(10_000 + k as u32, NI[0], rig.d.iwords as usize);
        let flat: Vec<u32> = rig.is[0].iter().flatten().copied().collect();
        rig.board.write_i(0, 0, &flat).expect("i");
        if k % 1000 == 999 {
            rig.js = particles(k as u32, NJ, rig.d.jwords as usize);
            rig.write_j().expect("j");
        }
        rig.board.run().expect("run");
        assert_eq!(rig.read(&mut out).expect("results"), rig.words());
        if out != rig.expected() {
            panic!("run {k}: wrong results");
        }
    }
    let last = rig.mock.stats();
    assert_eq!(last.runs - first.runs, RUNS as u64);
    assert_eq!(last.dma_blocks - first.dma_blocks, RUNS as u64);
    assert_eq!(last.dma_buffers_live, first.dma_buffers_live);
    assert_eq!(last.dma_allocs, first.dma_allocs, "the buffer is reused");
    assert_eq!(last.dma_frees, first.dma_frees);
    assert_eq!(last.dma_bytes_mapped, first.dma_bytes_mapped);
    assert_eq!(last.dma_bytes_mapped_peak, first.dma_bytes_mapped_peak);
    assert_eq!(last.internal_bytes, first.internal_bytes);
}

/// What RUN latches (docs/bioler3-interface.md 3.1): i-particles and counts written while
/// a run is busy are for the next run and leave the running one alone; a j-memory write
/// while busy is refused by the driver and, done behind its back, dropped by the board
/// with ERR_JMEM.
#[test]
fn run_latches_the_i_registers_and_counts_and_refuses_j_writes_while_busy() {
    for (offer, ask, polls, _) in MODES {
        let what = format!("{offer:?} asked {ask} polls {polls}");
        let mut rig = Rig::open(cfg(offer, polls), ask);
        rig.full_cycle();
        let first = rig.expected();
        // Start a run of the first batch, then write a second batch while it runs.
        rig.board.start_run().expect("start");
        assert!(rig.board.run_in_progress());
        let second: Vec<Vec<Vec<u32>>> = (0..4)
            .map(|c| particles(7 + 50 * c as u32, NI[3 - c], rig.d.iwords as usize))
            .collect();
        for c in 0..4 {
            let flat: Vec<u32> = second[c].iter().flatten().copied().collect();
            rig.board.write_i(c, 0, &flat).expect("i while busy");
            rig.board.set_ni(c, NI[3 - c]).expect("ni while busy");
        }
        let e = rig
            .board
            .write_j(0xF, &[0; 3])
            .expect_err("j while a run is busy");
        assert!(
            e.to_string().contains("a run is in progress"),
            "{what}: {e}"
        );
        rig.board.wait_run().expect("the first batch's run");
        let mut out = vec![UNTOUCHED; first.len()];
        assert_eq!(rig.read(&mut out).expect("results"), first.len(), "{what}");
        assert_eq!(out, first, "{what}: the running batch kept its i-particles");
        // The next run computes the batch written during the first.
        rig.board.run().expect("the second batch's run");
        let want: Vec<u64> = second
            .iter()
            .flat_map(|is| expected(&rig.js, is, &rig.d))
            .collect();
        let mut out = vec![UNTOUCHED; want.len()];
        assert_eq!(rig.read(&mut out).expect("results"), want.len(), "{what}");
        assert_eq!(out, want, "{what}: the staged batch");
    }
    // Behind the driver's back: a j-memory write while BUSY is dropped, flagged ERR_JMEM,
    // and the next run is refused until the pipelines are reset.
    let mut rig = Rig::open(cfg(InterruptMode::Polling, 3), false);
    rig.full_cycle();
    let dev: &dyn progrape_driver::bus::Device = &rig.mock;
    w(dev, progrape_iface::Reg::PIPE_CTRL, 1);
    assert_ne!(r(dev, progrape_iface::Reg::PIPE_STATUS) & 1, 0, "BUSY");
    dev.write_burst(progrape_driver::board::BAR1, 0, &[0xAAAA_AAAA; 3])
        .expect("the write itself");
    let status =
        progrape_iface::PipeStatus::from_bits_retain(r(dev, progrape_iface::Reg::PIPE_STATUS));
    assert!(
        status.contains(progrape_iface::PipeStatus::ERR_JMEM),
        "{status:?}"
    );
    while r(dev, progrape_iface::Reg::PIPE_STATUS) & 1 != 0 {}
    // The run's block reports the flag: the driver refuses the results (the caller's
    // buffer untouched) and resets the pipelines, which clears it.
    let e = rig.read_fails();
    assert!(
        matches!(
            e,
            Error::RunFailed {
                status,
                recovery: Recovery::Pipelines,
            } if status & progrape_iface::PipeStatus::ERR_JMEM.bits() != 0
        ),
        "{e:?}"
    );
    // The dropped write changed nothing: after the counts again, the same results.
    rig.set_counts().expect("counts again");
    rig.board.run().expect("runs after the reset");
    rig.check_results();
}
