//! Protocol tests of opening, identifying and configuring the board (interface text 9.1,
//! 9.2, 9.8) against mockall mocks: each test scripts the exact register traffic in order
//! and checks the outcome.

mod protocol_support;

use progrape_driver::board::{ChipLoad, ConfigStep, Recovery};
use progrape_driver::bus::InterruptMode;
use progrape_driver::regs::{self, CfgCtrl, CfgStatus, Reg, ResetBits};
use progrape_driver::{Error, TransportError};
use protocol_support::{Script, caps, gravity, quick_options, wide};

const INIT: u32 = CfgStatus::INIT.bits();
const DONE: u32 = CfgStatus::DONE.bits();
const CRC: u32 = CfgStatus::CRC_ERROR.bits();

#[test]
fn identify_ok_reads_identity_and_every_chip() {
    let designs = [
        Some(gravity(0x2BCD_0001_0000_0042)),
        None,
        Some(wide(7, 1024)),
        None,
    ];
    let mut s = Script::new();
    s.open_polling(&designs);
    let board = s.open(quick_options()).expect("open");
    assert_eq!(board.designs(), &designs);
    let info = board.info();
    assert_eq!(info.version, regs::VERSION);
    assert_eq!(info.board_id, 0x0001_002A);
    assert_eq!(info.clock_khz, 133_333);
    assert_eq!(info.caps.nchip(), 4);
    assert_eq!(board.interrupt_mode(), InterruptMode::Polling);
}

#[test]
fn identify_enables_msi_when_offered() {
    let mut s = Script::new();
    s.board_checks(caps(true)).chips(&[None; 4]);
    s.dev
        .expect_enable_interrupts()
        .times(1)
        .in_sequence(&mut s.seq)
        .return_once(|| Ok(InterruptMode::Msi));
    s.reset(ResetBits::PIPE | ResetBits::DMA);
    let mut opts = quick_options();
    opts.interrupts = true;
    let board = s.open(opts).expect("open");
    assert_eq!(board.interrupt_mode(), InterruptMode::Msi);
}

#[test]
fn wrong_identity_is_refused_after_one_read() {
    let mut s = Script::new();
    s.read(Reg::ID, 0x1234_5678);
    let err = s.open(quick_options()).expect_err("not our board");
    assert!(
        matches!(err, Error::WrongIdentity { id: 0x1234_5678 }),
        "{err:?}"
    );
    assert!(err.to_string().contains("not a Bioler-3"), "{err}");
}

#[test]
fn unsupported_version_is_refused() {
    let mut s = Script::new();
    s.read(Reg::ID, regs::ID_MAGIC)
        .read(Reg::VERSION, 0x0001_0003);
    let err = s
        .open(quick_options())
        .expect_err("version 1, the strided windows");
    assert!(
        matches!(err, Error::UnsupportedVersion { major: 1, minor: 3 }),
        "{err:?}"
    );
}

#[test]
fn vanished_board_is_reported_and_not_touched() {
    let mut s = Script::new();
    s.read(Reg::ID, 0xFFFF_FFFF);
    let err = s.open(quick_options()).expect_err("gone");
    match &err {
        Error::Transport(TransportError::BoardVanished { register, .. }) => {
            assert_eq!(register, "ID@0x000")
        }
        other => panic!("expected a vanished board, got {other:?}"),
    }
    assert!(err.to_string().contains("the board is gone"), "{err}");
}

#[test]
fn board_vanishing_while_chips_are_read_is_reported() {
    let mut s = Script::new();
    s.board_checks(caps(false))
        .read(Reg::cfg_status(0).expect("chip"), 0)
        .read(Reg::cfg_status(1).expect("chip"), 0xFFFF_FFFF);
    let err = s.open(quick_options()).expect_err("gone");
    assert!(
        matches!(&err, Error::Transport(TransportError::BoardVanished { register, .. }) if register == "CFG_STATUS[1]@0x114"),
        "{err:?}"
    );
}

