//! The syntax tree of a PGDL file, after macro expansion.

use super::diag::Span;
use super::expr::Expr;
use crate::format::Format;

/// A whole file.
#[derive(Clone, Debug, PartialEq)]
pub struct Program {
    /// Its statements in order.
    pub items: Vec<Item>,
}

/// One statement.
#[derive(Clone, Debug, PartialEq)]
pub enum Item {
    /// `/NPIPE n;`: physical pipelines per chip.
    Npipe(u32, Span),
    /// `/NVMP n;`: virtual pipelines (i-particles) per physical pipeline.
    Nvmp(u32, Span),
    /// `/MEM` or `/REG`.
    Decl(Decl),
    /// `/SCALE`.
    Scale(ScaleDecl),
    /// `/CONST`.
    Const(ConstDecl),
    /// `/PARAM`.
    Param(ParamDecl),
    /// A primitive call.
    Call(Call),
}

/// The role of an interface variable.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Role {
    /// `/REG name <= host`: held in a pipeline register for one i-particle.
    I,
    /// `/MEM name <= host`: broadcast from the j-memory, one j-particle per clock.
    J,
    /// `/REG name => host`: an accumulated result read back by the host.
    Result,
}

/// `/MEM xj[3] <= x[] : fix(32);` and the `/REG` forms.
#[derive(Clone, Debug, PartialEq)]
pub struct Decl {
    /// i, j or result.
    pub role: Role,
    /// The pipeline-side name.
    pub name: String,
    /// Where the name is.
    pub name_span: Span,
    /// Vector length (1 for a scalar).
    pub len: u32,
    /// The host-side name as written (`x[]`, `eps2`, `a[]`).
    pub host: String,
    /// Where the host name is.
    pub host_span: Span,
    /// The device format.
    pub format: Format,
    /// Declared `ufix(N)`: the host converts to an unsigned integer of N bits; or declared
    /// `pfloat(E, M)`: the host refuses values that are not strictly positive.
    pub unsigned: bool,
    /// Where the format is.
    pub format_span: Span,
    /// The directive.
    pub span: Span,
}

/// `/SCALE name[n] : scale [, offset];`
#[derive(Clone, Debug, PartialEq)]
pub struct ScaleDecl {
    /// The variable.
    pub name: String,
    /// Where the name is.
    pub name_span: Span,
    /// The length written in brackets, if any.
    pub len: Option<(u32, Span)>,
    /// The scale factor (may use `/PARAM` names).
    pub scale: Expr,
    /// The offset added on the host before scaling (inputs only).
    pub offset: Option<Expr>,
    /// The directive.
    pub span: Span,
}

/// The value of a `/CONST`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ConstValue {
    /// A number, converted to the constant's format as the host converts inputs.
    Value(f64),
    /// A bit pattern given as is, `bits(0x9700)`.
    Bits(u128),
}

/// `/CONST name = value : format;`
#[derive(Clone, Debug, PartialEq)]
pub struct ConstDecl {
    /// The name.
    pub name: String,
    /// Where the name is.
    pub name_span: Span,
    /// The value.
    pub value: ConstValue,
    /// The format.
    pub format: Format,
    /// Where the format is.
    pub format_span: Span,
    /// The directive.
    pub span: Span,
}

/// `/PARAM name = default;`: a host-side number that scale expressions may use and that
/// the host may change at run time (the range and mass scale of GRAPE's `set_range`).
#[derive(Clone, Debug, PartialEq)]
pub struct ParamDecl {
    /// The name.
    pub name: String,
    /// Where the name is.
    pub name_span: Span,
    /// The default value.
    pub default: f64,
    /// The directive.
    pub span: Span,
}

/// `pg_name(arg, ...);`
#[derive(Clone, Debug, PartialEq)]
pub struct Call {
    /// The primitive's name.
    pub name: String,
    /// Where the name is.
    pub name_span: Span,
    /// The arguments with their spans.
    pub args: Vec<(Expr, Span)>,
    /// The whole call.
    pub span: Span,
}
