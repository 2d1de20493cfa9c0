//! One step of each narrow unit on 8 lanes of an AVX2 register: the building blocks of
//! the AVX2 loops of `narrow_avx2` (one unit over a block) and of the fused per-pipeline
//! loops of `fused` (every unit of a pipeline on the same 8 pairs, the intermediate
//! values in registers).
//!
//! Each `*Lanes` value holds a unit's constants as plain integers (made anywhere, checked
//! once when it is made: `new` returns `None` for the shapes the step does not cover, and
//! the caller then runs the primitive's scalar `eval_narrow`); its step methods are
//! compiled for AVX2 and are the primitive's `eval_narrow` datapath written on 8 lanes
//! (the argument is beside each step). The steps are `#[inline]` functions with the same
//! target features as their callers, so that they inline into one loop.

#![allow(unsafe_code)]

use std::arch::x86_64::*;

use super::poly::{Lookup, PolyTable, lookup};
use crate::prim::fix::{PgFixAccum, PgFixAddSub};
use crate::prim::log::{LogRound, PgConvFtoL, PgConvLtoF, PgLogExpAdd, PgLogMulDiv, PgLogShift};

/// A broadcast constant.
#[target_feature(enable = "avx2")]
#[inline]
pub(in crate::emu) fn splat(v: u32) -> __m256i {
    _mm256_set1_epi32(v as i32)
}

/// A shift count for the `*_sll` / `*_srl` / `*_sra` forms.
#[target_feature(enable = "avx2")]
#[inline]
pub(in crate::emu) fn count(v: u32) -> __m128i {
    _mm_cvtsi32_si128(v as i32)
}

/// 8 `u32`s from `s[k..k + 8]` (fewer than 8 there: zeros, never read out of bounds).
#[target_feature(enable = "avx2")]
#[inline]
pub(super) fn load8(s: &[u32], k: usize) -> __m256i {
    match s.get(k..k + 8) {
        // SAFETY: the slice has 8 u32s = 32 bytes; loadu has no alignment requirement.
        Some(v) => unsafe { _mm256_loadu_si256(v.as_ptr() as *const __m256i) },
        None => _mm256_setzero_si256(),
    }
}

/// Stores 8 `u32`s into `z[k..k + 8]` (nothing if they are not all there).
#[target_feature(enable = "avx2")]
#[inline]
pub(super) fn store8(z: &mut [u32], k: usize, v: __m256i) {
    if let Some(o) = z.get_mut(k..k + 8) {
        // SAFETY: the slice has 8 u32s = 32 bytes; storeu has no alignment requirement.
        unsafe { _mm256_storeu_si256(o.as_mut_ptr() as *mut __m256i, v) }
    }
}

/// The wrapping sum of the four `u64` lanes of `v`.
#[target_feature(enable = "avx2")]
#[inline]
pub(super) fn hsum64(v: __m256i) -> u64 {
    let mut l = [0u64; 4];
    // SAFETY: `l` is 4 u64s = 32 bytes; storeu has no alignment requirement.
    unsafe { _mm256_storeu_si256(l.as_mut_ptr() as *mut __m256i, v) };
    l.iter().fold(0u64, |a, &b| a.wrapping_add(b))
}

/// The largest of the four `u64` lanes of `v`.
#[target_feature(enable = "avx2")]
#[inline]
pub(super) fn hmax64(v: __m256i) -> u64 {
    let mut l = [0u64; 4];
    // SAFETY: as in `hsum64`.
    unsafe { _mm256_storeu_si256(l.as_mut_ptr() as *mut __m256i, v) };
    l.iter().copied().max().unwrap_or(0)
}

/// `table[i]` for the 8 lanes of `i` (0 for an index beyond the table) by eight scalar
/// loads, the lanes put together again: `lookup8!(table, i)`, a macro so that it is always
/// inlined into its caller (a function compiled for AVX2 with `std::arch::x86_64::*` in
/// scope). On the benchmark machine (AMD EPYC, Zen 3) this ran 2.5 ns per 8 lanes against
/// 3.6 - 4.6 ns for one `vpgatherdd` (the same loop in C, gcc -O2 -mavx2), and the callers'
/// indices are always inside their tables, so the bounds test never branches away.
macro_rules! lookup8 {
    ($t:expr, $i:expr) => {{
        let t: &[u32] = $t;
        let i: __m256i = $i;
        let mut ix = [0u32; 8];
        // SAFETY: `ix` is 8 u32s = 32 bytes; storeu has no alignment requirement.
        unsafe { _mm256_storeu_si256(ix.as_mut_ptr() as *mut __m256i, i) };
        let g = |k: usize| t.get(ix[k] as usize).map_or(0, |&v| v as i32);
        _mm256_setr_epi32(g(0), g(1), g(2), g(3), g(4), g(5), g(6), g(7))
    }};
}
pub(in crate::emu) use lookup8;

/// Horner's rule of degree `D` on the coefficients `c` (highest first, the first
/// `MAX_DEG - D` skipped: [`PolyTable`] pads in front with zeros, so any `D` at least its
/// degree gives its value): `horner!(c, t, D)`, a constant-length loop the compiler unrolls.
macro_rules! horner {
    ($c:expr, $t:expr, $d:expr) => {{
        let (c, t): (&[f32; $crate::emu::poly::MAX_DEG + 1], __m256) = ($c, $t);
        const S: usize = $crate::emu::poly::MAX_DEG - $d;
        let mut p = _mm256_set1_ps(c[S]);
        for &k in &c[S + 1..] {
            p = _mm256_add_ps(_mm256_mul_ps(p, t), _mm256_set1_ps(k));
        }
        p
    }};
}
pub(in crate::emu) use horner;

