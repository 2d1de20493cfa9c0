//! The batched host conversion behind [`HostCodec::encode`](super::HostCodec::encode):
//! block after block of particles, each variable of the block by a tight loop per format
//! that the compiler vectorises (AVX2 where the processor has it, through
//! [`dispatch!`](crate::simd::dispatch); the same loop as compiled for the crate's target
//! otherwise), written straight into the window's 32-bit words.
//!
//! Its plain twin is the reference path ([`Emulator::encode`](super::Emulator::encode),
//! then [`BusLayout::pack32`](super::BusLayout::pack32)); tests prove them equal bit for
//! bit (`pack.rs`, on random and edge values and on every level).
//!
//! # Why the bits are the reference's
//!
//! Each loop computes the scaled value `(host + offset) * scale` with the very operations
//! of [`host_to_device`], then the pattern. Any element whose pattern it cannot vouch for
//! is marked *slow* and converted by [`host_to_device`] itself; an element that
//! [`host_to_device`] refuses (NaN, infinity, out of range, a negative log input) makes
//! the whole call fall back to the reference path, which reports the error naming the
//! particle exactly as before.
//!
//! - `fix(N)`, `ufix(N)`: accepted strictly inside the range by half a unit
//!   (`min - 1/2 < v < max + 1/2`), where round-to-nearest-even cannot leave it; rounded by
//!   adding and reading `1.5 * 2^52` (exact round-to-nearest-even for `|v| < 2^51`).
//! - `log(N, F)`: `2^F log2 v` from the exponent and `ln m = 2 atanh((m - 1) / (m + 1))`
//!   for the mantissa `m` in `[sqrt(1/2), sqrt(2))`, a series to the 11th power (error
//!   below `5.2e-11` relative), with no table so that the loop vectorises. The
//!   reference truncates `(2^F ln v) / ln 2` (libm `ln`, within an ulp): the two truncate
//!   alike unless the value lies within about `6e-11` relative of an integer, so an
//!   element within `2^-24 + 2^-33 t` of an integer (a few in a million) is slow, as are
//!   zero's neighbours `t < 1`, the top of the field, negative, subnormal and non-finite
//!   values.
//! - `float(E, M)`: binary64 bits rounded to `M` bits to nearest even by
//!   integer addition (a carry bumps the exponent), flushed below `2^emin`; subnormal
//!   inputs, non-finite values and those that round above the largest are slow, and for
//!   `pfloat` every value that is not positive after rounding (the reference refuses it).
//!
//! A plan exists only when every element of the role is at most 64 bits wide (one 32-bit
//! word, or two: low half first), fixed point at most 51 bits, a logarithm field at most
//! 50 and a mantissa at most 51 (every shipped pipeline's i and j qualify); otherwise [`HostCodec::encode`](super::HostCodec::encode) uses the
//! reference path.

use std::collections::BTreeMap;

use super::super::{HostArrays, host_to_device};
use crate::format::Format;
use crate::ir::{Interface, Packing, Role};

/// Particles per block (the buffers live on the stack).
const BLOCK: usize = 64;
/// `1.5 * 2^52`: `(v + MAGIC)` has `round_ties_even(v)` in its low bits for `|v| < 2^51`.
const MAGIC: f64 = 6_755_399_441_055_744.0;
const SIGN: u64 = 1 << 63;
const FRAC: u64 = (1 << 52) - 1;
const ONE: u64 = 0x3ff << 52;
/// The bits and the value of `2^52`.
const TWO52: u64 = 0x433 << 52;
const TWO52F: f64 = 4_503_599_627_370_496.0;

/// How one element's scaled values become patterns.
#[derive(Debug, Clone, Copy)]
enum Conv {
    /// Fixed point: fast strictly inside `(lo, hi)`, pattern masked to `mask`.
    Fix { lo: f64, hi: f64, mask: u64 },
    /// Logarithm: `tscale = 2^F`, fast below `top` (`log_mask + 1`), `nonzero` flag.
    Log {
        tscale: f64,
        top: f64,
        log_mask: u64,
        nonzero: u64,
    },
    /// Float: `man` stored bits, exponent mask and range, the sign's and the flag's bits.
    Float {
        man: u32,
        emask: u64,
        emin: i64,
        emax: i64,
        sign_shift: u32,
        nonzero: u64,
        /// `pfloat`: zero, negative and flushed values are refused.
        positive: bool,
    },
}

/// Where one element's pattern goes in a particle's words.
#[derive(Debug, Clone, Copy)]
struct Place {
    word: usize,
    bit: u32,
    /// Wider than 32 bits: the low half in `word`, the high half in `word + 1`.
    split: bool,
    /// The only element in its word, from bit 0: stored, not ORed.
    own: bool,
}

/// One variable of the role: its host array, conversion and places.
#[derive(Debug, Clone)]
struct Column {
    /// Interface variable index.
    var: usize,
    /// Host name without `[]`.
    host: String,
    /// `x[]` (per particle) rather than `eps2` (one for all, or per particle).
    per_particle: bool,
    scale: f64,
    offset: f64,
    conv: Conv,
    /// One per element (the variable's length).
    places: Vec<Place>,
}

