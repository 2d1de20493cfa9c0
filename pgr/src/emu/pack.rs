//! Device words on the bus: the 32-bit words of the j-memory and i-register windows and
//! the 64-bit result words of a DMA block, laid out by the interface's packing rule
//! ([`Interface::packing`]: i and j in 32-bit words, results in 64-bit words, as the
//! `.pgb` container's `JWORDS`, `IWORDS` and `FWORDS` count them).
//!
//! Two users share this one layout, so that they cannot disagree:
//!
//! - the mock chip (`progrape_mock::pgr_engine::PgrEngine`) unpacks the window words into
//!   [`DeviceWords`] and packs the accumulators into result words;
//! - the host ([`HostCodec`]) converts `f64` arrays to device words with `pgr::emu`
//!   ([`Emulator::encode`]), packs them for the windows, and unpacks and decodes the
//!   result words ([`Emulator::decode`]).
//!
//! Both the mock device and the runtime (`progrape`) depend on `pgr`, so the one layout
//! lives here, beside the conversions it packs.
//!
//! # Layout
//!
//! Slot `k` of [`Packing::slots`] is element `k` of a particle's [`DeviceWords`] row (both
//! follow the declaration order of the role's variables, a vector in element order). An
//! element of width `w <= W` sits at bits `bit .. bit + w` of word `word`; a wider one takes
//! `ceil(w / W)` words from `word` on, low bits first. Bits of a word that no slot covers
//! are 0 when packed and ignored when unpacked (the chip wires only the slots' bits).

use std::collections::BTreeMap;

use super::{DeviceWords, EmuError, Emulator, Extremes, HostArrays};
use crate::ir::{Interface, Packing, Pipeline, Role};

/// Why words could not be packed or unpacked, or host values converted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PackError {
    /// The interface cannot be laid out on this bus (an element wider than 128 bits, or a
    /// packing that disagrees with the emulator's rows).
    #[error("interface `{name}`: {reason}")]
    Layout {
        /// The pipeline.
        name: String,
        /// What is wrong.
        reason: String,
    },
    /// Words of the wrong count for the particles.
    #[error("{role} words: {got} words given, {n} particles of {per} words need {needed}")]
    Count {
        /// `i`, `j` or `result`.
        role: &'static str,
        /// Words given.
        got: usize,
        /// Particles.
        n: usize,
        /// Words per particle.
        per: usize,
        /// Words needed.
        needed: usize,
    },
    /// Device words whose shape is not the role's.
    #[error("{role} device words: {reason}")]
    Shape {
        /// `i`, `j` or `result`.
        role: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// A device word with bits above its slot's width (a bug of whoever made it).
    #[error(
        "{role} particle {particle}, slot {slot} (`{var}[{elem}]`): word {word:#x} does not fit \
         its {width} bits"
    )]
    TooWide {
        /// `i`, `j` or `result`.
        role: &'static str,
        /// Particle index.
        particle: usize,
        /// Slot index.
        slot: usize,
        /// The variable.
        var: String,
        /// Its element.
        elem: u32,
        /// The word.
        word: u128,
        /// The slot's width.
        width: u32,
    },
    /// The emulator refused a conversion (a host value without representation, a missing
    /// array, an unknown parameter).
    #[error(transparent)]
    Emu(#[from] EmuError),
}

fn role_name(role: Role) -> &'static str {
    match role {
        Role::I => "i",
        Role::J => "j",
        Role::Result => "result",
    }
}

/// The bus layout of one interface: i- and j-particles in 32-bit words, results in
/// 64-bit words.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BusLayout {
    name: String,
    /// i, j, result.
    packings: [Packing; 3],
}

fn idx(role: Role) -> usize {
    match role {
        Role::I => 0,
        Role::J => 1,
        Role::Result => 2,
    }
}

/// The bits of a `bits`-bit word (`bits` in 1..=128).
fn mask(bits: u32) -> u128 {
    if bits >= 128 {
        u128::MAX
    } else {
        (1u128 << bits) - 1
    }
}

