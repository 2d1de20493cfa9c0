//! Benchmark of the emulator: emulated interactions per second for every shipped pipeline
//! (fast evaluator on one thread and on all cores, the reference interpreter), next to a
//! plain `f64` kernel of the same physics and, for gravity, a vectorised `f32` kernel, all
//! measured in the same run, each with its error against the `f64` result.
//!
//! `cargo bench -p pgr --bench emulator` (set `PGR_BENCH_QUICK=1` for a short smoke run).
//! `PGR_SIMD=portable|avx2|avx512` caps the instruction set of the fast paths
//! ([`pgr::simd`]); single-thread rates are per processor second of the measuring thread
//! (`/proc/thread-self/schedstat`), so that time preempted on a shared machine is not
//! counted, and the best of five slices of the time budget; the all-cores rate is per wall
//! second.
//!
//! Targets (issue 3): fast `gravity_g5` / vectorised f32 gravity >= 0.1 (0.25 wanted);
//! fast `sph_density` at mantissa 16 / plain f64 density >= 0.3 (0.5 wanted); one thread,
//! read on the dense set (most pairs within 2h, as in the neighbour lists the runtime will
//! send); the sparse set's ratio is printed beside it.

use std::hint::black_box;
use std::time::Instant;

use pgr::emu::{Emulator, Evaluator, HostArrays};
use pgr::ir::Role;

fn quick() -> bool {
    std::env::var("PGR_BENCH_QUICK").is_ok_and(|v| v == "1")
}

/// Seconds per measurement.
fn budget() -> f64 {
    if quick() { 0.05 } else { 0.6 }
}

/// The j block of the fast evaluator (`PGR_BENCH_BLOCK`, default the emulator's).
fn block() -> usize {
    std::env::var("PGR_BENCH_BLOCK")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0)
}

/// This thread's processor time in seconds (`/proc/thread-self/schedstat`, nanoseconds on
/// the CPU), so that single-thread rates do not count time the thread spent preempted on a
/// shared machine; `None` where the file is missing.
fn thread_cpu() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: f64 = s.split_whitespace().next()?.parse().ok()?;
    Some(ns * 1e-9)
}

/// Calls `f` (doing `work` interactions per call) until the budget is spent; returns
/// interactions per second of wall time.
fn rate_wall(work: usize, mut f: impl FnMut()) -> f64 {
    f();
    let t = Instant::now();
    let mut calls = 0usize;
    while t.elapsed().as_secs_f64() < budget() || calls == 0 {
        f();
        calls += 1;
    }
    (work * calls) as f64 / t.elapsed().as_secs_f64()
}

/// As [`rate_wall`] for single-thread work, timed by this thread's processor time when
/// available (see [`thread_cpu`]): the best of [`SLICES`] slices of the budget, so that a
/// slice slowed by another process on a shared machine (cache, memory bandwidth, a
/// preemption the processor time does not see) does not set the figure.
fn rate(work: usize, mut f: impl FnMut()) -> f64 {
    let Some(c0) = thread_cpu() else {
        return rate_wall(work, f);
    };
    f();
    let mut best = 0.0f64;
    let mut c0 = thread_cpu().unwrap_or(c0);
    for _ in 0..SLICES {
        let mut calls = 0usize;
        let mut used = 0.0;
        while used < budget() / SLICES as f64 || calls == 0 {
            f();
            calls += 1;
            used = thread_cpu().map_or(f64::NAN, |c| c - c0);
            if used.is_nan() {
                return rate_wall(work, f);
            }
        }
        best = best.max((work * calls) as f64 / used);
        c0 = thread_cpu().unwrap_or(c0);
    }
    best
}

/// Slices of a single-thread measurement (see [`rate`]).
const SLICES: usize = 5;

struct Rng(u64);

