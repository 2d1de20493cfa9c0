//! SPH host work and modelled board time per step (`cargo bench -p progrape --bench sph`,
//! arguments: particle counts, default `100000 500000`; `--quick`: the modelled board for
//! B at n_group 128 and 512 only, no A; `--host-only`: parts 1 and 1b only).
//!
//! Uniform gas in the unit cube, about 50 neighbours within `2h` (10 % spread in h).
//! One core throughout (the mock's chips in line, no threads). Per N it prints:
//!
//! 1. host work of algorithm B per step: the plan (checks, cell list, groups, j-lists,
//!    shared by both stages) and the host step between the stages, for n_group 64 .. 512;
//! 2. the baseline: a kd-tree crate (kiddo's `ImmutableKdTree`) answering one fixed-radius
//!    query per particle (radius `h_i + h_max`, what algorithm A asks) beside our cell
//!    list answering the same queries; the ratio is from this run;
//! 3. both stages of B (n_group 128 .. 1024) and A on the mock board with an engine that
//!    computes nothing (the transfers, runs and DMA of the schedule on the mock's timing
//!    model, calibrated on the seed's PROGRAPE-3), for both PIO paths of the driver:
//!    write-combining (64-byte bus transactions, the seed's measured 220 MB/s; the VFIO
//!    backend's default where the platform maps the BAR write-combining) and the uncached
//!    mapping's 64-bit stores (43 MB/s, the mock's default model). It prints the modelled
//!    board time per step against the seed's 8 s for B at N = 5e5 (target: at most 4 s,
//!    with a met / NOT met per PIO path; the seed's schedule on the same two buses is
//!    modelled by `progrape-ctl bench --timing progrape`, `ctl/src/fig7.rs`),
//!    the PIO bytes, runs and DMA blocks behind it, the pipelines' lower bound (pairs over
//!    slots and clock) and the host's share; the CPU time of that run is the whole host
//!    library path (gathering each group's arrays, conversion, packing, driver), the
//!    mock's own copying included.
//!
//! The board time is dominated by the j-lists over PIO (every stage sends each group's
//! list: 4 bytes per value, 8 values a j-particle in stage 1 and 12 in stage 2), then by
//! the DMA of each batch's results (one block per 8 i-particles: 4 chips x 2 pipelines)
//! and the pipelines. Until the PIO model charged by access width (mock `timing.rs`), PIO
//! was a flat 220 MB/s, which gave 3.54 s for B at n_group 128 with the bounding-sphere
//! lists; the same lists at 43 MB/s gave 11.5 - 12.3 s.

use std::hint::black_box;
use std::time::Instant;

use kiddo::SquaredEuclidean;
use kiddo::immutable::float::kdtree::ImmutableKdTree;
use pgr::sph::ForceInputs;
use progrape::sph::index::{CellList, radius};
use progrape::sph::{Algorithm, Density, Device, Particles, Sph};
use progrape::{OpenOptions, Session};
use progrape_mock::pgr_engine::PgrEngine;
use progrape_mock::{Engine, EngineError, Identity, Job, MockBoard, MockConfig};

struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn gas(n: usize) -> Particles {
    let mut r = Rng(0x9E37_79B9_7F4A_7C15);
    let h0 = 0.5 * (3.0 * 50.0 / (4.0 * std::f64::consts::PI * n as f64)).cbrt();
    Particles {
        x: (0..n).map(|_| [r.next(), r.next(), r.next()]).collect(),
        v: (0..n)
            .map(|_| [r.next() - 0.5, r.next() - 0.5, r.next() - 0.5])
            .collect(),
        m: vec![1.0 / n as f64; n],
        u: (0..n).map(|_| 0.9 + 0.2 * r.next()).collect(),
        h: (0..n).map(|_| h0 * (0.9 + 0.2 * r.next())).collect(),
    }
}

/// CPU time of this thread in seconds (`/proc/thread-self/schedstat`, nanoseconds on
/// the CPU): on a shared machine the wall clock counts other processes' time too.
fn cpu_seconds() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    Some(s.split_whitespace().next()?.parse::<f64>().ok()? * 1e-9)
}