#[test]
fn an_all_ones_design_id_half_means_the_board_is_gone() {
    let mut s = Script::new();
    s.board_checks(caps(false))
        .read(Reg::cfg_status(0).expect("chip"), INIT | DONE)
        .read(Reg::design_id_lo(0).expect("chip"), 0xFFFF_FFFF);
    let err = s.open(quick_options()).expect_err("gone");
    assert!(
        matches!(&err, Error::Transport(TransportError::BoardVanished { register, .. }) if register == "DESIGN_ID_LO[0]@0x400"),
        "{err:?}"
    );
}

/// The rest of an open after chip 0's design block: chips 1 to 3 unconfigured, then the
/// pipeline and DMA reset of a clean start.
fn rest_of_open(s: &mut Script) {
    for chip in 1..4 {
        s.read(Reg::cfg_status(chip).expect("chip"), 0);
    }
    s.reset(ResetBits::PIPE | ResetBits::DMA);
}

#[test]
fn a_design_id_with_bit_31_set_opens_as_an_unknown_design() {
    let mut s = Script::new();
    let d = gravity(1);
    s.board_checks(caps(false))
        .read(Reg::cfg_status(0).expect("chip"), INIT | DONE)
        .read(Reg::design_id_lo(0).expect("chip"), 0x8000_0001)
        .read(Reg::design_id_hi(0).expect("chip"), 0)
        .read(Reg::npipe(0).expect("chip"), 16)
        .read(Reg::nvmp(0).expect("chip"), 1)
        .read(Reg::jmem_depth(0).expect("chip"), 16384)
        .read(Reg::jwords(0).expect("chip"), 4)
        .read(Reg::iwords(0).expect("chip"), 4)
        .read(Reg::fwords(0).expect("chip"), 3);
    rest_of_open(&mut s);
    assert_eq!(d.geometry.npipe(), 16);
    let board = s
        .open(quick_options())
        .expect("an unknown design does not lock the board out");
    assert_eq!(board.designs(), &[None; 4]);
    let why = board.unknown_design(0).expect("chip 0 is unknown");
    assert!(why.contains("0x0000000080000001"), "{why}");
    assert_eq!(board.unknown_design(1), None);
    assert_eq!(board.unknown_design(9), None);
}

/// An open where chip 0 reports a geometry the interface cannot have (no pipelines).
fn open_with_unknown_chip0(s: &mut Script) {
    s.board_checks(caps(false))
        .read(Reg::cfg_status(0).expect("chip"), INIT | DONE)
        .read(Reg::design_id_lo(0).expect("chip"), 1)
        .read(Reg::design_id_hi(0).expect("chip"), 0)
        .read(Reg::npipe(0).expect("chip"), 0)
        .read(Reg::nvmp(0).expect("chip"), 1)
        .read(Reg::jmem_depth(0).expect("chip"), 16)
        .read(Reg::jwords(0).expect("chip"), 4)
        .read(Reg::iwords(0).expect("chip"), 4)
        .read(Reg::fwords(0).expect("chip"), 3);
    rest_of_open(s);
}

#[test]
fn an_unknown_design_refuses_writes_counts_and_runs_before_any_register() {
    let mut s = Script::new();
    open_with_unknown_chip0(&mut s);
    // Nothing more is scripted: any register access by the refused calls fails the test.
    let mut board = s.open(quick_options()).expect("open with chip 0 unknown");
    let unknown = |e: Error| match e {
        e @ Error::UnknownDesign { chip: 0, .. } => {
            let msg = e.to_string();
            assert!(msg.contains("configure it"), "{msg}");
            assert!(msg.contains("reset the board"), "{msg}");
        }
        other => panic!("expected an unknown design, got {other:?}"),
    };
    unknown(board.write_j(0x1, &[0; 4]).expect_err("write_j"));
    unknown(board.write_j(0xF, &[0; 4]).expect_err("write_j broadcast"));
    unknown(board.set_nj(0x1, 1).expect_err("set_nj"));
    unknown(board.write_i(0, 0, &[0; 4]).expect_err("write_i"));
    unknown(board.set_ni(0, 1).expect_err("set_ni"));
    // Chip 1 is just unconfigured: the other error.
    assert!(matches!(
        board.write_i(1, 0, &[0; 4]),
        Err(Error::NotConfigured { chip: 1 })
    ));
}