/// The batched conversion of one role at one set of host parameters.
#[derive(Debug, Clone)]
pub(super) struct Plan {
    columns: Vec<Column>,
    /// 32-bit words per particle.
    words: usize,
    /// Every word of a particle is one element's alone (`Place::own`).
    owned: bool,
}

impl Plan {
    /// The plan of `role`, or `None` when some element does not fit the batched loops or
    /// a scale does not evaluate (the reference path then decides, and reports).
    pub(super) fn new(
        iface: &Interface,
        packing: &Packing,
        role: Role,
        params: &BTreeMap<String, f64>,
    ) -> Option<Plan> {
        if packing.word_bits != 32 {
            return None;
        }
        let mut columns = Vec::new();
        let mut k = 0;
        for (vi, v) in iface
            .vars
            .iter()
            .enumerate()
            .filter(|(_, v)| v.role == role)
        {
            let (scale, offset) = v.scale_at(params).ok()?;
            let (host, per_particle) = match v.host.strip_suffix("[]") {
                Some(b) => (b, true),
                None => (v.host.as_str(), false),
            };
            let width = v.format.width();
            let split = width > 32;
            let mut places = Vec::new();
            for _ in 0..v.len {
                let slot = packing.slots.get(k)?;
                k += 1;
                if slot.width != width
                    || width > 64
                    || (split && slot.bit != 0)
                    || (!split && slot.bit + width > 32)
                {
                    return None;
                }
                places.push(Place {
                    word: slot.word as usize,
                    bit: slot.bit,
                    split,
                    own: false,
                });
            }
            let conv = match v.format {
                // The rounding by `MAGIC` holds below 2^51.
                Format::Fix(f) if f.bits() > 51 => return None,
                Format::Log(l) if l.log_bits() > 50 => return None,
                Format::Float(f) if f.man_bits() > 51 => return None,
                Format::Fix(f) => {
                    let (lo, hi) = if v.unsigned {
                        (-0.5, f.mask() as f64 + 0.5)
                    } else {
                        (f.min_value() as f64 - 0.5, f.max_value() as f64 + 0.5)
                    };
                    Conv::Fix {
                        lo,
                        hi,
                        mask: f.mask(),
                    }
                }
                Format::Log(l) => Conv::Log {
                    tscale: (1u64 << l.frac()) as f64,
                    top: (l.log_mask() + 1) as f64,
                    log_mask: l.log_mask(),
                    nonzero: l.nonzero_bit(),
                },
                Format::Float(f) => Conv::Float {
                    man: f.man_bits(),
                    emask: (1u64 << f.exp_bits()) - 1,
                    emin: f.emin().into(),
                    emax: f.emax().into(),
                    sign_shift: f.width() - 1,
                    nonzero: 1u64 << (f.width() - 2),
                    positive: v.unsigned,
                },
            };
            columns.push(Column {
                var: vi,
                host: host.to_string(),
                per_particle,
                scale,
                offset,
                conv,
                places,
            });
        }
        if k != packing.slots.len() {
            return None;
        }
        let sharing = |w: usize| {
            packing
                .slots
                .iter()
                .filter(|s| s.word as usize == w)
                .count()
        };
        for p in columns.iter_mut().flat_map(|c| c.places.iter_mut()) {
            p.own = !p.split && p.bit == 0 && sharing(p.word) == 1;
        }
        let words = packing.words as usize;
        let owned = (0..words).all(|w| {
            columns
                .iter()
                .flat_map(|c| &c.places)
                .any(|p| p.own && p.word == w)
        });
        Some(Plan {
            columns,
            words,
            owned,
        })
    }

