//! A hand-written AVX2 kernel for `gravity_g5` as shipped (GRAPE-5 precision: 32-bit
//! positions, 17-bit logarithms with 8 fraction bits, the interpolated log adder with
//! NCUT 6, NEXAD -31 and -52, 57-bit conversions into 64-bit accumulators), the default
//! for unchecked runs on the AVX2 level.
//!
//! # Why a kernel by hand
//!
//! The generated kernels (`generated.rs`) step every unit through its general lane
//! constants read at run time (shift counts in registers, masks, the choice of lookup
//! inside the loop), and the compiler made a loop of over 4 000 instructions with most
//! constants and live values on the stack out of `gravity_g5`'s. Here every width is a
//! constant, so shifts take immediates and masks fold, and each unit keeps only what its
//! inputs leave to do (the invariants are beside each step below). The tables:
//!
//! * `pg_conv_ftol` (1 024 entries) and `pg_conv_ltof` (256) by their polynomials
//!   (`poly::PolyTable::fit_fma`: degree 6 and 4 in `t` from 1 to 2, the input's bits
//!   as a significand, Horner by fused multiply-adds, equal to the table at **every**
//!   entry, checked when the emulator is built);
//! * the log adders' 4 096-entry table from the adder's own coefficient ROM (40 rows of
//!   `[c0, c1]`, five `vpermd` and four `blendv` per 8 differences, then the adder's
//!   interpolation; `rom_entry` is the plain twin, compared with every entry of the
//!   table when the emulator is built).
//!
//! So the kernel reads no table from memory: on the development machine (AMD EPYC, Zen 3,
//! AVX2) one `vpgatherdd ymm` takes about 12 cycles of throughput (3.9 ns per 8 elements
//! in a C loop doing nothing else), against 1 cycle for a `vpermd` and 0.5 for a shift,
//! shuffle, `blendv`, conversion or `vpmaddwd` (0.25 for an add or a logical operation).
//!
//! # Structure
//!
//! The j run in blocks of 8 groups of 8, each block in five passes with their values in
//! small arrays between them: the differences' logarithms (`ftol`); the squares and the
//! adders `x2 + y2`, `z2 + eps2`; the adder `r2`; `m / r^3` times the differences (and
//! `m / r`); the conversions into the accumulators. The body of one group is a chain about
//! 150 cycles long, longer than the processor's window, so that one loop over whole groups
//! ran at the latency of that chain (1.15 times the narrow evaluator); three passes (the
//! adders together, the conversions with the products) 1.3 - 1.4 times; five about 1.1
//! times more again (pass 1 one component at a time). The groups of one pass are
//! independent.
//!
//! # Measured (development machine, `cargo bench -p pgr --bench emulator`)
//!
//! 1.74 - 1.79 times the narrow evaluator's `gravity_g5` (194 - 199 against 110 - 114 M
//! interactions per second on one thread), 0.051 - 0.054 of the Phantom-GRAPE-class
//! baseline. About 440 instructions per group of 8 pairs at 3.4 per cycle; removing parts
//! of the kernel (`docs/host-performance.md`, seventh round) showed a multiply-add costing
//! about 0.9 cycles, a `vpermd` 0.6 more than a logical operation, a shift or shuffle
//! about 0.3. Gathers instead of the ROM for the adders (any one, two or all three) and
//! for ftol ran no faster (sixth round); nor did Estrin's scheme, memory operands for the
//! polynomials' coefficients, or a shorter ROM (seventh).
//!
//! # Scope and twins
//!
//! The kernel runs when the pipeline's [`signature`](super::signature) is `gravity_g5`'s
//! and every unit has the parameters it was written for (`G5::new`, once when the
//! emulator is built), the processor has FMA and the level is AVX2 (or AVX-512 with
//! [`set_on_avx512`], `PGR_G5_AVX512=1`). Anything else runs the generated kernel
//! (`PGR_FUSED=1`) or the narrow evaluator, which stays the reference twin:
//! `tests/emu_fused.rs` compares this kernel with the reference interpreter on random
//! device words with field edges and on particle sets, with the kernel on and off
//! ([`set_enabled`], `PGR_G5=0`).
//!
//! # Range-checked runs
//!
//! `run_words_checked` (and `Emulator::run`, the host-unit path) takes the kernel in a
//! checking form: beside the sums it ORs the ltof inputs' range check (`guard`: an
//! exponent at the conversion's limit, a compare on the shift count) and bounds each
//! accumulator's sum of term magnitudes. Where neither can fire for an i-particle (the
//! bound below 2^63: its wrapping sum is the exact one), its sums stand and it has no
//! event; else the narrow evaluator's checked loops run it from its first j and find the
//! event as before. Five more instructions per conversion; `tests/emu_range.rs` checks the
//! reports with the kernel on and off on term-limit pairs (at the limit's exponent and one
//! below) and accumulator sums (just under and beyond the range) among 16 to 200 j.
//!
//! Off x86-64 the module holds only its switch, [`applies`] (false there) and
//! [`available`], so that benchmarks and tests name them on every processor.

use crate::emu::Emulator;
#[cfg(target_arch = "x86_64")]
use crate::emu::bind::Unit;
#[cfg(target_arch = "x86_64")]
use crate::emu::poly::PolyTable;
use crate::emu::switch::Switch;
#[cfg(target_arch = "x86_64")]
use crate::prim::fix::AddSub;
#[cfg(target_arch = "x86_64")]
use crate::prim::log::{LogRound, MulDiv};
#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

