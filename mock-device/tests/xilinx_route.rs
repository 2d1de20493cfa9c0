//! The board's configuration route end to end on mock chips: a `.pgb` with a `xilinx`
//! payload (a `.bit` file) configures the chips through the driver's `Board::configure`
//! with the `.bit` file's data field, the bytes a real board is given, and the chips report
//! the container's design with `CFG_COUNT` equal to the data length.

use progrape_bitstreams::pgb::Bitstream;
use progrape_driver::board::{Board, BoardOptions, ChipLoad, Design};
use progrape_driver::bus::{Bar, Device};
use progrape_iface::{CfgStatus, ChipGeometry, Reg};
use progrape_mock::pgr_engine::PgrEngine;
use progrape_mock::xilinx_route::{mock_bit_file, with_xilinx_route};
use progrape_mock::{MockBoard, MockConfig, config_image};

const NCHIP: usize = 4;

fn shipped(name: &str) -> Vec<u8> {
    let path = format!("{}/../bitstreams/{name}.pgb", env!("CARGO_MANIFEST_DIR"));
    std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"))
}

fn design_of(bs: &Bitstream) -> Design {
    let g = bs.geometry();
    let geometry = ChipGeometry::new(
        g.npipe as usize,
        g.nvmp as usize,
        g.jmem_depth as usize,
        g.jwords as usize,
        g.iwords as usize,
        g.fwords as usize,
    )
    .expect("the container's geometry");
    Design {
        id: bs.design_id(),
        geometry,
    }
}

fn mock_board() -> (MockBoard, Board) {
    let mock =
        MockBoard::new(MockConfig::default(), |_| Box::new(PgrEngine::new())).expect("board");
    let board = Board::open(Box::new(mock.clone()), BoardOptions::default()).expect("open");
    (mock, board)
}

fn reg(mock: &MockBoard, r: Reg) -> u32 {
    mock.read32(Bar(0), u64::from(r.offset()))
        .expect("register")
}

#[test]
fn a_bit_payload_configures_mock_chips_through_the_boards_frames() {
    let plain = shipped("gravity_g5");
    let routed = with_xilinx_route(&plain).expect("container with a .bit");
    let bs = Bitstream::parse(&routed).expect("the container parses, .bit and part checked");
    let bit = bs
        .xilinx()
        .expect("a xilinx payload")
        .expect("a valid .bit");
    assert_eq!(bit.part, progrape_bitstreams::xilinx::BIOLER3_PART);
    // The data field: padding, then the sync word the chip looks for.
    assert_eq!(bit.sync_word_offset(), Some(8));
    let expected = design_of(&bs);
    assert_eq!(
        expected,
        design_of(&Bitstream::parse(&plain).expect("plain"))
    );

    let (mock, mut board) = mock_board();
    let data = bit.payload;
    let loads: Vec<ChipLoad<'_>> = (0..NCHIP)
        .map(|chip| ChipLoad {
            chip,
            payload: data,
            expected,
        })
        .collect();
    board
        .configure(&loads)
        .expect("configured from the .bit data");
    for chip in 0..NCHIP {
        assert_eq!(board.designs()[chip], Some(expected), "chip {chip}");
        let count = reg(&mock, Reg::cfg_count(chip).expect("reg"));
        assert_eq!(count as usize, data.len(), "CFG_COUNT of chip {chip}");
        let status = CfgStatus::from_bits_retain(reg(&mock, Reg::cfg_status(chip).expect("reg")));
        assert!(status.contains(CfgStatus::DONE), "chip {chip}: {status:?}");
        assert!(!status.contains(CfgStatus::CRC_ERROR), "chip {chip}");
    }
    // The frame inside the .bit data is the one the mock route streams directly: the same
    // words after the padding.
    let direct = config_image(&plain).expect("frame");
    assert_eq!(&data[8..], &direct[..]);
}

#[test]
fn a_bit_file_with_foreign_configuration_data_fails_and_the_board_stays_usable() {
    let plain = shipped("gravity_g5");
    let expected = design_of(&Bitstream::parse(&plain).expect("plain"));
    // What a real Virtex-II Pro bitstream looks like after its sync word: a type-1 packet
    // header (write to the CMD register), not the mock's frame.
    let mut foreign = vec![0xFF; 8];
    foreign.extend_from_slice(&0xAA99_5566u32.to_be_bytes());
    foreign.extend_from_slice(&0x3000_8001u32.to_be_bytes());
    foreign.extend_from_slice(&[0; 64]);
    let (_mock, mut board) = mock_board();
    let bad = [ChipLoad {
        chip: 0,
        payload: &foreign,
        expected,
    }];
    let err = board
        .configure(&bad)
        .expect_err("a foreign bitstream is refused");
    let msg = err.to_string();
    assert!(msg.contains("chip 0"), "{msg}");
    // The chip stopped taking words at the foreign packet header (CRC_ERROR), so fewer
    // bytes arrived than were written: the driver's byte count check names it.
    assert!(msg.contains("bytes of the 80 written"), "{msg}");
    assert_eq!(board.designs()[0], None);

    // The same board takes the routed container's .bit data afterwards.
    let bit_bytes = mock_bit_file(&plain, "gravity_g5").expect(".bit");
    let bit = progrape_bitstreams::xilinx::BitFile::parse(&bit_bytes).expect("parses");
    let good = [ChipLoad {
        chip: 0,
        payload: bit.payload,
        expected,
    }];
    board
        .configure(&good)
        .expect("configured after the failure");
    assert_eq!(board.designs()[0], Some(expected));
}

#[test]
fn the_route_refuses_containers_it_cannot_wrap() {
    let routed = with_xilinx_route(&shipped("gravity_g5")).expect("routed");
    let again = with_xilinx_route(&routed).expect_err("a second xilinx payload");
    assert!(
        again.to_string().contains("has a xilinx payload already"),
        "{again}"
    );
    let junk = with_xilinx_route(b"not a container").expect_err("junk");
    assert!(junk.to_string().contains("not a loadable .pgb"), "{junk}");
}
