//! End to end, SPH: the density stage (`sph_density.pgb`) then the force stage
//! (`sph_force.pgb`) on one mock board, reconfigured between the stages, as a simulation
//! step does: the force stage's inputs (pressure term, sound speed, density and the
//! viscosity switch) are derived on the host from the density stage's results as read
//! back from the board. Every stage is compared bit for bit with calling the emulator
//! directly on the same host data.

mod e2e_common;

use e2e_common::*;
use pgr::emu::HostArrays;

const N: usize = 256;
const GAMMA: f64 = 5.0 / 3.0;

/// Particles uniform in the unit cube with ~30 neighbours within 2h, random velocities,
/// equal masses, internal energies near 1.
struct Gas {
    x: Vec<f64>,
    v: Vec<f64>,
    m: Vec<f64>,
    h: Vec<f64>,
    u: Vec<f64>,
}

fn gas(seed: u64) -> Gas {
    let mut rng = Rng::new(seed);
    Gas {
        x: (0..3 * N).map(|_| rng.next_f64()).collect(),
        v: (0..3 * N).map(|_| rng.range(-1.0, 1.0)).collect(),
        m: vec![1.0 / N as f64; N],
        h: (0..N).map(|_| rng.range(0.14, 0.17)).collect(),
        u: (0..N).map(|_| rng.range(0.9, 1.1)).collect(),
    }
}

/// What stage 2 needs per particle, from stage 1's results (see `sph_force.pgdl`): `c`
/// and `f` as the pipeline takes them.
struct Derived {
    rho: Vec<f64>,
    pr: Vec<f64>,
    c: Vec<f64>,
    f: Vec<f64>,
}

fn derive(u: &[f64], h: &[f64], d: &HostArrays) -> Derived {
    let (rho, divv) = (&d.values["rho"], &d.values["divv"]);
    let (rx, ry, rz) = (&d.values["rotx"], &d.values["roty"], &d.values["rotz"]);
    let mut out = Derived {
        rho: rho.clone(),
        pr: Vec::new(),
        c: Vec::new(),
        f: Vec::new(),
    };
    for k in 0..d.n {
        // The host step every SPH caller uses (pgr::sph; f = 0 for cold static gas).
        let s = pgr::sph::force_inputs(GAMMA, rho[k], divv[k], [rx[k], ry[k], rz[k]], u[k], h[k]);
        // The pipeline's c and f carry alpha and beta (the default 1 and 2).
        let (c, f) = pgr::sph::Viscosity::default().pipeline(s.c, s.f);
        out.pr.push(s.pr);
        out.c.push(c);
        out.f.push(f);
    }
    out
}

