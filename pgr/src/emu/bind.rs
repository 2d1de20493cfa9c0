//! Binding of the IR's nodes to primitive descriptors, and the per-element evaluations of
//! the units that have no descriptor in [`crate::prim`] (float mask, compare-with-zero,
//! kernel tables).

use crate::format::{Float, Format, Round};
use crate::ir::{Node, NodeKind, Pipeline, PrimOp};
use crate::pgdl::catalog::{FloatBin, FloatUn, Kernel};
use crate::prim::fix::{PgFixAccum, PgFixAddSub, PgFixMult};
use crate::prim::float::{
    BinaryOp, FixToFloat, FloatAccum, FloatBinary, FloatCompare, FloatFixAccum, FloatToFix,
    FloatToLog, FloatUnary, LogToFloat, UnaryOp,
};
use crate::prim::log::{
    LogRound, PgConvFtoL, PgConvLtoF, PgLogExpAdd, PgLogMulDiv, PgLogShift, PgLogUnsignedAdd,
    PgLogUnsignedAddItp,
};

use super::EmuError;

/// A node bound to what evaluates it.
#[derive(Clone, Debug)]
pub(crate) enum Unit {
    /// Element `k` of the i-particle words.
    InputI(usize),
    /// Element `k` of the j-particle words.
    InputJ(usize),
    /// A constant pattern.
    Const(u128),
    FixAddSub(PgFixAddSub),
    FixMult(PgFixMult),
    FixAccum(PgFixAccum),
    LogMulDiv(PgLogMulDiv),
    LogShift(PgLogShift),
    LogAdd(PgLogUnsignedAdd),
    LogAddItp(Box<PgLogUnsignedAddItp>),
    LogExpAdd(PgLogExpAdd),
    FtoL(PgConvFtoL),
    LtoF(PgConvLtoF),
    FixToFloat(FixToFloat),
    FloatToFix(FloatToFix),
    FloatToLog(FloatToLog),
    LogToFloat(LogToFloat),
    FBin(FloatBinary),
    FUn(FloatUnary),
    FCmp(FloatCompare),
    FCompz {
        abs: bool,
        float: Float,
    },
    FMask {
        float: Float,
    },
    FAccum(FloatAccum),
    FFixAccum(FloatFixAccum),
    FKernel {
        kernel: Kernel,
        float: Float,
    },
}

/// Whether a node's fast value is a `u64` pattern (fix, log, flags) or an `f64` value
/// (float).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Rep {
    U,
    F,
}

pub(crate) fn rep_of(f: &Format) -> Rep {
    match f {
        Format::Float(_) => Rep::F,
        _ => Rep::U,
    }
}

fn round(node: &Node, code: u32) -> Result<Round, EmuError> {
    Round::from_pgr_code(code).map_err(|e| param_err(node, e))
}

fn param_err(node: &Node, e: crate::Error) -> EmuError {
    EmuError::Parameter {
        node: node.name(),
        line: node.line,
        source: e,
    }
}

fn unsupported(node: &Node, op: &PrimOp, why: &str) -> EmuError {
    EmuError::Unsupported {
        node: node.name(),
        line: node.line,
        primitive: op.name(),
        reason: why.to_string(),
    }
}

/// The constant's pattern in its format, converted as the host converts inputs
/// (fix: nearest; log: PGR's truncation, refusing what does not fit; float: nearest even).
pub(crate) fn const_pattern(node: &Node, value: &crate::ir::ConstValue) -> Result<u128, EmuError> {
    use crate::ir::ConstValue;
    let mask = match node.format {
        Format::Float(f) => f.mask(),
        Format::Fix(f) => u128::from(f.mask()),
        Format::Log(l) => u128::from(l.mask()),
    };
    let err = |source| EmuError::Const {
        name: node.var.clone(),
        line: node.line,
        source,
    };
    Ok(match *value {
        ConstValue::Bits(b) => b & mask,
        ConstValue::Value(v) => match node.format {
            Format::Fix(f) => u128::from(f.from_f64(v).map_err(err)?),
            Format::Log(l) => u128::from(l.from_f64(v).map_err(err)?),
            Format::Float(f) => f.from_f64(v, Round::NearestEven).map_err(err)?,
        },
    })
}

