//! Every primitive with a hardware definition, co-simulated with GHDL at a sweep of widths
//! against its reference code (`pgr::prim`), bit for bit: corner vectors (zeros, ones, the
//! extremes of each field, every power of two, every exponent of a log, the log adders'
//! table and NCUT segment boundaries) and random ones. `PGR_HDL_SWEEP=1` takes more random
//! vectors and more widths (counts in docs/hdl.md).

mod hdl_common;

use hdl_common::{have_ghdl, run_bench, scratch};
use pgr::format::{Fix, Log};
use pgr::hdl;
use pgr::pgdl::catalog::{AddSub, MulDiv, PrimOp};

fn fix(n: u32) -> Fix {
    Fix::new(n).unwrap()
}
fn log(n: u32, f: u32) -> Log {
    Log::new(n, f).unwrap()
}

fn sweep() -> bool {
    std::env::var("PGR_HDL_SWEEP").is_ok_and(|v| v == "1")
}

/// The log units' rounding options for the `k`-th configuration of a list: PGR's (0) always,
/// the progrape option RM 6 for the first (the configuration `gravity_g5u` uses) and, with
/// the sweep, for every one.
fn log_rounds(k: usize) -> &'static [u32] {
    if sweep() || k == 0 { &[0, 6] } else { &[0] }
}

fn random_count() -> usize {
    if sweep() { 20_000 } else { 300 }
}

/// Co-simulate each unit; returns the vectors compared.
fn cosim(tag: &str, ops: &[PrimOp]) -> u64 {
    if !have_ghdl(tag) {
        return 0;
    }
    let mut total = 0;
    for (k, op) in ops.iter().enumerate() {
        let u = hdl::unit_of(op).unwrap_or_else(|e| panic!("{op}: {e}"));
        let v = hdl::unit_vectors(op, random_count(), 0x1000 + k as u64).expect("vectors");
        let dir = scratch(&format!("unit_{tag}_{k}"));
        let vf = dir.join("vectors.txt");
        std::fs::write(&vf, hdl::unit_vector_file(&u, &v)).unwrap();
        let tb = hdl::unit_testbench(&u, v.len(), &vf.display().to_string());
        let (checks, _) = run_bench(&dir, &hdl::unit_files(&u), &tb, "tb_unit");
        assert_eq!(checks as usize, v.len(), "{op}: every vector compared");
        eprintln!("{op} (latency {}): {checks} vectors bit-exact", u.latency);
        total += checks;
    }
    eprintln!("{tag}: {} units, {total} vectors", ops.len());
    total
}

#[test]
fn fix_units() {
    let mut ops = Vec::new();
    let widths: &[u32] = if sweep() {
        &[1, 2, 7, 16, 31, 32, 33, 63, 64]
    } else {
        &[1, 7, 32, 64]
    };
    for &n in widths {
        for (op, st) in [(AddSub::Add, 0), (AddSub::Sub, 3)] {
            ops.push(PrimOp::FixAddSub {
                op,
                fix: fix(n),
                stages: st,
            });
        }
    }
    for (x, y, z, st) in [
        (8, 8, 16, 1),
        (17, 13, 20, 2),
        (32, 32, 64, 3),
        (5, 3, 12, 0),
        (64, 64, 64, 1),
    ] {
        ops.push(PrimOp::FixMult {
            unsigned: false,
            x: fix(x),
            y: fix(y),
            z: fix(z),
            stages: st,
        });
    }
    for (f, a, st) in [(57, 64, 4), (9, 12, 1), (33, 40, 2), (64, 64, 3)] {
        ops.push(PrimOp::FixAccum {
            input: fix(f),
            acc: fix(a),
            stages: st,
        });
    }
    assert!(cosim("fix", &ops) > 0 || !have_ghdl("fix"));
}

#[test]
fn log_field_units() {
    let mut ops = Vec::new();
    let widths: &[u32] = if sweep() {
        &[5, 8, 12, 17, 24, 33, 64]
    } else {
        &[6, 17, 33]
    };
    for &n in widths {
        for (op, st) in [(MulDiv::Mul, 1), (MulDiv::Div, 0), (MulDiv::Sdiv, 2)] {
            ops.push(PrimOp::LogMulDiv {
                op,
                log: log(n, 2.min(n - 3)),
                stages: st,
            });
        }
        for shift in [2, 1, -1, -2] {
            // Cheap (no table): both options at every width.
            for round in [0, 6] {
                ops.push(PrimOp::LogShift {
                    round,
                    shift,
                    log: log(n, 1.min(n - 3)),
                    stages: 0,
                });
            }
        }
    }
    for (n, m, e, st) in [
        (17, 8, -31, 1),
        (17, 8, 5, 2),
        (12, 4, -3, 0),
        (17, 8, -52, 1),
    ] {
        ops.push(PrimOp::LogExpAdd {
            n: e,
            log: log(n, m),
            stages: st,
        });
    }
    assert!(cosim("logfield", &ops) > 0 || !have_ghdl("logfield"));
}

