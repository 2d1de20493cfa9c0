//! Our shipped gravity pipelines against PGR's own generated C emulators, bit for bit.
//!
//! The vectors in `tests/data/pgr_ref/` were produced outside this repository by feeding
//! particle sets through PGR's emulators exactly as their host code does (see
//! `docs/pgr-reference.md` and the header of each file for the source repository, file and
//! commit):
//! - `grav1_g5.csv`: the PROGRAPE-4 gravity demo (thamada/PROGRAPE-LinuxDriver,
//!   `progrape/demo/grav1`), against `gravity_g5`;
//! - `fpl05_lns17.csv`: the PGR paper's emulator (thamada/fpl.05,
//!   `Final/mat/PairWiseErr/pglib.c`), against `gravity_lns17`.
//!
//! Every set of particles is both the i- and the j-set. For each set the test checks the
//! position words of our host conversion, the 64-bit accumulator words of both evaluators
//! (reference and fast, several thread and block shapes) and the accelerations in host
//! units (`f64` bit patterns), all against the recorded values.

mod emu_common;

use std::collections::BTreeMap;

use emu_common::*;
use pgr::emu::{DeviceWords, EmuError, Emulator, Evaluator, HostArrays};
use pgr::ir::Role;

/// One particle row of a reference file.
struct Row {
    case: usize,
    /// What the set tests (`cloud`, `close`, `limit`, ...).
    kind: String,
    n: usize,
    /// `/PARAM` values of the set (empty: the pipeline's defaults).
    params: Vec<(String, f64)>,
    eps2: f64,
    x: [f64; 3],
    m: f64,
    pos_words: [u64; 3],
    acc_words: [u64; 3],
    accel: [f64; 3],
}

fn data_path(file: &str) -> String {
    format!("{}/tests/data/pgr_ref/{file}", env!("CARGO_MANIFEST_DIR"))
}

fn parse_f64(s: &str, what: &str, line: usize) -> f64 {
    match s.trim().parse::<f64>() {
        Ok(v) => v,
        Err(e) => panic!("line {line}: column `{what}`: `{s}` is not a number ({e})"),
    }
}

fn parse_hex(s: &str, what: &str, line: usize) -> u64 {
    let t = s.trim();
    let h = t.strip_prefix("0x").unwrap_or(t);
    match u64::from_str_radix(h, 16) {
        Ok(v) => v,
        Err(e) => panic!("line {line}: column `{what}`: `{s}` is not a hex word ({e})"),
    }
}

/// Read a reference file: `#` comment lines, a header line, then one row per particle.
/// `param_cols` names the columns that hold `/PARAM` values.
fn read_rows(file: &str, param_cols: &[&str]) -> Vec<Row> {
    let path = data_path(file);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) => panic!("cannot read {path}: {e}"),
    };
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.starts_with('#') && !l.trim().is_empty());
    let header: Vec<&str> = match lines.next() {
        Some((_, h)) => h.split(',').collect(),
        None => panic!("{path}: no header line"),
    };
    let col = |name: &str| -> usize {
        match header.iter().position(|h| *h == name) {
            Some(c) => c,
            None => panic!("{path}: no column `{name}` in {header:?}"),
        }
    };
    let mut rows = Vec::new();
    for (ln, l) in lines {
        let line = ln + 1;
        let f: Vec<&str> = l.split(',').collect();
        assert_eq!(f.len(), header.len(), "{path} line {line}: field count");
        let num = |name: &str| parse_f64(f[col(name)], name, line);
        let hex = |name: &str| parse_hex(f[col(name)], name, line);
        rows.push(Row {
            case: num("case") as usize,
            kind: f[col("kind")].trim().to_string(),
            n: num("n") as usize,
            params: param_cols.iter().map(|p| (p.to_string(), num(p))).collect(),
            eps2: num("eps2"),
            x: [num("x"), num("y"), num("z")],
            m: num("m"),
            pos_words: [hex("xw"), hex("yw"), hex("zw")],
            acc_words: [hex("sx"), hex("sy"), hex("sz")],
            accel: [num("ax"), num("ay"), num("az")],
        });
    }
    rows
}

/// The index, within a particle's words of `role`, of element 0 of variable `name`.
fn word_offset(emu: &Emulator, role: Role, name: &str) -> usize {
    let mut k = 0;
    for v in emu.pipeline().interface.vars_of(role) {
        if v.name == name {
            return k;
        }
        k += v.len as usize;
    }
    panic!(
        "pipeline {} has no {role:?} variable `{name}`",
        emu.pipeline().name()
    );
}

