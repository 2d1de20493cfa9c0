//! The mock board computing a run ahead (`MockConfig::speculate`): when the host has
//! written the next run's i-registers before it looks at the board, the engine computes
//! that run with the one in flight, and a `RUN` with exactly those inputs takes the
//! results. These tests drive the driver's calls by hand, in orders that make the
//! speculation hit and miss (new i-registers, a new NI, a new j-memory, a new design,
//! the same run twice), and check that every run's DMA results equal bit for bit those
//! of a board that computes each run at `RUN`, and that hits and misses happened. With
//! `MockConfig::parallel_chips` (the default) the run ahead computes in the background
//! beside the run in flight; without, in the same engine call.

mod common;

use common::{gas, next};
use pgr::emu::{Evaluator, HostArrays};
use pgr::ir::Role;
use progrape::{OpenOptions, Session};
use progrape_mock::pgr_engine::PgrEngine;
use progrape_mock::{Engine, EngineError, Identity, Job, MockBoard, MockConfig, MockStats};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

fn gravity(n: usize, seed: u64) -> HostArrays {
    let mut s = seed | 1;
    HostArrays::new(n)
        .with("x", (0..3 * n).map(|_| 0.8 * next(&mut s) - 0.4).collect())
        .with(
            "m",
            (0..n).map(|_| (0.5 + next(&mut s)) / n as f64).collect(),
        )
        .with("eps2", vec![1e-4])
}

/// A session on a fresh mock board with `speculate` as given, `name` loaded.
fn session(name: &str, speculate: bool, threads: usize) -> (Session, MockBoard) {
    session_with(
        name,
        MockConfig {
            speculate,
            ..MockConfig::default()
        },
        threads,
    )
}

/// A session on a fresh mock board built with `cfg`, `name` loaded.
fn session_with(name: &str, cfg: MockConfig, threads: usize) -> (Session, MockBoard) {
    let eval = Evaluator::Fast { threads, block: 0 };
    let mock = MockBoard::new(cfg, |_| Box::new(PgrEngine::with_evaluator(eval))).expect("mock");
    let mut s = Session::on_mock_board(mock.clone(), &OpenOptions::default()).expect("open");
    s.load_shipped(name).expect("shipped pipeline");
    (s, mock)
}

/// One step of a script of driver calls.
#[derive(Debug, Clone, Copy)]
enum Step {
    /// Write j-set `k` into all chips' j-memory and set NJ.
    LoadJ(usize),
    /// Write j-set `k` into the j-memory of the chips of `mask` and set their NJ.
    LoadJTo {
        k: usize,
        mask: u32,
    },
    /// Write i-batch `k` (from particle `k * 7`) into every chip, `ni` slots each.
    WriteI {
        k: usize,
        ni: usize,
    },
    /// Write i-batch `k` into chip `chip` only.
    WriteChip {
        chip: usize,
        k: usize,
        ni: usize,
    },
    /// Set chip `chip`'s NI.
    SetNi {
        chip: usize,
        ni: usize,
    },
    Start,
    /// Wait for the run and read its results.
    WaitRead,
    /// Reload the pipeline into all four chips (a new configuration: new identities).
    Reload,
}

