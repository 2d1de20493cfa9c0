//! `bench --timing paper|progrape`: the seed paper's system-level figures (Figs. 4 and 6
//! here, Fig. 7 in [`crate::fig7`]) beside the mock's timing model (`progrape_mock::TimingModel`) set up as the paper's
//! system, and our schedule on the same modelled board.
//!
//! The modelled board is the mock's: PIO writes at 220 MB/s, a DMA of `n` bytes in
//! `t0 + n / B` (the line through the seed's 512-byte and 64 KiB points), a run of `nj`
//! j-particles in `nj * nvmp + latency` pipeline clocks. The designs are the shipped
//! containers (`gravity_g5`: 16 pipelines per chip, `sph_density`, the paper's SPH stage
//! 1: 2 per chip), with their word counts and pipeline latencies. Each direct calculation
//! of N on N: the j-particles once, then batches of `4 x slots` i-particles.
//!
//! - **paper**: as the seed describes its system: i and j by PIO, each batch's results in
//!   one DMA of `chips x pipelines x FDIM` 64-bit words (the PROGRAPE-4 library's
//!   `pgr_getfoset` layout: 512 bytes for SPH, as the seed says), nothing overlapped. Two
//!   variants: transfers at the raw rates only, and with the host's format conversion at
//!   the seed's own rates including conversion (PIO 145 MB/s instead of 220, DMA of 512
//!   bytes 37 MB/s instead of 110), charged per useful byte.
//! - **progrape**: our runtime's schedule (`progrape::Session::run`): the same PIO, but
//!   each batch's results in one DMA block of only the words the design has (`32 + 8 W`
//!   bytes), and the host conversion overlapped with the board's work (the host converts
//!   the next batch while the board computes; only the first and last pieces are exposed).
//!
//! GFLOPS are counted as the paper does: 38 operations per gravity interaction, 80 per SPH
//! stage-1 interaction.

use clap::ValueEnum;
use progrape_bitstreams::Bitstream;
use progrape_driver::regs::{FDIM, NCHIP};
use progrape_mock::TimingModel;
use serde::Serialize;
use serde_json::json;

use crate::admin::load_error;
use crate::{CtlError, Ctx, SCHEMA, fig7, print_json, progress};

/// Which schedule `--timing` shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Schedule {
    /// The paper's system beside the paper's figures.
    Paper,
    /// Our schedule on the same modelled board, and its gain over the paper's.
    Progrape,
}

/// The seed's PIO write rate including the host's conversion from double (MB/s).
pub const PIO_WITH_CONVERSION: f64 = 145.0e6;
/// The seed's 512-byte DMA read rate including conversion (MB/s).
pub const DMA512_WITH_CONVERSION: f64 = 37.0e6;

/// What the model needs of a design.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DesignTiming {
    /// Physical pipelines per chip.
    pub npipe: usize,
    /// Virtual pipelines per physical one.
    pub nvmp: usize,
    /// Pipeline latency in clocks.
    pub latency: u64,
    /// j-particle bytes (32-bit words).
    pub jbytes: usize,
    /// i-particle bytes.
    pub ibytes: usize,
    /// Useful result bytes per i-particle (64-bit words).
    pub fbytes: usize,
    /// Operations per interaction as the paper counts them.
    pub flops: f64,
    /// j-memory depth in j-particles.
    pub jmem_depth: usize,
}

impl DesignTiming {
    /// From a shipped container.
    pub fn of_shipped(name: &str, flops: f64) -> Result<DesignTiming, CtlError> {
        let bytes = progrape::shipped_bytes(name).map_err(load_error)?;
        let b = Bitstream::parse(&bytes).map_err(|e| CtlError::Input(e.to_string()))?;
        let latency = b
            .mock_pipeline()
            .and_then(Result::ok)
            .map(|p| u64::from(p.timing().latency))
            .ok_or_else(|| CtlError::Input(format!("{name}: its pipeline does not build")))?;
        let g = b.geometry();
        Ok(DesignTiming {
            npipe: g.npipe as usize,
            nvmp: g.nvmp as usize,
            latency,
            jbytes: g.jwords as usize * 4,
            ibytes: g.iwords as usize * 4,
            fbytes: g.fwords as usize * 8,
            flops,
            jmem_depth: g.jmem_depth as usize,
        })
    }

    pub(crate) fn slots(&self) -> usize {
        NCHIP * self.npipe * self.nvmp
    }
}

/// The modelled time of one direct calculation, by part.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Breakdown {
    /// Particles (i = j).
    pub n: usize,
    /// Pipelines computing, seconds.
    pub fpga_s: f64,
    /// PIO and DMA on the bus, seconds (exposed, not overlapped).
    pub transfer_s: f64,
    /// Host format conversion not hidden behind the board, seconds.
    pub conversion_s: f64,
    /// The whole calculation.
    pub total_s: f64,
    /// Operations (paper's count) over the total time.
    pub gflops: f64,
}

