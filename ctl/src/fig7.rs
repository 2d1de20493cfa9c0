//! Fig. 7 of the seed: SPH with neighbour algorithm B at N = 5 x 10^5 on the timing model,
//! the paper's schedule beside the paper's figures, and our schedule on the same board.
//!
//! The work is that of the real group lists (`progrape::sph::Sph::plan`, algorithm B) of a
//! jittered cubic lattice ([`lattice`]), about 50 neighbours within `2h`, both stages. Per
//! stage and group the schedule writes the group's j-list by PIO (in chunks of the
//! j-memory's depth), then runs its i-particles in batches of the chips' slots: PIO of the
//! batch's i-particles, the register writes, a run of `nj * nvmp + latency` clocks and one
//! DMA of the results. Nothing overlaps on the board (the protocol has no double buffer).
//!
//! - **paper** (the seed's section 4.3, Fig. 7): stage 1 on two chips and stage 2 on the
//!   other two (4 pipelines each, both designs loaded once), every batch's results in one
//!   DMA of 512 bytes (`chips x pipelines x FDIM` words), the host conversion at the seed's
//!   own rates (PIO 145 MB/s, 512-byte DMA 37 MB/s) in the transfer time, and the host's
//!   share taken from the seed: 17 % of its 8 s at N = 5 x 10^5 (scaled with N for other
//!   N). The groups are n_group = 128 (the seed: 100 - 200 was best on its system).
//! - **progrape**: the runtime's schedule (`Device::Board`): each stage's design on all
//!   four chips (8 slots a batch; the board is configured twice a step, at the full
//!   XC2VP70 bitstream's size through the 32-bit configuration port), or the paper's
//!   2 + 2 layout, or that layout with both stages in the same runs (stage 1 of a group on
//!   chips 0 and 1 beside stage 2 of an earlier group on chips 2 and 3, trailing by the
//!   groups its lists reach): whichever is fastest (the last two are modelled only: the
//!   runtime loads one design on all four chips); results in one
//!   block of the words used (`32 + 8 W` bytes), the host conversion overlapped with the
//!   board (only the first group's and the last batch's exposed), and the group size
//!   chosen from a sweep. Its host part is measured in this run on this machine: the plan
//!   (cell list, groups, j-lists) and the host step between the stages, as this thread's CPU
//!   time.
//!
//! The bound of our schedule is the larger of its bus time (every PIO, register write,
//! DMA and configuration it makes, at the modelled bus's costs) and its pipeline time
//! (its runs); the board time over that bound says how far the no-overlap protocol keeps
//! it from the slower of the two. The streaming bound (its bytes at the bus's peak rates,
//! no per-transfer cost) is printed beside it.

use std::time::Instant;

use progrape::sph::{Algorithm, Density, Particles, Sph};
use progrape_driver::regs::{FDIM, NCHIP};
use progrape_mock::TimingModel;
use serde::Serialize;

use crate::CtlError;
use crate::timing::{
    DesignTiming, REG_WRITES_PER_BATCH, REG_WRITES_PER_JLOAD, conversion_per_byte, regs,
};

/// The seed's Fig. 7 particle count.
pub const PAPER_N: usize = 500_000;
/// The seed's time per step at N = 5 x 10^5 (section 4.3: about 8 s).
pub const PAPER_STEP_S: f64 = 8.0;
/// The seed's shares of that time: transfer, FPGA, host (61 %, 22 %, 17 %).
pub const PAPER_SHARES: [f64; 3] = [0.61, 0.22, 0.17];
/// The seed's share of writes in the transfer time (section 4.4: 63 %, reads 37 %).
pub const PAPER_WRITE_SHARE: f64 = 0.63;
/// The group size of the paper's row (the seed: 100 - 200 best on its system).
pub const PAPER_N_GROUP: usize = 128;
/// Chips per stage in the seed's Fig. 7 run (stage 1 on two, stage 2 on the other two).
pub const PAPER_CHIPS_PER_STAGE: usize = 2;
/// Group sizes our schedule tries.
pub const OUR_N_GROUPS: [usize; 9] = [32, 48, 64, 96, 128, 192, 256, 384, 512];
/// Bits of one float(8, 16) value (sign, zero flag, exponent, mantissa): what a dense j
/// word layout would take per value instead of 32 ([`dense_j`]).
pub const FLOAT_8_16_BITS: usize = 26;
/// Neighbours within `2h` of a particle inside the lattice (itself included).
pub const NEIGHBOURS: f64 = 50.0;
/// Displacement of each lattice point, uniform in +-JITTER/2 of the spacing per axis.
pub const JITTER: f64 = 0.2;
/// Bytes of one XC2VP70 configuration bitstream (26 098 976 bits, Xilinx DS083).
pub const XC2VP70_CONFIG_BYTES: usize = 26_098_976 / 8;

