//! A container for the board (format version 2: a `xilinx` payload and the host program,
//! no mock payload) loads and computes on mock chips configured through the board's route
//! (`MockOptions::xilinx_route`: the `.bit` data field, as a board gets it), bit for bit
//! as the usual mock route computes with the shipped container.

use progrape::{Error, HostArrays, MockOptions, Session, Target};
use progrape_bitstreams::Bitstream;
use progrape_bitstreams::pgb::{self, reseal};
use progrape_driver::bus::{Bar, Device};
use progrape_driver::regs::Reg;
use progrape_mock::xilinx_route::{board_container, with_xilinx_route};

fn open(xilinx_route: bool) -> Session {
    Session::open(Target::Mock(MockOptions {
        threads: 1,
        xilinx_route,
        ..MockOptions::default()
    }))
    .expect("the mock opens")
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

#[test]
fn a_board_container_without_a_mock_payload_computes_through_the_xilinx_route() {
    let plain = progrape::shipped_bytes("gravity_g5").expect("shipped");
    let board = board_container(&plain).expect("a board container");
    let bs = Bitstream::parse(&board).expect("it parses");
    assert_eq!(bs.version(), pgb::VERSION);
    assert!(bs.mock().is_none(), "no mock payload");
    let data_len = bs.xilinx().expect("xilinx").expect("a .bit").payload.len();

    let (i, j) = gravity_set(7, 300, 1000);
    let mut usual = open(false);
    usual
        .load_bytes(plain, "gravity_g5")
        .expect("the usual route");
    usual.set_params(&[("mmin", 1e-3)]).expect("params");
    let want = usual.run(&i, &j).expect("the usual run");

    let mut s = open(true);
    s.load_bytes(board.clone(), "gravity_g5 for the board")
        .expect("the board container loads on the board's route");
    // The chips were configured from the .bit data: CFG_COUNT is its length.
    let mock = s.mock().expect("mock").clone();
    for chip in 0..4 {
        let r = Reg::cfg_count(chip).expect("reg");
        let count = mock.read32(Bar(0), u64::from(r.offset())).expect("read");
        assert_eq!(count as usize, data_len, "chip {chip}");
    }
    s.set_params(&[("mmin", 1e-3)]).expect("params");
    let got = s.run(&i, &j).expect("the run on the board's route");
    if let Some(d) = got.first_bit_difference(&want) {
        panic!("board route vs usual route: {d}");
    }
    // A container with both payloads takes the same route to the same bits.
    let both = with_xilinx_route(&progrape::shipped_bytes("gravity_g5").expect("shipped"))
        .expect("both payloads");
    s.load_bytes(both, "gravity_g5 with both").expect("loads");
    s.set_params(&[("mmin", 1e-3)]).expect("params");
    let again = s.run(&i, &j).expect("run");
    assert!(again.first_bit_difference(&want).is_none());
}

#[test]
fn each_route_refuses_the_container_it_cannot_configure() {
    let plain = progrape::shipped_bytes("gravity_g5").expect("shipped");
    let board = board_container(&plain).expect("a board container");
    // The usual mock route needs the mock payload.
    let mut s = open(false);
    let e = s
        .load_bytes(board.clone(), "board.pgb")
        .expect_err("no mock payload");
    assert!(
        matches!(
            e,
            Error::NoPayload {
                payload: "mock",
                ..
            }
        ),
        "{e}"
    );
    // The board's route needs the Xilinx payload.
    let mut s = open(true);
    let e = s
        .load_bytes(plain.clone(), "gravity_g5.pgb")
        .expect_err("no xilinx payload");
    assert!(
        matches!(
            e,
            Error::NoPayload {
                payload: "Xilinx",
                ..
            }
        ),
        "{e}"
    );
    // A version 1 container with only a Xilinx payload carries no host program: made by
    // hand from the board container (its host program section cut, version set to 1).
    let b = Bitstream::parse(&board).expect("parses");
    let text_end = {
        let at = 20 + 4 + b.part().len() + 4 + b.name().len() + 8 + 24;
        at + 4 + b.interface_text().len()
    };
    let host_len = u32::from_le_bytes(board[text_end..text_end + 4].try_into().expect("4"));
    let mut v1 = board.clone();
    v1.drain(text_end..text_end + 4 + host_len as usize);
    v1[8..10].copy_from_slice(&1u16.to_le_bytes());
    reseal(&mut v1);
    let old = Bitstream::parse(&v1).expect("a valid version 1 container");
    assert!(old.host_program().is_none());
    let e = s.load_bytes(v1, "old.pgb").expect_err("no host program");
    let msg = e.to_string();
    assert!(msg.contains("no host program"), "{msg}");
    assert!(msg.contains("version 2"), "{msg}");
    // After each refusal the session still loads and runs a good container.
    s.load_bytes(board, "board.pgb").expect("loads");
    let (i, j) = gravity_set(3, 10, 20);
    s.run(&i, &j).expect("runs");
}

/// The runtime writes batch k+1's i-particles while batch k runs
/// (`OpenOptions::overlap_pio`, docs/bioler3-interface.md 3.1): the same bits as writing,
/// running and reading each batch in turn, and less time on the mock's timing model (the
/// board's run and the host's PIO proceed side by side).
#[test]
fn overlapping_the_next_batch_with_the_run_gives_the_same_bits_in_less_modelled_time() {
    use progrape::OpenOptions;
    use progrape_mock::MockConfig;
    // 4 chips x 16 pipelines x 4 virtual pipelines = 256 i-particles a batch: 1500 i is 6
    // batches; 4000 j is one j-memory load.
    let (i, j) = gravity_set(11, 1500, 4000);
    for busy_polls in [0, 3] {
        let mut results = Vec::new();
        let mut modelled = Vec::new();
        for overlap_pio in [false, true] {
            let mut s = Session::open_with(
                Target::Mock(MockOptions {
                    threads: 1,
                    config: MockConfig {
                        busy_polls,
                        ..MockConfig::default()
                    },
                    ..MockOptions::default()
                }),
                &OpenOptions {
                    overlap_pio,
                    ..OpenOptions::default()
                },
            )
            .expect("the mock opens");
            s.load_shipped("gravity_g5").expect("loads");
            s.set_params(&[("mmin", 1e-3)]).expect("params");
            s.set_j(&j).expect("j");
            // The j-memory load is the same either way: time the i batches only.
            s.run_i(
                &HostArrays::new(1)
                    .with("x", vec![0.0; 3])
                    .with("eps2", vec![1e-4]),
            )
            .expect("j loaded");
            let mock = s.mock().expect("mock").clone();
            let t0 = mock.elapsed_seconds();
            results.push(s.run_i(&i).expect("run"));
            modelled.push(mock.elapsed_seconds() - t0);
        }
        if let Some(d) = results[1].first_bit_difference(&results[0]) {
            panic!("busy_polls {busy_polls}: overlap vs in turn: {d}");
        }
        let saved = 1.0 - modelled[1] / modelled[0];
        eprintln!(
            "gravity_g5, 1500 i x 4000 j, busy_polls {busy_polls}: modelled {:.3} ms in turn, \
             {:.3} ms with the PIO overlapped ({:.1} % less)",
            modelled[0] * 1e3,
            modelled[1] * 1e3,
            saved * 100.0
        );
        assert!(
            modelled[1] < modelled[0],
            "busy_polls {busy_polls}: {modelled:?}"
        );
    }
}
