//! Kills for the mutation audit of the log adders' fast paths (`pgr/src/prim/log/add.rs`:
//! `add_fast`, the split `add_index` / `add_finish` passes of the AVX levels, `table_add_fast`;
//! docs/testing.md). `simd_levels.rs` checks every difference at one width (NLOG 17, NMAN
//! 8); the fast paths' masks, shifts and the table's end depend on the width, so this file
//! checks fast == reference, bit for bit, on each SIMD level the processor has, at widths
//! from 12 to 48 bits (both sides of 32, where the emulator switches to 32-bit lanes, and
//! past it), both table options, and on the pairs where a datapath decision flips: the
//! difference at the table's last address and one past it, equal fields, zero flags in
//! every combination, fields at their maximum (the sum wraps in the field), sign bits set.

mod emu_common;

use emu_common::{Rng, each_simd_level};
use pgr::prim::log::{LogRound, PgLogUnsignedAdd, PgLogUnsignedAddItp};

/// Pairs of `nlog`-bit log patterns for an adder whose table has `2^tin` addresses.
fn pairs(nlog: u32, tin: u32, seed: u64) -> (Vec<u64>, Vec<u64>) {
    let field = (1u64 << (nlog - 2)) - 1;
    let mut rng = Rng(seed);
    let (mut x, mut y) = (Vec::new(), Vec::new());
    let mut push = |a: u64, b: u64| {
        x.push(a);
        y.push(b);
        // Both orders: the datapath picks the larger field by a comparison.
        x.push(b);
        y.push(a);
    };
    let table_end = 1u64 << tin;
    // Differences around the table's end (the last address, one past it, a few more) and at
    // its start, from small, middle and maximal fields.
    let diffs: Vec<u64> = (0..4)
        .chain(table_end - 3..table_end + 4)
        .chain([table_end * 2, field])
        .filter(|&d| d <= field)
        .collect();
    for base in [0, 1, field / 3, field - table_end - 4, field] {
        let base = base & field;
        for &d in &diffs {
            let big = base.wrapping_add(d) & field;
            for flags_x in 0..4u64 {
                for flags_y in 0..4u64 {
                    push(flags_x << (nlog - 2) | big, flags_y << (nlog - 2) | base);
                }
            }
        }
    }
    // Random pairs, mostly with both non-zero flags set, some with differences inside the
    // table.
    for k in 0..200 {
        let a = rng.next_u64() & ((1u64 << nlog) - 1);
        let b = if k % 2 == 0 {
            let d = rng.next_u64() % (table_end + 8);
            (a & !field) ^ (rng.next_u64() & (1u64 << (nlog - 1)))
                | ((a & field).wrapping_sub(d) & field)
        } else {
            rng.next_u64() & ((1u64 << nlog) - 1)
        };
        push(a | 1 << (nlog - 2), b | 1 << (nlog - 2));
        push(a, b);
    }
    (x, y)
}

fn check(
    what: &str,
    level: pgr::simd::Level,
    x: &[u64],
    y: &[u64],
    fast: impl Fn(&[u64], &[u64], &mut [u64]),
    reference: impl Fn(u64, u64) -> u64,
) {
    let mut z = vec![0xDEAD_BEEF; x.len()];
    fast(x, y, &mut z);
    for k in 0..x.len() {
        let want = reference(x[k], y[k]);
        assert_eq!(
            z[k], want,
            "{what} at {level:?}: x {:#x} y {:#x}: fast {:#x}, reference {want:#x}",
            x[k], y[k], z[k]
        );
    }
}

/// The full-table adder at widths 12..48 and NMAN 3..12, both table options.
#[test]
fn log_add_fast_equals_reference_across_widths() {
    let mut adders = Vec::new();
    for (nlog, nman) in [
        (12, 3),
        (17, 8),
        (20, 10),
        (26, 8),
        (32, 12),
        (33, 5),
        (40, 12),
        (48, 9),
    ] {
        for round in [LogRound::Pgr, LogRound::Nearest] {
            let a = PgLogUnsignedAdd::with_round(nlog, nman, 1, round)
                .unwrap_or_else(|e| panic!("NLOG {nlog} NMAN {nman}: {e}"));
            let (x, y) = pairs(nlog, a.table_in_bits(), u64::from(nlog * 100 + nman));
            adders.push((format!("log add {nlog}/{nman} {round:?}"), a, x, y));
        }
    }
    each_simd_level(
        "mut_log::log_add_fast_equals_reference_across_widths",
        |l| {
            for (what, a, x, y) in &adders {
                check(
                    what,
                    l,
                    x,
                    y,
                    |x, y, z| a.eval_fast(x, y, z).unwrap(),
                    |x, y| a.eval_ref(x, y),
                );
            }
        },
    );
}

/// The interpolating adder at widths 12, 17 and 33 (both sides of 32), both ROM options.
#[test]
fn log_add_itp_fast_equals_reference_across_widths() {
    let mut adders = Vec::new();
    for (nlog, nman, ncut) in [(12, 4, 2), (17, 8, 6), (33, 10, 5)] {
        for round in [LogRound::Pgr, LogRound::Nearest] {
            let a = match PgLogUnsignedAddItp::with_round(nlog, nman, 1, ncut, round) {
                Ok(a) => a,
                // A ROM entry too close to a rounding boundary is refused (a documented
                // limit of this crate): that width is then not an adder to test.
                Err(e) if e.to_string().contains("rounding boundary") => continue,
                Err(e) => panic!("NLOG {nlog} NMAN {nman} NCUT {ncut}: {e}"),
            };
            let (x, y) = pairs(
                nlog,
                a.table_in_bits(),
                u64::from(nlog * 1000 + nman * 10 + ncut),
            );
            adders.push((
                format!("log add itp {nlog}/{nman}/{ncut} {round:?}"),
                a,
                x,
                y,
            ));
        }
    }
    assert!(
        adders.len() == 6,
        "only {} interpolating adders built",
        adders.len()
    );
    each_simd_level(
        "mut_log::log_add_itp_fast_equals_reference_across_widths",
        |l| {
            for (what, a, x, y) in &adders {
                check(
                    what,
                    l,
                    x,
                    y,
                    |x, y, z| a.eval_fast(x, y, z).unwrap(),
                    |x, y| a.eval_ref(x, y),
                );
            }
        },
    );
}

/// Slices of different lengths are refused with an error, and nothing is written.
#[test]
fn log_add_refuses_mismatched_lengths() {
    let a = PgLogUnsignedAdd::new(17, 8, 1).unwrap();
    let mut z = [7u64; 3];
    assert!(a.eval_fast(&[1, 2, 3], &[1, 2], &mut z).is_err());
    assert!(a.eval_fast(&[1, 2], &[1, 2], &mut z).is_err());
    assert_eq!(z, [7; 3]);
    let b = PgLogUnsignedAddItp::new(17, 8, 1, 6).unwrap();
    assert!(b.eval_fast(&[1, 2, 3], &[1, 2, 3], &mut z[..2]).is_err());
    assert_eq!(z, [7; 3]);
}
