//! Conversions between two's-complement fixed point and the log format:
//! [`PgConvFtoL`] (`pg_conv_ftol`) and [`PgConvLtoF`] (`pg_conv_ltof`).

use super::{LogRound, mask};
use super::{check_len, check_log};
use crate::error::{Error, Result};
use crate::format::Log;

/// `pg_conv_ftol(x, z, NFIX, NLOG, NMAN, latency)`: two's-complement `fix(NFIX)` to
/// `log(NLOG, NMAN)`.
///
/// Exactly PGR's generated emulator (`thamada/fpl.05`, `Final/mat/PairWiseErr/pglib.c`,
/// `pg_conv_ftol_fix32_log17_man8`; the widths as the generator sets them,
/// `generate_c_pg_conv_ftol` in PGPG's `pgpgc` sources):
///
/// 1. sign = bit `NFIX-1`; the magnitude is the low `NFIX-1` bits, negated
///    (`(!body + 1) & mask(NFIX-1)`) when the sign is set. So `-2^(NFIX-1)` has magnitude
///    0 and converts to a zero with the sign bit set (PGR's edge, kept).
/// 2. non-zero flag = magnitude != 0; a priority encoder gives `p`, the index of the
///    leading one (0 for a zero magnitude), kept in `W` bits, `W` = 5 for `NFIX` 17..=32,
///    4 for 9..=16, 3 for 5..=8, 2 for 3..=4, 1 for 2.
/// 3. The `A = NMAN + 2` bits below the leading one (zero-filled on the right when
///    `p < A`) address the table `T(a) = (int)(2^NMAN * ln(1 + (a + 0.5) / 2^A) / ln 2 + 0.5)`
///    (binary64, that order of operations).
/// 4. If bit `NMAN` of `T(a)` is set (the table value rounds up to 1.0) the fraction is 0
///    and the integer part `p + 1` (the carry); else the fraction is `T(a)` and the integer
///    part `p`. The integer part is masked to `W` bits.
///
/// Error against exact `log2|x|` (`|x| != 0`): at most `0.5 * 2^-NMAN` from the table's
/// rounding plus `0.5 * 2^-A / ln 2 = 0.18 * 2^-NMAN` from addressing by the `A` leading
/// fraction bits at the cell's midpoint, so a relative error of the value of at most
/// `2^(0.6803 * 2^-NMAN) - 1` (1.84e-3 for `NMAN = 8`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PgConvFtoL {
    nfix: u32,
    log: Log,
    penc_bits: u32,
    /// The pipeline latency (PGDL's last argument).
    pub latency: u32,
    /// Table of `A`-bit addresses: the fraction in the low `NMAN` bits, the carry into the
    /// integer part in bit `NMAN`.
    table: Vec<u32>,
}

/// Width of PGR's priority-encoder output for an `nfix`-bit input.
fn penc_bits(nfix: u32) -> Option<u32> {
    match nfix {
        17..=32 => Some(5),
        9..=16 => Some(4),
        5..=8 => Some(3),
        3..=4 => Some(2),
        2 => Some(1),
        _ => None,
    }
}

/// PGR's ftol table entry, raw (the carry is bit `nman`).
fn ftol_table(adr: u64, nman: u32) -> u64 {
    ftol_table_value(adr, nman) as u64
}

/// The binary64 value whose truncation is [`ftol_table`].
fn ftol_table_value(adr: u64, nman: u32) -> f64 {
    let a = (adr as f64 + 0.5) / (1u64 << (nman + 2)) as f64;
    (1u64 << nman) as f64 * (1.0 + a).ln() / std::f64::consts::LN_2 + 0.5
}

