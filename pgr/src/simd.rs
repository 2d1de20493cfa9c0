//! Runtime selection of the instruction set for the fast paths: the one place in `pgr`
//! allowed to use `unsafe`.
//!
//! The fast loops of [`crate::prim`] and the emulator are plain Rust. The crate-internal
//! macro `dispatch!` writes such a loop out once per [`Level`] and runs the copy of the
//! level of this thread ([`level`]) inside a function compiled with AVX-512 (F, BW, VL,
//! DQ, CD) or AVX2 enabled, when the processor has them (detected once at run time), so
//! that the compiler vectorises it 8 or 4 lanes wide with vector leading-zero counts and
//! variable shifts; on the portable level it runs as compiled for the crate's target (SSE2
//! on x86-64). Table-driven loops (log adders, `ftol`, `ltof`) are split
//! on the AVX levels into a vector pass forming the table addresses, scalar table loads,
//! and a vector pass for the rest (`with_lookup!`). The emulator's narrow evaluator runs
//! its 32-bit loops, table loads included, through `slices1` / `slices2` instead: a frame
//! per level whose parameters are the slices, so that the compiler may vectorise the loads
//! as 16-lane gathers on 32-bit indices (measured faster than the split passes there).
//!
//! Every level gives the same bits: only integer operations and separately rounded
//! binary64 `+ - * / sqrt` are used (no FMA is enabled, and Rust never contracts
//! `a * b + c`). Tests (`tests/simd_levels.rs`) run the fast paths on every level
//! ([`force`]) against the references.
//!
//! The level can be capped with the environment variable `PGR_SIMD` (`portable`, `avx2`,
//! `avx512`), read once, for benchmarking.

#![allow(unsafe_code)]

use std::cell::Cell;
use std::sync::atomic::{AtomicU8, Ordering};

/// An instruction-set level of the fast paths.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Level {
    /// Whatever the crate is compiled for (SSE2 on x86-64).
    Portable = 1,
    /// AVX2 with BMI1/2 and LZCNT.
    Avx2 = 2,
    /// AVX-512 F, BW, VL, DQ and CD, with AVX2, BMI1/2 and LZCNT.
    Avx512 = 3,
}

/// The detected (and capped) level; 0 until detected.
static DETECTED: AtomicU8 = AtomicU8::new(0);

thread_local! {
    /// A per-thread cap set by [`force`] (0: none).
    static FORCED: Cell<u8> = const { Cell::new(0) };
}

fn from_u8(v: u8) -> Level {
    match v {
        3 => Level::Avx512,
        2 => Level::Avx2,
        _ => Level::Portable,
    }
}

#[cfg(target_arch = "x86_64")]
fn detect() -> Level {
    let avx2 = std::is_x86_feature_detected!("avx2")
        && std::is_x86_feature_detected!("bmi1")
        && std::is_x86_feature_detected!("bmi2")
        && std::is_x86_feature_detected!("lzcnt");
    let avx512 = avx2
        && std::is_x86_feature_detected!("avx512f")
        && std::is_x86_feature_detected!("avx512bw")
        && std::is_x86_feature_detected!("avx512vl")
        && std::is_x86_feature_detected!("avx512dq")
        && std::is_x86_feature_detected!("avx512cd");
    if avx512 {
        Level::Avx512
    } else if avx2 {
        Level::Avx2
    } else {
        Level::Portable
    }
}

#[cfg(not(target_arch = "x86_64"))]
fn detect() -> Level {
    Level::Portable
}

/// The highest level the processor supports, capped by `PGR_SIMD` if set.
pub fn detected() -> Level {
    let v = DETECTED.load(Ordering::Relaxed);
    if v != 0 {
        return from_u8(v);
    }
    let hw = detect();
    let cap = match std::env::var("PGR_SIMD").ok().as_deref() {
        Some("portable") => Level::Portable,
        Some("avx2") => Level::Avx2,
        _ => Level::Avx512,
    };
    let l = hw.min(cap);
    DETECTED.store(l as u8, Ordering::Relaxed);
    l
}

