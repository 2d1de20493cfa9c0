//! The shipped PGDL pipelines parse, pass the checks, and have the interfaces,
//! latencies and operation counts recorded here.

use std::path::PathBuf;

use pgr::format::{Fix, Format, Log};
use pgr::ir::{Interface, NodeKind, Pipeline, Role};

fn load(name: &str) -> Pipeline {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../bitstreams/pgdl")
        .join(name);
    match pgr::pgdl::parse_file(&path) {
        Ok(p) => p,
        Err(e) => panic!("{}", e.render()),
    }
}

fn names(iface: &Interface, role: Role) -> Vec<(String, u32, String)> {
    iface
        .vars_of(role)
        .map(|v| (v.name.clone(), v.len, v.format.to_string()))
        .collect()
}

fn s(name: &str, len: u32, f: &str) -> (String, u32, String) {
    (name.to_string(), len, f.to_string())
}

/// The delay the balancing inserts on the edge from variable `from` into `to`.
fn edge_delay(p: &Pipeline, from: &str, to: &str) -> u32 {
    let t = p.timing();
    let e = t
        .edges
        .iter()
        .find(|e| p.nodes[e.from].name() == from && p.nodes[e.to].name() == to)
        .unwrap_or_else(|| panic!("no edge {from} -> {to}"));
    e.delay
}

#[test]
fn gravity_g5_matches_pgr_grav1_demo() {
    let p = load("gravity_g5.pgdl");
    let iface = &p.interface;
    assert_eq!((iface.npipe, iface.nvmp), (16, 1));
    assert_eq!(
        names(iface, Role::I),
        vec![s("xi", 3, "fix(32)"), s("ieps2", 1, "log(17, 8)")]
    );
    assert_eq!(
        names(iface, Role::J),
        vec![s("xj", 3, "fix(32)"), s("mj", 1, "log(17, 8)")]
    );
    assert_eq!(
        names(iface, Role::Result),
        vec![s("sx", 3, "fix(64)"), s("sp", 1, "fix(64)")]
    );
    // PGR's generated list.Gravsample.pgpp: pg_rundelay(41), pg_pdelay(ieps2, 7),
    // pg_pdelay(mj, 27), pg_pdelay(dx_k, 22), and the accumulators start at 37.
    let t = p.timing();
    assert_eq!(t.latency, 41);
    assert_eq!(edge_delay(&p, "ieps2", "z2e2"), 7);
    assert_eq!(edge_delay(&p, "mj", "mf"), 27);
    for k in 0..3 {
        assert_eq!(edge_delay(&p, &format!("dx[{k}]"), &format!("fx[{k}]")), 22);
        let acc = p.var_nodes("sx")[k];
        assert_eq!(t.start[acc], 37);
    }
    // The potential branch reads mj at clock 25 from the same delay line (taps shared).
    assert_eq!(edge_delay(&p, "mj", "mp"), 25);
    assert_eq!(t.register_bits, 17 * (7 + 27 + 3 * 22));
    assert_eq!(t.register_bits_unshared, 17 * (7 + 27 + 25 + 3 * 22));
    // 36 for the force (the paper quotes the conventional 38) and 11 for the potential.
    assert_eq!(p.op_count().total, 47);
    // Host scales evaluate to the demo's numbers at its xsize = 2, mmin = 1e-2.
    let params = iface.param_values();
    let xscale = 2f64.powi(32) / 2.0;
    let mscale = 2f64.powf(95.38) / 1.0e-2;
    let fscale = -xscale * xscale * 2f64.powi(31) / mscale;
    assert_eq!(
        iface.var("xj").unwrap().scale.eval(&params).unwrap(),
        xscale
    );
    assert_eq!(
        iface.var("mj").unwrap().scale.eval(&params).unwrap(),
        mscale
    );
    assert_eq!(
        iface.var("ieps2").unwrap().scale.eval(&params).unwrap(),
        xscale * xscale
    );
    assert_eq!(
        iface.var("sx").unwrap().scale.eval(&params).unwrap(),
        fscale
    );
    // Packing: 3 x 32 + 17 bits of j data.
    assert_eq!(iface.packing(Role::J, 32).words, 4);
    assert_eq!(iface.packing(Role::Result, 64).words, 4);
    assert_eq!(Interface::from_text(&iface.to_text()).unwrap(), *iface);
    let info = p.info();
    assert!(info.contains("latency: 41 clocks"), "{info}");
}