/// Bind every node of `p`; `ik` / `jk` give an input node's element index.
pub(crate) fn bind(
    p: &Pipeline,
    input_index: impl Fn(&Node) -> Result<usize, EmuError>,
) -> Result<Vec<Unit>, EmuError> {
    let mut units = Vec::with_capacity(p.nodes.len());
    for node in &p.nodes {
        let u = match &node.kind {
            NodeKind::Input { role } => {
                let k = input_index(node)?;
                match role {
                    crate::ir::Role::I => Unit::InputI(k),
                    crate::ir::Role::J => Unit::InputJ(k),
                    crate::ir::Role::Result => {
                        return Err(EmuError::Internal(format!(
                            "node `{}` is a result used as an input",
                            node.name()
                        )));
                    }
                }
            }
            NodeKind::Const { value } => Unit::Const(const_pattern(node, value)?),
            NodeKind::Op(op) => bind_op(node, op)?,
        };
        units.push(u);
    }
    Ok(units)
}

fn bind_op(node: &Node, op: &PrimOp) -> Result<Unit, EmuError> {
    let pe = |e| param_err(node, e);
    Ok(match *op {
        PrimOp::FixAddSub { op: o, fix, stages } => {
            Unit::FixAddSub(PgFixAddSub::new(o, fix.bits(), stages).map_err(pe)?)
        }
        PrimOp::FixMult {
            unsigned,
            x,
            y,
            z,
            stages,
        } => {
            if unsigned {
                return Err(unsupported(
                    node,
                    op,
                    "no unsigned fixed-point multiplier primitive exists in pgr::prim yet",
                ));
            }
            Unit::FixMult(PgFixMult::new(x.bits(), y.bits(), z.bits(), stages).map_err(pe)?)
        }
        PrimOp::FixAccum { input, acc, stages } => {
            Unit::FixAccum(PgFixAccum::new(input.bits(), acc.bits(), stages).map_err(pe)?)
        }
        PrimOp::LogMulDiv { op: o, log, stages } => {
            Unit::LogMulDiv(PgLogMulDiv::new(o, log.bits(), stages).map_err(pe)?)
        }
        PrimOp::LogShift {
            shift, log, round, ..
        } => {
            Unit::LogShift(PgLogShift::with_round(shift, log.bits(), log_round(round)).map_err(pe)?)
        }
        PrimOp::LogAdd {
            unsigned,
            log,
            interp_cut,
            round,
            stages,
        } => {
            let round = log_round(round);
            if !unsigned {
                return Err(unsupported(
                    node,
                    op,
                    "the signed log adder has no primitive in pgr::prim yet; use \
                     pg_log_unsigned_add",
                ));
            }
            match interp_cut {
                None => Unit::LogAdd(
                    PgLogUnsignedAdd::with_round(log.bits(), log.frac(), stages, round)
                        .map_err(pe)?,
                ),
                Some(cut) => Unit::LogAddItp(Box::new(
                    PgLogUnsignedAddItp::with_round(log.bits(), log.frac(), stages, cut, round)
                        .map_err(pe)?,
                )),
            }
        }
        PrimOp::LogExpAdd { n, log, stages } => {
            Unit::LogExpAdd(PgLogExpAdd::new(n, log.bits(), log.frac(), stages).map_err(pe)?)
        }
        PrimOp::FixToLog {
            fix,
            log,
            interp_cut,
            stages,
        } => {
            if interp_cut.is_some() {
                return Err(unsupported(
                    node,
                    op,
                    "the interpolating converter has no primitive in pgr::prim yet; use \
                     pg_conv_ftol",
                ));
            }
            Unit::FtoL(PgConvFtoL::new(fix.bits(), log.bits(), log.frac(), stages).map_err(pe)?)
        }
        PrimOp::LogToFix {
            log,
            fix,
            interp_cut,
            round,
            stages,
        } => {
            if interp_cut.is_some() {
                return Err(unsupported(
                    node,
                    op,
                    "the interpolating converter has no primitive in pgr::prim yet; use \
                     pg_conv_ltof",
                ));
            }
            Unit::LtoF(
                PgConvLtoF::with_round(
                    log.bits(),
                    log.frac(),
                    fix.bits(),
                    stages,
                    log_round(round),
                )
                .map_err(pe)?,
            )
        }
        PrimOp::FixToFloat {
            fix,
            float,
            round: r,
            stages,
        } => Unit::FixToFloat(
            FixToFloat::from_pgdl(fix.bits(), float.width(), float.man_bits(), stages, Some(r))
                .map_err(pe)?,
        ),
        PrimOp::FloatToFix {
            float,
            fix,
            round: r,
            stages,
        } => Unit::FloatToFix(
            FloatToFix::from_pgdl(float.width(), float.man_bits(), fix.bits(), stages, Some(r))
                .map_err(pe)?,
        ),
        PrimOp::FloatToLog { float, log, stages } => Unit::FloatToLog(
            FloatToLog::from_pgdl(
                float.width(),
                float.man_bits(),
                log.bits(),
                log.frac(),
                stages,
                None,
            )
            .map_err(pe)?,
        ),
        PrimOp::LogToFloat {
            log,
            float,
            round: r,
            stages,
        } => Unit::LogToFloat(
            LogToFloat::from_pgdl(
                log.bits(),
                log.frac(),
                float.width(),
                float.man_bits(),
                stages,
                Some(r),
            )
            .map_err(pe)?,
        ),
        PrimOp::FloatBinary {
            op: o,
            float,
            round: r,
            stages,
        } => {
            let o = match o {
                FloatBin::Add => BinaryOp::Add,
                FloatBin::Sub => BinaryOp::Sub,
                FloatBin::UnsignedAdd => BinaryOp::UnsignedAdd,
                FloatBin::Mult => BinaryOp::Mult,
                FloatBin::Div => BinaryOp::Div,
                FloatBin::UnsignedSub => {
                    return Err(unsupported(
                        node,
                        op,
                        "pg_float_unsigned_sub has no primitive in pgr::prim yet",
                    ));
                }
            };
            Unit::FBin(FloatBinary::new(o, float, round(node, r)?, stages))
        }
        PrimOp::FloatUnary {
            op: o,
            float,
            round: r,
            stages,
        } => {
            let o = match o {
                FloatUn::Sqrt => UnaryOp::Sqrt,
                FloatUn::Square => UnaryOp::Square,
                FloatUn::Recipro => UnaryOp::Recipro,
                FloatUn::Negate => UnaryOp::Negate,
            };
            Unit::FUn(FloatUnary::new(o, float, round(node, r)?, stages))
        }
        PrimOp::FloatExpAdd { n, float, stages } => Unit::FUn(
            FloatUnary::from_pgdl(
                UnaryOp::ExpAdd(n),
                float.width(),
                float.man_bits(),
                stages,
                None,
            )
            .map_err(pe)?,
        ),
        PrimOp::FloatCompare { abs, float, stages } => Unit::FCmp(
            FloatCompare::from_pgdl(abs, float.width(), float.man_bits(), stages).map_err(pe)?,
        ),
        PrimOp::FloatCompz { abs, float, .. } => Unit::FCompz { abs, float },
        PrimOp::FloatMask { float, .. } => Unit::FMask { float },
        PrimOp::FloatAccum {
            float,
            acc,
            round: r,
            stages,
            ..
        } => Unit::FAccum(FloatAccum {
            input: float,
            acc,
            round: round(node, r)?,
            latency: stages,
        }),
        PrimOp::FloatFixAccum {
            float,
            fix,
            acc,
            round: r,
            stages,
        } => Unit::FFixAccum(
            FloatFixAccum::from_pgdl(
                float.width(),
                float.man_bits(),
                fix.bits(),
                acc.bits(),
                stages,
                Some(r),
            )
            .map_err(pe)?,
        ),
        PrimOp::FloatKernel { kernel, float, .. } => Unit::FKernel { kernel, float },
    })
}