    /// The window words of `data` into `out` (its old words replaced, its capacity reused), with on
    /// the way the extremes of the elements in `track`: for each `(element, bits,
    /// unsigned, found)`, `found` becomes (min, its first particle, max, its first
    /// particle) of the element's pattern read as a number (sign-extended from `bits`
    /// unless `unsigned`), or stays `None` when there are no particles. `None` when the
    /// reference path must decide (an array missing or of the wrong length, a value the
    /// reference refuses); `out` then holds some words of no meaning.
    ///
    /// One pass over input and output: block after block of particles, the block's words
    /// are appended to `out` and every variable of the block is converted into them while
    /// they are in the L1 cache (no sweep of the whole output per variable). When every
    /// word is one per-particle element's alone, the words are stored over `out`'s old
    /// ones, which need no clearing first.
    pub(super) fn encode_into(
        &self,
        iface: &Interface,
        data: &HostArrays,
        track: &mut [Track],
        out: &mut Vec<u32>,
    ) -> Option<()> {
        let n = data.n;
        let words = self.words;
        let total = n.checked_mul(words)?;
        // The words of the one-for-all values, the same in every particle.
        let mut template = vec![0u32; words];
        // The per-particle variables: column, its values, its first element, whether an
        // element of it is tracked.
        let mut cols = Vec::with_capacity(self.columns.len());
        let mut base = 0;
        for c in &self.columns {
            let var = &iface.vars[c.var];
            let len = c.places.len();
            let vals = data.values.get(&c.host)?;
            if !c.per_particle && vals.len() == len {
                for (e, place) in c.places.iter().enumerate() {
                    let w = host_to_device(var, vals[e], c.scale, c.offset).ok()? as u64;
                    put(*place, &mut template, w);
                    for t in track.iter_mut().filter(|t| t.element == base + e) {
                        if n > 0 {
                            let v = t.value(w);
                            t.found = Some((v, 0, v, 0));
                        }
                    }
                }
            } else {
                if vals.len() != n.checked_mul(len)? {
                    return None;
                }
                let tracked = track
                    .iter()
                    .any(|t| (base..base + len).contains(&t.element));
                cols.push((c, var, vals.as_slice(), base, tracked));
            }
            base += len;
        }
        // The tracked fixed-point columns' extremes from their inputs.
        let mut inputs: Vec<Option<Inputs>> = cols
            .iter()
            .map(|&(c, _, _, _, tracked)| if tracked { Inputs::new(c) } else { None })
            .collect();
        let longest = cols.iter().map(|c| c.0.places.len()).max().unwrap_or(0);
        let mut pats = vec![0u64; BLOCK * longest];
        let mut slow = vec![0u64; BLOCK * longest];
        let zero = template.iter().all(|&w| w == 0);
        // Every word stored by a per-particle element: overwrite `out` in place.
        let overwrite = self.owned && cols.len() == self.columns.len();
        if overwrite {
            out.truncate(total);
            out.resize(total, 0);
        } else {
            out.clear();
            out.reserve(total);
        }
        for b in 0..n.div_ceil(BLOCK) {
            let first = b * BLOCK;
            let m = BLOCK.min(n - first);
            // The block's words in `out` (zero unless every word is stored), completed in
            // the cache (not assembled aside and copied: a copy whose source and destination
            // fell a multiple of 4 KiB apart halved the speed of some processes).
            let dst = if overwrite {
                &mut out[first * words..(first + m) * words]
            } else {
                let at = out.len();
                out.resize(at + m * words, 0);
                let dst = &mut out[at..];
                if !zero {
                    for d in dst.chunks_exact_mut(words) {
                        d.copy_from_slice(&template);
                    }
                }
                dst
            };
            for (&(c, var, vals, base, tracked), inputs) in cols.iter().zip(inputs.iter_mut()) {
                let len = c.places.len();
                let src = &vals[first * len..(first + m) * len];
                let (pats, slow) = (&mut pats[..src.len()], &mut slow[..src.len()]);
                let any_slow = crate::simd::dispatch!(convert::<false>(c, src, pats, slow));
                if any_slow && crate::simd::dispatch!(convert::<true>(c, src, pats, slow)) {
                    for ((p, &s), &x) in pats.iter_mut().zip(slow.iter()).zip(src) {
                        if s != 0 {
                            *p = host_to_device(var, x, c.scale, c.offset).ok()? as u64;
                        }
                    }
                }
                match inputs.as_mut() {
                    Some(acc) if !any_slow => {
                        acc.add(len, src, first);
                        if acc.count >= Inputs::SPAN {
                            acc.flush(track, base, len);
                        }
                    }
                    Some(acc) => {
                        // Earlier particles first: ties keep the first particle.
                        acc.flush(track, base, len);
                        acc.resolve(track, base, len, vals);
                        scan_block(track, base, len, pats, first);
                    }
                    None if tracked => scan_block(track, base, len, pats, first),
                    None => {}
                }
                scatter(&c.places, words, pats, dst);
            }
        }
        for (&(c, _, vals, base, _), acc) in cols.iter().zip(inputs.iter_mut()) {
            if let Some(acc) = acc {
                let len = c.places.len();
                acc.flush(track, base, len);
                acc.resolve(track, base, len, vals);
            }
        }
        Some(())
    }
}

/// An element whose extremes [`Plan::encode_into`] finds.
#[derive(Debug, Clone, Copy)]
pub(super) struct Track {
    /// The element of the role (its slot).
    pub element: usize,
    /// The pattern's width.
    pub bits: u32,
    /// Read the pattern unsigned (else sign-extended from `bits`).
    pub unsigned: bool,
    /// (min, its first particle, max, its first particle).
    pub found: Option<(i128, usize, i128, usize)>,
}

impl Track {
    #[inline(always)]
    fn value(&self, w: u64) -> i128 {
        if self.unsigned {
            return i128::from(w);
        }
        let shift = 64 - self.bits;
        i128::from(((w << shift) as i64) >> shift)
    }