/// `n` particles on a cubic lattice of `ceil(n^(1/3))` points a side in the unit cube
/// (the first `n` points, z slowest), each moved by up to `JITTER / 2` of the spacing per
/// axis, equal masses, small random velocities, and one h giving [`NEIGHBOURS`]
/// neighbours within `2h` inside. A lattice rather than a random gas: SPH runs start from
/// a lattice or a relaxed glass, both with the same neighbour count everywhere inside
/// (a random gas has clumps and holes that lengthen and shorten the lists), and a lattice
/// costs nothing to make at N = 5 x 10^5 where a glass needs a relaxation run; the jitter
/// keeps pairs off the exact kernel radius.
pub fn lattice(n: usize) -> Particles {
    let side = ((n as f64).cbrt().ceil() as usize).max(1);
    let side = if side.pow(3) < n { side + 1 } else { side };
    let a = 1.0 / side as f64;
    let mut s = 0x2545_F491_4F6C_DD1Du64;
    let mut r = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut x = Vec::with_capacity(n);
    let mut v = Vec::with_capacity(n);
    for k in 0..n {
        let c = [k % side, (k / side) % side, k / (side * side)];
        x.push(c.map(|c| (c as f64 + 0.5 + JITTER * (r() - 0.5)) * a));
        v.push([r() - 0.5, r() - 0.5, r() - 0.5]);
    }
    let h = 0.5 * a * (3.0 * NEIGHBOURS / (4.0 * std::f64::consts::PI)).cbrt();
    Particles {
        x,
        v,
        m: vec![1.0 / n.max(1) as f64; n],
        u: vec![1.0; n],
        h: vec![h; n],
    }
}

/// What one step's lists ask of the pipelines: `(i-particles, j-list length)` per group.
#[derive(Debug, Clone)]
pub struct Lists {
    /// Particles.
    pub n: usize,
    /// The group size asked for.
    pub n_group: usize,
    /// `(|i|, |j|)` of each group.
    pub groups: Vec<(usize, usize)>,
    /// Groups stage 2 must trail stage 1 by when both run at once: group g's list holds
    /// members of groups up to `g + lag - 1` at most (at least 1).
    pub lag: usize,
    /// Seconds the plan took (one thread, this machine).
    pub plan_s: f64,
}

impl Lists {
    /// The plan of algorithm B with `n_group` for `p`, timed.
    pub fn of(p: &Particles, n_group: usize) -> Result<Lists, CtlError> {
        let sph = Sph::new(5.0 / 3.0, Algorithm::B { n_group })
            .map_err(|e| CtlError::Setup(e.to_string()))?;
        let t = Clock::start();
        let plan = sph.plan(p).map_err(|e| CtlError::Setup(e.to_string()))?;
        let plan_s = t.seconds();
        Ok(Lists {
            n: p.len(),
            n_group,
            groups: plan.groups.iter().map(|g| (g.i.len(), g.j.len())).collect(),
            lag: lag(&plan.groups),
            plan_s,
        })
    }

    /// j-particles sent per i-particle and stage.
    pub fn j_per_i(&self) -> f64 {
        self.groups.iter().map(|g| g.1).sum::<usize>() as f64 / self.n as f64
    }

    /// Pairs per i-particle and stage.
    pub fn pairs_per_i(&self) -> f64 {
        self.groups.iter().map(|g| g.0 * g.1).sum::<usize>() as f64 / self.n as f64
    }
}

/// The lag of [`Lists::lag`] for `groups` (members and lists as global positions).
pub fn lag(groups: &[progrape::sph::Group]) -> usize {
    let n = groups.iter().map(|g| g.i.len()).sum::<usize>();
    let mut group_of = vec![0usize; n];
    for (k, g) in groups.iter().enumerate() {
        for &i in &g.i {
            if let Some(slot) = group_of.get_mut(i as usize) {
                *slot = k;
            }
        }
    }
    groups
        .iter()
        .enumerate()
        .map(|(k, g)| {
            g.j.iter()
                .filter_map(|&j| group_of.get(j as usize))
                .max()
                .map_or(1, |&m| (m + 1).saturating_sub(k).max(1))
        })
        .max()
        .unwrap_or(1)
}

/// One stage's modelled costs.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct StageCost {
    write_s: f64,
    read_s: f64,
    fpga_s: f64,
    /// Host conversion of everything written and read, seconds.
    conversion_s: f64,
    /// Conversion that cannot hide behind the board: the first group's inputs, the last
    /// batch's results.
    edges_s: f64,
    pio_bytes: usize,
    dma_bytes: usize,
}