impl BusLayout {
    /// The layout of `iface`: [`Interface::packing`] of i and j at 32 bits and of the
    /// results at 64 bits. Refuses an element wider than 128 bits (a device word is a
    /// `u128`).
    pub fn new(iface: &Interface) -> Result<BusLayout, PackError> {
        let packings = [
            iface.packing(Role::I, 32),
            iface.packing(Role::J, 32),
            iface.packing(Role::Result, 64),
        ];
        for p in &packings {
            if let Some(s) = p.slots.iter().find(|s| s.width == 0 || s.width > 128) {
                return Err(PackError::Layout {
                    name: iface.name.clone(),
                    reason: format!(
                        "`{}[{}]` is {} bits wide; bus slots hold 1 to 128 bits",
                        s.var, s.elem, s.width
                    ),
                });
            }
        }
        Ok(BusLayout {
            name: iface.name.clone(),
            packings,
        })
    }

    /// The packing of `role` (32-bit words for i and j, 64-bit words for results).
    pub fn packing(&self, role: Role) -> &Packing {
        &self.packings[idx(role)]
    }

    /// Bus words per particle of `role`: `IWORDS`, `JWORDS` or `FWORDS`.
    pub fn words(&self, role: Role) -> usize {
        self.packing(role).words as usize
    }

    /// Elements per particle of `role` (the length of a [`DeviceWords`] row).
    pub fn elements(&self, role: Role) -> usize {
        self.packing(role).slots.len()
    }

    /// Checks that `emu`'s device rows have this layout's element counts.
    pub fn check_emulator(&self, emu: &Emulator) -> Result<(), PackError> {
        for role in [Role::I, Role::J, Role::Result] {
            if emu.per_particle(role) != self.elements(role) {
                return Err(PackError::Layout {
                    name: self.name.clone(),
                    reason: format!(
                        "the emulator has {} {} elements per particle, the packing {}",
                        emu.per_particle(role),
                        role_name(role),
                        self.elements(role)
                    ),
                });
            }
        }
        Ok(())
    }

    fn check_rows(&self, role: Role, dev: &DeviceWords) -> Result<(), PackError> {
        let per = self.elements(role);
        if dev.per_particle != per || dev.words.len() != dev.n.saturating_mul(per) {
            return Err(PackError::Shape {
                role: role_name(role),
                reason: format!(
                    "expected {per} elements per particle, got {} words for {} particles of {}",
                    dev.words.len(),
                    dev.n,
                    dev.per_particle
                ),
            });
        }
        Ok(())
    }

    /// Packs device rows into bus words of the role's width, `W` bits in the low bits of
    /// each `u64`, appended to `out`.
    fn pack_generic(
        &self,
        role: Role,
        dev: &DeviceWords,
        out: &mut Vec<u64>,
    ) -> Result<(), PackError> {
        self.check_rows(role, dev)?;
        let p = self.packing(role);
        let (w, per_words, per) = (p.word_bits, p.words as usize, p.slots.len());
        let base = out.len();
        out.resize(base + dev.n * per_words, 0);
        for particle in 0..dev.n {
            let row = &dev.words[particle * per..(particle + 1) * per];
            let dst = &mut out[base + particle * per_words..base + (particle + 1) * per_words];
            for (k, (slot, &word)) in p.slots.iter().zip(row).enumerate() {
                if word & !mask(slot.width) != 0 {
                    return Err(PackError::TooWide {
                        role: role_name(role),
                        particle,
                        slot: k,
                        var: slot.var.clone(),
                        elem: slot.elem,
                        word,
                        width: slot.width,
                    });
                }
                let first = slot.word as usize;
                if slot.width <= w {
                    // Fits one word at `bit` (the packing rule never lets it straddle).
                    dst[first] |= (word as u64) << slot.bit;
                } else {
                    for k in 0..slot.width.div_ceil(w) as usize {
                        dst[first + k] = ((word >> (k as u32 * w)) & mask(w)) as u64;
                    }
                }
            }
        }
        Ok(())
    }

