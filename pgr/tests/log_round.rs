//! The rounding options of the log units (`LogRound::Nearest`, PGDL's `RM` 6): fast
//! equals reference bit for bit for every operand (pair) of 10-bit formats, PGR's datapath
//! stays the default, and each option does what its documentation says: errors within
//! half an ulp (the interpolating adder: one ulp) with mean zero where PGR's is biased.

use pgr::format::Log;
use pgr::prim::log::{LogRound, PgConvLtoF, PgLogShift, PgLogUnsignedAdd, PgLogUnsignedAddItp};

const FORMATS: [(u32, u32); 2] = [(10, 4), (10, 5)];
const N: LogRound = LogRound::Nearest;

/// Every pair of 10-bit patterns, as two slices.
fn all_pairs() -> (Vec<u64>, Vec<u64>) {
    let mut x = Vec::with_capacity(1 << 20);
    let mut y = Vec::with_capacity(1 << 20);
    for a in 0..1024u64 {
        for b in 0..1024u64 {
            x.push(a);
            y.push(b);
        }
    }
    (x, y)
}

fn check_binary(
    name: &str,
    fast: impl Fn(&[u64], &[u64], &mut [u64]),
    reference: impl Fn(u64, u64) -> u64,
    width: u32,
) {
    let (x, y) = all_pairs();
    let mut z = vec![0u64; x.len()];
    fast(&x, &y, &mut z);
    for i in 0..x.len() {
        let want = reference(x[i], y[i]);
        assert_eq!(
            z[i], want,
            "{name}: x {:#x} y {:#x}: fast {:#x}, reference {want:#x}",
            x[i], y[i], z[i]
        );
        assert!(
            width >= 64 || want >> width == 0,
            "{name}: output {want:#x} too wide"
        );
    }
}

fn check_unary(
    name: &str,
    inputs: u32,
    fast: impl Fn(&[u64], &mut [u64]),
    reference: impl Fn(u64) -> u64,
    width: u32,
) {
    let x: Vec<u64> = (0..1u64 << inputs).collect();
    let mut z = vec![0u64; x.len()];
    fast(&x, &mut z);
    for (&xi, &zi) in x.iter().zip(&z) {
        let want = reference(xi);
        assert_eq!(
            zi, want,
            "{name}: x {xi:#x}: fast {zi:#x}, reference {want:#x}"
        );
        assert!(
            width >= 64 || want >> width == 0,
            "{name}: output {want:#x} too wide"
        );
    }
}

#[test]
fn defaults_are_pgr() {
    assert_eq!(LogRound::default(), LogRound::Pgr);
    assert_eq!(PgLogShift::new(-1, 17).unwrap().round(), LogRound::Pgr);
    assert_eq!(
        PgLogShift::new(-1, 17).unwrap(),
        PgLogShift::with_round(-1, 17, LogRound::Pgr).unwrap()
    );
    assert_eq!(
        PgConvLtoF::new(17, 8, 57, 5).unwrap(),
        PgConvLtoF::with_round(17, 8, 57, 5, LogRound::Pgr).unwrap()
    );
    assert_eq!(
        PgLogUnsignedAdd::new(17, 8, 4).unwrap(),
        PgLogUnsignedAdd::with_round(17, 8, 4, LogRound::Pgr).unwrap()
    );
    assert_eq!(
        PgLogUnsignedAddItp::new(17, 8, 9, 6).unwrap(),
        PgLogUnsignedAddItp::with_round(17, 8, 9, 6, LogRound::Pgr).unwrap()
    );
    assert_eq!(LogRound::from_code(0), Some(LogRound::Pgr));
    assert_eq!(LogRound::from_code(6), Some(LogRound::Nearest));
    assert_eq!(LogRound::from_code(1), None);
    // The options change the units.
    assert_ne!(
        PgLogUnsignedAddItp::new(17, 8, 9, 6).unwrap().table(),
        PgLogUnsignedAddItp::with_round(17, 8, 9, 6, N)
            .unwrap()
            .table()
    );
}

#[test]
fn nearest_adders_fast_equal_reference_every_pair() {
    for (nlog, nman) in FORMATS {
        let u = PgLogUnsignedAdd::with_round(nlog, nman, 1, N).unwrap();
        check_binary(
            &format!("unsigned_add RM 6 log({nlog},{nman})"),
            |x, y, z| u.eval_fast(x, y, z).unwrap(),
            |x, y| u.eval_ref(x, y),
            nlog,
        );
        for ncut in 2..=nman {
            let u = PgLogUnsignedAddItp::with_round(nlog, nman, 1, ncut, N).unwrap();
            check_binary(
                &format!("unsigned_add_itp RM 6 log({nlog},{nman}) ncut {ncut}"),
                |x, y, z| u.eval_fast(x, y, z).unwrap(),
                |x, y| u.eval_ref(x, y),
                nlog,
            );
        }
    }
}