impl Unit {
    /// Whether the unit sums over j.
    pub(crate) fn is_accumulator(&self) -> bool {
        matches!(
            self,
            Unit::FixAccum(_) | Unit::FAccum(_) | Unit::FFixAccum(_)
        )
    }

    /// The reference evaluation of a non-accumulating unit on patterns (`b` is ignored by
    /// one-input units).
    pub(crate) fn eval_ref(&self, a: u128, b: u128) -> u128 {
        let (a64, b64) = (a as u64, b as u64);
        match self {
            Unit::InputI(_) | Unit::InputJ(_) | Unit::Const(_) => a,
            Unit::FixAddSub(p) => p.eval_ref(a64, b64).into(),
            Unit::FixMult(p) => p.eval_ref(a64, b64).into(),
            Unit::LogMulDiv(p) => p.eval_ref(a64, b64).into(),
            Unit::LogShift(p) => p.eval_ref(a64).into(),
            Unit::LogAdd(p) => p.eval_ref(a64, b64).into(),
            Unit::LogAddItp(p) => p.eval_ref(a64, b64).into(),
            Unit::LogExpAdd(p) => p.eval_ref(a64).into(),
            Unit::FtoL(p) => p.eval_ref(a64).into(),
            Unit::LtoF(p) => p.eval_ref(a64).into(),
            Unit::FixToFloat(p) => p.eval_ref(a64),
            Unit::FloatToFix(p) => p.eval_ref(a).into(),
            Unit::FloatToLog(p) => p.eval_ref(a).into(),
            Unit::LogToFloat(p) => p.eval_ref(a64),
            Unit::FBin(p) => p.eval_ref(a, b),
            Unit::FUn(p) => p.eval_ref(a),
            Unit::FCmp(p) => p.eval_ref(a, b).into(),
            Unit::FCompz { abs, float } => {
                let d = float.decode(a);
                u128::from(d.nonzero && (*abs || !d.sign))
            }
            Unit::FMask { float } => {
                if b & 1 == 1 {
                    a & float.mask()
                } else {
                    float.zero()
                }
            }
            Unit::FKernel { kernel, float } => {
                crate::prim::float::kernel::kernel_ref(*kernel, float, a)
            }
            // Accumulators are stepped by `acc_ref`.
            Unit::FixAccum(_) | Unit::FAccum(_) | Unit::FFixAccum(_) => 0,
        }
    }

