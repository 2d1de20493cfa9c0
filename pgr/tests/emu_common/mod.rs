//! Shared helpers of the emulator tests: the shipped pipelines, a small deterministic
//! random generator and particle sets in host units.
#![allow(dead_code)]

use pgr::emu::{DeviceWords, Emulator, HostArrays};
use pgr::ir::{Pipeline, Role};

/// The path of a shipped pipeline.
pub fn pgdl_path(name: &str) -> String {
    format!(
        "{}/../bitstreams/pgdl/{name}.pgdl",
        env!("CARGO_MANIFEST_DIR")
    )
}

/// Parse a shipped pipeline with macro overrides.
pub fn pipeline(name: &str, macros: &[(&str, &str)]) -> Pipeline {
    match pgr::pgdl::parse_file_with(pgdl_path(name), macros) {
        Ok(p) => p,
        Err(e) => panic!("{}", e.render()),
    }
}

/// Build an emulator or fail the test with the message.
pub fn emulator(p: &Pipeline) -> Emulator {
    match Emulator::new(p) {
        Ok(e) => e,
        Err(e) => panic!("{e}"),
    }
}

/// SplitMix64.
pub struct Rng(pub u64);

impl Rng {
    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn f(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [a, b).
    pub fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.f()
    }

    /// `n` values uniform in [a, b).
    pub fn vec(&mut self, n: usize, a: f64, b: f64) -> Vec<f64> {
        (0..n).map(|_| self.range(a, b)).collect()
    }
}

/// Gravity particles: positions in a cube of half-width `half` around 0, masses in
/// `[m0, m1)`.
pub fn gravity_particles(rng: &mut Rng, n: usize, half: f64, m0: f64, m1: f64) -> HostArrays {
    HostArrays::new(n)
        .with("x", rng.vec(3 * n, -half, half))
        .with("m", rng.vec(n, m0, m1))
}

/// SPH particles in the unit cube with the fields both stages read.
pub fn sph_particles(rng: &mut Rng, n: usize) -> HostArrays {
    let mut h = HostArrays::new(n)
        .with("x", rng.vec(3 * n, 0.0, 1.0))
        .with("v", rng.vec(3 * n, -1.0, 1.0))
        .with("m", rng.vec(n, 0.5 / n as f64, 1.5 / n as f64))
        .with("h", rng.vec(n, 0.2, 0.4));
    h.values.insert("rho".into(), rng.vec(n, 0.5, 2.0));
    h.values.insert("pr".into(), rng.vec(n, 0.1, 1.0));
    h.values.insert("c".into(), rng.vec(n, 0.5, 1.5));
    h.values.insert("f".into(), rng.vec(n, 0.8, 1.0));
    h
}

/// Every instruction-set level of [`pgr::simd`], lowest first.
pub const SIMD_LEVELS: [pgr::simd::Level; 3] = [
    pgr::simd::Level::Portable,
    pgr::simd::Level::Avx2,
    pgr::simd::Level::Avx512,
];

/// The levels of [`SIMD_LEVELS`] this process can run (the processor has them and
/// `PGR_SIMD` does not cap them), and those it cannot.
pub fn simd_split() -> (Vec<pgr::simd::Level>, Vec<pgr::simd::Level>) {
    let have = pgr::simd::detected();
    SIMD_LEVELS.iter().partition(|&&l| l <= have)
}

/// Runs `f` with the level forced (on this thread) to each level this process can run,
/// checks that the force took, and reports the coverage ([`simd_coverage`]).
pub fn each_simd_level(test: &str, mut f: impl FnMut(pgr::simd::Level)) {
    let (ran, missing) = simd_split();
    for &l in &ran {
        pgr::simd::force(Some(l));
        assert_eq!(pgr::simd::level(), l, "{test}: forcing {l:?} did not take");
        f(l);
    }
    pgr::simd::force(None);
    simd_coverage(test, &ran, &missing);
}

/// Says which levels `test` ran and which it did NOT, written to the process's stderr
/// directly (libtest captures `eprintln!` of passing tests, not this), so that every
/// `cargo test` shows it. `PGR_REQUIRE_SIMD=avx512` (or `avx2`) turns a level that did not
/// run into a failure, for machines that are meant to cover it.
pub fn simd_coverage(test: &str, ran: &[pgr::simd::Level], missing: &[pgr::simd::Level]) {
    use std::io::Write;
    let mut line = format!("{test}: SIMD levels run: {ran:?}");
    if !missing.is_empty() {
        line += &format!(
            "; NOT COVERED: {missing:?} (this processor lacks them or PGR_SIMD caps them; \
             their kernels did not run)"
        );
    }
    let _ = writeln!(std::io::stderr(), "{line}");
    let required = match std::env::var("PGR_REQUIRE_SIMD").ok().as_deref() {
        Some("avx512") => Some(pgr::simd::Level::Avx512),
        Some("avx2") => Some(pgr::simd::Level::Avx2),
        _ => None,
    };
    if let Some(r) = required {
        assert!(
            ran.contains(&r),
            "{test}: PGR_REQUIRE_SIMD asks for {r:?}, which did not run here"
        );
    }
}

/// `n` particles of random words of `role`, each element uniform within its width.
pub fn random_words(emu: &Emulator, role: Role, n: usize, rng: &mut Rng) -> DeviceWords {
    let widths: Vec<u32> = emu
        .pipeline()
        .interface
        .vars_of(role)
        .flat_map(|v| std::iter::repeat_n(v.format.width(), v.len as usize))
        .collect();
    let per = widths.len();
    assert_eq!(per, emu.per_particle(role));
    let words = (0..n * per)
        .map(|k| {
            let w = widths[k % per];
            let r = u128::from(rng.next_u64()) << 64 | u128::from(rng.next_u64());
            if w >= 128 { r } else { r & ((1u128 << w) - 1) }
        })
        .collect();
    DeviceWords {
        n,
        per_particle: per,
        words,
    }
}
