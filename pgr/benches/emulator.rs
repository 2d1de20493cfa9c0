//! Benchmark of the emulator: emulated interactions per second for every shipped pipeline
//! on every instruction-set level this processor has, next to the baselines a user would
//! pick, each compiled for the same level and measured in the same run, each with its
//! error against a plain `f64` result.
//!
//! `cargo bench -p pgr --bench emulator` (set `PGR_BENCH_QUICK=1` for a short smoke run).
//! Levels: portable, AVX2 and AVX-512 up to the processor's ([`pgr::simd::detected`];
//! `PGR_SIMD=portable|avx2|avx512` caps it, `PGR_BENCH_LEVELS=top` measures the top level
//! only, `PGR_BENCH_ONLY=<row>` one row only, for profiling; with `PGR_BENCH_PROFILE=<s>`
//! as well, that row's fast evaluator alone for `s` seconds, nothing else). At each level the emulator's
//! fast paths run capped to it ([`pgr::simd::force`]) and every baseline runs compiled for
//! it (AVX2 with FMA, AVX-512 F/VL/DQ/BW with FMA; portable: the crate's target, SSE2 on
//! x86-64). Single-thread rates are per processor second of the measuring thread
//! (`/proc/thread-self/schedstat`), so that time preempted on a shared machine is not
//! counted, and the best of five slices of the time budget; the all-cores rate (top level
//! only) is per wall second.
//!
//! Pipelines with a fused kernel (`pgr::emu::fused`: `gravity_g5`, `gravity_lns17`) get a
//! second row on the AVX2 level, "fused", with the kernel turned on (it is off by default:
//! the "fast 1T" figure is the default path's: the narrow evaluator, or `gravity_g5`'s
//! hand-written kernel), measured in the same run, and six
//! indented rows measured alternately (three rounds, the best of each): the tables read by
//! gathers (the default), scalar loads and polynomials (`pgr::emu::poly::Lookup`,
//! `PGR_TABLES`), each with the fused kernel off and on, with their ratios to the first;
//! `gravity_g5` also gets its hand-written kernel's row (`pgr::emu::fused::g5`, the default
//! "fast 1T" path; the six rows before it run with it off). On the AVX-512 level, where
//! the default is the narrow evaluator's 16-lane code, `gravity_g5` gets one indented row
//! for the hand-written kernel (AVX2 code, `PGR_G5_AVX512=1`) and a line beside its target.
//!
//! SPH rows get an indented row measured alternately (three rounds, the best of each): the
//! fast evaluator with the float units' range clamps always on and with them left out where
//! the bounds of the run's values prove them idle (`pgr::emu::bounds`, the default).
//!
//! Baselines:
//! * gravity: the fastest of three Phantom-GRAPE-class kernels written here, each at PG5's
//!   accuracy or better (measured beside PG5 through the g5 calls): [`pgr::native::gravity_f32`]
//!   (approximate reciprocal square root and one Newton step, i in registers, j streamed)
//!   and the runtime's `native` kernels [`pgr::native::mixed`] (f32 pairs, f64 sums) with
//!   a Newton step and with the raw seed, its mean error removed (PG5's own scheme); beside
//!   it a vectorised `f32` kernel with exact `sqrt` and division, and plain `f64`;
//! * SPH: plain `f64` kernels (by cases and branch-free), and vectorised `f64` and `f32`
//!   kernels (structure of arrays, 8 lanes, branch-free); the ratio is to the fastest `f64`.
//!
//! Targets (issue 15; one thread, same-level baselines, on AVX2 and AVX-512): fast
//! `gravity_g5` / the Phantom-GRAPE-class kernel >= 0.05 (0.1 wanted); fast `sph_density`
//! at mantissa 16 on the dense set / the fastest `f64` kernel >= 0.5; fast `sph_force` at
//! mantissa 16 / the fastest `f64` kernel >= 0.4.

use std::hint::black_box;
use std::time::Instant;

use pgr::emu::{Emulator, Evaluator, HostArrays};
use pgr::ir::Role;
use pgr::simd::Level;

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
#[inline(always)]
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
#[inline(always)]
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

/// The cubic spline `w(q)` (of `q^2`): with `BRANCHY` by cases (cheap where most pairs
/// are beyond 2h and the branch predicts well), else both pieces and a select (no branch
/// to mispredict where q spreads over [0, 2]). The benchmark times both and takes the
/// faster as the plain f64 kernel.
#[inline(always)]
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
#[inline(always)]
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
#[inline(always)]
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
#[inline(always)]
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
            // The pipeline's viscosity (`sph_force.pgdl`): the host folds alpha and beta
            // into c and f (c = (alpha / beta) c_s, f = beta s), so Pi = f (mu^2 - c mu) / rho.
            let pij = (mu * mu - cij * mu) * fij / rij;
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

