//! Shared by the mock board's tests: a small honest test engine and a register-level
//! sequence helper. The real protocols live in the driver; these helpers only drive the
//! registers the way `docs/bioler3-interface.md` describes, so that the tests can check
//! the board.
#![allow(dead_code)]

use progrape_driver::bus::{Bar, Device, DmaBuffer};
use progrape_iface::{
    self as regs, CfgCtrl, CfgStatus, ChipGeometry, DmaBlockError, DmaCtrl, DmaStatus, PipeCtrl,
    PipeStatus, Reg,
};
use progrape_mock::{Engine, EngineError, Identity, Job, MockBoard, MockConfig, config_image};

pub const BAR0: Bar = Bar(0);
pub const BAR1: Bar = Bar(1);

/// TEST ENGINE, not an emulator: result word `f` of slot `s` is
/// `sum over j of j_word[j][f % jwords] * (i_word[s][f % iwords] + f + 1)` (wrapping), so
/// every result depends on its own i-particle, every j-particle and the word layout.
///
/// Its payload is `SUMTEST1`, the design id (u64 LE), then npipe, nvmp, depth, jwords,
/// iwords, fwords, latency and a fail flag (u32 LE each; fail = 1 makes every run fail).
#[derive(Debug, Default)]
pub struct SumTestEngine {
    fail: bool,
}

pub const SUM_MAGIC: &[u8; 8] = b"SUMTEST1";

/// The design a [`SumTestEngine`] payload describes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TestDesign {
    pub design_id: u64,
    pub npipe: u32,
    pub nvmp: u32,
    pub depth: u32,
    pub jwords: u32,
    pub iwords: u32,
    pub fwords: u32,
    pub latency: u32,
    pub fail: bool,
}

impl TestDesign {
    pub fn small() -> Self {
        TestDesign {
            design_id: 0x1234_5678_9ABC_DEF0 & 0x7FFF_FFFF_7FFF_FFFF,
            npipe: 4,
            nvmp: 2,
            depth: 64,
            jwords: 3,
            iwords: 2,
            fwords: 3,
            latency: 40,
            fail: false,
        }
    }

    pub fn payload(&self) -> Vec<u8> {
        let mut p = SUM_MAGIC.to_vec();
        p.extend_from_slice(&self.design_id.to_le_bytes());
        for v in [
            self.npipe,
            self.nvmp,
            self.depth,
            self.jwords,
            self.iwords,
            self.fwords,
            self.latency,
            u32::from(self.fail),
        ] {
            p.extend_from_slice(&v.to_le_bytes());
        }
        p
    }

    pub fn geometry(&self) -> ChipGeometry {
        ChipGeometry::new(
            self.npipe as usize,
            self.nvmp as usize,
            self.depth as usize,
            self.jwords as usize,
            self.iwords as usize,
            self.fwords as usize,
        )
        .expect("test design geometry")
    }
}

impl Engine for SumTestEngine {
    fn load(&mut self, payload: &[u8]) -> Result<Identity, EngineError> {
        let bad = |reason: &str| EngineError::BadPayload {
            reason: reason.to_string(),
        };
        if payload.len() != 8 + 8 + 8 * 4 || &payload[..8] != SUM_MAGIC {
            return Err(bad("not a SUMTEST1 payload"));
        }
        let u32_at = |k: usize| {
            let o = 16 + 4 * k;
            u32::from_le_bytes([payload[o], payload[o + 1], payload[o + 2], payload[o + 3]])
        };
        let mut id = [0u8; 8];
        id.copy_from_slice(&payload[8..16]);
        let f = |k| u32_at(k) as usize;
        let geometry = ChipGeometry::new(f(0), f(1), f(2), f(3), f(4), f(5))
            .map_err(|e| bad(&e.to_string()))?;
        self.fail = u32_at(7) != 0;
        Ok(Identity {
            design_id: u64::from_le_bytes(id),
            geometry,
            latency_cycles: u32_at(6),
        })
    }

    fn compute(&mut self, job: &Job<'_>, results: &mut [u64]) -> Result<(), EngineError> {
        if self.fail {
            return Err(EngineError::Compute {
                reason: "test engine told to fail".into(),
            });
        }
        let g = job.geometry;
        let (jw, iw, fw) = (g.jwords(), g.iwords(), g.fwords());
        assert_eq!(results.len(), job.ni * fw, "result slice size");
        assert_eq!(job.i_words.len(), job.ni * iw);
        assert_eq!(job.j_words.len(), job.nj * jw);
        for s in 0..job.ni {
            for f in 0..fw {
                let xi = u64::from(job.i_words[s * iw + f % iw]) + f as u64 + 1;
                let mut acc = 0u64;
                for j in 0..job.nj {
                    acc =
                        acc.wrapping_add(u64::from(job.j_words[j * jw + f % jw]).wrapping_mul(xi));
                }
                results[s * fw + f] = acc;
            }
        }
        Ok(())
    }
}

/// The expected results of the test engine, computed from the host's own particle arrays
/// (not from what the board stored), in DMA payload order for one chip.
pub fn expected(js: &[Vec<u32>], is: &[Vec<u32>], d: &TestDesign) -> Vec<u64> {
    let mut out = Vec::new();
    for i in is {
        for f in 0..d.fwords as usize {
            let xi = u64::from(i[f % d.iwords as usize]) + f as u64 + 1;
            let s = js.iter().fold(0u64, |a, j| {
                a.wrapping_add(u64::from(j[f % d.jwords as usize]).wrapping_mul(xi))
            });
            out.push(s);
        }
    }
    out
}