/// [`PolyTable::eval`] on 8 lanes from the indices `i` (each below the table's length),
/// as a macro so that it is always inlined (a function compiled for AVX2 with
/// `std::arch::x86_64::*` in scope): `poly_step!(table, i)`. `t = i * 2^-k - offset`, Horner's
/// rule, truncation and the integer part: the same binary32 operations in the same order
/// as the twin, so the same bits (the tests run it over every entry).
macro_rules! poly_step {
    ($p:expr, $i:expr) => {{
        let p: &$crate::emu::poly::PolyTable = $p;
        let i: __m256i = $i;
        let t = _mm256_sub_ps(
            _mm256_mul_ps(_mm256_cvtepi32_ps(i), _mm256_set1_ps(p.scale)),
            _mm256_set1_ps(p.offset),
        );
        // Two shapes cover the shipped tables (degrees 4 and 6); anything else runs the
        // padded degree.
        let v = match p.deg {
            0..=4 => $crate::emu::lanes_avx2::horner!(&p.c, t, 4),
            5..=6 => $crate::emu::lanes_avx2::horner!(&p.c, t, 6),
            _ => $crate::emu::lanes_avx2::horner!(&p.c, t, $crate::emu::poly::MAX_DEG),
        };
        let r = _mm256_add_epi32(
            _mm256_cvttps_epi32(v),
            $crate::emu::lanes_avx2::splat(p.base as u32),
        );
        match p.slope {
            0 => r,
            1 => _mm256_add_epi32(r, i),
            s => _mm256_add_epi32(
                r,
                _mm256_mullo_epi32(i, $crate::emu::lanes_avx2::splat(s as u32)),
            ),
        }
    }};
}
pub(in crate::emu) use poly_step;

/// `pg_fix_addsub` (`eval_narrow`): `(a +- b) & mask(nbit)`.
#[derive(Clone, Copy, Debug)]
pub(super) struct FixLanes {
    m: u32,
}

impl FixLanes {
    pub(super) fn new(p: &PgFixAddSub) -> Option<FixLanes> {
        let n = p.nbit();
        (p.narrow_ok() && (1..=32).contains(&n)).then(|| FixLanes {
            m: if n == 32 { u32::MAX } else { (1 << n) - 1 },
        })
    }

    /// What the generated code calls for `pg_fix_addsub(ADD, ..)` (no shipped pipeline
    /// has one; the tests run it).
    #[allow(dead_code)]
    #[target_feature(enable = "avx2")]
    #[inline]
    pub(super) fn add(&self, a: __m256i, b: __m256i) -> __m256i {
        _mm256_and_si256(_mm256_add_epi32(a, b), splat(self.m))
    }

    #[target_feature(enable = "avx2")]
    #[inline]
    pub(super) fn sub(&self, a: __m256i, b: __m256i) -> __m256i {
        _mm256_and_si256(_mm256_sub_epi32(a, b), splat(self.m))
    }
}

/// `pg_log_muldiv` (`eval_narrow`): the flags `((a ^ b) & sign) | (a & b & nonzero)` and
/// the logarithms' sum or difference in the `NLOG - 2` low bits.
#[derive(Clone, Copy, Debug)]
pub(super) struct MulDivLanes {
    lmask: u32,
    sbit: u32,
    nbit: u32,
}

impl MulDivLanes {
    pub(super) fn new(p: &PgLogMulDiv) -> Option<MulDivLanes> {
        let n = p.nlog();
        (p.narrow_ok() && (3..=32).contains(&n)).then(|| MulDivLanes {
            lmask: (1u32 << (n - 2)) - 1,
            sbit: 1 << (n - 1),
            nbit: 1 << (n - 2),
        })
    }

    #[target_feature(enable = "avx2")]
    #[inline]
    fn flags(&self, a: __m256i, b: __m256i) -> __m256i {
        _mm256_or_si256(
            _mm256_and_si256(_mm256_xor_si256(a, b), splat(self.sbit)),
            _mm256_and_si256(_mm256_and_si256(a, b), splat(self.nbit)),
        )
    }

    #[target_feature(enable = "avx2")]
    #[inline]
    pub(super) fn mul(&self, a: __m256i, b: __m256i) -> __m256i {
        let l = splat(self.lmask);
        let s = _mm256_add_epi32(_mm256_and_si256(a, l), _mm256_and_si256(b, l));
        _mm256_or_si256(self.flags(a, b), _mm256_and_si256(s, l))
    }

    #[target_feature(enable = "avx2")]
    #[inline]
    pub(super) fn div(&self, a: __m256i, b: __m256i) -> __m256i {
        let l = splat(self.lmask);
        let s = _mm256_sub_epi32(_mm256_and_si256(a, l), _mm256_and_si256(b, l));
        _mm256_or_si256(self.flags(a, b), _mm256_and_si256(s, l))
    }

    /// `diff & (diff >> 31).wrapping_sub(1)`: the difference where its top bit is clear
    /// (both fields are below 2^30), else 0; `andnot` with the top bit spread.
    #[target_feature(enable = "avx2")]
    #[inline]
    pub(super) fn sdiv(&self, a: __m256i, b: __m256i) -> __m256i {
        let l = splat(self.lmask);
        let d = _mm256_sub_epi32(_mm256_and_si256(a, l), _mm256_and_si256(b, l));
        let d = _mm256_andnot_si256(_mm256_srai_epi32::<31>(d), d);
        _mm256_or_si256(self.flags(a, b), d)
    }
}

