//! The register map and the DMA block format of `regs` checked against the interface text,
//! `docs/bioler3-interface.md`, read as a document: the BAR0 table of section 3 (offset,
//! name, access of every register, and no register missing on either side), the list of
//! registers that may read all ones (section 2), and the block header table of section 6
//! (every field written where the table puts it). The driver and the mock device both
//! decode registers with this crate's code, so without this an offset error in it would be
//! invisible.

use std::collections::BTreeSet;

use progrape_iface::{
    self as regs, Access, ChipReg, DMA_BLOCK_MAGIC, NCHIP, Reg, parse_dma_block, write_dma_block,
};

const DOC: &str = include_str!("../../docs/bioler3-interface.md");

/// The lines of the first table after the heading that starts with `heading`.
fn table_after(heading: &str) -> Vec<Vec<String>> {
    let start = DOC
        .lines()
        .position(|l| l.starts_with(heading))
        .unwrap_or_else(|| panic!("no heading `{heading}` in the interface text"));
    DOC.lines()
        .skip(start + 1)
        .skip_while(|l| !l.starts_with('|'))
        .take_while(|l| l.starts_with('|'))
        .skip(2) // header and separator
        .map(|l| {
            l.trim()
                .trim_matches('|')
                .split('|')
                .map(|c| c.trim().to_string())
                .collect()
        })
        .collect()
}

fn hex(text: &str) -> u32 {
    let t = text.trim();
    u32::from_str_radix(t.trim_start_matches("0x").replace('_', "").as_str(), 16)
        .unwrap_or_else(|_| panic!("`{text}` is not a hex number"))
}

fn access(text: &str) -> Access {
    match text {
        "RO" => Access::ReadOnly,
        "RW" => Access::ReadWrite,
        "WO" => Access::WriteOnly,
        "W1C" => Access::Write1Clear,
        other => panic!("unknown access `{other}`"),
    }
}

/// `(offset, name, chip, access)` of every register the BAR0 table lists.
fn documented_registers() -> Vec<(u32, String, Option<usize>, Access)> {
    let mut out = Vec::new();
    for row in table_after("## 3. BAR0 registers") {
        let (off, name, acc) = (&row[0], row[1].trim_matches('`'), access(&row[2]));
        if let Some((base, stride)) = off.split_once('+') {
            // `0x104 + 0x10 c`: one register per chip.
            let stride = stride.trim().trim_end_matches('c').trim();
            let name = name
                .strip_suffix("[c]")
                .unwrap_or_else(|| panic!("per-chip row without [c]: {name}"));
            for c in 0..NCHIP {
                let at = hex(base) + hex(stride) * c as u32;
                out.push((at, name.to_string(), Some(c), acc));
            }
        } else if let Some((lo, hi)) = off.split_once('/') {
            // `0x210 / 0x214` with `RUN_CYCLES_LO/HI`.
            let stem = name
                .strip_suffix("_LO/HI")
                .unwrap_or_else(|| panic!("paired row not named _LO/HI: {name}"));
            out.push((hex(lo), format!("{stem}_LO"), None, acc));
            out.push((hex(hi), format!("{stem}_HI"), None, acc));
        } else {
            out.push((hex(off), name.to_string(), None, acc));
        }
    }
    out
}

/// Every register of `regs`: the board-wide ones and each kind per chip.
fn code_registers() -> Vec<Reg> {
    let mut all: Vec<Reg> = Reg::FIXED.to_vec();
    for k in ChipReg::ALL {
        for c in 0..NCHIP {
            all.push(k.of(c).expect("chip in range"));
        }
    }
    all
}