    /// The pattern's bits and the bias that makes `(pattern & mask) ^ bias`, read as an
    /// `i64`, ordered as [`Track::value`] (that value plus `bias`; `bits` is at most 63).
    fn key(&self) -> (u64, u64) {
        let mask = (1u64 << self.bits) - 1;
        let bias = if self.unsigned {
            0
        } else {
            1u64 << (self.bits - 1)
        };
        (mask, bias)
    }

    /// Folds the element `e` of a block's patterns (`len` per particle, the block's first
    /// particle `first`) into `found`: the block's extremes first, then the first particle
    /// holding each, only when it improves on `found`. The twin of [`scan_block`].
    fn scan(&mut self, pats: &[u64], len: usize, e: usize, first: usize) {
        let shift = if self.unsigned { 0 } else { 64 - self.bits };
        // Every pattern fits 63 bits, so an unsigned one reads the same as an i64.
        let read = |w: u64| ((w << shift) as i64) >> shift;
        let (mut lo, mut hi) = (i64::MAX, i64::MIN);
        for ps in pats.chunks_exact(len) {
            let v = read(ps[e]);
            lo = lo.min(v);
            hi = hi.max(v);
        }
        self.fold(lo, hi, pats, len, e, first);
    }

    /// [`Track::scan`] with the block's extremes `lo`, `hi` known (`lo > hi`: no particle).
    #[inline(always)]
    fn fold(&mut self, lo: i64, hi: i64, pats: &[u64], len: usize, e: usize, first: usize) {
        let value = |w: u64| self.value(w);
        let at = |want: i128| {
            pats.chunks_exact(len)
                .position(|ps| value(ps[e]) == want)
                .map_or(first, |q| first + q)
        };
        let found = fold_found(self.found, lo, hi, at);
        self.found = found;
    }
}

/// `found` with the extremes `lo`, `hi` of later particles folded in (`lo > hi`: none);
/// `at` gives the first of those particles holding a value, asked only for a new extreme.
#[inline(always)]
fn fold_found(
    found: Option<(i128, usize, i128, usize)>,
    lo: i64,
    hi: i64,
    at: impl Fn(i128) -> usize,
) -> Option<(i128, usize, i128, usize)> {
    if lo > hi {
        return found;
    }
    let (lo, hi) = (i128::from(lo), i128::from(hi));
    Some(match found {
        None => (lo, at(lo), hi, at(hi)),
        Some((glo, il, ghi, ih)) => {
            // Ties keep the earlier particle.
            let (a, ia) = if lo < glo { (lo, at(lo)) } else { (glo, il) };
            let (b, ib) = if hi > ghi { (hi, at(hi)) } else { (ghi, ih) };
            (a, ia, b, ib)
        }
    })
}

/// The extremes of a fixed-point column's elements found from its inputs, over the
/// particles `from..` converted since the last [`Inputs::flush`]: each element's pattern
/// is `round((x + offset) * scale)` (the `MAGIC` rounding of [`convert`], the very
/// operations), monotonic in `x`, so the least and greatest pattern values are those of
/// the least and greatest input (swapped when `scale < 0`). A binary64 minimum and maximum
/// per four values, carried from block to block (where [`block_keys`] compares seven
/// operations' worth of keys per block); the inputs are searched again only for the final
/// extremes (and before a slow block), for the first particle that holds each. Only
/// blocks none of whose elements of the column was slow are added (a slow block is
/// flushed and resolved before, and scanned from its patterns), and at most
/// [`Inputs::SPAN`] particles between flushes, so that the search for an extreme's first
/// holder covers one span.
struct Inputs {
    /// The column's pattern mask, offset and scale ([`Conv::Fix`]).
    mask: u64,
    offset: f64,
    scale: f64,
    /// Lane `i` holds the extremes of element `i mod len` (`4 len` lanes: four particles
    /// abreast).
    lo: [f64; 16],
    hi: [f64; 16],
    /// The first particle added since the last flush.
    from: usize,
    /// The particles added since the last flush.
    count: usize,
    /// Per element, the running (least, greatest) pattern value found by the flushes and
    /// not yet in the track, each with the span `(first particle, count)` that first held
    /// it.
    pending: [Option<Pending>; 4],
}

/// A pending (least, greatest) pattern value, each with its span.
type Pending = ((i128, (usize, usize)), (i128, (usize, usize)));

impl Inputs {
    /// Particles between flushes.
    const SPAN: usize = 1024;

    /// The pattern of the input `x`: [`convert`]'s rounding, the very operations.
    #[inline(always)]
    fn pattern(&self, x: f64) -> u64 {
        ((x + self.offset) * self.scale + MAGIC).to_bits() & self.mask
    }

    /// For a tracked fixed-point column of at most four elements per particle.
    fn new(c: &Column) -> Option<Inputs> {
        let Conv::Fix { mask, .. } = c.conv else {
            return None;
        };
        (c.places.len() <= 4).then_some(Inputs {
            mask,
            offset: c.offset,
            scale: c.scale,
            lo: [f64::INFINITY; 16],
            hi: [f64::NEG_INFINITY; 16],
            from: 0,
            count: 0,
            pending: [None; 4],
        })
    }