/// `pg_log_shift` (`eval_narrow`): the non-zero flag kept, the sign dropped, the field
/// shifted left (wrapping in `NLOG - 2` bits) or right (truncating, or rounding to nearest
/// even with [`LogRound::Nearest`]).
#[derive(Clone, Copy, Debug)]
pub(in crate::emu) struct ShiftLanes {
    pub(in crate::emu) lmask: u32,
    pub(in crate::emu) nbit: u32,
    pub(in crate::emu) s: u32,
    pub(in crate::emu) left: bool,
    pub(in crate::emu) nearest: bool,
}

impl ShiftLanes {
    pub(super) fn new(p: &PgLogShift) -> Option<ShiftLanes> {
        let n = p.nlog();
        let sh = p.nshift();
        let s = sh.unsigned_abs();
        (p.narrow_ok() && (3..=32).contains(&n) && (1..=2).contains(&s)).then(|| ShiftLanes {
            lmask: (1u32 << (n - 2)) - 1,
            nbit: 1 << (n - 2),
            s,
            left: sh > 0,
            nearest: sh < 0 && p.round() == LogRound::Nearest,
        })
    }
}

/// The step of [`ShiftLanes`] as a macro, so that it is always inlined into its caller (a
/// function compiled for AVX2 with `std::arch::x86_64::*` in scope): `shift_step!(lanes, a)`.
macro_rules! shift_step {
    ($c:expr, $a:expr) => {{
        let c: &$crate::emu::lanes_avx2::ShiftLanes = &$c;
        let a: __m256i = $a;
        let l = $crate::emu::lanes_avx2::splat(c.lmask);
        let cnt = $crate::emu::lanes_avx2::count(c.s);
        let flag = _mm256_and_si256(a, $crate::emu::lanes_avx2::splat(c.nbit));
        let field = if c.left {
            // (a << s) & lmask
            _mm256_and_si256(_mm256_sll_epi32(a, cnt), l)
        } else if c.nearest {
            // (l + bias + ((l >> s) & 1)) >> s, bias = 2^(s-1) - 1; below 2^31.
            let f = _mm256_and_si256(a, l);
            let odd = _mm256_and_si256(_mm256_srl_epi32(f, cnt), $crate::emu::lanes_avx2::splat(1));
            let bias = $crate::emu::lanes_avx2::splat((1u32 << (c.s - 1)) - 1);
            _mm256_srl_epi32(_mm256_add_epi32(_mm256_add_epi32(f, bias), odd), cnt)
        } else {
            // (a & lmask) >> s
            _mm256_srl_epi32(_mm256_and_si256(a, l), cnt)
        };
        _mm256_or_si256(flag, field)
    }};
}
pub(in crate::emu) use shift_step;

/// `pg_log_expadd` (`eval_narrow`): `sum = ((a & ifield) + eadd) & field`, the non-zero
/// flag cleared where the sum's top bit (at the flag's position) is set.
#[derive(Clone, Copy, Debug)]
pub(in crate::emu) struct ExpAddLanes {
    pub(in crate::emu) eadd: u32,
    pub(in crate::emu) keep: u32,
    pub(in crate::emu) field: u32,
    pub(in crate::emu) ifield: u32,
    pub(in crate::emu) flag: u32,
}

impl ExpAddLanes {
    pub(super) fn new(p: &PgLogExpAdd) -> Option<ExpAddLanes> {
        let (n, m) = p.widths();
        if !p.narrow_ok() || !(3..=32).contains(&n) || m + 2 >= n {
            return None;
        }
        let e = n - 2 - m;
        let mask = |b: u32| if b >= 64 { u64::MAX } else { (1u64 << b) - 1 };
        Some(ExpAddLanes {
            eadd: (((i64::from(p.nexad()) as u64) & mask(e + 1)) << m) as u32,
            keep: ((1u64 << (n - 1)) | mask(m)) as u32,
            field: (mask(e + 1) << m) as u32,
            ifield: (mask(e) << m) as u32,
            flag: 1u32 << (n - 2),
        })
    }
}

/// The step of [`ExpAddLanes`] as a macro, so that it is always inlined into its caller (a
/// function compiled for AVX2 with `std::arch::x86_64::*` in scope): `expadd_step!(lanes,
/// a)`.
macro_rules! expadd_step {
    ($c:expr, $a:expr) => {{
        let c: &$crate::emu::lanes_avx2::ExpAddLanes = &$c;
        let a: __m256i = $a;
        let flag = $crate::emu::lanes_avx2::splat(c.flag);
        let sum = _mm256_and_si256(
            _mm256_add_epi32(
                _mm256_and_si256(a, $crate::emu::lanes_avx2::splat(c.ifield)),
                $crate::emu::lanes_avx2::splat(c.eadd),
            ),
            $crate::emu::lanes_avx2::splat(c.field),
        );
        // a & flag & !sum
        let nz = _mm256_andnot_si256(sum, _mm256_and_si256(a, flag));
        _mm256_or_si256(
            _mm256_or_si256(
                _mm256_and_si256(a, $crate::emu::lanes_avx2::splat(c.keep)),
                _mm256_andnot_si256(flag, sum),
            ),
            nz,
        )
    }};
}
pub(in crate::emu) use expadd_step;