#[test]
fn density_then_force_bit_for_bit() {
    let g = gas(3);
    let mut rig = Rig::shipped("sph_density");
    assert_eq!(
        rig.geometry().slots(),
        2,
        "two pipelines per chip: batches of 8"
    );

    // Stage 1 over all particles, j in three chunks.
    let j1 = HostArrays::new(N)
        .with("x", g.x.clone())
        .with("v", g.v.clone())
        .with("m", g.m.clone())
        .with("h", g.h.clone());
    let i1 = HostArrays::new(N)
        .with("x", g.x.clone())
        .with("v", g.v.clone())
        .with("h", g.h.clone());
    let board1 = run_on_board(&mut rig, &i1, &j1, 100).expect("density on the board");
    let direct1 = run_direct(rig.codec(), &i1, &j1, 100);
    assert_same("sph_density", &board1, &direct1);
    let dens = sum_chunks(rig.codec(), &board1);

    // The density is a density: mass 1 in the unit cube (less near the faces), every
    // particle sees itself and its neighbours.
    let rho = &dens.values["rho"];
    let mean_rho = rho.iter().sum::<f64>() / N as f64;
    assert!(rho.iter().all(|&r| r > 0.0), "a density not positive");
    assert!((0.5..1.5).contains(&mean_rho), "mean density {mean_rho}");
    let mut nnb = dens.values["nnb"].clone();
    nnb.sort_by(f64::total_cmp);
    assert!(
        (10.0..80.0).contains(&nnb[N / 2]),
        "median neighbours {}",
        nnb[N / 2]
    );

    // Stage 2 on the same board, its inputs derived from the board's stage-1 results.
    rig.reload(shipped("sph_force"))
        .expect("reconfigure for the force stage");
    let d = derive(&g.u, &g.h, &dens);
    let j2 = HostArrays::new(N)
        .with("x", g.x.clone())
        .with("v", g.v.clone())
        .with("m", g.m.clone())
        .with("h", g.h.clone())
        .with("rho", d.rho.clone())
        .with("pr", d.pr.clone())
        .with("c", d.c.clone())
        .with("f", d.f.clone());
    let i2 = HostArrays::new(N)
        .with("x", g.x.clone())
        .with("v", g.v.clone())
        .with("h", g.h.clone())
        .with("rho", d.rho)
        .with("pr", d.pr)
        .with("c", d.c)
        .with("f", d.f);
    let board2 = run_on_board(&mut rig, &i2, &j2, N).expect("force on the board");
    let direct2 = run_direct(rig.codec(), &i2, &j2, N);
    assert_same("sph_force", &board2, &direct2);

    // The forces are pairwise antisymmetric: the total momentum change vanishes up to
    // the 16-bit mantissa's rounding.
    let a = &board2.host[0].values["a"];
    let (mut total, mut scale) = ([0.0f64; 3], 0.0f64);
    for k in 0..N {
        for c in 0..3 {
            total[c] += g.m[k] * a[3 * k + c];
            scale += g.m[k] * a[3 * k + c].abs();
        }
    }
    let net = total.iter().map(|t| t * t).sum::<f64>().sqrt();
    eprintln!(
        "mean density {mean_rho:.3}, median neighbours {}, net force {:.2e} of the total",
        nnb[N / 2],
        net / scale
    );
    assert!(
        scale > 0.0 && net < 1e-4 * scale,
        "net force {net:e} of {scale:e}"
    );
    let stats = rig.mock.stats();
    assert_eq!(
        stats.runs,
        (N.div_ceil(8) * 4) as u64,
        "32 batches x (3 + 1) chunks"
    );
}

