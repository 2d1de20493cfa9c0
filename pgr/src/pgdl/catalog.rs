//! The catalogue of PGDL primitives: each name's argument list, and how a call resolves
//! into a [`PrimOp`] whose output format follows from its parameters and inputs.
//!
//! Sources for the names and argument orders:
//! * the seed's Fig. 2 and PGR's own listings (`thamada/fpl.05` `Final/fpl05.tex`: the table
//!   of 29 PgModules and two gravity listings; `thamada/PROGRAPE-LinuxDriver`
//!   `progrape/demo/grav1/pgr/ISE_PROJECT/list.Gravsample`);
//! * the predecessor PGPG (`thamada/pgpg` `src/pgpg1.0/list/list.g5.man8cut6.np1x1_22`,
//!   `list.sph`) and its C generators for the conversions (argument order of
//!   `pg_conv_fixtofloat` and `pg_conv_floattofix`);
//! * PGR's manual page of `pg_float_fixaccum` (x, z, NFLO, NMAN, NFIX, NACC, NST, RM; the
//!   rounding mode may be left out and then truncates) and `pg_float_compz_abs`.
//!
//! Every call's last integer argument is its number of pipeline stages (its latency in
//! clocks), except `pg_log_shift`, which is wiring and has none. Float formats are given to
//! primitives as PGR does, by total width `NFLO` and mantissa `NMAN` (exponent
//! `NFLO - 2 - NMAN`); declarations write `float(exp, man)` as [`Float`]'s `Display` does.
//!
//! Primitives marked *progrape* below are not in PGR's table; they are documented here:
//! `pg_fix_mult` (PGR names it, its argument list is ours), `pg_conv_floattolog`,
//! `pg_conv_logtofloat`, `pg_float_mask` and the kernel units `pg_float_wtable` /
//! `pg_float_dwtable` (PGPG had LNS kernel tables `pg_wtable` / `pg_dwtable`).

use std::fmt;

use crate::format::{Fix, Float, Format, Log};

/// What one argument of a primitive is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ArgKind {
    /// An operation selector, one of the listed names (`ADD`, `SUB`, ...).
    Selector(&'static [&'static str]),
    /// An input variable (scalar, vector or element).
    Input,
    /// The output variable.
    Output,
    /// A compile-time integer (a width, a shift, a stage count, a rounding mode).
    Int,
}

/// One argument of a signature.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ArgSpec {
    /// Its name in PGR's documentation (`NPOS`, `NST`, ...).
    pub name: &'static str,
    /// Its kind.
    pub kind: ArgKind,
    /// Whether it may be left out (only trailing arguments are optional).
    pub optional: bool,
}

/// The argument list of one primitive.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Signature {
    /// The PGDL name.
    pub name: &'static str,
    /// Its arguments in order.
    pub args: &'static [ArgSpec],
    /// What it computes, one line.
    pub doc: &'static str,
}

impl Signature {
    /// The range of argument counts accepted.
    pub fn arity(&self) -> (usize, usize) {
        let req = self.args.iter().filter(|a| !a.optional).count();
        (req, self.args.len())
    }

    /// The argument names joined as in a call, optional ones in brackets.
    pub fn arg_list(&self) -> String {
        self.args
            .iter()
            .map(|a| {
                if a.optional {
                    format!("[{}]", a.name)
                } else {
                    a.name.to_string()
                }
            })
            .collect::<Vec<_>>()
            .join(", ")
    }
}

