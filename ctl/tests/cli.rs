//! The command line on the mock device: what `bench` prints, its exit codes, `list`.

use std::process::{Command, Output};

fn ctl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_progrape-ctl"))
        .args(args)
        .output()
        .expect("progrape-ctl runs")
}

fn text(o: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn bench_on_the_mock_prints_every_figure() {
    let o = ctl(&["bench", "--target", "mock", "-n", "80", "--threads", "2"]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(0), "stdout:\n{out}\nstderr:\n{err}");
    for want in [
        "mock Bioler-3",
        "gravity_g5: 80 i x 80 j",
        "board path",
        "M interactions/s",
        "modelled board",
        "emulator direct",
        "plain f64 kernel",
        "board / f64",
        "force: relative error per particle rms",
        "potential: relative error per particle rms",
        "board == emulator, bit for bit: yes",
    ] {
        assert!(out.contains(want), "`{want}` missing from:\n{out}");
    }
    // The figures are numbers: the force error of GRAPE-5 precision is near 0.2%.
    let line = out
        .lines()
        .find(|l| l.contains("force: relative error"))
        .expect("force line");
    let rms: f64 = line
        .split("rms ")
        .nth(1)
        .and_then(|s| s.split(',').next())
        .and_then(|s| s.trim().parse().ok())
        .expect("an rms figure");
    assert!(rms > 1e-4 && rms < 1e-2, "{line}");
}

#[test]
fn bench_all_pipelines_with_a_table() {
    let o = ctl(&["-q", "bench", "--target", "mock", "--all", "-n", "24"]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(0), "stdout:\n{out}\nstderr:\n{err}");
    for name in progrape::SHIPPED {
        assert!(
            out.lines()
                .any(|l| l.starts_with(name) && l.ends_with("same")),
            "no table row for {name}:\n{out}"
        );
    }
    assert!(out.contains("density rho: relative error"), "{out}");
    assert!(out.contains("acceleration: rms"), "{out}");
    assert!(!out.contains("NO"), "{out}");
}

#[test]
fn usage_errors_exit_2_with_a_message() {
    for (args, says) in [
        (vec!["bench", "--pipeline", "gravity_g6"], "possible values"),
        (vec!["bench", "--target", "bogus"], "not a target"),
        (vec!["bench", "-n", "0"], "give 1 to"),
        (vec!["bench", "-n", "100000000"], "give 1 to"),
        (vec!["bench", "-n", "lots"], "not a particle count"),
        (vec!["frobnicate"], "unrecognized subcommand"),
    ] {
        let o = ctl(&args);
        let (_, err) = text(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: `{says}` not in {err}");
    }
}

#[test]
fn no_board_and_no_mock_is_a_setup_error() {
    let root = std::path::Path::new("/sys");
    if progrape::find_boards(root).is_ok_and(|b| !b.is_empty()) {
        eprintln!("NOTE: a board is present; the no-board case is not checked here");
        return;
    }
    let o = ctl(&["bench", "--target", "auto", "--no-mock", "-n", "8"]);
    let (_, err) = text(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("no Bioler-3 board could be opened"), "{err}");
    assert!(err.contains("--target mock"), "{err}");
    // A PCI address with no device behind it.
    let o = ctl(&["bench", "--target", "0000:7f:1f.7", "-n", "8"]);
    let (_, err) = text(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("0000:7f:1f.7"), "{err}");
}

#[test]
fn auto_says_when_it_uses_the_mock() {
    if progrape::find_boards(std::path::Path::new("/sys")).is_ok_and(|b| !b.is_empty()) {
        eprintln!("NOTE: a board is present; the fallback is not checked here");
        return;
    }
    let o = ctl(&["bench", "-n", "16"]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(0), "{out}\n{err}");
    assert!(err.contains("using the mock device"), "{err}");
    assert!(out.contains("mock Bioler-3 (software;"), "{out}");
}

#[test]
fn list_says_what_bench_will_use() {
    let o = ctl(&["list"]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert!(out.starts_with("boards: "), "{out}");
    if out.contains("none") {
        assert!(out.contains("bench will use the mock device"), "{out}");
    }
}