/// The seed's SPH algorithm B: chips 0 and 1 run the density stage while chips 2 and 3
/// run the force stage, two designs on one board at once. Each pair gets its own
/// j-memory (chip masks 0x3 and 0xC); a run with both pairs active returns one DMA block
/// whose chips have different result sizes; everything equals the direct emulator.
#[test]
fn both_stages_on_one_board_at_once() {
    use pgr::ir::Role;
    use progrape_driver::board::{Board, BoardOptions, ChipLoad};
    use progrape_mock::pgr_engine::HostCodec;
    use progrape_mock::{MockConfig, config_image};

    const M: usize = 64;
    let g = gas(8);
    let take = |v: &Vec<f64>, per: usize| v[..M * per].to_vec();
    let (x, v, m, h) = (take(&g.x, 3), take(&g.v, 3), take(&g.m, 1), take(&g.h, 1));
    let stage = |name: &str| {
        let bytes = shipped(name);
        let bs = progrape_bitstreams::Bitstream::parse(&bytes).expect("container");
        let p = bs.mock_pipeline().expect("mock").expect("builds");
        let codec = HostCodec::new(&p).expect("codec");
        (config_image(&bytes).expect("image"), design_of(&bs), codec)
    };
    let (img1, des1, codec1) = stage("sph_density");
    let (img2, des2, codec2) = stage("sph_force");
    let mock = mock_board(MockConfig::default());
    let mut board = Board::open(Box::new(mock.clone()), BoardOptions::default()).expect("open");
    let load = |chip, payload, expected| ChipLoad {
        chip,
        payload,
        expected,
    };
    board
        .configure(&[
            load(0, &img1[..], des1),
            load(1, &img1[..], des1),
            load(2, &img2[..], des2),
            load(3, &img2[..], des2),
        ])
        .expect("two designs");
    assert_eq!(board.designs()[1], Some(des1));
    assert_eq!(board.designs()[2], Some(des2));

    // Stage 1 alone on chips 0 and 1 (chips 2 and 3 idle): 4 i per run.
    let j1 = HostArrays::new(M)
        .with("x", x.clone())
        .with("v", v.clone())
        .with("m", m.clone())
        .with("h", h.clone());
    let i1 = HostArrays::new(M)
        .with("x", x.clone())
        .with("v", v.clone())
        .with("h", h.clone());
    let (iw1, jw1) = (
        codec1.encode(Role::I, &i1).expect("i"),
        codec1.encode(Role::J, &j1).expect("j"),
    );
    board.write_j(0x3, &jw1).expect("j to chips 0, 1");
    board.set_nj(0x3, M).expect("nj");
    let (s, w1, f1) = (
        des1.geometry.slots(),
        des1.geometry.iwords(),
        des1.geometry.fwords(),
    );
    let mut out = vec![0u64; 4 * 256 * 8];
    let mut dens_words = Vec::new();
    for b in (0..M).step_by(2 * s) {
        for c in 0..2 {
            let lo = b + c * s;
            board
                .write_i(c, 0, &iw1[lo * w1..(lo + s) * w1])
                .expect("i");
            board.set_ni(c, s).expect("ni");
        }
        board.run().expect("run");
        let n = board.read_results(&mut out).expect("results");
        dens_words.extend_from_slice(&out[..n]);
    }
    let direct1 = codec1
        .emulator()
        .run(&i1, &j1, codec1.params(), DIRECT_EVAL)
        .expect("direct density");
    assert_eq!(
        codec1.result_words(&dens_words, M).expect("unpack"),
        direct1.words
    );
    let dens = codec1.decode(&dens_words, M).expect("decode");

    // Stage 2's j-memory on chips 2 and 3, then runs with both pairs active: chips 0, 1
    // repeat density batches, chips 2, 3 compute forces.
    let d = derive(&g.u[..M], &h, &dens);
    let i2 = HostArrays::new(M)
        .with("x", x.clone())
        .with("v", v.clone())
        .with("h", h.clone())
        .with("rho", d.rho.clone())
        .with("pr", d.pr.clone())
        .with("c", d.c.clone())
        .with("f", d.f.clone());
    let j2 = i2.clone().with("m", m.clone());
    let (iw2, jw2) = (
        codec2.encode(Role::I, &i2).expect("i"),
        codec2.encode(Role::J, &j2).expect("j"),
    );
    board.write_j(0xC, &jw2).expect("j to chips 2, 3");
    board.set_nj(0xC, M).expect("nj");
    let (w2, f2) = (des2.geometry.iwords(), des2.geometry.fwords());
    let (mut again1, mut force_words) = (Vec::new(), Vec::new());
    for b in (0..M).step_by(2 * s) {
        for c in 0..4 {
            let lo = b + (c % 2) * s;
            let words = if c < 2 {
                &iw1[lo * w1..(lo + s) * w1]
            } else {
                &iw2[lo * w2..(lo + s) * w2]
            };
            board.write_i(c, 0, words).expect("i");
            board.set_ni(c, s).expect("ni");
        }
        board.run().expect("run both stages");
        let n = board.read_results(&mut out).expect("results");
        assert_eq!(
            n,
            2 * s * f1 + 2 * s * f2,
            "one block, chips of different sizes"
        );
        again1.extend_from_slice(&out[..2 * s * f1]);
        force_words.extend_from_slice(&out[2 * s * f1..n]);
    }
    assert_eq!(again1, dens_words, "the density pair repeats itself");
    let direct2 = codec2
        .emulator()
        .run(&i2, &j2, codec2.params(), DIRECT_EVAL)
        .expect("direct force");
    assert_eq!(
        codec2.result_words(&force_words, M).expect("unpack"),
        direct2.words
    );
    assert_host_bits(
        "algorithm B force",
        &codec2.decode(&force_words, M).expect("decode"),
        &direct2.host,
    );
}
