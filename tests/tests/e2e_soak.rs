//! 10^4 runs in a row through the driver on the mock board with `PgrEngine` chips
//! (`gravity_g5`, small N): every run's results are checked against the direct emulator,
//! and neither the mapped DMA nor the board's memory nor the process's resident memory
//! grows.

mod e2e_common;

use e2e_common::*;
use pgr::emu::{DeviceWords, Evaluator, HostArrays};
use pgr::ir::Role;

const RUNS: usize = 10_000;
const NJ: usize = 16;

/// Resident set size in bytes (Linux), if readable.
fn rss_bytes() -> Option<u64> {
    let statm = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: u64 = statm.split_whitespace().nth(1)?.parse().ok()?;
    Some(pages * 4096)
}

#[test]
fn ten_thousand_runs_without_growth() {
    let mut rig = Rig::shipped("gravity_g5");
    let g = rig.geometry();
    let (iw, fw, slots) = (g.iwords(), g.fwords(), g.slots());

    let (x, m) = gravity_particles(1, NJ, 0.45, 0.01);
    let j = HostArrays::new(NJ).with("x", x).with("m", m);
    let jw = rig.codec().encode(Role::J, &j).expect("j words");
    rig.board().write_j(0xF, &jw).expect("j-particles");
    rig.board().set_nj(0xF, NJ).expect("nj");

    // Eight i-sets of 2 to 40 particles (so the result block changes size), with their
    // expected accumulator words from the emulator called directly.
    let sets: Vec<(Vec<u32>, DeviceWords)> = (0..8)
        .map(|k| {
            let n = [2, 9, 40, 16, 5, 33, 24, 1][k];
            let (x, _) = gravity_particles(100 + k as u64, n, 0.45, 0.01);
            let i = HostArrays::new(n).with("x", x).with("eps2", vec![1e-4]);
            let words = rig.codec().encode(Role::I, &i).expect("i words");
            let eval = Evaluator::Fast {
                threads: 1,
                block: 0,
            };
            let direct = rig
                .emulator()
                .run(&i, &j, rig.codec().params(), eval)
                .expect("direct run");
            (words, direct.words)
        })
        .collect();

    let mut out = vec![0u64; 4 * slots * fw];
    let mut warm = None;
    let mut rss_warm = None;
    for run in 0..RUNS {
        let (words, expected) = &sets[run % sets.len()];
        let n = expected.n;
        for c in 0..4 {
            let (lo, hi) = ((c * slots).min(n), ((c + 1) * slots).min(n));
            if hi > lo {
                rig.board()
                    .write_i(c, 0, &words[lo * iw..hi * iw])
                    .expect("i-particles");
            }
            rig.board().set_ni(c, hi - lo).expect("ni");
        }
        rig.board().run().expect("run");
        let got = rig.board().read_results(&mut out).expect("results");
        assert_eq!(got, n * fw);
        let dev = rig.codec().result_words(&out[..got], n).expect("unpack");
        assert_eq!(&dev, expected, "run {run}");
        if run == 99 {
            warm = Some(rig.mock.stats());
            rss_warm = rss_bytes();
        }
    }
    let (before, after) = (warm.expect("warm-up stats"), rig.mock.stats());
    eprintln!("after warm-up: {before:?}\nafter {RUNS} runs: {after:?}");
    assert_eq!(after.runs, before.runs + (RUNS - 100) as u64);
    assert_eq!(after.dma_blocks, before.dma_blocks + (RUNS - 100) as u64);
    assert_eq!(after.dma_buffers_live, 1, "one result buffer, reused");
    assert_eq!(after.dma_bytes_mapped, before.dma_bytes_mapped);
    assert_eq!(after.dma_bytes_mapped_peak, before.dma_bytes_mapped_peak);
    assert_eq!(
        after.dma_allocs, before.dma_allocs,
        "no buffer allocated after warm-up"
    );
    assert_eq!(after.internal_bytes, before.internal_bytes);
    match (rss_warm, rss_bytes()) {
        (Some(a), Some(b)) => {
            eprintln!("resident: {a} bytes after warm-up, {b} after {RUNS} runs");
            assert!(
                b < a + (8 << 20),
                "resident memory grew from {a} to {b} bytes over {RUNS} runs"
            );
        }
        _ => eprintln!("NOTE: /proc/self/statm unreadable, resident memory not checked"),
    }
}