const fn sel(name: &'static str, opts: &'static [&'static str]) -> ArgSpec {
    ArgSpec {
        name,
        kind: ArgKind::Selector(opts),
        optional: false,
    }
}
const fn inp(name: &'static str) -> ArgSpec {
    ArgSpec {
        name,
        kind: ArgKind::Input,
        optional: false,
    }
}
const fn out(name: &'static str) -> ArgSpec {
    ArgSpec {
        name,
        kind: ArgKind::Output,
        optional: false,
    }
}
const fn int(name: &'static str) -> ArgSpec {
    ArgSpec {
        name,
        kind: ArgKind::Int,
        optional: false,
    }
}
const fn opt(name: &'static str) -> ArgSpec {
    ArgSpec {
        name,
        kind: ArgKind::Int,
        optional: true,
    }
}

const FLOAT_BIN: &[ArgSpec] = &[
    inp("x"),
    inp("y"),
    out("z"),
    int("NFLO"),
    int("NMAN"),
    int("NST"),
    opt("RM"),
];
const FLOAT_UN: &[ArgSpec] = &[
    inp("x"),
    out("z"),
    int("NFLO"),
    int("NMAN"),
    int("NST"),
    opt("RM"),
];
const FLOAT_CMP: &[ArgSpec] = &[
    inp("x"),
    inp("y"),
    out("flag"),
    int("NFLO"),
    int("NMAN"),
    int("NST"),
];
const FLOAT_CMPZ: &[ArgSpec] = &[inp("x"), out("flag"), int("NFLO"), int("NMAN"), int("NST")];
const FLOAT_TAB: &[ArgSpec] = &[inp("q2"), out("z"), int("NFLO"), int("NMAN"), int("NST")];
const FIX_MULT: &[ArgSpec] = &[
    inp("x"),
    inp("y"),
    out("z"),
    int("NBITX"),
    int("NBITY"),
    int("NBITZ"),
    int("NST"),
];
const FIX_ACCUM: &[ArgSpec] = &[
    inp("f"),
    out("s"),
    int("NFOR"),
    int("NACC"),
    int("NST"),
    opt("START"),
];
const LOG_ADD: &[ArgSpec] = &[
    inp("x"),
    inp("y"),
    out("z"),
    int("NLOG"),
    int("NMAN"),
    int("NST"),
    opt("RM"),
];
const LOG_ADD_ITP: &[ArgSpec] = &[
    inp("x"),
    inp("y"),
    out("z"),
    int("NLOG"),
    int("NMAN"),
    int("NST"),
    int("NCUT"),
    opt("RM"),
];

/// Every primitive the front end knows.
pub const SIGNATURES: &[Signature] = &[
    Signature {
        name: "pg_fix_addsub",
        args: &[
            sel("OP", &["ADD", "SUB"]),
            inp("x"),
            inp("y"),
            out("z"),
            int("NBIT"),
            int("NST"),
        ],
        doc: "z = x + y or x - y in fix(NBIT), wrapping",
    },
    Signature {
        name: "pg_fix_mult",
        args: FIX_MULT,
        doc: "z = x * y, two's complement, the product wrapped to fix(NBITZ) (progrape argument list)",
    },
    Signature {
        name: "pg_fix_unsigned_mult",
        args: FIX_MULT,
        doc: "z = x * y of unsigned integers, wrapped to NBITZ bits (progrape argument list)",
    },
    Signature {
        name: "pg_fix_accum",
        args: FIX_ACCUM,
        doc: "s += f: f sign-magnitude fix(NFOR), s two's complement fix(NACC); START (PGR's start delay) is accepted and ignored",
    },
    Signature {
        name: "pg_fix_smaccum",
        args: FIX_ACCUM,
        doc: "the same as pg_fix_accum (PGR's later name for the sign-magnitude accumulator)",
    },
    Signature {
        name: "pg_log_muldiv",
        args: &[
            sel("OP", &["MUL", "DIV", "SDIV"]),
            inp("x"),
            inp("y"),
            out("z"),
            int("NLOG"),
            int("NST"),
        ],
        doc: "z = x * y or x / y by adding or subtracting logarithms; SDIV gives zero where the log would go below zero",
    },
    Signature {
        name: "pg_log_shift",
        args: &[
            int("N"),
            inp("x"),
            out("z"),
            int("NLOG"),
            opt("NST"),
            opt("RM"),
        ],
        doc: "z = |x|^(2^N), N in {2, 1, -1, -2}: the log shifted; the result has no sign; RM 6 (progrape) rounds roots to nearest",
    },
    Signature {
        name: "pg_log_unsigned_add",
        args: LOG_ADD,
        doc: "z = x + y of magnitudes, table log add; RM 6 (progrape): the table of F(d), the sum rounded to nearest",
    },
    Signature {
        name: "pg_log_unsigned_add_itp",
        args: LOG_ADD_ITP,
        doc: "z = x + y of magnitudes, table with first-order interpolation of the low NCUT bits; RM 6 (progrape): centred ROM, rounding shifts",
    },
    Signature {
        name: "pg_log_add",
        args: LOG_ADD,
        doc: "z = x + y with signs",
    },
    Signature {
        name: "pg_log_expadd",
        args: &[
            inp("x"),
            out("z"),
            int("N"),
            int("NLOG"),
            int("NMAN"),
            int("NST"),
        ],
        doc: "z = x * 2^N (N added to the log's integer part; underflow flushes to zero)",
    },
    Signature {
        name: "pg_conv_ftol",
        args: &[
            inp("x"),
            out("z"),
            int("NFIX"),
            int("NLOG"),
            int("NMAN"),
            int("NST"),
        ],
        doc: "fix(NFIX) to log(NLOG, NMAN)",
    },
    Signature {
        name: "pg_conv_ftol_itp",
        args: &[
            inp("x"),
            out("z"),
            int("NFIX"),
            int("NLOG"),
            int("NMAN"),
            int("NST"),
            int("NCUT"),
        ],
        doc: "fix to log with an interpolated table (PGPG)",
    },
    Signature {
        name: "pg_conv_ltof",
        args: &[
            inp("x"),
            out("z"),
            int("NLOG"),
            int("NMAN"),
            int("NFIX"),
            int("NST"),
            opt("RM"),
        ],
        doc: "log(NLOG, NMAN) to sign-magnitude fix(NFIX); RM 6 (progrape) rounds to nearest",
    },
    Signature {
        name: "pg_conv_ltof_itp",
        args: &[
            inp("x"),
            out("z"),
            int("NLOG"),
            int("NMAN"),
            int("NFIX"),
            int("NST"),
            int("NCUT"),
        ],
        doc: "log to fix with an interpolated table (PGPG)",
    },
    Signature {
        name: "pg_conv_fixtofloat",
        args: &[
            inp("x"),
            out("z"),
            int("NFIX"),
            int("NFLO"),
            int("NMAN"),
            int("NST"),
            opt("RM"),
        ],
        doc: "two's complement fix(NFIX) to float",
    },
    Signature {
        name: "pg_conv_floattofix",
        args: &[
            inp("x"),
            out("z"),
            int("NFLO"),
            int("NMAN"),
            int("NFIX"),
            int("NST"),
            opt("RM"),
        ],
        doc: "float to two's complement fix(NFIX) (truncating unless RM is given)",
    },
    Signature {
        name: "pg_conv_floattolog",
        args: &[
            inp("x"),
            out("z"),
            int("NFLO"),
            int("NMAN"),
            int("NLOG"),
            int("NLMAN"),
            int("NST"),
        ],
        doc: "float to log(NLOG, NLMAN) (progrape)",
    },
    Signature {
        name: "pg_conv_logtofloat",
        args: &[
            inp("x"),
            out("z"),
            int("NLOG"),
            int("NLMAN"),
            int("NFLO"),
            int("NMAN"),
            int("NST"),
            opt("RM"),
        ],
        doc: "log(NLOG, NLMAN) to float (progrape)",
    },
    Signature {
        name: "pg_float_add",
        args: FLOAT_BIN,
        doc: "z = x + y",
    },
    Signature {
        name: "pg_float_sub",
        args: FLOAT_BIN,
        doc: "z = x - y",
    },
    Signature {
        name: "pg_float_unsigned_add",
        args: FLOAT_BIN,
        doc: "z = x + y for x, y >= 0",
    },
    Signature {
        name: "pg_float_unsigned_sub",
        args: FLOAT_BIN,
        doc: "z = x - y for x >= y >= 0",
    },
    Signature {
        name: "pg_float_mult",
        args: FLOAT_BIN,
        doc: "z = x * y",
    },
    Signature {
        name: "pg_float_div",
        args: FLOAT_BIN,
        doc: "z = x / y",
    },
    Signature {
        name: "pg_float_sqrt",
        args: FLOAT_UN,
        doc: "z = sqrt(x)",
    },
    Signature {
        name: "pg_float_square",
        args: FLOAT_UN,
        doc: "z = x^2",
    },
    Signature {
        name: "pg_float_recipro",
        args: FLOAT_UN,
        doc: "z = 1 / x",
    },
    Signature {
        name: "pg_float_negate",
        args: &[inp("x"), out("z"), int("NFLO"), int("NMAN"), int("NST")],
        doc: "z = -x",
    },
    Signature {
        name: "pg_float_expadd",
        args: &[
            inp("x"),
            out("z"),
            int("N"),
            int("NFLO"),
            int("NMAN"),
            int("NST"),
        ],
        doc: "z = x * 2^N",
    },
    Signature {
        name: "pg_float_compare",
        args: FLOAT_CMP,
        doc: "flag = (x > y), a 1-bit flag",
    },
    Signature {
        name: "pg_float_compare_abs",
        args: FLOAT_CMP,
        doc: "flag = (|x| > |y|)",
    },
    Signature {
        name: "pg_float_compz",
        args: FLOAT_CMPZ,
        doc: "flag = (x > 0) (progrape argument list: one input)",
    },
    Signature {
        name: "pg_float_compz_abs",
        args: FLOAT_CMPZ,
        doc: "flag = (|x| > 0) (progrape argument list: one input)",
    },
    Signature {
        name: "pg_float_mask",
        args: &[
            inp("x"),
            inp("flag"),
            out("z"),
            int("NFLO"),
            int("NMAN"),
            int("NST"),
        ],
        doc: "z = flag ? x : 0, the non-zero flag ANDed with the flag (progrape)",
    },
    Signature {
        name: "pg_float_accum",
        args: FLOAT_UN,
        doc: "z += x in float",
    },
    Signature {
        name: "pg_float_unsigned_accum",
        args: FLOAT_UN,
        doc: "z += x in float, x >= 0",
    },
    Signature {
        name: "pg_float_accum_wide",
        args: &[
            inp("x"),
            out("z"),
            int("NFLO"),
            int("NMAN"),
            int("NACC"),
            int("NACCMAN"),
            int("NST"),
            opt("RM"),
        ],
        doc: "z += x in float, the sum z in float(NACC - NACCMAN - 2, NACCMAN), at least as wide as x's (progrape)",
    },
    Signature {
        name: "pg_float_fixaccum",
        args: &[
            inp("x"),
            out("z"),
            int("NFLO"),
            int("NMAN"),
            int("NFIX"),
            int("NACC"),
            int("NST"),
            opt("RM"),
        ],
        doc: "z += x: x converted to sign-magnitude fix(NFIX) (truncating unless RM), accumulated in fix(NACC)",
    },
    Signature {
        name: "pg_float_wtable",
        args: FLOAT_TAB,
        doc: "z = w(q) of the cubic spline kernel, q = sqrt(q2), as a fixed composition of the format's float operations (progrape; prim::float::kernel)",
    },
    Signature {
        name: "pg_float_dwtable",
        args: FLOAT_TAB,
        doc: "z = w'(q)/q of the cubic spline kernel, q = sqrt(q2), as a fixed composition of the format's float operations (progrape; prim::float::kernel)",
    },
];

/// Look a primitive up by name.
pub fn signature(name: &str) -> Option<&'static Signature> {
    SIGNATURES.iter().find(|s| s.name == name)
}