    /// Unpacks `n` particles of bus words (`W` bits in the low bits of each `u64`).
    fn unpack_generic(
        &self,
        role: Role,
        words: &[u64],
        n: usize,
    ) -> Result<DeviceWords, PackError> {
        let p = self.packing(role);
        let (w, per_words, per) = (p.word_bits, p.words as usize, p.slots.len());
        let needed = n.saturating_mul(per_words);
        if words.len() != needed {
            return Err(PackError::Count {
                role: role_name(role),
                got: words.len(),
                n,
                per: per_words,
                needed,
            });
        }
        let mut out = vec![0u128; n * per];
        for particle in 0..n {
            let src = &words[particle * per_words..(particle + 1) * per_words];
            let row = &mut out[particle * per..(particle + 1) * per];
            for (slot, dst) in p.slots.iter().zip(row.iter_mut()) {
                let first = slot.word as usize;
                *dst = if slot.width <= w {
                    (u128::from(src[first]) >> slot.bit) & mask(slot.width)
                } else {
                    let mut v = 0u128;
                    for k in 0..slot.width.div_ceil(w) as usize {
                        v |= (u128::from(src[first + k]) & mask(w)) << (k as u32 * w);
                    }
                    v & mask(slot.width)
                };
            }
        }
        Ok(DeviceWords {
            n,
            per_particle: per,
            words: out,
        })
    }

    /// i- or j-particles' device words to the window's 32-bit words, particle after
    /// particle (`n * IWORDS` or `n * JWORDS` words), appended to `out`. Refuses a
    /// result role, rows of the wrong shape and words wider than their slot.
    pub fn pack32(
        &self,
        role: Role,
        dev: &DeviceWords,
        out: &mut Vec<u32>,
    ) -> Result<(), PackError> {
        self.input_role(role)?;
        let mut wide = Vec::new();
        self.pack_generic(role, dev, &mut wide)?;
        // 32-bit packing: every word holds at most 32 bits.
        out.extend(wide.into_iter().map(|v| v as u32));
        Ok(())
    }

    /// The window's 32-bit words of `n` i- or j-particles back to device words (bits that
    /// no slot covers are ignored).
    pub fn unpack32(&self, role: Role, words: &[u32], n: usize) -> Result<DeviceWords, PackError> {
        self.input_role(role)?;
        let wide: Vec<u64> = words.iter().map(|&w| u64::from(w)).collect();
        self.unpack_generic(role, &wide, n)
    }

    /// Accumulator words to 64-bit result words (`n * FWORDS`), written into `out`, which
    /// must have exactly that length.
    pub fn pack_results(&self, dev: &DeviceWords, out: &mut [u64]) -> Result<(), PackError> {
        let needed = dev.n.saturating_mul(self.words(Role::Result));
        if out.len() != needed {
            return Err(PackError::Count {
                role: "result",
                got: out.len(),
                n: dev.n,
                per: self.words(Role::Result),
                needed,
            });
        }
        let mut wide = Vec::with_capacity(needed);
        self.pack_generic(Role::Result, dev, &mut wide)?;
        out.copy_from_slice(&wide);
        Ok(())
    }

    /// `n` particles' 64-bit result words back to accumulator words.
    pub fn unpack_results(&self, words: &[u64], n: usize) -> Result<DeviceWords, PackError> {
        self.unpack_generic(Role::Result, words, n)
    }

    fn input_role(&self, role: Role) -> Result<(), PackError> {
        if role == Role::Result {
            return Err(PackError::Shape {
                role: "result",
                reason: "results travel in 64-bit words: use pack_results / unpack_results".into(),
            });
        }
        Ok(())
    }
}

mod fast;

/// The host side of a pipeline on the board: host `f64` arrays to window words, result
/// words to host `f64`, converting exactly as the emulator does.
///
/// [`HostCodec::encode`] is the batched converter (`pack/fast.rs`: a tight loop per
/// format over whole arrays, vectorised with AVX2 where the processor has it);
/// [`HostCodec::encode_reference`], its plain twin, is [`Emulator::encode`] then
/// [`BusLayout::pack32`]. The two give the same words bit for bit and the same errors.
#[derive(Debug, Clone)]
pub struct HostCodec {
    emu: Emulator,
    layout: BusLayout,
    params: BTreeMap<String, f64>,
    /// The batched conversion of i and j at `params` (None: the reference path).
    plans: [Option<fast::Plan>; 2],
}