impl Breakdown {
    fn new(n: usize, d: &DesignTiming, fpga_s: f64, transfer_s: f64, conversion_s: f64) -> Self {
        let total_s = fpga_s + transfer_s + conversion_s;
        Breakdown {
            n,
            fpga_s,
            transfer_s,
            conversion_s,
            total_s,
            gflops: d.flops * (n as f64) * (n as f64) / total_s / 1e9,
        }
    }

    /// The share of the time in the FPGAs.
    pub fn fpga_share(&self) -> f64 {
        self.fpga_s / self.total_s
    }
}

/// Per-byte conversion costs implied by the seed: (write, read) seconds per byte.
pub(crate) fn conversion_per_byte(t: &TimingModel) -> (f64, f64) {
    let w = (1.0 / PIO_WITH_CONVERSION - 1.0 / t.pio_rate_at(t.pio_access_bytes)).max(0.0);
    let r = ((512.0 / DMA512_WITH_CONVERSION - t.dma_seconds(512)) / 512.0).max(0.0);
    (w, r)
}

/// The paper's schedule; `conversion` charges the host conversion at the seed's rates.
pub fn paper(t: &TimingModel, d: &DesignTiming, n: usize, conversion: bool) -> Breakdown {
    let slots = d.slots();
    let batches = n.div_ceil(slots);
    let (cw, cr) = if conversion {
        conversion_per_byte(t)
    } else {
        (0.0, 0.0)
    };
    let mut transfer = t.pio_seconds(n * d.jbytes) + regs(t, REG_WRITES_PER_JLOAD);
    let mut fpga = 0.0;
    for b in 0..batches {
        let ni = (n - b * slots).min(slots);
        transfer += t.pio_seconds(ni * d.ibytes) + regs(t, REG_WRITES_PER_BATCH);
        fpga += t.run_seconds((n * d.nvmp) as u64 + d.latency);
        // pgr_getfoset: chips x pipelines x FDIM words, whatever the design uses.
        transfer += t.dma_seconds(NCHIP * d.npipe * d.nvmp * FDIM * 8);
    }
    let conversion_s = cw * (n * (d.jbytes + d.ibytes)) as f64 + cr * (n * d.fbytes) as f64;
    Breakdown::new(n, d, fpga, transfer, conversion_s)
}

/// Our schedule on the same board: results in blocks of the words used, conversion
/// overlapped with the board (host and board work side by side; the first i/j burst's
/// conversion and the last batch's results are exposed).
pub fn progrape(t: &TimingModel, d: &DesignTiming, n: usize) -> Breakdown {
    let slots = d.slots();
    let batches = n.div_ceil(slots);
    let (cw, cr) = conversion_per_byte(t);
    let mut transfer = t.pio_seconds(n * d.jbytes) + regs(t, REG_WRITES_PER_JLOAD);
    let mut fpga = 0.0;
    for b in 0..batches {
        let ni = (n - b * slots).min(slots);
        transfer += t.pio_seconds(ni * d.ibytes) + regs(t, REG_WRITES_PER_BATCH);
        fpga += t.run_seconds((n * d.nvmp) as u64 + d.latency);
        transfer += t.dma_seconds((32 + 8 * ni * d.fbytes / 8).next_multiple_of(8));
    }
    let host = cw * (n * (d.jbytes + d.ibytes)) as f64 + cr * (n * d.fbytes) as f64;
    let board = fpga + transfer;
    let first = cw * ((64 << 10).min(n * d.jbytes)) as f64;
    let last = cr * (n.min(slots) * d.fbytes) as f64;
    let exposed = (host - board).max(0.0) + first + last;
    Breakdown::new(n, d, fpga, transfer, exposed.min(host))
}

/// Register writes of one batch in either schedule: `NI` of each chip, `PIPE_CTRL = RUN`,
/// and the five DMA registers (`DMA_ADDR_LO`, `DMA_ADDR_HI`, `DMA_LEN`, `DMA_SEQ`,
/// `DMA_CTRL`); each a 4-byte PIO store.
pub const REG_WRITES_PER_BATCH: usize = NCHIP + 1 + 5;

/// Register writes of one j load: `JMEM_CHIPMASK`, `NJ_ALL`.
pub const REG_WRITES_PER_JLOAD: usize = 2;

/// The modelled board at `clock_hz`: the mock's seed model with PIO bursts in 64-byte
/// write-combined transactions, which gives the seed's measured 220 MB/s
/// (`TimingModel::pio_rate_at(64)`), register writes as 4-byte stores.
pub fn board_at(clock_hz: f64) -> TimingModel {
    TimingModel {
        pipe_clock_hz: clock_hz,
        pio_access_bytes: 64,
        ..TimingModel::seed()
    }
}

