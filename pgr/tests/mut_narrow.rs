//! Kills for the mutation audit of the narrow evaluator's log adders (`pgr/src/prim/log/add.rs`
//! `add_narrow`, the 32-bit datapath that the narrow evaluator runs on the portable level and
//! on the tails of the AVX2 kernels; docs/testing.md). Written against public behaviour
//! only: the fast evaluator's words and range report equal the reference interpreter's, on
//! each SIMD level the processor has, for a one-adder pipeline fed with device words built
//! to hit the datapath's decisions: the difference of the two logarithms at the table's
//! last address, exactly at its end (`d == 2^TIN`, where the table's contribution is 0) and
//! just past it, equal fields, zero flags and signs in every combination.
//!
//! `emu_narrow` runs the shipped gravity pipelines on random and edge words; their adders'
//! differences almost never land exactly on `2^TIN`, so `d < 2^TIN` -> `d <= 2^TIN` (the
//! first table entry, `T(0)`, added where 0 belongs) passed it.

mod emu_common;

use emu_common::{Rng, simd_coverage, simd_split};
use pgr::emu::{DeviceWords, Emulator, Evaluator};
use pgr::prim::log::{PgLogUnsignedAdd, PgLogUnsignedAddItp};
use pgr::simd::force;

/// The interpolating adders' `NCUT`: gravity_g5's 6, below `NMAN`.
fn ncut(nman: u32) -> u32 {
    6.min(nman - 1)
}

/// `sum_j ltof(aj + bi)` with the full-table adder (`itp` false) or the interpolating one.
fn source(nlog: u32, nman: u32, itp: bool) -> String {
    let ncut = ncut(nman);
    let add = if itp {
        format!("pg_log_unsigned_add_itp(aj, bi, c, {nlog}, {nman}, 4, {ncut});")
    } else {
        format!("pg_log_unsigned_add(aj, bi, c, {nlog}, {nman}, 4);")
    };
    format!(
        "
/NPIPE 1;
/NVMP 1;
/MEM aj <= a[] : log({nlog}, {nman});
/REG bi <= b[] : log({nlog}, {nman});
/REG s => s[] : fix(64);
{add}
pg_conv_ltof(c, f, {nlog}, {nman}, 57, 5);
pg_fix_accum(f, s, 57, 64, 4);
"
    )
}

/// i-particles (one log word each) and j-particles for an adder whose table has `2^tin`
/// addresses: every i against j whose logarithm differs from it by 0..4, by the table's end
/// -3..+3 (the end itself among them), both ways, with zero flags and signs.
/// Log values stay below 40 (the 57-bit conversion never overflows, so the words compare
/// the adder alone).
fn words(nlog: u32, nman: u32, tin: u32) -> (DeviceWords, DeviceWords) {
    let nz = 1u128 << (nlog - 2);
    let sign = 1u128 << (nlog - 1);
    let end = 1u128 << tin;
    let top = 40u128 << nman;
    let bases = [end + 9, 3 << nman, (17 << nman) + 0x5a, (29 << nman) + 1];
    let mut rng = Rng(0x7a11);
    let mut iw = Vec::new();
    let mut jw = Vec::new();
    for (k, &b) in bases.iter().enumerate() {
        for flags in [nz, nz | sign, 0, sign] {
            iw.push(flags | b);
        }
        // The sum's terms take the j word's sign: a j word and its negative would cancel in
        // every sum, hiding both. So each value comes with one sign (alternating by base),
        // beside the zero-flag forms (which take the i word's value and sign).
        let flag_sets = [nz | if k % 2 == 1 { sign } else { 0 }, 0, sign];
        let deltas = (0..5).chain(end - 3..=end + 3);
        for d in deltas {
            for v in [b + d, b.saturating_sub(d)] {
                if v >= top {
                    continue;
                }
                for flags in flag_sets {
                    jw.push(flags | v);
                }
            }
        }
    }
    // Random logarithms in range, flags mostly set: lanes that take the other branch.
    for _ in 0..61 {
        let v = u128::from(rng.next_u64()) % top;
        let flags = if rng.next_u64().is_multiple_of(4) {
            0
        } else {
            nz
        };
        jw.push(flags | v | (u128::from(rng.next_u64() & 1) * sign));
    }
    let i = DeviceWords {
        n: iw.len(),
        per_particle: 1,
        words: iw,
    };
    let j = DeviceWords {
        n: jw.len(),
        per_particle: 1,
        words: jw,
    };
    (i, j)
}

