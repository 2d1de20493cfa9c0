//! The `.pgb` container: round trips, and every refusal with its message. The corrupt
//! inputs are built here from a valid container, at offsets computed from the spec in
//! `docs/bitstream-format.md` (`pgb_common::layout`).

mod pgb_common;

use std::error::Error as _;

use pgb_common::{
    bioler3_bit, bit_file, build, g5_board_bytes, g5_bytes, layout, put_u32, replace, source,
};
use progrape_bitstreams::pgb::{
    self, Bitstream, BuildOptions, Geometry, Payload, PgbError, Target, limits, reseal,
};
use progrape_bitstreams::shipped;
use progrape_bitstreams::xilinx::{BIOLER3_PART, XilinxError};

const SHIPPED: [&str; 6] = [
    "gravity_f32",
    "gravity_g5",
    "gravity_g5u",
    "gravity_lns17",
    "sph_density",
    "sph_force",
];

fn refused(bytes: &[u8]) -> PgbError {
    match Bitstream::parse(bytes) {
        Ok(b) => panic!("accepted a corrupt container of {}", b.name()),
        Err(e) => e,
    }
}

/// The message of `e` and of its sources, joined.
fn chain(e: &PgbError) -> String {
    let mut s = e.to_string();
    let mut c = e.source();
    while let Some(x) = c {
        s += " / ";
        s += &x.to_string();
        c = x.source();
    }
    s
}

#[test]
fn round_trip_of_every_shipped_pipeline() {
    for name in SHIPPED {
        let b = build(name, &BuildOptions::default());
        let bytes = b.to_bytes().expect("writes");
        let back = Bitstream::parse(&bytes).unwrap_or_else(|e| panic!("{name}: {}", chain(&e)));
        assert_eq!(back, b, "{name}");
        assert_eq!(back.to_bytes().expect("writes"), bytes, "{name}");
        assert_eq!(back.name(), name);
        assert_eq!(back.part(), BIOLER3_PART);
        assert_ne!(back.design_id(), 0);
        assert_eq!(back.payloads().len(), 1);
        assert_eq!(back.payloads()[0].target(), Target::Mock);
        // The mock rebuilds exactly the pipeline that pgr builds from the file.
        let direct =
            pgr::pgdl::parse_file_with(shipped::pgdl_dir().join(format!("{name}.pgdl")), {
                shipped::overrides_of(name)
            })
            .expect("builds");
        let rebuilt = back
            .mock_pipeline()
            .expect("a mock payload")
            .expect("builds");
        assert_eq!(rebuilt, direct, "{name}");
        assert_eq!(back.interface(), &direct.interface);
        assert_eq!(back.interface_text(), direct.interface.to_text());
    }
}

#[test]
fn geometry_of_gravity_and_sph() {
    let g = build("gravity_g5", &BuildOptions::default()).geometry();
    // j: xj[3] fix(32) + mj log(17): 4 words; i: xi[3] + eps2: 4; results: 4 x fix(64).
    assert_eq!(
        g,
        Geometry {
            npipe: 16,
            nvmp: 1,
            jmem_depth: limits::JMEM_MAX_DEPTH,
            jwords: 4,
            iwords: 4,
            fwords: 4,
        }
    );
    let s = build("sph_density", &BuildOptions::default());
    assert_eq!(s.geometry().npipe, 2);
    let mock = s.mock().expect("mock payload");
    assert_eq!(mock.overrides, vec![("NMAN".to_owned(), "16".to_owned())]);
    // The mantissa really is 16 bits in the interface.
    assert!(
        s.interface_text().contains("float(8, 16)"),
        "{}",
        s.interface_text()
    );
}