/// A log adder (`pg_log_unsigned_add` and `_itp`: `prim::log::add::add_narrow`) of width
/// `n` with a table of `2^tin` entries.
#[derive(Clone, Copy, Debug)]
pub(super) struct AddLanes<'a> {
    pub(in crate::emu) up: u32,
    pub(in crate::emu) vmask: u32,
    pub(in crate::emu) lmask: u32,
    pub(in crate::emu) sbit: u32,
    /// `tin >= 31`: every difference is inside the table.
    pub(in crate::emu) all: bool,
    pub(in crate::emu) tl: u32,
    pub(in crate::emu) table: &'a [u32],
    /// Read the table with `vpgatherdd` (unless [`Lookup::Loads`]: scalar loads).
    pub(in crate::emu) gather: bool,
}

impl<'a> AddLanes<'a> {
    /// `None` where the table is not indexable by the masked difference (the caller runs
    /// the scalar code; `narrow_fits` rules that out for an adder that passed `narrow_ok`).
    pub(super) fn new(n: u32, tin: u32, table: &'a [u32]) -> Option<AddLanes<'a>> {
        let lmask = (if tin >= 32 {
            u32::MAX
        } else {
            (1u32 << tin) - 1
        }) & (u32::MAX >> 1);
        if table.len() <= lmask as usize || !(2..=32).contains(&n) {
            return None;
        }
        let all = tin >= 31;
        Some(AddLanes {
            up: 33 - n,
            vmask: (1u32 << (n - 1)) - 1,
            lmask,
            sbit: 1u32 << (n - 1),
            all,
            tl: if all { 0 } else { 1u32 << tin },
            table,
            gather: lookup() != Lookup::Loads,
        })
    }
}

/// The step of [`AddLanes`] as a macro, so that it is always inlined into its caller (a
/// function compiled for AVX2 with `std::arch::x86_64::*` in scope): `add_step!(lanes, a, b)`.
macro_rules! add_step {
    ($c:expr, $a:expr, $b:expr) => {{
        let c = &$c;
        let (a, b): (__m256i, __m256i) = ($a, $b);
        let up = $crate::emu::lanes_avx2::count(c.up);
        let vm = $crate::emu::lanes_avx2::splat(c.vmask);
        // The non-zero flags (bit n-2) moved to bit 31 and spread over the lane.
        let ma = _mm256_srai_epi32::<31>(_mm256_sll_epi32(a, up));
        let mb = _mm256_srai_epi32::<31>(_mm256_sll_epi32(b, up));
        let x1 = _mm256_and_si256(_mm256_and_si256(a, vm), ma);
        let y1 = _mm256_and_si256(_mm256_and_si256(b, vm), mb);
        // Sign: x's if x is non-zero, else y's if y is non-zero.
        let sign = _mm256_or_si256(
            _mm256_and_si256(ma, a),
            _mm256_andnot_si256(ma, _mm256_and_si256(mb, b)),
        );
        let big = _mm256_max_epu32(x1, y1);
        // Both below 2^31: the difference's magnitude without overflow.
        let d = _mm256_abs_epi32(_mm256_sub_epi32(x1, y1));
        // `d < 2^tin`: d < 2^31 always, so with tin >= 31 the test always holds; below, a
        // signed compare of non-negative values.
        let inside = if c.all {
            _mm256_set1_epi32(-1)
        } else {
            _mm256_cmpgt_epi32($crate::emu::lanes_avx2::splat(c.tl), d)
        };
        let idx = _mm256_and_si256(d, $crate::emu::lanes_avx2::splat(c.lmask));
        // Every lane is read (its index is inside the table) and the lanes past it are
        // cleared after: a masked gather would cost the compiler's conversion of the mask
        // to a vector of booleans and back (five more operations).
        let tv = if c.gather {
            let base = c.table.as_ptr() as *const i32;
            // SAFETY: every index is `d & lmask <= lmask < table.len()` (checked in
            // `new`), so each lane loads an element of `table`; scale 4 = size of u32.
            unsafe { _mm256_i32gather_epi32::<4>(base, idx) }
        } else {
            $crate::emu::lanes_avx2::lookup8!(c.table, idx)
        };
        let tv = _mm256_and_si256(tv, inside);
        _mm256_or_si256(
            _mm256_and_si256(sign, $crate::emu::lanes_avx2::splat(c.sbit)),
            _mm256_and_si256(_mm256_add_epi32(big, tv), vm),
        )
    }};
}
pub(in crate::emu) use add_step;

/// `pg_conv_ftol` (`eval_narrow`, with `narrow_ok`): the leading-zero count (which AVX2
/// lacks) from the exponent of the input converted to binary32, corrected where the
/// conversion rounded up to the next power of two; the table load as a gather.
#[derive(Clone, Copy, Debug)]
pub(super) struct FtoLLanes<'a> {
    pub(in crate::emu) body: u32,
    pub(in crate::emu) sh: u32,
    pub(in crate::emu) down: u32,
    pub(in crate::emu) amask: u32,
    pub(in crate::emu) nz_shift: u32,
    pub(in crate::emu) nz_bit: u32,
    pub(in crate::emu) sg_shift: u32,
    pub(in crate::emu) sbit: u32,
    pub(in crate::emu) man: u32,
    /// `23 - (NMAN + 2)`: the address's place in a binary32's fraction field.
    pub(in crate::emu) fdown: u32,
    /// `NMAN + 2 <= 17`: the step [`ftol_step_f!`] applies.
    pub(in crate::emu) flt: bool,
    pub(in crate::emu) table: &'a [u32],
    /// Read the table with `vpgatherdd` (unless [`Lookup::Loads`]: scalar loads).
    pub(in crate::emu) gather: bool,
}