/// `ADD` / `SUB` of `pg_fix_addsub`: the primitive's own selector.
pub use crate::prim::fix::AddSub;
/// `MUL` / `DIV` / `SDIV` of `pg_log_muldiv`: the primitive's own selector.
pub use crate::prim::log::MulDiv;

/// The two-input float operations.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum FloatBin {
    /// `pg_float_add`.
    Add,
    /// `pg_float_sub`.
    Sub,
    /// `pg_float_unsigned_add`.
    UnsignedAdd,
    /// `pg_float_unsigned_sub`.
    UnsignedSub,
    /// `pg_float_mult`.
    Mult,
    /// `pg_float_div`.
    Div,
}

/// The one-input float operations.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum FloatUn {
    /// `pg_float_sqrt`.
    Sqrt,
    /// `pg_float_square`.
    Square,
    /// `pg_float_recipro`.
    Recipro,
    /// `pg_float_negate`.
    Negate,
}

/// The kernel function units.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Kernel {
    /// `w(q)` of the cubic spline (Monaghan & Lattanzio 1985), normalised to `w(0) = 1`:
    /// `1 - 1.5 q^2 + 0.75 q^3` for `q < 1`, `0.25 (2 - q)^3` for `1 <= q < 2`, 0 beyond.
    /// `W(r, h) = w(r/h) / (pi h^3)`.
    W,
    /// `w'(q) / q`: `-3 + 2.25 q` for `q < 1`, `-0.75 (2 - q)^2 / q` for `1 <= q < 2`, 0
    /// beyond, so that `grad W = r_vec * w'(q)/q / (pi h^5)`.
    DW,
}

impl Kernel {
    /// The exact function of `q2 = (r/h)^2`, in `f64` (the float64 twin's kernel). A kernel
    /// unit computes it as a fixed sequence of the format's float operations
    /// ([`crate::prim::float::kernel`], whose doc is the definition the HDL builds).
    pub fn eval(self, q2: f64) -> f64 {
        let q = q2.max(0.0).sqrt();
        match self {
            Kernel::W if q < 1.0 => 1.0 - 1.5 * q * q + 0.75 * q * q * q,
            Kernel::W if q < 2.0 => 0.25 * (2.0 - q).powi(3),
            Kernel::DW if q < 1.0 => -3.0 + 2.25 * q,
            Kernel::DW if q < 2.0 => -0.75 * (2.0 - q).powi(2) / q,
            _ => 0.0,
        }
    }
}

/// A resolved primitive call: the operation and every parameter the emulator and the HDL
/// generator need. `stages` is the latency in clocks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PrimOp {
    /// `pg_fix_addsub`.
    FixAddSub {
        /// Add or subtract.
        op: AddSub,
        /// The format of inputs and output.
        fix: Fix,
        /// Latency.
        stages: u32,
    },
    /// `pg_fix_mult` / `pg_fix_unsigned_mult`.
    FixMult {
        /// Unsigned operands.
        unsigned: bool,
        /// First input.
        x: Fix,
        /// Second input.
        y: Fix,
        /// Output (the product wrapped to it).
        z: Fix,
        /// Latency.
        stages: u32,
    },
    /// `pg_fix_accum` / `pg_fix_smaccum`: sign-magnitude input, two's complement sum.
    FixAccum {
        /// The input (sign bit, then magnitude).
        input: Fix,
        /// The accumulator.
        acc: Fix,
        /// Latency.
        stages: u32,
    },
    /// `pg_log_muldiv`.
    LogMulDiv {
        /// The operation.
        op: MulDiv,
        /// The format of both inputs and the output.
        log: Log,
        /// Latency.
        stages: u32,
    },
    /// `pg_log_shift`: `|x|^(2^shift)`.
    LogShift {
        /// 2, 1, -1 or -2.
        shift: i32,
        /// Rounding of roots: 0 PGR's truncation, 6 nearest even (`RM`, progrape).
        round: u32,
        /// The format of input and output (the output's sign bit is clear).
        log: Log,
        /// Latency (0 unless given).
        stages: u32,
    },
    /// `pg_log_unsigned_add`, `_itp`, `pg_log_add`.
    LogAdd {
        /// Whether the inputs are magnitudes (`unsigned_add`).
        unsigned: bool,
        /// The format.
        log: Log,
        /// `Some(NCUT)` for the interpolating variant.
        interp_cut: Option<u32>,
        /// Table: 0 PGR's, 6 rounded / centred (`RM`, progrape).
        round: u32,
        /// Latency.
        stages: u32,
    },
    /// `pg_log_expadd`: `x * 2^n`.
    LogExpAdd {
        /// The power of two.
        n: i32,
        /// The format.
        log: Log,
        /// Latency.
        stages: u32,
    },
    /// `pg_conv_ftol` (and `_itp`).
    FixToLog {
        /// Input.
        fix: Fix,
        /// Output.
        log: Log,
        /// `Some(NCUT)` for the interpolating variant.
        interp_cut: Option<u32>,
        /// Latency.
        stages: u32,
    },
    /// `pg_conv_ltof` (and `_itp`): to sign-magnitude fixed point.
    LogToFix {
        /// Input.
        log: Log,
        /// Output (sign bit, then magnitude).
        fix: Fix,
        /// `Some(NCUT)` for the interpolating variant.
        interp_cut: Option<u32>,
        /// Final shift: 0 PGR's truncation, 6 nearest even (`RM`, progrape).
        round: u32,
        /// Latency.
        stages: u32,
    },
    /// `pg_conv_fixtofloat`.
    FixToFloat {
        /// Input.
        fix: Fix,
        /// Output.
        float: Float,
        /// PGR rounding mode (0 to 8; 6 = nearest even).
        round: u32,
        /// Latency.
        stages: u32,
    },
    /// `pg_conv_floattofix`.
    FloatToFix {
        /// Input.
        float: Float,
        /// Output.
        fix: Fix,
        /// PGR rounding mode (0 = truncate).
        round: u32,
        /// Latency.
        stages: u32,
    },
    /// `pg_conv_floattolog`.
    FloatToLog {
        /// Input.
        float: Float,
        /// Output.
        log: Log,
        /// Latency.
        stages: u32,
    },
    /// `pg_conv_logtofloat`.
    LogToFloat {
        /// Input.
        log: Log,
        /// Output.
        float: Float,
        /// PGR rounding mode.
        round: u32,
        /// Latency.
        stages: u32,
    },
    /// Two-input float arithmetic.
    FloatBinary {
        /// The operation.
        op: FloatBin,
        /// The format.
        float: Float,
        /// PGR rounding mode.
        round: u32,
        /// Latency.
        stages: u32,
    },
    /// One-input float arithmetic.
    FloatUnary {
        /// The operation.
        op: FloatUn,
        /// The format.
        float: Float,
        /// PGR rounding mode.
        round: u32,
        /// Latency.
        stages: u32,
    },
    /// `pg_float_expadd`: `x * 2^n`.
    FloatExpAdd {
        /// The power of two.
        n: i32,
        /// The format.
        float: Float,
        /// Latency.
        stages: u32,
    },
    /// `pg_float_compare(_abs)`: flag = x > y (of magnitudes with `abs`).
    FloatCompare {
        /// Compare magnitudes.
        abs: bool,
        /// The inputs' format.
        float: Float,
        /// Latency.
        stages: u32,
    },
    /// `pg_float_compz(_abs)`: flag = x > 0 (x != 0 with `abs`).
    FloatCompz {
        /// Compare the magnitude.
        abs: bool,
        /// The input's format.
        float: Float,
        /// Latency.
        stages: u32,
    },
    /// `pg_float_mask`: `flag ? x : 0`.
    FloatMask {
        /// The format.
        float: Float,
        /// Latency.
        stages: u32,
    },
    /// `pg_float_accum` / `pg_float_unsigned_accum`.
    FloatAccum {
        /// Inputs are non-negative.
        unsigned: bool,
        /// The format of the inputs.
        float: Float,
        /// The format of the sum: `float` itself, or a wider one (`pg_float_accum_wide`).
        acc: Float,
        /// PGR rounding mode.
        round: u32,
        /// Latency.
        stages: u32,
    },
    /// `pg_float_fixaccum`.
    FloatFixAccum {
        /// The input.
        float: Float,
        /// The sign-magnitude fixed point it is converted to.
        fix: Fix,
        /// The accumulator.
        acc: Fix,
        /// Rounding mode of the conversion (0 = truncate).
        round: u32,
        /// Latency.
        stages: u32,
    },
    /// `pg_float_wtable` / `pg_float_dwtable`.
    FloatKernel {
        /// Which function.
        kernel: Kernel,
        /// Input and output format.
        float: Float,
        /// Latency.
        stages: u32,
    },
}