/// On unless `PGR_G5=0`.
static ENABLED: Switch = Switch::new("PGR_G5", true);

/// Turns the `gravity_g5` kernel on or off for every later run in this process (on unless
/// `PGR_G5=0`); for benchmarks and tests that compare it with the other paths.
pub fn set_enabled(on: bool) {
    ENABLED.set(on);
}

/// Whether the `gravity_g5` kernel is on ([`set_enabled`], else unless `PGR_G5=0`).
pub fn enabled() -> bool {
    ENABLED.get()
}

/// Off unless `PGR_G5_AVX512=1`.
static ON_AVX512: Switch = Switch::new("PGR_G5_AVX512", false);

/// Lets the kernel (AVX2 code) run on the AVX-512 level too, where the narrow evaluator's
/// 16-lane code is the default (not measured against each other yet: no AVX-512 machine
/// here); off unless `PGR_G5_AVX512=1`. The benchmark measures both on such a machine.
pub fn set_on_avx512(on: bool) {
    ON_AVX512.set(on);
}

/// Whether the kernel may run on the AVX-512 level ([`set_on_avx512`]).
pub fn on_avx512() -> bool {
    ON_AVX512.get()
}

/// Sign bit, non-zero flag and magnitude field of the 17-bit logarithms.
#[cfg(target_arch = "x86_64")]
const SB: i32 = 1 << 16;
#[cfg(target_arch = "x86_64")]
const NZ: i32 = 1 << 15;
#[cfg(target_arch = "x86_64")]
const L: i32 = (1 << 15) - 1;

/// What the kernel needs beyond its constants: the two polynomials, the adders' table
/// (by index into the emulator's shared tables) and where each accumulator's sum goes.
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy, Debug)]
pub(in crate::emu) struct G5 {
    /// `pg_conv_ftol`: Horner coefficients of degree 6 in `t = 1 + adr / 1024`, highest first, and the integer
    /// part.
    ftol: [f32; 7],
    ftol_base: i32,
    /// `pg_conv_ltof`: degree 4 in `t = 1 + i / 256`, highest first, with the integer
    /// part `base + i = base - 256 + 256 t` of the fit folded in (`T(i) = trunc(p(t))`,
    /// [`ltof_entry`]).
    ltof: [f32; 5],
    /// The same table from the adder's coefficient ROM (`[c0, c1]` per row of 64
    /// differences, packed as `-c1` (16 bits) `| c0 << 16`, rows 0 to 39: the table is zero from
    /// difference `ROM_END` on), read by `vpermd` and interpolated as the adder does
    /// ([`rom_entry`], checked against every entry of the table).
    rom: [[i32; 8]; 5],

    /// The result position of the accumulators of `a[0..3]` and `p` (nodes 32, 33, 34,
    /// 38).
    acc: [usize; 4],
    /// The ltof inputs' range check (`guard::Check::LtoF`, the same at the four ltof
    /// nodes) as a limit on the kernel's shift count: an input fires it where its flag is
    /// set and its exponent field is at least the limit (`i32::MAX`: never). `None` when
    /// the checks are not of that shape: checked runs then do not take the kernel.
    ltof_limit: Option<i32>,
}

/// The coefficients of `p` as `N` Horner coefficients (its degree at most `N - 1`; the
/// leading ones zero, which `fma(0, t, c) = c` leaves exact).
#[cfg(target_arch = "x86_64")]
fn coeffs<const N: usize>(p: &PolyTable) -> Option<[f32; N]> {
    let c = &p.c[..];
    let k = c.len().checked_sub(N)?;
    if p.deg >= N || c[..k].iter().any(|&v| v != 0.0) {
        return None;
    }
    c[k..].try_into().ok()
}