/// One stage over `lists` on `chips` chips; `dma(nb)` is the DMA size of a batch of `nb`.
fn stage(
    t: &TimingModel,
    d: &DesignTiming,
    lists: &Lists,
    chips: usize,
    dma: impl Fn(usize) -> usize,
) -> StageCost {
    let (cw, cr) = conversion_per_byte(t);
    let per_chip = d.npipe * d.nvmp;
    let slots = chips * per_chip;
    let depth = d.jmem_depth.max(1);
    let mut c = StageCost::default();
    let mut last = 0.0;
    for (g, &(ni, nj)) in lists.groups.iter().enumerate() {
        let mut left_j = nj;
        while left_j > 0 {
            let nk = left_j.min(depth);
            left_j -= nk;
            c.write_s += regs(t, REG_WRITES_PER_JLOAD) + t.pio_seconds(nk * d.jbytes);
            c.pio_bytes += nk * d.jbytes;
            c.conversion_s += cw * (nk * d.jbytes) as f64;
            if g == 0 {
                c.edges_s += cw * (nk * d.jbytes) as f64;
            }
            let mut left_i = ni;
            while left_i > 0 {
                let nb = left_i.min(slots);
                left_i -= nb;
                let mut rest = nb;
                while rest > 0 {
                    let on_chip = rest.min(per_chip);
                    rest -= on_chip;
                    c.write_s += t.pio_seconds(on_chip * d.ibytes);
                }
                c.write_s += regs(t, REG_WRITES_PER_BATCH);
                c.pio_bytes += nb * d.ibytes;
                c.fpga_s += t.run_seconds((nk * d.nvmp) as u64 + d.latency);
                let bytes = dma(nb);
                c.read_s += t.dma_seconds(bytes);
                c.dma_bytes += bytes;
                c.conversion_s += cw * (nb * d.ibytes) as f64 + cr * (nb * d.fbytes) as f64;
                if g == 0 {
                    c.edges_s += cw * (nb * d.ibytes) as f64;
                }
                last = cr * (nb * d.fbytes) as f64;
            }
        }
    }
    c.edges_s += last;
    c
}

/// Both stages at once: stage 1 of group `k` on chips 0 and 1 in the same runs as stage 2
/// of group `k - lag` on chips 2 and 3 (per-chip designs, `NJ` and `NI`; j-lists written
/// to each pair through `JMEM_CHIPMASK`; one DMA of both pairs' results per run). A run
/// lasts as long as the longer side's list.
fn concurrent(t: &TimingModel, d: [&DesignTiming; 2], lists: &Lists) -> StageCost {
    let (cw, cr) = conversion_per_byte(t);
    let g = lists.groups.len();
    let lag = lists.lag.max(1);
    let mut c = StageCost::default();
    let mut last = 0.0;
    for k in 0..g + lag {
        // (design, |i|, |j|) of each side active in this step.
        let sides: Vec<(&DesignTiming, usize, usize)> =
            [(0usize, Some(k)), (1, k.checked_sub(lag))]
                .into_iter()
                .filter_map(|(s, grp)| {
                    let (ni, nj) = *lists.groups.get(grp?)?;
                    Some((d[s], ni, nj))
                })
                .collect();
        let chunks = sides
            .iter()
            .map(|(d, _, nj)| nj.div_ceil(d.jmem_depth.max(1)))
            .max()
            .unwrap_or(0);
        for ch in 0..chunks {
            // Each side's chunk `ch` (if it has one).
            let part: Vec<(&DesignTiming, usize, usize)> = sides
                .iter()
                .filter_map(|&(d, ni, nj)| {
                    let depth = d.jmem_depth.max(1);
                    let nk = nj.saturating_sub(ch * depth).min(depth);
                    (nk > 0).then_some((d, ni, nk))
                })
                .collect();
            for &(d, _, nk) in &part {
                c.write_s += regs(t, REG_WRITES_PER_JLOAD) + t.pio_seconds(nk * d.jbytes);
                c.pio_bytes += nk * d.jbytes;
                c.conversion_s += cw * (nk * d.jbytes) as f64;
                if k == 0 {
                    c.edges_s += cw * (nk * d.jbytes) as f64;
                }
            }
            let per_side = PAPER_CHIPS_PER_STAGE;
            let batches = part
                .iter()
                .map(|(d, ni, _)| ni.div_ceil(per_side * d.npipe * d.nvmp))
                .max()
                .unwrap_or(0);
            for b in 0..batches {
                let mut clocks = 0u64;
                let mut words = 0usize;
                let mut results = 0usize;
                for &(d, ni, nk) in &part {
                    let per_chip = d.npipe * d.nvmp;
                    let slots = per_side * per_chip;
                    let nb = ni.saturating_sub(b * slots).min(slots);
                    if nb == 0 {
                        continue;
                    }
                    let mut rest = nb;
                    while rest > 0 {
                        let on_chip = rest.min(per_chip);
                        rest -= on_chip;
                        c.write_s += t.pio_seconds(on_chip * d.ibytes);
                    }
                    c.pio_bytes += nb * d.ibytes;
                    c.conversion_s += cw * (nb * d.ibytes) as f64 + cr * (nb * d.fbytes) as f64;
                    clocks = clocks.max((nk * d.nvmp) as u64 + d.latency);
                    words += nb * d.fbytes / 8;
                    results = nb * d.fbytes;
                }
                c.write_s += regs(t, REG_WRITES_PER_BATCH);
                c.fpga_s += t.run_seconds(clocks);
                let bytes = (32 + 8 * words).next_multiple_of(8);
                c.read_s += t.dma_seconds(bytes);
                c.dma_bytes += bytes;
                last = cr * results as f64;
            }
        }
    }
    c.edges_s += last;
    c
}