/// The format of a 1-bit flag (pattern 1 = true).
pub fn flag_format() -> Format {
    match Fix::new(1) {
        Ok(f) => Format::Fix(f),
        // Fix::new accepts 1..=64 bits; 1 is always valid.
        Err(_) => unreachable!("fix(1) is a valid format"),
    }
}

/// Why a call could not be resolved.
#[derive(Clone, Debug, PartialEq)]
pub enum BuildError {
    /// Argument `index` (of the call) is wrong.
    Arg {
        /// Position in the call.
        index: usize,
        /// What is wrong and what is expected.
        message: String,
    },
    /// Input `input` (counting inputs only) has the wrong format.
    Input {
        /// Position among the inputs.
        input: usize,
        /// What was expected.
        expected: String,
    },
}

/// The arguments of a call, sorted by kind (the catalogue's view of a call).
#[derive(Clone, Debug, PartialEq)]
pub struct CallArgs {
    /// The selector, if the signature has one.
    pub selector: Option<String>,
    /// Integer arguments in signature order, `None` for a left-out optional one, each with
    /// its position in the call.
    pub ints: Vec<(Option<i64>, usize)>,
    /// The formats of the inputs in order.
    pub inputs: Vec<Format>,
}

impl PrimOp {
    /// Resolve a call of `sig` with `args`: check the integers and the input formats and
    /// build the operation.
    pub fn build(sig: &Signature, args: &CallArgs) -> Result<PrimOp, BuildError> {
        let r = Resolver { args };
        let name = sig.name;
        let flo = |r: &Resolver, i: usize, j: usize| r.float(i, j);
        Ok(match name {
            "pg_fix_addsub" => {
                let fix = r.fix(0)?;
                r.want(0, Format::Fix(fix))?;
                r.want(1, Format::Fix(fix))?;
                let op = if args.selector.as_deref() == Some("ADD") {
                    AddSub::Add
                } else {
                    AddSub::Sub
                };
                PrimOp::FixAddSub {
                    op,
                    fix,
                    stages: r.stages(1)?,
                }
            }
            "pg_fix_mult" | "pg_fix_unsigned_mult" => {
                let (x, y, z) = (r.fix(0)?, r.fix(1)?, r.fix(2)?);
                r.want(0, Format::Fix(x))?;
                r.want(1, Format::Fix(y))?;
                PrimOp::FixMult {
                    unsigned: name == "pg_fix_unsigned_mult",
                    x,
                    y,
                    z,
                    stages: r.stages(3)?,
                }
            }
            "pg_fix_accum" | "pg_fix_smaccum" => {
                let (input, acc) = (r.fix(0)?, r.fix(1)?);
                if acc.bits() < input.bits() - 1 {
                    return Err(r.bad(1, format!("the accumulator (NACC = {}) must be at least as wide as the magnitude of the input (NFOR - 1 = {})", acc.bits(), input.bits() - 1)));
                }
                r.want(0, Format::Fix(input))?;
                PrimOp::FixAccum {
                    input,
                    acc,
                    stages: r.stages(2)?,
                }
            }
            "pg_log_muldiv" => {
                let nlog = r.range(0, 4, 64)? as u32;
                let log = r.input_log(0, nlog)?;
                r.want(1, Format::Log(log))?;
                let op = match args.selector.as_deref() {
                    Some("MUL") => MulDiv::Mul,
                    Some("DIV") => MulDiv::Div,
                    _ => MulDiv::Sdiv,
                };
                PrimOp::LogMulDiv {
                    op,
                    log,
                    stages: r.stages(1)?,
                }
            }
            "pg_log_shift" => {
                let shift = r.range(0, -2, 2)? as i32;
                if shift == 0 {
                    return Err(r.bad(0, "the shift must be 2, 1, -1 or -2".into()));
                }
                let nlog = r.range(1, 4, 64)? as u32;
                let log = r.input_log(0, nlog)?;
                let stages = match args.ints.get(2) {
                    Some((Some(_), _)) => r.stages(2)?,
                    _ => 0,
                };
                let round = r.log_round(3)?;
                PrimOp::LogShift {
                    shift,
                    round,
                    log,
                    stages,
                }
            }
            "pg_log_unsigned_add" | "pg_log_unsigned_add_itp" | "pg_log_add" => {
                let log = r.log(0, 1)?;
                r.want(0, Format::Log(log))?;
                r.want(1, Format::Log(log))?;
                let (interp_cut, round) = if name.ends_with("_itp") {
                    (
                        Some(r.range(3, 0, log.frac() as i64)? as u32),
                        r.log_round(4)?,
                    )
                } else {
                    (None, r.log_round(3)?)
                };
                PrimOp::LogAdd {
                    unsigned: name != "pg_log_add",
                    log,
                    interp_cut,
                    round,
                    stages: r.stages(2)?,
                }
            }
            "pg_log_expadd" => {
                let n = r.range(0, -(1 << 20), 1 << 20)? as i32;
                let log = r.log(1, 2)?;
                r.want(0, Format::Log(log))?;
                PrimOp::LogExpAdd {
                    n,
                    log,
                    stages: r.stages(3)?,
                }
            }
            "pg_conv_ftol" | "pg_conv_ftol_itp" => {
                let fix = r.fix(0)?;
                let log = r.log(1, 2)?;
                r.want(0, Format::Fix(fix))?;
                let interp_cut = if name.ends_with("_itp") {
                    Some(r.range(4, 0, 64)? as u32)
                } else {
                    None
                };
                PrimOp::FixToLog {
                    fix,
                    log,
                    interp_cut,
                    stages: r.stages(3)?,
                }
            }
            "pg_conv_ltof" | "pg_conv_ltof_itp" => {
                let log = r.log(0, 1)?;
                let fix = r.fix(2)?;
                r.want(0, Format::Log(log))?;
                let (interp_cut, round) = if name.ends_with("_itp") {
                    (Some(r.range(4, 0, 64)? as u32), 0)
                } else {
                    (None, r.log_round(4)?)
                };
                PrimOp::LogToFix {
                    log,
                    fix,
                    interp_cut,
                    round,
                    stages: r.stages(3)?,
                }
            }
            "pg_conv_fixtofloat" => {
                let fix = r.fix(0)?;
                let float = flo(&r, 1, 2)?;
                r.want(0, Format::Fix(fix))?;
                PrimOp::FixToFloat {
                    fix,
                    float,
                    round: r.round(4, 6)?,
                    stages: r.stages(3)?,
                }
            }
            "pg_conv_floattofix" => {
                let float = flo(&r, 0, 1)?;
                let fix = r.fix(2)?;
                r.want(0, Format::Float(float))?;
                PrimOp::FloatToFix {
                    float,
                    fix,
                    round: r.round(4, 0)?,
                    stages: r.stages(3)?,
                }
            }
            "pg_conv_floattolog" => {
                let float = flo(&r, 0, 1)?;
                let log = r.log(2, 3)?;
                r.want(0, Format::Float(float))?;
                PrimOp::FloatToLog {
                    float,
                    log,
                    stages: r.stages(4)?,
                }
            }
            "pg_conv_logtofloat" => {
                let log = r.log(0, 1)?;
                let float = flo(&r, 2, 3)?;
                r.want(0, Format::Log(log))?;
                PrimOp::LogToFloat {
                    log,
                    float,
                    round: r.round(5, 6)?,
                    stages: r.stages(4)?,
                }
            }
            "pg_float_add"
            | "pg_float_sub"
            | "pg_float_unsigned_add"
            | "pg_float_unsigned_sub"
            | "pg_float_mult"
            | "pg_float_div" => {
                let float = flo(&r, 0, 1)?;
                r.want(0, Format::Float(float))?;
                r.want(1, Format::Float(float))?;
                let op = match name {
                    "pg_float_add" => FloatBin::Add,
                    "pg_float_sub" => FloatBin::Sub,
                    "pg_float_unsigned_add" => FloatBin::UnsignedAdd,
                    "pg_float_unsigned_sub" => FloatBin::UnsignedSub,
                    "pg_float_mult" => FloatBin::Mult,
                    _ => FloatBin::Div,
                };
                PrimOp::FloatBinary {
                    op,
                    float,
                    round: r.round(3, 6)?,
                    stages: r.stages(2)?,
                }
            }
            "pg_float_sqrt" | "pg_float_square" | "pg_float_recipro" | "pg_float_negate" => {
                let float = flo(&r, 0, 1)?;
                r.want(0, Format::Float(float))?;
                let op = match name {
                    "pg_float_sqrt" => FloatUn::Sqrt,
                    "pg_float_square" => FloatUn::Square,
                    "pg_float_recipro" => FloatUn::Recipro,
                    _ => FloatUn::Negate,
                };
                let round = if op == FloatUn::Negate {
                    6
                } else {
                    r.round(3, 6)?
                };
                PrimOp::FloatUnary {
                    op,
                    float,
                    round,
                    stages: r.stages(2)?,
                }
            }
            "pg_float_expadd" => {
                let n = r.range(0, -(1 << 12), 1 << 12)? as i32;
                let float = flo(&r, 1, 2)?;
                r.want(0, Format::Float(float))?;
                PrimOp::FloatExpAdd {
                    n,
                    float,
                    stages: r.stages(3)?,
                }
            }
            "pg_float_compare" | "pg_float_compare_abs" => {
                let float = flo(&r, 0, 1)?;
                r.want(0, Format::Float(float))?;
                r.want(1, Format::Float(float))?;
                PrimOp::FloatCompare {
                    abs: name.ends_with("_abs"),
                    float,
                    stages: r.stages(2)?,
                }
            }
            "pg_float_compz" | "pg_float_compz_abs" => {
                let float = flo(&r, 0, 1)?;
                r.want(0, Format::Float(float))?;
                PrimOp::FloatCompz {
                    abs: name.ends_with("_abs"),
                    float,
                    stages: r.stages(2)?,
                }
            }
            "pg_float_mask" => {
                let float = flo(&r, 0, 1)?;
                r.want(0, Format::Float(float))?;
                r.want(1, flag_format())?;
                PrimOp::FloatMask {
                    float,
                    stages: r.stages(2)?,
                }
            }
            "pg_float_accum" | "pg_float_unsigned_accum" => {
                let float = flo(&r, 0, 1)?;
                r.want(0, Format::Float(float))?;
                PrimOp::FloatAccum {
                    unsigned: name == "pg_float_unsigned_accum",
                    float,
                    acc: float,
                    round: r.round(3, 6)?,
                    stages: r.stages(2)?,
                }
            }
            "pg_float_accum_wide" => {
                let float = flo(&r, 0, 1)?;
                let acc = flo(&r, 2, 3)?;
                r.want(0, Format::Float(float))?;
                if acc.exp_bits() < float.exp_bits() || acc.man_bits() < float.man_bits() {
                    return Err(r.bad(
                        2,
                        format!(
                            "the sum's format {acc} is narrower than the terms' {float} in its \
                             exponent or mantissa; give NACC - NACCMAN - 2 >= {} and NACCMAN >= {}",
                            float.exp_bits(),
                            float.man_bits()
                        ),
                    ));
                }
                PrimOp::FloatAccum {
                    unsigned: false,
                    float,
                    acc,
                    round: r.round(5, 6)?,
                    stages: r.stages(4)?,
                }
            }
            "pg_float_fixaccum" => {
                let float = flo(&r, 0, 1)?;
                let (fix, acc) = (r.fix(2)?, r.fix(3)?);
                r.want(0, Format::Float(float))?;
                PrimOp::FloatFixAccum {
                    float,
                    fix,
                    acc,
                    round: r.round(5, 0)?,
                    stages: r.stages(4)?,
                }
            }
            "pg_float_wtable" | "pg_float_dwtable" => {
                let float = flo(&r, 0, 1)?;
                r.want(0, Format::Float(float))?;
                let kernel = if name == "pg_float_wtable" {
                    Kernel::W
                } else {
                    Kernel::DW
                };
                PrimOp::FloatKernel {
                    kernel,
                    float,
                    stages: r.stages(2)?,
                }
            }
            other => {
                return Err(BuildError::Arg {
                    index: 0,
                    message: format!("`{other}` has a signature but no resolver"),
                });
            }
        })
    }

