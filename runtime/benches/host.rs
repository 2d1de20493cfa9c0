//! Host-side figures of the runtime, ratios from one run (`cargo bench -p progrape --bench
//! host`; `PGR_BENCH_QUICK=1` for a short run, `PGR_BENCH_ONLY=conversion` or `board` for
//! one part):
//!
//! - conversion of f64 particles to the j-memory's words, in GB/s of f64 input on one
//!   core, beside a memcpy of the same bytes (the target is 4 GB/s; a PCI 64/66 bus takes
//!   533 MB/s), for `gravity_g5` (fixed point and logarithms) and `sph_density` (floats).
//!   The figures judged are the steady state of what the runtime does: the host codec's
//!   batched converter into a reused buffer (`HostCodec::encode_into`), and the j-load
//!   `Session::set_j` (conversion with the wrap-around extremes, the replaced j-set's
//!   buffer reused, as in a simulation that loads j every step). Beside them, the same
//!   with a fresh output each call (`HostCodec::encode`, `encode_with_extremes`: an
//!   allocation and its page faults), and the reference path
//!   `HostCodec::encode_reference`. The five are timed in turn, round after round;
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

/// The best timing of each of `fs` over `reps` rounds, in seconds; each round runs every
/// `f` once, in turn, so that a change in the machine's load falls on all of them alike.
fn best_interleaved<const K: usize>(reps: usize, mut fs: [&mut dyn FnMut(); K]) -> [f64; K] {
    let mut t = [f64::INFINITY; K];
    for _ in 0..reps {
        for (f, t) in fs.iter_mut().zip(t.iter_mut()) {
            let s = Instant::now();
            f();
            *t = t.min(s.elapsed().as_secs_f64());
        }
    }
    t
}

fn conversion(quick: bool) {
    let n = if quick { 1 << 14 } else { 1 << 20 };
    let reps = if quick { 15 } else { 9 };
    for (name, role, data) in [
        ("gravity_g5", Role::J, gravity(n)),
        ("sph_density", Role::J, gas(n)),
    ] {
        let mut s = session(name, 1);
        let codec = s.codec().expect("codec").clone();
        let src = flat(&data);
        let bytes = (src.len() * 8) as f64;
        assert!(
            codec.encode_batched(role, &data).is_some(),
            "{name}: the batched converter fell back to the reference path"
        );
        let want = codec.encode_reference(role, &data).expect("reference");
        assert_eq!(
            codec.encode(role, &data).expect("batched"),
            want,
            "{name}: the batched words differ from the reference's"
        );
        // The reused buffer starts with other words (of another size), as a simulation's
        // would after a step with other particles.
        let mut words = vec![0xA5A5_A5A5u32; want.len() / 2 + 7];
        codec.encode_into(role, &data, &mut words).expect("batched");
        assert_eq!(words, want, "{name}: the reused buffer's words differ");
        let mut dst = vec![0.0f64; src.len()];
        let [t_reused, t_fresh, t_load, t_load_fresh, t_copy] = best_interleaved(
            reps,
            [
                &mut || {
                    codec
                        .encode_into(role, black_box(&data), &mut words)
                        .expect("conversion");
                    black_box(&words);
                },
                &mut || {
                    black_box(codec.encode(role, black_box(&data)).expect("conversion"));
                },
                // What a simulation's `set_xmj` does each step: the j-set it replaces
                // gives its buffer to the next conversion.
                &mut || s.set_j(black_box(&data)).expect("j-load"),
                &mut || {
                    black_box(
                        codec
                            .encode_with_extremes(role, black_box(&data))
                            .expect("conversion"),
                    );
                },
                &mut || {
                    dst.copy_from_slice(black_box(&src));
                    black_box(&dst);
                },
            ],
        );
        let t_ref = best(reps.min(3), || {
            black_box(
                codec
                    .encode_reference(role, black_box(&data))
                    .expect("conversion"),
            );
        });
        let gb = |t: f64| bytes / t / 1e9;
        let verdict = |g: f64| if g >= 4.0 { "met" } else { "NOT met" };
        let (g_reused, g_load) = (gb(t_reused), gb(t_load));
        println!(
            "conversion, {name} j-particles, {n} particles ({:.1} MB of f64), one core, GB/s \
             of f64 input (target 4 GB/s): batched into a reused buffer \
             (HostCodec::encode_into) {g_reused:.2} ({}); j-load with the wrap-around \
             extremes (Session::set_j, the replaced j-set's buffer reused) {g_load:.2} ({}); \
             with a fresh output each call: batched (HostCodec::encode) {:.2}, j-load's \
             conversion (HostCodec::encode_with_extremes) {:.2}; reference path {:.3} \
             (batched / reference {:.0}x); memcpy of the same bytes {:.2} (batched / memcpy \
             {:.3})",
            bytes / 1e6,
            verdict(g_reused),
            verdict(g_load),
            gb(t_fresh),
            gb(t_load_fresh),
            gb(t_ref),
            t_ref / t_reused,
            gb(t_copy),
            g_reused / gb(t_copy)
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
    // `PGR_BENCH_ONLY=conversion` or `=board` runs one part (for profiling).
    let only = std::env::var("PGR_BENCH_ONLY").unwrap_or_default();
    if only.is_empty() || only == "conversion" {
        conversion(quick);
    }
    if only.is_empty() || only == "board" {
        let reps = if quick { 1 } else { 3 };
        board_vs_direct("gravity_g5", if quick { 1024 } else { 8192 }, threads, reps);
        board_vs_direct("sph_density", if quick { 512 } else { 4096 }, threads, reps);
    }
}