impl PgConvFtoL {
    /// The converter from `fix(nfix)` to `log(nlog, nman)`, in PGDL's argument order.
    ///
    /// `nfix` must be 2 to 32 (PGR's priority encoder is defined that far), and the
    /// integer part of the log format must hold the encoder's output (`W` bits above).
    pub fn new(nfix: u32, nlog: u32, nman: u32, latency: u32) -> Result<PgConvFtoL> {
        const NAME: &str = "pg_conv_ftol";
        let log = check_log(NAME, nlog, nman)?;
        let penc = penc_bits(nfix).ok_or_else(|| Error::InvalidParameter {
            primitive: NAME,
            reason: format!("fix width {nfix}: PGR's converter takes 2 to 32 bits"),
        })?;
        if penc > log.int_bits() {
            return Err(Error::InvalidParameter {
                primitive: NAME,
                reason: format!(
                    "{log} has {} integer bits, fewer than the {penc} bits of the leading-one \
                     index of a {nfix}-bit fixed-point value",
                    log.int_bits()
                ),
            });
        }
        if nman > 18 {
            return Err(Error::InvalidParameter {
                primitive: NAME,
                reason: format!(
                    "NMAN {nman}: the table of 2^(NMAN+2) entries is limited to NMAN <= 18"
                ),
            });
        }
        let table = (0..1u64 << (nman + 2))
            .map(|a| ftol_table(a, nman) as u32)
            .collect();
        Ok(PgConvFtoL {
            nfix,
            log,
            penc_bits: penc,
            latency,
            table,
        })
    }

    /// The output format.
    pub fn log(&self) -> Log {
        self.log
    }

    /// The input width.
    pub fn nfix(&self) -> u32 {
        self.nfix
    }

    /// Width of the leading-one index (PGR's priority encoder output), `W` above.
    pub fn penc_bits(&self) -> u32 {
        self.penc_bits
    }

    /// The table of `2^(NMAN+2)` entries as the fast path uses it (the fraction in the low
    /// `NMAN` bits, the carry in bit `NMAN`); the HDL generator's ROM.
    pub fn table(&self) -> &[u32] {
        &self.table
    }

    /// The unrounded value of table entry `adr`: the entry is its truncation (for the
    /// emulator's in-register tables, which are fitted to such values and then checked
    /// against every entry; the x86-64 kernel and the tests read it).
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    pub(crate) fn table_target(&self, adr: u64) -> f64 {
        ftol_table_value(adr, self.log.frac())
    }

    /// Reference: one value, step by step as PGR's emulator (only the low `NFIX` bits of
    /// `x` are read).
    pub fn eval_ref(&self, x: u64) -> u64 {
        let (nfix, nman, nlog) = (self.nfix, self.log.frac(), self.log.bits());
        let body_mask = mask(nfix - 1);
        let sign = (x >> (nfix - 1)) & 1;
        let body = x & body_mask;
        let abs = if sign == 1 {
            ((body ^ body_mask) + 1) & body_mask
        } else {
            body
        };
        let abs_decimal = abs & mask(nfix - 2);
        let nonzero = u64::from(abs != 0);
        let mut penc = 0u32;
        for i in (0..32).rev() {
            if (abs >> i) & 1 == 1 {
                penc = i;
                break;
            }
        }
        let penc = penc & mask(self.penc_bits) as u32;
        let ta = nman + 2;
        let adr = if penc >= ta {
            mask(ta) & (abs_decimal >> (penc - ta))
        } else {
            mask(ta) & ((abs_decimal << ta) >> penc)
        };
        let mut data = ftol_table(adr, nman);
        let overflow = (data >> nman) & 1;
        if overflow == 1 {
            data = 0;
        }
        let mantissa = data & mask(nman);
        let exponent = mask(self.penc_bits) & (u64::from(penc) + overflow);
        (sign << (nlog - 1)) | (nonzero << (nlog - 2)) | (exponent << nman) | mantissa
    }