    /// Adds the block of inputs `src` of the particles `first..` (`len` per particle).
    #[inline(always)]
    fn add(&mut self, len: usize, src: &[f64], first: usize) {
        if self.count == 0 {
            self.from = first;
        }
        self.count += src.len() / len;
        let (lo, hi) = (&mut self.lo, &mut self.hi);
        match len {
            1 => crate::simd::dispatch!(inputs_abreast::<1, 4>(src, lo, hi)),
            2 => crate::simd::dispatch!(inputs_abreast::<2, 8>(src, lo, hi)),
            3 => crate::simd::dispatch!(inputs_abreast::<3, 12>(src, lo, hi)),
            _ => crate::simd::dispatch!(inputs_abreast::<4, 16>(src, lo, hi)),
        }
    }

    /// Compares what was added with the running extremes of the elements `base..` (`len`
    /// per particle; the tracks' and the pending ones), keeps each strictly better one pending
    /// with this span, and starts afresh. No input is read again here: the first holder of
    /// an extreme is searched for once, by [`Inputs::resolve`].
    fn flush(&mut self, track: &mut [Track], base: usize, len: usize) {
        if self.count == 0 {
            return;
        }
        let mut ext = [(f64::INFINITY, f64::NEG_INFINITY); 4];
        for (i, (l, h)) in self.lo[..4 * len]
            .iter()
            .zip(&self.hi[..4 * len])
            .enumerate()
        {
            let o = &mut ext[i % len];
            o.0 = o.0.min(*l);
            o.1 = o.1.max(*h);
        }
        let span = (self.from, self.count);
        for t in track
            .iter_mut()
            .filter(|t| (base..base + len).contains(&t.element))
        {
            let e = t.element - base;
            let (lo, hi) = ext[e];
            // Patterns of at most 51 bits: the values fit an i64.
            let (a, b) = (t.value(self.pattern(lo)), t.value(self.pattern(hi)));
            let (a, b) = (a.min(b), a.max(b));
            // A strictly better extreme than every earlier particle's: its first holder
            // is in this span (ties keep the earlier one), searched for at `resolve`.
            let (best_lo, best_hi) = match (self.pending[e], t.found) {
                (Some(p), _) => (p.0.0, p.1.0),
                (None, Some((l, _, h, _))) => (l, h),
                (None, None) => (i128::MAX, i128::MIN),
            };
            let p = self.pending[e].get_or_insert(((best_lo, span), (best_hi, span)));
            if a < best_lo {
                p.0 = (a, span);
            }
            if b > best_hi {
                p.1 = (b, span);
            }
        }
        self.lo = [f64::INFINITY; 16];
        self.hi = [f64::NEG_INFINITY; 16];
        self.count = 0;
    }

    /// Folds the pending extremes into the tracks (after a [`Inputs::flush`]): for each,
    /// the first particle of its span that holds it, from the inputs `vals`.
    fn resolve(&mut self, track: &mut [Track], base: usize, len: usize, vals: &[f64]) {
        for t in track
            .iter_mut()
            .filter(|t| (base..base + len).contains(&t.element))
        {
            let e = t.element - base;
            let Some((lo, hi)) = self.pending[e].take() else {
                continue;
            };
            // The first holder of `want` in the span that first held it (a pending side
            // equal to `found`'s is not searched: `fold_found` keeps the earlier one).
            let at = |want: i128| {
                let (from, count) = if want == lo.0 { lo.1 } else { hi.1 };
                vals[from * len..(from + count) * len]
                    .chunks_exact(len)
                    .position(|ps| t.value(self.pattern(ps[e])) == want)
                    .map_or(from, |q| from + q)
            };
            // Patterns of at most 51 bits: the values fit an i64.
            let found = fold_found(t.found, lo.0 as i64, hi.0 as i64, at);
            t.found = found;
        }
    }
}

/// [`Inputs::add`]'s loop: the lane-wise extremes of `src` into `lo`, `hi` (`W = 4 N`
/// lanes; `src` starts at a particle). No NaN reaches it (the fast path has none).
#[inline(always)]
fn inputs_abreast<const N: usize, const W: usize>(
    src: &[f64],
    lo: &mut [f64; 16],
    hi: &mut [f64; 16],
) {
    let mut l: [f64; W] = lo[..W].try_into().unwrap_or([f64::INFINITY; W]);
    let mut h: [f64; W] = hi[..W].try_into().unwrap_or([f64::NEG_INFINITY; W]);
    let mut it = src.chunks_exact(W);
    for c in &mut it {
        for i in 0..W {
            l[i] = if c[i] < l[i] { c[i] } else { l[i] };
            h[i] = if c[i] > h[i] { c[i] } else { h[i] };
        }
    }
    for ps in it.remainder().chunks_exact(N) {
        for (i, &x) in ps.iter().enumerate() {
            l[i] = if x < l[i] { x } else { l[i] };
            h[i] = if x > h[i] { x } else { h[i] };
        }
    }
    lo[..W].copy_from_slice(&l);
    hi[..W].copy_from_slice(&h);
}