pub fn board(cfg: MockConfig) -> MockBoard {
    MockBoard::new(cfg, |_| Box::new(SumTestEngine::default())).expect("mock board")
}

pub fn r(dev: &dyn Device, reg: Reg) -> u32 {
    dev.read32(BAR0, u64::from(reg.offset()))
        .expect("register read")
}

pub fn w(dev: &dyn Device, reg: Reg, v: u32) {
    dev.write32(BAR0, u64::from(reg.offset()), v)
        .expect("register write")
}

pub fn chip(f: fn(usize) -> Result<Reg, regs::RegError>, c: usize) -> Reg {
    f(c).expect("chip index")
}

/// PROG, INIT check, then the framed payload word by word to `CFG_DATA[c]` (or to
/// `CFG_DATA_ALL` for `None`, after PROG on every chip). Returns the bytes written.
pub fn configure(dev: &dyn Device, target: Option<usize>, payload: &[u8]) -> usize {
    let image = config_image(payload).expect("image");
    let chips: Vec<usize> = match target {
        Some(c) => vec![c],
        None => (0..4).collect(),
    };
    for &c in &chips {
        w(dev, chip(Reg::cfg_ctrl, c), CfgCtrl::PROG.bits());
        assert_eq!(
            r(dev, chip(Reg::cfg_status, c)),
            CfgStatus::INIT.bits(),
            "chip {c} waits for data after PROG"
        );
    }
    let data = match target {
        Some(c) => chip(Reg::cfg_data, c),
        None => Reg::CFG_DATA_ALL,
    };
    for word in regs::config_words(&image).expect("whole words") {
        w(dev, data, word);
    }
    image.len()
}

/// Writes j-particles back to back through the packed broadcast window in one burst and
/// sets `NJ_ALL`.
pub fn write_j(dev: &dyn Device, js: &[Vec<u32>]) {
    let words: Vec<u32> = js.iter().flatten().copied().collect();
    dev.write_burst(BAR1, regs::JMEM_BASE, &words)
        .expect("j burst");
    w(dev, Reg::NJ_ALL, js.len() as u32);
}

/// Writes chip `c`'s i-particles back to back into slots `0..` of the packed window in one
/// burst and sets its `NI`.
pub fn write_i(dev: &dyn Device, c: usize, is: &[Vec<u32>]) {
    if let Some(first) = is.first() {
        let off = regs::ireg_packed_offset(c, first.len(), 0, 0).expect("slot");
        let words: Vec<u32> = is.iter().flatten().copied().collect();
        dev.write_burst(BAR1, off, &words).expect("i burst");
    }
    w(dev, chip(Reg::ni, c), is.len() as u32);
}

/// `PIPE_CTRL = RUN`, then the pipeline status.
pub fn run(dev: &dyn Device) -> PipeStatus {
    w(dev, Reg::PIPE_CTRL, PipeCtrl::RUN.bits());
    PipeStatus::from_bits_retain(r(dev, Reg::PIPE_STATUS))
}

/// Programs the DMA engine for `buf` with sequence number `seq` and starts it; returns
/// the DMA status.
pub fn start_dma(dev: &dyn Device, buf: &dyn DmaBuffer, seq: u32) -> DmaStatus {
    w(dev, Reg::DMA_ADDR_LO, buf.iova().0 as u32);
    w(dev, Reg::DMA_ADDR_HI, (buf.iova().0 >> 32) as u32);
    w(
        dev,
        Reg::DMA_LEN,
        buf.size().min(regs::DMA_MAX_LEN as usize) as u32,
    );
    w(dev, Reg::DMA_SEQ, seq);
    w(dev, Reg::DMA_CTRL, DmaCtrl::START.bits());
    DmaStatus::from_bits_retain(r(dev, Reg::DMA_STATUS))
}

/// Copies the block out of `buf` and parses it; returns the payload words.
pub fn read_block(buf: &dyn DmaBuffer, seq: u32, words: usize) -> Result<Vec<u64>, DmaBlockError> {
    let mut bytes = vec![0u8; regs::dma_block_len(words)];
    buf.read(0, &mut bytes).expect("buffer read");
    let block = regs::parse_dma_block(&bytes, seq, words as u32)?;
    Ok(block.words().collect())
}

/// Deterministic pseudo-random words.
pub fn words(seed: u32, n: usize) -> Vec<u32> {
    let mut x = seed.wrapping_mul(0x9E37_79B9) | 1;
    (0..n)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            x
        })
        .collect()
}

pub fn particles(seed: u32, n: usize, width: usize) -> Vec<Vec<u32>> {
    (0..n).map(|k| words(seed + k as u32, width)).collect()
}

/// A board with every chip configured with `d`, `js` in the j-memory and `ni` i-particles
/// on each chip in `chips`; returns the i-particles per chip.
pub fn loaded(
    dev: &dyn Device,
    d: &TestDesign,
    js: &[Vec<u32>],
    ni: &[usize; 4],
) -> Vec<Vec<Vec<u32>>> {
    configure(dev, None, &d.payload());
    for c in 0..4 {
        assert_eq!(
            r(dev, chip(Reg::cfg_status, c)),
            (CfgStatus::INIT | CfgStatus::DONE).bits(),
            "chip {c} configured"
        );
    }
    write_j(dev, js);
    (0..4)
        .map(|c| {
            let is = particles(1000 * (c as u32 + 1), ni[c], d.iwords as usize);
            write_i(dev, c, &is);
            is
        })
        .collect()
}