#[test]
fn design_ids_are_deterministic_and_distinct() {
    let a = build("gravity_g5", &BuildOptions::default()).design_id();
    let b = build("gravity_g5", &BuildOptions::default()).design_id();
    assert_eq!(a, b);
    let ids: Vec<u64> = SHIPPED
        .iter()
        .map(|n| build(n, &BuildOptions::default()).design_id())
        .collect();
    for (i, x) in ids.iter().enumerate() {
        assert!(!ids[..i].contains(x), "design id {x:#x} repeats");
    }
    let wide = Bitstream::from_pipeline(
        "sph_density",
        &source("sph_density"),
        &[("NMAN", "20")],
        &BuildOptions::default(),
    )
    .expect("builds");
    assert_ne!(
        wide.design_id(),
        ids[3],
        "another mantissa must give another id"
    );
    let given = build(
        "gravity_g5",
        &BuildOptions {
            design_id: Some(0x1234_5678_1abc_def0),
            ..BuildOptions::default()
        },
    );
    let back = Bitstream::parse(&given.to_bytes().expect("writes")).expect("parses");
    assert_eq!(back.design_id(), 0x1234_5678_1abc_def0);
}

#[test]
fn round_trip_with_a_xilinx_payload() {
    let opts = BuildOptions {
        xilinx: Some(bioler3_bit()),
        ..BuildOptions::default()
    };
    let b = build("gravity_g5", &opts);
    let bytes = b.to_bytes().expect("writes");
    let back = Bitstream::parse(&bytes).expect("parses");
    assert_eq!(back, b);
    assert_eq!(back.to_bytes().expect("writes"), bytes);
    assert_eq!(back.payloads()[1].target(), Target::Xilinx);
    let bit = back.xilinx().expect("a xilinx payload").expect("parses");
    assert_eq!(bit.part, BIOLER3_PART);
    assert_eq!(bit.payload.len(), 64);
    assert_eq!(back.xilinx_bytes(), Some(bioler3_bit().as_slice()));
}

#[test]
fn flipped_byte_anywhere() {
    let good = g5_bytes();
    for at in 0..good.len() {
        let mut b = good.clone();
        b[at] ^= 0x20;
        let e = refused(&b);
        match at {
            0..8 => assert_eq!(e, PgbError::BadMagic, "byte {at}"),
            8..10 => assert!(matches!(e, PgbError::UnknownVersion { .. }), "{at}: {e}"),
            10..12 => assert!(matches!(e, PgbError::UnknownFlags { .. }), "{at}: {e}"),
            12..20 => assert!(
                matches!(
                    e,
                    PgbError::Truncated { .. } | PgbError::TrailingBytes { .. }
                ),
                "{at}: {e}"
            ),
            _ => {
                assert!(matches!(e, PgbError::ChecksumMismatch { .. }), "{at}: {e}");
                assert!(e.to_string().contains("checksum mismatch"), "{e}");
                assert!(e.to_string().contains("corrupt"), "{e}");
            }
        }
    }
}

#[test]
fn truncated_at_every_offset() {
    let good = g5_bytes();
    let l = layout(&good);
    for cut in 0..good.len() {
        let e = refused(&good[..cut]);
        let PgbError::Truncated {
            field,
            offset,
            len,
            declared,
            ..
        } = e
        else {
            panic!("cut at {cut}: {e}");
        };
        assert_eq!(len, cut);
        assert!(offset <= cut, "cut at {cut}: {e}");
        let expected = match cut {
            0..8 => "magic",
            8..10 => "format version",
            10..12 => "flags",
            12..20 => "file length",
            c if c < l.part + 4 => "FPGA part length",
            c if c < l.name => "FPGA part",
            c if c >= l.npipe && c < l.npipe + 4 => "npipe",
            c if c >= l.interface + 4 && c < l.payload_count => "interface text",
            c if c >= l.checksum => "SHA-256 checksum",
            _ => continue,
        };
        assert_eq!(field, expected, "cut at {cut}: {e}");
        if cut >= 20 {
            assert_eq!(declared, good.len() as u64);
            let msg = e.to_string();
            assert!(msg.starts_with("truncated .pgb file"), "{msg}");
            assert!(msg.contains(&format!("the file is {cut} bytes")), "{msg}");
        }
    }
    // The message of one of them, whole (docs/bitstream-format.md quotes it).
    assert_eq!(l.npipe, 57);
    let e = refused(&good[..l.npipe + 2]);
    assert_eq!(
        e.to_string(),
        format!(
            "truncated .pgb file: it ends in the npipe at byte {} (4 bytes needed, 2 left; \
             the file is {} bytes, its length field says {})",
            l.npipe,
            l.npipe + 2,
            good.len()
        )
    );
}

