//! The C ABI from outside: the committed `progrape.h` is what cbindgen generates now, the
//! shared library exports only `progrape_*` and `g5_*` symbols, and a C program exercises
//! the error paths (tests/c/errors.c) against the library with the headers.
//!
//! The C test needs a C compiler (`$CC`, else `cc`); without one it is skipped with a
//! loud note, except under `CI=true`, where it fails.

mod common;

use common::{cc, compile_c, crate_dir, lib_dir, require, run_c};
use std::process::Command;

/// The names of the `g5_*` calls (they belong to gp5util.h, not progrape.h).
fn g5_names() -> Vec<String> {
    let src = std::fs::read_to_string(crate_dir().join("src/capi/g5.rs")).expect("g5.rs");
    src.lines()
        .filter_map(|l| {
            let at = l.find("extern \"C\" fn g5_")?;
            let rest = &l[at + "extern \"C\" fn ".len()..];
            Some(rest[..rest.find('(')?].to_string())
        })
        .collect()
}

/// `pub const` items of the runtime outside the C ABI (not `PROGRAPE_*`).
fn rust_constants() -> Vec<String> {
    let mut out = Vec::new();
    let mut stack = vec![crate_dir().join("src")];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).expect("src").flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "rs") {
                let text = std::fs::read_to_string(&p).expect("source");
                for l in text.lines() {
                    if let Some(rest) = l.trim_start().strip_prefix("pub const ") {
                        let name: String = rest
                            .chars()
                            .take_while(|c| c.is_alphanumeric() || *c == '_')
                            .collect();
                        if !name.starts_with("PROGRAPE_") {
                            out.push(name);
                        }
                    }
                }
            }
        }
    }
    out
}

fn generate() -> String {
    let dir = crate_dir();
    let mut config = cbindgen::Config::from_file(dir.join("cbindgen.toml")).expect("cbindgen.toml");
    // Only the C ABI's items: not the g5 calls (gp5util.h) nor the Rust API's constants.
    config.export.exclude = g5_names();
    config.export.exclude.extend(rust_constants());
    let mut out = Vec::new();
    cbindgen::Builder::new()
        .with_crate(&dir)
        .with_config(config)
        .generate()
        .expect("cbindgen generates the header")
        .write(&mut out);
    String::from_utf8(out).expect("utf-8")
}

#[test]
fn the_committed_header_is_current() {
    let path = crate_dir().join("include/progrape.h");
    let now = generate();
    if std::env::var_os("UPDATE_HEADERS").is_some() {
        std::fs::write(&path, &now).expect("write progrape.h");
        eprintln!("wrote {}", path.display());
        return;
    }
    let committed = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        committed == now,
        "runtime/include/progrape.h is not what cbindgen generates from runtime/src/capi: \
         regenerate it with `UPDATE_HEADERS=1 cargo test -p progrape --test c_abi` and commit it"
    );
    for name in [
        "progrape_gravity_open",
        "progrape_last_error",
        "PROGRAPE_ERR_INPUT",
    ] {
        assert!(now.contains(name), "{name} in progrape.h");
    }
    assert!(!now.contains("g5_open"), "the g5 calls live in gp5util.h");
    // Every g5 call of the library is declared in gp5util.h (the Fortran aliases are
    // described there, not declared).
    let gp5 = std::fs::read_to_string(crate_dir().join("include/gp5util.h")).expect("gp5util.h");
    for n in g5_names().iter().filter(|n| !n.ends_with('_')) {
        assert!(gp5.contains(&format!(" {n}(")), "{n} declared in gp5util.h");
    }
}

#[test]
fn exported_symbols_carry_the_prefix() {
    if !require("nm") {
        return;
    }
    let so = lib_dir().join("libprogrape.so");
    assert!(so.exists(), "{} (the cdylib) exists", so.display());
    let out = Command::new("nm")
        .args(["-D", "--defined-only"])
        .arg(&so)
        .output()
        .expect("nm");
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    let names: Vec<&str> = text
        .lines()
        .filter_map(|l| {
            let mut f = l.split_whitespace();
            let (_, kind, name) = (f.next()?, f.next()?, f.next()?);
            // Functions and data (text, data, read-only); not the linker's markers.
            matches!(kind, "T" | "D" | "R" | "B").then_some(name)
        })
        .collect();
    assert!(names.len() > 40, "{names:?}");
    let stray: Vec<&&str> = names
        .iter()
        .filter(|n| !(n.starts_with("progrape_") || n.starts_with("g5_")))
        .collect();
    assert!(stray.is_empty(), "symbols without the prefix: {stray:?}");
    for n in [
        "g5_open",
        "g5_calculate_force_on_xMC",
        "g5_set_xmj_",
        "progrape_last_error",
    ] {
        assert!(names.contains(&n), "{n} exported");
    }
}

#[test]
fn c_error_paths() {
    if !require(&cc()) {
        return;
    }
    let dir = tempfile::tempdir().expect("tmp");
    let exe = dir.path().join("errors");
    assert!(
        compile_c("errors.c", &exe),
        "errors.c compiles against progrape.h and gp5util.h"
    );
    let out = run_c(&exe)
        .env("PROGRAPE_DEVICE", "mock")
        .env("PROGRAPE_ON_ERROR", "continue")
        .output()
        .expect("run");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    eprintln!("{stdout}");
    assert!(
        out.status.success() && stdout.contains("all ok"),
        "{stdout}\n{stderr}"
    );
    assert!(
        stderr.contains("libprogrape: g5_run:"),
        "messages on stderr: {stderr}"
    );

    // The default: a failing g5 call prints and exits with status 1.
    let out = run_c(&exe)
        .arg("g5-exit")
        .env("PROGRAPE_DEVICE", "mock")
        .env_remove("PROGRAPE_ON_ERROR")
        .output()
        .expect("run");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(!String::from_utf8_lossy(&out.stdout).contains("still running"));
    assert!(
        stderr.contains("g5_set_n") && stderr.contains("g5_open first"),
        "{stderr}"
    );
    assert!(stderr.contains("PROGRAPE_ON_ERROR=continue"), "{stderr}");
}
