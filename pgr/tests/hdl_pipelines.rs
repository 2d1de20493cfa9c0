//! Whole pipelines co-simulated with GHDL against the emulator, bit for bit.

mod hdl_common;

use hdl_common::{have_ghdl, run_bench, scratch};
use pgr::hdl;

fn pipeline(name: &str) -> pgr::ir::Pipeline {
    let path = format!(
        "{}/../bitstreams/pgdl/{name}.pgdl",
        env!("CARGO_MANIFEST_DIR")
    );
    pgr::pgdl::parse_file(&path).unwrap_or_else(|e| panic!("{path}: {e}"))
}

fn sweep() -> bool {
    std::env::var("PGR_HDL_SWEEP").is_ok_and(|v| v == "1")
}

fn pipe_cosim(name: &str, runs: usize, nj: usize) {
    if !have_ghdl(name) {
        return;
    }
    let p = pipeline(name);
    let d = hdl::emit_vhdl(&p).expect("emit");
    let dir = scratch(&format!("pipe_{name}"));
    let v = hdl::pipe_vectors(&p, runs, nj, 0x5eed).expect("vectors");
    // The sums must move: count the j-particles that changed some result.
    let moved: usize = v
        .iter()
        .map(|r| r.partial.windows(2).filter(|w| w[0] != w[1]).count())
        .sum();
    assert!(
        moved * 4 >= runs * (nj - 1),
        "{name}: only {moved} of {} j-particles changed a sum",
        runs * (nj - 1)
    );
    let vf = dir.join("vectors.txt");
    std::fs::write(&vf, hdl::pipe_vector_file(&p, &v)).unwrap();
    let tb = hdl::pipe_testbench(&p, runs, nj, &vf.display().to_string());
    let (checks, _) = run_bench(&dir, &d.files, &tb, &format!("tb_{name}_pipe"));
    eprintln!(
        "{name}: pipeline co-simulation, {runs} runs x {nj} j ({moved} changed a sum): {checks} result comparisons"
    );
    assert!(checks > 0);
}

#[test]
fn gravity_lns17_pipe() {
    pipe_cosim("gravity_lns17", 4, 32);
}

#[test]
fn gravity_g5_pipe() {
    pipe_cosim("gravity_g5", 4, 32);
}

fn chip_cosim(name: &str, npipe: u32, nvmp: u32, nj: usize) {
    if !have_ghdl(name) {
        return;
    }
    let p = pipeline(name);
    let d = hdl::emit_vhdl(&p).expect("emit");
    let dir = scratch(&format!("chip_{name}_{npipe}x{nvmp}"));
    let slots = (npipe * nvmp) as usize;
    let vf = dir.join("vectors.txt");
    std::fs::write(
        &vf,
        hdl::chip_vector_file(&p, slots, nj, 0xc41f).expect("vectors"),
    )
    .unwrap();
    let tb = hdl::chip_testbench(&p, npipe, nvmp, slots, nj, &vf.display().to_string());
    let (checks, text) = run_bench(&dir, &d.files, &tb, &format!("tb_{name}_chip"));
    let cycles = text
        .lines()
        .find_map(|l| l.trim().strip_prefix("PGR-TB run_cycles="))
        .and_then(|v| v.parse::<u64>().ok())
        .expect("run_cycles line");
    // A run takes NJ * NVMP clocks of streaming plus the pipeline's latency and the
    // control block's fixed overhead (the j-memory read and the drain margin).
    let stream = nj as u64 * u64::from(nvmp);
    let lat = u64::from(d.latency);
    assert!(
        (stream + lat..=stream + lat + 8).contains(&cycles),
        "{name}: run_cycles {cycles}, expected {stream} + {lat} + a few"
    );
    eprintln!(
        "{name}: chip co-simulation, NPIPE {npipe} x NVMP {nvmp}, {nj} j: {checks} checks, run {cycles} clocks"
    );
}

#[test]
fn gravity_lns17_chip() {
    chip_cosim("gravity_lns17", 2, 2, 24);
}

#[test]
fn gravity_g5_chip() {
    chip_cosim("gravity_g5", 3, 1, 24);
}

#[test]
fn gravity_f32_pipe() {
    pipe_cosim("gravity_f32", 4, 32);
}

#[test]
fn gravity_f32_chip() {
    chip_cosim("gravity_f32", 2, 2, 16);
}

#[test]
fn gravity_g5u_pipe() {
    pipe_cosim("gravity_g5u", 4, 32);
}

#[test]
fn gravity_g5u_chip() {
    chip_cosim("gravity_g5u", 2, 2, 16);
}

#[test]
fn sph_density_pipe() {
    if sweep() {
        pipe_cosim("sph_density", 8, 64);
    } else {
        pipe_cosim("sph_density", 4, 16);
    }
}

#[test]
fn sph_force_pipe() {
    if sweep() {
        pipe_cosim("sph_force", 8, 64);
    } else {
        pipe_cosim("sph_force", 4, 16);
    }
}

#[test]
fn sph_density_chip() {
    chip_cosim("sph_density", 2, 1, if sweep() { 32 } else { 8 });
}