#[test]
fn trailing_and_extra_bytes() {
    let mut b = g5_bytes();
    b.push(0);
    assert!(matches!(refused(&b), PgbError::TrailingBytes { .. }));
    assert!(refused(&b).to_string().contains("trailing garbage"));
    // Bytes between the last payload and the checksum, with a valid checksum.
    let mut b = g5_bytes();
    let at = b.len() - 32;
    b.splice(at..at, [1, 2, 3]);
    reseal(&mut b);
    let e = refused(&b);
    assert_eq!(
        e,
        PgbError::ExtraBytes {
            offset: at,
            extra: 3
        }
    );
}

#[test]
fn wrong_magic() {
    for bad in [
        &b"GIF89a........................"[..],
        b"",
        b"\x89PNG\r\n\x1a\n",
    ] {
        let e = refused(bad);
        if bad.is_empty() {
            // An empty file is a truncated one.
            assert!(
                matches!(e, PgbError::Truncated { field: "magic", .. }),
                "{e}"
            );
            continue;
        }
        assert_eq!(e, PgbError::BadMagic);
        assert!(
            e.to_string()
                .starts_with("not a progrape bitstream container")
        );
    }
    // A .bit file given where a container is expected.
    assert_eq!(refused(&bioler3_bit()), PgbError::BadMagic);
}

#[test]
fn unknown_version() {
    let mut b = g5_bytes();
    b[8..10].copy_from_slice(&99u16.to_le_bytes());
    let e = refused(&b);
    assert_eq!(
        e,
        PgbError::UnknownVersion {
            found: 99,
            supported: 2
        }
    );
    let msg = e.to_string();
    assert!(msg.contains("format version 99"), "{msg}");
    assert!(msg.contains("reads only versions 1 to 2"), "{msg}");
    // Version 0 and 3 are refused too, and so is a version 1 file relabelled 2 (its
    // payload count is then read as the host program's length).
    for v in [0u16, 3] {
        let mut b = g5_bytes();
        b[8..10].copy_from_slice(&v.to_le_bytes());
        assert!(
            matches!(refused(&b), PgbError::UnknownVersion { found, .. } if found == v),
            "version {v}"
        );
    }
    let mut b = g5_bytes();
    b[8..10].copy_from_slice(&2u16.to_le_bytes());
    reseal(&mut b);
    let e = refused(&b);
    assert!(matches!(e, PgbError::Truncated { .. }), "{e}");
    let mut b = g5_bytes();
    b[10] = 1;
    assert_eq!(refused(&b), PgbError::UnknownFlags { found: 1 });
}

#[test]
fn another_fpga_part() {
    let opts = BuildOptions {
        part: "2vp50ff1152".to_owned(),
        ..BuildOptions::default()
    };
    let bytes = build("gravity_g5", &opts).to_bytes().expect("writes");
    let e = refused(&bytes);
    assert_eq!(
        e,
        PgbError::WrongPart {
            found: "2vp50ff1152".into(),
            expected: BIOLER3_PART.into()
        }
    );
    assert!(e.to_string().contains("rebuild it for 2vp70ff1517"), "{e}");
    // The target's part as a user writes it matches, speed grade and all.
    let back = Bitstream::parse_for_part(&bytes, "XC2VP50-6FF1152").expect("same part");
    assert_eq!(back.part(), "2vp50ff1152");
    assert!(Bitstream::parse_for_part(&g5_bytes(), "XC2VP70-5FF1517").is_ok());
}

