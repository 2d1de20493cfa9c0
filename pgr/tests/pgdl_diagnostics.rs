//! Every diagnostic of the front end: its message, line, column and caret line.

use pgr::pgdl::{Error, ErrorKind, parse_str};

/// A small valid pipeline the tests break one line at a time.
const BASE: &str = "\
#define NPOS 32
#define NLOG 17
#define NMAN 8
/NPIPE 2;
/MEM xj[3] <= x[] : fix(NPOS);
/MEM mj <= m[] : log(NLOG, NMAN);
/REG xi[3] <= x[] : fix(NPOS);
/REG s => a[] : fix(64);
pg_fix_addsub(SUB, xi, xj, xij, NPOS, 1);
pg_conv_ftol(xij, dx, NPOS, NLOG, NMAN, 2);
pg_log_muldiv(MUL, mj, dx[0], f, NLOG, 1);
pg_conv_ltof(f, ff, NLOG, NMAN, 57, 2);
pg_fix_accum(ff, s, 57, 64, 1);
";

fn with_line(n: usize, text: &str) -> String {
    let mut lines: Vec<&str> = BASE.lines().collect();
    lines[n - 1] = text;
    lines.join("\n") + "\n"
}

fn err(src: &str) -> Error {
    match parse_str("t.pgdl", src) {
        Ok(_) => panic!("expected an error for\n{src}"),
        Err(e) => e,
    }
}

/// Check location, caret and that the rendering carries the line and the message.
fn check(e: &Error, line: usize, column: usize, caret: &str) {
    assert_eq!((e.line, e.column), (line, column), "{}", e.render());
    assert_eq!(e.caret_line(), caret, "{}", e.render());
    let r = e.render();
    assert!(r.starts_with(&format!("error: {}\n", e.kind)), "{r}");
    assert!(r.contains(&format!("--> t.pgdl:{line}:{column}\n")), "{r}");
    assert!(r.contains(&format!("{line} | {}\n", e.source_line)), "{r}");
    assert!(r.ends_with(&format!(" | {caret}\n")), "{r}");
    assert!(
        e.to_string()
            .starts_with(&format!("t.pgdl:{line}:{column}: ")),
        "{e}"
    );
}

#[test]
fn the_base_is_valid() {
    let p = parse_str("t.pgdl", BASE).unwrap();
    assert_eq!(p.interface.npipe, 2);
    assert_eq!(p.name(), "t");
}

#[test]
fn unknown_primitive_with_suggestion() {
    let e = err(&with_line(9, "pg_fix_addsb(SUB, xi, xj, xij, NPOS, 1);"));
    assert_eq!(
        e.kind.to_string(),
        "unknown primitive `pg_fix_addsb`; did you mean `pg_fix_addsub`?"
    );
    check(&e, 9, 1, "^^^^^^^^^^^^");
    let e = err(&with_line(9, "frobnicate(SUB, xi, xj, xij, NPOS, 1);"));
    assert!(
        e.kind
            .to_string()
            .starts_with("unknown primitive `frobnicate`; expected one of the primitives"),
        "{e}"
    );
}

#[test]
fn wrong_argument_count() {
    let e = err(&with_line(10, "  pg_conv_ftol(xij, dx, NPOS, NLOG, 2);"));
    assert_eq!(
        e.kind.to_string(),
        "`pg_conv_ftol` takes 6 arguments, found 5; expected pg_conv_ftol(x, z, NFIX, NLOG, NMAN, NST)"
    );
    check(&e, 10, 3, "  ^^^^^^^^^^^^");
    let e = err(&with_line(13, "pg_fix_accum(ff, s, 57, 64, 1, 2, 3);"));
    assert!(
        e.kind
            .to_string()
            .contains("takes 5 to 6 arguments, found 7"),
        "{e}"
    );
}

