//! `build-pgb --bit`: a vendor `.bit` into a container as its `xilinx` payload, the header
//! describing the synthesised chip; wrong parts, corrupt files and bad options refused.

mod pgb_common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use pgb_common::{bioler3_bit, bit_file};
use progrape_bitstreams::pgb::Bitstream;
use progrape_bitstreams::shipped;

fn scratch(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("build_pgb_bit")
        .join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn run(dir: &Path, bit: &[u8], extra: &[&str]) -> (Output, PathBuf) {
    let bitp = dir.join("top.bit");
    std::fs::write(&bitp, bit).unwrap();
    let out = dir.join("out.pgb");
    let pgdl = shipped::pgdl_dir().join("gravity_g5.pgdl");
    let o = Command::new(env!("CARGO_BIN_EXE_build-pgb"))
        .arg("--bit")
        .arg(&bitp)
        .arg("--pgdl")
        .arg(&pgdl)
        .arg("-o")
        .arg(&out)
        .args(extra)
        .output()
        .unwrap();
    (o, out)
}

#[test]
fn bit_goes_in_as_the_xilinx_payload_with_the_given_geometry() {
    let dir = scratch("ok");
    let bit = bioler3_bit();
    let (o, out) = run(
        &dir,
        &bit,
        &[
            "--npipe",
            "8",
            "--nvmp",
            "2",
            "--jmem-depth",
            "2048",
            "--design-id",
            "0x1234",
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let b = Bitstream::parse(&std::fs::read(&out).unwrap()).expect("parses");
    assert_eq!(
        b.xilinx_bytes(),
        Some(bit.as_slice()),
        "the whole .bit, unchanged"
    );
    assert!(b.mock().is_some(), "the mock payload stays");
    let g = b.geometry();
    assert_eq!((g.npipe, g.nvmp, g.jmem_depth), (8, 2, 2048));
    assert_eq!(b.design_id(), 0x1234);
    assert_eq!(b.interface().npipe, 8);
    // Without options: the design's /NPIPE and /NVMP, JMEM_AW = 12.
    let (o, out) = run(&dir, &bit, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let g = Bitstream::parse(&std::fs::read(&out).unwrap())
        .unwrap()
        .geometry();
    assert_eq!((g.npipe, g.nvmp, g.jmem_depth), (16, 1, 4096));
}

#[test]
fn wrong_part_corrupt_bit_and_bad_depth_are_refused() {
    let dir = scratch("bad");
    let (o, out) = run(&dir, &bit_file("3s400pq208", 64), &[]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("3s400pq208") && err.contains("2vp70ff1517"),
        "{err}"
    );
    assert!(!out.exists(), "nothing written");
    let mut corrupt = bioler3_bit();
    corrupt.truncate(20);
    let (o, _) = run(&dir, &corrupt, &[]);
    assert_eq!(o.status.code(), Some(1));
    let (o, _) = run(&dir, &bioler3_bit(), &["--jmem-depth", "3000"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1));
    assert!(err.contains("power of two"), "{err}");
    let (o, _) = run(&dir, &bioler3_bit(), &["--npipe", "0"]);
    assert_eq!(o.status.code(), Some(1), "a zero npipe is refused");
}