/// Time of `n` register writes.
pub(crate) fn regs(t: &TimingModel, n: usize) -> f64 {
    n as f64 * t.pio_seconds_at(4, 4)
}

/// A figure of the paper to compare with.
#[derive(Debug, Clone, Serialize)]
struct PaperPoint {
    figure: &'static str,
    what: &'static str,
    n: usize,
    clock_mhz: f64,
    paper_gflops: f64,
    paper_fpga_share: Option<f64>,
}

const POINTS: [PaperPoint; 3] = [
    PaperPoint {
        figure: "Fig. 4",
        what: "gravity (GRAPE-5 pipeline), direct",
        n: 10_000,
        clock_mhz: 133.3,
        paper_gflops: 200.0,
        paper_fpga_share: None,
    },
    PaperPoint {
        figure: "Fig. 4",
        what: "gravity (GRAPE-5 pipeline), direct",
        n: 16_000,
        clock_mhz: 133.3,
        paper_gflops: 234.0,
        paper_fpga_share: Some(0.80),
    },
    PaperPoint {
        figure: "Fig. 6",
        what: "SPH stage 1, direct",
        n: 8_000,
        clock_mhz: 133.3,
        // "about 80% of the 85 GFLOPS peak"; 86% of the time in the FPGAs.
        paper_gflops: 0.80 * 85.0,
        paper_fpga_share: Some(0.86),
    },
];

fn pct(x: f64) -> String {
    format!("{:.0}%", 100.0 * x)
}