    /// Fast: `z[i] = eval_ref(x[i])`, over slices of equal length.
    pub fn eval_fast(&self, x: &[u64], z: &mut [u64]) -> Result<()> {
        check_len("pg_conv_ftol", &[x.len()], z.len())?;
        let (nfix, nman, nlog) = (self.nfix, self.log.frac(), self.log.bits());
        let body_mask = mask(nfix - 1);
        let ta = nman + 2;
        let amask = mask(ta);
        let emask = mask(self.penc_bits);
        let table = &self.table[..];
        // 2^A entries: masking by the length drops the bounds check.
        let tmask = table.len().wrapping_sub(1);
        // From the table entry `t` on.
        let finish = move |xi: u64, abs: u64, penc: u32, t: u64| {
            let sign = (xi >> (nfix - 1)) & 1;
            let nonzero = u64::from(abs != 0);
            let carry = (t >> nman) & 1;
            let mantissa = t & mask(nman) & carry.wrapping_sub(1);
            let exponent = (u64::from(penc) + carry) & emask;
            (sign << (nlog - 1)) | (nonzero << (nlog - 2)) | (exponent << nman) | mantissa
        };
        let whole = |z: &mut [u64]| {
            for (zi, &xi) in z.iter_mut().zip(x) {
                let sign = (xi >> (nfix - 1)) & 1;
                let body = xi & body_mask;
                // Two's-complement magnitude without a branch: (body ^ m) - m for m all ones.
                let m = sign.wrapping_neg() & body_mask;
                let abs = ((body ^ m).wrapping_add(sign)) & body_mask;
                let penc = 63 - (abs | 1).leading_zeros();
                // abs < 2^31 and ta <= 20: the shifted value fits, both of PGR's shifter cases
                // in one expression.
                let adr = ((abs << ta) >> penc) & amask;
                let t = u64::from(table[adr as usize & tmask]);
                *zi = finish(xi, abs, penc, t);
            }
        };
        let magnitude = move |xi: u64| {
            let sign = (xi >> (nfix - 1)) & 1;
            let m = sign.wrapping_neg() & body_mask;
            ((xi & body_mask ^ m).wrapping_add(sign)) & body_mask
        };
        // The split passes of the AVX levels: table address, scalar loads, the rest.
        let index = |z: &mut [u64]| {
            for (zi, &xi) in z.iter_mut().zip(x) {
                let abs = magnitude(xi);
                let penc = 63 - (abs | 1).leading_zeros();
                *zi = ((abs << ta) >> penc) & amask;
            }
        };
        let last = |z: &mut [u64]| {
            for (zi, &xi) in z.iter_mut().zip(x) {
                let abs = magnitude(xi);
                let penc = 63 - (abs | 1).leading_zeros();
                *zi = finish(xi, abs, penc, *zi);
            }
        };
        crate::simd::with_lookup!(index(z), last(z), table, z, whole(z));
        Ok(())
    }

    /// Whether [`eval_narrow`](Self::eval_narrow) applies: a log width of at most 32 bits
    /// (the fixed-point input always has at most 32).
    pub(crate) fn narrow_ok(&self) -> bool {
        let nman = self.log.frac();
        self.log.bits() <= 32
            && self.nfix <= 32
            && self.table.len() == 1 << (nman + 2)
            && self.table.iter().all(|&t| t <= 1 << nman)
    }

    /// The address table of the narrow path (`2^(NMAN+2)` entries when
    /// [`narrow_ok`](Self::narrow_ok)), for the emulator's AVX2 kernel.
    pub(crate) fn narrow_table(&self) -> &[u32] {
        &self.table
    }

    /// The fast path on 32-bit lanes (inputs below `2^NFIX`): `z[i] = eval_ref(x[i])` over
    /// the common length, in one pass (the table loads compile to vector gathers on 32-bit
    /// indices). Not dispatched: the caller runs it inside [`crate::simd`]'s dispatch.
    #[inline(always)]
    pub(crate) fn eval_narrow(&self, x: &[u32], z: &mut [u32]) {
        let (nfix, nman, nlog) = (self.nfix, self.log.frac(), self.log.bits());
        let body_mask = mask(nfix - 1) as u32;
        let ta = nman + 2;
        // Below 2^31 as well (a constant bound), so that the compiler may use gathers on
        // 32-bit signed indices.
        let amask = mask(ta) as u32 & (u32::MAX >> 1);
        // Exactly 2^(NMAN + 2) entries (`narrow_ok` checks the length): the masked index is
        // provably in bounds, so the loop has no panic path and vectorises.
        let Some(table) = self.table.get(..=amask as usize) else {
            z.fill(0);
            return;
        };
        let sh = 32 - nfix;
        // Every entry is at most 2^NMAN (`narrow_ok` checks it), so that the entry added
        // to `penc << NMAN` is PGR's carry into the exponent and masked mantissa; and
        // `penc + carry <= NFIX - 1` always fits the exponent field.
        let sbit = 1u32 << (nlog - 1);
        let nz_shift = 33 - nlog;
        let nz_bit = 1u32 << (nlog - 2);
        let body = |v: i32| {
            let abs = v.unsigned_abs() & body_mask;
            let lz = (abs | 1).leading_zeros();
            let penc = 31 - lz;
            // `(abs << ta) >> penc` in 32 bits: the leading one moved to bit 31, then down
            // to bit `ta`, where the mask drops it (abs = 0 gives 0 either way).
            let adr = ((abs << lz) >> (31 - ta)) & amask;
            let t = table[adr as usize];
            // The non-zero flag: abs + (2^31 - 1) reaches bit 31 exactly when abs >= 1.
            let nz = (abs.wrapping_add(u32::MAX >> 1) >> nz_shift) & nz_bit;
            let sign = ((v as u32) >> (32 - nlog)) & sbit;
            sign | nz | ((penc << nman) + t)
        };
        if sh == 0 {
            for (zi, &xi) in z.iter_mut().zip(x) {
                *zi = body(xi as i32);
            }
        } else {
            for (zi, &xi) in z.iter_mut().zip(x) {
                // The signed value; its magnitude modulo 2^(NFIX-1) is PGR's
                // two's-complement negation of the body (the most negative value: 0).
                *zi = body(((xi << sh) as i32) >> sh);
            }
        }
    }
}