/// Runs `script` and returns the results of every `WaitRead`, the board's counters and
/// its modelled time.
fn play(
    name: &str,
    cfg: MockConfig,
    threads: usize,
    script: &[Step],
) -> (Vec<Vec<u64>>, MockStats, f64) {
    let (mut s, mock) = session_with(name, cfg, threads);
    let g = s.geometry().expect("geometry");
    let (iw, fw, slots) = (g.iwords(), g.fwords(), g.slots());
    let make = |n: usize, seed: u64| {
        if name.starts_with("sph") {
            gas(seed, n, 50.0)
        } else {
            gravity(n, seed)
        }
    };
    let codec = s.codec().expect("codec").clone();
    let i_all = codec
        .encode(Role::I, &make(8 * 4 * slots, 7))
        .expect("i words");
    let js: Vec<Vec<u32>> = [11u64, 12]
        .iter()
        .map(|&seed| codec.encode(Role::J, &make(300, seed)).expect("j words"))
        .collect();
    let batch = |k: usize, chip: usize, ni: usize| {
        let first = (k * 7 + chip * slots) % (8 * 4 * slots - slots);
        &i_all[first * iw..(first + ni) * iw]
    };
    let mut out = Vec::new();
    let mut results = vec![0u64; 4 * slots * fw];
    for &step in script {
        let b = s.board();
        match step {
            Step::LoadJ(k) => {
                b.write_j(0xF, &js[k]).expect("write j");
                b.set_nj(0xF, js[k].len() / g.jwords()).expect("nj");
            }
            Step::LoadJTo { k, mask } => {
                b.write_j(mask, &js[k]).expect("write j");
                b.set_nj(mask, js[k].len() / g.jwords()).expect("nj");
            }
            Step::WriteI { k, ni } => {
                for c in 0..4 {
                    b.write_i(c, 0, batch(k, c, ni)).expect("write i");
                    b.set_ni(c, ni).expect("ni");
                }
            }
            Step::WriteChip { chip, k, ni } => {
                b.write_i(chip, 0, batch(k, chip, ni)).expect("write i");
                b.set_ni(chip, ni).expect("ni");
            }
            Step::SetNi { chip, ni } => b.set_ni(chip, ni).expect("ni"),
            Step::Start => b.start_run().expect("run"),
            Step::WaitRead => {
                b.wait_run().expect("wait");
                let n = b.read_results(&mut results).expect("results");
                out.push(results[..n].to_vec());
            }
            Step::Reload => s.configure().expect("reload"),
        }
    }
    (out, mock.stats(), mock.elapsed_seconds())
}

/// The script: overlapped runs (hits), then each way of changing the inputs after the
/// run ahead was computed (misses).
fn script(slots: usize) -> Vec<Step> {
    use Step::*;
    let full = slots;
    let part = slots.div_ceil(2);
    vec![
        LoadJ(0),
        WriteI { k: 0, ni: full },
        // Overlapped: batch k+1 written while batch k runs.
        Start,
        WriteI { k: 1, ni: full },
        WaitRead,
        Start,
        WriteI { k: 2, ni: full },
        WaitRead,
        Start,
        WriteI { k: 3, ni: part },
        WaitRead,
        Start,
        WriteI { k: 4, ni: full },
        WaitRead,
        // The run ahead (batch 4) is computed at this wait; then chip 2 gets other
        // i-particles before RUN: a miss.
        Start,
        WriteI { k: 5, ni: full },
        WaitRead,
        WriteChip {
            chip: 2,
            k: 6,
            ni: full,
        },
        Start,
        WriteI { k: 1, ni: full },
        WaitRead,
        // A new NI on one chip after the run ahead: a miss.
        SetNi { chip: 1, ni: 1 },
        Start,
        WriteI { k: 2, ni: full },
        WaitRead,
        // Another j-memory after the run ahead: a miss, and the run sees the new j.
        LoadJ(1),
        Start,
        WriteI { k: 3, ni: full },
        WaitRead,
        // The chips reconfigured after the run ahead: a miss.
        Reload,
        LoadJ(1),
        WriteI { k: 3, ni: full },
        Start,
        WaitRead,
        // The same inputs twice (nothing written in between): nothing to compute ahead.
        Start,
        WaitRead,
        // Fewer chips active in the next run.
        WriteI { k: 0, ni: full },
        Start,
        SetNi { chip: 3, ni: 0 },
        SetNi { chip: 2, ni: 0 },
        WaitRead,
        Start,
        WaitRead,
    ]
}