impl Rng {
    fn f(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn vec(&mut self, n: usize, a: f64, b: f64) -> Vec<f64> {
        (0..n).map(|_| a + (b - a) * self.f()).collect()
    }
}

/// Relative rms error of vectors (`dim` components per particle) against `want`.
fn vec_err(got: &[f64], want: &[f64], dim: usize) -> f64 {
    let (mut s, mut n) = (0.0, 0);
    for (g, w) in got.chunks(dim).zip(want.chunks(dim)) {
        let e2: f64 = g.iter().zip(w).map(|(a, b)| (a - b).powi(2)).sum();
        let w2: f64 = w.iter().map(|b| b * b).sum();
        if w2 > 0.0 {
            s += e2 / w2;
            n += 1;
        }
    }
    (s / n.max(1) as f64).sqrt()
}

fn pipeline(name: &str, macros: &[(&str, &str)]) -> Emulator {
    let path = format!(
        "{}/../bitstreams/pgdl/{name}.pgdl",
        env!("CARGO_MANIFEST_DIR")
    );
    let p = match pgr::pgdl::parse_file_with(&path, macros) {
        Ok(p) => p,
        Err(e) => panic!("{}", e.render()),
    };
    match Emulator::new(&p) {
        Ok(e) => e,
        Err(e) => panic!("{e}"),
    }
}

/// The f64 gravity: a_i = sum_j m_j (x_j - x_i) / (r^2 + eps^2)^(3/2).
fn gravity_f64(xi: &[f64], xj: &[f64], m: &[f64], eps2: f64, a: &mut [f64]) {
    for (i, ai) in a.chunks_mut(3).enumerate() {
        let (mut ax, mut ay, mut az) = (0.0, 0.0, 0.0);
        for (k, &mk) in m.iter().enumerate() {
            let dx = xj[3 * k] - xi[3 * i];
            let dy = xj[3 * k + 1] - xi[3 * i + 1];
            let dz = xj[3 * k + 2] - xi[3 * i + 2];
            let r2 = dx * dx + dy * dy + dz * dz + eps2;
            let f = mk / (r2 * r2.sqrt());
            ax += f * dx;
            ay += f * dy;
            az += f * dz;
        }
        ai.copy_from_slice(&[ax, ay, az]);
    }
}

/// Structure-of-arrays j-particles in f32.
struct SoA {
    x: Vec<f32>,
    y: Vec<f32>,
    z: Vec<f32>,
    m: Vec<f32>,
}

const LANES: usize = 16;

/// The vectorised f32 gravity: j in chunks of LANES, one accumulator per lane, no
/// branches, `1.0 / sqrt` (the loop compiles to packed sqrtps / divps).
fn gravity_f32(xi: &[f64], j: &SoA, eps2: f32, a: &mut [f64]) {
    let n = j.m.len() / LANES * LANES;
    for (i, ai) in a.chunks_mut(3).enumerate() {
        let (px, py, pz) = (xi[3 * i] as f32, xi[3 * i + 1] as f32, xi[3 * i + 2] as f32);
        let mut ax = [0f32; LANES];
        let mut ay = [0f32; LANES];
        let mut az = [0f32; LANES];
        for c in (0..n).step_by(LANES) {
            let (xs, ys, zs, ms) = (
                &j.x[c..c + LANES],
                &j.y[c..c + LANES],
                &j.z[c..c + LANES],
                &j.m[c..c + LANES],
            );
            for l in 0..LANES {
                let dx = xs[l] - px;
                let dy = ys[l] - py;
                let dz = zs[l] - pz;
                let r2 = dx * dx + dy * dy + dz * dz + eps2;
                let ri = 1.0 / r2.sqrt();
                let f = ms[l] * ri * ri * ri;
                ax[l] += f * dx;
                ay[l] += f * dy;
                az[l] += f * dz;
            }
        }
        let s = |v: &[f32; LANES]| v.iter().map(|&x| f64::from(x)).sum::<f64>();
        ai.copy_from_slice(&[s(&ax), s(&ay), s(&az)]);
    }
}

/// [`gravity_f32`] compiled with AVX-512 (F, VL, DQ) enabled, for a same-instruction-set
/// comparison with the emulator's dispatched fast paths.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,avx512dq,avx2")]
fn gravity_f32_avx512(xi: &[f64], j: &SoA, eps2: f32, a: &mut [f64]) {
    gravity_f32(xi, j, eps2, a)
}

/// The f32 kernel at the emulator's instruction-set level, if that is AVX-512.
fn gravity_f32_best(xi: &[f64], j: &SoA, eps2: f32, a: &mut [f64]) -> bool {
    #[cfg(target_arch = "x86_64")]
    if pgr::simd::detected() == pgr::simd::Level::Avx512 {
        // SAFETY: `detected` reports Avx512 only when avx512f, avx512vl, avx512dq and avx2
        // (among others) were detected on this processor.
        unsafe { gravity_f32_avx512(xi, j, eps2, a) };
        return true;
    }
    let _ = (xi, j, eps2, a);
    false
}

/// The cubic spline `w(q)` (of `q^2`): with `BRANCHY` by cases (cheap where most pairs
/// are beyond 2h and the branch predicts well), else both pieces and a select (no branch
/// to mispredict where q spreads over [0, 2]). The benchmark times both and takes the
/// faster as the plain f64 kernel.
fn w<const BRANCHY: bool>(q2: f64) -> f64 {
    let q = q2.sqrt();
    if BRANCHY {
        return if q < 1.0 {
            1.0 - 1.5 * q2 + 0.75 * q2 * q
        } else if q < 2.0 {
            0.25 * (2.0 - q).powi(3)
        } else {
            0.0
        };
    }
    let t = (2.0 - q).max(0.0);
    let inner = 1.0 - 1.5 * q2 + 0.75 * q2 * q;
    let outer = 0.25 * t * t * t;
    if q < 1.0 { inner } else { outer }
}
/// `dw/dq / q` of the spline, as [`w`].
fn dw<const BRANCHY: bool>(q2: f64) -> f64 {
    let q = q2.sqrt();
    if BRANCHY {
        return if q < 1.0 {
            -3.0 + 2.25 * q
        } else if q < 2.0 {
            -0.75 * (2.0 - q).powi(2) / q
        } else {
            0.0
        };
    }
    let t = (2.0 - q).max(0.0);
    let inner = -3.0 + 2.25 * q;
    let outer = -0.75 * t * t / q;
    if q < 1.0 { inner } else { outer }
}

/// The f64 SPH stage 1 with the pipeline's formulas: rho, div v, curl v, neighbours.
fn density_f64<const B: bool>(i: &HostArrays, j: &HostArrays, out: &mut [f64]) {
    let (xi, vi, hi) = (&i.values["x"], &i.values["v"], &i.values["h"]);
    let (xj, vj, hj, mj) = (
        &j.values["x"],
        &j.values["v"],
        &j.values["h"],
        &j.values["m"],
    );
    for (p, o) in out.chunks_mut(6).enumerate() {
        let mut acc = [0.0f64; 6];
        for k in 0..j.n {
            let d: [f64; 3] = std::array::from_fn(|c| xi[3 * p + c] - xj[3 * k + c]);
            let dv: [f64; 3] = std::array::from_fn(|c| vi[3 * p + c] - vj[3 * k + c]);
            let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            let h = 0.5 * (hi[p] + hj[k]);
            let hinv = 1.0 / h;
            let hinv2 = hinv * hinv;
            let q2 = r2 * hinv2;
            let wh = w::<B>(q2) * hinv2 * hinv;
            let mgw = mj[k] * dw::<B>(q2) * hinv2 * hinv2 * hinv;
            let vdotr = dv[0] * d[0] + dv[1] * d[1] + dv[2] * d[2];
            acc[0] += mj[k] * wh;
            acc[1] += mgw * vdotr;
            acc[2] += (dv[1] * d[2] - dv[2] * d[1]) * mgw;
            acc[3] += (dv[2] * d[0] - dv[0] * d[2]) * mgw;
            acc[4] += (dv[0] * d[1] - dv[1] * d[0]) * mgw;
            acc[5] += f64::from(u8::from(q2 < 4.0));
        }
        let s = std::f64::consts::FRAC_1_PI;
        o.copy_from_slice(&[
            acc[0] * s,
            -acc[1] * s,
            acc[2] * s,
            acc[3] * s,
            acc[4] * s,
            acc[5],
        ]);
    }
}

/// The f64 SPH stage 2 with the pipeline's formulas: acceleration and du/dt.
fn force_f64<const B: bool>(i: &HostArrays, j: &HostArrays, out: &mut [f64]) {
    let g = |a: &HostArrays, n: &str| a.values[n].clone();
    let (xi, vi, hi, ri, pi, ci, fi) = (
        g(i, "x"),
        g(i, "v"),
        g(i, "h"),
        g(i, "rho"),
        g(i, "pr"),
        g(i, "c"),
        g(i, "f"),
    );
    let (xj, vj, hj, rj, pj, cj, fj, mj) = (
        g(j, "x"),
        g(j, "v"),
        g(j, "h"),
        g(j, "rho"),
        g(j, "pr"),
        g(j, "c"),
        g(j, "f"),
        g(j, "m"),
    );
    for (p, o) in out.chunks_mut(4).enumerate() {
        let mut acc = [0.0f64; 4];
        for k in 0..j.n {
            let d: [f64; 3] = std::array::from_fn(|c| xi[3 * p + c] - xj[3 * k + c]);
            let dv: [f64; 3] = std::array::from_fn(|c| vi[3 * p + c] - vj[3 * k + c]);
            let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            let vdotr = dv[0] * d[0] + dv[1] * d[1] + dv[2] * d[2];
            let h = 0.5 * (hi[p] + hj[k]);
            let hinv = 1.0 / h;
            let hinv2 = hinv * hinv;
            let mgw = mj[k] * dw::<B>(r2 * hinv2) * hinv2 * hinv2 * hinv;
            let mu = if vdotr < 0.0 {
                h * vdotr / (r2 + 0.01 * h * h)
            } else {
                0.0
            };
            let cij = 0.5 * (ci[p] + cj[k]);
            let rij = 0.5 * (ri[p] + rj[k]);
            let fij = 0.5 * (fi[p] + fj[k]);
            let pij = (2.0 * mu * mu - 1.0 * cij * mu) * fij / rij;
            let kk = (pi[p] + pj[k] + pij) * mgw;
            for c in 0..3 {
                acc[c] += kk * d[c];
            }
            acc[3] += (pi[p] + 0.5 * pij) * mgw * vdotr;
        }
        let s = std::f64::consts::FRAC_1_PI;
        o.copy_from_slice(&[-acc[0] * s, -acc[1] * s, -acc[2] * s, acc[3] * s]);
    }
}

struct Row {
    name: String,
    fast1: f64,
    fast_all: f64,
    reference: f64,
    plain: f64,
    plain_name: &'static str,
    err: f64,
    extra: Option<(f64, f64)>,
}

/// A plain f64 kernel: (i, j) to the flattened results.
type PlainKernel = fn(&HostArrays, &HostArrays, &mut [f64]);

/// Times the emulator on (i, j) and the fastest of the f64 kernels `plain`; `flatten` arranges the
/// emulator's results like the kernel's output for the error.
#[allow(clippy::too_many_arguments)]
fn bench(
    name: &str,
    emu: &Emulator,
    params: &[(String, f64)],
    i: &HostArrays,
    j: &HostArrays,
    plain: &[(&'static str, PlainKernel)],
    dim: usize,
    flatten: impl Fn(&HostArrays) -> Vec<f64>,
) -> Row {
    let params = emu.params(params).unwrap_or_else(|e| panic!("{e}"));
    if let Ok(only) = std::env::var("PGR_BENCH_ONLY") {
        // Profiling aid: time only the fast evaluator of the named pipeline.
        if only != name {
            return Row {
                name: name.to_string(),
                fast1: f64::NAN,
                fast_all: f64::NAN,
                reference: f64::NAN,
                plain: f64::NAN,
                plain_name: "f64",
                err: f64::NAN,
                extra: None,
            };
        }
    }
    let iw = emu
        .encode(Role::I, i, &params)
        .unwrap_or_else(|e| panic!("{e}"));
    let jw = emu
        .encode(Role::J, j, &params)
        .unwrap_or_else(|e| panic!("{e}"));
    let work = i.n * j.n;
    let run = |ev: Evaluator| {
        emu.run_words(&iw, &jw, ev)
            .unwrap_or_else(|e| panic!("{e}"))
    };
    let fast1 = rate(work, || {
        black_box(run(Evaluator::Fast {
            threads: 1,
            block: block(),
        }));
    });
    if std::env::var("PGR_BENCH_ONLY").is_ok() {
        // Profiling aid: the fast evaluator on one thread only.
        return Row {
            name: name.to_string(),
            fast1,
            fast_all: f64::NAN,
            reference: f64::NAN,
            plain: f64::NAN,
            plain_name: "f64",
            err: f64::NAN,
            extra: None,
        };
    }
    let fast_all = rate_wall(work, || {
        black_box(run(Evaluator::Fast {
            threads: 0,
            block: block(),
        }));
    });
    // The reference on a few i-particles only.
    let ni_ref = 2.min(i.n);
    let iw_ref = pgr::emu::DeviceWords {
        n: ni_ref,
        per_particle: iw.per_particle,
        words: iw.words[..ni_ref * iw.per_particle].to_vec(),
    };
    let reference = rate(ni_ref * j.n, || {
        black_box(
            emu.run_words(&iw_ref, &jw, Evaluator::Reference)
                .unwrap_or_else(|e| panic!("{e}")),
        );
    });
    // The fastest of the plain kernels given; the error against the first one's result.
    let mut want = vec![0.0; i.n * dim];
    let (mut plain_rate, mut plain_name) = (0.0, "f64");
    for (k, (kname, kernel)) in plain.iter().enumerate() {
        let mut out = vec![0.0; i.n * dim];
        let r = rate(work, || {
            kernel(black_box(i), black_box(j), &mut out);
            black_box(&out);
        });
        if r > plain_rate {
            (plain_rate, plain_name) = (r, kname);
        }
        if k == 0 {
            want = out;
        }
    }
    let words = run(Evaluator::fast());
    let host = emu
        .decode(&words, &params)
        .unwrap_or_else(|e| panic!("{e}"));
    let got = flatten(&host);
    Row {
        name: name.to_string(),
        fast1,
        fast_all,
        reference,
        plain: plain_rate,
        plain_name,
        err: vec_err(&got, &want, dim),
        extra: None,
    }
}

fn gravity_sets(rng: &mut Rng, ni: usize, nj: usize) -> (HostArrays, HostArrays) {
    let ball = |rng: &mut Rng, n: usize| {
        let mut x = Vec::new();
        while x.len() < 3 * n {
            let p = rng.vec(3, -0.45, 0.45);
            if p.iter().map(|v| v * v).sum::<f64>() < 0.2 {
                x.extend(p);
            }
        }
        x
    };
    let i = HostArrays::new(ni)
        .with("x", ball(rng, ni))
        .with("eps2", vec![1e-4]);
    let j = HostArrays::new(nj)
        .with("x", ball(rng, nj))
        .with("m", rng.vec(nj, 0.5 / nj as f64, 1.5 / nj as f64));
    (i, j)
}

/// SPH particles in a cube of side `side` with h in [0.08, 0.12]: side 0.2 puts most pairs
/// within 2h (as the j-lists of the seed's neighbour algorithms do: the j sent to the
/// board are the neighbours of a group of i), side 1 only a few per cent.
fn sph_set(rng: &mut Rng, n: usize, side: f64) -> HostArrays {
    HostArrays::new(n)
        .with("x", rng.vec(3 * n, 0.0, side))
        .with("v", rng.vec(3 * n, -1.0, 1.0))
        .with("m", rng.vec(n, 0.5 / n as f64, 1.5 / n as f64))
        .with("h", rng.vec(n, 0.08, 0.12))
        .with("rho", rng.vec(n, 0.8, 1.2))
        .with("pr", rng.vec(n, 0.5, 1.5))
        .with("c", rng.vec(n, 0.8, 1.2))
        .with("f", rng.vec(n, 0.2, 1.0))
}

fn main() {
    let (ni, nj) = if quick() { (32, 1024) } else { (128, 4096) };
    let mut rng = Rng(2026);
    let mut rows = Vec::new();
    let (gi, gj) = gravity_sets(&mut rng, ni, nj);
    let mmin = 0.5 / nj as f64 / 1000.0;
    let grav_flat = |h: &HostArrays| h.values["a"].clone();
    let grav: PlainKernel = |i, j, a| {
        gravity_f64(&i.values["x"], &j.values["x"], &j.values["m"], 1e-4, a);
    };

    // The vectorised f32 kernel, measured once, compared with every gravity pipeline.
    let soa = SoA {
        x: gj.values["x"]
            .iter()
            .step_by(3)
            .map(|&v| v as f32)
            .collect(),
        y: gj.values["x"]
            .iter()
            .skip(1)
            .step_by(3)
            .map(|&v| v as f32)
            .collect(),
        z: gj.values["x"]
            .iter()
            .skip(2)
            .step_by(3)
            .map(|&v| v as f32)
            .collect(),
        m: gj.values["m"].iter().map(|&v| v as f32).collect(),
    };
    let mut a32 = vec![0.0; 3 * ni];
    let f32_rate = rate(ni * nj, || {
        gravity_f32(black_box(&gi.values["x"]), black_box(&soa), 1e-4, &mut a32);
        black_box(&a32);
    });
    let mut a32b = vec![0.0; 3 * ni];
    let f32_best = if gravity_f32_best(&gi.values["x"], &soa, 1e-4, &mut a32b) {
        Some(rate(ni * nj, || {
            gravity_f32_best(black_box(&gi.values["x"]), black_box(&soa), 1e-4, &mut a32b);
            black_box(&a32b);
        }))
    } else {
        None
    };
    let mut a64 = vec![0.0; 3 * ni];
    grav(&gi, &gj, &mut a64);
    let f32_err = vec_err(&a32, &a64, 3);

    for (name, params) in [
        (
            "gravity_g5",
            vec![("xsize".to_string(), 2.0), ("mmin".to_string(), mmin)],
        ),
        (
            "gravity_lns17",
            vec![
                ("xmin".to_string(), -1.0),
                ("xmax".to_string(), 1.0),
                ("mmin".to_string(), mmin),
            ],
        ),
        ("gravity_f32", vec![]),
    ] {
        let emu = pipeline(name, &[]);
        let mut row = bench(
            name,
            &emu,
            &params,
            &gi,
            &gj,
            &[("f64", grav)],
            3,
            grav_flat,
        );
        row.extra = Some((f32_rate, f32_err));
        rows.push(row);
    }

    // Dense (the j-list of a neighbour search: most pairs within 2h) and sparse (a
    // random box: a few per cent within 2h) sets. The fast evaluator skips pairs whose
    // accumulator terms are all exact zeros, the plain f64 kernels compute every pair:
    // the target is read on the dense set, where that skipping cannot help.
    let si = sph_set(&mut rng, ni, 0.2);
    let sj = sph_set(&mut rng, nj, 0.2);
    let (si_sparse, sj_sparse) = (sph_set(&mut rng, ni, 1.0), sph_set(&mut rng, nj, 1.0));
    let mut fractions = Vec::new();
    for (man, set, (si, sj)) in [
        ("16", "", (&si, &sj)),
        ("23", "", (&si, &sj)),
        ("16", " sparse", (&si_sparse, &sj_sparse)),
    ] {
        let emu = pipeline("sph_density", &[("NMAN", man)]);
        let flat = |h: &HostArrays| {
            let mut v = Vec::new();
            for p in 0..h.n {
                for k in ["rho", "divv", "rotx", "roty", "rotz", "nnb"] {
                    v.push(h.values[k][p]);
                }
            }
            v
        };
        // The error of the density alone (the other outputs cancel and are noisier).
        let mut row = bench(
            &format!("sph_density NMAN {man}{set}"),
            &emu,
            &[],
            si,
            sj,
            &[
                ("f64 by cases", density_f64::<true>),
                ("f64 select", density_f64::<false>),
            ],
            6,
            flat,
        );
        let params = emu.params(&[]).unwrap_or_else(|e| panic!("{e}"));
        let out = emu
            .run(si, sj, &params, Evaluator::fast())
            .unwrap_or_else(|e| panic!("{e}"));
        let mut want = vec![0.0; 6 * ni];
        density_f64::<true>(si, sj, &mut want);
        let rho: Vec<f64> = want.iter().step_by(6).copied().collect();
        row.err = vec_err(&out.host.values["rho"], &rho, 1);
        if man == "16" {
            let nnb: f64 = want.iter().skip(5).step_by(6).sum();
            fractions.push((set, nnb / (ni * nj) as f64));
        }
        rows.push(row);
    }
    for man in ["16", "23"] {
        let emu = pipeline("sph_force", &[("NMAN", man)]);
        let flat = |h: &HostArrays| {
            let mut v = Vec::new();
            for p in 0..h.n {
                v.extend_from_slice(&h.values["a"][3 * p..3 * p + 3]);
                v.push(h.values["dudt"][p]);
            }
            v
        };
        rows.push(bench(
            &format!("sph_force NMAN {man}"),
            &emu,
            &[],
            &si,
            &sj,
            &[
                ("f64 by cases", force_f64::<true>),
                ("f64 select", force_f64::<false>),
            ],
            4,
            flat,
        ));
    }

    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!(
        "emulator benchmark: {ni} i x {nj} j per run, {cores} cores{}; fast paths at {:?} \
         (PGR_SIMD caps it); rates in million interactions per second (1 thread: per \
         processor second of the thread; all cores: per wall second)",
        if quick() { " (quick)" } else { "" },
        pgr::simd::detected()
    );
    println!(
        "{:<27} {:>10} {:>10} {:>10} {:>10} {:>8} {:>10}  fastest plain kernel",
        "pipeline", "fast 1T", "fast all", "reference", "plain f64", "fast/f64", "err vs f64"
    );
    for r in &rows {
        println!(
            "{:<27} {:>10.2} {:>10.2} {:>10.3} {:>10.2} {:>8.3} {:>10.2e}  {}",
            r.name,
            r.fast1 / 1e6,
            r.fast_all / 1e6,
            r.reference / 1e6,
            r.plain / 1e6,
            r.fast1 / r.plain,
            r.err,
            r.plain_name
        );
    }
    for (set, f) in &fractions {
        println!(
            "sph sets: {} pairs within 2h: {:.1} %",
            if set.is_empty() { "dense" } else { "sparse" },
            100.0 * f
        );
    }
    println!(
        "vectorised f32 gravity kernel: {:.2} M/s on 1 thread, rms error vs f64 {:.2e}",
        f32_rate / 1e6,
        f32_err
    );
    let g5 = rows.iter().find(|r| r.name == "gravity_g5");
    let sph = rows.iter().find(|r| r.name == "sph_density NMAN 16");
    let sph_sparse = rows.iter().find(|r| r.name == "sph_density NMAN 16 sparse");
    if let (Some(g5), Some(sph)) = (g5, sph) {
        let (f32r, _) = g5.extra.unwrap_or((f64::NAN, f64::NAN));
        println!(
            "target: fast gravity_g5 / vectorised f32 (1 thread) = {:.3} (at least 0.1, 0.25 wanted)",
            g5.fast1 / f32r
        );
        println!(
            "target: fast sph_density NMAN 16 (dense set) / plain f64 (1 thread) = {:.3} (at least 0.3, 0.5 wanted)",
            sph.fast1 / sph.plain
        );
        if let Some(sp) = sph_sparse {
            println!(
                "        on the sparse set (a few per cent of pairs within 2h; the f64 kernel's \
                 branches predict well there) = {:.3}",
                sp.fast1 / sp.plain
            );
        }
        if let Some(b) = f32_best {
            println!(
                "same instruction set: f32 kernel compiled for AVX-512 {:.2} M/s; fast gravity_g5 / it = {:.3}",
                b / 1e6,
                g5.fast1 / b
            );
        }
    }
}