/// `pg_conv_ltof(x, z, NLOG, NMAN, NFIX, latency)`: `log(NLOG, NMAN)` to sign-magnitude
/// fixed point of `NFIX` bits (sign in bit `NFIX-1`, magnitude below), the input of
/// [`PgFixAccum`](crate::prim::fix::PgFixAccum).
///
/// Exactly PGR's generated emulator (`thamada/fpl.05`, `Final/mat/PairWiseErr/pglib.c`,
/// `pg_conv_ltof_log17_man8_fix57`; the same in `thamada/PROGRAPE-LinuxDriver`,
/// `progrape/demo/grav1/pg_module.c`):
///
/// 1. sign, non-zero flag, integer part `e` (`NLOG-2-NMAN` bits), fraction `m`.
/// 2. `T(m) = (int)(2^NMAN * (pow(2, m / 2^NMAN) - 1) + 0.5) & mask(NMAN)` (binary64).
/// 3. `s = (1 << NMAN | T(m))` if non-zero, else 0.
/// 4. `s << e` in a 64-bit register (bits above 63 are lost; `e >= 64` gives 0), then
///    shifted right by `NMAN` (truncation) and masked to `NFIX-1` bits: the magnitude.
/// 5. The result is `sign << (NFIX-1) | magnitude` (the sign bit is kept for a zero too).
///
/// Error against exact `2^(log)`: the table rounds `2^(m/2^NMAN)` to `2^-NMAN`, a relative
/// error of at most `2^-(NMAN+1)` (1.95e-3 for `NMAN = 8`); for `e < NMAN` the final
/// truncation adds an absolute error below 1. Magnitudes of `2^(NFIX-1)` or more wrap
/// (the field overflows): the caller chooses `NFIX` and the scales to avoid it.
///
/// With [`LogRound::Nearest`] (PGDL: `pg_conv_ltof(x, z, NLOG, NMAN, NFIX, NST, 6)`, a
/// progrape option) step 4 rounds instead of truncating: the quotient `q = (s << e) >>
/// NMAN` plus one when the `NMAN` dropped bits are above half, or exactly half and `q` is
/// odd (ties to even; at `e = NMAN - 1` half of all values are ties), then masked. The
/// absolute error of step 4 is then at most 1/2 with mean zero, where PGR's truncation
/// loses 1/2 on average: the low bias of weak pairs (`pgr/src/emu/bias.md`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PgConvLtoF {
    log: Log,
    nfix: u32,
    round: LogRound,
    /// The pipeline latency (PGDL's last argument).
    pub latency: u32,
    /// `1 << NMAN | T(m)` for every fraction `m`.
    /// `2^NMAN | T(m)` (at most 21 bits): 32-bit entries, so that the narrow path loads
    /// them with 16-lane gathers.
    table: Vec<u32>,
}

/// PGR's ltof table entry (before the hidden one).
fn ltof_table(m: u64, nman: u32) -> u64 {
    (ltof_table_value(m, nman) as u64) & mask(nman)
}

/// The binary64 value whose truncation, masked, is [`ltof_table`].
fn ltof_table_value(m: u64, nman: u32) -> f64 {
    let depth = (1u64 << nman) as f64;
    let x = 2f64.powf(m as f64 / depth);
    depth * (x - 1.0) + 0.5
}