impl<'a> FtoLLanes<'a> {
    /// `None` for the shapes the step does not cover (the caller runs the scalar code).
    /// `p.narrow_ok()` must hold (it scans the table, so the caller checks it once): it
    /// bounds every entry by 2^NMAN, which the datapath relies on as the scalar one does.
    /// `table` is `p`'s table (`p.narrow_table()` or an equal copy).
    pub(super) fn new(p: &PgConvFtoL, table: &'a [u32]) -> Option<FtoLLanes<'a>> {
        let (nfix, nman, nlog) = (p.nfix(), p.log().frac(), p.log().bits());
        let ta = nman + 2;
        if ta > 31 || nfix > 32 || !(2..=32).contains(&nlog) || nfix < 2 {
            return None;
        }
        let amask = ((1u64 << ta) - 1) as u32 & (u32::MAX >> 1);
        if table.len() <= amask as usize {
            return None;
        }
        Some(FtoLLanes {
            body: ((1u64 << (nfix - 1)) - 1) as u32,
            sh: 32 - nfix,
            down: 31 - ta,
            amask,
            nz_shift: 33 - nlog,
            nz_bit: 1u32 << (nlog - 2),
            sg_shift: 32 - nlog,
            sbit: 1u32 << (nlog - 1),
            man: nman,
            fdown: 23u32.saturating_sub(ta),
            flt: ta <= 17,
            table,
            gather: lookup() != Lookup::Loads,
        })
    }
}

/// The step of [`FtoLLanes`] for address widths up to 17 bits: `ftol_step_f!(lanes, x)`.
///
/// The datapath of `eval_narrow` with the leading-one index and the normalised fraction
/// read off a binary32 conversion (AVX2 has no leading-zero count): `a = max(abs, 1)`
/// (`abs = 0` takes `penc = 0` and address 0, as `abs | 1` does in the scalar code; for
/// `abs >= 1` it is `abs` itself, and the address is read from `abs`'s own bits); where
/// `a >= 2^24` its low 7 bits are cleared, so that at most 24 bits remain below and at
/// the leading one (at bit `p <= 30`: bits `p` to 7) and the conversion is exact. Then the
/// biased exponent is `p + 127`, and the 23-bit fraction field holds the bits below the
/// leading one, left-aligned and zero-filled: its top `NMAN + 2` bits are the scalar code's
/// `((abs << lz) >> (31 - ta)) & amask` (the cleared bits lie below them: `p - 10 >= 14`
/// where they are cleared, which needs `NMAN + 2 <= 17`: `FtoLLanes::flt`).
macro_rules! ftol_step_f {
    ($c:expr, $x:expr) => {{
        let c = &$c;
        let xi: __m256i = $x;
        let sh = $crate::emu::lanes_avx2::count(c.sh);
        // The input sign-extended from NFIX bits.
        let v = _mm256_sra_epi32(_mm256_sll_epi32(xi, sh), sh);
        let abs = _mm256_and_si256(_mm256_abs_epi32(v), $crate::emu::lanes_avx2::splat(c.body));
        let a = _mm256_max_epu32(abs, $crate::emu::lanes_avx2::splat(1));
        let big = _mm256_cmpgt_epi32(a, $crate::emu::lanes_avx2::splat(0x00ff_ffff));
        let a = _mm256_andnot_si256(
            _mm256_and_si256(big, $crate::emu::lanes_avx2::splat(0x7f)),
            a,
        );
        let f = _mm256_castps_si256(_mm256_cvtepi32_ps(a));
        let adr = _mm256_and_si256(
            _mm256_srl_epi32(f, $crate::emu::lanes_avx2::count(c.fdown)),
            $crate::emu::lanes_avx2::splat(c.amask),
        );
        let tv = if c.gather {
            let base = c.table.as_ptr() as *const i32;
            // SAFETY: every index is `adr & amask <= amask < table.len()` (checked in
            // `new`); scale 4 = size of u32.
            unsafe { _mm256_i32gather_epi32::<4>(base, adr) }
        } else {
            $crate::emu::lanes_avx2::lookup8!(c.table, adr)
        };
        // `(p << NMAN) + entry` from the biased exponent `p + 127`.
        let pm = _mm256_sub_epi32(
            _mm256_sll_epi32(
                _mm256_srli_epi32::<23>(f),
                $crate::emu::lanes_avx2::count(c.man),
            ),
            $crate::emu::lanes_avx2::splat(127 << c.man),
        );
        let nz = _mm256_andnot_si256(
            _mm256_cmpeq_epi32(abs, _mm256_setzero_si256()),
            $crate::emu::lanes_avx2::splat(c.nz_bit),
        );
        let sign = _mm256_and_si256(
            _mm256_srl_epi32(v, $crate::emu::lanes_avx2::count(c.sg_shift)),
            $crate::emu::lanes_avx2::splat(c.sbit),
        );
        _mm256_or_si256(_mm256_or_si256(sign, nz), _mm256_add_epi32(pm, tv))
    }};
}
pub(in crate::emu) use ftol_step_f;

/// The step of [`FtoLLanes`] for any address width: the leading-one index from the
/// exponent of the input converted to binary32, less one where the rounding carried into
/// the next power of two, then the address by shifts of the input itself:
/// `ftol_step_lz!(lanes, x)`.
macro_rules! ftol_step_lz {
    ($c:expr, $x:expr) => {{
        let c = &$c;
        let xi: __m256i = $x;
        let sh = $crate::emu::lanes_avx2::count(c.sh);
        // The input sign-extended from NFIX bits.
        let v = _mm256_sra_epi32(_mm256_sll_epi32(xi, sh), sh);
        let abs = _mm256_and_si256(_mm256_abs_epi32(v), $crate::emu::lanes_avx2::splat(c.body));
        let a1 = _mm256_or_si256(abs, $crate::emu::lanes_avx2::splat(1));
        // floor(log2(a1)) for 1 <= a1 < 2^31: the binary32 exponent, less one where the
        // rounding carried into the next power of two (then a1 >> e is 0).
        let f = _mm256_castps_si256(_mm256_cvtepi32_ps(a1));
        let e0 = _mm256_sub_epi32(
            _mm256_srli_epi32::<23>(f),
            $crate::emu::lanes_avx2::splat(127),
        );
        let carried = _mm256_cmpeq_epi32(_mm256_srlv_epi32(a1, e0), _mm256_setzero_si256());
        let penc = _mm256_add_epi32(e0, carried);
        let lz = _mm256_sub_epi32($crate::emu::lanes_avx2::splat(31), penc);
        let adr = _mm256_and_si256(
            _mm256_srl_epi32(
                _mm256_sllv_epi32(abs, lz),
                $crate::emu::lanes_avx2::count(c.down),
            ),
            $crate::emu::lanes_avx2::splat(c.amask),
        );
        let tv = if c.gather {
            let base = c.table.as_ptr() as *const i32;
            // SAFETY: every index is `adr & amask <= amask < table.len()` (checked in
            // `new`); scale 4 = size of u32.
            unsafe { _mm256_i32gather_epi32::<4>(base, adr) }
        } else {
            $crate::emu::lanes_avx2::lookup8!(c.table, adr)
        };
        let nz = _mm256_and_si256(
            _mm256_srl_epi32(
                _mm256_add_epi32(abs, $crate::emu::lanes_avx2::splat(i32::MAX as u32)),
                $crate::emu::lanes_avx2::count(c.nz_shift),
            ),
            $crate::emu::lanes_avx2::splat(c.nz_bit),
        );
        let sign = _mm256_and_si256(
            _mm256_srl_epi32(v, $crate::emu::lanes_avx2::count(c.sg_shift)),
            $crate::emu::lanes_avx2::splat(c.sbit),
        );
        _mm256_or_si256(
            _mm256_or_si256(sign, nz),
            _mm256_add_epi32(
                _mm256_sll_epi32(penc, $crate::emu::lanes_avx2::count(c.man)),
                tv,
            ),
        )
    }};
}
pub(in crate::emu) use ftol_step_lz;

/// The step of [`FtoLLanes`] as a macro, so that it is always inlined into its caller (a
/// function compiled for AVX2 with `std::arch::x86_64::*` in scope): `ftol_step!(lanes, x)`,
/// [`ftol_step_f!`] where the lanes' shape allows it (`flt`), else [`ftol_step_lz!`].
macro_rules! ftol_step {
    ($c:expr, $x:expr) => {{
        let c = &$c;
        let x: __m256i = $x;
        if c.flt {
            $crate::emu::lanes_avx2::ftol_step_f!(c, x)
        } else {
            $crate::emu::lanes_avx2::ftol_step_lz!(c, x)
        }
    }};
}
pub(in crate::emu) use ftol_step;

/// A `pg_conv_ltof` read only by a `pg_fix_accum` (`eval_narrow_accum`, PGR's truncating
/// final shift): the signed terms of 8 inputs as two vectors of 4 `u64`s, and their
/// magnitudes (for the range checks' shadow sums).
#[derive(Clone, Copy, Debug)]
pub(super) struct LtoFAccLanes<'a> {
    pub(in crate::emu) mmask: u32,
    pub(in crate::emu) emask: u32,
    pub(in crate::emu) man: u32,
    pub(in crate::emu) up_sign: u32,
    pub(in crate::emu) up_nz: u32,
    pub(in crate::emu) fmask: u64,
    /// Accumulator width: the caller masks its wrapping sums to it.
    pub(in crate::emu) nacc: u32,
    pub(in crate::emu) table: &'a [u32],
    /// The table as a polynomial (`emu::poly`), used instead of the gather when there is
    /// one.
    pub(in crate::emu) poly: Option<PolyTable>,
    /// Read the table with `vpgatherdd` (unless [`Lookup::Loads`]: scalar loads) when
    /// there is no polynomial.
    pub(in crate::emu) gather: bool,
    /// The shape of [`ltof_acc_split!`]: at least 6 integer bits (so that a cleared
    /// non-zero flag, moved above the exponent, makes the shift count 64 or more) and a
    /// shifted seed of at most `NFIX - 1` bits (the magnitude mask is then a no-op).
    pub(in crate::emu) split: bool,
    /// `1 << int_bits`: the non-zero flag's place in `x >> NMAN`.
    pub(in crate::emu) nzb: u32,
}