/// `bench --timing`.
pub fn run(ctx: &Ctx, which: Schedule, fig7_n: usize) -> Result<(), CtlError> {
    let grav = DesignTiming::of_shipped("gravity_g5", 38.0)?;
    let sph = DesignTiming::of_shipped("sph_density", 80.0)?;
    let design = |p: &PaperPoint| if p.figure == "Fig. 6" { sph } else { grav };
    let mut out = Vec::new();
    for p in &POINTS {
        let t = board_at(p.clock_mhz * 1e6);
        let d = design(p);
        let raw = paper(&t, &d, p.n, false);
        let conv = paper(&t, &d, p.n, true);
        let ours = progrape(&t, &d, p.n);
        out.push((p.clone(), raw, conv, ours));
    }
    // Curves against N as the figures draw them.
    let curve =
        |d: &DesignTiming, clock: f64, ns: &[usize]| -> Vec<(Breakdown, Breakdown, Breakdown)> {
            let t = board_at(clock);
            ns.iter()
                .map(|&n| {
                    (
                        paper(&t, d, n, false),
                        paper(&t, d, n, true),
                        progrape(&t, d, n),
                    )
                })
                .collect()
        };
    let fig4 = curve(&grav, 133.3e6, &[1000, 2000, 4000, 8000, 10_000, 16_000]);
    let fig6 = curve(&sph, 133.3e6, &[1000, 2000, 4000, 6000, 8000]);
    let fig6_slow = curve(&sph, 66.6e6, &[1000, 2000, 4000, 6000, 8000]);
    let f7 = Fig7::compute(fig7_n, which, !ctx.json)?;
    if ctx.json {
        let pts: Vec<_> = out
            .iter()
            .map(|(p, raw, conv, ours)| {
                json!({"paper": p, "model_raw": raw, "model_with_conversion": conv,
                       "progrape": ours,
                       "gain": conv.total_s / ours.total_s})
            })
            .collect();
        let c = |v: &[(Breakdown, Breakdown, Breakdown)]| -> Vec<_> {
            v.iter()
                .map(|(a, b, c)| json!({"model_raw": a, "model_with_conversion": b, "progrape": c}))
                .collect()
        };
        print_json(&json!({
            "schema": SCHEMA, "command": "bench", "ok": true,
            "timing": match which { Schedule::Paper => "paper", Schedule::Progrape => "progrape" },
            "points": pts,
            "fig4": c(&fig4), "fig6": c(&fig6), "fig6_66mhz": c(&fig6_slow),
            "fig7": f7.json(),
        }));
        return Ok(());
    }
    println!(
        "modelled board: the mock's timing model (PIO 220 MB/s, DMA t0 3.40 us + n / 408.5 MB/s, \
         pipelines as the shipped containers: gravity_g5 {} per chip, latency {}; sph_density \
         {} per chip, latency {}); GFLOPS at the paper's 38 (gravity) and 80 (SPH stage 1) \
         operations per interaction",
        grav.npipe, grav.latency, sph.npipe, sph.latency
    );
    match which {
        Schedule::Paper => {
            println!(
                "\npaper's schedule: PIO writes, one DMA of chips x pipelines x FDIM words per \
                 batch, no overlap; raw = transfers only, +conv = the host's conversion at the \
                 seed's 145 MB/s (PIO) and 37 MB/s (512-byte DMA)"
            );
            println!(
                "{:<7} {:<36} {:>6} {:>7} | {:>6} {:>6} | {:>6} {:>6} {:>6} | {:>6} {:>6} {:>6}",
                "figure",
                "what",
                "N",
                "MHz",
                "paper",
                "FPGA",
                "raw",
                "FPGA",
                "ratio",
                "+conv",
                "FPGA",
                "ratio"
            );
            for (p, raw, conv, _) in &out {
                println!(
                    "{:<7} {:<36} {:>6} {:>7.1} | {:>6.1} {:>6} | {:>6.1} {:>6} {:>6.2} | {:>6.1} {:>6} {:>6.2}",
                    p.figure,
                    p.what,
                    p.n,
                    p.clock_mhz,
                    p.paper_gflops,
                    p.paper_fpga_share.map_or("-".into(), pct),
                    raw.gflops,
                    pct(raw.fpga_share()),
                    raw.gflops / p.paper_gflops,
                    conv.gflops,
                    pct(conv.fpga_share()),
                    conv.gflops / p.paper_gflops
                );
            }
            for (title, rows) in [
                ("Fig. 4 (gravity, 133.3 MHz)", &fig4),
                ("Fig. 6 (SPH stage 1, 133.3 MHz)", &fig6),
                ("Fig. 6 (SPH stage 1, 66.6 MHz)", &fig6_slow),
            ] {
                println!("\n{title}: model against N (GFLOPS; time; FPGA share)");
                println!(
                    "{:>6} {:>8} {:>10} {:>6} {:>8} {:>10} {:>6}",
                    "N", "raw GF", "raw s", "FPGA", "+conv GF", "+conv s", "FPGA"
                );
                for (a, b, _) in rows.iter() {
                    println!(
                        "{:>6} {:>8.1} {:>10.5} {:>6} {:>8.1} {:>10.5} {:>6}",
                        a.n,
                        a.gflops,
                        a.total_s,
                        pct(a.fpga_share()),
                        b.gflops,
                        b.total_s,
                        pct(b.fpga_share())
                    );
                }
            }
            f7.print_paper();
        }
        Schedule::Progrape => {
            println!(
                "\nour schedule on the same board: results in one block of the words used per \
                 batch, host conversion overlapped with the board; gain over the paper's \
                 schedule with conversion"
            );
            println!(
                "{:<7} {:<36} {:>6} | {:>9} {:>7} | {:>9} {:>7} {:>6} | {:>6}",
                "figure", "what", "N", "paper s", "GF", "ours s", "GF", "FPGA", "gain"
            );
            for (p, _, conv, ours) in &out {
                println!(
                    "{:<7} {:<36} {:>6} | {:>9.5} {:>7.1} | {:>9.5} {:>7.1} {:>6} | {:>6.2}",
                    p.figure,
                    p.what,
                    p.n,
                    conv.total_s,
                    conv.gflops,
                    ours.total_s,
                    ours.gflops,
                    pct(ours.fpga_share()),
                    conv.total_s / ours.total_s
                );
            }
            println!(
                "\nbound: the pipelines alone (FPGA time) are {} of our time at the paper's \
                 largest N (gravity) and {} (SPH)",
                pct(out[1].3.fpga_share()),
                pct(out[2].3.fpga_share())
            );
            f7.print_ours();
        }
    }
    Ok(())
}

/// The Fig. 7 rows: the paper's schedule on its group size, ours over a sweep.
struct Fig7 {
    n: usize,
    paper_lists: fig7::Lists,
    paper: fig7::StepTime,
    /// Our schedule per group size, with its lists' statistics and bound.
    /// The last: the paper's schedule on the same lists.
    ours: Vec<(
        fig7::Lists,
        fig7::StepTime,
        fig7::Bound,
        fig7::Layout,
        fig7::StepTime,
    )>,
    /// Our schedule in the runtime's layout (each stage on all four chips), per row.
    runtime: Vec<fig7::StepTime>,
    /// Index of the fastest board time in `ours`.
    best: usize,
    host_step_s: f64,
    /// Both schedules on each PIO path of the driver (`fig7::BUSES`; empty for the
    /// paper's schedule alone).
    same_bus: Vec<fig7::SameBus>,
}