impl PgConvLtoF {
    /// The converter from `log(nlog, nman)` to `nfix`-bit sign-magnitude, in PGDL's
    /// argument order. `nfix` is 2 to 64.
    pub fn new(nlog: u32, nman: u32, nfix: u32, latency: u32) -> Result<PgConvLtoF> {
        PgConvLtoF::with_round(nlog, nman, nfix, latency, LogRound::Pgr)
    }

    /// The converter with the rounding option `round`.
    pub fn with_round(
        nlog: u32,
        nman: u32,
        nfix: u32,
        latency: u32,
        round: LogRound,
    ) -> Result<PgConvLtoF> {
        const NAME: &str = "pg_conv_ltof";
        let log = check_log(NAME, nlog, nman)?;
        if !(2..=64).contains(&nfix) {
            return Err(Error::InvalidParameter {
                primitive: NAME,
                reason: format!("fix width {nfix}: must be 2 to 64 bits"),
            });
        }
        if nman > 20 {
            return Err(Error::InvalidParameter {
                primitive: NAME,
                reason: format!(
                    "NMAN {nman}: the table of 2^NMAN entries is limited to NMAN <= 20"
                ),
            });
        }
        let table = (0..1u64 << nman)
            .map(|m| ((1u64 << nman) | ltof_table(m, nman)) as u32)
            .collect();
        Ok(PgConvLtoF {
            log,
            nfix,
            round,
            latency,
            table,
        })
    }

    /// The rounding option.
    pub fn round(&self) -> LogRound {
        self.round
    }

    /// The carry of the rounding option: 1 to add to `seed >> NMAN` (0 for PGR's
    /// truncation, or without fraction bits).
    #[inline(always)]
    fn round_up(&self, seed: u64) -> u64 {
        round_carry(self.round, self.log.frac(), seed)
    }

    /// The input format.
    pub fn log(&self) -> Log {
        self.log
    }

    /// The output width.
    pub fn nfix(&self) -> u32 {
        self.nfix
    }

    /// The table `2^NMAN | T(m)` for every fraction `m`; the HDL generator's ROM.
    pub fn table(&self) -> &[u32] {
        &self.table
    }

    /// About the unrounded value of table entry `m`, `2^NMAN + 2^NMAN (2^(m/2^NMAN) - 1) +
    /// 1/2` (the entry is its truncation up to the binary64 rounding of the sum): what the
    /// emulator's in-register tables are fitted to before they are checked against every
    /// entry.
    pub(crate) fn table_target(&self, m: u64) -> f64 {
        let nman = self.log.frac();
        (1u64 << nman) as f64 + ltof_table_value(m, nman)
    }

    /// Reference: one value, step by step as PGR's emulator.
    pub fn eval_ref(&self, x: u64) -> u64 {
        let (nlog, nman, nfix) = (self.log.bits(), self.log.frac(), self.nfix);
        let sign = (x >> (nlog - 1)) & 1;
        let nonzero = (x >> (nlog - 2)) & 1;
        let exponent = (x >> nman) & mask(self.log.int_bits());
        let mantissa = x & mask(nman);
        let shift_in = if nonzero == 1 {
            (1u64 << nman) | ltof_table(mantissa, nman)
        } else {
            0
        };
        let seed = if exponent < 64 {
            shift_in.wrapping_shl(exponent as u32)
        } else {
            0
        };
        let q = seed >> nman;
        let q = match self.round {
            LogRound::Pgr => q,
            LogRound::Nearest if nman == 0 => q,
            LogRound::Nearest => {
                let rem = seed & mask(nman);
                let half = 1u64 << (nman - 1);
                if rem > half || (rem == half && q & 1 == 1) {
                    q + 1
                } else {
                    q
                }
            }
        };
        let magnitude = mask(nfix - 1) & q;
        (sign << (nfix - 1)) | magnitude
    }