/// The level the fast paths use on this thread: [`detected`], capped by [`force`].
pub fn level() -> Level {
    let d = detected();
    match FORCED.with(Cell::get) {
        0 => d,
        f => d.min(from_u8(f)),
    }
}

/// Caps the level used on the calling thread (`None` removes the cap); for tests and
/// benchmarks that compare the levels. A cap above the processor's level has no effect.
/// Threads spawned by the emulator do not inherit it: use one thread when it matters.
pub fn force(cap: Option<Level>) {
    FORCED.with(|c| c.set(cap.map_or(0, |l| l as u8)));
}

/// Proof that the processor has the features of [`Level::Avx2`]; made only by [`tokens`].
#[derive(Clone, Copy, Debug)]
pub(crate) struct Avx2Token(());

/// Proof that the processor has the features of [`Level::Avx512`]; made only by [`tokens`].
#[derive(Clone, Copy, Debug)]
pub(crate) struct Avx512Token(());

#[cfg(target_arch = "x86_64")]
impl Avx512Token {
    /// The AVX2 proof it implies (`detect` finds the AVX-512 level only with the AVX2
    /// level's features).
    pub(crate) fn avx2(self) -> Avx2Token {
        Avx2Token(())
    }
}

/// The level of [`level`] with its proof, for [`dispatch!`](crate::simd::dispatch).
#[derive(Clone, Copy, Debug)]
pub(crate) enum Tokens {
    /// Run the portable code.
    Portable,
    /// AVX2 may be used.
    Avx2(Avx2Token),
    /// AVX-512 may be used.
    Avx512(Avx512Token),
}

/// The current level of this thread as a [`Tokens`].
#[inline]
pub(crate) fn tokens() -> Tokens {
    match level() {
        Level::Avx512 => Tokens::Avx512(Avx512Token(())),
        Level::Avx2 => Tokens::Avx2(Avx2Token(())),
        Level::Portable => Tokens::Portable,
    }
}

/// `dispatch!(expr)`: evaluates `expr` (typically a call of `#[inline(always)]` loops)
/// compiled for the level of [`level`]. The expression is written out once per level, each
/// copy in a closure called from one place only, so that the compiler inlines it into the
/// feature-enabled frame and vectorises it there.
macro_rules! dispatch {
    ($e:expr) => {
        match $crate::simd::tokens() {
            $crate::simd::Tokens::Avx512(t) => $crate::simd::with_avx512(t, || $e),
            $crate::simd::Tokens::Avx2(t) => $crate::simd::with_avx2(t, || $e),
            $crate::simd::Tokens::Portable => $e,
        }
    };
}
pub(crate) use dispatch;

/// The dispatch of the binary64 loops (the float units' rounding, the SPH kernel units,
/// the float accumulators' scans): now the same as [`dispatch!`](crate::simd::dispatch).
/// It used to leave the AVX2 level on the portable (SSE2) code, which had measured faster
/// once; on the AVX2 benchmark machine (AMD EPYC) the AVX2 copies now run 1.75 - 2.3 times
/// as fast (`cargo bench -p pgr --bench emulator`, one thread: `sph_density` NMAN 16 6 -> 17
/// M/s, `sph_force` 7.4 -> 13.0, `gravity_f32` 22 -> 52; `docs/host-performance.md`).
macro_rules! dispatch512 {
    ($e:expr) => {
        $crate::simd::dispatch!($e)
    };
}
pub(crate) use dispatch512;