#[test]
fn too_many_pipelines() {
    // From PGDL: 300 pipelines.
    let src = source("gravity_g5").replace("/NPIPE 16;", "/NPIPE 300;");
    let e = Bitstream::from_pipeline("gravity_g5", &src, &[], &BuildOptions::default())
        .expect_err("300 pipelines do not fit");
    assert_eq!(
        e,
        PgbError::TooManySlots {
            npipe: 300,
            nvmp: 1,
            slots: 300,
            max: 256
        }
    );
    let msg = e.to_string();
    assert!(msg.contains("300 slots, but a chip has 256"), "{msg}");
    // 16 pipelines x 17 virtual pipelines.
    let src = source("gravity_g5").replace("/NVMP 1;", "/NVMP 17;");
    let e = Bitstream::from_pipeline("gravity_g5", &src, &[], &BuildOptions::default())
        .expect_err("272 slots do not fit");
    assert!(
        matches!(e, PgbError::TooManySlots { slots: 272, .. }),
        "{e}"
    );
    // In a file: the header says 300 pipelines (checksum made valid again).
    let mut b = g5_bytes();
    let l = layout(&b);
    put_u32(&mut b, l.npipe, 300);
    reseal(&mut b);
    assert!(matches!(
        refused(&b),
        PgbError::TooManySlots { npipe: 300, .. }
    ));
    // nvmp x npipe past u32.
    let mut b = g5_bytes();
    put_u32(&mut b, l.npipe, u32::MAX);
    put_u32(&mut b, l.nvmp, u32::MAX);
    reseal(&mut b);
    assert!(matches!(refused(&b), PgbError::TooManySlots { .. }));
}

#[test]
fn too_many_words_and_too_deep() {
    let good = g5_bytes();
    let l = layout(&good);
    for (at, v, limit) in [
        (l.jwords, 17, "JDIM"),
        (l.iwords, 17, "IDIM"),
        (l.fwords, 9, "FDIM"),
    ] {
        let mut b = good.clone();
        put_u32(&mut b, at, v);
        reseal(&mut b);
        let e = refused(&b);
        assert!(
            matches!(e, PgbError::TooManyWords { words, limit: lim, .. } if words == v && lim == limit),
            "{e}"
        );
        assert!(e.to_string().contains(&format!("at most {}", v - 1)), "{e}");
    }
    let mut b = good.clone();
    put_u32(&mut b, l.jmem_depth, 16385);
    reseal(&mut b);
    assert_eq!(
        refused(&b),
        PgbError::JmemTooDeep {
            depth: 16385,
            max: 16384
        }
    );
    let e = Bitstream::from_pipeline(
        "gravity_g5",
        &source("gravity_g5"),
        &[],
        &BuildOptions {
            jmem_depth: 20000,
            ..BuildOptions::default()
        },
    )
    .expect_err("too deep");
    assert!(
        e.to_string().contains("at most 16384 (JMEM_MAX_DEPTH)"),
        "{e}"
    );
    // Zero fields.
    for at in [l.npipe, l.jmem_depth, l.fwords] {
        let mut b = good.clone();
        put_u32(&mut b, at, 0);
        reseal(&mut b);
        assert!(matches!(refused(&b), PgbError::ZeroGeometry { .. }));
    }
    // A word count that fits the board but not the interface.
    let mut b = good.clone();
    put_u32(&mut b, l.jwords, 5);
    reseal(&mut b);
    let e = refused(&b);
    assert_eq!(
        e,
        PgbError::HeaderMismatch {
            field: "jwords",
            header: "5".into(),
            interface: "4".into()
        }
    );
}