/// Counts of what one file's comparison covered.
#[derive(Debug, Default)]
struct Tally {
    sets: usize,
    /// Sets whose positions both host conversions map to the same words, checked from
    /// host values to host values as well.
    host_sets: usize,
    /// Sets with positions PGR's host code converts differently (see the grav1 test).
    shifted_sets: usize,
    /// Sets with a separation of half the range, which our host library refuses.
    guarded_sets: usize,
    /// Sets with a term out of range inside the pipeline (a non-empty range report),
    /// which our host library refuses.
    range_sets: usize,
    pairs: usize,
    words: usize,
    nonzero: usize,
}

/// Compare pipeline `name` with the reference file. `pos_var` names the position i- and
/// j-variables and `acc_var` the force result of the pipeline; `pgr_position(ours, x)` is
/// the position word PGR's host code makes of host coordinate `x` whose word is `ours` in
/// our conversion.
fn check_file(
    name: &str,
    file: &str,
    param_cols: &[&str],
    pos_var: (&str, &str),
    acc_var: &str,
    pgr_position: impl Fn(u64, f64) -> u64,
) -> Tally {
    let rows = read_rows(file, param_cols);
    assert!(!rows.is_empty(), "{file}: no rows");
    let p = pipeline(name, &[]);
    let emu = emulator(&p);
    let ipos = word_offset(&emu, Role::I, pos_var.0);
    let jpos = word_offset(&emu, Role::J, pos_var.1);
    let acc_off = word_offset(&emu, Role::Result, acc_var);
    let mut cases: BTreeMap<usize, Vec<&Row>> = BTreeMap::new();
    for r in &rows {
        cases.entry(r.case).or_default().push(r);
    }
    let mut t = Tally::default();
    for (case, set) in &cases {
        let n = set[0].n;
        assert_eq!(
            set.len(),
            n,
            "{file} set {case}: {} rows for n = {n}",
            set.len()
        );
        let params = match emu.params(&set[0].params) {
            Ok(p) => p,
            Err(e) => panic!("{file} set {case}: {e}"),
        };
        let host = HostArrays::new(n)
            .with("x", set.iter().flat_map(|r| r.x).collect())
            .with("m", set.iter().map(|r| r.m).collect())
            .with("eps2", vec![set[0].eps2]);
        let mut iw = emu.encode(Role::I, &host, &params).unwrap();
        let mut jw = emu.encode(Role::J, &host, &params).unwrap();
        // Our host conversion of the positions against PGR's, then PGR's position words
        // into both word sets, so that the pipelines see the same inputs even where the
        // host conversions differ (see `pgr_position`).
        let mut same_positions = true;
        for (pi, r) in set.iter().enumerate() {
            for d in 0..3 {
                let ours = iw.words[pi * iw.per_particle + ipos + d] as u64;
                assert_eq!(
                    jw.words[pi * jw.per_particle + jpos + d] as u64,
                    ours,
                    "{file} set {case}: i and j position words differ"
                );
                let expected = pgr_position(ours, r.x[d]);
                assert_eq!(
                    expected, r.pos_words[d],
                    "{file} set {case} particle {pi}: position {d}, x = {}: our word \
                     {ours:#010x} should become PGR's {:#010x} under its conversion, which \
                     gives {expected:#010x}",
                    r.x[d], r.pos_words[d]
                );
                same_positions &= ours == r.pos_words[d];
                iw.words[pi * iw.per_particle + ipos + d] = r.pos_words[d].into();
                jw.words[pi * jw.per_particle + jpos + d] = r.pos_words[d].into();
            }
        }
        let check_words = |w: &DeviceWords, ev: &str| {
            for (pi, r) in set.iter().enumerate() {
                for d in 0..3 {
                    let ours = w.words[pi * w.per_particle + acc_off + d] as u64;
                    assert_eq!(
                        ours, r.acc_words[d],
                        "{name} vs {file}, set {case}, i-particle {pi}, element {d} ({ev}): \
                         ours {ours:#018x}, PGR {:#018x}",
                        r.acc_words[d]
                    );
                }
            }
        };
        let check_host = |a: &[f64], path: &str| {
            for (pi, r) in set.iter().enumerate() {
                for d in 0..3 {
                    let ours = a[3 * pi + d];
                    assert_eq!(
                        ours.to_bits(),
                        r.accel[d].to_bits(),
                        "{file} set {case} i-particle {pi} a[{d}] ({path}): ours {ours:e}, \
                         PGR {:e}",
                        r.accel[d]
                    );
                }
            }
        };
        // The board's words (PGR's emulator wraps and saturates as the board does), with
        // the range report beside them: both evaluators must agree on both.
        let (reference, report) = emu
            .run_words_checked(&iw, &jw, Evaluator::Reference)
            .unwrap();
        check_words(&reference, "reference evaluator");
        for (threads, block) in [(1, 0), (2, 3), (3, 1)] {
            let (fast, fast_report) = emu
                .run_words_checked(&iw, &jw, Evaluator::Fast { threads, block })
                .unwrap();
            check_words(
                &fast,
                &format!("fast evaluator, {threads} threads, block {block}"),
            );
            assert_eq!(
                fast_report, report,
                "{file} set {case}: range reports of the fast ({threads} threads, block \
                 {block}) and reference evaluators differ"
            );
        }
        let decoded = emu.decode(&reference, &params).unwrap();
        check_host(&decoded.values["a"], "decoded");
        if set[0].kind == "limit" {
            // A separation of exactly half the range: the board (and PGR's emulator, and
            // our evaluators above) wraps it to -2^31; our host library refuses the run.
            match emu.run(&host, &host, &params, Evaluator::Reference) {
                Err(EmuError::WrappedDifference { value, .. }) => {
                    assert_eq!(value, 1 << 31, "{file} set {case}")
                }
                other => panic!("{file} set {case}: expected a wrapped difference, got {other:?}"),
            }
            t.guarded_sets += 1;
        } else if same_positions && !report.is_empty() {
            // A term went out of range inside the pipeline (PGR's emulator and the board
            // return its wrapped or saturated sum without a word): our host library
            // refuses the run, naming the first event.
            let first = report.events[0];
            eprintln!(
                "{file} set {case} ({}): refused, {} i-particles with a range event, first {first:?} at `{}`",
                set[0].kind,
                report.events.len(),
                emu.pipeline().nodes[first.node].name()
            );
            match emu.run(&host, &host, &params, Evaluator::Reference) {
                Err(EmuError::Range {
                    i_particle,
                    j_particle,
                    kind,
                    affected,
                    ..
                }) => {
                    assert_eq!(
                        (i_particle, j_particle, kind, affected),
                        (first.i, first.j, first.kind, report.events.len()),
                        "{file} set {case}: the refusal should name the report's first event"
                    );
                }
                other => panic!("{file} set {case}: expected a range error, got {other:?}"),
            }
            t.range_sets += 1;
        } else if same_positions {
            // Host units through the whole path (conversion, guard, run, decode).
            let out = match emu.run(
                &host,
                &host,
                &params,
                Evaluator::Fast {
                    threads: 2,
                    block: 0,
                },
            ) {
                Ok(o) => o,
                Err(e) => panic!("{file} set {case}: {e}"),
            };
            check_host(&out.host.values["a"], "host to host");
            t.host_sets += 1;
        } else {
            t.shifted_sets += 1;
        }
        t.sets += 1;
        t.pairs += n * n;
        t.words += 3 * n;
        t.nonzero += set
            .iter()
            .flat_map(|r| r.acc_words)
            .filter(|&w| w != 0)
            .count();
    }
    eprintln!("{name} vs {file}: {t:?}, all equal");
    t
}

