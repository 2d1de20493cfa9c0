//! End to end, gravity: each shipped gravity container loaded into all four chips of a
//! mock board (chips computing with `PgrEngine`) through the driver's `Board::configure`;
//! a few hundred particles with i over the chips and their pipeline slots and j in chunks
//! of the j-memory; results by DMA; compared bit for bit with calling the emulator
//! directly on the same host data.

mod e2e_common;

use e2e_common::*;
use pgr::emu::HostArrays;
use pgr::ir::Role;
use progrape_bitstreams::Bitstream;
use progrape_bitstreams::pgb::BuildOptions;
use progrape_driver::Error;
use progrape_driver::board::BoardOptions;
use progrape_mock::MockConfig;

/// The direct-summation float64 accelerations `a_i = sum_j m_j (x_j - x_i) / (r^2 +
/// eps^2)^(3/2)` (coincident pairs skipped), for a sanity check of the physics.
fn float64_accel(i: &HostArrays, j: &HostArrays) -> Vec<f64> {
    let (xi, xj, mj) = (&i.values["x"], &j.values["x"], &j.values["m"]);
    let eps2 = i.values["eps2"][0];
    let mut a = vec![0.0; 3 * i.n];
    for p in 0..i.n {
        for q in 0..j.n {
            let d: Vec<f64> = (0..3).map(|k| xj[3 * q + k] - xi[3 * p + k]).collect();
            let r2 = d.iter().map(|v| v * v).sum::<f64>();
            if r2 == 0.0 {
                continue;
            }
            let f = mj[q] / (r2 + eps2).powf(1.5);
            for k in 0..3 {
                a[3 * p + k] += f * d[k];
            }
        }
    }
    a
}

/// The median over i of |a_board - a_64| / |a_64|.
fn median_rel_error(a: &[f64], reference: &[f64]) -> f64 {
    let mut e: Vec<f64> = a
        .chunks(3)
        .zip(reference.chunks(3))
        .map(|(x, y)| {
            let d: f64 = x.iter().zip(y).map(|(p, q)| (p - q) * (p - q)).sum();
            let n: f64 = y.iter().map(|q| q * q).sum();
            (d / n).sqrt()
        })
        .collect();
    e.sort_by(f64::total_cmp);
    e[e.len() / 2]
}

struct Case {
    name: &'static str,
    half: f64,
    m_lo: f64,
    eps2: f64,
    /// Host parameters (the force accumulator's unit scales with `mmin`).
    params: &'static [(&'static str, f64)],
    /// Median relative error of the summed force against float64 that the format allows:
    /// the pair rms bound of `docs/accuracy.md` (log(17, 8) pipelines 4e-3: ~8 units of at
    /// most 2^-9 each; float(8, 23) 5e-7: ~12 roundings of 2^-24). A sum of pair forces
    /// whose errors are independent has a relative error of about that rms or less (less
    /// where the pulls add up), so the median over i stays under it unless bits are lost.
    tolerance: f64,
}

fn gravity_case(case: &Case, n: usize, chunk: usize) {
    let mut rig = Rig::shipped(case.name);
    rig.set_params(case.params);
    let (x, m) = gravity_particles(7, n, case.half, case.m_lo);
    let j = HostArrays::new(n).with("x", x.clone()).with("m", m);
    // i: the same particles, and the softening, one value for all.
    let i = HostArrays::new(n)
        .with("x", x)
        .with("eps2", vec![case.eps2]);
    let board = run_on_board(&mut rig, &i, &j, chunk).expect("the run on the board");
    let direct = run_direct(rig.codec(), &i, &j, chunk);
    assert_same(case.name, &board, &direct);
    assert_eq!(board.words.len(), n.div_ceil(chunk), "j went in chunks");

    // The host's sum over chunks (`progrape::accumulate`): the gravity accumulators are
    // fixed point, summed over the chunks modulo 2^64 as the board adds, so the total is the
    // one of a j-memory holding every j at once.
    let total = sum_chunks(rig.codec(), &board);
    let one = rig
        .emulator()
        .run(&i, &j, rig.codec().params(), DIRECT_EVAL)
        .expect("one direct run over all j");
    // The same sum without `accumulate`'s code: each chunk's words as signed 64-bit
    // integers added in i128, wrapped to 64 bits at the end, are the one-run words.
    let fix_widths: Vec<u32> = rig
        .emulator()
        .pipeline()
        .interface
        .vars
        .iter()
        .filter(|v| v.role == Role::Result)
        .flat_map(|v| match v.format {
            pgr::format::Format::Fix(f) => std::iter::repeat_n(f.bits(), v.len as usize),
            _ => panic!("{}: result {} is not fixed point", case.name, v.host),
        })
        .collect();
    assert!(
        fix_widths.iter().all(|&b| b == 64),
        "{}: 64-bit accumulators",
        case.name
    );
    for (k, want) in one.words.words.iter().enumerate() {
        let s: i128 = board
            .words
            .iter()
            .map(|c| c.words[k] as u64 as i64 as i128)
            .sum();
        assert_eq!(
            s as u64 as u128,
            *want,
            "{}: i {} element {}: the chunk words summed in i128 are not the one-run word",
            case.name,
            k / one.words.per_particle,
            k % one.words.per_particle
        );
    }
    assert_host_bits(
        &format!("{} summed vs one run", case.name),
        &total,
        &one.host,
    );
    let err = median_rel_error(&total.values["a"], &float64_accel(&i, &j));
    eprintln!(
        "{}: median relative force error {err:.3e} against float64",
        case.name
    );
    assert!(
        err < case.tolerance && err > 0.0,
        "{}: median relative force error {err:e} against float64",
        case.name
    );
    let stats = rig.mock.stats();
    let slots = rig.geometry().slots();
    let runs = n.div_ceil(4 * slots) * n.div_ceil(chunk);
    assert_eq!(stats.runs, runs as u64, "{}: runs", case.name);
    assert_eq!(
        stats.dma_blocks, runs as u64,
        "{}: one DMA block per run",
        case.name
    );
}

