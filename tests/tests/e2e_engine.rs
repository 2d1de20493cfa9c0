//! `PgrEngine` on its own and behind the board's configuration port: what a shipped
//! container makes a chip report, how refused containers end (`CRC_ERROR`, a clean driver
//! error), clean compute errors, and the engine's results against the reference
//! evaluator.

mod e2e_common;

use e2e_common::*;
use pgr::emu::{Evaluator, HostArrays};
use pgr::ir::Role;
use progrape_bitstreams::Bitstream;
use progrape_bitstreams::pgb::BuildOptions;
use progrape_driver::Error;
use progrape_driver::board::{Board, BoardOptions, ChipLoad, ConfigStep, Recovery};
use progrape_driver::regs::ChipGeometry;
use progrape_mock::pgr_engine::PgrEngine;
use progrape_mock::{Engine, EngineError, Job, MockConfig};

#[test]
fn every_shipped_container_configures_all_four_chips() {
    for name in SHIPPED {
        let rig = Rig::shipped(name);
        let design = design_of(rig.bs());
        let pipeline = rig.emulator().pipeline();
        for chip in 0..4 {
            assert_eq!(
                rig.session.designs()[chip],
                Some(design),
                "{name}, chip {chip}"
            );
            let id = rig.mock.identity(chip).expect("configured");
            assert_eq!(id.design_id, rig.bs().design_id(), "{name}");
            assert_eq!(id.geometry, design.geometry, "{name}");
            assert_eq!(id.latency_cycles, pipeline.timing().latency, "{name}");
            assert!(id.latency_cycles > 0, "{name}: a pipeline has stages");
        }
        // The geometry is the interface's packing.
        let l = rig.codec().layout();
        assert_eq!(design.geometry.jwords(), l.words(Role::J), "{name}");
        assert_eq!(design.geometry.iwords(), l.words(Role::I), "{name}");
        assert_eq!(design.geometry.fwords(), l.words(Role::Result), "{name}");
    }
}

/// Refused payloads: what the engine says, and a fresh load after a good one forgets it.
#[test]
fn refused_payloads_are_bad_payload_errors() {
    let good = shipped("gravity_g5");
    let mut flipped = good.clone();
    flipped[good.len() / 2] ^= 0x10;
    let other_part = {
        let bs = Bitstream::parse(&good).expect("shipped");
        let prog = bs.mock().expect("mock payload");
        let ov: Vec<(&str, &str)> = prog
            .overrides
            .iter()
            .map(|(a, b)| (a.as_str(), b.as_str()))
            .collect();
        Bitstream::from_pipeline(
            bs.name(),
            &prog.source,
            &ov,
            &BuildOptions {
                part: "2vp30ff896".into(),
                ..BuildOptions::default()
            },
        )
        .expect("a container for another part")
        .to_bytes()
        .expect("bytes")
    };
    let cases: [(&str, Vec<u8>, &str); 4] = [
        ("one byte changed", flipped, "checksum"),
        ("truncated", good[..good.len() - 100].to_vec(), "truncated"),
        (
            "not a container",
            b"SUMTEST1 and some more bytes".to_vec(),
            "not a progrape",
        ),
        ("another FPGA part", other_part, "2vp30"),
    ];
    for (what, bytes, says) in cases {
        let mut engine = PgrEngine::new();
        engine.load(&good).expect("the shipped container loads");
        assert!(engine.emulator().is_some());
        match engine.load(&bytes) {
            Err(EngineError::BadPayload { reason }) => {
                assert!(reason.contains(says), "{what}: {reason}");
            }
            other => panic!("{what}: {other:?}"),
        }
        assert!(
            engine.emulator().is_none(),
            "{what}: the old design is gone"
        );
    }
}

#[test]
fn a_corrupt_container_is_a_crc_error_through_the_driver() {
    let mut bytes = shipped("sph_force");
    let k = bytes.len() / 3;
    bytes[k] ^= 1;
    let good = shipped("sph_force");
    let mock = mock_board(MockConfig::default());
    let mut board = Board::open(Box::new(mock.clone()), BoardOptions::default()).expect("open");
    // The expected design comes from the good container, the payload is the bad one.
    let expected = design_of(&Bitstream::parse(&good).expect("the good container"));
    let loads = |image: &[u8]| -> Vec<u8> { progrape_mock::config_image(image).expect("framed") };
    let configure = |board: &mut Board, image: &[u8]| {
        let all: Vec<ChipLoad<'_>> = (0..4)
            .map(|chip| ChipLoad {
                chip,
                payload: image,
                expected,
            })
            .collect();
        board.configure(&all)
    };
    // The chip refuses it (CRC_ERROR), the driver tries once more, then resets the board
    // (which also clears the chip's record of why).
    match configure(&mut board, &loads(&bytes)) {
        Err(Error::ConfigFailed {
            step: ConfigStep::Crc,
            recovery: Recovery::Board,
            ..
        }) => {}
        other => panic!("a corrupt container: {other:?}"),
    }
    assert!(board.designs().iter().all(Option::is_none));
    // The good container loads on the same board afterwards.
    configure(&mut board, &loads(&good)).expect("the good container");
    drop(board);
    // The runtime refuses the corrupt bytes on the host, before the board sees them, and
    // loads the good ones on the same mock board.
    let mut s =
        progrape::Session::on_mock_board(mock, &progrape::OpenOptions::default()).expect("open");
    match s.load_bytes(bytes, "corrupt") {
        Err(e @ progrape::Error::BadContainer { .. }) => {
            assert!(e.to_string().contains("checksum"), "{e}");
        }
        other => panic!("a corrupt container through the runtime: {other:?}"),
    }
    s.load_bytes(good, "good").expect("the good container");
}