#[test]
fn sph_force_chip() {
    chip_cosim("sph_force", 2, 1, if sweep() { 32 } else { 8 });
}

/// A pipeline using a unit without hardware (here a float conversion) is refused with the
/// node and its line named.
#[test]
fn units_without_hardware_are_refused_with_the_node_named() {
    let src = "/NPIPE 1;\n/NVMP 1;\n/MEM xj <= x[] : float(8, 16);\n/REG sx => a[] : fix(32);\n\
               pg_conv_floattofix(xj, k, 26, 16, 32, 2);\npg_fix_accum(k, sx, 32, 32, 1);\n";
    let p = pgr::pgdl::parse_str("refused.pgdl", src).expect("parses");
    let e = hdl::emit_vhdl(&p).expect_err("refused").to_string();
    assert!(
        e.contains("line 5") && e.contains("pg_conv_floattofix"),
        "{e}"
    );
}

/// `pgr emit vhdl` and `pgr emit testbench` as a user runs them: the files land in the
/// directory and the benches pass in GHDL from there (vector paths relative to it).
#[test]
fn emit_cli_benches_pass() {
    if !have_ghdl("emit_cli") {
        return;
    }
    let dir = scratch("cli_lns17");
    let src = format!(
        "{}/../bitstreams/pgdl/gravity_lns17.pgdl",
        env!("CARGO_MANIFEST_DIR")
    );
    let pgr = env!("CARGO_BIN_EXE_pgr");
    let out = std::process::Command::new(pgr)
        .args(["emit", "testbench", &src, "-o"])
        .arg(&dir)
        .args(["--runs", "2", "--nj", "16", "--npipe", "2", "--nvmp", "3"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut files: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".vhd"))
        .collect();
    files.sort();
    for want in [
        "pg_lib.vhd",
        "gravity_lns17_units.vhd",
        "gravity_lns17_pipe.vhd",
        "gravity_lns17_chip.vhd",
        "tb_gravity_lns17_pipe.vhd",
        "tb_gravity_lns17_chip.vhd",
    ] {
        assert!(files.iter().any(|f| f == want), "{want} missing: {files:?}");
    }
    let order = [
        "pg_lib.vhd",
        "pg_float.vhd",
        "gravity_lns17_units.vhd",
        "gravity_lns17_pipe.vhd",
        "gravity_lns17_chip.vhd",
        "tb_gravity_lns17_pipe.vhd",
        "tb_gravity_lns17_chip.vhd",
    ];
    let ghdl = |args: &[&str]| {
        let o = std::process::Command::new("ghdl")
            .args(args)
            .current_dir(&dir)
            .output()
            .unwrap();
        let text = format!(
            "{}{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(o.status.success(), "ghdl {args:?}: {text}");
        text
    };
    let mut a = vec!["-a", "--std=93"];
    a.extend(order);
    ghdl(&a);
    for tb in ["tb_gravity_lns17_pipe", "tb_gravity_lns17_chip"] {
        ghdl(&["-e", "--std=93", tb]);
        let text = ghdl(&["-r", "--std=93", tb, "--ieee-asserts=disable-at-0"]);
        assert!(
            text.contains("errors=0") && !text.contains("checks=0 "),
            "{tb}: {text}"
        );
    }
    // An SPH pipeline (kernel units, float accumulators) is generated too.
    let sph = format!(
        "{}/../bitstreams/pgdl/sph_density.pgdl",
        env!("CARGO_MANIFEST_DIR")
    );
    let out = std::process::Command::new(pgr)
        .args(["emit", "vhdl", &sph, "-o"])
        .arg(dir.join("sph"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(dir.join("sph").join("sph_density_units.vhd").is_file());
}

/// GHDL's synthesis takes the chip entity (`ghdl --synth`, the first step of the free
/// resource-estimate flow), at one pipeline and one slot and at NPIPE 2 x NVMP 3: GHDL 2.0
/// stopped with an internal assertion on the result port's `mod NVMP` with NVMP = 1.
#[test]
fn chip_entity_synthesises() {
    if !have_ghdl("chip_synth") {
        return;
    }
    let p = pipeline("gravity_g5");
    let d = hdl::emit_vhdl(&p).expect("emit");
    let dir = scratch("chip_synth");
    let mut names = Vec::new();
    for f in &d.files {
        std::fs::write(dir.join(&f.name), &f.text).unwrap();
        names.push(f.name.clone());
    }
    let ghdl = |args: &[&str]| {
        std::process::Command::new("ghdl")
            .args(args)
            .current_dir(&dir)
            .output()
            .unwrap()
    };
    let mut a = vec!["-a", "--std=93"];
    a.extend(names.iter().map(String::as_str));
    let o = ghdl(&a);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for gens in [["-gNPIPE=1", "-gNVMP=1"], ["-gNPIPE=2", "-gNVMP=3"]] {
        let mut args = vec!["--synth", "--std=93", "--out=verilog", "-gJMEM_AW=4"];
        args.extend(gens);
        args.push(&d.chip);
        let o = ghdl(&args);
        let v = String::from_utf8_lossy(&o.stdout);
        assert!(
            o.status.success() && v.contains("module gravity_g5_chip"),
            "{gens:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
}
