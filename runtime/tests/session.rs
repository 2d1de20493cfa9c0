//! The session on the mock device: chunking edge cases, empty runs, refusals, target
//! selection. Every board result is compared with the emulator called directly.

use progrape::{
    ChunkResults, Error, Evaluator, HostArrays, MockOptions, OpenOptions, Session, Target,
    accumulate, run_direct,
};
use progrape_bitstreams::Bitstream;
use progrape_bitstreams::pgb::BuildOptions;

const DIRECT: Evaluator = Evaluator::Fast {
    threads: 0,
    block: 0,
};

fn mock() -> Target {
    Target::Mock(MockOptions {
        threads: 1,
        ..MockOptions::default()
    })
}

fn session(name: &str) -> Session {
    let mut s = Session::open(mock()).expect("the mock opens");
    s.load_shipped(name).expect("shipped pipeline");
    s
}

/// Uniform positions in a cube of half-width 0.45, masses near 0.01 (xorshift).
fn gravity_set(seed: u64, ni: usize, nj: usize) -> (HostArrays, HostArrays) {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut next = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    let xj: Vec<f64> = (0..3 * nj).map(|_| 0.9 * next() - 0.45).collect();
    let m: Vec<f64> = (0..nj).map(|_| 0.01 + 0.01 * next()).collect();
    let xi: Vec<f64> = (0..3 * ni).map(|_| 0.9 * next() - 0.45).collect();
    (
        HostArrays::new(ni).with("x", xi).with("eps2", vec![1e-4]),
        HostArrays::new(nj).with("x", xj).with("m", m),
    )
}

fn assert_bits(what: &str, a: &HostArrays, b: &HostArrays) {
    if let Some(d) = a.first_bit_difference(b) {
        panic!("{what}: {d}");
    }
}

/// gravity_g5 rebuilt with a j-memory of 100.
fn small_jmem_g5() -> Vec<u8> {
    let shipped = Bitstream::parse(&progrape::shipped_bytes("gravity_g5").expect("bytes"))
        .expect("container");
    let prog = shipped.mock().expect("mock payload");
    let ov: Vec<(&str, &str)> = prog
        .overrides
        .iter()
        .map(|(a, b)| (a.as_str(), b.as_str()))
        .collect();
    Bitstream::from_pipeline(
        shipped.name(),
        &prog.source,
        &ov,
        &BuildOptions {
            jmem_depth: 100,
            ..BuildOptions::default()
        },
    )
    .expect("small j-memory")
    .to_bytes()
    .expect("bytes")
}

#[test]
fn j_not_a_multiple_of_the_j_memory_sums_like_one_long_run() {
    let mut s = Session::open(mock()).expect("open");
    s.load_bytes(small_jmem_g5(), "g5 small").expect("load");
    s.set_params(&[("mmin", 1e-5)]).expect("mmin");
    assert_eq!(s.geometry().expect("geometry").jmem_depth(), 100);
    // 70 i (one batch of 64 and one of 6), 250 j: chunks of 100, 100, 50.
    let (i, j) = gravity_set(3, 70, 250);
    let before = s.mock().expect("mock").stats();
    let total = s.run(&i, &j).expect("run");
    let after = s.mock().expect("mock").stats();
    assert_eq!(after.runs - before.runs, 3 * 2, "3 j loads x 2 i batches");
    // The fixed-point accumulators summed modulo 2^64 on the host are the accumulators of
    // a j-memory holding all 250: the emulator over all j in one call.
    let codec = s.codec().expect("codec");
    let one = codec
        .emulator()
        .run(&i, &j, codec.params(), DIRECT)
        .expect("direct run");
    assert_bits("g5 chunked vs one run", &total, &one.host);
    // And the per-chunk words equal the direct per-chunk runs.
    let board = s.run_chunks(&i, &j, 100).expect("chunks");
    let direct = run_direct(s.codec().expect("codec"), &i, &j, 100, DIRECT).expect("direct");
    assert_eq!(board.words.len(), 3);
    assert_eq!(board, direct);
}