fn plans(
    emu: &Emulator,
    layout: &BusLayout,
    params: &BTreeMap<String, f64>,
) -> [Option<fast::Plan>; 2] {
    let iface = &emu.pipeline().interface;
    [Role::I, Role::J].map(|r| fast::Plan::new(iface, layout.packing(r), r, params))
}

impl HostCodec {
    /// A codec for `pipeline` at its default parameters.
    pub fn new(pipeline: &Pipeline) -> Result<HostCodec, PackError> {
        let emu = Emulator::new(pipeline)?;
        let layout = BusLayout::new(&pipeline.interface)?;
        layout.check_emulator(&emu)?;
        let params = emu.params(&[])?;
        let plans = plans(&emu, &layout, &params);
        Ok(HostCodec {
            emu,
            layout,
            params,
            plans,
        })
    }

    /// Sets host parameters (GRAPE's `set_range`): the pipeline's defaults with
    /// `overrides` applied. An unknown name is refused and nothing changes.
    pub fn set_params(&mut self, overrides: &[(String, f64)]) -> Result<(), PackError> {
        self.params = self.emu.params(overrides)?;
        self.plans = plans(&self.emu, &self.layout, &self.params);
        Ok(())
    }

    /// The host parameters in use.
    pub fn params(&self) -> &BTreeMap<String, f64> {
        &self.params
    }

    /// The emulator the conversions use.
    pub fn emulator(&self) -> &Emulator {
        &self.emu
    }

    /// The bus layout.
    pub fn layout(&self) -> &BusLayout {
        &self.layout
    }

    /// Host arrays of `role` (i or j) to the window's 32-bit words, particle after
    /// particle: what `Board::write_i` / `Board::write_j` take. The batched converter;
    /// bit for bit [`HostCodec::encode_reference`], errors included (an error names the
    /// particle and the variable, as [`Emulator::encode`] does). A fresh vector each call:
    /// [`HostCodec::encode_into`] reuses the caller's.
    pub fn encode(&self, role: Role, data: &HostArrays) -> Result<Vec<u32>, PackError> {
        let mut out = Vec::new();
        self.encode_into(role, data, &mut out)?;
        Ok(out)
    }

    /// [`HostCodec::encode`] into `out`: its old words are dropped and its capacity is
    /// reused, so that a caller converting every step (a simulation's `set_xmj`) allocates
    /// and page-faults only the first time. On success `out` holds exactly the words of
    /// [`HostCodec::encode`]; on error it is empty (its capacity kept).
    pub fn encode_into(
        &self,
        role: Role,
        data: &HostArrays,
        out: &mut Vec<u32>,
    ) -> Result<(), PackError> {
        if self.batched_into(role, data, &mut [], out) {
            return Ok(());
        }
        self.reference_into(role, data, out)
    }

    /// The batched converter alone: `None` where [`HostCodec::encode`] hands the call to
    /// the reference path (a pipeline with an element wider than 32 bits, a missing or
    /// short array, a value the reference refuses). For tests and benchmarks that must
    /// know which path ran.
    pub fn encode_batched(&self, role: Role, data: &HostArrays) -> Option<Vec<u32>> {
        let mut out = Vec::new();
        self.batched_into(role, data, &mut [], &mut out)
            .then_some(out)
    }

    /// The batched converter into `out` (tracking the extremes of `track`): whether it
    /// decided. If not, `out` is to be overwritten.
    fn batched_into(
        &self,
        role: Role,
        data: &HostArrays,
        track: &mut [fast::Track],
        out: &mut Vec<u32>,
    ) -> bool {
        match self.plans.get(idx(role)).and_then(Option::as_ref) {
            Some(plan) => plan
                .encode_into(&self.emu.pipeline().interface, data, track, out)
                .is_some(),
            None => false,
        }
    }