    /// One accumulation step of an accumulating unit on patterns.
    pub(crate) fn acc_ref(&self, acc: u128, x: u128) -> u128 {
        match self {
            Unit::FixAccum(p) => p.eval_ref(x as u64, acc as u64).into(),
            Unit::FAccum(p) => p.eval_ref(acc, &[x]),
            Unit::FFixAccum(p) => p.eval_ref(acc as u64, &[x]).into(),
            _ => acc,
        }
    }
}

/// Fast mask: `flag ? x : 0`.
pub(crate) fn mask_fast(x: &[f64], flag: &[u64], z: &mut [f64]) {
    crate::simd::dispatch!(for ((r, &a), &f) in z.iter_mut().zip(x).zip(flag) {
        *r = if f & 1 == 1 { a } else { 0.0 };
    })
}

/// Fast compare with zero.
pub(crate) fn compz_fast(abs: bool, x: &[f64], z: &mut [u64]) {
    if abs {
        for (r, &a) in z.iter_mut().zip(x) {
            *r = u64::from(a != 0.0);
        }
    } else {
        for (r, &a) in z.iter_mut().zip(x) {
            *r = u64::from(a > 0.0);
        }
    }
}

/// Fast kernel unit: [`crate::prim::float::kernel::kernel_fast`] (the same bits as the
/// reference). The emulator passes slices of equal lengths.
pub(crate) fn kernel_fast(kernel: Kernel, float: &Float, x: &[f64], z: &mut [f64]) {
    let _ = crate::prim::float::kernel::kernel_fast(kernel, float, x, z);
}