    /// Fast: `z[i] = eval_ref(x[i])`, over slices of equal length.
    pub fn eval_fast(&self, x: &[u64], z: &mut [u64]) -> Result<()> {
        check_len("pg_conv_ltof", &[x.len()], z.len())?;
        let (nlog, nman, nfix) = (self.log.bits(), self.log.frac(), self.nfix);
        let emask = mask(self.log.int_bits());
        let mmask = mask(nman);
        let fmask = mask(nfix - 1);
        let table = &self.table[..];
        let tmask = table.len().wrapping_sub(1);
        // From the table entry `t` on.
        let finish = move |xi: u64, t: u64| {
            let sign = (xi >> (nlog - 1)) & 1;
            let nonzero = (xi >> (nlog - 2)) & 1;
            let e = (xi >> nman) & emask;
            let s = t & nonzero.wrapping_neg();
            let keep = u64::from(e < 64).wrapping_neg();
            let seed = (s << (e & 63)) & keep;
            let up = self.round_up(seed);
            (sign << (nfix - 1)) | (((seed >> nman) + up) & fmask)
        };
        let whole = |z: &mut [u64]| {
            for (zi, &xi) in z.iter_mut().zip(x) {
                *zi = finish(xi, u64::from(table[(xi & mmask) as usize & tmask]));
            }
        };
        let last = |z: &mut [u64]| {
            for (zi, &xi) in z.iter_mut().zip(x) {
                *zi = finish(xi, *zi);
            }
        };
        // The AVX levels: scalar table loads (addressed by the fraction field, which is
        // `xi mod 2^NMAN`, the table's length), then the rest vectorised.
        match crate::simd::tokens() {
            crate::simd::Tokens::Avx512(t) => {
                crate::simd::lookup_from(table, x, z);
                crate::simd::with_avx512(t, || last(z));
            }
            crate::simd::Tokens::Avx2(t) => {
                crate::simd::lookup_from(table, x, z);
                crate::simd::with_avx2(t, || last(z));
            }
            crate::simd::Tokens::Portable => whole(z),
        }
        Ok(())
    }

    /// Whether [`eval_narrow`](Self::eval_narrow) applies: a log width of at most 32 bits.
    pub(crate) fn narrow_ok(&self) -> bool {
        self.log.bits() <= 32 && self.table.len() == 1 << self.log.frac()
    }

    /// The fast path from 32-bit lanes (inputs below `2^NLOG`) to 64-bit results:
    /// `z[i] = eval_ref(x[i])` over the common length, in one pass. Not dispatched: the
    /// caller runs it inside [`crate::simd`]'s dispatch.
    #[inline(always)]
    pub(crate) fn eval_narrow(&self, x: &[u32], z: &mut [u64]) {
        let (nlog, nman, nfix) = (self.log.bits(), self.log.frac(), self.nfix);
        let emask = mask(self.log.int_bits());
        // Below 2^31 as well: see `PgConvFtoL::eval_narrow`.
        let mmask = mask(nman) as u32 & (u32::MAX >> 1);
        let fmask = mask(nfix - 1);
        // Exactly 2^NMAN entries (`narrow_ok` checks the length): see `PgConvFtoL`.
        let Some(table) = self.table.get(..=mmask as usize) else {
            z.fill(0);
            return;
        };
        for (zi, &xi) in z.iter_mut().zip(x) {
            let t = u64::from(table[(xi & mmask) as usize]);
            let xi = u64::from(xi);
            let sign = (xi >> (nlog - 1)) & 1;
            let nonzero = (xi >> (nlog - 2)) & 1;
            let e = (xi >> nman) & emask;
            let s = t & nonzero.wrapping_neg();
            let keep = u64::from(e < 64).wrapping_neg();
            let seed = (s << (e & 63)) & keep;
            let up = self.round_up(seed);
            *zi = (sign << (nfix - 1)) | (((seed >> nman) + up) & fmask);
        }
    }

    /// Whether [`eval_narrow_accum`](Self::eval_narrow_accum) applies with `acc`: the
    /// narrow path applies and the accumulator reads `NFIX`-bit sign-magnitude inputs.
    pub(crate) fn narrow_accum_ok(&self, acc: &crate::prim::fix::PgFixAccum) -> bool {
        self.narrow_ok() && acc.nfor() == self.nfix && self.log.int_bits() >= 1
    }

    /// The mantissa table of the narrow paths (`2^NMAN` entries when
    /// [`narrow_ok`](Self::narrow_ok)), for the emulator's AVX2 kernel.
    pub(crate) fn narrow_table(&self) -> &[u32] {
        &self.table
    }

