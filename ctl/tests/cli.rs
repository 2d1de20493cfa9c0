//! The command line on the mock device: what `bench` prints, its exit codes, `list`.

use std::process::{Command, Output};

fn ctl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_progrape-ctl"))
        .env_remove("PROGRAPE_DEVICE")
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
        "gravity_g5 (g5): 80 i x 80 j",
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
            out.lines().any(|l| l.starts_with("board")
                && l.split_whitespace().nth(1) == Some(name)
                && l.ends_with("same")),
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
        (vec!["bench", "--target", "bogus"], "device spec `bogus`"),
        (
            vec!["bench", "--precision", "f16"],
            "give lns17, g5, g5u, f32 or f64",
        ),
        (
            vec!["bench", "--pipeline", "sph_density", "--precision", "30"],
            "mantissa bits",
        ),
        (vec!["bench", "--backend", "gpu"], "possible values"),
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
    if out.contains("boards: 0") {
        assert!(out.contains("bench will use the mock device"), "{out}");
    }
}

fn json(o: &Output) -> serde_json::Value {
    let (out, err) = text(o);
    serde_json::from_str(&out).unwrap_or_else(|e| panic!("not JSON ({e}):\n{out}\n{err}"))
}

#[test]
fn bench_sweeps_precision_and_n_with_json_rows_and_a_plot() {
    let dir = tempfile::tempdir().expect("tempdir");
    let png = dir.path().join("b.png");
    let o = ctl(&[
        "--json",
        "bench",
        "--device",
        "mock",
        "--precision",
        "lns17,g5,f32,f64",
        "-n",
        "64,128",
        "--threads",
        "2",
        "--plot",
        png.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{:?}", text(&o));
    let v = json(&o);
    assert_eq!(v["ok"], true);
    let rows = v["rows"].as_array().expect("rows");
    // 3 pipelines x 2 N x (board, emulator) + f64 once per N.
    assert_eq!(rows.len(), 3 * 2 * 2 + 2, "{v}");
    for r in rows {
        assert!(
            r["interactions_per_s"].as_f64().is_some_and(|x| x > 0.0),
            "{r}"
        );
        assert!(r["wall_s"].as_f64().is_some_and(|x| x > 0.0), "{r}");
        let e = r["error"].as_f64().expect("error");
        match r["backend"].as_str() {
            Some("board") => {
                assert_eq!(r["bit_exact"], true, "{r}");
                let m = r["modelled_board_s"].as_f64().expect("modelled");
                assert!(
                    m > 0.0 && r["modelled_gflops"].as_f64().is_some_and(|g| g > 0.0),
                    "{r}"
                );
                assert!(e > 0.0 && e < 0.05, "{r}");
            }
            Some("emulator") => assert!(e > 0.0 && e < 0.05, "{r}"),
            Some("f64") => assert_eq!(e, 0.0),
            other => panic!("backend {other:?}"),
        }
    }
    // The errors order as the precisions do: f32 < lns17 and g5 (GRAPE-5 class, ~1e-3).
    let err_of = |p: &str| {
        rows.iter()
            .find(|r| r["precision"] == p && r["backend"] == "board" && r["n"] == 128)
            .and_then(|r| r["error"].as_f64())
            .expect("row")
    };
    assert!(err_of("f32") < err_of("g5") / 10.0 && err_of("f32") < err_of("lns17") / 10.0);
    let bytes = std::fs::read(&png).expect("the plot is written");
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
}

#[test]
fn bench_sph_mantissa_sweep_compiles_other_widths() {
    let o = ctl(&[
        "-q",
        "bench",
        "--device",
        "mock",
        "--pipeline",
        "sph_density",
        "--precision",
        "8,16,23",
        "-n",
        "48",
        "--backend",
        "board",
    ]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(0), "{out}\n{err}");
    let rms = |m: &str| -> f64 {
        let line = out
            .lines()
            .find(|l| l.starts_with("board") && l.split_whitespace().nth(2) == Some(m))
            .unwrap_or_else(|| panic!("no {m} row in {out}"));
        line.split("rho rms ")
            .nth(1)
            .and_then(|s| s.split_whitespace().next())
            .and_then(|s| s.parse().ok())
            .expect("an error figure")
    };
    // Each 4 to 8 more mantissa bits cut the density error by well over 10.
    assert!(
        rms("m8") > 10.0 * rms("m16") && rms("m16") > 10.0 * rms("m23"),
        "{out}"
    );
    assert!(out.contains("modelled"), "{out}");
}

#[test]
fn timing_paper_within_20_percent_and_progrape_gains() {
    let o = ctl(&["--json", "bench", "--timing", "paper", "--fig7-n", "20000"]);
    assert_eq!(o.status.code(), Some(0), "{:?}", text(&o));
    let v = json(&o);
    let pts = v["points"].as_array().expect("points");
    assert_eq!(pts.len(), 3);
    for p in pts {
        let paper = p["paper"]["paper_gflops"].as_f64().expect("paper");
        let model = p["model_with_conversion"]["gflops"]
            .as_f64()
            .expect("model");
        assert!((model / paper - 1.0).abs() <= 0.2, "{p}");
        assert!(p["gain"].as_f64().is_some_and(|g| g > 1.0), "{p}");
    }
    let o = ctl(&["bench", "--timing", "progrape", "--fig7-n", "20000"]);
    let (out, _) = text(&o);
    assert_eq!(o.status.code(), Some(0));
    assert!(
        out.contains("gain") && out.contains("Fig. 4") && out.contains("Fig. 6"),
        "{out}"
    );
}

/// The Fig. 7 row (SPH algorithm B on the timing model) on a small lattice, the same code
/// path as the paper's N = 5e5 (docs/ctl.md): its parts, shares and our schedule's bound.
#[test]
fn timing_fig7_row_has_the_papers_parts_and_shares() {
    let o = ctl(&[
        "--json", "bench", "--timing", "progrape", "--fig7-n", "20000",
    ]);
    assert_eq!(o.status.code(), Some(0), "{:?}", text(&o));
    let v = json(&o);
    let f = &v["fig7"];
    let num = |x: &serde_json::Value| x.as_f64().unwrap_or_else(|| panic!("a number: {x}"));
    assert_eq!(f["n"], 20000);
    assert_eq!(f["paper_figures"]["step_s"], 8.0);
    assert_eq!(f["paper_figures"]["n"], 500_000);
    // The paper's schedule: every part charged, the step their sum, no configuration.
    let p = &f["paper"];
    assert_eq!(p["n_group"], 128);
    let s = &p["step"];
    for part in ["write_s", "read_s", "fpga_s", "conversion_s", "host_s"] {
        assert!(num(&s[part]) > 0.0, "{part}: {s}");
    }
    assert_eq!(num(&s["config_s"]), 0.0);
    let sum: f64 = ["write_s", "read_s", "fpga_s", "conversion_s", "host_s"]
        .iter()
        .map(|k| num(&s[k]))
        .sum();
    assert!((sum / num(&s["total_s"]) - 1.0).abs() < 1e-9, "{s}");
    // Shares as the seed's (61 % transfer, 22 % FPGA, 17 % host), loosely at this N.
    let sh: Vec<f64> = p["shares"]
        .as_array()
        .expect("shares")
        .iter()
        .map(num)
        .collect();
    assert!((sh.iter().sum::<f64>() - 1.0).abs() < 1e-9, "{sh:?}");
    assert!(sh[0] > sh[1] && sh[0] > sh[2], "transfer dominates: {sh:?}");
    assert!((0.45..0.75).contains(&sh[0]), "{sh:?}");
    assert!((0.10..0.35).contains(&sh[1]), "{sh:?}");
    assert!((0.10..0.30).contains(&sh[2]), "{sh:?}");
    let w = num(&p["write_share_of_transfer"]);
    assert!(
        (0.5..0.8).contains(&w),
        "writes {w} of the transfer (seed: 63 %)"
    );
    // Our schedule over the sweep: larger groups, more pairs; never under its bound.
    let rows = f["progrape"].as_array().expect("rows");
    assert_eq!(rows.len(), 9);
    let pairs: Vec<f64> = rows.iter().map(|r| num(&r["pairs_per_i"])).collect();
    assert!(pairs.windows(2).all(|w| w[0] < w[1]), "{pairs:?}");
    for r in rows {
        let b = &r["bound"];
        assert!(num(&b["ratio"]) >= 1.0, "{r}");
        let bound = num(&b["bus_s"]).max(num(&b["pipelines_s"]));
        assert!((num(&b["bound_s"]) - bound).abs() < 1e-12, "{r}");
        assert!(num(&b["streaming_bus_s"]) <= num(&b["bus_s"]), "{r}");
        // Ours is faster than the paper's schedule on the same lists.
        assert!(num(&r["gain_board_same_lists"]) > 1.0, "{r}");
        assert_eq!(r["paper_same_lists"]["n_group"], r["n_group"]);
    }
    let rt = f["progrape_runtime_layout"]
        .as_array()
        .expect("runtime rows");
    assert_eq!(rt.len(), 9);
    for (r, o) in rt.iter().zip(rows) {
        assert_eq!(r["n_group"], o["n_group"]);
        assert!(num(&r["bound"]["ratio"]) >= 1.0, "{r}");
        // Configured twice a step.
        assert!(num(&r["step"]["config_s"]) > 0.0, "{r}");
        assert!(
            num(&o["step"]["total_s"]) <= num(&r["step"]["total_s"]),
            "the fastest layout"
        );
    }
    let best = &f["best"];
    assert!(
        ["per_stage", "split", "concurrent"].contains(&best["layout"].as_str().unwrap_or("")),
        "{best}"
    );
    assert!(num(&best["gain_board"]) > 1.0, "{best}");
    assert!(num(&best["gain_step"]) > 1.0, "{best}");
    assert!(
        rows.iter()
            .all(|r| num(&r["step"]["total_s"]) - num(&r["step"]["host_s"])
                >= num(&best["board_s"]) - 1e-12),
        "best is the fastest board time"
    );
    // Both schedules on both PIO paths: the uncached one slower for both; ours the best
    // board time of the sweep on the write-combining bus.
    let sb = f["same_bus"].as_array().expect("same_bus");
    assert_eq!(sb.len(), 2);
    assert_eq!(sb[0]["bus"], "write-combining");
    assert_eq!(sb[1]["bus"], "uncached 64-bit stores");
    for k in ["paper_board_s", "ours_board_s", "runtime_board_s"] {
        assert!(num(&sb[1][k]) > num(&sb[0][k]), "{k}: {sb:?}");
    }
    assert!((num(&sb[0]["ours_board_s"]) - num(&best["board_s"])).abs() < 1e-12);
    let paper_board = num(&p["step"]["total_s"]) - num(&p["step"]["host_s"]);
    assert!((num(&sb[0]["paper_board_s"]) / paper_board - 1.0).abs() < 1e-12);

    let o = ctl(&["bench", "--timing", "paper", "--fig7-n", "20000"]);
    let (out, _) = text(&o);
    assert_eq!(o.status.code(), Some(0));
    assert!(
        out.contains("Fig. 7") && out.contains("model ") && !out.contains("not modelled"),
        "{out}"
    );
    let o = ctl(&["bench", "--timing", "paper", "--fig7-n", "10"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        text(&o).1.contains("give 1000 to 4000000"),
        "{:?}",
        text(&o)
    );
}

/// Progress bars: drawn on stderr when it is a terminal (util-linux `script` gives the
/// command a pseudo-terminal), never with --json or when stderr is not a terminal.
#[test]
fn progress_bars_only_on_a_terminal() {
    let have_script = std::env::var_os("PATH")
        .is_some_and(|p| std::env::split_paths(&p).any(|d| d.join("script").is_file()));
    if !have_script {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "script (util-linux) is needed under CI"
        );
        eprintln!("SKIPPED: script (util-linux) missing: no pseudo-terminal for the bar test");
        return;
    }
    let bin = env!("CARGO_BIN_EXE_progrape-ctl");
    let on_tty = |args: &str| -> String {
        let o = Command::new("script")
            .args(["-qec", &format!("{bin} {args} >/dev/null"), "/dev/null"])
            .env_remove("PROGRAPE_DEVICE")
            .output()
            .expect("script runs");
        assert_eq!(o.status.code(), Some(0), "{:?}", text(&o));
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    let tty = on_tty("bench --timing progrape --fig7-n 20000");
    assert!(
        tty.contains("Fig. 7 group lists [") && tty.contains("10/10"),
        "{tty}"
    );
    let tty = on_tty("--json bench --timing progrape --fig7-n 20000");
    assert!(!tty.contains("group lists"), "{tty}");
    let o = ctl(&["bench", "--timing", "progrape", "--fig7-n", "20000"]);
    assert_eq!(o.status.code(), Some(0));
    assert!(!text(&o).1.contains("group lists"), "{:?}", text(&o));
}