fn job_for<'a>(g: ChipGeometry, ni: usize, nj: usize, iw: &'a [u32], jw: &'a [u32]) -> Job<'a> {
    Job {
        geometry: g,
        ni,
        nj,
        i_words: iw,
        j_words: jw,
    }
}

#[test]
fn compute_errors_are_clean() {
    let bytes = shipped("gravity_g5");
    let rig = Rig::shipped("gravity_g5");
    let g = rig.geometry();
    let (iw, jw) = (vec![0u32; 2 * g.iwords()], vec![0u32; 3 * g.jwords()]);
    let mut out = vec![0u64; 2 * g.fwords()];

    let mut engine = PgrEngine::new();
    let e = engine.compute(&job_for(g, 2, 3, &iw, &jw), &mut out);
    assert!(
        matches!(&e, Err(EngineError::Compute { reason }) if reason.contains("no design")),
        "{e:?}"
    );
    engine.load(&bytes).expect("load");
    assert!(
        engine
            .compute(&job_for(g, 2, 3, &iw, &jw), &mut out)
            .is_ok()
    );
    // Slices that do not match the counts, another geometry, a result slice too short.
    let e = engine.compute(&job_for(g, 2, 3, &iw[..5], &jw), &mut out);
    assert!(matches!(e, Err(EngineError::Compute { .. })), "{e:?}");
    let e = engine.compute(&job_for(g, 2, 4, &iw, &jw), &mut out);
    assert!(matches!(e, Err(EngineError::Compute { .. })), "{e:?}");
    let other = ChipGeometry::new(8, 1, 16384, 4, 4, 4).expect("geometry");
    let e = engine.compute(&job_for(other, 2, 3, &iw, &jw), &mut out);
    assert!(
        matches!(&e, Err(EngineError::Compute { reason }) if reason.contains("loaded design")),
        "{e:?}"
    );
    let e = engine.compute(&job_for(g, 2, 3, &iw, &jw), &mut out[..3]);
    assert!(matches!(e, Err(EngineError::Compute { .. })), "{e:?}");
    let e = engine.compute(
        &job_for(g, 17, 3, &vec![0; 17 * g.iwords()], &jw),
        &mut vec![0; 17 * g.fwords()],
    );
    assert!(
        matches!(&e, Err(EngineError::Compute { reason }) if reason.contains("slots")),
        "{e:?}"
    );
}

/// The engine (fast evaluator, bus words in and out) against the reference evaluator on
/// the same host data; bits of the i-words that no slot covers do not matter.
#[test]
fn engine_equals_the_reference_evaluator() {
    for name in ["gravity_g5", "sph_density"] {
        let rig = Rig::shipped(name);
        let (emu, codec, g) = (rig.emulator(), rig.codec(), rig.geometry());
        let n = g.slots();
        let mut rng = Rng::new(21);
        let mut host = |role: Role, count: usize| {
            let mut h = HostArrays::new(count);
            for (var, len, per) in emu.host_vars(role) {
                let k = if per {
                    count * len as usize
                } else {
                    len as usize
                };
                let v = match var.as_str() {
                    "m" => (0..k).map(|_| rng.range(0.01, 0.02)).collect(),
                    "eps2" => vec![1e-4; k],
                    "h" => (0..k).map(|_| rng.range(0.1, 0.2)).collect(),
                    _ => (0..k).map(|_| rng.range(-0.4, 0.4)).collect(),
                };
                h.values.insert(var, v);
            }
            h
        };
        let (i, j) = (host(Role::I, n), host(Role::J, 40));
        let mut iw = codec.encode(Role::I, &i).expect("i words");
        let jw = codec.encode(Role::J, &j).expect("j words");
        let reference = emu
            .run(&i, &j, codec.params(), Evaluator::Reference)
            .expect("reference run");
        let mut engine = PgrEngine::new();
        engine.load(&shipped(name)).expect("load");
        let mut out = vec![0u64; n * g.fwords()];
        engine
            .compute(&job_for(g, n, 40, &iw, &jw), &mut out)
            .expect("compute");
        assert_eq!(
            codec.result_words(&out, n).expect("unpack"),
            reference.words,
            "{name}"
        );
        assert_host_bits(
            name,
            &codec.decode(&out, n).expect("decode"),
            &reference.host,
        );

        // Junk in the bits above the last slot of each i-particle's last word.
        let p = codec.layout().packing(Role::I);
        let last = p.slots.last().expect("slots");
        let used = last.bit + last.width;
        if used < 32 {
            for w in iw.chunks_mut(g.iwords()) {
                w[last.word as usize] |= u32::MAX << used;
            }
            let mut junk = vec![0u64; out.len()];
            engine
                .compute(&job_for(g, n, 40, &iw, &jw), &mut junk)
                .expect("compute");
            assert_eq!(junk, out, "{name}: uncovered bits are not wired");
        }
    }
}