impl Fig7 {
    fn compute(n: usize, which: Schedule, show: bool) -> Result<Fig7, CtlError> {
        let t = board_at(133.3e6);
        let d1 = DesignTiming::of_shipped("sph_density", 80.0)?;
        let d2 = DesignTiming::of_shipped("sph_force", 0.0)?;
        let sizes: &[usize] = match which {
            Schedule::Paper => &[],
            Schedule::Progrape => &fig7::OUR_N_GROUPS,
        };
        let pb = progress::bar(1 + sizes.len() as u64, "Fig. 7 group lists", show);
        let p = fig7::lattice(n);
        let paper_lists = fig7::Lists::of(&p, fig7::PAPER_N_GROUP)?;
        pb.inc(1);
        let paper = fig7::paper(&t, [&d1, &d2], &paper_lists);
        let host_step_s = fig7::host_step_seconds(&p)?;
        let mut ours = Vec::new();
        let mut runtime = Vec::new();
        for &g in sizes {
            let l = if g == fig7::PAPER_N_GROUP {
                paper_lists.clone()
            } else {
                fig7::Lists::of(&p, g)?
            };
            pb.inc(1);
            let (s, layout) = fig7::ours(&t, [&d1, &d2], &l, l.plan_s + host_step_s);
            let b = fig7::bound(&t, &s);
            let same = fig7::paper(&t, [&d1, &d2], &l);
            let rt = fig7::ours_in(
                &t,
                [&d1, &d2],
                &l,
                l.plan_s + host_step_s,
                fig7::Layout::PerStage,
            );
            runtime.push(rt);
            ours.push((l, s, b, layout, same));
        }
        pb.finish_and_clear();
        let best = (0..ours.len())
            .min_by(|&a, &b| ours[a].1.board_s().total_cmp(&ours[b].1.board_s()))
            .unwrap_or(0);
        let lists: Vec<fig7::Lists> = ours.iter().map(|o| o.0.clone()).collect();
        let same_bus = if lists.is_empty() {
            Vec::new()
        } else {
            fig7::BUSES
                .iter()
                .map(|&b| {
                    fig7::same_bus(&t, b, [&d1, &d2], &paper_lists, &lists, |l| {
                        l.plan_s + host_step_s
                    })
                })
                .collect()
        };
        Ok(Fig7 {
            n,
            paper_lists,
            paper,
            ours,
            runtime,
            best,
            host_step_s,
            same_bus,
        })
    }

    fn json(&self) -> serde_json::Value {
        let p = &self.paper;
        let ours: Vec<_> = self
            .ours
            .iter()
            .map(|(l, s, b, layout, same)| {
                json!({"n_group": l.n_group, "layout": layout, "groups": l.groups.len(), "j_per_i": l.j_per_i(),
                       "pairs_per_i": l.pairs_per_i(), "plan_s": l.plan_s, "step": s,
                       "shares": s.shares(), "bound": b, "paper_same_lists": same,
                       "gain_board_same_lists": same.board_s() / s.board_s()})
            })
            .collect();
        let runtime: Vec<_> = self
            .runtime
            .iter()
            .map(|s| json!({"n_group": s.n_group, "step": s, "bound": fig7::bound(&board_at(133.3e6), s)}))
            .collect();
        let best = self.ours.get(self.best).map(|(l, s, b, layout, _)| {
            json!({"n_group": l.n_group, "layout": layout, "step_s": s.total_s, "board_s": s.board_s(),
                   "bound": b, "gain_step": self.paper.total_s / s.total_s,
                   "gain_board": self.paper.board_s() / s.board_s()})
        });
        json!({
            "n": self.n,
            "particles": format!("cubic lattice, jitter {} of the spacing, {} neighbours within 2h",
                                 fig7::JITTER, fig7::NEIGHBOURS),
            "paper_figures": {"n": fig7::PAPER_N, "step_s": fig7::PAPER_STEP_S,
                              "shares": fig7::PAPER_SHARES,
                              "write_share_of_transfer": fig7::PAPER_WRITE_SHARE},
            "paper": {"n_group": self.paper_lists.n_group, "groups": self.paper_lists.groups.len(),
                      "j_per_i": self.paper_lists.j_per_i(),
                      "pairs_per_i": self.paper_lists.pairs_per_i(),
                      "step": p, "shares": p.shares(),
                      "write_share_of_transfer": self.write_share(),
                      "ratio_to_paper": p.total_s / self.paper_step_s()},
            "host_step_s": self.host_step_s,
            "progrape": ours,
            "progrape_runtime_layout": runtime,
            "best": best,
            "same_bus": self.same_bus.iter().map(|b| json!({
                "bus": b.bus, "pio_rate": b.pio_rate, "paper": b.paper, "ours": b.ours,
                "layout": b.layout, "runtime_layout": b.runtime,
                "paper_board_s": b.paper.board_s(), "ours_board_s": b.ours.board_s(),
                "runtime_board_s": b.runtime.board_s(),
                "what_if_dense_j_board_s": b.ours_dense.board_s(),
                "paper_best_board_s": b.paper_best.board_s(),
                "paper_best_n_group": b.paper_best.n_group,
                "meets_half_of_8s": b.meets_paper_target(),
                "meets_half_of_paper_schedule_same_bus": b.meets_same_bus_target(),
            })).collect::<Vec<_>>(),
        })
    }

