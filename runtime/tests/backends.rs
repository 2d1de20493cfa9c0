//! The backends behind one API: mock (one and several boards) and the emulator give the
//! same bits; j set once serves many i batches without being sent again; native is the
//! physics (its gravity within the bound of its f32 rounding of float64).

mod common;

use common::{gas, next};
use progrape::backend::{self, BackendOptions};
use progrape::{DeviceSpec, HostArrays, MockOptions, Session, Target};
use progrape_bitstreams::Bitstream;
use progrape_bitstreams::pgb::BuildOptions;

fn gravity_set(seed: u64, ni: usize, nj: usize) -> (HostArrays, HostArrays) {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let xj: Vec<f64> = (0..3 * nj).map(|_| 0.9 * next(&mut s) - 0.45).collect();
    let m: Vec<f64> = (0..nj).map(|_| 0.01 + 0.01 * next(&mut s)).collect();
    let xi: Vec<f64> = (0..3 * ni).map(|_| 0.9 * next(&mut s) - 0.45).collect();
    (
        HostArrays::new(ni).with("x", xi).with("eps2", vec![1e-4]),
        HostArrays::new(nj).with("x", xj).with("m", m),
    )
}

/// A shipped pipeline rebuilt with a j-memory of `depth`, written to a temporary file.
fn small_jmem(name: &str, depth: usize, dir: &tempfile::TempDir) -> String {
    let shipped =
        Bitstream::parse(&progrape::shipped_bytes(name).expect("bytes")).expect("container");
    let prog = shipped.mock().expect("mock payload");
    let ov: Vec<(&str, &str)> = prog
        .overrides
        .iter()
        .map(|(a, b)| (a.as_str(), b.as_str()))
        .collect();
    let bytes = Bitstream::from_pipeline(
        shipped.name(),
        &prog.source,
        &ov,
        &BuildOptions {
            jmem_depth: depth as u32,
            ..BuildOptions::default()
        },
    )
    .expect("small j-memory")
    .to_bytes()
    .expect("bytes");
    let path = dir.path().join(format!("{name}_{depth}.pgb"));
    std::fs::write(&path, bytes).expect("write");
    path.display().to_string()
}

fn opts() -> BackendOptions {
    BackendOptions {
        threads: 2,
        ..BackendOptions::default()
    }
}

fn run(
    spec: &str,
    pipeline: &str,
    params: &[(&str, f64)],
    i: &HostArrays,
    j: &HostArrays,
) -> HostArrays {
    let spec: DeviceSpec = spec.parse().expect("spec");
    let mut b = backend::open(&spec, &opts()).expect("open");
    b.load(pipeline).expect("load");
    b.set_params(params).expect("params");
    b.set_j(j).expect("j");
    b.run_i(i).expect("run")
}

fn assert_bits(what: &str, a: &HostArrays, b: &HostArrays) {
    if let Some(d) = a.first_bit_difference(b) {
        panic!("{what}: {d}");
    }
}

#[test]
fn mock_boards_and_emulator_give_the_same_bits_for_gravity() {
    let dir = tempfile::tempdir().expect("tmp");
    // A j-memory of 70: 250 j-particles take four loads (the last one short).
    let g5 = small_jmem("gravity_g5", 70, &dir);
    let (i, j) = gravity_set(3, 211, 250);
    let params = [("xsize", 2.0), ("mmin", 1e-4)];
    let one = run("mock", &g5, &params, &i, &j);
    assert!(one.values["a"].iter().any(|&a| a != 0.0));
    for spec in ["mock:2", "mock:3", "emulator"] {
        assert_bits(spec, &run(spec, &g5, &params, &i, &j), &one);
    }
    // The shipped design (one j-memory load) on the emulator equals the mock too: fixed
    // point chunks sum like one long run.
    assert_bits(
        "shipped g5, emulator vs mock",
        &run("emulator", "gravity_g5", &params, &i, &j),
        &run("mock", "gravity_g5", &params, &i, &j),
    );
}

#[test]
fn mock_boards_and_emulator_give_the_same_bits_for_sph_float_accumulators() {
    let dir = tempfile::tempdir().expect("tmp");
    let sph = small_jmem("sph_density", 40, &dir);
    let g = gas(5, 150, 30.0);
    let one = run("mock", &sph, &[], &g, &g);
    assert!(one.values["rho"].iter().all(|&r| r > 0.0));
    for spec in ["mock:2", "emulator"] {
        assert_bits(spec, &run(spec, &sph, &[], &g, &g), &one);
    }
}