/// `with_lookup!(index, finish, table, z, whole)` for table-driven loops over the output
/// slice `z`: on the AVX levels runs `index` (compiled for the level; it must leave a table
/// index in every `z[k]`), then replaces every `z[k]` by `table[z[k]]` with scalar loads
/// (AVX gathers measured slower than scalar loads on the benchmark machine), then `finish`
/// (compiled for the level; it reads the looked-up entries from `z`). On the portable level
/// runs `whole`, the single-pass loop. `table.len()` must be a power of two.
macro_rules! with_lookup {
    ($index:expr, $finish:expr, $table:expr, $z:expr, $whole:expr) => {
        match $crate::simd::tokens() {
            $crate::simd::Tokens::Avx512(t) => {
                $crate::simd::with_avx512(t, || $index);
                $crate::simd::lookup($table, $z);
                $crate::simd::with_avx512(t, || $finish);
            }
            $crate::simd::Tokens::Avx2(t) => {
                $crate::simd::with_avx2(t, || $index);
                $crate::simd::lookup($table, $z);
                $crate::simd::with_avx2(t, || $finish);
            }
            $crate::simd::Tokens::Portable => $whole,
        }
    };
}
pub(crate) use with_lookup;

/// `z[k] = table[x[k] mod table.len()]` by scalar loads (`table.len()` a power of two), for
/// the table-driven loops whose table index is a bit field of the input.
#[inline(never)]
pub(crate) fn lookup_from<T: Copy + Into<u64>>(table: &[T], x: &[u64], z: &mut [u64]) {
    let tmask = table.len().wrapping_sub(1);
    for (v, &a) in z.iter_mut().zip(x) {
        *v = table.get(a as usize & tmask).map_or(0, |&t| t.into());
    }
}

/// `z[k] = table[z[k] mod table.len()]` by scalar loads (`table.len()` a power of two).
#[inline(never)]
pub(crate) fn lookup<T: Copy + Into<u64>>(table: &[T], z: &mut [u64]) {
    let tmask = table.len().wrapping_sub(1);
    for v in z.iter_mut() {
        *v = table.get(*v as usize & tmask).map_or(0, |&t| t.into());
    }
}

/// A loop over slices with two inputs, for [`slices2`]; `run` must be `#[inline(always)]`
/// so that it is compiled into the level's frame.
pub(crate) trait Kernel2<T, U, V> {
    /// `z[k] = f(x[k], y[k])` over the common length.
    fn run(&self, x: &[T], y: &[U], z: &mut [V]);
}

/// A loop over slices with one input, for [`slices1`] (see [`Kernel2`]).
pub(crate) trait Kernel1<T, V> {
    /// `z[k] = f(x[k])` over the common length.
    fn run(&self, x: &[T], z: &mut [V]);
}

/// `k.run(x, y, z)` compiled for the level of `tok` (from [`tokens`]), inside a function
/// of which `x`, `y` and `z` are the parameters: so the compiler knows that the output does
/// not overlap the inputs or anything else the loop reads (such as a lookup table), and
/// can vectorise table loads as gathers. Inlined into [`dispatch!`](crate::simd::dispatch)
/// frames, such a loop loses that knowledge and stays scalar.
#[inline(always)]
pub(crate) fn slices2<T, U, V, K: Kernel2<T, U, V>>(
    tok: Tokens,
    k: &K,
    x: &[T],
    y: &[U],
    z: &mut [V],
) {
    match tok {
        #[cfg(target_arch = "x86_64")]
        Tokens::Avx512(t) => {
            let _ = t;
            // SAFETY: an `Avx512Token` is made only by `tokens` when `level` is `Avx512`,
            // and `detect` reports that level only when every feature enabled on
            // `slices2_avx512` was detected.
            unsafe { slices2_avx512(k, x, y, z) }
        }
        #[cfg(target_arch = "x86_64")]
        Tokens::Avx2(t) => {
            let _ = t;
            // SAFETY: an `Avx2Token` is made only by `tokens` when `level` is `Avx2`, and
            // `detect` reports that level only when avx2, bmi1, bmi2 and lzcnt were detected.
            unsafe { slices2_avx2(k, x, y, z) }
        }
        _ => slices2_plain(k, x, y, z),
    }
}