    /// The paper's step time at this N (the seed's 8 s scaled with N).
    fn paper_step_s(&self) -> f64 {
        fig7::PAPER_STEP_S * self.n as f64 / fig7::PAPER_N as f64
    }

    /// Writes' share of the paper schedule's transfer time (conversion split by bytes).
    fn write_share(&self) -> f64 {
        let p = &self.paper;
        let t = board_at(133.3e6);
        let (cw, _) = conversion_per_byte(&t);
        let write = p.write_s + cw * p.pio_bytes as f64;
        write / p.transfer_s()
    }

    fn lists_line(l: &fig7::Lists) -> String {
        format!(
            "n_group {}: {} groups, j sent per i {:.2}, pairs per i {:.0}",
            l.n_group,
            l.groups.len(),
            l.j_per_i(),
            l.pairs_per_i()
        )
    }

    fn print_paper(&self) {
        let p = &self.paper;
        let sh = p.shares();
        let w = self.write_share();
        println!(
            "\nFig. 7 (SPH algorithm B, both stages, 133.3 MHz, N = {}; {}): one step",
            self.n,
            Self::lists_line(&self.paper_lists)
        );
        println!(
            "particles: a cubic lattice (jitter {} of the spacing), {} neighbours within 2h; \
             paper's schedule: stage 1 on 2 chips, stage 2 on 2 (4 pipelines each), PIO j-lists \
             and i, one 512-byte DMA per batch of 4, conversion at the seed's rates, no overlap; \
             host = the seed's 17% of 8 s (scaled with N)",
            fig7::JITTER,
            fig7::NEIGHBOURS
        );
        println!(
            "{:<6} {:>8} | {:>8} {:>6} {:>6} | {:>6} {:>6} | {:>6}",
            "", "step s", "transfer", "write", "read", "FPGA", "host", "ratio"
        );
        if self.n == fig7::PAPER_N {
            println!(
                "{:<6} {:>8.2} | {:>8} {:>6} {:>6} | {:>6} {:>6} | {:>6}",
                "paper",
                fig7::PAPER_STEP_S,
                pct(fig7::PAPER_SHARES[0]),
                pct(fig7::PAPER_WRITE_SHARE),
                pct(1.0 - fig7::PAPER_WRITE_SHARE),
                pct(fig7::PAPER_SHARES[1]),
                pct(fig7::PAPER_SHARES[2]),
                "-"
            );
        }
        println!(
            "{:<6} {:>8.2} | {:>8} {:>6} {:>6} | {:>6} {:>6} | {:>6.2}",
            "model",
            p.total_s,
            pct(sh[0]),
            pct(w),
            pct(1.0 - w),
            pct(sh[1]),
            pct(sh[2]),
            p.total_s / self.paper_step_s()
        );
        println!(
            "model parts: writes {:.2} s, reads {:.2} s, conversion {:.2} s (in the transfer), \
             FPGA {:.2} s, host {:.2} s",
            p.write_s, p.read_s, p.conversion_s, p.fpga_s, p.host_s
        );
    }