#[test]
fn format_mismatch_between_producer_and_consumer() {
    // dx is log(17, 8); pg_fix_addsub wants fix(32)
    let e = err(&with_line(12, "pg_fix_addsub(ADD, xij, dx, ff, NPOS, 1);"));
    assert_eq!(
        e.kind.to_string(),
        "format mismatch: `dx[0]` is log(17, 8), but `pg_fix_addsub` (argument `y`) expects fix(32)"
    );
    check(&e, 12, 25, &format!("{}^^", " ".repeat(24)));
    // width mismatch: a 17-bit log read as 16 bits
    let e = err(&with_line(12, "pg_conv_ltof(f, ff, 16, NMAN, 57, 2);"));
    assert_eq!(
        e.kind.to_string(),
        "format mismatch: `f` is log(17, 8), but `pg_conv_ltof` (argument `x`) expects log(16, 8)"
    );
    check(&e, 12, 14, &format!("{}^", " ".repeat(13)));
    // the accumulator's width differs from the declared result
    let e = err(&with_line(13, "pg_fix_accum(ff, s, 57, 60, 1);"));
    assert_eq!(
        e.kind.to_string(),
        "format mismatch: `s` is fix(60), but the declaration of result `s` expects fix(64)"
    );
    check(&e, 13, 18, &format!("{}^", " ".repeat(17)));
}

#[test]
fn undefined_variable() {
    let e = err(&with_line(11, "pg_log_muldiv(MUL, mj, dz[0], f, NLOG, 1);"));
    assert_eq!(
        e.kind.to_string(),
        "undefined variable `dz`; expected a /MEM, /REG or /CONST declaration or the output of a primitive call (did you mean `dx`?)"
    );
    check(&e, 11, 24, &format!("{}^^^^^", " ".repeat(23)));
}

#[test]
fn twice_defined_variable() {
    let e = err(&with_line(
        10,
        "pg_conv_ftol(xij, mj, NPOS, NLOG, NMAN, 2);",
    ));
    assert_eq!(
        e.kind.to_string(),
        "`mj` is defined twice (first at line 6); expected each variable to be declared or written once"
    );
    check(&e, 10, 19, &format!("{}^^", " ".repeat(18)));
    let e = err(&with_line(7, "/REG xj[3] <= x[] : fix(NPOS);"));
    assert!(
        e.kind
            .to_string()
            .starts_with("`xj` is defined twice (first at line 5)"),
        "{e}"
    );
    check(&e, 7, 6, "     ^^");
}

#[test]
fn cycle() {
    // xij now depends on f, which depends on dx, which depends on xij
    let e = err(&with_line(9, "pg_fix_addsub(SUB, xi, ff, xij, NPOS, 1);"));
    match &*e.kind {
        ErrorKind::Cycle { path } => {
            assert_eq!(path.first(), path.last(), "{path:?}");
            for v in ["xij", "dx", "f", "ff"] {
                assert!(path.iter().any(|p| p == v), "{path:?}");
            }
        }
        other => panic!("{other:?}"),
    }
    assert!(e.kind.to_string().starts_with("cycle: "), "{e}");
    assert!(
        e.kind
            .to_string()
            .ends_with("; expected the calls to form an acyclic data flow"),
        "{e}"
    );
    assert!(e.line >= 9 && e.line <= 12, "{}", e.render());
    assert_eq!(e.column, 1);
}

#[test]
fn result_never_written() {
    let src = BASE.replace(
        "/REG s => a[] : fix(64);",
        "/REG s => a[] : fix(64);\n/REG q => b[] : fix(64);",
    );
    let e = err(&src);
    assert_eq!(
        e.kind.to_string(),
        "result `q` is never written; expected an accumulator (pg_fix_accum, pg_float_accum, pg_float_fixaccum) whose output is `q`"
    );
    check(&e, 9, 6, "     ^");
}