/// Folds a block's patterns of one variable (`len` per particle, its elements `base..`,
/// the block's first particle `first`) into the tracks of its elements: the extremes of
/// every element in one pass, four particles abreast (a loop the compiler vectorises,
/// comparing keys ordered as the values: [`Track::key`]), for up to four elements per
/// particle of at most 52 bits (every plan's fixed point); [`Track::scan`] per element
/// otherwise.
#[inline(always)]
fn scan_block(track: &mut [Track], base: usize, len: usize, pats: &[u64], first: usize) {
    let mine = |t: &Track| (base..base + len).contains(&t.element);
    let extremes = match len {
        1 => block_keys::<1, 4>(track, base, pats),
        2 => block_keys::<2, 8>(track, base, pats),
        3 => block_keys::<3, 12>(track, base, pats),
        4 => block_keys::<4, 16>(track, base, pats),
        _ => None,
    };
    let Some(extremes) = extremes else {
        for t in track.iter_mut().filter(|t| mine(t)) {
            t.scan(pats, len, t.element - base, first);
        }
        return;
    };
    for t in track.iter_mut().filter(|t| mine(t)) {
        let e = t.element - base;
        let (_, bias) = t.key();
        let (lo, hi) = extremes[e];
        if lo > hi {
            // No particle.
            continue;
        }
        // Keys are the values plus `bias` (below 2^63), so this cannot overflow.
        t.fold(lo - bias as i64, hi - bias as i64, pats, len, e, first);
    }
}

/// The least and greatest key of each of the `N` elements per particle of a block's
/// patterns (`W = 4 N`: four particles abreast); `(i64::MAX, i64::MIN)` for none. `None`
/// for a tracked element wider than 52 bits.
#[inline(always)]
fn block_keys<const N: usize, const W: usize>(
    track: &[Track],
    base: usize,
    pats: &[u64],
) -> Option<[(i64, i64); 4]> {
    let (mut mask, mut bias) = ([0u64; W], [0u64; W]);
    for t in track
        .iter()
        .filter(|t| (base..base + N).contains(&t.element))
    {
        if t.bits > 52 {
            return None;
        }
        let (m, b) = t.key();
        for q in 0..4 {
            mask[q * N + t.element - base] = m;
            bias[q * N + t.element - base] = b;
        }
    }
    let (lo, hi) = crate::simd::dispatch!(keys_abreast::<N, W>(pats, &mask, &bias));
    let mut out = [(i64::MAX, i64::MIN); 4];
    for (i, (&l, &h)) in lo.iter().zip(&hi).enumerate() {
        let o = &mut out[i % N];
        o.0 = o.0.min(l);
        o.1 = o.1.max(h);
    }
    Some(out)
}

/// [`block_keys`]' loop: lane `i` of `W` holds the extremes of element `i mod N`. Each key
/// (below 2^52) is compared as the binary64 `2^52 + key`: the same order, and a loop the
/// compiler vectorises on AVX2, which has no 64-bit integer minimum.
#[inline(always)]
fn keys_abreast<const N: usize, const W: usize>(
    pats: &[u64],
    mask: &[u64; W],
    bias: &[u64; W],
) -> ([i64; W], [i64; W]) {
    let (mut lo, mut hi) = ([f64::INFINITY; W], [f64::NEG_INFINITY; W]);
    let key = |p: u64, i: usize| f64::from_bits(((p & mask[i]) ^ bias[i]) | TWO52);
    let mut it = pats.chunks_exact(W);
    // Four lanes at a time, as a vector register holds them.
    let (mut lo4, mut hi4) = ([[f64::INFINITY; 4]; N], [[f64::NEG_INFINITY; 4]; N]);
    let (mut m4, mut b4) = ([[0u64; 4]; N], [[0u64; 4]; N]);
    for j in 0..N {
        for l in 0..4 {
            m4[j][l] = mask[4 * j + l];
            b4[j][l] = bias[4 * j + l] | TWO52;
        }
    }
    for c in &mut it {
        for j in 0..N {
            let v: [u64; 4] = c[4 * j..4 * j + 4].try_into().unwrap_or([0; 4]);
            for l in 0..4 {
                let k = f64::from_bits((v[l] & m4[j][l]) ^ b4[j][l]);
                lo4[j][l] = if k < lo4[j][l] { k } else { lo4[j][l] };
                hi4[j][l] = if k > hi4[j][l] { k } else { hi4[j][l] };
            }
        }
    }
    for j in 0..N {
        for l in 0..4 {
            lo[4 * j + l] = lo4[j][l];
            hi[4 * j + l] = hi4[j][l];
        }
    }
    for ps in it.remainder().chunks_exact(N) {
        for i in 0..N {
            let k = key(ps[i], i);
            lo[i] = if k < lo[i] { k } else { lo[i] };
            hi[i] = if k > hi[i] { k } else { hi[i] };
        }
    }
    let back = |x: f64| {
        if x.is_finite() {
            (x.to_bits() & FRAC) as i64
        } else if x > 0.0 {
            i64::MAX
        } else {
            i64::MIN
        }
    };
    (lo.map(back), hi.map(back))
}

