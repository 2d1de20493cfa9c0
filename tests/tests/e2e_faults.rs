//! End to end under injected faults: every fault of the mock board, once and persistent,
//! during a whole step (configure, j-particles, i-particles, run, DMA) of `gravity_g5`
//! through the driver. Each ends in a clean error or a correct retry, never in wrong
//! data: a result that comes back equals the direct emulator bit for bit, and a refused
//! DMA leaves the caller's buffer as it was. After an error the board is usable again.

mod e2e_common;

use e2e_common::*;
use pgr::emu::HostArrays;
use progrape_driver::board::{BoardOptions, ConfigStep, DmaFault, Recovery};
use progrape_driver::{Error, TransportError};
use progrape_mock::{Fault, MockConfig, Persistence};

const N: usize = 40;

fn data() -> (HostArrays, HostArrays) {
    let (x, m) = gravity_particles(9, N, 0.45, 0.01);
    let j = HostArrays::new(N).with("x", x.clone()).with("m", m);
    let i = HostArrays::new(N).with("x", x).with("eps2", vec![1e-4]);
    (i, j)
}

/// One whole step: configure all four chips, then the force calculation (40 i over chips
/// 0..2, 40 j in one chunk).
fn step(rig: &mut Rig, i: &HostArrays, j: &HostArrays) -> Result<ChunkResults, RunError> {
    rig.configure()?;
    run_on_board(rig, i, j, N)
}

/// After an error: faults cleared, the board opened again and reconfigured, and the same
/// step gives the right answer.
fn recover_and_check(rig: &mut Rig, i: &HostArrays, j: &HostArrays, direct: &ChunkResults) {
    rig.mock.clear_faults();
    rig.reopen();
    let again = step(rig, i, j).expect("the step after recovery");
    assert_same("after recovery", &again, direct);
}

fn faults() -> Vec<Fault> {
    vec![
        Fault::DmaError,
        Fault::TornBlock,
        Fault::StaleBlock,
        Fault::StuckRunBusy,
        Fault::StuckDmaBusy,
        Fault::ConfigCrcError { chip: 0 },
        Fault::ConfigCrcError { chip: 3 },
        Fault::Vanish,
    ]
}

/// What the driver must make of each fault.
fn check_outcome(fault: Fault, p: Persistence, r: &Result<ChunkResults, RunError>) {
    use Persistence::{Always, Once};
    let what = format!("{fault:?} {p:?}");
    match (fault, p, r) {
        // Bad DMA blocks once: retried, the right data (checked by the caller).
        (Fault::DmaError | Fault::TornBlock | Fault::StaleBlock, Once, Ok(_)) => {}
        // Always: refused after 1 + 3 attempts, the DMA engine reset (results kept).
        (
            Fault::DmaError | Fault::TornBlock | Fault::StaleBlock,
            Always,
            Err(RunError::Driver(Error::ResultsRefused {
                attempts: 4,
                last,
                recovery: Recovery::Dma,
            })),
        ) => {
            let expected = match fault {
                Fault::DmaError => matches!(last, DmaFault::Bus { .. }),
                _ => matches!(last, DmaFault::Block(_)),
            };
            assert!(expected, "{what}: last fault {last:?}");
        }
        (
            Fault::StuckRunBusy,
            _,
            Err(RunError::Driver(Error::Stalled {
                recovery: Recovery::Pipelines,
                ..
            })),
        ) => {}
        (
            Fault::StuckDmaBusy,
            _,
            Err(RunError::Driver(Error::Stalled {
                recovery: Recovery::Dma,
                ..
            })),
        ) => {}
        // A CRC error once: that chip is configured again and the step succeeds.
        (Fault::ConfigCrcError { .. }, Once, Ok(_)) => {}
        (
            Fault::ConfigCrcError { chip },
            Always,
            Err(RunError::Driver(Error::ConfigFailed {
                chip: c,
                step: ConfigStep::Crc,
                recovery: Recovery::Board,
                ..
            })),
        ) if *c == chip => {}
        (
            Fault::Vanish,
            _,
            Err(RunError::Driver(Error::Transport(TransportError::BoardVanished { .. }))),
        ) => {}
        (_, _, other) => panic!("{what}: unexpected outcome {other:?}"),
    }
}

