//! The SPH calls of the C ABI from C: `tests/c/sph.c` built with `cc` against the
//! library and `progrape.h`, run on the mock board and on the emulator (each against
//! float64, plus the error paths; see the C file); the two print the same figures.
//!
//! Needs a C compiler (`cc`); without one it is skipped with a loud note, except under
//! `CI=true`, where it fails.

use std::path::PathBuf;
use std::process::Command;

fn crate_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Where the cdylib is: `target/<profile>` after a `cargo build`, `target/<profile>/deps`
/// after a `cargo test` (which does not copy it up); the newer of the two when both exist
/// (a `cargo build` before the last change leaves a stale copy in `target/<profile>`).
fn lib_dir() -> PathBuf {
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

#[test]
fn c_sph_calls_on_the_mock_and_the_emulator() {
    let ok = Command::new("cc")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "`cc` is missing and CI=true: install it (.ci/run installs it)"
        );
        eprintln!("!!! SKIPPED: `cc` not found; install it to run this test");
        return;
    }
    let dir = tempfile::tempdir().expect("tmp");
    let exe = dir.path().join("sph");
    let lib = lib_dir();
    let st = Command::new("cc")
        .arg(crate_dir().join("tests/c/sph.c"))
        .arg("-I")
        .arg(crate_dir().join("include"))
        .arg("-L")
        .arg(&lib)
        .arg(format!("-Wl,-rpath,{}", lib.display()))
        .args(["-lprogrape", "-lm", "-Wall", "-Werror", "-o"])
        .arg(&exe)
        .status()
        .expect("cc runs");
    assert!(st.success(), "sph.c compiles against progrape.h");
    let mut outputs = Vec::new();
    for device in ["mock", "emulator"] {
        let out = Command::new(&exe)
            .arg(device)
            // cargo's library path may hold a stale copy first: the one linked against.
            .env("LD_LIBRARY_PATH", &lib)
            .env_remove("PROGRAPE_BITSTREAM")
            .output()
            .expect("run");
        let stdout = String::from_utf8_lossy(&out.stdout);
        eprintln!("{stdout}");
        assert!(
            out.status.success() && stdout.contains("sph: all ok"),
            "{device}: {stdout}\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(!stdout.contains("FAIL"), "{stdout}");
        outputs.push(stdout.replace(&format!("device {device}:"), "device DEVICE:"));
    }
    // The mock board computes with the emulator: the same printed figures (%.3e / %.5f of
    // the differences to float64, the counts, the rounds of adapt_h).
    assert_eq!(
        outputs[0], outputs[1],
        "the mock and the emulator print the same"
    );
}
