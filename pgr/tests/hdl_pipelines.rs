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

fn pipe_cosim(name: &str, runs: usize, nj: usize) {
    if !have_ghdl(name) {
        return;
    }
    let p = pipeline(name);
    let d = hdl::emit_vhdl(&p).expect("emit");
    let dir = scratch(&format!("pipe_{name}"));
    let v = hdl::pipe_vectors(&p, runs, nj, 0x5eed).expect("vectors");
    let vf = dir.join("vectors.txt");
    std::fs::write(&vf, hdl::pipe_vector_file(&p, &v)).unwrap();
    let tb = hdl::pipe_testbench(&p, runs, nj, &vf.display().to_string());
    let (checks, _) = run_bench(&dir, &d.files, &tb, &format!("tb_{name}_pipe"));
    eprintln!("{name}: pipeline co-simulation, {runs} runs x {nj} j: {checks} result comparisons");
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
fn float_pipelines_are_refused_with_the_node_named() {
    for name in ["gravity_f32", "sph_density", "sph_force"] {
        let p = pipeline(name);
        let e = hdl::emit_vhdl(&p).expect_err(name).to_string();
        assert!(e.contains("line ") && e.contains("pg_float"), "{name}: {e}");
    }
}