#[test]
fn nodes_are_in_topological_order_with_formats() {
    let p = load("gravity_g5.pgdl");
    for (i, n) in p.nodes.iter().enumerate() {
        assert!(
            n.inputs.iter().all(|&j| j < i),
            "{} reads a later node",
            n.name()
        );
    }
    assert_eq!(p.topo_order(), (0..p.nodes.len()).collect::<Vec<_>>());
    let dx = p.var_nodes("dx");
    assert_eq!(dx.len(), 3);
    assert_eq!(p.nodes[dx[1]].format, Format::Log(Log::new(17, 8).unwrap()));
    let ffx = p.var_nodes("ffx");
    assert_eq!(p.nodes[ffx[2]].format, Format::Fix(Fix::new(57).unwrap()));
    assert!(matches!(
        p.nodes[p.var_nodes("ieps2")[0]].kind,
        NodeKind::Input { role: Role::I }
    ));
}

#[test]
fn gravity_lns17_matches_pglib() {
    let p = load("gravity_lns17.pgdl");
    let iface = &p.interface;
    assert_eq!(
        names(iface, Role::I),
        vec![s("xi", 3, "fix(32)"), s("ieps2", 1, "log(17, 8)")]
    );
    assert_eq!(
        names(iface, Role::J),
        vec![s("xj", 3, "fix(32)"), s("mj", 1, "log(17, 8)")]
    );
    assert_eq!(names(iface, Role::Result), vec![s("sx", 3, "fix(64)")]);
    assert!(iface.var("xi").unwrap().unsigned && !iface.var("ieps2").unwrap().unsigned);
    // pglib.c: pg_pdelay_17_np8(ieps2), pg_pdelay_17_np17(mj), pg_pdelay_17_np10(dx).
    assert_eq!(edge_delay(&p, "ieps2", "z2e2"), 8);
    assert_eq!(edge_delay(&p, "mj", "mf"), 17);
    assert_eq!(edge_delay(&p, "dx[0]", "fx[0]"), 10);
    assert_eq!(edge_delay(&p, "fofs", "fxo[0]"), 0, "a constant is a wire");
    let fofs = &p.nodes[p.var_nodes("fofs")[0]];
    assert_eq!(
        fofs.kind,
        NodeKind::Const {
            value: pgr::ir::ConstValue::Bits(0x9700)
        }
    );
    // SDIV by 2^23 is a scaling: 3 sub, 3 squares, 3 adds, sqrt 10, mul 1, div 10,
    // 3 mul, 3 accumulations.
    assert_eq!(p.op_count().total, 36);
    let params = iface.param_values();
    let xi = iface.var("xi").unwrap();
    // (x + 3.0) * 2^32 / 6.0 as in pglib.c
    assert_eq!(xi.scale_at(&params), Ok((2f64.powi(32) / 6.0, 3.0)));
    // the host's set_range(-1, 1) changes the parameters, not the pipeline
    let mut p2 = params.clone();
    p2.insert("xmin".into(), -1.0);
    p2.insert("xmax".into(), 1.0);
    assert_eq!(xi.scale_at(&p2), Ok((2f64.powi(31), 1.0)));
    p2.insert("xmax".into(), -1.0);
    assert!(
        xi.scale_at(&p2).is_err(),
        "a zero range gives an infinite scale"
    );
    let xscale = 2f64.powi(32) / 6.0;
    let fscale = -xscale * xscale * 2f64.powi(23) / (2f64.powf(95.38) / 1.0);
    assert_eq!(
        iface.var("sx").unwrap().scale.eval(&params).unwrap(),
        fscale
    );
    let back = Interface::from_text(&iface.to_text()).unwrap();
    assert_eq!(back, *iface);
    assert!(iface.to_text().contains("\tufix(32)\t"));
}

#[test]
fn gravity_f32_is_float_8_23() {
    let p = load("gravity_f32.pgdl");
    let iface = &p.interface;
    let f = "float(8, 23)";
    assert_eq!(names(iface, Role::I), vec![s("xi", 3, f), s("e2", 1, f)]);
    assert_eq!(names(iface, Role::J), vec![s("xj", 3, f), s("mj", 1, f)]);
    assert_eq!(names(iface, Role::Result), vec![s("sx", 3, "fix(64)")]);
    // 3 sub, 3 squares, 3 adds, sqrt 10, mul 1, reciprocal 10, mul 1, 3 mul, 3 accum
    assert_eq!(p.op_count().total, 37);
    let t = p.timing();
    // sub 4, mult 2, add 4 + 4, sqrt 3, mult 2, recipro 2, mult 2, expadd 1, mult 2, acc 4
    assert_eq!(t.latency, 30);
    // 33-bit elements: one per 64-bit word, two 32-bit words each
    assert_eq!(iface.packing(Role::J, 64).words, 4);
    assert_eq!(iface.packing(Role::J, 32).words, 8);
    let sx = iface
        .var("sx")
        .unwrap()
        .scale
        .eval(&iface.param_values())
        .unwrap();
    assert_eq!(sx, -(2f64.powi(-39)));
}