#[test]
fn gravity_g5_bit_for_bit() {
    // 300 i over 4 chips x 16 slots: 4 full batches and one of 44 (chips 0, 1 full, chip 2
    // 12 slots, chip 3 idle); 300 j in chunks of 128, 128, 44.
    gravity_case(
        &Case {
            name: "gravity_g5",
            // Fixed-point separations wrap modulo xsize (2): the particles must lie
            // within half of it, as on GRAPE-5.
            half: 0.45,
            m_lo: 0.01,
            eps2: 1e-4,
            // A pair of mass m at separation r is resolved to about 0.77 (mmin / m)
            // (r / xsize)^2 (pgr's emulator docs): mmin 1e-5 for masses near 1e-2.
            params: &[("mmin", 1e-5)],
            // Measured 1.8e-3.
            tolerance: 4e-3,
        },
        300,
        128,
    );
}

#[test]
fn gravity_lns17_bit_for_bit() {
    gravity_case(
        &Case {
            name: "gravity_lns17",
            // Within half of xmax - xmin = 6.
            half: 1.4,
            m_lo: 1.0,
            eps2: 1e-2,
            params: &[("mmin", 1e-3)],
            // Measured 7.6e-4.
            tolerance: 4e-3,
        },
        300,
        128,
    );
}

#[test]
fn gravity_f32_bit_for_bit() {
    // 6 slots per chip: batches of 24.
    gravity_case(
        &Case {
            name: "gravity_f32",
            half: 1.0,
            m_lo: 0.01,
            eps2: 1e-4,
            params: &[],
            // Measured 7.4e-8.
            tolerance: 5e-7,
        },
        250,
        100,
    );
}

#[test]
fn host_parameters_reach_both_paths() {
    // xsize = 4 instead of 2: positions in [0.2, 1.1), which the default range (-1, 1)
    // cannot hold.
    let mut rig = Rig::shipped("gravity_g5");
    let (x, m) = gravity_particles(11, 96, 0.45, 0.01);
    let x: Vec<f64> = x.iter().map(|v| v + 0.65).collect();
    let j = HostArrays::new(96).with("x", x.clone()).with("m", m);
    let i = HostArrays::new(96).with("x", x).with("eps2", vec![1e-3]);
    assert!(
        matches!(run_on_board(&mut rig, &i, &j, 96), Err(RunError::Emu(_))),
        "positions beyond xsize / 2 are refused by the host conversion"
    );
    rig.set_params(&[("xsize", 4.0)]);
    let board = run_on_board(&mut rig, &i, &j, 96).expect("the run");
    let direct = run_direct(rig.codec(), &i, &j, 96);
    assert_same("gravity_g5 at xsize 4", &board, &direct);
}

#[test]
fn j_chunks_at_a_small_j_memory() {
    // The shipped gravity_g5 program rebuilt with a j-memory of 100 j-particles: the
    // board refuses 101, and 250 j go in chunks of the depth.
    let shipped = Bitstream::parse(&shipped("gravity_g5")).expect("shipped container");
    let prog = shipped.mock().expect("mock payload");
    let overrides: Vec<(&str, &str)> = prog
        .overrides
        .iter()
        .map(|(a, b)| (a.as_str(), b.as_str()))
        .collect();
    let small = Bitstream::from_pipeline(
        shipped.name(),
        &prog.source,
        &overrides,
        &BuildOptions {
            jmem_depth: 100,
            ..BuildOptions::default()
        },
    )
    .expect("a container with a small j-memory");
    let bytes = small.to_bytes().expect("container bytes");
    let mut rig = Rig::new(bytes, MockConfig::default(), BoardOptions::default());
    let depth = rig.geometry().jmem_depth();
    assert_eq!(depth, 100);
    assert_eq!(
        rig.mock.identity(0).map(|id| id.geometry.jmem_depth()),
        Some(100)
    );

    let (x, m) = gravity_particles(5, 250, 0.45, 0.01);
    let j = HostArrays::new(250).with("x", x.clone()).with("m", m);
    let i = HostArrays::new(80)
        .with("x", x[..240].to_vec())
        .with("eps2", vec![1e-4]);
    // The runtime refuses a chunk deeper than the j-memory, and so does the board.
    match run_on_board(&mut rig, &i, &j, depth + 1) {
        Err(RunError::TooManyParticles { count, max, .. }) => {
            assert_eq!((count, max), (101, 100));
        }
        other => panic!("chunks of 101 j-particles for a j-memory of 100: {other:?}"),
    }
    let words = rig.codec().encode(Role::J, &j).expect("j words");
    let jw = rig.geometry().jwords();
    match rig.board().write_j(0xF, &words[..101 * jw]) {
        Err(Error::TooManyParticles { count, max, .. }) => {
            assert_eq!((count, max), (101, 100));
        }
        other => panic!("101 j-particles into a j-memory of 100: {other:?}"),
    }
    let board = run_on_board(&mut rig, &i, &j, depth).expect("the run");
    assert_eq!(board.words.len(), 3);
    let direct = run_direct(rig.codec(), &i, &j, depth);
    assert_same("gravity_g5, j-memory of 100", &board, &direct);
}
