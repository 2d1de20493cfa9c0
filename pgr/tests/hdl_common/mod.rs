//! Shared by the GHDL co-simulation tests: find GHDL (skip loudly outside CI, fail under
//! `CI=true`), analyse, elaborate and run a bench, read its verdict.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

use pgr::hdl::VhdlFile;

/// Whether GHDL runs here. Under `CI=true` a missing GHDL is a failure.
pub fn have_ghdl(test: &str) -> bool {
    let ok = Command::new("ghdl")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        if std::env::var("CI").is_ok_and(|v| v == "true") {
            panic!("{test}: GHDL is not installed (apt-get install ghdl); CI=true requires it");
        }
        eprintln!("\n*** {test}: SKIPPED: GHDL is not installed (apt-get install ghdl) ***\n");
    }
    ok
}

/// A fresh scratch directory under target/.
pub fn scratch(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("hdl")
        .join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("scratch directory");
    d
}

/// `ghdl CMD --std=93 --workdir=DIR REST...` in `dir`.
fn ghdl(dir: &Path, args: &[&str]) -> std::process::Output {
    Command::new("ghdl")
        .arg(args[0])
        .arg("--std=93")
        .arg(format!("--workdir={}", dir.display()))
        .args(&args[1..])
        .current_dir(dir)
        .output()
        .expect("ghdl runs")
}

/// The checks a bench made: analyse `files` and the bench, elaborate and run `top`; panics
/// with GHDL's output unless the bench printed `PGR-TB checks=N errors=0` and exited 0.
pub fn run_bench(dir: &Path, files: &[VhdlFile], bench: &str, top: &str) -> (u64, String) {
    let mut names = Vec::new();
    for f in files {
        std::fs::write(dir.join(&f.name), &f.text).expect("write VHDL");
        names.push(f.name.clone());
    }
    std::fs::write(dir.join("tb.vhd"), bench).expect("write bench");
    names.push("tb.vhd".into());
    let mut args = vec!["-a"];
    args.extend(names.iter().map(String::as_str));
    let a = ghdl(dir, &args);
    assert!(
        a.status.success(),
        "ghdl -a failed in {}:\n{}{}",
        dir.display(),
        String::from_utf8_lossy(&a.stdout),
        String::from_utf8_lossy(&a.stderr)
    );
    let e = ghdl(dir, &["-e", top]);
    assert!(
        e.status.success(),
        "ghdl -e {top} failed:\n{}",
        String::from_utf8_lossy(&e.stderr)
    );
    let r = ghdl(dir, &["-r", top, "--ieee-asserts=disable-at-0"]);
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&r.stdout),
        String::from_utf8_lossy(&r.stderr)
    );
    assert!(
        r.status.success(),
        "bench {top} failed in {}:\n{text}",
        dir.display()
    );
    let line = text
        .lines()
        .find(|l| l.contains("PGR-TB checks="))
        .unwrap_or_else(|| panic!("bench {top} printed no verdict:\n{text}"));
    let field = |k: &str| -> u64 {
        line.split_whitespace()
            .find_map(|w| w.strip_prefix(k))
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("bad verdict line `{line}`"))
    };
    assert_eq!(field("errors="), 0, "bench {top}: {text}");
    (field("checks="), text)
}