/// The modelled time of one step (both stages and the host), by part.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct StepTime {
    /// Particles.
    pub n: usize,
    /// Group size asked for.
    pub n_group: usize,
    /// PIO writes (j-lists, i-particles, registers), seconds.
    pub write_s: f64,
    /// DMA reads of the results, seconds.
    pub read_s: f64,
    /// Configuring the chips, seconds.
    pub config_s: f64,
    /// Host format conversion not hidden behind the board, seconds.
    pub conversion_s: f64,
    /// Pipelines computing, seconds.
    pub fpga_s: f64,
    /// Host work (neighbour search, the step between the stages), seconds.
    pub host_s: f64,
    /// The step.
    pub total_s: f64,
    /// Bytes written by PIO (j, i; registers and configuration not counted).
    pub pio_bytes: usize,
    /// Bytes read by DMA.
    pub dma_bytes: usize,
}

impl StepTime {
    fn new(n_group: usize, s: [StageCost; 2], n: usize) -> StepTime {
        StepTime {
            n,
            n_group,
            write_s: s[0].write_s + s[1].write_s,
            read_s: s[0].read_s + s[1].read_s,
            fpga_s: s[0].fpga_s + s[1].fpga_s,
            pio_bytes: s[0].pio_bytes + s[1].pio_bytes,
            dma_bytes: s[0].dma_bytes + s[1].dma_bytes,
            ..StepTime::default()
        }
    }

    fn close(mut self) -> StepTime {
        self.total_s = self.write_s
            + self.read_s
            + self.config_s
            + self.conversion_s
            + self.fpga_s
            + self.host_s;
        self
    }

    /// Transfer time as the seed counts it: writes, reads, configuration and the
    /// conversion in them.
    pub fn transfer_s(&self) -> f64 {
        self.write_s + self.read_s + self.config_s + self.conversion_s
    }

    /// The board's part: the step without the host work.
    pub fn board_s(&self) -> f64 {
        self.total_s - self.host_s
    }

    /// Shares of the step: transfer, FPGA, host.
    pub fn shares(&self) -> [f64; 3] {
        [
            self.transfer_s() / self.total_s,
            self.fpga_s / self.total_s,
            self.host_s / self.total_s,
        ]
    }
}

/// The paper's host time for `n` particles: the seed's 17 % of 8 s at N = 5 x 10^5,
/// scaled with N.
pub fn paper_host_s(n: usize) -> f64 {
    PAPER_SHARES[2] * PAPER_STEP_S * n as f64 / PAPER_N as f64
}

/// The paper's schedule (module text). The conversion at the seed's rates is charged in
/// full, split between writes and reads as it arises.
pub fn paper(t: &TimingModel, d: [&DesignTiming; 2], lists: &Lists) -> StepTime {
    let s = d.map(|d| {
        let block = NCHIP * d.npipe * d.nvmp * FDIM * 8;
        stage(t, d, lists, PAPER_CHIPS_PER_STAGE, |_| block)
    });
    let mut out = StepTime::new(lists.n_group, s, lists.n);
    out.conversion_s = s[0].conversion_s + s[1].conversion_s;
    out.host_s = paper_host_s(lists.n);
    out.close()
}

/// Seconds to configure the four chips once with one XC2VP70 bitstream (`CFG_DATA_ALL`,
/// 32-bit stores).
pub fn config_seconds(t: &TimingModel) -> f64 {
    t.pio_seconds_at(XC2VP70_CONFIG_BYTES, 4)
}

/// Where our schedule runs the two stages.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Layout {
    /// Each stage's design on all four chips, the board configured twice a step (what
    /// the runtime's `Device::Board` does).
    PerStage,
    /// Stage 1 on two chips, stage 2 on the other two, both loaded once (the paper's
    /// layout; modelled only: the runtime loads one design on all four chips).
    Split,
    /// The split layout with both stages in the same runs, stage 2 trailing stage 1 by
    /// [`Lists::lag`] groups (modelled only).
    Concurrent,
}

impl Layout {
    /// The name in tables.
    pub fn name(self) -> &'static str {
        match self {
            Layout::PerStage => "4+4",
            Layout::Split => "2|2",
            Layout::Concurrent => "2&2",
        }
    }
}