impl<'a> LtoFAccLanes<'a> {
    /// `None` for the shapes the step does not cover (the caller runs the scalar code):
    /// anything `narrow_accum_ok` refuses, and the rounding option (`LogRound::Nearest`),
    /// whose carry this step does not form. `poly` is the polynomial of `l`'s table
    /// (`Emulator::polys`), if it has one.
    /// `table` is `l`'s table (`l.narrow_table()` or an equal copy).
    pub(super) fn new(
        l: &PgConvLtoF,
        p: &PgFixAccum,
        table: &'a [u32],
        poly: Option<&PolyTable>,
    ) -> Option<LtoFAccLanes<'a>> {
        let (nlog, nman, nfix) = (l.log().bits(), l.log().frac(), l.nfix());
        let mmask = ((1u64 << nman) - 1) as u32 & (u32::MAX >> 1);
        if l.round() != LogRound::Pgr
            || !l.narrow_accum_ok(p)
            || table.len() <= mmask as usize
            || !(3..=32).contains(&nlog)
        {
            return None;
        }
        let ib = l.log().int_bits();
        Some(LtoFAccLanes {
            mmask,
            emask: if ib >= 32 {
                u32::MAX
            } else {
                ((1u64 << ib) - 1) as u32
            },
            man: nman,
            up_sign: 32 - nlog,
            up_nz: 33 - nlog,
            fmask: if nfix > 64 {
                u64::MAX
            } else {
                (1u64 << (nfix - 1)) - 1
            },
            nacc: p.nacc(),
            table,
            poly: poly.copied(),
            gather: lookup() != Lookup::Loads,
            split: (6..=30).contains(&ib) && 64 - nman < nfix,
            nzb: 1u32 << ib.min(30),
        })
    }

    /// The mask of the accumulator's width.
    pub(super) fn acc_mask(&self) -> u64 {
        if self.nacc >= 64 {
            u64::MAX
        } else {
            (1u64 << self.nacc) - 1
        }
    }
}