/// [`kernel_fast`] of both kernels of one input at once (`zw` the unit `W`, `zdw` the unit
/// `DW`): [`crate::prim::float::kernel::kernel_pair_fast`].
pub(crate) fn kernel_pair_fast(float: &Float, x: &[f64], zw: &mut [f64], zdw: &mut [f64]) {
    let _ = crate::prim::float::kernel::kernel_pair_fast(float, x, zw, zdw);
}

/// The log units' rounding option of a resolved call (the catalogue accepts only 0 and 6).
fn log_round(code: u32) -> LogRound {
    LogRound::from_code(code).unwrap_or_default()
}

#[cfg(test)]
mod kernel_tests {
    use super::*;

    /// The pair of kernels equals each kernel alone, bit for bit, on the values of
    /// `kernel_fast_matches_reference`, on the detected instruction set and the portable.
    #[test]
    fn kernel_pair_matches_single_kernels() {
        let float = Float::new(8, 16).unwrap();
        let mut x = vec![0.0, -0.5, -3.0];
        for e in -24..3 {
            for m in 0..1u64 << 16 {
                x.push(f64::from_bits((((e + 1023) as u64) << 52) | (m << 36)));
            }
        }
        for level in [None, Some(crate::simd::Level::Portable)] {
            crate::simd::force(level);
            let (mut w, mut dw) = (vec![1.0; x.len()], vec![1.0; x.len()]);
            kernel_pair_fast(&float, &x, &mut w, &mut dw);
            let (mut w1, mut dw1) = (vec![2.0; x.len()], vec![2.0; x.len()]);
            kernel_fast(Kernel::W, &float, &x, &mut w1);
            kernel_fast(Kernel::DW, &float, &x, &mut dw1);
            crate::simd::force(None);
            for k in 0..x.len() {
                assert_eq!(w[k].to_bits(), w1[k].to_bits(), "W {level:?} at {:e}", x[k]);
                assert_eq!(
                    dw[k].to_bits(),
                    dw1[k].to_bits(),
                    "DW {level:?} at {:e}",
                    x[k]
                );
            }
            assert!(w.iter().filter(|&&v| v != 0.0).count() > x.len() / 2);
        }
    }

    /// The fast kernel unit equals the reference unit on every value of a 16-bit-mantissa
    /// format in `[2^-24, 8)` (past the kernel's support of `q^2 < 4`), on some negative
    /// ones and on zero, on the detected instruction set and on the portable one.
    #[test]
    fn kernel_fast_matches_reference() {
        let float = Float::new(8, 16).unwrap();
        let mut x = vec![0.0, -0.5, -3.0];
        for e in -24..3 {
            for m in 0..1u64 << 16 {
                x.push(f64::from_bits((((e + 1023) as u64) << 52) | (m << 36)));
            }
        }
        let levels = [None, Some(crate::simd::Level::Portable)];
        for (kernel, level) in [Kernel::W, Kernel::DW]
            .into_iter()
            .flat_map(|k| levels.map(|l| (k, l)))
        {
            let unit = Unit::FKernel { kernel, float };
            let mut z = vec![1.0; x.len()];
            crate::simd::force(level);
            kernel_fast(kernel, &float, &x, &mut z);
            crate::simd::force(None);
            let mut nonzero = 0;
            for (&v, &r) in x.iter().zip(&z) {
                let want = float.pattern_to_value(unit.eval_ref(float.value_to_pattern(v), 0));
                assert_eq!(r.to_bits(), want.to_bits(), "{kernel:?} {level:?} at {v:e}");
                nonzero += usize::from(r != 0.0);
            }
            assert!(nonzero > x.len() / 2);
        }
    }
}