#[test]
fn log_table_units() {
    let mut ops = Vec::new();
    let adds: &[(u32, u32)] = if sweep() {
        &[(17, 8), (12, 5), (20, 10), (10, 3), (24, 12)]
    } else {
        &[(17, 8), (12, 5)]
    };
    for (k, &(n, m)) in adds.iter().enumerate() {
        for &round in log_rounds(k) {
            ops.push(PrimOp::LogAdd {
                round,
                unsigned: true,
                log: log(n, m),
                interp_cut: None,
                stages: 4,
            });
        }
    }
    let itps: &[(u32, u32, u32)] = if sweep() {
        &[(17, 8, 6), (17, 8, 4), (20, 10, 5), (14, 6, 3), (17, 8, 8)]
    } else {
        &[(17, 8, 6), (14, 6, 3)]
    };
    for (k, &(n, m, c)) in itps.iter().enumerate() {
        for &round in log_rounds(k) {
            ops.push(PrimOp::LogAdd {
                round,
                unsigned: true,
                log: log(n, m),
                interp_cut: Some(c),
                stages: 9,
            });
        }
    }
    let ftols: &[(u32, u32, u32)] = if sweep() {
        &[
            (32, 17, 8),
            (16, 12, 5),
            (8, 8, 3),
            (24, 16, 8),
            (32, 24, 12),
            (2, 6, 2),
        ]
    } else {
        &[(32, 17, 8), (16, 12, 5), (8, 8, 3)]
    };
    for &(f, n, m) in ftols {
        ops.push(PrimOp::FixToLog {
            fix: fix(f),
            log: log(n, m),
            interp_cut: None,
            stages: 4,
        });
    }
    let ltofs: &[(u32, u32, u32)] = if sweep() {
        &[
            (17, 8, 57),
            (12, 5, 20),
            (17, 8, 64),
            (20, 10, 40),
            (8, 3, 2),
        ]
    } else {
        &[(17, 8, 57), (12, 5, 20), (17, 8, 64)]
    };
    for (k, &(n, m, f)) in ltofs.iter().enumerate() {
        for &round in log_rounds(k) {
            ops.push(PrimOp::LogToFix {
                round,
                log: log(n, m),
                fix: fix(f),
                interp_cut: None,
                stages: 5,
            });
        }
    }
    assert!(cosim("logtable", &ops) > 0 || !have_ghdl("logtable"));
}

#[test]
fn float_units() {
    use pgr::format::Float;
    use pgr::pgdl::catalog::{FloatBin, FloatUn};
    let mut ops = Vec::new();
    let formats: &[(u32, u32, u32)] = if sweep() {
        // (exp, man, rounding code)
        &[
            (8, 23, 6),
            (8, 23, 0),
            (8, 16, 6),
            (5, 10, 6),
            (5, 10, 0),
            (3, 4, 6),
            (11, 30, 6),
        ]
    } else {
        &[(8, 23, 6), (5, 10, 0)]
    };
    for &(e, m, rm) in formats {
        let float = Float::new(e, m).unwrap();
        for op in [
            FloatBin::Add,
            FloatBin::Sub,
            FloatBin::UnsignedAdd,
            FloatBin::Mult,
            FloatBin::Div,
        ] {
            ops.push(PrimOp::FloatBinary {
                op,
                float,
                round: rm,
                stages: 2,
            });
        }
        for op in [
            FloatUn::Sqrt,
            FloatUn::Square,
            FloatUn::Recipro,
            FloatUn::Negate,
        ] {
            ops.push(PrimOp::FloatUnary {
                op,
                float,
                round: rm,
                stages: 1,
            });
        }
        ops.push(PrimOp::FloatExpAdd {
            n: 3 - e as i32 * 2,
            float,
            stages: 1,
        });
        ops.push(PrimOp::FloatCompare {
            abs: false,
            float,
            stages: 0,
        });
        ops.push(PrimOp::FloatCompare {
            abs: true,
            float,
            stages: 1,
        });
        ops.push(PrimOp::FloatFixAccum {
            float,
            fix: fix(57),
            acc: fix(64),
            round: rm,
            stages: 4,
        });
        ops.push(PrimOp::FloatFixAccum {
            float,
            fix: fix(20),
            acc: fix(24),
            round: rm,
            stages: 1,
        });
    }
    assert!(cosim("float", &ops) > 0 || !have_ghdl("float"));
}