#[test]
fn an_unknown_design_can_be_configured() {
    let d = gravity(0x77);
    let mut s = Script::new();
    open_with_unknown_chip0(&mut s);
    prog_and_data(&mut s, 0);
    s.read(Reg::cfg_status(0).expect("chip"), INIT | DONE)
        .design_block(0, &d);
    let mut board = s.open(quick_options()).expect("open");
    assert!(board.unknown_design(0).is_some());
    board
        .configure(&[load(0, d)])
        .expect("configured over the unknown design");
    assert_eq!(board.designs()[0], Some(d));
    assert_eq!(board.unknown_design(0), None);
}

#[test]
fn an_unknown_design_is_cleared_by_a_board_reset() {
    let mut s = Script::new();
    open_with_unknown_chip0(&mut s);
    s.reset(ResetBits::BOARD);
    let mut board = s.open(quick_options()).expect("open");
    assert!(board.unknown_design(0).is_some());
    board.reset(ResetBits::BOARD).expect("reset allowed");
    assert_eq!(board.unknown_design(0), None);
    assert_eq!(board.designs(), &[None; 4]);
}

#[test]
fn scratch_reading_all_ones_means_the_board_is_gone() {
    let mut s = Script::new();
    s.read(Reg::ID, regs::ID_MAGIC)
        .read(Reg::VERSION, regs::VERSION)
        .read(Reg::BOARD_ID, 1)
        .read(Reg::CAPS, caps(false))
        .read(Reg::CLOCK_KHZ, 133_333)
        .write(Reg::SCRATCH, 0x5A5A_C3C3)
        .read(Reg::SCRATCH, 0xFFFF_FFFF);
    let err = s.open(quick_options()).expect_err("gone");
    assert!(
        matches!(err, Error::Transport(TransportError::BoardVanished { .. })),
        "{err:?}"
    );
}

#[test]
fn broken_register_path_is_refused() {
    let mut s = Script::new();
    s.read(Reg::ID, regs::ID_MAGIC)
        .read(Reg::VERSION, regs::VERSION)
        .read(Reg::BOARD_ID, 1)
        .read(Reg::CAPS, caps(false))
        .read(Reg::CLOCK_KHZ, 133_333)
        .write(Reg::SCRATCH, 0x5A5A_C3C3)
        .read(Reg::SCRATCH, 0);
    let err = s.open(quick_options()).expect_err("scratch");
    assert!(matches!(err, Error::BoardCheck { .. }), "{err:?}");
    assert!(
        err.to_string().contains("SCRATCH read back 0x00000000"),
        "{err}"
    );
}

/// An 8-byte payload: two configuration words, first byte in bits 31:24.
const PAYLOAD: [u8; 8] = [0xAA, 0x99, 0x55, 0x66, 0x30, 0x00, 0x80, 0x01];
const WORDS: [u32; 2] = [0xAA99_5566, 0x3000_8001];

/// PROG, INIT, the data words (9.2 steps 1 and 2) and the byte count (step 3).
fn prog_and_data(s: &mut Script, chip: usize) {
    s.write(Reg::cfg_ctrl(chip).expect("chip"), CfgCtrl::PROG.bits())
        .read(Reg::cfg_status(chip).expect("chip"), INIT);
    s.fifo(Reg::cfg_data(chip).expect("chip"), WORDS.to_vec());
    s.read(Reg::cfg_count(chip).expect("chip"), PAYLOAD.len() as u32);
}