fn check(name: &str, emu: &Emulator, i: &DeviceWords, j: &DeviceWords) {
    let (rw, rr) = emu
        .run_words_checked(i, j, Evaluator::Reference)
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    assert!(
        rr.events.is_empty(),
        "{name}: the words were meant to stay in range: {:?}",
        rr.events
    );
    assert!(rw.words.iter().any(|&w| w != 0), "{name}: all sums are 0");
    // Every j one at a time too (nj = 1: the scalar code alone, no vector lanes), and all j
    // in blocks that leave tails of every length below 8.
    let per = j.per_particle;
    let single: Vec<DeviceWords> = (0..j.n)
        .step_by(7)
        .map(|k| DeviceWords {
            n: 1,
            per_particle: per,
            words: j.words[k * per..(k + 1) * per].to_vec(),
        })
        .collect();
    let single_ref: Vec<DeviceWords> = single
        .iter()
        .map(|jj| {
            emu.run_words(i, jj, Evaluator::Reference)
                .unwrap_or_else(|e| panic!("{name}: {e}"))
        })
        .collect();
    let (ran, _) = simd_split();
    for level in ran {
        force(Some(level));
        assert_eq!(pgr::simd::level(), level, "{name}: forcing {level:?}");
        for block in [0, 1, 13, 64] {
            let f = emu.run_words_checked(i, j, Evaluator::Fast { threads: 1, block });
            let (fw, fr) = match f {
                Ok(x) => x,
                Err(e) => {
                    force(None);
                    panic!("{name}: {e}")
                }
            };
            for (k, (a, b)) in rw.words.iter().zip(&fw.words).enumerate() {
                if a != b {
                    force(None);
                    panic!(
                        "{name} at {level:?}, block {block}: result word {k}: reference \
                         {a:#x}, fast {b:#x}"
                    );
                }
            }
            assert_eq!(fr, rr, "{name} at {level:?}, block {block}: reports differ");
        }
        for (jj, want) in single.iter().zip(&single_ref) {
            let got = emu.run_words(
                i,
                jj,
                Evaluator::Fast {
                    threads: 1,
                    block: 0,
                },
            );
            let got = match got {
                Ok(x) => x,
                Err(e) => {
                    force(None);
                    panic!("{name}: {e}")
                }
            };
            if got.words != want.words {
                force(None);
                panic!(
                    "{name} at {level:?}: j words {:x?} alone: reference {:x?}, fast {:x?}",
                    jj.words, want.words, got.words
                );
            }
        }
        force(None);
    }
}

#[test]
fn log_adders_at_the_table_end_fast_equals_reference() {
    for (nlog, nman) in [(17, 8), (14, 5), (20, 10)] {
        for itp in [false, true] {
            let tin = if itp {
                PgLogUnsignedAddItp::new(nlog, nman, 4, ncut(nman))
                    .expect("adder")
                    .table_in_bits()
            } else {
                PgLogUnsignedAdd::new(nlog, nman, 4)
                    .expect("adder")
                    .table_in_bits()
            };
            let name = format!(
                "{} NLOG {nlog} NMAN {nman} (TIN {tin})",
                if itp {
                    "pg_log_unsigned_add_itp"
                } else {
                    "pg_log_unsigned_add"
                }
            );
            let src = source(nlog, nman, itp);
            let p = pgr::pgdl::parse_str("mut_narrow", &src)
                .unwrap_or_else(|e| panic!("{}", e.render()));
            let emu = Emulator::new(&p).unwrap_or_else(|e| panic!("{e}"));
            let (i, j) = words(nlog, nman, tin);
            check(&name, &emu, &i, &j);
        }
    }
    let (ran, missing) = simd_split();
    simd_coverage("mut_narrow::log_adders_at_the_table_end", &ran, &missing);
}

/// Random j (and i) words of `per` logarithms each, below `2^top_exp` in value (so that a
/// product of two stays inside the 57-bit conversion), non-zero flag mostly set, signs random.
fn log_words(rng: &mut Rng, n: usize, per: usize, top_exp: u128) -> DeviceWords {
    let (nz, sign) = (1u128 << 15, 1u128 << 16);
    let words = (0..n * per)
        .map(|_| {
            let v = u128::from(rng.next_u64()) % (top_exp << 8);
            let flags = if rng.next_u64().is_multiple_of(8) {
                0
            } else {
                nz
            };
            flags | v | (u128::from(rng.next_u64() & 1) * sign)
        })
        .collect();
    DeviceWords {
        n,
        per_particle: per,
        words,
    }
}

fn emulator_of(src: &str) -> Emulator {
    let p = pgr::pgdl::parse_str("mut_narrow", src).unwrap_or_else(|e| panic!("{}", e.render()));
    Emulator::new(&p).unwrap_or_else(|e| panic!("{e}"))
}