#[test]
fn i_not_a_multiple_of_chips_times_slots() {
    // gravity_f32: 6 slots per chip, batches of 24; 61 i = 2 full batches and 13.
    let mut s = session("gravity_f32");
    let (i, j) = gravity_set(5, 61, 90);
    let b = s.run_chunks(&i, &j, 40).expect("board");
    let d = run_direct(s.codec().expect("codec"), &i, &j, 40, DIRECT).expect("direct");
    assert_eq!(b, d);
    assert_eq!(s.mock().expect("mock").stats().runs, 3 * 3);
    let total = s.run(&i, &j).expect("run");
    assert_eq!(total.values["a"].len(), 3 * 61);
}

#[test]
fn float_accumulators_are_summed_in_f64_over_chunks() {
    let mut s = session("sph_density");
    let n = 40;
    let mut k = 0u32;
    let mut next = || {
        k = k.wrapping_mul(1_103_515_245).wrapping_add(12345);
        f64::from(k >> 8) / f64::from(1u32 << 24)
    };
    let x: Vec<f64> = (0..3 * n).map(|_| next()).collect();
    let v: Vec<f64> = (0..3 * n).map(|_| next() - 0.5).collect();
    let h: Vec<f64> = (0..n).map(|_| 0.3 + 0.1 * next()).collect();
    let j = HostArrays::new(n)
        .with("x", x.clone())
        .with("v", v.clone())
        .with("m", vec![1.0 / n as f64; n])
        .with("h", h.clone());
    let i = HostArrays::new(n).with("x", x).with("v", v).with("h", h);
    let b = s.run_chunks(&i, &j, 15).expect("board");
    let d = run_direct(s.codec().expect("codec"), &i, &j, 15, DIRECT).expect("direct");
    assert_eq!(b, d);
    let codec = s.codec().expect("codec");
    let total = accumulate(codec, n, &b).expect("sum");
    for p in 0..n {
        let by_hand: f64 = b.host.iter().map(|h| h.values["rho"][p]).sum();
        assert_eq!(total.values["rho"][p].to_bits(), by_hand.to_bits());
    }
    assert!(
        total.values["nnb"].iter().all(|&c| c >= 1.0),
        "itself at least"
    );
}

#[test]
fn no_particles() {
    let mut s = session("gravity_g5");
    let (i, j) = gravity_set(1, 10, 10);
    let empty_i = HostArrays::new(0)
        .with("x", Vec::new())
        .with("eps2", vec![1e-4]);
    let r = s.run(&empty_i, &j).expect("no i");
    assert_eq!(r.n, 0);
    assert!(r.values["a"].is_empty());
    let empty_j = HostArrays::new(0)
        .with("x", Vec::new())
        .with("m", Vec::new());
    let r = s.run(&i, &empty_j).expect("no j");
    assert_eq!(r.values["a"], vec![0.0; 30], "no j: the accumulators' zero");
    assert_eq!(r.values["p"], vec![0.0; 10]);
    assert_eq!(s.mock().expect("mock").stats().runs, 0, "nothing ran");
}