fn path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../bitstreams/pgdl")
        .join(name)
}

#[test]
fn sph_density_interface_and_counts() {
    let p = load("sph_density.pgdl");
    let iface = &p.interface;
    let f = "float(8, 16)";
    assert_eq!(iface.npipe, 2);
    assert_eq!(
        names(iface, Role::I),
        vec![s("xi", 3, f), s("vi", 3, f), s("hi", 1, f)]
    );
    assert_eq!(
        names(iface, Role::J),
        vec![s("xj", 3, f), s("vj", 3, f), s("mj", 1, f), s("hj", 1, f)]
    );
    let results: Vec<String> = iface
        .vars_of(Role::Result)
        .map(|v| v.name.clone())
        .collect();
    assert_eq!(results, ["srho", "sdivv", "srotx", "sroty", "srotz", "snb"]);
    let params = iface.param_values();
    assert_eq!(
        iface.var("srho").unwrap().scale.eval(&params).unwrap(),
        std::f64::consts::FRAC_1_PI
    );
    assert_eq!(
        iface.var("sdivv").unwrap().scale.eval(&params).unwrap(),
        -std::f64::consts::FRAC_1_PI
    );
    // 6 sub, r^2 5, h_ij 1, 1/h 10, h^-2 1, h^-3 1, m h^-3 1, q^2 1, h^-2 F 1, m h^-3 W 1,
    // m h^-3 F 1, v.r 5, div term 1, curl 9 + 3, six accumulations: 53, and the kernel units
    // w 17 and w'/q 25 (prim::float::kernel)
    assert_eq!(p.op_count().total, 53 + 17 + 25);
    assert_eq!(p.timing().latency, 42);
    // h is `pfloat`: refused at conversion unless > 0, and so in the text form.
    assert!(iface.var("hi").unwrap().unsigned && iface.var("hj").unwrap().unsigned);
    assert!(!iface.var("mj").unwrap().unsigned);
    let text = iface.to_text();
    assert_eq!(text.matches("\tpfloat(8, 16)\t").count(), 2, "{text}");
    assert_eq!(&pgr::ir::Interface::from_text(&text).unwrap(), iface);
    // the mantissa is a macro: a sweep sets it from outside
    let p23 = pgr::pgdl::parse_file_with(path("sph_density.pgdl"), &[("NMAN", "23")]).unwrap();
    assert!(
        p23.interface
            .vars
            .iter()
            .all(|v| v.format.to_string() == "float(8, 23)")
    );
    assert_eq!(p23.op_count().total, 95);
    let p8 = pgr::pgdl::parse_file_with(path("sph_density.pgdl"), &[("NMAN", "8")]).unwrap();
    assert_eq!(p8.interface.var("xj").unwrap().format.width(), 18);
    let p52 = pgr::pgdl::parse_file_with(path("sph_density.pgdl"), &[("NMAN", "52")]).unwrap();
    assert_eq!(p52.interface.var("xj").unwrap().format.width(), 62);
}

#[test]
fn sph_force_interface_and_counts() {
    let p = load("sph_force.pgdl");
    let iface = &p.interface;
    let f = "float(8, 16)";
    let i: Vec<String> = iface.vars_of(Role::I).map(|v| v.name.clone()).collect();
    assert_eq!(i, ["xi", "vi", "hi", "rhoi", "pri", "ci", "fi"]);
    let j: Vec<String> = iface.vars_of(Role::J).map(|v| v.name.clone()).collect();
    assert_eq!(j, ["xj", "vj", "mj", "hj", "rhoj", "prj", "cj", "fj"]);
    assert_eq!(
        names(iface, Role::Result),
        vec![s("sacc", 3, f), s("sdudt", 1, f)]
    );
    // 6 sub, r^2 5, v.r 5, h_ij 1, 1/h 10, h powers 3, q^2 1, F 1, m F 1,
    // mu 1 + 1 + 1 + 1 + 10, means 3, Pi 1 + 1 + 1 + 1 + 10 (alpha and beta are in the
    // host's c and f: the products by the constants 1 and 2 of the pipeline before, which
    // counted as scalings, are gone), accel 2 + 1 + 3 + 3, du/dt 1 + 1 + 1 + 1: 77, and
    // the kernel unit w'/q 25
    assert_eq!(p.op_count().total, 77 + 25);
    // Two multiplier stages (NMUL 2) shorter than with the constant products: 50 before.
    assert_eq!(p.timing().latency, 48);
    assert!(
        p.nodes
            .iter()
            .all(|n| !["alpha", "beta", "acmu", "bmu2"].contains(&n.var.as_str())),
        "no constants or constant products of the viscosity"
    );
    assert_eq!(Interface::from_text(&iface.to_text()).unwrap(), *iface);
}