#[test]
fn configuration_loads_each_chip_and_checks_the_design() {
    let (d0, d2) = (gravity(0x1111), wide(0x2222, 512));
    let mut s = Script::new();
    s.open_polling(&[None; 4]);
    prog_and_data(&mut s, 0);
    s.read(Reg::cfg_status(0).expect("chip"), INIT)
        .read(Reg::cfg_status(0).expect("chip"), INIT)
        .read(Reg::cfg_status(0).expect("chip"), INIT | DONE)
        .design_block(0, &d0);
    prog_and_data(&mut s, 2);
    s.read(Reg::cfg_status(2).expect("chip"), INIT | DONE)
        .design_block(2, &d2);
    let mut board = s.open(quick_options()).expect("open");
    let loads = [
        ChipLoad {
            chip: 0,
            payload: &PAYLOAD,
            expected: d0,
        },
        ChipLoad {
            chip: 2,
            payload: &PAYLOAD,
            expected: d2,
        },
    ];
    board.configure(&loads).expect("configured");
    assert_eq!(board.designs(), &[Some(d0), None, Some(d2), None]);
}

fn load(chip: usize, expected: progrape_driver::board::Design) -> ChipLoad<'static> {
    ChipLoad {
        chip,
        payload: &PAYLOAD,
        expected,
    }
}

fn expect_config_failure(err: Error, chip: usize, step: ConfigStep) {
    match &err {
        Error::ConfigFailed {
            chip: c,
            step: s,
            recovery,
            ..
        } => {
            assert_eq!((*c, *s), (chip, step), "{err}");
            assert_eq!(*recovery, Recovery::Board, "{err}");
        }
        other => panic!("expected a configuration failure, got {other:?}"),
    }
    let msg = err.to_string();
    assert!(
        msg.contains(&format!("configuring chip {chip} failed at step `{step}`")),
        "{msg}"
    );
}

#[test]
fn init_never_set_fails_names_chip_and_step_and_resets() {
    let mut s = Script::new();
    s.open_polling(&[None; 4])
        .write(Reg::cfg_ctrl(1).expect("chip"), CfgCtrl::PROG.bits())
        .read_repeatedly(Reg::cfg_status(1).expect("chip"), 0)
        .recover_board();
    let mut board = s.open(quick_options()).expect("open");
    let err = board
        .configure(&[load(1, gravity(1))])
        .expect_err("no INIT");
    assert!(err.to_string().contains("INIT not set"), "{err}");
    expect_config_failure(err, 1, ConfigStep::WaitInit);
    assert_eq!(board.designs(), &[None; 4]);
}

#[test]
fn done_never_set_fails_names_chip_and_step_and_resets() {
    let mut s = Script::new();
    s.open_polling(&[None; 4]);
    prog_and_data(&mut s, 3);
    s.read(Reg::cfg_status(3).expect("chip"), INIT)
        .read_repeatedly(Reg::cfg_status(3).expect("chip"), INIT)
        .recover_board();
    let mut board = s.open(quick_options()).expect("open");
    let err = board
        .configure(&[load(3, gravity(1))])
        .expect_err("no DONE");
    assert!(err.to_string().contains("DONE not set"), "{err}");
    expect_config_failure(err, 3, ConfigStep::WaitDone);
}

#[test]
fn crc_error_is_tried_again_once_then_fails_and_resets() {
    let mut s = Script::new();
    s.open_polling(&[None; 4]);
    for _ in 0..2 {
        prog_and_data(&mut s, 2);
        s.read(Reg::cfg_status(2).expect("chip"), CRC);
    }
    s.recover_board();
    let mut board = s.open(quick_options()).expect("open");
    let err = board.configure(&[load(2, gravity(1))]).expect_err("CRC");
    assert!(err.to_string().contains("CRC error"), "{err}");
    expect_config_failure(err, 2, ConfigStep::Crc);
}

#[test]
fn crc_error_once_then_success() {
    let d = gravity(5);
    let mut s = Script::new();
    s.open_polling(&[None; 4]);
    prog_and_data(&mut s, 0);
    s.read(Reg::cfg_status(0).expect("chip"), CRC);
    prog_and_data(&mut s, 0);
    s.read(Reg::cfg_status(0).expect("chip"), INIT | DONE)
        .design_block(0, &d);
    let mut board = s.open(quick_options()).expect("open");
    board.configure(&[load(0, d)]).expect("second try loads");
    assert_eq!(board.designs()[0], Some(d));
}