#[test]
fn gravity_g5_equals_pgr_grav1_demo_emulator() {
    // The demo's host code converts a position as `(int)(v + 0.5)`, which truncates
    // towards zero: for v = k exactly (our word) and k < 0 it gives k + 1. The sets with
    // negative coordinates run on PGR's words; the others also from host to host.
    let t = check_file(
        "gravity_g5",
        "grav1_g5.csv",
        &["xsize", "mmin"],
        ("xi", "xj"),
        "sx",
        |ours, x| {
            if x < 0.0 {
                (ours + 1) & 0xffff_ffff
            } else {
                ours
            }
        },
    );
    assert!(
        t.host_sets + t.range_sets >= 15 && t.host_sets >= 10 && t.shifted_sets == 2,
        "{t:?}"
    );
    // Not vacuous: hundreds of pairs, nearly every accumulator word non-zero.
    assert!(t.pairs >= 1000, "{t:?}");
    assert!(t.nonzero * 10 >= t.words * 9, "{t:?}");
}

#[test]
fn gravity_lns17_equals_pgr_fpl05_emulator() {
    let p = pipeline("gravity_lns17", &[]);
    let params = emulator(&p).params(&[]).unwrap();
    // The range and mass scale built into PGR's emulator are the pipeline's defaults.
    assert_eq!(
        (params["xmin"], params["xmax"], params["mmin"]),
        (-3.0, 3.0, 1.0)
    );
    // Both conversions round to nearest here (the harness refused exact ties).
    let t = check_file(
        "gravity_lns17",
        "fpl05_lns17.csv",
        &[],
        ("xi", "xj"),
        "sx",
        |ours, _| ours,
    );
    assert!(
        t.host_sets + t.range_sets + 1 == t.sets && t.host_sets >= 10 && t.guarded_sets == 1,
        "{t:?}"
    );
    assert!(t.pairs >= 1000, "{t:?}");
    assert!(t.nonzero * 10 >= t.words * 9, "{t:?}");
}