#[test]
fn refusals() {
    let mut s = Session::open_with(
        mock(),
        &OpenOptions {
            max_particles: 50,
            ..OpenOptions::default()
        },
    )
    .expect("open");
    let (i, j) = gravity_set(2, 20, 60);
    assert!(matches!(s.run(&i, &j), Err(Error::NotLoaded)));
    assert!(matches!(
        s.set_params(&[("mmin", 1.0)]),
        Err(Error::NotLoaded)
    ));
    match s.load("gravity_g6") {
        Err(e @ Error::UnknownPipeline { .. }) => {
            let m = e.to_string();
            assert!(m.contains("gravity_g6") && m.contains("gravity_g5"), "{m}");
        }
        other => panic!("{other:?}"),
    }
    s.load("gravity_g5").expect("load by name");
    match s.run(&i, &j) {
        Err(Error::TooManyParticles {
            what: "j-particles",
            count: 60,
            max: 50,
            ..
        }) => {}
        other => panic!("60 j over a limit of 50: {other:?}"),
    }
    let (i, j) = gravity_set(2, 20, 30);
    let depth = s.geometry().expect("g").jmem_depth();
    assert!(matches!(
        s.run_chunks(&i, &j, depth + 1),
        Err(Error::TooManyParticles { .. })
    ));
    assert!(matches!(
        s.run_chunks(&i, &j, 0),
        Err(Error::BadRequest { .. })
    ));
    let e = s.set_params(&[("xsiz", 2.0)]).expect_err("a typo");
    assert!(e.to_string().contains("xsize"), "{e}");
    // Positions beyond xsize / 2 would wrap: refused before the board sees them.
    let far = HostArrays::new(2)
        .with("x", vec![0.9, 0.0, 0.0, -0.9, 0.0, 0.0])
        .with("m", vec![0.01, 0.01]);
    let fi = HostArrays::new(2)
        .with("x", vec![0.9, 0.0, 0.0, -0.9, 0.0, 0.0])
        .with("eps2", vec![1e-4]);
    let e = s.run(&fi, &far).expect_err("wrapped differences");
    assert!(matches!(e, Error::Emu(_)), "{e:?}");
    assert_eq!(s.mock().expect("mock").stats().runs, 0);
    // A missing array.
    let bad = HostArrays::new(2).with("x", vec![0.0; 6]);
    let e = s.run(&bad, &far).expect_err("no eps2");
    assert!(
        matches!(e, Error::Emu(_)) && e.to_string().contains("eps2"),
        "{e}"
    );
    // Another file that is not a container.
    let dir = tempfile::tempdir().expect("tmp");
    let path = dir.path().join("junk.pgb");
    std::fs::write(&path, b"not a container").expect("write");
    assert!(matches!(
        s.load_file(&path),
        Err(Error::BadContainer { .. })
    ));
    assert!(
        matches!(s.geometry(), Err(Error::NotLoaded)),
        "a failed load keeps nothing"
    );
}

#[test]
fn auto_falls_back_to_the_mock_unless_told_not_to() {
    // An empty sysfs tree: no board.
    let dir = tempfile::tempdir().expect("tmp");
    std::fs::create_dir_all(dir.path().join("bus/pci/devices")).expect("tree");
    let opts = OpenOptions {
        sysfs_root: dir.path().to_path_buf(),
        ..OpenOptions::default()
    };
    let s = Session::open_with(Target::Auto, &opts).expect("the mock");
    assert!(s.mock().is_some());
    assert!(
        s.device().to_string().contains("no board found"),
        "{}",
        s.device()
    );
    let strict = OpenOptions {
        allow_mock: false,
        ..opts.clone()
    };
    match Session::open_with(Target::Auto, &strict) {
        Err(e @ Error::NoBoard { .. }) => assert!(e.to_string().contains("--target mock"), "{e}"),
        other => panic!("{other:?}"),
    }
    // A board in the tree that is not bound to vfio-pci: found, not openable, the mock
    // is used and the reason is kept.
    let dev = dir.path().join("bus/pci/devices/0000:03:00.0");
    std::fs::create_dir_all(&dev).expect("device");
    std::fs::write(dev.join("vendor"), "0xffff\n").expect("vendor");
    std::fs::write(dev.join("device"), "0xb003\n").expect("device");
    let s = Session::open_with(Target::Auto, &opts).expect("the mock");
    let d = s.device().to_string();
    assert!(d.contains("0000:03:00.0") && s.mock().is_some(), "{d}");
    assert_eq!(progrape::find_boards(dir.path()).expect("scan").len(), 1);
    // Asking for that board itself is an error that says why.
    let e = Session::open_with(Target::Vfio("03:00.0".parse().expect("bdf")), &opts)
        .expect_err("not openable");
    assert!(matches!(e, Error::Driver(_)), "{e:?}");
}

#[test]
fn chunk_results_compare_whole() {
    // ChunkResults is plain data: equal runs are equal values.
    let mut s = session("gravity_lns17");
    s.set_params(&[("mmin", 1e-3)]).expect("mmin");
    let (i, j) = gravity_set(9, 33, 33);
    let a: ChunkResults = s.run_chunks(&i, &j, 33).expect("a");
    let b = s.run_chunks(&i, &j, 33).expect("b");
    assert_eq!(a, b);
    assert_ne!(a.host[0].values["a"], vec![0.0; 99]);
}
