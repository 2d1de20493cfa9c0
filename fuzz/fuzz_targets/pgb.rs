//! Fuzz target: the `.pgb` container reader must never panic, and whatever it accepts must
//! write back to the same bytes.
//!
//! Each input is tried twice: as it is (which exercises the envelope: magic, version,
//! length, checksum), and resealed with a fresh length field and SHA-256 trailer
//! (`pgb::reseal`), so that the fuzzer also reaches the structure, the header checks, the
//! interface text, the host program (version 2), the mock's PGDL and the embedded `.bit`.
#![no_main]

use libfuzzer_sys::fuzz_target;
use progrape_bitstreams::pgb::{Bitstream, reseal};

fn check(data: &[u8]) {
    if let Ok(b) = Bitstream::parse(data) {
        let again = b.to_bytes();
        assert_eq!(again.as_deref().ok(), Some(data));
        let _ = b.xilinx();
        let _ = b.host_pipeline();
        let _ = b.geometry().check();
    }
}

fuzz_target!(|data: &[u8]| {
    check(data);
    let mut sealed = data.to_vec();
    reseal(&mut sealed);
    check(&sealed);
});