/// A bound on the native gravity's error (`pgr::native::mixed`: f32 pairs on positions
/// relative to the j-set's bounding-box centre `o`, f32 sums over blocks of at most `nb`
/// j, f64 sums of the blocks), first order in the unit roundoff `u = 2^-24`, for i-particle
/// `xi` with softening `e2`:
///
/// * positions: each coordinate of `xi - o`, `xj - o` and `d = xj - xi` rounded once, so
///   `|δd| <= u (|xi - o| + |xj - o| + |d|)`; the pair force `m d / s^3` (`s^2 = d^2 + e2`)
///   has a Jacobian of norm at most `2 m / s^3`, its potential `m / s` a gradient of norm
///   `m |d| / s^3`;
/// * a pair's arithmetic: `s^2` 4 u (three roundings and e2's), the refined seed `z ~ 2 / s`
///   8.5 u (Newton's step leaves `1.5 ε^2 < 3.4 u` of the seed's `ε < 1.5 2^-12`, three
///   roundings, half of `s^2`'s), so `m z` 10.5 u (the mass rounded too) and `m z^3` 30 u;
/// * the f32 block sums: `nb - 1` roundings, each at most `u` of the sum of magnitudes.
///
/// Returns the bounds of `|δa|` and `|δp|`, times 1.05 for the second-order terms.
fn native_bound(
    xi: [f64; 3],
    e2: f64,
    xj: &[f64],
    m: &[f64],
    o: [f64; 3],
    nb: usize,
) -> (f64, f64) {
    let u = f64::powi(2.0, -24);
    let norm = |v: [f64; 3]| v.iter().map(|c| c * c).sum::<f64>().sqrt();
    let ri = norm(std::array::from_fn(|c| xi[c] - o[c]));
    let (mut pos_a, mut pos_p, mut abs_a, mut abs_p) = (0.0, 0.0, 0.0, 0.0);
    for (x, &mj) in xj.chunks_exact(3).zip(m) {
        let d: [f64; 3] = std::array::from_fn(|c| x[c] - xi[c]);
        let rj = norm(std::array::from_fn(|c| x[c] - o[c]));
        let (dn, s) = (norm(d), (norm(d).powi(2) + e2).sqrt());
        let dd = u * (ri + rj + dn);
        pos_a += 2.0 * mj / s.powi(3) * dd;
        pos_p += mj * dn / s.powi(3) * dd;
        abs_a += mj * dn / s.powi(3);
        abs_p += mj / s;
    }
    let k = (nb - 1) as f64;
    (
        1.05 * (pos_a + (30.0 + k) * u * abs_a),
        1.05 * (pos_p + (10.5 + k) * u * abs_p),
    )
}

