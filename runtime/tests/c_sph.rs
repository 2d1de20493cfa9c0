//! The SPH calls of the C ABI from C: `tests/c/sph.c` built with the C compiler against the
//! library and `progrape.h`, run on the mock board and on the emulator (each against
//! float64, plus the error paths; see the C file); the two print the same figures.
//!
//! Needs a C compiler (`$CC`, else `cc`); without one it is skipped with a loud note,
//! except under `CI=true`, where it fails.

mod common;

use common::{cc, compile_c, require, run_c};

#[test]
fn c_sph_calls_on_the_mock_and_the_emulator() {
    if !require(&cc()) {
        return;
    }
    let dir = tempfile::tempdir().expect("tmp");
    let exe = dir.path().join("sph");
    assert!(
        compile_c("sph.c", &exe),
        "sph.c compiles against progrape.h"
    );
    let mut outputs = Vec::new();
    for device in ["mock", "emulator"] {
        let out = run_c(&exe).arg(device).output().expect("run");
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