    /// The PGDL name of the primitive.
    pub fn name(&self) -> &'static str {
        match self {
            PrimOp::FixAddSub { .. } => "pg_fix_addsub",
            PrimOp::FixMult {
                unsigned: false, ..
            } => "pg_fix_mult",
            PrimOp::FixMult { unsigned: true, .. } => "pg_fix_unsigned_mult",
            PrimOp::FixAccum { .. } => "pg_fix_accum",
            PrimOp::LogMulDiv { .. } => "pg_log_muldiv",
            PrimOp::LogShift { .. } => "pg_log_shift",
            PrimOp::LogAdd {
                unsigned: false, ..
            } => "pg_log_add",
            PrimOp::LogAdd {
                interp_cut: Some(_),
                ..
            } => "pg_log_unsigned_add_itp",
            PrimOp::LogAdd { .. } => "pg_log_unsigned_add",
            PrimOp::LogExpAdd { .. } => "pg_log_expadd",
            PrimOp::FixToLog {
                interp_cut: Some(_),
                ..
            } => "pg_conv_ftol_itp",
            PrimOp::FixToLog { .. } => "pg_conv_ftol",
            PrimOp::LogToFix {
                interp_cut: Some(_),
                ..
            } => "pg_conv_ltof_itp",
            PrimOp::LogToFix { .. } => "pg_conv_ltof",
            PrimOp::FixToFloat { .. } => "pg_conv_fixtofloat",
            PrimOp::FloatToFix { .. } => "pg_conv_floattofix",
            PrimOp::FloatToLog { .. } => "pg_conv_floattolog",
            PrimOp::LogToFloat { .. } => "pg_conv_logtofloat",
            PrimOp::FloatBinary { op, .. } => match op {
                FloatBin::Add => "pg_float_add",
                FloatBin::Sub => "pg_float_sub",
                FloatBin::UnsignedAdd => "pg_float_unsigned_add",
                FloatBin::UnsignedSub => "pg_float_unsigned_sub",
                FloatBin::Mult => "pg_float_mult",
                FloatBin::Div => "pg_float_div",
            },
            PrimOp::FloatUnary { op, .. } => match op {
                FloatUn::Sqrt => "pg_float_sqrt",
                FloatUn::Square => "pg_float_square",
                FloatUn::Recipro => "pg_float_recipro",
                FloatUn::Negate => "pg_float_negate",
            },
            PrimOp::FloatExpAdd { .. } => "pg_float_expadd",
            PrimOp::FloatCompare { abs: false, .. } => "pg_float_compare",
            PrimOp::FloatCompare { abs: true, .. } => "pg_float_compare_abs",
            PrimOp::FloatCompz { abs: false, .. } => "pg_float_compz",
            PrimOp::FloatCompz { abs: true, .. } => "pg_float_compz_abs",
            PrimOp::FloatMask { .. } => "pg_float_mask",
            PrimOp::FloatAccum {
                unsigned: false,
                float,
                acc,
                ..
            } if acc != float => "pg_float_accum_wide",
            PrimOp::FloatAccum {
                unsigned: false, ..
            } => "pg_float_accum",
            PrimOp::FloatAccum { unsigned: true, .. } => "pg_float_unsigned_accum",
            PrimOp::FloatFixAccum { .. } => "pg_float_fixaccum",
            PrimOp::FloatKernel {
                kernel: Kernel::W, ..
            } => "pg_float_wtable",
            PrimOp::FloatKernel {
                kernel: Kernel::DW, ..
            } => "pg_float_dwtable",
        }
    }

    /// The latency in clocks (PGR's stage count).
    pub fn stages(&self) -> u32 {
        match *self {
            PrimOp::FixAddSub { stages, .. }
            | PrimOp::FixMult { stages, .. }
            | PrimOp::FixAccum { stages, .. }
            | PrimOp::LogMulDiv { stages, .. }
            | PrimOp::LogShift { stages, .. }
            | PrimOp::LogAdd { stages, .. }
            | PrimOp::LogExpAdd { stages, .. }
            | PrimOp::FixToLog { stages, .. }
            | PrimOp::LogToFix { stages, .. }
            | PrimOp::FixToFloat { stages, .. }
            | PrimOp::FloatToFix { stages, .. }
            | PrimOp::FloatToLog { stages, .. }
            | PrimOp::LogToFloat { stages, .. }
            | PrimOp::FloatBinary { stages, .. }
            | PrimOp::FloatUnary { stages, .. }
            | PrimOp::FloatExpAdd { stages, .. }
            | PrimOp::FloatCompare { stages, .. }
            | PrimOp::FloatCompz { stages, .. }
            | PrimOp::FloatMask { stages, .. }
            | PrimOp::FloatAccum { stages, .. }
            | PrimOp::FloatFixAccum { stages, .. }
            | PrimOp::FloatKernel { stages, .. } => stages,
        }
    }

    /// The output format.
    pub fn output_format(&self) -> Format {
        match *self {
            PrimOp::FixAddSub { fix, .. } => Format::Fix(fix),
            PrimOp::FixMult { z, .. } => Format::Fix(z),
            PrimOp::FixAccum { acc, .. } | PrimOp::FloatFixAccum { acc, .. } => Format::Fix(acc),
            PrimOp::LogMulDiv { log, .. }
            | PrimOp::LogShift { log, .. }
            | PrimOp::LogAdd { log, .. }
            | PrimOp::LogExpAdd { log, .. }
            | PrimOp::FixToLog { log, .. }
            | PrimOp::FloatToLog { log, .. } => Format::Log(log),
            PrimOp::LogToFix { fix, .. } | PrimOp::FloatToFix { fix, .. } => Format::Fix(fix),
            PrimOp::FixToFloat { float, .. }
            | PrimOp::LogToFloat { float, .. }
            | PrimOp::FloatBinary { float, .. }
            | PrimOp::FloatUnary { float, .. }
            | PrimOp::FloatExpAdd { float, .. }
            | PrimOp::FloatMask { float, .. }
            | PrimOp::FloatAccum { acc: float, .. }
            | PrimOp::FloatKernel { float, .. } => Format::Float(float),
            PrimOp::FloatCompare { .. } | PrimOp::FloatCompz { .. } => flag_format(),
        }
    }

    /// Whether the node sums over j (its output is a result register).
    pub fn is_accumulator(&self) -> bool {
        matches!(
            self,
            PrimOp::FixAccum { .. } | PrimOp::FloatAccum { .. } | PrimOp::FloatFixAccum { .. }
        )
    }

    /// Whether the operation is a multiplication or division (scaling by a power-of-two
    /// constant counts no operation; see [`PrimOp::flops`]).
    pub fn is_multiplicative(&self) -> bool {
        matches!(
            self,
            PrimOp::LogMulDiv { .. }
                | PrimOp::FloatBinary {
                    op: FloatBin::Mult | FloatBin::Div,
                    ..
                }
        )
    }

    /// Floating-point-equivalent operations of one evaluation, by the convention of this
    /// crate: an addition, subtraction, multiplication, square, accumulation (into fixed
    /// or float) or comparison-free arithmetic step counts 1; a division, reciprocal or
    /// square root counts 10 (`pg_log_shift` by -1 is a square root, by +2 two squares, by
    /// -2 two square roots); conversions between formats, scaling by a power of two
    /// (`expadd`), negation, comparisons, masks and the kernel units count 0. The IR counts
    /// a multiplication or division by a constant power of two as 0, too.
    ///
    /// With these weights the textbook gravity interaction behind the 38 of the papers
    /// (3 sub, 3 squares, 3 adds with eps^2, sqrt and 1/r at 10 each, r^-3 by two
    /// multiplications, times m, times dx, dy, dz, 3 accumulations) counts 38; PGR's
    /// pipelines form r^3 = r^2 r and m / r^3 instead, two operations fewer: 36.
    pub fn flops(&self) -> u32 {
        match *self {
            PrimOp::FixAddSub { .. } | PrimOp::FixMult { .. } | PrimOp::LogAdd { .. } => 1,
            PrimOp::FixAccum { .. } | PrimOp::FloatAccum { .. } | PrimOp::FloatFixAccum { .. } => 1,
            PrimOp::LogMulDiv {
                op: MulDiv::Mul, ..
            } => 1,
            PrimOp::LogMulDiv { .. } => 10,
            PrimOp::LogShift { shift, .. } => match shift {
                1 => 1,
                2 => 2,
                -1 => 10,
                _ => 20,
            },
            PrimOp::FloatBinary {
                op: FloatBin::Div, ..
            } => 10,
            PrimOp::FloatBinary { .. } => 1,
            PrimOp::FloatUnary {
                op: FloatUn::Square,
                ..
            } => 1,
            PrimOp::FloatUnary {
                op: FloatUn::Negate,
                ..
            } => 0,
            PrimOp::FloatUnary { .. } => 10,
            PrimOp::LogExpAdd { .. }
            | PrimOp::FloatExpAdd { .. }
            | PrimOp::FixToLog { .. }
            | PrimOp::LogToFix { .. }
            | PrimOp::FixToFloat { .. }
            | PrimOp::FloatToFix { .. }
            | PrimOp::FloatToLog { .. }
            | PrimOp::LogToFloat { .. }
            | PrimOp::FloatCompare { .. }
            | PrimOp::FloatCompz { .. }
            | PrimOp::FloatMask { .. } => 0,
            // The composition of `prim::float::kernel`: a square root (10), then for `w`
            // 4 inner and 3 outer operations (the multiplication by 0.25 is a scaling), for
            // `w'/q` 2 inner and 3 outer operations and a division (10).
            PrimOp::FloatKernel {
                kernel: Kernel::W, ..
            } => 17,
            PrimOp::FloatKernel {
                kernel: Kernel::DW, ..
            } => 25,
        }
    }
}