#[cfg(target_arch = "x86_64")]
impl G5 {
    /// The kernel's data for `em`, when its pipeline is `gravity_g5` with the parameters
    /// the kernel is written for and the processor has FMA.
    pub(in crate::emu) fn new(em: &Emulator) -> Option<G5> {
        if !available() {
            return None;
        }
        // The generated kernel found for the pipeline (`fused::find`, by its signature)
        // is gravity_g5's: the node ids and wiring below are that signature's.
        if super::generated::KERNELS.get(em.fused?)?.1 != super::generated::SIG_GRAVITY_G5 {
            return None;
        }
        let u = &em.units;
        let ok = |id: usize, f: &dyn Fn(&Unit) -> bool| u.get(id).is_some_and(f);
        let log17 = |l: crate::format::Log| l.bits() == 17 && l.frac() == 8;
        let all = [
            (8..=10)
                .all(|id| ok(id, &|u| matches!(u, Unit::FixAddSub(p) if p.op() == AddSub::Sub && p.nbit() == 32 && p.narrow_ok()))),
            (11..=13).all(|id| {
                ok(id, &|u| matches!(u, Unit::FtoL(p) if p.nfix() == 32 && log17(p.log()) && p.narrow_ok()))
            }),
            (14..=16).all(|id| {
                ok(id, &|u| matches!(u, Unit::LogShift(p) if p.nshift() == 1 && p.nlog() == 17 && p.narrow_ok()))
            }),
            ok(20, &|u| {
                matches!(u, Unit::LogShift(p) if p.nshift() == -1 && p.nlog() == 17 && p.round() == LogRound::Pgr && p.narrow_ok())
            }),
            (17..=19).all(|id| {
                ok(id, &|u| matches!(u, Unit::LogAddItp(p) if log17(p.log()) && p.table_in_bits() == 12 && p.narrow_ok()))
            }),
            [(21, MulDiv::Mul), (22, MulDiv::Sdiv), (23, MulDiv::Mul), (24, MulDiv::Mul), (25, MulDiv::Mul), (35, MulDiv::Sdiv)]
                .iter()
                .all(|&(id, op)| ok(id, &|u| matches!(u, Unit::LogMulDiv(p) if p.op() == op && p.nlog() == 17 && p.narrow_ok()))),
            [(26, -31), (27, -31), (28, -31), (36, -52)].iter().all(|&(id, e)| {
                ok(id, &|u| matches!(u, Unit::LogExpAdd(p) if p.nexad() == e && p.widths() == (17, 8) && p.narrow_ok()))
            }),
            [29, 30, 31, 37].iter().all(|&id| {
                ok(id, &|u| matches!(u, Unit::LtoF(p) if log17(p.log()) && p.nfix() == 57 && p.round() == LogRound::Pgr && p.narrow_ok()))
            }),
            [32, 33, 34, 38].iter().all(|&id| {
                ok(id, &|u| matches!(u, Unit::FixAccum(p) if p.nfor() == 57 && p.nacc() == 64))
            }),
        ];
        if !all.iter().all(|&b| b) {
            return None;
        }
        // One table for the three adders, of at least 2^12 entries (indexed by the
        // 12-bit difference), and one each for the three ftol and the four ltof.
        let same = |ids: &[usize]| -> Option<usize> {
            let k = (*em.tables.get(ids[0])?)?;
            ids.iter()
                .all(|&id| em.tables.get(id) == Some(&Some(k)))
                .then_some(k)
        };
        let add = same(&[17, 18, 19])?;
        if em.shared.get(add)?.len() < 1 << 12 {
            return None;
        }
        // The ftol table's first entry is 0: a zero difference gives a zero field (which
        // the adders of the squares rely on).
        if em.shared.get(same(&[11, 12, 13])?)?.first() != Some(&0) {
            return None;
        }
        same(&[29, 30, 31, 37])?;
        let (Unit::FtoL(f), Unit::LtoF(l)) = (&u[11], &u[29]) else {
            return None;
        };
        let pf = PolyTable::fit_fma(em.table(11)?, |a| f.table_target(a), -1.0)?;
        let pl = PolyTable::fit_fma(em.table(29)?, |m| l.table_target(m), -1.0)?;
        if pf.slope != 0
            || pl.slope != 1
            || pf.scale != 1.0 / 1024.0
            || pl.scale != 1.0 / 256.0
            || pf.offset != -1.0
            || pl.offset != -1.0
        {
            return None;
        }
        // The ltof fit `base + i + trunc(p(t))` with its integer part folded into the
        // polynomial (`c1 + 256`, `c0 + base - 256`, exact in binary32): `p` stays at
        // least 1, so that truncating the sum is truncating `p` plus the integer, unless
        // the last rounding crosses an integer: checked at every entry.
        let mut ltof: [f32; 5] = coeffs(&pl)?;
        ltof[3] += 256.0;
        ltof[4] += (pl.base - 256) as f32;
        let ltab = em.table(29)?;
        if !(0..256usize).all(|i| ltof_entry(&ltof, i as i32) == ltab[i] as i32) {
            return None;
        }
        let Unit::LogAddItp(ad) = &u[17] else {
            return None;
        };
        let rom = rom_words(ad.rom())?;
        let table = em.shared.get(add)?;
        if ad.round() != LogRound::Pgr
            || ad.ncut() != 6
            || !(0..1usize << 12).all(|d| rom_entry(&rom, d as i32) == table[d] as i32)
        {
            return None;
        }
        let acc = [32, 33, 34, 38].map(|id| em.acc_nodes.iter().position(|&a| a == id));
        Some(G5 {
            ftol: coeffs(&pf)?,
            ftol_base: pf.base,
            ltof,
            rom,
            acc: [acc[0]?, acc[1]?, acc[2]?, acc[3]?],
            ltof_limit: ltof_limit(em),
        })
    }

    /// Whether range-checked runs can take the kernel (the checks have the shape it
    /// checks: [`G5::ltof_limit`]).
    pub(in crate::emu) fn checkable(&self) -> bool {
        self.ltof_limit.is_some()
    }