/// Seconds of the fastest of `reps` runs of `f`: this thread's CPU time where the
/// kernel reports it, else the wall clock.
fn best<T>(reps: usize, mut f: impl FnMut() -> T) -> (T, f64) {
    let mut out = None;
    let mut t = f64::INFINITY;
    for _ in 0..reps {
        let (c, s) = (cpu_seconds(), Instant::now());
        let v = f();
        let dt = match (c, cpu_seconds()) {
            (Some(a), Some(b)) => b - a,
            _ => s.elapsed().as_secs_f64(),
        };
        t = t.min(dt);
        out = Some(v);
    }
    (out.expect("reps > 0"), t)
}

/// The PGR engine's configuration, no arithmetic: results are zeros. The mock's timing
/// model does not depend on what the engine computes.
struct TimingOnly(PgrEngine);

impl Engine for TimingOnly {
    fn load(&mut self, payload: &[u8]) -> Result<Identity, EngineError> {
        self.0.load(payload)
    }
    fn compute(&mut self, _job: &Job<'_>, results: &mut [u64]) -> Result<(), EngineError> {
        results.fill(0);
        Ok(())
    }
}

fn timing_session(pio_access_bytes: usize) -> (Session, MockBoard) {
    let mut cfg = MockConfig {
        parallel_chips: false,
        ..MockConfig::default()
    };
    cfg.timing.pio_access_bytes = pio_access_bytes;
    let mock = MockBoard::new(cfg, |_| Box::new(TimingOnly(PgrEngine::new()))).expect("mock");
    let s = Session::on_mock_board(mock.clone(), &OpenOptions::default()).expect("session");
    (s, mock)
}

/// One modelled step: stage 1 then stage 2 of a plan on the timing-only mock.
struct Modelled {
    /// Modelled seconds of stage 1 and of stage 2 (each with its pipeline's load).
    stage: [f64; 2],
    /// CPU seconds of the host path (plan, both stages through the library and the mock).
    host: f64,
    /// Pairs per stage.
    pairs: u64,
    /// j-particles sent per stage.
    j_sent: u64,
    /// Groups.
    groups: usize,
    /// The board's counters over the step (PIO bytes, runs, DMA blocks).
    pio_bytes: u64,
    runs: u64,
    dma_blocks: u64,
    /// Pipeline slots of the board (4 chips x pipelines x virtual pipelines).
    slots: usize,
}