/// `k.run(x, z)` as [`slices2`] for one input.
#[inline(always)]
pub(crate) fn slices1<T, V, K: Kernel1<T, V>>(tok: Tokens, k: &K, x: &[T], z: &mut [V]) {
    match tok {
        #[cfg(target_arch = "x86_64")]
        Tokens::Avx512(t) => {
            let _ = t;
            // SAFETY: as in `slices2`, for the features of `slices1_avx512`.
            unsafe { slices1_avx512(k, x, z) }
        }
        #[cfg(target_arch = "x86_64")]
        Tokens::Avx2(t) => {
            let _ = t;
            // SAFETY: as in `slices2`, for the features of `slices1_avx2`.
            unsafe { slices1_avx2(k, x, z) }
        }
        _ => slices1_plain(k, x, z),
    }
}

#[inline(never)]
fn slices2_plain<T, U, V, K: Kernel2<T, U, V>>(k: &K, x: &[T], y: &[U], z: &mut [V]) {
    k.run(x, y, z)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,bmi1,bmi2,lzcnt")]
#[inline(never)]
fn slices2_avx2<T, U, V, K: Kernel2<T, U, V>>(k: &K, x: &[T], y: &[U], z: &mut [V]) {
    k.run(x, y, z)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq,avx512cd,avx2,bmi1,bmi2,lzcnt")]
#[inline(never)]
fn slices2_avx512<T, U, V, K: Kernel2<T, U, V>>(k: &K, x: &[T], y: &[U], z: &mut [V]) {
    k.run(x, y, z)
}

#[inline(never)]
fn slices1_plain<T, V, K: Kernel1<T, V>>(k: &K, x: &[T], z: &mut [V]) {
    k.run(x, z)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,bmi1,bmi2,lzcnt")]
#[inline(never)]
fn slices1_avx2<T, V, K: Kernel1<T, V>>(k: &K, x: &[T], z: &mut [V]) {
    k.run(x, z)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq,avx512cd,avx2,bmi1,bmi2,lzcnt")]
#[inline(never)]
fn slices1_avx512<T, V, K: Kernel1<T, V>>(k: &K, x: &[T], z: &mut [V]) {
    k.run(x, z)
}

/// Runs `f` in a frame compiled with AVX2 (see [`dispatch!`](crate::simd::dispatch)).
#[inline(always)]
pub(crate) fn with_avx2<R, F: FnOnce() -> R>(t: Avx2Token, f: F) -> R {
    let _ = t;
    #[cfg(target_arch = "x86_64")]
    {
        // SAFETY: an `Avx2Token` is made only by `tokens` when `level` is `Avx2`, and
        // `detect` reports that level only when avx2, bmi1, bmi2 and lzcnt were detected.
        unsafe { run_avx2(f) }
    }
    #[cfg(not(target_arch = "x86_64"))]
    f()
}

/// Runs `f` in a frame compiled with AVX-512 (see [`dispatch!`](crate::simd::dispatch)).
#[inline(always)]
pub(crate) fn with_avx512<R, F: FnOnce() -> R>(t: Avx512Token, f: F) -> R {
    let _ = t;
    #[cfg(target_arch = "x86_64")]
    {
        // SAFETY: an `Avx512Token` is made only by `tokens` when `level` is `Avx512`, and
        // `detect` reports that level only when avx512f, avx512bw, avx512vl, avx512dq,
        // avx512cd, avx2, bmi1, bmi2 and lzcnt were detected.
        unsafe { run_avx512(f) }
    }
    #[cfg(not(target_arch = "x86_64"))]
    f()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,bmi1,bmi2,lzcnt")]
fn run_avx2<R, F: FnOnce() -> R>(f: F) -> R {
    f()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq,avx512cd,avx2,bmi1,bmi2,lzcnt")]
fn run_avx512<R, F: FnOnce() -> R>(f: F) -> R {
    f()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn force_caps_the_level_on_this_thread() {
        force(Some(Level::Portable));
        assert_eq!(level(), Level::Portable);
        assert_eq!(dispatch!(3 + 4), 7);
        force(None);
        assert_eq!(level(), detected());
    }
}