fn check(name: &str, threads: usize) {
    let slots = {
        let (s, _) = session(name, false, 1);
        s.geometry().expect("geometry").slots()
    };
    let steps = script(slots);
    let cfg = |speculate, parallel_chips| MockConfig {
        speculate,
        parallel_chips,
        ..MockConfig::default()
    };
    let (plain, plain_stats, plain_time) = play(name, cfg(false, true), threads, &steps);
    assert_eq!(plain_stats.runs_ahead, 0, "{name}");
    assert_eq!(plain_stats.runs_ahead_missed, 0, "{name}");
    // In the background beside the run in flight, and (without parallel chips) two runs
    // in one engine call.
    for parallel_chips in [true, false] {
        let (ahead, stats, time) = play(name, cfg(true, parallel_chips), threads, &steps);
        let how = format!("{name}, parallel_chips {parallel_chips}");
        assert_eq!(plain.len(), ahead.len());
        for (k, (a, b)) in plain.iter().zip(&ahead).enumerate() {
            assert_eq!(a, b, "{how}: run {k} differs with runs computed ahead");
        }
        assert_eq!(stats.runs, plain_stats.runs, "{how}");
        // Hits: batches 1, 2, 3 of the overlapped start, and a few after.
        assert!(stats.runs_ahead >= 3, "{how}: {stats:?}");
        // Misses: new i, new NI, new j, new design.
        assert!(stats.runs_ahead_missed >= 4, "{how}: {stats:?}");
        // The same registers, DMA traffic and modelled time either way.
        assert_eq!(stats.dma_blocks, plain_stats.dma_blocks, "{how}");
        assert_eq!(stats.dma_bytes, plain_stats.dma_bytes, "{how}");
        assert_eq!(stats.pio_bytes, plain_stats.pio_bytes, "{how}");
        assert_eq!(time, plain_time, "{how}: modelled seconds");
    }
}

#[test]
fn runs_computed_ahead_equal_runs_computed_at_run_gravity() {
    check("gravity_g5", 2);
    check("gravity_g5", 1);
}

#[test]
fn runs_computed_ahead_equal_runs_computed_at_run_sph() {
    check("sph_density", 2);
}

/// Chips of one design with different j-memories (chips 0, 1 one j-set, chips 2, 3
/// another), runs overlapped and computed ahead: each chip's results are those of a board
/// whose chips all hold that chip's j-set.
#[test]
fn chips_with_different_j_memories_compute_ahead_each_with_its_own() {
    use Step::*;
    for name in ["gravity_g5", "sph_density"] {
        let slots = session(name, false, 1)
            .0
            .geometry()
            .expect("geometry")
            .slots();
        let runs = |loads: &[Step]| {
            let mut steps = loads.to_vec();
            steps.push(WriteI { k: 0, ni: slots });
            for k in 1..4 {
                steps.extend([Start, WriteI { k, ni: slots }, WaitRead]);
            }
            steps.extend([Start, WaitRead]);
            steps
        };
        let mixed = runs(&[LoadJTo { k: 0, mask: 0x3 }, LoadJTo { k: 1, mask: 0xC }]);
        let (got, stats, _) = play(name, MockConfig::default(), 2, &mixed);
        assert!(stats.runs_ahead >= 3, "{name}: {stats:?}");
        let (all0, ..) = play(name, MockConfig::default(), 2, &runs(&[LoadJ(0)]));
        let (all1, ..) = play(name, MockConfig::default(), 2, &runs(&[LoadJ(1)]));
        assert_eq!(got.len(), 4);
        for (k, out) in got.iter().enumerate() {
            let half = out.len() / 2;
            assert_eq!(out[..half], all0[k][..half], "{name}: run {k}, chips 0, 1");
            assert_eq!(out[half..], all1[k][half..], "{name}: run {k}, chips 2, 3");
            assert_ne!(
                all0[k][half..],
                all1[k][half..],
                "{name}: the j-sets differ"
            );
        }
    }
}