#[test]
fn every_documented_register_is_where_the_text_says_with_its_access() {
    let doc = documented_registers();
    assert!(doc.len() > 60, "only {} rows read", doc.len());
    for (off, name, chip, acc) in &doc {
        let reg = Reg::decode(*off)
            .unwrap_or_else(|| panic!("{name} at {off:#x}: no register there in regs"));
        assert_eq!(reg.name(), name, "the register at {off:#x}");
        assert_eq!(reg.chip(), *chip, "{name} at {off:#x}");
        assert_eq!(reg.access(), Some(*acc), "{name} at {off:#x}");
    }
    let documented: BTreeSet<u32> = doc.iter().map(|d| d.0).collect();
    let coded: BTreeSet<u32> = code_registers().iter().map(|r| r.offset()).collect();
    assert_eq!(
        coded.difference(&documented).collect::<Vec<_>>(),
        Vec::<&u32>::new(),
        "registers of regs the text does not list"
    );
    assert_eq!(documented, coded);
}

#[test]
fn the_per_chip_constructors_agree_with_their_kinds() {
    type Make = fn(usize) -> Result<Reg, regs::RegError>;
    let named: [(ChipReg, Make); 14] = [
        (ChipReg::CfgCtrl, Reg::cfg_ctrl),
        (ChipReg::CfgStatus, Reg::cfg_status),
        (ChipReg::CfgData, Reg::cfg_data),
        (ChipReg::CfgCount, Reg::cfg_count),
        (ChipReg::DesignIdLo, Reg::design_id_lo),
        (ChipReg::DesignIdHi, Reg::design_id_hi),
        (ChipReg::Npipe, Reg::npipe),
        (ChipReg::Nvmp, Reg::nvmp),
        (ChipReg::JmemDepth, Reg::jmem_depth),
        (ChipReg::Jwords, Reg::jwords),
        (ChipReg::Iwords, Reg::iwords),
        (ChipReg::Fwords, Reg::fwords),
        (ChipReg::Nj, Reg::nj),
        (ChipReg::Ni, Reg::ni),
    ];
    for (kind, make) in named {
        for c in 0..NCHIP {
            let reg = make(c).expect("chip");
            assert_eq!(reg.chip_reg(), Some((kind, c)), "{reg}");
            assert_eq!(kind.of(c).ok(), Some(reg));
        }
        assert!(make(NCHIP).is_err());
    }
}

#[test]
fn the_registers_that_may_read_all_ones_are_the_texts() {
    let start = DOC
        .find("the data registers that read back what the host wrote or count freely:")
        .expect("the list in section 2");
    let end = start
        + DOC[start..]
            .find("(`Reg::may_read_all_ones`)")
            .expect("end of the list");
    let text = &DOC[start..end];
    let mut names: BTreeSet<String> = BTreeSet::new();
    for piece in text.split('`').skip(1).step_by(2) {
        names.insert(piece.trim_end_matches("[c]").to_string());
    }
    let coded: BTreeSet<String> = code_registers()
        .into_iter()
        .filter(|r| r.may_read_all_ones())
        .map(|r| r.name().to_string())
        .collect();
    assert_eq!(coded, names);
    for reg in code_registers() {
        assert_eq!(
            reg.reads_vanished(0xFFFF_FFFF),
            !names.contains(reg.name()),
            "{reg}"
        );
    }
}