#[test]
fn native_is_the_physics_within_its_f32_rounding_bound() {
    let (i, j) = gravity_set(8, 40, 60);
    let params = [("xsize", 2.0), ("mmin", 1e-4)];
    let native = run("native", "gravity_g5", &params, &i, &j);
    let want = progrape::reference::gravity(&i, &j, 1).expect("reference");
    // The native gravity is f32 pairs with f64 sums: within the bound of its rounding
    // (`native_bound`), particle by particle, and not equal to float64. The bound holds
    // whatever the rsqrt seed (x86-64's `rsqrtps`, or an exact one elsewhere); a missing
    // Newton step (errors of 1e-4) or a wrong factor exceeds it.
    let (xi, xj, m) = (&i.values["x"], &j.values["x"], &j.values["m"]);
    let e2 = i.values["eps2"][0];
    // The origin the native kernel's f32 positions are relative to.
    let o = pgr::native::mixed::JSet::new(xj, m)
        .expect("j-set")
        .origin();
    let nb = j.n.min(pgr::native::mixed::JBLOCK);
    let (mut worst_a, mut worst_p) = (0f64, 0f64);
    for q in 0..i.n {
        let x = [xi[3 * q], xi[3 * q + 1], xi[3 * q + 2]];
        let (ba, bp) = native_bound(x, e2, xj, m, o, nb);
        let (ga, wa) = (
            &native.values["a"][3 * q..3 * q + 3],
            &want.values["a"][3 * q..3 * q + 3],
        );
        let ea = ga
            .iter()
            .zip(wa)
            .map(|(g, w)| (g - w).powi(2))
            .sum::<f64>()
            .sqrt();
        let ep = (native.values["p"][q] - want.values["p"][q]).abs();
        assert!(
            ea <= ba && ep <= bp,
            "native gravity of i-particle {q}: a {ga:?} vs float64 {wa:?} (|δa| {ea:.3e}, \
             bound {ba:.3e}); p {} vs {} (|δp| {ep:.3e}, bound {bp:.3e})",
            native.values["p"][q],
            want.values["p"][q]
        );
        worst_a = worst_a.max(ea / ba);
        worst_p = worst_p.max(ep / bp);
    }
    eprintln!("native gravity: largest error / bound: a {worst_a:.3}, p {worst_p:.3}");
    assert_ne!(
        native.values["a"], want.values["a"],
        "native gravity is not float64 pairs"
    );
    // The native backend's j-set serves several i batches, and a batch split over threads
    // equals the batch computed on one thread.
    let mut nb = backend::open(
        &DeviceSpec::Native,
        &BackendOptions {
            threads: 3,
            ..opts()
        },
    )
    .expect("native");
    nb.load("gravity_g5").expect("load");
    nb.set_j(&j).expect("j");
    let three = nb.run_i(&i).expect("i");
    assert_eq!(three, native, "3 threads vs {}", opts().threads);
    assert_eq!(nb.run_i(&i).expect("again"), native, "second batch");
    // `native:fast` (the raw rsqrt, Phantom-GRAPE's accuracy class) stays within 1e-3 of
    // float64 per particle, and differs from the refined kernel.
    let fast = run("native:fast", "gravity_g5", &params, &i, &j);
    for (q, (g, w)) in fast.values["a"]
        .chunks(3)
        .zip(want.values["a"].chunks(3))
        .enumerate()
    {
        let e: f64 = g.iter().zip(w).map(|(x, y)| (x - y).powi(2)).sum();
        let n: f64 = w.iter().map(|y| y * y).sum();
        assert!(
            (e / n).sqrt() < 1e-3,
            "native:fast a of {q}: {g:?} vs {w:?}"
        );
    }
    assert_ne!(fast.values["a"], native.values["a"]);
    // A bad i-particle in the third thread's part is named in the caller's numbering.
    let mut bad = i.clone();
    bad.values.get_mut("x").expect("x")[3 * 37 + 1] = f64::NAN;
    let e = nb.run_i(&bad).expect_err("NaN").to_string();
    assert!(e.contains("i-particle 37 "), "{e}");
    let board = run("emulator", "gravity_g5", &params, &i, &j);
    let (a, b) = (&board.values["a"], &want.values["a"]);
    let rel = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
        / b.iter().map(|v| v.abs()).fold(0.0, f64::max);
    assert!(rel < 2e-2, "pipeline vs float64 {rel}");
    // A pipeline that does not exist is refused.
    let mut n = backend::open(&DeviceSpec::Native, &opts()).expect("native");
    assert!(n.load("no_such_pipeline").is_err());
}

#[test]
fn j_set_once_serves_many_i_batches_without_being_sent_again() {
    let mut s = Session::open(Target::Mock(MockOptions {
        threads: 1,
        ..MockOptions::default()
    }))
    .expect("mock");
    s.load_shipped("gravity_g5").expect("load");
    s.set_params(&[("xsize", 2.0), ("mmin", 1e-4)])
        .expect("params");
    let (i, j) = gravity_set(11, 100, 500);
    let (i2, _) = gravity_set(12, 37, 0);
    let jbytes = (500 * s.geometry().expect("g").jwords() * 4) as u64;
    s.set_j(&j).expect("set j");
    let mock = s.mock().expect("mock").clone();
    let p0 = mock.stats().pio_bytes;
    let a = s.run_i(&i).expect("first batch");
    let p1 = mock.stats().pio_bytes;
    assert!(
        p1 - p0 >= jbytes,
        "the first run loads j: {} bytes",
        p1 - p0
    );
    let b = s.run_i(&i2).expect("second batch");
    let a2 = s.run_i(&i).expect("first batch again");
    let p2 = mock.stats().pio_bytes;
    let per_i = (s.geometry().expect("g").iwords() * 4) as u64;
    assert!(
        p2 - p1 < jbytes,
        "two more batches sent {} bytes: j went again ({jbytes} bytes)",
        p2 - p1
    );
    assert!(p2 - p1 >= 137 * per_i, "the i-particles went");
    assert_bits("same i, same j", &a, &a2);
    // Each batch equals a fresh run with j sent along.
    assert_bits("batch 1", &a, &s.run(&i, &j).expect("run"));
    assert_bits("batch 2", &b, &s.run(&i2, &j).expect("run"));
    // Replacing j changes the results (the board's j-memory and the mock's cache follow).
    let (_, j2) = gravity_set(13, 0, 500);
    s.set_j(&j2).expect("j2");
    let c = s.run_i(&i).expect("new j");
    assert!(c.first_bit_difference(&a).is_some());
    assert_bits("new j", &c, &s.run(&i, &j2).expect("run"));
    // A j-set the conversion refuses leaves the previous one in place.
    let bad = HostArrays::new(1)
        .with("x", vec![f64::NAN, 0.0, 0.0])
        .with("m", vec![0.01]);
    assert!(s.set_j(&bad).is_err());
    assert_bits("after a refused j", &s.run_i(&i).expect("run"), &c);
}