/// Our schedule (module text) in `layout` with `host_s` of host work per step.
pub fn ours_in(
    t: &TimingModel,
    d: [&DesignTiming; 2],
    lists: &Lists,
    host_s: f64,
    layout: Layout,
) -> StepTime {
    let chips = match layout {
        Layout::PerStage => NCHIP,
        Layout::Split | Layout::Concurrent => PAPER_CHIPS_PER_STAGE,
    };
    let s = if layout == Layout::Concurrent {
        [concurrent(t, d, lists), StageCost::default()]
    } else {
        d.map(|d| {
            stage(t, d, lists, chips, |nb| {
                (32 + nb * d.fbytes).next_multiple_of(8)
            })
        })
    };
    let mut out = StepTime::new(lists.n_group, s, lists.n);
    if layout == Layout::PerStage {
        out.config_s = 2.0 * config_seconds(t);
    }
    let board = out.write_s + out.read_s + out.config_s + out.fpga_s;
    let conv = s[0].conversion_s + s[1].conversion_s;
    let edges = s[0].edges_s + s[1].edges_s;
    out.conversion_s = ((conv - board).max(0.0) + edges).min(conv);
    out.host_s = host_s;
    out.close()
}

/// Our schedule in the faster layout.
pub fn ours(
    t: &TimingModel,
    d: [&DesignTiming; 2],
    lists: &Lists,
    host_s: f64,
) -> (StepTime, Layout) {
    [Layout::PerStage, Layout::Split, Layout::Concurrent]
        .map(|l| (ours_in(t, d, lists, host_s, l), l))
        .into_iter()
        .min_by(|a, b| a.0.total_s.total_cmp(&b.0.total_s))
        .unwrap_or_else(|| {
            (
                ours_in(t, d, lists, host_s, Layout::PerStage),
                Layout::PerStage,
            )
        })
}

/// The bound of a schedule: its bus time and its pipeline time, and the streaming bus
/// time of its bytes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Bound {
    /// Every transfer the schedule makes at the modelled bus's costs, seconds.
    pub bus_s: f64,
    /// Its runs, seconds.
    pub pipelines_s: f64,
    /// The larger.
    pub bound_s: f64,
    /// Its bytes at the peak rates (PIO in 64-byte lines, DMA streaming), seconds.
    pub streaming_bus_s: f64,
    /// The board time over the bound.
    pub ratio: f64,
}

/// The bound of `s` on the board `t`.
pub fn bound(t: &TimingModel, s: &StepTime) -> Bound {
    let bus_s = s.write_s + s.read_s + s.config_s;
    let bound_s = bus_s.max(s.fpga_s);
    Bound {
        bus_s,
        pipelines_s: s.fpga_s,
        bound_s,
        streaming_bus_s: (s.pio_bytes + XC2VP70_CONFIG_BYTES * usize::from(s.config_s > 0.0) * 2)
            as f64
            / t.pio_rate_at(64)
            + s.dma_bytes as f64 / t.dma_bytes_per_s,
        ratio: s.board_s() / bound_s,
    }
}

/// The two PIO paths of the driver for the j-lists and i-particles (register writes are
/// 4-byte stores on both): `(name, bytes per store)`. Write-combining (64-byte
/// transactions, the seed's measured 220 MB/s) is what `VfioOptions::write_combining`
/// (the default) gives where the platform maps the BAR so; the uncached mapping's 64-bit
/// stores (43 MB/s) are what it falls back to otherwise, and the mock's default model.
pub const BUSES: [(&str, usize); 2] = [("write-combining", 64), ("uncached 64-bit stores", 8)];

/// The board `t` with PIO bursts of `access` bytes per store.
pub fn on_bus(t: &TimingModel, access: usize) -> TimingModel {
    TimingModel {
        pio_access_bytes: access,
        ..*t
    }
}

/// The two schedules on one bus: the paper's on its lists (n_group 128) and ours, the
/// fastest board time over the lists given (and, apart, the runtime's own layout, 4+4).
#[derive(Debug, Clone, Serialize)]
pub struct SameBus {
    /// The bus's name ([`BUSES`]).
    pub bus: &'static str,
    /// Its PIO rate for bursts, bytes per second.
    pub pio_rate: f64,
    /// The paper's schedule (its n_group, 128).
    pub paper: StepTime,
    /// The paper's schedule at the n_group of the lists given that is best for it on
    /// this bus (for comparison: the target is against [`SameBus::paper`]).
    pub paper_best: StepTime,
    /// Ours, the fastest board time, and its layout.
    pub ours: StepTime,
    /// The layout of [`SameBus::ours`].
    pub layout: Layout,
    /// Ours in the runtime's layout (4+4), the fastest board time.
    pub runtime: StepTime,
    /// What-if, modelled only: ours with the j-particles packed densely ([`dense_j`]).
    pub ours_dense: StepTime,
}

impl SameBus {
    /// Our board time within half the seed's 8 s (scaled with N): the target.
    pub fn meets_paper_target(&self) -> bool {
        self.ours.board_s() <= 0.5 * PAPER_STEP_S * self.ours.n as f64 / PAPER_N as f64
    }

    /// Our board time within half the paper's schedule's on the same bus.
    pub fn meets_same_bus_target(&self) -> bool {
        self.ours.board_s() <= 0.5 * self.paper.board_s()
    }
}