/// ` RM 6` for a log unit's rounding option, nothing for PGR's datapath.
fn rm_suffix(round: u32) -> String {
    if round == 0 {
        String::new()
    } else {
        format!(" RM {round}")
    }
}

impl fmt::Display for PrimOp {
    /// A short description: name, selector and formats, e.g. `pg_fix_addsub SUB fix(32)`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.name())?;
        match self {
            PrimOp::FixAddSub { op, fix, .. } => write!(f, " {op:?} {fix}"),
            PrimOp::FixMult { x, y, z, .. } => write!(f, " {x} x {y} -> {z}"),
            PrimOp::FixAccum { input, acc, .. } => write!(f, " {input} -> {acc}"),
            PrimOp::LogMulDiv { op, log, .. } => write!(f, " {op:?} {log}"),
            PrimOp::LogShift {
                shift, log, round, ..
            } => write!(f, " {shift:+} {log}{}", rm_suffix(*round)),
            PrimOp::LogAdd {
                log,
                interp_cut,
                round,
                ..
            } => match interp_cut {
                Some(c) => write!(f, " {log} cut {c}{}", rm_suffix(*round)),
                None => write!(f, " {log}{}", rm_suffix(*round)),
            },
            PrimOp::LogExpAdd { n, log, .. } => write!(f, " {n:+} {log}"),
            PrimOp::FixToLog { fix, log, .. } => write!(f, " {fix} -> {log}"),
            PrimOp::LogToFix {
                log, fix, round, ..
            } => {
                write!(f, " {log} -> {fix}{}", rm_suffix(*round))
            }
            PrimOp::FixToFloat { fix, float, .. } => write!(f, " {fix} -> {float}"),
            PrimOp::FloatToFix { float, fix, .. } => write!(f, " {float} -> {fix}"),
            PrimOp::FloatToLog { float, log, .. } => write!(f, " {float} -> {log}"),
            PrimOp::LogToFloat { log, float, .. } => write!(f, " {log} -> {float}"),
            PrimOp::FloatExpAdd { n, float, .. } => write!(f, " {n:+} {float}"),
            PrimOp::FloatFixAccum {
                float, fix, acc, ..
            } => write!(f, " {float} -> {fix} -> {acc}"),
            PrimOp::FloatAccum { float, acc, .. } if acc != float => {
                write!(f, " {float} -> {acc}")
            }
            PrimOp::FloatBinary { float, .. }
            | PrimOp::FloatUnary { float, .. }
            | PrimOp::FloatCompare { float, .. }
            | PrimOp::FloatCompz { float, .. }
            | PrimOp::FloatMask { float, .. }
            | PrimOp::FloatAccum { float, .. }
            | PrimOp::FloatKernel { float, .. } => write!(f, " {float}"),
        }
    }
}