#[test]
fn a_short_byte_count_fails_at_the_count_step() {
    let mut s = Script::new();
    s.open_polling(&[None; 4])
        .write(Reg::cfg_ctrl(0).expect("chip"), CfgCtrl::PROG.bits())
        .read(Reg::cfg_status(0).expect("chip"), INIT);
    s.fifo(Reg::cfg_data(0).expect("chip"), WORDS.to_vec());
    s.read(Reg::cfg_count(0).expect("chip"), 4).recover_board();
    let mut board = s.open(quick_options()).expect("open");
    let err = board.configure(&[load(0, gravity(1))]).expect_err("count");
    expect_config_failure(err, 0, ConfigStep::Count);
}

#[test]
fn another_design_than_promised_fails_verification() {
    let mut s = Script::new();
    s.open_polling(&[None; 4]);
    prog_and_data(&mut s, 0);
    s.read(Reg::cfg_status(0).expect("chip"), INIT | DONE)
        .design_block(0, &gravity(0x999))
        .recover_board();
    let mut board = s.open(quick_options()).expect("open");
    let err = board
        .configure(&[load(0, gravity(0x111))])
        .expect_err("wrong design");
    assert!(err.to_string().contains("wrong bitstream"), "{err}");
    expect_config_failure(err, 0, ConfigStep::Verify);
}

#[test]
fn bad_loads_are_refused_before_any_write() {
    let mut s = Script::new();
    s.open_polling(&[None; 4]);
    let mut board = s.open(quick_options()).expect("open");
    // Any register access now would fail the test: none is scripted.
    let odd = [1u8, 2, 3];
    let err = board
        .configure(&[ChipLoad {
            chip: 0,
            payload: &odd,
            expected: gravity(1),
        }])
        .expect_err("3 bytes");
    assert!(
        matches!(
            err,
            Error::Interface(regs::RegError::ConfigLength { len: 3 })
        ),
        "{err:?}"
    );
    let err = board.configure(&[load(4, gravity(1))]).expect_err("chip 4");
    assert!(
        matches!(
            err,
            Error::Interface(regs::RegError::ChipOutOfRange { chip: 4 })
        ),
        "{err:?}"
    );
    let err = board
        .configure(&[load(1, gravity(1)), load(1, gravity(1))])
        .expect_err("twice");
    assert!(matches!(err, Error::BadRequest { .. }), "{err:?}");
    for id in [0, 1 << 31, 1 << 63] {
        let err = board
            .configure(&[load(0, gravity(id))])
            .expect_err("an id the board cannot report");
        assert!(err.to_string().contains("bits 31 and 63 clear"), "{err}");
    }
}

#[test]
fn a_failed_fifo_write_fails_the_data_step_and_resets() {
    let mut s = Script::new();
    s.open_polling(&[None; 4])
        .write(Reg::cfg_ctrl(3).expect("chip"), CfgCtrl::PROG.bits())
        .read(Reg::cfg_status(3).expect("chip"), INIT);
    s.dev
        .expect_write_fifo()
        .times(1)
        .in_sequence(&mut s.seq)
        .return_once(|_, _, _| Err(TransportError::NoSuchBar { bar: 0 }));
    s.recover_board();
    let mut board = s.open(quick_options()).expect("open");
    let err = board.configure(&[load(3, gravity(1))]).expect_err("data");
    expect_config_failure(err, 3, ConfigStep::Data);
}

#[test]
fn a_board_gone_during_configuration_is_not_reset() {
    let mut s = Script::new();
    s.open_polling(&[None; 4])
        .write(Reg::cfg_ctrl(0).expect("chip"), CfgCtrl::PROG.bits())
        .read(Reg::cfg_status(0).expect("chip"), 0xFFFF_FFFF);
    let mut board = s.open(quick_options()).expect("open");
    let err = board.configure(&[load(0, gravity(1))]).expect_err("gone");
    assert!(
        matches!(err, Error::Transport(TransportError::BoardVanished { .. })),
        "{err:?}"
    );
}