    /// Runs the kernel for one i-particle (the i-only node values `ival`, by node id) over
    /// the first `n` j of the columns `cols` (`n` a multiple of 8, at most each column's
    /// length) and adds the sums to `sums` (in the order of the emulator's results);
    /// `None` (nothing done) if the arguments do not fit.
    ///
    /// With `CHECK` (range-checked runs, `run_words_checked`), `Some(true)` only where
    /// neither of the pipeline's checks can fire on these pairs (`guard`): no ltof input
    /// reaches [`G5::ltof_limit`], and every accumulator's terms have magnitudes summing
    /// below 2^63, so that its wrapping sum is the exact one (the bound: the magnitudes
    /// `m < 2^56` summed as `(m0 + m1) >> 16` per pair of lanes, plus one per term, times
    /// 2^16). `Some(false)` otherwise: the caller then runs this i-particle through the
    /// checked loops, which find the event. Without `CHECK`, `Some(true)`.
    ///
    /// # Safety
    /// The processor must have AVX2 and FMA ([`G5::new`] checked it).
    // The passes read and write several per-group arrays by the group's index.
    #[allow(clippy::needless_range_loop)]
    #[target_feature(enable = "avx2,fma")]
    pub(in crate::emu) unsafe fn run<const CHECK: bool>(
        &self,
        ival: &[u128],
        cols: &[Vec<u32>],
        n: usize,
        sums: &mut [u64],
    ) -> Option<bool> {
        if cols.len() != 4
            || sums.len() != 4
            || cols.iter().any(|c| c.len() < n)
            || !n.is_multiple_of(8)
            || (CHECK && self.ltof_limit.is_none())
        {
            return None;
        }
        // The checks' state: any ltof count at the limit; the magnitudes' bound sums.
        let lim = _mm256_set1_epi32(self.ltof_limit.unwrap_or(i32::MAX).saturating_sub(1));
        let mut hit = _mm256_setzero_si256();
        let mut bnd = [_mm256_setzero_si256(); 4];
        let iv = |id: usize| ival.get(id).copied().unwrap_or(0) as u32 as i32;
        let (xi, yi, zi) = (
            _mm256_set1_epi32(iv(4)),
            _mm256_set1_epi32(iv(5)),
            _mm256_set1_epi32(iv(6)),
        );
        // The i operand of the adder z^2 + eps^2, prepared as the adder prepares its
        // operands: its magnitude with the flag where the flag is set, else 0, and its
        // sign where its flag is set.
        let e = iv(7);
        let e_nz = e & NZ != 0;
        let ey1 = _mm256_set1_epi32(if e_nz { e & 0xffff } else { 0 });
        let esg = _mm256_set1_epi32(if e_nz { e & SB } else { 0 });
        let mut rv = [_mm256_setzero_si256(); 5];
        for (v, w) in rv.iter_mut().zip(&self.rom) {
            // SAFETY: `w` holds 8 i32, 32 bytes.
            *v = unsafe { _mm256_loadu_si256(w.as_ptr() as *const __m256i) };
        }
        let mut fc = [_mm256_setzero_ps(); 7];
        for (v, &c) in fc.iter_mut().zip(&self.ftol) {
            *v = _mm256_set1_ps(c);
        }
        let mut lc = [_mm256_setzero_ps(); 5];
        for (v, &c) in lc.iter_mut().zip(&self.ltof) {
            *v = _mm256_set1_ps(c);
        }
        let fbase = _mm256_set1_epi32(self.ftol_base - (127 << 8));
        let mut acc = [_mm256_setzero_si256(); 4];
        // `vpshufb` control: byte 1 of each 32-bit lane into its byte 0, the rest zero
        // (`vpshufb` indexes bytes within each 128-bit half: dword `j` of a half takes
        // byte `4 j + 1`.)
        let b1 = |j: u32| (0x8080_8000u32 | (4 * j + 1)) as i32;
        let byte1 = _mm256_setr_epi32(b1(0), b1(1), b1(2), b1(3), b1(0), b1(1), b1(2), b1(3));
        let mut negs = [_mm256_setzero_si256(); 4];
        let [c0, c1, c2, c3] = [&cols[0][..n], &cols[1][..n], &cols[2][..n], &cols[3][..n]];
        // (Macros rather than closures: a closure does not take the function's target
        // features, so its intrinsics would not inline.)
        macro_rules! splat {
            ($v:expr) => {
                _mm256_set1_epi32($v)
            };
        }

        // `pg_conv_ftol(32, 17, 8)` of 8 differences (the narrow datapath,
        // `lanes_avx2::ftol_step_f`): leading one and address from the binary32 conversion
        // of the magnitude (low bits cleared from 2^24 so that it is exact), the table
        // entry by the polynomial of `t = 1 + adr / 1024`. Output: the sign (at bit 31,
        // not 16, with the difference's bits 16 to 30 beside it: see `lg`), the flag (the magnitude non-zero) and the field `p * 256 +
        // T[adr] <= 7936`; the flag clear implies the field is `T[0] = 0`.
        macro_rules! ftol {
            ($v:expr) => {{
                let v: __m256i = $v;
                let abs = _mm256_and_si256(_mm256_abs_epi32(v), splat!(i32::MAX));
                let a = _mm256_max_epu32(abs, splat!(1));
                let big = _mm256_cmpgt_epi32(a, splat!(0x00ff_ffff));
                let a = _mm256_andnot_si256(_mm256_and_si256(big, splat!(0x7f)), a);
                let f = _mm256_castps_si256(_mm256_cvtepi32_ps(a));
                // t = 1 + adr / 1024 from the top ten fraction bits (the polynomial is
                // fitted in that variable: no subtraction).
                let t = _mm256_castsi256_ps(_mm256_or_si256(
                    _mm256_and_si256(f, splat!(0x007f_e000)),
                    splat!(0x3f80_0000),
                ));
                let mut p = fc[0];
                for c in &fc[1..] {
                    p = _mm256_fmadd_ps(p, t, *c);
                }
                let pm =
                    _mm256_add_epi32(_mm256_slli_epi32::<8>(_mm256_srli_epi32::<23>(f)), fbase);
                // The flag, by `vpsignd`: `NZ` where the magnitude is positive, else 0.
                let nz = _mm256_sign_epi32(splat!(NZ), abs);
                // Flag and field in bits 0 to 15, the difference's own bits 16 to 31 above
                // them (one `vpblendw`): its sign at bit 31, not at the format's bit 16,
                // where the kernel's readers take it (see `lg`).
                _mm256_blend_epi16::<0x55>(
                    v,
                    _mm256_or_si256(nz, _mm256_add_epi32(pm, _mm256_cvttps_epi32(p))),
                )
            }};
        }
        // `pg_log_shift(1)` of an ftol output: flag kept, sign dropped, field doubled
        // (below 2^14, so it does not wrap). Zero field where the flag is clear.
        macro_rules! sq {
            ($l:expr) => {{
                let l: __m256i = $l;
                _mm256_or_si256(
                    _mm256_and_si256(l, splat!(NZ)),
                    _mm256_and_si256(_mm256_slli_epi32::<1>(l), splat!(L)),
                )
            }};
        }
        // The log adder's table read and sum (`lanes_avx2::add_step`), from the operands
        // as the adder prepares them (`x1`, `y1`: flag and magnitude where the flag is
        // set, else 0). The table entry is [`rom_entry`] on 8 lanes: the row's word by
        // `vpermd` from each group of 8 rows (its low 3 bits), the group by the row's bits
        // 3 to 5 (`blendv` reads each lane's top bit: d's bits 9 to 11 moved there), then
        // the adder's interpolation; 0 from `ROM_END` on (the table's zeros, and every
        // difference past the table's 2^12 entries, as `add_step`'s range test).
        macro_rules! add_core {
            ($x1:expr, $y1:expr) => {{
                let (x1, y1): (__m256i, __m256i) = ($x1, $y1);
                let big = _mm256_max_epu32(x1, y1);
                let d = _mm256_abs_epi32(_mm256_sub_epi32(x1, y1));
                let row = _mm256_srli_epi32::<6>(d);
                let gw: [__m256i; 5] =
                    std::array::from_fn(|q| _mm256_permutevar8x32_epi32(rv[q], row));
                let b3 = _mm256_castsi256_ps(opaque(_mm256_slli_epi32::<22>(d)));
                let b4 = _mm256_castsi256_ps(_mm256_slli_epi32::<21>(d));
                let b5 = _mm256_castsi256_ps(_mm256_slli_epi32::<20>(d));
                let ps = _mm256_castsi256_ps;
                let p01 = _mm256_blendv_ps(ps(gw[0]), ps(gw[1]), b3);
                let p23 = _mm256_blendv_ps(ps(gw[2]), ps(gw[3]), b3);
                let p03 = _mm256_blendv_ps(p01, p23, b4);
                let w = _mm256_castps_si256(_mm256_blendv_ps(p03, ps(gw[4]), b5));
                // `256 c0 - c1 dx` by one `vpmaddwd`: (-c1, c0) . (dx, 256); then
                // `(c0 - ((c1 dx) >> 8)) >> 2 = (256 c0 - c1 dx + 255) >> 10` (see
                // `rom_entry`).
                let dx = _mm256_or_si256(_mm256_and_si256(d, splat!(63)), splat!(256 << 16));
                let prod = _mm256_madd_epi16(w, dx);
                let f = _mm256_srai_epi32::<10>(_mm256_add_epi32(prod, splat!(255)));
                // One more at d = 0 (the compare gives -1 there).
                let f = _mm256_sub_epi32(f, _mm256_cmpeq_epi32(d, _mm256_setzero_si256()));
                let tv = _mm256_and_si256(f, _mm256_cmpgt_epi32(splat!(ROM_END), opaque(d)));
                _mm256_and_si256(_mm256_add_epi32(big, tv), splat!(0xffff))
            }};
        }
        // 64-bit terms of `pg_conv_ltof` (PGR's truncation) after `pg_log_expadd(-k)` of a
        // logarithm `x` (the split datapath, `lanes_avx2::ltof_acc_split`), added to
        // `acc[q]`; the sign (bit 31 of `sg`, which is `x`'s sign) spread over the lane is
        // returned, for the caller's count of signs. Only bits 0 to 15 of `x` are read.
        // The expadd's exponent field `e - k` (its flag cleared when it underflows)
        // becomes the shift count `b - (128 + k)`, `b = (x >> 8) & 0xff` (flag and `e`,
        // byte 1 of the lane, by `vpshufb`): `e - k` where the flag is set, negative (a
        // count of `2^32 - ..`) where it is clear or `e < k`; any count of 64 or more
        // shifts everything out, as in the narrow datapath.
        macro_rules! ltof_acc {
            ($x:expr, $sg:expr, $k:expr, $q:expr) => {{
                let x: __m256i = $x;
                // t = 1 + i / 256: the index as the top 8 fraction bits of 1.0 (integer
                // steps only, no conversion).
                let t = _mm256_castsi256_ps(_mm256_or_si256(
                    _mm256_slli_epi32::<15>(_mm256_and_si256(x, splat!(0xff))),
                    splat!(0x3f80_0000),
                ));
                let mut p = lc[0];
                for c in &lc[1..] {
                    p = _mm256_fmadd_ps(p, t, *c);
                }
                let tv = _mm256_cvttps_epi32(p);
                let cnt = _mm256_sub_epi32(_mm256_shuffle_epi8(x, byte1), splat!(128 + $k));
                let neg = _mm256_srai_epi32::<31>($sg);
                let lo = _mm256_set1_epi64x(u32::MAX as i64);
                let m0 = _mm256_srli_epi64::<8>(crate::emu::lanes_avx2::sllv64(
                    _mm256_and_si256(tv, lo),
                    _mm256_and_si256(cnt, lo),
                ));
                let m1 = _mm256_srli_epi64::<8>(crate::emu::lanes_avx2::sllv64(
                    _mm256_srli_epi64::<32>(tv),
                    _mm256_srli_epi64::<32>(cnt),
                ));
                acc[$q] = _mm256_add_epi64(
                    acc[$q],
                    _mm256_add_epi64(
                        _mm256_xor_si256(m0, _mm256_shuffle_epi32::<0xa0>(neg)),
                        _mm256_xor_si256(m1, _mm256_shuffle_epi32::<0xf5>(neg)),
                    ),
                );
                if CHECK {
                    // The ltof input's check `x & mask >= at` is `count >= limit` (the
                    // count is the expadd's exponent where its flag is set, negative
                    // where it is clear: `G5::new`).
                    hit = _mm256_or_si256(hit, _mm256_cmpgt_epi32(cnt, lim));
                    bnd[$q] = _mm256_add_epi64(
                        bnd[$q],
                        _mm256_srli_epi64::<16>(_mm256_add_epi64(m0, m1)),
                    );
                }
                neg
            }};
        }

        // The j in blocks of `G` groups of 8, each block in five passes (see the module
        // docs: Structure). 16 groups ran at the same speed.
        const G: usize = 8;
        // The ftol outputs of the block's differences, each with its sign at bit 31
        // instead of 16 (bits 16 to 30 are the difference's, not the format's): their
        // readers (the squares, the products' flags and fields, the products' signs) read
        // bits 0 to 15 and 31 only.
        let mut lg = [[_mm256_setzero_si256(); 3]; G];
        let mut r2s = [_mm256_setzero_si256(); G];
        let mut s2s = [[_mm256_setzero_si256(); 2]; G];
        let mut s3s = [[_mm256_setzero_si256(); 8]; G];
        // Pass 2: the squares and the adders x2 + y2, z2 + eps2.
        macro_rules! pass2a {
            ($g:expr) => {{
                let l = lg[$g];
                let (x2, y2, z2) = (sq!(l[0]), sq!(l[1]), sq!(l[2]));
                // x2 + y2: both below 2^16 with sign 0 and a zero field where the flag is
                // clear, so each is its own prepared operand, and the sum's sign is 0.
                let x2y2 = add_core!(x2, y2);
                // z2 + eps2: z2 as above; the sign is eps2's where z2's flag is clear.
                let zflag = _mm256_cmpgt_epi32(z2, splat!(L));
                let z2e2 = _mm256_or_si256(_mm256_andnot_si256(zflag, esg), add_core!(z2, ey1));
                s2s[$g] = [x2y2, z2e2];
            }};
        }
        // Pass 3: the adder r2 = (x2 + y2) + (z2 + eps2).
        macro_rules! pass2b {
            ($g:expr) => {{
                let [x2y2, z2e2] = s2s[$g];
                // r2 = x2y2 + z2e2: x2y2 may carry a field with its flag clear (0 + 0
                // gives the table's T[0]), so both operands are masked by their flags;
                // the sign is z2e2's where x2y2's flag is clear and z2e2's is set.
                let ma = _mm256_cmpgt_epi32(x2y2, splat!(L));
                let zl = _mm256_and_si256(z2e2, splat!(0xffff));
                let mb = _mm256_cmpgt_epi32(zl, splat!(L));
                r2s[$g] = _mm256_or_si256(
                    _mm256_andnot_si256(
                        ma,
                        _mm256_and_si256(_mm256_and_si256(mb, z2e2), splat!(SB)),
                    ),
                    add_core!(_mm256_and_si256(x2y2, ma), _mm256_and_si256(zl, mb)),
                );
            }};
        }
        // Pass 4: mass over distance cubed, times the differences (and the potential's
        // mass over distance).
        macro_rules! pass3 {
            ($k0:expr, $g:expr) => {{
                let k = $k0 + 8 * $g;
                let (l, r2) = (lg[$g], r2s[$g]);
                // SAFETY: `k + 8 <= n`, the length of the column slice: the 8 lanes lie
                // inside it.
                let p = unsafe { c3.as_ptr().add(k) } as *const __m256i;
                // SAFETY: `p` points to 8 readable `u32` (above); `loadu` takes any
                // alignment.
                let mj = unsafe { _mm256_loadu_si256(p) };
                // r1 = r2 >> 1 (flag kept, sign dropped, truncating); r3 = r2 * r1: flags
                // r2's (r1's sign is 0, its flag r2's), field wrapping in 15 bits.
                let r2l = _mm256_and_si256(r2, splat!(L));
                let r1l = _mm256_srli_epi32::<1>(r2l);
                let r3l = _mm256_and_si256(_mm256_add_epi32(r2l, r1l), splat!(L));
                // mf = mj sdiv r3 and mp = mj sdiv r1: flags ((mj ^ r) & sign) | (mj & r &
                // flag), with r3's and r1's flags from r2 (so both have the flag `mfn`, mf
                // the sign of `mj ^ r2`, mp `mj`'s); the field difference, 0 below 0 (so
                // below 2^15).
                let mjl = _mm256_and_si256(mj, splat!(L));
                let mfn = _mm256_and_si256(_mm256_and_si256(mj, r2), splat!(NZ));
                // The sign of mf (bit 16 of mj ^ r2) at bit 31, where lg keeps its signs.
                let msg = _mm256_slli_epi32::<15>(_mm256_xor_si256(mj, r2));
                let df = _mm256_sub_epi32(mjl, r3l);
                let mfl = _mm256_andnot_si256(_mm256_srai_epi32::<31>(df), df);
                let dp = _mm256_sub_epi32(mjl, r1l);
                let mp = _mm256_or_si256(mfn, _mm256_andnot_si256(_mm256_srai_epi32::<31>(dp), dp));
                // fx = mf * dx (and y, z): the flag and the field sum (wrapping in 15
                // bits) for `ltof_acc`, and the sign's `mj ^ r2 ^ dx`.
                macro_rules! mul {
                    ($d:expr) => {{
                        let d: __m256i = $d;
                        _mm256_or_si256(
                            _mm256_and_si256(mfn, d),
                            _mm256_and_si256(
                                _mm256_add_epi32(mfl, _mm256_and_si256(d, splat!(L))),
                                splat!(L),
                            ),
                        )
                    }};
                }
                s3s[$g] = [
                    mul!(l[0]),
                    _mm256_xor_si256(msg, l[0]),
                    mul!(l[1]),
                    _mm256_xor_si256(msg, l[1]),
                    mul!(l[2]),
                    _mm256_xor_si256(msg, l[2]),
                    mp,
                    _mm256_slli_epi32::<15>(mj),
                ];
            }};
        }
        // Pass 5: the conversions into the accumulators.
        macro_rules! pass4 {
            ($g:expr) => {{
                let v = s3s[$g];
                negs[0] = _mm256_add_epi32(negs[0], ltof_acc!(v[0], v[1], 31, 0));
                negs[1] = _mm256_add_epi32(negs[1], ltof_acc!(v[2], v[3], 31, 1));
                negs[2] = _mm256_add_epi32(negs[2], ltof_acc!(v[4], v[5], 31, 2));
                negs[3] = _mm256_add_epi32(negs[3], ltof_acc!(v[6], v[7], 52, 3));
            }};
        }
        let mut k0 = 0;
        while k0 < n {
            let groups = ((n - k0) / 8).min(G);
            // Pass 1: the differences' logarithms (pg_fix_addsub(SUB, 32), wrapping, then
            // ftol), one component at a time (fewer constants live than all three at once).
            for (c, (col, xv)) in [(c0, xi), (c1, yi), (c2, zi)].into_iter().enumerate() {
                for g in 0..groups {
                    let k = k0 + 8 * g;
                    // SAFETY: `k + 8 <= n`, the length of every column slice: the 8 lanes
                    // lie inside the column.
                    let p = unsafe { col.as_ptr().add(k) } as *const __m256i;
                    // SAFETY: `p` points to 8 readable `u32` (above); `loadu` takes any
                    // alignment.
                    let xj = unsafe { _mm256_loadu_si256(p) };
                    lg[g][c] = ftol!(_mm256_sub_epi32(xv, xj));
                }
            }
            for g in 0..groups {
                pass2a!(g);
            }
            for g in 0..groups {
                pass2b!(g);
            }
            for g in 0..groups {
                pass3!(k0, g);
            }
            for g in 0..groups {
                pass4!(g);
            }
            k0 += 8 * groups;
        }
        // Each signed term is `w + 1` where its sign is set (`(m ^ s) - s`, `w = m ^ s`):
        // the sum of the `w`, less the signs' count (as -1 per lane; at most n / 8 per
        // lane, so the 32-bit lanes do not wrap for n < 2^34).
        for q in 0..4 {
            let w = super::super::lanes_avx2::hsum64(acc[q]);
            let mut c = [0i32; 8];
            // SAFETY: `c` holds 8 i32, 32 bytes.
            unsafe { _mm256_storeu_si256(c.as_mut_ptr() as *mut __m256i, negs[q]) };
            let count: i64 = c.iter().map(|&v| i64::from(v)).sum();
            let r = self.acc[q];
            sums[r] = sums[r].wrapping_add(w.wrapping_sub(count as u64));
        }
        if !CHECK {
            return Some(true);
        }
        let hits = _mm256_movemask_epi8(hit) != 0;
        // `n` terms per accumulator, each `m < ((m0 + m1) >> 16) * 2^16 + 2^16` for its
        // pair: the sum of magnitudes is below `(bound + n) 2^16`.
        // (Each 64-bit lane sums n / 8 values below 2^41: no wrap for n < 2^26.)
        let small = n < 1 << 26
            && bnd.iter().all(|&b| {
                let mut l = [0u64; 4];
                // SAFETY: `l` holds 4 u64, 32 bytes.
                unsafe { _mm256_storeu_si256(l.as_mut_ptr() as *mut __m256i, b) };
                l.iter()
                    .try_fold(n as u64, |t, &v| t.checked_add(v))
                    .is_some_and(|t| t < 1 << 47)
            });
        Some(!hits && small)
    }
}

