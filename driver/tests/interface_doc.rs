//! The register map and the DMA block format of `regs` checked against the interface text,
//! `docs/bioler3-interface.md`, read as a document: the BAR0 table of section 3 (offset,
//! name, access of every register, and no register missing on either side), the list of
//! registers that may read all ones (section 2), and the block header table of section 6
//! (every field written where the table puts it). The mock device decodes registers with
//! the driver's own code, so without this an offset error in `regs.rs` would be invisible.

use std::collections::BTreeSet;

use progrape_driver::regs::{
    self, Access, ChipReg, DMA_BLOCK_MAGIC, NCHIP, Reg, parse_dma_block, write_dma_block,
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