#[test]
fn reloading_a_chip_clears_its_old_i_count_first() {
    let d = gravity(0x77);
    let mut s = Script::new();
    s.open_polling(&[Some(d), None, None, None])
        .write(Reg::ni(0).expect("chip"), 5)
        .write(Reg::ni(0).expect("chip"), 0);
    prog_and_data(&mut s, 0);
    s.read(Reg::cfg_status(0).expect("chip"), INIT | DONE)
        .design_block(0, &d);
    let mut board = s.open(quick_options()).expect("open");
    board.set_ni(0, 5).expect("ni");
    board.configure(&[load(0, d)]).expect("reloaded");
    // The host's record was cleared with the register: a run is refused without traffic.
    assert!(matches!(board.start_run(), Err(Error::BadRequest { .. })));
}

/// The broadcast's first phase: PROG and INIT on every chip, then the data once.
fn broadcast_data(s: &mut Script) {
    for chip in 0..4 {
        s.write(Reg::cfg_ctrl(chip).expect("chip"), CfgCtrl::PROG.bits())
            .read(Reg::cfg_status(chip).expect("chip"), INIT);
    }
    s.fifo(Reg::CFG_DATA_ALL, WORDS.to_vec());
}

#[test]
fn one_bitstream_for_all_four_chips_is_sent_once() {
    let d = gravity(0xB0B);
    let mut s = Script::new();
    s.open_polling(&[None; 4]);
    broadcast_data(&mut s);
    for chip in 0..4 {
        s.read(Reg::cfg_count(chip).expect("chip"), PAYLOAD.len() as u32)
            .read(Reg::cfg_status(chip).expect("chip"), INIT | DONE)
            .design_block(chip, &d);
    }
    let mut board = s.open(quick_options()).expect("open");
    let loads: Vec<_> = (0..4).map(|c| load(c, d)).collect();
    board.configure(&loads).expect("configured");
    assert_eq!(board.designs(), &[Some(d); 4]);
}

#[test]
fn a_crc_error_in_a_broadcast_is_tried_again_on_that_chip_alone() {
    let d = gravity(0xB0B);
    let mut s = Script::new();
    s.open_polling(&[None; 4]);
    broadcast_data(&mut s);
    for chip in 0..4 {
        s.read(Reg::cfg_count(chip).expect("chip"), PAYLOAD.len() as u32);
        if chip == 2 {
            s.read(Reg::cfg_status(2).expect("chip"), CRC);
            prog_and_data(&mut s, 2);
        }
        s.read(Reg::cfg_status(chip).expect("chip"), INIT | DONE)
            .design_block(chip, &d);
    }
    let mut board = s.open(quick_options()).expect("open");
    let loads: Vec<_> = (0..4).map(|c| load(c, d)).collect();
    board
        .configure(&loads)
        .expect("configured on the second try");
    assert_eq!(board.designs(), &[Some(d); 4]);
}

#[test]
fn a_board_vanishing_during_a_reset_wait_is_reported_at_the_first_read() {
    // A 2 s reset timeout: the first all-ones STATUS read ends the wait. A second read is
    // not scripted, so polling on until the timeout fails the test.
    let mut s = Script::new();
    s.open_polling(&[None; 4])
        .write(Reg::RESET, ResetBits::PIPE.bits())
        .read(Reg::STATUS, 0xFFFF_FFFF);
    let mut opts = quick_options();
    opts.timeouts.reset = std::time::Duration::from_secs(2);
    let mut board = s.open(opts).expect("open");
    let err = board.reset(ResetBits::PIPE).expect_err("gone");
    assert!(
        matches!(&err, Error::Transport(TransportError::BoardVanished { register, .. }) if register.starts_with("STATUS")),
        "{err:?}"
    );
}