struct Resolver<'a> {
    args: &'a CallArgs,
}

impl Resolver<'_> {
    fn bad(&self, int_index: usize, message: String) -> BuildError {
        let index = self.args.ints.get(int_index).map_or(0, |(_, pos)| *pos);
        BuildError::Arg { index, message }
    }

    /// The `i`-th integer argument, which must have been given.
    fn get(&self, i: usize) -> Result<i64, BuildError> {
        match self.args.ints.get(i) {
            Some((Some(v), _)) => Ok(*v),
            _ => Err(BuildError::Arg {
                index: 0,
                message: format!("integer argument {} is missing", i + 1),
            }),
        }
    }

    fn range(&self, i: usize, lo: i64, hi: i64) -> Result<i64, BuildError> {
        let v = self.get(i)?;
        if v < lo || v > hi {
            return Err(self.bad(i, format!("expected a value in {lo}..={hi}, found {v}")));
        }
        Ok(v)
    }

    fn stages(&self, i: usize) -> Result<u32, BuildError> {
        Ok(self.range(i, 0, 1024)? as u32)
    }

    fn round(&self, i: usize, default: u32) -> Result<u32, BuildError> {
        match self.args.ints.get(i) {
            Some((Some(_), _)) => Ok(self.range(i, 0, 8)? as u32),
            _ => Ok(default),
        }
    }

    /// A log unit's optional rounding mode: 0 (PGR's datapath, the default) or 6 (round
    /// to nearest, progrape's option; the float units' code for nearest-even).
    fn log_round(&self, i: usize) -> Result<u32, BuildError> {
        match self.args.ints.get(i) {
            Some((Some(_), _)) => {
                let v = self.range(i, 0, 6)?;
                if v != 0 && v != 6 {
                    return Err(self.bad(
                        i,
                        format!(
                            "rounding mode {v}: a log unit takes 0 (PGR's datapath) or 6 \
                             (round to nearest)"
                        ),
                    ));
                }
                Ok(v as u32)
            }
            _ => Ok(0),
        }
    }

    fn fix(&self, i: usize) -> Result<Fix, BuildError> {
        let v = self.range(i, 1, 64)?;
        Fix::new(v as u32).map_err(|e| self.bad(i, e.to_string()))
    }

    fn log(&self, i: usize, j: usize) -> Result<Log, BuildError> {
        let (bits, frac) = (self.range(i, 4, 64)?, self.range(j, 0, 64)?);
        Log::new(bits as u32, frac as u32).map_err(|e| self.bad(j, e.to_string()))
    }

    fn float(&self, i: usize, j: usize) -> Result<Float, BuildError> {
        let (total, man) = (self.range(i, 4, 128)?, self.range(j, 1, 64)?);
        let exp = total - 2 - man;
        if exp < 1 {
            return Err(self.bad(i, format!("NFLO = {total} leaves no room for an exponent beside NMAN = {man} and the sign and non-zero bits")));
        }
        Float::new(exp as u32, man as u32)
            .map_err(|e| self.bad(i, format!("NFLO = {total}, NMAN = {man}: {e}")))
    }

    fn want(&self, input: usize, f: Format) -> Result<(), BuildError> {
        match self.args.inputs.get(input) {
            Some(g) if *g == f => Ok(()),
            _ => Err(BuildError::Input {
                input,
                expected: f.to_string(),
            }),
        }
    }

    /// Input `input` must be a log format of `bits` bits; its fraction is taken from it.
    fn input_log(&self, input: usize, bits: u32) -> Result<Log, BuildError> {
        match self.args.inputs.get(input) {
            Some(Format::Log(l)) if l.bits() == bits => Ok(*l),
            _ => Err(BuildError::Input {
                input,
                expected: format!("log({bits}, _)"),
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(sel: Option<&str>, ints: &[i64], inputs: &[Format]) -> CallArgs {
        CallArgs {
            selector: sel.map(str::to_string),
            ints: ints
                .iter()
                .enumerate()
                .map(|(i, v)| (Some(*v), i))
                .collect(),
            inputs: inputs.to_vec(),
        }
    }

    fn log17() -> Format {
        Format::Log(Log::new(17, 8).unwrap())
    }

    #[test]
    fn every_signature_resolves_or_names_a_known_kind() {
        for s in SIGNATURES {
            let (lo, hi) = s.arity();
            assert!(lo <= hi && hi == s.args.len(), "{}", s.name);
            assert_eq!(
                s.args.iter().filter(|a| a.kind == ArgKind::Output).count(),
                1,
                "{}",
                s.name
            );
            assert!(
                s.args
                    .iter()
                    .skip_while(|a| !a.optional)
                    .all(|a| a.optional),
                "{}",
                s.name
            );
        }
        let names: Vec<_> = SIGNATURES.iter().map(|s| s.name).collect();
        let mut dedup = names.clone();
        dedup.sort();
        dedup.dedup();
        assert_eq!(names.len(), dedup.len());
    }

    #[test]
    fn gravity_primitives_and_their_formats() {
        let fix32 = Format::Fix(Fix::new(32).unwrap());
        let s = signature("pg_fix_addsub").unwrap();
        let op = PrimOp::build(s, &args(Some("SUB"), &[32, 3], &[fix32, fix32])).unwrap();
        assert_eq!(op.output_format(), fix32);
        assert_eq!(op.stages(), 3);
        let s = signature("pg_conv_ftol").unwrap();
        let op = PrimOp::build(s, &args(None, &[32, 17, 8, 4], &[fix32])).unwrap();
        assert_eq!(op.output_format(), log17());
        let s = signature("pg_log_muldiv").unwrap();
        let op = PrimOp::build(s, &args(Some("SDIV"), &[17, 2], &[log17(), log17()])).unwrap();
        assert!(matches!(
            op,
            PrimOp::LogMulDiv {
                op: MulDiv::Sdiv,
                ..
            }
        ));
        assert_eq!(op.flops(), 10);
        let s = signature("pg_conv_ltof").unwrap();
        let op = PrimOp::build(s, &args(None, &[17, 8, 57, 5], &[log17()])).unwrap();
        assert_eq!(op.output_format(), Format::Fix(Fix::new(57).unwrap()));
        let s = signature("pg_fix_accum").unwrap();
        let op = PrimOp::build(
            s,
            &args(None, &[57, 64, 4], &[Format::Fix(Fix::new(57).unwrap())]),
        )
        .unwrap();
        assert!(op.is_accumulator());
        assert_eq!(op.output_format(), Format::Fix(Fix::new(64).unwrap()));
    }

    #[test]
    fn mismatches_and_bad_parameters() {
        let fix32 = Format::Fix(Fix::new(32).unwrap());
        let s = signature("pg_fix_addsub").unwrap();
        let e = PrimOp::build(s, &args(Some("SUB"), &[32, 3], &[fix32, log17()])).unwrap_err();
        assert_eq!(
            e,
            BuildError::Input {
                input: 1,
                expected: "fix(32)".into()
            }
        );
        let s = signature("pg_log_shift").unwrap();
        let e = PrimOp::build(s, &args(None, &[0, 17], &[log17()])).unwrap_err();
        assert!(matches!(e, BuildError::Arg { index: 0, .. }));
        let s = signature("pg_float_add").unwrap();
        let e = PrimOp::build(s, &args(None, &[20, 20, 1], &[])).unwrap_err();
        assert!(matches!(e, BuildError::Arg { .. }), "{e:?}");
        let f26 = Format::Float(Float::new(8, 16).unwrap());
        let op = PrimOp::build(s, &args(None, &[26, 16, 1], &[f26, f26])).unwrap();
        assert_eq!(op.output_format(), f26);
        assert!(matches!(op, PrimOp::FloatBinary { round: 6, .. }));
    }

    #[test]
    fn float_accumulators_narrow_and_wide() {
        let f26 = Float::new(8, 16).unwrap();
        let f34 = Float::new(8, 24).unwrap();
        let s = signature("pg_float_accum").unwrap();
        let op = PrimOp::build(s, &args(None, &[26, 16, 2], &[Format::Float(f26)])).unwrap();
        assert_eq!(op.output_format(), Format::Float(f26));
        assert_eq!(op.name(), "pg_float_accum");
        assert!(matches!(op, PrimOp::FloatAccum { acc, .. } if acc == f26));
        let s = signature("pg_float_accum_wide").unwrap();
        let op =
            PrimOp::build(s, &args(None, &[26, 16, 34, 24, 2], &[Format::Float(f26)])).unwrap();
        assert_eq!(op.output_format(), Format::Float(f34));
        assert_eq!(op.name(), "pg_float_accum_wide");
        assert!(matches!(
            op,
            PrimOp::FloatAccum { float, acc, round: 6, stages: 2, .. } if float == f26 && acc == f34
        ));
        assert_eq!(
            op.to_string(),
            format!("pg_float_accum_wide {f26} -> {f34}")
        );
        // The same format twice is the narrow accumulator.
        let op =
            PrimOp::build(s, &args(None, &[26, 16, 26, 16, 2], &[Format::Float(f26)])).unwrap();
        assert_eq!(op.name(), "pg_float_accum");
        // A sum narrower than its terms, in exponent or mantissa, is refused.
        for ints in [[26, 16, 24, 14, 2], [26, 16, 30, 22, 2]] {
            let e = PrimOp::build(s, &args(None, &ints, &[Format::Float(f26)])).unwrap_err();
            assert!(
                matches!(&e, BuildError::Arg { index: 2, message } if message.contains("narrower")),
                "{ints:?}: {e:?}"
            );
        }
        // The input must be the terms' format.
        let e =
            PrimOp::build(s, &args(None, &[26, 16, 34, 24, 2], &[Format::Float(f34)])).unwrap_err();
        assert!(matches!(e, BuildError::Input { input: 0, .. }), "{e:?}");
    }

    #[test]
    fn kernel_functions() {
        assert_eq!(Kernel::W.eval(0.0), 1.0);
        assert!((Kernel::W.eval(1.0) - 0.25).abs() < 1e-15);
        assert_eq!(Kernel::W.eval(4.0), 0.0);
        assert!((Kernel::DW.eval(1.0) + 0.75).abs() < 1e-15);
        // continuity of w'(q)/q at q = 1 from both pieces
        let below = -3.0 + 2.25 * (1.0 - 1e-9);
        assert!((Kernel::DW.eval((1.0f64 - 1e-9).powi(2)) - below).abs() < 1e-12);
        assert_eq!(Kernel::DW.eval(5.0), 0.0);
    }
}