#[test]
fn bad_interface_text() {
    let good = g5_bytes();
    let l = layout(&good);
    let mut b = good.clone();
    replace(
        &mut b,
        l.interface,
        b"pgr-interface\t1",
        b"pgr-interface\t2",
    );
    reseal(&mut b);
    let e = refused(&b);
    let PgbError::BadInterface { source } = &e else {
        panic!("{e}");
    };
    assert_eq!(source.line, 1);
    assert!(
        e.to_string()
            .contains("interface text in the header is malformed")
    );
    assert!(chain(&e).contains("pgr-interface<TAB>1"), "{}", chain(&e));
    // A format that does not parse, further down.
    let mut b = good.clone();
    replace(&mut b, l.interface, b"fix(32)", b"fox(32)");
    reseal(&mut b);
    assert!(matches!(refused(&b), PgbError::BadInterface { .. }));
    // Parses, but another pipeline name than the header's.
    let mut b = good;
    replace(
        &mut b,
        l.interface,
        b"name\tgravity_g5",
        b"name\tgravity_g6",
    );
    reseal(&mut b);
    assert!(matches!(
        refused(&b),
        PgbError::HeaderMismatch {
            field: "pipeline name",
            ..
        }
    ));
}

#[test]
fn unknown_duplicate_and_missing_payloads() {
    let good = g5_bytes();
    let l = layout(&good);
    let mut b = good.clone();
    replace(&mut b, l.first_payload, b"mock", b"fpga");
    reseal(&mut b);
    let e = refused(&b);
    assert_eq!(
        e,
        PgbError::UnknownTarget {
            index: 0,
            target: "fpga".into()
        }
    );
    assert!(e.to_string().contains("known: \"mock\", \"xilinx\""), "{e}");
    // The mock payload twice.
    let mut b = good.clone();
    let payload = b[l.first_payload..l.checksum].to_vec();
    b.splice(l.checksum..l.checksum, payload);
    put_u32(&mut b, l.payload_count, 2);
    reseal(&mut b);
    assert_eq!(refused(&b), PgbError::DuplicateTarget { target: "mock" });
    // No payload.
    let mut b = good[..l.first_payload].to_vec();
    put_u32(&mut b, l.payload_count, 0);
    b.extend_from_slice(&[0; 32]);
    reseal(&mut b);
    assert_eq!(refused(&b), PgbError::NoPayload);
    // A count larger than the payloads there are: a structural truncation.
    let mut b = good;
    put_u32(&mut b, l.payload_count, 1000);
    reseal(&mut b);
    assert!(matches!(
        refused(&b),
        PgbError::Truncated {
            field: "payload target length",
            ..
        }
    ));
}

#[test]
fn mock_payload_that_disagrees_or_does_not_build() {
    let good = g5_bytes();
    let l = layout(&good);
    let mut b = good.clone();
    replace(&mut b, l.first_payload, b"/NPIPE 16;", b"/NPIPE 15;");
    reseal(&mut b);
    let e = refused(&b);
    assert_eq!(e, PgbError::MockInterfaceMismatch { line: 3 });
    let mut b = good.clone();
    replace(&mut b, l.first_payload, b"/NPIPE 16;", b"/NPIPE ??;");
    reseal(&mut b);
    let e = refused(&b);
    assert!(matches!(e, PgbError::MockBuild { .. }), "{e}");
    assert!(chain(&e).contains("gravity_g5.pgdl:"), "{}", chain(&e));
    // Non-UTF-8 in the source.
    let mut b = good.clone();
    replace(&mut b, l.first_payload, b"/NPIPE", b"\xff\xfePIPE");
    reseal(&mut b);
    assert!(matches!(
        refused(&b),
        PgbError::NonUtf8 {
            field: "mock PGDL source",
            ..
        }
    ));
    // A bad override is refused when building.
    let e = Bitstream::from_pipeline(
        "gravity_g5",
        &source("gravity_g5"),
        &[("NPOS", "\"")],
        &BuildOptions::default(),
    )
    .expect_err("a bad macro value");
    assert!(matches!(e, PgbError::MockBuild { .. }), "{e}");
}