/// The limit of [`G5::ltof_limit`] from the emulator's checks of the four ltof nodes: each
/// `x & mask >= at` with `mask` the flag and the 7-bit exponent field (`0xff00`), `at` the
/// flag with the limit in that field (or `u64::MAX`, never), the same at all four.
#[cfg(target_arch = "x86_64")]
fn ltof_limit(em: &Emulator) -> Option<i32> {
    use crate::emu::guard::Check;
    let one = |id: usize| match em.checks.get(id)? {
        Check::LtoF {
            mask: 0xff00,
            at: u64::MAX,
        } => Some(i32::MAX),
        Check::LtoF { mask: 0xff00, at } if at & !0x7f00 == 0x8000 => Some((at >> 8) as i32 & 0x7f),
        _ => None,
    };
    let l = one(29)?;
    [30, 31, 37]
        .iter()
        .all(|&id| one(id) == Some(l))
        .then_some(l)
}

/// `x` unchanged, through an empty inline assembly block, so that LLVM knows nothing of
/// its value: where it can see how a value was made it rewrites some steps into longer
/// ones (a `blendv` on a left shift into an `and` and a compare; a signed compare of a
/// value it knows is non-negative into a `vpminud` and a compare).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
fn opaque(x: __m256i) -> __m256i {
    let mut x = x;
    // SAFETY: the block is empty: it reads and writes only the register holding `x`.
    unsafe {
        std::arch::asm!(
            "/* {x} */",
            x = inout(ymm_reg) x,
            options(pure, nomem, nostack, preserves_flags)
        );
    }
    x
}