/// A pattern into its place in one particle's words.
#[inline(always)]
fn put(at: Place, d: &mut [u32], p: u64) {
    if at.split {
        d[at.word] |= p as u32;
        d[at.word + 1] |= (p >> 32) as u32;
    } else {
        d[at.word] |= (p as u32) << at.bit;
    }
}

/// A block's patterns (particle after particle, the variable's elements in order) into
/// the block's words.
#[inline(always)]
fn scatter(places: &[Place], words: usize, pats: &[u64], dst: &mut [u32]) {
    if places.iter().any(|p| p.split || p.word >= words) {
        for (d, ps) in dst
            .chunks_exact_mut(words)
            .zip(pats.chunks_exact(places.len()))
        {
            for (&at, &p) in places.iter().zip(ps) {
                put(at, d, p);
            }
        }
        return;
    }
    match places.len() {
        1 => scatter_n::<1>(places, words, pats, dst),
        2 => scatter_n::<2>(places, words, pats, dst),
        3 => scatter_n::<3>(places, words, pats, dst),
        4 => scatter_n::<4>(places, words, pats, dst),
        len => {
            for e in 0..len {
                let Place { word, bit, own, .. } = places[e];
                for (d, ps) in dst.chunks_exact_mut(words).zip(pats.chunks_exact(len)) {
                    if own {
                        d[word] = ps[e] as u32;
                    } else {
                        d[word] |= (ps[e] as u32) << bit;
                    }
                }
            }
        }
    }
}

/// [`scatter`] for `N` places of at most 32 bits, each inside the particle's words.
#[inline(always)]
fn scatter_n<const N: usize>(places: &[Place], words: usize, pats: &[u64], dst: &mut [u32]) {
    let mut at = [(0usize, 0u32); N];
    for (a, p) in at.iter_mut().zip(places) {
        *a = (p.word.min(words - 1), p.bit);
    }
    if places.iter().all(|p| p.own) {
        // Each word is this element's alone: a store.
        for (d, ps) in dst.chunks_exact_mut(words).zip(pats.chunks_exact(N)) {
            for k in 0..N {
                d[at[k].0] = ps[k] as u32;
            }
        }
        return;
    }
    for (d, ps) in dst.chunks_exact_mut(words).zip(pats.chunks_exact(N)) {
        for k in 0..N {
            d[at[k].0] |= (ps[k] as u32) << at[k].1;
        }
    }
}

/// `f` (a value to its pattern and 1 if it is slow, else 0) over `xs` into `pats` (and
/// `slow` with `MARK`): the OR of the slow flags. Zipped iterators, no index: the loop
/// vectorises in the dev profile too (an index would carry an overflow check).
#[inline(always)]
fn lanes<const MARK: bool>(
    xs: &[f64],
    pats: &mut [u64],
    slow: &mut [u64],
    f: impl Fn(f64) -> (u64, u64),
) -> u64 {
    let mut any = 0;
    if MARK {
        for ((&x, p), s) in xs.iter().zip(pats.iter_mut()).zip(slow.iter_mut()) {
            let (q, f) = f(x);
            *p = q;
            *s = f;
            any |= f;
        }
    } else {
        for (&x, p) in xs.iter().zip(pats.iter_mut()) {
            let (q, f) = f(x);
            *p = q;
            any |= f;
        }
    }
    any
}