#[test]
fn nearest_shift_and_ltof_fast_equal_reference_every_value() {
    for (nlog, nman) in FORMATS {
        for s in [-2, -1, 1, 2] {
            let u = PgLogShift::with_round(s, nlog, N).unwrap();
            check_unary(
                &format!("shift {s} RM 6"),
                nlog,
                |x, z| u.eval_fast(x, z).unwrap(),
                |x| u.eval_ref(x),
                nlog - 1,
            );
        }
        for nfix in [4, 12, 24, 57, 64] {
            let u = PgConvLtoF::with_round(nlog, nman, nfix, 1, N).unwrap();
            check_unary(
                &format!("ltof RM 6 log({nlog},{nman}) -> {nfix}"),
                nlog,
                |x, z| u.eval_fast(x, z).unwrap(),
                |x| u.eval_ref(x),
                nfix,
            );
        }
    }
}

/// Ties to even, exactly: the rounded root of every field `l` is the nearest integer to
/// `l / 2^s`, ties to the even one; the errors of all fields sum to zero (PGR's to
/// `-(2^s - 1) / 2` per `2^s` fields).
#[test]
fn nearest_root_rounds_and_is_unbiased() {
    for nlog in [10, 17] {
        for s in [1i32, 2] {
            let (pgr, rn) = (
                PgLogShift::new(-s, nlog).unwrap(),
                PgLogShift::with_round(-s, nlog, N).unwrap(),
            );
            let nbit = 1u64 << (nlog - 2);
            let (mut sum_pgr, mut sum_rn) = (0.0, 0.0);
            for l in 0..nbit {
                let exact = l as f64 / f64::from(1 << s);
                let z = rn.eval_ref(nbit | l);
                assert_eq!(z & nbit, nbit, "flag kept");
                let got = (z & (nbit - 1)) as f64;
                assert_eq!(got, exact.round_ties_even(), "l {l} s {s}");
                sum_rn += got - exact;
                sum_pgr += (pgr.eval_ref(nbit | l) & (nbit - 1)) as f64 - exact;
            }
            let n = nbit as f64;
            eprintln!(
                "root 2^-{s} log width {nlog}: mean error PGR {:+.4} ulp, RM 6 {:+.4} ulp",
                sum_pgr / n,
                sum_rn / n
            );
            assert!((sum_rn / n).abs() < 1e-9, "{}", sum_rn / n);
            assert!(sum_pgr / n < -0.24, "PGR's root truncates");
        }
    }
}

/// The rounding ltof: the magnitude is the nearest integer (ties to even) to the exact
/// `(2^NMAN + T(m)) 2^e / 2^NMAN` of the unit's own table, for every input that does not
/// overflow; the mean error of the final shift over the exponents below NMAN is below
/// 0.025 (measured 0.010 .. 0.021; PGR's truncation: -0.36 .. -0.42).
#[test]
fn nearest_ltof_rounds_the_final_shift() {
    for (nlog, nman) in [(10, 4), (10, 5), (17, 8)] {
        let log = Log::new(nlog, nman).unwrap();
        let (pgr, rn) = (
            PgConvLtoF::new(nlog, nman, 57, 1).unwrap(),
            PgConvLtoF::with_round(nlog, nman, 57, 1, N).unwrap(),
        );
        let nbit = 1u64 << (nlog - 2);
        let (mut sum_pgr, mut sum_rn, mut count) = (0.0, 0.0, 0.0);
        for p in 0..nbit {
            let x = nbit | p;
            let e = p >> nman;
            if e >= 48 {
                continue;
            }
            // The exact value of the unit's table entry: PGR's truncated result is its floor
            // (for e >= NMAN exact), so the table value is `pgr + fraction`.
            let seed = ((1u64 << nman) | {
                let depth = (1u64 << nman) as f64;
                let t = depth * (((p & ((1 << nman) - 1)) as f64 / depth).exp2() - 1.0) + 0.5;
                (t as u64) & ((1 << nman) - 1)
            }) << e;
            let exact = seed as f64 / (1u64 << nman) as f64;
            let got = rn.eval_ref(x) as f64;
            assert_eq!(got, exact.round_ties_even(), "{log} pattern {x:#x}");
            let trunc = pgr.eval_ref(x) as f64;
            assert_eq!(trunc, exact.floor(), "{log} pattern {x:#x}");
            if e < u64::from(nman) {
                sum_rn += got - exact;
                sum_pgr += trunc - exact;
                count += 1.0;
            }
        }
        eprintln!(
            "ltof {log}: mean error of the final shift over e < NMAN: PGR {:+.4}, RM 6 {:+.4}",
            sum_pgr / count,
            sum_rn / count
        );
        assert!((sum_rn / count).abs() < 0.025, "{}", sum_rn / count);
        assert!(sum_pgr / count < -0.2);
    }
}