#[test]
fn the_block_fields_are_where_the_header_table_puts_them() {
    let rows = table_after("## 6. The DMA result block");
    let field = |name: &str| -> (String, String, String) {
        let r = rows
            .iter()
            .find(|r| r[2] == name)
            .unwrap_or_else(|| panic!("no `{name}` row in the block table"));
        (r[0].clone(), r[1].clone(), r[3].clone())
    };
    let fixed = |name: &str| -> usize {
        let (off, size, _) = field(name);
        assert_eq!(size, "4", "{name}");
        off.parse()
            .unwrap_or_else(|_| panic!("offset of {name}: {off}"))
    };
    let magic_in_text = |name: &str| -> u32 {
        let content = field(name).2;
        let lit = content
            .split('`')
            .nth(1)
            .unwrap_or_else(|| panic!("no literal in {name}"));
        hex(lit)
    };
    let payload: Vec<u64> = vec![0x0102_0304_0506_0708, 0x1112_1314_1516_1718, 0x2122];
    let w = payload.len();
    let mut buf = vec![0u8; regs::dma_block_len(w)];
    let (seq, status, results) = (0x00C0_FFEE, regs::PipeStatus::DONE.bits(), 3);
    write_dma_block(&mut buf, seq, status, results, &payload).expect("fits");
    let at = |off: usize| u32::from_le_bytes([buf[off], buf[off + 1], buf[off + 2], buf[off + 3]]);
    assert_eq!(at(fixed("magic")), magic_in_text("magic"));
    assert_eq!(magic_in_text("magic"), DMA_BLOCK_MAGIC);
    assert_eq!(at(fixed("seq")), seq);
    assert_eq!(at(fixed("words")), w as u32);
    assert_eq!(at(fixed("status")), status);
    assert_eq!(at(fixed("results")), results);
    let (poff, psize, _) = field("payload");
    assert_eq!(psize, "8 W");
    let poff: usize = poff.parse().expect("payload offset");
    for (k, p) in payload.iter().enumerate() {
        assert_eq!(&buf[poff + 8 * k..poff + 8 * k + 8], &p.to_le_bytes());
    }
    // `24 + 8 W` and `28 + 8 W`.
    let after = |name: &str| -> usize {
        let (off, _, _) = field(name);
        let base: usize = off
            .split('+')
            .next()
            .and_then(|b| b.trim().parse().ok())
            .unwrap_or_else(|| panic!("offset of {name}: {off}"));
        base + 8 * w
    };
    assert_eq!(at(after("trailer seq")), seq);
    assert_eq!(at(after("trailer magic")), magic_in_text("trailer magic"));
    assert_eq!(buf.len(), after("trailer magic") + 4, "`32 + 8 W` bytes");
    // The CRC covers bytes 0..20 then the payload, as the crc row says.
    let crc_row = field("crc").2;
    assert!(
        crc_row.contains("bytes 0..20 followed by the payload"),
        "{crc_row}"
    );
    let mut covered = buf[..20].to_vec();
    covered.extend_from_slice(&buf[poff..poff + 8 * w]);
    assert_eq!(at(fixed("crc")), regs::crc32c_reference(&covered));
    assert!(parse_dma_block(&buf, seq, w as u32).is_ok());
}

/// The row of the first table after `heading` whose first cell is `key`.
fn row(heading: &str, key: &str) -> Vec<String> {
    table_after(heading)
        .into_iter()
        .find(|r| r[0].trim_matches('`') == key)
        .unwrap_or_else(|| panic!("no row `{key}` in the table after `{heading}`"))
}

/// The text between `start` and the next `end` in the interface text.
fn between<'a>(start: &str, end: &str) -> &'a str {
    let from = DOC
        .find(start)
        .unwrap_or_else(|| panic!("`{start}` not in the interface text"));
    let rest = &DOC[from + start.len()..];
    &rest[..rest.find(end).unwrap_or(rest.len())]
}

/// A size written as `4 KiB`, `2 MiB`, `64 KiB`.
fn size(text: &str) -> u64 {
    let (n, unit) = text.trim().split_once(' ').expect("a size with a unit");
    let n: u64 = n.parse().expect("a number");
    match unit {
        "KiB" => n << 10,
        "MiB" => n << 20,
        other => panic!("unit `{other}`"),
    }
}

