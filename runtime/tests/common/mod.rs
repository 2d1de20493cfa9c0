//! What the runtime's tests share: deterministic particle sets, and for the C-ABI tests
//! where the crate and its cdylib are, whether an outside tool is there (a loud skip, or a
//! failure under `CI=true`), and a C program built and run against the library.

#![allow(dead_code)] // each test file uses its own part

use std::path::{Path, PathBuf};

use progrape::HostArrays;
use std::process::Command;

pub fn crate_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Where the cdylib is: `target/<profile>` after a `cargo build`, `target/<profile>/deps`
/// after a `cargo test` (which does not copy it up); the newer of the two when both exist
/// (a `cargo build` before the last change leaves a stale copy in `target/<profile>`).
pub fn lib_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test path");
    let deps = exe.parent().expect("target/<profile>/deps").to_path_buf();
    let profile = deps.parent().expect("target/<profile>").to_path_buf();
    let mtime = |d: &PathBuf| {
        std::fs::metadata(d.join("libprogrape.so"))
            .and_then(|m| m.modified())
            .ok()
    };
    match (mtime(&profile), mtime(&deps)) {
        (Some(a), Some(b)) if a >= b => profile,
        (Some(_), None) => profile,
        _ => deps,
    }
}

/// Whether `tool --version` runs; without it the caller skips, loudly, except under
/// `CI=true`, where this fails.
pub fn require(tool: &str) -> bool {
    let ok = Command::new(tool)
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "`{tool}` is missing and CI=true: install it (.ci/run installs it)"
        );
        eprintln!("!!! SKIPPED: `{tool}` not found; install it to run this test");
    }
    ok
}

/// The C compiler the C tests build with: `$CC` when set (for a cross build, e.g.
/// `aarch64-linux-gnu-gcc`), else `cc`.
pub fn cc() -> String {
    std::env::var("CC")
        .ok()
        .filter(|c| !c.trim().is_empty())
        .unwrap_or_else(|| "cc".to_string())
}

/// Compiles `tests/c/<src>` with [`cc`] against the headers and [`lib_dir`]'s library
/// into `exe`; whether it compiled.
pub fn compile_c(src: &str, exe: &Path) -> bool {
    let lib = lib_dir();
    Command::new(cc())
        .arg(crate_dir().join("tests/c").join(src))
        .arg("-I")
        .arg(crate_dir().join("include"))
        .arg("-L")
        .arg(&lib)
        .arg(format!("-Wl,-rpath,{}", lib.display()))
        .args(["-lprogrape", "-lm", "-Wall", "-Werror", "-o"])
        .arg(exe)
        .status()
        .expect("cc runs")
        .success()
}

/// A command running `exe` against the library it was linked with (cargo's library path
/// may hold a stale copy first).
pub fn run_c(exe: &Path) -> Command {
    let mut c = Command::new(exe);
    c.env("LD_LIBRARY_PATH", lib_dir())
        .env_remove("PROGRAPE_BITSTREAM");
    c
}

/// A deterministic generator (xorshift), uniform in [0, 1).
pub fn next(s: &mut u64) -> f64 {
    *s ^= *s << 13;
    *s ^= *s >> 7;
    *s ^= *s << 17;
    (*s >> 11) as f64 / (1u64 << 53) as f64
}

/// SPH gas: `n` particles uniform in the unit cube, velocities in [-1, 1), equal masses,
/// smoothing lengths giving about `neighbours` within 2h (10% spread).
pub fn gas(seed: u64, n: usize, neighbours: f64) -> HostArrays {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let h0 = 0.5 * (3.0 * neighbours / (4.0 * std::f64::consts::PI * n as f64)).cbrt();
    HostArrays::new(n)
        .with("x", (0..3 * n).map(|_| next(&mut s)).collect())
        .with("v", (0..3 * n).map(|_| 2.0 * next(&mut s) - 1.0).collect())
        .with("m", vec![1.0 / n as f64; n])
        .with(
            "h",
            (0..n).map(|_| h0 * (0.9 + 0.2 * next(&mut s))).collect(),
        )
}
