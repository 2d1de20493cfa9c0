//! Helpers shared by the `.pgb` tests: the shipped sources, a synthetic `.bit`, and the
//! offsets of the header fields as `docs/bitstream-format.md` lays them out (computed here
//! from the spec, not taken from the crate).
#![allow(dead_code)]

use progrape_bitstreams::pgb::{Bitstream, BuildOptions};
use progrape_bitstreams::shipped;
use progrape_bitstreams::xilinx::{BIOLER3_PART, BitFile};

/// The source of a shipped pipeline.
pub fn source(name: &str) -> String {
    let path = shipped::pgdl_dir().join(format!("{name}.pgdl"));
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The container of a shipped pipeline with `opts`.
pub fn build(name: &str, opts: &BuildOptions) -> Bitstream {
    Bitstream::from_pipeline(name, &source(name), shipped::overrides_of(name), opts)
        .unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// The bytes of the gravity_g5 container.
pub fn g5_bytes() -> Vec<u8> {
    build("gravity_g5", &BuildOptions::default())
        .to_bytes()
        .expect("writes")
}

/// The bytes of the gravity_g5 container for the board: version 2, a Xilinx payload and
/// the host program, no mock payload.
pub fn g5_board_bytes() -> Vec<u8> {
    build(
        "gravity_g5",
        &BuildOptions {
            xilinx: Some(bioler3_bit()),
            mock: false,
            ..BuildOptions::default()
        },
    )
    .to_bytes()
    .expect("writes")
}

/// A synthetic `.bit` for `part` with `data_len` bytes of configuration data.
pub fn bit_file(part: &str, data_len: usize) -> Vec<u8> {
    let mut data = vec![0xFFu8; 8];
    data.extend_from_slice(&[0xAA, 0x99, 0x55, 0x66]);
    data.extend((0..data_len.saturating_sub(12)).map(|k| (k * 37 % 251) as u8));
    data.truncate(data_len);
    BitFile {
        design: "gravity_top.ncd;UserID=0xFFFFFFFF",
        part,
        date: "2005/01/05",
        time: "12:34:56",
        payload: &data,
    }
    .to_bytes()
    .expect("a valid .bit")
}

/// A synthetic `.bit` for the Bioler-3.
pub fn bioler3_bit() -> Vec<u8> {
    bit_file(BIOLER3_PART, 64)
}

fn u32_at(b: &[u8], at: usize) -> usize {
    u32::from_le_bytes(b[at..at + 4].try_into().expect("4 bytes")) as usize
}

/// Offsets of the header fields, from the spec.
#[derive(Debug)]
pub struct Layout {
    pub part: usize,
    pub name: usize,
    pub design_id: usize,
    pub npipe: usize,
    pub nvmp: usize,
    pub jmem_depth: usize,
    pub jwords: usize,
    pub iwords: usize,
    pub fwords: usize,
    /// The interface text's length field.
    pub interface: usize,
    /// The host program section's length field (version 2 only).
    pub host_program: Option<usize>,
    pub payload_count: usize,
    /// The first payload's target length field.
    pub first_payload: usize,
    pub checksum: usize,
}

pub fn layout(b: &[u8]) -> Layout {
    let part = 20;
    let name = part + 4 + u32_at(b, part);
    let design_id = name + 4 + u32_at(b, name);
    let npipe = design_id + 8;
    let interface = npipe + 24;
    let after_interface = interface + 4 + u32_at(b, interface);
    // Version 2 puts the host program (a u32 length and its bytes) after the interface.
    let version = u16::from_le_bytes([b[8], b[9]]);
    let host_program = (version == 2).then_some(after_interface);
    let payload_count = match host_program {
        Some(h) => h + 4 + u32_at(b, h),
        None => after_interface,
    };
    Layout {
        part,
        name,
        design_id,
        npipe,
        nvmp: npipe + 4,
        jmem_depth: npipe + 8,
        jwords: npipe + 12,
        iwords: npipe + 16,
        fwords: npipe + 20,
        interface,
        host_program,
        payload_count,
        first_payload: payload_count + 4,
        checksum: b.len() - 32,
    }
}

/// Writes `v` little-endian at `at`.
pub fn put_u32(b: &mut [u8], at: usize, v: u32) {
    b[at..at + 4].copy_from_slice(&v.to_le_bytes());
}

/// Replaces the first occurrence of `from` by `to` (same length) at or after `start`.
pub fn replace(b: &mut [u8], start: usize, from: &[u8], to: &[u8]) {
    assert_eq!(from.len(), to.len());
    let at = b[start..]
        .windows(from.len())
        .position(|w| w == from)
        .unwrap_or_else(|| panic!("{:?} not found", String::from_utf8_lossy(from)))
        + start;
    b[at..at + to.len()].copy_from_slice(to);
}