#[test]
fn xilinx_payload_refusals() {
    let with = |bit: Vec<u8>| {
        Bitstream::from_pipeline(
            "gravity_g5",
            &source("gravity_g5"),
            &[],
            &BuildOptions {
                xilinx: Some(bit),
                ..BuildOptions::default()
            },
        )
    };
    // Not a .bit at all.
    let e = with(b"not a bit file".to_vec()).expect_err("garbage");
    assert_eq!(
        e,
        PgbError::Xilinx {
            index: 1,
            source: XilinxError::BadMagic
        }
    );
    assert!(
        chain(&e).contains("not a Xilinx .bit file"),
        "{}",
        chain(&e)
    );
    // A truncated .bit.
    let mut bit = bioler3_bit();
    bit.pop();
    let e = with(bit).expect_err("truncated");
    assert!(
        matches!(
            e,
            PgbError::Xilinx {
                source: XilinxError::PayloadLengthMismatch { .. },
                ..
            }
        ),
        "{e}"
    );
    // Another part.
    let e = with(bit_file("2vp50ff1152", 64)).expect_err("another part");
    assert_eq!(
        e,
        PgbError::XilinxWrongPart {
            found: "2vp50ff1152".into(),
            expected: BIOLER3_PART.into()
        }
    );
    assert!(e.to_string().contains("built for another FPGA"), "{e}");
    // The speed grade spelled in the .bit is fine.
    assert!(with(bit_file("xc2vp70-5ff1517", 64)).is_ok());
    // Data not in whole words.
    let e = with(bit_file(BIOLER3_PART, 63)).expect_err("63 bytes");
    assert_eq!(e, PgbError::XilinxNotWords { len: 63 });
    // And in a file: the .bit's part renamed after the container was made.
    let b = with(bioler3_bit()).expect("builds");
    let mut bytes = b.to_bytes().expect("writes");
    let l = layout(&bytes);
    replace(
        &mut bytes,
        l.first_payload,
        b"2vp70ff1517\0",
        b"2vp30ff1517\0",
    );
    reseal(&mut bytes);
    assert!(matches!(refused(&bytes), PgbError::XilinxWrongPart { .. }));
}

#[test]
fn other_header_refusals() {
    let good = g5_bytes();
    let l = layout(&good);
    let mut b = good.clone();
    b[l.design_id..l.design_id + 8].fill(0);
    reseal(&mut b);
    assert_eq!(refused(&b), PgbError::ZeroDesignId);
    let mut b = good.clone();
    b[l.design_id..l.design_id + 8].copy_from_slice(&0x0000_0001_8000_0000u64.to_le_bytes());
    reseal(&mut b);
    assert_eq!(
        refused(&b),
        PgbError::DesignIdOutOfRange {
            id: 0x0000_0001_8000_0000,
            mask: limits::DESIGN_ID_MASK
        }
    );
    for name in SHIPPED {
        let id = build(name, &BuildOptions::default()).design_id();
        assert_eq!(
            id & !limits::DESIGN_ID_MASK,
            0,
            "{name}: id {id:#x} outside the mask"
        );
    }
    let mut b = good.clone();
    b[l.part + 4] = 0xFF;
    reseal(&mut b);
    assert_eq!(
        refused(&b),
        PgbError::NonUtf8 {
            field: "FPGA part",
            offset: l.part + 4
        }
    );
    // A length field past the file.
    let mut b = good;
    put_u32(&mut b, l.interface, u32::MAX);
    reseal(&mut b);
    assert!(matches!(
        refused(&b),
        PgbError::Truncated {
            field: "interface text",
            ..
        }
    ));
}