/// One block of one variable's values: patterns into `pats`; whether any is slow (the
/// reference must convert it). With `MARK`, also 1 in `slow` where it must, 0 elsewhere;
/// without, `slow` is not touched (the loop that runs first: slow elements are rare, and
/// a block that has one runs again with `MARK`).
#[inline(always)]
fn convert<const MARK: bool>(c: &Column, xs: &[f64], pats: &mut [u64], slow: &mut [u64]) -> bool {
    let (scale, offset) = (c.scale, c.offset);
    let any = match c.conv {
        Conv::Fix { lo, hi, mask } => {
            lanes::<MARK>(
                xs,
                pats,
                slow,
                #[inline(always)]
                |x| {
                    let v = (x + offset) * scale;
                    // `&`, not `&&`: no branch in the loop, so that it vectorises.
                    let ok = (v > lo) & (v < hi);
                    let p = (v + MAGIC).to_bits() & mask;
                    let s = u64::from(!ok);
                    (p, s)
                },
            )
        }
        Conv::Log {
            tscale,
            top,
            log_mask,
            nonzero,
        } => {
            lanes::<MARK>(
                xs,
                pats,
                slow,
                #[inline(always)]
                |x| {
                    let v = (x + offset) * scale;
                    let b = v.to_bits();
                    // The biased exponent with the sign above it: 1..=2046 for positive normals.
                    let eb = b >> 52;
                    let normal = eb.wrapping_sub(1) < 2046;
                    // v = 2^e m, m in [sqrt(1/2), sqrt(2)).
                    let m1 = f64::from_bits((b & FRAC) | ONE);
                    let big = m1 > std::f64::consts::SQRT_2;
                    let m = if big { m1 * 0.5 } else { m1 };
                    // e + 1023 exactly, from the bits of 2^52 + that integer.
                    let ef =
                        f64::from_bits(TWO52 | ((eb & 0x7ff) + u64::from(big))) - (TWO52F + 1023.0);
                    // ln m = 2 atanh(z) = 2 z S(z^2), z = (m - 1) / (m + 1), |z| < 0.17158,
                    // S(w) = sum w^k / (2k + 1), here to w^5 (z^11): the terms left out
                    // are below w^6 / (13 (1 - w)) < 5.2e-11 relative to S (w < 0.02944),
                    // so `t` is within 5.2e-11 t of its exact value, plus rounding.
                    let z = (m - 1.0) / (m + 1.0);
                    let z2 = z * z;
                    // Estrin's scheme (three independent pairs, then one, then one): a
                    // shorter chain than Horner's, whose latency the loop was bound by.
                    let z4 = z2 * z2;
                    let p01 = 1.0 + z2 * (1.0 / 3.0);
                    let p23 = 1.0 / 5.0 + z2 * (1.0 / 7.0);
                    let p45 = 1.0 / 9.0 + z2 * (1.0 / 11.0);
                    let series = p01 + z4 * (p23 + z4 * p45);
                    let log2m = 2.0 * z * series * std::f64::consts::LOG2_E;
                    let t = (ef + log2m) * tscale;
                    let kb = (t - 0.5) + MAGIC;
                    let d = t - (kb - MAGIC);
                    // The guard: 2^-24, and 2^-33 t (above the series' 5.2e-11 t, the
                    // rounding of both paths, a few 2^-52 t, and libm's `ln`, an ulp).
                    let delta = 5.960_464_477_539_063e-8 + t * 1.164_153_218_269_348_4e-10;
                    let ok = normal & (t >= 1.0) & (t < top) & (d > delta) & (d < 1.0 - delta);
                    let zero = b & !SIGN == 0;
                    let p = if zero {
                        0
                    } else {
                        nonzero | (kb.to_bits() & log_mask)
                    };
                    let s = u64::from(!(ok | zero));
                    (p, s)
                },
            )
        }
        Conv::Float {
            man,
            emask,
            emin,
            emax,
            sign_shift,
            nonzero,
            positive,
        } => {
            let drop = 52 - man;
            let half = 1u64 << (drop - 1);
            // The rounded pattern `q` (biased exponent above `man` mantissa bits, a carry
            // bumping the exponent; below 2^62): `e >= emin` is `q >= qmin`, `e <= emax`
            // is `q < qtop`; every non-finite `v` has `q >= qtop` (`emax <= 1023`), and
            // zero `q < qmin` (`emin >= -1022`).
            let qmin = ((emin + 1023) as u64) << man;
            let qtop = ((emax + 1024) as u64) << man;
            // `(e & emask) << man | q & mmask` is `(q - 1023 << man) & field`.
            let bias = 1023u64 << man;
            let field = (emask << man) | ((1u64 << man) - 1);
            let sign_down = 63 - sign_shift;
            // Every condition is the sign bit of a wrapping difference (all operands are
            // below 2^62), so that no boolean vector is formed and packed: the flag is
            // non-zero exactly where the reference must decide.
            let flag = move |x: f64, pos: u64| {
                let v = (x + offset) * scale;
                let b = v.to_bits();
                let a = b & !SIGN;
                // Wrapping: no overflow (a < 2^63, half <= 2^51), and no overflow
                // check in the dev profile to stop the loop from vectorising.
                let q = a.wrapping_add(half - 1).wrapping_add((a >> drop) & 1) >> drop;
                // Sign bit: `q < qmin` (flushed to zero).
                let z = q.wrapping_sub(qmin);
                // Sign bit: `q >= qtop` (non-finite, or above the largest).
                let above = qtop.wrapping_sub(1).wrapping_sub(q);
                // Sign bit: `0 < a < 2^52`, a subnormal `v` (`a - 1` below `2^52 - 1`,
                // and `a - 1` not wrapped).
                let am1 = a.wrapping_sub(1);
                let subnormal = am1.wrapping_sub((1 << 52) - 1) & !am1;
                // `pfloat`: negative and flushed values are refused too.
                let refused = (above | subnormal | ((b | z) & pos)) & SIGN;
                let pat = ((b & SIGN) >> sign_down) | nonzero | (q.wrapping_sub(bias) & field);
                let p = if (z as i64) < 0 { 0 } else { pat };
                (p, refused)
            };
            if positive {
                lanes::<MARK>(xs, pats, slow, |x| flag(x, SIGN))
            } else {
                lanes::<MARK>(xs, pats, slow, |x| flag(x, 0))
            }
        }
    };
    any != 0
}