/// Runs `f` compiled for `level` (its body must be `#[inline(always)]` code so that it is
/// compiled into the level's frame): the baselines' counterpart of the emulator's dispatch.
fn at_level<R>(level: Level, f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    match level {
        Level::Avx512 => {
            // SAFETY: the benchmark measures only levels up to `pgr::simd::detected`,
            // which reports Avx512 only when avx512f/bw/vl/dq/cd and avx2 were detected;
            // every AVX-512 processor has FMA (checked by `pgr::native::kernel_level` too).
            return unsafe { run_avx512(f) };
        }
        Level::Avx2 if pgr::native::kernel_level() >= Level::Avx2 => {
            // SAFETY: as above for avx2; `kernel_level` reports Avx2 only with FMA present.
            return unsafe { run_avx2(f) };
        }
        _ => {}
    }
    let _ = level;
    f()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn run_avx2<R>(f: impl FnOnce() -> R) -> R {
    f()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,avx512dq,avx512bw,avx2,fma")]
fn run_avx512<R>(f: impl FnOnce() -> R) -> R {
    f()
}

/// The floating-point types of the vectorised SPH kernels.
trait Real:
    Copy
    + Default
    + PartialOrd
    + std::ops::Add<Output = Self>
    + std::ops::Sub<Output = Self>
    + std::ops::Mul<Output = Self>
    + std::ops::Div<Output = Self>
{
    fn c(v: f64) -> Self;
    fn sqrt(self) -> Self;
    fn to64(self) -> f64;
}
impl Real for f64 {
    #[inline(always)]
    fn c(v: f64) -> Self {
        v
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn to64(self) -> f64 {
        self
    }
}
impl Real for f32 {
    #[inline(always)]
    fn c(v: f64) -> Self {
        v as f32
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f32::sqrt(self)
    }
    #[inline(always)]
    fn to64(self) -> f64 {
        f64::from(self)
    }
}

/// SPH particles as structure of arrays in `T`.
struct Sph<T> {
    n: usize,
    x: [Vec<T>; 3],
    v: [Vec<T>; 3],
    h: Vec<T>,
    m: Vec<T>,
    rho: Vec<T>,
    pr: Vec<T>,
    c: Vec<T>,
    f: Vec<T>,
}

fn sph_soa<T: Real>(a: &HostArrays) -> Sph<T> {
    let col = |k: &str| a.values[k].iter().map(|&v| T::c(v)).collect::<Vec<T>>();
    let comp = |k: &str, c: usize| {
        a.values[k]
            .iter()
            .skip(c)
            .step_by(3)
            .map(|&v| T::c(v))
            .collect::<Vec<T>>()
    };
    Sph {
        n: a.n,
        x: std::array::from_fn(|c| comp("x", c)),
        v: std::array::from_fn(|c| comp("v", c)),
        h: col("h"),
        m: col("m"),
        rho: col("rho"),
        pr: col("pr"),
        c: col("c"),
        f: col("f"),
    }
}

/// Lanes of the vectorised SPH kernels.
const VL: usize = 8;

#[inline(always)]
fn sel<T: Real>(c: bool, a: T, b: T) -> T {
    if c { a } else { b }
}

/// The branch-free spline pieces at `q^2`: (w, dw/dq / q).
#[inline(always)]
fn w_dw<T: Real>(q2: T) -> (T, T) {
    let q = q2.sqrt();
    let t0 = T::c(2.0) - q;
    let t = sel(t0 > T::c(0.0), t0, T::c(0.0));
    let inner = T::c(1.0) - T::c(1.5) * q2 + T::c(0.75) * q2 * q;
    let outer = T::c(0.25) * t * t * t;
    let dinner = T::c(-3.0) + T::c(2.25) * q;
    let douter = T::c(-0.75) * t * t / q;
    let near = q < T::c(1.0);
    (sel(near, inner, outer), sel(near, dinner, douter))
}

/// One particle's fields: x (3), v (3), h, m, rho, pr, c, f.
type P<T> = [T; 12];

/// Particle `k`'s fields.
#[inline(always)]
fn part<T: Real>(a: &Sph<T>, k: usize) -> P<T> {
    [
        a.x[0][k], a.x[1][k], a.x[2][k], a.v[0][k], a.v[1][k], a.v[2][k], a.h[k], a.m[k], a.rho[k],
        a.pr[k], a.c[k], a.f[k],
    ]
}

/// The fields of `VL` particles from `k0`, field by field (vector loads).
#[inline(always)]
fn chunk<T: Real>(a: &Sph<T>, k0: usize) -> [[T; VL]; 12] {
    let cols: [&Vec<T>; 12] = [
        &a.x[0], &a.x[1], &a.x[2], &a.v[0], &a.v[1], &a.v[2], &a.h, &a.m, &a.rho, &a.pr, &a.c, &a.f,
    ];
    cols.map(|c| {
        let mut v = [T::default(); VL];
        v.copy_from_slice(&c[k0..k0 + VL]);
        v
    })
}

/// One pair of the density stage: rho, div v, curl v, neighbour count terms.
#[inline(always)]
fn density_pair<T: Real>(i: &P<T>, j: &P<T>) -> [T; 6] {
    let d: [T; 3] = std::array::from_fn(|c| i[c] - j[c]);
    let dv: [T; 3] = std::array::from_fn(|c| i[3 + c] - j[3 + c]);
    let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
    let h = T::c(0.5) * (i[6] + j[6]);
    let hinv = T::c(1.0) / h;
    let hinv2 = hinv * hinv;
    let q2 = r2 * hinv2;
    let (w, dw) = w_dw(q2);
    let wh = w * hinv2 * hinv;
    let mgw = j[7] * dw * hinv2 * hinv2 * hinv;
    let vdotr = dv[0] * d[0] + dv[1] * d[1] + dv[2] * d[2];
    [
        j[7] * wh,
        mgw * vdotr,
        (dv[1] * d[2] - dv[2] * d[1]) * mgw,
        (dv[2] * d[0] - dv[0] * d[2]) * mgw,
        (dv[0] * d[1] - dv[1] * d[0]) * mgw,
        sel(q2 < T::c(4.0), T::c(1.0), T::c(0.0)),
    ]
}

/// One pair of the force stage: acceleration and du/dt terms.
#[inline(always)]
fn force_pair<T: Real>(i: &P<T>, j: &P<T>) -> [T; 4] {
    let d: [T; 3] = std::array::from_fn(|c| i[c] - j[c]);
    let dv: [T; 3] = std::array::from_fn(|c| i[3 + c] - j[3 + c]);
    let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
    let vdotr = dv[0] * d[0] + dv[1] * d[1] + dv[2] * d[2];
    let h = T::c(0.5) * (i[6] + j[6]);
    let hinv = T::c(1.0) / h;
    let hinv2 = hinv * hinv;
    let (_, dw) = w_dw(r2 * hinv2);
    let mgw = j[7] * dw * hinv2 * hinv2 * hinv;
    let mu = sel(
        vdotr < T::c(0.0),
        h * vdotr / (r2 + T::c(0.01) * h * h),
        T::c(0.0),
    );
    let cij = T::c(0.5) * (i[10] + j[10]);
    let rij = T::c(0.5) * (i[8] + j[8]);
    let fij = T::c(0.5) * (i[11] + j[11]);
    let pij = (mu * mu - cij * mu) * fij / rij;
    let kk = (i[9] + j[9] + pij) * mgw;
    [
        kk * d[0],
        kk * d[1],
        kk * d[2],
        (i[9] + T::c(0.5) * pij) * mgw * vdotr,
    ]
}

/// Sums `pair` over all j for every i, `VL` j at a time into lane accumulators (the loop
/// the compiler vectorises), the rest in lane 0; `out` gets `D` sums per i, scaled by `s`.
// Lane-indexed loops: the shape the compiler vectorises.
#[allow(clippy::needless_range_loop)]
#[inline(always)]
fn sph_vec<T: Real, const D: usize>(
    i: &Sph<T>,
    j: &Sph<T>,
    s: [f64; D],
    out: &mut [f64],
    pair: impl Fn(&P<T>, &P<T>) -> [T; D],
) {
    let n = j.n / VL * VL;
    for (p, o) in out.chunks_mut(D).enumerate().take(i.n) {
        let pi = part(i, p);
        let mut acc = [[T::default(); VL]; D];
        for c in (0..n).step_by(VL) {
            let ch = chunk(j, c);
            for l in 0..VL {
                let pj: P<T> = std::array::from_fn(|f| ch[f][l]);
                let t = pair(&pi, &pj);
                for d in 0..D {
                    acc[d][l] = acc[d][l] + t[d];
                }
            }
        }
        for k in n..j.n {
            let t = pair(&pi, &part(j, k));
            for d in 0..D {
                acc[d][0] = acc[d][0] + t[d];
            }
        }
        for d in 0..D {
            o[d] = s[d] * acc[d].iter().map(|v| v.to64()).sum::<f64>();
        }
    }
}

const PI1: f64 = std::f64::consts::FRAC_1_PI;

#[inline(always)]
fn density_vec<T: Real>(i: &Sph<T>, j: &Sph<T>, out: &mut [f64]) {
    sph_vec(i, j, [PI1, -PI1, PI1, PI1, PI1, 1.0], out, density_pair);
}

#[inline(always)]
fn force_vec<T: Real>(i: &Sph<T>, j: &Sph<T>, out: &mut [f64]) {
    sph_vec(i, j, [-PI1, -PI1, -PI1, PI1], out, force_pair);
}

/// A baseline's figures: name, rate, error against the plain `f64` result.
struct Base {
    name: &'static str,
    rate: f64,
    err: f64,
}

/// Times `kernel` (writing `len` outputs, `dim` per i-particle); its error against `want`
/// (or, when `want` is empty, its output becomes `want`).
fn baseline(
    name: &'static str,
    work: usize,
    want: &mut Vec<f64>,
    len: usize,
    dim: usize,
    kernel: &dyn Fn(&mut [f64]),
) -> Base {
    let mut out = vec![0.0; len];
    let rate = rate(work, || {
        kernel(&mut out);
        black_box(&out);
    });
    if want.is_empty() {
        *want = out.clone();
    }
    Base {
        name,
        rate,
        err: vec_err(&out, want, dim),
    }
}

/// The emulator's figures for one pipeline at one level.
struct Row {
    name: String,
    fast1: f64,
    /// With the fused kernel turned on (pipelines that have one; the default is the
    /// narrow evaluator's node-by-node loops), measured in the same run.
    fused: Option<f64>,
    /// Measured alternately (the best of three rounds each): the tables read by scalar
    /// loads, gathers and polynomials (`PGR_TABLES`), each with the fused kernel off and
    /// on (0 where the pipeline has no fused kernel or no polynomial).
    ab: Option<[f64; 7]>,
    /// On the AVX-512 level, the hand-written `gravity_g5` kernel (AVX2 code), which runs
    /// there only when asked (`PGR_G5_AVX512=1`), measured beside the default.
    g5_avx512: Option<f64>,
    fast_all: Option<f64>,
    reference: Option<f64>,
    /// The fast evaluator's results, flattened like the baselines' outputs.
    got: Vec<f64>,
}

/// Times the emulator on (i, j): the fast evaluator on this thread (at the level forced
/// on it), and with `top` on all cores and the reference interpreter (on two i).
fn emu_rates(
    name: &str,
    emu: &Emulator,
    params: &[(String, f64)],
    i: &HostArrays,
    j: &HostArrays,
    top: bool,
    flatten: impl Fn(&HostArrays) -> Vec<f64>,
) -> Row {
    let params = emu.params(params).unwrap_or_else(|e| panic!("{e}"));
    let (iw, jw) = device_words(emu, &params, i, j);
    let work = i.n * j.n;
    let run = |ev: Evaluator| {
        emu.run_words(&iw, &jw, ev)
            .unwrap_or_else(|e| panic!("{e}"))
    };
    let one = Evaluator::Fast {
        threads: 1,
        block: block(),
    };
    let fast1 = rate(work, || {
        black_box(run(one));
    });
    // The fused kernels run on the AVX2 level only.
    let avx2 = pgr::simd::level() == Level::Avx2;
    let g5 = pgr::emu::fused::g5::applies(emu);
    let g5_was = pgr::emu::fused::g5::enabled();
    let fused = pgr::emu::fused::kernel_name(emu).filter(|_| avx2).map(|_| {
        let was = pgr::emu::fused::enabled();
        pgr::emu::fused::set_enabled(true);
        pgr::emu::fused::g5::set_enabled(false);
        let r = rate(work, || {
            black_box(run(one));
        });
        pgr::emu::fused::set_enabled(was);
        pgr::emu::fused::g5::set_enabled(g5_was);
        r
    });
    let g5_avx512 = (pgr::simd::level() == Level::Avx512 && g5 && g5_was).then(|| {
        pgr::emu::fused::g5::set_on_avx512(true);
        let r = rate(work, || {
            black_box(run(one));
        });
        pgr::emu::fused::g5::set_on_avx512(false);
        r
    });
    // The ways of reading the tables (scalar loads, gathers, polynomials), with the fused
    // kernel off and on, measured alternately (three rounds, the best of each), so that a
    // load change on a shared machine does not decide their ratios.
    let with_fused = pgr::emu::fused::kernel_name(emu).is_some();
    let with_poly = pgr::emu::poly::count(emu) > 0;
    // Only for the pipelines with table units the kernels read one way or another.
    let ab = (avx2 && (with_fused || with_poly)).then(|| {
        use pgr::emu::poly::Lookup;
        let fused_was = pgr::emu::fused::enabled();
        let lookup_was = pgr::emu::poly::lookup();
        let mut best = [0.0f64; 7];
        for _ in 0..3 {
            for (k, b) in best.iter_mut().enumerate() {
                let lookup = [Lookup::Loads, Lookup::Gather, Lookup::Poly][k % 3];
                let fused = (3..6).contains(&k);
                if (fused && !with_fused)
                    || (lookup == Lookup::Poly && !with_poly)
                    || (k == 6 && !g5)
                {
                    continue;
                }
                pgr::emu::poly::set_lookup(lookup);
                pgr::emu::fused::set_enabled(fused);
                pgr::emu::fused::g5::set_enabled(k == 6);
                *b = b.max(rate(work, || {
                    black_box(run(one));
                }));
            }
        }
        pgr::emu::poly::set_lookup(lookup_was);
        pgr::emu::fused::set_enabled(fused_was);
        pgr::emu::fused::g5::set_enabled(g5_was);
        best
    });
    let only = std::env::var("PGR_BENCH_ONLY").is_ok();
    let fast_all = (top && !only).then(|| {
        rate_wall(work, || {
            black_box(run(Evaluator::Fast {
                threads: 0,
                block: block(),
            }));
        })
    });
    let reference = (top && !only).then(|| {
        let ni_ref = 2.min(i.n);
        let iw_ref = pgr::emu::DeviceWords {
            n: ni_ref,
            per_particle: iw.per_particle,
            words: iw.words[..ni_ref * iw.per_particle].to_vec(),
        };
        rate(ni_ref * j.n, || {
            black_box(
                emu.run_words(&iw_ref, &jw, Evaluator::Reference)
                    .unwrap_or_else(|e| panic!("{e}")),
            );
        })
    });
    let host = emu
        .decode(&run(one), &params)
        .unwrap_or_else(|e| panic!("{e}"));
    Row {
        name: name.to_string(),
        fast1,
        fused,
        ab,
        g5_avx512,
        fast_all,
        reference,
        got: flatten(&host),
    }
}

/// The device words of `i` and `j` at the host parameters `params`.
fn device_words(
    emu: &Emulator,
    params: &std::collections::BTreeMap<String, f64>,
    i: &HostArrays,
    j: &HostArrays,
) -> (pgr::emu::DeviceWords, pgr::emu::DeviceWords) {
    let iw = emu
        .encode(Role::I, i, params)
        .unwrap_or_else(|e| panic!("{e}"));
    let jw = emu
        .encode(Role::J, j, params)
        .unwrap_or_else(|e| panic!("{e}"));
    (iw, jw)
}

/// [`device_words`] at the default parameters, and the fast evaluator on one thread.
fn words_one_thread(
    emu: &Emulator,
    i: &HostArrays,
    j: &HostArrays,
) -> (pgr::emu::DeviceWords, pgr::emu::DeviceWords, Evaluator) {
    let params = emu.params(&[]).unwrap_or_else(|e| panic!("{e}"));
    let (iw, jw) = device_words(emu, &params, i, j);
    let one = Evaluator::Fast {
        threads: 1,
        block: block(),
    };
    (iw, jw, one)
}

/// The fast evaluator on one thread with the float units' range clamps always on, and
/// with them left out where the bounds prove them idle (the default), measured
/// alternately: the best of three rounds each, in M interactions per second.
fn clamp_ab(emu: &Emulator, i: &HostArrays, j: &HostArrays) -> [f64; 2] {
    let (iw, jw, one) = words_one_thread(emu, i, j);
    let was = pgr::emu::bounds::enabled();
    let mut best = [0.0f64; 2];
    for _ in 0..3 {
        for (k, b) in best.iter_mut().enumerate() {
            pgr::emu::bounds::set_enabled(k == 1);
            *b = b.max(rate(i.n * j.n, || {
                black_box(
                    emu.run_words(&iw, &jw, one)
                        .unwrap_or_else(|e| panic!("{e}")),
                );
            }));
        }
    }
    pgr::emu::bounds::set_enabled(was);
    best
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

/// The levels to measure: every level up to the detected one (`PGR_BENCH_LEVELS=top`:
/// that one only).
fn levels() -> Vec<Level> {
    let top = pgr::simd::detected();
    if std::env::var("PGR_BENCH_LEVELS").is_ok_and(|v| v == "top") {
        return vec![top];
    }
    [Level::Portable, Level::Avx2, Level::Avx512]
        .into_iter()
        .filter(|&l| l <= top)
        .collect()
}

fn opt(v: Option<f64>) -> String {
    v.map_or_else(|| "-".to_string(), |r| format!("{:.2}", r / 1e6))
}

fn main() {
    let (ni, nj) = if quick() { (32, 1024) } else { (128, 4096) };
    let only = std::env::var("PGR_BENCH_ONLY").ok();
    let wanted = |name: &str| only.as_deref().is_none_or(|o| o == name);
    let mut rng = Rng(2026);
    let (gi, gj) = gravity_sets(&mut rng, ni, nj);
    let mmin = 0.5 / nj as f64 / 1000.0;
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
    let pi: Vec<[f32; 3]> = gi.values["x"]
        .chunks(3)
        .map(|p| [p[0] as f32, p[1] as f32, p[2] as f32])
        .collect();
    let pj: Vec<[f32; 4]> = gj.values["x"]
        .chunks(3)
        .zip(&gj.values["m"])
        .map(|(p, &m)| [p[0] as f32, p[1] as f32, p[2] as f32, m as f32])
        .collect();
    let gravity_pipelines = [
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
    ];
    let grav_emus: Vec<_> = gravity_pipelines
        .iter()
        .map(|(n, _)| pipeline(n, &[]))
        .collect();

    // Dense (the j-list of a neighbour search: most pairs within 2h) and sparse (a random
    // box: a few per cent within 2h) SPH sets. The fast evaluator skips pairs whose
    // accumulator terms are all exact zeros, the baselines compute every pair: the targets
    // are read on the dense set, where that skipping cannot help.
    let si = sph_set(&mut rng, ni, 0.2);
    let sj = sph_set(&mut rng, nj, 0.2);
    let (si_sparse, sj_sparse) = (sph_set(&mut rng, ni, 1.0), sph_set(&mut rng, nj, 1.0));
    if let Some(secs) = std::env::var("PGR_BENCH_PROFILE")
        .ok()
        .and_then(|v| v.parse::<f64>().ok())
    {
        // For `perf record`: only the fast evaluator (one thread, the top level) on one row
        // (`PGR_BENCH_ONLY`: a gravity pipeline's name, or an SPH row), for `secs` seconds,
        // no baselines.
        let row = only.as_deref().unwrap_or("sph_density NMAN 16");
        let mut w = row.split_whitespace();
        let stage = w.next().unwrap_or("");
        let gravity = gravity_pipelines
            .iter()
            .zip(&grav_emus)
            .find(|((n, _), _)| *n == stage);
        let sph;
        let (emu, (iw, jw, one)) = if let Some(((_, params), emu)) = gravity {
            let params = emu.params(params).unwrap_or_else(|e| panic!("{e}"));
            let (iw, jw) = device_words(emu, &params, &gi, &gj);
            let one = Evaluator::Fast {
                threads: 1,
                block: block(),
            };
            (emu, (iw, jw, one))
        } else {
            let man = w.nth(1).unwrap_or("16");
            let (hi, hj) = if row.ends_with("sparse") {
                (&si_sparse, &sj_sparse)
            } else {
                (&si, &sj)
            };
            sph = pipeline(stage, &[("NMAN", man)]);
            (&sph, words_one_thread(&sph, hi, hj))
        };
        let (t, c0) = (Instant::now(), thread_cpu());
        let mut runs = 0usize;
        while t.elapsed().as_secs_f64() < secs {
            black_box(
                emu.run_words(&iw, &jw, one)
                    .unwrap_or_else(|e| panic!("{e}")),
            );
            runs += 1;
        }
        let cpu = thread_cpu().zip(c0).map_or(f64::NAN, |(c, c0)| c - c0);
        let r = (runs * ni * nj) as f64 / cpu;
        println!(
            "profile {row}: {:.2} M/s (per processor second, one thread)",
            r / 1e6
        );
        return;
    }
    let soa_of = |a: &HostArrays| (sph_soa::<f64>(a), sph_soa::<f32>(a));
    let dense = (soa_of(&si), soa_of(&sj));
    let sparse = (soa_of(&si_sparse), soa_of(&sj_sparse));
    let mut fractions = Vec::new();
    for (set, (i, j)) in [("dense", (&si, &sj)), ("sparse", (&si_sparse, &sj_sparse))] {
        let mut want = vec![0.0; 6 * ni];
        density_f64::<true>(i, j, &mut want);
        let nnb: f64 = want.iter().skip(5).step_by(6).sum();
        fractions.push((set, nnb / (ni * nj) as f64));
    }

    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!(
        "emulator benchmark: {ni} i x {nj} j per run, {cores} cores{}; levels up to {:?} \
         (PGR_SIMD caps it); rates in million interactions per second (1 thread: per \
         processor second of the thread; all cores: per wall second, top level only)",
        if quick() { " (quick)" } else { "" },
        pgr::simd::detected()
    );
    for (set, f) in &fractions {
        println!("sph sets: {set} pairs within 2h: {:.1} %", 100.0 * f);
    }
    let top = pgr::simd::detected();
    let mut summary = Vec::new();
    for level in levels() {
        pgr::simd::force(Some(level));
        let is_top = level == top;
        println!();
        println!(
            "== level {level:?} (emulator fast paths and baselines compiled for it; \
             native kernel at {:?}) ==",
            pgr::native::kernel_level()
        );

        // Gravity baselines.
        let work = ni * nj;
        let mut want = Vec::new();
        let g64 = baseline("f64", work, &mut want, 3 * ni, 3, &|a| {
            at_level(level, || {
                gravity_f64(&gi.values["x"], &gj.values["x"], &gj.values["m"], 1e-4, a)
            })
        });
        let pg = {
            let mut out4 = vec![[0f32; 4]; ni];
            let rate = rate(work, || {
                pgr::native::gravity_f32(black_box(&pi), black_box(&pj), 1e-4, &mut out4)
                    .unwrap_or_else(|e| panic!("{e}"));
                black_box(&out4);
            });
            let flat: Vec<f64> = out4
                .iter()
                .flat_map(|o| o[..3].iter().map(|&v| f64::from(v)))
                .collect();
            Base {
                name: "PG-class f32 (rsqrt + Newton)",
                rate,
                err: vec_err(&flat, &want, 3),
            }
        };
        // The runtime's `native` kernels (f32 pairs, f64 sums, 8 i per register): with a
        // Newton step, and the raw seed with its mean error removed (`native:fast`, PG5's
        // own scheme).
        let mixed = |refine: pgr::native::mixed::Refine, name: &'static str| {
            let set = pgr::native::mixed::JSet::new(&gj.values["x"], &gj.values["m"])
                .unwrap_or_else(|e| panic!("{e}"));
            let (mut a, mut p) = (vec![0.0; 3 * ni], vec![0.0; ni]);
            let rate = rate(work, || {
                pgr::native::mixed::gravity_at(
                    level,
                    refine,
                    black_box(&set),
                    black_box(&gi.values["x"]),
                    &[1e-4],
                    &mut a,
                    &mut p,
                )
                .unwrap_or_else(|e| panic!("{e}"));
                black_box(&a);
            });
            Base {
                name,
                rate,
                err: vec_err(&a, &want, 3),
            }
        };
        let newton = mixed(
            pgr::native::mixed::Refine::Newton,
            "PG-class mixed (rsqrt + Newton, f64 sums)",
        );
        let raw = mixed(
            pgr::native::mixed::Refine::Raw,
            "PG5 scheme mixed (raw rsqrt, bias removed)",
        );
        // The baseline of the target: the fastest of the three. All are at PG5's accuracy
        // or better where PG5 itself was measured (the same harness through the g5 calls:
        // PG5 2.569e-5, the raw seed's 2.565e-5; docs/host-performance.md); on this set
        // the raw seed's error is printed beside it.
        let candidates = [pg, newton, raw];
        for b in &candidates {
            println!(
                "PG-class candidate: {} {:.1} M/s (err {:.2e})",
                b.name,
                b.rate / 1e6,
                b.err
            );
        }
        let [first, second, third] = candidates;
        let pg = [second, third]
            .into_iter()
            .fold(first, |a, b| if b.rate > a.rate { b } else { a });
        let exact32 = baseline("f32 exact sqrt/div", work, &mut want, 3 * ni, 3, &|a| {
            at_level(level, || gravity_f32(&gi.values["x"], &soa, 1e-4, a))
        });
        println!(
            "gravity baselines: the fastest PG-class kernel: {} {:.1} M/s \
             (err {:.2e}); {} {:.1} M/s (err {:.2e}); {} {:.1} M/s",
            pg.name,
            pg.rate / 1e6,
            pg.err,
            exact32.name,
            exact32.rate / 1e6,
            exact32.err,
            g64.name,
            g64.rate / 1e6
        );
        println!(
            "{:<27} {:>9} {:>9} {:>9} {:>8} {:>8} {:>8} {:>10}",
            "pipeline", "fast 1T", "fast all", "ref", "/PG", "/f32", "/f64", "err vs f64"
        );
        for ((name, params), emu) in gravity_pipelines.iter().zip(&grav_emus) {
            if !wanted(name) {
                continue;
            }
            let r = emu_rates(name, emu, params, &gi, &gj, is_top, |h| {
                h.values["a"].clone()
            });
            println!(
                "{:<27} {:>9.2} {:>9} {:>9} {:>8.4} {:>8.3} {:>8.3} {:>10.2e}",
                r.name,
                r.fast1 / 1e6,
                opt(r.fast_all),
                opt(r.reference),
                r.fast1 / pg.rate,
                r.fast1 / exact32.rate,
                r.fast1 / g64.rate,
                vec_err(&r.got, &want, 3)
            );
            if let Some(u) = r.fused {
                println!(
                    "{:<27} {:>9.2} {:>9} {:>9} {:>8.4} {:>8.3} {:>8.3}   (PGR_FUSED=1; this / fast 1T = {:.2})",
                    format!("{} fused", r.name),
                    u / 1e6,
                    "-",
                    "-",
                    u / pg.rate,
                    u / exact32.rate,
                    u / g64.rate,
                    u / r.fast1
                );
            }
            if let Some(u) = r.g5_avx512 {
                println!(
                    "  {:<38} {:>9.2} M/s  /PG {:.4}  / fast 1T {:.2}",
                    "hand-written kernel (AVX2 code; PGR_G5_AVX512=1)",
                    u / 1e6,
                    u / pg.rate,
                    u / r.fast1
                );
            }
            if let Some(ab) = r.ab {
                let names = [
                    "scalar loads (PGR_TABLES=loads)",
                    "gathers (PGR_TABLES=gather)",
                    "polynomials (PGR_TABLES=poly)",
                    "fused, scalar loads (PGR_FUSED=1)",
                    "fused, gathers",
                    "fused, polynomials",
                    "hand-written gravity_g5 kernel (default)",
                ];
                for (k, name) in names.iter().enumerate() {
                    if ab[k] > 0.0 {
                        println!(
                            "  {:<38} {:>9.2} M/s  /PG {:.4}  / first {:.2}  (alternating runs)",
                            name,
                            ab[k] / 1e6,
                            ab[k] / pg.rate,
                            ab[k] / ab[0]
                        );
                    }
                }
            }
            if *name == "gravity_g5" {
                summary.push(format!(
                    "target [{level:?}]: fast gravity_g5 / PG-class kernel ({}, 1 thread) = \
                     {:.4} (at least 0.05, 0.1 wanted); / exact f32 kernel = {:.3}; baseline \
                     errors {:.2e} and {:.2e}, gravity_g5's {:.2e}",
                    pg.name,
                    r.fast1 / pg.rate,
                    r.fast1 / exact32.rate,
                    pg.err,
                    exact32.err,
                    vec_err(&r.got, &want, 3)
                ));
                if let Some(u) = r.g5_avx512 {
                    summary.push(format!(
                        "  [{level:?}] the hand-written kernel (AVX2 code, PGR_G5_AVX512=1) \
                         / PG-class kernel = {:.4}",
                        u / pg.rate
                    ));
                }
            }
        }

        // SPH.
        println!(
            "{:<27} {:>9} {:>9} {:>9} {:>8} {:>10}  fastest f64 baseline (others)",
            "pipeline", "fast 1T", "fast all", "ref", "/f64", "err vs f64"
        );
        for (stage, man, setname) in [
            ("sph_density", "16", "dense"),
            ("sph_density", "23", "dense"),
            ("sph_density", "16", "sparse"),
            ("sph_force", "16", "dense"),
            ("sph_force", "23", "dense"),
        ] {
            let label = format!(
                "{stage} NMAN {man}{}",
                if setname == "sparse" { " sparse" } else { "" }
            );
            if !wanted(&label) {
                continue;
            }
            let ((i64s, i32s), (j64s, j32s)) = if setname == "dense" { &dense } else { &sparse };
            let (hi, hj) = if setname == "dense" {
                (&si, &sj)
            } else {
                (&si_sparse, &sj_sparse)
            };
            let density = stage == "sph_density";
            let dim = if density { 6 } else { 4 };
            let len = dim * ni;
            let mut want = Vec::new();
            let bases = if density {
                vec![
                    baseline("f64 by cases", work, &mut want, len, dim, &|o| {
                        at_level(level, || density_f64::<true>(hi, hj, o))
                    }),
                    baseline("f64 select", work, &mut want, len, dim, &|o| {
                        at_level(level, || density_f64::<false>(hi, hj, o))
                    }),
                    baseline("f64 vectorised", work, &mut want, len, dim, &|o| {
                        at_level(level, || density_vec(i64s, j64s, o))
                    }),
                    baseline("f32 vectorised", work, &mut want, len, dim, &|o| {
                        at_level(level, || density_vec(i32s, j32s, o))
                    }),
                ]
            } else {
                vec![
                    baseline("f64 by cases", work, &mut want, len, dim, &|o| {
                        at_level(level, || force_f64::<true>(hi, hj, o))
                    }),
                    baseline("f64 select", work, &mut want, len, dim, &|o| {
                        at_level(level, || force_f64::<false>(hi, hj, o))
                    }),
                    baseline("f64 vectorised", work, &mut want, len, dim, &|o| {
                        at_level(level, || force_vec(i64s, j64s, o))
                    }),
                    baseline("f32 vectorised", work, &mut want, len, dim, &|o| {
                        at_level(level, || force_vec(i32s, j32s, o))
                    }),
                ]
            };
            let emu = pipeline(stage, &[("NMAN", man)]);
            let r = emu_rates(&label, &emu, &[], hi, hj, is_top, |h| {
                let mut v = Vec::new();
                for p in 0..h.n {
                    if density {
                        for k in ["rho", "divv", "rotx", "roty", "rotz", "nnb"] {
                            v.push(h.values[k][p]);
                        }
                    } else {
                        v.extend_from_slice(&h.values["a"][3 * p..3 * p + 3]);
                        v.push(h.values["dudt"][p]);
                    }
                }
                v
            });
            // For the density, the error of rho alone (the other outputs cancel and are
            // noisier).
            let err = |got: &[f64]| {
                if density {
                    let g: Vec<f64> = got.iter().step_by(6).copied().collect();
                    let w: Vec<f64> = want.iter().step_by(6).copied().collect();
                    vec_err(&g, &w, 1)
                } else {
                    vec_err(got, &want, dim)
                }
            };
            let best = bases
                .iter()
                .filter(|b| b.name.starts_with("f64"))
                .max_by(|a, b| a.rate.total_cmp(&b.rate))
                .unwrap_or(&bases[0]);
            let others: Vec<String> = bases
                .iter()
                .map(|b| format!("{} {:.1}", b.name, b.rate / 1e6))
                .collect();
            println!(
                "{:<27} {:>9.2} {:>9} {:>9} {:>8.3} {:>10.2e}  {} {:.1} M/s ({})",
                r.name,
                r.fast1 / 1e6,
                opt(r.fast_all),
                opt(r.reference),
                r.fast1 / best.rate,
                err(&r.got),
                best.name,
                best.rate / 1e6,
                others.join(", ")
            );
            // The float units with and without their range clamp (`pgr::emu::bounds`),
            // measured alternately (three rounds, the best of each).
            let ab = clamp_ab(&emu, hi, hj);
            println!(
                "  {:<38} {:>9.2} M/s clamped, {:.2} M/s clamp-free: {:.3}  (alternating runs)",
                format!("{label} clamp-free / clamped"),
                ab[0] / 1e6,
                ab[1] / 1e6,
                ab[1] / ab[0]
            );
            let f32v = bases.iter().find(|b| b.name == "f32 vectorised");
            let target = match (stage, man, setname) {
                ("sph_density", "16", "dense") => Some("0.5"),
                ("sph_force", "16", "dense") => Some("0.4"),
                _ => None,
            };
            if let Some(t) = target {
                summary.push(format!(
                    "target [{level:?}]: fast {label} / fastest f64 ({}) = {:.3} (at least {t}); \
                     / f32 vectorised = {:.3} (its error {:.2e}); emulator error {:.2e}",
                    best.name,
                    r.fast1 / best.rate,
                    f32v.map_or(f64::NAN, |b| r.fast1 / b.rate),
                    f32v.map_or(f64::NAN, |b| b.err),
                    err(&r.got)
                ));
            }
        }
    }
    pgr::simd::force(None);
    println!();
    for s in &summary {
        println!("{s}");
    }
    if top < Level::Avx512 {
        println!(
            "(this processor has no AVX-512: the AVX-512 level was not measured here; \
             its figures need an AVX-512 machine)"
        );
    }
}