/// Two conversions whose accumulators come in the other order: the narrow evaluator fuses
/// each `pg_conv_ltof` into the accumulator that reads it, and must pick the conversion by
/// its output buffer, not the first one before the accumulator (`fuse_ltof_accum`'s guard
/// `z == k` -> `true` added `ya`'s terms into `sb`). The shipped gravity pipelines place
/// every accumulator right after its own conversion, where any pick is the right one.
const CROSSED: &str = "
/NPIPE 1;
/NVMP 1;
/MEM aj <= a[] : log(17, 8);
/MEM cj <= c[] : log(17, 8);
/REG bi <= b[] : log(17, 8);
/REG sa => sa[] : fix(64);
/REG sb => sb[] : fix(64);
pg_log_unsigned_add(aj, bi, x, 17, 8, 4);
pg_log_muldiv(MUL, cj, bi, y, 17, 2);
pg_conv_ltof(x, fx, 17, 8, 57, 5);
pg_conv_ltof(y, fy, 17, 8, 57, 5);
pg_fix_accum(fy, sb, 57, 64, 4);
pg_fix_accum(fx, sa, 57, 64, 4);
";

/// One conversion read by two accumulators: it may not be fused into either (the other
/// would read a buffer nobody wrote). `readers(ltof) == 1` -> `!= 1` fused exactly these.
const SHARED: &str = "
/NPIPE 1;
/NVMP 1;
/MEM aj <= a[] : log(17, 8);
/REG bi <= b[] : log(17, 8);
/REG sa => sa[] : fix(64);
/REG sb => sb[] : fix(60);
pg_log_unsigned_add(aj, bi, x, 17, 8, 4);
pg_conv_ltof(x, fx, 17, 8, 57, 5);
pg_fix_accum(fx, sa, 57, 64, 4);
pg_fix_accum(fx, sb, 57, 60, 4);
";

#[test]
fn conversions_fuse_into_their_own_accumulators() {
    let mut rng = Rng(0xacc);
    for (name, src, jper) in [("crossed", CROSSED, 2), ("shared", SHARED, 1)] {
        let emu = emulator_of(src);
        let i = log_words(&mut rng, 9, 1, 19);
        let j = log_words(&mut rng, 203, jper, 19);
        check(name, &emu, &i, &j);
    }
    let (ran, missing) = simd_split();
    simd_coverage("mut_narrow::conversions_fuse", &ran, &missing);
}

/// `sum_j ltof(aj * bi)`: with `aj` = 2^55 and `bi` = 1, every term is 2^55.
const POWER_SUM: &str = "
/NPIPE 1;
/NVMP 1;
/MEM aj <= a[] : log(17, 8);
/REG bi <= b[] : log(17, 8);
/REG s => s[] : fix(64);
pg_log_muldiv(MUL, aj, bi, y, 17, 2);
pg_conv_ltof(y, f, 17, 8, 57, 5);
pg_fix_accum(f, s, 57, 64, 4);
";

/// The fused conversion + accumulator keeps an exact (i128) shadow of each sum to report an
/// overflow of the 64-bit accumulator: a block's wrapping 64-bit sum is taken as exact only
/// while `max term x block length < 2^63`. Here 256 terms of exactly 2^55 in one block of
/// 256 make exactly 2^63 (one past the accumulator's largest value): that sum wraps to
/// -2^63 in 64 bits, so the bound is strict (`<` -> `<=` lost the overflow from the range
/// report). Checked runs, block 128 (the narrow buffers take twice that, 256 j).
#[test]
fn a_block_summing_to_exactly_2_pow_63_reports_the_overflow() {
    let emu = emulator_of(POWER_SUM);
    let nz = 1u128 << 15;
    let i = DeviceWords {
        n: 3,
        per_particle: 1,
        words: vec![nz, nz, nz],
    };
    let j = DeviceWords {
        n: 256,
        per_particle: 1,
        words: vec![nz | (55 << 8); 256],
    };
    let (rw, rr) = emu
        .run_words_checked(&i, &j, Evaluator::Reference)
        .expect("reference");
    assert_eq!(rr.events.len(), 3, "every i overflows: {:?}", rr.events);
    assert!(
        rr.events
            .iter()
            .all(|e| e.kind == pgr::emu::RangeKind::AccumulatorOverflow),
        "{:?}",
        rr.events
    );
    let (ran, missing) = simd_split();
    for &level in &ran {
        force(Some(level));
        let f = emu.run_words_checked(
            &i,
            &j,
            Evaluator::Fast {
                threads: 1,
                block: 128,
            },
        );
        force(None);
        let (fw, fr) = f.expect("fast");
        assert_eq!(fw, rw, "words at {level:?}");
        assert_eq!(fr, rr, "range report at {level:?}");
    }
    simd_coverage("mut_narrow::a_block_summing_to_2_pow_63", &ran, &missing);
}