/// The whole runtime path (overlapped PIO, several j-memory loads) gives the same forces
/// with and without runs computed ahead, and most runs are computed ahead: in the
/// background beside the run in flight (the default), or two runs in one engine call
/// (without `parallel_chips`, which keeps every computation on the host's thread).
#[test]
fn session_runs_agree_and_compute_ahead() {
    let i = gravity(700, 3);
    let j = gravity(900, 5);
    let mut out = Vec::new();
    for (speculate, parallel_chips) in [(false, true), (true, true), (true, false)] {
        let cfg = MockConfig {
            speculate,
            parallel_chips,
            ..MockConfig::default()
        };
        let (mut s, mock) = session_with("gravity_g5", cfg, 2);
        let r = s.run_chunks(&i, &j, 400).expect("run");
        let stats = mock.stats();
        // 700 i in batches of 64: 11 runs per j chunk, 3 chunks.
        let ahead = match (speculate, parallel_chips) {
            (false, _) => 0,
            // The first run of a chunk is computed when the host looks at it, the second
            // goes to the background then, and each run's look sends the next: 10 of 11.
            (true, true) => 3 * 10,
            // Runs pair up: a run computed when the host looks takes the next one with it,
            // which its RUN then finds done, so 5 of each chunk's 11.
            (true, false) => 3 * 5,
        };
        assert_eq!(stats.runs_ahead, ahead, "{stats:?}");
        assert_eq!(stats.runs_ahead_missed, 0, "{stats:?}");
        out.push(r);
    }
    assert_eq!(out[0], out[1]);
    assert_eq!(out[0], out[2]);
}

/// A chip's emulator that panics in its engine call number `PANIC_AT` (counted over the
/// board's chips from when the counter is armed with 1), to fail a run computed in the
/// background or beside one.
struct Flaky {
    inner: PgrEngine,
    calls: Arc<AtomicUsize>,
}

/// The call that panics, counting from 1 after arming.
const PANIC_AT: usize = 3;

impl Flaky {
    fn tick(&self) {
        let armed = self.calls.load(Ordering::SeqCst);
        if armed > 0 && self.calls.fetch_add(1, Ordering::SeqCst) == PANIC_AT {
            panic!("Flaky: engine call {PANIC_AT} fails (a test)");
        }
    }
}

impl Engine for Flaky {
    fn load(&mut self, payload: &[u8]) -> Result<Identity, EngineError> {
        self.inner.load(payload)
    }
    fn compute(&mut self, job: &Job<'_>, results: &mut [u64]) -> Result<(), EngineError> {
        self.tick();
        self.inner.compute(job, results)
    }
    fn batches(&self) -> bool {
        true
    }
    fn compute_batch(
        &mut self,
        jobs: &[Job<'_>],
        results: &mut [&mut [u64]],
    ) -> Vec<Result<(), EngineError>> {
        self.tick();
        self.inner.compute_batch(jobs, results)
    }
    fn compute_batch_alone(
        &mut self,
        jobs: &[Job<'_>],
        results: &mut [&mut [u64]],
    ) -> Vec<Result<(), EngineError>> {
        self.tick();
        self.inner.compute_batch_alone(jobs, results)
    }
}

/// An engine that panics in a run computed beside another fails that run with an error
/// (not the host), the engine comes home, and the board computes the same bits as
/// before afterwards.
#[test]
fn a_panicking_engine_in_a_run_computed_ahead_fails_the_run_and_the_board_goes_on() {
    let calls = Arc::new(AtomicUsize::new(0));
    let eval = Evaluator::Fast {
        threads: 2,
        block: 0,
    };
    let mock = MockBoard::new(MockConfig::default(), |_| {
        Box::new(Flaky {
            inner: PgrEngine::with_evaluator(eval),
            calls: Arc::clone(&calls),
        })
    })
    .expect("mock");
    let mut s = Session::on_mock_board(mock.clone(), &OpenOptions::default()).expect("open");
    s.load_shipped("gravity_g5").expect("shipped pipeline");
    s.set_params(&[("mmin", 1e-3)]).expect("params");
    // 700 i in batches of 64: 11 runs, one j-memory load.
    let (i, j) = (gravity(700, 3), gravity(300, 5));
    let want = s.run(&i, &j).expect("healthy run");
    let ahead = mock.stats().runs_ahead;
    assert!(ahead >= 9, "runs computed in the background: {ahead}");
    calls.store(1, Ordering::SeqCst);
    let failed = s.run(&i, &j);
    assert!(failed.is_err(), "a run whose engine panicked must fail");
    assert!(
        calls.load(Ordering::SeqCst) > PANIC_AT,
        "the panicking call happened"
    );
    calls.store(0, Ordering::SeqCst);
    let again = s.run(&i, &j).expect("the board goes on");
    if let Some(d) = again.first_bit_difference(&want) {
        panic!("after the failed run: {d}");
    }
}