#[test]
fn bad_directives() {
    let e = err(&with_line(4, "/NPIP 2;"));
    assert_eq!(
        e.kind.to_string(),
        "unknown directive `/NPIP`; expected one of /NPIPE, /NVMP, /MEM, /REG, /SCALE, /CONST, /PARAM"
    );
    check(&e, 4, 1, "^^^^^");
    let e = err(&with_line(4, "/NPIPE 2"));
    assert_eq!(
        e.kind.to_string(),
        "expected `;` ending the /NPIPE directive, found `/MEM`"
    );
    check(&e, 5, 1, "^^^^");
    let e = err(&with_line(5, "/MEM xj[3] => x[] : fix(NPOS);"));
    assert!(
        e.kind
            .to_string()
            .starts_with("a /MEM variable is a j-particle input"),
        "{e}"
    );
    check(&e, 5, 12, &format!("{}^^", " ".repeat(11)));
    let e = err(&with_line(5, "/MEM xj[3] <= x[] : fix(0);"));
    assert_eq!(
        e.kind.to_string(),
        "invalid format: invalid format fix(0): the width must be 1 to 64 bits"
    );
    check(&e, 5, 21, &format!("{}^^^^^^", " ".repeat(20)));
    let e = err(&with_line(5, "/MEM xj[3] <= x[] : fixed(NPOS);"));
    assert_eq!(
        e.kind.to_string(),
        "expected a format: fix(N), ufix(N), log(N, F), float(E, M) or pfloat(E, M), found `fixed`"
    );
    let e = err(&with_line(4, "/NPIPE 0;"));
    assert_eq!(
        e.kind.to_string(),
        "expected the count of /NPIPE in 1..=1048576, found 0"
    );
    check(&e, 4, 8, "       ^");
    let e = err(&with_line(4, "#include <stdio.h>"));
    assert!(
        e.kind
            .to_string()
            .starts_with("unsupported preprocessor line `#include`"),
        "{e}"
    );
    let e = err(&with_line(4, "/NPIPE 2; /NPIPE 3;"));
    assert_eq!(
        e.kind.to_string(),
        "/NPIPE is given twice; expected one /NPIPE per file"
    );
    check(&e, 4, 18, &format!("{}^", " ".repeat(17)));
}

#[test]
fn bad_arguments_and_macros() {
    let e = err(&with_line(9, "pg_fix_addsub(MUL, xi, xj, xij, NPOS, 1);"));
    assert_eq!(
        e.kind.to_string(),
        "bad argument `OP` of `pg_fix_addsub`: expected one of ADD, SUB"
    );
    check(&e, 9, 15, &format!("{}^^^", " ".repeat(14)));
    let e = err(&with_line(9, "pg_fix_addsub(SUB, xi, xj, xij, NPOZ, 1);"));
    assert!(
        e.kind
            .to_string()
            .starts_with("bad argument `NBIT` of `pg_fix_addsub`: unknown name `NPOZ`"),
        "{e}"
    );
    check(&e, 9, 33, &format!("{}^^^^", " ".repeat(32)));
    let e = err(&with_line(1, "#define NPOS (NPOS + 1)"));
    assert_eq!(
        e.kind.to_string(),
        "macro `NPOS` expands into itself; expected a macro body that does not use its own name"
    );
    let e = err(&with_line(11, "pg_log_muldiv(MUL, mj, dx[3], f, NLOG, 1);"));
    assert_eq!(
        e.kind.to_string(),
        "bad argument `y` of `pg_log_muldiv`: index 3 is out of range for `dx`, which has 3 element(s)"
    );
    let e = err(&with_line(11, "pg_log_muldiv(MUL, mj, dx, f, NLOG, 1);"));
    assert_eq!(
        e.kind.to_string(),
        "length mismatch: `s` has 1 elements but this call works on 3"
    );
    let e = err(&with_line(13, "pg_conv_ltof(f, s, NLOG, NMAN, 57, 2);"));
    assert!(
        e.kind
            .to_string()
            .contains("result `s` must be written by an accumulator"),
        "{e}"
    );
    let e = err("pg_fix_addsub(SUB, a, b, c, 32, 1)\n");
    assert_eq!(
        e.kind.to_string(),
        "expected `;`, found the end of the file"
    );
    assert_eq!((e.line, e.column), (1, 35));
}

#[test]
fn unreadable_file() {
    let e = pgr::pgdl::parse_file("/nonexistent/dir/x.pgdl").unwrap_err();
    assert!(matches!(&*e.kind, ErrorKind::Io { .. }));
    assert!(
        e.render().contains("cannot read /nonexistent/dir/x.pgdl"),
        "{}",
        e.render()
    );
}

