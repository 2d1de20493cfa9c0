//! Host-side figures of the runtime, ratios from one run (`cargo bench -p progrape --bench
//! host`; `PGR_BENCH_QUICK=1` for a short run):
//!
//! - conversion of f64 particles to the j-memory's words (the host codec's batched
//!   converter, `HostCodec::encode`; the j-load `Session::prepare_j`, which adds the
//!   wrap-around extremes; the reference path `HostCodec::encode_reference`), in GB/s of
//!   f64 input on one core, beside a memcpy of the same bytes (the target is 4 GB/s; a PCI
//!   64/66 bus takes 533 MB/s), for `gravity_g5` (fixed point and logarithms) and
//!   `sph_density` (floats);
//! - the board path on the mock (`Session::run`: conversion, PIO, four chips, DMA, sums)
//!   against the emulator called directly on the same words, for `gravity_g5` and
//!   `sph_density`, both on the same cores.
//!
//! This machine is AVX2-only; no figure here needs AVX-512.

use std::hint::black_box;
use std::time::Instant;

use pgr::ir::Role;
use progrape::{Evaluator, HostArrays, MockOptions, Session, Target, accumulate, run_direct};

fn next(s: &mut u64) -> f64 {
    *s ^= *s << 13;
    *s ^= *s >> 7;
    *s ^= *s << 17;
    (*s >> 11) as f64 / (1u64 << 53) as f64
}

fn gravity(n: usize) -> HostArrays {
    let mut s = 0x1234_5678_9ABC_DEF1u64;
    HostArrays::new(n)
        .with("x", (0..3 * n).map(|_| 0.9 * next(&mut s) - 0.45).collect())
        .with(
            "m",
            (0..n).map(|_| (0.5 + next(&mut s)) / n as f64).collect(),
        )
        .with("eps2", vec![1e-4])
}

fn gas(n: usize) -> HostArrays {
    let mut s = 0x0FED_CBA9_8765_4321u64;
    let h0 = 0.5 * (3.0 * 50.0 / (4.0 * std::f64::consts::PI * n as f64)).cbrt();
    HostArrays::new(n)
        .with("x", (0..3 * n).map(|_| next(&mut s)).collect())
        .with("v", (0..3 * n).map(|_| 2.0 * next(&mut s) - 1.0).collect())
        .with("m", vec![1.0 / n as f64; n])
        .with(
            "h",
            (0..n).map(|_| h0 * (0.9 + 0.2 * next(&mut s))).collect(),
        )
}

/// The best of `reps` timings of `f`, in seconds.
fn best(reps: usize, mut f: impl FnMut()) -> f64 {
    (0..reps)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

fn session(name: &str, threads: usize) -> Session {
    let mut s = Session::open(Target::Mock(MockOptions {
        threads,
        ..MockOptions::default()
    }))
    .expect("the mock opens");
    s.load_shipped(name).expect("shipped pipeline");
    s
}

/// The f64 values of `h`'s arrays, one after the other (what a memcpy of the input moves).
fn flat(h: &HostArrays) -> Vec<f64> {
    h.values.values().flatten().copied().collect()
}

fn conversion(quick: bool) {
    let n = if quick { 1 << 14 } else { 1 << 20 };
    let reps = if quick { 15 } else { 9 };
    for (name, role, data) in [
        ("gravity_g5", Role::J, gravity(n)),
        ("sph_density", Role::J, gas(n)),
    ] {
        let s = session(name, 1);
        let codec = s.codec().expect("codec");
        let src = flat(&data);
        let bytes = (src.len() * 8) as f64;
        let depth = s.geometry().expect("geometry").jmem_depth();
        assert!(
            codec.encode_batched(role, &data).is_some(),
            "{name}: the batched converter fell back to the reference path"
        );
        assert_eq!(
            codec.encode(role, &data).expect("batched"),
            codec.encode_reference(role, &data).expect("reference"),
            "{name}: the batched words differ from the reference's"
        );
        let t_fast = best(reps, || {
            black_box(codec.encode(role, black_box(&data)).expect("conversion"));
        });
        let t_load = best(reps, || {
            black_box(s.prepare_j(black_box(&data), depth).expect("conversion"));
        });
        let t_ref = best(reps.min(3), || {
            black_box(
                codec
                    .encode_reference(role, black_box(&data))
                    .expect("conversion"),
            );
        });
        let mut dst = vec![0.0f64; src.len()];
        let t_copy = best(reps, || {
            dst.copy_from_slice(black_box(&src));
            black_box(&dst);
        });
        let gb = |t: f64| bytes / t / 1e9;
        let g_fast = gb(t_fast);
        println!(
            "conversion, {name} j-particles, {n} particles ({:.1} MB of f64), one core: \
             batched {g_fast:.2} GB/s of f64 input (target 4 GB/s: {}); j-load with the \
             wrap-around extremes (Session::prepare_j) {:.2} GB/s; reference path {:.3} GB/s \
             (batched / reference {:.0}x); memcpy of the same bytes {:.2} GB/s (batched / \
             memcpy {:.3})",
            bytes / 1e6,
            if g_fast >= 4.0 { "met" } else { "NOT met" },
            gb(t_load),
            gb(t_ref),
            t_ref / t_fast,
            gb(t_copy),
            g_fast / gb(t_copy)
        );
    }
}

fn board_vs_direct(name: &str, n: usize, threads: usize, reps: usize) {
    let mut s = session(name, threads);
    let (i, j) = match name {
        "sph_density" => {
            let g = gas(n);
            (g.clone(), g)
        }
        _ => {
            s.set_params(&[("xsize", 2.0), ("mmin", 1e-3 / n as f64)])
                .expect("params");
            let g = gravity(n);
            (g.clone(), g)
        }
    };
    let depth = s.geometry().expect("geometry").jmem_depth();
    let mut board = None;
    let t_board = best(reps, || board = Some(s.run(&i, &j).expect("board run")));
    let eval = Evaluator::Fast { threads, block: 0 };
    let mut direct = None;
    let t_direct = best(reps, || {
        let r = run_direct(s.codec().expect("codec"), &i, &j, depth, eval).expect("direct");
        direct = Some(accumulate(s.codec().expect("codec"), i.n, &r).expect("sum"));
    });
    let same = board
        .as_ref()
        .zip(direct.as_ref())
        .is_some_and(|(a, b)| a.first_bit_difference(b).is_none());
    let work = (n * n) as f64;
    println!(
        "{name}: {n} x {n} on {threads} threads: board path on the mock {:.3e} interactions/s, \
         emulator direct {:.3e}; ratio board / direct {:.3}; results equal bit for bit: {same}",
        work / t_board,
        work / t_direct,
        t_direct / t_board
    );
}

fn main() {
    let quick = std::env::var_os("PGR_BENCH_QUICK").is_some();
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!(
        "progrape host bench ({}; {threads} cores; AVX2-only machine)",
        if quick { "quick" } else { "full" }
    );
    conversion(quick);
    let reps = if quick { 1 } else { 3 };
    board_vs_direct("gravity_g5", if quick { 1024 } else { 8192 }, threads, reps);
    board_vs_direct("sph_density", if quick { 512 } else { 4096 }, threads, reps);
}