#[test]
fn every_fault_once_and_always_during_a_step() {
    let (i, j) = data();
    let mut rig = Rig::shipped("gravity_g5");
    let direct = run_direct(rig.codec(), &i, &j, N);
    assert_same(
        "no fault",
        &step(&mut rig, &i, &j).expect("clean step"),
        &direct,
    );
    for fault in faults() {
        for p in [Persistence::Once, Persistence::Always] {
            rig.mock.inject(fault, p);
            let r = step(&mut rig, &i, &j);
            check_outcome(fault, p, &r);
            match r {
                Ok(board) => assert_same(&format!("{fault:?} {p:?}"), &board, &direct),
                Err(_) => recover_and_check(&mut rig, &i, &j, &direct),
            }
            rig.mock.clear_faults();
        }
    }
}

/// The faults of the result transfer, with the caller's buffer watched: a refused read
/// leaves it untouched, and after setting the counts again the run is retried correctly.
#[test]
fn a_refused_read_leaves_the_buffer_alone() {
    let (i, j) = data();
    let mut rig = Rig::shipped("gravity_g5");
    let direct = run_direct(rig.codec(), &i, &j, N);
    let g = rig.geometry();
    let iw = rig.codec().encode(pgr::ir::Role::I, &i).expect("i words");
    let jw = rig.codec().encode(pgr::ir::Role::J, &j).expect("j words");
    rig.board().write_j(0xF, &jw).expect("j");
    let slots = g.slots();
    let set_counts = |rig: &mut Rig| {
        rig.board().set_nj(0xF, N).expect("nj");
        for c in 0..4 {
            let (lo, hi) = ((c * slots).min(N), ((c + 1) * slots).min(N));
            rig.board()
                .write_i(c, 0, &iw[lo * g.iwords()..hi * g.iwords()])
                .expect("i");
            rig.board().set_ni(c, hi - lo).expect("ni");
        }
    };
    const SENTINEL: u64 = 0xDEAD_BEEF_F00D_CAFE;
    let words = N * g.fwords();
    for (fault, p) in [
        (Fault::DmaError, Persistence::Always),
        (Fault::TornBlock, Persistence::Always),
        (Fault::StaleBlock, Persistence::Always),
        (Fault::StuckDmaBusy, Persistence::Once),
        (Fault::Vanish, Persistence::Once),
    ] {
        set_counts(&mut rig);
        rig.board().run().expect("run");
        rig.mock.inject(fault, p);
        let mut out = vec![SENTINEL; words];
        let r = rig.board().read_results(&mut out);
        assert!(r.is_err(), "{fault:?} {p:?}: {r:?}");
        assert!(
            out.iter().all(|&w| w == SENTINEL),
            "{fault:?}: the buffer was written"
        );
        rig.mock.clear_faults();
        // Retry: after a pipeline reset the counts are gone, after a vanished read
        // nothing was reset; either way set them and run again.
        set_counts(&mut rig);
        rig.board().run().expect("run again");
        let n = rig.board().read_results(&mut out).expect("read again");
        assert_eq!(n, words);
        let dev = rig.codec().result_words(&out, N).expect("unpack");
        assert_eq!(dev, direct.words[0], "{fault:?}: the retried results");
    }
}

/// The same with interrupts off: the driver polls, the waits still end.
#[test]
fn faults_while_polling() {
    let (i, j) = data();
    let opts = BoardOptions {
        interrupts: false,
        ..BoardOptions::default()
    };
    let cfg = MockConfig {
        busy_polls: 3,
        ..MockConfig::default()
    };
    let mut rig = Rig::new(shipped("gravity_g5"), cfg, opts);
    let direct = run_direct(rig.codec(), &i, &j, N);
    for fault in [Fault::TornBlock, Fault::StaleBlock, Fault::DmaError] {
        rig.mock.inject(fault, Persistence::Once);
        let r = step(&mut rig, &i, &j);
        check_outcome(fault, Persistence::Once, &r);
        assert_same(&format!("{fault:?} polling"), &r.expect("retried"), &direct);
    }
    rig.mock.inject(Fault::StuckRunBusy, Persistence::Once);
    let r = step(&mut rig, &i, &j);
    check_outcome(Fault::StuckRunBusy, Persistence::Once, &r);
    rig.mock.clear_faults();
    rig.reopen();
    assert_same(
        "polling after recovery",
        &step(&mut rig, &i, &j).expect("step"),
        &direct,
    );
}