#[test]
fn payload_accessors() {
    let b = build(
        "gravity_g5",
        &BuildOptions {
            xilinx: Some(bioler3_bit()),
            ..BuildOptions::default()
        },
    );
    let targets: Vec<Target> = b.payloads().iter().map(Payload::target).collect();
    assert_eq!(targets, [Target::Mock, Target::Xilinx]);
    assert_eq!(Target::from_name("xilinx"), Some(Target::Xilinx));
    assert_eq!(Target::from_name("Xilinx"), None);
    assert_eq!(pgb::MAGIC, *b"\x89PGB\r\n\x1a\n");
}

#[test]
fn limits_agree_with_the_driver_register_map() {
    use progrape_driver::regs;
    assert_eq!(
        limits::MAX_SLOTS_PER_CHIP as usize,
        regs::MAX_SLOTS_PER_CHIP
    );
    assert_eq!(limits::JDIM as usize, regs::JDIM);
    assert_eq!(limits::IDIM as usize, regs::IDIM);
    assert_eq!(limits::FDIM as usize, regs::FDIM);
    assert_eq!(limits::JMEM_MAX_DEPTH as usize, regs::JMEM_MAX_DEPTH);
    assert_eq!(limits::DESIGN_ID_MASK, regs::DESIGN_ID_MASK);
    // Every shipped geometry is one the driver accepts from the board.
    for name in SHIPPED {
        let g = build(name, &BuildOptions::default()).geometry();
        regs::ChipGeometry::new(
            g.npipe as usize,
            g.nvmp as usize,
            g.jmem_depth as usize,
            g.jwords as usize,
            g.iwords as usize,
            g.fwords as usize,
        )
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    }
}

#[test]
fn version_2_carries_the_host_program_without_a_mock_payload() {
    let bytes = g5_board_bytes();
    assert_eq!(&bytes[8..10], &2u16.to_le_bytes());
    let b = Bitstream::parse(&bytes).unwrap_or_else(|e| panic!("{}", chain(&e)));
    assert_eq!(b.version(), pgb::VERSION);
    assert_eq!(b.to_bytes().expect("writes"), bytes);
    let targets: Vec<Target> = b.payloads().iter().map(Payload::target).collect();
    assert_eq!(targets, [Target::Xilinx]);
    assert!(b.mock().is_none() && b.mock_pipeline().is_none());
    // The host program is the PGDL the mock-only container carries, and builds the same
    // pipeline; the design id (derived from it) is the same too.
    let plain = Bitstream::parse(&g5_bytes()).expect("v1");
    assert_eq!(plain.version(), pgb::VERSION_1);
    assert_eq!(plain.host_program(), plain.mock());
    assert_eq!(b.host_program(), plain.mock());
    assert_eq!(
        b.host_pipeline().expect("a host program").expect("builds"),
        plain.mock_pipeline().expect("mock").expect("builds")
    );
    assert_eq!(b.design_id(), plain.design_id());
    assert_eq!(b.interface_text(), plain.interface_text());
    // The layout of the spec: the section right after the interface text.
    let l = layout(&bytes);
    let h = l.host_program.expect("a version 2 layout");
    let mut prog = Vec::new();
    prog.extend_from_slice(&0u32.to_le_bytes());
    let src = source("gravity_g5");
    prog.extend_from_slice(&(src.len() as u32).to_le_bytes());
    prog.extend_from_slice(src.as_bytes());
    assert_eq!(&bytes[h..h + 4], &(prog.len() as u32).to_le_bytes());
    assert_eq!(&bytes[h + 4..l.payload_count], &prog[..]);

    // With the mock payload as well: both programs, equal, in a version 2 file.
    let both = build(
        "gravity_g5",
        &BuildOptions {
            xilinx: Some(bioler3_bit()),
            ..BuildOptions::default()
        },
    );
    assert_eq!(both.version(), 2);
    assert_eq!(both.host_program(), both.mock());
    // No payload at all is refused when building.
    let none = Bitstream::from_pipeline(
        "gravity_g5",
        &source("gravity_g5"),
        &[],
        &BuildOptions {
            mock: false,
            ..BuildOptions::default()
        },
    )
    .expect_err("nothing to load");
    assert_eq!(none, PgbError::NoPayload);
}