/// The step of [`LtoFAccLanes`] as a macro, so that it is always inlined into its caller (a
/// function compiled for AVX2 with `std::arch::x86_64::*` in scope): `ltof_acc_step!(lanes,
/// x)`, the terms of inputs `x` (lanes 0-3, lanes 4-7) and their magnitudes as `([terms;
/// 2], [magnitudes; 2])`: the table loads as a gather, the 64-bit shifts as `vpsllvq`
/// (which gives 0 for a count of 64 or more, the `e < 64` case of the scalar code).
macro_rules! ltof_acc_step {
    ($c:expr, $x:expr) => {{
        let c = &$c;
        let v: __m256i = $x;
        let sh_man = $crate::emu::lanes_avx2::count(c.man);
        let idx = _mm256_and_si256(v, $crate::emu::lanes_avx2::splat(c.mmask));
        let tv = match &c.poly {
            Some(p) => $crate::emu::lanes_avx2::poly_step!(p, idx),
            None if c.gather => {
                let base = c.table.as_ptr() as *const i32;
                // SAFETY: every index is `x & mmask <= mmask < table.len()` (checked in
                // `new`); scale 4 = size of u32.
                unsafe { _mm256_i32gather_epi32::<4>(base, idx) }
            }
            None => $crate::emu::lanes_avx2::lookup8!(c.table, idx),
        };
        // Sign (bit nlog-1) and non-zero flag (bit nlog-2) spread over their lanes.
        let neg = _mm256_srai_epi32::<31>(_mm256_sll_epi32(
            v,
            $crate::emu::lanes_avx2::count(c.up_sign),
        ));
        let nz =
            _mm256_srai_epi32::<31>(_mm256_sll_epi32(v, $crate::emu::lanes_avx2::count(c.up_nz)));
        // The exponent field: bits nman .. nman + int_bits of the input.
        let e = _mm256_and_si256(
            _mm256_srl_epi32(v, sh_man),
            $crate::emu::lanes_avx2::splat(c.emask),
        );
        // `e >= 64` shifts everything out: `vpsllvq` gives 0 for such counts
        // ([`sllv64`](crate::emu::lanes_avx2::sllv64), which LLVM cannot rewrite).
        let tnz = _mm256_and_si256(tv, nz);
        let fm = _mm256_set1_epi64x(c.fmask as i64);
        let (t0, m0) = $crate::emu::lanes_avx2::ltof_half(
            _mm256_castsi256_si128(tnz),
            _mm256_castsi256_si128(e),
            _mm256_castsi256_si128(neg),
            sh_man,
            fm,
        );
        let (t1, m1) = $crate::emu::lanes_avx2::ltof_half(
            _mm256_extracti128_si256::<1>(tnz),
            _mm256_extracti128_si256::<1>(e),
            _mm256_extracti128_si256::<1>(neg),
            sh_man,
            fm,
        );
        ([t0, t1], [m0, m1])
    }};
}
pub(in crate::emu) use ltof_acc_step;

/// The table entries of [`LtoFAccLanes`] for the indices `idx` (each at most `mmask`): by
/// its polynomial, a gather or scalar loads, as the lanes say.
macro_rules! ltof_table {
    ($c:expr, $idx:expr) => {{
        let c = &$c;
        let idx: __m256i = $idx;
        match &c.poly {
            Some(p) => $crate::emu::lanes_avx2::poly_step!(p, idx),
            None if c.gather => {
                let base = c.table.as_ptr() as *const i32;
                // SAFETY: every index is `x & mmask <= mmask < table.len()` (checked in
                // `new`); scale 4 = size of u32.
                unsafe { _mm256_i32gather_epi32::<4>(base, idx) }
            }
            None => $crate::emu::lanes_avx2::lookup8!(c.table, idx),
        }
    }};
}
pub(in crate::emu) use ltof_table;