/// `2^NMAN log2(2^(a/2^NMAN) + 2^(b/2^NMAN))` for fields a, b (exact, in ulps).
fn exact_sum(a: u64, b: u64, nman: u32) -> f64 {
    let s = (1u64 << nman) as f64;
    let (hi, lo) = (a.max(b) as f64, a.min(b) as f64);
    hi + s * (1.0 + ((lo - hi) / s).exp2()).log2()
}

/// The rounding full-table adder is the exact sum rounded to nearest, for every pair of
/// non-zero operands whose sum does not overflow the field.
#[test]
fn nearest_table_adder_is_the_rounded_sum() {
    for (nlog, nman) in FORMATS {
        let u = PgLogUnsignedAdd::with_round(nlog, nman, 1, N).unwrap();
        let nbit = 1u64 << (nlog - 2);
        for a in 0..nbit {
            for b in 0..nbit {
                let exact = exact_sum(a, b, nman);
                if exact >= (nbit - 1) as f64 {
                    continue;
                }
                let z = u.eval_ref(nbit | a, nbit | b);
                assert_eq!(
                    (z & (nbit - 1)) as f64,
                    exact.round(),
                    "log({nlog},{nman}) {a} + {b}"
                );
            }
        }
    }
}

/// The centred interpolating adder: its ROM is its definition's; every table entry is
/// within one ulp of the exact `2^NMAN F(d / 2^NMAN)`; over the whole table the mean error
/// is below 0.01 ulp (PGR's: -0.23 .. -0.32); with segments of 32 or more differences
/// each segment's mean (where F is at least 1/4 ulp) is below 0.05 ulp (measured: 0.043 at
/// the gravity widths (17, 8) NCUT 6).
#[test]
fn centred_itp_adder_is_within_an_ulp_and_unbiased() {
    for (nlog, nman, ncut) in [(10, 4, 2), (10, 5, 3), (10, 5, 5), (17, 8, 4), (17, 8, 6)] {
        let u = PgLogUnsignedAddItp::with_round(nlog, nman, 1, ncut, N).unwrap();
        let p = PgLogUnsignedAddItp::new(nlog, nman, 1, ncut).unwrap();
        for (a, row) in u.rom().iter().enumerate() {
            assert_eq!(*row, u.rom_row_from_definition(a as u64), "row {a}");
        }
        let s = (1u64 << nman) as f64;
        let exact = |d: usize| s * (1.0 + (-(d as f64) / s).exp2()).log2();
        let seg = 1usize << ncut;
        let (mut worst_seg, mut all, mut all_pgr, mut worst) = (0.0f64, 0.0, 0.0, 0.0f64);
        // The segments where F is at least 1/4 ulp: beyond, both tables are 0 or 1 and the
        // mean error is that of the value itself.
        let segments = u.table().len() / seg;
        for k in 0..segments {
            let (mut sum, mut sum_pgr) = (0.0, 0.0);
            for d in k * seg..(k + 1) * seg {
                let e = f64::from(u.table()[d]) - exact(d);
                worst = worst.max(e.abs());
                sum += e;
                sum_pgr += f64::from(p.table()[d]) - exact(d);
            }
            if exact(k * seg) >= 0.25 {
                worst_seg = worst_seg.max((sum / seg as f64).abs());
            }
            all += sum;
            all_pgr += sum_pgr;
        }
        let n = (segments * seg) as f64;
        eprintln!(
            "itp log({nlog},{nman}) ncut {ncut}: centred: worst {worst:.3} ulp, worst segment \
             mean {worst_seg:.4}, table mean {:+.5}; PGR's table mean {:+.5}",
            all / n,
            all_pgr / n
        );
        assert!(worst <= 1.0, "worst error {worst}");
        if ncut >= 5 {
            assert!(worst_seg < 0.05, "segment mean {worst_seg}");
        }
        assert!(all_pgr / n < -0.2, "PGR's table mean {}", all_pgr / n);
        assert!((all / n).abs() < 0.01, "table mean {}", all / n);
    }
}

/// The host's rounding conversion of `gravity_g5u`: truncating `2^NMAN log2(v 2^(2^-(NMAN
/// +1)))` is rounding `2^NMAN log2 v` to nearest, for values spread over the whole field.
#[test]
fn half_ulp_scale_makes_the_host_conversion_round() {
    let log = Log::new(17, 8).unwrap();
    let half = (2f64.powi(-9)).exp2();
    let mut v = 1.000_37f64;
    let mut n = 0;
    while v < 1e30 {
        let nearest = (256.0 * v.log2()).round() as u64;
        let got = log.from_f64(v * half).unwrap();
        assert_eq!(got & log.log_mask(), nearest, "v {v:e}");
        assert_eq!(got & log.nonzero_bit(), log.nonzero_bit());
        v *= 1.000_731;
        n += 1;
    }
    assert!(n > 90_000);
}