    /// [`eval_narrow`](Self::eval_narrow) followed by `acc`'s accumulation of its results
    /// onto `s`, without storing them: the narrow evaluator's fusion of a `pg_conv_ltof`
    /// whose only reader is a `pg_fix_accum` ([`narrow_accum_ok`](Self::narrow_accum_ok)).
    /// The sign and magnitude go straight into the signed term; the wrapping sum is
    /// associative, so the order of the terms does not matter. Not dispatched. Returns the
    /// new sum, the wrapping sum of this slice's signed terms and their largest magnitude
    /// (from which the caller knows when that wrapping sum is the exact one: `u64::MAX`
    /// says never), and whether `x & cmask >= at` for some input (the emulator's
    /// conversion-overflow check, `guard`'s `Check::LtoF`; `true` also when unsure); the
    /// last two are computed only with `CHECK` (else they are 0 and `false` and mean
    /// nothing).
    #[inline(always)]
    pub(crate) fn eval_narrow_accum<const CHECK: bool>(
        &self,
        acc: &crate::prim::fix::PgFixAccum,
        x: &[u32],
        s: u64,
        (cmask, at): (u64, u64),
    ) -> (u64, u64, u64, bool) {
        let (nlog, nman, nfix) = (self.log.bits(), self.log.frac(), self.nfix);
        // Below 2^31 as well: see `PgConvFtoL::eval_narrow`.
        let mmask = mask(nman) as u32 & (u32::MAX >> 1);
        let fmask = mask(nfix - 1);
        let Some(table) = self.table.get(..=mmask as usize) else {
            return (s, 0, u64::MAX, true);
        };
        // The input's fields at the top of a 64-bit word: sign at bit 63, non-zero flag at
        // 62, the exponent (`int_bits >= 1`, `narrow_accum_ok`) below.
        let up = 64 - nlog;
        let down = 64 - self.log.int_bits();
        let term = |xi: u32, fmask: u64| {
            let t = u64::from(table[(xi & mmask) as usize]);
            let xs = u64::from(xi) << up;
            let neg = ((xs as i64) >> 63) as u64;
            let nonzero = (((xs << 1) as i64) >> 63) as u64;
            let e = (xs << 2) >> down;
            let seed = if e < 64 { (t & nonzero) << e } else { 0 };
            let mag = ((seed >> nman) + self.round_up(seed)) & fmask;
            let over = (u64::from(xi) & cmask) >= at;
            (mag, (mag ^ neg).wrapping_sub(neg), over)
        };
        // Without CHECK (an unchecked run) only the sum: the maximum and the check are
        // left out of the loop.
        let step = |(sum, mx, any): (u64, u64, bool), (mag, t, over): (u64, u64, bool)| {
            if CHECK {
                (sum.wrapping_add(t), mx.max(mag), any | over)
            } else {
                (sum.wrapping_add(t), mx, any)
            }
        };
        // The magnitude mask is a no-op when the shifted seed has at most NFIX-1 bits
        // (not so with rounding: the carry may reach bit NFIX-1).
        let (sum, mx, any) = if 64 - nman < nfix && self.round == LogRound::Pgr {
            x.iter()
                .fold((0, 0, false), |a, &xi| step(a, term(xi, u64::MAX)))
        } else {
            x.iter()
                .fold((0, 0, false), |a, &xi| step(a, term(xi, fmask)))
        };
        (s.wrapping_add(sum) & mask(acc.nacc()), sum, mx, any)
    }
}

/// The rounding carry of [`PgConvLtoF`]'s final shift by `nman`: with
/// [`LogRound::Nearest`], `((seed mod 2^nman) + 2^(nman-1) - 1 + q_0) >> nman` for the
/// quotient's lowest bit `q_0` (ties to even, no overflow: both terms are below `2^nman`);
/// 0 for PGR's truncation or `nman = 0`.
#[inline(always)]
fn round_carry(round: LogRound, nman: u32, seed: u64) -> u64 {
    if round == LogRound::Pgr || nman == 0 {
        return 0;
    }
    let lo = seed & mask(nman);
    let q0 = (seed >> nman) & 1;
    (lo + (1u64 << (nman - 1)) - 1 + q0) >> nman
}