#[test]
fn bar_sizes_and_windows_are_the_texts() {
    assert_eq!(size(&row("## 2. BARs", "BAR0")[1]), regs::BAR0_SIZE);
    assert_eq!(size(&row("## 2. BARs", "BAR1")[1]), regs::BAR1_SIZE);
    let bar1 = &row("## 2. BARs", "BAR1")[2];
    assert!(
        bar1.contains("packed j-memory window at 0x000000 (1 MiB)"),
        "{bar1}"
    );
    assert!(
        bar1.contains("packed i-register window at 0x100000 (64 KiB)"),
        "{bar1}"
    );
    assert_eq!(regs::JMEM_BASE, 0);
    assert_eq!(regs::JMEM_WINDOW_SIZE, 1 << 20);
    assert_eq!(regs::IREG_BASE, 0x10_0000);
    assert_eq!(regs::IREG_WINDOW_SIZE, 64 << 10);
    // Section 5's formulas, at a few points: j-memory `(j * JWORDS + w) * 4`, i-registers
    // `0x100000 + c * 0x4000 + (slot * IWORDS + w) * 4`.
    let text = between("**i-registers**, offset `", "`");
    assert_eq!(text, "0x100000 + c * 0x4000 + (slot * IWORDS[c] + w) * 4");
    assert_eq!(regs::IREG_CHIP_STRIDE, 0x4000);
    assert_eq!(
        between("**j-memory**, offset `", "`"),
        "0x000000 + (j * JWORDS + w) * 4"
    );
    for (jwords, j, w) in [(1, 0, 0), (4, 7, 3), (16, 16383, 15)] {
        assert_eq!(
            regs::jmem_packed_offset(jwords, j, w).expect("in the window"),
            ((j * jwords + w) * 4) as u64
        );
    }
    for (c, iwords, slot, w) in [(0, 1, 0, 0), (2, 3, 5, 2), (3, 16, 255, 15)] {
        assert_eq!(
            regs::ireg_packed_offset(c, iwords, slot, w).expect("in the window"),
            0x10_0000 + c as u64 * 0x4000 + ((slot * iwords + w) * 4) as u64
        );
    }
}

#[test]
fn block_lengths_magics_and_crc_vectors_are_the_texts() {
    let head = "## 6. The DMA result block";
    assert_eq!(row(head, "0")[3], "`0x4B4C4247`, the bytes `G B L K`");
    assert_eq!(DMA_BLOCK_MAGIC, 0x4B4C_4247);
    assert_eq!(
        row(head, "28 + 8 W")[3],
        "`0x444E4547`, the bytes `G E N D`"
    );
    assert_eq!(regs::DMA_TRAILER_MAGIC, 0x444E_4547);
    assert_eq!(row(head, "24")[1], "8 W");
    assert_eq!(regs::DMA_HEADER_LEN, 24);
    assert!(DOC.contains("The block is `32 + 8 W` bytes."));
    for w in [0, 1, 8, 100] {
        assert_eq!(regs::dma_block_len(w), 32 + 8 * w);
    }
    assert!(DOC.contains("(4 chips x 256 slots x 8 words)\nis 65 568 bytes"));
    assert_eq!(
        regs::dma_block_len(NCHIP * regs::MAX_SLOTS_PER_CHIP * regs::FDIM),
        65_568
    );

    // CRC-32C: the parameters and every check value of the text.
    let crc = between("**Checksum: CRC-32C**", "We chose");
    assert!(crc.contains("reflected polynomial\n`0x82F63B78`, initial value `0xFFFFFFFF`"));
    assert_eq!(regs::CRC32C_INIT, 0xFFFF_FFFF);
    let value_after = |what: &str| hex(between(what, "`").trim_start_matches([' ', '\n', '`']));
    let upto32: Vec<u8> = (0..32).collect();
    for (what, data) in [
        ("`\"123456789\"` gives `", &b"123456789"[..]),
        ("32 zero\nbytes `", &[0u8; 32][..]),
        ("32 bytes of `0xFF` `", &[0xFF; 32][..]),
        ("the bytes 0..31 `", &upto32[..]),
    ] {
        let want = value_after(what);
        assert_eq!(regs::crc32c(data), want, "{what}");
        assert_eq!(regs::crc32c_reference(data), want, "{what}");
    }
}