fn modelled(sph: &Sph, p: &Particles, inputs: &[ForceInputs], pio_access_bytes: usize) -> Modelled {
    let (mut s, mock) = timing_session(pio_access_bytes);
    let before = mock.stats();
    let (wall, cpu) = (Instant::now(), cpu_seconds());
    let plan = sph.plan(p).expect("plan");
    let t0 = mock.elapsed_seconds();
    sph.density(&mut Device::Board(&mut s), p, &plan)
        .expect("stage 1");
    let t1 = mock.elapsed_seconds();
    sph.force(&mut Device::Board(&mut s), p, &plan, inputs)
        .expect("stage 2");
    let t2 = mock.elapsed_seconds();
    let host = match (cpu, cpu_seconds()) {
        (Some(a), Some(b)) => b - a,
        _ => wall.elapsed().as_secs_f64(),
    };
    let after = mock.stats();
    let slots = 4 * s.geometry().expect("a design is loaded").slots();
    Modelled {
        stage: [t1 - t0, t2 - t1],
        host,
        pairs: plan.pairs(),
        j_sent: plan.j_sent(),
        groups: plan.groups.len(),
        pio_bytes: after.pio_bytes - before.pio_bytes,
        runs: after.runs - before.runs,
        dma_blocks: after.dma_blocks - before.dma_blocks,
        slots,
    }
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let host_only = std::env::args().any(|a| a == "--host-only");
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let sizes = if args.is_empty() {
        vec![100_000, 500_000]
    } else {
        args
    };
    println!(
        "SPH host work and modelled board time per step (one core, CPU time of the thread; AVX2 machine, nothing here uses AVX-512)"
    );
    for &n in &sizes {
        let p = gas(n);
        println!("\nN = {n}, ~50 neighbours within 2h");

        // 1. Host work of B.
        let mut rng = Rng(7);
        let density = Density {
            rho: (0..n).map(|_| 0.9 + 0.2 * rng.next()).collect(),
            rho_divv: (0..n).map(|_| rng.next() - 0.5).collect(),
            rho_curl: (0..n)
                .map(|_| [rng.next() - 0.5, rng.next() - 0.5, rng.next() - 0.5])
                .collect(),
            nnb: vec![50.0; n],
        };
        let sph_b = |g| Sph::new(5.0 / 3.0, Algorithm::B { n_group: g }).expect("settings");
        let (inputs, t_host) = best(3, || sph_b(128).host_step(&p, &density).expect("host step"));
        println!("  host step between the stages: {:.1} ms", t_host * 1e3);
        let mut best_b = (0usize, f64::INFINITY);
        for g in [64, 128, 256, 512] {
            let sph = sph_b(g);
            let (plan, t_plan) = best(3, || sph.plan(&p).expect("plan"));
            let per = plan.j_sent() as f64 / n as f64;
            println!(
                "  B, n_group {g:3}: plan {:6.1} ms ({} groups, j sent per i {per:5.1}, pairs per i {:6.1}); host work per step {:6.1} ms",
                t_plan * 1e3,
                plan.groups.len(),
                plan.pairs() as f64 / n as f64,
                (t_plan + t_host) * 1e3
            );
            if t_plan + t_host < best_b.1 {
                best_b = (g, t_plan + t_host);
            }
        }
        println!(
            "  host work of B (plan + host step), best n_group {}: {:.1} ms (target <= 100 ms at N = 5e5)",
            best_b.0,
            best_b.1 * 1e3
        );

        // 1b. Where B's plan goes (n_group 512; the separation check is what is left).
        {
            let (_, t_val) = best(3, || p.validate().expect("valid"));
            let h_max = p.h.iter().copied().fold(0.0, f64::max);
            let x_max = p.x.iter().flatten().map(|c| c.abs()).fold(0.0, f64::max);
            let (cells, t_cells) = best(3, || CellList::new(&p.x, radius(h_max, h_max, x_max)));
            let h: Vec<f64> = cells.order.iter().map(|&k| p.h[k as usize]).collect();
            let (_, t_groups) = best(3, || progrape::sph::index::groups_b(&cells, 512));
            let (_, t_lists) = best(3, || {
                progrape::sph::index::lists_b(&cells, &h, h_max, x_max, 512)
            });
            println!(
                "  B's plan, n_group 512: checks {:.1} ms, cell list {:.1} ms, groups {:.1} ms, groups + j-lists {:.1} ms",
                t_val * 1e3,
                t_cells * 1e3,
                t_groups * 1e3,
                t_lists * 1e3
            );
        }
        if host_only {
            continue;
        }

        // 2. Per-particle fixed-radius queries: kiddo against the cell list.
        let h_max = p.h.iter().copied().fold(0.0, f64::max);
        let r: Vec<f64> = p.h.iter().map(|&h| radius(h, h_max, 1.0)).collect();
        let (tree, t_kd_build) = best(3, || {
            ImmutableKdTree::<f64, u32, 3, 32>::new_from_slice(&p.x)
        });
        let (found_kd, t_kd) = best(2, || {
            let mut found = 0usize;
            for (x, r) in p.x.iter().zip(&r) {
                found += black_box(tree.within_unsorted::<SquaredEuclidean>(x, r * r)).len();
            }
            found
        });
        let (cells, t_cl_build) = best(3, || CellList::new(&p.x, radius(h_max, h_max, 1.0)));
        let (found_cl, t_cl) = best(2, || {
            let mut found = 0usize;
            let mut out = Vec::new();
            let order = &cells.order;
            for (k, x) in cells.x.iter().enumerate() {
                out.clear();
                cells.sphere(*x, r[order[k] as usize], &mut out);
                found += black_box(&out).len();
            }
            found
        });
        assert_eq!(found_kd, found_cl, "the same neighbours");
        println!(
            "  per-particle queries (radius h_i + h_max, {:.1} found per query): kiddo build {:.1} ms + {:.1} ms ({:.2e} queries/s); cell list build {:.1} ms + {:.1} ms ({:.2e} queries/s): cell list {:.2}x kiddo",
            found_kd as f64 / n as f64,
            t_kd_build * 1e3,
            t_kd * 1e3,
            n as f64 / t_kd,
            t_cl_build * 1e3,
            t_cl * 1e3,
            n as f64 / t_cl,
            (t_kd_build + t_kd) / (t_cl_build + t_cl)
        );
        println!(
            "  B's host work against kiddo's per-particle queries alone: {:.1}x faster",
            (t_kd_build + t_kd) / best_b.1
        );

        // 3. Modelled board time (mock timing model, TimingOnly engine), for the two PIO
        //    paths of the driver: write-combining (64-byte transactions, the seed's 220
        //    MB/s; the VFIO backend's default where the platform maps the BAR so) and
        //    the uncached mapping's 64-bit stores (43 MB/s).
        let groups: &[usize] = if quick {
            &[128, 512]
        } else {
            &[128, 256, 512, 1024]
        };
        let mut best_board: [(usize, f64); 2] = [(0, f64::INFINITY); 2];
        for (path, access) in [("write-combining", 64usize), ("uncached 64-bit stores", 8)] {
            let rate = MockConfig::default().timing.pio_rate_at(access);
            println!("  modelled board, PIO by {path} ({:.0} MB/s):", rate / 1e6);
            let mut algs: Vec<(String, Algorithm)> = groups
                .iter()
                .map(|&g| (format!("B, n_group {g:4}"), Algorithm::B { n_group: g }))
                .collect();
            if !quick {
                algs.push(("A".into(), Algorithm::A));
            }
            for (name, alg) in algs {
                if matches!(alg, Algorithm::A) && n > 100_000 {
                    println!(
                        "    A: skipped above N = 1e5 (one run per particle; it scales as N, see N = 1e5)"
                    );
                    continue;
                }
                let sph = Sph::new(5.0 / 3.0, alg).expect("settings");
                let m = modelled(&sph, &p, &inputs, access);
                let board = m.stage[0] + m.stage[1];
                let clock = MockConfig::default().timing.pipe_clock_hz;
                let pipe = 2.0 * m.pairs as f64 / (m.slots as f64 * clock);
                println!(
                    "    {name}: {board:5.2} s per step (stage 1 {:.2} s, stage 2 {:.2} s); {} groups, {:.0} pairs and {:.1} j sent per i; PIO {:.0} MB, {} runs, {} DMA blocks; pipelines busy at least {pipe:.2} s ({} slots); host library path {:.2} s CPU, host share {:.0} %",
                    m.stage[0],
                    m.stage[1],
                    m.groups,
                    m.pairs as f64 / n as f64,
                    m.j_sent as f64 / n as f64,
                    m.pio_bytes as f64 / 1e6,
                    m.runs,
                    m.dma_blocks,
                    m.slots,
                    m.host,
                    100.0 * m.host / (m.host + board),
                );
                let k = usize::from(access == 8);
                if let Algorithm::B { n_group } = alg
                    && board < best_board[k].1
                {
                    best_board[k] = (n_group, board);
                }
            }
        }
        // The seed's 8 s scaled with N; its schedule on the same buses is in
        // `progrape-ctl bench --timing progrape` (the schedule model of ctl/src/fig7.rs,
        // which matches this mock's clock within 5 %).
        let target = 0.5 * 8.0 * n as f64 / 5e5;
        let verdict = |t: f64| if t <= target { "met" } else { "NOT met" };
        println!(
            "  modelled board time of B per step (the runtime's schedule, each stage on all four chips), best n_group: {:.2} s at n_group {} with write-combining PIO (target <= {target:.2} s, half the seed's 8 s scaled with N: {}), {:.2} s at n_group {} with uncached PIO ({}); the mock's default is the uncached path, the driver's fallback when the BAR cannot be mapped write-combining",
            best_board[0].1,
            best_board[0].0,
            verdict(best_board[0].1),
            best_board[1].1,
            best_board[1].0,
            verdict(best_board[1].1)
        );
    }
}