#[test]
fn hostile_inputs_are_refused_quickly() {
    // macros doubling at each level would expand to 2^40 tokens
    let mut src = String::from("#define A0 1\n");
    for i in 1..=40 {
        src += &format!("#define A{i} A{} A{}\n", i - 1, i - 1);
    }
    src += "/NPIPE A40;\n";
    let e = err(&src);
    assert!(
        e.kind.to_string().starts_with("macro expansion exceeds"),
        "{e}"
    );
    let e = err(&format!("/NPIPE {}1;\n", "(".repeat(50_000)));
    assert!(e.kind.to_string().contains("nested more than"), "{e}");
    let e = err(&format!("/PARAM p = {};\n", vec!["1"; 50_000].join("+")));
    assert!(e.kind.to_string().contains("nested more than"), "{e}");
    let e = err(&with_line(
        8,
        "/REG s => a[] : fix(64);\n/SCALE s : 1.0 / 0.0;",
    ));
    assert_eq!(
        e.kind.to_string(),
        "the scale of `s` evaluates to inf with the /PARAM defaults; expected a finite number"
    );
}

/// The seed paper's Fig. 2 as printed (its macro definitions are left out there; these
/// are PGR's grav1 demo values and stage counts). Line 12 of the figure writes its result
/// into `xi` where the text says `xij`: the checker catches it.
const SEED_FIG2: &str = "\
/NPIPE 16;
/NVMP 1;

/MEM xj[3] <= x[] : fix(NPOS);
/MEM mj <= m[] : log(NLOG, NMN);
/REG xi[3] <= x[] : fix(NPOS);
/REG ieps2 <= eps2 : log(NLOG, NMN);
/REG sx[3] => a[] : fix(NACC);

/SCALE sx[3] : fscale;

pg_fix_addsub(SUB, xi, xj, xi, NPOS, D_FSU);
pg_conv_ftol(xij, dx, NPOS, NLOG, NMN, D_FTL);
pg_log_shift(1, dx, x2, NLOG);

pg_log_unsigned_add_itp(x2[0], x2[1], x2y2, NLOG, NMN, D_LAD, NCUT);
pg_log_unsigned_add_itp(x2[2], ieps2, z2e2, NLOG, NMN, D_LAD, NCUT);
pg_log_unsigned_add_itp(x2y2, z2e2, r2, NLOG, NMN, D_LAD, NCUT);

pg_log_shift(-1, r2, r1, NLOG);
pg_log_muldiv(MUL, r2, r1, r3, NLOG, D_LMU);
pg_log_muldiv(SDIV, mj, r3, mf, NLOG, D_LMU);
pg_log_muldiv(MUL, mf, dx, fx, NLOG, D_LMU);
pg_log_expadd(fx, fxs, NEXAD, NLOG, NMN, D_LMU);

pg_conv_ltof(fxs, ffx, NLOG, NMN, NFOR, D_LTF);
pg_fix_accum(ffx, sx, NFOR, NACC, D_FAC);
";

#[test]
fn the_seed_figure_2() {
    let macros: &[(&str, &str)] = &[
        ("NPOS", "32"),
        ("NLOG", "17"),
        ("NMN", "8"),
        ("NCUT", "6"),
        ("NFOR", "57"),
        ("NACC", "64"),
        ("NEXAD", "-31"),
        ("D_FSU", "3"),
        ("D_FTL", "4"),
        ("D_LAD", "9"),
        ("D_LMU", "2"),
        ("D_LTF", "5"),
        ("D_FAC", "4"),
        ("fscale", "1.0"),
    ];
    let e = pgr::pgdl::parse_str_with("fig2.pgdl", SEED_FIG2, macros).unwrap_err();
    assert_eq!(
        e.kind.to_string(),
        "`xi` is defined twice (first at line 6); expected each variable to be declared or written once"
    );
    assert_eq!((e.line, e.column), (12, 28));
    let fixed = SEED_FIG2.replace(
        "pg_fix_addsub(SUB, xi, xj, xi,",
        "pg_fix_addsub(SUB, xi, xj, xij,",
    );
    let p = pgr::pgdl::parse_str_with("fig2.pgdl", &fixed, macros).unwrap();
    // the demo's stage counts reproduce its pg_rundelay(41) (grav1 differs only by
    // pg_log_expadd taking 1 clock where D_LMU is 2 here: 42)
    assert_eq!(p.timing().latency, 42);
    assert_eq!(p.op_count().total, 36);
}