    /// [`HostCodec::encode`] and [`HostCodec::extremes`] of the result in one pass: the
    /// batched converter finds the extremes while it converts (the reference path, where
    /// it decides, converts and then reads them from the words). Equal to the two calls.
    pub fn encode_with_extremes(
        &self,
        role: Role,
        data: &HostArrays,
    ) -> Result<(Vec<u32>, Extremes), PackError> {
        let mut out = Vec::new();
        let ext = self.encode_with_extremes_into(role, data, &mut out)?;
        Ok((out, ext))
    }

    /// [`HostCodec::encode_with_extremes`] into `out`, reused as by
    /// [`HostCodec::encode_into`]: on success `out` holds the words and the extremes are
    /// returned; on error `out` is empty (its capacity kept).
    pub fn encode_with_extremes_into(
        &self,
        role: Role,
        data: &HostArrays,
        out: &mut Vec<u32>,
    ) -> Result<Extremes, PackError> {
        if self.plans.get(idx(role)).and_then(Option::as_ref).is_some() {
            let mut track: Vec<fast::Track> = self
                .emu
                .difference_elements(role)
                .into_iter()
                .map(|(element, bits, unsigned)| fast::Track {
                    element,
                    bits,
                    unsigned,
                    found: None,
                })
                .collect();
            // Patterns wider than 63 bits would not read as an i64.
            if track.iter().all(|t| t.bits <= 63) && self.batched_into(role, data, &mut track, out)
            {
                return Ok(Extremes::from_elements(
                    self.emu.per_particle(role),
                    track.iter().filter_map(|t| t.found.map(|f| (t.element, f))),
                ));
            }
        }
        self.encode_into(role, data, out)?;
        self.extremes(role, out, data.n)
            .inspect_err(|_| out.clear())
    }

    /// The plain twin of [`HostCodec::encode`]: [`Emulator::encode`] to device words, then
    /// [`BusLayout::pack32`].
    pub fn encode_reference(&self, role: Role, data: &HostArrays) -> Result<Vec<u32>, PackError> {
        let mut out = Vec::new();
        self.reference_into(role, data, &mut out)?;
        Ok(out)
    }

    /// [`HostCodec::encode_reference`] into `out` (empty on error).
    fn reference_into(
        &self,
        role: Role,
        data: &HostArrays,
        out: &mut Vec<u32>,
    ) -> Result<(), PackError> {
        out.clear();
        let dev = self.emu.encode(role, data, &self.params)?;
        out.reserve(dev.n * self.layout.words(role));
        // `pack32` appends only once every word fits, so `out` stays empty on error.
        self.layout.pack32(role, &dev, out)
    }

    /// What [`Emulator::check_extremes`] needs of `n` particles of `role` (i or j) in
    /// window words (as [`HostCodec::encode`] gives them): read from the words' slots.
    pub fn extremes(&self, role: Role, words: &[u32], n: usize) -> Result<Extremes, PackError> {
        self.layout.input_role(role)?;
        let p = self.layout.packing(role);
        let per = p.words as usize;
        if words.len() != n.saturating_mul(per) {
            return Err(PackError::Count {
                role: role_name(role),
                got: words.len(),
                n,
                per,
                needed: n.saturating_mul(per),
            });
        }
        Ok(self.emu.extremes_with(role, n, |particle, k| {
            let s = &p.slots[k];
            let w = &words[particle * per + s.word as usize..];
            if s.width <= 32 {
                (u128::from(w[0]) >> s.bit) & mask(s.width)
            } else {
                (0..s.width.div_ceil(32) as usize)
                    .map(|k| u128::from(w[k]) << (32 * k))
                    .fold(0, |a, b| a | b)
                    & mask(s.width)
            }
        }))
    }

    /// `n` i-particles' result words (as `Board::read_results` gives them) to accumulator
    /// words.
    pub fn result_words(&self, words: &[u64], n: usize) -> Result<DeviceWords, PackError> {
        self.layout.unpack_results(words, n)
    }