/// [`ltof_acc_step!`] in fewer operations, for the lanes' `split` shape:
/// `ltof_acc_split!(lanes, x)` gives `([w; 2], [m; 2], neg)`, where the `m` are the
/// magnitudes of the even (first vector) and odd (second) 32-bit lanes of `x` as 4 `u64`s
/// each, `w = m ^ s` with `s` the lane's sign spread over 64 bits, and `neg` the sign
/// spread over each 32-bit lane: the signed term `(m ^ s) - s` of each lane is `w` plus 1
/// where `neg` is set, so the caller sums the `w` and subtracts the `neg` lanes (as `-1`)
/// once. Why it is the same datapath as `eval_narrow_accum`:
///
/// * the shift count `c = ((x >> NMAN) & (emask | nzb)) ^ nzb` is the exponent `e` where
///   the non-zero flag is set and `e + 2^int_bits >= 64` where it is clear; `vpsllvq`
///   gives 0 for any count of 64 or more, which is both the zero input and the scalar
///   code's `e >= 64` case, and otherwise `t << e` modulo `2^64`, as the scalar shift;
/// * then `>> NMAN`; the mask to `NFIX - 1` bits is left out since `64 - NMAN < NFIX`
///   (the scalar code leaves it out in the same case);
/// * the even and odd lanes are split in place (the low half of each 64-bit lane masked,
///   or the lane shifted down by 32), without the cross-lane widenings.
macro_rules! ltof_acc_split {
    ($c:expr, $x:expr) => {{
        let c = &$c;
        let v: __m256i = $x;
        let sh_man = $crate::emu::lanes_avx2::count(c.man);
        let idx = _mm256_and_si256(v, $crate::emu::lanes_avx2::splat(c.mmask));
        let tv = $crate::emu::lanes_avx2::ltof_table!(c, idx);
        let cnt = _mm256_xor_si256(
            _mm256_and_si256(
                _mm256_srl_epi32(v, sh_man),
                $crate::emu::lanes_avx2::splat(c.emask | c.nzb),
            ),
            $crate::emu::lanes_avx2::splat(c.nzb),
        );
        let neg = _mm256_srai_epi32::<31>(_mm256_sll_epi32(
            v,
            $crate::emu::lanes_avx2::count(c.up_sign),
        ));
        let lo = _mm256_set1_epi64x(u32::MAX as i64);
        let m0 = _mm256_srl_epi64(
            $crate::emu::lanes_avx2::sllv64(_mm256_and_si256(tv, lo), _mm256_and_si256(cnt, lo)),
            sh_man,
        );
        let m1 = _mm256_srl_epi64(
            $crate::emu::lanes_avx2::sllv64(
                _mm256_srli_epi64::<32>(tv),
                _mm256_srli_epi64::<32>(cnt),
            ),
            sh_man,
        );
        // The sign of each lane over its 64 bits: dwords (0, 0, 2, 2) and (1, 1, 3, 3).
        let s0 = _mm256_shuffle_epi32::<0xa0>(neg);
        let s1 = _mm256_shuffle_epi32::<0xf5>(neg);
        (
            [_mm256_xor_si256(m0, s0), _mm256_xor_si256(m1, s1)],
            [m0, m1],
            neg,
        )
    }};
}
pub(in crate::emu) use ltof_acc_split;

/// `vpsllvq`: each 64-bit lane of `a` shifted left by that of `c`, 0 for a count of 64 or
/// more. As inline assembly, so that LLVM does not see the shift: where it can bound the
/// counts below 2^32 (a zero-extended 32-bit count) it rewrites the intrinsic as a plain
/// shift and then adds a compare and a select per vector for the counts of 64 or more,
/// which the instruction already zeroes (four instructions more per conversion in the
/// `gravity_g5` kernel, `fused::g5`; three in [`ltof_acc_split!`]'s odd half).
/// [`ltof_acc_step!`] and [`ltof_acc_split!`] use it for every count, so that a count of
/// 64 or more needs no clamp.
#[target_feature(enable = "avx2")]
#[inline]
pub(in crate::emu) fn sllv64(a: __m256i, c: __m256i) -> __m256i {
    let r: __m256i;
    // SAFETY: `vpsllvq` reads and writes registers only; AVX2 is enabled for this
    // function (its callers are AVX2 code, run only where AVX2 was detected).
    unsafe {
        std::arch::asm!(
            "vpsllvq {r}, {a}, {c}",
            r = lateout(ymm_reg) r,
            a = in(ymm_reg) a,
            c = in(ymm_reg) c,
            options(pure, nomem, nostack, preserves_flags)
        );
    }
    r
}

/// Four lanes of [`LtoFAccLanes::step`] widened to 64 bits: table entry `t4` (zero where
/// the input is zero), exponent `e4`, sign mask `n4`; the signed term and the magnitude.
#[target_feature(enable = "avx2")]
#[inline]
pub(in crate::emu) fn ltof_half(
    t4: __m128i,
    e4: __m128i,
    n4: __m128i,
    sh_man: __m128i,
    fm: __m256i,
) -> (__m256i, __m256i) {
    let t64 = _mm256_cvtepu32_epi64(t4);
    let e64 = _mm256_cvtepu32_epi64(e4);
    let n64 = _mm256_cvtepi32_epi64(n4);
    // `(t << e) >> nman & fmask`; a count of 64 or more shifts everything out.
    let seed = sllv64(t64, e64);
    let mag = _mm256_and_si256(_mm256_srl_epi64(seed, sh_man), fm);
    (_mm256_sub_epi64(_mm256_xor_si256(mag, n64), n64), mag)
}