#[test]
fn version_2_truncated_and_corrupt_host_programs() {
    let good = g5_board_bytes();
    let l = layout(&good);
    let h = l.host_program.expect("v2");
    for cut in 20..good.len() {
        let PgbError::Truncated { field, .. } = refused(&good[..cut]) else {
            panic!("cut at {cut}");
        };
        let expected = match cut {
            c if c >= h && c < h + 4 => "host program length",
            c if c >= h + 4 && c < l.payload_count => "host program",
            c if c >= l.payload_count && c < l.payload_count + 4 => "payload count",
            _ => continue,
        };
        assert_eq!(field, expected, "cut at {cut}");
    }
    // The host program builds another interface.
    let mut b = good.clone();
    replace(&mut b, h, b"/NPIPE 16;", b"/NPIPE 15;");
    reseal(&mut b);
    assert_eq!(refused(&b), PgbError::HostInterfaceMismatch { line: 3 });
    assert!(refused(&b).to_string().contains("host program"));
    // It does not build.
    let mut b = good.clone();
    replace(&mut b, h, b"/NPIPE 16;", b"/NPIPE ??;");
    reseal(&mut b);
    assert!(matches!(refused(&b), PgbError::MockBuild { .. }));
    // Not UTF-8.
    let mut b = good.clone();
    replace(&mut b, h, b"/NPIPE", b"\xff\xfePIPE");
    reseal(&mut b);
    assert!(matches!(
        refused(&b),
        PgbError::NonUtf8 {
            field: "host PGDL source",
            ..
        }
    ));
    // Bytes after its source: the section one byte longer than its program.
    let mut b = good.clone();
    let n = u32::from_le_bytes(b[h..h + 4].try_into().expect("4 bytes"));
    put_u32(&mut b, h, n + 1);
    b.insert(l.payload_count, b'\n');
    reseal(&mut b);
    assert_eq!(
        refused(&b),
        PgbError::HostTrailing {
            offset: l.payload_count,
            extra: 1
        }
    );
    // A section that claims more than the file holds.
    let mut b = good.clone();
    put_u32(&mut b, h, u32::MAX);
    reseal(&mut b);
    assert!(matches!(
        refused(&b),
        PgbError::Truncated {
            field: "host program",
            ..
        }
    ));
    // A mock payload that is another program than the host's (a comment changed: the
    // same interface, so only the comparison catches it).
    let both = build(
        "gravity_g5",
        &BuildOptions {
            xilinx: Some(bioler3_bit()),
            ..BuildOptions::default()
        },
    )
    .to_bytes()
    .expect("writes");
    let lb = layout(&both);
    let mut b = both.clone();
    replace(
        &mut b,
        lb.first_payload,
        b"// gravity_g5:",
        b"// GRAVITY_G5:",
    );
    reseal(&mut b);
    assert_eq!(refused(&b), PgbError::ProgramMismatch);
    // A flipped byte anywhere in a version 2 file is still caught by the checksum.
    for at in 20..good.len() {
        let mut b = good.clone();
        b[at] ^= 0x20;
        assert!(
            matches!(refused(&b), PgbError::ChecksumMismatch { .. }),
            "byte {at}"
        );
    }
}

#[test]
fn the_version_2_fuzz_seed_is_a_valid_board_container() {
    // fuzz/seeds/pgb/gravity_f32_board.pgb starts the `pgb` fuzz target at a version 2
    // file (host program, Xilinx payload, no mock payload).
    let path = format!(
        "{}/../fuzz/seeds/pgb/gravity_f32_board.pgb",
        env!("CARGO_MANIFEST_DIR")
    );
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let b = Bitstream::parse(&bytes).unwrap_or_else(|e| panic!("{path}: {}", chain(&e)));
    assert_eq!(b.version(), 2);
    assert!(b.mock().is_none() && b.host_program().is_some() && b.xilinx().is_some());
}