    fn print_ours(&self) {
        let p = &self.paper;
        println!(
            "\nFig. 7 (SPH algorithm B, both stages, 133.3 MHz, N = {}, cubic lattice): our \
             schedule against n_group, in the fastest layout (chips 4+4: each stage on all 4 \
             chips, configured twice a step, as the runtime does; 2|2: the paper's layout; 2&2: \
             stage 1 on chips 0-1 and stage 2 on chips 2-3 in the same runs, stage 2 trailing \
             by the groups its lists reach; 2|2 and 2&2 are modelled only); results in blocks \
             of the words used; conversion overlapped; host = our plan + host step, CPU time \
             of one thread, measured now",
            self.n
        );
        println!(
            "{:>7} {:>6} {:>6} {:>5} {:>7} | {:>7} {:>6} {:>6} | {:>6} {:>7} | {:>6} {:>6} {:>6} | {:>7} {:>5}",
            "n_group",
            "chips",
            "groups",
            "j/i",
            "pairs/i",
            "board s",
            "xfer",
            "FPGA",
            "host s",
            "step s",
            "bus s",
            "pipe s",
            "ratio",
            "paper s",
            "gain"
        );
        for (k, (l, s, b, layout, same)) in self.ours.iter().enumerate() {
            println!(
                "{:>7} {:>6} {:>6} {:>5.2} {:>7.0} | {:>7.3} {:>6.3} {:>6.3} | {:>6.3} {:>7.3} | {:>6.3} {:>6.3} {:>6.2} | {:>7.3} {:>5.2}{}",
                l.n_group,
                layout.name(),
                l.groups.len(),
                l.j_per_i(),
                l.pairs_per_i(),
                s.board_s(),
                s.transfer_s(),
                s.fpga_s,
                s.host_s,
                s.total_s,
                b.bus_s,
                b.pipelines_s,
                b.ratio,
                same.board_s(),
                same.board_s() / s.board_s(),
                if k == self.best { "  <- best" } else { "" }
            );
        }
        println!(
            "(paper s, gain: the paper's schedule on the same lists, board time, and our gain on \
             the board over it)"
        );
        if let Some((l, s, b, layout, _)) = self.ours.get(self.best) {
            println!(
                "paper's schedule: {:.2} s a step (board {:.2} s, host {:.2} s; {}); ours, n_group \
                 {}, chips {}: {:.2} s a step (board {:.2} s, host {:.2} s): gain {:.2}x a step, {:.2}x on the board",
                p.total_s,
                p.board_s(),
                p.host_s,
                Self::lists_line(&self.paper_lists),
                l.n_group,
                layout.name(),
                s.total_s,
                s.board_s(),
                s.host_s,
                p.total_s / s.total_s,
                p.board_s() / s.board_s()
            );
            if let Some(rt) = self
                .runtime
                .iter()
                .min_by(|a, b| a.board_s().total_cmp(&b.board_s()))
            {
                let rb = fig7::bound(&board_at(133.3e6), rt);
                println!(
                    "in the runtime's layout (4+4) alone: n_group {}: {:.2} s a step (board {:.2} s): \
                     gain {:.2}x a step, {:.2}x on the board; {:.2}x its bound ({:.3} s)",
                    rt.n_group,
                    rt.total_s,
                    rt.board_s(),
                    p.total_s / rt.total_s,
                    p.board_s() / rt.board_s(),
                    rb.ratio,
                    rb.bound_s
                );
            }
            println!(
                "bound: bus {:.3} s (every transfer at the bus's costs: writes {:.3}, reads {:.3}, \
                 configuration {:.3}), pipelines {:.3} s: {} bound {:.3} s; our board time {:.3} s \
                 = {:.2}x the bound (streaming bound of the same bytes at the peak rates {:.3} s: \
                 {:.2}x)",
                b.bus_s,
                s.write_s,
                s.read_s,
                s.config_s,
                b.pipelines_s,
                if b.bus_s >= b.pipelines_s {
                    "bus"
                } else {
                    "pipeline"
                },
                b.bound_s,
                s.board_s(),
                b.ratio,
                b.streaming_bus_s.max(b.pipelines_s),
                s.board_s() / b.streaming_bus_s.max(b.pipelines_s)
            );
        }
        self.print_same_bus();
    }

