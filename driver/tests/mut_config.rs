//! Kills for the mutation audit of the configuration protocol (`driver/src/board/config.rs`;
//! docs/testing.md): the FIFO chunking of a bitstream and a CRC error that the chip reports
//! only while the host waits for DONE. The protocol tests load 8-byte payloads (one FIFO
//! write, whatever the chunk size) and report CRC errors at the first status read, so a
//! wrong chunk size or a CRC error read as a DONE timeout passed them.

mod protocol_support;

use progrape_driver::Error;
use progrape_driver::board::{ChipLoad, ConfigStep, Recovery};
use progrape_driver::regs::{CfgCtrl, CfgStatus, Reg};
use protocol_support::{Script, gravity, quick_options};

const INIT: u32 = CfgStatus::INIT.bits();
const DONE: u32 = CfgStatus::DONE.bits();
const CRC: u32 = CfgStatus::CRC_ERROR.bits();

/// A payload of `words` configuration words (first byte in bits 31:24), and the words.
fn payload(words: usize) -> (Vec<u8>, Vec<u32>) {
    let w: Vec<u32> = (0..words as u32)
        .map(|k| k.wrapping_mul(0x9E37_79B9) ^ 0xAA99_5566)
        .collect();
    let bytes = w.iter().flat_map(|v| v.to_be_bytes()).collect();
    (bytes, w)
}

/// A bitstream of two and a bit FIFO chunks (2 x 16 384 + 5 words, 128 KiB + 20 bytes, the
/// size class of a real XC2VP70 bitstream's first calls) goes to the chip's data port in
/// writes of exactly `CONFIG_FIFO_WORDS` (16 384) words, in order, then the rest: the documented
/// chunk (64 KiB) that bounds the host's word buffer.
#[test]
fn a_large_bitstream_goes_in_fifo_writes_of_config_fifo_words() {
    // The documented chunk, written out: the script must not follow the constant.
    const CHUNK: usize = 16 * 1024;
    let n = 2 * CHUNK + 5;
    let (bytes, words) = payload(n);
    let d = gravity(0x77);
    let mut s = Script::new();
    s.open_polling(&[None; 4])
        .write(Reg::cfg_ctrl(1).expect("chip"), CfgCtrl::PROG.bits())
        .read(Reg::cfg_status(1).expect("chip"), INIT);
    for chunk in words.chunks(CHUNK) {
        s.fifo(Reg::cfg_data(1).expect("chip"), chunk.to_vec());
    }
    s.read(Reg::cfg_count(1).expect("chip"), bytes.len() as u32)
        .read(Reg::cfg_status(1).expect("chip"), INIT | DONE)
        .design_block(1, &d);
    let mut board = s.open(quick_options()).expect("open");
    board
        .configure(&[ChipLoad {
            chip: 1,
            payload: &bytes,
            expected: d,
        }])
        .expect("configured");
    assert_eq!(board.designs()[1], Some(d));
}

/// The chip sets CRC_ERROR only after the host started waiting for DONE (the last frames'
/// check): the wait times out with the CRC bit set, which is a CRC error (tried again once,
/// as the interface text says), not a DONE timeout (which would reset the board at once).
/// Here the second try loads.
#[test]
fn a_crc_error_seen_while_waiting_for_done_is_tried_again() {
    let d = gravity(0x78);
    let (bytes, words) = payload(2);
    let prog_and_data = |s: &mut Script| {
        s.write(Reg::cfg_ctrl(0).expect("chip"), CfgCtrl::PROG.bits())
            .read(Reg::cfg_status(0).expect("chip"), INIT)
            .fifo(Reg::cfg_data(0).expect("chip"), words.clone())
            .read(Reg::cfg_count(0).expect("chip"), 8);
    };
    let mut s = Script::new();
    s.open_polling(&[None; 4]);
    prog_and_data(&mut s);
    s.read(Reg::cfg_status(0).expect("chip"), INIT)
        .read_repeatedly(Reg::cfg_status(0).expect("chip"), INIT | CRC);
    prog_and_data(&mut s);
    s.read(Reg::cfg_status(0).expect("chip"), INIT | DONE)
        .design_block(0, &d);
    let mut board = s.open(quick_options()).expect("open");
    board
        .configure(&[ChipLoad {
            chip: 0,
            payload: &bytes,
            expected: d,
        }])
        .expect("the second try loads");
    assert_eq!(board.designs()[0], Some(d));
}

/// The same on every try: after the one retry the error names the CRC step and the board
/// is reset.
#[test]
fn a_crc_error_while_waiting_for_done_on_every_try_fails_at_the_crc_step() {
    let (bytes, words) = payload(2);
    let mut s = Script::new();
    s.open_polling(&[None; 4]);
    for _ in 0..2 {
        s.write(Reg::cfg_ctrl(3).expect("chip"), CfgCtrl::PROG.bits())
            .read(Reg::cfg_status(3).expect("chip"), INIT)
            .fifo(Reg::cfg_data(3).expect("chip"), words.clone())
            .read(Reg::cfg_count(3).expect("chip"), 8)
            .read(Reg::cfg_status(3).expect("chip"), INIT)
            .read_repeatedly(Reg::cfg_status(3).expect("chip"), INIT | CRC);
    }
    s.recover_board();
    let mut board = s.open(quick_options()).expect("open");
    let err = board
        .configure(&[ChipLoad {
            chip: 3,
            payload: &bytes,
            expected: gravity(1),
        }])
        .expect_err("CRC on both tries");
    match &err {
        Error::ConfigFailed {
            chip,
            step,
            recovery,
            ..
        } => {
            assert_eq!((*chip, *step), (3, ConfigStep::Crc), "{err}");
            assert_eq!(*recovery, Recovery::Board, "{err}");
        }
        other => panic!("expected a configuration failure, got {other:?}"),
    }
    assert!(err.to_string().contains("CRC error"), "{err}");
}