/// The ltof table's entry at `i < 256` as the kernel computes it (the plain twin): Horner
/// by fused multiply-adds in `t = 1 + i / 256` on the folded coefficients `c` (highest
/// degree first), truncated.
#[cfg(target_arch = "x86_64")]
fn ltof_entry(c: &[f32; 5], i: i32) -> i32 {
    let t = f32::from_bits(0x3f80_0000 | (i as u32) << 15);
    c[1..].iter().fold(c[0], |p, &k| p.mul_add(t, k)) as i32
}

/// The first difference past the ROM rows the kernel holds (5 groups of 8 rows of 64).
#[cfg(target_arch = "x86_64")]
const ROM_END: i32 = 40 << 6;

/// The adder's first 40 ROM rows packed for the kernel as two signed 16-bit halves, `-c1`
/// low and `c0` high (the operands of one `vpmaddwd`), when every coefficient fits (`0 <=
/// c0, c1 < 2^15`). (The rows past them must give zero entries: [`G5::new`] compares
/// [`rom_entry`] with the whole table.)
#[cfg(target_arch = "x86_64")]
fn rom_words(rom: &[[i64; 2]]) -> Option<[[i32; 8]; 5]> {
    let mut w = [[0i32; 8]; 5];
    for (r, &[c0, c1]) in rom.iter().enumerate().take(40) {
        if !(0..1 << 15).contains(&c0) || !(0..1 << 15).contains(&c1) {
            return None;
        }
        w[r / 8][r % 8] = ((-c1 & 0xffff) | c0 << 16) as i32;
    }
    Some(w)
}