    /// `n` i-particles' result words to host values (keyed by host name without `[]`).
    pub fn decode(&self, words: &[u64], n: usize) -> Result<HostArrays, PackError> {
        let dev = self.result_words(words, n)?;
        Ok(self.emu.decode(&dev, &self.params)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn iface(text: &str) -> Interface {
        Interface::from_text(text).expect("interface text")
    }

    /// j: a 20-bit, a 12-bit (fills word 0), a 17-bit, a 40-bit (fresh words 2..3), a
    /// 10-bit; results: 3 x 26 bits in 64-bit words (two per word), then a 65-bit float.
    const TEXT: &str = "pgr-interface\t1\nname\tt\nnpipe\t1\nnvmp\t1\n\
var\tj\ta\t1\ta[]\tfix(20)\t1.0\t-\n\
var\tj\tb\t1\tb[]\tfix(12)\t1.0\t-\n\
var\tj\tc\t1\tc[]\tfix(17)\t1.0\t-\n\
var\tj\td\t1\td[]\tfix(40)\t1.0\t-\n\
var\tj\te\t1\te[]\tfix(10)\t1.0\t-\n\
var\ti\tx\t1\tx[]\tfix(32)\t1.0\t-\n\
var\tresult\tr\t3\tr[]\tfix(26)\t1.0\t-\n\
var\tresult\ts\t1\ts[]\tfloat(11, 52)\t1.0\t-\n\
end\n";

    #[test]
    fn layout_of_mixed_widths() {
        let l = BusLayout::new(&iface(TEXT)).expect("layout");
        assert_eq!(l.words(Role::J), 5);
        assert_eq!(l.words(Role::I), 1);
        assert_eq!(l.words(Role::Result), 4);
        let dev = DeviceWords {
            n: 2,
            per_particle: 5,
            words: vec![
                0xABCDE,
                0x123,
                0x1_5555,
                0xFF_1234_5678,
                0x3FF, //
                1,
                2,
                3,
                4,
                5,
            ],
        };
        let mut out = Vec::new();
        l.pack32(Role::J, &dev, &mut out).expect("pack");
        // Written out by hand from the packing rule.
        assert_eq!(
            out,
            vec![
                0xABCDE | (0x123 << 20),
                0x1_5555,
                0x1234_5678,
                0xFF,
                0x3FF,
                1 | (2 << 20),
                3,
                4,
                0,
                5
            ]
        );
        assert_eq!(l.unpack32(Role::J, &out, 2).expect("unpack"), dev);
    }

    #[test]
    fn results_in_64_bit_words() {
        let l = BusLayout::new(&iface(TEXT)).expect("layout");
        let big: u128 = (1u128 << 64) | 0xDEAD_BEEF_0000_0001;
        let dev = DeviceWords {
            n: 1,
            per_particle: 4,
            words: vec![0x3FF_FFFF, 0x155_5555, 7, big],
        };
        let mut out = vec![0u64; 4];
        l.pack_results(&dev, &mut out).expect("pack");
        assert_eq!(
            out,
            vec![0x3FF_FFFF | (0x155_5555 << 26), 7, 0xDEAD_BEEF_0000_0001, 1]
        );
        assert_eq!(l.unpack_results(&out, 1).expect("unpack"), dev);
    }

    #[test]
    fn uncovered_bits_are_ignored_and_wide_words_refused() {
        let l = BusLayout::new(&iface(TEXT)).expect("layout");
        // Word 1 holds c in bits 0..17; junk above it must not reach the element.
        let words = [0u32, 0xFFFE_0001, 0, 0, 0xFFFF_FC00];
        let dev = l.unpack32(Role::J, &words, 1).expect("unpack");
        assert_eq!(dev.words, vec![0, 0, 1, 0, 0]);
        let bad = DeviceWords {
            n: 1,
            per_particle: 5,
            words: vec![1 << 20, 0, 0, 0, 0],
        };
        let e = l.pack32(Role::J, &bad, &mut Vec::new()).unwrap_err();
        assert!(matches!(e, PackError::TooWide { slot: 0, .. }), "{e}");
        let e = l.unpack32(Role::J, &words[..4], 1).unwrap_err();
        assert!(matches!(e, PackError::Count { needed: 5, .. }), "{e}");
        assert!(l.pack32(Role::Result, &bad, &mut Vec::new()).is_err());
        assert!(l.pack_results(&bad, &mut [0; 4]).is_err());
    }
}