/// [`SameBus`] on the bus of `access` bytes per store, from the board `t`: the paper's
/// schedule on `paper_lists`, ours over `lists` with `host_s(lists)` of host work.
pub fn same_bus(
    t: &TimingModel,
    (bus, access): (&'static str, usize),
    d: [&DesignTiming; 2],
    paper_lists: &Lists,
    lists: &[Lists],
    host_s: impl Fn(&Lists) -> f64,
) -> SameBus {
    let t = on_bus(t, access);
    let by_board = |a: &StepTime, b: &StepTime| a.board_s().total_cmp(&b.board_s());
    let (best, layout) = lists
        .iter()
        .map(|l| ours(&t, d, l, host_s(l)))
        .min_by(|a, b| by_board(&a.0, &b.0))
        .unwrap_or_else(|| ours(&t, d, paper_lists, host_s(paper_lists)));
    let runtime = lists
        .iter()
        .map(|l| ours_in(&t, d, l, host_s(l), Layout::PerStage))
        .min_by(by_board)
        .unwrap_or_else(|| ours_in(&t, d, paper_lists, host_s(paper_lists), Layout::PerStage));
    let paper_best = lists
        .iter()
        .map(|l| paper(&t, d, l))
        .min_by(by_board)
        .unwrap_or_else(|| paper(&t, d, paper_lists));
    let dd = d.map(dense_j);
    let ours_dense = lists
        .iter()
        .map(|l| ours(&t, [&dd[0], &dd[1]], l, host_s(l)).0)
        .min_by(by_board)
        .unwrap_or_else(|| ours(&t, [&dd[0], &dd[1]], paper_lists, host_s(paper_lists)).0);
    SameBus {
        bus,
        pio_rate: t.pio_rate_at(access),
        paper: paper(&t, d, paper_lists),
        paper_best,
        ours: best,
        layout,
        runtime,
        ours_dense,
    }
}

/// The design `d` with its j-particle's float(8, 16) values packed densely, 26 bits each,
/// into 32-bit words (a what-if of the model: the shipped layout gives each value a
/// 32-bit word of its own).
pub fn dense_j(d: &DesignTiming) -> DesignTiming {
    let values = d.jbytes / 4;
    DesignTiming {
        jbytes: (values * FLOAT_8_16_BITS).div_ceil(32) * 4,
        ..*d
    }
}

/// Seconds of our host step between the stages for `p` (one thread, this machine), on a
/// stand-in density (the host step's cost does not depend on the values).
pub fn host_step_seconds(p: &Particles) -> Result<f64, CtlError> {
    let n = p.len();
    let d = Density {
        rho: vec![1.0; n],
        rho_divv: vec![0.01; n],
        rho_curl: vec![[0.01; 3]; n],
        nnb: vec![NEIGHBOURS; n],
    };
    let sph = Sph::new(
        5.0 / 3.0,
        Algorithm::B {
            n_group: PAPER_N_GROUP,
        },
    )
    .map_err(|e| CtlError::Setup(e.to_string()))?;
    let t = Clock::start();
    let s = sph
        .host_step(p, &d)
        .map_err(|e| CtlError::Setup(e.to_string()))?;
    std::hint::black_box(s);
    Ok(t.seconds())
}

/// This thread's CPU time where the kernel reports it (`/proc/thread-self/schedstat`),
/// else the wall clock: on a shared machine the wall clock counts other processes too.
struct Clock {
    wall: Instant,
    cpu: Option<f64>,
}

impl Clock {
    fn cpu_seconds() -> Option<f64> {
        let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
        Some(s.split_whitespace().next()?.parse::<f64>().ok()? * 1e-9)
    }

    fn start() -> Clock {
        Clock {
            wall: Instant::now(),
            cpu: Clock::cpu_seconds(),
        }
    }

    fn seconds(&self) -> f64 {
        match (self.cpu, Clock::cpu_seconds()) {
            (Some(a), Some(b)) => b - a,
            _ => self.wall.elapsed().as_secs_f64(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::timing::board_at;

    fn design() -> DesignTiming {
        DesignTiming {
            npipe: 2,
            nvmp: 1,
            latency: 27,
            jbytes: 32,
            ibytes: 28,
            fbytes: 24,
            flops: 80.0,
            jmem_depth: 100,
        }
    }

    fn toy() -> Lists {
        Lists {
            n: 13,
            n_group: 8,
            groups: vec![(9, 150), (4, 40)],
            lag: 1,
            plan_s: 0.0,
        }
    }

    #[test]
    fn a_stage_charges_every_list_chunk_and_batch() {
        let t = board_at(133.3e6);
        let d = design();
        let c = stage(&t, &d, &toy(), 2, |_| 512);
        // Group 1: j chunks of 100 and 50, each with batches of 4, 4, 1 i; group 2: one
        // chunk of 40, one batch of 4.
        let runs = [100.0, 100.0, 100.0, 50.0, 50.0, 50.0, 40.0];
        let fpga: f64 = runs.iter().map(|nj| (nj + 27.0) / 133.3e6).sum();
        assert!((c.fpga_s - fpga).abs() < 1e-15, "{c:?}");
        assert!((c.read_s - 7.0 * t.dma_seconds(512)).abs() < 1e-15);
        let i_bursts =
            2.0 * (4.0 * t.pio_seconds(2 * 28) + t.pio_seconds(28)) + 2.0 * t.pio_seconds(2 * 28);
        let write = 3.0 * regs(&t, REG_WRITES_PER_JLOAD)
            + t.pio_seconds(100 * 32)
            + t.pio_seconds(50 * 32)
            + t.pio_seconds(40 * 32)
            + 7.0 * regs(&t, REG_WRITES_PER_BATCH)
            + i_bursts;
        assert!(
            (c.write_s - write).abs() < 1e-15,
            "{} vs {write}",
            c.write_s
        );
        assert_eq!(c.pio_bytes, 190 * 32 + 2 * 9 * 28 + 4 * 28);
        assert_eq!(c.dma_bytes, 7 * 512);
    }

    #[test]
    fn ours_hides_conversion_and_never_loses_pipeline_time() {
        let t = board_at(133.3e6);
        let d = design();
        let l = toy();
        let p = paper(&t, [&d, &d], &l);
        let o = ours_in(&t, [&d, &d], &l, 0.0, Layout::PerStage);
        // Four chips a stage: fewer runs, the same pairs.
        assert!(
            o.fpga_s < p.fpga_s && o.fpga_s > 0.5 * p.fpga_s,
            "{o:?} {p:?}"
        );
        assert!(o.conversion_s < p.conversion_s);
        assert!((o.config_s - 2.0 * config_seconds(&t)).abs() < 1e-15);
        let b = bound(&t, &o);
        assert!(b.bound_s <= o.board_s() && b.ratio >= 1.0);
        assert!(b.streaming_bus_s < b.bus_s);
        let sh = p.shares();
        assert!((sh.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        // On this small a list the configuration outweighs the runs saved: a 2 + 2
        // layout is chosen; the split one is never slower than the paper's schedule, the
        // concurrent one never slower than the split one.
        let (best, layout) = ours(&t, [&d, &d], &l, 0.0);
        assert_ne!(layout, Layout::PerStage);
        let split = ours_in(&t, [&d, &d], &l, 0.0, Layout::Split);
        let both = ours_in(&t, [&d, &d], &l, 0.0, Layout::Concurrent);
        assert!(best.total_s <= split.total_s && best.total_s <= both.total_s);
        assert_eq!(split.fpga_s, p.fpga_s);
        assert!(split.total_s < p.total_s - p.host_s);
        assert!(both.fpga_s <= split.fpga_s && both.read_s < split.read_s);
        assert_eq!(split.config_s, 0.0);
        assert_eq!(both.config_s, 0.0);
        assert_eq!(both.pio_bytes, split.pio_bytes);
    }

    #[test]
    fn concurrent_runs_pair_the_stages_with_the_lag() {
        let t = board_at(133.3e6);
        let d = DesignTiming {
            jmem_depth: 16384,
            ..design()
        };
        let l = Lists {
            n: 8,
            n_group: 4,
            groups: vec![(4, 100), (4, 60)],
            lag: 1,
            plan_s: 0.0,
        };
        let c = concurrent(&t, [&d, &d], &l);
        // Runs: stage 1 of group 0; stage 1 of group 1 with stage 2 of group 0; stage 2
        // of group 1.
        let fpga = (100.0 + 100.0 + 60.0 + 3.0 * 27.0) / 133.3e6;
        assert!((c.fpga_s - fpga).abs() < 1e-15, "{c:?}");
        let dma = |nb: usize| t.dma_seconds(32 + nb * 24);
        assert!((c.read_s - dma(4) - dma(8) - dma(4)).abs() < 1e-15);
        assert_eq!(c.pio_bytes, 2 * (160 * 32 + 8 * 28));
        let lagged = Lists { lag: 2, ..l };
        let c2 = concurrent(&t, [&d, &d], &lagged);
        // No pairing left: four runs.
        assert!((c2.fpga_s - (2.0 * 100.0 + 2.0 * 60.0 + 4.0 * 27.0) / 133.3e6).abs() < 1e-15);
    }

    /// The same-bus comparison charges both schedules the bus: the uncached path is
    /// slower for both, its PIO rate is the mock's 43 MB/s against 220, and each side is
    /// what [`paper`] and [`ours`] give on that board.
    #[test]
    fn both_schedules_pay_the_same_bus() {
        let t = board_at(133.3e6);
        let d = DesignTiming {
            jmem_depth: 16384,
            ..design()
        };
        let l = toy();
        let [wc, uc] =
            BUSES.map(|b| same_bus(&t, b, [&d, &d], &l, std::slice::from_ref(&l), |_| 0.0));
        assert!((wc.pio_rate / 220e6 - 1.0).abs() < 1e-9, "{}", wc.pio_rate);
        assert!((uc.pio_rate / 43e6 - 1.0).abs() < 0.01, "{}", uc.pio_rate);
        assert!(uc.paper.write_s > 2.0 * wc.paper.write_s);
        assert!(uc.ours.write_s > 2.0 * wc.ours.write_s);
        assert_eq!(wc.paper, paper(&t, [&d, &d], &l));
        let tu = on_bus(&t, 8);
        assert_eq!(uc.paper, paper(&tu, [&d, &d], &l));
        assert_eq!(uc.ours, ours(&tu, [&d, &d], &l, 0.0).0);
        assert_eq!(
            uc.runtime,
            ours_in(&tu, [&d, &d], &l, 0.0, Layout::PerStage)
        );
        // The targets are what they say.
        let half = uc.ours.board_s() <= 0.5 * uc.paper.board_s();
        assert_eq!(uc.meets_same_bus_target(), half);
        // Scaled with N: 13 particles get 13 / 5e5 of the seed's 8 s.
        let scaled = 0.5 * PAPER_STEP_S * 13.0 / PAPER_N as f64;
        assert_eq!(wc.meets_paper_target(), wc.ours.board_s() <= scaled);
        assert!(!uc.meets_paper_target(), "{} s", uc.ours.board_s());
        // 8 values of 26 bits in 7 words instead of 8; fewer PIO bytes, the same runs.
        assert_eq!(dense_j(&d).jbytes, 28);
        assert!(uc.ours_dense.pio_bytes < uc.ours.pio_bytes);
        assert!(uc.ours_dense.board_s() < uc.ours.board_s());
    }

    #[test]
    fn the_lag_covers_every_list() {
        use progrape::sph::Group;
        let g = |i: &[u32], j: &[u32]| Group {
            i: i.to_vec(),
            j: j.to_vec(),
        };
        let groups = [
            g(&[0, 1], &[0, 1, 2]),
            g(&[2, 3], &[1, 2, 3, 4]),
            g(&[4], &[3, 4]),
        ];
        assert_eq!(lag(&groups), 2);
        let own = [g(&[0, 1], &[0, 1]), g(&[2], &[1, 2])];
        assert_eq!(lag(&own), 1);
    }

    /// The stage cost of our schedule is what the mock board charges the runtime for
    /// stage 1 of algorithm B (`Device::Board`, the design loaded beforehand).
    #[test]
    fn our_stage_matches_the_mock_clock() {
        use progrape::sph::Device;
        use progrape::{MockOptions, OpenOptions, Session, Target};
        let p = lattice(1500);
        let sph = Sph::new(5.0 / 3.0, Algorithm::B { n_group: 64 }).expect("settings");
        let plan = sph.plan(&p).expect("plan");
        let lists = Lists {
            n: p.len(),
            n_group: 64,
            groups: plan.groups.iter().map(|g| (g.i.len(), g.j.len())).collect(),
            lag: lag(&plan.groups),
            plan_s: 0.0,
        };
        let mut s = Session::open_with(
            Target::Mock(MockOptions::default()),
            &OpenOptions::default(),
        )
        .expect("mock");
        s.load_shipped("sph_density").expect("load");
        let m = s.mock().expect("mock").clone();
        let t0 = m.elapsed_seconds();
        sph.density(&mut Device::Board(&mut s), &p, &plan)
            .expect("stage 1");
        let mock = m.elapsed_seconds() - t0;
        let d = DesignTiming::of_shipped("sph_density", 80.0).expect("design");
        let c = stage(&m.timing(), &d, &lists, NCHIP, |nb| {
            (32 + nb * d.fbytes).next_multiple_of(8)
        });
        let model = c.write_s + c.read_s + c.fpga_s;
        eprintln!(
            "stage 1, N = 1500, {} groups: model {model:.6} s, mock {mock:.6} s",
            lists.groups.len()
        );
        assert!(
            (model / mock - 1.0).abs() < 0.05,
            "model {model} s, mock {mock} s"
        );
    }

    #[test]
    fn the_lattice_has_the_neighbour_count() {
        let p = lattice(4096);
        assert_eq!(p.len(), 4096);
        p.validate().expect("valid particles");
        // Inside (away from the faces), about NEIGHBOURS within 2h.
        let two_h = 2.0 * p.h[0];
        let inside: Vec<usize> = (0..p.len())
            .filter(|&k| {
                p.x[k]
                    .iter()
                    .all(|&c| c > two_h + 0.07 && c < 1.0 - two_h - 0.07)
            })
            .collect();
        assert!(inside.len() > 100);
        let mean = inside
            .iter()
            .map(|&k| {
                p.x.iter()
                    .filter(|y| {
                        let d: f64 = (0..3).map(|a| (p.x[k][a] - y[a]).powi(2)).sum();
                        d.sqrt() < two_h
                    })
                    .count() as f64
            })
            .sum::<f64>()
            / inside.len() as f64;
        assert!((mean / NEIGHBOURS - 1.0).abs() < 0.1, "mean {mean}");
    }
}