/// The adder's table entry at difference `d >= 0` from the packed ROM, as the kernel's
/// vector steps compute it (the plain twin): `prim::log::add`'s interpolation
/// `max((c0 - ((c1 dx) >> 8)) >> 2, 0) & 255` (`dx` the low 6 bits), `256` at `d = 0`,
/// and 0 from [`ROM_END`] on.
#[cfg(target_arch = "x86_64")]
fn rom_entry(rom: &[[i32; 8]; 5], d: i32) -> i32 {
    if d >= ROM_END {
        return 0;
    }
    let row = (d >> 6) as usize;
    let w = rom[row / 8][row % 8];
    let (neg_c1, c0) = (i32::from(w as i16), w >> 16);
    // The adder's `(c0 - ((c1 dx) >> 8)) >> 2` without its clamp to `[0, 255]` (which
    // never acts below `ROM_END` in the shipped table: `G5::new` compares the whole
    // table), as one sum of products: with `c1 dx = 256 q + r`, `0 <= r < 256`, it is
    // `floor((c0 - q) / 4) = floor((256 (c0 - q) + 255 - r) / 1024)`. One more at `d = 0`
    // (255 + 1 = 256, the adder's value there).
    let f = (neg_c1 * (d & 63) + c0 * 256 + 255) >> 10;
    f + i32::from(d == 0)
}

/// Whether `em`'s pipeline runs this kernel (when it is on, in unchecked runs on the AVX2
/// level): it is `gravity_g5` with the parameters the kernel is written for, and the
/// processor has FMA.
pub fn applies(em: &Emulator) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        em.g5.is_some()
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = em;
        false
    }
}

/// Whether this processor has what the kernel needs (x86-64 with AVX2 and FMA), whatever
/// the pipeline.
pub fn available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}