    /// Both schedules on each PIO path, with the targets: ours at most half the seed's
    /// 8 s, and at most half the paper's schedule on the same bus.
    fn print_same_bus(&self) {
        if self.same_bus.is_empty() {
            return;
        }
        let half_paper = 0.5 * self.paper_step_s();
        println!(
            "\nthe same bus for both schedules (board time per step, N = {}; the paper's \
             schedule at n_group {} as above, ours the fastest layout and n_group of the sweep; \
             targets: ours <= {half_paper:.2} s, half the seed's 8 s scaled with N, and ours <= \
             half the paper's schedule on the same bus; uncached: the driver's fallback and \
             the mock's default)",
            self.n,
            fig7::PAPER_N_GROUP
        );
        println!(
            "{:<24} {:>8} | {:>9} {:>13} | {:>8} {:>6} {:>7} | {:>9} | {:>10} {:>10} | {:>7}",
            "PIO path",
            "MB/s",
            "paper's s",
            "(its best)",
            "ours s",
            "chips",
            "n_group",
            "4+4 s",
            "<= half 8s",
            "<= half p.",
            "dense s"
        );
        let yes = |b: bool| if b { "met" } else { "NOT met" };
        for b in &self.same_bus {
            println!(
                "{:<24} {:>8.0} | {:>9.2} {:>13} | {:>8.2} {:>6} {:>7} | {:>9.2} | {:>10} {:>10} | {:>7.2}",
                b.bus,
                b.pio_rate / 1e6,
                b.paper.board_s(),
                format!(
                    "({:.2} at {})",
                    b.paper_best.board_s(),
                    b.paper_best.n_group
                ),
                b.ours.board_s(),
                b.layout.name(),
                b.ours.n_group,
                b.runtime.board_s(),
                yes(b.meets_paper_target()),
                yes(b.meets_same_bus_target()),
                b.ours_dense.board_s()
            );
        }
        println!(
            "(4+4 s: ours in the runtime's own layout, each stage on all four chips, the best \
             n_group; the others are modelled only. its best: the paper's schedule at the \
             n_group of our sweep best for it on that bus (the targets are against its own \
             n_group 128). dense s: a what-if, ours with the \
             j-particles' float(8, 16) values packed 26 bits each into the 32-bit words \
             (stage 1 28 bytes instead of 32, stage 2 40 instead of 48), not built. The \
             paper's own 8 s was on its measured 220 MB/s PIO.)"
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn toy() -> DesignTiming {
        DesignTiming {
            npipe: 16,
            nvmp: 1,
            latency: 40,
            jbytes: 16,
            ibytes: 16,
            fbytes: 32,
            flops: 38.0,
            jmem_depth: 16384,
        }
    }

    #[test]
    fn the_paper_schedule_adds_its_parts() {
        let t = board_at(133.3e6);
        let d = toy();
        let n = 16_000;
        let b = paper(&t, &d, n, false);
        // 250 batches of 64, each n + latency clocks.
        let fpga = 250.0 * (16_000.0 + 40.0) / 133.3e6;
        assert!((b.fpga_s - fpga).abs() < 1e-12, "{b:?}");
        let transfer = t.pio_seconds(16_000 * 16)
            + 250.0 * t.pio_seconds(64 * 16)
            + (2.0 + 250.0 * 10.0) * t.pio_seconds_at(4, 4)
            + 250.0 * t.dma_seconds(4 * 16 * 8 * 8);
        // 64-byte bursts at the seed's 220 MB/s.
        assert!((t.pio_rate_at(64) / 220e6 - 1.0).abs() < 1e-9);
        assert!((b.transfer_s - transfer).abs() < 1e-12, "{b:?}");
        assert_eq!(b.conversion_s, 0.0);
        assert!((b.total_s - fpga - transfer).abs() < 1e-12);
        let c = paper(&t, &d, n, true);
        assert!(c.conversion_s > 0.0 && c.total_s > b.total_s);
        assert!((b.gflops - 38.0 * 2.56e8 / b.total_s / 1e9).abs() < 1e-9);
    }

    #[test]
    fn conversion_costs_come_from_the_seed_rates() {
        let t = board_at(133.3e6);
        let (w, r) = conversion_per_byte(&t);
        // 1 MB written at 145 MB/s including conversion = raw 220 MB/s plus w per byte.
        assert!((1e6 / 220e6 + w * 1e6 - 1e6 / 145e6).abs() < 1e-9);
        // 512 bytes read at 37 MB/s = one modelled 512-byte DMA plus r per byte.
        assert!((t.dma_seconds(512) + 512.0 * r - 512.0 / 37e6).abs() < 1e-12);
    }

    #[test]
    fn our_schedule_is_never_slower_and_keeps_the_pipeline_time() {
        for clock in [66.6e6, 133.3e6] {
            let t = board_at(clock);
            for n in [1, 63, 64, 65, 1000, 16_000] {
                let p = paper(&t, &toy(), n, true);
                let o = progrape(&t, &toy(), n);
                assert_eq!(o.fpga_s, p.fpga_s);
                assert!(o.total_s <= p.total_s, "{n}: {o:?} vs {p:?}");
                assert!(o.total_s >= o.fpga_s + o.transfer_s);
            }
        }
    }
}

#[cfg(test)]
mod against_the_mock {
    use super::*;
    use progrape::{MockOptions, OpenOptions, Session, Target};

    /// The model's board part of our schedule is what the mock board itself charges for a
    /// run of the runtime (PIO, runs, DMA on its timing model), within the register
    /// writes the model leaves out. The model's schedule writes, runs and reads each batch
    /// in turn, so the runtime runs so too here (`overlap_pio` off: with it on, the mock
    /// credits the PIO written during a run, which this model does not count yet).
    #[test]
    fn our_schedule_matches_the_mock_clock() {
        for (name, flops, n) in [("gravity_g5", 38.0, 1000), ("sph_density", 80.0, 200)] {
            let mut s = Session::open_with(
                Target::Mock(MockOptions::default()),
                &OpenOptions {
                    overlap_pio: false,
                    ..OpenOptions::default()
                },
            )
            .expect("mock");
            s.load_shipped(name).expect("load");
            let c = crate::bench::case(name, n, 1, 1).expect("case");
            s.set_params(&c.params).expect("params");
            let m = s.mock().expect("mock").clone();
            let t0 = m.elapsed_seconds();
            s.run(&c.i, &c.j).expect("run");
            let mock = m.elapsed_seconds() - t0;
            let d = DesignTiming::of_shipped(name, flops).expect("design");
            let b = progrape(&m.timing(), &d, n);
            let model = b.fpga_s + b.transfer_s;
            eprintln!("{name} N={n}: model {model:.6} s, mock {mock:.6} s");
            assert!(
                (model / mock - 1.0).abs() < 0.05,
                "{name}: model {model} s, mock {mock} s"
            );
        }
    }
}