#[test]
fn limits_and_timings_are_the_texts() {
    let head = "## 7. Limits";
    assert!(row(head, "j-memory depth")[1].contains("at most 16 384 j-particles per chip"));
    assert_eq!(regs::JMEM_MAX_DEPTH, 16_384);
    assert!(row(head, "j-particle size")[1].starts_with("1..16 32-bit words"));
    assert_eq!(regs::JDIM, 16);
    assert!(row(head, "i-particle size")[1].starts_with("1..16 32-bit words"));
    assert_eq!(regs::IDIM, 16);
    assert!(row(head, "results per i-particle")[1].starts_with("1..8 64-bit words"));
    assert_eq!(regs::FDIM, 8);
    assert_eq!(row(head, "slots per chip")[1], "`NPIPE * NVMP` <= 256");
    assert_eq!(regs::MAX_SLOTS_PER_CHIP, 256);
    let dma = &row(head, "DMA address")[1];
    assert!(dma.starts_with("64-byte aligned, below 4 GiB"), "{dma}");
    assert!(dma.contains("its DMA mask is 32 bits"), "{dma}");
    assert_eq!(regs::DMA_ADDR_ALIGN, 64);
    assert_eq!(regs::DMA_MASK, (1 << 32) - 1);
    let len = &row(head, "DMA length")[1];
    assert!(
        len.starts_with("a multiple of 8 bytes, at most 1 MiB"),
        "{len}"
    );
    assert_eq!(regs::DMA_LEN_ALIGN, 8);
    assert_eq!(regs::DMA_MAX_LEN, 1 << 20);
    assert_eq!(
        row(head, "reset / INIT / DONE / DMA")[1],
        "at most 10 ms / 10 ms / 100 ms / 50 ms"
    );
    use std::time::Duration;
    let t = |ms| Duration::from_millis(ms);
    assert_eq!(
        [
            regs::timing::RESET_MAX,
            regs::timing::INIT_MAX,
            regs::timing::DONE_MAX,
            regs::timing::DMA_MAX
        ],
        [t(10), t(10), t(100), t(50)]
    );
    assert_eq!(row(head, "design id")[1], "non-zero, bits 31 and 63 clear");
    assert_eq!(regs::DESIGN_ID_MASK, 0x7FFF_FFFF_7FFF_FFFF);

    let head = "## 8. Timings to model";
    assert!(row(head, "PIO write, host to board, raw")[1].starts_with("220 MB/s"));
    assert_eq!(regs::timing::PIO_WRITE_BYTES_PER_S, 220e6);
    assert_eq!(
        row(head, "DMA read, board to host, 64 KiB transfers")[1],
        "about 400 MB/s"
    );
    assert_eq!(regs::timing::DMA_RATE_64K, 400e6);
    assert!(
        row(head, "DMA read, 512-byte transfers (the SPH case)")[1].starts_with("about 110 MB/s")
    );
    assert_eq!(regs::timing::DMA_RATE_512, 110e6);
    assert!(row(head, "PCI 64/66 peak")[1].starts_with("533 MB/s"));
    assert_eq!(regs::timing::PCI_PEAK_BYTES_PER_S, 533e6);
    assert_eq!(row(head, "pipeline clock")[1], "133.3 MHz");
    assert_eq!((regs::timing::PIPE_CLOCK_HZ / 1e5).round(), 1333.0);
    // The derived figures the text quotes: the DMA fit and the PIO rates by access width.
    let (t0, rate) = regs::timing::dma_model();
    assert!(DOC.contains("= 408.5 MB/s` and `t0 = 3.40 us`"));
    assert_eq!(format!("{:.1} {:.2}", rate / 1e6, t0 * 1e6), "408.5 3.40");
    assert!(DOC.contains("`64 / 220e6 - 64 / 533e6 = 170.8 ns`"));
    assert_eq!(
        format!("{:.1}", regs::timing::pio_transaction_seconds() * 1e9),
        "170.8"
    );
    assert!(DOC.contains("64-bit stores give 43 MB/s and 32-bit stores"));
    let mbs = |a| (regs::timing::pio_rate_at(a) / 1e6).round();
    assert_eq!([mbs(4), mbs(8), mbs(64)], [22.0, 43.0, 220.0]);
}