/// The SPH units besides the arithmetic: `pg_float_mask`, `pg_float_compz(_abs)` and the
/// float accumulator, in the formats of `float_units` and the SPH pipelines' float(8, 16).
#[test]
fn float_select_and_accum_units() {
    use pgr::format::Float;
    let mut ops = Vec::new();
    let formats: &[(u32, u32, u32)] = if sweep() {
        &[
            (8, 16, 6),
            (8, 23, 6),
            (8, 23, 0),
            (5, 10, 6),
            (5, 10, 0),
            (3, 4, 6),
            (11, 30, 6),
        ]
    } else {
        &[(8, 16, 6), (8, 23, 6), (5, 10, 0)]
    };
    for &(e, m, rm) in formats {
        let float = Float::new(e, m).unwrap();
        ops.push(PrimOp::FloatMask { float, stages: 1 });
        ops.push(PrimOp::FloatCompz {
            abs: false,
            float,
            stages: 0,
        });
        ops.push(PrimOp::FloatCompz {
            abs: true,
            float,
            stages: 1,
        });
        for stages in [1, 2] {
            ops.push(PrimOp::FloatAccum {
                unsigned: false,
                float,
                acc: float,
                round: rm,
                stages,
            });
        }
        // A sum wider than its terms (pg_float_accum_wide): up to 2 exponent and 8
        // mantissa bits more, within binary64's.
        let wide = Float::new(
            (float.exp_bits() + 2).min(11),
            (float.man_bits() + 8).min(52),
        )
        .unwrap();
        ops.push(PrimOp::FloatAccum {
            unsigned: false,
            float,
            acc: wide,
            round: rm,
            stages: 2,
        });
    }
    assert!(cosim("fselacc", &ops) > 0 || !have_ghdl("fselacc"));
}

/// The SPH kernel units (`pg_float_wtable`, `pg_float_dwtable`: `prim::float::kernel`'s
/// composition of float primitives) at several formats, on the corners, every exponent, and
/// inputs spread over the support `[0, 4)` and just around its piece boundaries 1 and 4.
#[test]
fn float_kernel_units() {
    use pgr::format::Float;
    use pgr::pgdl::catalog::Kernel;
    if !have_ghdl("kernel") {
        return;
    }
    let formats: &[(u32, u32)] = if sweep() {
        &[(8, 16), (8, 23), (5, 10), (3, 4), (2, 3), (11, 30), (8, 8)]
    } else {
        &[(8, 16), (5, 10)]
    };
    let mut total = 0;
    for (k, &(e, m)) in formats.iter().enumerate() {
        let float = Float::new(e, m).unwrap();
        for (kk, kernel) in [Kernel::W, Kernel::DW].into_iter().enumerate() {
            let op = PrimOp::FloatKernel {
                kernel,
                float,
                stages: 3,
            };
            let u = hdl::unit_of(&op).unwrap_or_else(|e| panic!("{op}: {e}"));
            let mut v = hdl::unit_vectors(&op, random_count(), 0x2000 + (k * 2 + kk) as u64)
                .expect("vectors");
            // Values of the support and around 1 and 4 (and their neighbouring patterns).
            let mut rng = hdl::Rng::new(0x77 + k as u64);
            let mut xs: Vec<f64> = (0..random_count())
                .map(|_| 4.0 * (rng.below(1 << 20) as f64) / f64::from(1 << 20))
                .collect();
            xs.extend([0.0, 1.0, 2.0, 3.999, 4.0, 0.25, 0.5]);
            for x in xs {
                let p =
                    float.value_to_pattern(float.round_value(x, pgr::format::Round::NearestEven));
                for q in [
                    p.wrapping_sub(1),
                    p,
                    p + 1,
                    p | (1u128 << (float.width() - 1)),
                ] {
                    let q = (q & float.mask()) as u64;
                    v.push((vec![q], hdl::eval_ref(&op, &[q]).unwrap()));
                }
            }
            let dir = scratch(&format!("unit_kernel_{k}_{kk}"));
            let vf = dir.join("vectors.txt");
            std::fs::write(&vf, hdl::unit_vector_file(&u, &v)).unwrap();
            let tb = hdl::unit_testbench(&u, v.len(), &vf.display().to_string());
            let (checks, _) = run_bench(&dir, &hdl::unit_files(&u), &tb, "tb_unit");
            assert_eq!(checks as usize, v.len(), "{op}: every vector compared");
            let nonzero = v.iter().filter(|(_, z)| *z != 0).count();
            assert!(
                nonzero > v.len() / 4,
                "{op}: only {nonzero} non-zero results"
            );
            eprintln!(
                "{op} (latency {}): {checks} vectors bit-exact ({nonzero} non-zero)",
                u.latency
            );
            total += checks;
        }
    }
    eprintln!("kernel: {} units, {total} vectors", formats.len() * 2);
}
